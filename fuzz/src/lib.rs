//! Fuzz targets for every input tidyarm takes from something it does not trust (issue 13 §3).
//!
//! A target is a function of a byte string that returns normally for every input and panics
//! when it finds a bug: a panic of the code under test, or a broken invariant it asserts (a
//! commanded joint position outside the limits, a journal that replays differently once written
//! back, …). Three things run them:
//! * `scripts/fuzz` builds `tidyarm-fuzz-afl` with `cargo afl` (AFL++, coverage-guided, stable
//!   Rust) and fuzzes each target from its committed corpus `fuzz/corpus/<target>/`;
//! * `tests/corpus.rs` replays every corpus file of every target (a crash once found and fixed
//!   stays tested);
//! * `tidyarm-fuzz run TARGET FILE…` replays single inputs (a crash AFL++ found, with a
//!   backtrace), `tidyarm-fuzz seeds DIR` writes the seed inputs the corpus started from.

pub mod input;
pub mod seeds;
pub mod targets;

/// A fuzz target: its name (the corpus folder and the `scripts/fuzz` argument) and its function.
#[derive(Clone, Copy)]
pub struct Target {
    /// Name, `[a-z0-9_]`.
    pub name: &'static str,
    /// What it feeds and what it asserts, one line.
    pub about: &'static str,
    /// Runs one input; panics on a bug.
    pub run: fn(&[u8]),
}

/// Every target, in the order `scripts/fuzz` runs them.
pub const TARGETS: &[Target] = &[
    Target {
        name: "servo_cycle",
        about: "MSR sequences (decoded from bytes) and queued commands through ServoCore::cycle; \
                commanded positions finite, inside the limits, steps inside the velocity limit, \
                no allocation in the cycle",
        run: targets::servo::run,
    },
    Target {
        name: "pg70_reader",
        about: "a byte stream into the PG70 FrameReader, frames into Reply/Command::from_frame; \
                progress, frame and reply round trips",
        run: targets::pg70::run,
    },
    Target {
        name: "config_toml",
        about: "Config::from_toml_str; an accepted config has no issues, usable servo limits and \
                writes back to the same config",
        run: targets::config::run,
    },
    Target {
        name: "scenario_toml",
        about: "robot_sim Scene::from_toml_str; an accepted scene has a finite light and effects and \
                finite, unique objects",
        run: targets::scenario::run,
    },
    Target {
        name: "command_bytes",
        about: "raw MotionCommand and StopRequest bit patterns into kind(), validate_shape and \
                check_start; an accepted shape is what it claims",
        run: targets::command::run,
    },
    Target {
        name: "frame_header",
        about: "raw FrameHeader bit patterns and payload lengths into FrameHeader::check; an \
                accepted header's rows lie inside the payload",
        run: targets::frame::run,
    },
    Target {
        name: "ledger_replay",
        about: "tray ledger bytes into Replay::from_bytes; an accepted journal written back \
                replays to the same state",
        run: targets::ledger::run,
    },
];

/// The target called `name`.
pub fn target(name: &str) -> Option<&'static Target> {
    TARGETS.iter().find(|t| t.name == name)
}
