//! `tidyarm-sim motion-bench`: plans the thesis's motion sequence (Table 4.1) over imagined
//! blocks with the supervisor's planner, executes it — on a simulated cell through `fri-servo`
//! ([`CellExecutor`]), or with `--dry-run` by sampling the planned trajectories at the servo
//! cycle ([`DryRun`]) — and writes `report.json`, `report.md` and SVG plots to `--out`.

use anyhow::{Context, Result, bail};
use clap::Args;
use nalgebra::{Isometry3, Vector3};
use rt_config::Config;
use serde::Serialize;
use shared_types::kinematics::{JOINTS, Lbr4};
use shared_types::provenance::Provenance;
use shared_types::trajectory::TrajectoryLimits;
use std::path::{Path, PathBuf};
use std::time::SystemTime;
use supervisor::motion::execute::{Executed, Executor, GuardStop, Sample};
use supervisor::motion::ik::{GlobalConfig, IkError};
use supervisor::motion::plan::{self, PlannedMove, Planner};
use supervisor::motion::sequence::{SequenceGeometry, SequenceMove, jaw_yaw};
use supervisor::motion::setup::{geometry, planner, start_view};

use super::layout::{Layout, one_object_layout, raised};
use super::live::CellExecutor;
use super::sequence::{
    BENCH_BLOCK_M, BenchObject, bench_objects, grasp_pose, place_pose, sequence,
};

/// The thesis's one-object total (Table 4.1).
pub const THESIS_TOTAL_S: f64 = 57.13;
/// Table 4.1: (sub-motion, description, Δt s).
pub const THESIS_TABLE_4_1: [(u32, &str, f64); 16] = [
    (1, "grasp: rotate about a", 1.89),
    (2, "grasp: over the object and down", 2.59),
    (3, "grasp: guarded descent", 5.74),
    (4, "place: lift slowly", 7.26),
    (5, "place: rotate for placement", 2.38),
    (6, "place: up to travel height", 1.45),
    (7, "place: across", 3.76),
    (8, "place: guarded descent", 2.48),
    (9, "place: retreat", 2.2),
    (10, "place: up", 2.58),
    (11, "place: back to start", 2.63),
    (12, "unpack: over the object", 5.356),
    (13, "unpack: guarded descent", 7.48),
    (14, "unpack: lift", 2.2),
    (15, "unpack: up", 4.5),
    (16, "unpack: to start", 2.63),
];

/// Arguments of `tidyarm-sim motion-bench` (the options of one benchmark run).
#[derive(Debug, Clone, Args)]
pub struct BenchOptions {
    /// Config file.
    #[arg(long, default_value = "config/tidyarm.toml")]
    pub config: PathBuf,
    /// Objects to pick, place and unpack (1 or up to 8).
    #[arg(long, default_value_t = 1)]
    pub objects: usize,
    /// TCP acceleration limit, m/s² (default: limits.tcp_accel_max_mps2).
    #[arg(long = "tcp-accel")]
    pub tcp_accel_mps2: Option<f64>,
    /// Output directory (also the simulated cell's folder: its logs and statistics).
    #[arg(long)]
    pub out: PathBuf,
    /// Start no simulated cell: sample the planned trajectories instead.
    #[arg(long)]
    pub dry_run: bool,
    /// iceoryx2 prefix of the simulated cell (default: a fresh one).
    #[arg(long)]
    pub prefix: Option<String>,
    /// Run only the first N moves (short variant).
    #[arg(long)]
    pub max_moves: Option<usize>,
}

/// The dry run: samples the planned trajectory at the servo cycle; a guarded move meets its
/// expected contact exactly where the model says and stops with the TCP acceleration limit.
pub struct DryRun {
    /// Arm model.
    pub arm: Lbr4,
    /// Servo cycle, s.
    pub period_s: f64,
    /// Deceleration of a guard stop, m/s².
    pub stop_decel_mps2: f64,
    /// Force reported at the trigger, N.
    pub guard_force_n: f64,
}

