//! Planar geometry of the judge, in the grasp frame: `s` along the closing direction `a`, `t`
//! along the jaw (pad) direction `n = a` turned +90°, origin at the grasp centre.

/// A point in the grasp frame `[s, t]`.
pub type P2 = [f64; 2];

/// World (table) point → grasp frame.
pub fn to_local(p: [f64; 2], g: [f64; 2], yaw: f64) -> P2 {
    let (sn, cs) = yaw.sin_cos();
    let d = [p[0] - g[0], p[1] - g[1]];
    [cs * d[0] + sn * d[1], -sn * d[0] + cs * d[1]]
}

/// Grasp frame → world (table) point.
pub fn to_world(p: P2, g: [f64; 2], yaw: f64) -> [f64; 2] {
    let (sn, cs) = yaw.sin_cos();
    [g[0] + cs * p[0] - sn * p[1], g[1] + sn * p[0] + cs * p[1]]
}

/// Clips a ring (any simple polygon, either orientation) to the strip `|t| <= half_width`
/// (Sutherland–Hodgman against two half-planes; exact for the extents the judge takes).
pub fn clip_to_strip(ring: &[P2], half_width: f64) -> Vec<P2> {
    let a = clip_half_plane(ring, |p| half_width - p[1]);
    clip_half_plane(&a, |p| p[1] + half_width)
}

/// Keeps the part of `ring` where `f(p) >= 0` (f affine).
fn clip_half_plane(ring: &[P2], f: impl Fn(P2) -> f64) -> Vec<P2> {
    let n = ring.len();
    let mut out = Vec::with_capacity(n + 4);
    if n == 0 {
        return out;
    }
    for i in 0..n {
        let p = ring[i];
        let q = ring[(i + 1) % n];
        let fp = f(p);
        let fq = f(q);
        if fp >= 0.0 {
            out.push(p);
        }
        if (fp >= 0.0) != (fq >= 0.0) {
            let u = fp / (fp - fq);
            out.push([p[0] + u * (q[0] - p[0]), p[1] + u * (q[1] - p[1])]);
        }
    }
    out
}

/// Absolute area of a ring.
pub fn area(ring: &[P2]) -> f64 {
    let n = ring.len();
    let mut a = 0.0;
    for i in 0..n {
        let p = ring[i];
        let q = ring[(i + 1) % n];
        a += p[0] * q[1] - q[0] * p[1];
    }
    0.5 * a.abs()
}

/// One jaw's contact on the clipped polygon.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Contact point in the grasp frame (for an edge contact the middle of the overlap).
    pub point: P2,
    /// Length of the overlap between the jaw face and the touched edge (0 for a vertex).
    pub length_m: f64,
    /// For a jaw-face end on an edge of the object that is not parallel to the face (the strip
    /// boundary cuts the edge: the finger's corner touches the object's side), the angle between
    /// that edge and the jaw face; the contact normal is the edge's (grasp-judge.md §5.1 step 4).
    /// `None` for a vertex or an edge contact.
    pub jaw_end_incline_rad: Option<f64>,
}

/// The contact of the jaw that closes towards +s (`from_min = true`, it touches the points of
/// smallest s) or towards −s. `tol_angle` is the angle within which an edge counts as parallel to
/// the jaw face; `tol_s` the depth within which such edges must lie.
pub fn contact(clipped: &[P2], from_min: bool, tol_angle: f64, tol_s: f64) -> Option<Contact> {
    let n = clipped.len();
    if n == 0 {
        return None;
    }
    let sgn = if from_min { 1.0 } else { -1.0 };
    // Work with s' = sgn * s so the jaw always touches the minimum.
    let sv = |p: P2| sgn * p[0];
    let (mut i_ext, mut s_ext) = (0usize, f64::INFINITY);
    for (i, &p) in clipped.iter().enumerate() {
        if sv(p) < s_ext {
            s_ext = sv(p);
            i_ext = i;
        }
    }
    let mut t_lo = clipped[i_ext][1];
    let mut t_hi = t_lo;
    let tan_tol = tol_angle.tan();
    for i in 0..n {
        let p = clipped[i];
        let q = clipped[(i + 1) % n];
        if sv(p) > s_ext + tol_s || sv(q) > s_ext + tol_s {
            continue;
        }
        let dt = (q[1] - p[1]).abs();
        let ds = (q[0] - p[0]).abs();
        if dt <= 1e-12 || ds > dt * tan_tol {
            continue;
        }
        t_lo = t_lo.min(p[1]).min(q[1]);
        t_hi = t_hi.max(p[1]).max(q[1]);
    }
    let length_m = t_hi - t_lo;
    Some(Contact {
        point: [sgn * s_ext, 0.5 * (t_lo + t_hi)],
        length_m,
        jaw_end_incline_rad: if length_m > 0.0 {
            None
        } else {
            jaw_end_incline(clipped, i_ext)
        },
    })
}

