//! The servo's per-cycle logic, free of sockets and threads: one call of [`ServoCore::cycle`] per
//! MSR turns the measurement and the queued commands into the CMD to send and the `RobotState`
//! to publish. Runs on the RT thread: no allocation, no locks, no logging, no system calls.
//!
//! Behaviour (DESIGN.md §5):
//! * **Mirror** (monitor mode, drives off, quality UNACCEPTABLE, after a quality-BAD stop): the
//!   CMD repeats the KRC's command `cmdJntPos + cmdJntPosFriOffset` (fri-1x.md §5 item 9) and any
//!   running motion is aborted at once (the KRC owns the stop).
//! * **Command** (state CMD, drives on, quality ≥ OK to enter, ≥ BAD to stay): executes the active
//!   trajectory. Its time runs at `time_scale · T` per cycle; the TCP speed override lowers the
//!   scale when the measured Jacobian says the TCP would be faster than the limit; a smooth stop
//!   (Stop/Hold, expiry, force guard, quality BAD) ramps the scale to zero with the joint
//!   deceleration limits, so the arm stops *on the path*. A trajectory that ends moving without an
//!   `Append` in time is braked along its final tangent.
//! * **Stops and latched faults** (`robot/stop`, [`StopSource`]): applied before anything is taken
//!   from the command ring in the same cycle. `Stop` = the smooth stop above (appended
//!   trajectories discarded) and the latched fault `STOP_REQUESTED`: while it is latched every
//!   `Trajectory`/`Append` is rejected whole (`StopLatched`). `Hold` = the smooth stop without a
//!   latch. `AckFaults` clears every latched fault bit; it is the only thing that does (an
//!   accepted trajectory clears just the outcome bits of the previous motion: expired, guard,
//!   quality BAD). A `Stop` and an `AckFaults` in the same cycle leave the stop latched.
//! * **Input fails closed** ([`crate::input`]): an MSR with a non-finite or out-of-range field the
//!   servo uses (the period too: ±10 % of `fri.period_s`) changes no mode and no measurement; a
//!   running motion stops smoothly (`BAD_MSR`), a guarded one trips its guard. The TCP speed
//!   override never runs on such an MSR (the stop follows the validated path).
//! * **Contact monitor** on every motion: the external TCP force and joint torques minus the
//!   declared payload's (`MotionCommand::payload_kg`) above `servo.collision_force_n` /
//!   `collision_joint_torque_nm` stop the motion with the guard deceleration (`COLLISION`). The
//!   force guard looks at the same payload-compensated force.
//! * `BAD_MSR` and `COLLISION` latch like `STOP_REQUESTED`: trajectories are rejected
//!   (`FaultLatched`) until `AckFaults`. Every lease is capped at `servo.lease_max_s` from the
//!   robot time the command arrived.
//! * A KRC sequence counter that jumps back and continues from there for [`RESET_RUN`] MSRs (or
//!   leaps ahead by [`RESET_JUMP`]) is a fresh session: the motion is aborted as for a lost
//!   command mode.
//! * A final filter clamps every commanded position into the limits minus the margin and every
//!   step to the velocity limit (and latches `SAFETY_CLAMP` if it ever had to). Command mode
//!   starts only while the KRC's own command is finite and inside that range (else the servo
//!   keeps mirroring), and its first step is measured from that command.
//!
//! [`ServoCore::cycle`] reads as its steps: sequence check → input check → take the measurement
//! → contact forces → command or mirror → stop requests and commands → watch the motion (input,
//! guard, contact) → advance the motion → safety filter → CMD → state.

#![allow(clippy::needless_range_loop)] // joint-indexed loops over several arrays read clearer

use crate::input::{self, InputLimits};
use crate::krl;
use rt_config::{ControlMode, KrlConvention};
use shared_types::fri::{
    Cmd, FRI_CMD_JNTDAMP, FRI_CMD_JNTPOS, FRI_CMD_JNTSTIFF, FRI_CMD_JNTTRQ, FRI_QUALITY_BAD,
    FRI_QUALITY_OK, FRI_STATE_CMD, Msr,
};
use shared_types::kinematics::{JOINTS, JointVector, Lbr4};
use shared_types::motion::{Knot, MAX_KNOTS, MotionCommand, MotionKind, guard_axis, guard_frame};
use shared_types::state::{
    RobotState, collision_kind, fault, motion_result, servo_mode, stop_cause,
};
use shared_types::stop::StopKind;
use shared_types::trajectory::{RejectReason, StartState, TrajectoryLimits, check_start, sample};

/// Appended trajectories the RT thread can hold beyond the active one.
pub const MAX_PENDING: usize = 4;
/// Commands looked at per cycle (at most one of them carrying knots).
const COMMANDS_PER_CYCLE: usize = 4;
/// TCP-speed override look-ahead times along the trajectory, s (nominal time).
const LOOKAHEAD_S: [f64; 4] = [0.0, 0.05, 0.1, 0.2];
/// Velocity below which a trajectory end counts as "at rest", rad/s.
const REST_RADPS: f64 = 1e-6;
/// Consecutive MSRs continuing a sequence behind the current one that make it a reset.
pub const RESET_RUN: u32 = 3;
/// A forward jump of the sequence counter this large is a reset too (a lost stretch this long
/// would have cost the session anyway).
pub const RESET_JUMP: i16 = 1000;

/// An entry of the helper → RT ring: the command and the helper's shape verdict.
#[derive(Clone, Copy, Default)]
pub struct QueuedCommand {
    /// The command as received.
    pub cmd: MotionCommand,
    /// 0 = the shape is valid (or the command carries no knots), else a `RejectReason` code.
    pub shape: u32,
    /// CLOCK_MONOTONIC when the helper received it, ns.
    pub received_wall_ns: u64,
}

/// Where the RT thread takes commands from (the SPSC ring, or a queue in tests).
pub trait CommandSource {
    /// Oldest entry.
    fn peek(&self) -> Option<&QueuedCommand>;
    /// Drops the oldest entry.
    fn pop(&mut self);
}

impl CommandSource for crate::spsc::Consumer<QueuedCommand> {
    fn peek(&self) -> Option<&QueuedCommand> {
        crate::spsc::Consumer::peek(self)
    }
    fn pop(&mut self) {
        crate::spsc::Consumer::pop(self)
    }
}

impl CommandSource for std::collections::VecDeque<QueuedCommand> {
    fn peek(&self) -> Option<&QueuedCommand> {
        self.front()
    }
    fn pop(&mut self) {
        self.pop_front();
    }
}

/// `robot/stop` requests pending for the RT thread: the set of kinds that arrived since the last
/// take (requests of one kind coalesce) and the count of requests received since the start.
/// Also the test fake of a [`StopSource`]: [`post`](Self::post) a kind, pass it to
/// [`ServoCore::cycle`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StopRequests {
    kinds: u32,
    received: u64,
}

impl StopRequests {
    /// The bit of `kind` in the set.
    pub fn bit(kind: StopKind) -> u32 {
        1 << kind.code()
    }
    /// A set from its raw parts (the lock-free mailbox's atomics).
    pub fn from_raw(kinds: u32, received: u64) -> Self {
        Self { kinds, received }
    }
    /// Adds a request of `kind`.
    pub fn post(&mut self, kind: StopKind) {
        self.kinds |= Self::bit(kind);
        self.received += 1;
    }
    /// True when a request of `kind` is pending.
    pub fn contains(&self, kind: StopKind) -> bool {
        self.kinds & Self::bit(kind) != 0
    }
    /// True when nothing is pending.
    pub fn is_empty(&self) -> bool {
        self.kinds == 0
    }
    /// Requests received since the start (pending or not).
    pub fn received(&self) -> u64 {
        self.received
    }
}

/// Where the RT thread takes `robot/stop` requests from (the mailbox, or a [`StopRequests`] in
/// tests).
pub trait StopSource {
    /// The pending set; empties it.
    fn take(&mut self) -> StopRequests;
}

impl StopSource for StopRequests {
    fn take(&mut self) -> StopRequests {
        let r = *self;
        self.kinds = 0;
        r
    }
}

/// Servo parameters (from `rt_config::Config`).
#[derive(Debug, Clone, PartialEq)]
pub struct ServoParams {
    /// Period used until the MSR says otherwise, s.
    pub default_period_s: f64,
    /// Limits trajectories are checked against and the final filter uses.
    pub limits: TrajectoryLimits,
    /// Deceleration of smooth stops, rad/s².
    pub stop_decel_radps2: JointVector,
    /// Deceleration of force-guard stops, rad/s².
    pub guard_decel_radps2: JointVector,
    /// Control strategy.
    pub control_mode: ControlMode,
    /// Joint stiffness (joint impedance), Nm/rad.
    pub stiffness_nm_per_rad: f32,
    /// Joint damping (joint impedance), normalised.
    pub damping: f32,
    /// KRL handshake convention.
    pub krl: KrlConvention,
    /// Ask for command mode.
    pub request_command_mode: bool,
    /// estExtTcpFT is in the tool frame (else base frame).
    pub ext_wrench_in_tool: bool,
    /// The arm with the cell's tool: TCP speed of trajectory samples ahead of the measured
    /// state, where the measured Jacobian no longer applies, and the payload's joint torques.
    pub kin: Lbr4,
    /// Contact monitor: payload-compensated external TCP force limit, N.
    pub collision_force_n: f64,
    /// Contact monitor: payload-compensated external joint torque limits, Nm.
    pub collision_joint_torque_nm: JointVector,
    /// Longest lease granted, ns of robot time.
    pub lease_max_ns: u64,
    /// Gravity in the base frame, m/s² (the payload's weight is `payload_kg` times this).
    pub g_base_mps2: [f64; 3],
}

impl ServoParams {
    /// Parameters from the configuration.
    pub fn from_config(cfg: &rt_config::Config) -> Self {
        let l = &cfg.limits;
        let s = &cfg.servo;
        let mut limits = TrajectoryLimits::lbr4_default();
        limits.position_margin_rad = l.joint_margin_rad;
        limits.qd_max_radps = l.qd_max_radps;
        limits.qdd_max_radps2 = l.qdd_max_radps2;
        limits.tcp_speed_max_mps = l.tcp_speed_max_mps;
        limits.start_tolerance_rad = s.start_tolerance_rad;
        limits.start_velocity_tolerance_radps = s.start_velocity_tolerance_radps;
        Self {
            default_period_s: cfg.fri.period_s,
            limits,
            stop_decel_radps2: l.qdd_max_radps2.map(|a| a * s.stop_decel_fraction),
            guard_decel_radps2: l.qdd_max_radps2.map(|a| a * s.guard_decel_fraction),
            control_mode: s.control_mode,
            stiffness_nm_per_rad: s.joint_stiffness_nm_per_rad as f32,
            damping: s.joint_damping as f32,
            krl: cfg.fri.krl_convention,
            request_command_mode: s.request_command_mode,
            ext_wrench_in_tool: s.ext_wrench_frame == rt_config::WrenchFrame::Tool,
            kin: cfg.arm(),
            collision_force_n: s.collision_force_n,
            collision_joint_torque_nm: s.collision_joint_torque_nm,
            lease_max_ns: (s.lease_max_s * 1e9).round() as u64,
            g_base_mps2: {
                let g = cfg.cell.t_world_base.isometry().rotation.inverse()
                    * nalgebra::Vector3::new(0.0, 0.0, -9.81);
                [g.x, g.y, g.z]
            },
        }
    }

    fn input_limits(&self) -> InputLimits {
        InputLimits {
            period_s: self.default_period_s,
        }
    }
}

/// The external load of one cycle, payload-compensated (what the guard and the contact monitor
/// look at).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Contact {
    /// External TCP force minus the payload's weight, tool frame, N.
    f_tool: [f64; 3],
    /// ... in the base frame, N.
    f_base: [f64; 3],
    /// External joint torques minus the payload's, Nm.
    tau_nm: JointVector,
}

/// The sequence counter's verdict on an MSR.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Sequence {
    /// The next MSR, `elapsed` periods after the previous one (lost MSRs still cost time).
    Next { elapsed: u64 },
    /// A duplicate or late MSR.
    Stale,
    /// A fresh session's counter.
    Reset,
}

/// `v ≥ limit`, and true for a NaN: an unknown force never reads as below a threshold.
fn reaches(v: f64, limit: f64) -> bool {
    v >= limit || v.is_nan()
}

/// `v > limit`, and true for a NaN.
fn exceeds(v: f64, limit: f64) -> bool {
    v > limit || v.is_nan()
}

fn norm3(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Idle,
    Running,
    /// Ramping the time scale to 0.
    Stopping {
        cause: u32,
        guard: bool,
        decel: JointVector,
    },
    /// Braking along the final tangent (trajectory ended while moving).
    Braking {
        cause: u32,
        dv: JointVector,
    },
}

/// The servo's cycle state machine.
pub struct ServoCore {
    p: ServoParams,
    /// Trajectory buffers: `chain` indexes into these.
    slots: Box<[MotionCommand]>,
    /// Slot indices of the chain: `chain[chain_head]` is active, then the pending appends.
    chain: [usize; MAX_PENDING + 1],
    chain_head: usize,
    chain_len: usize,
    /// Last knot of the chain's last trajectory (what an Append must start at).
    chain_end: Knot,
    phase: Phase,
    tau_s: f64,
    scale: f64,
    hint: usize,
    q_cmd: JointVector,
    qd_cmd: JointVector,
    q_out_prev: JointVector,
    have_out_prev: bool,
    bad_latch: bool,
    /// The last MSR passed the input check: only then is command mode requested anew (a
    /// servo in command mode keeps requesting it, so a bad MSR mid-motion is its smooth stop).
    input_ok: bool,
    /// A good MSR was seen: `q_krc_cmd_rad` holds a real KRC command.
    measured: bool,
    shutting_down: bool,
    send_seq: u16,
    last_msr_seq: Option<u16>,
    /// A run of MSRs behind the current sequence: its newest counter and length.
    reset_candidate: Option<(u16, u32)>,
    /// The declared payload of the active (or last) motion: kg, centre in the tool frame, m.
    payload: (f64, [f64; 3]),
    state: RobotState,
    cmd: Cmd,
}

