//! `robot/state` payload: [`RobotState`], published by the servo every cycle (DESIGN.md §4).
//!
//! Enumerations are raw integers (see `motion.rs` for why); decode them with the helper methods.

use crate::kinematics::JOINTS;
use iceoryx2::prelude::*;

/// `servo_mode` codes: what the servo does with the KRC.
pub mod servo_mode {
    /// No MSR received yet (or the FRI link timed out).
    pub const WAITING: u32 = 0;
    /// Mirroring the KRC's command (monitor mode, drives off, quality UNACCEPTABLE, after a BAD stop).
    pub const MIRROR: u32 = 1;
    /// Commanding the robot (command mode, quality ≥ BAD).
    pub const COMMAND: u32 = 2;
}

/// `result` codes of the motion named by `result_id`.
pub mod motion_result {
    /// Nothing commanded yet.
    pub const IDLE: u32 = 0;
    /// Running.
    pub const RUNNING: u32 = 1;
    /// Reached its last knot (and no append followed).
    pub const FINISHED: u32 = 2;
    /// The force guard triggered; `guard_*` tell where. The arm stopped smoothly.
    pub const GUARD_TRIGGERED: u32 = 3;
    /// Rejected whole before it ran; `reject_reason` says why.
    pub const REJECTED: u32 = 4;
    /// Stopped smoothly (Stop/Hold, expiry, quality BAD, ran off the end); `stop_cause` says why.
    pub const STOPPED: u32 = 5;
    /// Decelerating along the path; becomes STOPPED / GUARD_TRIGGERED when at rest.
    pub const STOPPING: u32 = 6;
    /// Aborted at once because the KRC left command mode / quality UNACCEPTABLE / drives off.
    pub const ABORTED: u32 = 7;
}

/// `stop_cause` codes.
pub mod stop_cause {
    /// No stop.
    pub const NONE: u32 = 0;
    /// A `Stop` (on `robot/stop`, or on `robot/motion`).
    pub const STOP_COMMAND: u32 = 1;
    /// A `Hold` (on `robot/stop`, or on `robot/motion`).
    pub const HOLD_COMMAND: u32 = 2;
    /// `valid_until_robot_time_ns` expired during the motion.
    pub const EXPIRED: u32 = 3;
    /// FRI quality BAD while moving.
    pub const QUALITY_BAD: u32 = 4;
    /// The force guard.
    pub const GUARD: u32 = 5;
    /// The trajectory ended with a non-zero velocity and no `Append` arrived in time.
    pub const STARVED: u32 = 6;
    /// Quality UNACCEPTABLE (mirror at once).
    pub const QUALITY_UNACCEPTABLE: u32 = 7;
    /// The KRC left command mode (monitor mode).
    pub const MONITOR_MODE: u32 = 8;
    /// Drives off or drive error.
    pub const DRIVES_OFF: u32 = 9;
    /// A new `Trajectory` was rejected while nothing ran (no stop needed) — unused for stops.
    pub const REPLACED: u32 = 10;
    /// An MSR field the servo uses was non-finite or out of range (`bad_msr_field` names it).
    pub const BAD_MSR: u32 = 11;
    /// Contact: the payload-compensated external TCP force above `servo.collision_force_n`, or
    /// an external joint torque above `servo.collision_joint_torque_nm` (`collision_*` tell
    /// which and where).
    pub const COLLISION: u32 = 12;
    /// The KRC's sequence counter jumped back and continued from there: a fresh FRI session
    /// (aborted at once, like a lost command mode).
    pub const SEQUENCE_RESET: u32 = 13;

    /// snake_case name of a stop cause code.
    pub fn name(code: u32) -> &'static str {
        match code {
            NONE => "none",
            STOP_COMMAND => "stop_command",
            HOLD_COMMAND => "hold_command",
            EXPIRED => "expired",
            QUALITY_BAD => "quality_bad",
            GUARD => "guard",
            STARVED => "starved",
            QUALITY_UNACCEPTABLE => "quality_unacceptable",
            MONITOR_MODE => "monitor_mode",
            DRIVES_OFF => "drives_off",
            REPLACED => "replaced",
            BAD_MSR => "bad_msr",
            COLLISION => "collision",
            SEQUENCE_RESET => "sequence_reset",
            _ => "unknown",
        }
    }
}

