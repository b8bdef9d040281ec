//! The oracle (grasp-judge.md §5.1 step 8): sweep the closing direction in `oracle_yaw_step_rad`
//! steps over [0, π) (yaw and yaw + π are the same grasp) and the grasp line in
//! `oracle_offset_step_m` steps along the jaw across the object; each grasp is centred on the
//! object's extent inside its jaw strip and opened to extent + 2·clearance. Steps 2–7 run on
//! each; the feasible ones (`SUCCESS`) are kept with their margins.
//!
//! The best grasp: the `oracle_candidates` highest-margin feasible grasps that are at least
//! 3° / 3 mm apart get the robust check (§5.2); the one with the highest `p_success` wins (ties:
//! the higher margin). Grasps of equal margin are ranked by the grip force they have to spare.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::robust::{RobustResult, robust};
use super::{Grasp, JudgeObject, JudgeParams, Outcome, check_nominal, geom};

/// One feasible grasp of the sweep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Feasible {
    pub grasp: Grasp,
    pub margin: f64,
    /// Grip force beyond the soft-finger requirement (N): orders grasps of equal margin.
    #[serde(default)]
    pub force_margin_n: f64,
}

/// The sweep's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sweep {
    /// Feasible grasps, best margin first.
    pub feasible: Vec<Feasible>,
    /// Grasps checked.
    pub checked: usize,
    /// Outcome counts over the whole sweep.
    pub outcomes: BTreeMap<String, u32>,
}

/// The oracle's answer (the JSON of `robot-sim oracle`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OracleResult {
    /// The best feasible grasp, or `None` when no grasp of the sweep holds.
    pub grasp: Option<Grasp>,
    /// Its margin (score); 0 when there is none.
    pub margin: f64,
    /// Its robust success probability; 0 when there is none.
    pub p_success: f64,
    /// Number of feasible grasps in the sweep.
    pub feasible_grasps: usize,
    /// Number of grasps checked.
    pub checked_grasps: usize,
    /// Outcome counts over the sweep.
    pub sweep_outcomes: BTreeMap<String, u32>,
    /// The robust check of the best grasp.
    pub robust: Option<RobustResult>,
}

/// §5.1 step 8: every grasp of the sweep, checked with the scenario's physics.
pub fn sweep(p: &JudgeParams, objects: &[JudgeObject], target: usize) -> Sweep {
    let obj = &objects[target];
    let c0 = obj.centroid();
    let hw = 0.5 * p.pad_width_m;
    let n_yaw = (std::f64::consts::PI / p.oracle_yaw_step_rad)
        .round()
        .max(1.0) as usize;
    let step = p.oracle_offset_step_m;
    let mut feasible = Vec::new();
    let mut outcomes: BTreeMap<String, u32> = BTreeMap::new();
    let mut checked = 0;
    for k in 0..n_yaw {
        let yaw = k as f64 * p.oracle_yaw_step_rad;
        let local: Vec<geom::P2> = obj
            .polygon_m
            .iter()
            .map(|&q| geom::to_local(q, c0, yaw))
            .collect();
        let (t_lo, t_hi) = local
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| {
                (lo.min(q[1]), hi.max(q[1]))
            });
        let i0 = (t_lo / step).ceil() as i64;
        let i1 = (t_hi / step).floor() as i64;
        for i in i0..=i1 {
            let t = i as f64 * step;
            let shifted: Vec<geom::P2> = local.iter().map(|q| [q[0], q[1] - t]).collect();
            let clipped = geom::clip_to_strip(&shifted, hw);
            if clipped.len() < 3 || geom::area(&clipped) <= 1e-12 {
                continue;
            }
            let (s_lo, s_hi) = clipped
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| {
                    (lo.min(q[0]), hi.max(q[0]))
                });
            let centre = geom::to_world([0.5 * (s_lo + s_hi), t], c0, yaw);
            let opening = p.opening_max_m.min(s_hi - s_lo + 2.0 * p.clearance_m);
            let g = Grasp {
                x_m: centre[0],
                y_m: centre[1],
                yaw_rad: yaw,
                opening_m: opening,
            };
            let v = check_nominal(p, objects, target, &g);
            checked += 1;
            *outcomes.entry(v.outcome.as_str().to_string()).or_insert(0) += 1;
            if v.outcome == Outcome::Success {
                feasible.push(Feasible {
                    grasp: g,
                    margin: v.margins.score,
                    force_margin_n: v.margins.force_margin_n.unwrap_or(0.0),
                });
            }
        }
    }
    // the score is the smallest normalised margin, so many grasps (nearly) tie (e.g. every grasp
    // across a box that nearly fills the jaws has the same opening margin): of the grasps within
    // `MARGIN_BAND` of the best, the one held with the most force to spare (nearest the centre of
    // mass) comes first
    let best = feasible
        .iter()
        .map(|f| f.margin)
        .fold(f64::NEG_INFINITY, f64::max);
    let top = |f: &Feasible| f.margin >= best - MARGIN_BAND;
    feasible.sort_by(|a, b| match (top(a), top(b)) {
        (true, true) => b.force_margin_n.total_cmp(&a.force_margin_n),
        (ta, tb) => tb.cmp(&ta).then(b.margin.total_cmp(&a.margin)),
    });
    Sweep {
        feasible,
        checked,
        outcomes,
    }
}

