//! `motion-peer`: a non-RT client of the servo through `tidyarm_client::motion::MotionClient`, as
//! the supervisor is. Whenever the arm is in command mode and at rest, it sends a small
//! out-and-back trajectory (A6 ± `--amplitude-rad`) starting at the current command, kept alive at
//! 20 Hz of robot time with a 0.5 s lease. `scripts/latency-test --kill-peer N` SIGKILLs and
//! restarts it; the servo must not notice in its cycle, and a motion cut off mid-way must end in a
//! smooth stop (expiry).
//!
//! Stdout: one JSON line `{"motion_peer": "ready", "pid": ..}` once subscribed, then one line per
//! trajectory sent or rejected. Stops after `--duration-s` (0 = until killed) or on SIGTERM.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde_json::json;
use shared_types::ipc::{IpcSetup, cleanup_stale_nodes, create_node};
use shared_types::motion::{Knot, MotionCommand};
use shared_types::trajectory::{StartState, TrajectoryLimits, validate_trajectory};
use tidyarm_client::motion::{MotionClient, MotionClientOptions, MotionTicket};

/// Keep-alive rate, Hz of robot time.
const KEEPALIVE_HZ: f64 = 20.0;
/// Lease of every command and keep-alive, s of robot time.
const LEASE_S: f64 = 0.5;

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

struct Args {
    prefix: Option<String>,
    amplitude_rad: f64,
    move_s: f64,
    duration_s: f64,
    joint: usize,
}

fn parse_args() -> Result<Args> {
    let mut a = Args {
        prefix: None,
        amplitude_rad: 0.05,
        move_s: 1.0,
        duration_s: 0.0,
        joint: 6,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut val = || {
            it.next()
                .with_context(|| format!("unable to parse {k} since it needs a value"))
        };
        match k.as_str() {
            "--prefix" => a.prefix = Some(val()?),
            "--amplitude-rad" => a.amplitude_rad = val()?.parse()?,
            "--move-s" => a.move_s = val()?.parse()?,
            "--duration-s" => a.duration_s = val()?.parse()?,
            "--joint" => a.joint = val()?.parse()?,
            "-V" | "--version" => {
                println!("motion-peer {}", shared_types::provenance::VERSION_LINE);
                std::process::exit(0);
            }
            "-h" | "--help" => {
                eprintln!(
                    "motion-peer [--prefix P] [--amplitude-rad 0.05] [--move-s 1.0] [--joint 6] [--duration-s 0]"
                );
                std::process::exit(0);
            }
            other => {
                anyhow::bail!("unable to parse arguments since {other:?} is unknown; see --help")
            }
        }
    }
    anyhow::ensure!(
        a.joint < 7,
        "unable to use --joint {} since joints are 0..=6",
        a.joint
    );
    anyhow::ensure!(
        a.move_s >= 0.1,
        "unable to use --move-s {} since it must be >= 0.1",
        a.move_s
    );
    Ok(a)
}

fn out(v: serde_json::Value) {
    use std::io::Write;
    let mut o = std::io::stdout().lock();
    let _ = writeln!(o, "{v}");
    let _ = o.flush();
}

fn main() -> Result<()> {
    let args = parse_args()?;
    // SAFETY: the handler only stores to an atomic.
    unsafe {
        let h = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
        libc::signal(libc::SIGTERM, h);
        libc::signal(libc::SIGINT, h);
    }
    let ipc = IpcSetup::from_cli(args.prefix.as_deref(), None).config()?;
    let _ = cleanup_stale_nodes(&ipc);
    let node = create_node(&ipc, "motion-peer")?;
    let mut motion = MotionClient::open(
        &node,
        MotionClientOptions {
            name: "motion-peer".into(),
            keepalive_hz: KEEPALIVE_HZ,
            lease_s: LEASE_S,
            lockstep: false,
        },
    )?;
    out(json!({"motion_peer": "ready", "pid": std::process::id()}));

    let limits = TrajectoryLimits::lbr4_default();
    let kin = shared_types::kinematics::Lbr4::default();
    let mut active: Option<MotionTicket> = None;
    let t0 = Instant::now();
    let mut sent = 0u64;
    let mut invalid = 0u64;
    while !STOP.load(Ordering::Relaxed) {
        if args.duration_s > 0.0 && t0.elapsed().as_secs_f64() > args.duration_s {
            break;
        }
        let Some(st) = motion.poll() else {
            std::thread::sleep(Duration::from_millis(2));
            continue;
        };
        let in_cmd = st.fri_state == 2;
        if let Some(t) = &active
            && (motion.status(t).is_terminal() || !in_cmd)
        {
            active = None;
        }
        // A keep-alive that reaches no servo needs no retry: the servo (or its absence) holds
        // the arm either way.
        let _ = motion.keep_alive();
        if active.is_none() && in_cmd && !st.is_moving() {
            let q0 = st.q_cmd_rad;
            let mut q1 = q0;
            let half = args.move_s / 2.0;
            let sign = if q0[args.joint] > 0.0 { -1.0 } else { 1.0 };
            q1[args.joint] += sign * args.amplitude_rad;
            let mut c = MotionCommand::trajectory(0, 0);
            c.push_knot(Knot::new(0.0, q0, [0.0; 7]))?;
            c.push_knot(Knot::new(half, q1, [0.0; 7]))?;
            c.push_knot(Knot::new(args.move_s, q0, [0.0; 7]))?;
            match validate_trajectory(
                &c,
                &limits,
                &kin,
                st.period_s.max(0.001),
                &StartState::at_rest(q0),
            ) {
                Ok(_) => match motion.begin(&[c]) {
                    Ok(t) => {
                        sent += 1;
                        out(
                            json!({"sent": t.first_id, "robot_time_ns": st.robot_time_ns, "count": sent}),
                        );
                        active = Some(t);
                    }
                    Err(e) => {
                        out(json!({"unsent": e.to_string()}));
                        std::thread::sleep(Duration::from_millis(100));
                    }
                },
                Err(r) => {
                    invalid += 1;
                    out(json!({"invalid": invalid, "reason": format!("{r:?}")}));
                    std::thread::sleep(Duration::from_millis(100));
                }
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    out(json!({"motion_peer": "done", "sent": sent}));
    Ok(())
}
