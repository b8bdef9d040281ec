//! `tidyarm-sim eval-grasp`: for every scenario object and trial a new seeded random pose, a frame
//! rendered by the simulator's renderer (and for `improved` a second frame from the start pose
//! shifted by the stereo baseline), a plan, the simulator's robust judge of the planned grasp and
//! the oracle's verdict. Writes `report.json`, `report.md`, an SVG chart, the raw frames
//! (`frames/`) and the overlays (`overlays/`).

use anyhow::{Context, Result};
use nalgebra::{Isometry3, Translation3};
use planner::grasp::plan::{self, Frame, GraspPlan, Method, Params};
use planner::vision::camera::{planner_camera, planner_camera_json};
use planner::vision::{image, overlay};
use robot_sim::judge::{self, Grasp, JudgeObject, JudgeParams, oracle, robust};
use robot_sim::render::{self, RenderOptions};
use robot_sim::scene::{Scene, placement, trial_seed};
use serde::Serialize;
use shared_types::provenance::Provenance;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime};

pub mod diag;

/// Arguments of `tidyarm-sim eval-grasp`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    #[arg(long, default_value = "config/tidyarm.toml")]
    pub config: PathBuf,
    /// Scenario files or folders of them (`*.toml`, sorted).
    #[arg(long, num_args = 1.., required_unless_present = "generated")]
    pub scenarios: Vec<PathBuf>,
    /// Generated scenes `SEED:COUNT` (`robot-sim gen-scenarios --seed SEED --count COUNT`'s
    /// scenes, generated in memory, after any `--scenarios`).
    #[arg(long, value_parser = robot_sim::scene::generate::parse_spec)]
    pub generated: Option<(u64, u32)>,
    /// Trials (new random poses) per object.
    #[arg(long, default_value_t = 5)]
    pub trials: u32,
    #[arg(long, value_enum)]
    pub method: Method,
    /// Monte-Carlo trials of the robust judge per planned grasp (default: `[judge] trials`).
    #[arg(long)]
    pub judge_trials: Option<u32>,
    /// Improved method without the second frame (heights from the prior only).
    #[arg(long)]
    pub mono: bool,
    /// Do not write frames and overlays (faster).
    #[arg(long)]
    pub no_images: bool,
    /// Only these objects (by name), e.g. for a quick look.
    #[arg(long)]
    pub only: Vec<String>,
    #[arg(long)]
    pub out: PathBuf,
    /// Render with the simulator's truth drawn away from the config by this seed (camera
    /// intrinsics and distortion, hand-eye, table height: `robot_sim::truth::perturbed`); the
    /// planner keeps the config's values (with its calibration file, if it names one). The
    /// layouts stay those of the unperturbed run.
    #[arg(long, value_name = "SEED")]
    pub perturb: Option<u64>,
}

/// One trial.
#[derive(Debug, Clone, Serialize)]
pub struct TrialRecord {
    pub scenario: String,
    pub object: String,
    pub trial: u32,
    pub seed: u64,
    /// Distance of the object's centroid from the principal point (pixels).
    pub radius_px: f64,
    pub planned: bool,
    pub grasp: Option<Grasp>,
    pub source: Option<String>,
    pub p_success: f64,
    /// The planner's own predicted p_success for this object (its best candidate's, planned or
    /// not; 0 when the object was not found); `None` when the method predicts none (thesis).
    pub predicted_p: Option<f64>,
    pub success: bool,
    /// Noise-free outcome with the scenario's physics, `NO_PLAN` without a grasp.
    pub outcome: String,
    /// Most frequent failure of the robust trials (for failed trials).
    pub failure: Option<String>,
    pub oracle_p_success: f64,
    pub oracle_feasible: bool,
    /// The oracle's best grasp at this pose (to compare with `grasp`).
    pub oracle_grasp: Option<Grasp>,
    /// The object's true pose in this trial (table frame): `[x_m, y_m, yaw_rad]`, so the trial
    /// can be judged again with `robot-sim judge` on a scenario with this pose.
    pub object_pose: [f64; 3],
    pub planning_ms: f64,
    /// Grasp-centre error along the closing direction (planned centre vs the middle of the true
    /// contacts), metres; with the method's own height estimate and (improved) without the
    /// second frame.
    pub centre_error_m: Option<f64>,
    pub centre_error_mono_m: Option<f64>,
    pub height_source: Option<String>,
    pub height_m: Option<f64>,
    pub true_height_m: f64,
    /// IoU of the planner's footprint (improved) or table box (thesis) with the true polygon.
    pub footprint_iou: Option<f64>,
    /// Footprint centroid − true centroid (table frame, metres).
    pub footprint_shift_m: Option<[f64; 2]>,
}

