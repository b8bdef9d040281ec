//! `tidyarm-sim bench-grasp`: single-threaded (`opencv::core::set_num_threads(1)`) modelling +
//! planning time per 640×480 frame for both methods, median and p99, on rendered scenes with 1
//! and 6 objects; the same through a `planner serve` round trip over iceoryx2; and, beside it,
//! a straightforward Python + OpenCV implementation of the thesis pipeline on the same frames
//! (`harness/bench/thesis_pipeline.py`).

use anyhow::{Context, Result};
use nalgebra::{Isometry3, Translation3};
use planner::grasp::plan::{self, Frame, Method, Params};
use planner::serve::{ServeOptions, run_grasp_server};
use planner::vision::camera::{Camera, CameraJson, planner_camera};
use planner::vision::image;
use robot_sim::render::{self, RenderOptions};
use robot_sim::scene::placement;
use serde::Serialize;
use shared_types::frame::{
    FRAME_POSE_VALID, FrameHeader, PixelFormat, frame_publisher, open_camera_frame,
};
use shared_types::grasp::*;
use shared_types::provenance::{Provenance, stamp};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime};

/// Arguments of `tidyarm-sim bench-grasp`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    #[arg(long, default_value = "config/tidyarm.toml")]
    pub config: PathBuf,
    /// Scenario of the 1-object scene.
    #[arg(long, default_value = "scenarios/thesis/black-block.toml")]
    pub one: PathBuf,
    /// Scenario whose first 6 objects form the 6-object scene.
    #[arg(long, default_value = "scenarios/thesis/prototype-run.toml")]
    pub six: PathBuf,
    /// Frames per scene (new random poses).
    #[arg(long, default_value_t = 20)]
    pub frames: u32,
    /// Timed repetitions per frame.
    #[arg(long, default_value_t = 10)]
    pub repeat: u32,
    /// Skip the iceoryx2 round trip.
    #[arg(long)]
    pub no_serve: bool,
    /// Skip the Python comparison.
    #[arg(long)]
    pub no_python: bool,
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    pub scene: String,
    pub method: String,
    pub median_ms: f64,
    pub p99_ms: f64,
    pub mean_ms: f64,
    pub n: usize,
}

fn timing(scene: &str, method: &str, mut v: Vec<f64>) -> Timing {
    v.sort_by(f64::total_cmp);
    let q = |f: f64| {
        if v.is_empty() {
            0.0
        } else {
            v[((v.len() as f64 - 1.0) * f).round() as usize]
        }
    };
    Timing {
        scene: scene.into(),
        method: method.into(),
        median_ms: q(0.5),
        p99_ms: q(0.99),
        mean_ms: v.iter().sum::<f64>() / v.len().max(1) as f64,
        n: v.len(),
    }
}

#[derive(Serialize)]
struct IndexFrame {
    scene: String,
    file: String,
    objects: usize,
}

#[derive(Serialize)]
struct Index {
    camera: CameraJson,
    #[serde(rename = "T_base_table")]
    t_base_table: [f64; 16],
    width: u32,
    height: u32,
    max_opening_m: f64,
    pad_width_m: f64,
    min_pair_distance_m: f64,
    parallel_tol_deg: f64,
    threshold_block_px: u32,
    threshold_offset: f64,
    close_kernel_px: u32,
    min_object_area_px: f64,
    max_object_area_frac: f64,
    border_margin_px: f64,
    hough: [[f64; 5]; 2],
    frames: Vec<IndexFrame>,
}

struct Scene {
    name: &'static str,
    objects: usize,
    frames: Vec<(opencv::core::Mat, opencv::core::Mat, Vec<u8>)>,
}

/// `"schema"` of bench.json.
pub const SCHEMA: &str = "tidyarm.bench-grasp/1";

