//! The controller half of `robot-sim`: a simulated KUKA KRC2lr that speaks FRI 1.x byte for byte
//! over UDP to the servo (`robot-sim run`).
//!
//! - [`core`]: per-cycle logic (MSR building, state machine OFF/MON/CMD, quality model, KRL
//!   handshakes, command limit checks, joint impedance / position dynamics, contacts).
//! - [`net`]: the UDP socket with kernel receive timestamps (`SO_TIMESTAMPNS`).
//! - [`contact`]: the [`contact::ExternalForces`] trait and the table plane.
//! - [`world`] / [`plugins`]: the world snapshot shared with plug-in workers, and the hook list.
//! - [`faults`], [`quality`], [`krl`], [`dynamics`], [`stats`].
//!
//! Clocks (DESIGN.md §3): `realtime` sends one MSR every T by absolute deadlines, the controller
//! thread at SCHED_FIFO above the servo when permitted; `lockstep` sends the next MSR as soon as
//! the answer arrived and no `sim/clock` participant is busy.
//!
//! Stdout carries exactly one JSON line, `{"krc_port": N}`, once the socket is bound. Statistics
//! go to `--stats-out` at exit, also after SIGTERM/SIGINT.

// Joint-space math indexes several 7-arrays by the joint number.
#![allow(clippy::needless_range_loop)]

pub mod contact;
pub mod core;
pub mod dynamics;
pub mod faults;
pub mod krl;
pub mod net;
pub mod plugins;
pub mod quality;
pub mod stats;
pub mod trace;
pub mod world;

use std::collections::HashMap;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use rt_config::{ClockMode, Config};
use serde_json::json;
use shared_types::clock::{ClockFlag, clock_busy};
use shared_types::fri::MSR_SIZE;

use self::core::Krc;
use self::net::{KrcSocket, monotonic_ns, realtime_ns, sleep_until_monotonic};
use self::world::{Hooks, SharedWorld, WorkerContext};

/// Clock mode on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ClockArg {
    /// One MSR every period of wall-clock time.
    Realtime,
    /// Next MSR when the answer arrived and no participant is busy.
    Lockstep,
}

/// `robot-sim run`.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// The tidyarm configuration.
    #[arg(long, default_value = "config/tidyarm.toml")]
    pub config: PathBuf,
    /// Scenario file (scene, objects) for the cell plug-ins.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Put the scenario's objects at seeded random, non-overlapping poses inside the start view
    /// (as `[scene] random_poses` does, with this seed instead of `[scene] seed`; given poses are
    /// ignored).
    #[arg(long, requires = "scenario")]
    pub layout_seed: Option<u64>,
    /// Clock mode (default: `sim.clock` of the config).
    #[arg(long, value_enum)]
    pub clock: Option<ClockArg>,
    /// iceoryx2 prefix (isolates parallel runs).
    #[arg(long)]
    pub prefix: Option<String>,
    /// iceoryx2 config file (default `$TIDYARM_ICEORYX2_CONFIG`, else `config/iceoryx2.toml`
    /// searched upward); the binary exports it as `$TIDYARM_ICEORYX2_CONFIG` for every worker.
    #[arg(long, alias = "iceoryx-config")]
    pub ipc_config: Option<PathBuf>,
    /// The servo's FRI port on 127.0.0.1 (default: `fri.port`).
    #[arg(long)]
    pub fri_port: Option<u16>,
    /// Address the servo listens on (default 127.0.0.1).
    #[arg(long, default_value = "127.0.0.1")]
    pub fri_host: std::net::IpAddr,
    /// Port the KRC binds (0 = any free port; printed as `{"krc_port": N}`).
    #[arg(long, default_value_t = 0)]
    pub krc_port: u16,
    /// FRI period override, s (default: `fri.period_s`).
    #[arg(long)]
    pub period_s: Option<f64>,
    /// Stop after this much robot time, s.
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Stop after this many cycles.
    #[arg(long)]
    pub max_cycles: Option<u64>,
    /// Write run statistics (JSON) here at exit and on SIGTERM/SIGINT.
    #[arg(long)]
    pub stats_out: Option<PathBuf>,
    /// Write the arm's true trajectory here, one record per cycle ([`trace`]).
    #[arg(long)]
    pub trace_out: Option<PathBuf>,
    /// Write where every scene object is at the end (JSON: name, place, base-frame position)
    /// here when the run ends.
    #[arg(long)]
    pub truth_out: Option<PathBuf>,
    /// Draw the simulator's truth (its camera's intrinsics, distortion and hand-eye transform,
    /// the table height, the tray pose) away from what the config tells the planners, seeded
    /// ([`crate::truth::perturbed`]); the `[sim.camera]` and `[sim.truth]` of the config are
    /// replaced.
    #[arg(long, value_name = "SEED")]
    pub perturb: Option<u64>,
    /// Write the effective truth (JSON, [`crate::truth::SimTruth`]) here at start.
    #[arg(long)]
    pub sim_truth_out: Option<PathBuf>,
    /// Pin the controller thread to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Do not try SCHED_FIFO for the controller thread.
    #[arg(long)]
    pub no_fifo: bool,
    /// Things in the arm's way.
    #[command(flatten)]
    pub contacts: contact::ContactArgs,
}

