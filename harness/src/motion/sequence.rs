//! The thesis's benchmark sequence (thesis §4, Fig. 30, Table 4.1) as blended moves over
//! imagined blocks: the arm stops only where the task needs it (a guarded contact, the gripper
//! acting, the start pose where the camera looks, the handover). The geometry and the guarded
//! approach are the supervisor's (`supervisor::motion::sequence`); what is here exists only for
//! the benchmark.
//!
//! | our move | segments (thesis sub-motions of Table 4.1) | ends with |
//! |---|---|---|
//! | grasp | 1 rotate + 2 over the object and down (one line, slerped), 3 guarded descent | contact, close |
//! | place | 4 lift, 5 turn + 6 up to travel height + 7 across (blended), 8 guarded descent | contact, open 2 mm |
//! | return | 9 retreat, 10–11 back to start (blended) | start pose (camera) |
//! | unpack | 12 over the object, 13 guarded descent | contact, close |
//! | handover | 14 lift, 15–16 to the handover pose (blended) | person takes it |

use nalgebra::{Isometry3, Translation3};
use std::f64::consts::PI;
use supervisor::motion::collision::HeldObject;
use supervisor::motion::plan::MoveRequest;
use supervisor::motion::sequence::{
    GuardedApproach, SequenceGeometry, SequenceMove, down_pose, jaw_yaw, nearest_equivalent_yaw,
};

/// One object of the benchmark: a box lying on the table, its grasp and its slot on the tray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchObject {
    /// Size (length, width, height), m.
    pub size_m: [f64; 3],
    /// Centre on the table (table frame xy), m.
    pub table_xy_m: [f64; 2],
    /// Yaw of the box's long side on the table, rad.
    pub table_yaw_rad: f64,
    /// Centre of its slot on the tray (tray frame xy), m.
    pub tray_xy_m: [f64; 2],
    /// Yaw of the long side on the tray, rad.
    pub tray_yaw_rad: f64,
}

impl BenchObject {
    fn held(&self) -> HeldObject {
        let [l, w, h] = self.size_m;
        HeldObject::gripped(l, w, h)
    }
}

/// Finger extent while approaching `o` with the jaws open around it.
fn open_span(geo: &SequenceGeometry, o: &BenchObject) -> f64 {
    0.5 * o.size_m[1] + geo.jaw_clearance_m + geo.finger_thickness_m
}

/// Finger extent while holding `o`.
fn held_span(geo: &SequenceGeometry, o: &BenchObject) -> f64 {
    0.5 * o.size_m[1] + geo.finger_thickness_m
}

/// Grasp point (TCP between the jaw tips at the table surface) of an object.
pub fn grasp_pose(geo: &SequenceGeometry, o: &BenchObject, reference_yaw: f64) -> Isometry3<f64> {
    let c = geo.table * nalgebra::Point3::new(o.table_xy_m[0], o.table_xy_m[1], 0.0);
    // Jaws close across the width: tool y ⟂ the long side.
    let yaw = jaw_yaw(&down_pose(&geo.table, c.coords, o.table_yaw_rad + PI / 2.0));
    down_pose(
        &Isometry3::identity(),
        c.coords,
        nearest_equivalent_yaw(yaw, reference_yaw),
    )
}

/// Place point (TCP at the tray floor) of an object.
pub fn place_pose(geo: &SequenceGeometry, o: &BenchObject, reference_yaw: f64) -> Isometry3<f64> {
    let c = geo.tray * nalgebra::Point3::new(o.tray_xy_m[0], o.tray_xy_m[1], 0.0);
    let yaw = jaw_yaw(&down_pose(&geo.tray, c.coords, o.tray_yaw_rad + PI / 2.0));
    down_pose(
        &Isometry3::identity(),
        c.coords,
        nearest_equivalent_yaw(yaw, reference_yaw),
    )
}

