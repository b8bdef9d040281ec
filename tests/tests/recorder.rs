//! The recorder in a simulated cell, as a process: a recorded run holds every channel with its
//! schema and the counts the run implies, its grasp requests re-plan identically with this build,
//! `recorder replay` publishes its frames again on a private prefix, and a client speaking the
//! Foxglove WebSocket protocol receives camera frames while the cell runs.

use std::net::TcpStream;
use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use shared_types::frame::{frame_subscriber, open_camera_frame};
use shared_types::ipc::{IpcSetup, create_node};
use tidyarm_harness::cell::{SimCell, SimCellOptions};
use tidyarm_tests::{
    bin, cell_binaries, config_path, harness_with_cell_binaries, repo_root, temp_path,
    unique_prefix,
};

fn recording_of(out: &std::path::Path) -> PathBuf {
    let mut files: Vec<PathBuf> = std::fs::read_dir(out.join("recordings"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    assert_eq!(files.len(), 1, "one file for a short run: {files:?}");
    files.remove(0)
}

#[test]
fn a_recorded_run_has_every_channel_replans_identically_and_replays() {
    let exe = harness_with_cell_binaries();
    let prefix = unique_prefix("rec_run");
    let out = temp_path(&format!("{prefix}run"));
    let o = Command::new(&exe)
        .args(["run", "--config"])
        .arg(config_path())
        .arg("--scenario")
        .arg(repo_root().join("scenarios/thesis/black-block.toml"))
        .arg("--out")
        .arg(&out)
        .args(["--prefix", &prefix, "--max-objects", "1", "--record"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success(),
        "tidyarm-sim run --record failed:\n{stderr}"
    );
    let file = recording_of(&out);
    let rec = recorder::read::Recording::open(&file).unwrap();
    assert!(
        rec.torn.is_none(),
        "the recorder finished its file on SIGTERM: {:?}",
        rec.torn
    );
    for (topic, schema) in recorder::topics::SCHEMAS {
        let c = rec
            .channels
            .get(topic)
            .unwrap_or_else(|| panic!("{topic} missing: {:?}", rec.channels.keys()));
        assert_eq!(c.schema, schema, "{topic}");
    }
    let n = |t: &str| rec.channels[t].messages;
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["handed_over"], 1, "{stderr}");
    // robot/state at most 50 Hz of robot time (plus changes); in lockstep robot time can run
    // faster than the recorder reads a latest-value service, so fewer, never more
    let secs = rec.duration_s();
    let states = n(recorder::topics::ROBOT_STATE) as f64;
    assert!(
        states >= 10.0 * secs && states <= 55.0 * secs + 50.0,
        "{states} states in {secs} s"
    );
    // every grasp plan's frame is there, with an overlay on each planned one
    let plans: Vec<_> = rec.grasp_plans().collect();
    assert!(plans.len() >= 2, "a look on the table and one on the tray");
    for p in &plans {
        let seq = p.body["frame_seq"].as_u64().unwrap();
        assert!(
            rec.frame(seq).is_some(),
            "the frame {seq} of a plan is recorded"
        );
    }
    let planned = plans
        .iter()
        .filter(|p| p.body["status"] == "Some(Planned)")
        .count() as u64;
    assert_eq!(n(recorder::topics::GRASP_OVERLAY), planned);
    for kind in ["state", "grasp_plan", "placement", "ledger"] {
        assert!(rec.events.iter().any(|e| e.kind == kind), "no {kind} event");
    }
    assert!(
        n(recorder::topics::STATUS) as f64 >= 5.0 * secs,
        "status at ≥ 10 Hz"
    );
    // the report links the file
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains(&format!(
            "recordings/{}",
            file.file_name().unwrap().to_string_lossy()
        )),
        "{md}"
    );

    // the same build re-plans every recorded request identically
    let e = Command::new(&exe)
        .arg("eval-recorded")
        .arg(&file)
        .arg("--expect-identical")
        .output()
        .unwrap();
    assert!(
        e.status.success(),
        "eval-recorded:\n{}",
        String::from_utf8_lossy(&e.stderr)
    );
    let ev: serde_json::Value = serde_json::from_slice(&e.stdout).unwrap();
    assert_eq!(ev["identical"].as_u64(), Some(plans.len() as u64), "{ev}");

    // replayed on a private prefix, a subscriber sees the recorded frames
    let replay_prefix = unique_prefix("rec_replay");
    let ice = IpcSetup::from_cli(Some(&replay_prefix), None)
        .config()
        .unwrap();
    let node = create_node(&ice, "test-replay-sub").unwrap();
    let sub = frame_subscriber(&open_camera_frame(&node).unwrap()).unwrap();
    let mut replay = tidyarm_tests::Proc::spawn(
        bin("recorder", "recorder"),
        &[
            "replay",
            file.to_str().unwrap(),
            "--speed",
            "10",
            "--prefix",
            &replay_prefix,
        ],
    )
    .unwrap();
    let mut seen = Vec::new();
    let end = Instant::now() + Duration::from_secs(60);
    while seen.len() < rec.frames.len() && Instant::now() < end {
        while let Some(s) = sub.receive().unwrap() {
            let f = rec
                .frame(s.user_header().seq)
                .expect("a replayed frame is a recorded one");
            assert_eq!(s.payload(), &f.pixels[..]);
            seen.push(s.user_header().seq);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(
        seen.len() * 10 >= rec.frames.len() * 9,
        "{} of {} frames replayed",
        seen.len(),
        rec.frames.len()
    );
    assert!(replay.terminate(Duration::from_secs(10)));
    let _ = std::fs::remove_dir_all(&out);
}

fn read_text(
    ws: &mut tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>,
) -> serde_json::Value {
    loop {
        if let tungstenite::Message::Text(t) = ws.read().unwrap() {
            return serde_json::from_str(&t).unwrap();
        }
    }
}

#[test]
fn a_foxglove_client_receives_camera_frames_from_the_live_view_of_a_running_cell() {
    cell_binaries();
    let prefix = unique_prefix("rec_live");
    let out = temp_path(&format!("{prefix}cell"));
    let cell = SimCell::start(
        SimCellOptions::new(config_path(), &out)
            .prefix(prefix)
            .recorder(true),
    )
    .unwrap();
    let port = cell.live_port().expect("the recorder serves a live view");
    let mut req = tungstenite::client::IntoClientRequest::into_client_request(format!(
        "ws://127.0.0.1:{port}"
    ))
    .unwrap();
    req.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1".parse().unwrap(),
    );
    let (mut ws, resp) = tungstenite::connect(req).unwrap();
    assert_eq!(
        resp.headers()["sec-websocket-protocol"],
        "foxglove.websocket.v1"
    );
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_mut() {
        s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    }
    let info = read_text(&mut ws);
    assert_eq!(info["op"], "serverInfo", "{info}");
    let channel = loop {
        let m = read_text(&mut ws);
        if m["op"] == "advertise"
            && let Some(c) = m["channels"]
                .as_array()
                .unwrap()
                .iter()
                .find(|c| c["topic"] == recorder::topics::IMAGE)
        {
            assert_eq!(c["schemaName"], "foxglove.RawImage");
            break c["id"].as_u64().unwrap();
        }
    };
    let sub =
        serde_json::json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel}]});
    ws.send(tungstenite::Message::Text(sub.to_string().into()))
        .unwrap();
    // the grabber forwards the simulator's frames; every 10th reaches the recorder's channel
    let mut frames = 0;
    let end = Instant::now() + Duration::from_secs(60);
    while frames < 2 && Instant::now() < end {
        if let tungstenite::Message::Binary(b) = ws.read().unwrap() {
            assert_eq!(b[0], 1, "message data");
            assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 1);
            let img = <foxglove::messages::RawImage as foxglove::Decode>::decode(&b[13..]).unwrap();
            assert_eq!((img.width, img.height), (640, 480));
            assert_eq!(img.data.len(), (img.step * img.height) as usize);
            frames += 1;
        }
    }
    assert_eq!(frames, 2, "camera frames over the live view");
    drop(ws);
    drop(cell);
    let _ = std::fs::remove_dir_all(&out);
}
