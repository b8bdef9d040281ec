//! `[sim]`: the simulator (robot-sim): its clock, its true camera, the simulated KRC
//! (`[sim.krc]`), its FRI quality model (`[sim.quality]`), fault knobs and controller fault
//! events (`[sim.faults]`, `[[sim.faults.events]]`) and intruding contacts (`[sim.contacts]`).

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
    /// Obstacles and the person's hand in the arm's way.
    pub contacts: ContactsConfig,
    /// Frames per second of robot time the simulated camera renders while the arm is still.
    pub camera_rate_hz: f64,
    /// ... and while it moves (the planners look only at rest; in lockstep every frame costs
    /// wall time).
    pub camera_moving_rate_hz: f64,
    /// Where the table and the tray really are (absent: where `[cell]` says).
    pub truth: SimTruthConfig,
}

/// `[sim.truth]`: the simulator's true table plane and tray pose, in the form `[cell.table]` and
/// `[cell.tray]` use. The renderer and the physics use these; the planners and the supervisor
/// only know `[cell]`. Absent = the cell's values (no registration error).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimTruthConfig {
    /// The true table frame in base coordinates.
    #[serde(rename = "T_base_table", skip_serializing_if = "Option::is_none")]
    pub t_base_table: Option<super::common::Pose>,
    /// The true tray frame (minimum corner of the floor) in base coordinates.
    #[serde(rename = "T_base_tray", skip_serializing_if = "Option::is_none")]
    pub t_base_tray: Option<super::common::Pose>,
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
            contacts: ContactsConfig::default(),
            truth: SimTruthConfig::default(),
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
        self.contacts.validate(&mut c.nested("contacts"));
        let mut t = c.nested("truth");
        if let Some(p) = &self.truth.t_base_table {
            p.check(&mut t, "T_base_table", 1.5);
        }
        if let Some(p) = &self.truth.t_base_tray {
            p.check(&mut t, "T_base_tray", 1.5);
        }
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
    /// Which corruption a corrupted MSR gets.
    pub corrupt_mode: CorruptMode,
    /// CMD lost on its way to the KRC (counts as a missed answer).
    pub drop_answer: FaultKnob,
    /// Cycle ranges `[from, to)` in which every answer is ignored (a frozen answer stream).
    pub freeze_answers: Vec<[u64; 2]>,
    /// Forced quality levels.
    pub force_quality: Vec<ForcedQuality>,
    /// Controller faults at chosen moments (`[[sim.faults.events]]`).
    pub events: Vec<FaultEvent>,
    /// Armed by a signal: nothing is injected until `robot-sim run` receives SIGUSR1; from then
    /// on `at_cycles`, `freeze_answers`, `force_quality` and `trigger = "cycle"` events count
    /// KRC cycles from the cycle it arrived in (so a test can place a fault at a moment it only
    /// recognises while the run goes on).
    pub at_signal: bool,
}

/// What a corrupted MSR gets (`[sim.faults] corrupt_mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CorruptMode {
    /// Either, at random.
    #[default]
    Either,
    /// Truncated to a random length.
    Size,
    /// A flipped `datagramId` byte.
    Id,
}

/// What a [`FaultEvent`] does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The KRC leaves command mode (a safety stop by the controller; the arm brakes), and takes
    /// command mode again when the remote asks.
    MonitorMode,
    /// Drives off for `cycles` (`robot.power` = 0, the arm brakes, command mode is left).
    DrivesOff,
    /// `field` of the MSR is NaN for `cycles`.
    Nan,
    /// For `cycles`, every MSR also goes out first from another source port (an impostor on the
    /// controller's address); answers to it are counted.
    ForeignPort,
    /// A fresh FRI session: the sequence counter jumps back by `seq_back` and the KRC is in
    /// monitor mode again.
    SequenceReset,
}

/// When a [`FaultEvent`] happens.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultTrigger {
    /// At KRC cycle `at` (MSR index since start).
    Cycle,
    /// `at` cycles after the arm first moved (faster than 0.02 rad/s) in command mode.
    Moving,
}

