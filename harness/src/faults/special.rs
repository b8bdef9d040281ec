//! The fault matrix's special cells (issue 13 §2, "Plus cells ..."): FRI faults mid-motion, the
//! collision cells, a rogue client flooding `robot/motion`, a SIGKILL while a process publishes
//! (stale iceoryx2 resources), and a camera that disappears.
//!
//! * `fri/<kind>/free_transfer` — robot-sim's `[sim.faults]` set with `at_signal = true`, armed
//!   by SIGUSR1 once the arm moves steadily on the retreat from the tray; the fault acts on the
//!   next KRC cycles. A bridged fault (one MSR dropped, delayed by a period, duplicated,
//!   reordered or corrupted; a foreign source port) must leave the motion and the run alone; a
//!   fault that takes command mode away or poisons the MSR (5 MSRs dropped, NaN force, monitor
//!   mode, drives off, a sequence reset) must stop the arm within d_max, T = the KRC's bridge of
//!   missed answers, with the expected stop cause, and after `ack` and `start` the run finishes.
//! * `collision/obstacle/free_transfer`, `collision/hand/handover` — robot-sim's intruders
//!   (`--obstacle-on-transfer`, `--hand-at-handover`, with `[sim.contacts] at_signal`: armed
//!   by SIGUSR1 on the retreat and on the way to the handover): a contact stop — the servo's
//!   `COLLISION`, or the guard the supervisor arms on a motion that may touch, which trips
//!   lower — robot-sim's peak contact force below `collision_force_n` + 20 %, the stop from
//!   the trip within d_max (T one cycle). The operator acks once the intruder is gone
//!   (`hold_s`).
//! * `flood/rogue_client/free_transfer` — a rogue publisher sends 1000 keep-alives on
//!   `robot/motion`, then a `Stop` on `robot/stop`: the servo's state shows the stop within 4
//!   cycles of robot time, the arm stops within d_max (T = 4 cycles).
//! * `stale_loan/<process>/<phase>` — SIGKILL while the process publishes at rate (whether a
//!   sample was on loan at that instant cannot be seen from outside; at these rates it mostly
//!   is), restart: the new one becomes ready, logs no failure to open a service, the run finishes.
//! * `camera/gone/free_transfer` — the grabber SIGKILLed for good after the object is placed:
//!   the supervisor ends picking with `CAMERA_TIMEOUT`, unpacks the tray, nothing is lost.

use anyhow::{Result, anyhow};
use shared_types::state::stop_cause;
use std::path::Path;
use std::time::{Duration, Instant};

use super::{
    CellReport, FaultedBeforeInjection, MatrixArgs, NotIdle, Operator, Reached, Supervised, Target,
    measure, missed_answers,
};
use crate::cell::{CellProcess, Clock, SimCell, SimCellOptions};

/// How long after the fault a stop counts as its consequence, ns of robot time.
const STOP_WINDOW_NS: u64 = 1_000_000_000;
/// How much later than that a supervisor fault still counts as the fault's (the supervisor
/// sees a stop in its next status and move poll), ns of robot time.
const SUPERVISOR_REACTION_NS: u64 = 1_000_000_000;

/// An FRI fault of robot-sim's simulated KRC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FriFault {
    /// One MSR not sent.
    Drop1,
    /// Five MSRs in a row not sent.
    Drop5,
    /// One MSR sent 2 ms late.
    Delay2ms,
    /// One MSR sent twice.
    Duplicate,
    /// One MSR sent after the next.
    Reorder,
    /// One MSR truncated.
    CorruptSize,
    /// One MSR with a flipped `datagramId`.
    CorruptId,
    /// `estExtTcpFT` NaN for 20 cycles.
    Nan,
    /// Every MSR also from another source port for 400 cycles.
    ForeignPort,
    /// The KRC leaves command mode.
    MonitorMode,
    /// Drives off for 250 cycles.
    DrivesOff,
    /// A fresh session: the counter jumps back by 500.
    SequenceReset,
}

impl FriFault {
    const ALL: [FriFault; 12] = [
        Self::Drop1,
        Self::Drop5,
        Self::Delay2ms,
        Self::Duplicate,
        Self::Reorder,
        Self::CorruptSize,
        Self::CorruptId,
        Self::Nan,
        Self::ForeignPort,
        Self::MonitorMode,
        Self::DrivesOff,
        Self::SequenceReset,
    ];

