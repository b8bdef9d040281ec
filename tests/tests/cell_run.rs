//! `tidyarm-sim run` end to end: the simulated cell (robot-sim in lockstep with a scenario,
//! fri-servo, camera-grabber and planner serve with their units' arguments, the PG70 on the
//! simulator's PTY) and `supervisor run` attached to it, each a separate process on a unique
//! prefix. One black block: looked at, grasped, packed, unpacked and handed to the scripted
//! person; the report, the ledger journal and the pictures are written.

use std::process::Command;
use tidyarm_tests::{config_path, harness_with_cell_binaries, repo_root, temp_path, unique_prefix};

#[test]
fn one_block_is_picked_packed_unpacked_and_handed_over() {
    let exe = harness_with_cell_binaries();
    let prefix = unique_prefix("cell_run");
    let out = temp_path(&format!("{prefix}run"));
    let o = Command::new(exe)
        .args(["run", "--config"])
        .arg(config_path())
        .arg("--scenario")
        .arg(repo_root().join("scenarios/thesis/black-block.toml"))
        .arg("--out")
        .arg(&out)
        .args(["--prefix", &prefix, "--max-objects", "1"])
        .output()
        .expect("run tidyarm-sim run");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "tidyarm-sim run failed:\n{stderr}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["placed"], 1, "{stderr}");
    assert_eq!(r["handed_over"], 1, "{stderr}");
    assert_eq!(r["left_on_tray"], 0);
    assert_eq!(r["servo_rejections"], 0);
    assert_eq!(r["speed_overrides"], 0);
    let obj = &r["objects"][0];
    // The jaws closed on the 20 mm block.
    let w = obj["grip_width_m"].as_f64().unwrap();
    assert!((w - 0.020).abs() < 0.002, "gripped at {w} m");
    // The journal: placed, then removed.
    let journal = std::fs::read_to_string(out.join("ledger.jsonl")).unwrap();
    let ops: Vec<String> = journal
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["op"].to_string())
        .collect();
    assert_eq!(
        ops,
        [
            "\"picking\"",
            "\"in_hand\"",
            "\"placed\"",
            "\"in_hand\"",
            "\"removed\""
        ]
    );
    // The simulator agrees: the person took the block.
    let sim_log = std::fs::read_to_string(out.join("robot-sim.log")).unwrap();
    assert!(
        sim_log.contains("\"event\":\"taken_by_person\""),
        "{sim_log}"
    );
    for f in ["report.md", "timeline.svg", "tray.svg", "tcp_speed.svg"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let _ = std::fs::remove_dir_all(&out);
}
