//! The pinhole camera with Brown–Conrady distortion, as OpenCV models it: one projection for
//! every process that draws on or reasons about a frame without OpenCV (the calibration's
//! predictions, the recorder's grasp overlay).

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// Intrinsics and distortion of a camera (`[camera]` of the config, or a calibration's answer).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// k1, k2, p1, p2, k3.
    pub dist: [f64; 5],
}

impl Intrinsics {
    /// Pixel of a point in camera coordinates (OpenCV axes), as OpenCV's `projectPoints`;
    /// `None` behind or on the image plane.
    pub fn project(&self, p: &Point3<f64>) -> Option<[f64; 2]> {
        if p.z <= 1e-6 {
            return None;
        }
        let (x, y) = (p.x / p.z, p.y / p.z);
        let [k1, k2, p1, p2, k3] = self.dist;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        Some([self.fx * xd + self.cx, self.fy * yd + self.cy])
    }

    /// The 3×3 camera matrix, row-major.
    pub fn k_row_major(&self) -> [f64; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }
}

/// A grasp plan drawn on its frame, in pixels: each object's min-area box, the chosen grasp's jaw
/// line and its midpoint (thesis Fig. 12: light-blue boxes, green jaw line, pink midpoint).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct GraspOverlay {
    /// Per object, the four corners of its box.
    pub boxes: Vec<[[f64; 2]; 4]>,
    /// The jaw line (the two contacts at the planned opening), when a grasp was planned.
    pub jaw: Option<[[f64; 2]; 2]>,
    /// Its midpoint.
    pub mid: Option<[f64; 2]>,
    /// The chosen object and its score.
    pub selected_object: Option<u64>,
    pub score: Option<f64>,
}

impl GraspOverlay {
    /// The overlay of a `grasp_plan` body ([`crate::grasp::GraspResponse::summary_json`]) on a
    /// frame seen by the camera `k` at `t_base_camera`, the table at `t_base_table`.
    pub fn of_plan(
        body: &Value,
        k: &Intrinsics,
        t_base_camera: &Isometry3<f64>,
        t_base_table: &Isometry3<f64>,
    ) -> GraspOverlay {
        let table_to_camera = t_base_camera.inverse() * t_base_table;
        let px = |x: f64, y: f64| k.project(&(table_to_camera * Point3::new(x, y, 0.0)));
        let mut o = GraspOverlay::default();
        for obj in body
            .get("objects")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let Some(c) = crate::grasp::plan_object_box(obj) else {
                continue;
            };
            let corners: Option<Vec<[f64; 2]>> =
                (0..4).map(|i| px(c[2 * i], c[2 * i + 1])).collect();
            if let Some(v) = corners.and_then(|v| <[[f64; 2]; 4]>::try_from(v).ok()) {
                o.boxes.push(v);
            }
        }
        let planned = body.get("status").and_then(Value::as_str) == Some("Some(Planned)");
        let sel = body.get("selected");
        let f = |k: &str| sel.and_then(|s| s.get(k)).and_then(Value::as_f64);
        if planned
            && let (Some(x), Some(y), Some(yaw), Some(opening)) =
                (f("x_m"), f("y_m"), f("yaw_rad"), f("opening_m"))
        {
            let (dx, dy) = (0.5 * opening * yaw.cos(), 0.5 * opening * yaw.sin());
            if let (Some(a), Some(b), Some(m)) = (px(x - dx, y - dy), px(x + dx, y + dy), px(x, y))
            {
                o.jaw = Some([a, b]);
                o.mid = Some(m);
                o.selected_object = body.get("selected_object").and_then(Value::as_u64);
                o.score = f("score");
            }
        }
        o
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_optical_axis_meets_the_principal_point_and_distortion_bends_the_corners() {
        let mut k = Intrinsics {
            width: 640,
            height: 480,
            fx: 600.0,
            fy: 600.0,
            cx: 320.0,
            cy: 240.0,
            dist: [0.0; 5],
        };
        assert_eq!(k.project(&Point3::new(0.0, 0.0, 1.0)), Some([320.0, 240.0]));
        assert_eq!(k.project(&Point3::new(0.0, 0.0, -1.0)), None);
        let corner = Point3::new(0.4, 0.3, 1.0);
        let straight = k.project(&corner).unwrap();
        k.dist[0] = -0.2;
        let barrel = k.project(&corner).unwrap();
        assert!(
            barrel[0] < straight[0] && barrel[1] < straight[1],
            "{barrel:?} {straight:?}"
        );
    }
}
