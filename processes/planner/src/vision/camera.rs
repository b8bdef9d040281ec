//! The calibrated pinhole camera with Brown–Conrady distortion, posed in the base frame, and the
//! pickup table plane: pixel ↔ table-frame conversions (undistortion, ray–plane intersection).

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The `camera` object of `truth.json` (or of a `--camera-pose` file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraJson {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// k1, k2, p1, p2, k3 (OpenCV order).
    pub dist: [f64; 5],
    /// Row-major 4×4, camera (OpenCV axes) → base.
    #[serde(rename = "T_base_camera")]
    pub t_base_camera: [f64; 16],
}

/// Why a camera could not be used.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    #[error("unable to read camera file {file}: {source}")]
    Read {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("unable to parse camera file {file}: {message}")]
    Parse { file: String, message: String },
    #[error("unable to use camera from {origin} since `{key}` {message}")]
    Invalid {
        origin: String,
        key: &'static str,
        message: String,
    },
    #[error("unable to use camera from {origin} since it does not see the table: {message}")]
    NoTable { origin: String, message: String },
}

impl CameraJson {
    /// Reads the `camera` object of a JSON file (`truth.json` or a camera-pose file). A file that
    /// is itself the camera object is accepted too.
    pub fn from_file(path: &Path) -> Result<Self, CameraError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| CameraError::Read {
            file: file.clone(),
            source,
        })?;
        Self::from_json_str(&text, &file)
    }

    /// Parses the `camera` object out of a JSON text.
    pub fn from_json_str(text: &str, origin: &str) -> Result<Self, CameraError> {
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| CameraError::Parse {
            file: origin.to_string(),
            message: e.to_string(),
        })?;
        let cam = match v.get("camera") {
            Some(c) => c.clone(),
            None if v.get("fx").is_some() => v,
            None => {
                return Err(CameraError::Parse {
                    file: origin.to_string(),
                    message: "no `camera` object (with fx, fy, cx, cy, dist[5], T_base_camera[16])"
                        .into(),
                });
            }
        };
        serde_json::from_value(cam).map_err(|e| CameraError::Parse {
            file: origin.to_string(),
            message: format!("in `camera`: {e}"),
        })
    }

    /// The pose as an isometry (checks that the rotation block is a rotation).
    pub fn pose(&self, origin: &str) -> Result<Isometry3<f64>, CameraError> {
        let m = Matrix4::from_row_slice(&self.t_base_camera);
        if m.iter().any(|x| !x.is_finite()) {
            return Err(CameraError::Invalid {
                origin: origin.into(),
                key: "T_base_camera",
                message: "has a non-finite element".into(),
            });
        }
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into();
        let err = (r.transpose() * r - Matrix3::identity()).abs().max();
        if err > 1e-3 || r.determinant() < 0.0 {
            return Err(CameraError::Invalid {
                origin: origin.into(),
                key: "T_base_camera",
                message: format!("rotation block is not a rotation (|RᵀR − I| = {err:.2e})"),
            });
        }
        if (m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]) != (0.0, 0.0, 0.0, 1.0) {
            return Err(CameraError::Invalid {
                origin: origin.into(),
                key: "T_base_camera",
                message: "last row must be 0 0 0 1".into(),
            });
        }
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
        Ok(Isometry3::from_parts(
            Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
            rot,
        ))
    }

    /// Builds the row-major matrix from an isometry.
    pub fn matrix_of(t: &Isometry3<f64>) -> [f64; 16] {
        let m = t.to_homogeneous();
        let mut out = [0.0; 16];
        for r in 0..4 {
            for c in 0..4 {
                out[r * 4 + c] = m[(r, c)];
            }
        }
        out
    }
}

/// Iterations of the undistortion.
pub const UNDISTORT_ITERATIONS: usize = 20;

/// Entries of the per-thread undistortion cache (direct mapped).
const UNDISTORT_CACHE_SIZE: usize = 1 << 13;

type UndistortKey = (u64, u64, u32);

thread_local! {
    static UNDISTORT_CACHE: std::cell::RefCell<Vec<(UndistortKey, (f64, f64))>> =
        const { std::cell::RefCell::new(Vec::new()) };
}