/// Runs the benchmark; writes bench.json and bench.md and prints the JSON summary.
pub fn run(a: &BenchArgs) -> Result<()> {
    let started = SystemTime::now();
    opencv::core::set_num_threads(1)?;
    let cfg = rt_config::Config::load(&a.config)?;
    let provenance = Provenance::new(started, Some(cfg.effective_sha256()));
    let params = Params::from_config(&cfg);
    let q = cfg.cell.start_q_rad;
    let cam_true = render::camera_pose_from_joints(&cfg, &q);
    let baseline = params.grasp.stereo_baseline_m;
    let cam_true2 = cam_true * Isometry3::from(Translation3::new(baseline, 0.0, 0.0));
    let cam1 = planner_camera(&cfg, &q, 0.0)?;
    let cam2 = planner_camera(&cfg, &q, baseline)?;
    let setup = render::RenderSetup::from_config(&cfg);
    let view = render::view_region(&setup, &cam_true);
    let frames_dir = a.out.join("frames");
    std::fs::create_dir_all(&frames_dir)?;
    let mut scenes = Vec::new();
    let mut index_frames = Vec::new();
    for (name, path, n_obj) in [("1 object", &a.one, 1usize), ("6 objects", &a.six, 6usize)] {
        let mut base = render::load_scene(&cfg, path)
            .with_context(|| format!("scenario {}", path.display()))?;
        base.objects.truncate(n_obj);
        let mut frames = Vec::new();
        for i in 0..a.frames {
            let mut s = base.clone();
            s.seed = base.seed.wrapping_add(1000 + u64::from(i));
            for o in s.objects.iter_mut() {
                o.pose_given = false;
            }
            placement::place_random(&mut s, Some(&view)).map_err(|e| anyhow::anyhow!("{e}"))?;
            let opts = RenderOptions {
                frame_seed: u64::from(i) + 1,
                ..Default::default()
            };
            let (img, _) = render::render(&cfg, &s, &cam_true, &opts);
            let (img2, _) = render::render(&cfg, &s, &cam_true2, &opts);
            let file = format!("{}-{i:02}.png", name.replace(' ', "_"));
            img.write_png(&frames_dir.join(&file))?;
            index_frames.push(IndexFrame {
                scene: name.into(),
                file,
                objects: n_obj,
            });
            let g1 = image::gray_from_raw(
                &img.data,
                img.width as i32,
                img.height as i32,
                img.width as usize,
                image::RawFormat::Gray8,
                "frame",
            )?;
            let g2 = image::gray_from_raw(
                &img2.data,
                img2.width as i32,
                img2.height as i32,
                img2.width as usize,
                image::RawFormat::Gray8,
                "frame",
            )?;
            frames.push((g1, g2, img.data.clone()));
        }
        tracing::info!("bench-grasp: rendered {} frames of {name}", a.frames);
        scenes.push(Scene {
            name,
            objects: n_obj,
            frames,
        });
    }
    let j = &params.grasp;
    let hp = |h: &rt_config::HoughParams| {
        [
            h.rho_px,
            h.theta_deg,
            h.threshold as f64,
            h.min_line_length_px,
            h.max_line_gap_px,
        ]
    };
    let index = Index {
        camera: CameraJson {
            fx: cam1.fx,
            fy: cam1.fy,
            cx: cam1.cx,
            cy: cam1.cy,
            dist: cam1.dist,
            t_base_camera: CameraJson::matrix_of(&cam1.t_base_camera),
        },
        t_base_table: CameraJson::matrix_of(&cam1.t_base_table),
        width: 640,
        height: 480,
        max_opening_m: params.jaws.max_opening_m,
        pad_width_m: params.jaws.pad_width_m,
        min_pair_distance_m: j.min_pair_distance_m,
        parallel_tol_deg: j.parallel_tol_deg,
        threshold_block_px: j.threshold_block_px,
        threshold_offset: j.threshold_offset,
        close_kernel_px: j.close_kernel_px,
        min_object_area_px: j.min_object_area_px,
        max_object_area_frac: j.max_object_area_frac,
        border_margin_px: j.border_margin_px,
        hough: [hp(&j.hough_small), hp(&j.hough_large)],
        frames: index_frames,
    };
    let index_path = frames_dir.join("index.json");
    std::fs::write(&index_path, serde_json::to_string_pretty(&index)?)?;

    // in-process timings
    let mut results = Vec::new();
    let mut stages = Vec::new();
    let mut thesis_selected: Vec<Option<[f64; 3]>> = Vec::new();
    for sc in &scenes {
        for (label, method, stereo) in [
            ("thesis", Method::Thesis, false),
            ("improved (one frame)", Method::Improved, false),
            ("improved (two frames)", Method::Improved, true),
        ] {
            let mut v = Vec::new();
            let mut st = StageSums::default();
            for (g1, g2, _) in &sc.frames {
                for r in 0..a.repeat {
                    let f2 = stereo.then_some(Frame {
                        gray: g2,
                        camera: &cam2,
                    });
                    let t0 = Instant::now();
                    let p = plan::plan(
                        &params,
                        method,
                        Frame {
                            gray: g1,
                            camera: &cam1,
                        },
                        f2,
                    )?;
                    v.push(t0.elapsed().as_secs_f64() * 1e3);
                    st.add(&p.timings_ms);
                    if r == 0 && method == Method::Thesis {
                        thesis_selected
                            .push(p.selected.as_ref().map(|s| [s.x_m, s.y_m, s.yaw_rad]));
                    }
                }
            }
            let t = timing(sc.name, label, v);
            tracing::info!(
                "bench-grasp: {} {}: median {:.2} ms, p99 {:.2} ms",
                t.scene,
                t.method,
                t.median_ms,
                t.p99_ms
            );
            stages.push(st.summary(sc.name, label));
            results.push(t);
        }
    }

    // iceoryx2 round trip
    let mut serve_results = Vec::new();
    if !a.no_serve {
        serve_results = serve_round_trips(&cfg, &scenes, &cam1, a.repeat)?;
    }

    // Python + OpenCV
    let mut python = serde_json::Value::Null;
    if !a.no_python {
        let mut script = cfg.repo_root().join("harness/bench/thesis_pipeline.py");
        if !script.exists() {
            script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("bench/thesis_pipeline.py");
        }
        let out = std::process::Command::new("python3")
            .arg(&script)
            .arg(&index_path)
            .arg("--repeat")
            .arg(a.repeat.to_string())
            .output();
        match out {
            Ok(o) if o.status.success() => {
                python = serde_json::from_slice(&o.stdout)
                    .context("unable to parse the Python benchmark's JSON")?;
            }
            Ok(o) => tracing::warn!(
                "bench-grasp: Python benchmark failed: {}",
                String::from_utf8_lossy(&o.stderr)
            ),
            Err(e) => tracing::warn!("bench-grasp: unable to run python3 since {e}"),
        }
    }
    // agreement between the Rust and Python thesis pipelines
    let mut agree = serde_json::Value::Null;
    if let Some(sel) = python.get("selected").and_then(|s| s.as_array()) {
        let mut same = 0;
        let mut n = 0;
        for (r, p) in thesis_selected.iter().zip(sel) {
            n += 1;
            let pv: Option<[f64; 3]> = serde_json::from_value(p.clone()).ok().flatten();
            match (r, pv) {
                (None, None) => same += 1,
                (Some(a), Some(b)) if (a[0] - b[0]).hypot(a[1] - b[1]) < 0.002 => same += 1,
                _ => {}
            }
        }
        agree = serde_json::json!({"frames": n, "same_selection_within_2mm": same});
    }
    let mut summary = serde_json::json!({
        "threads": 1,
        "frames_per_scene": a.frames,
        "repeat": a.repeat,
        "in_process": results,
        "in_process_stages": stages,
        "serve_round_trip": serve_results,
        "python_opencv_thesis": python,
        "rust_vs_python_thesis_agreement": agree,
    });
    stamp(&mut summary, SCHEMA, &provenance);
    let text = serde_json::to_string_pretty(&summary)?;
    std::fs::write(a.out.join("bench.json"), &text)?;
    write_md(a, &summary, &provenance)?;
    println!("{text}");
    Ok(())
}

