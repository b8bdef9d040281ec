//! The live executor of `motion-bench` and the showcase: a simulated cell ([`SimCell`], lockstep
//! clock, an empty table) and the one motion client (`tidyarm_client::motion::MotionClient`), as
//! the application drives a real cell. Each planned move goes out with
//! [`MotionClient::begin`] (a `Trajectory` and its `Append`s); then the executor ticks one cycle
//! of robot time at a time — keep-alives go out on the client's lease (`[supervisor] lease_s`,
//! at `keepalive_hz`) — records every state and reads the end from [`MotionClient::status`].
//!
//! The client is a lockstep participant, busy except while it ticks, so robot time advances
//! only while the executor looks (never while it plans), exactly one cycle per tick.
//!
//! A move's robot time counts from the cycle the servo started it (its trajectory clock,
//! `started_robot_ns` of the status): in lockstep the cycles before the servo's helper thread
//! hands it the command are an artefact of a loaded machine, not motion. Its samples start with
//! the first cycle after sending, so the showcase can measure the pickup lag.

use anyhow::{Context, Result, anyhow, bail};
use iceoryx2::prelude::*;
use rt_config::Config;
use shared_types::kinematics::Lbr4;
use shared_types::state::{RobotState, servo_mode, stop_cause};
use std::path::Path;
use std::time::{Duration, Instant};
use supervisor::motion::execute::{Executed, Executor, GuardStop, Sample};
use supervisor::motion::plan::PlannedMove;
use supervisor::motion::sequence::SequenceMove;
use tidyarm_client::motion::{MotionClient, MotionClientOptions, MotionStatus};

use crate::cell::{Clock, SimCell, SimCellOptions};

/// Wall time the servo may take to command the simulated KRC after the cell is up.
const COMMAND_MODE_TIMEOUT: Duration = Duration::from_secs(60);
/// Wall time one move may take at most (a watchdog against a stalled cell).
const MOVE_WALL_TIMEOUT: Duration = Duration::from_secs(120);
/// Wall time one tick waits for the next cycle's state before it checks the watchdog again.
const TICK_WAIT: Duration = Duration::from_millis(200);
/// Wall time the arm may take to come to rest after a move ended.
const SETTLE_TIMEOUT: Duration = Duration::from_secs(10);
/// Commanded joint speed below which the arm is at rest, rad/s.
const AT_REST_RADPS: f64 = 1e-6;

/// Moves executed on a simulated cell through `fri-servo`.
pub struct CellExecutor {
    name: &'static str,
    // Field order is drop order: the client's ports before their node, both before the cell.
    motion: MotionClient,
    _node: Node<ipc::Service>,
    cell: Option<SimCell>,
    arm: Lbr4,
    /// Robot time the run's `t` counts from (the servo commanding the KRC), ns.
    t0_ns: u64,
    /// The servo's speed-override counter after the previous move settled.
    override_cycles_seen: u64,
}

impl CellExecutor {
    /// Starts a simulated cell in `out` (lockstep, no scenario; `prefix` or a fresh one) from
    /// the configuration file `config` (`cfg`, loaded), opens the motion client `name` (its
    /// iceoryx2 node and `sim/clock` participant) on it and waits until the servo commands the
    /// simulated KRC.
    pub fn start(
        name: &'static str,
        config: &Path,
        out: &Path,
        prefix: Option<String>,
        cfg: &Config,
    ) -> Result<Self> {
        let mut opts = SimCellOptions::new(config, out).clock(Clock::Lockstep);
        if let Some(p) = prefix {
            opts = opts.prefix(p);
        }
        let cell = SimCell::start(opts).context("unable to start the simulated cell")?;
        let node = shared_types::ipc::create_node(&cell.ipc().config()?, name)?;
        let mut motion =
            MotionClient::open(&node, MotionClientOptions::from_config(cell.config(), name))?;
        let s = motion
            .wait_until(COMMAND_MODE_TIMEOUT, |s| {
                s.servo_mode == servo_mode::COMMAND
            })
            .context(
                "unable to start executing since the servo never commanded the simulated KRC",
            )?;
        tracing::info!(
            "{name}: the servo commands the simulated KRC at robot time {:.3} s (cell {}, prefix {})",
            s.robot_time_ns as f64 * 1e-9,
            cell.out_dir().display(),
            cell.prefix()
        );
        Ok(Self {
            name,
            motion,
            _node: node,
            cell: Some(cell),
            arm: Lbr4::new(cfg.cell.t_flange_tool.isometry()),
            t0_ns: s.robot_time_ns,
            override_cycles_seen: s.stats.speed_override_cycles,
        })
    }

    /// Robot time of a state since the run started, s.
    pub fn t(&self, s: &RobotState) -> f64 {
        s.robot_time_ns.saturating_sub(self.t0_ns) as f64 * 1e-9
    }

    /// Stops the cell (every process exits: the servo and robot-sim write their statistics
    /// files, `OUT/servo-stats.json` and `OUT/sim-stats.json`). Robot time runs freely from
    /// here, so nothing waits on the executor while the processes stop.
    pub fn shutdown(&mut self) {
        self.motion.release_clock();
        if let Some(cell) = self.cell.take() {
            drop(cell);
        }
    }

    fn sample(&self, s: &RobotState) -> Sample {
        Sample {
            t_s: self.t(s),
            q: s.q_msr_rad,
            qd: s.qd_cmd_radps,
            tcp: self.arm.fk_tool(&s.q_msr_rad).translation.vector.into(),
            tcp_speed_mps: s.tcp_speed_mps,
        }
    }
}

