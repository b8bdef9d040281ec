//! `fri-servo --config C [--ipc-config F] [--prefix P] [--fri-port N] [--stats-out FILE]`: the
//! real-time FRI servo. Prints `{"fri_port": N}` on stdout when ready (port 0 = a free port), and
//! a one-line exit summary on stdout at the end; logs go to stderr. Under systemd it notifies
//! `READY=1`, `STATUS=`, `WATCHDOG=1` and `STOPPING=1` (DESIGN.md §9); exit codes as §9 says
//! (78 a bad config, 69 the FRI port held by another process).
//!
//! `fri-servo peer --prefix P`: a non-RT motion client (tests, fault injection).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use fri_servo::notify::ServoLifecycle;
use fri_servo::peer::{self, PeerOptions};
use fri_servo::runtime::{self, ServoOptions};
use rt_config::lifecycle::{self, Notifier};
use shared_types::ipc::IpcSetup;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[global_allocator]
static ALLOC: fri_servo::alloc_count::CountingAlloc = fri_servo::alloc_count::CountingAlloc;

#[derive(Parser, Debug)]
#[command(
    name = "fri-servo",
    version = shared_types::provenance::VERSION_LINE,
    about = "tidyarm real-time FRI servo",
    args_conflicts_with_subcommands = true
)]
struct Args {
    #[command(subcommand)]
    cmd: Option<Cmd>,
    /// System configuration (config/tidyarm.toml).
    #[arg(long, default_value = "config/tidyarm.toml")]
    config: PathBuf,
    /// iceoryx2 prefix (domain); default $TIDYARM_IPC_PREFIX or "tidyarm_".
    #[arg(long)]
    prefix: Option<String>,
    /// iceoryx2 config file (default: $TIDYARM_ICEORYX2_CONFIG, else config/iceoryx2.toml found
    /// upward from cwd/executable).
    #[arg(long, alias = "iceoryx-config")]
    ipc_config: Option<PathBuf>,
    /// UDP port to bind; 0 picks a free port. Default: fri.port of the config.
    #[arg(long)]
    fri_port: Option<u16>,
    /// Write the statistics JSON (timing histograms, allocations in cycle, counters) here at exit.
    #[arg(long)]
    stats_out: Option<PathBuf>,
    /// Stop after this many answered cycles.
    #[arg(long)]
    max_cycles: Option<u64>,
    /// Test hook: the RT loop stops iterating after this many iterations (watchdog tests).
    #[arg(long, hide = true)]
    test_stall_rt_after_cycles: Option<u64>,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Non-RT motion client: sends small trajectories with a short lease, keeps them alive at 20 Hz.
    Peer {
        /// iceoryx2 prefix.
        #[arg(long)]
        prefix: Option<String>,
        /// iceoryx2 config file.
        #[arg(long, alias = "iceoryx-config")]
        ipc_config: Option<PathBuf>,
        /// Stop after this many seconds (default: run until killed).
        #[arg(long)]
        duration_s: Option<f64>,
        /// Motion amplitude on A1/A4, rad.
        #[arg(long, default_value_t = 0.05)]
        amplitude_rad: f64,
        /// Duration of each motion, s.
        #[arg(long, default_value_t = 1.0)]
        motion_s: f64,
    },
}

fn main() -> ExitCode {
    let args: Args = rt_config::cli::parse();
    lifecycle::run_main("fri-servo", || run(args))
}

fn run(args: Args) -> Result<()> {
    if let Some(Cmd::Peer {
        prefix,
        ipc_config,
        duration_s,
        amplitude_rad,
        motion_s,
    }) = args.cmd
    {
        let o = PeerOptions {
            ipc: IpcSetup::from_cli(prefix.as_deref(), ipc_config),
            duration: duration_s.map(Duration::from_secs_f64),
            amplitude_rad,
            motion_s,
            ..PeerOptions::default()
        };
        return peer::run_peer(&o);
    }
    let config = rt_config::Config::load(&args.config).context("unable to start fri-servo")?;
    runtime::install_signal_handlers();
    let opts = ServoOptions {
        fri_port: args.fri_port.unwrap_or(config.fri.port),
        config,
        ipc: IpcSetup::from_cli(args.prefix.as_deref(), args.ipc_config),
        stats_out: args.stats_out,
        max_cycles: args.max_cycles,
        print_port: true,
        stop: Default::default(),
        on_ready: None,
        lifecycle: ServoLifecycle {
            notifier: Notifier::from_env(),
            stall_rt_after_cycles: args.test_stall_rt_after_cycles,
        },
    };
    let report = runtime::run(opts)?;
    println!("{}", runtime::summary_json(&report));
    Ok(())
}
