//! The grasp judge (grasp-judge.md §5): does a parallel-jaw grasp on an object's *true* polygon
//! hold? The semantics are fixed so that every user (the cell simulation, `robot-sim judge`,
//! the planner's evaluation) agrees:
//!
//! - the deterministic check [`check`] runs §5.1 steps 2–7 in order; the first failure is the
//!   outcome (`TOO_WIDE`, `COLLIDE_NEIGHBOUR`, `TOO_FLAT`, `MISS`, `SLIP_YAW`, `SLIP_LIFT`,
//!   `PIVOT`, else `SUCCESS`), with the scenario's μ, mass and centre of mass and without the
//!   optional squeeze re-orientation;
//! - the robust version ([`robust::robust`], §5.2) repeats it under seeded Monte-Carlo noise in the
//!   grasp pose, μ, mass and centre of mass; `p_success` is the share of `SUCCESS`;
//! - the oracle ([`oracle::oracle`], §5.1 step 8) sweeps yaw in 1° and offsets along the jaw in
//!   1 mm steps and keeps the feasible grasps with their margins.
//!
//! Geometry (all in the pickup-table frame, metres): the grasp closes along `a = (cos yaw,
//! sin yaw)`; the jaw strip is the band `|t| ≤ pad_width/2` across it (t along the pad); the
//! object's extent is taken inside the strip; the jaws approach opened to
//! `min(max opening, max(opening_m, extent + 2·clearance))`, each finger a `pad_width ×
//! finger_thickness` footprint outside its pad face; the fingertips go down to z_g =
//! `min(h − grasp_height_margin, finger_length)` below the object's top, so a neighbour collides
//! only when it is taller than the fingertips (`h − z_g` above the table). The contacts are the
//! extreme points of the clipped polygon along ±a (a vertex, an edge within
//! `edge_parallel_tol_rad` of the jaw face, or a jaw-face end on an edge).
//!
//! Margins: every step reports its slack in physical units ([`Margins`]); `score` is the
//! minimum of the normalised slacks (opening slack / clearance, approach gap / clearance — both
//! capped at 1 —, 1 − antipodal angle / atan μ, 1 − N_req / F): positive for a success, and the
//! oracle ranks grasps by it.

pub mod cli;
pub mod geom;
pub mod oracle;
pub mod robust;

use serde::{Deserialize, Serialize};

use crate::scene;
use geom::{P2, Rect};

/// The outcome of a grasp (issue: simulated cell §5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Outcome {
    /// The object is held.
    Success,
    /// The object's extent in the jaw strip exceeds the maximum opening minus the clearance.
    TooWide,
    /// An open finger's footprint meets another object (or a part of the same object).
    CollideNeighbour,
    /// The object is lower than the minimum height: the fingertips would hit the table.
    TooFlat,
    /// The jaws close without touching the object.
    Miss,
    /// The contact line leaves the friction cone: the object yaws in the jaws.
    SlipYaw,
    /// The grip force cannot carry the weight: the object slides out when lifted.
    SlipLift,
    /// The torsion about the jaw axis exceeds the soft-finger limit: the object pivots.
    Pivot,
}

impl Outcome {
    /// Every failure outcome, in the order of the check.
    pub const FAILURES: [Outcome; 7] = [
        Outcome::TooWide,
        Outcome::CollideNeighbour,
        Outcome::TooFlat,
        Outcome::Miss,
        Outcome::SlipYaw,
        Outcome::SlipLift,
        Outcome::Pivot,
    ];

    /// The JSON name (`"SUCCESS"`, `"TOO_WIDE"`, …).
    pub fn as_str(&self) -> &'static str {
        match self {
            Outcome::Success => "SUCCESS",
            Outcome::TooWide => "TOO_WIDE",
            Outcome::CollideNeighbour => "COLLIDE_NEIGHBOUR",
            Outcome::TooFlat => "TOO_FLAT",
            Outcome::Miss => "MISS",
            Outcome::SlipYaw => "SLIP_YAW",
            Outcome::SlipLift => "SLIP_LIFT",
            Outcome::Pivot => "PIVOT",
        }
    }
}

/// A planar grasp in the pickup-table frame. `yaw_rad` is the direction the jaws close along;
/// `opening_m` the planned opening (0 = let the judge open to extent + 2·clearance).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Grasp {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
    #[serde(default)]
    pub opening_m: f64,
}

/// An object as the judge sees it: its true outer polygon on the table and its physics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JudgeObject {
    pub name: String,
    /// Outer ring in the table frame (m), counter-clockwise.
    pub polygon_m: Vec<[f64; 2]>,
    pub height_m: f64,
    pub mass_kg: f64,
    /// Centre of mass, table frame (m), horizontal part.
    pub com_m: [f64; 2],
    /// Pad-on-object Coulomb coefficient.
    pub friction: f64,
    /// Whether the scenario gave `friction` (the robust judge then draws μ around it,
    /// grasp-judge.md §5.2; else from `[judge] friction_min ..= friction_max`).
    #[serde(default)]
    pub friction_given: bool,
}

