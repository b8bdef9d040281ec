//! The motion client: the one way a non-RT process talks to `fri-servo` (DESIGN.md §3, §4.1).
//!
//! A [`MotionClient`] subscribes `robot/state`, publishes `robot/motion`, assigns command ids,
//! keeps the running motion alive at `supervisor.keepalive_hz` of robot time with a short lease
//! (`supervisor.lease_s`, so a killed or hung client stops the arm within the lease), and — in
//! lockstep — is a `sim/clock` participant that lets robot time advance one cycle per
//! [`tick`](MotionClient::tick) and holds it while its owner thinks.
//!
//! ```no_run
//! use std::time::Duration;
//! use shared_types::ipc::{IpcSetup, create_node};
//! use shared_types::motion::{Knot, MotionCommand};
//! use tidyarm_client::motion::{MotionClient, MotionClientOptions, MotionStatus};
//!
//! let cfg = rt_config::Config::default();
//! let node = create_node(&IpcSetup::new("tidyarm_").config().unwrap(), "supervisor").unwrap();
//! let mut motion = MotionClient::open(&node, MotionClientOptions::from_config(&cfg, "supervisor")).unwrap();
//! let here = motion
//!     .wait_until(Duration::from_secs(10), |s| s.servo_mode == shared_types::state::servo_mode::COMMAND)
//!     .unwrap();
//!
//! // A trajectory: ids, lease and stamps are the client's business.
//! let mut c = MotionCommand::trajectory(0, 0);
//! c.push_knot(Knot::new(0.0, here.q_cmd_rad, [0.0; 7])).unwrap();
//! let mut goal = here.q_cmd_rad;
//! goal[0] += 0.1;
//! c.push_knot(Knot::new(2.0, goal, [0.0; 7])).unwrap();
//! let ticket = motion.begin(&[c]).unwrap();
//! loop {
//!     // one cycle of robot time; keep-alives go out as they fall due
//!     motion.tick(Duration::from_millis(100)).unwrap();
//!     match motion.status(&ticket) {
//!         MotionStatus::Finished { .. } => break,
//!         s if s.is_terminal() => panic!("the motion ended early: {s:?}"),
//!         _ => {}
//!     }
//! }
//! ```
//!
//! # What the servo reports and how it maps to [`MotionStatus`]
//!
//! The servo reports the motion it runs by id (`result_id`, `active_id`, `rejected_id` in
//! [`RobotState`]); a motion of several commands (a `Trajectory` and its `Append`s) moves
//! `result_id` along its ids. The client watches every state it receives and keeps, per motion
//! sent (the newest [`TRACKED_MOTIONS`]), a status that becomes terminal only **once the arm is at
//! rest** (the servo reports `STOPPING` until then):
//!
//! | servo reports | status |
//! |---|---|
//! | none of the motion's ids yet | `Pending` |
//! | `RUNNING` (or `FINISHED` of a part an `Append` still follows) | `Running` |
//! | `STOPPING`, cause c (guard not triggered) | `Stopping { cause: c }` |
//! | `STOPPING` after a guard trigger | `GuardTriggered { at_rest: false, .. }` |
//! | `GUARD_TRIGGERED` | `GuardTriggered { at_rest: true, .. }` (terminal) |
//! | `FINISHED` of the last command | `Finished` (terminal) |
//! | `STOPPED`, cause c | `Stopped { cause: c }` (terminal) |
//! | one of its commands in `rejected_id`, once nothing of it moves | `Rejected` (terminal) |
//! | `ABORTED` (the KRC took over at once) | `Aborted` (terminal) |
//! | another motion replaced it after it ran | `Stopped { cause: REPLACED }` (terminal) |
//! | the servo restarted and no longer knows it | `Aborted { cause: NONE }` (terminal) |
//!
//! # Ids
//!
//! Command ids are monotonic per client and never 0; a client starts at the CLOCK_MONOTONIC
//! nanosecond it was opened, so a restarted client never reuses an id the servo still reports
//! for its predecessor.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU16, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shared_types::clock::{monotonic_ns, s_to_ns};
use shared_types::ipc::{ClockParticipant, IpcError};
use shared_types::motion::{MotionCommand, kind_code};
use shared_types::services::{
    PubSub, ROBOT_MOTION, ROBOT_STATE, open_robot_motion, open_robot_state,
};
use shared_types::state::{RobotState, motion_result, stop_cause};
use shared_types::trajectory::RejectReason;

/// How many motions the client keeps a status for (the newest ones).
pub const TRACKED_MOTIONS: usize = 16;

/// Wall time a [`MotionClient::wait_until`] or [`MotionClient::execute_blocking`] tick waits for
/// the next state at most, before it checks its own deadline again.
const TICK_SLICE: Duration = Duration::from_millis(100);

