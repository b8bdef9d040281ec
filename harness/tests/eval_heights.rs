//! Stereo heights of dark, tall objects on frames of the simulator's renderer (shading, cast
//! shadows, texture, noise): their silhouettes hold their walls, which must not pull the height
//! towards the table.

use planner::grasp::plan::Method;
use std::path::PathBuf;
use tidyarm_harness::eval::{self, EvalArgs};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn median_height_error(scenario: &str, trials: u32) -> (f64, Vec<f64>) {
    let out = std::env::temp_dir().join(format!(
        "tidyarm-eval-heights-{}-{scenario}",
        std::process::id()
    ));
    let args = EvalArgs {
        config: repo().join("config/tidyarm.toml"),
        scenarios: vec![repo().join(format!("scenarios/thesis/{scenario}.toml"))],
        generated: None,
        trials,
        method: Method::Improved,
        judge_trials: Some(20),
        mono: false,
        no_images: true,
        only: Vec::new(),
        out: out.clone(),
        perturb: None,
    };
    let report = eval::run(&args).expect("evaluation runs");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let _ = std::fs::remove_dir_all(&out);
    // report.json: the schema and the provenance beside the keys it always had
    shared_types::provenance::check_report(&json, eval::SCHEMA)
        .unwrap_or_else(|e| panic!("report.json: {e}"));
    assert!(json["summary"]["success_rate_feasible"].is_number());
    assert_eq!(
        json["trials"].as_array().unwrap().len(),
        report.trials.len()
    );
    assert!(
        md.lines().any(|l| l.starts_with("Provenance: tidyarm ")),
        "{md}"
    );
    let mut errs: Vec<f64> = report
        .trials
        .iter()
        .map(|t| {
            t.height_m
                .map_or(f64::INFINITY, |h| (h - t.true_height_m).abs())
        })
        .collect();
    errs.sort_by(f64::total_cmp);
    (errs[errs.len() / 2], errs)
}

#[test]
fn a_dark_stapler_and_a_red_box_get_their_heights_within_a_centimetre() {
    for scenario in ["stapler", "red-sorting-box"] {
        let (median, all) = median_height_error(scenario, 10);
        assert!(
            median < 0.01,
            "{scenario}: median error {median} m, all {all:?}"
        );
    }
}
