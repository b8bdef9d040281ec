//! `docs/architecture.md` tables every iceoryx2 service with its QoS. This test opens each service
//! through its `shared-types` opener (on a prefix of its own) and checks the table against the
//! QoS the service was created with, and that the table names every service and no other, so the
//! page cannot drift from the code.

use iceoryx2::prelude::*;
use shared_types::ipc::{IpcSetup, create_node};
use std::collections::BTreeMap;

const DOC: &str = include_str!("../../docs/architecture.md");

/// One row of a services table: the backticked service name and the remaining cells.
fn rows() -> BTreeMap<String, Vec<String>> {
    let mut out = BTreeMap::new();
    for line in DOC.lines() {
        let Some(rest) = line.strip_prefix("| `") else {
            continue;
        };
        let Some((name, tail)) = rest.split_once("` |") else {
            continue;
        };
        if !name.contains('/') {
            continue;
        }
        let cells: Vec<String> = tail
            .trim_end()
            .trim_end_matches('|')
            .split(" | ")
            .map(|c| c.trim().to_string())
            .collect();
        assert!(
            out.insert(name.to_string(), cells).is_none(),
            "docs/architecture.md tables service {name} twice"
        );
    }
    out
}

/// The leading number of a cell such as `16, drained in order` or `1 (latest value)`.
fn leading_number(cell: &str, service: &str, column: &str) -> usize {
    let digits: String = cell.chars().take_while(|c| c.is_ascii_digit()).collect();
    digits.parse().unwrap_or_else(|_| {
        panic!("docs/architecture.md, {service}: the {column} cell {cell:?} does not start with a number")
    })
}

/// A cell `A / B` as (A, B).
fn pair(cell: &str, service: &str, column: &str) -> (usize, usize) {
    let (a, b) = cell.split_once(" / ").unwrap_or_else(|| {
        panic!("docs/architecture.md, {service}: the {column} cell {cell:?} is not `A / B`")
    });
    (
        leading_number(a, service, column),
        leading_number(b, service, column),
    )
}

struct PubSubQos {
    publishers: usize,
    subscribers: usize,
    buffer: usize,
    history: usize,
    safe_overflow: bool,
}

fn pub_sub_qos(c: &iceoryx2::service::static_config::publish_subscribe::StaticConfig) -> PubSubQos {
    PubSubQos {
        publishers: c.max_publishers(),
        subscribers: c.max_subscribers(),
        buffer: c.subscriber_max_buffer_size(),
        history: c.history_size(),
        safe_overflow: c.has_safe_overflow(),
    }
}

