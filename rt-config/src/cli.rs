//! The command line of every tidyarm binary: [`parse`] parses it and first serves the two hidden
//! generators every binary has (`scripts/install-systemd` installs what they write):
//!
//! - `BIN --generate-completions SHELL` prints the completion script of SHELL (bash, zsh, fish,
//!   elvish, powershell) on stdout;
//! - `BIN --generate-man DIR` writes the man pages `DIR/BIN.1` and `DIR/BIN-SUBCOMMAND.1` (one per
//!   visible subcommand, nested ones too).
//!
//! They are taken only as the first argument, so they never collide with a binary's own options
//! and subcommands.

use std::ffi::OsString;
use std::path::Path;

use clap::{CommandFactory, Parser};
use clap_complete::Shell;

/// The hidden option that prints a completion script.
pub const GENERATE_COMPLETIONS: &str = "--generate-completions";
/// The hidden option that writes the man pages.
pub const GENERATE_MAN: &str = "--generate-man";

/// What a hidden generator asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Generate {
    /// A completion script on stdout.
    Completions(Shell),
    /// Man pages into a folder.
    Man(OsString),
}

/// The generator the arguments (program first) ask for; an error names a bad shell or a missing
/// value.
pub fn generator_of(args: &[OsString]) -> Option<Result<Generate, String>> {
    let flag = args.get(1)?.to_str()?;
    let value = args.get(2);
    match flag {
        GENERATE_COMPLETIONS => Some(match value.and_then(|v| v.to_str()) {
            Some(s) => s.parse::<Shell>().map(Generate::Completions).map_err(|_| {
                format!(
                    "unable to generate completions for {s:?}; the shells are {}",
                    shell_names()
                )
            }),
            None => Err(format!("{GENERATE_COMPLETIONS} needs a shell")),
        }),
        GENERATE_MAN => Some(match value {
            Some(d) => Ok(Generate::Man(d.clone())),
            None => Err(format!("{GENERATE_MAN} needs a folder")),
        }),
        _ => None,
    }
}

fn shell_names() -> String {
    use clap::ValueEnum;
    Shell::value_variants()
        .iter()
        .filter_map(|s| s.to_possible_value().map(|v| v.get_name().to_string()))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Writes what `g` asks for about the command `cmd`.
pub fn generate(mut cmd: clap::Command, g: &Generate) -> std::io::Result<()> {
    match g {
        Generate::Completions(shell) => {
            let name = cmd.get_name().to_string();
            clap_complete::generate(*shell, &mut cmd, name, &mut std::io::stdout());
            Ok(())
        }
        Generate::Man(dir) => {
            let dir = Path::new(dir);
            std::fs::create_dir_all(dir)?;
            clap_mangen::generate_to(cmd, dir)
        }
    }
}

/// Parses the command line as `C`, or serves a hidden generator and exits (0, or 2 on a bad
/// request, 1 when the files cannot be written).
pub fn parse<C: Parser + CommandFactory>() -> C {
    let args: Vec<OsString> = std::env::args_os().collect();
    match generator_of(&args) {
        None => C::parse(),
        Some(Ok(g)) => match generate(C::command(), &g) {
            Ok(()) => std::process::exit(0),
            Err(e) => {
                eprintln!("unable to generate {g:?} since {e}");
                std::process::exit(1)
            }
        },
        Some(Err(e)) => {
            eprintln!("{e}");
            std::process::exit(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Parser)]
    #[command(name = "demo-bin", version = "1.2.3", about = "A demo")]
    struct Demo {
        #[command(subcommand)]
        cmd: DemoCmd,
    }

    #[derive(clap::Subcommand)]
    enum DemoCmd {
        /// Runs.
        Run {
            /// How.
            #[arg(long, value_enum)]
            clock: Option<DemoClock>,
        },
        /// Not in the man pages.
        #[command(hide = true)]
        Secret,
    }

    #[derive(Clone, Copy, clap::ValueEnum)]
    enum DemoClock {
        Lockstep,
        Realtime,
    }

    fn os(v: &[&str]) -> Vec<OsString> {
        v.iter().map(OsString::from).collect()
    }

    #[test]
    fn generators_are_recognised_only_as_the_first_argument() {
        assert_eq!(
            generator_of(&os(&["b", "--generate-completions", "zsh"])),
            Some(Ok(Generate::Completions(Shell::Zsh)))
        );
        assert_eq!(
            generator_of(&os(&["b", "--generate-man", "/tmp/m"])),
            Some(Ok(Generate::Man("/tmp/m".into())))
        );
        assert_eq!(
            generator_of(&os(&["b", "run", "--generate-man", "x"])),
            None
        );
        assert_eq!(generator_of(&os(&["b"])), None);
        let bad = generator_of(&os(&["b", "--generate-completions", "tcsh"]))
            .unwrap()
            .unwrap_err();
        assert!(bad.contains("tcsh") && bad.contains("bash"), "{bad}");
        assert!(
            generator_of(&os(&["b", "--generate-man"]))
                .unwrap()
                .is_err()
        );
    }

    #[test]
    fn man_pages_for_the_command_and_its_visible_subcommands() {
        let dir = std::env::temp_dir().join(format!("tidyarm-cli-man-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        generate(Demo::command(), &Generate::Man(dir.clone().into())).unwrap();
        let page = std::fs::read_to_string(dir.join("demo-bin.1")).unwrap();
        assert!(
            page.contains("demo\\-bin") && page.contains("1.2.3"),
            "{page}"
        );
        let run = std::fs::read_to_string(dir.join("demo-bin-run.1")).unwrap();
        assert!(
            run.contains("lockstep") && run.contains("realtime"),
            "the allowed values are listed: {run}"
        );
        assert!(!dir.join("demo-bin-secret.1").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// The iceoryx2 options every process takes (`#[command(flatten)]`).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct IpcArgs {
    /// iceoryx2 prefix (default $TIDYARM_IPC_PREFIX or tidyarm_).
    #[arg(long)]
    pub prefix: Option<String>,
    /// iceoryx2 config file (default $TIDYARM_ICEORYX2_CONFIG, else config/iceoryx2.toml
    /// searched upward).
    #[arg(long, alias = "iceoryx-config")]
    pub ipc_config: Option<std::path::PathBuf>,
}

impl IpcArgs {
    /// The set-up these options name (the prefix from `--prefix`, else the environment's, else
    /// the default).
    pub fn setup(&self) -> shared_types::ipc::IpcSetup {
        shared_types::ipc::IpcSetup::from_cli(self.prefix.as_deref(), self.ipc_config.clone())
    }
}
