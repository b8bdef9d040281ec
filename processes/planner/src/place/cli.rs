//! CLI handlers: `planner place`, `planner place-bench`, `planner br-instance`.

use std::path::PathBuf;

use anyhow::{Context as _, bail};

use super::bench::{self, GripMode, Mode, Setting, Spec};
use super::br;
use super::geom::Axis;
use super::method::Method;
use super::model::check_side;
pub use super::packer::EPS_M;
use super::packer::{Clearance, Grip, Packer, PackerConfig, StreamBox, fill_stream};

#[derive(clap::Args, Debug, Clone)]
pub struct PlaceArgs {
    /// tidyarm config (tray, jaw thickness, method defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Tray floor size `WxH` in metres (default: `[cell.tray] size_m`).
    #[arg(long)]
    pub tray_m: Option<String>,
    /// Jaw thickness g in metres (default: `[gripper] finger_thickness_m`).
    #[arg(long)]
    pub jaw_m: Option<f64>,
    /// The clearance model (default: `[place] clearance`).
    #[arg(long, value_enum)]
    pub clearance: Option<Clearance>,
    /// The tray rim needs jaw clearance (default: `[cell.tray] rim`).
    #[arg(long)]
    pub tray_rim: bool,
    /// Placement method (`best` = the recommended one for the mode; default: `[place] method`).
    #[arg(long)]
    pub method: Option<String>,
    /// `skip`: a box that fits nowhere is reported and the stream continues; `stop`: the fill
    /// ends there (the benchmark's two fill semantics).
    #[arg(long, value_enum, default_value = "skip")]
    pub mode: Mode,
    /// JSON list in arrival order of `{"w_m", "h_m", "grip_axis": "x"|"y"}`.
    #[arg(long)]
    pub boxes: PathBuf,
    /// Print the result as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

const BOXES_FORMAT: &str = r#"a list of {"w_m", "h_m", "grip_axis": "x"|"y"}"#;

#[derive(serde::Deserialize, Debug, Clone, Copy)]
#[serde(deny_unknown_fields)]
pub struct BoxIn {
    pub w_m: f64,
    pub h_m: f64,
    pub grip_axis: Axis,
}

#[derive(serde::Serialize, Debug, Clone)]
pub struct PlacementOut {
    pub index: usize,
    /// False after a `stop` fill ended (the box was not offered to the packer).
    pub tried: bool,
    pub placed: bool,
    pub x_m: Option<f64>,
    pub y_m: Option<f64>,
    pub w_m: f64,
    pub h_m: f64,
    pub rotated: bool,
    pub grip_axis: Axis,
}

#[derive(serde::Serialize, Debug, Clone)]
pub struct PlaceOut {
    pub method: String,
    pub mode: Mode,
    pub clearance: Clearance,
    pub tray_m: [f64; 2],
    pub jaw_m: f64,
    pub tray_rim: bool,
    pub placements: Vec<PlacementOut>,
    pub utilisation: f64,
}

fn parse_tray(s: &str) -> anyhow::Result<[f64; 2]> {
    let (a, b) = s.split_once(['x', 'X']).with_context(|| {
        format!("unable to parse --tray-m {s:?} since it is not WxH (e.g. 0.300x0.188)")
    })?;
    let w: f64 = a
        .trim()
        .parse()
        .with_context(|| format!("unable to parse tray width {a:?}"))?;
    let h: f64 = b
        .trim()
        .parse()
        .with_context(|| format!("unable to parse tray height {b:?}"))?;
    check_side("tray width", w)?;
    check_side("tray height", h)?;
    Ok([w, h])
}

/// Resolves a method name; `best` = the recommended method for the clearance model and mode.
pub fn resolve_method(name: &str, clearance: Clearance, skip: bool) -> anyhow::Result<Method> {
    if name.trim().eq_ignore_ascii_case("best") {
        Ok(Method::best(clearance, skip))
    } else {
        Method::parse(name).map_err(|e| anyhow::anyhow!("unable to choose the method since {e}"))
    }
}

/// Places a stream of boxes with the fill semantics of `mode` (the benchmark's code path:
/// [`fill_stream`]); every box gets an entry, in order.
pub fn place_stream(
    cfg: PackerConfig,
    boxes: &[BoxIn],
    mode: Mode,
) -> anyhow::Result<(Vec<PlacementOut>, f64)> {
    cfg.check()?;
    for (i, b) in boxes.iter().enumerate() {
        check_side("w_m", b.w_m).with_context(|| format!("unable to place box {i}"))?;
        check_side("h_m", b.h_m).with_context(|| format!("unable to place box {i}"))?;
    }
    let stream: Vec<StreamBox> = boxes
        .iter()
        .map(|b| StreamBox {
            w: b.w_m,
            h: b.h_m,
            grip: Grip::Fixed(b.grip_axis),
        })
        .collect();
    let not_placed = |i: usize, tried: bool| PlacementOut {
        index: i,
        tried,
        placed: false,
        x_m: None,
        y_m: None,
        w_m: boxes[i].w_m,
        h_m: boxes[i].h_m,
        rotated: false,
        grip_axis: boxes[i].grip_axis,
    };
    let mut p = Packer::new(cfg);
    let mut out = Vec::with_capacity(boxes.len());
    let tried = fill_stream(&mut p, &stream, mode, |i, r| {
        out.push(match r {
            Some(pl) => PlacementOut {
                index: i,
                tried: true,
                placed: true,
                x_m: Some(pl.x),
                y_m: Some(pl.y),
                w_m: pl.w,
                h_m: pl.h,
                rotated: pl.rotated,
                grip_axis: pl.grip_axis,
            },
            None => not_placed(i, true),
        })
    });
    out.extend((tried..boxes.len()).map(|i| not_placed(i, false)));
    Ok((out, p.utilisation()))
}

fn load_config(path: &Option<PathBuf>) -> anyhow::Result<rt_config::Config> {
    match path {
        Some(p) => rt_config::Config::load(p).map_err(|e| anyhow::anyhow!("{e}")),
        None => Ok(rt_config::Config::default()),
    }
}

/// The tray, jaw, clearance model and rim of a `planner place`/`place-set` run: flags over the
/// config.
fn tray_setup(
    cfg: &rt_config::Config,
    tray_m: &Option<String>,
    jaw_m: Option<f64>,
    clearance: Option<Clearance>,
    tray_rim: bool,
) -> anyhow::Result<([f64; 2], f64, Clearance, bool)> {
    let tray = match tray_m {
        Some(s) => parse_tray(s)?,
        None => cfg.cell.tray.size_m,
    };
    let jaw = jaw_m.unwrap_or(cfg.gripper.finger_thickness_m);
    if !(jaw.is_finite() && (0.0..=0.1).contains(&jaw)) {
        bail!("unable to use --jaw-m {jaw} since it must be in [0, 0.1] m");
    }
    let clearance: Clearance = match clearance {
        Some(c) => c,
        None => cfg.place.clearance.parse().map_err(|e: String| {
            anyhow::anyhow!("unable to choose the clearance model of place.clearance since {e}")
        })?,
    };
    Ok((tray, jaw, clearance, tray_rim || cfg.cell.tray.rim))
}

fn read_json<T: serde::de::DeserializeOwned>(
    path: &std::path::Path,
    expected: &str,
) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("unable to read {}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "unable to parse {} since {e} (expected {expected})",
            path.display()
        )
    })
}

