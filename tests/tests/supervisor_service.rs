//! The supervisor as a service on a running cell: a harness-started simulated cell (robot-sim,
//! fri-servo, camera-grabber, planner with their units' arguments), the supervisor attached to it
//! as a separate process, and an operator: pause and resume in a transfer and in a guarded
//! descent, stop then ack and start, SIGTERM during a transfer, `ctl stop` with the supervisor
//! SIGSTOPped (realtime clock: a stopped lockstep participant would freeze robot time), and a
//! supervisor binary with no robot-sim beside it.

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shared_types::ipc::create_node;
use shared_types::services::open_robot_state;
use shared_types::state::{RobotState, fault, motion_result, stop_cause};
use shared_types::supervisor::{
    CommandReply, OperatorCommand, OperatorCommandKind as K, SupervisorStatus,
    open_supervisor_command, open_supervisor_status,
};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tidyarm_client::procgroup::ManagedChild;
use tidyarm_harness::cell::{Clock, SimCell, SimCellOptions};
use tidyarm_tests::{
    bin, cell_binaries, config_path, config_variant, repo_root, temp_path, unique_prefix,
};

struct Rig {
    // Dropped first: the supervisor stops before the cell it is attached to.
    sup: ManagedChild,
    cell: SimCell,
    out: PathBuf,
    _node: Node<ipc::Service>,
    states: Subscriber<ipc::Service, RobotState, ()>,
    status: Subscriber<ipc::Service, SupervisorStatus, ()>,
    commands: iceoryx2::port::client::Client<ipc::Service, OperatorCommand, (), CommandReply, ()>,
    last_status: Option<SupervisorStatus>,
    log: Vec<RobotState>,
    next_request: u64,
}

/// Which supervisor command line.
enum Sup<'a> {
    /// `supervisor serve` (waits for `start`).
    Serve,
    /// `supervisor run` from this binary (auto-start).
    RunFrom(&'a Path),
}

impl Rig {
    fn start(tag: &str, config: &Path, clock: Clock, sup: Sup<'_>) -> Rig {
        cell_binaries();
        let prefix = unique_prefix(tag);
        let out = temp_path(&format!("{prefix}svc"));
        let _ = std::fs::remove_dir_all(&out);
        let cell = SimCell::start(
            SimCellOptions::new(config, &out)
                .scenario(repo_root().join("scenarios/thesis/black-block.toml"))
                .clock(clock)
                .prefix(prefix.clone()),
        )
        .expect("the simulated cell starts");
        let common = [
            "--config".to_string(),
            cell.config_path().to_string_lossy().into_owned(),
            "--ipc-config".into(),
            cell.ipc_config().to_string_lossy().into_owned(),
            "--out".into(),
            out.to_string_lossy().into_owned(),
            "--max-objects".into(),
            "1".into(),
        ];
        let spec = match sup {
            Sup::Serve => cell
                .participant("supervisor", "supervisor")
                .args(["serve"])
                .args(common),
            Sup::RunFrom(exe) => tidyarm_client::procgroup::ProcSpec {
                exe: exe.to_path_buf(),
                ..cell
                    .participant("supervisor", "supervisor")
                    .args(["run"])
                    .args(common)
            },
        }
        .stderr_to(out.join("supervisor.log"))
        .stop_grace(Duration::from_secs(20));
        let sup = ManagedChild::spawn(spec).expect("the supervisor starts");
        let node = create_node(
            &cell.ipc().config().unwrap(),
            &format!("test-{}", std::process::id()),
        )
        .unwrap();
        let states = open_robot_state(&node)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let status = open_supervisor_status(&node)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let commands = open_supervisor_command(&node)
            .unwrap()
            .client_builder()
            .create()
            .unwrap();
        Rig {
            cell,
            sup,
            out,
            _node: node,
            states,
            status,
            commands,
            last_status: None,
            log: Vec::new(),
            next_request: 1,
        }
    }

    fn log_file(&self) -> String {
        std::fs::read_to_string(self.out.join("supervisor.log")).unwrap_or_default()
    }

    fn drain(&mut self) {
        while let Ok(Some(s)) = self.states.receive() {
            self.log.push(*s.payload());
        }
        while let Ok(Some(s)) = self.status.receive() {
            self.last_status = Some(*s.payload());
        }
    }

