//! The simulated cell's world state: the scenario's objects on the pickup table, on the tray, in
//! the hand (or not yet placed / taken by the person), the PG70 between the fingers, the contacts
//! of fingers and held object with the table, object tops and the tray (external force on the
//! arm through [`crate::krc::contact::ExternalForces`]), grasps decided by the judge, held
//! objects travelling with the gripper, releases that land with their pivot, and the landing and
//! pushing events of the thesis's placement and regrasp failures.
//!
//! Frames: object poses are in the pickup-table frame (`scene::Object::pose`, and `pose3` once an
//! object is held, pivoted or on the tray); the arm comes in as `T_base_tool`.
//!
//! Plug-in: [`install`] adds the cell to `robot-sim run` (a per-cycle hook stepping the world
//! and the gripper in robot time, a contact model, and the PG70 PTY worker). The live scene for
//! the renderer is [`live_scene`].

use std::sync::{Arc, Mutex, OnceLock};

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::gripper::{JawEvent, JawMode, Pg70Device, Pg70Params};
use crate::judge::{self, Grasp, JudgeObject, JudgeParams, Outcome, geom};
use crate::krc::contact::{AppliedWrench, ContactState, ExternalForces};
use crate::person::{Person, PersonAction, PersonParams, PersonView};
use crate::scene::{Object, Pose2, Scene};

/// Where an object is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Place {
    /// Not yet put on the table by the person.
    Pending,
    /// Resting on the pickup table.
    Table,
    /// Resting on the tray.
    Tray,
    /// In the gripper.
    Held,
    /// Taken away by the person (handover, tray cleared).
    Gone,
}

/// Something that happened in the cell (recorded, with the robot time).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum CellEvent {
    /// The jaws closed on an object; the judge's outcome decides what happened.
    Grasp {
        object: String,
        outcome: Outcome,
        opening_m: f64,
    },
    /// A held object was released and landed.
    Release {
        object: String,
        place: Place,
        x_m: f64,
        y_m: f64,
        yaw_rad: f64,
    },
    /// A released object landed (partly) on another one, which was pushed aside.
    LandedOn {
        object: String,
        on: String,
        moved_m: f64,
    },
    /// A finger or the held object pushed an object sideways.
    Pushed {
        object: String,
        by: String,
        moved_m: f64,
    },
    /// The object turned in the jaws (SLIP_YAW: the squeeze turned it, it was not held).
    Yawed { object: String, rotation_rad: f64 },
    /// The person put an object on the table.
    Placed { object: String },
    /// The person took the object at the handover.
    TakenByPerson { object: String },
    /// The person cleared the tray by hand.
    TrayCleared { objects: usize },
}

/// A recorded event.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Recorded {
    pub robot_time_s: f64,
    #[serde(flatten)]
    pub event: CellEvent,
}

/// Geometry and contact settings of the cell.
#[derive(Debug, Clone)]
pub struct CellParams {
    pub t_base_table: Isometry3<f64>,
    pub t_base_tray: Isometry3<f64>,
    pub tray_size_m: [f64; 2],
    pub stiffness_n_per_m: f64,
    pub damping_n_s_per_m: f64,
    pub judge: JudgeParams,
}

