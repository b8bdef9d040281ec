//! `tidyarm-sim showcase`: the trajectory showcase that `scripts/demo` runs after the
//! application. A simulated cell starts (lockstep clock, an empty table, [`CellExecutor`]); the
//! arm moves from the start configuration to above the tray and back along blended,
//! time-optimal paths planned by the supervisor's planner; the run is recorded from
//! `robot/state` and written as a report folder: `report.json`, `report.md`, and SVG plots of
//! the TCP speed profile, the tracking error, the joints, the path seen from above, and the
//! servo's cycle-time histogram (from the servo's and robot-sim's statistics files, read once
//! the cell has stopped).
//!
//! Tracking error is measured against the planned trajectory: each measured sample is compared
//! with the plan at the same time after the move's start, with the start aligned by the integer
//! number of servo cycles (up to 0.5 s) that minimises the RMS joint error (the servo picks a
//! trajectory up one or two cycles after it is sent; that lag is reported on its own).

use anyhow::{Context, Result, bail};
use clap::Args;
use nalgebra::{Isometry3, Vector3};
use plotkit::{Drawing, Histogram, LinePlot, Series};
use rt_config::Config;
use serde::Serialize;
use serde_json::Value;
use shared_types::kinematics::{JOINTS, JointVector};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use supervisor::motion::execute::{Executed, Executor, Sample};
use supervisor::motion::path::Waypoint;
use supervisor::motion::plan::{MoveRequest, PlannedMove, Planner};
use supervisor::motion::sequence::{SequenceMove, down_pose, jaw_yaw};
use supervisor::motion::setup;

use super::live::CellExecutor;

/// The longest delay between sending a move and the arm following it that the tracking
/// alignment considers.
const MAX_PICKUP_LAG_S: f64 = 0.5;

/// Arguments of `tidyarm-sim showcase` (the options of one showcase run).
#[derive(Debug, Clone, Args)]
pub struct DemoOptions {
    /// Config file.
    #[arg(long, default_value = "config/tidyarm.toml")]
    pub config: PathBuf,
    /// Report folder (also the simulated cell's folder: its logs and statistics).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// iceoryx2 prefix of the simulated cell (default: a fresh one).
    #[arg(long)]
    pub prefix: Option<String>,
}

/// One executed move of the showcase.
#[derive(Debug, Clone, Serialize)]
pub struct MoveReport {
    /// Move name.
    pub name: String,
    /// Planned duration, s.
    pub planned_s: f64,
    /// Executed duration (robot time), s.
    pub duration_s: f64,
    /// TCP path length, m.
    pub path_m: f64,
    /// Largest measured TCP speed, m/s.
    pub max_tcp_speed_mps: f64,
    /// Servo cycles between sending the move and the arm following it.
    pub pickup_lag_cycles: usize,
    /// Largest joint tracking error, rad.
    pub max_joint_error_rad: f64,
    /// RMS joint tracking error (all joints), rad.
    pub rms_joint_error_rad: f64,
    /// Largest TCP position tracking error, mm.
    pub max_tcp_error_mm: f64,
    /// RMS TCP position tracking error, mm.
    pub rms_tcp_error_mm: f64,
}

/// The showcase report (`report.json`).
#[derive(Debug, Clone, Serialize)]
pub struct DemoReport {
    /// What ran.
    pub mode: String,
    /// FRI period, s.
    pub period_s: f64,
    /// Total robot time of the motions, s.
    pub total_s: f64,
    /// The moves.
    pub moves: Vec<MoveReport>,
    /// Largest measured TCP speed, m/s.
    pub max_tcp_speed_mps: f64,
    /// The configured TCP speed limit, m/s.
    pub tcp_speed_limit_mps: f64,
    /// Largest joint tracking error of the whole run, rad.
    pub max_joint_error_rad: f64,
    /// Largest TCP tracking error of the whole run, mm.
    pub max_tcp_error_mm: f64,
    /// Distance of the final joints from the start configuration, rad (max over joints).
    pub end_error_rad: f64,
    /// Commands the servo rejected.
    pub servo_rejections: u64,
    /// Cycles in which the servo slowed a trajectory to keep the TCP speed limit.
    pub speed_override_cycles: u64,
    /// The servo's cycle statistics (`fri-servo --stats-out`).
    pub servo_cycles: Value,
    /// The simulated controller's view (`robot-sim run --stats-out`).
    pub controller: Value,
}

