//! The grabber loop: source → `camera/frame`, stamped with the robot joints and the calibrated
//! camera pose at capture.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use iceoryx2::prelude::*;
use rt_config::lifecycle::{Heartbeat, Notifier, Unavailable};
use shared_types::frame::{
    FRAME_JOINTS_VALID, FRAME_POSE_VALID, FrameHeader, FramePublisher, MAX_FRAME_BYTES,
    PixelFormat, frame_publisher, frame_subscriber, open_camera_frame, open_sim_frame,
};
use shared_types::kinematics::Lbr4;
use shared_types::services::{PubSub, open_robot_state};
use shared_types::state::RobotState;

use crate::source::{
    Backoff, Capture, FilesSource, Frame, Grab, Reconnecting, SimSource, SourceError, SourceSpec,
    V4l2Fourcc, V4l2Source,
};

/// How to grab.
#[derive(Debug, Clone)]
pub struct GrabberOptions {
    pub source: SourceSpec,
    /// `files:` — start again after the last file.
    pub looping: bool,
    /// `files:` frame rate; `v4l2:` requested fps.
    pub rate_hz: f64,
    /// Published pixel format (gray8 or bgr8; `sim` forwards what robot-sim renders).
    pub format: PixelFormat,
    pub width: u32,
    pub height: u32,
    pub fourcc: V4l2Fourcc,
    /// Stop after this many published frames.
    pub max_frames: Option<u64>,
    pub backoff: Backoff,
    /// Joints from `robot/state` count as "at capture" when at most this old (wall time).
    pub max_state_age: Duration,
}

impl Default for GrabberOptions {
    fn default() -> Self {
        GrabberOptions {
            source: SourceSpec::Sim,
            looping: false,
            rate_hz: 30.0,
            format: PixelFormat::Gray8,
            width: 640,
            height: 480,
            fourcc: V4l2Fourcc::Mjpg,
            max_frames: None,
            backoff: Backoff::new(Duration::from_millis(100), Duration::from_secs(2)),
            max_state_age: Duration::from_millis(200),
        }
    }
}

/// What a run did (printed as JSON at the end).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct GrabStats {
    pub frames: u64,
    pub reconnects: u64,
    pub failures: u64,
    pub frames_with_joints: u64,
    pub last_error: Option<String>,
    pub ended: bool,
}

/// Latest `robot/state` (measured joints and robot time).
pub struct JointTracker {
    _svc: PubSub<RobotState>,
    sub: iceoryx2::port::subscriber::Subscriber<ipc::Service, RobotState, ()>,
    latest: Option<RobotState>,
}

impl JointTracker {
    pub fn new(node: &Node<ipc::Service>) -> Result<Self> {
        let svc = open_robot_state(node).context("unable to open robot/state")?;
        let sub = svc
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("unable to subscribe robot/state since {e:?}"))?;
        Ok(JointTracker {
            _svc: svc,
            sub,
            latest: None,
        })
    }
    /// Drain to the newest state.
    pub fn poll(&mut self) -> Option<&RobotState> {
        while let Ok(Some(s)) = self.sub.receive() {
            self.latest = Some(*s.payload());
        }
        self.latest.as_ref()
    }
}

/// Build the header of a frame: joints from the source (simulator) or from `robot/state`, camera
/// pose = FK(q) × the calibrated hand-eye `[camera] T_flange_camera`.
pub fn make_header(
    seq: u64,
    f: &Frame,
    state: Option<&RobotState>,
    cfg: &rt_config::Config,
    max_state_age: Duration,
) -> FrameHeader {
    let mut h = FrameHeader::new(seq, f.width, f.height, f.format);
    h.capture_wall_time_ns = f.capture_wall_time_ns;
    h.source = f.source as u32;
    h.source_seq = f.source_seq;
    let joints = match (f.q_rad, f.capture_robot_time_ns) {
        (Some(q), Some(t)) => Some((q, t)),
        _ => state
            .filter(|s| {
                f.capture_wall_time_ns.abs_diff(s.wall_time_ns) <= max_state_age.as_nanos() as u64
            })
            .map(|s| (s.q_msr_rad, s.robot_time_ns)),
    };
    if let Some((q, t)) = joints {
        h.q_rad = q;
        h.capture_robot_time_ns = t;
        let cam = Lbr4::default().fk_flange(&q) * cfg.camera.t_flange_camera.isometry();
        let m = cam.to_homogeneous();
        for r in 0..4 {
            for c in 0..4 {
                h.t_base_camera[r * 4 + c] = m[(r, c)];
            }
        }
        h.flags = FRAME_JOINTS_VALID | FRAME_POSE_VALID;
    }
    h
}

/// Publish one frame on `camera/frame` (one copy: grabbed buffer → shared memory).
pub fn publish(p: &FramePublisher, h: &FrameHeader, data: &[u8]) -> Result<()> {
    if data.len() > MAX_FRAME_BYTES {
        bail!(
            "unable to publish a {}x{} frame since its {} bytes exceed the camera/frame slot of {} bytes",
            h.width,
            h.height,
            data.len(),
            MAX_FRAME_BYTES
        );
    }
    let mut s = p
        .loan_slice_uninit(data.len())
        .map_err(|e| anyhow::anyhow!("unable to loan a camera/frame sample since {e:?}"))?;
    *s.user_header_mut() = *h;
    s.write_from_slice(data)
        .send()
        .map_err(|e| anyhow::anyhow!("unable to send a camera/frame sample since {e:?}"))?;
    Ok(())
}

