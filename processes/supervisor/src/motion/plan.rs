//! One planned move: a blended Cartesian path → a continuous arm-angle profile → the joint path
//! in the task's fixed global configuration → collision check → time-optimal timing → joint
//! knots, validated exactly as the servo validates them.

use nalgebra::Vector3;
use shared_types::kinematics::{JOINTS, JointVector, Lbr4};
use shared_types::motion::{ForceGuard, Knot, MotionCommand};
use shared_types::trajectory::{JointSample, Rejection, TrajectoryLimits, sample};

use super::collision::{CellModel, Collision, HeldObject};
use super::commands;
use super::ik::{ArmIk, GlobalConfig, IkError, wrap};
use super::path::{CartesianPath, PathError, Waypoint, smoothstep};
use super::timing::{GridPoint, TimingError, TimingLimits, topp_ra};

/// Planner settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerSettings {
    /// TCP speed limit, m/s.
    pub tcp_speed_mps: f64,
    /// TCP acceleration limit, m/s².
    pub tcp_accel_mps2: f64,
    /// Fraction of the TCP speed limit planned for (headroom for interpolation).
    pub speed_fraction: f64,
    /// Fraction of the joint velocity and acceleration limits planned for.
    pub joint_fraction: f64,
    /// Grid step of the path parameter, m.
    pub grid_step_m: f64,
    /// Rotation-to-length factor of the path parameter, m/rad.
    pub rho_m: f64,
    /// Servo cycle, s (validation resolution).
    pub period_s: f64,
    /// Joint-limit margin beyond which the arm angle stays where it is rather than swivel to
    /// the largest margin, rad.
    pub psi_margin_cap_rad: f64,
}

impl Default for PlannerSettings {
    fn default() -> Self {
        Self {
            tcp_speed_mps: 0.25,
            tcp_accel_mps2: 1.0,
            speed_fraction: 0.97,
            joint_fraction: 0.9,
            grid_step_m: 0.004,
            rho_m: 0.1,
            period_s: 0.002,
            psi_margin_cap_rad: 0.4,
        }
    }
}

/// A move to plan.
#[derive(Debug, Clone)]
pub struct MoveRequest {
    /// Name (report key).
    pub name: String,
    /// Waypoints after the start (the start is the current pose).
    pub waypoints: Vec<Waypoint>,
    /// Label of each segment (waypoint i−1 → i, the start being waypoint 0).
    pub labels: Vec<String>,
    /// From this waypoint index on (0 = start) the TCP moves at `slow_speed_mps` and the
    /// fingers may touch the surfaces (the guarded segment).
    pub guarded_from: Option<usize>,
    /// Speed of the guarded segment.
    pub slow_speed_mps: f64,
    /// Force guard sent with the move.
    pub guard: Option<ForceGuard>,
    /// The object in the jaws, if any.
    pub held: Option<HeldObject>,
    /// Arm angle to end at (e.g. the start configuration's), instead of the best one.
    pub end_psi: Option<f64>,
    /// The move starts in contact (after a guarded descent): the fingers and the held object
    /// may touch the surfaces for the first `lift_off_m` of path.
    pub lift_off_m: f64,
    /// Lateral extent of the fingers from the TCP for this move (the jaw opening), m.
    pub finger_half_span_m: Option<f64>,
}

