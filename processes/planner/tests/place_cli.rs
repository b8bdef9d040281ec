//! `planner place` and `planner br-instance` as a process: JSON shape, one entry per box, skip
//! semantics, online decisions under truncation, errors with reasons.

use std::path::PathBuf;
use std::process::Command;

fn planner() -> Command {
    Command::new(env!("CARGO_BIN_EXE_planner"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tidyarm-place-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run_place(
    boxes: &serde_json::Value,
    dir: &std::path::Path,
    extra: &[&str],
) -> (bool, serde_json::Value, String) {
    let f = dir.join("boxes.json");
    std::fs::write(&f, boxes.to_string()).unwrap();
    let out = planner()
        .args([
            "place",
            "--tray-m",
            "0.300x0.188",
            "--jaw-m",
            "0.010",
            "--method",
            "best",
            "--json",
            "--boxes",
        ])
        .arg(&f)
        .args(extra)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let v = serde_json::from_str(&stdout).unwrap_or(serde_json::Value::Null);
    (
        out.status.success(),
        v,
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

fn stream(n: usize) -> serde_json::Value {
    // deterministic pseudo-random sizes 2..10 cm
    let mut s: u64 = 12345;
    let mut v = Vec::new();
    for i in 0..n {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let w = 0.02 + (s >> 40) as f64 / (1u64 << 24) as f64 * 0.08;
        let h = 0.02 + ((s >> 16) & 0xffffff) as f64 / (1u64 << 24) as f64 * 0.06;
        v.push(serde_json::json!({"w_m": w, "h_m": h, "grip_axis": if i % 3 == 0 { "x" } else { "y" }}));
    }
    serde_json::Value::Array(v)
}

#[test]
fn place_reports_every_box_and_is_online() {
    let dir = tmp("online");
    let boxes = stream(40);
    for clearance in ["inflate", "grip-axis"] {
        let (ok, full, err) = run_place(&boxes, &dir, &["--clearance", clearance, "--tray-rim"]);
        assert!(ok, "{err}");
        let p = full["placements"].as_array().unwrap();
        assert_eq!(p.len(), 40);
        let placed = p.iter().filter(|e| e["placed"] == true).count();
        assert!(placed > 3 && placed < 40, "{placed} placed");
        for (i, e) in p.iter().enumerate() {
            assert_eq!(e["index"], i);
            if e["placed"] == true {
                let x = e["x_m"].as_f64().unwrap();
                let w = e["w_m"].as_f64().unwrap();
                assert!(x >= 0.0 && x + w <= 0.300 + 1e-9);
            }
        }
        assert!(full["utilisation"].as_f64().unwrap() > 0.3);
        // truncated streams give the same decisions for their boxes
        for k in [1usize, 7, 23] {
            let trunc = serde_json::Value::Array(boxes.as_array().unwrap()[..k].to_vec());
            let (ok, t, err) = run_place(&trunc, &dir, &["--clearance", clearance, "--tray-rim"]);
            assert!(ok, "{err}");
            assert_eq!(
                t["placements"].as_array().unwrap()[..],
                p[..k],
                "{clearance} k={k}"
            );
        }
    }
    // a box that fits nowhere is a normal answer and the stream continues
    let b = serde_json::json!([{"w_m": 0.5, "h_m": 0.05, "grip_axis": "y"}, {"w_m": 0.05, "h_m": 0.05, "grip_axis": "x"}]);
    let (ok, v, err) = run_place(&b, &dir, &[]);
    assert!(ok, "{err}");
    assert_eq!(v["placements"][0]["placed"], false);
    assert_eq!(v["placements"][1]["placed"], true);
    // sizes are reported exactly
    assert_eq!(
        v["placements"][1]["w_m"].as_f64().unwrap() * v["placements"][1]["h_m"].as_f64().unwrap(),
        0.05 * 0.05
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn place_rejects_bad_sizes_with_the_box_index() {
    let dir = tmp("bad");
    let b = serde_json::json!([{"w_m": 0.05, "h_m": 0.05, "grip_axis": "y"}, {"w_m": -0.01, "h_m": 0.05, "grip_axis": "x"}]);
    let (ok, _, err) = run_place(&b, &dir, &[]);
    assert!(!ok);
    assert!(err.contains("box 1") && err.contains("w_m"), "{err}");
    let b = serde_json::json!([{"w_m": 0.05, "h_m": 0.05, "grip_axis": "z"}]);
    let (ok, _, err) = run_place(&b, &dir, &[]);
    assert!(!ok);
    assert!(err.contains("boxes.json"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn br_instance_prints_or_library_br1_p1() {
    let out = planner()
        .args(["br-instance", "--class", "1", "--problem", "1"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        v,
        serde_json::json!([[108, 76, 30, 40], [110, 43, 25, 33], [92, 81, 55, 39]])
    );
}

#[test]
fn place_bench_writes_the_report() {
    let dir = tmp("bench");
    let out = planner()
        .args([
            "place-bench",
            "--classes",
            "1-2",
            "--instances",
            "2",
            "--orders",
            "2",
            "--mode",
            "stop,skip",
        ])
        .args([
            "--gap",
            "10",
            "--clearance",
            "grip-axis",
            "--methods",
            "mr-bssf,best",
            "--quiet",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    let runs = r["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 4);
    for run in runs {
        for k in [
            "method",
            "mode",
            "gap",
            "clearance",
            "mean_utilisation_pct",
            "us_per_fill",
            "per_class",
        ] {
            assert!(!run[k].is_null(), "missing {k}");
        }
        let pc = run["per_class"].as_array().unwrap();
        assert_eq!(pc.len(), 2);
        for k in [
            "class",
            "mean_utilisation_pct",
            "stderr_pct",
            "worst_pct",
            "boxes_per_tray",
            "us_per_fill",
        ] {
            assert!(!pc[0][k].is_null(), "missing per_class {k}");
        }
    }
    let p = shared_types::provenance::check_report(&r, "tidyarm.place-bench/1")
        .unwrap_or_else(|e| panic!("report.json: {e}"));
    assert_eq!(p.config_sha256, None, "place-bench reads no config");
    assert_eq!(p.command_line[1], "place-bench");
    assert!(r["command"].as_str().unwrap().contains("place-bench"));
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(
        md.lines().any(|l| l.starts_with("Provenance: tidyarm ")),
        "{md}"
    );
    let svgs = std::fs::read_dir(&dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "svg")
        })
        .count();
    assert!(svgs >= 4 + 4, "{svgs} svgs");
    let _ = std::fs::remove_dir_all(&dir);
}
