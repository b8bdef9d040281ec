//! Closed-form inverse kinematics of the LBR4 as a spherical-shoulder / spherical-wrist 7-axis
//! arm (S-R-S), parametrised by the arm (elbow swivel) angle ψ and the global configuration
//! (the signs of A2, A3 and A5, i.e. joint indices 1, 3 and 5), after Shimizu et al. 2008
//! ("Analytical inverse kinematic computation for 7-DOF redundant manipulators with joint
//! limits and its application to redundancy resolution") and Faria et al. 2018 ("Position-based
//! kinematics for 7-DoF serial manipulators with global configuration control, joint limit and
//! singularity avoidance").
//!
//! For a given tool pose and configuration every joint is a function of ψ of one of two forms:
//! `θ = atan2(g·n(ψ), g·d(ψ))` or `θ = g·acos(v(ψ))`, where `n`, `d`, `v` are of the form
//! `a·sin ψ + b·cos ψ + c`. The ψ where a joint meets a bound are therefore roots of
//! `a sin ψ + b cos ψ + c = 0`, which gives the feasible arm-angle intervals exactly.
//!
//! The sign of each of A2 and A6 is part of the configuration, so staying inside one
//! configuration means keeping `|q| ≥ singular_margin_rad` for those joints: the same interval
//! machinery then also keeps the arm away from the shoulder and wrist singularities.
//!
//! ```
//! use shared_types::kinematics::{Lbr4, THESIS_START_Q_RAD};
//! use supervisor::motion::ik::{ArmIk, GlobalConfig};
//! let ik = ArmIk::new(Lbr4::default());
//! let q = THESIS_START_Q_RAD;
//! let pose = ik.arm().fk_tool(&q);
//! let (psi, gc) = ik.arm_angle(&q).unwrap();
//! assert_eq!(gc, GlobalConfig::of(&q));
//! let back = ik.solve(&pose, gc, psi).unwrap();
//! for i in 0..7 { assert!((back[i] - q[i]).abs() < 1e-9); }
//! ```

use nalgebra::{Isometry3, Matrix3, Vector3};
use serde::Serialize;
use shared_types::kinematics::{
    DH_D_M, FLANGE_OFFSET_M, JOINTS, JointVector, Lbr4, Q_MAX_RAD, Q_MIN_RAD,
};
use std::f64::consts::{PI, TAU};
use std::fmt;

/// The global configuration: signs (+1 / −1) of A2, A3 and A5 (joint indices 1, 3, 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct GlobalConfig {
    /// Sign of joint index 1 (A2, shoulder).
    pub s2: i8,
    /// Sign of joint index 3 (A3, elbow).
    pub s4: i8,
    /// Sign of joint index 5 (A5, wrist).
    pub s6: i8,
}

impl GlobalConfig {
    /// The configuration a joint vector is in (a zero counts as positive).
    pub fn of(q: &JointVector) -> Self {
        let s = |x: f64| if x < 0.0 { -1 } else { 1 };
        Self {
            s2: s(q[1]),
            s4: s(q[3]),
            s6: s(q[5]),
        }
    }
    /// All eight configurations.
    pub fn all() -> [GlobalConfig; 8] {
        let mut out = [GlobalConfig {
            s2: 1,
            s4: 1,
            s6: 1,
        }; 8];
        for (i, o) in out.iter_mut().enumerate() {
            let b = |k: usize| if i >> k & 1 == 1 { -1 } else { 1 };
            *o = GlobalConfig {
                s2: b(0),
                s4: b(1),
                s6: b(2),
            };
        }
        out
    }
    fn g2(&self) -> f64 {
        f64::from(self.s2)
    }
    fn g4(&self) -> f64 {
        f64::from(self.s4)
    }
    fn g6(&self) -> f64 {
        f64::from(self.s6)
    }
}

impl fmt::Display for GlobalConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = |s: i8| if s < 0 { '-' } else { '+' };
        write!(f, "({}{}{})", c(self.s2), c(self.s4), c(self.s6))
    }
}

