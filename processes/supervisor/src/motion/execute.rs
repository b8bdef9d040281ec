//! Executing planned moves: the [`Executor`] interface (the live cell, or a dry run that samples
//! the plan) and what an execution reports.

use anyhow::Result;
use serde::Serialize;
use shared_types::kinematics::JointVector;

use super::plan::PlannedMove;
use super::sequence::SequenceMove;

/// One executed sample (robot time from the start of the run).
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    /// Robot time, s.
    pub t_s: f64,
    /// Measured (or planned) joints.
    pub q: JointVector,
    /// Joint velocity.
    pub qd: JointVector,
    /// TCP position.
    pub tcp: [f64; 3],
    /// TCP speed, m/s.
    pub tcp_speed_mps: f64,
}

/// A guard stop.
#[derive(Debug, Clone, Serialize)]
pub struct GuardStop {
    /// Move name.
    #[serde(rename = "move")]
    pub move_name: String,
    /// Force at the trigger, N.
    pub force_n: f64,
    /// Distance travelled past the contact until standstill, m.
    pub overshoot_m: f64,
}

/// Result of executing one move.
#[derive(Debug, Clone)]
pub struct Executed {
    /// Samples (absolute robot time).
    pub samples: Vec<Sample>,
    /// Joints at the end (at rest).
    pub end_q: JointVector,
    /// Robot time the move took, s.
    pub duration_s: f64,
    /// Guard stop, if the move ended on one.
    pub guard: Option<GuardStop>,
    /// Commands the servo rejected.
    pub rejections: u64,
    /// Cycles the servo slowed the trajectory for TCP speed.
    pub speed_override_cycles: u64,
}

/// Executes planned moves.
pub trait Executor {
    /// Runs `mv` (planned from the current joints) starting at robot time `t0_s`; `seq` is the
    /// move's description.
    fn execute(&mut self, mv: &PlannedMove, seq: &SequenceMove, t0_s: f64) -> Result<Executed>;
    /// Human-readable mode for the report.
    fn mode(&self) -> &'static str;
}
