//! The planner's own prediction of whether a parallel-jaw grasp holds, on the *estimated* table
//! polygon of an object (grasp-judge.md §5.1 steps 2–7, with the silhouette centroid as the centre
//! of mass and a conservative mass). The simulator's judge checks the true polygon; this is what the
//! `improved` method scores with.

use super::candidates::Raw;
use super::geom::{self, P2};
use super::plan::{Candidate, Params, Score};
use super::segments::Pair;
use crate::vision::camera::Camera;
use nalgebra::Point3;
use rt_config::GraspConfig;
use serde::Serialize;

/// Gripper geometry and force (config `[gripper]`, `[judge]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Jaws {
    pub max_opening_m: f64,
    pub pad_width_m: f64,
    pub finger_thickness_m: f64,
    pub finger_length_m: f64,
    pub force_n: f64,
    pub clearance_m: f64,
    pub min_height_m: f64,
    pub pad_radius_m: f64,
    /// μ the planner assumes for an unknown object (`gripper.friction_assumed`).
    pub friction_mu: f64,
}

impl Default for Jaws {
    fn default() -> Self {
        Self {
            max_opening_m: 0.069,
            pad_width_m: 0.020,
            finger_thickness_m: 0.010,
            finger_length_m: 0.080,
            force_n: 14.0,
            clearance_m: 0.005,
            min_height_m: 0.005,
            pad_radius_m: 0.0015,
            friction_mu: 0.25,
        }
    }
}

/// Predicted outcome, in the judge's vocabulary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Predicted {
    Success,
    TooWide,
    CollideNeighbour,
    Border,
    TooFlat,
    Miss,
    SlipYaw,
    SlipLift,
    Pivot,
}

impl Predicted {
    /// Only the physics (mass, friction) is in doubt, not the geometry.
    pub fn is_physics_only(self) -> bool {
        matches!(self, Predicted::SlipLift | Predicted::Pivot)
    }
}

/// What the object and its surroundings look like to the planner.
pub struct Scene<'a> {
    /// The object's estimated footprint (table frame, metres).
    pub poly: &'a [P2],
    /// Centre-of-mass estimate.
    pub com: P2,
    /// Height if known.
    pub height_m: Option<f64>,
    /// Other objects' footprints.
    pub others: &'a [Vec<P2>],
    /// Returns false when a table-frame point at height z is not safely inside the image.
    pub in_view: &'a dyn Fn(P2, f64) -> bool,
}

/// Physics assumptions for an unknown object.
#[derive(Debug, Clone, Copy)]
pub struct Physics {
    pub mass_kg: f64,
    pub mu: f64,
    pub com_uncertainty_m: f64,
    /// Outline points this close to the extreme along the closing direction touch the jaw face
    /// too: the estimated outline's own uncertainty (`[grasp] contact_tolerance_m`).
    pub contact_tolerance_m: f64,
}

/// The evaluation of one grasp.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Eval {
    pub outcome: Predicted,
    /// Object extent along the closing direction inside the jaw strip.
    pub extent_m: f64,
    /// Opening the jaws approach with.
    pub opening_m: f64,
    /// Shorter of the two contact lengths.
    pub contact_length_m: f64,
    pub r_eff_m: f64,
    /// Angle of the contact line against the closing direction.
    pub antipodal_deg: f64,
    /// Distance of the centre of mass from the contact line.
    pub com_distance_m: f64,
    /// Required normal force per jaw (soft-finger torsion limit).
    pub n_required_n: f64,
    /// F / N_required − 1 (≥ 0 holds).
    pub torsion_margin: f64,
    /// Midpoint of the extent (the re-centred grasp centre).
    pub centre: P2,
}

const G: f64 = 9.81;

