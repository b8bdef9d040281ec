//! The simulated cell: robot-sim plus the production processes, each a separate process started
//! with the arguments of its systemd unit, as a real cell runs them.
//!
//! [`SimCell::start`] writes the run's configuration (`OUT/cell.toml`, see [`config`]), then
//! starts, in this order, waiting for each to be ready:
//!
//! | process | command line | ready when |
//! |---|---|---|
//! | `fri-servo` | `ExecStart=` of `scripts/systemd/tidyarm-fri-servo.service` ([`mod@unit`]) + `--stats-out OUT/servo-stats.json` | it prints `{"fri_port": N}` |
//! | `robot-sim` | `robot-sim run --config OUT/cell.toml [--scenario S] --clock lockstep\|realtime --stats-out OUT/sim-stats.json --trace-out OUT/sim-trace.bin --truth-out OUT/scene-truth.json --sim-truth-out OUT/sim-truth.json [--perturb SEED]` (it has no unit: these are the harness's own; the trace is the arm's true trajectory, the truth where every object ended) | it prints `{"krc_port": N}` and `{"gripper_pty": PATH}` and `OUT/pg70.pty` links to it |
//! | `camera-grabber` | `ExecStart=` of `tidyarm-camera-grabber.service`, its `--source` replaced by `sim` (or, once the unit names none, `[camera] source = "sim"` in `cell.toml`) | one of its nodes publishes on `camera/frame` |
//! | `planner` | `ExecStart=` of `tidyarm-planner.service` | one of its nodes serves `planner/grasp` |
//! | `recorder` (with [`SimCellOptions::recorder`]) | `ExecStart=` of `tidyarm-recorder.service`; `cell.toml` points `[recorder] dir` at `OUT/recordings` and its live view at a free port | it prints `{"recording": PATH, "live_port": N}` |
//!
//! Every child gets the cell's iceoryx2 prefix in `TIDYARM_IPC_PREFIX` and its iceoryx2 config
//! in `TIDYARM_ICEORYX2_CONFIG` (the units' `--prefix` is dropped, their `/etc/tidyarm/` paths
//! substituted, see [`mod@unit`]); its stderr goes to `OUT/<name>.log` (a restarted process's
//! earlier log is kept as `OUT/<name>.<n>.log`). [`SimCellOptions::extra_args`] appends
//! harness-only arguments to one process (e.g. `planner --overlay-dir DIR`); nothing else
//! differs from the units. The children die with the thread that started them
//! (`PR_SET_PDEATHSIG`), so start and restart the cell from a thread that outlives it; dropping
//! the cell stops them in reverse order (SIGTERM, then SIGKILL after a grace period) and removes
//! the PTY link.
//!
//! ```no_run
//! use tidyarm_harness::cell::{SimCell, SimCellOptions, Clock};
//! let cell = SimCell::start(
//!     SimCellOptions::new("config/tidyarm.toml", "/tmp/cell")
//!         .scenario("scenarios/thesis/black-block.toml")
//!         .clock(Clock::Lockstep),
//! )
//! .unwrap();
//! println!("supervisor run --config {} (prefix {})", cell.config_path().display(), cell.prefix());
//! ```

pub mod cli;
pub mod config;
pub mod unit;

use config::{CellConfig, CellConfigError, write_cell_config_with};
use iceoryx2::prelude::*;
use shared_types::frame::open_camera_frame;
use shared_types::grasp::open_planner_grasp;
use shared_types::ipc::{CONFIG_ENV, IpcError, IpcSetup, PREFIX_ENV, create_node};
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::time::{Duration, Instant};
use tidyarm_client::procgroup::{ChildId, ProcError, ProcGroup, ProcSpec, sibling_binary};
use unit::{Substitutions, UnitCommand, UnitError};

/// robot-sim's true trajectory of the arm (`robot_sim::krc::trace`), in the cell's folder.
pub const SIM_TRACE: &str = "sim-trace.bin";
/// Where robot-sim's objects are when it stops, in the cell's folder.
pub const SCENE_TRUTH: &str = "scene-truth.json";
/// robot-sim's effective truth of the cell (camera, hand-eye, table, tray; `--sim-truth-out`).
pub const SIM_TRUTH: &str = "sim-truth.json";