fn copy_command(dst: &mut MotionCommand, src: &MotionCommand) {
    let n = (src.n_knots as usize).min(MAX_KNOTS);
    dst.id = src.id;
    dst.kind = src.kind;
    dst.n_knots = n as u32;
    dst.ref_id = src.ref_id;
    dst.valid_until_robot_time_ns = src.valid_until_robot_time_ns;
    dst.stamp_robot_time_ns = src.stamp_robot_time_ns;
    dst.stamp_wall_ns = src.stamp_wall_ns;
    dst.has_qdd = src.has_qdd;
    dst.guard = src.guard;
    dst.limits = src.limits;
    dst.payload_kg = src.payload_kg;
    dst.payload_com_tool_m = src.payload_com_tool_m;
    dst.knots[..n].copy_from_slice(&src.knots[..n]);
}

impl ServoCore {
    /// A core; allocates its trajectory buffers here (never later).
    pub fn new(p: ServoParams) -> Self {
        let slots: Box<[MotionCommand]> = (0..MAX_PENDING + 1)
            .map(|_| MotionCommand::default())
            .collect();
        let state = RobotState {
            period_s: p.default_period_s,
            ..RobotState::default()
        };
        Self {
            p,
            slots,
            chain: [0; MAX_PENDING + 1],
            chain_head: 0,
            chain_len: 0,
            chain_end: Knot::default(),
            phase: Phase::Idle,
            tau_s: 0.0,
            scale: 1.0,
            hint: 0,
            q_cmd: [0.0; JOINTS],
            qd_cmd: [0.0; JOINTS],
            q_out_prev: [0.0; JOINTS],
            have_out_prev: false,
            bad_latch: false,
            input_ok: false,
            measured: false,
            shutting_down: false,
            send_seq: 0,
            last_msr_seq: None,
            reset_candidate: None,
            payload: (0.0, [0.0; 3]),
            state,
            cmd: Cmd::default(),
        }
    }

    /// The state of the last cycle.
    pub fn state(&self) -> &RobotState {
        &self.state
    }
    /// Mutable state (the runtime fills its statistics fields).
    pub fn state_mut(&mut self) -> &mut RobotState {
        &mut self.state
    }
    /// Parameters.
    pub fn params(&self) -> &ServoParams {
        &self.p
    }

    /// Begins an orderly shutdown: a running motion stops smoothly, then command mode is released.
    pub fn request_shutdown(&mut self) {
        if !self.shutting_down {
            self.shutting_down = true;
            self.begin_stop(stop_cause::STOP_COMMAND, false);
        }
    }
    /// True once shutdown was requested, nothing moves and the KRC is out of command mode.
    pub fn shutdown_complete(&self) -> bool {
        self.shutting_down
            && self.phase == Phase::Idle
            && self.state.fri_state != FRI_STATE_CMD as u32
    }

    fn moving(&self) -> bool {
        self.phase != Phase::Idle
    }

    fn active(&self) -> &MotionCommand {
        &self.slots[self.chain[self.chain_head]]
    }

    fn clear_pending(&mut self) {
        self.chain_len = self.chain_len.min(1);
        self.state.chain_last_id = 0;
    }

    fn reject(&mut self, id: u64, r: RejectReason, knots: bool) {
        self.state.reject_reason = r.code();
        self.state.rejected_id = id;
        self.state.stats.commands_rejected += 1;
        self.state.faults |= fault::COMMAND_REJECTED;
        if r == RejectReason::QueueFull {
            self.state.faults |= fault::QUEUE_FULL;
        }
        if knots && !self.moving() {
            self.state.result = motion_result::REJECTED;
            self.state.result_id = id;
        }
    }

    /// A smooth stop with the stop deceleration, or the guard's (`guard`: it then ends as
    /// `GUARD_TRIGGERED`).
    fn begin_stop(&mut self, cause: u32, guard: bool) {
        let decel = if guard {
            self.p.guard_decel_radps2
        } else {
            self.p.stop_decel_radps2
        };
        self.begin_stop_with(cause, guard, decel);
    }

    fn begin_stop_with(&mut self, cause: u32, guard: bool, decel: JointVector) {
        match self.phase {
            Phase::Running => {
                self.phase = Phase::Stopping {
                    cause,
                    guard,
                    decel,
                };
                self.state.result = motion_result::STOPPING;
                self.state.stop_cause = cause;
                self.clear_pending();
            }
            Phase::Stopping { .. } | Phase::Braking { .. } => self.clear_pending(),
            Phase::Idle => {}
        }
    }

    fn abort(&mut self, cause: u32) {
        if self.moving() {
            self.state.result = motion_result::ABORTED;
            self.state.stop_cause = cause;
            self.state.faults |= if cause == stop_cause::DRIVES_OFF {
                fault::DRIVES
            } else {
                fault::COMMAND_MODE_LOST
            };
        }
        self.phase = Phase::Idle;
        self.chain_len = 0;
        self.state.chain_last_id = 0;
        self.state.active_id = 0;
        self.scale = 1.0;
    }

    fn free_slot(&self) -> Option<usize> {
        (0..self.slots.len()).find(|s| {
            !(0..self.chain_len).any(|i| self.chain[(self.chain_head + i) % self.chain.len()] == *s)
        })
    }

    fn activate_from(&mut self, qc: &QueuedCommand, as_append: bool) {
        // the chain becomes [new] (Trajectory) or continues (Append while idle at the chain end)
        let slot = if as_append || self.chain_len == 0 {
            self.free_slot().unwrap_or(0)
        } else {
            // replace: reuse a slot that is not the active one if possible
            self.free_slot().unwrap_or(self.chain[self.chain_head])
        };
        copy_command(&mut self.slots[slot], &qc.cmd);
        self.chain_head = 0;
        self.chain[0] = slot;
        self.chain_len = 1;
        self.tau_s = 0.0;
        self.scale = 1.0;
        self.hint = 0;
        self.phase = Phase::Running;
        let lease = self.capped_lease(qc.cmd.valid_until_robot_time_ns);
        let c = &self.slots[slot];
        self.chain_end = c.knots()[c.knots().len() - 1];
        self.payload = (c.payload_kg, c.payload_com_tool_m);
        self.state.active_id = c.id;
        self.state.chain_last_id = c.id;
        self.state.result = motion_result::RUNNING;
        self.state.result_id = c.id;
        self.state.stop_cause = stop_cause::NONE;
        self.state.guard_triggered = 0;
        self.state.collision_kind = collision_kind::NONE;
        self.state.valid_until_robot_time_ns = if as_append {
            self.state.valid_until_robot_time_ns.max(lease)
        } else {
            lease
        };
        self.state.traj_duration_s = c.duration_s();
        self.state.faults &= !(fault::COMMAND_EXPIRED | fault::GUARD | fault::QUALITY_BAD);
    }

    /// A lease capped at `lease_max` from now.
    fn capped_lease(&self, valid_until_ns: u64) -> u64 {
        valid_until_ns.min(self.state.robot_time_ns.saturating_add(self.p.lease_max_ns))
    }

    fn in_chain(&self, id: u64) -> bool {
        (0..self.chain_len)
            .any(|i| self.slots[self.chain[(self.chain_head + i) % self.chain.len()]].id == id)
    }

    /// The reason a blocking fault rejects trajectories now, if one is latched (until
    /// `AckFaults`).
    fn latched_block(&self) -> Option<RejectReason> {
        let f = self.state.faults;
        if f & fault::STOP_REQUESTED != 0 {
            Some(RejectReason::StopLatched)
        } else if f & fault::BLOCKING != 0 {
            Some(RejectReason::FaultLatched)
        } else {
            None
        }
    }

    /// Applies the `robot/stop` requests that arrived since the last take: `AckFaults` first,
    /// then `Stop` (which latches) or else `Hold`, so a Stop and an AckFaults of the same cycle
    /// leave the stop latched.
    fn apply_stop_requests(&mut self, stops: &mut impl StopSource) {
        let r = stops.take();
        self.state.stats.stop_requests = r.received();
        if r.contains(StopKind::AckFaults) {
            self.state.faults = 0;
        }
        let cause = if r.contains(StopKind::Stop) {
            self.state.faults |= fault::STOP_REQUESTED;
            stop_cause::STOP_COMMAND
        } else if r.contains(StopKind::Hold) {
            stop_cause::HOLD_COMMAND
        } else {
            return;
        };
        self.begin_stop(cause, false);
        self.state.stats.last_stop_robot_time_ns = self.state.robot_time_ns;
    }

    /// Takes up to [`COMMANDS_PER_CYCLE`] commands from the ring (at most one carrying knots).
    /// Before each one the pending stop requests are applied, *after* the ring was peeked: a stop
    /// the helper posted before it queued the command is then always applied first.
    fn take_commands(
        &mut self,
        stops: &mut impl StopSource,
        src: &mut impl CommandSource,
        accepting: bool,
    ) {
        for _ in 0..COMMANDS_PER_CYCLE {
            let next = src.peek();
            self.apply_stop_requests(stops);
            let Some(qc) = next else { break };
            let carried_knots = self.apply_command(qc, accepting);
            src.pop();
            if carried_knots {
                break;
            }
        }
    }

    /// One command; returns true when it carried knots (copied or checked: the cycle's budget).
    fn apply_command(&mut self, qc: &QueuedCommand, accepting: bool) -> bool {
        self.state.stats.commands_received += 1;
        let id = qc.cmd.id;
        match qc.cmd.kind() {
            Err(_) => self.reject(id, RejectReason::UnknownKind, false),
            Ok(MotionKind::Trajectory) => {
                self.accept_trajectory(qc, accepting);
                return true;
            }
            Ok(MotionKind::Append { follows_id }) => {
                self.accept_append(qc, follows_id, accepting);
                return true;
            }
            Ok(MotionKind::Hold) => self.begin_stop(stop_cause::HOLD_COMMAND, false),
            // clears no fault: only AckFaults on robot/stop does
            Ok(MotionKind::Stop) => self.begin_stop(stop_cause::STOP_COMMAND, false),
            Ok(MotionKind::KeepAlive { id: motion }) => {
                if self.phase == Phase::Running && self.in_chain(motion) {
                    let lease = self.capped_lease(qc.cmd.valid_until_robot_time_ns);
                    self.state.valid_until_robot_time_ns =
                        self.state.valid_until_robot_time_ns.max(lease);
                }
            }
        }
        false
    }

    /// The checks every command with knots passes before its start is looked at.
    fn admission(&self, qc: &QueuedCommand, accepting: bool) -> Result<(), RejectReason> {
        if let Some(r) = self.latched_block() {
            return Err(r);
        }
        if let Some(r) = RejectReason::from_code(qc.shape) {
            return Err(r);
        }
        if !accepting {
            return Err(RejectReason::NotCommanding);
        }
        if qc.cmd.valid_until_robot_time_ns <= self.state.robot_time_ns {
            return Err(RejectReason::Expired);
        }
        Ok(())
    }

    fn accept_trajectory(&mut self, qc: &QueuedCommand, accepting: bool) {
        let start = StartState {
            q_rad: self.q_cmd,
            qd_radps: self.qd_cmd,
        };
        let verdict = self
            .admission(qc, accepting)
            .and_then(|()| check_start(&qc.cmd, &start, &self.p.limits).map_err(|r| r.reason));
        match verdict {
            Ok(()) => self.activate_from(qc, false),
            Err(r) => self.reject(qc.cmd.id, r, true),
        }
    }

    fn accept_append(&mut self, qc: &QueuedCommand, follows_id: u64, accepting: bool) {
        let id = qc.cmd.id;
        let start = StartState {
            q_rad: self.chain_end.q_rad,
            qd_radps: self.chain_end.qd_radps,
        };
        let chain_ok = follows_id != 0 && follows_id == self.state.chain_last_id;
        let verdict = self.admission(qc, accepting).and_then(|()| {
            if !chain_ok {
                return Err(RejectReason::AppendMismatch);
            }
            check_start(&qc.cmd, &start, &self.p.limits).map_err(|r| r.reason)
        });
        if let Err(r) = verdict {
            return self.reject(id, r, true);
        }
        match self.phase {
            Phase::Idle => {
                // the chain finished at rest at its last knot: continue from there
                let at_end = StartState {
                    q_rad: self.q_cmd,
                    qd_radps: self.qd_cmd,
                };
                match check_start(&qc.cmd, &at_end, &self.p.limits) {
                    Ok(()) => self.activate_from(qc, true),
                    Err(r) => self.reject(id, r.reason, true),
                }
            }
            Phase::Running => self.queue_append(qc),
            Phase::Stopping { .. } | Phase::Braking { .. } => {
                self.reject(id, RejectReason::AppendMismatch, true)
            }
        }
    }

    fn queue_append(&mut self, qc: &QueuedCommand) {
        let Some(slot) = self
            .free_slot()
            .filter(|_| self.chain_len < self.chain.len())
        else {
            return self.reject(qc.cmd.id, RejectReason::QueueFull, true);
        };
        copy_command(&mut self.slots[slot], &qc.cmd);
        let pos = (self.chain_head + self.chain_len) % self.chain.len();
        self.chain[pos] = slot;
        self.chain_len += 1;
        let lease = self.capped_lease(qc.cmd.valid_until_robot_time_ns);
        let c = &self.slots[slot];
        self.chain_end = c.knots()[c.knots().len() - 1];
        self.state.chain_last_id = c.id;
        self.state.valid_until_robot_time_ns = self.state.valid_until_robot_time_ns.max(lease);
    }

    /// Linear TCP speed of joint velocity `qd` by the MSR's Jacobian (rows X, Y, Z first).
    fn tcp_speed(msr: &Msr, qd: &JointVector) -> f64 {
        let j = &msr.data.jacobian;
        let mut v2 = 0.0;
        for r in 0..3 {
            let mut v = 0.0;
            for (c, q) in qd.iter().enumerate() {
                v += j[r * JOINTS + c] as f64 * q;
            }
            v2 += v * v;
        }
        v2.sqrt()
    }