/// Sums of the per-stage timings of many plans.
#[derive(Default)]
struct StageSums {
    n: usize,
    sums: [f64; STAGES.len()],
    total: f64,
}

/// The stages of `GraspPlan::timings_ms` in pipeline order.
const STAGES: [&str; 8] = [
    "threshold",
    "close",
    "contours",
    "boxes",
    "height",
    "hough",
    "pairing",
    "scoring",
];

impl StageSums {
    fn add(&mut self, t: &plan::Timings) {
        let v = [
            t.threshold_ms,
            t.close_ms,
            t.contours_ms,
            t.boxes_ms,
            t.height_ms,
            t.hough_ms,
            t.pairing_ms,
            t.scoring_ms,
        ];
        for (s, x) in self.sums.iter_mut().zip(v) {
            *s += x;
        }
        self.total += t.total_ms;
        self.n += 1;
    }

    /// Mean ms and share of the total per stage; `other` is the time outside the named stages.
    fn summary(&self, scene: &str, method: &str) -> serde_json::Value {
        let n = self.n.max(1) as f64;
        let tot = self.total.max(1e-12);
        let mut m = serde_json::Map::new();
        let mut named = 0.0;
        for (k, s) in STAGES.iter().zip(self.sums) {
            named += s;
            m.insert(
                (*k).into(),
                serde_json::json!({"mean_ms": s / n, "fraction": s / tot}),
            );
        }
        let other = (self.total - named).max(0.0);
        m.insert(
            "other".into(),
            serde_json::json!({"mean_ms": other / n, "fraction": other / tot}),
        );
        serde_json::json!({"scene": scene, "method": method, "mean_total_ms": self.total / n, "stages": m})
    }
}

