//! `scripts/check-deps`: the repository keeps the dependency rule, and the check can fail (its
//! self-test runs it on a broken fixture workspace and expects every offence listed).

use std::path::Path;
use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new(repo.join("scripts/check-deps"))
        .args(args)
        .current_dir(&repo)
        .output()
        .expect("scripts/check-deps runs");
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

#[test]
fn the_workspace_keeps_the_dependency_rule() {
    let (ok, text) = run(&[]);
    assert!(ok, "{text}");
    assert!(text.contains("check-deps: ok"), "{text}");
}

#[test]
fn the_check_fails_on_a_broken_workspace_and_names_every_offence() {
    let (ok, text) = run(&["--self-test"]);
    assert!(ok, "{text}");
    assert!(text.contains("fails with all 7 offences"), "{text}");
}
