//! The robust judge (grasp-judge.md §5.2): the deterministic check repeated under seeded
//! Monte-Carlo noise — planner-side noise on the grasp centre (σ per axis) and yaw (σ), physics
//! noise μ ~ μ_obj × U(1 − f, 1 + f) around the object's own friction when the scenario gives one,
//! else μ ~ U(friction_min, friction_max), mass × U(1 − r, 1 + r), centre of mass + U(−j, j)
//! per axis. `p_success` is the share of `SUCCESS`. Each trial uses [`super::check_squeezed`]:
//! an object that yaws in the jaws is first turned into its squeeze-stable orientation and
//! checked again (grasp-judge.md §5.1 step 5, "many real grasps succeed after rotating"); without
//! it a 2° yaw error alone would fail every edge grasp whose edges leave the 1.5° tolerance.

use std::collections::BTreeMap;

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use super::{Grasp, JudgeObject, JudgeParams, Outcome, Physics, check_squeezed};

/// The result of a robust judgement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobustResult {
    pub trials: u32,
    pub successes: u32,
    pub p_success: f64,
    /// Binomial 95 % interval of `p_success` (Wilson score).
    pub p_success_ci95: [f64; 2],
    /// Count of every failure outcome (all seven keys present).
    pub failures: BTreeMap<String, u32>,
    pub seed: u64,
}

/// A failure histogram with every failure outcome present (zeros included).
pub fn empty_failures() -> BTreeMap<String, u32> {
    Outcome::FAILURES
        .iter()
        .map(|o| (o.as_str().to_string(), 0))
        .collect()
}

/// A seed that depends on the configured seed, the scene seed and the object name only, so the
/// same question always gets the same answer.
pub fn derive_seed(base: u64, scene_seed: u64, object: &str) -> u64 {
    // FNV-1a over the name, mixed with the two seeds (splitmix64 finaliser).
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in object.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    let mut z = h ^ base.rotate_left(17) ^ scene_seed.rotate_left(41);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller.
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// One Monte-Carlo draw: the perturbed grasp and physics.
pub fn draw(
    p: &JudgeParams,
    obj: &JudgeObject,
    grasp: &Grasp,
    rng: &mut ChaCha8Rng,
) -> (Grasp, Physics) {
    let r = &p.robust;
    let g = Grasp {
        x_m: grasp.x_m + r.sigma_xy_m * normal(rng),
        y_m: grasp.y_m + r.sigma_xy_m * normal(rng),
        yaw_rad: grasp.yaw_rad + r.sigma_yaw_rad * normal(rng),
        opening_m: grasp.opening_m,
    };
    // around the object's own friction when the scenario gives one (grasp-judge.md §5.2)
    let (lo, hi) = if obj.friction_given {
        let j = r.friction_jitter_rel;
        (obj.friction * (1.0 - j), obj.friction * (1.0 + j))
    } else {
        (r.friction_min, r.friction_max)
    };
    let friction = if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    };
    let mass_scale = if r.mass_jitter_rel > 0.0 {
        rng.random_range(1.0 - r.mass_jitter_rel..1.0 + r.mass_jitter_rel)
    } else {
        1.0
    };
    let mut jit = || {
        if r.com_jitter_m > 0.0 {
            rng.random_range(-r.com_jitter_m..r.com_jitter_m)
        } else {
            0.0
        }
    };
    let com = [obj.com_m[0] + jit(), obj.com_m[1] + jit()];
    (
        g,
        Physics {
            friction,
            mass_kg: obj.mass_kg * mass_scale,
            com_m: com,
        },
    )
}

