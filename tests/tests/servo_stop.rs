//! `robot/stop` against a real `fri-servo` and `robot-sim run --clock lockstep` (DESIGN.md §4,
//! issue 13 "Stops"): a `Stop` from a separate node stops a running motion within a few cycles,
//! inside the servo's stop deceleration, and latches `STOP_REQUESTED` (new trajectories rejected
//! `StopLatched`) until `AckFaults`; a flood of 1000 commands on `robot/motion` does not delay a
//! `Stop` by more than 4 cycles.
//!
//! The test is the lockstep clock's only participant and steps it one cycle at a time
//! (`set_idle_for(1)`), so it sees the state of every cycle. A message travels while robot time is
//! held (the servo's helper picks it up in wall time, as `SimRig::send_and_wait` does), so "within
//! N cycles of being published" counts the cycles from the robot time at which it was published.

#![allow(clippy::needless_range_loop)]

use fri_servo::peer::rest_to_rest;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shared_types::ipc::{ClockParticipant, IpcSetup, create_node};
use shared_types::kinematics::{JOINTS, JointVector};
use shared_types::motion::MotionCommand;
use shared_types::services::{PubSub, open_robot_motion, open_robot_state};
use shared_types::state::{RobotState, fault, motion_result, servo_mode, stop_cause};
use shared_types::stop::{StopKind, StopRequest, open_robot_stop};
use shared_types::trajectory::RejectReason;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tidyarm_tests::servo_rig::start_servo;
use tidyarm_tests::sim_rig::start_sim;
use tidyarm_tests::{Proc, config_path, temp_path, unique_prefix};

/// Cycles a stop may take from publication to the servo's STOPPING (the bound).
const STOP_WITHIN_CYCLES: u64 = 4;
/// Wall time a message is given to travel while robot time is held.
const TRANSPORT: Duration = Duration::from_millis(10);

/// A `robot/stop` sender on a node of its own (another process's view of the service).
struct StopSender {
    _node: Node<ipc::Service>,
    _svc: PubSub<StopRequest>,
    publ: Publisher<ipc::Service, StopRequest, ()>,
    seq: u64,
}

impl StopSender {
    fn new(prefix: &str, name: &str) -> Self {
        let node = create_node(&IpcSetup::new(prefix).config().unwrap(), name).unwrap();
        let svc = open_robot_stop(&node).unwrap();
        let publ = svc.publisher_builder().create().unwrap();
        Self {
            _node: node,
            _svc: svc,
            publ,
            seq: 0,
        }
    }
    fn send_raw(&mut self, kind: u32, robot_time_ns: u64) {
        self.seq += 1;
        let mut r = StopRequest::new(StopKind::Stop, self.seq, "servo_stop test");
        r.kind = kind;
        r.stamp_robot_time_ns = robot_time_ns;
        self.publ.send_copy(r).expect("send robot/stop");
    }
    fn send(&mut self, kind: StopKind, robot_time_ns: u64) {
        self.send_raw(kind.code(), robot_time_ns);
    }
}

/// Servo + simulator, the test as the clock's participant, a motion client and a state reader.
struct Rig {
    servo: Proc,
    sim: Proc,
    prefix: String,
    servo_stats: PathBuf,
    /// The state of every cycle stepped, in order.
    states: Vec<RobotState>,
    clock: ClockParticipant,
    _node: Node<ipc::Service>,
    _motion: PubSub<MotionCommand>,
    _state: PubSub<RobotState>,
    motion: Publisher<ipc::Service, MotionCommand, ()>,
    sub: Subscriber<ipc::Service, RobotState, ()>,
    period_s: f64,
    /// Smooth-stop deceleration per joint, rad/s².
    stop_decel: JointVector,
}