impl Drop for CellExecutor {
    fn drop(&mut self) {
        self.shutdown();
    }
}

impl Executor for CellExecutor {
    fn mode(&self) -> &'static str {
        "live: robot-sim (lockstep clock) through fri-servo"
    }

    fn execute(&mut self, mv: &PlannedMove, _seq: &SequenceMove, _t0_s: f64) -> Result<Executed> {
        let sent = *self.motion.latest().ok_or_else(|| {
            anyhow!(
                "unable to execute move {} since no robot state arrived",
                mv.name
            )
        })?;
        // Ids, lease and stamps are the client's.
        let cmds = mv.commands(1, 0);
        let ticket = self
            .motion
            .begin(&cmds)
            .with_context(|| format!("unable to send move {}", mv.name))?;
        let mut samples: Vec<Sample> = Vec::new();
        let mut started_ns = ticket.sent_robot_time_ns;
        let deadline = Instant::now() + MOVE_WALL_TIMEOUT;
        let (status, end) = loop {
            if Instant::now() > deadline {
                bail!(
                    "unable to finish move {} since it did not end within {MOVE_WALL_TIMEOUT:?} of wall time (robot time {:.3} s)",
                    mv.name,
                    self.motion.robot_time_ns() as f64 * 1e-9
                );
            }
            let tick = self.motion.tick(TICK_WAIT)?;
            for s in self.motion.received() {
                if samples.last().is_none_or(|p| p.t_s < self.t(s)) {
                    samples.push(self.sample(s));
                }
            }
            match self.motion.status(&ticket) {
                MotionStatus::Running {
                    started_robot_ns, ..
                } => started_ns = started_robot_ns,
                st if st.is_terminal() => break (st, tick.state),
                _ => {}
            }
        };
        let ended_ns = match status {
            MotionStatus::Finished {
                started_robot_ns,
                ended_robot_ns,
            } => {
                started_ns = started_robot_ns;
                ended_robot_ns
            }
            MotionStatus::GuardTriggered { .. } => end.robot_time_ns,
            MotionStatus::Rejected { id, reason } => bail!(
                "the servo rejected command {id} of move {} ({})",
                mv.name,
                reason.map_or_else(
                    || format!("reason code {}", end.reject_reason),
                    |r| format!("{r:?}")
                )
            ),
            MotionStatus::Stopped { cause } => bail!(
                "move {} stopped early ({})",
                mv.name,
                stop_cause_name(cause)
            ),
            MotionStatus::Aborted { cause } => bail!(
                "move {} was aborted by the servo ({})",
                mv.name,
                stop_cause_name(cause)
            ),
            other => unreachable!("{} is not a terminal status", other.name()),
        };
        let duration_s = ended_ns.saturating_sub(started_ns) as f64 * 1e-9;
        tracing::info!(
            "{}: {} ended {} (guard {} at {:.1} N), robot time {:.3} s, speed-override cycles so far {}",
            self.name,
            mv.name,
            status.name(),
            end.guard_triggered,
            end.guard_force_n,
            duration_s,
            end.stats.speed_override_cycles
        );
        let settled = self
            .motion
            .wait_until(SETTLE_TIMEOUT, |s| {
                s.qd_cmd_radps.iter().all(|v| v.abs() < AT_REST_RADPS)
            })
            .with_context(|| format!("unable to see the arm at rest after move {}", mv.name))?;
        let guard = match status {
            MotionStatus::GuardTriggered {
                tcp_pos_m, force_n, ..
            } => {
                // Overshoot: how far the TCP travelled from the trigger to standstill.
                let stop = self.arm.fk_tool(&settled.q_msr_rad).translation.vector;
                Some(GuardStop {
                    move_name: mv.name.clone(),
                    force_n,
                    overshoot_m: (stop - nalgebra::Vector3::from(tcp_pos_m)).norm(),
                })
            }
            _ => None,
        };
        let overrides = settled
            .stats
            .speed_override_cycles
            .saturating_sub(self.override_cycles_seen);
        self.override_cycles_seen = settled.stats.speed_override_cycles;
        let mut end_q = settled.q_cmd_rad;
        for (q, msr) in end_q.iter_mut().zip(settled.q_msr_rad) {
            if !q.is_finite() {
                *q = msr;
            }
        }
        Ok(Executed {
            samples,
            end_q,
            duration_s,
            guard,
            rejections: settled
                .stats
                .commands_rejected
                .saturating_sub(sent.stats.commands_rejected),
            speed_override_cycles: overrides,
        })
    }
}

fn stop_cause_name(cause: u32) -> String {
    let name = match cause {
        stop_cause::NONE => "no cause",
        stop_cause::STOP_COMMAND => "a stop command",
        stop_cause::HOLD_COMMAND => "a hold command",
        stop_cause::EXPIRED => "its lease expired",
        stop_cause::QUALITY_BAD => "FRI quality bad",
        stop_cause::GUARD => "the force guard",
        stop_cause::STARVED => "starved: the trajectory ran out",
        stop_cause::QUALITY_UNACCEPTABLE => "FRI quality unacceptable",
        stop_cause::MONITOR_MODE => "the KRC left command mode",
        stop_cause::DRIVES_OFF => "drives off",
        stop_cause::REPLACED => "replaced by another motion",
        _ => return format!("stop cause {cause}"),
    };
    name.to_string()
}
