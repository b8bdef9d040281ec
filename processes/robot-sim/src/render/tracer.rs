//! Ray casting against extruded objects (prisms `region × [0, h]` in each object's frame, placed by
//! any rigid pose) and the table plane z = 0. Everything here works in the table frame.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::scene::{Object, Scene};

/// One edge of an object's outline with its outward normal (object frame).
#[derive(Debug, Clone, Copy)]
struct Edge {
    a: [f64; 2],
    b: [f64; 2],
    n: [f64; 2],
    ymin: f64,
    ymax: f64,
}

/// An object prepared for fast intersection.
#[derive(Debug, Clone)]
pub struct Prism {
    pub index: usize,
    pub height_m: f64,
    /// table ← object
    pub pose: Isometry3<f64>,
    /// object ← table
    pub inv: Isometry3<f64>,
    edges: Vec<Edge>,
    /// band index over object-frame y: edge ids per band
    bands: Vec<Vec<u32>>,
    y0: f64,
    band_h: f64,
    /// table-frame AABB of the prism: min, max
    pub aabb_min: [f64; 3],
    pub aabb_max: [f64; 3],
}

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    Table,
    Top,
    Bottom,
    Wall,
}

/// [`Hit::object`] of the tray's floor (the table is `usize::MAX`).
pub const TRAY_OBJECT: usize = usize::MAX - 1;

#[derive(Debug, Clone, Copy)]
pub struct Hit {
    pub t: f64,
    /// prism index in [`Tracer::prisms`] (== object index), [`TRAY_OBJECT`] for the tray floor
    /// or `usize::MAX` for the table
    pub object: usize,
    pub surface: Surface,
    /// table-frame point and unit normal
    pub p: [f64; 3],
    pub n: [f64; 3],
    /// object-frame point (texture coordinates)
    pub q: [f64; 3],
}

impl Prism {
    pub fn new(index: usize, o: &Object) -> Prism {
        Prism::extruded(
            index,
            o.table_from_object(),
            &o.outer_obj_m,
            &o.holes_obj_m,
            o.height_m,
        )
    }

