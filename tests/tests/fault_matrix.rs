//! `tidyarm-sim fault-matrix` on one cell per target and fault kind (the whole matrix is
//! `scripts/fault-matrix`): a killed servo while the arm cruises, a killed supervisor holding an
//! object, a frozen planner, a camera grabber in a crash loop, and one special cell (NaN in the
//! KRC's external force at a steady transfer: a BAD_MSR stop). Each cell must end its run, stop
//! the arm within the bound the cell's speed at the fault allows (judged on robot-sim's true
//! trajectory), and lose no object (the ledger against robot-sim's tray).

use std::process::Command;
use tidyarm_tests::{
    config_variant, harness_with_cell_binaries, repo_root, temp_path, unique_prefix,
};

const CELLS: [&str; 5] = [
    "sigkill/fri_servo/free_transfer",
    "sigkill/supervisor/holding",
    "sigstop/planner/idle",
    "crash_loop/camera_grabber/free_transfer",
    "fri/nan/free_transfer",
];

#[test]
fn one_cell_per_target_and_fault_kind_survives() {
    let exe = harness_with_cell_binaries();
    let out = temp_path(&format!("{}matrix", unique_prefix("fm")));
    // The realtime-clocked cells at a 4 ms FRI period: on a non-RT 2-core VM the simulated KRC
    // at 2 ms leaves command mode on host latency alone (monitor_mode, quality_bad stops that no
    // fault caused); how each fault is survived does not depend on the period.
    let config = config_variant("fault_matrix_4ms", &[("fri", "period_s", "0.004")]);
    let o = Command::new(exe)
        .args(["fault-matrix", "--config"])
        .arg(&config)
        .arg("--scenario")
        .arg(repo_root().join("scenarios/thesis/black-block.toml"))
        .arg("--out")
        .arg(&out)
        .args(["--jobs", "1", "--only", &CELLS.join(",")])
        .output()
        .expect("run tidyarm-sim fault-matrix");
    let stderr = String::from_utf8_lossy(&o.stderr);
    let report = std::fs::read_to_string(out.join("fault-matrix.json"))
        .unwrap_or_else(|e| panic!("no fault-matrix.json ({e}):\n{stderr}"));
    let r: serde_json::Value = serde_json::from_str(&report).unwrap();
    let cells = r["cells"].as_array().unwrap();
    assert_eq!(cells.len(), CELLS.len(), "{report}");
    for c in cells {
        let name = format!("{}/{}/{}", c["fault"], c["target"], c["phase"]).replace('"', "");
        assert!(
            c["survived"].as_bool().unwrap(),
            "{name}: {}",
            c["observed"]
        );
        assert_eq!(c["objects_lost"], 0, "{name}");
        if let (Some(d), Some(bound)) = (c["stop_distance_m"].as_f64(), c["stop_bound_m"].as_f64())
        {
            assert!(d <= bound, "{name}: stopped after {d} m, bound {bound} m");
            assert!(c["peak_decel_ratio"].as_f64().unwrap() <= 1.05, "{name}");
        }
        if c["fault"] == "sigkill" || c["fault"] == "fri" {
            assert!(
                c["stop_distance_m"].is_number(),
                "{name}: a kill while moving is measured"
            );
        }
    }
    assert_eq!(r["survived"], CELLS.len(), "{stderr}");
    assert_eq!(r["unsafe_motions"], 0);
    assert_eq!(r["objects_lost"], 0);
    assert!(out.join("fault-matrix.md").is_file());
    assert!(o.status.success(), "{stderr}");
    let _ = std::fs::remove_dir_all(&out);
}
