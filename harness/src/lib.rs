//! `tidyarm-sim`: the simulated cell and every simulator-only tool (DESIGN.md §2 `harness/`).
//! Production crates never depend on this crate or on `robot-sim` (`scripts/check-deps`).
//!
//! * [`eval`] — `tidyarm-sim eval-grasp`: a grasp method against the simulator's renderer, judge
//!   and oracle;
//! * [`mod@bench`] — `tidyarm-sim bench-grasp`: single-threaded planning time, the `planner/grasp`
//!   round trip and the Python peer of the thesis pipeline;
//! * [`motion`] — `tidyarm-sim motion-bench` (the thesis's motion sequence, live on a simulated
//!   cell or as a dry run) and `tidyarm-sim showcase` (the trajectory showcase of `scripts/demo`);
//! * [`faults`] — `tidyarm-sim fault-matrix`: process-level faults on the simulated cell and
//!   what it survived;
//! * [`run`] — `tidyarm-sim run`: the supervisor attached to a simulated cell, one run, its
//!   report;
//! * [`cell`] — the simulated cell: robot-sim and the production processes, each started with
//!   its systemd unit's arguments; `tidyarm-sim cell` runs one until SIGINT/SIGTERM.

pub mod bench;
pub mod calibrate_cell;
pub mod calibration;
pub mod cell;
pub mod eval;
pub mod faults;
pub mod motion;
pub mod recorded;
pub mod run;
