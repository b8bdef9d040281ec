//! The supervisor as a service on a running cell: it attaches to the services by iceoryx2 prefix
//! and to the PG70 on `gripper.serial_device` (it never starts another process), runs the state
//! machine one robot cycle at a time, answers `supervisor/command`, publishes
//! `supervisor/status` (10 Hz and on every change) and `supervisor/events`, writes a report
//! after each run, and on SIGTERM/SIGINT stops the arm smoothly and exits once it holds.
//!
//! * `run` mode (`supervisor run`): starts a run at once and exits when it ends (the harness,
//!   `scripts/demo`); a fault ends the run with its report and exit code 1.
//! * `serve` mode (`supervisor serve`, the systemd unit): comes up idle with the arm where it
//!   stands and waits for `start`; after a run it waits for the next command.

use anyhow::{Context, Result, anyhow};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use rt_config::Config;
use shared_types::ipc::{IpcSetup, cleanup_stale_nodes, create_node};
use shared_types::provenance::Provenance;
use shared_types::state::servo_mode;
use shared_types::supervisor::{
    CommandReply, SupervisorStatus, event_kind, open_supervisor_command, open_supervisor_status,
};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime};
use tidyarm_client::gripper::{DriverConfig, Gripper};
use tidyarm_client::motion::{MotionClient, MotionClientOptions};
use tidyarm_client::planner::PlannerClient;
use tidyarm_client::stop::StopClient;

use super::cell::{CellCamera, CellEvents, CellGripper, CellMotion, CellPlanner};
use super::ledger::Ledger;
use super::machine::{Machine, RunEnd, RunRecord, Settings, StateKind, Timeouts};
use super::ports::Io;
use super::report::{PreviousRun, RunReport};
use super::task::Task;

/// The grasp method the planner is asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum GraspMethod {
    /// The thesis's: the longest overlap wins.
    Thesis,
    /// Centre of mass, neighbours, robustness.
    Improved,
}

impl GraspMethod {
    /// `GRASP_METHOD_*`.
    pub fn code(self) -> u32 {
        match self {
            Self::Thesis => shared_types::grasp::GRASP_METHOD_THESIS,
            Self::Improved => shared_types::grasp::GRASP_METHOD_IMPROVED,
        }
    }
    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Thesis => "thesis",
            Self::Improved => "improved",
        }
    }
}

/// How the service runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// One run, started at once; exit when it ends.
    Run,
    /// Wait for commands; after a run, wait again.
    Serve,
}

/// Options of `supervisor run` / `supervisor serve`.
#[derive(Debug, Clone)]
pub struct ServiceOptions {
    /// The system configuration.
    pub config: PathBuf,
    /// iceoryx2 set-up (prefix, config file).
    pub ipc: IpcSetup,
    /// Reports go here (`serve`: one `run-NNN` folder per run).
    pub out: PathBuf,
    /// The tray ledger (default `[supervisor] ledger_path`).
    pub ledger: Option<PathBuf>,
    /// Run or serve.
    pub mode: Mode,
    /// Grasp method.
    pub method: GraspMethod,
    /// Stop picking once this many objects are on the tray.
    pub max_objects: usize,
    /// Take a second frame a stereo baseline away for the heights.
    pub stereo: bool,
    /// A name for the run in the report (e.g. the simulated scenario).
    pub label: String,
    /// How long to wait (wall) for the servo's first state and for command mode.
    pub attach_timeout: Duration,
    /// A previous run's report.json whose time per phase the (first) report is compared with;
    /// a service compares each later run with the one before.
    pub compare_with: Option<PathBuf>,
    /// Jogging's bounds (`jog` commands from `supervisor jog`).
    pub jog: crate::jog::JogLimits,
}

/// SIGTERM/SIGINT seen.
static SIGNALLED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    SIGNALLED.store(true, Ordering::SeqCst);
}

fn install_signal_handlers() {
    // SAFETY: the handler only stores to an atomic (async-signal-safe).
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

/// A needed service or device is not there (exit 69).
pub use rt_config::lifecycle::Unavailable;

/// How the service ended.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceEnd {
    /// The last run's end, if a run ended.
    pub last_run: Option<RunEnd>,
    /// Runs completed.
    pub runs: u32,
    /// The last report's JSON (run mode).
    pub report: Option<serde_json::Value>,
}

