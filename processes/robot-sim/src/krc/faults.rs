//! Fault injection (`[sim.faults]`): per-packet dice (seeded, reproducible) and fixed cycles,
//! and the controller fault events of `[[sim.faults.events]]` (monitor mode, drives off, NaN
//! fields, a foreign source port, a sequence reset), at a KRC cycle or a number of cycles after
//! the arm first moved in command mode.

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rt_config::{
    CorruptMode, FaultConfig, FaultKind, FaultKnob, FaultTrigger, MsrFieldName, QualityLevel,
};

/// What the fault events do in one cycle (the MSR of that cycle and the controller's state).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EventEffects {
    /// Leave command mode now (one cycle).
    pub monitor_mode: bool,
    /// Drives off during this cycle.
    pub drives_off: bool,
    /// ... and this is the first cycle of it.
    pub drives_off_begins: bool,
    /// This MSR field is NaN.
    pub nan: Option<MsrFieldName>,
    /// The MSR also goes out from the impostor port first.
    pub foreign_port: bool,
    /// A fresh session begins now: the counter jumps back by this much.
    pub sequence_reset: Option<u16>,
}

impl EventEffects {
    /// True when an event acts in this cycle.
    pub fn any(&self) -> bool {
        *self != Self::default()
    }
}

/// What happens to one MSR datagram.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MsrFate {
    /// Not sent.
    pub drop: bool,
    /// Sent `delay_s` late.
    pub delay: bool,
    /// Sent twice.
    pub duplicate: bool,
    /// Held back and sent after the next MSR.
    pub reorder: bool,
    /// Corrupted (truncated or wrong id).
    pub corrupt: bool,
}

impl MsrFate {
    /// True when nothing happens to the datagram.
    pub fn is_clean(&self) -> bool {
        *self == Self::default()
    }
}

/// The dice.
#[derive(Debug)]
pub struct FaultInjector {
    cfg: FaultConfig,
    rng: ChaCha8Rng,
    active: bool,
    /// The cycle the arming signal arrived in (`at_signal`).
    armed_at: Option<u64>,
}

fn hit(k: &FaultKnob, cycle: u64, rng: &mut ChaCha8Rng) -> bool {
    // Always roll so enabling one knob does not change the others' sequence.
    let roll: f64 = rng.random();
    k.at_cycles.contains(&cycle) || roll < k.prob
}

