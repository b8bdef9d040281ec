//! `[grasp]`: the grasp planner (thesis §2.3, DESIGN.md §6 steps 1–2, issue 4).
//!
//! Object modelling (adaptive threshold, CLOSE, contours), both probabilistic-Hough parameter sets
//! of the thesis, pairing tolerances, and the `improved` method's scoring knobs. The gripper's
//! geometry, force and assumed friction (`gripper.friction_assumed`) come from `[gripper]`, the
//! clearances from `[judge]`, the camera from `[camera]`, the table from `[cell]`.

use serde::{Deserialize, Serialize};

use crate::validate::Checker;

/// One parameter set of OpenCV `HoughLinesP` (thesis §2.4.1: l_step, θ_step, φ_min, l_min, l_gap;
/// the allowed ranges are the thesis's Table 2.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoughParams {
    /// Distance resolution l_step (pixels).
    pub rho_px: f64,
    /// Angle resolution θ_step (degrees).
    pub theta_deg: f64,
    /// Accumulator threshold φ_min (votes).
    pub threshold: i32,
    /// Minimum segment length l_min (pixels).
    pub min_line_length_px: f64,
    /// Maximum gap l_gap inside a segment (pixels).
    pub max_line_gap_px: f64,
}

impl HoughParams {
    /// The thesis's set for small objects: (1 px, 3°, 36, 15 px, 6 px).
    pub const THESIS_SMALL: HoughParams = HoughParams {
        rho_px: 1.0,
        theta_deg: 3.0,
        threshold: 36,
        min_line_length_px: 15.0,
        max_line_gap_px: 6.0,
    };
    /// The thesis's set for large objects: (1 px, 1°, 50, 30 px, 7 px).
    pub const THESIS_LARGE: HoughParams = HoughParams {
        rho_px: 1.0,
        theta_deg: 1.0,
        threshold: 50,
        min_line_length_px: 30.0,
        max_line_gap_px: 7.0,
    };

    fn check(&self, c: &mut Checker<'_>) {
        c.range("rho_px", self.rho_px, 0.5, 2.5);
        c.range("theta_deg", self.theta_deg, 1.0, 10.0);
        c.range_int("threshold", self.threshold as i64, 1, 120);
        c.range("min_line_length_px", self.min_line_length_px, 10.0, 140.0);
        c.range("max_line_gap_px", self.max_line_gap_px, 0.0, 10.0);
    }
}

/// Grasp planner settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraspConfig {
    /// Adaptive mean threshold block size (odd, pixels); thesis 5.
    pub threshold_block_px: u32,
    /// Offset C subtracted from the local mean (grey levels, > 0; grasp-judge.md §3.1).
    pub threshold_offset: f64,
    /// Morphological CLOSE kernel size (odd, pixels); thesis 5.
    pub close_kernel_px: u32,
    /// Contours enclosing fewer square pixels than this are texture or noise, not objects.
    pub min_object_area_px: f64,
    /// Contours enclosing more than this share of the image are the table, not an object.
    pub max_object_area_frac: f64,
    /// Objects closer than this to the image border count as touching it (pixels).
    pub border_margin_px: f64,
    /// Thesis parameter set for small objects.
    pub hough_small: HoughParams,
    /// Thesis parameter set for large objects.
    pub hough_large: HoughParams,
    /// Two segments are parallel when their directions differ by at most this (degrees).
    pub parallel_tol_deg: f64,
    /// Two segments closer than this on the table are one edge, not a pair (metres).
    pub min_pair_distance_m: f64,
    /// Improved method: 1σ positioning error the grasp should survive (metres).
    pub sigma_position_m: f64,
    /// Improved method: 1σ yaw error the grasp should survive (radians).
    pub sigma_yaw_rad: f64,
    /// Improved method: the mass assumed for an unknown object in the torsion check (kg); with
    /// a density below, the most it assumes.
    pub conservative_mass_kg: f64,
    /// Improved method: density assumed for an object of known footprint and height (kg/m³):
    /// its mass is taken as footprint area × height × this, at most `conservative_mass_kg`.
    /// 0 = always `conservative_mass_kg`.
    pub conservative_density_kg_m3: f64,
    /// Improved method: how far the true centre of mass may be from the silhouette centroid (m).
    pub com_uncertainty_m: f64,
    /// Improved method: outline points this close to the extreme along the closing direction
    /// count as touching the jaw face (metres): the estimated outline's own uncertainty, about a
    /// pixel at the working distance. Below it a hair of the outline makes a line contact a
    /// vertex; far above it a tapered edge passes for a line.
    pub contact_tolerance_m: f64,
    /// Improved method: object height assumed when no second frame gives one (metres, 0 = none).
    pub prior_height_m: f64,
    /// Camera displacement between the two frames used for height from parallax (metres).
    pub stereo_baseline_m: f64,
    /// Number of ranked candidates reported per object.
    pub top_k: u32,
    /// Improved method: the calibrated light position in the table frame (metres); a cast shadow
    /// lies on the side of an object away from it. z ≤ 0 = unknown.
    pub light_pos_m: [f64; 3],
    /// Improved method: an object whose best grasp has a predicted p_success below this has no
    /// plan (the reason says so): how infeasible objects are rejected.
    pub min_p_success: f64,
}

