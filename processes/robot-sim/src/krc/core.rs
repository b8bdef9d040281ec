//! The simulated KRC's per-cycle logic, free of I/O so it can be unit-tested: it builds each MSR,
//! takes the CMDs that arrive, runs the OFF/MON/CMD state machine with the quality model, the
//! KRL program, the command limit checks and the joint dynamics with contacts.
//!
//! One cycle n: [`Krc::build_msr`] (MSR n, the state after cycle n−1) → datagrams via
//! [`Krc::on_datagram`] while the cycle lasts → [`Krc::end_cycle`] (quality, state machine, KRL
//! poll, dynamics over one period) → cycle n+1.

use nalgebra::{Isometry3, Vector3};
use rt_config::{Config, KrcSimConfig, QualityLevel, QualityModelConfig};
use serde_json::json;
use shared_types::fri::{
    self, FRI_CMD_JNTDAMP, FRI_CMD_JNTPOS, FRI_CMD_JNTSTIFF, FRI_CMD_JNTTRQ, FRI_CTRL_CART_IMP,
    FRI_CTRL_JNT_IMP, FRI_CTRL_POSITION, FRI_STATE_CMD, FRI_STATE_MON, FRI_STATE_OFF, FriKrlData,
    FriRobotCommand, MSR_SIZE, Msr,
};
use shared_types::kinematics::{JOINTS, Lbr4, Q_MAX_RAD, Q_MIN_RAD, QD_MAX_RADPS, QDD_MAX_RADPS2};

use super::contact::{AppliedWrench, ContactState, ExternalForces};
use super::dynamics::{Arm, DriveMode, DriveTarget, gravity_torques};
use super::faults::{EventEffects, FaultInjector};
use super::krl::{KrlAction, KrlProgram};
use super::quality::{QualityWindow, WindowStats};
use super::stats::KrcStats;
use super::world::WorldSnapshot;

/// What became of a received datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The answer to the current MSR.
    Answer,
    /// A second answer to the current MSR (ignored).
    Duplicate,
    /// A CMD answering an older MSR (its KRL words are still read).
    Late,
    /// Wrong size or id (ignored).
    Invalid,
}

/// Why the KRC left command mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropReason {
    /// The KRL program called friStop.
    Requested,
    /// Quality below `cmd_min_quality`.
    Quality,
    /// More consecutive missed answers than `bridge_missed`.
    MissedAnswers,
    /// A commanded value broke a joint limit.
    LimitViolation,
    /// A `monitor_mode` fault event (a safety stop of the controller).
    Injected,
    /// A `drives_off` fault event.
    DrivesOff,
    /// A `sequence_reset` fault event (a fresh session).
    SessionReset,
}

impl DropReason {
    fn name(self) -> &'static str {
        match self {
            Self::Requested => "fri_stop",
            Self::Quality => "quality",
            Self::MissedAnswers => "missed_answers",
            Self::LimitViolation => "limit_violation",
            Self::Injected => "injected_monitor_mode",
            Self::DrivesOff => "drives_off",
            Self::SessionReset => "session_reset",
        }
    }
}

/// A commanded acceleration (second difference at cycle resolution) beyond this multiple of
/// `QDD_MAX_RADPS2` is a limit violation; the velocity limit itself is checked exactly. The
/// factor leaves room for the velocity steps of a coarse command stream (a real KRC's
/// tolerance is not public, fri-1x.md §5 item 5).
pub const ACCEL_VIOLATION_FACTOR: f64 = 5.0;

fn strategy_to_control(s: i32) -> u16 {
    match s {
        10 => FRI_CTRL_POSITION,
        20 => FRI_CTRL_CART_IMP,
        _ => FRI_CTRL_JNT_IMP,
    }
}

fn quality_from_raw(q: u16) -> QualityLevel {
    match q {
        0 => QualityLevel::Unacceptable,
        1 => QualityLevel::Bad,
        2 => QualityLevel::Ok,
        _ => QualityLevel::Perfect,
    }
}

