//! Replays every committed corpus input of every target once (no mutation): an input that once
//! crashed a target, and was fixed, stays a test.

#[global_allocator]
static ALLOC: fri_servo::alloc_count::CountingAlloc = fri_servo::alloc_count::CountingAlloc;

use std::path::Path;

fn replay(name: &str) {
    let target = tidyarm_fuzz::target(name).expect("a target of that name");
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("corpus")
        .join(name);
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("unable to read the corpus {} since {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(!files.is_empty(), "the corpus {} is empty", dir.display());
    let mut failed = Vec::new();
    for f in &files {
        let data = std::fs::read(f).unwrap();
        let run = target.run;
        if std::panic::catch_unwind(|| run(&data)).is_err() {
            failed.push(f.display().to_string());
        }
    }
    assert!(
        failed.is_empty(),
        "{name}: {} of {} corpus inputs crash: {failed:?}",
        failed.len(),
        files.len()
    );
}

#[test]
fn every_target_has_a_corpus_test() {
    let here = include_str!("corpus.rs");
    for t in tidyarm_fuzz::TARGETS {
        assert!(
            here.contains(&format!("fn {}()", t.name)),
            "no corpus test for {}",
            t.name
        );
    }
}

#[test]
fn servo_cycle() {
    replay("servo_cycle");
}

#[test]
fn pg70_reader() {
    replay("pg70_reader");
}

#[test]
fn config_toml() {
    replay("config_toml");
}

#[test]
fn scenario_toml() {
    replay("scenario_toml");
}

#[test]
fn command_bytes() {
    replay("command_bytes");
}

#[test]
fn frame_header() {
    replay("frame_header");
}

#[test]
fn ledger_replay() {
    replay("ledger_replay");
}