impl Executor for DryRun {
    fn mode(&self) -> &'static str {
        "dry-run (planned trajectory sampled at the servo cycle; guard contacts modelled)"
    }
    fn execute(&mut self, mv: &PlannedMove, seq: &SequenceMove, t0_s: f64) -> Result<Executed> {
        let dur = mv.duration_s();
        let n = (dur / self.period_s).ceil() as usize;
        let mut hint = 0;
        let mut samples = Vec::with_capacity(n + 1);
        let mut stop_at: Option<(f64, f64)> = None; // (contact t, speed)
        let grid_s: Vec<f64> = mv.grid.iter().map(|g| g.s).collect();
        let t_guard = mv
            .guarded_from_s
            .map_or(f64::INFINITY, |s| plan::interp(&grid_s, &mv.t, s));
        let mut end_t = dur;
        for k in 0..=n {
            let t = (k as f64 * self.period_s).min(dur);
            let s = mv.sample(t, &mut hint);
            let tcp = self.arm.fk_tool(&s.q_rad).translation.vector;
            let v = self.arm.tcp_speed_mps(&s.q_rad, &s.qd_radps);
            if let (Some(c), None) = (seq.contact, stop_at)
                && t >= t_guard
                && tcp.z <= c.tcp_z_m
            {
                stop_at = Some((t, v));
                end_t = (t + v / self.stop_decel_mps2).min(dur);
            }
            if t > end_t + 1e-12 {
                break;
            }
            samples.push(Sample {
                t_s: t0_s + t,
                q: s.q_rad,
                qd: s.qd_radps,
                tcp: tcp.into(),
                tcp_speed_mps: v,
            });
        }
        // Standstill after a guard stop: at constant speed the stop covers half the distance
        // of continuing for the same time.
        let (end_q, guard, duration) = match stop_at {
            Some((tc, v)) => {
                let ts = v / self.stop_decel_mps2;
                let mut h = 0;
                let q = mv.sample((tc + 0.5 * ts).min(dur), &mut h).q_rad;
                if let Some(last) = samples.last_mut() {
                    last.qd = [0.0; JOINTS];
                    last.tcp_speed_mps = 0.0;
                }
                let g = GuardStop {
                    move_name: mv.name.clone(),
                    force_n: self.guard_force_n,
                    overshoot_m: v * v / (2.0 * self.stop_decel_mps2),
                };
                (q, Some(g), (tc + ts).min(dur))
            }
            None => (mv.end_q(), None, dur),
        };
        Ok(Executed {
            samples,
            end_q,
            duration_s: duration,
            guard,
            rejections: 0,
            speed_override_cycles: 0,
        })
    }
}

/// Per-move row of the report.
#[derive(Debug, Clone, Serialize)]
pub struct MoveRow {
    /// Name.
    pub name: String,
    /// Robot time, s.
    pub duration_s: f64,
    /// Translational TCP path, m.
    pub path_m: f64,
    /// Planned duration, s.
    pub planned_s: f64,
    /// Segments with thesis numbers and times.
    pub segments: Vec<SegmentRow>,
}

/// Per-segment row.
#[derive(Debug, Clone, Serialize)]
pub struct SegmentRow {
    /// Label.
    pub label: String,
    /// Thesis sub-motions it covers.
    pub thesis_moves: Vec<u32>,
    /// Planned time from waypoint to waypoint, s.
    pub planned_s: f64,
    /// Translational path, m.
    pub path_m: f64,
}

/// Station distances.
#[derive(Debug, Clone, Serialize)]
pub struct StationDistances {
    /// Start TCP → grasp point.
    pub start_object: f64,
    /// Grasp point → tray slot.
    pub object_tray: f64,
    /// Tray slot → start TCP.
    pub tray_start: f64,
}

/// `"schema"` of report.json.
pub const SCHEMA: &str = "tidyarm.motion-bench/1";

/// The report.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// [`SCHEMA`].
    pub schema: &'static str,
    /// The build, configuration, host, command line and when the benchmark began.
    pub provenance: Provenance,
    /// Execution mode.
    pub mode: String,
    /// Objects.
    pub objects: usize,
    /// Robot time of all motion, s.
    pub total_s: f64,
    /// Moves.
    pub moves: Vec<MoveRow>,
    /// Station distances (smallest over the objects).
    pub station_distances_m: StationDistances,
    /// Largest TCP speed, m/s.
    pub max_tcp_speed_mps: f64,
    /// TCP speed limit, m/s.
    pub tcp_speed_limit_mps: f64,
    /// TCP acceleration limit used, m/s².
    pub tcp_accel_limit_mps2: f64,
    /// Largest |q̇_j| / q̇max_j.
    pub max_joint_velocity_ratio: f64,
    /// Global configuration changes in the executed joints.
    pub gc_changes: u64,
    /// The task's configuration.
    pub global_config: String,
    /// IK failures while planning.
    pub ik_failures: u64,
    /// Commands the servo rejected.
    pub servo_rejections: u64,
    /// Cycles the servo slowed a trajectory for TCP speed.
    pub speed_overrides: u64,
    /// Guard stops.
    pub guard_stops: Vec<GuardStop>,
    /// Planning time (wall), s.
    pub planning_wall_s: f64,
    /// The thesis's total.
    pub thesis_total_s: f64,
    /// Deviations from the configured cell and other remarks.
    pub notes: Vec<String>,
}

