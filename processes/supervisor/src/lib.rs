//! tidyarm supervisor: the application state machine, motion planning (IK, paths, timing),
//! the gripper driver and the run report. `main.rs` is a thin CLI over this library.

#![allow(clippy::needless_range_loop)] // joint-indexed numeric code reads better with indices
#![allow(clippy::too_many_arguments)]

pub mod app;
pub mod demo;
pub mod gripper;
pub mod motion;
