//! The tray's position and turn from one frame taken from straight above it (issue 16 §2), once
//! its floor's height is known from a touch. Free of services.
//!
//! The floor's edges are found where they cross scan lines laid across each side of the tray
//! as the config places it, in the floor's plane: every scan line is sampled in the image through
//! the calibrated camera (distortion included), so an edge is located in metres on the floor
//! directly, with sub-millimetre interpolation, and no image needs undistorting. A line fitted
//! per side, its four corners, and the rigid fit of the tray's known rectangle to them give the
//! tray frame. The floor must contrast with what it stands on (brighter or darker); a camera above
//! the floor sees none of the slab's sides, and a shadow beside it is farther out than the edge,
//! which is the first crossing coming from inside.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use rt_config::Config;
use serde::Serialize;
use shared_types::camera::Intrinsics;
use shared_types::kinematics::JointVector;

use crate::app::task::Task;

/// A grey frame (8 bit, row stride in bytes).
#[derive(Debug, Clone, Copy)]
pub struct GreyImage<'a> {
    pub data: &'a [u8],
    pub width: u32,
    pub height: u32,
    pub stride: usize,
}

impl GreyImage<'_> {
    /// Bilinear grey level at pixel coordinates (OpenCV convention: pixel centres at integers);
    /// `None` outside the image.
    pub fn at(&self, u: f64, v: f64) -> Option<f64> {
        if !(u >= 0.0
            && v >= 0.0
            && u <= f64::from(self.width) - 1.0
            && v <= f64::from(self.height) - 1.0)
        {
            return None;
        }
        let (x0, y0) = (u.floor() as usize, v.floor() as usize);
        let (x1, y1) = (
            (x0 + 1).min(self.width as usize - 1),
            (y0 + 1).min(self.height as usize - 1),
        );
        let (fx, fy) = (u - x0 as f64, v - y0 as f64);
        let p = |x: usize, y: usize| f64::from(self.data[y * self.stride + x]);
        let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
        let bottom = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
        Some(top * (1.0 - fy) + bottom * fy)
    }
}

/// What the frame showed of the tray.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrayFound {
    /// The tray frame (minimum corner of the floor, x along the long side), base frame.
    #[serde(skip)]
    pub t_base_tray: Isometry3<f64>,
    /// Its floor's corners as found (the sides' lines intersected), base frame, m: the minimum
    /// corner first, counter-clockwise from above.
    pub corners_m: [[f64; 3]; 4],
    /// The same in the image, px.
    pub corners_px: [[f64; 2]; 4],
    /// Side lengths measured (x, y: the mean of opposite sides), m.
    pub measured_size_m: [f64; 2],
    /// RMS distance of the found corners from the fitted rectangle, mm.
    pub corner_rms_mm: f64,
    /// Per side: edge points used and their RMS distance from the side's line, mm.
    pub edge_points: [usize; 4],
    pub edge_rms_mm: [f64; 4],
    /// Grey levels of the floor less its surroundings.
    pub contrast: f64,
    /// Every edge point in the image (for the picture), px.
    #[serde(skip)]
    pub edge_px: Vec<[f64; 2]>,
}

/// Why the frame gave no tray.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrayError {
    #[error("the tray as the config places it is not wholly in the frame")]
    NotInView,
    #[error(
        "the floor differs from its surroundings by {0:.0} grey levels only (at least 15 needed): \
         is the tray empty, lit, and where [cell.tray] says within the search distance?"
    )]
    NoContrast(f64),
    #[error("side {side} of the tray: only {found} edge point(s) found (at least 10 needed)")]
    SideNotFound { side: usize, found: usize },
    #[error(
        "the tray found measures {0:.1} × {1:.1} mm, [cell.tray] size_m says {2:.1} × {3:.1} mm"
    )]
    SizeMismatch(f64, f64, f64, f64),
}

