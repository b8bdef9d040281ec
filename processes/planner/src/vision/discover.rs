//! Objects the thesis threshold never found (improved method). The adaptive mean threshold marks
//! only the darker side of sharp edges, so a bright or low-contrast object on a light table (a
//! striped highlighter, a pale remote control) can be missed whole. The planner then neither
//! grasps it nor keeps the fingers off it.
//!
//! Here the empty table is modelled over the whole image: its brightness, smoothed 5×5, is a
//! quadratic in the pixel coordinates (illumination fall-off and vignetting are smooth). The fit is
//! robust (iterated with a 2.5σ cut), so objects are its outliers. Pixels that differ from it by
//! more than the texture allows, outside the objects already modelled, are objects too. A dark
//! component right beside a modelled object is taken for its cast shadow and dropped.
//!
//! On a textured table a dull, untextured object top may not differ in brightness at all, only in
//! lacking the grain: [`smooth_surfaces`] finds it by its local texture energy.

use super::model::{self, ObjectModel};
use super::region::{external_contours, filled_mask, median, morph_rect};
use opencv::core::{self, Mat, Point, Scalar, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use rt_config::GraspConfig;
use std::borrow::Borrow;

/// Tuning of the whole-image table model.
#[derive(Debug, Clone, Copy)]
pub struct DiscoverParams {
    /// An object pixel differs from the table by at least this share of its brightness …
    pub min_contrast: f64,
    /// … and by this many robust σ of the smoothed table texture.
    pub sigma_k: f64,
    /// Known objects are grown by this much before the rest is searched (pixels).
    pub known_margin_px: i32,
    /// A discovered object has at least this area (square pixels; and the config minimum).
    pub min_area_px: f64,
    /// Every n-th pixel samples the table fit.
    pub sample_step: usize,
    /// Box filter before the comparison (pixels), against the grain of the table.
    pub blur_px: i32,
}

impl Default for DiscoverParams {
    fn default() -> Self {
        Self {
            min_contrast: 0.05,
            sigma_k: 3.0,
            known_margin_px: 6,
            min_area_px: 400.0,
            sample_step: 13,
            blur_px: 5,
        }
    }
}

/// The table's brightness: a quadratic in normalised pixel coordinates and the robust σ of the
/// smoothed image around it.
#[derive(Debug, Clone, Copy)]
pub struct TableSurface {
    coef: [f64; 6],
    w: f64,
    h: f64,
    pub sigma: f64,
}

impl TableSurface {
    fn basis(&self, c: f64, r: f64) -> [f64; 6] {
        let (x, y) = (c / self.w, r / self.h);
        [1.0, x, y, x * x, x * y, y * y]
    }

    /// Modelled table brightness at pixel (c, r).
    pub fn at(&self, c: f64, r: f64) -> f64 {
        let b = self.basis(c, r);
        (0..6).map(|k| self.coef[k] * b[k]).sum()
    }
}

fn solve6(samples: &[(f64, f64, f64)], surf: &TableSurface) -> Option<[f64; 6]> {
    let mut m = [[0.0f64; 6]; 6];
    let mut rhs = [0.0f64; 6];
    for &(c, r, v) in samples {
        let f = surf.basis(c, r);
        for i in 0..6 {
            rhs[i] += f[i] * v;
            for j in i..6 {
                m[i][j] += f[i] * f[j];
            }
        }
    }
    let m = nalgebra::Matrix6::from_fn(|i, j| if i <= j { m[i][j] } else { m[j][i] });
    let s = m.cholesky()?.solve(&nalgebra::Vector6::from(rhs));
    Some([s[0], s[1], s[2], s[3], s[4], s[5]])
}

/// Fits the table surface to the smoothed image `s`, leaving out pixels set in `exclude`.
pub fn fit_table(s: &Mat, exclude: &Mat, step: usize) -> opencv::Result<Option<TableSurface>> {
    let (w, h) = (s.cols(), s.rows());
    let sd = s.data_bytes()?;
    let ed = exclude.data_bytes()?;
    let mut samples: Vec<(f64, f64, f64)> = Vec::with_capacity(sd.len() / step + 1);
    for i in (0..sd.len()).step_by(step.max(1)) {
        if ed[i] == 0 {
            let (r, c) = (i as i32 / w, i as i32 % w);
            samples.push((c as f64, r as f64, sd[i] as f64));
        }
    }
    if samples.len() < 100 {
        return Ok(None);
    }
    let mut surf = TableSurface {
        coef: [0.0; 6],
        w: w as f64,
        h: h as f64,
        sigma: 0.0,
    };
    // start flat at the median: the objects may be a large minority of the samples
    surf.coef[0] = median(&mut samples.iter().map(|q| q.2).collect::<Vec<_>>());
    let mut kept = samples.clone();
    for _ in 0..5 {
        let mut res: Vec<f64> = kept
            .iter()
            .map(|&(c, r, v)| (v - surf.at(c, r)).abs())
            .collect();
        surf.sigma = 1.4826 * median(&mut res).max(0.3);
        let cut = 2.5 * surf.sigma;
        kept = samples
            .iter()
            .copied()
            .filter(|&(c, r, v)| (v - surf.at(c, r)).abs() <= cut)
            .collect();
        if kept.len() < 100 {
            return Ok(None);
        }
        match solve6(&kept, &surf) {
            Some(c) => surf.coef = c,
            None => return Ok(None),
        }
    }
    let _ = h;
    Ok(Some(surf))
}

/// The frame smoothed, the known objects' mask (filled, grown by the margin) and the table
/// surface fitted outside them.
fn table_and_known<K: Borrow<ObjectModel>>(
    gray: &Mat,
    known: &[K],
    p: &DiscoverParams,
) -> opencv::Result<(Mat, Mat, Option<TableSurface>)> {
    let (w, h) = (gray.cols(), gray.rows());
    let mut smooth = Mat::default();
    imgproc::blur(
        gray,
        &mut smooth,
        Size::new(p.blur_px, p.blur_px),
        Point::new(-1, -1),
        core::BORDER_REPLICATE,
    )?;
    // the known objects, filled and grown
    let mut known_mask = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0))?;
    if !known.is_empty() {
        let polys: Vector<Vector<Point>> = known
            .iter()
            .map(|m| Vector::<Point>::from_slice(&m.borrow().contour))
            .collect();
        imgproc::fill_poly(
            &mut known_mask,
            &polys,
            Scalar::all(255.0),
            imgproc::LINE_8,
            0,
            Point::new(0, 0),
        )?;
        known_mask = morph_rect(
            &known_mask,
            imgproc::MORPH_DILATE,
            2 * p.known_margin_px + 1,
        )?;
    }
    let surf = fit_table(&smooth, &known_mask, p.sample_step)?;
    Ok((smooth, known_mask, surf))
}

