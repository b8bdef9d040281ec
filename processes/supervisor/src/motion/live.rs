//! Live execution of the motion benchmark: `fri-servo` and `robot-sim run --clock lockstep` as
//! child processes on a private iceoryx2 prefix (ports 0, read from their JSON port lines);
//! moves go out as `MotionCommand`s (Trajectory + Appends, KeepAlives while running) and the
//! executed motion is read back from `robot/state`.
//!
//! The bench registers on `sim/clock` and is busy except while it waits for the next state, so
//! in lockstep robot time advances only while it is looking (and never while it plans).

use anyhow::{Context, Result, anyhow, bail};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use rt_config::Config;
use shared_types::ipc::{ClockParticipant, IpcSetup, create_node};
use shared_types::kinematics::{JOINTS, Lbr4};
use shared_types::motion::MotionCommand;
use shared_types::services::{PubSub, open_robot_motion, open_robot_state};
use shared_types::state::{RobotState, motion_result, servo_mode};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use super::bench::{BenchOptions, Executed, Executor, GuardStop, Sample};
use super::commands::KeepAliveTimer;
use super::plan::PlannedMove;
use super::sequence::SequenceMove;

/// How long each command and keep-alive keeps the motion valid (robot time). Keep-alives go
/// out at `supervisor.keepalive_hz` of robot time, so a hung bench stops the arm within this.
const KEEPALIVE_HORIZON_S: f64 = 5.0;

/// A child process that is killed when dropped.
pub(crate) struct ChildProc {
    name: &'static str,
    child: Child,
    lines: mpsc::Receiver<String>,
    /// Every stdout line seen so far (a later query may ask for an earlier line).
    seen: Vec<String>,
}

impl ChildProc {
    pub(crate) fn spawn(
        name: &'static str,
        exe: &Path,
        args: &[String],
        log: &Path,
    ) -> Result<Self> {
        let log_file =
            std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
        let mut child = Command::new(exe)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::from(log_file))
            .spawn()
            .with_context(|| format!("starting {}", exe.display()))?;
        let out = child
            .stdout
            .take()
            .ok_or_else(|| anyhow!("no stdout of {name}"))?;
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Ok(Self {
            name,
            child,
            lines: rx,
            seen: Vec::new(),
        })
    }

    fn wait_key(&mut self, key: &str, timeout: Duration) -> Result<u64> {
        let v = self.wait_json(key, timeout)?;
        v.get(key)
            .and_then(|x| x.as_u64())
            .ok_or_else(|| anyhow!("{} printed {key} = {v}, not a number", self.name))
    }

    /// The first JSON line of stdout with `key` (seen before or arriving within `timeout`).
    pub(crate) fn wait_json(&mut self, key: &str, timeout: Duration) -> Result<serde_json::Value> {
        let has = |line: &str| {
            serde_json::from_str::<serde_json::Value>(line)
                .ok()
                .filter(|v| v.get(key).is_some())
        };
        if let Some(v) = self.seen.iter().find_map(|l| has(l)) {
            return Ok(v);
        }
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                bail!(
                    "unable to start {} since it printed no {{\"{key}\": …}} line within {timeout:?}",
                    self.name
                );
            }
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    let found = has(&line);
                    self.seen.push(line);
                    if let Some(v) = found {
                        return Ok(v);
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => continue,
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    bail!(
                        "unable to start {} since it exited before printing {key}",
                        self.name
                    )
                }
            }
        }
    }

    pub(crate) fn terminate(&mut self) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for ChildProc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.terminate();
        }
    }
}

/// Finds a workspace binary next to the running one (target/<profile>/).
pub(crate) fn sibling_binary(name: &str) -> Result<PathBuf> {
    let me = std::env::current_exe().context("locating the supervisor executable")?;
    let mut dir = me.parent().map(Path::to_path_buf).unwrap_or_default();
    for _ in 0..2 {
        let p = dir.join(name);
        if p.is_file() {
            return Ok(p);
        }
        // Test executables live in target/<profile>/deps.
        dir = dir.parent().map(Path::to_path_buf).unwrap_or_default();
    }
    bail!(
        "unable to find the {name} binary next to {} (build it: cargo build -p {name})",
        me.display()
    )
}