/// Latched fault bits (`faults`). `AckFaults` on `robot/stop` clears them all; a new accepted
/// trajectory clears the motion-outcome bits (`COMMAND_EXPIRED`, `GUARD`, `QUALITY_BAD`) but never
/// `STOP_REQUESTED`. While one of [`fault::BLOCKING`] is latched every `Trajectory`/`Append` is
/// rejected whole (`stop_latched` for `STOP_REQUESTED`, `fault_latched` for the others).
pub mod fault {
    /// A command was rejected.
    pub const COMMAND_REJECTED: u32 = 1 << 0;
    /// A motion expired (stale supervisor).
    pub const COMMAND_EXPIRED: u32 = 1 << 1;
    /// Quality BAD stop.
    pub const QUALITY_BAD: u32 = 1 << 2;
    /// Quality UNACCEPTABLE / left command mode during a motion.
    pub const COMMAND_MODE_LOST: u32 = 1 << 3;
    /// The force guard triggered.
    pub const GUARD: u32 = 1 << 4;
    /// The final safety filter had to clamp a command (position or velocity).
    pub const SAFETY_CLAMP: u32 = 1 << 5;
    /// A receive timeout (no MSR within 1.5 periods).
    pub const FRI_TIMEOUT: u32 = 1 << 6;
    /// The command ring overflowed.
    pub const QUEUE_FULL: u32 = 1 << 7;
    /// Drives off or drive error while commanding.
    pub const DRIVES: u32 = 1 << 8;
    /// A `Stop` arrived on `robot/stop`: new trajectories are rejected until `AckFaults`.
    pub const STOP_REQUESTED: u32 = 1 << 9;
    /// An MSR field the servo uses was non-finite or out of range while moving (the motion
    /// stopped smoothly, or its force guard tripped); new trajectories are rejected until
    /// `AckFaults`.
    pub const BAD_MSR: u32 = 1 << 10;
    /// A contact stopped the motion (`stop_cause::COLLISION`); new trajectories are rejected
    /// until `AckFaults`.
    pub const COLLISION: u32 = 1 << 11;
    /// The faults that block new trajectories until `AckFaults`.
    pub const BLOCKING: u32 = STOP_REQUESTED | BAD_MSR | COLLISION;

    /// snake_case names of the set bits, lowest first (for logs and reports).
    pub fn names(bits: u32) -> impl Iterator<Item = &'static str> {
        const NAMES: [&str; 12] = [
            "command_rejected",
            "command_expired",
            "quality_bad",
            "command_mode_lost",
            "guard",
            "safety_clamp",
            "fri_timeout",
            "queue_full",
            "drives",
            "stop_requested",
            "bad_msr",
            "collision",
        ];
        NAMES
            .into_iter()
            .enumerate()
            .filter(move |(i, _)| bits & (1 << i) != 0)
            .map(|(_, n)| n)
    }
}

/// `bad_msr_field` codes: the MSR field a [`fault::BAD_MSR`] is about (the first one found).
pub mod msr_field {
    /// None.
    pub const NONE: u32 = 0;
    /// `intf.desiredCmdSampleTime`: not within ±10 % of `fri.period_s`.
    pub const CMD_SAMPLE_TIME: u32 = 1;
    /// `intf.state`: not one of OFF, MON, CMD.
    pub const STATE: u32 = 2;
    /// `intf.quality`: not one of UNACCEPTABLE .. PERFECT.
    pub const QUALITY: u32 = 3;
    /// `intf.timestamp`: not finite.
    pub const TIMESTAMP: u32 = 4;
    /// `data.msrJntPos`: not finite or outside the joint limits by more than the tolerance.
    pub const MSR_JNT_POS: u32 = 5;
    /// `data.cmdJntPos + cmdJntPosFriOffset`: not finite or outside the joint limits.
    pub const CMD_JNT_POS: u32 = 6;
    /// `data.msrCartPos`: not finite, not a rotation, or out of reach.
    pub const MSR_CART_POS: u32 = 7;
    /// `data.msrJntTrq`: not finite or above twice the joint's torque limit.
    pub const MSR_JNT_TRQ: u32 = 8;
    /// `data.estExtJntTrq`: not finite or above twice the joint's torque limit.
    pub const EST_EXT_JNT_TRQ: u32 = 9;
    /// `data.estExtTcpFT`: not finite or above the plausible range.
    pub const EST_EXT_TCP_FT: u32 = 10;
    /// `data.jacobian`: not finite or above the plausible range.
    pub const JACOBIAN: u32 = 11;

