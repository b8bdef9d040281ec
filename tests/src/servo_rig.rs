//! A real `fri-servo` process driven by an in-test lockstep KRC (`fri_servo::testkit::FakeKrc`)
//! plus a [`MotionClient`] (no `sim/clock`: the test steps the KRC itself), for
//! `tests/tests/servo_*.rs`. Commands go out raw ([`MotionClient::send_raw`]): these tests give
//! the servo exactly what they mean to, ids and leases included — except that a command sent
//! with `valid_until_robot_time_ns = u64::MAX` ("no expiry") is kept alive by the rig
//! ([`RawKeepAlive`]), since the servo caps every lease at `servo.lease_max_s`.

use crate::{Proc, bin, config_path, temp_path, unique_prefix};
use anyhow::{Result, anyhow};
use fri_servo::testkit::FakeKrc;
use iceoryx2::prelude::*;
use rt_config::KrlConvention;
use shared_types::fri::Cmd;
use shared_types::ipc::{IpcSetup, create_node};
use shared_types::kinematics::JointVector;
use shared_types::motion::MotionCommand;
use shared_types::state::{RobotState, motion_result};
use std::collections::HashSet;
use std::path::PathBuf;
use std::time::Duration;
use tidyarm_client::motion::{MotionClient, MotionClientOptions, MotionStatus, MotionTicket};

/// Keeps the motions of raw commands sent with `valid_until_robot_time_ns = u64::MAX` alive
/// (a `KeepAlive` with a 0.5 s lease every 0.1 s of robot time while one runs): the tests mean
/// "no expiry" by it, and the servo caps every lease at `servo.lease_max_s`.
#[derive(Debug, Default)]
pub struct RawKeepAlive {
    ids: HashSet<u64>,
    last_ns: u64,
}

impl RawKeepAlive {
    /// Lease of the keep-alives, ns.
    pub const LEASE_NS: u64 = 500_000_000;
    /// Robot time between keep-alives, ns.
    pub const EVERY_NS: u64 = 100_000_000;

    /// Notes a command before it is sent.
    pub fn sent(&mut self, c: &MotionCommand) {
        if c.valid_until_robot_time_ns == u64::MAX && c.carries_knots() {
            self.ids.insert(c.id);
        }
    }

    /// Sends the keep-alive due for state `s`, if any.
    pub fn tick(&mut self, motion: &mut MotionClient, s: &RobotState) {
        let kept = self.ids.contains(&s.active_id) || self.ids.contains(&s.chain_last_id);
        if s.result != motion_result::RUNNING
            || !kept
            || s.robot_time_ns < self.last_ns.saturating_add(Self::EVERY_NS)
        {
            return;
        }
        self.last_ns = s.robot_time_ns;
        let id = motion.next_id();
        let k = MotionCommand::keep_alive(id, s.active_id, s.robot_time_ns + Self::LEASE_NS);
        motion.send_raw(&k).expect("keep-alive");
    }
}

/// Servo process + fake KRC + motion client on a unique prefix.
pub struct ServoRig {
    /// The servo process.
    pub servo: Proc,
    /// The lockstep KRC.
    pub krc: FakeKrc,
    /// iceoryx2 prefix.
    pub prefix: String,
    /// Servo UDP port.
    pub port: u16,
    /// Config file used.
    pub config: PathBuf,
    /// Stats file the servo writes at exit.
    pub stats: PathBuf,
    /// Every commanded joint vector the KRC received, in order.
    pub commanded: Vec<JointVector>,
    /// The last state read.
    pub last_state: Option<RobotState>,
    /// The motion client.
    pub motion: MotionClient,
    /// The motion client's lease (`[supervisor] lease_s`), s.
    lease_s: f64,
    keep: RawKeepAlive,
    steps: u64,
    _node: Node<ipc::Service>,
}

