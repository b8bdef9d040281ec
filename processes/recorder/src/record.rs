//! The recorder's core: what arrives becomes Foxglove messages on one [`Context`], which an MCAP
//! file (rotated by size and age) and, optionally, the live WebSocket server read. [`Recorder`]
//! takes payloads through plain method calls, so it is tested without threads or iceoryx2;
//! [`run`] is the loop that feeds it from the services.

use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context as _, Result};
use foxglove::messages::{
    CameraCalibration, FrameTransforms, ImageAnnotations, Log, RawImage, SceneUpdate,
};
use foxglove::{Channel, Context, McapWriterHandle, PartialMetadata, RawChannel, Schema};
use iceoryx2::prelude::*;
use serde::Serialize;
use serde_json::{Value, json};
use shared_types::frame::{FrameHeader, frame_subscriber, open_camera_frame};
use shared_types::services::open_robot_state;
use shared_types::state::RobotState;
use shared_types::supervisor::{
    EVENTS_QUEUE, SupervisorEvent, SupervisorStatus, event_kind, open_supervisor_events,
    open_supervisor_status,
};

use crate::convert;
use crate::select::{FrameRing, Keep, StateDecimator};
use crate::time::{TimeBase, timestamp, unix_now_ns};
use crate::topics;

/// Frames held so a grasp plan's frame can still be recorded when its event arrives: in a
/// lockstep simulation dozens of frames can pass between a plan's frame and its event (robot time
/// runs fast once the planner is idle again). 48 grey VGA frames are 15 MB.
const FRAME_RING: usize = 48;
/// Points of the TCP path kept (the newest; about a minute at 50 Hz).
const TCP_PATH_POINTS: usize = 3000;
/// The TCP path is published at most this often (robot time), ns.
const TCP_PATH_PERIOD_NS: u64 = 200_000_000;
/// The fixed frames are published again this often (robot time), ns, so a viewer that joins late
/// or a player that seeks finds them.
const CELL_TF_PERIOD_NS: u64 = 1_000_000_000;

/// How the recorder writes.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    /// Folder of the MCAP files.
    pub dir: PathBuf,
    /// `robot/state` rate of robot time, Hz.
    pub state_hz: f64,
    /// Every N-th camera frame (besides every planned one).
    pub frame_every: u32,
    /// Next file past this many bytes ...
    pub rotate_bytes: u64,
    /// ... or this age (wall clock), ns.
    pub rotate_ns: u64,
    /// MCAP chunk size: what the writer holds in memory before it compresses and writes (so
    /// also the step in which a file's size on disk grows).
    pub chunk_bytes: u64,
}

impl RecorderOptions {
    /// `[recorder]` of the config.
    pub fn from_config(c: &rt_config::RecorderConfig) -> Self {
        Self {
            dir: PathBuf::from(&c.dir),
            state_hz: c.state_hz,
            frame_every: c.frame_every,
            rotate_bytes: (c.rotate_mb * 1e6) as u64,
            rotate_ns: (c.rotate_s * 1e9) as u64,
            chunk_bytes: 4 * 1024 * 1024,
        }
    }
}

/// What a recorder wrote.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct RecorderStats {
    /// The files, oldest first.
    pub files: Vec<PathBuf>,
    /// Messages logged per topic.
    pub messages: BTreeMap<String, u64>,
    /// Camera frames received / recorded.
    pub frames_received: u64,
    pub frames_recorded: u64,
    /// Grasp plans whose frame was no longer held when the plan's event arrived.
    pub plan_frames_missing: u64,
    /// `robot/state` samples received.
    pub states_received: u64,
    /// `supervisor/events` received.
    pub events_received: u64,
}

fn json_schema(name: &str) -> Schema {
    Schema::new(
        name,
        "jsonschema",
        json!({"title": name, "type": "object"})
            .to_string()
            .into_bytes(),
    )
}

