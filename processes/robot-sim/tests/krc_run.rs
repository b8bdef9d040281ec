//! `robot-sim run` as a real process against an in-test fake servo over UDP: handshake, fault
//! knobs seen from the servo side, realtime clock statistics, SIGTERM, foreign datagrams and the
//! lockstep busy barrier on `sim/clock`.

use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use shared_types::fri::{self, CMD_SIZE, Cmd, FRI_CMD_JNTPOS, FRI_STATE_CMD, MSR_SIZE, Msr};

fn repo_config() -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/tidyarm.toml");
    std::fs::read_to_string(p).unwrap()
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("krc-run-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes a config with `extra` lines inserted after the `[sim.faults]` header and the FRI
/// period replaced.
fn write_config(dir: &Path, faults: &str, period_s: f64) -> PathBuf {
    let mut text = repo_config();
    text = text.replacen("[sim.faults]\n", &format!("[sim.faults]\n{faults}\n"), 1);
    let start = text.find("period_s = ").unwrap();
    let end = start + text[start..].find('\n').unwrap();
    text.replace_range(start..end, &format!("period_s = {period_s}"));
    let p = dir.join("tidyarm.toml");
    std::fs::write(&p, text).unwrap();
    p
}

struct Sim {
    child: Child,
    krc_port: u16,
}

fn start_sim(config: &Path, fri_port: u16, clock: &str, extra: &[&str], prefix: &str) -> Sim {
    let mut child = Command::new(env!("CARGO_BIN_EXE_robot-sim"))
        .args([
            "run",
            "--config",
            config.to_str().unwrap(),
            "--clock",
            clock,
        ])
        .args([
            "--fri-port",
            &fri_port.to_string(),
            "--prefix",
            prefix,
            "--no-fifo",
        ])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    Sim {
        child,
        krc_port: v["krc_port"].as_u64().unwrap() as u16,
    }
}

fn prefix(name: &str) -> String {
    format!("tkrc_{name}_{}_", std::process::id())
}

/// Fake servo: answers every MSR (Stanford convention: request start), optionally moving.
struct Servo {
    sock: UdpSocket,
    seq: u16,
    request: i32,
}

impl Servo {
    fn new() -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(500)))
            .unwrap();
        Self {
            sock,
            seq: 0,
            request: 10,
        }
    }
    fn port(&self) -> u16 {
        self.sock.local_addr().unwrap().port()
    }
    /// Receives one datagram: Ok(msr) or Err(len) for an undecodable one; None on timeout.
    fn recv(&self) -> Option<(Result<Msr, usize>, std::net::SocketAddr)> {
        let mut b = [0u8; 2048];
        let (n, from) = self.sock.recv_from(&mut b).ok()?;
        Some((fri::decode_msr(&b[..n]).map_err(|_| n), from))
    }
    fn answer(&mut self, m: &Msr, to: std::net::SocketAddr, target: Option<[f32; 7]>) {
        let mut c = Cmd::default();
        self.seq = self.seq.wrapping_add(1);
        c.head.send_seq_count = self.seq;
        c.head.refl_seq_count = m.head.send_seq_count;
        c.krl.int_data[14] = 30;
        c.krl.int_data[15] = self.request;
        c.cmd.cmd_flags = FRI_CMD_JNTPOS;
        let mirror =
            std::array::from_fn(|j| m.data.cmd_jnt_pos[j] + m.data.cmd_jnt_pos_fri_offset[j]);
        c.cmd.jnt_pos = match target {
            Some(t) if m.intf.state == FRI_STATE_CMD => t,
            _ => mirror,
        };
        let mut b = [0u8; CMD_SIZE];
        fri::encode_cmd(&c, &mut b);
        self.sock.send_to(&b, to).unwrap();
    }
}

