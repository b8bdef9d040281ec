use super::*;
use shared_types::clock::{ClockFlag, clock_busy};
use shared_types::ipc::{IpcSetup, create_node};
use shared_types::motion::{Knot, MotionKind};
use shared_types::services::open_sim_clock;
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

const T_NS: u64 = 2_000_000;

fn ticket(first: u64, last: u64, duration_s: f64) -> MotionTicket {
    MotionTicket {
        first_id: first,
        last_id: last,
        sent_robot_time_ns: 1_000_000_000,
        n_commands: (last - first + 1) as usize,
        duration_s,
    }
}

fn state(t_ns: u64) -> RobotState {
    RobotState {
        robot_time_ns: t_ns,
        result_id: 3,
        result: motion_result::FINISHED,
        ..RobotState::default()
    }
}

fn running(t_ns: u64, id: u64, traj_time_s: f64) -> RobotState {
    RobotState {
        active_id: id,
        result_id: id,
        result: motion_result::RUNNING,
        traj_time_s,
        ..state(t_ns)
    }
}

fn trajectory(q0: [f64; 7], dur_s: f64) -> MotionCommand {
    let mut c = MotionCommand::trajectory(0, 0);
    let mut q1 = q0;
    q1[0] += 0.1;
    c.push_knot(Knot::new(0.0, q0, [0.0; 7])).unwrap();
    c.push_knot(Knot::new(dur_s, q1, [0.0; 7])).unwrap();
    c
}

fn append(dur_s: f64) -> MotionCommand {
    let mut c = MotionCommand::append(0, 0, 0);
    c.push_knot(Knot::new(0.0, [0.1; 7], [0.0; 7])).unwrap();
    c.push_knot(Knot::new(dur_s, [0.2; 7], [0.0; 7])).unwrap();
    c
}

// ---- the status table, row by row (pure: synthetic states) ----

#[test]
fn pending_running_finished_along_a_chain_with_the_servos_trajectory_clock() {
    let mut m = Tracker::new(ticket(10, 11, 2.0), &[1.2, 0.8], None);
    m.observe(&state(1_010_000_000));
    assert_eq!(m.status, MotionStatus::Pending);
    // First seen 0.1 s into the trajectory: it started 0.1 s before that state.
    m.observe(&running(1_200_000_000, 10, 0.1));
    assert_eq!(
        m.status,
        MotionStatus::Running {
            traj_time_s: 0.1,
            started_robot_ns: 1_100_000_000
        }
    );
    // The first part finished at rest, the append is on its way: still running.
    m.observe(&RobotState {
        result: motion_result::FINISHED,
        result_id: 10,
        active_id: 0,
        traj_time_s: 1.2,
        ..state(2_300_000_000)
    });
    assert!(matches!(m.status, MotionStatus::Running { .. }));
    // Time along the whole motion: the append's 0.5 s after the first part's 1.2 s.
    m.observe(&running(2_900_000_000, 11, 0.5));
    assert!(
        matches!(m.status, MotionStatus::Running { traj_time_s, .. } if (traj_time_s - 1.7).abs() < 1e-12)
    );
    m.observe(&RobotState {
        result: motion_result::FINISHED,
        result_id: 11,
        active_id: 0,
        ..state(3_200_000_000)
    });
    assert_eq!(
        m.status,
        MotionStatus::Finished {
            started_robot_ns: 1_100_000_000,
            ended_robot_ns: 3_200_000_000
        }
    );
    assert!(m.status.is_terminal());
    // Terminal is final: a later motion of someone else changes nothing.
    m.observe(&running(3_300_000_000, 99, 0.0));
    assert!(matches!(m.status, MotionStatus::Finished { .. }));
}

#[test]
fn a_motion_seen_only_finished_started_its_nominal_duration_earlier() {
    let mut m = Tracker::new(ticket(10, 10, 0.5), &[0.5], None);
    m.observe(&RobotState {
        result: motion_result::FINISHED,
        result_id: 10,
        ..state(2_000_000_000)
    });
    assert_eq!(
        m.status,
        MotionStatus::Finished {
            started_robot_ns: 1_500_000_000,
            ended_robot_ns: 2_000_000_000
        }
    );
}

