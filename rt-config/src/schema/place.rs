//! `[place]`: the placement planner (thesis §3.3, packing.md).

use serde::{Deserialize, Serialize};

use crate::validate::Checker;

/// Placement planner settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlaceConfig {
    /// Method name (`best` = the recommended method for the clearance model).
    pub method: String,
    /// Jaw clearance model: `inflate` or `grip-axis`.
    pub clearance: String,
    /// What the cell does with an object that fits nowhere on the tray: `skip` (it goes
    /// elsewhere and later objects are still tried) or `stop` (the tray is closed). `best`
    /// resolves to the method tuned for this mode.
    pub mode: String,
    /// Room the cell keeps beside each box along its grip axis beyond one finger thickness,
    /// so the open jaws can regrasp it (release slack, placement error, the judge's neighbour
    /// clearance), m. The packing benchmark takes its gap from the command line instead.
    pub regrasp_margin_m: f64,
}

impl Default for PlaceConfig {
    fn default() -> Self {
        Self {
            method: "best".into(),
            clearance: "grip-axis".into(),
            mode: "skip".into(),
            regrasp_margin_m: 0.008,
        }
    }
}

impl PlaceConfig {
    pub(crate) fn validate(&self, c: &mut Checker<'_>) {
        c.range("regrasp_margin_m", self.regrasp_margin_m, 0.0, 0.05);
        if !matches!(self.mode.as_str(), "skip" | "stop") {
            c.fail(
                "mode",
                format!("{:?} is not allowed; allowed: skip, stop", self.mode),
            );
        }
        if !matches!(self.clearance.as_str(), "inflate" | "grip-axis") {
            c.fail(
                "clearance",
                format!(
                    "{:?} is not allowed; allowed: inflate, grip-axis",
                    self.clearance
                ),
            );
        }
    }
}
