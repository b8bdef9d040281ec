//! Vision: the calibrated camera over the table, frame loading, object modelling and overlays.

pub mod camera;
pub mod image;
pub mod model;
pub mod overlay;
pub mod synthetic;
pub mod region;
