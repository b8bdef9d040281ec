//! Grasp planning (thesis §2.3.2, DESIGN.md §6 step 2, issue 4): the `thesis` baseline and the
//! `improved` method, both from the same object models.

pub mod candidates;
pub mod cli;
pub mod footprint;
pub mod geom;
pub mod model;
pub mod object;
pub mod plan;
pub mod quality;
pub mod refine;
pub mod segments;
pub mod select;

pub use plan::{GraspPlan, Method, Params, plan};

/// The jaw model from the `[gripper]` and `[judge]` sections.
pub fn jaws_from_config(cfg: &rt_config::Config) -> quality::Jaws {
    let g = &cfg.gripper;
    quality::Jaws {
        max_opening_m: g.opening_max_m,
        pad_width_m: g.pad_width_m,
        finger_thickness_m: g.finger_thickness_m,
        finger_length_m: g.finger_length_m,
        force_n: g.grip_force_n,
        clearance_m: cfg.judge.clearance_m,
        min_height_m: cfg.judge.min_object_height_m,
        pad_radius_m: cfg.judge.pad_radius_m,
        friction_mu: g.friction_assumed,
    }
}

#[cfg(test)]
mod tests;
