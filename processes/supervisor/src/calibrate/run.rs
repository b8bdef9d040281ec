//! `supervisor calibrate camera`: the camera calibration on a running cell (a real one, or the
//! simulated one through the same services). The views are planned and shown first; the arm
//! moves only after the operator confirms. At each view the arm comes to rest, a frame captured
//! after it settled is taken from `camera/frame` with the joints measured at its capture, and
//! the board's corners are found; then the solver runs and the calibration file and its report
//! are written. Any servo stop (`supervisor ctl stop`, a contact, the KRC) ends the run without
//! a calibration; the arm is left where it stopped.

use std::io::{BufRead, Write as _};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use rt_config::Config;
use serde::Serialize;
use shared_types::frame::{
    FRAME_JOINTS_VALID, FrameHeader, FrameSubscriber, frame_subscriber, open_camera_frame,
};
use shared_types::ipc::IpcSetup;
use shared_types::kinematics::JointVector;
use tidyarm_client::motion::{MotionClient, MotionClientOptions, MotionStatus};

use super::board::{Board, detect_corners};
use super::poses::{CalibrationPose, PoseOptions, orient_corners, plan_poses, predict_corners};
use super::solve::{Acceptance, Calibration, View, calibrate, table_from_board};
use crate::app::task::Task;

/// What `calibrate camera` is asked to do.
#[derive(Debug, Clone)]
pub struct CameraCalibrationOptions {
    pub config: PathBuf,
    pub ipc: IpcSetup,
    pub board: Board,
    pub views: usize,
    pub out: PathBuf,
    /// Move without asking (the harness, scripts).
    pub yes: bool,
    /// Robot time the arm rests at a view before its frame counts (s).
    pub settle_s: f64,
    /// Wall time for the servo's first state and for each move.
    pub timeout: Duration,
}

/// One view as captured.
#[derive(Debug, Clone, Serialize)]
pub struct CapturedView {
    pub index: usize,
    pub frame_seq: u64,
    pub q_rad: JointVector,
    pub found: bool,
    /// Why the view gave no corners, when it did not.
    pub missing: Option<String>,
    /// RMS reprojection error of this view after the calibration (px).
    pub rms_px: Option<f64>,
}

/// What a camera calibration wrote.
#[derive(Debug, Clone, Serialize)]
pub struct CameraCalibrationReport {
    pub board: Board,
    pub planned: Vec<CalibrationPose>,
    pub captured: Vec<CapturedView>,
    pub calibration: Calibration,
    pub calibration_file: PathBuf,
}

/// The first view's frame with its corners, for the picture.
struct FirstFrame {
    grey: Vec<u8>,
    width: u32,
    height: u32,
    corners: Vec<[f64; 2]>,
}