/// Lockstep: wall time given to the servo's helper after a command was sent, before the next
/// cycle goes out.
const LOCKSTEP_SEND_SETTLE: Duration = Duration::from_micros(300);
/// Lockstep: wall time per cycle while the active motion's lease is less than half left.
const LOCKSTEP_LEASE_SETTLE: Duration = Duration::from_millis(2);

/// How a [`MotionClient`] behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionClientOptions {
    /// Name of the client (node logs, the `sim/clock` participant name).
    pub name: String,
    /// Keep-alive rate of a running motion, Hz of robot time (at least 20, DESIGN.md §4.1).
    pub keepalive_hz: f64,
    /// Lease: every command and keep-alive is valid for this long of robot time, s.
    pub lease_s: f64,
    /// Register on `sim/clock` as a lockstep participant (busy while not ticking). On a real
    /// cell nothing reads the flags, so this is harmless there.
    pub lockstep: bool,
}

impl MotionClientOptions {
    /// `keepalive_hz = [supervisor] keepalive_hz`, `lease_s = [supervisor] lease_s`, lockstep.
    pub fn from_config(cfg: &rt_config::Config, name: &str) -> Self {
        Self {
            name: name.to_string(),
            keepalive_hz: cfg.supervisor.keepalive_hz,
            lease_s: cfg.supervisor.lease_s,
            lockstep: true,
        }
    }

    /// The same options with `lockstep` set.
    pub fn lockstep(mut self, on: bool) -> Self {
        self.lockstep = on;
        self
    }

    /// The same options with another lease.
    pub fn lease_s(mut self, lease_s: f64) -> Self {
        self.lease_s = lease_s;
        self
    }
}

/// Errors of the motion client.
#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    /// `robot/state`, `robot/motion` or `sim/clock` could not be opened.
    #[error("unable to open motion client {name} since {source}")]
    Open {
        /// Client name.
        name: String,
        /// Cause.
        #[source]
        source: IpcError,
    },
    /// A port could not be created.
    #[error("unable to create the {port} of motion client {name} on {service} since {message}")]
    Port {
        /// Client name.
        name: String,
        /// `publisher` or `subscriber`.
        port: &'static str,
        /// Service.
        service: &'static str,
        /// iceoryx2's error.
        message: String,
    },
    /// Receiving from `robot/state` failed.
    #[error("unable to receive robot/state since {message}")]
    Receive {
        /// iceoryx2's error.
        message: String,
    },
    /// A command could not be published.
    #[error("unable to send motion command {id} ({kind}) on robot/motion since {message}")]
    Send {
        /// Command id.
        id: u64,
        /// Command kind.
        kind: &'static str,
        /// iceoryx2's error.
        message: String,
    },
    /// The command reached no subscriber: no servo runs on this prefix, or its queue is full.
    #[error(
        "unable to send motion command {id} ({kind}) since no servo took it from robot/motion (none subscribes on this prefix, or its queue is full)"
    )]
    NotDelivered {
        /// Command id.
        id: u64,
        /// Command kind.
        kind: &'static str,
    },
    /// No robot state has arrived yet.
    #[error(
        "unable to use the robot state since none has arrived on robot/state yet (is fri-servo running on this prefix?)"
    )]
    NoState,
    /// The commands given to [`MotionClient::begin`] are no motion.
    #[error("unable to begin a motion since {reason}")]
    BadMotion {
        /// What is wrong.
        reason: String,
    },
    /// A wait ran out of wall time (a watchdog against a dead or stalled cell).
    #[error(
        "unable to {what} since it did not happen within {waited:?} of wall time (newest robot time {robot_time_s:.3} s)"
    )]
    Timeout {
        /// What was waited for.
        what: String,
        /// The wall-time budget.
        waited: Duration,
        /// Robot time of the newest state, s (0 without one).
        robot_time_s: f64,
    },
    /// A flag could not be published on `sim/clock`.
    #[error("unable to {action} on sim/clock since {source}")]
    Clock {
        /// What was attempted.
        action: &'static str,
        /// Cause.
        #[source]
        source: IpcError,
    },
}

/// A motion sent with [`MotionClient::begin`].
#[derive(Debug, Clone, PartialEq)]
pub struct MotionTicket {
    /// Id of the `Trajectory`.
    pub first_id: u64,
    /// Id of the last command (the last `Append`, or the trajectory itself).
    pub last_id: u64,
    /// Robot time of the newest state when it was sent, ns.
    pub sent_robot_time_ns: u64,
    /// Its commands.
    pub n_commands: usize,
    /// Nominal duration (sum of the commands' durations), s.
    pub duration_s: f64,
}

impl MotionTicket {
    /// True when `id` is one of the motion's commands.
    pub fn contains(&self, id: u64) -> bool {
        id >= self.first_id && id <= self.last_id
    }
}

