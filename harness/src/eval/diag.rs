//! Diagnostics of one trial: how well the planner's estimated footprint matches the object's
//! true polygon (IoU, centroid shift), and a to-scale drawing of truth, estimate and the planned
//! jaws (`overlays/<tag>-<object>-geom.svg`), so a failure can be read off the picture.

use planner::grasp::geom::{self, P2};
use planner::grasp::quality::Jaws;
use robot_sim::judge::Grasp;

/// Areas (m²) of `a` and of `a ∩ b` for two simple polygons, by sampling a grid of `res` metres
/// over `a`'s bounds.
pub fn overlap(a: &[P2], b: &[P2], res: f64) -> (f64, f64) {
    if a.len() < 3 || b.len() < 3 {
        return (0.0, 0.0);
    }
    let ba = geom::bounds(a);
    let bb = geom::bounds(b);
    if ba[2] < bb[0] || bb[2] < ba[0] || ba[3] < bb[1] || bb[3] < ba[1] {
        return (geom::signed_area(a).abs(), 0.0);
    }
    let nx = ((ba[2] - ba[0]) / res).ceil() as usize;
    let ny = ((ba[3] - ba[1]) / res).ceil() as usize;
    let (mut na, mut inter) = (0usize, 0usize);
    for j in 0..ny {
        let y = ba[1] + (j as f64 + 0.5) * res;
        for i in 0..nx {
            let x = ba[0] + (i as f64 + 0.5) * res;
            if geom::contains(a, [x, y]) {
                na += 1;
                if x >= bb[0] && x <= bb[2] && y >= bb[1] && y <= bb[3] && geom::contains(b, [x, y])
                {
                    inter += 1;
                }
            }
        }
    }
    (na as f64 * res * res, inter as f64 * res * res)
}

/// Intersection over union of two simple polygons, by sampling a grid of `res` metres.
pub fn iou(a: &[P2], b: &[P2], res: f64) -> f64 {
    if a.len() < 3 || b.len() < 3 {
        return 0.0;
    }
    let ba = geom::bounds(a);
    let bb = geom::bounds(b);
    let x0 = ba[0].min(bb[0]);
    let y0 = ba[1].min(bb[1]);
    let x1 = ba[2].max(bb[2]);
    let y1 = ba[3].max(bb[3]);
    let nx = ((x1 - x0) / res).ceil() as usize;
    let ny = ((y1 - y0) / res).ceil() as usize;
    let (mut inter, mut uni) = (0usize, 0usize);
    for j in 0..ny {
        let y = y0 + (j as f64 + 0.5) * res;
        for i in 0..nx {
            let x = x0 + (i as f64 + 0.5) * res;
            let ia = geom::contains(a, [x, y]);
            let ib = geom::contains(b, [x, y]);
            if ia && ib {
                inter += 1;
            }
            if ia || ib {
                uni += 1;
            }
        }
    }
    if uni == 0 {
        0.0
    } else {
        inter as f64 / uni as f64
    }
}

/// The jaw footprints of a grasp opened to `opening` (two finger rectangles).
pub fn finger_rects(g: &Grasp, jaws: &Jaws, opening: f64) -> [Vec<P2>; 2] {
    let a = geom::unit(g.yaw_rad);
    let c = [g.x_m, g.y_m];
    let off = opening / 2.0 + jaws.finger_thickness_m / 2.0;
    let f = |s: f64| {
        geom::rect(
            geom::add(c, geom::scale(a, s * off)),
            a,
            jaws.finger_thickness_m / 2.0,
            jaws.pad_width_m / 2.0,
        )
    };
    [f(1.0), f(-1.0)]
}

/// A to-scale drawing: true polygons (black, the target thicker in green), the planner's
/// footprint (blue), the planned fingers (red) and the centroids.
pub fn geom_svg(
    title: &str,
    truth: &[Vec<P2>],
    target: usize,
    footprint: Option<&[P2]>,
    grasp: Option<(&Grasp, &Jaws)>,
) -> String {
    let t = &truth[target];
    let b = geom::bounds(t);
    let pad = 0.04;
    let mut d = plotkit::Drawing::new(
        title,
        b[0] - pad,
        b[1] - pad,
        b[2] + pad,
        b[3] + pad,
        2500.0,
    );
    let pts = |p: &[P2]| p.iter().map(|q| (q[0], q[1])).collect::<Vec<_>>();
    for (i, p) in truth.iter().enumerate() {
        if i != target {
            d.polyline(&pts(p), "#444", true);
        }
    }
    d.polyline(&pts(t), "#0a0", true);
    let c = geom::centroid(t);
    d.dot(c[0], c[1], "#0a0");
    if let Some(f) = footprint {
        d.polyline(&pts(f), "#03f", true);
        let c = geom::centroid(f);
        d.dot(c[0], c[1], "#03f");
    }
    if let Some((g, jaws)) = grasp {
        let o = if g.opening_m > 0.0 {
            g.opening_m
        } else {
            jaws.max_opening_m
        };
        for r in finger_rects(g, jaws, o) {
            d.polyline(&pts(&r), "#e00", true);
        }
        d.dot(g.x_m, g.y_m, "#e00");
    }
    d.text(
        b[0] - pad + 0.002,
        b[1] - pad + 0.004,
        "green truth, blue estimate, red fingers",
    );
    d.to_svg()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_shifted_squares() {
        let a = geom::rect([0.0, 0.0], [1.0, 0.0], 0.01, 0.01);
        let b = geom::rect([0.01, 0.0], [1.0, 0.0], 0.01, 0.01);
        let v = iou(&a, &b, 0.0002);
        assert!((v - 1.0 / 3.0).abs() < 0.02, "{v}");
        assert!((iou(&a, &a, 0.0005) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn overlap_of_shifted_squares() {
        let a = geom::rect([0.0, 0.0], [1.0, 0.0], 0.01, 0.01); // 20 × 20 mm
        let b = geom::rect([0.01, 0.0], [1.0, 0.0], 0.01, 0.01); // shifted by half
        let (area, inter) = overlap(&a, &b, 0.0005);
        assert!((area - 4e-4).abs() < 2e-5, "{area}");
        assert!((inter - 2e-4).abs() < 2e-5, "{inter}");
        let far = geom::rect([0.1, 0.0], [1.0, 0.0], 0.01, 0.01);
        assert_eq!(overlap(&a, &far, 0.0005).1, 0.0);
    }
}
