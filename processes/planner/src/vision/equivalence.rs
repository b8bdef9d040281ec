//! The optimised modelling and Hough stages give exactly what the straightforward OpenCV versions
//! give (same contours, areas, boxes, centroids, border flags and contour-pixel images, hence the
//! same Hough segments from the port as from OpenCV), on synthetic scenes and on frames
//! rendered by the simulator; and whole grasp plans of both methods are the same with the
//! optimised stages as with the reference ones.

use super::camera::Camera;
use super::model::{self, ModelTimings, ObjectModel};
use super::synthetic::{self, Prism, box_prism, disc_prism};
use crate::grasp::plan::{self, Frame, Method, Params};
use crate::grasp::segments;
use opencv::core::{self, Mat, Point, Scalar};
use opencv::prelude::*;
use rt_config::GraspConfig;

/// The contour-pixel image the way it was first written (one OpenCV call per pixel).
fn contour_pixel_image_reference(obj: &ObjectModel) -> (Mat, Point) {
    let off = Point::new(obj.bbox.x - 2, obj.bbox.y - 2);
    let mut img = Mat::new_rows_cols_with_default(
        obj.bbox.height + 4,
        obj.bbox.width + 4,
        core::CV_8UC1,
        Scalar::all(0.0),
    )
    .unwrap();
    for p in &obj.contour {
        *img.at_2d_mut::<u8>(p.y - off.y, p.x - off.x).unwrap() = 255;
    }
    (img, off)
}

fn assert_same_models(a: &[ObjectModel], b: &[ObjectModel], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: object count");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert_eq!(x.contour, y.contour, "{what}: object {i} contour");
        assert_eq!(x.area_px.to_bits(), y.area_px.to_bits(), "{what}: {i} area");
        assert_eq!(x.bbox, y.bbox, "{what}: {i} bbox");
        assert_eq!(x.min_rect, y.min_rect, "{what}: {i} min-area rect");
        assert_eq!(x.box_corners_px, y.box_corners_px, "{what}: {i} corners");
        assert_eq!(
            x.centroid_px.map(f64::to_bits),
            y.centroid_px.map(f64::to_bits),
            "{what}: {i} centroid"
        );
        assert_eq!(x.touches_border, y.touches_border, "{what}: {i} border");
    }
}

/// Compares the fast and the reference pipeline stages on one frame; returns the object count.
fn check_frame(gray: &Mat, cfg: &GraspConfig, what: &str) -> usize {
    let mut t = ModelTimings::default();
    let reference = model::model_objects_opencv(gray, cfg, &mut t).unwrap();
    // twice: the reused buffers must not carry anything over
    for _ in 0..2 {
        let fast = model::model_objects(gray, cfg, &mut t).unwrap();
        assert_same_models(&fast, &reference, what);
    }
    let mut n_segs = 0;
    for (i, m) in reference.iter().enumerate() {
        let (img, off) = model::contour_pixel_image(m).unwrap();
        let (ref_img, ref_off) = contour_pixel_image_reference(m);
        assert_eq!(off, ref_off);
        assert_eq!(
            img.data_bytes().unwrap(),
            ref_img.data_bytes().unwrap(),
            "{what}: object {i} contour pixels"
        );
        // the Hough port on the contour pixels: OpenCV's segments on that image
        let segs = segments::object_segments(m, cfg).unwrap();
        let want = segments::object_segments_opencv(m, cfg).unwrap();
        assert_eq!(segs, want, "{what}: object {i} segments");
        assert_eq!(segs, segments::object_segments(m, cfg).unwrap());
        n_segs += segs.len();
    }
    assert!(
        reference.is_empty() || n_segs > 0,
        "{what}: no segments to compare"
    );
    reference.len()
}

/// The plan's JSON without its timings.
fn plan_json(params: &Params, method: Method, f1: Frame<'_>, f2: Option<Frame<'_>>) -> String {
    let mut p = plan::plan(params, method, f1, f2).unwrap();
    p.timings_ms = Default::default();
    serde_json::to_string(&p).unwrap()
}

/// Whole plans, both methods (the improved one also with a second frame), with the optimised
/// stages and with the reference stages.
fn check_plans(params: &Params, f1: Frame<'_>, f2: Option<Frame<'_>>, what: &str) {
    let mut runs = vec![(Method::Thesis, None), (Method::Improved, None)];
    if f2.is_some() {
        runs.push((Method::Improved, f2));
    }
    for (method, second) in runs {
        let fast = plan_json(params, method, f1, second);
        model::use_reference_paths(true);
        let reference = plan_json(params, method, f1, second);
        model::use_reference_paths(false);
        assert_eq!(
            fast,
            reference,
            "{what}: {} plan (two frames: {})",
            method.name(),
            second.is_some()
        );
    }
}