/// Margins (normalised score) this close to the best count as equally good.
const MARGIN_BAND: f64 = 0.02;

fn yaw_distance(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::PI);
    d.min(std::f64::consts::PI - d)
}

/// The sweep plus the robust check of the best candidates (see the module doc).
pub fn oracle(
    p: &JudgeParams,
    objects: &[JudgeObject],
    target: usize,
    trials: u32,
    seed: u64,
) -> OracleResult {
    let sw = sweep(p, objects, target);
    let mut picked: Vec<Feasible> = Vec::new();
    for f in &sw.feasible {
        if picked.len() >= p.oracle_candidates as usize {
            break;
        }
        let far = picked.iter().all(|q| {
            let dx = f.grasp.x_m - q.grasp.x_m;
            let dy = f.grasp.y_m - q.grasp.y_m;
            yaw_distance(f.grasp.yaw_rad, q.grasp.yaw_rad) >= 3f64.to_radians()
                || (dx * dx + dy * dy).sqrt() >= 0.003
        });
        if far {
            picked.push(*f);
        }
    }
    let mut best: Option<(Feasible, RobustResult)> = None;
    for f in picked {
        let r = robust(p, objects, target, &f.grasp, trials, seed);
        let better = match &best {
            None => true,
            Some((bf, br)) => {
                r.p_success > br.p_success || (r.p_success == br.p_success && f.margin > bf.margin)
            }
        };
        if better {
            best = Some((f, r));
        }
    }
    match best {
        Some((f, r)) => OracleResult {
            grasp: Some(f.grasp),
            margin: f.margin,
            p_success: r.p_success,
            feasible_grasps: sw.feasible.len(),
            checked_grasps: sw.checked,
            sweep_outcomes: sw.outcomes,
            robust: Some(r),
        },
        None => OracleResult {
            grasp: None,
            margin: 0.0,
            p_success: 0.0,
            feasible_grasps: 0,
            checked_grasps: sw.checked,
            sweep_outcomes: sw.outcomes,
            robust: None,
        },
    }
}

/// The grasp rectangle of the Cornell-style metric: centred on the grasp, `opening_m` long along
/// the closing direction and one pad width wide (corners counter-clockwise, table frame).
pub fn grasp_rectangle(p: &JudgeParams, g: &Grasp) -> Vec<geom::P2> {
    let (hl, hw) = (0.5 * g.opening_m.max(1e-6), 0.5 * p.pad_width_m);
    [[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]]
        .iter()
        .map(|&q| geom::to_world(q, [g.x_m, g.y_m], g.yaw_rad))
        .collect()
}

/// Cornell-style rectangle match (grasp-judge.md §1.3, §5.1 step 8): the angles differ by less
/// than 30° (modulo π) and the rectangles' IoU exceeds 0.25. Returns `(matched, angle, iou)`.
pub fn rectangle_match(p: &JudgeParams, a: &Grasp, b: &Grasp) -> (bool, f64, f64) {
    let ra = grasp_rectangle(p, a);
    let rb = grasp_rectangle(p, b);
    let mut inter = ra.clone();
    for i in 0..4 {
        let (e0, e1) = (rb[i], rb[(i + 1) % 4]);
        inter = clip_by_edge(&inter, e0, e1);
        if inter.is_empty() {
            break;
        }
    }
    let ai = geom::area(&inter);
    let union = geom::area(&ra) + geom::area(&rb) - ai;
    let iou = if union > 0.0 { ai / union } else { 0.0 };
    let angle = yaw_distance(a.yaw_rad, b.yaw_rad);
    (angle < 30f64.to_radians() && iou > 0.25, angle, iou)
}