/// Moves of one pick-and-place of `o` starting at the start pose (grasp, place, return).
pub fn pick_and_place(geo: &SequenceGeometry, o: &BenchObject, tag: &str) -> Vec<SequenceMove> {
    let ref_yaw = jaw_yaw(&geo.start);
    let grasp = grasp_pose(geo, o, ref_yaw);
    let place = place_pose(geo, o, jaw_yaw(&grasp));
    let table_z = grasp.translation.vector.z;
    let floor_z = place.translation.vector.z;
    let h = o.size_m[2];
    let travel_z = floor_z.max(table_z) + geo.travel_height_m;
    let m1 = geo.guarded_approach(GuardedApproach {
        name: format!("grasp{tag}"),
        via: vec![],
        approach_label: "rotate + over the object".into(),
        target: grasp,
        contact_z: table_z,
        obstacle_top_z: table_z + h,
        held: None,
        thesis: vec![vec![1, 2], vec![2], vec![3]],
        lifts_off: false,
        finger_half_span_m: open_span(geo, o),
    });
    // Place: lift, turn, travel height, across, guarded descent.
    let lift = SequenceGeometry::above(&grasp, travel_z - table_z);
    let over_slot = Isometry3::from_parts(
        Translation3::new(place.translation.x, place.translation.y, travel_z),
        place.rotation,
    );
    let m2 = geo.guarded_approach(GuardedApproach {
        name: format!("place{tag}"),
        via: vec![
            (geo.wp(lift), "lift".into()),
            (geo.wp(over_slot), "turn + across at travel height".into()),
        ],
        approach_label: "down over the slot".into(),
        target: place,
        contact_z: floor_z,
        obstacle_top_z: floor_z,
        held: Some(o.held()),
        thesis: vec![vec![4], vec![5, 6, 7], vec![8], vec![8], vec![8]],
        lifts_off: true,
        finger_half_span_m: held_span(geo, o),
    });
    let m3 = return_to_start(
        geo,
        &format!("return{tag}"),
        &place,
        travel_z,
        vec![vec![9], vec![10, 11]],
        open_span(geo, o) + 0.001,
    );
    vec![m1, m2, m3]
}

fn return_to_start(
    geo: &SequenceGeometry,
    name: &str,
    from: &Isometry3<f64>,
    travel_z: f64,
    thesis: Vec<Vec<u32>>,
    open_span: f64,
) -> SequenceMove {
    let up = SequenceGeometry::above(from, travel_z - from.translation.vector.z);
    SequenceMove {
        request: MoveRequest {
            name: name.into(),
            waypoints: vec![geo.wp(up), geo.sharp(geo.start)],
            labels: vec!["retreat".into(), "back to start".into()],
            guarded_from: None,
            slow_speed_mps: geo.guarded_speed_mps,
            guard: None,
            held: None,
            end_psi: None,
            lift_off_m: geo.lift_off_m(),
            finger_half_span_m: Some(open_span),
        },
        contact: None,
        ends_at_start: true,
        thesis_moves: thesis,
    }
}