impl Rig {
    fn start(tag: &str) -> Self {
        let prefix = unique_prefix(tag);
        let config = config_path();
        let cfg = rt_config::Config::load(&config).unwrap();
        let servo_stats = temp_path(&format!("{prefix}servo.json"));
        let sim_stats = temp_path(&format!("{prefix}sim.json"));
        // registered (busy) before the simulator starts, so robot time waits for the test
        let node =
            create_node(&IpcSetup::new(&prefix).config().unwrap(), "servo-stop-test").unwrap();
        let mut clock = ClockParticipant::new(&node, "servo-stop-test", 0).unwrap();
        clock.set_busy(0).unwrap();
        let motion_svc = open_robot_motion(&node).unwrap();
        let state_svc = open_robot_state(&node).unwrap();
        let motion = motion_svc.publisher_builder().create().unwrap();
        let sub = state_svc.subscriber_builder().create().unwrap();
        let (servo, port) = start_servo(&prefix, &config, &servo_stats, 0).unwrap();
        let sim = start_sim(&prefix, &config, port, &sim_stats, &[]).unwrap();
        let mut rig = Self {
            servo,
            sim,
            prefix,
            servo_stats,
            states: Vec::new(),
            clock,
            _node: node,
            _motion: motion_svc,
            _state: state_svc,
            motion,
            sub,
            period_s: cfg.fri.period_s,
            stop_decel: cfg
                .limits
                .qdd_max_radps2
                .map(|a| a * cfg.servo.stop_decel_fraction),
        };
        let end = Instant::now() + Duration::from_secs(60);
        while rig
            .last()
            .is_none_or(|s| s.servo_mode != servo_mode::COMMAND)
        {
            assert!(Instant::now() < end, "the servo never commanded the KRC");
            rig.step(10);
        }
        rig
    }

    fn last(&self) -> Option<RobotState> {
        self.states.last().copied()
    }

    fn now_ns(&self) -> u64 {
        self.last().map_or(0, |s| s.robot_time_ns)
    }

    /// Lets exactly `n` more MSRs go out and waits for the state of the last one.
    fn step(&mut self, n: u64) -> RobotState {
        let target = self.last().map_or(1, |s| s.cycle + n);
        let now = self.now_ns();
        self.clock.set_idle_for(n, now).unwrap();
        let end = Instant::now() + Duration::from_secs(20);
        loop {
            while let Ok(Some(s)) = self.sub.receive() {
                let s = *s.payload();
                if self.states.last().is_none_or(|l| s.cycle > l.cycle) {
                    self.states.push(s);
                }
            }
            if let Some(s) = self.last()
                && s.cycle >= target
            {
                return s;
            }
            assert!(
                Instant::now() < end,
                "no state of cycle {target} (last {:?})",
                self.last().map(|s| s.cycle)
            );
            std::thread::sleep(Duration::from_micros(50));
        }
    }

    /// Steps one cycle at a time until `pred` holds; panics after `max` cycles.
    fn step_until(
        &mut self,
        max: u64,
        what: &str,
        pred: impl Fn(&RobotState) -> bool,
    ) -> RobotState {
        for _ in 0..max {
            let s = self.step(1);
            if pred(&s) {
                return s;
            }
        }
        panic!("{what}: not within {max} cycles (last {:?})", self.last());
    }

    /// Sends a motion command and lets it travel while robot time is held.
    fn send(&mut self, c: MotionCommand) {
        self.motion.send_copy(c).expect("send robot/motion");
        std::thread::sleep(TRANSPORT);
    }

    /// A rest-to-rest move from the current command, running (accepted) when this returns.
    fn start_motion(&mut self, id: u64, amp: f64, dur: f64) -> MotionCommand {
        let q = self.last().unwrap().q_cmd_rad;
        let c = rest_to_rest(id, q, amp, dur, u64::MAX);
        self.send(c);
        let s = self.step_until(200, "motion accepted", |s| {
            s.active_id == id || s.rejected_id == id
        });
        assert_eq!(
            (s.active_id, s.result),
            (id, motion_result::RUNNING),
            "motion {id} rejected: {:?}",
            s.reject_reason()
        );
        c
    }

