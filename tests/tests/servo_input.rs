//! The servo's input fails closed and its FRI link holds (issue 13 §1), with real processes:
//! `fri-servo` against `robot-sim run --clock lockstep` with `[[sim.faults.events]]` mid-motion
//! (NaN fields, monitor mode, drives off, a foreign source port, a sequence reset), and against
//! the in-test KRC (a foreign port, the bind address, a period that does not match, commands lost
//! on `robot/motion`).

mod support;

use fri_servo::peer::rest_to_rest;
use fri_servo::testkit::FakeKrc;
use rt_config::KrlConvention;
use shared_types::kinematics::{JointVector, Lbr4};
use shared_types::motion::{ForceGuard, MotionCommand, guard_axis, guard_frame};
use shared_types::state::{RobotState, fault, motion_result, msr_field, servo_mode, stop_cause};
use std::net::SocketAddr;
use std::time::Duration;
use support::{events, peak_decel_ratio, tcp_line};
use tidyarm_client::motion::{MotionClient, MotionClientOptions};
use tidyarm_tests::servo_rig::{ServoRig, start_servo};
use tidyarm_tests::sim_rig::SimRig;
use tidyarm_tests::{config_path, config_variant, temp_path, unique_prefix};

const WAIT: Duration = Duration::from_secs(90);

fn config() -> rt_config::Config {
    rt_config::Config::load(config_path()).unwrap()
}

fn stop_decel(cfg: &rt_config::Config) -> JointVector {
    cfg.limits
        .qdd_max_radps2
        .map(|a| a * cfg.servo.stop_decel_fraction)
}

/// A SimRig whose simulated KRC has these `[[sim.faults.events]]`.
fn rig_with_events(tag: &str, list: &[&str]) -> SimRig {
    let ev = events(list);
    let cfg = config_variant(tag, &[("sim.faults", "events", &ev)]);
    SimRig::start(tag, Some(cfg)).unwrap()
}

/// Sends a 2 s rest-to-rest move of 0.3 rad and waits until it ended; returns its last state
/// and every state of the motion.
fn run_move(r: &mut SimRig) -> (RobotState, Vec<RobotState>) {
    let s0 = r.tick().unwrap();
    let id = r.id();
    let from = r.states.len();
    r.send_and_wait(rest_to_rest(id, s0.q_cmd_rad, 0.3, 2.0, u64::MAX));
    let end = r
        .wait(WAIT, |s| {
            s.result_id == id && !s.is_moving() && s.result != motion_result::RUNNING
        })
        .expect("the motion ends");
    (end, r.states[from..].to_vec())
}

fn finite(s: &RobotState) -> bool {
    s.q_msr_rad
        .iter()
        .chain(&s.q_cmd_rad)
        .chain(&s.qd_cmd_radps)
        .chain(&s.ext_force_base_n)
        .chain(&s.tcp_msr_pose)
        .all(|v| v.is_finite())
}

/// After a fault: the servo commands again once the KRC allows it, and a new motion finishes.
fn recovers(r: &mut SimRig) {
    r.wait(WAIT, |s| {
        s.servo_mode == servo_mode::COMMAND && !s.is_moving()
    })
    .expect("back in command mode");
    let (end, _) = run_move(r);
    assert_eq!(
        end.result,
        motion_result::FINISHED,
        "{}",
        end.stop_cause_name()
    );
}

