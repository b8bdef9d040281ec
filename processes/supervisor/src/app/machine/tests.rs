//! The state machine against a fake cell: an arm that follows the planned knots one cycle at a
//! time and stops on contact with the table, the tray floor or a scripted obstacle; jaws that
//! close on whatever lies between them; a planner that models the table's objects; a camera; a
//! person at the handover. Each test scripts one deviation and checks the machine's way out.

use super::*;
use crate::app::ports::{
    CameraPort, EventSink, GripperPort, JawsReading, MotionPort, PlannerPort, PortError,
};
use nalgebra::{Isometry3, Point3, Vector3};
use rt_config::Config;
use shared_types::grasp::{GraspCandidate, GraspObject};
use shared_types::kinematics::Lbr4;
use shared_types::motion::{Knot, MotionCommand};
use shared_types::state::{fault, motion_result};
use shared_types::supervisor::OperatorCommandKind as K;
use std::cell::RefCell;
use std::rc::Rc;

const PERIOD_NS: u64 = 2_000_000;
const JAW_TICKS: u64 = 50;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Where {
    /// On the table (table frame x, y).
    Table([f64; 2]),
    /// On the tray (base x, y).
    Tray([f64; 2]),
    Held,
    Gone,
}

#[derive(Debug, Clone, Copy)]
struct Obj {
    at: Where,
    length_m: f64,
    width_m: f64,
    height_m: f64,
}

/// A scripted deviation of the planner.
#[derive(Debug, Clone, Copy, PartialEq)]
enum PlannerScript {
    Normal,
    Silent,
    FrameGone,
    NoGrasp,
    /// The placement answer for the next requests: fits nowhere.
    TrayFull,
}

struct Traj {
    knots: Vec<Knot>,
    t: f64,
    guard: bool,
    pending: u32,
    hint: usize,
}

struct World {
    now_ns: u64,
    arm: Lbr4,
    table: Isometry3<f64>,
    tray: Isometry3<f64>,
    tray_size: [f64; 2],
    handover: Isometry3<f64>,
    state: RobotState,
    progress: MotionProgress,
    traj: Option<Traj>,
    stopping: Option<(u32, u32)>,
    stop_latched: bool,
    begins: usize,
    /// Each begun motion: (the payload it declared, kg; whether the jaws held an object).
    payloads: Vec<(f64, bool)>,
    holds: usize,
    stops: usize,
    acks: usize,
    reject_next: bool,
    abort_at_s: Option<f64>,
    /// The servo aborts the motion once the TCP is below this height (base z).
    abort_below_z: Option<f64>,
    expire_at_s: Option<f64>,
    /// Extra contact: base xy, radius, top z.
    obstacle: Option<([f64; 2], f64, f64)>,
    /// Surfaces are this much lower than the cell model says (a descent finds nothing).
    surface_drop_m: f64,
    /// A lift below this height meets resistance (the object pivots and presses on the table).
    snag_below_m: Option<f64>,
    // jaws
    opening: f64,
    referenced: bool,
    jaw_target: Option<(f64, u64, bool)>,
    jaw_end: Option<JawsEnd>,
    jaws_silent: bool,
    jaw_stops: usize,
    held: Option<usize>,
    reading_requested: bool,
    drop_after_s: Option<f64>,
    held_since_ns: u64,
    // scene
    objects: Vec<Obj>,
    // planner
    script: PlannerScript,
    grasp_pending: Option<u64>,
    second_pending: bool,
    place_pending: Option<u64>,
    /// Each placement request: (kind, objects in its set).
    place_requests: Vec<(u32, u32)>,
    next_slot: usize,
    plans: usize,
    camera_silent: bool,
    /// Answer the next this many placement requests with "fits nowhere".
    tray_full_next: usize,
    place_silent: bool,
    /// Answer the second frame of a look with "no grasp".
    second_frame_fails: bool,
    /// The arm stops following its trajectory (a servo that hangs mid-motion).
    stall: bool,
    /// The next guarded cycle meets a contact (a hand in the way).
    contact_now: bool,
    // person
    pull_after_s: Option<f64>,
    at_handover_since: Option<u64>,
    events: Vec<(u32, serde_json::Value)>,
}

impl World {
    fn new(cfg: &Config, objects: Vec<Obj>) -> Self {
        let arm = cfg.arm();
        let mut state = RobotState {
            period_s: 0.002,
            result: motion_result::IDLE,
            ..RobotState::default()
        };
        state.q_cmd_rad = cfg.cell.start_q_rad;
        state.q_msr_rad = cfg.cell.start_q_rad;
        Self {
            now_ns: 1_000_000_000,
            arm,
            table: cfg.cell.table.t_base_table.isometry(),
            tray: cfg.cell.tray.t_base_tray.isometry(),
            tray_size: cfg.cell.tray.size_m,
            handover: cfg.cell.t_base_handover.isometry(),
            state,
            progress: MotionProgress::Finished,
            traj: None,
            stopping: None,
            stop_latched: false,
            begins: 0,
            payloads: Vec::new(),
            holds: 0,
            stops: 0,
            acks: 0,
            reject_next: false,
            abort_at_s: None,
            abort_below_z: None,
            expire_at_s: None,
            obstacle: None,
            surface_drop_m: 0.0,
            snag_below_m: None,
            opening: 0.0,
            referenced: true,
            jaw_target: None,
            jaw_end: None,
            jaws_silent: false,
            jaw_stops: 0,
            held: None,
            reading_requested: false,
            drop_after_s: None,
            held_since_ns: 0,
            objects,
            script: PlannerScript::Normal,
            grasp_pending: None,
            second_pending: false,
            place_pending: None,
            place_requests: Vec::new(),
            next_slot: 0,
            plans: 0,
            camera_silent: false,
            tray_full_next: 0,
            place_silent: false,
            second_frame_fails: false,
            stall: false,
            contact_now: false,
            pull_after_s: Some(1.0),
            at_handover_since: None,
            events: Vec::new(),
        }
    }

    fn tcp(&self) -> Isometry3<f64> {
        self.arm.fk_tool(&self.state.q_msr_rad)
    }

    fn base_xy(&self, o: &Obj) -> Option<[f64; 2]> {
        match o.at {
            Where::Table(p) => {
                let b = self.table * Point3::new(p[0], p[1], 0.0);
                Some([b.x, b.y])
            }
            Where::Tray(p) => Some(p),
            _ => None,
        }
    }

    fn on_tray(&self, x: f64, y: f64) -> bool {
        let p = self.tray.inverse() * Point3::new(x, y, self.tray.translation.z);
        (0.0..=self.tray_size[0]).contains(&p.x) && (0.0..=self.tray_size[1]).contains(&p.y)
    }

    fn surface_z(&self, x: f64, y: f64) -> f64 {
        let mut z = if self.on_tray(x, y) {
            self.tray.translation.z
        } else {
            self.table.translation.z
        } - self.surface_drop_m;
        if let Some((c, r, top)) = self.obstacle
            && (c[0] - x).hypot(c[1] - y) < r
        {
            z = z.max(top);
        }
        z
    }

    fn object_between_jaws(&self) -> Option<usize> {
        let tcp = self.tcp().translation.vector;
        self.objects.iter().position(|o| {
            o.height_m > 0.0
                && self.base_xy(o).is_some_and(|p| {
                    (p[0] - tcp.x).hypot(p[1] - tcp.y) < 0.015
                        && tcp.z < self.surface_z(p[0], p[1]) + o.height_m
                })
        })
    }

    fn advance(&mut self) {
        self.now_ns += PERIOD_NS;
        self.state.robot_time_ns = self.now_ns;
        self.state.cycle += 1;
        self.advance_arm();
        self.advance_jaws();
        self.advance_person();
    }

    fn advance_arm(&mut self) {
        if let Some((ticks, cause)) = self.stopping.as_mut() {
            *ticks -= 1;
            if *ticks == 0 {
                let cause = *cause;
                self.stopping = None;
                self.traj = None;
                self.state.result = motion_result::STOPPED;
                self.state.qd_cmd_radps = [0.0; 7];
                self.progress = MotionProgress::Stopped { cause };
            }
            return;
        }
        let Some(tr) = self.traj.as_mut() else {
            return;
        };
        if tr.pending > 0 {
            tr.pending -= 1;
            if tr.pending == 0 {
                self.state.result = motion_result::RUNNING;
                self.progress = MotionProgress::Running { t_s: 0.0 };
            }
            return;
        }
        if self.stall {
            return;
        }
        tr.t += PERIOD_NS as f64 * 1e-9;
        let dur = tr.knots.last().map_or(0.0, |k| k.t_s);
        let s = shared_types::trajectory::sample(&tr.knots, true, tr.t.min(dur), &mut tr.hint);
        let (t, guard) = (tr.t, tr.guard);
        let z_before = self.tcp().translation.z;
        self.state.q_cmd_rad = s.q_rad;
        self.state.q_msr_rad = s.q_rad;
        self.state.qd_cmd_radps = s.qd_radps;
        self.progress = MotionProgress::Running { t_s: t };
        let tcp = self.tcp().translation.vector;
        // The guard sees force only when the jaws press into a surface (moving down onto it).
        let snagged = self.held.is_some()
            && tcp.z > z_before
            && self
                .snag_below_m
                .is_some_and(|h| tcp.z < self.surface_z(tcp.x, tcp.y) + h);
        let pressed = tcp.z < z_before && tcp.z <= self.surface_z(tcp.x, tcp.y);
        if guard && (snagged || pressed || std::mem::take(&mut self.contact_now)) {
            self.traj = None;
            self.state.result = motion_result::GUARD_TRIGGERED;
            self.state.qd_cmd_radps = [0.0; 7];
            self.state.guard_tcp_pos_m = [tcp.x, tcp.y, tcp.z];
            self.progress = MotionProgress::Guard {
                tcp_pos_m: [tcp.x, tcp.y, tcp.z],
                force_n: 15.0,
            };
        } else if self.abort_at_s.is_some_and(|a| t >= a)
            || self.abort_below_z.is_some_and(|z| tcp.z < z)
        {
            self.abort_at_s = None;
            self.abort_below_z = None;
            self.traj = None;
            self.state.result = motion_result::ABORTED;
            self.state.qd_cmd_radps = [0.0; 7];
            self.progress = MotionProgress::Aborted {
                cause: stop_cause::DRIVES_OFF,
            };
        } else if self.expire_at_s.is_some_and(|a| t >= a) {
            self.expire_at_s = None;
            self.state.result = motion_result::STOPPING;
            self.progress = MotionProgress::Stopping;
            self.stopping = Some((5, stop_cause::EXPIRED));
        } else if t >= dur {
            self.traj = None;
            self.state.result = motion_result::FINISHED;
            self.state.qd_cmd_radps = [0.0; 7];
            self.progress = MotionProgress::Finished;
        }
    }

