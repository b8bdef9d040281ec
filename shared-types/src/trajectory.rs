//! Joint trajectory interpolation and validation — the one implementation the servo executes and
//! the planners check against (DESIGN.md §4.1, §5).
//!
//! Between two knots the motion is a quintic Hermite polynomial when the command carries
//! accelerations (`has_qdd != 0`: position, velocity and acceleration match at both knots) and a
//! cubic Hermite polynomial otherwise (position and velocity match).
//!
//! [`validate_trajectory`] = [`validate_shape`] (everything that depends only on the command: knot
//! count and times, finiteness, joint limits with margin, velocity, acceleration and TCP speed,
//! sampled at every cycle) + [`check_start`] (the first knot matches the state the motion starts
//! from). The servo runs the expensive shape check on a helper thread and the cheap start check on
//! its real-time thread when the command becomes active.
//!
//! ```
//! use shared_types::kinematics::{Lbr4, THESIS_START_Q_RAD};
//! use shared_types::motion::{Knot, MotionCommand};
//! use shared_types::trajectory::{validate_trajectory, StartState, TrajectoryLimits};
//! let q0 = THESIS_START_Q_RAD;
//! let mut q1 = q0;
//! q1[0] += 0.2;
//! let mut cmd = MotionCommand::trajectory(1, u64::MAX);
//! cmd.push_knot(Knot::new(0.0, q0, [0.0; 7])).unwrap();
//! cmd.push_knot(Knot::new(2.0, q1, [0.0; 7])).unwrap();
//! let limits = TrajectoryLimits::lbr4_default();
//! let start = StartState::at_rest(q0);
//! assert!(validate_trajectory(&cmd, &limits, &Lbr4::default(), 0.002, &start).is_ok());
//! ```

use crate::kinematics::{
    JOINTS, JointVector, Lbr4, Q_MAX_RAD, Q_MIN_RAD, QD_MAX_RADPS, QDD_MAX_RADPS2,
};
use crate::motion::{
    Knot, LimitOverride, MAX_KNOTS, MAX_PAYLOAD_COM_M, MAX_PAYLOAD_KG, MotionCommand, guard_axis,
    guard_frame,
};

/// Longest trajectory a single command may describe, s (bounds the validation work).
pub const MAX_DURATION_S: f64 = 600.0;
/// Shortest knot interval, s.
pub const MIN_KNOT_INTERVAL_S: f64 = 1e-6;
/// Relative tolerance on velocity/acceleration/speed limits (floating-point slack only).
const LIMIT_SLACK: f64 = 1e-9;

/// Position, velocity and acceleration of all joints at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointSample {
    /// rad
    pub q_rad: JointVector,
    /// rad/s
    pub qd_radps: JointVector,
    /// rad/s²
    pub qdd_radps2: JointVector,
}

/// Polynomial coefficients (in normalised segment time u ∈ [0, 1]) of one joint on one segment.
#[inline]
fn coeffs(a: &Knot, b: &Knot, j: usize, h: f64, quintic: bool) -> [f64; 6] {
    let q0 = a.q_rad[j];
    let q1 = b.q_rad[j];
    let v0 = a.qd_radps[j] * h;
    let v1 = b.qd_radps[j] * h;
    let dq = q1 - q0;
    if quintic {
        let a0 = a.qdd_radps2[j] * h * h;
        let a1 = b.qdd_radps2[j] * h * h;
        [
            q0,
            v0,
            0.5 * a0,
            10.0 * dq - 6.0 * v0 - 4.0 * v1 - 0.5 * (3.0 * a0 - a1),
            -15.0 * dq + 8.0 * v0 + 7.0 * v1 + 0.5 * (3.0 * a0 - 2.0 * a1),
            6.0 * dq - 3.0 * v0 - 3.0 * v1 - 0.5 * (a0 - a1),
        ]
    } else {
        [
            q0,
            v0,
            3.0 * dq - 2.0 * v0 - v1,
            -2.0 * dq + v0 + v1,
            0.0,
            0.0,
        ]
    }
}

