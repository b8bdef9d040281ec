//! `tidyarm-sim cell`: a simulated cell for trying the supervisor (or any client) by hand and for
//! tests. Prints `{"prefix": …, "config": …, "pg70": …}` on stdout once every process is ready,
//! then runs until SIGINT/SIGTERM (exit 0) or until one of its processes exits (an error naming
//! it and its log).

use super::{Clock, SimCell, SimCellOptions};
use anyhow::Result;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Arguments of `tidyarm-sim cell`.
#[derive(Debug, clap::Args)]
pub struct CellArgs {
    /// The system configuration the cell's `cell.toml` is made from.
    #[arg(long, default_value = "config/tidyarm.toml")]
    pub config: PathBuf,
    /// robot-sim's scenario.
    #[arg(long)]
    pub scenario: PathBuf,
    /// The cell's folder: cell.toml, pg70.pty, logs, statistics.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value = "lockstep")]
    pub clock: Clock,
    /// iceoryx2 prefix (default: a fresh one).
    #[arg(long)]
    pub prefix: Option<String>,
    /// Draw the simulator's truth away from the config by this seed (robot-sim `--perturb`);
    /// the effective truth is in OUT/sim-truth.json either way.
    #[arg(long, value_name = "SEED")]
    pub perturb: Option<u64>,
}

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_sig: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Runs `tidyarm-sim cell`.
pub fn run(a: &CellArgs) -> Result<()> {
    let h = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic (async-signal-safe).
    unsafe {
        libc::signal(libc::SIGTERM, h);
        libc::signal(libc::SIGINT, h);
    }
    let mut opts = SimCellOptions::new(&a.config, &a.out)
        .scenario(&a.scenario)
        .clock(a.clock);
    if let Some(p) = &a.prefix {
        opts = opts.prefix(p);
    }
    opts.perturb = a.perturb;
    let mut cell = SimCell::start(opts)?;
    {
        let mut out = std::io::stdout().lock();
        writeln!(
            out,
            "{}",
            serde_json::json!({
                "prefix": cell.prefix(),
                "config": cell.config_path(),
                "pg70": cell.pty_path(),
            })
        )?;
        out.flush()?;
    }
    while !STOP.load(Ordering::SeqCst) {
        if let Some((p, status)) = cell.exited().into_iter().next() {
            // a terminal's Ctrl-C reaches the children too: that is a stop, not a failure
            std::thread::sleep(Duration::from_millis(300));
            if STOP.load(Ordering::SeqCst) {
                break;
            }
            anyhow::bail!(
                "the cell stopped since {p} exited ({status}); its log is {}",
                cell.out_dir().join(format!("{}.log", p.name())).display()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    tracing::info!("cell: stopping");
    drop(cell);
    Ok(())
}