static STOP: AtomicBool = AtomicBool::new(false);
/// SIGUSR1 arrived: arm the `[sim.faults] at_signal` faults.
static ARM_FAULTS: AtomicBool = AtomicBool::new(false);
/// SIGUSR1 arrived at some point (`[sim.contacts] at_signal`).
static SIGNALLED: AtomicBool = AtomicBool::new(false);

/// True once `robot-sim run` received SIGUSR1.
pub fn arming_signal_seen() -> bool {
    SIGNALLED.load(Ordering::SeqCst)
}

extern "C" fn on_signal(_sig: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

extern "C" fn on_arm_signal(_sig: libc::c_int) {
    ARM_FAULTS.store(true, Ordering::SeqCst);
    SIGNALLED.store(true, Ordering::SeqCst);
}

fn install_signal_handlers() {
    let h = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic (async-signal-safe).
    unsafe {
        libc::signal(libc::SIGTERM, h);
        libc::signal(libc::SIGINT, h);
        libc::signal(
            libc::SIGUSR1,
            on_arm_signal as extern "C" fn(libc::c_int) as libc::sighandler_t,
        );
    }
}

/// Requests the running simulator to stop (as SIGTERM does).
pub fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}

struct LoopSetup {
    period_s: f64,
    servo: SocketAddr,
    /// A second socket on the KRC's address (`foreign_port` fault events).
    impostor: Option<KrcSocket>,
    max_cycles: u64,
    world: SharedWorld,
    cycle_hooks: Vec<Box<dyn world::CycleHook>>,
    ipc_prefix: Option<String>,
    answer_timeout_s: f64,
}