    /// The prism `outer − holes × [0, height_m]` placed at `pose` (table ← prism frame).
    pub fn extruded(
        index: usize,
        pose: Isometry3<f64>,
        outer: &[[f64; 2]],
        holes: &[Vec<[f64; 2]>],
        height_m: f64,
    ) -> Prism {
        let inv = pose.inverse();
        let mut edges = Vec::new();
        let mut push_ring = |r: &[[f64; 2]]| {
            let n = r.len();
            for i in 0..n {
                let a = r[i];
                let b = r[(i + 1) % n];
                let d = [b[0] - a[0], b[1] - a[1]];
                let l = (d[0] * d[0] + d[1] * d[1]).sqrt();
                if l < 1e-12 {
                    continue;
                }
                edges.push(Edge {
                    a,
                    b,
                    n: [d[1] / l, -d[0] / l],
                    ymin: a[1].min(b[1]),
                    ymax: a[1].max(b[1]),
                });
            }
        };
        push_ring(outer);
        for h in holes {
            push_ring(h);
        }
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut xlo, mut xhi) = (f64::INFINITY, f64::NEG_INFINITY);
        for e in &edges {
            lo = lo.min(e.ymin);
            hi = hi.max(e.ymax);
            xlo = xlo.min(e.a[0]);
            xhi = xhi.max(e.a[0]);
        }
        let nb = (edges.len() / 3).clamp(1, 256);
        let band_h = ((hi - lo) / nb as f64).max(1e-9);
        let mut bands = vec![Vec::new(); nb];
        for (i, e) in edges.iter().enumerate() {
            let b0 = (((e.ymin - lo) / band_h).floor() as isize).clamp(0, nb as isize - 1) as usize;
            let b1 = (((e.ymax - lo) / band_h).floor() as isize).clamp(0, nb as isize - 1) as usize;
            for b in &mut bands[b0..=b1] {
                b.push(i as u32);
            }
        }
        let h = height_m;
        let mut mn = [f64::INFINITY; 3];
        let mut mx = [f64::NEG_INFINITY; 3];
        for &x in &[xlo, xhi] {
            for &y in &[lo, hi] {
                for &z in &[0.0, h] {
                    let p = pose * Point3::new(x, y, z);
                    for k in 0..3 {
                        mn[k] = mn[k].min(p[k]);
                        mx[k] = mx[k].max(p[k]);
                    }
                }
            }
        }
        Prism {
            index,
            height_m: h,
            pose,
            inv,
            edges,
            bands,
            y0: lo,
            band_h,
            aabb_min: mn,
            aabb_max: mx,
        }
    }

    fn band_of(&self, y: f64) -> usize {
        (((y - self.y0) / self.band_h).floor() as isize).clamp(0, self.bands.len() as isize - 1)
            as usize
    }

    /// Even-odd inside test in the object frame.
    pub fn inside(&self, p: [f64; 2]) -> bool {
        if p[1] < self.y0 || p[1] > self.y0 + self.band_h * self.bands.len() as f64 {
            return false;
        }
        let mut inside = false;
        for &i in &self.bands[self.band_of(p[1])] {
            let e = &self.edges[i as usize];
            if (e.a[1] > p[1]) != (e.b[1] > p[1]) {
                let x = e.a[0] + (p[1] - e.a[1]) * (e.b[0] - e.a[0]) / (e.b[1] - e.a[1]);
                if p[0] < x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// Smallest s in [0, 1] where segment a→b crosses an edge; returns (s, edge id).
    fn first_crossing(&self, a: [f64; 2], b: [f64; 2]) -> Option<(f64, usize)> {
        let ylo = a[1].min(b[1]);
        let yhi = a[1].max(b[1]);
        let top = self.y0 + self.band_h * self.bands.len() as f64;
        if yhi < self.y0 || ylo > top {
            return None;
        }
        let b0 = self.band_of(ylo);
        let b1 = self.band_of(yhi);
        let r = [b[0] - a[0], b[1] - a[1]];
        let mut best: Option<(f64, usize)> = None;
        for band in &self.bands[b0..=b1] {
            for &i in band {
                let e = &self.edges[i as usize];
                if e.ymax < ylo || e.ymin > yhi {
                    continue;
                }
                let s = [e.b[0] - e.a[0], e.b[1] - e.a[1]];
                let den = r[0] * s[1] - r[1] * s[0];
                if den.abs() < 1e-20 {
                    continue;
                }
                let w = [e.a[0] - a[0], e.a[1] - a[1]];
                let t = (w[0] * s[1] - w[1] * s[0]) / den;
                let u = (w[0] * r[1] - w[1] * r[0]) / den;
                if (0.0..=1.0).contains(&t)
                    && (0.0..=1.0).contains(&u)
                    && best.is_none_or(|(bt, _)| t < bt)
                {
                    best = Some((t, i as usize));
                }
            }
        }
        best
    }

    /// Quick reject: does the table-frame ray (o, inverse direction) meet the AABB before `tmax`?
    #[inline]
    fn aabb_hit(&self, o: &[f64; 3], inv_d: &[f64; 3], tmax: f64) -> bool {
        let mut t0: f64 = 0.0;
        let mut t1 = tmax;
        for k in 0..3 {
            let ta = (self.aabb_min[k] - o[k]) * inv_d[k];
            let tb = (self.aabb_max[k] - o[k]) * inv_d[k];
            let (lo, hi) = if ta < tb { (ta, tb) } else { (tb, ta) };
            t0 = t0.max(lo);
            t1 = t1.min(hi);
            if t0 > t1 {
                return false;
            }
        }
        true
    }

    /// First intersection of the table-frame ray o + t d (t in (tmin, tmax)).
    pub fn intersect(
        &self,
        o: &[f64; 3],
        d: &[f64; 3],
        inv_d: &[f64; 3],
        tmax: f64,
    ) -> Option<Hit> {
        if !self.aabb_hit(o, inv_d, tmax) {
            return None;
        }
        let ol = self.inv * Point3::new(o[0], o[1], o[2]);
        let dl = self.inv * Vector3::new(d[0], d[1], d[2]);
        let h = self.height_m;
        let (t_in, t_out, cap_in) = if dl.z.abs() < 1e-15 {
            if ol.z < 0.0 || ol.z > h {
                return None;
            }
            (1e-9, tmax, None)
        } else {
            let ta = (0.0 - ol.z) / dl.z;
            let tb = (h - ol.z) / dl.z;
            if ta < tb {
                (ta, tb, Some(Surface::Bottom))
            } else {
                (tb, ta, Some(Surface::Top))
            }
        };
        let t_in_c = t_in.max(1e-9);
        let t_out_c = t_out.min(tmax);
        if t_out_c <= t_in_c {
            return None;
        }
        let a = [ol.x + t_in_c * dl.x, ol.y + t_in_c * dl.y];
        if let Some(surface) = cap_in.filter(|_| t_in >= 1e-9 && self.inside(a)) {
            let nl = if surface == Surface::Top {
                Vector3::z()
            } else {
                -Vector3::z()
            };
            return Some(self.make_hit(o, d, t_in, surface, nl));
        }
        let b = [ol.x + t_out_c * dl.x, ol.y + t_out_c * dl.y];
        let (s, ei) = self.first_crossing(a, b)?;
        let t = t_in_c + s * (t_out_c - t_in_c);
        let e = &self.edges[ei];
        let nl = Vector3::new(e.n[0], e.n[1], 0.0);
        Some(self.make_hit(o, d, t, Surface::Wall, nl))
    }

    fn make_hit(
        &self,
        o: &[f64; 3],
        d: &[f64; 3],
        t: f64,
        surface: Surface,
        nl: Vector3<f64>,
    ) -> Hit {
        let p = [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
        let q = self.inv * Point3::new(p[0], p[1], p[2]);
        let n = self.pose * nl;
        Hit {
            t,
            object: self.index,
            surface,
            p,
            n: [n.x, n.y, n.z],
            q: [q.x, q.y, q.z],
        }
    }

    /// Whether the table-frame segment p → p + s·d, s in [0, 1], passes through the prism.
    pub fn blocks_segment(&self, p: &[f64; 3], d: &[f64; 3], inv_d: &[f64; 3]) -> bool {
        if !self.aabb_hit(p, inv_d, 1.0) {
            return false;
        }
        let ol = self.inv * Point3::new(p[0], p[1], p[2]);
        let dl = self.inv * Vector3::new(d[0], d[1], d[2]);
        let h = self.height_m;
        let (s0, s1) = if dl.z.abs() < 1e-15 {
            if ol.z < 0.0 || ol.z > h {
                return false;
            }
            (0.0, 1.0)
        } else {
            let ta = (0.0 - ol.z) / dl.z;
            let tb = (h - ol.z) / dl.z;
            (ta.min(tb).max(0.0), ta.max(tb).min(1.0))
        };
        if s1 <= s0 {
            return false;
        }
        let a = [ol.x + s0 * dl.x, ol.y + s0 * dl.y];
        if self.inside(a) {
            return true;
        }
        let b = [ol.x + s1 * dl.x, ol.y + s1 * dl.y];
        self.first_crossing(a, b).is_some()
    }
}

/// The prepared scene.
pub struct Tracer {
    pub prisms: Vec<Prism>,
    /// The tray's floor as a slab standing on the table plane, if it is rendered.
    pub tray: Option<Prism>,
}

impl Tracer {
    pub fn new(scene: &Scene) -> Tracer {
        Tracer {
            prisms: scene
                .objects
                .iter()
                .enumerate()
                .map(|(i, o)| Prism::new(i, o))
                .collect(),
            tray: None,
        }
    }

    /// With the tray's floor: a slab of `size_m` from the table plane up to the floor of the
    /// tray frame `t_table_tray` (its origin at the floor's minimum corner; only its height and
    /// its turn about the table normal count). A floor less than 0.1 mm above the table is not
    /// drawn (the infinite table plane would hide it).
    pub fn with_tray(mut self, t_table_tray: &Isometry3<f64>, size_m: [f64; 2]) -> Tracer {
        let height = t_table_tray.translation.z;
        if height < 1e-4 {
            self.tray = None;
            return self;
        }
        let x = t_table_tray.rotation * Vector3::x();
        let pose = Isometry3::from_parts(
            nalgebra::Translation3::new(
                t_table_tray.translation.x,
                t_table_tray.translation.y,
                0.0,
            ),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, x.y.atan2(x.x)),
        );
        let outer = [
            [0.0, 0.0],
            [size_m[0], 0.0],
            [size_m[0], size_m[1]],
            [0.0, size_m[1]],
        ];
        self.tray = Some(Prism::extruded(TRAY_OBJECT, pose, &outer, &[], height));
        self
    }

    fn all_prisms(&self) -> impl Iterator<Item = &Prism> {
        self.prisms.iter().chain(self.tray.as_ref())
    }

    /// Closest hit of the ray o + t d (d need not be unit) with objects or the table.
    pub fn trace(&self, o: &[f64; 3], d: &[f64; 3]) -> Option<Hit> {
        let inv_d = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        let mut tmax = f64::INFINITY;
        let mut best: Option<Hit> = None;
        if d[2] < 0.0 && o[2] > 0.0 {
            let t = -o[2] / d[2];
            tmax = t;
            let p = [o[0] + t * d[0], o[1] + t * d[1], 0.0];
            best = Some(Hit {
                t,
                object: usize::MAX,
                surface: Surface::Table,
                p,
                n: [0.0, 0.0, 1.0],
                q: p,
            });
        }
        for pr in self.all_prisms() {
            if let Some(h) = pr.intersect(o, d, &inv_d, tmax)
                && h.t < tmax
            {
                tmax = h.t;
                best = Some(h);
            }
        }
        best
    }

    /// Whether anything blocks the segment from `p` to `target`.
    pub fn occluded(&self, p: &[f64; 3], target: &[f64; 3]) -> bool {
        let d = [target[0] - p[0], target[1] - p[1], target[2] - p[2]];
        let inv_d = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        self.all_prisms().any(|pr| pr.blocks_segment(p, &d, &inv_d))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{LoadOptions, Scene};
    use std::path::Path;

    fn one_box() -> Scene {
        let t = r#"
[scene]
[[object]]
name = "b"
shape = { kind = "box", size_m = [0.10, 0.04] }
height_m = 0.02
mass_kg = 0.1
pose = { x_m = 0.0, y_m = 0.0, yaw_rad = 0.0 }
"#;
        Scene::from_toml_str(t, Path::new("t.toml"), &LoadOptions::default()).unwrap()
    }

    #[test]
    fn hits_top_wall_and_table() {
        let s = one_box();
        let tr = Tracer::new(&s);
        let h = tr.trace(&[0.01, 0.0, 0.5], &[0.0, 0.0, -1.0]).unwrap();
        assert_eq!(h.surface, Surface::Top);
        assert!((h.p[2] - 0.02).abs() < 1e-12);
        // oblique ray hitting the +x wall
        let h = tr.trace(&[0.2, 0.0, 0.16], &[-1.0, 0.0, -1.0]).unwrap();
        assert_eq!(h.surface, Surface::Wall);
        assert!((h.p[0] - 0.05).abs() < 1e-9 && (h.n[0] - 1.0).abs() < 1e-12);
        let h = tr.trace(&[0.2, 0.0, 0.5], &[0.0, 0.0, -1.0]).unwrap();
        assert_eq!(h.surface, Surface::Table);
        // shadow: table point next to the box, light on the far side low
        assert!(tr.occluded(&[0.07, 0.0, 0.0], &[-0.5, 0.0, 0.1]));
        assert!(!tr.occluded(&[0.07, 0.0, 0.0], &[0.5, 0.0, 0.1]));
        // top-face point is not self-occluded
        assert!(!tr.occluded(&[0.0, 0.0, 0.02 + 1e-7], &[-0.5, 0.0, 1.0]));
    }
}