/// The live executor.
pub struct LiveRun {
    prefix: String,
    ipc: iceoryx2::config::Config,
    servo: Option<ChildProc>,
    sim: Option<ChildProc>,
    _node: Node<ipc::Service>,
    _motion: PubSub<MotionCommand>,
    _state: PubSub<RobotState>,
    publ: Publisher<ipc::Service, MotionCommand, ()>,
    sub: Subscriber<ipc::Service, RobotState, ()>,
    clock: ClockParticipant,
    last: Option<RobotState>,
    next_id: u64,
    arm: Lbr4,
    keepalive_hz: f64,
    t0_ns: u64,
    rejected_seen: u64,
    override_cycles_seen: u64,
    commands_rejected_base: u64,
}

impl LiveRun {
    /// Starts fri-servo and robot-sim (lockstep) on a private prefix and waits for command mode.
    pub fn start(opts: &BenchOptions, cfg: &Config) -> Result<Self> {
        Self::start_with(opts, cfg, &[])
    }

    /// [`start`](Self::start) with more `robot-sim run` arguments (e.g. `--scenario FILE`).
    pub fn start_with(opts: &BenchOptions, cfg: &Config, sim_args: &[String]) -> Result<Self> {
        std::fs::create_dir_all(&opts.out)
            .with_context(|| format!("creating {}", opts.out.display()))?;
        let prefix = opts
            .prefix
            .clone()
            .unwrap_or_else(|| format!("mbench{}_", std::process::id()));
        let config = opts.config.to_string_lossy().to_string();
        let mut servo = ChildProc::spawn(
            "fri-servo",
            &sibling_binary("fri-servo")?,
            &[
                "--config".into(),
                config.clone(),
                "--prefix".into(),
                prefix.clone(),
                "--fri-port".into(),
                "0".into(),
                "--stats-out".into(),
                opts.out
                    .join("servo-stats.json")
                    .to_string_lossy()
                    .to_string(),
            ],
            &opts.out.join("fri-servo.log"),
        )?;
        let port = servo.wait_key("fri_port", Duration::from_secs(30))?;
        let mut sim = ChildProc::spawn(
            "robot-sim",
            &sibling_binary("robot-sim")?,
            &[
                "run".into(),
                "--config".into(),
                config,
                "--clock".into(),
                "lockstep".into(),
                "--prefix".into(),
                prefix.clone(),
                "--fri-port".into(),
                port.to_string(),
                "--stats-out".into(),
                opts.out
                    .join("sim-stats.json")
                    .to_string_lossy()
                    .to_string(),
            ]
            .into_iter()
            .chain(sim_args.iter().cloned())
            .collect::<Vec<_>>(),
            &opts.out.join("robot-sim.log"),
        )?;
        sim.wait_key("krc_port", Duration::from_secs(30))?;
        let ipc = IpcSetup::new(&prefix)
            .config()
            .map_err(|e| anyhow!("{e}"))?;
        let node = create_node(&ipc, "motion-bench").map_err(|e| anyhow!("{e}"))?;
        let motion = open_robot_motion(&node).map_err(|e| anyhow!("{e}"))?;
        let state = open_robot_state(&node).map_err(|e| anyhow!("{e}"))?;
        let publ = motion
            .publisher_builder()
            .create()
            .map_err(|e| anyhow!("robot/motion publisher: {e:?}"))?;
        let sub = state
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("robot/state subscriber: {e:?}"))?;
        let clock = ClockParticipant::new(&node, "motion-bench", 0).map_err(|e| anyhow!("{e}"))?;
        let mut me = Self {
            prefix: prefix.clone(),
            ipc,
            servo: Some(servo),
            sim: Some(sim),
            _node: node,
            _motion: motion,
            _state: state,
            publ,
            sub,
            clock,
            last: None,
            next_id: 100,
            arm: Lbr4::new(cfg.cell.t_flange_tool.isometry()),
            keepalive_hz: cfg.supervisor.keepalive_hz,
            t0_ns: 0,
            rejected_seen: 0,
            override_cycles_seen: 0,
            commands_rejected_base: 0,
        };
        let s = me
            .wait(Duration::from_secs(60), |s| {
                s.servo_mode == servo_mode::COMMAND
            })
            .context("waiting for the servo to command the simulated KRC")?;
        me.t0_ns = s.robot_time_ns;
        me.commands_rejected_base = s.stats.commands_rejected;
        me.override_cycles_seen = s.stats.speed_override_cycles;
        Ok(me)
    }

    /// Newest state (drains the subscriber).
    pub fn poll(&mut self) -> Option<RobotState> {
        while let Ok(Some(s)) = self.sub.receive() {
            self.last = Some(*s.payload());
        }
        self.last
    }

    /// Lets robot time advance briefly (idle), then freezes it again (busy) and reads the state.
    /// Lets robot time advance by exactly one cycle (the simulator's lockstep barrier counts
    /// it: `IDLE_FOR 1`) and returns the state of that cycle, so robot time measured here does
    /// not depend on how long this process waited for the CPU.
    pub fn tick(&mut self) -> Option<RobotState> {
        let now = self.last.map_or(0, |s| s.robot_time_ns);
        let _ = self.clock.set_idle_for(1, now);
        let t0 = Instant::now();
        let mut fresh = false;
        while !fresh && t0.elapsed() < Duration::from_millis(200) {
            while let Ok(Some(s)) = self.sub.receive() {
                fresh |= s.payload().robot_time_ns > now;
                self.last = Some(*s.payload());
            }
            if !fresh {
                std::thread::yield_now();
            }
        }
        let _ = self.clock.set_busy(now);
        self.poll()
    }

    /// Ticks until `pred` accepts a state (`timeout` of wall time).
    pub fn wait(
        &mut self,
        timeout: Duration,
        mut pred: impl FnMut(&RobotState) -> bool,
    ) -> Result<RobotState> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(s) = self.tick()
                && pred(&s)
            {
                return Ok(s);
            }
        }
        bail!("timed out after {timeout:?}")
    }

    fn send(&mut self, c: MotionCommand) -> Result<()> {
        self.publ
            .send_copy(c)
            .map(|_| ())
            .map_err(|e| anyhow!("sending motion command {}: {e:?}", c.id))
    }

    /// Robot time (ns) the run's `t` counts from.
    pub fn t0_ns(&self) -> u64 {
        self.t0_ns
    }

    /// The iceoryx2 prefix of the run.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The iceoryx2 config of the run (its prefix).
    pub fn ipc(&self) -> &iceoryx2::config::Config {
        &self.ipc
    }

    /// The run's iceoryx2 node (for more ports on the same thread).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self._node
    }

    /// A JSON line robot-sim printed with `key` (e.g. `gripper_pty`).
    pub fn sim_json(&mut self, key: &str, timeout: Duration) -> Result<serde_json::Value> {
        self.sim
            .as_mut()
            .ok_or_else(|| anyhow!("robot-sim is not running"))?
            .wait_json(key, timeout)
    }

    /// Stops the children.
    pub fn shutdown(&mut self) {
        let _ = self.clock.set_idle(0);
        if let Some(mut s) = self.sim.take() {
            s.terminate();
        }
        if let Some(mut s) = self.servo.take() {
            s.terminate();
        }
    }
}

