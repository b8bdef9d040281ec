//! From views of the board to a calibration: the intrinsics and distortion (`calibrateCamera`),
//! the hand-eye transform (`calibrateHandEye` by Tsai, Park and Daniilidis, chosen by how well
//! each makes the board stand still in the base frame), and the board's pose, so the table plane.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use opencv::core::{self, Mat, Point2f, Point3f, Size, TermCriteria, Vector};
use opencv::prelude::*;
use serde::Serialize;

use super::board::Board;

/// One captured view: where the flange was (from the measured joints) and the corners seen.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    pub t_base_flange: Isometry3<f64>,
    /// Image corners in OpenCV's order, oriented like the board (see `orient_corners`).
    pub corners: Vec<[f64; 2]>,
}

/// The intrinsics a calibration starts from (the config's `[camera]`) and finds.
pub use shared_types::camera::Intrinsics;

/// A hand-eye method's answer and how well it fits.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HandEyeAnswer {
    pub method: &'static str,
    #[serde(skip)]
    pub t_flange_camera: Isometry3<f64>,
    /// RMS distance of each view's board position in base from their mean (mm) ...
    pub residual_mm: f64,
    /// ... and RMS angle of each view's board rotation from their mean (°).
    pub residual_deg: f64,
}

/// What a calibration found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    pub intrinsics: Intrinsics,
    /// `calibrateCamera`'s RMS reprojection error (px).
    pub rms_px: f64,
    /// Per view: RMS reprojection error with its own board pose (px).
    pub per_view_rms_px: Vec<f64>,
    /// Every hand-eye method tried, best first.
    pub hand_eye: Vec<HandEyeAnswer>,
    /// The chosen hand-eye transform (the first of `hand_eye`).
    #[serde(skip)]
    pub t_flange_camera: Isometry3<f64>,
    /// The board in base coordinates (the mean over the views, with the chosen hand-eye).
    #[serde(skip)]
    pub t_base_board: Isometry3<f64>,
    /// The largest rotation between two views' flange poses (°) and the spread of their rotation
    /// axes (the smallest singular value of the axis matrix, 0 = all parallel).
    pub max_view_rotation_deg: f64,
    pub rotation_axis_spread: f64,
}

/// Why the data cannot give a calibration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    #[error("{views} view(s) with the board found; at least {min} are needed")]
    TooFewViews { views: usize, min: usize },
    #[error(
        "the views' flange rotations do not constrain the hand-eye rotation: the largest turn between two views is {max_deg:.1}° (at least {min_deg:.1}° needed) and the turn axes spread {spread:.3} (at least {min_spread:.3}: two non-parallel axes)"
    )]
    RotationUnconstrained {
        max_deg: f64,
        min_deg: f64,
        spread: f64,
        min_spread: f64,
    },
    #[error(
        "reprojection RMS {rms_px:.3} px exceeds {max_px:.3} px: the corners or the model are poor"
    )]
    PoorFit { rms_px: f64, max_px: f64 },
    #[error("OpenCV: {0}")]
    OpenCv(String),
}

impl From<opencv::Error> for Refusal {
    fn from(e: opencv::Error) -> Self {
        Refusal::OpenCv(e.to_string())
    }
}

/// Limits below which a calibration is refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Acceptance {
    pub min_views: usize,
    pub min_rotation_deg: f64,
    pub min_axis_spread: f64,
    pub max_rms_px: f64,
}

impl Default for Acceptance {
    fn default() -> Self {
        Self {
            min_views: 8,
            min_rotation_deg: 10.0,
            min_axis_spread: 0.1,
            max_rms_px: 1.0,
        }
    }
}