#[test]
fn stopping_is_not_terminal_and_stopped_is() {
    let mut m = Tracker::new(ticket(10, 10, 2.0), &[2.0], None);
    m.observe(&running(1_100_000_000, 10, 0.05));
    m.observe(&RobotState {
        result: motion_result::STOPPING,
        stop_cause: stop_cause::HOLD_COMMAND,
        ..running(1_300_000_000, 10, 0.2)
    });
    assert_eq!(
        m.status,
        MotionStatus::Stopping {
            cause: stop_cause::HOLD_COMMAND
        }
    );
    assert!(!m.status.is_terminal());
    m.observe(&RobotState {
        result: motion_result::STOPPED,
        stop_cause: stop_cause::HOLD_COMMAND,
        active_id: 0,
        ..running(1_500_000_000, 10, 0.3)
    });
    assert_eq!(
        m.status,
        MotionStatus::Stopped {
            cause: stop_cause::HOLD_COMMAND
        }
    );
    assert!(m.status.is_terminal());
}

#[test]
fn a_guard_trigger_reports_where_and_is_terminal_only_at_rest() {
    let mut m = Tracker::new(ticket(10, 10, 2.0), &[2.0], None);
    let trig = RobotState {
        guard_triggered: 1,
        guard_tcp_pos_m: [0.5, 0.0, 0.2],
        guard_q_rad: [0.1; 7],
        guard_force_n: 15.5,
        stop_cause: stop_cause::GUARD,
        ..running(1_200_000_000, 10, 0.1)
    };
    m.observe(&RobotState {
        result: motion_result::STOPPING,
        ..trig
    });
    assert_eq!(
        m.status,
        MotionStatus::GuardTriggered {
            tcp_pos_m: [0.5, 0.0, 0.2],
            q_rad: [0.1; 7],
            force_n: 15.5,
            at_rest: false
        }
    );
    assert!(!m.status.is_terminal());
    m.observe(&RobotState {
        result: motion_result::GUARD_TRIGGERED,
        active_id: 0,
        ..trig
    });
    assert!(matches!(
        m.status,
        MotionStatus::GuardTriggered { at_rest: true, force_n, .. } if force_n == 15.5
    ));
    assert!(m.status.is_terminal());
}

#[test]
fn a_rejected_trajectory_is_rejected_with_its_reason() {
    let mut m = Tracker::new(ticket(10, 11, 2.0), &[1.0, 1.0], None);
    m.observe(&RobotState {
        result: motion_result::REJECTED,
        result_id: 10,
        rejected_id: 10,
        reject_reason: RejectReason::DiscontinuousStart.code(),
        ..state(1_100_000_000)
    });
    assert_eq!(
        m.status,
        MotionStatus::Rejected {
            id: 10,
            reason: Some(RejectReason::DiscontinuousStart)
        }
    );
}

#[test]
fn a_trajectory_rejected_while_another_motion_moves_is_rejected_at_once() {
    // The servo leaves result_id on the running motion; only rejected_id names ours.
    let mut m = Tracker::new(ticket(10, 10, 1.0), &[1.0], None);
    m.observe(&RobotState {
        rejected_id: 10,
        reject_reason: RejectReason::StopLatched.code(),
        ..running(1_100_000_000, 7, 0.5)
    });
    assert_eq!(
        m.status,
        MotionStatus::Rejected {
            id: 10,
            reason: Some(RejectReason::StopLatched)
        }
    );
}

