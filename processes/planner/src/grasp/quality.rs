//! The planner's own prediction of whether a parallel-jaw grasp holds, on the *estimated* table
//! polygon of an object (grasp-judge.md §5.1 steps 2–7, with the silhouette centroid as the centre
//! of mass and a conservative mass). The simulator's judge checks the true polygon; this is what the
//! `improved` method scores with.

use super::geom::{self, P2};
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
