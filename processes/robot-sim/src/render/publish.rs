//! The simulator's camera: renders the live scene for the current measured joints and publishes
//! it on `sim/frame` (DESIGN.md §4), which `camera-grabber --source sim` forwards to
//! `camera/frame`.
//!
//! `robot-sim run` shares a [`LiveView`] with this module and starts [`spawn`]:
//! ```no_run
//! # fn f(cfg: rt_config::Config, ipc: iceoryx2::config::Config, scene: robot_sim::scene::Scene) {
//! use std::sync::{Arc, Mutex, atomic::AtomicBool};
//! use robot_sim::render::publish::{LiveView, SimCameraOptions, spawn};
//! let view = Arc::new(Mutex::new(LiveView::new(scene, cfg.cell.start_q_rad)));
//! let stop = Arc::new(AtomicBool::new(false));
//! let cam = spawn(ipc, cfg, view.clone(), SimCameraOptions::default(), stop.clone());
//! // every cycle: { let mut v = view.lock().unwrap(); v.q_rad = q; v.robot_time_ns = t; }
//! // when objects move: { let mut v = view.lock().unwrap(); v.scene = s; v.scene_version += 1; }
//! # }
//! ```
//! Frames are rendered only when the joints or the scene changed (otherwise the cached pixels are
//! re-sent with a fresh header); while the arm moves they are rendered at `moving_supersample`
//! (fast), and at full quality once it is still. In lockstep the renderer registers on `sim/clock`
//! and is busy while it renders, so robot time waits for the picture (DESIGN.md §3).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use anyhow::{Context, Result};
use iceoryx2::prelude::*;
use shared_types::frame::{
    FRAME_JOINTS_VALID, FRAME_POSE_VALID, FrameHeader, FramePublisher, FrameService, FrameSource,
    PixelFormat, frame_publisher, open_sim_frame,
};
use shared_types::ipc::ClockParticipant;

use super::{RenderOptions, RenderSetup, camera_pose_from_joints, iso_to_row_major, render_with};
use crate::scene::Scene;

/// What the simulator's camera sees now (shared with the simulation loop).
#[derive(Debug, Clone)]
pub struct LiveView {
    pub scene: Scene,
    /// Bump whenever `scene` changes (objects moved, held, placed).
    pub scene_version: u64,
    /// Measured joints.
    pub q_rad: [f64; 7],
    /// Robot time of `q_rad`.
    pub robot_time_ns: u64,
}

impl LiveView {
    pub fn new(scene: Scene, q_rad: [f64; 7]) -> Self {
        LiveView {
            scene,
            scene_version: 0,
            q_rad,
            robot_time_ns: 0,
        }
    }
}

/// Options of the simulator's camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimCameraOptions {
    /// Frame rate in robot time.
    pub rate_hz: f64,
    /// Supersampling while the joints change between frames (1 = fast).
    pub moving_supersample: u32,
    /// Register on `sim/clock` with this participant index (lockstep); None = don't.
    pub clock_index: Option<u16>,
    /// Joint change (rad, max over joints) that counts as "moved".
    pub still_tolerance_rad: f64,
    /// Exposure time: frames rendered while the camera moves get a motion-blur line of the
    /// image motion during this time.
    pub exposure_s: f64,
    /// Render worker threads (0 = all cores).
    pub render_threads: usize,
}

impl Default for SimCameraOptions {
    fn default() -> Self {
        SimCameraOptions {
            rate_hz: 15.0,
            moving_supersample: 1,
            clock_index: Some(900),
            still_tolerance_rad: 1e-5,
            exposure_s: 0.02,
            render_threads: 0,
        }
    }
}

struct Cache {
    q: [f64; 7],
    version: u64,
    full: bool,
    pixels: Vec<u8>,
    width: u32,
    height: u32,
}

/// Publishes rendered frames on `sim/frame`.
pub struct SimFramePublisher {
    _svc: FrameService,
    publisher: FramePublisher,
    cfg: rt_config::Config,
    setup: RenderSetup,
    opts: SimCameraOptions,
    clock: Option<ClockParticipant>,
    seq: u64,
    cache: Option<Cache>,
    /// Camera pose and robot time of the previous frame (motion blur).
    prev: Option<(nalgebra::Isometry3<f64>, u64)>,
    /// Frames actually rendered (not re-sent from the cache).
    pub renders: u64,
    /// Motion-blur length of the last rendered frame, px.
    pub last_motion_blur_px: f64,
}

