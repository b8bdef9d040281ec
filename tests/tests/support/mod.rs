//! Helpers shared by the servo hardening tests (`servo_input.rs`, `servo_collision.rs`).

#![allow(dead_code)] // each test file uses a part

use nalgebra::{Matrix6, Vector6};
use shared_types::kinematics::{JOINTS, JointVector, Lbr4};
use shared_types::motion::{Knot, MotionCommand};
use shared_types::state::RobotState;

/// Joint velocity that moves the TCP at `v` (base frame) with the orientation kept (damped
/// least squares on the geometric Jacobian).
fn joint_velocity(kin: &Lbr4, q: &JointVector, v: [f64; 3]) -> JointVector {
    let j = kin.jacobian_tool(q);
    let jjt: Matrix6<f64> = j * j.transpose() + Matrix6::identity() * 1e-6;
    let dq = j.transpose()
        * jjt.try_inverse().expect("J·Jᵀ + λI is invertible")
        * Vector6::new(v[0], v[1], v[2], 0.0, 0.0, 0.0);
    std::array::from_fn(|i| dq[i])
}

/// A straight TCP line from `q0` along the unit vector `dir` over `dist` m with a trapezoidal
/// speed profile (0.3 s ramps, cruise at `speed`), orientation kept; rest at both ends.
pub fn tcp_line(
    kin: &Lbr4,
    id: u64,
    q0: JointVector,
    dir: [f64; 3],
    speed: f64,
    dist: f64,
) -> MotionCommand {
    let ramp = 0.3;
    let cruise = (dist - speed * ramp).max(0.0) / speed;
    let total = 2.0 * ramp + cruise;
    let v_at = |t: f64| {
        if t < ramp {
            speed * t / ramp
        } else if t < ramp + cruise {
            speed
        } else {
            (speed * (total - t) / ramp).max(0.0)
        }
    };
    let dt_knot = 0.04;
    let sub = 20;
    let mut c = MotionCommand::trajectory(id, u64::MAX);
    let mut q = q0;
    let mut t = 0.0;
    c.push_knot(Knot::new(0.0, q, [0.0; JOINTS])).unwrap();
    let n = (total / dt_knot).ceil() as usize;
    let dt_knot = total / n as f64;
    for k in 1..=n {
        for _ in 0..sub {
            let h = dt_knot / sub as f64;
            let v = v_at(t + 0.5 * h);
            let qd = joint_velocity(kin, &q, dir.map(|d| d * v));
            for i in 0..JOINTS {
                q[i] += qd[i] * h;
            }
            t += h;
        }
        let qd = if k == n {
            [0.0; JOINTS]
        } else {
            joint_velocity(kin, &q, dir.map(|d| d * v_at(t)))
        };
        c.push_knot(Knot::new(k as f64 * dt_knot, q, qd)).unwrap();
    }
    c
}

/// Unit vector from `a` to `b` and the distance.
pub fn towards(a: [f64; 3], b: [f64; 3]) -> ([f64; 3], f64) {
    let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    (d.map(|x| x / n), n)
}

/// Largest per-joint change of the commanded velocity between consecutive cycles, as a share of
/// `limit_radps2` (only pairs of states one cycle apart count).
pub fn peak_decel_ratio(states: &[RobotState], limit_radps2: &JointVector) -> f64 {
    states
        .windows(2)
        .filter(|w| w[1].cycle == w[0].cycle + 1)
        .flat_map(|w| {
            (0..JOINTS).map(move |j| {
                ((w[1].qd_cmd_radps[j] - w[0].qd_cmd_radps[j]) / w[1].period_s).abs()
                    / limit_radps2[j]
            })
        })
        .fold(0.0, f64::max)
}

/// `[sim.faults] events = [...]` as a config edit (TOML inline tables).
pub fn events(list: &[&str]) -> String {
    format!("[{}]", list.join(", "))
}