/// `robot-sim run`.
pub fn run(args: RunArgs) -> Result<()> {
    let mut cfg = Config::load(&args.config)?;
    args.contacts.apply(&mut cfg.sim.contacts);
    if let Some(seed) = args.perturb {
        cfg = crate::truth::perturbed(&cfg, seed);
    }
    if let Some(p) = &args.sim_truth_out {
        crate::truth::SimTruth::of(&cfg, args.perturb).write(p)?;
    }
    let clock = match args.clock {
        Some(ClockArg::Realtime) => ClockMode::Realtime,
        Some(ClockArg::Lockstep) => ClockMode::Lockstep,
        None => cfg.sim.clock,
    };
    let period_s = args.period_s.unwrap_or(cfg.fri.period_s);
    anyhow::ensure!(
        (0.0005..=0.1).contains(&period_s),
        "unable to run since the period {period_s} s is outside 0.0005 ..= 0.1 s"
    );
    install_signal_handlers();
    let sock =
        KrcSocket::bind(SocketAddr::from(([127, 0, 0, 1], args.krc_port))).with_context(|| {
            format!(
                "unable to bind the KRC socket on 127.0.0.1:{}",
                args.krc_port
            )
        })?;
    let port = sock.local_addr()?.port();
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "{}", json!({"krc_port": port}))?;
        out.flush()?;
    }
    let servo = SocketAddr::new(args.fri_host, args.fri_port.unwrap_or(cfg.fri.port));
    let impostor = if krc_needs_impostor(&cfg) {
        Some(
            KrcSocket::bind(SocketAddr::from(([127, 0, 0, 1], 0)))
                .context("unable to bind the impostor socket of the foreign_port fault")?,
        )
    } else {
        None
    };
    eprintln!(
        "robot-sim: KRC on 127.0.0.1:{port} → servo {servo}, clock {clock:?}, T = {period_s} s, KRL convention {:?}",
        cfg.fri.krl_convention
    );

    let mut hooks = Hooks::default();
    plugins::install(
        &plugins::PluginContext {
            config: &cfg,
            scenario: args.scenario.as_deref(),
            layout_seed: args.layout_seed,
        },
        &mut hooks,
    )?;
    let q0 = cfg.cell.start_q_rad;
    let krc = Krc::new(
        &cfg,
        period_s,
        q0,
        std::mem::take(&mut hooks.contacts),
        clock == ClockMode::Lockstep,
    );
    let world = SharedWorld::new(krc.snapshot());
    let cfg_arc = Arc::new(cfg.clone());
    let ipc_prefix = args
        .prefix
        .clone()
        .or_else(|| std::env::var(shared_types::ipc::PREFIX_ENV).ok())
        .unwrap_or_else(|| shared_types::ipc::DEFAULT_PREFIX.to_string());
    let mut workers = Vec::new();
    for (name, w) in std::mem::take(&mut hooks.workers) {
        let ctx = WorkerContext {
            world: world.clone(),
            config: cfg_arc.clone(),
            scenario: args.scenario.clone(),
            ipc_prefix: ipc_prefix.clone(),
            clock,
            period_s,
        };
        let n = name.clone();
        workers.push((
            name.clone(),
            std::thread::Builder::new()
                .name(format!("sim-{name}"))
                .spawn(move || {
                    if let Err(e) = w(ctx) {
                        eprintln!("robot-sim: worker {n} failed: {e:#}");
                    }
                })?,
        ));
    }

    let max_cycles = args.max_cycles.unwrap_or(u64::MAX).min(
        args.duration_s
            .map_or(u64::MAX, |d| (d / period_s).round() as u64),
    );
    if let Some(p) = &args.trace_out {
        let hook = trace::TraceHook::create(p)
            .with_context(|| format!("unable to create the trajectory trace {}", p.display()))?;
        hooks.add_cycle_hook(hook);
    }
    let setup = LoopSetup {
        period_s,
        servo,
        impostor,
        max_cycles,
        world: world.clone(),
        cycle_hooks: std::mem::take(&mut hooks.cycle_hooks),
        ipc_prefix: Some(ipc_prefix),
        answer_timeout_s: cfg.sim.krc.lockstep_answer_timeout_s,
    };
    let rt_prio = cfg.realtime.priority + cfg.sim.krc.fifo_priority_offset;
    let (cpu, no_fifo) = (args.cpu, args.no_fifo);
    let wall0 = monotonic_ns();
    let ctl = std::thread::Builder::new().name("krc".into()).spawn(
        move || -> Result<(Krc, serde_json::Value)> {
            let sched = if clock == ClockMode::Realtime {
                elevate(rt_prio, cpu, no_fifo)
            } else {
                json!({"policy": "SCHED_OTHER", "priority": 0, "detail": "lockstep clock"})
            };
            let mut krc = krc;
            let mut setup = setup;
            match clock {
                ClockMode::Realtime => realtime_loop(&mut krc, &sock, &mut setup),
                ClockMode::Lockstep => lockstep_loop(&mut krc, &sock, &mut setup)?,
            }
            Ok((krc, sched))
        },
    )?;
    let result = ctl
        .join()
        .map_err(|_| anyhow::anyhow!("the KRC controller thread panicked"))?;
    world.request_stop();
    for (name, h) in workers {
        if h.join().is_err() {
            eprintln!("robot-sim: worker {name} panicked");
        }
    }
    let (krc, sched) = result?;
    let wall_s = (monotonic_ns() - wall0) as f64 * 1e-9;
    let mut stats = krc.stats.to_json();
    let obj = stats.as_object_mut().expect("stats object");
    obj.insert("clock".into(), json!(format!("{clock:?}").to_lowercase()));
    obj.insert("period_s".into(), json!(period_s));
    obj.insert("robot_time_s".into(), json!(krc.cycle() as f64 * period_s));
    obj.insert("wall_time_s".into(), json!(wall_s));
    obj.insert("sched".into(), sched);
    obj.insert(
        "krl_convention".into(),
        json!(format!("{:?}", cfg.fri.krl_convention).to_lowercase()),
    );
    obj.insert("final_state".into(), json!(krc.state()));
    obj.insert("final_q_rad".into(), json!(krc.q()));
    obj.insert("contacts".into(), krc.contact_stats());
    eprintln!(
        "robot-sim: {} cycles, {} answered, {} missed (max {} in a row), {} CMD→MON drops, answer latency p99 {} µs",
        krc.stats.cycles,
        krc.stats.answered,
        krc.stats.missed_answers,
        krc.stats.max_consecutive_missed,
        krc.stats.cmd_mode_drops,
        krc.stats.answer_latency_us.quantile(0.99)
    );
    if let Some(p) = &args.stats_out {
        std::fs::write(p, serde_json::to_string_pretty(&stats)?)
            .with_context(|| format!("unable to write stats to {}", p.display()))?;
    }
    if let Some(p) = &args.truth_out {
        std::fs::write(p, serde_json::to_string_pretty(&scene_truth())?)
            .with_context(|| format!("unable to write the scene truth to {}", p.display()))?;
    }
    Ok(())
}

