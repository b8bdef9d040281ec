//! Stage `refine` (improved method): the thesis contours become regions against the table
//! (`vision::region`). Fragments of one object merge, two objects grown together do not
//! (`MERGED_REGION_SOLIDITY`); a region that was a fragment grows to the object's whole extent in
//! a whole-image table model (`vision::discover`); a dull top that only lacks the table's grain
//! joins the wall the threshold saw (`attach_smooth_tops`); objects the threshold missed whole are
//! found against the table model, and the thesis contours of their print, shadow and walls merge
//! into them.

use super::object::{ObjectRecord, Refined};
use crate::vision::camera::Camera;
use crate::vision::model::ObjectModel;
use crate::vision::{discover, region};
use nalgebra::Point3;
use opencv::core::Mat;
use opencv::prelude::*;
use rt_config::GraspConfig;

/// A region of the whole-image comparison this many times the object's region means the object's
/// region was a fragment.
const FRAGMENT_RATIO: f64 = 2.0;

/// Below this solidity (area over convex-hull area) a region that swallowed another object's
/// centroid is two objects, not one object's fragments.
const MERGED_REGION_SOLIDITY: f64 = 0.8;
/// … when both thesis contours already were at least this share of it (a fragment is smaller).
const WHOLE_SHARE: f64 = 0.3;

/// Whether the image point q lies inside or on the contour.
fn contains_px(c: &opencv::core::Vector<opencv::core::Point>, q: [f64; 2]) -> opencv::Result<bool> {
    opencv::imgproc::point_polygon_test(
        c,
        opencv::core::Point2f::new(q[0] as f32, q[1] as f32),
        false,
    )
    .map(|d| d >= 0.0)
}

fn pixel_solidity(contour: &[opencv::core::Point]) -> f64 {
    let pts: Vec<[f64; 2]> = contour.iter().map(|p| [p.x as f64, p.y as f64]).collect();
    super::geom::solidity(&pts)
}

/// Direction in the image from the object towards its cast shadow, when the light is calibrated.
fn shadow_dir(cam: &Camera, light: [f64; 3], m: &ObjectModel) -> Option<[f64; 2]> {
    if light[2] <= 0.0 {
        return None;
    }
    let p = cam.pixel_to_table(m.centroid_px[0], m.centroid_px[1], 0.0)?;
    let d = [p.x - light[0], p.y - light[1]];
    let l = d[0].hypot(d[1]);
    if l < 1e-6 {
        return None;
    }
    let q = Point3::new(p.x + 0.01 * d[0] / l, p.y + 0.01 * d[1] / l, 0.0);
    let (u0, v0) = cam.table_to_pixel(&Point3::new(p.x, p.y, 0.0))?;
    let (u1, v1) = cam.table_to_pixel(&q)?;
    let n = (u1 - u0).hypot(v1 - v0);
    (n > 1e-9).then(|| [(u1 - u0) / n, (v1 - v0) / n])
}

fn models(recs: &[ObjectRecord]) -> Vec<&ObjectModel> {
    recs.iter().map(|r| &r.model).collect()
}

/// The improved method's object regions: the thesis contour of every object is replaced by its
/// region against the table, the cast shadow removed.
pub fn refine(
    gray: &Mat,
    cam: &Camera,
    cfg: &GraspConfig,
    recs: &mut Vec<ObjectRecord>,
) -> opencv::Result<()> {
    let light = cfg.light_pos_m;
    let thesis: Vec<ObjectModel> = recs.iter().map(|r| r.model.clone()).collect();
    for r in recs.iter_mut() {
        let rp = region::RegionParams {
            shadow_dir_px: shadow_dir(cam, light, &r.model),
            ..Default::default()
        };
        if let Some(reg) = region::object_region(gray, &r.model, &rp)? {
            r.refined = Refined {
                polarity: Some(reg.polarity),
                shadow_removed: reg.shadow_removed,
            };
            region::apply(&mut r.model, reg.contour)?;
        }
    }
    merge_fragments(recs, Some(&thesis))?;
    // a region far larger than the object's, around its centroid and no other's, in the whole-
    // image comparison with the table: the local step saw a fragment of a low-contrast object
    let regions = discover::deviating_regions(gray, &models(recs), &Default::default())?;
    let whole: Vec<opencv::core::Vector<opencv::core::Point>> = regions
        .into_iter()
        .map(|c| opencv::core::Vector::from_slice(&c))
        .collect();
    let centroids: Vec<[f64; 2]> = recs.iter().map(|r| r.model.centroid_px).collect();
    for i in 0..recs.len() {
        for c in &whole {
            if !contains_px(c, centroids[i])? {
                continue;
            }
            let area = opencv::imgproc::contour_area(c, false)?;
            let alone = centroids
                .iter()
                .enumerate()
                .all(|(j, q)| j == i || !contains_px(c, *q).unwrap_or(true));
            if alone && area >= FRAGMENT_RATIO * recs[i].model.area_px {
                region::apply(&mut recs[i].model, c.to_vec())?;
                recs[i].refined = Refined::default();
            }
            break;
        }
    }
    attach_smooth_tops(gray, cam, recs)?;
    let first_discovered = recs.len();
    // objects the threshold missed whole
    for mut m in discover::unmodelled_objects(gray, &models(recs), cfg, &Default::default())? {
        let rp = region::RegionParams {
            shadow_dir_px: shadow_dir(cam, light, &m),
            ..Default::default()
        };
        let area = m.area_px;
        let mut refined = Refined::default();
        if let Some(reg) = region::object_region(gray, &m, &rp)? {
            let mut grown = m.clone();
            region::apply(&mut grown, reg.contour)?;
            if grown.area_px >= 0.6 * area {
                m = grown;
                refined = Refined {
                    polarity: Some(reg.polarity),
                    shadow_removed: reg.shadow_removed,
                };
            }
        }
        let mut r = ObjectRecord::new(m);
        r.area_before_px = area;
        r.refined = refined;
        recs.push(r);
    }
    drop_shadows_of_discovered(gray, cam, light, recs, first_discovered)?;
    // a discovered object may hold thesis contours that were only its texture or print
    merge_fragments(recs, None)
}

