//! `fri-servo peer`: a non-RT motion client for tests and fault injection, through
//! `tidyarm_client::motion::MotionClient`. Whenever the servo commands the robot and nothing
//! moves, it sends a small smooth back-and-forth trajectory starting at the current command, kept
//! alive at 20 Hz of robot time with a short lease (so a SIGKILLed peer makes the servo stop
//! smoothly on expiry).

use anyhow::Result;
use shared_types::ipc::{IpcSetup, create_node};
use shared_types::motion::{Knot, MotionCommand};
use shared_types::state::{motion_result, servo_mode};
use std::time::{Duration, Instant};
use tidyarm_client::motion::{MotionClient, MotionClientOptions, MotionTicket};

/// Keep-alive rate of the peer's motions, Hz of robot time.
const KEEPALIVE_HZ: f64 = 20.0;

/// Peer options.
#[derive(Debug, Clone)]
pub struct PeerOptions {
    /// iceoryx2 set-up.
    pub ipc: IpcSetup,
    /// Run this long (None = until killed).
    pub duration: Option<Duration>,
    /// Amplitude of the motion on joints A1 and A4, rad.
    pub amplitude_rad: f64,
    /// Duration of one motion, s.
    pub motion_s: f64,
    /// Lease: valid_until = robot time + this, s (renewed at 20 Hz of robot time).
    pub lease_s: f64,
}

impl Default for PeerOptions {
    fn default() -> Self {
        Self {
            ipc: IpcSetup::new("tidyarm_"),
            duration: None,
            amplitude_rad: 0.05,
            motion_s: 1.0,
            lease_s: 0.3,
        }
    }
}

/// A smooth rest-to-rest move of `amp` on A1 and A4 (quintic with zero end velocity/acceleration).
pub fn rest_to_rest(
    id: u64,
    from: [f64; 7],
    amp: f64,
    dur: f64,
    valid_until_ns: u64,
) -> MotionCommand {
    let mut c = MotionCommand::trajectory(id, valid_until_ns);
    c.has_qdd = 1;
    let mut to = from;
    to[0] += amp;
    to[3] += amp;
    let mut mid = from;
    mid[0] += amp / 2.0;
    mid[3] += amp / 2.0;
    // peak velocity of a quintic rest-to-rest: 15/8 · amp / dur
    let mut vm = [0.0; 7];
    vm[0] = 1.875 * amp / dur;
    vm[3] = vm[0];
    let _ = c.push_knot(Knot::with_qdd(0.0, from, [0.0; 7], [0.0; 7]));
    let _ = c.push_knot(Knot::with_qdd(dur / 2.0, mid, vm, [0.0; 7]));
    let _ = c.push_knot(Knot::with_qdd(dur, to, [0.0; 7], [0.0; 7]));
    c
}

/// Runs the peer; prints one JSON line per sent trajectory on stdout.
pub fn run_peer(o: &PeerOptions) -> Result<()> {
    let cfg = o.ipc.config()?;
    let node = create_node(&cfg, "motion-peer")?;
    let mut motion = MotionClient::open(
        &node,
        MotionClientOptions {
            name: "motion-peer".into(),
            keepalive_hz: KEEPALIVE_HZ,
            lease_s: o.lease_s,
            lockstep: false,
        },
    )?;
    println!(
        "{}",
        serde_json::json!({"event": "ready", "pid": std::process::id()})
    );
    let start = Instant::now();
    let mut sign = 1.0;
    let mut active: Option<MotionTicket> = None;
    while o.duration.is_none_or(|d| start.elapsed() < d) {
        if let Some(s) = motion.poll() {
            let busy = active
                .as_ref()
                .is_some_and(|t| !motion.status(t).is_terminal());
            if busy {
                motion.keep_alive()?;
            } else if s.servo_mode == servo_mode::COMMAND && s.result != motion_result::STOPPING {
                let c = rest_to_rest(0, s.q_cmd_rad, sign * o.amplitude_rad, o.motion_s, 0);
                let t = motion.begin(&[c])?;
                println!(
                    "{}",
                    serde_json::json!({"event": "trajectory", "id": t.first_id, "robot_time_ns": s.robot_time_ns})
                );
                active = Some(t);
                sign = -sign;
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}
