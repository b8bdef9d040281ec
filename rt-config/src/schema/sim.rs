//! `[sim]`: the simulator (robot-sim): its clock, its true camera, the simulated KRC
//! (`[sim.krc]`), its FRI quality model (`[sim.quality]`) and fault knobs (`[sim.faults]`).

use serde::{Deserialize, Serialize};

use super::camera::CameraConfig;
use crate::validate::Checker;

/// How the simulated KRC paces its MSR datagrams (DESIGN.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    /// One MSR every period of wall-clock time.
    Realtime,
    /// The next MSR as soon as the answer arrived and no participant is busy.
    Lockstep,
}

/// An FRI quality level in config (fri-1x.md §2 `FRI_QUALITY_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QualityLevel {
    /// Commanding not allowed.
    Unacceptable,
    /// Commanding allowed (degraded).
    Bad,
    /// Commanding allowed.
    Ok,
    /// Commanding allowed.
    Perfect,
}

impl QualityLevel {
    /// The `FRI_QUALITY_*` wire value.
    pub fn raw(self) -> u16 {
        match self {
            Self::Unacceptable => 0,
            Self::Bad => 1,
            Self::Ok => 2,
            Self::Perfect => 3,
        }
    }
}

/// Simulator settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Default clock mode (the command line may override it).
    pub clock: ClockMode,
    /// The simulator's true camera (the planners use `[camera]`).
    pub camera: CameraConfig,
    /// Seed of every random choice the simulator makes outside a scenario.
    pub seed: u64,
    /// The simulated controller.
    pub krc: KrcSimConfig,
    /// The FRI quality model (fri-1x.md §6 recommended model).
    pub quality: QualityModelConfig,
    /// Fault injection.
    pub faults: FaultConfig,
    /// Frames per second of robot time the simulated camera renders while the arm is still.
    pub camera_rate_hz: f64,
    /// ... and while it moves (the planners look only at rest; in lockstep every frame costs
    /// wall time).
    pub camera_moving_rate_hz: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            clock: ClockMode::Lockstep,
            camera: CameraConfig::default(),
            camera_rate_hz: 15.0,
            camera_moving_rate_hz: 15.0,
            seed: 1,
            krc: KrcSimConfig::default(),
            quality: QualityModelConfig::default(),
            faults: FaultConfig::default(),
        }
    }
}

impl SimConfig {
    pub(crate) fn validate(&self, c: &mut Checker<'_>) {
        self.camera.validate(&mut c.nested("camera"));
        if self.camera.source.is_some() {
            c.nested("camera").fail(
                "source",
                "the simulator renders its frames; camera-grabber's source belongs in [camera]",
            );
        }
        c.range("camera_rate_hz", self.camera_rate_hz, 0.1, 120.0);
        c.range(
            "camera_moving_rate_hz",
            self.camera_moving_rate_hz,
            0.1,
            120.0,
        );
        self.krc.validate(&mut c.nested("krc"));
        self.quality.validate(&mut c.nested("quality"));
        self.faults.validate(&mut c.nested("faults"));
    }
}

/// `[sim.krc]`: the simulated KRC2lr and its KRL program.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KrcSimConfig {
    /// The KRL program polls `$FRI_FRM_*` every this many seconds of robot time (public
    /// programs use `WAIT SEC 0.05`).
    pub krl_poll_s: f64,
    /// Control strategy at start (`$stiffness.strategy`): 10 joint position, 20 Cartesian
    /// impedance (simulated as joint impedance on jntPos), 30 joint impedance.
    pub initial_strategy: i32,
    /// KRL default joint stiffness, Nm/rad (used when the remote does not send JNTSTIFF).
    pub joint_stiffness_nm_per_rad: f64,
    /// KRL default normalised joint damping (used when the remote does not send JNTDAMP).
    pub joint_damping: f64,
    /// Effective link inertia about each joint axis, kg·m² (joint impedance dynamics).
    pub joint_inertia_kgm2: [f64; 7],
    /// Link masses, kg, lumped at the midpoints of consecutive joint frames (gravity torques).
    pub link_mass_kg: [f64; 7],
    /// Bandwidth of the joint position controller (strategy 10), rad/s.
    pub position_bandwidth_radps: f64,
    /// Dynamics substeps per FRI cycle.
    pub substeps: u32,
    /// Drive temperature reported in `robot.temperature`.
    pub drive_temperature: f64,
    /// Lockstep: wall time to wait for an answer before the cycle counts as missed, s.
    pub lockstep_answer_timeout_s: f64,
    /// The KRC's controller thread runs SCHED_FIFO at `realtime.priority` + this (when
    /// permitted; "above the servo").
    pub fifo_priority_offset: i32,
    /// Table contact stiffness, N/m.
    pub table_stiffness_n_per_m: f64,
    /// Table contact damping, N·s/m.
    pub table_damping_n_s_per_m: f64,
    /// Deceleration of the simulated stop after a fallback to monitor mode, as a fraction of the
    /// joint acceleration limits.
    pub stop_decel_fraction: f64,
}

