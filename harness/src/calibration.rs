//! `tidyarm-sim eval-calibration`: does the camera calibration recover a perturbed truth?
//!
//! For each `--perturb` seed the simulator's truth is drawn away from the config
//! (`robot_sim::truth::perturbed`); the supervisor's own pose planner chooses the views from the
//! config (it knows only that); each view is rendered by the simulator's renderer with the
//! truth's camera at the joints the pose planner gave (so the true hand-eye transform places
//! it); the supervisor's detector and solver run on those frames; the answer is compared with
//! the truth. Nothing of the truth reaches the solver. Writes per seed `calibration-<seed>.toml`,
//! `sim-truth-<seed>.json` and `corners-<seed>.png`, and `eval-calibration.json` / `.md`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use nalgebra::Isometry3;
use rt_config::Config;
use serde::Serialize;
use supervisor::calibrate::{self, Board, PoseOptions, View};

/// `tidyarm-sim eval-calibration`.
#[derive(Debug, Clone, Args)]
pub struct EvalCalibrationArgs {
    /// The configuration the planners know.
    #[arg(long, default_value = "config/tidyarm.toml")]
    pub config: PathBuf,
    /// The scenario holding the board (`[target]`).
    #[arg(long, default_value = "scenarios/calibration/chessboard.toml")]
    pub scenario: PathBuf,
    /// Perturbation seeds, comma separated (0 = no perturbation).
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    pub perturb: Vec<u64>,
    /// Views per calibration.
    #[arg(long, default_value_t = 15)]
    pub views: usize,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write every rendered view as `view-<seed>-<i>.png`.
    #[arg(long)]
    pub keep_frames: bool,
    /// Render threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// Calibration against the truth, one seed.
#[derive(Debug, Clone, Serialize)]
pub struct SeedResult {
    pub perturb_seed: u64,
    pub views_planned: usize,
    pub views_used: usize,
    pub rms_px: f64,
    pub hand_eye_method: String,
    /// (calibrated − true) / true, %.
    pub fx_err_pct: f64,
    pub fy_err_pct: f64,
    /// calibrated − true, px.
    pub cx_err_px: f64,
    pub cy_err_px: f64,
    /// |calibrated − true| of the hand-eye translation (mm) and rotation (°).
    pub hand_eye_err_mm: f64,
    pub hand_eye_err_deg: f64,
    /// The nominal config's errors against the same truth, for scale.
    pub nominal_fx_err_pct: f64,
    pub nominal_hand_eye_err_mm: f64,
    pub nominal_hand_eye_err_deg: f64,
    /// calibrated − true table height at the table origin (mm), and the nominal's.
    pub table_height_err_mm: f64,
    pub nominal_table_height_err_mm: f64,
    pub calibration_file: String,
    /// The refusal, when the solver refused (the other figures are then NaN).
    pub refused: Option<String>,
}

/// `tidyarm-sim eval-calibration`.
pub fn run(args: &EvalCalibrationArgs) -> Result<Vec<SeedResult>> {
    let cfg = Config::load(&args.config)?;
    let scene = robot_sim::render::load_scene(&cfg, &args.scenario)
        .with_context(|| format!("unable to load {}", args.scenario.display()))?;
    let Some(target) = scene.target else {
        bail!(
            "{} has no [target]: a calibration needs a board on the table",
            args.scenario.display()
        );
    };
    let board = Board {
        inner_corners: target.inner_corners,
        square_m: target.square_m,
        center_m: target.center_m,
        yaw_rad: target.yaw_rad,
        thickness_m: 0.0,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("unable to create {}", args.out.display()))?;
    let opts = PoseOptions {
        count: args.views,
        ..PoseOptions::default()
    };
    let poses = calibrate::plan_poses(&cfg, &board, &opts);
    eprintln!(
        "eval-calibration: {} views planned around the board ({} × {} inner corners, {} mm)",
        poses.len(),
        board.inner_corners[0],
        board.inner_corners[1],
        board.square_m * 1e3
    );
    let arm = shared_types::kinematics::Lbr4::default();
    let mut results = Vec::new();
    for &seed in &args.perturb {
        let truth_cfg = if seed == 0 {
            cfg.clone()
        } else {
            robot_sim::truth::perturbed(&cfg, seed)
        };
        let truth = robot_sim::truth::SimTruth::of(&truth_cfg, (seed != 0).then_some(seed));
        truth.write(&args.out.join(format!("sim-truth-{seed}.json")))?;
        let setup = robot_sim::render::RenderSetup::from_config(&truth_cfg);
        let mut views = Vec::new();
        let mut first_frame = None;
        for (i, p) in poses.iter().enumerate() {
            let t_base_flange = arm.fk_flange(&p.q_rad);
            let cam = robot_sim::render::camera_pose_from_joints(&truth_cfg, &p.q_rad);
            let r = robot_sim::render::render_with(
                &setup,
                &scene,
                &cam,
                &robot_sim::render::RenderOptions {
                    frame_seed: seed * 1000 + i as u64,
                    threads: args.threads,
                    effects: None,
                },
            );
            let img = &r.image;
            if args.keep_frames {
                let p = args.out.join(format!("view-{seed}-{i:02}.png"));
                img.write_png(&p)
                    .with_context(|| format!("unable to write {}", p.display()))?;
            }
            let found = calibrate::detect_corners(
                &img.data,
                img.width,
                img.height,
                img.width as usize,
                &board,
            )?;
            let predicted = calibrate::predict_corners(&cfg, &board, &t_base_flange);
            let what = match (&found, &predicted) {
                (None, _) => "board not found",
                (Some(_), None) => "board found, but not predicted in view",
                (Some(_), Some(_)) => "board found",
            };
            let oriented = match (found, predicted) {
                (Some(f), Some(pr)) => calibrate::orient_corners(f, &pr, board.inner_corners, 60.0),
                _ => None,
            };
            let what = if what == "board found" && oriented.is_none() {
                "board found, but more than 60 px from where it was predicted"
            } else {
                what
            };
            eprintln!(
                "eval-calibration: seed {seed}: view {}/{}: {what}",
                i + 1,
                poses.len(),
            );
            if let Some(c) = oriented {
                if first_frame.is_none() {
                    first_frame = Some((img.clone(), c.clone()));
                }
                views.push(View {
                    t_base_flange,
                    corners: c,
                });
            }
        }
        if let Some((img, c)) = &first_frame {
            calibrate::write_corner_picture(
                &args.out.join(format!("corners-{seed}.png")),
                &img.data,
                img.width,
                img.height,
                c,
                board.inner_corners,
            )?;
        }
        let initial = cfg.camera.intrinsics();
        let result = calibrate::calibrate(&views, &board, &initial, &Default::default());
        let true_cam = &truth_cfg.sim.camera;
        let true_he = true_cam.t_flange_camera.isometry();
        let he_err = |x: &Isometry3<f64>| {
            let d = true_he.inverse() * x;
            (
                d.translation.vector.norm() * 1e3,
                d.rotation.angle().to_degrees(),
            )
        };
        let (nom_mm, nom_deg) = he_err(&cfg.camera.t_flange_camera.isometry());
        let true_table = truth_cfg.true_t_base_table();
        let height_err = |t: &Isometry3<f64>| {
            // the calibrated plane's height at the true table origin, along the true normal
            let n = t.rotation * nalgebra::Vector3::z();
            (n.dot(&(t.translation.vector - true_table.translation.vector))
                / n.dot(&(true_table.rotation * nalgebra::Vector3::z())))
                * 1e3
        };
        let nominal_table = cfg.cell.table.t_base_table.isometry();
        let file = args.out.join(format!("calibration-{seed}.toml"));
        let r = match result {
            Ok(cal) => {
                let table = calibrate::table_from_board(&nominal_table, &cal.t_base_board, 0.0);
                std::fs::write(
                    &file,
                    calibrate::calibration_toml(
                        &cal,
                        &table,
                        &format!("tidyarm-sim eval-calibration, perturbation seed {seed}"),
                    ),
                )
                .with_context(|| format!("unable to write {}", file.display()))?;
                // it must load over the config it was made for
                cfg.with_calibration_file(&file)?;
                let (mm, deg) = he_err(&cal.t_flange_camera);
                SeedResult {
                    perturb_seed: seed,
                    views_planned: poses.len(),
                    views_used: views.len(),
                    rms_px: cal.rms_px,
                    hand_eye_method: cal.hand_eye[0].method.to_string(),
                    fx_err_pct: (cal.intrinsics.fx / true_cam.fx - 1.0) * 100.0,
                    fy_err_pct: (cal.intrinsics.fy / true_cam.fy - 1.0) * 100.0,
                    cx_err_px: cal.intrinsics.cx - true_cam.cx,
                    cy_err_px: cal.intrinsics.cy - true_cam.cy,
                    hand_eye_err_mm: mm,
                    hand_eye_err_deg: deg,
                    nominal_fx_err_pct: (cfg.camera.fx / true_cam.fx - 1.0) * 100.0,
                    nominal_hand_eye_err_mm: nom_mm,
                    nominal_hand_eye_err_deg: nom_deg,
                    table_height_err_mm: height_err(&table),
                    nominal_table_height_err_mm: height_err(&nominal_table),
                    calibration_file: file.display().to_string(),
                    refused: None,
                }
            }
            Err(e) => SeedResult {
                perturb_seed: seed,
                views_planned: poses.len(),
                views_used: views.len(),
                rms_px: f64::NAN,
                hand_eye_method: String::new(),
                fx_err_pct: f64::NAN,
                fy_err_pct: f64::NAN,
                cx_err_px: f64::NAN,
                cy_err_px: f64::NAN,
                hand_eye_err_mm: f64::NAN,
                hand_eye_err_deg: f64::NAN,
                nominal_fx_err_pct: (cfg.camera.fx / true_cam.fx - 1.0) * 100.0,
                nominal_hand_eye_err_mm: nom_mm,
                nominal_hand_eye_err_deg: nom_deg,
                table_height_err_mm: f64::NAN,
                nominal_table_height_err_mm: height_err(&nominal_table),
                calibration_file: String::new(),
                refused: Some(e.to_string()),
            },
        };
        eprintln!(
            "eval-calibration: seed {seed}: {}",
            serde_json::to_string(&r).expect("serialises")
        );
        results.push(r);
    }
    let json = serde_json::to_string_pretty(&results).expect("serialises");
    let path = args.out.join("eval-calibration.json");
    std::fs::write(&path, json + "\n")
        .with_context(|| format!("unable to write {}", path.display()))?;
    let md = markdown(&results);
    let path = args.out.join("eval-calibration.md");
    std::fs::write(&path, md).with_context(|| format!("unable to write {}", path.display()))?;
    Ok(results)
}

fn markdown(rs: &[SeedResult]) -> String {
    use std::fmt::Write as _;
    let mut s = String::from(
        "# Camera calibration against the simulator's truth\n\n\
         `tidyarm-sim eval-calibration`: per perturbation seed, the calibrated value minus the true \
         one (the nominal config's error in brackets).\n\n\
         | seed | views | RMS [px] | hand-eye by | fx [%] | fy [%] | cx [px] | cy [px] | hand-eye [mm] | hand-eye [°] | table height [mm] |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rs {
        if let Some(why) = &r.refused {
            let _ = writeln!(
                s,
                "| {} | {} | refused: {why} |||||||||",
                r.perturb_seed, r.views_used
            );
            continue;
        }
        let _ = writeln!(
            s,
            "| {} | {}/{} | {:.3} | {} | {:+.3} ({:+.2}) | {:+.3} | {:+.2} | {:+.2} | {:.2} ({:.2}) | {:.3} ({:.2}) | {:+.2} ({:+.2}) |",
            r.perturb_seed,
            r.views_used,
            r.views_planned,
            r.rms_px,
            r.hand_eye_method,
            r.fx_err_pct,
            r.nominal_fx_err_pct,
            r.fy_err_pct,
            r.cx_err_px,
            r.cy_err_px,
            r.hand_eye_err_mm,
            r.nominal_hand_eye_err_mm,
            r.hand_eye_err_deg,
            r.nominal_hand_eye_err_deg,
            r.table_height_err_mm,
            r.nominal_table_height_err_mm
        );
    }
    s
}
