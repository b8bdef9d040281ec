//! The process lifecycle every production process shares (DESIGN.md §9): exit codes, the final
//! error, logging set-up, and systemd notifications (`READY=1`, `STATUS=`, `STOPPING=1`,
//! `WATCHDOG=1`).
//!
//! ```no_run
//! use rt_config::lifecycle::{self, Heartbeat, Notifier};
//!
//! fn main() -> std::process::ExitCode {
//!     lifecycle::run_main("camera-grabber", || {
//!         let cfg = rt_config::Config::load("config/tidyarm.toml")?; // invalid → exit 78
//!         let notify = Notifier::from_env();
//!         let beat = Heartbeat::new();
//!         let _watchdog = notify.spawn_watchdog(beat.advanced())?;
//!         notify.ready();
//!         notify.status("publishing camera/frame");
//!         loop {
//!             beat.beat();
//!             // … one iteration of the main loop; on SIGTERM: notify.stopping(); break
//!             # break;
//!         }
//!         # let _ = cfg;
//!         Ok(())
//!     })
//! }
//! ```
//!
//! Everything here is a no-op outside systemd (no `NOTIFY_SOCKET`), so the same binary runs under
//! a unit, under the simulation harness and by hand.

use std::io::IsTerminal;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;
use std::time::Duration;

use sd_notify::NotifyState;
use tracing_subscriber::EnvFilter;

use crate::validate::ConfigError;

/// Done (also SIGTERM/SIGINT after an orderly stop).
pub const EXIT_OK: u8 = 0;
/// Anything else.
pub const EXIT_FAILURE: u8 = 1;
/// Bad command line (clap exits with it by itself).
pub const EXIT_USAGE: u8 = 2;
/// A gate failed (latency-report `--gate`).
pub const EXIT_GATE_FAILED: u8 = 3;
/// A needed service or device is unavailable (sysexits `EX_UNAVAILABLE`): worth a restart.
pub const EXIT_UNAVAILABLE: u8 = 69;
/// The configuration is invalid (sysexits `EX_CONFIG`): units carry
/// `RestartPreventExitStatus=78`, so systemd does not restart in a loop.
pub const EXIT_CONFIG: u8 = 78;

/// A device or service the process needs is not there (the camera device, the FRI port already
/// bound by another process, …). Wrap such failures in it (`.context(Unavailable::new(…))` or
/// `#[source]`), and [`exit_code_for`] maps them to [`EXIT_UNAVAILABLE`].
/// The field says what is unavailable, as an "unable to X since Y" sentence.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Unavailable(pub String);

impl Unavailable {
    /// An `Unavailable` saying `what`.
    pub fn new(what: impl Into<String>) -> Self {
        Self(what.into())
    }
}

/// The exit code of a failed run: [`EXIT_CONFIG`] when a [`ConfigError`] is anywhere in the chain
/// (as the error, a context or a source), else [`EXIT_UNAVAILABLE`] for an [`Unavailable`], else
/// [`EXIT_FAILURE`].
pub fn exit_code_for(e: &anyhow::Error) -> u8 {
    // anyhow's downcast finds the root and context types; the chain walk finds typed errors held
    // as `#[source]` of another error.
    fn has<T: std::error::Error + Send + Sync + 'static>(e: &anyhow::Error) -> bool {
        e.downcast_ref::<T>().is_some() || e.chain().any(|c| c.is::<T>())
    }
    if has::<ConfigError>(e) {
        EXIT_CONFIG
    } else if has::<Unavailable>(e) {
        EXIT_UNAVAILABLE
    } else {
        EXIT_FAILURE
    }
}

/// Runs `f` as the body of `main`: sets up logging ([`init_logging`]), logs the final error once
/// (the one place a process reports it) and returns its exit code ([`exit_code_for`]).
pub fn run_main(process_name: &str, f: impl FnOnce() -> anyhow::Result<()>) -> ExitCode {
    init_logging(process_name);
    match f() {
        Ok(()) => ExitCode::from(EXIT_OK),
        Err(e) => {
            let code = exit_code_for(&e);
            tracing::error!(target: "exit", "{process_name} exits with {code}: {e:#}");
            ExitCode::from(code)
        }
    }
}

