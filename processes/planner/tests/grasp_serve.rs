//! `planner/grasp` round trips over iceoryx2 (own prefix per test): frames by sequence number,
//! latest, two frames, and `FrameGone` for frames no longer (or never) held — never a hang.

use opencv::prelude::*;
use planner::grasp::Method;
use planner::serve::{ServeOptions, run_grasp_server};
use planner::vision::camera::Camera;
use planner::vision::synthetic::{self, box_prism};
use shared_types::frame::{
    FRAME_POSE_VALID, FrameHeader, PixelFormat, frame_publisher, open_camera_frame,
};
use shared_types::grasp::*;
use shared_types::ipc::IpcSetup;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[test]
fn grasp_requests_by_sequence_latest_two_frames_and_frame_gone() {
    let setup = IpcSetup::unique_for_test("grasp_serve");
    let ice = setup.config().expect("iceoryx2 config");
    let _ = shared_types::ipc::cleanup_stale_nodes(&ice);
    let mut cfg = rt_config::Config::default();
    // the synthetic camera: f = 600, no distortion, the table at (0.5, 0.2, 0) in the base
    cfg.camera.fx = 600.0;
    cfg.camera.fy = 600.0;
    cfg.camera.cx = 320.0;
    cfg.camera.cy = 240.0;
    cfg.camera.dist = [0.0; 5];
    cfg.cell.table.t_base_table = rt_config::Pose::new([0.5, 0.2, 0.0], [0.0; 3]);
    let stop = Arc::new(AtomicBool::new(false));
    let server = {
        let (ice, cfg, stop) = (ice.clone(), cfg.clone(), stop.clone());
        std::thread::spawn(move || {
            run_grasp_server(
                &ice,
                &cfg,
                ServeOptions {
                    keep: 4,
                    default_method: Method::Thesis,
                    overlay_dir: None,
                },
                &stop,
            )
        })
    };
    let node = shared_types::ipc::create_node(&ice, "grasp-test-client").expect("node");
    let frames = open_camera_frame(&node).expect("camera/frame");
    let publisher = frame_publisher(&frames).expect("publisher");
    let svc = open_planner_grasp(&node).expect("planner/grasp");
    let client = svc.client_builder().create().expect("client");

    let ask = |req: GraspRequest| -> GraspResponse {
        let t0 = Instant::now();
        loop {
            // the server may not be up yet: retry until a response arrives
            let pending = client.send_copy(req).expect("send");
            let t1 = Instant::now();
            while t1.elapsed() < Duration::from_millis(500) {
                if let Some(r) = pending.receive().expect("receive") {
                    return *r.payload();
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            assert!(t0.elapsed() < Duration::from_secs(20), "no answer: a hang");
        }
    };

    // frames 1..=6 with the block moving 1 cm per frame; the server keeps 4
    let (cam_json, t_base_table) = synthetic::nadir_camera(0.0, 0.0, 0.40, [0.0; 5]);
    let cam = Camera::new(&cam_json, t_base_table, 640, 480, "test").unwrap();
    for seq in 1..=6u64 {
        let x = 0.01 * seq as f64 - 0.03;
        let img = synthetic::render(
            &cam,
            &[box_prism(x, 0.0, 0.2, 0.1, 0.02, 0.006, 35.0)],
            185.0,
            3.0,
            seq,
        )
        .unwrap();
        let bytes = img.data_bytes().unwrap().to_vec();
        let mut h = FrameHeader::new(seq, 640, 480, PixelFormat::Gray8);
        h.flags = FRAME_POSE_VALID;
        h.t_base_camera = cam_json.t_base_camera;
        let s = publisher.loan_slice_uninit(bytes.len()).expect("loan");
        let mut s = s;
        *s.user_header_mut() = h;
        s.write_from_slice(&bytes).send().expect("send frame");
        std::thread::sleep(Duration::from_millis(20));
    }
    // wait until the server holds frame 6
    let t0 = Instant::now();
    let mut r = ask(GraspRequest {
        request_id: 1,
        frame_seq: 6,
        ..Default::default()
    });
    while r.status() == Some(GraspStatus::FrameGone) && t0.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
        r = ask(GraspRequest {
            request_id: 1,
            frame_seq: 6,
            ..Default::default()
        });
    }
    assert_eq!(r.request_id, 1);
    assert_eq!(
        r.status(),
        Some(GraspStatus::Planned),
        "{}",
        r.reason_text()
    );
    assert_eq!(r.frame_seq, 6);
    assert_eq!(r.method, GRASP_METHOD_THESIS);
    assert!(
        (r.selected.x_m - 0.03).abs() < 0.008,
        "x {}",
        r.selected.x_m
    );
    assert_eq!(r.n_objects, 1);
    assert_eq!(r.newest_seq, 6);
    assert_eq!(r.oldest_seq, 3, "keeps the last 4 frames");

    // an older frame that was dropped, and one that never came: FrameGone, not a hang
    for (id, seq) in [(2u64, 1u64), (3, 99)] {
        let g = ask(GraspRequest {
            request_id: id,
            frame_seq: seq,
            ..Default::default()
        });
        assert_eq!(g.request_id, id);
        assert_eq!(
            g.status(),
            Some(GraspStatus::FrameGone),
            "{}",
            g.reason_text()
        );
        assert!(
            g.reason_text().contains(&seq.to_string()),
            "{}",
            g.reason_text()
        );
    }
    // a held older frame plans its own block position
    let f4 = ask(GraspRequest {
        request_id: 4,
        frame_seq: 4,
        method: GRASP_METHOD_IMPROVED,
        ..Default::default()
    });
    assert_eq!(
        f4.status(),
        Some(GraspStatus::Planned),
        "{}",
        f4.reason_text()
    );
    assert_eq!(f4.method, GRASP_METHOD_IMPROVED);
    assert!(
        (f4.selected.x_m - 0.01).abs() < 0.008,
        "x {}",
        f4.selected.x_m
    );
    // latest
    let l = ask(GraspRequest {
        request_id: 5,
        flags: GRASP_FLAG_LATEST,
        ..Default::default()
    });
    assert_eq!(l.frame_seq, 6);
    // two frames; second one gone
    let two = ask(GraspRequest {
        request_id: 6,
        frame_seq: 6,
        frame2_seq: 5,
        flags: GRASP_FLAG_TWO_FRAMES,
        method: GRASP_METHOD_IMPROVED,
        ..Default::default()
    });
    assert_eq!(
        two.status(),
        Some(GraspStatus::Planned),
        "{}",
        two.reason_text()
    );
    assert_eq!(two.frame2_seq, 5);
    let gone2 = ask(GraspRequest {
        request_id: 7,
        frame_seq: 6,
        frame2_seq: 2,
        flags: GRASP_FLAG_TWO_FRAMES,
        ..Default::default()
    });
    assert_eq!(gone2.status(), Some(GraspStatus::FrameGone));
    // bad method code
    let bad = ask(GraspRequest {
        request_id: 8,
        frame_seq: 6,
        method: 77,
        ..Default::default()
    });
    assert_eq!(bad.status(), Some(GraspStatus::Error));

    stop.store(true, Ordering::Relaxed);
    server.join().unwrap().unwrap();
}