fn frame12(t: &Isometry3<f64>) -> [f32; 12] {
    let r = t.rotation.to_rotation_matrix();
    let m = r.matrix();
    let p = t.translation.vector;
    let mut out = [0.0f32; 12];
    for row in 0..3 {
        for col in 0..3 {
            out[row * 4 + col] = m[(row, col)] as f32;
        }
        out[row * 4 + 3] = p[row] as f32;
    }
    out
}

fn f32s<const N: usize>(v: &[f64; N]) -> [f32; N] {
    std::array::from_fn(|i| v[i] as f32)
}

/// The simulated controller.
pub struct Krc {
    period_s: f64,
    lockstep: bool,
    kcfg: KrcSimConfig,
    qcfg: QualityModelConfig,
    arm_model: Lbr4,
    flange_to_tool: Isometry3<f64>,
    g_base: Vector3<f64>,
    /// FRI state (`FRI_STATE_*`).
    state: u16,
    strategy: i32,
    window: QualityWindow,
    wstats: WindowStats,
    quality: QualityLevel,
    faults: FaultInjector,
    krl: KrlProgram,
    krl_poll_cycles: u64,
    cycle: u64,
    seq: u16,
    refl: u16,
    // this cycle's answer
    answer: Option<FriRobotCommand>,
    answer_latency_s: f64,
    remote_krl: FriKrlData,
    to_remote_krl: FriKrlData,
    consecutive_missed: u32,
    // commands
    krl_q: [f64; JOINTS],
    brake_v: [f64; JOINTS],
    target: [f64; JOINTS],
    target_v: [f64; JOINTS],
    stiffness: [f64; JOINTS],
    damping: [f64; JOINTS],
    add_trq: [f64; JOINTS],
    safety_limits: f32,
    // plant
    arm: Arm,
    contacts: Vec<Box<dyn ExternalForces>>,
    t_tool: Isometry3<f64>,
    t_flange: Isometry3<f64>,
    gravity: [f64; JOINTS],
    /// The fault events acting in the current cycle.
    effects: EventEffects,
    /// The cycle the arm first moved in command mode (fault events count from it).
    moving_since: Option<u64>,
    /// The cycle `intf.timestamp` counts from (a fresh session restarts it).
    timestamp_origin: u64,
    /// Run statistics.
    pub stats: KrcStats,
}

/// Joint speed above which the arm counts as moving (the `moving` fault trigger), rad/s.
pub const MOVING_RADPS: f64 = 0.02;

impl Krc {
    /// A KRC after `friOpen` (monitor mode, quality UNACCEPTABLE) with the arm at rest at `q0`.
    pub fn new(
        cfg: &Config,
        period_s: f64,
        q0: [f64; JOINTS],
        contacts: Vec<Box<dyn ExternalForces>>,
        lockstep: bool,
    ) -> Self {
        let kcfg = cfg.sim.krc.clone();
        let window = QualityWindow::new(&cfg.sim.quality);
        let wstats = window.stats(period_s);
        let g_world = Vector3::new(0.0, 0.0, -9.81);
        let g_base = cfg.cell.t_world_base.isometry().rotation.inverse() * g_world;
        let arm_model = cfg.arm();
        let krl_poll_cycles = ((kcfg.krl_poll_s / period_s).round() as u64).max(1);
        let mut k = Self {
            period_s,
            lockstep,
            strategy: kcfg.initial_strategy,
            stiffness: [kcfg.joint_stiffness_nm_per_rad; JOINTS],
            damping: [kcfg.joint_damping; JOINTS],
            kcfg,
            qcfg: cfg.sim.quality.clone(),
            arm_model,
            flange_to_tool: cfg.cell.t_flange_tool.isometry(),
            g_base,
            state: FRI_STATE_MON,
            window,
            wstats,
            quality: QualityLevel::Unacceptable,
            faults: FaultInjector::new(&cfg.sim.faults, cfg.sim.seed),
            krl: KrlProgram::new(cfg.fri.krl_convention),
            krl_poll_cycles,
            cycle: 0,
            seq: (cfg.sim.seed as u16).wrapping_mul(7919),
            refl: 0,
            answer: None,
            answer_latency_s: 0.0,
            remote_krl: FriKrlData::default(),
            to_remote_krl: FriKrlData::default(),
            consecutive_missed: 0,
            krl_q: q0,
            brake_v: [0.0; JOINTS],
            target: q0,
            target_v: [0.0; JOINTS],
            add_trq: [0.0; JOINTS],
            safety_limits: 0.0,
            arm: Arm::at_rest(q0),
            contacts,
            t_tool: Isometry3::identity(),
            t_flange: Isometry3::identity(),
            gravity: [0.0; JOINTS],
            effects: EventEffects::default(),
            moving_since: None,
            timestamp_origin: 0,
            stats: KrcStats::new(),
        };
        k.krl
            .write_status(&mut k.to_remote_krl, k.state, k.strategy);
        k.refresh_kinematics();
        k
    }

