//! The geometry of the application's task, free of services and state: which planned grasp the
//! arm can execute, the placement model of the chosen object, and every move the state machine
//! makes (to the start pose, the stereo shift, the approach and guarded descent over an object,
//! the transfer and descent over a slot, backing off, the handover). Each move is a
//! [`SequenceMove`] planned from wherever the arm is, so a state can be entered again after a
//! pause and plan its move anew.

use anyhow::{Result, anyhow, bail};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rt_config::Config;
use shared_types::grasp::{GraspCandidate, GraspResponse};
use shared_types::kinematics::JointVector;
use shared_types::place::PlaceObject;

use crate::motion::collision::HeldObject;
use crate::motion::plan::{MoveRequest, PlanError, PlannedMove, Planner};
use crate::motion::sequence::{
    GuardedApproach, SequenceGeometry, SequenceMove, down_pose, jaw_yaw, nearest_equivalent_yaw,
};
use crate::motion::setup;

/// Jaw gap on each side of the object while approaching it on the table, m.
pub const TABLE_JAW_GAP_M: f64 = 0.008;
/// Jaw gaps on each side tried in turn when regrasping on the tray (the packer keeps one jaw
/// thickness plus `place.regrasp_margin_m` beside the box along its grip axis; the thesis
/// opened 2 mm to let go), m.
pub const TRAY_JAW_GAPS_M: [f64; 2] = [0.003, 0.0015];
/// Object height assumed when the planner has no estimate (the guarded segment starts above
/// it), m.
pub const UNKNOWN_HEIGHT_M: f64 = 0.06;
/// Transfers pass this far above the tallest object seen, m.
pub const TRAVEL_CLEARANCE_M: f64 = 0.02;
/// Candidates this close (table frame) to a grasp that failed are not tried again, m.
pub const FAILED_GRASP_RADIUS_M: f64 = 0.02;
/// How far the jaws open beyond the held width to let go on the tray (the thesis's 2 mm), m.
pub const RELEASE_GAP_M: f64 = 0.002;
/// How far the jaws open beyond the held width at the handover, m.
pub const LET_GO_GAP_M: f64 = 0.02;

/// A grasp the arm can execute: the object, the candidate and the tool pose at the table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    /// Index of the object in the plan.
    pub object: usize,
    /// The candidate (table frame).
    pub candidate: GraspCandidate,
    /// Tool pose with the jaw tips on the table (base frame).
    pub pose: Isometry3<f64>,
    /// Rank among the plan's candidates (0 = the planner's own choice).
    pub rank: usize,
}

/// The chosen object as the packer sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaceModel {
    /// The `planner/place` object.
    pub object: PlaceObject,
    /// The planner's height estimate, m (0 = unknown).
    pub height_m: f64,
    /// Long and short side of its min-area box, m.
    pub length_m: f64,
    /// Short side, m.
    pub width_m: f64,
}

/// What the jaws carry to a slot: where it goes and what it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Carry {
    /// TCP pose at the slot with the object on the floor (base frame).
    pub place_pose: Isometry3<f64>,
    /// Held width (the jaws' opening), m.
    pub width_m: f64,
    /// Object length along the jaws, m.
    pub length_m: f64,
    /// Object height, m (0 = unknown).
    pub height_m: f64,
}

/// The task model of a cell: the move planner, the sequence geometry and the gripper's figures.
#[derive(Debug, Clone)]
pub struct Task {
    /// The move planner (closed-form IK in the start pose's global configuration).
    pub planner: Planner,
    /// Table, tray, start and handover poses, approach heights.
    pub geo: SequenceGeometry,
    /// Start configuration.
    pub start_q: JointVector,
    /// Arm angle of the start configuration.
    pub start_psi: f64,
    /// Jaw stroke, m.
    pub opening_max_m: f64,
    /// Finger (jaw) thickness, m.
    pub finger_thickness_m: f64,
    /// Camera shift of the second frame (base frame), m.
    pub stereo_shift_m: Vector3<f64>,
    /// The heaviest object the jaws hold against gravity, 2·μ·F/g (`[gripper]
    /// friction_assumed`, `grip_force_n`), kg: anything heavier slips out, so no held object
    /// weighs more.
    pub max_held_mass_kg: f64,
}

