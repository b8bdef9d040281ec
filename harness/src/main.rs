//! `tidyarm-sim`: the simulated cell's launcher and the simulator-only tools.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "tidyarm-sim",
    version = shared_types::provenance::VERSION_LINE,
    about = "tidyarm simulation harness: the simulated cell and simulator-only tools"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a simulated cell (robot-sim + fri-servo, camera-grabber, planner with their units'
    /// arguments) until SIGINT/SIGTERM; prints {"prefix", "config", "pg70"} when ready.
    Cell(tidyarm_harness::cell::cli::CellArgs),
    /// The process-level fault matrix: faults × targets × phases on one-object runs; writes
    /// fault-matrix.json and fault-matrix.md.
    FaultMatrix(tidyarm_harness::faults::MatrixArgs),
    /// The application on a simulated cell: the cell's processes with their units' arguments,
    /// then `supervisor run` attached to them; report.json/md and pictures in --out.
    Run(tidyarm_harness::run::RunArgs),
    /// Evaluate a method on scenarios with the simulator's renderer, judge and oracle.
    EvalGrasp(tidyarm_harness::eval::EvalArgs),
    /// `supervisor calibrate camera` on a simulated cell with the chessboard on its table, then
    /// the answer against the simulator's truth; calibration.toml/.md and
    /// calibration-check.json in --out.
    Calibrate(tidyarm_harness::calibrate_cell::CalibrateArgs),
    /// Camera and hand-eye calibration against perturbed simulator truths: the supervisor's
    /// pose planner, detector and solver on rendered views; eval-calibration.json/md in --out.
    EvalCalibration(tidyarm_harness::calibration::EvalCalibrationArgs),
    /// Re-plan every grasp request of a recording (recorder, `run --record`) from its recorded
    /// frames with the planner's answering code and the recorded configuration; prints the
    /// differences from the recorded answers (JSON). --expect-identical: differences fail.
    EvalRecorded(tidyarm_harness::recorded::EvalRecordedArgs),
    /// Single-threaded planning benchmark (1 and 6 objects, both methods, serve round trip, Python).
    BenchGrasp(tidyarm_harness::bench::BenchArgs),
    /// Plan and execute the thesis's motion sequence (on a simulated cell through fri-servo, or
    /// --dry-run) and write report.json, report.md and plots; prints the report JSON.
    MotionBench(tidyarm_harness::motion::bench::BenchOptions),
    /// The trajectory showcase of `scripts/demo`: start → above the tray → start on a simulated
    /// cell through fri-servo; writes report.json, report.md and plots to --out.
    Showcase(tidyarm_harness::motion::showcase::DemoOptions),
}

fn main() -> std::process::ExitCode {
    // The final error once, in words and with its exit code (no backtrace for an operator's
    // mistake, even with RUST_BACKTRACE set).
    rt_config::lifecycle::run_main("tidyarm-sim", run)
}

fn run() -> anyhow::Result<()> {
    let cli: Cli = rt_config::cli::parse();
    match cli.cmd {
        Cmd::Cell(a) => tidyarm_harness::cell::cli::run(&a),
        Cmd::Calibrate(a) => {
            let r = tidyarm_harness::calibrate_cell::run(&a)?;
            println!("{}", serde_json::to_string(&r)?);
            Ok(())
        }
        Cmd::EvalCalibration(a) => {
            let r = tidyarm_harness::calibration::run(&a)?;
            println!("{}", serde_json::to_string(&r)?);
            if let Some(bad) = r.iter().find(|r| r.refused.is_some()) {
                anyhow::bail!(
                    "the calibration of perturbation seed {} was refused: {}",
                    bad.perturb_seed,
                    bad.refused.as_deref().unwrap_or_default()
                );
            }
            Ok(())
        }
        Cmd::FaultMatrix(a) => {
            let r = tidyarm_harness::faults::run_matrix(&a)?;
            println!(
                "{}",
                serde_json::json!({"cells": r.cells.len(), "survived": r.survived, "unsafe_motions": r.unsafe_motions, "objects_lost": r.objects_lost})
            );
            if r.survived < r.cells.len() {
                anyhow::bail!(
                    "{} of {} fault-matrix cells did not survive",
                    r.cells.len() - r.survived,
                    r.cells.len()
                );
            }
            Ok(())
        }
        Cmd::Run(a) => {
            let r = tidyarm_harness::run::run(&a)?;
            println!("{r}");
            Ok(())
        }
        Cmd::EvalGrasp(a) => tidyarm_harness::eval::run_cli(&a),
        Cmd::EvalRecorded(a) => {
            let r = tidyarm_harness::recorded::run_cli(&a)?;
            println!("{}", serde_json::to_string(&r)?);
            if a.expect_identical && r.identical != r.requests {
                anyhow::bail!(
                    "{} of {} recorded grasp requests did not re-plan identically ({} differ, {} skipped)",
                    r.requests - r.identical,
                    r.requests,
                    r.differing,
                    r.skipped
                );
            }
            Ok(())
        }
        Cmd::BenchGrasp(a) => tidyarm_harness::bench::run(&a),
        Cmd::MotionBench(a) => {
            let r = tidyarm_harness::motion::bench::run_cli(&a)?;
            println!("{}", serde_json::to_string(&r)?);
            Ok(())
        }
        Cmd::Showcase(a) => {
            let r = tidyarm_harness::motion::showcase::run(&a)?;
            println!("{}", serde_json::to_string(&r)?);
            Ok(())
        }
    }
}