/// Why a pose has no solution in the requested configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The wrist centre is too far from (or too close to) the shoulder.
    #[error(
        "unable to reach the pose since the wrist centre is {distance_m:.4} m from the shoulder, outside the reachable {min_m:.4}..{max_m:.4} m"
    )]
    OutOfReach {
        /// Shoulder–wrist distance asked for.
        distance_m: f64,
        /// Smallest reachable distance with the elbow limit.
        min_m: f64,
        /// Largest distance with the elbow at its singular margin.
        max_m: f64,
    },
    /// The pose needs a singular posture.
    #[error("unable to solve the pose since it is singular: {what}")]
    Singular {
        /// Which singularity.
        what: &'static str,
    },
    /// A ψ-independent joint (the elbow A3) is outside its limit.
    #[error(
        "unable to solve the pose in configuration {gc} since joint {joint} would be at {value_rad:.4} rad, outside {min_rad:.4}..{max_rad:.4} rad"
    )]
    JointLimit {
        /// Configuration.
        gc: GlobalConfig,
        /// Joint index (0-based).
        joint: usize,
        /// Value it would take.
        value_rad: f64,
        /// Allowed range.
        min_rad: f64,
        /// Allowed range.
        max_rad: f64,
    },
    /// No arm angle keeps every joint inside its limits.
    #[error(
        "unable to solve the pose in configuration {gc} since no arm angle keeps every joint inside its limits{detail}"
    )]
    NoFeasibleArmAngle {
        /// Configuration.
        gc: GlobalConfig,
        /// Extra detail (e.g. the arm angle asked for).
        detail: String,
    },
}

/// `a·sin ψ + b·cos ψ + c`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Trig {
    a: f64,
    b: f64,
    c: f64,
}

impl Trig {
    fn eval(&self, s: f64, c: f64) -> f64 {
        self.a * s + self.b * c + self.c
    }
    fn scaled(&self, k: f64) -> Trig {
        Trig {
            a: self.a * k,
            b: self.b * k,
            c: self.c * k,
        }
    }
    fn minus(&self, o: &Trig) -> Trig {
        Trig {
            a: self.a - o.a,
            b: self.b - o.b,
            c: self.c - o.c,
        }
    }
    /// Roots ψ ∈ (−π, π] of `a sin ψ + b cos ψ + c = 0`.
    fn roots(&self, out: &mut Vec<f64>) {
        let r = self.a.hypot(self.b);
        if r < 1e-14 {
            return;
        }
        let k = -self.c / r;
        if k.abs() > 1.0 {
            return;
        }
        // a sin ψ + b cos ψ = r cos(ψ − φ), φ = atan2(a, b).
        let phi = self.a.atan2(self.b);
        let d = k.acos();
        out.push(wrap(phi + d));
        if d > 1e-15 && d < PI - 1e-15 {
            out.push(wrap(phi - d));
        }
    }
}

/// Wraps an angle into (−π, π].
pub fn wrap(x: f64) -> f64 {
    let mut y = x.rem_euclid(TAU);
    if y > PI {
        y -= TAU;
    }
    y
}

fn skew(u: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -u.z, u.y, u.z, 0.0, -u.x, -u.y, u.x, 0.0)
}

/// Rotation part of the standard DH transform Rz(θ)·Rx(α).
fn dh_rot(theta: f64, alpha: f64) -> Matrix3<f64> {
    let (st, ct) = theta.sin_cos();
    let (sa, ca) = alpha.sin_cos();
    Matrix3::new(ct, -st * ca, st * sa, st, ct * ca, -ct * sa, 0.0, sa, ca)
}

/// The arm-angle parametrisation of one tool pose in one configuration: every joint as a
/// function of ψ.
#[derive(Debug, Clone)]
pub struct ArmAngleFamily {
    /// Configuration.
    pub gc: GlobalConfig,
    /// Elbow angle (independent of ψ).
    pub q4: f64,
    as_: Matrix3<f64>,
    bs: Matrix3<f64>,
    cs: Matrix3<f64>,
    aw: Matrix3<f64>,
    bw: Matrix3<f64>,
    cw: Matrix3<f64>,
    lo: JointVector,
    hi: JointVector,
}

