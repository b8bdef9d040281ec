//! `tidyarm-sim calibrate`: `supervisor calibrate camera` on a simulated cell whose table holds
//! the chessboard, then the answer against the simulator's truth (which only a simulation has).
//! The supervisor is attached to the cell as on a real one; the truth is read only afterwards,
//! from the cell's `sim-truth.json`. Writes OUT/calibration.toml, OUT/calibration.md (the
//! supervisor's report plus the comparison), OUT/calibration-check.json, the cell's files in
//! OUT/cell.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::Args;
use nalgebra::{Isometry3, Vector3};
use serde::Serialize;

use crate::cell::{SIM_TRUTH, SimCell, SimCellOptions};
use tidyarm_client::procgroup::ManagedChild;

/// `tidyarm-sim calibrate`.
#[derive(Debug, Clone, Args)]
pub struct CalibrateArgs {
    /// The configuration: the planners start from its `[camera]`, `[cell.table]`, `[cell.tray]`;
    /// the simulator's truth is its `[sim.camera]` and `[sim.truth]` (or drawn by --perturb).
    #[arg(long, default_value = "config/tidyarm.toml")]
    pub config: PathBuf,
    /// The scenario with the board (`[target]`).
    #[arg(long, default_value = "scenarios/calibration/chessboard.toml")]
    pub scenario: PathBuf,
    /// Draw the simulator's truth away from the config by this seed.
    #[arg(long, value_name = "SEED")]
    pub perturb: Option<u64>,
    /// Views.
    #[arg(long, default_value_t = 15)]
    pub views: usize,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// The calibration against the truth.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationCheck {
    pub perturb_seed: Option<u64>,
    pub calibration_file: PathBuf,
    pub rms_px: f64,
    /// calibrated vs true, and the config's values vs true.
    pub fx_err_pct: f64,
    pub fy_err_pct: f64,
    pub cx_err_px: f64,
    pub cy_err_px: f64,
    pub hand_eye_err_mm: f64,
    pub hand_eye_err_deg: f64,
    pub table_height_err_mm: f64,
    pub nominal_fx_err_pct: f64,
    pub nominal_cx_err_px: f64,
    pub nominal_cy_err_px: f64,
    pub nominal_hand_eye_err_mm: f64,
    pub nominal_hand_eye_err_deg: f64,
    pub nominal_table_height_err_mm: f64,
}

