//! The `planner/place` set kinds through the request handler: a whole set planned (valid layout,
//! pick order, proof when it cannot all fit), the gripped object first with its gripper poses,
//! the plan executed box by box agreeing with the checker, errors with reasons.

use planner::place::checker::{CheckSpec, check};
use planner::place::{Axis, Clearance, Placed};
use shared_types::place::{
    CLEARANCE_GRIP_AXIS, GRIP_AXIS_X, PICK_NONE, PLACE_KIND_SET, PLACE_KIND_SET_GRIPPED,
    PlaceObject, PlaceRequest, PlaceResponse, PlaceStatus, PlacedBox,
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

fn spec(cfg: &rt_config::Config) -> CheckSpec {
    CheckSpec {
        tray_w: cfg.cell.tray.size_m[0],
        tray_h: cfg.cell.tray.size_m[1],
        gap: cfg.gripper.finger_thickness_m + cfg.place.regrasp_margin_m,
        clearance: Clearance::GripAxis,
        rim: cfg.cell.tray.rim,
        tol: 1e-9,
    }
}

fn axis(code: u32) -> Axis {
    if code == GRIP_AXIS_X {
        Axis::X
    } else {
        Axis::Y
    }
}

fn slots_as_placed(r: &PlaceResponse) -> Vec<Placed> {
    r.set_slots()
        .iter()
        .filter(|s| s.placed == 1)
        .map(|s| Placed {
            x: s.x_m,
            y: s.y_m,
            w: s.w_m,
            h: s.h_m,
            rotated: s.rotated == 1,
            grip_axis: axis(s.grip_axis),
        })
        .collect()
}

const SIZES: [(f64, f64); 6] = [
    (0.08, 0.05),
    (0.06, 0.04),
    (0.07, 0.06),
    (0.05, 0.05),
    (0.09, 0.03),
    (0.05, 0.035),
];

#[test]
fn a_set_is_planned_whole_with_a_pick_order() {
    let cfg = rt_config::Config::default();
    let mut req = PlaceRequest {
        kind: PLACE_KIND_SET,
        clearance: CLEARANCE_GRIP_AXIS,
        ..PlaceRequest::default()
    };
    let objs: Vec<PlaceObject> = SIZES
        .iter()
        .enumerate()
        .map(|(i, &(w, h))| object(w, h, 0.4 * i as f64))
        .collect();
    req.set_set(&objs);
    let r = planner::place::service::handle(&req, &cfg);
    assert_eq!(r.status(), Some(PlaceStatus::Placed), "{}", r.reason_text());
    assert_eq!(r.n_set, 6);
    assert_eq!(r.n_set_placed, 6);
    assert_eq!(r.set_proved, 1);
    let mut picks: Vec<u32> = r.set_slots().iter().map(|s| s.pick).collect();
    picks.sort_unstable();
    assert_eq!(picks, (0..6).collect::<Vec<u32>>());
    check(&spec(&cfg), &slots_as_placed(&r)).unwrap();
    assert!(r.set_piece_m2 > 0.0);
}

#[test]
fn a_set_that_cannot_fit_is_tray_full_with_a_proof() {
    let cfg = rt_config::Config::default();
    let mut req = PlaceRequest {
        kind: PLACE_KIND_SET,
        clearance: CLEARANCE_GRIP_AXIS,
        ..PlaceRequest::default()
    };
    // three 0.14 × 0.09 objects on the 0.30 × 0.188 tray with 12 mm jaws: two fit, never three
    req.set_set(&[object(0.14, 0.09, 0.0); 3]);
    let r = planner::place::service::handle(&req, &cfg);
    assert_eq!(r.status(), Some(PlaceStatus::TrayFull));
    assert_eq!(r.set_proved, 1, "{}", r.reason_text());
    assert_eq!(r.n_set_placed, 2);
    assert!(
        r.reason_text().contains("2 of the 3"),
        "{}",
        r.reason_text()
    );
    assert_eq!(
        r.set_slots().iter().filter(|s| s.pick == PICK_NONE).count(),
        1
    );
    check(&spec(&cfg), &slots_as_placed(&r)).unwrap();
}

/// The supervisor's loop: plan with the gripped object first, put it where the plan says, then
/// re-plan the rest with it on the tray; every object ends up on the tray and the layout holds.
#[test]
fn gripped_object_goes_first_and_replanning_executes_the_plan() {
    let cfg = rt_config::Config::default();
    let mut rest: Vec<PlaceObject> = SIZES
        .iter()
        .enumerate()
        .map(|(i, &(w, h))| object(w, h, 0.3 * i as f64))
        .collect();
    let mut on_tray: Vec<PlacedBox> = Vec::new();
    while !rest.is_empty() {
        let gripped = rest.remove(0);
        let mut req = PlaceRequest {
            kind: PLACE_KIND_SET_GRIPPED,
            clearance: CLEARANCE_GRIP_AXIS,
            object: gripped,
            ..PlaceRequest::default()
        };
        req.set_placed(&on_tray);
        req.set_set(&rest);
        let r = planner::place::service::handle(&req, &cfg);
        assert_eq!(r.status(), Some(PlaceStatus::Placed), "{}", r.reason_text());
        assert_eq!(r.n_set as usize, rest.len());
        assert_eq!(
            r.n_set_placed as usize,
            rest.len(),
            "all the rest still fit"
        );
        // the gripped object is pick 0, the set follows
        assert!(
            r.set_slots()
                .iter()
                .all(|s| s.pick >= 1 && s.pick != PICK_NONE)
        );
        let z = r.place_pose[2];
        assert!((z - (cfg.cell.tray.t_base_tray.xyz_m[2] + 0.02)).abs() < 1e-9);
        on_tray.push(PlacedBox {
            x_m: r.x_m,
            y_m: r.y_m,
            w_m: r.w_m,
            h_m: r.h_m,
            grip_axis: r.grip_axis,
            _pad: 0,
        });
        // the plan for the rest is valid beside everything on the tray
        let mut all: Vec<Placed> = on_tray
            .iter()
            .map(|b| Placed {
                x: b.x_m,
                y: b.y_m,
                w: b.w_m,
                h: b.h_m,
                rotated: false,
                grip_axis: axis(b.grip_axis),
            })
            .collect();
        check(&spec(&cfg), &all).unwrap();
        all.extend(slots_as_placed(&r));
        check(&spec(&cfg), &all).unwrap();
    }
    assert_eq!(on_tray.len(), SIZES.len());
}

#[test]
fn a_gripped_object_that_fits_nowhere_is_tray_full() {
    let cfg = rt_config::Config::default();
    let mut req = PlaceRequest {
        kind: PLACE_KIND_SET_GRIPPED,
        clearance: CLEARANCE_GRIP_AXIS,
        object: object(0.25, 0.15, 0.0),
        ..PlaceRequest::default()
    };
    req.set_placed(&[PlacedBox {
        x_m: 0.0,
        y_m: 0.0,
        w_m: 0.1,
        h_m: 0.1,
        grip_axis: GRIP_AXIS_X,
        _pad: 0,
    }]);
    req.set_set(&[object(0.05, 0.05, 0.0)]);
    let r = planner::place::service::handle(&req, &cfg);
    assert_eq!(r.status(), Some(PlaceStatus::TrayFull));
    assert_eq!(r.n_set_placed, 0);
}

#[test]
fn bad_set_input_is_an_error_with_a_reason() {
    let cfg = rt_config::Config::default();
    let mut req = PlaceRequest {
        kind: PLACE_KIND_SET,
        ..PlaceRequest::default()
    };
    req.set_set(&[object(0.05, 0.05, 0.0), object(0.05, f64::NAN, 0.0)]);
    let r = planner::place::service::handle(&req, &cfg);
    assert_eq!(r.status(), Some(PlaceStatus::Error));
    assert!(
        r.reason_text().contains("set object 1"),
        "{}",
        r.reason_text()
    );
    req.n_set = 1000;
    let r = planner::place::service::handle(&req, &cfg);
    assert!(r.reason_text().contains("n_set"), "{}", r.reason_text());
    req.kind = 9;
    let r = planner::place::service::handle(&req, &cfg);
    assert!(r.reason_text().contains("kind 9"), "{}", r.reason_text());
}