#[derive(Debug, Clone, Serialize)]
pub struct ObjectSummary {
    pub name: String,
    pub scenario: String,
    pub trials: u32,
    pub successes: u32,
    pub failures: u32,
    pub no_plan: u32,
    /// True when most trials are oracle-feasible (the oracle is evaluated at every trial's pose).
    pub oracle_feasible: bool,
    /// Trials whose oracle is feasible (robust oracle p_success ≥ 0.8 at that trial's pose).
    pub feasible_trials: u32,
    /// Successes among those trials.
    pub feasible_successes: u32,
    /// Trials whose oracle is infeasible (the planner should say "no plan").
    pub rejection_cases: u32,
    pub oracle_p_success: f64,
    pub p_success_mean: f64,
    /// Mean of oracle p_success − planned p_success.
    pub regret_mean: f64,
    pub correct_rejections: u32,
    pub outcomes: BTreeMap<String, u32>,
    pub ci95: [f64; 2],
}

#[derive(Debug, Clone, Serialize)]
pub struct Stats {
    pub median: f64,
    pub p99: f64,
    pub mean: f64,
    pub max: f64,
    pub n: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct BorderStudy {
    /// Objects whose centroid is farther than this from the principal point count as "border".
    pub border_radius_px: f64,
    pub border_trials: usize,
    pub centre_trials: usize,
    pub border_error_mm_mean: Option<f64>,
    pub border_error_mono_mm_mean: Option<f64>,
    pub centre_error_mm_mean: Option<f64>,
    pub centre_error_mono_mm_mean: Option<f64>,
}

/// One decile of predicted p_success in the reliability diagram.
#[derive(Debug, Clone, Serialize)]
pub struct ReliabilityBin {
    /// Predicted p in [lo, hi) (the last bin includes 1).
    pub lo: f64,
    pub hi: f64,
    pub trials: usize,
    pub mean_predicted: f64,
    /// Share of these trials the judge calls a success.
    pub judged_success_rate: f64,
}

/// The calibration of the planner's predicted p_success against the judge.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    /// Mean over trials of (predicted p − s)², s = 1 for a success (robust p ≥ 0.5), else 0.
    pub brier: f64,
    pub trials: usize,
    pub reliability: Vec<ReliabilityBin>,
}

/// Brier score and reliability diagram (deciles) of `(predicted p, success)` pairs; `None`
/// without pairs.
pub fn calibration(pairs: &[(f64, bool)]) -> Option<Calibration> {
    if pairs.is_empty() {
        return None;
    }
    let s = |ok: bool| if ok { 1.0 } else { 0.0 };
    let brier = pairs
        .iter()
        .map(|(p, ok)| (p - s(*ok)).powi(2))
        .sum::<f64>()
        / pairs.len() as f64;
    let reliability = (0..10)
        .map(|k| {
            let lo = k as f64 / 10.0;
            let hi = (k + 1) as f64 / 10.0;
            let inb: Vec<&(f64, bool)> = pairs
                .iter()
                .filter(|(p, _)| *p >= lo && (*p < hi || (k == 9 && *p <= 1.0)))
                .collect();
            let n = inb.len();
            let mean = |f: &dyn Fn(&(f64, bool)) -> f64| {
                if n == 0 {
                    0.0
                } else {
                    inb.iter().map(|x| f(x)).sum::<f64>() / n as f64
                }
            };
            ReliabilityBin {
                lo,
                hi,
                trials: n,
                mean_predicted: mean(&|x| x.0),
                judged_success_rate: mean(&|x| s(x.1)),
            }
        })
        .collect();
    Some(Calibration {
        brier,
        trials: pairs.len(),
        reliability,
    })
}

#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub success_rate_feasible: f64,
    pub feasible_trials: u32,
    pub feasible_successes: u32,
    pub min_feasible_object_rate: Option<f64>,
    pub correct_rejections: u32,
    pub rejection_cases: u32,
    /// Failures of all trials by outcome (`NO_PLAN` without a grasp).
    pub failure_outcomes: BTreeMap<String, u32>,
    /// Predicted p_success against the judge (`None` for a method that predicts none).
    pub calibration: Option<Calibration>,
    pub planning_ms: Stats,
    pub border: BorderStudy,
    pub wall_time_s: f64,
}

/// `"schema"` of report.json.
pub const SCHEMA: &str = "tidyarm.eval-grasp/1";

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// [`SCHEMA`].
    pub schema: &'static str,
    /// The build, configuration, host, command line and when the evaluation began.
    pub provenance: Provenance,
    pub method: &'static str,
    pub trials_per_object: u32,
    pub judge_trials: u32,
    pub scenarios: Vec<String>,
    pub skipped: Vec<String>,
    pub objects: Vec<ObjectSummary>,
    pub summary: Summary,
    pub trials: Vec<TrialRecord>,
}