/// Evaluates the grasp with centre `g`, closing direction `yaw`. With `opening` = None the jaws
/// open to the extent plus clearance (nominal); with Some(o) they open to `o` (a perturbed copy of
/// a grasp planned with that opening).
pub fn evaluate(
    scene: &Scene<'_>,
    jaws: &Jaws,
    phys: &Physics,
    g: P2,
    yaw: f64,
    opening: Option<f64>,
) -> Eval {
    let a = geom::unit(yaw);
    let b = [-a[1], a[0]];
    let hw = jaws.pad_width_m / 2.0;
    let mut e = Eval {
        outcome: Predicted::Miss,
        extent_m: 0.0,
        opening_m: 0.0,
        contact_length_m: 0.0,
        r_eff_m: 0.0,
        antipodal_deg: 90.0,
        com_distance_m: 0.0,
        n_required_n: f64::INFINITY,
        torsion_margin: -1.0,
        centre: g,
    };
    // local frame: s along a, t along b, origin g
    let local: Vec<P2> = scene
        .poly
        .iter()
        .map(|p| {
            let d = geom::sub(*p, g);
            [geom::dot(d, a), geom::dot(d, b)]
        })
        .collect();
    let strip = geom::clip_half_plane(&local, [0.0, 1.0], hw);
    let strip = geom::clip_half_plane(&strip, [0.0, -1.0], hw);
    if strip.len() < 3 || geom::signed_area(&strip).abs() < 1e-9 {
        return e;
    }
    let s_min = strip.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min);
    let s_max = strip.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max);
    let extent = s_max - s_min;
    e.extent_m = extent;
    let mid_s = 0.5 * (s_min + s_max);
    let (open, centre_s) = match opening {
        None => (
            (extent + 2.0 * jaws.clearance_m).min(jaws.max_opening_m),
            mid_s,
        ),
        Some(o) => (o, 0.0),
    };
    e.opening_m = open;
    e.centre = geom::add(g, geom::scale(a, centre_s));
    if extent > jaws.max_opening_m - jaws.clearance_m {
        e.outcome = Predicted::TooWide;
        return e;
    }
    // the object must lie between the open jaws
    if s_min < centre_s - open / 2.0 || s_max > centre_s + open / 2.0 {
        e.outcome = Predicted::CollideNeighbour;
        return e;
    }
    // finger footprints
    let z_top = scene.height_m.unwrap_or(0.0);
    for side in [-1.0, 1.0] {
        let c_local = centre_s + side * (open / 2.0 + jaws.finger_thickness_m / 2.0);
        let c = geom::add(g, geom::scale(a, c_local));
        let fp = geom::rect(c, a, jaws.finger_thickness_m / 2.0, hw);
        if scene
            .others
            .iter()
            .any(|o| geom::polygons_intersect(&fp, o))
            || geom::polygons_intersect(&fp, scene.poly)
        {
            e.outcome = Predicted::CollideNeighbour;
            return e;
        }
        if fp.iter().any(|p| !(scene.in_view)(*p, z_top)) {
            e.outcome = Predicted::Border;
            return e;
        }
    }
    // (no TOO_FLAT prediction: an estimated height near zero is too uncertain to reject on)
    // contacts: the extreme points along ±a of the strip polygon
    let tol = phys.contact_tolerance_m;
    let contact = |s_ext: f64| {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for p in &strip {
            if (p[0] - s_ext).abs() <= tol {
                lo = lo.min(p[1]);
                hi = hi.max(p[1]);
            }
        }
        ([s_ext, 0.5 * (lo + hi)], (hi - lo).max(0.0))
    };
    let (p1, l1) = contact(s_min);
    let (p2, l2) = contact(s_max);
    let d = geom::sub(p2, p1);
    let ang = d[1].abs().atan2(d[0].abs());
    e.antipodal_deg = ang.to_degrees();
    if ang > phys.mu.atan() {
        e.outcome = Predicted::SlipYaw;
        return e;
    }
    let lc = l1.min(l2);
    e.contact_length_m = lc;
    let h = scene.height_m.unwrap_or(0.02);
    let zg = (h - 0.002).min(jaws.finger_length_m).max(0.001);
    let hc = zg.min(h);
    e.r_eff_m = if lc < 0.002 {
        jaws.pad_radius_m
    } else {
        geom::rect_mean_radius(lc, hc).max(jaws.pad_radius_m)
    };
    let com_l = {
        let q = geom::sub(scene.com, g);
        [geom::dot(q, a), geom::dot(q, b)]
    };
    let dcom = geom::point_line_distance(com_l, p1, p2) + phys.com_uncertainty_m;
    e.com_distance_m = dcom;
    let w = phys.mass_kg * G;
    let n_lift = w / (2.0 * phys.mu);
    let n_req = n_lift * (1.0 + (dcom / e.r_eff_m).powi(2)).sqrt();
    e.n_required_n = n_req;
    e.torsion_margin = jaws.force_n / n_req - 1.0;
    e.outcome = if jaws.force_n < n_lift {
        Predicted::SlipLift
    } else if jaws.force_n < n_req {
        Predicted::Pivot
    } else {
        Predicted::Success
    };
    e
}

