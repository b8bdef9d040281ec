//! Vision: the calibrated camera over the table, frame loading, object modelling and overlays.

pub mod binarize;
pub mod camera;
pub mod discover;
#[cfg(test)]
mod equivalence;
pub mod hough;
pub mod image;
pub mod model;
pub mod overlay;
pub mod region;
pub mod synthetic;
