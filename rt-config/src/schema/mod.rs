//! The configuration schema: one struct per TOML section, one file per section.

mod camera;
mod cell;
mod common;
mod fri;
mod grasp;
mod gripper;
mod judge;
mod limits;
mod motion;
mod place;
mod realtime;
mod recorder;
mod servo;
mod sim;
mod supervisor;

pub use camera::{CameraConfig, CameraSource, CameraSourceError, SensorConfig};
pub use cell::{CellConfig, TableConfig, TrayConfig};
pub use common::Pose;
pub use fri::{BindAddr, FriConfig, KrlConvention};
pub use grasp::{GraspConfig, HoughParams};
pub use gripper::GripperConfig;
pub use judge::JudgeConfig;
pub use limits::LimitsConfig;
pub use motion::MotionConfig;
pub use place::PlaceConfig;
pub use realtime::{RealtimeConfig, RtPolicy};
pub use recorder::RecorderConfig;
pub use servo::{ControlMode, DEFAULT_COLLISION_FORCE_N, ServoConfig, WrenchFrame};
pub use sim::{
    ClockMode, ContactsConfig, CorruptMode, FaultConfig, FaultEvent, FaultKind, FaultKnob,
    FaultTrigger, ForcedQuality, KrcSimConfig, MsrFieldName, QualityLevel, QualityModelConfig,
    SimConfig, SimTruthConfig, SphereObstacle,
};
pub use supervisor::SupervisorConfig;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::validate::{Checker, ConfigError, Issue};

/// `[paths]`: where data lives. Relative paths are relative to the repository root (the parent
/// of the folder holding the config file).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PathsConfig {
    /// Dataset root (MPEG-7 silhouettes, …). `TIDYARM_DATASETS` overrides it; default
    /// `../shared/datasets` relative to the repository root.
    pub datasets: Option<String>,
    /// A calibration file (`supervisor calibrate`, `teach`) loaded over this configuration: it
    /// may set only `[camera]`'s intrinsics and hand-eye transform, `[cell.table] T_base_table`,
    /// `[cell.tray] T_base_tray` and the taught cell poses (`[cell] start_q_rad`,
    /// `T_base_handover`), and the result is validated like any configuration. Unlike
    /// `datasets`, a relative path is relative to the folder holding the configuration file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration: Option<String>,
}

/// The keys a calibration file may set (`[paths] calibration`), as dotted table paths; a key
/// ending in a table name allows everything below it only where listed with `.*`.
pub const CALIBRATION_KEYS: &[&str] = &[
    "camera.width",
    "camera.height",
    "camera.fx",
    "camera.fy",
    "camera.cx",
    "camera.cy",
    "camera.dist",
    "camera.T_flange_camera",
    "cell.table.T_base_table",
    "cell.tray.T_base_tray",
    "cell.start_q_rad",
    "cell.T_base_handover",
];

/// The whole tidyarm configuration.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub paths: PathsConfig,
    pub fri: FriConfig,
    pub servo: ServoConfig,
    pub limits: LimitsConfig,
    pub cell: CellConfig,
    pub camera: CameraConfig,
    pub gripper: GripperConfig,
    pub realtime: RealtimeConfig,
    pub sim: SimConfig,
    pub judge: JudgeConfig,
    pub grasp: GraspConfig,
    pub place: PlaceConfig,
    pub motion: MotionConfig,
    pub supervisor: SupervisorConfig,
    pub recorder: RecorderConfig,
    /// The file this configuration was read from (not a TOML key).
    #[serde(skip)]
    pub source: Option<PathBuf>,
    /// The calibration file loaded over it (`[paths] calibration`), if any (not a TOML key).
    #[serde(skip)]
    pub calibration_source: Option<PathBuf>,
    /// `[camera]` and `[cell]` as the file said before a calibration file was loaded over them
    /// (not a TOML key): a simulator draws its perturbed truth from these, so a calibrated run
    /// meets the same truth as the run it was calibrated on.
    #[serde(skip)]
    pub uncalibrated: Option<Box<UncalibratedCell>>,
}

/// See [`Config::uncalibrated`].
#[derive(Debug, Clone, PartialEq)]
pub struct UncalibratedCell {
    pub camera: CameraConfig,
    pub cell: CellConfig,
}

