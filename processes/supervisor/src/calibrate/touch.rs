//! Registration by touch (issue 16 §2): guarded touches of the TCP on the table and on the tray
//! floor, and what they measure. Free of services: where to touch, the surface height one touch
//! found, and the plane through several.
//!
//! A touch stops when the force guard trips, some way into the surface (the contact's
//! compliance: 0.75 mm at 15 N on the simulated table, more on a real one, and the KRC's force
//! estimate has an offset). So the surface is not where the arm stopped: it is where the force,
//! measured against its value before the contact, extrapolates to zero along the descent
//! ([`contact_height`]), which needs no model of the contact's stiffness.

use nalgebra::{Isometry3, Matrix3, Point3, UnitQuaternion, Vector3};
use rt_config::Config;
use serde::Serialize;

use crate::app::task::Task;

/// One robot state of a guarded descent: the TCP's height (base z) and the external force along
/// the base z axis (on the robot).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TouchSample {
    pub tcp_z_m: f64,
    pub force_z_n: f64,
}

/// What one touch found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ContactFit {
    /// Surface height where the force extrapolates to zero (base z), m.
    pub surface_z_m: f64,
    /// Where the arm stopped (the last sample), m.
    pub stopped_z_m: f64,
    /// The contact's stiffness the fit found, N/m.
    pub stiffness_n_per_m: f64,
    /// The force before the contact (the estimate's offset), N.
    pub baseline_n: f64,
    /// Samples in the fit and the fit's RMS residual, N.
    pub samples: usize,
    pub rms_n: f64,
}

/// Why a touch gave no height.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ContactError {
    #[error("only {0} state(s) of the descent were received")]
    TooFewStates(usize),
    #[error("the force never rose {0:.1} N above its value before the contact")]
    NoRise(f64),
    #[error("only {0} state(s) lie on the rising force (at least 4 needed): descend slower")]
    TooFewLoaded(usize),
    #[error("the force does not grow as the TCP goes down (stiffness {0:.0} N/m)")]
    NotStiffening(f64),
}

/// States before the contact that make the force's baseline.
const BASELINE_STATES: usize = 10;