impl Drop for LiveRun {
    fn drop(&mut self) {
        self.shutdown();
    }
}

impl Executor for LiveRun {
    fn mode(&self) -> &'static str {
        "live: robot-sim (lockstep clock) through fri-servo"
    }

    fn execute(&mut self, mv: &PlannedMove, _seq: &SequenceMove, _t0_s: f64) -> Result<Executed> {
        let start = self.poll().ok_or_else(|| anyhow!("no robot state"))?;
        let mut ka = KeepAliveTimer::new(self.keepalive_hz, KEEPALIVE_HORIZON_S);
        let first = self.next_id;
        let cmds = mv.commands(first, ka.valid_until(start.robot_time_ns));
        self.next_id += cmds.len() as u64 + 1;
        let last_id = first + cmds.len() as u64 - 1;
        let ka_id_base = self.next_id;
        self.next_id += 100_000;
        let mut ka_n = 0;
        for c in &cmds {
            let mut c = *c;
            c.stamp_robot_time_ns = start.robot_time_ns;
            c.stamp_wall_ns = shared_types::clock::monotonic_ns();
            self.send(c)?;
        }
        // The move's robot time counts from the cycle the servo started the trajectory (its
        // own trajectory clock): in lockstep the cycles before the servo's helper thread hands
        // it the command are an artefact of a loaded test machine, not motion.
        let mut t_start_ns = start.robot_time_ns;
        let mut started = false;
        let mut samples = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(120);
        let end_state = loop {
            if Instant::now() > deadline {
                bail!("move {} did not finish within 120 s of wall time", mv.name);
            }
            let Some(s) = self.tick() else { continue };
            if !started
                && s.active_id >= first
                && s.active_id <= last_id
                && s.traj_time_s.is_finite()
            {
                started = true;
                t_start_ns = s
                    .robot_time_ns
                    .saturating_sub((s.traj_time_s.max(0.0) * 1e9).round() as u64)
                    .max(start.robot_time_ns);
            }
            if s.speed_override != 0 && std::env::var_os("TIDYARM_DEBUG_OVERRIDE").is_some() {
                eprintln!(
                    "override t {:.3} scale {:.3} v {:.4} traj {:.3}/{:.3} active {}",
                    self.t(&s),
                    s.time_scale,
                    s.tcp_speed_mps,
                    s.traj_time_s,
                    s.traj_duration_s,
                    s.active_id
                );
            }
            if s.robot_time_ns >= t_start_ns
                && samples.last().is_none_or(|p: &Sample| p.t_s < self.t(&s))
            {
                let tcp = self.arm.fk_tool(&s.q_msr_rad).translation.vector;
                samples.push(Sample {
                    t_s: self.t(&s),
                    q: s.q_msr_rad,
                    qd: s.qd_cmd_radps,
                    tcp: tcp.into(),
                    tcp_speed_mps: s.tcp_speed_mps,
                });
            }
            if s.rejected_id >= first
                && s.rejected_id <= last_id
                && s.rejected_id != self.rejected_seen
            {
                self.rejected_seen = s.rejected_id;
                bail!(
                    "the servo rejected command {} of move {} (reason code {})",
                    s.rejected_id,
                    mv.name,
                    s.reject_reason
                );
            }
            let ours = s.result_id >= first && s.result_id <= last_id;
            if ours {
                match s.result {
                    motion_result::FINISHED
                    | motion_result::GUARD_TRIGGERED
                    | motion_result::STOPPED
                        if s.result_id == last_id || s.result != motion_result::FINISHED =>
                    {
                        break s;
                    }
                    motion_result::ABORTED => bail!(
                        "move {} aborted by the servo (stop cause {})",
                        mv.name,
                        s.stop_cause
                    ),
                    _ => {}
                }
            }
            if let Some(k) = ka.poll(s.robot_time_ns, ka_id_base + ka_n, s.active_id.max(first)) {
                ka_n += 1;
                self.send(k)?;
            }
        };
        eprintln!(
            "motion-bench: live: {} ended with result {} (stop cause {}, guard {} at {:.1} N), robot time {:.3} s, speed-override cycles so far {}",
            mv.name,
            end_state.result,
            end_state.stop_cause,
            end_state.guard_triggered,
            end_state.guard_force_n,
            (end_state.robot_time_ns.saturating_sub(t_start_ns)) as f64 * 1e-9,
            end_state.stats.speed_override_cycles
        );
        if end_state.result == motion_result::STOPPED {
            bail!(
                "move {} stopped early (stop cause {})",
                mv.name,
                end_state.stop_cause
            );
        }
        // Settle: a few cycles at rest.
        let settled = self.wait(Duration::from_secs(10), |s| {
            s.qd_cmd_radps.iter().all(|v| v.abs() < 1e-6)
        })?;
        let guard = (end_state.result == motion_result::GUARD_TRIGGERED).then(|| {
            // Overshoot: how far the TCP travelled from the trigger to standstill.
            let stop = self.arm.fk_tool(&settled.q_msr_rad).translation.vector;
            let trig = nalgebra::Vector3::from(end_state.guard_tcp_pos_m);
            GuardStop {
                move_name: mv.name.clone(),
                force_n: end_state.guard_force_n,
                overshoot_m: (stop - trig).norm(),
            }
        });
        let overrides = settled
            .stats
            .speed_override_cycles
            .saturating_sub(self.override_cycles_seen);
        self.override_cycles_seen = settled.stats.speed_override_cycles;
        let mut end_q = settled.q_cmd_rad;
        for j in 0..JOINTS {
            if !end_q[j].is_finite() {
                end_q[j] = settled.q_msr_rad[j];
            }
        }
        Ok(Executed {
            samples,
            end_q,
            duration_s: (end_state.robot_time_ns.saturating_sub(t_start_ns)) as f64 * 1e-9,
            guard,
            rejections: settled
                .stats
                .commands_rejected
                .saturating_sub(self.commands_rejected_base),
            speed_override_cycles: overrides,
        })
    }
}

impl LiveRun {
    /// Robot time of a state since the run started, s.
    pub fn t(&self, s: &RobotState) -> f64 {
        s.robot_time_ns.saturating_sub(self.t0_ns) as f64 * 1e-9
    }
}
