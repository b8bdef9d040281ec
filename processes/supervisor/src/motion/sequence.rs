//! The motion sequence's geometry (thesis §4, Fig. 30): the table, tray, start and handover
//! poses and the approach heights of a cell ([`SequenceGeometry`]), and blended moves built on
//! it. The arm stops only where the task needs it (a guarded contact, the gripper acting, the
//! start pose where the camera looks, the handover): a guarded approach is one move whose last
//! segment descends slowly with the force guard armed ([`SequenceGeometry::guarded_approach`]),
//! or two moves meeting at rest at the guarded segment's start
//! ([`SequenceGeometry::approach_then_descent`], what the application uses). The thesis's
//! benchmark sequence over imagined blocks (Table 4.1) is the harness's
//! (`tidyarm-sim motion-bench`).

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
                // The via is on the way to waypoint i: it takes that leg's label and thesis
                // numbers (moves without them, as `to start`, have none to keep aligned).
                if let Some(label) = m.request.labels.get(i).cloned() {
                    m.request
                        .labels
                        .insert(i, format!("{label} (around the base)"));
                }
                if let Some(th) = m.thesis_moves.get(i).cloned() {
                    m.thesis_moves.insert(i, th);
                }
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
        let mut thesis = a.thesis;
        // A via point a few millimetres from the pre-approach point (travel height at the
        // pre-approach height) would leave a sliver of a segment that no blend can take at speed:
        // the path goes straight to the pre-approach point instead, and that segment covers the
        // dropped one's thesis sub-motions too.
        if wps.last().is_some_and(|w| {
            (w.pose.translation.vector - pre.translation.vector).norm() < MIN_VIA_GAP_M
        }) {
            wps.pop();
            labels.pop();
            let i = wps.len();
            if i + 1 < thesis.len() {
                let dropped = thesis.remove(i);
                thesis[i].extend(dropped);
                thesis[i].sort_unstable();
                thesis[i].dedup();
            }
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
            thesis_moves: thesis,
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
}
