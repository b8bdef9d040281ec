//! `robot/motion` payload: the [`MotionCommand`] of DESIGN.md §4.1.
//!
//! The payload crosses a process boundary and the servo treats it as untrusted, so every
//! enumeration is carried as a raw integer (an invalid discriminant of a Rust enum in shared
//! memory would be undefined behaviour) and decoded with [`MotionCommand::kind`].
//!
//! ```
//! use shared_types::motion::{Knot, MotionCommand, MotionKind};
//! let mut cmd = MotionCommand::trajectory(7, 2_000_000_000);
//! cmd.push_knot(Knot::new(0.0, [0.0; 7], [0.0; 7])).unwrap();
//! cmd.push_knot(Knot::new(1.0, [0.1; 7], [0.0; 7])).unwrap();
//! assert_eq!(cmd.kind(), Ok(MotionKind::Trajectory));
//! assert_eq!(cmd.knots().len(), 2);
//! ```

use crate::kinematics::JOINTS;
use iceoryx2::prelude::*;

/// Knot capacity of one command (DESIGN.md §4.1 asks for at least 256).
pub const MAX_KNOTS: usize = 256;
/// Largest payload a command may declare, kg (the LBR4's rated payload).
pub const MAX_PAYLOAD_KG: f64 = 7.0;
/// Largest distance of a declared payload's centre of mass from the TCP, m.
pub const MAX_PAYLOAD_COM_M: f64 = 0.5;

/// Raw `kind` codes.
pub mod kind_code {
    /// A new trajectory (replaces whatever runs; must start at the current command).
    pub const TRAJECTORY: u32 = 1;
    /// Continues trajectory `ref_id` without a stop; starts at its last knot.
    pub const APPEND: u32 = 2;
    /// Smooth stop, then hold the position (the motion is finished as `Stopped`).
    pub const HOLD: u32 = 3;
    /// Smooth stop, discard any appended trajectory. Neither clears nor latches a fault: only
    /// `AckFaults` on `robot/stop` clears latched faults, and the latching stop is `robot/stop`'s
    /// `Stop` (`shared_types::stop`).
    pub const STOP: u32 = 4;
    /// Extends `valid_until_robot_time_ns` of the running motion `ref_id`.
    pub const KEEP_ALIVE: u32 = 5;
}

/// Decoded kind of a [`MotionCommand`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionKind {
    /// A new trajectory.
    Trajectory,
    /// Continue trajectory `follows_id` without a stop.
    Append {
        /// Id of the trajectory (or append) this one continues.
        follows_id: u64,
    },
    /// Smooth stop and hold.
    Hold,
    /// Smooth stop, drop queued appends.
    Stop,
    /// Keep motion `id` alive until the command's `valid_until_robot_time_ns`.
    KeepAlive {
        /// Id of the motion to extend.
        id: u64,
    },
}

/// Force guard axis codes.
pub mod guard_axis {
    /// Force component along x of the guard frame.
    pub const X: u32 = 0;
    /// Force component along y.
    pub const Y: u32 = 1;
    /// Force component along z.
    pub const Z: u32 = 2;
    /// Magnitude of the force vector.
    pub const NORM: u32 = 3;
}

/// Force guard frame codes.
pub mod guard_frame {
    /// Robot base frame.
    pub const BASE: u32 = 0;
    /// Tool (TCP) frame.
    pub const TOOL: u32 = 1;
}

/// One trajectory knot: time from the start of its command, joint position, velocity and
/// (when the command's `has_qdd` is set) acceleration.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tidyarm::v1::Knot")]
#[repr(C)]
pub struct Knot {
    /// Time from the start of the command, s.
    pub t_s: f64,
    /// Joint positions, rad.
    pub q_rad: [f64; JOINTS],
    /// Joint velocities, rad/s.
    pub qd_radps: [f64; JOINTS],
    /// Joint accelerations, rad/s² (ignored unless `has_qdd != 0`).
    pub qdd_radps2: [f64; JOINTS],
}

impl Knot {
    /// A knot without acceleration.
    pub fn new(t_s: f64, q_rad: [f64; JOINTS], qd_radps: [f64; JOINTS]) -> Self {
        Self {
            t_s,
            q_rad,
            qd_radps,
            qdd_radps2: [0.0; JOINTS],
        }
    }
    /// A knot with acceleration.
    pub fn with_qdd(
        t_s: f64,
        q_rad: [f64; JOINTS],
        qd_radps: [f64; JOINTS],
        qdd_radps2: [f64; JOINTS],
    ) -> Self {
        Self {
            t_s,
            q_rad,
            qd_radps,
            qdd_radps2,
        }
    }
}

/// Optional force guard: stop smoothly when the estimated external TCP force along `axis` of
/// `frame` reaches `threshold_n` (absolute value), and report where.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tidyarm::v1::ForceGuard")]
#[repr(C)]
pub struct ForceGuard {
    /// 0 = no guard, 1 = guard active.
    pub enabled: u32,
    /// [`guard_axis`] code.
    pub axis: u32,
    /// [`guard_frame`] code.
    pub frame: u32,
    /// Explicit padding.
    pub _pad: u32,
    /// Trigger threshold, N (> 0).
    pub threshold_n: f64,
}

