//! `planner serve`: the planner process. Keeps the last frames of `camera/frame` by sequence
//! number and answers `planner/grasp` requests with the grasp plan of one or two of them (or the
//! latest); a frame it no longer holds gets a `FrameGone` reply at once. The placement server
//! (`planner::place::service::run`) runs beside it in a second thread. Under systemd it notifies
//! `READY=1` once both servers are up, `WATCHDOG=1` while the grasp server's loop iterates, a
//! `STATUS=` line and `STOPPING=1` on SIGTERM/SIGINT (DESIGN.md §9).

use crate::grasp::plan::{self, Frame, GraspPlan, Method, Params};
use crate::vision::camera::{Camera, CameraJson};
use crate::vision::image::{self, RawFormat};
use anyhow::{Context, Result};
use opencv::core::Mat;
use rt_config::lifecycle::{Heartbeat, Notifier};
use shared_types::frame::{
    FRAME_JOINTS_VALID, FRAME_POSE_VALID, FrameHeader, PixelFormat, frame_subscriber,
    open_camera_frame,
};
use shared_types::grasp::*;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Arguments of `planner serve`.
#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    #[arg(long, default_value = "config/tidyarm.toml")]
    pub config: PathBuf,
    /// iceoryx2 prefix (default `$TIDYARM_IPC_PREFIX`, else `tidyarm_`).
    #[arg(long)]
    pub prefix: Option<String>,
    /// iceoryx2 config file (default `$TIDYARM_ICEORYX2_CONFIG`, else `config/iceoryx2.toml`).
    #[arg(long, alias = "iceoryx-config")]
    pub ipc_config: Option<PathBuf>,
    /// Frames kept by sequence number (≥ 4).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u32).range(4..=64))]
    pub keep: u32,
    /// Method for requests that do not name one.
    #[arg(long, value_enum, default_value = "improved")]
    pub method: Method,
    /// Do not start the placement server thread.
    #[arg(long)]
    pub no_place: bool,
    /// Write an overlay PNG (thesis colours) of every planned request here, after answering:
    /// `grasp-<request id>.png`.
    #[arg(long)]
    pub overlay_dir: Option<PathBuf>,
}

/// Server settings.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    pub keep: usize,
    pub default_method: Method,
    /// See [`ServeArgs::overlay_dir`].
    pub overlay_dir: Option<PathBuf>,
}

struct Held {
    header: FrameHeader,
    gray: Mat,
    camera: Camera,
}

/// The planner's camera for a frame: the pose from the header (or FK of its joints with the
/// calibrated hand-eye), the calibrated intrinsics of `[camera]`.
pub fn frame_camera(cfg: &rt_config::Config, h: &FrameHeader) -> Result<Camera> {
    let t = if h.flags & FRAME_POSE_VALID != 0 {
        h.t_base_camera
    } else if h.flags & FRAME_JOINTS_VALID != 0 {
        let arm = shared_types::kinematics::Lbr4::default();
        CameraJson::matrix_of(&(arm.fk_flange(&h.q_rad) * cfg.camera.t_flange_camera.isometry()))
    } else {
        anyhow::bail!("frame {} carries neither a camera pose nor joints", h.seq);
    };
    let c = &cfg.camera;
    let json = CameraJson {
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
        dist: c.dist,
        t_base_camera: t,
    };
    Ok(Camera::new(
        &json,
        cfg.cell.table.t_base_table.isometry(),
        h.width,
        h.height,
        &format!("frame {}", h.seq),
    )?)
}

fn method_of(code: u32, default: Method) -> Option<Method> {
    match code {
        GRASP_METHOD_DEFAULT => Some(default),
        GRASP_METHOD_THESIS => Some(Method::Thesis),
        GRASP_METHOD_IMPROVED => Some(Method::Improved),
        _ => None,
    }
}

fn source_code(s: &str) -> u32 {
    match s {
        "hough_pair" => GRASP_SOURCE_HOUGH_PAIR,
        "hough_pair_at_centroid" => GRASP_SOURCE_HOUGH_PAIR_AT_CENTROID,
        "antipodal" => GRASP_SOURCE_ANTIPODAL,
        _ => GRASP_SOURCE_CENTROID_AXIS,
    }
}