/// The one-object layout of a config: the shortest that meets the thesis's station minima
/// with 5 mm to spare, grasp and slot reachable in the task configuration (at the contact and
/// at travel height).
pub fn one_object_layout_of(
    cfg: &Config,
    planner: &Planner,
    geo: &SequenceGeometry,
) -> Result<Layout> {
    let view = start_view(cfg, planner.ik.arm());
    let ref_yaw = jaw_yaw(&geo.start);
    let reach = |pose: &Isometry3<f64>| {
        planner
            .ik
            .family(pose, planner.gc)
            .ok()
            .and_then(|f| f.best())
            .is_some()
    };
    let mut reachable = |o: &BenchObject| {
        let g = grasp_pose(geo, o, ref_yaw);
        let p = place_pose(geo, o, ref_yaw);
        [g, p]
            .iter()
            .all(|pose| reach(pose) && reach(&raised(pose, geo.travel_height_m)))
    };
    one_object_layout(
        geo,
        &view,
        cfg.cell.table.extent_m,
        cfg.cell.tray.size_m,
        BENCH_BLOCK_M,
        0.005,
        &mut reachable,
    )
    .ok_or_else(|| {
        anyhow::anyhow!(
            "unable to lay out the one-object benchmark since no pickup pose inside the start camera's view and no reachable tray slot are as far apart as the thesis's stations (start→object ≥ 0.35, object→tray ≥ 0.70, tray→start ≥ 0.45 m); move cell.tray.T_base_tray"
        )
    })
}

