//! `tidyarm-sim showcase` (the second half of `scripts/demo`): the trajectory showcase on a
//! simulated cell (robot-sim in lockstep, `fri-servo`, `camera-grabber`, `planner`, each a
//! separate process), and the report folder it writes.

use std::process::Command;
use tidyarm_tests::{bin, config_path, temp_path, unique_prefix};

#[test]
fn demo_moves_to_above_the_tray_and_back_and_writes_its_report() {
    for (pkg, name) in [
        ("fri-servo", "fri-servo"),
        ("robot-sim", "robot-sim"),
        ("camera-grabber", "camera-grabber"),
        ("planner", "planner"),
    ] {
        let _ = bin(pkg, name);
    }
    let exe = bin("tidyarm-harness", "tidyarm-sim");
    let prefix = unique_prefix("demo");
    let out = temp_path(&format!("{prefix}demo"));
    let o = Command::new(exe)
        .args(["showcase", "--config"])
        .arg(config_path())
        .arg("--out")
        .arg(&out)
        .args(["--prefix", &prefix])
        .output()
        .expect("run tidyarm-sim showcase");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "showcase failed:\n{stderr}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let moves = r["moves"].as_array().unwrap();
    assert_eq!(moves.len(), 2);
    assert_eq!(r["servo_rejections"], 0, "{stderr}");
    // A trajectory the planner validated must not need the servo's TCP-speed override.
    assert_eq!(r["speed_override_cycles"], 0, "{stderr}");
    assert!(r["max_tcp_speed_mps"].as_f64().unwrap() <= 0.25);
    assert!(
        r["max_tcp_speed_mps"].as_f64().unwrap() > 0.2,
        "the showcase moves at speed"
    );
    for m in moves {
        // The executed move takes no more than a few cycles longer than planned ...
        let (planned, executed) = (
            m["planned_s"].as_f64().unwrap(),
            m["duration_s"].as_f64().unwrap(),
        );
        assert!(
            executed >= planned - 0.01 && executed <= planned + 0.25,
            "{m}"
        );
        // ... and follows the plan to within 2 mm at the TCP.
        assert!(m["max_tcp_error_mm"].as_f64().unwrap() < 2.0, "{m}");
    }
    assert!(r["end_error_rad"].as_f64().unwrap() < 1e-3);
    assert_eq!(r["servo_cycles"]["allocations_in_cycle"], 0);
    assert_eq!(r["controller"]["missed_answers"], 0);
    for f in [
        "report.md",
        "tcp_speed.svg",
        "tracking_error.svg",
        "joints.svg",
        "path_top.svg",
        "servo_compute_hist.svg",
    ] {
        let p = out.join(f);
        assert!(
            p.metadata().map(|m| m.len() > 200).unwrap_or(false),
            "{} missing or empty",
            p.display()
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}