fn entry(a: &Matrix3<f64>, b: &Matrix3<f64>, c: &Matrix3<f64>, r: usize, k: usize) -> Trig {
    Trig {
        a: a[(r, k)],
        b: b[(r, k)],
        c: c[(r, k)],
    }
}

/// One joint's dependence on ψ.
#[derive(Debug, Clone, Copy)]
enum JointFn {
    /// θ = atan2(n, d) (the configuration sign already folded in).
    Tan { n: Trig, d: Trig },
    /// θ = g·acos(v).
    Cos { v: Trig, g: f64 },
}

impl ArmAngleFamily {
    fn joint_fns(&self) -> [(usize, JointFn); 6] {
        let g2 = self.gc.g2();
        let g6 = self.gc.g6();
        let s = |r, k| entry(&self.as_, &self.bs, &self.cs, r, k);
        let w = |r, k| entry(&self.aw, &self.bw, &self.cw, r, k);
        [
            (
                0,
                JointFn::Tan {
                    n: s(1, 1).scaled(g2),
                    d: s(0, 1).scaled(g2),
                },
            ),
            (
                1,
                JointFn::Cos {
                    v: s(2, 1).scaled(-1.0),
                    g: g2,
                },
            ),
            (
                2,
                JointFn::Tan {
                    n: s(2, 2).scaled(-g2),
                    d: s(2, 0).scaled(g2),
                },
            ),
            (
                4,
                JointFn::Tan {
                    n: w(1, 2).scaled(-g6),
                    d: w(0, 2).scaled(-g6),
                },
            ),
            (5, JointFn::Cos { v: w(2, 2), g: g6 }),
            (
                6,
                JointFn::Tan {
                    n: w(2, 1).scaled(-g6),
                    d: w(2, 0).scaled(g6),
                },
            ),
        ]
    }

    /// The joint vector at arm angle ψ (not checked against limits).
    pub fn joints(&self, psi: f64) -> JointVector {
        let (s, c) = psi.sin_cos();
        let mut q = [0.0; JOINTS];
        q[3] = self.q4;
        for (j, f) in self.joint_fns() {
            q[j] = match f {
                JointFn::Tan { n, d } => n.eval(s, c).atan2(d.eval(s, c)),
                JointFn::Cos { v, g } => g * v.eval(s, c).clamp(-1.0, 1.0).acos(),
            };
        }
        q
    }

    /// Allowed range of every joint in this configuration (limits minus margins, the sign
    /// constraints of A2/A3/A5 included).
    pub fn bounds(&self) -> (JointVector, JointVector) {
        (self.lo, self.hi)
    }

    /// Smallest distance of any joint to its allowed range (negative when outside), rad.
    pub fn margin(&self, q: &JointVector) -> f64 {
        let mut m = f64::INFINITY;
        for j in 0..JOINTS {
            m = m.min(q[j] - self.lo[j]).min(self.hi[j] - q[j]);
        }
        m
    }

    /// Margin at arm angle ψ.
    pub fn margin_at(&self, psi: f64) -> f64 {
        self.margin(&self.joints(psi))
    }

    /// The feasible arm-angle intervals `[lo, hi]` (lo < hi, within (−π, π]; an interval
    /// crossing ±π is split in two). Empty when no ψ works.
    pub fn feasible_intervals(&self) -> Vec<(f64, f64)> {
        let mut roots = Vec::with_capacity(48);
        for (j, f) in self.joint_fns() {
            for bound in [self.lo[j], self.hi[j]] {
                match f {
                    JointFn::Tan { n, d } => {
                        // θ = b  ⇔  n cos b − d sin b = 0 (and the right half-plane).
                        let (sb, cb) = bound.sin_cos();
                        n.scaled(cb).minus(&d.scaled(sb)).roots(&mut roots);
                    }
                    JointFn::Cos { v, .. } => {
                        let target = Trig {
                            a: 0.0,
                            b: 0.0,
                            c: bound.abs().cos(),
                        };
                        v.minus(&target).roots(&mut roots);
                    }
                }
            }
        }
        roots.push(-PI);
        roots.push(PI);
        roots.sort_by(f64::total_cmp);
        roots.dedup_by(|a, b| (*a - *b).abs() < 1e-13);
        let mut out: Vec<(f64, f64)> = Vec::new();
        for w in roots.windows(2) {
            let (a, b) = (w[0], w[1]);
            if b - a < 1e-12 {
                continue;
            }
            if self.margin_at(0.5 * (a + b)) >= 0.0 {
                match out.last_mut() {
                    Some(last) if (last.1 - a).abs() < 1e-12 => last.1 = b,
                    _ => out.push((a, b)),
                }
            }
        }
        out
    }