impl Config {
    /// Reads, parses and validates a configuration file.
    pub fn load(path: impl AsRef<Path>) -> Result<Config, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        let mut cfg = Self::from_toml_str(&text, path)?;
        cfg.source = Some(std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf()));
        if let Some(rel) = cfg.paths.calibration.clone() {
            let calib = Path::new(&rel);
            let calib = if calib.is_absolute() {
                calib.to_path_buf()
            } else {
                path.parent().unwrap_or(Path::new(".")).join(calib)
            };
            let mut merged = cfg.with_calibration_file(&calib)?;
            merged.source = cfg.source;
            return Ok(merged);
        }
        Ok(cfg)
    }

    /// This configuration with a calibration file loaded over it (see
    /// [`PathsConfig::calibration`]): the file must parse, may set only [`CALIBRATION_KEYS`],
    /// and the result must validate. Errors name the calibration file and the key.
    pub fn with_calibration_file(&self, calib: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(calib).map_err(|source| ConfigError::Read {
            file: calib.to_path_buf(),
            source,
        })?;
        self.with_calibration_str(&text, calib)
    }

    /// [`Self::with_calibration_file`] on text; `origin` names it in errors.
    pub fn with_calibration_str(
        &self,
        text: &str,
        origin: impl AsRef<Path>,
    ) -> Result<Config, ConfigError> {
        let file = origin.as_ref().to_path_buf();
        let parse_err = |message: String| ConfigError::Parse {
            file: file.clone(),
            message,
        };
        let overlay: toml::Table = toml::from_str(text)
            .map_err(|e| parse_err(e.to_string().trim_end().replace('\n', " | ")))?;
        // the keys and types as the schema has them (names the file), before the allow-list
        let _: Config = toml::from_str(text)
            .map_err(|e| parse_err(e.to_string().trim_end().replace('\n', " | ")))?;
        let mut leaves = Vec::new();
        calibration_leaves(&overlay, "", &mut leaves);
        if let Some(bad) = leaves
            .iter()
            .find(|k| !CALIBRATION_KEYS.contains(&k.as_str()))
        {
            return Err(parse_err(format!(
                "key `{bad}` may not be set by a calibration file (allowed: {})",
                CALIBRATION_KEYS.join(", ")
            )));
        }
        let mut base = toml::Table::try_from(self).map_err(|e| parse_err(e.to_string()))?;
        merge_tables(&mut base, overlay);
        let mut merged: Config = base
            .try_into()
            .map_err(|e: toml::de::Error| parse_err(e.to_string()))?;
        merged.source = self.source.clone();
        merged.calibration_source = Some(file.clone());
        merged.uncalibrated = Some(self.uncalibrated.clone().unwrap_or_else(|| {
            Box::new(UncalibratedCell {
                camera: self.camera.clone(),
                cell: self.cell.clone(),
            })
        }));
        let issues = merged.issues();
        if issues.is_empty() {
            Ok(merged)
        } else {
            Err(ConfigError::Invalid { file, issues })
        }
    }

    /// Parses and validates configuration text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: impl AsRef<Path>) -> Result<Config, ConfigError> {
        let file = origin.as_ref().to_path_buf();
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.clone(),
            message: e.to_string().trim_end().replace('\n', " | "),
        })?;
        let issues = cfg.issues();
        if issues.is_empty() {
            Ok(cfg)
        } else {
            Err(ConfigError::Invalid { file, issues })
        }
    }

    /// SHA-256 (hex) of the effective configuration: the configuration as loaded — defaults
    /// filled in, comments and formatting gone — serialised as compact JSON with the keys in
    /// schema order (`source` left out). Two files that configure the same are the same hash;
    /// the file's bytes are not hashed.
    pub fn effective_sha256(&self) -> String {
        let json = serde_json::to_vec(self).expect("a configuration always serialises to JSON");
        shared_types::provenance::sha256_hex(&json)
    }

    /// The provenance of a report made with this configuration, started when the process did.
    pub fn provenance(&self) -> shared_types::provenance::Provenance {
        shared_types::provenance::Provenance::of_process(Some(self.effective_sha256()))
    }

    /// Every out-of-range value, with its dotted key.
    pub fn issues(&self) -> Vec<Issue> {
        let mut issues = Vec::new();
        self.fri.validate(&mut Checker::new(&mut issues, "fri"));
        self.servo.validate(&mut Checker::new(&mut issues, "servo"));
        self.limits
            .validate(&mut Checker::new(&mut issues, "limits"));
        self.cell.validate(&mut Checker::new(&mut issues, "cell"));
        self.camera
            .validate(&mut Checker::new(&mut issues, "camera"));
        self.gripper
            .validate(&mut Checker::new(&mut issues, "gripper"));
        self.realtime
            .validate(&mut Checker::new(&mut issues, "realtime"));
        self.sim.validate(&mut Checker::new(&mut issues, "sim"));
        self.judge.validate(&mut Checker::new(&mut issues, "judge"));
        self.grasp.validate(&mut Checker::new(&mut issues, "grasp"));
        self.place.validate(&mut Checker::new(&mut issues, "place"));
        self.motion
            .validate(&mut Checker::new(&mut issues, "motion"));
        self.supervisor
            .validate(&mut Checker::new(&mut issues, "supervisor"));
        self.recorder
            .validate(&mut Checker::new(&mut issues, "recorder"));
        issues
    }

    /// The repository root: the parent of the config file's folder (or the working directory).
    pub fn repo_root(&self) -> PathBuf {
        self.source
            .as_ref()
            .and_then(|p| p.parent())
            .and_then(|p| p.parent())
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."))
    }

    /// The dataset root: `TIDYARM_DATASETS`, else `[paths] datasets`, else `../shared/datasets`
    /// next to the repository. It may not exist; callers say so and skip dataset evaluations.
    pub fn datasets_root(&self) -> PathBuf {
        if let Some(env) = std::env::var_os("TIDYARM_DATASETS") {
            return PathBuf::from(env);
        }
        let rel = self
            .paths
            .datasets
            .as_deref()
            .unwrap_or("../shared/datasets");
        let p = Path::new(rel);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.repo_root().join(p)
        }
    }

    /// The simulator's true table frame: `[sim.truth] T_base_table`, else `[cell.table]`'s.
    pub fn true_t_base_table(&self) -> nalgebra::Isometry3<f64> {
        self.sim
            .truth
            .t_base_table
            .unwrap_or(self.cell.table.t_base_table)
            .isometry()
    }

    /// The simulator's true tray frame: `[sim.truth] T_base_tray`, else `[cell.tray]`'s.
    pub fn true_t_base_tray(&self) -> nalgebra::Isometry3<f64> {
        self.sim
            .truth
            .t_base_tray
            .unwrap_or(self.cell.tray.t_base_tray)
            .isometry()
    }

    /// The arm model with this cell's tool.
    pub fn arm(&self) -> shared_types::kinematics::Lbr4 {
        shared_types::kinematics::Lbr4::new(self.cell.t_flange_tool.isometry())
    }
}

