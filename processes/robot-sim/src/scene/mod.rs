//! The simulated scene: objects on the pickup table, the light and the switchable camera effects,
//! loaded from a scenario TOML (issue 3 §1, DESIGN.md §8 for frames).
//!
//! Frames: every object's shape is given in its **object frame**; its [`Pose2`] (or, for an
//! object in the hand or tilted, [`Object::pose3`]) places that frame in the **table frame** (z up,
//! table surface at z = 0). Extruded objects occupy `shape × [0, height_m]` in the object frame.
//!
//! Typical use:
//! ```no_run
//! use robot_sim::scene::{LoadOptions, Scene};
//! let scene = Scene::load("scenarios/thesis/black-block.toml".as_ref(), &LoadOptions::default())?;
//! for o in &scene.objects {
//!     let poly = o.polygon_table();   // outer ring, CCW, table frame (m)
//!     let com = o.com_table();        // centre of mass [x, y, z] in the table frame
//!     println!("{} {} vertices, h {} m, com {:?}", o.name, poly.len(), o.height_m, com);
//! }
//! # Ok::<(), robot_sim::scene::SceneError>(())
//! ```

pub mod generate;
pub mod geom;
pub mod placement;
pub mod schema;
pub mod silhouette;

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// Table texture of the pickup surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableTexture {
    None,
    Wood,
    Gravel,
    Noise,
}

/// Texture printed on an object's top face.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectTexture {
    None,
    Stripes,
    Label,
    Noise,
}

/// How the top face is shaded (the geometry stays an extruded prism).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TopProfile {
    Flat,
    /// A cylinder lying along object x: the normal bends across object y.
    Cylinder,
    /// A cap over the bounding box: the normal bends across both axes.
    Dome,
}

/// How a random pose is drawn for an object (`placement` in the scenario).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Placement {
    /// Fully in view, at least `min_gap_m` from the others.
    #[default]
    Free,
    /// Against an object placed before it (a gap below 1 mm), in view, apart from the rest.
    Touching,
    /// Across the image border: its centroid in view, part of it outside.
    Border,
}

/// Point light (optionally a disc of `radius_m` for soft shadows), table frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    pub pos_m: [f64; 3],
    pub radius_m: f64,
    pub intensity: f64,
}

impl Default for Light {
    fn default() -> Self {
        Light {
            pos_m: [0.35, -0.25, 1.10],
            radius_m: 0.03,
            intensity: 1.0,
        }
    }
}

/// The photometric and lens effects of grasp-judge.md §4.2, each switchable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Effects {
    /// Lambertian shading with the off-axis light (off: every surface lit at full intensity).
    pub shading: bool,
    /// Soft cast shadows from the disc light.
    pub shadows: bool,
    /// Blinn–Phong highlights (clipped at 255).
    pub specular: bool,
    /// Lens fall-off towards the corners.
    pub vignetting: bool,
    /// Table and object-top textures.
    pub texture: bool,
    /// Sensor noise (shot + read noise, PRNU) before 8-bit quantisation.
    pub noise: bool,
    /// sRGB-like tone curve (γ ≈ 2.2) before quantisation.
    pub gamma: bool,
    /// Brown–Conrady lens distortion of the true camera.
    pub distortion: bool,
    /// Gaussian defocus blur σ in pixels (0 = off).
    pub blur_px: f64,
    /// Auto-exposure: scale the exposure so the frame's mean linear signal sits at the target
    /// (highlights clip, dark objects crush). Off by default (a fixed exposure).
    pub auto_exposure: bool,
    /// Motion blur: a line PSF of this length (pixels) along `motion_blur_dir_rad` (image x
    /// right, y down); 0 = off. The live `sim/frame` camera sets it from the arm's motion.
    pub motion_blur_px: f64,
    pub motion_blur_dir_rad: f64,
}

impl Effects {
    /// Every effect on (the scenario default).
    pub fn all() -> Self {
        Effects {
            shading: true,
            shadows: true,
            specular: true,
            vignetting: true,
            texture: true,
            noise: true,
            gamma: true,
            distortion: true,
            blur_px: 0.7,
            auto_exposure: false,
            motion_blur_px: 0.0,
            motion_blur_dir_rad: 0.0,
        }
    }
    /// Every effect off: flat albedo, pinhole camera, no noise.
    pub fn none() -> Self {
        Effects {
            shading: false,
            shadows: false,
            specular: false,
            vignetting: false,
            texture: false,
            noise: false,
            gamma: false,
            distortion: false,
            blur_px: 0.0,
            auto_exposure: false,
            motion_blur_px: 0.0,
            motion_blur_dir_rad: 0.0,
        }
    }
}

impl Default for Effects {
    fn default() -> Self {
        Self::all()
    }
}

/// Planar pose of an object frame on the table: translation and counter-clockwise yaw about
/// table z.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose2 {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
}