/// How the edges are searched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraySearch {
    /// How far each edge may lie from where the config says, m.
    pub search_m: f64,
    /// Scan lines per side.
    pub lines_per_side: usize,
    /// Step along a scan line, m.
    pub step_m: f64,
    /// The measured size may differ from `[cell.tray] size_m` by this much, m.
    pub size_tolerance_m: f64,
}

impl Default for TraySearch {
    fn default() -> Self {
        Self {
            search_m: 0.025,
            lines_per_side: 48,
            step_m: 0.0002,
            size_tolerance_m: 0.006,
        }
    }
}

/// One side of the tray's rectangle (plane coordinates).
#[derive(Debug, Clone, Copy)]
struct Side {
    /// Its first corner (counter-clockwise from above).
    start: Vector2<f64>,
    /// Unit direction along it, and its outward normal.
    dir: Vector2<f64>,
    normal: Vector2<f64>,
    len: f64,
}

/// The sides of a `sx × sy` rectangle at the origin, counter-clockwise from the side y = 0.
fn sides(size: [f64; 2]) -> [Side; 4] {
    let [sx, sy] = size;
    let side = |start: Vector2<f64>, dir: Vector2<f64>, normal: Vector2<f64>, len: f64| Side {
        start,
        dir,
        normal,
        len,
    };
    [
        side(Vector2::new(0.0, 0.0), Vector2::x(), -Vector2::y(), sx),
        side(Vector2::new(sx, 0.0), Vector2::y(), Vector2::x(), sy),
        side(Vector2::new(sx, sy), -Vector2::x(), Vector2::y(), sx),
        side(Vector2::new(0.0, sy), -Vector2::y(), -Vector2::x(), sy),
    ]
}