impl JudgeObject {
    /// The judge's view of a scene object at its resting pose.
    pub fn from_scene(o: &scene::Object) -> JudgeObject {
        let com = o.com_table();
        JudgeObject {
            name: o.name.clone(),
            polygon_m: o.polygon_table(),
            height_m: o.height_m,
            mass_kg: o.mass_kg,
            com_m: [com[0], com[1]],
            friction: o.friction,
            friction_given: o.friction_given,
        }
    }

    /// The scenario's (noise-free) physics of this object.
    pub fn physics(&self) -> Physics {
        Physics {
            friction: self.friction,
            mass_kg: self.mass_kg,
            com_m: self.com_m,
        }
    }

    /// Area centroid of the polygon.
    pub fn centroid(&self) -> [f64; 2] {
        let r = &self.polygon_m;
        let n = r.len();
        let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
        for i in 0..n {
            let (p, q) = (r[i], r[(i + 1) % n]);
            let c = p[0] * q[1] - q[0] * p[1];
            a += c;
            cx += (p[0] + q[0]) * c;
            cy += (p[1] + q[1]) * c;
        }
        if a.abs() < 1e-18 {
            let k = n.max(1) as f64;
            return [
                r.iter().map(|p| p[0]).sum::<f64>() / k,
                r.iter().map(|p| p[1]).sum::<f64>() / k,
            ];
        }
        [cx / (3.0 * a), cy / (3.0 * a)]
    }
}

/// Every object of a scene, in scene order.
pub fn objects_from_scene(s: &scene::Scene) -> Vec<JudgeObject> {
    s.objects.iter().map(JudgeObject::from_scene).collect()
}

/// The physical parameters one check uses (the scenario's, or a Monte-Carlo draw).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Physics {
    pub friction: f64,
    pub mass_kg: f64,
    pub com_m: [f64; 2],
}

/// Robust-judge settings (§5.2).
#[derive(Debug, Clone, PartialEq)]
pub struct RobustParams {
    pub trials: u32,
    pub sigma_xy_m: f64,
    pub sigma_yaw_rad: f64,
    pub friction_min: f64,
    pub friction_max: f64,
    /// μ_obj × U(1 − r, 1 + r) for an object whose friction the scenario gives.
    pub friction_jitter_rel: f64,
    pub mass_jitter_rel: f64,
    pub com_jitter_m: f64,
    pub seed: u64,
}

/// Everything the judge needs: the gripper geometry (`[gripper]`) and the criterion (`[judge]`).
#[derive(Debug, Clone, PartialEq)]
pub struct JudgeParams {
    pub opening_max_m: f64,
    pub pad_width_m: f64,
    pub finger_thickness_m: f64,
    pub finger_length_m: f64,
    /// Grip force per jaw (N).
    pub grip_force_n: f64,
    pub clearance_m: f64,
    pub min_object_height_m: f64,
    pub grasp_height_margin_m: f64,
    pub pad_radius_m: f64,
    pub min_line_contact_m: f64,
    pub edge_parallel_tol_rad: f64,
    pub gravity_mps2: f64,
    pub robust: RobustParams,
    pub oracle_yaw_step_rad: f64,
    pub oracle_offset_step_m: f64,
    pub oracle_candidates: u32,
}

impl JudgeParams {
    /// From the system configuration.
    pub fn from_config(cfg: &rt_config::Config) -> JudgeParams {
        let g = &cfg.gripper;
        let j = &cfg.judge;
        JudgeParams {
            opening_max_m: g.opening_max_m,
            pad_width_m: g.pad_width_m,
            finger_thickness_m: g.finger_thickness_m,
            finger_length_m: g.finger_length_m,
            grip_force_n: g.grip_force_n,
            clearance_m: j.clearance_m,
            min_object_height_m: j.min_object_height_m,
            grasp_height_margin_m: j.grasp_height_margin_m,
            pad_radius_m: j.pad_radius_m,
            min_line_contact_m: j.min_line_contact_m,
            edge_parallel_tol_rad: j.edge_parallel_tol_rad,
            gravity_mps2: j.gravity_mps2,
            robust: RobustParams {
                trials: j.trials,
                sigma_xy_m: j.sigma_xy_m,
                sigma_yaw_rad: j.sigma_yaw_rad,
                friction_min: j.friction_min,
                friction_max: j.friction_max,
                friction_jitter_rel: j.friction_jitter_rel,
                mass_jitter_rel: j.mass_jitter_rel,
                com_jitter_m: j.com_jitter_m,
                seed: j.seed,
            },
            oracle_yaw_step_rad: j.oracle_yaw_step_rad,
            oracle_offset_step_m: j.oracle_offset_step_m,
            oracle_candidates: j.oracle_candidates,
        }
    }
}

impl Default for JudgeParams {
    fn default() -> Self {
        JudgeParams::from_config(&rt_config::Config::default())
    }
}