/// Scores the improved method's candidates `raws` of one object (footprint `poly`, centre-of-mass
/// estimate `com`, height if known, the other objects' footprints): each is evaluated on the
/// estimated footprint, opened as wide as the neighbours allow, perturbed by ±σ, and ranked by
/// the positioning share × the share of friction / contact / centre-of-mass cases in which the
/// grip holds the torque, with a mass from the footprint's volume. Best first.
#[allow(clippy::too_many_arguments)]
pub fn rank(
    params: &Params,
    cam: &Camera,
    poly: &[P2],
    com: P2,
    height: Option<f64>,
    others: &[Vec<P2>],
    pairs: &[Pair],
    raws: &[Raw],
    (w, h): (f64, f64),
) -> Vec<Candidate> {
    let cfg = &params.grasp;
    let jaws = &params.jaws;
    let margin = cfg.border_margin_px;
    let in_view = move |p: P2, z: f64| match cam.table_to_pixel(&Point3::new(p[0], p[1], z)) {
        Some((u, v)) => {
            u >= margin && v >= margin && u <= w - 1.0 - margin && v <= h - 1.0 - margin
        }
        None => false,
    };
    let scene = Scene {
        poly,
        com,
        height_m: height,
        others,
        in_view: &in_view,
    };
    let mass_kg = assumed_mass(cfg, poly, height);
    let phys = Physics {
        mass_kg,
        mu: jaws.friction_mu,
        com_uncertainty_m: cfg.com_uncertainty_m,
        contact_tolerance_m: cfg.contact_tolerance_m,
    };
    // without a height the positions are less certain: widen the tolerance
    let widen = if height.is_some() { 1.0 } else { 1.5 };
    let sp = cfg.sigma_position_m * widen;
    let sy = cfg.sigma_yaw_rad * widen;
    let mut out: Vec<Candidate> = raws
        .iter()
        .map(|r| {
            let mut jw = *jaws;
            let mut e = evaluate(&scene, &jw, &phys, r.centre, r.yaw, None);
            // an estimated extent just over the limit may be the outline's error (a wall pixel,
            // a hair of shadow): such a grasp is checked with the clearance cut by that error and
            // ranks below every grasp that fits, above those predicted to pivot
            let mut tight = false;
            if e.outcome == Predicted::TooWide
                && e.extent_m <= jaws.max_opening_m - jaws.clearance_m + WIDTH_TOLERANCE_M
            {
                jw.clearance_m = (jaws.clearance_m - WIDTH_TOLERANCE_M).max(0.0);
                let relaxed = evaluate(&scene, &jw, &phys, r.centre, r.yaw, None);
                if relaxed.outcome == Predicted::Success {
                    e = relaxed;
                    tight = true;
                }
            }
            let jaws = &jw;
            if e.outcome == Predicted::Success {
                // open as wide as the neighbours allow: tolerates positioning error
                let min_open = e.opening_m;
                let mut o = jaws.max_opening_m;
                while o > min_open + 1e-9 {
                    let w = evaluate(&scene, jaws, &phys, e.centre, r.yaw, Some(o));
                    if w.outcome == Predicted::Success {
                        e.opening_m = o;
                        break;
                    }
                    o -= 0.005;
                }
            }
            let mut robust = None;
            let mut torsion = None;
            let mut p_raw = 0.0;
            let total = if e.outcome == Predicted::Success {
                let a = geom::unit(r.yaw);
                let b = [-a[1], a[0]];
                let perturb = [
                    (geom::scale(a, sp), 0.0),
                    (geom::scale(a, -sp), 0.0),
                    (geom::scale(b, sp), 0.0),
                    (geom::scale(b, -sp), 0.0),
                    ([0.0, 0.0], sy),
                    ([0.0, 0.0], -sy),
                    (geom::scale(geom::add(a, b), sp), sy),
                    (geom::scale(geom::sub(b, a), sp), -sy),
                ];
                let ok = perturb
                    .iter()
                    .filter(|(d, dy)| {
                        let c = geom::add(e.centre, *d);
                        let o = Some(e.opening_m);
                        match evaluate(&scene, jaws, &phys, c, r.yaw + dy, o).outcome {
                            Predicted::Success => true,
                            // as the judge does: the squeeze turns the object back into the
                            // jaws' stable orientation, the nominal one's
                            Predicted::SlipYaw if *dy != 0.0 => {
                                evaluate(&scene, jaws, &phys, c, r.yaw, o).outcome
                                    == Predicted::Success
                            }
                            _ => false,
                        }
                    })
                    .count();
                let frac = ok as f64 / perturb.len() as f64;
                robust = Some(frac);
                let held = torsion_hold_share(&e, jaws, &phys);
                torsion = Some(held);
                p_raw = frac * held * if tight { TIGHT_SHARE } else { 1.0 };
                let fits = 1.0 + 2.0 * frac * held + 0.1 * e.torsion_margin.tanh();
                if tight {
                    TIGHT_BASE + 0.25 * (fits - 1.0)
                } else {
                    fits
                }
            } else if e.outcome.is_physics_only() {
                let held = torsion_hold_share(&e, jaws, &phys);
                torsion = Some(held);
                p_raw = PHYSICS_ONLY_SHARE * held;
                -1.0 + 0.5 * e.torsion_margin.tanh()
            } else {
                -3.0
            };
            let pair = r.pair.map(|k| &pairs[k]);
            let centre = e.centre;
            let mid_px = cam
                .table_to_pixel(&Point3::new(centre[0], centre[1], height.unwrap_or(0.0)))
                .map(|(u, v)| [u, v])
                .unwrap_or([f64::NAN, f64::NAN]);
            Candidate {
                source: r.source,
                segments_px: pair.map(|p| [p.a.as_array(), p.b.as_array()]),
                common_px: pair.map(|p| p.common_px),
                midpoint_px: mid_px,
                x_m: centre[0],
                y_m: centre[1],
                yaw_rad: geom::wrap_axis(r.yaw),
                opening_m: if e.opening_m > 0.0 {
                    e.opening_m
                } else {
                    jaws.max_opening_m
                },
                overlap_m: pair.map(|p| p.overlap_m).unwrap_or(e.contact_length_m),
                distance_m: e.extent_m,
                p_success: Some(predicted_p_success(p_raw)),
                score: Score {
                    total,
                    predicted: Some(e.outcome),
                    eval: Some(e),
                    robust_pass: robust,
                    torsion_hold: torsion,
                    interior_frac: r.interior,
                    centroid_offset_m: Some(geom::dist(centre, com)),
                },
            }
        })
        .collect();
    out.sort_by(|a, b| {
        b.score.total.total_cmp(&a.score.total).then(
            a.score
                .centroid_offset_m
                .unwrap_or(0.0)
                .total_cmp(&b.score.centroid_offset_m.unwrap_or(0.0)),
        )
    });
    out
}