/// The cache slot of a key (splitmix64 finaliser: pixel coordinates differ in their high bits).
fn undistort_slot(k: UndistortKey) -> usize {
    let mut z = k.0 ^ k.1.rotate_left(32) ^ u64::from(k.2).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    z as usize & (UNDISTORT_CACHE_SIZE - 1)
}

/// A small id per distinct set of intrinsics (fx, fy, cx, cy, dist; exact bits), so cached
/// undistortions are never shared between different intrinsics; `None` (no caching) once many
/// different sets were seen.
fn intrinsics_id(fx: f64, fy: f64, cx: f64, cy: f64, dist: &[f64; 5]) -> Option<u32> {
    static SEEN: std::sync::Mutex<Vec<[u64; 9]>> = std::sync::Mutex::new(Vec::new());
    let mut k = [0u64; 9];
    for (o, v) in k.iter_mut().zip([fx, fy, cx, cy].iter().chain(dist)) {
        *o = v.to_bits();
    }
    let mut seen = SEEN.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(i) = seen.iter().position(|s| *s == k) {
        return Some(i as u32);
    }
    if seen.len() >= 64 {
        return None;
    }
    seen.push(k);
    Some(seen.len() as u32 - 1)
}

/// A camera over the table, ready for pixel ↔ table conversions.
#[derive(Debug, Clone)]
pub struct Camera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub dist: [f64; 5],
    pub t_base_camera: Isometry3<f64>,
    pub t_base_table: Isometry3<f64>,
    /// camera → table.
    pub t_table_camera: Isometry3<f64>,
    /// Camera centre in table coordinates.
    pub centre_table: Point3<f64>,
    /// table → camera (the inverse of `t_table_camera`, kept for `table_to_pixel`).
    t_camera_table: Isometry3<f64>,
    /// Key of the intrinsics in the undistortion cache.
    intrinsics_id: Option<u32>,
}

impl Camera {
    /// A camera from its JSON description and the table pose. Fails when the intrinsics are
    /// unusable or when the optical axis does not meet the table in front of the camera.
    pub fn new(
        json: &CameraJson,
        t_base_table: Isometry3<f64>,
        width: u32,
        height: u32,
        origin: &str,
    ) -> Result<Self, CameraError> {
        for (key, v) in [("fx", json.fx), ("fy", json.fy)] {
            if !(v.is_finite() && v > 1.0 && v < 1e5) {
                return Err(CameraError::Invalid {
                    origin: origin.into(),
                    key,
                    message: format!("is {v}; allowed 1 < f < 1e5 pixels"),
                });
            }
        }
        for (key, v) in [("cx", json.cx), ("cy", json.cy)] {
            if !v.is_finite() || v < 0.0 || v > 4.0 * width.max(height) as f64 {
                return Err(CameraError::Invalid {
                    origin: origin.into(),
                    key,
                    message: format!("is {v}; must be a finite pixel coordinate near the image"),
                });
            }
        }
        if json.dist.iter().any(|d| !d.is_finite() || d.abs() > 10.0) {
            return Err(CameraError::Invalid {
                origin: origin.into(),
                key: "dist",
                message: format!("{:?} has a non-finite or absurd coefficient", json.dist),
            });
        }
        let t_base_camera = json.pose(origin)?;
        let t_table_camera = t_base_table.inverse() * t_base_camera;
        let centre_table = t_table_camera * Point3::origin();
        let cam = Self {
            fx: json.fx,
            fy: json.fy,
            cx: json.cx,
            cy: json.cy,
            dist: json.dist,
            t_base_camera,
            t_base_table,
            t_table_camera,
            centre_table,
            t_camera_table: t_table_camera.inverse(),
            intrinsics_id: intrinsics_id(json.fx, json.fy, json.cx, json.cy, &json.dist),
        };
        if centre_table.z <= 0.01 {
            return Err(CameraError::NoTable {
                origin: origin.into(),
                message: format!(
                    "the camera centre is {:.3} m above the table plane (must be above it)",
                    centre_table.z
                ),
            });
        }
        let centre_px = (width as f64 / 2.0, height as f64 / 2.0);
        match cam.pixel_to_table(centre_px.0, centre_px.1, 0.0) {
            Some(p) if (p - centre_table.xy().coords).coords.norm() < 5.0 => {}
            _ => {
                return Err(CameraError::NoTable {
                    origin: origin.into(),
                    message: "the ray through the image centre misses the table plane (camera looks away)"
                        .into(),
                });
            }
        }
        Ok(cam)
    }

