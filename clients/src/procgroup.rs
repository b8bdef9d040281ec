//! Child processes that never outlive their owner: for the simulation harness and the tests (a
//! production process never starts another; systemd does that on a cell).
//!
//! A [`ManagedChild`] is started with `PR_SET_PDEATHSIG = SIGKILL` (so it dies with the thread
//! that started it, even if the owner is SIGKILLed), is reaped when dropped (an un-reaped zombie
//! keeps its iceoryx2 node looking alive, realtime.md §1.8), and has its stdout read line by line
//! on a helper thread, so JSON lines such as `{"fri_port": N}` can be waited for. Its stderr goes
//! to a log file or is inherited. A [`ProcGroup`] owns several and stops them in reverse start
//! order (SIGTERM, then SIGKILL after a grace period) when dropped.
//!
//! ```no_run
//! use std::time::Duration;
//! use tidyarm_client::procgroup::{ProcGroup, ProcSpec};
//! let mut group = ProcGroup::new();
//! let servo = group
//!     .spawn(ProcSpec::new("fri-servo", "target/debug/fri-servo").args(["--config", "config/tidyarm.toml"]))
//!     .unwrap();
//! let port = group.get_mut(servo).wait_json_u64("fri_port", Duration::from_secs(20)).unwrap();
//! # let _ = port;
//! // dropping `group` stops every child
//! ```
//!
//! Caveat of `PR_SET_PDEATHSIG`: it fires when the *thread* that spawned the child exits. Spawn
//! from a thread that lives as long as the child should (the main thread, or a test's thread).

use std::ffi::OsString;
use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