impl SimFramePublisher {
    pub fn new(
        node: &Node<ipc::Service>,
        cfg: &rt_config::Config,
        opts: SimCameraOptions,
    ) -> Result<Self> {
        let svc = open_sim_frame(node).context("unable to open sim/frame")?;
        let publisher =
            frame_publisher(&svc).context("unable to create the sim/frame publisher")?;
        let clock = match opts.clock_index {
            Some(i) => Some(
                ClockParticipant::new(node, "robot-sim-camera", i)
                    .context("unable to register the renderer on sim/clock")?,
            ),
            None => None,
        };
        Ok(SimFramePublisher {
            _svc: svc,
            publisher,
            cfg: cfg.clone(),
            setup: RenderSetup::from_config(cfg),
            opts,
            clock,
            seq: 0,
            cache: None,
            prev: None,
            renders: 0,
            last_motion_blur_px: 0.0,
        })
    }

    /// Image motion of the table point under the image centre during the exposure, from the
    /// previous frame's camera pose: (length px, direction rad), None when still or unknown.
    fn motion_blur(&self, cam: &nalgebra::Isometry3<f64>, t_ns: u64) -> Option<(f64, f64)> {
        let (prev, t0) = self.prev?;
        let dt = t_ns.checked_sub(t0)? as f64 * 1e-9;
        if dt <= 0.0 {
            return None;
        }
        let c = self.setup.camera;
        let t_table_cam = self.setup.t_base_table.inverse() * cam;
        let o = t_table_cam.translation.vector;
        let d = t_table_cam.rotation * nalgebra::Vector3::z();
        if d.z > -1e-6 {
            return None;
        }
        let p_table = o + d * (-o.z / d.z);
        let p_base = self.setup.t_base_table * nalgebra::Point3::from(p_table);
        let now = c.project_base(cam, [p_base.x, p_base.y, p_base.z])?;
        let before = c.project_base(&prev, [p_base.x, p_base.y, p_base.z])?;
        let (dx, dy) = (now[0] - before[0], now[1] - before[1]);
        let len = (dx * dx + dy * dy).sqrt() * (self.opts.exposure_s / dt).min(1.0);
        (len >= 0.5).then(|| (len.min(50.0), dy.atan2(dx)))
    }

    /// Subscribers of `sim/frame` right now.
    pub fn subscribers(&self) -> usize {
        use iceoryx2::service::port_factory::PortFactory as _;
        self._svc.dynamic_config().number_of_subscribers()
    }

    /// Render (if the joints or the scene changed) and publish one frame; returns its header.
    pub fn publish(
        &mut self,
        scene: &Scene,
        scene_version: u64,
        q: &[f64; 7],
        robot_time_ns: u64,
    ) -> Result<FrameHeader> {
        let cam = camera_pose_from_joints(&self.cfg, q);
        let moved = self.cache.as_ref().is_none_or(|c| {
            c.version != scene_version
                || c.q
                    .iter()
                    .zip(q)
                    .any(|(a, b)| (a - b).abs() > self.opts.still_tolerance_rad)
        });
        let need_full = !moved && self.cache.as_ref().is_some_and(|c| !c.full);
        if moved || need_full {
            if let Some(c) = &mut self.clock {
                c.set_busy(robot_time_ns)?;
            }
            let mut setup = self.setup;
            let full = !moved || self.cache.is_none();
            if !full {
                setup.sensor.supersample = self.opts.moving_supersample.max(1);
            }
            let mut fx = scene.effects;
            self.last_motion_blur_px = 0.0;
            if let Some((len, dir)) = self.motion_blur(&cam, robot_time_ns) {
                self.last_motion_blur_px = len;
                fx.motion_blur_px = len;
                fx.motion_blur_dir_rad = dir;
            }
            let r = render_with(
                &setup,
                scene,
                &cam,
                &RenderOptions {
                    frame_seed: self.seq + 1,
                    effects: Some(fx),
                    threads: self.opts.render_threads,
                },
            );
            self.renders += 1;
            self.cache = Some(Cache {
                q: *q,
                version: scene_version,
                full,
                pixels: r.image.data,
                width: r.image.width,
                height: r.image.height,
            });
        }
        self.prev = Some((cam, robot_time_ns));
        let c = self.cache.as_ref().expect("rendered above");
        self.seq += 1;
        let mut h = FrameHeader::new(self.seq, c.width, c.height, PixelFormat::Gray8);
        h.source = FrameSource::Sim as u32;
        h.capture_robot_time_ns = robot_time_ns;
        h.q_rad = *q;
        h.t_base_camera = iso_to_row_major(&cam);
        h.flags = FRAME_JOINTS_VALID | FRAME_POSE_VALID;
        let mut s = self
            .publisher
            .loan_slice_uninit(c.pixels.len())
            .map_err(|e| anyhow::anyhow!("unable to loan a sim/frame sample since {e:?}"))?;
        *s.user_header_mut() = h;
        s.write_from_slice(&c.pixels)
            .send()
            .map_err(|e| anyhow::anyhow!("unable to send a sim/frame sample since {e:?}"))?;
        if let Some(cl) = &mut self.clock
            && (moved || need_full)
        {
            cl.set_idle(robot_time_ns)?;
        }
        Ok(h)
    }
}

