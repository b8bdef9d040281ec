//! Where a report came from: the build (git commit, dirty tree, crate version), the effective
//! configuration's SHA-256, the host, the command line and the start time. Every JSON report
//! carries it as `"provenance"` beside its `"schema": "tidyarm.<kind>/<n>"`; the Markdown reports
//! show [`Provenance::markdown_line`].
//!
//! The commit and the dirty flag come from `build.rs`: `dirty` is as of the last change of the
//! git index before the build (see there), and both are "unknown"/`null` in a build without git.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

/// The crate version (the workspace's).
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
/// The full commit hash of the build, or "unknown".
pub const GIT_COMMIT: &str = env!("TIDYARM_GIT_COMMIT");
/// `--version` of every binary: `0.1.0 (commit abc1234, dirty)`.
pub const VERSION_LINE: &str = env!("TIDYARM_VERSION_LINE");

/// Whether the build's tree differed from its commit (`None`: unknown, no git at build time).
pub fn git_dirty() -> Option<bool> {
    match env!("TIDYARM_GIT_DIRTY") {
        "true" => Some(true),
        "false" => Some(false),
        _ => None,
    }
}

/// The keys of the `"provenance"` object every report carries.
pub const PROVENANCE_KEYS: [&str; 7] = [
    "commit",
    "dirty",
    "version",
    "config_sha256",
    "host",
    "command_line",
    "started_at",
];
/// The keys of its `"host"` object.
pub const HOST_KEYS: [&str; 5] = ["kernel", "kernel_version", "cpu_model", "cores", "realtime"];

/// The host a report was made on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Host {
    /// The kernel release (`uname -r`).
    pub kernel: String,
    /// The kernel's build string (`uname -v`; names `PREEMPT_RT` on an RT kernel).
    pub kernel_version: String,
    /// The CPU's model name from `/proc/cpuinfo` ("unknown" when it names none).
    pub cpu_model: String,
    /// Online logical CPUs.
    pub cores: usize,
    /// `/sys/kernel/realtime` reads 1 (a PREEMPT_RT kernel); false when it is absent.
    pub realtime: bool,
}

impl Host {
    /// This host, read from `/proc` and `/sys`.
    pub fn current() -> Host {
        let read = |p: &str| {
            std::fs::read_to_string(p)
                .map(|s| s.trim().to_string())
                .ok()
        };
        Host {
            kernel: read("/proc/sys/kernel/osrelease").unwrap_or_else(|| "unknown".into()),
            kernel_version: read("/proc/sys/kernel/version").unwrap_or_else(|| "unknown".into()),
            cpu_model: read("/proc/cpuinfo")
                .and_then(|t| cpu_model_of(&t))
                .unwrap_or_else(|| "unknown".into()),
            cores: online_cpus(),
            realtime: read("/sys/kernel/realtime").is_some_and(|s| s == "1"),
        }
    }
}

/// The first `model name` (x86) or `Model`/`Hardware` (Arm boards) of `/proc/cpuinfo`.
fn cpu_model_of(cpuinfo: &str) -> Option<String> {
    ["model name", "Model", "Hardware", "cpu model"]
        .iter()
        .find_map(|key| {
            cpuinfo.lines().find_map(|l| {
                let (k, v) = l.split_once(':')?;
                (k.trim() == *key && !v.trim().is_empty()).then(|| v.trim().to_string())
            })
        })
}

fn online_cpus() -> usize {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    if n > 0 {
        n as usize
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }
}

/// Where a report came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The build's full git commit, or "unknown".
    pub commit: String,
    /// Whether the build's tree differed from the commit (as of the last index change before
    /// the build); `null` when unknown.
    pub dirty: Option<bool>,
    /// The crate version.
    pub version: String,
    /// SHA-256 (hex) of the effective configuration (see `rt_config::Config::effective_sha256`);
    /// `null` for a tool that reads no configuration.
    pub config_sha256: Option<String>,
    /// The host.
    pub host: Host,
    /// The process's arguments, the program first.
    pub command_line: Vec<String>,
    /// When the work began, RFC 3339 UTC with milliseconds.
    pub started_at: String,
}

