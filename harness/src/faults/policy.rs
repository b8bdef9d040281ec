//! systemd's restart behaviour, as the shipped units configure it, for the harness to play
//! systemd: `Restart=on-failure` after `RestartSec=`, and no more starts once `StartLimitBurst=`
//! starts fell within `StartLimitIntervalSec=` (then the unit stays failed).

use std::time::{Duration, Instant};

/// The restart settings of one unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestartPolicy {
    /// `RestartSec=`.
    pub restart_after: Duration,
    /// `StartLimitBurst=`.
    pub burst: usize,
    /// `StartLimitIntervalSec=`.
    pub interval: Duration,
}

impl RestartPolicy {
    /// The policy of a unit file's text (systemd's defaults where a key is missing: 100 ms,
    /// 5 starts in 10 s).
    pub fn parse(text: &str) -> Self {
        let mut p = Self {
            restart_after: Duration::from_millis(100),
            burst: 5,
            interval: Duration::from_secs(10),
        };
        for line in text.lines().map(str::trim) {
            let Some((k, v)) = line.split_once('=') else {
                continue;
            };
            match k.trim() {
                "RestartSec" => p.restart_after = parse_span(v).unwrap_or(p.restart_after),
                "StartLimitBurst" => p.burst = v.trim().parse().unwrap_or(p.burst),
                "StartLimitIntervalSec" => p.interval = parse_span(v).unwrap_or(p.interval),
                _ => {}
            }
        }
        p
    }
}

/// A systemd time span: `200ms`, `1s`, `60` (seconds), `1min`.
pub fn parse_span(v: &str) -> Option<Duration> {
    let v = v.trim();
    let (num, unit) = v.split_at(
        v.find(|c: char| !(c.is_ascii_digit() || c == '.'))
            .unwrap_or(v.len()),
    );
    let n: f64 = num.parse().ok()?;
    let s = match unit.trim() {
        "" | "s" | "sec" => n,
        "ms" | "msec" => n * 1e-3,
        "us" | "usec" => n * 1e-6,
        "min" | "m" => n * 60.0,
        _ => return None,
    };
    Some(Duration::from_secs_f64(s))
}

/// The starts of one unit, to apply its start limit.
#[derive(Debug, Clone)]
pub struct StartLimit {
    policy: RestartPolicy,
    starts: Vec<Instant>,
}

impl StartLimit {
    /// A unit that has just been started once.
    pub fn started(policy: RestartPolicy) -> Self {
        Self {
            policy,
            starts: vec![Instant::now()],
        }
    }

    /// Whether systemd would start it again now (and records the start if so).
    pub fn may_restart(&mut self) -> bool {
        let now = Instant::now();
        let recent = self
            .starts
            .iter()
            .filter(|t| now.duration_since(**t) < self.policy.interval)
            .count();
        if recent >= self.policy.burst {
            return false;
        }
        self.starts.push(now);
        true
    }

    /// Its policy.
    pub fn policy(&self) -> RestartPolicy {
        self.policy
    }

    /// Starts so far.
    pub fn starts(&self) -> usize {
        self.starts.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_units_restart_policies_parse() {
        for (name, text) in [
            crate::cell::unit::shipped::FRI_SERVO,
            crate::cell::unit::shipped::CAMERA_GRABBER,
            crate::cell::unit::shipped::PLANNER,
        ] {
            let p = RestartPolicy::parse(text);
            assert_eq!(p.burst, 5, "{name}");
            assert_eq!(p.interval, Duration::from_secs(60), "{name}");
            assert!(p.restart_after <= Duration::from_secs(1), "{name}");
        }
        assert_eq!(parse_span("200ms"), Some(Duration::from_millis(200)));
        assert_eq!(parse_span("1.5s"), Some(Duration::from_millis(1500)));
        assert_eq!(parse_span("2min"), Some(Duration::from_secs(120)));
        assert_eq!(parse_span("soon"), None);
    }

    #[test]
    fn a_unit_that_keeps_dying_is_given_up_after_its_burst() {
        let mut s = StartLimit::started(RestartPolicy {
            restart_after: Duration::ZERO,
            burst: 5,
            interval: Duration::from_secs(60),
        });
        let restarts = (0..10).filter(|_| s.may_restart()).count();
        assert_eq!(restarts, 4, "5 starts in all, the first included");
        assert_eq!(s.starts(), 5);
    }
}