/// An MSR field a `nan` fault overwrites (fri-1x.md §3 names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MsrFieldName {
    /// `data.estExtTcpFT`.
    EstExtTcpFt,
    /// `data.estExtJntTrq`.
    EstExtJntTrq,
    /// `data.jacobian`.
    Jacobian,
    /// `data.msrJntPos`.
    MsrJntPos,
    /// `data.msrCartPos`.
    MsrCartPos,
    /// `data.cmdJntPos`.
    CmdJntPos,
    /// `data.msrJntTrq`.
    MsrJntTrq,
    /// `intf.desiredCmdSampleTime`.
    DesiredCmdSampleTime,
}

/// `[[sim.faults.events]]`: one controller fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultEvent {
    /// What happens.
    pub fault: FaultKind,
    /// When `at` counts from.
    #[serde(default = "default_trigger")]
    pub trigger: FaultTrigger,
    /// Cycle of the fault (see `trigger`).
    pub at: u64,
    /// How many cycles it lasts (`drives_off`, `nan`, `foreign_port`).
    #[serde(default = "default_event_cycles")]
    pub cycles: u64,
    /// The field a `nan` fault overwrites.
    #[serde(default = "default_nan_field")]
    pub field: MsrFieldName,
    /// How far the sequence counter jumps back (`sequence_reset`).
    #[serde(default = "default_seq_back")]
    pub seq_back: u16,
}

fn default_trigger() -> FaultTrigger {
    FaultTrigger::Moving
}
fn default_event_cycles() -> u64 {
    1
}
fn default_nan_field() -> MsrFieldName {
    MsrFieldName::EstExtTcpFt
}
fn default_seq_back() -> u16 {
    500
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
            events: Vec::new(),
            corrupt_mode: CorruptMode::Either,
            at_signal: false,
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
        for (i, e) in self.events.iter().enumerate() {
            c.range_int(
                &format!("events[{i}].cycles"),
                e.cycles as i64,
                1,
                1_000_000,
            );
            if e.fault == FaultKind::SequenceReset && e.seq_back == 0 {
                c.fail(
                    &format!("events[{i}].seq_back"),
                    "0 is no reset; allowed 1 ..= 65535",
                );
            }
        }
    }
}

/// A sphere obstacle at a fixed place (base frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphereObstacle {
    /// Centre, base frame, m.
    pub center_base_m: [f64; 3],
    /// Radius, m.
    pub radius_m: f64,
}

/// `[sim.contacts]`: things in the arm's way (the contact monitor's tests). Each pushes on the
/// tool (the flange → TCP segment) with a spring and damper along the contact normal. Both
/// stiffnesses are of compliant contacts: a person's arm yields with a few hundred N/m (its
/// endpoint stiffness), a loose box or padded obstacle with a few thousand. Against a rigid
/// obstacle the impact spike comes before any servo can react (the KRC's own collision
/// detection is the guard there).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactsConfig {
    /// An obstacle appears `obstacle_ahead_m` ahead of the tool the first time the TCP moves
    /// faster than `transfer_speed_mps` (a transfer), and is cleared `hold_s` later.
    pub obstacle_on_transfer: bool,
    /// The person's hand reaches into the approach: `hand_ahead_m` ahead of the tool, the first
    /// time the TCP moves faster than `approach_speed_mps` towards the handover pose within
    /// `hand_reach_m` of it; withdrawn `hold_s` later.
    pub hand_at_handover: bool,
    /// Fixed obstacles (present all the time).
    pub obstacles: Vec<SphereObstacle>,
    /// TCP speed that counts as a transfer, m/s.
    pub transfer_speed_mps: f64,
    /// Radius of the obstacle on the transfer, m.
    pub obstacle_radius_m: f64,
    /// Gap between the tool and the obstacle's surface when it appears, m.
    pub obstacle_ahead_m: f64,
    /// Obstacle contact stiffness, N/m.
    pub obstacle_stiffness_n_per_m: f64,
    /// Obstacle contact damping, N·s/m.
    pub obstacle_damping_n_s_per_m: f64,
    /// The hand reaches when the TCP is this close to the handover pose, m.
    pub hand_reach_m: f64,
    /// TCP speed towards the handover that counts as approaching, m/s.
    pub approach_speed_mps: f64,
    /// Radius of the hand, m.
    pub hand_radius_m: f64,
    /// Gap between the tool and the hand when it reaches in, m.
    pub hand_ahead_m: f64,
    /// Hand (arm endpoint) stiffness, N/m.
    pub hand_stiffness_n_per_m: f64,
    /// Hand damping, N·s/m.
    pub hand_damping_n_s_per_m: f64,
    /// How long an intruding obstacle or hand stays, s of robot time.
    pub hold_s: f64,
    /// The obstacle on the transfer and the hand wait for SIGUSR1 to `robot-sim run` (then
    /// appear at the next moment their rule allows), so a test can choose the motion they meet.
    pub at_signal: bool,
}