/// Where a scenario comes from.
enum Source {
    File(PathBuf),
    /// Scene i of generator seed S, generated in memory.
    Generated(u64, u32),
}

impl Source {
    /// The file, or the name the generated scene's file would have (`generated/S/scene-0000.toml`).
    fn path(&self) -> PathBuf {
        match self {
            Source::File(f) => f.clone(),
            Source::Generated(seed, i) => PathBuf::from(format!("generated/{seed}"))
                .join(robot_sim::scene::generate::file_name(*i)),
        }
    }
}

fn scenario_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(p)
                .with_context(|| format!("unable to list {}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "toml"))
                .collect();
            v.sort();
            out.extend(v);
        } else if p.is_file() {
            out.push(p.clone());
        } else {
            anyhow::bail!(
                "unable to read scenario {} since it does not exist",
                p.display()
            );
        }
    }
    Ok(out)
}

fn stats(v: &[f64]) -> Stats {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let q = |f: f64| {
        if s.is_empty() {
            0.0
        } else {
            s[((s.len() as f64 - 1.0) * f).round() as usize]
        }
    };
    Stats {
        median: q(0.5),
        p99: q(0.99),
        mean: if s.is_empty() {
            0.0
        } else {
            s.iter().sum::<f64>() / s.len() as f64
        },
        max: s.last().copied().unwrap_or(0.0),
        n: s.len(),
    }
}

fn gray_mat(img: &render::GrayImage) -> Result<opencv::core::Mat> {
    Ok(image::gray_from_raw(
        &img.data,
        img.width as i32,
        img.height as i32,
        img.width as usize,
        image::RawFormat::Gray8,
        "rendered frame",
    )?)
}

/// The plan object that is the target: the one whose estimated outline (footprint, else table
/// box) lies mostly (≥ half its area) on the target's true polygon, with the largest overlap;
/// else the nearest table centroid within 4 cm. (A long object segmented only in part has its
/// estimated centroid far from the true one, but the plan is still for it.)
fn match_object(
    p: &GraspPlan,
    target_poly: &[[f64; 2]],
    target_centroid: [f64; 2],
) -> Option<usize> {
    let by_overlap = p
        .objects
        .iter()
        .filter_map(|o| {
            let est: Vec<[f64; 2]> = o
                .footprint_table_m
                .clone()
                .or_else(|| o.min_area_box_table_m.map(|b| b.to_vec()))?;
            let (area, inter) = diag::overlap(&est, target_poly, 0.001);
            (area > 0.0 && inter >= 0.5 * area).then_some((o.index, inter))
        })
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i);
    by_overlap.or_else(|| {
        p.objects
            .iter()
            .filter_map(|o| {
                o.centroid_table_m.map(|c| {
                    (
                        o.index,
                        (c[0] - target_centroid[0]).hypot(c[1] - target_centroid[1]),
                    )
                })
            })
            .filter(|(_, d)| *d < 0.04)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    })
}

fn centre_error(jp: &JudgeParams, objs: &[JudgeObject], target: usize, g: &Grasp) -> Option<f64> {
    let v = judge::check_nominal(jp, objs, target, g);
    let c = v.contacts_m?;
    let mid = [(c[0][0] + c[1][0]) / 2.0, (c[0][1] + c[1][1]) / 2.0];
    let a = [g.yaw_rad.cos(), g.yaw_rad.sin()];
    Some(((g.x_m - mid[0]) * a[0] + (g.y_m - mid[1]) * a[1]).abs())
}

/// The planner's predicted p_success for object `obj` of the plan: its best candidate's (0 without
/// one), `None` when the method predicts none.
fn predicted_p_of(p: &GraspPlan, obj: Option<usize>) -> Option<f64> {
    if p.method == Method::Thesis.name() {
        return None;
    }
    Some(
        obj.and_then(|i| p.objects.get(i))
            .and_then(|o| o.candidates.first())
            .and_then(|c| c.p_success)
            .unwrap_or(0.0),
    )
}

fn grasp_of(p: &GraspPlan, obj: usize) -> Option<(Grasp, String)> {
    let o = p.objects.get(obj)?;
    if !o.planned {
        return None;
    }
    let c = o.candidates.first()?;
    Some((
        Grasp {
            x_m: c.x_m,
            y_m: c.y_m,
            yaw_rad: c.yaw_rad,
            opening_m: c.opening_m,
        },
        c.source.to_string(),
    ))
}