    /// Pixel → normalised undistorted image coordinates (OpenCV's iterative inversion, at most
    /// [`UNDISTORT_ITERATIONS`] steps; it stops early only at an exact fixed point, so the result
    /// is the same as after all of them).
    pub fn undistort(&self, u: f64, v: f64) -> (f64, f64) {
        if self.dist == [0.0; 5] {
            return ((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        }
        #[cfg(test)]
        if super::model::reference_paths() {
            return self.undistort_uncached(u, v);
        }
        let Some(id) = self.intrinsics_id else {
            return self.undistort_uncached(u, v);
        };
        // the planner projects the same outline pixels many times (heights, both frames):
        // remember recent results, per thread, keyed by the exact inputs
        let key = (u.to_bits(), v.to_bits(), id);
        let slot = undistort_slot(key);
        UNDISTORT_CACHE.with_borrow_mut(|cache| {
            if cache.is_empty() {
                cache.resize(
                    UNDISTORT_CACHE_SIZE,
                    ((u64::MAX, u64::MAX, u32::MAX), (0.0, 0.0)),
                );
            }
            let e = &mut cache[slot];
            if e.0 == key {
                return e.1;
            }
            let r = self.undistort_uncached(u, v);
            *e = (key, r);
            r
        })
    }

    /// [`Self::undistort`] without the cache.
    fn undistort_uncached(&self, u: f64, v: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.dist;
        let x0 = (u - self.cx) / self.fx;
        let y0 = (v - self.cy) / self.fy;
        if self.dist == [0.0; 5] {
            return (x0, y0);
        }
        let (mut x, mut y) = (x0, y0);
        for _ in 0..UNDISTORT_ITERATIONS {
            let r2 = x * x + y * y;
            let icdist = 1.0 / (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2);
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            let (nx, ny) = ((x0 - dx) * icdist, (y0 - dy) * icdist);
            // a fixed point repeats itself bit for bit: the remaining iterations change nothing
            #[cfg(test)]
            let stop = !super::model::reference_paths();
            #[cfg(not(test))]
            let stop = true;
            if stop && nx.to_bits() == x.to_bits() && ny.to_bits() == y.to_bits() {
                break;
            }
            (x, y) = (nx, ny);
        }
        (x, y)
    }

    /// Normalised undistorted coordinates → pixel (applies the distortion).
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.dist;
        let r2 = x * x + y * y;
        let radial = 1.0 + ((k3 * r2 + k2) * r2 + k1) * r2;
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        (self.fx * xd + self.cx, self.fy * yd + self.cy)
    }

    /// The viewing ray of a pixel in table coordinates (unit direction).
    pub fn ray_table(&self, u: f64, v: f64) -> Vector3<f64> {
        let (x, y) = self.undistort(u, v);
        (self.t_table_camera.rotation * Vector3::new(x, y, 1.0)).normalize()
    }

    /// Intersects the ray of pixel (u, v) with the horizontal plane `z = h` of the table frame.
    pub fn pixel_to_table(&self, u: f64, v: f64, h: f64) -> Option<nalgebra::Point2<f64>> {
        let d = self.ray_table(u, v);
        if d.z >= -1e-9 {
            return None;
        }
        let t = (h - self.centre_table.z) / d.z;
        if t <= 0.0 {
            return None;
        }
        let p = self.centre_table + d * t;
        Some(nalgebra::Point2::new(p.x, p.y))
    }

    /// Projects a table-frame point to pixels (None when behind the camera).
    pub fn table_to_pixel(&self, p: &Point3<f64>) -> Option<(f64, f64)> {
        #[cfg(test)]
        if super::model::reference_paths() {
            let pc = self.t_table_camera.inverse() * p;
            if pc.z <= 1e-6 {
                return None;
            }
            return Some(self.distort(pc.x / pc.z, pc.y / pc.z));
        }
        let pc = self.t_camera_table * p;
        if pc.z <= 1e-6 {
            return None;
        }
        Some(self.distort(pc.x / pc.z, pc.y / pc.z))
    }

    /// Mean focal length (pixels).
    pub fn focal_px(&self) -> f64 {
        0.5 * (self.fx + self.fy)
    }
}

/// The planner's idea of the camera at joints `q`: the calibrated intrinsics of `[camera]` and the
/// calibrated hand-eye on the flange pose, moved by `shift_m` along the camera's x axis (the
/// second view of the stereo baseline).
pub fn planner_camera(
    cfg: &rt_config::Config,
    q: &[f64; 7],
    shift_m: f64,
) -> Result<Camera, CameraError> {
    let json = planner_camera_json(cfg, q, shift_m);
    let c = &cfg.camera;
    Camera::new(
        &json,
        cfg.cell.table.t_base_table.isometry(),
        c.width,
        c.height,
        "config [camera]",
    )
}

/// The `camera` object of [`planner_camera`], as `planner grasp --camera-pose` reads it.
pub fn planner_camera_json(cfg: &rt_config::Config, q: &[f64; 7], shift_m: f64) -> CameraJson {
    let arm = shared_types::kinematics::Lbr4::default();
    let t = arm.fk_flange(q)
        * cfg.camera.t_flange_camera.isometry()
        * Isometry3::from(Translation3::new(shift_m, 0.0, 0.0));
    let c = &cfg.camera;
    CameraJson {
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
        dist: c.dist,
        t_base_camera: CameraJson::matrix_of(&t),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A camera `height_m` above the table origin looking straight down, x along image right.
    pub fn nadir_camera(height_m: f64, dist: [f64; 5]) -> Camera {
        let t_base_table = Isometry3::translation(0.5, 0.2, 0.0);
        // camera z (forward) = table −z, camera x = table x, camera y = table −y.
        let r = Rotation3::from_matrix_unchecked(Matrix3::new(
            1.0, 0.0, 0.0, //
            0.0, -1.0, 0.0, //
            0.0, 0.0, -1.0,
        ));
        let t_table_camera = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, height_m),
            UnitQuaternion::from_rotation_matrix(&r),
        );
        let json = CameraJson {
            fx: 600.0,
            fy: 600.0,
            cx: 320.0,
            cy: 240.0,
            dist,
            t_base_camera: CameraJson::matrix_of(&(t_base_table * t_table_camera)),
        };
        Camera::new(&json, t_base_table, 640, 480, "test").unwrap()
    }