    /// The fault injector (the I/O loop applies the MSR faults).
    pub fn faults(&mut self) -> &mut FaultInjector {
        &mut self.faults
    }

    /// Arms the `[sim.faults] at_signal` faults at the current cycle (its MSR is the first one
    /// they act on; an event's effects on the MSR, which was built before the signal was seen,
    /// begin with `at = 1`).
    pub fn arm_faults(&mut self) {
        if self.faults.armed_at().is_none() {
            self.faults.arm(self.cycle);
            self.event("faults_armed", json!({}));
        }
    }

    /// The fault events acting in the current cycle.
    pub fn effects(&self) -> EventEffects {
        self.effects
    }

    /// Current cycle (index of the MSR being answered).
    pub fn cycle(&self) -> u64 {
        self.cycle
    }

    /// Sequence number of the current MSR.
    pub fn seq(&self) -> u16 {
        self.seq
    }

    /// `FRI_STATE_*`.
    pub fn state(&self) -> u16 {
        self.state
    }

    /// Quality reported in the current MSR.
    pub fn quality(&self) -> QualityLevel {
        self.quality
    }

    /// Current `$stiffness.strategy`.
    pub fn strategy(&self) -> i32 {
        self.strategy
    }

    /// The true joint velocities, rad/s.
    pub fn qd(&self) -> [f64; JOINTS] {
        self.arm.qd
    }

    /// Measured joints.
    pub fn q(&self) -> [f64; JOINTS] {
        self.arm.q
    }

    /// The commanded joints (KRL command + FRI offset).
    pub fn q_cmd(&self) -> [f64; JOINTS] {
        if self.state == FRI_STATE_CMD {
            self.target
        } else {
            self.krl_q
        }
    }

    /// TCP pose.
    pub fn tool_pose(&self) -> Isometry3<f64> {
        self.t_tool
    }

    /// External wrench at the TCP, base frame `[Fx, Fy, Fz, Mx, My, Mz]`.
    pub fn ext_wrench(&self) -> [f64; 6] {
        self.arm.ext_wrench_tcp
    }

    /// True once the KRL program called friClose.
    pub fn closed(&self) -> bool {
        self.state == FRI_STATE_OFF
    }

    /// Robot time of the current cycle, ns.
    pub fn robot_time_ns(&self) -> u64 {
        shared_types::clock::robot_time_ns(self.cycle, self.period_s)
    }

