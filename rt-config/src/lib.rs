//! The one tidyarm configuration (`config/tidyarm.toml`): schema, loader and validation, plus the
//! real-time setup helpers, the process lifecycle (exit codes, logging, systemd notifications)
//! and the command-line parsing with its completion and man-page generators every process uses.
//!
//! ```no_run
//! let cfg = rt_config::Config::load("config/tidyarm.toml").expect("valid config");
//! assert!(cfg.limits.tcp_speed_max_mps <= 0.25);
//! ```
//!
//! Loading rejects unknown keys (with the key and its line) and out-of-range values (with the
//! dotted key and the allowed range), so a typo in a cell file can never silently fall back to a
//! default.

pub mod cli;
pub mod lifecycle;
pub mod realtime;
pub mod schema;
pub mod validate;

pub use schema::*;
pub use validate::{ConfigError, Issue};