/// The outer contours of every region that differs from the table (the known objects included,
/// not only what they miss), closed 9 × 9: an object's whole extent where the thesis threshold
/// and the local region saw a fragment of a low-contrast object.
pub fn deviating_regions<K: Borrow<ObjectModel>>(
    gray: &Mat,
    known: &[K],
    p: &DiscoverParams,
) -> opencv::Result<Vec<Vec<Point>>> {
    let (smooth, _, surf) = table_and_known(gray, known, p)?;
    let Some(surf) = surf else {
        return Ok(Vec::new());
    };
    let (any, _) = deviations(&smooth, &surf, p, None)?;
    let closed = open_close(&any)?;
    let contours = external_contours(&closed, Point::new(0, 0))?;
    Ok(contours.iter().map(|c| c.to_vec()).collect())
}

/// Local texture energy: the squared gradient of the frame blurred with σ = 1.1 px (against the
/// pixel noise), averaged over [`ENERGY_BOX_PX`]².
fn texture_energy(gray: &Mat) -> opencv::Result<Mat> {
    let mut g = Mat::default();
    gray.convert_to(&mut g, core::CV_32F, 1.0, 0.0)?;
    let mut f = Mat::default();
    imgproc::gaussian_blur(
        &g,
        &mut f,
        Size::new(0, 0),
        1.1,
        1.1,
        core::BORDER_REPLICATE,
    )?;
    let (mut gx, mut gy) = (Mat::default(), Mat::default());
    imgproc::sobel(
        &f,
        &mut gx,
        core::CV_32F,
        1,
        0,
        3,
        1.0,
        0.0,
        core::BORDER_REPLICATE,
    )?;
    imgproc::sobel(
        &f,
        &mut gy,
        core::CV_32F,
        0,
        1,
        3,
        1.0,
        0.0,
        core::BORDER_REPLICATE,
    )?;
    let (mut gx2, mut gy2, mut sum) = (Mat::default(), Mat::default(), Mat::default());
    core::multiply(&gx, &gx, &mut gx2, 1.0, -1)?;
    core::multiply(&gy, &gy, &mut gy2, 1.0, -1)?;
    core::add(&gx2, &gy2, &mut sum, &core::no_array(), -1)?;
    let mut e = Mat::default();
    imgproc::blur(
        &sum,
        &mut e,
        Size::new(ENERGY_BOX_PX, ENERGY_BOX_PX),
        Point::new(-1, -1),
        core::BORDER_REPLICATE,
    )?;
    Ok(e)
}