#[test]
fn a_rejected_append_is_reported_once_the_chain_is_at_rest() {
    let mut m = Tracker::new(ticket(10, 11, 2.0), &[1.0, 1.0], None);
    m.observe(&RobotState {
        rejected_id: 11,
        reject_reason: RejectReason::AppendMismatch.code(),
        ..running(1_200_000_000, 10, 0.1)
    });
    assert!(
        matches!(m.status, MotionStatus::Running { .. }),
        "{:?}",
        m.status
    );
    // Ends with a non-zero velocity and nothing to continue: braked, starved.
    m.observe(&RobotState {
        result: motion_result::STOPPING,
        stop_cause: stop_cause::STARVED,
        ..running(2_200_000_000, 10, 1.0)
    });
    assert!(!m.status.is_terminal());
    m.observe(&RobotState {
        result: motion_result::STOPPED,
        stop_cause: stop_cause::STARVED,
        rejected_id: 11,
        ..running(2_300_000_000, 10, 1.0)
    });
    assert_eq!(
        m.status,
        MotionStatus::Rejected {
            id: 11,
            reason: Some(RejectReason::AppendMismatch)
        }
    );
}

#[test]
fn aborted_replaced_and_a_restarted_servo_are_terminal() {
    let mut m = Tracker::new(ticket(10, 10, 2.0), &[2.0], None);
    m.observe(&running(1_100_000_000, 10, 0.0));
    m.observe(&RobotState {
        result: motion_result::ABORTED,
        stop_cause: stop_cause::MONITOR_MODE,
        ..running(1_200_000_000, 10, 0.1)
    });
    assert_eq!(
        m.status,
        MotionStatus::Aborted {
            cause: stop_cause::MONITOR_MODE
        }
    );

    let mut m = Tracker::new(ticket(10, 10, 2.0), &[2.0], None);
    m.observe(&running(1_100_000_000, 10, 0.0));
    m.observe(&running(1_200_000_000, 20, 0.0));
    assert_eq!(
        m.status,
        MotionStatus::Stopped {
            cause: stop_cause::REPLACED
        }
    );

    let mut m = Tracker::new(ticket(10, 10, 2.0), &[2.0], None);
    m.observe(&running(1_100_000_000, 10, 0.0));
    m.observe(&RobotState {
        robot_time_ns: 4_000_000,
        ..RobotState::default()
    });
    assert_eq!(
        m.status,
        MotionStatus::Aborted {
            cause: stop_cause::NONE
        }
    );
}

#[test]
fn another_motion_before_ours_started_leaves_ours_pending() {
    let mut m = Tracker::new(ticket(10, 10, 2.0), &[2.0], None);
    m.observe(&running(1_100_000_000, 7, 0.3));
    m.observe(&RobotState {
        result: motion_result::STOPPED,
        ..running(1_200_000_000, 7, 0.4)
    });
    assert_eq!(m.status, MotionStatus::Pending);
}

// ---- the client against a servo played by the test (same thread) ----

struct FakeServo {
    _node: Node<ipc::Service>,
    _state: PubSub<RobotState>,
    _motion: PubSub<MotionCommand>,
    publ: Publisher<ipc::Service, RobotState, ()>,
    sub: Subscriber<ipc::Service, MotionCommand, ()>,
}

impl FakeServo {
    fn new(cfg: &iceoryx2::config::Config) -> Self {
        let node = create_node(cfg, "fake-servo").unwrap();
        let st = open_robot_state(&node).unwrap();
        let mo = open_robot_motion(&node).unwrap();
        let publ = st.publisher_builder().create().unwrap();
        let sub = mo.subscriber_builder().create().unwrap();
        Self {
            _node: node,
            _state: st,
            _motion: mo,
            publ,
            sub,
        }
    }
    fn publish(&self, s: RobotState) {
        self.publ.send_copy(s).unwrap();
    }
    fn commands(&self) -> Vec<MotionCommand> {
        let mut v = Vec::new();
        while let Some(c) = self.sub.receive().unwrap() {
            v.push(*c.payload());
        }
        v
    }
}

fn opts(name: &str) -> MotionClientOptions {
    MotionClientOptions {
        name: name.into(),
        keepalive_hz: 50.0,
        lease_s: 0.3,
        lockstep: false,
    }
}

