//! The improved method on frames of the simulator's renderer where the thesis threshold sees an
//! object only by its print and its shadow.

use nalgebra::{Isometry3, Translation3};
use planner::eval::{planner_camera, trial_seed};
use planner::grasp::plan::{self, Frame, Method, Params};
use planner::vision::image::{self, RawFormat};
use robot_sim::render::{self, RenderOptions};
use std::path::PathBuf;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The scenario file with its object at a fixed pose instead of random ones.
fn posed_scenario(name: &str, pose: [f64; 3]) -> PathBuf {
    let text = std::fs::read_to_string(repo().join(format!("scenarios/thesis/{name}.toml")))
        .expect("scenario readable");
    let text = text
        .replace("random_poses = true", "random_poses = false")
        .replace(
            "[[object]]\n",
            &format!(
                "[[object]]\npose = {{ x_m = {}, y_m = {}, yaw_rad = {} }}\n",
                pose[0], pose[1], pose[2]
            ),
        );
    let file = std::env::temp_dir().join(format!(
        "tidyarm-plan-rendered-{}-{name}.toml",
        std::process::id()
    ));
    std::fs::write(&file, text).expect("scenario written");
    file
}

#[test]
fn a_bright_bottle_seen_by_its_label_print_and_its_shadow_is_one_object() {
    let cfg = rt_config::Config::load(repo().join("config/tidyarm.toml")).expect("config");
    let params = Params::from_config(&cfg);
    // trial 7 of `planner eval-grasp` on scenarios/thesis/spray-bottle.toml
    let file = posed_scenario(
        "spray-bottle",
        [
            -0.02829551229327205,
            -0.01685950301999708,
            3.2032957853171076,
        ],
    );
    let mut scene = render::load_scene(&cfg, &file).expect("scene");
    scene.seed = trial_seed(scene.seed, 7);
    let _ = std::fs::remove_file(&file);
    let q = cfg.cell.start_q_rad;
    let baseline = params.grasp.stereo_baseline_m;
    let cam_true = render::camera_pose_from_joints(&cfg, &q);
    let cam_true2 = cam_true * Isometry3::from(Translation3::new(baseline, 0.0, 0.0));
    let opts = RenderOptions {
        frame_seed: 8,
        ..Default::default()
    };
    let gray = |cam| {
        let img = render::render(&cfg, &scene, cam, &opts).0;
        image::gray_from_raw(
            &img.data,
            img.width as i32,
            img.height as i32,
            img.width as usize,
            RawFormat::Gray8,
            "rendered frame",
        )
        .expect("frame")
    };
    let (g1, g2) = (gray(&cam_true), gray(&cam_true2));
    let (cam1, cam2) = (
        planner_camera(&cfg, &q, 0.0).expect("camera"),
        planner_camera(&cfg, &q, baseline).expect("camera 2"),
    );
    // the thesis threshold finds the label's print lines and the cast shadow, not the bottle
    let thesis = plan::plan(
        &params,
        Method::Thesis,
        Frame {
            gray: &g1,
            camera: &cam1,
        },
        None,
    )
    .expect("thesis plan");
    assert!(
        thesis.objects.len() >= 3,
        "{} objects",
        thesis.objects.len()
    );
    let p = plan::plan(
        &params,
        Method::Improved,
        Frame {
            gray: &g1,
            camera: &cam1,
        },
        Some(Frame {
            gray: &g2,
            camera: &cam2,
        }),
    )
    .expect("improved plan");
    let truth = robot_sim::judge::objects_from_scene(&scene)[0].centroid();
    assert_eq!(
        p.objects.len(),
        1,
        "print and shadow are not objects of their own: {:?}",
        p.objects
            .iter()
            .map(|o| (o.area_px, o.centroid_px))
            .collect::<Vec<_>>()
    );
    let s = p.selected.as_ref().expect("a grasp of the bottle");
    assert!(
        (s.x_m - truth[0]).hypot(s.y_m - truth[1]) < 0.06,
        "grasp at ({}, {}), bottle centroid {truth:?}",
        s.x_m,
        s.y_m
    );
}
