//! Synthetic frames with known geometry: extruded polygons on a lightly textured table seen by a
//! pinhole camera (tops at their true height, so parallax exists). Used by the unit tests and the
//! benchmark when the simulator's renderer is not wanted.

use super::camera::{Camera, CameraJson};
use crate::grasp::geom::{self, P2};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion};
use opencv::core::{self, Mat, Point, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use rand::{RngExt, SeedableRng};

/// One prism on the table.
#[derive(Debug, Clone)]
pub struct Prism {
    /// Footprint, table frame, metres.
    pub poly: Vec<P2>,
    pub height_m: f64,
    /// Grey level of the object, 0..255.
    pub grey: f64,
}

/// A box of `l × w` centred at (x, y) turned by `yaw`.
pub fn box_prism(x: f64, y: f64, yaw: f64, l: f64, w: f64, h: f64, grey: f64) -> Prism {
    Prism {
        poly: geom::rect([x, y], geom::unit(yaw), l / 2.0, w / 2.0),
        height_m: h,
        grey,
    }
}

/// A disc of radius r.
pub fn disc_prism(x: f64, y: f64, r: f64, h: f64, grey: f64) -> Prism {
    let poly = (0..72)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 72.0;
            [x + r * a.cos(), y + r * a.sin()]
        })
        .collect();
    Prism {
        poly,
        height_m: h,
        grey,
    }
}

/// A camera `height_m` above the table point (x, y) looking straight down; image right = table
/// +x. The table frame is placed in the base at (0.5, 0.2, 0).
pub fn nadir_camera(x: f64, y: f64, height_m: f64, dist: [f64; 5]) -> (CameraJson, Isometry3<f64>) {
    let t_base_table = Isometry3::translation(0.5, 0.2, 0.0);
    let r = Rotation3::from_matrix_unchecked(Matrix3::new(
        1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0, //
        0.0, 0.0, -1.0,
    ));
    let t_table_camera = Isometry3::from_parts(
        Translation3::new(x, y, height_m),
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
    (json, t_base_table)
}

/// Renders the prisms (grey 640×480) with table grey `table` and texture noise ±`noise`.
pub fn render(
    cam: &Camera,
    prisms: &[Prism],
    table: f64,
    noise: f64,
    seed: u64,
) -> opencv::Result<Mat> {
    let (w, h) = (640, 480);
    let mut img = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(table))?;
    if noise > 0.0 {
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(seed);
        let bytes = img.data_bytes_mut()?;
        for b in bytes.iter_mut() {
            let v = table + rng.random_range(-noise..=noise);
            *b = v.clamp(0.0, 255.0) as u8;
        }
    }
    // far objects first would matter for occlusion; the prisms here do not overlap
    for p in prisms {
        let px = |q: P2, z: f64| {
            let (u, v) = cam
                .table_to_pixel(&Point3::new(q[0], q[1], z))
                .unwrap_or((-1e4, -1e4));
            // 4 fractional bits
            Point::new((u * 16.0).round() as i32, (v * 16.0).round() as i32)
        };
        let top: Vector<Point> = p.poly.iter().map(|q| px(*q, p.height_m)).collect();
        let bottom: Vector<Point> = p.poly.iter().map(|q| px(*q, 0.0)).collect();
        let mut polys: Vector<Vector<Point>> = Vector::new();
        polys.push(bottom.clone());
        let n = p.poly.len();
        for i in 0..n {
            let j = (i + 1) % n;
            let quad: Vector<Point> =
                Vector::from_slice(&[bottom.get(i)?, bottom.get(j)?, top.get(j)?, top.get(i)?]);
            polys.push(quad);
        }
        polys.push(top);
        for poly in polys.iter() {
            imgproc::fill_poly(
                &mut img,
                &Vector::<Vector<Point>>::from_iter([poly]),
                Scalar::all(p.grey),
                imgproc::LINE_AA,
                4,
                Point::new(0, 0),
            )?;
        }
    }
    Ok(img)
}