/// The two moves of the showcase, planned from the start configuration.
pub fn showcase_moves(cfg: &Config) -> Result<Vec<SequenceMove>> {
    let arm = cfg.arm();
    let start = arm.fk_tool(&cfg.cell.start_q_rad);
    let tray = &cfg.cell.tray;
    let centre = tray.t_base_tray.isometry()
        * nalgebra::Point3::new(
            tray.size_m[0] / 2.0,
            tray.size_m[1] / 2.0,
            tray.travel_height_m,
        );
    let yaw = jaw_yaw(&start);
    let above_tray = down_pose(&Isometry3::identity(), centre.coords, yaw);
    let s = start.translation.vector;
    // The transfer passes a via point at the higher of the two heights, blended.
    let via_height = s.z.max(centre.z);
    let via = down_pose(
        &Isometry3::identity(),
        Vector3::new((s.x + centre.x) / 2.0, (s.y + centre.y) / 2.0, via_height),
        yaw,
    );
    let blend = cfg.motion.blend_m;
    let request = |name: &str, wps: Vec<Waypoint>, labels: [&str; 2]| MoveRequest {
        name: name.into(),
        waypoints: wps,
        labels: labels.iter().map(|l| l.to_string()).collect(),
        guarded_from: None,
        slow_speed_mps: cfg.motion.guarded_speed_mps,
        guard: None,
        held: None,
        end_psi: None,
        lift_off_m: 0.0,
        finger_half_span_m: None,
    };
    let out = request(
        "start → above tray",
        vec![
            Waypoint {
                pose: via,
                blend_m: blend,
            },
            Waypoint {
                pose: above_tray,
                blend_m: 0.0,
            },
        ],
        ["transfer", "over the tray"],
    );
    let back = request(
        "above tray → start",
        vec![
            Waypoint {
                pose: via,
                blend_m: blend,
            },
            Waypoint {
                pose: start,
                blend_m: 0.0,
            },
        ],
        ["transfer", "to the start pose"],
    );
    Ok(vec![
        SequenceMove {
            request: out,
            contact: None,
            ends_at_start: false,
            thesis_moves: vec![],
        },
        SequenceMove {
            request: back,
            contact: None,
            ends_at_start: true,
            thesis_moves: vec![],
        },
    ])
}

/// Joint and TCP tracking of one executed move against its plan, with the pickup lag that fits
/// best (up to [`MAX_PICKUP_LAG_S`]): `(lag in cycles, [(t, joint error rad, TCP error mm)])`.
fn tracking(cfg: &Config, mv: &PlannedMove, ex: &Executed) -> (usize, Vec<(f64, f64, f64)>) {
    let arm = cfg.arm();
    let period = cfg.fri.period_s;
    // The move starts when it was sent: its end state (the last sample) minus its duration. The
    // first recorded sample can come later when the recorder was starved of CPU.
    let Some(t_start) = ex.samples.last().map(|s| s.t_s - ex.duration_s) else {
        return (0, Vec::new());
    };
    let plan_at = |lag: usize, s: &Sample, hint: &mut usize| {
        let t = (s.t_s - t_start - lag as f64 * period).clamp(0.0, mv.duration_s());
        mv.sample(t, hint)
    };
    let joint_sq_error = |lag: usize| -> f64 {
        let mut hint = 0;
        ex.samples
            .iter()
            .map(|s| {
                let plan = plan_at(lag, s, &mut hint);
                (0..JOINTS)
                    .map(|j| (s.q[j] - plan.q_rad[j]).powi(2))
                    .sum::<f64>()
            })
            .sum()
    };
    let max_lag = (MAX_PICKUP_LAG_S / period).round() as usize;
    let lag = (0..=max_lag)
        .min_by(|a, b| joint_sq_error(*a).total_cmp(&joint_sq_error(*b)))
        .unwrap_or(0);
    let mut hint = 0;
    let errors = ex
        .samples
        .iter()
        .map(|s| {
            let plan = plan_at(lag, s, &mut hint);
            let dq = (0..JOINTS)
                .map(|j| (s.q[j] - plan.q_rad[j]).abs())
                .fold(0.0, f64::max);
            let p_plan = arm.fk_tool(&plan.q_rad).translation.vector;
            (s.t_s, dq, (Vector3::from(s.tcp) - p_plan).norm() * 1e3)
        })
        .collect();
    (lag, errors)
}