/// When vertex `i` of the clipped polygon is where the strip boundary cuts an edge of the
/// object (one neighbouring edge runs along the boundary `t = ±half width`, the other is the
/// object's), the angle between the object's edge and the jaw face (the t axis).
fn jaw_end_incline(clipped: &[P2], i: usize) -> Option<f64> {
    let n = clipped.len();
    let p = clipped[i];
    let prev = clipped[(i + n - 1) % n];
    let next = clipped[(i + 1) % n];
    let along_boundary = |q: P2| (q[1] - p[1]).abs() <= 1e-12 && (q[0] - p[0]).abs() > 1e-12;
    let other = if along_boundary(prev) {
        next
    } else if along_boundary(next) {
        prev
    } else {
        return None;
    };
    let (ds, dt) = ((other[0] - p[0]).abs(), (other[1] - p[1]).abs());
    if ds <= 1e-15 && dt <= 1e-15 {
        return None;
    }
    Some(ds.atan2(dt))
}

/// Mean distance from the centre of a uniform `a × b` rectangle to its points (the effective
/// torsional radius of a uniform-pressure patch). Closed form: four quadrants of `a/2 × b/2`
/// seen from their common corner.
pub fn rect_mean_distance(a: f64, b: f64) -> f64 {
    let (x, y) = (0.5 * a.abs(), 0.5 * b.abs());
    let (x, y) = if x >= y { (x, y) } else { (y, x) };
    if x <= 0.0 {
        return 0.0;
    }
    if y <= 1e-12 * x {
        // Line contact: mean distance from the middle of a segment of length a is a/4.
        return 0.5 * x;
    }
    let d = (x * x + y * y).sqrt();
    (d + x * x / (2.0 * y) * ((y + d) / x).ln() + y * y / (2.0 * x) * ((x + d) / y).ln()) / 3.0
}

/// Distance from a point to a segment.
pub fn point_segment_distance(p: P2, a: P2, b: P2) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1];
    let u = if l2 <= 0.0 {
        0.0
    } else {
        (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / l2).clamp(0.0, 1.0)
    };
    let c = [a[0] + u * ab[0], a[1] + u * ab[1]];
    ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt()
}

fn cross(o: P2, a: P2, b: P2) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Whether two closed segments intersect.
pub fn segments_intersect(p1: P2, p2: P2, q1: P2, q2: P2) -> bool {
    let d1 = cross(q1, q2, p1);
    let d2 = cross(q1, q2, p2);
    let d3 = cross(p1, p2, q1);
    let d4 = cross(p1, p2, q2);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |a: P2, b: P2, p: P2, d: f64| {
        d == 0.0
            && p[0] >= a[0].min(b[0])
            && p[0] <= a[0].max(b[0])
            && p[1] >= a[1].min(b[1])
            && p[1] <= a[1].max(b[1])
    };
    on(q1, q2, p1, d1) || on(q1, q2, p2, d2) || on(p1, p2, q1, d3) || on(p1, p2, q2, d4)
}

fn segment_distance(p1: P2, p2: P2, q1: P2, q2: P2) -> f64 {
    if segments_intersect(p1, p2, q1, q2) {
        return 0.0;
    }
    point_segment_distance(p1, q1, q2)
        .min(point_segment_distance(p2, q1, q2))
        .min(point_segment_distance(q1, p1, p2))
        .min(point_segment_distance(q2, p1, p2))
}

