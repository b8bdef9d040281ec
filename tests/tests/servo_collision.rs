//! Contact monitoring on every motion (issue 13 §1), end to end: `fri-servo` against
//! `robot-sim run --clock lockstep` with an obstacle that appears on a fast transfer
//! (`--obstacle-on-transfer`) and the person's hand reaching into the handover approach
//! (`--hand-at-handover`). The servo stops smoothly with `COLLISION`, and the largest contact
//! force — robot-sim's truth, not the servo's estimate — stays below
//! `servo.collision_force_n` + 20 %.

mod support;

use shared_types::kinematics::{JOINTS, JointVector, Lbr4};
use shared_types::state::{RobotState, collision_kind, fault, motion_result, stop_cause};
use shared_types::trajectory::RejectReason;
use std::time::Duration;
use support::{peak_decel_ratio, tcp_line, towards};
use tidyarm_tests::config_path;
use tidyarm_tests::sim_rig::SimRig;

const WAIT: Duration = Duration::from_secs(120);

/// What a collision run yields.
struct Hit {
    /// The motion's last state.
    end: RobotState,
    /// Every state of the motion.
    states: Vec<RobotState>,
    /// The simulator's report of the intruder.
    report: serde_json::Value,
    /// Where the arm came to rest, by the simulator's truth.
    rest_q: JointVector,
}

/// Runs `line(q0)` on a rig started with `sim_args`; the motion, the simulator's report of the
/// intruder `name` and where the arm came to rest.
fn collide(
    tag: &str,
    sim_args: &[&str],
    name: &str,
    line: impl FnOnce(&Lbr4, u64, [f64; 7]) -> shared_types::motion::MotionCommand,
) -> Hit {
    let cfg = rt_config::Config::load(config_path()).unwrap();
    let kin = Lbr4::new(cfg.cell.t_flange_tool.isometry());
    let mut r = SimRig::start_with(tag, None, sim_args).unwrap();
    let s0 = r.tick().unwrap();
    let id = r.id();
    let from = r.states.len();
    let s = r.send_and_wait(line(&kin, id, s0.q_cmd_rad));
    assert_eq!(s.reject_reason, 0, "{:?}", s.reject_reason());
    let end = r
        .wait(WAIT, |s| {
            s.result_id == id && !s.is_moving() && s.result != motion_result::RUNNING
        })
        .expect("the motion ends");
    let states = r.states[from..].to_vec();
    // nothing moves again until AckFaults
    let id2 = r.id();
    let again = r.send_and_wait(fri_servo::peer::rest_to_rest(
        id2,
        end.q_cmd_rad,
        0.05,
        1.0,
        u64::MAX,
    ));
    assert_eq!(
        again.reject_reason(),
        Some(RejectReason::FaultLatched),
        "after {} {} (faults {:#x})",
        end.result_name(),
        end.stop_cause_name(),
        end.faults
    );
    // at rest by the simulator's truth, then stopped
    r.wait(WAIT, |x| x.robot_time_ns > end.robot_time_ns + 300_000_000)
        .unwrap();
    let (servo, sim) = r.stop();
    let q: Vec<f64> = serde_json::from_value(sim["final_q_rad"].clone()).unwrap();
    assert_eq!(servo["allocations_in_cycle"], 0);
    assert_eq!(sim["limit_violations"], 0, "a smooth stop for the KRC");
    let report = sim["contacts"]
        .as_array()
        .expect("contacts in the simulator's stats")
        .iter()
        .find(|c| c["name"] == name)
        .cloned()
        .unwrap_or_else(|| panic!("no {name} in {}", sim["contacts"]));
    Hit {
        end,
        states,
        report,
        rest_q: std::array::from_fn(|i| q[i]),
    }
}

