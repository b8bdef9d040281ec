//! `planner/place` round trip over iceoryx2 (own prefix per test) and the request handler's
//! model → placement → gripper pose path.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use planner::place::checker::{CheckSpec, check};
use planner::place::{Axis, Clearance, Placed};
use shared_types::ipc::IpcSetup;
use shared_types::place::{
    CLEARANCE_GRIP_AXIS, GRIP_AXIS_X, GRIP_AXIS_Y, PlaceObject, PlaceRequest, PlaceResponse,
    PlaceStatus, PlacedBox, open_planner_place,
};

fn object(w: f64, h: f64, angle: f64) -> PlaceObject {
    PlaceObject {
        center_m: [0.1, 0.05],
        size_m: [w, h],
        angle_rad: angle,
        grasp_point_m: [0.1, 0.05],
        grasp_yaw_rad: angle + std::f64::consts::FRAC_PI_2,
        grasp_height_m: 0.02,
    }
}

fn to_placed(b: &PlacedBox) -> Placed {
    Placed {
        x: b.x_m,
        y: b.y_m,
        w: b.w_m,
        h: b.h_m,
        rotated: false,
        grip_axis: if b.grip_axis == GRIP_AXIS_X {
            Axis::X
        } else {
            Axis::Y
        },
    }
}

/// Fills the tray through the handler, feeding back every answer as the supervisor would, and
/// validates the layout with the independent checker.
#[test]
fn handler_fills_a_tray_until_full_and_layout_is_valid() {
    let cfg = rt_config::Config::default();
    let mut req = PlaceRequest {
        clearance: CLEARANCE_GRIP_AXIS,
        ..PlaceRequest::default()
    };
    let sizes = [
        (0.08, 0.05),
        (0.06, 0.04),
        (0.1, 0.07),
        (0.05, 0.05),
        (0.09, 0.03),
    ];
    let mut full = false;
    for i in 0..40 {
        let (w, h) = sizes[i % sizes.len()];
        req.request_id = i as u64;
        req.object = object(w, h, 0.3 * i as f64);
        let r = planner::place::service::handle(&req, &cfg);
        assert_eq!(r.request_id, i as u64);
        match r.status() {
            Some(PlaceStatus::Placed) => {
                let n = req.n_placed as usize;
                req.placed[n] = PlacedBox {
                    x_m: r.x_m,
                    y_m: r.y_m,
                    w_m: r.w_m,
                    h_m: r.h_m,
                    grip_axis: r.grip_axis,
                    _pad: 0,
                };
                req.n_placed += 1;
                // the place pose points down into the tray, above the tray floor
                let [_, _, _, qx, qy, qz, qw] = r.place_pose;
                let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    qw, qx, qy, qz,
                ));
                let z = q * nalgebra::Vector3::z();
                assert!(z.z < -0.99, "tool z {z:?}");
                let tray_z = cfg.cell.tray.t_base_tray.xyz_m[2];
                assert!((r.place_pose[2] - (tray_z + 0.02)).abs() < 1e-9);
                assert!(r.approach_pose[2] > r.place_pose[2]);
                // the TCP lies inside the placed box
                assert!(
                    r.tcp_in_tray_m[0] >= r.x_m - 1e-9
                        && r.tcp_in_tray_m[0] <= r.x_m + r.w_m + 1e-9
                );
                assert!(
                    r.tcp_in_tray_m[1] >= r.y_m - 1e-9
                        && r.tcp_in_tray_m[1] <= r.y_m + r.h_m + 1e-9
                );
            }
            Some(PlaceStatus::TrayFull) => {
                full = true;
                assert!(r.reason_text().contains("tray full"));
            }
            other => panic!("unexpected {other:?}: {}", r.reason_text()),
        }
    }
    assert!(full, "40 objects should overfill a 0.30 × 0.188 tray");
    assert!(req.n_placed >= 6);
    let placed: Vec<Placed> = req.placed().iter().map(to_placed).collect();
    let spec = CheckSpec {
        tray_w: cfg.cell.tray.size_m[0],
        tray_h: cfg.cell.tray.size_m[1],
        gap: cfg.gripper.finger_thickness_m + cfg.place.regrasp_margin_m,
        clearance: Clearance::GripAxis,
        rim: cfg.cell.tray.rim,
        tol: 1e-9,
    };
    check(&spec, &placed).unwrap();
}

