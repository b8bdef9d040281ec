//! The recorder's core written and read back without iceoryx2: every channel with its schema and
//! the expected counts, frames exact, rotation, a torn file, and the live view over
//! `foxglove.websocket.v1`.

use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use recorder::read::Recording;
use recorder::record::{LiveOptions, Recorder, RecorderOptions, start_live};
use recorder::topics;
use shared_types::frame::{FRAME_JOINTS_VALID, FrameHeader, PixelFormat};
use shared_types::state::RobotState;
use shared_types::supervisor::{SupervisorEvent, SupervisorStatus, event_kind};

fn cfg() -> rt_config::Config {
    rt_config::Config::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/tidyarm.toml"))
        .unwrap()
}

fn fresh_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tidyarm-recorder-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn options(dir: &Path) -> RecorderOptions {
    RecorderOptions {
        dir: dir.into(),
        state_hz: 50.0,
        frame_every: 10,
        rotate_bytes: 1 << 40,
        rotate_ns: u64::MAX,
        chunk_bytes: 4 * 1024 * 1024,
    }
}

const T0: u64 = 1_800_000_000_000_000_000;

fn frame(seq: u64, robot_ms: u64) -> (FrameHeader, Vec<u8>) {
    let mut h = FrameHeader::new(seq, 64, 48, PixelFormat::Gray8);
    h.capture_robot_time_ns = robot_ms * 1_000_000;
    h.flags = FRAME_JOINTS_VALID;
    h.q_rad = cfg().cell.start_q_rad;
    let px = (0..64 * 48)
        .map(|i| ((i as u64 * 7 + seq) % 251) as u8)
        .collect();
    (h, px)
}

/// One second of a cell: 500 states, 30 frames, 10 status samples, a state change, a grasp plan
/// on frame 17 (not an N-th one) and a placement.
fn feed(r: &mut Recorder) {
    let mut frames = 0;
    for cycle in 0..500u64 {
        let ms = cycle * 2;
        let now = T0 + ms * 1_000_000;
        let q = cfg().cell.start_q_rad;
        r.on_state(
            &RobotState {
                cycle,
                robot_time_ns: ms * 1_000_000,
                q_msr_rad: q,
                faults: if cycle >= 400 { 2 } else { 0 },
                ..RobotState::default()
            },
            now,
        );
        if ms * 30 / 1000 >= frames {
            frames += 1;
            let (h, px) = frame(frames, ms);
            r.on_frame(&h, &px, now);
        }
        if cycle % 50 == 0 {
            r.on_status(
                &SupervisorStatus {
                    seq: cycle / 50,
                    robot_time_ns: ms * 1_000_000,
                    ..SupervisorStatus::default()
                },
                now,
            );
        }
        if cycle == 300 {
            r.on_event(
                &SupervisorEvent::new(
                    event_kind::STATE,
                    1,
                    ms * 1_000_000,
                    -1,
                    &serde_json::json!({"from": "look", "to": "plan_grasp"}),
                ),
                now,
            );
            r.on_event(
                &SupervisorEvent::new(
                    event_kind::GRASP_PLAN,
                    2,
                    ms * 1_000_000,
                    0,
                    &serde_json::json!({
                        "request_id": 1, "frame_seq": 17, "frame2_seq": 0, "method": 2,
                        "status": "Some(Planned)", "n_objects": 1, "selected_object": 0,
                        "selected": {"x_m": 0.0, "y_m": 0.0, "yaw_rad": 0.3, "opening_m": 0.04, "score": 0.8},
                        "objects": [{"box_table_m": [-0.02, -0.01, 0.02, -0.01, 0.02, 0.01, -0.02, 0.01], "height_m": 0.025, "n_candidates": 3}],
                    }),
                ),
                now,
            );
            r.on_event(
                &SupervisorEvent::new(event_kind::PLACEMENT, 3, ms * 1_000_000, 0, &serde_json::json!({"status": "Some(Placed)", "slot_m": [0.0, 0.0, 0.04, 0.02], "rotated": false, "object": 0})),
                now,
            );
        }
        r.tick(now).unwrap();
    }
}