    fn advance_jaws(&mut self) {
        if let Some(i) = self.held {
            let tcp = self.tcp().translation.vector;
            let _ = tcp;
            if self
                .drop_after_s
                .is_some_and(|d| self.now_ns >= self.held_since_ns + (d * 1e9) as u64)
            {
                self.drop_after_s = None;
                self.objects[i].at = Where::Gone;
                self.held = None;
                self.opening = 0.0;
            }
        }
        let Some((target, end, grip)) = self.jaw_target else {
            return;
        };
        if self.now_ns < end {
            return;
        }
        self.jaw_target = None;
        if grip {
            match self.object_between_jaws() {
                Some(i) => {
                    self.opening = self.objects[i].width_m;
                    self.objects[i].at = Where::Held;
                    self.held = Some(i);
                    self.held_since_ns = self.now_ns;
                    self.jaw_end = Some(JawsEnd::Blocked(self.opening));
                }
                None => {
                    self.opening = 0.0;
                    self.jaw_end = Some(JawsEnd::Reached(0.0));
                }
            }
        } else {
            if let Some(i) = self.held
                && target > self.objects[i].width_m
            {
                // Let go: onto whatever is below, or into the person's hand.
                let tcp = self.tcp().translation.vector;
                let at_handover = (tcp - self.handover.translation.vector).norm() < 0.01;
                self.objects[i].at = if at_handover {
                    Where::Gone
                } else if self.on_tray(tcp.x, tcp.y) {
                    Where::Tray([tcp.x, tcp.y])
                } else {
                    let p = self.table.inverse() * Point3::new(tcp.x, tcp.y, 0.0);
                    Where::Table([p.x, p.y])
                };
                self.held = None;
            }
            self.opening = target;
            self.jaw_end = Some(JawsEnd::Reached(target));
        }
    }

    fn advance_person(&mut self) {
        self.state.ext_force_base_n = [0.0; 3];
        let tcp = self.tcp();
        let there = (tcp.translation.vector - self.handover.translation.vector).norm() < 0.01;
        if !(there && self.held.is_some() && self.traj.is_none()) {
            self.at_handover_since = None;
            return;
        }
        let since = *self.at_handover_since.get_or_insert(self.now_ns);
        if let Some(after) = self.pull_after_s
            && self.now_ns >= since + (after * 1e9) as u64
        {
            let z = tcp.rotation * Vector3::z();
            self.state.ext_force_base_n = (z * 20.0).into();
        }
    }

    fn plan(&mut self, id: u64) -> GraspResponse {
        self.plans += 1;
        let mut r = GraspResponse {
            request_id: id,
            status: GraspStatus::Planned as u32,
            ..GraspResponse::default()
        };
        let on_table: Vec<(usize, [f64; 2])> = self
            .objects
            .iter()
            .enumerate()
            .filter_map(|(i, o)| match o.at {
                Where::Table(p) => Some((i, p)),
                _ => None,
            })
            .collect();
        r.n_objects = on_table.len() as u32;
        for (k, (i, p)) in on_table.iter().enumerate() {
            let o = self.objects[*i];
            let g = &mut r.objects[k];
            let (hl, hw) = (0.5 * o.length_m, 0.5 * o.width_m);
            let corners = [(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)];
            for (c, (dx, dy)) in corners.iter().enumerate() {
                g.box_table_m[2 * c] = p[0] + dx;
                g.box_table_m[2 * c + 1] = p[1] + dy;
            }
            g.height_m = o.height_m;
            g.n_candidates = 1;
            g.planned = 1;
            g.candidates[0] = GraspCandidate {
                x_m: p[0],
                y_m: p[1],
                yaw_rad: std::f64::consts::FRAC_PI_2,
                opening_m: o.width_m,
                score: 1.0 - 0.1 * k as f64,
                ..GraspCandidate::default()
            };
        }
        if on_table.is_empty() || self.script == PlannerScript::NoGrasp {
            r.status = GraspStatus::NoGrasp as u32;
            r.set_reason(if on_table.is_empty() {
                "no objects"
            } else {
                "no feasible grasp"
            });
        } else {
            r.selected_object = 0;
            r.selected = r.objects[0].candidates[0];
        }
        let _ = GraspObject::default();
        r
    }

    fn place(&mut self, id: u64) -> PlaceResponse {
        let mut p = PlaceResponse {
            request_id: id,
            ..PlaceResponse::default()
        };
        if self.tray_full_next > 0 {
            self.tray_full_next -= 1;
            p.status = PlaceStatus::TrayFull as u32;
            p.set_reason("fits nowhere");
            return p;
        }
        if self.script == PlannerScript::TrayFull {
            p.status = PlaceStatus::TrayFull as u32;
            p.set_reason("fits nowhere");
            return p;
        }
        p.status = PlaceStatus::Placed as u32;
        let i = self.next_slot;
        self.next_slot += 1;
        p.x_m = 0.02 + 0.06 * i as f64;
        p.y_m = 0.02;
        p.w_m = 0.04;
        p.h_m = 0.12;
        p.grip_axis = 0;
        let c = self.tray * Point3::new(p.x_m + 0.5 * p.w_m, p.y_m + 0.5 * p.h_m, 0.0);
        let pose = crate::motion::sequence::down_pose(&Isometry3::identity(), c.coords, 0.0);
        p.place_pose = pose_to7(&pose);
        // A set request: the others get the next slots in the row, in pick order after it.
        let n_set = self.place_requests.last().map_or(0, |r| r.1);
        p.n_set = n_set;
        p.n_set_placed = n_set;
        p.set_proved = 1;
        for k in 0..n_set as usize {
            p.set[k] = shared_types::place::SetSlot {
                x_m: 0.02 + 0.06 * (i + 1 + k) as f64,
                y_m: 0.02,
                w_m: 0.04,
                h_m: 0.12,
                placed: 1,
                rotated: 0,
                grip_axis: 0,
                pick: k as u32 + 1,
            };
        }
        p
    }
}

struct FakeMotion(Rc<RefCell<World>>);
struct FakeJaws(Rc<RefCell<World>>);
struct FakePlanner(Rc<RefCell<World>>);
struct FakeCamera(Rc<RefCell<World>>);
struct FakeEvents(Rc<RefCell<World>>);

impl MotionPort for FakeMotion {
    fn state(&self) -> Option<RobotState> {
        let mut s = self.0.borrow().state;
        if self.0.borrow().stop_latched {
            s.faults |= fault::STOP_REQUESTED;
        }
        Some(s)
    }
    fn begin(&mut self, cmds: &[MotionCommand]) -> Result<(), PortError> {
        let mut w = self.0.borrow_mut();
        w.begins += 1;
        if w.stop_latched {
            w.progress = MotionProgress::Rejected {
                reason: "stop_latched",
            };
            return Ok(());
        }
        if std::mem::take(&mut w.reject_next) {
            w.progress = MotionProgress::Rejected {
                reason: "tcp_speed",
            };
            return Ok(());
        }
        assert!(!w.state.is_moving(), "a motion began while the arm moved");
        let held = w.objects.iter().any(|o| o.at == Where::Held);
        assert!(
            cmds.iter().all(|c| c.payload_kg == cmds[0].payload_kg),
            "every command of a motion declares the same payload"
        );
        w.payloads.push((cmds[0].payload_kg, held));
        let mut knots: Vec<Knot> = Vec::new();
        for c in cmds {
            let off = knots.last().map_or(0.0, |k| k.t_s);
            for (i, k) in c.knots().iter().enumerate() {
                if i == 0 && !knots.is_empty() {
                    continue;
                }
                let mut k = *k;
                k.t_s += off;
                knots.push(k);
            }
        }
        let start = knots[0].q_rad;
        for j in 0..7 {
            assert!(
                (start[j] - w.state.q_cmd_rad[j]).abs() < 1e-3,
                "the motion does not start at the commanded joints (joint {j})"
            );
        }
        w.traj = Some(Traj {
            knots,
            t: 0.0,
            guard: cmds[0].guard.enabled != 0,
            pending: 2,
            hint: 0,
        });
        w.progress = MotionProgress::Pending;
        Ok(())
    }
    fn progress(&self) -> MotionProgress {
        self.0.borrow().progress
    }
    fn forget(&mut self) {}
    fn hold(&mut self) -> Result<(), PortError> {
        let mut w = self.0.borrow_mut();
        w.holds += 1;
        if w.traj.is_some() && w.stopping.is_none() {
            w.stopping = Some((5, stop_cause::HOLD_COMMAND));
            w.state.result = motion_result::STOPPING;
            w.progress = MotionProgress::Stopping;
        }
        Ok(())
    }
    fn stop(&mut self) -> Result<(), PortError> {
        let mut w = self.0.borrow_mut();
        w.stops += 1;
        w.stop_latched = true;
        if w.traj.is_some() && w.stopping.is_none() {
            w.stopping = Some((5, stop_cause::STOP_COMMAND));
            w.state.result = motion_result::STOPPING;
            w.progress = MotionProgress::Stopping;
        }
        Ok(())
    }
    fn ack_faults(&mut self) -> Result<(), PortError> {
        let mut w = self.0.borrow_mut();
        w.acks += 1;
        w.stop_latched = false;
        Ok(())
    }
}