/// Samples segment `a → b` at time `t` (absolute, same time base as the knots).
#[inline]
pub fn sample_segment(a: &Knot, b: &Knot, quintic: bool, t: f64) -> JointSample {
    let h = b.t_s - a.t_s;
    let u = ((t - a.t_s) / h).clamp(0.0, 1.0);
    let mut s = JointSample::default();
    for j in 0..JOINTS {
        let c = coeffs(a, b, j, h, quintic);
        s.q_rad[j] = c[0] + u * (c[1] + u * (c[2] + u * (c[3] + u * (c[4] + u * c[5]))));
        let dp = c[1] + u * (2.0 * c[2] + u * (3.0 * c[3] + u * (4.0 * c[4] + u * 5.0 * c[5])));
        let ddp = 2.0 * c[2] + u * (6.0 * c[3] + u * (12.0 * c[4] + u * 20.0 * c[5]));
        s.qd_radps[j] = dp / h;
        s.qdd_radps2[j] = ddp / (h * h);
    }
    s
}

/// Samples a knot sequence at time `t`. `hint` is the segment index to start searching from (keep
/// it between calls for O(1) sequential sampling). Before the first knot the first knot is
/// returned, after the last knot the last knot (with its velocity and acceleration).
/// Allocation-free; usable on the real-time thread.
#[inline]
pub fn sample(knots: &[Knot], quintic: bool, t: f64, hint: &mut usize) -> JointSample {
    let n = knots.len();
    if n == 0 {
        return JointSample::default();
    }
    let knot_sample = |k: &Knot| JointSample {
        q_rad: k.q_rad,
        qd_radps: k.qd_radps,
        qdd_radps2: if quintic { k.qdd_radps2 } else { [0.0; JOINTS] },
    };
    if n == 1 || t <= knots[0].t_s {
        return knot_sample(&knots[0]);
    }
    if t >= knots[n - 1].t_s {
        *hint = n - 2;
        let mut s = knot_sample(&knots[n - 1]);
        if !quintic {
            // cubic: the acceleration at the end of the last segment
            s.qdd_radps2 =
                sample_segment(&knots[n - 2], &knots[n - 1], false, knots[n - 1].t_s).qdd_radps2;
        }
        return s;
    }
    let mut i = (*hint).min(n - 2);
    while i > 0 && t < knots[i].t_s {
        i -= 1;
    }
    while i + 2 < n && t >= knots[i + 1].t_s {
        i += 1;
    }
    *hint = i;
    sample_segment(&knots[i], &knots[i + 1], quintic, t)
}

/// Samples a command's trajectory at time `t` from its start.
pub fn sample_command(cmd: &MotionCommand, t: f64, hint: &mut usize) -> JointSample {
    sample(cmd.knots(), cmd.has_qdd != 0, t, hint)
}

/// The limits a trajectory is checked against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryLimits {
    /// Lower joint limits, rad (before the margin).
    pub q_min_rad: JointVector,
    /// Upper joint limits, rad (before the margin).
    pub q_max_rad: JointVector,
    /// Margin kept inside the joint limits, rad.
    pub position_margin_rad: f64,
    /// Joint velocity limits, rad/s.
    pub qd_max_radps: JointVector,
    /// Joint acceleration limits, rad/s².
    pub qdd_max_radps2: JointVector,
    /// TCP speed limit, m/s.
    pub tcp_speed_max_mps: f64,
    /// Allowed distance between the first knot and the start state, per joint, rad.
    pub start_tolerance_rad: f64,
    /// Allowed velocity difference between the first knot and the start state, rad/s.
    pub start_velocity_tolerance_radps: f64,
}

impl TrajectoryLimits {
    /// The LBR4 limits of fri-1x.md §10 with a 1° margin, 0.25 m/s TCP speed.
    pub fn lbr4_default() -> Self {
        Self {
            q_min_rad: Q_MIN_RAD,
            q_max_rad: Q_MAX_RAD,
            position_margin_rad: 1.0_f64.to_radians(),
            qd_max_radps: QD_MAX_RADPS,
            qdd_max_radps2: QDD_MAX_RADPS2,
            tcp_speed_max_mps: 0.25,
            start_tolerance_rad: 0.002,
            start_velocity_tolerance_radps: 0.02,
        }
    }

