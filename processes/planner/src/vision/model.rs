//! Object modelling (thesis §2.3.1, DESIGN.md §6 step 1): adaptive mean threshold, morphological
//! CLOSE, Suzuki–Abe external contours, the minimum-area rectangle and the contour pixels per object.

use super::binarize::Binarizer;
use opencv::core::{self, Mat, Point, Point2f, Rect, Scalar, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use rt_config::GraspConfig;
use std::cell::RefCell;
use std::time::Instant;

/// One modelled object: O = (O_P, O_B) of the thesis plus bookkeeping.
#[derive(Debug, Clone)]
pub struct ObjectModel {
    /// Outer contour, every boundary pixel (CHAIN_APPROX_NONE), image pixels.
    pub contour: Vec<Point>,
    /// Area enclosed by the contour (square pixels).
    pub area_px: f64,
    /// Axis-aligned bounding rectangle of the contour.
    pub bbox: Rect,
    /// Minimum-area rectangle O_B.
    pub min_rect: core::RotatedRect,
    /// Its corners.
    pub box_corners_px: [[f64; 2]; 4],
    /// Centroid of the enclosed region (pixels).
    pub centroid_px: [f64; 2],
    /// Whether the contour comes within the border margin of the image border.
    pub touches_border: bool,
}

/// Per-stage times of the modelling (ms).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct ModelTimings {
    pub threshold_ms: f64,
    pub close_ms: f64,
    pub contours_ms: f64,
    pub boxes_ms: f64,
}

/// Buffers the modelling reuses from frame to frame (one set per thread).
struct Scratch {
    binarizer: Binarizer,
    bin: Vec<u8>,
    closed: Mat,
    contours: Vector<Vector<Point>>,
}

thread_local! {
    static SCRATCH: RefCell<Option<Scratch>> = const { RefCell::new(None) };
}

#[cfg(test)]
thread_local! {
    static REFERENCE_PATHS: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Test hook: this thread's modelling, Hough and camera run their straightforward reference
/// versions (OpenCV calls, every undistortion iteration), for comparing whole plans.
#[cfg(test)]
pub(crate) fn use_reference_paths(on: bool) {
    REFERENCE_PATHS.set(on);
}

/// Whether [`use_reference_paths`] is on for this thread.
#[cfg(test)]
pub(crate) fn reference_paths() -> bool {
    REFERENCE_PATHS.get()
}

/// Models every object in a grey 8-bit image.
///
/// The threshold and the CLOSE run in Rust into reused buffers ([`Binarizer`], exactly OpenCV's
/// arithmetic); contours come from OpenCV's `findContours`, after the specks that can be no
/// object are cleared ([`Binarizer::remove_specks`]). The result is identical to
/// [`model_objects_opencv`], the straightforward OpenCV version (tested).
pub fn model_objects(
    gray: &Mat,
    cfg: &GraspConfig,
    timings: &mut ModelTimings,
) -> opencv::Result<Vec<ObjectModel>> {
    let (block, k) = (cfg.threshold_block_px, cfg.close_kernel_px);
    #[cfg(test)]
    if reference_paths() {
        return model_objects_opencv(gray, cfg, timings);
    }
    if gray.typ() != core::CV_8UC1
        || !gray.is_continuous()
        || gray.cols() < 1
        || gray.rows() < 1
        || !Binarizer::supports(block, k)
    {
        return model_objects_opencv(gray, cfg, timings);
    }
    SCRATCH.with(|cell| {
        let mut guard = cell.borrow_mut();
        if guard.is_none() {
            *guard = Some(Scratch {
                binarizer: Binarizer::default(),
                bin: Vec::new(),
                closed: Mat::default(),
                contours: Vector::new(),
            });
        }
        let s = guard.as_mut().expect("scratch just created");
        let (w, h) = (gray.cols(), gray.rows());
        let (wu, hu) = (w as usize, h as usize);
        let t0 = Instant::now();
        s.bin.resize(wu * hu, 0);
        s.binarizer.threshold_inv(
            gray.data_bytes()?,
            wu,
            hu,
            block,
            cfg.threshold_offset,
            &mut s.bin,
        );
        let t1 = Instant::now();
        if s.closed.rows() != h || s.closed.cols() != w || s.closed.typ() != core::CV_8UC1 {
            s.closed = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0))?;
        }
        s.binarizer
            .close(&s.bin, wu, hu, k, s.closed.data_bytes_mut()?);
        let t2 = Instant::now();
        if cfg.min_object_area_px > 4.0 {
            // specks inside a 3 × 3 block are never objects (≤ 4 px²) nor hold any in a hole
            s.binarizer
                .remove_specks(s.closed.data_bytes_mut()?, wu, hu);
        }
        imgproc::find_contours(
            &s.closed,
            &mut s.contours,
            imgproc::RETR_EXTERNAL,
            imgproc::CHAIN_APPROX_NONE,
            Point::new(0, 0),
        )?;
        let t3 = Instant::now();
        let out = objects_from_contours(&s.contours, w, h, cfg)?;
        let t4 = Instant::now();
        timings.threshold_ms += ms(t0, t1);
        timings.close_ms += ms(t1, t2);
        timings.contours_ms += ms(t2, t3);
        timings.boxes_ms += ms(t3, t4);
        Ok(out)
    })
}