    /// The snapshot for the shared world.
    pub fn snapshot(&self) -> WorldSnapshot {
        WorldSnapshot {
            cycle: self.cycle,
            robot_time_ns: self.robot_time_ns(),
            q_msr_rad: self.arm.q,
            qd_radps: self.arm.qd,
            q_cmd_rad: self.q_cmd(),
            t_base_tool: self.t_tool,
            t_base_flange: self.t_flange,
            ext_wrench_tcp: self.arm.ext_wrench_tcp,
            fri_state: self.state,
            fri_quality: self.quality.raw(),
        }
    }

    fn refresh_kinematics(&mut self) {
        self.t_flange = self.arm_model.fk_flange(&self.arm.q);
        self.t_tool = self.arm_model.fk_tool(&self.arm.q);
        self.gravity = gravity_torques(
            &self.arm_model,
            &self.arm.q,
            &self.kcfg.link_mass_kg,
            &self.g_base,
        );
    }

    /// Fills the MSR of the current cycle.
    pub fn msr(&self) -> Msr {
        let mut m = Msr::default();
        m.head.send_seq_count = self.seq;
        m.head.refl_seq_count = self.refl;
        m.krl = self.to_remote_krl;
        let i = &mut m.intf;
        i.timestamp = ((self.cycle - self.timestamp_origin) as f64 * self.period_s) as f32;
        i.state = self.state;
        i.quality = self.quality.raw();
        i.desired_msr_sample_time = self.period_s as f32;
        i.desired_cmd_sample_time = self.period_s as f32;
        i.safety_limits = self.safety_limits;
        i.stat.answer_rate = self.wstats.answer_rate as f32;
        i.stat.latency = self.wstats.latency_s as f32;
        i.stat.jitter = self.wstats.jitter_s as f32;
        i.stat.miss_rate = self.wstats.miss_rate as f32;
        i.stat.miss_counter = self.window.miss_counter;
        m.robot.power = 0x007F;
        m.robot.control = strategy_to_control(self.strategy);
        m.robot.temperature = [self.kcfg.drive_temperature as f32; JOINTS];
        let d = &mut m.data;
        d.msr_jnt_pos = f32s(&self.arm.q);
        d.msr_cart_pos = frame12(&self.t_tool);
        d.cmd_jnt_pos = f32s(&self.krl_q);
        let cmd_total = self.q_cmd();
        let offset: [f64; JOINTS] = std::array::from_fn(|j| cmd_total[j] - self.krl_q[j]);
        d.cmd_jnt_pos_fri_offset = f32s(&offset);
        let c_krl = frame12(&self.arm_model.fk_tool(&self.krl_q));
        let c_tot = frame12(&self.arm_model.fk_tool(&cmd_total));
        d.cmd_cart_pos = c_krl;
        d.cmd_cart_pos_fri_offset = std::array::from_fn(|i| c_tot[i] - c_krl[i]);
        let tau_msr: [f64; JOINTS] =
            std::array::from_fn(|j| self.arm.tau_motor[j] + self.gravity[j]);
        d.msr_jnt_trq = f32s(&tau_msr);
        d.est_ext_jnt_trq = f32s(&self.arm.tau_ext);
        let w = &self.arm.ext_wrench_tcp;
        d.est_ext_tcp_ft = [w[0], w[1], w[2], w[5], w[4], w[3]].map(|x| x as f32);
        let jac = self.arm_model.jacobian_tool(&self.arm.q);
        for (r_out, r_in) in [0usize, 1, 2, 5, 4, 3].iter().enumerate() {
            for c in 0..JOINTS {
                d.jacobian[r_out * JOINTS + c] = jac[(*r_in, c)] as f32;
            }
        }
        for j in 0..JOINTS {
            d.mass_matrix[j * JOINTS + j] = self.kcfg.joint_inertia_kgm2[j] as f32;
        }
        d.gravity = f32s(&self.gravity);
        if self.effects.drives_off {
            m.robot.power = 0;
        }
        if let Some(field) = self.effects.nan {
            use rt_config::MsrFieldName as F;
            let nan = f32::NAN;
            match field {
                F::EstExtTcpFt => d.est_ext_tcp_ft = [nan; 6],
                F::EstExtJntTrq => d.est_ext_jnt_trq = [nan; JOINTS],
                F::Jacobian => d.jacobian[0] = nan,
                F::MsrJntPos => d.msr_jnt_pos[3] = nan,
                F::MsrCartPos => d.msr_cart_pos[11] = nan,
                F::CmdJntPos => d.cmd_jnt_pos[0] = nan,
                F::MsrJntTrq => d.msr_jnt_trq[1] = nan,
                F::DesiredCmdSampleTime => m.intf.desired_cmd_sample_time = nan,
            }
        }
        m
    }