/// Share of a tight grasp's (extent over the limit by the outline's error) perturbed cases that
/// count as holding: the true extent is as likely over the limit as under it.
const TIGHT_SHARE: f64 = 0.5;
/// Share of a grasp that holds only under a lighter mass or a higher μ than the conservative
/// check's: the torsion cases over the μ range count, but the positioning error is unchecked.
const PHYSICS_ONLY_SHARE: f64 = 0.5;
/// The raw share r of the planner's own cases in which a grasp holds (positioning × torsion
/// cases) maps to the predicted p_success = σ(A + B·logit r), r clamped to [0.005, 0.995]:
/// Platt scaling, fitted (least Brier score) on the generated tuning scenes of seed 11 (60 scenes,
/// 207 object trials), never on named objects or held-out seeds. The raw share is overconfident
/// (raw ≥ 0.9: 66 % judged successes), hence the flat slope.
const CALIBRATION_A: f64 = -0.7;
const CALIBRATION_B: f64 = 0.3;

/// The calibrated predicted p_success of a grasp whose raw holding share is `raw`.
pub fn predicted_p_success(raw: f64) -> f64 {
    let r = raw.clamp(0.005, 0.995);
    let z = CALIBRATION_A + CALIBRATION_B * (r / (1.0 - r)).ln();
    1.0 / (1.0 + (-z).exp())
}

