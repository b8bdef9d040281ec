//! The views a camera calibration moves through: chosen automatically around where the board
//! is said to lie, each reachable in the task's arm configuration, the whole board inside the
//! image with a margin for the calibration error still unknown, the tool well above the table,
//! and together diverse (image regions, tilt directions, turns about the optical axis), which is
//! what constrains the intrinsics and the hand-eye rotation.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rt_config::Config;
use serde::Serialize;
use shared_types::kinematics::JointVector;

use super::board::Board;

/// How the views are chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseOptions {
    /// Number of views.
    pub count: usize,
    /// Camera-to-aim-point distances (m).
    pub distances_m: [f64; 3],
    /// Tilts of the optical axis from the table normal (rad).
    pub tilts_rad: [f64; 3],
    /// Turns about the optical axis (rad).
    pub rolls_rad: [f64; 3],
    /// Aim points off the board centre, as a fraction of its half size.
    pub aim_offsets: [f64; 2],
    /// Pixels kept free at the image border around the predicted board (the calibration error
    /// is not yet known: ±3 % focal, ±8 px centre, 1° hand-eye move corners 20–40 px).
    pub border_margin_px: f64,
    /// The tool's lowest point stays this far above the nominal table ...
    pub min_height_above_table_m: f64,
    /// ... plus the table height's uncertainty.
    pub table_uncertainty_m: f64,
}

impl Default for PoseOptions {
    fn default() -> Self {
        Self {
            count: 15,
            distances_m: [0.30, 0.36, 0.42],
            tilts_rad: [0.0, 12f64.to_radians(), 22f64.to_radians()],
            rolls_rad: [-25f64.to_radians(), 0.0, 25f64.to_radians()],
            aim_offsets: [0.0, 0.35],
            border_margin_px: 40.0,
            min_height_above_table_m: 0.10,
            table_uncertainty_m: 0.005,
        }
    }
}

/// One planned view.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationPose {
    /// Joints in the task configuration.
    pub q_rad: JointVector,
    /// The flange pose (base frame).
    #[serde(skip)]
    pub t_base_flange: Isometry3<f64>,
    /// Tilt of the optical axis from the table normal and turn about it (°).
    pub tilt_deg: f64,
    pub roll_deg: f64,
    /// Camera-to-aim distance (m) and the tool's lowest height above the nominal table (m).
    pub distance_m: f64,
    pub tool_height_m: f64,
    /// Where the board's centre is predicted in the image (px, nominal camera).
    pub board_centre_px: [f64; 2],
}

/// Where the config says the board is (base frame).
pub fn nominal_board(cfg: &Config, board: &Board) -> Isometry3<f64> {
    cfg.cell.table.t_base_table.isometry() * board.t_table_board()
}

/// The board's corners as the nominal camera would see them from `t_base_flange`.
pub fn predict_corners(
    cfg: &Config,
    board: &Board,
    t_base_flange: &Isometry3<f64>,
) -> Option<Vec<[f64; 2]>> {
    let k = cfg.camera.intrinsics();
    let t_cam_board = (t_base_flange * cfg.camera.t_flange_camera.isometry()).inverse()
        * nominal_board(cfg, board);
    board
        .object_points()
        .iter()
        .map(|p| k.project(&(t_cam_board * p)))
        .collect()
}

/// `detected` in the order of `predicted`: OpenCV reports a board's corners row by row but may
/// start at any of its four corners and run either way (it does not tell a board from its
/// half-turn or its mirror image), which would turn or flip the board's frame between views.
/// The ordering nearest the prediction wins; `None` when even it is farther than `max_px` on
/// average or the counts differ.
pub fn orient_corners(
    detected: Vec<[f64; 2]>,
    predicted: &[[f64; 2]],
    inner_corners: [u32; 2],
    max_px: f64,
) -> Option<Vec<[f64; 2]>> {
    let (nx, ny) = (inner_corners[0] as usize, inner_corners[1] as usize);
    if detected.len() != nx * ny || predicted.len() != nx * ny {
        return None;
    }
    let mut best: Option<(f64, Vec<[f64; 2]>)> = None;
    for (flip_x, flip_y) in [(false, false), (true, false), (false, true), (true, true)] {
        let ordered: Vec<[f64; 2]> = (0..ny)
            .flat_map(|j| (0..nx).map(move |i| (i, j)))
            .map(|(i, j)| {
                let i = if flip_x { nx - 1 - i } else { i };
                let j = if flip_y { ny - 1 - j } else { j };
                detected[j * nx + i]
            })
            .collect();
        let mean = ordered
            .iter()
            .zip(predicted)
            .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt())
            .sum::<f64>()
            / (nx * ny) as f64;
        if best.as_ref().is_none_or(|b| mean < b.0) {
            best = Some((mean, ordered));
        }
    }
    best.filter(|b| b.0 <= max_px).map(|b| b.1)
}

