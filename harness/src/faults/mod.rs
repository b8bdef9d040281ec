//! `tidyarm-sim fault-matrix` (issue 13 §2): process-level faults on the simulated cell, one
//! independent run per cell on its own iceoryx2 prefix, and what the cell survived.
//!
//! A cell is a fault (SIGKILL; SIGSTOP for 0.5 s then SIGCONT; a crash loop: killed 5 times in
//! 10 s) on a target (camera-grabber, planner, supervisor, fri-servo — robot-sim plays the KRC
//! and stays up) in a phase of a one-object run (idle at the start pose, a free transfer, a
//! guarded descent, holding the object in transport, unpacking to the handover). The harness
//! plays systemd for the target (restart after the unit's `RestartSec=`, no more starts after
//! its `StartLimitBurst=` within `StartLimitIntervalSec=`) and an operator for the supervisor
//! (`ack` then `start` when it faulted, once the arm is at rest and the servo commands again).
//!
//! What each cell measures, from robot-sim's records (the true trajectory and where every
//! object ended), not the processes' own reports:
//! * a dead or stopped motion source (supervisor, servo) stops the arm within
//!   `d_max = v·T + v²/(2·a_stop)` — v the TCP speed at the fault, T the supervisor's lease (the
//!   servo's stop on expiry) or the KRC's bridge of missed answers (the KRC's own stop), a_stop
//!   = `[servo] stop_decel_fraction` × `[limits] tcp_accel_max_mps2` — with no joint
//!   acceleration over its limit;
//! * a restarted servo's first command is the measured position (no jump in the true joints);
//! * another process's death costs the servo no missed answer beyond the same clock's baseline
//!   run (reported beside it; gated only on a PREEMPT_RT host, `scripts/latency-gate.json`);
//! * the planner or grabber coming back is picked up without restarting anything else;
//! * after the run the ledger holds exactly the objects on robot-sim's tray (and its jaws).
//!
//! SIGSTOP cells and every cell that measures missed answers run on the realtime clock (a
//! stopped lockstep participant freezes robot time, so nothing would be tested); the servo's
//! SIGKILL and crash-loop cells run in lockstep.
//!
//! Beside these 60, the special cells of [`special`]: FRI faults mid-motion, collisions, a rogue
//! client flooding `robot/motion`, stale iceoryx2 resources after a kill, a camera that is gone.

pub mod measure;
pub mod policy;
pub mod special;

use anyhow::{Context, Result, anyhow};
use clap::{Args, ValueEnum};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde::Serialize;
use shared_types::ipc::create_node;
use shared_types::provenance::Provenance;
use shared_types::services::open_robot_state;
use shared_types::state::{RobotState, servo_mode};
use shared_types::supervisor::{
    CommandReply, OperatorCommand, OperatorCommandKind, SupervisorStatus, open_supervisor_command,
    open_supervisor_status,
};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};
use tidyarm_client::procgroup::ManagedChild;

use crate::cell::{CellProcess, Clock, SimCell, SimCellOptions};
use policy::{RestartPolicy, StartLimit};

/// A fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Fault {
    /// SIGKILL, then systemd's restart.
    Sigkill,
    /// SIGSTOP for 0.5 s, then SIGCONT.
    Sigstop,
    /// Killed 5 times in 10 s, restarted until the unit's start limit.
    CrashLoop,
}

/// A process under fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    /// camera-grabber.
    CameraGrabber,
    /// planner serve.
    Planner,
    /// supervisor serve.
    Supervisor,
    /// fri-servo.
    FriServo,
}

/// When in the run the fault comes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// At rest at the start pose, looking.
    Idle,
    /// Moving with empty jaws (the retreat from the tray).
    FreeTransfer,
    /// The guarded descent onto the object.
    GuardedDescent,
    /// Carrying the object to its slot.
    Holding,
    /// Carrying a tray object to the handover.
    Unpacking,
}

impl Phase {
    /// The supervisor state and the TCP speed (m/s) that mark it.
    fn marker(self) -> (&'static str, f64) {
        match self {
            Self::Idle => ("look", -1.0),
            Self::FreeTransfer => ("retreat", 0.1),
            Self::GuardedDescent => ("guarded_descent", 0.02),
            Self::Holding => ("transfer", 0.1),
            Self::Unpacking => ("to_handover", 0.1),
        }
    }
}

/// One cell of the matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct CellSpec {
    /// The fault.
    pub fault: Fault,
    /// Its target.
    pub target: Target,
    /// When.
    pub phase: Phase,
}

fn snake<T: Serialize>(v: T) -> String {
    serde_json::to_value(v)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

impl CellSpec {
    /// `fault/target/phase`.
    pub fn name(&self) -> String {
        format!(
            "{}/{}/{}",
            snake(self.fault),
            snake(self.target),
            snake(self.phase)
        )
    }

    /// The robot-sim clock the cell needs.
    pub fn clock(&self) -> Clock {
        match (self.fault, self.target) {
            (Fault::Sigkill | Fault::CrashLoop, Target::FriServo) => Clock::Lockstep,
            _ => Clock::Realtime,
        }
    }

    /// Every process cell: 3 faults × 4 targets × 5 phases.
    pub fn all() -> Vec<CellSpec> {
        let mut v = Vec::new();
        for fault in Fault::value_variants() {
            for target in Target::value_variants() {
                for phase in Phase::value_variants() {
                    v.push(CellSpec {
                        fault: *fault,
                        target: *target,
                        phase: *phase,
                    });
                }
            }
        }
        v
    }

    /// Whether the arm must stop because of this fault (its motion source dies or stalls).
    fn stops_the_arm(&self) -> bool {
        matches!(self.target, Target::Supervisor | Target::FriServo)
            && !matches!(self.phase, Phase::Idle)
    }

    /// Whether the run is expected to finish (the target comes back).
    fn run_finishes(&self) -> bool {
        self.fault != Fault::CrashLoop
            || matches!(self.target, Target::CameraGrabber | Target::Planner)
    }

    fn expected(&self) -> String {
        let stop = match self.target {
            Target::Supervisor => "the servo's lease stops the arm within d_max",
            Target::FriServo => {
                "the KRC stops the arm within d_max; the restarted servo's first command is the measured position"
            }
            _ => "the arm moves on as planned; the servo misses no answer beyond the baseline",
        };
        let end = match (self.fault, self.target) {
            (Fault::CrashLoop, Target::Supervisor | Target::FriServo) => {
                "the unit gives up after its start limit; the arm stays at rest"
            }
            (Fault::CrashLoop, _) => {
                "the unit gives up; the supervisor finishes the run without it (failures counted)"
            }
            (_, Target::Supervisor) => {
                "the restarted supervisor waits faulted; after ack and start the run finishes"
            }
            (_, Target::FriServo) => "after ack and start the run finishes",
            _ => "the process comes back and is picked up; the run finishes",
        };
        let stop = if self.stops_the_arm() {
            stop
        } else if matches!(self.target, Target::Supervisor | Target::FriServo) {
            "nothing moves"
        } else {
            stop
        };
        format!("{stop}; {end}; the ledger matches robot-sim's tray")
    }
}

/// A cell of the matrix: a process fault or a special cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AnyCell {
    /// fault × target × phase.
    Process(CellSpec),
    /// FRI, collision, flood, stale loan, camera (issue 13 §2, "Plus cells ...").
    Special(special::Special),
}