/// Keeps the part of `poly` left of the directed edge e0 → e1 (Sutherland–Hodgman step).
fn clip_by_edge(poly: &[geom::P2], e0: geom::P2, e1: geom::P2) -> Vec<geom::P2> {
    let side = |q: geom::P2| (e1[0] - e0[0]) * (q[1] - e0[1]) - (e1[1] - e0[1]) * (q[0] - e0[0]);
    let n = poly.len();
    let mut out = Vec::with_capacity(n + 2);
    for i in 0..n {
        let (p0, p1) = (poly[i], poly[(i + 1) % n]);
        let (s0, s1) = (side(p0), side(p1));
        if s0 >= 0.0 {
            out.push(p0);
        }
        if (s0 >= 0.0) != (s1 >= 0.0) {
            let u = s0 / (s0 - s1);
            out.push([p0[0] + u * (p1[0] - p0[0]), p0[1] + u * (p1[1] - p0[1])]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn rectangle_match_follows_the_cornell_rule() {
        let p = JudgeParams::default();
        let a = Grasp {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.3,
            opening_m: 0.04,
        };
        let (m, ang, iou) = rectangle_match(&p, &a, &a);
        assert!(m && ang < 1e-12 && (iou - 1.0).abs() < 1e-9);
        // yaw + π is the same grasp.
        let b = Grasp {
            yaw_rad: 0.3 + std::f64::consts::PI,
            ..a
        };
        assert!(rectangle_match(&p, &a, &b).0);
        // Shifted by half its length: IoU 1/3, still a match; by 80 % of it: no match.
        let c = Grasp {
            x_m: 0.02 * 0.3f64.cos(),
            y_m: 0.02 * 0.3f64.sin(),
            ..a
        };
        let (m, _, iou) = rectangle_match(&p, &a, &c);
        assert!(m && (iou - 1.0 / 3.0).abs() < 1e-9, "{iou}");
        let d = Grasp {
            x_m: 0.032 * 0.3f64.cos(),
            y_m: 0.032 * 0.3f64.sin(),
            ..a
        };
        assert!(!rectangle_match(&p, &a, &d).0);
        // 40° apart: no match whatever the overlap.
        let e = Grasp {
            yaw_rad: 0.3 + 40f64.to_radians(),
            ..a
        };
        assert!(!rectangle_match(&p, &a, &e).0);
    }

    use super::*;

    fn obj(name: &str, polygon: Vec<[f64; 2]>, h: f64, m: f64, com: [f64; 2]) -> JudgeObject {
        JudgeObject {
            name: name.into(),
            polygon_m: polygon,
            height_m: h,
            mass_kg: m,
            com_m: com,
            friction: 0.4,
            friction_given: false,
        }
    }

    #[test]
    fn the_block_is_grasped_across_its_width_at_the_centre() {
        let p = JudgeParams::default();
        let b = obj(
            "black block",
            vec![[0.03, 0.01], [0.13, 0.01], [0.13, 0.03], [0.03, 0.03]],
            0.02,
            0.05,
            [0.08, 0.02],
        );
        let r = oracle(&p, &[b], 0, 100, 5);
        let g = r.grasp.expect("feasible");
        // Closing along table y (yaw π/2) near the centre of mass.
        assert!(
            yaw_distance(g.yaw_rad, std::f64::consts::FRAC_PI_2) < 10f64.to_radians(),
            "{g:?}"
        );
        assert!(
            (g.x_m - 0.08).abs() < 0.02 && (g.y_m - 0.02).abs() < 0.003,
            "{g:?}"
        );
        assert!(r.p_success > 0.9 && r.margin > 0.0, "{r:?}");
        // 180 yaws × the 1 mm lines across the block.
        assert!(r.checked_grasps > 180 * 20);
    }

    #[test]
    fn a_disc_wider_than_the_jaws_has_no_grasp() {
        let p = JudgeParams::default();
        let ring: Vec<[f64; 2]> = (0..64)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 64.0;
                [0.04 * a.cos(), 0.04 * a.sin()]
            })
            .collect();
        let r = oracle(&p, &[obj("plate", ring, 0.02, 0.1, [0.0, 0.0])], 0, 50, 1);
        assert!(r.grasp.is_none());
        assert_eq!(r.p_success, 0.0);
        assert!(r.sweep_outcomes.contains_key("TOO_WIDE"));
    }

    #[test]
    fn among_grasps_of_equal_margin_the_one_nearest_the_centre_of_mass_is_checked() {
        // a heavy brick that nearly fills the jaws: every grasp across it has the same (opening)
        // margin, but only those near its centre of mass keep their grip force to spare
        let p = JudgeParams::default();
        let brick = obj(
            "coffee",
            vec![
                [-0.065, -0.031],
                [0.065, -0.031],
                [0.065, 0.031],
                [-0.065, 0.031],
            ],
            0.085,
            0.25,
            [0.0, 0.0],
        );
        let sw = sweep(&p, std::slice::from_ref(&brick), 0);
        let top = sw.feasible[0];
        let ties = sw
            .feasible
            .iter()
            .filter(|f| (f.margin - top.margin).abs() < 1e-6)
            .count();
        assert!(ties > 20, "the margins tie: {ties}");
        let r = oracle(&p, &[brick], 0, 200, 7);
        let g = r.grasp.expect("a grasp");
        assert!(g.x_m.hypot(g.y_m) < 0.01, "{g:?}");
        assert!(r.p_success > 0.8, "{r:?}");
    }

    #[test]
    fn the_oracle_avoids_a_close_neighbour() {
        let p = JudgeParams::default();
        let b = obj(
            "block",
            vec![[-0.05, -0.01], [0.05, -0.01], [0.05, 0.01], [-0.05, 0.01]],
            0.02,
            0.05,
            [0.0, 0.0],
        );
        // A tall box 4 mm beside the left half of the block.
        let n = obj(
            "box",
            vec![[-0.06, 0.014], [0.0, 0.014], [0.0, 0.05], [-0.06, 0.05]],
            0.05,
            0.2,
            [-0.03, 0.03],
        );
        let objs = vec![b, n];
        let r = oracle(&p, &objs, 0, 100, 2);
        let g = r.grasp.expect("feasible on the free half");
        assert!(g.x_m > 0.005, "{g:?}");
        let v = check_nominal(&p, &objs, 0, &g);
        assert_eq!(v.outcome, Outcome::Success);
    }
}
