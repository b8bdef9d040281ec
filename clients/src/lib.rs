//! The client side of tidyarm's services, written once and used by the supervisor, the
//! simulation harness, the tests and the tools (DESIGN.md §2 `clients/`):
//!
//! * [`motion`] — [`motion::MotionClient`]: robot state, motion commands, ids, keep-alives with a
//!   short lease, the lockstep clock.
//! * [`procgroup`] — child processes that die with their owner (launchers and tests only; no
//!   production process starts another).

pub mod motion;
pub mod procgroup;
