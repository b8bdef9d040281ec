//! Small 2D geometry on table-frame polygons (metres): clipping, containment, intersection.

/// A 2D point or vector.
pub type P2 = [f64; 2];

pub fn sub(a: P2, b: P2) -> P2 {
    [a[0] - b[0], a[1] - b[1]]
}
pub fn add(a: P2, b: P2) -> P2 {
    [a[0] + b[0], a[1] + b[1]]
}
pub fn scale(a: P2, s: f64) -> P2 {
    [a[0] * s, a[1] * s]
}
pub fn dot(a: P2, b: P2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}
pub fn cross(a: P2, b: P2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}
pub fn norm(a: P2) -> f64 {
    a[0].hypot(a[1])
}
pub fn dist(a: P2, b: P2) -> f64 {
    norm(sub(a, b))
}
pub fn unit(angle: f64) -> P2 {
    [angle.cos(), angle.sin()]
}

/// Keeps the part of `poly` where `dot(n, p) <= c` (Sutherland–Hodgman, one half-plane).
pub fn clip_half_plane(poly: &[P2], n: P2, c: f64) -> Vec<P2> {
    let mut out = Vec::with_capacity(poly.len() + 4);
    if poly.is_empty() {
        return out;
    }
    let mut prev = poly[poly.len() - 1];
    let mut prev_in = dot(n, prev) <= c;
    for &cur in poly {
        let cur_in = dot(n, cur) <= c;
        if cur_in != prev_in {
            let dp = dot(n, prev) - c;
            let dc = dot(n, cur) - c;
            let t = dp / (dp - dc);
            out.push(add(prev, scale(sub(cur, prev), t)));
        }
        if cur_in {
            out.push(cur);
        }
        prev = cur;
        prev_in = cur_in;
    }
    out
}

/// Signed area (positive for counter-clockwise).
pub fn signed_area(poly: &[P2]) -> f64 {
    let n = poly.len();
    let mut a = 0.0;
    for i in 0..n {
        a += cross(poly[i], poly[(i + 1) % n]);
    }
    0.5 * a
}

/// Area centroid of a simple polygon (falls back to the vertex mean when degenerate).
pub fn centroid(poly: &[P2]) -> P2 {
    let n = poly.len();
    let a = signed_area(poly);
    if a.abs() < 1e-12 {
        let s = poly.iter().fold([0.0, 0.0], |s, p| add(s, *p));
        return scale(s, 1.0 / n.max(1) as f64);
    }
    let (mut cx, mut cy) = (0.0, 0.0);
    for i in 0..n {
        let p = poly[i];
        let q = poly[(i + 1) % n];
        let c = cross(p, q);
        cx += (p[0] + q[0]) * c;
        cy += (p[1] + q[1]) * c;
    }
    [cx / (6.0 * a), cy / (6.0 * a)]
}

