//! The production processes under a (fake) systemd, DESIGN.md §9: each sends `READY=1` and
//! repeated `WATCHDOG=1` to the `NOTIFY_SOCKET` the test binds; the servo keeps pinging while no
//! KRC talks to it and stops when its RT loop stalls (the `--test-stall-rt-after-cycles` hook);
//! SIGTERM gives `STOPPING=1` and exit 0; a bad config exits 78 and a missing device or a held
//! port 69 (the exit codes units rely on: `RestartPreventExitStatus=78`).

use std::net::UdpSocket;
use std::time::Duration;

use tidyarm_tests::notify::expect_ready_and_watchdog;
use tidyarm_tests::{Proc, bin, config_path, config_variant, temp_path, unique_prefix};

/// systemd's `WatchdogSec=` for these tests: pings every 100 ms.
const WATCHDOG: Duration = Duration::from_millis(200);

fn cfg() -> String {
    config_path().display().to_string()
}

#[test]
fn lifecycle_servo_pings_without_a_krc_and_stops_pinging_when_its_rt_loop_stalls() {
    let prefix = unique_prefix("lc_servo_stall");
    let c = cfg();
    // ≥ 300 receive timeouts of ≥ 3 ms each before the stall: several half intervals of pings
    let (mut servo, mut sock) = expect_ready_and_watchdog(
        bin("fri-servo", "fri-servo"),
        &[
            "--config",
            &c,
            "--prefix",
            &prefix,
            "--fri-port",
            "0",
            "--test-stall-rt-after-cycles",
            "300",
        ],
        WATCHDOG,
        3,
    )
    .unwrap();
    assert!(
        sock.lines
            .iter()
            .any(|l| l.starts_with("STATUS=waiting for the KRC")),
        "{:?}",
        sock.lines
    );
    sock.wait_for("the stall status", Duration::from_secs(30), |l| {
        l.starts_with("STATUS=RT loop stalled")
    })
    .unwrap();
    // 15 half intervals: a live loop would have been pinged for about 15 times
    let after = sock.collect(WATCHDOG * 15 / 2);
    assert!(
        !after.iter().any(|l| l == "WATCHDOG=1"),
        "pings went on after the RT loop stalled: {after:?}"
    );
    assert!(servo.running(), "a stalled servo is systemd's to kill");
    // SIGTERM still ends the stall and the servo in order
    assert!(
        servo.terminate(Duration::from_secs(10)),
        "exit 0 on SIGTERM"
    );
    sock.collect(Duration::from_millis(200));
    assert!(
        sock.lines.iter().any(|l| l == "STOPPING=1"),
        "{:?}",
        sock.lines
    );
}

#[test]
fn lifecycle_servo_reports_the_krc_and_keeps_pinging_while_the_krc_is_silent() {
    let prefix = unique_prefix("lc_servo_krc");
    let c = cfg();
    let (mut servo, mut sock) = expect_ready_and_watchdog(
        bin("fri-servo", "fri-servo"),
        &["--config", &c, "--prefix", &prefix, "--fri-port", "0"],
        WATCHDOG,
        2,
    )
    .unwrap();
    let port = servo
        .wait_json_key("fri_port", Duration::from_secs(10))
        .unwrap()
        .to_string();
    let stats = temp_path(&format!("{prefix}sim.json"));
    let mut sim = Proc::spawn(
        bin("robot-sim", "robot-sim"),
        &[
            "run",
            "--config",
            &c,
            "--clock",
            "realtime",
            "--prefix",
            &prefix,
            "--fri-port",
            &port,
            "--stats-out",
            stats.to_str().unwrap(),
        ],
    )
    .unwrap();
    sim.wait_json_key("krc_port", Duration::from_secs(60))
        .unwrap();
    sock.wait_for("command mode", Duration::from_secs(60), |l| {
        l.starts_with("STATUS=command mode")
    })
    .unwrap();
    sock.wait_count("WATCHDOG=1", 2, Duration::from_secs(20))
        .unwrap();
    // the KRC goes away: the servo says so and is not restarted for it
    sim.kill();
    sock.wait_for("the silent-KRC status", Duration::from_secs(30), |l| {
        l.starts_with("STATUS=KRC silent")
    })
    .unwrap();
    sock.wait_count("WATCHDOG=1", 5, Duration::from_secs(30))
        .unwrap();
    assert!(
        servo.terminate(Duration::from_secs(10)),
        "exit 0 on SIGTERM"
    );
}