/// Window of the texture energy (pixels).
const ENERGY_BOX_PX: i32 = 15;
/// Below this share of the table's median texture energy a surface is smooth …
const SMOOTH_ENERGY_RATIO: f32 = 0.2;
/// … and the table must be this much more textured than a smooth surface's noise floor for the
/// cue to mean anything (median energy, grey levels² per pixel²).
const MIN_TABLE_ENERGY: f32 = 4.0;

/// Smooth surfaces on a textured table: outer contours of the components, outside the known
/// objects, whose texture energy is below `SMOOTH_ENERGY_RATIO` (0.2) of the table's median and which
/// are not darker than the table (a shadow keeps the grain, only dimmed; a dark smooth region is
/// an object the threshold already sees). Grown by half the energy window, which the strong edge
/// of an object's wall eats. A low-contrast, untextured object top (a dull red box on light wood)
/// differs from the table in nothing else. Larger first.
pub fn smooth_surfaces<K: Borrow<ObjectModel>>(
    gray: &Mat,
    known: &[K],
    p: &DiscoverParams,
) -> opencv::Result<Vec<Vec<Point>>> {
    let (w, h) = (gray.cols(), gray.rows());
    let (smooth, known_mask, surf) = table_and_known(gray, known, p)?;
    let Some(surf) = surf else {
        return Ok(Vec::new());
    };
    let energy = texture_energy(gray)?;
    let ed = energy.data_typed::<f32>()?;
    let kd = known_mask.data_bytes()?;
    let mut table: Vec<f32> = (0..ed.len())
        .step_by(p.sample_step)
        .filter(|&i| kd[i] == 0)
        .map(|i| ed[i])
        .collect();
    if table.len() < 100 {
        return Ok(Vec::new());
    }
    let mid = table.len() / 2;
    let median = *table.select_nth_unstable_by(mid, f32::total_cmp).1;
    if median < MIN_TABLE_ENERGY {
        return Ok(Vec::new());
    }
    let cut = median * SMOOTH_ENERGY_RATIO;
    let mut mask = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0))?;
    {
        let sd = smooth.data_bytes()?;
        let md = mask.data_bytes_mut()?;
        for r in 0..h {
            for c in 0..w {
                let i = (r * w + c) as usize;
                if kd[i] != 0 || ed[i] >= cut {
                    continue;
                }
                let t = surf.at(c as f64, r as f64);
                let thr = (p.sigma_k * surf.sigma).max(p.min_contrast * t.max(1.0));
                if sd[i] as f64 >= t - thr {
                    md[i] = 255;
                }
            }
        }
    }
    let grown = morph_rect(
        &open_close(&mask)?,
        imgproc::MORPH_DILATE,
        ENERGY_BOX_PX / 2 * 2 - 1,
    )?;
    let contours = external_contours(&grown, Point::new(0, 0))?;
    let mut out: Vec<(f64, Vec<Point>)> = Vec::new();
    for c in contours.iter() {
        let a = imgproc::contour_area(&c, false)?;
        if a >= p.min_area_px {
            out.push((a, c.to_vec()));
        }
    }
    out.sort_by(|a, b| b.0.total_cmp(&a.0));
    Ok(out.into_iter().map(|(_, c)| c).collect())
}