fn nadir() -> Camera {
    let (json, t) = synthetic::nadir_camera(0.0, 0.0, 0.40, [-0.05, 0.01, 0.0, 0.0, 0.0]);
    Camera::new(&json, t, 640, 480, "test").unwrap()
}

#[test]
fn synthetic_scenes_model_and_plan_identically() {
    let cam = nadir();
    let cfg = GraspConfig::default();
    let scenes: Vec<Vec<Prism>> = vec![
        vec![],
        vec![box_prism(0.01, -0.02, 0.3, 0.10, 0.02, 0.02, 35.0)],
        vec![
            box_prism(0.0, 0.0, 0.4, 0.08, 0.025, 0.02, 35.0),
            disc_prism(-0.1, 0.06, 0.018, 0.02, 45.0),
            box_prism(0.09, 0.05, -1.1, 0.06, 0.015, 0.01, 220.0),
            disc_prism(0.1, -0.08, 0.03, 0.03, 200.0),
            // crossing the image borders
            box_prism(0.23, 0.0, 0.0, 0.08, 0.03, 0.02, 60.0),
            box_prism(0.0, 0.175, 1.5, 0.05, 0.03, 0.02, 30.0),
        ],
    ];
    for (k, sc) in scenes.iter().enumerate() {
        for seed in [1, 7] {
            let img = synthetic::render(&cam, sc, 185.0, 3.0, seed).unwrap();
            let what = format!("scene {k} seed {seed}");
            let n = check_frame(&img, &cfg, &what);
            let params = Params {
                grasp: cfg.clone(),
                jaws: crate::grasp::quality::Jaws::default(),
            };
            let f = Frame {
                gray: &img,
                camera: &cam,
            };
            check_plans(&params, f, None, &what);
            // a smaller frame in between: the reused buffers follow the size
            let mut small = Mat::default();
            opencv::imgproc::resize(
                &img,
                &mut small,
                core::Size::new(320, 240),
                0.0,
                0.0,
                opencv::imgproc::INTER_AREA,
            )
            .unwrap();
            check_frame(&small, &cfg, &format!("{what} at 320×240"));
            assert!(n >= sc.len().min(1), "scene {k}: {n} objects");
        }
    }
}

#[test]
fn rendered_frames_model_and_plan_identically() {
    use robot_sim::render::{self, RenderOptions};
    use robot_sim::scene::placement;
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cfg = rt_config::Config::load(root.join("config/tidyarm.toml")).unwrap();
    let q = cfg.cell.start_q_rad;
    let cam_true = render::camera_pose_from_joints(&cfg, &q);
    let setup = render::RenderSetup::from_config(&cfg);
    let view = render::view_region(&setup, &cam_true);
    let params = Params::from_config(&cfg);
    let baseline = params.grasp.stereo_baseline_m;
    let cam_true2 =
        cam_true * nalgebra::Isometry3::from(nalgebra::Translation3::new(baseline, 0.0, 0.0));
    let cam1 = crate::vision::camera::planner_camera(&cfg, &q, 0.0).unwrap();
    let cam2 = crate::vision::camera::planner_camera(&cfg, &q, baseline).unwrap();
    let mut total = 0;
    for (file, n_obj, frames) in [
        ("scenarios/thesis/black-block.toml", 1, 1u64),
        ("scenarios/thesis/prototype-run.toml", 6, 2),
    ] {
        let mut base = render::load_scene(&cfg, &root.join(file)).unwrap();
        base.objects.truncate(n_obj);
        for i in 0..frames {
            let mut s = base.clone();
            s.seed = base.seed.wrapping_add(1000 + i);
            for o in s.objects.iter_mut() {
                o.pose_given = false;
            }
            placement::place_random(&mut s, Some(&view)).unwrap();
            let opts = RenderOptions {
                frame_seed: i + 1,
                ..Default::default()
            };
            let gray_of = |img: &render::GrayImage| {
                super::image::gray_from_raw(
                    &img.data,
                    img.width as i32,
                    img.height as i32,
                    img.width as usize,
                    super::image::RawFormat::Gray8,
                    "frame",
                )
                .unwrap()
            };
            let gray = gray_of(&render::render(&cfg, &s, &cam_true, &opts).0);
            let gray2 = gray_of(&render::render(&cfg, &s, &cam_true2, &opts).0);
            let what = format!("{file} frame {i}");
            total += check_frame(&gray, &cfg.grasp, &what);
            let f1 = Frame {
                gray: &gray,
                camera: &cam1,
            };
            let f2 = Frame {
                gray: &gray2,
                camera: &cam2,
            };
            check_plans(&params, f1, Some(f2), &what);
        }
    }
    assert!(
        total >= 4,
        "only {total} objects modelled in the rendered frames"
    );
}