impl ForceGuard {
    /// An active guard.
    pub fn new(axis: u32, frame: u32, threshold_n: f64) -> Self {
        Self {
            enabled: 1,
            axis,
            frame,
            _pad: 0,
            threshold_n,
        }
    }
}

/// Optional limits tighter than the servo's configured ones (a value ≤ 0 or non-finite
/// entry means "use the configured limit"; a looser value is ignored: the tighter wins).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tidyarm::v1::LimitOverride")]
#[repr(C)]
pub struct LimitOverride {
    /// 0 = ignore this block.
    pub enabled: u32,
    /// Explicit padding.
    pub _pad: u32,
    /// Joint velocity limits, rad/s.
    pub qd_max_radps: [f64; JOINTS],
    /// Joint acceleration limits, rad/s².
    pub qdd_max_radps2: [f64; JOINTS],
    /// TCP speed limit, m/s.
    pub tcp_speed_max_mps: f64,
}

/// A `robot/motion` command (DESIGN.md §4.1).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tidyarm::v2::MotionCommand")]
#[repr(C)]
pub struct MotionCommand {
    /// Command id, unique per sender; non-zero.
    pub id: u64,
    /// [`kind_code`] value.
    pub kind: u32,
    /// Number of valid entries in `knots`.
    pub n_knots: u32,
    /// `follows_id` for Append, `id` for KeepAlive, 0 otherwise.
    pub ref_id: u64,
    /// The command (and the motion it starts or extends) expires at this robot time, ns.
    pub valid_until_robot_time_ns: u64,
    /// Robot time the sender's data refers to (time of validity), ns.
    pub stamp_robot_time_ns: u64,
    /// Monotonic wall time (CLOCK_MONOTONIC) the sender's data refers to, ns.
    pub stamp_wall_ns: u64,
    /// 1 when knots carry accelerations (quintic Hermite), 0 for cubic Hermite.
    pub has_qdd: u32,
    /// Explicit padding.
    pub _pad: u32,
    /// Optional force guard.
    pub guard: ForceGuard,
    /// Optional tighter limits.
    pub limits: LimitOverride,
    /// Mass the gripper holds during this motion (its estimate), kg; 0 = nothing held. The
    /// servo takes its weight out of the estimated external force before the force guard and
    /// the contact monitor (`servo.collision_force_n`) look at it. 0 ..= [`MAX_PAYLOAD_KG`].
    pub payload_kg: f64,
    /// The payload's centre of mass in the tool (TCP) frame, m (for the joint torques its
    /// weight causes); |c| ≤ [`MAX_PAYLOAD_COM_M`].
    pub payload_com_tool_m: [f64; 3],
    /// Knots; only `..n_knots` are meaningful.
    pub knots: [Knot; MAX_KNOTS],
}

impl Default for MotionCommand {
    fn default() -> Self {
        Self {
            id: 0,
            kind: 0,
            n_knots: 0,
            ref_id: 0,
            valid_until_robot_time_ns: 0,
            stamp_robot_time_ns: 0,
            stamp_wall_ns: 0,
            has_qdd: 0,
            _pad: 0,
            guard: ForceGuard::default(),
            limits: LimitOverride::default(),
            payload_kg: 0.0,
            payload_com_tool_m: [0.0; 3],
            knots: [Knot::default(); MAX_KNOTS],
        }
    }
}

/// Error of [`MotionCommand::kind`] and [`MotionCommand::push_knot`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum MotionCommandError {
    /// The raw kind is not a [`kind_code`].
    #[error("unable to decode motion command since kind {0} is not one of 1..=5")]
    UnknownKind(u32),
    /// The knot array is full.
    #[error("unable to add a knot since the command already holds {MAX_KNOTS} knots")]
    Full,
}

impl MotionCommand {
    fn with_kind(id: u64, kind: u32, ref_id: u64, valid_until_robot_time_ns: u64) -> Self {
        Self {
            id,
            kind,
            ref_id,
            valid_until_robot_time_ns,
            ..Self::default()
        }
    }
    /// An empty `Trajectory` command; add knots with [`push_knot`](Self::push_knot).
    pub fn trajectory(id: u64, valid_until_robot_time_ns: u64) -> Self {
        Self::with_kind(id, kind_code::TRAJECTORY, 0, valid_until_robot_time_ns)
    }
    /// An empty `Append { follows_id }` command.
    pub fn append(id: u64, follows_id: u64, valid_until_robot_time_ns: u64) -> Self {
        Self::with_kind(id, kind_code::APPEND, follows_id, valid_until_robot_time_ns)
    }
    /// A `Hold` command.
    pub fn hold(id: u64) -> Self {
        Self::with_kind(id, kind_code::HOLD, 0, u64::MAX)
    }
    /// A `Stop` command.
    pub fn stop(id: u64) -> Self {
        Self::with_kind(id, kind_code::STOP, 0, u64::MAX)
    }
    /// A `KeepAlive { id: motion_id }` command.
    pub fn keep_alive(id: u64, motion_id: u64, valid_until_robot_time_ns: u64) -> Self {
        Self::with_kind(
            id,
            kind_code::KEEP_ALIVE,
            motion_id,
            valid_until_robot_time_ns,
        )
    }