fn json_channel(ctx: &Arc<Context>, topic: &str) -> Result<Arc<RawChannel>> {
    let schema = topics::schema_of(topic).unwrap_or("tidyarm.v1.Unknown");
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(json_schema(schema))
        .build_raw()
        .map_err(|e| anyhow::anyhow!("unable to create the channel {topic} since {e}"))
}

struct Channels {
    image: Channel<RawImage>,
    frame_header: Arc<RawChannel>,
    calibration: Channel<CameraCalibration>,
    overlay: Channel<ImageAnnotations>,
    tf: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    tcp_path: Channel<SceneUpdate>,
    state: Arc<RawChannel>,
    status: Arc<RawChannel>,
    events: Arc<RawChannel>,
    log: Channel<Log>,
    config: Arc<RawChannel>,
}

impl Channels {
    fn new(ctx: &Arc<Context>) -> Result<Self> {
        Ok(Self {
            image: ctx.channel_builder(topics::IMAGE).build(),
            frame_header: json_channel(ctx, topics::FRAME_HEADER)?,
            calibration: ctx.channel_builder(topics::CALIBRATION).build(),
            overlay: ctx.channel_builder(topics::GRASP_OVERLAY).build(),
            tf: ctx.channel_builder(topics::TF).build(),
            scene: ctx.channel_builder(topics::SCENE).build(),
            tcp_path: ctx.channel_builder(topics::TCP_PATH).build(),
            state: json_channel(ctx, topics::ROBOT_STATE)?,
            status: json_channel(ctx, topics::STATUS)?,
            events: json_channel(ctx, topics::EVENTS)?,
            log: ctx.channel_builder(topics::LOG).build(),
            config: json_channel(ctx, topics::CONFIG)?,
        })
    }
}

struct OpenFile {
    path: PathBuf,
    handle: McapWriterHandle<BufWriter<File>>,
    opened_unix_ns: u64,
}

/// The recorder: payloads in, MCAP (and live view) out.
pub struct Recorder {
    ctx: Arc<Context>,
    ch: Channels,
    cfg: rt_config::Config,
    config_toml: String,
    opts: RecorderOptions,
    file: Option<OpenFile>,
    file_stem: String,
    time: TimeBase,
    decimator: StateDecimator,
    ring: FrameRing,
    tcp: VecDeque<[f64; 3]>,
    next_tcp_path_ns: u64,
    next_cell_tf_ns: u64,
    objects: Option<SceneUpdate>,
    objects_shown: usize,
    placed: Vec<SceneUpdate>,
    selected_height_m: f64,
    last_faults: u32,
    stats: RecorderStats,
}

impl Recorder {
    /// A recorder of the cell `cfg` (written into the first file, so a re-plan uses the same
    /// configuration), its first file opened in `opts.dir` (created if missing).
    pub fn new(cfg: &rt_config::Config, opts: RecorderOptions, unix_now: u64) -> Result<Self> {
        std::fs::create_dir_all(&opts.dir).with_context(|| {
            format!(
                "unable to create the recordings folder {}",
                opts.dir.display()
            )
        })?;
        let ctx = Context::new();
        let ch = Channels::new(&ctx)?;
        let config_toml =
            toml::to_string(cfg).context("unable to write the configuration as TOML")?;
        let mut r = Self {
            ctx,
            ch,
            cfg: cfg.clone(),
            config_toml,
            decimator: StateDecimator::new(opts.state_hz),
            ring: FrameRing::new(FRAME_RING, opts.frame_every),
            opts,
            file: None,
            file_stem: format!("tidyarm-{}", unix_now / 1_000_000_000),
            time: TimeBase::new(),
            tcp: VecDeque::with_capacity(TCP_PATH_POINTS),
            next_tcp_path_ns: 0,
            next_cell_tf_ns: 0,
            objects: None,
            objects_shown: 0,
            placed: Vec::new(),
            selected_height_m: f64::NAN,
            last_faults: 0,
            stats: RecorderStats::default(),
        };
        r.open_next(unix_now)?;
        Ok(r)
    }