/// The density a held object's payload is estimated with, kg/m³: the middle of what a table
/// holds (foam 30 … aluminium 2700), near water. The estimate is capped at what the jaws can
/// hold, so the servo's error in the object's weight stays below that weight.
pub const NOMINAL_DENSITY_KG_M3: f64 = 1000.0;
const GRAVITY_MPS2: f64 = 9.81;

impl Task {
    /// The task model of a configuration.
    pub fn from_config(cfg: &Config) -> Result<Self> {
        let planner = setup::planner(cfg, None);
        let arm = *planner.ik.arm();
        let geo = setup::geometry(cfg, &arm);
        let start_psi = planner
            .ik
            .arm_angle(&cfg.cell.start_q_rad)
            .map_err(|e| anyhow!("unable to use cell.start_q_rad since {e}"))?
            .0;
        let cam_x = (arm.fk_flange(&cfg.cell.start_q_rad) * cfg.camera.t_flange_camera.isometry())
            .rotation
            * Vector3::x();
        Ok(Self {
            planner,
            geo,
            start_q: cfg.cell.start_q_rad,
            start_psi,
            opening_max_m: cfg.gripper.opening_max_m,
            finger_thickness_m: cfg.gripper.finger_thickness_m,
            stereo_shift_m: cam_x * cfg.grasp.stereo_baseline_m,
            max_held_mass_kg: 2.0 * cfg.gripper.friction_assumed * cfg.gripper.grip_force_n
                / GRAVITY_MPS2,
        })
    }

    /// The payload a motion with `carry` in the jaws declares to the servo (`MotionCommand`
    /// `payload_kg`, `payload_com_tool_m`): the held box's volume at
    /// [`NOMINAL_DENSITY_KG_M3`], at most [`Self::max_held_mass_kg`]; its centre of mass at the
    /// TCP (the jaws close across the object, and the servo compensates the weight's force,
    /// which does not depend on where it acts).
    pub fn payload(&self, carry: &Carry) -> (f64, [f64; 3]) {
        let volume = carry.width_m.max(0.0) * carry.length_m.max(0.0) * carry.height_m.max(0.0);
        let mass = (volume * NOMINAL_DENSITY_KG_M3).min(self.max_held_mass_kg);
        (if mass.is_finite() { mass.max(0.0) } else { 0.0 }, [0.0; 3])
    }

    /// TCP pose of joints `q`.
    pub fn tcp(&self, q: &JointVector) -> Isometry3<f64> {
        self.planner.ik.arm().fk_tool(q)
    }

    /// Plans `m` from joints `q` (at rest); a first waypoint where the arm already is loses
    /// its zero-length segment.
    pub fn plan(
        &self,
        q: &JointVector,
        mut m: SequenceMove,
    ) -> Result<(PlannedMove, SequenceMove), PlanError> {
        let here = self.tcp(q);
        m.drop_coincident_waypoints(Some(&here));
        // A straight line that passes near the A1 axis would fold the elbow past its limit.
        self.geo.add_vias(&mut m, &here);
        if m.ends_at_start {
            m.request.end_psi = Some(self.start_psi);
        }
        let mv = self.planner.plan(q, &m.request)?;
        Ok((mv, m))
    }

    /// Transfer height: the configured travel height, or higher above `tallest_m`.
    pub fn travel_z(&self, tallest_m: f64) -> f64 {
        let floor = self.geo.tray.translation.z;
        let table = self.geo.table.translation.z;
        floor.max(table) + self.geo.travel_height_m.max(tallest_m + TRAVEL_CLEARANCE_M)
    }

    fn open_span(&self) -> f64 {
        0.5 * self.opening_max_m + self.finger_thickness_m
    }