impl GripperPort for FakeJaws {
    fn reference(&mut self) -> Result<(), PortError> {
        let mut w = self.0.borrow_mut();
        if w.jaws_silent {
            return Ok(());
        }
        w.referenced = true;
        let end = w.now_ns + 250 * PERIOD_NS;
        w.jaw_target = Some((0.0, end, false));
        Ok(())
    }
    fn move_to(&mut self, opening_m: f64) -> Result<(), PortError> {
        let mut w = self.0.borrow_mut();
        if w.jaws_silent {
            return Ok(());
        }
        let end = w.now_ns + JAW_TICKS * PERIOD_NS;
        w.jaw_target = Some((opening_m, end, false));
        Ok(())
    }
    fn grip(&mut self, _force_n: f64) -> Result<(), PortError> {
        let mut w = self.0.borrow_mut();
        if w.jaws_silent {
            return Ok(());
        }
        let end = w.now_ns + JAW_TICKS * PERIOD_NS;
        w.jaw_target = Some((0.0, end, true));
        Ok(())
    }
    fn stop(&mut self) -> Result<(), PortError> {
        let mut w = self.0.borrow_mut();
        w.jaw_stops += 1;
        w.jaw_target = None;
        Ok(())
    }
    fn read(&mut self) -> Result<JawsReading, PortError> {
        let w = self.0.borrow();
        Ok(JawsReading {
            opening_m: w.opening,
            referenced: w.referenced,
            error: 0,
        })
    }
    fn request_reading(&mut self) -> Result<(), PortError> {
        self.0.borrow_mut().reading_requested = true;
        Ok(())
    }
    fn reading(&mut self) -> Result<Option<JawsReading>, PortError> {
        let mut w = self.0.borrow_mut();
        if !std::mem::take(&mut w.reading_requested) {
            return Ok(None);
        }
        Ok(Some(JawsReading {
            opening_m: w.opening,
            referenced: w.referenced,
            error: 0,
        }))
    }
    fn poll_end(&mut self) -> Result<Option<JawsEnd>, PortError> {
        Ok(self.0.borrow_mut().jaw_end.take())
    }
    fn discard_ends(&mut self) -> Result<(), PortError> {
        self.0.borrow_mut().jaw_end = None;
        Ok(())
    }
}

impl PlannerPort for FakePlanner {
    fn request_grasp(
        &mut self,
        frame: u64,
        _f2: Option<u64>,
        _m: u32,
        _now: u64,
    ) -> Result<(), PortError> {
        self.0.borrow_mut().grasp_pending = Some(frame);
        Ok(())
    }
    fn poll_grasp(&mut self, _now: u64) -> Option<Result<GraspResponse, PlannerFailure>> {
        let mut w = self.0.borrow_mut();
        let id = w.grasp_pending?;
        match w.script {
            PlannerScript::Silent => None,
            PlannerScript::FrameGone => {
                w.grasp_pending = None;
                Some(Err(PlannerFailure::FrameGone))
            }
            _ => {
                w.grasp_pending = None;
                let mut r = w.plan(id);
                if w.second_pending && w.second_frame_fails {
                    r.status = GraspStatus::NoGrasp as u32;
                    r.set_reason("the two frames disagree");
                }
                Some(Ok(r))
            }
        }
    }
    fn request_place(&mut self, req: PlaceRequest, _now: u64) -> Result<(), PortError> {
        let mut w = self.0.borrow_mut();
        w.place_requests.push((req.kind, req.n_set));
        w.place_pending = Some(1);
        Ok(())
    }
    fn poll_place(&mut self, _now: u64) -> Option<Result<PlaceResponse, PlannerFailure>> {
        let mut w = self.0.borrow_mut();
        let id = w.place_pending.take()?;
        if w.script == PlannerScript::Silent || w.place_silent {
            w.place_pending = Some(id);
            return None;
        }
        Some(Ok(w.place(id)))
    }
}

impl CameraPort for FakeCamera {
    fn frame_since(&mut self, t: u64) -> Result<Option<u64>, PortError> {
        let w = self.0.borrow();
        Ok((w.now_ns >= t && !w.camera_silent).then_some(w.now_ns / PERIOD_NS))
    }

    fn thumbnail_png(&mut self, seq: u64, _box_px: [f64; 5]) -> Option<Vec<u8>> {
        Some(format!("thumbnail of frame {seq}").into_bytes())
    }
}

impl EventSink for FakeEvents {
    fn emit(&mut self, kind: u32, _object: Option<usize>, _t: u64, body: serde_json::Value) {
        self.0.borrow_mut().events.push((kind, body));
    }
}

