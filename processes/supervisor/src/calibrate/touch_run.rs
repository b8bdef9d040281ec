//! `supervisor calibrate touch`: the table plane and the tray registered on a running cell (a
//! real one, or the simulated one through the same services). Guarded touches of the TCP on the
//! table at three or more points give its plane; touches on the tray floor give the floor's
//! height; a frame from straight above the tray, taken with the calibrated camera, gives its
//! position and turn. The touches and the view are listed first; the arm moves only after the
//! operator confirms. Writes the calibration file with `[cell.table] T_base_table` and
//! `[cell.tray] T_base_tray` set (every other key of the calibration it started from kept) and
//! the report. Any servo stop (`supervisor ctl stop`, the KRC) ends the run without a file.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use nalgebra::{Point3, Vector3};
use rt_config::{Config, Pose};
use serde::Serialize;
use shared_types::ipc::IpcSetup;
use tidyarm_client::motion::{MotionClient, MotionStatus, MotionTicket};

use super::output::{pose_value, table_at, update_calibration_file, write_tray_picture};
use super::run::{CellLink, capture_after, confirm, execute, grey, move_arm, planning_joints};
use super::touch::{
    ContactFit, PlaneFit, TouchOptions, TouchPoint, TouchSample, contact_height, fit_plane,
    table_from_plane, table_points, tray_points,
};
use super::tray::{
    GreyImage, TrayFound, TraySearch, TrayView, find_tray, floor_at, plan_tray_view,
};
use crate::app::task::Task;

/// What `calibrate touch` is asked to do.
#[derive(Debug, Clone)]
pub struct TouchCalibrationOptions {
    pub config: PathBuf,
    /// A calibration loaded over the config (the camera's, for the tray's frame) whose keys the
    /// output keeps; without it, the config's own `[paths] calibration` if it names one.
    pub calibration: Option<PathBuf>,
    pub ipc: IpcSetup,
    pub touch: TouchOptions,
    /// Speed of the guarded descents, m/s.
    pub speed_mps: f64,
    /// The table's touches may be this far from one plane, m.
    pub max_plane_residual_m: f64,
    /// The tray floor's touches may differ by this much, m.
    pub max_floor_spread_m: f64,
    pub out: PathBuf,
    /// Move without asking (the harness, scripts).
    pub yes: bool,
    /// Robot time the arm rests over the tray before its frame counts (s).
    pub settle_s: f64,
    /// Wall time for the servo's first state and for each move.
    pub timeout: Duration,
}

/// One touch as made.
#[derive(Debug, Clone, Serialize)]
pub struct Touch {
    pub point: TouchPoint,
    pub contact: ContactFit,
    /// The surface found less the nominal height, mm.
    pub offset_mm: f64,
    /// Distance from the fitted plane (table touches), mm.
    pub residual_mm: Option<f64>,
}

/// What a touch calibration found and wrote.
#[derive(Debug, Clone, Serialize)]
pub struct TouchReport {
    pub table_touches: Vec<Touch>,
    pub plane: PlaneFit,
    #[serde(rename = "T_base_table")]
    pub t_base_table: Pose,
    pub tray_touches: Vec<Touch>,
    /// The tray floor's height (base z), m, and the spread of its touches, mm.
    pub tray_floor_z_m: f64,
    pub tray_floor_spread_mm: f64,
    pub tray_view: TrayView,
    pub tray_frame_seq: u64,
    pub tray: TrayFound,
    #[serde(rename = "T_base_tray")]
    pub t_base_tray: Pose,
    pub calibration_file: PathBuf,
}