    /// These limits tightened by a command's optional [`LimitOverride`] (looser values are ignored).
    pub fn tightened(&self, o: &LimitOverride) -> Self {
        let mut l = *self;
        if o.enabled == 0 {
            return l;
        }
        let tight = |cur: f64, v: f64| {
            if v.is_finite() && v > 0.0 {
                cur.min(v)
            } else {
                cur
            }
        };
        for j in 0..JOINTS {
            l.qd_max_radps[j] = tight(l.qd_max_radps[j], o.qd_max_radps[j]);
            l.qdd_max_radps2[j] = tight(l.qdd_max_radps2[j], o.qdd_max_radps2[j]);
        }
        l.tcp_speed_max_mps = tight(l.tcp_speed_max_mps, o.tcp_speed_max_mps);
        l
    }
}

/// Why a trajectory (or command) was rejected. The discriminant is the wire code carried in
/// `RobotState` (`tidyarm::v2`); 0 means "no rejection".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum RejectReason {
    /// The `kind` field is not a known kind.
    UnknownKind = 1,
    /// Fewer than two knots.
    TooFewKnots = 2,
    /// `n_knots` larger than [`MAX_KNOTS`].
    TooManyKnots = 3,
    /// A NaN or infinite number in a knot, the guard or the limits.
    NonFinite = 4,
    /// First knot time not 0, times not strictly increasing, or longer than [`MAX_DURATION_S`].
    BadKnotTimes = 5,
    /// A sampled position outside the joint limits minus the margin.
    JointLimit = 6,
    /// A sampled joint velocity above its limit.
    Velocity = 7,
    /// A sampled joint acceleration above its limit.
    Acceleration = 8,
    /// A sampled TCP speed above the limit.
    TcpSpeed = 9,
    /// The first knot is not at the start state (position or velocity).
    DiscontinuousStart = 10,
    /// An `Append` whose `follows_id` is not the last trajectory of the running motion.
    AppendMismatch = 11,
    /// `valid_until_robot_time_ns` had already passed when the command arrived.
    Expired = 12,
    /// The servo's command ring was full.
    QueueFull = 13,
    /// The servo is not commanding the robot (monitor mode, drives off, quality too low).
    NotCommanding = 14,
    /// The force guard has a bad axis, frame or threshold.
    BadGuard = 15,
    /// A command id of 0.
    BadId = 16,
    /// A `Stop` from `robot/stop` is latched: nothing moves until an `AckFaults`.
    StopLatched = 17,
    /// The declared payload is non-finite, negative, above `MAX_PAYLOAD_KG` or its centre of
    /// mass farther than `MAX_PAYLOAD_COM_M` from the TCP.
    BadPayload = 18,
    /// A `COLLISION` or `BAD_MSR` fault is latched: nothing moves until an `AckFaults`.
    FaultLatched = 19,
}

impl RejectReason {
    /// Every reason, for tables and tests.
    pub const ALL: [RejectReason; 19] = [
        Self::UnknownKind,
        Self::TooFewKnots,
        Self::TooManyKnots,
        Self::NonFinite,
        Self::BadKnotTimes,
        Self::JointLimit,
        Self::Velocity,
        Self::Acceleration,
        Self::TcpSpeed,
        Self::DiscontinuousStart,
        Self::AppendMismatch,
        Self::Expired,
        Self::QueueFull,
        Self::NotCommanding,
        Self::BadGuard,
        Self::BadId,
        Self::StopLatched,
        Self::BadPayload,
        Self::FaultLatched,
    ];
    /// Wire code.
    pub fn code(self) -> u32 {
        self as u32
    }
    /// Decodes a wire code (0 and unknown codes give `None`).
    pub fn from_code(c: u32) -> Option<Self> {
        Self::ALL.iter().copied().find(|r| r.code() == c)
    }
    /// snake_case name for JSON reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::UnknownKind => "unknown_kind",
            Self::TooFewKnots => "too_few_knots",
            Self::TooManyKnots => "too_many_knots",
            Self::NonFinite => "non_finite",
            Self::BadKnotTimes => "bad_knot_times",
            Self::JointLimit => "joint_limit",
            Self::Velocity => "velocity",
            Self::Acceleration => "acceleration",
            Self::TcpSpeed => "tcp_speed",
            Self::DiscontinuousStart => "discontinuous_start",
            Self::AppendMismatch => "append_mismatch",
            Self::Expired => "expired",
            Self::QueueFull => "queue_full",
            Self::NotCommanding => "not_commanding",
            Self::BadGuard => "bad_guard",
            Self::BadId => "bad_id",
            Self::StopLatched => "stop_latched",
            Self::BadPayload => "bad_payload",
            Self::FaultLatched => "fault_latched",
        }
    }
}