fn repo_config() -> Config {
    Config::load(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/tidyarm.toml"))
        .unwrap()
}

fn block(x: f64, y: f64) -> Obj {
    Obj {
        at: Where::Table([x, y]),
        length_m: 0.10,
        width_m: 0.02,
        height_m: 0.02,
    }
}

struct Rig {
    w: Rc<RefCell<World>>,
    motion: FakeMotion,
    jaws: FakeJaws,
    planner: FakePlanner,
    camera: FakeCamera,
    events: FakeEvents,
    m: Machine,
    dir: std::path::PathBuf,
    visited: Vec<StateKind>,
}

fn settings(stereo: bool) -> Settings {
    Settings {
        method: shared_types::grasp::GRASP_METHOD_IMPROVED,
        stereo,
        max_objects: 16,
        skip_unfit: true,
        grip_force_n: 14.0,
        wait_for_clearing: true,
        timeouts: Timeouts {
            handover_s: 3.0,
            ..Timeouts::default()
        },
    }
}

impl Rig {
    fn new(tag: &str, objects: Vec<Obj>) -> Rig {
        Self::with(tag, objects, settings(false))
    }

    fn with(tag: &str, objects: Vec<Obj>, s: Settings) -> Rig {
        let cfg = repo_config();
        use std::sync::atomic::{AtomicU32, Ordering};
        static N: AtomicU32 = AtomicU32::new(0);
        let dir = std::env::temp_dir().join(format!(
            "tidyarm-machine-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        let ledger = Ledger::open(&dir.join("ledger.jsonl")).unwrap();
        let w = Rc::new(RefCell::new(World::new(&cfg, objects)));
        let m = Machine::new(Task::from_config(&cfg).unwrap(), s, ledger);
        Rig {
            motion: FakeMotion(w.clone()),
            jaws: FakeJaws(w.clone()),
            planner: FakePlanner(w.clone()),
            camera: FakeCamera(w.clone()),
            events: FakeEvents(w.clone()),
            w,
            m,
            dir,
            visited: Vec::new(),
        }
    }

    fn tick(&mut self) {
        self.w.borrow_mut().advance();
        let mut io = Io {
            motion: &mut self.motion,
            gripper: &mut self.jaws,
            planner: &mut self.planner,
            camera: &mut self.camera,
            events: &mut self.events,
        };
        self.m.step(&mut io);
        if self.visited.last() != Some(&self.m.state()) {
            self.visited.push(self.m.state());
        }
    }

    fn cmd(&mut self, k: K) -> Result<String, String> {
        self.cmd_with(k, 0)
    }

    fn cmd_with(&mut self, k: K, arg: u64) -> Result<String, String> {
        self.w.borrow_mut().advance();
        let mut io = Io {
            motion: &mut self.motion,
            gripper: &mut self.jaws,
            planner: &mut self.planner,
            camera: &mut self.camera,
            events: &mut self.events,
        };
        self.m.step(&mut io);
        let r = self.m.command(k, arg, &mut io);
        if self.visited.last() != Some(&self.m.state()) {
            self.visited.push(self.m.state());
        }
        r
    }

    /// Ticks until `pred` (at most `seconds` of robot time); whether it came.
    fn until(&mut self, seconds: f64, pred: impl Fn(&Machine) -> bool) -> bool {
        let n = (seconds / 0.002) as usize;
        for _ in 0..n {
            if pred(&self.m) {
                return true;
            }
            self.tick();
        }
        pred(&self.m)
    }

    fn until_state(&mut self, s: StateKind, seconds: f64) -> bool {
        self.until(seconds, |m| m.state() == s)
    }

    /// Runs to a resting state (done, faulted, wait_cleared, idle).
    fn settle(&mut self, seconds: f64) -> StateKind {
        self.until(seconds, |m| {
            matches!(
                m.state(),
                StateKind::Done | StateKind::Faulted | StateKind::WaitCleared | StateKind::Idle
            )
        });
        if self.m.state() == StateKind::Faulted {
            eprintln!("faulted: {:?}\nvisited {:?}", self.m.fault(), self.visited);
        }
        self.m.state()
    }

    /// A new supervisor on the same ledger and cell (the old one is gone: its ledger lock too),
    /// attached as `supervisor serve` attaches.
    fn restart(&mut self) {
        let cfg = repo_config();
        drop(std::mem::replace(
            &mut self.m,
            Machine::new(
                Task::from_config(&cfg).unwrap(),
                settings(false),
                Ledger::open(&self.dir.join("scratch.jsonl")).unwrap(),
            ),
        ));
        self.m = Machine::new(
            Task::from_config(&cfg).unwrap(),
            settings(false),
            Ledger::open(&self.dir.join("ledger.jsonl")).unwrap(),
        );
        let mut io = Io {
            motion: &mut self.motion,
            gripper: &mut self.jaws,
            planner: &mut self.planner,
            camera: &mut self.camera,
            events: &mut self.events,
        };
        self.m.attach(&mut io);
    }

    fn failed(&self, f: Failure) -> u32 {
        self.m.counts().failed[f.code() as usize]
    }

    fn ledger_ops(&self) -> Vec<String> {
        std::fs::read_to_string(self.dir.join("ledger.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                serde_json::from_str::<serde_json::Value>(l).unwrap()["op"]
                    .as_str()
                    .unwrap()
                    .to_string()
            })
            .collect()
    }

    fn assert_visited_in_order(&self, seq: &[StateKind]) {
        let mut it = self.visited.iter();
        for s in seq {
            assert!(
                it.any(|v| v == s),
                "{} not visited in order; visited {:?}",
                s.name(),
                self.visited
            );
        }
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[test]
fn one_object_is_picked_placed_unpacked_and_handed_over() {
    let mut r = Rig::with("happy", vec![block(0.0, 0.0)], settings(true));
    assert_eq!(r.m.state(), StateKind::Idle);
    // Attached: nothing moves before start.
    for _ in 0..100 {
        r.tick();
    }
    assert_eq!(r.w.borrow().begins, 0);
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(200.0), StateKind::Done);
    use StateKind as S;
    r.assert_visited_in_order(&[
        S::Look,
        S::PlanGrasp,
        S::StereoShift,
        S::Look,
        S::PlanGrasp,
        S::PlanPlace,
        S::Approach,
        S::GuardedDescent,
        S::Grip,
        S::Verify,
        S::Transfer,
        S::PlaceDescent,
        S::Release,
        S::Retreat,
        S::Look,
        S::PlanGrasp,
        S::UnpackApproach,
        S::UnpackDescent,
        S::UnpackGrip,
        S::ToHandover,
        S::HandoverWait,
        S::LetGo,
        S::ToStart,
        S::Done,
    ]);
    assert_eq!(
        r.ledger_ops(),
        ["picking", "in_hand", "placed", "in_hand", "removed"]
    );
    let c = *r.m.counts();
    assert_eq!((c.placed, c.handed_over, c.grasped), (1, 1, 2));
    assert_eq!(r.m.picking_end(), Some(&PickingEnd::TableClear));
    assert!(r.w.borrow().objects.iter().all(|o| o.at == Where::Gone));
    let rec = r.m.take_report().expect("a report is due");
    assert_eq!(rec.end, RunEnd::Completed);
    assert_eq!(rec.rows.len(), 1);
    assert_eq!(rec.rows[0].outcome, AttemptOutcome::Placed);
    assert!(rec.rows[0].handed_over);
    assert!((rec.rows[0].grip_width_m - 0.02).abs() < 1e-9);
    assert!(rec.total_robot_s > 10.0);
    assert!(rec.phases.iter().any(|p| p.kind == PhaseKind::Motion));
    assert!(!rec.samples.is_empty());
    assert!(r.m.take_report().is_none(), "one report per run");
    // The events told an observer the same story.
    let w = r.w.borrow();
    assert!(w.events.iter().any(|(k, _)| *k == event_kind::GRASP_PLAN));
    // The carrying motions declared the object's weight, the others none.
    let max_held = r.m.task().max_held_mass_kg;
    assert!(w.payloads.iter().filter(|(_, held)| *held).count() >= 3);
    for (kg, held) in &w.payloads {
        if *held {
            assert!(
                *kg > 0.0 && *kg <= max_held,
                "{kg} kg declared with the object held"
            );
        } else {
            assert_eq!(*kg, 0.0, "a payload declared with empty jaws");
        }
    }
    assert!(w.events.iter().any(|(k, _)| *k == event_kind::PLACEMENT));
    assert_eq!(
        w.events
            .iter()
            .filter(|(k, _)| *k == event_kind::LEDGER)
            .count(),
        5
    );
}

#[test]
fn a_clear_table_ends_the_run_without_moving() {
    let mut r = Rig::new("clear", vec![]);
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(20.0), StateKind::Done);
    assert_eq!(r.m.picking_end(), Some(&PickingEnd::TableClear));
    assert_eq!(
        r.w.borrow().begins,
        0,
        "already at the start pose: nothing to move"
    );
    assert!(r.ledger_ops().is_empty());
}

#[test]
fn objects_without_a_feasible_grasp_end_picking() {
    let mut r = Rig::new("nograsp", vec![block(0.0, 0.0)]);
    r.w.borrow_mut().script = PlannerScript::NoGrasp;
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(20.0), StateKind::Done);
    assert_eq!(r.failed(Failure::NoGrasp), 1);
    assert!(matches!(r.m.picking_end(), Some(PickingEnd::NoGrasp(_))));
}

#[test]
fn a_grasp_that_closes_on_nothing_is_missed_and_not_tried_there_again() {
    // The planner sees a block where none lies (a print on the table): the jaws close fully.
    let mut r = Rig::new(
        "missed",
        vec![Obj {
            height_m: 0.0,
            ..block(0.0, 0.0)
        }],
    );
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(120.0), StateKind::Done);
    assert_eq!(r.failed(Failure::Missed), 1);
    assert!(r.visited.contains(&StateKind::Recover));
    // The same spot is not tried again: nothing else is reachable.
    assert_eq!(r.m.picking_end(), Some(&PickingEnd::NothingReachable(1)));
    assert_eq!(r.ledger_ops(), ["picking"]);
}

#[test]
fn an_object_lost_in_transport_stops_the_transfer_and_is_reported_dropped() {
    let mut r = Rig::new("dropped", vec![block(0.0, 0.0)]);
    r.w.borrow_mut().drop_after_s = Some(0.6);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::Transfer, 60.0));
    let holds = r.w.borrow().holds;
    assert_eq!(r.settle(120.0), StateKind::Done);
    assert_eq!(r.failed(Failure::Dropped), 1);
    assert!(r.w.borrow().holds > holds, "the transfer was stopped");
    assert_eq!(r.ledger_ops(), ["picking", "in_hand", "removed"]);
    assert_eq!(
        r.m.ledger().replay().in_hand,
        None,
        "the jaws are known to be empty"
    );
}

#[test]
fn a_lift_that_meets_resistance_lets_go_and_looks_again() {
    let mut r = Rig::new("snag", vec![block(0.0, 0.0), block(0.08, 0.06)]);
    r.w.borrow_mut().snag_below_m = Some(0.005);
    r.cmd(K::Start).unwrap();
    assert!(r.until(60.0, |m| m.counts().failed
        [Failure::LiftBlocked.code() as usize]
        == 1));
    r.w.borrow_mut().snag_below_m = None;
    assert_eq!(r.settle(300.0), StateKind::Done);
    assert!(
        r.visited
            .windows(2)
            .any(|w| w == [StateKind::Transfer, StateKind::Recover])
    );
    // Let go on the table (the jaws are known empty), then the other block; the failed grasp
    // is not tried again at the same place.
    let ops = r.ledger_ops();
    assert_eq!(&ops[..3], ["picking", "in_hand", "removed"]);
    assert_eq!(r.m.counts().placed, 1);
    assert!(matches!(r.w.borrow().objects[0].at, Where::Table(_)));
}

#[test]
fn a_camera_that_sends_nothing_times_out_in_robot_time() {
    let mut r = Rig::new("camera", vec![block(0.0, 0.0)]);
    r.w.borrow_mut().camera_silent = true;
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(60.0), StateKind::Done);
    assert_eq!(r.failed(Failure::CameraTimeout), 3);
    assert_eq!(r.m.picking_end(), Some(&PickingEnd::FailedInARow(3)));
}

#[test]
fn a_guard_stop_far_above_the_table_is_landing_high() {
    let mut r = Rig::new("high", vec![block(0.0, 0.0)]);
    {
        let mut w = r.w.borrow_mut();
        let c = w.table * Point3::new(0.0, 0.0, 0.0);
        w.obstacle = Some(([c.x, c.y], 0.03, 0.035));
    }
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(120.0), StateKind::Done);
    assert_eq!(r.failed(Failure::LandedHigh), 1);
    assert!(r.visited.contains(&StateKind::Recover));
}