    fn name(self) -> &'static str {
        match self {
            Self::Drop1 => "drop1",
            Self::Drop5 => "drop5",
            Self::Delay2ms => "delay2ms",
            Self::Duplicate => "duplicate",
            Self::Reorder => "reorder",
            Self::CorruptSize => "corrupt_size",
            Self::CorruptId => "corrupt_id",
            Self::Nan => "nan",
            Self::ForeignPort => "foreign_port",
            Self::MonitorMode => "monitor_mode",
            Self::DrivesOff => "drives_off",
            Self::SequenceReset => "sequence_reset",
        }
    }

    /// The stop cause the fault must end the motion with; `None`: bridged, no stop.
    fn stop(self) -> Option<&'static [u32]> {
        match self {
            // five missed answers: the KRC falls back to monitor mode (or the servo, missing
            // MSRs, sees the quality fall first)
            Self::Drop5 => Some(&[
                stop_cause::MONITOR_MODE,
                stop_cause::QUALITY_BAD,
                stop_cause::QUALITY_UNACCEPTABLE,
            ]),
            Self::Nan => Some(&[stop_cause::BAD_MSR]),
            Self::MonitorMode => Some(&[stop_cause::MONITOR_MODE]),
            Self::DrivesOff => Some(&[stop_cause::DRIVES_OFF]),
            Self::SequenceReset => Some(&[stop_cause::SEQUENCE_RESET]),
            _ => None,
        }
    }

    /// The `cell.toml` values that schedule it (armed by SIGUSR1).
    fn edits(self) -> Vec<(String, toml::Value)> {
        let knob = |name: &str, cycles: &[i64]| {
            (
                format!("sim.faults.{name}.at_cycles"),
                toml::Value::Array(cycles.iter().map(|c| toml::Value::Integer(*c)).collect()),
            )
        };
        let event = |fault: &str, cycles: i64, extra: &[(&str, toml::Value)]| {
            let mut t = toml::map::Map::new();
            t.insert("fault".into(), toml::Value::String(fault.into()));
            t.insert("trigger".into(), toml::Value::String("cycle".into()));
            t.insert("at".into(), toml::Value::Integer(1));
            t.insert("cycles".into(), toml::Value::Integer(cycles));
            for (k, v) in extra {
                t.insert((*k).into(), v.clone());
            }
            (
                "sim.faults.events".to_string(),
                toml::Value::Array(vec![toml::Value::Table(t)]),
            )
        };
        let mode = |m: &str| {
            (
                "sim.faults.corrupt_mode".to_string(),
                toml::Value::String(m.into()),
            )
        };
        let mut v = vec![(
            "sim.faults.at_signal".to_string(),
            toml::Value::Boolean(true),
        )];
        match self {
            Self::Drop1 => v.push(knob("drop", &[1])),
            Self::Drop5 => v.push(knob("drop", &[1, 2, 3, 4, 5])),
            Self::Delay2ms => {
                v.push(knob("delay", &[1]));
                v.push(("sim.faults.delay_s".into(), toml::Value::Float(0.002)));
            }
            Self::Duplicate => v.push(knob("duplicate", &[1])),
            Self::Reorder => v.push(knob("reorder", &[1])),
            Self::CorruptSize => {
                v.push(knob("corrupt", &[1]));
                v.push(mode("size"));
            }
            Self::CorruptId => {
                v.push(knob("corrupt", &[1]));
                v.push(mode("id"));
            }
            Self::Nan => v.push(event(
                "nan",
                20,
                &[("field", toml::Value::String("est_ext_tcp_ft".into()))],
            )),
            Self::ForeignPort => v.push(event("foreign_port", 400, &[])),
            Self::MonitorMode => v.push(event("monitor_mode", 1, &[])),
            Self::DrivesOff => v.push(event("drives_off", 250, &[])),
            Self::SequenceReset => v.push(event(
                "sequence_reset",
                1,
                &[("seq_back", toml::Value::Integer(500))],
            )),
        }
        v
    }

    /// What robot-sim's statistics must show for the fault to have been injected.
    fn injected(self, sim: &serde_json::Value) -> bool {
        let fault = |k: &str| sim["faults"][k].as_u64().unwrap_or(0) > 0;
        let event = |e: &str| {
            sim["events"]
                .as_array()
                .is_some_and(|a| a.iter().any(|x| x["event"] == e))
        };
        match self {
            Self::Drop1 | Self::Drop5 => fault("drop"),
            Self::Delay2ms => fault("delay"),
            Self::Duplicate => fault("duplicate"),
            Self::Reorder => fault("reorder"),
            Self::CorruptSize | Self::CorruptId => fault("corrupt"),
            Self::Nan => event("nan_field"),
            Self::ForeignPort => sim["impostor_sent"].as_u64().unwrap_or(0) > 0,
            Self::MonitorMode => event("cmd_to_mon"),
            Self::DrivesOff => event("drives_off"),
            Self::SequenceReset => event("sequence_reset"),
        }
    }
}