impl Default for KrcSimConfig {
    fn default() -> Self {
        Self {
            krl_poll_s: 0.05,
            initial_strategy: 30,
            joint_stiffness_nm_per_rad: 1000.0,
            joint_damping: 0.7,
            joint_inertia_kgm2: [1.5, 1.5, 0.5, 0.6, 0.15, 0.1, 0.02],
            link_mass_kg: [2.0, 2.35, 2.35, 2.35, 2.35, 1.1, 0.25],
            position_bandwidth_radps: 120.0,
            substeps: 4,
            drive_temperature: 35.0,
            lockstep_answer_timeout_s: 0.25,
            fifo_priority_offset: 5,
            table_stiffness_n_per_m: 20000.0,
            table_damping_n_s_per_m: 150.0,
            stop_decel_fraction: 0.5,
        }
    }
}

impl KrcSimConfig {
    fn validate(&self, c: &mut Checker<'_>) {
        c.range("krl_poll_s", self.krl_poll_s, 0.001, 1.0);
        if ![10, 20, 30].contains(&self.initial_strategy) {
            c.fail(
                "initial_strategy",
                format!(
                    "{} is not allowed; allowed 10, 20, 30",
                    self.initial_strategy
                ),
            );
        }
        c.range(
            "joint_stiffness_nm_per_rad",
            self.joint_stiffness_nm_per_rad,
            0.0,
            20000.0,
        );
        c.range("joint_damping", self.joint_damping, 0.0, 1.0);
        c.each_range("joint_inertia_kgm2", &self.joint_inertia_kgm2, 1e-3, 100.0);
        c.each_range("link_mass_kg", &self.link_mass_kg, 0.0, 50.0);
        c.range(
            "position_bandwidth_radps",
            self.position_bandwidth_radps,
            1.0,
            2000.0,
        );
        c.range_int("substeps", self.substeps as i64, 1, 100);
        c.range("drive_temperature", self.drive_temperature, -50.0, 200.0);
        c.range(
            "lockstep_answer_timeout_s",
            self.lockstep_answer_timeout_s,
            0.001,
            60.0,
        );
        c.range_int(
            "fifo_priority_offset",
            self.fifo_priority_offset as i64,
            0,
            19,
        );
        c.range(
            "table_stiffness_n_per_m",
            self.table_stiffness_n_per_m,
            10.0,
            1e6,
        );
        c.range(
            "table_damping_n_s_per_m",
            self.table_damping_n_s_per_m,
            0.0,
            1e5,
        );
        c.range_open_low("stop_decel_fraction", self.stop_decel_fraction, 0.0, 1.0);
    }
}

/// `[sim.quality]`: fri-1x.md §6 recommended model (our choice, not KUKA's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QualityModelConfig {
    /// Sliding window, packets (KUKA: "average over the last 100 packets").
    pub window: u32,
    /// PERFECT needs this answer rate …
    pub perfect_answer_rate: f64,
    /// … and a mean latency ≤ this fraction of the period.
    pub perfect_latency_fraction: f64,
    /// OK needs this answer rate.
    pub ok_answer_rate: f64,
    /// BAD needs this answer rate; below it the quality is UNACCEPTABLE.
    pub bad_answer_rate: f64,
    /// `friStart` succeeds only at or above this quality (the KRL program waits for it).
    pub start_min_quality: QualityLevel,
    /// While in command mode the KRC stays there at or above this quality; below it drops to
    /// monitor mode (`bad`: only UNACCEPTABLE drops, as the header allows; `ok`: after the
    /// wrapper comment "worse than GOOD").
    pub cmd_min_quality: QualityLevel,
    /// Consecutive missed answers bridged by extrapolating the last command; one more drops
    /// to monitor mode with a stop.
    pub bridge_missed: u32,
}

impl Default for QualityModelConfig {
    fn default() -> Self {
        Self {
            window: 100,
            perfect_answer_rate: 0.99,
            perfect_latency_fraction: 0.5,
            ok_answer_rate: 0.95,
            bad_answer_rate: 0.80,
            start_min_quality: QualityLevel::Ok,
            cmd_min_quality: QualityLevel::Bad,
            bridge_missed: 2,
        }
    }
}

impl QualityModelConfig {
    fn validate(&self, c: &mut Checker<'_>) {
        c.range_int("window", self.window as i64, 1, 10000);
        c.range("perfect_answer_rate", self.perfect_answer_rate, 0.0, 1.0);
        c.range(
            "perfect_latency_fraction",
            self.perfect_latency_fraction,
            0.0,
            10.0,
        );
        c.range(
            "ok_answer_rate",
            self.ok_answer_rate,
            0.0,
            self.perfect_answer_rate,
        );
        c.range(
            "bad_answer_rate",
            self.bad_answer_rate,
            0.0,
            self.ok_answer_rate,
        );
        if self.start_min_quality == QualityLevel::Unacceptable {
            c.fail(
                "start_min_quality",
                "unacceptable forbids commanding; allowed bad, ok, perfect",
            );
        }
        if self.cmd_min_quality == QualityLevel::Unacceptable {
            c.fail(
                "cmd_min_quality",
                "unacceptable forbids commanding; allowed bad, ok, perfect",
            );
        }
        c.range_int("bridge_missed", self.bridge_missed as i64, 0, 1000);
    }
}