    /// External force (tool frame, base frame) from estExtTcpFT (in the configured frame) and
    /// the msrCartPos rotation R (base ← tool).
    fn ext_force(msr: &Msr, in_tool: bool) -> ([f64; 3], [f64; 3]) {
        let ft = &msr.data.est_ext_tcp_ft;
        let f = [ft[0] as f64, ft[1] as f64, ft[2] as f64];
        let m = &msr.data.msr_cart_pos;
        let mut other = [0.0; 3];
        if in_tool {
            for (r, o) in other.iter_mut().enumerate() {
                *o = (0..3).map(|c| m[r * 4 + c] as f64 * f[c]).sum();
            }
            (f, other)
        } else {
            for (c, o) in other.iter_mut().enumerate() {
                *o = (0..3).map(|r| m[r * 4 + c] as f64 * f[r]).sum();
            }
            (other, f)
        }
    }

    /// The external load of an MSR that passed the input check, also into the state.
    fn contact_of(&mut self, msr: &Msr) -> Contact {
        let (f_tool, f_base) = Self::ext_force(msr, self.p.ext_wrench_in_tool);
        let c = self.contact(msr, &f_tool, &f_base);
        self.state.ext_force_base_n = f_base;
        self.state.contact_force_n = norm3(&c.f_base);
        c
    }

    /// The cycle's load as the guard and the contact monitor see it: the external TCP force and
    /// joint torques minus those of the declared payload's weight.
    fn contact(&self, msr: &Msr, f_tool: &[f64; 3], f_base: &[f64; 3]) -> Contact {
        let (mass, com_tool) = self.payload;
        let w = self.p.g_base_mps2.map(|g| g * mass);
        let m = &msr.data.msr_cart_pos; // rotation base ← tool in its 3×3 part
        let mut c = Contact::default();
        for i in 0..3 {
            c.f_base[i] = f_base[i] - w[i];
            let w_tool: f64 = (0..3).map(|r| m[r * 4 + i] as f64 * w[r]).sum();
            c.f_tool[i] = f_tool[i] - w_tool;
        }
        for j in 0..JOINTS {
            c.tau_nm[j] = msr.data.est_ext_jnt_trq[j] as f64;
        }
        if mass > 0.0 {
            // τ = Jᵀ·[W; r × W] with the weight W at the payload's centre r (from the TCP)
            let r: [f64; 3] =
                std::array::from_fn(|i| (0..3).map(|k| m[i * 4 + k] as f64 * com_tool[k]).sum());
            let moment = [
                r[1] * w[2] - r[2] * w[1],
                r[2] * w[0] - r[0] * w[2],
                r[0] * w[1] - r[1] * w[0],
            ];
            let q: JointVector = std::array::from_fn(|j| msr.data.msr_jnt_pos[j] as f64);
            let jac = self.p.kin.jacobian_tool(&q);
            for j in 0..JOINTS {
                let mut t = 0.0;
                for k in 0..3 {
                    t += jac[(k, j)] * w[k] + jac[(k + 3, j)] * moment[k];
                }
                c.tau_nm[j] -= t;
            }
        }
        c
    }

    /// The guarded component of the contact force, when the active motion has a guard.
    fn guard_value(&self, c: &Contact) -> Option<f64> {
        let g = &self.active().guard;
        if g.enabled == 0 {
            return None;
        }
        let f = if g.frame == guard_frame::TOOL {
            &c.f_tool
        } else {
            &c.f_base
        };
        let v = match g.axis {
            guard_axis::X => f[0].abs(),
            guard_axis::Y => f[1].abs(),
            guard_axis::Z => f[2].abs(),
            _ => norm3(f),
        };
        Some(v)
    }

    fn guarded(&self) -> bool {
        self.phase == Phase::Running && self.active().guard.enabled != 0
    }

    /// Trips the guard: reports where (the last good measurement) and stops with the guard
    /// deceleration.
    fn trip_guard(&mut self, force_n: f64) {
        self.state.guard_triggered = 1;
        self.state.guard_force_n = force_n;
        self.state.guard_q_rad = self.state.q_msr_rad;
        self.state.guard_tcp_pos_m = self.state.tcp_msr_pos_m();
        self.state.faults |= fault::GUARD;
        self.begin_stop(stop_cause::GUARD, true);
    }

    /// The force guard of a running guarded motion (a force that is not below the threshold
    /// trips it; NaN never reads as below).
    fn check_guard(&mut self, c: &Contact) {
        if !self.guarded() {
            return;
        }
        if let Some(v) = self.guard_value(c)
            && reaches(v, self.active().guard.threshold_n)
        {
            self.trip_guard(v);
        }
    }

    /// A motion whose lease ran out stops smoothly.
    fn check_expiry(&mut self) {
        if self.phase == Phase::Running
            && self.state.robot_time_ns > self.state.valid_until_robot_time_ns
        {
            self.state.faults |= fault::COMMAND_EXPIRED;
            self.begin_stop(stop_cause::EXPIRED, false);
        }
    }

    /// An MSR the input check refused, while moving: the guard of a guarded motion trips (its
    /// force is unknown), any other motion stops smoothly; `BAD_MSR` latches either way.
    fn on_bad_msr(&mut self) {
        if !self.moving() {
            return;
        }
        self.state.faults |= fault::BAD_MSR;
        if self.guarded() {
            self.trip_guard(f64::NAN);
        } else {
            self.begin_stop(stop_cause::BAD_MSR, false);
        }
    }

    /// The contact monitor of every motion (running or stopping): a payload-compensated external
    /// TCP force above `collision_force_n`, or a joint torque above its limit, stops with the
    /// guard deceleration and latches `COLLISION`. Once per motion; a guard that already tripped
    /// owns its stop.
    fn watch_contact(&mut self, msr: &Msr, c: &Contact) {
        if !self.moving() || self.state.collision_kind != collision_kind::NONE {
            return;
        }
        if let Phase::Stopping { guard: true, .. } = self.phase {
            return;
        }
        let f = norm3(&c.f_base);
        let hit = if exceeds(f, self.p.collision_force_n) {
            Some((collision_kind::TCP_FORCE, 0, f))
        } else {
            (0..JOINTS)
                .find(|&j| exceeds(c.tau_nm[j].abs(), self.p.collision_joint_torque_nm[j]))
                .map(|j| (collision_kind::JOINT_TORQUE, j as u32, c.tau_nm[j].abs()))
        };
        let Some((kind, joint, value)) = hit else {
            return;
        };
        let m = &msr.data.msr_cart_pos;
        self.state.collision_kind = kind;
        self.state.collision_joint = joint;
        self.state.collision_value = value;
        self.state.collision_tcp_pos_m = [m[3] as f64, m[7] as f64, m[11] as f64];
        self.state.faults |= fault::COLLISION;
        match self.phase {
            Phase::Running => {
                self.begin_stop_with(stop_cause::COLLISION, false, self.p.guard_decel_radps2)
            }
            Phase::Stopping { decel, .. } => {
                // already stopping for another reason: as hard as a guard stop from here on
                let decel = std::array::from_fn(|j| decel[j].max(self.p.guard_decel_radps2[j]));
                self.phase = Phase::Stopping {
                    cause: stop_cause::COLLISION,
                    guard: false,
                    decel,
                };
                self.state.stop_cause = stop_cause::COLLISION;
            }
            Phase::Braking { .. } | Phase::Idle => {}
        }
    }

    fn advance(&mut self, msr: &Msr, period: f64) {
        match self.phase {
            Phase::Idle => {
                self.qd_cmd = [0.0; JOINTS];
            }
            Phase::Braking { cause, dv } => {
                let mut any = false;
                for j in 0..JOINTS {
                    let v0 = self.qd_cmd[j];
                    let mut v1 = v0 - dv[j];
                    if v0.signum() != v1.signum() || v0 == 0.0 {
                        v1 = 0.0;
                    }
                    any |= v1 != 0.0;
                    self.q_cmd[j] += 0.5 * (v0 + v1) * period;
                    self.qd_cmd[j] = v1;
                }
                if !any {
                    self.finish_stop(cause, false);
                }
            }
            Phase::Running | Phase::Stopping { .. } => self.follow(msr, period),
        }
    }

    fn finish_stop(&mut self, cause: u32, guard: bool) {
        self.phase = Phase::Idle;
        self.qd_cmd = [0.0; JOINTS];
        self.state.result = if guard {
            motion_result::GUARD_TRIGGERED
        } else {
            motion_result::STOPPED
        };
        self.state.stop_cause = cause;
        self.state.active_id = 0;
        self.chain_len = 0;
        self.state.chain_last_id = 0;
        self.scale = 1.0;
    }

    /// Follows the active trajectory one period: the TCP speed override while running (from
    /// the MSR's Jacobian: only ever called with an MSR that passed the input check while
    /// running, since a refused one stops the motion first), the scale ramp while stopping.
    fn follow(&mut self, msr: &Msr, period: f64) {
        let quintic = self.active().has_qdd != 0;
        let here = {
            let knots = self.active().knots();
            let mut h = self.hint;
            let s = sample(knots, quintic, self.tau_s, &mut h);
            self.hint = h;
            s
        };
        let a_lim = match self.phase {
            Phase::Stopping { decel, .. } => decel,
            _ => self.p.stop_decel_radps2,
        };
        // largest scale change per cycle that keeps ṡ·q' inside the deceleration limits
        let mut ds_max = f64::INFINITY;
        for j in 0..JOINTS {
            let d = here.qd_radps[j].abs();
            if d > 1e-12 {
                ds_max = ds_max.min(a_lim[j] / d * period);
            }
        }
        match self.phase {
            Phase::Stopping { .. } => {
                self.scale = (self.scale - ds_max).max(0.0);
            }
            _ => {
                // TCP speed override from the measured Jacobian, with look-ahead
                let limit = self
                    .p
                    .limits
                    .tightened(&self.active().limits)
                    .tcp_speed_max_mps;
                let mut target: f64 = 1.0;
                let mut h = self.hint;
                for la in LOOKAHEAD_S {
                    // Now: the measured Jacobian (the KRC's truth). Ahead: the model's Jacobian
                    // at the sampled joints, since J(q_now)·q̇(τ + la) is no TCP velocity at all
                    // where the Jacobian changes fast (blends, wrist turns).
                    let v = if la == 0.0 {
                        Self::tcp_speed(msr, &here.qd_radps)
                    } else {
                        let smp = sample(self.active().knots(), quintic, self.tau_s + la, &mut h);
                        self.p.kin.tcp_speed_mps(&smp.q_rad, &smp.qd_radps)
                    };
                    if v > 1e-9 {
                        target = target.min(0.98 * limit / v);
                    }
                }
                let target = target.clamp(0.0, 1.0);
                if target < self.scale {
                    // slow down within the deceleration limit, but never stay above the limit now
                    let now_limit = {
                        let v = Self::tcp_speed(msr, &here.qd_radps);
                        if v > 1e-9 { (limit / v).min(1.0) } else { 1.0 }
                    };
                    self.scale = (self.scale - ds_max).max(target).min(now_limit);
                } else {
                    self.scale = (self.scale + ds_max).min(target);
                }
                let overriding = self.scale < 1.0 - 1e-9;
                self.state.speed_override = overriding as u32;
                if overriding {
                    self.state.stats.speed_override_cycles += 1;
                }
            }
        }
        self.tau_s += self.scale * period;
        let dur = self.active().duration_s();
        if self.tau_s >= dur {
            if self.chain_len > 1 {
                // seamless switch to the appended trajectory
                self.tau_s -= dur;
                self.chain_head = (self.chain_head + 1) % self.chain.len();
                self.chain_len -= 1;
                self.hint = 0;
                let c = self.active();
                let (id, d) = (c.id, c.duration_s());
                self.payload = (c.payload_kg, c.payload_com_tool_m);
                self.state.active_id = id;
                self.state.result_id = id;
                self.state.traj_duration_s = d;
                self.tau_s = self.tau_s.min(d);
            } else {
                let last = *self.active().knots().last().unwrap_or(&Knot::default());
                self.q_cmd = last.q_rad;
                let moving_at_end = last.qd_radps.iter().any(|v| v.abs() > REST_RADPS);
                if moving_at_end && self.scale > 0.0 {
                    let v = last.qd_radps.map(|v| v * self.scale);
                    let t_stop = (0..JOINTS)
                        .map(|j| v[j].abs() / self.p.stop_decel_radps2[j])
                        .fold(period, f64::max);
                    let mut dv = [0.0; JOINTS];
                    for j in 0..JOINTS {
                        dv[j] = v[j] / t_stop * period;
                    }
                    self.qd_cmd = v;
                    let cause = match self.phase {
                        Phase::Stopping { cause, .. } => cause,
                        _ => stop_cause::STARVED,
                    };
                    self.phase = Phase::Braking { cause, dv };
                    self.state.result = motion_result::STOPPING;
                    self.state.stop_cause = cause;
                    self.state.chain_last_id = 0;
                } else {
                    self.qd_cmd = [0.0; JOINTS];
                    match self.phase {
                        Phase::Stopping { cause, guard, .. } => self.finish_stop(cause, guard),
                        _ => {
                            self.phase = Phase::Idle;
                            self.state.result = motion_result::FINISHED;
                            self.state.active_id = 0;
                            self.chain_len = 0;
                            // chain_last_id stays: an Append may still continue from rest
                        }
                    }
                }
                self.state.traj_time_s = dur;
                self.state.progress = 1.0;
                return;
            }
        }
        let quintic = self.active().has_qdd != 0;
        let mut h = self.hint;
        let smp = sample(self.active().knots(), quintic, self.tau_s, &mut h);
        self.hint = h;
        self.q_cmd = smp.q_rad;
        for j in 0..JOINTS {
            self.qd_cmd[j] = smp.qd_radps[j] * self.scale;
        }
        let d = self.active().duration_s();
        self.state.traj_time_s = self.tau_s;
        self.state.progress = if d > 0.0 {
            (self.tau_s / d).clamp(0.0, 1.0)
        } else {
            1.0
        };
        if let Phase::Stopping { cause, guard, .. } = self.phase
            && self.scale <= 0.0
        {
            self.finish_stop(cause, guard);
        }
    }

