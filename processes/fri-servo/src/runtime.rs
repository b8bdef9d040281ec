//! The servo process: threads, sockets, iceoryx2 ports and the statistics dump.
//!
//! Thread inventory (realtime.md §3.3, §5 item 4):
//! * `fri-servo-rt` — the only RT thread: pinned, prefaulted, SCHED_FIFO; blocks on the FRI socket
//!   (bound to `fri.bind_addr`, timeout `recv_timeout_periods · T`), admits only the controller's
//!   address and the session's source port ([`crate::link`]), runs [`ServoCore::cycle`], answers
//!   the MSR's source, records timing. No iceoryx2 call, no allocation (counted), no lock, no log.
//! * `fri-servo-motion` — SCHED_OTHER: subscribes `robot/stop` and `robot/motion`. Every
//!   iteration it first posts each `robot/stop` request into the stop mailbox
//!   ([`crate::mailbox`]: an `AtomicU32` set of pending kinds + an `AtomicU64` count), then
//!   validates every trajectory's shape (the expensive part of `validate_trajectory`) and pushes
//!   commands in order into the preallocated SPSC ring; it drains `robot/stop` again before each
//!   push and while it waits for a full ring, so no burst on `robot/motion` delays a stop. The RT
//!   thread applies the mailbox before it acts on anything from the ring in the same cycle. It
//!   counts the commands lost on `robot/motion` from the id gaps per publisher
//!   ([`crate::drops`], `stats.motion_drops`).
//! * `fri-servo-state` — SCHED_OTHER: takes the newest `RobotState` from the triple buffer, adds
//!   the commanded TCP position (shared kinematics) and percentile statistics, publishes
//!   `robot/state`.
//! * `fri-servo-watchdog`, `fri-servo-notify` — SCHED_OTHER: systemd notifications from the RT
//!   thread's loop counter and published state ([`crate::notify`]).
//! * main — set-up, signal wait, orderly shutdown, statistics.

use crate::alloc_count;
use crate::core::{QueuedCommand, ServoCore, ServoParams};
use crate::drops::DropCounter;
use crate::hist::{Histogram, Summary};
use crate::link::{FriLink, Source};
use crate::mailbox::{StopPoster, stop_mailbox};
use crate::spsc;
use crate::triple;
use anyhow::{Context, Result, anyhow};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use rt_config::realtime::{self, RtSetupReport, StepOutcome};
use serde::Serialize;
use shared_types::clock::monotonic_ns;
use shared_types::fri::{CMD_SIZE, MSR_SIZE, decode_msr, encode_cmd};
use shared_types::ipc::{IpcSetup, cleanup_stale_nodes, create_node};
use shared_types::kinematics::Lbr4;
use shared_types::motion::MotionCommand;
use shared_types::services::{ROBOT_MOTION_QUEUE, open_robot_motion, open_robot_state};
use shared_types::state::{RobotState, servo_mode};
use shared_types::stop::{ROBOT_STOP_QUEUE, StopKind, StopRequest, open_robot_stop};
use shared_types::trajectory::{TrajectoryLimits, validate_shape};
use std::io::Write;
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

/// Set by SIGINT/SIGTERM (or [`request_stop`]).
static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Installs SIGINT/SIGTERM handlers that request an orderly stop.
pub fn install_signal_handlers() {
    // SAFETY: the handler only stores to an atomic (async-signal-safe).
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

/// Requests an orderly stop (same as SIGTERM).
pub fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}

/// How to run the servo.
#[derive(Debug, Clone)]
pub struct ServoOptions {
    /// The system configuration.
    pub config: rt_config::Config,
    /// iceoryx2 set-up (prefix, config file).
    pub ipc: IpcSetup,
    /// UDP port to bind (0 = pick a free one).
    pub fri_port: u16,
    /// Write the statistics JSON here at exit.
    pub stats_out: Option<PathBuf>,
    /// Stop after this many answered cycles (tests).
    pub max_cycles: Option<u64>,
    /// Print the `{"fri_port": N}` line on stdout once ready.
    pub print_port: bool,
    /// An extra stop flag (in-process use); SIGINT/SIGTERM set the global one.
    pub stop: Arc<AtomicBool>,
    /// Called with the bound port once the servo is ready (in-process use).
    pub on_ready: Option<std::sync::mpsc::Sender<u16>>,
    /// systemd notifications and the RT-stall test hook.
    pub lifecycle: crate::notify::ServoLifecycle,
}

