//! `camera-grabber`: thin CLI over the library. `run` takes its source from `[camera] source`
//! of the config (`--source` overrides it); exit codes as DESIGN.md §9 says (78 a bad config,
//! 69 the camera device absent).

use rt_config::cli::IpcArgs;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, Result};
use camera_grabber::bench::{BenchOptions, chart, run_all};
use camera_grabber::grab::{GrabberOptions, run_grabber};
use camera_grabber::source::{Backoff, SourceSpec, V4l2Fourcc};
use clap::{Parser, Subcommand, ValueEnum};
use rt_config::lifecycle::{self, Notifier};
use shared_types::frame::PixelFormat;
use shared_types::ipc::{IpcSetup, cleanup_stale_nodes, create_node};

#[derive(Parser)]
#[command(
    name = "camera-grabber",
    version = shared_types::provenance::VERSION_LINE,
    about = "Camera frames (V4L2, files, simulator) → camera/frame"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum FormatArg {
    Gray,
    Bgr,
}

#[derive(Clone, Copy, ValueEnum)]
enum FourccArg {
    Mjpg,
    Yuyv,
}

#[derive(Subcommand)]
enum Command {
    /// Grab frames and publish them on camera/frame until SIGINT/SIGTERM (JSON summary on stdout).
    Run {
        #[arg(long, default_value = "config/tidyarm.toml")]
        config: PathBuf,
        /// v4l2:/dev/videoN | files:GLOB | sim (default: `[camera] source` of the config).
        #[arg(long, value_parser = SourceSpec::parse)]
        source: Option<SourceSpec>,
        /// files: start again after the last file.
        #[arg(long = "loop")]
        looping: bool,
        /// files: frames per second; v4l2: requested fps.
        #[arg(long, default_value_t = 30.0)]
        rate_hz: f64,
        /// Published pixel format (sim forwards the simulator's format).
        #[arg(long, value_enum, default_value = "gray")]
        format: FormatArg,
        /// v4l2: requested pixel format.
        #[arg(long, value_enum, default_value = "mjpg")]
        fourcc: FourccArg,
        /// Stop after this many frames.
        #[arg(long)]
        max_frames: Option<u64>,
        /// First reconnect delay, ms (doubles up to 2 s).
        #[arg(long, default_value_t = 100)]
        backoff_ms: u64,
        #[command(flatten)]
        ipc: IpcArgs,
    },
    /// Frame transport benchmark: iceoryx2 vs memcpy vs UDP/Unix sockets (JSON on stdout).
    Bench {
        #[arg(long, default_value_t = 150)]
        frames: usize,
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// Write an SVG chart here.
        #[arg(long)]
        svg: Option<PathBuf>,
        #[command(flatten)]
        ipc: IpcArgs,
    },
}

fn main() -> ExitCode {
    let cli: Cli = rt_config::cli::parse();
    lifecycle::run_main("camera-grabber", || run(cli))
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Command::Run {
            config,
            source,
            looping,
            rate_hz,
            format,
            fourcc,
            max_frames,
            backoff_ms,
            ipc,
        } => (|| -> Result<()> {
            let cfg = rt_config::Config::load(&config)?;
            let source = match source {
                Some(s) => s,
                None => cfg.camera.source()?,
            };
            let opts = GrabberOptions {
                source,
                looping,
                rate_hz,
                format: match format {
                    FormatArg::Gray => PixelFormat::Gray8,
                    FormatArg::Bgr => PixelFormat::Bgr8,
                },
                width: cfg.camera.width,
                height: cfg.camera.height,
                fourcc: match fourcc {
                    FourccArg::Mjpg => V4l2Fourcc::Mjpg,
                    FourccArg::Yuyv => V4l2Fourcc::Yuyv,
                },
                max_frames,
                backoff: Backoff::new(Duration::from_millis(backoff_ms), Duration::from_secs(2)),
                ..GrabberOptions::default()
            };
            let ipc_cfg = ipc.setup().config()?;
            let _ = cleanup_stale_nodes(&ipc_cfg);
            let node = create_node(&ipc_cfg, "camera-grabber")?;
            camera_grabber::install_signal_handlers();
            let st = run_grabber(
                &node,
                &cfg,
                &opts,
                &camera_grabber::STOP,
                &Notifier::from_env(),
            )?;
            println!("{}", serde_json::to_string(&st)?);
            Ok(())
        })(),
        Command::Bench {
            frames,
            fps,
            svg,
            ipc,
        } => (|| -> Result<()> {
            let prefix = ipc
                .prefix
                .unwrap_or_else(|| format!("bench_{}_", std::process::id()));
            let ipc_cfg = IpcSetup::from_cli(Some(&prefix), ipc.ipc_config).config()?;
            let o = BenchOptions {
                frames,
                fps,
                ..BenchOptions::default()
            };
            let r = run_all(&o, &ipc_cfg)?;
            if let Some(p) = &svg {
                plotkit::save(p, &chart(&o, &r))
                    .with_context(|| format!("unable to write {}", p.display()))?;
            }
            let v = serde_json::json!({
                "frame_bytes": o.width as usize * o.height as usize * 3,
                "width": o.width, "height": o.height, "fps": o.fps, "frames": o.frames,
                "transports": r,
            });
            println!("{}", serde_json::to_string_pretty(&v)?);
            Ok(())
        })(),
    }
}