/// Lists the touches and the view, asks (unless `yes`), touches, takes the tray's frame and
/// writes the calibration.
pub fn calibrate_touch(opts: &TouchCalibrationOptions) -> Result<TouchReport> {
    let mut cfg = Config::load(&opts.config)?;
    if let Some(c) = &opts.calibration {
        cfg = cfg.with_calibration_file(c)?;
    }
    let from = opts
        .calibration
        .clone()
        .or_else(|| cfg.calibration_source.clone());
    check_options(opts)?;
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("unable to create {}", opts.out.display()))?;
    let task = Task::from_config(&cfg)?;
    let table_pts = table_points(&cfg, &task, &opts.touch);
    if table_pts.len() < 3 {
        bail!(
            "only {} reachable touch point(s) on the table (at least 3 needed): is [cell.table] right?",
            table_pts.len()
        );
    }
    let tray_pts = tray_points(&cfg, &task, &opts.touch);
    if tray_pts.is_empty() {
        bail!("no reachable touch point on the tray floor: is [cell.tray] right?");
    }
    let points_file = opts.out.join("calibration-touch-points.json");
    std::fs::write(
        &points_file,
        serde_json::to_string_pretty(&[&table_pts[..], &tray_pts[..]].concat())? + "\n",
    )
    .with_context(|| format!("unable to write {}", points_file.display()))?;
    eprintln!(
        "calibrate touch: {} touches at {:.0} mm/s, each from {:.0} mm above to {:.0} mm below where the config puts the surface (also in {}):",
        table_pts.len() + tray_pts.len(),
        opts.speed_mps * 1e3,
        opts.touch.search_m * 1e3,
        opts.touch.search_m * 1e3,
        points_file.display()
    );
    for (i, p) in table_pts.iter().chain(&tray_pts).enumerate() {
        eprintln!(
            "  {:2}: {:<10} at ({:.3}, {:.3}) m, nominal height {:.1} mm",
            i + 1,
            p.surface,
            p.xyz_m[0],
            p.xyz_m[1],
            p.xyz_m[2] * 1e3
        );
    }
    eprintln!("  then the camera straight above the tray's centre for one frame");
    if !opts.yes
        && !confirm(
            "calibrate touch: touch these points with the TCP? Keep the table clear there and the tray empty.",
        )?
    {
        bail!("the operator did not confirm the motion; nothing moved");
    }

    // the link stays whole (its node and service with it) while its parts are used
    let mut link = CellLink::attach(&cfg, &opts.ipc, "supervisor-calibrate-touch", opts.timeout)?;
    let CellLink { motion, frames, .. } = &mut link;

    let mut in_contact = false;
    let mut touch_all = |motion: &mut MotionClient, pts: &[TouchPoint]| -> Result<Vec<Touch>> {
        let mut out = Vec::new();
        for (i, p) in pts.iter().enumerate() {
            let contact = touch(motion, &task, opts, p, in_contact)
                .with_context(|| format!("touch {} of the {}", i + 1, p.surface))?;
            in_contact = true;
            eprintln!(
                "calibrate touch: {} touch {}: surface at {:.2} mm ({:+.2} mm from the config), stopped {:.2} mm into it, contact stiffness {:.0} N/mm",
                p.surface,
                i + 1,
                contact.surface_z_m * 1e3,
                (contact.surface_z_m - p.xyz_m[2]) * 1e3,
                (contact.surface_z_m - contact.stopped_z_m) * 1e3,
                contact.stiffness_n_per_m * 1e-3
            );
            out.push(Touch {
                point: *p,
                offset_mm: (contact.surface_z_m - p.xyz_m[2]) * 1e3,
                contact,
                residual_mm: None,
            });
        }
        Ok(out)
    };
    let mut table_touches = touch_all(motion, &table_pts)?;
    let tray_touches = touch_all(motion, &tray_pts)?;

    let touched: Vec<Point3<f64>> = table_touches
        .iter()
        .map(|t| Point3::new(t.point.xyz_m[0], t.point.xyz_m[1], t.contact.surface_z_m))
        .collect();
    let plane = fit_plane(&touched)
        .ok_or_else(|| anyhow!("the table's touches lie on one line: no plane through them"))?;
    for (t, r) in table_touches.iter_mut().zip(&plane.residuals_m) {
        t.residual_mm = Some(r * 1e3);
    }
    let floors: Vec<f64> = tray_touches.iter().map(|t| t.contact.surface_z_m).collect();
    let floor_z = floors.iter().sum::<f64>() / floors.len() as f64;
    let spread = floors.iter().fold(f64::NEG_INFINITY, |m, z| m.max(*z))
        - floors.iter().fold(f64::INFINITY, |m, z| m.min(*z));

    // the tray's frame, from straight above it
    move_arm(
        motion,
        &task,
        "up from the tray floor",
        |here| task.up(here, 0.0, true),
        opts.timeout,
    )?;
    let search = TraySearch::default();
    let view = plan_tray_view(&cfg, &task, floor_z, &search).ok_or_else(|| {
        anyhow!("no reachable camera pose above the tray shows all of it with its search band")
    })?;
    move_arm(
        motion,
        &task,
        "over the tray",
        |_| task.move_to("over the tray", view.tool),
        opts.timeout,
    )?;
    let settle_ns = motion.robot_time_ns() + (opts.settle_s * 1e9) as u64;
    let (h, data) = capture_after(motion, frames, settle_ns, opts.timeout, "the tray view")?;
    let (data, stride) = grey(&data, &h)?;
    let img = GreyImage {
        data: &data,
        width: h.width,
        height: h.height,
        stride,
    };
    let t_base_camera = cfg.arm().fk_flange(&h.q_rad) * cfg.camera.t_flange_camera.isometry();
    let nominal = floor_at(&cfg, floor_z);
    let k = cfg.camera.intrinsics();
    let nominal_px = {
        let [sx, sy] = cfg.cell.tray.size_m;
        let t = t_base_camera.inverse() * nominal;
        [[0.0, 0.0], [sx, 0.0], [sx, sy], [0.0, sy]].map(|[x, y]| {
            k.project(&(t * Point3::new(x, y, 0.0)))
                .unwrap_or([f64::NAN; 2])
        })
    };
    let found = find_tray(
        &img,
        &k,
        &t_base_camera,
        &nominal,
        cfg.cell.tray.size_m,
        &search,
    );

    // back to the start before anything else can fail
    move_arm(
        motion,
        &task,
        "to start",
        |here| task.to_start(here, 0.0, false),
        opts.timeout,
    )?;

    let found = found.map_err(|e| {
        let _ = std::fs::write(opts.out.join("calibration-tray-frame.pgm"), pgm(&img));
        anyhow!(
            "calibration refused: the tray was not found in frame {} ({e}); the frame is in {}",
            h.seq,
            opts.out.join("calibration-tray-frame.pgm").display()
        )
    })?;
    if plane.max_residual_m() > opts.max_plane_residual_m {
        bail!(
            "calibration refused: the table's touches are up to {:.2} mm from one plane (at most {:.2} mm): a touch landed on something, or the table is not flat",
            plane.max_residual_m() * 1e3,
            opts.max_plane_residual_m * 1e3
        );
    }
    if spread > opts.max_floor_spread_m {
        bail!(
            "calibration refused: the tray floor's touches differ by {:.2} mm (at most {:.2} mm): is the tray empty and level?",
            spread * 1e3,
            opts.max_floor_spread_m * 1e3
        );
    }
    let t_base_table = table_from_plane(&cfg.cell.table.t_base_table.isometry(), &plane);
    let file = opts.out.join("calibration.toml");
    update_calibration_file(
        &opts.config,
        from.as_deref(),
        &file,
        &format!(
            "[cell.table] and [cell.tray] by supervisor calibrate touch: {} table touches (plane residual ≤ {:.2} mm), {} on the tray floor, the tray from frame {}",
            table_touches.len(),
            plane.max_residual_m() * 1e3,
            tray_touches.len(),
            h.seq
        ),
        |t| {
            table_at(t, &["cell", "table"])?.insert("T_base_table".into(), pose_value(&t_base_table));
            table_at(t, &["cell", "tray"])?.insert("T_base_tray".into(), pose_value(&found.t_base_tray));
            Ok(())
        },
    )
    .context("unable to write the calibration")?;
    write_tray_picture(
        &opts.out.join("calibration-tray.png"),
        &img,
        &nominal_px,
        &found,
    )?;
    let report = TouchReport {
        table_touches,
        t_base_table: Pose::from_isometry(&t_base_table),
        plane,
        tray_touches,
        tray_floor_z_m: floor_z,
        tray_floor_spread_mm: spread * 1e3,
        tray_view: view,
        tray_frame_seq: h.seq,
        t_base_tray: Pose::from_isometry(&found.t_base_tray),
        tray: found,
        calibration_file: file,
    };
    write_report(&opts.out, &cfg, &report)?;
    Ok(report)
}