impl CellParams {
    /// From the configuration.
    pub fn from_config(cfg: &rt_config::Config) -> CellParams {
        CellParams {
            t_base_table: cfg.true_t_base_table(),
            t_base_tray: cfg.true_t_base_tray(),
            tray_size_m: cfg.cell.tray.size_m,
            stiffness_n_per_m: cfg.sim.krc.table_stiffness_n_per_m,
            damping_n_s_per_m: cfg.sim.krc.table_damping_n_s_per_m,
            judge: JudgeParams::from_config(cfg),
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Held {
    index: usize,
    t_tool_object: Isometry3<f64>,
    /// The opening the jaws hold it at.
    opening_m: f64,
}

/// The world.
pub struct Cell {
    pub params: CellParams,
    /// Every object of the scenario (poses in the table frame).
    pub scene: Scene,
    /// Where each object is (same order as `scene.objects`).
    pub places: Vec<Place>,
    /// The PG70.
    pub gripper: Pg70Device,
    /// The person.
    pub person: Person,
    /// Events so far.
    pub events: Vec<Recorded>,
    held: Option<Held>,
    /// The opening when the jaws started the current closing.
    close_from_m: Option<f64>,
    robot_time_s: f64,
    t_base_tool: Isometry3<f64>,
    tcp_speed_mps: f64,
    pull_n: Vector3<f64>,
    pushing: Vec<bool>,
    /// A finger came down onto this object's top and still stands on it (a top contact, not a
    /// side push, however deep the arm presses).
    on_top: Vec<bool>,
    /// A finger overlaps this object's footprint from below its top (it is beside the object:
    /// jaws just opened around it, rising out): it cannot land on the top until it leaves the
    /// footprint or rises above the top.
    beside: Vec<bool>,
    /// Fingertip height (table frame) at the last [`Self::update_on_top`]; +∞ without vertical
    /// fingers. A finger only comes down onto a top it was above the cycle before.
    prev_tip_z: f64,
}

fn yaw_of(r: &UnitQuaternion<f64>) -> f64 {
    let x = r * Vector3::x();
    x.y.atan2(x.x)
}

impl Cell {
    /// A cell with `scene`'s objects placed by the person's script.
    pub fn new(
        params: CellParams,
        scene: Scene,
        gripper: Pg70Params,
        person: PersonParams,
    ) -> Cell {
        let person = Person::new(person);
        let n = scene.objects.len();
        let on = person.initial_on_table(n);
        let places = (0..n)
            .map(|i| if i < on { Place::Table } else { Place::Pending })
            .collect();
        let opening = gripper.stroke_m;
        Cell {
            params,
            scene,
            places,
            gripper: Pg70Device::new(gripper, opening),
            person,
            events: Vec::new(),
            held: None,
            close_from_m: None,
            robot_time_s: 0.0,
            t_base_tool: Isometry3::identity(),
            tcp_speed_mps: 0.0,
            pull_n: Vector3::zeros(),
            pushing: vec![false; n],
            on_top: vec![false; n],
            beside: vec![false; n],
            prev_tip_z: f64::INFINITY,
        }
    }

    fn record(&mut self, event: CellEvent) {
        eprintln!(
            "robot-sim cell: {}",
            serde_json::to_string(&Recorded {
                robot_time_s: self.robot_time_s,
                event: event.clone()
            })
            .unwrap_or_default()
        );
        self.events.push(Recorded {
            robot_time_s: self.robot_time_s,
            event,
        });
    }

    /// The object held now, if any.
    pub fn held_object(&self) -> Option<&Object> {
        self.held.map(|h| &self.scene.objects[h.index])
    }

    /// The tool in the table frame.
    fn t_table_tool(&self) -> Isometry3<f64> {
        self.params.t_base_table.inverse() * self.t_base_tool
    }

    /// Height of the tray surface in the table frame and the table → tray transform.
    fn tray_frame(&self) -> Isometry3<f64> {
        self.params.t_base_table.inverse() * self.params.t_base_tray
    }

    fn in_tray(&self, p: [f64; 2]) -> bool {
        let t = self.tray_frame().inverse() * Point3::new(p[0], p[1], 0.0);
        t.x >= 0.0
            && t.y >= 0.0
            && t.x <= self.params.tray_size_m[0]
            && t.y <= self.params.tray_size_m[1]
    }

    /// Height of the support surface under an object resting at `place` (table frame z).
    fn base_z(&self, place: Place) -> f64 {
        match place {
            Place::Tray => self.tray_frame().translation.z,
            _ => 0.0,
        }
    }

    /// Footprint (table frame, current pose) of object `i`.
    fn footprint(&self, i: usize) -> Vec<[f64; 2]> {
        let o = &self.scene.objects[i];
        match o.pose3 {
            Some(t) => o
                .outer_obj_m
                .iter()
                .map(|q| {
                    let p = t * Point3::new(q[0], q[1], 0.0);
                    [p.x, p.y]
                })
                .collect(),
            None => o.polygon_table(),
        }
    }

    /// The judge's view of the objects resting at `place`, with the index map.
    fn judge_objects(&self, place: Place) -> (Vec<JudgeObject>, Vec<usize>) {
        let mut objs = Vec::new();
        let mut map = Vec::new();
        for (i, o) in self.scene.objects.iter().enumerate() {
            if self.places[i] != place {
                continue;
            }
            let mut j = JudgeObject::from_scene(o);
            j.polygon_m = self.footprint(i);
            let c = o.com_table();
            j.com_m = [c[0], c[1]];
            objs.push(j);
            map.push(i);
        }
        (objs, map)
    }

    /// The grasp the tool pose and the jaws' approach opening define (table frame).
    fn tool_grasp(&self, opening_m: f64) -> Grasp {
        let t = self.t_table_tool();
        let y = t.rotation * Vector3::y();
        Grasp {
            x_m: t.translation.x,
            y_m: t.translation.y,
            yaw_rad: y.y.atan2(y.x),
            opening_m,
        }
    }

    /// The object between the open jaws (reaching below its top), with its extent along the
    /// closing direction and the offset of its middle from the grasp centre.
    fn between_jaws(&self) -> Option<(usize, f64, f64)> {
        let t = self.t_table_tool();
        let down = (t.rotation * Vector3::z()).z;
        if down > -0.9 {
            return None; // the approach axis is not (nearly) vertical
        }
        let tip_z = t.translation.z;
        let g = self.tool_grasp(self.gripper.opening_m);
        let half = 0.5 * self.gripper.opening_m;
        let hw = 0.5 * self.params.judge.pad_width_m;
        let mut best: Option<(usize, f64, f64)> = None;
        for i in 0..self.scene.objects.len() {
            if !matches!(self.places[i], Place::Table | Place::Tray) {
                continue;
            }
            let top = self.base_z(self.places[i]) + self.scene.objects[i].height_m;
            if tip_z >= top || tip_z < self.base_z(self.places[i]) - 0.01 {
                continue;
            }
            let local: Vec<geom::P2> = self
                .footprint(i)
                .iter()
                .map(|&q| geom::to_local(q, [g.x_m, g.y_m], g.yaw_rad))
                .collect();
            let c = geom::clip_to_strip(&local, hw);
            if c.len() < 3 || geom::area(&c) < 1e-10 {
                continue;
            }
            let (lo, hi) = c
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), q| {
                    (a.min(q[0]), b.max(q[0]))
                });
            // Between the jaws: it fits the opening and its middle lies between the fingers; a
            // closing jaw that reached it first pushes it along (up to half a finger deep).
            let tf = self.params.judge.finger_thickness_m;
            let mid = 0.5 * (lo + hi);
            if hi - lo > 2.0 * half + 1e-4
                || mid.abs() > half
                || lo < -half - 0.5 * tf
                || hi > half + 0.5 * tf
            {
                continue; // not between the jaws (under or beside a finger)
            }
            if best.is_none_or(|b| mid.abs() < b.2.abs()) {
                best = Some((i, hi - lo, mid));
            }
        }
        best
    }

    /// One KRC cycle: the arm is at `t_base_tool`; `dt_s` of robot time passed.
    pub fn step(&mut self, robot_time_s: f64, t_base_tool: &Isometry3<f64>, dt_s: f64) {
        let prev = self.t_base_tool.translation.vector;
        self.robot_time_s = robot_time_s;
        self.t_base_tool = *t_base_tool;
        self.tcp_speed_mps = if dt_s > 0.0 {
            (t_base_tool.translation.vector - prev).norm() / dt_s
        } else {
            0.0
        };

        // The gripper: the jaws meet the object between them (or the held one).
        let was_grip = matches!(self.gripper.mode, JawMode::Grip { .. });
        let between = if self.held.is_none() {
            self.between_jaws()
        } else {
            None
        };
        let obstacle = match self.held {
            Some(h) => Some(h.opening_m),
            None => between.map(|b| b.1),
        };
        self.gripper.step(dt_s, obstacle);
        if !was_grip && matches!(self.gripper.mode, JawMode::Grip { .. }) {
            self.close_from_m = Some(self.gripper.opening_m);
        }
        for e in self.gripper.take_events() {
            if let JawEvent::Blocked { opening_m } = e
                && self.held.is_none()
                && let Some((i, _, mid)) = between
            {
                self.close_on(i, opening_m, mid);
            }
        }
        // Opening the jaws hands the object to a pulling person, or releases it.
        if let Some(h) = self.held
            && self.gripper.opening_m > h.opening_m + 0.0005
        {
            if self.pull_n.norm() > 0.0 {
                self.held = None;
                self.places[h.index] = Place::Gone;
                let object = self.scene.objects[h.index].name.clone();
                self.record(CellEvent::TakenByPerson { object });
            } else {
                self.release();
            }
        }
        // The held object travels with the gripper.
        if let Some(h) = self.held {
            let t = self.t_table_tool() * h.t_tool_object;
            self.scene.objects[h.index].pose3 = Some(t);
        }
        self.update_on_top();
        self.push_objects();
        self.person_step();
    }

    fn close_on(&mut self, i: usize, opening_m: f64, mid: f64) {
        let place = self.places[i];
        // The first jaw to touch pushes the object until both touch (benign translation).
        let g = self.tool_grasp(self.close_from_m.unwrap_or(self.gripper.opening_m));
        let a = [g.yaw_rad.cos(), g.yaw_rad.sin()];
        self.translate(i, [-a[0] * mid, -a[1] * mid]);
        let (objs, map) = self.judge_objects(place);
        let Some(k) = map.iter().position(|&j| j == i) else {
            return;
        };
        // The judge uses the force the jaws actually clamp with (the MOVE_GRIP current).
        let mut jp = self.params.judge.clone();
        if self.gripper.clamp_force_n() > 0.0 {
            jp.grip_force_n = self.gripper.clamp_force_n();
        }
        let v = judge::check_nominal(&jp, &objs, k, &g);
        let name = self.scene.objects[i].name.clone();
        self.record(CellEvent::Grasp {
            object: name.clone(),
            outcome: v.outcome,
            opening_m,
        });
        let t_table_tool = self.t_table_tool();
        let base = self.base_z(place);
        let t_table_obj = self.pose3_of(i, base);
        match v.outcome {
            Outcome::Success => {
                self.attach(i, t_table_tool.inverse() * t_table_obj, opening_m);
            }
            Outcome::Pivot => {
                // It turns about the jaw axis until its centre of mass hangs below the axis.
                let o = &self.scene.objects[i];
                let (Some([p1, p2]), Some(z_g)) = (v.contacts_m, v.margins.grasp_height_m) else {
                    return;
                };
                let axis_z = base + o.height_m - 0.5 * z_g;
                let a3 = Vector3::new(p2[0] - p1[0], p2[1] - p1[1], 0.0);
                let axis = if a3.norm() > 1e-9 {
                    a3.normalize()
                } else {
                    Vector3::new(a[0], a[1], 0.0)
                };
                let pa = Vector3::new(p1[0], p1[1], axis_z);
                let c = o.com_table();
                let vc = Vector3::new(c[0], c[1], c[2]) - pa;
                let vc = vc - axis * axis.dot(&vc);
                let down = -Vector3::z();
                let ang = vc.cross(&down).dot(&axis).atan2(vc.dot(&down));
                let r = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), ang);
                let about = Translation3::from(pa) * r * Translation3::from(-pa);
                let turned = Isometry3::from_parts(about.translation, about.rotation) * t_table_obj;
                self.attach(i, t_table_tool.inverse() * turned, opening_m);
            }
            Outcome::SlipYaw => {
                if let Some(th) = judge::squeeze_rotation(&self.params.judge, &objs[k], &g)
                    && th != 0.0
                {
                    self.rotate_about(i, [g.x_m, g.y_m], th);
                    self.record(CellEvent::Yawed {
                        object: name,
                        rotation_rad: th,
                    });
                }
            }
            // SLIP_LIFT: clamped, but it stays when the gripper lifts (the jaws then close).
            // MISS / TOO_WIDE / COLLIDE_NEIGHBOUR / TOO_FLAT: not held.
            _ => {}
        }
    }

    fn pose3_of(&self, i: usize, base_z: f64) -> Isometry3<f64> {
        let o = &self.scene.objects[i];
        o.pose3
            .unwrap_or_else(|| Translation3::new(0.0, 0.0, base_z) * o.pose.to_isometry())
    }

    fn attach(&mut self, i: usize, t_tool_object: Isometry3<f64>, opening_m: f64) {
        self.places[i] = Place::Held;
        self.held = Some(Held {
            index: i,
            t_tool_object,
            opening_m,
        });
        self.scene.objects[i].pose3 = Some(self.t_table_tool() * t_tool_object);
    }

    fn translate(&mut self, i: usize, d: [f64; 2]) {
        let o = &mut self.scene.objects[i];
        o.pose.x_m += d[0];
        o.pose.y_m += d[1];
        if let Some(t) = o.pose3.as_mut() {
            t.translation.x += d[0];
            t.translation.y += d[1];
        }
    }

    fn rotate_about(&mut self, i: usize, c: [f64; 2], th: f64) {
        let o = &mut self.scene.objects[i];
        let (s, k) = th.sin_cos();
        let d = [o.pose.x_m - c[0], o.pose.y_m - c[1]];
        o.pose.x_m = c[0] + k * d[0] - s * d[1];
        o.pose.y_m = c[1] + s * d[0] + k * d[1];
        o.pose.yaw_rad += th;
        if let Some(t) = o.pose3.as_mut() {
            let base = t.translation.z;
            *t = Translation3::new(0.0, 0.0, base) * o.pose.to_isometry();
        }
    }

    /// Drops the held object: it lands flat where its centre of mass is, with the yaw it has
    /// now (a pivoted object lands displaced: "with its pivot").
    pub fn release(&mut self) {
        let Some(h) = self.held.take() else { return };
        let i = h.index;
        let o = &self.scene.objects[i];
        let t = o.pose3.unwrap_or_else(|| o.pose.to_isometry());
        let com = o.com_table();
        let yaw = yaw_of(&t.rotation);
        let c_obj = o.com_obj();
        let (s, k) = yaw.sin_cos();
        let pose = Pose2 {
            x_m: com[0] - (k * c_obj[0] - s * c_obj[1]),
            y_m: com[1] - (s * c_obj[0] + k * c_obj[1]),
            yaw_rad: yaw,
        };
        let place = if self.in_tray([com[0], com[1]]) {
            Place::Tray
        } else {
            Place::Table
        };
        let base = self.base_z(place);
        {
            let o = &mut self.scene.objects[i];
            o.pose = pose;
            o.pose3 = (place == Place::Tray)
                .then(|| Translation3::new(0.0, 0.0, base) * pose.to_isometry());
        }
        self.places[i] = place;
        let name = self.scene.objects[i].name.clone();
        self.record(CellEvent::Release {
            object: name.clone(),
            place,
            x_m: pose.x_m,
            y_m: pose.y_m,
            yaw_rad: yaw,
        });
        // Landing on another object: it is pushed aside.
        let fp = self.footprint(i);
        for j in 0..self.scene.objects.len() {
            if j == i || self.places[j] != place {
                continue;
            }
            let other = self.footprint(j);
            if overlap(&fp, &other) {
                let moved = self.separate(j, &fp);
                let on = self.scene.objects[j].name.clone();
                self.record(CellEvent::LandedOn {
                    object: name.clone(),
                    on,
                    moved_m: moved,
                });
            }
        }
    }

    /// Moves object `j` away from `blocker` (along the line between their centroids) until their
    /// footprints no longer overlap; returns the distance moved.
    fn separate(&mut self, j: usize, blocker: &[[f64; 2]]) -> f64 {
        let cb = centroid(blocker);
        let cj = centroid(&self.footprint(j));
        let mut d = [cj[0] - cb[0], cj[1] - cb[1]];
        let n = (d[0] * d[0] + d[1] * d[1]).sqrt();
        d = if n > 1e-9 {
            [d[0] / n, d[1] / n]
        } else {
            [1.0, 0.0]
        };
        let step = 0.001;
        let mut moved = 0.0;
        while moved < 0.3 && overlap(blocker, &self.footprint(j)) {
            self.translate(j, [d[0] * step, d[1] * step]);
            moved += step;
        }
        moved
    }

    /// The two finger footprints (table frame) and the fingertip height, when the approach axis
    /// is (nearly) vertical.
    fn finger_rects(&self, t_table_tool: &Isometry3<f64>) -> Option<([Vec<[f64; 2]>; 2], f64)> {
        if (t_table_tool.rotation * Vector3::z()).z >= -0.9 {
            return None;
        }
        let hw = 0.5 * self.params.judge.pad_width_m;
        let half = 0.5 * self.gripper.opening_m;
        let tf = self.params.judge.finger_thickness_m;
        let g = [t_table_tool.translation.x, t_table_tool.translation.y];
        let y = t_table_tool.rotation * Vector3::y();
        let yaw = y.y.atan2(y.x);
        let rect = |sgn: f64| -> Vec<[f64; 2]> {
            let (s0, s1) = (sgn * half, sgn * (half + tf));
            [[s0, -hw], [s1, -hw], [s1, hw], [s0, hw]]
                .iter()
                .map(|&q| geom::to_world(q, g, yaw))
                .collect()
        };
        Some(([rect(1.0), rect(-1.0)], t_table_tool.translation.z))
    }

    /// Tracks which objects a finger stands on (came down from above onto the top) and which
    /// it is beside (entered the footprint below the top: from beside it, rising out of it, or
    /// sideways — as a retreat's first millimetres may drift into a neighbour on the tray).
    fn update_on_top(&mut self) {
        let t = self.t_table_tool();
        let fingers = self.finger_rects(&t);
        let tips_z = fingers.as_ref().map_or(f64::INFINITY, |(_, z)| *z);
        for i in 0..self.scene.objects.len() {
            let resting = matches!(self.places[i], Place::Table | Place::Tray);
            let (overlapping, tip_z) = match (&fingers, resting) {
                (Some((r, z)), true) => {
                    let fp = self.footprint(i);
                    (r.iter().any(|q| overlap(q, &fp)), *z)
                }
                _ => (false, f64::INFINITY),
            };
            let top = self.base_z(self.places[i]) + self.scene.objects[i].height_m;
            // Down onto the top: standing on it, above it, or within the first millimetres
            // below it having been above it the cycle before.
            let came_down =
                self.on_top[i] || tip_z >= top || (self.prev_tip_z >= top && tip_z >= top - 0.005);
            self.beside[i] =
                overlapping && !self.on_top[i] && tip_z <= top && (self.beside[i] || !came_down);
            self.on_top[i] = overlapping && !self.beside[i] && came_down;
        }
        self.prev_tip_z = tips_z;
    }

    /// Fingers (and the held object) below an object's top push it sideways.
    fn push_objects(&mut self) {
        let t = self.t_table_tool();
        let tip_z = t.translation.z;
        let hw = 0.5 * self.params.judge.pad_width_m;
        let half = 0.5 * self.gripper.opening_m;
        let tf = self.params.judge.finger_thickness_m;
        let g = [t.translation.x, t.translation.y];
        let y = t.rotation * Vector3::y();
        let yaw = y.y.atan2(y.x);
        let mut pushers: Vec<(String, Vec<[f64; 2]>, f64)> = Vec::new();
        if (t.rotation * Vector3::z()).z < -0.9 {
            for sgn in [1.0, -1.0] {
                let (s0, s1) = (sgn * half, sgn * (half + tf));
                let rect = [[s0, -hw], [s1, -hw], [s1, hw], [s0, hw]];
                pushers.push((
                    "finger".into(),
                    rect.iter().map(|&q| geom::to_world(q, g, yaw)).collect(),
                    tip_z,
                ));
            }
        }
        if let Some(h) = self.held {
            let fp = self.footprint(h.index);
            let o = &self.scene.objects[h.index];
            let bottom = o
                .outer_obj_m
                .iter()
                .flat_map(|q| {
                    [0.0, o.height_m].map(|z| {
                        (o.pose3.unwrap_or_else(|| o.pose.to_isometry())
                            * Point3::new(q[0], q[1], z))
                        .z
                    })
                })
                .fold(f64::INFINITY, f64::min);
            pushers.push((o.name.clone(), fp, bottom));
        }
        let between = self.between_jaws().map(|b| b.0);
        for i in 0..self.scene.objects.len() {
            if !matches!(self.places[i], Place::Table | Place::Tray)
                || Some(i) == between
                || self.on_top[i]
            {
                continue;
            }
            let base = self.base_z(self.places[i]);
            let top = base + self.scene.objects[i].height_m;
            let mut pushed_by = None;
            for (name, poly, low) in &pushers {
                // Well below the top (> 5 mm): it came from the side, not down onto the top.
                if *low < top - 0.005 && *low > base - 0.05 && overlap(poly, &self.footprint(i)) {
                    let moved = self.separate(i, poly);
                    pushed_by = Some((name.clone(), moved));
                }
            }
            match pushed_by {
                Some((by, moved)) if moved > 0.0 => {
                    if !self.pushing[i] {
                        let object = self.scene.objects[i].name.clone();
                        self.record(CellEvent::Pushed {
                            object,
                            by,
                            moved_m: moved,
                        });
                    }
                    self.pushing[i] = true;
                }
                _ => self.pushing[i] = false,
            }
        }
    }

    fn person_step(&mut self) {
        let on_table = self.places.iter().filter(|p| **p == Place::Table).count();
        let pending = self.places.iter().filter(|p| **p == Place::Pending).count();
        let view = PersonView {
            robot_time_s: self.robot_time_s,
            t_base_tool: &self.t_base_tool,
            tcp_speed_mps: self.tcp_speed_mps,
            robot_holds: self.held.is_some(),
            objects_on_table: on_table,
            objects_pending: pending,
        };
        self.pull_n = Vector3::zeros();
        match self.person.step(&view) {
            PersonAction::None => {}
            PersonAction::PlaceNext => {
                if let Some(i) = self.places.iter().position(|p| *p == Place::Pending) {
                    self.places[i] = Place::Table;
                    let object = self.scene.objects[i].name.clone();
                    self.record(CellEvent::Placed { object });
                }
            }
            PersonAction::Pull { force_base_n } => self.pull_n = force_base_n,
        }
    }

    /// Whether the person pulls at the held object now (opening the jaws then hands it over).
    pub fn person_pulls(&self) -> bool {
        self.pull_n.norm() > 0.0
    }

    /// "Tray cleared by hand?": the person's answer; when yes the tray's objects are gone.
    pub fn tray_cleared_by_hand(&mut self) -> bool {
        if !self.person.tray_cleared_by_hand() {
            return false;
        }
        let mut n = 0;
        for p in self.places.iter_mut() {
            if *p == Place::Tray {
                *p = Place::Gone;
                n += 1;
            }
        }
        self.record(CellEvent::TrayCleared { objects: n });
        true
    }

    /// Wrenches the cell applies on the robot for a tool pose (base frame): fingertips on
    /// object tops, the held object on the table, tray and object tops, the person's pull.
    pub fn wrenches(
        &self,
        t_base_tool: &Isometry3<f64>,
        tcp_vel_mps: &Vector3<f64>,
        out: &mut dyn FnMut(AppliedWrench),
    ) {
        let k = self.params.stiffness_n_per_m;
        let c = self.params.damping_n_s_per_m;
        let t_bt = self.params.t_base_table;
        let up = t_bt.rotation * Vector3::z();
        let t = t_bt.inverse() * t_base_tool;
        let v_up = tcp_vel_mps.dot(&up);
        let mut push = |pen: f64, p_table: Point3<f64>| {
            if pen > 0.0 {
                let f = (k * pen - c * v_up).max(0.0);
                out(AppliedWrench::force_at(up * f, (t_bt * p_table).coords));
            }
        };
        let tip_z = t.translation.z;
        // The fingertips (TCP) on the tray floor (the table plane of the KRC model ends at the
        // table's extent).
        let tray_z = self.tray_frame().translation.z;
        if self.in_tray([t.translation.x, t.translation.y]) && tip_z < tray_z {
            push(
                tray_z - tip_z,
                Point3::new(t.translation.x, t.translation.y, tip_z),
            );
        }
        if (t.rotation * Vector3::z()).z < -0.9 && self.held.is_none() {
            let hw = 0.5 * self.params.judge.pad_width_m;
            let half = 0.5 * self.gripper.opening_m;
            let tf = self.params.judge.finger_thickness_m;
            let g = [t.translation.x, t.translation.y];
            let y = t.rotation * Vector3::y();
            let yaw = y.y.atan2(y.x);
            for sgn in [1.0, -1.0] {
                let (s0, s1) = (sgn * half, sgn * (half + tf));
                let rect: Vec<[f64; 2]> = [[s0, -hw], [s1, -hw], [s1, hw], [s0, hw]]
                    .iter()
                    .map(|&q| geom::to_world(q, g, yaw))
                    .collect();
                let mut pen: f64 = 0.0;
                for i in 0..self.scene.objects.len() {
                    if !matches!(self.places[i], Place::Table | Place::Tray) {
                        continue;
                    }
                    let top = self.base_z(self.places[i]) + self.scene.objects[i].height_m;
                    let d = top - tip_z;
                    // A top contact: the finger came down on it (tracked per cycle in
                    // `on_top`; before that, the first millimetres below a top it was above
                    // at the last step: the contacts of a cycle come before its step); deeper
                    // is a side push.
                    if d > 0.0
                        && !self.beside[i]
                        && (self.on_top[i] || (d < 0.005 && self.prev_tip_z >= top))
                        && overlap(&rect, &self.footprint(i))
                    {
                        pen = pen.max(d);
                    }
                }
                let cpt = geom::to_world([0.5 * (s0 + s1), 0.0], g, yaw);
                push(pen, Point3::new(cpt[0], cpt[1], tip_z));
            }
        }
        if let Some(h) = self.held {
            let o = &self.scene.objects[h.index];
            let tt = t * h.t_tool_object;
            let mut low = Point3::new(0.0, 0.0, f64::INFINITY);
            for q in &o.outer_obj_m {
                let p = tt * Point3::new(q[0], q[1], 0.0);
                if p.z < low.z {
                    low = p;
                }
            }
            let mut surface = if self.in_tray([low.x, low.y]) {
                self.tray_frame().translation.z
            } else {
                0.0
            };
            let fp: Vec<[f64; 2]> = o
                .outer_obj_m
                .iter()
                .map(|q| {
                    let p = tt * Point3::new(q[0], q[1], 0.0);
                    [p.x, p.y]
                })
                .collect();
            for j in 0..self.scene.objects.len() {
                if j == h.index || !matches!(self.places[j], Place::Table | Place::Tray) {
                    continue;
                }
                let top = self.base_z(self.places[j]) + self.scene.objects[j].height_m;
                if top - low.z < 0.005 && overlap(&fp, &self.footprint(j)) {
                    surface = surface.max(top);
                }
            }
            push(surface - low.z, low);
        }
        if self.pull_n.norm() > 0.0 {
            out(AppliedWrench::force_at(
                self.pull_n,
                t_base_tool.translation.vector,
            ));
        }
        // The held object's weight hangs on the tool (the KRC compensates the tool, not the
        // payload).
        if let Some(h) = self.held {
            let o = &self.scene.objects[h.index];
            let c = o.com_obj();
            let com_table = t * h.t_tool_object * Point3::new(c[0], c[1], c[2]);
            let g = self.params.judge.gravity_mps2;
            out(AppliedWrench::force_at(
                -up * (o.mass_kg * g),
                (t_bt * com_table).coords,
            ));
        }
    }

    /// The scene as the camera would see it now (pending and gone objects removed).
    pub fn visible_scene(&self) -> Scene {
        let mut s = self.scene.clone();
        s.objects = self
            .scene
            .objects
            .iter()
            .zip(&self.places)
            .filter(|(_, p)| !matches!(p, Place::Pending | Place::Gone))
            .map(|(o, _)| o.clone())
            .collect();
        s
    }
}