/// What the servo did with a motion (see the table in the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotionStatus {
    /// Sent; the servo has not started it.
    Pending,
    /// Running: `traj_time_s` along the whole motion (the servo's trajectory clock, which the
    /// TCP speed override slows), started at `started_robot_ns`.
    Running {
        /// Trajectory time since the motion's start, s.
        traj_time_s: f64,
        /// Robot time the servo started the motion (its trajectory clock at 0), ns.
        started_robot_ns: u64,
    },
    /// Decelerating along the path.
    Stopping {
        /// `shared_types::state::stop_cause` code.
        cause: u32,
    },
    /// Reached its last knot (terminal).
    Finished {
        /// Robot time the servo started it, ns.
        started_robot_ns: u64,
        /// Robot time of the first state that reported it finished, ns.
        ended_robot_ns: u64,
    },
    /// The force guard triggered; terminal once `at_rest`.
    GuardTriggered {
        /// Measured TCP position at the trigger (base frame), m.
        tcp_pos_m: [f64; 3],
        /// Measured joints at the trigger, rad.
        q_rad: [f64; 7],
        /// The guarded force component at the trigger, N.
        force_n: f64,
        /// False while the arm still decelerates.
        at_rest: bool,
    },
    /// Stopped smoothly before its end (terminal).
    Stopped {
        /// `shared_types::state::stop_cause` code.
        cause: u32,
    },
    /// A command of it was rejected (terminal, reported once nothing of it moves).
    Rejected {
        /// The rejected command.
        id: u64,
        /// Why (None for a code this build does not know).
        reason: Option<RejectReason>,
    },
    /// Aborted at once: the KRC left command mode, drives off, quality UNACCEPTABLE, or the
    /// servo restarted (cause `NONE`) (terminal).
    Aborted {
        /// `shared_types::state::stop_cause` code.
        cause: u32,
    },
}

impl MotionStatus {
    /// True once the motion is over and the arm at rest (or the KRC owns it).
    pub fn is_terminal(&self) -> bool {
        match self {
            Self::Pending | Self::Running { .. } | Self::Stopping { .. } => false,
            Self::GuardTriggered { at_rest, .. } => *at_rest,
            Self::Finished { .. }
            | Self::Stopped { .. }
            | Self::Rejected { .. }
            | Self::Aborted { .. } => true,
        }
    }

    /// snake_case name for logs and reports.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Pending => "pending",
            Self::Running { .. } => "running",
            Self::Stopping { .. } => "stopping",
            Self::Finished { .. } => "finished",
            Self::GuardTriggered { .. } => "guard_triggered",
            Self::Stopped { .. } => "stopped",
            Self::Rejected { .. } => "rejected",
            Self::Aborted { .. } => "aborted",
        }
    }
}

/// One [`MotionClient::tick`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    /// The newest state.
    pub state: RobotState,
    /// True when it is newer than the newest state before the tick.
    pub fresh: bool,
}

/// How [`MotionClient::execute_blocking`] ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionEnd {
    /// The terminal status.
    pub status: MotionStatus,
    /// Robot time the motion was sent, ns.
    pub sent_robot_ns: u64,
    /// Robot time the servo started it (its trajectory clock), ns; `sent_robot_ns` if it never ran.
    pub started_robot_ns: u64,
    /// Robot time the terminal status was first reported, ns.
    pub ended_robot_ns: u64,
    /// Commands the servo rejected from sending to the end (its counter; any sender's).
    pub rejections: u64,
    /// Cycles in which the TCP speed override slowed the trajectory, sending to the end.
    pub speed_override_cycles: u64,
    /// The state that ended it.
    pub end_state: RobotState,
}

impl MotionEnd {
    /// Robot time from the servo's start to the end, s.
    pub fn duration_s(&self) -> f64 {
        self.ended_robot_ns.saturating_sub(self.started_robot_ns) as f64 * 1e-9
    }
}

/// The status of one motion, fed with every state the client receives.
#[derive(Debug, Clone)]
struct Tracker {
    ticket: MotionTicket,
    /// Start of each command along the motion (cumulative durations), s.
    offsets_s: Vec<f64>,
    started_ns: Option<u64>,
    seen: bool,
    rejected: Option<(u64, Option<RejectReason>)>,
    status: MotionStatus,
    ended_ns: Option<u64>,
    /// Newest id of the motion the servo reported active (what keep-alives name).
    active_id: u64,
    /// Servo counters when it was sent.
    base_rejected: u64,
    base_overrides: u64,
}