    fn free_move(
        &self,
        name: &str,
        waypoints: Vec<(crate::motion::path::Waypoint, &str)>,
    ) -> MoveRequest {
        let (waypoints, labels): (Vec<_>, Vec<_>) = waypoints
            .into_iter()
            .map(|(w, l)| (w, l.to_string()))
            .unzip();
        MoveRequest {
            name: name.into(),
            waypoints,
            labels,
            guarded_from: None,
            slow_speed_mps: self.geo.guarded_speed_mps,
            guard: None,
            held: None,
            end_psi: None,
            lift_off_m: 0.0,
            finger_half_span_m: Some(self.open_span()),
        }
    }

    /// Up to travel height above `from`, then to the start pose (ends in the start
    /// configuration); `lift_off` when the move starts in contact.
    pub fn to_start(&self, from: &Isometry3<f64>, tallest_m: f64, lift_off: bool) -> SequenceMove {
        let up = SequenceGeometry::above(
            from,
            (self.travel_z(tallest_m) - from.translation.z).max(0.0),
        );
        let mut wps = Vec::new();
        if (up.translation.vector - from.translation.vector).norm() > 1e-3 {
            wps.push((self.geo.wp(up), "up to travel height"));
        }
        wps.push((self.geo.sharp(self.geo.start), "back to start"));
        let mut request = self.free_move("to start", wps);
        request.lift_off_m = if lift_off { self.geo.lift_off_m() } else { 0.0 };
        SequenceMove {
            request,
            contact: None,
            ends_at_start: true,
            thesis_moves: vec![],
        }
    }

    /// A straight free move to `pose` (the TCP, base frame), named `name`; commissioning moves
    /// (calibration views, jogging) between poses well above the table.
    pub fn move_to(&self, name: &str, pose: Isometry3<f64>) -> SequenceMove {
        SequenceMove {
            request: self.free_move(name, vec![(self.geo.sharp(pose), name)]),
            contact: None,
            ends_at_start: false,
            thesis_moves: vec![],
        }
    }

    /// Straight up to travel height above `from` (a retreat that does not need the start pose).
    pub fn up(&self, from: &Isometry3<f64>, tallest_m: f64, lift_off: bool) -> SequenceMove {
        let up = SequenceGeometry::above(
            from,
            (self.travel_z(tallest_m) - from.translation.z).max(0.0),
        );
        let mut request = self.free_move("up", vec![(self.geo.sharp(up), "up to travel height")]);
        request.lift_off_m = if lift_off { self.geo.lift_off_m() } else { 0.0 };
        SequenceMove {
            request,
            contact: None,
            ends_at_start: false,
            thesis_moves: vec![],
        }
    }

    /// The start pose shifted by the stereo baseline along the camera's x axis.
    pub fn stereo_shift(&self) -> SequenceMove {
        let mut shifted = self.geo.start;
        shifted.translation.vector += self.stereo_shift_m;
        let mut request = self.free_move(
            "stereo shift",
            vec![(self.geo.sharp(shifted), "camera baseline")],
        );
        request.finger_half_span_m = None;
        SequenceMove {
            request,
            contact: None,
            ends_at_start: false,
            thesis_moves: vec![],
        }
    }

    /// The jaw opening for approaching a candidate on the table.
    pub fn table_opening(&self, c: &GraspCandidate) -> f64 {
        (c.opening_m + 2.0 * TABLE_JAW_GAP_M).min(self.opening_max_m)
    }

    /// Approach over the chosen grasp, and the guarded descent onto it.
    pub fn grasp_moves(
        &self,
        choice: &Choice,
        height_m: f64,
        opening_m: f64,
    ) -> (SequenceMove, SequenceMove) {
        let table_z = self.geo.table.translation.z;
        let h = if height_m > 1e-3 {
            height_m
        } else {
            UNKNOWN_HEIGHT_M
        };
        self.geo.approach_then_descent(GuardedApproach {
            name: "grasp".into(),
            via: vec![],
            approach_label: "rotate + over the object".into(),
            target: choice.pose,
            contact_z: table_z,
            obstacle_top_z: table_z + h,
            held: None,
            thesis: vec![],
            lifts_off: false,
            finger_half_span_m: 0.5 * opening_m + self.finger_thickness_m,
        })
    }