/// Fills the fixed-size response from a plan.
pub fn fill_response(r: &mut GraspResponse, p: &GraspPlan) {
    let cand = |c: &plan::Candidate| GraspCandidate {
        x_m: c.x_m,
        y_m: c.y_m,
        yaw_rad: c.yaw_rad,
        opening_m: c.opening_m,
        overlap_m: c.overlap_m,
        distance_m: c.distance_m,
        score: c.score.total,
        torsion_margin: c.score.eval.map(|e| e.torsion_margin).unwrap_or(f64::NAN),
        robust_pass: c.score.robust_pass.unwrap_or(f64::NAN),
        source: source_code(c.source),
        _pad: 0,
    };
    r.n_objects = p.objects.len().min(GRASP_MAX_OBJECTS) as u32;
    for (o, d) in p.objects.iter().zip(r.objects.iter_mut()) {
        d.centroid_px = o.centroid_px;
        d.centroid_m = o.centroid_table_m.unwrap_or([f64::NAN; 2]);
        let b = &o.min_area_box_px;
        d.box_px = [b.center[0], b.center[1], b.size[0], b.size[1], b.angle_deg];
        if let Some(bt) = o.min_area_box_table_m {
            for (k, c) in bt.iter().enumerate() {
                d.box_table_m[2 * k] = c[0];
                d.box_table_m[2 * k + 1] = c[1];
            }
        }
        d.height_m = o.height_m.unwrap_or(f64::NAN);
        d.area_px = o.area_px;
        d.touches_border = o.touches_border as u32;
        d.planned = o.planned as u32;
        d.n_candidates = o.candidates.len().min(GRASP_MAX_CANDIDATES) as u32;
        for (c, dc) in o.candidates.iter().zip(d.candidates.iter_mut()) {
            *dc = cand(c);
        }
    }
    r.max_mass_kg = p.max_mass_kg;
    let t = &p.timings_ms;
    r.modelling_ms = t.threshold_ms + t.close_ms + t.contours_ms + t.boxes_ms;
    r.planning_ms = t.hough_ms + t.pairing_ms + t.scoring_ms + t.height_ms;
    r.total_ms = t.total_ms;
    match &p.selected {
        Some(s) => {
            r.status = GraspStatus::Planned as u32;
            r.selected_object = s.object_index as u32;
            if let Some(c) = p
                .objects
                .get(s.object_index)
                .and_then(|o| o.candidates.first())
            {
                r.selected = cand(c);
            }
            r.selected_z_m = s.z_m;
            if let Some(g) = &p.gripper_pose_base {
                r.gripper_pose = [
                    g.position_m[0],
                    g.position_m[1],
                    g.position_m[2],
                    g.quaternion_xyzw[0],
                    g.quaternion_xyzw[1],
                    g.quaternion_xyzw[2],
                    g.quaternion_xyzw[3],
                ];
            }
        }
        None => {
            r.status = GraspStatus::NoGrasp as u32;
            r.set_reason(p.reason.as_deref().unwrap_or("no grasp"));
        }
    }
}

/// The frames the server holds, newest last, and the answers it gives from them: the one path
/// from a `camera/frame` sample and a `planner/grasp` request to the response, which the server
/// and a re-plan of recorded frames (`tidyarm-sim eval-recorded`) both take.
pub struct HeldFrames {
    frames: VecDeque<Held>,
    keep: usize,
}

impl HeldFrames {
    /// Holds the last `keep` frames.
    pub fn new(keep: usize) -> Self {
        Self {
            frames: VecDeque::with_capacity(keep + 1),
            keep,
        }
    }

    /// Takes a frame (dropping the oldest beyond `keep`); why not, when it cannot be used (an
    /// unsupported pixel format, a payload that does not match its header, no camera pose).
    pub fn push(
        &mut self,
        cfg: &rt_config::Config,
        h: &FrameHeader,
        payload: &[u8],
    ) -> Result<(), String> {
        let fmt = match h.format() {
            Some(PixelFormat::Gray8) => RawFormat::Gray8,
            Some(PixelFormat::Bgr8) => RawFormat::Bgr8,
            Some(PixelFormat::Rgb8) => RawFormat::Rgb8,
            _ => return Err(format!("unsupported pixel format {}", h.pixel_format)),
        };
        h.check(payload.len())?;
        let gray = image::gray_from_raw(
            payload,
            h.width as i32,
            h.height as i32,
            h.stride as usize,
            fmt,
            &format!("camera/frame {}", h.seq),
        )
        .map_err(|e| e.to_string())?;
        let camera = frame_camera(cfg, h).map_err(|e| e.to_string())?;
        self.frames.push_back(Held {
            header: *h,
            gray,
            camera,
        });
        while self.frames.len() > self.keep {
            self.frames.pop_front();
        }
        Ok(())
    }

    /// The grey image of a held frame.
    pub fn gray(&self, seq: u64) -> Option<&Mat> {
        self.frames
            .iter()
            .find(|f| f.header.seq == seq)
            .map(|f| &f.gray)
    }

    /// The answer to a request, and the plan behind it.
    pub fn answer(
        &self,
        req: &GraspRequest,
        params: &Params,
        opts: &ServeOptions,
    ) -> (GraspResponse, Option<GraspPlan>) {
        let mut plan = None;
        let r = answer_into(req, &self.frames, params, opts, &mut plan);
        (r, plan)
    }
}

