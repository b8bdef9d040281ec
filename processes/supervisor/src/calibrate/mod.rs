//! Commissioning a cell (issue 16 §2): camera and hand-eye calibration against a chessboard
//! lying on the table, with OpenCV's calib3d.
//!
//! The flow, the same on a real cell and on the simulated one:
//! 1. [`poses::plan_poses`] chooses diverse, reachable views above where the board is said to lie;
//! 2. at each, a frame is captured and [`board::detect_corners`] finds the inner corners,
//!    [`poses::orient_corners`] puts them in the board's order (OpenCV may start at either end);
//! 3. [`solve::calibrate`] fits the intrinsics and distortion, then the hand-eye transform by
//!    three methods (chosen by residual), then the board's pose, and so the table plane
//!    ([`solve::table_from_board`]); it refuses data that cannot constrain the answer.

pub mod board;
pub mod output;
pub mod poses;
pub mod run;
pub mod solve;
pub mod touch;
pub mod touch_run;
pub mod tray;

pub use board::{Board, detect_corners};
pub use output::{calibration_toml, write_corner_picture};
pub use poses::{CalibrationPose, PoseOptions, orient_corners, plan_poses, predict_corners};
pub use solve::{Acceptance, Calibration, Intrinsics, Refusal, View, calibrate, table_from_board};
#[cfg(test)]
mod tests;