    /// The context the channels are on (the live view's server attaches to it).
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// The file being written.
    pub fn current_file(&self) -> Option<&Path> {
        self.file.as_ref().map(|f| f.path.as_path())
    }

    /// What was written so far.
    pub fn stats(&self) -> &RecorderStats {
        &self.stats
    }

    fn count(&mut self, topic: &str) {
        *self.stats.messages.entry(topic.to_string()).or_insert(0) += 1;
    }

    fn meta(t: u64) -> PartialMetadata {
        PartialMetadata { log_time: Some(t) }
    }

    fn log_json(&mut self, which: JsonTopic, v: &Value, t: u64) {
        let (ch, topic) = match which {
            JsonTopic::FrameHeader => (&self.ch.frame_header, topics::FRAME_HEADER),
            JsonTopic::State => (&self.ch.state, topics::ROBOT_STATE),
            JsonTopic::Status => (&self.ch.status, topics::STATUS),
            JsonTopic::Events => (&self.ch.events, topics::EVENTS),
            JsonTopic::Config => (&self.ch.config, topics::CONFIG),
        };
        ch.log_with_meta(v.to_string().as_bytes(), Self::meta(t));
        self.count(topic);
    }

    fn open_next(&mut self, unix_now: u64) -> Result<()> {
        if let Some(f) = self.file.take() {
            f.handle
                .close()
                .map_err(|e| anyhow::anyhow!("unable to finish {} since {e}", f.path.display()))?;
        }
        let path = self.opts.dir.join(format!(
            "{}-{:03}.mcap",
            self.file_stem,
            self.stats.files.len()
        ));
        let options = foxglove::McapWriteOptions::default()
            .chunk_size(Some(self.opts.chunk_bytes))
            .compression(Some(mcap::Compression::Zstd))
            .profile("tidyarm");
        let handle = self
            .ctx
            .mcap_writer_with_options(options)
            .create_new_buffered_file(&path)
            .map_err(|e| anyhow::anyhow!("unable to create {} since {e}", path.display()))?;
        tracing::info!("recording to {}", path.display());
        self.stats.files.push(path.clone());
        self.file = Some(OpenFile {
            path,
            handle,
            opened_unix_ns: unix_now,
        });
        self.preamble(unix_now);
        Ok(())
    }

    /// What every file begins with, so each opens on its own: the configuration, the camera
    /// model, the fixed frames, the cell and what is on it.
    fn preamble(&mut self, unix_now: u64) {
        let t = self.time.unix_ns(self.time.robot_now_ns(), unix_now);
        let ts = timestamp(t);
        let v = json!({"toml": self.config_toml, "source": self.cfg.source});
        self.log_json(JsonTopic::Config, &v, t);
        self.ch.calibration.log_with_meta(
            &convert::camera_calibration(&self.cfg.camera.intrinsics(), ts),
            Self::meta(t),
        );
        self.count(topics::CALIBRATION);
        self.publish_cell_tf(t);
        self.ch
            .scene
            .log_with_meta(&convert::cell_scene(&self.cfg, ts), Self::meta(t));
        self.count(topics::SCENE);
        let mut again: Vec<SceneUpdate> = self.placed.clone();
        again.extend(self.objects.clone());
        for u in again {
            self.ch.scene.log_with_meta(&u, Self::meta(t));
            self.count(topics::SCENE);
        }
    }

    fn publish_cell_tf(&mut self, t: u64) {
        let tf = convert::transforms(convert::cell_transforms(&self.cfg, timestamp(t)));
        self.ch.tf.log_with_meta(&tf, Self::meta(t));
        self.count(topics::TF);
    }