impl Pose2 {
    /// Object-frame point → table-frame point.
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        [
            self.x_m + c * p[0] - s * p[1],
            self.y_m + s * p[0] + c * p[1],
        ]
    }
    /// Table-frame point → object-frame point.
    pub fn inverse_apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        let d = [p[0] - self.x_m, p[1] - self.y_m];
        [c * d[0] + s * d[1], -s * d[0] + c * d[1]]
    }
    /// The same pose as a 3-D isometry (table ← object).
    pub fn to_isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.x_m, self.y_m, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw_rad),
        )
    }
}

/// The shape as the scenario wrote it (kept for reports); the geometry every consumer should use
/// is [`Object::outer_obj_m`] / [`Object::holes_obj_m`].
#[derive(Debug, Clone, PartialEq)]
pub enum ShapeSpec {
    Box { size_m: [f64; 2] },
    Polygon { points_m: Vec<[f64; 2]> },
    Circle { radius_m: f64, segments: u32 },
    Silhouette { png: PathBuf, length_m: f64 },
}

/// One extruded object on the table.
#[derive(Debug, Clone)]
pub struct Object {
    pub name: String,
    pub shape: ShapeSpec,
    /// Outer boundary in the object frame, counter-clockwise (m). Circles are regular polygons.
    pub outer_obj_m: Vec<[f64; 2]>,
    /// Holes in the object frame, clockwise (m).
    pub holes_obj_m: Vec<Vec<[f64; 2]>>,
    pub height_m: f64,
    pub mass_kg: f64,
    /// Centre of mass relative to the shape's area centroid, object frame (m).
    pub com_offset_m: [f64; 2],
    /// Pad-on-object Coulomb coefficient (0.4 when the scenario gives none).
    pub friction: f64,
    /// Whether the scenario gave `friction`.
    pub friction_given: bool,
    /// Grey of the top face and walls, 0..1.
    pub albedo: f64,
    /// Specular coefficient k_s, 0..1.
    pub specular: f64,
    /// Blinn–Phong exponent.
    pub shininess: f64,
    pub texture: ObjectTexture,
    pub top_profile: TopProfile,
    /// Resting pose on the table.
    pub pose: Pose2,
    /// A full 3-D pose (table ← object) that overrides `pose` while the object is lifted, held or
    /// tilted (set by the gripper/judge simulation); `None` = resting flat at `pose`.
    pub pose3: Option<Isometry3<f64>>,
    /// Whether the scenario gave the pose (false = drawn at random).
    pub pose_given: bool,
    /// How a random pose is drawn; `None` = the scenario did not say (the original drawing,
    /// which fails when no free pose exists, instead of falling back).
    pub placement: Option<Placement>,
    pub note: Option<String>,
}

impl Object {
    /// table ← object transform (3-D).
    pub fn table_from_object(&self) -> Isometry3<f64> {
        self.pose3.unwrap_or_else(|| self.pose.to_isometry())
    }
    /// Object-frame point → table frame (planar pose only; ignores `pose3`).
    pub fn to_table(&self, p: [f64; 2]) -> [f64; 2] {
        self.pose.apply(p)
    }
    /// Outer ring in the table frame (CCW, m), for the resting pose.
    pub fn polygon_table(&self) -> Vec<[f64; 2]> {
        self.outer_obj_m
            .iter()
            .map(|&p| self.pose.apply(p))
            .collect()
    }
    /// Holes in the table frame (CW, m), for the resting pose.
    pub fn holes_table(&self) -> Vec<Vec<[f64; 2]>> {
        self.holes_obj_m
            .iter()
            .map(|h| h.iter().map(|&p| self.pose.apply(p)).collect())
            .collect()
    }
    /// Area centroid of the shape (holes removed), object frame.
    pub fn centroid_obj(&self) -> [f64; 2] {
        geom::region_centroid(&self.outer_obj_m, &self.holes_obj_m)
    }
    /// Centre of mass in the object frame, `[x, y, z]` with z = h/2.
    pub fn com_obj(&self) -> [f64; 3] {
        let c = self.centroid_obj();
        [
            c[0] + self.com_offset_m[0],
            c[1] + self.com_offset_m[1],
            0.5 * self.height_m,
        ]
    }
    /// Centre of mass in the table frame `[x, y, z]` (honours `pose3`).
    pub fn com_table(&self) -> [f64; 3] {
        let c = self.com_obj();
        let p = self.table_from_object() * nalgebra::Point3::new(c[0], c[1], c[2]);
        [p.x, p.y, p.z]
    }
    /// Area of the top face (m²), holes removed.
    pub fn area_m2(&self) -> f64 {
        geom::signed_area(&self.outer_obj_m).abs()
            - self
                .holes_obj_m
                .iter()
                .map(|h| geom::signed_area(h).abs())
                .sum::<f64>()
    }
    /// Whether a table-frame point lies on the object's footprint (resting pose).
    pub fn contains_table_point(&self, p: [f64; 2]) -> bool {
        geom::point_in_region(
            self.pose.inverse_apply(p),
            &self.outer_obj_m,
            &self.holes_obj_m,
        )
    }
}