/// A special cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Special {
    /// An FRI fault at a steady free transfer.
    Fri(FriFault),
    /// An obstacle on the first fast transfer.
    Obstacle,
    /// A person's hand in the handover approach.
    Hand,
    /// 1000 rogue commands on `robot/motion`, then a `Stop` on `robot/stop`.
    Flood,
    /// SIGKILL while the process publishes, then restart.
    StaleLoan(Target),
    /// The grabber gone for good.
    CameraGone,
}

impl Special {
    /// Every special cell.
    pub fn all() -> Vec<Special> {
        let mut v: Vec<Special> = FriFault::ALL.into_iter().map(Special::Fri).collect();
        v.extend([Self::Obstacle, Self::Hand, Self::Flood]);
        v.extend(
            [
                Target::FriServo,
                Target::Supervisor,
                Target::Planner,
                Target::CameraGrabber,
            ]
            .map(Special::StaleLoan),
        );
        v.push(Self::CameraGone);
        v
    }

    /// `fri`, `collision`, `flood`, `stale_loan`, `camera`.
    pub fn fault(&self) -> &'static str {
        match self {
            Self::Fri(_) => "fri",
            Self::Obstacle | Self::Hand => "collision",
            Self::Flood => "flood",
            Self::StaleLoan(_) => "stale_loan",
            Self::CameraGone => "camera",
        }
    }

    /// What is injected.
    pub fn target(&self) -> String {
        match self {
            Self::Fri(f) => f.name().into(),
            Self::Obstacle => "obstacle".into(),
            Self::Hand => "hand".into(),
            Self::Flood => "rogue_client".into(),
            Self::StaleLoan(t) => super::snake(*t),
            Self::CameraGone => "gone".into(),
        }
    }

    /// When.
    pub fn phase(&self) -> &'static str {
        match self {
            Self::Hand => "handover",
            Self::StaleLoan(Target::CameraGrabber) => "idle",
            Self::StaleLoan(Target::Planner) => "plan_grasp",
            _ => "free_transfer",
        }
    }

    /// `fault/target/phase`.
    pub fn name(&self) -> String {
        format!("{}/{}/{}", self.fault(), self.target(), self.phase())
    }

    /// The supervisor state and TCP speed (m/s; negative: any) that mark the moment of the
    /// fault.
    fn marker(&self) -> (&'static str, f64) {
        match self {
            Self::Hand => ("to_handover", 0.1),
            Self::StaleLoan(Target::CameraGrabber) => ("look", -1.0),
            Self::StaleLoan(Target::Planner) => ("plan_grasp", -1.0),
            _ => ("retreat", 0.1),
        }
    }

    /// The clock: lockstep for a servo kill (as the process cells), realtime otherwise.
    pub fn clock(&self) -> Clock {
        match self {
            Self::StaleLoan(Target::FriServo) => Clock::Lockstep,
            _ => Clock::Realtime,
        }
    }

    /// What must happen.
    pub fn expected(&self) -> String {
        let tail = "the ledger matches robot-sim's tray";
        match self {
            Self::Fri(f) => match f.stop() {
                None => format!(
                    "bridged: the motion goes on, no stop and no supervisor fault, the run finishes; {tail}"
                ),
                Some(c) => format!(
                    "a stop ({}) within d_max (T = the KRC's bridge); after ack and start the run finishes; {tail}",
                    c.iter()
                        .map(|c| stop_cause::name(*c))
                        .collect::<Vec<_>>()
                        .join(" or ")
                ),
            },
            Self::Obstacle | Self::Hand => format!(
                "a COLLISION (or supervisor-armed guard) stop within d_max of the trip, robot-sim's peak contact force below collision_force_n + 20 %; after ack and start the run finishes; {tail}"
            ),
            Self::Flood => format!(
                "the Stop on robot/stop shows in robot/state within 4 cycles despite the flood, the arm stops within d_max (T = 4 cycles); after ack and start the run finishes; {tail}"
            ),
            Self::StaleLoan(_) => format!(
                "the restarted process becomes ready and logs no failure to open a service; the run finishes; {tail}"
            ),
            Self::CameraGone => format!(
                "the supervisor ends picking with CAMERA_TIMEOUT and unpacks the tray; the run finishes; {tail}"
            ),
        }
    }
}