impl FaultInjector {
    /// Seeded from `faults.seed` and `sim.seed`.
    pub fn new(cfg: &FaultConfig, sim_seed: u64) -> Self {
        let active = [
            &cfg.drop,
            &cfg.delay,
            &cfg.duplicate,
            &cfg.reorder,
            &cfg.corrupt,
            &cfg.drop_answer,
        ]
        .iter()
        .any(|k| k.is_active())
            || !cfg.freeze_answers.is_empty()
            || !cfg.force_quality.is_empty()
            || !cfg.events.is_empty();
        Self {
            cfg: cfg.clone(),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed ^ sim_seed.rotate_left(32) ^ 0x4b52_4332),
            active,
            armed_at: None,
        }
    }

    /// Arms the faults (`at_signal`: robot-sim received SIGUSR1) at KRC cycle `cycle`; only the
    /// first call counts.
    pub fn arm(&mut self, cycle: u64) {
        if self.armed_at.is_none() {
            self.armed_at = Some(cycle);
        }
    }

    /// The cycle the faults were armed in, when `at_signal`.
    pub fn armed_at(&self) -> Option<u64> {
        self.armed_at
    }

    /// `cycle` as the faults count it: since the arming signal with `at_signal` (`None` before
    /// it), else itself.
    fn rel(&self, cycle: u64) -> Option<u64> {
        if !self.cfg.at_signal {
            return Some(cycle);
        }
        self.armed_at.and_then(|a| cycle.checked_sub(a))
    }

    /// True when any knob is set.
    pub fn is_active(&self) -> bool {
        self.active
    }

    /// Delay of delayed MSRs, s.
    pub fn delay_s(&self) -> f64 {
        self.cfg.delay_s
    }

    /// The fate of MSR `cycle`.
    pub fn msr_fate(&mut self, cycle: u64) -> MsrFate {
        if !self.active {
            return MsrFate::default();
        }
        let Some(cycle) = self.rel(cycle) else {
            return MsrFate::default();
        };
        let r = &mut self.rng;
        let c = &self.cfg;
        MsrFate {
            drop: hit(&c.drop, cycle, r),
            delay: hit(&c.delay, cycle, r),
            duplicate: hit(&c.duplicate, cycle, r),
            reorder: hit(&c.reorder, cycle, r),
            corrupt: hit(&c.corrupt, cycle, r),
        }
    }

    /// Whether the answer received during `cycle` is lost / ignored.
    pub fn answer_lost(&mut self, cycle: u64) -> bool {
        if !self.active {
            return false;
        }
        let Some(cycle) = self.rel(cycle) else {
            return false;
        };
        let frozen = self
            .cfg
            .freeze_answers
            .iter()
            .any(|r| cycle >= r[0] && cycle < r[1]);
        hit(&self.cfg.drop_answer, cycle, &mut self.rng) || frozen
    }

    /// A forced quality for `cycle`.
    pub fn forced_quality(&self, cycle: u64) -> Option<QualityLevel> {
        let cycle = self.rel(cycle)?;
        self.cfg
            .force_quality
            .iter()
            .find(|f| cycle >= f.from_cycle && cycle < f.to_cycle)
            .map(|f| f.quality)
    }

    /// True when an event needs the impostor socket (`foreign_port`).
    pub fn needs_impostor(&self) -> bool {
        self.cfg
            .events
            .iter()
            .any(|e| e.fault == FaultKind::ForeignPort)
    }

    /// The effects of the fault events in `cycle`; `moving_since` is the cycle the arm first
    /// moved in command mode (the `moving` trigger counts from it).
    pub fn events_at(&self, cycle: u64, moving_since: Option<u64>) -> EventEffects {
        let mut fx = EventEffects::default();
        if self.cfg.at_signal && self.armed_at.is_none() {
            return fx;
        }
        for e in &self.cfg.events {
            let start = match e.trigger {
                FaultTrigger::Cycle => self.armed_at.unwrap_or(0) + e.at,
                FaultTrigger::Moving => match moving_since {
                    Some(m) => m + e.at,
                    None => continue,
                },
            };
            if cycle < start || cycle >= start + e.cycles.max(1) {
                continue;
            }
            let first = cycle == start;
            match e.fault {
                FaultKind::MonitorMode => fx.monitor_mode |= first,
                FaultKind::DrivesOff => {
                    fx.drives_off = true;
                    fx.drives_off_begins |= first;
                }
                FaultKind::Nan => fx.nan = Some(e.field),
                FaultKind::ForeignPort => fx.foreign_port = true,
                FaultKind::SequenceReset => {
                    if first {
                        fx.sequence_reset = Some(e.seq_back);
                    }
                }
            }
        }
        fx
    }

    /// Corrupts a datagram in place; returns the length to send (truncation or a flipped
    /// `datagramId` byte, so a receiver can detect it by size or id).
    pub fn corrupt(&mut self, buf: &mut [u8]) -> usize {
        let truncate = match self.cfg.corrupt_mode {
            CorruptMode::Either => self.rng.random::<bool>(),
            CorruptMode::Size => true,
            CorruptMode::Id => false,
        };
        if truncate {
            self.rng.random_range(0..buf.len())
        } else {
            buf[7] ^= 0x5a;
            buf.len()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixed_cycles_always_hit_and_probabilities_are_roughly_right() {
        let mut cfg = FaultConfig::default();
        cfg.drop.at_cycles = vec![3];
        cfg.duplicate.prob = 0.25;
        cfg.freeze_answers = vec![[10, 12]];
        let mut f = FaultInjector::new(&cfg, 1);
        assert!(f.is_active());
        let mut dups = 0;
        for c in 0..4000 {
            let fate = f.msr_fate(c);
            assert_eq!(fate.drop, c == 3);
            assert!(!fate.corrupt && !fate.delay && !fate.reorder);
            dups += fate.duplicate as u32;
        }
        assert!((800..1200).contains(&dups), "{dups}");
        assert!(f.answer_lost(10) && f.answer_lost(11) && !f.answer_lost(12));
        let mut b = [0u8; 916];
        b[6] = 0x06;
        b[7] = 0x20;
        for _ in 0..20 {
            let mut x = b;
            let n = f.corrupt(&mut x);
            assert!(n < 916 || x[7] != 0x20);
        }
    }

    #[test]
    fn events_act_at_their_cycle_or_after_the_arm_moved() {
        use rt_config::FaultEvent;
        let ev = |fault, trigger, at, cycles| FaultEvent {
            fault,
            trigger,
            at,
            cycles,
            field: MsrFieldName::Jacobian,
            seq_back: 77,
        };
        let cfg = FaultConfig {
            events: vec![
                ev(FaultKind::Nan, FaultTrigger::Moving, 10, 3),
                ev(FaultKind::SequenceReset, FaultTrigger::Cycle, 5, 1),
                ev(FaultKind::DrivesOff, FaultTrigger::Cycle, 20, 2),
                ev(FaultKind::MonitorMode, FaultTrigger::Moving, 0, 1),
                ev(FaultKind::ForeignPort, FaultTrigger::Cycle, 30, 1),
            ],
            ..FaultConfig::default()
        };
        let f = FaultInjector::new(&cfg, 1);
        assert!(f.is_active() && f.needs_impostor());
        assert_eq!(f.events_at(5, None).sequence_reset, Some(77));
        assert_eq!(f.events_at(6, None).sequence_reset, None);
        assert_eq!(f.events_at(110, None).nan, None, "not moving yet");
        assert!(f.events_at(100, Some(100)).monitor_mode);
        assert!(!f.events_at(101, Some(100)).monitor_mode, "one-shot");
        let nan: Vec<_> = (105..116)
            .map(|c| f.events_at(c, Some(100)).nan.is_some())
            .collect();
        assert_eq!(nan.iter().filter(|x| **x).count(), 3);
        assert!(f.events_at(110, Some(100)).nan == Some(MsrFieldName::Jacobian));
        let d20 = f.events_at(20, None);
        let d21 = f.events_at(21, None);
        assert!(
            d20.drives_off && d20.drives_off_begins && d21.drives_off && !d21.drives_off_begins
        );
        assert!(!f.events_at(22, None).drives_off);
        assert!(f.events_at(30, None).foreign_port && !f.events_at(31, None).any());
    }

    #[test]
    fn armed_by_signal_faults_count_from_the_arming_cycle() {
        use rt_config::FaultEvent;
        let mut cfg = FaultConfig {
            at_signal: true,
            corrupt_mode: CorruptMode::Size,
            events: vec![FaultEvent {
                fault: FaultKind::MonitorMode,
                trigger: FaultTrigger::Cycle,
                at: 2,
                cycles: 1,
                field: MsrFieldName::EstExtTcpFt,
                seq_back: 1,
            }],
            ..FaultConfig::default()
        };
        cfg.drop.at_cycles = vec![1];
        cfg.freeze_answers = vec![[0, 2]];
        let mut f = FaultInjector::new(&cfg, 1);
        for c in 0..500 {
            assert!(
                f.msr_fate(c).is_clean() && !f.answer_lost(c),
                "unarmed at {c}"
            );
            assert!(!f.events_at(c, Some(0)).any());
        }
        f.arm(1000);
        f.arm(2000);
        assert_eq!(f.armed_at(), Some(1000));
        assert!(!f.msr_fate(1).drop && !f.msr_fate(1000).drop && f.msr_fate(1001).drop);
        assert!(f.answer_lost(1000) && f.answer_lost(1001) && !f.answer_lost(1002));
        assert!(f.events_at(1002, None).monitor_mode && !f.events_at(2, None).any());
        let mut b = [0u8; 916];
        b[7] = 0x20;
        for _ in 0..20 {
            let mut x = b;
            assert!(f.corrupt(&mut x) < 916 && x[7] == 0x20, "size only");
        }
        cfg.corrupt_mode = CorruptMode::Id;
        let mut g = FaultInjector::new(&cfg, 1);
        let mut x = b;
        assert!(g.corrupt(&mut x) == 916 && x[7] != 0x20, "id only");
    }

    #[test]
    fn same_seed_same_faults_and_inactive_is_clean() {
        let mut cfg = FaultConfig::default();
        cfg.reorder.prob = 0.5;
        let mut a = FaultInjector::new(&cfg, 7);
        let mut b = FaultInjector::new(&cfg, 7);
        for c in 0..100 {
            assert_eq!(a.msr_fate(c), b.msr_fate(c));
        }
        let mut n = FaultInjector::new(&FaultConfig::default(), 7);
        assert!(!n.is_active() && n.msr_fate(0).is_clean() && !n.answer_lost(0));
        assert_eq!(n.forced_quality(0), None);
    }
}