    /// The tool pose over a slot, turned to the jaw direction nearest `reference_yaw`.
    pub fn slot_pose(&self, place_pose: &[f64; 7], reference_yaw: f64) -> Isometry3<f64> {
        let place = pose7(place_pose);
        down_pose(
            &Isometry3::identity(),
            place.translation.vector,
            nearest_equivalent_yaw(jaw_yaw(&place), reference_yaw),
        )
    }

    /// Lift from where the arm is (in contact when `lifts_off`), across at travel height, down
    /// over the slot; then the guarded descent onto the tray floor.
    pub fn carry_moves(
        &self,
        from: &Isometry3<f64>,
        carry: &Carry,
        tallest_m: f64,
        lifts_off: bool,
    ) -> (SequenceMove, SequenceMove) {
        let travel_z = self.travel_z(tallest_m);
        let place = carry.place_pose;
        let lift = SequenceGeometry::above(from, (travel_z - from.translation.z).max(0.0));
        let over_slot = Isometry3::from_parts(
            Translation3::new(place.translation.x, place.translation.y, travel_z),
            place.rotation,
        );
        let floor_z = self.geo.tray.translation.z;
        let h = if carry.height_m > 1e-3 {
            carry.height_m
        } else {
            UNKNOWN_HEIGHT_M
        };
        self.geo.approach_then_descent(GuardedApproach {
            name: "place".into(),
            via: vec![
                (self.geo.wp(lift), "lift".into()),
                (
                    self.geo.wp(over_slot),
                    "turn + across at travel height".into(),
                ),
            ],
            approach_label: "down over the slot".into(),
            target: place,
            contact_z: floor_z,
            obstacle_top_z: floor_z,
            held: Some(HeldObject::gripped(carry.length_m, carry.width_m, h)),
            thesis: vec![],
            lifts_off,
            finger_half_span_m: 0.5 * carry.width_m + self.finger_thickness_m,
        })
    }

    /// Over a tray object (at travel height) and down to the guarded start, then the guarded
    /// descent onto it, with the jaws open to `opening_m`.
    pub fn unpack_moves(
        &self,
        carry: &Carry,
        tallest_m: f64,
        opening_m: f64,
    ) -> (SequenceMove, SequenceMove) {
        let travel_z = self.travel_z(tallest_m);
        let place = carry.place_pose;
        let floor_z = self.geo.tray.translation.z;
        let h = if carry.height_m > 1e-3 {
            carry.height_m
        } else {
            UNKNOWN_HEIGHT_M
        };
        let over_slot = Isometry3::from_parts(
            Translation3::new(place.translation.x, place.translation.y, travel_z),
            place.rotation,
        );
        self.geo.approach_then_descent(GuardedApproach {
            name: "unpack".into(),
            via: vec![(self.geo.wp(over_slot), "over the object".into())],
            approach_label: "down over the object".into(),
            target: place,
            contact_z: floor_z,
            obstacle_top_z: floor_z + h,
            held: None,
            thesis: vec![],
            lifts_off: false,
            finger_half_span_m: 0.5 * opening_m + self.finger_thickness_m,
        })
    }

    /// Commissioning: from `from` (in contact when `lifts_off`) up to travel height, across over
    /// `at` (base x, y; z the surface's nominal height), down to `search_m` above it, then the
    /// guarded descent at `speed_mps` to `search_m` below it: a touch that finds the surface
    /// anywhere within ±`search_m` of where the config says it is. The tool points down with
    /// the start pose's jaw direction.
    pub fn touch_moves(
        &self,
        from: &Isometry3<f64>,
        at: &Vector3<f64>,
        search_m: f64,
        speed_mps: f64,
        lifts_off: bool,
    ) -> (SequenceMove, SequenceMove) {
        let mut geo = self.geo.clone();
        geo.guarded_clearance_m = search_m;
        geo.overtravel_m = search_m;
        geo.guarded_speed_mps = speed_mps;
        let travel_z = self.travel_z(0.0).max(at.z + search_m + geo.pre_approach_m);
        let target = down_pose(&Isometry3::identity(), *at, jaw_yaw(&self.geo.start));
        let lift = SequenceGeometry::above(from, (travel_z - from.translation.z).max(0.0));
        let over = Isometry3::from_parts(Translation3::new(at.x, at.y, travel_z), target.rotation);
        geo.approach_then_descent(GuardedApproach {
            name: "touch".into(),
            via: vec![
                (geo.wp(lift), "up to travel height".into()),
                (geo.wp(over), "across over the touch point".into()),
            ],
            approach_label: "down over the touch point".into(),
            target,
            contact_z: at.z,
            obstacle_top_z: at.z,
            held: None,
            thesis: vec![],
            lifts_off,
            finger_half_span_m: self.open_span(),
        })
    }

