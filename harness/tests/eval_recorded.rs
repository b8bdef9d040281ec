//! The committed recording still loads — every channel with its schema — and every grasp request
//! in it is re-planned by today's planner (differences are reported, not failed: the planner
//! keeps improving).

use std::path::Path;

use recorder::read::Recording;
use tidyarm_harness::recorded::{Replan, eval_recorded};

#[test]
fn the_committed_recording_loads_and_every_request_replans() {
    let file =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/recordings/black-block.mcap");
    let rec = Recording::open(&file).unwrap();
    assert!(rec.torn.is_none(), "{:?}", rec.torn);
    for (topic, schema) in recorder::topics::SCHEMAS {
        let c = rec
            .channels
            .get(topic)
            .unwrap_or_else(|| panic!("{topic} is missing from {}", file.display()));
        assert_eq!(c.schema, schema, "{topic}");
    }
    let text = rec
        .config_toml
        .as_deref()
        .expect("the recording holds its configuration");
    let cfg = rt_config::Config::from_toml_str(text, "fixture").unwrap();
    let r = eval_recorded(&rec, &cfg, "recording").unwrap();
    assert!(r.requests >= 2, "{r:?}");
    assert_eq!(
        r.skipped, 0,
        "every recorded request has its frames: {:?}",
        r.replans
    );
    for p in &r.replans {
        if let Replan::Differs {
            request_id, fields, ..
        } = p
        {
            eprintln!(
                "request {request_id} re-plans differently today: {} field(s), first {} (recorded {}, now {})",
                fields.len(),
                fields[0].path,
                fields[0].recorded,
                fields[0].replanned
            );
        }
    }
    eprintln!(
        "{} of {} recorded requests re-plan identically",
        r.identical, r.requests
    );
}
