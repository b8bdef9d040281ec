//! The command lines of the production processes, read from their systemd units (the one source
//! of truth for their arguments) and rewritten for the simulated cell.
//!
//! A unit's `ExecStart=/usr/lib/tidyarm/<binary> <args…>` is split like systemd splits it
//! (whitespace, double and single quotes, backslash escapes, `\` line continuations). Running it
//! in the simulated cell changes only what [`Substitutions`] documents:
//!
//! * `/usr/lib/tidyarm/` → the directory of the built binaries;
//! * `/etc/tidyarm/tidyarm.toml` → the run's config file, `/etc/tidyarm/iceoryx2.toml` → the
//!   iceoryx2 config (as a whole argument or as the value of `--flag=PATH`);
//! * `--prefix X` (or `--prefix=X`) is dropped: the cell passes its prefix in
//!   `TIDYARM_IPC_PREFIX` ([`shared_types::ipc::PREFIX_ENV`]), as every process reads it.
//!
//! Any other argument that names a deployed path (`/etc/tidyarm/…`, `/usr/lib/tidyarm/…`,
//! `/var/lib/tidyarm/…`, `/dev/…`) is an error rather than a silent pass-through, and so are
//! systemd specifiers (`%i`) and environment expansions (`$X`), which the cell cannot resolve.
//! Harness-only changes ([`UnitCommand::replace_value`], [`UnitCommand::push_args`]) are made by
//! [`super::SimCell`] and documented there.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// Where the units install the binaries.
pub const INSTALL_DIR: &str = "/usr/lib/tidyarm/";
/// The deployed system configuration.
pub const DEPLOYED_CONFIG: &str = "/etc/tidyarm/tidyarm.toml";
/// The deployed iceoryx2 configuration.
pub const DEPLOYED_IPC_CONFIG: &str = "/etc/tidyarm/iceoryx2.toml";
/// Path prefixes that must not reach a simulated process unsubstituted.
const DEPLOYED_PREFIXES: [&str; 4] = [
    "/etc/tidyarm/",
    "/usr/lib/tidyarm/",
    "/var/lib/tidyarm/",
    "/dev/",
];

/// The shipped unit files, compiled in.
pub mod shipped {
    /// `scripts/systemd/tidyarm-fri-servo.service`.
    pub const FRI_SERVO: (&str, &str) = (
        "tidyarm-fri-servo.service",
        include_str!("../../../scripts/systemd/tidyarm-fri-servo.service"),
    );
    /// `scripts/systemd/tidyarm-camera-grabber.service`.
    pub const CAMERA_GRABBER: (&str, &str) = (
        "tidyarm-camera-grabber.service",
        include_str!("../../../scripts/systemd/tidyarm-camera-grabber.service"),
    );
    /// `scripts/systemd/tidyarm-planner.service`.
    pub const PLANNER: (&str, &str) = (
        "tidyarm-planner.service",
        include_str!("../../../scripts/systemd/tidyarm-planner.service"),
    );
    /// `scripts/systemd/tidyarm-recorder.service`.
    pub const RECORDER: (&str, &str) = (
        "tidyarm-recorder.service",
        include_str!("../../../scripts/systemd/tidyarm-recorder.service"),
    );
    /// `scripts/systemd/tidyarm-supervisor.service`.
    pub const SUPERVISOR: (&str, &str) = (
        "tidyarm-supervisor.service",
        include_str!("../../../scripts/systemd/tidyarm-supervisor.service"),
    );
}

/// Why a unit's command line cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum UnitError {
    /// No `ExecStart=` in `[Service]`, or more than one.
    #[error(
        "unable to use unit {unit} since its [Service] section has {found} ExecStart= lines (need exactly one)"
    )]
    ExecStartCount {
        /// Unit file name.
        unit: String,
        /// How many were found.
        found: usize,
    },
    /// A quote is not closed.
    #[error("unable to use unit {unit} since its ExecStart= line {line} has an unterminated quote")]
    Quote {
        /// Unit file name.
        unit: String,
        /// 1-based line number.
        line: usize,
    },
    /// The binary is not under [`INSTALL_DIR`].
    #[error(
        "unable to use unit {unit} since its ExecStart= runs {exe}, which is not under {INSTALL_DIR}"
    )]
    NotInstalled {
        /// Unit file name.
        unit: String,
        /// The executable named.
        exe: String,
    },
    /// An argument the simulated cell cannot substitute.
    #[error("unable to run unit {unit} in the simulated cell since its argument {arg:?} {why}")]
    Argument {
        /// Unit file name.
        unit: String,
        /// The argument.
        arg: String,
        /// Why.
        why: &'static str,
    },
}

/// A unit's command line: `/usr/lib/tidyarm/<binary> <args…>`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnitCommand {
    /// Unit file name (for messages).
    pub unit: String,
    /// The binary's file name.
    pub binary: String,
    /// Its arguments, as the unit gives them.
    pub args: Vec<String>,
}