impl Provenance {
    /// The provenance of work that began at `started` in this process.
    pub fn new(started: SystemTime, config_sha256: Option<String>) -> Provenance {
        Provenance {
            commit: GIT_COMMIT.to_string(),
            dirty: git_dirty(),
            version: VERSION.to_string(),
            config_sha256,
            host: Host::current(),
            command_line: std::env::args_os()
                .map(|a| a.to_string_lossy().into_owned())
                .collect(),
            started_at: rfc3339_utc(started),
        }
    }

    /// The provenance of this process's work: started when the process started.
    pub fn of_process(config_sha256: Option<String>) -> Provenance {
        Provenance::new(process_start_time(), config_sha256)
    }

    /// The one line the Markdown reports show.
    pub fn markdown_line(&self) -> String {
        let commit = self.commit.get(..12).unwrap_or(&self.commit);
        let dirty = match self.dirty {
            Some(true) => ", dirty tree",
            Some(false) => "",
            None => ", tree state unknown",
        };
        let config = match &self.config_sha256 {
            Some(h) => format!("config sha256 `{}…`", h.get(..16).unwrap_or(h)),
            None => "no config file".to_string(),
        };
        format!(
            "Provenance: tidyarm {} commit `{commit}`{dirty}; {config}; host kernel `{}`{}, {} × {}; started {}; command `{}`.",
            self.version,
            self.host.kernel,
            if self.host.realtime {
                " (PREEMPT_RT)"
            } else {
                ""
            },
            self.host.cpu_model,
            self.host.cores,
            self.started_at,
            self.command_line.join(" ").replace('`', "'"),
        )
    }
}

/// Adds `"schema"` and `"provenance"` at the top level of a report object (other keys stay).
pub fn stamp(report: &mut serde_json::Value, schema: &str, p: &Provenance) {
    if let Some(o) = report.as_object_mut() {
        o.insert("schema".into(), schema.into());
        o.insert(
            "provenance".into(),
            serde_json::to_value(p).unwrap_or(serde_json::Value::Null),
        );
    }
}

/// Checks that a report has `"schema": schema` and a `"provenance"` object with every field of
/// the right type; returns what is wrong.
pub fn check_report(report: &serde_json::Value, schema: &str) -> Result<Provenance, String> {
    if report.get("schema").and_then(|s| s.as_str()) != Some(schema) {
        return Err(format!(
            "\"schema\" is {:?}, not {schema:?}",
            report.get("schema")
        ));
    }
    let p = report
        .get("provenance")
        .and_then(|p| p.as_object())
        .ok_or("no \"provenance\" object")?;
    for k in PROVENANCE_KEYS {
        if !p.contains_key(k) {
            return Err(format!("\"provenance\" lacks \"{k}\""));
        }
    }
    let host = p["host"]
        .as_object()
        .ok_or("\"provenance.host\" is not an object")?;
    for k in HOST_KEYS {
        if !host.contains_key(k) {
            return Err(format!("\"provenance.host\" lacks \"{k}\""));
        }
    }
    let parsed: Provenance = serde_json::from_value(report["provenance"].clone())
        .map_err(|e| format!("\"provenance\" does not parse: {e}"))?;
    if parsed.commit.is_empty() || parsed.version.is_empty() || parsed.command_line.is_empty() {
        return Err("\"provenance\" has an empty commit, version or command line".into());
    }
    if let Some(h) = &parsed.config_sha256
        && (h.len() != 64 || !h.bytes().all(|b| b.is_ascii_hexdigit()))
    {
        return Err(format!("\"provenance.config_sha256\" {h:?} is no SHA-256"));
    }
    Ok(parsed)
}

/// SHA-256 of `bytes`, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// When this process started (from `/proc/self/stat` against `CLOCK_BOOTTIME`, to the kernel's
/// clock tick); now when that cannot be read.
pub fn process_start_time() -> SystemTime {
    let now = SystemTime::now();
    let start_ticks = std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            // fields after the parenthesised command name start with field 3; starttime is field 22
            let rest = &s[s.rfind(')')? + 1..];
            rest.split_whitespace().nth(19)?.parse::<u64>().ok()
        });
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec to write.
    let boot_ok = unsafe { libc::clock_gettime(libc::CLOCK_BOOTTIME, &mut ts) } == 0;
    match start_ticks {
        Some(t) if hz > 0 && boot_ok => {
            let since_boot = Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32);
            let started_after_boot = Duration::from_secs_f64(t as f64 / hz as f64);
            now.checked_sub(since_boot.saturating_sub(started_after_boot))
                .unwrap_or(now)
        }
        _ => now,
    }
}