fn wait_exit(child: &mut Child, secs: u64) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if t0.elapsed() > Duration::from_secs(secs) {
            let _ = child.kill();
            panic!("robot-sim did not exit");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn read_stats(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn lockstep_handshake_motion_and_stop() {
    let d = tmpdir("hs");
    let cfg = write_config(&d, "", 0.002);
    let mut servo = Servo::new();
    let stats = d.join("stats.json");
    let mut sim = start_sim(
        &cfg,
        servo.port(),
        "lockstep",
        &[
            "--max-cycles",
            "600",
            "--stats-out",
            stats.to_str().unwrap(),
        ],
        &prefix("hs"),
    );
    let mut entered = None;
    let mut last = None;
    let mut n = 0;
    while let Some((m, from)) = servo.recv() {
        let m = m.expect("valid MSR");
        assert_eq!(from.port(), sim.krc_port);
        if m.intf.state == FRI_STATE_CMD && entered.is_none() {
            entered = Some((n, m.data.msr_jnt_pos));
        }
        let target = entered.map(|(c, q0)| {
            let mut t = q0;
            let f = ((n - c) as f32 / 250.0).min(1.0);
            t[0] += 0.05 * (0.5 - 0.5 * (std::f32::consts::PI * f).cos()); // smooth, ≤ 0.32 rad/s
            t
        });
        if n == 500 {
            servo.request = 20;
        }
        servo.answer(&m, from, target);
        last = Some(m);
        n += 1;
    }
    assert_eq!(n, 600, "one MSR per cycle");
    let (c, q0) = entered.expect("entered command mode");
    assert!(c < 200, "CMD at cycle {c}");
    let last = last.unwrap();
    assert_ne!(last.intf.state, FRI_STATE_CMD, "friStop honoured");
    assert_eq!(last.krl.int_data[15], 10);
    let moved = last.data.msr_jnt_pos[0] - q0[0];
    let s = read_stats(&stats);
    assert!(
        (moved - 0.05).abs() < 2e-3,
        "moved {moved} rad {}",
        s["events"]
    );
    assert!(wait_exit(&mut sim.child, 10).success());
    let s = read_stats(&stats);
    assert_eq!(s["clock"], "lockstep");
    assert_eq!(s["cycles"], 600);
    assert_eq!(s["answered"], 600);
    assert_eq!(s["missed_answers"], 0);
    assert_eq!(s["cmd_entries"], 1);
    assert_eq!(s["cmd_mode_drops"], 0);
    assert_eq!(s["answer_latency_us"]["count"], 600);
    assert_eq!(s["krl_convention"], "stanford");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn msr_fault_knobs_are_visible_to_the_servo() {
    let d = tmpdir("faults");
    let cfg = write_config(
        &d,
        "drop = { at_cycles = [50] }\nduplicate = { at_cycles = [60] }\nreorder = { at_cycles = [70] }\n\
         corrupt = { at_cycles = [80, 81, 82, 83] }\ndelay = { at_cycles = [90] }",
        0.002,
    );
    let mut servo = Servo::new();
    let stats = d.join("stats.json");
    let mut sim = start_sim(
        &cfg,
        servo.port(),
        "lockstep",
        &[
            "--max-cycles",
            "120",
            "--stats-out",
            stats.to_str().unwrap(),
        ],
        &prefix("faults"),
    );
    let mut seqs = Vec::new();
    let mut bad = 0;
    let mut seq0 = None;
    while let Some((m, from)) = servo.recv() {
        match m {
            Ok(m) => {
                let s0 = *seq0.get_or_insert(m.head.send_seq_count);
                seqs.push(m.head.send_seq_count.wrapping_sub(s0));
                servo.answer(&m, from, None);
            }
            Err(len) => {
                assert!(len <= MSR_SIZE);
                bad += 1;
            }
        }
    }
    assert!(wait_exit(&mut sim.child, 20).success());
    assert!(!seqs.contains(&50), "dropped");
    assert_eq!(seqs.iter().filter(|&&s| s == 60).count(), 2, "duplicated");
    let p70 = seqs.iter().position(|&s| s == 70).unwrap();
    let p71 = seqs.iter().position(|&s| s == 71).unwrap();
    assert!(p71 < p70, "reordered: {:?}", &seqs[60..75]);
    assert_eq!(bad, 4, "corrupted datagrams fail to decode");
    assert!(seqs.contains(&90), "delayed, not lost");
    let s = read_stats(&stats);
    for (k, v) in [
        ("drop", 1),
        ("duplicate", 1),
        ("reorder", 1),
        ("corrupt", 4),
        ("delay", 1),
    ] {
        assert_eq!(s["faults"][k], v, "{k}");
    }
    // drop, reorder (answer arrives a cycle late) and 4 corrupt cycles go unanswered
    assert_eq!(s["missed_answers"], 6);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn realtime_clock_measures_latency_and_stops_on_sigterm() {
    let d = tmpdir("rt");
    let cfg = write_config(&d, "", 0.002);
    let mut servo = Servo::new();
    let stats = d.join("stats.json");
    let mut sim = start_sim(
        &cfg,
        servo.port(),
        "realtime",
        &["--stats-out", stats.to_str().unwrap()],
        &prefix("rt"),
    );
    // a foreign peer sends a valid-looking CMD to the KRC
    let foreign = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut got = 0;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(800) {
        if let Some((Ok(m), from)) = servo.recv() {
            servo.answer(&m, from, None);
            got += 1;
            if got == 10 {
                let mut c = [0u8; CMD_SIZE];
                fri::encode_cmd(&Cmd::default(), &mut c);
                foreign.send_to(&c, ("127.0.0.1", sim.krc_port)).unwrap();
            }
        }
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(sim.child.id() as i32, libc::SIGTERM) };
    let st = wait_exit(&mut sim.child, 10);
    assert!(st.success(), "{st:?}");
    let s = read_stats(&stats);
    assert_eq!(s["clock"], "realtime");
    let cycles = s["cycles"].as_u64().unwrap();
    assert!(cycles >= 200, "{cycles} cycles in 0.8 s at 2 ms");
    // every cycle is accounted for (timing itself is not asserted: the fake servo is not RT)
    let answered = s["answered"].as_u64().unwrap();
    assert!(answered > cycles / 2, "{answered} of {cycles}");
    assert_eq!(
        answered
            + s["missed_answers"].as_u64().unwrap()
            + s["missed_before_first_answer"].as_u64().unwrap(),
        cycles
    );
    assert_eq!(s["answer_latency_us"]["count"], s["answered"]);
    assert!(s["answer_latency_us"]["p99"].as_f64().unwrap() > 0.0);
    assert!(s["foreign_datagrams"].as_u64().unwrap() >= 1);
    assert!(s["sched"]["policy"].is_string());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn lockstep_waits_while_a_participant_is_busy() {
    use shared_types::ipc::{ClockParticipant, IpcSetup, create_node};
    let d = tmpdir("busy");
    let cfg = write_config(&d, "", 0.002);
    let pfx = prefix("busy");
    let ipc = IpcSetup::new(&pfx).config().unwrap();
    let node = create_node(&ipc, "test-participant").unwrap();
    let mut part = ClockParticipant::new(&node, "test", 0).unwrap();
    let mut servo = Servo::new();
    let mut sim = start_sim(
        &cfg,
        servo.port(),
        "lockstep",
        &["--max-cycles", "400"],
        &pfx,
    );
    let mut n = 0;
    while n < 100 {
        let (m, from) = servo.recv().expect("MSR");
        servo.answer(&m.unwrap(), from, None);
        n += 1;
    }
    part.set_busy(0).unwrap();
    // at most the MSR in flight arrives while busy
    let t0 = Instant::now();
    let mut during = 0;
    servo
        .sock
        .set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    while t0.elapsed() < Duration::from_millis(400) {
        if let Some((Ok(m), from)) = servo.recv() {
            servo.answer(&m, from, None);
            during += 1;
        }
    }
    assert!(during <= 2, "{during} MSRs while busy");
    part.set_idle(0).unwrap();
    servo
        .sock
        .set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let mut after = 0;
    while let Some((Ok(m), from)) = servo.recv() {
        servo.answer(&m, from, None);
        after += 1;
    }
    assert_eq!(100 + during + after, 400);
    assert!(wait_exit(&mut sim.child, 10).success());
    drop(part);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_dead_servo_drops_the_krc_to_monitor_and_a_restarted_one_takes_over() {
    let d = tmpdir("restart");
    let cfg = write_config(&d, "", 0.002);
    let mut servo = Servo::new();
    let port = servo.port();
    let stats = d.join("stats.json");
    let mut sim = start_sim(
        &cfg,
        port,
        "lockstep",
        &["--stats-out", stats.to_str().unwrap()],
        &prefix("restart"),
    );
    let mut state = 0;
    let mut last_time_s = 0.0;
    for _ in 0..300 {
        let (m, from) = servo.recv().expect("MSR");
        let m = m.unwrap();
        state = m.intf.state;
        last_time_s = m.intf.timestamp;
        servo.answer(&m, from, None);
    }
    assert_eq!(state, FRI_STATE_CMD);
    drop(servo); // the servo dies: its port goes silent
    std::thread::sleep(Duration::from_millis(1500));
    // a new servo on the same port, with fresh counters
    let mut servo = Servo {
        sock: UdpSocket::bind(("127.0.0.1", port)).unwrap(),
        seq: 40000,
        request: 10,
    };
    servo
        .sock
        .set_read_timeout(Some(Duration::from_millis(2000)))
        .unwrap();
    let (first, from) = servo.recv().expect("MSR after restart");
    let first = first.unwrap();
    assert_ne!(
        first.intf.state, FRI_STATE_CMD,
        "the KRC fell back to monitor mode"
    );
    assert!(first.intf.stat.miss_counter >= 3);
    // a lockstep KRC does not stop its clock for a dead servo: the time it waited passes
    assert!(
        first.intf.timestamp - last_time_s >= 1.0,
        "robot time went on {:.3} s in 1.5 s without a servo",
        first.intf.timestamp - last_time_s
    );
    servo.answer(&first, from, None);
    let mut back = false;
    for _ in 0..300 {
        let (m, from) = servo.recv().expect("MSR");
        let m = m.unwrap();
        if m.intf.state == FRI_STATE_CMD {
            back = true;
            assert_eq!(m.head.refl_seq_count, servo.seq);
            break;
        }
        servo.answer(&m, from, None);
    }
    assert!(back, "the restarted servo got command mode back");
    // SAFETY: signalling our own child.
    unsafe { libc::kill(sim.child.id() as i32, libc::SIGINT) };
    assert!(wait_exit(&mut sim.child, 10).success());
    let s = read_stats(&stats);
    assert_eq!(s["cmd_entries"], 2);
    assert_eq!(s["cmd_mode_drops"], 1);
    assert!(s["events"].to_string().contains("missed_answers"));
    let _ = std::fs::remove_dir_all(&d);
}
