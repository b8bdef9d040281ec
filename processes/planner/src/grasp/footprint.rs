//! The object's footprint on the table from its image contour: projection at the top height, the
//! parallax correction (the silhouette projected at the top ∩ projected at the table keeps only the
//! prism's footprint, removing the visible side wall), and the height from two frames.

use super::geom::{self, P2};
use crate::vision::camera::Camera;
use crate::vision::model::ObjectModel;
use opencv::core::{self, Mat, Point, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use std::borrow::Borrow;

/// The contour simplified to a polygon (pixels), every vertex within `eps_px` of the contour.
pub fn simplified_contour(obj: &ObjectModel, eps_px: f64) -> opencv::Result<Vec<Point>> {
    let c = Vector::<Point>::from_slice(&obj.contour);
    let mut out = Vector::<Point>::new();
    imgproc::approx_poly_dp(&c, &mut out, eps_px, true)?;
    Ok(out.to_vec())
}

/// Projects pixel-polygon vertices onto the plane z = h (table frame).
pub fn project(poly_px: &[Point], cam: &Camera, h: f64) -> Option<Vec<P2>> {
    poly_px
        .iter()
        .map(|p| {
            cam.pixel_to_table(p.x as f64, p.y as f64, h)
                .map(|q| [q.x, q.y])
        })
        .collect()
}

/// The estimated footprint polygon (counter-clockwise, table frame). With `h > 0` the silhouette
/// projected at the top height is intersected with the silhouette projected at the table, which
/// removes the side wall the camera sees on tall objects off the optical axis. With `top_only`
/// the silhouette is the top face alone (a bright object's region, whose darker walls are not in
/// it): it is projected at the top height only, since the intersection would cut the top by the
/// parallax band.
pub fn footprint(
    obj: &ObjectModel,
    cam: &Camera,
    h: f64,
    top_only: bool,
) -> opencv::Result<Option<Vec<P2>>> {
    let simple = simplified_contour(obj, 1.2)?;
    let Some(top) = project(&simple, cam, h) else {
        return Ok(None);
    };
    if h <= 1e-4 || top_only {
        return Ok(Some(ccw(top)));
    }
    let Some(bottom) = project(&simple, cam, 0.0) else {
        return Ok(None);
    };
    // raster intersection on a 0.5 mm table grid
    let mut b = geom::bounds(&top);
    let bb = geom::bounds(&bottom);
    b = [
        b[0].min(bb[0]),
        b[1].min(bb[1]),
        b[2].max(bb[2]),
        b[3].max(bb[3]),
    ];
    let span = (b[2] - b[0]).max(b[3] - b[1]);
    let res = (span / 900.0).max(0.0005);
    Ok(Some(match raster_intersection(&top, &bottom, b, res, 4)? {
        Some((_, poly)) => poly,
        None => ccw(top),
    }))
}

/// The largest region of `a ∩ b` rasterised on a grid of `res` metres over `bounds` (which hold
/// `a`; what of `b` lies outside is cut) with 2 cells before and `pad` − 2 after, simplified to 0.8
/// cells, counter-clockwise, and its area (m²); `None` when it is empty or degenerate.
fn raster_intersection(
    a: &[P2],
    b: &[P2],
    bounds: [f64; 4],
    res: f64,
    pad: i32,
) -> opencv::Result<Option<(f64, Vec<P2>)>> {
    let w = ((bounds[2] - bounds[0]) / res).ceil() as i32 + pad;
    let hh = ((bounds[3] - bounds[1]) / res).ceil() as i32 + pad;
    let to_grid = |p: &P2| {
        Point::new(
            ((p[0] - bounds[0]) / res).round() as i32 + 2,
            ((p[1] - bounds[1]) / res).round() as i32 + 2,
        )
    };
    let fill = |poly: &[P2]| -> opencv::Result<Mat> {
        let mut m = Mat::new_rows_cols_with_default(hh, w, core::CV_8UC1, Scalar::all(0.0))?;
        let mut pts: Vector<Vector<Point>> = Vector::new();
        pts.push(poly.iter().map(to_grid).collect());
        imgproc::fill_poly(
            &mut m,
            &pts,
            Scalar::all(255.0),
            imgproc::LINE_8,
            0,
            Point::new(0, 0),
        )?;
        Ok(m)
    };
    let mut both = Mat::default();
    core::bitwise_and(&fill(a)?, &fill(b)?, &mut both, &core::no_array())?;
    let mut cs: Vector<Vector<Point>> = Vector::new();
    imgproc::find_contours(
        &both,
        &mut cs,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_SIMPLE,
        Point::new(0, 0),
    )?;
    let mut best: Option<(f64, Vector<Point>)> = None;
    for c in cs.iter() {
        let area = imgproc::contour_area(&c, false)?;
        if best.as_ref().is_none_or(|(ba, _)| area > *ba) {
            best = Some((area, c));
        }
    }
    let Some((area, c)) = best else {
        return Ok(None);
    };
    let mut simple = Vector::<Point>::new();
    imgproc::approx_poly_dp(&c, &mut simple, 0.8, true)?;
    if simple.len() < 3 {
        return Ok(None);
    }
    let poly: Vec<P2> = simple
        .iter()
        .map(|p| {
            [
                bounds[0] + (p.x - 2) as f64 * res,
                bounds[1] + (p.y - 2) as f64 * res,
            ]
        })
        .collect();
    Ok(Some((area * res * res, ccw(poly))))
}

/// The footprint without the cast shadow its region holds: with a point light at `light` (table
/// frame, z > 0) a prism of height `h` throws its shadow δ = (c − L)·h / (L_z − h) away from the
/// light (c its centre), so the region is the footprint swept by δ, and the footprint is what
/// stays in the region when moved by δ: F ∩ (F − δ). The camera (centre `eye`) cannot see the
/// part of the shadow the prism hides from it, the table swept by its own δ_eye, so only the
/// length by which δ outreaches δ_eye along δ is cut. Unchanged without a light or a height.
pub fn without_cast_shadow(
    poly: &[P2],
    h: f64,
    light: [f64; 3],
    eye: [f64; 3],
) -> opencv::Result<Vec<P2>> {
    if light[2] <= h + 0.05 || eye[2] <= h + 0.05 || h < MIN_SHADOW_HEIGHT_M || poly.len() < 3 {
        return Ok(poly.to_vec());
    }
    // on an intricate outline the sweep is not the shadow's alone (and a cut would eat lobes)
    if geom::solidity(poly) < MIN_SHADOW_SOLIDITY {
        return Ok(poly.to_vec());
    }
    let c = geom::centroid(poly);
    let sweep = |from: [f64; 3]| {
        let k = h / (from[2] - h);
        [(c[0] - from[0]) * k, (c[1] - from[1]) * k]
    };
    let (dl, de) = (sweep(light), sweep(eye));
    let len = geom::norm(dl);
    if len < 1e-6 {
        return Ok(poly.to_vec());
    }
    let u = geom::scale(dl, 1.0 / len);
    let visible = len - geom::dot(de, u).max(0.0);
    if visible < MIN_SHADOW_CUT_M {
        return Ok(poly.to_vec());
    }
    let delta = geom::scale(u, visible);
    let moved: Vec<P2> = poly.iter().map(|p| geom::sub(*p, delta)).collect();
    // a shadow cut that leaves less than half is a wrong guess (the region held no shadow)
    Ok(
        match raster_intersection(poly, &moved, geom::bounds(poly), 0.0005, 5)? {
            Some((area, cut)) if area >= 0.5 * geom::signed_area(poly).abs() => cut,
            _ => poly.to_vec(),
        },
    )
}

/// Below this height, or visible over less than this, a cast shadow is too thin to matter.
const MIN_SHADOW_HEIGHT_M: f64 = 0.008;
const MIN_SHADOW_CUT_M: f64 = 0.001;
/// Only a compact footprint (area over convex-hull area) has its shadow cut.
const MIN_SHADOW_SOLIDITY: f64 = 0.85;

fn ccw(mut p: Vec<P2>) -> Vec<P2> {
    if geom::signed_area(&p) < 0.0 {
        p.reverse();
    }
    p
}

/// Height of the object's top from the same object seen in two frames: the closest point of the
/// two viewing rays through the silhouette centroids (table frame z).
pub fn triangulate_height(c1: P2, cam1: &Camera, c2: P2, cam2: &Camera) -> Option<f64> {
    let o1 = cam1.centre_table.coords;
    let o2 = cam2.centre_table.coords;
    let d1 = cam1.ray_table(c1[0], c1[1]);
    let d2 = cam2.ray_table(c2[0], c2[1]);
    let w0 = o1 - o2;
    let a = d1.dot(&d1);
    let b = d1.dot(&d2);
    let c = d2.dot(&d2);
    let d = d1.dot(&w0);
    let e = d2.dot(&w0);
    let den = a * c - b * b;
    if den.abs() < 1e-12 {
        return None;
    }
    let s = (b * e - c * d) / den;
    let t = (a * e - b * d) / den;
    let p1 = o1 + d1 * s;
    let p2 = o2 + d2 * t;
    let z = 0.5 * (p1.z + p2.z);
    z.is_finite().then_some(z)
}

/// Height of an object seen in two frames: the top height at which the two silhouettes,
/// projected onto the plane z = h, overlap best (IoU on a table grid). Table-level features
/// (shadows) match at h = 0, the object's top at its true height; the top dominates the
/// silhouette. Coarse scan 0–0.15 m in 5 mm steps, then 1 mm steps around the best.
///
/// With `prism` the silhouette holds the walls too (a dark object: its walls are as dark as its
/// top), and what is compared at each h is the prism footprint of each view (`footprint`: the
/// silhouette projected at h ∩ projected at the table). The walls differ between the views, the
/// footprint does not; compared raw, the walls keep the overlap high down to the table and the
/// height comes out low (a 55 mm stapler at 10–30 mm).
pub fn stereo_height(
    o1: &ObjectModel,
    cam1: &Camera,
    o2: &ObjectModel,
    cam2: &Camera,
    prism: bool,
) -> opencv::Result<Option<f64>> {
    let s1 = simplified_contour(o1, 0.5)?;
    let s2 = simplified_contour(o2, 0.5)?;
    let (Some(b1), Some(b2)) = (project(&s1, cam1, 0.0), project(&s2, cam2, 0.0)) else {
        return Ok(None);
    };
    let bb1 = geom::bounds(&b1);
    let bb2 = geom::bounds(&b2);
    let pad = 0.01;
    let b = [
        bb1[0].min(bb2[0]) - pad,
        bb1[1].min(bb2[1]) - pad,
        bb1[2].max(bb2[2]) + pad,
        bb1[3].max(bb2[3]) + pad,
    ];
    let res = ((b[2] - b[0]).max(b[3] - b[1]) / 400.0).max(0.0004);
    let w = ((b[2] - b[0]) / res).ceil() as i32 + 1;
    let hh = ((b[3] - b[1]) / res).ceil() as i32 + 1;
    let fill = |poly: &[P2]| -> opencv::Result<Mat> {
        let mut m = Mat::new_rows_cols_with_default(hh, w, core::CV_8UC1, Scalar::all(0.0))?;
        let mut pts: Vector<Vector<Point>> = Vector::new();
        pts.push(
            poly.iter()
                .map(|p| {
                    Point::new(
                        ((p[0] - b[0]) / res * 16.0).round() as i32,
                        ((p[1] - b[1]) / res * 16.0).round() as i32,
                    )
                })
                .collect(),
        );
        imgproc::fill_poly(
            &mut m,
            &pts,
            Scalar::all(255.0),
            imgproc::LINE_8,
            4,
            Point::new(0, 0),
        )?;
        Ok(m)
    };
    let iou = |h: f64| -> opencv::Result<Option<f64>> {
        let (a1, a2) = if prism {
            (
                footprint(o1, cam1, h, false)?,
                footprint(o2, cam2, h, false)?,
            )
        } else {
            (project(&s1, cam1, h), project(&s2, cam2, h))
        };
        let (Some(a1), Some(a2)) = (a1, a2) else {
            return Ok(None);
        };
        let (m1, m2) = (fill(&a1)?, fill(&a2)?);
        let mut i = Mat::default();
        let mut u = Mat::default();
        core::bitwise_and(&m1, &m2, &mut i, &core::no_array())?;
        core::bitwise_or(&m1, &m2, &mut u, &core::no_array())?;
        let ni = core::count_non_zero(&i)? as f64;
        let nu = core::count_non_zero(&u)? as f64;
        Ok((nu > 0.0).then_some(ni / nu))
    };
    // the top is the highest plane whose overlap is within `PLATEAU_IOU` of the best: a dark
    // object's silhouette holds table-level edges too (wall bottoms, cast shadow), which keep the
    // overlap flat from the table up to the top and only then let it fall
    let mut curve: Vec<(f64, f64)> = Vec::new();
    for k in 0..=30 {
        let h = k as f64 * 0.005;
        if let Some(v) = iou(h)? {
            curve.push((h, v));
        }
    }
    let plateau = if prism {
        PLATEAU_IOU_PRISM
    } else {
        PLATEAU_IOU
    };
    let top = |c: &[(f64, f64)]| -> Option<f64> {
        let best = c.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        c.iter()
            .filter(|p| p.1 >= best - plateau)
            .map(|p| p.0)
            .max_by(f64::total_cmp)
    };
    let Some(h0) = top(&curve) else {
        return Ok(None);
    };
    for k in -4..=4 {
        let h = (h0 + k as f64 * 0.001).max(0.0);
        if k != 0
            && let Some(v) = iou(h)?
        {
            curve.push((h, v));
        }
    }
    Ok(top(&curve))
}

/// Overlap (IoU) below the best that still counts as the plateau of the stereo height scan …
const PLATEAU_IOU: f64 = 0.006;
/// … and of the scan of the two prism footprints (rasterised intersections, noisier).
const PLATEAU_IOU_PRISM: f64 = 0.012;

/// For every object of frame 1, the height from its match in frame 2 (nearest centroid on the
/// table plane, within 3 cm); `prism[i]`: object i's silhouette holds its walls
/// ([`stereo_height`]).
pub fn stereo_heights<K1: Borrow<ObjectModel>, K2: Borrow<ObjectModel>>(
    objs1: &[K1],
    cam1: &Camera,
    objs2: &[K2],
    cam2: &Camera,
    prism: &[bool],
) -> opencv::Result<Vec<Option<f64>>> {
    let on_table = |o: &ObjectModel, cam: &Camera| {
        cam.pixel_to_table(o.centroid_px[0], o.centroid_px[1], 0.0)
            .map(|p| [p.x, p.y])
    };
    let t2: Vec<Option<P2>> = objs2.iter().map(|o| on_table(o.borrow(), cam2)).collect();
    objs1
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let o = o.borrow();
            let Some(p1) = on_table(o, cam1) else {
                return Ok(None);
            };
            let Some((j, dmin)) = t2
                .iter()
                .enumerate()
                .filter_map(|(j, p)| p.map(|p| (j, geom::dist(p, p1))))
                .min_by(|a, b| a.1.total_cmp(&b.1))
            else {
                return Ok(None);
            };
            if dmin > 0.03 {
                return Ok(None);
            }
            stereo_height(
                o,
                cam1,
                objs2[j].borrow(),
                cam2,
                prism.get(i).copied().unwrap_or(false),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn area(p: &[P2]) -> f64 {
        geom::signed_area(p).abs()
    }

    #[test]
    fn the_convex_hull_of_an_l_is_its_bounding_pentagon() {
        let l = vec![
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 1.0],
            [1.0, 1.0],
            [1.0, 2.0],
            [0.0, 2.0],
        ];
        let h = geom::convex_hull(&l);
        assert_eq!(h.len(), 5, "{h:?}");
        assert!((area(&h) - 3.5).abs() < 1e-12);
        assert!(geom::signed_area(&h) > 0.0, "counter-clockwise");
        // an L is not compact: its shadow is never cut
        let kept = without_cast_shadow(
            &l.iter()
                .map(|p| [p[0] * 0.03, p[1] * 0.03])
                .collect::<Vec<_>>(),
            0.05,
            [-1.0, 0.0, 1.0],
            [0.03, 0.03, 0.6],
        )
        .unwrap();
        assert_eq!(kept.len(), 6);
    }

    #[test]
    fn a_cast_shadow_swept_off_a_square_is_cut_and_a_hidden_one_is_not() {
        // a 40 mm square, 50 mm tall, at (0.2, 0); light above the origin at 1 m: the shadow
        // reaches δ = 0.2 · 0.05 / 0.95 = 10.5 mm further along +x
        let light = [0.0, 0.0, 1.0];
        let d = 0.2 * 0.05 / 0.95;
        let with_shadow = vec![
            [0.18, -0.02],
            [0.22 + d, -0.02],
            [0.22 + d, 0.02],
            [0.18, 0.02],
        ];
        // the camera straight above the square sees all of the shadow
        let cut = without_cast_shadow(&with_shadow, 0.05, light, [0.2, 0.0, 0.6]).unwrap();
        let b = geom::bounds(&cut);
        assert!(
            (b[2] - 0.22).abs() < 0.0015 && (b[0] - 0.18).abs() < 0.0015,
            "{b:?}"
        );
        assert!((area(&cut) - 0.0016).abs() < 0.00008, "area {}", area(&cut));
        // the camera beside the light: the square hides its own shadow from it, nothing is cut
        let kept = without_cast_shadow(&with_shadow, 0.05, light, [0.0, 0.0, 0.6]).unwrap();
        assert!((area(&kept) - area(&with_shadow)).abs() < 1e-9);
        // no light, or a flat object: unchanged
        let flat = without_cast_shadow(&with_shadow, 0.004, light, [0.2, 0.0, 0.6]).unwrap();
        assert_eq!(flat.len(), with_shadow.len());
        let dark =
            without_cast_shadow(&with_shadow, 0.05, [0.0, 0.0, 0.0], [0.2, 0.0, 0.6]).unwrap();
        assert_eq!(dark.len(), with_shadow.len());
    }
}
