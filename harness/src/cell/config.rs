//! The run's configuration, `OUT/cell.toml`: the given configuration with what a simulated cell
//! changes, edited as a TOML value (comments are lost; every other value stays exactly as given).
//!
//! * `fri.port` — a free UDP port (bound to port 0, read, closed), so cells run side by side;
//! * `gripper.serial_device` and `gripper.sim_pty_link` — `OUT/pg70.pty`: robot-sim links its
//!   PG70 pseudo-terminal there and the supervisor opens it as it would a real serial port;
//! * `supervisor.ledger_path` — `OUT/ledger.jsonl` (the simulated tray is the cell's own) and
//!   `supervisor.reports_dir` — `OUT/runs`;
//! * `recorder.dir` — `OUT/recordings`, `recorder.live_port` and `supervisor.web_port` — 0 (any
//!   free port: the recorder's live view and the operator page of cells side by side);
//! * `paths.datasets` — made absolute: a relative one is relative to the repository root, which
//!   [`rt_config::Config::repo_root`] takes from the config file's place, and that moved;
//! * `camera.source = "sim"` — only when asked (the grabber's unit names no `--source` for the
//!   cell to replace).

use std::path::{Path, PathBuf};

/// The file name of the run's configuration inside the cell's folder.
pub const CELL_CONFIG: &str = "cell.toml";
/// The file name of the PG70 pseudo-terminal link inside the cell's folder.
pub const PTY_LINK: &str = "pg70.pty";
/// The recorder's folder in the cell's folder.
pub const RECORDINGS: &str = "recordings";
/// The tray ledger of the cell's supervisor (the simulated tray starts empty with the cell).
pub const LEDGER: &str = "ledger.jsonl";
/// Where the cell's `supervisor serve` writes its run reports.
pub const REPORTS: &str = "runs";