/// A fingerprint of what the camera can see change: object count, names, poses (incl. `pose3`).
pub fn scene_fingerprint(scene: &Scene) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    scene.objects.len().hash(&mut h);
    for o in &scene.objects {
        o.name.hash(&mut h);
        for v in [o.pose.x_m, o.pose.y_m, o.pose.yaw_rad] {
            v.to_bits().hash(&mut h);
        }
        if let Some(p) = &o.pose3 {
            for v in p.to_homogeneous().iter() {
                v.to_bits().hash(&mut h);
            }
        }
    }
    h.finish()
}

/// The `robot-sim run` worker (installed in `krc::plugins`): renders the live cell
/// (`crate::cell::live_scene()`) for the measured joints at `rate_hz` of robot time and publishes
/// `sim/frame` — only while somebody subscribes (a grabber), so runs without a camera cost nothing.
/// In lockstep it is busy on `sim/clock` while it renders.
pub fn worker(ctx: crate::krc::world::WorkerContext) -> Result<()> {
    let ipc = shared_types::ipc::IpcSetup::from_cli(Some(&ctx.ipc_prefix), None).config()?;
    let node = shared_types::ipc::create_node(&ipc, "robot-sim-camera")?;
    let lockstep = ctx.clock == rt_config::ClockMode::Lockstep;
    if !lockstep {
        yield_to_the_cell_under_test();
    }
    let opts = SimCameraOptions {
        clock_index: lockstep.then_some(900),
        rate_hz: ctx.config.sim.camera_rate_hz,
        // In lockstep robot time waits for the picture, so all cores render it; on the realtime
        // clock a real camera costs the host nothing, and a renderer on every core would take
        // the CPU from the processes under test (the servo's helpers, the supervisor, the
        // planner): one core at most.
        render_threads: if lockstep { 0 } else { 1 },
        ..SimCameraOptions::default()
    };
    let mut p = SimFramePublisher::new(&node, &ctx.config, opts)?;
    let period_ns = (1e9 / opts.rate_hz) as u64;
    let moving_period_ns = (1e9 / ctx.config.sim.camera_moving_rate_hz) as u64;
    let mut last_q: Option<[f64; 7]> = None;
    let empty = Scene::from_toml_str(
        "[scene]\n",
        std::path::Path::new("<no scenario>"),
        &crate::scene::LoadOptions::default(),
    )?;
    let mut last_t: Option<u64> = None;
    let mut cycle = 0;
    while !ctx.world.stopping() {
        let snap = ctx.world.wait_newer(cycle, Duration::from_millis(50));
        cycle = snap.cycle;
        // Moving: the joints changed since the previous snapshot (not since the last frame,
        // so the first frame at rest comes at the still rate).
        let moving = last_q.is_some_and(|q| {
            q.iter()
                .zip(&snap.q_msr_rad)
                .any(|(a, b)| (a - b).abs() > opts.still_tolerance_rad)
        });
        last_q = Some(snap.q_msr_rad);
        let period = if moving { moving_period_ns } else { period_ns };
        if last_t.is_some_and(|t| snap.robot_time_ns < t + period) {
            continue;
        }
        if p.subscribers() == 0 {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        }
        let scene = crate::cell::live_scene().unwrap_or_else(|| empty.clone());
        let fp = scene_fingerprint(&scene);
        p.publish(&scene, fp, &snap.q_msr_rad, snap.robot_time_ns)?;
        last_t = Some(snap.robot_time_ns);
    }
    Ok(())
}

