//! Stage `candidates`: the Hough segments of every object's contour (both thesis parameter sets
//! united, image-border segments dropped) and their parallel pairs projected at the object's
//! height, shared by both methods; then each method's candidate grasps. `thesis` keeps the pairs
//! within the jaw opening with an overlap longer than the jaw; `improved` takes the pairs that
//! bound the object's interior (at their midpoint and nearest the centroid), antipodal pairs on
//! the footprint's outline and axes through the centroid, for the `quality` stage to score.

use super::geom::{self, P2};
use super::object::ObjectRecord;
use super::plan::{Candidate, Score};
use super::quality::Jaws;
use super::segments::{self, Pair};
use crate::vision::camera::Camera;
use rt_config::GraspConfig;

/// Hough segments of every record (image-border segments dropped).
pub fn segments(
    cfg: &GraspConfig,
    recs: &mut [ObjectRecord],
    (w, h): (f64, f64),
) -> opencv::Result<()> {
    let margin = cfg.border_margin_px;
    for r in recs.iter_mut() {
        r.segments = segments::object_segments(&r.model, cfg)?
            .into_iter()
            .filter(|s| !segments::on_border(s, w, h, margin))
            .collect();
    }
    Ok(())
}

/// Pairs of parallel segments of every record, projected at its height (the table without one).
pub fn pairs(cfg: &GraspConfig, cam: &Camera, recs: &mut [ObjectRecord]) {
    for r in recs.iter_mut() {
        let z = r.height.m.unwrap_or(0.0);
        r.pairs = segments::pairs(&r.segments, cfg, cam, z);
    }
}

/// The thesis method's candidates of one object, best (longest overlap) first, at most `top_k`,
/// the number considered, and the reason when there is none.
pub fn thesis(
    r: &ObjectRecord,
    cfg: &GraspConfig,
    jaws: &Jaws,
) -> (Vec<Candidate>, usize, Option<String>) {
    let mut cands: Vec<Candidate> = r
        .pairs
        .iter()
        .filter(|p| {
            p.distance_m < jaws.max_opening_m
                && p.distance_m > cfg.min_pair_distance_m
                && p.overlap_m > jaws.pad_width_m
        })
        .map(|p| pair_candidate(p, "hough_pair", p.mid_table, jaws, p.overlap_m))
        .collect();
    let considered = cands.len();
    cands.sort_by(|a, b| b.score.total.total_cmp(&a.score.total));
    cands.truncate(cfg.top_k as usize);
    let reason = cands.is_empty().then(|| {
        if r.pairs.is_empty() {
            "no pair of parallel straight edges".to_string()
        } else {
            "no parallel pair within the jaw opening with an overlap longer than the jaw".into()
        }
    });
    (cands, considered, reason)
}

/// A candidate grasp before scoring: where, along which direction, and where it came from.
#[derive(Debug, Clone, Copy)]
pub struct Raw {
    pub source: &'static str,
    /// Index into the record's pairs.
    pub pair: Option<usize>,
    pub centre: P2,
    pub yaw: f64,
    /// Share of the pair's interior inside the footprint.
    pub interior: Option<f64>,
}

/// The improved method's candidates of an object with footprint `poly` and centre-of-mass
/// estimate `com`.
pub fn improved(poly: &[P2], com: P2, pairs: &[Pair], cfg: &GraspConfig, jaws: &Jaws) -> Vec<Raw> {
    let mut raws: Vec<Raw> = Vec::new();
    // 1. Hough pairs that bound the object's interior, at their midpoint and nearest the centroid
    for (k, p) in pairs.iter().enumerate() {
        if p.distance_m <= cfg.min_pair_distance_m || p.distance_m >= jaws.max_opening_m {
            continue;
        }
        let inter = interior_fraction(p, poly);
        if inter < 0.9 {
            continue;
        }
        raws.push(Raw {
            source: "hough_pair",
            pair: Some(k),
            centre: p.mid_table,
            yaw: p.yaw_rad,
            interior: Some(inter),
        });
        let e = geom::sub(p.common_table[1], p.common_table[0]);
        let l = geom::norm(e);
        let eu = geom::scale(e, 1.0 / l);
        let half = jaws.pad_width_m / 2.0;
        if l > 2.0 * half {
            let t = geom::dot(geom::sub(com, p.common_table[0]), eu).clamp(half, l - half);
            let c = geom::add(p.common_table[0], geom::scale(eu, t));
            if geom::dist(c, p.mid_table) > 0.002 {
                raws.push(Raw {
                    source: "hough_pair_at_centroid",
                    pair: Some(k),
                    centre: c,
                    yaw: p.yaw_rad,
                    interior: Some(inter),
                });
            }
        }
    }
    // 2. antipodal pairs from contour normals (Dex-Net style sampler on the footprint)
    antipodal(poly, jaws.friction_mu, &mut raws);
    // 3. axes through the centroid
    for k in 0..30 {
        raws.push(Raw {
            source: "centroid_axis",
            pair: None,
            centre: com,
            yaw: geom::wrap_axis(k as f64 * std::f64::consts::PI / 30.0),
            interior: None,
        });
    }
    raws
}