/// True when stderr is the journal stream systemd connected (`JOURNAL_STREAM` names its device
/// and inode, `systemd.exec(5)`): then journald adds the timestamp and reads the priority.
fn stderr_is_journal() -> bool {
    let Some((dev, ino)) = std::env::var("JOURNAL_STREAM")
        .ok()
        .and_then(|v| parse_journal_stream(&v))
    else {
        return false;
    };
    let mut st = std::mem::MaybeUninit::<libc::stat>::uninit();
    // SAFETY: fstat writes a `stat` for a valid descriptor, and we read it only on success.
    let ok = unsafe { libc::fstat(libc::STDERR_FILENO, st.as_mut_ptr()) } == 0;
    if !ok {
        return false;
    }
    // SAFETY: fstat succeeded, so `st` is initialised.
    let st = unsafe { st.assume_init() };
    st.st_dev == dev && st.st_ino == ino
}

/// `JOURNAL_STREAM=<device>:<inode>` (both decimal).
fn parse_journal_stream(v: &str) -> Option<(u64, u64)> {
    let (dev, ino) = v.split_once(':')?;
    Some((dev.parse().ok()?, ino.parse().ok()?))
}

/// Journal lines: `<priority>target: message fields`, no colours, no timestamp (journald stamps
/// every line and maps the `<N>` prefix to its priority, `SyslogLevelPrefix=` defaults to on).
struct JournalFormat;

impl<S, N> tracing_subscriber::fmt::FormatEvent<S, N> for JournalFormat
where
    S: tracing::Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
    N: for<'a> tracing_subscriber::fmt::FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        ctx: &tracing_subscriber::fmt::FmtContext<'_, S, N>,
        mut writer: tracing_subscriber::fmt::format::Writer<'_>,
        event: &tracing::Event<'_>,
    ) -> std::fmt::Result {
        let meta = event.metadata();
        let priority = match *meta.level() {
            tracing::Level::ERROR => 3,
            tracing::Level::WARN => 4,
            tracing::Level::INFO => 6,
            _ => 7,
        };
        write!(writer, "<{priority}>{}: ", meta.target())?;
        ctx.field_format().format_fields(writer.by_ref(), event)?;
        writeln!(writer)
    }
}

static PROCESS_NAME: OnceLock<String> = OnceLock::new();

/// The name the process gave [`init_logging`] (for messages of shared code).
pub fn process_name() -> &'static str {
    PROCESS_NAME.get().map_or("tidyarm", String::as_str)
}

/// Logging through `tracing` to stderr with a `RUST_LOG`-style filter (default `info`). Under
/// systemd (stderr is the journal stream) lines carry a syslog priority prefix and neither
/// colours nor a timestamp; otherwise the usual format, coloured only on a terminal. Idempotent:
/// the first call wins.
pub fn init_logging(process_name: &str) {
    if PROCESS_NAME.set(process_name.to_string()).is_err() {
        return;
    }
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(filter);
    // try_init: a test harness or an embedding program may have set a subscriber already
    let _ = if stderr_is_journal() {
        builder
            .with_ansi(false)
            .event_format(JournalFormat)
            .try_init()
    } else {
        builder
            .with_ansi(std::io::stderr().is_terminal())
            .try_init()
    };
}

/// Set by the handlers [`install_stop_signals`] installs.
static STOP_SIGNAL: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop_signal(_: libc::c_int) {
    STOP_SIGNAL.store(true, Ordering::SeqCst);
}

/// Installs SIGINT/SIGTERM handlers that set the flag it returns (for processes without their own
/// stop flag; DESIGN §9: SIGTERM = an orderly stop, then exit 0).
pub fn install_stop_signals() -> &'static AtomicBool {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(
            libc::SIGINT,
            on_stop_signal as *const () as libc::sighandler_t,
        );
        libc::signal(
            libc::SIGTERM,
            on_stop_signal as *const () as libc::sighandler_t,
        );
    }
    &STOP_SIGNAL
}

/// systemd notifications over `$NOTIFY_SOCKET` (`sd_notify(3)`), through the `sd-notify` crate.
/// Every method is a no-op when the variable is unset. A failed send is logged once (as a
/// warning) and otherwise ignored: a notification is never a reason to stop working.
#[derive(Debug, Clone)]
pub struct Notifier {
    enabled: bool,
    watchdog: Option<Duration>,
    warned: Arc<AtomicBool>,
}

impl Notifier {
    /// From the environment systemd (or a test) set: `NOTIFY_SOCKET`, `WATCHDOG_USEC` (and
    /// `WATCHDOG_PID`, which must be this process when set).
    pub fn from_env() -> Self {
        let enabled = std::env::var_os("NOTIFY_SOCKET").is_some_and(|s| !s.is_empty());
        Self {
            enabled,
            watchdog: if enabled {
                sd_notify::watchdog_enabled().filter(|d| !d.is_zero())
            } else {
                None
            },
            warned: Arc::new(AtomicBool::new(false)),
        }
    }