/// A loaded scenario.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The scenario file it came from.
    pub source: PathBuf,
    pub seed: u64,
    pub description: Option<String>,
    pub table_texture: TableTexture,
    pub table_albedo: f64,
    pub light: Light,
    pub effects: Effects,
    pub random_poses: bool,
    pub allow_border: bool,
    pub min_gap_m: f64,
    pub objects: Vec<Object>,
    /// A calibration target on the table, if the scenario has one.
    pub target: Option<Chessboard>,
}

/// A chessboard lying on the table: `inner_corners[0] × inner_corners[1]` inner corners, a
/// one-square white border around the squares. Board frame: origin at its first inner corner,
/// x along `inner_corners[0]`, z up (the table's normal), as OpenCV's object points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chessboard {
    pub inner_corners: [u32; 2],
    pub square_m: f64,
    /// The board's centre on the table (table frame).
    pub center_m: [f64; 2],
    pub yaw_rad: f64,
}

impl Chessboard {
    /// The board frame in table coordinates.
    pub fn t_table_board(&self) -> nalgebra::Isometry3<f64> {
        let half = [
            0.5 * (self.inner_corners[0] - 1) as f64 * self.square_m,
            0.5 * (self.inner_corners[1] - 1) as f64 * self.square_m,
        ];
        let rot = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw_rad);
        let origin = nalgebra::Vector3::new(self.center_m[0], self.center_m[1], 0.0)
            - rot * nalgebra::Vector3::new(half[0], half[1], 0.0);
        nalgebra::Isometry3::from_parts(origin.into(), rot)
    }

    /// The albedo at table point `(x, y)` when it is on the board (`None` off it): white border,
    /// black and white squares with a black one at the first corner's lower left.
    pub fn albedo_at(&self, x: f64, y: f64) -> Option<f64> {
        let p = self
            .t_table_board()
            .inverse_transform_point(&nalgebra::Point3::new(x, y, 0.0));
        let (u, v) = (p.x / self.square_m, p.y / self.square_m);
        // squares span −1 .. n along each axis (n = inner corners), the border one more
        let (nx, ny) = (self.inner_corners[0] as f64, self.inner_corners[1] as f64);
        if u < -2.0 || v < -2.0 || u >= nx + 1.0 || v >= ny + 1.0 {
            return None;
        }
        if u < -1.0 || v < -1.0 || u >= nx || v >= ny {
            return Some(WHITE);
        }
        let parity = (u.floor() as i64 + v.floor() as i64).rem_euclid(2);
        Some(if parity == 0 { WHITE } else { BLACK })
    }

    /// The inner corners in board coordinates, row by row (x fastest), as OpenCV returns them.
    pub fn object_points(&self) -> Vec<[f64; 3]> {
        let mut out = Vec::new();
        for j in 0..self.inner_corners[1] {
            for i in 0..self.inner_corners[0] {
                out.push([i as f64 * self.square_m, j as f64 * self.square_m, 0.0]);
            }
        }
        out
    }
}

const WHITE: f64 = 0.85;
const BLACK: f64 = 0.06;

impl Scene {
    /// Look an object up by name.
    pub fn object(&self, name: &str) -> Option<&Object> {
        self.objects.iter().find(|o| o.name == name)
    }
    /// Index of an object by name.
    pub fn object_index(&self, name: &str) -> Option<usize> {
        self.objects.iter().position(|o| o.name == name)
    }
}

/// The scene seed of trial `trial` of a scenario with seed `base` (its poses and frame noise in
/// `tidyarm-sim eval-grasp`, and in tests that rebuild one of its trials).
pub fn trial_seed(base: u64, trial: u32) -> u64 {
    let mut z = base ^ (u64::from(trial) + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Where the camera sees the table, used to draw random poses inside the view.
pub struct ViewRegion {
    /// Table-frame bounds `[xmin, ymin, xmax, ymax]` to sample positions from.
    pub bounds_table_m: [f64; 4],
    /// Whether a table-frame 3-D point is inside the image (with margin).
    pub contains: Box<dyn Fn([f64; 3]) -> bool + Send + Sync>,
}

impl std::fmt::Debug for ViewRegion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ViewRegion")
            .field("bounds_table_m", &self.bounds_table_m)
            .finish()
    }
}

