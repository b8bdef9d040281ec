//! Grasp regions (thesis §2.3.2): probabilistic Hough segments on an object's contour pixels with
//! both parameter sets united, and pairs of parallel segments with their overlap on the mid-line.

use super::geom::{self, P2};
use crate::vision::camera::Camera;
use crate::vision::hough;
use crate::vision::model::{self, ObjectModel};
use opencv::core::{Vec4i, Vector};
use opencv::imgproc;
use rt_config::{GraspConfig, HoughParams};
use std::cell::RefCell;

/// A straight edge in image pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub p0: P2,
    pub p1: P2,
}

impl Segment {
    pub fn dir(&self) -> P2 {
        let d = geom::sub(self.p1, self.p0);
        let l = geom::norm(d).max(1e-12);
        geom::scale(d, 1.0 / l)
    }
    pub fn len(&self) -> f64 {
        geom::dist(self.p0, self.p1)
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0.0
    }
    pub fn as_array(&self) -> [f64; 4] {
        [self.p0[0], self.p0[1], self.p1[0], self.p1[1]]
    }
}

fn hough(
    img: &opencv::core::Mat,
    p: &HoughParams,
    off: P2,
    out: &mut Vec<Segment>,
) -> opencv::Result<()> {
    let mut lines: Vector<Vec4i> = Vector::new();
    imgproc::hough_lines_p(
        img,
        &mut lines,
        p.rho_px,
        p.theta_deg.to_radians(),
        p.threshold,
        p.min_line_length_px,
        p.max_line_gap_px,
    )?;
    for l in lines.iter() {
        out.push(Segment {
            p0: [l[0] as f64 + off[0], l[1] as f64 + off[1]],
            p1: [l[2] as f64 + off[0], l[3] as f64 + off[1]],
        });
    }
    Ok(())
}

fn port_params(p: &HoughParams) -> hough::HoughParams {
    hough::HoughParams {
        rho: p.rho_px,
        theta: p.theta_deg.to_radians(),
        threshold: p.threshold,
        min_line_length: p.min_line_length_px,
        max_line_gap: p.max_line_gap_px,
    }
}

thread_local! {
    static HOUGH: RefCell<hough::HoughP> = RefCell::new(hough::HoughP::default());
}

/// Both thesis parameter sets united, on the object's contour pixels: OpenCV's `HoughLinesP`
/// (the port in [`hough`], same segments in the same order) on the contour-pixel image of
/// [`model::contour_pixel_image`], without building that image.
pub fn object_segments(obj: &ObjectModel, cfg: &GraspConfig) -> opencv::Result<Vec<Segment>> {
    #[cfg(test)]
    if model::reference_paths() {
        return object_segments_opencv(obj, cfg);
    }
    let sets = [port_params(&cfg.hough_small), port_params(&cfg.hough_large)];
    if !sets.iter().all(hough::HoughP::supports) || obj.bbox.width < 1 || obj.bbox.height < 1 {
        return object_segments_opencv(obj, cfg);
    }
    let off = (obj.bbox.x - 2, obj.bbox.y - 2);
    let (w, h) = (obj.bbox.width + 4, obj.bbox.height + 4);
    let mut pts = Vec::with_capacity(obj.contour.len());
    for p in &obj.contour {
        let (x, y) = (p.x - off.0, p.y - off.1);
        if x < 0 || y < 0 || x >= w || y >= h {
            return object_segments_opencv(obj, cfg); // the reference reports the error
        }
        pts.push((x, y));
    }
    let mut lines = Vec::new();
    HOUGH.with_borrow_mut(|hp| {
        for p in &sets {
            hp.lines(&pts, w as usize, h as usize, p, &mut lines);
        }
    });
    let off = [off.0 as f64, off.1 as f64];
    Ok(lines
        .iter()
        .map(|l| Segment {
            p0: [l[0] as f64 + off[0], l[1] as f64 + off[1]],
            p1: [l[2] as f64 + off[0], l[3] as f64 + off[1]],
        })
        .collect())
}

/// [`object_segments`] with OpenCV's `HoughLinesP` on the contour-pixel image: the reference.
pub fn object_segments_opencv(
    obj: &ObjectModel,
    cfg: &GraspConfig,
) -> opencv::Result<Vec<Segment>> {
    let (img, off) = model::contour_pixel_image(obj)?;
    let off = [off.x as f64, off.y as f64];
    let mut segs = Vec::new();
    hough(&img, &cfg.hough_small, off, &mut segs)?;
    hough(&img, &cfg.hough_large, off, &mut segs)?;
    Ok(segs)
}