fn write_md(a: &BenchArgs, s: &serde_json::Value, provenance: &Provenance) -> Result<()> {
    use std::fmt::Write;
    let mut md = String::new();
    writeln!(
        md,
        "# Grasp planning benchmark (single-threaded, 640×480)\n"
    )?;
    writeln!(md, "{}\n", provenance.markdown_line())?;
    writeln!(
        md,
        "| scene | method | median ms | p99 ms | mean ms | n |\n|---|---|---|---|---|---|"
    )?;
    // (timing, method label as in the table, label in the chart)
    let mut rows: Vec<(&serde_json::Value, String, String)> = Vec::new();
    for key in ["in_process", "serve_round_trip"] {
        for t in s[key].as_array().into_iter().flatten() {
            let m = if key == "serve_round_trip" {
                format!("{} via planner serve", t["method"].as_str().unwrap_or(""))
            } else {
                t["method"].as_str().unwrap_or("").to_string()
            };
            rows.push((t, m.clone(), m));
        }
    }
    for t in s["python_opencv_thesis"]["timings"]
        .as_array()
        .into_iter()
        .flatten()
    {
        rows.push((t, "thesis, Python + OpenCV".into(), "python thesis".into()));
    }
    let mut cats = Vec::new();
    let mut med = Vec::new();
    for (t, table_label, chart_label) in rows {
        let scene = t["scene"].as_str().unwrap_or("");
        writeln!(
            md,
            "| {scene} | {table_label} | {:.2} | {:.2} | {:.2} | {} |",
            t["median_ms"].as_f64().unwrap_or(0.0),
            t["p99_ms"].as_f64().unwrap_or(0.0),
            t["mean_ms"].as_f64().unwrap_or(0.0),
            t["n"]
        )?;
        cats.push(format!("{scene} / {chart_label}"));
        med.push(t["median_ms"].as_f64().unwrap_or(0.0));
    }
    // share of the time per stage
    let cols = [
        "threshold",
        "close",
        "contours",
        "boxes",
        "height",
        "hough",
        "pairing",
        "scoring",
        "other",
    ];
    writeln!(
        md,
        "\n## Share of the time per stage (mean ms in brackets)\n\n| scene | method | mean ms | {} |\n|---|---|---|{}",
        cols.join(" | "),
        "---|".repeat(cols.len())
    )?;
    let py_stages = s["python_opencv_thesis"]["stages"].as_array().cloned();
    let rows = s["in_process_stages"]
        .as_array()
        .cloned()
        .into_iter()
        .flatten()
        .chain(py_stages.into_iter().flatten());
    for r in rows {
        let mut line = format!(
            "| {} | {} | {:.2} |",
            r["scene"].as_str().unwrap_or(""),
            r["method"].as_str().unwrap_or(""),
            r["mean_total_ms"].as_f64().unwrap_or(0.0)
        );
        for c in cols {
            let st = &r["stages"][c];
            match st["fraction"].as_f64() {
                Some(f) => write!(
                    line,
                    " {:.0}% ({:.2}) |",
                    100.0 * f,
                    st["mean_ms"].as_f64().unwrap_or(0.0)
                )?,
                None => line.push_str(" – |"),
            }
        }
        writeln!(md, "{line}")?;
    }
    writeln!(
        md,
        "\nThesis (C++/OpenCV, Core2 Q9450, whole-image box): 26.5 ms mean. Agreement Rust vs Python thesis selections: {}.",
        s["rust_vs_python_thesis_agreement"]
    )?;
    std::fs::write(a.out.join("bench.md"), md)?;
    let svg = plotkit::BarChart::new("median planning time per frame", "ms", cats)
        .series("median", med)
        .to_svg();
    plotkit::save(a.out.join("bench.svg"), &svg)?;
    Ok(())
}