/// A rejection with where it happened.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error(
    "unable to accept trajectory since {} (knot {knot}, joint {joint}, t {t_s} s: value {value} vs limit {limit})",
    reason.name()
)]
pub struct Rejection {
    /// The reason code.
    pub reason: RejectReason,
    /// Knot index (or `u32::MAX` when not knot-specific).
    pub knot: u32,
    /// Joint index (or `u32::MAX`).
    pub joint: u32,
    /// Trajectory time, s.
    pub t_s: f64,
    /// Offending value.
    pub value: f64,
    /// The limit it broke.
    pub limit: f64,
}

impl Rejection {
    /// A rejection without location details.
    pub fn new(reason: RejectReason) -> Self {
        Self {
            reason,
            knot: u32::MAX,
            joint: u32::MAX,
            t_s: f64::NAN,
            value: f64::NAN,
            limit: f64::NAN,
        }
    }
    fn at(
        reason: RejectReason,
        knot: usize,
        joint: usize,
        t_s: f64,
        value: f64,
        limit: f64,
    ) -> Self {
        Self {
            reason,
            knot: knot as u32,
            joint: joint as u32,
            t_s,
            value,
            limit,
        }
    }
}

/// Summary of an accepted shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeInfo {
    /// Duration, s.
    pub duration_s: f64,
    /// Largest sampled TCP speed, m/s.
    pub max_tcp_speed_mps: f64,
    /// Number of cycle samples checked.
    pub samples: usize,
}

/// The state a trajectory must start from: the current command for a `Trajectory`, the previous
/// trajectory's last knot for an `Append`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartState {
    /// rad
    pub q_rad: JointVector,
    /// rad/s
    pub qd_radps: JointVector,
}

impl StartState {
    /// Standing still at `q_rad`.
    pub fn at_rest(q_rad: JointVector) -> Self {
        Self {
            q_rad,
            qd_radps: [0.0; JOINTS],
        }
    }
}

/// Checks the command's guard fields.
pub fn validate_guard(cmd: &MotionCommand) -> Result<(), Rejection> {
    let g = &cmd.guard;
    if g.enabled == 0 {
        return Ok(());
    }
    if !g.threshold_n.is_finite() {
        return Err(Rejection::new(RejectReason::NonFinite));
    }
    if g.threshold_n <= 0.0 || g.axis > guard_axis::NORM || g.frame > guard_frame::TOOL {
        let mut r = Rejection::new(RejectReason::BadGuard);
        r.value = g.threshold_n;
        return Err(r);
    }
    Ok(())
}

/// Checks the command's declared payload.
pub fn validate_payload(cmd: &MotionCommand) -> Result<(), Rejection> {
    let m = cmd.payload_kg;
    let c = &cmd.payload_com_tool_m;
    if !m.is_finite() || c.iter().any(|v| !v.is_finite()) {
        return Err(Rejection::new(RejectReason::NonFinite));
    }
    let mut r = Rejection::new(RejectReason::BadPayload);
    if !(0.0..=MAX_PAYLOAD_KG).contains(&m) {
        r.value = m;
        r.limit = MAX_PAYLOAD_KG;
        return Err(r);
    }
    let d = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
    if d > MAX_PAYLOAD_COM_M {
        r.value = d;
        r.limit = MAX_PAYLOAD_COM_M;
        return Err(r);
    }
    Ok(())
}