/// Even–odd point-in-ring test.
pub fn point_in_ring(p: P2, ring: &[P2]) -> bool {
    let n = ring.len();
    let mut inside = false;
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (ring[i], ring[j]);
        if (a[1] > p[1]) != (b[1] > p[1])
            && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0]
        {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// An axis-aligned rectangle in the grasp frame: `[s0, s1] × [t0, t1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Lower s.
    pub s0: f64,
    /// Upper s.
    pub s1: f64,
    /// Lower t.
    pub t0: f64,
    /// Upper t.
    pub t1: f64,
}

impl Rect {
    /// Corners, counter-clockwise.
    pub fn corners(&self) -> [P2; 4] {
        [
            [self.s0, self.t0],
            [self.s1, self.t0],
            [self.s1, self.t1],
            [self.s0, self.t1],
        ]
    }

    fn contains(&self, p: P2) -> bool {
        p[0] >= self.s0 && p[0] <= self.s1 && p[1] >= self.t0 && p[1] <= self.t1
    }

    /// Distance between the rectangle and the polygon `ring` (0 when they overlap).
    pub fn distance_to_ring(&self, ring: &[P2]) -> f64 {
        self.distance_to_ring_capped(ring, f64::INFINITY)
    }

    /// As [`Rect::distance_to_ring`], exact below `cap`; any distance of at least `cap` is
    /// returned as `cap` (edges farther than `cap` are skipped, which keeps big silhouettes cheap).
    pub fn distance_to_ring_capped(&self, ring: &[P2], cap: f64) -> f64 {
        if ring.is_empty() {
            return f64::INFINITY;
        }
        if ring.iter().any(|&p| self.contains(p)) {
            return 0.0;
        }
        let c = self.corners();
        if c.iter().any(|&p| point_in_ring(p, ring)) {
            return 0.0;
        }
        let n = ring.len();
        let mut best = cap;
        for i in 0..n {
            let (p, q) = (ring[i], ring[(i + 1) % n]);
            // Skip edges whose bounding box is at least `best` away from the rectangle.
            let gx = (p[0].min(q[0]) - self.s1)
                .max(self.s0 - p[0].max(q[0]))
                .max(0.0);
            let gy = (p[1].min(q[1]) - self.t1)
                .max(self.t0 - p[1].max(q[1]))
                .max(0.0);
            if gx >= best || gy >= best || gx * gx + gy * gy >= best * best {
                continue;
            }
            for k in 0..4 {
                best = best.min(segment_distance(p, q, c[k], c[(k + 1) % 4]));
                if best == 0.0 {
                    return 0.0;
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_distance_matches_the_documented_values() {
        // grasp-judge.md §5.1 step 6: 20×5 mm 5.3 mm, 20×10 mm 5.9 mm, 20×20 mm 7.7 mm,
        // a square of side s 0.383 s, a line L/4.
        assert!((rect_mean_distance(0.020, 0.005) - 0.0053).abs() < 0.00005);
        assert!((rect_mean_distance(0.020, 0.010) - 0.0059).abs() < 0.00005);
        assert!((rect_mean_distance(0.020, 0.020) - 0.0077).abs() < 0.00005);
        assert!((rect_mean_distance(1.0, 1.0) - 0.3826).abs() < 0.0005);
        assert!((rect_mean_distance(0.02, 0.0) - 0.005).abs() < 1e-12);
        assert!((rect_mean_distance(0.02, 1e-9) - 0.005).abs() < 1e-6);
        // Symmetric in its arguments.
        assert!((rect_mean_distance(0.01, 0.03) - rect_mean_distance(0.03, 0.01)).abs() < 1e-15);
    }

    #[test]
    fn mean_distance_agrees_with_numeric_integration() {
        for (a, b) in [(0.02, 0.003), (0.015, 0.012), (0.004, 0.02)] {
            let n = 400;
            let mut sum = 0.0;
            for i in 0..n {
                for j in 0..n {
                    let x = (i as f64 + 0.5) / n as f64 * a - a / 2.0;
                    let y = (j as f64 + 0.5) / n as f64 * b - b / 2.0;
                    sum += (x * x + y * y).sqrt();
                }
            }
            let num = sum / (n * n) as f64;
            assert!(
                (rect_mean_distance(a, b) - num).abs() < 1e-6 * 1e3 * num,
                "{a} {b}"
            );
        }
    }

    #[test]
    fn strip_clip_of_a_box() {
        let sq = [[-0.05, -0.05], [0.05, -0.05], [0.05, 0.05], [-0.05, 0.05]];
        let c = clip_to_strip(&sq, 0.01);
        assert!((area(&c) - 0.1 * 0.02).abs() < 1e-12);
        assert!(c.iter().all(|p| p[1].abs() <= 0.01 + 1e-12));
        // Disjoint strip.
        let far: Vec<P2> = sq.iter().map(|p| [p[0], p[1] + 1.0]).collect();
        assert!(area(&clip_to_strip(&far, 0.01)) < 1e-15);
    }

    #[test]
    fn contacts_edge_vertex_and_jaw_end() {
        // Box 40 (s) × 30 (t) mm: both jaws touch edges; the strip (20 mm) bounds the overlap.
        let b = [
            [-0.02, -0.015],
            [0.02, -0.015],
            [0.02, 0.015],
            [-0.02, 0.015],
        ];
        let c = clip_to_strip(&b, 0.01);
        let lo = contact(&c, true, 0.026, 0.0006).unwrap();
        let hi = contact(&c, false, 0.026, 0.0006).unwrap();
        assert!((lo.point[0] + 0.02).abs() < 1e-12 && (hi.point[0] - 0.02).abs() < 1e-12);
        assert!((lo.length_m - 0.02).abs() < 1e-12 && (hi.length_m - 0.02).abs() < 1e-12);
        // Diamond: vertex contacts.
        let d = [[-0.02, 0.0], [0.0, -0.02], [0.02, 0.0], [0.0, 0.02]];
        let c = clip_to_strip(&d, 0.01);
        let lo = contact(&c, true, 0.026, 0.0006).unwrap();
        assert_eq!(lo.length_m, 0.0);
        assert!((lo.point[0] + 0.02).abs() < 1e-12 && lo.point[1].abs() < 1e-12);
        // A slanted edge (10°) crossing the strip: the jaw-face end touches it.
        let k = (10f64).to_radians().tan();
        let w = [
            [-0.02 - 0.03 * k, -0.03],
            [0.02, -0.03],
            [0.02, 0.03],
            [-0.02 + 0.03 * k, 0.03],
        ];
        let c = clip_to_strip(&w, 0.01);
        let lo = contact(&c, true, 0.026, 0.0006).unwrap();
        assert_eq!(lo.length_m, 0.0);
        assert!((lo.point[1] + 0.01).abs() < 1e-9, "{lo:?}");
    }

    #[test]
    fn a_fine_circle_gives_a_short_contact() {
        let r = 0.02;
        let ring: Vec<P2> = (0..180)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 180.0;
                [r * a.cos(), r * a.sin()]
            })
            .collect();
        let c = clip_to_strip(&ring, 0.01);
        let lo = contact(&c, true, 0.026, 0.02 * 0.026f64.tan()).unwrap();
        assert!(lo.length_m < 0.002, "{lo:?}");
    }

    #[test]
    fn rect_distance() {
        let r = Rect {
            s0: 0.0,
            s1: 0.01,
            t0: -0.01,
            t1: 0.01,
        };
        let sq = [[0.02, -0.005], [0.03, -0.005], [0.03, 0.005], [0.02, 0.005]];
        assert!((r.distance_to_ring(&sq) - 0.01).abs() < 1e-12);
        let big = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];
        assert_eq!(r.distance_to_ring(&big), 0.0);
        let crossing = [[0.005, -1.0], [0.006, -1.0], [0.006, 1.0], [0.005, 1.0]];
        assert_eq!(r.distance_to_ring(&crossing), 0.0);
        // Capped: exact below the cap, the cap above it.
        assert!((r.distance_to_ring_capped(&sq, 0.02) - 0.01).abs() < 1e-12);
        assert_eq!(r.distance_to_ring_capped(&sq, 0.005), 0.005);
    }
}