fn centroid(r: &[[f64; 2]]) -> [f64; 2] {
    let n = r.len().max(1) as f64;
    [
        r.iter().map(|p| p[0]).sum::<f64>() / n,
        r.iter().map(|p| p[1]).sum::<f64>() / n,
    ]
}

/// Whether two simple polygons overlap (share interior or touch).
pub fn overlap(a: &[[f64; 2]], b: &[[f64; 2]]) -> bool {
    if a.len() < 3 || b.len() < 3 {
        return false;
    }
    for i in 0..a.len() {
        for j in 0..b.len() {
            if geom::segments_intersect(a[i], a[(i + 1) % a.len()], b[j], b[(j + 1) % b.len()]) {
                return true;
            }
        }
    }
    geom::point_in_ring(a[0], b) || geom::point_in_ring(b[0], a)
}

static LIVE: OnceLock<Arc<Mutex<Cell>>> = OnceLock::new();

/// The live scene of the running cell (for the `sim/frame` renderer): `None` when no cell runs.
pub fn live_scene() -> Option<Scene> {
    LIVE.get()
        .map(|c| c.lock().unwrap_or_else(|e| e.into_inner()).visible_scene())
}

/// The running cell, if any (tests, tools).
pub fn live_cell() -> Option<Arc<Mutex<Cell>>> {
    LIVE.get().cloned()
}

