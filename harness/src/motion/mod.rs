//! Motion tools on the simulated cell, over the supervisor's motion planning
//! (`supervisor::motion`: planner, sequence geometry, executor interface):
//!
//! * [`mod@bench`] — `tidyarm-sim motion-bench`: the thesis's motion sequence (Table 4.1) over
//!   imagined blocks ([`sequence`], laid out by [`layout`]), live or as a dry run;
//! * [`showcase`] — `tidyarm-sim showcase`: start → above the tray → start, tracking error
//!   against the plan and the servo's cycle statistics (the second half of `scripts/demo`);
//! * [`live`] — the executor both use: a simulated cell and the one motion client.

pub mod bench;
pub mod layout;
pub mod live;
pub mod sequence;
pub mod showcase;