    /// The field's name as `fri-1x.md` §3 spells it.
    pub fn name(code: u32) -> &'static str {
        match code {
            NONE => "none",
            CMD_SAMPLE_TIME => "intf.desiredCmdSampleTime",
            STATE => "intf.state",
            QUALITY => "intf.quality",
            TIMESTAMP => "intf.timestamp",
            MSR_JNT_POS => "data.msrJntPos",
            CMD_JNT_POS => "data.cmdJntPos+cmdJntPosFriOffset",
            MSR_CART_POS => "data.msrCartPos",
            MSR_JNT_TRQ => "data.msrJntTrq",
            EST_EXT_JNT_TRQ => "data.estExtJntTrq",
            EST_EXT_TCP_FT => "data.estExtTcpFT",
            JACOBIAN => "data.jacobian",
            _ => "unknown",
        }
    }
}

/// `collision_kind` codes.
pub mod collision_kind {
    /// No collision.
    pub const NONE: u32 = 0;
    /// The payload-compensated external TCP force (`collision_value` in N).
    pub const TCP_FORCE: u32 = 1;
    /// An external joint torque (`collision_joint`, `collision_value` in Nm).
    pub const JOINT_TORQUE: u32 = 2;
}

/// Compact cycle statistics (since servo start).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tidyarm::v3::CycleStats")]
#[repr(C)]
pub struct CycleStats {
    /// Answered cycles.
    pub cycles: u64,
    /// Compute time (MSR received → CMD sent) of the last cycle, µs.
    pub compute_last_us: f64,
    /// Compute time p99, µs (updated periodically).
    pub compute_p99_us: f64,
    /// Compute time max, µs.
    pub compute_max_us: f64,
    /// MSR inter-arrival p99, µs.
    pub inter_arrival_p99_us: f64,
    /// MSR inter-arrival max, µs.
    pub inter_arrival_max_us: f64,
    /// Receive timeouts (no MSR within 1.5 T).
    pub timeouts: u64,
    /// Datagrams from an address other than the configured controller.
    pub foreign_datagrams: u64,
    /// Datagrams of the wrong size or id.
    pub bad_datagrams: u64,
    /// MSRs whose sequence counter skipped (lost MSRs, seen from the servo).
    pub msr_gaps: u64,
    /// Duplicate or late (reordered) MSRs, answered with the previous command unchanged.
    pub stale_msrs: u64,
    /// Commands received from `robot/motion`.
    pub commands_received: u64,
    /// Commands rejected.
    pub commands_rejected: u64,
    /// Cycles in which the TCP speed override slowed the trajectory.
    pub speed_override_cycles: u64,
    /// Global-allocator calls made on the RT thread since it entered its loop.
    pub rt_allocations: u64,
    /// Requests received on `robot/stop` (`Stop`, `Hold`, `AckFaults`; an unknown kind counts
    /// as a `Stop`).
    pub stop_requests: u64,
    /// Robot time of the cycle that last applied a `Stop` or `Hold` from `robot/stop`, ns
    /// (0 = none yet).
    pub last_stop_robot_time_ns: u64,
    /// Commands lost on `robot/motion` before the servo saw them: gaps in the ids of each
    /// publisher (a `MotionClient` numbers its commands +1 each; a new publisher starts afresh).
    pub motion_drops: u64,
    /// MSRs with a non-finite or out-of-range field the servo uses (`bad_msr_field`).
    pub bad_msrs: u64,
    /// KRC sequence counter resets (fresh FRI sessions) detected.
    pub sequence_resets: u64,
    /// FRI sessions: the controller's source port learnt from a first valid MSR.
    pub fri_sessions: u64,
}