fn path_length(samples: &[Sample]) -> f64 {
    samples
        .windows(2)
        .map(|w| (Vector3::from(w[1].tcp) - Vector3::from(w[0].tcp)).norm())
        .sum()
}

fn read_json(path: &Path) -> Value {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(Value::Null)
}

/// Runs the showcase and writes the report folder.
pub fn run(opts: &DemoOptions) -> Result<DemoReport> {
    let cfg = Config::load(&opts.config)
        .with_context(|| format!("unable to load {}", opts.config.display()))?;
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("unable to create {}", opts.out.display()))?;
    let planner = setup::planner(&cfg, None);
    let (start_psi, _) = planner
        .ik
        .arm_angle(&cfg.cell.start_q_rad)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let moves = showcase_moves(&cfg)?;

    tracing::info!("showcase: starting the simulated cell (lockstep clock)");
    let mut live = CellExecutor::start(
        "showcase",
        &opts.config,
        &opts.out,
        opts.prefix.clone(),
        &cfg,
    )?;
    let result = execute_all(&cfg, &planner, start_psi, &moves, &mut live);
    // The statistics files are written as the servo and robot-sim exit.
    live.shutdown();
    let (planned, executed) = result?;

    let mut reports = Vec::new();
    let mut all_samples = Vec::new();
    let mut error_series = Vec::new();
    for (mv, ex) in planned.iter().zip(&executed) {
        let (lag, errs) = tracking(&cfg, mv, ex);
        let n = errs.len().max(1) as f64;
        reports.push(MoveReport {
            name: mv.name.clone(),
            planned_s: mv.duration_s(),
            duration_s: ex.duration_s,
            path_m: path_length(&ex.samples),
            max_tcp_speed_mps: ex
                .samples
                .iter()
                .map(|s| s.tcp_speed_mps)
                .fold(0.0, f64::max),
            pickup_lag_cycles: lag,
            max_joint_error_rad: errs.iter().map(|e| e.1).fold(0.0, f64::max),
            rms_joint_error_rad: (errs.iter().map(|e| e.1 * e.1).sum::<f64>() / n).sqrt(),
            max_tcp_error_mm: errs.iter().map(|e| e.2).fold(0.0, f64::max),
            rms_tcp_error_mm: (errs.iter().map(|e| e.2 * e.2).sum::<f64>() / n).sqrt(),
        });
        all_samples.extend_from_slice(&ex.samples);
        error_series.extend(errs);
    }
    let end_q = executed
        .last()
        .map(|e| e.end_q)
        .unwrap_or(cfg.cell.start_q_rad);
    let end_error_rad = (0..JOINTS)
        .map(|j| (end_q[j] - cfg.cell.start_q_rad[j]).abs())
        .fold(0.0, f64::max);
    let report = DemoReport {
        mode: live.mode().to_string(),
        period_s: cfg.fri.period_s,
        total_s: executed.iter().map(|e| e.duration_s).sum(),
        max_tcp_speed_mps: reports
            .iter()
            .map(|m| m.max_tcp_speed_mps)
            .fold(0.0, f64::max),
        tcp_speed_limit_mps: cfg.limits.tcp_speed_max_mps,
        max_joint_error_rad: reports
            .iter()
            .map(|m| m.max_joint_error_rad)
            .fold(0.0, f64::max),
        max_tcp_error_mm: reports
            .iter()
            .map(|m| m.max_tcp_error_mm)
            .fold(0.0, f64::max),
        end_error_rad,
        servo_rejections: executed.iter().map(|e| e.rejections).sum(),
        speed_override_cycles: executed.iter().map(|e| e.speed_override_cycles).sum(),
        servo_cycles: read_json(&opts.out.join("servo-stats.json")),
        controller: read_json(&opts.out.join("sim-stats.json")),
        moves: reports,
    };
    write_report(&cfg, &opts.out, &report, &all_samples, &error_series)?;
    Ok(report)
}