/// Starts `fri-servo` on port 0 with `config` (default config/tidyarm.toml) and prefix; returns
/// the process and its port.
pub fn start_servo(
    prefix: &str,
    config: &std::path::Path,
    stats: &std::path::Path,
    port: u16,
) -> Result<(Proc, u16)> {
    let exe = bin("fri-servo", "fri-servo");
    let port_s = port.to_string();
    let mut p = Proc::spawn(
        exe,
        &[
            "--config",
            config.to_str().unwrap(),
            "--prefix",
            prefix,
            "--fri-port",
            &port_s,
            "--stats-out",
            stats.to_str().unwrap(),
        ],
    )?;
    let port = p.wait_json_key("fri_port", Duration::from_secs(30))? as u16;
    Ok((p, port))
}

impl ServoRig {
    /// Starts everything and steps until the servo holds command mode.
    pub fn start(tag: &str, config: Option<PathBuf>, conv: KrlConvention) -> Result<Self> {
        let prefix = unique_prefix(tag);
        let config = config.unwrap_or_else(config_path);
        let stats = temp_path(&format!("{prefix}stats.json"));
        let (servo, port) = start_servo(&prefix, &config, &stats, 0)?;
        let cfg = rt_config::Config::load(&config)?;
        let krc = FakeKrc::new("127.0.0.1".parse().unwrap(), port, cfg.fri.period_s, conv)?;
        let ipc = IpcSetup::new(&prefix).config()?;
        let node = create_node(&ipc, "servo-test")?;
        let motion = MotionClient::open(
            &node,
            MotionClientOptions::from_config(&cfg, "servo-test").lockstep(false),
        )?;
        let mut rig = Self {
            servo,
            krc,
            prefix,
            port,
            config,
            stats,
            commanded: Vec::new(),
            last_state: None,
            motion,
            keep: RawKeepAlive::default(),
            steps: 0,
            lease_s: cfg.supervisor.lease_s,
            _node: node,
        };
        if !rig.krc.step_until(500, |k| k.in_command_mode()) {
            return Err(anyhow!("servo never requested command mode"));
        }
        // a few cycles in command mode so the state publisher has run
        rig.wait_state(2000, |s| {
            s.servo_mode == shared_types::state::servo_mode::COMMAND
        })
        .ok_or_else(|| anyhow!("servo never reported command mode"))?;
        Ok(rig)
    }

    /// A fresh command id.
    pub fn id(&mut self) -> u64 {
        self.motion.next_id()
    }

    /// One lockstep cycle; records the commanded joints (and every 25 cycles looks at the
    /// state for the keep-alives of [`RawKeepAlive`]).
    pub fn step(&mut self) -> Option<Cmd> {
        let c = self.krc.step();
        if let Some(c) = &c {
            self.commanded.push(c.cmd.jnt_pos.map(|v| v as f64));
        }
        self.steps += 1;
        if self.steps.is_multiple_of(25) {
            self.state();
        }
        c
    }

    /// Newest published state (drains the subscriber).
    pub fn state(&mut self) -> Option<RobotState> {
        self.last_state = self.motion.poll();
        if let Some(s) = self.last_state {
            self.keep.tick(&mut self.motion, &s);
        }
        self.last_state
    }

    /// Steps (with a short wall pause so helper threads run) until the state satisfies `pred`.
    pub fn wait_state(
        &mut self,
        max_cycles: usize,
        mut pred: impl FnMut(&RobotState) -> bool,
    ) -> Option<RobotState> {
        for i in 0..max_cycles {
            self.step();
            if i % 2 == 0 {
                std::thread::sleep(Duration::from_micros(400));
            }
            if let Some(s) = self.state()
                && pred(&s)
            {
                return Some(s);
            }
        }
        None
    }

    /// Sends a command.
    pub fn send(&mut self, c: MotionCommand) {
        self.keep.sent(&c);
        self.motion.send_raw(&c).expect("send motion command");
    }