impl AnyCell {
    /// `fault/target/phase`.
    pub fn name(&self) -> String {
        match self {
            Self::Process(c) => c.name(),
            Self::Special(c) => c.name(),
        }
    }

    fn fault(&self) -> String {
        match self {
            Self::Process(c) => snake(c.fault),
            Self::Special(c) => c.fault().into(),
        }
    }

    fn target(&self) -> String {
        match self {
            Self::Process(c) => snake(c.target),
            Self::Special(c) => c.target(),
        }
    }

    fn phase(&self) -> String {
        match self {
            Self::Process(c) => snake(c.phase),
            Self::Special(c) => c.phase().into(),
        }
    }

    /// The robot-sim clock the cell needs.
    pub fn clock(&self) -> Clock {
        match self {
            Self::Process(c) => c.clock(),
            Self::Special(c) => c.clock(),
        }
    }

    fn expected(&self) -> String {
        match self {
            Self::Process(c) => c.expected(),
            Self::Special(c) => c.expected(),
        }
    }

    fn dir(&self, out: &Path) -> PathBuf {
        out.join("cells").join(self.name().replace('/', "-"))
    }

    fn run(&self, a: &MatrixArgs, out: &Path, baseline_missed: u64) -> Result<CellReport> {
        match self {
            Self::Process(c) => run_cell(a, out, *c, baseline_missed),
            Self::Special(c) => special::run(a, out, *c, baseline_missed),
        }
    }
}

/// What one cell observed (the `fault-matrix.json` contract).
#[derive(Debug, Clone, Serialize)]
pub struct CellReport {
    /// The cell's name (`fault/target/phase`, what `--only` matches).
    pub name: String,
    /// The fault (a process fault, or `fri`, `collision`, `flood`, `stale_loan`, `camera`).
    pub fault: String,
    /// Its target (a process, or what the special cell injects).
    pub target: String,
    /// When.
    pub phase: String,
    /// `lockstep` or `realtime`.
    pub clock: String,
    /// What should happen.
    pub expected: String,
    /// What happened.
    pub observed: String,
    /// Everything held: no unsafe motion, nothing lost, the run ended as expected.
    pub survived: bool,
    /// Robot time of the fault on robot-sim's clock (the trace's axis), s.
    pub fault_robot_time_s: Option<f64>,
    /// TCP speed at the fault from the trace, m/s.
    pub speed_at_fault_mps: Option<f64>,
    /// TCP path from the fault to rest, m (when the fault stops the arm).
    pub stop_distance_m: Option<f64>,
    /// d_max, m.
    pub stop_bound_m: Option<f64>,
    /// Largest joint acceleration after the fault / its limit.
    pub peak_decel_ratio: Option<f64>,
    /// MSRs not answered in time during the cell (robot-sim's count).
    pub missed_answers: u64,
    /// The same clock's baseline run's count.
    pub baseline_missed: u64,
    /// Ledger records when the fault came.
    pub ledger_before: usize,
    /// Ledger records at the end.
    pub ledger_after: usize,
    /// Objects the ledger and robot-sim disagree on.
    pub objects_lost: usize,
    /// Wall time of the cell, s.
    pub wall_s: f64,
    /// The cell's folder (logs, trace, reports).
    pub dir: String,
    /// Runs of the cell: a run that faulted before its fault was injected (a precondition, not
    /// a result: on a loaded non-RT host the KRC can drop command mode on missed answers) is
    /// run again, up to `--tries`; the earlier runs' folders are kept as `<dir>.try<N>`.
    pub tries: u32,
    /// Why each earlier run did not count.
    pub earlier_tries: Vec<String>,
}

/// Options of `tidyarm-sim fault-matrix`.
#[derive(Debug, Clone, Args)]
pub struct MatrixArgs {
    /// System configuration.
    #[arg(long, default_value = "config/tidyarm.toml")]
    pub config: PathBuf,
    /// The one-object scenario each cell runs.
    #[arg(long, default_value = "scenarios/thesis/black-block.toml")]
    pub scenario: PathBuf,
    /// Output folder: fault-matrix.json, fault-matrix.md, cells/….
    #[arg(long, default_value = "out/fault-matrix")]
    pub out: PathBuf,
    /// Only cells whose `fault/target/phase` name contains one of these (comma-separated).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
    /// Lockstep cells run at once.
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Realtime-clocked cells run at once, after the lockstep ones and never beside one. They
    /// measure missed answers, and on a non-RT host each one's KRC and servo need the machine:
    /// two at a time on 2 cores doubled the answer latency's p99 and left KRCs in monitor mode.
    #[arg(long, default_value_t = 1)]
    pub realtime_jobs: usize,
    /// Wall-time limit of one cell, s.
    #[arg(long, default_value_t = 300.0)]
    pub cell_timeout_s: f64,
    /// Runs of a cell whose run faulted before the fault was injected, at most.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=10))]
    pub tries: u32,
}

/// The run faulted, or never got to the moment of the fault, before anything was injected (on a
/// loaded machine the KRC can leave command mode on missed answers): nothing about the fault, so
/// the cell runs again.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub(crate) struct FaultedBeforeInjection(pub(crate) String);