fn check_options(opts: &TouchCalibrationOptions) -> Result<()> {
    let t = &opts.touch;
    if t.table_points < 3 {
        bail!(
            "--table-points {} is too few for a plane (at least 3)",
            t.table_points
        );
    }
    if t.tray_points < 1 {
        bail!("--tray-points must be at least 1");
    }
    if !(t.search_m.is_finite() && (0.003..=0.05).contains(&t.search_m)) {
        bail!("--search-m {} is outside 0.003 ..= 0.05 m", t.search_m);
    }
    if !(opts.speed_mps.is_finite() && opts.speed_mps > 0.0 && opts.speed_mps <= 0.03) {
        bail!(
            "--speed-mps {} is outside (0, 0.03] m/s: a touch is slow",
            opts.speed_mps
        );
    }
    Ok(())
}

/// One touch: over the point, down to the guarded segment, the guarded descent with every state
/// kept, and the surface's height from them.
fn touch(
    motion: &mut MotionClient,
    task: &Task,
    opts: &TouchCalibrationOptions,
    p: &TouchPoint,
    in_contact: bool,
) -> Result<ContactFit> {
    let q = planning_joints(motion);
    let here = task.tcp(&q);
    let at = Vector3::from(p.xyz_m);
    let (approach, descent) =
        task.touch_moves(&here, &at, opts.touch.search_m, opts.speed_mps, in_contact);
    let (planned, _) = task
        .plan(&q, approach)
        .map_err(|e| anyhow!("unable to plan the approach since {e}"))?;
    execute(
        motion,
        &planned.commands(1, 0),
        "touch approach",
        opts.timeout,
    )?;
    let q = planning_joints(motion);
    let (planned, _) = task
        .plan(&q, descent)
        .map_err(|e| anyhow!("unable to plan the descent since {e}"))?;
    let ticket = motion
        .begin(&planned.commands(1, 0))
        .context("unable to send the descent")?;
    let samples = follow_descent(motion, task, &ticket, opts.timeout)?;
    contact_height(&samples, task.geo.guard_force_n).map_err(|e| {
        anyhow!(
            "no surface within {:.0} mm of {:.1} mm ({e})",
            opts.touch.search_m * 1e3,
            p.xyz_m[2] * 1e3
        )
    })
}