/// `tidyarm-sim calibrate`.
pub fn run(a: &CalibrateArgs) -> Result<CalibrationCheck> {
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("unable to create {}", a.out.display()))?;
    let out = std::path::absolute(&a.out)?;
    let mut opts = SimCellOptions::new(&a.config, out.join("cell")).scenario(&a.scenario);
    opts.perturb = a.perturb;
    eprintln!(
        "tidyarm-sim: starting the simulated cell with the board in {}",
        out.join("cell").display()
    );
    let mut cell = SimCell::start(opts)?;
    let args: Vec<String> = vec![
        "calibrate".into(),
        "camera".into(),
        "--config".into(),
        cell.config_path().to_string_lossy().into_owned(),
        "--ipc-config".into(),
        cell.ipc_config().to_string_lossy().into_owned(),
        "--views".into(),
        a.views.to_string(),
        "--out".into(),
        out.to_string_lossy().into_owned(),
        "--yes".into(),
    ];
    let spec = cell
        .participant("supervisor", "supervisor")
        .args(args)
        .stderr_to(out.join("calibrate.log"))
        .stop_grace(Duration::from_secs(10));
    eprintln!("tidyarm-sim: supervisor attached: {}", spec.command_line());
    let mut sup = ManagedChild::spawn(spec)?;
    let status = loop {
        if let Some(st) = sup.wait_timeout(Duration::from_millis(50)) {
            break st;
        }
        if let Some((p, st)) = cell.exited().into_iter().next() {
            sup.signal(libc::SIGTERM);
            let _ = sup.wait_timeout(Duration::from_secs(10));
            bail!(
                "the cell's {p} exited ({st}) during the calibration; see {}",
                out.join("cell").join(format!("{p}.log")).display()
            );
        }
    };
    let truth_path = out.join("cell").join(SIM_TRUTH);
    drop(cell);
    if !status.success() {
        bail!(
            "supervisor calibrate camera failed ({status}); see {}",
            out.join("calibrate.log").display()
        );
    }
    let file = out.join("calibration.toml");
    let truth: robot_sim::truth::SimTruth = serde_json::from_str(
        &std::fs::read_to_string(&truth_path)
            .with_context(|| format!("unable to read {}", truth_path.display()))?,
    )
    .with_context(|| format!("unable to parse {}", truth_path.display()))?;
    let base = rt_config::Config::load(&a.config)?;
    let cal = base.with_calibration_file(&file)?;
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("calibration.json"))
            .context("unable to read the supervisor's calibration.json")?,
    )?;
    let t = &truth.camera;
    let he = |p: &rt_config::Pose| {
        let d = t.t_flange_camera.isometry().inverse() * p.isometry();
        (
            d.translation.vector.norm() * 1e3,
            d.rotation.angle().to_degrees(),
        )
    };
    let true_table = truth.t_base_table.isometry();
    let height = |p: &Isometry3<f64>| {
        let n = p.rotation * Vector3::z();
        n.dot(&(p.translation.vector - true_table.translation.vector))
            / n.dot(&(true_table.rotation * Vector3::z()))
            * 1e3
    };
    let (mm, deg) = he(&cal.camera.t_flange_camera);
    let (nmm, ndeg) = he(&truth.nominal.camera.t_flange_camera);
    let check = CalibrationCheck {
        perturb_seed: truth.perturb_seed,
        calibration_file: file,
        rms_px: report["calibration"]["rms_px"].as_f64().unwrap_or(f64::NAN),
        fx_err_pct: (cal.camera.fx / t.fx - 1.0) * 100.0,
        fy_err_pct: (cal.camera.fy / t.fy - 1.0) * 100.0,
        cx_err_px: cal.camera.cx - t.cx,
        cy_err_px: cal.camera.cy - t.cy,
        hand_eye_err_mm: mm,
        hand_eye_err_deg: deg,
        table_height_err_mm: height(&cal.cell.table.t_base_table.isometry()),
        nominal_fx_err_pct: (truth.nominal.camera.fx / t.fx - 1.0) * 100.0,
        nominal_cx_err_px: truth.nominal.camera.cx - t.cx,
        nominal_cy_err_px: truth.nominal.camera.cy - t.cy,
        nominal_hand_eye_err_mm: nmm,
        nominal_hand_eye_err_deg: ndeg,
        nominal_table_height_err_mm: height(&truth.nominal.t_base_table.isometry()),
    };
    let json = out.join("calibration-check.json");
    std::fs::write(&json, serde_json::to_string_pretty(&check)? + "\n")
        .with_context(|| format!("unable to write {}", json.display()))?;
    let md_path = out.join("calibration.md");
    let mut md = std::fs::read_to_string(&md_path).unwrap_or_default();
    md.push_str(&format!(
        "\n## Against the simulator's truth\n\n(`tidyarm-sim calibrate`; truth: `cell/{SIM_TRUTH}`{})\n\n\
         | error vs truth | config | calibrated |\n|---|---|---|\n\
         | fx [%] | {:+.3} | {:+.3} |\n| cx, cy [px] | {:+.2}, {:+.2} | {:+.2}, {:+.2} |\n\
         | hand-eye [mm] | {:.2} | {:.2} |\n| hand-eye [°] | {:.3} | {:.3} |\n\
         | table height [mm] | {:+.2} | {:+.2} |\n",
        check
            .perturb_seed
            .map_or(String::new(), |s| format!(", perturbation seed {s}")),
        check.nominal_fx_err_pct,
        check.fx_err_pct,
        check.nominal_cx_err_px,
        check.nominal_cy_err_px,
        check.cx_err_px,
        check.cy_err_px,
        check.nominal_hand_eye_err_mm,
        check.hand_eye_err_mm,
        check.nominal_hand_eye_err_deg,
        check.hand_eye_err_deg,
        check.nominal_table_height_err_mm,
        check.table_height_err_mm,
    ));
    std::fs::write(&md_path, md)
        .with_context(|| format!("unable to write {}", md_path.display()))?;
    Ok(check)
}