/// Wall time without a fresh robot state, while working, after which the machine faults.
const STATE_WATCHDOG: Duration = Duration::from_secs(10);
/// Status publication period (wall).
const STATUS_PERIOD: Duration = Duration::from_millis(100);

/// Attaches to the running cell and runs the service until it ends.
pub fn run(opts: &ServiceOptions, notify: &mut dyn FnMut(Lifecycle<'_>)) -> Result<ServiceEnd> {
    let cfg = Config::load(&opts.config)?;
    let mut previous = opts
        .compare_with
        .as_deref()
        .map(PreviousRun::load)
        .transpose()?;
    install_signal_handlers();
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("unable to create the report folder {}", opts.out.display()))?;
    let ipc = opts.ipc.config().context("unable to set up iceoryx2")?;
    let cleaned = cleanup_stale_nodes(&ipc).context("unable to clean up stale iceoryx2 nodes")?;
    if cleaned.removed > 0 {
        tracing::info!(
            "removed {} stale iceoryx2 node(s) of dead peers",
            cleaned.removed
        );
    }
    let node = create_node(&ipc, "supervisor").context("unable to create the supervisor's node")?;
    let ledger_path = opts
        .ledger
        .clone()
        .unwrap_or_else(|| PathBuf::from(&cfg.supervisor.ledger_path));
    let ledger = Ledger::open(&ledger_path)?;
    tracing::info!(
        "tray ledger {}: {} object(s) on the tray{}",
        ledger_path.display(),
        ledger.entries().len(),
        ledger
            .replay()
            .last
            .as_ref()
            .map_or(String::new(), |r| format!(
                ", last record: {}",
                r.describe()
            ))
    );
    let mut motion = CellMotion::new(
        MotionClient::open(&node, MotionClientOptions::from_config(&cfg, "supervisor"))?,
        StopClient::open(&node, "supervisor")?,
    );
    let device = PathBuf::from(&cfg.gripper.serial_device);
    let drv = Gripper::open(&device, DriverConfig::from_config(&cfg)).map_err(|e| {
        anyhow!(Unavailable(format!(
            "unable to attach to the PG70 since {e} (gripper.serial_device)"
        )))
    })?;
    let mut gripper = CellGripper::new(drv);
    let timeouts = Timeouts::default();
    let mut planner = CellPlanner::new(PlannerClient::open(&node)?, timeouts.planner_s);
    let mut camera = CellCamera::open(&node).map_err(|e| anyhow!("{e}"))?;
    let mut events = CellEvents::open(&node).map_err(|e| anyhow!("{e}"))?;
    let status_svc = open_supervisor_status(&node)?;
    let status_pub: Publisher<ipc::Service, SupervisorStatus, ()> = status_svc
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("unable to publish supervisor/status since {e:?}"))?;
    let command_svc = open_supervisor_command(&node)?;
    let server = command_svc
        .server_builder()
        .create()
        .map_err(|e| anyhow!("unable to serve supervisor/command since {e:?}"))?;

    // The servo's first state: the arm where it stands.
    let first = motion
        .client
        .wait_until(opts.attach_timeout, |_| true)
        .map_err(|e| {
            anyhow!(Unavailable(format!(
                "unable to attach to robot/state since {e} (is fri-servo running on this prefix?)"
            )))
        })?;
    tracing::info!(
        "attached: robot time {:.3} s, servo mode {}, faults {:#x}",
        first.robot_time_ns as f64 * 1e-9,
        first.servo_mode,
        first.faults
    );
    let settings = Settings {
        method: opts.method.code(),
        stereo: opts.stereo,
        max_objects: opts.max_objects,
        skip_unfit: cfg.place.mode == "skip",
        grip_force_n: cfg.gripper.grip_force_n,
        wait_for_clearing: opts.mode == Mode::Serve,
        timeouts,
    };
    let mut machine = Machine::new(Task::from_config(&cfg)?, settings, ledger)
        .with_jogging(crate::jog::JogSetup::new(&cfg, opts.jog)?);
    {
        let mut io = Io {
            motion: &mut motion,
            gripper: &mut gripper,
            planner: &mut planner,
            camera: &mut camera,
            events: &mut events,
        };
        machine.attach(&mut io);
    }
    if opts.mode == Mode::Run && machine.state() == StateKind::Faulted {
        return Err(anyhow!(
            "unable to start a run since {}; a restarted supervisor moves only after an operator's ack and start (supervisor serve, then supervisor ctl ack, supervisor ctl start)",
            machine
                .fault()
                .map_or_else(String::new, ToString::to_string)
        ));
    }
    // The operator page: one more client of the services, in a thread of its own. A page that
    // cannot be served (its port taken) is logged, and the application goes on without it.
    let _page = if cfg.supervisor.web_bind.is_empty() {
        None
    } else {
        let started = cfg
            .supervisor
            .web_bind
            .parse()
            .map_err(|e| anyhow!("supervisor.web_bind {:?}: {e}", cfg.supervisor.web_bind))
            .and_then(|bind| {
                crate::web::start(crate::web::WebOptions {
                    bind,
                    port: cfg.supervisor.web_port,
                    ledger: ledger_path.clone(),
                    cfg: cfg.clone(),
                    ipc: ipc.clone(),
                })
            });
        match started {
            Ok(page) => {
                println!("{}", serde_json::json!({"operator_page": page.url()}));
                Some(page)
            }
            Err(e) => {
                tracing::error!("no operator page: {e:#}");
                None
            }
        }
    };
    notify(Lifecycle::Ready);
    let wall0 = Instant::now();
    let attached_at = SystemTime::now();
    let mut last_status: Option<SupervisorStatus> = None;
    let mut last_status_at = Instant::now() - STATUS_PERIOD;
    let mut last_fresh = Instant::now();
    let mut end = ServiceEnd {
        last_run: None,
        runs: 0,
        report: None,
    };
    let mut started = opts.mode == Mode::Serve;
    // An operator's `start` while the servo does not yet command the robot (the KRC still
    // switching to command mode, e.g. right after the cell came up): it takes effect once the
    // servo commands, as run mode's start does; any other command cancels it.
    let mut deferred_start: Option<(Instant, u64)> = None;
    let mut signal_taken = false;
    let slow_step = Duration::from_secs_f64(cfg.supervisor.lease_s / 4.0);
    loop {
        let working = machine.wants_ticks();
        if working {
            match motion.client.tick(Duration::from_millis(5)) {
                Ok(t) if t.fresh => {
                    last_fresh = Instant::now();
                    tracing::trace!(
                        target: "supervisor::ticks",
                        "t {:.3} active {} result {} id {} valid_until {:.3} traj {:.3}/{:.3}",
                        t.state.robot_time_ns as f64 * 1e-9,
                        t.state.active_id,
                        t.state.result,
                        t.state.result_id,
                        t.state.valid_until_robot_time_ns as f64 * 1e-9,
                        t.state.traj_time_s,
                        t.state.traj_duration_s
                    );
                }
                Ok(_) => {}
                Err(e) => tracing::warn!("robot/state: {e}"),
            }
        } else {
            motion.client.release_clock();
            if motion.client.poll().is_some() {
                last_fresh = Instant::now();
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        notify(Lifecycle::Alive);
        let mut io = Io {
            motion: &mut motion,
            gripper: &mut gripper,
            planner: &mut planner,
            camera: &mut camera,
            events: &mut events,
        };
        if !started {
            // Run mode: start once the servo commands the robot.
            let commanding = io
                .motion
                .state()
                .is_some_and(|s| s.servo_mode == servo_mode::COMMAND);
            if commanding {
                if let Err(e) = machine.command(
                    shared_types::supervisor::OperatorCommandKind::Start,
                    0,
                    &mut io,
                ) {
                    return Err(anyhow!("unable to start the run since {e}"));
                }
                started = true;
            } else if wall0.elapsed() > opts.attach_timeout {
                return Err(anyhow!(Unavailable(
                    "unable to start the run since the servo never commanded the robot (is the KRC in command mode?)".into()
                )));
            }
        }
        let commanding = io
            .motion
            .state()
            .is_some_and(|s| s.servo_mode == servo_mode::COMMAND);
        if let Some((deadline, arg)) = deferred_start {
            if commanding {
                deferred_start = None;
                match machine.command(
                    shared_types::supervisor::OperatorCommandKind::Start,
                    arg,
                    &mut io,
                ) {
                    Ok(what) => tracing::info!("the servo commands the robot: start: {what}"),
                    Err(why) => {
                        tracing::warn!("the servo commands the robot, but start was refused: {why}")
                    }
                }
            } else if Instant::now() > deadline {
                deferred_start = None;
                tracing::warn!(
                    "start dropped: the servo did not command the robot within {:?} (is the KRC in command mode?)",
                    opts.attach_timeout
                );
            }
        }
        // Operator commands.
        loop {
            let active = match server.receive() {
                Ok(Some(a)) => a,
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("unable to receive supervisor/command since {e:?}");
                    break;
                }
            };
            let c = *active.payload();
            if c.kind().is_some() {
                deferred_start = None;
            }
            let reply = match c.kind() {
                Some(shared_types::supervisor::OperatorCommandKind::Start) if !commanding => {
                    tracing::info!(
                        "command start from {:?}: deferred until the servo commands the robot",
                        c.origin_text()
                    );
                    deferred_start = Some((Instant::now() + opts.attach_timeout, c.arg));
                    CommandReply::new(
                        c.request_id,
                        true,
                        machine.state().code(),
                        "start: waiting for the servo to command the robot (the KRC's command mode); the run starts then",
                    )
                }
                Some(shared_types::supervisor::OperatorCommandKind::Jog)
                    if c.arg == crate::app::machine::JOG_RELOAD =>
                {
                    let r = reload_for_jogging(&opts.config, opts.jog)
                        .map_err(|e| format!("{e:#}"))
                        .and_then(|(task, setup)| machine.replace_jogging(task, setup));
                    tracing::info!("command jog reload from {:?}: {r:?}", c.origin_text());
                    match r {
                        Ok(()) => CommandReply::new(
                            c.request_id,
                            true,
                            machine.state().code(),
                            "configuration reloaded (taught poses)",
                        ),
                        Err(why) => {
                            CommandReply::new(c.request_id, false, machine.state().code(), &why)
                        }
                    }
                }
                Some(kind) => {
                    if kind == shared_types::supervisor::OperatorCommandKind::Jog {
                        // a held key repeats it every few tens of milliseconds
                        tracing::debug!("command jog {:#x} from {:?}", c.arg, c.origin_text());
                    } else {
                        tracing::info!("command {} from {:?}", kind.name(), c.origin_text());
                    }
                    match machine.command(kind, c.arg, &mut io) {
                        Ok(what) => {
                            CommandReply::new(c.request_id, true, machine.state().code(), &what)
                        }
                        Err(why) => {
                            CommandReply::new(c.request_id, false, machine.state().code(), &why)
                        }
                    }
                }
                None => CommandReply::new(
                    c.request_id,
                    false,
                    machine.state().code(),
                    &format!("unknown command code {}", c.kind),
                ),
            };
            if let Err(e) = active.send_copy(reply) {
                tracing::warn!("unable to answer supervisor/command since {e:?}");
            }
        }
        if SIGNALLED.load(Ordering::SeqCst) && !signal_taken {
            signal_taken = true;
            tracing::info!("SIGTERM/SIGINT: stopping the arm");
            notify(Lifecycle::Stopping);
            machine.signal_stop(&mut io);
        }
        if working && last_fresh.elapsed() > STATE_WATCHDOG {
            machine.lost_robot_state(&mut io, STATE_WATCHDOG);
            last_fresh = Instant::now();
        }
        let step_began = Instant::now();
        let state_before = machine.state();
        machine.step(&mut io);
        let step_took = step_began.elapsed();
        if step_took > slow_step {
            // Keep-alives go out between steps: a step this long eats into the servo's lease.
            tracing::warn!(
                "a step of the state machine took {:.0} ms ({} -> {}); the lease is {:.0} ms",
                step_took.as_secs_f64() * 1e3,
                state_before.name(),
                machine.state().name(),
                cfg.supervisor.lease_s * 1e3
            );
        }
        // Reports.
        let record = machine.take_report().or_else(|| {
            (opts.mode == Mode::Run
                && started
                && machine.state() == StateKind::Faulted
                && machine.at_rest(&io))
            .then(|| machine.finish_run())
            .flatten()
        });
        if let Some(rec) = record {
            let dir = match opts.mode {
                Mode::Run => opts.out.clone(),
                Mode::Serve => opts.out.join(format!("run-{:03}", rec.run)),
            };
            let json = write_report(
                &dir,
                &cfg,
                opts,
                &rec,
                ReportTimes {
                    wall_s: wall0.elapsed().as_secs_f64(),
                    attached_at,
                },
                previous.take(),
            )?;
            previous = PreviousRun::from_json(&json, &dir.display().to_string())
                .inspect_err(|e| {
                    tracing::warn!("the next run is not compared with this one: {e:#}")
                })
                .ok();
            let now = io.motion.state().map_or(0, |s| s.robot_time_ns);
            io.events.emit(
                event_kind::REPORT,
                None,
                now,
                serde_json::json!({"run": rec.run, "dir": dir.display().to_string(), "end": rec.end}),
            );
            end.runs += 1;
            end.last_run = Some(rec.end.clone());
            end.report = Some(json);
            if opts.mode == Mode::Run {
                publish_status(&status_pub, &machine, &io, &mut last_status);
                break;
            }
        }
        // Status: 10 Hz and on change.
        let snap = machine.status();
        let changed = last_status.as_ref().is_none_or(|l| {
            l.state != snap.state
                || l.paused != snap.paused
                || l.object != snap.object
                || l.failed != snap.failed
                || l.placed != snap.placed
                || l.handed_over != snap.handed_over
                || l.grasped != snap.grasped
                || l.ledger_records != snap.ledger_records
        });
        if changed || last_status_at.elapsed() >= STATUS_PERIOD {
            publish_status(&status_pub, &machine, &io, &mut last_status);
            last_status_at = Instant::now();
            notify(Lifecycle::Status(&snap.phase_text()));
        }
        if signal_taken && machine.at_rest(&io) {
            if opts.mode == Mode::Run
                && end.report.is_none()
                && let Some(rec) = machine.finish_run()
            {
                let json = write_report(
                    &opts.out,
                    &cfg,
                    opts,
                    &rec,
                    ReportTimes {
                        wall_s: wall0.elapsed().as_secs_f64(),
                        attached_at,
                    },
                    previous.take(),
                )?;
                end.last_run = Some(rec.end.clone());
                end.report = Some(json);
            }
            publish_status(&status_pub, &machine, &io, &mut last_status);
            tracing::info!("the arm holds; exiting");
            break;
        }
    }
    motion.client.release_clock();
    Ok(end)
}