/// The renderer thread runs at the lowest CPU share (nice 19; Linux niceness is per thread):
/// the simulated camera is the simulator's own cost, not the cell's, so it waits for everybody
/// else. Best effort: a failure leaves the thread at its inherited niceness.
fn yield_to_the_cell_under_test() {
    // SAFETY: gettid and setpriority take no pointers; `who` is this thread's id.
    let r = unsafe {
        let tid = libc::gettid() as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, 19)
    };
    if r != 0 {
        tracing::warn!(
            "robot-sim camera: unable to lower the renderer's priority: {}",
            std::io::Error::last_os_error()
        );
    }
}

/// Start the simulator's camera thread: it creates its own node (ports are `!Send`), and
/// publishes a frame whenever `1 / rate_hz` of robot time passed since the last one, until `stop`.
pub fn spawn(
    ipc_cfg: iceoryx2::config::Config,
    cfg: rt_config::Config,
    view: Arc<Mutex<LiveView>>,
    opts: SimCameraOptions,
    stop: Arc<AtomicBool>,
) -> JoinHandle<Result<()>> {
    std::thread::Builder::new()
        .name("sim-camera".into())
        .spawn(move || {
            let node = shared_types::ipc::create_node(&ipc_cfg, "robot-sim-camera")?;
            let mut p = SimFramePublisher::new(&node, &cfg, opts)?;
            let period_ns = (1e9 / opts.rate_hz.max(0.01)) as u64;
            let mut last: Option<u64> = None;
            while !stop.load(Ordering::Relaxed) {
                let due = {
                    let v = view
                        .lock()
                        .map_err(|_| anyhow::anyhow!("live view poisoned"))?;
                    match last {
                        Some(t) if v.robot_time_ns < t + period_ns => None,
                        _ => Some((v.scene.clone(), v.scene_version, v.q_rad, v.robot_time_ns)),
                    }
                };
                match due {
                    Some((scene, ver, q, t)) => {
                        p.publish(&scene, ver, &q, t)?;
                        last = Some(t);
                    }
                    None => std::thread::sleep(Duration::from_millis(1)),
                }
            }
            Ok(())
        })
        .expect("spawn sim-camera thread")
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::frame::frame_subscriber;
    use shared_types::ipc::{IpcSetup, create_node};
    use std::path::Path;

    #[test]
    fn publishes_rendered_frames_and_reuses_the_cache_when_still() {
        let ipc = IpcSetup::unique_for_test("sim_frame_publish")
            .config()
            .unwrap();
        let node = create_node(&ipc, "sim-frame-test").unwrap();
        let mut cfg = rt_config::Config::default();
        cfg.sim.camera.sensor.supersample = 1;
        let scene = Scene::from_toml_str(
            "[scene]\n[[object]]\nname = \"b\"\nshape = { kind = \"box\", size_m = [0.1, 0.03] }\nheight_m = 0.02\nmass_kg = 0.1\nalbedo = 0.1\npose = { x_m = 0.0, y_m = 0.0 }\n",
            Path::new("t.toml"),
            &crate::scene::LoadOptions::default(),
        )
        .unwrap();
        let svc = open_sim_frame(&node).unwrap();
        let sub = frame_subscriber(&svc).unwrap();
        let opts = SimCameraOptions {
            clock_index: None,
            ..Default::default()
        };
        let mut p = SimFramePublisher::new(&node, &cfg, opts).unwrap();
        let q = cfg.cell.start_q_rad;
        let h1 = p.publish(&scene, 0, &q, 1_000).unwrap();
        let f = sub.receive().unwrap().expect("a frame");
        assert_eq!(f.user_header().seq, h1.seq);
        assert_eq!(f.payload().len(), 640 * 480);
        assert_eq!(f.user_header().source, FrameSource::Sim as u32);
        assert_eq!(f.user_header().capture_robot_time_ns, 1_000);
        // the object (dark) is in the middle of a light table
        let px = f.payload();
        let dark = px.iter().filter(|&&v| v < 100).count();
        assert!(dark > 500, "dark {dark}");
        drop(f);
        // still: no new render, same pixels, new seq
        p.publish(&scene, 0, &q, 2_000).unwrap();
        assert_eq!(p.renders, 1);
        // moved: rendered again
        let mut q2 = q;
        q2[0] += 0.05;
        p.publish(&scene, 0, &q2, 3_000).unwrap();
        assert_eq!(p.renders, 2);
        assert!(
            p.last_motion_blur_px > 0.5,
            "moving frames are motion-blurred"
        );
        let mut seqs = Vec::new();
        while let Some(f) = sub.receive().unwrap() {
            seqs.push(f.user_header().seq);
        }
        assert_eq!(seqs, vec![2, 3]);
    }
}
