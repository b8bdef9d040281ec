//! `planner place-set` as a process: JSON shape, a set that cannot fit reported with its proof,
//! the gripped box first, boxes already on the tray respected, errors with reasons.

use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "tidyarm-place-set-cli-{}-{name}",
        std::process::id()
    ));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(dir: &Path, boxes: &serde_json::Value, extra: &[&str]) -> (bool, serde_json::Value, String) {
    let f = dir.join("boxes.json");
    std::fs::write(&f, boxes.to_string()).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_planner"))
        .args([
            "place-set",
            "--tray-m",
            "0.300x0.188",
            "--jaw-m",
            "0.010",
            "--clearance",
            "grip-axis",
            "--json",
            "--boxes",
        ])
        .arg(&f)
        .args(extra)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    (
        out.status.success(),
        serde_json::from_str(&stdout).unwrap_or(serde_json::Value::Null),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

fn b(w: f64, h: f64, a: &str) -> serde_json::Value {
    serde_json::json!({"w_m": w, "h_m": h, "grip_axis": a})
}

#[test]
fn a_set_that_fits_gets_a_slot_per_box_and_a_pick_order() {
    let d = tmp("fits");
    let boxes = serde_json::json!([
        b(0.07, 0.05, "y"),
        b(0.06, 0.06, "x"),
        b(0.09, 0.03, "y"),
        b(0.05, 0.035, "y")
    ]);
    let (ok, v, err) = run(&d, &boxes, &["--gripped", "2"]);
    assert!(ok, "{err}");
    assert_eq!(v["n_boxes"], 4);
    assert_eq!(v["n_placed"], 4);
    assert_eq!(v["proved"], true);
    assert_eq!(v["order"][0], 2, "the gripped box is picked first");
    assert_eq!(v["left_out"].as_array().unwrap().len(), 0);
    let slots = v["slots"].as_array().unwrap();
    assert_eq!(slots.len(), 4);
    for s in slots {
        assert_eq!(s["placed"], true);
        let (x, y) = (s["x_m"].as_f64().unwrap(), s["y_m"].as_f64().unwrap());
        let (w, h) = (s["w_m"].as_f64().unwrap(), s["h_m"].as_f64().unwrap());
        assert!(x >= 0.0 && y >= 0.0 && x + w <= 0.300 + 1e-9 && y + h <= 0.188 + 1e-9);
    }
    assert!(v["largest_piece_m2"].as_f64().unwrap() > 0.0);
}

#[test]
fn a_set_that_cannot_fit_is_reported_with_a_proof() {
    let d = tmp("full");
    // two 0.2 × 0.15 boxes on a 0.3 × 0.188 tray: each fits, never both
    let boxes = serde_json::json!([b(0.2, 0.15, "y"), b(0.2, 0.15, "y")]);
    let (ok, v, err) = run(&d, &boxes, &[]);
    assert!(ok, "{err}");
    assert_eq!(v["n_placed"], 1);
    assert_eq!(v["proved"], true);
    assert_eq!(v["left_out"].as_array().unwrap().len(), 1);
}

#[test]
fn boxes_on_the_tray_take_their_room() {
    let d = tmp("placed");
    let placed = d.join("placed.json");
    std::fs::write(
        &placed,
        serde_json::json!([{"x_m": 0.0, "y_m": 0.0, "w_m": 0.25, "h_m": 0.15, "grip_axis": "y"}])
            .to_string(),
    )
    .unwrap();
    let boxes = serde_json::json!([b(0.2, 0.15, "y")]);
    let (ok, v, err) = run(&d, &boxes, &["--placed", placed.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert_eq!(v["n_placed"], 0);
    assert_eq!(v["proved"], true);
    let (ok, v, _) = run(&d, &boxes, &[]);
    assert!(ok);
    assert_eq!(v["n_placed"], 1, "alone it fits");
}

#[test]
fn bad_input_names_the_file_and_box() {
    let d = tmp("bad");
    let (ok, _, err) = run(&d, &serde_json::json!([b(0.05, -1.0, "y")]), &[]);
    assert!(!ok);
    assert!(err.contains("box 0") && err.contains("boxes.json"), "{err}");
    let (ok, _, err) = run(
        &d,
        &serde_json::json!([b(0.05, 0.05, "y")]),
        &["--gripped", "4"],
    );
    assert!(!ok);
    assert!(err.contains("gripped box index 4"), "{err}");
}