    /// Encodes the MSR of the current cycle.
    pub fn build_msr(&self, out: &mut [u8; MSR_SIZE]) {
        fri::encode_msr(&self.msr(), out);
    }

    /// Takes a datagram that arrived during the current cycle, `latency_s` after the MSR was
    /// sent (kernel receive timestamp − send time).
    pub fn on_datagram(&mut self, bytes: &[u8], latency_s: f64) -> Verdict {
        let Ok(cmd) = fri::decode_cmd(bytes) else {
            self.stats.invalid_datagrams += 1;
            return Verdict::Invalid;
        };
        self.remote_krl = cmd.krl;
        self.refl = cmd.head.send_seq_count;
        if cmd.head.refl_seq_count != self.seq {
            self.stats.late_answers += 1;
            return Verdict::Late;
        }
        if self.answer.is_some() {
            return Verdict::Duplicate;
        }
        self.answer = Some(cmd.cmd);
        self.answer_latency_s = latency_s;
        self.stats.answer_latency_us.record(latency_s * 1e6);
        Verdict::Answer
    }

    /// True when the current MSR has its answer.
    pub fn answered(&self) -> bool {
        self.answer.is_some()
    }

    fn event(&mut self, kind: &str, detail: serde_json::Value) {
        let e = json!({"cycle": self.cycle, "event": kind, "detail": detail});
        eprintln!("robot-sim: krc: {e}");
        self.stats.event(e);
    }

    fn drop_to_mon(&mut self, why: DropReason) {
        if self.state != FRI_STATE_CMD {
            return;
        }
        self.state = FRI_STATE_MON;
        self.krl_q = self.target;
        self.brake_v = if why == DropReason::Requested {
            [0.0; JOINTS]
        } else {
            self.target_v
        };
        self.target_v = [0.0; JOINTS];
        self.add_trq = [0.0; JOINTS];
        self.stiffness = [self.kcfg.joint_stiffness_nm_per_rad; JOINTS];
        self.damping = [self.kcfg.joint_damping; JOINTS];
        self.safety_limits = 0.0;
        if why != DropReason::Requested {
            self.stats.cmd_mode_drops += 1;
        }
        if why == DropReason::LimitViolation {
            self.stats.limit_violations += 1;
        }
        self.event(
            "cmd_to_mon",
            json!({"reason": why.name(), "quality": self.quality.raw()}),
        );
    }

    fn fri_start(&mut self, strategy: i32) {
        if [10, 20, 30].contains(&strategy) {
            self.strategy = strategy;
        }
        self.state = FRI_STATE_CMD;
        self.target = self.krl_q;
        self.target_v = [0.0; JOINTS];
        self.consecutive_missed = 0;
        self.safety_limits = 1.0;
        self.krl.note_started();
        self.stats.cmd_entries += 1;
        self.event(
            "mon_to_cmd",
            json!({"strategy": self.strategy, "quality": self.quality.raw()}),
        );
    }

