//! Everything two or more tidyarm processes must agree on: payload types, service names and their
//! openers, units, codecs and the robot/cell model.

pub mod camera;
pub mod clock;
pub mod frame;
pub mod fri;
pub mod grasp;
pub mod ipc;
pub mod kinematics;
pub mod motion;
pub mod pg70;
pub mod place;
pub mod provenance;
pub mod services;
pub mod state;
pub mod stop;
pub mod supervisor;
pub mod text;
pub mod trajectory;
