//! The object's region against the table (improved method). The thesis's adaptive threshold marks
//! the *darker side* of every edge: a bright object on a darker table gives a ring of table pixels
//! around it, and where the ring has a gap the external contour is a thin sliver along one edge
//! (area, centroid and footprint all wrong). Here the table's brightness is modelled around the
//! object (a plane fitted robustly to a frame of pixels outside the thesis box) and the object is
//! the connected set of pixels that differ from it:
//!
//! - a **bright** object (brighter than the table) keeps its bright pixels; its cast shadow and the
//!   wall on the shadow side are darker than the table and are dropped;
//! - a **dark** object keeps its dark pixels; its cast shadow (also darker than the table) is
//!   separated by brightness when the dark pixels split clearly into two grey classes whose
//!   lighter class lies on the side away from the light (see [`split_dark_shadow`]).
//!
//! The region is closed (5×5), its holes filled (external contour), and the largest component
//! overlapping the thesis box is the object.

use super::model::ObjectModel;
use opencv::core::{self, Mat, Point, Point2f, Rect, Scalar, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;

/// Tuning of the region extraction.
#[derive(Debug, Clone, Copy)]
pub struct RegionParams {
    /// Frame around the thesis box whose outer ring models the table (pixels).
    pub pad_px: i32,
    /// Minimum relative brightness difference from the table for an object pixel.
    pub min_contrast: f64,
    /// … and at least this many robust standard deviations of the table texture.
    pub sigma_k: f64,
    /// Direction in the image from an object towards its cast shadow (unit, pixels), if known.
    pub shadow_dir_px: Option<[f64; 2]>,
}

impl Default for RegionParams {
    fn default() -> Self {
        Self {
            pad_px: 14,
            min_contrast: 0.06,
            sigma_k: 3.0,
            shadow_dir_px: None,
        }
    }
}

/// Which way the object differs from the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Polarity {
    Bright,
    Dark,
}

/// The object's region: outer contour (every pixel, image coordinates) and its polarity.
#[derive(Debug, Clone)]
pub struct Region {
    pub contour: Vec<Point>,
    pub polarity: Polarity,
    /// The table plane's brightness at the object's centre and its texture σ (grey levels).
    pub table_grey: f64,
    pub table_sigma: f64,
    /// Whether a cast shadow was separated from a dark object.
    pub shadow_removed: bool,
    /// Bounding box of the largest bright and the largest dark component together (the latter
    /// when it is at least a fifth of the former): where the search grows to, so that an object
    /// first seen only by its dark wall finds its bright top (and the other way round).
    pub extent_px: Rect,
}

pub(crate) fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let k = v.len() / 2;
    *v.select_nth_unstable_by(k, f64::total_cmp).1
}

/// Least-squares plane v = a + b·x + c·y through samples (x, y, v).
fn fit_plane(s: &[(f64, f64, f64)]) -> Option<[f64; 3]> {
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    let mut r = nalgebra::Vector3::<f64>::zeros();
    for &(x, y, v) in s {
        let f = nalgebra::Vector3::new(1.0, x, y);
        m += f * f.transpose();
        r += f * v;
    }
    let sol = m.lu().solve(&r)?;
    Some([sol[0], sol[1], sol[2]])
}

/// Robust table plane from the outer ring of the region of interest: returns the plane and the
/// robust σ of the residuals.
fn table_model(gray: &Mat, roi: Rect, ring: i32) -> opencv::Result<Option<([f64; 3], f64)>> {
    let mut s: Vec<(f64, f64, f64)> = Vec::new();
    for r in roi.y..roi.y + roi.height {
        let row = gray.at_row::<u8>(r)?;
        for c in roi.x..roi.x + roi.width {
            let edge = r < roi.y + ring
                || r >= roi.y + roi.height - ring
                || c < roi.x + ring
                || c >= roi.x + roi.width - ring;
            if edge {
                s.push((
                    (c - roi.x) as f64,
                    (r - roi.y) as f64,
                    row[c as usize] as f64,
                ));
            }
        }
    }
    if s.len() < 30 {
        return Ok(None);
    }
    if fit_plane(&s).is_none() {
        return Ok(None);
    }
    // start from the ring's median (a flat table): up to half the ring may be object pixels
    // (a large object cut by the box), which would tilt a least-squares start
    let mut plane = {
        let mut v: Vec<f64> = s.iter().map(|q| q.2).collect();
        [median(&mut v), 0.0, 0.0]
    };
    let mut sigma = 0.0;
    for _ in 0..4 {
        let mut res: Vec<f64> = s
            .iter()
            .map(|&(x, y, v)| (v - (plane[0] + plane[1] * x + plane[2] * y)).abs())
            .collect();
        sigma = 1.4826 * median(&mut res).max(0.3);
        let keep: Vec<(f64, f64, f64)> = s
            .iter()
            .copied()
            .filter(|&(x, y, v)| {
                (v - (plane[0] + plane[1] * x + plane[2] * y)).abs() <= 2.5 * sigma
            })
            .collect();
        if keep.len() < 30 {
            break;
        }
        if let Some(p) = fit_plane(&keep) {
            plane = p;
        }
    }
    Ok(Some((plane, sigma)))
}