/// Why a move could not be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The start joints are in another configuration than the task's.
    #[error(
        "unable to plan move {name} since the start joints are in configuration {found}, not the task's {task}"
    )]
    ConfigMismatch {
        /// Move.
        name: String,
        /// Found.
        found: GlobalConfig,
        /// Task's.
        task: GlobalConfig,
    },
    /// The path is degenerate.
    #[error("unable to plan move {name}: {cause}")]
    Path {
        /// Move.
        name: String,
        /// Cause.
        cause: PathError,
    },
    /// A pose on the path has no IK solution in the configuration.
    #[error("unable to plan move {name} at s = {s:.4} ({segment}): {cause}")]
    Ik {
        /// Move.
        name: String,
        /// Path parameter.
        s: f64,
        /// Segment label.
        segment: String,
        /// Cause.
        cause: IkError,
    },
    /// The path collides with the cell.
    #[error("unable to plan move {name} at s = {s:.4} ({segment}): {cause}")]
    Collision {
        /// Move.
        name: String,
        /// Path parameter.
        s: f64,
        /// Segment label.
        segment: String,
        /// Cause.
        cause: Collision,
    },
    /// No time parametrisation.
    #[error("unable to time move {name}: {cause}")]
    Timing {
        /// Move.
        name: String,
        /// Cause.
        cause: TimingError,
    },
    /// The servo's validation rejects the result even after slowing down.
    #[error(
        "unable to plan move {name} since command {command} is rejected: {reason} at t = {t_s:.4} s (value {value:.4}, limit {limit:.4})"
    )]
    Rejected {
        /// Move.
        name: String,
        /// Command index.
        command: usize,
        /// Reason name.
        reason: &'static str,
        /// Joint index (or u32::MAX).
        joint: u32,
        /// Time in the command.
        t_s: f64,
        /// Value.
        value: f64,
        /// Limit.
        limit: f64,
    },
}

/// A planned move.
#[derive(Debug, Clone)]
pub struct PlannedMove {
    /// Name.
    pub name: String,
    /// The path.
    pub path: CartesianPath,
    /// Grid with joint path and derivatives.
    pub grid: Vec<GridPoint>,
    /// Arm angle at each grid point.
    pub psi: Vec<f64>,
    /// Time at each grid point.
    pub t: Vec<f64>,
    /// The knots (one per grid point).
    pub knots: Vec<Knot>,
    /// Guard.
    pub guard: Option<ForceGuard>,
    /// Parameter where the guarded segment starts (if any).
    pub guarded_from_s: Option<f64>,
    /// Time at every waypoint (index 0 = start).
    pub waypoint_t: Vec<f64>,
    /// Largest TCP speed at cycle resolution, m/s.
    pub max_tcp_speed_mps: f64,
    /// Largest |q̇_j| / q̇max_j at cycle resolution.
    pub max_joint_velocity_ratio: f64,
    /// How often the limits had to be tightened to pass validation.
    pub retimings: usize,
}

impl PlannedMove {
    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        self.t.last().copied().unwrap_or(0.0)
    }
    /// Joint sample at time t (the servo's interpolation).
    pub fn sample(&self, t: f64, hint: &mut usize) -> JointSample {
        sample(&self.knots, true, t, hint)
    }
    /// Final joints.
    pub fn end_q(&self) -> JointVector {
        self.knots.last().map_or([0.0; JOINTS], |k| k.q_rad)
    }
    /// The commands for this move (ids from `first_id`).
    pub fn commands(&self, first_id: u64, valid_until_ns: u64) -> Vec<MotionCommand> {
        commands::to_commands(&self.knots, first_id, valid_until_ns, self.guard)
    }
}

/// Arm-angle keys `(s, ψ)` joined by quintic smoothsteps (C², zero slope at keys).
#[derive(Debug, Clone)]
struct PsiProfile {
    keys: Vec<(f64, f64)>,
}

impl PsiProfile {
    fn at(&self, s: f64) -> f64 {
        let k = &self.keys;
        if s <= k[0].0 {
            return k[0].1;
        }
        for w in k.windows(2) {
            if s <= w[1].0 {
                let tau = (s - w[0].0) / (w[1].0 - w[0].0);
                return w[0].1 + (w[1].1 - w[0].1) * smoothstep(tau);
            }
        }
        k[k.len() - 1].1
    }
    fn insert(&mut self, s: f64, psi: f64) {
        let i = self
            .keys
            .iter()
            .position(|k| k.0 > s)
            .unwrap_or(self.keys.len());
        self.keys.insert(i, (s, psi));
    }
}