type PlannedAndExecuted = (Vec<PlannedMove>, Vec<Executed>);

fn execute_all(
    cfg: &Config,
    planner: &Planner,
    start_psi: f64,
    moves: &[SequenceMove],
    exec: &mut dyn Executor,
) -> Result<PlannedAndExecuted> {
    let mut q: JointVector = cfg.cell.start_q_rad;
    let mut t0 = 0.0;
    let (mut planned, mut executed) = (Vec::new(), Vec::new());
    for (k, m) in moves.iter().enumerate() {
        let mut req = m.request.clone();
        if m.ends_at_start {
            req.end_psi = Some(start_psi);
        }
        let mv = planner
            .plan(&q, &req)
            .with_context(|| format!("planning move {}", req.name))?;
        tracing::info!(
            "showcase: move {}/{} {:<20} planned {:.2} s, {:.3} m, max TCP {:.3} m/s",
            k + 1,
            moves.len(),
            mv.name,
            mv.duration_s(),
            mv.path.length(),
            mv.max_tcp_speed_mps
        );
        let ex = exec
            .execute(&mv, m, t0)
            .with_context(|| format!("executing move {}", mv.name))?;
        tracing::info!(
            "showcase: move {}/{} done in {:.2} s of robot time",
            k + 1,
            moves.len(),
            ex.duration_s
        );
        t0 += ex.duration_s;
        q = ex.end_q;
        planned.push(mv);
        executed.push(ex);
    }
    if executed.iter().any(|e| e.samples.is_empty()) {
        bail!("a move produced no robot states");
    }
    Ok((planned, executed))
}

fn summary_line(v: &Value, key: &str) -> String {
    let s = &v[key];
    if s.is_null() {
        return "n/a".into();
    }
    let f = |k: &str| s[k].as_f64().map_or("?".into(), |x| format!("{x:.1}"));
    format!(
        "p50 {} · p99 {} · p99.9 {} · max {} µs",
        f("p50"),
        f("p99"),
        f("p999"),
        f("max")
    )
}

fn histogram_buckets(v: &Value, key: &str) -> Vec<plotkit::Bucket> {
    v[key]
        .as_array()
        .map(|a| {
            a.iter()
                .enumerate()
                .filter_map(|(i, c)| {
                    c.as_u64()
                        .filter(|c| *c > 0)
                        .map(|c| (i as f64, i as f64 + 1.0, c))
                })
                .collect()
        })
        .unwrap_or_default()
}