/// How much an estimated extent may exceed the jaws' limit and still be tried (m) …
const WIDTH_TOLERANCE_M: f64 = 0.002;
/// … ranked from here (below every grasp that fits, ≥ 1; above those that pivot, ≤ −0.5).
const TIGHT_BASE: f64 = -0.45;

/// The mass the torsion checks assume: footprint area × height × the conservative density, at
/// most the conservative mass (which is all there is without a height).
fn assumed_mass(cfg: &GraspConfig, poly: &[P2], height: Option<f64>) -> f64 {
    match height {
        Some(h) if cfg.conservative_density_kg_m3 > 0.0 => {
            (geom::signed_area(poly).abs() * h.max(0.0) * cfg.conservative_density_kg_m3)
                .clamp(MIN_ASSUMED_MASS_KG, cfg.conservative_mass_kg)
        }
        _ => cfg.conservative_mass_kg,
    }
}

/// Lightest mass assumed (a thin sheet's estimated height may be near zero).
const MIN_ASSUMED_MASS_KG: f64 = 0.02;

/// Share of the cases in which the grip holds the lift torque (soft-finger limit, grasp-judge.md
/// §5.1 step 7): μ over the judge's range (0.25–0.5), the contact a line or, when the jaw is
/// turned by more than the edge tolerance (about half the time under 2° of yaw error), a vertex
/// of pad radius, and the centre of mass anywhere within its uncertainty of the estimated distance
/// from the contact line. A grasp far from the centroid of a heavy object holds in few of
/// them; the additive torsion margin alone let the positioning-error share outweigh it.
fn torsion_hold_share(e: &Eval, jaws: &Jaws, phys: &Physics) -> f64 {
    let w = phys.mass_kg * 9.81;
    let u = phys.com_uncertainty_m;
    // `com_distance_m` holds one uncertainty already (quality::evaluate's conservative distance)
    let d0 = (e.com_distance_m - u).max(0.0);
    let mut held = 0.0;
    let mut total = 0.0;
    for mu in [0.25, 0.3125, 0.375, 0.4375, 0.5] {
        for (r, weight) in [(e.r_eff_m, 0.55), (jaws.pad_radius_m, 0.45)] {
            for d in [-u, -0.5 * u, 0.0, 0.5 * u, u].map(|t| (d0 + t).abs()) {
                let n_req = w / (2.0 * mu) * (1.0 + (d / r.max(1e-4)).powi(2)).sqrt();
                total += weight;
                if n_req <= jaws.force_n {
                    held += weight;
                }
            }
        }
    }
    held / total
}

#[cfg(test)]
mod tests {
    use super::*;

    fn always(_: P2, _: f64) -> bool {
        true
    }