/// Twice the signed area of a closed integer polygon (exact: OpenCV's `contourArea` sums the
/// same integer products in doubles, which are exact below 2⁵³).
fn twice_area(pts: &[Point]) -> i64 {
    let Some(last) = pts.last() else { return 0 };
    let mut prev = *last;
    let mut a = 0i64;
    for p in pts {
        a += i64::from(prev.x) * i64::from(p.y) - i64::from(prev.y) * i64::from(p.x);
        prev = *p;
    }
    a
}

/// OpenCV's `boundingRect` of a point set.
fn bounding_rect(pts: &[Point]) -> Rect {
    let (mut x0, mut y0, mut x1, mut y1) = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
    for p in pts {
        x0 = x0.min(p.x);
        y0 = y0.min(p.y);
        x1 = x1.max(p.x);
        y1 = y1.max(p.y);
    }
    if pts.is_empty() {
        return Rect::default();
    }
    Rect::new(x0, y0, x1 - x0 + 1, y1 - y0 + 1)
}

/// The objects among the external contours of a `w × h` binary image: size filter, area,
/// box, centroid and the border flag; sorted larger first, then by position.
pub(crate) fn objects_from_contours(
    contours: &Vector<Vector<Point>>,
    w: i32,
    h: i32,
    cfg: &GraspConfig,
) -> opencv::Result<Vec<ObjectModel>> {
    let max_area = cfg.max_object_area_frac * (w as f64) * (h as f64);
    let margin = cfg.border_margin_px;
    let mut out = Vec::new();
    for i in 0..contours.len() {
        let c = contours.get(i)?;
        let pts = c.as_slice();
        if pts.len() < 8 {
            continue;
        }
        let area = (twice_area(pts) as f64 * 0.5).abs();
        if area < cfg.min_object_area_px || area > max_area {
            continue;
        }
        let m = imgproc::moments(&c, false)?;
        if m.m00.abs() < 1e-9 {
            continue;
        }
        let bbox = bounding_rect(pts);
        let min_rect = imgproc::min_area_rect(&c)?;
        let mut corners = [Point2f::default(); 4];
        min_rect.points(&mut corners)?;
        let box_corners_px = corners.map(|p| [p.x as f64, p.y as f64]);
        let touches_border = (bbox.x as f64) < margin
            || (bbox.y as f64) < margin
            || ((bbox.x + bbox.width - 1) as f64) > (w - 1) as f64 - margin
            || ((bbox.y + bbox.height - 1) as f64) > (h - 1) as f64 - margin;
        out.push(ObjectModel {
            contour: pts.to_vec(),
            area_px: area,
            bbox,
            min_rect,
            box_corners_px,
            centroid_px: [m.m10 / m.m00, m.m01 / m.m00],
            touches_border,
        });
    }
    // deterministic order: larger objects first, then by position
    out.sort_by(|a, b| {
        b.area_px
            .total_cmp(&a.area_px)
            .then(a.centroid_px[1].total_cmp(&b.centroid_px[1]))
            .then(a.centroid_px[0].total_cmp(&b.centroid_px[0]))
    });
    Ok(out)
}