/// What a simulated cell substitutes for the deployed paths.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Substitutions {
    /// For [`INSTALL_DIR`].
    pub bin_dir: PathBuf,
    /// For [`DEPLOYED_CONFIG`].
    pub config: PathBuf,
    /// For [`DEPLOYED_IPC_CONFIG`].
    pub ipc_config: PathBuf,
}

impl UnitCommand {
    /// Parses the `ExecStart=` line of a unit file's `[Service]` section.
    pub fn parse(unit: &str, text: &str) -> Result<Self, UnitError> {
        let mut section = String::new();
        let mut found: Vec<(usize, String)> = Vec::new();
        let mut lines = text.lines().enumerate();
        while let Some((i, raw)) = lines.next() {
            let mut line = raw.trim().to_string();
            // systemd joins a line ending in a backslash with the next one
            while line.ends_with('\\') {
                line.pop();
                line.push(' ');
                match lines.next() {
                    Some((_, next)) => line.push_str(next.trim()),
                    None => break,
                }
            }
            if line.starts_with('#') || line.starts_with(';') || line.is_empty() {
                continue;
            }
            if line.starts_with('[') {
                section = line;
                continue;
            }
            if section == "[Service]"
                && let Some(v) = line.strip_prefix("ExecStart=")
            {
                if v.trim().is_empty() {
                    found.clear(); // an empty assignment resets the list
                } else {
                    found.push((i + 1, v.trim().to_string()));
                }
            }
        }
        if found.len() != 1 {
            return Err(UnitError::ExecStartCount {
                unit: unit.into(),
                found: found.len(),
            });
        }
        let (line, value) = &found[0];
        // `-` (ignore failure), `+`, `!`, `!!` (privileges) and `:` (no expansion) change how
        // systemd runs the command, not the command; `@` would shift argv and is refused below.
        let value = value.trim_start_matches(['-', '+', '!', ':']);
        let words = split_words(value).ok_or_else(|| UnitError::Quote {
            unit: unit.into(),
            line: *line,
        })?;
        let (exe, args) = words.split_first().ok_or(UnitError::ExecStartCount {
            unit: unit.into(),
            found: 0,
        })?;
        let binary = exe
            .strip_prefix(INSTALL_DIR)
            .filter(|b| !b.is_empty() && !b.contains('/'))
            .ok_or_else(|| UnitError::NotInstalled {
                unit: unit.into(),
                exe: exe.clone(),
            })?;
        for a in args {
            if a.contains('%') {
                return Err(UnitError::Argument {
                    unit: unit.into(),
                    arg: a.clone(),
                    why: "holds a systemd specifier",
                });
            }
            if a.contains('$') {
                return Err(UnitError::Argument {
                    unit: unit.into(),
                    arg: a.clone(),
                    why: "expands an environment variable",
                });
            }
        }
        Ok(Self {
            unit: unit.into(),
            binary: binary.into(),
            args: args.to_vec(),
        })
    }

    /// Replaces the value of `flag` (`flag V` or `flag=V`); false when the unit has no `flag`.
    pub fn replace_value(&mut self, flag: &str, value: &str) -> bool {
        let eq = format!("{flag}=");
        let mut replaced = false;
        let mut i = 0;
        while i < self.args.len() {
            if self.args[i] == flag && i + 1 < self.args.len() {
                self.args[i + 1] = value.into();
                replaced = true;
                i += 2;
            } else if self.args[i].starts_with(&eq) {
                self.args[i] = format!("{eq}{value}");
                replaced = true;
                i += 1;
            } else {
                i += 1;
            }
        }
        replaced
    }

    /// Appends arguments (the harness-only additions).
    pub fn push_args<I: IntoIterator<Item = S>, S: Into<String>>(&mut self, args: I) {
        self.args.extend(args.into_iter().map(Into::into));
    }

    /// The executable and arguments for the simulated cell.
    pub fn resolve(&self, subst: &Substitutions) -> Result<(PathBuf, Vec<OsString>), UnitError> {
        let path_for = |a: &str| -> Option<&Path> {
            match a {
                DEPLOYED_CONFIG => Some(&subst.config),
                DEPLOYED_IPC_CONFIG => Some(&subst.ipc_config),
                _ => None,
            }
        };
        let mut out = Vec::with_capacity(self.args.len());
        let mut it = self.args.iter();
        while let Some(a) = it.next() {
            if a == "--prefix" {
                it.next();
                continue;
            }
            if a.starts_with("--prefix=") {
                continue;
            }
            if let Some(p) = path_for(a) {
                out.push(p.as_os_str().to_owned());
                continue;
            }
            if let Some((flag, v)) = a.split_once('=')
                && flag.starts_with("--")
                && let Some(p) = path_for(v)
            {
                let mut s = OsString::from(format!("{flag}="));
                s.push(p.as_os_str());
                out.push(s);
                continue;
            }
            let value = a.split_once('=').map_or(a.as_str(), |(_, v)| v);
            if DEPLOYED_PREFIXES
                .iter()
                .any(|d| a.starts_with(d) || value.starts_with(d))
            {
                return Err(UnitError::Argument {
                    unit: self.unit.clone(),
                    arg: a.clone(),
                    why: "names a deployed path the simulated cell has no substitute for",
                });
            }
            out.push(a.into());
        }
        Ok((subst.bin_dir.join(&self.binary), out))
    }
}

