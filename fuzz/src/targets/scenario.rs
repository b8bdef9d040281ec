//! `scenario_toml`: scenario text into robot-sim's `Scene::from_toml_str` (the loader of
//! `scenarios/*.toml` and of scenes handed to `tidyarm-sim`).
//!
//! The scene is parsed as if it lay in a folder that does not exist and the dataset root is
//! absent, so relative `png` silhouettes fail to open instead of reading the repository.
//! Asserts: no panic; an accepted scene has a finite light, effects, albedo and gap, and objects
//! with unique non-empty names, a finite outer ring of at least 3 points, a finite positive
//! area, pose, height, mass and centre of mass.

use robot_sim::scene::{LoadOptions, Scene};
use std::path::{Path, PathBuf};

/// Runs one input.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let opts = LoadOptions {
        datasets_root: Some(PathBuf::from("/nonexistent/tidyarm-fuzz/datasets")),
        ..LoadOptions::default()
    };
    let path = Path::new("/nonexistent/tidyarm-fuzz/scenario.toml");
    let Ok(scene) = Scene::from_toml_str(text, path, &opts) else {
        return;
    };
    let l = &scene.light;
    assert!(
        l.pos_m.iter().all(|v| v.is_finite()) && l.radius_m.is_finite() && l.intensity.is_finite(),
        "accepted a non-finite light {l:?}"
    );
    let e = &scene.effects;
    assert!(
        [e.blur_px, e.motion_blur_px, e.motion_blur_dir_rad]
            .iter()
            .all(|v| v.is_finite()),
        "accepted non-finite effects {e:?}"
    );
    assert!(scene.table_albedo.is_finite() && scene.min_gap_m.is_finite());
    let mut names = std::collections::HashSet::new();
    for o in &scene.objects {
        assert!(!o.name.trim().is_empty());
        assert!(
            names.insert(o.name.clone()),
            "duplicate object {:?}",
            o.name
        );
        assert!(
            o.outer_obj_m.len() >= 3,
            "{}: ring of {} points",
            o.name,
            o.outer_obj_m.len()
        );
        assert!(
            o.outer_obj_m.iter().flatten().all(|v| v.is_finite()),
            "{}: non-finite ring",
            o.name
        );
        let a = o.area_m2();
        assert!(a.is_finite() && a > 0.0, "{}: area {a}", o.name);
        assert!(
            [o.pose.x_m, o.pose.y_m, o.pose.yaw_rad]
                .iter()
                .all(|v| v.is_finite())
        );
        assert!(o.height_m.is_finite() && o.height_m > 0.0);
        assert!(o.mass_kg.is_finite() && o.mass_kg > 0.0);
        let c = o.com_table();
        assert!(
            c.iter().all(|v| v.is_finite()),
            "{}: centre of mass {c:?}",
            o.name
        );
    }
}
