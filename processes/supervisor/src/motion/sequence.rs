//! The thesis's motion sequence (thesis §4, Fig. 30, Table 4.1) as blended moves: the arm stops
//! only where the task needs it (a guarded contact, the gripper acting, the start pose where
//! the camera looks, the handover).
//!
//! | our move | segments (thesis sub-motions of Table 4.1) | ends with |
//! |---|---|---|
//! | grasp | 1 rotate + 2 over the object and down (one line, slerped), 3 guarded descent | contact, close |
//! | place | 4 lift, 5 turn + 6 up to travel height + 7 across (blended), 8 guarded descent | contact, open 2 mm |
//! | return | 9 retreat, 10–11 back to start (blended) | start pose (camera) |
//! | unpack | 12 over the object, 13 guarded descent | contact, close |
//! | handover | 14 lift, 15–16 to the handover pose (blended) | person takes it |

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use shared_types::motion::{ForceGuard, guard_axis, guard_frame};
use std::f64::consts::PI;

use super::collision::HeldObject;
use super::ik::wrap;
use super::path::Waypoint;
use super::plan::MoveRequest;

/// Geometry of the sequence.
#[derive(Debug, Clone)]
pub struct SequenceGeometry {
    /// Table frame in base coordinates.
    pub table: Isometry3<f64>,
    /// Tray frame in base coordinates.
    pub tray: Isometry3<f64>,
    /// Start tool pose (from the start configuration).
    pub start: Isometry3<f64>,
    /// Handover tool pose.
    pub handover: Isometry3<f64>,
    /// Travel height of the TCP above the tray floor (and above the table).
    pub travel_height_m: f64,
    /// Blend half length at corners.
    pub blend_m: f64,
    /// Vertical pre-approach above the guarded segment.
    pub pre_approach_m: f64,
    /// Clearance above the expected contact where the guarded segment starts.
    pub guarded_clearance_m: f64,
    /// How far below the expected contact the guarded segment continues.
    pub overtravel_m: f64,
    /// Guarded speed.
    pub guarded_speed_mps: f64,
    /// Guard threshold.
    pub guard_force_n: f64,
    /// Finger thickness along the closing direction.
    pub finger_thickness_m: f64,
    /// Gap between each finger and the object when approaching with open jaws.
    pub jaw_clearance_m: f64,
}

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

/// Kind of contact a guarded move expects (for the dry run's contact model and the report).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpectedContact {
    /// TCP height (base z) at which the fingers or the held object touch.
    pub tcp_z_m: f64,
}

/// A move of the sequence plus what it expects.
#[derive(Debug, Clone)]
pub struct SequenceMove {
    /// The request.
    pub request: MoveRequest,
    /// The contact ending a guarded move.
    pub contact: Option<ExpectedContact>,
    /// For moves ending at the start pose: end exactly in the start configuration.
    pub ends_at_start: bool,
    /// Thesis sub-motion numbers covered by each segment.
    pub thesis_moves: Vec<Vec<u32>>,
}

impl SequenceMove {
    /// Drops every waypoint that coincides with the one before it (the first with `from`,
    /// the pose the move starts at), with its label and thesis numbers, and keeps the guarded
    /// segment starting at the same pose: a zero-length segment is no segment. At least one
    /// waypoint stays.
    pub fn drop_coincident_waypoints(&mut self, from: Option<&Isometry3<f64>>) {
        let coincide = |a: &Isometry3<f64>, b: &Isometry3<f64>| {
            (a.translation.vector - b.translation.vector).norm() < 1e-4
                && a.rotation.angle_to(&b.rotation) < 1e-5
        };
        let r = &mut self.request;
        let mut i = 0;
        while i < r.waypoints.len() && r.waypoints.len() > 1 {
            let prev = if i == 0 {
                from.copied()
            } else {
                Some(r.waypoints[i - 1].pose)
            };
            if !prev.is_some_and(|p| coincide(&p, &r.waypoints[i].pose)) {
                i += 1;
                continue;
            }
            r.waypoints.remove(i);
            if i < r.labels.len() {
                r.labels.remove(i);
            }
            if i < self.thesis_moves.len() {
                self.thesis_moves.remove(i);
            }
            // `guarded_from` counts path waypoints, the start pose being 0.
            if let Some(k) = r.guarded_from.as_mut()
                && *k > i
            {
                *k -= 1;
            }
        }
    }
}