#[test]
fn a_descent_that_finds_nothing_is_no_contact() {
    let mut r = Rig::new("nocontact", vec![block(0.0, 0.0)]);
    r.w.borrow_mut().surface_drop_m = 0.05;
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(120.0), StateKind::Done);
    assert_eq!(r.failed(Failure::NoContact), 1);
}

#[test]
fn a_silent_planner_times_out_in_robot_time_and_picking_ends_after_three() {
    let mut r = Rig::new("silent", vec![block(0.0, 0.0)]);
    r.w.borrow_mut().script = PlannerScript::Silent;
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(120.0), StateKind::Done);
    assert_eq!(r.failed(Failure::PlannerTimeout), 3);
    assert_eq!(r.m.picking_end(), Some(&PickingEnd::FailedInARow(3)));
}

#[test]
fn a_frame_the_planner_lost_means_looking_again() {
    let mut r = Rig::new("gone", vec![block(0.0, 0.0)]);
    r.w.borrow_mut().script = PlannerScript::FrameGone;
    r.cmd(K::Start).unwrap();
    assert!(r.until(30.0, |m| m.counts().failed
        [Failure::FrameGone.code() as usize]
        >= 1));
    r.w.borrow_mut().script = PlannerScript::Normal;
    assert_eq!(r.settle(200.0), StateKind::Done);
    assert_eq!(r.failed(Failure::FrameGone), 1);
    assert_eq!(r.m.counts().handed_over, 1);
}

#[test]
fn a_full_tray_ends_picking_and_what_is_on_it_is_unpacked() {
    let mut r = Rig::new("full", vec![block(0.0, 0.0), block(0.08, 0.06)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until(60.0, |m| m.counts().placed == 1));
    r.w.borrow_mut().script = PlannerScript::TrayFull;
    assert!(r.until_state(StateKind::UnpackApproach, 60.0));
    r.w.borrow_mut().script = PlannerScript::Normal;
    assert_eq!(r.settle(200.0), StateKind::Done);
    assert!(matches!(r.m.picking_end(), Some(PickingEnd::TrayFull(_))));
    assert_eq!(r.m.counts().handed_over, 1);
}

#[test]
fn unreachable_grasps_end_picking() {
    let mut r = Rig::new(
        "unreachable",
        vec![Obj {
            at: Where::Table([2.0, 0.0]),
            ..block(0.0, 0.0)
        }],
    );
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(30.0), StateKind::Done);
    assert_eq!(r.m.picking_end(), Some(&PickingEnd::NothingReachable(1)));
    assert_eq!(r.failed(Failure::Unreachable), 1);
    assert_eq!(r.w.borrow().begins, 0);
}

#[test]
fn a_tray_object_that_is_not_there_is_a_failed_regrasp_and_waits_for_clearing() {
    let mut r = Rig::new("regrasp", vec![block(0.0, 0.0)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until(60.0, |m| m.counts().placed == 1));
    assert!(r.until_state(StateKind::UnpackApproach, 60.0));
    // Somebody took it off the tray meanwhile.
    {
        let mut w = r.w.borrow_mut();
        for o in w.objects.iter_mut() {
            o.at = Where::Gone;
        }
    }
    assert_eq!(r.settle(120.0), StateKind::WaitCleared);
    assert_eq!(r.failed(Failure::RegraspFailed), 1);
    assert_eq!(r.m.ledger().entries().len(), 1);
    // Nothing but confirm-cleared (or stop) ends it.
    assert!(r.cmd(K::Start).is_err());
    r.cmd(K::ConfirmCleared).unwrap();
    assert_eq!(r.m.state(), StateKind::Done);
    assert!(r.m.ledger().entries().is_empty());
    assert_eq!(r.ledger_ops().last().map(String::as_str), Some("removed"));
    let rec = r.m.take_report().unwrap();
    assert_eq!(rec.rows[0].unpack_failure, Some(Failure::RegraspFailed));
}

#[test]
fn landing_high_on_the_tray_backs_off_and_tries_narrower() {
    let mut r = Rig::new("trayhigh", vec![block(0.0, 0.0)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::UnpackApproach, 120.0));
    {
        // Something on top of the tray object.
        let mut w = r.w.borrow_mut();
        let p = match w.objects[0].at {
            Where::Tray(p) => p,
            other => panic!("the block is {other:?}"),
        };
        // The fingers land on the object's top.
        let top = w.tray.translation.z + 0.02;
        w.obstacle = Some((p, 0.05, top));
    }
    assert_eq!(r.settle(200.0), StateKind::WaitCleared);
    assert_eq!(r.failed(Failure::RegraspFailed), 1);
    let recovers = r
        .visited
        .iter()
        .filter(|s| **s == StateKind::Recover)
        .count();
    assert!(recovers >= 2, "backed off, then up: {:?}", r.visited);
    let approaches = r
        .visited
        .iter()
        .filter(|s| **s == StateKind::UnpackApproach)
        .count();
    assert_eq!(approaches, 2, "one narrower try");
}

#[test]
fn an_object_nobody_takes_goes_back_to_its_slot() {
    let mut r = Rig::new("nottaken", vec![block(0.0, 0.0)]);
    r.w.borrow_mut().pull_after_s = None;
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(200.0), StateKind::WaitCleared);
    assert_eq!(r.failed(Failure::NotTaken), 1);
    assert_eq!(
        r.ledger_ops(),
        ["picking", "in_hand", "placed", "in_hand", "placed"]
    );
    assert_eq!(r.m.ledger().entries().len(), 1);
    assert_eq!(r.m.ledger().entries()[0].id, 1, "back under its own id");
    assert!(matches!(r.w.borrow().objects[0].at, Where::Tray(_)));
}

#[test]
fn a_servo_abort_faults_and_after_ack_and_start_the_held_object_is_placed() {
    let mut r = Rig::new("abort", vec![block(0.0, 0.0)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::Transfer, 60.0));
    r.w.borrow_mut().abort_at_s = Some(0.5);
    assert_eq!(r.settle(30.0), StateKind::Faulted);
    assert!(matches!(r.m.fault(), Some(FaultReason::Servo(_))));
    assert_eq!(r.failed(Failure::ServoFault), 1);
    assert!(r.cmd(K::Start).is_err(), "start before ack is refused");
    r.cmd(K::Ack).unwrap();
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(200.0), StateKind::Done);
    assert_eq!(r.m.counts().placed, 1);
    assert_eq!(r.m.counts().handed_over, 1);
}

#[test]
fn a_servo_abort_just_above_the_tray_floor_recovers_upwards_after_ack_and_start() {
    // The descent stopped short of its contact, the fingers 2 mm above the floor: the way up
    // starts inside the surface clearance, as a lift-off does.
    let mut r = Rig::new("abort-low", vec![block(0.0, 0.0)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::UnpackDescent, 200.0));
    let floor = r.w.borrow().tray.translation.z;
    r.w.borrow_mut().abort_below_z = Some(floor + 0.003);
    assert_eq!(r.settle(30.0), StateKind::Faulted);
    assert!(matches!(r.m.fault(), Some(FaultReason::Servo(_))));
    r.cmd(K::Ack).unwrap();
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(200.0), StateKind::Done);
    assert_eq!(r.m.counts().handed_over, 1);
}

#[test]
fn an_expired_lease_faults() {
    let mut r = Rig::new("expired", vec![block(0.0, 0.0)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::Approach, 60.0));
    r.w.borrow_mut().expire_at_s = Some(0.3);
    assert_eq!(r.settle(30.0), StateKind::Faulted);
    assert_eq!(r.failed(Failure::LeaseExpired), 1);
}

#[test]
fn a_rejected_trajectory_faults_without_motion() {
    let mut r = Rig::new("rejected", vec![block(0.0, 0.0)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::PlanPlace, 60.0));
    r.w.borrow_mut().reject_next = true;
    assert_eq!(r.settle(30.0), StateKind::Faulted);
    assert_eq!(r.failed(Failure::MotionRejected), 1);
}

#[test]
fn silent_jaws_fault_the_gripper() {
    let mut r = Rig::new("jaws", vec![block(0.0, 0.0)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::GuardedDescent, 60.0));
    r.w.borrow_mut().jaws_silent = true;
    assert_eq!(r.settle(60.0), StateKind::Faulted);
    assert!(matches!(r.m.fault(), Some(FaultReason::Gripper(_))));
}

#[test]
fn an_unreferenced_gripper_is_referenced_first() {
    let mut r = Rig::new("reference", vec![]);
    r.w.borrow_mut().referenced = false;
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(30.0), StateKind::Done);
    assert!(r.visited.contains(&StateKind::ReferenceGripper));
    assert!(r.w.borrow().referenced);
}

#[test]
fn an_arm_away_from_the_start_pose_moves_there_only_after_start() {
    let mut r = Rig::new("away", vec![]);
    {
        let mut w = r.w.borrow_mut();
        w.state.q_cmd_rad[0] += 0.2;
        w.state.q_msr_rad[0] += 0.2;
    }
    for _ in 0..50 {
        r.tick();
    }
    assert_eq!(r.w.borrow().begins, 0);
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(60.0), StateKind::Done);
    assert_eq!(r.w.borrow().begins, 1, "one planned move to the start pose");
    assert!(r.visited.contains(&StateKind::ToStart));
}

