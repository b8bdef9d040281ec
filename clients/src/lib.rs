//! The client side of tidyarm's services, written once and used by the supervisor, the
//! simulation harness, the tests and the tools (DESIGN.md §2 `clients/`):
//!
//! * [`motion`] — [`motion::MotionClient`]: robot state, motion commands, ids, keep-alives with a
//!   short lease, the lockstep clock.
//! * [`stop`] — [`stop::StopClient`]: `Stop`, `Hold`, `AckFaults` on `robot/stop`.
//! * [`planner`] — [`planner::PlannerClient`]: grasp and place requests with robot-time timeouts
//!   and a typed `FrameGone`.
//! * [`gripper`] — [`gripper::Gripper`]: the PG70 on its serial line (a real port or robot-sim's
//!   PTY), non-blocking and blocking layers.
//! * [`procgroup`] — child processes that die with their owner (launchers and tests only; no
//!   production process starts another).

pub mod gripper;
pub mod motion;
pub mod planner;
pub mod procgroup;
pub mod stop;