fn write_report(
    cfg: &Config,
    out: &Path,
    r: &DemoReport,
    samples: &[Sample],
    errors: &[(f64, f64, f64)],
) -> Result<()> {
    std::fs::write(out.join("report.json"), serde_json::to_string_pretty(r)?)?;

    let speed: Vec<_> = samples.iter().map(|s| (s.t_s, s.tcp_speed_mps)).collect();
    let svg = LinePlot::new("TCP speed profile", "robot time [s]", "TCP speed [m/s]")
        .series(Series::new("measured", speed))
        .hline(r.tcp_speed_limit_mps, "limit 0.25 m/s")
        .to_svg();
    plotkit::save(out.join("tcp_speed.svg"), &svg)?;

    let svg = LinePlot::new(
        "Tracking error (measured vs planned)",
        "robot time [s]",
        "TCP position error [mm]",
    )
    .series(Series::new(
        "TCP error",
        errors.iter().map(|e| (e.0, e.2)).collect(),
    ))
    .to_svg();
    plotkit::save(out.join("tracking_error.svg"), &svg)?;

    let mut joints = LinePlot::new("Measured joints", "robot time [s]", "angle [rad]");
    for j in 0..JOINTS {
        joints = joints.series(Series::new(
            format!("q{}", j + 1),
            samples.iter().map(|s| (s.t_s, s.q[j])).collect(),
        ));
    }
    plotkit::save(out.join("joints.svg"), &joints.to_svg())?;

    // Top view of the cell: table, tray, base column and the TCP path.
    let table = cfg.cell.table.t_base_table.isometry().translation.vector;
    let e = cfg.cell.table.extent_m;
    let tray = cfg.cell.tray.t_base_tray.isometry().translation.vector;
    let ts = cfg.cell.tray.size_m;
    let (x0, x1) = (
        (table.x + e[0]).min(tray.x).min(-0.15) - 0.05,
        (table.x + e[1]).max(tray.x + ts[0]) + 0.05,
    );
    let (y0, y1) = (
        (table.y + e[2]).min(tray.y) - 0.05,
        (table.y + e[3]).max(tray.y + ts[1]).max(0.15) + 0.05,
    );
    let mut d = Drawing::new(
        "TCP path seen from above (base frame)",
        x0,
        y0,
        x1,
        y1,
        700.0,
    );
    d.rect(
        (table.x + e[0], table.y + e[2]),
        (e[1] - e[0], e[3] - e[2]),
        "#f3ead8",
        "#a08050",
        None,
    );
    // The start pose looks down on the table origin, so the table is labelled in its corner.
    d.text(table.x + e[0] + 0.01, table.y + e[3] - 0.03, "pickup table");
    d.rect(
        (tray.x, tray.y),
        (ts[0], ts[1]),
        "#dde8f3",
        "#4070a0",
        Some("tray"),
    );
    let c = cfg.cell.base_column_radius_m;
    d.rect((-c, -c), (2.0 * c, 2.0 * c), "#ddd", "#555", Some("base"));
    let pts: Vec<_> = samples.iter().map(|s| (s.tcp[0], s.tcp[1])).collect();
    d.polyline(&pts, "#D55E00", false);
    if let Some(p) = pts.first() {
        d.dot(p.0, p.1, "#009E73").text(p.0 + 0.01, p.1, "start");
    }
    plotkit::save(out.join("path_top.svg"), &d.to_svg())?;

    let hist = Histogram::new("Servo compute time per cycle (MSR in → CMD out)", "µs").buckets(
        "fri-servo",
        histogram_buckets(&r.servo_cycles, "compute_hist_1us"),
    );
    plotkit::save(out.join("servo_compute_hist.svg"), &hist.to_svg())?;

    let mut md = String::new();
    let _ = writeln!(md, "# tidyarm demo: trajectory showcase\n");
    let _ = writeln!(
        md,
        "Mode: {}. FRI period {:.1} ms.\n",
        r.mode,
        r.period_s * 1e3
    );
    let _ = writeln!(
        md,
        "The arm moved from the start configuration to above the tray and back along blended, time-optimal\npaths; every command was validated by the servo's own checks before it was sent.\n"
    );
    let _ = writeln!(
        md,
        "| move | planned s | executed s | path m | max TCP m/s | lag cycles | max joint err mrad | RMS TCP err mm | max TCP err mm |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
    for m in &r.moves {
        let _ = writeln!(
            md,
            "| {} | {:.2} | {:.2} | {:.3} | {:.3} | {} | {:.2} | {:.2} | {:.2} |",
            m.name,
            m.planned_s,
            m.duration_s,
            m.path_m,
            m.max_tcp_speed_mps,
            m.pickup_lag_cycles,
            m.max_joint_error_rad * 1e3,
            m.rms_tcp_error_mm,
            m.max_tcp_error_mm
        );
    }
    let _ = writeln!(
        md,
        "\nTotal {:.2} s of robot time. Max TCP speed {:.3} m/s (limit {:.2}). Servo rejections {}, speed-override cycles {}. Back at the start configuration within {:.2e} rad.\n",
        r.total_s,
        r.max_tcp_speed_mps,
        r.tcp_speed_limit_mps,
        r.servo_rejections,
        r.speed_override_cycles,
        r.end_error_rad
    );
    let _ = writeln!(md, "## Cycle statistics\n");
    let _ = writeln!(
        md,
        "- servo compute: {}",
        summary_line(&r.servo_cycles, "compute_us")
    );
    let _ = writeln!(
        md,
        "- MSR inter-arrival: {}",
        summary_line(&r.servo_cycles, "inter_arrival_us")
    );
    let _ = writeln!(
        md,
        "- controller-side answer latency: {}",
        summary_line(&r.controller, "answer_latency_us")
    );
    let _ = writeln!(
        md,
        "- cycles answered {}, allocations on the RT thread {}, missed answers (controller) {}",
        r.servo_cycles["cycles"],
        r.servo_cycles["allocations_in_cycle"],
        r.controller["missed_answers"]
    );
    let _ = writeln!(
        md,
        "\nIn lockstep the controller waits for each answer, so latencies are the loopback and scheduling cost of this host, not a real-time figure; `scripts/latency-test` measures those on the realtime clock.\n"
    );
    let _ = writeln!(md, "## Plots\n");
    for (f, what) in [
        ("tcp_speed.svg", "TCP speed profile"),
        ("tracking_error.svg", "tracking error"),
        ("joints.svg", "measured joints"),
        ("path_top.svg", "the TCP path seen from above"),
        ("servo_compute_hist.svg", "servo compute-time histogram"),
    ] {
        let _ = writeln!(md, "- [{what}]({f})\n\n  ![{what}]({f})");
    }
    std::fs::write(out.join("report.md"), md)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> Config {
        Config::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/tidyarm.toml")).unwrap()
    }

    #[test]
    fn showcase_moves_plan_within_limits_and_return_to_start() {
        let cfg = cfg();
        let planner = setup::planner(&cfg, None);
        let (psi, _) = planner.ik.arm_angle(&cfg.cell.start_q_rad).unwrap();
        let moves = showcase_moves(&cfg).unwrap();
        assert_eq!(moves.len(), 2);
        let mut q = cfg.cell.start_q_rad;
        for m in &moves {
            let mut req = m.request.clone();
            if m.ends_at_start {
                req.end_psi = Some(psi);
            }
            let mv = planner.plan(&q, &req).unwrap_or_else(|e| panic!("{e}"));
            assert!(mv.max_tcp_speed_mps <= cfg.limits.tcp_speed_max_mps + 1e-9);
            q = mv.end_q();
        }
        let back = (0..JOINTS)
            .map(|j| (q[j] - cfg.cell.start_q_rad[j]).abs())
            .fold(0.0, f64::max);
        assert!(back < 1e-3, "ends {back} rad from the start configuration");
    }

    #[test]
    fn showcase_reaches_above_the_tray_at_travel_height() {
        let cfg = cfg();
        let moves = showcase_moves(&cfg).unwrap();
        let target = moves[0]
            .request
            .waypoints
            .last()
            .unwrap()
            .pose
            .translation
            .vector;
        let tray = cfg.cell.tray.t_base_tray.isometry().translation.vector;
        assert!((target.z - (tray.z + cfg.cell.tray.travel_height_m)).abs() < 1e-12);
        assert!(target.x > tray.x && target.x < tray.x + cfg.cell.tray.size_m[0]);
        assert!(target.y > tray.y && target.y < tray.y + cfg.cell.tray.size_m[1]);
    }
}
