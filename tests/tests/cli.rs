//! Every binary's command line: `--version` names the version and the build's commit, the
//! iceoryx2 config option is `--ipc-config` everywhere (`--iceoryx-config` a hidden alias), the
//! enumerated options list their values in `--help`, and the completion and man-page
//! generators work.

use std::path::PathBuf;
use std::process::{Command, Output};

use shared_types::provenance::{GIT_COMMIT, VERSION, VERSION_LINE};
use tidyarm_tests::{bin, bins, temp_path};

/// (package, binary) of every binary of the workspace that is built by default.
const BINARIES: [(&str, &str); 11] = [
    ("fri-servo", "fri-servo"),
    ("fri-servo", "fri-tool"),
    ("fri-servo", "latency-report"),
    ("robot-sim", "robot-sim"),
    ("planner", "planner"),
    ("supervisor", "supervisor"),
    ("camera-grabber", "camera-grabber"),
    ("tidyarm-harness", "tidyarm-sim"),
    ("tidyarm-fuzz", "tidyarm-fuzz"),
    ("tidyarm-tests", "ipc-flood"),
    ("tidyarm-tests", "motion-peer"),
];

fn run(exe: &PathBuf, args: &[&str]) -> Output {
    Command::new(exe)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("unable to run {}: {e}", exe.display()))
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The commit the work tree is at, when git can tell.
fn head_commit() -> Option<String> {
    let o = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .current_dir(tidyarm_tests::repo_root())
        .output()
        .ok()?;
    o.status
        .success()
        .then(|| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

#[test]
fn every_binary_prints_its_version_and_the_build_s_commit() {
    let head = head_commit();
    if let Some(h) = &head {
        assert_eq!(GIT_COMMIT, h, "the build's commit is the work tree's");
    }
    let short = &GIT_COMMIT[..7.min(GIT_COMMIT.len())];
    for ((_, name), exe) in BINARIES.iter().zip(bins(&BINARIES)) {
        let o = run(&exe, &["--version"]);
        assert!(o.status.success(), "{name} --version: {o:?}");
        let text = stdout(&o);
        assert_eq!(text.trim_end(), format!("{name} {VERSION_LINE}"), "{name}");
        assert!(
            text.starts_with(&format!("{name} {VERSION} (commit {short}")),
            "{name} --version printed {text:?}"
        );
        if head.is_some() {
            assert_ne!(short, "unknown");
        }
    }
}

#[test]
fn the_ipc_config_option_is_one_name_with_the_old_one_hidden() {
    let cases: [(&str, &str, &[&str]); 6] = [
        ("fri-servo", "fri-servo", &[]),
        ("fri-servo", "fri-servo", &["peer"]),
        ("robot-sim", "robot-sim", &["run"]),
        ("planner", "planner", &["serve"]),
        ("supervisor", "supervisor", &["ctl", "status"]),
        ("camera-grabber", "camera-grabber", &["run"]),
    ];
    for (package, name, sub) in cases {
        let exe = bin(package, name);
        let mut help: Vec<&str> = sub.to_vec();
        help.push("--help");
        let text = stdout(&run(&exe, &help));
        assert!(text.contains("--ipc-config"), "{name} {sub:?}: {text}");
        assert!(
            !text.contains("iceoryx-config"),
            "{name} {sub:?} shows the old name: {text}"
        );
        // the old name still parses (clap stops at --help after taking it)
        let mut old: Vec<&str> = sub.to_vec();
        old.extend(["--iceoryx-config", "/nonexistent/iceoryx2.toml", "--help"]);
        let o = run(&exe, &old);
        assert!(
            o.status.success(),
            "{name} {sub:?} refuses --iceoryx-config: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}

#[test]
fn enumerated_options_list_their_values_in_help() {
    let planner = bin("planner", "planner");
    let text = stdout(&run(&planner, &["place-bench", "-h"]));
    for values in [
        "[possible values: stop, skip]",
        "[possible values: inflate, grip-axis]",
        "[possible values: short, free]",
    ] {
        assert!(
            text.contains(values),
            "place-bench --help lacks {values}: {text}"
        );
    }
    // the old spellings still work, a wrong one names the allowed values
    let dir = temp_path("cli-place-bench");
    let o = run(
        &planner,
        &[
            "place-bench",
            "--classes",
            "1",
            "--instances",
            "1",
            "--orders",
            "1",
            "--mode",
            "stop,skip",
            "--clearance",
            "grip_axis",
            "--methods",
            "mr-bssf",
            "--quiet",
            "--out",
            dir.to_str().unwrap(),
        ],
    );
    let _ = std::fs::remove_dir_all(&dir);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(&planner, &["place-bench", "--mode", "halt", "--out", "x"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("halt") && err.contains("stop") && err.contains("skip"),
        "{err}"
    );
    let supervisor = bin("supervisor", "supervisor");
    let text = stdout(&run(&supervisor, &["run", "-h"]));
    assert!(
        text.contains("[possible values: thesis, improved]"),
        "{text}"
    );
}

#[test]
fn completions_and_man_pages_are_generated() {
    let supervisor = bin("supervisor", "supervisor");
    for shell in ["bash", "zsh", "fish"] {
        let o = run(&supervisor, &["--generate-completions", shell]);
        assert!(o.status.success(), "{shell}: {o:?}");
        let script = stdout(&o);
        assert!(
            script.contains("supervisor") && script.contains("confirm-cleared"),
            "{shell} completions lack the ctl verbs"
        );
    }
    let o = run(&supervisor, &["--generate-completions", "tcsh"]);
    assert_eq!(o.status.code(), Some(2));
    let dir = temp_path("cli-man");
    let o = run(&supervisor, &["--generate-man", dir.to_str().unwrap()]);
    assert!(o.status.success(), "{o:?}");
    let page = std::fs::read_to_string(dir.join("supervisor.1")).unwrap();
    let ctl = std::fs::read_to_string(dir.join("supervisor-ctl.1")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(page.contains(VERSION), "{page}");
    assert!(ctl.contains("confirm\\-cleared"), "{ctl}");
}
