//! Seeded random poses: non-overlapping (with `min_gap_m`), fully inside the camera's view from
//! the start configuration unless `allow_border = true` (then only the centroid must be in view).

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

use super::{Placement, Pose2, Scene, ViewRegion, geom};

const TRIES: usize = 5000;

/// Draw poses for every object whose pose the scenario did not give.
pub fn place_random(scene: &mut Scene, view: Option<&ViewRegion>) -> Result<(), String> {
    let mut rng = ChaCha8Rng::seed_from_u64(scene.seed ^ 0x5ce0_e5ee_d000_0001);
    let bounds = view
        .map(|v| v.bounds_table_m)
        .unwrap_or([-0.15, -0.11, 0.15, 0.11]);
    let gap = scene.min_gap_m;
    let allow_border = scene.allow_border;
    let mut placed: Vec<Vec<[f64; 2]>> = scene
        .objects
        .iter()
        .filter(|o| o.pose_given)
        .map(|o| o.polygon_table())
        .collect();
    for idx in 0..scene.objects.len() {
        if scene.objects[idx].pose_given {
            continue;
        }
        let obj = &scene.objects[idx];
        let h = obj.height_m;
        let c = obj.centroid_obj();
        let inside = |p: [f64; 2], z: f64| match view {
            Some(v) => (v.contains)([p[0], p[1], z]),
            None => {
                p[0] >= bounds[0] && p[0] <= bounds[2] && p[1] >= bounds[1] && p[1] <= bounds[3]
            }
        };
        let ring_at = |pose: &Pose2| -> Vec<[f64; 2]> {
            obj.outer_obj_m.iter().map(|&p| pose.apply(p)).collect()
        };
        // put the centroid (not the frame origin) at the point
        let pose_at = |x: f64, y: f64, yaw: f64| {
            let mut pose = Pose2 {
                x_m: x,
                y_m: y,
                yaw_rad: yaw,
            };
            let oc = pose.apply(c);
            pose.x_m += x - oc[0];
            pose.y_m += y - oc[1];
            pose
        };
        let ok_pose = match obj.placement {
            None => {
                let mut found = None;
                for _ in 0..TRIES {
                    let yaw = rng.random_range(0.0..std::f64::consts::TAU);
                    let x = rng.random_range(bounds[0]..bounds[2]);
                    let y = rng.random_range(bounds[1]..bounds[3]);
                    let pose = pose_at(x, y, yaw);
                    let ring = ring_at(&pose);
                    let in_view = if allow_border {
                        inside([x, y], 0.0)
                    } else {
                        ring.iter().all(|&p| inside(p, 0.0) && inside(p, h))
                    };
                    if !in_view {
                        continue;
                    }
                    if placed.iter().any(|q| geom::ring_distance(&ring, q) < gap) {
                        continue;
                    }
                    found = Some((pose, ring));
                    break;
                }
                found
            }
            Some(kind) => {
                let apart = |ring: &[[f64; 2]], g: f64| {
                    placed.iter().all(|q| geom::ring_distance(ring, q) >= g)
                };
                let fully_in =
                    |ring: &[[f64; 2]]| ring.iter().all(|&p| inside(p, 0.0) && inside(p, h));
                let mut found = None;
                if kind == Placement::Touching && !placed.is_empty() {
                    let r_self = ring_radius(&obj.outer_obj_m, c);
                    for _ in 0..TOUCH_TRIES {
                        let j = rng.random_range(0..placed.len());
                        let other = &placed[j];
                        let oc = geom::ring_centroid(other);
                        let r_other = other
                            .iter()
                            .map(|p| (p[0] - oc[0]).hypot(p[1] - oc[1]))
                            .fold(0.0, f64::max);
                        let dir = rng.random_range(0.0..std::f64::consts::TAU);
                        let yaw = rng.random_range(0.0..std::f64::consts::TAU);
                        let (dx, dy) = (dir.cos(), dir.sin());
                        let at = |d: f64| {
                            let pose = pose_at(oc[0] + d * dx, oc[1] + d * dy, yaw);
                            let ring = ring_at(&pose);
                            (pose, ring)
                        };
                        // bisect the distance between the centroids down to a gap below 1 mm
                        let (mut lo, mut hi) = (0.0, r_self + r_other + 0.002);
                        if geom::ring_distance(&at(hi).1, other) <= 0.0 {
                            continue;
                        }
                        for _ in 0..40 {
                            let mid = 0.5 * (lo + hi);
                            if geom::ring_distance(&at(mid).1, other) > 0.0 {
                                hi = mid;
                            } else {
                                lo = mid;
                            }
                            if hi - lo < 1e-5 {
                                break;
                            }
                        }
                        let (pose, ring) = at(hi);
                        let gap_j = geom::ring_distance(&ring, other);
                        if !(0.0..0.001).contains(&gap_j) || gap_j <= 0.0 || !fully_in(&ring) {
                            continue;
                        }
                        let clear = placed
                            .iter()
                            .enumerate()
                            .all(|(k, q)| k == j || geom::ring_distance(&ring, q) > 0.0);
                        if clear {
                            found = Some((pose, ring));
                            break;
                        }
                    }
                }
                if found.is_none() && kind == Placement::Border {
                    for _ in 0..TRIES {
                        let yaw = rng.random_range(0.0..std::f64::consts::TAU);
                        let x = rng.random_range(bounds[0]..bounds[2]);
                        let y = rng.random_range(bounds[1]..bounds[3]);
                        let pose = pose_at(x, y, yaw);
                        let ring = ring_at(&pose);
                        if inside([x, y], h) && !fully_in(&ring) && apart(&ring, gap) {
                            found = Some((pose, ring));
                            break;
                        }
                    }
                }
                // a free pose, else (crowded) any pose whose centroid is in view
                for relaxed in [false, true] {
                    if found.is_some() {
                        break;
                    }
                    for _ in 0..TRIES {
                        let yaw = rng.random_range(0.0..std::f64::consts::TAU);
                        let x = rng.random_range(bounds[0]..bounds[2]);
                        let y = rng.random_range(bounds[1]..bounds[3]);
                        let pose = pose_at(x, y, yaw);
                        let ring = ring_at(&pose);
                        let ok = if relaxed {
                            inside([x, y], h) && apart(&ring, 0.001)
                        } else {
                            fully_in(&ring) && apart(&ring, gap)
                        };
                        if ok {
                            found = Some((pose, ring));
                            break;
                        }
                    }
                }
                found
            }
        };
        let Some((pose, ring)) = ok_pose else {
            return Err(format!(
                "object[{idx}] ({}) found no free pose in view after {TRIES} tries (table bounds {:?} m, min_gap_m {gap}); use fewer or smaller objects, allow_border = true, or explicit poses",
                obj.name, bounds
            ));
        };
        scene.objects[idx].pose = pose;
        placed.push(ring);
    }
    Ok(())
}

