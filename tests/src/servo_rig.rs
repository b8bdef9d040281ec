//! A real `fri-servo` process driven by an in-test lockstep KRC (`fri_servo::testkit::FakeKrc`)
//! plus a [`MotionClient`] (no `sim/clock`: the test steps the KRC itself), for
//! `tests/tests/servo_*.rs`. Commands go out raw ([`MotionClient::send_raw`]): these tests give
//! the servo exactly what they mean to, ids and leases included.

use crate::{Proc, bin, config_path, temp_path, unique_prefix};
use anyhow::{Result, anyhow};
use fri_servo::testkit::FakeKrc;
use iceoryx2::prelude::*;
use rt_config::KrlConvention;
use shared_types::fri::Cmd;
use shared_types::ipc::{IpcSetup, create_node};
use shared_types::kinematics::JointVector;
use shared_types::motion::MotionCommand;
use shared_types::state::RobotState;
use std::path::PathBuf;
use std::time::Duration;
use tidyarm_client::motion::{MotionClient, MotionClientOptions};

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

    /// One lockstep cycle; records the commanded joints.
    pub fn step(&mut self) -> Option<Cmd> {
        let c = self.krc.step();
        if let Some(c) = &c {
            self.commanded.push(c.cmd.jnt_pos.map(|v| v as f64));
        }
        c
    }

    /// Newest published state (drains the subscriber).
    pub fn state(&mut self) -> Option<RobotState> {
        self.last_state = self.motion.poll();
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
