//! `tidyarm-fuzz`: the fuzz targets without AFL++.
//!
//! * `tidyarm-fuzz list` — the targets, one per line (`NAME<TAB>what it asserts`);
//! * `tidyarm-fuzz run TARGET FILE|DIR…` — runs each input once (a directory: every file in
//!   it), prints `ok`/`CRASH` per input and exits 1 if any crashed (replays a crash AFL++ found,
//!   with its panic message; `RUST_BACKTRACE=1` for the backtrace);
//! * `tidyarm-fuzz seeds DIR` — writes the seed inputs as `DIR/<target>/seed-*`;
//! * `tidyarm-fuzz --version` — the version and the build's commit.

#[global_allocator]
static ALLOC: fri_servo::alloc_count::CountingAlloc = fri_servo::alloc_count::CountingAlloc;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

fn usage() -> ExitCode {
    eprintln!("usage: tidyarm-fuzz list | run TARGET FILE|DIR... | seeds DIR | --version");
    ExitCode::from(2)
}

fn inputs(paths: &[String]) -> std::io::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in paths {
        let p = Path::new(p);
        if p.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(p)?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.is_file())
                .collect();
            files.sort();
            out.extend(files);
        } else {
            out.push(p.to_path_buf());
        }
    }
    Ok(out)
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("--version" | "-V") => {
            println!("tidyarm-fuzz {}", shared_types::provenance::VERSION_LINE);
            ExitCode::SUCCESS
        }
        Some("list") => {
            for t in tidyarm_fuzz::TARGETS {
                println!("{}\t{}", t.name, t.about);
            }
            ExitCode::SUCCESS
        }
        Some("run") if args.len() >= 3 => {
            let Some(target) = tidyarm_fuzz::target(&args[1]) else {
                eprintln!("tidyarm-fuzz: unknown target {:?}", args[1]);
                return ExitCode::from(2);
            };
            let files = match inputs(&args[2..]) {
                Ok(f) => f,
                Err(e) => {
                    eprintln!("tidyarm-fuzz: unable to list the inputs since {e}");
                    return ExitCode::FAILURE;
                }
            };
            let mut crashed = 0;
            for f in &files {
                let data = match std::fs::read(f) {
                    Ok(d) => d,
                    Err(e) => {
                        eprintln!("tidyarm-fuzz: unable to read {} since {e}", f.display());
                        return ExitCode::FAILURE;
                    }
                };
                let run = target.run;
                match std::panic::catch_unwind(|| run(&data)) {
                    Ok(()) => println!("ok     {}", f.display()),
                    Err(_) => {
                        crashed += 1;
                        println!("CRASH  {}", f.display());
                    }
                }
            }
            println!("{}: {} inputs, {crashed} crashed", target.name, files.len());
            if crashed > 0 {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            }
        }
        Some("seeds") if args.len() == 2 => {
            let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
            match tidyarm_fuzz::seeds::write_all(&repo, Path::new(&args[1])) {
                Ok(n) => {
                    println!("wrote {n} seeds under {}", args[1]);
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!(
                        "tidyarm-fuzz: unable to write the seeds under {} since {e}",
                        args[1]
                    );
                    ExitCode::FAILURE
                }
            }
        }
        _ => usage(),
    }
}