    /// Largest per-joint acceleration of the commanded joints (second differences of
    /// `q_cmd_rad`, consecutive cycles only) over `states`, as a share of the stop deceleration.
    fn peak_decel_ratio(&self, states: &[RobotState]) -> f64 {
        let t = self.period_s;
        let mut worst: f64 = 0.0;
        for w in states.windows(3) {
            assert!(
                w[1].cycle == w[0].cycle + 1 && w[2].cycle == w[1].cycle + 1,
                "every cycle seen"
            );
            for j in 0..JOINTS {
                let a = (w[2].q_cmd_rad[j] - 2.0 * w[1].q_cmd_rad[j] + w[0].q_cmd_rad[j]) / (t * t);
                worst = worst.max(a.abs() / self.stop_decel[j]);
            }
        }
        worst
    }

    /// SIGTERM the servo while the simulator keeps answering; its stats.
    fn stop(&mut self) -> serde_json::Value {
        let _ = self.clock.set_idle(self.now_ns());
        self.servo.terminate(Duration::from_secs(10));
        let _ = self.sim.terminate(Duration::from_secs(10));
        std::fs::read_to_string(&self.servo_stats)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(serde_json::Value::Null)
    }
}

fn cycles_between(from_ns: u64, to_ns: u64, period_s: f64) -> u64 {
    ((to_ns.saturating_sub(from_ns)) as f64 / (period_s * 1e9)).round() as u64
}

#[test]
fn servo_stop_on_robot_stop_decelerates_latches_and_ack_faults_releases() {
    let mut r = Rig::start("servo_stop_latch");
    let mut stops = StopSender::new(&r.prefix, "operator-tool");
    r.start_motion(1, 0.3, 2.0);
    r.step(400);
    let before = r.last().unwrap();
    assert_eq!(before.result, motion_result::RUNNING);
    assert!(
        before.qd_cmd_radps[0].abs() > 0.1,
        "moving: {:?}",
        before.qd_cmd_radps
    );

    // Stop on robot/stop, published at robot time `t_pub`
    let t_pub = r.now_ns();
    stops.send(StopKind::Stop, t_pub);
    std::thread::sleep(TRANSPORT);
    let from = r.states.len() - 1;
    let s = r.step_until(STOP_WITHIN_CYCLES, "STOPPING", |s| {
        s.result == motion_result::STOPPING
    });
    assert_eq!(s.stop_cause, stop_cause::STOP_COMMAND);
    assert_ne!(s.faults & fault::STOP_REQUESTED, 0, "latched at once");
    assert_eq!(s.stats.stop_requests, 1);
    assert!(
        cycles_between(t_pub, s.stats.last_stop_robot_time_ns, r.period_s) <= STOP_WITHIN_CYCLES
    );
    let end = r.step_until(2000, "at rest", |s| !s.is_moving());
    assert_eq!(
        (end.result, end.stop_cause, end.result_id),
        (motion_result::STOPPED, stop_cause::STOP_COMMAND, 1)
    );
    assert!(end.progress < 0.9, "stopped on the way: {}", end.progress);
    let stop_states = r.states[from..].to_vec();
    let ratio = r.peak_decel_ratio(&stop_states);
    eprintln!(
        "robot/stop: STOPPING {} cycles after publication, at rest after {} cycles, peak deceleration {ratio:.3} × the stop limit",
        cycles_between(t_pub, s.robot_time_ns, r.period_s),
        stop_states.len() - 1
    );
    assert!(ratio <= 1.05, "peak deceleration {ratio} × the stop limit");
    assert!(stop_states.len() > 5, "a ramp, not a jump");

    // latched: a new trajectory is rejected whole
    let q = end.q_cmd_rad;
    r.send(rest_to_rest(2, q, -0.1, 1.0, u64::MAX));
    let s = r.step_until(50, "trajectory 2 consumed", |s| s.rejected_id == 2);
    assert_eq!(s.reject_reason(), Some(RejectReason::StopLatched));
    assert_eq!(s.q_cmd_rad, q, "nothing moved");

    // AckFaults → the latch is gone and a new trajectory runs to its end
    stops.send(StopKind::AckFaults, r.now_ns());
    std::thread::sleep(TRANSPORT);
    let s = r.step_until(STOP_WITHIN_CYCLES, "faults acknowledged", |s| s.faults == 0);
    assert_eq!(s.stats.stop_requests, 2);
    r.start_motion(3, -0.1, 1.0);
    let s = r.step_until(1000, "trajectory 3 finished", |s| {
        s.result_id == 3 && s.result == motion_result::FINISHED
    });
    assert_eq!(s.faults & fault::STOP_REQUESTED, 0);

    // a request of an unknown kind fails closed: it latches like a Stop
    stops.send_raw(99, r.now_ns());
    std::thread::sleep(TRANSPORT);
    let s = r.step_until(STOP_WITHIN_CYCLES, "unknown kind latched", |s| {
        s.faults & fault::STOP_REQUESTED != 0
    });
    assert_eq!(s.stats.stop_requests, 3);

    let stats = r.stop();
    assert_eq!(stats["allocations_in_cycle"], 0, "{stats}");
    assert_eq!(stats["stop_requests"], 3, "{stats}");
}