/// The `robot/state` payload.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tidyarm::v3::RobotState")]
#[repr(C)]
pub struct RobotState {
    /// Servo cycle counter (MSRs answered).
    pub cycle: u64,
    /// Robot time = cycles × period, ns (the system clock of DESIGN.md §3).
    pub robot_time_ns: u64,
    /// CLOCK_MONOTONIC when the MSR of this cycle was received, ns.
    pub wall_time_ns: u64,
    /// FRI period (desiredCmdSampleTime), s.
    pub period_s: f64,
    /// KRC timestamp (intf.timestamp), s.
    pub krc_timestamp_s: f64,
    /// FRI state (0 OFF, 1 MON, 2 CMD), raw.
    pub fri_state: u32,
    /// FRI quality (0 UNACCEPTABLE .. 3 PERFECT), raw.
    pub fri_quality: u32,
    /// robot.power bits.
    pub drives_power: u32,
    /// robot.control (FRI_CTRL).
    pub control: u32,
    /// [`servo_mode`] code.
    pub servo_mode: u32,
    /// 1 while the servo asks the KRL program for command mode.
    pub command_mode_requested: u32,
    /// Measured joint positions, rad.
    pub q_msr_rad: [f64; JOINTS],
    /// Joint positions the servo commanded this cycle, rad.
    pub q_cmd_rad: [f64; JOINTS],
    /// Commanded joint velocities, rad/s.
    pub qd_cmd_radps: [f64; JOINTS],
    /// The KRC's own command (cmdJntPos + cmdJntPosFriOffset), rad.
    pub q_krc_cmd_rad: [f64; JOINTS],
    /// Measured joint torques, Nm.
    pub tau_msr_nm: [f64; JOINTS],
    /// Estimated external joint torques, Nm.
    pub tau_ext_nm: [f64; JOINTS],
    /// Measured TCP frame from the KRC (msrCartPos: 3×4 row-major, base frame), m.
    pub tcp_msr_pose: [f64; 12],
    /// TCP position of the *commanded* joints by the shared kinematics (base frame), m.
    pub tcp_cmd_pos_m: [f64; 3],
    /// TCP speed of the commanded motion from the measured Jacobian, m/s.
    pub tcp_speed_mps: f64,
    /// Estimated external TCP wrench as the KRC sends it [Fx,Fy,Fz,Tz,Ty,Tx] in its task frame
    /// (`servo.ext_wrench_frame`), N / Nm.
    pub ext_wrench_krc: [f64; 6],
    /// Estimated external TCP force in the base frame, N.
    pub ext_force_base_n: [f64; 3],
    /// Id of the motion being executed (0 = none).
    pub active_id: u64,
    /// Id of the last trajectory of the running chain (what an `Append` must follow).
    pub chain_last_id: u64,
    /// Time along the active trajectory, s.
    pub traj_time_s: f64,
    /// Duration of the active trajectory, s.
    pub traj_duration_s: f64,
    /// traj_time_s / traj_duration_s (0..1).
    pub progress: f64,
    /// Current time scale of the trajectory (1 = nominal; <1 slowed by the TCP speed override or a stop).
    pub time_scale: f64,
    /// 1 while the TCP speed override slows the trajectory.
    pub speed_override: u32,
    /// [`motion_result`] code of `result_id`.
    pub result: u32,
    /// The motion the result refers to.
    pub result_id: u64,
    /// [`stop_cause`] code when stopping/stopped.
    pub stop_cause: u32,
    /// Reject reason code (`RejectReason`) of the last rejected command, 0 = none.
    pub reject_reason: u32,
    /// Id of the last rejected command.
    pub rejected_id: u64,
    /// 1 once a guard triggered for `result_id`.
    pub guard_triggered: u32,
    /// Latched [`fault`] bits.
    pub faults: u32,
    /// Measured joints when the guard triggered, rad.
    pub guard_q_rad: [f64; JOINTS],
    /// Measured TCP position when the guard triggered (base frame), m.
    pub guard_tcp_pos_m: [f64; 3],
    /// Guard force (the checked component) at the trigger, N.
    pub guard_force_n: f64,
    /// Expiry of the running motion, robot time ns (0 = none); every lease is capped at
    /// `servo.lease_max_s` from the robot time it arrived.
    pub valid_until_robot_time_ns: u64,
    /// Payload of the active motion (`MotionCommand::payload_kg`), kg: its weight is taken out
    /// of the external force before the force guard and the contact monitor look at it.
    pub payload_kg: f64,
    /// The external force the contact monitor watches: estExtTcpFT in the base frame minus the
    /// payload's weight, N (magnitude).
    pub contact_force_n: f64,
    /// [`collision_kind`] of the last collision stop (0 = none since the last accepted
    /// trajectory).
    pub collision_kind: u32,
    /// Joint whose external torque tripped the contact monitor (with `JOINT_TORQUE`).
    pub collision_joint: u32,
    /// The value that tripped it: N (`TCP_FORCE`) or Nm (`JOINT_TORQUE`).
    pub collision_value: f64,
    /// Measured TCP position at the collision (base frame), m.
    pub collision_tcp_pos_m: [f64; 3],
    /// [`msr_field`] code of the last MSR field found invalid (0 = none yet).
    pub bad_msr_field: u32,
    /// Explicit padding.
    pub _pad: u32,
    /// Cycle statistics.
    pub stats: CycleStats,
}