    #[test]
    fn round_trip_with_distortion() {
        let cam = nadir_camera(0.4, [-0.25, 0.08, 1e-3, -5e-4, 0.0]);
        for &(x, y, z) in &[(0.0, 0.0, 0.0), (0.1, -0.05, 0.0), (-0.2, 0.14, 0.03)] {
            let (u, v) = cam.table_to_pixel(&Point3::new(x, y, z)).unwrap();
            let p = cam.pixel_to_table(u, v, z).unwrap();
            assert!(
                (p.x - x).abs() < 1e-6 && (p.y - y).abs() < 1e-6,
                "{p:?} vs {x},{y}"
            );
        }
    }

    /// The undistortion exactly as first written: always every iteration.
    fn undistort_all_iterations(c: &Camera, u: f64, v: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = c.dist;
        let x0 = (u - c.cx) / c.fx;
        let y0 = (v - c.cy) / c.fy;
        let (mut x, mut y) = (x0, y0);
        for _ in 0..UNDISTORT_ITERATIONS {
            let r2 = x * x + y * y;
            let icdist = 1.0 / (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2);
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            x = (x0 - dx) * icdist;
            y = (y0 - dy) * icdist;
        }
        (x, y)
    }

    #[test]
    fn early_stop_and_cached_undistortion_is_bit_identical() {
        let mut checked = 0;
        for dist in [
            [-0.05, 0.01, 0.0, 0.0, 0.0],
            [-0.25, 0.08, 1e-3, -5e-4, 0.01],
            [0.1, -0.02, 0.0, 2e-3, 0.0],
        ] {
            let cam = nadir_camera(0.4, dist);
            for v in (-20..=500).step_by(7) {
                for u in (-20..=660).step_by(5) {
                    // integer pixels and sub-pixel positions
                    for (uu, vv) in [(u as f64, v as f64), (u as f64 + 0.37, v as f64 - 0.61)] {
                        let a = cam.undistort(uu, vv);
                        let b = undistort_all_iterations(&cam, uu, vv);
                        // again: now from the cache
                        let c = cam.undistort(uu, vv);
                        assert_eq!(
                            (a.0.to_bits(), a.1.to_bits()),
                            (c.0.to_bits(), c.1.to_bits())
                        );
                        assert_eq!(
                            (a.0.to_bits(), a.1.to_bits()),
                            (b.0.to_bits(), b.1.to_bits()),
                            "pixel ({uu}, {vv}) dist {dist:?}"
                        );
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 10_000);
        // table_to_pixel with the kept inverse is the same as inverting each time
        let cam = nadir_camera(0.4, [-0.05, 0.01, 0.0, 0.0, 0.0]);
        let p = Point3::new(0.031, -0.047, 0.013);
        let pc = cam.t_table_camera.inverse() * p;
        assert_eq!(
            cam.table_to_pixel(&p),
            Some(cam.distort(pc.x / pc.z, pc.y / pc.z))
        );
    }

    #[test]
    fn centre_pixel_hits_origin() {
        let cam = nadir_camera(0.4, [0.0; 5]);
        let p = cam.pixel_to_table(320.0, 240.0, 0.0).unwrap();
        assert!(p.coords.norm() < 1e-9);
        // image right = table +x, image down = table −y
        let p = cam.pixel_to_table(380.0, 240.0, 0.0).unwrap();
        assert!((p.x - 0.04).abs() < 1e-9 && p.y.abs() < 1e-9);
        let p = cam.pixel_to_table(320.0, 300.0, 0.0).unwrap();
        assert!((p.y + 0.04).abs() < 1e-9);
    }

    #[test]
    fn camera_below_table_or_looking_up_is_an_error() {
        let t_base_table = Isometry3::identity();
        let json = CameraJson {
            fx: 600.0,
            fy: 600.0,
            cx: 320.0,
            cy: 240.0,
            dist: [0.0; 5],
            // identity: camera at the table origin looking along table +z (up)
            t_base_camera: CameraJson::matrix_of(&Isometry3::translation(0.0, 0.0, 0.5)),
        };
        let e = Camera::new(&json, t_base_table, 640, 480, "t").unwrap_err();
        assert!(matches!(e, CameraError::NoTable { .. }), "{e}");
        let mut bad = json.clone();
        bad.t_base_camera[0] = 2.0;
        assert!(matches!(
            Camera::new(&bad, t_base_table, 640, 480, "t").unwrap_err(),
            CameraError::Invalid { .. }
        ));
        let mut bad = json;
        bad.fx = f64::NAN;
        assert!(matches!(
            Camera::new(&bad, t_base_table, 640, 480, "t").unwrap_err(),
            CameraError::Invalid { key: "fx", .. }
        ));
    }

    #[test]
    fn parses_truth_camera_object() {
        let text = r#"{"image":{"width":640,"height":480},"camera":{"fx":600,"fy":601,"cx":320,"cy":240,
            "dist":[0,0,0,0,0],"distortion_applied":true,
            "T_base_camera":[1,0,0,0, 0,-1,0,0, 0,0,-1,0.4, 0,0,0,1]},"objects":[]}"#;
        let c = CameraJson::from_json_str(text, "t").unwrap();
        assert_eq!(c.fy, 601.0);
        assert!(CameraJson::from_json_str("{\"objects\":[]}", "t").is_err());
        assert!(CameraJson::from_json_str("{", "t").is_err());
    }
}