/// One fault: by probability per packet and/or at given KRC cycles.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultKnob {
    /// Probability per packet, 0..1.
    pub prob: f64,
    /// KRC cycle numbers (MSR index since start) at which the fault happens for sure.
    pub at_cycles: Vec<u64>,
}

impl FaultKnob {
    fn validate(&self, c: &mut Checker<'_>, name: &str) {
        c.range(&format!("{name}.prob"), self.prob, 0.0, 1.0);
    }
    /// True when this knob does anything.
    pub fn is_active(&self) -> bool {
        self.prob > 0.0 || !self.at_cycles.is_empty()
    }
}

/// A forced quality over a range of cycles (tests: BAD / UNACCEPTABLE on demand).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForcedQuality {
    /// First cycle (inclusive).
    pub from_cycle: u64,
    /// Last cycle (exclusive).
    pub to_cycle: u64,
    /// Quality reported (and acted on) in that range.
    pub quality: QualityLevel,
}

/// `[sim.faults]`: network and controller faults. MSR knobs act on the KRC → PC datagrams; the
/// answer knobs act on CMD datagrams as the KRC receives them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
    /// Seed of the fault dice (`sim.seed` is mixed in).
    pub seed: u64,
    /// MSR not sent (the KRC then also misses the answer).
    pub drop: FaultKnob,
    /// MSR sent `delay_s` late.
    pub delay: FaultKnob,
    /// Delay of a delayed MSR, s.
    pub delay_s: f64,
    /// MSR sent twice.
    pub duplicate: FaultKnob,
    /// MSR held back and sent after the next one.
    pub reorder: FaultKnob,
    /// MSR corrupted: truncated to a random length or with a flipped `datagramId` byte.
    pub corrupt: FaultKnob,
    /// CMD lost on its way to the KRC (counts as a missed answer).
    pub drop_answer: FaultKnob,
    /// Cycle ranges `[from, to)` in which every answer is ignored (a frozen answer stream).
    pub freeze_answers: Vec<[u64; 2]>,
    /// Forced quality levels.
    pub force_quality: Vec<ForcedQuality>,
}

impl Default for FaultConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            drop: FaultKnob::default(),
            delay: FaultKnob::default(),
            delay_s: 0.0005,
            duplicate: FaultKnob::default(),
            reorder: FaultKnob::default(),
            corrupt: FaultKnob::default(),
            drop_answer: FaultKnob::default(),
            freeze_answers: Vec::new(),
            force_quality: Vec::new(),
        }
    }
}

impl FaultConfig {
    fn validate(&self, c: &mut Checker<'_>) {
        self.drop.validate(c, "drop");
        self.delay.validate(c, "delay");
        self.duplicate.validate(c, "duplicate");
        self.reorder.validate(c, "reorder");
        self.corrupt.validate(c, "corrupt");
        self.drop_answer.validate(c, "drop_answer");
        c.range("delay_s", self.delay_s, 0.0, 1.0);
        for (i, r) in self.freeze_answers.iter().enumerate() {
            if r[0] > r[1] {
                c.fail(
                    &format!("freeze_answers[{i}]"),
                    format!("{r:?}: from must be <= to"),
                );
            }
        }
        for (i, f) in self.force_quality.iter().enumerate() {
            if f.from_cycle > f.to_cycle {
                c.fail(
                    &format!("force_quality[{i}]"),
                    "from_cycle must be <= to_cycle",
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::Config;

    #[test]
    fn fault_knobs_and_quality_model_parse() {
        let cfg = Config::from_toml_str(
            "[sim.faults]\ndrop = { prob = 0.1, at_cycles = [5] }\nfreeze_answers = [[10, 20]]\n\
             force_quality = [{ from_cycle = 1, to_cycle = 2, quality = \"bad\" }]\n\
             [sim.quality]\ncmd_min_quality = \"ok\"\n",
            "t.toml",
        )
        .unwrap();
        assert_eq!(cfg.sim.faults.drop.at_cycles, vec![5]);
        assert!(cfg.sim.faults.drop.is_active() && !cfg.sim.faults.delay.is_active());
        assert_eq!(cfg.sim.quality.cmd_min_quality, super::QualityLevel::Ok);
    }

    #[test]
    fn bad_fault_values_name_key() {
        let e = Config::from_toml_str("[sim.faults]\ncorrupt = { prob = 1.5 }\n", "t.toml")
            .unwrap_err();
        assert!(e.to_string().contains("sim.faults.corrupt.prob"), "{e}");
        let e = Config::from_toml_str(
            "[sim.quality]\nstart_min_quality = \"unacceptable\"\n",
            "t.toml",
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("sim.quality.start_min_quality"),
            "{e}"
        );
        let e = Config::from_toml_str("[sim.krc]\ninitial_strategy = 11\n", "t.toml").unwrap_err();
        assert!(e.to_string().contains("sim.krc.initial_strategy"), "{e}");
    }
}
