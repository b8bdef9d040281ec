//! `ledger_replay`: tray ledger bytes (a journal after a crash, a power loss, a full disk or
//! plain corruption) into `Replay::from_bytes`, what a restarted supervisor and
//! `supervisor ledger show` run first.
//!
//! Asserts: no panic; an accepted journal's complete part is `good_len` bytes and the torn rest
//! `torn_bytes`; its records written back (one `serde_json` line each, as the ledger appends
//! them) replay to the same tray, jaws, record count, last record and next id, with no torn
//! tail.

use std::path::Path;
use supervisor::app::ledger::{Record, Replay};

/// Runs one input.
pub fn run(data: &[u8]) {
    let path = Path::new("fuzz.ledger");
    let Ok(r) = Replay::from_bytes(data, path) else {
        return;
    };
    assert_eq!(r.good_len + r.torn_bytes, data.len() as u64);
    let good = &data[..r.good_len as usize];
    assert!(good.is_empty() || good.ends_with(b"\n"));

    let mut written = String::new();
    for line in good.split(|&b| b == b'\n') {
        if line.iter().all(|&b| b == b' ' || b == b'\r' || b == b'\t') {
            continue;
        }
        let rec: Record = serde_json::from_slice(line).expect("replay accepted this line");
        written.push_str(&serde_json::to_string(&rec).expect("records serialise"));
        written.push('\n');
    }
    let again = Replay::from_bytes(written.as_bytes(), path)
        .unwrap_or_else(|e| panic!("the written-back journal does not replay: {e}\n{written}"));
    assert_eq!(again.torn_bytes, 0);
    assert_eq!(again.good_len, written.len() as u64);
    assert_eq!(again.on_tray, r.on_tray);
    assert_eq!(again.in_hand, r.in_hand);
    assert_eq!(again.records, r.records);
    assert_eq!(again.last, r.last);
    assert_eq!(again.next_id, r.next_id);
    assert_eq!(again.placed_history, r.placed_history);
}
