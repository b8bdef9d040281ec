//! `supervisor`: the tidyarm application process and its tools (subcommands).

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "supervisor",
    about = "tidyarm supervisor: state machine, motion planning and tools"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Plan and execute the thesis's motion sequence and write report.json, report.md and plots.
    MotionBench {
        /// Config file.
        #[arg(long, default_value = "config/tidyarm.toml")]
        config: PathBuf,
        /// Objects to pick, place and unpack (1 or up to 8).
        #[arg(long, default_value_t = 1)]
        objects: usize,
        /// TCP acceleration limit, m/s² (default: limits.tcp_accel_max_mps2).
        #[arg(long)]
        tcp_accel: Option<f64>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Do not start robot-sim and fri-servo: sample the planned trajectories instead.
        #[arg(long)]
        dry_run: bool,
        /// iceoryx2 prefix of the live run (default: unique per process).
        #[arg(long)]
        prefix: Option<String>,
        /// Run only the first N moves (short variant).
        #[arg(long)]
        max_moves: Option<usize>,
    },
    /// The trajectory showcase of `scripts/demo`: start → above the tray → start on robot-sim
    /// through fri-servo; writes report.json, report.md and plots to --out.
    Demo {
        /// Config file.
        #[arg(long, default_value = "config/tidyarm.toml")]
        config: PathBuf,
        /// Output directory.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
        /// iceoryx2 prefix (default: unique per process).
        #[arg(long)]
        prefix: Option<String>,
    },
    /// The application on the simulated cell: pick every object of a scenario from the table,
    /// pack it on the tray, then unpack the tray to the person at the handover; writes
    /// report.json, report.md, the tray ledger and pictures to --out.
    Run {
        /// Config file.
        #[arg(long, default_value = "config/tidyarm.toml")]
        config: PathBuf,
        /// robot-sim scenario (objects on the table).
        #[arg(long, default_value = "scenarios/thesis/prototype-run.toml")]
        scenario: PathBuf,
        /// Output directory.
        #[arg(long, default_value = "out/run")]
        out: PathBuf,
        /// iceoryx2 prefix (default: unique per process).
        #[arg(long)]
        prefix: Option<String>,
        /// Grasp method: thesis | improved.
        #[arg(long, default_value = "improved")]
        method: String,
        /// Stop picking once this many objects are on the tray.
        #[arg(long, default_value_t = 16)]
        max_objects: usize,
        /// Tray ledger journal (default: OUT/ledger.jsonl, started empty like the simulated tray).
        #[arg(long)]
        ledger: Option<PathBuf>,
        /// Plan from the start frame only (no second frame a stereo baseline away, so no
        /// object heights: the guarded descents start higher).
        #[arg(long)]
        single_frame: bool,
    },
    /// Closed-form vs damped-least-squares IK on random reachable poses; prints JSON.
    IkBench {
        /// Config file (tool transform, limits).
        #[arg(long, default_value = "config/tidyarm.toml")]
        config: PathBuf,
        /// Number of random poses.
        #[arg(long, default_value_t = 2000)]
        poses: usize,
        /// RNG seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

fn main() -> std::process::ExitCode {
    rt_config::lifecycle::run_main("supervisor", run)
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::MotionBench {
            config,
            objects,
            tcp_accel,
            out,
            dry_run,
            prefix,
            max_moves,
        } => {
            let opts = supervisor::motion::bench::BenchOptions {
                config,
                objects,
                tcp_accel_mps2: tcp_accel,
                out,
                dry_run,
                prefix,
                max_moves,
            };
            let report = supervisor::motion::bench::run_cli(&opts)?;
            println!("{}", serde_json::to_string(&report)?);
        }
        Cmd::Demo {
            config,
            out,
            prefix,
        } => {
            let report = supervisor::demo::run(&supervisor::demo::DemoOptions {
                config,
                out,
                prefix,
            })?;
            println!("{}", serde_json::to_string(&report)?);
        }
        Cmd::Run { .. } => {
            anyhow::bail!("supervisor run is being moved onto the state machine");
        }
        Cmd::IkBench {
            config,
            poses,
            seed,
        } => {
            let r = supervisor::motion::ikbench::run(&config, poses, seed)?;
            println!("{}", serde_json::to_string(&r)?);
        }
    }
    Ok(())
}