pub fn run_place(a: &PlaceArgs) -> anyhow::Result<()> {
    let cfg = load_config(&a.config)?;
    let (tray, jaw, clearance, rim) =
        tray_setup(&cfg, &a.tray_m, a.jaw_m, a.clearance, a.tray_rim)?;
    let mode = a.mode;
    let method = resolve_method(
        a.method.as_deref().unwrap_or(&cfg.place.method),
        clearance,
        mode == Mode::Skip,
    )?;
    let boxes: Vec<BoxIn> = read_json(&a.boxes, BOXES_FORMAT)?;
    let pc = PackerConfig {
        tray_w: tray[0],
        tray_h: tray[1],
        gap: jaw,
        clearance,
        rim,
        method,
        eps: EPS_M,
    };
    let (placements, utilisation) =
        place_stream(pc, &boxes, mode).with_context(|| format!("in {}", a.boxes.display()))?;
    let out = PlaceOut {
        method: method.name(),
        mode,
        clearance,
        tray_m: tray,
        jaw_m: jaw,
        tray_rim: rim,
        placements,
        utilisation,
    };
    if a.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "method {} clearance {} tray {}x{} m jaw {} m",
            out.method,
            clearance.name(),
            tray[0],
            tray[1],
            jaw
        );
        for p in &out.placements {
            match (p.x_m, p.y_m) {
                (Some(x), Some(y)) => println!(
                    "box {:3}: at ({x:.4}, {y:.4}) size {:.4}x{:.4} rotated {} grip {:?}",
                    p.index, p.w_m, p.h_m, p.rotated, p.grip_axis
                ),
                _ if p.tried => println!("box {:3}: does not fit", p.index),
                _ => println!("box {:3}: not tried (the stop fill ended)", p.index),
            }
        }
        println!("utilisation {:.2} %", 100.0 * out.utilisation);
    }
    Ok(())
}