/// Errors of starting and talking to children.
#[derive(Debug, thiserror::Error)]
pub enum ProcError {
    /// The executable could not be started.
    #[error("unable to start {name} ({exe}) since {source}")]
    Spawn {
        /// Child name.
        name: String,
        /// Executable.
        exe: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The stderr log file could not be created.
    #[error("unable to create the log file {path} of {name} since {source}")]
    Log {
        /// Child name.
        name: String,
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The child printed no matching JSON line in time.
    #[error("{name} printed no JSON line with {what} within {timeout:?}")]
    Timeout {
        /// Child name.
        name: String,
        /// What was waited for.
        what: String,
        /// The wait.
        timeout: Duration,
    },
    /// The child exited before printing the line.
    #[error("{name} exited ({status}) before printing a JSON line with {what}")]
    Exited {
        /// Child name.
        name: String,
        /// What was waited for.
        what: String,
        /// Exit status, as text.
        status: String,
    },
    /// A JSON value had the wrong type.
    #[error("{name} printed {key} = {value}, which is not {expected}")]
    BadValue {
        /// Child name.
        name: String,
        /// Key.
        key: String,
        /// The line.
        value: String,
        /// Expected type.
        expected: &'static str,
    },
    /// A binary was not found.
    #[error("unable to find the {name} binary next to {beside} (build it: cargo build -p {name})")]
    NotFound {
        /// Binary.
        name: String,
        /// Where it was looked for.
        beside: PathBuf,
    },
}

/// Where a child's stderr goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StderrTo {
    /// The owner's stderr.
    Inherit,
    /// A file (created, truncated).
    File(PathBuf),
    /// Discarded.
    Null,
}

/// How to start one child.
#[derive(Debug, Clone)]
pub struct ProcSpec {
    /// Name for messages and logs.
    pub name: String,
    /// Executable.
    pub exe: PathBuf,
    /// Arguments.
    pub args: Vec<OsString>,
    /// Extra environment variables.
    pub env: Vec<(OsString, OsString)>,
    /// Working directory (default: the owner's).
    pub cwd: Option<PathBuf>,
    /// Where stderr goes.
    pub stderr: StderrTo,
    /// Grace period between SIGTERM and SIGKILL when stopping.
    pub stop_grace: Duration,
}

impl ProcSpec {
    /// A child `name` running `exe` with no arguments, stderr inherited, 3 s stop grace.
    pub fn new(name: impl Into<String>, exe: impl Into<PathBuf>) -> Self {
        Self {
            name: name.into(),
            exe: exe.into(),
            args: Vec::new(),
            env: Vec::new(),
            cwd: None,
            stderr: StderrTo::Inherit,
            stop_grace: Duration::from_secs(3),
        }
    }
    /// Appends arguments.
    pub fn args<I, S>(mut self, args: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: Into<OsString>,
    {
        self.args.extend(args.into_iter().map(Into::into));
        self
    }
    /// Adds an environment variable.
    pub fn env(mut self, key: impl Into<OsString>, value: impl Into<OsString>) -> Self {
        self.env.push((key.into(), value.into()));
        self
    }
    /// Sets the working directory.
    pub fn cwd(mut self, dir: impl Into<PathBuf>) -> Self {
        self.cwd = Some(dir.into());
        self
    }
    /// Sends stderr to a file.
    pub fn stderr_to(mut self, path: impl Into<PathBuf>) -> Self {
        self.stderr = StderrTo::File(path.into());
        self
    }
    /// Sets where stderr goes.
    pub fn stderr(mut self, to: StderrTo) -> Self {
        self.stderr = to;
        self
    }
    /// Sets the SIGTERM → SIGKILL grace period.
    pub fn stop_grace(mut self, grace: Duration) -> Self {
        self.stop_grace = grace;
        self
    }
    /// The command line, for logs (`exe arg arg …`).
    pub fn command_line(&self) -> String {
        std::iter::once(self.exe.display().to_string())
            .chain(self.args.iter().map(|a| a.to_string_lossy().into_owned()))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// One child process: killed and reaped when dropped, stdout collected line by line.
pub struct ManagedChild {
    spec: ProcSpec,
    child: Option<Child>,
    lines: Receiver<String>,
    seen: Vec<String>,
    status: Option<ExitStatus>,
}

impl ManagedChild {
    /// Starts a child.
    pub fn spawn(spec: ProcSpec) -> Result<Self, ProcError> {
        let mut cmd = Command::new(&spec.exe);
        cmd.args(&spec.args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped());
        for (k, v) in &spec.env {
            cmd.env(k, v);
        }
        if let Some(d) = &spec.cwd {
            cmd.current_dir(d);
        }
        match &spec.stderr {
            StderrTo::Inherit => {
                cmd.stderr(Stdio::inherit());
            }
            StderrTo::Null => {
                cmd.stderr(Stdio::null());
            }
            StderrTo::File(p) => {
                let f = std::fs::File::create(p).map_err(|source| ProcError::Log {
                    name: spec.name.clone(),
                    path: p.clone(),
                    source,
                })?;
                cmd.stderr(Stdio::from(f));
            }
        }
        // SAFETY: between fork and exec only async-signal-safe calls (prctl, getppid, _exit).
        let owner = unsafe { libc::getpid() };
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The owner died between fork and prctl: the signal will never come.
                if libc::getppid() != owner {
                    libc::_exit(1);
                }
                Ok(())
            });
        }
        let mut child = cmd.spawn().map_err(|source| ProcError::Spawn {
            name: spec.name.clone(),
            exe: spec.exe.clone(),
            source,
        })?;
        let out = child.stdout.take().expect("stdout is piped");
        let (tx, rx) = channel();
        std::thread::Builder::new()
            .name(format!("stdout-{}", spec.name))
            .spawn(move || {
                for l in BufReader::new(out).lines().map_while(Result::ok) {
                    if tx.send(l).is_err() {
                        break;
                    }
                }
            })
            .map_err(|source| ProcError::Spawn {
                name: spec.name.clone(),
                exe: spec.exe.clone(),
                source,
            })?;
        Ok(Self {
            spec,
            child: Some(child),
            lines: rx,
            seen: Vec::new(),
            status: None,
        })
    }