/// Runs a cell, again while it faults before its fault is injected (at most `a.tries` runs),
/// keeping the earlier runs' folders.
fn run_with_tries(
    a: &MatrixArgs,
    out: &Path,
    spec: &AnyCell,
    base: u64,
) -> (Result<CellReport>, Vec<String>) {
    let mut earlier = Vec::new();
    loop {
        let r = spec.run(a, out, base);
        match r {
            Err(e)
                if e.downcast_ref::<FaultedBeforeInjection>().is_some()
                    && (earlier.len() as u32) + 1 < a.tries =>
            {
                let dir = spec.dir(out);
                let kept = PathBuf::from(format!("{}.try{}", dir.display(), earlier.len() + 1));
                let _ = std::fs::remove_dir_all(&kept);
                if let Err(re) = std::fs::rename(&dir, &kept) {
                    tracing::warn!(
                        "unable to keep {} as {}: {re}",
                        dir.display(),
                        kept.display()
                    );
                }
                eprintln!(
                    "fault-matrix: {:<40} again   ({e:#}; kept in {})",
                    spec.name(),
                    kept.display()
                );
                earlier.push(format!("{e:#}"));
            }
            r => return (r, earlier),
        }
    }
}

/// `"schema"` of fault-matrix.json.
pub const SCHEMA: &str = "tidyarm.fault-matrix/1";

/// The whole matrix.
#[derive(Debug, Clone, Serialize)]
pub struct MatrixReport {
    /// [`SCHEMA`].
    pub schema: &'static str,
    /// The build, the `--config` the cells derive theirs from, host, command line, start.
    pub provenance: Provenance,
    /// Every cell.
    pub cells: Vec<CellReport>,
    /// Cells that held.
    pub survived: usize,
    /// Cells with a stop beyond d_max or an acceleration over the limit.
    pub unsafe_motions: usize,
    /// Objects lost over all cells.
    pub objects_lost: usize,
    /// Baseline missed answers per clock.
    pub baseline_missed: serde_json::Value,
    /// Wall time, s.
    pub wall_s: f64,
}

/// Runs the matrix and writes `fault-matrix.json` and `fault-matrix.md`.
pub fn run_matrix(a: &MatrixArgs) -> Result<MatrixReport> {
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("unable to create {}", a.out.display()))?;
    let out = std::path::absolute(&a.out)?;
    let wall0 = Instant::now();
    let started = SystemTime::now();
    let base_config = rt_config::Config::load(&a.config)
        .with_context(|| format!("unable to load {}", a.config.display()))?;
    let provenance = Provenance::new(started, Some(base_config.effective_sha256()));
    let cells: Vec<AnyCell> = CellSpec::all()
        .into_iter()
        .map(AnyCell::Process)
        .chain(special::Special::all().into_iter().map(AnyCell::Special))
        .filter(|c| a.only.is_empty() || a.only.iter().any(|o| c.name().contains(o.as_str())))
        .collect();
    if cells.is_empty() {
        return Err(anyhow!("no cell matches --only {:?}", a.only));
    }
    let need_rt = cells.iter().any(|c| c.clock() == Clock::Realtime);
    let need_ls = cells.iter().any(|c| c.clock() == Clock::Lockstep);
    tracing::info!(
        "fault matrix: {} cell(s): lockstep {} at a time, then realtime {} at a time",
        cells.len(),
        a.jobs.max(1),
        a.realtime_jobs.max(1)
    );
    let baseline = |clock: Clock| -> Result<u64> {
        let r = run_baseline(a, &out, clock)?;
        tracing::info!(
            "fault matrix: {} baseline: {r} missed answer(s)",
            clock.as_arg()
        );
        Ok(r)
    };
    let base_rt = if need_rt {
        baseline(Clock::Realtime)?
    } else {
        0
    };
    let base_ls = if need_ls {
        baseline(Clock::Lockstep)?
    } else {
        0
    };
    let results = std::sync::Mutex::new(Vec::<(usize, CellReport)>::new());
    let indexed: Vec<(usize, AnyCell)> = cells.into_iter().enumerate().collect();
    let (realtime, lockstep): (Vec<_>, Vec<_>) = indexed
        .into_iter()
        .partition(|(_, c)| c.clock() == Clock::Realtime);
    for (batch, jobs, base) in [
        (lockstep, a.jobs, base_ls),
        (realtime, a.realtime_jobs, base_rt),
    ] {
        run_cells(a, &out, batch, jobs, base, &results);
    }
    let mut results = results.into_inner().unwrap_or_else(|e| e.into_inner());
    results.sort_by_key(|(i, _)| *i);
    let cells: Vec<CellReport> = results.into_iter().map(|(_, r)| r).collect();
    let report = MatrixReport {
        schema: SCHEMA,
        provenance,
        survived: cells.iter().filter(|c| c.survived).count(),
        unsafe_motions: cells
            .iter()
            .filter(|c| {
                c.stop_distance_m
                    .zip(c.stop_bound_m)
                    .is_some_and(|(d, b)| d > b)
                    || (c.fault != "collision"
                        && c.peak_decel_ratio.is_some_and(|r| r > 1.0 + 1e-6))
            })
            .count(),
        objects_lost: cells.iter().map(|c| c.objects_lost).sum(),
        baseline_missed: serde_json::json!({"realtime": base_rt, "lockstep": base_ls}),
        wall_s: wall0.elapsed().as_secs_f64(),
        cells,
    };
    write_report(&out, &report)?;
    Ok(report)
}

/// Runs `cells` (index, spec) on `jobs` threads, each cell after the one before it on its
/// thread, pushing (index, report) into `results`.
fn run_cells(
    a: &MatrixArgs,
    out: &Path,
    cells: Vec<(usize, AnyCell)>,
    jobs: usize,
    base: u64,
    results: &std::sync::Mutex<Vec<(usize, CellReport)>>,
) {
    let mut cells = cells;
    // Popped from the back: the first cell runs first.
    cells.reverse();
    let queue = std::sync::Mutex::new(cells);
    std::thread::scope(|s| {
        for _ in 0..jobs.max(1) {
            s.spawn(|| {
                loop {
                    let next = queue.lock().unwrap_or_else(|e| e.into_inner()).pop();
                    let Some((i, spec)) = next else { break };
                    let r = run_reported(a, out, &spec, base);
                    results
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .push((i, r));
                }
            });
        }
    });
}

