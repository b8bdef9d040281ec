//! `tidyarm-sim run`: the application on a simulated cell. The cell's processes start with their
//! units' arguments ([`crate::cell`]); then `supervisor run` attaches to them as a separate
//! process, exactly as on a real cell (by iceoryx2 prefix, the PG70 on `gripper.serial_device`,
//! here robot-sim's PTY), runs one pick–place–unpack run and writes its report to `--out`. The
//! harness prints the supervisor's progress (from `supervisor/status`) on stderr and the report
//! JSON on stdout; SIGINT/SIGTERM stop the supervisor (the arm holds) and then the cell.

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use shared_types::ipc::create_node;
use shared_types::supervisor::{SupervisorStatus, open_supervisor_status};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tidyarm_client::procgroup::ManagedChild;

use crate::cell::{CellProcess, Clock, SimCell, SimCellOptions};

/// Options of `tidyarm-sim run`.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// System configuration.
    #[arg(long, default_value = "config/tidyarm.toml")]
    pub config: PathBuf,
    /// robot-sim scenario (objects on the table).
    #[arg(long, default_value = "scenarios/thesis/prototype-run.toml")]
    pub scenario: PathBuf,
    /// Output folder: report, ledger, logs, pictures.
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
    /// Grasp method.
    #[arg(long, value_enum, default_value = "improved")]
    pub method: Method,
    /// Stop picking once this many objects are on the tray.
    #[arg(long, default_value_t = 16)]
    pub max_objects: usize,
    /// Plan from the start frame only (no stereo heights).
    #[arg(long)]
    pub single_frame: bool,
    /// iceoryx2 prefix (default: a fresh one).
    #[arg(long)]
    pub prefix: Option<String>,
    /// robot-sim's clock.
    #[arg(long, value_enum, default_value = "lockstep")]
    pub clock: Clock,
    /// Lay the scenario's objects out at seeded random, non-overlapping poses in the start view
    /// (robot-sim's `--layout-seed`): one layout per seed, the scenario's own poses ignored.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Draw the simulator's truth (camera intrinsics and distortion, hand-eye, table height,
    /// tray pose) away from the config by this seed (robot-sim's `--perturb`); the truth is in
    /// OUT/sim-truth.json either way.
    #[arg(long, value_name = "SEED")]
    pub perturb: Option<u64>,
    /// A calibration file (`tidyarm-sim calibrate`, `supervisor calibrate`) the cell's
    /// configuration names (`[paths] calibration`): the planners and the supervisor use it.
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// Run the recorder with the cell: MCAP files in OUT/recordings (linked from the report),
    /// the live Foxglove view on a free port of 127.0.0.1 (printed when the cell is up).
    #[arg(long)]
    pub record: bool,
}

/// The grasp method (the supervisor's `--method`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// The thesis's.
    Thesis,
    /// The improved one.
    Improved,
}

impl Method {
    fn as_arg(self) -> &'static str {
        match self {
            Self::Thesis => "thesis",
            Self::Improved => "improved",
        }
    }
}

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