/// Moves of unpacking `o` from the tray to the handover pose, starting at `from` (the start
/// pose or the previous handover).
pub fn unpack(
    geo: &SequenceGeometry,
    o: &BenchObject,
    tag: &str,
    from: &Isometry3<f64>,
) -> Vec<SequenceMove> {
    let place = place_pose(geo, o, jaw_yaw(from));
    let floor_z = place.translation.vector.z;
    let h = o.size_m[2];
    let travel_z = floor_z + geo.travel_height_m;
    let over_slot = Isometry3::from_parts(
        Translation3::new(place.translation.x, place.translation.y, travel_z),
        place.rotation,
    );
    let m1 = geo.guarded_approach(GuardedApproach {
        name: format!("unpack{tag}"),
        via: vec![(geo.wp(over_slot), "over the object".into())],
        approach_label: "down over the object".into(),
        target: place,
        contact_z: floor_z,
        obstacle_top_z: floor_z + h,
        held: None,
        thesis: vec![vec![12], vec![12], vec![12], vec![13]],
        lifts_off: false,
        finger_half_span_m: open_span(geo, o),
    });
    let lift = SequenceGeometry::above(&place, travel_z - floor_z);
    let m2 = SequenceMove {
        request: MoveRequest {
            name: format!("handover{tag}"),
            waypoints: vec![geo.wp(lift), geo.sharp(geo.handover)],
            labels: vec!["lift".into(), "to the handover pose".into()],
            guarded_from: None,
            slow_speed_mps: geo.guarded_speed_mps,
            guard: None,
            held: Some(o.held()),
            end_psi: None,
            lift_off_m: geo.lift_off_m(),
            finger_half_span_m: Some(held_span(geo, o)),
        },
        contact: None,
        ends_at_start: false,
        thesis_moves: vec![vec![14], vec![15, 16]],
    };
    vec![m1, m2]
}

/// The whole move list for the benchmark objects: each picked and placed in turn, then each
/// unpacked and handed over.
pub fn sequence(geo: &SequenceGeometry, objects: &[BenchObject]) -> Vec<SequenceMove> {
    let mut out = Vec::new();
    let many = objects.len() > 1;
    let tag = |i: usize| {
        if many {
            format!(" #{}", i + 1)
        } else {
            String::new()
        }
    };
    for (i, o) in objects.iter().enumerate() {
        out.extend(pick_and_place(geo, o, &tag(i)));
    }
    let mut from = geo.start;
    for (i, o) in objects.iter().enumerate() {
        out.extend(unpack(geo, o, &tag(i), &from));
        from = geo.handover;
    }
    out
}

/// The thesis's benchmark block (length, width, height), m.
pub const BENCH_BLOCK_M: [f64; 3] = [0.10, 0.02, 0.02];

/// The benchmark objects: `n` blocks of 0.10 × 0.02 × 0.02 m at spread-out pickup poses and
/// slots side by side across the tray (long side along the tray's short side).
pub fn bench_objects(n: usize, tray_size_m: [f64; 2]) -> Vec<BenchObject> {
    let size = BENCH_BLOCK_M;
    // The first object at the table origin (where the start pose looks), the others around it.
    let picks: [([f64; 2], f64); 8] = [
        ([0.0, 0.0], 0.6),
        ([0.08, 0.10], -0.4),
        ([-0.10, 0.12], 1.2),
        ([0.12, -0.05], 0.1),
        ([-0.05, -0.10], -1.0),
        ([0.02, 0.18], 0.3),
        ([-0.15, 0.0], 0.8),
        ([0.10, -0.12], -0.9),
    ];
    // One object: the slot nearest the start that is ≥ 0.70 m from the pickup (checked by the
    // bench); eight: side by side across the tray, 0.029 m apart (the 2 cm block plus one jaw
    // thickness, the thesis's robot-packable gap), clear of the rim with open jaws.
    let pitch = 0.029;
    (0..n.min(8))
        .map(|i| {
            // Eight: two columns of four along the tray's long side (long sides along tray x),
            // rows 0.029 m apart (2 cm block + one jaw thickness, the thesis's robot-packable
            // gap), the columns 0.11 m apart; all clear of the rim with open jaws.
            let (tray_xy, tray_yaw) = if n == 1 {
                ([tray_size_m[0] - 0.05, 0.5 * tray_size_m[1]], PI / 2.0)
            } else {
                let col = (i / 4) as f64;
                let row = (i % 4) as f64;
                (
                    [tray_size_m[0] - 0.062 - 0.11 * col, 0.05 + pitch * row],
                    0.0,
                )
            };
            BenchObject {
                size_m: size,
                table_xy_m: picks[i].0,
                table_yaw_rad: picks[i].1,
                tray_xy_m: tray_xy,
                tray_yaw_rad: tray_yaw,
            }
        })
        .collect()
}
