//! The solver on synthetic views: the board's corners projected by a known camera through a known
//! hand-eye transform at the planned poses, with pixel noise; no renderer (the harness's
//! `eval-calibration` and its test render the views).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

use super::*;

fn shipped() -> rt_config::Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/tidyarm.toml");
    rt_config::Config::load(path).unwrap()
}

struct Truth {
    k: Intrinsics,
    t_flange_camera: Isometry3<f64>,
    t_base_board: Isometry3<f64>,
}

fn truth(cfg: &rt_config::Config, board: &Board) -> Truth {
    let mut k = cfg.camera.intrinsics();
    k.fx *= 1.025;
    k.fy *= 1.024;
    k.cx += 6.0;
    k.cy -= 5.0;
    k.dist = [-0.16, 0.06, 0.0012, -0.0008, 0.0];
    let he = cfg.camera.t_flange_camera.isometry();
    let t_flange_camera = Isometry3::from_parts(
        Translation3::from(he.translation.vector + Vector3::new(0.004, -0.003, 0.002)),
        he.rotation * UnitQuaternion::from_euler_angles(0.012, -0.015, 0.008),
    );
    let nominal = poses::nominal_board(cfg, board);
    let t_base_board = Isometry3::from_parts(
        Translation3::from(nominal.translation.vector + Vector3::new(0.003, -0.002, 0.004)),
        nominal.rotation * UnitQuaternion::from_euler_angles(0.0, 0.0, 0.01),
    );
    Truth {
        k,
        t_flange_camera,
        t_base_board,
    }
}

fn views(
    t: &Truth,
    board: &Board,
    flanges: &[Isometry3<f64>],
    noise_px: f64,
    seed: u64,
) -> Vec<View> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    flanges
        .iter()
        .map(|f| {
            let t_cam_board = (f * t.t_flange_camera).inverse() * t.t_base_board;
            let corners = board
                .object_points()
                .iter()
                .map(|p| {
                    let c = t.k.project(&(t_cam_board * p)).expect("in front");
                    let mut n = || (rng.random::<f64>() - 0.5) * 2.0 * noise_px * 3f64.sqrt();
                    [c[0] + n(), c[1] + n()]
                })
                .collect();
            View {
                t_base_flange: *f,
                corners,
            }
        })
        .collect()
}

#[test]
fn the_planned_views_recover_a_known_camera_hand_eye_and_board() {
    let cfg = shipped();
    let board = Board::SIM_DEFAULT;
    let poses = plan_poses(&cfg, &board, &PoseOptions::default());
    assert_eq!(poses.len(), 15, "the shipped cell offers 15 feasible views");
    for p in &poses {
        assert!(p.tool_height_m >= 0.105, "{p:?}");
    }
    // diverse: tilts and turns both ways
    assert!(poses.iter().any(|p| p.tilt_deg > 20.0));
    assert!(poses.iter().any(|p| p.roll_deg > 20.0) && poses.iter().any(|p| p.roll_deg < -20.0));
    let t = truth(&cfg, &board);
    let flanges: Vec<_> = poses.iter().map(|p| p.t_base_flange).collect();
    let v = views(&t, &board, &flanges, 0.1, 1);
    let cal = calibrate(&v, &board, &cfg.camera.intrinsics(), &Acceptance::default())
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(cal.rms_px < 0.2, "rms {}", cal.rms_px);
    assert!(
        (cal.intrinsics.fx / t.k.fx - 1.0).abs() < 0.003,
        "{:?}",
        cal.intrinsics
    );
    assert!(
        (cal.intrinsics.cx - t.k.cx).abs() < 1.5,
        "{:?}",
        cal.intrinsics
    );
    assert!(
        (cal.intrinsics.cy - t.k.cy).abs() < 1.5,
        "{:?}",
        cal.intrinsics
    );
    let d = t.t_flange_camera.inverse() * cal.t_flange_camera;
    assert!(d.translation.vector.norm() < 1e-3, "hand-eye off by {d:?}");
    assert!(
        d.rotation.angle().to_degrees() < 0.2,
        "hand-eye off by {d:?}"
    );
    let db = t.t_base_board.inverse() * cal.t_base_board;
    assert!(db.translation.vector.norm() < 1.5e-3, "board off by {db:?}");
    assert_eq!(cal.hand_eye.len(), 3);
    // the table follows the board's plane: 4 mm up at the table origin
    let table = table_from_board(
        &cfg.cell.table.t_base_table.isometry(),
        &cal.t_base_board,
        0.0,
    );
    let dz = table.translation.z - cfg.cell.table.t_base_table.xyz_m[2];
    assert!((dz - 0.004).abs() < 1e-3, "table height moved {dz}");
    // the calibration file loads over the config and carries the answer
    let text = calibration_toml(&cal, &table, "test");
    let loaded = cfg
        .with_calibration_str(&text, "cal.toml")
        .unwrap_or_else(|e| panic!("{e}"));
    assert!((loaded.camera.fx - cal.intrinsics.fx).abs() < 1e-3);
    let he = loaded.camera.t_flange_camera.isometry().inverse() * cal.t_flange_camera;
    assert!(he.translation.vector.norm() < 1e-5 && he.rotation.angle() < 1e-5);
}