#[test]
fn from_config_takes_the_supervisor_keys_and_lockstep() {
    let mut cfg = rt_config::Config::default();
    cfg.supervisor.keepalive_hz = 25.0;
    cfg.supervisor.lease_s = 0.2;
    let o = MotionClientOptions::from_config(&cfg, "sup");
    assert_eq!(
        o,
        MotionClientOptions {
            name: "sup".into(),
            keepalive_hz: 25.0,
            lease_s: 0.2,
            lockstep: true
        }
    );
    assert!(!o.lockstep(false).lockstep);
}

#[test]
fn begin_assigns_ids_chains_appends_and_sets_the_lease_and_stamps() {
    let cfg = IpcSetup::unique_for_test("motion_begin").config().unwrap();
    let servo = FakeServo::new(&cfg);
    let node = create_node(&cfg, "client").unwrap();
    let mut c = MotionClient::open(&node, opts("client")).unwrap();
    assert!(matches!(
        c.begin(&[trajectory([0.0; 7], 1.0)]),
        Err(MotionError::NoState)
    ));
    servo.publish(state(5_000_000_000));
    assert_eq!(c.poll().unwrap().robot_time_ns, 5_000_000_000);
    assert!(matches!(
        c.begin(&[append(1.0)]),
        Err(MotionError::BadMotion { .. })
    ));
    assert!(matches!(
        c.begin(&[trajectory([0.0; 7], 1.0), trajectory([0.0; 7], 1.0)]),
        Err(MotionError::BadMotion { .. })
    ));
    assert!(matches!(c.begin(&[]), Err(MotionError::BadMotion { .. })));

    let t = c
        .begin(&[trajectory([0.0; 7], 1.0), append(0.5), append(0.25)])
        .unwrap();
    assert_ne!(t.first_id, 0);
    assert_eq!(t.last_id, t.first_id + 2);
    assert_eq!(t.sent_robot_time_ns, 5_000_000_000);
    assert_eq!(t.duration_s, 1.75);
    let got = servo.commands();
    assert_eq!(got.len(), 3);
    for (i, g) in got.iter().enumerate() {
        assert_eq!(g.id, t.first_id + i as u64);
        assert_eq!(g.valid_until_robot_time_ns, 5_300_000_000, "lease 0.3 s");
        assert_eq!(g.stamp_robot_time_ns, 5_000_000_000);
        assert!(g.stamp_wall_ns > 0);
    }
    assert_eq!(got[0].kind(), Ok(MotionKind::Trajectory));
    assert_eq!(
        got[1].kind(),
        Ok(MotionKind::Append {
            follows_id: t.first_id
        })
    );
    assert_eq!(
        got[2].kind(),
        Ok(MotionKind::Append {
            follows_id: t.first_id + 1
        })
    );
    assert_eq!(c.status(&t), MotionStatus::Pending);
    assert_eq!(c.active_motion(), Some(t.first_id));
    // The next motion's ids follow; a hold is a Hold.
    let t2 = c.begin(&[trajectory([0.0; 7], 1.0)]).unwrap();
    assert!(t2.first_id > t.last_id);
    c.hold().unwrap();
    let got = servo.commands();
    assert_eq!(got.last().unwrap().kind(), Ok(MotionKind::Hold));
    assert!(got.last().unwrap().id > t2.first_id);
}