#[test]
fn servo_input_nan_force_mid_motion_stops_smoothly_with_bad_msr() {
    let cfg = config();
    let mut r = rig_with_events(
        "in_nan_force",
        &[r#"{ fault = "nan", at = 150, cycles = 40, field = "est_ext_tcp_ft" }"#],
    );
    let (end, states) = run_move(&mut r);
    assert_eq!(
        (end.result, end.stop_cause),
        (motion_result::STOPPED, stop_cause::BAD_MSR),
        "{} {}",
        end.result_name(),
        end.stop_cause_name()
    );
    assert_ne!(end.faults & fault::BAD_MSR, 0);
    assert_eq!(end.faults & fault::SAFETY_CLAMP, 0);
    assert_eq!(end.bad_msr_field, msr_field::EST_EXT_TCP_FT);
    assert!(end.progress < 0.95, "stopped short: {}", end.progress);
    let r_dec = peak_decel_ratio(&states, &stop_decel(&cfg));
    assert!(r_dec <= 1.05, "peak deceleration {r_dec} × the stop limit");
    assert!(states.iter().all(finite), "no NaN reaches robot/state");
    // a trajectory is refused until AckFaults
    let id = r.id();
    let s = r.send_and_wait(rest_to_rest(id, end.q_cmd_rad, 0.1, 1.0, u64::MAX));
    assert_eq!(
        s.reject_reason(),
        Some(shared_types::trajectory::RejectReason::FaultLatched)
    );
    let (servo, sim) = r.stop();
    assert!(servo["bad_msrs"].as_u64().unwrap() >= 40, "{servo}");
    assert_eq!(servo["allocations_in_cycle"], 0);
    assert_eq!(sim["limit_violations"], 0, "the KRC saw a smooth stop");
}

#[test]
fn servo_input_nan_force_during_a_guarded_descent_trips_the_guard_within_the_overtravel() {
    let cfg = config();
    let kin = Lbr4::new(cfg.cell.t_flange_tool.isometry());
    let mut r = rig_with_events(
        "in_nan_guard",
        &[r#"{ fault = "nan", at = 100, cycles = 20, field = "est_ext_tcp_ft" }"#],
    );
    let s0 = r.tick().unwrap();
    let id = r.id();
    let down = tcp_line(
        &kin,
        id,
        s0.q_cmd_rad,
        [0.0, 0.0, -1.0],
        cfg.motion.guarded_speed_mps,
        0.15,
    )
    .with_guard(ForceGuard::new(
        guard_axis::NORM,
        guard_frame::BASE,
        cfg.motion.guard_force_n,
    ));
    let s = r.send_and_wait(down);
    assert_eq!(s.reject_reason, 0, "{:?}", s.reject_reason());
    let end = r
        .wait(WAIT, |s| {
            s.result_id == id && !s.is_moving() && s.result != motion_result::RUNNING
        })
        .expect("ends");
    assert_eq!(
        (end.result, end.stop_cause, end.guard_triggered),
        (motion_result::GUARD_TRIGGERED, stop_cause::GUARD, 1)
    );
    assert_eq!(
        end.faults & (fault::GUARD | fault::BAD_MSR),
        fault::GUARD | fault::BAD_MSR
    );
    assert!(end.guard_force_n.is_nan(), "{}", end.guard_force_n);
    // where the arm came to rest, by the simulator's truth
    r.wait(WAIT, |x| x.robot_time_ns > end.robot_time_ns + 300_000_000)
        .unwrap();
    let (_, sim) = r.stop();
    let q: Vec<f64> = serde_json::from_value(sim["final_q_rad"].clone()).unwrap();
    let q: JointVector = std::array::from_fn(|i| q[i]);
    let rest = kin.fk_tool(&q).translation.vector;
    let trig = nalgebra::Vector3::from(end.guard_tcp_pos_m);
    let overtravel = (rest - trig).norm();
    eprintln!("NaN guard trip: came to rest {overtravel:.4} m from the trigger");
    assert!(
        overtravel < cfg.motion.guarded_overtravel_m,
        "{overtravel} m beyond the trigger (bound {} m)",
        cfg.motion.guarded_overtravel_m
    );
}

#[test]
fn servo_input_monitor_mode_mid_motion_mirrors_at_once_then_recovers() {
    let mut r = rig_with_events("in_monitor", &[r#"{ fault = "monitor_mode", at = 300 }"#]);
    let (end, _) = run_move(&mut r);
    assert_eq!(
        (end.result, end.stop_cause),
        (motion_result::ABORTED, stop_cause::MONITOR_MODE),
        "{} {}",
        end.result_name(),
        end.stop_cause_name()
    );
    assert_ne!(end.faults & fault::COMMAND_MODE_LOST, 0);
    recovers(&mut r);
    let (servo, sim) = r.stop();
    assert_eq!(servo["allocations_in_cycle"], 0);
    let drops: Vec<&str> = sim["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["event"] == "cmd_to_mon")
        .filter_map(|e| e["detail"]["reason"].as_str())
        .collect();
    assert!(drops.contains(&"injected_monitor_mode"), "{drops:?}");
    assert_eq!(sim["limit_violations"], 0);
}

#[test]
fn servo_input_drives_off_mid_motion_mirrors_at_once_then_recovers() {
    let mut r = rig_with_events(
        "in_drives",
        &[r#"{ fault = "drives_off", at = 300, cycles = 250 }"#],
    );
    let (end, _) = run_move(&mut r);
    assert_eq!(
        (end.result, end.stop_cause),
        (motion_result::ABORTED, stop_cause::DRIVES_OFF),
        "{} {}",
        end.result_name(),
        end.stop_cause_name()
    );
    assert_ne!(end.faults & fault::DRIVES, 0);
    let off = r
        .wait(WAIT, |s| s.drives_power == 0)
        .expect("drives off seen");
    assert_eq!(off.servo_mode, servo_mode::MIRROR);
    recovers(&mut r);
    let (_, sim) = r.stop();
    assert_eq!(sim["limit_violations"], 0);
}

#[test]
fn servo_input_foreign_source_port_is_ignored_and_never_answered() {
    let mut r = rig_with_events(
        "in_foreign_port",
        &[r#"{ fault = "foreign_port", at = 50, cycles = 400 }"#],
    );
    let (end, _) = run_move(&mut r);
    assert_eq!(
        end.result,
        motion_result::FINISHED,
        "{}",
        end.stop_cause_name()
    );
    let (servo, sim) = r.stop();
    let sent = sim["impostor_sent"].as_u64().unwrap();
    assert!(sent >= 400, "{sim}");
    assert_eq!(sim["impostor_answers"], 0, "nothing went to the impostor");
    assert!(
        servo["foreign_port_datagrams"].as_u64().unwrap() >= sent,
        "{servo}"
    );
    assert_eq!(servo["fri_sessions"], 1);
    assert!(sim["missed_answers"].as_u64().unwrap_or(99) <= 1, "{sim}");
}

#[test]
fn servo_input_sequence_reset_is_detected_within_three_msrs() {
    let mut r = rig_with_events(
        "in_seq_reset",
        &[r#"{ fault = "sequence_reset", at = 300, seq_back = 500 }"#],
    );
    let (end, _) = run_move(&mut r);
    assert_eq!(
        (end.result, end.stop_cause),
        (motion_result::ABORTED, stop_cause::SEQUENCE_RESET),
        "{} {}",
        end.result_name(),
        end.stop_cause_name()
    );
    assert_eq!(end.stats.sequence_resets, 1);
    assert!(
        end.stats.stale_msrs <= 2,
        "the new count was answered from its third MSR on: {} stale",
        end.stats.stale_msrs
    );
    recovers(&mut r);
    let (servo, sim) = r.stop();
    assert_eq!(servo["sequence_resets"], 1);
    assert!(
        sim["events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["event"] == "sequence_reset"),
        "{sim}"
    );
}

#[test]
fn servo_input_a_foreign_port_on_the_controller_address_gets_no_answer() {
    let mut r = ServoRig::start("in_port_fake", None, KrlConvention::Stanford).unwrap();
    let mut impostor = FakeKrc::new(
        "127.0.0.1".parse().unwrap(),
        r.port,
        0.002,
        KrlConvention::Stanford,
    )
    .unwrap();
    assert_ne!(impostor.local_addr().unwrap(), r.krc.local_addr().unwrap());
    impostor.set_answer_timeout(Duration::from_millis(30));
    for _ in 0..5 {
        assert!(impostor.step().is_none(), "no answer to another port");
        assert!(r.step().is_some(), "the session's port is still answered");
    }
    let s = r
        .wait_state(500, |s| s.stats.foreign_datagrams >= 5)
        .expect("counted");
    assert_eq!(
        (s.servo_mode, s.stats.fri_sessions),
        (servo_mode::COMMAND, 1)
    );
    let stats = r.stop();
    assert!(
        stats["foreign_port_datagrams"].as_u64().unwrap() >= 5,
        "{stats}"
    );
}

#[test]
fn servo_input_binds_fri_bind_addr_only() {
    let mut r = ServoRig::start("in_bind", None, KrlConvention::Stanford).unwrap();
    // another loopback address of this host: a socket bound to 0.0.0.0 would get this
    let mut other = FakeKrc::new(
        "127.0.0.1".parse().unwrap(),
        r.port,
        0.002,
        KrlConvention::Stanford,
    )
    .unwrap();
    other.set_servo_addr(SocketAddr::from(([127, 0, 0, 2], r.port)));
    other.set_answer_timeout(Duration::from_millis(30));
    let before = r.wait_state(100, |_| true).unwrap().stats.foreign_datagrams;
    for _ in 0..5 {
        assert!(other.step().is_none());
        assert!(r.step().is_some());
    }
    let s = r.wait_state(50, |_| true).unwrap();
    assert_eq!(
        s.stats.foreign_datagrams, before,
        "datagrams to 127.0.0.2 never reach the servo"
    );
    let stats = r.stop();
    assert_eq!(stats["bind_addr"], "127.0.0.1");
}

#[test]
fn servo_input_a_period_off_by_more_than_ten_percent_is_never_commanded() {
    let prefix = unique_prefix("in_period");
    let stats = temp_path(&format!("{prefix}s.json"));
    let (mut servo, port) = start_servo(&prefix, &config_path(), &stats, 0).unwrap();
    // config period 2 ms; this KRC says 2.5 ms
    let mut k = FakeKrc::new(
        "127.0.0.1".parse().unwrap(),
        port,
        0.0025,
        KrlConvention::Stanford,
    )
    .unwrap();
    let q0 = k.q;
    for _ in 0..300 {
        assert!(k.step().is_some(), "answered (mirrored)");
    }
    // (the KRC may grant command mode: the servo only mirrors its own command back)
    let moved = (0..q0.len())
        .map(|j| (k.q[j] - q0[j]).abs())
        .fold(0.0, f64::max);
    assert!(moved < 1e-6, "nothing moved: {moved} rad");
    unsafe { libc::kill(servo.pid() as libc::pid_t, libc::SIGTERM) };
    for _ in 0..3000 {
        if !servo.running() {
            break;
        }
        k.step();
    }
    assert!(servo.terminate(Duration::from_secs(5)));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(stats).unwrap()).unwrap();
    assert_eq!(j["command_cycles"], 0, "{j}");
    assert!(j["bad_msrs"].as_u64().unwrap() >= 300, "{j}");
}

#[test]
fn servo_input_commands_lost_on_robot_motion_are_counted_per_publisher() {
    let mut r = ServoRig::start("in_drops", None, KrlConvention::Stanford).unwrap();
    let before = r.wait_state(100, |_| true).unwrap();
    // a burst while the KRC is silent: the servo's ring (8) and queue (16) fill, the rest is
    // discarded at the publisher
    const N: u64 = 200;
    for _ in 0..N {
        let id = r.id();
        r.motion
            .send_raw(&MotionCommand::keep_alive(id, 1, 0))
            .unwrap();
    }
    let received = |s: &RobotState| s.stats.commands_received - before.stats.commands_received;
    // the queue drains; what was discarded at the end of the burst is a gap only once the next
    // command of the same publisher arrives
    r.wait_state(2000, |s| received(s) > 0)
        .expect("the queue drains");
    for _ in 0..200 {
        r.step();
    }
    let id = r.id();
    r.motion
        .send_raw(&MotionCommand::keep_alive(id, 1, 0))
        .unwrap();
    let sent = N + 1; // the burst and the marker
    let s = r
        .wait_state(20_000, |s| received(s) + s.stats.motion_drops >= sent)
        .expect("every command consumed or counted lost");
    assert_eq!(received(&s) + s.stats.motion_drops, sent);
    assert!(s.stats.motion_drops > 0, "the burst overflowed the queue");
    // a second sender (a restarted supervisor: a new publisher, its own numbering) is no gap
    let ipc = shared_types::ipc::IpcSetup::new(&r.prefix)
        .config()
        .unwrap();
    let node = shared_types::ipc::create_node(&ipc, "in-drops-2").unwrap();
    let cfg = config();
    let mut second = MotionClient::open(
        &node,
        MotionClientOptions::from_config(&cfg, "in-drops-2").lockstep(false),
    )
    .unwrap();
    let drops = s.stats.motion_drops;
    for _ in 0..3 {
        let id = second.next_id();
        second
            .send_raw(&MotionCommand::keep_alive(id, 1, 0))
            .unwrap();
        let id = r.id();
        r.motion
            .send_raw(&MotionCommand::keep_alive(id, 1, 0))
            .unwrap();
        for _ in 0..20 {
            r.step();
        }
    }
    let s = r
        .wait_state(2000, |s| received(s) >= sent - drops + 6)
        .expect("consumed");
    assert_eq!(s.stats.motion_drops, drops, "no gap from the second sender");
    let stats = r.stop();
    assert_eq!(stats["motion_drops"].as_u64().unwrap(), drops);
}