/// Specks removed (open 3 × 3), gaps bridged (close 9 × 9).
fn open_close(mask: &Mat) -> opencv::Result<Mat> {
    morph_rect(
        &morph_rect(mask, imgproc::MORPH_OPEN, 3)?,
        imgproc::MORPH_CLOSE,
        9,
    )
}

/// The pixels of the smoothed frame that differ from the table surface (`any`) and those of them
/// brighter than it (`bright`), outside `exclude` when given.
fn deviations(
    smooth: &Mat,
    surf: &TableSurface,
    p: &DiscoverParams,
    exclude: Option<&Mat>,
) -> opencv::Result<(Mat, Mat)> {
    let (w, h) = (smooth.cols(), smooth.rows());
    let mut bright = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0))?;
    let mut any = bright.clone();
    {
        let sd = smooth.data_bytes()?;
        let kd = match exclude {
            Some(m) => Some(m.data_bytes()?),
            None => None,
        };
        let bd = bright.data_bytes_mut()?;
        let ad = any.data_bytes_mut()?;
        for r in 0..h {
            for c in 0..w {
                let i = (r * w + c) as usize;
                if kd.is_some_and(|k| k[i] != 0) {
                    continue;
                }
                let t = surf.at(c as f64, r as f64);
                let thr = (p.sigma_k * surf.sigma).max(p.min_contrast * t.max(1.0));
                let v = sd[i] as f64;
                if v > t + thr {
                    bd[i] = 255;
                    ad[i] = 255;
                } else if v < t - thr {
                    ad[i] = 255;
                }
            }
        }
    }
    Ok((any, bright))
}