/// The move planner of one task (one global configuration).
#[derive(Debug, Clone)]
pub struct Planner {
    /// IK.
    pub ik: ArmIk,
    /// The task's configuration.
    pub gc: GlobalConfig,
    /// Settings.
    pub settings: PlannerSettings,
    /// The servo's limits (validation).
    pub limits: TrajectoryLimits,
    /// The cell.
    pub cell: CellModel,
}

fn unwrap_near(psi: f64, near: f64) -> f64 {
    near + wrap(psi - near)
}

impl Planner {
    fn arm(&self) -> &Lbr4 {
        self.ik.arm()
    }

    /// Plans `req` from joints `q0` (at rest).
    pub fn plan(&self, q0: &JointVector, req: &MoveRequest) -> Result<PlannedMove, PlanError> {
        let name = req.name.clone();
        let found = GlobalConfig::of(q0);
        if found != self.gc {
            return Err(PlanError::ConfigMismatch {
                name,
                found,
                task: self.gc,
            });
        }
        let mut wps = Vec::with_capacity(req.waypoints.len() + 1);
        wps.push(Waypoint {
            pose: self.arm().fk_tool(q0),
            blend_m: 0.0,
        });
        wps.extend(req.waypoints.iter().cloned());
        let path = CartesianPath::new(&wps, &req.labels, self.settings.rho_m).map_err(|cause| {
            PlanError::Path {
                name: name.clone(),
                cause,
            }
        })?;
        let len = path.length();
        let n = ((len / self.settings.grid_step_m).ceil() as usize).max(16);
        let grid_s: Vec<f64> = (0..=n).map(|i| len * i as f64 / n as f64).collect();
        let guarded_from_s = req.guarded_from.map(|k| path.waypoint_s(k));
        let ik_err = |s: f64, cause: IkError| PlanError::Ik {
            name: name.clone(),
            s,
            segment: path.label(path.segment_at(s)).to_string(),
            cause,
        };
        // Arm-angle profile.
        let (psi0, _) = self.ik.arm_angle(q0).map_err(|e| ik_err(0.0, e))?;
        let mut prof = PsiProfile {
            keys: vec![(0.0, psi0)],
        };
        let mut prev = psi0;
        for k in 1..wps.len() {
            let s = path.waypoint_s(k);
            let fam = self
                .ik
                .family(&path.pose(s), self.gc)
                .map_err(|e| ik_err(s, e))?;
            let forced = if k + 1 == wps.len() {
                req.end_psi
            } else {
                None
            };
            let best = match fam.interval_containing(prev) {
                _ if forced.is_some() => forced.unwrap_or_default(),
                Some((a, b)) => {
                    fam.best_near(
                        a,
                        b,
                        unwrap_near(prev, 0.5 * (a + b)),
                        self.settings.psi_margin_cap_rad,
                    )
                    .0
                }
                None => match fam.best() {
                    Some((p, _)) => p,
                    None => {
                        return Err(ik_err(
                            s,
                            IkError::NoFeasibleArmAngle {
                                gc: self.gc,
                                detail: String::new(),
                            },
                        ));
                    }
                },
            };
            prev = unwrap_near(best, prev);
            prof.insert(s, prev);
        }
        // Repair: where the interpolated ψ leaves the feasible set, add a key.
        let mut q_grid = vec![[0.0; JOINTS]; grid_s.len()];
        let mut psi_grid = vec![0.0; grid_s.len()];
        'repair: for _ in 0..40 {
            for (i, &s) in grid_s.iter().enumerate() {
                let fam = self
                    .ik
                    .family(&path.pose(s), self.gc)
                    .map_err(|e| ik_err(s, e))?;
                let psi = prof.at(s);
                let q = fam.joints(psi);
                if fam.margin(&q) < 0.0 {
                    let fix = match fam.interval_containing(psi) {
                        Some((a, b)) => fam.best_in(a, b).0,
                        None => {
                            // Nearest feasible interval.
                            let iv = fam.feasible_intervals();
                            let near = iv.iter().min_by(|x, y| {
                                let dx = wrap(x.0 - psi).abs().min(wrap(x.1 - psi).abs());
                                let dy = wrap(y.0 - psi).abs().min(wrap(y.1 - psi).abs());
                                dx.total_cmp(&dy)
                            });
                            match near {
                                Some(&(a, b)) => fam.best_in(a, b).0,
                                None => {
                                    return Err(ik_err(
                                        s,
                                        IkError::NoFeasibleArmAngle {
                                            gc: self.gc,
                                            detail: String::new(),
                                        },
                                    ));
                                }
                            }
                        }
                    };
                    if prof.keys.iter().any(|k| (k.0 - s).abs() < 1e-9) || i == 0 {
                        return Err(ik_err(
                            s,
                            IkError::NoFeasibleArmAngle {
                                gc: self.gc,
                                detail: format!(" along the path (ψ = {psi:.3} rad)"),
                            },
                        ));
                    }
                    prof.insert(s, unwrap_near(fix, psi));
                    continue 'repair;
                }
                q_grid[i] = q;
                psi_grid[i] = psi;
            }
            break;
        }
        // Where the joints swing fast along the path (the elbow or A1 swivelling while the TCP
        // creeps, near a singular pose or across a repaired stretch of ψ), one grid step would
        // hide the swing from the timing and the knots would overshoot the servo's limits.
        let (grid_s, q_grid, psi_grid) = refine_grid(
            &grid_s,
            &q_grid,
            &psi_grid,
            |s| {
                let fam = self.ik.family(&path.pose(s), self.gc).ok()?;
                let psi = prof.at(s);
                let q = fam.joints(psi);
                (fam.margin(&q) >= 0.0).then_some((q, psi))
            },
            MAX_GRID_STEP_RAD,
        );
        // Collision along the path.
        let mut cell = self.cell.clone();
        if let Some(span) = req.finger_half_span_m {
            cell.finger_half_span_m = span;
        }
        for (i, &s) in grid_s.iter().enumerate() {
            let contact_ok = guarded_from_s.is_some_and(|g| s >= g - 1e-9) || s < req.lift_off_m;
            cell.check(self.arm(), &q_grid[i], req.held.as_ref(), contact_ok)
                .map_err(|cause| PlanError::Collision {
                    name: name.clone(),
                    s,
                    segment: path.label(path.segment_at(s)).to_string(),
                    cause,
                })?;
        }
        // Derivatives by central differences of the closed form, over a quarter of the local
        // grid step where the grid was refined (within the rounding limit of the second one).
        let h_at = |i: usize| -> f64 {
            let before = i
                .checked_sub(1)
                .map_or(f64::INFINITY, |k| grid_s[i] - grid_s[k]);
            let after = grid_s.get(i + 1).map_or(f64::INFINITY, |n| n - grid_s[i]);
            (0.25 * before.min(after)).clamp(1e-5, 1e-4)
        };
        let q_at = |s: f64| -> Result<JointVector, PlanError> {
            let fam = self
                .ik
                .family(&path.pose(s), self.gc)
                .map_err(|e| ik_err(s, e))?;
            Ok(fam.joints(prof.at(s)))
        };
        let mut grid = Vec::with_capacity(grid_s.len());
        for (i, &s) in grid_s.iter().enumerate() {
            let h = h_at(i);
            let qm = q_at(s - h)?;
            let qp = q_at(s + h)?;
            let q = q_grid[i];
            let mut dq = [0.0; JOINTS];
            let mut ddq = [0.0; JOINTS];
            for j in 0..JOINTS {
                dq[j] = (qp[j] - qm[j]) / (2.0 * h);
                ddq[j] = (qp[j] - 2.0 * q[j] + qm[j]) / (h * h);
            }
            // Ends are at rest: one-sided behaviour of the extended path is irrelevant for x = 0,
            // but the curvature term must not see the extension kink.
            let pm = path.pose(s - h).translation.vector;
            let pp = path.pose(s + h).translation.vector;
            let p = path.pose(s).translation.vector;
            let dp: Vector3<f64> = (pp - pm) / (2.0 * h);
            let ddp: Vector3<f64> = (pp - 2.0 * p + pm) / (h * h);
            let slow = guarded_from_s.is_some_and(|g| s >= g - 1e-9);
            let v_max = if slow {
                req.slow_speed_mps
            } else {
                self.settings.tcp_speed_mps
            };
            grid.push(GridPoint {
                s,
                q,
                dq,
                ddq,
                dp: dp.into(),
                ddp: ddp.into(),
                v_max: v_max * self.settings.speed_fraction,
            });
        }
        // Timing, tightened until the servo's validation passes.
        let mut frac = self.settings.joint_fraction;
        let mut speed_frac = 1.0;
        let mut retimings = 0;
        loop {
            let mut lim = TimingLimits {
                qd_max: self.limits.qd_max_radps,
                qdd_max: self.limits.qdd_max_radps2,
                tcp_accel: self.settings.tcp_accel_mps2,
            };
            for j in 0..JOINTS {
                lim.qd_max[j] *= frac;
                lim.qdd_max[j] *= frac;
            }
            let g2: Vec<GridPoint> = grid
                .iter()
                .map(|g| GridPoint {
                    v_max: g.v_max * speed_frac,
                    ..*g
                })
                .collect();
            let prof_t = topp_ra(&g2, &lim, 0.0, 0.0).map_err(|cause| PlanError::Timing {
                name: name.clone(),
                cause,
            })?;
            let mut knots = Vec::with_capacity(grid.len());
            for (i, g) in grid.iter().enumerate() {
                let sd = prof_t.sd(i);
                let sdd = prof_t.sdd(i);
                let mut qd = [0.0; JOINTS];
                let mut qdd = [0.0; JOINTS];
                for j in 0..JOINTS {
                    qd[j] = g.dq[j] * sd;
                    qdd[j] = g.dq[j] * sdd + g.ddq[j] * sd * sd;
                }
                knots.push(Knot::with_qdd(prof_t.t[i], g.q, qd, qdd));
            }
            let cmds = commands::to_commands(&knots, 1, u64::MAX, req.guard);
            match commands::validate_all(&cmds, &self.limits, self.arm(), self.settings.period_s) {
                Ok(max_speed) => {
                    let waypoint_t = (0..wps.len())
                        .map(|k| interp(&grid_s, &prof_t.t, path.waypoint_s(k)))
                        .collect();
                    let ratio =
                        max_joint_velocity_ratio(&knots, &self.limits, self.settings.period_s);
                    return Ok(PlannedMove {
                        name,
                        path,
                        grid,
                        psi: psi_grid,
                        t: prof_t.t,
                        knots,
                        guard: req.guard,
                        guarded_from_s,
                        waypoint_t,
                        max_tcp_speed_mps: max_speed,
                        max_joint_velocity_ratio: ratio,
                        retimings,
                    });
                }
                Err((command, r)) => {
                    if tracing::enabled!(target: "supervisor::plan", tracing::Level::DEBUG) {
                        let i = prof_t.t.iter().position(|&t| t >= r.t_s).unwrap_or(0);
                        for k in i.saturating_sub(3)..(i + 3).min(grid.len()) {
                            let g = &grid[k];
                            tracing::debug!(
                                target: "supervisor::plan",
                                "grid {k} s {:.4} t {:.4} x {:.3e} u {:.3e} q {:.4} dq {:.4} ddq {:.4} psi {:.4}",
                                g.s,
                                prof_t.t[k],
                                prof_t.x[k],
                                prof_t.sdd(k),
                                g.q[r.joint.min(6) as usize],
                                g.dq[r.joint.min(6) as usize],
                                g.ddq[r.joint.min(6) as usize],
                                psi_grid[k]
                            );
                        }
                    }
                    retimings += 1;
                    if retimings > 8 {
                        return Err(rejected(&name, command, &r));
                    }
                    match r.reason {
                        shared_types::trajectory::RejectReason::TcpSpeed => speed_frac *= 0.97,
                        shared_types::trajectory::RejectReason::Velocity
                        | shared_types::trajectory::RejectReason::Acceleration => frac *= 0.9,
                        _ => return Err(rejected(&name, command, &r)),
                    }
                }
            }
        }
    }
}

