//! `tidyarm-sim`: the simulated cell and every simulator-only tool (DESIGN.md §2 `harness/`).
//! Production crates never depend on this crate or on `robot-sim` (`scripts/check-deps`).
//!
//! * [`eval`] — `tidyarm-sim eval-grasp`: a grasp method against the simulator's renderer, judge
//!   and oracle;
//! * [`bench`] — `tidyarm-sim bench-grasp`: single-threaded planning time, the `planner/grasp`
//!   round trip and the Python peer of the thesis pipeline.

pub mod bench;
pub mod eval;