/// Whether a segment runs along the image border (an image edge, not an object edge).
pub fn on_border(s: &Segment, width: f64, height: f64, margin: f64) -> bool {
    let near = |p: P2| {
        p[0] < margin
            || p[1] < margin
            || p[0] > width - 1.0 - margin
            || p[1] > height - 1.0 - margin
    };
    near(s.p0) || near(s.p1)
}

/// A pair of parallel segments and its common segment, in pixels and on the table plane.
#[derive(Debug, Clone, Copy)]
pub struct Pair {
    pub a: Segment,
    pub b: Segment,
    /// Ends of the overlap on the mid-line (pixels).
    pub common_px: [P2; 2],
    pub midpoint_px: P2,
    /// The overlap's ends projected onto the plane (table frame).
    pub common_table: [P2; 2],
    /// The points of `a` and `b` at the overlap's ends, projected.
    pub a_table: [P2; 2],
    pub b_table: [P2; 2],
    pub mid_table: P2,
    /// Distance between the two segments on the plane (D).
    pub distance_m: f64,
    /// Length of the projected overlap (L).
    pub overlap_m: f64,
    /// Closing direction on the table (perpendicular to the segments).
    pub yaw_rad: f64,
}

/// Pairs every two parallel segments with a non-empty overlap and projects them onto the plane
/// `z = h` of the table frame.
pub fn pairs(segs: &[Segment], cfg: &GraspConfig, cam: &Camera, h: f64) -> Vec<Pair> {
    let cos_tol = cfg.parallel_tol_deg.to_radians().cos();
    let mut out = Vec::new();
    for i in 0..segs.len() {
        for j in (i + 1)..segs.len() {
            if let Some(p) = pair(&segs[i], &segs[j], cos_tol, cam, h) {
                out.push(p);
            }
        }
    }
    out
}

fn pair(sa: &Segment, sb: &Segment, cos_tol: f64, cam: &Camera, h: f64) -> Option<Pair> {
    let da = sa.dir();
    let mut db = sb.dir();
    let c = geom::dot(da, db);
    if c.abs() < cos_tol {
        return None;
    }
    if c < 0.0 {
        db = geom::scale(db, -1.0);
    }
    let m = {
        let s = geom::add(da, db);
        geom::scale(s, 1.0 / geom::norm(s))
    };
    let ca = geom::scale(geom::add(sa.p0, sa.p1), 0.5);
    let cb = geom::scale(geom::add(sb.p0, sb.p1), 0.5);
    let c0 = geom::scale(geom::add(ca, cb), 0.5);
    let t = |p: P2| geom::dot(geom::sub(p, c0), m);
    let (a0, a1) = minmax(t(sa.p0), t(sa.p1));
    let (b0, b1) = minmax(t(sb.p0), t(sb.p1));
    let lo = a0.max(b0);
    let hi = a1.min(b1);
    if hi - lo <= 0.0 {
        return None;
    }
    // point of a segment's line at mid-line parameter t
    let at = |s: &Segment, d: P2, tt: f64| {
        let k = (tt - t(s.p0)) / geom::dot(d, m);
        geom::add(s.p0, geom::scale(d, k))
    };
    let common_px = [
        geom::add(c0, geom::scale(m, lo)),
        geom::add(c0, geom::scale(m, hi)),
    ];
    let midpoint_px = geom::scale(geom::add(common_px[0], common_px[1]), 0.5);
    let proj = |p: P2| cam.pixel_to_table(p[0], p[1], h).map(|q| [q.x, q.y]);
    let common_table = [proj(common_px[0])?, proj(common_px[1])?];
    let a_table = [proj(at(sa, da, lo))?, proj(at(sa, da, hi))?];
    let b_table = [proj(at(sb, db, lo))?, proj(at(sb, db, hi))?];
    let e = geom::sub(common_table[1], common_table[0]);
    let overlap_m = geom::norm(e);
    if overlap_m < 1e-9 {
        return None;
    }
    let eu = geom::scale(e, 1.0 / overlap_m);
    let am = geom::scale(geom::add(a_table[0], a_table[1]), 0.5);
    let bm = geom::scale(geom::add(b_table[0], b_table[1]), 0.5);
    let distance_m = geom::cross(eu, geom::sub(bm, am)).abs();
    let mid_table = geom::scale(geom::add(common_table[0], common_table[1]), 0.5);
    let yaw_rad = geom::wrap_axis(eu[1].atan2(eu[0]) + std::f64::consts::FRAC_PI_2);
    Some(Pair {
        a: *sa,
        b: *sb,
        common_px,
        midpoint_px,
        common_table,
        a_table,
        b_table,
        mid_table,
        distance_m,
        overlap_m,
        yaw_rad,
    })
}

fn minmax(a: f64, b: f64) -> (f64, f64) {
    if a <= b { (a, b) } else { (b, a) }
}