/// [`model_objects`] the straightforward way, every step an OpenCV call on the whole image with
/// fresh images: the reference the fast path is tested against, and the fallback for
/// parameters or images the fast path does not cover.
pub fn model_objects_opencv(
    gray: &Mat,
    cfg: &GraspConfig,
    timings: &mut ModelTimings,
) -> opencv::Result<Vec<ObjectModel>> {
    let t0 = Instant::now();
    let mut bin = Mat::default();
    imgproc::adaptive_threshold(
        gray,
        &mut bin,
        255.0,
        imgproc::ADAPTIVE_THRESH_MEAN_C,
        imgproc::THRESH_BINARY_INV,
        cfg.threshold_block_px as i32,
        cfg.threshold_offset,
    )?;
    let t1 = Instant::now();
    let k = cfg.close_kernel_px as i32;
    let kernel =
        imgproc::get_structuring_element(imgproc::MORPH_RECT, Size::new(k, k), Point::new(-1, -1))?;
    let mut closed = Mat::default();
    imgproc::morphology_ex(
        &bin,
        &mut closed,
        imgproc::MORPH_CLOSE,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value()?,
    )?;
    let t2 = Instant::now();
    let contours = super::region::external_contours(&closed, Point::new(0, 0))?;
    let t3 = Instant::now();
    let (w, h) = (gray.cols(), gray.rows());
    let max_area = cfg.max_object_area_frac * (w as f64) * (h as f64);
    let margin = cfg.border_margin_px;
    let mut out = Vec::new();
    for c in contours.iter() {
        if c.len() < 8 {
            continue;
        }
        let area = imgproc::contour_area(&c, false)?;
        if area < cfg.min_object_area_px || area > max_area {
            continue;
        }
        let m = imgproc::moments(&c, false)?;
        if m.m00.abs() < 1e-9 {
            continue;
        }
        let bbox = imgproc::bounding_rect(&c)?;
        let min_rect = imgproc::min_area_rect(&c)?;
        let mut pts = [Point2f::default(); 4];
        min_rect.points(&mut pts)?;
        let box_corners_px = pts.map(|p| [p.x as f64, p.y as f64]);
        let touches_border = (bbox.x as f64) < margin
            || (bbox.y as f64) < margin
            || ((bbox.x + bbox.width - 1) as f64) > (w - 1) as f64 - margin
            || ((bbox.y + bbox.height - 1) as f64) > (h - 1) as f64 - margin;
        out.push(ObjectModel {
            contour: c.to_vec(),
            area_px: area,
            bbox,
            min_rect,
            box_corners_px,
            centroid_px: [m.m10 / m.m00, m.m01 / m.m00],
            touches_border,
        });
    }
    // deterministic order: larger objects first, then by position
    out.sort_by(|a, b| {
        b.area_px
            .total_cmp(&a.area_px)
            .then(a.centroid_px[1].total_cmp(&b.centroid_px[1]))
            .then(a.centroid_px[0].total_cmp(&b.centroid_px[0]))
    });
    let t4 = Instant::now();
    timings.threshold_ms += ms(t0, t1);
    timings.close_ms += ms(t1, t2);
    timings.contours_ms += ms(t2, t3);
    timings.boxes_ms += ms(t3, t4);
    Ok(out)
}