impl Default for RobotState {
    fn default() -> Self {
        Self {
            cycle: 0,
            robot_time_ns: 0,
            wall_time_ns: 0,
            period_s: 0.0,
            krc_timestamp_s: 0.0,
            fri_state: 0,
            fri_quality: 0,
            drives_power: 0,
            control: 0,
            servo_mode: servo_mode::WAITING,
            command_mode_requested: 0,
            q_msr_rad: [0.0; JOINTS],
            q_cmd_rad: [0.0; JOINTS],
            qd_cmd_radps: [0.0; JOINTS],
            q_krc_cmd_rad: [0.0; JOINTS],
            tau_msr_nm: [0.0; JOINTS],
            tau_ext_nm: [0.0; JOINTS],
            tcp_msr_pose: [0.0; 12],
            tcp_cmd_pos_m: [0.0; 3],
            tcp_speed_mps: 0.0,
            ext_wrench_krc: [0.0; 6],
            ext_force_base_n: [0.0; 3],
            active_id: 0,
            chain_last_id: 0,
            traj_time_s: 0.0,
            traj_duration_s: 0.0,
            progress: 0.0,
            time_scale: 1.0,
            speed_override: 0,
            result: motion_result::IDLE,
            result_id: 0,
            stop_cause: stop_cause::NONE,
            reject_reason: 0,
            rejected_id: 0,
            guard_triggered: 0,
            faults: 0,
            guard_q_rad: [0.0; JOINTS],
            guard_tcp_pos_m: [0.0; 3],
            guard_force_n: 0.0,
            valid_until_robot_time_ns: 0,
            payload_kg: 0.0,
            contact_force_n: 0.0,
            collision_kind: collision_kind::NONE,
            collision_joint: 0,
            collision_value: 0.0,
            collision_tcp_pos_m: [0.0; 3],
            bad_msr_field: msr_field::NONE,
            _pad: 0,
            stats: CycleStats::default(),
        }
    }
}

impl RobotState {
    /// Robot time, s.
    pub fn robot_time_s(&self) -> f64 {
        self.robot_time_ns as f64 * 1e-9
    }
    /// Measured TCP position (msrCartPos indices 3, 7, 11), m.
    pub fn tcp_msr_pos_m(&self) -> [f64; 3] {
        [
            self.tcp_msr_pose[3],
            self.tcp_msr_pose[7],
            self.tcp_msr_pose[11],
        ]
    }
    /// True while a motion runs or decelerates.
    pub fn is_moving(&self) -> bool {
        matches!(
            self.result,
            motion_result::RUNNING | motion_result::STOPPING
        )
    }
    /// The reject reason, decoded.
    pub fn reject_reason(&self) -> Option<crate::trajectory::RejectReason> {
        crate::trajectory::RejectReason::from_code(self.reject_reason)
    }
    /// snake_case name of `stop_cause`.
    pub fn stop_cause_name(&self) -> &'static str {
        stop_cause::name(self.stop_cause)
    }
    /// What tripped the contact monitor, for an operator: `"external TCP force 41.2 N at (0.512,
    /// -0.130, 0.254) m"` or `"external torque of joint A4 12.5 Nm at …"`; None without a
    /// collision stop.
    pub fn collision_description(&self) -> Option<String> {
        let [x, y, z] = self.collision_tcp_pos_m;
        let what = match self.collision_kind {
            collision_kind::TCP_FORCE => {
                format!("external TCP force {:.1} N", self.collision_value)
            }
            collision_kind::JOINT_TORQUE => format!(
                "external torque of joint A{} {:.1} Nm",
                self.collision_joint + 1,
                self.collision_value
            ),
            _ => return None,
        };
        Some(format!("{what} at ({x:.3}, {y:.3}, {z:.3}) m"))
    }
    /// snake_case name of `result`.
    pub fn result_name(&self) -> &'static str {
        match self.result {
            motion_result::IDLE => "idle",
            motion_result::RUNNING => "running",
            motion_result::FINISHED => "finished",
            motion_result::GUARD_TRIGGERED => "guard_triggered",
            motion_result::REJECTED => "rejected",
            motion_result::STOPPED => "stopped",
            motion_result::STOPPING => "stopping",
            motion_result::ABORTED => "aborted",
            _ => "unknown",
        }
    }
}