/// robot-sim's clock mode (DESIGN.md §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Clock {
    /// Robot time advances as fast as every participant allows (tests, evaluations).
    #[default]
    Lockstep,
    /// One FRI cycle per period of wall-clock time (live demos, latency tests).
    Realtime,
}

impl Clock {
    /// The `--clock` value.
    pub fn as_arg(self) -> &'static str {
        match self {
            Clock::Lockstep => "lockstep",
            Clock::Realtime => "realtime",
        }
    }
}

/// The processes of a simulated cell, in start order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum CellProcess {
    /// `fri-servo`.
    FriServo,
    /// `robot-sim run`.
    RobotSim,
    /// `camera-grabber run`.
    CameraGrabber,
    /// `planner serve`.
    Planner,
    /// `recorder record` (only with [`SimCellOptions::recorder`]).
    Recorder,
}

impl CellProcess {
    /// Every process a cell always starts, in start order (the recorder is optional and last).
    pub const ALL: [CellProcess; 4] = [
        CellProcess::FriServo,
        CellProcess::RobotSim,
        CellProcess::CameraGrabber,
        CellProcess::Planner,
    ];

    /// The binary's name (and the name in logs and messages).
    pub fn name(self) -> &'static str {
        match self {
            CellProcess::FriServo => "fri-servo",
            CellProcess::RobotSim => "robot-sim",
            CellProcess::CameraGrabber => "camera-grabber",
            CellProcess::Planner => "planner",
            CellProcess::Recorder => "recorder",
        }
    }
}

impl std::fmt::Display for CellProcess {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for CellProcess {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .chain([CellProcess::Recorder])
            .find(|p| p.name() == s)
            .ok_or_else(|| {
                format!(
                    "unknown cell process {s:?}; one of {}, recorder",
                    Self::ALL.map(CellProcess::name).join(", ")
                )
            })
    }
}

/// How to start a [`SimCell`]: [`SimCellOptions::new`] and the builder methods.
#[derive(Debug, Clone)]
pub struct SimCellOptions {
    /// The system configuration the cell's `cell.toml` is made from.
    pub config: PathBuf,
    /// robot-sim's scenario (`None`: an empty table).
    pub scenario: Option<PathBuf>,
    /// The cell's folder: `cell.toml`, `pg70.pty`, logs, statistics (created if missing).
    pub out: PathBuf,
    /// robot-sim's clock.
    pub clock: Clock,
    /// iceoryx2 prefix; `None`: a fresh one (`sim<pid>_<n>_`).
    pub prefix: Option<String>,
    /// iceoryx2 config file; `None`: the one every process finds (`$TIDYARM_ICEORYX2_CONFIG`,
    /// else `config/iceoryx2.toml` above the working directory or the executable), else the
    /// built-in copy written to `OUT/iceoryx2.toml`.
    pub ipc_config: Option<PathBuf>,
    /// Where the binaries are; `None`: beside the running executable
    /// ([`sibling_binary`]).
    pub bin_dir: Option<PathBuf>,
    /// How long each process may take to become ready.
    pub ready_timeout: Duration,
    /// SIGTERM → SIGKILL grace when stopping a process.
    pub stop_grace: Duration,
    /// Harness-only arguments appended to a process's command line.
    pub extra_args: Vec<(CellProcess, Vec<String>)>,
    /// Values set in `cell.toml` on top of the given configuration (dotted key, value).
    pub config_edits: Vec<(String, toml::Value)>,
    /// robot-sim's `--perturb`: its truth (camera, hand-eye, table, tray) drawn away from the
    /// config by this seed. The effective truth is in `OUT/sim-truth.json` either way.
    pub perturb: Option<u64>,
    /// Start the recorder too (its unit's command line): `OUT/recordings/*.mcap` and a live view.
    pub recorder: bool,
}

