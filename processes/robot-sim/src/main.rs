//! `robot-sim`: the simulated hardware of a tidyarm cell. Thin CLI; the logic is in the library.
//! One subcommand per tool, one dispatch line each.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "robot-sim",
    version = shared_types::provenance::VERSION_LINE,
    about = "Simulated KUKA LWR4/KRC2lr cell for tidyarm"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the simulated KRC (FRI 1.x peer over UDP) and the cell around it.
    Run(robot_sim::krc::RunArgs),
    /// Render one wrist-camera frame of a scenario (PNG) and its truth.json.
    Render(robot_sim::render::cli::RenderArgs),
    /// Benchmark the renderer: milliseconds per frame (JSON).
    RenderBench(robot_sim::render::cli::BenchArgs),
    /// Judge one grasp on a scenario object (outcome, robust p_success, margins; JSON).
    Judge(robot_sim::judge::cli::JudgeArgs),
    /// The best feasible grasp of a scenario object (grasp-judge.md §5.1 step 8; JSON).
    Oracle(robot_sim::judge::cli::OracleArgs),
    /// Write procedurally generated scenes (scene-0000.toml …; scene i depends only on seed, i).
    GenScenarios(robot_sim::scene::generate::GenArgs),
}

fn main() -> ExitCode {
    let cli: Cli = rt_config::cli::parse();
    if let Command::Run(a) = &cli.cmd
        && let Some(f) = &a.ipc_config
    {
        // SAFETY: no other thread exists yet. Every iceoryx2 set-up of the simulator's workers
        // resolves its config file through this variable.
        unsafe { std::env::set_var(shared_types::ipc::CONFIG_ENV, f) };
    }
    rt_config::lifecycle::run_main("robot-sim", || dispatch(cli))
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.cmd {
        Command::Run(a) => robot_sim::krc::run(a),
        Command::Render(a) => robot_sim::render::cli::run_render(a),
        Command::RenderBench(a) => robot_sim::render::cli::run_bench(a),
        Command::Judge(a) => robot_sim::judge::cli::run_judge(a),
        Command::Oracle(a) => robot_sim::judge::cli::run_oracle(a),
        Command::GenScenarios(a) => robot_sim::scene::generate::run_cli(&a),
    }
}