/// Validates everything that depends on the command alone, sampling the interpolated trajectory
/// at every cycle of `period_s` (and at every knot). `limits` are tightened by the command's
/// optional override here.
pub fn validate_shape(
    cmd: &MotionCommand,
    limits: &TrajectoryLimits,
    kin: &Lbr4,
    period_s: f64,
) -> Result<ShapeInfo, Rejection> {
    if !cmd.carries_knots() {
        return Err(Rejection::new(RejectReason::UnknownKind));
    }
    if cmd.id == 0 {
        return Err(Rejection::new(RejectReason::BadId));
    }
    if cmd.n_knots as usize > MAX_KNOTS {
        let mut r = Rejection::new(RejectReason::TooManyKnots);
        r.value = cmd.n_knots as f64;
        r.limit = MAX_KNOTS as f64;
        return Err(r);
    }
    let knots = cmd.knots();
    if knots.len() < 2 {
        return Err(Rejection::new(RejectReason::TooFewKnots));
    }
    validate_guard(cmd)?;
    validate_payload(cmd)?;
    let lo = &cmd.limits;
    if lo.enabled != 0
        && !(lo
            .qd_max_radps
            .iter()
            .chain(lo.qdd_max_radps2.iter())
            .all(|v| v.is_finite())
            && lo.tcp_speed_max_mps.is_finite())
    {
        return Err(Rejection::new(RejectReason::NonFinite));
    }
    let quintic = cmd.has_qdd != 0;
    for (i, k) in knots.iter().enumerate() {
        let mut vals = k.q_rad.iter().chain(k.qd_radps.iter());
        let bad = if quintic {
            vals.chain(k.qdd_radps2.iter()).any(|v| !v.is_finite())
        } else {
            vals.any(|v| !v.is_finite())
        };
        if bad || !k.t_s.is_finite() {
            return Err(Rejection::at(
                RejectReason::NonFinite,
                i,
                usize::MAX,
                k.t_s,
                f64::NAN,
                f64::NAN,
            ));
        }
    }
    if knots[0].t_s != 0.0 {
        return Err(Rejection::at(
            RejectReason::BadKnotTimes,
            0,
            usize::MAX,
            knots[0].t_s,
            knots[0].t_s,
            0.0,
        ));
    }
    for i in 1..knots.len() {
        if knots[i].t_s - knots[i - 1].t_s < MIN_KNOT_INTERVAL_S {
            return Err(Rejection::at(
                RejectReason::BadKnotTimes,
                i,
                usize::MAX,
                knots[i].t_s,
                knots[i].t_s - knots[i - 1].t_s,
                MIN_KNOT_INTERVAL_S,
            ));
        }
    }
    let duration = knots[knots.len() - 1].t_s;
    if duration > MAX_DURATION_S {
        return Err(Rejection::at(
            RejectReason::BadKnotTimes,
            knots.len() - 1,
            usize::MAX,
            duration,
            duration,
            MAX_DURATION_S,
        ));
    }
    if !(period_s.is_finite() && period_s > 0.0) {
        return Err(Rejection::new(RejectReason::NonFinite));
    }
    let l = limits.tightened(&cmd.limits);
    let mut max_speed = 0.0_f64;
    let mut check = |s: &JointSample, t: f64, knot: usize| -> Result<(), Rejection> {
        for j in 0..JOINTS {
            let q = s.q_rad[j];
            let (qmin, qmax) = (
                l.q_min_rad[j] + l.position_margin_rad,
                l.q_max_rad[j] - l.position_margin_rad,
            );
            if q < qmin || q > qmax {
                let lim = if q < qmin { qmin } else { qmax };
                return Err(Rejection::at(RejectReason::JointLimit, knot, j, t, q, lim));
            }
            let v = s.qd_radps[j].abs();
            if v > l.qd_max_radps[j] * (1.0 + LIMIT_SLACK) {
                return Err(Rejection::at(
                    RejectReason::Velocity,
                    knot,
                    j,
                    t,
                    v,
                    l.qd_max_radps[j],
                ));
            }
            let a = s.qdd_radps2[j].abs();
            if a > l.qdd_max_radps2[j] * (1.0 + LIMIT_SLACK) {
                return Err(Rejection::at(
                    RejectReason::Acceleration,
                    knot,
                    j,
                    t,
                    a,
                    l.qdd_max_radps2[j],
                ));
            }
        }
        let v = kin.tcp_speed_mps(&s.q_rad, &s.qd_radps);
        max_speed = max_speed.max(v);
        if v > l.tcp_speed_max_mps * (1.0 + LIMIT_SLACK) {
            return Err(Rejection::at(
                RejectReason::TcpSpeed,
                knot,
                usize::MAX,
                t,
                v,
                l.tcp_speed_max_mps,
            ));
        }
        Ok(())
    };
    // Both ends of every segment (catches acceleration jumps of cubic splines at knots).
    for i in 0..knots.len() - 1 {
        let a = sample_segment(&knots[i], &knots[i + 1], quintic, knots[i].t_s);
        check(&a, knots[i].t_s, i)?;
        let b = sample_segment(&knots[i], &knots[i + 1], quintic, knots[i + 1].t_s);
        check(&b, knots[i + 1].t_s, i + 1)?;
    }
    // Every cycle.
    let n_samples = (duration / period_s).ceil() as usize;
    let mut hint = 0;
    for k in 0..=n_samples {
        let t = (k as f64 * period_s).min(duration);
        let s = sample(knots, quintic, t, &mut hint);
        check(&s, t, hint)?;
    }
    Ok(ShapeInfo {
        duration_s: duration,
        max_tcp_speed_mps: max_speed,
        samples: n_samples + 1,
    })
}