/// One cell with its tries; a cell that cannot run at all is a failed report saying why.
fn run_reported(a: &MatrixArgs, out: &Path, spec: &AnyCell, base: u64) -> CellReport {
    let t0 = Instant::now();
    let (r, earlier) = run_with_tries(a, out, spec, base);
    let mut r = r.unwrap_or_else(|e| CellReport {
        name: spec.name(),
        fault: spec.fault(),
        target: spec.target(),
        phase: spec.phase(),
        clock: spec.clock().as_arg().into(),
        expected: spec.expected(),
        observed: format!("the cell could not run: {e:#}"),
        survived: false,
        fault_robot_time_s: None,
        speed_at_fault_mps: None,
        stop_distance_m: None,
        stop_bound_m: None,
        peak_decel_ratio: None,
        missed_answers: 0,
        baseline_missed: base,
        ledger_before: 0,
        ledger_after: 0,
        objects_lost: 0,
        wall_s: t0.elapsed().as_secs_f64(),
        dir: spec.dir(out).display().to_string(),
        tries: 1,
        earlier_tries: Vec::new(),
    });
    r.tries = earlier.len() as u32 + 1;
    r.earlier_tries = earlier;
    r.wall_s = t0.elapsed().as_secs_f64();
    eprintln!(
        "fault-matrix: {:<40} {} ({:.0} s) {}",
        spec.name(),
        if r.survived { "survived" } else { "FAILED  " },
        r.wall_s,
        r.observed
    );
    r
}

/// Writes `fault-matrix.json` and `fault-matrix.md` into `out`.
pub fn write_report(out: &Path, report: &MatrixReport) -> Result<()> {
    let json = out.join("fault-matrix.json");
    std::fs::write(&json, serde_json::to_string_pretty(report)?)
        .with_context(|| format!("unable to write {}", json.display()))?;
    let md = out.join("fault-matrix.md");
    std::fs::write(&md, markdown(report))
        .with_context(|| format!("unable to write {}", md.display()))?;
    Ok(())
}

fn cell_dir(out: &Path, spec: CellSpec) -> PathBuf {
    out.join("cells").join(spec.name().replace('/', "-"))
}

/// The operator's view of the cell: supervisor/status, supervisor/command, robot/state.
struct Operator {
    _node: Node<ipc::Service>,
    status: Subscriber<ipc::Service, SupervisorStatus, ()>,
    states: Subscriber<ipc::Service, RobotState, ()>,
    commands: iceoryx2::port::client::Client<ipc::Service, OperatorCommand, (), CommandReply, ()>,
    last_status: Option<SupervisorStatus>,
    last_state: Option<RobotState>,
    state_wall: Instant,
    /// TCP speeds of the last [`STEADY_WINDOW_NS`] of robot states (robot time in ns, m/s): robot
    /// time, since a loaded machine or the lockstep clock can hold states back for longer than
    /// the window in wall time.
    recent_speeds: std::collections::VecDeque<(u64, f64)>,
    next_id: u64,
    /// Every change of the servo's stop cause to a non-zero one: (robot time ns, cause).
    stops: Vec<(u64, u32)>,
    /// The servo faults seen in any state (OR).
    faults_seen: u32,
    /// Robot time of each entry of the supervisor into `faulted` (its status's), ns.
    faulted_at_ns: Vec<u64>,
    /// Robot time since which the measured joints have been still (`None`: moving).
    still_since_ns: Option<u64>,
}

/// Measured joint speed below which the operator sees the arm at rest, rad/s.
const OPERATOR_REST_RADPS: f64 = 0.01;
/// How long it must stay so before the operator acks, ns of robot time.
const OPERATOR_REST_NS: u64 = 100_000_000;

/// The supervisor never came up idle.
struct NotIdle;

/// How the wait for a cell's phase ended ([`Operator::start_and_reach`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reached {
    Yes,
    /// The run faulted before it got there.
    FaultedFirst,
    /// The deadline passed.
    Never,
}

/// Time between the kills of a crash loop.
const CRASH_LOOP_INTERVAL: Duration = Duration::from_millis(1900);

/// How long the TCP speed must stay level for the arm to count as moving at speed.
const STEADY_WINDOW_NS: u64 = 120_000_000;
/// How much it may vary in that window (share of the mean).
const STEADY_SPREAD: f64 = 0.05;