struct CellHook {
    cell: Arc<Mutex<Cell>>,
    last_ns: Option<u64>,
}

impl crate::krc::world::CycleHook for CellHook {
    fn name(&self) -> &str {
        "cell"
    }
    fn on_cycle(&mut self, s: &crate::krc::world::WorldSnapshot) {
        let dt = self
            .last_ns
            .map_or(0.0, |l| s.robot_time_ns.saturating_sub(l) as f64 * 1e-9);
        self.last_ns = Some(s.robot_time_ns);
        let mut c = self.cell.lock().unwrap_or_else(|e| e.into_inner());
        c.step(s.robot_time_ns as f64 * 1e-9, &s.t_base_tool, dt);
    }
}

struct CellContacts {
    cell: Arc<Mutex<Cell>>,
    last: Vec<AppliedWrench>,
}

impl ExternalForces for CellContacts {
    fn name(&self) -> &str {
        "cell"
    }
    fn wrenches(&mut self, s: &ContactState<'_>, out: &mut dyn FnMut(AppliedWrench)) {
        // Never wait for the PTY worker: reuse the last wrenches when the cell is busy.
        if let Ok(c) = self.cell.try_lock() {
            self.last.clear();
            let last = &mut self.last;
            c.wrenches(s.t_base_tool, &s.tcp_vel_mps, &mut |w| last.push(w));
        }
        for w in &self.last {
            out(*w);
        }
    }
}