    /// The arm angle of largest joint-limit margin inside `[lo, hi]` (dense sampling then
    /// golden-section refinement). Returns (ψ, margin).
    pub fn best_in(&self, lo: f64, hi: f64) -> (f64, f64) {
        let n = (((hi - lo) / (TAU / 720.0)).ceil() as usize).clamp(8, 720);
        let mut best = (lo, f64::NEG_INFINITY);
        for i in 0..=n {
            let psi = lo + (hi - lo) * i as f64 / n as f64;
            let m = self.margin_at(psi);
            if m > best.1 {
                best = (psi, m);
            }
        }
        let h = (hi - lo) / n as f64;
        let (mut a, mut b) = ((best.0 - h).max(lo), (best.0 + h).min(hi));
        let gr = 0.5 * (5f64.sqrt() - 1.0);
        let mut x1 = b - gr * (b - a);
        let mut x2 = a + gr * (b - a);
        let mut f1 = self.margin_at(x1);
        let mut f2 = self.margin_at(x2);
        for _ in 0..40 {
            if f1 > f2 {
                b = x2;
                x2 = x1;
                f2 = f1;
                x1 = b - gr * (b - a);
                f1 = self.margin_at(x1);
            } else {
                a = x1;
                x1 = x2;
                f1 = f2;
                x2 = a + gr * (b - a);
                f2 = self.margin_at(x2);
            }
        }
        let (x, f) = if f1 > f2 { (x1, f1) } else { (x2, f2) };
        if f > best.1 { (x, f) } else { best }
    }

    /// The arm angle nearest to `prev` (within `[lo, hi]`) whose margin is at least `cap`, or,
    /// where no arm angle reaches `cap`, the one of largest margin. Keeps the elbow from
    /// swivelling more than the joint limits need (swivel is null-space motion: joint velocity
    /// without TCP motion). Returns (ψ, margin).
    pub fn best_near(&self, lo: f64, hi: f64, prev: f64, cap: f64) -> (f64, f64) {
        let n = (((hi - lo) / (TAU / 1440.0)).ceil() as usize).clamp(8, 1440);
        let mut best = (lo, f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..=n {
            let psi = lo + (hi - lo) * i as f64 / n as f64;
            let m = self.margin_at(psi).min(cap);
            let d = (psi - prev).abs();
            if m > best.1 + 1e-12 || ((m - best.1).abs() <= 1e-12 && d < best.2) {
                best = (psi, m, d);
            }
        }
        if best.1 < cap {
            return self.best_in(lo, hi);
        }
        (best.0, self.margin_at(best.0))
    }

    /// The arm angle of largest margin over all feasible intervals.
    pub fn best(&self) -> Option<(f64, f64)> {
        self.feasible_intervals()
            .into_iter()
            .map(|(a, b)| self.best_in(a, b))
            .max_by(|x, y| x.1.total_cmp(&y.1))
    }

    /// The feasible interval that contains ψ (intervals touching at ±π are joined, so the
    /// result may have `hi > π`).
    pub fn interval_containing(&self, psi: f64) -> Option<(f64, f64)> {
        let iv = self.feasible_intervals();
        let psi = wrap(psi);
        let k = iv
            .iter()
            .position(|&(a, b)| psi >= a - 1e-12 && psi <= b + 1e-12)?;
        let (mut a, mut b) = iv[k];
        // Join across ±π.
        let wraps =
            iv.len() > 1 && (iv[0].0 + PI).abs() < 1e-12 && (iv[iv.len() - 1].1 - PI).abs() < 1e-12;
        if wraps && k == iv.len() - 1 {
            b = iv[0].1 + TAU;
        }
        if wraps && k == 0 {
            a = iv[iv.len() - 1].0 - TAU;
        }
        Some((a, b))
    }
}

/// Margins used by the solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkMargins {
    /// Distance kept from every joint limit, rad.
    pub joint_limit_rad: f64,
    /// Smallest |q| for A2, A3, A5 (joint indices 1, 3, 5): the distance kept from the
    /// shoulder, elbow and wrist singularities and thus from a configuration change, rad.
    pub singular_rad: f64,
    /// Smallest horizontal distance of the wrist centre from the A1 axis, m.
    pub shoulder_axis_m: f64,
}

