//! `[supervisor]`: the application state machine.

use serde::{Deserialize, Serialize};

use crate::validate::Checker;

/// Supervisor settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Rate at which a running motion is kept alive (robot time), Hz.
    pub keepalive_hz: f64,
    /// Keep-alive horizon, s: every motion command and keep-alive is valid for this long of robot
    /// time. A killed or hung supervisor leaves the arm moving for at most this long before the
    /// servo's smooth stop on expiry begins.
    pub lease_s: f64,
    /// Path of the tray ledger journal.
    pub ledger_path: String,
    /// Where `supervisor serve` writes each run's report (`run-NNN/`).
    pub reports_dir: String,
    /// The operator page binds here: 127.0.0.1 keeps it on the cell's host (all the operator's
    /// buttons); any other address offers only pause and stop; "" serves no page.
    pub web_bind: String,
    /// Its TCP port (0: any free one; the supervisor logs and prints the URL).
    pub web_port: u16,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            keepalive_hz: 50.0,
            lease_s: 0.3,
            ledger_path: "/var/lib/tidyarm/tray-ledger.jsonl".into(),
            reports_dir: "/var/lib/tidyarm/runs".into(),
            web_bind: "127.0.0.1".into(),
            web_port: 8088,
        }
    }
}

impl SupervisorConfig {
    pub(crate) fn validate(&self, c: &mut Checker<'_>) {
        c.range("keepalive_hz", self.keepalive_hz, 20.0, 1000.0);
        c.range("lease_s", self.lease_s, 0.05, 1.0);
        c.bind_address("web_bind", &self.web_bind, "no operator page");
    }
}

#[cfg(test)]
mod tests {
    use crate::Config;

    #[test]
    fn lease_defaults_to_a_third_of_a_second_and_is_range_checked() {
        assert_eq!(Config::default().supervisor.lease_s, 0.3);
        let cfg = Config::from_toml_str("[supervisor]\nlease_s = 0.5\n", "t.toml").unwrap();
        assert_eq!(cfg.supervisor.lease_s, 0.5);
        for bad in ["0.01", "5.0", "nan"] {
            let e = Config::from_toml_str(&format!("[supervisor]\nlease_s = {bad}\n"), "t.toml")
                .unwrap_err();
            let msg = e.to_string();
            assert!(
                msg.contains("supervisor.lease_s") && msg.contains("0.05") && msg.contains("1"),
                "{msg}"
            );
        }
    }
}