/// `op` (`MORPH_OPEN`, `MORPH_CLOSE`, `MORPH_DILATE`, …) with a `k × k` square, the image's outside
/// counting as background.
/// The external contours of a binary mask, every pixel, moved by `offset`.
pub(crate) fn external_contours(
    mask: &Mat,
    offset: Point,
) -> opencv::Result<Vector<Vector<Point>>> {
    let mut cs: Vector<Vector<Point>> = Vector::new();
    imgproc::find_contours(
        mask,
        &mut cs,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_NONE,
        offset,
    )?;
    Ok(cs)
}

/// Fills the contour, moved by `offset`, into the 8-bit mask `m` (255).
pub(crate) fn fill_contour(m: &mut Mat, contour: &[Point], offset: Point) -> opencv::Result<()> {
    imgproc::fill_poly(
        m,
        &Vector::<Vector<Point>>::from_iter([Vector::<Point>::from_slice(contour)]),
        Scalar::all(255.0),
        imgproc::LINE_8,
        0,
        offset,
    )
}

/// A `w` × `h` 8-bit mask of the filled contour.
pub(crate) fn filled_mask(w: i32, h: i32, contour: &[Point]) -> opencv::Result<Mat> {
    let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0))?;
    fill_contour(&mut m, contour, Point::new(0, 0))?;
    Ok(m)
}

pub(crate) fn morph_rect(src: &Mat, op: i32, k: i32) -> opencv::Result<Mat> {
    let kernel =
        imgproc::get_structuring_element(imgproc::MORPH_RECT, Size::new(k, k), Point::new(-1, -1))?;
    let mut out = Mat::default();
    imgproc::morphology_ex(
        src,
        &mut out,
        op,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value()?,
    )?;
    Ok(out)
}

/// Closes a binary mask 5×5 and returns the external contours (offset to image coordinates).
fn outer_contours(mask: &Mat, offset: Point) -> opencv::Result<Vec<(f64, Vec<Point>)>> {
    let closed = morph_rect(mask, imgproc::MORPH_CLOSE, 5)?;
    let cs = external_contours(&closed, offset)?;
    let mut out = Vec::new();
    for c in cs.iter() {
        let a = imgproc::contour_area(&c, false)?;
        out.push((a, c.to_vec()));
    }
    out.sort_by(|a, b| b.0.total_cmp(&a.0));
    Ok(out)
}

/// Otsu threshold of a histogram; returns (threshold, mean below, mean above, share below).
fn otsu(hist: &[u64; 256]) -> Option<(usize, f64, f64, f64)> {
    let n: f64 = hist.iter().map(|&c| c as f64).sum();
    if n < 1.0 {
        return None;
    }
    let sum: f64 = hist
        .iter()
        .enumerate()
        .map(|(i, &c)| i as f64 * c as f64)
        .sum();
    let (mut wb, mut sb, mut best, mut thr) = (0.0, 0.0, -1.0, 0usize);
    for (i, &c) in hist.iter().enumerate() {
        wb += c as f64;
        if wb == 0.0 {
            continue;
        }
        let wf = n - wb;
        if wf == 0.0 {
            break;
        }
        sb += i as f64 * c as f64;
        let mb = sb / wb;
        let mf = (sum - sb) / wf;
        let between = wb * wf * (mb - mf) * (mb - mf);
        if between > best {
            best = between;
            thr = i;
        }
    }
    let (mut c0, mut s0, mut c1, mut s1) = (0.0, 0.0, 0.0, 0.0);
    for (i, &c) in hist.iter().enumerate() {
        if i <= thr {
            c0 += c as f64;
            s0 += i as f64 * c as f64;
        } else {
            c1 += c as f64;
            s1 += i as f64 * c as f64;
        }
    }
    if c0 == 0.0 || c1 == 0.0 {
        return None;
    }
    Some((thr, s0 / c0, s1 / c1, c0 / n))
}