/// Even-odd point-in-polygon test.
pub fn contains(poly: &[P2], p: P2) -> bool {
    let n = poly.len();
    let mut inside = false;
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

fn segments_cross(a: P2, b: P2, c: P2, d: P2) -> bool {
    let d1 = cross(sub(b, a), sub(c, a));
    let d2 = cross(sub(b, a), sub(d, a));
    let d3 = cross(sub(d, c), sub(a, c));
    let d4 = cross(sub(d, c), sub(b, c));
    (d1 > 0.0) != (d2 > 0.0) && (d3 > 0.0) != (d4 > 0.0)
}

/// Whether two simple polygons overlap (edges cross or one contains the other).
pub fn polygons_intersect(p: &[P2], q: &[P2]) -> bool {
    if p.is_empty() || q.is_empty() {
        return false;
    }
    let (pb, qb) = (bounds(p), bounds(q));
    if pb[2] < qb[0] || qb[2] < pb[0] || pb[3] < qb[1] || qb[3] < pb[1] {
        return false;
    }
    for i in 0..p.len() {
        let (a, b) = (p[i], p[(i + 1) % p.len()]);
        for j in 0..q.len() {
            if segments_cross(a, b, q[j], q[(j + 1) % q.len()]) {
                return true;
            }
        }
    }
    contains(q, p[0]) || contains(p, q[0])
}

/// [x_min, y_min, x_max, y_max].
pub fn bounds(p: &[P2]) -> [f64; 4] {
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for q in p {
        b[0] = b[0].min(q[0]);
        b[1] = b[1].min(q[1]);
        b[2] = b[2].max(q[0]);
        b[3] = b[3].max(q[1]);
    }
    b
}

/// A rectangle centred at `c` with half sizes `ha` along unit `a` and `hb` along its normal.
pub fn rect(c: P2, a: P2, ha: f64, hb: f64) -> Vec<P2> {
    let b = [-a[1], a[0]];
    [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .iter()
        .map(|&(sa, sb)| add(c, add(scale(a, sa * ha), scale(b, sb * hb))))
        .collect()
}

/// Distance from point `p` to the infinite line through `a` and `b`.
pub fn point_line_distance(p: P2, a: P2, b: P2) -> f64 {
    let d = sub(b, a);
    let l = norm(d);
    if l < 1e-12 {
        return dist(p, a);
    }
    cross(d, sub(p, a)).abs() / l
}

/// Convex hull (Andrew's monotone chain), counter-clockwise.
pub fn convex_hull(pts: &[P2]) -> Vec<P2> {
    let mut p: Vec<P2> = pts.to_vec();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let turn = |o: P2, a: P2, b: P2| cross(sub(a, o), sub(b, o));
    let mut hull: Vec<P2> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &P2>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while hull.len() >= start + 2
                && turn(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    hull
}

/// Area over convex-hull area (1 for a convex polygon; 0 when degenerate).
pub fn solidity(poly: &[P2]) -> f64 {
    let hull = signed_area(&convex_hull(poly)).abs();
    if hull > 0.0 {
        signed_area(poly).abs() / hull
    } else {
        0.0
    }
}

/// Angle wrapped to (−π/2, π/2] (a grasp axis and its reverse are the same grasp).
pub fn wrap_axis(a: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let mut x = a.rem_euclid(pi);
    if x > pi / 2.0 {
        x -= pi;
    }
    x
}

/// Mean distance of the points of a `w × h` rectangle from its centre (uniform pressure).
pub fn rect_mean_radius(w: f64, h: f64) -> f64 {
    const N: usize = 16;
    let mut s = 0.0;
    for i in 0..N {
        for j in 0..N {
            let x = ((i as f64 + 0.5) / N as f64 - 0.5) * w;
            let y = ((j as f64 + 0.5) / N as f64 - 0.5) * h;
            s += x.hypot(y);
        }
    }
    s / (N * N) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_square_to_strip() {
        let sq = vec![[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];
        let c = clip_half_plane(&sq, [0.0, 1.0], 0.5);
        let c = clip_half_plane(&c, [0.0, -1.0], 0.5);
        assert!((signed_area(&c) - 2.0).abs() < 1e-12);
        assert!(clip_half_plane(&sq, [1.0, 0.0], -2.0).is_empty());
    }

    #[test]
    fn centroid_and_contains() {
        let tri = vec![[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]];
        let c = centroid(&tri);
        assert!((c[0] - 1.0).abs() < 1e-12 && (c[1] - 1.0).abs() < 1e-12);
        assert!(contains(&tri, [0.5, 0.5]));
        assert!(!contains(&tri, [2.0, 2.0]));
    }

    #[test]
    fn polygon_intersection_cases() {
        let a = rect([0.0, 0.0], [1.0, 0.0], 1.0, 1.0);
        assert!(polygons_intersect(
            &a,
            &rect([1.5, 0.0], [1.0, 0.0], 1.0, 0.2)
        ));
        assert!(polygons_intersect(
            &a,
            &rect([0.0, 0.0], [1.0, 0.0], 0.1, 0.1)
        ));
        assert!(!polygons_intersect(
            &a,
            &rect([3.0, 0.0], [1.0, 0.0], 1.0, 1.0)
        ));
    }

    #[test]
    fn rect_radius_matches_judge_doc() {
        // grasp-judge.md §5.1 step 6: 20 × 20 mm → 7.7 mm, 20 × 5 mm → 5.3 mm
        assert!((rect_mean_radius(0.020, 0.020) - 0.0077).abs() < 0.0002);
        assert!((rect_mean_radius(0.020, 0.005) - 0.0053).abs() < 0.0002);
    }

    #[test]
    fn axis_wrap() {
        use std::f64::consts::PI;
        assert!((wrap_axis(PI) - 0.0).abs() < 1e-12);
        assert!((wrap_axis(0.75 * PI) + 0.25 * PI).abs() < 1e-12);
        assert!((wrap_axis(PI / 2.0) - PI / 2.0).abs() < 1e-12);
    }
}