/// Where every object of the running cell is (empty without a cell).
fn scene_truth() -> serde_json::Value {
    let Some(cell) = crate::cell::live_cell() else {
        return json!({"objects": []});
    };
    let c = cell.lock().unwrap_or_else(|e| e.into_inner());
    let objects: Vec<serde_json::Value> = c
        .scene
        .objects
        .iter()
        .zip(&c.places)
        .map(|(o, place)| {
            let t = o.pose3.unwrap_or_else(|| o.pose.to_isometry());
            let b = c.params.t_base_table * t;
            json!({
                "name": o.name,
                "place": place,
                "base_xyz_m": [b.translation.x, b.translation.y, b.translation.z],
            })
        })
        .collect();
    json!({"objects": objects})
}

fn elevate(priority: i32, cpu: Option<usize>, no_fifo: bool) -> serde_json::Value {
    let mut detail = Vec::new();
    if let Some(c) = cpu {
        detail.push(rt_config::realtime::pin_current_thread(c).detail);
    }
    if !no_fifo {
        let m = rt_config::realtime::lock_memory();
        detail.push(m.detail);
        let f = rt_config::realtime::set_current_thread_fifo(priority);
        if !f.ok {
            eprintln!("robot-sim: warning: {} (running SCHED_OTHER)", f.detail);
        }
        detail.push(f.detail);
    }
    let (pol, prio) = rt_config::realtime::current_thread_sched();
    json!({
        "policy": if pol == libc::SCHED_FIFO { "SCHED_FIFO" } else { "SCHED_OTHER" },
        "priority": prio,
        "cpu": cpu,
        "detail": detail,
    })
}

/// MSR datagrams waiting to go out (delay / reorder faults).
struct Outbox {
    delayed: Vec<(u64, usize, [u8; MSR_SIZE], bool)>,
    held: Option<(usize, [u8; MSR_SIZE])>,
}