    /// A notifier that never sends anything (in-process use, tests).
    pub fn disabled() -> Self {
        Self {
            enabled: false,
            watchdog: None,
            warned: Arc::new(AtomicBool::new(false)),
        }
    }

    /// True when a service manager listens (`NOTIFY_SOCKET` is set).
    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    fn send(&self, state: &[NotifyState<'_>]) {
        if !self.enabled {
            return;
        }
        if let Err(e) = sd_notify::notify(state)
            && !self.warned.swap(true, Ordering::Relaxed)
        {
            tracing::warn!(
                "unable to notify the service manager on $NOTIFY_SOCKET since {e} (further failures are not logged)"
            );
        }
    }

    /// `READY=1`: the sockets and ports are open (systemd starts the units ordered after this
    /// one and arms `WatchdogSec=`).
    pub fn ready(&self) {
        self.send(&[NotifyState::Ready]);
    }

    /// `STATUS=…` (shown by `systemctl status`). Newlines become spaces.
    pub fn status(&self, text: &str) {
        if text.contains('\n') {
            let one_line = text.replace('\n', " ");
            self.send(&[NotifyState::Status(&one_line)]);
        } else {
            self.send(&[NotifyState::Status(text)]);
        }
    }

    /// `STOPPING=1`: an orderly stop has begun.
    pub fn stopping(&self) {
        self.send(&[NotifyState::Stopping]);
    }

    /// One `WATCHDOG=1` ping.
    pub fn watchdog(&self) {
        self.send(&[NotifyState::Watchdog]);
    }

    /// The watchdog interval systemd expects pings within (`WATCHDOG_USEC`), if armed.
    pub fn watchdog_interval(&self) -> Option<Duration> {
        self.watchdog
    }

    /// Starts a helper thread that calls `alive()` every half watchdog interval and sends
    /// `WATCHDOG=1` only when it returns true, i.e. when the process's main loop advanced since
    /// the previous call ([`Heartbeat::advanced`]). A stalled loop therefore stops the pings and
    /// systemd restarts the process. Without a watchdog (or without `NOTIFY_SOCKET`) no thread is
    /// started. The thread ends when the returned guard is dropped.
    pub fn spawn_watchdog(
        &self,
        mut alive: impl FnMut() -> bool + Send + 'static,
    ) -> std::io::Result<WatchdogGuard> {
        let Some(interval) = self.watchdog else {
            return Ok(WatchdogGuard {
                stop: None,
                thread: None,
            });
        };
        let half = interval / 2;
        let me = self.clone();
        let (stop_tx, stop_rx) = mpsc::channel::<()>();
        let thread = std::thread::Builder::new()
            .name(format!("{}-watchdog", process_name()))
            .spawn(move || {
                // a message or a dropped sender (the guard) ends the thread at once
                while let Err(RecvTimeoutError::Timeout) = stop_rx.recv_timeout(half) {
                    if alive() {
                        me.watchdog();
                    }
                }
            })?;
        Ok(WatchdogGuard {
            stop: Some(stop_tx),
            thread: Some(thread),
        })
    }
}

/// Keeps the watchdog thread of [`Notifier::spawn_watchdog`] running; dropping it tells the thread
/// to end (it wakes at once) without waiting for it: a send to a service manager that does not read
/// its socket blocks, and must not hold up the process's exit.
#[derive(Debug)]
pub struct WatchdogGuard {
    stop: Option<mpsc::Sender<()>>,
    thread: Option<JoinHandle<()>>,
}

impl WatchdogGuard {
    /// True when a watchdog thread runs.
    pub fn is_running(&self) -> bool {
        self.thread.is_some()
    }
}

impl Drop for WatchdogGuard {
    fn drop(&mut self) {
        drop(self.stop.take());
        drop(self.thread.take());
    }
}

/// A loop counter the main loop bumps every iteration and the watchdog thread watches. `beat` is
/// one relaxed atomic add: no lock, no syscall, so even the servo's RT thread may call it.
#[derive(Debug, Clone, Default)]
pub struct Heartbeat(Arc<AtomicU64>);

impl Heartbeat {
    /// A counter at 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// One iteration of the loop.
    #[inline]
    pub fn beat(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }

    /// Iterations so far.
    pub fn count(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }

    /// A check for [`Notifier::spawn_watchdog`]: true when [`beat`](Self::beat) was called since
    /// the check's previous call (or since this function, for the first call).
    pub fn advanced(&self) -> impl FnMut() -> bool + Send + 'static {
        let counter = self.0.clone();
        let mut last = counter.load(Ordering::Relaxed);
        move || {
            let now = counter.load(Ordering::Relaxed);
            let moved = now != last;
            last = now;
            moved
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    fn invalid_config() -> ConfigError {
        crate::Config::from_toml_str("[limits]\ntcp_speed_max_mps = 0.5\n", "bad.toml").unwrap_err()
    }

    #[test]
    fn config_errors_map_to_78_wherever_they_are_in_the_chain() {
        let direct = anyhow::Error::new(invalid_config());
        assert_eq!(exit_code_for(&direct), EXIT_CONFIG);
        let with_context = Err::<(), _>(invalid_config())
            .context("unable to start fri-servo")
            .unwrap_err();
        assert_eq!(exit_code_for(&with_context), EXIT_CONFIG);
        let nested = with_context.context("outer");
        assert_eq!(exit_code_for(&nested), EXIT_CONFIG);

        #[derive(Debug, thiserror::Error)]
        #[error("unable to start since the config is bad")]
        struct Wrapper(#[source] ConfigError);
        let as_source = anyhow::Error::new(Wrapper(invalid_config()));
        assert_eq!(exit_code_for(&as_source), EXIT_CONFIG);
    }

    #[test]
    fn unavailable_maps_to_69_and_the_rest_to_1() {
        let io = std::io::Error::from(std::io::ErrorKind::AddrInUse);
        let e = Err::<(), _>(io)
            .context(Unavailable::new("unable to bind the FRI UDP port 49938"))
            .context("unable to start fri-servo")
            .unwrap_err();
        assert_eq!(exit_code_for(&e), EXIT_UNAVAILABLE);
        assert!(format!("{e:#}").contains("FRI UDP port 49938"));
        assert_eq!(
            exit_code_for(&anyhow::Error::new(Unavailable::new("camera"))),
            EXIT_UNAVAILABLE
        );
        assert_eq!(exit_code_for(&anyhow::anyhow!("boom")), EXIT_FAILURE);
        // a configuration error outranks an unavailable device
        let both = anyhow::Error::new(invalid_config()).context(Unavailable::new("x"));
        assert_eq!(exit_code_for(&both), EXIT_CONFIG);
    }

    #[test]
    fn heartbeat_check_is_true_only_after_a_beat() {
        let hb = Heartbeat::new();
        let mut advanced = hb.advanced();
        assert!(!advanced());
        hb.beat();
        assert!(advanced());
        assert!(!advanced(), "no beat since the previous check");
        hb.beat();
        hb.beat();
        assert!(advanced());
        assert_eq!(hb.count(), 3);
    }

    #[test]
    fn journal_lines_carry_the_priority_and_no_timestamp() {
        use std::sync::Mutex;
        #[derive(Clone, Default)]
        struct Buf(Arc<Mutex<Vec<u8>>>);
        impl std::io::Write for Buf {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let buf = Buf::default();
        let w = buf.clone();
        let sub = tracing_subscriber::fmt()
            .with_writer(move || w.clone())
            .with_ansi(false)
            .event_format(JournalFormat)
            .finish();
        tracing::subscriber::with_default(sub, || {
            tracing::warn!(port = 49938, "FRI port held");
            tracing::error!("bad config");
            tracing::info!("ready");
        });
        let out = String::from_utf8(buf.0.lock().unwrap().clone()).unwrap();
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines.len(), 3, "{out}");
        assert!(
            lines[0].starts_with("<4>rt_config::lifecycle::tests: FRI port held"),
            "{out}"
        );
        assert!(lines[0].contains("port=49938"), "{out}");
        assert!(
            lines[1].starts_with("<3>") && lines[2].starts_with("<6>"),
            "{out}"
        );
        assert_eq!(parse_journal_stream("8:123456"), Some((8, 123456)));
        assert_eq!(parse_journal_stream("8-123"), None);
    }

    #[test]
    fn disabled_notifier_starts_no_watchdog_thread() {
        let n = Notifier::disabled();
        assert!(!n.is_enabled());
        assert_eq!(n.watchdog_interval(), None);
        let g = n.spawn_watchdog(|| true).unwrap();
        assert!(!g.is_running());
        n.ready();
        n.status("x");
        n.stopping();
    }
}