/// Wilson score interval for `k` successes out of `n` at 95 %.
pub fn wilson95(k: u32, n: u32) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = 1.959_963_985;
    let nf = f64::from(n);
    let ph = f64::from(k) / nf;
    let den = 1.0 + z * z / nf;
    let centre = (ph + z * z / (2.0 * nf)) / den;
    let half = z * (ph * (1.0 - ph) / nf + z * z / (4.0 * nf * nf)).sqrt() / den;
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// Runs `trials` seeded trials of the deterministic check for object `target`.
pub fn robust(
    p: &JudgeParams,
    objects: &[JudgeObject],
    target: usize,
    grasp: &Grasp,
    trials: u32,
    seed: u64,
) -> RobustResult {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut failures = empty_failures();
    let mut successes = 0;
    for _ in 0..trials {
        let (g, phys) = draw(p, &objects[target], grasp, &mut rng);
        let v = check_squeezed(p, objects, target, &g, &phys);
        if v.outcome == Outcome::Success {
            successes += 1;
        } else {
            *failures.entry(v.outcome.as_str().to_string()).or_insert(0) += 1;
        }
    }
    RobustResult {
        trials,
        successes,
        p_success: if trials > 0 {
            f64::from(successes) / f64::from(trials)
        } else {
            0.0
        },
        p_success_ci95: wilson95(successes, trials),
        failures,
        seed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block() -> JudgeObject {
        JudgeObject {
            name: "black block".into(),
            polygon_m: vec![[-0.05, -0.01], [0.05, -0.01], [0.05, 0.01], [-0.05, 0.01]],
            height_m: 0.02,
            mass_kg: 0.05,
            com_m: [0.0, 0.0],
            friction: 0.4,
            friction_given: false,
        }
    }

    #[test]
    fn seeded_and_deterministic() {
        let p = JudgeParams::default();
        let objs = vec![block()];
        let g = Grasp {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: std::f64::consts::FRAC_PI_2,
            opening_m: 0.0,
        };
        let a = robust(&p, &objs, 0, &g, 100, 7);
        let b = robust(&p, &objs, 0, &g, 100, 7);
        assert_eq!(a, b);
        assert_eq!(a.failures.len(), 7);
        assert_eq!(a.successes + a.failures.values().sum::<u32>(), 100);
        // The block across its width is robust.
        assert!(a.p_success > 0.95, "{a:?}");
    }

    #[test]
    fn the_histogram_names_the_failure() {
        let p = JudgeParams::default();
        let objs = vec![block()];
        // Along the length: always too wide.
        let g = Grasp {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.0,
            opening_m: 0.0,
        };
        let r = robust(&p, &objs, 0, &g, 50, 1);
        assert_eq!(r.p_success, 0.0);
        assert_eq!(r.failures["TOO_WIDE"], 50);
        // At the very end of the block, positioning noise makes about half the trials miss.
        let g = Grasp {
            x_m: 0.06,
            y_m: 0.0,
            yaw_rad: std::f64::consts::FRAC_PI_2,
            opening_m: 0.0,
        };
        let r = robust(&p, &objs, 0, &g, 400, 3);
        assert!(r.failures["MISS"] > 50 && r.failures["MISS"] < 400, "{r:?}");
    }

    #[test]
    fn wilson_interval_brackets_the_estimate() {
        let [lo, hi] = wilson95(10, 10);
        assert!(lo > 0.69 && lo < 0.73 && hi == 1.0);
        let [lo, hi] = wilson95(5, 10);
        assert!(lo < 0.5 && hi > 0.5);
    }

    #[test]
    fn derived_seeds_differ_by_object() {
        assert_ne!(derive_seed(1, 7, "pen"), derive_seed(1, 7, "black block"));
        assert_eq!(derive_seed(1, 7, "pen"), derive_seed(1, 7, "pen"));
    }

    #[test]
    fn an_objects_own_friction_changes_its_robust_p_success() {
        // a light bar held 25 mm off its centre of mass: the torsion holds with a grippy surface
        let p = JudgeParams::default();
        let bar = |mu: f64, given: bool| JudgeObject {
            name: "bar".into(),
            polygon_m: vec![[-0.06, -0.01], [0.06, -0.01], [0.06, 0.01], [-0.06, 0.01]],
            height_m: 0.02,
            mass_kg: 0.3,
            com_m: [0.0, 0.0],
            friction: mu,
            friction_given: given,
        };
        let g = Grasp {
            x_m: 0.025,
            y_m: 0.0,
            yaw_rad: std::f64::consts::FRAC_PI_2,
            opening_m: 0.0,
        };
        let slippery = robust(&p, &[bar(0.22, true)], 0, &g, 300, 9);
        let grippy = robust(&p, &[bar(0.75, true)], 0, &g, 300, 9);
        assert!(
            grippy.p_success > slippery.p_success + 0.5,
            "{slippery:?} {grippy:?}"
        );
        // without its own friction μ is drawn from [judge] friction_min ..= friction_max
        let a = robust(&p, &[bar(0.22, false)], 0, &g, 300, 9);
        let b = robust(&p, &[bar(0.75, false)], 0, &g, 300, 9);
        assert_eq!(a.p_success, b.p_success);
        // the draws stay within μ_obj × (1 ± friction_jitter_rel)
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..200 {
            let (_, ph) = draw(&p, &bar(0.5, true), &g, &mut rng);
            assert!(ph.friction >= 0.4 - 1e-12 && ph.friction <= 0.6 + 1e-12);
        }
    }
}
