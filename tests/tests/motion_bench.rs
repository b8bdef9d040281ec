//! `tidyarm-sim motion-bench` live: a simulated cell (robot-sim in lockstep, `fri-servo`,
//! `camera-grabber`, `planner`, each a separate process) on a unique prefix, the moves sent
//! through the motion client (issue 6 §3, issue 12 §1). The short variant runs the first two
//! moves of the thesis sequence (grasp with its guarded descent onto the table, place); the full
//! sequence is `tidyarm-sim motion-bench --out DIR` (README).

use std::process::Command;
use tidyarm_tests::{bin, config_path, temp_path, unique_prefix};

#[test]
fn motion_bench_live_grasp_and_place_on_robot_sim_through_fri_servo() {
    // Build (once) and locate the binaries; the cell finds its processes next to tidyarm-sim.
    for (pkg, name) in [
        ("fri-servo", "fri-servo"),
        ("robot-sim", "robot-sim"),
        ("camera-grabber", "camera-grabber"),
        ("planner", "planner"),
    ] {
        let _ = bin(pkg, name);
    }
    let exe = bin("tidyarm-harness", "tidyarm-sim");
    let prefix = unique_prefix("motion_bench");
    let out = temp_path(&format!("{prefix}motion-bench"));
    let o = Command::new(exe)
        .args(["motion-bench", "--config"])
        .arg(config_path())
        .arg("--out")
        .arg(&out)
        .args(["--prefix", &prefix, "--max-moves", "2"])
        .output()
        .expect("run tidyarm-sim motion-bench");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "motion-bench failed:\n{stderr}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    let line = stdout.lines().last().expect("a JSON line");
    let r: serde_json::Value = serde_json::from_str(line).expect("JSON report");
    assert!(
        r["mode"].as_str().unwrap().starts_with("live"),
        "{}",
        r["mode"]
    );
    assert_eq!(r["moves"].as_array().unwrap().len(), 2);
    assert_eq!(r["servo_rejections"], 0, "{stderr}");
    assert_eq!(r["gc_changes"], 0);
    assert!(r["max_tcp_speed_mps"].as_f64().unwrap() <= 0.25);
    // The grasp's guarded descent ends on the table contact at the configured threshold.
    let g = r["guard_stops"].as_array().unwrap();
    assert!(!g.is_empty(), "no guard stop: {stderr}");
    assert_eq!(g[0]["move"], "grasp");
    let f = g[0]["force_n"].as_f64().unwrap();
    assert!((14.0..25.0).contains(&f), "guard force {f}");
    assert!(g[0]["overshoot_m"].as_f64().unwrap() < 0.005);
    // Robot time at least the path at the speed limit, and the report files exist.
    for m in r["moves"].as_array().unwrap() {
        assert!(m["duration_s"].as_f64().unwrap() >= m["path_m"].as_f64().unwrap() / 0.25);
    }
    for f in [
        "report.json",
        "report.md",
        "tcp_speed.svg",
        "joint_velocities.svg",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let _ = std::fs::remove_dir_all(&out);
}