    /// A `robot/state` sample.
    pub fn on_state(&mut self, s: &RobotState, unix_now: u64) {
        self.stats.states_received += 1;
        self.time.observe(s.robot_time_ns, unix_now);
        let keep = self.decimator.keep(s);
        if keep == Keep::No {
            return;
        }
        let t = self.time.unix_ns(s.robot_time_ns, unix_now);
        let ts = timestamp(t);
        self.log_json(JsonTopic::State, &convert::state_json(s), t);
        self.ch.tf.log_with_meta(
            &convert::transforms(convert::arm_transforms(&s.q_msr_rad, ts)),
            Self::meta(t),
        );
        self.count(topics::TF);
        if s.faults != self.last_faults {
            let gained = s.faults & !self.last_faults;
            if gained != 0 {
                self.ch.log.log_with_meta(
                    &convert::servo_log(
                        format!("servo faults latched: 0x{gained:x} (now 0x{:x})", s.faults),
                        true,
                        ts,
                    ),
                    Self::meta(t),
                );
                self.count(topics::LOG);
            }
            self.last_faults = s.faults;
        }
        let tcp = shared_types::kinematics::Lbr4::new(self.cfg.cell.t_flange_tool.isometry())
            .fk_tool(&s.q_msr_rad)
            .translation
            .vector;
        if tcp.iter().all(|v| v.is_finite()) {
            if self.tcp.len() >= TCP_PATH_POINTS {
                self.tcp.pop_front();
            }
            self.tcp.push_back([tcp.x, tcp.y, tcp.z]);
        }
        if s.robot_time_ns >= self.next_tcp_path_ns
            || s.robot_time_ns + TCP_PATH_PERIOD_NS < self.next_tcp_path_ns
        {
            self.next_tcp_path_ns = s.robot_time_ns + TCP_PATH_PERIOD_NS;
            let pts: Vec<[f64; 3]> = self.tcp.iter().copied().collect();
            self.ch
                .tcp_path
                .log_with_meta(&convert::tcp_path(&pts, ts), Self::meta(t));
            self.count(topics::TCP_PATH);
        }
        if s.robot_time_ns >= self.next_cell_tf_ns
            || s.robot_time_ns + CELL_TF_PERIOD_NS < self.next_cell_tf_ns
        {
            self.next_cell_tf_ns = s.robot_time_ns + CELL_TF_PERIOD_NS;
            self.publish_cell_tf(t);
        }
    }

    fn frame_time(&self, h: &FrameHeader, unix_now: u64) -> u64 {
        self.time.unix_ns(h.capture_robot_time_ns, unix_now)
    }

    fn write_frame(&mut self, seq: u64, unix_now: u64) {
        let Some(f) = self.ring.get(seq) else {
            return;
        };
        if f.written {
            return;
        }
        let t = self.frame_time(&f.header, unix_now);
        let image = convert::raw_image(&f.header, &f.pixels, timestamp(t));
        let header = serde_json::to_value(f.header).unwrap_or(Value::Null);
        self.log_json(JsonTopic::FrameHeader, &header, t);
        self.ch.image.log_with_meta(&image, Self::meta(t));
        self.count(topics::IMAGE);
        self.ring.mark_written(seq);
        self.stats.frames_recorded += 1;
    }

    /// A `camera/frame` sample.
    pub fn on_frame(&mut self, h: &FrameHeader, pixels: &[u8], unix_now: u64) {
        self.stats.frames_received += 1;
        if h.check(pixels.len()).is_err() {
            return;
        }
        if self.ring.push(*h, pixels) {
            self.write_frame(h.seq, unix_now);
        }
    }

    /// A `supervisor/status` sample.
    pub fn on_status(&mut self, s: &SupervisorStatus, unix_now: u64) {
        let t = self.time.unix_ns(s.robot_time_ns, unix_now);
        self.log_json(JsonTopic::Status, &convert::status_json(s), t);
    }