fn answer_into(
    req: &GraspRequest,
    frames: &VecDeque<Held>,
    params: &Params,
    opts: &ServeOptions,
    plan_out: &mut Option<GraspPlan>,
) -> GraspResponse {
    let mut r = GraspResponse {
        request_id: req.request_id,
        oldest_seq: frames.front().map(|f| f.header.seq).unwrap_or(0),
        newest_seq: frames.back().map(|f| f.header.seq).unwrap_or(0),
        ..GraspResponse::default()
    };
    let Some(method) = method_of(req.method, opts.default_method) else {
        r.set_reason(&format!("unknown method code {}", req.method));
        return r;
    };
    r.method = match method {
        Method::Thesis => GRASP_METHOD_THESIS,
        Method::Improved => GRASP_METHOD_IMPROVED,
    };
    let find = |seq: u64| frames.iter().find(|f| f.header.seq == seq);
    let first = if req.flags & GRASP_FLAG_LATEST != 0 {
        frames.back()
    } else {
        find(req.frame_seq)
    };
    let Some(first) = first else {
        r.status = GraspStatus::FrameGone as u32;
        r.frame_seq = req.frame_seq;
        r.set_reason(&if frames.is_empty() {
            "no frame received yet".to_string()
        } else {
            format!(
                "frame {} is not held (held {}..={})",
                req.frame_seq, r.oldest_seq, r.newest_seq
            )
        });
        return r;
    };
    let second = if req.flags & GRASP_FLAG_TWO_FRAMES != 0 {
        match find(req.frame2_seq) {
            Some(f) => Some(f),
            None => {
                r.status = GraspStatus::FrameGone as u32;
                r.frame_seq = first.header.seq;
                r.frame2_seq = req.frame2_seq;
                r.set_reason(&format!(
                    "second frame {} is not held (held {}..={})",
                    req.frame2_seq, r.oldest_seq, r.newest_seq
                ));
                return r;
            }
        }
    } else {
        None
    };
    r.frame_seq = first.header.seq;
    r.frame2_seq = second.map(|f| f.header.seq).unwrap_or(0);
    r.frame_robot_time_ns = first.header.capture_robot_time_ns;
    r.frame_wall_time_ns = first.header.capture_wall_time_ns;
    let f1 = Frame {
        gray: &first.gray,
        camera: &first.camera,
    };
    let f2 = second.map(|f| Frame {
        gray: &f.gray,
        camera: &f.camera,
    });
    match plan::plan(params, method, f1, f2) {
        Ok(p) => {
            fill_response(&mut r, &p);
            *plan_out = Some(p);
        }
        Err(e) => {
            r.status = GraspStatus::Error as u32;
            r.set_reason(&e.to_string());
        }
    }
    r
}

/// Serves `planner/grasp` until `stop` is set.
pub fn run_grasp_server(
    iceoryx_cfg: &iceoryx2::config::Config,
    cfg: &rt_config::Config,
    opts: ServeOptions,
    stop: &AtomicBool,
) -> Result<()> {
    run_grasp_server_with(iceoryx_cfg, cfg, opts, stop, None, || Ok(()))
}

