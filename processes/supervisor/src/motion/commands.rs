//! Planned joint knots → `robot/motion` commands (DESIGN.md §4.1): one `Trajectory`, then
//! `Append`s (each starting at the previous command's last knot) when the knots exceed one
//! command's capacity, every one checked with `shared_types::trajectory::validate_shape`
//! before it may be sent. Keep-alives are the motion client's (`tidyarm_client::motion`).

use shared_types::kinematics::Lbr4;
use shared_types::motion::{ForceGuard, Knot, MAX_KNOTS, MotionCommand};
use shared_types::trajectory::{Rejection, TrajectoryLimits, validate_shape};

/// Splits `knots` (times from the motion start) into a `Trajectory` and `Append`s.
/// Ids are `first_id, first_id + 1, …`; every command carries `guard` (if any).
pub fn to_commands(
    knots: &[Knot],
    first_id: u64,
    valid_until_robot_time_ns: u64,
    guard: Option<ForceGuard>,
) -> Vec<MotionCommand> {
    let mut out = Vec::new();
    if knots.len() < 2 {
        return out;
    }
    let mut start = 0;
    let mut id = first_id;
    while start < knots.len() - 1 {
        let end = (start + MAX_KNOTS).min(knots.len());
        let mut cmd = if out.is_empty() {
            MotionCommand::trajectory(id, valid_until_robot_time_ns)
        } else {
            MotionCommand::append(id, id - 1, valid_until_robot_time_ns)
        };
        cmd.has_qdd = 1;
        if let Some(g) = guard {
            cmd = cmd.with_guard(g);
        }
        let t0 = knots[start].t_s;
        for k in &knots[start..end] {
            let mut k = *k;
            k.t_s -= t0;
            cmd.push_knot(k).expect("at most MAX_KNOTS knots");
        }
        out.push(cmd);
        // The next command starts at this one's last knot.
        start = end - 1;
        id += 1;
    }
    out
}

/// Validates every command of a split motion (shape only; the start state is checked by the
/// servo when the motion becomes active, and each `Append` starts where its predecessor ends by
/// construction).
pub fn validate_all(
    cmds: &[MotionCommand],
    limits: &TrajectoryLimits,
    kin: &Lbr4,
    period_s: f64,
) -> Result<f64, (usize, Rejection)> {
    let mut max_speed = 0.0_f64;
    for (i, c) in cmds.iter().enumerate() {
        let info = validate_shape(c, limits, kin, period_s).map_err(|r| (i, r))?;
        max_speed = max_speed.max(info.max_tcp_speed_mps);
    }
    Ok(max_speed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::kinematics::THESIS_START_Q_RAD;

    fn knots(n: usize) -> Vec<Knot> {
        (0..n)
            .map(|i| {
                let mut q = THESIS_START_Q_RAD;
                q[0] += 0.001 * i as f64;
                let mut qd = [0.0; 7];
                if i > 0 && i + 1 < n {
                    qd[0] = 0.1;
                }
                Knot::with_qdd(0.01 * i as f64, q, qd, [0.0; 7])
            })
            .collect()
    }

    #[test]
    fn splits_into_trajectory_and_appends_that_chain() {
        let k = knots(600);
        let cmds = to_commands(&k, 10, 5, None);
        assert_eq!(cmds.len(), 3);
        assert_eq!(cmds[0].id, 10);
        assert_eq!(cmds[1].ref_id, 10);
        assert_eq!(cmds[2].ref_id, 11);
        let total: f64 = cmds.iter().map(|c| c.duration_s()).sum();
        assert!((total - k[599].t_s).abs() < 1e-9);
        for w in cmds.windows(2) {
            let last = w[0].knots().last().unwrap();
            let first = w[1].knots()[0];
            assert_eq!(first.t_s, 0.0);
            assert_eq!(first.q_rad, last.q_rad);
            assert_eq!(first.qd_radps, last.qd_radps);
        }
        assert!(cmds.iter().all(|c| c.knots().len() <= MAX_KNOTS));
    }
}
