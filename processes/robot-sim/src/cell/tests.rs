use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use shared_types::pg70::Command;

use super::*;
use crate::person::Placing;
use crate::scene::LoadOptions;

const SCENE: &str = r#"
[scene]
seed = 3

[[object]]
name = "black block"
shape = { kind = "box", size_m = [0.10, 0.02] }
height_m = 0.02
mass_kg = 0.05
friction = 0.4
pose = { x_m = 0.0, y_m = 0.0, yaw_rad = 0.0 }

[[object]]
name = "wooden spoon"
shape = { kind = "polygon", points_m = [[-0.09, -0.006], [0.03, -0.006], [0.03, -0.0225], [0.09, -0.0225], [0.09, 0.0225], [0.03, 0.0225], [0.03, 0.006], [-0.09, 0.006]] }
height_m = 0.012
mass_kg = 0.08
com_offset_m = [0.06, 0.0]
friction = 0.4
pose = { x_m = 0.0, y_m = 0.15, yaw_rad = 0.0 }

[[object]]
name = "box"
shape = { kind = "box", size_m = [0.04, 0.04] }
height_m = 0.03
mass_kg = 0.1
pose = { x_m = -0.15, y_m = 0.0, yaw_rad = 0.0 }
"#;

fn cell(placing: Placing) -> Cell {
    let cfg = rt_config::Config::default();
    let scene =
        Scene::from_toml_str(SCENE, Path::new("cell-test.toml"), &LoadOptions::default()).unwrap();
    let mut p = CellParams::from_config(&cfg);
    p.t_base_table = Isometry3::identity();
    p.t_base_tray = Isometry3::translation(0.20, -0.10, 0.005);
    p.tray_size_m = [0.3, 0.2];
    let mut person = PersonParams::from_config(&cfg);
    person.placing = placing;
    person.t_base_handover = Isometry3::translation(0.0, -0.3, 0.3);
    let mut c = Cell::new(p, scene, Pg70Params::from_config(&cfg), person);
    // Reference the gripper (opens fully).
    c.gripper
        .handle(&Command::Reference.to_frame(c.gripper.params.module_id));
    let up = tool(0.3, 0.3, 0.3, 0.0);
    run(&mut c, &up, 2.0);
    c
}

/// A vertical tool (z down) with its jaws closing along `yaw` in the table plane.
fn tool(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    let ty = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    let tz = Vector3::new(0.0, 0.0, -1.0);
    let tx = ty.cross(&tz);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[tx, ty, tz]));
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

fn run(c: &mut Cell, pose: &Isometry3<f64>, seconds: f64) {
    let dt = 0.002;
    for _ in 0..(seconds / dt).round() as usize {
        let t = c.robot_time_s + dt;
        c.step(t, pose, dt);
    }
}

fn send(c: &mut Cell, cmd: Command) {
    let id = c.gripper.params.module_id;
    c.gripper.handle(&cmd.to_frame(id));
}

fn open_to(c: &mut Cell, m: f64) {
    send(
        c,
        Command::MovePos {
            position_mm: (m * 1e3) as f32,
            velocity_mm_s: None,
            acceleration_mm_s2: None,
            current_a: None,
        },
    );
}

fn grip(c: &mut Cell) {
    send(
        c,
        Command::MoveGrip {
            current_a: (14.0 / c.gripper.params.newton_per_amp) as f32,
            velocity_mm_s: None,
        },
    );
}

fn grasp_outcomes(c: &Cell) -> Vec<(String, Outcome)> {
    c.events
        .iter()
        .filter_map(|e| match &e.event {
            CellEvent::Grasp {
                object, outcome, ..
            } => Some((object.clone(), *outcome)),
            _ => None,
        })
        .collect()
}

