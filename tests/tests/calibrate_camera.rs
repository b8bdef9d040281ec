//! `supervisor calibrate camera` on a simulated cell whose truth is perturbed (issue 16 §2):
//! the arm moves through the planned views only once confirmed, and the calibration recovers
//! the simulator's truth, which the supervisor never sees.

use std::io::Write as _;
use std::process::{Command, Stdio};
use tidyarm_harness::calibrate_cell::{self, CalibrateArgs};
use tidyarm_tests::{bin, cell_binaries, config_path, repo_root, temp_path, unique_prefix};

#[test]
fn calibrate_camera_on_a_perturbed_simulated_cell_recovers_its_truth() {
    cell_binaries();
    let out = temp_path(&format!("{}cal", unique_prefix("calib_cam")));
    let _ = std::fs::remove_dir_all(&out);
    let check = calibrate_cell::run(&CalibrateArgs {
        config: config_path(),
        scenario: repo_root().join("scenarios/calibration/chessboard.toml"),
        perturb: Some(4),
        views: 15,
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
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("calibration.json")).unwrap())
            .unwrap();
    assert_eq!(report["captured"].as_array().unwrap().len(), 15, "{report}");
    for f in [
        "calibration.md",
        "calibration-corners.png",
        "calibration-poses.json",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn without_confirmation_nothing_moves_and_no_calibration_is_written() {
    let sup = bin("supervisor", "supervisor");
    let out = temp_path(&format!("{}noconfirm", unique_prefix("calib_no")));
    let _ = std::fs::remove_dir_all(&out);
    // no cell on this prefix: had it tried to move, it would wait for a servo and time out
    let mut child = Command::new(&sup)
        .args(["calibrate", "camera", "--config"])
        .arg(config_path())
        .args([
            "--prefix",
            &unique_prefix("calib_no"),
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
        err.contains("[y/N]") && err.contains(" 15: camera"),
        "the views are listed first: {err}"
    );
    assert!(out.join("calibration-poses.json").is_file());
    assert!(!out.join("calibration.toml").exists());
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