/// Calibrates from `views` of `board`, starting from `initial` (k3 held at 0: a webcam's lens
/// does not need it and free it trades against k1/k2 on a table-top's few views).
pub fn calibrate(
    views: &[View],
    board: &Board,
    initial: &Intrinsics,
    accept: &Acceptance,
) -> Result<Calibration, Refusal> {
    if views.len() < accept.min_views {
        return Err(Refusal::TooFewViews {
            views: views.len(),
            min: accept.min_views,
        });
    }
    let (max_view_rotation_deg, rotation_axis_spread) = rotation_diversity(views);
    if max_view_rotation_deg < accept.min_rotation_deg
        || rotation_axis_spread < accept.min_axis_spread
    {
        return Err(Refusal::RotationUnconstrained {
            max_deg: max_view_rotation_deg,
            min_deg: accept.min_rotation_deg,
            spread: rotation_axis_spread,
            min_spread: accept.min_axis_spread,
        });
    }
    let obj: Vector<Point3f> = board
        .object_points()
        .iter()
        .map(|p| Point3f::new(p.x as f32, p.y as f32, p.z as f32))
        .collect();
    let mut object_points = Vector::<Vector<Point3f>>::new();
    let mut image_points = Vector::<Vector<Point2f>>::new();
    for v in views {
        object_points.push(obj.clone());
        image_points.push(
            v.corners
                .iter()
                .map(|c| Point2f::new(c[0] as f32, c[1] as f32))
                .collect(),
        );
    }
    let mut k = Mat::from_slice_2d(&[
        [initial.fx, 0.0, initial.cx],
        [0.0, initial.fy, initial.cy],
        [0.0, 0.0, 1.0],
    ])?;
    let mut dist = Mat::from_slice(&initial.dist)?.try_clone()?;
    let mut rvecs = Vector::<Mat>::new();
    let mut tvecs = Vector::<Mat>::new();
    let flags = opencv::calib3d::CALIB_USE_INTRINSIC_GUESS | opencv::calib3d::CALIB_FIX_K3;
    let criteria = TermCriteria::new(
        core::TermCriteria_Type::COUNT as i32 | core::TermCriteria_Type::EPS as i32,
        100,
        1e-12,
    )?;
    let rms_px = opencv::calib3d::calibrate_camera(
        &object_points,
        &image_points,
        Size::new(initial.width as i32, initial.height as i32),
        &mut k,
        &mut dist,
        &mut rvecs,
        &mut tvecs,
        flags,
        criteria,
    )?;
    let at = |m: &Mat, r: i32, c: i32| -> Result<f64, Refusal> { Ok(*m.at_2d::<f64>(r, c)?) };
    let d: Vec<f64> = (0..5)
        .map(|i| dist.at::<f64>(i).copied())
        .collect::<Result<_, _>>()?;
    let intrinsics = Intrinsics {
        width: initial.width,
        height: initial.height,
        fx: at(&k, 0, 0)?,
        fy: at(&k, 1, 1)?,
        cx: at(&k, 0, 2)?,
        cy: at(&k, 1, 2)?,
        dist: [d[0], d[1], d[2], d[3], d[4]],
    };
    if !(rms_px.is_finite() && rms_px <= accept.max_rms_px) {
        return Err(Refusal::PoorFit {
            rms_px,
            max_px: accept.max_rms_px,
        });
    }
    let mut t_cam_board = Vec::with_capacity(views.len());
    for i in 0..views.len() {
        t_cam_board.push(isometry_of(&rvecs.get(i)?, &tvecs.get(i)?)?);
    }
    let per_view_rms_px = views
        .iter()
        .zip(&t_cam_board)
        .map(|(v, t)| reprojection_rms(&intrinsics, board, t, &v.corners))
        .collect();

    let mut r_g2b = Vector::<Mat>::new();
    let mut t_g2b = Vector::<Mat>::new();
    let mut r_t2c = Vector::<Mat>::new();
    let mut t_t2c = Vector::<Mat>::new();
    for (v, t) in views.iter().zip(&t_cam_board) {
        let (r, tr) = mats_of(&v.t_base_flange)?;
        r_g2b.push(r);
        t_g2b.push(tr);
        let (r, tr) = mats_of(t)?;
        r_t2c.push(r);
        t_t2c.push(tr);
    }
    use opencv::calib3d::HandEyeCalibrationMethod as M;
    let mut hand_eye = Vec::new();
    for (method, name) in [
        (M::CALIB_HAND_EYE_TSAI, "tsai"),
        (M::CALIB_HAND_EYE_PARK, "park"),
        (M::CALIB_HAND_EYE_DANIILIDIS, "daniilidis"),
    ] {
        let mut r = Mat::default();
        let mut t = Mat::default();
        opencv::calib3d::calibrate_hand_eye(
            &r_g2b, &t_g2b, &r_t2c, &t_t2c, &mut r, &mut t, method,
        )?;
        let x = isometry_of_rt(&r, &t)?;
        if !x.translation.vector.iter().all(|v| v.is_finite()) {
            continue;
        }
        let boards: Vec<Isometry3<f64>> = views
            .iter()
            .zip(&t_cam_board)
            .map(|(v, tcb)| v.t_base_flange * x * tcb)
            .collect();
        let (_, residual_mm, residual_deg) = mean_pose(&boards);
        hand_eye.push(HandEyeAnswer {
            method: name,
            t_flange_camera: x,
            residual_mm,
            residual_deg,
        });
    }
    // one degree of board rotation scatter weighs like 5 mm: at 0.4 m a degree moves 7 mm
    hand_eye.sort_by(|a, b| {
        let s = |h: &HandEyeAnswer| h.residual_mm + 5.0 * h.residual_deg;
        s(a).total_cmp(&s(b))
    });
    let Some(best) = hand_eye.first() else {
        return Err(Refusal::OpenCv(
            "no hand-eye method gave a finite answer".into(),
        ));
    };
    let t_flange_camera = best.t_flange_camera;
    let boards: Vec<Isometry3<f64>> = views
        .iter()
        .zip(&t_cam_board)
        .map(|(v, tcb)| v.t_base_flange * t_flange_camera * tcb)
        .collect();
    let (t_base_board, _, _) = mean_pose(&boards);
    Ok(Calibration {
        intrinsics,
        rms_px,
        per_view_rms_px,
        hand_eye,
        t_flange_camera,
        t_base_board,
        max_view_rotation_deg,
        rotation_axis_spread,
    })
}