/// [`run_grasp_server`] that beats `heartbeat` every loop iteration and calls `on_serving` once
/// its ports are open (the service mode's `READY=1`; its error ends the server).
pub fn run_grasp_server_with(
    iceoryx_cfg: &iceoryx2::config::Config,
    cfg: &rt_config::Config,
    opts: ServeOptions,
    stop: &AtomicBool,
    heartbeat: Option<&Heartbeat>,
    on_serving: impl FnOnce() -> Result<()>,
) -> Result<()> {
    opencv::core::set_num_threads(1)?;
    let params = Params::from_config(cfg);
    let node = shared_types::ipc::create_node(iceoryx_cfg, "planner-grasp")?;
    let frames_svc = open_camera_frame(&node)?;
    let sub = frame_subscriber(&frames_svc)?;
    let svc = open_planner_grasp(&node)?;
    let server = svc
        .server_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("unable to create the planner/grasp server since {e:?}"))?;
    let mut frames = HeldFrames::new(opts.keep);
    tracing::info!("planner/grasp: serving, keeping {} frames", opts.keep);
    on_serving()?;
    while !stop.load(Ordering::Relaxed) {
        if let Some(h) = heartbeat {
            h.beat();
        }
        let mut busy = false;
        while let Some(s) = sub
            .receive()
            .map_err(|e| anyhow::anyhow!("unable to receive camera/frame since {e:?}"))?
        {
            busy = true;
            let h = *s.user_header();
            if let Err(e) = frames.push(cfg, &h, s.payload()) {
                tracing::warn!("camera/frame {}: {e}", h.seq);
            }
        }
        while let Some(active) = server
            .receive()
            .map_err(|e| anyhow::anyhow!("unable to receive a planner/grasp request since {e:?}"))?
        {
            busy = true;
            let t0 = Instant::now();
            let (resp, plan) = frames.answer(active.payload(), &params, &opts);
            tracing::debug!(
                id = resp.request_id,
                status = resp.status,
                ms = t0.elapsed().as_secs_f64() * 1e3,
                "planner/grasp answered"
            );
            if let Err(e) = active.send_copy(resp) {
                tracing::warn!("planner/grasp: unable to send the response since {e:?}");
            }
            if let (Some(dir), Some(p)) = (&opts.overlay_dir, &plan)
                && let Some(gray) = frames.gray(resp.frame_seq)
                && let Err(e) = write_overlay(dir, resp.request_id, gray, p, &params)
            {
                tracing::warn!("planner/grasp: unable to write the overlay: {e:#}");
            }
        }
        if !busy {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    Ok(())
}

/// The overlay PNG of an answered request (the contours are modelled again: cheap, and it keeps
/// `GraspPlan` free of pixel lists).
fn write_overlay(
    dir: &std::path::Path,
    request_id: u64,
    gray: &Mat,
    p: &GraspPlan,
    params: &Params,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut mt = crate::vision::model::ModelTimings::default();
    let models = crate::vision::model::model_objects(gray, &params.grasp, &mut mt)?;
    let contours: Vec<_> = models.into_iter().map(|m| m.contour).collect();
    let img = crate::vision::overlay::draw(gray, p, &contours)?;
    crate::vision::overlay::write_png(&dir.join(format!("grasp-{request_id}.png")), &img)
}

/// Waits (up to 10 s) until `planner/place` has a server, the place thread's start-up, so
/// `READY=1` means both services answer. False when `stop` came first.
fn wait_for_place_server(ice: &iceoryx2::config::Config, stop: &AtomicBool) -> Result<bool> {
    use iceoryx2::service::port_factory::PortFactory as _;
    let node = shared_types::ipc::create_node(ice, "planner-ready")?;
    let svc = shared_types::place::open_planner_place(&node)?;
    let t0 = Instant::now();
    while svc.dynamic_config().number_of_servers() == 0 && !stop.load(Ordering::Relaxed) {
        if t0.elapsed() > Duration::from_secs(10) {
            anyhow::bail!(
                "unable to start planner serve since planner/place has no server after 10 s"
            );
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(!stop.load(Ordering::Relaxed))
}

/// Runs `planner serve` (grasp server here, placement server in a second thread) until
/// SIGTERM/SIGINT.
pub fn run(a: &ServeArgs) -> Result<()> {
    let cfg = rt_config::Config::load(&a.config)?;
    let setup = shared_types::ipc::IpcSetup::from_cli(a.prefix.as_deref(), a.ipc_config.clone());
    let ice = setup.config().context("unable to set up iceoryx2")?;
    // SIGTERM/SIGINT and a failed place thread both end the servers through this flag
    let stop: &'static AtomicBool = rt_config::lifecycle::install_stop_signals();
    let notify = Notifier::from_env();
    let heartbeat = Heartbeat::new();
    let _watchdog = notify
        .spawn_watchdog(heartbeat.advanced())
        .context("unable to start the watchdog thread")?;
    let opts = ServeOptions {
        keep: a.keep as usize,
        default_method: a.method,
        overlay_dir: a.overlay_dir.clone(),
    };
    std::thread::scope(|s| -> Result<()> {
        let place = (!a.no_place).then(|| {
            let ice = ice.clone();
            let cfg = cfg.clone();
            s.spawn(move || {
                let r = crate::place::service::run(&ice, &cfg, stop);
                if let Err(e) = &r {
                    tracing::error!("planner/place server stopped: {e:#}");
                }
                stop.store(true, Ordering::Relaxed);
                r
            })
        });
        let (keep, no_place) = (a.keep, a.no_place);
        let r = run_grasp_server_with(&ice, &cfg, opts, stop, Some(&heartbeat), || {
            let placing = no_place || wait_for_place_server(&ice, stop)?;
            if placing {
                notify.ready();
                notify.status(&format!(
                    "serving planner/grasp (keeping {keep} frames of camera/frame){}",
                    if no_place { "" } else { " and planner/place" }
                ));
            }
            Ok(())
        });
        notify.stopping();
        tracing::info!("planner serve: stopping");
        stop.store(true, Ordering::Relaxed);
        if let Some(h) = place {
            h.join()
                .map_err(|_| anyhow::anyhow!("the placement thread panicked"))??;
        }
        r
    })
}