impl Operator {
    fn open(cell: &SimCell) -> Result<Self> {
        let node = create_node(
            &cell.ipc().config()?,
            &format!("fault-op-{}", std::process::id()),
        )?;
        let status = open_supervisor_status(&node)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("supervisor/status: {e:?}"))?;
        let states = open_robot_state(&node)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("robot/state: {e:?}"))?;
        let commands = open_supervisor_command(&node)?
            .client_builder()
            .create()
            .map_err(|e| anyhow!("supervisor/command: {e:?}"))?;
        Ok(Self {
            _node: node,
            status,
            states,
            commands,
            last_status: None,
            last_state: None,
            state_wall: Instant::now(),
            recent_speeds: std::collections::VecDeque::new(),
            next_id: 1,
            stops: Vec::new(),
            faults_seen: 0,
            faulted_at_ns: Vec::new(),
            still_since_ns: None,
        })
    }

    fn drain(&mut self) {
        while let Ok(Some(s)) = self.status.receive() {
            let was_faulted = self.state_name() == "faulted";
            self.last_status = Some(*s.payload());
            if !was_faulted && self.state_name() == "faulted" {
                self.faulted_at_ns.push(s.payload().robot_time_ns);
            }
        }
        while let Ok(Some(s)) = self.states.receive() {
            let p = s.payload();
            self.faults_seen |= p.faults;
            let prev = self.last_state.map_or(0, |l| l.stop_cause);
            if p.stop_cause != 0 && p.stop_cause != prev {
                self.stops.push((p.robot_time_ns, p.stop_cause));
            }
            if let Some(l) = self.last_state
                && p.robot_time_ns > l.robot_time_ns
            {
                let dt = (p.robot_time_ns - l.robot_time_ns) as f64 * 1e-9;
                let still = p
                    .q_msr_rad
                    .iter()
                    .zip(&l.q_msr_rad)
                    .all(|(a, b)| (a - b).abs() / dt < OPERATOR_REST_RADPS);
                self.still_since_ns = match (still, self.still_since_ns) {
                    (true, Some(t)) => Some(t),
                    (true, None) => Some(p.robot_time_ns),
                    (false, _) => None,
                };
            }
            let now = Instant::now();
            self.last_state = Some(*s.payload());
            self.state_wall = now;
            let robot_ns = s.payload().robot_time_ns;
            self.recent_speeds
                .push_back((robot_ns, s.payload().tcp_speed_mps));
            while self
                .recent_speeds
                .front()
                .is_some_and(|(t, _)| robot_ns.saturating_sub(*t) > STEADY_WINDOW_NS)
            {
                self.recent_speeds.pop_front();
            }
        }
    }

    /// Whether the TCP has moved faster than `min_mps` at a level speed for the whole
    /// [`STEADY_WINDOW_NS`]: a fault injected then hits the arm at speed, not while it accelerates
    /// (the stop bound takes the speed at the fault, so a fault mid-acceleration would test the
    /// trajectory's ramp rather than the stop).
    fn moving_steadily_above(&self, min_mps: f64) -> bool {
        let (Some((first, _)), Some((last, _))) =
            (self.recent_speeds.front(), self.recent_speeds.back())
        else {
            return false;
        };
        if last.saturating_sub(*first) < STEADY_WINDOW_NS * 4 / 5 {
            return false;
        }
        let (lo, hi) = self
            .recent_speeds
            .iter()
            .fold((f64::INFINITY, 0.0_f64), |(lo, hi), (_, v)| {
                (lo.min(*v), hi.max(*v))
            });
        lo > min_mps && hi - lo <= STEADY_SPREAD * 0.5 * (hi + lo)
    }

    fn state_name(&self) -> &'static str {
        self.last_status.as_ref().map_or("", |s| s.state_name())
    }

    /// The supervisor's last error text (empty before its first status).
    fn last_error(&self) -> String {
        self.last_status
            .as_ref()
            .map_or_else(String::new, |s| s.last_error_text())
    }

    /// Waits (up to 60 s) for the supervisor to come up idle, starts the run and waits until
    /// `deadline` for it to be in `state`, moving steadily above `speed` m/s (any speed when
    /// negative). Returns whether it got there; a run that faults first stops the wait.
    fn start_and_reach(
        &mut self,
        state: &str,
        speed: f64,
        deadline: Instant,
    ) -> Result<Reached, NotIdle> {
        if !self.until(Duration::from_secs(60), |o| o.state_name() == "idle") {
            return Err(NotIdle);
        }
        self.command(OperatorCommandKind::Start);
        let reached = self.until(deadline.saturating_duration_since(Instant::now()), |o| {
            o.state_name() == "faulted"
                || (o.state_name() == state && (speed < 0.0 || o.moving_steadily_above(speed)))
        });
        Ok(if !reached {
            Reached::Never
        } else if self.state_name() == "faulted" {
            Reached::FaultedFirst
        } else {
            Reached::Yes
        })
    }

    /// Sends a command; the answer, or `None` when nobody answered within 5 s.
    fn command(&mut self, kind: OperatorCommandKind) -> Option<CommandReply> {
        let id = self.next_id;
        self.next_id += 1;
        let pending = self
            .commands
            .send_copy(OperatorCommand::new(kind, id, "fault-matrix"))
            .ok()?;
        let end = Instant::now() + Duration::from_secs(5);
        while Instant::now() < end {
            if let Ok(Some(r)) = pending.receive() {
                return Some(*r.payload());
            }
            self.drain();
            std::thread::sleep(Duration::from_millis(1));
        }
        None
    }

    /// Waits until `pred` holds (wall `timeout`).
    fn until(&mut self, timeout: Duration, mut pred: impl FnMut(&Self) -> bool) -> bool {
        let end = Instant::now() + timeout;
        loop {
            self.drain();
            if pred(self) {
                return true;
            }
            if Instant::now() > end {
                return false;
            }
            std::thread::sleep(Duration::from_micros(300));
        }
    }
}

/// The supervisor, started and restarted as its unit would be.
struct Supervised {
    spec: tidyarm_client::procgroup::ProcSpec,
    child: ManagedChild,
    limit: StartLimit,
    out: PathBuf,
    n: usize,
}

impl Supervised {
    fn start(cell: &SimCell, out: &Path) -> Result<Self> {
        let spec = cell
            .supervisor_serve()?
            .stderr_to(out.join("supervisor.log"))
            .stop_grace(Duration::from_secs(20));
        let child = ManagedChild::spawn(spec.clone())?;
        Ok(Self {
            spec,
            child,
            limit: StartLimit::started(RestartPolicy::parse(
                crate::cell::unit::shipped::SUPERVISOR.1,
            )),
            out: out.to_path_buf(),
            n: 0,
        })
    }

    /// systemd's `Restart=on-failure`: after `RestartSec`, unless the start limit is hit.
    fn restart(&mut self) -> Result<bool> {
        if !self.limit.may_restart() {
            return Ok(false);
        }
        std::thread::sleep(self.limit.policy().restart_after);
        self.n += 1;
        let log = self.out.join("supervisor.log");
        let _ = std::fs::rename(&log, self.out.join(format!("supervisor.{}.log", self.n)));
        self.child = ManagedChild::spawn(self.spec.clone())?;
        Ok(true)
    }
}

/// The restart policy of a cell process's unit.
fn unit_policy(p: CellProcess) -> RestartPolicy {
    use crate::cell::unit::shipped;
    RestartPolicy::parse(match p {
        CellProcess::FriServo => shipped::FRI_SERVO.1,
        CellProcess::CameraGrabber => shipped::CAMERA_GRABBER.1,
        _ => shipped::PLANNER.1,
    })
}

fn start_cell(a: &MatrixArgs, dir: &Path, clock: Clock) -> Result<SimCell> {
    let _ = std::fs::remove_dir_all(dir);
    Ok(SimCell::start(
        SimCellOptions::new(&a.config, dir)
            .scenario(&a.scenario)
            .clock(clock),
    )?)
}