/// The table frame a board pose implies: the nominal table's origin moved along the nominal
/// normal onto the board's plane (less the board's thickness), its z turned onto the board's
/// normal. The table's x–y origin and yaw are conventions of the config and stay.
pub fn table_from_board(
    nominal_t_base_table: &Isometry3<f64>,
    t_base_board: &Isometry3<f64>,
    thickness_m: f64,
) -> Isometry3<f64> {
    let n = t_base_board.rotation * Vector3::z();
    let p0 = t_base_board.translation.vector - n * thickness_m;
    let o = nominal_t_base_table.translation.vector;
    let nz = nominal_t_base_table.rotation * Vector3::z();
    // the nominal origin along the nominal normal onto the plane n·(x − p0) = 0
    let s = n.dot(&(p0 - o)) / n.dot(&nz);
    let origin = o + nz * s;
    let tilt = UnitQuaternion::rotation_between(&nz, &n).unwrap_or_else(UnitQuaternion::identity);
    Isometry3::from_parts(
        Translation3::from(origin),
        tilt * nominal_t_base_table.rotation,
    )
}

/// RMS reprojection error of `corners` for a board at `t_cam_board`.
pub fn reprojection_rms(
    k: &Intrinsics,
    board: &Board,
    t_cam_board: &Isometry3<f64>,
    corners: &[[f64; 2]],
) -> f64 {
    let pts = board.object_points();
    let mut sum = 0.0;
    for (p, c) in pts.iter().zip(corners) {
        match k.project(&(t_cam_board * p)) {
            Some(q) => sum += (q[0] - c[0]).powi(2) + (q[1] - c[1]).powi(2),
            None => return f64::INFINITY,
        }
    }
    (sum / pts.len().max(1) as f64).sqrt()
}