#[test]
fn a_block_is_grasped_carried_and_released_where_the_gripper_is() {
    let mut c = cell(Placing::AllAtOnce);
    let across = std::f64::consts::FRAC_PI_2;
    open_to(&mut c, 0.04);
    run(&mut c, &tool(0.01, 0.0, 0.1, across), 1.0);
    let down = tool(0.01, 0.0, 0.004, across);
    run(&mut c, &down, 0.2);
    grip(&mut c);
    run(&mut c, &down, 1.0);
    assert_eq!(
        grasp_outcomes(&c),
        vec![("black block".to_string(), Outcome::Success)]
    );
    assert_eq!(c.places[0], Place::Held);
    assert!((c.gripper.opening_m - 0.02).abs() < 1e-6);
    // Lift and carry: the block travels with the tool.
    let up = tool(0.05, -0.2, 0.15, across);
    run(&mut c, &up, 0.2);
    let t = c.scene.objects[0].pose3.unwrap();
    assert!((t.translation.z - 0.146).abs() < 1e-6, "{t:?}");
    assert!((t.translation.x - 0.04).abs() < 1e-6 && (t.translation.y + 0.2).abs() < 1e-6);
    // Its weight hangs on the tool.
    let mut f = Vector3::zeros();
    c.wrenches(&up, &Vector3::zeros(), &mut |w| f += w.force_n);
    assert!((f.z + 0.05 * 9.81).abs() < 1e-9, "{f:?}");
    // Open: it lands flat under the gripper.
    open_to(&mut c, 0.04);
    run(&mut c, &up, 1.0);
    assert_eq!(c.places[0], Place::Table);
    let o = &c.scene.objects[0];
    assert!(o.pose3.is_none());
    assert!(
        (o.pose.x_m - 0.04).abs() < 1e-6 && (o.pose.y_m + 0.2).abs() < 1e-6,
        "{:?}",
        o.pose
    );
    assert!(c.events.iter().any(|e| matches!(
        e.event,
        CellEvent::Release {
            place: Place::Table,
            ..
        }
    )));
}

#[test]
fn the_spoon_gripped_on_its_handle_pivots_and_lands_displaced() {
    let mut c = cell(Placing::AllAtOnce);
    let across = std::f64::consts::FRAC_PI_2;
    open_to(&mut c, 0.03);
    let down = tool(-0.06, 0.15, 0.003, across);
    run(&mut c, &down, 1.0);
    grip(&mut c);
    run(&mut c, &down, 1.0);
    assert_eq!(
        grasp_outcomes(&c),
        vec![("wooden spoon".to_string(), Outcome::Pivot)]
    );
    // It hangs: its long axis is now steep.
    let t = c.scene.objects[1].pose3.unwrap();
    let x = t.rotation * Vector3::x();
    assert!(x.z.abs() > 0.7, "{x:?}");
    // Released over the table it lands with its centre of mass under the jaws.
    let up = tool(-0.06, 0.15, 0.2, across);
    run(&mut c, &up, 0.2);
    open_to(&mut c, 0.05);
    run(&mut c, &up, 1.0);
    let com = c.scene.objects[1].com_table();
    assert!(
        (com[0] + 0.06).abs() < 0.01 && (com[1] - 0.15).abs() < 0.01,
        "{com:?}"
    );
    // ... so the spoon itself moved by about the pivot arm.
    assert!(
        (c.scene.objects[1].pose.x_m - 0.0).abs() > 0.03,
        "{:?}",
        c.scene.objects[1].pose
    );
}

#[test]
fn landing_on_another_object_is_an_event_and_moves_it() {
    let mut c = cell(Placing::AllAtOnce);
    let across = std::f64::consts::FRAC_PI_2;
    open_to(&mut c, 0.04);
    let down = tool(0.0, 0.0, 0.004, across);
    run(&mut c, &down, 1.0);
    grip(&mut c);
    run(&mut c, &down, 1.0);
    assert_eq!(c.places[0], Place::Held);
    // Over the box at (-0.15, 0) and open.
    let over = tool(-0.15, 0.01, 0.06, across);
    run(&mut c, &over, 0.2);
    let before = c.scene.objects[2].pose;
    open_to(&mut c, 0.05);
    run(&mut c, &over, 1.0);
    let landed: Vec<_> = c
        .events
        .iter()
        .filter_map(|e| match &e.event {
            CellEvent::LandedOn {
                object,
                on,
                moved_m,
            } => Some((object.clone(), on.clone(), *moved_m)),
            _ => None,
        })
        .collect();
    assert_eq!(landed.len(), 1, "{:?}", c.events);
    assert_eq!(landed[0].0, "black block");
    assert_eq!(landed[0].1, "box");
    assert!(landed[0].2 > 0.0);
    let after = c.scene.objects[2].pose;
    assert!(((after.x_m - before.x_m).powi(2) + (after.y_m - before.y_m).powi(2)).sqrt() > 0.005);
    assert!(!overlap(&c.footprint(0), &c.footprint(2)));
}

#[test]
fn fingers_moving_low_push_an_object() {
    let mut c = cell(Placing::AllAtOnce);
    open_to(&mut c, 0.01);
    run(&mut c, &tool(-0.25, 0.0, 0.1, 0.0), 1.0);
    // Down beside the box, then sweep through it at 1 cm above the table.
    let x0 = -0.25;
    let before = c.scene.objects[2].pose;
    for k in 0..60 {
        let p = tool(x0 + 0.002 * k as f64, 0.0, 0.01, 0.0);
        run(&mut c, &p, 0.01);
    }
    let after = c.scene.objects[2].pose;
    assert!(after.x_m > before.x_m + 0.005, "{before:?} {after:?}");
    assert!(
        c.events
            .iter()
            .any(|e| matches!(&e.event, CellEvent::Pushed { object, .. } if object == "box"))
    );
}