/// How to load a scenario.
#[derive(Debug)]
pub struct LoadOptions {
    /// Dataset root (`datasets:` prefixes in `png` resolve under it). `None` = the
    /// `TIDYARM_DATASETS` environment variable, else `../shared/datasets` relative to the repo.
    pub datasets_root: Option<PathBuf>,
    /// Used when the scenario gives no `table_albedo`.
    pub default_table_albedo: f64,
    /// The camera's view for `random_poses`; `None` = a ±0.15 × ±0.11 m box around the table origin.
    pub view: Option<ViewRegion>,
    /// A seeded random layout: every object's pose is drawn from this seed (as `random_poses`
    /// draws them), the scenario's poses and `[scene] seed` are ignored.
    pub layout_seed: Option<u64>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            datasets_root: None,
            default_table_albedo: 0.7,
            view: None,
            layout_seed: None,
        }
    }
}

/// Errors of loading a scenario. Each names the file, the key and what is allowed.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("unable to read scenario {file} since {reason}")]
    Io { file: String, reason: String },
    #[error("unable to parse scenario {file} since {reason}")]
    Parse { file: String, reason: String },
    #[error(
        "unable to use scenario {file} since key `{key}` = {value} is not allowed; allowed: {allowed}"
    )]
    Invalid {
        file: String,
        key: String,
        value: String,
        allowed: String,
    },
    #[error("unable to load silhouette for scenario {file} key `{key}` since {source}")]
    Silhouette {
        file: String,
        key: String,
        #[source]
        source: silhouette::SilhouetteError,
    },
    /// The dataset root is absent: callers should skip (not fail) evaluations of this scenario.
    #[error(
        "unable to load scenario {file} since key `{key}` needs the dataset root {root}, which is absent (set TIDYARM_DATASETS); skipped"
    )]
    DatasetMissing {
        file: String,
        key: String,
        root: String,
    },
    #[error("unable to place objects of scenario {file} at random since {reason}")]
    Placement { file: String, reason: String },
}

impl SceneError {
    /// True when the error only means "the shared datasets are not installed": skip, don't fail.
    pub fn is_dataset_missing(&self) -> bool {
        matches!(self, SceneError::DatasetMissing { .. })
    }
}

