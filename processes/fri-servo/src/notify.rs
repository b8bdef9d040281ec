//! The servo under systemd (DESIGN.md §9): `READY=1` once the FRI socket and the helper ports are
//! up, `WATCHDOG=1` only while the RT loop iterates (receive timeouts included: a KRC that is off
//! is no reason to restart the servo), `STATUS=` lines from the RT thread's published state, and
//! `STOPPING=1` on SIGTERM/SIGINT.
//!
//! The RT thread only does relaxed atomic stores and adds here ([`RtLiveness::tick`],
//! [`RtLiveness::publish`]); the notifications are sent by two non-RT helper threads
//! (`fri-servo-watchdog` from [`rt_config::lifecycle::Notifier::spawn_watchdog`] and
//! `fri-servo-notify`).

use std::net::IpAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use rt_config::lifecycle::{Heartbeat, Notifier, WatchdogGuard};
use shared_types::state::{RobotState, servo_mode};

/// How the servo talks to its service manager.
#[derive(Debug, Clone)]
pub struct ServoLifecycle {
    /// systemd notifications (disabled = none).
    pub notifier: Notifier,
    /// Test hook (`--test-stall-rt-after-cycles N`): after N loop iterations the RT thread stops
    /// iterating (it waits for the stop request instead), so a test can watch the watchdog pings
    /// stop. `None` in production.
    pub stall_rt_after_cycles: Option<u64>,
}

impl Default for ServoLifecycle {
    fn default() -> Self {
        Self {
            notifier: Notifier::disabled(),
            stall_rt_after_cycles: None,
        }
    }
}

/// What the RT thread publishes for the lifecycle helpers: a loop counter bumped every iteration
/// and the state of the last answered cycle.
#[derive(Debug)]
pub struct RtLiveness {
    loops: Heartbeat,
    cycles: AtomicU64,
    mode: AtomicU32,
    faults: AtomicU32,
    stall_after: u64,
}

impl RtLiveness {
    /// A fresh record; `stall_after` is the test hook of [`ServoLifecycle`].
    pub fn new(stall_after: Option<u64>) -> Arc<Self> {
        Arc::new(Self {
            loops: Heartbeat::new(),
            cycles: AtomicU64::new(0),
            mode: AtomicU32::new(servo_mode::WAITING),
            faults: AtomicU32::new(0),
            stall_after: stall_after.unwrap_or(0),
        })
    }