/// Adds the cell to `robot-sim run`: world + gripper stepping per cycle, contacts, PG70 PTY.
/// Prints `{"gripper_pty": PATH}` on stdout.
pub fn install(
    ctx: &crate::krc::plugins::PluginContext<'_>,
    hooks: &mut crate::krc::world::Hooks,
) -> anyhow::Result<()> {
    let cfg = ctx.config;
    let scene = match ctx.scenario {
        Some(p) => crate::render::load_scene_with_layout(cfg, p, ctx.layout_seed)?,
        None => Scene::from_toml_str(
            "[scene]\nseed = 0\n",
            std::path::Path::new("<empty>"),
            &Default::default(),
        )?,
    };
    let cell = Cell::new(
        CellParams::from_config(cfg),
        scene,
        Pg70Params::from_config(cfg),
        PersonParams::from_config(cfg),
    );
    let cell = Arc::new(Mutex::new(cell));
    let _ = LIVE.set(cell.clone());
    let pty = crate::gripper::pty::Pty::open()?;
    if !cfg.gripper.sim_pty_link.is_empty() {
        let link = std::path::Path::new(&cfg.gripper.sim_pty_link);
        let _ = std::fs::remove_file(link);
        std::os::unix::fs::symlink(&pty.path, link)?;
    }
    {
        // A second stdout JSON line; a reader that stopped after the first one is fine.
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "{}", serde_json::json!({"gripper_pty": pty.path}));
        let _ = out.flush();
    }
    hooks.add_cycle_hook(CellHook {
        cell: cell.clone(),
        last_ns: None,
    });
    hooks.add_contact(CellContacts {
        cell: cell.clone(),
        last: Vec::new(),
    });
    hooks.add_worker("pg70-pty", move |w| {
        crate::gripper::pty::serve(&pty, &cell, |c| &mut c.gripper, || w.world.stopping())?;
        Ok(())
    });
    Ok(())
}

#[cfg(test)]
mod tests;