#[test]
fn a_finger_on_an_object_top_pushes_the_arm_up() {
    let c = cell(Placing::AllAtOnce);
    // Finger over the box top (h = 30 mm), 2 mm into it.
    let p = tool(-0.15, 0.0, 0.028, 0.0);
    let mut total = Vector3::zeros();
    c.wrenches(&p, &Vector3::zeros(), &mut |w| total += w.force_n);
    let k = c.params.stiffness_n_per_m;
    // Both fingers (opening 69 mm) stand outside the 40 mm box: no contact.
    assert_eq!(total, Vector3::zeros());
    let mut c = c;
    open_to(&mut c, 0.02);
    run(&mut c, &tool(-0.15, 0.0, 0.1, 0.0), 1.0);
    let mut total = Vector3::zeros();
    c.wrenches(&p, &Vector3::zeros(), &mut |w| total += w.force_n);
    assert!((total.z - 2.0 * k * 0.002).abs() < 1e-6, "{total:?}");
    assert!(total.z > 15.0);
}

#[test]
fn the_person_pulls_at_the_handover_and_takes_the_object() {
    let mut c = cell(Placing::AllAtOnce);
    let across = std::f64::consts::FRAC_PI_2;
    open_to(&mut c, 0.04);
    let down = tool(0.0, 0.0, 0.004, across);
    run(&mut c, &down, 1.0);
    grip(&mut c);
    run(&mut c, &down, 1.0);
    assert_eq!(c.places[0], Place::Held);
    let hand = tool(0.0, -0.3, 0.3, across);
    run(&mut c, &hand, 0.5);
    assert!(!c.person_pulls());
    run(&mut c, &hand, 1.0);
    assert!(c.person_pulls());
    let mut f = Vector3::zeros();
    c.wrenches(&hand, &Vector3::zeros(), &mut |w| f += w.force_n);
    // More than 15 N along the tool axis (down, out of the gripper).
    assert!(f.z < -15.0, "{f:?}");
    open_to(&mut c, 0.05);
    run(&mut c, &hand, 0.5);
    assert_eq!(c.places[0], Place::Gone);
    assert!(c.events.iter().any(
        |e| matches!(&e.event, CellEvent::TakenByPerson { object } if object == "black block")
    ));
    assert_eq!(c.visible_scene().objects.len(), 2);
}

#[test]
fn the_person_places_one_after_another_and_clears_the_tray() {
    let mut c = cell(Placing::OneByOne);
    assert_eq!(c.places, vec![Place::Table, Place::Pending, Place::Pending]);
    let across = std::f64::consts::FRAC_PI_2;
    open_to(&mut c, 0.04);
    let down = tool(0.0, 0.0, 0.004, across);
    run(&mut c, &down, 1.0);
    grip(&mut c);
    run(&mut c, &down, 1.0);
    // Over the tray, release.
    let tray = tool(0.35, 0.0, 0.1, across);
    run(&mut c, &tray, 0.2);
    open_to(&mut c, 0.05);
    run(&mut c, &tray, 0.5);
    assert_eq!(c.places[0], Place::Tray);
    // The table is empty: after the reaction time the person puts the next one.
    run(&mut c, &tray, 1.5);
    assert_eq!(c.places[1], Place::Table);
    assert!(
        c.events
            .iter()
            .any(|e| matches!(&e.event, CellEvent::Placed { object } if object == "wooden spoon"))
    );
    assert!(c.tray_cleared_by_hand());
    assert_eq!(c.places[0], Place::Gone);
}

#[test]
fn a_finger_pressing_deep_into_a_top_from_above_does_not_push_it() {
    let mut c = cell(Placing::AllAtOnce);
    open_to(&mut c, 0.02);
    run(&mut c, &tool(-0.15, 0.0, 0.1, 0.0), 1.0);
    let before = c.scene.objects[2].pose;
    // Come down onto the box top (h = 30 mm) and press 8 mm "into" it (a stiff guard overshoot).
    for k in 0..=40 {
        let z = 0.034 - 0.0003 * k as f64;
        run(&mut c, &tool(-0.15, 0.0, z, 0.0), 0.004);
    }
    assert_eq!(c.scene.objects[2].pose, before);
    let mut f = Vector3::zeros();
    c.wrenches(&tool(-0.15, 0.0, 0.022, 0.0), &Vector3::zeros(), &mut |w| {
        f += w.force_n
    });
    assert!(
        (f.z - 2.0 * c.params.stiffness_n_per_m * 0.008).abs() < 1e-6,
        "{f:?}"
    );
}