impl Default for ContactsConfig {
    fn default() -> Self {
        Self {
            obstacle_on_transfer: false,
            hand_at_handover: false,
            at_signal: false,
            obstacles: Vec::new(),
            transfer_speed_mps: 0.15,
            obstacle_radius_m: 0.05,
            obstacle_ahead_m: 0.03,
            obstacle_stiffness_n_per_m: 2000.0,
            obstacle_damping_n_s_per_m: 20.0,
            hand_reach_m: 0.35,
            approach_speed_mps: 0.05,
            hand_radius_m: 0.04,
            hand_ahead_m: 0.03,
            hand_stiffness_n_per_m: 1500.0,
            hand_damping_n_s_per_m: 10.0,
            hold_s: 2.0,
        }
    }
}

impl ContactsConfig {
    fn validate(&self, c: &mut Checker<'_>) {
        for (i, o) in self.obstacles.iter().enumerate() {
            c.finite(&format!("obstacles[{i}].center_base_m"), &o.center_base_m);
            c.range(&format!("obstacles[{i}].radius_m"), o.radius_m, 0.001, 1.0);
        }
        c.range("transfer_speed_mps", self.transfer_speed_mps, 0.01, 1.0);
        c.range("obstacle_radius_m", self.obstacle_radius_m, 0.005, 0.5);
        c.range("obstacle_ahead_m", self.obstacle_ahead_m, 0.0, 0.5);
        c.range(
            "obstacle_stiffness_n_per_m",
            self.obstacle_stiffness_n_per_m,
            10.0,
            1e6,
        );
        c.range(
            "obstacle_damping_n_s_per_m",
            self.obstacle_damping_n_s_per_m,
            0.0,
            1e4,
        );
        c.range("hand_reach_m", self.hand_reach_m, 0.01, 2.0);
        c.range("approach_speed_mps", self.approach_speed_mps, 0.001, 1.0);
        c.range("hand_radius_m", self.hand_radius_m, 0.005, 0.5);
        c.range("hand_ahead_m", self.hand_ahead_m, 0.0, 0.5);
        c.range(
            "hand_stiffness_n_per_m",
            self.hand_stiffness_n_per_m,
            10.0,
            1e6,
        );
        c.range(
            "hand_damping_n_s_per_m",
            self.hand_damping_n_s_per_m,
            0.0,
            1e4,
        );
        c.range("hold_s", self.hold_s, 0.0, 3600.0);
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
    fn fault_events_and_contacts_parse() {
        let cfg = Config::from_toml_str(
            "[[sim.faults.events]]\nfault = \"nan\"\nat = 100\ncycles = 5\nfield = \"jacobian\"\n\
             [[sim.faults.events]]\nfault = \"sequence_reset\"\ntrigger = \"cycle\"\nat = 7\n\
             [sim.contacts]\nhand_at_handover = true\n\
             obstacles = [{ center_base_m = [0.5, 0.0, 0.3], radius_m = 0.05 }]\n",
            "t.toml",
        )
        .unwrap();
        let e = &cfg.sim.faults.events;
        assert_eq!(
            (e[0].fault, e[0].trigger, e[0].field, e[0].cycles),
            (
                super::FaultKind::Nan,
                super::FaultTrigger::Moving,
                super::MsrFieldName::Jacobian,
                5
            )
        );
        assert_eq!(
            (e[1].trigger, e[1].seq_back),
            (super::FaultTrigger::Cycle, 500)
        );
        assert!(cfg.sim.contacts.hand_at_handover && !cfg.sim.contacts.obstacle_on_transfer);
        assert_eq!(cfg.sim.contacts.obstacles[0].radius_m, 0.05);
        let e = Config::from_toml_str("[sim.contacts]\nhand_stiffness_n_per_m = 0.0\n", "t.toml")
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("sim.contacts.hand_stiffness_n_per_m"),
            "{e}"
        );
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
