//! Renderer tests: geometry (silhouettes match projected outlines within 1 px with every effect
//! off) and photometry (each effect alone moves its metric).

use std::path::Path;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::*;
use crate::scene::{Effects, LoadOptions, Scene};

/// A camera 0.45 m above the table origin looking straight down, slightly tilted (OpenCV axes:
/// z forward = table −z, x right = table +x, y down = table −y).
fn camera_above(tilt_rad: f64) -> Isometry3<f64> {
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), tilt_rad);
    Isometry3::from_parts(Translation3::new(0.01, -0.005, 0.45), tilt * down)
}

fn setup(dist: [f64; 5], ss: u32) -> RenderSetup {
    RenderSetup {
        camera: CameraModel {
            width: 320,
            height: 240,
            fx: 300.0,
            fy: 300.0,
            cx: 158.3,
            cy: 121.7,
            dist,
        },
        sensor: SensorModel {
            supersample: ss,
            ..SensorModel::default()
        },
        t_base_table: Isometry3::identity(),
        tray: None,
    }
}

fn scene(text: &str) -> Scene {
    Scene::from_toml_str(text, Path::new("test.toml"), &LoadOptions::default()).unwrap()
}

const THREE: &str = r#"
[scene]
seed = 3
table_texture = "wood"
[[object]]
name = "block"
shape = { kind = "box", size_m = [0.10, 0.03] }
height_m = 0.04
mass_kg = 0.1
albedo = 0.1
pose = { x_m = 0.09, y_m = 0.05, yaw_rad = 0.4 }
[[object]]
name = "ell"
shape = { kind = "polygon", points_m = [[0.0, 0.0], [0.06, 0.0], [0.06, 0.02], [0.02, 0.02], [0.02, 0.05], [0.0, 0.05]] }
height_m = 0.025
mass_kg = 0.1
albedo = 0.15
pose = { x_m = -0.12, y_m = -0.08, yaw_rad = -0.7 }
[[object]]
name = "disc"
shape = { kind = "circle", radius_m = 0.025 }
height_m = 0.06
mass_kg = 0.1
albedo = 0.12
pose = { x_m = -0.10, y_m = 0.07 }
"#;

fn inside_poly(p: [f64; 2], r: &[[f64; 2]]) -> bool {
    crate::scene::geom::point_in_ring(p, r)
}

fn dist_to_poly(p: [f64; 2], r: &[[f64; 2]]) -> f64 {
    let n = r.len();
    (0..n)
        .map(|i| crate::scene::geom::point_segment_distance(p, r[i], r[(i + 1) % n]))
        .fold(f64::INFINITY, f64::min)
}

/// The projected silhouette of a prism: union of top, bottom and wall quads.
fn silhouette_polys(t: &TruthObject) -> Vec<Vec<[f64; 2]>> {
    let mut polys = vec![t.top_outline_px.clone(), t.bottom_outline_px.clone()];
    let n = t.top_outline_px.len();
    for i in 0..n {
        let j = (i + 1) % n;
        polys.push(vec![
            t.bottom_outline_px[i],
            t.bottom_outline_px[j],
            t.top_outline_px[j],
            t.top_outline_px[i],
        ]);
    }
    polys
}

fn check_silhouettes(r: &Rendered, threshold: u8) {
    let w = r.image.width as usize;
    let h = r.image.height as usize;
    let polys: Vec<Vec<Vec<[f64; 2]>>> = r.truth.objects.iter().map(silhouette_polys).collect();
    let mut bad = 0;
    let mut inside_n = 0;
    for v in 0..h {
        for u in 0..w {
            let p = [u as f64, v as f64];
            let dark = r.image.data[v * w + u] < threshold;
            let inside = polys.iter().flatten().any(|q| inside_poly(p, q));
            inside_n += inside as usize;
            if dark != inside {
                let d = polys
                    .iter()
                    .flatten()
                    .map(|q| dist_to_poly(p, q))
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    d <= 1.0,
                    "pixel ({u},{v}) dark={dark} inside={inside} is {d:.2} px from the outline"
                );
                bad += 1;
            }
        }
    }
    assert!(inside_n > 2000, "objects visible: {inside_n} px");
    assert!(
        bad < inside_n / 10,
        "{bad} boundary mismatches of {inside_n}"
    );
}