/// Via points closer than this to a guarded approach's pre-approach point are dropped, m.
pub const MIN_VIA_GAP_M: f64 = 0.005;

/// What [`SequenceGeometry::guarded_approach`] needs to know of one guarded approach.
#[derive(Debug, Clone)]
pub struct GuardedApproach {
    /// Move name.
    pub name: String,
    /// Waypoints (with their segment labels) before the final approach.
    pub via: Vec<(Waypoint, String)>,
    /// Label of the segment to the pre-approach point.
    pub approach_label: String,
    /// The pose the descent aims at (its height only sets the orientation's frame).
    pub target: Isometry3<f64>,
    /// TCP height of the expected contact (base z), m.
    pub contact_z: f64,
    /// Top of whatever is under the jaws (the object, or the floor when placing), m.
    pub obstacle_top_z: f64,
    /// The object in the jaws, if any.
    pub held: Option<HeldObject>,
    /// Thesis sub-motion numbers per segment (benchmark tables).
    pub thesis: Vec<Vec<u32>>,
    /// The move starts in contact (after a grip on the table).
    pub lifts_off: bool,
    /// Lateral extent of the fingers from the TCP (half the opening plus a finger), m.
    pub finger_half_span_m: f64,
}

/// A downward-looking tool orientation whose jaw axis (tool y) has angle `yaw` in the base
/// xy-plane, for a surface frame `surface` (its z up).
pub fn down_pose(surface: &Isometry3<f64>, p: Vector3<f64>, yaw: f64) -> Isometry3<f64> {
    let z = surface.rotation * -Vector3::z();
    let y = surface.rotation * Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    let x = y.cross(&z);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(
        Translation3::from(p),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// Jaw yaw of a pose (angle of tool y in the base xy-plane).
pub fn jaw_yaw(pose: &Isometry3<f64>) -> f64 {
    let y = pose.rotation * Vector3::y();
    y.y.atan2(y.x)
}

/// Of `yaw` and `yaw + π` (the same grasp), the one nearer to `reference`.
pub fn nearest_equivalent_yaw(yaw: f64, reference: f64) -> f64 {
    let d = wrap(yaw - reference);
    let d = if d > PI / 2.0 {
        d - PI
    } else if d < -PI / 2.0 {
        d + PI
    } else {
        d
    };
    reference + d
}

impl SequenceGeometry {
    fn guard(&self) -> ForceGuard {
        ForceGuard::new(guard_axis::NORM, guard_frame::BASE, self.guard_force_n)
    }

    /// Finger extent while approaching `o` with the jaws open around it.
    fn open_span(&self, o: &BenchObject) -> f64 {
        0.5 * o.size_m[1] + self.jaw_clearance_m + self.finger_thickness_m
    }

    /// Finger extent while holding `o`.
    fn held_span(&self, o: &BenchObject) -> f64 {
        0.5 * o.size_m[1] + self.finger_thickness_m
    }

    /// Path length from a contact during which the fingers may still touch.
    pub fn lift_off_m(&self) -> f64 {
        self.guarded_clearance_m + self.overtravel_m + 0.01
    }

    /// A blended waypoint.
    pub fn wp(&self, pose: Isometry3<f64>) -> Waypoint {
        Waypoint {
            pose,
            blend_m: self.blend_m,
        }
    }

    /// A waypoint the path stops at.
    pub fn sharp(&self, pose: Isometry3<f64>) -> Waypoint {
        Waypoint { pose, blend_m: 0.0 }
    }

    /// Grasp point (TCP between the jaw tips at the table surface) of an object.
    pub fn grasp_pose(&self, o: &BenchObject, reference_yaw: f64) -> Isometry3<f64> {
        let c = self.table * nalgebra::Point3::new(o.table_xy_m[0], o.table_xy_m[1], 0.0);
        // Jaws close across the width: tool y ⟂ the long side.
        let yaw = jaw_yaw(&down_pose(
            &self.table,
            c.coords,
            o.table_yaw_rad + PI / 2.0,
        ));
        down_pose(
            &Isometry3::identity(),
            c.coords,
            nearest_equivalent_yaw(yaw, reference_yaw),
        )
    }

    /// Place point (TCP at the tray floor) of an object.
    pub fn place_pose(&self, o: &BenchObject, reference_yaw: f64) -> Isometry3<f64> {
        let c = self.tray * nalgebra::Point3::new(o.tray_xy_m[0], o.tray_xy_m[1], 0.0);
        let yaw = jaw_yaw(&down_pose(&self.tray, c.coords, o.tray_yaw_rad + PI / 2.0));
        down_pose(
            &Isometry3::identity(),
            c.coords,
            nearest_equivalent_yaw(yaw, reference_yaw),
        )
    }

    /// Where the straight TCP line a → b passes closer than `MIN_RADIUS_M` to the A1 axis (the
    /// elbow would fold to its limit), a via waypoint pushed out to that radius.
    fn around_base(&self, a: &Isometry3<f64>, b: &Isometry3<f64>) -> Option<Waypoint> {
        self.via_around_base(a, b).map(|v| self.wp(v))
    }

    /// The via pose of [`add_vias`](Self::add_vias) for the straight TCP line a → b, if it needs one.
    pub fn via_around_base(
        &self,
        a: &Isometry3<f64>,
        b: &Isometry3<f64>,
    ) -> Option<Isometry3<f64>> {
        const MIN_RADIUS_M: f64 = 0.46;
        let pa = a.translation.vector;
        let pb = b.translation.vector;
        let d = pb - pa;
        let n2 = d.x * d.x + d.y * d.y;
        if n2 < 1e-9 {
            return None;
        }
        let t = (-(pa.x * d.x + pa.y * d.y) / n2).clamp(0.0, 1.0);
        let p = pa + d * t;
        let r = p.x.hypot(p.y);
        if r >= MIN_RADIUS_M || t <= 0.05 || t >= 0.95 || r < 1e-6 {
            return None;
        }
        let k = MIN_RADIUS_M / r;
        let via = Vector3::new(p.x * k, p.y * k, p.z);
        let rot = a.rotation.slerp(&b.rotation, t);
        Some(Isometry3::from_parts(Translation3::from(via), rot))
    }

    /// Adds the via waypoints of [`around_base`](Self::around_base) to a move that starts at
    /// `from` (labels, thesis numbers and the guarded index follow).
    pub fn add_vias(&self, m: &mut SequenceMove, from: &Isometry3<f64>) {
        let mut i = 0;
        while i < m.request.waypoints.len() {
            let a = if i == 0 {
                *from
            } else {
                m.request.waypoints[i - 1].pose
            };
            let b = m.request.waypoints[i].pose;
            if let Some(v) = self.around_base(&a, &b) {
                m.request.waypoints.insert(i, v);
                let label = m.request.labels.get(i).cloned().unwrap_or_default();
                m.request
                    .labels
                    .insert(i + 1, format!("{label} (around the base)"));
                let th = m.thesis_moves.get(i).cloned().unwrap_or_default();
                m.thesis_moves.insert(i + 1, th);
                if let Some(g) = m.request.guarded_from.as_mut()
                    && *g > i
                {
                    *g += 1;
                }
                i += 1;
            }
            i += 1;
        }
    }

    /// `p` raised by `dz`.
    pub fn above(p: &Isometry3<f64>, dz: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(p.translation.vector + Vector3::z() * dz),
            p.rotation,
        )
    }

    /// A move to `a.target` that ends with a vertical guarded descent: via `a.via`, a pre-approach
    /// point `pre_approach_m` above the guarded segment's start, the start itself
    /// `guarded_clearance_m` above `a.obstacle_top_z`, then slowly down (guard armed) to
    /// `overtravel_m` below the expected contact `a.contact_z`.
    pub fn guarded_approach(&self, a: GuardedApproach) -> SequenceMove {
        let start_z = a.obstacle_top_z + self.guarded_clearance_m;
        let target = a.target;
        let g_start = Self::above(&target, start_z - target.translation.vector.z);
        let pre = Self::above(&g_start, self.pre_approach_m);
        let end = Self::above(
            &target,
            a.contact_z - self.overtravel_m - target.translation.vector.z,
        );
        let (mut wps, mut labels): (Vec<Waypoint>, Vec<String>) = a.via.into_iter().unzip();
        // A via point a few millimetres from the pre-approach point (travel height at the
        // pre-approach height) would leave a sliver of a segment that no blend can take at speed:
        // the path goes straight to the pre-approach point instead.
        if wps.last().is_some_and(|w| {
            (w.pose.translation.vector - pre.translation.vector).norm() < MIN_VIA_GAP_M
        }) {
            wps.pop();
            labels.pop();
        }
        wps.push(self.wp(pre));
        wps.push(self.sharp(g_start));
        wps.push(self.sharp(end));
        labels.push(a.approach_label);
        labels.push("final approach (vertical)".into());
        labels.push("guarded descent".into());
        let n_before = wps.len() - 2;
        let mut m = SequenceMove {
            request: MoveRequest {
                name: a.name,
                waypoints: wps,
                labels,
                guarded_from: Some(n_before + 1),
                slow_speed_mps: self.guarded_speed_mps,
                guard: Some(self.guard()),
                held: a.held,
                end_psi: None,
                lift_off_m: if a.lifts_off { self.lift_off_m() } else { 0.0 },
                finger_half_span_m: Some(a.finger_half_span_m),
            },
            contact: Some(ExpectedContact {
                tcp_z_m: a.contact_z,
            }),
            ends_at_start: false,
            thesis_moves: a.thesis,
        };
        // A transfer that already ends where the final approach starts (travel height equal
        // to the pre-approach height) would leave a zero-length segment.
        m.drop_coincident_waypoints(None);
        m
    }

    /// [`guarded_approach`](Self::guarded_approach) as two moves that meet at rest at the
    /// guarded segment's start: the approach (guard armed, full speed) and the guarded descent
    /// (slow), so a state machine can tell them apart and stop or resume either.
    pub fn approach_then_descent(&self, a: GuardedApproach) -> (SequenceMove, SequenceMove) {
        let mut whole = self.guarded_approach(a);
        let r = &mut whole.request;
        let end = r
            .waypoints
            .pop()
            .expect("a guarded approach ends with its descent");
        let end_label = r.labels.pop().unwrap_or_else(|| "guarded descent".into());
        let end_thesis = if whole.thesis_moves.len() > r.waypoints.len() {
            whole.thesis_moves.pop()
        } else {
            None
        };
        r.guarded_from = None;
        let descent = SequenceMove {
            request: MoveRequest {
                name: format!("{} descent", r.name),
                waypoints: vec![end],
                labels: vec![end_label],
                guarded_from: Some(0),
                slow_speed_mps: r.slow_speed_mps,
                guard: r.guard,
                held: r.held,
                end_psi: None,
                lift_off_m: 0.0,
                finger_half_span_m: r.finger_half_span_m,
            },
            contact: whole.contact.take(),
            ends_at_start: false,
            thesis_moves: end_thesis.into_iter().collect(),
        };
        (whole, descent)
    }

    /// Moves of one pick-and-place of `o` starting at the start pose (grasp, place, return).
    pub fn pick_and_place(&self, o: &BenchObject, tag: &str) -> Vec<SequenceMove> {
        let ref_yaw = jaw_yaw(&self.start);
        let grasp = self.grasp_pose(o, ref_yaw);
        let place = self.place_pose(o, jaw_yaw(&grasp));
        let table_z = grasp.translation.vector.z;
        let floor_z = place.translation.vector.z;
        let h = o.size_m[2];
        let travel_z = floor_z.max(table_z) + self.travel_height_m;
        let m1 = self.guarded_approach(GuardedApproach {
            name: format!("grasp{tag}"),
            via: vec![],
            approach_label: "rotate + over the object".into(),
            target: grasp,
            contact_z: table_z,
            obstacle_top_z: table_z + h,
            held: None,
            thesis: vec![vec![1, 2], vec![2], vec![3]],
            lifts_off: false,
            finger_half_span_m: self.open_span(o),
        });
        // Place: lift, turn, travel height, across, guarded descent.
        let lift = Self::above(&grasp, travel_z - table_z);
        let over_slot = Isometry3::from_parts(
            Translation3::new(place.translation.x, place.translation.y, travel_z),
            place.rotation,
        );
        let m2 = self.guarded_approach(GuardedApproach {
            name: format!("place{tag}"),
            via: vec![
                (self.wp(lift), "lift".into()),
                (self.wp(over_slot), "turn + across at travel height".into()),
            ],
            approach_label: "down over the slot".into(),
            target: place,
            contact_z: floor_z,
            obstacle_top_z: floor_z,
            held: Some(o.held()),
            thesis: vec![vec![4], vec![5, 6, 7], vec![8], vec![8], vec![8]],
            lifts_off: true,
            finger_half_span_m: self.held_span(o),
        });
        let m3 = self.return_to_start(
            &format!("return{tag}"),
            &place,
            travel_z,
            vec![vec![9], vec![10, 11]],
            self.open_span(o) + 0.001,
        );
        vec![m1, m2, m3]
    }

    fn return_to_start(
        &self,
        name: &str,
        from: &Isometry3<f64>,
        travel_z: f64,
        thesis: Vec<Vec<u32>>,
        open_span: f64,
    ) -> SequenceMove {
        let up = Self::above(from, travel_z - from.translation.vector.z);
        SequenceMove {
            request: MoveRequest {
                name: name.into(),
                waypoints: vec![self.wp(up), self.sharp(self.start)],
                labels: vec!["retreat".into(), "back to start".into()],
                guarded_from: None,
                slow_speed_mps: self.guarded_speed_mps,
                guard: None,
                held: None,
                end_psi: None,
                lift_off_m: self.lift_off_m(),
                finger_half_span_m: Some(open_span),
            },
            contact: None,
            ends_at_start: true,
            thesis_moves: thesis,
        }
    }

    /// Moves of unpacking `o` from the tray to the handover pose, starting at `from` (the
    /// start pose or the previous handover).
    pub fn unpack(&self, o: &BenchObject, tag: &str, from: &Isometry3<f64>) -> Vec<SequenceMove> {
        let place = self.place_pose(o, jaw_yaw(from));
        let floor_z = place.translation.vector.z;
        let h = o.size_m[2];
        let travel_z = floor_z + self.travel_height_m;
        let over_slot = Isometry3::from_parts(
            Translation3::new(place.translation.x, place.translation.y, travel_z),
            place.rotation,
        );
        let m1 = self.guarded_approach(GuardedApproach {
            name: format!("unpack{tag}"),
            via: vec![(self.wp(over_slot), "over the object".into())],
            approach_label: "down over the object".into(),
            target: place,
            contact_z: floor_z,
            obstacle_top_z: floor_z + h,
            held: None,
            thesis: vec![vec![12], vec![12], vec![12], vec![13]],
            lifts_off: false,
            finger_half_span_m: self.open_span(o),
        });
        let lift = Self::above(&place, travel_z - floor_z);
        let m2 = SequenceMove {
            request: MoveRequest {
                name: format!("handover{tag}"),
                waypoints: vec![self.wp(lift), self.sharp(self.handover)],
                labels: vec!["lift".into(), "to the handover pose".into()],
                guarded_from: None,
                slow_speed_mps: self.guarded_speed_mps,
                guard: None,
                held: Some(o.held()),
                end_psi: None,
                lift_off_m: self.lift_off_m(),
                finger_half_span_m: Some(self.held_span(o)),
            },
            contact: None,
            ends_at_start: false,
            thesis_moves: vec![vec![14], vec![15, 16]],
        };
        vec![m1, m2]
    }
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
