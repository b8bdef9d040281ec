//! Planning on synthetic frames with known geometry: the expected pair within tolerance, both
//! methods, curved and composite objects, neighbours, parallax, bad inputs and determinism.

use super::geom::{self, P2};
use super::plan::{Frame, GraspPlan, Method, Params, plan};
use super::quality::Jaws;
use crate::vision::camera::Camera;
use crate::vision::synthetic::{self, Prism, box_prism, disc_prism};
use rt_config::GraspConfig;
use std::f64::consts::{FRAC_PI_2, PI};

fn params() -> Params {
    Params {
        grasp: GraspConfig::default(),
        jaws: Jaws::default(),
    }
}

fn camera_at(x: f64, y: f64) -> Camera {
    let (json, t) = synthetic::nadir_camera(x, y, 0.40, [0.0; 5]);
    Camera::new(&json, t, 640, 480, "test").unwrap()
}

fn run(prisms: &[Prism], method: Method) -> GraspPlan {
    let cam = camera_at(0.0, 0.0);
    let img = synthetic::render(&cam, prisms, 185.0, 3.0, 1).unwrap();
    plan(
        &params(),
        method,
        Frame {
            gray: &img,
            camera: &cam,
        },
        None,
    )
    .unwrap()
}

fn axis_err(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(PI);
    d.min(PI - d)
}

#[test]
fn block_thesis_pair_is_across_the_width_at_the_centre() {
    let yaw = 0.3;
    let plan = run(
        &[box_prism(0.01, -0.02, yaw, 0.10, 0.02, 0.0005, 35.0)],
        Method::Thesis,
    );
    assert_eq!(plan.objects.len(), 1, "{plan:#?}");
    let s = plan.selected.as_ref().expect("a grasp");
    assert!(geom::dist([s.x_m, s.y_m], [0.01, -0.02]) < 0.004, "{s:?}");
    assert!(
        axis_err(s.yaw_rad, yaw + FRAC_PI_2) < 3f64.to_radians(),
        "{s:?}"
    );
    let c = &plan.objects[0].candidates[0];
    assert!(
        (c.distance_m - 0.02).abs() < 0.002,
        "width {}",
        c.distance_m
    );
    assert!(c.overlap_m > 0.08, "overlap {}", c.overlap_m);
    assert!(plan.gripper_pose_base.is_some());
    // the thesis's mass limit 2 μ F / g with μ = 0.25, F = 14 N
    assert!((plan.max_mass_kg - 0.7135).abs() < 1e-3);
}

#[test]
fn block_improved_agrees_and_reports_components() {
    let yaw = -0.7;
    let plan = run(
        &[box_prism(-0.03, 0.02, yaw, 0.10, 0.02, 0.02, 35.0)],
        Method::Improved,
    );
    let s = plan.selected.as_ref().expect("a grasp");
    assert!(geom::dist([s.x_m, s.y_m], [-0.03, 0.02]) < 0.004, "{s:?}");
    assert!(
        axis_err(s.yaw_rad, yaw + FRAC_PI_2) < 3f64.to_radians(),
        "{s:?}"
    );
    let c = &plan.objects[0].candidates[0];
    assert!(
        c.score.eval.is_some() && c.score.robust_pass.is_some(),
        "{c:?}"
    );
    assert!(c.score.robust_pass.unwrap() > 0.7, "{c:#?}");
    let p = c.p_success.expect("improved predicts p_success");
    assert!(p > 0.5 && p < 1.0, "{c:#?}");
    assert_eq!(s.p_success, Some(p));
    // the thesis method predicts none
    let t = run(
        &[box_prism(-0.03, 0.02, yaw, 0.10, 0.02, 0.02, 35.0)],
        Method::Thesis,
    );
    assert_eq!(t.selected.as_ref().expect("a grasp").p_success, None);
}

#[test]
fn below_min_p_success_the_answer_is_no_plan_with_the_reason() {
    let block = box_prism(-0.03, 0.02, -0.7, 0.10, 0.02, 0.02, 35.0);
    let planned = run(std::slice::from_ref(&block), Method::Improved);
    let p = planned.objects[0].candidates[0].p_success.unwrap();
    let cam = camera_at(0.0, 0.0);
    let img = synthetic::render(&cam, &[block], 185.0, 3.0, 1).unwrap();
    let mut strict = params();
    strict.grasp.min_p_success = (p + 1e-6).min(1.0);
    let rejected = plan(
        &strict,
        Method::Improved,
        Frame {
            gray: &img,
            camera: &cam,
        },
        None,
    )
    .unwrap();
    assert!(rejected.selected.is_none(), "{:?}", rejected.selected);
    let o = &rejected.objects[0];
    assert!(!o.planned);
    assert!(
        o.reason.as_deref().unwrap_or("").contains("min_p_success"),
        "{:?}",
        o.reason
    );
    // the candidate and its prediction are still reported
    assert_eq!(o.candidates[0].p_success, Some(p));
}