/// Separates a dark object's cast shadow: the dark pixels' relative brightness (grey / table)
/// is split by Otsu; the split is accepted when the classes are clearly apart, the darker class
/// (the object) holds at least 40 % of the pixels and the lighter class (the shadow) lies on the
/// shadow side of the darker one (so only with a known light direction). Returns the threshold on
/// the relative brightness (keep pixels at or below it), or `None`.
fn split_dark_shadow(rel: &[(i32, i32, f64)], shadow_dir: Option<[f64; 2]>) -> Option<f64> {
    let mut hist = [0u64; 256];
    for &(_, _, q) in rel {
        hist[((q * 255.0).round().clamp(0.0, 255.0)) as usize] += 1;
    }
    let (thr, m0, m1, share0) = otsu(&hist)?;
    if m1 - m0 < 0.10 * 255.0 || share0 < 0.4 {
        return None;
    }
    let t = thr as f64 / 255.0;
    // without the light's direction a lighter class may as well be a lit wall: keep everything
    let d = shadow_dir?;
    {
        let (mut c0, mut n0, mut c1, mut n1) = ([0.0; 2], 0.0, [0.0; 2], 0.0);
        for &(x, y, q) in rel {
            if q <= t {
                c0[0] += x as f64;
                c0[1] += y as f64;
                n0 += 1.0;
            } else {
                c1[0] += x as f64;
                c1[1] += y as f64;
                n1 += 1.0;
            }
        }
        let along = (c1[0] / n1 - c0[0] / n0) * d[0] + (c1[1] / n1 - c0[1] / n0) * d[1];
        if along <= 0.5 {
            return None;
        }
    }
    Some(t)
}

/// The object's region (see the module documentation), or `None` when the table model or the
/// region is not clear (then the thesis contour stays).
pub fn object_region(
    gray: &Mat,
    obj: &ObjectModel,
    p: &RegionParams,
) -> opencv::Result<Option<Region>> {
    // the thesis contour may cover only a fragment of a bright object: while the region reaches
    // the searched box, search again in the region's box
    let mut search = obj.bbox;
    let mut out = None;
    for _ in 0..6 {
        let Some(r) = object_region_in(gray, obj, search, p)? else {
            break;
        };
        let rb = r.extent_px;
        let grows = rb.x <= search.x - 2
            || rb.y <= search.y - 2
            || rb.x + rb.width >= search.x + search.width + 2
            || rb.y + rb.height >= search.y + search.height + 2;
        out = Some(r);
        if !grows {
            break;
        }
        let g = 24;
        let (x0, y0) = ((rb.x - g).max(0), (rb.y - g).max(0));
        let x1 = (rb.x + rb.width + g).min(gray.cols());
        let y1 = (rb.y + rb.height + g).min(gray.rows());
        search = Rect::new(x0, y0, x1 - x0, y1 - y0);
    }
    Ok(out)
}

