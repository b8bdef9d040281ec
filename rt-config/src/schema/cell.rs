//! `[cell]`: where things are. Everything in the robot base frame unless the name says otherwise
//! (DESIGN.md §8).

use serde::{Deserialize, Serialize};
use shared_types::kinematics::{JOINTS, Q_MAX_RAD, Q_MIN_RAD};

use super::common::Pose;
use crate::validate::Checker;

/// The cell geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CellConfig {
    /// Mounting of the robot base in the world.
    #[serde(rename = "T_world_base")]
    pub t_world_base: Pose,
    /// Tool centre point (between the jaw tips) in flange coordinates.
    #[serde(rename = "T_flange_tool")]
    pub t_flange_tool: Pose,
    /// The start configuration: the wrist camera looks down on the pickup table.
    pub start_q_rad: [f64; JOINTS],
    /// The pickup table.
    pub table: TableConfig,
    /// The tray.
    pub tray: TrayConfig,
    /// The pose at which an object is presented to the person (tool frame in base coordinates).
    #[serde(rename = "T_base_handover")]
    pub t_base_handover: Pose,
    /// Radius of the cylinder around base z that the arm's links and the held object must keep
    /// clear of below `base_column_height_m` (the robot's own base and its stand).
    pub base_column_radius_m: f64,
    /// Height of that cylinder above the base frame.
    pub base_column_height_m: f64,
}

/// The pickup table (DESIGN.md §8 table frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TableConfig {
    /// Table frame in base coordinates: z up, origin where the start pose's optical axis meets
    /// the table surface, x roughly along image right.
    #[serde(rename = "T_base_table")]
    pub t_base_table: Pose,
    /// Extent of the table surface in its own frame: [x_min, x_max, y_min, y_max].
    pub extent_m: [f64; 4],
    /// Grey level of the table surface, 0..1.
    pub albedo: f64,
}

/// The tray (DESIGN.md §8 tray frame: origin at its minimum corner, x along the long side).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrayConfig {
    /// Tray frame (minimum corner of the floor) in base coordinates.
    #[serde(rename = "T_base_tray")]
    pub t_base_tray: Pose,
    /// Inner floor size: x (long side) and y.
    pub size_m: [f64; 2],
    /// Height of the tray's rim above its floor.
    pub rim_height_m: f64,
    /// Whether the rim needs jaw clearance (packing `--tray-rim`).
    pub rim: bool,
    /// Height of the TCP above the tray floor for transfers over the tray.
    pub travel_height_m: f64,
    /// Grey level of the tray floor, 0..1 (the simulator renders it so; `supervisor calibrate
    /// touch` finds the tray in a frame by its contrast with what it stands on).
    pub albedo: f64,
}

impl Default for CellConfig {
    fn default() -> Self {
        Self {
            t_world_base: Pose::IDENTITY,
            t_flange_tool: Pose::new([0.0, 0.0, 0.175], [0.0; 3]),
            start_q_rad: [
                0.452785, -0.398748, 0.044427, 1.380649, -0.017626, -1.362579, 0.497375,
            ],
            table: TableConfig::default(),
            tray: TrayConfig::default(),
            t_base_handover: Pose::new([0.45, -0.25, 0.30], [0.0, core::f64::consts::PI, 0.0]),
            base_column_radius_m: 0.12,
            base_column_height_m: 0.31,
        }
    }
}

impl Default for TableConfig {
    fn default() -> Self {
        Self {
            t_base_table: Pose::new([0.55, 0.25, 0.0], [0.0; 3]),
            extent_m: [-0.30, 0.30, -0.25, 0.25],
            albedo: 0.7,
        }
    }
}

impl Default for TrayConfig {
    fn default() -> Self {
        Self {
            t_base_tray: Pose::new([0.15, -0.55, 0.005], [0.0; 3]),
            size_m: [0.300, 0.188],
            rim_height_m: 0.02,
            rim: false,
            travel_height_m: 0.15,
            albedo: 0.92,
        }
    }
}

impl CellConfig {
    pub(crate) fn validate(&self, c: &mut Checker<'_>) {
        self.t_world_base.check(c, "T_world_base", 10.0);
        self.t_flange_tool.check(c, "T_flange_tool", 0.5);
        self.t_base_handover.check(c, "T_base_handover", 1.2);
        for i in 0..JOINTS {
            c.range(
                &format!("start_q_rad[{i}]"),
                self.start_q_rad[i],
                Q_MIN_RAD[i],
                Q_MAX_RAD[i],
            );
        }
        {
            let mut t = c.nested("table");
            self.table.t_base_table.check(&mut t, "T_base_table", 1.5);
            let e = self.table.extent_m;
            t.finite("extent_m", &e);
            if !(e[0] < 0.0 && e[1] > 0.0 && e[2] < 0.0 && e[3] > 0.0) {
                t.fail(
                    "extent_m",
                    "must be [x_min < 0, x_max > 0, y_min < 0, y_max > 0] around the table origin",
                );
            }
            t.range("albedo", self.table.albedo, 0.0, 1.0);
        }
        let mut t = c.nested("tray");
        self.tray.t_base_tray.check(&mut t, "T_base_tray", 1.5);
        t.range_open_low("size_m[0]", self.tray.size_m[0], 0.0, 2.0);
        t.range_open_low("size_m[1]", self.tray.size_m[1], 0.0, 2.0);
        t.range("rim_height_m", self.tray.rim_height_m, 0.0, 0.3);
        t.range_open_low("travel_height_m", self.tray.travel_height_m, 0.0, 1.0);
        t.range("albedo", self.tray.albedo, 0.0, 1.0);
        c.range("base_column_radius_m", self.base_column_radius_m, 0.0, 0.5);
        c.range("base_column_height_m", self.base_column_height_m, 0.0, 1.5);
    }
}