    /// A `supervisor/events` sample: recorded as it is; a grasp plan also records its frames
    /// with the overlay and updates the objects of the scene, a placement adds its box.
    pub fn on_event(&mut self, e: &SupervisorEvent, unix_now: u64) {
        self.stats.events_received += 1;
        let t = self.time.unix_ns(e.robot_time_ns, unix_now);
        let ts = timestamp(t);
        self.log_json(JsonTopic::Events, &convert::event_json(e), t);
        if let Some(log) = convert::event_log(e, ts) {
            self.ch.log.log_with_meta(&log, Self::meta(t));
            self.count(topics::LOG);
        }
        let Some(body) = e.body() else {
            return;
        };
        match e.kind {
            event_kind::GRASP_PLAN => self.on_grasp_plan(&body, t, unix_now),
            event_kind::PLACEMENT => {
                if let Some(u) =
                    convert::placed_scene(&body, self.placed.len(), self.selected_height_m, ts)
                {
                    self.ch.scene.log_with_meta(&u, Self::meta(t));
                    self.count(topics::SCENE);
                    self.placed.push(u);
                }
            }
            _ => {}
        }
    }

    fn on_grasp_plan(&mut self, body: &Value, t: u64, unix_now: u64) {
        let seqs =
            ["frame_seq", "frame2_seq"].map(|k| body.get(k).and_then(Value::as_u64).unwrap_or(0));
        for seq in seqs.into_iter().filter(|s| *s > 0) {
            if self.ring.get(seq).is_some() {
                self.write_frame(seq, unix_now);
            } else {
                self.stats.plan_frames_missing += 1;
                tracing::warn!("the frame {seq} of a grasp plan was no longer held: not recorded");
            }
        }
        if let Some(f) = self.ring.get(seqs[0]) {
            let ft = self.frame_time(&f.header, unix_now);
            if let Some(ann) = convert::grasp_overlay(body, &f.header, &self.cfg, timestamp(ft)) {
                self.ch.overlay.log_with_meta(&ann, Self::meta(ft));
                self.count(topics::GRASP_OVERLAY);
            }
        }
        let (u, n) = convert::objects_scene(body, self.objects_shown, timestamp(t));
        self.objects_shown = n;
        self.ch.scene.log_with_meta(&u, Self::meta(t));
        self.count(topics::SCENE);
        self.objects = Some(SceneUpdate {
            deletions: Vec::new(),
            entities: u.entities,
        });
        let selected = body
            .get("selected_object")
            .and_then(Value::as_u64)
            .unwrap_or(0) as usize;
        self.selected_height_m = body
            .get("objects")
            .and_then(|o| o.get(selected))
            .and_then(|o| o.get("height_m"))
            .and_then(Value::as_f64)
            .unwrap_or(f64::NAN);
    }

    /// Rotates the file when it is too big or too old; the new file's path when it did.
    pub fn tick(&mut self, unix_now: u64) -> Result<Option<PathBuf>> {
        let Some(f) = &self.file else {
            return Ok(None);
        };
        let old = unix_now.saturating_sub(f.opened_unix_ns) >= self.opts.rotate_ns;
        let big =
            std::fs::metadata(&f.path).map(|m| m.len()).unwrap_or(0) >= self.opts.rotate_bytes;
        if !(old || big) {
            return Ok(None);
        }
        self.open_next(unix_now)?;
        Ok(self.current_file().map(Path::to_path_buf))
    }

    /// Finishes the file being written (a readable MCAP with its summary) and says what was
    /// written.
    pub fn finish(mut self) -> Result<RecorderStats> {
        if let Some(f) = self.file.take() {
            f.handle
                .close()
                .map_err(|e| anyhow::anyhow!("unable to finish {} since {e}", f.path.display()))?;
        }
        Ok(std::mem::take(&mut self.stats))
    }
}

#[derive(Clone, Copy)]
enum JsonTopic {
    FrameHeader,
    State,
    Status,
    Events,
    Config,
}

/// The live view's server settings.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    pub bind: String,
    pub port: u16,
}