    fn block() -> Vec<P2> {
        geom::rect([0.0, 0.0], [1.0, 0.0], 0.05, 0.01) // 0.10 × 0.02
    }

    #[test]
    fn block_across_its_width_holds() {
        let poly = block();
        let scene = Scene {
            poly: &poly,
            com: [0.0, 0.0],
            height_m: Some(0.02),
            others: &[],
            in_view: &always,
        };
        let phys = Physics {
            mass_kg: 0.1,
            mu: 0.3,
            com_uncertainty_m: 0.0,
            contact_tolerance_m: 0.0009,
        };
        let e = evaluate(
            &scene,
            &Jaws::default(),
            &phys,
            [0.0, 0.001],
            std::f64::consts::FRAC_PI_2,
            None,
        );
        assert_eq!(e.outcome, Predicted::Success, "{e:?}");
        assert!((e.extent_m - 0.02).abs() < 1e-9);
        assert!((e.centre[1]).abs() < 1e-9, "re-centred: {:?}", e.centre);
        // along its length it is too wide
        let e = evaluate(&scene, &Jaws::default(), &phys, [0.0, 0.0], 0.0, None);
        assert_eq!(e.outcome, Predicted::TooWide);
        // far from the centre of mass of a heavy object: pivots
        let heavy = Physics {
            mass_kg: 0.4,
            ..phys
        };
        let e = evaluate(
            &scene,
            &Jaws::default(),
            &heavy,
            [0.04, 0.0],
            std::f64::consts::FRAC_PI_2,
            None,
        );
        assert_eq!(e.outcome, Predicted::Pivot, "{e:?}");
        // off the object
        let e = evaluate(
            &scene,
            &Jaws::default(),
            &phys,
            [0.09, 0.0],
            std::f64::consts::FRAC_PI_2,
            None,
        );
        assert_eq!(e.outcome, Predicted::Miss);
    }

    #[test]
    fn a_hair_on_the_estimated_edge_within_the_contact_tolerance_is_still_a_line_contact() {
        // a 0.10 × 0.04 box whose upper long edge carries a 0.8 mm bump, 1.5 mm wide: an
        // estimated outline's hair where the real edge is straight
        let poly: Vec<P2> = vec![
            [-0.05, -0.02],
            [0.05, -0.02],
            [0.05, 0.02],
            [0.0025, 0.02],
            [0.0025, 0.0208],
            [0.001, 0.0208],
            [0.001, 0.02],
            [-0.05, 0.02],
        ];
        let scene = Scene {
            poly: &poly,
            com: [0.0, 0.0],
            height_m: Some(0.03),
            others: &[],
            in_view: &always,
        };
        let phys = |tol: f64| Physics {
            mass_kg: 0.1,
            mu: 0.4,
            com_uncertainty_m: 0.0,
            contact_tolerance_m: tol,
        };
        let across = std::f64::consts::FRAC_PI_2;
        let e = evaluate(
            &scene,
            &Jaws::default(),
            &phys(0.0009),
            [0.0, 0.0],
            across,
            None,
        );
        assert!(e.contact_length_m > 0.019, "line contact: {e:?}");
        let e = evaluate(
            &scene,
            &Jaws::default(),
            &phys(0.0005),
            [0.0, 0.0],
            across,
            None,
        );
        assert!(e.contact_length_m < 0.002, "the bump alone touches: {e:?}");
        assert!((e.r_eff_m - Jaws::default().pad_radius_m).abs() < 1e-9);
    }

    #[test]
    fn neighbour_in_the_jaw_path_collides() {
        let poly = block();
        let others = vec![geom::rect([0.0, 0.025], [1.0, 0.0], 0.02, 0.004)];
        let scene = Scene {
            poly: &poly,
            com: [0.0, 0.0],
            height_m: Some(0.02),
            others: &others,
            in_view: &always,
        };
        let phys = Physics {
            mass_kg: 0.1,
            mu: 0.3,
            com_uncertainty_m: 0.0,
            contact_tolerance_m: 0.0009,
        };
        let e = evaluate(
            &scene,
            &Jaws::default(),
            &phys,
            [0.0, 0.0],
            std::f64::consts::FRAC_PI_2,
            None,
        );
        assert_eq!(e.outcome, Predicted::CollideNeighbour);
    }