#[test]
fn too_few_views_or_one_turn_axis_is_refused() {
    let cfg = shipped();
    let board = Board::SIM_DEFAULT;
    let t = truth(&cfg, &board);
    let poses = plan_poses(&cfg, &board, &PoseOptions::default());
    let flanges: Vec<_> = poses.iter().map(|p| p.t_base_flange).collect();
    let few = views(&t, &board, &flanges[..5], 0.1, 2);
    let e = calibrate(
        &few,
        &board,
        &cfg.camera.intrinsics(),
        &Acceptance::default(),
    );
    assert!(
        matches!(e, Err(Refusal::TooFewViews { views: 5, .. })),
        "{e:?}"
    );

    // twelve views that only translate the flange: its rotation about every axis is unknown
    let f0 = flanges[0];
    let shifted: Vec<_> = (0..12)
        .map(|i| {
            let d = Vector3::new(
                0.01 * (i % 4) as f64,
                0.01 * (i / 4) as f64,
                0.005 * i as f64,
            );
            Isometry3::from_parts(Translation3::from(f0.translation.vector + d), f0.rotation)
        })
        .collect();
    let flat = views(&t, &board, &shifted, 0.1, 3);
    let e = calibrate(
        &flat,
        &board,
        &cfg.camera.intrinsics(),
        &Acceptance::default(),
    );
    assert!(
        matches!(e, Err(Refusal::RotationUnconstrained { .. })),
        "{e:?}"
    );

    // turns about one axis only (the optical axis): still refused
    let spun: Vec<_> = (0..12)
        .map(|i| f0 * UnitQuaternion::from_euler_angles(0.0, 0.0, 0.04 * i as f64))
        .collect();
    let one_axis = views(&t, &board, &spun, 0.1, 4);
    let e = calibrate(
        &one_axis,
        &board,
        &cfg.camera.intrinsics(),
        &Acceptance::default(),
    );
    assert!(
        matches!(e, Err(Refusal::RotationUnconstrained { .. })),
        "{e:?}"
    );
}

#[test]
fn corners_reported_from_another_corner_of_the_board_are_put_back_in_order() {
    let board = Board::SIM_DEFAULT;
    let [nx, ny] = [
        board.inner_corners[0] as usize,
        board.inner_corners[1] as usize,
    ];
    let predicted: Vec<[f64; 2]> = (0..ny)
        .flat_map(|j| (0..nx).map(move |i| [100.0 + 30.0 * i as f64, 80.0 + 31.0 * j as f64]))
        .collect();
    let mut reversed = predicted.clone();
    reversed.reverse();
    let mirrored: Vec<[f64; 2]> = (0..ny)
        .flat_map(|j| (0..nx).map(move |i| (i, j)))
        .map(|(i, j)| predicted[j * nx + (nx - 1 - i)])
        .collect();
    for detected in [predicted.clone(), reversed, mirrored] {
        let shaken: Vec<[f64; 2]> = detected.iter().map(|c| [c[0] + 4.0, c[1] - 3.0]).collect();
        let out = orient_corners(shaken, &predicted, board.inner_corners, 20.0).unwrap();
        assert!((out[0][0] - 104.0).abs() < 1e-9 && (out[0][1] - 77.0).abs() < 1e-9);
        assert!((out[nx * ny - 1][0] - (104.0 + 30.0 * 8.0)).abs() < 1e-9);
    }
    // a board far from where it was predicted is not taken
    let far: Vec<[f64; 2]> = predicted.iter().map(|c| [c[0] + 90.0, c[1]]).collect();
    assert!(orient_corners(far, &predicted, board.inner_corners, 20.0).is_none());
    assert!(orient_corners(vec![[0.0; 2]; 3], &predicted, board.inner_corners, 20.0).is_none());
}

#[test]
fn a_board_that_cannot_be_oriented_is_refused() {
    let mut b = Board::SIM_DEFAULT;
    assert!(b.check().is_ok());
    b.inner_corners = [7, 7];
    assert!(b.check().unwrap_err().contains("ambiguous"));
    b.inner_corners = [9, 2];
    assert!(b.check().is_err());
}
