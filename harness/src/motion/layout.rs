//! Station layout of the one-object benchmark: where on the table (inside the start camera's
//! view) the block lies and which tray slot it goes to, so that the stations are at least as far
//! apart as the thesis's (its Table 4.1 net displacements) and the sequence is as short as the
//! cell allows beyond that.
//!
//! The thesis's stations are *minimum* distances: start→object 0.35 m, object→tray 0.70 m,
//! tray→start 0.45 m. Our start pose looks straight down at the table, so the object lies
//! almost under it; the object→tray minimum then fixes most of the tray→start distance, which
//! the sequence travels twice (return, unpack). The search puts the object on the side of the
//! view away from the tray and the slot on the tray's edge nearest the start.

use nalgebra::{Isometry3, Point3, Vector3};
use std::f64::consts::PI;

use supervisor::motion::sequence::{SequenceGeometry, jaw_yaw};
use supervisor::motion::setup::StartView;

use super::sequence::{BenchObject, grasp_pose, place_pose};

/// The thesis's minimum station distances (Table 4.1 net displacements), m.
pub const MIN_START_OBJECT_M: f64 = 0.35;
/// Object → tray slot.
pub const MIN_OBJECT_TRAY_M: f64 = 0.70;
/// Tray slot → start.
pub const MIN_TRAY_START_M: f64 = 0.45;

/// The chosen layout and its distances.
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    /// The object with its pickup pose and slot.
    pub object: BenchObject,
    /// Start TCP → grasp point, m.
    pub start_object_m: f64,
    /// Grasp point → place point, m.
    pub object_tray_m: f64,
    /// Place point → start TCP, m.
    pub tray_start_m: f64,
}

/// Straight-line TCP distance a → b, or around the base where the sequence routes it so.
fn routed(geo: &SequenceGeometry, a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    match geo.via_around_base(a, b) {
        Some(v) => {
            (v.translation.vector - a.translation.vector).norm()
                + (b.translation.vector - v.translation.vector).norm()
        }
        None => (b.translation.vector - a.translation.vector).norm(),
    }
}

/// Searches pickup poses (a grid over the table inside the start view, several yaws) and tray
/// slots (a grid over the tray, long side along either tray axis, the open jaws inside the
/// tray) for the shortest sequence whose stations meet the thesis's minima with
/// `slack_m` to spare. `reachable` filters candidates (e.g. by inverse kinematics); the
/// search asks it about the cheapest candidates only. `None` when nothing qualifies.
pub fn one_object_layout(
    geo: &SequenceGeometry,
    view: &StartView,
    table_extent_m: [f64; 4],
    tray_size_m: [f64; 2],
    size_m: [f64; 3],
    slack_m: f64,
    reachable: &mut dyn FnMut(&BenchObject) -> bool,
) -> Option<Layout> {
    const STEP_M: f64 = 0.01;
    let [l, w, _] = size_m;
    let ref_yaw = jaw_yaw(&geo.start);
    let start = geo.start;
    let grid = |lo: f64, hi: f64| {
        let n = ((hi - lo) / STEP_M).floor().max(0.0) as usize;
        (0..=n).map(move |i| lo + STEP_M * i as f64)
    };
    // Pickups: every footprint corner seen by the start camera, on the table.
    let mut picks = Vec::new();
    for yaw in [
        0.0,
        PI / 6.0,
        PI / 3.0,
        PI / 2.0,
        2.0 * PI / 3.0,
        5.0 * PI / 6.0,
    ] {
        let (s, c) = f64::sin_cos(yaw);
        for x in grid(table_extent_m[0], table_extent_m[1]) {
            for y in grid(table_extent_m[2], table_extent_m[3]) {
                let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)].map(|(a, b)| {
                    let (dx, dy) = (0.5 * l * a, 0.5 * w * b);
                    [x + c * dx - s * dy, y + s * dx + c * dy]
                });
                let inside = corners.iter().all(|p| {
                    (table_extent_m[0]..=table_extent_m[1]).contains(&p[0])
                        && (table_extent_m[2]..=table_extent_m[3]).contains(&p[1])
                        && view.sees(&(geo.table * Point3::new(p[0], p[1], 0.0)))
                });
                if inside {
                    picks.push(([x, y], yaw));
                }
            }
        }
    }
    // Slots: the block and the open jaws across its width inside the tray, RIM_CLEARANCE_M
    // from its edges.
    const RIM_CLEARANCE_M: f64 = 0.01;
    let jaw = 0.5 * w + geo.jaw_clearance_m + geo.finger_thickness_m + RIM_CLEARANCE_M;
    let mut slots = Vec::new();
    for tray_yaw in [0.0, PI / 2.0] {
        let (hx, hy) = if tray_yaw == 0.0 {
            (0.5 * l + RIM_CLEARANCE_M, jaw)
        } else {
            (jaw, 0.5 * l + RIM_CLEARANCE_M)
        };
        for x in grid(hx, tray_size_m[0] - hx) {
            for y in grid(hy, tray_size_m[1] - hy) {
                slots.push(([x, y], tray_yaw));
            }
        }
    }
    let object = |pick: ([f64; 2], f64), slot: ([f64; 2], f64)| BenchObject {
        size_m,
        table_xy_m: pick.0,
        table_yaw_rad: pick.1,
        tray_xy_m: slot.0,
        tray_yaw_rad: slot.1,
    };
    let mut scored = Vec::new();
    for &pick in &picks {
        let g = grasp_pose(geo, &object(pick, slots[0]), ref_yaw);
        let start_object = (g.translation.vector - start.translation.vector).norm();
        if start_object < MIN_START_OBJECT_M + slack_m {
            continue;
        }
        for &slot in &slots {
            let o = object(pick, slot);
            let p = place_pose(geo, &o, ref_yaw);
            let object_tray = (p.translation.vector - g.translation.vector).norm();
            let tray_start = (start.translation.vector - p.translation.vector).norm();
            if object_tray < MIN_OBJECT_TRAY_M + slack_m || tray_start < MIN_TRAY_START_M + slack_m
            {
                continue;
            }
            // The sequence travels start→object, object→slot, and slot↔start twice.
            let cost = start_object + object_tray + 2.0 * routed(geo, &p, &start);
            scored.push((cost, o, start_object, object_tray, tray_start));
        }
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    scored.into_iter().take(2000).find(|c| reachable(&c.1)).map(
        |(_, object, start_object_m, object_tray_m, tray_start_m)| Layout {
            object,
            start_object_m,
            object_tray_m,
            tray_start_m,
        },
    )
}

/// A vertical offset of a pose (for reachability checks at travel height).
pub fn raised(p: &Isometry3<f64>, dz: f64) -> Isometry3<f64> {
    let mut q = *p;
    q.translation.vector += Vector3::z() * dz;
    q
}