    /// Back up to the guarded start over a slot after landing on something.
    pub fn back_off(&self, from: &Isometry3<f64>, opening_m: f64) -> SequenceMove {
        let up =
            SequenceGeometry::above(from, self.geo.guarded_clearance_m + self.geo.pre_approach_m);
        let mut request =
            self.free_move("back off", vec![(self.geo.sharp(up), "up over the slot")]);
        request.lift_off_m = self.geo.lift_off_m();
        request.finger_half_span_m = Some(0.5 * opening_m + self.finger_thickness_m);
        SequenceMove {
            request,
            contact: None,
            ends_at_start: false,
            thesis_moves: vec![],
        }
    }

    /// Lift from the tray and carry to the handover pose.
    pub fn to_handover(
        &self,
        from: &Isometry3<f64>,
        carry: &Carry,
        tallest_m: f64,
    ) -> SequenceMove {
        let lift = SequenceGeometry::above(
            from,
            (self.travel_z(tallest_m) - from.translation.z).max(0.0),
        );
        let h = if carry.height_m > 1e-3 {
            carry.height_m
        } else {
            UNKNOWN_HEIGHT_M
        };
        let mut request = self.free_move(
            "handover",
            vec![
                (self.geo.wp(lift), "lift"),
                (self.geo.sharp(self.geo.handover), "to the handover pose"),
            ],
        );
        request.held = Some(HeldObject::gripped(carry.length_m, carry.width_m, h));
        request.lift_off_m = self.geo.lift_off_m();
        request.finger_half_span_m = Some(0.5 * carry.width_m + self.finger_thickness_m);
        SequenceMove {
            request,
            contact: None,
            ends_at_start: false,
            thesis_moves: vec![],
        }
    }

    /// Whether the arm reaches `pose` in the task configuration.
    pub fn reaches(&self, pose: &Isometry3<f64>) -> bool {
        self.planner
            .ik
            .family(pose, self.planner.gc)
            .ok()
            .and_then(|f| f.best())
            .is_some()
    }

    /// Whether a top-down grasp at `pose` (the TCP at the table, base frame) of an object
    /// `height_m` tall is reachable in the task configuration at every height its moves pass:
    /// the overtravel below the contact, the contact, the start of the guarded segment and
    /// travel height.
    pub fn reaches_grasp(&self, pose: &Isometry3<f64>, height_m: f64) -> bool {
        let approach = height_m + self.geo.guarded_clearance_m + self.geo.pre_approach_m;
        [
            -self.geo.overtravel_m,
            0.0,
            approach,
            self.geo.travel_height_m.max(approach),
        ]
        .iter()
        .all(|dz| self.reaches(&SequenceGeometry::above(pose, *dz)))
    }