/// Tries to put a `touching` object against one placed before it.
const TOUCH_TRIES: usize = 200;

/// Largest distance of a ring's vertices from `c`.
fn ring_radius(ring: &[[f64; 2]], c: [f64; 2]) -> f64 {
    ring.iter()
        .map(|p| (p[0] - c[0]).hypot(p[1] - c[1]))
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::super::{LoadOptions, Scene};
    use std::path::Path;

    fn scene(seed: u64) -> Scene {
        let mut t = format!("[scene]\nseed = {seed}\nrandom_poses = true\n");
        for i in 0..6 {
            t += &format!(
                "[[object]]\nname = \"b{i}\"\nshape = {{ kind = \"box\", size_m = [0.08, 0.03] }}\nheight_m = 0.02\nmass_kg = 0.05\n"
            );
        }
        Scene::from_toml_str(&t, Path::new("r.toml"), &LoadOptions::default()).unwrap()
    }

    #[test]
    fn seeded_non_overlapping_inside() {
        let a = scene(3);
        let b = scene(3);
        let c = scene(4);
        for (x, y) in a.objects.iter().zip(&b.objects) {
            assert_eq!(x.pose, y.pose);
        }
        assert!(
            a.objects
                .iter()
                .zip(&c.objects)
                .any(|(x, y)| x.pose != y.pose)
        );
        for (i, o) in a.objects.iter().enumerate() {
            let r = o.polygon_table();
            for p in &r {
                assert!(p[0].abs() <= 0.15 + 1e-12 && p[1].abs() <= 0.11 + 1e-12);
            }
            for q in &a.objects[i + 1..] {
                assert!(super::geom::ring_distance(&r, &q.polygon_table()) >= a.min_gap_m);
            }
        }
    }

    #[test]
    fn a_layout_seed_replaces_the_given_poses_and_the_scene_seed() {
        let mut t = "[scene]\nseed = 3\n".to_string();
        for i in 0..6 {
            t += &format!(
                "[[object]]\nname = \"b{i}\"\nshape = {{ kind = \"box\", size_m = [0.08, 0.03] }}\nheight_m = 0.02\nmass_kg = 0.05\npose = {{ x_m = 0.0, y_m = {}, yaw_rad = 0.0 }}\n",
                f64::from(i) * 0.035 - 0.09
            );
        }
        let given = Scene::from_toml_str(&t, Path::new("g.toml"), &LoadOptions::default()).unwrap();
        let load = |seed| {
            let opts = LoadOptions {
                layout_seed: Some(seed),
                ..LoadOptions::default()
            };
            Scene::from_toml_str(&t, Path::new("g.toml"), &opts).unwrap()
        };
        let (a, b, c) = (load(3), load(3), load(4));
        assert!(a.random_poses && a.seed == 3 && c.seed == 4);
        let poses = |s: &Scene| s.objects.iter().map(|o| o.pose).collect::<Vec<_>>();
        assert_eq!(poses(&a), poses(&b), "a layout seed draws one layout");
        assert_ne!(poses(&a), poses(&c));
        assert_ne!(poses(&a), poses(&given), "the given poses are not kept");
        // the same layout as a random_poses scenario with that seed
        assert_eq!(poses(&a), poses(&scene(3)));
        for (i, o) in a.objects.iter().enumerate() {
            for q in &a.objects[i + 1..] {
                assert!(
                    super::geom::ring_distance(&o.polygon_table(), &q.polygon_table())
                        >= a.min_gap_m
                );
            }
        }
    }

    #[test]
    fn touching_objects_touch_and_border_objects_cross_the_view() {
        let mut t = "[scene]\nseed = 5\nrandom_poses = true\nmin_gap_m = 0.01\n".to_string();
        for (i, p) in ["free", "touching", "border", "touching"]
            .iter()
            .enumerate()
        {
            t += &format!(
                "[[object]]\nname = \"b{i}\"\nshape = {{ kind = \"box\", size_m = [0.06, 0.03] }}\nheight_m = 0.02\nmass_kg = 0.05\nplacement = \"{p}\"\n"
            );
        }
        for seed in 0..20u64 {
            let text = t.replace("seed = 5", &format!("seed = {seed}"));
            let s =
                Scene::from_toml_str(&text, Path::new("t.toml"), &LoadOptions::default()).unwrap();
            let rings: Vec<_> = s.objects.iter().map(|o| o.polygon_table()).collect();
            for k in [1, 3] {
                let nearest = (0..k)
                    .map(|j| super::geom::ring_distance(&rings[k], &rings[j]))
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    nearest > 0.0 && nearest < 0.001,
                    "seed {seed} object {k}: {nearest}"
                );
            }
            let inside = |p: &[f64; 2]| p[0].abs() <= 0.15 && p[1].abs() <= 0.11;
            let c = super::geom::ring_centroid(&rings[2]);
            assert!(inside(&c) && !rings[2].iter().all(inside), "seed {seed}");
            for (a, ra) in rings.iter().enumerate() {
                for rb in &rings[a + 1..] {
                    assert!(
                        super::geom::ring_distance(ra, rb) > 0.0,
                        "seed {seed}: overlap"
                    );
                }
            }
        }
    }
}