/// Ticks through a guarded descent, keeping the TCP height and the force of every state that
/// ran it, until the guard stopped it at rest.
fn follow_descent(
    motion: &mut MotionClient,
    task: &Task,
    ticket: &MotionTicket,
    timeout: Duration,
) -> Result<Vec<TouchSample>> {
    let deadline = Instant::now() + timeout;
    let mut samples = Vec::new();
    loop {
        if Instant::now() > deadline {
            bail!("the descent did not end within {timeout:?}");
        }
        motion.tick(Duration::from_millis(5))?;
        for s in motion.received() {
            if ticket.contains(s.active_id) {
                samples.push(TouchSample {
                    tcp_z_m: task.tcp(&s.q_msr_rad).translation.z,
                    force_z_n: s.ext_force_base_n[2],
                });
            }
        }
        match motion.status(ticket) {
            MotionStatus::GuardTriggered { at_rest: true, .. } => return Ok(samples),
            MotionStatus::Finished { .. } => {
                bail!("the descent reached its end without the guard tripping: nothing was touched")
            }
            st if st.is_terminal() => {
                bail!(
                    "the descent ended as {} (the arm stays where it stopped)",
                    st.name()
                )
            }
            _ => {}
        }
    }
}

/// The frame as a PGM (for an operator to look at when the tray was not found).
fn pgm(img: &GreyImage<'_>) -> Vec<u8> {
    let mut out = format!("P5\n{} {}\n255\n", img.width, img.height).into_bytes();
    for y in 0..img.height as usize {
        out.extend_from_slice(&img.data[y * img.stride..y * img.stride + img.width as usize]);
    }
    out
}