/// Runs the evaluation.
pub fn run(a: &EvalArgs) -> Result<Report> {
    let t_all = Instant::now();
    let started = SystemTime::now();
    opencv::core::set_num_threads(1)?;
    let cfg = rt_config::Config::load(&a.config)?;
    let provenance = Provenance::new(started, Some(cfg.effective_sha256()));
    let params = Params::from_config(&cfg);
    let jp = JudgeParams::from_config(&cfg);
    let judge_trials = a.judge_trials.unwrap_or(cfg.judge.trials);
    let q = cfg.cell.start_q_rad;
    // the renderer's truth; the planner, the judge's table frame and the layouts use `cfg`
    let truth_cfg = match a.perturb {
        Some(seed) => robot_sim::truth::perturbed(&cfg, seed),
        None => cfg.clone(),
    };
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("unable to create {}", a.out.display()))?;
    robot_sim::truth::SimTruth::of(&truth_cfg, a.perturb).write(&a.out.join("sim-truth.json"))?;
    let cam_true = render::camera_pose_from_joints(&truth_cfg, &q);
    let layout_view = render::view_region(
        &render::RenderSetup::from_config(&cfg),
        &render::camera_pose_from_joints(&cfg, &q),
    );
    let baseline = params.grasp.stereo_baseline_m;
    let cam_true2 = cam_true * Isometry3::from(Translation3::new(baseline, 0.0, 0.0));
    let cam1 = planner_camera(&cfg, &q, 0.0)?;
    let cam2 = planner_camera(&cfg, &q, baseline)?;
    let view = layout_view;
    let mut files: Vec<Source> = scenario_files(&a.scenarios)?
        .into_iter()
        .map(Source::File)
        .collect();
    if let Some((seed, count)) = a.generated {
        files.extend((0..count).map(|i| Source::Generated(seed, i)));
    }
    let frames_dir = a.out.join("frames");
    let overlays_dir = a.out.join("overlays");
    if !a.no_images {
        std::fs::create_dir_all(&frames_dir)?;
        std::fs::create_dir_all(&overlays_dir)?;
    }
    std::fs::create_dir_all(&a.out)?;
    if !a.no_images {
        // every trial can be planned again with `planner grasp --camera-pose camera.json`
        for (name, shift) in [("camera.json", 0.0), ("camera2.json", baseline)] {
            let c = planner_camera_json(&cfg, &q, shift);
            std::fs::write(
                a.out.join(name),
                serde_json::to_string_pretty(&serde_json::json!({ "camera": c }))?,
            )?;
        }
    }
    let mut records: Vec<TrialRecord> = Vec::new();
    let mut skipped = Vec::new();
    let mut used = Vec::new();
    let n_files = files.len();
    for (fi, source) in files.iter().enumerate() {
        let file = source.path();
        let file = &file;
        let loaded = match source {
            Source::File(f) => render::load_scene(&cfg, f),
            Source::Generated(seed, i) => render::load_scene_text(
                &cfg,
                &robot_sim::scene::generate::scene_text(*seed, *i),
                file,
            ),
        };
        let base = match loaded {
            Ok(s) => s,
            Err(e) if e.is_dataset_missing() => {
                tracing::warn!("eval-grasp: skipped {}: {e}", file.display());
                skipped.push(file.display().to_string());
                continue;
            }
            // the generator's output is fixed by its seed (the held-out set by its hashes): a
            // scene the loader rejects is reported and left out, not a reason to stop
            Err(e) if matches!(source, Source::Generated(..)) => {
                tracing::warn!("eval-grasp: skipped invalid generated scene: {e}");
                skipped.push(format!("{} (invalid: {e})", file.display()));
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        let stem = file
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        used.push(file.display().to_string());
        for trial in 0..a.trials {
            let mut scene: Scene = base.clone();
            scene.seed = trial_seed(base.seed, trial);
            if scene.random_poses {
                for o in scene.objects.iter_mut() {
                    o.pose_given = false;
                }
                placement::place_random(&mut scene, Some(&view)).map_err(|e| {
                    anyhow::anyhow!("unable to place objects of {} since {e}", file.display())
                })?;
            }
            let opts = RenderOptions {
                frame_seed: u64::from(trial) + 1,
                ..Default::default()
            };
            let (img1, _truth) = render::render(&truth_cfg, &scene, &cam_true, &opts);
            let second = (a.method == Method::Improved && !a.mono)
                .then(|| render::render(&truth_cfg, &scene, &cam_true2, &opts).0);
            let g1 = gray_mat(&img1)?;
            let g2 = second.as_ref().map(gray_mat).transpose()?;
            let t0 = Instant::now();
            let p = plan::plan(
                &params,
                a.method,
                Frame {
                    gray: &g1,
                    camera: &cam1,
                },
                g2.as_ref().map(|g| Frame {
                    gray: g,
                    camera: &cam2,
                }),
            )?;
            let planning_ms = (Instant::now() - t0).as_secs_f64() * 1e3;
            let mono = (a.method == Method::Improved && !a.mono)
                .then(|| {
                    plan::plan(
                        &params,
                        a.method,
                        Frame {
                            gray: &g1,
                            camera: &cam1,
                        },
                        None,
                    )
                })
                .transpose()?;
            let tag = format!("{stem}-t{trial:02}");
            if !a.no_images {
                img1.write_png(&frames_dir.join(format!("{tag}.png")))?;
                if let Some(s) = &second {
                    s.write_png(&frames_dir.join(format!("{tag}-b.png")))?;
                }
                let mut mt = planner::vision::model::ModelTimings::default();
                let models = planner::vision::model::model_objects(&g1, &params.grasp, &mut mt)?;
                let contours: Vec<_> = models.into_iter().map(|m| m.contour).collect();
                let ov = overlay::draw(&g1, &p, &contours)?;
                overlay::write_png(&overlays_dir.join(format!("{tag}.png")), &ov)?;
                std::fs::write(
                    overlays_dir.join(format!("{tag}.json")),
                    serde_json::to_string_pretty(&p)?,
                )?;
            }
            let objs = judge::objects_from_scene(&scene);
            for (ti, obj) in scene.objects.iter().enumerate() {
                if !a.only.is_empty() && !a.only.contains(&obj.name) {
                    continue;
                }
                let truth_c = objs[ti].centroid();
                let seed = robust::derive_seed(cfg.judge.seed, scene.seed, &obj.name);
                // the oracle at this trial's pose: feasibility is decided per trial
                let (orc_p, feasible, orc_grasp) = {
                    let r = oracle::oracle(&jp, &objs, ti, judge_trials, seed);
                    (r.p_success, r.p_success >= 0.8, r.grasp)
                };
                let radius_px = {
                    let c3 = nalgebra::Point3::new(truth_c[0], truth_c[1], obj.height_m);
                    cam1.table_to_pixel(&c3)
                        .map(|(u, v)| (u - cam1.cx).hypot(v - cam1.cy))
                        .unwrap_or(0.0)
                };
                let matched = match_object(&p, &objs[ti].polygon_m, truth_c);
                let planned = matched.and_then(|i| grasp_of(&p, i));
                let (p_success, outcome, failure, centre_err) = match &planned {
                    Some((g, _)) => {
                        let r = robust::robust(&jp, &objs, ti, g, judge_trials, seed);
                        let v = judge::check_nominal(&jp, &objs, ti, g);
                        let fail = r
                            .failures
                            .iter()
                            .filter(|(_, n)| **n > 0)
                            .max_by_key(|(_, n)| **n)
                            .map(|(k, _)| k.clone());
                        (
                            r.p_success,
                            v.outcome.as_str().to_string(),
                            fail,
                            centre_error(&jp, &objs, ti, g),
                        )
                    }
                    None => (0.0, "NO_PLAN".to_string(), None, None),
                };
                let centre_error_mono_m = mono.as_ref().and_then(|m| {
                    let i = match_object(m, &objs[ti].polygon_m, truth_c)?;
                    let (g, _) = grasp_of(m, i)?;
                    centre_error(&jp, &objs, ti, &g)
                });
                let (height_source, height_m) = matched
                    .map(|i| {
                        (
                            Some(p.objects[i].height_source.to_string()),
                            p.objects[i].height_m,
                        )
                    })
                    .unwrap_or((None, None));
                let success = planned.is_some() && p_success >= 0.5;
                let est_poly: Option<Vec<[f64; 2]>> = matched.and_then(|i| {
                    let o = &p.objects[i];
                    o.footprint_table_m
                        .clone()
                        .or_else(|| o.min_area_box_table_m.map(|b| b.to_vec()))
                });
                let footprint_iou = est_poly
                    .as_deref()
                    .map(|f| diag::iou(f, &objs[ti].polygon_m, 0.0005));
                let footprint_shift_m = est_poly.as_deref().map(|f| {
                    let c = planner::grasp::geom::centroid(f);
                    [c[0] - truth_c[0], c[1] - truth_c[1]]
                });
                if !a.no_images {
                    let truth: Vec<Vec<[f64; 2]>> =
                        objs.iter().map(|o| o.polygon_m.clone()).collect();
                    let svg = diag::geom_svg(
                        &format!("{tag} {} ({}, p {:.2})", obj.name, outcome, p_success),
                        &truth,
                        ti,
                        est_poly.as_deref(),
                        planned.as_ref().map(|(g, _)| (g, &params.jaws)),
                    );
                    let safe: String = obj
                        .name
                        .chars()
                        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                        .collect();
                    plotkit::save(overlays_dir.join(format!("{tag}-{safe}-geom.svg")), &svg)?;
                }
                records.push(TrialRecord {
                    scenario: stem.clone(),
                    object: obj.name.clone(),
                    trial,
                    seed: scene.seed,
                    radius_px,
                    planned: planned.is_some(),
                    grasp: planned.as_ref().map(|(g, _)| *g),
                    source: planned.as_ref().map(|(_, s)| s.clone()),
                    p_success,
                    predicted_p: predicted_p_of(&p, matched),
                    success,
                    outcome,
                    failure: if success { None } else { failure },
                    oracle_p_success: orc_p,
                    oracle_feasible: feasible,
                    oracle_grasp: orc_grasp,
                    object_pose: [obj.pose.x_m, obj.pose.y_m, obj.pose.yaw_rad],
                    planning_ms,
                    centre_error_m: centre_err,
                    centre_error_mono_m,
                    height_source,
                    height_m,
                    true_height_m: obj.height_m,
                    footprint_iou,
                    footprint_shift_m,
                });
            }
        }
        let last: Vec<&TrialRecord> = records.iter().filter(|r| r.scenario == stem).collect();
        let s = last.iter().filter(|r| r.success).count();
        tracing::info!(
            "eval-grasp [{}/{}] {} ({}): {}/{} successes, {:.0} s elapsed",
            fi + 1,
            n_files,
            stem,
            a.method.name(),
            s,
            last.len(),
            t_all.elapsed().as_secs_f64()
        );
    }
    let report = summarise(
        a,
        provenance,
        judge_trials,
        used,
        skipped,
        records,
        t_all.elapsed().as_secs_f64(),
    );
    write_outputs(&a.out, &report)?;
    Ok(report)
}

fn summarise(
    a: &EvalArgs,
    provenance: Provenance,
    judge_trials: u32,
    scenarios: Vec<String>,
    skipped: Vec<String>,
    records: Vec<TrialRecord>,
    wall: f64,
) -> Report {
    let mut keys: Vec<(String, String)> = Vec::new();
    for r in &records {
        let k = (r.scenario.clone(), r.object.clone());
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    let mut objects = Vec::new();
    for (sc, name) in &keys {
        let rs: Vec<&TrialRecord> = records
            .iter()
            .filter(|r| &r.scenario == sc && &r.object == name)
            .collect();
        let n = rs.len() as u32;
        let succ = rs.iter().filter(|r| r.success).count() as u32;
        let no_plan = rs.iter().filter(|r| !r.planned).count() as u32;
        let feasible_trials = rs.iter().filter(|r| r.oracle_feasible).count() as u32;
        let feasible_successes =
            rs.iter().filter(|r| r.oracle_feasible && r.success).count() as u32;
        let feasible = feasible_trials * 2 > n;
        let mut outcomes: BTreeMap<String, u32> = robust::empty_failures();
        outcomes.insert("NO_PLAN".into(), 0);
        for r in &rs {
            if !r.success {
                let k = if !r.planned {
                    "NO_PLAN".to_string()
                } else {
                    r.failure.clone().unwrap_or_else(|| r.outcome.clone())
                };
                *outcomes.entry(k).or_insert(0) += 1;
            }
        }
        let mean = |f: &dyn Fn(&TrialRecord) -> f64| {
            rs.iter().map(|r| f(r)).sum::<f64>() / n.max(1) as f64
        };
        objects.push(ObjectSummary {
            name: name.clone(),
            scenario: sc.clone(),
            trials: n,
            successes: succ,
            failures: n - succ,
            no_plan,
            oracle_feasible: feasible,
            feasible_trials,
            feasible_successes,
            rejection_cases: n - feasible_trials,
            oracle_p_success: mean(&|r| r.oracle_p_success),
            p_success_mean: mean(&|r| r.p_success),
            regret_mean: mean(&|r| r.oracle_p_success - r.p_success),
            correct_rejections: rs
                .iter()
                .filter(|r| !r.planned && !r.oracle_feasible)
                .count() as u32,
            outcomes,
            ci95: robust::wilson95(succ, n),
        });
    }
    let feas: Vec<&TrialRecord> = records.iter().filter(|r| r.oracle_feasible).collect();
    let fs = feas.iter().filter(|r| r.success).count() as u32;
    let infeas: Vec<&TrialRecord> = records.iter().filter(|r| !r.oracle_feasible).collect();
    let min_rate = objects
        .iter()
        .filter(|o| o.oracle_feasible)
        .map(|o| o.feasible_successes as f64 / o.feasible_trials.max(1) as f64)
        .min_by(f64::total_cmp);
    let mut failure_outcomes: BTreeMap<String, u32> = BTreeMap::new();
    for o in &objects {
        for (k, n) in &o.outcomes {
            if *n > 0 {
                *failure_outcomes.entry(k.clone()).or_insert(0) += n;
            }
        }
    }
    let pairs: Vec<(f64, bool)> = records
        .iter()
        .filter_map(|r| r.predicted_p.map(|p| (p, r.success)))
        .collect();
    let border_r = 200.0;
    let mean_mm =
        |v: Vec<f64>| (!v.is_empty()).then(|| 1e3 * v.iter().sum::<f64>() / v.len() as f64);
    let border: Vec<&TrialRecord> = records.iter().filter(|r| r.radius_px > border_r).collect();
    let centre: Vec<&TrialRecord> = records.iter().filter(|r| r.radius_px <= border_r).collect();
    let bs = BorderStudy {
        border_radius_px: border_r,
        border_trials: border.len(),
        centre_trials: centre.len(),
        border_error_mm_mean: mean_mm(border.iter().filter_map(|r| r.centre_error_m).collect()),
        border_error_mono_mm_mean: mean_mm(
            border
                .iter()
                .filter_map(|r| r.centre_error_mono_m)
                .collect(),
        ),
        centre_error_mm_mean: mean_mm(centre.iter().filter_map(|r| r.centre_error_m).collect()),
        centre_error_mono_mm_mean: mean_mm(
            centre
                .iter()
                .filter_map(|r| r.centre_error_mono_m)
                .collect(),
        ),
    };
    let pm: Vec<f64> = records
        .iter()
        .filter(|r| {
            r.object
                == records
                    .iter()
                    .find(|q| q.scenario == r.scenario)
                    .map(|q| q.object.clone())
                    .unwrap_or_default()
        })
        .map(|r| r.planning_ms)
        .collect();
    Report {
        schema: SCHEMA,
        provenance,
        method: a.method.name(),
        trials_per_object: a.trials,
        judge_trials,
        scenarios,
        skipped,
        objects,
        summary: Summary {
            success_rate_feasible: if feas.is_empty() {
                0.0
            } else {
                fs as f64 / feas.len() as f64
            },
            feasible_trials: feas.len() as u32,
            feasible_successes: fs,
            min_feasible_object_rate: min_rate,
            correct_rejections: infeas.iter().filter(|r| !r.planned).count() as u32,
            rejection_cases: infeas.len() as u32,
            failure_outcomes,
            calibration: calibration(&pairs),
            planning_ms: stats(&pm),
            border: bs,
            wall_time_s: wall,
        },
        trials: records,
    }
}

fn write_outputs(out: &Path, r: &Report) -> Result<()> {
    std::fs::write(out.join("report.json"), serde_json::to_string_pretty(r)?)?;
    let mut md = String::new();
    use std::fmt::Write;
    let s = &r.summary;
    writeln!(md, "# Grasp evaluation — method `{}`\n", r.method)?;
    writeln!(
        md,
        "{} trials per object, robust judge with {} Monte-Carlo trials; success = robust p_success ≥ 0.5; a trial is feasible when the oracle's robust p_success at that trial's pose is ≥ 0.8 (an object is marked feasible when most of its trials are).\n",
        r.trials_per_object, r.judge_trials
    )?;
    writeln!(md, "{}\n", r.provenance.markdown_line())?;
    writeln!(
        md,
        "| object | successes / failures | no plan | p_success mean | oracle p | feasible (trials) | successes on feasible trials | regret | correct rejections / cases | failure outcomes |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|---|---|")?;
    for o in &r.objects {
        let fails: Vec<String> = o
            .outcomes
            .iter()
            .filter(|(_, n)| **n > 0)
            .map(|(k, n)| format!("{k} {n}"))
            .collect();
        writeln!(
            md,
            "| {} | {}/{} | {} | {:.2} | {:.2} | {} ({}/{}) | {}/{} | {:.2} | {}/{} | {} |",
            o.name,
            o.successes,
            o.failures,
            o.no_plan,
            o.p_success_mean,
            o.oracle_p_success,
            if o.oracle_feasible { "yes" } else { "no" },
            o.feasible_trials,
            o.trials,
            o.feasible_successes,
            o.feasible_trials,
            o.regret_mean,
            o.correct_rejections,
            o.rejection_cases,
            fails.join(", ")
        )?;
    }
    writeln!(md)?;
    writeln!(
        md,
        "**success_rate_feasible** = {:.3} ({}/{} trials); lowest feasible object: {}; correct rejections {}/{}.\n",
        s.success_rate_feasible,
        s.feasible_successes,
        s.feasible_trials,
        s.min_feasible_object_rate
            .map(|v| format!("{v:.2}"))
            .unwrap_or("–".into()),
        s.correct_rejections,
        s.rejection_cases
    )?;
    let fails: Vec<String> = s
        .failure_outcomes
        .iter()
        .map(|(k, n)| format!("{k} {n}"))
        .collect();
    writeln!(md, "Failures by outcome: {}.\n", fails.join(", "))?;
    match &s.calibration {
        Some(c) => {
            writeln!(
                md,
                "**Brier score** = {:.3} over {} trials (predicted p_success vs judged success).\n",
                c.brier, c.trials
            )?;
            writeln!(
                md,
                "| predicted p | trials | mean predicted | judged success rate |"
            )?;
            writeln!(md, "|---|---|---|---|")?;
            for b in &c.reliability {
                writeln!(
                    md,
                    "| {:.1}–{:.1} | {} | {:.2} | {:.2} |",
                    b.lo, b.hi, b.trials, b.mean_predicted, b.judged_success_rate
                )?;
            }
            writeln!(md)?;
        }
        None => writeln!(md, "The method predicts no p_success (no Brier score).\n")?,
    }
    writeln!(
        md,
        "Planning time (single-threaded, image in → GraspPlan out, {} frames): median {:.2} ms, p99 {:.2} ms, mean {:.2} ms, max {:.2} ms.\n",
        s.planning_ms.n,
        s.planning_ms.median,
        s.planning_ms.p99,
        s.planning_ms.mean,
        s.planning_ms.max
    )?;
    let f = |v: Option<f64>| v.map(|x| format!("{x:.1} mm")).unwrap_or("–".into());
    writeln!(
        md,
        "Grasp-centre error along the closing direction: border (centroid > {:.0} px from the principal point, {} trials) {} with the method's height, {} without the second frame; centre ({} trials) {} / {}.\n",
        s.border.border_radius_px,
        s.border.border_trials,
        f(s.border.border_error_mm_mean),
        f(s.border.border_error_mono_mm_mean),
        s.border.centre_trials,
        f(s.border.centre_error_mm_mean),
        f(s.border.centre_error_mono_mm_mean)
    )?;
    writeln!(
        md,
        "Wall time {:.0} s. Frames in `frames/`, overlays in `overlays/`, chart `successes.svg`.",
        s.wall_time_s
    )?;
    if out.join("camera.json").exists() {
        writeln!(
            md,
            "\nTo plan trial T of scenario S again: `planner grasp --image frames/S-tTT.png \
             --camera-pose camera.json{} --method {} --out DIR`; its true object poses are the \
             trials' `object_pose` in `report.json` (for `robot-sim judge`).",
            if out.join("camera2.json").exists() && r.method == "improved" {
                " --image2 frames/S-tTT-b.png --camera-pose2 camera2.json"
            } else {
                ""
            },
            r.method
        )?;
    }
    if !r.skipped.is_empty() {
        writeln!(
            md,
            "\nSkipped (dataset missing or invalid): {}",
            r.skipped.join(", ")
        )?;
    }
    std::fs::write(out.join("report.md"), md)?;
    let cats: Vec<String> = r.objects.iter().map(|o| o.name.clone()).collect();
    let svg = plotkit::BarChart::new(
        &format!("grasp successes per object ({})", r.method),
        "share of trials",
        cats,
    )
    .series(
        "success",
        r.objects
            .iter()
            .map(|o| o.successes as f64 / o.trials.max(1) as f64)
            .collect(),
    )
    .series(
        "oracle p_success",
        r.objects.iter().map(|o| o.oracle_p_success).collect(),
    )
    .y_range(0.0, 1.0)
    .to_svg();
    plotkit::save(out.join("successes.svg"), &svg)?;
    Ok(())
}

/// Runs `tidyarm-sim eval-grasp` and prints the summary JSON.
pub fn run_cli(a: &EvalArgs) -> Result<()> {
    let r = run(a)?;
    println!(
        "{}",
        serde_json::to_string_pretty(&serde_json::json!({
            "method": r.method,
            "objects": r.objects,
            "summary": r.summary,
        }))?
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brier_and_reliability_of_predictions() {
        // a perfect forecaster scores 0, a confident wrong one 1
        assert_eq!(
            calibration(&[(1.0, true), (0.0, false)]).unwrap().brier,
            0.0
        );
        assert_eq!(
            calibration(&[(1.0, false), (0.0, true)]).unwrap().brier,
            1.0
        );
        assert!(calibration(&[]).is_none());
        let pairs = [
            (0.05, false),
            (0.95, true),
            (0.95, false),
            (1.0, true),
            (0.55, true),
        ];
        let c = calibration(&pairs).unwrap();
        let expect =
            (0.05f64.powi(2) + 0.05f64.powi(2) + 0.95f64.powi(2) + 0.0 + 0.45f64.powi(2)) / 5.0;
        assert!((c.brier - expect).abs() < 1e-12, "{}", c.brier);
        assert_eq!(c.reliability.len(), 10);
        assert_eq!(c.reliability[0].trials, 1);
        assert_eq!(c.reliability[5].trials, 1);
        // the last decile holds p = 1
        let top = &c.reliability[9];
        assert_eq!(top.trials, 3);
        assert!((top.judged_success_rate - 2.0 / 3.0).abs() < 1e-12);
        assert!((top.mean_predicted - (0.95 + 0.95 + 1.0) / 3.0).abs() < 1e-12);
        assert_eq!(c.reliability.iter().map(|b| b.trials).sum::<usize>(), 5);
    }
}