    /// Checks and applies the answer's command; false on a limit violation.
    fn apply_command(&mut self, c: &FriRobotCommand) -> bool {
        let t = self.period_s;
        let mut new_target = self.target;
        if c.cmd_flags & FRI_CMD_JNTPOS != 0 {
            for j in 0..JOINTS {
                let q = c.jnt_pos[j] as f64;
                if !q.is_finite() || q < Q_MIN_RAD[j] || q > Q_MAX_RAD[j] {
                    self.event("limit", json!({"joint": j, "what": "position", "value": q}));
                    return false;
                }
                new_target[j] = q;
            }
        }
        let mut v = [0.0; JOINTS];
        for j in 0..JOINTS {
            v[j] = (new_target[j] - self.target[j]) / t;
            if v[j].abs() > QD_MAX_RADPS[j] * 1.001 {
                self.event(
                    "limit",
                    json!({"joint": j, "what": "velocity", "value": v[j]}),
                );
                return false;
            }
            let a = (v[j] - self.target_v[j]) / t;
            if a.abs() > ACCEL_VIOLATION_FACTOR * QDD_MAX_RADPS2[j] {
                self.event(
                    "limit",
                    json!({"joint": j, "what": "acceleration", "value": a}),
                );
                return false;
            }
        }
        let imp = self.strategy != 10;
        if imp && c.cmd_flags & FRI_CMD_JNTSTIFF != 0 {
            for j in 0..JOINTS {
                let k = c.jnt_stiffness[j] as f64;
                if !k.is_finite() || !(0.0..=20000.0).contains(&k) {
                    self.event(
                        "limit",
                        json!({"joint": j, "what": "stiffness", "value": k}),
                    );
                    return false;
                }
                self.stiffness[j] = k;
            }
        }
        if imp && c.cmd_flags & FRI_CMD_JNTDAMP != 0 {
            for j in 0..JOINTS {
                let d = c.jnt_damping[j] as f64;
                if !d.is_finite() || !(0.0..=1.0).contains(&d) {
                    self.event("limit", json!({"joint": j, "what": "damping", "value": d}));
                    return false;
                }
                self.damping[j] = d;
            }
        }
        if imp && c.cmd_flags & FRI_CMD_JNTTRQ != 0 {
            for j in 0..JOINTS {
                let tq = c.add_jnt_trq[j] as f64;
                if !tq.is_finite() {
                    return false;
                }
                self.add_trq[j] = tq.clamp(
                    -shared_types::kinematics::TAU_MAX_NM[j],
                    shared_types::kinematics::TAU_MAX_NM[j],
                );
            }
        } else {
            self.add_trq = [0.0; JOINTS];
        }
        self.target = new_target;
        self.target_v = v;
        true
    }