    /// Decodes the raw kind.
    pub fn kind(&self) -> Result<MotionKind, MotionCommandError> {
        match self.kind {
            kind_code::TRAJECTORY => Ok(MotionKind::Trajectory),
            kind_code::APPEND => Ok(MotionKind::Append {
                follows_id: self.ref_id,
            }),
            kind_code::HOLD => Ok(MotionKind::Hold),
            kind_code::STOP => Ok(MotionKind::Stop),
            kind_code::KEEP_ALIVE => Ok(MotionKind::KeepAlive { id: self.ref_id }),
            k => Err(MotionCommandError::UnknownKind(k)),
        }
    }

    /// True for `Trajectory` and `Append`.
    pub fn carries_knots(&self) -> bool {
        matches!(self.kind, kind_code::TRAJECTORY | kind_code::APPEND)
    }

    /// The valid knots (clamped to the capacity, so a hostile `n_knots` cannot overrun).
    pub fn knots(&self) -> &[Knot] {
        &self.knots[..(self.n_knots as usize).min(MAX_KNOTS)]
    }

    /// Appends a knot.
    pub fn push_knot(&mut self, k: Knot) -> Result<(), MotionCommandError> {
        let n = self.n_knots as usize;
        if n >= MAX_KNOTS {
            return Err(MotionCommandError::Full);
        }
        self.knots[n] = k;
        self.n_knots += 1;
        Ok(())
    }

    /// Duration of the trajectory (time of the last knot), s; 0 without knots.
    pub fn duration_s(&self) -> f64 {
        self.knots().last().map_or(0.0, |k| k.t_s)
    }

    /// Sets a force guard.
    pub fn with_guard(mut self, guard: ForceGuard) -> Self {
        self.guard = guard;
        self
    }

    /// Declares the payload held during this motion: its estimated mass (kg) and centre of mass
    /// in the tool frame (m). The sender sets it on every `Trajectory` and `Append` that moves
    /// with an object in the jaws.
    pub fn with_payload(mut self, mass_kg: f64, com_tool_m: [f64; 3]) -> Self {
        self.set_payload(mass_kg, com_tool_m);
        self
    }

    /// [`with_payload`](Self::with_payload) in place.
    pub fn set_payload(&mut self, mass_kg: f64, com_tool_m: [f64; 3]) {
        self.payload_kg = mass_kg;
        self.payload_com_tool_m = com_tool_m;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_round_trip() {
        assert_eq!(
            MotionCommand::append(2, 1, 5).kind(),
            Ok(MotionKind::Append { follows_id: 1 })
        );
        assert_eq!(
            MotionCommand::keep_alive(3, 1, 5).kind(),
            Ok(MotionKind::KeepAlive { id: 1 })
        );
        assert_eq!(MotionCommand::hold(4).kind(), Ok(MotionKind::Hold));
        assert_eq!(MotionCommand::stop(5).kind(), Ok(MotionKind::Stop));
        let mut c = MotionCommand::stop(5);
        c.kind = 99;
        assert_eq!(c.kind(), Err(MotionCommandError::UnknownKind(99)));
    }

    #[test]
    fn hostile_knot_count_is_clamped_and_capacity_enforced() {
        let mut c = MotionCommand::trajectory(1, 0);
        c.n_knots = u32::MAX;
        assert_eq!(c.knots().len(), MAX_KNOTS);
        let mut c = MotionCommand::trajectory(1, 0);
        for i in 0..MAX_KNOTS {
            c.push_knot(Knot::new(i as f64, [0.0; 7], [0.0; 7]))
                .unwrap();
        }
        assert_eq!(c.push_knot(Knot::default()), Err(MotionCommandError::Full));
        const { assert!(MAX_KNOTS >= 256) };
    }

    #[test]
    fn payload_setter_fills_both_fields() {
        let c = MotionCommand::trajectory(1, 0).with_payload(0.25, [0.0, 0.0, 0.03]);
        assert_eq!(
            (c.payload_kg, c.payload_com_tool_m),
            (0.25, [0.0, 0.0, 0.03])
        );
        assert_eq!(MotionCommand::default().payload_kg, 0.0);
    }

    #[test]
    fn layout_has_no_implicit_padding() {
        // 8 id + 4 kind + 4 n + 8 ref + 3*8 stamps + 4+4 + guard 24 + limits 8+112+8
        // + payload 8+24 + knots
        let knot = 8 + 3 * 7 * 8;
        assert_eq!(size_of::<Knot>(), knot);
        assert_eq!(size_of::<ForceGuard>(), 24);
        assert_eq!(size_of::<LimitOverride>(), 128);
        assert_eq!(
            size_of::<MotionCommand>(),
            56 + 24 + 128 + 32 + MAX_KNOTS * knot
        );
    }
}