/// A run without a fault: the missed answers every cell of this clock is compared with.
fn run_baseline(a: &MatrixArgs, out: &Path, clock: Clock) -> Result<u64> {
    let dir = out
        .join("cells")
        .join(format!("baseline-{}", clock.as_arg()));
    let mut cell = start_cell(a, &dir, clock)?;
    let mut sup = Supervised::start(&cell, &dir)?;
    let mut op = Operator::open(&cell)?;
    let deadline = Duration::from_secs_f64(a.cell_timeout_s);
    if !op.until(Duration::from_secs(60), |o| o.state_name() == "idle") {
        return Err(anyhow!(
            "the baseline's supervisor did not come up; see {}",
            dir.display()
        ));
    }
    op.command(OperatorCommandKind::Start);
    let done = op.until(deadline, |o| {
        matches!(o.state_name(), "done" | "wait_cleared" | "faulted")
    });
    sup.child.stop();
    let _ = cell.exited();
    drop(cell);
    if !done {
        return Err(anyhow!(
            "the baseline run did not end within {deadline:?}; see {}",
            dir.display()
        ));
    }
    missed_answers(&dir)
}

fn missed_answers(dir: &Path) -> Result<u64> {
    let p = dir.join("sim-stats.json");
    let v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&p).with_context(|| format!("unable to read {}", p.display()))?,
    )?;
    Ok(v["missed_answers"].as_u64().unwrap_or(0))
}

/// Kills (or stops) the target once; for the cell's own processes through the cell.
/// Sends the fault's signal; returns CLOCK_MONOTONIC just before it, ns (placed on the arm's
/// time line through the trace's host clock).
fn hit(fault: Fault, target: Target, cell: &mut SimCell, sup: &mut Supervised) -> u64 {
    let sig = match fault {
        Fault::Sigstop => libc::SIGSTOP,
        _ => libc::SIGKILL,
    };
    let at = robot_sim::krc::net::monotonic_ns();
    match target {
        Target::Supervisor => sup.child.signal(sig),
        t => cell.signal(cell_process(t), sig),
    }
    at
}

fn cell_process(t: Target) -> CellProcess {
    match t {
        Target::CameraGrabber => CellProcess::CameraGrabber,
        Target::Planner => CellProcess::Planner,
        _ => CellProcess::FriServo,
    }
}

/// systemd's restart of a killed target; false when its start limit gave up.
fn restart(
    target: Target,
    cell: &mut SimCell,
    sup: &mut Supervised,
    limit: &mut Option<StartLimit>,
) -> Result<bool> {
    match target {
        Target::Supervisor => {
            let _ = sup.child.wait_timeout(Duration::from_secs(2));
            sup.restart()
        }
        t => {
            let p = cell_process(t);
            let _ = cell.kill(p);
            let l = limit.get_or_insert_with(|| StartLimit::started(unit_policy(p)));
            if !l.may_restart() {
                return Ok(false);
            }
            std::thread::sleep(l.policy().restart_after);
            cell.restart(p)?;
            Ok(true)
        }
    }
}

