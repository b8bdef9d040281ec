//! `supervisor jog` on a simulated cell (issue 16 §3), through `supervisor serve`'s state
//! machine: hold-to-run steps, `pause` and `resume` reaching a jog, a taught handover pose that
//! reloads from the calibration file, and a taught start configuration that `goto start` reaches
//! (serve reloads the calibration its config names).

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use shared_types::ipc::create_node;
use shared_types::services::open_robot_state;
use shared_types::state::RobotState;
use shared_types::supervisor::open_supervisor_status;
use tidyarm_client::procgroup::ManagedChild;
use tidyarm_harness::cell::{SimCell, SimCellOptions};
use tidyarm_tests::{bin, cell_binaries, config_path, repo_root, temp_path, unique_prefix};

struct Jog {
    child: std::process::Child,
    stdin: std::process::ChildStdin,
    lines: mpsc::Receiver<serde_json::Value>,
}

impl Jog {
    fn send(&mut self, line: &str) {
        writeln!(self.stdin, "{line}").unwrap();
        self.stdin.flush().unwrap();
    }
    /// The command repeated every 30 ms for `s` of wall time, as a held key; `each` runs
    /// between repeats.
    fn hold(&mut self, line: &str, s: f64, each: &mut dyn FnMut()) {
        let until = Instant::now() + Duration::from_secs_f64(s);
        while Instant::now() < until {
            self.send(line);
            for _ in 0..6 {
                each();
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    }
    fn next(&self, what: &str) -> serde_json::Value {
        self.lines
            .recv_timeout(Duration::from_secs(60))
            .unwrap_or_else(|_| panic!("no answer to {what}"))
    }
    fn pose(&mut self) -> serde_json::Value {
        self.send("where");
        let v = self.next("where");
        assert_eq!(v["event"], "where", "{v}");
        v
    }
}

fn xyz(v: &serde_json::Value) -> [f64; 3] {
    let a = v["tcp"]["xyz_m"].as_array().unwrap();
    [0, 1, 2].map(|i| a[i].as_f64().unwrap())
}

fn q(v: &serde_json::Value) -> [f64; 7] {
    let a = v["q_rad"].as_array().unwrap();
    [0, 1, 2, 3, 4, 5, 6].map(|i| a[i].as_f64().unwrap())
}

#[test]
fn jog_is_hold_to_run_and_taught_poses_reload_and_are_reached() {
    cell_binaries();
    let prefix = unique_prefix("jog");
    let out = temp_path(&format!("{prefix}jog"));
    let _ = std::fs::remove_dir_all(&out);
    let cell = SimCell::start(
        SimCellOptions::new(config_path(), &out)
            .scenario(repo_root().join("scenarios/calibration/chessboard.toml"))
            .prefix(prefix.clone()),
    )
    .expect("the simulated cell starts");
    let node = create_node(
        &cell.ipc().config().unwrap(),
        &format!("jogtest-{}", std::process::id()),
    )
    .unwrap();
    let states = open_robot_state(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    // serve's config: the cell's, naming the calibration file teach writes
    let cal = out.join("taught.toml");
    std::fs::write(&cal, "# poses taught by the jog test\n").unwrap();
    let mut serve_cfg: toml::Table =
        toml::from_str(&std::fs::read_to_string(cell.config_path()).unwrap()).unwrap();
    serve_cfg
        .entry("paths")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .unwrap()
        .insert(
            "calibration".into(),
            toml::Value::String(cal.to_string_lossy().into_owned()),
        );
    let serve_toml = out.join("serve.toml");
    std::fs::write(&serve_toml, toml::to_string(&serve_cfg).unwrap()).unwrap();
    let mut serve = ManagedChild::spawn(
        cell.participant("supervisor", "supervisor")
            .args([
                "serve".to_string(),
                "--config".into(),
                serve_toml.to_string_lossy().into_owned(),
                "--ipc-config".into(),
                cell.ipc_config().to_string_lossy().into_owned(),
                "--out".into(),
                out.join("serve").to_string_lossy().into_owned(),
            ])
            .stderr_to(out.join("serve.log"))
            .stop_grace(Duration::from_secs(20)),
    )
    .expect("supervisor serve starts");
    let status = open_supervisor_status(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let up_by = Instant::now() + Duration::from_secs(120);
    let mut last_status = None;
    while last_status.is_none() {
        assert!(Instant::now() < up_by, "supervisor serve did not come up");
        while let Ok(Some(s)) = status.receive() {
            last_status = Some(*s.payload());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let state_now = |last: &mut Option<shared_types::supervisor::SupervisorStatus>| {
        while let Ok(Some(s)) = status.receive() {
            *last = Some(*s.payload());
        }
        shared_types::supervisor::state_name(last.map_or(u32::MAX, |s| s.state))
    };
    let mut child = Command::new(bin("supervisor", "supervisor"))
        .args(["jog", "--config"])
        .arg(&serve_toml)
        .arg("--ipc-config")
        .arg(cell.ipc_config())
        .args(["--prefix", &prefix])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(out.join("jog.log")).unwrap())
        .spawn()
        .unwrap();
    let stdin = child.stdin.take().unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(stdout).lines() {
            let Ok(l) = l else { return };
            if let Ok(v) = serde_json::from_str(&l) {
                let _ = tx.send(v);
            }
        }
    });
    let mut jog = Jog {
        child,
        stdin,
        lines: rx,
    };
    let log = |what: &str| {
        std::fs::read_to_string(out.join("jog.log")).unwrap_or_default()
            + &std::fs::read_to_string(out.join("serve.log")).unwrap_or_default()
            + what
    };

    let p0 = jog.pose();
    let mut seen: Vec<RobotState> = Vec::new();
    let mut drain = || {
        while let Ok(Some(s)) = states.receive() {
            seen.push(*s.payload());
        }
    };
    drain();
    jog.hold("z+", 1.0, &mut drain);
    for _ in 0..160 {
        drain();
        std::thread::sleep(Duration::from_millis(5));
    }
    let p1 = jog.pose();
    drain();
    let (a, b) = (xyz(&p0), xyz(&p1));
    assert!(
        b[2] - a[2] > 0.004,
        "held z+ moved the TCP up: {a:?} → {b:?}\n{}",
        log("")
    );
    assert!(
        (b[0] - a[0]).abs() < 1e-3 && (b[1] - a[1]).abs() < 1e-3,
        "{a:?} → {b:?}"
    );
    // released: at rest, and never faster than the jog's bound
    let last = seen.last().expect("states arrived");
    assert!(
        !last.is_moving(),
        "the arm stopped once the command stopped repeating"
    );
    let arm = rt_config::Config::load(cell.config_path()).unwrap().arm();
    let mut vmax: f64 = 0.0;
    for w in seen.windows(2) {
        let dt = (w[1].robot_time_ns - w[0].robot_time_ns) as f64 * 1e-9;
        if dt > 0.0 {
            let d = (arm.fk_tool(&w[1].q_msr_rad).translation.vector
                - arm.fk_tool(&w[0].q_msr_rad).translation.vector)
                .norm();
            vmax = vmax.max(d / dt);
        }
    }
    assert!(vmax <= 0.05 * 1.1, "TCP speed {vmax} m/s while jogging");

    // the jog goes through serve's state machine: jogging, and pause reaches it
    assert_eq!(state_now(&mut last_status), "jogging", "{}", log(""));
    jog.send("z+");
    std::thread::sleep(Duration::from_millis(30));
    let o = Command::new(bin("supervisor", "supervisor"))
        .args(["ctl", "pause", "--ipc-config"])
        .arg(cell.ipc_config())
        .args(["--prefix", &prefix])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "ctl pause: {}",
        String::from_utf8_lossy(&o.stdout)
    );
    let paused_at = jog.pose();
    jog.hold("z+", 0.5, &mut || {});
    std::thread::sleep(Duration::from_millis(300));
    let still = jog.pose();
    assert!(
        (xyz(&still)[2] - xyz(&paused_at)[2]).abs() < 1e-3,
        "paused: z+ moves nothing ({:?} → {:?})\n{}",
        xyz(&paused_at),
        xyz(&still),
        log("")
    );
    assert_eq!(state_now(&mut last_status), "paused");
    let o = Command::new(bin("supervisor", "supervisor"))
        .args(["ctl", "resume", "--ipc-config"])
        .arg(cell.ipc_config())
        .args(["--prefix", &prefix])
        .output()
        .unwrap();
    assert!(o.status.success());
    let until = Instant::now() + Duration::from_secs(30);
    while state_now(&mut last_status) != "jogging" {
        assert!(Instant::now() < until, "resume did not return to jogging");
        std::thread::sleep(Duration::from_millis(20));
    }
    let b = xyz(&jog.pose());

    // teach the handover here: it reloads from the calibration file
    jog.send("teach handover");
    let t = jog.next("teach handover");
    assert_eq!(t["event"], "taught handover", "{t}\n{}", log(""));
    let cfg = rt_config::Config::load(cell.config_path())
        .unwrap()
        .with_calibration_file(&cal)
        .unwrap_or_else(|e| panic!("{e}"));
    let h = cfg.cell.t_base_handover.xyz_m;
    for i in 0..3 {
        assert!((h[i] - b[i]).abs() < 1e-6, "taught {h:?} vs where {b:?}");
    }

    // teach a start configuration a little aside, jog away, and go back to it
    jog.hold("x+", 0.5, &mut || {});
    std::thread::sleep(Duration::from_millis(800));
    jog.send("teach start");
    let ts = jog.next("teach start");
    assert_eq!(ts["event"], "taught start", "{ts}");
    let q_start = q(&ts);
    jog.hold("z+", 0.5, &mut || {});
    std::thread::sleep(Duration::from_millis(800));
    let away = jog.pose();
    assert!(
        q(&away)
            .iter()
            .zip(&q_start)
            .any(|(a, b)| (a - b).abs() > 1e-3)
    );
    let deadline = Instant::now() + Duration::from_secs(60);
    let reached = loop {
        assert!(
            Instant::now() < deadline,
            "goto start did not arrive\n{}",
            log("")
        );
        jog.send("goto start");
        std::thread::sleep(Duration::from_millis(30));
        if let Ok(v) = jog.lines.try_recv() {
            break v;
        }
    };
    assert_eq!(reached["event"], "reached", "{reached}");
    std::thread::sleep(Duration::from_millis(500));
    let at = jog.pose();
    for (a, b) in q(&at).iter().zip(&q_start) {
        assert!((a - b).abs() < 2e-3, "at {:?}, taught {q_start:?}", q(&at));
    }
    jog.send("quit");
    let exit = jog.child.wait().unwrap();
    assert!(exit.success(), "{}", log(""));
    let until = Instant::now() + Duration::from_secs(30);
    while state_now(&mut last_status) != "idle" {
        assert!(
            Instant::now() < until,
            "jogging did not end with the jog\n{}",
            log("")
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    serve.signal(libc::SIGTERM);
    let _ = serve.wait_timeout(Duration::from_secs(20));
    drop(cell);
    let _ = std::fs::remove_dir_all(&out);
}