/// Statistics written at exit (`--stats-out`), the contract with `scripts/latency-test`.
#[derive(Debug, Clone, Serialize)]
pub struct StatsReport {
    /// FRI period seen in the MSRs, s.
    pub period_s: f64,
    /// Cycles answered.
    pub cycles: u64,
    /// Cycles spent commanding (servo mode COMMAND).
    pub command_cycles: u64,
    /// Wall time from the first MSR to exit, s.
    pub duration_s: f64,
    /// MSR received → CMD encoded and ready to send, µs.
    pub compute_us: Summary,
    /// 1-µs histogram of `compute_us` (index = µs).
    pub compute_hist_1us: Vec<u64>,
    /// MSR inter-arrival, µs.
    pub inter_arrival_us: Summary,
    /// 1-µs histogram of `inter_arrival_us`.
    pub inter_arrival_hist_1us: Vec<u64>,
    /// Global-allocator calls on the RT thread after it entered its loop.
    pub allocations_in_cycle: u64,
    /// Frees on the RT thread after it entered its loop.
    pub frees_in_cycle: u64,
    /// True when the counting allocator is installed (so the two numbers above are measured).
    pub allocation_counter_active: bool,
    /// Receive timeouts.
    pub timeouts: u64,
    /// Datagrams from a foreign address or, within a session, a foreign source port (ignored).
    pub foreign_datagrams: u64,
    /// ... of those, from the controller's address but not the session's port.
    pub foreign_port_datagrams: u64,
    /// The address the FRI socket was bound to.
    pub bind_addr: String,
    /// FRI sessions (the controller's source port learnt from a first valid MSR).
    pub fri_sessions: u64,
    /// KRC sequence counter resets detected.
    pub sequence_resets: u64,
    /// MSRs refused by the input check (a field non-finite or out of range).
    pub bad_msrs: u64,
    /// Commands lost on `robot/motion` (id gaps per publisher).
    pub motion_drops: u64,
    /// Datagrams of wrong size/id (ignored).
    pub bad_datagrams: u64,
    /// Lost MSRs seen from the sequence counter (gap events).
    pub msr_gaps: u64,
    /// Duplicate or late MSRs answered with the previous command.
    pub stale_msrs: u64,
    /// Send errors.
    pub send_errors: u64,
    /// Commands consumed by the RT thread.
    pub commands_received: u64,
    /// Commands rejected.
    pub commands_rejected: u64,
    /// Cycles with the TCP speed override active.
    pub speed_override_cycles: u64,
    /// Commands the helper could not queue at once (ring full; it waited).
    pub ring_full_waits: u64,
    /// Requests received on `robot/stop`.
    pub stop_requests: u64,
    /// Latched fault bits at exit.
    pub faults: u32,
    /// PREEMPT_RT kernel.
    pub preempt_rt: bool,
    /// Policy (`enforce` / `warn`).
    pub policy: String,
    /// Host checks.
    pub host_checks: Vec<StepOutcome>,
    /// Memory locking.
    pub mlockall: StepOutcome,
    /// What the RT thread did to itself (affinity, prefault, SCHED_FIFO).
    pub rt_setup: Vec<StepOutcome>,
    /// Stale iceoryx2 nodes removed at start.
    pub stale_nodes_removed: usize,
}

struct Shared {
    compute: Histogram,
    inter_arrival: Histogram,
    period_ns: AtomicU64,
    helpers_stop: AtomicBool,
    ring_full_waits: AtomicU64,
    motion_drops: AtomicU64,
}