/// The surface height of one guarded descent from its states (oldest first), up to and including
/// the guard's trip. `threshold_n` is the guard's threshold: the fit uses the states whose force
/// rose between 20 % and 95 % of it above the baseline (the median of the first states, taken
/// before the contact), and extrapolates the straight line force(z) to the baseline.
pub fn contact_height(
    samples: &[TouchSample],
    threshold_n: f64,
) -> Result<ContactFit, ContactError> {
    if samples.len() < BASELINE_STATES + 4 {
        return Err(ContactError::TooFewStates(samples.len()));
    }
    let mut first: Vec<f64> = samples[..BASELINE_STATES]
        .iter()
        .map(|s| s.force_z_n)
        .collect();
    first.sort_by(f64::total_cmp);
    let baseline = first[BASELINE_STATES / 2];
    // the force on the robot points up (out of the surface); a KRC reporting the other sign
    // is read by the sign of its largest deviation
    let peak = samples
        .iter()
        .map(|s| s.force_z_n - baseline)
        .max_by(|a, b| a.abs().total_cmp(&b.abs()))
        .unwrap_or(0.0);
    let sign = if peak < 0.0 { -1.0 } else { 1.0 };
    let rise = |s: &TouchSample| sign * (s.force_z_n - baseline);
    if peak.abs() < 0.2 * threshold_n {
        return Err(ContactError::NoRise(0.2 * threshold_n));
    }
    // the rising part: up to the first state past 95 % (the guard trips there; what follows is
    // the stop's deceleration into the surface)
    let end = samples
        .iter()
        .position(|s| rise(s) >= 0.95 * threshold_n)
        .unwrap_or(samples.len());
    let loaded: Vec<&TouchSample> = samples[..end]
        .iter()
        .filter(|s| rise(s) >= 0.2 * threshold_n)
        .collect();
    if loaded.len() < 4 {
        return Err(ContactError::TooFewLoaded(loaded.len()));
    }
    // least squares rise = a + b·z
    let n = loaded.len() as f64;
    let mz = loaded.iter().map(|s| s.tcp_z_m).sum::<f64>() / n;
    let mf = loaded.iter().map(|s| rise(s)).sum::<f64>() / n;
    let (mut szz, mut szf) = (0.0, 0.0);
    for s in &loaded {
        szz += (s.tcp_z_m - mz).powi(2);
        szf += (s.tcp_z_m - mz) * (rise(s) - mf);
    }
    let b = if szz > 0.0 { szf / szz } else { 0.0 };
    if b >= 0.0 || !b.is_finite() {
        return Err(ContactError::NotStiffening(-b));
    }
    let a = mf - b * mz;
    let rms = (loaded
        .iter()
        .map(|s| (rise(s) - (a + b * s.tcp_z_m)).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    Ok(ContactFit {
        surface_z_m: -a / b,
        stopped_z_m: samples.last().map_or(f64::NAN, |s| s.tcp_z_m),
        stiffness_n_per_m: -b,
        baseline_n: baseline,
        samples: loaded.len(),
        rms_n: rms,
    })
}

/// A plane z = a·x + b·y + c fitted through touched points (base frame), with each point's
/// distance from it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlaneFit {
    /// Unit normal, z up.
    pub normal: [f64; 3],
    /// The points' centroid (on the plane).
    pub centroid_m: [f64; 3],
    /// Signed distance of each point from the plane, m.
    pub residuals_m: Vec<f64>,
}

impl PlaneFit {
    /// Height of the plane above base point (x, y).
    pub fn z_at(&self, x: f64, y: f64) -> f64 {
        let [nx, ny, nz] = self.normal;
        let [cx, cy, cz] = self.centroid_m;
        cz - (nx * (x - cx) + ny * (y - cy)) / nz
    }

    /// Tilt of the plane from the base xy-plane, rad.
    pub fn tilt_rad(&self) -> f64 {
        self.normal[2].clamp(-1.0, 1.0).acos()
    }

    /// The largest |residual|, m.
    pub fn max_residual_m(&self) -> f64 {
        self.residuals_m.iter().fold(0.0, |m, r| m.max(r.abs()))
    }
}

/// The least-squares plane z = a·x + b·y + c through at least three points not on one line.
pub fn fit_plane(points: &[Point3<f64>]) -> Option<PlaneFit> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let c = points.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut m = Matrix3::zeros();
    let mut r = Vector3::zeros();
    for p in points {
        let d = p.coords - c;
        let row = Vector3::new(d.x, d.y, 1.0);
        m += row * row.transpose();
        r += row * d.z;
    }
    let abc = m.try_inverse()? * r;
    if !abc.iter().all(|v| v.is_finite()) {
        return None;
    }
    // a degenerate (collinear) set leaves m near singular: refuse rather than tilt wildly
    let spread = m.fixed_view::<2, 2>(0, 0).determinant() / (n * n);
    if spread < 1e-8 {
        return None;
    }
    let normal = Vector3::new(-abc.x, -abc.y, 1.0).normalize();
    let centroid = c + Vector3::z() * abc.z;
    let residuals_m = points
        .iter()
        .map(|p| (p.coords - centroid).dot(&normal))
        .collect();
    Some(PlaneFit {
        normal: normal.into(),
        centroid_m: centroid.into(),
        residuals_m,
    })
}

/// The table frame with its plane touched: the config's origin (x, y) dropped onto the plane,
/// its z axis the plane's normal, its turn about the normal kept.
pub fn table_from_plane(config_table: &Isometry3<f64>, plane: &PlaneFit) -> Isometry3<f64> {
    let o = config_table.translation.vector;
    let z_cfg = config_table.rotation * Vector3::z();
    let n = Vector3::from(plane.normal);
    let tilt =
        UnitQuaternion::rotation_between(&z_cfg, &n).unwrap_or_else(UnitQuaternion::identity);
    Isometry3::from_parts(
        nalgebra::Translation3::new(o.x, o.y, plane.z_at(o.x, o.y)),
        tilt * config_table.rotation,
    )
}

/// Where a touch goes down (base frame: x, y, and the nominal surface height).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TouchPoint {
    /// What is touched: `table` or `tray floor`.
    pub surface: &'static str,
    pub xyz_m: [f64; 3],
}

/// How the touches are chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TouchOptions {
    /// Table touches (≥ 3).
    pub table_points: usize,
    /// Tray floor touches (≥ 1; two give a residual).
    pub tray_points: usize,
    /// Table touches stay this far inside the table's extent, m.
    pub table_margin_m: f64,
    /// Each descent starts this far above the nominal surface and ends this far below it, m.
    pub search_m: f64,
}

impl Default for TouchOptions {
    fn default() -> Self {
        Self {
            table_points: 4,
            tray_points: 2,
            table_margin_m: 0.05,
            search_m: 0.015,
        }
    }
}