/// Finds the tray in `img`, taken by a camera at `t_base_camera` with intrinsics `k`, where the
/// config says it is: `nominal` is the tray frame with its origin at the floor's height as
/// touched, `size_m` its floor.
pub fn find_tray(
    img: &GreyImage<'_>,
    k: &Intrinsics,
    t_base_camera: &Isometry3<f64>,
    nominal: &Isometry3<f64>,
    size_m: [f64; 2],
    search: &TraySearch,
) -> Result<TrayFound, TrayError> {
    let t_cam_plane = t_base_camera.inverse() * nominal;
    let pixel = |p: Vector2<f64>| k.project(&(t_cam_plane * Point3::new(p.x, p.y, 0.0)));
    let grey = |p: Vector2<f64>| pixel(p).and_then(|[u, v]| img.at(u, v));
    let s = search.search_m;
    // the whole search region in view
    for side in sides(size_m) {
        let (c, n) = (side.start, side.normal);
        let corner = c + n * (s + 0.006);
        let diag =
            c + (c - Vector2::new(0.5 * size_m[0], 0.5 * size_m[1])).normalize() * (s + 0.006);
        for p in [corner, diag] {
            if grey(p).is_none() {
                return Err(TrayError::NotInView);
            }
        }
    }
    // the floor's level and its surroundings'
    let mut inside = Vec::new();
    let mut outside = Vec::new();
    let (ix, iy) = (size_m[0] - 2.0 * (s + 0.01), size_m[1] - 2.0 * (s + 0.01));
    for i in 0..12 {
        for j in 0..12 {
            if ix > 0.0 && iy > 0.0 {
                let p = Vector2::new(
                    s + 0.01 + ix * (i as f64 + 0.5) / 12.0,
                    s + 0.01 + iy * (j as f64 + 0.5) / 12.0,
                );
                inside.extend(grey(p));
            }
        }
    }
    for side in sides(size_m) {
        for i in 0..24 {
            let p = side.start
                + side.dir * (side.len * (i as f64 + 0.5) / 24.0)
                + side.normal * (s + 0.012);
            outside.extend(grey(p));
        }
    }
    if inside.is_empty() || outside.is_empty() {
        return Err(TrayError::NotInView);
    }
    let contrast = median(&mut inside) - median(&mut outside);
    if contrast.abs() < 15.0 {
        return Err(TrayError::NoContrast(contrast.abs()));
    }
    let polarity = contrast.signum();

    // edge points per side, in plane coordinates
    let steps = ((2.0 * s + 0.01) / search.step_m).ceil() as usize;
    let ends = (0.003 / search.step_m).ceil() as usize;
    let mut lines = Vec::new();
    let mut edge_points = [0usize; 4];
    let mut edge_rms_mm = [0.0; 4];
    let mut edge_px = Vec::new();
    for (
        side,
        Side {
            start: c,
            dir,
            normal: n,
            len,
        },
    ) in sides(size_m).into_iter().enumerate()
    {
        let mut pts = Vec::new();
        for i in 0..search.lines_per_side {
            let t = len * (0.1 + 0.8 * (i as f64 + 0.5) / search.lines_per_side as f64);
            let foot = c + dir * t;
            let start = -(s + 0.005);
            let profile: Option<Vec<f64>> = (0..=steps)
                .map(|j| grey(foot + n * (start + j as f64 * search.step_m)).map(|g| polarity * g))
                .collect();
            let Some(profile) = profile else { continue };
            let mut head: Vec<f64> = profile[..ends].to_vec();
            let mut tail: Vec<f64> = profile[profile.len() - ends..].to_vec();
            let (hi, lo) = (median(&mut head), median(&mut tail));
            if hi - lo < 0.5 * contrast.abs() {
                continue;
            }
            // first the crossing of the level halfway between the floor and the far
            // surroundings, then of the level halfway between what lies just inside and just
            // outside that crossing (a shadow along the edge is darker than the far table)
            let Some(first) = crossing(&profile, 0.5 * (hi + lo), 0, profile.len()) else {
                continue;
            };
            let near = |from: f64, to: f64| -> Option<f64> {
                let a = (first + from / search.step_m).round();
                let b = (first + to / search.step_m).round();
                if a < 0.0 || b as usize >= profile.len() {
                    return None;
                }
                let mut v = profile[a as usize..=b as usize].to_vec();
                Some(median(&mut v))
            };
            let (Some(inner), Some(outer)) = (near(-0.0024, -0.0012), near(0.0012, 0.0024)) else {
                continue;
            };
            let window = (0.0015 / search.step_m).ceil();
            let from = (first - window).max(0.0) as usize;
            let to = ((first + window) as usize + 1).min(profile.len());
            let Some(j) = crossing(&profile, 0.5 * (inner + outer), from, to) else {
                continue;
            };
            let d = start + j * search.step_m;
            pts.push(foot + n * d);
        }
        let Some((line, used, rms)) = fit_line(&pts) else {
            return Err(TrayError::SideNotFound {
                side,
                found: pts.len(),
            });
        };
        edge_points[side] = used;
        edge_rms_mm[side] = rms * 1e3;
        edge_px.extend(pts.iter().filter_map(|p| pixel(*p)));
        lines.push(line);
    }
    // corner i: side i−1 meets side i
    let mut corners = [Vector2::zeros(); 4];
    for (i, corner) in corners.iter_mut().enumerate() {
        let a = &lines[(i + 3) % 4];
        let b = &lines[i];
        *corner = intersect(a, b).ok_or(TrayError::SideNotFound { side: i, found: 0 })?;
    }
    let measured = [
        0.5 * ((corners[1] - corners[0]).norm() + (corners[2] - corners[3]).norm()),
        0.5 * ((corners[3] - corners[0]).norm() + (corners[2] - corners[1]).norm()),
    ];
    if (0..2).any(|i| (measured[i] - size_m[i]).abs() > search.size_tolerance_m) {
        return Err(TrayError::SizeMismatch(
            measured[0] * 1e3,
            measured[1] * 1e3,
            size_m[0] * 1e3,
            size_m[1] * 1e3,
        ));
    }
    // the known rectangle fitted to the corners (rotation and translation only)
    let model = [
        Vector2::new(0.0, 0.0),
        Vector2::new(size_m[0], 0.0),
        Vector2::new(size_m[0], size_m[1]),
        Vector2::new(0.0, size_m[1]),
    ];
    let cm = model.iter().sum::<Vector2<f64>>() / 4.0;
    let cf = corners.iter().sum::<Vector2<f64>>() / 4.0;
    let (mut sin, mut cos) = (0.0, 0.0);
    for (m, f) in model.iter().zip(&corners) {
        let (a, b) = (m - cm, f - cf);
        sin += a.perp(&b);
        cos += a.dot(&b);
    }
    let theta = sin.atan2(cos);
    let rot = nalgebra::Rotation2::new(theta);
    let t = cf - rot * cm;
    let corner_rms = (model
        .iter()
        .zip(&corners)
        .map(|(m, f)| (rot * m + t - f).norm_squared())
        .sum::<f64>()
        / 4.0)
        .sqrt();
    let t_plane_tray = Isometry3::from_parts(
        Translation3::new(t.x, t.y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
    );
    let corners_m = corners.map(|c| (nominal * Point3::new(c.x, c.y, 0.0)).coords.into());
    let corners_px = corners.map(|c| pixel(c).unwrap_or([f64::NAN; 2]));
    Ok(TrayFound {
        t_base_tray: nominal * t_plane_tray,
        corners_m,
        corners_px,
        measured_size_m: measured,
        corner_rms_mm: corner_rms * 1e3,
        edge_points,
        edge_rms_mm,
        contrast,
        edge_px,
    })
}

/// A line through `point` along the unit `dir`.
#[derive(Debug, Clone, Copy)]
struct Line {
    point: Vector2<f64>,
    dir: Vector2<f64>,
}

/// The total-least-squares line through the points, refitted once without the points farther
/// than three times the median distance (at least 0.3 mm): the line, the points it kept and
/// their RMS distance.
fn fit_line(pts: &[Vector2<f64>]) -> Option<(Line, usize, f64)> {
    let fit = |p: &[Vector2<f64>]| -> Option<Line> {
        if p.len() < 10 {
            return None;
        }
        let c = p.iter().sum::<Vector2<f64>>() / p.len() as f64;
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for q in p {
            let d = q - c;
            sxx += d.x * d.x;
            sxy += d.x * d.y;
            syy += d.y * d.y;
        }
        let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        Some(Line {
            point: c,
            dir: Vector2::new(angle.cos(), angle.sin()),
        })
    };
    let dist = |l: &Line, q: &Vector2<f64>| l.dir.perp(&(q - l.point)).abs();
    let first = fit(pts)?;
    let mut d: Vec<f64> = pts.iter().map(|q| dist(&first, q)).collect();
    let cut = (3.0 * median(&mut d)).max(3e-4);
    let kept: Vec<Vector2<f64>> = pts
        .iter()
        .copied()
        .filter(|q| dist(&first, q) <= cut)
        .collect();
    let line = fit(&kept)?;
    let rms = (kept.iter().map(|q| dist(&line, q).powi(2)).sum::<f64>() / kept.len() as f64).sqrt();
    Some((line, kept.len(), rms))
}

fn intersect(a: &Line, b: &Line) -> Option<Vector2<f64>> {
    let den = a.dir.perp(&b.dir);
    if den.abs() < 1e-9 {
        return None;
    }
    let s = (b.point - a.point).perp(&b.dir) / den;
    Some(a.point + a.dir * s)
}

/// The first fractional index in `from..to` where `profile` falls through `level`.
fn crossing(profile: &[f64], level: f64, from: usize, to: usize) -> Option<f64> {
    (from.max(1)..to).find_map(|j| {
        (profile[j] < level && profile[j - 1] >= level)
            .then(|| j as f64 - 1.0 + (profile[j - 1] - level) / (profile[j - 1] - profile[j]))
    })
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Where the camera looks at the tray from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrayView {
    /// Joints in the task configuration.
    pub q_rad: JointVector,
    /// The tool pose (base frame).
    #[serde(skip)]
    pub tool: Isometry3<f64>,
    /// Camera height above the floor, m, and its image x's turn from the tray's x, °.
    pub height_m: f64,
    pub turn_deg: f64,
}

/// A camera pose straight above the tray's centre as the config places it (at the touched
/// floor height `floor_z`) that the arm reaches and from which the floor and the search band
/// around it lie in the image with 20 px to spare: the first of 0.40, 0.45, 0.36, 0.50 m above
/// the floor, the image's x along the tray's x (or turned by a half or a quarter turn).
pub fn plan_tray_view(
    cfg: &Config,
    task: &Task,
    floor_z: f64,
    search: &TraySearch,
) -> Option<TrayView> {
    let nominal = floor_at(cfg, floor_z);
    let [sx, sy] = cfg.cell.tray.size_m;
    let centre = nominal * Point3::new(0.5 * sx, 0.5 * sy, 0.0);
    let k = cfg.camera.intrinsics();
    let cam_flange = cfg.camera.t_flange_camera.isometry().inverse();
    let flange_tool = cfg.cell.t_flange_tool.isometry();
    let x_tray = nominal.rotation * Vector3::x();
    let margin = 20.0;
    for h in [0.40, 0.45, 0.36, 0.50] {
        for turn in [0.0, 180.0, 90.0, -90.0f64] {
            let x = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn.to_radians()) * x_tray;
            let z = -Vector3::z();
            let y = z.cross(&x);
            let rot =
                UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(
                    nalgebra::Matrix3::from_columns(&[x, y, z]),
                ));
            let cam =
                Isometry3::from_parts(Translation3::from(centre.coords + Vector3::z() * h), rot);
            let t_cam_plane = cam.inverse() * nominal;
            let s = search.search_m + 0.006;
            let in_view = [[-s, -s], [sx + s, -s], [sx + s, sy + s], [-s, sy + s]]
                .iter()
                .all(|[a, b]| {
                    k.project(&(t_cam_plane * Point3::new(*a, *b, 0.0)))
                        .is_some_and(|[u, v]| {
                            u >= margin
                                && v >= margin
                                && u <= f64::from(k.width) - margin
                                && v <= f64::from(k.height) - margin
                        })
                });
            if !in_view {
                continue;
            }
            let tool = cam * cam_flange * flange_tool;
            let Some(q) = task
                .planner
                .ik
                .family(&tool, task.planner.gc)
                .ok()
                .and_then(|f| f.best().map(|(psi, _)| f.joints(psi)))
            else {
                continue;
            };
            return Some(TrayView {
                q_rad: q,
                tool,
                height_m: h,
                turn_deg: turn,
            });
        }
    }
    None
}