fn serve_round_trips(
    cfg: &rt_config::Config,
    scenes: &[Scene],
    cam: &Camera,
    repeat: u32,
) -> Result<Vec<Timing>> {
    let setup = shared_types::ipc::IpcSetup::new(&format!("tidyarm_bench_{}_", std::process::id()));
    let ice = setup.config()?;
    let stop = Arc::new(AtomicBool::new(false));
    let keep = 64usize;
    let server = {
        let (ice, cfg, stop) = (ice.clone(), cfg.clone(), stop.clone());
        std::thread::spawn(move || {
            run_grasp_server(
                &ice,
                &cfg,
                ServeOptions {
                    keep,
                    default_method: Method::Thesis,
                    overlay_dir: None,
                },
                &stop,
            )
        })
    };
    let result = (|| -> Result<Vec<Timing>> {
        let node = shared_types::ipc::create_node(&ice, "bench-client")?;
        let frames = open_camera_frame(&node)?;
        let publisher = frame_publisher(&frames)?;
        let svc = open_planner_grasp(&node)?;
        let client = svc
            .client_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("client: {e:?}"))?;
        let t_base_camera = CameraJson::matrix_of(&cam.t_base_camera);
        // frames published before the server's subscriber exists are lost: wait until it answers
        // (it creates its subscriber before its request port)
        let up_deadline = Instant::now() + Duration::from_secs(10);
        'up: loop {
            let pending = client
                .send_copy(GraspRequest {
                    request_id: 1,
                    frame_seq: u64::MAX,
                    method: GRASP_METHOD_THESIS,
                    ..Default::default()
                })
                .map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_millis(50) {
                if pending
                    .receive()
                    .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
                    .is_some()
                {
                    break 'up;
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            anyhow::ensure!(
                Instant::now() < up_deadline,
                "the planner/grasp server did not answer within 10 s"
            );
        }
        let mut out = Vec::new();
        let mut seq = 0u64;
        for sc in scenes {
            // publish this scene's frames, wait until the server holds the last one
            let first = seq + 1;
            for (_, _, data) in &sc.frames {
                seq += 1;
                let mut h = FrameHeader::new(seq, 640, 480, PixelFormat::Gray8);
                h.flags = FRAME_POSE_VALID;
                h.t_base_camera = t_base_camera;
                let mut s = publisher
                    .loan_slice_uninit(data.len())
                    .map_err(|e| anyhow::anyhow!("loan: {e:?}"))?;
                *s.user_header_mut() = h;
                s.write_from_slice(data)
                    .send()
                    .map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
                std::thread::sleep(Duration::from_millis(3));
            }
            for (label, code) in [
                ("thesis", GRASP_METHOD_THESIS),
                ("improved (one frame)", GRASP_METHOD_IMPROVED),
            ] {
                let mut v = Vec::new();
                for s in first..=seq {
                    for r in 0..repeat.min(5) {
                        let req = GraspRequest {
                            request_id: s * 100 + u64::from(r),
                            frame_seq: s,
                            method: code,
                            ..Default::default()
                        };
                        let deadline = Instant::now() + Duration::from_secs(10);
                        loop {
                            let t0 = Instant::now();
                            let pending = client
                                .send_copy(req)
                                .map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
                            // a request sent before the server is up is never answered: resend
                            let resp = loop {
                                if let Some(r) = pending
                                    .receive()
                                    .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
                                {
                                    break Some(*r.payload());
                                }
                                anyhow::ensure!(
                                    Instant::now() < deadline,
                                    "no planner/grasp answer within 10 s"
                                );
                                if t0.elapsed() > Duration::from_millis(500) {
                                    break None;
                                }
                                // yield, not spin: on 2 shared cores a spinning client starves the server
                                std::thread::yield_now();
                            };
                            let Some(resp) = resp else { continue };
                            if resp.status() == Some(GraspStatus::FrameGone) {
                                anyhow::ensure!(
                                    Instant::now() < deadline,
                                    "frame {s} never arrived"
                                );
                                std::thread::sleep(Duration::from_millis(5));
                                continue;
                            }
                            v.push(t0.elapsed().as_secs_f64() * 1e3);
                            break;
                        }
                    }
                }
                let t = timing(sc.name, label, v);
                tracing::info!(
                    "bench-grasp: serve {} {}: median {:.2} ms, p99 {:.2} ms",
                    t.scene,
                    t.method,
                    t.median_ms,
                    t.p99_ms
                );
                out.push(t);
            }
            let _ = sc.objects;
        }
        Ok(out)
    })();
    stop.store(true, Ordering::Relaxed);
    server
        .join()
        .map_err(|_| anyhow::anyhow!("server thread panicked"))??;
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One frame per scene, no serve round trip, no Python: bench.json keeps its keys and
    /// carries the schema and the provenance; bench.md shows it.
    #[test]
    fn bench_json_carries_schema_and_provenance() {
        let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
        let out = std::env::temp_dir().join(format!("tidyarm-bench-grasp-{}", std::process::id()));
        let a = BenchArgs {
            config: repo.join("config/tidyarm.toml"),
            one: repo.join("scenarios/thesis/black-block.toml"),
            six: repo.join("scenarios/thesis/prototype-run.toml"),
            frames: 1,
            repeat: 1,
            no_serve: true,
            no_python: true,
            out: out.clone(),
        };
        run(&a).expect("the benchmark runs");
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap())
                .unwrap();
        let md = std::fs::read_to_string(out.join("bench.md")).unwrap();
        let _ = std::fs::remove_dir_all(&out);
        let p = shared_types::provenance::check_report(&json, SCHEMA)
            .unwrap_or_else(|e| panic!("bench.json: {e}"));
        let cfg = rt_config::Config::load(&a.config).unwrap();
        assert_eq!(p.config_sha256, Some(cfg.effective_sha256()));
        assert_eq!(json["in_process"].as_array().unwrap().len(), 6);
        assert_eq!(json["threads"], 1);
        assert!(
            md.lines().any(|l| l.starts_with("Provenance: tidyarm ")),
            "{md}"
        );
    }
}
