//! The scenario TOML as written (issue 3 §1). Every table refuses unknown keys so a typo is an
//! error naming the key, not a silently ignored setting.

use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    pub scene: SceneSection,
    #[serde(default)]
    pub object: Vec<ObjectSection>,
    /// A calibration target lying on the table (`supervisor calibrate camera`).
    #[serde(default)]
    pub target: Option<TargetSection>,
}

/// `[target]`: a printed chessboard lying flat on the table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSection {
    /// Only `"chessboard"`.
    pub kind: String,
    /// Inner corners along the board's x and y (OpenCV's pattern size).
    pub inner_corners: [u32; 2],
    /// Side of one square (m).
    pub square_m: f64,
    /// Where the board's centre lies on the table (table frame, m).
    #[serde(default)]
    pub center_m: [f64; 2],
    /// The board's turn about the table normal (rad).
    #[serde(default)]
    pub yaw_rad: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneSection {
    #[serde(default)]
    pub seed: u64,
    /// Free text shown in reports.
    #[serde(default)]
    pub description: Option<String>,
    #[serde(default)]
    pub table_texture: Option<String>,
    #[serde(default)]
    pub table_albedo: Option<f64>,
    #[serde(default)]
    pub light: Option<LightSection>,
    #[serde(default)]
    pub effects: Option<EffectsSection>,
    #[serde(default)]
    pub random_poses: bool,
    #[serde(default)]
    pub allow_border: bool,
    /// Smallest free gap between randomly placed objects (m).
    #[serde(default)]
    pub min_gap_m: Option<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightSection {
    #[serde(default)]
    pub pos_m: Option<[f64; 3]>,
    #[serde(default)]
    pub radius_m: Option<f64>,
    #[serde(default)]
    pub intensity: Option<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EffectsSection {
    pub shading: Option<bool>,
    pub shadows: Option<bool>,
    pub specular: Option<bool>,
    pub vignetting: Option<bool>,
    pub texture: Option<bool>,
    pub noise: Option<bool>,
    pub gamma: Option<bool>,
    pub distortion: Option<bool>,
    pub blur_px: Option<f64>,
    pub auto_exposure: Option<bool>,
    pub motion_blur_px: Option<f64>,
    pub motion_blur_dir_rad: Option<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSection {
    pub name: String,
    pub shape: ShapeSection,
    pub height_m: f64,
    pub mass_kg: f64,
    #[serde(default)]
    pub com_offset_m: Option<[f64; 2]>,
    #[serde(default)]
    pub friction: Option<f64>,
    #[serde(default)]
    pub albedo: Option<f64>,
    #[serde(default)]
    pub specular: Option<f64>,
    /// Blinn–Phong exponent (default 60).
    #[serde(default)]
    pub shininess: Option<f64>,
    #[serde(default)]
    pub texture: Option<String>,
    /// `flat` (default), `cylinder` (the top is shaded as a cylinder lying along object x:
    /// flashlight, pen, giving specular stripes along the axis) or `dome` (shaded as a cap over
    /// the bounding box: a highlight spot).
    #[serde(default)]
    pub top_profile: Option<String>,
    /// How a random pose is drawn: `free` (default: fully in view, apart from the others),
    /// `touching` (against an object placed before it) or `border` (across the image border,
    /// its centroid in view).
    #[serde(default)]
    pub placement: Option<String>,
    #[serde(default)]
    pub pose: Option<PoseSection>,
    /// Free text (where the dimensions come from).
    #[serde(default)]
    pub note: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapeSection {
    pub kind: String,
    #[serde(default)]
    pub size_m: Option<[f64; 2]>,
    #[serde(default)]
    pub points_m: Option<Vec<[f64; 2]>>,
    /// Holes of a `polygon` (each a simple ring inside the outline).
    #[serde(default)]
    pub holes_m: Option<Vec<Vec<[f64; 2]>>>,
    #[serde(default)]
    pub radius_m: Option<f64>,
    #[serde(default)]
    pub segments: Option<u32>,
    #[serde(default)]
    pub png: Option<String>,
    #[serde(default)]
    pub length_m: Option<f64>,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSection {
    pub x_m: f64,
    pub y_m: f64,
    #[serde(default)]
    pub yaw_rad: f64,
}
