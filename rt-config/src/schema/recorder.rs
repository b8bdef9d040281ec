//! `[recorder]`: the observability process (MCAP files and the live Foxglove view).

use serde::{Deserialize, Serialize};

use crate::validate::Checker;

/// Recorder settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderConfig {
    /// Folder of the MCAP files (`tidyarm-<start>-<n>.mcap`).
    pub dir: String,
    /// `robot/state` is kept at this rate of robot time, Hz (plus every guard, fault and mode
    /// change).
    pub state_hz: f64,
    /// Besides every frame a grasp plan was asked for, every N-th camera frame is kept.
    pub frame_every: u32,
    /// A file is closed and the next begun past this size, MB ...
    pub rotate_mb: f64,
    /// ... or after this long, s.
    pub rotate_s: f64,
    /// The live view's WebSocket server (foxglove.websocket.v1) binds here: 127.0.0.1 keeps it
    /// on this host; "" turns the live view off.
    pub live_bind: String,
    /// Its TCP port (0: any free port; the recorder prints the one it got).
    pub live_port: u16,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self {
            dir: "/var/lib/tidyarm/recordings".into(),
            state_hz: 50.0,
            frame_every: 10,
            rotate_mb: 512.0,
            rotate_s: 3600.0,
            live_bind: "127.0.0.1".into(),
            live_port: 8765,
        }
    }
}

impl RecorderConfig {
    pub(crate) fn validate(&self, c: &mut Checker<'_>) {
        c.range("state_hz", self.state_hz, 1.0, 1000.0);
        c.range_int("frame_every", i64::from(self.frame_every), 1, 10_000);
        c.range("rotate_mb", self.rotate_mb, 1.0, 65_536.0);
        c.range("rotate_s", self.rotate_s, 10.0, 86_400.0);
        c.bind_address("live_bind", &self.live_bind, "no live view");
    }
}

#[cfg(test)]
mod tests {
    use crate::Config;

    #[test]
    fn defaults_keep_the_live_view_local_and_bad_values_name_their_key() {
        let d = Config::default().recorder;
        assert_eq!(d.live_bind, "127.0.0.1");
        assert_eq!(d.state_hz, 50.0);
        for (text, key) in [
            ("state_hz = 0.0", "recorder.state_hz"),
            ("frame_every = 0", "recorder.frame_every"),
            ("live_bind = \"localhost:80\"", "recorder.live_bind"),
        ] {
            let e = Config::from_toml_str(&format!("[recorder]\n{text}\n"), "t.toml").unwrap_err();
            assert!(e.to_string().contains(key), "{e}");
        }
        let off = Config::from_toml_str("[recorder]\nlive_bind = \"\"\n", "t.toml").unwrap();
        assert!(off.recorder.live_bind.is_empty());
    }
}
