//! KUKA LBR4 kinematic model: standard Denavit–Hartenberg chain (fri-1x.md §10), forward
//! kinematics to the flange and the tool, and the geometric Jacobian.
//!
//! ```
//! use shared_types::kinematics::{Lbr4, THESIS_START_Q_RAD};
//! let arm = Lbr4::default();
//! let flange = arm.fk_flange(&THESIS_START_Q_RAD);
//! assert!((flange.translation.vector.z - 0.5893).abs() < 1e-3);
//! ```
//!
//! Joint order is the FRI order A1, A2, E1, A3, A4, A5, A6. Every function here is allocation-free
//! and may be called on the servo's real-time thread.

use nalgebra::{Isometry3, Quaternion, SMatrix, Translation3, UnitQuaternion, Vector3};

/// A 6×7 matrix (the geometric Jacobian's shape).
pub type Matrix6x7<T> = SMatrix<T, 6, 7>;

/// Number of joints of the LBR4.
pub const JOINTS: usize = 7;

/// Joint vector in FRI order.
pub type JointVector = [f64; JOINTS];

/// Standard DH offsets d_i in metres (DQ Robotics `KukaLw4Robot`; base height 0.310 m).
pub const DH_D_M: JointVector = [0.310, 0.0, 0.400, 0.0, 0.390, 0.0, 0.0];
/// Standard DH twists α_i in radians.
pub const DH_ALPHA_RAD: JointVector = [
    core::f64::consts::FRAC_PI_2,
    -core::f64::consts::FRAC_PI_2,
    -core::f64::consts::FRAC_PI_2,
    core::f64::consts::FRAC_PI_2,
    core::f64::consts::FRAC_PI_2,
    -core::f64::consts::FRAC_PI_2,
    0.0,
];
/// Distance from the A6 frame origin (wrist centre) to the flange along A6's axis.
pub const FLANGE_OFFSET_M: f64 = 0.078;

const DEG: f64 = core::f64::consts::PI / 180.0;

/// Joint position limits (fri-1x.md §10).
pub const Q_MAX_RAD: JointVector = [
    170.0 * DEG,
    120.0 * DEG,
    170.0 * DEG,
    120.0 * DEG,
    170.0 * DEG,
    120.0 * DEG,
    170.0 * DEG,
];
/// Lower joint position limits (symmetric).
pub const Q_MIN_RAD: JointVector = [
    -170.0 * DEG,
    -120.0 * DEG,
    -170.0 * DEG,
    -120.0 * DEG,
    -170.0 * DEG,
    -120.0 * DEG,
    -170.0 * DEG,
];
/// Joint velocity limits, LBR4+ row of fri-1x.md §10 (the lower, safer one).
pub const QD_MAX_RADPS: JointVector = [1.920, 1.920, 2.234, 2.234, 3.560, 3.211, 3.211];
/// Joint acceleration limits (rsidef7.dat, fri-1x.md §10).
pub const QDD_MAX_RADPS2: JointVector = [
    1200.0 * DEG,
    1200.0 * DEG,
    1600.0 * DEG,
    1600.0 * DEG,
    2500.0 * DEG,
    4400.0 * DEG,
    4400.0 * DEG,
];
/// Joint torque limits (URDF effort).
pub const TAU_MAX_NM: JointVector = [176.0, 176.0, 100.0, 100.0, 100.0, 38.0, 38.0];

/// The thesis's start configuration (thesis §4).
pub const THESIS_START_Q_RAD: JointVector = [
    0.296726, -0.538593, -1.44948, -1.83679, 1.12469, 1.08737, -0.217824,
];

/// The arm model: the DH chain plus the flange→tool transform of the mounted gripper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lbr4 {
    /// Tool centre point in flange coordinates (from config).
    pub flange_to_tool: Isometry3<f64>,
}

impl Default for Lbr4 {
    fn default() -> Self {
        Self {
            flange_to_tool: Isometry3::identity(),
        }
    }
}

fn dh_transform(theta: f64, d: f64, alpha: f64) -> Isometry3<f64> {
    // Standard DH: Rz(θ) · Tz(d) · Rx(α) (all a_i are zero for the LBR4). Tz commutes with Rz,
    // so the rotation is Rz(θ)·Rx(α), composed directly as quaternions (this runs on the servo's
    // RT thread several times per cycle; no matrix-to-quaternion conversion).
    let (sz, cz) = (0.5 * theta).sin_cos();
    let (sx, cx) = (0.5 * alpha).sin_cos();
    // q_z(θ) · q_x(α) with q_z = (cz, 0, 0, sz) and q_x = (cx, sx, 0, 0), as (w, i, j, k).
    let q = Quaternion::new(cz * cx, cz * sx, sz * sx, sz * cx);
    Isometry3::from_parts(
        Translation3::new(0.0, 0.0, d),
        UnitQuaternion::new_unchecked(q),
    )
}

impl Lbr4 {
    /// A model with the given tool transform.
    pub fn new(flange_to_tool: Isometry3<f64>) -> Self {
        Self { flange_to_tool }
    }

    /// Frames of the chain in base coordinates: index 0 is the base, index i the frame after
    /// joint i (so index 7 is the A6 frame at the wrist centre, before the flange offset).
    pub fn joint_frames(&self, q: &JointVector) -> [Isometry3<f64>; JOINTS + 1] {
        let mut frames = [Isometry3::identity(); JOINTS + 1];
        for i in 0..JOINTS {
            frames[i + 1] = frames[i] * dh_transform(q[i], DH_D_M[i], DH_ALPHA_RAD[i]);
        }
        frames
    }