fn spawn_named<F: FnOnce() -> T + Send + 'static, T: Send + 'static>(
    name: &str,
    f: F,
) -> Result<std::thread::JoinHandle<T>> {
    std::thread::Builder::new()
        .name(name.into())
        .stack_size(2 << 20)
        .spawn(f)
        .with_context(|| format!("unable to spawn thread {name}"))
}

/// The `fri-servo-motion` helper: `robot/stop` into the stop mailbox, `robot/motion` into the
/// command ring. `robot/stop` is drained first every iteration and again after each motion
/// command is received and before it is queued (also while it waits for a full ring), so a stop
/// published before a command always reaches the RT thread before that command does, and no
/// motion traffic delays a stop.
struct CommandHelper {
    stops: Subscriber<ipc::Service, StopRequest, ()>,
    motion: Subscriber<ipc::Service, MotionCommand, ()>,
    poster: StopPoster,
    shared: Arc<Shared>,
    limits: TrajectoryLimits,
    kin: Lbr4,
    drops: DropCounter,
}

impl CommandHelper {
    fn run(&mut self, mut ring: spsc::Producer<QueuedCommand>) {
        while !self.shared.helpers_stop.load(Ordering::Relaxed) {
            let mut got = self.drain_stops();
            while let Ok(Some(sample)) = self.motion.receive() {
                got = true;
                let lost = self
                    .drops
                    .observe(sample.header().publisher_id().value(), sample.payload().id);
                if lost > 0 {
                    self.shared.motion_drops.fetch_add(lost, Ordering::Relaxed);
                    tracing::warn!(
                        "{lost} command(s) lost on robot/motion before id {} (publisher {})",
                        sample.payload().id,
                        sample.header().publisher_id()
                    );
                }
                if !self.queue(sample.payload(), &mut ring) {
                    return;
                }
            }
            if !got {
                std::thread::sleep(Duration::from_micros(300));
            }
        }
    }

    /// Posts every pending `robot/stop` request; true if there was one. An unknown kind counts as
    /// a `Stop` (the stop channel fails closed).
    fn drain_stops(&self) -> bool {
        let mut got = false;
        loop {
            match self.stops.receive() {
                Ok(Some(sample)) => {
                    got = true;
                    let r = sample.payload();
                    let kind = r.kind().unwrap_or(StopKind::Stop);
                    self.poster.post(kind);
                    tracing::info!(
                        kind = ?kind,
                        raw_kind = r.kind,
                        origin = %r.origin_text(),
                        seq = r.seq,
                        "robot/stop request"
                    );
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("unable to receive from robot/stop since {e:?}");
                    break;
                }
            }
        }
        got
    }