#[test]
fn max_objects_ends_picking() {
    let mut r = Rig::with(
        "max",
        vec![block(0.0, 0.0), block(0.08, 0.06)],
        Settings {
            max_objects: 1,
            ..settings(false)
        },
    );
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(300.0), StateKind::Done);
    assert_eq!(r.m.picking_end(), Some(&PickingEnd::MaxObjects(1)));
    assert_eq!(r.m.counts().placed, 1);
}

#[test]
fn the_slot_of_the_chosen_object_is_planned_with_the_others_in_view() {
    let mut r = Rig::new("set", vec![block(0.0, 0.0), block(0.08, 0.06)]);
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(400.0), StateKind::Done);
    assert_eq!(r.m.counts().placed, 2);
    let w = r.w.borrow();
    // The first pick sees two objects: its slot comes from the set packer with the other one;
    // the last object on the table is placed alone.
    assert_eq!(
        w.place_requests.first(),
        Some(&(shared_types::place::PLACE_KIND_SET_GRIPPED, 1))
    );
    assert_eq!(
        w.place_requests.last(),
        Some(&(shared_types::place::PLACE_KIND_ONE, 0))
    );
}

#[test]
fn the_report_shows_the_tray_as_planned_beside_as_placed_and_the_phases_against_the_run_before() {
    let mut r = Rig::new("plan", vec![block(0.0, 0.0), block(0.08, 0.06)]);
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(400.0), StateKind::Done);
    let rec = r.m.take_report().unwrap();
    // The plan is the first placement's: its slot, then the one it left for the other object.
    let plan = rec.tray_plan.clone().expect("a tray plan");
    assert_eq!((plan.attempt, plan.objects, plan.planned), (0, 2, 2));
    assert!(plan.proved && plan.on_tray_before_m.is_empty());
    assert_eq!(
        plan.slots.iter().map(|s| s.pick).collect::<Vec<_>>(),
        vec![0, 1]
    );
    assert_eq!(plan.slots[0].slot_m, rec.rows[0].slot_m);
    assert!((plan.slots[1].slot_m[0] - 0.08).abs() < 1e-12);

    let cfg = repo_config();
    let report = |previous| {
        crate::app::report::RunReport::new("test", "improved", &rec, 1.0, cfg.provenance())
            .compared_with(previous)
    };
    let first = report(None);
    let total: f64 = first.phase_totals.values().sum();
    let spans: f64 = rec.phases.iter().map(|p| p.end_s - p.start_s).sum();
    assert!((total - spans).abs() < 1e-9 && total > 0.0);
    let before = crate::app::report::PreviousRun::from_json(
        &serde_json::to_value(&first).unwrap(),
        "run-001",
    )
    .unwrap();
    assert_eq!(before.phase_totals, first.phase_totals);
    assert_eq!(before.placed, 2);
    report(Some(before))
        .write(&r.dir, &rec.samples, &cfg, &rec.placed_history)
        .unwrap();
    let md = std::fs::read_to_string(r.dir.join("report.md")).unwrap();
    assert!(md.contains("Against the previous run `run-001`"), "{md}");
    assert!(md.contains("| **whole run** |"), "{md}");
    let tray = std::fs::read_to_string(r.dir.join("tray.svg")).unwrap();
    for label in [">pick 1<", ">pick 2<", ">#1<", ">#2<"] {
        assert!(tray.contains(label), "tray.svg lacks {label}");
    }
    let phases = std::fs::read_to_string(r.dir.join("phases.svg")).unwrap();
    assert!(phases.contains("previous run (run-001)"));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(r.dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(json["tray_plan"]["planned"], 2);
    assert_eq!(json["previous"]["source"], "run-001");
}

#[test]
fn unpack_during_picking_ends_picking_after_the_current_object() {
    let mut r = Rig::new("unpack", vec![block(0.0, 0.0), block(0.08, 0.06)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::Transfer, 60.0));
    r.cmd(K::Unpack).unwrap();
    assert_eq!(r.settle(300.0), StateKind::Done);
    assert_eq!(r.m.picking_end(), Some(&PickingEnd::UnpackRequested));
    assert_eq!(r.m.counts().placed, 1);
    assert_eq!(r.m.counts().handed_over, 1);
}

#[test]
fn a_tray_object_chosen_during_unpacking_is_handed_over_next() {
    let mut r = Rig::new(
        "unpack_choice",
        vec![block(-0.08, 0.0), block(0.0, 0.0), block(0.08, 0.06)],
    );
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::UnpackApproach, 400.0));
    let ids: Vec<u64> = r.m.ledger().entries().iter().map(|e| e.id).collect();
    assert_eq!(ids.len(), 3, "three on the tray: {ids:?}");
    // each keeps the thumbnail of the frame it was planned from, beside the journal
    for e in r.m.ledger().entries() {
        let name = e.thumbnail.as_deref().expect("a thumbnail");
        let bytes = std::fs::read(r.m.ledger().thumbnails_dir().join(name)).unwrap();
        assert!(bytes.starts_with(b"thumbnail of frame "), "{name}");
    }
    // the first placed goes first; ask for the last placed next
    let last = *ids.last().unwrap();
    let said = r.cmd_with(K::Unpack, last).unwrap();
    assert!(said.contains("next"), "{said}");
    assert!(
        r.cmd_with(K::Unpack, 99)
            .unwrap_err()
            .contains("no object 99")
    );
    assert_eq!(r.settle(600.0), StateKind::Done);
    let journal = std::fs::read_to_string(r.m.ledger().path()).unwrap();
    let handed: Vec<u64> = journal
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["op"] == "removed")
        .filter_map(|v| v["id"].as_u64())
        .collect();
    assert_eq!(handed, vec![ids[0], last, ids[1]], "{journal}");
}

#[test]
fn commands_that_make_no_sense_are_refused_with_a_reason() {
    let mut r = Rig::new("refuse", vec![block(0.0, 0.0)]);
    let e = r.cmd(K::Pause).unwrap_err();
    assert!(e.contains("nothing to pause"), "{e}");
    assert!(r.cmd(K::Resume).unwrap_err().contains("not paused"));
    assert!(r.cmd(K::Unpack).unwrap_err().contains("tray is empty"));
    assert!(
        r.cmd(K::Ack)
            .unwrap_err()
            .contains("nothing to acknowledge")
    );
    assert!(r.cmd(K::ConfirmCleared).is_err());
    r.cmd(K::Start).unwrap();
    assert!(r.cmd(K::Start).unwrap_err().contains("already running"));
    r.tick();
    r.cmd(K::Pause).unwrap();
    assert!(r.cmd(K::Start).unwrap_err().contains("paused"));
    assert!(r.cmd(K::ConfirmCleared).is_err());
}

/// States the happy path passes through with something to pause or stop.
const WORKING: [StateKind; 18] = [
    StateKind::Look,
    StateKind::PlanGrasp,
    StateKind::PlanPlace,
    StateKind::Approach,
    StateKind::GuardedDescent,
    StateKind::Grip,
    StateKind::Transfer,
    StateKind::PlaceDescent,
    StateKind::Release,
    StateKind::Retreat,
    StateKind::UnpackApproach,
    StateKind::UnpackDescent,
    StateKind::UnpackGrip,
    StateKind::ToHandover,
    StateKind::HandoverWait,
    StateKind::LetGo,
    StateKind::ToStart,
    StateKind::StereoShift,
];

#[test]
fn pause_stops_at_once_in_every_state_and_resume_finishes_the_run() {
    for s in WORKING {
        let mut r = Rig::with(
            &format!("pause-{}", s.name()),
            vec![block(0.0, 0.0)],
            settings(true),
        );
        if s == StateKind::ToStart {
            let mut w = r.w.borrow_mut();
            w.state.q_cmd_rad[0] += 0.2;
            w.state.q_msr_rad[0] += 0.2;
        }
        r.cmd(K::Start).unwrap();
        assert!(r.until_state(s, 200.0), "never reached {}", s.name());
        // Into the state a little (moves are under way).
        for _ in 0..20 {
            if r.m.state() != s {
                break;
            }
            r.tick();
        }
        if r.m.state() != s {
            // An instant state: pause where it went on to.
        }
        let (holds, begins, jaw_stops) = {
            let w = r.w.borrow();
            (w.holds, w.begins, w.jaw_stops)
        };
        let paused_in = r.m.state();
        r.cmd(K::Pause)
            .unwrap_or_else(|e| panic!("pause in {}: {e}", paused_in.name()));
        assert_eq!(r.m.state(), StateKind::Paused);
        assert_eq!(r.m.status().paused, 1);
        assert_eq!(r.m.status().state_name(), "paused");
        {
            let w = r.w.borrow();
            assert_eq!(
                w.holds,
                holds + 1,
                "hold sent at once in {}",
                paused_in.name()
            );
            if matches!(
                paused_in,
                StateKind::Grip | StateKind::UnpackGrip | StateKind::Release | StateKind::LetGo
            ) {
                assert_eq!(
                    w.jaw_stops,
                    jaw_stops + 1,
                    "jaws stopped in {}",
                    paused_in.name()
                );
            }
        }
        // Nothing moves while paused.
        for _ in 0..500 {
            r.tick();
        }
        assert_eq!(
            r.w.borrow().begins,
            begins,
            "no new motion while paused in {}",
            paused_in.name()
        );
        assert!(!r.w.borrow().state.is_moving());
        r.cmd(K::Resume).unwrap();
        assert_eq!(
            r.settle(300.0),
            StateKind::Done,
            "after a pause in {}: {:?}",
            paused_in.name(),
            r.m.fault()
        );
        let c = *r.m.counts();
        assert_eq!(
            (c.placed, c.handed_over),
            (1, 1),
            "pause in {}",
            paused_in.name()
        );
    }
}

