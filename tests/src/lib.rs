//! Helpers for tidyarm's process-level integration tests (`tests/tests/*.rs`): locating (and
//! building once) the workspace binaries, running them as child processes that are always reaped
//! (`tidyarm_client::procgroup::ManagedChild`), reading their JSON stdout lines, unique iceoryx2
//! prefixes and config variants. The rigs drive the servo through `tidyarm_client::motion`.
//!
//! ```no_run
//! use tidyarm_tests::{Proc, bin, repo_root};
//! let mut servo = Proc::spawn(bin("fri-servo", "fri-servo"), &["--fri-port", "0"]).unwrap();
//! let port = servo.wait_json_key("fri_port", std::time::Duration::from_secs(20)).unwrap();
//! ```

pub mod notify;
pub mod servo_rig;
pub mod sim_rig;

use anyhow::Result;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};
use std::time::Duration;
use tidyarm_client::procgroup::{ManagedChild, ProcSpec};

/// The repository root (parent of this crate).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// `config/tidyarm.toml`.
pub fn config_path() -> PathBuf {
    repo_root().join("config").join("tidyarm.toml")
}

/// The directory holding the workspace binaries of the profile the tests were built with
/// (`target/<profile>`, the parent of the test executable's `deps/`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test exe path");
    let deps = exe.parent().expect("exe dir");
    if deps.file_name().is_some_and(|n| n == "deps") {
        deps.parent().unwrap().to_path_buf()
    } else {
        deps.to_path_buf()
    }
}

fn profile_args(dir: &Path) -> Vec<String> {
    match dir.file_name().and_then(|n| n.to_str()) {
        Some("debug") | None => vec![],
        Some("release") => vec!["--release".into()],
        Some(p) => vec!["--profile".into(), p.into()],
    }
}

/// Path of binary `name` of package `package`, building the package (once per test process)
/// with the tests' profile so the binary is current.
pub fn bin(package: &str, name: &str) -> PathBuf {
    bins(&[(package, name)]).remove(0)
}

/// Paths of the binaries `(package, name)`, building their packages in one cargo run (once per
/// test process and set of packages) with the tests' profile so the binaries are current.
pub fn bins(list: &[(&str, &str)]) -> Vec<PathBuf> {
    static BUILT: OnceLock<Mutex<HashMap<String, Result<(), String>>>> = OnceLock::new();
    let dir = bin_dir();
    let mut packages: Vec<&str> = list.iter().map(|b| b.0).collect();
    packages.sort_unstable();
    packages.dedup();
    let key = packages.join(" ");
    let m = BUILT.get_or_init(|| Mutex::new(HashMap::new()));
    let mut g = m.lock().unwrap_or_else(|e| e.into_inner());
    let r = g.entry(key.clone()).or_insert_with(|| {
        if std::env::var_os("TIDYARM_TESTS_NO_BUILD").is_some() {
            return Ok(());
        }
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let target_dir = dir.parent().map(Path::to_path_buf);
        let mut c = Command::new(cargo);
        c.current_dir(repo_root()).args(["build", "-q"]);
        for p in &packages {
            c.args(["-p", p]);
        }
        c.arg("--bins").args(profile_args(&dir));
        if let Some(t) = target_dir {
            c.env("CARGO_TARGET_DIR", t);
        }
        match c.status() {
            Ok(s) if s.success() => Ok(()),
            Ok(s) => Err(format!("cargo build of {key} failed: {s}")),
            Err(e) => Err(format!("unable to run cargo build of {key}: {e}")),
        }
    });
    list.iter()
        .map(|(package, name)| {
            let path = dir.join(name);
            if let Err(e) = r.as_ref()
                && !path.exists()
            {
                panic!("binary {name} of {package} unavailable: {e}");
            }
            path
        })
        .collect()
}

/// `tidyarm-sim`, with every process it starts for a cell with the supervisor attached built
/// beside it (fri-servo, robot-sim, camera-grabber, planner, supervisor, recorder).
pub fn harness_with_cell_binaries() -> PathBuf {
    cell_binaries();
    bin("tidyarm-harness", "tidyarm-sim")
}

/// Builds the cell's processes and the supervisor (what `SimCell` and an attached supervisor
/// start), once per test process.
pub fn cell_binaries() {
    for p in [
        "fri-servo",
        "robot-sim",
        "camera-grabber",
        "planner",
        "supervisor",
        "recorder",
    ] {
        let _ = bin(p, p);
    }
}

/// A unique iceoryx2 prefix for one test.
pub fn unique_prefix(test: &str) -> String {
    shared_types::ipc::IpcSetup::unique_for_test(test).prefix
}