/// The live view: the SDK's WebSocket server on an internal loopback port, behind the
/// [`FrontDoor`](crate::live::FrontDoor) on the configured address (which also serves viewers that
/// know the protocol only as `foxglove.websocket.v1`).
pub struct Live {
    door: crate::live::FrontDoor,
    server: Option<foxglove::WebSocketServerHandle>,
}

impl Live {
    /// The port viewers connect to.
    pub fn port(&self) -> u16 {
        self.door.addr().port()
    }

    /// Stops the server (the front door stops when dropped).
    pub fn stop(mut self) {
        if let Some(s) = self.server.take() {
            let _ = s.stop();
        }
    }
}

/// Starts the live view (Foxglove's WebSocket server, the `foxglove.websocket.v1` protocol) on the
/// recorder's channels.
pub fn start_live(rec: &Recorder, o: &LiveOptions) -> Result<Live> {
    let listener = std::net::TcpListener::bind((o.bind.as_str(), o.port))
        .with_context(|| format!("unable to start the live view on {}:{}", o.bind, o.port))?;
    let server = rec
        .context()
        .websocket_server()
        .name("tidyarm")
        .bind("127.0.0.1", 0)
        // a slow viewer loses the oldest messages, never holds up the recorder
        .message_backlog_size(64)
        .start_blocking()
        .map_err(|e| anyhow::anyhow!("unable to start the live view's server since {e}"))?;
    let sdk = std::net::SocketAddr::from(([127, 0, 0, 1], server.port()));
    let door = crate::live::FrontDoor::start(listener, sdk)?;
    Ok(Live {
        door,
        server: Some(server),
    })
}

/// Records until `stop`: subscribes to `robot/state`, `camera/frame`, `supervisor/status` and
/// `supervisor/events` (every one of them safe-overflow: a recorder that falls behind loses
/// samples, no publisher ever waits for it) and feeds the [`Recorder`]. `on_file` is told of
/// every file begun; `beat` each loop iteration.
pub fn run(
    node: &Node<ipc::Service>,
    rec: &mut Recorder,
    stop: &AtomicBool,
    mut on_file: impl FnMut(&Path),
    mut beat: impl FnMut(),
) -> Result<()> {
    let state_sub = open_robot_state(node)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("unable to subscribe to robot/state since {e:?}"))?;
    let frame_sub = frame_subscriber(&open_camera_frame(node)?)?;
    let status_sub = open_supervisor_status(node)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("unable to subscribe to supervisor/status since {e:?}"))?;
    let events_sub = open_supervisor_events(node)?
        .subscriber_builder()
        .buffer_size(EVENTS_QUEUE)
        .create()
        .map_err(|e| anyhow::anyhow!("unable to subscribe to supervisor/events since {e:?}"))?;
    if let Some(p) = rec.current_file() {
        on_file(p);
    }
    while !stop.load(Ordering::Relaxed) {
        beat();
        let mut busy = false;
        let now = unix_now_ns();
        while let Some(s) = frame_sub
            .receive()
            .map_err(|e| anyhow::anyhow!("unable to receive camera/frame since {e:?}"))?
        {
            busy = true;
            rec.on_frame(s.user_header(), s.payload(), now);
        }
        if let Some(s) = state_sub
            .receive()
            .map_err(|e| anyhow::anyhow!("unable to receive robot/state since {e:?}"))?
        {
            busy = true;
            rec.on_state(s.payload(), now);
        }
        if let Some(s) = status_sub
            .receive()
            .map_err(|e| anyhow::anyhow!("unable to receive supervisor/status since {e:?}"))?
        {
            busy = true;
            rec.on_status(s.payload(), now);
        }
        while let Some(e) = events_sub
            .receive()
            .map_err(|e| anyhow::anyhow!("unable to receive supervisor/events since {e:?}"))?
        {
            busy = true;
            rec.on_event(e.payload(), now);
        }
        if let Some(p) = rec.tick(now)? {
            on_file(&p);
        }
        if !busy {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    Ok(())
}