/// The table's touch points: spread as far apart as the arm reaches (a grid over the table's
/// extent less the margin, every point reachable at the descent's ends and at travel height;
/// then the farthest point from the others, in turn), visited in nearest-neighbour order from the
/// start pose.
pub fn table_points(cfg: &Config, task: &Task, opts: &TouchOptions) -> Vec<TouchPoint> {
    let table = cfg.cell.table.t_base_table.isometry();
    let [x0, x1, y0, y1] = cfg.cell.table.extent_m;
    let m = opts.table_margin_m;
    const GRID: usize = 9;
    let mut candidates = Vec::new();
    for i in 0..GRID {
        for j in 0..GRID {
            let x = (x0 + m) + (x1 - x0 - 2.0 * m) * i as f64 / (GRID - 1) as f64;
            let y = (y0 + m) + (y1 - y0 - 2.0 * m) * j as f64 / (GRID - 1) as f64;
            let p = table * Point3::new(x, y, 0.0);
            if reaches_touch(task, &p, opts.search_m) {
                candidates.push(p);
            }
        }
    }
    spread_and_order(candidates, opts.table_points, task)
        .into_iter()
        .map(|p| TouchPoint {
            surface: "table",
            xyz_m: p.coords.into(),
        })
        .collect()
}

/// The tray floor's touch points: along the middle of its long side (the tray's position is
/// not known better than a centimetre before its frame is taken), reachable ones only.
pub fn tray_points(cfg: &Config, task: &Task, opts: &TouchOptions) -> Vec<TouchPoint> {
    let tray = cfg.cell.tray.t_base_tray.isometry();
    let [sx, sy] = cfg.cell.tray.size_m;
    let n = opts.tray_points.max(1);
    (0..n)
        .map(|k| {
            let f = if n == 1 {
                0.5
            } else {
                0.3 + 0.4 * k as f64 / (n - 1) as f64
            };
            tray * Point3::new(f * sx, 0.5 * sy, 0.0)
        })
        .filter(|p| reaches_touch(task, p, opts.search_m))
        .map(|p| TouchPoint {
            surface: "tray floor",
            xyz_m: p.coords.into(),
        })
        .collect()
}

/// Whether a touch at `p` (the nominal surface point) is reachable tool-down at both ends of the
/// descent and at travel height.
pub fn reaches_touch(task: &Task, p: &Point3<f64>, search_m: f64) -> bool {
    let yaw = crate::motion::sequence::jaw_yaw(&task.geo.start);
    let travel = task
        .travel_z(0.0)
        .max(p.z + search_m + task.geo.pre_approach_m);
    [-search_m, search_m, travel - p.z].into_iter().all(|dz| {
        let pose = crate::motion::sequence::down_pose(
            &Isometry3::identity(),
            p.coords + Vector3::z() * dz,
            yaw,
        );
        task.reaches(&pose)
    })
}

