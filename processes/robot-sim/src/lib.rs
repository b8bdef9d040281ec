pub mod cell;
pub mod gripper;
pub mod judge;
pub mod krc;
pub mod person;
pub mod render;
pub mod scene;
pub mod truth;