impl Tracker {
    fn new(ticket: MotionTicket, durations_s: &[f64], at: Option<&RobotState>) -> Self {
        let mut offsets_s = Vec::with_capacity(durations_s.len());
        let mut t = 0.0;
        for d in durations_s {
            offsets_s.push(t);
            t += d;
        }
        Self {
            active_id: ticket.first_id,
            ticket,
            offsets_s,
            started_ns: None,
            seen: false,
            rejected: None,
            status: MotionStatus::Pending,
            ended_ns: None,
            base_rejected: at.map_or(0, |s| s.stats.commands_rejected),
            base_overrides: at.map_or(0, |s| s.stats.speed_override_cycles),
        }
    }

    fn offset_of(&self, id: u64) -> f64 {
        let i = id.saturating_sub(self.ticket.first_id) as usize;
        self.offsets_s.get(i).copied().unwrap_or(0.0)
    }

    fn started(&self) -> u64 {
        self.started_ns.unwrap_or(self.ticket.sent_robot_time_ns)
    }

    fn terminal(&mut self, status: MotionStatus, s: &RobotState) {
        self.status = status;
        self.ended_ns = Some(s.robot_time_ns);
    }

    fn rejected_status(&self) -> Option<MotionStatus> {
        self.rejected
            .map(|(id, reason)| MotionStatus::Rejected { id, reason })
    }

    fn observe(&mut self, s: &RobotState) {
        if self.status.is_terminal() {
            return;
        }
        let t = &self.ticket;
        let ours = |id: u64| id != 0 && t.contains(id);
        if self.rejected.is_none() && ours(s.rejected_id) {
            self.rejected = Some((s.rejected_id, s.reject_reason()));
        }
        if ours(s.active_id) {
            self.active_id = s.active_id;
            if self.started_ns.is_none() && s.traj_time_s.is_finite() {
                let along = self.offset_of(s.active_id) + s.traj_time_s.max(0.0);
                self.started_ns = Some(
                    s.robot_time_ns
                        .saturating_sub(s_to_ns(along))
                        .max(self.ticket.sent_robot_time_ns),
                );
            }
        }
        if ours(s.result_id) {
            self.seen = true;
            let along = self.offset_of(s.result_id) + s.traj_time_s.max(0.0);
            let running = MotionStatus::Running {
                traj_time_s: along,
                started_robot_ns: self.started(),
            };
            match s.result {
                motion_result::RUNNING => self.status = running,
                motion_result::STOPPING if s.guard_triggered != 0 => {
                    self.status = guard_status(s, false);
                }
                motion_result::STOPPING => {
                    self.status = MotionStatus::Stopping {
                        cause: s.stop_cause,
                    };
                }
                motion_result::FINISHED if s.result_id == self.ticket.last_id => {
                    if self.started_ns.is_none() {
                        // Never seen running (a short motion between two reads): its nominal start.
                        self.started_ns = Some(
                            s.robot_time_ns
                                .saturating_sub(s_to_ns(self.ticket.duration_s))
                                .max(self.ticket.sent_robot_time_ns),
                        );
                    }
                    let done = MotionStatus::Finished {
                        started_robot_ns: self.started(),
                        ended_robot_ns: s.robot_time_ns,
                    };
                    self.terminal(done, s);
                }
                // A part finished at rest; the rest of the chain was rejected, or is on its way.
                motion_result::FINISHED => match self.rejected_status() {
                    Some(r) => self.terminal(r, s),
                    None => self.status = running,
                },
                motion_result::GUARD_TRIGGERED => self.terminal(guard_status(s, true), s),
                motion_result::STOPPED => {
                    // An Append rejected while the chain ran ends it starved: the rejection is why.
                    let st = match self.rejected_status() {
                        Some(r) if s.stop_cause == stop_cause::STARVED => r,
                        _ => MotionStatus::Stopped {
                            cause: s.stop_cause,
                        },
                    };
                    self.terminal(st, s);
                }
                motion_result::REJECTED => {
                    let r = self.rejected_status().unwrap_or(MotionStatus::Rejected {
                        id: s.result_id,
                        reason: s.reject_reason(),
                    });
                    self.terminal(r, s);
                }
                motion_result::ABORTED => self.terminal(
                    MotionStatus::Aborted {
                        cause: s.stop_cause,
                    },
                    s,
                ),
                _ => {}
            }
        } else if self.seen {
            if s.result_id == 0 {
                // A new servo instance: it never heard of this motion (the KRC held the arm).
                self.terminal(
                    MotionStatus::Aborted {
                        cause: stop_cause::NONE,
                    },
                    s,
                );
            } else {
                let st = self.rejected_status().unwrap_or(MotionStatus::Stopped {
                    cause: stop_cause::REPLACED,
                });
                self.terminal(st, s);
            }
        } else if let Some(r) = self.rejected_status() {
            // Rejected before any part of it ran (something else may move: not because of it).
            self.terminal(r, s);
        }
    }
}

