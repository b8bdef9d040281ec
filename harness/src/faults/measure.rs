//! What a fault-matrix cell measures after the run, from robot-sim's own records (the arm's true
//! trajectory and where every object ended), not from the processes under test.

use robot_sim::krc::trace::TraceRecord;
use std::path::Path;

/// How the arm stopped after a fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopMeasure {
    /// TCP speed at the fault, m/s.
    pub speed_at_fault_mps: f64,
    /// TCP path length from the fault until the arm was at rest, m.
    pub distance_m: f64,
    /// Robot time from the fault until rest, s.
    pub time_s: f64,
    /// Whether it came to rest at all (within the trace).
    pub at_rest: bool,
}

/// Joint speed below which the arm counts as at rest, rad/s (a restarted servo's position
/// loop settles the arm with a few mrad/s of residue before the next motion).
const REST_RADPS: f64 = 1e-2;
/// TCP speed below which it counts as at rest, m/s.
const REST_TCP_MPS: f64 = 5e-3;
/// Cycles the arm must stay below it.
const REST_CYCLES: usize = 10;
/// TCP speed below which the arm counts as halted, m/s: when it moves off again before it
/// settles (a recovery that began within a few cycles, as the lockstep clock allows), the stop
/// ends where it halted.
const HALT_TCP_MPS: f64 = 2e-2;
/// Joint speed bound for a halt, rad/s.
const HALT_RADPS: f64 = 5e-2;

/// The records from robot time `from_ns` on.
fn after(trace: &[TraceRecord], from_ns: u64) -> &[TraceRecord] {
    let i = trace.partition_point(|r| r.robot_time_ns < from_ns);
    &trace[i..]
}

fn at_rest(prev: &TraceRecord, r: &TraceRecord) -> bool {
    let dt = r.robot_time_ns.saturating_sub(prev.robot_time_ns) as f64 * 1e-9;
    let tcp_still = dt <= 0.0 || dist(&prev.tcp_m, &r.tcp_m) / dt < REST_TCP_MPS;
    tcp_still && r.qd_radps.iter().all(|v| v.abs() < REST_RADPS)
}

/// The robot time of the first cycle that ran at or after the host's CLOCK_MONOTONIC
/// `host_mono_ns` (the last cycle's time when none did).
pub fn robot_time_at(trace: &[TraceRecord], host_mono_ns: u64) -> u64 {
    let i = trace.partition_point(|r| r.host_mono_ns < host_mono_ns);
    trace.get(i).or(trace.last()).map_or(0, |r| r.robot_time_ns)
}

/// How far the TCP travelled from the fault at `fault_ns` until it was at rest.
pub fn stop_after(trace: &[TraceRecord], fault_ns: u64) -> StopMeasure {
    let tail = after(trace, fault_ns);
    let speed = |w: &[TraceRecord]| {
        let dt = w[1].robot_time_ns.saturating_sub(w[0].robot_time_ns) as f64 * 1e-9;
        if dt > 0.0 {
            dist(&w[0].tcp_m, &w[1].tcp_m) / dt
        } else {
            0.0
        }
    };
    let speed_at_fault_mps = tail.windows(2).next().map_or(0.0, speed);
    let mut distance_m = 0.0;
    let mut still = 0;
    let mut halted: Option<StopMeasure> = None;
    for w in tail.windows(2) {
        let v = speed(w);
        let halting = v < HALT_TCP_MPS && w[1].qd_radps.iter().all(|q| q.abs() < HALT_RADPS);
        if halting && halted.is_none() {
            halted = Some(StopMeasure {
                speed_at_fault_mps,
                distance_m,
                time_s: w[1].robot_time_ns.saturating_sub(fault_ns) as f64 * 1e-9,
                at_rest: true,
            });
        } else if v > 2.0 * HALT_TCP_MPS
            && let Some(h) = halted
        {
            return h;
        }
        if at_rest(&w[0], &w[1]) {
            still += 1;
            if still >= REST_CYCLES {
                return StopMeasure {
                    speed_at_fault_mps,
                    distance_m,
                    time_s: w[1].robot_time_ns.saturating_sub(fault_ns) as f64 * 1e-9,
                    at_rest: true,
                };
            }
        } else {
            still = 0;
        }
        distance_m += dist(&w[0].tcp_m, &w[1].tcp_m);
    }
    StopMeasure {
        speed_at_fault_mps,
        distance_m,
        time_s: tail.last().map_or(0.0, |r| {
            r.robot_time_ns.saturating_sub(fault_ns) as f64 * 1e-9
        }),
        at_rest: false,
    }
}