/// Plans the views, shows them, asks (unless `yes`), moves and calibrates.
pub fn calibrate_camera(opts: &CameraCalibrationOptions) -> Result<CameraCalibrationReport> {
    let cfg = Config::load(&opts.config)?;
    opts.board
        .check()
        .map_err(|e| anyhow!("unable to use the board since {e}"))?;
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("unable to create {}", opts.out.display()))?;
    let poses = plan_poses(
        &cfg,
        &opts.board,
        &PoseOptions {
            count: opts.views,
            ..PoseOptions::default()
        },
    );
    if poses.len() < Acceptance::default().min_views {
        bail!(
            "only {} reachable view(s) of the board were found (at least {} needed): is the board where --board-center says, inside the start view?",
            poses.len(),
            Acceptance::default().min_views
        );
    }
    let poses_file = opts.out.join("calibration-poses.json");
    std::fs::write(&poses_file, serde_json::to_string_pretty(&poses)? + "\n")
        .with_context(|| format!("unable to write {}", poses_file.display()))?;
    eprintln!(
        "calibrate camera: {} views (also in {}):",
        poses.len(),
        poses_file.display()
    );
    for (i, p) in poses.iter().enumerate() {
        eprintln!(
            "  {:2}: camera {:.2} m from the aim point, tilt {:4.1}°, turn {:+5.1}°, tool {:.3} m above the table, board centre at ({:.0}, {:.0}) px",
            i + 1,
            p.distance_m,
            p.tilt_deg,
            p.roll_deg,
            p.tool_height_m,
            p.board_centre_px[0],
            p.board_centre_px[1]
        );
    }
    if !opts.yes
        && !confirm(&format!(
            "calibrate camera: move the arm through these {} views? Keep the cell clear.",
            poses.len()
        ))?
    {
        bail!("the operator did not confirm the motion; nothing moved");
    }

    // the link stays whole (its node and service with it) while its parts are used
    let mut link = CellLink::attach(&cfg, &opts.ipc, "supervisor-calibrate", opts.timeout)?;
    let CellLink { motion, frames, .. } = &mut link;
    let task = Task::from_config(&cfg)?;
    let arm = cfg.arm();
    let mut views = Vec::new();
    let mut captured = Vec::new();
    let mut first_frame: Option<FirstFrame> = None;
    for (i, p) in poses.iter().enumerate() {
        let name = format!("calibration view {}", i + 1);
        let tool = p.t_base_flange * cfg.cell.t_flange_tool.isometry();
        move_arm(
            motion,
            &task,
            &name,
            |_| task.move_to(&name, tool),
            opts.timeout,
        )?;
        let settle_ns = motion.robot_time_ns() + (opts.settle_s * 1e9) as u64;
        let (h, data) = capture_after(
            motion,
            frames,
            settle_ns,
            opts.timeout,
            &format!("view {}", i + 1),
        )?;
        let (data, stride) = grey(&data, &h)?;
        let t_base_flange = arm.fk_flange(&h.q_rad);
        let found = detect_corners(&data, h.width, h.height, stride, &opts.board)?;
        let predicted = predict_corners(&cfg, &opts.board, &t_base_flange);
        let (oriented, missing) = match (found, predicted) {
            (None, _) => (None, Some("the whole board was not found".to_string())),
            (Some(_), None) => (None, Some("the board is not predicted in view".into())),
            (Some(f), Some(pr)) => match orient_corners(f, &pr, opts.board.inner_corners, 60.0) {
                Some(o) => (Some(o), None),
                None => (
                    None,
                    Some("the board was found more than 60 px from where it was predicted".into()),
                ),
            },
        };
        eprintln!(
            "calibrate camera: view {}/{}: frame {}, {}",
            i + 1,
            poses.len(),
            h.seq,
            missing.as_deref().unwrap_or("board found")
        );
        if let Some(c) = &oriented {
            if first_frame.is_none() {
                first_frame = Some(FirstFrame {
                    grey: data.clone(),
                    width: h.width,
                    height: h.height,
                    corners: c.clone(),
                });
            }
            views.push(View {
                t_base_flange,
                corners: c.clone(),
            });
        }
        captured.push(CapturedView {
            index: i + 1,
            frame_seq: h.seq,
            q_rad: h.q_rad,
            found: oriented.is_some(),
            missing,
            rms_px: None,
        });
    }
    // back to the start configuration before anything else can fail
    move_arm(
        motion,
        &task,
        "to start",
        |here| task.to_start(here, 0.0, false),
        opts.timeout,
    )?;

    let calibration = calibrate(
        &views,
        &opts.board,
        &cfg.camera.intrinsics(),
        &Acceptance::default(),
    )
    .map_err(|e| anyhow!("calibration refused: {e}"))?;
    for (k, c) in captured.iter_mut().filter(|c| c.found).enumerate() {
        c.rms_px = calibration.per_view_rms_px.get(k).copied();
    }
    let table = table_from_board(
        &cfg.cell.table.t_base_table.isometry(),
        &calibration.t_base_board,
        opts.board.thickness_m,
    );
    let file = opts.out.join("calibration.toml");
    let text = super::calibration_toml(
        &calibration,
        &table,
        &format!("supervisor calibrate camera, {} views", views.len()),
    );
    std::fs::write(&file, &text).with_context(|| format!("unable to write {}", file.display()))?;
    cfg.with_calibration_file(&file).with_context(|| {
        format!(
            "the calibration {} does not load over {}",
            file.display(),
            opts.config.display()
        )
    })?;
    if let Some(f) = &first_frame {
        super::write_corner_picture(
            &opts.out.join("calibration-corners.png"),
            &f.grey,
            f.width,
            f.height,
            &f.corners,
            opts.board.inner_corners,
        )?;
    }
    let report = CameraCalibrationReport {
        board: opts.board,
        planned: poses,
        captured,
        calibration,
        calibration_file: file,
    };
    write_report(&opts.out, &cfg, &report, &table)?;
    Ok(report)
}

