//! tidyarm supervisor: the application as a state machine attached to a running cell (`app`),
//! its operator command line (`ctl`), and motion planning (IK, paths, timing). The clients of the
//! services and the PG70 live in `tidyarm-client`. `main.rs` is a thin CLI over this library.

#![allow(clippy::needless_range_loop)] // joint-indexed numeric code reads better with indices
#![allow(clippy::too_many_arguments)]

pub mod app;
pub mod calibrate;
pub mod ctl;
pub mod jog;
pub mod motion;
pub mod web;