#[test]
fn handler_rejects_bad_input_with_a_reason() {
    let cfg = rt_config::Config::default();
    let mut req = PlaceRequest {
        object: object(f64::NAN, 0.05, 0.0),
        ..PlaceRequest::default()
    };
    let r = planner::place::service::handle(&req, &cfg);
    assert_eq!(r.status(), Some(PlaceStatus::Error));
    assert!(r.reason_text().contains("size_m[0]"), "{}", r.reason_text());
    req.object = object(0.05, -0.01, 0.0);
    assert_eq!(
        planner::place::service::handle(&req, &cfg).status(),
        Some(PlaceStatus::Error)
    );
    req.object = object(0.05, 0.05, 0.0);
    req.set_method("no-such-method");
    let r = planner::place::service::handle(&req, &cfg);
    assert!(
        r.reason_text().contains("unknown method"),
        "{}",
        r.reason_text()
    );
    req.set_method("");
    req.n_placed = 1;
    req.placed[0] = PlacedBox {
        x_m: 0.0,
        y_m: 0.0,
        w_m: 0.05,
        h_m: 0.05,
        grip_axis: 7,
        _pad: 0,
    };
    let r = planner::place::service::handle(&req, &cfg);
    assert!(r.reason_text().contains("grip_axis"), "{}", r.reason_text());
}

#[test]
fn round_trip_over_iceoryx2() {
    let setup = IpcSetup::unique_for_test("place_round_trip");
    let ice = setup.config().expect("iceoryx2 config");
    let cfg = rt_config::Config::default();
    let stop = Arc::new(AtomicBool::new(false));
    let server = {
        let (ice, cfg, stop) = (ice.clone(), cfg.clone(), stop.clone());
        std::thread::spawn(move || planner::place::service::run(&ice, &cfg, &stop))
    };
    let node = shared_types::ipc::create_node(&ice, "place-test-client").expect("node");
    let svc = open_planner_place(&node).expect("service");
    let client = svc.client_builder().create().expect("client");
    let mut req = PlaceRequest {
        request_id: 42,
        clearance: CLEARANCE_GRIP_AXIS,
        ..PlaceRequest::default()
    };
    req.n_placed = 1;
    req.placed[0] = PlacedBox {
        x_m: 0.0,
        y_m: 0.0,
        w_m: 0.1,
        h_m: 0.06,
        grip_axis: GRIP_AXIS_Y,
        _pad: 0,
    };
    req.object = object(0.07, 0.04, 0.1);
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut got: Option<PlaceResponse> = None;
    'outer: while Instant::now() < deadline {
        let pending = client.send_copy(req).expect("send");
        let t = Instant::now();
        while t.elapsed() < Duration::from_millis(500) {
            if let Some(resp) = pending.receive().expect("receive") {
                got = Some(*resp.payload());
                break 'outer;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    stop.store(true, Ordering::Relaxed);
    server.join().expect("server thread").expect("server");
    drop(client);
    drop(svc);
    drop(node);
    remove_prefix_files(&setup.prefix);
    let r = got.expect("no response within 10 s");
    assert_eq!(r.request_id, 42);
    assert_eq!(r.status(), Some(PlaceStatus::Placed), "{}", r.reason_text());
    // not inside the existing box or its gripped strips
    let a = Placed {
        x: 0.0,
        y: 0.0,
        w: 0.1,
        h: 0.06,
        rotated: false,
        grip_axis: Axis::Y,
    };
    let b = Placed {
        x: r.x_m,
        y: r.y_m,
        w: r.w_m,
        h: r.h_m,
        rotated: r.rotated != 0,
        grip_axis: if r.grip_axis == GRIP_AXIS_X {
            Axis::X
        } else {
            Axis::Y
        },
    };
    let spec = CheckSpec {
        tray_w: 0.3,
        tray_h: 0.188,
        gap: cfg.gripper.finger_thickness_m + cfg.place.regrasp_margin_m,
        clearance: Clearance::GripAxis,
        rim: false,
        tol: 1e-9,
    };
    check(&spec, &[a, b]).unwrap();
    assert!((r.w_m * r.h_m - 0.07 * 0.04).abs() < 1e-12);
}

/// Removes what iceoryx2 leaves in /dev/shm under this test's own prefix (the node-id counter).
fn remove_prefix_files(prefix: &str) {
    if let Ok(d) = std::fs::read_dir("/dev/shm") {
        for e in d.flatten() {
            if e.file_name().to_string_lossy().starts_with(prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}