/// Objects in `gray` that none of `known` covers (larger first).
pub fn unmodelled_objects<K: Borrow<ObjectModel>>(
    gray: &Mat,
    known: &[K],
    cfg: &GraspConfig,
    p: &DiscoverParams,
) -> opencv::Result<Vec<ObjectModel>> {
    let (w, h) = (gray.cols(), gray.rows());
    let (smooth, known_mask, surf) = table_and_known(gray, known, p)?;
    let Some(surf) = surf else {
        return Ok(Vec::new());
    };
    // deviating pixels outside the known objects; each remembers its sign
    let (any, bright) = deviations(&smooth, &surf, p, Some(&known_mask))?;
    let closed = open_close(&any)?;
    let contours = external_contours(&closed, Point::new(0, 0))?;
    let area_cfg = GraspConfig {
        min_object_area_px: cfg.min_object_area_px.max(p.min_area_px),
        ..cfg.clone()
    };
    let found = model::objects_from_contours(&contours, w, h, &area_cfg)?;
    // a mostly dark component next to a known object is its shadow
    let touch = morph_rect(
        &known_mask,
        imgproc::MORPH_DILATE,
        2 * (p.known_margin_px + 3) + 1,
    )?;
    let mut out = Vec::new();
    for m in found {
        let (mut n, mut nb, mut near) = (0usize, 0usize, false);
        let single = filled_mask(w, h, &m.contour)?;
        let b = m.bbox;
        for r in b.y..b.y + b.height {
            let srow = single.at_row::<u8>(r)?;
            let brow = bright.at_row::<u8>(r)?;
            let arow = any.at_row::<u8>(r)?;
            let trow = touch.at_row::<u8>(r)?;
            for c in b.x..b.x + b.width {
                let c = c as usize;
                if srow[c] == 0 {
                    continue;
                }
                near |= trow[c] != 0;
                if arow[c] != 0 {
                    n += 1;
                    if brow[c] != 0 {
                        nb += 1;
                    }
                }
            }
        }
        let mostly_dark = (nb as f64) < 0.3 * n as f64;
        if near && mostly_dark {
            continue;
        }
        out.push(m);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 320 × 240 table: brightness falling off towards the corners (vignetting), a wood-like
    /// grain of ±3 grey levels, and rectangles [x0, x1) × [y0, y1) of the given grey.
    /// `[x0, y0, x1, y1)` in pixels and the grey level.
    type GreyRect = ((i32, i32, i32, i32), f64);

    fn table(rects: &[GreyRect]) -> Mat {
        let (w, h) = (320, 240);
        let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        for r in 0..h {
            for c in 0..w {
                let (x, y) = (c as f64 / w as f64 - 0.5, r as f64 / h as f64 - 0.5);
                let grain = 3.0 * ((r as f64 * 0.9 + 4.0 * (c as f64 * 0.05).sin()).sin());
                let mut v = 160.0 * (1.0 - 0.5 * (x * x + y * y)) + grain;
                for &((x0, y0, x1, y1), g) in rects {
                    if c >= x0 && c < x1 && r >= y0 && r < y1 {
                        v = g + 0.3 * grain;
                    }
                }
                *m.at_2d_mut::<u8>(r, c).unwrap() = v.round().clamp(0.0, 255.0) as u8;
            }
        }
        m
    }

    fn model_of_rect(x0: i32, y0: i32, x1: i32, y1: i32) -> ObjectModel {
        let mut c: Vec<Point> = Vec::new();
        c.extend((x0..x1).map(|x| Point::new(x, y0)));
        c.extend((y0..y1).map(|y| Point::new(x1 - 1, y)));
        c.extend((x0..x1).rev().map(|x| Point::new(x, y1 - 1)));
        c.extend((y0..y1).rev().map(|y| Point::new(x0, y)));
        let cv: Vector<Vector<Point>> = Vector::from_iter([Vector::from_slice(&c)]);
        let cfg = GraspConfig::default();
        model::objects_from_contours(&cv, 320, 240, &cfg)
            .unwrap()
            .remove(0)
    }

    #[test]
    fn the_table_surface_fits_the_empty_table_to_its_texture() {
        let img = table(&[]);
        let none =
            Mat::new_rows_cols_with_default(240, 320, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        let mut s = Mat::default();
        imgproc::blur(
            &img,
            &mut s,
            Size::new(5, 5),
            Point::new(-1, -1),
            core::BORDER_REPLICATE,
        )
        .unwrap();
        let t = fit_table(&s, &none, 7).unwrap().expect("a fit");
        assert!(t.sigma < 3.0, "σ {}", t.sigma);
        for (c, r) in [(160.0, 120.0), (5.0, 5.0), (310.0, 230.0)] {
            let x: f64 = c / 320.0 - 0.5;
            let y: f64 = r / 240.0 - 0.5;
            let truth = 160.0 * (1.0 - 0.5 * (x * x + y * y));
            assert!(
                (t.at(c, r) - truth).abs() < 2.5,
                "({c}, {r}): {} vs {truth}",
                t.at(c, r)
            );
        }
        assert!(
            unmodelled_objects(
                &img,
                &[] as &[ObjectModel],
                &GraspConfig::default(),
                &DiscoverParams::default()
            )
            .unwrap()
            .is_empty(),
            "the grain alone is no object"
        );
    }

    #[test]
    fn a_smooth_top_as_bright_as_the_textured_table_is_a_smooth_surface_and_a_dark_one_is_not() {
        // at 130–190 the table is about 150–158 grey; the top differs only by lacking the grain
        let img = table(&[((130, 80, 190, 140), 155.0), ((30, 150, 90, 200), 70.0)]);
        let found =
            smooth_surfaces(&img, &[] as &[ObjectModel], &DiscoverParams::default()).unwrap();
        assert_eq!(found.len(), 1, "{} surfaces", found.len());
        let cv = Vector::<Point>::from_slice(&found[0]);
        let b = imgproc::bounding_rect(&cv).unwrap();
        for (got, want) in [
            (b.x, 130),
            (b.y, 80),
            (b.x + b.width, 190),
            (b.y + b.height, 140),
        ] {
            assert!((got - want).abs() <= 8, "bounds {b:?}");
        }
        // a known object's pixels are not searched
        let known = [model_of_rect(130, 80, 190, 140)];
        assert!(
            smooth_surfaces(&img, &known, &DiscoverParams::default())
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn an_untextured_table_has_no_smooth_surfaces() {
        let mut img =
            Mat::new_rows_cols_with_default(240, 320, core::CV_8UC1, Scalar::all(150.0)).unwrap();
        imgproc::rectangle(
            &mut img,
            core::Rect::new(130, 80, 60, 60),
            Scalar::all(152.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
        assert!(
            smooth_surfaces(&img, &[] as &[ObjectModel], &DiscoverParams::default())
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn a_faint_object_nobody_modelled_is_found_and_a_modelled_one_is_not() {
        // 12 % brighter than the table: a pale object
        let img = table(&[((200, 60, 260, 90), 175.0), ((60, 140, 130, 170), 70.0)]);
        let cfg = GraspConfig::default();
        let p = DiscoverParams::default();
        let found = unmodelled_objects(&img, &[] as &[ObjectModel], &cfg, &p).unwrap();
        assert_eq!(
            found.len(),
            2,
            "{:?}",
            found.iter().map(|m| m.bbox).collect::<Vec<_>>()
        );
        let pale = found
            .iter()
            .find(|m| m.centroid_px[0] > 160.0)
            .expect("the pale object");
        assert!(
            (pale.centroid_px[0] - 229.5).abs() < 2.0 && (pale.centroid_px[1] - 74.5).abs() < 2.0
        );
        assert!(
            (pale.area_px - 1800.0).abs() < 300.0,
            "area {}",
            pale.area_px
        );
        // once the dark one is modelled, only the pale one is new
        let known = [model_of_rect(60, 140, 130, 170)];
        let found = unmodelled_objects(&img, &known, &cfg, &p).unwrap();
        assert_eq!(found.len(), 1);
        assert!(found[0].centroid_px[0] > 160.0);
    }

    #[test]
    fn a_low_contrast_object_is_one_deviating_region_whether_modelled_or_not() {
        // 8 % darker than the table, as the letter opener is
        let img = table(&[((80, 100, 240, 124), 136.0)]);
        let p = DiscoverParams::default();
        let fragment = [model_of_rect(80, 100, 240, 104)];
        for known in [&[][..], &fragment[..]] {
            let regions = deviating_regions(&img, known, &p).unwrap();
            let areas: Vec<f64> = regions
                .iter()
                .map(|c| imgproc::contour_area(&Vector::<Point>::from_slice(c), false).unwrap())
                .filter(|a| *a > 100.0)
                .collect();
            assert_eq!(areas.len(), 1, "{areas:?}");
            assert!((areas[0] - 160.0 * 24.0).abs() < 600.0, "area {}", areas[0]);
        }
    }

    #[test]
    fn a_dark_region_beside_a_modelled_object_is_its_shadow() {
        // an object (modelled) and a darker band right beside it: its cast shadow
        let img = table(&[((100, 80, 160, 120), 200.0), ((160, 84, 180, 124), 120.0)]);
        let known = [model_of_rect(100, 80, 160, 120)];
        let found = unmodelled_objects(
            &img,
            &known,
            &GraspConfig::default(),
            &DiscoverParams::default(),
        )
        .unwrap();
        assert!(
            found.is_empty(),
            "{:?}",
            found.iter().map(|m| m.bbox).collect::<Vec<_>>()
        );
        // the same dark band away from every object is an object
        let img = table(&[((100, 80, 160, 120), 200.0), ((220, 150, 240, 190), 120.0)]);
        let found = unmodelled_objects(
            &img,
            &known,
            &GraspConfig::default(),
            &DiscoverParams::default(),
        )
        .unwrap();
        assert_eq!(found.len(), 1);
    }
}