/// Largest joint change between neighbouring grid points, rad, [`refine_grid`] aims for. Above
/// what a 4 mm grid step sees in ordinary moves (a pure turn of the jaws moves A7 0.04 rad a
/// step), so only swings the grid would hide are refined.
pub const MAX_GRID_STEP_RAD: f64 = 0.05;

/// Halvings of one grid step at most (4 mm / 2¹² ≈ 1 µm).
const MAX_REFINE_DEPTH: u32 = 12;

/// Inserts grid points (path parameter, joints, arm angle from `at`) between neighbours whose
/// joints differ by more than `max_step_rad`, halving the step until they do not (at most
/// [`MAX_REFINE_DEPTH`] times). Where `at` has no feasible point (None) the step stays as it is.
/// The given points are all kept, in order.
pub fn refine_grid(
    s: &[f64],
    q: &[JointVector],
    psi: &[f64],
    mut at: impl FnMut(f64) -> Option<(JointVector, f64)>,
    max_step_rad: f64,
) -> (Vec<f64>, Vec<JointVector>, Vec<f64>) {
    let step = |a: &JointVector, b: &JointVector| {
        (0..JOINTS).map(|j| (a[j] - b[j]).abs()).fold(0.0, f64::max)
    };
    let (mut out_s, mut out_q, mut out_psi) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..s.len() {
        // Depth-first between the last point kept and grid point i.
        let mut pending = vec![(s[i], q[i], psi[i], 0u32)];
        while let Some((sb, qb, pb, depth)) = pending.pop() {
            let mid = match (out_s.last(), out_q.last()) {
                (Some(&sa), Some(qa))
                    if step(qa, &qb) > max_step_rad && depth < MAX_REFINE_DEPTH =>
                {
                    let sm = 0.5 * (sa + sb);
                    at(sm).map(|(qm, pm)| (sm, qm, pm))
                }
                _ => None,
            };
            match mid {
                Some((sm, qm, pm)) => {
                    pending.push((sb, qb, pb, depth + 1));
                    pending.push((sm, qm, pm, depth + 1));
                }
                None => {
                    out_s.push(sb);
                    out_q.push(qb);
                    out_psi.push(pb);
                }
            }
        }
    }
    (out_s, out_q, out_psi)
}