/// Why the run's configuration could not be written.
#[derive(Debug, thiserror::Error)]
pub enum CellConfigError {
    /// The given configuration is not a valid tidyarm configuration.
    #[error(transparent)]
    Invalid(#[from] rt_config::ConfigError),
    /// Reading or writing a file failed.
    #[error("unable to {action} {path} since {source}")]
    Io {
        /// What was attempted.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The given file is not TOML (it passed the loader, so this is rare).
    #[error("unable to edit {path} as TOML since {message}")]
    Toml {
        /// The file.
        path: PathBuf,
        /// Parser message.
        message: String,
    },
    /// A key that must be a table is not one.
    #[error("unable to set {key} in {path} since `{table}` is not a table")]
    NotATable {
        /// The file.
        path: PathBuf,
        /// The key being set.
        key: String,
        /// The table on its way.
        table: String,
    },
    /// The written file does not load again.
    #[error("the written cell configuration {path} does not load: {source}")]
    Reload {
        /// The written file.
        path: PathBuf,
        /// Cause.
        source: rt_config::ConfigError,
    },
}

/// What [`write_cell_config`] wrote.
#[derive(Debug, Clone)]
pub struct CellConfig {
    /// `OUT/cell.toml`.
    pub path: PathBuf,
    /// The configuration as the processes load it.
    pub config: rt_config::Config,
    /// `OUT/pg70.pty`.
    pub pty_link: PathBuf,
    /// The chosen `fri.port`.
    pub fri_port: u16,
}

/// A UDP port nobody uses right now (bind port 0, read, close).
pub fn free_udp_port() -> std::io::Result<u16> {
    let s = std::net::UdpSocket::bind(("0.0.0.0", 0))?;
    Ok(s.local_addr()?.port())
}

/// Writes `out/cell.toml` from the configuration `src` (see the module documentation); `out`
/// must exist. `camera_source_sim` adds `[camera] source = "sim"`.
pub fn write_cell_config(
    src: &Path,
    out: &Path,
    camera_source_sim: bool,
) -> Result<CellConfig, CellConfigError> {
    write_cell_config_with(src, out, camera_source_sim, &[])
}

/// [`write_cell_config`], then `edits` (dotted key, value) on top, e.g. the fault matrix's
/// `sim.faults.*` for one cell; the result must still load.
pub fn write_cell_config_with(
    src: &Path,
    out: &Path,
    camera_source_sim: bool,
    edits: &[(String, toml::Value)],
) -> Result<CellConfig, CellConfigError> {
    let original = rt_config::Config::load(src)?;
    let text = std::fs::read_to_string(src).map_err(|source| CellConfigError::Io {
        action: "read",
        path: src.into(),
        source,
    })?;
    let mut doc: toml::Value = toml::from_str(&text).map_err(|e| CellConfigError::Toml {
        path: src.into(),
        message: e.to_string(),
    })?;
    let out = std::path::absolute(out).map_err(|source| CellConfigError::Io {
        action: "resolve",
        path: out.into(),
        source,
    })?;
    let pty_link = out.join(PTY_LINK);
    let fri_port = free_udp_port().map_err(|source| CellConfigError::Io {
        action: "find a free UDP port for",
        path: out.join(CELL_CONFIG),
        source,
    })?;
    let datasets = {
        let rel = original
            .paths
            .datasets
            .as_deref()
            .unwrap_or("../shared/datasets");
        let p = Path::new(rel);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            original.repo_root().join(p)
        }
    };
    let pty = pty_link.to_string_lossy().into_owned();
    let mut set = |key: &str, v: toml::Value| set_key(&mut doc, key, v, src);
    set("fri.port", toml::Value::Integer(i64::from(fri_port)))?;
    set("gripper.serial_device", toml::Value::String(pty.clone()))?;
    set("gripper.sim_pty_link", toml::Value::String(pty))?;
    set(
        "supervisor.ledger_path",
        toml::Value::String(out.join(LEDGER).to_string_lossy().into_owned()),
    )?;
    set(
        "supervisor.reports_dir",
        toml::Value::String(out.join(REPORTS).to_string_lossy().into_owned()),
    )?;
    // the recorder (when the cell runs one) records into the cell's folder, its live view on a
    // free port of 127.0.0.1 (cells run side by side)
    set(
        "recorder.dir",
        toml::Value::String(out.join(RECORDINGS).to_string_lossy().into_owned()),
    )?;
    set("recorder.live_port", toml::Value::Integer(0))?;
    set("supervisor.web_port", toml::Value::Integer(0))?;
    set(
        "paths.datasets",
        toml::Value::String(datasets.to_string_lossy().into_owned()),
    )?;
    if camera_source_sim {
        set("camera.source", toml::Value::String("sim".into()))?;
    }
    // the calibration file stays the one the source config named (its path was relative to it)
    if let Some(c) = &original.calibration_source {
        let abs = std::path::absolute(c).unwrap_or_else(|_| c.clone());
        set(
            "paths.calibration",
            toml::Value::String(abs.to_string_lossy().into_owned()),
        )?;
    }
    for (k, v) in edits {
        set(k, v.clone())?;
    }
    let path = out.join(CELL_CONFIG);
    let written = toml::to_string(&doc).map_err(|e| CellConfigError::Toml {
        path: path.clone(),
        message: e.to_string(),
    })?;
    std::fs::write(&path, written).map_err(|source| CellConfigError::Io {
        action: "write",
        path: path.clone(),
        source,
    })?;
    let config = rt_config::Config::load(&path).map_err(|source| CellConfigError::Reload {
        path: path.clone(),
        source,
    })?;
    Ok(CellConfig {
        path,
        config,
        pty_link,
        fri_port,
    })
}

/// Sets a dotted key, creating the tables on its way.
fn set_key(
    doc: &mut toml::Value,
    key: &str,
    v: toml::Value,
    file: &Path,
) -> Result<(), CellConfigError> {
    let parts: Vec<&str> = key.split('.').collect();
    let (last, tables) = parts.split_last().expect("a non-empty key");
    let mut cur = doc;
    for (i, t) in tables.iter().enumerate() {
        let not_a_table = || CellConfigError::NotATable {
            path: file.into(),
            key: key.into(),
            table: parts[..=i].join("."),
        };
        cur = cur
            .as_table_mut()
            .ok_or_else(not_a_table)?
            .entry(*t)
            .or_insert_with(|| toml::Value::Table(Default::default()));
        if !cur.is_table() {
            return Err(not_a_table());
        }
    }
    cur.as_table_mut()
        .ok_or_else(|| CellConfigError::NotATable {
            path: file.into(),
            key: key.into(),
            table: tables.join("."),
        })?
        .insert((*last).into(), v);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("tidyarm-cellcfg-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn the_cell_config_loads_and_differs_from_the_given_one_only_where_documented() {
        let out = tmp("same");
        let src = repo().join("config/tidyarm.toml");
        let c = write_cell_config(&src, &out, false).expect("written");
        assert_eq!(c.path, std::path::absolute(out.join("cell.toml")).unwrap());
        let reloaded = rt_config::Config::load(&c.path).expect("rt_config loads cell.toml");
        let pty = c.pty_link.to_string_lossy().into_owned();
        assert!(
            c.pty_link.is_absolute() && pty.ends_with("/pg70.pty"),
            "{pty}"
        );
        assert_eq!(reloaded.fri.port, c.fri_port);
        assert_ne!(c.fri_port, 0);
        assert_eq!(reloaded.gripper.serial_device, pty);
        assert_eq!(reloaded.gripper.sim_pty_link, pty);
        let original = rt_config::Config::load(&src).unwrap();
        // the data sets are where they were, although the config's folder moved
        assert_eq!(
            std::fs::canonicalize(reloaded.datasets_root()).ok(),
            std::fs::canonicalize(original.datasets_root()).ok()
        );
        assert!(Path::new(reloaded.paths.datasets.as_deref().unwrap()).is_absolute());
        // everything else is value-for-value the same
        let mut expected = toml::Value::try_from(&original).unwrap();
        for (k, v) in [
            ("fri.port", toml::Value::Integer(c.fri_port.into())),
            ("gripper.serial_device", toml::Value::String(pty.clone())),
            ("gripper.sim_pty_link", toml::Value::String(pty.clone())),
            (
                "paths.datasets",
                toml::Value::String(reloaded.paths.datasets.clone().unwrap()),
            ),
            (
                "supervisor.ledger_path",
                toml::Value::String(c.path.with_file_name(LEDGER).to_string_lossy().into_owned()),
            ),
            (
                "recorder.dir",
                toml::Value::String(
                    c.path
                        .with_file_name(RECORDINGS)
                        .to_string_lossy()
                        .into_owned(),
                ),
            ),
            ("recorder.live_port", toml::Value::Integer(0)),
            ("supervisor.web_port", toml::Value::Integer(0)),
            (
                "supervisor.reports_dir",
                toml::Value::String(
                    c.path
                        .with_file_name(REPORTS)
                        .to_string_lossy()
                        .into_owned(),
                ),
            ),
        ] {
            set_key(&mut expected, k, v, &src).unwrap();
        }
        assert_eq!(toml::Value::try_from(&reloaded).unwrap(), expected);
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn an_absolute_dataset_root_and_odd_values_stay_exact() {
        let out = tmp("exact");
        let cfg_dir = out.join("etc");
        std::fs::create_dir_all(&cfg_dir).unwrap();
        let src = cfg_dir.join("tidyarm.toml");
        std::fs::write(
            &src,
            "# a comment\n[paths]\ndatasets = \"/data/sets\"\n[fri]\nperiod_s = 0.0035 # odd\n[limits]\ntcp_speed_max_mps = 0.1234567890123\n",
        )
        .unwrap();
        let c = write_cell_config(&src, &out, false).unwrap();
        assert_eq!(c.config.paths.datasets.as_deref(), Some("/data/sets"));
        assert_eq!(c.config.fri.period_s, 0.0035);
        assert_eq!(c.config.limits.tcp_speed_max_mps, 0.1234567890123);
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn an_unknown_camera_source_key_is_reported_when_the_schema_lacks_it() {
        let out = tmp("source");
        let src = repo().join("config/tidyarm.toml");
        let has_key = toml::Value::try_from(rt_config::Config::default())
            .unwrap()
            .get("camera")
            .and_then(|c| c.get("source"))
            .is_some();
        match write_cell_config(&src, &out, true) {
            Ok(c) => assert!(
                std::fs::read_to_string(&c.path)
                    .unwrap()
                    .contains("source = \"sim\""),
                "the schema has [camera] source (has_key = {has_key})"
            ),
            Err(e) => {
                assert!(!has_key, "{e}");
                let m = e.to_string();
                assert!(m.contains("cell.toml") && m.contains("source"), "{m}");
            }
        }
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn a_missing_config_names_the_file() {
        let e = write_cell_config(
            Path::new("/nonexistent/tidyarm.toml"),
            &tmp("missing"),
            false,
        )
        .unwrap_err();
        assert!(e.to_string().contains("/nonexistent/tidyarm.toml"), "{e}");
    }
}