pub(crate) fn pair_candidate(
    p: &Pair,
    source: &'static str,
    centre: P2,
    jaws: &Jaws,
    total: f64,
) -> Candidate {
    Candidate {
        source,
        segments_px: Some([p.a.as_array(), p.b.as_array()]),
        common_px: Some(p.common_px),
        midpoint_px: p.midpoint_px,
        x_m: centre[0],
        y_m: centre[1],
        yaw_rad: p.yaw_rad,
        // the thesis opens the jaws fully before the descent
        opening_m: jaws.max_opening_m,
        overlap_m: p.overlap_m,
        distance_m: p.distance_m,
        p_success: None,
        score: Score {
            total,
            predicted: None,
            eval: None,
            robust_pass: None,
            torsion_hold: None,
            interior_frac: None,
            centroid_offset_m: None,
        },
    }
}

/// Share of sample points between the two edges of a pair that lie inside the footprint.
fn interior_fraction(p: &Pair, poly: &[P2]) -> f64 {
    let mut n = 0;
    let mut inside = 0;
    for k in 0..5 {
        let f = (k as f64 + 0.5) / 5.0;
        let a = geom::add(
            p.a_table[0],
            geom::scale(geom::sub(p.a_table[1], p.a_table[0]), f),
        );
        let b = geom::add(
            p.b_table[0],
            geom::scale(geom::sub(p.b_table[1], p.b_table[0]), f),
        );
        for j in 1..8 {
            let g = j as f64 / 8.0;
            let q = geom::add(a, geom::scale(geom::sub(b, a), g));
            n += 1;
            if geom::contains(poly, q) {
                inside += 1;
            }
        }
    }
    inside as f64 / n as f64
}

/// Antipodal contact pairs from the footprint's edge normals: from points spaced along the
/// outline, a ray into the object along the inward normal; the exit point's normal must be inside
/// the friction cone of the ray.
fn antipodal(poly: &[P2], mu: f64, out: &mut Vec<Raw>) {
    let n = poly.len();
    if n < 3 {
        return;
    }
    let perim: f64 = (0..n).map(|i| geom::dist(poly[i], poly[(i + 1) % n])).sum();
    let step = (perim / 120.0).max(0.002);
    let cos_cone = mu.atan().cos();
    let normal = |i: usize| {
        let d = geom::sub(poly[(i + 1) % n], poly[i]);
        let l = geom::norm(d).max(1e-12);
        [d[1] / l, -d[0] / l] // outward for CCW
    };
    let mut acc = 0.0;
    for i in 0..n {
        let p0 = poly[i];
        let p1 = poly[(i + 1) % n];
        let el = geom::dist(p0, p1);
        let nrm = normal(i);
        // smoothed normal over the neighbouring edges, weighted by length
        let prev = (i + n - 1) % n;
        let next = (i + 1) % n;
        let wsum = |k: usize| geom::scale(normal(k), geom::dist(poly[k], poly[(k + 1) % n]));
        let sm = geom::add(
            geom::add(wsum(prev), wsum(next)),
            geom::scale(nrm, 2.0 * el),
        );
        let sm = geom::scale(sm, 1.0 / geom::norm(sm).max(1e-12));
        let mut s = step - acc;
        while s < el {
            let p = geom::add(p0, geom::scale(geom::sub(p1, p0), s / el));
            if let Some((q, nq)) = ray_exit(poly, i, p, geom::scale(sm, -1.0), &normal) {
                let d = geom::sub(q, p);
                let l = geom::norm(d);
                if l > 0.002 && geom::dot(d, nq) / l >= cos_cone {
                    let a = geom::scale(d, 1.0 / l);
                    out.push(Raw {
                        source: "antipodal",
                        pair: None,
                        centre: geom::scale(geom::add(p, q), 0.5),
                        yaw: a[1].atan2(a[0]),
                        interior: None,
                    });
                }
            }
            s += step;
        }
        acc = el - (s - step);
    }
}

/// The farthest crossing of the ray p + t·d (t > 0) with the polygon boundary is where the jaw
/// would touch from the other side; returns it and its edge's outward normal.
fn ray_exit(
    poly: &[P2],
    own: usize,
    p: P2,
    d: P2,
    normal: &dyn Fn(usize) -> P2,
) -> Option<(P2, P2)> {
    let n = poly.len();
    let mut best: Option<(f64, usize)> = None;
    for j in 0..n {
        if j == own {
            continue;
        }
        let a = poly[j];
        let b = poly[(j + 1) % n];
        let e = geom::sub(b, a);
        let den = geom::cross(d, e);
        if den.abs() < 1e-15 {
            continue;
        }
        let ap = geom::sub(a, p);
        let t = geom::cross(ap, e) / den;
        let u = geom::cross(ap, d) / den;
        if t > 1e-4 && (0.0..=1.0).contains(&u) && best.is_none_or(|(bt, _)| t > bt) {
            best = Some((t, j));
        }
    }
    best.map(|(t, j)| (geom::add(p, geom::scale(d, t)), normal(j)))
}