#[test]
fn every_effect_off_silhouettes_match_projected_outlines() {
    let sc = scene(THREE);
    let s = setup([0.0; 5], 4);
    let opts = RenderOptions {
        effects: Some(Effects::none()),
        ..Default::default()
    };
    let r = render_with(&s, &sc, &camera_above(0.06), &opts);
    // table 0.7 → 179, objects ≤ 0.15 → ≤ 38
    check_silhouettes(&r, 108);
    // per-pixel surfaces: tops, visible walls and the table all appear
    for code in [SURF_TABLE, SURF_TOP, SURF_WALL] {
        assert!(
            r.surfaces.iter().filter(|&&c| c == code).count() > 100,
            "surface {code}"
        );
    }
    for (l, c) in r.labels.iter().zip(&r.surfaces) {
        if *l > 0 {
            assert!(*c == SURF_TOP || *c == SURF_WALL || *c == SURF_BOTTOM);
        }
    }
    // the tall disc is off-axis: its top and bottom outlines differ (parallax, visible walls)
    let d = &r.truth.objects[2];
    let shift = (d.top_outline_px[0][0] - d.bottom_outline_px[0][0])
        .hypot(d.top_outline_px[0][1] - d.bottom_outline_px[0][1]);
    assert!(shift > 3.0, "parallax {shift} px");
    for o in &r.truth.objects {
        assert!(o.visible_px > 100, "{} visible {}", o.name, o.visible_px);
    }
}

#[test]
fn distorted_silhouettes_match_distorted_outlines() {
    let sc = scene(THREE);
    let s = setup([-0.25, 0.08, 1e-3, -5e-4, 0.0], 2);
    let fx = Effects {
        distortion: true,
        ..Effects::none()
    };
    let opts = RenderOptions {
        effects: Some(fx),
        ..Default::default()
    };
    let r = render_with(&s, &sc, &camera_above(0.06), &opts);
    assert!(r.truth.camera.distortion_applied);
    // the outline's edges are straight between projected vertices while the image bends them, so
    // compare against densely sampled outlines: resample each edge before projecting.
    let mut dense = sc.clone();
    for o in &mut dense.objects {
        let n = o.outer_obj_m.len();
        let mut pts = Vec::new();
        for i in 0..n {
            let a = o.outer_obj_m[i];
            let b = o.outer_obj_m[(i + 1) % n];
            for k in 0..20 {
                let t = k as f64 / 20.0;
                pts.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
            }
        }
        o.outer_obj_m = pts;
    }
    let truth = super::make_truth(
        &s,
        &dense,
        &s.camera,
        fx,
        &camera_above(0.06),
        &r.labels,
        1.0,
    );
    let r2 = Rendered { truth, ..r.clone() };
    check_silhouettes(&r2, 108);
    // and the distortion moved the border object by more than a pixel vs the pinhole render
    let p = render_with(
        &s,
        &sc,
        &camera_above(0.06),
        &RenderOptions {
            effects: Some(Effects::none()),
            ..Default::default()
        },
    );
    let moved = (0..3).any(|i| {
        let a = r.truth.objects[i].top_outline_px[0];
        let b = p.truth.objects[i].top_outline_px[0];
        (a[0] - b[0]).hypot(a[1] - b[1]) > 1.0
    });
    assert!(moved);
}