#[derive(clap::Args, Debug, Clone)]
pub struct PlaceSetArgs {
    /// tidyarm config (tray, jaw thickness, clearance model, start-layout method).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Tray floor size `WxH` in metres (default: `[cell.tray] size_m`).
    #[arg(long)]
    pub tray_m: Option<String>,
    /// Jaw thickness g in metres (default: `[gripper] finger_thickness_m`).
    #[arg(long)]
    pub jaw_m: Option<f64>,
    /// The clearance model (default: `[place] clearance`).
    #[arg(long, value_enum)]
    pub clearance: Option<Clearance>,
    /// The tray rim needs jaw clearance (default: `[cell.tray] rim`).
    #[arg(long)]
    pub tray_rim: bool,
    /// The online rule of the search's start layout (`best` = the skip mode's; default:
    /// `[place] method`).
    #[arg(long)]
    pub method: Option<String>,
    /// JSON list of the set's boxes `{"w_m", "h_m", "grip_axis": "x"|"y"}` (as on the table).
    #[arg(long)]
    pub boxes: PathBuf,
    /// JSON list of the boxes already on the tray `{"x_m", "y_m", "w_m", "h_m", "grip_axis"}`.
    #[arg(long)]
    pub placed: Option<PathBuf>,
    /// Index of the gripped box: it must be in the plan and comes first.
    #[arg(long)]
    pub gripped: Option<usize>,
    /// Search node budget (default: 300 000 up to 10 boxes, 30 000 beyond; 20 000 once every
    /// box has a slot).
    #[arg(long)]
    pub nodes: Option<u64>,
    /// Print the result as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(serde::Deserialize, Debug, Clone, Copy)]
#[serde(deny_unknown_fields)]
pub struct PlacedIn {
    pub x_m: f64,
    pub y_m: f64,
    pub w_m: f64,
    pub h_m: f64,
    pub grip_axis: Axis,
}

#[derive(serde::Serialize, Debug, Clone)]
pub struct SetSlotOut {
    pub index: usize,
    pub placed: bool,
    /// Position in the pick order.
    pub pick: Option<usize>,
    pub x_m: Option<f64>,
    pub y_m: Option<f64>,
    /// Size on the tray (after the turn).
    pub w_m: f64,
    pub h_m: f64,
    pub rotated: bool,
    pub grip_axis: Axis,
}

#[derive(serde::Serialize, Debug, Clone)]
pub struct PlaceSetOut {
    pub method: String,
    pub clearance: Clearance,
    pub tray_m: [f64; 2],
    pub jaw_m: f64,
    pub tray_rim: bool,
    pub n_boxes: usize,
    pub n_placed: usize,
    /// `n_placed` is proved the most that fit (all placed, or the search completed): the rest
    /// cannot fit beside them.
    pub proved: bool,
    /// The search completed (the free piece is the largest too).
    pub complete: bool,
    pub nodes: u64,
    /// Input indices in pick order.
    pub order: Vec<usize>,
    /// Input indices of the boxes that do not go on the tray.
    pub left_out: Vec<usize>,
    pub slots: Vec<SetSlotOut>,
    pub utilisation: f64,
    /// Area of the largest box that could still go on the tray, m².
    pub largest_piece_m2: f64,
}

/// Plans a set through [`super::set::plan_set`] and lays the answer out per box.
pub fn place_set(
    cfg: PackerConfig,
    placed: &[PlacedIn],
    boxes: &[BoxIn],
    gripped: Option<usize>,
    nodes: Option<u64>,
) -> anyhow::Result<PlaceSetOut> {
    for (i, b) in placed.iter().enumerate() {
        for (f, v) in [("x_m", b.x_m), ("y_m", b.y_m)] {
            if !v.is_finite() {
                bail!("unable to plan the set since placed box {i} has {f} = {v}");
            }
        }
        check_side("w_m", b.w_m).with_context(|| format!("placed box {i}"))?;
        check_side("h_m", b.h_m).with_context(|| format!("placed box {i}"))?;
    }
    for (i, b) in boxes.iter().enumerate() {
        check_side("w_m", b.w_m).with_context(|| format!("unable to plan box {i}"))?;
        check_side("h_m", b.h_m).with_context(|| format!("unable to plan box {i}"))?;
    }
    let existing: Vec<super::Placed> = placed
        .iter()
        .map(|b| super::Placed {
            x: b.x_m,
            y: b.y_m,
            w: b.w_m,
            h: b.h_m,
            rotated: false,
            grip_axis: b.grip_axis,
        })
        .collect();
    let set: Vec<super::set::SetBox> = boxes
        .iter()
        .map(|b| super::set::SetBox {
            w: b.w_m,
            h: b.h_m,
            grip: b.grip_axis,
        })
        .collect();
    let plan = super::set::plan_set(cfg, &existing, &set, gripped, nodes)?;
    let slots = boxes
        .iter()
        .enumerate()
        .map(|(i, b)| {
            let pick = plan.order.iter().position(|&o| o == i);
            match plan.slots[i] {
                Some(p) => SetSlotOut {
                    index: i,
                    placed: true,
                    pick,
                    x_m: Some(p.x),
                    y_m: Some(p.y),
                    w_m: p.w,
                    h_m: p.h,
                    rotated: p.rotated,
                    grip_axis: p.grip_axis,
                },
                None => SetSlotOut {
                    index: i,
                    placed: false,
                    pick: None,
                    x_m: None,
                    y_m: None,
                    w_m: b.w_m,
                    h_m: b.h_m,
                    rotated: false,
                    grip_axis: b.grip_axis,
                },
            }
        })
        .collect();
    Ok(PlaceSetOut {
        method: cfg.method.name(),
        clearance: cfg.clearance,
        tray_m: [cfg.tray_w, cfg.tray_h],
        jaw_m: cfg.gap,
        tray_rim: cfg.rim,
        n_boxes: boxes.len(),
        n_placed: plan.n_placed,
        proved: plan.proved,
        complete: plan.complete,
        nodes: plan.nodes,
        left_out: (0..boxes.len())
            .filter(|&i| plan.slots[i].is_none())
            .collect(),
        order: plan.order,
        slots,
        utilisation: plan.utilisation,
        largest_piece_m2: plan.largest_piece,
    })
}

pub fn run_place_set(a: &PlaceSetArgs) -> anyhow::Result<()> {
    let cfg = load_config(&a.config)?;
    let (tray, jaw, clearance, rim) =
        tray_setup(&cfg, &a.tray_m, a.jaw_m, a.clearance, a.tray_rim)?;
    let method = resolve_method(
        a.method.as_deref().unwrap_or(&cfg.place.method),
        clearance,
        true,
    )?;
    let boxes: Vec<BoxIn> = read_json(&a.boxes, BOXES_FORMAT)?;
    let placed: Vec<PlacedIn> = match &a.placed {
        Some(p) => read_json(
            p,
            r#"a list of {"x_m", "y_m", "w_m", "h_m", "grip_axis": "x"|"y"}"#,
        )?,
        None => Vec::new(),
    };
    let pc = PackerConfig {
        tray_w: tray[0],
        tray_h: tray[1],
        gap: jaw,
        clearance,
        rim,
        method,
        eps: EPS_M,
    };
    let out = place_set(pc, &placed, &boxes, a.gripped, a.nodes)
        .with_context(|| format!("in {}", a.boxes.display()))?;
    if a.json {
        println!("{}", serde_json::to_string(&out)?);
        return Ok(());
    }
    println!(
        "clearance {} tray {}x{} m jaw {} m: {} of {} boxes ({}), {} nodes",
        clearance.name(),
        tray[0],
        tray[1],
        jaw,
        out.n_placed,
        out.n_boxes,
        if out.proved {
            "proved the most that fit"
        } else {
            "best found, not proved"
        },
        out.nodes
    );
    for &i in &out.order {
        let s = &out.slots[i];
        println!(
            "pick {}: box {:3} at ({:.4}, {:.4}) size {:.4}x{:.4} rotated {} grip {:?}",
            s.pick.unwrap_or(0),
            i,
            s.x_m.unwrap_or(f64::NAN),
            s.y_m.unwrap_or(f64::NAN),
            s.w_m,
            s.h_m,
            s.rotated,
            s.grip_axis
        );
    }
    for &i in &out.left_out {
        println!("box {i:3}: not on the tray");
    }
    println!(
        "utilisation {:.2} %, largest free piece {:.1} cm²",
        100.0 * out.utilisation,
        out.largest_piece_m2 * 1e4
    );
    Ok(())
}

#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Classes, e.g. `1-15` or `1,3,8-10`.
    #[arg(long, default_value = "1-15")]
    pub classes: String,
    /// Instances (problems) per class, 1..=100.
    #[arg(long, default_value_t = 100)]
    pub instances: u32,
    /// First problem number: 1 = the benchmark's instances (problems 1..=100); tuning runs use
    /// problems above 100, which the benchmark never contains.
    #[arg(long, default_value_t = 1)]
    pub first_problem: u32,
    /// Orderings per instance.
    #[arg(long, default_value_t = 100)]
    pub orders: u32,
    /// One or both fill semantics (`stop,skip`).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "stop")]
    pub mode: Vec<Mode>,
    /// Jaw gap g in benchmark units, one or more (`0,10`).
    #[arg(long, default_value = "0")]
    pub gap: String,
    /// One or both clearance models (`inflate,grip-axis`).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "inflate")]
    pub clearance: Vec<Clearance>,
    /// With grip-axis: `short` (across the footprint's short side) or `free` (packer's choice).
    #[arg(long, value_enum, default_value = "short")]
    pub grip: GripMode,
    /// Boxes keep jaw clearance to the tray walls.
    #[arg(long)]
    pub tray_rim: bool,
    /// Comma-separated methods (`best` allowed; `all` = every method).
    #[arg(long, default_value = "best")]
    pub methods: String,
    /// Output directory (report.json, report.md, SVGs).
    #[arg(long)]
    pub out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// The instance drawn in the tray pictures: class,problem,ordering.
    #[arg(long, default_value = "8,1,0")]
    pub picture: String,
    /// No progress bar on stderr.
    #[arg(long)]
    pub quiet: bool,
}

