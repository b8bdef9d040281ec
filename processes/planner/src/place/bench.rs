//! The placement benchmark (thesis §3.4, packing.md §3): Bischoff–Ratcliff classes, instances ×
//! orderings, stop/skip fill semantics, both clearance models, per class statistics, timing.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use super::br;
use super::geom::Axis;
use super::method::Method;
use super::packer::{Clearance, EPS_M, Grip, Packer, PackerConfig, Placed, StreamBox, fill_stream};

pub use super::packer::Mode;

/// One benchmark length unit (Bischoff–Ratcliff's integer sizes) in metres: the benchmark feeds
/// the packer metres, as the cell does — a 0.587 × 0.233 m tray, boxes of 25–120 mm, g = 10 mm.
pub const BR_UNIT_M: f64 = 0.001;

/// How benchmark boxes are gripped under the grip-axis model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum GripMode {
    /// Jaws close across the footprint's short side.
    Short,
    /// The packer chooses the axis per box (upper bound).
    Free,
}

impl std::str::FromStr for GripMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "short" => Ok(GripMode::Short),
            "free" => Ok(GripMode::Free),
            _ => Err(format!("unknown grip mode {s:?} (allowed: short, free)")),
        }
    }
}

/// One benchmark setting (a column of the summary table); `gap` in benchmark units.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Setting {
    pub mode: Mode,
    pub gap: f64,
    pub clearance: Clearance,
    pub grip: GripMode,
    pub rim: bool,
}

#[derive(Clone, Debug)]
pub struct Spec {
    pub classes: Vec<usize>,
    pub instances: u32,
    /// The first problem number: the benchmark's instances are problems 1..=100; tuning uses
    /// problems above 100 (the same generator, never the benchmark's instances).
    pub first_problem: u32,
    pub orders: u32,
    /// (setting, method) pairs, one run each.
    pub runs: Vec<(Setting, Method)>,
    pub threads: usize,
    pub progress: bool,
}