/// A commissioning tool's link to a running cell: its motion client (the servo's first state
/// received) and a `camera/frame` subscriber.
pub(super) struct CellLink {
    pub motion: MotionClient,
    pub frames: FrameSubscriber,
    _frame_service: shared_types::frame::FrameService,
    _node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
}

impl CellLink {
    /// Attaches as `name`; an error after `timeout` without a robot state.
    pub(super) fn attach(
        cfg: &Config,
        ipc: &IpcSetup,
        name: &str,
        timeout: Duration,
    ) -> Result<Self> {
        let ipc = ipc.config().context("unable to set up iceoryx2")?;
        let node = shared_types::ipc::create_node(&ipc, name)
            .with_context(|| format!("unable to create the node {name}"))?;
        let mut motion = MotionClient::open(&node, MotionClientOptions::from_config(cfg, name))?;
        let frame_service = open_camera_frame(&node)?;
        let frames = frame_subscriber(&frame_service)?;
        motion.wait_until(timeout, |_| true).with_context(|| {
            format!("no robot state within {timeout:?}: is fri-servo running on this prefix?")
        })?;
        Ok(Self {
            motion,
            frames,
            _frame_service: frame_service,
            _node: node,
        })
    }
}

/// The first `camera/frame` captured at or after robot time `after_ns` with the joints measured
/// at its capture, ticking the motion client meanwhile (keep-alives, the lockstep clock);
/// `what` names the pose in the error after `timeout` of wall time.
pub(super) fn capture_after(
    motion: &mut MotionClient,
    frames: &FrameSubscriber,
    after_ns: u64,
    timeout: Duration,
    what: &str,
) -> Result<(FrameHeader, Vec<u8>)> {
    let deadline = Instant::now() + timeout;
    loop {
        if Instant::now() > deadline {
            bail!("no camera frame within {timeout:?} at {what}: is camera-grabber running?");
        }
        motion.tick(Duration::from_millis(5))?;
        let mut got = None;
        while let Some(f) = frames
            .receive()
            .map_err(|e| anyhow!("unable to receive camera/frame since {e:?}"))?
        {
            let h = *f.user_header();
            if h.capture_robot_time_ns >= after_ns && h.flags & FRAME_JOINTS_VALID != 0 {
                got = Some((h, f.payload().to_vec()));
            }
        }
        if let Some(g) = got {
            return Ok(g);
        }
    }
}

