//! The simulator's own truth (issue 16 §1): the true camera (`[sim.camera]`), the true table
//! plane and tray pose (`[sim.truth]`), and a seeded perturbation that draws them away from what
//! the planners are told (`[camera]`, `[cell.table]`, `[cell.tray]`), so a simulated run meets a
//! calibration error the way a real cell does.
//!
//! ```no_run
//! # fn f(cfg: &rt_config::Config) {
//! let truth_cfg = robot_sim::truth::perturbed(cfg, 7); // the renderer and physics use this
//! let truth = robot_sim::truth::SimTruth::of(&truth_cfg, Some(7));
//! std::fs::write("sim-truth.json", serde_json::to_string_pretty(&truth).unwrap()).unwrap();
//! # }
//! ```

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rt_config::{CameraConfig, Config, Pose};
use serde::{Deserialize, Serialize};

/// How far [`perturbed`] draws the truth from the config (issue 16 §1), each uniformly in ±.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerturbationRanges {
    /// Relative focal length error (fx and fy by the same factor, then fy by a 0.1 % aspect error).
    pub focal_rel: f64,
    /// Principal point error per axis (px).
    pub centre_px: f64,
    /// Radial distortion drawn in these absolute ranges (a webcam's wide-angle barrel).
    pub k1: [f64; 2],
    pub k2: [f64; 2],
    /// Tangential distortion, each in ±.
    pub p: f64,
    /// Hand-eye translation error per axis (m) and rotation error per axis (rad).
    pub hand_eye_m: f64,
    pub hand_eye_rad: f64,
    /// Table height error (m).
    pub table_height_m: f64,
    /// Tray position error per horizontal axis (m), turn error (rad) and height error (m).
    pub tray_xy_m: f64,
    pub tray_yaw_rad: f64,
    pub tray_height_m: f64,
}

impl Default for PerturbationRanges {
    fn default() -> Self {
        Self {
            focal_rel: 0.03,
            centre_px: 8.0,
            k1: [-0.20, 0.05],
            k2: [-0.05, 0.12],
            p: 0.002,
            hand_eye_m: 0.005,
            hand_eye_rad: 1f64.to_radians(),
            table_height_m: 0.005,
            tray_xy_m: 0.010,
            tray_yaw_rad: 2f64.to_radians(),
            tray_height_m: 0.003,
        }
    }
}

/// `cfg` with its simulator truth drawn away from the config by seed `seed` within the default
/// [`PerturbationRanges`]: `[sim.camera]`'s intrinsics, distortion and hand-eye transform start
/// from `[camera]`, `[sim.truth]`'s table and tray from `[cell]` — as the config file said them
/// before any calibration file was loaded over it ([`Config::uncalibrated`]), so a calibrated
/// run meets the same truth as the run it was calibrated on. Only sim sections change, so the
/// planners (which read `[camera]` and `[cell]`) know nothing of it.
pub fn perturbed(cfg: &Config, seed: u64) -> Config {
    perturbed_within(cfg, seed, &PerturbationRanges::default())
}

/// [`perturbed`] with explicit ranges.
pub fn perturbed_within(cfg: &Config, seed: u64, r: &PerturbationRanges) -> Config {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7472_7574_6821_u64);
    let mut sym = |a: f64| rng.random_range(-1.0..=1.0) * a;
    let (nominal, cell) = match cfg.uncalibrated.as_deref() {
        Some(u) => (&u.camera, &u.cell),
        None => (&cfg.camera, &cfg.cell),
    };
    let focal = 1.0 + sym(r.focal_rel);
    let aspect = 1.0 + sym(0.001);
    let mut cam: CameraConfig = cfg.sim.camera.clone();
    cam.width = nominal.width;
    cam.height = nominal.height;
    cam.fx = nominal.fx * focal;
    cam.fy = nominal.fy * focal * aspect;
    cam.cx = nominal.cx + sym(r.centre_px);
    cam.cy = nominal.cy + sym(r.centre_px);
    let k1 = r.k1[0] + (sym(0.5) + 0.5) * (r.k1[1] - r.k1[0]);
    let k2 = r.k2[0] + (sym(0.5) + 0.5) * (r.k2[1] - r.k2[0]);
    cam.dist = [k1, k2, sym(r.p), sym(r.p), 0.0];
    let he = nominal.t_flange_camera.isometry();
    let dt = Vector3::new(sym(r.hand_eye_m), sym(r.hand_eye_m), sym(r.hand_eye_m));
    let dr = UnitQuaternion::from_euler_angles(
        sym(r.hand_eye_rad),
        sym(r.hand_eye_rad),
        sym(r.hand_eye_rad),
    );
    cam.t_flange_camera = Pose::from_isometry(&Isometry3::from_parts(
        Translation3::from(he.translation.vector + dt),
        he.rotation * dr,
    ));
    let table = cell.table.t_base_table.isometry();
    let table_true = Isometry3::from_parts(
        Translation3::from(table.translation.vector + Vector3::z() * sym(r.table_height_m)),
        table.rotation,
    );
    let tray = cell.tray.t_base_tray.isometry();
    let tray_dt = Vector3::new(sym(r.tray_xy_m), sym(r.tray_xy_m), sym(r.tray_height_m));
    let tray_true = Isometry3::from_parts(
        Translation3::from(tray.translation.vector + tray_dt),
        UnitQuaternion::from_euler_angles(0.0, 0.0, sym(r.tray_yaw_rad)) * tray.rotation,
    );
    let mut out = cfg.clone();
    out.sim.camera = cam;
    out.sim.truth.t_base_table = Some(Pose::from_isometry(&table_true));
    out.sim.truth.t_base_tray = Some(Pose::from_isometry(&tray_true));
    out
}