fn object_region_in(
    gray: &Mat,
    obj: &ObjectModel,
    b: Rect,
    p: &RegionParams,
) -> opencv::Result<Option<Region>> {
    let (w, h) = (gray.cols(), gray.rows());
    let x0 = (b.x - p.pad_px).max(0);
    let y0 = (b.y - p.pad_px).max(0);
    let x1 = (b.x + b.width + p.pad_px).min(w);
    let y1 = (b.y + b.height + p.pad_px).min(h);
    let roi = Rect::new(x0, y0, x1 - x0, y1 - y0);
    if roi.width < 8 || roi.height < 8 {
        return Ok(None);
    }
    let Some((plane, sigma)) = table_model(gray, roi, 3)? else {
        return Ok(None);
    };
    // object pixels are searched inside the thesis box widened by 3 px
    let ix0 = (b.x - 3).max(x0);
    let iy0 = (b.y - 3).max(y0);
    let ix1 = (b.x + b.width + 3).min(x1);
    let iy1 = (b.y + b.height + 3).min(y1);
    let mut bright =
        Mat::new_rows_cols_with_default(roi.height, roi.width, core::CV_8UC1, Scalar::all(0.0))?;
    let mut dark = bright.clone();
    let mut dark_rel: Vec<(i32, i32, f64)> = Vec::new();
    let (mut nb, mut nd) = (0usize, 0usize);
    for r in iy0..iy1 {
        let g = gray.at_row::<u8>(r)?;
        let (ry, rx) = (r - y0, 0);
        let _ = rx;
        let brow = bright.at_row_mut::<u8>(ry)?;
        for c in ix0..ix1 {
            let t = plane[0] + plane[1] * (c - x0) as f64 + plane[2] * ry as f64;
            let thr = (p.sigma_k * sigma).max(p.min_contrast * t.max(1.0));
            let v = g[c as usize] as f64;
            if v > t + thr {
                brow[(c - x0) as usize] = 255;
                nb += 1;
            } else if v < t - thr {
                nd += 1;
                dark_rel.push((c - x0, ry, (v / t.max(1.0)).clamp(0.0, 1.0)));
            }
        }
    }
    for &(c, r, _) in &dark_rel {
        *dark.at_2d_mut::<u8>(r, c)? = 255;
    }
    let off = Point::new(x0, y0);
    let cb = if nb > 0 {
        outer_contours(&bright, off)?
    } else {
        Vec::new()
    };
    let cd = if nd > 0 {
        outer_contours(&dark, off)?
    } else {
        Vec::new()
    };
    let ab = cb.first().map(|c| c.0).unwrap_or(0.0);
    let ad = cd.first().map(|c| c.0).unwrap_or(0.0);
    let table_grey =
        plane[0] + plane[1] * (roi.width as f64 / 2.0) + plane[2] * (roi.height as f64 / 2.0);
    let mut extent_pts: Vec<Point> = Vec::new();
    let major = ab.max(ad);
    for (a, c) in [(ab, cb.first()), (ad, cd.first())] {
        if let Some((_, c)) = c
            && a >= 0.2 * major
        {
            extent_pts.extend_from_slice(c);
        }
    }
    let extent_px = imgproc::bounding_rect(&Vector::<Point>::from_slice(&extent_pts))?;
    let (polarity, mut best, mut shadow_removed) = if ab >= 0.5 * ad && ab > 0.0 {
        (Polarity::Bright, cb.into_iter().next(), false)
    } else if ad > 0.0 {
        (Polarity::Dark, cd.into_iter().next(), false)
    } else {
        return Ok(None);
    };
    if polarity == Polarity::Dark
        && let Some(t) = split_dark_shadow(&dark_rel, p.shadow_dir_px)
    {
        let mut kept = Mat::new_rows_cols_with_default(
            roi.height,
            roi.width,
            core::CV_8UC1,
            Scalar::all(0.0),
        )?;
        for &(c, r, q) in &dark_rel {
            if q <= t {
                *kept.at_2d_mut::<u8>(r, c)? = 255;
            }
        }
        let ck = outer_contours(&kept, off)?;
        if let Some(k) = ck.into_iter().next()
            && best.as_ref().is_some_and(|b| k.0 >= 0.35 * b.0)
        {
            best = Some(k);
            shadow_removed = true;
        }
    }
    let Some((area, contour)) = best else {
        return Ok(None);
    };
    if area < 0.25 * obj.area_px.min((b.width * b.height) as f64) || contour.len() < 8 {
        return Ok(None);
    }
    Ok(Some(Region {
        contour,
        polarity,
        table_grey,
        table_sigma: sigma,
        shadow_removed,
        extent_px,
    }))
}