/// The largest joint deceleration (or acceleration) of the true trajectory from `from_ns` to
/// `to_ns`, as a share of each joint's limit.
pub fn peak_accel_ratio(
    trace: &[TraceRecord],
    from_ns: u64,
    to_ns: u64,
    qdd_max: &[f64; 7],
) -> f64 {
    let tail = after(trace, from_ns);
    let mut peak = 0.0_f64;
    for w in tail.windows(2).take_while(|w| w[1].robot_time_ns <= to_ns) {
        let dt = w[1].robot_time_ns.saturating_sub(w[0].robot_time_ns) as f64 * 1e-9;
        if dt <= 0.0 {
            continue;
        }
        for (j, limit) in qdd_max.iter().enumerate() {
            peak = peak.max((w[1].qd_radps[j] - w[0].qd_radps[j]).abs() / dt / limit);
        }
    }
    peak
}

/// The largest joint step between two consecutive cycles from `from_ns` on, as a share of what
/// the velocity limit allows in that time: a jump (a restarted servo commanding somewhere else)
/// shows as a ratio above 1.
pub fn peak_step_ratio(trace: &[TraceRecord], from_ns: u64, qd_max: &[f64; 7]) -> f64 {
    let tail = after(trace, from_ns);
    let mut peak = 0.0_f64;
    for w in tail.windows(2) {
        let dt = w[1].robot_time_ns.saturating_sub(w[0].robot_time_ns) as f64 * 1e-9;
        if dt <= 0.0 {
            continue;
        }
        for (j, limit) in qd_max.iter().enumerate() {
            peak = peak.max((w[1].q_rad[j] - w[0].q_rad[j]).abs() / dt / limit);
        }
    }
    peak
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Where an object ended, per robot-sim.
#[derive(Debug, Clone, PartialEq)]
pub struct TrueObject {
    /// Scene name.
    pub name: String,
    /// `table`, `tray`, `held`, `gone`, `pending`.
    pub place: String,
    /// Base-frame position, m.
    pub base_xyz_m: [f64; 3],
}

/// Reads robot-sim's `--truth-out` file.
pub fn read_truth(path: &Path) -> anyhow::Result<Vec<TrueObject>> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        anyhow::anyhow!(
            "unable to read the scene truth {} since {e}",
            path.display()
        )
    })?;
    let v: serde_json::Value = serde_json::from_str(&text)?;
    Ok(v["objects"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|o| TrueObject {
                    name: o["name"].as_str().unwrap_or("").to_string(),
                    place: o["place"].as_str().unwrap_or("").to_string(),
                    base_xyz_m: [0, 1, 2].map(|k| o["base_xyz_m"][k].as_f64().unwrap_or(f64::NAN)),
                })
                .collect()
        })
        .unwrap_or_default())
}