/// A smooth surface this close to an object's region belongs to it (pixels) …
const TOP_TOUCH_PX: i32 = 12;
/// … when it is at least this share of the region's area.
const MIN_TOP_SHARE: f64 = 0.5;

/// A dull object's top may differ from a textured table only by lacking its grain: the thesis
/// threshold and the region step then see the object's dark wall and shadow alone. A smooth
/// surface (`discover::smooth_surfaces`) that touches exactly one non-bright object's region, on
/// the side away from the camera's nadir (a higher face images further from it than the wall
/// below it), is that object's top: its region becomes the top, a top-only region like a bright
/// object's, which the stereo height projects without walls or shadow.
fn attach_smooth_tops(gray: &Mat, cam: &Camera, recs: &mut [ObjectRecord]) -> opencv::Result<()> {
    use opencv::core::{Point, Vector};
    use opencv::imgproc;
    if recs.is_empty() {
        return Ok(());
    }
    let tops = discover::smooth_surfaces(gray, &models(recs), &Default::default())?;
    if tops.is_empty() {
        return Ok(());
    }
    let e = cam.centre_table;
    let Some(nadir) = cam.table_to_pixel(&Point3::new(e.x, e.y, 0.0)) else {
        return Ok(());
    };
    let (w, h) = (gray.cols(), gray.rows());
    let mut taken = vec![false; recs.len()];
    for top in tops {
        // the top grown by the touching distance; a region touches it when its outline enters it
        let grown = region::morph_rect(
            &region::filled_mask(w, h, &top)?,
            imgproc::MORPH_DILATE,
            2 * TOP_TOUCH_PX + 1,
        )?;
        let mut touching = Vec::new();
        for (i, r) in recs.iter().enumerate() {
            let mut hit = false;
            for p in &r.model.contour {
                if *grown.at_2d::<u8>(p.y, p.x)? != 0 {
                    hit = true;
                    break;
                }
            }
            if hit {
                touching.push(i);
            }
        }
        let [i] = touching[..] else {
            continue;
        };
        if taken[i] || recs[i].refined.bright() {
            continue;
        }
        let cv = Vector::<Point>::from_slice(&top);
        let mo = imgproc::moments(&cv, false)?;
        if mo.m00 < MIN_TOP_SHARE * recs[i].model.area_px {
            continue;
        }
        let tc = [mo.m10 / mo.m00, mo.m01 / mo.m00];
        let oc = recs[i].model.centroid_px;
        let outward = (tc[0] - oc[0]) * (oc[0] - nadir.0) + (tc[1] - oc[1]) * (oc[1] - nadir.1);
        if outward <= 0.0 {
            continue;
        }
        region::apply(&mut recs[i].model, top)?;
        recs[i].refined = Refined {
            polarity: Some(region::Polarity::Bright),
            shadow_removed: false,
        };
        taken[i] = true;
    }
    Ok(())
}

/// Height of the tallest object whose cast shadow a discovered object's neighbour may be.
const SHADOW_SEARCH_HEIGHT_M: f64 = 0.12;
/// Band around a discovered object's top in which its visible walls lie (pixels).
const WALL_BAND_PX: i32 = 7;
/// Share of a neighbour's pixels inside the sweep that makes it the shadow or wall.
const SHADOW_SHARE: f64 = 0.9;