impl Outbox {
    fn new() -> Self {
        Self {
            delayed: Vec::with_capacity(64),
            held: None,
        }
    }
}

fn krc_needs_impostor(cfg: &Config) -> bool {
    self::faults::FaultInjector::new(&cfg.sim.faults, cfg.sim.seed).needs_impostor()
}

/// Sends the current cycle's MSR with its faults (a `foreign_port` event sends a copy from the
/// impostor socket first). Returns (send time CLOCK_REALTIME, whether the servo can answer it
/// in this cycle).
fn send_msr(
    krc: &mut Krc,
    sock: &KrcSocket,
    impostor: Option<&KrcSocket>,
    servo: SocketAddr,
    out: &mut Outbox,
) -> (u64, bool) {
    let mut buf = [0u8; MSR_SIZE];
    krc.build_msr(&mut buf);
    let cycle = krc.cycle();
    if ARM_FAULTS.swap(false, Ordering::SeqCst) {
        krc.arm_faults();
    }
    let fate = krc.faults().msr_fate(cycle);
    let mut len = MSR_SIZE;
    let mut reachable = true;
    if fate.corrupt {
        len = krc.faults().corrupt(&mut buf);
        krc.stats.faults[4] += 1;
        reachable = false;
    }
    let now_rt = realtime_ns();
    if fate.drop {
        krc.stats.faults[0] += 1;
        return (now_rt, false);
    }
    if fate.reorder {
        krc.stats.faults[3] += 1;
        // hold this one; it goes out after the next MSR
        if let Some((l, b)) = out.held.replace((len, buf)) {
            sock.send_to(&b[..l], servo);
        }
        return (now_rt, false);
    }
    if fate.delay {
        krc.stats.faults[1] += 1;
        let due = monotonic_ns() + (krc.faults().delay_s() * 1e9) as u64;
        if out.delayed.len() < out.delayed.capacity() {
            out.delayed.push((due, len, buf, true));
        }
        return (now_rt, reachable);
    }
    if let Some(imp) = impostor
        && krc.effects().foreign_port
    {
        imp.send_to(&buf[..len], servo);
        krc.stats.impostor_sent += 1;
    }
    sock.send_to(&buf[..len], servo);
    if fate.duplicate {
        krc.stats.faults[2] += 1;
        sock.send_to(&buf[..len], servo);
    }
    if let Some((l, b)) = out.held.take() {
        sock.send_to(&b[..l], servo);
    }
    (now_rt, reachable)
}

/// Sends delayed datagrams that are due; returns the CLOCK_REALTIME send time of the current
/// cycle's MSR when it was among them.
fn flush_delayed(sock: &KrcSocket, servo: SocketAddr, out: &mut Outbox) -> Option<u64> {
    let now = monotonic_ns();
    let mut sent_current = None;
    let mut i = 0;
    while i < out.delayed.len() {
        if out.delayed[i].0 <= now {
            let (_, l, b, cur) = out.delayed.swap_remove(i);
            let t = realtime_ns();
            sock.send_to(&b[..l], servo);
            if cur {
                sent_current = Some(t);
            }
        } else {
            i += 1;
        }
    }
    sent_current
}

fn next_delayed_due(out: &Outbox) -> Option<u64> {
    out.delayed.iter().map(|d| d.0).min()
}

fn drain(krc: &mut Krc, sock: &KrcSocket, servo: SocketAddr, send_rt: u64, buf: &mut [u8]) {
    while let Some(r) = sock.recv(buf) {
        if r.from != servo {
            krc.stats.foreign_datagrams += 1;
            continue;
        }
        let len = r.len.min(buf.len());
        let latency_s = r.kernel_ts_ns.saturating_sub(send_rt) as f64 * 1e-9;
        let _ = if r.len > buf.len() {
            krc.stats.invalid_datagrams += 1;
            core::Verdict::Invalid
        } else {
            krc.on_datagram(&buf[..len], latency_s)
        };
    }
}

