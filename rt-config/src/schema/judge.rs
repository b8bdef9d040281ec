//! `[judge]`: the simulator's grasp-success criterion (grasp-judge.md §5).

use serde::{Deserialize, Serialize};

use crate::validate::Checker;

/// Judge settings; the semantics are fixed (issue: simulated cell §5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JudgeConfig {
    /// Clearance added around the object when the jaws approach.
    pub clearance_m: f64,
    /// Objects lower than this are `TOO_FLAT`.
    pub min_object_height_m: f64,
    /// Grasp height z_g = min(h − this, finger length): the fingertips stay this far above the table.
    pub grasp_height_margin_m: f64,
    /// Pad radius for vertex contacts (r_eff when the contact is shorter than `min_line_contact_m`).
    pub pad_radius_m: f64,
    /// Contacts shorter than this along the jaw count as vertex contacts.
    pub min_line_contact_m: f64,
    /// An object edge within this angle of the jaw face is an edge (line) contact.
    pub edge_parallel_tol_rad: f64,
    /// Gravitational acceleration.
    pub gravity_mps2: f64,
    /// Monte-Carlo trials of the robust judge.
    pub trials: u32,
    /// Positioning error σ of the robust judge (per axis).
    pub sigma_xy_m: f64,
    /// Yaw error σ of the robust judge.
    pub sigma_yaw_rad: f64,
    /// Robust judge: μ ~ U(friction_min, friction_max) per trial (grasp-judge.md §5.2).
    pub friction_min: f64,
    /// Upper end of the friction range.
    pub friction_max: f64,
    /// Robust judge, for an object whose scenario gives its friction μ_obj: μ ~ μ_obj × U(1 − r,
    /// 1 + r) per trial instead (grasp-judge.md §5.2).
    pub friction_jitter_rel: f64,
    /// Robust judge: mass × U(1 − r, 1 + r).
    pub mass_jitter_rel: f64,
    /// Robust judge: centre of mass + U(−j, j) per axis.
    pub com_jitter_m: f64,
    /// Seed of the robust judge (combined with the scene seed and the object name).
    pub seed: u64,
    /// Oracle sweep: yaw step (§5.1 step 8: 1°).
    pub oracle_yaw_step_rad: f64,
    /// Oracle sweep: offset step along the jaw (1 mm).
    pub oracle_offset_step_m: f64,
    /// Oracle: how many of the best-margin feasible grasps get the robust check.
    pub oracle_candidates: u32,
}

impl Default for JudgeConfig {
    fn default() -> Self {
        Self {
            clearance_m: 0.005,
            min_object_height_m: 0.005,
            grasp_height_margin_m: 0.002,
            pad_radius_m: 0.0015,
            min_line_contact_m: 0.002,
            edge_parallel_tol_rad: 0.026,
            gravity_mps2: 9.81,
            trials: 200,
            sigma_xy_m: 0.002,
            sigma_yaw_rad: 0.0349,
            friction_min: 0.25,
            friction_max: 0.5,
            friction_jitter_rel: 0.2,
            mass_jitter_rel: 0.2,
            com_jitter_m: 0.005,
            seed: 1,
            oracle_yaw_step_rad: std::f64::consts::PI / 180.0,
            oracle_offset_step_m: 0.001,
            oracle_candidates: 8,
        }
    }
}

impl JudgeConfig {
    pub(crate) fn validate(&self, c: &mut Checker<'_>) {
        c.range("clearance_m", self.clearance_m, 0.0, 0.05);
        c.range("min_object_height_m", self.min_object_height_m, 0.0, 0.1);
        c.range(
            "grasp_height_margin_m",
            self.grasp_height_margin_m,
            0.0,
            0.05,
        );
        c.range("pad_radius_m", self.pad_radius_m, 0.0, 0.02);
        c.range("min_line_contact_m", self.min_line_contact_m, 0.0, 0.05);
        c.range(
            "edge_parallel_tol_rad",
            self.edge_parallel_tol_rad,
            0.0,
            0.2,
        );
        c.range_open_low("gravity_mps2", self.gravity_mps2, 0.0, 20.0);
        c.range_int("trials", self.trials as i64, 1, 100_000);
        c.range("sigma_xy_m", self.sigma_xy_m, 0.0, 0.05);
        c.range("sigma_yaw_rad", self.sigma_yaw_rad, 0.0, 0.5);
        c.range_open_low("friction_min", self.friction_min, 0.0, 2.0);
        c.range("friction_max", self.friction_max, self.friction_min, 2.0);
        c.range("friction_jitter_rel", self.friction_jitter_rel, 0.0, 0.9);
        c.range("mass_jitter_rel", self.mass_jitter_rel, 0.0, 0.9);
        c.range("com_jitter_m", self.com_jitter_m, 0.0, 0.05);
        c.range_open_low("oracle_yaw_step_rad", self.oracle_yaw_step_rad, 0.0, 0.2);
        c.range_open_low("oracle_offset_step_m", self.oracle_offset_step_m, 0.0, 0.02);
        c.range_int("oracle_candidates", self.oracle_candidates as i64, 1, 100);
    }
}