    /// Sends a command and steps until the servo has consumed it (accepted or rejected).
    pub fn send_and_wait(&mut self, c: MotionCommand) -> RobotState {
        let id = c.id;
        self.send(c);
        self.wait_state(5000, |s| {
            s.active_id == id || s.result_id == id || s.rejected_id == id
        })
        .unwrap_or_else(|| panic!("command {id} never consumed"))
    }

    /// One cycle in lockstep with the client: steps the KRC, then waits (up to 2 s of wall time)
    /// until the client has the state of that cycle, so robot time never runs ahead of what the
    /// client saw (its keep-alives are computed from it). Returns that state.
    pub fn step_observed(&mut self) -> Option<RobotState> {
        let sent = shared_types::clock::monotonic_ns();
        self.step();
        let end = std::time::Instant::now() + Duration::from_secs(2);
        while std::time::Instant::now() < end {
            if let Some(s) = self.state()
                && s.wall_time_ns >= sent
            {
                return Some(s);
            }
            std::thread::sleep(Duration::from_micros(100));
        }
        None
    }

    /// Steps in lockstep with the client ([`step_observed`](Self::step_observed)), keeping its
    /// active motion alive, until motion `t` is over; its terminal status, or None after
    /// `max_cycles`.
    pub fn run_until_over(&mut self, t: &MotionTicket, max_cycles: usize) -> Option<MotionStatus> {
        for _ in 0..max_cycles {
            self.step_observed();
            if self.motion.keep_alive().expect("keep-alive") {
                self.wait_lease_taken();
            }
            let st = self.motion.status(t);
            if st.is_terminal() {
                return Some(st);
            }
        }
        None
    }

