//! The pinhole camera with Brown–Conrady distortion, as OpenCV models it: one projection for
//! every process that draws on or reasons about a frame without OpenCV (the calibration's
//! predictions, the recorder's grasp overlay).

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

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