    /// Ends the current cycle: quality, state machine, KRL poll, dynamics; advances to the next.
    /// `deadline_realtime_ns` stamps a missed answer for the stats.
    pub fn end_cycle(&mut self, deadline_realtime_ns: u64) {
        let mut answer = self.answer.take();
        if answer.is_some() && self.faults.answer_lost(self.cycle) {
            self.stats.faults[5] += 1;
            answer = None;
        }
        let answered = answer.is_some();
        self.stats.record_answer(answered, deadline_realtime_ns);
        let lat = if self.lockstep {
            0.0
        } else {
            self.answer_latency_s
        };
        self.window.record(answered.then_some(lat));
        self.wstats = self.window.stats(self.period_s);
        let forced = self.faults.forced_quality(self.cycle + 1);
        if forced.is_some() {
            self.stats.faults[6] += 1;
        }
        self.quality = forced.unwrap_or(self.wstats.quality);
        let prev_target = self.target;
        let prev_v = self.target_v;
        let prev_state = self.state;

        // --- state machine
        if self.state == FRI_STATE_CMD {
            match answer {
                Some(c) => {
                    self.consecutive_missed = 0;
                    if !self.apply_command(&c) {
                        self.drop_to_mon(DropReason::LimitViolation);
                    }
                }
                None => {
                    self.consecutive_missed += 1;
                    if self.consecutive_missed > self.qcfg.bridge_missed {
                        self.drop_to_mon(DropReason::MissedAnswers);
                    } else {
                        // bridge the dropout by extrapolating the last command
                        for j in 0..JOINTS {
                            self.target[j] = (self.target[j] + self.target_v[j] * self.period_s)
                                .clamp(Q_MIN_RAD[j], Q_MAX_RAD[j]);
                        }
                    }
                }
            }
            if self.state == FRI_STATE_CMD && self.quality < self.qcfg.cmd_min_quality {
                self.drop_to_mon(DropReason::Quality);
            }
        }
        if self.state == FRI_STATE_MON {
            // the KRL command, braking to a halt after a fallback
            let mut moving = false;
            for j in 0..JOINTS {
                let a = self.kcfg.stop_decel_fraction * QDD_MAX_RADPS2[j] * self.period_s;
                let v = self.brake_v[j];
                let nv = if v > 0.0 {
                    (v - a).max(0.0)
                } else {
                    (v + a).min(0.0)
                };
                self.brake_v[j] = nv;
                moving |= nv != 0.0;
                self.krl_q[j] = (self.krl_q[j] + 0.5 * (v + nv) * self.period_s)
                    .clamp(Q_MIN_RAD[j], Q_MAX_RAD[j]);
            }
            // --- KRL program
            if (self.cycle + 1).is_multiple_of(self.krl_poll_cycles) {
                self.poll_krl(moving);
            }
        } else if (self.cycle + 1).is_multiple_of(self.krl_poll_cycles) {
            self.poll_krl(false);
        }
        self.krl
            .write_status(&mut self.to_remote_krl, self.state, self.strategy);

        // --- dynamics over one period
        let (from, to, v_d, a_d) = if self.state == FRI_STATE_CMD && prev_state == FRI_STATE_CMD {
            let a: [f64; JOINTS] =
                std::array::from_fn(|j| (self.target_v[j] - prev_v[j]) / self.period_s);
            (prev_target, self.target, self.target_v, a)
        } else {
            let v = self.brake_v;
            (self.krl_q, self.krl_q, v, [0.0; JOINTS])
        };
        self.integrate(&from, &to, &v_d, &a_d);
        self.stats
            .record_state(self.state == FRI_STATE_CMD, self.quality.raw());
        if self.moving_since.is_none()
            && self.state == FRI_STATE_CMD
            && self.arm.qd.iter().any(|v| v.abs() > MOVING_RADPS)
        {
            self.moving_since = Some(self.cycle);
        }
        self.cycle += 1;
        self.seq = self.seq.wrapping_add(1);
        self.apply_events();
    }

    /// The fault events of the new cycle: one-shots act now, the others on its MSR.
    fn apply_events(&mut self) {
        let before = self.effects;
        self.effects = self.faults.events_at(self.cycle, self.moving_since);
        if !self.effects.any() {
            return;
        }
        let fx = self.effects;
        if fx.monitor_mode {
            self.drop_to_mon(DropReason::Injected);
        }
        if fx.drives_off_begins {
            self.drop_to_mon(DropReason::DrivesOff);
            self.event("drives_off", json!({}));
        }
        if let Some(back) = fx.sequence_reset {
            // a fresh FRI session: monitor mode, a counter that starts again behind, new time
            self.drop_to_mon(DropReason::SessionReset);
            self.seq = self.seq.wrapping_sub(back);
            self.timestamp_origin = self.cycle;
            self.event("sequence_reset", json!({"seq": self.seq, "back": back}));
        }
        if let Some(f) = fx.nan
            && before.nan != fx.nan
        {
            self.event("nan_field", json!({"field": format!("{f:?}")}));
        }
        if fx.foreign_port && !before.foreign_port {
            self.event("foreign_port", json!({}));
        }
    }