fn after_cycle(krc: &mut Krc, setup: &mut LoopSetup) {
    if let Some(imp) = &setup.impostor {
        let mut buf = [0u8; 2048];
        while imp.recv(&mut buf).is_some() {
            krc.stats.impostor_answers += 1;
        }
    }
    let snap = krc.snapshot();
    for h in setup.cycle_hooks.iter_mut() {
        h.on_cycle(&snap);
    }
    setup.world.try_publish(&snap);
}

fn realtime_loop(krc: &mut Krc, sock: &KrcSocket, setup: &mut LoopSetup) {
    let t_ns = (setup.period_s * 1e9).round() as u64;
    let servo = setup.servo;
    let mut out = Outbox::new();
    let mut buf = [0u8; 2048];
    let mut deadline = monotonic_ns();
    let mut deadline_rt = realtime_ns();
    loop {
        // --- send MSR n at its deadline
        let late_us = monotonic_ns().saturating_sub(deadline) as f64 * 1e-3;
        krc.stats.send_lateness_us.record(late_us);
        let (mut send_rt, _) = send_msr(krc, sock, setup.impostor.as_ref(), servo, &mut out);
        // The servo gets at least 0.9 T after the actual send even when this thread woke late,
        // so the simulator's own lateness is not charged to the servo (it shows as overruns).
        let sent_at = monotonic_ns();
        let next = (deadline + t_ns).max(sent_at + t_ns * 9 / 10);
        // --- collect answers until MSR n+1 is due
        loop {
            if let Some(t) = flush_delayed(sock, servo, &mut out) {
                send_rt = t;
            }
            let now = monotonic_ns();
            if now >= next {
                break;
            }
            let wake = next_delayed_due(&out).map_or(next, |d| d.min(next));
            if sock.wait_readable(Duration::from_nanos(wake.saturating_sub(now))) {
                drain(krc, sock, servo, send_rt, &mut buf);
            }
        }
        krc.end_cycle(deadline_rt);
        after_cycle(krc, setup);
        if STOP.load(Ordering::Relaxed) || krc.closed() || krc.cycle() >= setup.max_cycles {
            break;
        }
        deadline += t_ns;
        deadline_rt += t_ns;
        let now = monotonic_ns();
        if next > deadline || now > deadline + t_ns / 2 {
            // this thread ran late (it woke late or gave the servo extra time): restart the
            // schedule from now rather than sending a burst of short cycles
            krc.stats.overruns += 1;
            let behind = now.max(next) - deadline;
            deadline += behind;
            deadline_rt += behind;
        }
        if now < deadline {
            sleep_until_monotonic(deadline);
        }
    }
}

/// Busy/idle registry of the lockstep clock: per participant its newest flag, when its
/// liveness was last checked, and (for `IDLE_FOR`) the cycles it still allows.
struct ClockRegistry {
    flags: HashMap<u64, (ClockFlag, u64, u64)>,
}

impl ClockRegistry {
    fn update(&mut self, f: ClockFlag) {
        if f.busy == clock_busy::LEAVING {
            self.flags.remove(&f.participant_id);
        } else {
            let keep = self
                .flags
                .get(&f.participant_id)
                .is_some_and(|(old, _, _)| old.seq > f.seq);
            if !keep {
                self.flags.insert(f.participant_id, (f, 0, f.idle_cycles));
            }
        }
    }

    /// One MSR went out: `IDLE_FOR` participants allow one cycle less.
    fn cycle_sent(&mut self) {
        for (f, _, left) in self.flags.values_mut() {
            if f.busy == clock_busy::IDLE_FOR {
                *left = left.saturating_sub(1);
            }
        }
    }

    /// True when some live participant is busy (dead ones are forgotten).
    fn any_busy(&mut self) -> bool {
        let now = monotonic_ns();
        let mut dead = Vec::new();
        let mut busy = false;
        for (id, (f, checked, left)) in self.flags.iter_mut() {
            let holds =
                f.busy == clock_busy::BUSY || (f.busy == clock_busy::IDLE_FOR && *left == 0);
            if !holds {
                continue;
            }
            if now.saturating_sub(*checked) > 50_000_000 {
                *checked = now;
                if !f.process_alive() {
                    dead.push(*id);
                    continue;
                }
            }
            busy = true;
        }
        for id in dead {
            eprintln!("robot-sim: sim/clock participant {id:#x} is gone; counting it idle");
            self.flags.remove(&id);
        }
        busy
    }
}