/// `t` as RFC 3339 UTC with milliseconds (`2026-12-24T19:46:13.123Z`).
pub fn rfc3339_utc(t: SystemTime) -> String {
    let d = t.duration_since(UNIX_EPOCH).unwrap_or_default();
    let secs = d.as_secs();
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, day) = civil_from_days(days as i64);
    format!(
        "{y:04}-{m:02}-{day:02}T{:02}:{:02}:{:02}.{:03}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60,
        d.subsec_millis()
    )
}

/// (year, month, day) of a day count since 1970-01-01 (H. Hinnant's `civil_from_days`).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_are_rfc3339_utc() {
        assert_eq!(rfc3339_utc(UNIX_EPOCH), "1970-01-01T00:00:00.000Z");
        // 2000-02-29 (a leap day of a century year) 12:34:56.789
        let t = UNIX_EPOCH + Duration::from_millis(951_827_696_789);
        assert_eq!(rfc3339_utc(t), "2000-02-29T12:34:56.789Z");
        let t = UNIX_EPOCH + Duration::from_secs(1_798_156_800);
        assert_eq!(rfc3339_utc(t), "2026-12-25T00:00:00.000Z");
    }

    #[test]
    fn sha256_of_known_inputs() {
        assert_eq!(
            sha256_hex(b""),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn cpu_model_from_x86_and_arm_cpuinfo() {
        let x86 = "processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) CPU\n";
        assert_eq!(cpu_model_of(x86).as_deref(), Some("Intel(R) Xeon(R) CPU"));
        let arm = "processor\t: 0\nBogoMIPS\t: 108.00\n\nModel\t\t: Raspberry Pi 4 Model B\n";
        assert_eq!(cpu_model_of(arm).as_deref(), Some("Raspberry Pi 4 Model B"));
        assert_eq!(cpu_model_of("processor : 0\n"), None);
    }

    #[test]
    fn a_stamped_report_passes_the_check_and_a_partial_one_does_not() {
        let p = Provenance::of_process(Some(sha256_hex(b"config")));
        let started = process_start_time();
        assert!(started <= SystemTime::now());
        assert!(p.host.cores >= 1);
        assert!(!p.command_line.is_empty());
        let mut r = serde_json::json!({"kept": 1});
        stamp(&mut r, "tidyarm.test/1", &p);
        assert_eq!(r["kept"], 1);
        assert_eq!(check_report(&r, "tidyarm.test/1").unwrap(), p);
        assert!(check_report(&r, "tidyarm.test/2").is_err());
        let mut partial = r.clone();
        partial["provenance"]["host"]
            .as_object_mut()
            .unwrap()
            .remove("realtime");
        assert!(
            check_report(&partial, "tidyarm.test/1")
                .unwrap_err()
                .contains("realtime")
        );
        let mut no_commit = r.clone();
        no_commit["provenance"]
            .as_object_mut()
            .unwrap()
            .remove("commit");
        assert!(check_report(&no_commit, "tidyarm.test/1").is_err());
        let line = p.markdown_line();
        assert!(line.starts_with("Provenance: tidyarm "), "{line}");
        assert!(line.contains(&p.commit[..p.commit.len().min(12)]), "{line}");
        assert!(!line.contains('\n'));
    }

    #[test]
    fn the_version_line_names_version_and_commit() {
        assert!(VERSION_LINE.starts_with(VERSION), "{VERSION_LINE}");
        assert!(
            VERSION_LINE.contains(&format!("commit {}", &GIT_COMMIT[..7])),
            "{VERSION_LINE} / {GIT_COMMIT}"
        );
        assert_eq!(
            VERSION_LINE.ends_with(", dirty)"),
            git_dirty() == Some(true)
        );
    }
}
