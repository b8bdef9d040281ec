//! The calibration target: a printed chessboard lying flat on the table, and finding its inner
//! corners in a grey frame (OpenCV `findChessboardCorners` + `cornerSubPix`).

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use opencv::core::{self, Mat, Point2f, Size, TermCriteria, Vector};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

/// A chessboard: `inner_corners[0] × inner_corners[1]` inner corners `square_m` apart. Board
/// frame: origin at the first inner corner, x along the first count, z out of the board (up, on
/// a table), the corners row by row with x fastest (OpenCV's object points).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Board {
    pub inner_corners: [u32; 2],
    pub square_m: f64,
    /// Where its centre lies on the table (table frame, m) and its turn there: the nominal
    /// placement the poses are planned around.
    pub center_m: [f64; 2],
    pub yaw_rad: f64,
    /// Paper or plate thickness: the table lies this far below the board's face (m).
    pub thickness_m: f64,
}

impl Board {
    /// The shipped simulated board (`scenarios/calibration/chessboard.toml`).
    pub const SIM_DEFAULT: Board = Board {
        inner_corners: [9, 6],
        square_m: 0.025,
        center_m: [0.0, 0.0],
        yaw_rad: 0.0,
        thickness_m: 0.0,
    };

    /// Number of inner corners.
    pub fn corner_count(&self) -> usize {
        (self.inner_corners[0] * self.inner_corners[1]) as usize
    }

    /// The inner corners in board coordinates (x fastest).
    pub fn object_points(&self) -> Vec<Point3<f64>> {
        let mut out = Vec::with_capacity(self.corner_count());
        for j in 0..self.inner_corners[1] {
            for i in 0..self.inner_corners[0] {
                out.push(Point3::new(
                    f64::from(i) * self.square_m,
                    f64::from(j) * self.square_m,
                    0.0,
                ));
            }
        }
        out
    }

    /// The board frame in table coordinates where it is said to lie.
    pub fn t_table_board(&self) -> Isometry3<f64> {
        let half = Vector3::new(
            0.5 * f64::from(self.inner_corners[0] - 1) * self.square_m,
            0.5 * f64::from(self.inner_corners[1] - 1) * self.square_m,
            0.0,
        );
        let rot = UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw_rad);
        let origin =
            Vector3::new(self.center_m[0], self.center_m[1], self.thickness_m) - rot * half;
        Isometry3::from_parts(origin.into(), rot)
    }

    /// The board's centre in board coordinates.
    pub fn centre(&self) -> Point3<f64> {
        Point3::new(
            0.5 * f64::from(self.inner_corners[0] - 1) * self.square_m,
            0.5 * f64::from(self.inner_corners[1] - 1) * self.square_m,
            0.0,
        )
    }

    /// Refuses a board OpenCV cannot orient or find.
    pub fn check(&self) -> Result<(), String> {
        let [a, b] = self.inner_corners;
        if !(3..=30).contains(&a) || !(3..=30).contains(&b) {
            return Err(format!("inner corners {a} × {b}: each must be 3..=30"));
        }
        if a == b {
            return Err(format!(
                "inner corners {a} × {b}: a square pattern's orientation is ambiguous"
            ));
        }
        if !(0.005..=0.2).contains(&self.square_m) {
            return Err(format!("square {} m: must be 0.005..=0.2 m", self.square_m));
        }
        if !(0.0..=0.02).contains(&self.thickness_m) {
            return Err(format!(
                "thickness {} m: must be 0..=0.02 m",
                self.thickness_m
            ));
        }
        Ok(())
    }
}

/// The inner corners of `board` in an 8-bit grey frame (`width × height`, rows `stride` bytes
/// apart), refined to sub-pixel, in OpenCV's order; `None` when the whole pattern is not seen.
pub fn detect_corners(
    data: &[u8],
    width: u32,
    height: u32,
    stride: usize,
    board: &Board,
) -> opencv::Result<Option<Vec<[f64; 2]>>> {
    let (w, h) = (width as i32, height as i32);
    let mut img = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, core::Scalar::all(0.0))?;
    {
        let dst = img.data_bytes_mut()?;
        for y in 0..height as usize {
            let row = &data[y * stride..y * stride + width as usize];
            dst[y * width as usize..(y + 1) * width as usize].copy_from_slice(row);
        }
    }
    let pattern = Size::new(board.inner_corners[0] as i32, board.inner_corners[1] as i32);
    let mut corners = Vector::<Point2f>::new();
    let flags =
        opencv::calib3d::CALIB_CB_ADAPTIVE_THRESH | opencv::calib3d::CALIB_CB_NORMALIZE_IMAGE;
    if !opencv::calib3d::find_chessboard_corners(&img, pattern, &mut corners, flags)? {
        return Ok(None);
    }
    let criteria = TermCriteria::new(
        core::TermCriteria_Type::COUNT as i32 | core::TermCriteria_Type::EPS as i32,
        50,
        1e-3,
    )?;
    opencv::imgproc::corner_sub_pix(
        &img,
        &mut corners,
        Size::new(5, 5),
        Size::new(-1, -1),
        criteria,
    )?;
    if corners.len() != board.corner_count() {
        return Ok(None);
    }
    Ok(Some(
        corners
            .iter()
            .map(|p| [f64::from(p.x), f64::from(p.y)])
            .collect(),
    ))
}
