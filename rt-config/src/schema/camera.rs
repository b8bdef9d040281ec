//! `[camera]`: the wrist camera as the planners know it (calibrated), and in `[sim.camera]` the
//! simulator's true one (so calibration error can be simulated). `[camera] source` says where
//! camera-grabber takes its frames from.

use std::fmt;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::common::Pose;
use crate::validate::Checker;

/// A pinhole camera with Brown–Conrady distortion on the flange.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Where camera-grabber takes frames from: `v4l2:/dev/videoN` | `files:GLOB` | `sim` (see
    /// [`CameraSource`]); absent = [`CameraSource::DEFAULT`]. Only in `[camera]`, not in
    /// `[sim.camera]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Distortion (OpenCV order k1, k2, p1, p2, k3).
    pub dist: [f64; 5],
    /// Camera frame (OpenCV axes) in flange coordinates: the hand-eye transform.
    #[serde(rename = "T_flange_camera")]
    pub t_flange_camera: Pose,
    /// The image sensor and tone pipeline (used by the simulator's renderer for `[sim.camera]`;
    /// in `[camera]` it documents the real sensor).
    pub sensor: SensorConfig,
}

/// The simulated image sensor (grasp-judge.md §4.2: EMVA 1288 linear model, tone curve,
/// vignetting) and the renderer's quality.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Supersampling per image axis (4 → 16 rays per pixel).
    pub supersample: u32,
    /// Fraction of the illumination that is ambient (unshadowed, unshaded).
    pub ambient: f64,
    /// Radiance → linear signal (1.0 = a white surface under the light reaches full scale).
    pub exposure: f64,
    /// Full-well capacity in electrons (shot noise).
    pub full_well_e: f64,
    /// Read noise, 8-bit DN (linear).
    pub read_noise_dn: f64,
    /// Photo-response non-uniformity, σ of the per-pixel gain.
    pub prnu: f64,
    /// Tone-curve exponent: output = signal^(1/gamma).
    pub gamma: f64,
    /// Brightness lost in the image corners when vignetting is on (0..1).
    pub vignetting_corner_loss: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            supersample: 4,
            ambient: 0.25,
            exposure: 1.0,
            full_well_e: 10_000.0,
            read_noise_dn: 2.0,
            prnu: 0.01,
            gamma: 2.2,
            vignetting_corner_loss: 0.3,
        }
    }
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            source: None,
            width: 640,
            height: 480,
            fx: 530.0,
            fy: 530.0,
            cx: 320.0,
            cy: 240.0,
            dist: [-0.05, 0.01, 0.0, 0.0, 0.0],
            t_flange_camera: Pose::new([-0.075, 0.0, 0.10], [0.0, 0.0, core::f64::consts::PI]),
            sensor: SensorConfig::default(),
        }
    }
}

impl CameraConfig {
    /// The intrinsics and distortion of this camera.
    pub fn intrinsics(&self) -> shared_types::camera::Intrinsics {
        shared_types::camera::Intrinsics {
            width: self.width,
            height: self.height,
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            dist: self.dist,
        }
    }

    /// The parsed `source` (the default when absent). Validation has checked it, so on a loaded
    /// configuration this fails only for a value set after loading.
    pub fn source(&self) -> Result<CameraSource, CameraSourceError> {
        CameraSource::parse(self.source.as_deref().unwrap_or(CameraSource::DEFAULT))
    }

    pub(crate) fn validate(&self, c: &mut Checker<'_>) {
        if let Some(s) = &self.source
            && let Err(e) = CameraSource::parse(s)
        {
            c.fail(
                "source",
                format!(
                    "{s:?} is not a camera source ({}); allowed: {}",
                    e.reason,
                    CameraSource::ALLOWED
                ),
            );
        }
        c.range_int("width", self.width as i64, 16, 8192);
        c.range_int("height", self.height as i64, 16, 8192);
        c.range_open_low("fx", self.fx, 0.0, 1e5);
        c.range_open_low("fy", self.fy, 0.0, 1e5);
        c.range("cx", self.cx, 0.0, self.width as f64);
        c.range("cy", self.cy, 0.0, self.height as f64);
        c.each_range("dist", &self.dist, -10.0, 10.0);
        self.t_flange_camera.check(c, "T_flange_camera", 0.5);
        let s = &self.sensor;
        let mut c = c.nested("sensor");
        c.range_int("supersample", s.supersample as i64, 1, 8);
        c.range("ambient", s.ambient, 0.0, 1.0);
        c.range_open_low("exposure", s.exposure, 0.0, 100.0);
        c.range_open_low("full_well_e", s.full_well_e, 0.0, 1e7);
        c.range("read_noise_dn", s.read_noise_dn, 0.0, 50.0);
        c.range("prnu", s.prnu, 0.0, 0.5);
        c.range_open_low("gamma", s.gamma, 0.0, 5.0);
        c.range(
            "vignetting_corner_loss",
            s.vignetting_corner_loss,
            0.0,
            0.95,
        );
    }
}