/// Normal force per jaw that a lift needs (§5.1 step 7), soft-finger contacts with an elliptical
/// limit surface: returns `(mg / 2μ, (mg / 2μ) · √(1 + (d / r_eff)²))`.
pub fn required_normal_force(
    mass_kg: f64,
    friction: f64,
    gravity_mps2: f64,
    d_m: f64,
    r_eff_m: f64,
) -> (f64, f64) {
    let n_lift = mass_kg * gravity_mps2 / (2.0 * friction);
    let ratio = if r_eff_m > 0.0 {
        d_m / r_eff_m
    } else {
        f64::INFINITY
    };
    (n_lift, n_lift * (1.0 + ratio * ratio).sqrt())
}

/// The slack of every step the check reached (physical units) and the overall score.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Margins {
    /// Object extent along the closing direction inside the jaw strip.
    pub extent_m: Option<f64>,
    /// Maximum opening − clearance − extent (step 2).
    pub opening_margin_m: Option<f64>,
    /// The opening the jaws approach with.
    pub approach_opening_m: Option<f64>,
    /// Smallest distance from the open fingers' footprints to any object they could meet (step 3);
    /// exact up to 2 × clearance, larger gaps are reported as 2 × clearance.
    pub approach_gap_m: Option<f64>,
    /// Name of the object nearest the footprints.
    pub nearest_object: Option<String>,
    /// z_g: how far the fingers reach below the object's top.
    pub grasp_height_m: Option<f64>,
    /// Largest angle between the jaw face and an object edge a jaw-face end touches (step 4; the
    /// contact normal is the edge's); absent when both contacts are vertices or edges.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jaw_end_incline_rad: Option<f64>,
    /// Angle between the contact line and the closing direction (step 5).
    pub antipodal_angle_rad: Option<f64>,
    /// atan μ.
    pub friction_angle_rad: Option<f64>,
    /// Shorter jaw's contact length (step 6).
    pub contact_length_m: Option<f64>,
    /// Effective torsional radius.
    pub r_eff_m: Option<f64>,
    /// Horizontal distance from the centre of mass to the contact line (step 7).
    pub com_distance_m: Option<f64>,
    /// mg / 2μ.
    pub n_lift_n: Option<f64>,
    /// (mg / 2μ) · √(1 + (d / r_eff)²).
    pub n_req_n: Option<f64>,
    /// Grip force per jaw.
    pub grip_force_n: Option<f64>,
    /// Grip force − N_req.
    pub force_margin_n: Option<f64>,
    /// Minimum of the normalised slacks; > 0 for a success.
    pub score: f64,
}

/// The result of one deterministic check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    pub outcome: Outcome,
    pub margins: Margins,
    /// Contact points (table frame) of the jaw closing along +a and of the one closing along −a.
    pub contacts_m: Option<[[f64; 2]; 2]>,
    /// The opening at which the jaws stop on the object (contact to contact along a).
    pub closed_opening_m: Option<f64>,
    /// The squeeze rotation applied before this verdict (robust judge only).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub squeeze_rad: Option<f64>,
}