#[test]
fn the_services_table_matches_the_qos_the_openers_create() {
    let cfg = IpcSetup::unique_for_test("architecture_doc")
        .config()
        .unwrap();
    let node = create_node(&cfg, "architecture-doc").unwrap();

    let pub_sub: Vec<(&str, PubSubQos)> = vec![
        (
            shared_types::services::ROBOT_STATE,
            pub_sub_qos(
                shared_types::services::open_robot_state(&node)
                    .unwrap()
                    .static_config(),
            ),
        ),
        (
            shared_types::services::ROBOT_MOTION,
            pub_sub_qos(
                shared_types::services::open_robot_motion(&node)
                    .unwrap()
                    .static_config(),
            ),
        ),
        (
            shared_types::stop::ROBOT_STOP,
            pub_sub_qos(
                shared_types::stop::open_robot_stop(&node)
                    .unwrap()
                    .static_config(),
            ),
        ),
        (
            shared_types::frame::CAMERA_FRAME,
            pub_sub_qos(
                shared_types::frame::open_camera_frame(&node)
                    .unwrap()
                    .static_config(),
            ),
        ),
        (
            shared_types::frame::SIM_FRAME,
            pub_sub_qos(
                shared_types::frame::open_sim_frame(&node)
                    .unwrap()
                    .static_config(),
            ),
        ),
        (
            shared_types::services::SIM_CLOCK,
            pub_sub_qos(
                shared_types::services::open_sim_clock(&node)
                    .unwrap()
                    .static_config(),
            ),
        ),
        (
            shared_types::supervisor::SUPERVISOR_STATUS,
            pub_sub_qos(
                shared_types::supervisor::open_supervisor_status(&node)
                    .unwrap()
                    .static_config(),
            ),
        ),
        (
            shared_types::supervisor::SUPERVISOR_EVENTS,
            pub_sub_qos(
                shared_types::supervisor::open_supervisor_events(&node)
                    .unwrap()
                    .static_config(),
            ),
        ),
    ];
    let grasp = shared_types::grasp::open_planner_grasp(&node).unwrap();
    let place = shared_types::place::open_planner_place(&node).unwrap();
    let command = shared_types::supervisor::open_supervisor_command(&node).unwrap();
    let request_response = [
        (shared_types::grasp::PLANNER_GRASP, grasp.static_config()),
        (shared_types::place::PLANNER_PLACE, place.static_config()),
        (
            shared_types::supervisor::SUPERVISOR_COMMAND,
            command.static_config(),
        ),
    ];

    let mut table = rows();
    for (name, q) in &pub_sub {
        let cells = table
            .remove(*name)
            .unwrap_or_else(|| panic!("docs/architecture.md does not table service {name}"));
        // from → to | payload | publishers / subscribers | buffer | history | safe overflow
        assert_eq!(
            cells.len(),
            6,
            "{name}: pub/sub row has {} cells",
            cells.len()
        );
        assert_eq!(
            pair(&cells[2], name, "publishers / subscribers"),
            (q.publishers, q.subscribers),
            "{name}: publishers / subscribers"
        );
        assert_eq!(
            leading_number(&cells[3], name, "buffer"),
            q.buffer,
            "{name}: buffer"
        );
        assert_eq!(
            leading_number(&cells[4], name, "history"),
            q.history,
            "{name}: history"
        );
        let documented = if cells[5].starts_with("yes") {
            true
        } else if cells[5].starts_with("no") {
            false
        } else {
            panic!(
                "{name}: the safe-overflow cell {:?} is neither yes nor no",
                cells[5]
            )
        };
        assert_eq!(documented, q.safe_overflow, "{name}: safe overflow");
    }
    for (name, c) in &request_response {
        let cells = table
            .remove(*name)
            .unwrap_or_else(|| panic!("docs/architecture.md does not table service {name}"));
        // client → server | request → response | servers / clients | active requests per client
        assert_eq!(
            cells.len(),
            4,
            "{name}: request-response row has {} cells",
            cells.len()
        );
        assert_eq!(
            pair(&cells[2], name, "servers / clients"),
            (c.max_servers(), c.max_clients()),
            "{name}: servers / clients"
        );
        assert_eq!(
            leading_number(&cells[3], name, "active requests"),
            c.max_active_requests_per_client(),
            "{name}: active requests per client"
        );
        assert!(
            !c.does_support_fire_and_forget_requests(),
            "{name}: the page says fire-and-forget requests are disabled"
        );
    }
    assert!(
        table.is_empty(),
        "docs/architecture.md tables services no opener creates: {:?}",
        table.keys().collect::<Vec<_>>()
    );
}

/// Every `pub const NAME: &str = "a/b";` of `shared-types/src`, i.e. every service name.
fn service_name_constants() -> Vec<String> {
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&src).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "rs") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        for line in text.lines() {
            let line = line.trim();
            if !line.starts_with("pub const ") {
                continue;
            }
            let Some((_, value)) = line.split_once(": &str = \"") else {
                continue;
            };
            let value = value.trim_end_matches("\";");
            if value.contains('/') && !value.contains(' ') {
                names.push(value.to_string());
            }
        }
    }
    names.sort();
    names
}

#[test]
fn every_service_name_of_shared_types_is_tabled() {
    let names = service_name_constants();
    assert!(
        names.len() >= 11,
        "found only {names:?} in shared-types/src"
    );
    let table = rows();
    let missing: Vec<&String> = names.iter().filter(|n| !table.contains_key(*n)).collect();
    assert!(
        missing.is_empty(),
        "docs/architecture.md does not table the services {missing:?}"
    );
}