/// The largest turn between two views' flanges (°), and the smallest singular value of the
/// matrix of the unit turn axes between consecutive views over √n (0 when they all share one
/// axis: the hand-eye rotation about it is then unknown).
fn rotation_diversity(views: &[View]) -> (f64, f64) {
    let mut max_deg: f64 = 0.0;
    for (i, a) in views.iter().enumerate() {
        for b in &views[i + 1..] {
            let d = a.t_base_flange.rotation.inverse() * b.t_base_flange.rotation;
            max_deg = max_deg.max(d.angle().to_degrees());
        }
    }
    let mut axes = Vec::new();
    for (i, a) in views.iter().enumerate() {
        for b in &views[i + 1..] {
            let d = a.t_base_flange.rotation.inverse() * b.t_base_flange.rotation;
            if d.angle() > 2f64.to_radians()
                && let Some(ax) = d.axis()
            {
                axes.push(ax.into_inner());
            }
        }
    }
    if axes.len() < 2 {
        return (max_deg, 0.0);
    }
    let mut m = Matrix3::zeros();
    for a in &axes {
        m += a * a.transpose();
    }
    m /= axes.len() as f64;
    let eig = m.symmetric_eigen().eigenvalues;
    let mut e: Vec<f64> = eig.iter().copied().collect();
    e.sort_by(|a, b| b.total_cmp(a));
    // the second eigenvalue: > 0 as soon as two axes are not parallel
    (max_deg, e[1].max(0.0).sqrt())
}

/// The mean of poses (translation mean, quaternion mean) and the RMS translation (mm) and
/// rotation (°) deviations from it.
pub fn mean_pose(poses: &[Isometry3<f64>]) -> (Isometry3<f64>, f64, f64) {
    let n = poses.len().max(1) as f64;
    let t = poses
        .iter()
        .fold(Vector3::zeros(), |s, p| s + p.translation.vector)
        / n;
    let q0 = poses[0].rotation;
    let mut acc = nalgebra::Vector4::zeros();
    for p in poses {
        let mut q = p.rotation.into_inner().coords;
        if q.dot(&q0.into_inner().coords) < 0.0 {
            q = -q;
        }
        acc += q;
    }
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(acc / n));
    let mean = Isometry3::from_parts(Translation3::from(t), q);
    let (mut st, mut sr) = (0.0, 0.0);
    for p in poses {
        st += (p.translation.vector - t).norm_squared();
        sr += (q.inverse() * p.rotation).angle().powi(2);
    }
    (mean, (st / n).sqrt() * 1e3, (sr / n).sqrt().to_degrees())
}

fn isometry_of(rvec: &Mat, tvec: &Mat) -> Result<Isometry3<f64>, Refusal> {
    let mut r = Mat::default();
    opencv::calib3d::rodrigues_def(rvec, &mut r)?;
    isometry_of_rt(&r, tvec)
}

fn isometry_of_rt(r: &Mat, t: &Mat) -> Result<Isometry3<f64>, Refusal> {
    let mut m = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            m[(i, j)] = *r.at_2d::<f64>(i as i32, j as i32)?;
        }
    }
    let tv = Vector3::new(*t.at::<f64>(0)?, *t.at::<f64>(1)?, *t.at::<f64>(2)?);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    Ok(Isometry3::from_parts(Translation3::from(tv), rot))
}

fn mats_of(t: &Isometry3<f64>) -> Result<(Mat, Mat), Refusal> {
    let r = t.rotation.to_rotation_matrix();
    let m = r.matrix();
    let rows = [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ];
    let v = t.translation.vector;
    Ok((
        Mat::from_slice_2d(&rows)?,
        Mat::from_slice_2d(&[[v.x], [v.y], [v.z]])?,
    ))
}