    /// Waits (wall) until the status satisfies `pred`.
    fn until(
        &mut self,
        what: &str,
        timeout: Duration,
        pred: impl Fn(&SupervisorStatus) -> bool,
    ) -> SupervisorStatus {
        let end = Instant::now() + timeout;
        loop {
            self.drain();
            if let Some(s) = self.last_status
                && pred(&s)
            {
                return s;
            }
            assert!(
                Instant::now() < end,
                "{what} did not come within {timeout:?}; last status {:?}; supervisor log:\n{}",
                self.last_status.map(|s| s.to_json()),
                self.log_file()
            );
            assert!(
                self.sup.running() || what.contains("exit"),
                "the supervisor exited:\n{}",
                self.log_file()
            );
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    fn until_state(&mut self, name: &str, timeout: Duration) -> SupervisorStatus {
        self.until(name, timeout, |s| s.state_name() == name)
    }

    /// Waits for `state` with the TCP moving faster than `speed_mps` (a motion well under way).
    fn until_moving_in(&mut self, state: &str, speed_mps: f64, timeout: Duration) {
        self.wait_moving_in(state, speed_mps, timeout, false);
    }

    /// Waits for `state` at `speed_mps` (failing the test after `timeout`); true when there,
    /// false when the run faulted first and `give_up_on_fault`.
    fn wait_moving_in(
        &mut self,
        state: &str,
        speed_mps: f64,
        timeout: Duration,
        give_up_on_fault: bool,
    ) -> bool {
        let end = Instant::now() + timeout;
        loop {
            self.drain();
            let st = self.last_status;
            if st.is_some_and(|s| s.state_name() == state)
                && self.log.last().is_some_and(|s| s.tcp_speed_mps > speed_mps)
            {
                return true;
            }
            if give_up_on_fault && st.is_some_and(|s| s.state_name() == "faulted") {
                return false;
            }
            assert!(
                Instant::now() < end,
                "no {state} at {speed_mps} m/s within {timeout:?}; last status {:?}",
                st.map(|s| s.to_json())
            );
            std::thread::sleep(Duration::from_micros(100));
        }
    }

    /// Starts the run and waits for `state` at `speed_mps`, as [`Rig::until_moving_in`]; a run
    /// that faults before it gets there (on a loaded non-RT host a realtime KRC can leave command
    /// mode on missed answers) is acked and started again, at most `tries` times in all.
    fn start_until_moving_in(
        &mut self,
        state: &str,
        speed_mps: f64,
        tries: u32,
        timeout: Duration,
    ) {
        for attempt in 1..=tries {
            if attempt > 1 {
                // The operator acks once the arm has come to rest.
                let acked = (0..100).any(|_| {
                    std::thread::sleep(Duration::from_millis(100));
                    self.command(K::Ack).accepted == 1
                });
                assert!(acked, "no ack accepted after a faulted start");
            }
            assert_eq!(self.command(K::Start).accepted, 1);
            if self.wait_moving_in(state, speed_mps, timeout, true) {
                return;
            }
            eprintln!(
                "start {attempt} of {tries} faulted before {state}: {:?}",
                self.last_status.map(|s| s.to_json())
            );
        }
        panic!("every one of {tries} starts faulted before {state}");
    }

    /// Sends an operator command over supervisor/command and waits for the answer.
    fn command(&mut self, kind: K) -> CommandReply {
        let id = self.next_request;
        self.next_request += 1;
        let pending = self
            .commands
            .send_copy(OperatorCommand::new(kind, id, "test"))
            .expect("send the command");
        let end = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(r) = pending.receive().unwrap() {
                return *r.payload();
            }
            assert!(Instant::now() < end, "no answer to {}", kind.name());
            self.drain();
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// `supervisor ctl VERB --json` as a process (the operator's command line); the robot's
    /// states are read meanwhile, so none is missed.
    fn ctl(&mut self, verb: &str) -> serde_json::Value {
        let mut child = std::process::Command::new(bin("supervisor", "supervisor"))
            .args([
                "ctl",
                verb,
                "--json",
                "--prefix",
                self.cell.prefix(),
                "--ipc-config",
            ])
            .arg(self.cell.ipc_config())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let end = Instant::now() + Duration::from_secs(30);
        while child.try_wait().unwrap().is_none() {
            assert!(Instant::now() < end, "ctl {verb} hangs");
            self.drain();
            std::thread::sleep(Duration::from_micros(200));
        }
        let o = child.wait_with_output().unwrap();
        let text = String::from_utf8_lossy(&o.stdout);
        serde_json::from_str(text.trim()).unwrap_or_else(|e| {
            panic!(
                "ctl {verb} printed {text:?} ({e}); stderr {}",
                String::from_utf8_lossy(&o.stderr)
            )
        })
    }

    fn robot_now(&mut self) -> u64 {
        self.drain();
        self.log.last().map_or(0, |s| s.robot_time_ns)
    }

    /// The states from robot time `from_ns` until the arm is at rest (and a few after).
    fn until_at_rest(&mut self, from_ns: u64, timeout: Duration) -> Vec<RobotState> {
        let end = Instant::now() + timeout;
        loop {
            self.drain();
            let since: Vec<RobotState> = self
                .log
                .iter()
                .filter(|s| s.robot_time_ns >= from_ns)
                .copied()
                .collect();
            if since.len() > 5
                && since
                    .iter()
                    .rev()
                    .take(3)
                    .all(|s| s.qd_cmd_radps.iter().all(|v| v.abs() < 1e-9))
            {
                return since;
            }
            assert!(
                Instant::now() < end,
                "the arm did not come to rest within {timeout:?}"
            );
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}

/// Peak joint deceleration of consecutive commanded velocities, as a share of the smooth-stop limit.
fn peak_decel_ratio(states: &[RobotState], cfg: &rt_config::Config) -> f64 {
    let limit: Vec<f64> = cfg
        .limits
        .qdd_max_radps2
        .iter()
        .map(|a| a * cfg.servo.stop_decel_fraction)
        .collect();
    let mut peak = 0.0_f64;
    for w in states.windows(2) {
        let dt = w[1].robot_time_ns.saturating_sub(w[0].robot_time_ns) as f64 * 1e-9;
        if dt <= 0.0 {
            continue;
        }
        for (j, lim) in limit.iter().enumerate() {
            let dv = (w[1].qd_cmd_radps[j] - w[0].qd_cmd_radps[j]).abs();
            peak = peak.max(dv / dt / lim);
        }
    }
    peak
}

/// Pause in `state`: the arm stops at once within the servo's limits, nothing is rejected, the
/// status says paused; resume: the run finishes.
fn pause_and_resume_in(state: &str, speed_mps: f64, tag: &str) {
    let mut r = Rig::start(tag, &config_path(), Clock::Lockstep, Sup::Serve);
    r.until_state("idle", Duration::from_secs(60));
    assert_eq!(r.command(K::Start).accepted, 1);
    r.until_moving_in(state, speed_mps, Duration::from_secs(300));
    let rejected_before = r.log.last().map_or(0, |s| s.stats.commands_rejected);
    let t0 = r.robot_now();
    let reply = r.command(K::Pause);
    assert_eq!(reply.accepted, 1, "{}", reply.reason_text());
    let s = r.until_state("paused", Duration::from_secs(10));
    assert_eq!(s.paused, 1);
    let states = r.until_at_rest(t0, Duration::from_secs(30));
    let cfg = rt_config::Config::load(r.cell.config_path()).unwrap();
    let ratio = peak_decel_ratio(&states, &cfg);
    assert!(
        ratio <= 1.05,
        "deceleration {ratio:.2} × the smooth-stop limit"
    );
    let last = states.last().unwrap();
    assert_eq!(
        last.stats.commands_rejected, rejected_before,
        "nothing rejected"
    );
    // The hold came at once: the arm was at rest within 0.5 s of robot time.
    let rest = states
        .iter()
        .find(|s| s.qd_cmd_radps.iter().all(|v| v.abs() < 1e-9))
        .unwrap();
    let stop_s = (rest.robot_time_ns - t0) as f64 * 1e-9;
    assert!(stop_s < 0.5, "at rest {stop_s:.3} s after the pause");
    assert_eq!(r.ctl("status")["paused"], true);
    // Resume: the run finishes.
    assert_eq!(r.command(K::Resume).accepted, 1);
    let done = r.until_state("done", Duration::from_secs(240));
    assert_eq!(
        (done.placed, done.handed_over),
        (1, 1),
        "{}",
        done.to_json()
    );
    eprintln!(
        "pause in {state}: at rest {stop_s:.3} s of robot time after the command, peak deceleration {ratio:.2} × the limit"
    );
}

#[test]
fn pause_during_a_transfer_stops_at_once_and_resume_finishes_the_run() {
    pause_and_resume_in("transfer", 0.15, "svc_pause_transfer");
}

#[test]
fn pause_during_a_guarded_descent_stops_at_once_and_resume_finishes_the_run() {
    pause_and_resume_in("guarded_descent", 0.02, "svc_pause_descent");
}

#[test]
fn stop_mid_run_holds_and_ack_then_start_continues_with_the_ledger_consistent() {
    let mut r = Rig::start("svc_stop", &config_path(), Clock::Lockstep, Sup::Serve);
    r.until_state("idle", Duration::from_secs(60));
    assert_eq!(r.ctl("start")["accepted"], true);
    r.until_moving_in("transfer", 0.15, Duration::from_secs(300));
    let t0 = r.robot_now();
    let j = r.ctl("stop");
    assert_eq!(j["robot_stop"], true);
    assert_eq!(j["accepted"], true, "{j}");
    r.until_state("faulted", Duration::from_secs(10));
    let states = r.until_at_rest(t0, Duration::from_secs(30));
    assert!(
        states.last().unwrap().faults & fault::STOP_REQUESTED != 0,
        "latched at the servo"
    );
    // Nothing moves: start before ack is refused.
    assert_eq!(r.ctl("start")["accepted"], false);
    assert_eq!(r.ctl("ack")["accepted"], true);
    assert_eq!(r.ctl("start")["accepted"], true);
    let done = r.until_state("done", Duration::from_secs(240));
    assert_eq!(
        (done.placed, done.handed_over),
        (1, 1),
        "{}",
        done.to_json()
    );
    // The ledger: the object placed once and handed over once.
    let journal = std::fs::read_to_string(r.out.join("ledger.jsonl")).unwrap();
    let ops: Vec<String> = journal
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["op"]
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect();
    assert_eq!(ops.iter().filter(|o| *o == "placed").count(), 1, "{ops:?}");
    assert_eq!(ops.last().map(String::as_str), Some("removed"), "{ops:?}");
    assert_eq!(done.ledger_records, 0);
}

#[test]
fn sigterm_during_a_transfer_holds_the_arm_within_half_a_second_and_exits_zero() {
    let mut r = Rig::start("svc_sigterm", &config_path(), Clock::Lockstep, Sup::Serve);
    r.until_state("idle", Duration::from_secs(60));
    assert_eq!(r.command(K::Start).accepted, 1);
    r.until_moving_in("transfer", 0.15, Duration::from_secs(300));
    let t0 = r.robot_now();
    r.sup.signal(libc::SIGTERM);
    let states = r.until_at_rest(t0, Duration::from_secs(30));
    let rest = states
        .iter()
        .find(|s| s.qd_cmd_radps.iter().all(|v| v.abs() < 1e-9))
        .unwrap();
    let hold_s = (rest.robot_time_ns - t0) as f64 * 1e-9;
    assert!(
        hold_s < 0.5,
        "the arm held {hold_s:.3} s of robot time after SIGTERM"
    );
    let status = r
        .sup
        .wait_timeout(Duration::from_secs(30))
        .expect("the supervisor exits");
    assert!(status.success(), "exit {status}:\n{}", r.log_file());
    eprintln!("SIGTERM during a transfer: the arm held {hold_s:.3} s of robot time later");
}

#[test]
fn ctl_stop_stops_the_arm_through_robot_stop_while_the_supervisor_is_sigstopped() {
    // A long lease, so that the stop (not the lease running out) is what stops the arm.
    let cfg = config_variant("svc_sigstop", &[("supervisor", "lease_s", "1.0")]);
    let mut r = Rig::start("svc_sigstop", &cfg, Clock::Realtime, Sup::Serve);
    r.until_state("idle", Duration::from_secs(60));
    r.start_until_moving_in("transfer", 0.15, 3, Duration::from_secs(90));
    r.sup.signal(libc::SIGSTOP);
    let t0 = r.robot_now();
    let j = r.ctl("stop");
    assert_eq!(j["robot_stop"], true, "{j}");
    assert!(j["accepted"].is_null(), "nobody answered: {j}");
    let states = r.until_at_rest(t0, Duration::from_secs(10));
    let before = r.log.iter().rev().find(|s| s.robot_time_ns < t0).copied();
    let first_stop = states.iter().find(|s| s.result == motion_result::STOPPING);
    eprintln!(
        "sigstop at {:.3} s, lease until {:.3} s; ctl {j}; first stopping state {:?}",
        t0 as f64 * 1e-9,
        before.map_or(0.0, |s| s.valid_until_robot_time_ns as f64 * 1e-9),
        first_stop.map(|s| (
            s.robot_time_ns as f64 * 1e-9,
            s.stop_cause,
            s.stats.stop_requests
        ))
    );
    let last = states.last().unwrap();
    let stop_s = (states
        .iter()
        .find(|s| s.qd_cmd_radps.iter().all(|v| v.abs() < 1e-9))
        .unwrap()
        .robot_time_ns
        - t0) as f64
        * 1e-9;
    r.sup.signal(libc::SIGCONT);
    assert_eq!(last.result, motion_result::STOPPED);
    assert_eq!(
        last.stop_cause,
        stop_cause::STOP_COMMAND,
        "robot/stop stopped it, not the lease"
    );
    assert!(last.faults & fault::STOP_REQUESTED != 0);
    assert!(stop_s < 1.0, "stopped {stop_s:.3} s after ctl stop");
    eprintln!("ctl stop with the supervisor stopped: at rest {stop_s:.3} s of robot time later");
}

#[test]
fn supervisor_run_needs_no_simulator_beside_it() {
    cell_binaries();
    // The supervisor binary alone in a folder: it cannot start a cell, only attach to one.
    let dir = temp_path(&format!("{}lonely", unique_prefix("svc_lonely")));
    std::fs::create_dir_all(&dir).unwrap();
    let exe = dir.join("supervisor");
    std::fs::copy(bin("supervisor", "supervisor"), &exe).unwrap();
    for other in [
        "robot-sim",
        "fri-servo",
        "camera-grabber",
        "planner",
        "tidyarm-sim",
    ] {
        assert!(!dir.join(other).exists());
    }
    let mut r = Rig::start(
        "svc_lonely",
        &config_path(),
        Clock::Lockstep,
        Sup::RunFrom(&exe),
    );
    let status = r
        .sup
        .wait_timeout(Duration::from_secs(600))
        .expect("the run ends");
    assert!(status.success(), "exit {status}:\n{}", r.log_file());
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(r.out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["placed"], 1, "{report}");
    assert_eq!(report["handed_over"], 1, "{report}");
    assert_eq!(report["servo_rejections"], 0);
    r.drain();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn start_before_the_servo_commands_waits_for_command_mode_and_stop_cancels_it() {
    // The servo never asks the KRL program for command mode: it mirrors in monitor mode.
    let config = config_variant("svc_no_cmd", &[("servo", "request_command_mode", "false")]);
    let mut r = Rig::start("svc_no_cmd", &config, Clock::Lockstep, Sup::Serve);
    r.until_state("idle", Duration::from_secs(60));
    let reply = r.command(K::Start);
    assert_eq!(reply.accepted, 1, "{}", reply.reason_text());
    assert!(
        reply.reason_text().contains("waiting for the servo"),
        "{}",
        reply.reason_text()
    );
    // nothing moves and the machine stays idle while the servo does not command
    let until = Instant::now() + Duration::from_secs(3);
    while Instant::now() < until {
        r.drain();
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(r.last_status.map(|s| s.state_name()), Some("idle"));
    assert!(
        r.log.iter().all(|s| !s.is_moving() && s.active_id == 0),
        "no motion was sent"
    );
    assert_eq!(r.command(K::Stop).accepted, 1);
    assert!(
        r.log_file()
            .contains("deferred until the servo commands the robot"),
        "{}",
        r.log_file()
    );
    assert!(
        !r.log_file().contains("MOTION_REJECTED"),
        "{}",
        r.log_file()
    );
    r.drain();
}