/// The frame as 8-bit grey and its stride (BGR/RGB by the Rec. 601 luma weights).
pub(super) fn grey(data: &[u8], h: &shared_types::frame::FrameHeader) -> Result<(Vec<u8>, usize)> {
    use shared_types::frame::PixelFormat;
    let (w, rows, stride) = (h.width as usize, h.height as usize, h.stride as usize);
    let bpp = match h.pixel_format {
        x if x == PixelFormat::Gray8 as u32 => 1,
        x if x == PixelFormat::Bgr8 as u32 || x == PixelFormat::Rgb8 as u32 => 3,
        other => bail!(
            "camera/frame {} has pixel format {other}, which the calibration cannot read",
            h.seq
        ),
    };
    if stride < w * bpp || data.len() < stride * rows.saturating_sub(1) + w * bpp {
        bail!(
            "camera/frame {}: {} bytes do not hold {w}×{rows} pixels with stride {stride}",
            h.seq,
            data.len()
        );
    }
    if bpp == 1 {
        let packed = (0..rows)
            .flat_map(|y| &data[y * stride..y * stride + w])
            .copied()
            .collect();
        return Ok((packed, w));
    }
    let bgr = h.pixel_format == PixelFormat::Bgr8 as u32;
    let mut out = vec![0u8; w * rows];
    for y in 0..rows {
        for x in 0..w {
            let p = &data[y * stride + 3 * x..y * stride + 3 * x + 3];
            let (r, g, b) = if bgr {
                (p[2], p[1], p[0])
            } else {
                (p[0], p[1], p[2])
            };
            out[y * w + x] =
                (0.299 * f64::from(r) + 0.587 * f64::from(g) + 0.114 * f64::from(b)).round() as u8;
        }
    }
    Ok((out, w))
}

/// Asks `question` on the terminal; true only for a yes.
pub(super) fn confirm(question: &str) -> Result<bool> {
    eprint!("{question} [y/N] ");
    std::io::stderr().flush().ok();
    let mut line = String::new();
    std::io::stdin()
        .lock()
        .read_line(&mut line)
        .context("unable to read the answer from stdin")?;
    Ok(matches!(line.trim(), "y" | "Y" | "yes"))
}

/// Where the servo holds the arm (its command; after a touch that is inside the surface, where
/// the measurement is not), to plan the next move from.
pub(super) fn planning_joints(motion: &MotionClient) -> JointVector {
    crate::app::machine::joints_of(motion.latest().expect("a state arrived"))
}

/// Plans the move `make` builds from the TCP pose where the servo holds the arm, and runs it to
/// its end ([`execute`]); `name` names it in errors.
pub(super) fn move_arm(
    motion: &mut MotionClient,
    task: &Task,
    name: &str,
    make: impl FnOnce(&nalgebra::Isometry3<f64>) -> crate::motion::sequence::SequenceMove,
    timeout: Duration,
) -> Result<()> {
    let q = planning_joints(motion);
    let (planned, _) = task
        .plan(&q, make(&task.tcp(&q)))
        .map_err(|e| anyhow!("unable to plan the move {name} since {e}"))?;
    execute(motion, &planned.commands(1, 0), name, timeout)
}

/// Sends a planned move and ticks until it finishes; any other end is an error naming it.
pub(super) fn execute(
    motion: &mut MotionClient,
    cmds: &[shared_types::motion::MotionCommand],
    name: &str,
    timeout: Duration,
) -> Result<()> {
    let ticket = motion
        .begin(cmds)
        .with_context(|| format!("unable to send move {name}"))?;
    let deadline = Instant::now() + timeout;
    loop {
        if Instant::now() > deadline {
            bail!("move {name} did not end within {timeout:?}");
        }
        motion.tick(Duration::from_millis(5))?;
        match motion.status(&ticket) {
            MotionStatus::Finished { .. } => return Ok(()),
            MotionStatus::Rejected { id, reason } => {
                bail!(
                    "move {name}: the servo rejected its command {id} ({}); nothing of it moved",
                    reason.map_or(
                        "a reason this build does not know".to_string(),
                        |r| format!("{r:?}")
                    )
                )
            }
            st if st.is_terminal() => {
                bail!(
                    "move {name} ended as {} (the arm stays where it stopped)",
                    st.name()
                )
            }
            _ => {}
        }
    }
}