#[test]
fn lifecycle_camera_grabber_notifies_ready_pings_and_stops_on_sigterm() {
    let prefix = unique_prefix("lc_grabber");
    let c = cfg();
    // no --source: the shipped config's `[camera] source = "sim"` (nothing publishes sim/frame,
    // so the loop idles and must still be pinged)
    let (mut grabber, mut sock) = expect_ready_and_watchdog(
        bin("camera-grabber", "camera-grabber"),
        &["run", "--config", &c, "--prefix", &prefix],
        WATCHDOG,
        3,
    )
    .unwrap();
    assert!(
        sock.lines
            .iter()
            .any(|l| l == "STATUS=waiting for the first frame from sim"),
        "{:?}",
        sock.lines
    );
    assert!(
        grabber.terminate(Duration::from_secs(10)),
        "exit 0 on SIGTERM"
    );
    sock.collect(Duration::from_millis(200));
    assert!(
        sock.lines.iter().any(|l| l == "STOPPING=1"),
        "{:?}",
        sock.lines
    );
}

#[test]
fn lifecycle_planner_serve_notifies_ready_pings_and_stops_on_sigterm() {
    let prefix = unique_prefix("lc_planner");
    let c = cfg();
    let (mut planner, mut sock) = expect_ready_and_watchdog(
        bin("planner", "planner"),
        &["serve", "--config", &c, "--prefix", &prefix],
        WATCHDOG,
        3,
    )
    .unwrap();
    assert!(
        sock.lines
            .iter()
            .any(|l| l.starts_with("STATUS=serving planner/grasp") && l.contains("planner/place")),
        "{:?}",
        sock.lines
    );
    assert!(
        planner.terminate(Duration::from_secs(10)),
        "exit 0 on SIGTERM"
    );
    sock.collect(Duration::from_millis(200));
    assert!(
        sock.lines.iter().any(|l| l == "STOPPING=1"),
        "{:?}",
        sock.lines
    );
}

#[test]
fn lifecycle_recorder_record_notifies_ready_pings_and_finishes_its_file_on_sigterm() {
    let prefix = unique_prefix("lc_recorder");
    let c = cfg();
    let out = tidyarm_tests::temp_path(&format!("{prefix}rec"));
    let out_arg = out.to_string_lossy().into_owned();
    let (mut rec, mut sock) = expect_ready_and_watchdog(
        bin("recorder", "recorder"),
        &[
            "record",
            "--config",
            &c,
            "--prefix",
            &prefix,
            "--out",
            &out_arg,
            "--live-bind",
            "",
        ],
        WATCHDOG,
        3,
    )
    .unwrap();
    assert!(
        sock.lines
            .iter()
            .any(|l| l.starts_with("STATUS=recording to ")),
        "{:?}",
        sock.lines
    );
    assert!(rec.terminate(Duration::from_secs(10)), "exit 0 on SIGTERM");
    sock.collect(Duration::from_millis(200));
    assert!(
        sock.lines.iter().any(|l| l == "STOPPING=1"),
        "{:?}",
        sock.lines
    );
    let file = std::fs::read_dir(&out)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let r = recorder::read::Recording::open(&file).unwrap();
    assert!(r.torn.is_none(), "a finished file: {:?}", r.torn);
    assert!(r.config_toml.is_some());
    let _ = std::fs::remove_dir_all(&out);
}