/// A bright object the thesis threshold missed is found by `discover`, but its cast shadow and its
/// darker walls were thesis objects of their own, so they stood beside it as neighbours. A
/// non-bright thesis object that lies (at least [`SHADOW_SHARE`] of it) in the discovered
/// object's top swept away from the light by the shadow of a [`SHADOW_SEARCH_HEIGHT_M`] object,
/// or in a [`WALL_BAND_PX`] band around it, and is smaller than it, is that shadow or wall.
fn drop_shadows_of_discovered(
    gray: &Mat,
    cam: &Camera,
    light: [f64; 3],
    recs: &mut Vec<ObjectRecord>,
    first_discovered: usize,
) -> opencv::Result<()> {
    use opencv::core::{self, Point, Scalar};
    use opencv::imgproc;
    if first_discovered >= recs.len() || light[2] <= SHADOW_SEARCH_HEIGHT_M {
        return Ok(());
    }
    let (w, h) = (gray.cols(), gray.rows());
    let mut drop = vec![false; recs.len()];
    for d in first_discovered..recs.len() {
        if !recs[d].refined.bright() {
            continue;
        }
        let md = &recs[d].model;
        let Some(c) = cam.pixel_to_table(md.centroid_px[0], md.centroid_px[1], 0.0) else {
            continue;
        };
        let k = SHADOW_SEARCH_HEIGHT_M / (light[2] - SHADOW_SEARCH_HEIGHT_M);
        let tip = Point3::new(c.x + (c.x - light[0]) * k, c.y + (c.y - light[1]) * k, 0.0);
        let (Some((u0, v0)), Some((u1, v1))) = (
            cam.table_to_pixel(&Point3::new(c.x, c.y, 0.0)),
            cam.table_to_pixel(&tip),
        ) else {
            continue;
        };
        let len = (u1 - u0).hypot(v1 - v0);
        let steps = (len / 2.0).ceil().max(1.0) as i32;
        let mut sweep = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0))?;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (dx, dy) = (
                ((u1 - u0) * t).round() as i32,
                ((v1 - v0) * t).round() as i32,
            );
            region::fill_contour(&mut sweep, &md.contour, Point::new(dx, dy))?;
        }
        let sweep = region::morph_rect(&sweep, imgproc::MORPH_DILATE, 2 * WALL_BAND_PX + 1)?;
        for k in 0..first_discovered {
            if drop[k] || recs[k].refined.bright() || recs[k].model.area_px >= md.area_px {
                continue;
            }
            let mk = region::filled_mask(w, h, &recs[k].model.contour)?;
            let total = core::count_non_zero(&mk)?;
            let mut inside = Mat::default();
            core::bitwise_and(&mk, &sweep, &mut inside, &core::no_array())?;
            if total > 0 && core::count_non_zero(&inside)? as f64 >= SHADOW_SHARE * total as f64 {
                drop[k] = true;
            }
        }
    }
    let mut it = drop.iter();
    recs.retain(|_| !*it.next().unwrap_or(&false));
    Ok(())
}

/// Fragments of one object (several thesis contours) grow into the same region: of regions that
/// contain each other's centroid the largest stays. When both were already whole objects (their
/// areas before the region replaced their contours) and the region is not compact, the region has
/// grown over two objects side by side and both keep their thesis contours (`thesis`, aligned
/// with `recs`).
fn merge_fragments(
    recs: &mut Vec<ObjectRecord>,
    thesis: Option<&[ObjectModel]>,
) -> opencv::Result<()> {
    let n = recs.len();
    let mut keep = vec![true; n];
    let mut revert = vec![false; n];
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| recs[b].model.area_px.total_cmp(&recs[a].model.area_px));
    for (k, &i) in order.iter().enumerate() {
        if !keep[i] {
            continue;
        }
        let ci = opencv::core::Vector::<opencv::core::Point>::from_slice(&recs[i].model.contour);
        for &j in &order[k + 1..] {
            if !keep[j] {
                continue;
            }
            if contains_px(&ci, recs[j].model.centroid_px)? {
                let region_area = recs[i].model.area_px;
                let both_whole = recs[i].area_before_px >= WHOLE_SHARE * region_area
                    && recs[j].area_before_px >= WHOLE_SHARE * region_area;
                if !both_whole || pixel_solidity(&recs[i].model.contour) >= MERGED_REGION_SOLIDITY {
                    keep[j] = false;
                } else {
                    revert[i] = true;
                    revert[j] = true;
                }
            }
        }
    }
    if let Some(thesis) = thesis {
        for i in 0..n {
            if revert[i] {
                recs[i].model = thesis[i].clone();
                recs[i].refined = Refined::default();
            }
        }
    }
    let mut it = keep.iter();
    recs.retain(|_| *it.next().unwrap_or(&true));
    Ok(())
}