/// Splits an `ExecStart=` value into words as systemd does; `None` on an unterminated quote.
fn split_words(s: &str) -> Option<Vec<String>> {
    let mut words = Vec::new();
    let mut cur = String::new();
    let mut in_word = false;
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        match c {
            c if c.is_whitespace() => {
                if in_word {
                    words.push(std::mem::take(&mut cur));
                    in_word = false;
                }
            }
            '"' | '\'' => {
                in_word = true;
                let quote = c;
                loop {
                    match chars.next()? {
                        q if q == quote => break,
                        '\\' if quote == '"' => cur.push(unescape(chars.next()?)),
                        ch => cur.push(ch),
                    }
                }
            }
            '\\' => {
                in_word = true;
                cur.push(unescape(chars.next()?));
            }
            c => {
                in_word = true;
                cur.push(c);
            }
        }
    }
    if in_word {
        words.push(cur);
    }
    Some(words)
}

fn unescape(c: char) -> char {
    match c {
        'n' => '\n',
        't' => '\t',
        c => c,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn subst() -> Substitutions {
        Substitutions {
            bin_dir: PathBuf::from("/w/target/debug"),
            config: PathBuf::from("/run/out/cell.toml"),
            ipc_config: PathBuf::from("/w/config/iceoryx2.toml"),
        }
    }

    fn resolved(unit: (&str, &str)) -> (UnitCommand, PathBuf, Vec<String>) {
        let u = UnitCommand::parse(unit.0, unit.1).expect("the shipped unit parses");
        let (exe, args) = u.resolve(&subst()).expect("the shipped unit resolves");
        let args = args
            .into_iter()
            .map(|a| a.into_string().expect("utf-8"))
            .collect();
        (u, exe, args)
    }

    /// The arguments after substitution must be exactly the unit's, minus `--prefix X`, with the
    /// two deployed config paths replaced; nothing else may appear or disappear.
    fn assert_faithful(u: &UnitCommand, args: &[String]) {
        let mut expected = Vec::new();
        let mut it = u.args.iter();
        while let Some(a) = it.next() {
            if a == "--prefix" {
                it.next();
            } else if !a.starts_with("--prefix=") {
                expected.push(
                    a.replace(DEPLOYED_CONFIG, "/run/out/cell.toml")
                        .replace(DEPLOYED_IPC_CONFIG, "/w/config/iceoryx2.toml"),
                );
            }
        }
        assert_eq!(args, expected.as_slice(), "{}", u.unit);
        assert!(!args.iter().any(|a| a.contains("/etc/tidyarm")), "{args:?}");
    }

    #[test]
    fn the_shipped_servo_unit_runs_the_servo_with_the_cell_config() {
        let (u, exe, args) = resolved(shipped::FRI_SERVO);
        assert_eq!(u.binary, "fri-servo");
        assert_eq!(exe, PathBuf::from("/w/target/debug/fri-servo"));
        assert_faithful(&u, &args);
        let at = args.iter().position(|a| a == "--config").expect("--config");
        assert_eq!(args[at + 1], "/run/out/cell.toml");
        assert!(!args.iter().any(|a| a.starts_with("--prefix")), "{args:?}");
    }

    #[test]
    fn the_shipped_planner_unit_runs_planner_serve() {
        let (u, exe, args) = resolved(shipped::PLANNER);
        assert_eq!(u.binary, "planner");
        assert_eq!(exe, PathBuf::from("/w/target/debug/planner"));
        assert_eq!(args[0], "serve");
        assert_faithful(&u, &args);
        assert!(args.iter().any(|a| a == "/run/out/cell.toml"), "{args:?}");
    }

    #[test]
    fn the_shipped_grabber_unit_runs_the_grabber_once_its_camera_is_replaced() {
        let mut u = UnitCommand::parse(shipped::CAMERA_GRABBER.0, shipped::CAMERA_GRABBER.1)
            .expect("parses");
        assert_eq!(u.binary, "camera-grabber");
        assert_eq!(u.args[0], "run");
        if u.replace_value("--source", "sim") {
            let at = u.args.iter().position(|a| a == "--source").unwrap();
            assert_eq!(u.args[at + 1], "sim");
        }
        let (_, args) = u
            .resolve(&subst())
            .expect("resolves once the camera is replaced");
        let args: Vec<String> = args.into_iter().map(|a| a.into_string().unwrap()).collect();
        assert_faithful(&u, &args);
        assert!(!args.iter().any(|a| a.contains("/dev/")), "{args:?}");
    }

    #[test]
    fn today_s_and_tomorrow_s_lines_give_the_same_command() {
        let today = "[Service]\nExecStart=/usr/lib/tidyarm/fri-servo --config /etc/tidyarm/tidyarm.toml --iceoryx-config /etc/tidyarm/iceoryx2.toml --prefix tidyarm_\n";
        let tomorrow = "[Unit]\nExecStart=/nope\n[Service]\nType=notify\nExecStart=/usr/lib/tidyarm/fri-servo \\\n  --config /etc/tidyarm/tidyarm.toml \\\n  --iceoryx-config=/etc/tidyarm/iceoryx2.toml\n";
        let a = UnitCommand::parse("a", today)
            .unwrap()
            .resolve(&subst())
            .unwrap();
        let b = UnitCommand::parse("b", tomorrow)
            .unwrap()
            .resolve(&subst())
            .unwrap();
        assert_eq!(a.0, b.0);
        assert_eq!(
            a.1,
            [
                "--config",
                "/run/out/cell.toml",
                "--iceoryx-config",
                "/w/config/iceoryx2.toml"
            ]
            .map(OsString::from)
        );
        assert_eq!(
            b.1,
            [
                "--config",
                "/run/out/cell.toml",
                "--iceoryx-config=/w/config/iceoryx2.toml"
            ]
            .map(OsString::from)
        );
    }

    #[test]
    fn quotes_escapes_and_prefix_characters_are_systemd_s() {
        let u = UnitCommand::parse(
            "q",
            "[Service]\nExecStart=-/usr/lib/tidyarm/planner serve \"--method\" 'improved' a\\ b\n",
        )
        .unwrap();
        assert_eq!(u.args, ["serve", "--method", "improved", "a b"]);
        assert_eq!(
            UnitCommand::parse("q", "[Service]\nExecStart=/usr/lib/tidyarm/x \"open\n"),
            Err(UnitError::Quote {
                unit: "q".into(),
                line: 2
            })
        );
    }

    #[test]
    fn what_the_cell_cannot_substitute_is_refused_by_name() {
        let e = |text: &str| UnitCommand::parse("u", text).and_then(|u| u.resolve(&subst()));
        assert!(matches!(
            e("[Service]\nExecStart=/usr/bin/fri-servo\n"),
            Err(UnitError::NotInstalled { .. })
        ));
        assert!(matches!(
            e("[Service]\nType=simple\n"),
            Err(UnitError::ExecStartCount { found: 0, .. })
        ));
        assert!(matches!(
            e("[Service]\nExecStart=/usr/lib/tidyarm/a\nExecStart=/usr/lib/tidyarm/b\n"),
            Err(UnitError::ExecStartCount { found: 2, .. })
        ));
        let err = e("[Service]\nExecStart=/usr/lib/tidyarm/camera-grabber run --source v4l2:/dev/video0 --calib /etc/tidyarm/cam.json\n")
            .unwrap_err();
        assert!(
            matches!(&err, UnitError::Argument { arg, .. } if arg == "/etc/tidyarm/cam.json"),
            "{err}"
        );
        let err =
            e("[Service]\nExecStart=/usr/lib/tidyarm/camera-grabber run --source=/dev/video0\n")
                .unwrap_err();
        assert!(err.to_string().contains("--source=/dev/video0"), "{err}");
        assert!(matches!(
            e("[Service]\nExecStart=/usr/lib/tidyarm/planner serve --prefix tidyarm_%i\n"),
            Err(UnitError::Argument { .. })
        ));
        assert!(matches!(
            e("[Service]\nExecStart=/usr/lib/tidyarm/planner serve --method $METHOD\n"),
            Err(UnitError::Argument { .. })
        ));
    }

    #[test]
    fn replace_value_handles_both_spellings_and_reports_absence() {
        let mut u = UnitCommand::parse(
            "r",
            "[Service]\nExecStart=/usr/lib/tidyarm/camera-grabber run --source v4l2:/dev/video0\n",
        )
        .unwrap();
        assert!(u.replace_value("--source", "sim"));
        assert_eq!(u.args, ["run", "--source", "sim"]);
        let mut u = UnitCommand::parse("r", "[Service]\nExecStart=/usr/lib/tidyarm/x --source=a\n")
            .unwrap();
        assert!(u.replace_value("--source", "sim"));
        assert_eq!(u.args, ["--source=sim"]);
        assert!(!u.replace_value("--format", "gray"));
    }
}
