//! A fake systemd notification socket for lifecycle tests (DESIGN.md §9): a Unix datagram socket
//! the test binds, handed to a child as `NOTIFY_SOCKET` (with `WATCHDOG_USEC`), and the
//! `READY=1` / `STATUS=` / `WATCHDOG=1` / `STOPPING=1` lines it receives.
//!
//! ```no_run
//! use std::time::Duration;
//! use tidyarm_tests::{bin, notify::expect_ready_and_watchdog, unique_prefix};
//! let prefix = unique_prefix("planner_notify");
//! let (mut planner, mut sock) = expect_ready_and_watchdog(
//!     bin("planner", "planner"),
//!     &["serve", "--prefix", &prefix],
//!     Duration::from_millis(200),
//!     3,
//! )
//! .unwrap();
//! assert!(planner.terminate(Duration::from_secs(10)));
//! ```

use crate::Proc;
use anyhow::{Context, Result, anyhow};
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

/// The test's end of `$NOTIFY_SOCKET`. A reader thread drains the socket all the time: a
/// process's send to a full datagram queue blocks, so a test that stops reading for a while
/// (waiting for an exit) must not stall the child's notifying threads.
pub struct NotifySocket {
    path: PathBuf,
    rx: Receiver<String>,
    done: Arc<AtomicBool>,
    /// Every line received so far, in order (one datagram may carry several).
    pub lines: Vec<String>,
}

impl NotifySocket {
    /// Binds a fresh socket in the temp dir (a short path: `sun_path` holds 108 bytes).
    pub fn bind() -> Result<Self> {
        static N: AtomicU32 = AtomicU32::new(0);
        let path = std::env::temp_dir().join(format!(
            "tidyarm-notify-{}-{}.sock",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_file(&path);
        let sock = UnixDatagram::bind(&path)
            .with_context(|| format!("unable to bind {}", path.display()))?;
        sock.set_read_timeout(Some(Duration::from_millis(50)))?;
        let (tx, rx) = channel();
        let done = Arc::new(AtomicBool::new(false));
        let stop = done.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while !stop.load(Ordering::Relaxed) {
                if let Ok(n) = sock.recv(&mut buf) {
                    let text = String::from_utf8_lossy(&buf[..n]);
                    for l in text.lines().filter(|l| !l.is_empty()) {
                        if tx.send(l.to_string()).is_err() {
                            return;
                        }
                    }
                }
            }
        });
        Ok(Self {
            path,
            rx,
            done,
            lines: Vec::new(),
        })
    }

    /// The socket's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `NOTIFY_SOCKET` (and `WATCHDOG_USEC` when `watchdog` is given) for the child.
    pub fn env(&self, watchdog: Option<Duration>) -> Vec<(String, String)> {
        let mut env = vec![("NOTIFY_SOCKET".to_string(), self.path.display().to_string())];
        if let Some(w) = watchdog {
            env.push(("WATCHDOG_USEC".into(), w.as_micros().to_string()));
        }
        env
    }

    /// The next line, waiting at most `timeout` (also kept in [`NotifySocket::lines`]).
    pub fn next_line(&mut self, timeout: Duration) -> Option<String> {
        let l = self.rx.recv_timeout(timeout).ok()?;
        self.lines.push(l.clone());
        Some(l)
    }

    /// Waits for a line satisfying `pred` (skipping others) and returns it.
    pub fn wait_for(
        &mut self,
        what: &str,
        timeout: Duration,
        pred: impl Fn(&str) -> bool,
    ) -> Result<String> {
        let end = Instant::now() + timeout;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            match self.next_line(left) {
                Some(l) if pred(&l) => return Ok(l),
                Some(_) => {}
                None => {
                    return Err(anyhow!(
                        "no {what} within {timeout:?}; received so far: {:?}",
                        self.lines
                    ));
                }
            }
        }
    }

    /// Waits until `n` more lines equal to `line` arrived.
    pub fn wait_count(&mut self, line: &str, n: usize, timeout: Duration) -> Result<()> {
        let end = Instant::now() + timeout;
        for i in 0..n {
            let left = end.saturating_duration_since(Instant::now());
            self.wait_for(&format!("{line} #{}", i + 1), left, |l| l == line)?;
        }
        Ok(())
    }

    /// The lines that arrive during `window` (all of them, whatever they say).
    pub fn collect(&mut self, window: Duration) -> Vec<String> {
        let end = Instant::now() + window;
        let mut got = Vec::new();
        while let Some(l) = self.next_line(end.saturating_duration_since(Instant::now())) {
            got.push(l);
        }
        got
    }
}

impl Drop for NotifySocket {
    fn drop(&mut self) {
        self.done.store(true, Ordering::Relaxed);
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Starts `exe args…` with a fresh notification socket and a watchdog of `watchdog`, and waits
/// until it sent `READY=1` and then `pings` × `WATCHDOG=1` (within 60 s: the first start may
/// wait for a build). Returns the running process and the socket.
pub fn expect_ready_and_watchdog(
    exe: impl AsRef<Path>,
    args: &[&str],
    watchdog: Duration,
    pings: usize,
) -> Result<(Proc, NotifySocket)> {
    let mut sock = NotifySocket::bind()?;
    let mut p = Proc::spawn_env(exe, args, &sock.env(Some(watchdog)))?;
    let name = p.name().to_string();
    sock.wait_for(
        &format!("READY=1 from {name}"),
        Duration::from_secs(60),
        |l| l == "READY=1",
    )?;
    sock.wait_count(
        "WATCHDOG=1",
        pings,
        watchdog * 4 * pings as u32 + Duration::from_secs(10),
    )
    .with_context(|| format!("{name} sent READY=1 but too few WATCHDOG=1 pings"))?;
    if !p.running() {
        return Err(anyhow!("{name} exited after READY=1"));
    }
    Ok((p, sock))
}
