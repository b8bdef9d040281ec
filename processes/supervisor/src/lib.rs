//! tidyarm supervisor: the application state machine, motion planning (IK, paths, timing) and
//! the run report (the gripper client lives in `tidyarm-client`). `main.rs` is a thin CLI over
//! this library.

#![allow(clippy::needless_range_loop)] // joint-indexed numeric code reads better with indices
#![allow(clippy::too_many_arguments)]

pub mod app;
pub mod demo;
pub mod motion;

/// The PG70 gripper client (moved to `tidyarm-client`; re-exported under its old path).
pub use tidyarm_client::gripper;