#[test]
fn the_judge_uses_the_commanded_grip_force() {
    let mut c = cell(Placing::AllAtOnce);
    let across = std::f64::consts::FRAC_PI_2;
    open_to(&mut c, 0.04);
    let down = tool(0.0, 0.0, 0.004, across);
    run(&mut c, &down, 1.0);
    // 0.5 N per jaw < mg / 2μ = 0.61 N: it slides out.
    let amps = (0.5 / c.gripper.params.newton_per_amp) as f32;
    send(
        &mut c,
        Command::MoveGrip {
            current_a: amps,
            velocity_mm_s: None,
        },
    );
    run(&mut c, &down, 1.0);
    assert_eq!(
        grasp_outcomes(&c),
        vec![("black block".to_string(), Outcome::SlipLift)]
    );
    assert_eq!(c.places[0], Place::Table);
    // Lifted, the jaws close on nothing.
    run(&mut c, &tool(0.0, 0.0, 0.1, across), 1.0);
    assert!(c.gripper.opening_m < 1e-6);
}

#[test]
fn the_fingertips_stand_on_the_tray_floor() {
    let c = cell(Placing::AllAtOnce);
    // Tray floor at z = 5 mm (table frame) over [0.2, 0.5] × [-0.1, 0.1].
    let mut f = Vector3::zeros();
    c.wrenches(&tool(0.3, 0.0, 0.003, 0.0), &Vector3::zeros(), &mut |w| {
        f += w.force_n
    });
    assert!(
        (f.z - c.params.stiffness_n_per_m * 0.002).abs() < 1e-6,
        "{f:?}"
    );
    let mut f = Vector3::zeros();
    c.wrenches(&tool(0.3, 0.0, 0.006, 0.0), &Vector3::zeros(), &mut |w| {
        f += w.force_n
    });
    assert_eq!(f, Vector3::zeros());
}

#[test]
fn fingers_rising_from_beside_an_object_do_not_land_on_its_top() {
    // Jaws just opened around the block, the fingers overlapping its footprint below its top
    // (as after a release whose object landed turned): rising out, they never stand on the top.
    let mut c = cell(Placing::AllAtOnce);
    let across = std::f64::consts::FRAC_PI_2;
    c.gripper.opening_m = 0.012;
    let force_at = |c: &mut Cell, z: f64, v_up: f64| {
        let pose = tool(0.01, 0.0, z, across);
        c.t_base_tool = pose;
        c.update_on_top();
        let mut f = Vector3::zeros();
        c.wrenches(&pose, &Vector3::new(0.0, 0.0, v_up), &mut |w| {
            f += w.force_n
        });
        f.z
    };
    let mut peak: f64 = 0.0;
    for k in 0..=30 {
        peak = peak.max(force_at(&mut c, 0.004 + 0.001 * k as f64, 0.1));
    }
    assert!(peak < 1e-9, "a rising finger met the top with {peak} N");
    // Coming down onto the top from above is a top contact.
    assert_eq!(force_at(&mut c, 0.03, -0.1), 0.0);
    assert!(force_at(&mut c, 0.019, 0.0) > 1.0);
}

#[test]
fn fingers_moving_sideways_into_an_object_near_its_top_push_it_rather_than_stand_on_it() {
    // A retreat's first millimetres after a release can drift sideways into a neighbour on the
    // tray: a finger entering its footprint 3 mm below its top meets its side, not its top (the
    // old 5 mm grace for a finger coming down read it as a 4 mm deep top contact, 200 N).
    let mut c = cell(Placing::AllAtOnce);
    let across = std::f64::consts::FRAC_PI_2;
    c.gripper.opening_m = 0.012;
    // The block: x in ±50 mm, y in ±10 mm, top at 20 mm; the fingers at y = ±6 mm and beyond.
    let tip_z = 0.017;
    let mut peak: f64 = 0.0;
    let mut entered = false;
    for k in 0..=80 {
        let pose = tool(0.12 - 0.001 * k as f64, 0.0, tip_z, across);
        // As in a cycle: the contacts at the new pose first, then the cell's step.
        let mut f = Vector3::zeros();
        c.wrenches(&pose, &Vector3::zeros(), &mut |w| f += w.force_n);
        c.t_base_tool = pose;
        c.update_on_top();
        entered |= c.beside[0];
        c.wrenches(&pose, &Vector3::zeros(), &mut |w| f += w.force_n);
        peak = peak.max(f.z);
    }
    assert!(entered, "the fingers never reached the block");
    assert!(
        peak < 1e-9,
        "a finger moving sideways stood on the top with {peak} N"
    );
    assert!(!c.on_top[0]);
}