/// What the service tells its supervisor (systemd) about itself.
pub enum Lifecycle<'a> {
    /// Ports open, attached to the cell.
    Ready,
    /// The main loop iterated.
    Alive,
    /// What it does, in words.
    Status(&'a str),
    /// Stopping.
    Stopping,
}

fn publish_status(
    p: &Publisher<ipc::Service, SupervisorStatus, ()>,
    machine: &Machine,
    io: &Io<'_>,
    last: &mut Option<SupervisorStatus>,
) {
    let mut s = machine.status();
    let seq = last.as_ref().map_or(0, |l| l.seq) + 1;
    s.seq = seq;
    s.wall_time_ns = shared_types::clock::monotonic_ns();
    if let Some(st) = io.motion.state() {
        s.servo_faults = st.faults;
        s.robot_time_ns = st.robot_time_ns;
    }
    if let Err(e) = p.send_copy(s) {
        tracing::warn!("unable to publish supervisor/status since {e:?}");
    }
    *last = Some(s);
}

/// When a run's report is written: the wall time since the processes started and when the
/// supervisor attached.
struct ReportTimes {
    wall_s: f64,
    attached_at: SystemTime,
}

fn write_report(
    dir: &Path,
    cfg: &Config,
    opts: &ServiceOptions,
    rec: &RunRecord,
    times: ReportTimes,
    previous: Option<PreviousRun>,
) -> Result<serde_json::Value> {
    std::fs::create_dir_all(dir).with_context(|| format!("unable to create {}", dir.display()))?;
    let provenance = Provenance::new(times.attached_at, Some(cfg.effective_sha256()));
    let report = RunReport::new(
        &opts.label,
        opts.method.name(),
        rec,
        times.wall_s,
        provenance,
    )
    .compared_with(previous);
    report.write(dir, &rec.samples, cfg, &rec.placed_history)?;
    tracing::info!(
        "run {}: {} placed, {} handed over, {} left on the tray, {:.1} s robot time; report in {}",
        rec.run,
        report.placed,
        report.handed_over,
        report.left_on_tray,
        report.total_robot_s,
        dir.display()
    );
    Ok(serde_json::to_value(&report)?)
}

/// The task and the jog set-up of the configuration as its files now say (after `teach`).
fn reload_for_jogging(
    config: &std::path::Path,
    limits: crate::jog::JogLimits,
) -> Result<(Task, crate::jog::JogSetup)> {
    let cfg = Config::load(config)?;
    Ok((
        Task::from_config(&cfg)?,
        crate::jog::JogSetup::new(&cfg, limits)?,
    ))
}