impl SimCellOptions {
    /// A lockstep cell with the configuration `config` in the folder `out`, on an empty table.
    pub fn new(config: impl Into<PathBuf>, out: impl Into<PathBuf>) -> Self {
        Self {
            config: config.into(),
            scenario: None,
            out: out.into(),
            clock: Clock::Lockstep,
            prefix: None,
            ipc_config: None,
            bin_dir: None,
            ready_timeout: Duration::from_secs(60),
            stop_grace: Duration::from_secs(3),
            extra_args: Vec::new(),
            config_edits: Vec::new(),
            perturb: None,
            recorder: false,
        }
    }
    /// Starts the recorder with the cell.
    pub fn recorder(mut self, on: bool) -> Self {
        self.recorder = on;
        self
    }
    /// Sets robot-sim's scenario.
    pub fn scenario(mut self, s: impl Into<PathBuf>) -> Self {
        self.scenario = Some(s.into());
        self
    }
    /// Sets the clock.
    pub fn clock(mut self, c: Clock) -> Self {
        self.clock = c;
        self
    }
    /// Sets the iceoryx2 prefix.
    pub fn prefix(mut self, p: impl Into<String>) -> Self {
        self.prefix = Some(p.into());
        self
    }
    /// Sets the iceoryx2 config file.
    pub fn ipc_config(mut self, p: impl Into<PathBuf>) -> Self {
        self.ipc_config = Some(p.into());
        self
    }
    /// Sets the folder of the binaries.
    pub fn bin_dir(mut self, d: impl Into<PathBuf>) -> Self {
        self.bin_dir = Some(d.into());
        self
    }
    /// Sets the readiness timeout per process.
    pub fn ready_timeout(mut self, t: Duration) -> Self {
        self.ready_timeout = t;
        self
    }
    /// Sets the stop grace period.
    pub fn stop_grace(mut self, t: Duration) -> Self {
        self.stop_grace = t;
        self
    }
    /// Sets a dotted key of `cell.toml` (on top of the given configuration).
    pub fn config_edit(mut self, key: impl Into<String>, value: toml::Value) -> Self {
        self.config_edits.push((key.into(), value));
        self
    }
    /// Appends harness-only arguments to `p`'s command line.
    pub fn extra_args<I: IntoIterator<Item = S>, S: Into<String>>(
        mut self,
        p: CellProcess,
        args: I,
    ) -> Self {
        self.extra_args
            .push((p, args.into_iter().map(Into::into).collect()));
        self
    }
}