/// §5.1 steps 2–7 for object `target` of `objects` with physics `phys`. The first failure is
/// the outcome. Panics if `target` is out of range.
pub fn check(
    p: &JudgeParams,
    objects: &[JudgeObject],
    target: usize,
    grasp: &Grasp,
    phys: &Physics,
) -> Verdict {
    let obj = &objects[target];
    let g = [grasp.x_m, grasp.y_m];
    let yaw = grasp.yaw_rad;
    let hw = 0.5 * p.pad_width_m;
    let c = p.clearance_m.max(1e-9);
    let mut m = Margins::default();
    let done = |outcome: Outcome, m: Margins| Verdict {
        outcome,
        margins: m,
        contacts_m: None,
        closed_opening_m: None,
        squeeze_rad: None,
    };

    // Step 2: opening.
    let local: Vec<P2> = obj
        .polygon_m
        .iter()
        .map(|&q| geom::to_local(q, g, yaw))
        .collect();
    let clipped = geom::clip_to_strip(&local, hw);
    let touches = !clipped.is_empty() && geom::area(&clipped) > 1e-12;
    let (s_min, s_max) = if touches {
        clipped
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| {
                (lo.min(q[0]), hi.max(q[0]))
            })
    } else {
        (0.0, 0.0)
    };
    let extent = s_max - s_min;
    m.extent_m = Some(extent);
    let open_slack = p.opening_max_m - p.clearance_m - extent;
    m.opening_margin_m = Some(open_slack);
    let n_open = (open_slack / c).min(1.0);
    m.score = n_open;
    if open_slack < 0.0 {
        return done(Outcome::TooWide, m);
    }

    // Step 3: approach collision and grasp height.
    let opening = p
        .opening_max_m
        .min(grasp.opening_m.max(extent + 2.0 * p.clearance_m));
    m.approach_opening_m = Some(opening);
    let z_g = (obj.height_m - p.grasp_height_margin_m)
        .min(p.finger_length_m)
        .max(0.0);
    m.grasp_height_m = Some(z_g);
    let tip_z = obj.height_m - z_g;
    let half = 0.5 * opening;
    let fingers = [
        Rect {
            s0: half,
            s1: half + p.finger_thickness_m,
            t0: -hw,
            t1: hw,
        },
        Rect {
            s0: -half - p.finger_thickness_m,
            s1: -half,
            t0: -hw,
            t1: hw,
        },
    ];
    // Gaps are exact up to 2 × clearance (the score saturates at one clearance).
    let gap_cap = 2.0 * c;
    let mut gap = gap_cap;
    let mut nearest: Option<usize> = None;
    for (j, o) in objects.iter().enumerate() {
        if j != target && o.height_m <= tip_z {
            continue;
        }
        let ring: Vec<P2> = if j == target {
            local.clone()
        } else {
            o.polygon_m
                .iter()
                .map(|&q| geom::to_local(q, g, yaw))
                .collect()
        };
        for f in &fingers {
            let d = f.distance_to_ring_capped(&ring, gap_cap);
            if d < gap {
                gap = d;
                nearest = Some(j);
            }
        }
    }
    m.approach_gap_m = gap.is_finite().then_some(gap);
    m.nearest_object = nearest.map(|j| objects[j].name.clone());
    let n_gap = if gap.is_finite() {
        (gap / c).min(1.0)
    } else {
        1.0
    };
    m.score = n_open.min(n_gap);
    if gap <= 0.0 {
        m.score = m.score.min(-1.0);
        return done(Outcome::CollideNeighbour, m);
    }
    if obj.height_m < p.min_object_height_m {
        m.score = m
            .score
            .min((obj.height_m - p.min_object_height_m) / p.min_object_height_m.max(1e-9));
        return done(Outcome::TooFlat, m);
    }

    // Step 4: closing.
    if !touches {
        m.score = m.score.min(-1.0);
        return done(Outcome::Miss, m);
    }
    let tol_s = p.pad_width_m * p.edge_parallel_tol_rad.tan() + 1e-7;
    let (Some(c1), Some(c2)) = (
        geom::contact(&clipped, true, p.edge_parallel_tol_rad, tol_s),
        geom::contact(&clipped, false, p.edge_parallel_tol_rad, tol_s),
    ) else {
        m.score = m.score.min(-1.0);
        return done(Outcome::Miss, m);
    };
    let p1w = geom::to_world(c1.point, g, yaw);
    let p2w = geom::to_world(c2.point, g, yaw);
    let contacts = Some([p1w, p2w]);
    let closed = Some(c2.point[0] - c1.point[0]);
    let cone = phys.friction.max(0.0).atan();
    // A jaw-face end on an inclined edge pushes along that edge's normal: beyond the friction
    // angle the finger's corner slides along the side and the object is squeezed out or turned.
    let incline = [c1.jaw_end_incline_rad, c2.jaw_end_incline_rad]
        .into_iter()
        .flatten()
        .fold(None, |m: Option<f64>, a| Some(m.map_or(a, |m| m.max(a))));
    m.jaw_end_incline_rad = incline;
    if let Some(inc) = incline {
        let n_end = if cone > 0.0 { 1.0 - inc / cone } else { -1.0 };
        m.score = m.score.min(n_end);
        if inc > cone {
            m.friction_angle_rad = Some(cone);
            return Verdict {
                outcome: Outcome::SlipYaw,
                margins: m,
                contacts_m: contacts,
                closed_opening_m: closed,
                squeeze_rad: None,
            };
        }
    }

    // Step 5: antipodality.
    let ds = c2.point[0] - c1.point[0];
    let dt = c2.point[1] - c1.point[1];
    let angle = if ds <= 1e-12 {
        if dt.abs() <= 1e-12 {
            0.0
        } else {
            std::f64::consts::FRAC_PI_2
        }
    } else {
        dt.abs().atan2(ds)
    };
    m.antipodal_angle_rad = Some(angle);
    m.friction_angle_rad = Some(cone);
    let n_anti = if cone > 0.0 { 1.0 - angle / cone } else { -1.0 };
    m.score = m.score.min(n_anti);
    let with = |outcome: Outcome, m: Margins| Verdict {
        outcome,
        margins: m,
        contacts_m: contacts,
        closed_opening_m: closed,
        squeeze_rad: None,
    };
    if angle > cone {
        return with(Outcome::SlipYaw, m);
    }

    // Step 6: contact length and torsional radius.
    let l_c = c1.length_m.min(c2.length_m);
    let h_c = z_g.min(obj.height_m);
    let r_eff = if l_c < p.min_line_contact_m {
        p.pad_radius_m
    } else {
        geom::rect_mean_distance(l_c, h_c)
    };
    m.contact_length_m = Some(l_c);
    m.r_eff_m = Some(r_eff);

    // Step 7: lift with translational and torsional limits coupled.
    let d = line_distance(phys.com_m, p1w, p2w);
    let (n_lift, n_req) =
        required_normal_force(phys.mass_kg, phys.friction, p.gravity_mps2, d, r_eff);
    let f = p.grip_force_n;
    m.com_distance_m = Some(d);
    m.n_lift_n = Some(n_lift);
    m.n_req_n = Some(n_req);
    m.grip_force_n = Some(f);
    m.force_margin_n = Some(f - n_req);
    let n_force = if f > 0.0 { 1.0 - n_req / f } else { -1.0 };
    m.score = m.score.min(n_force);
    if f < n_lift {
        return with(Outcome::SlipLift, m);
    }
    if f < n_req {
        return with(Outcome::Pivot, m);
    }
    with(Outcome::Success, m)
}