fn assert_collision_stop(cfg: &rt_config::Config, hit: &Hit) {
    let Hit {
        end,
        states,
        report,
        rest_q,
    } = hit;
    assert_eq!(
        (end.result, end.stop_cause),
        (motion_result::STOPPED, stop_cause::COLLISION),
        "{} {}",
        end.result_name(),
        end.stop_cause_name()
    );
    assert_ne!(end.faults & fault::COLLISION, 0);
    assert_eq!(end.collision_kind, collision_kind::TCP_FORCE);
    let limit = cfg.servo.collision_force_n;
    let peak = report["peak_force_n"].as_f64().unwrap();
    eprintln!(
        "{}: servo tripped at {:.1} N, simulator's peak contact force {peak:.1} N (limit {limit} N + 20 %)",
        report["name"], end.collision_value
    );
    assert!(report["appeared_at_s"].is_number(), "{report}");
    assert!(end.collision_value >= limit);
    assert!(peak < 1.2 * limit, "peak {peak} N");
    let moving_fast = states.iter().map(|s| s.tcp_speed_mps).fold(0.0, f64::max);
    assert!(moving_fast > 0.15, "hit at speed: {moving_fast} m/s");
    let guard_decel = cfg
        .limits
        .qdd_max_radps2
        .map(|a| a * cfg.servo.guard_decel_fraction);
    let ratio = peak_decel_ratio(states, &guard_decel);
    assert!(
        ratio <= 1.05,
        "peak deceleration {ratio} × the guard stop limit"
    );
    // the stop: from the cycle that tripped to where the arm came to rest (simulator's truth)
    let trip = states
        .iter()
        .position(|s| s.faults & fault::COLLISION != 0)
        .expect("a state with the fault");
    let at_trip = &states[trip];
    let still = states[trip..]
        .iter()
        .position(|s| !s.is_moving())
        .expect("comes to rest");
    let kin = Lbr4::new(cfg.cell.t_flange_tool.isometry());
    let rest = kin.fk_tool(rest_q).translation.vector;
    let stop_m = (rest - nalgebra::Vector3::from(end.collision_tcp_pos_m)).norm();
    // a synchronised stop at the guard deceleration covers v·t_stop/2; the contact pushes the
    // compliant arm back, so the truth may be shorter, never much longer
    let t_stop = (0..JOINTS)
        .map(|j| at_trip.qd_cmd_radps[j].abs() / guard_decel[j])
        .fold(0.0, f64::max);
    let bound = 0.5 * at_trip.tcp_speed_mps * t_stop + 0.002;
    eprintln!(
        "{}: tripped at {:.3} m/s; standstill {} cycles after the trip; stop distance {:.4} m \
         (bound {:.4} m); first contact → peak force {:.0} ms (simulator)",
        report["name"],
        at_trip.tcp_speed_mps,
        still,
        stop_m,
        bound,
        (report["peak_at_s"].as_f64().unwrap() - report["first_contact_s"].as_f64().unwrap()) * 1e3
    );
    assert!(stop_m <= bound, "stopped {stop_m} m after the trip");
}

#[test]
fn servo_collision_obstacle_on_a_transfer_stops_below_the_limit() {
    let cfg = rt_config::Config::load(config_path()).unwrap();
    let hit = collide(
        "coll_obstacle",
        &["--obstacle-on-transfer"],
        "obstacle_on_transfer",
        |kin, id, q0| tcp_line(kin, id, q0, [0.0, -1.0, 0.0], 0.22, 0.35),
    );
    assert_collision_stop(&cfg, &hit);
}

#[test]
fn servo_collision_hand_in_the_handover_approach_stops_below_the_limit() {
    let cfg = rt_config::Config::load(config_path()).unwrap();
    let handover = cfg.cell.t_base_handover.isometry().translation.vector;
    let hit = collide(
        "coll_hand",
        &["--hand-at-handover"],
        "hand_at_handover",
        |kin, id, q0| {
            let tcp = kin.fk_tool(&q0).translation.vector;
            let (dir, dist) = towards([tcp.x, tcp.y, tcp.z], [handover.x, handover.y, handover.z]);
            tcp_line(kin, id, q0, dir, 0.22, dist)
        },
    );
    assert_collision_stop(&cfg, &hit);
}