    /// One cycle: `msr` just arrived at `wall_ns`; returns the CMD to send back. The stop
    /// requests of `robot/stop` are applied before any command of `robot/motion` is acted on.
    pub fn cycle(
        &mut self,
        msr: &Msr,
        wall_ns: u64,
        stops: &mut impl StopSource,
        commands: &mut impl CommandSource,
    ) -> &Cmd {
        let elapsed = match self.check_sequence(msr) {
            Sequence::Stale => return self.repeat_last_cmd(msr),
            Sequence::Reset => {
                self.on_sequence_reset();
                1
            }
            Sequence::Next { elapsed } => elapsed,
        };
        let input = input::check_msr(msr, &self.p.input_limits());
        self.input_ok = input.is_ok();
        let period =
            input::period_of(msr, self.p.default_period_s).unwrap_or(self.p.default_period_s);
        let step_period = period * elapsed as f64;
        let krc_cmd = self.take_measurement(msr, wall_ns, period, step_period, input);
        let commanding = self.update_mode(msr, &krc_cmd, input.is_ok());
        let accepting = commanding
            && input.is_ok()
            && !self.bad_latch
            && !self.shutting_down
            && msr.intf.quality >= FRI_QUALITY_OK;
        self.take_commands(stops, commands, accepting);
        // (after the commands: a motion accepted now declares the payload to compensate)
        let contact = input.is_ok().then(|| self.contact_of(msr));
        if commanding {
            self.run_motion(msr, step_period, contact.as_ref());
        }
        let q_out = self.safety_filter(commanding, step_period);
        self.write_cmd(msr, &q_out);
        self.finish_state(msr, q_out, input.is_ok());
        &self.cmd
    }

    /// Sequence counter: stale for a duplicate or late (reordered) MSR, else the periods that
    /// passed (lost MSRs still cost robot time: the KRC extrapolated our command meanwhile). A
    /// counter behind ours that continues from there for [`RESET_RUN`] MSRs, or one that leaps
    /// [`RESET_JUMP`] ahead, is a fresh session.
    fn check_sequence(&mut self, msr: &Msr) -> Sequence {
        let seq = msr.head.send_seq_count;
        let Some(prev) = self.last_msr_seq else {
            self.last_msr_seq = Some(seq);
            return Sequence::Next { elapsed: 1 };
        };
        let d = seq.wrapping_sub(prev) as i16;
        if d >= RESET_JUMP {
            self.reset_candidate = None;
            self.last_msr_seq = Some(seq);
            return Sequence::Reset;
        }
        if d > 0 {
            self.reset_candidate = None;
            self.last_msr_seq = Some(seq);
            if d > 1 {
                self.state.stats.msr_gaps += 1;
            }
            return Sequence::Next {
                elapsed: (d as u64).min(10),
            };
        }
        if d < 0 {
            // behind us: a late MSR, or the first ones of a counter that started again
            let run = match self.reset_candidate {
                Some((last, n)) if seq == last.wrapping_add(1) => n + 1,
                _ => 1,
            };
            if run >= RESET_RUN {
                self.reset_candidate = None;
                self.last_msr_seq = Some(seq);
                return Sequence::Reset;
            }
            self.reset_candidate = Some((seq, run));
        }
        self.state.stats.stale_msrs += 1;
        Sequence::Stale
    }

    /// A fresh FRI session: whatever moved is aborted (the KRC's session, and with it our time
    /// base, changed), and command mode is entered again only from the KRC's own command.
    fn on_sequence_reset(&mut self) {
        self.state.stats.sequence_resets += 1;
        self.abort(stop_cause::SEQUENCE_RESET);
        self.state.servo_mode = servo_mode::MIRROR;
    }

    /// A stale MSR is answered with the last command unchanged.
    fn repeat_last_cmd(&mut self, msr: &Msr) -> &Cmd {
        self.send_seq = self.send_seq.wrapping_add(1);
        self.cmd.head.send_seq_count = self.send_seq;
        self.cmd.head.refl_seq_count = msr.head.send_seq_count;
        &self.cmd
    }

    /// Advances robot time and copies the MSR into the state; returns the KRC's own command
    /// (cmdJntPos + cmdJntPosFriOffset). An MSR the input check refused changes only the
    /// counters and `bad_msr_field`: the state keeps the last good measurement, and the KRC's
    /// command is the last one mirrored.
    fn take_measurement(
        &mut self,
        msr: &Msr,
        wall_ns: u64,
        period: f64,
        step_period: f64,
        input: Result<(), u32>,
    ) -> JointVector {
        let st = &mut self.state;
        st.cycle += 1;
        st.robot_time_ns += (step_period * 1e9).round() as u64;
        st.wall_time_ns = wall_ns;
        st.period_s = period;
        if let Err(field) = input {
            st.stats.bad_msrs += 1;
            st.bad_msr_field = field;
            if !self.measured {
                // nothing good seen yet: mirror the KRC's own command where it is finite
                // (never the zeros of an empty state), else the measured position
                let krc = |j: usize| {
                    msr.data.cmd_jnt_pos[j] as f64 + msr.data.cmd_jnt_pos_fri_offset[j] as f64
                };
                if (0..JOINTS).all(|j| krc(j).is_finite()) {
                    st.q_krc_cmd_rad = std::array::from_fn(krc);
                } else if msr.data.msr_jnt_pos.iter().all(|v| v.is_finite()) {
                    st.q_krc_cmd_rad = msr.data.msr_jnt_pos.map(f64::from);
                }
            }
            return st.q_krc_cmd_rad;
        }
        self.measured = true;
        st.krc_timestamp_s = msr.intf.timestamp as f64;
        st.fri_state = msr.intf.state as u32;
        st.fri_quality = msr.intf.quality as u32;
        st.drives_power = msr.robot.power as u32;
        st.control = msr.robot.control as u32;
        let mut krc_cmd = [0.0; JOINTS];
        for j in 0..JOINTS {
            krc_cmd[j] = msr.data.cmd_jnt_pos[j] as f64 + msr.data.cmd_jnt_pos_fri_offset[j] as f64;
            st.q_krc_cmd_rad[j] = krc_cmd[j];
            st.q_msr_rad[j] = msr.data.msr_jnt_pos[j] as f64;
            st.tau_msr_nm[j] = msr.data.msr_jnt_trq[j] as f64;
            st.tau_ext_nm[j] = msr.data.est_ext_jnt_trq[j] as f64;
        }
        for i in 0..12 {
            st.tcp_msr_pose[i] = msr.data.msr_cart_pos[i] as f64;
        }
        for i in 0..6 {
            st.ext_wrench_krc[i] = msr.data.est_ext_tcp_ft[i] as f64;
        }
        krc_cmd
    }

    /// Command or mirror: leaves command mode at once when the KRC no longer allows it (the KRC
    /// owns that stop), enters it when allowed; returns true while commanding. An MSR the input
    /// check refused decides nothing: the mode stays (a running motion then stops smoothly).
    fn update_mode(&mut self, msr: &Msr, krc_cmd: &JointVector, input_ok: bool) -> bool {
        if !input_ok {
            if self.state.servo_mode == servo_mode::WAITING {
                self.state.servo_mode = servo_mode::MIRROR;
                self.q_cmd = *krc_cmd;
            }
            return self.state.servo_mode == servo_mode::COMMAND;
        }
        let quality = msr.intf.quality;
        let drives_ok = msr.robot.power != 0 && msr.robot.error == 0;
        let in_cmd = msr.intf.state == FRI_STATE_CMD;
        let commandable = in_cmd && drives_ok && quality >= FRI_QUALITY_BAD;
        if self.state.servo_mode == servo_mode::COMMAND && !commandable {
            let cause = if !drives_ok {
                stop_cause::DRIVES_OFF
            } else if !in_cmd {
                stop_cause::MONITOR_MODE
            } else {
                stop_cause::QUALITY_UNACCEPTABLE
            };
            self.abort(cause);
            self.state.servo_mode = servo_mode::MIRROR;
        }
        if self.bad_latch && quality >= FRI_QUALITY_OK {
            self.bad_latch = false;
        }
        if self.state.servo_mode != servo_mode::COMMAND {
            if commandable
                && quality >= FRI_QUALITY_OK
                && !self.bad_latch
                && !self.shutting_down
                && self.inside_limits(krc_cmd)
            {
                self.state.servo_mode = servo_mode::COMMAND;
                // the first commanded step starts where the KRC stands, not at the last value
                // mirrored (which the KRC may have left since)
                self.q_out_prev = *krc_cmd;
                self.have_out_prev = true;
            } else {
                self.state.servo_mode = servo_mode::MIRROR;
            }
            // bumpless: start from (or keep following) the KRC's own command
            self.q_cmd = *krc_cmd;
            self.qd_cmd = [0.0; JOINTS];
            self.phase = Phase::Idle;
        }
        self.state.servo_mode == servo_mode::COMMAND
    }

    /// True when every joint of `q` is finite and inside the limits minus the margin: command mode
    /// starts only there, since the final filter could otherwise reach the allowed range only
    /// by a jump (or, for a non-finite value, not at all).
    fn inside_limits(&self, q: &JointVector) -> bool {
        let l = &self.p.limits;
        (0..JOINTS).all(|j| {
            q[j] >= l.q_min_rad[j] + l.position_margin_rad
                && q[j] <= l.q_max_rad[j] - l.position_margin_rad
        })
    }

    /// Watches the motion, then advances it: an MSR the input check refused or quality BAD stop
    /// smoothly (BAD then mirrors until quality is OK again); the guard and the contact monitor
    /// look at the payload-compensated load; an expired lease stops.
    fn run_motion(&mut self, msr: &Msr, step_period: f64, contact: Option<&Contact>) {
        match contact {
            None => self.on_bad_msr(),
            Some(c) => {
                if msr.intf.quality == FRI_QUALITY_BAD {
                    if self.moving() && !self.bad_latch {
                        self.state.faults |= fault::QUALITY_BAD;
                    }
                    self.bad_latch = true;
                    self.begin_stop(stop_cause::QUALITY_BAD, false);
                }
                self.check_guard(c);
                self.watch_contact(msr, c);
            }
        }
        self.check_expiry();
        self.advance(msr, step_period);
        if self.bad_latch && !self.moving() {
            // stopped: hand over to mirroring until quality recovers
            self.state.servo_mode = servo_mode::MIRROR;
        }
    }

    /// The final filter: every commanded position inside the limits minus the margin and every
    /// step inside the velocity limit (latches `SAFETY_CLAMP` if it acts).
    fn safety_filter(&mut self, commanding: bool, step_period: f64) -> JointVector {
        let mut q_out = self.q_cmd;
        if commanding {
            let l = &self.p.limits;
            let mut clamped = false;
            for j in 0..JOINTS {
                let lo = l.q_min_rad[j] + l.position_margin_rad;
                let hi = l.q_max_rad[j] - l.position_margin_rad;
                let mut q = if q_out[j].is_finite() {
                    q_out[j]
                } else {
                    self.q_out_prev[j]
                };
                q = q.clamp(lo, hi);
                if self.have_out_prev {
                    let step = l.qd_max_radps[j] * step_period * 1.05;
                    q = q.clamp(self.q_out_prev[j] - step, self.q_out_prev[j] + step);
                }
                clamped |= (q - q_out[j]).abs() > 1e-12 || !q_out[j].is_finite();
                q_out[j] = q;
            }
            if clamped {
                self.state.faults |= fault::SAFETY_CLAMP;
                self.q_cmd = q_out;
            }
        }
        self.q_out_prev = q_out;
        self.have_out_prev = true;
        q_out
    }

    /// Encodes the CMD: positions, control-mode flags and gains, the KRL handshake.
    fn write_cmd(&mut self, msr: &Msr, q_out: &JointVector) {
        let want_cmd = self.p.request_command_mode
            && !(self.shutting_down && self.phase == Phase::Idle)
            && (self.input_ok || self.state.servo_mode == servo_mode::COMMAND);
        self.state.command_mode_requested = want_cmd as u32;
        let c = &mut self.cmd;
        self.send_seq = self.send_seq.wrapping_add(1);
        c.head.send_seq_count = self.send_seq;
        c.head.refl_seq_count = msr.head.send_seq_count;
        krl::write_request(self.p.krl, self.p.control_mode, want_cmd, &mut c.krl);
        c.cmd.cmd_flags = match self.p.control_mode {
            ControlMode::JointImpedance => {
                FRI_CMD_JNTPOS | FRI_CMD_JNTTRQ | FRI_CMD_JNTSTIFF | FRI_CMD_JNTDAMP
            }
            ControlMode::JointPosition => FRI_CMD_JNTPOS,
        };
        for j in 0..JOINTS {
            c.cmd.jnt_pos[j] = q_out[j] as f32;
            c.cmd.add_jnt_trq[j] = 0.0;
            c.cmd.jnt_stiffness[j] = self.p.stiffness_nm_per_rad;
            c.cmd.jnt_damping[j] = self.p.damping;
        }
    }