    /// RT thread, once per loop iteration (a datagram or a receive timeout). `stop_requested` ends
    /// the test stall so the servo still shuts down in order.
    #[inline]
    pub fn tick(&self, stop_requested: impl Fn() -> bool) {
        self.loops.beat();
        if self.stall_after != 0 && self.loops.count() >= self.stall_after {
            // the test hook: stop iterating (nothing is answered, the counter stands still)
            while !stop_requested() {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    }

    /// RT thread, after each answered cycle.
    #[inline]
    pub fn publish(&self, st: &RobotState) {
        self.cycles.store(st.stats.cycles, Ordering::Relaxed);
        self.mode.store(st.servo_mode, Ordering::Relaxed);
        self.faults.store(st.faults, Ordering::Relaxed);
    }

    /// Loop iterations so far.
    pub fn loops(&self) -> u64 {
        self.loops.count()
    }
}

/// Where the servo listens, for the status lines.
#[derive(Debug, Clone, Copy)]
pub struct Endpoint {
    /// The bound FRI UDP port.
    pub port: u16,
    /// `fri.controller_addr`.
    pub controller: IpAddr,
    /// The configured FRI period, s.
    pub period_s: f64,
}

/// The status line for one observation (pure: tested below).
fn status_line(ep: &Endpoint, obs: &Observation) -> String {
    let base = if obs.loop_stalled {
        format!(
            "RT loop stalled after {} iterations: no watchdog pings",
            obs.loops
        )
    } else if obs.cycles == 0 {
        format!(
            "waiting for the KRC: FRI on UDP port {}, controller {}",
            ep.port, ep.controller
        )
    } else if obs.krc_silent {
        format!(
            "KRC silent after {} cycles: waiting for the KRC on UDP port {}",
            obs.cycles, ep.port
        )
    } else {
        match obs.mode {
            servo_mode::COMMAND => "command mode: ready for trajectories on robot/motion".into(),
            servo_mode::MIRROR => {
                "monitor mode: mirroring the KRC, not commanding (the KRC is not in command mode)"
                    .into()
            }
            _ => format!("waiting for the KRC on UDP port {}", ep.port),
        }
    };
    if obs.faults != 0 {
        format!("{base}; latched faults {:#x}", obs.faults)
    } else {
        base
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Observation {
    loops: u64,
    cycles: u64,
    mode: u32,
    faults: u32,
    krc_silent: bool,
    loop_stalled: bool,
}

/// Keeps the lifecycle helper threads running; dropping it tells them to end without waiting (a
/// send to a service manager that does not read its socket blocks; exit must not wait for it).
/// It also sends `STOPPING=1` if a stop was requested and the status thread has not said so yet.
pub struct LifecycleThreads {
    _watchdog: WatchdogGuard,
    stop: Option<mpsc::Sender<()>>,
    status: Option<JoinHandle<()>>,
    stopping: Arc<Stopping>,
}

impl Drop for LifecycleThreads {
    fn drop(&mut self) {
        // a servo without a KRC stops within one receive timeout, often before the next poll
        self.stopping.announce_if_requested();
        drop(self.stop.take());
        drop(self.status.take());
    }
}

/// `STOPPING=1` exactly once, from whichever thread sees the stop request first.
struct Stopping {
    notifier: Notifier,
    requested: Box<dyn Fn() -> bool + Send + Sync>,
    sent: AtomicBool,
}

impl Stopping {
    /// True once `STOPPING=1` was sent (now or before).
    fn announce_if_requested(&self) -> bool {
        if self.sent.load(Ordering::Relaxed) {
            return true;
        }
        if !(self.requested)() {
            return false;
        }
        if !self.sent.swap(true, Ordering::Relaxed) {
            self.notifier.stopping();
            self.notifier
                .status("stopping: ending the motion smoothly and releasing command mode");
            tracing::info!("fri-servo: stopping");
        }
        true
    }
}

/// How often the status thread looks at the RT thread's record.
const STATUS_POLL: Duration = Duration::from_millis(100);
/// A loop counter standing still this long is a stalled RT loop (its iterations are at most
/// `recv_timeout_periods` × 100 ms apart).
const STALL_AFTER: Duration = Duration::from_secs(1);

/// Sends `READY=1` and starts the watchdog and status threads. Call once the FRI socket is bound
/// and the helper threads reported their ports, before the RT thread starts.
pub fn start(
    lc: &ServoLifecycle,
    live: &Arc<RtLiveness>,
    ep: Endpoint,
    stop_requested: impl Fn() -> bool + Send + Sync + 'static,
) -> Result<LifecycleThreads> {
    let n = lc.notifier.clone();
    let watchdog = n
        .spawn_watchdog(live.loops.advanced())
        .context("unable to start the servo's watchdog thread")?;
    n.ready();
    let stopping = Arc::new(Stopping {
        notifier: n.clone(),
        requested: Box::new(stop_requested),
        sent: AtomicBool::new(false),
    });
    let (stop_tx, stop_rx) = mpsc::channel::<()>();
    let status = if n.is_enabled() {
        let live = live.clone();
        let n = n.clone();
        let stopping = stopping.clone();
        Some(
            std::thread::Builder::new()
                .name("fri-servo-notify".into())
                .spawn(move || status_loop(&n, &live, ep, &stopping, &stop_rx))
                .context("unable to start the servo's notify thread")?,
        )
    } else {
        None
    };
    tracing::info!(
        "fri-servo: ready (systemd notifications {}, watchdog {:?})",
        if n.is_enabled() { "on" } else { "off" },
        n.watchdog_interval()
    );
    Ok(LifecycleThreads {
        _watchdog: watchdog,
        stop: Some(stop_tx),
        status,
        stopping,
    })
}

fn status_loop(
    n: &Notifier,
    live: &RtLiveness,
    ep: Endpoint,
    stopping: &Stopping,
    stop_rx: &mpsc::Receiver<()>,
) {
    let silent_after = Duration::from_secs_f64((ep.period_s * 5.0).max(0.5));
    let mut last_line = String::new();
    let (mut last_loops, mut loops_moved_at) = (live.loops(), Instant::now());
    let (mut last_cycles, mut cycles_moved_at) = (0u64, Instant::now());
    loop {
        let now = Instant::now();
        let loops = live.loops();
        if loops != last_loops {
            (last_loops, loops_moved_at) = (loops, now);
        }
        let cycles = live.cycles.load(Ordering::Relaxed);
        if cycles != last_cycles {
            (last_cycles, cycles_moved_at) = (cycles, now);
        }
        let obs = Observation {
            loops,
            cycles,
            mode: live.mode.load(Ordering::Relaxed),
            faults: live.faults.load(Ordering::Relaxed),
            krc_silent: now - cycles_moved_at >= silent_after,
            loop_stalled: now - loops_moved_at >= STALL_AFTER,
        };
        if !stopping.announce_if_requested() {
            let line = status_line(&ep, &obs);
            if line != last_line {
                n.status(&line);
                tracing::info!("fri-servo: {line}");
                last_line = line;
            }
        }
        match stop_rx.recv_timeout(STATUS_POLL) {
            Err(RecvTimeoutError::Timeout) => {}
            _ => break,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep() -> Endpoint {
        Endpoint {
            port: 49938,
            controller: "192.168.0.20".parse().unwrap(),
            period_s: 0.002,
        }
    }

    fn obs(cycles: u64, mode: u32) -> Observation {
        Observation {
            loops: 10,
            cycles,
            mode,
            faults: 0,
            krc_silent: false,
            loop_stalled: false,
        }
    }

    #[test]
    fn status_lines_follow_the_published_state() {
        let w = status_line(&ep(), &obs(0, servo_mode::WAITING));
        assert!(
            w.starts_with("waiting for the KRC")
                && w.contains("49938")
                && w.contains("192.168.0.20"),
            "{w}"
        );
        assert!(status_line(&ep(), &obs(5, servo_mode::COMMAND)).starts_with("command mode"));
        assert!(status_line(&ep(), &obs(5, servo_mode::MIRROR)).starts_with("monitor mode"));
        let silent = Observation {
            krc_silent: true,
            ..obs(5, servo_mode::COMMAND)
        };
        assert!(status_line(&ep(), &silent).starts_with("KRC silent"));
        let stalled = Observation {
            loop_stalled: true,
            ..silent
        };
        assert!(status_line(&ep(), &stalled).starts_with("RT loop stalled"));
        let faulted = Observation {
            faults: 0x40,
            ..obs(5, servo_mode::MIRROR)
        };
        assert!(status_line(&ep(), &faulted).ends_with("latched faults 0x40"));
    }

    #[test]
    fn the_stall_hook_stops_the_loop_counter() {
        let live = RtLiveness::new(Some(3));
        let stop = std::sync::atomic::AtomicBool::new(false);
        let requested = || stop.load(Ordering::Relaxed);
        live.tick(requested);
        live.tick(requested);
        assert_eq!(live.loops(), 2);
        std::thread::scope(|s| {
            let h = s.spawn(|| live.tick(requested));
            // the third tick stalls until the stop request
            while live.loops() < 3 {
                std::thread::yield_now();
            }
            assert!(!h.is_finished());
            stop.store(true, Ordering::Relaxed);
            h.join().unwrap();
        });
        live.tick(requested);
        assert_eq!(
            live.loops(),
            4,
            "after the stop request ticks return at once"
        );
        let never = RtLiveness::new(None);
        for _ in 0..100 {
            never.tick(|| false);
        }
        assert_eq!(never.loops(), 100);
    }
}