fn lockstep_loop(krc: &mut Krc, sock: &KrcSocket, setup: &mut LoopSetup) -> Result<()> {
    let servo = setup.servo;
    let ipc = shared_types::ipc::IpcSetup::from_cli(setup.ipc_prefix.as_deref(), None).config()?;
    if let Ok(r) = shared_types::ipc::cleanup_stale_nodes(&ipc)
        && r.removed > 0
    {
        eprintln!("robot-sim: removed {} stale iceoryx2 nodes", r.removed);
    }
    let node = shared_types::ipc::create_node(&ipc, "robot-sim-clock")?;
    let service = shared_types::services::open_sim_clock(&node)?;
    let sub = service
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("unable to subscribe to sim/clock since {e:?}"))?;
    let mut reg = ClockRegistry {
        flags: HashMap::new(),
    };
    let timeout_ns = (setup.answer_timeout_s * 1e9) as u64;
    let period_ns = (setup.period_s * 1e9).round() as u64;
    let mut out = Outbox::new();
    let mut buf = [0u8; 2048];
    loop {
        // --- barrier: no participant busy
        loop {
            while let Ok(Some(s)) = sub.receive() {
                reg.update(*s);
            }
            if !reg.any_busy() || STOP.load(Ordering::Relaxed) {
                break;
            }
            std::thread::sleep(Duration::from_micros(100));
        }
        reg.cycle_sent();
        let deadline_rt = realtime_ns();
        let (mut send_rt, reachable) =
            send_msr(krc, sock, setup.impostor.as_ref(), servo, &mut out);
        let start = monotonic_ns();
        let limit = if reachable { start + timeout_ns } else { start };
        loop {
            if let Some(t) = flush_delayed(sock, servo, &mut out) {
                send_rt = t;
            }
            let now = monotonic_ns();
            if krc.answered() || now >= limit && out.delayed.is_empty() {
                break;
            }
            let wake = next_delayed_due(&out).map_or(limit, |d| d.min(limit).max(now));
            if sock.wait_readable(Duration::from_nanos(wake.saturating_sub(now).max(1000))) {
                drain(krc, sock, servo, send_rt, &mut buf);
            }
        }
        let timed_out = reachable && !krc.answered() && monotonic_ns() >= start + timeout_ns;
        // stragglers already queued (duplicates) are read next cycle as late answers
        krc.end_cycle(deadline_rt);
        after_cycle(krc, setup);
        if timed_out {
            // The servo is gone, not slow. A real KRC does not wait for it: the cycles of the
            // time waited pass unanswered (the quality falls, the controller brakes in monitor
            // mode). Without them robot time would stand still around a servo restart and the
            // new servo would take over an arm still moving at the old command's speed. Their
            // MSRs are not sent: the real ones went to the dead servo while this loop waited,
            // and a burst of them now would only reach a restarted servo as stale.
            let waited = timeout_ns / period_ns.max(1);
            eprintln!(
                "robot-sim: no answer within {:.3} s at cycle {}: {} cycle(s) pass unanswered",
                setup.answer_timeout_s,
                krc.cycle(),
                waited.saturating_sub(1)
            );
            for _ in 1..waited {
                if STOP.load(Ordering::Relaxed) || krc.cycle() >= setup.max_cycles {
                    break;
                }
                let deadline_rt = realtime_ns();
                krc.end_cycle(deadline_rt);
                after_cycle(krc, setup);
            }
        }
        if STOP.load(Ordering::Relaxed) || krc.closed() || krc.cycle() >= setup.max_cycles {
            break;
        }
    }
    Ok(())
}
