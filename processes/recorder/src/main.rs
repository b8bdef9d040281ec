//! `recorder`: thin CLI over the library. `record` runs as a service (its systemd unit, the
//! simulated cell); `replay` publishes a recording on a private prefix; `info` says what a file
//! holds. Exit codes as DESIGN.md §9 says (78 a bad config).

use rt_config::cli::IpcArgs;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use recorder::read::Recording;
use recorder::record::{LiveOptions, Recorder, RecorderOptions, run, start_live};
use recorder::replay::{ReplayOptions, replay};
use recorder::time::unix_now_ns;
use rt_config::lifecycle::{self, Heartbeat, Notifier};
use shared_types::ipc::{IpcSetup, create_node};

#[derive(Parser)]
#[command(
    name = "recorder",
    version = shared_types::provenance::VERSION_LINE,
    about = "Records the cell to MCAP, serves it live to Foxglove, and replays recordings"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Record until SIGINT/SIGTERM. Prints `{"recording": PATH, "live_port": N|null}` once the
    /// first file is open and the subscriptions stand, `{"recording": PATH}` at each rotation,
    /// and what it wrote at the end.
    Record {
        #[arg(long, default_value = "config/tidyarm.toml")]
        config: PathBuf,
        /// Folder of the files (default `[recorder] dir`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// The live view's address (default `[recorder] live_bind`; "" = no live view).
        #[arg(long)]
        live_bind: Option<String>,
        /// The live view's port (default `[recorder] live_port`; 0 = any free one).
        #[arg(long)]
        live_port: Option<u16>,
        #[command(flatten)]
        ipc: IpcArgs,
    },
    /// Publish a recording's frames (and robot states) on camera/frame and robot/state of a
    /// private prefix (default `replay<pid>_`, printed as `{"prefix": P}`), paced by their log
    /// times.
    Replay {
        file: PathBuf,
        /// Playback speed (1 = as recorded, 0 = as fast as possible).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Frames only (no robot/state).
        #[arg(long)]
        no_states: bool,
        #[command(flatten)]
        ipc: IpcArgs,
    },
    /// What a recording holds (JSON): channels with schemas and counts, frames, plans, duration.
    Info { file: PathBuf },
}

fn main() -> ExitCode {
    let cli: Cli = rt_config::cli::parse();
    lifecycle::run_main("recorder", || match cli.cmd {
        Command::Record {
            config,
            out,
            live_bind,
            live_port,
            ipc,
        } => record(config, out, live_bind, live_port, ipc),
        Command::Replay {
            file,
            speed,
            no_states,
            ipc,
        } => {
            if !(speed.is_finite() && speed >= 0.0) {
                anyhow::bail!("--speed {speed}: a playback speed is ≥ 0 (0 = as fast as possible)");
            }
            let rec = Recording::open(&file)?;
            if let Some(t) = &rec.torn {
                tracing::warn!(
                    "{} ends early ({t}); replaying what it holds",
                    file.display()
                );
            }
            let prefix = ipc
                .prefix
                .unwrap_or_else(|| format!("replay{}_", std::process::id()));
            let ice = IpcSetup::from_cli(Some(&prefix), ipc.ipc_config).config()?;
            let node = create_node(&ice, "recorder-replay")?;
            println!("{}", serde_json::json!({"prefix": prefix}));
            let stop = lifecycle::install_stop_signals();
            let st = replay(
                &node,
                &rec,
                &ReplayOptions {
                    speed,
                    states: !no_states,
                },
                stop,
            )?;
            println!("{}", serde_json::to_string(&st)?);
            Ok(())
        }
        Command::Info { file } => {
            let rec = Recording::open(&file)?;
            println!("{}", serde_json::to_string_pretty(&rec.summary_json())?);
            Ok(())
        }
    })
}

fn record(
    config: PathBuf,
    out: Option<PathBuf>,
    live_bind: Option<String>,
    live_port: Option<u16>,
    ipc: IpcArgs,
) -> Result<()> {
    let cfg = rt_config::Config::load(&config)?;
    let mut opts = RecorderOptions::from_config(&cfg.recorder);
    if let Some(o) = out {
        opts.dir = o;
    }
    let live = LiveOptions {
        bind: live_bind.unwrap_or_else(|| cfg.recorder.live_bind.clone()),
        port: live_port.unwrap_or(cfg.recorder.live_port),
    };
    let ice = ipc.setup().config()?;
    let node = create_node(&ice, "recorder")?;
    let stop = lifecycle::install_stop_signals();
    let notify = Notifier::from_env();
    let mut rec = Recorder::new(&cfg, opts, unix_now_ns())?;
    let server = if live.bind.is_empty() {
        None
    } else {
        Some(start_live(&rec, &live)?)
    };
    let live_port = server.as_ref().map(|s| s.port());
    if let Some(p) = live_port {
        tracing::info!(
            "live view: ws://{}:{p} (Foxglove: open connection → Foxglove WebSocket)",
            live.bind
        );
    }
    let beat = Heartbeat::new();
    let _watchdog = notify
        .spawn_watchdog(beat.advanced())
        .context("unable to start the watchdog thread")?;
    let mut first = true;
    run(
        &node,
        &mut rec,
        stop,
        |path| {
            if first {
                println!(
                    "{}",
                    serde_json::json!({"recording": path, "live_port": live_port})
                );
                notify.ready();
                first = false;
            } else {
                println!("{}", serde_json::json!({"recording": path}));
            }
            notify.status(&format!("recording to {}", path.display()));
        },
        || beat.beat(),
    )?;
    notify.stopping();
    if let Some(s) = server {
        s.stop();
    }
    let stats = rec.finish()?;
    println!("{}", serde_json::to_string(&stats)?);
    Ok(())
}
