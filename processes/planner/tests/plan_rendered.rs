//! The improved method on frames of the simulator's renderer where the thesis threshold sees an
//! object only by its print, its wall or its shadow: trials of `tidyarm-sim eval-grasp` rebuilt
//! from the `object_pose` of their report.

use nalgebra::{Isometry3, Translation3};
use opencv::core::Mat;
use planner::grasp::plan::{self, Frame, GraspPlan, Method, Params};
use planner::vision::camera::{Camera, planner_camera};
use planner::vision::image::{self, RawFormat};
use robot_sim::judge::{self, Grasp, JudgeParams, robust};
use robot_sim::render::{self, RenderOptions};
use robot_sim::scene::{Scene, trial_seed};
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

/// A trial of `tidyarm-sim eval-grasp` rebuilt: the scenario with the trial's object pose and seed,
/// its two rendered frames and the planner's cameras.
struct Trial {
    cfg: rt_config::Config,
    params: Params,
    scene: Scene,
    frames: [Mat; 2],
    cameras: [Camera; 2],
}

fn trial(name: &str, trial: u32, pose: [f64; 3]) -> Trial {
    let cfg = rt_config::Config::load(repo().join("config/tidyarm.toml")).expect("config");
    let params = Params::from_config(&cfg);
    let file = posed_scenario(name, pose);
    let mut scene = render::load_scene(&cfg, &file).expect("scene");
    scene.seed = trial_seed(scene.seed, trial);
    let _ = std::fs::remove_file(&file);
    let q = cfg.cell.start_q_rad;
    let baseline = params.grasp.stereo_baseline_m;
    let cam_true = render::camera_pose_from_joints(&cfg, &q);
    let cam_true2 = cam_true * Isometry3::from(Translation3::new(baseline, 0.0, 0.0));
    let opts = RenderOptions {
        frame_seed: u64::from(trial) + 1,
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
    let frames = [gray(&cam_true), gray(&cam_true2)];
    let cameras = [
        planner_camera(&cfg, &q, 0.0).expect("camera"),
        planner_camera(&cfg, &q, baseline).expect("camera 2"),
    ];
    Trial {
        cfg,
        params,
        scene,
        frames,
        cameras,
    }
}

fn plan_of(t: &Trial, method: Method) -> GraspPlan {
    let f = |k: usize| Frame {
        gray: &t.frames[k],
        camera: &t.cameras[k],
    };
    let second = (method == Method::Improved).then(|| f(1));
    plan::plan(&t.params, method, f(0), second).expect("plan")
}

#[test]
fn a_bright_bottle_seen_by_its_label_print_and_its_shadow_is_one_object() {
    let t = trial(
        "spray-bottle",
        7,
        [
            -0.02829551229327205,
            -0.01685950301999708,
            3.2032957853171076,
        ],
    );
    // the thesis threshold finds the label's print lines and the cast shadow, not the bottle
    let thesis = plan_of(&t, Method::Thesis);
    assert!(
        thesis.objects.len() >= 3,
        "{} objects",
        thesis.objects.len()
    );
    let p = plan_of(&t, Method::Improved);
    let truth = judge::objects_from_scene(&t.scene)[0].centroid();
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

#[test]
fn a_dull_box_whose_top_lacks_only_the_table_grain_is_grasped_across_its_top() {
    // the threshold and the region step see the box's dark wall alone, 6 mm of a 60 mm box
    let mut t = trial(
        "red-sorting-box",
        8,
        [0.0851636733595007, -0.06357715476641804, 4.10545428689863],
    );
    // this is about the region and the grasp it leads to: the calibrated prediction for this
    // grasp is below the default threshold (the model is not sharp enough yet), so it is off
    t.params.grasp.min_p_success = 0.0;
    let p = plan_of(&t, Method::Improved);
    let s = p.selected.as_ref().expect("a grasp of the box");
    let objs = judge::objects_from_scene(&t.scene);
    let grasp = Grasp {
        x_m: s.x_m,
        y_m: s.y_m,
        yaw_rad: s.yaw_rad,
        opening_m: s.opening_m,
    };
    let jp = JudgeParams::from_config(&t.cfg);
    let r = robust::robust(&jp, &objs, 0, &grasp, 50, 1);
    assert!(
        r.p_success >= 0.5,
        "p_success {} of {grasp:?} on the box at {:?}: {:?}",
        r.p_success,
        objs[0].centroid(),
        r.failures
    );
}