fn rejected(name: &str, command: usize, r: &Rejection) -> PlanError {
    PlanError::Rejected {
        name: name.to_string(),
        command,
        reason: r.reason.name(),
        joint: r.joint,
        t_s: r.t_s,
        value: r.value,
        limit: r.limit,
    }
}

/// Linear interpolation of `ys` over sorted `xs`.
pub fn interp(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    if x <= xs[0] {
        return ys[0];
    }
    for i in 1..xs.len() {
        if x <= xs[i] {
            let f = (x - xs[i - 1]) / (xs[i] - xs[i - 1]);
            return ys[i - 1] + f * (ys[i] - ys[i - 1]);
        }
    }
    ys[ys.len() - 1]
}

/// Largest |q̇_j| / q̇max_j over the interpolated knots at cycle resolution.
pub fn max_joint_velocity_ratio(knots: &[Knot], limits: &TrajectoryLimits, period_s: f64) -> f64 {
    let dur = knots.last().map_or(0.0, |k| k.t_s);
    let n = (dur / period_s).ceil() as usize;
    let mut hint = 0;
    let mut m = 0.0_f64;
    for k in 0..=n {
        let s = sample(knots, true, (k as f64 * period_s).min(dur), &mut hint);
        for j in 0..JOINTS {
            m = m.max(s.qd_radps[j].abs() / limits.qd_max_radps[j]);
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::sequence::down_pose;
    use crate::motion::setup;
    use proptest::prelude::*;
    use rt_config::Config;

    fn cfg() -> Config {
        Config::from_toml_str("", std::path::Path::new("<defaults>")).expect("default config")
    }

    #[test]
    fn a_fast_joint_swing_between_grid_points_is_refined_to_the_step_and_keeps_the_grid() {
        // One joint swings 0.9 rad within about 2 mm of path (as A1 near its axis): a 4 mm grid
        // sees it as one jump.
        let q_of = |s: f64| -> JointVector {
            let mut q = [0.1; JOINTS];
            q[0] = -0.45 * ((s - 0.0102) / 0.0005).tanh();
            q
        };
        let s: Vec<f64> = (0..=5).map(|i| 0.004 * i as f64).collect();
        let q: Vec<JointVector> = s.iter().map(|&x| q_of(x)).collect();
        let psi = vec![0.0; s.len()];
        let mut calls = 0;
        let (rs, rq, rpsi) = refine_grid(
            &s,
            &q,
            &psi,
            |x| {
                calls += 1;
                Some((q_of(x), 0.0))
            },
            MAX_GRID_STEP_RAD,
        );
        assert!(rs.windows(2).all(|w| w[1] > w[0]), "not increasing: {rs:?}");
        assert!(s.iter().all(|x| rs.contains(x)), "a grid point was dropped");
        assert_eq!((rq.len(), rpsi.len()), (rs.len(), rs.len()));
        for (k, w) in rq.windows(2).enumerate() {
            let d = (w[1][0] - w[0][0]).abs();
            assert!(d <= MAX_GRID_STEP_RAD + 1e-12, "step {k}: {d} rad");
        }
        for (x, qx) in rs.iter().zip(&rq) {
            assert_eq!(*qx, q_of(*x));
        }
        // Only the steep stretch was refined: about 0.9 / 0.05 points, not the whole path.
        assert!(
            rs.len() > 6 + 18 && rs.len() < 100,
            "{} points, {calls} calls",
            rs.len()
        );
        // Where no feasible point exists, the step stays as it was.
        let (ns, _, _) = refine_grid(&s, &q, &psi, |_| None, MAX_GRID_STEP_RAD);
        assert_eq!(ns, s);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// Random blended paths over the table and tray: whatever is planned stays inside every
        /// limit at cycle resolution, is continuous across blends and commands, keeps the
        /// configuration and does not collide.
        #[test]
        fn random_paths_respect_limits_configuration_and_cell(
            pts in proptest::collection::vec((0.30f64..0.65, -0.45f64..0.45, 0.06f64..0.35, -1.2f64..1.2), 1..4),
            accel in 0.15f64..2.0,
        ) {
            let c = cfg();
            let planner = setup::planner(&c, Some(accel));
            let arm = *planner.ik.arm();
            let q0 = c.cell.start_q_rad;
            let start_yaw = crate::motion::sequence::jaw_yaw(&arm.fk_tool(&q0));
            let wps: Vec<Waypoint> = pts
                .iter()
                .map(|&(x, y, z, dyaw)| Waypoint {
                    pose: down_pose(&nalgebra::Isometry3::identity(), nalgebra::Vector3::new(x, y, z), start_yaw + dyaw),
                    blend_m: 0.08,
                })
                .collect();
            let req = MoveRequest {
                name: "random".into(),
                labels: vec![],
                waypoints: wps,
                guarded_from: None,
                slow_speed_mps: 0.03,
                guard: None,
                held: None,
                end_psi: None,
                lift_off_m: 0.0,
                finger_half_span_m: None,
            };
            let mv = match planner.plan(&q0, &req) {
                Ok(m) => m,
                // Unreachable or colliding requests must be refused with a reason, never flipped.
                Err(e) => { prop_assert!(e.to_string().starts_with("unable to")); return Ok(()); }
            };
            let lim = &planner.limits;
            let dt = c.fri.period_s;
            let dur = mv.duration_s();
            let mut hint = 0;
            let mut prev: Option<JointSample> = None;
            let n = (dur / dt).ceil() as usize;
            for k in 0..=n {
                let t = (k as f64 * dt).min(dur);
                let s = mv.sample(t, &mut hint);
                prop_assert_eq!(GlobalConfig::of(&s.q_rad), planner.gc);
                for j in 0..JOINTS {
                    prop_assert!(s.q_rad[j] >= lim.q_min_rad[j] + lim.position_margin_rad);
                    prop_assert!(s.q_rad[j] <= lim.q_max_rad[j] - lim.position_margin_rad);
                    prop_assert!(s.qd_radps[j].abs() <= lim.qd_max_radps[j] * 1.001);
                    prop_assert!(s.qdd_radps2[j].abs() <= lim.qdd_max_radps2[j] * 1.001);
                    if let Some(p) = &prev {
                        // Continuity: no jump larger than the velocity limit allows in one cycle.
                        prop_assert!((s.q_rad[j] - p.q_rad[j]).abs() <= lim.qd_max_radps[j] * dt * 1.01 + 1e-12);
                        prop_assert!((s.qd_radps[j] - p.qd_radps[j]).abs() <= lim.qdd_max_radps2[j] * dt * 1.01 + 1e-9);
                    }
                }
                prop_assert!(arm.tcp_speed_mps(&s.q_rad, &s.qd_radps) <= lim.tcp_speed_max_mps * 1.001);
                if k % 10 == 0 {
                    prop_assert!(planner.cell.check(&arm, &s.q_rad, None, false).is_ok());
                }
                prev = Some(s);
            }
            // Ends at rest at the last waypoint.
            let end = arm.fk_tool(&mv.end_q());
            let want = req.waypoints.last().unwrap().pose;
            prop_assert!((end.translation.vector - want.translation.vector).norm() < 1e-6);
            // The commands chain: every Append starts at its predecessor's last knot.
            let cmds = mv.commands(1, u64::MAX);
            for w in cmds.windows(2) {
                prop_assert_eq!(w[1].knots()[0].q_rad, w[0].knots().last().unwrap().q_rad);
            }
        }
    }

    #[test]
    fn unreachable_waypoint_is_an_ik_error_not_a_flip() {
        let c = cfg();
        let planner = setup::planner(&c, None);
        let q0 = c.cell.start_q_rad;
        let req = MoveRequest {
            name: "far".into(),
            labels: vec!["too far".into()],
            waypoints: vec![Waypoint {
                pose: down_pose(
                    &nalgebra::Isometry3::identity(),
                    nalgebra::Vector3::new(1.3, 0.0, 0.1),
                    0.0,
                ),
                blend_m: 0.0,
            }],
            guarded_from: None,
            slow_speed_mps: 0.03,
            guard: None,
            held: None,
            end_psi: None,
            lift_off_m: 0.0,
            finger_half_span_m: None,
        };
        let e = planner.plan(&q0, &req).unwrap_err();
        assert!(matches!(e, PlanError::Ik { .. }), "{e}");
        assert!(e.to_string().contains("too far"), "{e}");
    }

    #[test]
    fn start_in_another_configuration_is_refused() {
        let c = cfg();
        let planner = setup::planner(&c, None);
        let mut q0 = c.cell.start_q_rad;
        q0[5] = -q0[5];
        let req = MoveRequest {
            name: "x".into(),
            labels: vec![],
            waypoints: vec![],
            guarded_from: None,
            slow_speed_mps: 0.03,
            guard: None,
            held: None,
            end_psi: None,
            lift_off_m: 0.0,
            finger_half_span_m: None,
        };
        assert!(matches!(
            planner.plan(&q0, &req),
            Err(PlanError::ConfigMismatch { .. })
        ));
    }
}
