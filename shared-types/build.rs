//! Embeds the build's git commit and whether the work tree was dirty (`provenance.rs` reads them
//! as `TIDYARM_GIT_COMMIT`, `TIDYARM_GIT_DIRTY` and `TIDYARM_VERSION_LINE`).
//!
//! The script reruns only when `HEAD`, the current branch's ref, `packed-refs` or the index
//! change — not on every source edit, which would rebuild the whole workspace each time. So
//! `dirty` is as of the last change of the index (`git add`, `git commit`, a checkout): edits not
//! yet staged after the last build do not flip it. Without git (a source tarball) the commit is
//! "unknown" and the build goes on.

use std::path::{Path, PathBuf};
use std::process::Command;

fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git")
        // never take the index lock nor refresh the index: that would change `.git/index` and
        // make this script rerun on every build
        .arg("--no-optional-locks")
        .args(args)
        .current_dir(dir)
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    Some(String::from_utf8(out.stdout).ok()?.trim().to_string())
}

fn absolute(base: &Path, p: &str) -> PathBuf {
    let p = Path::new(p);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

fn rerun_if_exists(p: &Path) {
    // a missing path would make cargo rerun the script on every build
    if p.exists() {
        println!("cargo:rerun-if-changed={}", p.display());
    }
}

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or_default());
    let version = std::env::var("CARGO_PKG_VERSION").unwrap_or_default();
    let commit = git(&manifest, &["rev-parse", "HEAD"]);
    let (commit, dirty) = match commit {
        Some(c) if c.len() >= 7 => {
            // a worktree's `.git` is a file; HEAD and the index are in its git dir, the refs in
            // the common dir
            if let (Some(git_dir), Some(common)) = (
                git(&manifest, &["rev-parse", "--git-dir"]),
                git(&manifest, &["rev-parse", "--git-common-dir"]),
            ) {
                let git_dir = absolute(&manifest, &git_dir);
                let common = absolute(&manifest, &common);
                rerun_if_exists(&git_dir.join("HEAD"));
                rerun_if_exists(&git_dir.join("index"));
                rerun_if_exists(&common.join("packed-refs"));
                if let Some(branch) = git(&manifest, &["symbolic-ref", "-q", "HEAD"]) {
                    rerun_if_exists(&common.join(branch));
                }
            }
            let dirty = git(
                &manifest,
                &["status", "--porcelain", "--untracked-files=no"],
            )
            .map(|s| if s.is_empty() { "false" } else { "true" });
            (c, dirty.unwrap_or("unknown"))
        }
        _ => ("unknown".to_string(), "unknown"),
    };
    let short = commit.get(..7).unwrap_or(&commit);
    let line = match dirty {
        "true" => format!("{version} (commit {short}, dirty)"),
        _ => format!("{version} (commit {short})"),
    };
    println!("cargo:rustc-env=TIDYARM_GIT_COMMIT={commit}");
    println!("cargo:rustc-env=TIDYARM_GIT_DIRTY={dirty}");
    println!("cargo:rustc-env=TIDYARM_VERSION_LINE={line}");
}