/// Runs the benchmark with an executor.
pub fn run(opts: &BenchOptions, exec: &mut dyn Executor) -> Result<Report> {
    let started = SystemTime::now();
    let cfg = Config::load(&opts.config)
        .with_context(|| format!("unable to load {}", opts.config.display()))?;
    let provenance = Provenance::new(started, Some(cfg.effective_sha256()));
    let planner = planner(&cfg, opts.tcp_accel_mps2);
    let arm = *planner.ik.arm();
    let mut geo = geometry(&cfg, &arm);
    let mut notes = Vec::new();
    if let Err(e) = planner.ik.family(&geo.handover, planner.gc).and_then(|f| {
        f.best().map(|_| ()).ok_or(IkError::NoFeasibleArmAngle {
            gc: planner.gc,
            detail: String::new(),
        })
    }) {
        notes.push(format!(
            "cell.T_base_handover is not reachable in the task configuration {} ({e}); the handover uses the start pose, as the thesis did",
            planner.gc
        ));
        tracing::warn!("motion-bench: {}", notes.last().map_or("", |s| s.as_str()));
        geo.handover = geo.start;
    }
    let objects = if opts.objects <= 1 {
        let layout = one_object_layout_of(&cfg, &planner, &geo)?;
        let o = layout.object;
        let msg = format!(
            "one-object stations: block at table ({:.2}, {:.2}) m yaw {:.2} rad (inside the start camera's view), slot at tray ({:.3}, {:.3}) m yaw {:.2} rad; start→object {:.3}, object→tray {:.3}, tray→start {:.3} m (thesis minima 0.35, 0.70, 0.45)",
            o.table_xy_m[0],
            o.table_xy_m[1],
            o.table_yaw_rad,
            o.tray_xy_m[0],
            o.tray_xy_m[1],
            o.tray_yaw_rad,
            layout.start_object_m,
            layout.object_tray_m,
            layout.tray_start_m
        );
        tracing::info!("motion-bench: {msg}");
        notes.push(msg);
        vec![o]
    } else {
        bench_objects(opts.objects, cfg.cell.tray.size_m)
    };
    let mut seq = sequence(&geo, &objects);
    // Transfers that would cut close to the base go around it (start poses: the previous
    // move's planned end).
    let mut from = geo.start;
    for m in seq.iter_mut() {
        geo.add_vias(m, &from);
        if let Some(w) = m.request.waypoints.last() {
            from = w.pose;
        }
    }
    if let Some(n) = opts.max_moves {
        seq.truncate(n.max(1));
    }
    // Station distances.
    let ref_yaw = jaw_yaw(&geo.start);
    let mut sd = StationDistances {
        start_object: f64::INFINITY,
        object_tray: f64::INFINITY,
        tray_start: f64::INFINITY,
    };
    for o in &objects {
        let g = grasp_pose(&geo, o, ref_yaw).translation.vector;
        let p = place_pose(&geo, o, ref_yaw).translation.vector;
        let s = geo.start.translation.vector;
        sd.start_object = sd.start_object.min((g - s).norm());
        sd.object_tray = sd.object_tray.min((p - g).norm());
        sd.tray_start = sd.tray_start.min((s - p).norm());
    }
    let too_close = sd.start_object < 0.35 || sd.object_tray < 0.70 || sd.tray_start < 0.45;
    if too_close && objects.len() == 1 {
        bail!(
            "unable to run the benchmark since the stations are closer than the thesis's: start→object {:.3} (≥ 0.35), object→tray {:.3} (≥ 0.70), tray→start {:.3} (≥ 0.45) m",
            sd.start_object,
            sd.object_tray,
            sd.tray_start
        );
    }
    let (start_psi, _) = planner
        .ik
        .arm_angle(&cfg.cell.start_q_rad)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut q = cfg.cell.start_q_rad;
    let mut t = 0.0;
    let mut rows = Vec::new();
    let mut samples: Vec<Sample> = Vec::new();
    let mut guard_stops = Vec::new();
    let (mut rejections, mut overrides) = (0, 0);
    let mut max_ratio = 0.0_f64;
    let mut planning_wall = 0.0;
    let mut boundaries = Vec::new();
    for (k, m) in seq.iter().enumerate() {
        let mut req = m.request.clone();
        if m.ends_at_start {
            req.end_psi = Some(start_psi);
        }
        let t_plan = std::time::Instant::now();
        let mv = planner
            .plan(&q, &req)
            .with_context(|| format!("planning move {} ({})", k + 1, req.name))?;
        planning_wall += t_plan.elapsed().as_secs_f64();
        tracing::info!(
            "motion-bench: move {:>2}/{} {:<14} planned {:.3} s over {:.3} m (max TCP {:.3} m/s, {} retimings)",
            k + 1,
            seq.len(),
            mv.name,
            mv.duration_s(),
            mv.path.translation_length(0.0, mv.path.length()),
            mv.max_tcp_speed_mps,
            mv.retimings
        );
        if tracing::enabled!(tracing::Level::DEBUG) {
            for i in 0..=mv.path.segments() {
                let p = mv.path.pose(mv.path.waypoint_s(i)).translation.vector;
                tracing::debug!(
                    "  waypoint {i}: s {:.3} p ({:.3}, {:.3}, {:.3}) t {:.3}",
                    mv.path.waypoint_s(i),
                    p.x,
                    p.y,
                    p.z,
                    mv.waypoint_t[i]
                );
            }
        }
        let ex = exec.execute(&mv, m, t)?;
        max_ratio = max_ratio.max(mv.max_joint_velocity_ratio);
        let segments = (0..mv.path.segments())
            .map(|i| SegmentRow {
                label: mv.path.label(i).to_string(),
                thesis_moves: m.thesis_moves.get(i).cloned().unwrap_or_default(),
                planned_s: mv.waypoint_t[i + 1] - mv.waypoint_t[i],
                path_m: mv
                    .path
                    .translation_length(mv.path.waypoint_s(i), mv.path.waypoint_s(i + 1)),
            })
            .collect();
        let path_m = path_length(&ex.samples);
        rows.push(MoveRow {
            name: mv.name.clone(),
            duration_s: ex.duration_s,
            path_m,
            planned_s: mv.duration_s(),
            segments,
        });
        if let Some(g) = ex.guard.clone() {
            guard_stops.push(g);
        }
        rejections += ex.rejections;
        overrides += ex.speed_override_cycles;
        t += ex.duration_s;
        boundaries.push((t, mv.name.clone()));
        samples.extend(ex.samples.iter().copied());
        q = ex.end_q;
        if m.ends_at_start {
            // Back in the start configuration (the camera pose).
            let d = (0..JOINTS)
                .map(|j| (q[j] - cfg.cell.start_q_rad[j]).abs())
                .fold(0.0, f64::max);
            if d > 1e-3 {
                bail!(
                    "move {} ended {d:.4} rad away from the start configuration",
                    req.name
                );
            }
        }
    }
    let gc0 = planner.gc;
    let mut gc_changes = 0;
    let mut last = gc0;
    for s in &samples {
        let g = GlobalConfig::of(&s.q);
        if g != last {
            gc_changes += 1;
            last = g;
        }
    }
    let max_speed = samples.iter().map(|s| s.tcp_speed_mps).fold(0.0, f64::max);
    let report = Report {
        schema: SCHEMA,
        provenance,
        mode: exec.mode().to_string(),
        objects: objects.len(),
        total_s: t,
        moves: rows,
        station_distances_m: sd,
        max_tcp_speed_mps: max_speed,
        tcp_speed_limit_mps: planner.settings.tcp_speed_mps,
        tcp_accel_limit_mps2: planner.settings.tcp_accel_mps2,
        max_joint_velocity_ratio: max_ratio.max(
            samples
                .iter()
                .map(|s| {
                    (0..JOINTS)
                        .map(|j| s.qd[j].abs() / planner.limits.qd_max_radps[j])
                        .fold(0.0, f64::max)
                })
                .fold(0.0, f64::max),
        ),
        gc_changes,
        global_config: gc0.to_string(),
        ik_failures: 0,
        servo_rejections: rejections,
        speed_overrides: overrides,
        guard_stops,
        planning_wall_s: planning_wall,
        thesis_total_s: THESIS_TOTAL_S,
        notes,
    };
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    write_outputs(&opts.out, &report, &samples, &boundaries, &planner.limits)?;
    Ok(report)
}

