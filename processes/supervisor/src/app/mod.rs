//! The supervisor's application (DESIGN.md §1, thesis §4.1.3): the state machine that looks at
//! the table from the start pose, asks the planner for a grasp and a tray slot, grasps with a
//! guarded descent and the PG70, places with a guarded descent and opens 2 mm, returns to look
//! again, and once the table is clear (or the tray full) unpacks the tray object by object to
//! the handover pose, where it lets go when the person pulls. Every ledger record is journalled
//! before the robot acts on the next step.
//!
//! * [`machine`] — the state machine (states, entry actions, exits, robot-time timeouts);
//! * [`ports`] — the traits it talks to the world through;
//! * [`task`] — the task's geometry (grasp choice, placement model, every move);
//! * [`ledger`] — the tray ledger journal;
//! * [`report`] — the run report and its pictures;
//! * [`reach`] — the reachable part of the table in the start view, and its picture.

pub mod cell;
pub mod ledger;
pub mod machine;
pub mod ports;
pub mod reach;
pub mod report;
pub mod service;
pub mod task;
pub mod thumbnail;