#[test]
fn stop_in_every_state_holds_and_ack_then_start_finishes_with_the_ledger_consistent() {
    for s in WORKING {
        let mut r = Rig::with(
            &format!("stop-{}", s.name()),
            vec![block(0.0, 0.0)],
            settings(true),
        );
        if s == StateKind::ToStart {
            let mut w = r.w.borrow_mut();
            w.state.q_cmd_rad[0] += 0.2;
            w.state.q_msr_rad[0] += 0.2;
        }
        r.cmd(K::Start).unwrap();
        assert!(r.until_state(s, 200.0), "never reached {}", s.name());
        for _ in 0..20 {
            if r.m.state() != s {
                break;
            }
            r.tick();
        }
        let stopped_in = r.m.state();
        let stops = r.w.borrow().stops;
        r.cmd(K::Stop).unwrap();
        assert_eq!(
            r.w.borrow().stops,
            stops + 1,
            "robot/stop sent in {}",
            stopped_in.name()
        );
        assert_eq!(
            r.settle(5.0),
            StateKind::Faulted,
            "stop in {}",
            stopped_in.name()
        );
        assert_eq!(r.m.fault(), Some(&FaultReason::OperatorStop));
        let begins = r.w.borrow().begins;
        for _ in 0..300 {
            r.tick();
        }
        assert_eq!(r.w.borrow().begins, begins);
        assert!(r.cmd(K::Start).is_err());
        r.cmd(K::Ack).unwrap();
        assert_eq!(r.w.borrow().acks, 1);
        r.cmd(K::Start).unwrap();
        let end = r.settle(300.0);
        assert!(
            matches!(end, StateKind::Done | StateKind::WaitCleared),
            "after a stop in {}: {:?} {:?}",
            stopped_in.name(),
            end,
            r.m.fault()
        );
        // The ledger matches the world: what it lists is on the tray, nothing in the jaws.
        let w = r.w.borrow();
        let on_tray = w
            .objects
            .iter()
            .filter(|o| matches!(o.at, Where::Tray(_)))
            .count();
        assert_eq!(
            r.m.ledger().entries().len(),
            on_tray,
            "stop in {}",
            stopped_in.name()
        );
        assert!(w.held.is_none());
        assert!(
            w.objects
                .iter()
                .all(|o| o.at == Where::Gone || matches!(o.at, Where::Tray(_) | Where::Table(_)))
        );
    }
}

#[test]
fn status_and_report_carry_failures_by_outcome() {
    let mut r = Rig::new("status", vec![block(0.0, 0.0)]);
    r.w.borrow_mut().surface_drop_m = 0.05;
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(120.0), StateKind::Done);
    let s = r.m.status();
    assert_eq!(s.failed_counts(), vec![("NO_CONTACT", 1)]);
    let j = s.to_json();
    assert_eq!(j["counts"]["failed"]["NO_CONTACT"], 1);
    assert_eq!(j["state"], "done");
    let rec = r.m.take_report().unwrap();
    let cfg = repo_config();
    let provenance = cfg.provenance();
    let report = crate::app::report::RunReport::new("test", "improved", &rec, 1.0, provenance);
    assert_eq!(report.failures.get("NO_CONTACT"), Some(&1));
    assert_eq!(report.attempts, 1);
    // report.json keeps its keys and carries the schema and the provenance; report.md shows it
    report
        .write(&r.dir, &rec.samples, &cfg, &rec.placed_history)
        .unwrap();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(r.dir.join("report.json")).unwrap()).unwrap();
    let p = shared_types::provenance::check_report(&json, crate::app::report::SCHEMA)
        .unwrap_or_else(|e| panic!("report.json: {e}"));
    assert_eq!(p.config_sha256, Some(cfg.effective_sha256()));
    assert_eq!(json["failures"]["NO_CONTACT"], 1);
    assert_eq!(json["attempts"], 1);
    let md = std::fs::read_to_string(r.dir.join("report.md")).unwrap();
    assert_eq!(
        md.lines().filter(|l| l.starts_with("Provenance: ")).count(),
        1,
        "{md}"
    );
}

#[test]
fn a_reference_run_that_never_ends_faults_the_gripper() {
    let mut r = Rig::new("refsilent", vec![]);
    {
        let mut w = r.w.borrow_mut();
        w.referenced = false;
        w.jaws_silent = true;
    }
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(30.0), StateKind::Faulted);
    assert!(matches!(r.m.fault(), Some(FaultReason::Gripper(_))));
}

#[test]
fn a_failed_two_frame_plan_falls_back_to_the_first_frames() {
    let mut r = Rig::with("second", vec![block(0.0, 0.0)], settings(true));
    r.w.borrow_mut().second_frame_fails = true;
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(200.0), StateKind::Done);
    assert_eq!(r.m.counts().handed_over, 1);
    assert_eq!(r.failed(Failure::NoGrasp), 0);
}

#[test]
fn a_stereo_shift_that_cannot_be_planned_plans_with_one_frame() {
    let mut r = Rig::with("stereo", vec![block(0.0, 0.0)], settings(true));
    r.m.task.stereo_shift_m = Vector3::new(3.0, 0.0, 0.0);
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(200.0), StateKind::Done);
    assert_eq!(r.m.counts().handed_over, 1);
    assert_eq!(r.w.borrow().plans, 2, "one plan per look, no second frame");
}

#[test]
fn an_object_that_fits_nowhere_is_skipped_for_the_next() {
    let mut r = Rig::new("skip", vec![block(0.0, 0.0), block(0.08, 0.06)]);
    r.w.borrow_mut().tray_full_next = 1;
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(300.0), StateKind::Done);
    // The first fitted nowhere in the first look and stayed; the second was placed; the next
    // look offered the first again and it fitted then.
    assert_eq!(r.m.counts().placed, 2);
}

#[test]
fn in_stop_mode_an_object_that_fits_nowhere_ends_picking() {
    let mut r = Rig::with(
        "stopmode",
        vec![block(0.0, 0.0), block(0.08, 0.06)],
        Settings {
            skip_unfit: false,
            ..settings(false)
        },
    );
    r.w.borrow_mut().tray_full_next = 1;
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(60.0), StateKind::Done);
    assert_eq!(r.m.picking_end(), Some(&PickingEnd::TrayFull(1)));
    assert_eq!(r.m.counts().placed, 0);
}

#[test]
fn a_silent_placement_planner_times_out_and_the_look_starts_again() {
    let mut r = Rig::new("placesilent", vec![block(0.0, 0.0)]);
    r.w.borrow_mut().place_silent = true;
    r.cmd(K::Start).unwrap();
    assert!(r.until(60.0, |m| m.counts().failed
        [Failure::PlannerTimeout.code() as usize]
        == 1));
    assert!(
        r.visited
            .ends_with(&[StateKind::PlanPlace, StateKind::Look])
            || r.m.state() == StateKind::Look
    );
    r.w.borrow_mut().place_silent = false;
    assert_eq!(r.settle(200.0), StateKind::Done);
    assert_eq!(r.m.counts().handed_over, 1);
}

#[test]
fn contact_on_the_way_over_the_object_is_landing_high() {
    let mut r = Rig::new("approachcontact", vec![block(0.0, 0.0)]);
    {
        let mut w = r.w.borrow_mut();
        let c = w.table * Point3::new(0.0, 0.0, 0.0);
        // Taller than the guarded segment's start: the approach itself meets it.
        w.obstacle = Some(([c.x, c.y], 0.05, 0.12));
    }
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(120.0), StateKind::Done);
    assert_eq!(r.failed(Failure::LandedHigh), 1);
    assert!(
        r.visited
            .windows(2)
            .any(|w| w == [StateKind::Approach, StateKind::Recover])
    );
}

#[test]
fn a_place_descent_without_contact_faults_with_the_object_held() {
    let mut r = Rig::new("placenocontact", vec![block(0.0, 0.0)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::PlaceDescent, 60.0));
    r.w.borrow_mut().surface_drop_m = 0.2;
    assert_eq!(r.settle(30.0), StateKind::Faulted);
    assert!(matches!(r.m.fault(), Some(FaultReason::Task(d)) if d.contains("still held")));
}

#[test]
fn an_empty_tray_slot_is_a_failed_regrasp_without_contact() {
    let mut r = Rig::new("unpacknocontact", vec![block(0.0, 0.0)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::UnpackApproach, 120.0));
    r.w.borrow_mut().surface_drop_m = 0.1;
    assert_eq!(r.settle(120.0), StateKind::WaitCleared);
    assert_eq!(r.failed(Failure::RegraspFailed), 1);
}

#[test]
fn an_object_lost_on_the_way_to_the_handover_leaves_the_ledger() {
    let mut r = Rig::new("handoverdrop", vec![block(0.0, 0.0)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::ToHandover, 120.0));
    r.w.borrow_mut().drop_after_s = Some(0.0);
    assert_eq!(r.settle(120.0), StateKind::Done);
    assert_eq!(r.failed(Failure::Dropped), 1);
    assert!(
        r.m.ledger().entries().is_empty(),
        "it is not on the tray any more"
    );
    assert_eq!(r.ledger_ops().last().map(String::as_str), Some("removed"));
}