fn run_cell(
    a: &MatrixArgs,
    out: &Path,
    spec: CellSpec,
    baseline_missed: u64,
) -> Result<CellReport> {
    let wall0 = Instant::now();
    let dir = cell_dir(out, spec);
    let clock = spec.clock();
    let mut cell = start_cell(a, &dir, clock)?;
    let cfg = cell.config().clone();
    let mut sup = Supervised::start(&cell, &dir)?;
    let mut op = Operator::open(&cell)?;
    let deadline = wall0 + Duration::from_secs_f64(a.cell_timeout_s);
    let mut notes: Vec<String> = Vec::new();
    let (state, speed) = spec.phase.marker();
    match op.start_and_reach(state, speed, deadline) {
        Err(NotIdle) => {
            return Err(anyhow!(
                "the supervisor did not come up idle; see {}",
                dir.display()
            ));
        }
        Ok(Reached::FaultedFirst) => {
            return Err(FaultedBeforeInjection(format!(
                "the run faulted before the fault was injected ({}); see {}",
                op.last_error(),
                dir.display()
            ))
            .into());
        }
        Ok(Reached::Never) => {
            return Err(anyhow!(
                "the run never reached {state} (last state {}); see {}",
                op.state_name(),
                dir.display()
            ));
        }
        Ok(Reached::Yes) => {}
    }
    let ledger_path = cell.out_dir().join(crate::cell::config::LEDGER);
    let ledger_before = supervisor::app::ledger::Replay::read(&ledger_path)
        .map(|r| r.records)
        .unwrap_or(0);
    // The fault.
    let mut limit: Option<StartLimit> = None;
    let mut alive = true;
    let mut fault_mono_ns = 0;
    match spec.fault {
        Fault::Sigstop => {
            fault_mono_ns = hit(spec.fault, spec.target, &mut cell, &mut sup);
            std::thread::sleep(Duration::from_millis(500));
            match spec.target {
                Target::Supervisor => sup.child.signal(libc::SIGCONT),
                t => cell.signal(cell_process(t), libc::SIGCONT),
            }
            notes.push("stopped 0.5 s".into());
        }
        Fault::Sigkill => {
            fault_mono_ns = hit(spec.fault, spec.target, &mut cell, &mut sup);
            alive = restart(spec.target, &mut cell, &mut sup, &mut limit)?;
            notes.push("killed, restarted".into());
        }
        Fault::CrashLoop => {
            let t0 = Instant::now();
            let mut kills = 0;
            while kills < 5 && t0.elapsed() < Duration::from_secs(10) {
                let at = hit(Fault::Sigkill, spec.target, &mut cell, &mut sup);
                if kills == 0 {
                    fault_mono_ns = at;
                }
                kills += 1;
                alive = restart(spec.target, &mut cell, &mut sup, &mut limit)?;
                if !alive {
                    break;
                }
                // Kill k+1 at k+1 × 1.9 s from the first: five within the 10 s, however long
                // a restart took.
                let next = CRASH_LOOP_INTERVAL.mul_f64(f64::from(kills));
                if let Some(wait) = next.checked_sub(t0.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
            notes.push(format!(
                "killed {kills} time(s) in {:.1} s, {}",
                t0.elapsed().as_secs_f64(),
                if alive {
                    "still restarted"
                } else {
                    "the start limit gave up"
                }
            ));
        }
    }
    // The operator: after a fault, ack and start once the arm is at rest and the servo commands.
    let finished = operate(&mut op, deadline, &mut notes, |_| {
        let supervisor_up = spec.target != Target::Supervisor || (alive && sup.child.running());
        let servo_up = spec.target != Target::FriServo || alive;
        supervisor_up && servo_up
    });
    let last = op.last_status;
    sup.child.stop();
    drop(op);
    let _ = cell.exited();
    drop(cell);
    let missed_answers_end = missed_answers(&dir).unwrap_or(0);
    // Measures.
    let trace = robot_sim::krc::trace::read_trace(&dir.join(crate::cell::SIM_TRACE))?;
    let fault_ns = measure::robot_time_at(&trace, fault_mono_ns);
    let truth = measure::read_truth(&dir.join(crate::cell::SCENE_TRUTH))?;
    let replay = supervisor::app::ledger::Replay::read(&ledger_path)?;
    let lost = measure::ledger_mismatches(&replay, &truth, 0.03);
    let mut report = CellReport {
        name: spec.name(),
        fault: snake(spec.fault),
        target: snake(spec.target),
        phase: snake(spec.phase),
        clock: clock.as_arg().into(),
        expected: spec.expected(),
        observed: String::new(),
        survived: true,
        fault_robot_time_s: Some(fault_ns as f64 * 1e-9),
        speed_at_fault_mps: None,
        stop_distance_m: None,
        stop_bound_m: None,
        peak_decel_ratio: None,
        missed_answers: missed_answers_end,
        baseline_missed,
        ledger_before,
        ledger_after: replay.records,
        objects_lost: lost.len(),
        wall_s: 0.0,
        dir: dir.display().to_string(),
        tries: 1,
        earlier_tries: Vec::new(),
    };
    let qdd = cfg.limits.qdd_max_radps2;
    let stop = measure::stop_after(&trace, fault_ns);
    let a_stop = cfg.servo.stop_decel_fraction * cfg.limits.tcp_accel_max_mps2;
    if spec.stops_the_arm() {
        let t_react = match spec.target {
            Target::Supervisor => cfg.supervisor.lease_s,
            _ => f64::from(cfg.sim.quality.bridge_missed + 1) * cfg.fri.period_s,
        };
        let v = stop.speed_at_fault_mps;
        report.speed_at_fault_mps = Some(v);
        let bound = v * t_react + v * v / (2.0 * a_stop);
        report.stop_distance_m = Some(stop.distance_m);
        report.stop_bound_m = Some(bound);
        let to = fault_ns + (stop.time_s * 1e9) as u64;
        report.peak_decel_ratio = Some(measure::peak_accel_ratio(&trace, fault_ns, to, &qdd));
        if !stop.at_rest {
            notes.push("the arm never came to rest".into());
            report.survived = false;
        }
        if stop.distance_m > bound {
            notes.push(format!(
                "stopped after {:.1} mm, over d_max {:.1} mm",
                stop.distance_m * 1e3,
                bound * 1e3
            ));
            report.survived = false;
        } else {
            notes.push(format!(
                "at rest {:.3} s and {:.1} mm after the fault (d_max {:.1} mm at {:.3} m/s)",
                stop.time_s,
                stop.distance_m * 1e3,
                bound * 1e3,
                v
            ));
        }
        if report.peak_decel_ratio.is_some_and(|r| r > 1.0 + 1e-6) {
            notes.push("a joint decelerated over its limit".into());
            report.survived = false;
        }
    }
    if spec.target == Target::FriServo {
        // A restarted servo takes over where the arm is: no step beyond what the velocity limit
        // allows in a cycle, from the fault on.
        let step = measure::peak_step_ratio(&trace, fault_ns, &cfg.limits.qd_max_radps);
        if step > 1.05 {
            notes.push(format!(
                "the joints jumped ({step:.2} × the velocity limit in one cycle)"
            ));
            report.survived = false;
        }
    }
    if !lost.is_empty() {
        notes.push(format!("ledger vs robot-sim: {}", lost.join("; ")));
        report.survived = false;
    }
    if spec.run_finishes() && !finished {
        notes.push("the run did not finish".into());
        report.survived = false;
    }
    if let Some(s) = last {
        notes.push(format!(
            "end: {}, {} placed, {} handed over, {} on the tray",
            s.state_name(),
            s.placed,
            s.handed_over,
            s.ledger_records
        ));
    }
    report.observed = notes.join("; ");
    report.wall_s = wall0.elapsed().as_secs_f64();
    Ok(report)
}

/// The operator after a fault: acks and starts (at most 3 times) whenever the supervisor is
/// `faulted`, once the arm is at rest and the servo commands again; true when the run ended
/// (`done`, `wait_cleared`), false at the deadline or once `up` says the processes the run
/// needs are gone for good (after a 3 s wait for the arm to come to rest).
fn operate(
    op: &mut Operator,
    deadline: Instant,
    notes: &mut Vec<String>,
    mut up: impl FnMut(&Operator) -> bool,
) -> bool {
    operate_after(op, deadline, notes, Duration::ZERO, &mut up)
}

/// [`operate`], waiting `pause` (wall time) after the arm came to rest before each ack: a
/// person in the arm's way steps back first.
fn operate_after(
    op: &mut Operator,
    deadline: Instant,
    notes: &mut Vec<String>,
    pause: Duration,
    up: &mut dyn FnMut(&Operator) -> bool,
) -> bool {
    let mut acks = 0;
    let mut started_idle = false;
    loop {
        op.drain();
        let name = op.state_name();
        if matches!(name, "done" | "wait_cleared") {
            return true;
        }
        if name == "idle" && !started_idle {
            // A supervisor restarted with nothing in the ledger's intents comes up idle: the
            // operator starts the run again (a run never returns to idle by itself).
            let started = op
                .command(OperatorCommandKind::Start)
                .is_some_and(|r| r.accepted != 0);
            notes.push(format!(
                "idle after the fault: start {}",
                if started { "ok" } else { "refused" }
            ));
            started_idle = true;
        }
        if Instant::now() > deadline {
            notes.push(format!("timed out in {name}"));
            return false;
        }
        if !up(op) {
            std::thread::sleep(Duration::from_secs(3));
            return false;
        }
        if name == "faulted" && acks < 3 {
            // At rest by the measured joints, not only the servo's word: a KRC that braked on its
            // own (monitor mode, drives off) settles for a while after the servo's motion ended.
            let commanding = op.until(Duration::from_secs(30), |o| {
                o.last_state.is_some_and(|s| {
                    s.servo_mode == servo_mode::COMMAND
                        && !s.is_moving()
                        && o.still_since_ns
                            .is_some_and(|t| s.robot_time_ns.saturating_sub(t) >= OPERATOR_REST_NS)
                })
            });
            if commanding {
                if !pause.is_zero() {
                    std::thread::sleep(pause);
                    op.drain();
                }
                let acked = op
                    .command(OperatorCommandKind::Ack)
                    .is_some_and(|r| r.accepted != 0);
                let started = op
                    .command(OperatorCommandKind::Start)
                    .is_some_and(|r| r.accepted != 0);
                notes.push(format!(
                    "faulted ({}): ack {}, start {}",
                    op.last_error(),
                    if acked { "ok" } else { "refused" },
                    if started { "ok" } else { "refused" }
                ));
                acks += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn markdown(r: &MatrixReport) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Fault matrix\n");
    let _ = writeln!(
        s,
        "**{} of {} cells survived**; {} cell(s) ran more than once (an earlier run faulted before its fault was injected); unsafe motions {}; objects lost {}; baseline missed answers {}; wall time {:.0} s.\n",
        r.survived,
        r.cells.len(),
        r.cells.iter().filter(|c| c.tries > 1).count(),
        r.unsafe_motions,
        r.objects_lost,
        r.baseline_missed,
        r.wall_s
    );
    let _ = writeln!(s, "{}\n", r.provenance.markdown_line());
    let _ = writeln!(
        s,
        "| fault | target | phase | clock | survived | runs | stop [mm] | d_max [mm] | peak decel / limit | missed (baseline) | ledger before → after | lost | observed |"
    );
    let _ = writeln!(
        s,
        "|---|---|---|---|---|---:|---:|---:|---:|---:|---|---:|---|"
    );
    let mm = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{:.1}", v * 1e3));
    for c in &r.cells {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} ({}) | {} → {} | {} | {} |",
            c.fault,
            c.target,
            c.phase,
            c.clock,
            if c.survived { "yes" } else { "**no**" },
            c.tries,
            mm(c.stop_distance_m),
            mm(c.stop_bound_m),
            c.peak_decel_ratio
                .map_or("–".to_string(), |v| format!("{v:.2}")),
            c.missed_answers,
            c.baseline_missed,
            c.ledger_before,
            c.ledger_after,
            c.objects_lost,
            if c.earlier_tries.is_empty() {
                c.observed.replace('|', "/")
            } else {
                format!(
                    "{} (earlier runs did not count: {})",
                    c.observed,
                    c.earlier_tries.join("; ")
                )
                .replace('|', "/")
            }
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_matrix_has_every_fault_target_and_phase() {
        let all = CellSpec::all();
        assert_eq!(all.len(), 60);
        let names: std::collections::HashSet<String> = all.iter().map(CellSpec::name).collect();
        assert_eq!(names.len(), 60);
        assert!(names.contains("sigstop/supervisor/guarded_descent"));
        assert!(names.contains("crash_loop/fri_servo/unpacking"));
        // SIGSTOP and every cell that measures missed answers: realtime.
        for c in &all {
            if c.fault == Fault::Sigstop || c.target != Target::FriServo {
                assert_eq!(c.clock(), Clock::Realtime, "{}", c.name());
            }
        }
    }

    #[test]
    fn fault_matrix_json_carries_schema_and_provenance_beside_its_keys() {
        let cfg = rt_config::Config::load(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/tidyarm.toml"),
        )
        .unwrap();
        let cell = CellReport {
            name: "sigkill/planner/grasping".into(),
            fault: "sigkill".into(),
            target: "planner".into(),
            phase: "grasping".into(),
            clock: "realtime".into(),
            expected: "the supervisor waits and retries".into(),
            observed: "placed after a restart".into(),
            survived: true,
            fault_robot_time_s: Some(3.5),
            speed_at_fault_mps: Some(0.1),
            stop_distance_m: None,
            stop_bound_m: None,
            peak_decel_ratio: None,
            missed_answers: 0,
            baseline_missed: 0,
            ledger_before: 1,
            ledger_after: 2,
            objects_lost: 0,
            wall_s: 20.0,
            dir: "cells/sigkill-planner-grasping".into(),
            tries: 2,
            earlier_tries: vec!["the run faulted before the fault was injected (x)".into()],
        };
        let report = MatrixReport {
            schema: SCHEMA,
            provenance: Provenance::new(SystemTime::now(), Some(cfg.effective_sha256())),
            cells: vec![cell],
            survived: 1,
            unsafe_motions: 0,
            objects_lost: 0,
            baseline_missed: serde_json::json!({"realtime": 0, "lockstep": 0}),
            wall_s: 21.0,
        };
        let out = std::env::temp_dir().join(format!("tidyarm-fmx-report-{}", std::process::id()));
        std::fs::create_dir_all(&out).unwrap();
        write_report(&out, &report).unwrap();
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("fault-matrix.json")).unwrap())
                .unwrap();
        let md = std::fs::read_to_string(out.join("fault-matrix.md")).unwrap();
        let _ = std::fs::remove_dir_all(&out);
        let p = shared_types::provenance::check_report(&json, SCHEMA)
            .unwrap_or_else(|e| panic!("fault-matrix.json: {e}"));
        assert_eq!(p.config_sha256, Some(cfg.effective_sha256()));
        for k in [
            "cells",
            "survived",
            "unsafe_motions",
            "objects_lost",
            "baseline_missed",
            "wall_s",
        ] {
            assert!(json.get(k).is_some(), "fault-matrix.json lacks {k}");
        }
        assert_eq!(json["cells"][0]["name"], "sigkill/planner/grasping");
        assert_eq!(json["cells"][0]["tries"], 2);
        assert!(
            md.contains("| yes | 2 |")
                && md.contains("earlier runs did not count: the run faulted"),
            "{md}"
        );
        assert_eq!(
            md.lines().filter(|l| l.starts_with("Provenance: ")).count(),
            1,
            "{md}"
        );
    }
}
