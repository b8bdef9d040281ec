//! Motion planning for the LBR4 (DESIGN.md §6.4): closed-form inverse kinematics with a fixed
//! global configuration and a continuous arm angle ([`ik`]), a damped-least-squares solver for
//! comparison ([`dls`]), blended Cartesian paths ([`path`]), time-optimal time parametrisation
//! ([`timing`]), the cell collision model ([`collision`]), conversion into servo commands
//! ([`commands`]), the sequence geometry and guarded approaches ([`sequence`]), the planner and
//! geometry of a config ([`setup`]), the executor interface ([`execute`]) and the IK benchmark
//! ([`ikbench`]). The motion benchmark and the trajectory showcase, which need a simulated cell,
//! are the harness's (`tidyarm-sim motion-bench`, `tidyarm-sim showcase`).

pub mod collision;
pub mod commands;
pub mod dls;
pub mod execute;
pub mod ik;
pub mod ikbench;
pub mod path;
pub mod plan;
pub mod sequence;
pub mod setup;
pub mod timing;