/// Starts the cell, runs the supervisor attached to it, and returns its report.
pub fn run(a: &RunArgs) -> Result<serde_json::Value> {
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("unable to create {}", a.out.display()))?;
    let out = std::path::absolute(&a.out)?;
    // The planner writes this run's grasp overlays here.
    let overlays = out.join("overlays");
    let _ = std::fs::remove_dir_all(&overlays);
    // The last run's report becomes the one this run's time per phase is compared with.
    let previous_report = out.join("previous-report.json");
    let compare_with = match std::fs::rename(out.join("report.json"), &previous_report) {
        Ok(()) => Some(previous_report),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => {
            return Err(e).with_context(|| {
                format!(
                    "unable to keep the last report {} as {}",
                    out.join("report.json").display(),
                    previous_report.display()
                )
            });
        }
    };
    // SAFETY: the handler only stores to an atomic.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
    let mut opts = SimCellOptions::new(&a.config, &out)
        .scenario(&a.scenario)
        .clock(a.clock)
        .extra_args(
            CellProcess::Planner,
            [
                "--overlay-dir".to_string(),
                overlays.to_string_lossy().into_owned(),
            ],
        );
    if let Some(p) = &a.prefix {
        opts = opts.prefix(p.clone());
    }
    opts.perturb = a.perturb;
    opts.recorder = a.record;
    if a.record {
        // a recording of an earlier run in this folder would be mistaken for this one's
        let _ = std::fs::remove_dir_all(out.join(crate::cell::config::RECORDINGS));
    }
    if let Some(c) = &a.calibration {
        let abs = std::path::absolute(c)?;
        if !abs.is_file() {
            bail!("the calibration file {} does not exist", abs.display());
        }
        opts.config_edits.push((
            "paths.calibration".into(),
            toml::Value::String(abs.to_string_lossy().into_owned()),
        ));
    }
    let mut label = a.scenario.to_string_lossy().into_owned();
    if let Some(seed) = a.seed {
        opts = opts.extra_args(
            CellProcess::RobotSim,
            ["--layout-seed".to_string(), seed.to_string()],
        );
        label = format!("{label}, layout seed {seed}");
    }
    if let Some(seed) = a.perturb {
        label = format!("{label}, truth perturbed by seed {seed}");
    }
    if let Some(c) = &a.calibration {
        label = format!("{label}, calibration {}", c.display());
    }
    eprintln!(
        "tidyarm-sim: starting the simulated cell in {}",
        out.display()
    );
    let mut cell = SimCell::start(opts)?;
    if let (Some(port), Some(file)) = (cell.live_port(), cell.recording()) {
        eprintln!(
            "tidyarm-sim: recording to {}; live view: Foxglove → open connection → ws://127.0.0.1:{port}",
            file.display()
        );
    }
    let mut args: Vec<String> = vec![
        "run".into(),
        "--config".into(),
        cell.config_path().to_string_lossy().into_owned(),
        "--ipc-config".into(),
        cell.ipc_config().to_string_lossy().into_owned(),
        "--out".into(),
        out.to_string_lossy().into_owned(),
        "--label".into(),
        label,
        "--method".into(),
        a.method.as_arg().into(),
        "--max-objects".into(),
        a.max_objects.to_string(),
    ];
    if a.single_frame {
        args.push("--single-frame".into());
    }
    if let Some(p) = &compare_with {
        args.push("--compare-with".into());
        args.push(p.to_string_lossy().into_owned());
    }
    let spec = cell
        .participant("supervisor", "supervisor")
        .args(args)
        .stderr_to(out.join("supervisor.log"))
        .stop_grace(Duration::from_secs(20));
    eprintln!("tidyarm-sim: supervisor attached: {}", spec.command_line());
    let mut sup = ManagedChild::spawn(spec)?;
    if !cell.config().supervisor.web_bind.is_empty()
        && let Ok(url) = sup.wait_json_key("operator_page", Duration::from_secs(30))
    {
        eprintln!(
            "tidyarm-sim: operator page: {}",
            url.as_str().unwrap_or_default()
        );
    }
    let node = create_node(
        &cell.ipc().config()?,
        &format!("tidyarm-sim-{}", std::process::id()),
    )?;
    let svc = open_supervisor_status(&node)?;
    let sub = svc
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow!("unable to subscribe supervisor/status since {e:?}"))?;
    let mut last: Option<SupervisorStatus> = None;
    let mut forwarded = false;
    let status = loop {
        while let Some(s) = sub
            .receive()
            .map_err(|e| anyhow!("supervisor/status: {e:?}"))?
        {
            let s = *s.payload();
            let fresh = last
                .as_ref()
                .is_none_or(|l| l.state != s.state || l.object != s.object || l.run != s.run);
            if fresh {
                eprintln!(
                    "tidyarm-sim: [{:8.3} s] {}{}",
                    s.robot_time_ns as f64 * 1e-9,
                    s.phase_text(),
                    match s.last_error_text() {
                        e if e.is_empty() || s.state_name() != "faulted" => String::new(),
                        e => format!(" — {e}"),
                    }
                );
            }
            last = Some(s);
        }
        if INTERRUPTED.load(Ordering::SeqCst) && !forwarded {
            eprintln!(
                "tidyarm-sim: interrupted: stopping the supervisor (the arm holds), then the cell"
            );
            sup.signal(libc::SIGTERM);
            forwarded = true;
        }
        if let Some(st) = sup.wait_timeout(Duration::from_millis(20)) {
            break st;
        }
        if let Some((p, st)) = cell.exited().into_iter().next() {
            sup.signal(libc::SIGTERM);
            let _ = sup.wait_timeout(Duration::from_secs(20));
            bail!(
                "the cell's {p} exited ({st}) during the run; see {}",
                out.join(format!("{p}.log")).display()
            );
        }
    };
    // The supervisor's last status (published just before it exited).
    std::thread::sleep(Duration::from_millis(20));
    while let Ok(Some(s)) = sub.receive() {
        let s = *s.payload();
        if last.as_ref().is_none_or(|l| l.state != s.state) {
            eprintln!(
                "tidyarm-sim: [{:8.3} s] {}",
                s.robot_time_ns as f64 * 1e-9,
                s.phase_text()
            );
        }
        last = Some(s);
    }
    let recordings = a.record.then(|| cell.recordings_dir());
    drop(cell);
    let report = out.join("report.json");
    let text = std::fs::read_to_string(&report).with_context(|| {
        format!(
            "the supervisor exited ({status}) without a report; see {}",
            out.join("supervisor.log").display()
        )
    })?;
    let mut json: serde_json::Value = serde_json::from_str(&text)?;
    if let Some(dir) = recordings {
        let rec = link_recordings(&dir, &out)?;
        json["recording"] = rec;
    }
    if !status.success() {
        eprintln!(
            "tidyarm-sim: the supervisor exited ({status}); the run ended with {}; see {}",
            json["run_end"],
            out.join("supervisor.log").display()
        );
    }
    Ok(json)
}

