//! Validation helpers and the loader's error type.

use std::fmt;
use std::path::PathBuf;

/// One invalid value: the dotted key and what is wrong with it.
#[derive(Debug, Clone, PartialEq)]
pub struct Issue {
    /// Dotted key, e.g. `limits.tcp_speed_max_mps`.
    pub key: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl fmt::Display for Issue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "key `{}`: {}", self.key, self.message)
    }
}

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("unable to read config file {file}: {source}")]
    Read {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML, has an unknown key or a value of the wrong type.
    #[error("unable to parse config file {file}: {message}")]
    Parse { file: PathBuf, message: String },
    /// Values are out of their allowed ranges.
    #[error("invalid config file {file}: {}", issues.iter().map(|i| i.to_string()).collect::<Vec<_>>().join("; "))]
    Invalid { file: PathBuf, issues: Vec<Issue> },
}

/// Collects issues under a key prefix.
pub struct Checker<'a> {
    issues: &'a mut Vec<Issue>,
    prefix: String,
}

impl<'a> Checker<'a> {
    /// A checker for the keys below `prefix` (e.g. `"limits"`).
    pub fn new(issues: &'a mut Vec<Issue>, prefix: &str) -> Self {
        Self {
            issues,
            prefix: prefix.to_string(),
        }
    }

    /// A checker for a nested table.
    pub fn nested(&mut self, name: &str) -> Checker<'_> {
        Checker {
            prefix: format!("{}.{}", self.prefix, name),
            issues: self.issues,
        }
    }

    fn key(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{}", self.prefix, name)
        }
    }

    /// Records an issue for `name`.
    pub fn fail(&mut self, name: &str, message: impl Into<String>) {
        let key = self.key(name);
        self.issues.push(Issue {
            key,
            message: message.into(),
        });
    }

    /// `lo ≤ v ≤ hi` and finite.
    pub fn range(&mut self, name: &str, v: f64, lo: f64, hi: f64) {
        if !(v.is_finite() && v >= lo && v <= hi) {
            self.fail(name, format!("{v} is out of range; allowed {lo} ..= {hi}"));
        }
    }

    /// `lo < v ≤ hi` and finite.
    pub fn range_open_low(&mut self, name: &str, v: f64, lo: f64, hi: f64) {
        if !(v.is_finite() && v > lo && v <= hi) {
            self.fail(
                name,
                format!("{v} is out of range; allowed {lo} < x <= {hi}"),
            );
        }
    }

    /// Integer range.
    pub fn range_int(&mut self, name: &str, v: i64, lo: i64, hi: i64) {
        if v < lo || v > hi {
            self.fail(name, format!("{v} is out of range; allowed {lo} ..= {hi}"));
        }
    }

    /// An IP address to bind a server to, or "" for none (`off` says what "" means).
    pub fn bind_address(&mut self, name: &str, v: &str, off: &str) {
        if !v.is_empty() && v.parse::<std::net::IpAddr>().is_err() {
            self.fail(
                name,
                format!(
                    "{v:?} is not an IP address (127.0.0.1 for this host only, \"\" for {off})"
                ),
            );
        }
    }

    /// Every element finite.
    pub fn finite(&mut self, name: &str, v: &[f64]) {
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            self.fail(&format!("{name}[{i}]"), "must be a finite number");
        }
    }

    /// Every element in a range.
    pub fn each_range(&mut self, name: &str, v: &[f64], lo: f64, hi: f64) {
        for (i, x) in v.iter().enumerate() {
            self.range(&format!("{name}[{i}]"), *x, lo, hi);
        }
    }

    /// Element-wise bound: `|v[i]| ≤ bound[i]`.
    pub fn each_abs_le(&mut self, name: &str, v: &[f64], bound: &[f64]) {
        for (i, (x, b)) in v.iter().zip(bound).enumerate() {
            self.range(&format!("{name}[{i}]"), *x, -b, *b);
        }
    }
}