/// The effective truth of a simulated run (`sim-truth.json` beside its report), and what the
/// config told the planners, so a calibration can be judged against both.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimTruth {
    /// The `--perturb` seed, or null for a run whose truth is the config's `[sim.*]` as written.
    pub perturb_seed: Option<u64>,
    /// The true camera.
    pub camera: TrueCamera,
    /// The true table frame and tray frame in base coordinates.
    #[serde(rename = "T_base_table")]
    pub t_base_table: Pose,
    #[serde(rename = "T_base_tray")]
    pub t_base_tray: Pose,
    /// The same quantities as the config's `[camera]` and `[cell]` give them to the planners.
    pub nominal: NominalCell,
}

/// A camera's calibration quantities.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrueCamera {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// k1, k2, p1, p2, k3.
    pub dist: [f64; 5],
    #[serde(rename = "T_flange_camera")]
    pub t_flange_camera: Pose,
}

impl TrueCamera {
    fn of(c: &CameraConfig) -> Self {
        Self {
            width: c.width,
            height: c.height,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
            dist: c.dist,
            t_flange_camera: c.t_flange_camera,
        }
    }
}

/// The config's view of the same quantities.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NominalCell {
    pub camera: TrueCamera,
    #[serde(rename = "T_base_table")]
    pub t_base_table: Pose,
    #[serde(rename = "T_base_tray")]
    pub t_base_tray: Pose,
}

impl SimTruth {
    /// The truth `cfg` simulates (`perturb_seed` only records how it was made).
    pub fn of(cfg: &Config, perturb_seed: Option<u64>) -> Self {
        Self {
            perturb_seed,
            camera: TrueCamera::of(&cfg.sim.camera),
            t_base_table: Pose::from_isometry(&cfg.true_t_base_table()),
            t_base_tray: Pose::from_isometry(&cfg.true_t_base_tray()),
            nominal: NominalCell {
                camera: TrueCamera::of(&cfg.camera),
                t_base_table: cfg.cell.table.t_base_table,
                t_base_tray: cfg.cell.tray.t_base_tray,
            },
        }
    }

    /// Writes it as pretty JSON; the error names the file.
    pub fn write(&self, path: &std::path::Path) -> anyhow::Result<()> {
        use anyhow::Context;
        let json = serde_json::to_string_pretty(self).expect("the truth serialises");
        std::fs::write(path, json + "\n")
            .with_context(|| format!("unable to write the simulator truth {}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> Config {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/tidyarm.toml");
        Config::load(path).unwrap()
    }

    #[test]
    fn a_perturbation_stays_in_its_ranges_and_leaves_the_planners_view_alone() {
        let cfg = shipped();
        let r = PerturbationRanges::default();
        for seed in 1..=20 {
            let p = perturbed(&cfg, seed);
            assert!(p.issues().is_empty(), "seed {seed}: {:?}", p.issues());
            assert_eq!(p.camera, cfg.camera);
            assert_eq!(p.cell, cfg.cell);
            let c = &p.sim.camera;
            assert!((c.fx / cfg.camera.fx - 1.0).abs() <= r.focal_rel + 1e-12);
            assert!((c.cx - cfg.camera.cx).abs() <= r.centre_px);
            assert!((r.k1[0]..=r.k1[1]).contains(&c.dist[0]));
            let he = cfg.camera.t_flange_camera.isometry().inverse() * c.t_flange_camera.isometry();
            assert!(he.translation.vector.amax() <= r.hand_eye_m + 1e-12);
            assert!(he.rotation.angle() <= 3f64.sqrt() * r.hand_eye_rad + 1e-9);
            let dz = p.true_t_base_table().translation.z - cfg.cell.table.t_base_table.xyz_m[2];
            assert!(dz.abs() <= r.table_height_m + 1e-12);
            let tray = cfg.cell.tray.t_base_tray.isometry().inverse() * p.true_t_base_tray();
            assert!(tray.rotation.angle() <= r.tray_yaw_rad + 1e-9);
        }
        // seeded: the same seed is the same truth, another seed another
        assert_eq!(perturbed(&cfg, 3), perturbed(&cfg, 3));
        assert_ne!(perturbed(&cfg, 3).sim.camera, perturbed(&cfg, 4).sim.camera);
        // a calibration file over the config does not move the truth
        let calibrated = cfg
            .with_calibration_str("[camera]\nfx = 541.0\n[cell.table]\nT_base_table = { xyz_m = [0.55, 0.25, 0.003] }\n", "cal.toml")
            .unwrap();
        let (a, b) = (perturbed(&cfg, 3), perturbed(&calibrated, 3));
        assert_eq!(a.sim.camera, b.sim.camera);
        assert_eq!(a.sim.truth, b.sim.truth);
        assert_eq!(b.camera.fx, 541.0);
    }

    #[test]
    fn without_a_perturbation_the_truth_is_the_cell() {
        let cfg = shipped();
        let t = SimTruth::of(&cfg, None);
        assert_eq!(t.camera, t.nominal.camera);
        assert_eq!(t.t_base_table, t.nominal.t_base_table);
        assert_eq!(t.t_base_tray, t.nominal.t_base_tray);
        let p = SimTruth::of(&perturbed(&cfg, 1), Some(1));
        assert_ne!(p.camera, p.nominal.camera);
        assert_ne!(p.t_base_table, p.nominal.t_base_table);
    }
}
