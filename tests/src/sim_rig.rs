//! A real `fri-servo` and a real `robot-sim run --clock lockstep` on a unique prefix, with a
//! [`MotionClient`] that is a lockstep-clock participant: robot time advances one cycle per
//! [`SimRig::tick`] and holds in between. A raw command sent with `valid_until_robot_time_ns =
//! u64::MAX` ("no expiry" in these tests) is kept alive by the rig, since the servo caps every
//! lease at `servo.lease_max_s` ([`RawKeepAlive`]).

use crate::servo_rig::{RawKeepAlive, start_servo};
use crate::{Proc, bin, config_path, temp_path, unique_prefix};
use anyhow::{Result, anyhow};
use iceoryx2::prelude::*;
use shared_types::ipc::{IpcSetup, create_node};
use shared_types::motion::MotionCommand;
use shared_types::state::{RobotState, servo_mode};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tidyarm_client::motion::{MotionClient, MotionClientOptions, MotionError};

/// Wall time one tick waits for the cycle it let go.
const TICK_WAIT: Duration = Duration::from_millis(200);

/// Servo + simulator + motion client.
pub struct SimRig {
    /// fri-servo.
    pub servo: Proc,
    /// robot-sim run.
    pub sim: Proc,
    /// Prefix.
    pub prefix: String,
    /// Servo port.
    pub port: u16,
    /// Config file.
    pub config: PathBuf,
    /// Servo stats file.
    pub servo_stats: PathBuf,
    /// Simulator stats file.
    pub sim_stats: PathBuf,
    /// Every state seen, in order (deduplicated by cycle).
    pub states: Vec<RobotState>,
    /// The motion client (lockstep participant).
    pub motion: MotionClient,
    keep: RawKeepAlive,
    _node: Node<ipc::Service>,
}

/// Starts `robot-sim run --clock lockstep` against the servo on `port`.
pub fn start_sim(
    prefix: &str,
    config: &Path,
    port: u16,
    stats: &Path,
    extra: &[&str],
) -> Result<Proc> {
    let port_s = port.to_string();
    let mut args = vec![
        "run",
        "--config",
        config.to_str().unwrap(),
        "--clock",
        "lockstep",
        "--prefix",
        prefix,
        "--fri-port",
        &port_s,
        "--stats-out",
        stats.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let mut p = Proc::spawn(bin("robot-sim", "robot-sim"), &args)?;
    p.wait_json_key("krc_port", Duration::from_secs(60))?;
    Ok(p)
}

impl SimRig {
    /// Starts everything and waits until the servo commands the simulated KRC.
    pub fn start(tag: &str, config: Option<PathBuf>) -> Result<Self> {
        Self::start_with(tag, config, &[])
    }

    /// [`SimRig::start`] with extra `robot-sim run` arguments.
    pub fn start_with(tag: &str, config: Option<PathBuf>, sim_args: &[&str]) -> Result<Self> {
        let prefix = unique_prefix(tag);
        let config = config.unwrap_or_else(config_path);
        let servo_stats = temp_path(&format!("{prefix}servo.json"));
        let sim_stats = temp_path(&format!("{prefix}sim.json"));
        // the client registers (busy) first so robot time does not run away before it watches
        let ipc = IpcSetup::new(&prefix).config()?;
        let node = create_node(&ipc, "servo-sim-test")?;
        let cfg = rt_config::Config::load(&config)?;
        let motion = MotionClient::open(
            &node,
            MotionClientOptions::from_config(&cfg, "servo-sim-test"),
        )?;
        let (servo, port) = start_servo(&prefix, &config, &servo_stats, 0)?;
        let sim = start_sim(&prefix, &config, port, &sim_stats, sim_args)?;
        let mut rig = Self {
            servo,
            sim,
            prefix,
            port,
            config,
            servo_stats,
            sim_stats,
            states: Vec::new(),
            motion,
            keep: RawKeepAlive::default(),
            _node: node,
        };
        rig.wait(Duration::from_secs(60), |s| {
            s.servo_mode == servo_mode::COMMAND
        })
        .ok_or_else(|| anyhow!("the servo never commanded the simulated KRC"))?;
        Ok(rig)
    }

    /// A fresh id.
    pub fn id(&mut self) -> u64 {
        self.motion.next_id()
    }

    fn record(&mut self) {
        for s in self.motion.received() {
            if self.states.last().is_none_or(|l| l.cycle != s.cycle) {
                self.states.push(*s);
            }
        }
    }

    /// Lets robot time advance by one cycle and returns the newest state (None before the first).
    pub fn tick(&mut self) -> Option<RobotState> {
        match self.motion.tick(TICK_WAIT) {
            Ok(_) | Err(MotionError::NoState) => {}
            Err(e) => panic!("{e}"),
        }
        self.record();
        let latest = self.motion.latest().copied();
        if let Some(s) = &latest {
            self.keep.tick(&mut self.motion, s);
        }
        latest
    }

    /// Ticks until `pred` holds (or the wall-time timeout).
    pub fn wait(
        &mut self,
        timeout: Duration,
        mut pred: impl FnMut(&RobotState) -> bool,
    ) -> Option<RobotState> {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if let Some(s) = self.tick()
                && pred(&s)
            {
                return Some(s);
            }
        }
        None
    }

    /// Sends a command (robot time is held while it travels; the servo's helper picks it up in
    /// wall time) and waits until the servo consumed it.
    pub fn send_and_wait(&mut self, c: MotionCommand) -> RobotState {
        let id = c.id;
        self.keep.sent(&c);
        self.motion.send_raw(&c).expect("send");
        std::thread::sleep(Duration::from_millis(2));
        self.wait(Duration::from_secs(20), |s| {
            s.active_id == id || s.result_id == id || s.rejected_id == id
        })
        .unwrap_or_else(|| panic!("command {id} never consumed"))
    }

    /// Sends without waiting.
    pub fn send(&mut self, c: MotionCommand) {
        self.keep.sent(&c);
        self.motion.send_raw(&c).expect("send");
    }

    /// Releases the clock for good (e.g. before killing a process the test waits on).
    pub fn release_clock(&mut self) {
        self.motion.release_clock();
    }

    /// Stops both processes (servo first by SIGTERM, while the simulator keeps answering).
    pub fn stop(&mut self) -> (serde_json::Value, serde_json::Value) {
        self.release_clock();
        let ok = self.servo.terminate(Duration::from_secs(10));
        let _ = self.sim.terminate(Duration::from_secs(10));
        let read = |p: &Path| {
            std::fs::read_to_string(p)
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok())
                .unwrap_or(serde_json::Value::Null)
        };
        let _ = ok;
        (read(&self.servo_stats), read(&self.sim_stats))
    }
}