#[test]
fn disc_has_no_thesis_grasp_but_an_antipodal_one() {
    let d = disc_prism(0.02, 0.01, 0.02, 0.001, 40.0);
    let t = run(std::slice::from_ref(&d), Method::Thesis);
    assert_eq!(t.objects.len(), 1);
    assert!(t.selected.is_none(), "{:?}", t.selected);
    assert!(t.reason.is_some());
    let i = run(&[d], Method::Improved);
    let s = i.selected.as_ref().expect("an antipodal grasp");
    assert!(geom::dist([s.x_m, s.y_m], [0.02, 0.01]) < 0.003, "{s:?}");
    let c = &i.objects[0].candidates[0];
    assert!((c.distance_m - 0.04).abs() < 0.003, "{c:?}");
}

/// A spoon: a long thin handle and a wide bowl that carries the centre of mass.
fn spoon() -> Prism {
    let mut poly: Vec<P2> = vec![[-0.10, -0.005]];
    let d = (0.005f64 / 0.025).asin();
    for k in 0..=40 {
        let a = -PI + d + k as f64 * (2.0 * PI - 2.0 * d) / 40.0;
        poly.push([0.045 + 0.025 * a.cos(), 0.025 * a.sin()]);
    }
    poly.push([-0.10, 0.005]);
    Prism {
        poly,
        height_m: 0.001,
        grey: 30.0,
    }
}

#[test]
fn spoon_thesis_takes_the_handle_improved_goes_near_the_centroid() {
    let sp = spoon();
    let com = geom::centroid(&sp.poly);
    let t = run(std::slice::from_ref(&sp), Method::Thesis);
    let ts = t.selected.as_ref().expect("thesis grasps the handle");
    assert!(ts.x_m < 0.0, "thesis on the handle: {ts:?}");
    // a 1 mm sheet without a second frame: the prediction is low, so the threshold is off here;
    // this is about where the ranking goes
    let cam = camera_at(0.0, 0.0);
    let img = synthetic::render(&cam, &[sp], 185.0, 3.0, 1).unwrap();
    let mut any = params();
    any.grasp.min_p_success = 0.0;
    let i = plan(
        &any,
        Method::Improved,
        Frame {
            gray: &img,
            camera: &cam,
        },
        None,
    )
    .unwrap();
    let is = i.selected.as_ref().expect("improved grasp");
    let dt = geom::dist([ts.x_m, ts.y_m], com);
    let di = geom::dist([is.x_m, is.y_m], com);
    assert!(
        di < dt,
        "improved {di} should be nearer the centroid than thesis {dt}"
    );
}

#[test]
fn pair_across_two_objects_is_never_chosen_and_neighbours_block_jaws() {
    // two parallel bars 1 cm apart: edges of different bars pair up within the opening
    let a = box_prism(0.0, 0.0, 0.0, 0.12, 0.012, 0.02, 35.0);
    let b = box_prism(0.0, 0.022, 0.0, 0.12, 0.012, 0.02, 35.0);
    let plan = run(&[a, b], Method::Improved);
    assert_eq!(plan.objects.len(), 2);
    for o in &plan.objects {
        for c in &o.candidates {
            if c.score.predicted == Some(super::quality::Predicted::Success) {
                // a grasp across the bar's width (y) would put a jaw on the neighbour
                assert!(
                    axis_err(c.yaw_rad, FRAC_PI_2) > 0.3,
                    "jaws would hit the neighbour: {c:?}"
                );
            }
        }
    }
}

/// The improved plan of the prisms seen from the nadir camera and from one 5 cm to the left
/// (texture seeds `seed` and `seed + 1`).
fn run_stereo(prisms: &[Prism], seed: u64) -> GraspPlan {
    let cam1 = camera_at(0.0, 0.0);
    let cam2 = camera_at(-0.05, 0.0);
    let img1 = synthetic::render(&cam1, prisms, 185.0, 3.0, seed).unwrap();
    let img2 = synthetic::render(&cam2, prisms, 185.0, 3.0, seed + 1).unwrap();
    plan(
        &params(),
        Method::Improved,
        Frame {
            gray: &img1,
            camera: &cam1,
        },
        Some(Frame {
            gray: &img2,
            camera: &cam2,
        }),
    )
    .unwrap()
}

