//! `tidyarm-sim calibrate`: `supervisor calibrate camera` on a simulated cell whose table holds
//! the chessboard, then `supervisor calibrate touch` with that camera calibration (the table
//! plane and the tray by touch and a frame of the tray), then the answer against the simulator's
//! truth (which only a simulation has). The supervisor is attached to the cell as on a real one;
//! the truth is read only afterwards, from the cell's `sim-truth.json`. Writes
//! OUT/calibration.toml, OUT/calibration.md (the supervisor's reports plus the comparison),
//! OUT/calibration-check.json, the cell's files in OUT/cell.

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
    /// Only the camera: no touches, no tray (`[cell.tray]` stays the config's).
    #[arg(long)]
    pub no_touch: bool,
    /// Touches on the table (`supervisor calibrate touch --table-points`).
    #[arg(long, default_value_t = 4)]
    pub table_points: usize,
    /// Touches on the tray floor (`--tray-points`).
    #[arg(long, default_value_t = 2)]
    pub tray_points: usize,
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
    /// The table's tilt from the true one, °.
    pub table_tilt_err_deg: f64,
    /// The tray: the farthest of its floor's four corners from the true one (3-D), mm; its
    /// origin's error in x, y and z, mm; its turn's error, °. With the config's values too.
    pub tray_corner_err_mm: f64,
    pub tray_origin_err_mm: [f64; 3],
    pub tray_yaw_err_deg: f64,
    pub nominal_tray_corner_err_mm: f64,
    pub nominal_tray_yaw_err_deg: f64,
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
    attach(
        &mut cell,
        &out,
        args,
        "calibrate.log",
        "supervisor calibrate camera",
    )?;
    let file = out.join("calibration.toml");
    if !a.no_touch {
        let args: Vec<String> = vec![
            "calibrate".into(),
            "touch".into(),
            "--config".into(),
            cell.config_path().to_string_lossy().into_owned(),
            "--calibration".into(),
            file.to_string_lossy().into_owned(),
            "--ipc-config".into(),
            cell.ipc_config().to_string_lossy().into_owned(),
            "--table-points".into(),
            a.table_points.to_string(),
            "--tray-points".into(),
            a.tray_points.to_string(),
            "--out".into(),
            out.to_string_lossy().into_owned(),
            "--yes".into(),
        ];
        attach(
            &mut cell,
            &out,
            args,
            "calibrate-touch.log",
            "supervisor calibrate touch",
        )?;
    }
    let truth_path = out.join("cell").join(SIM_TRUTH);
    drop(cell);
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
    let tilt = |p: &Isometry3<f64>| {
        (p.rotation * Vector3::z())
            .angle(&(true_table.rotation * Vector3::z()))
            .to_degrees()
    };
    let true_tray = truth.t_base_tray.isometry();
    let size = base.cell.tray.size_m;
    let corner_err = |p: &Isometry3<f64>| {
        [
            [0.0, 0.0],
            [size[0], 0.0],
            [size[0], size[1]],
            [0.0, size[1]],
        ]
        .iter()
        .map(|[x, y]| {
            let c = nalgebra::Point3::new(*x, *y, 0.0);
            ((p * c) - (true_tray * c)).norm() * 1e3
        })
        .fold(0.0f64, f64::max)
    };
    let yaw_err = |p: &Isometry3<f64>| {
        let x = p.rotation * Vector3::x();
        let xt = true_tray.rotation * Vector3::x();
        (x.y.atan2(x.x) - xt.y.atan2(xt.x)).to_degrees()
    };
    let tray_cal = cal.cell.tray.t_base_tray.isometry();
    let tray_nominal = truth.nominal.t_base_tray.isometry();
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
        table_tilt_err_deg: tilt(&cal.cell.table.t_base_table.isometry()),
        tray_corner_err_mm: corner_err(&tray_cal),
        tray_origin_err_mm: ((tray_cal.translation.vector - true_tray.translation.vector) * 1e3)
            .into(),
        tray_yaw_err_deg: yaw_err(&tray_cal),
        nominal_tray_corner_err_mm: corner_err(&tray_nominal),
        nominal_tray_yaw_err_deg: yaw_err(&tray_nominal),
    };
    let json = out.join("calibration-check.json");
    std::fs::write(&json, serde_json::to_string_pretty(&check)? + "\n")
        .with_context(|| format!("unable to write {}", json.display()))?;
    let md_path = out.join("calibration.md");
    let mut md = std::fs::read_to_string(&md_path).unwrap_or_default();
    if let Ok(touch) = std::fs::read_to_string(out.join("calibration-touch.md")) {
        md.push('\n');
        md.push_str(&touch.replacen("# ", "## ", 1));
    }
    md.push_str(&format!(
        "\n## Against the simulator's truth\n\n(`tidyarm-sim calibrate`; truth: `cell/{SIM_TRUTH}`{})\n\n\
         | error vs truth | config | calibrated |\n|---|---|---|\n\
         | fx [%] | {:+.3} | {:+.3} |\n| cx, cy [px] | {:+.2}, {:+.2} | {:+.2}, {:+.2} |\n\
         | hand-eye [mm] | {:.2} | {:.2} |\n| hand-eye [°] | {:.3} | {:.3} |\n\
         | table height [mm] | {:+.2} | {:+.2} |\n\
         | table tilt [°] | – | {:.3} |\n\
         | tray, farthest floor corner [mm] | {:.2} | {:.2} |\n\
         | tray turn [°] | {:+.3} | {:+.3} |\n",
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
        check.table_tilt_err_deg,
        check.nominal_tray_corner_err_mm,
        check.tray_corner_err_mm,
        check.nominal_tray_yaw_err_deg,
        check.tray_yaw_err_deg,
    ));
    std::fs::write(&md_path, md)
        .with_context(|| format!("unable to write {}", md_path.display()))?;
    Ok(check)
}

/// Runs `supervisor ARGS` attached to the cell (its stderr to OUT/LOG) until it exits; an error if
/// it fails or a process of the cell exits meanwhile.
fn attach(
    cell: &mut SimCell,
    out: &std::path::Path,
    args: Vec<String>,
    log: &str,
    what: &str,
) -> Result<()> {
    let spec = cell
        .participant("supervisor", "supervisor")
        .args(args)
        .stderr_to(out.join(log))
        .stop_grace(Duration::from_secs(10));
    eprintln!("tidyarm-sim: {what} attached: {}", spec.command_line());
    let mut sup = ManagedChild::spawn(spec)?;
    let status = loop {
        if let Some(st) = sup.wait_timeout(Duration::from_millis(50)) {
            break st;
        }
        if let Some((p, st)) = cell.exited().into_iter().next() {
            sup.signal(libc::SIGTERM);
            let _ = sup.wait_timeout(Duration::from_secs(10));
            bail!(
                "the cell's {p} exited ({st}) during {what}; see {}",
                out.join("cell").join(format!("{p}.log")).display()
            );
        }
    };
    if !status.success() {
        bail!("{what} failed ({status}); see {}", out.join(log).display());
    }
    Ok(())
}
