//! `supervisor ik-bench`: the closed-form solver against damped least squares on random
//! reachable poses (success rate, accuracy, time per solve), as JSON.

use anyhow::{Context, Result};
use nalgebra::Isometry3;
use rand::{RngExt, SeedableRng};
use rt_config::Config;
use serde::Serialize;
use shared_types::kinematics::{JOINTS, JointVector, Lbr4, Q_MAX_RAD, Q_MIN_RAD};
use std::path::Path;
use std::time::Instant;

use super::dls::{DlsSettings, solve};
use super::ik::{ArmIk, IkMargins};

/// Statistics of one solver.
#[derive(Debug, Clone, Serialize)]
pub struct SolverStats {
    /// Poses solved (converged to the tolerance).
    pub successes: usize,
    /// Success rate.
    pub success_rate: f64,
    /// Largest position error among successes, m.
    pub max_position_error_m: f64,
    /// Largest rotation error among successes, rad.
    pub max_rotation_error_rad: f64,
    /// Mean time per solve, µs.
    pub mean_us: f64,
    /// Largest time per solve, µs.
    pub max_us: f64,
}

/// The ik-bench result.
#[derive(Debug, Clone, Serialize)]
pub struct IkBench {
    /// Number of poses.
    pub poses: usize,
    /// Closed form at the known arm angle (`ArmIk::solve`).
    pub closed_form: SolverStats,
    /// Closed form choosing the max-margin arm angle (`feasible_intervals` + `best`).
    pub closed_form_best_psi: SolverStats,
    /// DLS from the cell's start configuration.
    pub dls_from_start: SolverStats,
    /// DLS from a seed 0.1 rad (per joint) away from the true joints.
    pub dls_near_seed: SolverStats,
    /// Where DLS (near seed) converged: largest joint difference from the closed form at the
    /// DLS solution's own arm angle and configuration, rad.
    pub dls_vs_closed_form_max_joint_diff_rad: f64,
    /// DLS (from start) solutions that ended in another global configuration than the pose's.
    pub dls_from_start_config_changes: usize,
}

struct Acc {
    ok: usize,
    pe: f64,
    re: f64,
    t: Vec<f64>,
}

impl Acc {
    fn new() -> Self {
        Self {
            ok: 0,
            pe: 0.0,
            re: 0.0,
            t: Vec::new(),
        }
    }
    fn add(&mut self, ok: bool, pe: f64, re: f64, us: f64) {
        self.t.push(us);
        if ok {
            self.ok += 1;
            self.pe = self.pe.max(pe);
            self.re = self.re.max(re);
        }
    }
    fn stats(&self, n: usize) -> SolverStats {
        SolverStats {
            successes: self.ok,
            success_rate: self.ok as f64 / n.max(1) as f64,
            max_position_error_m: self.pe,
            max_rotation_error_rad: self.re,
            mean_us: self.t.iter().sum::<f64>() / self.t.len().max(1) as f64,
            max_us: self.t.iter().copied().fold(0.0, f64::max),
        }
    }
}

fn err(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        (a.rotation.inverse() * b.rotation).angle(),
    )
}

/// Runs the comparison.
pub fn run(config: &Path, poses: usize, seed: u64) -> Result<IkBench> {
    let cfg = Config::load(config).with_context(|| format!("loading {}", config.display()))?;
    let arm = Lbr4::new(cfg.cell.t_flange_tool.isometry());
    let margins = IkMargins {
        joint_limit_rad: cfg.limits.joint_margin_rad,
        singular_rad: 0.01,
        shoulder_axis_m: 1e-3,
    };
    let ik = ArmIk::with_margins(arm, margins);
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(seed);
    let dls = DlsSettings::default();
    let (mut cf, mut cfb, mut d0, mut d1) = (Acc::new(), Acc::new(), Acc::new(), Acc::new());
    let mut max_diff = 0.0_f64;
    let mut gc_changes = 0;
    let tol = 1e-9;
    let mut n = 0;
    while n < poses {
        let mut q: JointVector = [0.0; JOINTS];
        for j in 0..JOINTS {
            q[j] = rng.random_range(Q_MIN_RAD[j] + 0.05..Q_MAX_RAD[j] - 0.05);
        }
        if q[1].abs() < 0.02 || q[3].abs() < 0.02 || q[5].abs() < 0.02 {
            continue;
        }
        let Ok((psi, gc)) = ik.arm_angle(&q) else {
            continue;
        };
        n += 1;
        let target = arm.fk_tool(&q);
        let t = Instant::now();
        let r = ik.solve(&target, gc, psi);
        let us = t.elapsed().as_secs_f64() * 1e6;
        match r {
            Ok(s) => {
                let (pe, re) = err(&arm.fk_tool(&s), &target);
                cf.add(pe < tol && re < tol, pe, re, us);
            }
            Err(_) => cf.add(false, 0.0, 0.0, us),
        }
        let t = Instant::now();
        let r = ik.solve_best(&target, gc);
        let us = t.elapsed().as_secs_f64() * 1e6;
        match r {
            Ok((s, _)) => {
                let (pe, re) = err(&arm.fk_tool(&s), &target);
                cfb.add(pe < tol && re < tol, pe, re, us);
            }
            Err(_) => cfb.add(false, 0.0, 0.0, us),
        }
        let t = Instant::now();
        let r = solve(&arm, &target, &cfg.cell.start_q_rad, &dls);
        let us = t.elapsed().as_secs_f64() * 1e6;
        d0.add(r.converged, r.position_error_m, r.rotation_error_rad, us);
        if r.converged && super::ik::GlobalConfig::of(&r.q) != gc {
            gc_changes += 1;
        }
        let mut seed_q = q;
        for j in 0..JOINTS {
            seed_q[j] = (q[j] + if rng.random_bool(0.5) { 0.1 } else { -0.1 })
                .clamp(Q_MIN_RAD[j], Q_MAX_RAD[j]);
        }
        let t = Instant::now();
        let r = solve(&arm, &target, &seed_q, &dls);
        let us = t.elapsed().as_secs_f64() * 1e6;
        d1.add(r.converged, r.position_error_m, r.rotation_error_rad, us);
        let loose = ArmIk::with_margins(
            arm,
            IkMargins {
                joint_limit_rad: 0.0,
                singular_rad: 1e-6,
                shoulder_axis_m: 1e-6,
            },
        );
        if r.converged
            && let Ok((p, g)) = ik.arm_angle(&r.q)
            && let Ok(c) = loose.solve(&target, g, p)
        {
            for j in 0..JOINTS {
                max_diff = max_diff.max((c[j] - r.q[j]).abs());
            }
        }
    }
    Ok(IkBench {
        poses,
        closed_form: cf.stats(poses),
        closed_form_best_psi: cfb.stats(poses),
        dls_from_start: d0.stats(poses),
        dls_near_seed: d1.stats(poses),
        dls_vs_closed_form_max_joint_diff_rad: max_diff,
        dls_from_start_config_changes: gc_changes,
    })
}