/// The config's tray frame with its floor at height `floor_z` (base z).
pub fn floor_at(cfg: &Config, floor_z: f64) -> Isometry3<f64> {
    let mut t = cfg.cell.tray.t_base_tray.isometry();
    t.translation.z = floor_z;
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tray floor (grey 225) on a table (150, with a texture) seen by a pinhole camera straight
    /// above, 4 × 4 supersampled, with a dark shadow band 3 mm wide beside two of its sides.
    fn synthetic(
        truth: &Isometry3<f64>,
        size: [f64; 2],
        cam: &Isometry3<f64>,
        k: &Intrinsics,
    ) -> Vec<u8> {
        let (w, h) = (k.width as usize, k.height as usize);
        let mut img = vec![0u8; w * h];
        let tray_from_base = truth.inverse();
        for v in 0..h {
            for u in 0..w {
                let mut acc = 0.0;
                for sv in 0..4 {
                    for su in 0..4 {
                        let x = (u as f64 - 0.375 + su as f64 * 0.25 - k.cx) / k.fx;
                        let y = (v as f64 - 0.375 + sv as f64 * 0.25 - k.cy) / k.fy;
                        let d = cam.rotation * Vector3::new(x, y, 1.0);
                        let o = cam.translation.vector;
                        let t = (truth.translation.z - o.z) / d.z;
                        let p = tray_from_base * Point3::from(o + d * t);
                        let on = p.x >= 0.0 && p.y >= 0.0 && p.x <= size[0] && p.y <= size[1];
                        let shadow = !on
                            && ((p.x < 0.0 && p.x > -0.003 && p.y > 0.0 && p.y < size[1])
                                || (p.y < 0.0 && p.y > -0.003 && p.x > 0.0 && p.x < size[0]));
                        acc += if on {
                            225.0
                        } else if shadow {
                            45.0
                        } else {
                            150.0 + 8.0 * (p.x * 900.0).sin()
                        };
                    }
                }
                img[v * w + u] = (acc / 16.0).round() as u8;
            }
        }
        img
    }

    #[test]
    fn the_tray_is_found_within_a_fraction_of_a_millimetre_though_the_config_is_off() {
        let k = Intrinsics {
            width: 640,
            height: 480,
            fx: 530.0,
            fy: 530.0,
            cx: 320.0,
            cy: 240.0,
            dist: [0.0; 5],
        };
        let size = [0.30, 0.188];
        let nominal = Isometry3::from_parts(
            Translation3::new(0.30, -0.45, 0.005),
            UnitQuaternion::identity(),
        );
        let truth = Isometry3::from_parts(
            Translation3::new(0.308, -0.457, 0.005),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.6f64.to_radians()),
        );
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let cam = Isometry3::from_parts(Translation3::new(0.452, -0.353, 0.405), down);
        let img = synthetic(&truth, size, &cam, &k);
        let grey = GreyImage {
            data: &img,
            width: 640,
            height: 480,
            stride: 640,
        };
        let found = find_tray(&grey, &k, &cam, &nominal, size, &TraySearch::default()).unwrap();
        for (i, c) in found.corners_m.iter().enumerate() {
            let m = [
                [0.0, 0.0],
                [size[0], 0.0],
                [size[0], size[1]],
                [0.0, size[1]],
            ][i];
            let t = truth * Point3::new(m[0], m[1], 0.0);
            let e = (Point3::from(*c) - t).norm();
            assert!(e < 3e-4, "corner {i} off by {:.3} mm", e * 1e3);
        }
        let d = truth.inverse() * found.t_base_tray;
        assert!(d.translation.vector.norm() < 3e-4, "{d}");
        assert!(d.rotation.angle() < 0.05f64.to_radians());
        assert!(found.contrast > 50.0);
        assert!(
            found.edge_points.iter().all(|&n| n >= 40),
            "{:?}",
            found.edge_points
        );
        // a tray of another size is refused, and so is a frame with no tray in it
        assert!(matches!(
            find_tray(
                &grey,
                &k,
                &cam,
                &nominal,
                [0.32, 0.188],
                &TraySearch::default()
            ),
            Err(TrayError::SizeMismatch(..))
        ));
        let blank = vec![150u8; 640 * 480];
        let blank = GreyImage {
            data: &blank,
            ..grey
        };
        assert!(matches!(
            find_tray(&blank, &k, &cam, &nominal, size, &TraySearch::default()),
            Err(TrayError::NoContrast(_))
        ));
    }

    #[test]
    fn the_shipped_cell_has_a_view_of_its_tray() {
        let cfg = Config::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/tidyarm.toml"
        ))
        .unwrap();
        let task = Task::from_config(&cfg).unwrap();
        let view = plan_tray_view(&cfg, &task, 0.005, &TraySearch::default()).expect("a view");
        assert!(view.height_m >= 0.36);
        // the tool stays well above the floor
        assert!(view.tool.translation.z > 0.1, "{}", view.tool.translation.z);
    }
}
