//! `planner`: grasp and placement planning — one-shot tools and the `planner/grasp` +
//! `planner/place` server. (The evaluation and the grasp benchmark are `tidyarm-sim eval-grasp`
//! and `tidyarm-sim bench-grasp`.)

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "planner",
    version = shared_types::provenance::VERSION_LINE,
    about = "tidyarm grasp and placement planner"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Plan a grasp from one frame (or two for heights); writes grasp.json and overlay.png.
    Grasp(planner::grasp::cli::GraspArgs),
    /// The planner process: planner/grasp (and planner/place) servers over iceoryx2.
    Serve(planner::serve::ServeArgs),
    /// Place a stream of boxes on the tray (online, skip semantics); JSON with --json.
    Place(planner::place::cli::PlaceArgs),
    /// Plan a whole set of boxes on the tray (which, in which order, turns and slots); JSON
    /// with --json.
    PlaceSet(planner::place::cli::PlaceSetArgs),
    /// The placement benchmark on Bischoff–Ratcliff classes; writes report.json/md and SVGs.
    PlaceBench(planner::place::cli::BenchArgs),
    /// Print a generated Bischoff–Ratcliff instance as [[d0, d1, d2, count], ...].
    BrInstance(planner::place::cli::BrInstanceArgs),
}

fn main() -> std::process::ExitCode {
    rt_config::lifecycle::run_main("planner", run)
}

fn run() -> anyhow::Result<()> {
    let cli: Cli = rt_config::cli::parse();
    match cli.cmd {
        Cmd::Grasp(a) => planner::grasp::cli::run(&a),
        Cmd::Serve(a) => planner::serve::run(&a),
        Cmd::Place(a) => planner::place::cli::run_place(&a),
        Cmd::PlaceSet(a) => planner::place::cli::run_place_set(&a),
        Cmd::PlaceBench(a) => planner::place::cli::run_bench(&a),
        Cmd::BrInstance(a) => planner::place::cli::run_br_instance(&a),
    }
}