    /// The flange frame in base coordinates (z out of the flange).
    pub fn fk_flange(&self, q: &JointVector) -> Isometry3<f64> {
        let frames = self.joint_frames(q);
        frames[JOINTS] * Translation3::new(0.0, 0.0, FLANGE_OFFSET_M)
    }

    /// The tool frame (TCP) in base coordinates.
    pub fn fk_tool(&self, q: &JointVector) -> Isometry3<f64> {
        self.fk_flange(q) * self.flange_to_tool
    }

    /// Geometric Jacobian of the tool point in the base frame: rows (vx, vy, vz, wx, wy, wz),
    /// so `[v; ω] = J · q̇`.
    pub fn jacobian_tool(&self, q: &JointVector) -> Matrix6x7<f64> {
        let frames = self.joint_frames(q);
        let tool =
            frames[JOINTS] * Translation3::new(0.0, 0.0, FLANGE_OFFSET_M) * self.flange_to_tool;
        let p_tool = tool.translation.vector;
        let mut j = Matrix6x7::zeros();
        for i in 0..JOINTS {
            // Joint i turns about the z axis of frame i.
            let z: Vector3<f64> = frames[i].rotation * Vector3::z();
            let p = frames[i].translation.vector;
            let v = z.cross(&(p_tool - p));
            for r in 0..3 {
                j[(r, i)] = v[r];
                j[(r + 3, i)] = z[r];
            }
        }
        j
    }

    /// Linear TCP speed for a joint velocity.
    pub fn tcp_speed_mps(&self, q: &JointVector, qd: &JointVector) -> f64 {
        let j = self.jacobian_tool(q);
        let mut v = Vector3::<f64>::zeros();
        for i in 0..JOINTS {
            for r in 0..3 {
                v[r] += j[(r, i)] * qd[i];
            }
        }
        v.norm()
    }
}

/// True when every joint is inside its position limits shrunk by `margin_rad`.
pub fn within_position_limits(q: &JointVector, margin_rad: f64) -> bool {
    q.iter()
        .zip(Q_MIN_RAD.iter().zip(Q_MAX_RAD.iter()))
        .all(|(&x, (&lo, &hi))| x.is_finite() && x >= lo + margin_rad && x <= hi - margin_rad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn thesis_start_flange_matches_golden_value() {
        let arm = Lbr4::default();
        let f = arm.fk_flange(&THESIS_START_Q_RAD);
        let p = f.translation.vector;
        assert!(
            (p - Vector3::new(-0.0786, 0.3869, 0.5893)).norm() < 1e-4,
            "flange at {p:?}"
        );
        let approach = f.rotation * Vector3::z();
        assert!(
            approach.dot(&-Vector3::x()) > 0.99,
            "approach axis {approach:?}"
        );
    }

    #[test]
    fn zero_configuration_stands_upright() {
        let arm = Lbr4::default();
        let p = arm.fk_flange(&[0.0; 7]).translation.vector;
        assert!((p - Vector3::new(0.0, 0.0, 0.310 + 0.4 + 0.39 + 0.078)).norm() < 1e-12);
    }

    fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> [f64; 6] {
        let dp = b.translation.vector - a.translation.vector;
        let dr = (b.rotation * a.rotation.inverse()).scaled_axis();
        [dp.x, dp.y, dp.z, dr.x, dr.y, dr.z]
    }

    #[test]
    fn jacobian_matches_finite_differences_at_random_joints() {
        let tool = Isometry3::from_parts(
            Translation3::new(0.01, -0.02, 0.17),
            UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
        );
        let arm = Lbr4::new(tool);
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..200 {
            let mut q = [0.0; 7];
            for (i, qi) in q.iter_mut().enumerate() {
                *qi = rng.random_range(Q_MIN_RAD[i]..Q_MAX_RAD[i]);
            }
            let j = arm.jacobian_tool(&q);
            let h = 1e-6;
            for i in 0..7 {
                let mut qp = q;
                let mut qm = q;
                qp[i] += h;
                qm[i] -= h;
                let e = pose_error(&arm.fk_tool(&qm), &arm.fk_tool(&qp));
                for r in 0..6 {
                    let fd = e[r] / (2.0 * h);
                    assert!(
                        (fd - j[(r, i)]).abs() < 1e-6,
                        "J[{r},{i}] {} vs fd {fd}",
                        j[(r, i)]
                    );
                }
            }
        }
    }

    #[test]
    fn dh_transform_matches_the_textbook_matrix() {
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..500 {
            let (t, a, d) = (
                rng.random_range(-4.0..4.0),
                rng.random_range(-4.0..4.0),
                rng.random_range(-1.0..1.0),
            );
            let (st, ct) = f64::sin_cos(t);
            let (sa, ca) = f64::sin_cos(a);
            let want =
                nalgebra::Matrix3::new(ct, -st * ca, st * sa, st, ct * ca, -ct * sa, 0.0, sa, ca);
            let got = dh_transform(t, d, a);
            assert!(
                (got.rotation.to_rotation_matrix().matrix() - want)
                    .abs()
                    .max()
                    < 1e-12
            );
            assert!((got.translation.vector - Vector3::new(0.0, 0.0, d)).norm() < 1e-15);
        }
    }

    #[test]
    fn limits_check_rejects_nan_and_out_of_range() {
        assert!(within_position_limits(&[0.0; 7], 0.01));
        let mut q = [0.0; 7];
        q[1] = f64::NAN;
        assert!(!within_position_limits(&q, 0.0));
        q[1] = Q_MAX_RAD[1] - 0.005;
        assert!(!within_position_limits(&q, 0.01));
    }
}