/// Why a cell could not be started or driven.
#[derive(Debug, thiserror::Error)]
pub enum CellError {
    /// The run's configuration.
    #[error(transparent)]
    Config(#[from] CellConfigError),
    /// A unit's command line.
    #[error(transparent)]
    Unit(#[from] UnitError),
    /// iceoryx2 set-up of the readiness checks.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A file or folder of the cell.
    #[error("unable to {action} {path} since {source}")]
    Io {
        /// What was attempted.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A binary was not found or could not be started.
    #[error("unable to start {process} since {source}")]
    Spawn {
        /// The process.
        process: CellProcess,
        /// Cause.
        source: ProcError,
    },
    /// A process did not become ready.
    #[error("{process} did not become ready ({source}); its log is {log}")]
    NotReady {
        /// The process.
        process: CellProcess,
        /// Its stderr log.
        log: PathBuf,
        /// What went wrong.
        source: ReadyError,
    },
}

/// What a readiness wait ran into.
#[derive(Debug, thiserror::Error)]
pub enum ReadyError {
    /// Waiting for a stdout line.
    #[error(transparent)]
    Stdout(#[from] ProcError),
    /// The process exited.
    #[error("it exited ({status}) while {what}")]
    Exited {
        /// Exit status, as text.
        status: String,
        /// What was waited for.
        what: String,
    },
    /// Nothing happened in time.
    #[error("no {what} within {timeout:?}")]
    Timeout {
        /// What was waited for.
        what: String,
        /// The wait.
        timeout: Duration,
    },
    /// A stdout value was not what robot-sim or the servo promise.
    #[error("{0}")]
    Unexpected(String),
}

/// A running simulated cell; dropping it stops every process.
pub struct SimCell {
    group: ProcGroup,
    ids: Vec<(CellProcess, ChildId)>,
    restarts: Vec<(CellProcess, u32)>,
    prefix: String,
    ipc_config: PathBuf,
    cell: CellConfig,
    out: PathBuf,
    krc_port: u16,
    gripper_pty: PathBuf,
    ready_timeout: Duration,
    bin_dir: PathBuf,
    live_port: Option<u16>,
    recording: Option<PathBuf>,
}

fn io(action: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> CellError {
    let path = path.to_path_buf();
    move |source| CellError::Io {
        action,
        path,
        source,
    }
}

impl SimCell {
    /// Writes `OUT/cell.toml` and starts the cell's processes, each ready before the next.
    pub fn start(opts: SimCellOptions) -> Result<SimCell, CellError> {
        std::fs::create_dir_all(&opts.out).map_err(io("create", &opts.out))?;
        let out = std::path::absolute(&opts.out).map_err(io("resolve", &opts.out))?;
        let prefix = opts.prefix.clone().unwrap_or_else(fresh_prefix);
        let ipc_config = match &opts.ipc_config {
            Some(p) => std::path::absolute(p).map_err(io("resolve", p))?,
            None => match IpcSetup::new(&prefix).resolve_file() {
                Some(p) => std::path::absolute(&p).map_err(io("resolve", &p))?,
                None => {
                    let p = out.join("iceoryx2.toml");
                    std::fs::write(&p, shared_types::ipc::BUILTIN_CONFIG_TOML)
                        .map_err(io("write", &p))?;
                    p
                }
            },
        };
        let parse = |(name, text): (&str, &str)| UnitCommand::parse(name, text);
        let mut servo = parse(unit::shipped::FRI_SERVO)?;
        let mut grabber = parse(unit::shipped::CAMERA_GRABBER)?;
        let planner = parse(unit::shipped::PLANNER)?;
        let recorder = if opts.recorder {
            Some(parse(unit::shipped::RECORDER)?)
        } else {
            None
        };
        let source_in_config = !grabber.replace_value("--source", "sim");
        let cell =
            write_cell_config_with(&opts.config, &out, source_in_config, &opts.config_edits)?;
        // A new simulated cell has an empty tray: so has its supervisor's ledger.
        let ledger = out.join(config::LEDGER);
        if ledger.exists() {
            std::fs::remove_file(&ledger).map_err(io("remove", &ledger))?;
        }
        servo.push_args([
            "--stats-out".to_string(),
            out.join("servo-stats.json").to_string_lossy().into_owned(),
        ]);
        let bin_dir = match &opts.bin_dir {
            Some(d) => d.clone(),
            None => {
                let sim = sibling_binary("robot-sim").map_err(|source| CellError::Spawn {
                    process: CellProcess::RobotSim,
                    source,
                })?;
                sim.parent().map(Path::to_path_buf).unwrap_or_default()
            }
        };
        let subst = Substitutions {
            bin_dir: bin_dir.clone(),
            config: cell.path.clone(),
            ipc_config: ipc_config.clone(),
        };
        let mut sim_args = vec!["run".to_string(), "--config".into()];
        sim_args.push(cell.path.to_string_lossy().into_owned());
        if let Some(s) = &opts.scenario {
            let s = std::path::absolute(s).map_err(io("resolve", s))?;
            sim_args.push("--scenario".into());
            sim_args.push(s.to_string_lossy().into_owned());
        }
        sim_args.extend([
            "--clock".to_string(),
            opts.clock.as_arg().into(),
            "--stats-out".into(),
            out.join("sim-stats.json").to_string_lossy().into_owned(),
            "--trace-out".into(),
            out.join(SIM_TRACE).to_string_lossy().into_owned(),
            "--truth-out".into(),
            out.join(SCENE_TRUTH).to_string_lossy().into_owned(),
            "--sim-truth-out".into(),
            out.join(SIM_TRUTH).to_string_lossy().into_owned(),
        ]);
        if let Some(seed) = opts.perturb {
            sim_args.extend(["--perturb".to_string(), seed.to_string()]);
        }
        let mut commands = Vec::new();
        let mut processes = vec![
            (CellProcess::FriServo, Some(servo)),
            (CellProcess::RobotSim, None),
            (CellProcess::CameraGrabber, Some(grabber)),
            (CellProcess::Planner, Some(planner)),
        ];
        if let Some(r) = recorder {
            processes.push((CellProcess::Recorder, Some(r)));
        }
        for (p, u) in processes {
            let (exe, mut args) = match u {
                Some(u) => u.resolve(&subst)?,
                None => (
                    bin_dir.join(p.name()),
                    sim_args.iter().map(Into::into).collect(),
                ),
            };
            for (q, extra) in &opts.extra_args {
                if *q == p {
                    args.extend(extra.iter().map(Into::into));
                }
            }
            if !exe.is_file() {
                return Err(CellError::Spawn {
                    process: p,
                    source: ProcError::NotFound {
                        name: p.name().into(),
                        beside: exe,
                    },
                });
            }
            let spec = ProcSpec::new(p.name(), exe)
                .args(args)
                .env(PREFIX_ENV, &prefix)
                .env(CONFIG_ENV, &ipc_config)
                .stderr_to(out.join(format!("{}.log", p.name())))
                .stop_grace(opts.stop_grace);
            commands.push((p, spec));
        }
        let mut me = SimCell {
            group: ProcGroup::new(),
            ids: Vec::new(),
            restarts: Vec::new(),
            prefix,
            ipc_config,
            out,
            krc_port: 0,
            gripper_pty: PathBuf::new(),
            live_port: None,
            recording: None,
            ready_timeout: opts.ready_timeout,
            bin_dir: bin_dir.clone(),
            cell,
        };
        for (p, spec) in commands {
            tracing::info!("cell: starting {p}: {}", spec.command_line());
            let id = me
                .group
                .spawn(spec)
                .map_err(|source| CellError::Spawn { process: p, source })?;
            me.ids.push((p, id));
            me.wait_ready(p)?;
        }
        tracing::info!(
            "cell: up on prefix {} (config {}, PG70 {})",
            me.prefix,
            me.cell.path.display(),
            me.cell.pty_link.display()
        );
        Ok(me)
    }

    fn id(&self, p: CellProcess) -> ChildId {
        self.ids
            .iter()
            .find(|(q, _)| *q == p)
            .map(|(_, id)| *id)
            .expect("every cell process is started by SimCell::start")
    }

    fn log_path(&self, p: CellProcess) -> PathBuf {
        self.out.join(format!("{}.log", p.name()))
    }

    fn wait_ready(&mut self, p: CellProcess) -> Result<(), CellError> {
        let timeout = self.ready_timeout;
        let r = match p {
            CellProcess::FriServo => self.wait_servo(timeout),
            CellProcess::RobotSim => self.wait_sim(timeout),
            CellProcess::CameraGrabber => self.wait_port(p, timeout),
            CellProcess::Planner => self.wait_port(p, timeout),
            CellProcess::Recorder => self.wait_recorder(timeout),
        };
        r.map_err(|source| CellError::NotReady {
            process: p,
            log: self.log_path(p),
            source,
        })
    }

    fn wait_servo(&mut self, timeout: Duration) -> Result<(), ReadyError> {
        let c = self.group.get_mut(self.id(CellProcess::FriServo));
        let port = c.wait_json_u64("fri_port", timeout)?;
        if port != u64::from(self.cell.fri_port) {
            return Err(ReadyError::Unexpected(format!(
                "it bound FRI port {port}, not fri.port = {} of {}",
                self.cell.fri_port,
                self.cell.path.display()
            )));
        }
        Ok(())
    }

    fn wait_sim(&mut self, timeout: Duration) -> Result<(), ReadyError> {
        let c = self.group.get_mut(self.id(CellProcess::RobotSim));
        let krc = c.wait_json_u64("krc_port", timeout)?;
        let pty = c.wait_json_key("gripper_pty", timeout)?;
        let pty = pty.as_str().map(PathBuf::from).ok_or_else(|| {
            ReadyError::Unexpected(format!("it printed gripper_pty = {pty}, not a path"))
        })?;
        let linked = std::fs::read_link(&self.cell.pty_link).ok();
        if linked.as_deref() != Some(pty.as_path()) {
            return Err(ReadyError::Unexpected(format!(
                "{} links to {linked:?}, not to its PTY {}",
                self.cell.pty_link.display(),
                pty.display()
            )));
        }
        self.krc_port = u16::try_from(krc)
            .map_err(|_| ReadyError::Unexpected(format!("krc_port {krc} is not a port")))?;
        self.gripper_pty = pty;
        Ok(())
    }

    fn wait_recorder(&mut self, timeout: Duration) -> Result<(), ReadyError> {
        let c = self.group.get_mut(self.id(CellProcess::Recorder));
        let rec = c.wait_json_key("recording", timeout)?;
        let path = rec.as_str().map(PathBuf::from).ok_or_else(|| {
            ReadyError::Unexpected(format!("it printed recording = {rec}, not a path"))
        })?;
        let port = c.wait_json_key("live_port", timeout)?;
        self.live_port = port.as_u64().and_then(|p| u16::try_from(p).ok());
        self.recording = Some(path);
        Ok(())
    }

    /// The recorder's first file (with [`SimCellOptions::recorder`]).
    pub fn recording(&self) -> Option<&Path> {
        self.recording.as_deref()
    }

    /// The folder of the recorder's files.
    pub fn recordings_dir(&self) -> PathBuf {
        self.out.join(config::RECORDINGS)
    }

    /// The recorder's live view port on 127.0.0.1 (with [`SimCellOptions::recorder`]).
    pub fn live_port(&self) -> Option<u16> {
        self.live_port
    }

    /// Waits until a node of `p`'s process publishes on `camera/frame` (grabber) or serves
    /// `planner/grasp` (planner). Matching the node's pid ignores a dead predecessor's ports.
    fn wait_port(&mut self, p: CellProcess, timeout: Duration) -> Result<(), ReadyError> {
        let what = match p {
            CellProcess::CameraGrabber => "publisher on camera/frame",
            _ => "server on planner/grasp",
        };
        let setup = IpcSetup {
            config_file: Some(self.ipc_config.clone()),
            prefix: self.prefix.clone(),
            root_path: None,
        };
        let ipc_err = |e: IpcError| ReadyError::Unexpected(e.to_string());
        let ice = setup.config().map_err(ipc_err)?;
        let node = create_node(&ice, "tidyarm-sim-cell").map_err(ipc_err)?;
        let id = self.id(p);
        let end = Instant::now() + timeout;
        loop {
            let pid = i64::from(self.group.get(id).pid());
            // A service the process is still creating cannot be opened yet (`HangsInCreation`,
            // `IsBeingCreated`, …): not ready, try again, until the timeout.
            let found = match p {
                CellProcess::CameraGrabber => {
                    let Ok(svc) = open_camera_frame(&node) else {
                        if Instant::now() >= end {
                            return Err(ReadyError::Timeout {
                                what: what.into(),
                                timeout,
                            });
                        }
                        std::thread::sleep(Duration::from_millis(20));
                        continue;
                    };
                    let mut found = false;
                    svc.dynamic_config().list_publishers(|d| {
                        found |= d
                            .node_id
                            .pid::<ipc::Service>()
                            .is_ok_and(|q| i64::from(q.value()) == pid);
                        CallbackProgression::Continue
                    });
                    found
                }
                _ => {
                    let Ok(svc) = open_planner_grasp(&node) else {
                        if Instant::now() >= end {
                            return Err(ReadyError::Timeout {
                                what: what.into(),
                                timeout,
                            });
                        }
                        std::thread::sleep(Duration::from_millis(20));
                        continue;
                    };
                    let mut found = false;
                    svc.dynamic_config().list_servers(|d| {
                        found |= d
                            .node_id
                            .pid::<ipc::Service>()
                            .is_ok_and(|q| i64::from(q.value()) == pid);
                        CallbackProgression::Continue
                    });
                    found
                }
            };
            if found {
                return Ok(());
            }
            if let Some(s) = self.group.get_mut(id).try_wait() {
                return Err(ReadyError::Exited {
                    status: s.to_string(),
                    what: format!("waiting for its {what}"),
                });
            }
            if Instant::now() >= end {
                return Err(ReadyError::Timeout {
                    what: what.into(),
                    timeout,
                });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Stops `p` and starts it again with the same command line, waits until it is ready and
    /// returns its new pid. Its earlier log is kept as `OUT/<name>.<n>.log`.
    pub fn restart(&mut self, p: CellProcess) -> Result<u32, CellError> {
        let n = match self.restarts.iter_mut().find(|(q, _)| *q == p) {
            Some((_, n)) => {
                *n += 1;
                *n
            }
            None => {
                self.restarts.push((p, 1));
                1
            }
        };
        let log = self.log_path(p);
        let kept = self.out.join(format!("{}.{n}.log", p.name()));
        std::fs::rename(&log, &kept).map_err(io("keep the log", &log))?;
        let id = self.id(p);
        let pid = self
            .group
            .restart(id)
            .map_err(|source| CellError::Spawn { process: p, source })?;
        self.wait_ready(p)?;
        tracing::info!("cell: restarted {p} (pid {pid})");
        Ok(pid)
    }

    /// SIGKILLs `p` and reaps it; its exit status.
    pub fn kill(&mut self, p: CellProcess) -> Option<ExitStatus> {
        let id = self.id(p);
        self.group.get_mut(id).kill()
    }

    /// Sends `sig` to `p` (nothing once it exited).
    pub fn signal(&self, p: CellProcess, sig: libc::c_int) {
        self.group.get(self.id(p)).signal(sig);
    }

    /// `p`'s command line (`exe arg arg …`), as started.
    pub fn command_line(&self, p: CellProcess) -> String {
        self.group.get(self.id(p)).spec().command_line()
    }

    /// `p`'s pid (0 once reaped).
    pub fn pid(&self, p: CellProcess) -> u32 {
        self.group.get(self.id(p)).pid()
    }

    /// Whether `p` still runs.
    pub fn running(&mut self, p: CellProcess) -> bool {
        let id = self.id(p);
        self.group.get_mut(id).running()
    }

    /// The processes that exited, with their status.
    pub fn exited(&mut self) -> Vec<(CellProcess, ExitStatus)> {
        let mut v = Vec::new();
        for &(p, id) in &self.ids {
            if let Some(s) = self.group.get_mut(id).try_wait() {
                v.push((p, s));
            }
        }
        v
    }

    /// Where the cell's binaries are (the supervisor's too).
    pub fn bin_dir(&self) -> &Path {
        &self.bin_dir
    }

    /// The supervisor as its systemd unit starts it (`supervisor serve`, the unit's `ExecStart=`
    /// with the cell's paths), attached to this cell.
    pub fn supervisor_serve(&self) -> Result<ProcSpec, CellError> {
        let (name, text) = unit::shipped::SUPERVISOR;
        let u = UnitCommand::parse(name, text)?;
        let subst = Substitutions {
            bin_dir: self.bin_dir.clone(),
            config: self.cell.path.clone(),
            ipc_config: self.ipc_config.clone(),
        };
        let (exe, args) = u.resolve(&subst)?;
        Ok(ProcSpec::new("supervisor", exe)
            .args(args)
            .env(PREFIX_ENV, &self.prefix)
            .env(CONFIG_ENV, &self.ipc_config))
    }

    /// A process spec for another participant of this cell (the supervisor, a tool): `exe` from
    /// the cell's binary folder, the cell's prefix and iceoryx2 config in its environment.
    pub fn participant(&self, name: &str, exe: &str) -> ProcSpec {
        ProcSpec::new(name, self.bin_dir.join(exe))
            .env(PREFIX_ENV, &self.prefix)
            .env(CONFIG_ENV, &self.ipc_config)
    }

    /// The iceoryx2 prefix of every process of the cell.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The iceoryx2 config file every process of the cell loads.
    pub fn ipc_config(&self) -> &Path {
        &self.ipc_config
    }

    /// An [`IpcSetup`] for joining the cell (its prefix and config file).
    pub fn ipc(&self) -> IpcSetup {
        IpcSetup {
            config_file: Some(self.ipc_config.clone()),
            prefix: self.prefix.clone(),
            root_path: None,
        }
    }

    /// `OUT/cell.toml`, the configuration every process of the cell runs with.
    pub fn config_path(&self) -> &Path {
        &self.cell.path
    }

    /// The loaded `OUT/cell.toml`.
    pub fn config(&self) -> &rt_config::Config {
        &self.cell.config
    }

    /// `OUT/pg70.pty`: the PG70's serial device (`gripper.serial_device` of `cell.toml`), a
    /// link to robot-sim's pseudo-terminal.
    pub fn pty_path(&self) -> &Path {
        &self.cell.pty_link
    }

    /// The pseudo-terminal robot-sim serves the PG70 on (`/dev/pts/N`).
    pub fn gripper_pty(&self) -> &Path {
        &self.gripper_pty
    }

    /// The servo's FRI port (`fri.port` of `cell.toml`).
    pub fn fri_port(&self) -> u16 {
        self.cell.fri_port
    }

    /// The port robot-sim's KRC sends from.
    pub fn krc_port(&self) -> u16 {
        self.krc_port
    }

    /// The cell's folder.
    pub fn out_dir(&self) -> &Path {
        &self.out
    }
}

impl Drop for SimCell {
    fn drop(&mut self) {
        self.group.stop_all();
        let _ = std::fs::remove_file(&self.cell.pty_link);
    }
}

fn fresh_prefix() -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "sim{}_{}_",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}