/// Milliseconds between two instants.
pub fn ms(a: Instant, b: Instant) -> f64 {
    (b - a).as_secs_f64() * 1e3
}

/// The object's contour pixels drawn into a small binary image covering its bounding box
/// (plus a 2-pixel frame); returns the image and the offset of its top-left corner.
pub fn contour_pixel_image(obj: &ObjectModel) -> opencv::Result<(Mat, Point)> {
    let off = Point::new(obj.bbox.x - 2, obj.bbox.y - 2);
    let mut img = Mat::new_rows_cols_with_default(
        obj.bbox.height + 4,
        obj.bbox.width + 4,
        core::CV_8UC1,
        Scalar::all(0.0),
    )?;
    let stride = (obj.bbox.width + 4) as usize;
    let data = img.data_bytes_mut()?;
    for p in &obj.contour {
        let (r, c) = (p.y - off.y, p.x - off.x);
        if r < 0 || c < 0 || r >= obj.bbox.height + 4 || c >= obj.bbox.width + 4 {
            return Err(opencv::Error::new(
                core::StsOutOfRange,
                format!("contour point ({}, {}) outside its bounding box", p.x, p.y),
            ));
        }
        data[r as usize * stride + c as usize] = 255;
    }
    Ok((img, off))
}

/// A filled mask of the object over the whole image (for interior tests).
pub fn filled_mask(obj: &ObjectModel, width: i32, height: i32) -> opencv::Result<Mat> {
    let mut img = Mat::new_rows_cols_with_default(height, width, core::CV_8UC1, Scalar::all(0.0))?;
    let mut cs: Vector<Vector<Point>> = Vector::new();
    cs.push(Vector::from_slice(&obj.contour));
    imgproc::draw_contours(
        &mut img,
        &cs,
        0,
        Scalar::all(255.0),
        imgproc::FILLED,
        imgproc::LINE_8,
        &core::no_array(),
        i32::MAX,
        Point::new(0, 0),
    )?;
    Ok(img)
}

/// Splitting dark objects from their (dark) shadows by Otsu was tried and removed too much of
/// white objects whose blob is mostly shadow; it stays off.
const DARK_SHADOW_SPLIT: bool = false;