#[test]
fn a_recording_has_every_channel_with_its_schema_and_the_frames_exactly() {
    let dir = fresh_dir("channels");
    let mut r = Recorder::new(&cfg(), options(&dir), T0).unwrap();
    feed(&mut r);
    let stats = r.finish().unwrap();
    assert_eq!(stats.files.len(), 1);
    let rec = Recording::open(&stats.files[0]).unwrap();
    assert!(rec.torn.is_none(), "{:?}", rec.torn);
    for (topic, schema) in topics::SCHEMAS {
        let c = rec
            .channels
            .get(topic)
            .unwrap_or_else(|| panic!("{topic} missing: {:?}", rec.channels.keys()));
        assert_eq!(c.schema, schema, "{topic}");
        let enc = if schema.starts_with("foxglove.") {
            "protobuf"
        } else {
            "jsonschema"
        };
        assert_eq!(c.schema_encoding, enc, "{topic}");
    }
    let n = |t: &str| rec.channels[t].messages;
    // 1 s at 50 Hz, plus the one fault change
    assert!(
        (50..=52).contains(&n(topics::ROBOT_STATE)),
        "{}",
        n(topics::ROBOT_STATE)
    );
    // frames 1, 11, 21 (every 10th of 30) and the planned 17
    assert_eq!(n(topics::IMAGE), 4);
    assert_eq!(n(topics::FRAME_HEADER), 4);
    assert_eq!(n(topics::GRASP_OVERLAY), 1);
    assert_eq!(n(topics::STATUS), 10);
    assert_eq!(n(topics::EVENTS), 3);
    assert_eq!(n(topics::CONFIG), 1);
    assert!(n(topics::LOG) >= 2, "the state change and the fault");
    assert_eq!(stats.plan_frames_missing, 0);
    let seqs: Vec<u64> = rec.frames.iter().map(|f| f.header.seq).collect();
    assert_eq!(seqs, vec![1, 11, 17, 21]);
    let (h, px) = frame(17, 0);
    let got = rec.frame(17).unwrap();
    assert_eq!(got.pixels, px);
    assert_eq!(got.header.q_rad, h.q_rad);
    assert_eq!(got.header.flags, h.flags);
    // the timeline is robot time on the epoch where it was first seen
    assert_eq!(got.log_time_ns, T0 + got.header.capture_robot_time_ns);
    assert_eq!(rec.grasp_plans().count(), 1);
    let back =
        rt_config::Config::from_toml_str(rec.config_toml.as_deref().unwrap(), "recorded").unwrap();
    assert_eq!(back.camera, cfg().camera, "the configuration round-trips");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn files_rotate_by_size_and_each_opens_on_its_own_and_a_torn_one_reads_up_to_its_cut() {
    let dir = fresh_dir("rotate");
    let mut o = options(&dir);
    o.rotate_bytes = 20_000;
    o.chunk_bytes = 4096;
    let mut r = Recorder::new(&cfg(), o, T0).unwrap();
    feed(&mut r);
    let stats = r.finish().unwrap();
    assert!(stats.files.len() >= 2, "{:?}", stats.files);
    for f in &stats.files {
        let rec = Recording::open(f).unwrap();
        assert!(
            rec.config_toml.is_some(),
            "{} has its configuration",
            f.display()
        );
        assert!(rec.channels.contains_key(topics::CALIBRATION));
    }
    // a recorder killed mid-file: the bytes up to a cut still read, and it says it is torn
    let whole = std::fs::read(&stats.files[0]).unwrap();
    let cut = &whole[..whole.len() * 2 / 3];
    let rec = Recording::from_bytes(Path::new("cut.mcap"), cut).unwrap();
    assert!(rec.torn.is_some());
    let garbage =
        Recording::from_bytes(Path::new("junk.mcap"), b"not an mcap file at all").unwrap_err();
    assert!(garbage.to_string().contains("junk.mcap"), "{garbage}");
    std::fs::remove_dir_all(&dir).unwrap();
}

fn read_text(
    ws: &mut tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>,
) -> serde_json::Value {
    loop {
        match ws.read().unwrap() {
            tungstenite::Message::Text(t) => return serde_json::from_str(&t).unwrap(),
            _ => continue,
        }
    }
}

#[test]
fn a_foxglove_websocket_client_subscribes_to_the_camera_and_receives_frames() {
    let dir = fresh_dir("live");
    let mut o = options(&dir);
    o.frame_every = 1;
    let mut r = Recorder::new(&cfg(), o, T0).unwrap();
    let server = start_live(
        &r,
        &LiveOptions {
            bind: "127.0.0.1".into(),
            port: 0,
        },
    )
    .unwrap();
    let url = format!("ws://127.0.0.1:{}", server.port());
    let mut req =
        tungstenite::client::IntoClientRequest::into_client_request(url.as_str()).unwrap();
    // The SDK serves the foxglove.websocket.v1 protocol under its current name, foxglove.sdk.v1
    // (the same messages); a client that offers both is served.
    req.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1, foxglove.sdk.v1".parse().unwrap(),
    );
    let (mut ws, resp) = tungstenite::connect(req).unwrap();
    assert_eq!(resp.headers()["sec-websocket-protocol"], "foxglove.sdk.v1");
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_mut() {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }
    // serverInfo, then the advertisement of the channels
    let mut image_channel = None;
    while image_channel.is_none() {
        let m = read_text(&mut ws);
        if m["op"] == "advertise" {
            image_channel = m["channels"]
                .as_array()
                .unwrap()
                .iter()
                .find(|c| c["topic"] == topics::IMAGE)
                .map(|c| c["id"].as_u64().unwrap());
        }
    }
    let sub = serde_json::json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": image_channel.unwrap()}]});
    ws.send(tungstenite::Message::Text(sub.to_string().into()))
        .unwrap();
    // a frame every 50 ms (each one recorded: frame_every 1) until the subscription has taken
    // effect and one arrives
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_mut() {
        s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    }
    let end = Instant::now() + Duration::from_secs(20);
    let mut seq = 0;
    let payload = loop {
        assert!(Instant::now() < end, "no frame reached the client");
        seq += 1;
        let (h, px) = frame(seq, seq);
        r.on_frame(&h, &px, T0);
        match ws.read() {
            Ok(tungstenite::Message::Binary(b)) => break b,
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) => panic!("{e}"),
        }
    };
    // opcode 1 (message data), subscription id, timestamp, then the RawImage
    assert_eq!(payload[0], 1);
    assert_eq!(u32::from_le_bytes(payload[1..5].try_into().unwrap()), 7);
    let img = <foxglove::messages::RawImage as foxglove::Decode>::decode(&payload[13..]).unwrap();
    assert_eq!(
        (img.width, img.height, img.encoding.as_str()),
        (64, 48, "mono8")
    );
    drop(ws);
    // a viewer that knows the protocol only by its old name is served too
    let mut old =
        tungstenite::client::IntoClientRequest::into_client_request(url.as_str()).unwrap();
    old.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1".parse().unwrap(),
    );
    let (mut ws, resp) = tungstenite::connect(old).unwrap();
    assert_eq!(
        resp.headers()["sec-websocket-protocol"],
        "foxglove.websocket.v1"
    );
    if let tungstenite::stream::MaybeTlsStream::Plain(s) = ws.get_mut() {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }
    assert_eq!(read_text(&mut ws)["op"], "serverInfo");
    drop(ws);
    server.stop();
    r.finish().unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}