fn path_length(s: &[Sample]) -> f64 {
    s.windows(2)
        .map(|w| (Vector3::from(w[1].tcp) - Vector3::from(w[0].tcp)).norm())
        .sum()
}

fn write_outputs(
    out: &Path,
    r: &Report,
    samples: &[Sample],
    boundaries: &[(f64, String)],
    limits: &TrajectoryLimits,
) -> Result<()> {
    let json = serde_json::to_string_pretty(r)?;
    std::fs::write(out.join("report.json"), &json).context("writing report.json")?;
    std::fs::write(out.join("report.md"), markdown(r)).context("writing report.md")?;
    // Decimate to ~10 ms for the plots.
    let step = (samples.len() / 4000).max(1);
    let dec: Vec<&Sample> = samples.iter().step_by(step).collect();
    let speed = plotkit::LinePlot::new("TCP speed", "robot time [s]", "speed [m/s]")
        .series(plotkit::Series::new(
            "TCP speed",
            dec.iter().map(|s| (s.t_s, s.tcp_speed_mps)).collect(),
        ))
        .hline(r.tcp_speed_limit_mps, "limit 0.25 m/s");
    plotkit::save(out.join("tcp_speed.svg"), &speed.to_svg())?;
    let mut jp = plotkit::LinePlot::new("Joint velocities / limit", "robot time [s]", "q̇ / q̇max");
    for j in 0..JOINTS {
        jp = jp.series(plotkit::Series::new(
            format!("A{}", ["1", "2", "E1", "3", "4", "5", "6"][j]),
            dec.iter()
                .map(|s| (s.t_s, s.qd[j] / limits.qd_max_radps[j]))
                .collect(),
        ));
    }
    jp = jp.hline(1.0, "limit").hline(-1.0, "").y_range(-1.05, 1.05);
    plotkit::save(out.join("joint_velocities.svg"), &jp.to_svg())?;
    // Path projections, one series per move.
    let mut top = plotkit::LinePlot::new("TCP path, top view", "base x [m]", "base y [m]");
    let mut side = plotkit::LinePlot::new("TCP path, side view", "base y [m]", "base z [m]");
    let mut t0 = samples.first().map_or(0.0, |s| s.t_s);
    for (t1, name) in boundaries {
        let seg: Vec<&Sample> = dec
            .iter()
            .copied()
            .filter(|s| s.t_s >= t0 && s.t_s <= *t1)
            .collect();
        top = top.series(plotkit::Series::new(
            name.clone(),
            seg.iter().map(|s| (s.tcp[0], s.tcp[1])).collect(),
        ));
        side = side.series(plotkit::Series::new(
            name.clone(),
            seg.iter().map(|s| (s.tcp[1], s.tcp[2])).collect(),
        ));
        t0 = *t1;
    }
    plotkit::save(out.join("path_top.svg"), &top.to_svg())?;
    plotkit::save(out.join("path_side.svg"), &side.to_svg())?;
    Ok(())
}