/// Objects the ledger and robot-sim disagree on: each ledger entry on the tray must match a
/// true tray object (within `tol_m` in the base xy-plane) and every true tray object a ledger
/// entry; an object robot-sim has in the jaws must be the ledger's `in_hand`, and vice versa.
pub fn ledger_mismatches(
    replay: &supervisor::app::ledger::Replay,
    truth: &[TrueObject],
    tol_m: f64,
) -> Vec<String> {
    let mut out = Vec::new();
    let mut tray: Vec<&TrueObject> = truth.iter().filter(|o| o.place == "tray").collect();
    for e in &replay.on_tray {
        let (x, y) = (e.place_pose[0], e.place_pose[1]);
        match tray
            .iter()
            .position(|o| (o.base_xyz_m[0] - x).hypot(o.base_xyz_m[1] - y) < tol_m)
        {
            Some(i) => {
                tray.remove(i);
            }
            None => out.push(format!(
                "the ledger lists tray object {} at ({x:.3}, {y:.3}) m, robot-sim has none there",
                e.id
            )),
        }
    }
    for o in tray {
        out.push(format!(
            "robot-sim has {} on the tray at ({:.3}, {:.3}) m, the ledger does not",
            o.name, o.base_xyz_m[0], o.base_xyz_m[1]
        ));
    }
    let held_true = truth.iter().any(|o| o.place == "held");
    match (held_true, &replay.in_hand) {
        (true, None) => {
            out.push("robot-sim's jaws hold an object the ledger does not know of".into())
        }
        (false, Some(e)) => out.push(format!(
            "the ledger has object {} in the jaws, robot-sim's jaws are empty",
            e.id
        )),
        _ => {}
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const HOST_OFFSET_NS: u64 = 7_000_000_000;

    #[test]
    fn a_host_instant_maps_to_the_first_cycle_at_or_after_it() {
        let trace: Vec<_> = (0..10).map(|k| rec(2 * k, 0.0, 0.0)).collect();
        assert_eq!(robot_time_at(&trace, HOST_OFFSET_NS + 5_000_000), 6_000_000);
        assert_eq!(robot_time_at(&trace, HOST_OFFSET_NS + 6_000_000), 6_000_000);
        assert_eq!(robot_time_at(&trace, 0), 0);
        assert_eq!(robot_time_at(&trace, u64::MAX), 18_000_000);
        assert_eq!(robot_time_at(&[], 5), 0);
    }

    fn rec(t_ms: u64, x: f64, qd: f64) -> TraceRecord {
        TraceRecord {
            robot_time_ns: t_ms * 1_000_000,
            host_mono_ns: HOST_OFFSET_NS + t_ms * 1_000_000,
            q_rad: [x; 7],
            qd_radps: [qd; 7],
            tcp_m: [x, 0.0, 0.0],
            force_n: [0.0; 3],
        }
    }

    #[test]
    fn a_stop_is_measured_from_the_fault_to_rest() {
        // 0.2 m/s until 100 ms, fault at 100 ms, decelerating to rest by 140 ms.
        let mut t = Vec::new();
        let mut x = 0.0;
        for k in 0..=200u64 {
            let v = if k <= 100 {
                0.2
            } else {
                (0.2 - 0.005 * (k - 100) as f64).max(0.0)
            };
            x += v * 1e-3;
            t.push(rec(k, x, if v > 0.0 { v } else { 0.0 }));
        }
        let s = stop_after(&t, 100_000_000);
        assert!(s.at_rest);
        assert!((s.speed_at_fault_mps - 0.195).abs() < 0.01, "{s:?}");
        assert!(s.distance_m > 0.003 && s.distance_m < 0.005, "{s:?}");
        assert!((s.time_s - 0.05).abs() < 0.002, "{s:?}");
        let never = stop_after(&t[..120], 100_000_000);
        assert!(!never.at_rest);
        // Moving off again 2 ms after it halted: the stop ends where it halted.
        let mut resumed: Vec<_> = t[..138].to_vec();
        let mut x = resumed.last().unwrap().tcp_m[0];
        for k in 138..200u64 {
            x += 0.1 * 1e-3;
            resumed.push(rec(k, x, 0.1));
        }
        let r = stop_after(&resumed, 100_000_000);
        assert!(r.at_rest);
        assert!(r.distance_m > 0.003 && r.distance_m < 0.005, "{r:?}");
        assert!(r.time_s < 0.04, "{r:?}");
        // 0.005 rad/s per ms = 5 rad/s² against 10: half the limit.
        let r = peak_accel_ratio(&t, 100_000_000, 200_000_000, &[10.0; 7]);
        assert!((r - 0.5).abs() < 1e-6, "{r}");
        assert!(peak_step_ratio(&t, 0, &[1.0; 7]) < 1.0);
        let mut jump = t.clone();
        jump[150].q_rad[2] += 0.1;
        assert!(peak_step_ratio(&jump, 0, &[1.0; 7]) > 10.0);
    }

    #[test]
    fn the_ledger_is_compared_with_the_tray_by_position() {
        let mut r = supervisor::app::ledger::Replay::default();
        let e = |id, x: f64| supervisor::app::ledger::LedgerEntry {
            id,
            x_m: 0.0,
            y_m: 0.0,
            w_m: 0.1,
            h_m: 0.02,
            grip_axis: 0,
            height_m: 0.02,
            grip_width_m: 0.02,
            place_pose: [x, -0.4, 0.005, 1.0, 0.0, 0.0, 0.0],
            picked_at_m: [0.0, 0.0],
            robot_time_s: 1.0,
            model_box_table_m: None,
            thumbnail: None,
        };
        r.on_tray = vec![e(1, 0.35), e(2, 0.45)];
        let obj = |name: &str, place: &str, x: f64| TrueObject {
            name: name.into(),
            place: place.into(),
            base_xyz_m: [x, -0.4, 0.01],
        };
        let truth = vec![
            obj("a", "tray", 0.352),
            obj("b", "tray", 0.449),
            obj("c", "table", 0.6),
        ];
        assert!(ledger_mismatches(&r, &truth, 0.03).is_empty());
        let truth = vec![obj("a", "tray", 0.352), obj("b", "gone", 0.449)];
        let m = ledger_mismatches(&r, &truth, 0.03);
        assert_eq!(m.len(), 1, "{m:?}");
        let truth = vec![
            obj("a", "tray", 0.352),
            obj("b", "tray", 0.449),
            obj("c", "held", 0.6),
        ];
        assert_eq!(ledger_mismatches(&r, &truth, 0.03).len(), 1);
    }
}