fn clean_table(r: &Rendered) -> Vec<bool> {
    let w = r.image.width as usize;
    let h = r.image.height as usize;
    (0..w * h)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            (y.saturating_sub(1)..(y + 2).min(h)).all(|yy| {
                (x.saturating_sub(1)..(x + 2).min(w)).all(|xx| r.labels[yy * w + xx] == 0)
            })
        })
        .collect()
}

fn table_stats(r: &Rendered, region: impl Fn(usize, usize) -> bool) -> (f64, f64, u8, u8) {
    let w = r.image.width as usize;
    let h = r.image.height as usize;
    let clean = |x: usize, y: usize| {
        (y.saturating_sub(1)..(y + 2).min(h))
            .all(|yy| (x.saturating_sub(1)..(x + 2).min(w)).all(|xx| r.labels[yy * w + xx] == 0))
    };
    let mut v = Vec::new();
    for (i, &px) in r.image.data.iter().enumerate() {
        let (x, y) = (i % w, i / w);
        if clean(x, y) && region(x, y) {
            v.push(px as f64);
        }
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    let mn = v.iter().cloned().fold(255.0, f64::min) as u8;
    let mx = v.iter().cloned().fold(0.0, f64::max) as u8;
    (mean, var.sqrt(), mn, mx)
}

fn with(f: impl Fn(&mut Effects)) -> RenderOptions {
    let mut e = Effects::none();
    f(&mut e);
    RenderOptions {
        effects: Some(e),
        ..Default::default()
    }
}

#[test]
fn each_effect_alone_moves_its_metric() {
    let sc = scene(THREE);
    let s = setup([0.0; 5], 2);
    let cam = camera_above(0.0);
    let base = render_with(&s, &sc, &cam, &with(|_| {}));
    let (m0, sd0, mn0, mx0) = table_stats(&base, |_, _| true);
    assert!(
        sd0 < 0.6 && mx0 - mn0 <= 1,
        "flat table without effects: sd {sd0} range {mn0}..{mx0}"
    );

    // shading: a smooth gradient over the table
    let r = render_with(&s, &sc, &cam, &with(|e| e.shading = true));
    let (_, _, mn, mx) = table_stats(&r, |_, _| true);
    assert!(mx - mn > 15, "shading range {mn}..{mx}");

    // texture: local variation on the table
    let r = render_with(&s, &sc, &cam, &with(|e| e.texture = true));
    let (_, sd, _, _) = table_stats(&r, |_, _| true);
    assert!(sd > 2.0, "texture sd {sd}");

    // shadows: dark table pixels appear next to the objects (light is off-axis)
    let r = render_with(&s, &sc, &cam, &with(|e| e.shadows = true));
    let dark = |r: &Rendered| {
        r.image
            .data
            .iter()
            .zip(clean_table(r))
            .filter(|(p, c)| *c && (**p as f64) < 0.8 * m0)
            .count()
    };
    assert_eq!(dark(&base), 0);
    assert!(dark(&r) > 200, "shadow px {}", dark(&r));

    // vignetting: corners darker than the centre
    let r = render_with(&s, &sc, &cam, &with(|e| e.vignetting = true));
    let corner = r.image.get(1, 1) as f64;
    let centre_row = r.image.get(160, 1) as f64;
    assert!(
        corner < 0.85 * m0 && centre_row > corner,
        "corner {corner} vs {m0}"
    );

    // noise: per-pixel deviations of a few DN, mean kept
    let r = render_with(&s, &sc, &cam, &with(|e| e.noise = true));
    let (m, sd, _, _) = table_stats(&r, |_, _| true);
    assert!(
        sd > 1.0 && (m - m0).abs() < 2.0,
        "noise sd {sd} mean {m} vs {m0}"
    );

    // gamma: lifts the dark objects
    let r = render_with(&s, &sc, &cam, &with(|e| e.gamma = true));
    let obj_mean = |r: &Rendered| {
        let v: Vec<f64> = r
            .image
            .data
            .iter()
            .zip(&r.labels)
            .filter(|(_, l)| **l == 1)
            .map(|(p, _)| *p as f64)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert!(obj_mean(&r) > obj_mean(&base) + 30.0);

    // auto-exposure: a dim light is compensated (the table comes back towards the target)
    let mut dim = sc.clone();
    dim.light.intensity = 0.3;
    let d0 = render_with(&s, &dim, &cam, &with(|_| {}));
    let d1 = render_with(&s, &dim, &cam, &with(|e| e.auto_exposure = true));
    let (a0, _, _, _) = table_stats(&d0, |_, _| true);
    let (a1, _, _, _) = table_stats(&d1, |_, _| true);
    assert!(a1 > a0 + 30.0, "auto-exposure {a0} -> {a1}");
    assert!(d1.truth.effects.exposure > 1.5);

    // motion blur: edges across the motion widen
    let r = render_with(
        &s,
        &sc,
        &cam,
        &with(|e| {
            e.motion_blur_px = 6.0;
            e.motion_blur_dir_rad = 0.3;
        }),
    );
    let midm = |r: &Rendered| r.image.data.iter().filter(|&&p| p > 60 && p < 150).count();
    assert!(
        midm(&r) > midm(&base) * 2,
        "motion blur mid {} vs {}",
        midm(&r),
        midm(&base)
    );

    // blur: edges widen (more intermediate grey levels)
    let r = render_with(&s, &sc, &cam, &with(|e| e.blur_px = 1.5));
    let mid = |r: &Rendered| r.image.data.iter().filter(|&&p| p > 60 && p < 150).count();
    assert!(
        mid(&r) > mid(&base) * 2,
        "blur mid {} vs {}",
        mid(&r),
        mid(&base)
    );
}

#[test]
fn specular_highlights_clip_on_shiny_objects() {
    let text = r#"
[scene]
light = { pos_m = [0.10, -0.05, 0.8], radius_m = 0.0, intensity = 1.0 }
[[object]]
name = "shiny plate"
shape = { kind = "box", size_m = [0.30, 0.22] }
height_m = 0.01
mass_kg = 0.1
albedo = 0.3
specular = 0.9
shininess = 80
pose = { x_m = 0.0, y_m = 0.0 }
"#;
    let sc = scene(text);
    let s = setup([0.0; 5], 2);
    let cam = camera_above(0.0);
    let off = render_with(&s, &sc, &cam, &with(|_| {}));
    let on = render_with(&s, &sc, &cam, &with(|e| e.specular = true));
    let sat = |r: &Rendered| r.image.data.iter().filter(|&&p| p == 255).count();
    assert_eq!(sat(&off), 0);
    assert!(sat(&on) > 20, "saturated {}", sat(&on));
}

#[test]
fn silhouette_holes_show_the_table_and_paths_are_relative() {
    let dir = std::env::temp_dir().join(format!("tidyarm-render-hole-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("masks")).unwrap();
    let (w, h) = (60u32, 40u32);
    let mut px = vec![0u8; (w * h) as usize];
    for y in 0..h {
        for x in 0..w {
            let ring = (5..55).contains(&x) && (5..35).contains(&y);
            let hole = (20..40).contains(&x) && (12..28).contains(&y);
            px[(y * w + x) as usize] = if ring && !hole { 255 } else { 0 };
        }
    }
    write_png_gray(&dir.join("masks/frame.png"), w, h, &px).unwrap();
    let text = r#"
[scene]
[[object]]
name = "frame"
shape = { kind = "silhouette", png = "masks/frame.png", length_m = 0.10 }
height_m = 0.005
mass_kg = 0.05
albedo = 0.1
pose = { x_m = 0.0, y_m = 0.0 }
"#;
    let path = dir.join("s.toml");
    std::fs::write(&path, text).unwrap();
    let sc = Scene::load(&path, &LoadOptions::default()).unwrap();
    let o = &sc.objects[0];
    assert_eq!(o.holes_obj_m.len(), 1);
    // 50 px → 0.10 m: the hole is 0.04 × 0.032 m
    assert!(
        (o.area_m2() - (0.10 * 0.06 - 0.04 * 0.032)).abs() < 1e-9,
        "{}",
        o.area_m2()
    );
    assert!(!o.contains_table_point([0.0, 0.0]));
    assert!(o.contains_table_point([0.045, 0.0]));
    let s = setup([0.0; 5], 2);
    let cam = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.4),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    );
    let r = render_with(&s, &sc, &cam, &with(|_| {}));
    let c = s
        .camera
        .project_cam({
            let p = cam.inverse_transform_point(&Point3::new(0.0, 0.0, 0.005));
            [p.x, p.y, p.z]
        })
        .unwrap();
    let (u, v) = (c[0].round() as u32, c[1].round() as u32);
    assert!(r.image.get(u, v) > 150, "hole centre shows the table");
    assert!(r.image.get(u + 30, v) < 60, "frame is dark");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn start_view_sees_the_table_origin_and_random_poses_fit() {
    let cfg = rt_config::Config::default();
    let s = RenderSetup::from_config(&cfg);
    let cam = camera_pose_from_joints(&cfg, &cfg.cell.start_q_rad);
    let vr = view_region(&s, &cam);
    assert!((vr.contains)([0.0, 0.0, 0.0]), "table origin in view");
    let b = vr.bounds_table_m;
    assert!(b[2] - b[0] > 0.1 && b[3] - b[1] > 0.1, "view {b:?}");
    let mut text = String::from("[scene]\nseed = 11\nrandom_poses = true\n");
    for i in 0..4 {
        text += &format!(
            "[[object]]\nname = \"o{i}\"\nshape = {{ kind = \"box\", size_m = [0.06, 0.025] }}\nheight_m = 0.03\nmass_kg = 0.05\nalbedo = 0.1\n"
        );
    }
    let opts = LoadOptions {
        view: Some(view_region(&s, &cam)),
        ..LoadOptions::default()
    };
    let sc = Scene::from_toml_str(&text, Path::new("r.toml"), &opts).unwrap();
    let r = render_with(
        &s,
        &sc,
        &cam,
        &RenderOptions {
            effects: Some(Effects::none()),
            ..Default::default()
        },
    );
    for o in &r.truth.objects {
        for p in o.top_outline_px.iter().chain(&o.bottom_outline_px) {
            assert!(
                p[0] >= 0.0 && p[1] >= 0.0 && p[0] < 640.0 && p[1] < 480.0,
                "{p:?}"
            );
        }
    }
}

#[test]
fn truth_json_has_the_contract_keys() {
    let sc = scene(THREE);
    let s = setup([-0.1, 0.0, 0.0, 0.0, 0.0], 1);
    let r = render_with(&s, &sc, &camera_above(0.0), &RenderOptions::default());
    let v: serde_json::Value = serde_json::to_value(&r.truth).unwrap();
    for k in [
        "fx",
        "fy",
        "cx",
        "cy",
        "dist",
        "distortion_applied",
        "T_base_camera",
    ] {
        assert!(v["camera"].get(k).is_some(), "camera.{k}");
    }
    assert_eq!(v["camera"]["T_base_camera"].as_array().unwrap().len(), 16);
    assert_eq!(v["image"]["width"], 320);
    for k in [
        "name",
        "height_m",
        "polygon_table_m",
        "top_outline_base_m",
        "top_outline_px",
        "bottom_outline_px",
        "visible_px",
    ] {
        assert!(v["objects"][0].get(k).is_some(), "objects[].{k}");
    }
    let back = iso_from_row_major(&r.truth.camera.t_base_camera);
    assert!((back.translation.vector - camera_above(0.0).translation.vector).norm() < 1e-12);
}

/// Every scenario under `scenarios/` loads with the default config, its random poses land inside
/// the start view, and every object is visible in a (fast, 1-ray-per-pixel) render.
#[test]
fn every_scenario_loads_and_every_object_is_visible() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    let mut cfg = rt_config::Config::default();
    cfg.sim.camera.sensor.supersample = 1;
    let setup = RenderSetup::from_config(&cfg);
    let cam = camera_pose_from_joints(&cfg, &cfg.cell.start_q_rad);
    let mut files = Vec::new();
    for dir in ["thesis", "mpeg7"] {
        for e in std::fs::read_dir(root.join(dir)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                files.push(p);
            }
        }
    }
    files.sort();
    assert!(files.len() >= 25, "{} scenarios", files.len());
    let (mut rendered, mut skipped) = (0, 0);
    for f in &files {
        let sc = match load_scene(&cfg, f) {
            Ok(s) => s,
            Err(e) if e.is_dataset_missing() => {
                skipped += 1;
                continue;
            }
            Err(e) => panic!("{e}"),
        };
        let r = render_with(
            &setup,
            &sc,
            &cam,
            &RenderOptions {
                effects: Some(Effects::none()),
                ..Default::default()
            },
        );
        for o in &r.truth.objects {
            assert!(
                o.visible_px > 30,
                "{}: {} visible {} px",
                f.display(),
                o.name,
                o.visible_px
            );
        }
        rendered += 1;
    }
    eprintln!("rendered {rendered} scenarios, skipped {skipped} (dataset root absent)");
    assert!(rendered >= 25);
}

#[test]
fn the_tray_floor_is_a_bright_slab_seen_where_it_truly_is_and_counts_as_background() {
    let sc = scene(THREE);
    let mut s = setup([0.0; 5], 4);
    // the tray beside the objects, turned by 3°, its floor 5 mm above the table
    let t_base_tray = Isometry3::from_parts(
        Translation3::new(-0.02, -0.10, 0.005),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 3f64.to_radians()),
    );
    s.tray = Some(TrayLook {
        t_base_tray,
        size_m: [0.12, 0.06],
        albedo: 0.95,
    });
    let opts = RenderOptions {
        effects: Some(Effects::none()),
        ..Default::default()
    };
    let cam = camera_above(0.0);
    let with = render_with(&s, &sc, &cam, &opts);
    let without = render_with(&setup([0.0; 5], 4), &sc, &cam, &opts);
    let px = |x: f64, y: f64| -> (usize, usize) {
        let p = t_base_tray * Point3::new(x, y, 0.0);
        let [u, v] = s
            .camera
            .project_base(&cam, [p.x, p.y, p.z])
            .expect("in front of the camera");
        (u.round() as usize, v.round() as usize)
    };
    let w = s.camera.width as usize;
    let grey = |r: &Rendered, (u, v): (usize, usize)| r.image.get(u as u32, v as u32);
    // inside the floor, 3 mm from each corner: the tray's albedo (0.95 → 242)
    for (x, y) in [
        (0.003, 0.003),
        (0.117, 0.003),
        (0.117, 0.057),
        (0.003, 0.057),
    ] {
        let p = px(x, y);
        assert!(grey(&with, p) >= 235, "floor at {p:?}: {}", grey(&with, p));
        assert_eq!(with.labels[p.1 * w + p.0], 0, "the tray is no object");
        assert_eq!(with.surfaces[p.1 * w + p.0], SURF_TABLE);
    }
    // 3 mm outside each side: the table (0.7 → 179), as without the tray
    for (x, y) in [(-0.003, 0.03), (0.123, 0.03), (0.06, -0.003), (0.06, 0.063)] {
        let p = px(x, y);
        assert!(
            (grey(&with, p) as i32 - grey(&without, p) as i32).abs() <= 1,
            "beside the floor at {p:?}: {} vs {}",
            grey(&with, p),
            grey(&without, p)
        );
    }
    // and the objects are unchanged
    assert_eq!(with.labels, without.labels);
}