impl Default for IkMargins {
    fn default() -> Self {
        Self {
            joint_limit_rad: 0.02,
            singular_rad: 0.05,
            shoulder_axis_m: 1e-3,
        }
    }
}

/// The closed-form solver.
#[derive(Debug, Clone)]
pub struct ArmIk {
    arm: Lbr4,
    tool_inv: Isometry3<f64>,
    margins: IkMargins,
    d_bs: f64,
    d_se: f64,
    d_ew: f64,
    d_wf: f64,
}

impl ArmIk {
    /// A solver for the arm (its tool transform included) with default margins.
    pub fn new(arm: Lbr4) -> Self {
        Self::with_margins(arm, IkMargins::default())
    }

    /// A solver with explicit margins.
    pub fn with_margins(arm: Lbr4, margins: IkMargins) -> Self {
        Self {
            arm,
            tool_inv: arm.flange_to_tool.inverse(),
            margins,
            d_bs: DH_D_M[0],
            d_se: DH_D_M[2],
            d_ew: DH_D_M[4],
            d_wf: FLANGE_OFFSET_M,
        }
    }

    /// The arm model.
    pub fn arm(&self) -> &Lbr4 {
        &self.arm
    }

    /// The margins.
    pub fn margins(&self) -> IkMargins {
        self.margins
    }

    fn bounds(&self, gc: GlobalConfig) -> (JointVector, JointVector) {
        let m = self.margins.joint_limit_rad;
        let e = self.margins.singular_rad;
        let mut lo = [0.0; JOINTS];
        let mut hi = [0.0; JOINTS];
        for j in 0..JOINTS {
            lo[j] = Q_MIN_RAD[j] + m;
            hi[j] = Q_MAX_RAD[j] - m;
        }
        for (j, g) in [(1, gc.s2), (3, gc.s4), (5, gc.s6)] {
            if g > 0 {
                lo[j] = e;
            } else {
                hi[j] = -e;
            }
        }
        (lo, hi)
    }

    /// Shoulder position, shoulder→wrist vector and the flange rotation for a tool pose.
    fn wrist(&self, tool: &Isometry3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
        let flange = tool * self.tool_inv;
        let r07 = *flange.rotation.to_rotation_matrix().matrix();
        let p = flange.translation.vector;
        let w = p - r07.column(2) * self.d_wf;
        (w - Vector3::new(0.0, 0.0, self.d_bs), r07)
    }