    /// Validates the shape and pushes `cmd` into the ring, waiting while it is full; false when
    /// the servo shuts down meanwhile.
    fn queue(&self, cmd: &MotionCommand, ring: &mut spsc::Producer<QueuedCommand>) -> bool {
        let period = self.shared.period_ns.load(Ordering::Relaxed) as f64 * 1e-9;
        let shape = if cmd.carries_knots() {
            validate_shape(cmd, &self.limits, &self.kin, period)
                .err()
                .map_or(0, |r| r.reason.code())
        } else {
            0
        };
        let received = monotonic_ns();
        let mut waited = false;
        loop {
            // a stop published before this command goes into the mailbox before it is queued
            self.drain_stops();
            if ring.try_push_with(|slot| {
                slot.cmd = *cmd;
                slot.shape = shape;
                slot.received_wall_ns = received;
            }) {
                return true;
            }
            if !waited {
                self.shared.ring_full_waits.fetch_add(1, Ordering::Relaxed);
                waited = true;
            }
            if self.shared.helpers_stop.load(Ordering::Relaxed) {
                return false;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}

/// Runs the servo until SIGINT/SIGTERM (or `max_cycles`); returns the statistics.
pub fn run(opts: ServoOptions) -> Result<StatsReport> {
    let cfg = &opts.config;
    let rt = &cfg.realtime;
    // 2. host checks
    let checks = realtime::check_host(rt.priority);
    let policy = match rt.policy {
        rt_config::RtPolicy::Enforce => "enforce",
        rt_config::RtPolicy::Warn => "warn",
    };
    for f in checks.enforce(rt.policy).map_err(|e| anyhow!(e))? {
        tracing::warn!("policy warn: {f}");
    }
    // 4. lock memory before any port exists
    let mlock = realtime::lock_memory();
    if !mlock.ok {
        if rt.policy == rt_config::RtPolicy::Enforce {
            return Err(anyhow!(
                "unable to command a real robot since {} (policy enforce)",
                mlock.detail
            ));
        }
        tracing::warn!("policy warn: {}", mlock.detail);
    }
    // iceoryx2: stale resources of crashed peers first
    let ipc_cfg = opts.ipc.config().context("unable to set up iceoryx2")?;
    let cleanup =
        cleanup_stale_nodes(&ipc_cfg).context("unable to clean up stale iceoryx2 nodes")?;
    if cleanup.removed > 0 || cleanup.failed > 0 {
        tracing::info!(
            "removed {} stale iceoryx2 node(s) of dead peers ({} failed, {} alive)",
            cleanup.removed,
            cleanup.failed,
            cleanup.alive
        );
    }
    set_log_level(LogLevel::Error);

    let period_s = cfg.fri.period_s;
    let shared = Arc::new(Shared {
        compute: Histogram::new(20_000),
        inter_arrival: Histogram::new(((period_s * 4e6) as usize).max(20_000)),
        period_ns: AtomicU64::new((period_s * 1e9) as u64),
        helpers_stop: AtomicBool::new(false),
        ring_full_waits: AtomicU64::new(0),
        motion_drops: AtomicU64::new(0),
    });
    let (ring_tx, ring_rx) = spsc::channel(cfg.servo.command_ring_capacity, QueuedCommand::default);
    let (stop_tx, stop_rx) = stop_mailbox();
    let (mut state_w, mut state_r) = triple::triple(RobotState {
        period_s,
        ..RobotState::default()
    });
    let params = ServoParams::from_config(cfg);
    let kin = Lbr4::new(cfg.cell.t_flange_tool.isometry());

    // 3./5. helper threads own their nodes and ports
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<&'static str, String>>();
    let motion = {
        let ipc_cfg = ipc_cfg.clone();
        let shared = shared.clone();
        let limits = params.limits;
        let ready = ready_tx.clone();
        spawn_named("fri-servo-motion", move || {
            let setup = (|| -> Result<_, String> {
                let node = create_node(&ipc_cfg, "fri-servo-motion").map_err(|e| e.to_string())?;
                let stop_svc = open_robot_stop(&node).map_err(|e| e.to_string())?;
                let stops = stop_svc
                    .subscriber_builder()
                    .buffer_size(ROBOT_STOP_QUEUE)
                    .create()
                    .map_err(|e| format!("unable to subscribe robot/stop since {e:?}"))?;
                let svc = open_robot_motion(&node).map_err(|e| e.to_string())?;
                let sub = svc
                    .subscriber_builder()
                    .buffer_size(ROBOT_MOTION_QUEUE)
                    .create()
                    .map_err(|e| format!("unable to subscribe robot/motion since {e:?}"))?;
                Ok((node, stop_svc, svc, stops, sub))
            })();
            let (_node, _stop_svc, _svc, stops, sub) = match setup {
                Ok(v) => {
                    let _ = ready.send(Ok("motion"));
                    v
                }
                Err(e) => {
                    let _ = ready.send(Err(e));
                    return;
                }
            };
            let mut helper = CommandHelper {
                stops,
                motion: sub,
                poster: stop_tx,
                shared,
                limits,
                kin,
                drops: DropCounter::new(),
            };
            helper.run(ring_tx);
        })?
    };
    let publisher = {
        let ipc_cfg = ipc_cfg.clone();
        let shared = shared.clone();
        let ready = ready_tx.clone();
        spawn_named("fri-servo-state", move || {
            let setup = (|| -> Result<_, String> {
                let node = create_node(&ipc_cfg, "fri-servo-state").map_err(|e| e.to_string())?;
                let svc = open_robot_state(&node).map_err(|e| e.to_string())?;
                let p = svc
                    .publisher_builder()
                    .max_loaned_samples(2)
                    .create()
                    .map_err(|e| format!("unable to publish robot/state since {e:?}"))?;
                Ok((node, svc, p))
            })();
            let (_node, _svc, publ) = match setup {
                Ok(v) => {
                    let _ = ready.send(Ok("state"));
                    v
                }
                Err(e) => {
                    let _ = ready.send(Err(e));
                    return;
                }
            };
            let mut n = 0u64;
            let (mut c99, mut i99) = (0.0, 0.0);
            loop {
                state_r.wait(Duration::from_millis(50));
                if let Some(s) = state_r.read_new() {
                    let mut st = *s;
                    let t = kin.fk_tool(&st.q_cmd_rad).translation.vector;
                    st.tcp_cmd_pos_m = [t.x, t.y, t.z];
                    if n.is_multiple_of(100) {
                        c99 = shared.compute.percentile_us(0.99);
                        i99 = shared.inter_arrival.percentile_us(0.99);
                    }
                    n += 1;
                    st.stats.compute_p99_us = c99;
                    st.stats.compute_max_us = shared.compute.max_us();
                    st.stats.inter_arrival_p99_us = i99;
                    st.stats.inter_arrival_max_us = shared.inter_arrival.max_us();
                    st.stats.rt_allocations = alloc_count::tracked_allocations();
                    st.stats.motion_drops = shared.motion_drops.load(Ordering::Relaxed);
                    let _ = publ.send_copy(st);
                } else if shared.helpers_stop.load(Ordering::Relaxed) {
                    break;
                }
            }
        })?
    };
    drop(ready_tx);
    for _ in 0..2 {
        match ready_rx.recv_timeout(Duration::from_secs(10)) {
            Ok(Ok(_)) => {}
            Ok(Err(e)) => {
                return Err(anyhow!(
                    "unable to start the servo's helper threads since {e}"
                ));
            }
            Err(_) => {
                return Err(anyhow!(
                    "unable to start the servo's helper threads since they did not report ready"
                ));
            }
        }
    }

    // the FRI socket on fri.bind_addr (KUKA's sample binds INADDR_ANY, fri-1x.md §1; we never do)
    let controller: IpAddr = cfg.fri.controller_addr.parse().with_context(|| {
        format!(
            "unable to parse fri.controller_addr {:?}",
            cfg.fri.controller_addr
        )
    })?;
    let bind_ip = resolve_bind_addr(&cfg.fri, controller)?;
    let sock = UdpSocket::bind((bind_ip, opts.fri_port)).map_err(|e| {
        let what = format!(
            "unable to bind the FRI UDP port {bind_ip}:{} (fri.bind_addr, fri.port / --fri-port)",
            opts.fri_port
        );
        if e.kind() == std::io::ErrorKind::AddrInUse {
            // exit 69: another process holds the port (a second servo, a stale one)
            anyhow::Error::new(e).context(rt_config::lifecycle::Unavailable::new(format!(
                "{what} since another process holds it"
            )))
        } else {
            anyhow::Error::new(e).context(what)
        }
    })?;
    let timeout = Duration::from_secs_f64(period_s * cfg.servo.recv_timeout_periods);
    sock.set_read_timeout(Some(timeout))
        .context("unable to set the FRI socket timeout")?;
    let port = sock.local_addr()?.port();
    if opts.print_port {
        let mut out = std::io::stdout().lock();
        writeln!(out, "{}", serde_json::json!({ "fri_port": port }))?;
        out.flush()?;
    }
    if let Some(tx) = &opts.on_ready {
        let _ = tx.send(port);
    }
    tracing::info!(
        "ready on UDP {bind_ip}:{port}, controller {controller}, prefix {:?}, {:?} via KRL {:?}",
        opts.ipc.prefix,
        cfg.servo.control_mode,
        cfg.fri.krl_convention
    );
    let live = crate::notify::RtLiveness::new(opts.lifecycle.stall_rt_after_cycles);
    let _lifecycle = {
        let extra_stop = opts.stop.clone();
        crate::notify::start(
            &opts.lifecycle,
            &live,
            crate::notify::Endpoint {
                port,
                controller,
                period_s,
            },
            move || STOP.load(Ordering::Relaxed) || extra_stop.load(Ordering::Relaxed),
        )?
    };

    // 6. the RT thread
    let alloc_active = alloc_count::counter_active();
    let rt_cfg = rt.clone();
    let recv_periods = cfg.servo.recv_timeout_periods;
    let max_cycles = opts.max_cycles;
    let rt_shared = shared.clone();
    let extra_stop = opts.stop.clone();
    let rt = spawn_named("fri-servo-rt", move || {
        let shared = rt_shared;
        let setup = realtime::elevate_current_thread(
            rt_cfg.priority,
            rt_cfg.cpu,
            rt_cfg.prefault_stack_bytes,
        );
        let mut params = params;
        let failures = setup.failures();
        if !failures.is_empty() {
            // (still before the loop: logging is fine here)
            if rt_cfg.policy == rt_config::RtPolicy::Enforce {
                tracing::error!(
                    "refusing to command the robot since the RT thread set-up failed (policy enforce): {}; mirroring only",
                    failures.join("; ")
                );
                params.request_command_mode = false;
            } else {
                tracing::warn!("policy warn: {}", failures.join("; "));
            }
        }
        let mut core = ServoCore::new(params);
        let mut ring_rx = ring_rx;
        let mut stop_rx = stop_rx;
        let mut buf = [0u8; 2048];
        let mut out = [0u8; CMD_SIZE];
        let mut counters = RtCounters::default();
        let mut link = FriLink::new(controller);
        let mut last_rx: Option<u64> = None;
        let mut first_rx: Option<u64> = None;
        let mut stop_since: Option<u64> = None;
        let mut cur_period_ns = (period_s * 1e9) as u64;
        let a0 = alloc_count::tracked_allocations();
        let f0 = alloc_count::tracked_frees();
        alloc_count::track_current_thread(true);
        loop {
            live.tick(|| STOP.load(Ordering::Relaxed) || extra_stop.load(Ordering::Relaxed));
            if (STOP.load(Ordering::Relaxed) || extra_stop.load(Ordering::Relaxed))
                && stop_since.is_none()
            {
                core.request_shutdown();
                stop_since = Some(monotonic_ns());
            }
            if let Some(t0) = stop_since {
                // orderly: motion stopped, command mode released; or 2 s / no KRC at all
                if core.shutdown_complete()
                    || first_rx.is_none()
                    || monotonic_ns() - t0 > 2_000_000_000
                {
                    break;
                }
            }
            if max_cycles.is_some_and(|m| core.state().cycle >= m) {
                break;
            }
            let (n, src) = match sock.recv_from(&mut buf) {
                Ok(v) => v,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    counters.timeouts += 1;
                    continue;
                }
                Err(_) => {
                    counters.recv_errors += 1;
                    continue;
                }
            };
            let t_rx = monotonic_ns();
            match link.admit(src, t_rx) {
                Source::Controller => {}
                Source::ForeignAddress => {
                    counters.foreign += 1;
                    continue;
                }
                Source::ForeignPort => {
                    counters.foreign += 1;
                    counters.foreign_port += 1;
                    continue;
                }
            }
            let msr = match decode_msr(&buf[..n.min(buf.len())]) {
                Ok(m) if n == MSR_SIZE => m,
                _ => {
                    counters.bad += 1;
                    continue;
                }
            };
            link.valid_msr(src, t_rx);
            if let Some(prev) = last_rx {
                shared.inter_arrival.record_ns(t_rx - prev);
            }
            last_rx = Some(t_rx);
            first_rx.get_or_insert(t_rx);
            let cmd = core.cycle(&msr, t_rx, &mut stop_rx, &mut ring_rx);
            encode_cmd(cmd, &mut out);
            // compute time = MSR received → CMD ready to send (the send syscall itself can be
            // preempted by the woken peer on a busy host and is seen in the KRC's answer latency)
            let t_tx = monotonic_ns();
            if sock.send_to(&out, src).is_err() {
                counters.send_errors += 1;
            }
            shared.compute.record_ns(t_tx - t_rx);
            let st = core.state_mut();
            if st.servo_mode == servo_mode::COMMAND {
                counters.command_cycles += 1;
            }
            st.stats.timeouts = counters.timeouts;
            st.stats.foreign_datagrams = counters.foreign;
            st.stats.bad_datagrams = counters.bad;
            st.stats.fri_sessions = link.sessions();
            st.stats.compute_last_us = (t_tx - t_rx) as f64 * 1e-3;
            let pns = (st.period_s * 1e9) as u64;
            if pns != cur_period_ns && pns > 0 {
                // the KRC's period differs from the config: follow it
                cur_period_ns = pns;
                shared.period_ns.store(pns, Ordering::Relaxed);
                let _ = sock.set_read_timeout(Some(Duration::from_nanos(
                    (pns as f64 * recv_periods) as u64,
                )));
            }
            state_w.write(core.state());
            live.publish(core.state());
        }
        alloc_count::track_current_thread(false);
        let allocs = alloc_count::tracked_allocations() - a0;
        let frees = alloc_count::tracked_frees() - f0;
        let duration_s = first_rx.map_or(0.0, |t| (monotonic_ns() - t) as f64 * 1e-9);
        counters.sessions = link.sessions();
        RtResult {
            setup,
            counters,
            allocs,
            frees,
            duration_s,
            state: *core.state(),
        }
    })?;
    let res = rt
        .join()
        .map_err(|_| anyhow!("the servo's RT thread panicked"))?;
    shared.helpers_stop.store(true, Ordering::SeqCst);
    let _ = motion.join();
    let _ = publisher.join();

    let st = &res.state;
    let report = StatsReport {
        period_s: st.period_s,
        cycles: st.stats.cycles,
        command_cycles: res.counters.command_cycles,
        duration_s: res.duration_s,
        compute_us: shared.compute.summary(),
        compute_hist_1us: shared.compute.counts(),
        inter_arrival_us: shared.inter_arrival.summary(),
        inter_arrival_hist_1us: shared.inter_arrival.counts(),
        allocations_in_cycle: res.allocs,
        frees_in_cycle: res.frees,
        allocation_counter_active: alloc_active,
        timeouts: res.counters.timeouts,
        foreign_datagrams: res.counters.foreign,
        foreign_port_datagrams: res.counters.foreign_port,
        bind_addr: bind_ip.to_string(),
        fri_sessions: res.counters.sessions,
        sequence_resets: st.stats.sequence_resets,
        bad_msrs: st.stats.bad_msrs,
        motion_drops: shared.motion_drops.load(Ordering::Relaxed),
        bad_datagrams: res.counters.bad,
        msr_gaps: st.stats.msr_gaps,
        stale_msrs: st.stats.stale_msrs,
        send_errors: res.counters.send_errors,
        commands_received: st.stats.commands_received,
        commands_rejected: st.stats.commands_rejected,
        speed_override_cycles: st.stats.speed_override_cycles,
        ring_full_waits: shared.ring_full_waits.load(Ordering::Relaxed),
        stop_requests: st.stats.stop_requests,
        faults: st.faults,
        preempt_rt: checks.kernel.preempt_rt,
        policy: policy.into(),
        host_checks: checks.checks.clone(),
        mlockall: mlock,
        rt_setup: res.setup.steps.clone(),
        stale_nodes_removed: cleanup.removed,
    };
    if let Some(p) = &opts.stats_out {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(p, text)
            .with_context(|| format!("unable to write stats to {}", p.display()))?;
    }
    Ok(report)
}

#[derive(Default, Clone, Copy)]
struct RtCounters {
    timeouts: u64,
    recv_errors: u64,
    foreign: u64,
    foreign_port: u64,
    sessions: u64,
    bad: u64,
    send_errors: u64,
    command_cycles: u64,
}

struct RtResult {
    setup: RtSetupReport,
    counters: RtCounters,
    allocs: u64,
    frees: u64,
    duration_s: f64,
    state: RobotState,
}

/// The local address `fri.bind_addr` names: the address itself, or for `"route"` the source
/// address the kernel picks for datagrams to the controller (a connected probe socket; nothing is
/// sent). Never the unspecified address.
pub fn resolve_bind_addr(fri: &rt_config::FriConfig, controller: IpAddr) -> Result<IpAddr> {
    let ip = match fri.bind_addr() {
        Some(rt_config::BindAddr::Ip(ip)) => ip,
        Some(rt_config::BindAddr::Route) => {
            let any: IpAddr = if controller.is_ipv4() {
                std::net::Ipv4Addr::UNSPECIFIED.into()
            } else {
                std::net::Ipv6Addr::UNSPECIFIED.into()
            };
            let probe = UdpSocket::bind((any, 0))
                .and_then(|p| p.connect((controller, fri.port)).map(|()| p))
                .and_then(|p| p.local_addr())
                .with_context(|| {
                    format!(
                        "unable to resolve fri.bind_addr \"route\" since no route to the controller {controller} was found"
                    )
                })?;
            probe.ip()
        }
        None => {
            return Err(anyhow!(
                "unable to bind the FRI socket since fri.bind_addr {:?} is neither an IP address nor \"route\"",
                fri.bind_addr
            ));
        }
    };
    if ip.is_unspecified() {
        return Err(anyhow!(
            "unable to bind the FRI socket to {ip} since fri.bind_addr must name one address of this host"
        ));
    }
    Ok(ip)
}

/// The socket address a test KRC should send to for a servo on `port`.
pub fn servo_addr(port: u16) -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], port))
}