fn write_report(out: &Path, cfg: &Config, r: &TouchReport) -> Result<()> {
    let json_path = out.join("calibration-touch.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(r)? + "\n")
        .with_context(|| format!("unable to write {}", json_path.display()))?;
    let mut s = String::new();
    let _ = writeln!(s, "# Table and tray by touch\n");
    let _ = writeln!(
        s,
        "Guarded touches of the TCP; each surface height is where the force, less its value before the contact, extrapolates to zero along the descent. Written: `{}`.\n",
        r.calibration_file.display()
    );
    let _ = writeln!(
        s,
        "| touch | surface | at (x, y) [m] | found [mm] | vs config [mm] | stopped into it [mm] | stiffness [N/mm] | plane residual [mm] |\n|---|---|---|---|---|---|---|---|"
    );
    for (i, t) in r.table_touches.iter().chain(&r.tray_touches).enumerate() {
        let _ = writeln!(
            s,
            "| {} | {} | {:.3}, {:.3} | {:.2} | {:+.2} | {:.2} | {:.1} | {} |",
            i + 1,
            t.point.surface,
            t.point.xyz_m[0],
            t.point.xyz_m[1],
            t.contact.surface_z_m * 1e3,
            t.offset_mm,
            (t.contact.surface_z_m - t.contact.stopped_z_m) * 1e3,
            t.contact.stiffness_n_per_m * 1e-3,
            t.residual_mm.map_or("–".into(), |e| format!("{e:+.3}"))
        );
    }
    let table_cfg = cfg.cell.table.t_base_table;
    let _ = writeln!(
        s,
        "\nTable plane: tilt {:.3}°, largest residual {:.3} mm; height at the table origin {:.2} mm (config {:.2} mm).",
        r.plane.tilt_rad().to_degrees(),
        r.plane.max_residual_m() * 1e3,
        r.t_base_table.xyz_m[2] * 1e3,
        table_cfg.xyz_m[2] * 1e3
    );
    let _ = writeln!(
        s,
        "Tray floor: {:.2} mm (config {:.2} mm), its touches within {:.3} mm of each other.\n",
        r.tray_floor_z_m * 1e3,
        cfg.cell.tray.t_base_tray.xyz_m[2] * 1e3,
        r.tray_floor_spread_mm
    );
    let f = &r.tray;
    let c = cfg.cell.tray.t_base_tray;
    let _ = writeln!(
        s,
        "Tray from frame {} (camera {:.2} m above the floor): contrast {:.0} grey levels, {} edge points, sides {:.1} × {:.1} mm (config {:.1} × {:.1}), corners within {:.3} mm RMS of the rectangle, edge line RMS {:.3} mm.\n",
        r.tray_frame_seq,
        r.tray_view.height_m,
        f.contrast,
        f.edge_points.iter().sum::<usize>(),
        f.measured_size_m[0] * 1e3,
        f.measured_size_m[1] * 1e3,
        cfg.cell.tray.size_m[0] * 1e3,
        cfg.cell.tray.size_m[1] * 1e3,
        f.corner_rms_mm,
        f.edge_rms_mm.iter().fold(0.0f64, |m, e| m.max(*e))
    );
    let _ = writeln!(
        s,
        "| tray frame | config | found |\n|---|---|---|\n| origin xyz [mm] | {:.1}, {:.1}, {:.1} | {:.1}, {:.1}, {:.1} |\n| turn [°] | {:.2} | {:.2} |",
        c.xyz_m[0] * 1e3,
        c.xyz_m[1] * 1e3,
        c.xyz_m[2] * 1e3,
        r.t_base_tray.xyz_m[0] * 1e3,
        r.t_base_tray.xyz_m[1] * 1e3,
        r.t_base_tray.xyz_m[2] * 1e3,
        c.rpy_rad[2].to_degrees(),
        r.t_base_tray.rpy_rad[2].to_degrees()
    );
    let _ = writeln!(s, "\n![the tray found](calibration-tray.png)");
    let md_path = out.join("calibration-touch.md");
    std::fs::write(&md_path, s)
        .with_context(|| format!("unable to write {}", md_path.display()))?;
    Ok(())
}
