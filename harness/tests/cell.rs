//! The simulated cell as separate processes started with their units' arguments: it comes up, the
//! servo commands the simulated KRC, frames reach `camera/frame`, the planner answers for one of
//! them, the PG70's PTY is where `cell.toml` says, and nothing outlives the cell.

use shared_types::frame::{frame_subscriber, open_camera_frame};
use shared_types::grasp::{GRASP_METHOD_THESIS, GraspRequest, GraspStatus, open_planner_grasp};
use shared_types::ipc::{IpcSetup, create_node};
use shared_types::services::open_robot_state;
use shared_types::state::servo_mode;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};
use tidyarm_harness::cell::unit::{Substitutions, UnitCommand, shipped};
use tidyarm_harness::cell::{CellProcess, Clock, SimCell, SimCellOptions};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Builds the cell's binaries once per test process, with the profile of this test (they are
/// found beside it, in `target/<profile>/`).
fn build_cell_binaries() {
    static BUILT: OnceLock<()> = OnceLock::new();
    BUILT.get_or_init(|| {
        if std::env::var_os("TIDYARM_TESTS_NO_BUILD").is_some() {
            return;
        }
        let exe = std::env::current_exe().unwrap();
        let profile_dir = exe.parent().unwrap().parent().unwrap().to_path_buf();
        let mut c = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
        c.current_dir(repo()).args(["build", "-q", "--bins"]);
        for p in ["fri-servo", "robot-sim", "camera-grabber", "planner"] {
            c.args(["-p", p]);
        }
        match profile_dir.file_name().and_then(|n| n.to_str()) {
            Some("debug") => {}
            Some("release") => {
                c.arg("--release");
            }
            Some(p) => {
                c.args(["--profile", p]);
            }
            None => {}
        }
        if let Some(t) = profile_dir.parent() {
            c.env("CARGO_TARGET_DIR", t);
        }
        let st = c.status().expect("cargo runs");
        assert!(st.success(), "building the cell's binaries failed: {st}");
    });
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tidyarm-cell-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn alive(pid: u32) -> bool {
    // SAFETY: signal 0 only checks that the process exists.
    pid != 0 && unsafe { libc::kill(pid as libc::pid_t, 0) } == 0
}

#[test]
fn a_cell_comes_up_commands_the_robot_sees_and_plans_and_leaves_nothing_behind() {
    build_cell_binaries();
    let out = out_dir("up");
    let prefix = IpcSetup::unique_for_test("harness_cell").prefix;
    let cell = SimCell::start(
        SimCellOptions::new(repo().join("config/tidyarm.toml"), &out)
            .scenario(repo().join("scenarios/thesis/black-block.toml"))
            .clock(Clock::Lockstep)
            .prefix(&prefix),
    )
    .expect("the cell starts");
    assert_eq!(cell.prefix(), prefix);
    assert_eq!(cell.config_path(), out.join("cell.toml"));
    let cfg = rt_config::Config::load(cell.config_path()).expect("cell.toml loads");
    assert_eq!(cfg.fri.port, cell.fri_port());
    assert_eq!(Path::new(&cfg.gripper.serial_device), cell.pty_path());
    // the PG70's serial device is where the config says, a link to robot-sim's PTY
    assert!(cell.pty_path().exists(), "{}", cell.pty_path().display());
    assert_eq!(
        std::fs::read_link(cell.pty_path()).unwrap(),
        cell.gripper_pty()
    );

    let ice = cell.ipc().config().expect("iceoryx2 config");
    let node = create_node(&ice, "cell-test").unwrap();
    let state_svc = open_robot_state(&node).unwrap();
    let state = state_svc.subscriber_builder().create().unwrap();
    let end = Instant::now() + Duration::from_secs(60);
    loop {
        let mut mode = None;
        while let Some(s) = state.receive().unwrap() {
            mode = Some(s.payload().servo_mode);
        }
        if mode == Some(servo_mode::COMMAND) {
            break;
        }
        assert!(
            Instant::now() < end,
            "the servo never reached command mode (last {mode:?})"
        );
        std::thread::sleep(Duration::from_millis(10));
    }

    let frames_svc = open_camera_frame(&node).unwrap();
    let frames = frame_subscriber(&frames_svc).unwrap();
    let grasp_svc = open_planner_grasp(&node).unwrap();
    let client = grasp_svc.client_builder().create().unwrap();
    let end = Instant::now() + Duration::from_secs(60);
    let mut request_id = 0;
    let answer = 'answered: loop {
        assert!(Instant::now() < end, "no planner/grasp answer for a frame");
        let mut seq = None;
        while let Some(f) = frames.receive().unwrap() {
            assert!(!f.payload().is_empty());
            seq = Some(f.user_header().seq);
        }
        let Some(seq) = seq else {
            std::thread::sleep(Duration::from_millis(10));
            continue;
        };
        request_id += 1;
        let pending = client
            .send_copy(GraspRequest {
                request_id,
                frame_seq: seq,
                method: GRASP_METHOD_THESIS,
                ..Default::default()
            })
            .unwrap();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(10) {
            if let Some(r) = pending.receive().unwrap() {
                let r = *r.payload();
                if r.status() == Some(GraspStatus::FrameGone) {
                    break; // the planner has not got that frame yet: ask again for a newer one
                }
                break 'answered (r, seq);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    };
    let (r, seq) = answer;
    assert_eq!(r.request_id, request_id);
    assert_eq!(r.frame_seq, seq);
    assert_eq!(r.status(), Some(GraspStatus::Planned), "{:?}", r.status());
    assert!(r.n_objects >= 1);
    drop((
        client, grasp_svc, frames, frames_svc, state, state_svc, node,
    ));

    let pids: Vec<(CellProcess, u32)> = CellProcess::ALL.map(|p| (p, cell.pid(p))).to_vec();
    for (p, pid) in &pids {
        assert!(alive(*pid), "{p} ({pid}) is not running");
    }
    let pty = cell.pty_path().to_path_buf();
    drop(cell);
    for (p, pid) in &pids {
        assert!(!alive(*pid), "{p} ({pid}) outlived the cell");
    }
    assert!(!pty.exists(), "the PTY link outlived the cell");
    // the servo and the simulator were stopped, not killed: they wrote their statistics
    assert!(out.join("servo-stats.json").is_file());
    assert!(out.join("sim-stats.json").is_file());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_restarted_planner_serves_again_and_its_first_log_is_kept() {
    build_cell_binaries();
    let out = out_dir("restart");
    let mut cell = SimCell::start(
        SimCellOptions::new(repo().join("config/tidyarm.toml"), &out)
            .prefix(IpcSetup::unique_for_test("harness_cell_restart").prefix)
            .extra_args(CellProcess::Planner, ["--keep", "16"]),
    )
    .expect("the cell starts on an empty table");
    // the planner runs its unit's command line with the cell's paths, plus the extra arguments
    let line = cell.command_line(CellProcess::Planner);
    let unit = UnitCommand::parse(shipped::PLANNER.0, shipped::PLANNER.1).unwrap();
    let (exe, args) = unit
        .resolve(&Substitutions {
            bin_dir: PathBuf::from(line.split(' ').next().unwrap())
                .parent()
                .unwrap()
                .to_path_buf(),
            config: out.join("cell.toml"),
            ipc_config: cell.ipc_config().to_path_buf(),
        })
        .unwrap();
    let expected: Vec<String> = std::iter::once(exe.display().to_string())
        .chain(args.iter().map(|a| a.to_string_lossy().into_owned()))
        .chain(["--keep".to_string(), "16".to_string()])
        .collect();
    assert_eq!(line, expected.join(" "));
    assert!(
        line.contains(&out.join("cell.toml").display().to_string()),
        "{line}"
    );
    assert!(!line.contains("--prefix"), "{line}");
    let first = cell.pid(CellProcess::Planner);
    let second = cell.restart(CellProcess::Planner).expect("restarted");
    assert_ne!(first, second);
    assert!(!alive(first));
    assert!(cell.running(CellProcess::Planner));
    assert!(out.join("planner.1.log").is_file());
    assert!(out.join("planner.log").is_file());
    // a killed process is reported as exited, the others run on
    cell.kill(CellProcess::CameraGrabber);
    let exited = cell.exited();
    assert_eq!(exited.len(), 1, "{exited:?}");
    assert_eq!(exited[0].0, CellProcess::CameraGrabber);
    assert!(cell.running(CellProcess::FriServo));
    drop(cell);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn tidyarm_sim_cell_prints_where_the_cell_is_and_stops_on_sigterm() {
    build_cell_binaries();
    let out = out_dir("cli");
    let prefix = IpcSetup::unique_for_test("harness_cell_cli").prefix;
    let mut group = tidyarm_client::procgroup::ProcGroup::new();
    let args: [std::ffi::OsString; 9] = [
        "cell".into(),
        "--config".into(),
        repo().join("config/tidyarm.toml").into(),
        "--scenario".into(),
        repo().join("scenarios/thesis/black-block.toml").into(),
        "--out".into(),
        out.clone().into(),
        "--prefix".into(),
        prefix.clone().into(),
    ];
    let id = group
        .spawn(
            tidyarm_client::procgroup::ProcSpec::new(
                "tidyarm-sim",
                env!("CARGO_BIN_EXE_tidyarm-sim"),
            )
            .args(args),
        )
        .unwrap();
    let sim = group.get_mut(id);
    let line = sim
        .wait_json("the cell's JSON line", Duration::from_secs(120), |v| {
            v.get("prefix").is_some()
        })
        .expect("tidyarm-sim cell prints its JSON line");
    assert_eq!(line["prefix"], prefix.as_str());
    let config = PathBuf::from(line["config"].as_str().unwrap());
    assert_eq!(config, out.join("cell.toml"));
    let pg70 = PathBuf::from(line["pg70"].as_str().unwrap());
    assert!(pg70.exists(), "{}", pg70.display());
    let cfg = rt_config::Config::load(&config).unwrap();
    assert_eq!(Path::new(&cfg.gripper.serial_device), pg70);
    sim.signal(libc::SIGTERM);
    let status = sim
        .wait_timeout(Duration::from_secs(30))
        .expect("tidyarm-sim cell exits on SIGTERM");
    assert!(status.success(), "{status}");
    assert!(!pg70.exists());
    assert!(out.join("servo-stats.json").is_file());
    assert!(out.join("sim-stats.json").is_file());
    let _ = std::fs::remove_dir_all(&out);
}