/// Statistics of one (run, class, problem): `orders` fills.
#[derive(Clone, Copy, Debug, Default)]
struct Cell {
    sum_u: f64,
    min_u: f64,
    sum_boxes: f64,
    sum_ns: f64,
    fills: u32,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct ClassStats {
    pub class: usize,
    pub mean_utilisation_pct: f64,
    /// Instance-level standard error of the mean.
    pub stderr_pct: f64,
    pub worst_pct: f64,
    pub boxes_per_tray: f64,
    pub us_per_fill: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct RunResult {
    pub method: String,
    pub mode: Mode,
    pub gap: f64,
    pub clearance: Clearance,
    pub grip: GripMode,
    pub tray_rim: bool,
    pub mean_utilisation_pct: f64,
    pub worst_pct: f64,
    pub boxes_per_tray: f64,
    /// Mean time of one fill (reset + every insert), CPU time of one core.
    pub us_per_fill: f64,
    pub fills: u64,
    pub per_class: Vec<ClassStats>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchResult {
    pub runs: Vec<RunResult>,
    pub threads: usize,
    pub wall_s: f64,
    pub classes: Vec<usize>,
    pub instances: u32,
    pub first_problem: u32,
    pub orders: u32,
}

/// CPU time of the calling thread, ns (excludes time the thread was preempted, so timings stay
/// per-core even while other processes share the machine).
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid pointer to a timespec; CLOCK_THREAD_CPUTIME_ID exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The packer of a setting, in metres with the cell's quantum.
pub fn packer_config(s: &Setting, method: Method) -> PackerConfig {
    PackerConfig {
        tray_w: br::CONTAINER[0] as f64 * BR_UNIT_M,
        tray_h: br::CONTAINER[1] as f64 * BR_UNIT_M,
        gap: s.gap * BR_UNIT_M,
        clearance: s.clearance,
        rim: s.rim,
        method,
        eps: EPS_M,
    }
}

/// A benchmark stream (footprints in benchmark units) in metres with the setting's grip.
pub fn stream_m(s: &Setting, footprints: &[(f64, f64)]) -> Vec<StreamBox> {
    let grip = bench_grip(s);
    footprints
        .iter()
        .map(|&(w, h)| StreamBox {
            w: w * BR_UNIT_M,
            h: h * BR_UNIT_M,
            grip,
        })
        .collect()
}

/// Grip of a benchmark box with footprint w ≥ h lying along x.
pub fn bench_grip(s: &Setting) -> Grip {
    match (s.clearance, s.grip) {
        (Clearance::GripAxis, GripMode::Free) => Grip::Free,
        _ => Grip::Fixed(Axis::Y),
    }
}

/// Fills one tray from `stream` (metres); returns (utilisation, boxes placed).
pub fn fill(p: &mut Packer, stream: &[StreamBox], mode: Mode) -> (f64, usize) {
    fill_stream(p, stream, mode, |_, _| {});
    (p.utilisation(), p.placed().len())
}

/// The placements (metres) of one fill (for tray pictures), in placement order.
pub fn fill_placements(
    s: &Setting,
    method: Method,
    class: usize,
    problem: u32,
    order: u32,
) -> Vec<Placed> {
    let types = br::instance(class, problem).expect("valid class");
    let mut stream = br::footprints(&types);
    br::shuffle(&mut stream, class, problem, order);
    let mut p = Packer::new(packer_config(s, method));
    fill(&mut p, &stream_m(s, &stream), s.mode);
    p.placed().to_vec()
}

pub fn run(spec: &Spec) -> BenchResult {
    let runs = &spec.runs;
    let np = spec.instances as usize;
    let nc = spec.classes.len();
    let units = runs.len() * nc * np;
    let total_fills = units as u64 * spec.orders as u64;
    let cells: Mutex<Vec<Cell>> = Mutex::new(vec![Cell::default(); units]);
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let t0 = Instant::now();
    let threads = spec.threads.max(1);
    std::thread::scope(|sc| {
        for _ in 0..threads {
            sc.spawn(|| {
                let mut stream: Vec<StreamBox> = Vec::new();
                let mut cur_run = usize::MAX;
                let mut packer: Option<Packer> = None;
                loop {
                    // unit order: run-major so a thread keeps its packer
                    let u = next.fetch_add(1, Ordering::Relaxed);
                    if u >= units {
                        break;
                    }
                    let ri = u / (nc * np);
                    let ci = (u / np) % nc;
                    let pi = (u % np) as u32 + spec.first_problem;
                    let (setting, method) = runs[ri];
                    if ri != cur_run {
                        packer = Some(Packer::new(packer_config(&setting, method)));
                        cur_run = ri;
                    }
                    let p = packer.as_mut().expect("packer");
                    let class = spec.classes[ci];
                    let types = br::instance(class, pi).expect("valid class");
                    let base = stream_m(&setting, &br::footprints(&types));
                    let mut cell = Cell {
                        min_u: f64::INFINITY,
                        ..Cell::default()
                    };
                    // the orderings first (not timed), then the fills on this thread's CPU clock
                    let n = base.len();
                    stream.clear();
                    for o in 0..spec.orders {
                        let start = stream.len();
                        stream.extend_from_slice(&base);
                        br::shuffle(&mut stream[start..], class, pi, o);
                    }
                    let t = thread_cpu_ns();
                    for o in 0..spec.orders as usize {
                        let (util, k) = fill(p, &stream[o * n..(o + 1) * n], setting.mode);
                        cell.sum_u += util;
                        cell.min_u = cell.min_u.min(util);
                        cell.sum_boxes += k as f64;
                        cell.fills += 1;
                    }
                    cell.sum_ns = (thread_cpu_ns() - t) as f64;
                    cells.lock().expect("cells")[u] = cell;
                    done.fetch_add(1, Ordering::Relaxed);
                }
            });
        }
        if spec.progress {
            sc.spawn(|| {
                let mut last = Instant::now() - Duration::from_secs(1);
                loop {
                    let d = done.load(Ordering::Relaxed);
                    if last.elapsed() >= Duration::from_millis(500) || d >= units {
                        last = Instant::now();
                        let frac = d as f64 / units.max(1) as f64;
                        let width = 40;
                        let filled = (frac * width as f64) as usize;
                        let el = t0.elapsed().as_secs_f64();
                        let eta = if d > 0 { el / frac - el } else { 0.0 };
                        eprint!(
                            "\rplace-bench [{}{}] {:5.1}% {}/{} fills  {:.0}s elapsed, ~{:.0}s left ",
                            "#".repeat(filled),
                            " ".repeat(width - filled),
                            100.0 * frac,
                            d as u64 * spec.orders as u64,
                            total_fills,
                            el,
                            eta
                        );
                    }
                    if d >= units {
                        eprintln!();
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
            });
        }
    });
    let wall_s = t0.elapsed().as_secs_f64();
    let cells = cells.into_inner().expect("cells");
    let mut out = Vec::new();
    for (ri, (setting, method)) in runs.iter().enumerate() {
        let mut per_class = Vec::new();
        let (mut su, mut sb, mut sns, mut nf, mut worst) = (0.0, 0.0, 0.0, 0u64, f64::INFINITY);
        for (ci, &class) in spec.classes.iter().enumerate() {
            let cs = &cells[(ri * nc + ci) * np..(ri * nc + ci + 1) * np];
            let fills: f64 = cs.iter().map(|c| c.fills as f64).sum();
            let inst_means: Vec<f64> = cs.iter().map(|c| c.sum_u / c.fills as f64).collect();
            let mean = cs.iter().map(|c| c.sum_u).sum::<f64>() / fills;
            let se = if np > 1 {
                let m = inst_means.iter().sum::<f64>() / np as f64;
                let var = inst_means.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (np - 1) as f64;
                (var / np as f64).sqrt()
            } else {
                0.0
            };
            let w = cs.iter().map(|c| c.min_u).fold(f64::INFINITY, f64::min);
            let boxes = cs.iter().map(|c| c.sum_boxes).sum::<f64>();
            let ns = cs.iter().map(|c| c.sum_ns).sum::<f64>();
            per_class.push(ClassStats {
                class,
                mean_utilisation_pct: 100.0 * mean,
                stderr_pct: 100.0 * se,
                worst_pct: 100.0 * w,
                boxes_per_tray: boxes / fills,
                us_per_fill: ns / fills / 1000.0,
            });
            su += cs.iter().map(|c| c.sum_u).sum::<f64>();
            sb += boxes;
            sns += ns;
            nf += fills as u64;
            worst = worst.min(w);
        }
        out.push(RunResult {
            method: method.name(),
            mode: setting.mode,
            gap: setting.gap,
            clearance: setting.clearance,
            grip: setting.grip,
            tray_rim: setting.rim,
            mean_utilisation_pct: 100.0 * su / nf as f64,
            worst_pct: 100.0 * worst,
            boxes_per_tray: sb / nf as f64,
            us_per_fill: sns / nf as f64 / 1000.0,
            fills: nf,
            per_class,
        });
    }
    BenchResult {
        runs: out,
        threads,
        wall_s,
        classes: spec.classes.clone(),
        instances: spec.instances,
        first_problem: spec.first_problem,
        orders: spec.orders,
    }
}