fn spread_and_order(candidates: Vec<Point3<f64>>, count: usize, task: &Task) -> Vec<Point3<f64>> {
    if candidates.is_empty() || count == 0 {
        return Vec::new();
    }
    let n = candidates.len() as f64;
    let c = candidates
        .iter()
        .fold(Vector3::zeros(), |s, p| s + p.coords)
        / n;
    let d2 = |a: &Point3<f64>, b: &Vector3<f64>| (a.coords.xy() - b.xy()).norm_squared();
    let first = (0..candidates.len())
        .max_by(|&a, &b| d2(&candidates[a], &c).total_cmp(&d2(&candidates[b], &c)))
        .expect("non-empty");
    let mut chosen = vec![first];
    while chosen.len() < count.min(candidates.len()) {
        let next = (0..candidates.len())
            .filter(|i| !chosen.contains(i))
            .max_by(|&a, &b| {
                let near = |i: usize| {
                    chosen
                        .iter()
                        .map(|&k| d2(&candidates[i], &candidates[k].coords))
                        .fold(f64::INFINITY, f64::min)
                };
                near(a).total_cmp(&near(b))
            })
            .expect("fewer chosen than candidates");
        chosen.push(next);
    }
    let mut left: Vec<Point3<f64>> = chosen.into_iter().map(|i| candidates[i]).collect();
    let mut at = task.geo.start.translation.vector;
    let mut out = Vec::new();
    while !left.is_empty() {
        let i = (0..left.len())
            .min_by(|&a, &b| d2(&left[a], &at).total_cmp(&d2(&left[b], &at)))
            .expect("non-empty");
        let p = left.remove(i);
        at = p.coords;
        out.push(p);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A descent at constant speed onto a penalty contact k·depth + c·v, with an offset in the
    /// force estimate and a little noise.
    fn descent(surface_z: f64, k: f64, offset: f64, sign: f64) -> Vec<TouchSample> {
        let (v, dt) = (0.01, 0.002);
        let mut out = Vec::new();
        let mut z = surface_z + 0.012;
        let mut seed = 7u64;
        loop {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let noise = ((seed >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 0.2;
            let depth = (surface_z - z).max(0.0);
            let f = if depth > 0.0 {
                k * depth + 150.0 * v
            } else {
                0.0
            };
            out.push(TouchSample {
                tcp_z_m: z,
                force_z_n: sign * f + offset + noise,
            });
            if f >= 15.0 {
                break;
            }
            z -= v * dt;
        }
        out
    }

    #[test]
    fn the_surface_is_where_the_force_extrapolates_to_zero_not_where_the_arm_stopped() {
        for (k, offset, sign) in [
            (20_000.0, 0.0, 1.0),
            (5_000.0, 3.2, 1.0),
            (60_000.0, -1.5, -1.0),
        ] {
            let s = descent(0.0123, k, offset, sign);
            let fit = contact_height(&s, 15.0).unwrap();
            // the contact's damping (150 N·s/m at 10 mm/s) lifts the answer by c·v/k
            assert!(
                (fit.surface_z_m - 0.0123).abs() < 1e-4 + 1.5 / k,
                "k {k}: surface {} m",
                fit.surface_z_m
            );
            assert!((fit.stiffness_n_per_m / k - 1.0).abs() < 0.1, "{fit:?}");
            // the arm stopped inside the surface by about threshold / k
            assert!(fit.stopped_z_m < 0.0123 - 0.5 * 15.0 / k, "{fit:?}");
        }
    }

    #[test]
    fn a_descent_without_contact_is_no_touch() {
        let s: Vec<TouchSample> = (0..200)
            .map(|i| TouchSample {
                tcp_z_m: 0.02 - i as f64 * 2e-5,
                force_z_n: 0.3 * ((i % 3) as f64 - 1.0),
            })
            .collect();
        assert!(matches!(
            contact_height(&s, 15.0),
            Err(ContactError::NoRise(_))
        ));
        assert!(matches!(
            contact_height(&s[..5], 15.0),
            Err(ContactError::TooFewStates(5))
        ));
    }

    #[test]
    fn a_plane_through_touches_gives_height_tilt_and_residuals() {
        let n = Vector3::new(0.01, -0.02, 1.0).normalize();
        let on = |x: f64, y: f64| Point3::new(x, y, 0.004 - (n.x * x + n.y * y) / n.z);
        let mut pts = vec![on(0.3, 0.1), on(0.8, 0.1), on(0.8, 0.45), on(0.3, 0.45)];
        let fit = fit_plane(&pts).unwrap();
        assert!((Vector3::from(fit.normal) - n).norm() < 1e-9);
        assert!(fit.max_residual_m() < 1e-12);
        assert!((fit.z_at(0.55, 0.25) - on(0.55, 0.25).z).abs() < 1e-12);
        // one touch 1 mm high shows in the residuals
        pts[2].z += 0.001;
        let fit = fit_plane(&pts).unwrap();
        assert!(fit.max_residual_m() > 2e-4);
        let table = Isometry3::from_parts(
            nalgebra::Translation3::new(0.55, 0.25, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
        );
        let t = table_from_plane(&table, &fit);
        assert!((t.translation.z - fit.z_at(0.55, 0.25)).abs() < 1e-12);
        assert!(((t.rotation * Vector3::z()) - Vector3::from(fit.normal)).norm() < 1e-12);
        // the turn about the normal is the config's
        let x = t.rotation * Vector3::x();
        assert!((x.y.atan2(x.x) - 0.3).abs() < 0.02);
        // collinear touches do not make a plane
        assert!(fit_plane(&[on(0.3, 0.1), on(0.5, 0.2), on(0.7, 0.3)]).is_none());
    }

    #[test]
    fn touch_points_are_reachable_spread_and_inside_the_table() {
        let cfg = Config::load(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/tidyarm.toml"
        ))
        .unwrap();
        let task = Task::from_config(&cfg).unwrap();
        let opts = TouchOptions::default();
        let pts = table_points(&cfg, &task, &opts);
        assert_eq!(pts.len(), 4);
        let table = cfg.cell.table.t_base_table.isometry();
        let [x0, x1, y0, y1] = cfg.cell.table.extent_m;
        let local: Vec<Point3<f64>> = pts
            .iter()
            .map(|p| table.inverse() * Point3::from(p.xyz_m))
            .collect();
        for l in &local {
            assert!(
                l.x >= x0 + 0.049 && l.x <= x1 - 0.049 && l.y >= y0 + 0.049 && l.y <= y1 - 0.049
            );
        }
        // they span an area, not a line: the plane through them is well posed
        let a = local[1] - local[0];
        let b = local[2] - local[0];
        let c = local[3] - local[0];
        let area = a.xy().perp(&b.xy()).abs().max(a.xy().perp(&c.xy()).abs());
        assert!(area > 0.03, "spanned {area} m²");
        let tray = tray_points(&cfg, &task, &opts);
        assert_eq!(tray.len(), 2);
        for p in pts.iter().chain(&tray) {
            assert!(reaches_touch(&task, &Point3::from(p.xyz_m), opts.search_m));
        }
    }
}