#[test]
fn a_move_that_never_ends_stops_and_faults() {
    let mut r = Rig::new("stall", vec![block(0.0, 0.0)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::Transfer, 60.0));
    r.w.borrow_mut().stall = true;
    let holds = r.w.borrow().holds;
    assert_eq!(r.settle(60.0), StateKind::Faulted);
    assert!(matches!(r.m.fault(), Some(FaultReason::Servo(d)) if d.contains("did not end")));
    assert!(r.w.borrow().holds > holds, "held before faulting");
}

#[test]
fn unexpected_contact_in_a_free_move_faults() {
    let mut r = Rig::new("freecontact", vec![block(0.0, 0.0)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::ToHandover, 120.0));
    {
        // The servo's contact stop on a free move (modelled as a guard on this one): a hand in
        // the way of the handover.
        let mut w = r.w.borrow_mut();
        let tr = w.traj.as_mut().expect("the handover move runs");
        tr.guard = true;
        w.contact_now = true;
    }
    assert_eq!(r.settle(30.0), StateKind::Faulted);
    assert!(
        matches!(r.m.fault(), Some(FaultReason::UnexpectedContact(d)) if d.contains("to_handover")),
        "{:?}",
        r.m.fault()
    );
}

#[test]
fn unpack_from_done_hands_over_what_stayed_on_the_tray() {
    let mut r = Rig::with(
        "unpackdone",
        vec![block(0.0, 0.0)],
        Settings {
            wait_for_clearing: false,
            ..settings(false)
        },
    );
    r.w.borrow_mut().pull_after_s = None;
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(200.0), StateKind::Done);
    assert_eq!(
        r.m.ledger().entries().len(),
        1,
        "not taken: back on the tray"
    );
    r.w.borrow_mut().pull_after_s = Some(0.5);
    r.cmd(K::Unpack).unwrap();
    assert_eq!(r.settle(200.0), StateKind::Done);
    assert!(r.m.ledger().entries().is_empty());
    assert_eq!(r.m.counts().handed_over, 1);
}

/// A supervisor that died with an object in the jaws: the next one comes up faulted(restarted),
/// moves only after ack and start, puts the object in its slot and finishes the run.
#[test]
fn a_restarted_supervisor_waits_for_ack_and_start_then_places_what_it_holds() {
    let mut r = Rig::new("restart", vec![block(0.0, 0.0), block(0.08, 0.06)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until(60.0, |m| m.state() == StateKind::Transfer
        && m.run_time_s() > 0.0));
    for _ in 0..200 {
        r.tick();
    }
    // The supervisor dies mid-transfer (the servo's lease stops the arm).
    {
        let mut w = r.w.borrow_mut();
        w.traj = None;
        w.state.result = motion_result::STOPPED;
        w.state.qd_cmd_radps = [0.0; 7];
        w.progress = MotionProgress::Stopped {
            cause: stop_cause::EXPIRED,
        };
    }
    r.restart();
    assert_eq!(r.m.state(), StateKind::Faulted);
    assert!(
        matches!(r.m.fault(), Some(FaultReason::Restarted(d)) if d.contains("in hand")),
        "{:?}",
        r.m.fault()
    );
    let s = r.m.status();
    assert!(
        s.last_intent_text().starts_with("in hand"),
        "{}",
        s.last_intent_text()
    );
    assert!((s.jaw_opening_m - 0.02).abs() < 1e-9);
    // Nothing moves on its own.
    let begins = r.w.borrow().begins;
    for _ in 0..500 {
        r.tick();
    }
    assert_eq!(r.w.borrow().begins, begins);
    assert!(r.cmd(K::Start).is_err());
    r.cmd(K::Ack).unwrap();
    r.cmd(K::Start).unwrap();
    assert_eq!(r.settle(400.0), StateKind::Done);
    // The held block went to its slot (placed once), the other was picked too, both handed over.
    let ops = r.ledger_ops();
    assert_eq!(ops.iter().filter(|o| *o == "placed").count(), 2, "{ops:?}");
    assert!(r.m.ledger().entries().is_empty());
    assert!(r.w.borrow().objects.iter().all(|o| o.at == Where::Gone));
}

#[test]
fn a_restarted_supervisor_whose_jaws_are_empty_journals_the_object_as_dropped() {
    let mut r = Rig::new("restartempty", vec![block(0.0, 0.0)]);
    r.cmd(K::Start).unwrap();
    assert!(r.until_state(StateKind::Transfer, 60.0));
    {
        // The object fell out while nobody was watching.
        let mut w = r.w.borrow_mut();
        if let Some(i) = w.held.take() {
            w.objects[i].at = Where::Table([0.05, -0.05]);
        }
        w.opening = 0.0;
        w.traj = None;
        w.state.result = motion_result::STOPPED;
        w.state.qd_cmd_radps = [0.0; 7];
    }
    r.restart();
    assert_eq!(r.m.state(), StateKind::Faulted);
    assert_eq!(r.ledger_ops().last().map(String::as_str), Some("removed"));
    assert!(r.m.ledger().replay().in_hand.is_none());
}

#[test]
fn jogging_steps_while_held_holds_at_release_and_obeys_pause_stop_and_end() {
    use crate::jog::{JogCommand, JogLimits, JogSetup};
    let mut r = Rig::new("jog", vec![]);
    let cfg = repo_config();
    let limits = JogLimits {
        hold_s: 0.3,
        ..JogLimits::default()
    };
    assert!(
        r.cmd_with(K::Jog, 0x10)
            .unwrap_err()
            .contains("without jogging")
    );
    r.m.jog_setup = Some(Box::new(JogSetup::new(&cfg, limits).unwrap()));
    let up = JogCommand::Cartesian { axis: 2, sign: 1.0 }
        .to_arg()
        .unwrap();
    let tcp_z = |r: &Rig| {
        let w = r.w.borrow();
        w.arm.fk_tool(&w.state.q_msr_rad).translation.z
    };
    let z0 = tcp_z(&r);
    assert!(
        r.cmd_with(K::Jog, 0x99)
            .unwrap_err()
            .contains("unknown jog step")
    );
    r.cmd_with(K::Jog, up).unwrap();
    assert_eq!(r.m.state(), StateKind::Jogging);
    assert_eq!(r.w.borrow().begins, 1, "the first step starts at once");
    // held (repeated within the hold window): one step after the other
    for _ in 0..400 {
        r.cmd_with(K::Jog, up).unwrap();
        r.tick();
    }
    assert!(r.w.borrow().begins >= 2, "steps follow while held");
    assert!(
        tcp_z(&r) - z0 > 0.006,
        "held z+ lifted the TCP by {}",
        tcp_z(&r) - z0
    );
    // released: the machine holds the arm and starts nothing more
    let (holds, begins) = (r.w.borrow().holds, r.w.borrow().begins);
    std::thread::sleep(std::time::Duration::from_millis(350));
    r.tick();
    r.until(1.0, |_| false);
    assert!(
        r.w.borrow().holds > holds || r.w.borrow().progress == MotionProgress::Finished,
        "released mid-step: held at once"
    );
    assert_eq!(r.w.borrow().begins, begins, "nothing starts once released");
    assert!(!r.w.borrow().state.is_moving());
    assert_eq!(r.m.state(), StateKind::Jogging);
    // pause reaches jogging; jog is refused until resume
    r.cmd_with(K::Jog, up).unwrap();
    r.tick();
    r.cmd(K::Pause).unwrap();
    assert_eq!(r.m.state(), StateKind::Paused);
    assert!(r.cmd_with(K::Jog, up).unwrap_err().contains("resume first"));
    r.cmd(K::Resume).unwrap();
    assert!(r.until_state(StateKind::Jogging, 2.0));
    // a run cannot start while a jog step runs; jog 0 ends jogging
    r.cmd_with(K::Jog, up).unwrap();
    assert!(r.cmd(K::Start).unwrap_err().contains("release the jog key"));
    r.cmd_with(K::Jog, 0).unwrap();
    assert!(r.until_state(StateKind::Idle, 2.0));
    assert!(r.cmd_with(K::Jog, 0).unwrap_err().contains("not jogging"));
    // stop reaches jogging: latched, faulted
    r.cmd_with(K::Jog, up).unwrap();
    r.tick();
    let stops = r.w.borrow().stops;
    r.cmd(K::Stop).unwrap();
    assert_eq!(r.w.borrow().stops, stops + 1);
    assert!(r.until_state(StateKind::Faulted, 2.0));
    // a start while jogging at rest begins the run (a jog tool that died without ending its
    // jogging leaves no trap), and nothing jogs while a run goes on
    let mut r = Rig::new("jog-run", vec![block(0.0, 0.0)]);
    r.m.jog_setup = Some(Box::new(JogSetup::new(&cfg, limits).unwrap()));
    r.cmd_with(K::Jog, up).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(350));
    assert!(r.until(2.0, |m| !m.jog.stepping));
    r.until(0.5, |_| false);
    r.cmd(K::Start).unwrap();
    assert_ne!(r.m.state(), StateKind::Jogging);
    r.tick();
    assert!(
        r.cmd_with(K::Jog, up)
            .unwrap_err()
            .contains("unable to jog while")
    );
}
