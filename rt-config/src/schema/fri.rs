//! `[fri]`: the FRI 1.x link to the KUKA controller (fri-1x.md).

use serde::{Deserialize, Serialize};

use crate::validate::Checker;

/// Which public KRL program convention drives the MON↔CMD handshake (fri-1x.md §7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KrlConvention {
    /// Stanford FRILibrary / FRIControl.src: `$FRI_FRM_INT[15..16]`, `$FRI_TO_INT[16]`.
    Stanford,
    /// CentroEPiaggio ros_control.src: `$FRI_FRM_INT[1..2]`, `$FRI_TO_INT[2]`.
    Piaggio,
}

/// FRI link settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FriConfig {
    /// UDP port the servo binds (the KRC sends MSR datagrams here).
    pub port: u16,
    /// Local address the servo binds: an IP address of this host (the FRI NIC's address on the
    /// controller's subnet), or `"route"`: the address the kernel routes datagrams to
    /// `controller_addr` from, resolved when the servo starts. Never 0.0.0.0.
    pub bind_addr: String,
    /// FRI cycle period T in seconds (1–100 ms).
    pub period_s: f64,
    /// Address of the KRC; datagrams from any other address are ignored.
    pub controller_addr: String,
    /// KRL handshake convention.
    pub krl_convention: KrlConvention,
}

impl Default for FriConfig {
    fn default() -> Self {
        Self {
            port: 49938,
            bind_addr: "127.0.0.1".into(),
            period_s: 0.002,
            controller_addr: "127.0.0.1".into(),
            krl_convention: KrlConvention::Stanford,
        }
    }
}

/// `fri.bind_addr`, parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BindAddr {
    /// This address.
    Ip(std::net::IpAddr),
    /// The local address of the route to the controller.
    Route,
}

impl FriConfig {
    /// `bind_addr` parsed (None when it is neither an IP address nor `"route"`).
    pub fn bind_addr(&self) -> Option<BindAddr> {
        if self.bind_addr == "route" {
            return Some(BindAddr::Route);
        }
        self.bind_addr.parse().ok().map(BindAddr::Ip)
    }

    pub(crate) fn validate(&self, c: &mut Checker<'_>) {
        c.range("period_s", self.period_s, 0.001, 0.100);
        match self.bind_addr() {
            Some(BindAddr::Ip(ip)) if ip.is_unspecified() => c.fail(
                "bind_addr",
                format!(
                    "{:?} binds every interface; allowed an address of this host or \"route\"",
                    self.bind_addr
                ),
            ),
            Some(_) => {}
            None => c.fail(
                "bind_addr",
                format!(
                    "{:?} is not an IP address; allowed an address of this host or \"route\"",
                    self.bind_addr
                ),
            ),
        }
        if self.controller_addr.parse::<std::net::IpAddr>().is_err() {
            c.fail(
                "controller_addr",
                format!("{:?} is not an IP address", self.controller_addr),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::BindAddr;
    use crate::Config;

    #[test]
    fn bind_addr_is_an_address_or_route_never_any() {
        let c = Config::default();
        assert_eq!(
            c.fri.bind_addr(),
            Some(BindAddr::Ip("127.0.0.1".parse().unwrap()))
        );
        let c = Config::from_toml_str("[fri]\nbind_addr = \"route\"\n", "t.toml").unwrap();
        assert_eq!(c.fri.bind_addr(), Some(BindAddr::Route));
        for bad in ["0.0.0.0", "eth0", "::"] {
            let e = Config::from_toml_str(&format!("[fri]\nbind_addr = \"{bad}\"\n"), "t.toml")
                .unwrap_err();
            assert!(e.to_string().contains("fri.bind_addr"), "{e}");
        }
    }
}
