//! Placement planning (thesis §3.3): online, robot-packable tray packing on a list of maximal
//! free rectangles, with jaw-clearance models, the thesis's objectives and corner heuristics,
//! reference rules, our own rules, an independent checker, the Bischoff–Ratcliff benchmark, the
//! object-model → box → placement → gripper-pose path, CLI handlers and the `planner/place` server.

pub mod bench;
pub mod br;
pub mod checker;
pub mod cli;
pub mod engine;
pub mod geom;
pub mod method;
pub mod model;
pub mod packer;
pub mod report;
pub mod service;
pub mod set;

pub use geom::{Axis, Rect};
pub use method::Method;
pub use packer::{Clearance, Grip, Packer, PackerConfig, Placed};

#[cfg(test)]
mod tests;
