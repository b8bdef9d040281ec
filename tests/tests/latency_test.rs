//! `scripts/latency-test` end to end in a short variant (`--load ipc`, one peer kill): the report
//! has every key issue 2 §6 asks for, the plots exist, and the servo made no allocation in cycle.

use std::path::Path;
use std::process::Command;

use serde_json::Value;
use tidyarm_tests::{bin, repo_root, temp_path};

fn has(v: &Value, dotted: &str) -> bool {
    dotted
        .split('.')
        .try_fold(v, |v, k| v.get(k))
        .is_some_and(|x| !x.is_null())
}

#[test]
fn short_latency_test_with_ipc_load_and_a_peer_kill_writes_the_full_report() {
    if Command::new("cyclictest").arg("--help").output().is_err() {
        panic!("cyclictest (rt-tests) is missing: run scripts/bootstrap");
    }
    let servo = bin("fri-servo", "fri-servo");
    let _ = bin("robot-sim", "robot-sim");
    let dir = servo.parent().unwrap();
    assert!(Path::new(env!("CARGO_BIN_EXE_motion-peer")).starts_with(dir));
    let _ = env!("CARGO_BIN_EXE_ipc-flood");
    let out = temp_path("latency-test-short");
    let st = Command::new(repo_root().join("scripts/latency-test"))
        .args([
            "--period-ms",
            "2",
            "--duration-s",
            "3",
            "--load",
            "ipc",
            "--kill-peer",
            "1",
        ])
        .args([
            "--no-bootstrap",
            "--bin-dir",
            dir.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "latency-test failed: {}",
        String::from_utf8_lossy(&st.stderr)
    );
    let summary: Value = serde_json::from_slice(&st.stdout).unwrap();
    assert_eq!(summary["allocations_in_cycle"], 0);
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let p = shared_types::provenance::check_report(&r, "tidyarm.latency-test/1")
        .unwrap_or_else(|e| panic!("report.json: {e}"));
    assert!(
        p.config_sha256.is_some(),
        "the run's tidyarm.toml is hashed"
    );
    let mut keys = vec![
        "host.kernel",
        "host.preempt_rt",
        "host.cpus",
        "host.isolated_cpus",
        "host.governor",
        "period_s",
        "duration_s",
        "cycles",
        "load",
        "robot.missed_answers",
        "robot.max_consecutive_missed",
        "robot.quality_min",
        "robot.cmd_mode_drops",
        "servo.allocations_in_cycle",
        "kill_peer.count",
        "kill_peer.missed_answers_during",
        "cyclictest.command",
        "cyclictest.policy",
    ];
    let pcts = ["p50", "p90", "p99", "p999", "p9999", "max"];
    let owned: Vec<String> = pcts
        .iter()
        .flat_map(|p| {
            [
                format!("servo.compute_us.{p}"),
                format!("robot.answer_latency_us.{p}"),
            ]
        })
        .chain(
            ["p50", "p99", "p999", "max"]
                .iter()
                .map(|p| format!("cyclictest.latency_us.{p}")),
        )
        .collect();
    keys.extend(owned.iter().map(String::as_str));
    for k in keys {
        assert!(has(&r, k), "report.json lacks {k}");
    }
    assert_eq!(r["load"], "ipc");
    assert_eq!(r["period_s"], 0.002);
    assert_eq!(r["kill_peer"]["kills_done"], 1);
    assert!(r["cycles"].as_u64().unwrap() >= 1400, "{}", r["cycles"]);
    assert!(r["robot"]["answer_latency_us"]["count"].as_u64().unwrap() > 1000);
    assert!(r["cyclictest"]["samples"].as_u64().unwrap() > 1000);
    for f in [
        "report.md",
        "servo_compute_hist.svg",
        "answer_latency_hist.svg",
    ] {
        let t = std::fs::read_to_string(out.join(f)).unwrap();
        assert!(t.len() > 200, "{f} is too short");
    }
    let flood = std::fs::read_to_string(out.join("load-servo.log")).unwrap();
    assert!(flood.contains("\"frames_received\""), "{flood}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_recorder_comparison_runs_off_on_off_and_quotes_the_p99_each_way_and_the_noise() {
    let servo = bin("fri-servo", "fri-servo");
    let _ = bin("robot-sim", "robot-sim");
    let _ = bin("recorder", "recorder");
    let _ = env!("CARGO_BIN_EXE_frame-pub");
    let dir = servo.parent().unwrap();
    let out = temp_path("latency-test-recorder");
    let st = Command::new(repo_root().join("scripts/latency-test"))
        .args([
            "--period-ms",
            "2",
            "--duration-s",
            "2",
            "--recorder",
            "compare",
        ])
        .args([
            "--no-bootstrap",
            "--bin-dir",
            dir.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "latency-test --recorder compare failed: {}",
        String::from_utf8_lossy(&st.stderr)
    );
    let c: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("recorder-comparison.json")).unwrap(),
    )
    .unwrap();
    for k in ["recorder_off_1", "recorder_on", "recorder_off_2"] {
        assert!(c["answer_latency_p99_us"][k].as_f64().is_some(), "{k}: {c}");
        assert_eq!(c["phases"][k]["allocations_in_cycle"], 0, "{k}");
    }
    assert!(c["run_to_run_noise_p99_us"].as_f64().is_some());
    assert!(c["recorder_minus_off_p99_us"].as_f64().is_some());
    // only the middle run had the recorder, and it recorded the 30 Hz stream
    let recordings: Vec<_> = std::fs::read_dir(out.join("recorder-on/recordings"))
        .unwrap()
        .collect();
    assert_eq!(recordings.len(), 1);
    let rec = recorder::read::Recording::open(&recordings[0].as_ref().unwrap().path()).unwrap();
    assert!(
        rec.frames.len() >= 3,
        "every 10th of 30 Hz over 2 s: {}",
        rec.frames.len()
    );
    assert!(!out.join("recorder-off-1/recordings").exists());
    let meta: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("recorder-on/meta.json")).unwrap())
            .unwrap();
    assert_eq!(meta["recorder"], "on");
    assert!(
        std::fs::read_to_string(out.join("recorder-comparison.md"))
            .unwrap()
            .contains("run-to-run noise")
    );
    let _ = std::fs::remove_dir_all(&out);
}