/// [`check`] with the object's own (scenario) physics.
pub fn check_nominal(
    p: &JudgeParams,
    objects: &[JudgeObject],
    target: usize,
    grasp: &Grasp,
) -> Verdict {
    let phys = objects[target].physics();
    check(p, objects, target, grasp, &phys)
}

/// The in-plane rotation (rad, counter-clockwise) a frictionless squeeze of the jaws gives the
/// object (Goldberg 1993): starting from its pose, the object turns in the direction that
/// decreases its extent inside the jaw strip until that extent stops decreasing (a local minimum
/// of the squeeze function). `None` when no such minimum lies within ±45°.
pub fn squeeze_rotation(p: &JudgeParams, obj: &JudgeObject, grasp: &Grasp) -> Option<f64> {
    let g = [grasp.x_m, grasp.y_m];
    let local: Vec<P2> = obj
        .polygon_m
        .iter()
        .map(|&q| geom::to_local(q, g, grasp.yaw_rad))
        .collect();
    let hw = 0.5 * p.pad_width_m;
    let width = |th: f64| {
        let (sn, cs) = th.sin_cos();
        let r: Vec<P2> = local
            .iter()
            .map(|q| [cs * q[0] - sn * q[1], sn * q[0] + cs * q[1]])
            .collect();
        let c = geom::clip_to_strip(&r, hw);
        if c.is_empty() {
            return f64::INFINITY;
        }
        let (lo, hi) = c
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| {
                (lo.min(q[0]), hi.max(q[0]))
            });
        hi - lo
    };
    let step = 0.25f64.to_radians();
    let w0 = width(0.0);
    let (wp, wm) = (width(step), width(-step));
    let dir = if wp < w0 - 1e-9 && wp <= wm {
        1.0
    } else if wm < w0 - 1e-9 {
        -1.0
    } else {
        return Some(0.0);
    };
    let mut th: f64 = 0.0;
    let mut w = w0;
    while th.abs() < std::f64::consts::FRAC_PI_4 {
        let next = th + dir * step;
        let wn = width(next);
        if wn >= w - 1e-12 {
            return Some(th);
        }
        th = next;
        w = wn;
    }
    None
}

/// The robust judge's check: [`check`], and when the object yaws in the jaws (`SLIP_YAW`) it is
/// turned by the squeeze ([`squeeze_rotation`], about the grasp centre) into its squeeze-stable
/// orientation and checked again; the second check's outcome counts (`SLIP_YAW` when no
/// stable orientation exists). The deterministic `outcome` of `robot-sim judge` never squeezes.
pub fn check_squeezed(
    p: &JudgeParams,
    objects: &[JudgeObject],
    target: usize,
    grasp: &Grasp,
    phys: &Physics,
) -> Verdict {
    let v = check(p, objects, target, grasp, phys);
    if v.outcome != Outcome::SlipYaw {
        return v;
    }
    let Some(th) = squeeze_rotation(p, &objects[target], grasp) else {
        return v;
    };
    if th == 0.0 {
        return v;
    }
    let g = [grasp.x_m, grasp.y_m];
    let (sn, cs) = th.sin_cos();
    let rot = |q: [f64; 2]| {
        let d = [q[0] - g[0], q[1] - g[1]];
        [g[0] + cs * d[0] - sn * d[1], g[1] + sn * d[0] + cs * d[1]]
    };
    let mut turned = objects.to_vec();
    turned[target].polygon_m = objects[target].polygon_m.iter().map(|&q| rot(q)).collect();
    turned[target].com_m = rot(objects[target].com_m);
    let phys2 = Physics {
        com_m: rot(phys.com_m),
        ..*phys
    };
    let mut v2 = check(p, &turned, target, grasp, &phys2);
    v2.squeeze_rad = Some(th);
    v2
}