    /// The arm-angle family of a tool pose in configuration `gc`.
    pub fn family(
        &self,
        tool: &Isometry3<f64>,
        gc: GlobalConfig,
    ) -> Result<ArmAngleFamily, IkError> {
        let (x_sw, r07) = self.wrist(tool);
        let (lo, hi) = self.bounds(gc);
        let l = x_sw.norm();
        let (dse, dew) = (self.d_se, self.d_ew);
        let c4 = (l * l - dse * dse - dew * dew) / (2.0 * dse * dew);
        let e = self.margins.singular_rad;
        let q4_max = Q_MAX_RAD[3] - self.margins.joint_limit_rad;
        let reach = |q4: f64| (dse * dse + dew * dew + 2.0 * dse * dew * q4.cos()).sqrt();
        if !(-1.0..=1.0).contains(&c4) {
            return Err(IkError::OutOfReach {
                distance_m: l,
                min_m: reach(q4_max),
                max_m: reach(e),
            });
        }
        let q4 = gc.g4() * c4.acos();
        if q4 < lo[3] || q4 > hi[3] {
            if q4.abs() < e {
                return Err(IkError::Singular {
                    what: "elbow (A3) stretched within its singular margin",
                });
            }
            return Err(IkError::JointLimit {
                gc,
                joint: 3,
                value_rad: q4,
                min_rad: lo[3],
                max_rad: hi[3],
            });
        }
        let r_h = x_sw.x.hypot(x_sw.y);
        if r_h < self.margins.shoulder_axis_m {
            return Err(IkError::Singular {
                what: "wrist centre on the A1 axis (shoulder singularity)",
            });
        }
        // Reference arm: θ3 = 0.
        let (s4, c4) = q4.sin_cos();
        let a = dse + dew * c4;
        let b = dew * s4;
        let beta = b.atan2(a);
        let th1 = x_sw.y.atan2(x_sw.x);
        let th2 = beta + (-r_h).atan2(x_sw.z);
        let alpha = shared_types::kinematics::DH_ALPHA_RAD;
        let r03_ref = dh_rot(th1, alpha[0]) * dh_rot(th2, alpha[1]) * dh_rot(0.0, alpha[2]);
        let u = x_sw / l;
        let ux = skew(&u);
        let as_ = ux * r03_ref;
        let bs = -(ux * ux) * r03_ref;
        let cs = (u * u.transpose()) * r03_ref;
        let r34t = dh_rot(q4, alpha[3]).transpose();
        let aw = r34t * as_.transpose() * r07;
        let bw = r34t * bs.transpose() * r07;
        let cw = r34t * cs.transpose() * r07;
        Ok(ArmAngleFamily {
            gc,
            q4,
            as_,
            bs,
            cs,
            aw,
            bw,
            cw,
            lo,
            hi,
        })
    }

    /// Joint vector for a tool pose at arm angle ψ in configuration `gc`, checked against the
    /// limits (with margins).
    pub fn solve(
        &self,
        tool: &Isometry3<f64>,
        gc: GlobalConfig,
        psi: f64,
    ) -> Result<JointVector, IkError> {
        let fam = self.family(tool, gc)?;
        let q = fam.joints(psi);
        if fam.margin(&q) < 0.0 {
            let detail = match fam.best() {
                Some((b, _)) => format!(" at ψ = {psi:.4} rad (best feasible ψ = {b:.4} rad)"),
                None => String::new(),
            };
            return Err(IkError::NoFeasibleArmAngle { gc, detail });
        }
        Ok(q)
    }

    /// Joint vector at the arm angle of largest margin. Returns (q, ψ).
    pub fn solve_best(
        &self,
        tool: &Isometry3<f64>,
        gc: GlobalConfig,
    ) -> Result<(JointVector, f64), IkError> {
        let fam = self.family(tool, gc)?;
        match fam.best() {
            Some((psi, _)) => Ok((fam.joints(psi), psi)),
            None => Err(IkError::NoFeasibleArmAngle {
                gc,
                detail: String::new(),
            }),
        }
    }