    /// The commanded side of the state this cycle publishes.
    fn finish_state(&mut self, msr: &Msr, q_out: JointVector, input_ok: bool) {
        let tcp_speed = if input_ok {
            Self::tcp_speed(msr, &self.qd_cmd)
        } else {
            self.p.kin.tcp_speed_mps(&q_out, &self.qd_cmd)
        };
        let st = &mut self.state;
        st.q_cmd_rad = q_out;
        st.qd_cmd_radps = self.qd_cmd;
        st.tcp_speed_mps = tcp_speed;
        st.time_scale = self.scale;
        st.payload_kg = self.payload.0;
        if self.phase == Phase::Idle {
            st.speed_override = 0;
            if st.result != motion_result::FINISHED {
                st.traj_time_s = 0.0;
            }
        }
        st.stats.cycles += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::fri::{FRI_QUALITY_PERFECT, FRI_QUALITY_UNACCEPTABLE, FRI_STATE_MON};
    use shared_types::kinematics::{Lbr4, THESIS_START_Q_RAD};
    use shared_types::motion::ForceGuard;
    use shared_types::state::msr_field;
    use shared_types::trajectory::validate_shape;
    use std::collections::VecDeque;

    const T: f64 = 0.002;

    /// A perfect position-controlled KRC in command mode.
    struct FakeKrc {
        msr: Msr,
        kin: Lbr4,
        seq: u16,
        q: JointVector,
        /// `robot/stop` requests the next cycle takes.
        stops: StopRequests,
    }

    impl FakeKrc {
        fn new() -> Self {
            let mut msr = Msr::default();
            msr.intf.state = FRI_STATE_CMD;
            msr.intf.quality = FRI_QUALITY_PERFECT;
            msr.intf.desired_cmd_sample_time = T as f32;
            msr.intf.desired_msr_sample_time = T as f32;
            msr.robot.power = 0x7f;
            let mut k = Self {
                msr,
                kin: Lbr4::default(),
                seq: 0,
                q: THESIS_START_Q_RAD,
                stops: StopRequests::default(),
            };
            k.fill();
            k
        }
        fn fill(&mut self) {
            self.seq = self.seq.wrapping_add(1);
            self.msr.head.send_seq_count = self.seq;
            for j in 0..JOINTS {
                self.msr.data.msr_jnt_pos[j] = self.q[j] as f32;
                self.msr.data.cmd_jnt_pos[j] = self.q[j] as f32;
                self.msr.data.cmd_jnt_pos_fri_offset[j] = 0.0;
            }
            let jac = self.kin.jacobian_tool(&self.q);
            for r in 0..6 {
                for c in 0..JOINTS {
                    self.msr.data.jacobian[r * JOINTS + c] = jac[(r, c)] as f32;
                }
            }
            let t = self.kin.fk_tool(&self.q);
            let m = t.to_homogeneous();
            for r in 0..3 {
                for c in 0..4 {
                    self.msr.data.msr_cart_pos[r * 4 + c] = m[(r, c)] as f32;
                }
            }
        }
        fn step(&mut self, core: &mut ServoCore, q: &mut VecDeque<QueuedCommand>) -> RobotState {
            let cmd = *core.cycle(&self.msr, 0, &mut self.stops, q);
            for j in 0..JOINTS {
                self.q[j] = cmd.cmd.jnt_pos[j] as f64;
            }
            self.fill();
            *core.state()
        }
    }

    /// The default parameters, except that leases are not capped (these tests use
    /// `u64::MAX` for "no expiry"; the cap has its own tests).
    fn params() -> ServoParams {
        let mut p = ServoParams::from_config(&rt_config::Config::default());
        p.lease_max_ns = u64::MAX;
        p
    }

    fn queue(cmd: MotionCommand, p: &ServoParams) -> QueuedCommand {
        let shape = if cmd.carries_knots() {
            validate_shape(&cmd, &p.limits, &Lbr4::default(), T)
                .err()
                .map_or(0, |r| r.reason.code())
        } else {
            0
        };
        QueuedCommand {
            cmd,
            shape,
            received_wall_ns: 0,
        }
    }

    fn move_cmd(id: u64, from: JointVector, dq: f64, dur: f64) -> MotionCommand {
        let mut c = MotionCommand::trajectory(id, u64::MAX);
        let mut q1 = from;
        q1[0] += dq;
        q1[3] += dq;
        c.push_knot(Knot::new(0.0, from, [0.0; 7])).unwrap();
        c.push_knot(Knot::new(dur, q1, [0.0; 7])).unwrap();
        c
    }

    fn run_until_idle(
        k: &mut FakeKrc,
        core: &mut ServoCore,
        q: &mut VecDeque<QueuedCommand>,
        max: usize,
    ) -> Vec<RobotState> {
        let mut v = Vec::new();
        for _ in 0..max {
            let s = k.step(core, q);
            v.push(s);
            if !s.is_moving() && q.is_empty() && v.len() > 2 {
                break;
            }
        }
        v
    }

    fn max_accel(states: &[RobotState]) -> f64 {
        states
            .windows(2)
            .flat_map(|w| {
                (0..JOINTS).map(move |j| ((w[1].qd_cmd_radps[j] - w[0].qd_cmd_radps[j]) / T).abs())
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn executes_a_trajectory_exactly_and_finishes() {
        let p = params();
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        assert_eq!(core.state().servo_mode, servo_mode::COMMAND);
        let c = move_cmd(1, k.q, 0.3, 2.0);
        let target = c.knots[1].q_rad;
        q.push_back(queue(c, &p));
        let states = run_until_idle(&mut k, &mut core, &mut q, 2000);
        let last = states.last().unwrap();
        assert_eq!(
            last.result,
            motion_result::FINISHED,
            "{}",
            last.result_name()
        );
        assert_eq!(last.faults & fault::SAFETY_CLAMP, 0);
        for j in 0..JOINTS {
            assert!((k.q[j] - target[j]).abs() < 1e-6);
        }
        // ≈ 1000 cycles for 2 s
        assert!((995..1010).contains(&states.len()), "{}", states.len());
    }

    #[test]
    fn mirrors_in_monitor_mode_and_rejects_trajectories() {
        let p = params();
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        k.msr.intf.state = FRI_STATE_MON;
        k.msr.data.cmd_jnt_pos_fri_offset[2] = 0.01;
        let mut q = VecDeque::new();
        q.push_back(queue(move_cmd(5, THESIS_START_Q_RAD, 0.1, 1.0), &p));
        let cmd = *core.cycle(&k.msr, 0, &mut k.stops, &mut q);
        assert_eq!(core.state().servo_mode, servo_mode::MIRROR);
        let expect = k.msr.data.cmd_jnt_pos[2] + 0.01;
        assert!((cmd.cmd.jnt_pos[2] - expect).abs() < 1e-6);
        assert_eq!(
            core.state().reject_reason(),
            Some(RejectReason::NotCommanding)
        );
        assert_eq!(core.state().command_mode_requested, 1);
        assert_eq!(cmd.krl.int_data[15], 10, "stanford start request");
        assert_eq!(cmd.head.refl_seq_count, k.msr.head.send_seq_count);
    }

    #[test]
    fn append_continues_without_a_stop() {
        let p = params();
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        let q0 = k.q;
        // first half ends moving at 0.1 rad/s on A1; the append continues from there
        let mut a = MotionCommand::trajectory(1, u64::MAX);
        let mut qm = q0;
        qm[0] += 0.05;
        a.push_knot(Knot::new(0.0, q0, [0.0; 7])).unwrap();
        let mut vm = [0.0; 7];
        vm[0] = 0.1;
        a.push_knot(Knot::new(1.0, qm, vm)).unwrap();
        let mut b = MotionCommand::append(2, 1, u64::MAX);
        let mut qe = qm;
        qe[0] += 0.05;
        b.push_knot(Knot::new(0.0, qm, vm)).unwrap();
        b.push_knot(Knot::new(1.0, qe, [0.0; 7])).unwrap();
        q.push_back(queue(a, &p));
        q.push_back(queue(b, &p));
        let states = run_until_idle(&mut k, &mut core, &mut q, 3000);
        let last = states.last().unwrap();
        assert_eq!(last.result, motion_result::FINISHED);
        assert_eq!(last.result_id, 2);
        assert!((k.q[0] - qe[0]).abs() < 1e-6);
        // never stopped in between: A1 velocity stays positive between the ends
        let mid: Vec<_> = states
            .iter()
            .filter(|s| s.robot_time_s() > 0.3 && s.robot_time_s() < 1.7)
            .collect();
        assert!(
            mid.iter().all(|s| s.qd_cmd_radps[0] > 0.01),
            "no stop at the junction"
        );
        assert!(max_accel(&states) < 1.0);
    }

    #[test]
    fn expiry_stops_smoothly_within_the_deceleration_limit() {
        let p = params();
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        let mut c = move_cmd(1, k.q, 0.6, 3.0);
        c.valid_until_robot_time_ns = core.state().robot_time_ns + 1_000_000_000;
        q.push_back(queue(c, &p));
        let states = run_until_idle(&mut k, &mut core, &mut q, 3000);
        let last = states.last().unwrap();
        assert_eq!(last.result, motion_result::STOPPED);
        assert_eq!(last.stop_cause, stop_cause::EXPIRED);
        assert!(last.faults & fault::COMMAND_EXPIRED != 0);
        assert!(
            last.robot_time_s() < 1.6,
            "stopped soon after expiry: {}",
            last.robot_time_s()
        );
        let a = max_accel(&states);
        let lim = p.stop_decel_radps2[0].max(p.limits.qdd_max_radps2[0]);
        assert!(a <= lim * 1.05, "accel {a} vs {lim}");
        // the stop does not jump: consecutive commands differ by at most v·T
        for w in states.windows(2) {
            for j in 0..JOINTS {
                assert!(
                    (w[1].q_cmd_rad[j] - w[0].q_cmd_rad[j]).abs()
                        <= p.limits.qd_max_radps[j] * T * 1.01
                );
            }
        }
    }

    #[test]
    fn guard_triggers_and_reports_where() {
        let p = params();
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        let c = move_cmd(1, k.q, 0.4, 2.0).with_guard(ForceGuard::new(
            guard_axis::Z,
            guard_frame::BASE,
            10.0,
        ));
        q.push_back(queue(c, &p));
        let mut trig_cycle = None;
        let mut states = Vec::new();
        for i in 0..2000 {
            if i == 400 {
                // contact: 15 N along tool z that points along base −x at the start pose; use base z via R
                k.msr.data.est_ext_tcp_ft = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
                // base frame (servo.ext_wrench_frame = base): 15 N up
                k.msr.data.est_ext_tcp_ft[2] = 15.0;
                trig_cycle = Some(i);
            }
            let s = k.step(&mut core, &mut q);
            states.push(s);
            if i > 400 && !s.is_moving() {
                break;
            }
        }
        let last = states.last().unwrap();
        assert!(trig_cycle.is_some());
        assert_eq!(
            last.result,
            motion_result::GUARD_TRIGGERED,
            "{}",
            last.result_name()
        );
        assert_eq!(last.guard_triggered, 1);
        assert!((last.guard_force_n - 15.0).abs() < 0.01);
        assert!(last.guard_tcp_pos_m.iter().any(|v| *v != 0.0));
        assert!(
            states.len() < 400 + 200,
            "stopped quickly: {}",
            states.len()
        );
    }

    #[test]
    fn quality_bad_stops_smoothly_then_mirrors_and_unacceptable_mirrors_at_once() {
        let p = params();
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        q.push_back(queue(move_cmd(1, k.q, 0.6, 3.0), &p));
        for _ in 0..300 {
            k.step(&mut core, &mut q);
        }
        k.msr.intf.quality = FRI_QUALITY_BAD;
        let states = run_until_idle(&mut k, &mut core, &mut q, 2000);
        let last = states.last().unwrap();
        assert_eq!(last.result, motion_result::STOPPED);
        assert_eq!(last.stop_cause, stop_cause::QUALITY_BAD);
        assert!(states.len() > 5, "a ramp, not a jump");
        assert!(max_accel(&states) <= p.stop_decel_radps2[0] * 1.05);
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.servo_mode, servo_mode::MIRROR);

        // recovery, then UNACCEPTABLE mid-motion
        k.msr.intf.quality = FRI_QUALITY_PERFECT;
        k.step(&mut core, &mut q);
        assert_eq!(core.state().servo_mode, servo_mode::COMMAND);
        q.push_back(queue(move_cmd(2, k.q, 0.6, 3.0), &p));
        for _ in 0..300 {
            k.step(&mut core, &mut q);
        }
        assert!(core.state().is_moving());
        k.msr.intf.quality = FRI_QUALITY_UNACCEPTABLE;
        k.msr.data.cmd_jnt_pos_fri_offset[0] = 0.001;
        let cmd = *core.cycle(&k.msr, 0, &mut k.stops, &mut q);
        assert_eq!(core.state().result, motion_result::ABORTED);
        assert_eq!(core.state().servo_mode, servo_mode::MIRROR);
        assert!(
            (cmd.cmd.jnt_pos[0] - (k.msr.data.cmd_jnt_pos[0] + 0.001)).abs() < 1e-7,
            "mirrors at once"
        );
    }

    #[test]
    fn rejects_discontinuous_and_bad_shapes_whole() {
        let p = params();
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        let mut off = k.q;
        off[1] += 0.1;
        q.push_back(queue(move_cmd(3, off, 0.1, 1.0), &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.reject_reason(), Some(RejectReason::DiscontinuousStart));
        assert_eq!((s.result, s.result_id), (motion_result::REJECTED, 3));
        let mut c = move_cmd(4, k.q, 0.1, 1.0);
        c.knots[1].q_rad[4] = f64::NAN;
        q.push_back(queue(c, &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.reject_reason(), Some(RejectReason::NonFinite));
        let mut b = MotionCommand::append(5, 99, u64::MAX);
        b.push_knot(Knot::new(0.0, k.q, [0.0; 7])).unwrap();
        b.push_knot(Knot::new(1.0, k.q, [0.0; 7])).unwrap();
        q.push_back(queue(b, &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.reject_reason(), Some(RejectReason::AppendMismatch));
        // nothing moved
        assert!(
            k.q.iter()
                .zip(THESIS_START_Q_RAD.iter())
                .all(|(a, b)| (a - b).abs() < 1e-6)
        );
    }

    #[test]
    fn tcp_speed_override_slows_instead_of_faulting() {
        let mut p = params();
        let mut core_p = p.clone();
        // the planner believed 0.25 m/s; the servo's limit is 0.05 m/s
        core_p.limits.tcp_speed_max_mps = 0.05;
        let mut core = ServoCore::new(core_p);
        p.limits.tcp_speed_max_mps = 0.25;
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        let c = move_cmd(1, k.q, 0.3, 2.0);
        let target = c.knots[1].q_rad;
        q.push_back(queue(c, &p));
        let states = run_until_idle(&mut k, &mut core, &mut q, 20000);
        let last = states.last().unwrap();
        assert_eq!(last.result, motion_result::FINISHED);
        assert!(last.stats.speed_override_cycles > 100);
        let vmax = states.iter().map(|s| s.tcp_speed_mps).fold(0.0, f64::max);
        assert!(vmax <= 0.05 * 1.02, "vmax {vmax}");
        assert!(states.len() > 1100, "slower than nominal");
        assert!((k.q[0] - target[0]).abs() < 1e-6);
    }

    #[test]
    fn starved_trajectory_brakes_along_its_tangent() {
        let p = params();
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        let mut a = MotionCommand::trajectory(1, u64::MAX);
        let mut qm = k.q;
        qm[0] += 0.05;
        let mut vm = [0.0; 7];
        vm[0] = 0.1;
        a.push_knot(Knot::new(0.0, k.q, [0.0; 7])).unwrap();
        a.push_knot(Knot::new(1.0, qm, vm)).unwrap();
        q.push_back(queue(a, &p));
        let states = run_until_idle(&mut k, &mut core, &mut q, 2000);
        let last = states.last().unwrap();
        assert_eq!(
            (last.result, last.stop_cause),
            (motion_result::STOPPED, stop_cause::STARVED)
        );
        assert!(
            k.q[0] > qm[0] && k.q[0] - qm[0] < 0.01,
            "braked a little past the end"
        );
        assert!(max_accel(&states) <= p.stop_decel_radps2[0] * 1.05);
    }

    #[test]
    fn duplicate_and_late_msrs_do_not_advance_and_lost_ones_cost_time() {
        let p = params();
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        q.push_back(queue(move_cmd(1, k.q, 0.3, 2.0), &p));
        for _ in 0..200 {
            k.step(&mut core, &mut q);
        }
        let sent = k.msr;
        k.step(&mut core, &mut q);
        let before = *core.state();
        let last_cmd = core.cmd;
        // the same MSR again: same command, no cycle, no time
        let again = *core.cycle(&sent, 0, &mut k.stops, &mut q);
        assert_eq!(again.cmd.jnt_pos, last_cmd.cmd.jnt_pos);
        assert_eq!(again.head.refl_seq_count, sent.head.send_seq_count);
        assert_eq!(core.state().cycle, before.cycle);
        assert_eq!(core.state().stats.stale_msrs, 1);
        // an older one (reordered): also stale
        let mut old = k.msr;
        old.head.send_seq_count = old.head.send_seq_count.wrapping_sub(3);
        core.cycle(&old, 0, &mut k.stops, &mut q);
        assert_eq!(core.state().stats.stale_msrs, 2);
        // one MSR lost: the next one advances robot time by two periods
        k.msr.head.send_seq_count = k.msr.head.send_seq_count.wrapping_add(1);
        let t0 = core.state().robot_time_ns;
        k.step(&mut core, &mut q);
        assert_eq!(core.state().robot_time_ns - t0, 2 * (T * 1e9) as u64);
        assert_eq!(core.state().stats.msr_gaps, 1);
        assert_eq!(core.state().faults & fault::SAFETY_CLAMP, 0);
    }

    #[test]
    fn tool_frame_wrench_is_rotated_into_base() {
        let mut p = params();
        p.ext_wrench_in_tool = true;
        let mut core = ServoCore::new(p);
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        // 10 N along tool z
        k.msr.data.est_ext_tcp_ft = [0.0, 0.0, 10.0, 0.0, 0.0, 0.0];
        let s = k.step(&mut core, &mut q);
        let m = k.msr.data.msr_cart_pos; // the pose the MSR carried (unchanged: not moving)
        let expect = [m[2] as f64 * 10.0, m[6] as f64 * 10.0, m[10] as f64 * 10.0];
        for i in 0..3 {
            assert!(
                (s.ext_force_base_n[i] - expect[i]).abs() < 1e-4,
                "{:?} vs {expect:?}",
                s.ext_force_base_n
            );
        }
    }

    #[test]
    fn control_modes_set_their_command_flags() {
        let mut p = params();
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        let mut core = ServoCore::new(p.clone());
        let c = *core.cycle(&k.msr, 0, &mut k.stops, &mut q);
        assert_eq!(
            c.cmd.cmd_flags,
            FRI_CMD_JNTPOS | FRI_CMD_JNTTRQ | FRI_CMD_JNTSTIFF | FRI_CMD_JNTDAMP
        );
        assert_eq!(c.cmd.jnt_stiffness, [1000.0; 7]);
        assert_eq!(c.krl.int_data[14], 30);
        p.control_mode = ControlMode::JointPosition;
        let mut core = ServoCore::new(p);
        k.fill();
        let c = *core.cycle(&k.msr, 0, &mut k.stops, &mut q);
        assert_eq!(c.cmd.cmd_flags, FRI_CMD_JNTPOS);
        assert_eq!(c.krl.int_data[14], 10);
    }

    /// Largest per-joint acceleration of the commanded velocities as a share of `lim`.
    fn accel_ratio(states: &[RobotState], lim: &JointVector) -> f64 {
        states
            .windows(2)
            .flat_map(|w| {
                (0..JOINTS).map(move |j| {
                    ((w[1].qd_cmd_radps[j] - w[0].qd_cmd_radps[j]) / T).abs() / lim[j]
                })
            })
            .fold(0.0, f64::max)
    }

    /// A core in command mode, at rest.
    fn commanding_core() -> (ServoParams, ServoCore, FakeKrc, VecDeque<QueuedCommand>) {
        let p = params();
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        assert_eq!(core.state().servo_mode, servo_mode::COMMAND);
        (p, core, k, q)
    }

    fn at(q: &JointVector, r: &JointVector) -> bool {
        q.iter().zip(r).all(|(a, b)| (a - b).abs() < 1e-9)
    }

    #[test]
    fn a_stop_in_the_same_cycle_as_a_queued_trajectory_wins() {
        let (p, mut core, mut k, mut q) = commanding_core();
        let q0 = k.q;
        q.push_back(queue(move_cmd(7, k.q, 0.3, 2.0), &p));
        k.stops.post(StopKind::Stop);
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.reject_reason(), Some(RejectReason::StopLatched));
        assert_eq!((s.result, s.result_id), (motion_result::REJECTED, 7));
        assert_ne!(s.faults & fault::STOP_REQUESTED, 0);
        assert_eq!(s.stats.stop_requests, 1);
        assert_eq!(s.stats.last_stop_robot_time_ns, s.robot_time_ns);
        for _ in 0..50 {
            k.step(&mut core, &mut q);
        }
        assert!(at(&k.q, &q0), "nothing moved");
    }

    #[test]
    fn a_stop_mid_motion_decelerates_within_the_stop_limits_and_latches() {
        let (p, mut core, mut k, mut q) = commanding_core();
        // a long move with an append queued behind it: the stop discards the append
        let a = move_cmd(1, k.q, 0.6, 3.0);
        let end = a.knots[1];
        let mut b = MotionCommand::append(2, 1, u64::MAX);
        let mut qe = end.q_rad;
        qe[0] += 0.1;
        b.push_knot(Knot::new(0.0, end.q_rad, [0.0; 7])).unwrap();
        b.push_knot(Knot::new(1.0, qe, [0.0; 7])).unwrap();
        q.push_back(queue(a, &p));
        q.push_back(queue(b, &p));
        for _ in 0..600 {
            k.step(&mut core, &mut q);
        }
        let before = *core.state();
        assert_eq!(
            (before.result, before.chain_last_id),
            (motion_result::RUNNING, 2)
        );
        k.stops.post(StopKind::Stop);
        let first = k.step(&mut core, &mut q);
        assert_eq!(
            first.result,
            motion_result::STOPPING,
            "{}",
            first.result_name()
        );
        assert_eq!(first.stop_cause, stop_cause::STOP_COMMAND);
        assert_eq!(first.stats.last_stop_robot_time_ns, first.robot_time_ns);
        assert_eq!(first.chain_last_id, 0, "the append is discarded");
        let mut states = vec![before, first];
        states.extend(run_until_idle(&mut k, &mut core, &mut q, 2000));
        let last = states.last().unwrap();
        assert_eq!(
            (last.result, last.stop_cause, last.result_id),
            (motion_result::STOPPED, stop_cause::STOP_COMMAND, 1)
        );
        assert_ne!(last.faults & fault::STOP_REQUESTED, 0);
        assert!(states.len() > 10, "a ramp, not a jump: {}", states.len());
        let r = accel_ratio(&states, &p.stop_decel_radps2);
        assert!(r <= 1.05, "peak deceleration {r} × the stop limit");
        assert!(k.q[0] < end.q_rad[0] - 0.01, "stopped short of the goal");
    }

    #[test]
    fn trajectories_are_rejected_stop_latched_until_ack_faults() {
        let (p, mut core, mut k, mut q) = commanding_core();
        k.stops.post(StopKind::Stop);
        k.step(&mut core, &mut q);
        q.push_back(queue(move_cmd(3, k.q, 0.1, 1.0), &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!(
            (s.reject_reason(), s.rejected_id),
            (Some(RejectReason::StopLatched), 3)
        );
        // an Append continuing from rest, and a robot/motion Stop: neither gets past the latch
        let mut b = MotionCommand::append(4, 3, u64::MAX);
        b.push_knot(Knot::new(0.0, k.q, [0.0; 7])).unwrap();
        b.push_knot(Knot::new(1.0, k.q, [0.0; 7])).unwrap();
        q.push_back(queue(b, &p));
        q.push_back(queue(MotionCommand::stop(5), &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!(
            (s.reject_reason(), s.rejected_id),
            (Some(RejectReason::StopLatched), 4)
        );
        let s = k.step(&mut core, &mut q);
        assert_ne!(
            s.faults & fault::STOP_REQUESTED,
            0,
            "robot/motion Stop clears nothing"
        );
        k.stops.post(StopKind::AckFaults);
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.faults, 0);
        assert_eq!(s.stats.stop_requests, 2);
        q.push_back(queue(move_cmd(6, k.q, 0.1, 1.0), &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!((s.result, s.active_id), (motion_result::RUNNING, 6));
        let states = run_until_idle(&mut k, &mut core, &mut q, 2000);
        assert_eq!(states.last().unwrap().result, motion_result::FINISHED);
    }

    #[test]
    fn hold_stops_smoothly_without_latching() {
        let (p, mut core, mut k, mut q) = commanding_core();
        q.push_back(queue(move_cmd(1, k.q, 0.6, 3.0), &p));
        for _ in 0..600 {
            k.step(&mut core, &mut q);
        }
        k.stops.post(StopKind::Hold);
        let states = run_until_idle(&mut k, &mut core, &mut q, 2000);
        let last = states.last().unwrap();
        assert_eq!(
            (last.result, last.stop_cause),
            (motion_result::STOPPED, stop_cause::HOLD_COMMAND)
        );
        assert_eq!(last.faults & fault::STOP_REQUESTED, 0);
        assert!(accel_ratio(&states, &p.stop_decel_radps2) <= 1.05);
        assert!(states.len() > 10, "a ramp, not a jump");
        // the next trajectory runs at once
        q.push_back(queue(move_cmd(2, k.q, 0.1, 1.0), &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!((s.result, s.active_id), (motion_result::RUNNING, 2));
    }

    #[test]
    fn ack_faults_clears_the_expired_and_guard_latches_and_nothing_else() {
        let (p, mut core, mut k, mut q) = commanding_core();
        let mut c = move_cmd(1, k.q, 0.6, 3.0);
        c.valid_until_robot_time_ns = core.state().robot_time_ns + 500_000_000;
        q.push_back(queue(c, &p));
        let last = *run_until_idle(&mut k, &mut core, &mut q, 3000)
            .last()
            .unwrap();
        assert_ne!(last.faults & fault::COMMAND_EXPIRED, 0);
        k.stops.post(StopKind::AckFaults);
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.faults, 0);
        assert_eq!(
            (s.result, s.stop_cause, s.result_id),
            (last.result, last.stop_cause, last.result_id),
            "the outcome of the last motion stays readable"
        );
        // a guard stop: GUARD latches, AckFaults clears it
        let c = move_cmd(2, k.q, 0.2, 1.0).with_guard(ForceGuard::new(
            guard_axis::NORM,
            guard_frame::BASE,
            5.0,
        ));
        q.push_back(queue(c, &p));
        for _ in 0..100 {
            k.step(&mut core, &mut q);
        }
        k.msr.data.est_ext_tcp_ft[0] = 8.0;
        let s = *run_until_idle(&mut k, &mut core, &mut q, 2000)
            .last()
            .unwrap();
        assert_eq!(s.result, motion_result::GUARD_TRIGGERED);
        assert_ne!(s.faults & fault::GUARD, 0);
        k.msr.data.est_ext_tcp_ft[0] = 0.0;
        k.stops.post(StopKind::AckFaults);
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.faults, 0);
        assert_eq!(s.guard_triggered, 1, "the guard report stays");
    }

    #[test]
    fn a_stop_on_robot_motion_no_longer_clears_faults() {
        let (p, mut core, mut k, mut q) = commanding_core();
        let mut c = move_cmd(1, k.q, 0.6, 3.0);
        c.valid_until_robot_time_ns = core.state().robot_time_ns + 500_000_000;
        q.push_back(queue(c, &p));
        run_until_idle(&mut k, &mut core, &mut q, 3000);
        let latched = core.state().faults;
        assert_ne!(latched & fault::COMMAND_EXPIRED, 0);
        q.push_back(queue(MotionCommand::stop(2), &p));
        q.push_back(queue(MotionCommand::hold(3), &p));
        let s = k.step(&mut core, &mut q);
        assert!(q.is_empty(), "both consumed");
        assert_eq!(
            s.faults, latched,
            "a robot/motion Stop neither clears nor latches"
        );
        // a new accepted trajectory clears the outcome bits, never STOP_REQUESTED
        k.stops.post(StopKind::Stop);
        k.step(&mut core, &mut q);
        k.stops.post(StopKind::AckFaults);
        k.step(&mut core, &mut q);
        let mut c = move_cmd(4, k.q, 0.6, 3.0);
        c.valid_until_robot_time_ns = core.state().robot_time_ns + 300_000_000;
        q.push_back(queue(c, &p));
        run_until_idle(&mut k, &mut core, &mut q, 3000);
        assert_ne!(core.state().faults & fault::COMMAND_EXPIRED, 0);
        k.stops.post(StopKind::Stop);
        k.step(&mut core, &mut q);
        // (latched: the next trajectory is rejected, so it cannot clear anything)
        q.push_back(queue(move_cmd(5, k.q, 0.1, 1.0), &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.reject_reason(), Some(RejectReason::StopLatched));
        assert_ne!(s.faults & fault::STOP_REQUESTED, 0);
        assert_ne!(s.faults & fault::COMMAND_EXPIRED, 0);
    }

    #[test]
    fn an_accepted_trajectory_clears_only_the_outcome_bits() {
        let (p, mut core, mut k, mut q) = commanding_core();
        let mut c = move_cmd(1, k.q, 0.6, 3.0);
        c.valid_until_robot_time_ns = core.state().robot_time_ns + 500_000_000;
        q.push_back(queue(c, &p));
        run_until_idle(&mut k, &mut core, &mut q, 3000);
        // a rejected command latches COMMAND_REJECTED beside COMMAND_EXPIRED
        let mut off = k.q;
        off[1] += 0.1;
        q.push_back(queue(move_cmd(2, off, 0.1, 1.0), &p));
        let s = k.step(&mut core, &mut q);
        assert_ne!(s.faults & fault::COMMAND_EXPIRED, 0);
        assert_ne!(s.faults & fault::COMMAND_REJECTED, 0);
        q.push_back(queue(move_cmd(3, k.q, 0.1, 1.0), &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.active_id, 3);
        assert_eq!(s.faults, fault::COMMAND_REJECTED);
    }

    #[test]
    fn a_stop_and_an_ack_in_the_same_cycle_leave_the_stop_latched() {
        let (p, mut core, mut k, mut q) = commanding_core();
        let mut c = move_cmd(1, k.q, 0.6, 3.0);
        c.valid_until_robot_time_ns = core.state().robot_time_ns + 500_000_000;
        q.push_back(queue(c, &p));
        run_until_idle(&mut k, &mut core, &mut q, 3000);
        k.stops.post(StopKind::Stop);
        k.stops.post(StopKind::AckFaults);
        let s = k.step(&mut core, &mut q);
        assert_eq!(
            s.faults,
            fault::STOP_REQUESTED,
            "ack applied first, then the stop"
        );
        // a Hold and a Stop together: the latching stop
        k.stops.post(StopKind::AckFaults);
        k.step(&mut core, &mut q);
        q.push_back(queue(move_cmd(2, k.q, 0.6, 3.0), &p));
        for _ in 0..300 {
            k.step(&mut core, &mut q);
        }
        k.stops.post(StopKind::Hold);
        k.stops.post(StopKind::Stop);
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.stop_cause, stop_cause::STOP_COMMAND);
        assert_ne!(s.faults & fault::STOP_REQUESTED, 0);
    }

    // found by the servo_cycle fuzz target: the first CMD of command mode jumped from a KRC
    // command outside the limits minus the margin to the range's edge
    #[test]
    fn command_mode_waits_until_the_krc_command_is_inside_the_limits() {
        let p = params();
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        let hi = p.limits.q_max_rad[0] - p.limits.position_margin_rad;
        k.q[0] = hi + 0.5 * p.limits.position_margin_rad;
        k.fill();
        let cmd = *core.cycle(&k.msr, 0, &mut k.stops, &mut q);
        assert_eq!(core.state().servo_mode, servo_mode::MIRROR);
        assert_eq!(
            cmd.cmd.jnt_pos[0], k.msr.data.cmd_jnt_pos[0],
            "mirrors, no jump"
        );
        for _ in 0..5 {
            let s = k.step(&mut core, &mut q);
            assert_eq!(s.servo_mode, servo_mode::MIRROR);
            assert_eq!(s.q_cmd_rad[0], k.msr.data.cmd_jnt_pos[0] as f64);
        }
        // jogged back inside: command mode from exactly where the KRC stands
        k.q[0] = hi - 0.01;
        k.fill();
        let at = k.msr.data.cmd_jnt_pos;
        let cmd = *core.cycle(&k.msr, 0, &mut k.stops, &mut q);
        assert_eq!(core.state().servo_mode, servo_mode::COMMAND);
        assert_eq!(cmd.cmd.jnt_pos, at);
        assert_eq!(core.state().faults & fault::SAFETY_CLAMP, 0);
    }

    // found by the servo_cycle fuzz target: a non-finite mirrored command became the final
    // filter's step reference, and `clamp` panics on a NaN bound
    #[test]
    fn a_non_finite_command_mirrored_before_command_mode_is_no_step_reference() {
        let p = params();
        let mut core = ServoCore::new(p);
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.msr.intf.state = FRI_STATE_MON;
        k.msr.data.cmd_jnt_pos[2] = f32::NAN;
        core.cycle(&k.msr, 0, &mut k.stops, &mut q);
        assert_eq!(core.state().servo_mode, servo_mode::MIRROR);
        k.msr.intf.state = FRI_STATE_CMD;
        k.fill();
        let cmd = *core.cycle(&k.msr, 0, &mut k.stops, &mut q);
        assert_eq!(core.state().servo_mode, servo_mode::COMMAND);
        assert_eq!(cmd.cmd.jnt_pos, k.msr.data.cmd_jnt_pos);
        // and a non-finite KRC command never starts command mode
        k.msr.data.cmd_jnt_pos[4] = f32::INFINITY;
        let mut fresh = ServoCore::new(params());
        let cmd = *fresh.cycle(&k.msr, 0, &mut k.stops, &mut q);
        assert_eq!(fresh.state().servo_mode, servo_mode::MIRROR);
        // the MSR is refused (non-finite): the measured position is sent back, never the inf
        assert_eq!(
            cmd.cmd.jnt_pos[4], k.msr.data.msr_jnt_pos[4],
            "the measured position, not the KRC's non-finite command"
        );
    }

    /// A ring whose producer posts a stop request right before each entry becomes visible, the
    /// way the servo's helper does: the request lands after the RT thread's first take.
    struct RacyRing {
        queue: VecDeque<QueuedCommand>,
        mailbox: std::rc::Rc<std::cell::RefCell<StopRequests>>,
        posts: std::cell::Cell<Option<StopKind>>,
    }

    impl CommandSource for RacyRing {
        fn peek(&self) -> Option<&QueuedCommand> {
            if let Some(k) = self.posts.take() {
                self.mailbox.borrow_mut().post(k);
            }
            self.queue.front()
        }
        fn pop(&mut self) {
            self.queue.pop_front();
        }
    }

    struct SharedStops(std::rc::Rc<std::cell::RefCell<StopRequests>>);

    impl StopSource for SharedStops {
        fn take(&mut self) -> StopRequests {
            self.0.borrow_mut().take()
        }
    }

    #[test]
    fn a_stop_posted_before_its_command_was_queued_is_applied_before_the_command() {
        let (p, mut core, mut k, _) = commanding_core();
        let mailbox = std::rc::Rc::new(std::cell::RefCell::new(StopRequests::default()));
        let mut stops = SharedStops(mailbox.clone());
        mailbox.borrow_mut().post(StopKind::Stop);
        core.cycle(&k.msr, 0, &mut stops, &mut VecDeque::new());
        k.fill();
        // AckFaults then a trajectory, as a supervisor's `ack` + `start` would send them
        let mut ring = RacyRing {
            queue: VecDeque::from([queue(move_cmd(2, k.q, 0.1, 1.0), &p)]),
            mailbox,
            posts: std::cell::Cell::new(Some(StopKind::AckFaults)),
        };
        core.cycle(&k.msr, 0, &mut stops, &mut ring);
        let s = core.state();
        assert_eq!(s.reject_reason, 0, "{:?}", s.reject_reason());
        assert_eq!((s.result, s.active_id), (motion_result::RUNNING, 2));
        assert_eq!(s.faults, 0);
    }

    // ---- input fails closed -------------------------------------------------------------

    /// A core in command mode with a move `dq` over `dur` running for `cycles`.
    fn moving_core(
        p: ServoParams,
        cmd: impl FnOnce(JointVector) -> MotionCommand,
        cycles: usize,
    ) -> (ServoCore, FakeKrc, VecDeque<QueuedCommand>, Vec<RobotState>) {
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        q.push_back(queue(cmd(k.q), &p));
        let states = (0..cycles).map(|_| k.step(&mut core, &mut q)).collect();
        assert_eq!(core.state().result, motion_result::RUNNING);
        (core, k, q, states)
    }

    fn all_finite(s: &RobotState) -> bool {
        s.q_cmd_rad
            .iter()
            .chain(&s.q_msr_rad)
            .chain(&s.qd_cmd_radps)
            .chain(&s.ext_force_base_n)
            .all(|v| v.is_finite())
            && s.tcp_speed_mps.is_finite()
    }

    #[test]
    fn a_nan_force_while_moving_stops_smoothly_with_bad_msr_and_blocks_until_ack() {
        let p = params();
        let (mut core, mut k, mut q, before) =
            moving_core(p.clone(), |q0| move_cmd(1, q0, 0.6, 3.0), 500);
        k.msr.data.est_ext_tcp_ft[1] = f32::NAN;
        let mut states = vec![*before.last().unwrap()];
        states.extend(run_until_idle(&mut k, &mut core, &mut q, 2000));
        let last = *states.last().unwrap();
        assert_eq!(
            (last.result, last.stop_cause),
            (motion_result::STOPPED, stop_cause::BAD_MSR),
            "{} {}",
            last.result_name(),
            last.stop_cause_name()
        );
        assert_ne!(last.faults & fault::BAD_MSR, 0);
        assert_eq!(last.bad_msr_field, msr_field::EST_EXT_TCP_FT);
        assert!(last.stats.bad_msrs >= states.len() as u64 - 1);
        assert!(states.len() > 10, "a ramp, not a jump");
        assert!(accel_ratio(&states, &p.stop_decel_radps2) <= 1.05);
        assert!(states.iter().all(all_finite), "no NaN reaches robot/state");
        // the KRC's data is good again: still nothing moves until AckFaults
        k.msr.data.est_ext_tcp_ft[1] = 0.0;
        q.push_back(queue(move_cmd(2, k.q, 0.1, 1.0), &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!(
            (s.reject_reason(), s.rejected_id),
            (Some(RejectReason::FaultLatched), 2)
        );
        k.stops.post(StopKind::AckFaults);
        k.step(&mut core, &mut q);
        q.push_back(queue(move_cmd(3, k.q, 0.1, 1.0), &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!((s.result, s.active_id), (motion_result::RUNNING, 3));
    }

    #[test]
    fn a_nan_force_during_a_guarded_move_trips_the_guard() {
        let p = params();
        let guarded = |q0| {
            move_cmd(1, q0, 0.4, 2.0).with_guard(ForceGuard::new(
                guard_axis::Z,
                guard_frame::BASE,
                15.0,
            ))
        };
        let (mut core, mut k, mut q, before) = moving_core(p.clone(), guarded, 400);
        k.msr.data.est_ext_tcp_ft[2] = f32::NAN;
        let mut states = vec![*before.last().unwrap()];
        states.extend(run_until_idle(&mut k, &mut core, &mut q, 2000));
        let last = states.last().unwrap();
        assert_eq!(
            (last.result, last.stop_cause, last.guard_triggered),
            (motion_result::GUARD_TRIGGERED, stop_cause::GUARD, 1)
        );
        assert_eq!(
            last.faults & (fault::GUARD | fault::BAD_MSR),
            fault::GUARD | fault::BAD_MSR
        );
        assert!(last.guard_force_n.is_nan(), "the force was not a number");
        assert!(last.guard_q_rad.iter().all(|v| v.is_finite()));
        // the guard deceleration (stronger than a plain stop's)
        assert!(accel_ratio(&states, &p.guard_decel_radps2) <= 1.05);
        assert!(accel_ratio(&states, &p.stop_decel_radps2) > 1.05);
    }

    #[test]
    fn a_nan_jacobian_stops_instead_of_skipping_the_speed_override() {
        let p = params();
        let mut slow = p.clone();
        slow.limits.tcp_speed_max_mps = 0.05; // the override slows this move all the time
        let mut core = ServoCore::new(slow);
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        q.push_back(queue(move_cmd(1, k.q, 0.3, 2.0), &p));
        for _ in 0..300 {
            k.step(&mut core, &mut q);
        }
        assert_eq!(core.state().speed_override, 1);
        k.msr.data.jacobian[3] = f32::NAN;
        let states = run_until_idle(&mut k, &mut core, &mut q, 2000);
        let last = states.last().unwrap();
        assert_eq!(
            (last.result, last.stop_cause, last.bad_msr_field),
            (
                motion_result::STOPPED,
                stop_cause::BAD_MSR,
                msr_field::JACOBIAN
            )
        );
        let kin = Lbr4::default();
        for s in &states {
            assert!(all_finite(s));
            let v = kin.tcp_speed_mps(&s.q_cmd_rad, &s.qd_cmd_radps);
            assert!(v <= 0.05 * 1.02, "TCP {v} m/s while stopping");
        }
    }

    #[test]
    fn the_period_must_match_the_configured_one_within_ten_percent() {
        let p = params();
        let (mut core, mut k, mut q, _) =
            moving_core(p.clone(), |q0| move_cmd(1, q0, 0.6, 3.0), 300);
        // 5 % off: the KRC is the clock
        k.msr.intf.desired_cmd_sample_time = (T * 1.05) as f32;
        let t0 = core.state().robot_time_ns;
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.robot_time_ns - t0, (T * 1.05 * 1e9).round() as u64);
        assert_eq!(s.faults & fault::BAD_MSR, 0);
        // 25 % off (the old check took anything from 0.5 to 200 ms): refused, configured period
        k.msr.intf.desired_cmd_sample_time = (T * 1.25) as f32;
        let s = k.step(&mut core, &mut q);
        assert_eq!(
            s.robot_time_ns - t0,
            (T * 1.05 * 1e9).round() as u64 + (T * 1e9) as u64
        );
        assert_eq!(s.bad_msr_field, msr_field::CMD_SAMPLE_TIME);
        assert_ne!(s.faults & fault::BAD_MSR, 0);
        assert_eq!(s.result, motion_result::STOPPING);
        assert_eq!(s.stop_cause, stop_cause::BAD_MSR);
    }

    #[test]
    fn a_bad_msr_at_rest_counts_and_changes_nothing() {
        let (p, mut core, mut k, mut q) = commanding_core();
        let held = core.state().q_cmd_rad;
        k.msr.data.msr_jnt_pos[2] = f32::NAN;
        k.msr.data.cmd_jnt_pos[2] = f32::NAN;
        k.msr.intf.state = 9; // garbage state: no mode change from it
        q.push_back(queue(move_cmd(1, k.q, 0.1, 1.0), &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.servo_mode, servo_mode::COMMAND, "the mode stays");
        assert_eq!(s.reject_reason(), Some(RejectReason::NotCommanding));
        assert_eq!(s.faults & fault::BAD_MSR, 0, "nothing moved: no fault");
        assert_eq!(s.stats.bad_msrs, 1);
        assert_eq!(s.bad_msr_field, msr_field::STATE);
        assert_eq!(s.q_cmd_rad, held, "holds");
        assert!(all_finite(&s));
        assert_eq!(
            s.fri_state, FRI_STATE_CMD as u32,
            "the last good measurement stays"
        );
        // in monitor mode: the last good KRC command is mirrored, never a NaN
        let mut core = ServoCore::new(p);
        let mut k = FakeKrc::new();
        k.msr.intf.state = FRI_STATE_MON;
        let good = *core.cycle(&k.msr, 0, &mut k.stops, &mut q);
        k.fill();
        k.msr.data.cmd_jnt_pos_fri_offset[4] = f32::INFINITY;
        let c = *core.cycle(&k.msr, 0, &mut k.stops, &mut q);
        assert_eq!(core.state().servo_mode, servo_mode::MIRROR);
        assert_eq!(c.cmd.jnt_pos, good.cmd.jnt_pos);
    }

    #[test]
    fn bad_msrs_from_the_start_never_request_command_mode_and_mirror_the_krc() {
        let p = params();
        let mut core = ServoCore::new(p);
        let mut q = VecDeque::new();
        let mut k = FakeKrc::new();
        k.msr.intf.state = FRI_STATE_MON;
        k.msr.intf.desired_cmd_sample_time = (T * 1.25) as f32;
        let q0 = k.q;
        for _ in 0..20 {
            let c = *core.cycle(&k.msr, 0, &mut k.stops, &mut q);
            let s = core.state();
            assert_eq!(s.command_mode_requested, 0);
            assert_eq!(s.servo_mode, servo_mode::MIRROR);
            for j in 0..JOINTS {
                assert_eq!(
                    c.cmd.jnt_pos[j], q0[j] as f32,
                    "the KRC's own command, not 0"
                );
            }
            k.fill();
        }
        // the first good MSR: command mode is asked for
        k.msr.intf.desired_cmd_sample_time = T as f32;
        core.cycle(&k.msr, 0, &mut k.stops, &mut q);
        assert_eq!(core.state().command_mode_requested, 1);
    }

    // ---- contact monitor ----------------------------------------------------------------

    #[test]
    fn a_contact_above_the_collision_force_stops_with_collision_on_any_motion() {
        let p = params();
        let (mut core, mut k, mut q, before) =
            moving_core(p.clone(), |q0| move_cmd(1, q0, 0.6, 3.0), 500);
        assert!(
            before.iter().all(|s| s.guard_triggered == 0),
            "no guard on this motion"
        );
        k.msr.data.est_ext_tcp_ft[0] = (p.collision_force_n * 0.9) as f32;
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.result, motion_result::RUNNING, "below the limit");
        assert!((s.contact_force_n - p.collision_force_n * 0.9).abs() < 1e-3);
        k.msr.data.est_ext_tcp_ft[0] = (p.collision_force_n * 1.1) as f32;
        let mut states = vec![s];
        states.extend(run_until_idle(&mut k, &mut core, &mut q, 2000));
        let last = *states.last().unwrap();
        assert_eq!(
            (last.result, last.stop_cause),
            (motion_result::STOPPED, stop_cause::COLLISION)
        );
        assert_eq!(
            (last.collision_kind, last.faults & fault::COLLISION),
            (collision_kind::TCP_FORCE, fault::COLLISION)
        );
        assert!((last.collision_value - p.collision_force_n * 1.1).abs() < 1e-3);
        assert!(last.collision_tcp_pos_m.iter().any(|v| *v != 0.0));
        assert!(accel_ratio(&states, &p.guard_decel_radps2) <= 1.05);
        assert!(states.len() > 5, "a ramp, not a jump");
        q.push_back(queue(move_cmd(2, k.q, 0.1, 1.0), &p));
        assert_eq!(
            k.step(&mut core, &mut q).reject_reason(),
            Some(RejectReason::FaultLatched)
        );
        k.stops.post(StopKind::AckFaults);
        k.msr.data.est_ext_tcp_ft[0] = 0.0;
        k.step(&mut core, &mut q);
        q.push_back(queue(move_cmd(3, k.q, 0.1, 1.0), &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!((s.active_id, s.collision_kind), (3, collision_kind::NONE));
    }

    /// The wrench a payload of `mass` at `com_tool` hangs on the TCP and its joint torques, as a
    /// KRC that compensates the tool but not the payload reports them (base frame).
    fn payload_load(
        k: &FakeKrc,
        kin: &Lbr4,
        mass: f64,
        com_tool: [f64; 3],
    ) -> ([f32; 6], [f32; 7]) {
        let t = kin.fk_tool(&k.q);
        let w = nalgebra::Vector3::new(0.0, 0.0, -9.81 * mass);
        let r = t.rotation * nalgebra::Vector3::from(com_tool);
        let m = r.cross(&w);
        let jac = kin.jacobian_tool(&k.q);
        let tau = jac.transpose() * nalgebra::Vector6::new(w.x, w.y, w.z, m.x, m.y, m.z);
        (
            [w.x, w.y, w.z, m.z, m.y, m.x].map(|v| v as f32),
            std::array::from_fn(|j| tau[j] as f32),
        )
    }

    #[test]
    fn the_declared_payload_is_taken_out_of_the_force_and_the_joint_torques() {
        let p = params();
        let (mass, com) = (3.0, [0.0, 0.02, 0.04]); // 29.4 N: above the collision force
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        q.push_back(queue(
            move_cmd(1, k.q, 0.2, 1.0).with_payload(mass, com),
            &p,
        ));
        let mut states = Vec::new();
        for _ in 0..1000 {
            let (ft, tau) = payload_load(&k, &p.kin, mass, com);
            k.msr.data.est_ext_tcp_ft = ft;
            k.msr.data.est_ext_jnt_trq = tau;
            let s = k.step(&mut core, &mut q);
            states.push(s);
            if !s.is_moving() {
                break;
            }
        }
        let last = states.last().unwrap();
        assert_eq!(
            last.result,
            motion_result::FINISHED,
            "{}",
            last.stop_cause_name()
        );
        assert_eq!(last.payload_kg, mass);
        assert!(
            states.iter().all(|s| s.contact_force_n < 0.1),
            "compensated: {}",
            states.iter().map(|s| s.contact_force_n).fold(0.0, f64::max)
        );
        // the same load with nothing declared is a collision
        let (mut core, mut k, mut q, _) = moving_core(p.clone(), |q0| move_cmd(1, q0, 0.2, 1.0), 5);
        let (ft, tau) = payload_load(&k, &p.kin, mass, com);
        k.msr.data.est_ext_tcp_ft = ft;
        k.msr.data.est_ext_jnt_trq = tau;
        let s = k.step(&mut core, &mut q);
        assert_eq!(
            (s.stop_cause, s.collision_kind),
            (stop_cause::COLLISION, collision_kind::TCP_FORCE)
        );
    }

    #[test]
    fn a_joint_torque_above_its_limit_stops_with_collision() {
        let p = params();
        let (mut core, mut k, mut q, _) =
            moving_core(p.clone(), |q0| move_cmd(1, q0, 0.6, 3.0), 300);
        // a contact on the upper arm: a torque at A2, nothing at the TCP
        k.msr.data.est_ext_jnt_trq[1] = (p.collision_joint_torque_nm[1] + 2.0) as f32;
        let s = *run_until_idle(&mut k, &mut core, &mut q, 2000)
            .last()
            .unwrap();
        assert_eq!(
            (s.stop_cause, s.collision_kind, s.collision_joint),
            (stop_cause::COLLISION, collision_kind::JOINT_TORQUE, 1)
        );
        assert!((s.collision_value - (p.collision_joint_torque_nm[1] + 2.0)).abs() < 1e-3);
    }

    #[test]
    fn the_guard_looks_at_the_payload_compensated_force() {
        let p = params();
        let (mass, com) = (1.0, [0.0; 3]); // 9.81 N of weight vs a 5 N guard
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        let c = move_cmd(1, k.q, 0.2, 1.0)
            .with_guard(ForceGuard::new(guard_axis::NORM, guard_frame::BASE, 5.0))
            .with_payload(mass, com);
        q.push_back(queue(c, &p));
        for _ in 0..200 {
            let (ft, tau) = payload_load(&k, &p.kin, mass, com);
            k.msr.data.est_ext_tcp_ft = ft;
            k.msr.data.est_ext_jnt_trq = tau;
            k.step(&mut core, &mut q);
        }
        assert!(core.state().is_moving());
        assert_eq!(core.state().guard_triggered, 0, "the weight is no contact");
        // a real contact of 6 N up on top of the weight trips it
        let mut last = None;
        for _ in 0..1000 {
            let (mut ft, tau) = payload_load(&k, &p.kin, mass, com);
            ft[2] += 6.0;
            k.msr.data.est_ext_tcp_ft = ft;
            k.msr.data.est_ext_jnt_trq = tau;
            let s = k.step(&mut core, &mut q);
            last = Some(s);
            if !s.is_moving() {
                break;
            }
        }
        let s = last.unwrap();
        assert_eq!(s.result, motion_result::GUARD_TRIGGERED);
        assert!((s.guard_force_n - 6.0).abs() < 1e-3, "{}", s.guard_force_n);
    }

    #[test]
    fn a_contact_while_stopping_for_another_reason_escalates_to_a_collision_stop() {
        let p = params();
        let (mut core, mut k, mut q, _) =
            moving_core(p.clone(), |q0| move_cmd(1, q0, 0.6, 3.0), 500);
        k.stops.post(StopKind::Hold);
        let s = k.step(&mut core, &mut q);
        assert_eq!(
            (s.result, s.stop_cause),
            (motion_result::STOPPING, stop_cause::HOLD_COMMAND)
        );
        k.msr.data.est_ext_tcp_ft[1] = -40.0;
        let s = *run_until_idle(&mut k, &mut core, &mut q, 2000)
            .last()
            .unwrap();
        assert_eq!(
            (s.result, s.stop_cause, s.faults & fault::COLLISION),
            (
                motion_result::STOPPED,
                stop_cause::COLLISION,
                fault::COLLISION
            )
        );
    }

    #[test]
    fn a_declared_payload_out_of_range_is_rejected() {
        let (p, mut core, mut k, mut q) = commanding_core();
        q.push_back(queue(
            move_cmd(1, k.q, 0.1, 1.0).with_payload(9.0, [0.0; 3]),
            &p,
        ));
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.reject_reason(), Some(RejectReason::BadPayload));
    }

    // ---- leases -------------------------------------------------------------------------

    #[test]
    fn every_lease_is_capped_at_lease_max() {
        let mut p = params();
        p.lease_max_ns = 1_000_000_000;
        let mut core = ServoCore::new(p.clone());
        let mut k = FakeKrc::new();
        let mut q = VecDeque::new();
        k.step(&mut core, &mut q);
        let t0 = core.state().robot_time_ns;
        q.push_back(queue(move_cmd(1, k.q, 0.6, 3.0), &p)); // valid_until = u64::MAX
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.active_id, 1);
        assert!(s.valid_until_robot_time_ns <= t0 + 2 * (T * 1e9) as u64 + 1_000_000_000);
        // a keep-alive asking for a long lease gets lease_max from its arrival, no more
        for _ in 0..100 {
            k.step(&mut core, &mut q);
        }
        let now = core.state().robot_time_ns;
        q.push_back(queue(MotionCommand::keep_alive(2, 1, u64::MAX), &p));
        let s = k.step(&mut core, &mut q);
        assert_eq!(
            s.valid_until_robot_time_ns,
            now + (T * 1e9) as u64 + 1_000_000_000
        );
        // without further keep-alives the 3 s move stops after about a second
        let last = *run_until_idle(&mut k, &mut core, &mut q, 3000)
            .last()
            .unwrap();
        assert_eq!(
            (last.result, last.stop_cause),
            (motion_result::STOPPED, stop_cause::EXPIRED)
        );
        assert!(last.robot_time_s() < 1.8, "{}", last.robot_time_s());
    }

    // ---- FRI sequence -------------------------------------------------------------------

    #[test]
    fn a_sequence_reset_mid_motion_is_detected_within_three_msrs() {
        let p = params();
        let (mut core, mut k, mut q, _) =
            moving_core(p.clone(), |q0| move_cmd(1, q0, 0.6, 3.0), 300);
        let cycles = core.state().cycle;
        // a fresh session: the counter starts again 500 behind (the old check ignored 1000)
        k.seq = k.seq.wrapping_sub(500);
        k.fill();
        let mut answered_new = None;
        for i in 0..RESET_RUN as usize {
            let s = k.step(&mut core, &mut q);
            if s.cycle > cycles && answered_new.is_none() {
                answered_new = Some(i + 1);
            }
        }
        assert_eq!(
            answered_new,
            Some(RESET_RUN as usize),
            "the third MSR of the new count"
        );
        let s = *core.state();
        assert_eq!(s.stats.sequence_resets, 1);
        assert_eq!(
            (s.result, s.stop_cause, s.result_id),
            (motion_result::ABORTED, stop_cause::SEQUENCE_RESET, 1)
        );
        assert_ne!(s.faults & fault::COMMAND_MODE_LOST, 0);
        // and the new count runs on normally
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.cycle, cycles + 2);
        assert_eq!(s.stats.sequence_resets, 1);
    }

    #[test]
    fn late_and_duplicate_msrs_are_not_a_reset_and_a_leap_ahead_is() {
        let (_p, mut core, mut k, mut q) = commanding_core();
        for _ in 0..20 {
            let newest = k.msr;
            k.step(&mut core, &mut q);
            // the previous MSR twice more, and the one before it: stale, never a run
            let mut late = newest;
            core.cycle(&late, 0, &mut k.stops, &mut q);
            core.cycle(&late, 0, &mut k.stops, &mut q);
            late.head.send_seq_count = late.head.send_seq_count.wrapping_sub(1);
            core.cycle(&late, 0, &mut k.stops, &mut q);
        }
        assert_eq!(core.state().stats.sequence_resets, 0);
        assert_eq!(core.state().stats.stale_msrs, 60);
        k.seq = k.seq.wrapping_add(RESET_JUMP as u16);
        k.fill();
        let s = k.step(&mut core, &mut q);
        assert_eq!(s.stats.sequence_resets, 1);
    }
}