    /// The child's name.
    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// How it was started.
    pub fn spec(&self) -> &ProcSpec {
        &self.spec
    }

    /// Process id (0 once reaped).
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// Every stdout line read so far (call [`drain_stdout`](Self::drain_stdout) first for the newest).
    pub fn stdout_lines(&self) -> &[String] {
        &self.seen
    }

    /// Reads whatever stdout lines have arrived.
    pub fn drain_stdout(&mut self) -> &[String] {
        while let Ok(l) = self.lines.try_recv() {
            self.seen.push(l);
        }
        &self.seen
    }

    /// The first stdout JSON line (already seen or arriving within `timeout`) that `pred` accepts.
    pub fn wait_json(
        &mut self,
        what: &str,
        timeout: Duration,
        pred: impl Fn(&serde_json::Value) -> bool,
    ) -> Result<serde_json::Value, ProcError> {
        let parse = |l: &str| {
            serde_json::from_str::<serde_json::Value>(l)
                .ok()
                .filter(&pred)
        };
        if let Some(v) = self.seen.iter().find_map(|l| parse(l)) {
            return Ok(v);
        }
        let end = Instant::now() + timeout;
        loop {
            match self
                .lines
                .recv_timeout(end.saturating_duration_since(Instant::now()))
            {
                Ok(l) => {
                    let v = parse(&l);
                    self.seen.push(l);
                    if let Some(v) = v {
                        return Ok(v);
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    return Err(ProcError::Timeout {
                        name: self.spec.name.clone(),
                        what: what.to_string(),
                        timeout,
                    });
                }
                Err(RecvTimeoutError::Disconnected) => {
                    let status = self
                        .wait_timeout(Duration::from_secs(1))
                        .map_or_else(|| "still running".to_string(), |s| s.to_string());
                    return Err(ProcError::Exited {
                        name: self.spec.name.clone(),
                        what: what.to_string(),
                        status,
                    });
                }
            }
        }
    }

    /// The value of `key` in the first stdout JSON line that has it.
    pub fn wait_json_key(
        &mut self,
        key: &str,
        timeout: Duration,
    ) -> Result<serde_json::Value, ProcError> {
        let v = self.wait_json(&format!("\"{key}\""), timeout, |v| v.get(key).is_some())?;
        Ok(v[key].clone())
    }

    /// [`wait_json_key`](Self::wait_json_key) for an unsigned integer (a port, a pid).
    pub fn wait_json_u64(&mut self, key: &str, timeout: Duration) -> Result<u64, ProcError> {
        let v = self.wait_json_key(key, timeout)?;
        v.as_u64().ok_or_else(|| ProcError::BadValue {
            name: self.spec.name.clone(),
            key: key.to_string(),
            value: v.to_string(),
            expected: "an unsigned integer",
        })
    }

    /// Sends a signal (no effect once reaped).
    pub fn signal(&self, sig: libc::c_int) {
        if let Some(c) = &self.child {
            // SAFETY: kill(2) on our own, not yet reaped child.
            unsafe { libc::kill(c.id() as libc::pid_t, sig) };
        }
    }

    /// Whether it is still running (reaps it if it exited).
    pub fn running(&mut self) -> bool {
        self.try_wait().is_none() && self.child.is_some()
    }

    /// Its exit status if it exited (reaped), else `None`.
    pub fn try_wait(&mut self) -> Option<ExitStatus> {
        if self.status.is_some() {
            return self.status;
        }
        let c = self.child.as_mut()?;
        if let Ok(Some(s)) = c.try_wait() {
            self.status = Some(s);
        }
        self.status
    }

    /// Waits up to `timeout` for it to exit.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let end = Instant::now() + timeout;
        loop {
            if let Some(s) = self.try_wait() {
                return Some(s);
            }
            if self.child.is_none() || Instant::now() >= end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// SIGKILL and reap.
    pub fn kill(&mut self) -> Option<ExitStatus> {
        if self.try_wait().is_none()
            && let Some(c) = self.child.as_mut()
        {
            let _ = c.kill();
            self.status = c.wait().ok();
        }
        self.collect_stdout();
        self.status
    }

    /// SIGTERM, then SIGKILL after `grace`; reaped either way.
    pub fn terminate(&mut self, grace: Duration) -> Option<ExitStatus> {
        if self.try_wait().is_some() || self.child.is_none() {
            return self.status;
        }
        self.signal(libc::SIGTERM);
        if self.wait_timeout(grace).is_none() {
            return self.kill();
        }
        self.collect_stdout();
        self.status
    }

    /// Stops it with its spec's grace period.
    pub fn stop(&mut self) -> Option<ExitStatus> {
        let grace = self.spec.stop_grace;
        self.terminate(grace)
    }

    fn collect_stdout(&mut self) {
        while let Ok(l) = self.lines.recv_timeout(Duration::from_millis(50)) {
            self.seen.push(l);
        }
    }
}

impl Drop for ManagedChild {
    fn drop(&mut self) {
        if self.try_wait().is_none() && self.child.is_some() {
            self.stop();
        }
    }
}

/// Index of a child in its [`ProcGroup`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ChildId(usize);

/// Children started together and stopped together (reverse start order) when the group drops.
#[derive(Default)]
pub struct ProcGroup {
    children: Vec<ManagedChild>,
}

impl ProcGroup {
    /// An empty group.
    pub fn new() -> Self {
        Self::default()
    }

    /// Starts a child in the group.
    pub fn spawn(&mut self, spec: ProcSpec) -> Result<ChildId, ProcError> {
        let c = ManagedChild::spawn(spec)?;
        self.children.push(c);
        Ok(ChildId(self.children.len() - 1))
    }

    /// A child.
    pub fn get(&self, id: ChildId) -> &ManagedChild {
        &self.children[id.0]
    }

    /// A child, mutably.
    pub fn get_mut(&mut self, id: ChildId) -> &mut ManagedChild {
        &mut self.children[id.0]
    }

    /// The child named `name` (the first started under it).
    pub fn find(&self, name: &str) -> Option<ChildId> {
        self.children
            .iter()
            .position(|c| c.name() == name)
            .map(ChildId)
    }

    /// Stops a child and starts it again with the same spec (same id); returns the new pid.
    pub fn restart(&mut self, id: ChildId) -> Result<u32, ProcError> {
        let spec = self.children[id.0].spec.clone();
        self.children[id.0].stop();
        self.children[id.0] = ManagedChild::spawn(spec)?;
        Ok(self.children[id.0].pid())
    }

    /// Children that exited, with their status (reaps them).
    pub fn exited(&mut self) -> Vec<(String, ExitStatus)> {
        self.children
            .iter_mut()
            .filter_map(|c| c.try_wait().map(|s| (c.name().to_string(), s)))
            .collect()
    }

    /// Stops every child in reverse start order.
    pub fn stop_all(&mut self) {
        for c in self.children.iter_mut().rev() {
            c.stop();
        }
    }

    /// Number of children.
    pub fn len(&self) -> usize {
        self.children.len()
    }

    /// True when the group holds no child.
    pub fn is_empty(&self) -> bool {
        self.children.is_empty()
    }
}

impl Drop for ProcGroup {
    fn drop(&mut self) {
        self.stop_all();
    }
}

/// A workspace binary next to the running executable (`target/<profile>/`), also from a test
/// executable in `target/<profile>/deps/`.
pub fn sibling_binary(name: &str) -> Result<PathBuf, ProcError> {
    let me = std::env::current_exe().unwrap_or_default();
    let mut dir = me.parent().map(Path::to_path_buf).unwrap_or_default();
    for _ in 0..2 {
        let p = dir.join(name);
        if p.is_file() {
            return Ok(p);
        }
        dir = dir.parent().map(Path::to_path_buf).unwrap_or_default();
    }
    Err(ProcError::NotFound {
        name: name.to_string(),
        beside: me,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str) -> ProcSpec {
        ProcSpec::new("sh", "/bin/sh").args(["-c", script])
    }

    #[test]
    fn json_lines_are_waited_for_and_kept() {
        let mut c = ManagedChild::spawn(sh(
            "echo not json; echo '{\"port\": 41}'; echo '{\"pty\": \"/dev/pts/9\"}'; exec sleep 5",
        ))
        .unwrap();
        assert_eq!(c.wait_json_u64("port", Duration::from_secs(5)).unwrap(), 41);
        assert_eq!(
            c.wait_json_key("pty", Duration::from_secs(5)).unwrap(),
            "/dev/pts/9"
        );
        // An earlier line is found again.
        assert_eq!(c.wait_json_u64("port", Duration::ZERO).unwrap(), 41);
        let e = c
            .wait_json_u64("pty", Duration::ZERO)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not an unsigned integer"), "{e}");
        assert!(c.running());
        let s = c.terminate(Duration::from_secs(2)).unwrap();
        assert!(!s.success());
        assert!(!c.running());
    }

    #[test]
    fn an_early_exit_is_reported_with_its_status() {
        let mut c = ManagedChild::spawn(sh("echo hi; exit 3")).unwrap();
        let e = c
            .wait_json_u64("fri_port", Duration::from_secs(5))
            .unwrap_err();
        assert!(
            matches!(&e, ProcError::Exited { status, .. } if status.contains('3')),
            "{e}"
        );
        let e = ManagedChild::spawn(ProcSpec::new("nope", "/nonexistent/binary")).err();
        assert!(matches!(e, Some(ProcError::Spawn { .. })));
    }

    #[test]
    fn a_child_that_ignores_sigterm_is_killed_after_its_grace() {
        let mut g = ProcGroup::new();
        let id = g
            .spawn(
                sh("trap '' TERM; echo '{\"up\": 1}'; while true; do sleep 0.05; done")
                    .stop_grace(Duration::from_millis(300)),
            )
            .unwrap();
        g.get_mut(id)
            .wait_json_u64("up", Duration::from_secs(5))
            .unwrap();
        let t = Instant::now();
        let s = g.get_mut(id).stop().unwrap();
        assert!(t.elapsed() >= Duration::from_millis(250));
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(s.signal(), Some(libc::SIGKILL));
    }

    #[test]
    fn restart_keeps_the_id_and_gives_a_new_process() {
        let mut g = ProcGroup::new();
        let id = g.spawn(sh("echo '{\"up\": 1}'; exec sleep 30")).unwrap();
        let first = g.get(id).pid();
        let second = g.restart(id).unwrap();
        assert_ne!(first, second);
        assert_eq!(g.find("sh"), Some(id));
        g.get_mut(id)
            .wait_json_u64("up", Duration::from_secs(5))
            .unwrap();
        g.stop_all();
        assert_eq!(g.exited().len(), 1);
    }

    #[test]
    fn a_child_dies_with_the_thread_that_started_it() {
        // PR_SET_PDEATHSIG fires when the spawning thread ends: a child started (and then
        // forgotten, so no drop kills it) on a thread that exits must be killed by the kernel.
        let pid = std::thread::spawn(|| {
            let c = ManagedChild::spawn(sh("sleep 30")).unwrap();
            let pid = c.pid();
            std::mem::forget(c);
            pid
        })
        .join()
        .unwrap();
        let end = Instant::now() + Duration::from_secs(5);
        let mut status = 0;
        loop {
            // SAFETY: waitpid on our own child, non-blocking.
            let r = unsafe { libc::waitpid(pid as libc::pid_t, &mut status, libc::WNOHANG) };
            if r == pid as libc::pid_t {
                break;
            }
            assert!(Instant::now() < end, "child {pid} outlived its thread");
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(libc::WIFSIGNALED(status));
        assert_eq!(libc::WTERMSIG(status), libc::SIGKILL);
    }
}