fn markdown(r: &Report) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "# motion-bench: {} object(s)\n", r.objects);
    let _ = writeln!(s, "Mode: {}\n", r.mode);
    let _ = writeln!(s, "{}\n", r.provenance.markdown_line());
    let _ = writeln!(
        s,
        "Total robot time of motion **{:.2} s** (thesis Table 4.1: {:.2} s) at TCP speed ≤ {:.2} m/s, TCP acceleration {:.2} m/s². Max TCP speed {:.4} m/s, max joint velocity ratio {:.3}, configuration {} with {} changes, {} IK failures, {} servo rejections, {} speed-override cycles.\n",
        r.total_s,
        r.thesis_total_s,
        r.tcp_speed_limit_mps,
        r.tcp_accel_limit_mps2,
        r.max_tcp_speed_mps,
        r.max_joint_velocity_ratio,
        r.global_config,
        r.gc_changes,
        r.ik_failures,
        r.servo_rejections,
        r.speed_overrides
    );
    let d = &r.station_distances_m;
    let _ = writeln!(
        s,
        "Stations: start→object {:.3} m (thesis ≥ 0.35), object→tray {:.3} m (≥ 0.70), tray→start {:.3} m (≥ 0.45).\n",
        d.start_object, d.object_tray, d.tray_start
    );
    let _ = writeln!(s, "## Moves (the arm stops only between moves)\n");
    let _ = writeln!(
        s,
        "| move | robot time [s] | TCP path [m] | segment | thesis sub-motions | thesis Δt [s] | our planned Δt [s] |"
    );
    let _ = writeln!(s, "|---|---:|---:|---|---|---:|---:|");
    for m in &r.moves {
        let mut first = true;
        for g in &m.segments {
            let thesis: f64 = if r.objects == 1 {
                g.thesis_moves
                    .iter()
                    .filter(|k| {
                        // Count each thesis move once: at its last mention.
                        !m.segments
                            .iter()
                            .skip_while(|x| !std::ptr::eq(*x, g))
                            .skip(1)
                            .any(|x| x.thesis_moves.contains(k))
                    })
                    .map(|k| THESIS_TABLE_4_1[(*k - 1) as usize].2)
                    .sum()
            } else {
                f64::NAN
            };
            let nums = g
                .thesis_moves
                .iter()
                .map(|k| k.to_string())
                .collect::<Vec<_>>()
                .join(", ");
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {:.2} |",
                if first { m.name.as_str() } else { "" },
                if first {
                    format!("{:.2}", m.duration_s)
                } else {
                    String::new()
                },
                if first {
                    format!("{:.3}", m.path_m)
                } else {
                    String::new()
                },
                g.label,
                nums,
                if thesis.is_nan() || thesis == 0.0 {
                    String::new()
                } else {
                    format!("{thesis:.2}")
                },
                g.planned_s
            );
            first = false;
        }
    }
    let _ = writeln!(
        s,
        "\nThesis Table 4.1 (v = 0.25 m/s, a = 0.15 m/s², every sub-motion stops):\n"
    );
    let _ = writeln!(s, "| # | sub-motion | Δt [s] |\n|---:|---|---:|");
    for (k, name, dt) in THESIS_TABLE_4_1 {
        let _ = writeln!(s, "| {k} | {name} | {dt:.2} |");
    }
    if !r.guard_stops.is_empty() {
        let _ = writeln!(
            s,
            "\n## Guard stops\n\n| move | force [N] | overshoot [mm] |\n|---|---:|---:|"
        );
        for g in &r.guard_stops {
            let _ = writeln!(
                s,
                "| {} | {:.1} | {:.2} |",
                g.move_name,
                g.force_n,
                g.overshoot_m * 1e3
            );
        }
    }
    for n in &r.notes {
        let _ = writeln!(s, "\nNote: {n}");
    }
    let _ = writeln!(
        s,
        "\nPlots: `tcp_speed.svg`, `joint_velocities.svg`, `path_top.svg`, `path_side.svg`."
    );
    s
}

