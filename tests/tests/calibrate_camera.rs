//! `supervisor calibrate camera` and `supervisor calibrate touch` on a simulated cell whose truth
//! is perturbed (issue 16 §2): the arm moves through the planned views and touches only once
//! confirmed, and the calibration recovers the simulator's truth (camera, hand-eye, table plane,
//! tray), which the supervisor never sees.

use std::io::Write as _;
use std::process::{Command, Stdio};
use tidyarm_harness::calibrate_cell::{self, CalibrateArgs};
use tidyarm_tests::{bin, cell_binaries, config_path, repo_root, temp_path, unique_prefix};

#[test]
fn calibrating_a_perturbed_simulated_cell_recovers_its_camera_table_and_tray() {
    cell_binaries();
    let out = temp_path(&format!("{}cal", unique_prefix("calib_cam")));
    let _ = std::fs::remove_dir_all(&out);
    let check = calibrate_cell::run(&CalibrateArgs {
        config: config_path(),
        scenario: repo_root().join("scenarios/calibration/chessboard.toml"),
        perturb: Some(4),
        views: 15,
        no_touch: false,
        // the fewest the plane and the floor need (the defaults' figures: the closing note)
        table_points: 3,
        tray_points: 1,
        out: out.clone(),
    })
    .unwrap_or_else(|e| panic!("{e:#}"));
    assert!(check.rms_px <= 0.5, "{check:?}");
    assert!(
        check.fx_err_pct.abs() <= 0.5 && check.fy_err_pct.abs() <= 0.5,
        "{check:?}"
    );
    assert!(
        check.cx_err_px.abs() <= 2.0 && check.cy_err_px.abs() <= 2.0,
        "{check:?}"
    );
    assert!(
        check.hand_eye_err_mm <= 1.5 && check.hand_eye_err_deg <= 0.3,
        "{check:?}"
    );
    assert!(check.table_height_err_mm.abs() <= 1.0, "{check:?}");
    // the truth was away from the config, and the calibration is nearer to it
    assert!(
        check.nominal_hand_eye_err_mm > 2.0 * check.hand_eye_err_mm,
        "{check:?}"
    );
    assert!(check.nominal_table_height_err_mm.abs() > 2.0, "{check:?}");
    // the table by touch, the tray by touch and its frame
    assert!(check.table_tilt_err_deg <= 0.05, "{check:?}");
    assert!(check.tray_corner_err_mm <= 2.0, "{check:?}");
    assert!(check.tray_yaw_err_deg.abs() <= 0.2, "{check:?}");
    assert!(check.nominal_tray_corner_err_mm > 5.0, "{check:?}");
    let file = std::fs::read_to_string(out.join("calibration.toml")).unwrap();
    for key in ["[camera]", "T_flange_camera", "T_base_table", "T_base_tray"] {
        assert!(
            file.contains(key),
            "{key} missing from the calibration:\n{file}"
        );
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("calibration.json")).unwrap())
            .unwrap();
    assert_eq!(report["captured"].as_array().unwrap().len(), 15, "{report}");
    for f in [
        "calibration.md",
        "calibration-corners.png",
        "calibration-poses.json",
        "calibration-touch.md",
        "calibration-touch.json",
        "calibration-tray.png",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// `supervisor calibrate WHAT` answered "n": it fails, having listed its plan (`listed` on
/// stderr, `plan_file` written) and written no calibration. No cell runs on the prefix: had it
/// tried to move, it would have waited for a servo and timed out.
fn refused_without_confirmation(what: &str, listed: &str, plan_file: &str) -> std::path::PathBuf {
    let out = temp_path(&format!("{}noconfirm", unique_prefix(what)));
    let _ = std::fs::remove_dir_all(&out);
    let mut child = Command::new(bin("supervisor", "supervisor"))
        .args(["calibrate", what, "--config"])
        .arg(config_path())
        .args([
            "--prefix",
            &unique_prefix(what),
            "--timeout-s",
            "2",
            "--out",
        ])
        .arg(&out)
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(b"n\n").unwrap();
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(err.contains("did not confirm"), "{err}");
    assert!(
        err.contains("[y/N]") && err.contains(listed),
        "the plan is listed first: {err}"
    );
    assert!(out.join(plan_file).is_file());
    assert!(!out.join("calibration.toml").exists());
    out
}

#[test]
fn without_confirmation_nothing_moves_and_no_calibration_is_written() {
    let out = refused_without_confirmation("camera", " 15: camera", "calibration-poses.json");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn touches_without_confirmation_move_nothing_and_write_no_calibration() {
    let sup = bin("supervisor", "supervisor");
    let out =
        refused_without_confirmation("touch", "6: tray floor", "calibration-touch-points.json");
    // too few points for a plane is refused before anything is asked
    let o = Command::new(&sup)
        .args([
            "calibrate",
            "touch",
            "--yes",
            "--table-points",
            "2",
            "--config",
        ])
        .arg(config_path())
        .args(["--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("too few for a plane"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_board_the_cell_cannot_see_is_refused_before_anything_moves() {
    let sup = bin("supervisor", "supervisor");
    let out = temp_path(&format!("{}farboard", unique_prefix("calib_far")));
    let o = Command::new(&sup)
        .args(["calibrate", "camera", "--yes", "--config"])
        .arg(config_path())
        .args([
            "--board-center",
            "2.0,0.0",
            "--prefix",
            &unique_prefix("calib_far"),
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(err.contains("reachable view"), "{err}");
    let o = Command::new(&sup)
        .args([
            "calibrate",
            "camera",
            "--yes",
            "--board",
            "7x7x0.03",
            "--config",
        ])
        .arg(config_path())
        .args(["--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("ambiguous"), "{err}");
    let _ = std::fs::remove_dir_all(&out);
}