/// The object's silhouette without its cast shadow (improved method): inside the contour, a
/// bright object keeps the pixels brighter than 0.8 × the surrounding table grey; a dark object
/// whose interior splits clearly into two grey classes (Otsu) with the lighter one still darker
/// than the table (a shadow) keeps the darker class. Returns the new outer contour, or `None`
/// when nothing clear was found (then the contour is used as it is).
pub fn shadowless_contour(gray: &Mat, obj: &ObjectModel) -> opencv::Result<Option<Vec<Point>>> {
    let (w, h) = (gray.cols(), gray.rows());
    let pad = 12;
    let x0 = (obj.bbox.x - pad).max(0);
    let y0 = (obj.bbox.y - pad).max(0);
    let x1 = (obj.bbox.x + obj.bbox.width + pad).min(w);
    let y1 = (obj.bbox.y + obj.bbox.height + pad).min(h);
    let (rw, rh) = (x1 - x0, y1 - y0);
    let mut mask = Mat::new_rows_cols_with_default(rh, rw, core::CV_8UC1, Scalar::all(0.0))?;
    let mut cs: Vector<Vector<Point>> = Vector::new();
    cs.push(Vector::from_slice(&obj.contour));
    imgproc::draw_contours(
        &mut mask,
        &cs,
        0,
        Scalar::all(255.0),
        imgproc::FILLED,
        imgproc::LINE_8,
        &core::no_array(),
        i32::MAX,
        Point::new(-x0, -y0),
    )?;
    let mut inside: Vec<u8> = Vec::new();
    let mut outside: Vec<u8> = Vec::new();
    for r in 0..rh {
        let g = gray.at_row::<u8>(r + y0)?;
        let m = mask.at_row::<u8>(r)?;
        for c in 0..rw {
            let v = g[(c + x0) as usize];
            if m[c as usize] != 0 {
                inside.push(v);
            } else {
                outside.push(v);
            }
        }
    }
    if inside.len() < 50 || outside.len() < 50 {
        return Ok(None);
    }
    let median = |v: &mut Vec<u8>| {
        let k = v.len() / 2;
        *v.select_nth_unstable(k).1 as f64
    };
    let table = median(&mut outside);
    let obj_med = median(&mut inside.clone());
    // keep predicate
    let keep: Box<dyn Fn(u8) -> bool> = if obj_med > table + 10.0 {
        let t = 0.8 * table;
        Box::new(move |v: u8| v as f64 > t)
    } else if DARK_SHADOW_SPLIT && obj_med < table - 10.0 {
        // Otsu over the interior
        let mut hist = [0u64; 256];
        for &v in &inside {
            hist[v as usize] += 1;
        }
        let n = inside.len() as f64;
        let sum: f64 = hist
            .iter()
            .enumerate()
            .map(|(i, c)| i as f64 * *c as f64)
            .sum();
        let (mut wb, mut sb, mut best, mut thr) = (0.0, 0.0, -1.0, 0usize);
        for (i, c) in hist.iter().enumerate() {
            wb += *c as f64;
            if wb == 0.0 {
                continue;
            }
            let wf = n - wb;
            if wf == 0.0 {
                break;
            }
            sb += i as f64 * *c as f64;
            let mb = sb / wb;
            let mf = (sum - sb) / wf;
            let between = wb * wf * (mb - mf) * (mb - mf);
            if between > best {
                best = between;
                thr = i;
            }
        }
        let (mut c0, mut s0, mut c1, mut s1) = (0.0, 0.0, 0.0, 0.0);
        for (i, c) in hist.iter().enumerate() {
            if i <= thr {
                c0 += *c as f64;
                s0 += i as f64 * *c as f64;
            } else {
                c1 += *c as f64;
                s1 += i as f64 * *c as f64;
            }
        }
        if c0 == 0.0 || c1 == 0.0 {
            return Ok(None);
        }
        let (m0, m1) = (s0 / c0, s1 / c1);
        if !(m1 - m0 > 25.0 && m1 < table - 15.0 && c0 > 0.3 * n) {
            return Ok(None);
        }
        let t = thr as u8;
        Box::new(move |v: u8| v <= t)
    } else {
        return Ok(None);
    };
    let mut kept = Mat::new_rows_cols_with_default(rh, rw, core::CV_8UC1, Scalar::all(0.0))?;
    for r in 0..rh {
        let g = gray.at_row::<u8>(r + y0)?;
        let m = mask.at_row::<u8>(r)?;
        let k = kept.at_row_mut::<u8>(r)?;
        for c in 0..rw {
            if m[c as usize] != 0 && keep(g[(c + x0) as usize]) {
                k[c as usize] = 255;
            }
        }
    }
    let kernel =
        imgproc::get_structuring_element(imgproc::MORPH_RECT, Size::new(5, 5), Point::new(-1, -1))?;
    let mut closed = Mat::default();
    imgproc::morphology_ex(
        &kept,
        &mut closed,
        imgproc::MORPH_CLOSE,
        &kernel,
        Point::new(-1, -1),
        1,
        core::BORDER_CONSTANT,
        imgproc::morphology_default_border_value()?,
    )?;
    let out = super::region::external_contours(&closed, Point::new(x0, y0))?;
    let mut best: Option<(f64, Vector<Point>)> = None;
    for c in out.iter() {
        let a = imgproc::contour_area(&c, false)?;
        if best.as_ref().is_none_or(|(ba, _)| a > *ba) {
            best = Some((a, c));
        }
    }
    Ok(best.and_then(|(a, c)| (a >= 0.5 * obj.area_px && c.len() >= 8).then(|| c.to_vec())))
}