    fn poll_krl(&mut self, braking: bool) {
        let action = self.krl.poll(&self.remote_krl, self.state);
        match action {
            KrlAction::None => {}
            KrlAction::Start { strategy } => {
                if !braking
                    && !self.effects.drives_off
                    && self.quality >= self.qcfg.start_min_quality
                {
                    self.fri_start(strategy);
                }
            }
            KrlAction::Stop => self.drop_to_mon(DropReason::Requested),
            KrlAction::Close => {
                if self.state == FRI_STATE_CMD {
                    self.drop_to_mon(DropReason::Requested);
                }
                self.state = FRI_STATE_OFF;
                self.event("fri_close", json!({}));
            }
        }
    }

    fn integrate(
        &mut self,
        from: &[f64; JOINTS],
        to: &[f64; JOINTS],
        v: &[f64; JOINTS],
        a: &[f64; JOINTS],
    ) {
        let n = (self.kcfg.substeps as f64).max((self.period_s / 0.00025).ceil()) as usize;
        let dt = self.period_s / n as f64;
        let mode = if self.strategy == 10 {
            DriveMode::Position
        } else {
            DriveMode::Impedance
        };
        let mut target = DriveTarget {
            mode,
            q_rad: *from,
            qd_radps: *v,
            qdd_radps2: *a,
            stiffness: self.stiffness,
            damping: self.damping,
            add_trq_nm: self.add_trq,
        };
        for s in 1..=n {
            let f = s as f64 / n as f64;
            for j in 0..JOINTS {
                target.q_rad[j] = from[j] + (to[j] - from[j]) * f;
            }
            let tau_ext = self.external_torques((self.cycle as f64 + f) * self.period_s);
            self.arm.step(
                &target,
                &self.kcfg.joint_inertia_kgm2,
                self.kcfg.position_bandwidth_radps,
                &tau_ext,
                dt,
            );
        }
        self.refresh_kinematics();
    }

    fn external_torques(&mut self, t_s: f64) -> [f64; JOINTS] {
        if self.contacts.is_empty() {
            self.arm.ext_wrench_tcp = [0.0; 6];
            return [0.0; JOINTS];
        }
        let q = self.arm.q;
        let qd = self.arm.qd;
        let flange = self.arm_model.fk_flange(&q);
        let tool = flange * self.flange_to_tool;
        let jac = self.arm_model.jacobian_tool(&q);
        let qdv = nalgebra::SVector::<f64, 7>::from_row_slice(&qd);
        let tw = jac * qdv;
        let st = ContactState {
            robot_time_s: t_s,
            q_rad: &q,
            qd_radps: &qd,
            t_base_tool: &tool,
            t_base_flange: &flange,
            tcp_vel_mps: Vector3::new(tw[0], tw[1], tw[2]),
            tool_angvel_radps: Vector3::new(tw[3], tw[4], tw[5]),
        };
        let p_tcp = tool.translation.vector;
        let mut f = Vector3::zeros();
        let mut m = Vector3::zeros();
        for c in self.contacts.iter_mut() {
            c.wrenches(&st, &mut |w: AppliedWrench| {
                f += w.force_n;
                m += w.moment_about(&p_tcp);
            });
        }
        self.arm.ext_wrench_tcp = [f.x, f.y, f.z, m.x, m.y, m.z];
        let w = nalgebra::Vector6::new(f.x, f.y, f.z, m.x, m.y, m.z);
        let tau = jac.transpose() * w;
        std::array::from_fn(|j| tau[j])
    }

    /// What each contact model reports (intruders: when they appeared, their peak force).
    pub fn contact_stats(&self) -> serde_json::Value {
        serde_json::Value::Array(self.contacts.iter().filter_map(|c| c.report()).collect())
    }

    /// Whether the current quality would allow commanding.
    pub fn commanding_allowed(&self) -> bool {
        self.quality >= QualityLevel::Bad
    }

    /// Raw quality of the current MSR as the enum.
    pub fn quality_level(raw: u16) -> QualityLevel {
        quality_from_raw(raw)
    }
}

#[cfg(test)]
mod tests;