fn guard_status(s: &RobotState, at_rest: bool) -> MotionStatus {
    MotionStatus::GuardTriggered {
        tcp_pos_m: s.guard_tcp_pos_m,
        q_rad: s.guard_q_rad,
        force_n: s.guard_force_n,
        at_rest,
    }
}

fn kind_name(c: &MotionCommand) -> &'static str {
    match c.kind {
        kind_code::TRAJECTORY => "trajectory",
        kind_code::APPEND => "append",
        kind_code::HOLD => "hold",
        kind_code::STOP => "stop",
        kind_code::KEEP_ALIVE => "keep-alive",
        _ => "unknown kind",
    }
}

/// First id of the next client: CLOCK_MONOTONIC ns, and at least a million above the previous
/// client of this process.
fn id_base() -> u64 {
    static LAST: AtomicU64 = AtomicU64::new(0);
    let now = monotonic_ns().max(1);
    let mut base = now;
    let _ = LAST.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |prev| {
        base = now.max(prev.saturating_add(1_000_000));
        Some(base)
    });
    base
}

/// `sim/clock` participant index of the next client of this process (distinct from the small
/// indices other participants use).
fn clock_index() -> u16 {
    static NEXT: AtomicU16 = AtomicU16::new(0x4000);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

/// The motion client (holds iceoryx2 ports: `!Send`, create it on the thread that uses it).
pub struct MotionClient {
    opts: MotionClientOptions,
    _motion: PubSub<MotionCommand>,
    _state: PubSub<RobotState>,
    publisher: Publisher<ipc::Service, MotionCommand, ()>,
    subscriber: Subscriber<ipc::Service, RobotState, ()>,
    clock: Option<ClockParticipant>,
    latest: Option<RobotState>,
    /// States received by the last `poll`/`tick`, in order.
    received: Vec<RobotState>,
    next_id: u64,
    motions: VecDeque<Tracker>,
    /// First id of the motion kept alive.
    active: Option<u64>,
    keepalive_period_ns: u64,
    last_keepalive_ns: u64,
    keepalives_sent: u64,
    /// A command went out since the last tick (lockstep: give the servo's helper a moment).
    sent_since_tick: bool,
}

impl MotionClient {
    /// Opens `robot/state` and `robot/motion` on `node` (and registers on `sim/clock`, busy, with
    /// `lockstep`).
    pub fn open(node: &Node<ipc::Service>, opts: MotionClientOptions) -> Result<Self, MotionError> {
        let open_err = |source| MotionError::Open {
            name: opts.name.clone(),
            source,
        };
        let motion = open_robot_motion(node).map_err(open_err)?;
        let state = open_robot_state(node).map_err(open_err)?;
        let publisher = motion
            .publisher_builder()
            .create()
            .map_err(|e| MotionError::Port {
                name: opts.name.clone(),
                port: "publisher",
                service: ROBOT_MOTION,
                message: format!("{e:?}"),
            })?;
        let subscriber = state
            .subscriber_builder()
            .create()
            .map_err(|e| MotionError::Port {
                name: opts.name.clone(),
                port: "subscriber",
                service: ROBOT_STATE,
                message: format!("{e:?}"),
            })?;
        let clock = if opts.lockstep {
            let mut c = ClockParticipant::new(node, &opts.name, clock_index()).map_err(open_err)?;
            // Registered busy: robot time does not run away before the owner looks.
            c.set_busy(0).map_err(|source| MotionError::Clock {
                action: "register busy",
                source,
            })?;
            Some(c)
        } else {
            None
        };
        let keepalive_period_ns = (1e9 / opts.keepalive_hz.max(20.0)).round() as u64;
        Ok(Self {
            opts,
            _motion: motion,
            _state: state,
            publisher,
            subscriber,
            clock,
            latest: None,
            received: Vec::new(),
            next_id: id_base(),
            motions: VecDeque::with_capacity(TRACKED_MOTIONS),
            active: None,
            keepalive_period_ns,
            last_keepalive_ns: 0,
            keepalives_sent: 0,
            sent_since_tick: false,
        })
    }

    /// The options it was opened with.
    pub fn options(&self) -> &MotionClientOptions {
        &self.opts
    }

    fn drain(&mut self) -> Result<(), MotionError> {
        loop {
            let sample = self
                .subscriber
                .receive()
                .map_err(|e| MotionError::Receive {
                    message: format!("{e:?}"),
                })?;
            let Some(sample) = sample else { break };
            let s = *sample.payload();
            drop(sample);
            for m in &mut self.motions {
                m.observe(&s);
            }
            self.received.push(s);
            self.latest = Some(s);
        }
        Ok(())
    }

    /// Drains `robot/state` and returns the newest state (also kept as [`latest`](Self::latest)).
    /// A receive error is logged and leaves the newest state as it was.
    pub fn poll(&mut self) -> Option<RobotState> {
        self.received.clear();
        if let Err(e) = self.drain() {
            tracing::warn!("{e}");
        }
        self.latest
    }

    /// The lease of the commands sent from now on and of the keep-alives, s of robot time
    /// (a motion already under way keeps the lease it has until its next keep-alive).
    pub fn set_lease_s(&mut self, lease_s: f64) {
        self.opts.lease_s = lease_s;
    }

    /// The newest state received.
    pub fn latest(&self) -> Option<&RobotState> {
        self.latest.as_ref()
    }

    /// Robot time of the newest state, ns (0 without one).
    pub fn robot_time_ns(&self) -> u64 {
        self.latest.map_or(0, |s| s.robot_time_ns)
    }

    /// Every state the last [`poll`](Self::poll) or [`tick`](Self::tick) received, oldest first
    /// (`robot/state` is a latest-value service: a reader that falls behind sees only the
    /// newest).
    pub fn received(&self) -> &[RobotState] {
        &self.received
    }

    /// One step of robot time: in lockstep it lets exactly one cycle go on `sim/clock`
    /// (`IDLE_FOR 1`), waits up to `max_wait` of wall time for a state newer than the newest
    /// one, then marks itself busy again; it then sends the keep-alive due for the active motion
    /// (robot-time schedule at `keepalive_hz`). Without lockstep (or on a real cell, where nothing
    /// reads the flags) it simply waits for the next cycle's state.
    ///
    /// Returns the newest state and whether it is fresh; [`MotionError::NoState`] if no state
    /// ever arrived.
    pub fn tick(&mut self, max_wait: Duration) -> Result<Tick, MotionError> {
        self.received.clear();
        let before = self.latest.map(|s| s.robot_time_ns);
        let now = before.unwrap_or(0);
        let lockstep = self.clock.as_ref().is_some_and(ClockParticipant::driven);
        if lockstep {
            self.settle_lockstep_delivery();
        }
        if let Some(c) = self.clock.as_mut() {
            c.set_idle_for(1, now)
                .map_err(|source| MotionError::Clock {
                    action: "let one cycle go",
                    source,
                })?;
        }
        let t0 = Instant::now();
        let fresh = loop {
            self.drain()?;
            let fresh = match (before, self.latest) {
                (Some(b), Some(s)) => s.robot_time_ns > b,
                (None, Some(_)) => true,
                _ => false,
            };
            let waited = t0.elapsed();
            if fresh || waited >= max_wait {
                break fresh;
            }
            // In lockstep the next state is a fraction of a millisecond of wall time away and
            // every cycle waits for this client, so it spins politely first. On a real clock
            // the next state comes one FRI period after the last one: yielding in a loop for it
            // would take most of a core from the cell for nothing.
            if lockstep && waited < Duration::from_millis(1) {
                std::thread::yield_now();
            } else {
                std::thread::sleep(Duration::from_micros(100));
            }
        };
        if let Some(c) = self.clock.as_mut() {
            c.set_busy(self.latest.map_or(now, |s| s.robot_time_ns))
                .map_err(|source| MotionError::Clock {
                    action: "hold the clock",
                    source,
                })?;
        }
        self.keep_alive()?;
        let state = self.latest.ok_or(MotionError::NoState)?;
        Ok(Tick { state, fresh })
    }

    /// Lockstep only. The servo's helper thread moves commands from `robot/motion` into its
    /// ring asynchronously; in lockstep the next cycle goes out as soon as this client lets it,
    /// so on a loaded machine a starved helper could let cycles pass before it hands over a
    /// keep-alive — robot time that a real cell would never lose. After a send the client gives
    /// the helper a moment of wall time before it lets the next cycle go, and while the servo's
    /// lease on the active motion runs short (its keep-alives not applied yet) it waits longer.
    /// Wall time only: robot time is unaffected, and on a real cell this is never called.
    fn settle_lockstep_delivery(&mut self) {
        if std::mem::take(&mut self.sent_since_tick) {
            std::thread::sleep(LOCKSTEP_SEND_SETTLE);
        }
        let Some(s) = self.latest else { return };
        if self.active.is_some()
            && s.is_moving()
            && s.valid_until_robot_time_ns
                < s.robot_time_ns
                    .saturating_add(s_to_ns(0.5 * self.opts.lease_s))
        {
            std::thread::sleep(LOCKSTEP_LEASE_SETTLE);
        }
    }

    /// Lockstep: idle, so robot time runs freely (e.g. while waiting for an operator). Keep-alives
    /// still only go out from [`tick`](Self::tick) or [`keep_alive`](Self::keep_alive).
    pub fn release_clock(&mut self) {
        let now = self.robot_time_ns();
        if let Some(c) = self.clock.as_mut()
            && let Err(e) = c.set_idle(now)
        {
            tracing::warn!("unable to release the lockstep clock since {e}");
        }
    }

    /// Lockstep: busy, robot time holds until the next [`tick`](Self::tick).
    pub fn hold_clock(&mut self) {
        let now = self.robot_time_ns();
        if let Some(c) = self.clock.as_mut()
            && let Err(e) = c.set_busy(now)
        {
            tracing::warn!("unable to hold the lockstep clock since {e}");
        }
    }

    /// Ticks until `pred` accepts a received state (checked for every state, oldest first) and
    /// returns that state; [`MotionError::Timeout`] after `wall_timeout`. Afterwards
    /// [`received`](Self::received) holds the states of its last tick.
    pub fn wait_until(
        &mut self,
        wall_timeout: Duration,
        mut pred: impl FnMut(&RobotState) -> bool,
    ) -> Result<RobotState, MotionError> {
        let deadline = Instant::now() + wall_timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(MotionError::Timeout {
                    what: "see the robot state waited for".into(),
                    waited: wall_timeout,
                    robot_time_s: self.robot_time_ns() as f64 * 1e-9,
                });
            }
            match self.tick(left.min(TICK_SLICE)) {
                Ok(_) | Err(MotionError::NoState) => {}
                Err(e) => return Err(e),
            }
            if let Some(s) = self.received.iter().find(|s| pred(s)) {
                return Ok(*s);
            }
        }
    }

    /// A fresh command id of this client (for [`send_raw`](Self::send_raw)).
    pub fn next_id(&mut self) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    /// Publishes a command exactly as given (ids, lease and stamps untouched) and returns how
    /// many subscribers took it. For tests of the servo; applications use [`begin`](Self::begin).
    pub fn send_raw(&mut self, c: &MotionCommand) -> Result<usize, MotionError> {
        self.publisher.send_copy(*c).map_err(|e| MotionError::Send {
            id: c.id,
            kind: kind_name(c),
            message: format!("{e:?}"),
        })
    }

    fn send_delivered(&mut self, c: &MotionCommand) -> Result<(), MotionError> {
        self.sent_since_tick = true;
        match self.send_raw(c)? {
            0 => Err(MotionError::NotDelivered {
                id: c.id,
                kind: kind_name(c),
            }),
            _ => Ok(()),
        }
    }

    /// Sends a motion: `cmds[0]` a `Trajectory`, the rest `Append`s. The client assigns the ids,
    /// chains each `Append`'s `ref_id` to the previous command, sets `valid_until` = newest robot
    /// time + lease and the stamps. The motion becomes the active one, kept alive by
    /// [`tick`](Self::tick) until it ends or [`forget`](Self::forget). If a later command fails
    /// to send, the earlier ones are out: the motion may run and stop starved (hold it).
    pub fn begin(&mut self, cmds: &[MotionCommand]) -> Result<MotionTicket, MotionError> {
        let Some(first) = cmds.first() else {
            return Err(MotionError::BadMotion {
                reason: "it has no command".into(),
            });
        };
        if first.kind != kind_code::TRAJECTORY {
            return Err(MotionError::BadMotion {
                reason: format!(
                    "its first command is a {}, not a trajectory",
                    kind_name(first)
                ),
            });
        }
        if let Some((i, c)) = cmds
            .iter()
            .enumerate()
            .skip(1)
            .find(|(_, c)| c.kind != kind_code::APPEND)
        {
            return Err(MotionError::BadMotion {
                reason: format!("command {i} is a {}, not an append", kind_name(c)),
            });
        }
        // The newest robot time, not the last tick's: the caller may have spent wall time since
        // (a journal write, say), and a lease counted from a stale time could expire on arrival.
        self.drain()?;
        let now_state = self.latest.ok_or(MotionError::NoState)?;
        let now = now_state.robot_time_ns;
        let valid_until = now.saturating_add(s_to_ns(self.opts.lease_s));
        let first_id = self.next_id;
        self.next_id += cmds.len() as u64;
        let ticket = MotionTicket {
            first_id,
            last_id: first_id + cmds.len() as u64 - 1,
            sent_robot_time_ns: now,
            n_commands: cmds.len(),
            duration_s: cmds.iter().map(MotionCommand::duration_s).sum(),
        };
        let durations: Vec<f64> = cmds.iter().map(MotionCommand::duration_s).collect();
        if self.motions.len() == TRACKED_MOTIONS {
            self.motions.pop_front();
        }
        self.motions
            .push_back(Tracker::new(ticket.clone(), &durations, Some(&now_state)));
        self.active = Some(first_id);
        self.last_keepalive_ns = now;
        for (i, c) in cmds.iter().enumerate() {
            let mut c = *c;
            c.id = first_id + i as u64;
            c.ref_id = if i == 0 { 0 } else { c.id - 1 };
            c.valid_until_robot_time_ns = valid_until;
            c.stamp_robot_time_ns = now;
            c.stamp_wall_ns = monotonic_ns();
            self.send_delivered(&c)?;
        }
        tracing::debug!(
            "{}: motion {}..={} sent at robot time {:.3} s ({:.3} s nominal)",
            self.opts.name,
            ticket.first_id,
            ticket.last_id,
            now as f64 * 1e-9,
            ticket.duration_s
        );
        Ok(ticket)
    }

    fn tracker(&self, first_id: u64) -> Option<&Tracker> {
        self.motions.iter().find(|m| m.ticket.first_id == first_id)
    }

    /// The motion's status from every state received since it was sent (a ticket older than the
    /// newest [`TRACKED_MOTIONS`] is judged by the newest state alone).
    pub fn status(&self, t: &MotionTicket) -> MotionStatus {
        match self.tracker(t.first_id) {
            Some(m) => m.status,
            None => {
                let mut m = Tracker::new(t.clone(), &[], None);
                if let Some(s) = &self.latest {
                    m.observe(s);
                }
                m.status
            }
        }
    }

    /// Stops keeping the active motion alive (it expires after the lease: a smooth stop).
    pub fn forget(&mut self) {
        self.active = None;
    }

    /// The motion kept alive, if any (its first id).
    pub fn active_motion(&self) -> Option<u64> {
        self.active
    }

    /// Keep-alives sent since the client was opened.
    pub fn keepalives_sent(&self) -> u64 {
        self.keepalives_sent
    }

    /// Sends the keep-alive due for the active motion (robot time of the newest state), if one
    /// is due; the active motion is forgotten once it is over. Returns whether one was sent.
    /// [`tick`](Self::tick) calls it; a loop that polls instead of ticking calls it itself.
    pub fn keep_alive(&mut self) -> Result<bool, MotionError> {
        let Some(first) = self.active else {
            return Ok(false);
        };
        let Some(m) = self.tracker(first) else {
            self.active = None;
            return Ok(false);
        };
        if m.status.is_terminal() {
            self.active = None;
            return Ok(false);
        }
        let motion_id = m.active_id;
        let now = self.robot_time_ns();
        if now
            < self
                .last_keepalive_ns
                .saturating_add(self.keepalive_period_ns)
        {
            return Ok(false);
        }
        let id = self.next_id();
        let mut k = MotionCommand::keep_alive(
            id,
            motion_id,
            now.saturating_add(s_to_ns(self.opts.lease_s)),
        );
        k.stamp_robot_time_ns = now;
        k.stamp_wall_ns = monotonic_ns();
        self.last_keepalive_ns = now;
        self.send_delivered(&k)?;
        self.keepalives_sent += 1;
        Ok(true)
    }

    /// `Hold` on `robot/motion`: a smooth stop along the path, then hold (the motion ends
    /// `Stopped { cause: HOLD_COMMAND }`).
    pub fn hold(&mut self) -> Result<(), MotionError> {
        let id = self.next_id();
        let mut c = MotionCommand::hold(id);
        c.stamp_robot_time_ns = self.robot_time_ns();
        c.stamp_wall_ns = monotonic_ns();
        self.send_delivered(&c)
    }

    /// Sends a motion ([`begin`](Self::begin)) and ticks until it is over (terminal status),
    /// calling `on_state` for every state received meanwhile. For benches and tests; a state
    /// machine uses `begin`, `tick` and `status`.
    pub fn execute_blocking(
        &mut self,
        cmds: &[MotionCommand],
        wall_timeout: Duration,
        mut on_state: impl FnMut(&RobotState),
    ) -> Result<MotionEnd, MotionError> {
        let t = self.begin(cmds)?;
        let deadline = Instant::now() + wall_timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(MotionError::Timeout {
                    what: format!("finish motion {}..={}", t.first_id, t.last_id),
                    waited: wall_timeout,
                    robot_time_s: self.robot_time_ns() as f64 * 1e-9,
                });
            }
            self.tick(left.min(TICK_SLICE))?;
            for s in &self.received {
                on_state(s);
            }
            let Some(m) = self.tracker(t.first_id) else {
                unreachable!("the newest motion is always tracked");
            };
            if m.status.is_terminal() {
                let end = self.latest.ok_or(MotionError::NoState)?;
                return Ok(MotionEnd {
                    status: m.status,
                    sent_robot_ns: t.sent_robot_time_ns,
                    started_robot_ns: m.started(),
                    ended_robot_ns: m.ended_ns.unwrap_or(end.robot_time_ns),
                    rejections: end.stats.commands_rejected.saturating_sub(m.base_rejected),
                    speed_override_cycles: end
                        .stats
                        .speed_override_cycles
                        .saturating_sub(m.base_overrides),
                    end_state: end,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests;
