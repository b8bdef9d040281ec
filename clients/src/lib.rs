//! The client side of tidyarm's services, written once and used by the supervisor, the
//! simulation harness, the tests and the tools (DESIGN.md §2 `clients/`):
//!
//! * [`procgroup`] — child processes that die with their owner (launchers and tests only; no
//!   production process starts another).

pub mod procgroup;