/// Summarises the recorder's files (sizes, channels, MB per minute of robot time) and appends
/// their links to `report.md`; the summary.
fn link_recordings(dir: &Path, out: &Path) -> Result<serde_json::Value> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("unable to list the recordings in {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    let mut summaries = Vec::new();
    let mut lines = vec![
        String::new(),
        "## Recording".to_string(),
        String::new(),
        "Open in Foxglove or Lichtblick (no plugin: Foxglove schemas; the arm is \
         `description/lbr4_pg70.urdf`). `recorder info FILE` lists the channels, \
         `tidyarm-sim eval-recorded FILE` re-plans every recorded grasp request."
            .to_string(),
        String::new(),
        "| file | MB | robot time s | MB per minute | frames | grasp plans |".to_string(),
        "|---|---|---|---|---|---|".to_string(),
    ];
    for f in &files {
        let r = recorder::read::Recording::open(f)?;
        let s = r.summary_json();
        let rel = f.strip_prefix(out).unwrap_or(f);
        lines.push(format!(
            "| [{}]({}) | {:.1} | {:.1} | {:.1} | {} | {} |",
            rel.display(),
            rel.display(),
            r.bytes as f64 / 1e6,
            r.duration_s(),
            s["mb_per_minute"].as_f64().unwrap_or(0.0),
            r.frames.len(),
            r.grasp_plans().count(),
        ));
        summaries.push(s);
    }
    let md = out.join("report.md");
    if md.exists() {
        let mut text = std::fs::read_to_string(&md)
            .with_context(|| format!("unable to read {}", md.display()))?;
        text.push_str(&lines.join("\n"));
        text.push('\n');
        std::fs::write(&md, text).with_context(|| format!("unable to write {}", md.display()))?;
    }
    Ok(serde_json::Value::Array(summaries))
}
