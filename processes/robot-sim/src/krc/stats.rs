//! Fixed histograms and run statistics of the simulated KRC (written as JSON at exit and on
//! SIGTERM/SIGINT with `--stats-out`).

use serde_json::{Value, json};

/// A fixed histogram with 1 µs bins up to `max_us` plus an overflow bin; exact max and mean.
#[derive(Debug, Clone)]
pub struct Histogram {
    counts: Vec<u64>,
    overflow: u64,
    n: u64,
    sum_us: f64,
    max_us: f64,
    min_us: f64,
}

impl Histogram {
    /// `max_us` one-µs bins (allocated once).
    pub fn new(max_us: usize) -> Self {
        Self {
            counts: vec![0; max_us],
            overflow: 0,
            n: 0,
            sum_us: 0.0,
            max_us: 0.0,
            min_us: f64::INFINITY,
        }
    }

    /// Adds one sample in µs (negative samples count as 0).
    pub fn record(&mut self, us: f64) {
        let us = if us.is_finite() {
            us.max(0.0)
        } else {
            f64::MAX
        };
        let b = us.floor();
        if b < self.counts.len() as f64 {
            self.counts[b as usize] += 1;
        } else {
            self.overflow += 1;
        }
        self.n += 1;
        self.sum_us += us.min(1e12);
        self.max_us = self.max_us.max(us);
        self.min_us = self.min_us.min(us);
    }

    /// Number of samples.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// The `p` quantile (0..1) as the upper edge of its bin, µs (`max` for the overflow).
    pub fn quantile(&self, p: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let rank = ((p * self.n as f64).ceil() as u64).clamp(1, self.n);
        let mut acc = 0;
        for (i, c) in self.counts.iter().enumerate() {
            acc += c;
            if acc >= rank {
                return ((i + 1) as f64).min(self.max_us.max(i as f64));
            }
        }
        self.max_us
    }

    /// Summary JSON: p50 … p9999, max, mean, min, count, and the non-empty bins.
    pub fn to_json(&self) -> Value {
        let bins: Vec<Value> = self
            .counts
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(i, c)| json!([i, c]))
            .collect();
        json!({
            "count": self.n,
            "p50": self.quantile(0.50),
            "p90": self.quantile(0.90),
            "p99": self.quantile(0.99),
            "p999": self.quantile(0.999),
            "p9999": self.quantile(0.9999),
            "max": self.max_us,
            "min": if self.n > 0 { self.min_us } else { 0.0 },
            "mean": if self.n > 0 { self.sum_us / self.n as f64 } else { 0.0 },
            "bin_us": 1,
            "overflow": self.overflow,
            "bins": bins,
        })
    }
}

/// Counters of the whole run.
#[derive(Debug, Clone)]
pub struct KrcStats {
    /// MSR → CMD answer latency (kernel receive timestamp − MSR send time), µs.
    pub answer_latency_us: Histogram,
    /// Cycles (MSRs due).
    pub cycles: u64,
    /// Cycles answered in time.
    pub answered: u64,
    /// Cycles without an answer in time (after the first answer ever arrived).
    pub missed_answers: u64,
    /// Cycles before the first answer (servo not up yet).
    pub missed_before_first_answer: u64,
    /// Longest run of consecutive missed answers (after the first answer).
    pub max_consecutive_missed: u64,
    consecutive: u64,
    /// CMDs answering an older MSR.
    pub late_answers: u64,
    /// Datagrams of the wrong size or id.
    pub invalid_datagrams: u64,
    /// Datagrams from an address other than the servo's.
    pub foreign_datagrams: u64,
    /// Lowest quality reported while in command mode (raw, 3 = PERFECT); `None` if never in CMD.
    pub quality_min_in_cmd: Option<u16>,
    /// Lowest quality reported after the first entry into command mode.
    pub quality_min_after_first_cmd: Option<u16>,
    /// Cycles at each quality level (0..3).
    pub quality_cycles: [u64; 4],
    /// Cycles in command mode.
    pub cmd_cycles: u64,
    /// Entries into command mode.
    pub cmd_entries: u64,
    /// Unrequested CMD → MON fallbacks (quality, missed answers, limit violation).
    pub cmd_mode_drops: u64,
    /// Fallbacks because of a command limit violation.
    pub limit_violations: u64,
    /// Cycles whose MSR was sent later than 0.5 T after its deadline (realtime clock).
    pub overruns: u64,
    /// MSR send lateness vs its absolute deadline, µs (realtime clock).
    pub send_lateness_us: Histogram,
    /// CLOCK_REALTIME (ns) of the deadline of each missed answer (first 100 000).
    pub missed_at_realtime_ns: Vec<u64>,
    /// Faults injected, by kind.
    pub faults: [u64; 7],
    /// Bounded event log (transitions with reasons).
    pub events: Vec<Value>,
    /// MSRs sent from the impostor port (`foreign_port` events).
    pub impostor_sent: u64,
    /// Datagrams the servo sent to the impostor port (must stay 0).
    pub impostor_answers: u64,
}

/// Fault kind indices of [`KrcStats::faults`].
pub const FAULT_NAMES: [&str; 7] = [
    "drop",
    "delay",
    "duplicate",
    "reorder",
    "corrupt",
    "drop_answer",
    "forced_quality",
];