    /// The arm angle and configuration of a joint vector (inverse of [`solve`](Self::solve)).
    pub fn arm_angle(&self, q: &JointVector) -> Result<(f64, GlobalConfig), IkError> {
        let gc = GlobalConfig::of(q);
        let pose = self.arm.fk_tool(q);
        let (x_sw, _) = self.wrist(&pose);
        let l = x_sw.norm();
        let r_h = x_sw.x.hypot(x_sw.y);
        if r_h < 1e-12 || l < 1e-12 {
            return Err(IkError::Singular {
                what: "wrist centre on the A1 axis (shoulder singularity)",
            });
        }
        let (s4, c4) = q[3].sin_cos();
        let beta = (self.d_ew * s4).atan2(self.d_se + self.d_ew * c4);
        let th1 = x_sw.y.atan2(x_sw.x);
        let th2 = beta + (-r_h).atan2(x_sw.z);
        let alpha = shared_types::kinematics::DH_ALPHA_RAD;
        let r03_ref = dh_rot(th1, alpha[0]) * dh_rot(th2, alpha[1]) * dh_rot(0.0, alpha[2]);
        let r03 = dh_rot(q[0], alpha[0]) * dh_rot(q[1], alpha[1]) * dh_rot(q[2], alpha[2]);
        let rot = r03 * r03_ref.transpose();
        let u = x_sw / l;
        let cos = 0.5 * (rot.trace() - 1.0);
        let vee = Vector3::new(
            rot[(2, 1)] - rot[(1, 2)],
            rot[(0, 2)] - rot[(2, 0)],
            rot[(1, 0)] - rot[(0, 1)],
        ) * 0.5;
        Ok((vee.dot(&u).atan2(cos), gc))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::{Rng, RngExt, SeedableRng};
    use shared_types::kinematics::THESIS_START_Q_RAD;

    fn tool() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.17),
            UnitQuaternion::identity(),
        )
    }

    fn random_q(rng: &mut impl Rng, m: &IkMargins) -> JointVector {
        loop {
            let mut q = [0.0; 7];
            for (i, qi) in q.iter_mut().enumerate() {
                *qi = rng.random_range(
                    Q_MIN_RAD[i] + m.joint_limit_rad..Q_MAX_RAD[i] - m.joint_limit_rad,
                );
            }
            if q[1].abs() > m.singular_rad
                && q[3].abs() > m.singular_rad
                && q[5].abs() > m.singular_rad
            {
                return q;
            }
        }
    }

    fn pose_err(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
        let dp = (a.translation.vector - b.translation.vector).norm();
        let dr = (a.rotation.inverse() * b.rotation).angle();
        (dp, dr)
    }

    #[test]
    fn round_trip_on_random_reachable_poses() {
        let ik = ArmIk::new(Lbr4::new(tool()));
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(7);
        let mut n = 0;
        for _ in 0..3000 {
            let q = random_q(&mut rng, &ik.margins());
            let Ok((psi, gc)) = ik.arm_angle(&q) else {
                continue;
            };
            let pose = ik.arm().fk_tool(&q);
            let fam = ik.family(&pose, gc).expect("family");
            let back = fam.joints(psi);
            for j in 0..7 {
                assert!(
                    (back[j] - q[j]).abs() < 1e-9,
                    "joint {j}: {} vs {} (q {q:?})",
                    back[j],
                    q[j]
                );
            }
            let (dp, dr) = pose_err(&ik.arm().fk_tool(&back), &pose);
            assert!(dp < 1e-9 && dr < 1e-9);
            // Every ψ in a feasible interval gives the same pose, within the limits.
            for (a, b) in fam.feasible_intervals() {
                for k in 0..5 {
                    let p = a + (b - a) * (k as f64 + 0.5) / 5.0;
                    let qq = fam.joints(p);
                    assert!(fam.margin(&qq) >= -1e-9);
                    assert_eq!(GlobalConfig::of(&qq), gc);
                    let (dp, dr) = pose_err(&ik.arm().fk_tool(&qq), &pose);
                    assert!(dp < 1e-9 && dr < 1e-9, "ψ {p}: {dp} {dr}");
                }
            }
            // The true ψ lies in one of the feasible intervals.
            assert!(
                fam.interval_containing(psi).is_some(),
                "ψ {psi} not feasible: {:?}",
                fam.feasible_intervals()
            );
            n += 1;
        }
        assert!(n > 2900);
    }

    #[test]
    fn intervals_agree_with_dense_sampling() {
        let ik = ArmIk::new(Lbr4::new(tool()));
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let q = random_q(&mut rng, &ik.margins());
            let pose = ik.arm().fk_tool(&q);
            let fam = ik.family(&pose, GlobalConfig::of(&q)).unwrap();
            let iv = fam.feasible_intervals();
            for k in 0..2000 {
                let psi = -PI + TAU * (k as f64 + 0.37) / 2000.0;
                let feas = fam.margin_at(psi) >= 0.0;
                let inside = iv.iter().any(|&(a, b)| psi >= a && psi <= b);
                if feas != inside {
                    // Only allowed right at a boundary.
                    let near = iv
                        .iter()
                        .any(|&(a, b)| (psi - a).abs() < 1e-6 || (psi - b).abs() < 1e-6);
                    assert!(
                        near,
                        "ψ {psi}: feasible {feas}, in intervals {inside}, {iv:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn best_arm_angle_has_positive_margin_and_is_maximal_on_a_grid() {
        let ik = ArmIk::new(Lbr4::new(tool()));
        let pose = ik.arm().fk_tool(&THESIS_START_Q_RAD);
        let gc = GlobalConfig::of(&THESIS_START_Q_RAD);
        let fam = ik.family(&pose, gc).unwrap();
        let (psi, m) = fam.best().unwrap();
        assert!(m > 0.0);
        for k in 0..3600 {
            let p = -PI + TAU * k as f64 / 3600.0;
            assert!(
                fam.margin_at(p) <= m + 1e-9,
                "ψ {p} has a larger margin than the best {psi}"
            );
        }
    }

    #[test]
    fn unreachable_and_singular_poses_are_errors_with_reasons() {
        let ik = ArmIk::new(Lbr4::default());
        let gc = GlobalConfig {
            s2: 1,
            s4: 1,
            s6: 1,
        };
        let far = Isometry3::translation(1.5, 0.0, 0.3);
        assert!(matches!(
            ik.solve(&far, gc, 0.0),
            Err(IkError::OutOfReach { .. })
        ));
        // Flange straight above the base: wrist centre on the A1 axis.
        let above = Isometry3::translation(0.0, 0.0, 0.9);
        let e = ik.family(&above, gc).unwrap_err();
        assert!(matches!(e, IkError::Singular { .. }), "{e}");
        // Fully stretched arm: elbow singular.
        let q = [0.3, 0.5, 0.2, 0.0, 0.1, 0.6, 0.0];
        let pose = ik.arm().fk_tool(&q);
        let e = ik.family(&pose, gc).unwrap_err();
        assert!(
            matches!(e, IkError::Singular { .. } | IkError::OutOfReach { .. }),
            "{e}"
        );
        assert!(e.to_string().starts_with("unable to"));
    }

    #[test]
    fn pose_outside_the_configuration_is_not_silently_flipped() {
        let ik = ArmIk::new(Lbr4::default());
        // A pose whose only solutions need A2 > 0 ... asked with A2 < 0 at an infeasible ψ.
        let q = [0.0, 1.9, 0.0, 1.9, 0.0, 1.9, 0.0];
        let pose = ik.arm().fk_tool(&q);
        let gc = GlobalConfig::of(&q);
        let (psi, _) = ik.arm_angle(&q).unwrap();
        assert!(ik.solve(&pose, gc, psi).is_ok());
        for other in GlobalConfig::all() {
            if let Ok(sol) = ik.solve(&pose, other, psi) {
                assert_eq!(
                    GlobalConfig::of(&sol),
                    other,
                    "solver returned a different configuration"
                );
            }
        }
    }

    #[test]
    fn near_singular_and_limit_poses_round_trip() {
        let ik = ArmIk::with_margins(
            Lbr4::new(tool()),
            IkMargins {
                joint_limit_rad: 1e-6,
                singular_rad: 1e-4,
                shoulder_axis_m: 1e-6,
            },
        );
        let lim = [
            Q_MAX_RAD[0] - 1e-5,
            -0.001,
            1.2,
            Q_MIN_RAD[3] + 1e-5,
            -2.9,
            0.002,
            Q_MAX_RAD[6] - 1e-5,
        ];
        for q in [lim, [0.1, 0.0011, -0.3, 0.001, 0.4, -0.0011, 0.2]] {
            let (psi, gc) = ik.arm_angle(&q).unwrap();
            let pose = ik.arm().fk_tool(&q);
            let back = ik.solve(&pose, gc, psi).unwrap();
            let (dp, dr) = pose_err(&ik.arm().fk_tool(&back), &pose);
            assert!(dp < 1e-9 && dr < 1e-9, "{dp} {dr}");
            for j in 0..7 {
                assert!(
                    (back[j] - q[j]).abs() < 1e-6,
                    "joint {j}: {} vs {}",
                    back[j],
                    q[j]
                );
            }
        }
    }
}