/// The camera rotation that looks along `axis` with the image x as near `x_hint` as possible.
fn look_rotation(axis: &Vector3<f64>, x_hint: &Vector3<f64>) -> UnitQuaternion<f64> {
    let z = axis.normalize();
    let mut x = x_hint - z * z.dot(x_hint);
    if x.norm() < 1e-6 {
        x = z.cross(&Vector3::y());
    }
    let x = x.normalize();
    let y = z.cross(&x);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(
        &[x, y, z],
    )))
}

/// The views, diverse and feasible, the straight-down one over the board first.
pub fn plan_poses(cfg: &Config, board: &Board, opts: &PoseOptions) -> Vec<CalibrationPose> {
    let planner = crate::motion::setup::planner(cfg, None);
    let arm = cfg.arm();
    let t_flange_cam = cfg.camera.t_flange_camera.isometry();
    let cam_flange = t_flange_cam.inverse();
    let t_base_board = nominal_board(cfg, board);
    let table = cfg.cell.table.t_base_table.isometry();
    let start_cam = arm.fk_flange(&cfg.cell.start_q_rad) * t_flange_cam;
    let x_start = start_cam.rotation * Vector3::x();
    let half = board.centre().coords;
    let k = cfg.camera.intrinsics();
    let (w, h) = (f64::from(k.width), f64::from(k.height));
    let tool_tips = tool_points(cfg);

    let mut candidates: Vec<(CalibrationPose, [f64; 6])> = Vec::new();
    let aims: Vec<[f64; 2]> = {
        let o = opts.aim_offsets[1];
        let mut v = vec![[0.0, 0.0]];
        if o > 0.0 {
            v.extend([[o, o], [-o, o], [o, -o], [-o, -o]]);
        }
        v
    };
    for &d in &opts.distances_m {
        for (ti, &tilt) in opts.tilts_rad.iter().enumerate() {
            let azimuths: Vec<f64> = if tilt.abs() < 1e-9 {
                vec![0.0]
            } else {
                (0..8)
                    .map(|i| i as f64 * std::f64::consts::FRAC_PI_4 + 0.2 * ti as f64)
                    .collect()
            };
            for &az in &azimuths {
                for &roll in &opts.rolls_rad {
                    for a in &aims {
                        let aim_board =
                            Point3::from(half + Vector3::new(a[0] * half.x, a[1] * half.y, 0.0));
                        let aim = t_base_board * aim_board;
                        let dir = table.rotation
                            * (UnitQuaternion::from_euler_angles(0.0, 0.0, az)
                                * (UnitQuaternion::from_euler_angles(0.0, tilt, 0.0)
                                    * Vector3::z()));
                        let eye = aim.coords + dir * d;
                        let look = look_rotation(&(aim.coords - eye), &x_start);
                        let rot = look * UnitQuaternion::from_euler_angles(0.0, 0.0, roll);
                        let cam = Isometry3::from_parts(Translation3::from(eye), rot);
                        let flange = cam * cam_flange;
                        let Some(c) = feasible(
                            cfg, board, &planner, &flange, &tool_tips, &table, opts, w, h,
                        ) else {
                            continue;
                        };
                        let centre = {
                            let p = (cam.inverse() * t_base_board) * Point3::from(half);
                            k.project(&p).unwrap_or([w / 2.0, h / 2.0])
                        };
                        let tilt_vec = Vector3::new(az.cos(), az.sin(), 0.0) * tilt;
                        let pose = CalibrationPose {
                            q_rad: c.0,
                            t_base_flange: flange,
                            tilt_deg: tilt.to_degrees(),
                            roll_deg: roll.to_degrees(),
                            distance_m: d,
                            tool_height_m: c.1,
                            board_centre_px: centre,
                        };
                        let feat = [
                            tilt_vec.x / 0.4,
                            tilt_vec.y / 0.4,
                            roll / 0.45,
                            (centre[0] / w - 0.5) * 2.0,
                            (centre[1] / h - 0.5) * 2.0,
                            (d - 0.36) / 0.12,
                        ];
                        candidates.push((pose, feat));
                    }
                }
            }
        }
    }
    farthest_point_selection(candidates, opts.count)
}