#[test]
fn keep_alives_follow_robot_time_at_the_rate_and_end_with_the_motion() {
    let cfg = IpcSetup::unique_for_test("motion_keepalive")
        .config()
        .unwrap();
    let servo = FakeServo::new(&cfg);
    let node = create_node(&cfg, "client").unwrap();
    let mut c = MotionClient::open(&node, opts("client")).unwrap();
    let t0 = 1_000_000_000;
    servo.publish(state(t0));
    c.poll();
    let t = c.begin(&[trajectory([0.0; 7], 2.0)]).unwrap();
    servo.commands();
    let mut kas = Vec::new();
    // One second of robot time in 2 ms cycles, the motion running.
    for k in 1..=500u64 {
        let now = t0 + k * T_NS;
        servo.publish(running(now, t.first_id, k as f64 * 0.002));
        c.poll();
        c.keep_alive().unwrap();
        for g in servo.commands() {
            assert_eq!(g.kind(), Ok(MotionKind::KeepAlive { id: t.first_id }));
            assert_eq!(g.valid_until_robot_time_ns, now + 300_000_000);
            assert_eq!(g.stamp_robot_time_ns, now);
            kas.push(now);
        }
    }
    assert_eq!(kas.len(), 50, "50 Hz of robot time");
    assert!(kas.windows(2).all(|w| w[1] - w[0] == 20_000_000));
    assert!(matches!(c.status(&t), MotionStatus::Running { .. }));
    // Robot time standing still (a held clock): no keep-alive falls due.
    for _ in 0..100 {
        c.poll();
        assert!(!c.keep_alive().unwrap());
    }
    // Finished: no more keep-alives, the motion is no longer active.
    let end = t0 + 600 * T_NS;
    servo.publish(RobotState {
        result: motion_result::FINISHED,
        result_id: t.first_id,
        ..state(end)
    });
    c.poll();
    assert!(!c.keep_alive().unwrap());
    assert_eq!(c.active_motion(), None);
    assert!(matches!(
        c.status(&t),
        MotionStatus::Finished { ended_robot_ns, .. } if ended_robot_ns == end
    ));
    servo.publish(running(end + 100 * T_NS, t.first_id, 0.0));
    c.poll();
    assert!(!c.keep_alive().unwrap());
    assert!(servo.commands().is_empty());
    // forget(): a running motion is no longer kept alive.
    let t2 = c.begin(&[trajectory([0.0; 7], 2.0)]).unwrap();
    c.forget();
    servo.publish(running(end + 200 * T_NS, t2.first_id, 0.1));
    c.poll();
    assert!(!c.keep_alive().unwrap());
    assert_eq!(servo.commands().len(), 1, "only the trajectory");
}

#[test]
fn a_client_without_a_servo_reports_no_state_and_times_out() {
    let cfg = IpcSetup::unique_for_test("motion_nostate")
        .config()
        .unwrap();
    let node = create_node(&cfg, "client").unwrap();
    let mut c = MotionClient::open(&node, opts("client")).unwrap();
    assert!(c.poll().is_none());
    assert!(matches!(
        c.tick(Duration::from_millis(5)),
        Err(MotionError::NoState)
    ));
    let e = c
        .wait_until(Duration::from_millis(30), |_| true)
        .unwrap_err();
    assert!(matches!(e, MotionError::Timeout { .. }), "{e}");
    assert!(e.to_string().starts_with("unable to"), "{e}");
}

#[test]
fn a_motion_nobody_subscribes_to_is_not_delivered() {
    let cfg = IpcSetup::unique_for_test("motion_undelivered")
        .config()
        .unwrap();
    let node = create_node(&cfg, "client").unwrap();
    let st = open_robot_state(&node).unwrap();
    let publ = st.publisher_builder().create().unwrap();
    let mut c = MotionClient::open(&node, opts("client")).unwrap();
    publ.send_copy(state(1_000_000)).unwrap();
    c.poll();
    let e = c.begin(&[trajectory([0.0; 7], 1.0)]).unwrap_err();
    assert!(matches!(e, MotionError::NotDelivered { .. }), "{e}");
    assert!(e.to_string().contains("robot/motion"), "{e}");
}

// ---- lockstep: the simulator and the servo played by a thread ----