fn exit_code(package: &str, name: &str, args: &[&str]) -> (Option<i32>, String) {
    let o = std::process::Command::new(bin(package, name))
        .args(args)
        .current_dir(tidyarm_tests::repo_root())
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn lifecycle_every_binary_exits_78_on_a_bad_config() {
    let bad = config_variant("lc_bad_limits", &[("limits", "tcp_speed_max_mps", "0.5")]);
    let bad = bad.to_str().unwrap();
    let prefix = unique_prefix("lc_bad_config");
    let cases: [(&str, &str, Vec<&str>); 5] = [
        (
            "fri-servo",
            "fri-servo",
            vec!["--config", bad, "--prefix", &prefix, "--fri-port", "0"],
        ),
        (
            "camera-grabber",
            "camera-grabber",
            vec!["run", "--config", bad, "--prefix", &prefix],
        ),
        (
            "planner",
            "planner",
            vec!["serve", "--config", bad, "--prefix", &prefix],
        ),
        (
            "robot-sim",
            "robot-sim",
            vec!["run", "--config", bad, "--prefix", &prefix],
        ),
        (
            "supervisor",
            "supervisor",
            vec!["serve", "--config", bad, "--prefix", &prefix],
        ),
    ];
    for (package, name, args) in cases {
        let (code, err) = exit_code(package, name, &args);
        assert_eq!(code, Some(78), "{name}: {err}");
        assert!(err.contains("limits.tcp_speed_max_mps"), "{name}: {err}");
    }
    // an unknown camera source in the config is a configuration error too
    let bad_source = config_variant("lc_bad_source", &[("camera", "source", "\"usb:0\"")]);
    let (code, err) = exit_code(
        "camera-grabber",
        "camera-grabber",
        &[
            "run",
            "--config",
            bad_source.to_str().unwrap(),
            "--prefix",
            &prefix,
        ],
    );
    assert_eq!(code, Some(78), "{err}");
    assert!(err.contains("camera.source"), "{err}");
}

#[test]
fn lifecycle_a_missing_camera_or_a_held_fri_port_exits_69() {
    let prefix = unique_prefix("lc_unavailable");
    let c = cfg();
    let (code, err) = exit_code(
        "camera-grabber",
        "camera-grabber",
        &[
            "run",
            "--config",
            &c,
            "--prefix",
            &prefix,
            "--source",
            "v4l2:/dev/video-tidyarm-missing",
        ],
    );
    assert_eq!(code, Some(69), "{err}");
    assert!(err.contains("/dev/video-tidyarm-missing"), "{err}");

    let holder = UdpSocket::bind(("0.0.0.0", 0)).unwrap();
    let port = holder.local_addr().unwrap().port().to_string();
    let (code, err) = exit_code(
        "fri-servo",
        "fri-servo",
        &["--config", &c, "--prefix", &prefix, "--fri-port", &port],
    );
    assert_eq!(code, Some(69), "{err}");
    assert!(
        err.contains("FRI UDP port") && err.contains(&format!(":{port} ")),
        "{err}"
    );
}

#[test]
fn lifecycle_install_systemd_writes_the_cells_values_and_identical_exec_lines() {
    let root = temp_path("lc_install_root");
    let _ = std::fs::remove_dir_all(&root);
    let o = std::process::Command::new(tidyarm_tests::repo_root().join("scripts/install-systemd"))
        .arg("--root")
        .arg(&root)
        .arg("--bin-dir")
        .arg(tidyarm_tests::bin_dir())
        .args([
            "--controller",
            "192.168.0.20",
            "--cpu",
            "3",
            "--policy",
            "warn",
        ])
        .args(["--camera", "v4l2:/dev/video2"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg = rt_config::Config::load(root.join("etc/tidyarm/tidyarm.toml")).unwrap();
    assert_eq!(cfg.fri.controller_addr, "192.168.0.20");
    assert_eq!(cfg.realtime.cpu, Some(3));
    assert_eq!(cfg.realtime.policy, rt_config::RtPolicy::Warn);
    assert_eq!(
        cfg.camera.source().unwrap(),
        rt_config::CameraSource::V4l2 {
            device: "/dev/video2".into()
        }
    );
    let ice = std::fs::read_to_string(root.join("etc/tidyarm/iceoryx2.toml")).unwrap();
    assert!(ice.contains("root-path = \"/run/iceoryx2/\""));
    let units = root.join("etc/systemd/system");
    for (unit, exec) in [
        ("tidyarm-fri-servo.service", "fri-servo"),
        ("tidyarm-camera-grabber.service", "camera-grabber run"),
        ("tidyarm-planner.service", "planner serve"),
        ("tidyarm-supervisor.service", "supervisor serve"),
        ("tidyarm-recorder.service", "recorder record"),
    ] {
        let text = std::fs::read_to_string(units.join(unit)).unwrap();
        let lines: Vec<&str> = text
            .lines()
            .filter(|l| l.starts_with("ExecStart="))
            .collect();
        // the harness starts the simulated cell with exactly these arguments
        assert_eq!(
            lines,
            [format!(
                "ExecStart=/usr/lib/tidyarm/{exec} --config /etc/tidyarm/tidyarm.toml --ipc-config /etc/tidyarm/iceoryx2.toml"
            )],
            "{unit}"
        );
        assert!(
            text.contains("\nType=notify\n") && text.contains("\nWatchdogSec="),
            "{unit}"
        );
        assert!(text.contains("\nRestartPreventExitStatus=78\n"), "{unit}");
    }
    let servo = std::fs::read_to_string(units.join("tidyarm-fri-servo.service")).unwrap();
    assert!(servo.contains("\nIPAddressAllow=192.168.0.20\n"), "{servo}");
    let sup = std::fs::read_to_string(units.join("tidyarm-supervisor.service")).unwrap();
    for peer in [
        "tidyarm-fri-servo",
        "tidyarm-camera-grabber",
        "tidyarm-planner",
    ] {
        assert!(
            sup.lines()
                .any(|l| l.starts_with("Requires=") && l.contains(peer))
                && sup
                    .lines()
                    .any(|l| l.starts_with("After=") && l.contains(peer)),
            "{peer}"
        );
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn lifecycle_supervisor_serve_notifies_ready_pings_status_and_stops_on_sigterm() {
    for (pkg, name) in [
        ("fri-servo", "fri-servo"),
        ("robot-sim", "robot-sim"),
        ("camera-grabber", "camera-grabber"),
        ("planner", "planner"),
    ] {
        let _ = bin(pkg, name);
    }
    let prefix = unique_prefix("lc_supervisor");
    let out = tidyarm_tests::temp_path(&format!("{prefix}lc"));
    let cell = tidyarm_harness::cell::SimCell::start(
        tidyarm_harness::cell::SimCellOptions::new(tidyarm_tests::config_path(), &out)
            .prefix(prefix.clone()),
    )
    .expect("a simulated cell to attach to");
    let config = cell.config_path().to_string_lossy().into_owned();
    let ipc = cell.ipc_config().to_string_lossy().into_owned();
    let reports = out.join("runs").to_string_lossy().into_owned();
    let (mut sup, mut sock) = expect_ready_and_watchdog(
        bin("supervisor", "supervisor"),
        &[
            "serve",
            "--config",
            &config,
            "--ipc-config",
            &ipc,
            "--prefix",
            &prefix,
            "--out",
            &reports,
        ],
        WATCHDOG,
        3,
    )
    .unwrap();
    assert!(
        sock.lines.iter().any(|l| l.starts_with("STATUS=idle")),
        "{:?}",
        sock.lines
    );
    assert!(sup.terminate(Duration::from_secs(20)), "exit 0 on SIGTERM");
    sock.collect(Duration::from_millis(200));
    assert!(
        sock.lines.iter().any(|l| l == "STOPPING=1"),
        "{:?}",
        sock.lines
    );
    drop(cell);
}