/// Open the configured source (the first open must succeed: a missing device is an error).
pub fn open_source(
    node: &Node<ipc::Service>,
    opts: &GrabberOptions,
) -> Result<Box<dyn Capture>, SourceError> {
    match &opts.source {
        SourceSpec::Sim => {
            let svc = open_sim_frame(node).map_err(|e| SourceError::Open {
                spec: "sim".into(),
                reason: e.to_string(),
            })?;
            let sub = frame_subscriber(&svc).map_err(|e| SourceError::Open {
                spec: "sim".into(),
                reason: e.to_string(),
            })?;
            Ok(Box::new(SimSource::new(svc, sub)))
        }
        SourceSpec::Files { pattern } => {
            let (p, l, r, f) = (pattern.clone(), opts.looping, opts.rate_hz, opts.format);
            Ok(Box::new(Reconnecting::new(
                move || FilesSource::open(&p, l, r, f).map(|s| Box::new(s) as Box<dyn Capture>),
                opts.backoff,
            )?))
        }
        SourceSpec::V4l2 { device } => {
            let (d, w, h, cc, fps, f) = (
                device.clone(),
                opts.width,
                opts.height,
                opts.fourcc,
                opts.rate_hz,
                opts.format,
            );
            Ok(Box::new(Reconnecting::new(
                move || {
                    V4l2Source::open(&d, w, h, cc, fps, f).map(|s| Box::new(s) as Box<dyn Capture>)
                },
                opts.backoff,
            )?))
        }
    }
}

/// The `STATUS=` line: what the grabber serves and how it goes.
fn status_line(source: &str, st: &GrabStats, health: &crate::source::SourceHealth) -> String {
    match &health.last_error {
        Some(e) if health.failures > 0 && st.frames == 0 => {
            format!("{source} unavailable ({e}); reconnecting")
        }
        _ if st.frames == 0 => format!("waiting for the first frame from {source}"),
        _ => format!(
            "publishing camera/frame from {source}: {} frames, {} reconnects",
            st.frames, health.reconnects
        ),
    }
}

/// Run until `stop`, the source ends, or `max_frames` frames were published. `notify` gets
/// `READY=1` once `camera/frame` and the source are open, a `STATUS=` line about once a second,
/// `WATCHDOG=1` while this loop iterates and `STOPPING=1` on a stop request.
pub fn run_grabber(
    node: &Node<ipc::Service>,
    cfg: &rt_config::Config,
    opts: &GrabberOptions,
    stop: &AtomicBool,
    notify: &Notifier,
) -> Result<GrabStats> {
    let svc = open_camera_frame(node).context("unable to open camera/frame")?;
    let publisher = frame_publisher(&svc).context("unable to create the camera/frame publisher")?;
    let mut joints = match JointTracker::new(node) {
        Ok(j) => Some(j),
        Err(e) => {
            tracing::warn!("{e:#}; frames carry no joints");
            None
        }
    };
    let source = opts.source.describe();
    let mut src = open_source(node, opts).map_err(|e| {
        let what = format!("unable to start camera-grabber on {source}");
        if e.is_device_missing() {
            anyhow::Error::new(e).context(Unavailable::new(what))
        } else {
            anyhow::Error::new(e).context(what)
        }
    })?;
    let beat = Heartbeat::new();
    let _watchdog = notify
        .spawn_watchdog(beat.advanced())
        .context("unable to start the watchdog thread")?;
    notify.ready();
    tracing::info!("publishing camera/frame from {source}");
    let mut st = GrabStats::default();
    let mut seq = first_seq();
    let (mut last_status, mut status_at) = (String::new(), Instant::now());
    while !stop.load(Ordering::Relaxed) {
        beat.beat();
        if notify.is_enabled()
            && (last_status.is_empty() || status_at.elapsed() >= Duration::from_secs(1))
        {
            let line = status_line(&source, &st, &src.health());
            if line != last_status {
                notify.status(&line);
                last_status = line;
            }
            status_at = Instant::now();
        }
        if opts.max_frames.is_some_and(|m| st.frames >= m) {
            break;
        }
        match src.grab() {
            Ok(Grab::Frame(f)) => {
                let state = joints.as_mut().and_then(|j| j.poll().copied());
                let h = make_header(seq, &f, state.as_ref(), cfg, opts.max_state_age);
                publish(&publisher, &h, &f.data)?;
                seq += 1;
                st.frames += 1;
                if h.flags & FRAME_JOINTS_VALID != 0 {
                    st.frames_with_joints += 1;
                }
                if st.frames % 100 == 0 {
                    tracing::debug!("{} frames", st.frames);
                }
            }
            Ok(Grab::Idle) => {}
            Ok(Grab::End) => {
                st.ended = true;
                break;
            }
            Err(e) => return Err(e.into()),
        }
    }
    if stop.load(Ordering::Relaxed) {
        notify.stopping();
    }
    let hl = src.health();
    st.reconnects = hl.reconnects;
    st.failures = hl.failures;
    st.last_error = hl.last_error;
    Ok(st)
}

/// The sequence number of this run's first frame: the wall clock in microseconds, so a
/// restarted grabber never reuses a number an earlier run published (a request naming a frame
/// by number must not get a frame of the grabber's previous life from the planner's history,
/// taken at another pose). Frames are numbered one up from there, far slower than a microsecond.
fn first_seq() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(1, |d| d.as_micros() as u64)
        .max(1)
}