/// A lockstep simulator + servo: a cycle goes out only while no `sim/clock` participant is busy
/// (`IDLE_FOR n` allows n cycles); a trajectory runs for its duration (appends extend it), expires
/// when its lease runs out (a 3-cycle stop), and keep-alives extend the lease.
fn lockstep_cell(
    prefix: String,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<Vec<MotionCommand>> {
    std::thread::spawn(move || {
        let cfg = IpcSetup::new(&prefix).config().unwrap();
        let node = create_node(&cfg, "fake-cell").unwrap();
        let servo = FakeServo::new(&cfg);
        let clock = open_sim_clock(&node).unwrap();
        let flags = clock.subscriber_builder().create().unwrap();
        let mut reg: HashMap<u64, (ClockFlag, u64)> = HashMap::new();
        let mut s = RobotState {
            period_s: 0.002,
            ..RobotState::default()
        };
        let mut all = Vec::new();
        let (mut chain_end_s, mut valid_until, mut stopping) = (0.0, 0u64, 0u32);
        let mut ids = (0u64, 0u64);
        let mut just_started = false;
        while !stop.load(Ordering::Relaxed) {
            while let Some(f) = flags.receive().unwrap() {
                let f = *f.payload();
                if f.busy == clock_busy::LEAVING {
                    reg.remove(&f.participant_id);
                } else {
                    reg.insert(f.participant_id, (f, f.idle_cycles));
                }
            }
            let busy = reg.values().any(|(f, left)| {
                f.busy == clock_busy::BUSY || (f.busy == clock_busy::IDLE_FOR && *left == 0)
            });
            if busy {
                std::thread::sleep(Duration::from_micros(50));
                continue;
            }
            for (f, left) in reg.values_mut() {
                if f.busy == clock_busy::IDLE_FOR {
                    *left = left.saturating_sub(1);
                }
            }
            // one cycle
            s.cycle += 1;
            s.robot_time_ns += T_NS;
            for c in servo.commands() {
                all.push(c);
                match c.kind() {
                    Ok(MotionKind::Trajectory) => {
                        ids = (c.id, c.id);
                        chain_end_s = c.duration_s();
                        valid_until = c.valid_until_robot_time_ns;
                        s.traj_time_s = 0.0;
                        just_started = true;
                        s.result = motion_result::RUNNING;
                        s.result_id = c.id;
                        s.active_id = c.id;
                    }
                    Ok(MotionKind::Append { .. }) => {
                        ids.1 = c.id;
                        chain_end_s += c.duration_s();
                        valid_until = valid_until.max(c.valid_until_robot_time_ns);
                    }
                    Ok(MotionKind::KeepAlive { id }) if id >= ids.0 && id <= ids.1 => {
                        valid_until = valid_until.max(c.valid_until_robot_time_ns);
                    }
                    _ => {}
                }
            }
            match s.result {
                motion_result::RUNNING => {
                    if !just_started {
                        s.traj_time_s += 0.002;
                    }
                    just_started = false;
                    if s.robot_time_ns > valid_until {
                        s.result = motion_result::STOPPING;
                        s.stop_cause = stop_cause::EXPIRED;
                        stopping = 3;
                    } else if s.traj_time_s >= chain_end_s - 1e-9 {
                        s.result = motion_result::FINISHED;
                        s.result_id = ids.1;
                        s.active_id = 0;
                    }
                }
                motion_result::STOPPING => {
                    stopping -= 1;
                    if stopping == 0 {
                        s.result = motion_result::STOPPED;
                        s.active_id = 0;
                    }
                }
                _ => {}
            }
            servo.publish(s);
        }
        all
    })
}

/// The cell sees the client's registration only with its next flag (the first tick's) and runs
/// freely until then: a few ticks, then drain what it sent meanwhile.
fn settle(c: &mut MotionClient) {
    c.wait_until(Duration::from_secs(20), |_| true).unwrap();
    for _ in 0..3 {
        c.tick(Duration::from_secs(5)).unwrap();
    }
    std::thread::sleep(Duration::from_millis(20));
    c.poll();
}

#[test]
fn lockstep_ticks_advance_robot_time_one_cycle_each_and_hold_it_between() {
    let setup = IpcSetup::unique_for_test("motion_lockstep");
    let cfg = setup.config().unwrap();
    let node = create_node(&cfg, "client").unwrap();
    // Registered busy before the cell starts: no cycle goes out unobserved.
    let mut c = MotionClient::open(&node, opts("client").lockstep(true)).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let cell = lockstep_cell(setup.prefix.clone(), stop.clone());
    settle(&mut c);
    let mut t = c.latest().unwrap().robot_time_ns;
    for _ in 0..50 {
        let tick = c.tick(Duration::from_secs(5)).unwrap();
        assert!(tick.fresh);
        assert_eq!(
            tick.state.robot_time_ns,
            t + T_NS,
            "exactly one cycle per tick"
        );
        assert_eq!(c.received().len(), 1);
        t = tick.state.robot_time_ns;
    }
    // Held between ticks: no state arrives however long the owner thinks.
    std::thread::sleep(Duration::from_millis(30));
    assert_eq!(c.poll().unwrap().robot_time_ns, t);
    assert!(c.received().is_empty());
    // Released, robot time runs without ticks; held again, it stops.
    c.release_clock();
    let deadline = Instant::now() + Duration::from_secs(10);
    while c.poll().unwrap().robot_time_ns < t + 20 * T_NS {
        assert!(Instant::now() < deadline, "robot time runs while released");
        std::thread::sleep(Duration::from_millis(1));
    }
    c.hold_clock();
    std::thread::sleep(Duration::from_millis(20));
    let held = c.poll().unwrap().robot_time_ns;
    std::thread::sleep(Duration::from_millis(30));
    assert_eq!(c.poll().unwrap().robot_time_ns, held);
    stop.store(true, Ordering::Relaxed);
    cell.join().unwrap();
}

#[test]
fn execute_blocking_runs_a_chain_to_its_end_kept_alive_with_the_short_lease() {
    let setup = IpcSetup::unique_for_test("motion_execute");
    let cfg = setup.config().unwrap();
    let node = create_node(&cfg, "client").unwrap();
    let mut c = MotionClient::open(&node, opts("client").lockstep(true)).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let cell = lockstep_cell(setup.prefix.clone(), stop.clone());
    settle(&mut c);
    // 1.5 s of motion with a 0.3 s lease: only the keep-alives let it finish.
    let mut seen = Vec::new();
    let end = c
        .execute_blocking(
            &[trajectory([0.0; 7], 1.0), append(0.5)],
            Duration::from_secs(60),
            |s| seen.push(s.robot_time_ns),
        )
        .unwrap();
    assert!(
        matches!(end.status, MotionStatus::Finished { .. }),
        "{:?}",
        end.status
    );
    assert_eq!(end.ended_robot_ns, end.end_state.robot_time_ns);
    assert!(end.started_robot_ns > end.sent_robot_ns);
    assert!(
        (end.duration_s() - 1.5).abs() < 0.01,
        "{} s",
        end.duration_s()
    );
    assert!(seen.windows(2).all(|w| w[1] == w[0] + T_NS), "every state");
    assert_eq!(*seen.last().unwrap(), end.ended_robot_ns);
    assert!(c.keepalives_sent() >= 70, "{}", c.keepalives_sent());

    // Forgotten mid-way, the motion expires within the lease.
    let t = c.begin(&[trajectory([0.0; 7], 2.0)]).unwrap();
    let sent = c.robot_time_ns();
    for _ in 0..100 {
        c.tick(Duration::from_secs(5)).unwrap();
    }
    assert!(matches!(c.status(&t), MotionStatus::Running { .. }));
    c.forget();
    let s = c
        .wait_until(Duration::from_secs(20), |s| {
            s.result == motion_result::STOPPED
        })
        .unwrap();
    assert_eq!(
        c.status(&t),
        MotionStatus::Stopped {
            cause: stop_cause::EXPIRED
        }
    );
    let forgot_at = sent + 100 * T_NS;
    assert!(s.robot_time_ns <= forgot_at + 300_000_000 + 10 * T_NS);
    stop.store(true, Ordering::Relaxed);
    let cmds = cell.join().unwrap();
    // Every keep-alive named a command of a running motion and carried the lease.
    assert!(cmds.iter().any(|k| k.kind == kind_code::KEEP_ALIVE));
    for k in cmds.iter().filter(|k| k.kind == kind_code::KEEP_ALIVE) {
        assert_eq!(
            k.valid_until_robot_time_ns - k.stamp_robot_time_ns,
            300_000_000
        );
    }
}