    /// Waits (wall clock, at most 2 s) until the servo's state shows a lease with at least half the
    /// client's lease left: the KRC is stepped as fast as the test runs, so on a loaded machine
    /// it could otherwise outrun a keep-alive the servo's helper thread has not yet taken, and a
    /// motion kept alive would expire.
    fn wait_lease_taken(&mut self) {
        let half_lease_ns = (self.lease_s * 0.5e9) as u64;
        let end = std::time::Instant::now() + Duration::from_secs(2);
        while std::time::Instant::now() < end {
            match self.motion.poll() {
                Some(s)
                    if s.active_id == 0
                        || s.valid_until_robot_time_ns >= s.robot_time_ns + half_lease_ns =>
                {
                    self.last_state = Some(s);
                    return;
                }
                Some(s) => self.last_state = Some(s),
                None => {}
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// Robot time of the servo's last state, ns.
    pub fn now_ns(&mut self) -> u64 {
        self.state().map_or(0, |s| s.robot_time_ns)
    }

    /// SIGTERM the servo (stepping the KRC so the orderly stop can finish) and read its stats.
    pub fn stop(&mut self) -> serde_json::Value {
        // SAFETY: kill(2) on our child.
        unsafe { libc::kill(self.servo.pid() as libc::pid_t, libc::SIGTERM) };
        for _ in 0..3000 {
            if !self.servo.running() {
                break;
            }
            self.krc.step();
        }
        self.servo.terminate(Duration::from_secs(5));
        let text = std::fs::read_to_string(&self.stats).unwrap_or_default();
        serde_json::from_str(&text).unwrap_or(serde_json::Value::Null)
    }
}

/// Largest per-cycle acceleration of a commanded sequence, rad/s².
pub fn max_accel(cmds: &[JointVector], period_s: f64) -> f64 {
    cmds.windows(3)
        .flat_map(|w| {
            (0..7).map(move |j| ((w[2][j] - 2.0 * w[1][j] + w[0][j]) / (period_s * period_s)).abs())
        })
        .fold(0.0, f64::max)
}

/// Largest per-cycle velocity, rad/s.
pub fn max_velocity(cmds: &[JointVector], period_s: f64) -> f64 {
    cmds.windows(2)
        .flat_map(|w| (0..7).map(move |j| ((w[1][j] - w[0][j]) / period_s).abs()))
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    //! The motion client's status table against the real servo (the unit tests in
    //! `tidyarm-client` check it against synthetic states).
    use super::*;
    use fri_servo::peer::rest_to_rest;
    use shared_types::state::stop_cause;
    use shared_types::trajectory::RejectReason;

    fn rig(tag: &str) -> ServoRig {
        ServoRig::start(tag, None, KrlConvention::Stanford).expect("servo rig")
    }

    #[test]
    fn client_motion_finishes_kept_alive_with_the_short_lease() {
        let mut r = rig("client_finish");
        let q0 = r.state().unwrap().q_cmd_rad;
        // 2 s of motion on a 0.3 s lease: only the keep-alives carry it to the end.
        let c = rest_to_rest(0, q0, 0.2, 2.0, 0);
        let t = r.motion.begin(&[c]).unwrap();
        let st = r.run_until_over(&t, 3000).expect("over");
        let MotionStatus::Finished {
            started_robot_ns,
            ended_robot_ns,
        } = st
        else {
            panic!("{st:?}");
        };
        assert!(started_robot_ns >= t.sent_robot_time_ns);
        let dur = (ended_robot_ns - started_robot_ns) as f64 * 1e-9;
        assert!((dur - 2.0).abs() < 0.01, "{dur} s by the servo's clock");
        assert!(
            r.motion.keepalives_sent() >= 90,
            "{}",
            r.motion.keepalives_sent()
        );
        assert!(
            (r.krc.q[0] - c.knots[2].q_rad[0]).abs() < 1e-5,
            "at the goal"
        );
    }

    #[test]
    fn a_forgotten_motion_stops_within_the_lease() {
        let mut r = rig("client_expiry");
        let q0 = r.state().unwrap().q_cmd_rad;
        let t = r.motion.begin(&[rest_to_rest(0, q0, 0.6, 3.0, 0)]).unwrap();
        assert!(r.run_until_over(&t, 500).is_none(), "runs a second");
        r.motion.forget();
        let forgot = r.now_ns();
        let mut stopping_at = None;
        for _ in 0..1000 {
            if let Some(s) = r.step_observed()
                && stopping_at.is_none()
                && matches!(r.motion.status(&t), MotionStatus::Stopping { .. })
            {
                stopping_at = Some(s.robot_time_ns);
            }
            if r.motion.status(&t).is_terminal() {
                break;
            }
        }
        assert_eq!(
            r.motion.status(&t),
            MotionStatus::Stopped {
                cause: stop_cause::EXPIRED
            }
        );
        let after = stopping_at.expect("decelerated first") - forgot;
        assert!(
            after <= 300_000_000 + 10_000_000,
            "{after} ns after the last keep-alive"
        );
    }

    #[test]
    fn a_discontinuous_trajectory_is_rejected_and_a_hold_stops() {
        let mut r = rig("client_reject_hold");
        let q0 = r.state().unwrap().q_cmd_rad;
        let mut bad = rest_to_rest(0, q0, 0.3, 2.0, 0);
        bad.knots[0].q_rad[0] += 0.05;
        let t = r.motion.begin(&[bad]).unwrap();
        assert_eq!(
            r.run_until_over(&t, 1000),
            Some(MotionStatus::Rejected {
                id: t.first_id,
                reason: Some(RejectReason::DiscontinuousStart)
            })
        );
        let t = r.motion.begin(&[rest_to_rest(0, q0, 0.6, 3.0, 0)]).unwrap();
        assert!(r.run_until_over(&t, 400).is_none());
        r.motion.hold().unwrap();
        assert_eq!(
            r.run_until_over(&t, 3000),
            Some(MotionStatus::Stopped {
                cause: stop_cause::HOLD_COMMAND
            })
        );
    }
}