    /// The planner's selected grasp if the arm reaches it (at the table, at the start of the
    /// guarded segment and at travel height) in the task configuration, else the best-scored
    /// reachable candidate of any object; each with the jaw direction nearer the start's first
    /// and the other one (yaw + π, the same grasp) second. Objects in `exclude` and candidates
    /// within [`FAILED_GRASP_RADIUS_M`] of a failed grasp are skipped.
    pub fn choose(
        &self,
        r: &GraspResponse,
        exclude: &[usize],
        failed_at: &[[f64; 2]],
    ) -> Option<Choice> {
        let mut cands: Vec<(usize, GraspCandidate)> =
            vec![(r.selected_object as usize, r.selected)];
        let mut rest: Vec<(usize, GraspCandidate)> = r
            .objects()
            .iter()
            .enumerate()
            .flat_map(|(i, o)| {
                o.candidates[..(o.n_candidates as usize).min(o.candidates.len())]
                    .iter()
                    .map(move |c| (i, *c))
            })
            .collect();
        rest.sort_by(|a, b| b.1.score.total_cmp(&a.1.score));
        cands.extend(rest);
        let table_z = self.geo.table.translation.z;
        let ref_yaw = jaw_yaw(&self.geo.start);
        for (rank, (object, c)) in cands.into_iter().enumerate() {
            if !(c.x_m.is_finite() && c.y_m.is_finite() && c.yaw_rad.is_finite()) {
                continue;
            }
            let near_failure = failed_at
                .iter()
                .any(|p| (p[0] - c.x_m).hypot(p[1] - c.y_m) < FAILED_GRASP_RADIUS_M);
            if exclude.contains(&object) || near_failure || object >= r.objects().len() {
                continue;
            }
            let h = r.objects()[object].height_m;
            let h = if h.is_finite() && h > 1e-3 {
                h
            } else {
                UNKNOWN_HEIGHT_M
            };
            let centre = self.geo.table * Point3::new(c.x_m, c.y_m, 0.0);
            let centre = Vector3::new(centre.x, centre.y, table_z);
            let yaw0 = jaw_yaw(&down_pose(&self.geo.table, centre, c.yaw_rad));
            let near = nearest_equivalent_yaw(yaw0, ref_yaw);
            for yaw in [near, near + std::f64::consts::PI] {
                let pose = down_pose(&Isometry3::identity(), centre, yaw);
                if self.reaches_grasp(&pose, h) {
                    return Some(Choice {
                        object,
                        candidate: c,
                        pose,
                        rank,
                    });
                }
            }
        }
        None
    }
}

/// The table-frame model of the chosen object for `planner/place`.
pub fn place_model(r: &GraspResponse, choice: &Choice) -> Result<PlaceModel> {
    place_model_with(r, choice.object, &choice.candidate)
}

/// The models of the plan's other objects that have a planned grasp (its first candidate), for
/// a set request: the tray is planned for everything in view, not one object at a time.
pub fn other_place_models(
    r: &GraspResponse,
    chosen: usize,
    excluded: &[usize],
) -> Vec<PlaceObject> {
    r.objects()
        .iter()
        .enumerate()
        .filter(|(i, o)| {
            *i != chosen && !excluded.contains(i) && o.planned != 0 && o.n_candidates > 0
        })
        .filter_map(|(i, o)| place_model_with(r, i, &o.candidates[0]).ok())
        .map(|m| m.object)
        .collect()
}

fn place_model_with(
    r: &GraspResponse,
    object: usize,
    candidate: &GraspCandidate,
) -> Result<PlaceModel> {
    let objs = r.objects();
    let o = objs.get(object).ok_or_else(|| {
        anyhow!(
            "the grasp plan has no object {} (of {})",
            object,
            objs.len()
        )
    })?;
    let c: Vec<[f64; 2]> = (0..4)
        .map(|i| [o.box_table_m[2 * i], o.box_table_m[2 * i + 1]])
        .collect();
    let d01 = [c[1][0] - c[0][0], c[1][1] - c[0][1]];
    let d12 = [c[2][0] - c[1][0], c[2][1] - c[1][1]];
    let size = [d01[0].hypot(d01[1]), d12[0].hypot(d12[1])];
    if !(size[0] > 1e-4 && size[1] > 1e-4) {
        bail!(
            "the grasp plan's min-area box of object {} is degenerate ({size:?})",
            object
        );
    }
    let center = [
        0.25 * c.iter().map(|p| p[0]).sum::<f64>(),
        0.25 * c.iter().map(|p| p[1]).sum::<f64>(),
    ];
    Ok(PlaceModel {
        object: PlaceObject {
            center_m: center,
            size_m: size,
            angle_rad: d01[1].atan2(d01[0]),
            grasp_point_m: [candidate.x_m, candidate.y_m],
            grasp_yaw_rad: candidate.yaw_rad,
            grasp_height_m: 0.0,
        },
        height_m: if o.height_m.is_finite() {
            o.height_m.max(0.0)
        } else {
            0.0
        },
        length_m: size[0].max(size[1]),
        width_m: size[0].min(size[1]),
    })
}

