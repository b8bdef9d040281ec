//! The benchmark's four headline columns through the `planner/place` request handler, one
//! request per box with the boxes on the tray fed back as the supervisor does (metres, the cell's
//! quantum, the config's method, mode and jaw): every fill places the same boxes with the same
//! utilisation as `place-bench`'s fill, so the benchmark's figures are the service's.

use planner::place::bench::{self, GripMode, Setting};
use planner::place::br;
use planner::place::packer::{Mode, Packer};
use planner::place::{Clearance, Method};
use shared_types::place::{CLEARANCE_CONFIG, PlaceObject, PlaceRequest, PlaceStatus, PlacedBox};

/// A config that makes the service pack like the benchmark setting (BR tray in metres, jaw = g).
fn config(s: &Setting) -> rt_config::Config {
    let mut c = rt_config::Config::default();
    c.cell.tray.size_m = [
        br::CONTAINER[0] as f64 * bench::BR_UNIT_M,
        br::CONTAINER[1] as f64 * bench::BR_UNIT_M,
    ];
    c.cell.tray.rim = s.rim;
    c.gripper.finger_thickness_m = s.gap * bench::BR_UNIT_M;
    c.place.regrasp_margin_m = 0.0;
    c.place.clearance = s.clearance.name().into();
    c.place.method = "best".into();
    c.place.mode = match s.mode {
        Mode::Stop => "stop".into(),
        Mode::Skip => "skip".into(),
    };
    c
}

/// One fill through the handler: (utilisation, boxes placed).
fn fill_via_service(
    s: &Setting,
    cfg: &rt_config::Config,
    footprints: &[(f64, f64)],
) -> (f64, usize) {
    let mut req = PlaceRequest {
        clearance: CLEARANCE_CONFIG,
        ..PlaceRequest::default()
    };
    let mut util = 0.0;
    for (i, &(w, h)) in footprints.iter().enumerate() {
        let (w, h) = (w * bench::BR_UNIT_M, h * bench::BR_UNIT_M);
        // lying along table x, jaws closing along y (the benchmark's short-side grip)
        req.object = PlaceObject {
            center_m: [0.2, 0.1],
            size_m: [w, h],
            angle_rad: 0.0,
            grasp_point_m: [0.2, 0.1],
            grasp_yaw_rad: std::f64::consts::FRAC_PI_2,
            grasp_height_m: 0.02,
        };
        req.request_id = i as u64;
        let r = planner::place::service::handle(&req, cfg);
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
                util = r.utilisation;
            }
            Some(PlaceStatus::TrayFull) if s.mode == Mode::Stop => break,
            Some(PlaceStatus::TrayFull) => {}
            other => panic!("box {i}: {other:?} {}", r.reason_text()),
        }
    }
    (util, req.n_placed as usize)
}

#[test]
fn the_four_columns_through_the_service_match_the_benchmark_fill_by_fill() {
    let settings = [
        (Mode::Stop, 0.0, Clearance::Inflate),
        (Mode::Skip, 0.0, Clearance::Inflate),
        (Mode::Stop, 10.0, Clearance::GripAxis),
        (Mode::Skip, 10.0, Clearance::GripAxis),
    ];
    for (mode, gap, clearance) in settings {
        let s = Setting {
            mode,
            gap,
            clearance,
            grip: GripMode::Short,
            rim: false,
        };
        let cfg = config(&s);
        let method = Method::best(clearance, mode == Mode::Skip);
        let mut packer = Packer::new(bench::packer_config(&s, method));
        for class in [1, 4, 8, 12, 15] {
            for problem in 1..=2 {
                for order in 0..2 {
                    let types = br::instance(class, problem).unwrap();
                    let mut fp = br::footprints(&types);
                    br::shuffle(&mut fp, class, problem, order);
                    // at most 40 boxes: a fill ends (or skips its rest) well before
                    let fp = &fp[..fp.len().min(40)];
                    let want = bench::fill(&mut packer, &bench::stream_m(&s, fp), mode);
                    let got = fill_via_service(&s, &cfg, fp);
                    assert!(want.1 >= 5, "a real fill: {want:?}");
                    assert_eq!(
                        got, want,
                        "{mode:?} g{gap} {clearance:?}: class {class} problem {problem} order {order}"
                    );
                }
            }
        }
    }
}