/// Distance from `c` to the line through `a` and `b` (to `a` if they coincide).
fn line_distance(c: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let l = (ab[0] * ab[0] + ab[1] * ab[1]).sqrt();
    if l < 1e-12 {
        return ((c[0] - a[0]).powi(2) + (c[1] - a[1]).powi(2)).sqrt();
    }
    ((c[0] - a[0]) * ab[1] - (c[1] - a[1]) * ab[0]).abs() / l
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(name: &str, cx: f64, cy: f64, lx: f64, ly: f64, h: f64) -> JudgeObject {
        JudgeObject {
            name: name.into(),
            polygon_m: vec![
                [cx - lx / 2.0, cy - ly / 2.0],
                [cx + lx / 2.0, cy - ly / 2.0],
                [cx + lx / 2.0, cy + ly / 2.0],
                [cx - lx / 2.0, cy + ly / 2.0],
            ],
            height_m: h,
            mass_kg: 0.05,
            com_m: [cx, cy],
            friction: 0.4,
            friction_given: false,
        }
    }

    fn across(x: f64, y: f64) -> Grasp {
        // Close along table y (across a block lying along x).
        Grasp {
            x_m: x,
            y_m: y,
            yaw_rad: std::f64::consts::FRAC_PI_2,
            opening_m: 0.0,
        }
    }

    #[test]
    fn worked_numbers_of_step_7() {
        // grasp-judge.md §5.1 step 7: 150 g, μ = 0.4, r_eff = 3 mm.
        let n = |d: f64, r: f64| required_normal_force(0.150, 0.4, 9.81, d, r).1;
        assert!((n(0.0, 0.003) - 1.8).abs() < 0.05, "{}", n(0.0, 0.003));
        assert!((n(0.01, 0.003) - 6.4).abs() < 0.05, "{}", n(0.01, 0.003));
        assert!((n(0.05, 0.003) - 30.7).abs() < 0.05, "{}", n(0.05, 0.003));
        assert!((n(0.05, 0.005) - 18.5).abs() < 0.05, "{}", n(0.05, 0.005));
        let (lift, _) = required_normal_force(0.150, 0.4, 9.81, 0.0, 0.003);
        assert!((lift - 0.150 * 9.81 / 0.8).abs() < 1e-12);
    }

    /// The worked numbers through the whole check: a diamond gives vertex contacts, so r_eff is
    /// the pad radius (set to 3 mm); the centre of mass is moved d off the contact line.
    #[test]
    fn worked_numbers_decide_pivot_and_success_in_the_check() {
        let mut p = JudgeParams {
            pad_radius_m: 0.003,
            ..JudgeParams::default()
        };
        let mut o = JudgeObject {
            name: "diamond".into(),
            polygon_m: vec![[0.0, -0.02], [0.06, 0.0], [0.0, 0.02], [-0.06, 0.0]],
            height_m: 0.03,
            mass_kg: 0.150,
            com_m: [0.0, 0.0],
            friction: 0.4,
            friction_given: false,
        };
        let g = across(0.0, 0.0);
        for (d, n_req) in [(0.0, 1.8), (0.01, 6.4), (0.05, 30.7)] {
            o.com_m = [d, 0.0];
            let objs = vec![o.clone()];
            let v = check_nominal(&p, &objs, 0, &g);
            let m = &v.margins;
            assert_eq!(m.r_eff_m, Some(0.003));
            assert!((m.com_distance_m.unwrap() - d).abs() < 1e-9);
            assert!((m.n_req_n.unwrap() - n_req).abs() < 0.05, "{m:?}");
            // 14 N: success up to d = 1 cm, pivot at 5 cm.
            let want = if n_req < 14.0 {
                Outcome::Success
            } else {
                Outcome::Pivot
            };
            assert_eq!(v.outcome, want, "d = {d}");
        }
        // A 1 N gripper cannot even lift it: mg/2μ = 1.84 N.
        p.grip_force_n = 1.0;
        o.com_m = [0.0, 0.0];
        assert_eq!(check_nominal(&p, &[o], 0, &g).outcome, Outcome::SlipLift);
    }

    #[test]
    fn black_block_across_its_width_succeeds_with_an_edge_contact() {
        let p = JudgeParams::default();
        let objs = vec![boxed("black block", 0.0, 0.0, 0.10, 0.02, 0.02)];
        let v = check_nominal(&p, &objs, 0, &across(0.0, 0.0));
        assert_eq!(v.outcome, Outcome::Success, "{v:?}");
        let m = &v.margins;
        assert!((m.extent_m.unwrap() - 0.02).abs() < 1e-12);
        assert!((m.contact_length_m.unwrap() - 0.02).abs() < 1e-12);
        // r_eff of a 20 mm × 18 mm patch.
        assert!((m.r_eff_m.unwrap() - geom::rect_mean_distance(0.02, 0.018)).abs() < 1e-12);
        assert!((m.approach_gap_m.unwrap() - 0.005).abs() < 1e-9);
        assert!(m.score > 0.0 && m.score <= 1.0);
        assert!((v.closed_opening_m.unwrap() - 0.02).abs() < 1e-12);
    }

    #[test]
    fn the_order_of_failures() {
        let p = JudgeParams::default();
        // Along its length the block is 100 mm > 69 − 5 mm.
        let objs = vec![boxed("block", 0.0, 0.0, 0.10, 0.02, 0.02)];
        let along = Grasp {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.0,
            opening_m: 0.0,
        };
        assert_eq!(
            check_nominal(&p, &objs, 0, &along).outcome,
            Outcome::TooWide
        );
        // Off the object: a miss.
        assert_eq!(
            check_nominal(&p, &objs, 0, &across(0.2, 0.0)).outcome,
            Outcome::Miss
        );
        // Off-centre by more than the clearance: a finger lands on the object itself.
        assert_eq!(
            check_nominal(&p, &objs, 0, &across(0.0, 0.008)).outcome,
            Outcome::CollideNeighbour
        );
        // A tall neighbour under a finger's footprint collides; one lower than the fingertips does not.
        let mut two = objs.clone();
        two.push(boxed(
            "neighbour",
            0.0,
            0.0 + 0.01 + 0.005 + 0.004,
            0.03,
            0.006,
            0.03,
        ));
        let v = check_nominal(&p, &two, 0, &across(0.0, 0.0));
        assert_eq!(v.outcome, Outcome::CollideNeighbour);
        assert_eq!(v.margins.nearest_object.as_deref(), Some("neighbour"));
        two[1].height_m = 0.001;
        assert_eq!(
            check_nominal(&p, &two, 0, &across(0.0, 0.0)).outcome,
            Outcome::Success
        );
        // Too flat.
        let flat = vec![boxed("card", 0.0, 0.0, 0.08, 0.05, 0.003)];
        assert_eq!(
            check_nominal(&p, &flat, 0, &across(0.0, 0.0)).outcome,
            Outcome::TooFlat
        );
    }

    #[test]
    fn a_wedge_slips_in_yaw_with_low_friction() {
        let p = JudgeParams::default();
        // Triangle: one jaw on an edge, the other on a vertex far off to the side.
        let tri = JudgeObject {
            name: "wedge".into(),
            polygon_m: vec![[-0.02, -0.025], [0.02, -0.025], [0.02, 0.025]],
            height_m: 0.02,
            mass_kg: 0.05,
            com_m: [0.0067, -0.0083],
            friction: 0.25,
            friction_given: false,
        };
        let g = Grasp {
            x_m: 0.0,
            y_m: -0.005,
            yaw_rad: 0.0,
            opening_m: 0.0,
        };
        let v = check_nominal(&p, std::slice::from_ref(&tri), 0, &g);
        // Clipped strip |y + 0.005| ≤ 0.01: the left contact is a jaw-face end on the slanted
        // edge (38.7° to the jaw face, beyond atan 0.25 = 14°), the right one the vertical edge.
        let a = v.margins.jaw_end_incline_rad.unwrap();
        assert!((a - 0.8f64.atan()).abs() < 1e-6, "{v:?}");
        assert_eq!(v.outcome, Outcome::SlipYaw);
        let mut grippy = tri;
        grippy.friction = 1.5;
        assert_ne!(
            check_nominal(&p, &[grippy], 0, &g).outcome,
            Outcome::SlipYaw
        );
    }

    #[test]
    fn a_slightly_turned_block_is_squeezed_flat() {
        let p = JudgeParams::default();
        let objs = vec![boxed("block", 0.0, 0.0, 0.10, 0.02, 0.02)];
        // 3° off: the edges are not parallel to the jaw faces within the tolerance, the contacts
        // are the jaw-face ends on opposite edges and the contact line leaves the cone.
        let g = Grasp {
            yaw_rad: std::f64::consts::FRAC_PI_2 + 3f64.to_radians(),
            ..across(0.0, 0.0)
        };
        let v = check_nominal(&p, &objs, 0, &g);
        assert_eq!(v.outcome, Outcome::SlipYaw);
        let th = squeeze_rotation(&p, &objs[0], &g).unwrap();
        assert!((th - 3f64.to_radians()).abs() < 0.3f64.to_radians(), "{th}");
        let v = check_squeezed(&p, &objs, 0, &g, &objs[0].physics());
        assert_eq!(v.outcome, Outcome::Success, "{v:?}");
        assert!(v.squeeze_rad.is_some());
    }

    #[test]
    fn a_spoon_held_by_its_handle_pivots() {
        let p = JudgeParams::default();
        // Handle 0.12 × 0.012 m, bowl 0.06 × 0.045 m; the mass sits in the bowl.
        let spoon = JudgeObject {
            name: "wooden spoon".into(),
            polygon_m: vec![
                [-0.09, -0.006],
                [0.03, -0.006],
                [0.03, -0.0225],
                [0.09, -0.0225],
                [0.09, 0.0225],
                [0.03, 0.0225],
                [0.03, 0.006],
                [-0.09, 0.006],
            ],
            height_m: 0.012,
            mass_kg: 0.06,
            com_m: [0.04, 0.0],
            friction: 0.4,
            friction_given: false,
        };
        let mut spoon = spoon;
        spoon.mass_kg = 0.08;
        // d = 0.10 m, r_eff(20 × 10 mm) = 5.9 mm: N_req ≈ 16.6 N > 14 N.
        let v = check_nominal(&p, &[spoon.clone()], 0, &across(-0.06, 0.0));
        assert_eq!(v.outcome, Outcome::Pivot, "{v:?}");
        // Near the centre of mass it holds.
        assert_eq!(
            check_nominal(&p, &[spoon], 0, &across(0.06, 0.0)).outcome,
            Outcome::Success
        );
    }

    fn square(side: f64, yaw: f64, friction: f64) -> JudgeObject {
        let (sn, cs) = yaw.sin_cos();
        let h = side / 2.0;
        JudgeObject {
            name: "pad".into(),
            polygon_m: [[-h, -h], [h, -h], [h, h], [-h, h]]
                .iter()
                .map(|p| [cs * p[0] - sn * p[1], sn * p[0] + cs * p[1]])
                .collect(),
            height_m: 0.015,
            mass_kg: 0.05,
            com_m: [0.0, 0.0],
            friction,
            friction_given: true,
        }
    }

    /// grasp-judge.md §5.1 step 4: the corner of a 76 × 76 mm pad gripped across its diagonal
    /// (the jaws close perpendicular to it): both contacts are jaw-face ends on sides at 45°.
    #[test]
    fn a_jaw_end_on_a_side_at_45_degrees_slips_below_mu_1() {
        let p = JudgeParams::default();
        let pad = square(0.076, std::f64::consts::FRAC_PI_4, 0.6);
        // the corner at +y (0, 53.7 mm); the strip 25 mm below it: extent 2·(25 + 10) = 70 mm
        // is too wide, 12 mm below it 44 mm fits the stroke
        let corner = 0.038 * std::f64::consts::SQRT_2;
        let g = Grasp {
            x_m: 0.0,
            y_m: corner - 0.012,
            yaw_rad: 0.0,
            opening_m: 0.0,
        };
        let v = check_nominal(&p, std::slice::from_ref(&pad), 0, &g);
        assert_eq!(v.outcome, Outcome::SlipYaw, "{v:?}");
        let inc = v.margins.jaw_end_incline_rad.expect("jaw-end contacts");
        assert!((inc - std::f64::consts::FRAC_PI_4).abs() < 1e-6, "{inc}");
        // the contact line itself is along the closing direction: step 5 alone would pass it
        assert!(v.margins.antipodal_angle_rad.is_none());
        for mu in [0.25, 0.5, 0.8, 0.99] {
            let o = square(0.076, std::f64::consts::FRAC_PI_4, mu);
            assert_eq!(
                check_nominal(&p, &[o], 0, &g).outcome,
                Outcome::SlipYaw,
                "μ {mu}"
            );
        }
        // beyond μ = 1 the corner holds the side
        let o = square(0.076, std::f64::consts::FRAC_PI_4, 1.2);
        let v = check_nominal(&p, &[o], 0, &g);
        assert_ne!(v.outcome, Outcome::SlipYaw, "{v:?}");
    }

    #[test]
    fn a_square_wider_than_the_stroke_has_no_feasible_grasp() {
        let p = JudgeParams::default();
        for (yaw, mu) in [(0.0, 0.8), (0.3, 0.5), (std::f64::consts::FRAC_PI_4, 0.95)] {
            let pad = square(0.076, yaw, mu);
            let r = oracle::oracle(&p, std::slice::from_ref(&pad), 0, 50, 3);
            assert!(r.grasp.is_none(), "yaw {yaw} μ {mu}: {r:?}");
            assert_eq!(r.feasible_grasps, 0);
            assert!(r.sweep_outcomes.get("SLIP_YAW").copied().unwrap_or(0) > 0);
        }
    }

    #[test]
    fn a_60_mm_square_gripped_across_its_faces_succeeds() {
        let p = JudgeParams::default();
        let pad = square(0.060, 0.2, 0.4);
        let g = Grasp {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.2,
            opening_m: 0.0,
        };
        let v = check_nominal(&p, std::slice::from_ref(&pad), 0, &g);
        assert_eq!(v.outcome, Outcome::Success, "{v:?}");
        assert!(v.margins.jaw_end_incline_rad.is_none());
        assert!((v.margins.contact_length_m.unwrap() - p.pad_width_m).abs() < 1e-9);
        let r = oracle::oracle(&p, &[pad], 0, 100, 3);
        assert!(r.p_success > 0.9, "{r:?}");
    }

    #[test]
    fn a_jaw_end_on_a_gently_inclined_edge_holds() {
        // 3° off the faces: jaw-face ends on the long edges, far inside the friction cone
        let p = JudgeParams::default();
        let objs = vec![boxed("block", 0.0, 0.0, 0.10, 0.02, 0.02)];
        let g = Grasp {
            yaw_rad: std::f64::consts::FRAC_PI_2 + 3f64.to_radians(),
            ..across(0.0, 0.0)
        };
        let v = check_nominal(&p, &objs, 0, &g);
        let inc = v.margins.jaw_end_incline_rad.expect("jaw ends");
        assert!((inc - 3f64.to_radians()).abs() < 1e-6, "{inc}");
        // it fails on the contact line (step 5), which the squeeze then straightens
        assert!(v.margins.antipodal_angle_rad.is_some());
    }
}
