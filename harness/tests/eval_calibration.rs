//! The camera calibration on rendered views of the simulated chessboard recovers a perturbed
//! truth (issue 16's figures, on one seed here; the note quotes three).

use std::path::PathBuf;
use tidyarm_harness::calibration::{self, EvalCalibrationArgs};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[test]
fn a_perturbed_camera_is_recovered_from_rendered_views() {
    let out = std::env::temp_dir().join(format!("tidyarm-eval-calibration-{}", std::process::id()));
    let args = EvalCalibrationArgs {
        config: repo().join("config/tidyarm.toml"),
        scenario: repo().join("scenarios/calibration/chessboard.toml"),
        perturb: vec![5],
        views: 15,
        out: out.clone(),
        keep_frames: false,
        threads: 0,
    };
    let r = calibration::run(&args).expect("the evaluation runs");
    let r = &r[0];
    assert_eq!(r.refused, None);
    assert_eq!(r.views_used, 15, "{r:?}");
    assert!(r.rms_px <= 0.5, "{r:?}");
    assert!(
        r.fx_err_pct.abs() <= 0.5 && r.fy_err_pct.abs() <= 0.5,
        "{r:?}"
    );
    assert!(
        r.cx_err_px.abs() <= 2.0 && r.cy_err_px.abs() <= 2.0,
        "{r:?}"
    );
    assert!(
        r.hand_eye_err_mm <= 1.5 && r.hand_eye_err_deg <= 0.3,
        "{r:?}"
    );
    assert!(r.table_height_err_mm.abs() <= 1.0, "{r:?}");
    // the perturbation was real: the nominal config is off by more than the calibration
    assert!(r.nominal_hand_eye_err_mm > 2.0 * r.hand_eye_err_mm, "{r:?}");
    for f in [
        "calibration-5.toml",
        "sim-truth-5.json",
        "corners-5.png",
        "eval-calibration.md",
    ] {
        assert!(out.join(f).is_file(), "{f} written");
    }
    let cfg = rt_config::Config::load(repo().join("config/tidyarm.toml")).unwrap();
    cfg.with_calibration_file(&out.join("calibration-5.toml"))
        .expect("the calibration file loads over the config");
    let _ = std::fs::remove_dir_all(&out);
}