fn sim_stats(dir: &Path) -> serde_json::Value {
    std::fs::read_to_string(dir.join("sim-stats.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null)
}

/// Lines of a restarted process's log that say it could not open or create something.
fn open_failures(log: &Path) -> Vec<String> {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .filter(|l| {
            let l = l.to_ascii_lowercase();
            (l.contains("unable to") || l.contains("error"))
                && (l.contains("service") || l.contains("open") || l.contains("create"))
        })
        .map(|l| l.chars().take(200).collect())
        .collect()
}

/// The supervisor faults (robot times, ns) a fault at `fault_ns` caused: within the stop window
/// and the supervisor's reaction after it; and the later ones (a monitor-mode drop that a loaded
/// host causes seconds later is not the fault's).
fn split_by_window(faulted_at_ns: &[u64], fault_ns: u64, period_ns: u64) -> (Vec<u64>, Vec<u64>) {
    faulted_at_ns.iter().partition(|t| {
        after_fault_within(
            **t,
            fault_ns,
            period_ns,
            STOP_WINDOW_NS + SUPERVISOR_REACTION_NS,
        )
    })
}

/// Whether robot time `t` is at the fault (one cycle early counts) or at most `window_ns` after it.
fn after_fault_within(t: u64, fault_ns: u64, period_ns: u64, window_ns: u64) -> bool {
    t + period_ns >= fault_ns && t <= fault_ns + window_ns
}

/// Runs one special cell (the matrix runs it again when it faults before its fault is
/// injected: [`FaultedBeforeInjection`]).
pub fn run(a: &MatrixArgs, out: &Path, spec: Special, baseline_missed: u64) -> Result<CellReport> {
    let wall0 = Instant::now();
    let dir = super::AnyCell::Special(spec).dir(out);
    let _ = std::fs::remove_dir_all(&dir);
    let mut opts = SimCellOptions::new(&a.config, &dir)
        .scenario(&a.scenario)
        .clock(spec.clock());
    if let Special::Fri(f) = spec {
        for (k, v) in f.edits() {
            opts = opts.config_edit(k, v);
        }
    }
    match spec {
        Special::Obstacle => {
            opts = opts.extra_args(CellProcess::RobotSim, ["--obstacle-on-transfer"])
        }
        Special::Hand => opts = opts.extra_args(CellProcess::RobotSim, ["--hand-at-handover"]),
        _ => {}
    }
    if matches!(spec, Special::Obstacle | Special::Hand) {
        opts = opts.config_edit("sim.contacts.at_signal", toml::Value::Boolean(true));
    }
    let mut cell = SimCell::start(opts)?;
    let cfg = cell.config().clone();
    let mut sup = Supervised::start(&cell, &dir)?;
    let mut op = Operator::open(&cell)?;
    let deadline = wall0 + Duration::from_secs_f64(a.cell_timeout_s);
    let mut notes: Vec<String> = Vec::new();
    let ledger_path = cell.out_dir().join(crate::cell::config::LEDGER);
    let mut up = true;
    let (state, speed) = spec.marker();
    match op.start_and_reach(state, speed, deadline) {
        Err(NotIdle) => {
            return Err(anyhow!(
                "the supervisor did not come up idle; see {}",
                dir.display()
            ));
        }
        Ok(Reached::Never | Reached::FaultedFirst) => {
            return Err(FaultedBeforeInjection(format!(
                "the run never reached {state} unfaulted (last state {}, {}); see {}",
                op.state_name(),
                op.last_error(),
                dir.display()
            ))
            .into());
        }
        Ok(Reached::Yes) => {}
    }
    let ledger_before = supervisor::app::ledger::Replay::read(&ledger_path)
        .map(|r| r.records)
        .unwrap_or(0);
    let faulted_before = op.faulted_at_ns.len();
    let stops_before = op.stops.len();
    let mut fault_mono_ns = robot_sim::krc::net::monotonic_ns();
    match spec {
        Special::Fri(_) | Special::Obstacle | Special::Hand => {
            cell.signal(CellProcess::RobotSim, libc::SIGUSR1);
            notes.push("armed by SIGUSR1".into());
        }
        Special::Flood => {
            let (drops, at) = flood(&cell, &mut op)?;
            fault_mono_ns = at;
            notes.push(format!(
                "1000 rogue keep-alives, then a Stop ({drops} counted lost on robot/motion)"
            ));
        }
        Special::StaleLoan(t) => {
            match t {
                Target::Supervisor => {
                    sup.child.signal(libc::SIGKILL);
                    let _ = sup.child.wait_timeout(Duration::from_secs(2));
                    up = sup.restart()?;
                }
                t => {
                    let p = super::cell_process(t);
                    cell.signal(p, libc::SIGKILL);
                    let _ = cell.kill(p);
                    std::thread::sleep(super::unit_policy(p).restart_after);
                    cell.restart(p)?;
                }
            }
            notes.push("killed while publishing, restarted (ready)".into());
        }
        Special::CameraGone => {
            cell.signal(CellProcess::CameraGrabber, libc::SIGKILL);
            let _ = cell.kill(CellProcess::CameraGrabber);
            notes.push("grabber killed for good".into());
        }
    }
    // After a collision the operator waits for the person to step back (robot-sim clears an
    // intruder `hold_s` after it appeared).
    let pause = match spec {
        Special::Obstacle | Special::Hand => Duration::from_secs_f64(cfg.sim.contacts.hold_s + 0.5),
        _ => Duration::ZERO,
    };
    let finished = super::operate_after(&mut op, deadline, &mut notes, pause, &mut |_| up);
    let last = op.last_status;
    let all_stops: Vec<(u64, u32)> = op.stops[stops_before..].to_vec();
    let faulted_at_ns: Vec<u64> = op.faulted_at_ns[faulted_before..].to_vec();
    sup.child.stop();
    drop(op);
    let _ = cell.exited();
    drop(cell);
    let sim = sim_stats(&dir);
    let trace = robot_sim::krc::trace::read_trace(&dir.join(crate::cell::SIM_TRACE))?;
    let truth = measure::read_truth(&dir.join(crate::cell::SCENE_TRUTH))?;
    let replay = supervisor::app::ledger::Replay::read(&ledger_path)?;
    let lost = measure::ledger_mismatches(&replay, &truth, 0.03);
    let fault_ns = measure::robot_time_at(&trace, fault_mono_ns);
    let period_ns = (cfg.fri.period_s * 1e9) as u64;
    // The stops the fault caused: within STOP_WINDOW_NS of it (the collision cells: any), not
    // the guard's, which ends every guarded descent.
    let stops: Vec<(u64, u32)> = all_stops
        .into_iter()
        .filter(|(t, c)| {
            let collision = matches!(spec, Special::Obstacle | Special::Hand);
            collision
                || (*c != stop_cause::GUARD
                    && after_fault_within(*t, fault_ns, period_ns, STOP_WINDOW_NS))
        })
        .collect();
    let mut report = CellReport {
        name: spec.name(),
        fault: spec.fault().into(),
        target: spec.target(),
        phase: spec.phase().into(),
        clock: spec.clock().as_arg().into(),
        expected: spec.expected(),
        observed: String::new(),
        survived: true,
        fault_robot_time_s: None,
        speed_at_fault_mps: None,
        stop_distance_m: None,
        stop_bound_m: None,
        peak_decel_ratio: None,
        missed_answers: missed_answers(&dir).unwrap_or(0),
        baseline_missed,
        ledger_before,
        ledger_after: replay.records,
        objects_lost: lost.len(),
        wall_s: 0.0,
        dir: dir.display().to_string(),
        tries: 1,
        earlier_tries: Vec::new(),
    };
    let (caused, later) = split_by_window(&faulted_at_ns, fault_ns, period_ns);
    let faulted_after = caused.len();
    if !later.is_empty() {
        notes.push(format!(
            "{} supervisor fault(s) outside the fault's window, not counted (at {})",
            later.len(),
            later
                .iter()
                .map(|t| format!("{:.2} s", *t as f64 * 1e-9))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let stop_names = || {
        stops
            .iter()
            .map(|(_, c)| stop_cause::name(*c))
            .collect::<Vec<_>>()
            .join(", ")
    };
    // (robot time the stop is measured from, reaction time s) when the cell must stop the arm.
    let mut measure_from: Option<(u64, f64)> = None;
    let bridge_s = f64::from(cfg.sim.quality.bridge_missed + 1) * cfg.fri.period_s;
    let fail = |notes: &mut Vec<String>, why: String| {
        notes.push(why);
        false
    };
    match spec {
        Special::Fri(f) => {
            report.fault_robot_time_s = Some(fault_ns as f64 * 1e-9);
            if !f.injected(&sim) {
                report.survived = fail(&mut notes, "robot-sim never injected the fault".into());
            }
            match f.stop() {
                None => {
                    if !stops.is_empty() || faulted_after > 0 {
                        report.survived = fail(
                            &mut notes,
                            format!(
                                "not bridged: stop(s) {} and {faulted_after} supervisor fault(s)",
                                stop_names()
                            ),
                        );
                    } else {
                        notes.push("no stop, no supervisor fault".into());
                    }
                    if f == FriFault::ForeignPort {
                        let answered = sim["impostor_answers"].as_u64().unwrap_or(0);
                        let sent = sim["impostor_sent"].as_u64().unwrap_or(0);
                        notes.push(format!(
                            "{sent} MSR(s) from the foreign port, {answered} answered"
                        ));
                        if answered > 0 {
                            report.survived = false;
                        }
                    }
                }
                Some(causes) => {
                    match stops.first() {
                        Some((_, c)) if causes.contains(c) => {
                            notes.push(format!("stopped: {}", stop_names()));
                        }
                        _ => {
                            report.survived = fail(
                                &mut notes,
                                format!("expected a stop with {causes:?}, saw [{}]", stop_names()),
                            );
                        }
                    }
                    measure_from = Some((fault_ns, bridge_s));
                }
            }
        }
        Special::Obstacle | Special::Hand => {
            let who = if spec == Special::Obstacle {
                "obstacle"
            } else {
                "hand"
            };
            let contact = sim["contacts"]
                .as_array()
                .and_then(|a| {
                    a.iter()
                        .find(|c| c["name"].as_str().is_some_and(|n| n.contains(who)))
                })
                .cloned();
            let limit = cfg.servo.collision_force_n;
            match &contact {
                Some(c) => {
                    let peak = c["peak_force_n"].as_f64().unwrap_or(f64::NAN);
                    let first = c["first_contact_s"].as_f64();
                    report.fault_robot_time_s = first;
                    notes.push(format!(
                        "{who}: peak contact force {peak:.1} N (limit {limit} N + 20 %)"
                    ));
                    if peak.is_nan() || peak >= 1.2 * limit {
                        report.survived = false;
                    }
                }
                None => {
                    report.survived = fail(
                        &mut notes,
                        format!("robot-sim reports no {who} contact ({})", sim["contacts"]),
                    );
                }
            }
            // The servo's COLLISION on an unguarded motion, or the guard the supervisor arms on
            // a motion that may touch (it trips lower, so it comes first where both watch).
            let first_contact_ns = report.fault_robot_time_s.map_or(0, |t| (t * 1e9) as u64);
            match stops.iter().find(|(t, c)| {
                *t + period_ns >= first_contact_ns
                    && (*c == stop_cause::COLLISION || *c == stop_cause::GUARD)
            }) {
                Some((t, c)) => {
                    notes.push(format!(
                        "{} stop at {:.3} s, {:.0} ms after the first contact",
                        stop_cause::name(*c),
                        *t as f64 * 1e-9,
                        t.saturating_sub(first_contact_ns) as f64 * 1e-6
                    ));
                    measure_from = Some((*t, cfg.fri.period_s));
                }
                None => {
                    report.survived = fail(
                        &mut notes,
                        format!("no COLLISION or guard stop (stops: [{}])", stop_names()),
                    );
                }
            }
        }
        Special::Flood => {
            report.fault_robot_time_s = Some(fault_ns as f64 * 1e-9);
            match stops.iter().find(|(_, c)| *c == stop_cause::STOP_COMMAND) {
                Some((t, _)) => {
                    let cycles = t.saturating_sub(fault_ns) / period_ns.max(1);
                    notes.push(format!(
                        "the Stop showed {cycles} cycle(s) after it was sent"
                    ));
                    if cycles > 4 {
                        report.survived = false;
                    }
                }
                None => {
                    report.survived = fail(
                        &mut notes,
                        format!("the Stop never showed (stops: [{}])", stop_names()),
                    );
                }
            }
            measure_from = Some((fault_ns, 4.0 * cfg.fri.period_s));
        }
        Special::StaleLoan(t) => {
            report.fault_robot_time_s = Some(fault_ns as f64 * 1e-9);
            let log = match t {
                Target::Supervisor => dir.join("supervisor.log"),
                t => dir.join(format!("{}.log", super::cell_process(t).name())),
            };
            let bad = open_failures(&log);
            if !bad.is_empty() {
                report.survived = fail(
                    &mut notes,
                    format!("the restarted process logged: {}", bad.join(" / ")),
                );
            }
        }
        Special::CameraGone => {
            report.fault_robot_time_s = Some(fault_ns as f64 * 1e-9);
            // The supervisor's own word (its status counters start again with each run).
            let timeouts = std::fs::read_to_string(dir.join("supervisor.log"))
                .unwrap_or_default()
                .lines()
                .filter(|l| l.contains("CAMERA_TIMEOUT"))
                .count();
            notes.push(format!(
                "{timeouts} CAMERA_TIMEOUT failure(s) in the supervisor's log"
            ));
            if timeouts == 0 {
                report.survived = false;
            }
            if last.is_some_and(|s| s.ledger_records != 0) {
                report.survived = fail(&mut notes, "the tray was not unpacked".into());
            }
        }
    }
    if let Some((from, t_react)) = measure_from {
        let stop = measure::stop_after(&trace, from);
        let a_stop = cfg.servo.stop_decel_fraction * cfg.limits.tcp_accel_max_mps2;
        let v = stop.speed_at_fault_mps;
        let bound = v * t_react + v * v / (2.0 * a_stop);
        let to = from + (stop.time_s * 1e9) as u64;
        let ratio = measure::peak_accel_ratio(&trace, from, to, &cfg.limits.qdd_max_radps2);
        report.speed_at_fault_mps = Some(v);
        report.stop_distance_m = Some(stop.distance_m);
        report.stop_bound_m = Some(bound);
        report.peak_decel_ratio = Some(ratio);
        notes.push(format!(
            "at rest {:.3} s and {:.1} mm after (d_max {:.1} mm at {v:.3} m/s)",
            stop.time_s,
            stop.distance_m * 1e3,
            bound * 1e3
        ));
        if !stop.at_rest || stop.distance_m > bound {
            report.survived = fail(&mut notes, "the stop exceeded d_max or never ended".into());
        }
        let contact = matches!(spec, Special::Obstacle | Special::Hand);
        if contact {
            // The true trajectory carries the intruder's push on the compliant arm as well as
            // the servo's stop, so the ratio is reported, not held against the stop's limit.
            notes.push(format!(
                "peak joint acceleration {ratio:.2} × its limit, the contact's push included"
            ));
        } else if ratio > 1.0 + 1e-6 {
            report.survived = fail(&mut notes, "a joint decelerated over its limit".into());
        }
    }
    if !lost.is_empty() {
        report.survived = fail(
            &mut notes,
            format!("ledger vs robot-sim: {}", lost.join("; ")),
        );
    }
    if !finished {
        report.survived = fail(&mut notes, "the run did not finish".into());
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

/// The rogue client: 1000 keep-alives on `robot/motion` from its own publisher, then a `Stop` on
/// `robot/stop`. Returns the servo's `motion_drops` seen so far and CLOCK_MONOTONIC just
/// before the Stop, ns.
fn flood(cell: &SimCell, op: &mut Operator) -> Result<(u64, u64)> {
    use shared_types::motion::MotionCommand;
    let node = shared_types::ipc::create_node(
        &cell.ipc().config()?,
        &format!("rogue-{}", std::process::id()),
    )?;
    let motion = shared_types::services::open_robot_motion(&node)?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("unable to publish on robot/motion since {e:?}"))?;
    let mut stop = tidyarm_client::stop::StopClient::open(&node, "rogue")
        .map_err(|e| anyhow!("unable to open robot/stop since {e}"))?;
    for id in 0..1000u64 {
        let _ = motion.send_copy(MotionCommand::keep_alive(1_000_000 + id, 0, 0));
    }
    let robot_ns = op.last_state.map_or(0, |s| s.robot_time_ns);
    let at = robot_sim::krc::net::monotonic_ns();
    stop.stop(robot_ns)
        .map_err(|e| anyhow!("unable to send the Stop since {e}"))?;
    op.until(Duration::from_millis(200), |_| false);
    let drops = op.last_state.map_or(0, |s| s.stats.motion_drops);
    Ok((drops, at))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_supervisor_faults_in_the_faults_window_count_as_its_consequence() {
        let s = 1_000_000_000;
        let fault = 10 * s;
        let period = 2_000_000;
        let at = [
            fault - 5 * s,
            fault - period,
            fault + s / 2,
            fault + 2 * s,
            fault + 2 * s + 1,
            fault + 6 * s,
        ];
        let (caused, later) = split_by_window(&at, fault, period);
        assert_eq!(caused, vec![fault - period, fault + s / 2, fault + 2 * s]);
        assert_eq!(later, vec![fault - 5 * s, fault + 2 * s + 1, fault + 6 * s]);
    }

    #[test]
    fn every_special_cell_has_its_own_name_and_the_issue_names_select_them() {
        let all = Special::all();
        let names: std::collections::HashSet<String> = all.iter().map(Special::name).collect();
        assert_eq!(names.len(), all.len());
        for want in [
            "fri/drop1/free_transfer",
            "fri/corrupt_id/free_transfer",
            "fri/sequence_reset/free_transfer",
            "collision/obstacle/free_transfer",
            "collision/hand/handover",
            "flood/rogue_client/free_transfer",
            "stale_loan/camera_grabber/idle",
            "camera/gone/free_transfer",
        ] {
            assert!(names.contains(want), "{want} in {names:?}");
        }
        // A process cell's name never matches a special cell's prefix and vice versa.
        for c in super::super::CellSpec::all() {
            assert!(!names.contains(&c.name()));
        }
    }

    #[test]
    fn every_fri_fault_is_armed_by_the_signal_and_loads() {
        let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        for f in FriFault::ALL {
            let out = std::env::temp_dir().join(format!(
                "tidyarm-fmx-{}-{}",
                std::process::id(),
                f.name()
            ));
            let _ = std::fs::remove_dir_all(&out);
            std::fs::create_dir_all(&out).unwrap();
            let c = crate::cell::config::write_cell_config_with(
                &repo.join("config/tidyarm.toml"),
                &out,
                false,
                &f.edits(),
            )
            .unwrap_or_else(|e| panic!("{}: {e}", f.name()));
            let faults = &c.config.sim.faults;
            assert!(faults.at_signal, "{}", f.name());
            let knobs = [
                &faults.drop,
                &faults.delay,
                &faults.duplicate,
                &faults.reorder,
                &faults.corrupt,
            ];
            let scheduled =
                knobs.iter().any(|k| !k.at_cycles.is_empty()) || !faults.events.is_empty();
            assert!(scheduled, "{}: nothing scheduled", f.name());
            let _ = std::fs::remove_dir_all(&out);
        }
    }
}