/// The dotted keys of `t`'s leaves; a pose (`T_…`) counts as one leaf.
fn calibration_leaves(t: &toml::Table, prefix: &str, out: &mut Vec<String>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(sub) if !k.starts_with("T_") => calibration_leaves(sub, &key, out),
            _ => out.push(key),
        }
    }
}

/// `overlay` over `base`: tables merge key by key, except poses (`T_…`), which replace whole.
fn merge_tables(base: &mut toml::Table, overlay: toml::Table) {
    for (k, v) in overlay {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) if !k.starts_with("T_") => {
                merge_tables(b, o)
            }
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_config_loads_and_matches_defaults_where_it_should() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/tidyarm.toml");
        let cfg = Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(cfg.limits.tcp_speed_max_mps, 0.25);
        assert_eq!(cfg.cell.tray.size_m, [0.300, 0.188]);
        assert!(cfg.repo_root().join("Cargo.toml").exists());
    }

    #[test]
    fn the_effective_hash_follows_the_values_not_the_formatting() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/tidyarm.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let shipped = Config::from_toml_str(&text, &path).unwrap();
        let reformatted =
            Config::from_toml_str(&format!("# a comment\n\n{text}\n"), "other.toml").unwrap();
        let h = shipped.effective_sha256();
        assert_eq!(h.len(), 64);
        assert_eq!(h, reformatted.effective_sha256());
        // the defaults are part of the effective configuration: an empty file is the defaults
        let empty = Config::from_toml_str("", "empty.toml").unwrap();
        assert_eq!(
            empty.effective_sha256(),
            Config::default().effective_sha256()
        );
        let mut changed = shipped.clone();
        changed.limits.tcp_speed_max_mps = 0.2;
        assert_ne!(h, changed.effective_sha256());
        assert_eq!(shipped.provenance().config_sha256, Some(h));
    }

    #[test]
    fn unknown_key_is_rejected_with_its_name() {
        let err =
            Config::from_toml_str("[limits]\ntcp_sped_max_mps = 0.2\n", "x.toml").unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("x.toml") && msg.contains("tcp_sped_max_mps"),
            "{msg}"
        );
    }

    #[test]
    fn out_of_range_value_names_key_and_range() {
        let err =
            Config::from_toml_str("[limits]\ntcp_speed_max_mps = 0.5\n", "cell.toml").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("cell.toml"), "{msg}");
        assert!(
            msg.contains("limits.tcp_speed_max_mps") && msg.contains("0.25"),
            "{msg}"
        );
    }

    #[test]
    fn wrong_type_is_a_parse_error() {
        let err = Config::from_toml_str("[fri]\nperiod_s = \"fast\"\n", "t.toml").unwrap_err();
        assert!(matches!(err, ConfigError::Parse { .. }), "{err}");
    }

    #[test]
    fn a_calibration_file_sets_its_keys_and_nothing_else() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/tidyarm.toml");
        let base = Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
        // everything else survives the round trip through TOML
        let same = base.with_calibration_str("", "empty.toml").unwrap();
        assert_eq!(same.effective_sha256(), base.effective_sha256());
        let cal = base
            .with_calibration_str(
                "[camera]\nfx = 540.5\ndist = [-0.1, 0.02, 0.001, 0.0, 0.0]\n\
                 T_flange_camera = { xyz_m = [-0.07, 0.001, 0.1] }\n\
                 [cell.table]\nT_base_table = { xyz_m = [0.55, 0.25, 0.004] }\n",
                "cal.toml",
            )
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(cal.camera.fx, 540.5);
        assert_eq!(cal.camera.fy, base.camera.fy);
        assert_eq!(cal.camera.dist[0], -0.1);
        // a pose replaces whole: no rpy given is no rotation
        assert_eq!(cal.camera.t_flange_camera.rpy_rad, [0.0; 3]);
        assert_eq!(cal.cell.table.t_base_table.xyz_m[2], 0.004);
        assert_eq!(cal.cell.table.extent_m, base.cell.table.extent_m);
        assert_eq!(cal.cell.tray, base.cell.tray);
        let before = cal.uncalibrated.as_deref().unwrap();
        assert_eq!((&before.camera, &before.cell), (&base.camera, &base.cell));
        assert_ne!(cal.effective_sha256(), base.effective_sha256());

        let err = base
            .with_calibration_str("[limits]\ntcp_speed_max_mps = 0.2\n", "cal.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("cal.toml") && err.contains("limits.tcp_speed_max_mps"),
            "{err}"
        );
        let err = base
            .with_calibration_str("[camera]\nfocal = 500.0\n", "cal.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("cal.toml") && err.contains("focal"), "{err}");
        let err = base
            .with_calibration_str("[camera]\nfx = -3.0\n", "cal.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("cal.toml") && err.contains("camera.fx"),
            "{err}"
        );
    }

    #[test]
    fn the_config_names_its_calibration_file_relative_to_itself() {
        let dir = std::env::temp_dir().join(format!("tidyarm-calib-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("site")).unwrap();
        std::fs::write(
            dir.join("site/cal.toml"),
            "[cell.tray]\nT_base_tray = { xyz_m = [0.31, -0.44, 0.006], rpy_rad = [0.0, 0.0, 0.01] }\n",
        )
        .unwrap();
        std::fs::write(
            dir.join("tidyarm.toml"),
            "[paths]\ncalibration = \"site/cal.toml\"\n",
        )
        .unwrap();
        let cfg = Config::load(dir.join("tidyarm.toml")).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(cfg.cell.tray.t_base_tray.xyz_m, [0.31, -0.44, 0.006]);
        assert_eq!(
            cfg.calibration_source.as_deref(),
            Some(dir.join("site/cal.toml").as_path())
        );
        std::fs::remove_file(dir.join("site/cal.toml")).unwrap();
        let err = Config::load(dir.join("tidyarm.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("site/cal.toml"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn start_configuration_looks_down_on_the_table_origin() {
        // DESIGN.md §8: the start pose's optical axis meets the table origin within 1 cm.
        let cfg = Config::default();
        let arm = shared_types::kinematics::Lbr4::default();
        let cam = arm.fk_flange(&cfg.cell.start_q_rad) * cfg.camera.t_flange_camera.isometry();
        let table = cfg.cell.table.t_base_table.isometry();
        let origin = cam.translation.vector;
        let axis = cam.rotation * nalgebra::Vector3::z();
        let n = table.rotation * nalgebra::Vector3::z();
        let t = (table.translation.vector - origin).dot(&n) / axis.dot(&n);
        let hit = origin + axis * t;
        assert!(
            (hit - table.translation.vector).norm() < 0.01,
            "optical axis hits {hit:?}"
        );
        assert!((0.35..0.45).contains(&t), "camera is {t} m from the table");
    }
}