/// A pose from `[x, y, z, qx, qy, qz, qw]`.
pub fn pose7(p: &[f64; 7]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(p[6], p[3], p[4], p[5])),
    )
}

/// `[x, y, z, qx, qy, qz, qw]` of a pose.
pub fn pose_to7(p: &Isometry3<f64>) -> [f64; 7] {
    [
        p.translation.x,
        p.translation.y,
        p.translation.z,
        p.rotation.i,
        p.rotation.j,
        p.rotation.k,
        p.rotation.w,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo_config() -> Config {
        Config::load(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/tidyarm.toml"),
        )
        .unwrap()
    }

    #[test]
    fn the_placement_model_comes_from_the_chosen_objects_min_area_box() {
        let mut r = GraspResponse {
            n_objects: 2,
            ..GraspResponse::default()
        };
        // Object 1: a 0.10 × 0.02 box at (0.05, −0.02), turned by 0.3 rad, 18 mm tall.
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        let corners = [(-0.05, -0.01), (0.05, -0.01), (0.05, 0.01), (-0.05, 0.01)];
        for (i, (x, y)) in corners.iter().enumerate() {
            r.objects[1].box_table_m[2 * i] = 0.05 + c * x - s * y;
            r.objects[1].box_table_m[2 * i + 1] = -0.02 + s * x + c * y;
        }
        r.objects[1].height_m = 0.018;
        let cand = GraspCandidate {
            x_m: 0.052,
            y_m: -0.019,
            yaw_rad: 0.3 + std::f64::consts::FRAC_PI_2,
            opening_m: 0.04,
            ..GraspCandidate::default()
        };
        let choice = Choice {
            object: 1,
            candidate: cand,
            pose: Isometry3::identity(),
            rank: 3,
        };
        let m = place_model(&r, &choice).unwrap();
        let o = m.object;
        assert!((o.center_m[0] - 0.05).abs() < 1e-12 && (o.center_m[1] + 0.02).abs() < 1e-12);
        assert!((o.size_m[0] - 0.10).abs() < 1e-12 && (o.size_m[1] - 0.02).abs() < 1e-12);
        assert!((o.angle_rad - 0.3).abs() < 1e-12);
        assert_eq!(o.grasp_point_m, [0.052, -0.019]);
        assert!(
            (m.height_m - 0.018).abs() < 1e-12
                && m.length_m == o.size_m[0]
                && m.width_m == o.size_m[1]
        );
        // A degenerate box (all corners in one point) is an error, not a zero-size placement.
        r.objects[1].box_table_m = [0.0; 8];
        let e = place_model(&r, &choice).unwrap_err().to_string();
        assert!(e.contains("degenerate"), "{e}");
        // NaN heights (no estimate) become 0 = unknown.
        r.objects[1].box_table_m[2] = 0.1;
        r.objects[1].box_table_m[4] = 0.1;
        r.objects[1].box_table_m[5] = 0.02;
        r.objects[1].box_table_m[7] = 0.02;
        r.objects[1].height_m = f64::NAN;
        assert_eq!(place_model(&r, &choice).unwrap().height_m, 0.0);
    }

    #[test]
    fn an_unreachable_candidate_is_passed_over_for_a_reachable_one() {
        let task = Task::from_config(&repo_config()).unwrap();
        let mut r = GraspResponse {
            n_objects: 2,
            ..GraspResponse::default()
        };
        // The planner's choice lies 3 m away on the table; object 1's candidate at the origin.
        r.selected_object = 0;
        r.selected = GraspCandidate {
            x_m: 3.0,
            y_m: 0.0,
            opening_m: 0.03,
            score: 1.0,
            ..GraspCandidate::default()
        };
        r.objects[0].n_candidates = 1;
        r.objects[0].candidates[0] = r.selected;
        r.objects[1].n_candidates = 1;
        r.objects[1].candidates[0] = GraspCandidate {
            x_m: 0.0,
            y_m: 0.0,
            opening_m: 0.03,
            score: 0.5,
            ..GraspCandidate::default()
        };
        r.objects[1].height_m = 0.02;
        let c = task.choose(&r, &[], &[]).expect("object 1 is reachable");
        assert_eq!(c.object, 1);
        assert!(c.rank > 0);
        // Excluded, or where a grasp failed: nothing left.
        assert!(task.choose(&r, &[1], &[]).is_none());
        assert!(task.choose(&r, &[], &[[0.005, 0.0]]).is_none());
    }

    #[test]
    fn a_return_across_the_base_goes_around_it_and_keeps_its_labels() {
        let task = Task::from_config(&repo_config()).unwrap();
        let start = task.geo.start.translation.vector;
        let r = start.x.hypot(start.y);
        // From the start turned 120° about the A1 axis the straight line back passes at
        // r·cos 60° from the axis, where the elbow folds past its limit.
        let turn =
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 120f64.to_radians());
        let from = Isometry3::from_parts(
            Translation3::from(turn * start),
            turn * task.geo.start.rotation,
        );
        let mut m = task.to_start(&from, 0.02, false);
        assert!(m.thesis_moves.is_empty());
        let n = m.request.waypoints.len();
        task.geo.add_vias(&mut m, &from);
        assert_eq!(m.request.waypoints.len(), n + 1);
        assert_eq!(m.request.labels.len(), n + 1);
        let via = m.request.waypoints[n - 1].pose.translation.vector;
        assert!(via.x.hypot(via.y) > 0.45 && via.x.hypot(via.y) > 0.6 * r);
        assert_eq!(m.request.labels[n - 1], "back to start (around the base)");
        assert_eq!(m.request.labels[n], "back to start");
    }

    #[test]
    fn every_move_of_one_pick_plans_from_the_start_pose() {
        let task = Task::from_config(&repo_config()).unwrap();
        let mut r = GraspResponse {
            n_objects: 1,
            ..GraspResponse::default()
        };
        r.selected = GraspCandidate {
            x_m: 0.0,
            y_m: 0.0,
            opening_m: 0.02,
            ..GraspCandidate::default()
        };
        r.objects[0].height_m = 0.02;
        let choice = task.choose(&r, &[], &[]).unwrap();
        let opening = task.table_opening(&choice.candidate);
        let (approach, descent) = task.grasp_moves(&choice, 0.02, opening);
        let (mv, _) = task.plan(&task.start_q, approach).expect("approach plans");
        let (mv2, descent) = task.plan(&mv.end_q(), descent).expect("descent plans");
        assert_eq!(descent.request.guarded_from, Some(0));
        assert!(mv2.guard.is_some());
        let bottom = task.tcp(&mv2.end_q());
        assert!(
            bottom.translation.z < task.geo.table.translation.z,
            "the descent ends below the contact"
        );
        let slot = task.geo.tray * Point3::new(0.05, 0.05, 0.0);
        let carry = Carry {
            place_pose: down_pose(&Isometry3::identity(), slot.coords, jaw_yaw(&choice.pose)),
            width_m: 0.02,
            length_m: 0.1,
            height_m: 0.02,
        };
        let on_table = task.tcp(&mv2.end_q());
        let (transfer, place) = task.carry_moves(&on_table, &carry, 0.02, true);
        let (mv3, _) = task.plan(&mv2.end_q(), transfer).expect("transfer plans");
        let (mv4, _) = task.plan(&mv3.end_q(), place).expect("place descent plans");
        let (mv5, _) = task
            .plan(
                &mv4.end_q(),
                task.to_start(&task.tcp(&mv4.end_q()), 0.02, true),
            )
            .expect("back to start plans");
        let end = mv5.end_q();
        for j in 0..7 {
            assert!(
                (end[j] - task.start_q[j]).abs() < 1e-3,
                "joint {j} ends at the start"
            );
        }
    }
}