/// A child process of a test: a [`ManagedChild`] (PDEATHSIG, stdout JSON lines collected) started
/// in the repository root with stderr inherited, SIGKILLed and reaped when dropped (reaping
/// matters: an un-reaped zombie keeps its iceoryx2 node looking alive).
pub struct Proc {
    child: ManagedChild,
}

impl Proc {
    /// Spawns `exe args…` with stdout piped (stderr inherited), working directory = repo root.
    pub fn spawn(exe: impl AsRef<Path>, args: &[&str]) -> Result<Self> {
        Self::spawn_env(exe, args, &[])
    }

    /// [`Proc::spawn`] with extra environment variables.
    pub fn spawn_env(
        exe: impl AsRef<Path>,
        args: &[&str],
        env: &[(String, String)],
    ) -> Result<Self> {
        let exe = exe.as_ref();
        let name = exe
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let mut spec = ProcSpec::new(name, exe).args(args).cwd(repo_root());
        for (k, v) in env {
            spec = spec.env(k, v);
        }
        Ok(Self {
            child: ManagedChild::spawn(spec)?,
        })
    }

    /// Name for messages (the executable's file name).
    pub fn name(&self) -> &str {
        self.child.name()
    }

    /// The managed child.
    pub fn child(&mut self) -> &mut ManagedChild {
        &mut self.child
    }

    /// Every stdout line read so far.
    pub fn seen(&mut self) -> &[String] {
        self.child.drain_stdout()
    }

    /// Waits for a stdout JSON line holding `key` and returns its value as u64.
    pub fn wait_json_key(&mut self, key: &str, timeout: Duration) -> Result<u64> {
        Ok(self.child.wait_json_u64(key, timeout)?)
    }

    /// Waits for a stdout JSON line satisfying `pred`.
    pub fn wait_json(
        &mut self,
        pred: impl Fn(&serde_json::Value) -> bool,
        timeout: Duration,
    ) -> Result<serde_json::Value> {
        Ok(self
            .child
            .wait_json("a matching JSON line", timeout, pred)?)
    }

    /// Process id (0 once reaped).
    pub fn pid(&self) -> u32 {
        self.child.pid()
    }

    /// SIGKILL and reap.
    pub fn kill(&mut self) {
        self.child.kill();
    }

    /// SIGTERM, then wait up to `timeout` (SIGKILL after). Returns the exit success.
    pub fn terminate(&mut self, timeout: Duration) -> bool {
        self.child.terminate(timeout).is_some_and(|s| s.success())
    }

    /// True while running.
    pub fn running(&mut self) -> bool {
        self.child.running()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill();
    }
}

/// A copy of `config/tidyarm.toml` with `section.key = value` lines replaced (or added), written
/// to a temp file; returns its path. `value` is TOML text (`"\"piaggio\""`, `0.001`, `true`).
pub fn config_variant(tag: &str, edits: &[(&str, &str, &str)]) -> PathBuf {
    let text = std::fs::read_to_string(config_path()).expect("config/tidyarm.toml");
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for (section, key, value) in edits {
        let header = format!("[{section}]");
        let start = lines
            .iter()
            .position(|l| l.trim() == header)
            .unwrap_or_else(|| {
                lines.push(header.clone());
                lines.len() - 1
            });
        let end = lines[start + 1..]
            .iter()
            .position(|l| l.trim_start().starts_with('['))
            .map_or(lines.len(), |p| start + 1 + p);
        let new = format!("{key} = {value}");
        match (start + 1..end).find(|&i| {
            let t = lines[i].trim_start();
            t.starts_with(key) && t[key.len()..].trim_start().starts_with('=')
        }) {
            Some(i) => lines[i] = new,
            None => lines.insert(start + 1, new),
        }
    }
    let dir = std::env::temp_dir().join(format!("tidyarm-tests-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let p = dir.join(format!("{tag}.toml"));
    std::fs::write(&p, lines.join("\n") + "\n").expect("write config variant");
    p
}

/// A temp file path for outputs (stats JSON …).
pub fn temp_path(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tidyarm-tests-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_variant_replaces_and_adds_keys() {
        let p = config_variant(
            "unit",
            &[
                ("fri", "krl_convention", "\"piaggio\""),
                ("servo", "new_key_for_test", "1"),
            ],
        );
        let t = std::fs::read_to_string(p).unwrap();
        assert!(t.contains("krl_convention = \"piaggio\""));
        assert!(!t.contains("krl_convention = \"stanford\""));
        assert!(t.contains("new_key_for_test = 1"));
    }
}
