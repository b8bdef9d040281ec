//! The iceoryx2 resources of a running servo and simulated cell are not readable by other users
//! (issue 13 §4): every shared-memory segment in `/dev/shm` and every file under the configured
//! `root-path` that carries the run's prefix has no permission bits for others, and neither have
//! `root-path` and the directories between it and those files.
//!
//! One exception, named and bounded: iceoryx2 0.10 creates its per-domain node counter
//! (`<prefix>…_node.<version>.global_mgmt`, one `AtomicU32`) with global access on purpose
//! (`GlobalManagementSegment::open_or_create`, `enable_global_access(true)`), so that processes
//! of several users can number their nodes. It holds no payload; the test checks that it is the
//! only such file and that it is that small.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use tidyarm_tests::sim_rig::SimRig;

/// Largest size of the node-counter segment (a `u32` plus iceoryx2's storage header), bytes.
const NODE_COUNTER_MAX_BYTES: u64 = 64;

fn files_with_prefix(dir: &Path, prefix: &str, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            files_with_prefix(&p, prefix, out);
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            out.push(p);
        }
    }
}

/// `root` and every directory between it and one of `files` (other runs' node directories
/// come and go meanwhile, so only this run's are looked at).
fn dirs_of(root: &Path, files: &[PathBuf]) -> Vec<PathBuf> {
    let mut v = vec![root.to_path_buf()];
    for f in files {
        let mut d = f.parent();
        while let Some(p) = d
            && p.starts_with(root)
            && p != root
        {
            if !v.iter().any(|x| x == p) {
                v.push(p.to_path_buf());
            }
            d = p.parent();
        }
    }
    v
}

#[test]
fn servo_shm_segments_and_files_of_a_running_cell_are_closed_to_other_users() {
    let mut r = SimRig::start("shm_perm", None).unwrap();
    r.tick().expect("a state");
    let ipc = shared_types::ipc::IpcSetup::new(&r.prefix)
        .config()
        .unwrap();
    let root = PathBuf::from(format!("{}", ipc.global.root_path()));

    let mut shm = Vec::new();
    files_with_prefix(Path::new("/dev/shm"), &r.prefix, &mut shm);
    let mut files = Vec::new();
    files_with_prefix(&root, &r.prefix, &mut files);
    let dirs = dirs_of(&root, &files);

    let has = |v: &[PathBuf], suffix: &str| v.iter().any(|p| p.to_string_lossy().ends_with(suffix));
    assert!(
        has(&shm, ".data") && has(&shm, ".dynamic"),
        "the run's segments are in /dev/shm: {shm:?}"
    );
    assert!(
        has(&files, ".service"),
        "the run's files under {root:?}: {files:?}"
    );
    assert!(
        dirs.len() >= 3,
        "root, services/, a node directory: {dirs:?}"
    );

    let mut open = Vec::new();
    let mut counters = Vec::new();
    for p in shm.iter().chain(&files) {
        let m = std::fs::metadata(p).unwrap();
        let mode = m.permissions().mode() & 0o777;
        if p.to_string_lossy().ends_with(".global_mgmt") {
            counters.push((p.clone(), mode, m.size()));
        } else if mode & 0o007 != 0 {
            open.push(format!("{} {mode:o}", p.display()));
        }
    }
    for d in &dirs {
        let mode = std::fs::metadata(d).unwrap().permissions().mode() & 0o777;
        if mode & 0o007 != 0 {
            open.push(format!("{}/ {mode:o}", d.display()));
        }
    }
    eprintln!(
        "checked {} segments in /dev/shm, {} files and {} directories under {}",
        shm.len(),
        files.len(),
        dirs.len(),
        root.display()
    );
    r.stop();
    assert!(open.is_empty(), "open to other users: {open:#?}");
    assert!(counters.len() <= 1, "{counters:?}");
    for (p, _, size) in &counters {
        assert!(
            *size <= NODE_COUNTER_MAX_BYTES,
            "{} is {size} bytes: more than iceoryx2's node counter",
            p.display()
        );
    }
}