impl Default for KrcStats {
    fn default() -> Self {
        Self::new()
    }
}

impl KrcStats {
    /// Empty stats (histograms allocated here).
    pub fn new() -> Self {
        Self {
            answer_latency_us: Histogram::new(50_000),
            cycles: 0,
            answered: 0,
            missed_answers: 0,
            missed_before_first_answer: 0,
            max_consecutive_missed: 0,
            consecutive: 0,
            late_answers: 0,
            invalid_datagrams: 0,
            foreign_datagrams: 0,
            quality_min_in_cmd: None,
            quality_min_after_first_cmd: None,
            quality_cycles: [0; 4],
            cmd_cycles: 0,
            cmd_entries: 0,
            cmd_mode_drops: 0,
            limit_violations: 0,
            overruns: 0,
            send_lateness_us: Histogram::new(50_000),
            missed_at_realtime_ns: Vec::with_capacity(100_000),
            faults: [0; 7],
            events: Vec::with_capacity(1000),
            impostor_sent: 0,
            impostor_answers: 0,
        }
    }

    /// Records one cycle's answer outcome.
    pub fn record_answer(&mut self, answered: bool, deadline_realtime_ns: u64) {
        self.cycles += 1;
        if answered {
            self.answered += 1;
            self.consecutive = 0;
        } else if self.answered == 0 {
            self.missed_before_first_answer += 1;
        } else {
            self.missed_answers += 1;
            self.consecutive += 1;
            self.max_consecutive_missed = self.max_consecutive_missed.max(self.consecutive);
            if self.missed_at_realtime_ns.len() < self.missed_at_realtime_ns.capacity() {
                self.missed_at_realtime_ns.push(deadline_realtime_ns);
            }
        }
    }

    /// Records the state and quality reported in a cycle.
    pub fn record_state(&mut self, in_cmd: bool, quality: u16) {
        self.quality_cycles[(quality as usize).min(3)] += 1;
        if in_cmd {
            self.cmd_cycles += 1;
            self.quality_min_in_cmd =
                Some(self.quality_min_in_cmd.map_or(quality, |m| m.min(quality)));
        }
        if self.cmd_entries > 0 {
            self.quality_min_after_first_cmd = Some(
                self.quality_min_after_first_cmd
                    .map_or(quality, |m| m.min(quality)),
            );
        }
    }

    /// Appends an event (bounded).
    pub fn event(&mut self, e: Value) {
        if self.events.len() < self.events.capacity() {
            self.events.push(e);
        }
    }

    /// The stats as JSON.
    pub fn to_json(&self) -> Value {
        let faults: serde_json::Map<String, Value> = FAULT_NAMES
            .iter()
            .zip(self.faults)
            .map(|(n, c)| (n.to_string(), json!(c)))
            .collect();
        json!({
            "cycles": self.cycles,
            "answered": self.answered,
            "answer_latency_us": self.answer_latency_us.to_json(),
            "missed_answers": self.missed_answers,
            "missed_before_first_answer": self.missed_before_first_answer,
            "max_consecutive_missed": self.max_consecutive_missed,
            "late_answers": self.late_answers,
            "invalid_datagrams": self.invalid_datagrams,
            "foreign_datagrams": self.foreign_datagrams,
            "quality_min": self.quality_min_after_first_cmd,
            "quality_min_in_cmd": self.quality_min_in_cmd,
            "quality_cycles": {
                "unacceptable": self.quality_cycles[0],
                "bad": self.quality_cycles[1],
                "ok": self.quality_cycles[2],
                "perfect": self.quality_cycles[3],
            },
            "cmd_cycles": self.cmd_cycles,
            "cmd_entries": self.cmd_entries,
            "cmd_mode_drops": self.cmd_mode_drops,
            "limit_violations": self.limit_violations,
            "overruns": self.overruns,
            "send_lateness_us": self.send_lateness_us.to_json(),
            "faults": faults,
            "missed_at_realtime_ns": self.missed_at_realtime_ns,
            "events": self.events,
            "impostor_sent": self.impostor_sent,
            "impostor_answers": self.impostor_answers,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_from_bins() {
        let mut h = Histogram::new(1000);
        for i in 0..1000 {
            h.record(i as f64 + 0.5);
        }
        assert_eq!(h.quantile(0.5), 500.0);
        assert_eq!(h.quantile(0.99), 990.0);
        h.record(5000.0);
        assert_eq!(h.quantile(1.0), 5000.0);
        assert_eq!(h.to_json()["overflow"], 1);
        assert_eq!(Histogram::new(10).quantile(0.5), 0.0);
    }

    #[test]
    fn misses_before_the_first_answer_do_not_count() {
        let mut s = KrcStats::new();
        s.record_answer(false, 1);
        s.record_answer(true, 2);
        s.record_answer(false, 3);
        s.record_answer(false, 4);
        s.record_answer(true, 5);
        assert_eq!(s.missed_before_first_answer, 1);
        assert_eq!(s.missed_answers, 2);
        assert_eq!(s.max_consecutive_missed, 2);
        assert_eq!(s.missed_at_realtime_ns, vec![3, 4]);
    }
}