/// Replaces the model's contour, area, centroid, boxes by those of `contour`.
pub fn apply(obj: &mut ObjectModel, contour: Vec<Point>) -> opencv::Result<()> {
    let cv = Vector::<Point>::from_slice(&contour);
    let mo = imgproc::moments(&cv, false)?;
    if mo.m00.abs() <= 1e-9 {
        return Ok(());
    }
    obj.centroid_px = [mo.m10 / mo.m00, mo.m01 / mo.m00];
    obj.area_px = imgproc::contour_area(&cv, false)?;
    obj.bbox = imgproc::bounding_rect(&cv)?;
    obj.min_rect = imgproc::min_area_rect(&cv)?;
    let mut pts = [Point2f::default(); 4];
    obj.min_rect.points(&mut pts)?;
    obj.box_corners_px = pts.map(|p| [p.x as f64, p.y as f64]);
    obj.contour = contour;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A table of grey 150 with a gentle gradient and deterministic texture, one rectangle
    /// [x0, x1) × [y0, y1) of grey `obj`, and its shadow (grey `shadow`) offset by `sh` pixels.
    fn scene(obj: u8, shadow: u8, rect: (i32, i32, i32, i32), sh: (i32, i32)) -> Mat {
        let (w, h) = (320, 240);
        let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        let (x0, y0, x1, y1) = rect;
        for r in 0..h {
            for c in 0..w {
                let tex = ((c * 7 + r * 13) % 5) as f64 - 2.0;
                let mut v = 140.0 + 0.05 * c as f64 + tex;
                let in_obj = c >= x0 && c < x1 && r >= y0 && r < y1;
                let in_sh = c >= x0 + sh.0 && c < x1 + sh.0 && r >= y0 + sh.1 && r < y1 + sh.1;
                if in_obj {
                    v = obj as f64 + tex;
                } else if in_sh {
                    v = shadow as f64 + tex;
                }
                *m.at_2d_mut::<u8>(r, c).unwrap() = v.clamp(0.0, 255.0) as u8;
            }
        }
        m
    }

    fn model_of(contour: Vec<Point>) -> ObjectModel {
        let cv = Vector::<Point>::from_slice(&contour);
        let bbox = imgproc::bounding_rect(&cv).unwrap();
        let min_rect = imgproc::min_area_rect(&cv).unwrap();
        ObjectModel {
            area_px: imgproc::contour_area(&cv, false).unwrap().max(1.0),
            contour,
            bbox,
            min_rect,
            box_corners_px: [[0.0; 2]; 4],
            centroid_px: [bbox.x as f64, bbox.y as f64],
            touches_border: false,
        }
    }

    fn centroid(c: &[Point]) -> [f64; 2] {
        let mo = imgproc::moments(&Vector::<Point>::from_slice(c), false).unwrap();
        [mo.m10 / mo.m00, mo.m01 / mo.m00]
    }

    #[test]
    fn bright_object_from_an_edge_fragment_is_filled_without_its_shadow() {
        let g = scene(230, 70, (100, 80, 140, 180), (8, 5));
        // the thesis contour: only a sliver along the left edge
        let sliver = vec![
            Point::new(98, 90),
            Point::new(101, 90),
            Point::new(101, 150),
            Point::new(98, 150),
        ];
        let obj = model_of(sliver);
        let r = object_region(&g, &obj, &RegionParams::default())
            .unwrap()
            .expect("a region");
        assert_eq!(r.polarity, Polarity::Bright);
        let c = centroid(&r.contour);
        // true centre (119.5, 129.5) (pixel centres of [100, 140) × [80, 180))
        assert!(
            (c[0] - 119.5).abs() < 1.0 && (c[1] - 129.5).abs() < 1.0,
            "{c:?}"
        );
        let a = imgproc::contour_area(&Vector::<Point>::from_slice(&r.contour), false).unwrap();
        assert!((a - 40.0 * 100.0).abs() < 0.08 * 4000.0, "area {a}");
    }

    #[test]
    fn bright_object_found_from_its_dark_wall_alone() {
        // the thesis contour is the dark band beside a bright top (its wall / shadow): the search
        // must grow into the bright top instead of keeping the band
        let g = scene(230, 70, (100, 80, 140, 180), (8, 0));
        let band = vec![
            Point::new(140, 80),
            Point::new(147, 80),
            Point::new(147, 179),
            Point::new(140, 179),
        ];
        let obj = model_of(band);
        let r = object_region(&g, &obj, &RegionParams::default())
            .unwrap()
            .expect("a region");
        assert_eq!(r.polarity, Polarity::Bright);
        let c = centroid(&r.contour);
        assert!(
            (c[0] - 119.5).abs() < 1.0 && (c[1] - 129.5).abs() < 1.0,
            "{c:?}"
        );
    }

    #[test]
    fn dark_object_sheds_the_shadow_on_the_side_away_from_the_light() {
        let g = scene(25, 85, (100, 80, 140, 180), (10, 0));
        let whole = vec![
            Point::new(100, 80),
            Point::new(149, 80),
            Point::new(149, 179),
            Point::new(100, 179),
        ];
        let obj = model_of(whole);
        let p = RegionParams {
            shadow_dir_px: Some([1.0, 0.0]),
            ..Default::default()
        };
        let r = object_region(&g, &obj, &p).unwrap().expect("a region");
        assert_eq!(r.polarity, Polarity::Dark);
        assert!(r.shadow_removed);
        let c = centroid(&r.contour);
        assert!(
            (c[0] - 119.5).abs() < 1.0 && (c[1] - 129.5).abs() < 1.0,
            "{c:?}"
        );
        // with the light on the other side the lighter class is not a shadow: kept
        let p = RegionParams {
            shadow_dir_px: Some([-1.0, 0.0]),
            ..Default::default()
        };
        let r = object_region(&g, &obj, &p).unwrap().expect("a region");
        assert!(!r.shadow_removed);
        let c = centroid(&r.contour);
        assert!(c[0] > 122.0, "shadow kept: {c:?}");
    }
}