/// Parses `1-15` / `1,3,8-10`.
pub fn parse_classes(s: &str) -> anyhow::Result<Vec<usize>> {
    let mut v = Vec::new();
    for part in s.split(',') {
        let part = part.trim();
        let (a, b) = part.split_once('-').unwrap_or((part, part));
        let a: usize = a
            .trim()
            .parse()
            .with_context(|| format!("unable to parse class {part:?}"))?;
        let b: usize = b
            .trim()
            .parse()
            .with_context(|| format!("unable to parse class {part:?}"))?;
        if a > b || b > 15 {
            bail!("unable to use classes {part:?} since classes are 0..=15");
        }
        v.extend(a..=b);
    }
    Ok(v)
}

pub fn run_bench(a: &BenchArgs) -> anyhow::Result<()> {
    // the benchmark reads no configuration file: its setting is the command line
    let provenance = shared_types::provenance::Provenance::new(std::time::SystemTime::now(), None);
    let classes = parse_classes(&a.classes)?;
    if !(1..=100).contains(&a.instances) {
        bail!(
            "unable to run since --instances {} is not in 1..=100",
            a.instances
        );
    }
    if a.first_problem == 0 || a.first_problem > 1_000_000 {
        bail!(
            "unable to run since --first-problem {} is not in 1..=1000000",
            a.first_problem
        );
    }
    if a.orders == 0 {
        bail!("unable to run since --orders must be at least 1");
    }
    let modes: Vec<Mode> = a.mode.clone();
    let clearances: Vec<Clearance> = a.clearance.clone();
    let grip = a.grip;
    let gaps: Vec<f64> = a
        .gap
        .split(',')
        .map(|g| {
            let v: f64 = g
                .trim()
                .parse()
                .with_context(|| format!("unable to parse --gap {g:?}"))?;
            if !(v.is_finite() && (0.0..=100.0).contains(&v)) {
                bail!("unable to use --gap {v} since it must be in [0, 100]");
            }
            Ok(v)
        })
        .collect::<anyhow::Result<_>>()?;
    let names: Vec<String> = if a.methods.trim() == "all" {
        super::method::ALL_METHODS
            .iter()
            .map(|s| s.to_string())
            .chain(["best".to_string()])
            .collect()
    } else {
        a.methods.split(',').map(|s| s.trim().to_string()).collect()
    };
    let mut runs = Vec::new();
    for &clearance in &clearances {
        for &gap in &gaps {
            for &mode in &modes {
                let s = Setting {
                    mode,
                    gap,
                    clearance,
                    grip,
                    rim: a.tray_rim,
                };
                let mut seen: Vec<Method> = Vec::new();
                for n in &names {
                    let m = resolve_method(n, clearance, mode == Mode::Skip)?;
                    if !seen.contains(&m) {
                        seen.push(m);
                        runs.push((s, m));
                    }
                }
            }
        }
    }
    let threads = a.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let spec = Spec {
        classes,
        instances: a.instances,
        first_problem: a.first_problem,
        orders: a.orders,
        runs: runs.clone(),
        threads,
        progress: !a.quiet,
    };
    tracing::info!(
        "place-bench: {} runs × {} classes × {} instances × {} orders on {} threads",
        runs.len(),
        spec.classes.len(),
        spec.instances,
        spec.orders,
        threads
    );
    let res = bench::run(&spec);
    let pic: Vec<u32> = a
        .picture
        .split(',')
        .map(|x| x.trim().parse::<u32>())
        .collect::<Result<_, _>>()
        .with_context(|| {
            format!(
                "unable to parse --picture {:?} (class,problem,ordering)",
                a.picture
            )
        })?;
    if pic.len() != 3 || pic[0] > 15 || pic[1] == 0 || pic[1] > 100 {
        bail!(
            "unable to use --picture {:?} since it must be class(0-15),problem(1-100),ordering",
            a.picture
        );
    }
    let pictures: Vec<_> = runs
        .iter()
        .map(|(s, m)| {
            (
                *s,
                m.name(),
                bench::fill_placements(s, *m, pic[0] as usize, pic[1], pic[2]),
            )
        })
        .collect();
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let best = |s: &Setting| Method::best(s.clearance, s.mode == Mode::Skip).name();
    super::report::write(
        &a.out,
        &res,
        &pictures,
        (pic[0] as usize, pic[1], pic[2]),
        &best,
        &command,
        &provenance,
    )?;
    // summary on stdout (JSON)
    let summary: Vec<serde_json::Value> = res
        .runs
        .iter()
        .map(|r| {
            serde_json::json!({
                "method": r.method, "setting": super::report::setting_label(&super::report::run_setting(r)),
                "mean_utilisation_pct": r.mean_utilisation_pct, "us_per_fill": r.us_per_fill,
            })
        })
        .collect();
    println!(
        "{}",
        serde_json::json!({"out": a.out.display().to_string(), "wall_s": res.wall_s, "runs": summary})
    );
    Ok(())
}

#[derive(clap::Args, Debug, Clone)]
pub struct BrInstanceArgs {
    /// Class 0..=15.
    #[arg(long)]
    pub class: usize,
    /// Problem 1..=100.
    #[arg(long)]
    pub problem: u32,
}

pub fn run_br_instance(a: &BrInstanceArgs) -> anyhow::Result<()> {
    let t = br::instance(a.class, a.problem).map_err(|e| anyhow::anyhow!(e))?;
    let v: Vec<[i64; 4]> = t
        .iter()
        .map(|b| [b.dims[0], b.dims[1], b.dims[2], b.count as i64])
        .collect();
    println!("{}", serde_json::to_string(&v)?);
    Ok(())
}