impl Default for GraspConfig {
    fn default() -> Self {
        Self {
            threshold_block_px: 5,
            threshold_offset: 7.0,
            close_kernel_px: 5,
            min_object_area_px: 120.0,
            max_object_area_frac: 0.5,
            border_margin_px: 3.0,
            hough_small: HoughParams::THESIS_SMALL,
            hough_large: HoughParams::THESIS_LARGE,
            parallel_tol_deg: 3.0,
            min_pair_distance_m: 0.003,
            sigma_position_m: 0.002,
            sigma_yaw_rad: 2.0_f64.to_radians(),
            conservative_mass_kg: 0.15,
            conservative_density_kg_m3: 0.0,
            com_uncertainty_m: 0.005,
            contact_tolerance_m: 0.0009,
            prior_height_m: 0.0,
            stereo_baseline_m: 0.05,
            top_k: 5,
            light_pos_m: [0.0, 0.0, 0.0],
            min_p_success: 0.5,
        }
    }
}

impl GraspConfig {
    pub(crate) fn validate(&self, c: &mut Checker<'_>) {
        let b = self.threshold_block_px;
        if !(3..=31).contains(&b) || b.is_multiple_of(2) {
            c.fail(
                "threshold_block_px",
                format!("{b} is not allowed; allowed odd 3 ..= 31"),
            );
        }
        c.range_open_low("threshold_offset", self.threshold_offset, 0.0, 64.0);
        let k = self.close_kernel_px;
        if !(1..=31).contains(&k) || k.is_multiple_of(2) {
            c.fail(
                "close_kernel_px",
                format!("{k} is not allowed; allowed odd 1 ..= 31"),
            );
        }
        c.range(
            "min_object_area_px",
            self.min_object_area_px,
            0.0,
            100_000.0,
        );
        c.range_open_low("max_object_area_frac", self.max_object_area_frac, 0.0, 1.0);
        c.range("border_margin_px", self.border_margin_px, 0.0, 100.0);
        self.hough_small.check(&mut c.nested("hough_small"));
        self.hough_large.check(&mut c.nested("hough_large"));
        c.range("parallel_tol_deg", self.parallel_tol_deg, 0.0, 20.0);
        c.range("min_pair_distance_m", self.min_pair_distance_m, 0.0, 0.05);
        c.range("sigma_position_m", self.sigma_position_m, 0.0, 0.02);
        c.range("sigma_yaw_rad", self.sigma_yaw_rad, 0.0, 0.2);
        c.range_open_low("conservative_mass_kg", self.conservative_mass_kg, 0.0, 5.0);
        c.range(
            "conservative_density_kg_m3",
            self.conservative_density_kg_m3,
            0.0,
            25_000.0,
        );
        c.range("com_uncertainty_m", self.com_uncertainty_m, 0.0, 0.05);
        c.range("contact_tolerance_m", self.contact_tolerance_m, 0.0, 0.005);
        c.range("prior_height_m", self.prior_height_m, 0.0, 0.3);
        c.range_open_low("stereo_baseline_m", self.stereo_baseline_m, 0.0, 0.3);
        c.range_int("top_k", self.top_k as i64, 1, 32);
        for (i, v) in self.light_pos_m.iter().enumerate() {
            c.range(&format!("light_pos_m[{i}]"), *v, -10.0, 10.0);
        }
        c.range("min_p_success", self.min_p_success, 0.0, 1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_hough_names_key() {
        let mut issues = Vec::new();
        GraspConfig::default().validate(&mut Checker::new(&mut issues, "grasp"));
        assert!(issues.is_empty(), "{issues:?}");
        let mut g = GraspConfig::default();
        g.hough_small.threshold = 0;
        g.threshold_block_px = 4;
        g.validate(&mut Checker::new(&mut issues, "grasp"));
        let keys: Vec<_> = issues.iter().map(|i| i.key.as_str()).collect();
        assert!(keys.contains(&"grasp.hough_small.threshold"), "{keys:?}");
        assert!(keys.contains(&"grasp.threshold_block_px"), "{keys:?}");
    }
}