/// Where camera-grabber takes its frames from (`[camera] source`, or its `--source` override).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CameraSource {
    /// A V4L2/UVC device through OpenCV.
    V4l2 { device: PathBuf },
    /// Image files matching a glob (`*`, `?` in the file name).
    Files { pattern: String },
    /// The simulator's rendered frames (`sim/frame`).
    Sim,
}

/// A camera source that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unable to parse camera source {spec:?} since {reason}; allowed: {allowed}", allowed = CameraSource::ALLOWED)]
pub struct CameraSourceError {
    /// The text given.
    pub spec: String,
    /// What is wrong with it.
    pub reason: String,
}

impl CameraSource {
    /// A real cell's wrist camera, when `[camera] source` is absent.
    pub const DEFAULT: &'static str = "v4l2:/dev/video0";
    /// The accepted forms, for messages.
    pub const ALLOWED: &'static str = "v4l2:/dev/videoN | files:GLOB | sim";

    /// Parses `v4l2:/dev/videoN`, `files:GLOB` or `sim`.
    pub fn parse(s: &str) -> Result<Self, CameraSourceError> {
        let err = |reason: &str| CameraSourceError {
            spec: s.into(),
            reason: reason.into(),
        };
        if s == "sim" {
            Ok(CameraSource::Sim)
        } else if let Some(d) = s.strip_prefix("v4l2:") {
            if d.is_empty() {
                return Err(err("the device path is empty"));
            }
            Ok(CameraSource::V4l2 { device: d.into() })
        } else if let Some(g) = s.strip_prefix("files:") {
            if g.is_empty() {
                return Err(err("the glob is empty"));
            }
            Ok(CameraSource::Files { pattern: g.into() })
        } else {
            Err(err("the kind is unknown"))
        }
    }

    /// The text form (`v4l2:/dev/video0`, `files:…`, `sim`).
    pub fn describe(&self) -> String {
        self.to_string()
    }
}

impl fmt::Display for CameraSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CameraSource::V4l2 { device } => write!(f, "v4l2:{}", device.display()),
            CameraSource::Files { pattern } => write!(f, "files:{pattern}"),
            CameraSource::Sim => f.write_str("sim"),
        }
    }
}

impl std::str::FromStr for CameraSource {
    type Err = CameraSourceError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::parse(s)
    }
}

#[cfg(test)]
mod tests {
    use crate::Config;

    use super::*;

    #[test]
    fn sources_parse_and_print_back() {
        for s in ["sim", "v4l2:/dev/video3", "files:/tmp/f-*.png"] {
            assert_eq!(CameraSource::parse(s).unwrap().to_string(), s);
        }
        let e = CameraSource::parse("usb:0").unwrap_err().to_string();
        assert!(e.contains("usb:0") && e.contains("files:GLOB"), "{e}");
        assert!(CameraSource::parse("v4l2:").is_err());
        assert_eq!(
            CameraConfig::default().source().unwrap(),
            CameraSource::V4l2 {
                device: "/dev/video0".into()
            }
        );
    }

    #[test]
    fn a_bad_source_names_the_key_and_the_allowed_forms() {
        let msg = Config::from_toml_str("[camera]\nsource = \"usb:0\"\n", "cell.toml")
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("cell.toml") && msg.contains("camera.source"),
            "{msg}"
        );
        assert!(
            msg.contains("\"usb:0\"") && msg.contains(CameraSource::ALLOWED),
            "{msg}"
        );
        let msg = Config::from_toml_str("[sim.camera]\nsource = \"sim\"\n", "cell.toml")
            .unwrap_err()
            .to_string();
        assert!(msg.contains("sim.camera.source"), "{msg}");
        let cfg =
            Config::from_toml_str("[camera]\nsource = \"files:/x/*.png\"\n", "c.toml").unwrap();
        assert_eq!(
            cfg.camera.source().unwrap(),
            CameraSource::Files {
                pattern: "/x/*.png".into()
            }
        );
    }
}