#[test]
fn servo_stop_overtakes_a_flood_of_1000_commands_on_robot_motion() {
    let mut r = Rig::start("servo_stop_flood");
    let mut stops = StopSender::new(&r.prefix, "operator-tool");
    let start_q = r.last().unwrap().q_cmd_rad;
    r.start_motion(1, 0.3, 2.0);
    r.step(300);
    assert_eq!(r.last().unwrap().result, motion_result::RUNNING);

    // a rogue client on a node of its own: 1000 trajectories, each one a cycle's work for the
    // servo (they start where the arm no longer is, so each is checked and rejected)
    let rogue_node =
        create_node(&IpcSetup::new(&r.prefix).config().unwrap(), "rogue-client").unwrap();
    let rogue_svc = open_robot_motion(&rogue_node).unwrap();
    let rogue = rogue_svc.publisher_builder().create().unwrap();
    const FLOOD_BASE: u64 = 1_000_000;
    let mut delivered = 0usize;
    for i in 0..1000 {
        let c = rest_to_rest(FLOOD_BASE + i, start_q, 0.2, 1.0, u64::MAX);
        // a full robot/motion queue discards (DiscardData): the sender never blocks
        delivered += rogue.send_copy(c).unwrap_or(0);
    }
    let t_pub = r.now_ns();
    stops.send(StopKind::Stop, t_pub);
    std::thread::sleep(TRANSPORT);
    let s = r.step_until(STOP_WITHIN_CYCLES, "STOPPING behind the flood", |s| {
        s.result == motion_result::STOPPING
    });
    let cycles = cycles_between(t_pub, s.stats.last_stop_robot_time_ns, r.period_s);
    eprintln!(
        "robot/stop behind a flood of 1000 robot/motion commands ({delivered} delivered): applied {cycles} cycle(s) after publication"
    );
    assert!(cycles <= STOP_WITHIN_CYCLES, "{cycles} cycles");
    assert_eq!(s.stop_cause, stop_cause::STOP_COMMAND);
    // the flood really was queued ahead of the stop: its commands keep arriving afterwards, and
    // are rejected whole because the stop is latched
    let later = r.step_until(100, "a flood command rejected StopLatched", |s| {
        s.rejected_id >= FLOOD_BASE && s.reject_reason() == Some(RejectReason::StopLatched)
    });
    assert!(later.stats.commands_received > s.stats.commands_received);
    let end = r.step_until(2000, "at rest", |s| !s.is_moving());
    assert_eq!(
        (end.result, end.stop_cause, end.result_id),
        (motion_result::STOPPED, stop_cause::STOP_COMMAND, 1)
    );
    let stats = r.stop();
    assert!(
        stats["ring_full_waits"].as_u64().unwrap_or(0) >= 1,
        "the helper found the command ring full: {stats}"
    );
    assert_eq!(stats["allocations_in_cycle"], 0, "{stats}");
}