/// Runs the benchmark as the CLI asks: dry run, or live on a simulated cell through fri-servo
/// (started in `--out`, stopped before this returns).
pub fn run_cli(opts: &BenchOptions) -> Result<Report> {
    let cfg = Config::load(&opts.config)
        .with_context(|| format!("unable to load {}", opts.config.display()))?;
    let arm = Lbr4::new(cfg.cell.t_flange_tool.isometry());
    if opts.dry_run {
        let mut ex = DryRun {
            arm,
            period_s: cfg.fri.period_s,
            stop_decel_mps2: cfg.limits.tcp_accel_max_mps2,
            guard_force_n: cfg.motion.guard_force_n,
        };
        run(opts, &mut ex)
    } else {
        let mut ex = CellExecutor::start(
            "motion-bench",
            &opts.config,
            &opts.out,
            opts.prefix.clone(),
            &cfg,
        )?;
        let r = run(opts, &mut ex);
        ex.shutdown();
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo_config() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/tidyarm.toml")
    }

    /// The short variant of `motion-bench --dry-run` (the live variant is
    /// `tests/tests/motion_bench.rs`).
    #[test]
    fn dry_run_one_object_sequence() {
        let out = std::env::temp_dir().join(format!("tidyarm-mbench-dry-{}", std::process::id()));
        let opts = BenchOptions {
            config: repo_config(),
            objects: 1,
            tcp_accel_mps2: None,
            out: out.clone(),
            dry_run: true,
            prefix: None,
            max_moves: None,
        };
        let r = run_cli(&opts).expect("dry run");
        assert_eq!(r.moves.len(), 5);
        assert_eq!(r.gc_changes, 0);
        assert!(r.max_tcp_speed_mps <= 0.25, "{}", r.max_tcp_speed_mps);
        assert!(r.max_joint_velocity_ratio <= 1.0);
        assert_eq!(
            r.guard_stops.len(),
            3,
            "grasp, place and unpack end on contact"
        );
        assert!(r.station_distances_m.start_object >= 0.35);
        assert!(r.station_distances_m.object_tray >= 0.70);
        assert!(r.station_distances_m.tray_start >= 0.45);
        // Every move is at least as long as its path at the speed limit.
        for m in &r.moves {
            assert!(
                m.duration_s >= m.path_m / 0.25,
                "{}: {} s for {} m",
                m.name,
                m.duration_s,
                m.path_m
            );
        }
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap())
                .unwrap();
        for k in [
            "total_s",
            "moves",
            "station_distances_m",
            "max_tcp_speed_mps",
            "tcp_accel_limit_mps2",
            "max_joint_velocity_ratio",
            "gc_changes",
            "ik_failures",
            "servo_rejections",
            "speed_overrides",
            "guard_stops",
            "thesis_total_s",
        ] {
            assert!(json.get(k).is_some(), "report.json lacks {k}");
        }
        let p = shared_types::provenance::check_report(&json, SCHEMA)
            .unwrap_or_else(|e| panic!("report.json: {e}"));
        assert_eq!(
            p.config_sha256,
            Some(Config::load(repo_config()).unwrap().effective_sha256())
        );
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        assert!(
            md.lines().any(|l| l.starts_with("Provenance: tidyarm ")),
            "{md}"
        );
        for f in [
            "report.md",
            "tcp_speed.svg",
            "joint_velocities.svg",
            "path_top.svg",
            "path_side.svg",
        ] {
            assert!(out.join(f).is_file(), "{f} missing");
        }
        let _ = std::fs::remove_dir_all(out);
    }

    #[test]
    fn one_object_layout_meets_the_thesis_minima_inside_the_start_view() {
        let cfg = Config::load(repo_config()).unwrap();
        let p = planner(&cfg, None);
        let geo = geometry(&cfg, p.ik.arm());
        let layout = one_object_layout_of(&cfg, &p, &geo).expect("a layout");
        assert!(layout.start_object_m >= 0.355, "{layout:?}");
        assert!(layout.object_tray_m >= 0.705, "{layout:?}");
        assert!(layout.tray_start_m >= 0.455, "{layout:?}");
        // The block's corners are in the image, on the table; the slot keeps the open jaws on
        // the tray.
        let view = start_view(&cfg, p.ik.arm());
        let o = layout.object;
        let (s, c) = o.table_yaw_rad.sin_cos();
        for (a, b) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            let (dx, dy) = (0.5 * o.size_m[0] * a, 0.5 * o.size_m[1] * b);
            let corner = nalgebra::Point3::new(
                o.table_xy_m[0] + c * dx - s * dy,
                o.table_xy_m[1] + s * dx + c * dy,
                0.0,
            );
            assert!(
                view.sees(&(geo.table * corner)),
                "corner {corner:?} not seen"
            );
        }
        let t = cfg.cell.tray.size_m;
        assert!((0.0..=t[0]).contains(&o.tray_xy_m[0]) && (0.0..=t[1]).contains(&o.tray_xy_m[1]));
        // Deterministic.
        let again = one_object_layout_of(&cfg, &p, &geo).unwrap();
        assert_eq!(again.object, layout.object);
    }

    #[test]
    fn a_tray_too_close_to_the_view_has_no_layout() {
        let mut cfg = Config::load(repo_config()).unwrap();
        // The tray's far corner 0.5 m from the table origin: nothing seen is 0.70 m away.
        cfg.cell.tray.t_base_tray.xyz_m = [0.40, -0.10, 0.005];
        let p = planner(&cfg, None);
        let geo = geometry(&cfg, p.ik.arm());
        let e = one_object_layout_of(&cfg, &p, &geo)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cell.tray.T_base_tray"), "{e}");
    }

    #[test]
    fn travel_height_at_the_pre_approach_height_leaves_no_empty_segment() {
        let cfg = Config::load(repo_config()).unwrap();
        let p = planner(&cfg, None);
        let mut geo = geometry(&cfg, p.ik.arm());
        let o = bench_objects(1, cfg.cell.tray.size_m)[0];
        // Over the slot exactly where the final approach starts.
        geo.travel_height_m = o.size_m[2] + geo.guarded_clearance_m + geo.pre_approach_m;
        let moves = super::super::sequence::unpack(&geo, &o, "", &geo.start);
        let m = &moves[0].request;
        assert_eq!(m.labels.len(), m.waypoints.len());
        assert_eq!(moves[0].thesis_moves.len(), m.waypoints.len());
        for w in m.waypoints.windows(2) {
            let d = (w[1].pose.translation.vector - w[0].pose.translation.vector).norm();
            assert!(d > 1e-4, "zero-length segment in {:?}", m.labels);
        }
        // The via point over the slot coincides with the pre-approach point: the path goes
        // straight there, and that segment covers the thesis's sub-motion 12 ("over the object").
        assert_eq!(
            m.labels.first().map(String::as_str),
            Some("down over the object")
        );
        assert_eq!(moves[0].thesis_moves.first(), Some(&vec![12]));
        assert_eq!(moves[0].thesis_moves.last(), Some(&vec![13]));
        assert_eq!(m.labels.last().map(String::as_str), Some("guarded descent"));
        assert_eq!(m.guarded_from, Some(m.waypoints.len() - 1));
        p.plan(&cfg.cell.start_q_rad, m)
            .expect("the unpack move plans");
    }

    #[test]
    fn slower_acceleration_takes_longer() {
        let out = std::env::temp_dir().join(format!("tidyarm-mbench-acc-{}", std::process::id()));
        let mk = |a: Option<f64>| BenchOptions {
            config: repo_config(),
            objects: 1,
            tcp_accel_mps2: a,
            out: out.clone(),
            dry_run: true,
            prefix: None,
            max_moves: Some(2),
        };
        let fast = run_cli(&mk(None)).unwrap();
        let slow = run_cli(&mk(Some(0.15))).unwrap();
        assert!(
            slow.total_s > fast.total_s + 0.5,
            "{} vs {}",
            slow.total_s,
            fast.total_s
        );
        assert_eq!(slow.tcp_accel_limit_mps2, 0.15);
        let _ = std::fs::remove_dir_all(out);
    }
}