/// Convenience: a shortened summary line for stdout at exit.
pub fn summary_json(r: &StatsReport) -> serde_json::Value {
    serde_json::json!({
        "event": "exit",
        "cycles": r.cycles,
        "compute_us": { "p99": r.compute_us.p99, "p999": r.compute_us.p999, "max": r.compute_us.max },
        "allocations_in_cycle": r.allocations_in_cycle,
        "allocation_counter_active": r.allocation_counter_active,
        "foreign_datagrams": r.foreign_datagrams,
        "foreign_port_datagrams": r.foreign_port_datagrams,
        "bad_msrs": r.bad_msrs,
        "sequence_resets": r.sequence_resets,
        "motion_drops": r.motion_drops,
        "bad_datagrams": r.bad_datagrams,
        "commands_rejected": r.commands_rejected,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bind_addr_resolves_to_one_address_never_any() {
        let mut fri = rt_config::FriConfig::default();
        let lo: IpAddr = "127.0.0.1".parse().unwrap();
        assert_eq!(resolve_bind_addr(&fri, lo).unwrap(), lo);
        fri.bind_addr = "route".into();
        assert_eq!(
            resolve_bind_addr(&fri, lo).unwrap(),
            lo,
            "the route to loopback"
        );
        fri.bind_addr = "0.0.0.0".into();
        let e = resolve_bind_addr(&fri, lo).unwrap_err().to_string();
        assert!(e.contains("fri.bind_addr"), "{e}");
        fri.bind_addr = "eth0".into();
        assert!(resolve_bind_addr(&fri, lo).is_err());
    }
}