/// Checks that the first knot starts at `start` within the limits' tolerances.
pub fn check_start(
    cmd: &MotionCommand,
    start: &StartState,
    limits: &TrajectoryLimits,
) -> Result<(), Rejection> {
    let Some(k0) = cmd.knots().first() else {
        return Err(Rejection::new(RejectReason::TooFewKnots));
    };
    for j in 0..JOINTS {
        let dq = (k0.q_rad[j] - start.q_rad[j]).abs();
        if dq.is_nan() || dq > limits.start_tolerance_rad {
            return Err(Rejection::at(
                RejectReason::DiscontinuousStart,
                0,
                j,
                0.0,
                dq,
                limits.start_tolerance_rad,
            ));
        }
        let dv = (k0.qd_radps[j] - start.qd_radps[j]).abs();
        if dv.is_nan() || dv > limits.start_velocity_tolerance_radps {
            return Err(Rejection::at(
                RejectReason::DiscontinuousStart,
                0,
                j,
                0.0,
                dv,
                limits.start_velocity_tolerance_radps,
            ));
        }
    }
    Ok(())
}

/// Validates a trajectory whole: [`validate_shape`] and [`check_start`]. Planners call this before
/// sending; the servo applies exactly these checks.
pub fn validate_trajectory(
    cmd: &MotionCommand,
    limits: &TrajectoryLimits,
    kin: &Lbr4,
    period_s: f64,
    start: &StartState,
) -> Result<ShapeInfo, Rejection> {
    let info = validate_shape(cmd, limits, kin, period_s)?;
    check_start(cmd, start, limits)?;
    Ok(info)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::THESIS_START_Q_RAD;
    use crate::motion::{ForceGuard, MotionCommand};
    use proptest::prelude::*;

    fn two_knot(dq: f64, dur: f64) -> MotionCommand {
        let q0 = THESIS_START_Q_RAD;
        let mut q1 = q0;
        q1[3] += dq;
        let mut c = MotionCommand::trajectory(1, u64::MAX);
        c.push_knot(Knot::new(0.0, q0, [0.0; 7])).unwrap();
        c.push_knot(Knot::new(dur, q1, [0.0; 7])).unwrap();
        c
    }

    fn reason(c: &MotionCommand) -> Option<RejectReason> {
        let l = TrajectoryLimits::lbr4_default();
        validate_trajectory(
            c,
            &l,
            &Lbr4::default(),
            0.002,
            &StartState::at_rest(THESIS_START_Q_RAD),
        )
        .err()
        .map(|r| r.reason)
    }

    #[test]
    fn cubic_and_quintic_hit_the_knots_exactly() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(7);
        for quintic in [false, true] {
            let mut knots = [Knot::default(); 4];
            for (i, k) in knots.iter_mut().enumerate() {
                k.t_s = i as f64 * 0.7;
                for j in 0..JOINTS {
                    k.q_rad[j] = rng.random_range(-1.0..1.0);
                    k.qd_radps[j] = rng.random_range(-1.0..1.0);
                    k.qdd_radps2[j] = rng.random_range(-1.0..1.0);
                }
            }
            let mut hint = 0;
            for k in &knots {
                let s = sample(&knots, quintic, k.t_s, &mut hint);
                for j in 0..JOINTS {
                    assert!((s.q_rad[j] - k.q_rad[j]).abs() < 1e-12);
                    assert!((s.qd_radps[j] - k.qd_radps[j]).abs() < 1e-10);
                    if quintic {
                        assert!((s.qdd_radps2[j] - k.qdd_radps2[j]).abs() < 1e-9);
                    }
                }
            }
            // derivatives agree with finite differences inside a segment
            let t = 1.0;
            let e = 1e-6;
            let s0 = sample(&knots, quintic, t - e, &mut hint);
            let s1 = sample(&knots, quintic, t + e, &mut hint);
            let s = sample(&knots, quintic, t, &mut hint);
            for j in 0..JOINTS {
                assert!(((s1.q_rad[j] - s0.q_rad[j]) / (2.0 * e) - s.qd_radps[j]).abs() < 1e-6);
                assert!(
                    ((s1.qd_radps[j] - s0.qd_radps[j]) / (2.0 * e) - s.qdd_radps2[j]).abs() < 1e-5
                );
            }
        }
    }

    #[test]
    fn accepts_a_slow_move_and_reports_its_speed() {
        let c = two_knot(0.2, 3.0);
        let info = validate_trajectory(
            &c,
            &TrajectoryLimits::lbr4_default(),
            &Lbr4::default(),
            0.002,
            &StartState::at_rest(THESIS_START_Q_RAD),
        )
        .unwrap();
        assert_eq!(info.samples, 1501);
        assert!(info.max_tcp_speed_mps > 0.0 && info.max_tcp_speed_mps < 0.25);
    }

    #[test]
    fn rejects_each_reason() {
        let mut c = two_knot(0.2, 3.0);
        c.knots[1].q_rad[2] = f64::NAN;
        assert_eq!(reason(&c), Some(RejectReason::NonFinite));

        let mut c = two_knot(0.2, 3.0);
        c.knots[1].q_rad[1] = 2.2; // beyond 120°
        assert_eq!(reason(&c), Some(RejectReason::JointLimit));

        // too fast: 0.2 rad of A4 in 0.05 s → peak 6 rad/s (acceleration fails first unless loosened)
        let mut c = two_knot(0.2, 0.05);
        c.limits.enabled = 0;
        let r = reason(&c).unwrap();
        assert!(
            matches!(r, RejectReason::Velocity | RejectReason::Acceleration),
            "{r:?}"
        );

        // velocity with generous acceleration: tighter override on velocity
        let mut c = two_knot(0.2, 1.0);
        c.limits.enabled = 1;
        c.limits.qd_max_radps = [0.1; 7];
        assert_eq!(reason(&c), Some(RejectReason::Velocity));

        let mut c = two_knot(0.2, 1.0);
        c.limits.enabled = 1;
        c.limits.qdd_max_radps2 = [0.1; 7];
        assert_eq!(reason(&c), Some(RejectReason::Acceleration));

        let mut c = two_knot(0.5, 1.5);
        c.limits.enabled = 1;
        c.limits.tcp_speed_max_mps = 0.05;
        assert_eq!(reason(&c), Some(RejectReason::TcpSpeed));

        let mut c = two_knot(0.2, 3.0);
        c.knots[0].q_rad[0] += 0.05;
        assert_eq!(reason(&c), Some(RejectReason::DiscontinuousStart));

        let mut c = two_knot(0.2, 3.0);
        c.knots[0].qd_radps[0] = 0.5;
        assert_eq!(reason(&c), Some(RejectReason::DiscontinuousStart));

        let mut c = two_knot(0.2, 3.0);
        c.knots[1].t_s = 0.0;
        assert_eq!(reason(&c), Some(RejectReason::BadKnotTimes));
        let mut c = two_knot(0.2, 3.0);
        c.knots[0].t_s = 0.5;
        assert_eq!(reason(&c), Some(RejectReason::BadKnotTimes));
        let c = two_knot(0.2, 1e6);
        assert_eq!(reason(&c), Some(RejectReason::BadKnotTimes));

        let mut c = two_knot(0.2, 3.0);
        c.n_knots = 1;
        assert_eq!(reason(&c), Some(RejectReason::TooFewKnots));
        let mut c = two_knot(0.2, 3.0);
        c.n_knots = MAX_KNOTS as u32 + 1;
        assert_eq!(reason(&c), Some(RejectReason::TooManyKnots));

        let c = two_knot(0.2, 3.0).with_guard(ForceGuard::new(7, 0, 10.0));
        assert_eq!(reason(&c), Some(RejectReason::BadGuard));
        let c = two_knot(0.2, 3.0).with_guard(ForceGuard::new(2, 0, f64::INFINITY));
        assert_eq!(reason(&c), Some(RejectReason::NonFinite));

        let mut c = two_knot(0.2, 3.0);
        c.id = 0;
        assert_eq!(reason(&c), Some(RejectReason::BadId));

        let c = two_knot(0.2, 3.0).with_payload(0.3, [0.0, 0.0, 0.02]);
        assert_eq!(reason(&c), None);
        for (m, com) in [(-0.1, [0.0; 3]), (8.0, [0.0; 3]), (0.3, [0.0, 0.0, 0.6])] {
            let c = two_knot(0.2, 3.0).with_payload(m, com);
            assert_eq!(reason(&c), Some(RejectReason::BadPayload), "{m} {com:?}");
        }
        let c = two_knot(0.2, 3.0).with_payload(f64::NAN, [0.0; 3]);
        assert_eq!(reason(&c), Some(RejectReason::NonFinite));

        let c = MotionCommand::stop(3);
        assert_eq!(reason(&c), Some(RejectReason::UnknownKind));
    }

    #[test]
    fn reason_codes_round_trip() {
        for r in RejectReason::ALL {
            assert_eq!(RejectReason::from_code(r.code()), Some(r));
        }
        assert_eq!(RejectReason::from_code(0), None);
    }

    proptest! {
        /// Whatever bytes a peer puts in the knots, validation never panics and anything it
        /// accepts is inside the limits at every cycle.
        #[test]
        fn arbitrary_knots_never_panic(vals in proptest::collection::vec(-1e3f64..1e3, 3 * 22), n in 0u32..300, quintic in 0u32..2) {
            let mut c = MotionCommand::trajectory(1, u64::MAX);
            c.has_qdd = quintic;
            for k in 0..3 {
                let v = &vals[k * 22..(k + 1) * 22];
                c.knots[k].t_s = v[0].abs() * 0.01 * k as f64;
                c.knots[k].q_rad.copy_from_slice(&v[1..8]);
                c.knots[k].qd_radps.copy_from_slice(&v[8..15]);
                c.knots[k].qdd_radps2.copy_from_slice(&v[15..22]);
            }
            c.n_knots = n;
            let l = TrajectoryLimits::lbr4_default();
            if validate_shape(&c, &l, &Lbr4::default(), 0.01).is_ok() {
                let mut hint = 0;
                let mut t = 0.0;
                while t <= c.duration_s() {
                    let s = sample_command(&c, t, &mut hint);
                    prop_assert!(crate::kinematics::within_position_limits(&s.q_rad, l.position_margin_rad - 1e-12));
                    t += 0.01;
                }
            }
        }
    }
}