#[test]
fn stereo_height_fixes_border_parallax() {
    // a 4 cm tall block near the left image border
    let blk = box_prism(-0.17, 0.0, 0.0, 0.03, 0.02, 0.04, 35.0);
    let cam1 = camera_at(0.0, 0.0);
    let img1 = synthetic::render(&cam1, std::slice::from_ref(&blk), 185.0, 3.0, 1).unwrap();
    let mono = plan(
        &params(),
        Method::Improved,
        Frame {
            gray: &img1,
            camera: &cam1,
        },
        None,
    )
    .unwrap();
    let st = run_stereo(std::slice::from_ref(&blk), 1);
    let o = &st.objects[0];
    assert_eq!(o.height_source, "stereo");
    let h = o.height_m.unwrap();
    assert!((h - 0.04).abs() < 0.006, "height {h}");
    let em = mono
        .selected
        .as_ref()
        .map(|s| geom::dist([s.x_m, s.y_m], [-0.17, 0.0]))
        .unwrap_or(1.0);
    let es = st
        .selected
        .as_ref()
        .map(|s| geom::dist([s.x_m, s.y_m], [-0.17, 0.0]))
        .unwrap();
    assert!(es < 0.003, "stereo error {es}");
    assert!(es < em, "stereo {es} vs mono {em}");
}

#[test]
fn a_tall_dark_prism_beside_its_shadow_gets_its_height() {
    // 6 cm tall and dark, walls as dark as its top, off the optical axis: its silhouette is the
    // top plus a wide band of wall in both views
    // and its cast shadow beside it on the table, as dark as it
    let blk = box_prism(-0.12, 0.09, 0.5, 0.12, 0.04, 0.06, 40.0);
    let shadow = box_prism(
        -0.12 - 0.025 * 0.5f64.sin(),
        0.09 + 0.025 * 0.5f64.cos(),
        0.5,
        0.12,
        0.03,
        0.0005,
        40.0,
    );
    let st = run_stereo(&[shadow, blk], 3);
    let o = &st.objects[0];
    assert_eq!(o.height_source, "stereo");
    let h = o.height_m.unwrap();
    assert!((h - 0.06).abs() < 0.006, "height {h}");
}

#[test]
fn two_dark_objects_side_by_side_stay_two() {
    // an L of two dark blocks 8 mm apart: each keeps its own outline
    let a = box_prism(0.0, 0.0, 0.0, 0.10, 0.03, 0.02, 50.0);
    let b = box_prism(0.073, 0.05, FRAC_PI_2, 0.07, 0.03, 0.02, 50.0);
    let p = run(&[a, b], Method::Improved);
    assert_eq!(
        p.objects.len(),
        2,
        "{:?}",
        p.objects.iter().map(|o| o.centroid_px).collect::<Vec<_>>()
    );
}

#[test]
fn plans_are_deterministic() {
    let scene = [
        box_prism(0.0, 0.0, 0.4, 0.08, 0.025, 0.02, 35.0),
        disc_prism(-0.1, 0.06, 0.018, 0.02, 45.0),
        spoon(),
    ];
    for m in [Method::Thesis, Method::Improved] {
        let mut a = run(&scene, m);
        let mut b = run(&scene, m);
        a.timings_ms = Default::default();
        b.timings_ms = Default::default();
        assert_eq!(
            serde_json::to_string(&a).unwrap(),
            serde_json::to_string(&b).unwrap()
        );
    }
}

#[test]
fn empty_table_gives_null_selection_with_reason() {
    for m in [Method::Thesis, Method::Improved] {
        let p = run(&[], m);
        assert!(p.objects.is_empty() && p.selected.is_none());
        assert_eq!(p.reason.as_deref(), Some("no object found in the image"));
    }
}

#[test]
fn too_wide_object_is_rejected_by_improved() {
    // 9 cm square: wider than the 69 mm jaws every way
    let p = run(
        &[box_prism(0.0, 0.0, 0.2, 0.09, 0.09, 0.02, 35.0)],
        Method::Improved,
    );
    assert!(p.selected.is_none(), "{:?}", p.selected);
    assert!(
        p.objects[0]
            .reason
            .as_deref()
            .unwrap_or("")
            .contains("TooWide"),
        "{:?}",
        p.objects[0].reason
    );
}