    #[test]
    fn diamond_vertex_contacts_slip_in_yaw_when_off_axis() {
        // a rhombus squeezed along a direction that is not a symmetry axis
        let poly = vec![[0.0, -0.02], [0.012, 0.0], [0.0, 0.02], [-0.012, 0.0]];
        let scene = Scene {
            poly: &poly,
            com: [0.0, 0.0],
            height_m: Some(0.02),
            others: &[],
            in_view: &always,
        };
        let phys = Physics {
            mass_kg: 0.05,
            mu: 0.25,
            com_uncertainty_m: 0.0,
            contact_tolerance_m: 0.0009,
        };
        let e = evaluate(&scene, &Jaws::default(), &phys, [0.0, 0.0], 0.9, None);
        assert_eq!(e.outcome, Predicted::SlipYaw, "{e:?}");
    }
}

#[cfg(test)]
mod torsion_tests {
    use super::*;

    #[test]
    fn predicted_p_success_is_monotone_and_never_certain() {
        let mut last = 0.0;
        for k in 0..=100 {
            let p = predicted_p_success(k as f64 / 100.0);
            assert!(p > 0.0 && p < 1.0, "{p}");
            assert!(p >= last, "monotone at {k}: {p} < {last}");
            last = p;
        }
        assert!(predicted_p_success(1.0) > predicted_p_success(0.0) + 0.5);
    }

    fn eval_at(com_distance_m: f64, r_eff_m: f64) -> Eval {
        Eval {
            outcome: Predicted::Success,
            extent_m: 0.06,
            opening_m: 0.069,
            contact_length_m: 0.02,
            r_eff_m,
            antipodal_deg: 0.0,
            com_distance_m,
            n_required_n: 0.0,
            torsion_margin: 1.0,
            centre: [0.0, 0.0],
        }
    }

    #[test]
    fn a_heavy_object_held_far_from_its_centroid_holds_in_fewer_cases() {
        let jaws = Jaws::default();
        let heavy = Physics {
            mass_kg: 0.3,
            mu: 0.25,
            com_uncertainty_m: 0.005,
            contact_tolerance_m: 0.0009,
        };
        let near = torsion_hold_share(&eval_at(0.005, 0.02), &jaws, &heavy);
        let far = torsion_hold_share(&eval_at(0.045, 0.02), &jaws, &heavy);
        assert!(near > far + 0.2, "near {near} far {far}");
        // a light one holds wherever the contact is a line, and near the centre at a vertex too
        let light = Physics {
            mass_kg: 0.02,
            ..heavy
        };
        assert!(torsion_hold_share(&eval_at(0.005, 0.02), &jaws, &light) > 0.99);
        assert!(torsion_hold_share(&eval_at(0.045, 0.02), &jaws, &light) >= 0.55);
    }

    #[test]
    fn the_assumed_mass_follows_the_volume_up_to_the_conservative_mass() {
        let cfg = GraspConfig {
            conservative_mass_kg: 0.3,
            conservative_density_kg_m3: 2500.0,
            ..GraspConfig::default()
        };
        let pen = geom::rect([0.0, 0.0], [1.0, 0.0], 0.07, 0.0055); // 140 × 11 mm
        let m = assumed_mass(&cfg, &pen, Some(0.011));
        assert!((m - 0.0423).abs() < 0.001, "{m}");
        let brick = geom::rect([0.0, 0.0], [1.0, 0.0], 0.065, 0.031);
        assert_eq!(assumed_mass(&cfg, &brick, Some(0.085)), 0.3);
        assert_eq!(assumed_mass(&cfg, &pen, None), 0.3);
    }
}