fn write_report(
    out: &Path,
    cfg: &Config,
    r: &CameraCalibrationReport,
    table: &nalgebra::Isometry3<f64>,
) -> Result<()> {
    use std::fmt::Write as _;
    let json_path = out.join("calibration.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(r)? + "\n")
        .with_context(|| format!("unable to write {}", json_path.display()))?;
    let c = &r.calibration;
    let k = &c.intrinsics;
    let n = &cfg.camera;
    let he = rt_config::Pose::from_isometry(&c.t_flange_camera);
    let dz_mm = (table.translation.z - cfg.cell.table.t_base_table.xyz_m[2]) * 1e3;
    let mut s = String::new();
    let _ = writeln!(s, "# Camera calibration\n");
    let _ = writeln!(
        s,
        "Board {} × {} inner corners, {} mm squares; {} of {} views found it. Reprojection RMS **{:.3} px**. Written: `{}`.\n",
        r.board.inner_corners[0],
        r.board.inner_corners[1],
        r.board.square_m * 1e3,
        r.captured.iter().filter(|v| v.found).count(),
        r.captured.len(),
        c.rms_px,
        r.calibration_file.display()
    );
    let _ = writeln!(s, "| quantity | config | calibrated |\n|---|---|---|");
    let _ = writeln!(
        s,
        "| fx, fy [px] | {:.2}, {:.2} | {:.2}, {:.2} |",
        n.fx, n.fy, k.fx, k.fy
    );
    let _ = writeln!(
        s,
        "| cx, cy [px] | {:.2}, {:.2} | {:.2}, {:.2} |",
        n.cx, n.cy, k.cx, k.cy
    );
    let _ = writeln!(
        s,
        "| k1, k2, p1, p2 | {:.4}, {:.4}, {:.4}, {:.4} | {:.4}, {:.4}, {:.4}, {:.4} |",
        n.dist[0], n.dist[1], n.dist[2], n.dist[3], k.dist[0], k.dist[1], k.dist[2], k.dist[3]
    );
    let x = n.t_flange_camera;
    let _ = writeln!(
        s,
        "| T_flange_camera xyz [mm] | {:.1}, {:.1}, {:.1} | {:.1}, {:.1}, {:.1} |",
        x.xyz_m[0] * 1e3,
        x.xyz_m[1] * 1e3,
        x.xyz_m[2] * 1e3,
        he.xyz_m[0] * 1e3,
        he.xyz_m[1] * 1e3,
        he.xyz_m[2] * 1e3
    );
    let _ = writeln!(
        s,
        "| T_flange_camera rpy [°] | {:.2}, {:.2}, {:.2} | {:.2}, {:.2}, {:.2} |",
        x.rpy_rad[0].to_degrees(),
        x.rpy_rad[1].to_degrees(),
        x.rpy_rad[2].to_degrees(),
        he.rpy_rad[0].to_degrees(),
        he.rpy_rad[1].to_degrees(),
        he.rpy_rad[2].to_degrees()
    );
    let _ = writeln!(
        s,
        "| table height [mm] | {:.2} | {:.2} ({dz_mm:+.2}) |",
        cfg.cell.table.t_base_table.xyz_m[2] * 1e3,
        table.translation.z * 1e3
    );
    let _ = writeln!(
        s,
        "\nHand-eye methods (board scatter in the base frame over the views; the first is used):\n"
    );
    let _ = writeln!(
        s,
        "| method | position scatter [mm] | rotation scatter [°] |\n|---|---|---|"
    );
    for h in &c.hand_eye {
        let _ = writeln!(
            s,
            "| {} | {:.3} | {:.4} |",
            h.method, h.residual_mm, h.residual_deg
        );
    }
    let _ = writeln!(
        s,
        "\nPer view:\n\n| view | frame | board | RMS [px] |\n|---|---|---|---|"
    );
    for v in &r.captured {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} |",
            v.index,
            v.frame_seq,
            v.missing.as_deref().unwrap_or("found"),
            v.rms_px.map_or("–".into(), |e| format!("{e:.3}"))
        );
    }
    let _ = writeln!(s, "\n![detected corners](calibration-corners.png)");
    let md_path = out.join("calibration.md");
    std::fs::write(&md_path, s)
        .with_context(|| format!("unable to write {}", md_path.display()))?;
    Ok(())
}