/// Points of the tool (jaw tips and the flange) in flange coordinates, for the height check.
fn tool_points(cfg: &Config) -> Vec<Point3<f64>> {
    let tcp = cfg.cell.t_flange_tool.isometry();
    let half = 0.5 * cfg.gripper.opening_max_m + cfg.gripper.finger_thickness_m;
    [-half, half]
        .iter()
        .flat_map(|&s| {
            [
                tcp * Point3::new(s, 0.0, 0.0),
                tcp * Point3::new(0.0, s, 0.0),
            ]
        })
        .chain(std::iter::once(Point3::origin()))
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn feasible(
    cfg: &Config,
    board: &Board,
    planner: &crate::motion::plan::Planner,
    flange: &Isometry3<f64>,
    tool_tips: &[Point3<f64>],
    table: &Isometry3<f64>,
    opts: &PoseOptions,
    w: f64,
    h: f64,
) -> Option<(JointVector, f64)> {
    let m = opts.border_margin_px;
    let corners = predict_corners(cfg, board, flange)?;
    if !corners
        .iter()
        .all(|c| c[0] >= m && c[0] <= w - m && c[1] >= m && c[1] <= h - m)
    {
        return None;
    }
    let lowest = tool_tips
        .iter()
        .map(|p| (table.inverse() * (flange * p)).z)
        .fold(f64::INFINITY, f64::min);
    if lowest < opts.min_height_above_table_m + opts.table_uncertainty_m {
        return None;
    }
    let tool = flange * cfg.cell.t_flange_tool.isometry();
    let fam = planner.ik.family(&tool, planner.gc).ok()?;
    let (psi, _) = fam.best()?;
    Some((fam.joints(psi), lowest))
}

/// Greedy farthest-point choice in feature space, starting from the candidate nearest the
/// straight-down view of the board centre.
fn farthest_point_selection(
    candidates: Vec<(CalibrationPose, [f64; 6])>,
    count: usize,
) -> Vec<CalibrationPose> {
    if candidates.is_empty() {
        return Vec::new();
    }
    let dist2 =
        |a: &[f64; 6], b: &[f64; 6]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>();
    let origin = [0.0; 6];
    let first = candidates
        .iter()
        .enumerate()
        .min_by(|a, b| dist2(&a.1.1, &origin).total_cmp(&dist2(&b.1.1, &origin)))
        .map_or(0, |(i, _)| i);
    let mut chosen = vec![first];
    let mut nearest: Vec<f64> = candidates
        .iter()
        .map(|c| dist2(&c.1, &candidates[first].1))
        .collect();
    while chosen.len() < count.min(candidates.len()) {
        let next = nearest
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(i, _)| i);
        if nearest[next] <= 0.0 {
            break;
        }
        chosen.push(next);
        for (i, c) in candidates.iter().enumerate() {
            nearest[i] = nearest[i].min(dist2(&c.1, &candidates[next].1));
        }
    }
    let mut out: Vec<CalibrationPose> = chosen
        .into_iter()
        .map(|i| candidates[i].0.clone())
        .collect();
    // visit them in an order that keeps the moves short: nearest neighbour in joint space
    let mut ordered = vec![out.remove(0)];
    while !out.is_empty() {
        let last = ordered.last().expect("non-empty").q_rad;
        let (i, _) = out
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let d: f64 = p.q_rad.iter().zip(&last).map(|(a, b)| (a - b).abs()).sum();
                (i, d)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("non-empty");
        ordered.push(out.remove(i));
    }
    ordered
}