/// The repository root: the nearest ancestor of `start` holding `Cargo.toml` and `scenarios/`,
/// else this crate's workspace root at build time.
pub fn repo_root(start: &Path) -> PathBuf {
    let abs = std::fs::canonicalize(start).unwrap_or_else(|_| start.to_path_buf());
    let mut cur: Option<&Path> = Some(abs.as_path());
    while let Some(d) = cur {
        if d.join("Cargo.toml").is_file() && d.join("scenarios").is_dir() {
            return d.to_path_buf();
        }
        cur = d.parent();
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The dataset root used when `LoadOptions::datasets_root` is `None`.
pub fn default_datasets_root(scenario: &Path) -> PathBuf {
    if let Some(v) = std::env::var_os("TIDYARM_DATASETS") {
        return PathBuf::from(v);
    }
    repo_root(scenario.parent().unwrap_or(Path::new(".")))
        .join("..")
        .join("shared")
        .join("datasets")
}

fn check_range(
    file: &str,
    key: String,
    v: f64,
    lo: f64,
    hi: f64,
    allowed: &str,
) -> Result<(), SceneError> {
    if !v.is_finite() || v < lo || v > hi {
        return Err(SceneError::Invalid {
            file: file.into(),
            key,
            value: format!("{v}"),
            allowed: allowed.into(),
        });
    }
    Ok(())
}

impl Scene {
    /// Load and validate a scenario file.
    pub fn load(path: &Path, opts: &LoadOptions) -> Result<Scene, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|e| SceneError::Io {
            file: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text, path, opts)
    }

    /// Parse a scenario from text; `path` names it in errors and anchors relative `png` paths.
    pub fn from_toml_str(text: &str, path: &Path, opts: &LoadOptions) -> Result<Scene, SceneError> {
        let file = path.display().to_string();
        let raw: schema::ScenarioFile = toml::from_str(text).map_err(|e| SceneError::Parse {
            file: file.clone(),
            reason: e.to_string().trim_end().to_string(),
        })?;
        let s = raw.scene;
        let target = match &raw.target {
            None => None,
            Some(t) => Some(chessboard(&file, t)?),
        };
        let table_texture = match s.table_texture.as_deref().unwrap_or("wood") {
            "none" => TableTexture::None,
            "wood" => TableTexture::Wood,
            "gravel" => TableTexture::Gravel,
            "noise" => TableTexture::Noise,
            other => {
                return Err(SceneError::Invalid {
                    file,
                    key: "scene.table_texture".into(),
                    value: format!("{other:?}"),
                    allowed: "none | wood | gravel | noise".into(),
                });
            }
        };
        let table_albedo = s.table_albedo.unwrap_or(opts.default_table_albedo);
        check_range(
            &file,
            "scene.table_albedo".into(),
            table_albedo,
            0.0,
            1.0,
            "0..=1",
        )?;
        let mut light = Light::default();
        if let Some(l) = s.light {
            if let Some(p) = l.pos_m {
                light.pos_m = p;
            }
            if let Some(r) = l.radius_m {
                light.radius_m = r;
            }
            if let Some(i) = l.intensity {
                light.intensity = i;
            }
        }
        for (k, v) in light.pos_m[..2].iter().enumerate() {
            check_range(
                &file,
                format!("scene.light.pos_m[{k}]"),
                *v,
                -10.0,
                10.0,
                "-10..=10 m",
            )?;
        }
        check_range(
            &file,
            "scene.light.pos_m[2]".into(),
            light.pos_m[2],
            0.05,
            10.0,
            "0.05..=10 m above the table",
        )?;
        check_range(
            &file,
            "scene.light.radius_m".into(),
            light.radius_m,
            0.0,
            0.5,
            "0..=0.5 m",
        )?;
        check_range(
            &file,
            "scene.light.intensity".into(),
            light.intensity,
            0.0,
            10.0,
            "0..=10",
        )?;
        let mut effects = Effects::all();
        if let Some(e) = s.effects {
            let set = |d: &mut bool, v: Option<bool>| {
                if let Some(v) = v {
                    *d = v
                }
            };
            set(&mut effects.shading, e.shading);
            set(&mut effects.shadows, e.shadows);
            set(&mut effects.specular, e.specular);
            set(&mut effects.vignetting, e.vignetting);
            set(&mut effects.texture, e.texture);
            set(&mut effects.noise, e.noise);
            set(&mut effects.gamma, e.gamma);
            set(&mut effects.distortion, e.distortion);
            set(&mut effects.auto_exposure, e.auto_exposure);
            if let Some(b) = e.blur_px {
                effects.blur_px = b;
            }
            if let Some(b) = e.motion_blur_px {
                effects.motion_blur_px = b;
            }
            if let Some(b) = e.motion_blur_dir_rad {
                effects.motion_blur_dir_rad = b;
            }
        }
        check_range(
            &file,
            "scene.effects.motion_blur_dir_rad".into(),
            effects.motion_blur_dir_rad,
            -100.0,
            100.0,
            "-100..=100 rad",
        )?;
        check_range(
            &file,
            "scene.effects.motion_blur_px".into(),
            effects.motion_blur_px,
            0.0,
            50.0,
            "0..=50 px",
        )?;
        check_range(
            &file,
            "scene.effects.blur_px".into(),
            effects.blur_px,
            0.0,
            10.0,
            "0..=10 px",
        )?;
        let min_gap_m = s.min_gap_m.unwrap_or(0.01);
        check_range(
            &file,
            "scene.min_gap_m".into(),
            min_gap_m,
            0.0,
            0.2,
            "0..=0.2 m",
        )?;

        let dir = path.parent().unwrap_or(Path::new("."));
        let mut objects = Vec::new();
        for (i, o) in raw.object.iter().enumerate() {
            objects.push(build_object(&file, dir, i, o, opts, path)?);
        }
        let mut seen = std::collections::HashSet::new();
        for (i, o) in objects.iter().enumerate() {
            if !seen.insert(o.name.clone()) {
                return Err(SceneError::Invalid {
                    file,
                    key: format!("object[{i}].name"),
                    value: format!("{:?}", o.name),
                    allowed: "a name not used by another object".into(),
                });
            }
        }
        if opts.layout_seed.is_some() {
            objects.iter_mut().for_each(|o| o.pose_given = false);
        }
        let random_poses = s.random_poses || opts.layout_seed.is_some();
        let missing: Vec<usize> = objects
            .iter()
            .enumerate()
            .filter(|(_, o)| !o.pose_given)
            .map(|(i, _)| i)
            .collect();
        if !missing.is_empty() && !random_poses {
            return Err(SceneError::Invalid {
                file,
                key: format!("object[{}].pose", missing[0]),
                value: "missing".into(),
                allowed: "a pose { x_m, y_m, yaw_rad }, or [scene] random_poses = true".into(),
            });
        }
        let mut scene = Scene {
            source: path.to_path_buf(),
            seed: opts.layout_seed.unwrap_or(s.seed),
            description: s.description,
            table_texture,
            table_albedo,
            light,
            effects,
            random_poses,
            allow_border: s.allow_border,
            min_gap_m,
            objects,
            target,
        };
        if random_poses {
            placement::place_random(&mut scene, opts.view.as_ref()).map_err(|reason| {
                SceneError::Placement {
                    file: file.clone(),
                    reason,
                }
            })?;
        }
        Ok(scene)
    }
}

fn chessboard(file: &str, t: &schema::TargetSection) -> Result<Chessboard, SceneError> {
    if t.kind != "chessboard" {
        return Err(SceneError::Invalid {
            file: file.into(),
            key: "target.kind".into(),
            value: format!("{:?}", t.kind),
            allowed: "\"chessboard\"".into(),
        });
    }
    for (i, n) in t.inner_corners.iter().enumerate() {
        if !(3..=30).contains(n) {
            return Err(SceneError::Invalid {
                file: file.into(),
                key: format!("target.inner_corners[{i}]"),
                value: n.to_string(),
                allowed: "3..=30".into(),
            });
        }
    }
    if t.inner_corners[0] == t.inner_corners[1] {
        return Err(SceneError::Invalid {
            file: file.into(),
            key: "target.inner_corners".into(),
            value: format!("{:?}", t.inner_corners),
            allowed: "two different counts (a square board's orientation is ambiguous)".into(),
        });
    }
    check_range(
        file,
        "target.square_m".into(),
        t.square_m,
        0.005,
        0.2,
        "0.005..=0.2",
    )?;
    Ok(Chessboard {
        inner_corners: t.inner_corners,
        square_m: t.square_m,
        center_m: t.center_m,
        yaw_rad: t.yaw_rad,
    })
}

fn build_object(
    file: &str,
    dir: &Path,
    i: usize,
    o: &schema::ObjectSection,
    opts: &LoadOptions,
    scenario: &Path,
) -> Result<Object, SceneError> {
    let key = |k: &str| format!("object[{i}] ({}).{k}", o.name);
    let invalid = |k: &str, v: String, allowed: &str| SceneError::Invalid {
        file: file.into(),
        key: key(k),
        value: v,
        allowed: allowed.into(),
    };
    if o.name.trim().is_empty() {
        return Err(invalid("name", "\"\"".into(), "a non-empty name"));
    }
    let sh = &o.shape;
    let need = |what: &str| {
        invalid(
            &format!("shape.{what}"),
            "missing".into(),
            "required for this shape kind",
        )
    };
    let (shape, outer, holes) = match sh.kind.as_str() {
        "box" => {
            let s = sh.size_m.ok_or_else(|| need("size_m"))?;
            for (k, v) in s.iter().enumerate() {
                check_range(
                    file,
                    key(&format!("shape.size_m[{k}]")),
                    *v,
                    0.001,
                    2.0,
                    "0.001..=2 m",
                )?;
            }
            let (a, b) = (0.5 * s[0], 0.5 * s[1]);
            (
                ShapeSpec::Box { size_m: s },
                vec![[-a, -b], [a, -b], [a, b], [-a, b]],
                vec![],
            )
        }
        "circle" => {
            let r = sh.radius_m.ok_or_else(|| need("radius_m"))?;
            check_range(file, key("shape.radius_m"), r, 0.001, 1.0, "0.001..=1 m")?;
            let n = sh.segments.unwrap_or(96);
            if !(8..=1024).contains(&n) {
                return Err(invalid("shape.segments", n.to_string(), "8..=1024"));
            }
            let pts = (0..n)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / n as f64;
                    [r * a.cos(), r * a.sin()]
                })
                .collect();
            (
                ShapeSpec::Circle {
                    radius_m: r,
                    segments: n,
                },
                pts,
                vec![],
            )
        }
        "polygon" => {
            let pts = sh.points_m.clone().ok_or_else(|| need("points_m"))?;
            if pts.len() < 3 {
                return Err(invalid(
                    "shape.points_m",
                    format!("{} points", pts.len()),
                    "at least 3 points of a simple polygon",
                ));
            }
            if pts
                .iter()
                .flatten()
                .any(|v| !v.is_finite() || v.abs() > 2.0)
            {
                return Err(invalid(
                    "shape.points_m",
                    "a coordinate".into(),
                    "finite, |v| <= 2 m",
                ));
            }
            if !geom::ring_is_simple(&pts) {
                return Err(invalid(
                    "shape.points_m",
                    "a self-intersecting ring".into(),
                    "a simple polygon (no crossing edges), counter-clockwise",
                ));
            }
            let mut ring = pts.clone();
            let a = geom::signed_area(&ring);
            if a.abs() < 1e-8 {
                return Err(invalid(
                    "shape.points_m",
                    format!("area {a} m²"),
                    "area >= 1e-8 m²",
                ));
            }
            if a < 0.0 {
                ring.reverse();
            }
            let mut holes = Vec::new();
            for (k, h) in sh.holes_m.iter().flatten().enumerate() {
                let key_h = format!("shape.holes_m[{k}]");
                let inside = h.len() >= 3
                    && h.iter().all(|v| v.iter().all(|c| c.is_finite()))
                    && geom::ring_is_simple(h)
                    && h.iter().all(|&p| geom::point_in_ring(p, &ring))
                    && geom::signed_area(h).abs() >= 1e-9;
                if !inside {
                    return Err(invalid(
                        &key_h,
                        format!("{} points", h.len()),
                        "a simple ring of at least 3 points inside the outline",
                    ));
                }
                let mut hr = h.clone();
                if geom::signed_area(&hr) > 0.0 {
                    hr.reverse();
                }
                holes.push(hr);
            }
            (ShapeSpec::Polygon { points_m: pts }, ring, holes)
        }
        "silhouette" => {
            let png = sh.png.clone().ok_or_else(|| need("png"))?;
            let len = sh.length_m.ok_or_else(|| need("length_m"))?;
            check_range(file, key("shape.length_m"), len, 0.005, 2.0, "0.005..=2 m")?;
            let p = if let Some(rest) = png.strip_prefix("datasets:") {
                let root = opts
                    .datasets_root
                    .clone()
                    .unwrap_or_else(|| default_datasets_root(scenario));
                if !root.is_dir() {
                    return Err(SceneError::DatasetMissing {
                        file: file.into(),
                        key: key("shape.png"),
                        root: root.display().to_string(),
                    });
                }
                root.join(rest)
            } else {
                dir.join(&png)
            };
            let s = silhouette::load_silhouette(&p, len).map_err(|e| SceneError::Silhouette {
                file: file.into(),
                key: key("shape.png"),
                source: e,
            })?;
            (
                ShapeSpec::Silhouette {
                    png: p,
                    length_m: len,
                },
                s.outer,
                s.holes,
            )
        }
        other => {
            return Err(invalid(
                "shape.kind",
                format!("{other:?}"),
                "box | polygon | circle | silhouette",
            ));
        }
    };
    check_range(
        file,
        key("height_m"),
        o.height_m,
        0.0005,
        1.0,
        "0.0005..=1 m",
    )?;
    check_range(
        file,
        key("mass_kg"),
        o.mass_kg,
        1e-4,
        20.0,
        "0.0001..=20 kg",
    )?;
    let friction = o.friction.unwrap_or(0.4);
    check_range(file, key("friction"), friction, 0.0, 3.0, "0..=3")?;
    let albedo = o.albedo.unwrap_or(0.5);
    check_range(file, key("albedo"), albedo, 0.0, 1.0, "0..=1")?;
    let specular = o.specular.unwrap_or(0.0);
    check_range(file, key("specular"), specular, 0.0, 1.0, "0..=1")?;
    let shininess = o.shininess.unwrap_or(60.0);
    check_range(file, key("shininess"), shininess, 1.0, 2000.0, "1..=2000")?;
    let com_offset_m = o.com_offset_m.unwrap_or([0.0, 0.0]);
    for (k, v) in com_offset_m.iter().enumerate() {
        check_range(
            file,
            key(&format!("com_offset_m[{k}]")),
            *v,
            -1.0,
            1.0,
            "-1..=1 m",
        )?;
    }
    let texture = match o.texture.as_deref().unwrap_or("none") {
        "none" => ObjectTexture::None,
        "stripes" => ObjectTexture::Stripes,
        "label" => ObjectTexture::Label,
        "noise" => ObjectTexture::Noise,
        other => {
            return Err(invalid(
                "texture",
                format!("{other:?}"),
                "none | stripes | label | noise",
            ));
        }
    };
    let top_profile = match o.top_profile.as_deref().unwrap_or("flat") {
        "flat" => TopProfile::Flat,
        "cylinder" => TopProfile::Cylinder,
        "dome" => TopProfile::Dome,
        other => {
            return Err(invalid(
                "top_profile",
                format!("{other:?}"),
                "flat | cylinder | dome",
            ));
        }
    };
    let placement = match o.placement.as_deref() {
        None => None,
        Some("free") => Some(Placement::Free),
        Some("touching") => Some(Placement::Touching),
        Some("border") => Some(Placement::Border),
        Some(other) => {
            return Err(invalid(
                "placement",
                format!("{other:?}"),
                "free | touching | border",
            ));
        }
    };
    let (pose, pose_given) = match o.pose {
        Some(p) => {
            check_range(file, key("pose.x_m"), p.x_m, -2.0, 2.0, "-2..=2 m")?;
            check_range(file, key("pose.y_m"), p.y_m, -2.0, 2.0, "-2..=2 m")?;
            check_range(
                file,
                key("pose.yaw_rad"),
                p.yaw_rad,
                -100.0,
                100.0,
                "finite",
            )?;
            (
                Pose2 {
                    x_m: p.x_m,
                    y_m: p.y_m,
                    yaw_rad: p.yaw_rad,
                },
                true,
            )
        }
        None => (Pose2::default(), false),
    };
    Ok(Object {
        name: o.name.clone(),
        shape,
        outer_obj_m: outer,
        holes_obj_m: holes,
        height_m: o.height_m,
        mass_kg: o.mass_kg,
        com_offset_m,
        friction,
        friction_given: o.friction.is_some(),
        albedo,
        specular,
        shininess,
        texture,
        top_profile,
        pose,
        pose3: None,
        pose_given,
        placement,
        note: o.note.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"
[scene]
seed = 7
table_texture = "wood"
table_albedo = 0.7
light = { pos_m = [0.35, -0.25, 1.10], radius_m = 0.03, intensity = 1.0 }
effects = { shadows = true, specular = true, vignetting = true, noise = true, distortion = true, blur_px = 0.7 }

[[object]]
name = "black block"
shape = { kind = "box", size_m = [0.10, 0.02] }
height_m = 0.02
mass_kg = 0.05
com_offset_m = [0.0, 0.0]
friction = 0.4
albedo = 0.10
specular = 0.0
texture = "none"
pose = { x_m = 0.05, y_m = -0.03, yaw_rad = 0.3 }

[[object]]
name = "tri"
shape = { kind = "polygon", points_m = [[0.0, 0.0], [0.03, 0.0], [0.0, 0.03]] }
height_m = 0.01
mass_kg = 0.02
pose = { x_m = -0.05, y_m = 0.03 }
"#;

    #[test]
    fn parses_the_issue_example() {
        let s =
            Scene::from_toml_str(EXAMPLE, Path::new("ex.toml"), &LoadOptions::default()).unwrap();
        assert_eq!(s.seed, 7);
        assert_eq!(s.objects.len(), 2);
        let b = &s.objects[0];
        let p = b.polygon_table();
        assert_eq!(p.len(), 4);
        // centred box: centroid = pose position
        let c = geom::ring_centroid(&p);
        assert!((c[0] - 0.05).abs() < 1e-12 && (c[1] + 0.03).abs() < 1e-12);
        assert!((b.area_m2() - 0.002).abs() < 1e-12);
        let com = b.com_table();
        assert!((com[2] - 0.01).abs() < 1e-12);
        // polygon kept as written (not re-centred)
        let t = &s.objects[1];
        assert_eq!(t.polygon_table()[0], [-0.05, 0.03]);
        assert!(t.contains_table_point([-0.04, 0.035]));
    }

    #[test]
    fn errors_name_file_key_and_allowed_values() {
        let bad = EXAMPLE.replace("\"wood\"", "\"marble\"");
        let e = Scene::from_toml_str(&bad, Path::new("x.toml"), &LoadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("x.toml") && e.contains("scene.table_texture") && e.contains("gravel"),
            "{e}"
        );
        let bad = EXAMPLE.replace("albedo = 0.10", "albedo = 1.5");
        let e = Scene::from_toml_str(&bad, Path::new("x.toml"), &LoadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("black block") && e.contains("albedo") && e.contains("0..=1"),
            "{e}"
        );
        let bad = EXAMPLE.replace("height_m = 0.01", "height_m = 0.01\ncolour = 3");
        let e = Scene::from_toml_str(&bad, Path::new("x.toml"), &LoadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("colour"), "{e}");
        let bad = EXAMPLE.replace("pose = { x_m = -0.05, y_m = 0.03 }", "");
        let e = Scene::from_toml_str(&bad, Path::new("x.toml"), &LoadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("object[1].pose") && e.contains("random_poses"),
            "{e}"
        );
        let bad = EXAMPLE.replace("kind = \"box\"", "kind = \"sphere\"");
        let e = Scene::from_toml_str(&bad, Path::new("x.toml"), &LoadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("shape.kind") && e.contains("silhouette"), "{e}");
    }

    // found by the scenario_toml fuzz target: TOML's nan and inf passed these keys unchecked
    #[test]
    fn non_finite_light_and_blur_direction_are_refused() {
        for (from, to, key) in [
            ("pos_m = [0.35", "pos_m = [nan", "scene.light.pos_m[0]"),
            ("-0.25, 1.10]", "-inf, 1.10]", "scene.light.pos_m[1]"),
            (
                "blur_px = 0.7",
                "blur_px = 0.7, motion_blur_dir_rad = inf",
                "motion_blur_dir_rad",
            ),
        ] {
            let bad = EXAMPLE.replace(from, to);
            assert_ne!(bad, EXAMPLE, "{from}");
            let e = Scene::from_toml_str(&bad, Path::new("x.toml"), &LoadOptions::default())
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "{e}");
        }
    }

    #[test]
    fn missing_dataset_root_is_a_skip() {
        let text = r#"
[scene]
[[object]]
name = "spoon"
shape = { kind = "silhouette", png = "datasets:mpeg7/spoon-1.png", length_m = 0.2 }
height_m = 0.01
mass_kg = 0.03
pose = { x_m = 0.0, y_m = 0.0 }
"#;
        let opts = LoadOptions {
            datasets_root: Some("/nonexistent/tidyarm-datasets".into()),
            ..LoadOptions::default()
        };
        let e = Scene::from_toml_str(text, Path::new("s.toml"), &opts).unwrap_err();
        assert!(e.is_dataset_missing(), "{e}");
    }
}
