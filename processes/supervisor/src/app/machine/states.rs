//! Entry actions and exits of every state: the transition table of the module docs, row by row.

use super::driver::joints_of;
use super::*;

impl Machine {
    fn joints(&self, io: &Io<'_>) -> JointVector {
        io.motion
            .state()
            .map_or(self.task.start_q, |s| joints_of(&s))
    }

    fn at_start(&self, io: &Io<'_>) -> bool {
        let q = self.joints(io);
        (0..JOINTS).all(|j| (q[j] - self.task.start_q[j]).abs() < AT_START_RAD)
    }

    /// Whether the TCP is within the lift-off height of the table or the tray floor.
    fn near_surface(&self, tcp: &nalgebra::Isometry3<f64>) -> bool {
        let g = &self.task.geo;
        let surface = g.table.translation.z.max(g.tray.translation.z);
        tcp.translation.z < surface + g.lift_off_m()
    }

    fn tcp_now(&self, io: &Io<'_>) -> nalgebra::Isometry3<f64> {
        self.task.tcp(&self.joints(io))
    }

    /// Plans `goal` from where the arm stands (dropping the waypoints a paused move had
    /// passed) and sends it; `Err` when it cannot be planned or sent.
    fn start_move(
        &mut self,
        mut goal: SequenceMove,
        watch_jaws: bool,
        io: &mut Io<'_>,
    ) -> Result<Activity, (Failure, String)> {
        let trim = std::mem::take(&mut self.resume_trim);
        trim_waypoints(&mut goal, trim);
        let q = self.joints(io);
        let here = self.task.tcp(&q);
        let there = |p: &nalgebra::Isometry3<f64>| {
            (p.translation.vector - here.translation.vector).norm() < 1e-4
                && p.rotation.angle_to(&here.rotation) < 1e-4
        };
        if goal.request.waypoints.iter().all(|w| there(&w.pose)) {
            // Already there (a resumed move whose rest is behind the arm).
            return Ok(Activity::Instant);
        }
        let (planned, _) = self.task.plan(&q, goal).map_err(|e| {
            (
                Failure::NotPlannable,
                format!("unable to plan the move since {e}"),
            )
        })?;
        let mut cmds = planned.commands(1, 0);
        if watch_jaws && let Some(carry) = &self.in_hand {
            let (mass, com) = self.task.payload(carry);
            for c in &mut cmds {
                c.set_payload(mass, com);
            }
        }
        io.motion.begin(&cmds).map_err(|e| {
            (
                Failure::ServoFault,
                format!("unable to send the move since {e}"),
            )
        })?;
        Ok(Activity::Move(Box::new(MoveRun {
            planned,
            watch_jaws,
            next_jaw_check_ns: self.now_ns,
            dropped: false,
            t_s: 0.0,
        })))
    }

    fn move_timeout(&self, a: &Activity) -> Option<f64> {
        let mv = match a {
            Activity::Move(mv) => mv,
            Activity::MoveAndJaws { mv, .. } => mv,
            _ => return None,
        };
        Some(mv.planned.duration_s() * 1.2 + self.settings.timeouts.motion_slack_s)
    }

    /// Enters a moving state: a failure to plan is a failed step (`on_fail` decides what comes
    /// next), a failure to send is a fault.
    fn enter_move(
        &mut self,
        goal: SequenceMove,
        watch_jaws: bool,
        io: &mut Io<'_>,
        on_fail: impl FnOnce(&mut Self, &mut Io<'_>, Failure, String) -> StateKind,
    ) -> Entry {
        match self.start_move(goal, watch_jaws, io) {
            Ok(a) => {
                let t = self.move_timeout(&a);
                Entry::Wait(a, t)
            }
            Err((Failure::ServoFault, d)) => {
                self.fault = Some(FaultReason::Port(d.clone()));
                self.last_error = d;
                self.acked = false;
                Entry::Go(StateKind::Faulted)
            }
            Err((f, d)) => Entry::Go(on_fail(self, io, f, d)),
        }
    }

    /// A move together with a jaw motion.
    fn with_jaws(entry: Entry) -> Entry {
        match entry {
            Entry::Wait(Activity::Move(mv), t) => Entry::Wait(
                Activity::MoveAndJaws {
                    mv,
                    moved: None,
                    jaws: None,
                },
                t,
            ),
            e => e,
        }
    }

    fn jaws_to(&mut self, opening_m: f64, io: &mut Io<'_>) -> Result<(), FaultReason> {
        let o = opening_m.clamp(0.0, self.task.opening_max_m);
        io.gripper
            .discard_ends()
            .map_err(|e| FaultReason::Gripper(e.0))?;
        io.gripper.move_to(o).map_err(|e| FaultReason::Gripper(e.0))
    }

    fn gripper_fault(&mut self, f: FaultReason) -> Entry {
        self.last_error = f.to_string();
        self.fault = Some(f);
        self.acked = false;
        Entry::Go(StateKind::Faulted)
    }

    /// Entry actions.
    pub(super) fn enter(&mut self, kind: StateKind, io: &mut Io<'_>) -> Entry {
        let t = self.settings.timeouts;
        match kind {
            StateKind::Idle | StateKind::Faulted | StateKind::WaitCleared => {
                Entry::Wait(Activity::Operator, None)
            }
            StateKind::Done => {
                self.phase = RunPhase::Idle;
                self.report_due = true;
                Entry::Wait(Activity::Operator, None)
            }
            StateKind::Paused => Entry::Wait(Activity::Resume, None),
            StateKind::Jogging => {
                // entered anew (or resumed after a pause): nothing held, nothing stepping
                self.jog.held = None;
                self.jog.stepping = false;
                Entry::Wait(Activity::Jog, None)
            }
            StateKind::Stopping => Entry::Wait(Activity::Rest, None),
            StateKind::ReferenceGripper => match io.gripper.read() {
                Ok(r) if r.referenced && r.error == 0 => {
                    self.jaw_opening_m = r.opening_m;
                    Entry::Go(StateKind::ToStart)
                }
                Ok(_) => match io
                    .gripper
                    .discard_ends()
                    .and_then(|()| io.gripper.reference())
                {
                    Ok(()) => Entry::Wait(Activity::Jaws, Some(t.reference_s)),
                    Err(e) => self.gripper_fault(FaultReason::Gripper(e.0)),
                },
                Err(e) => self.gripper_fault(FaultReason::Gripper(e.0)),
            },
            StateKind::ToStart => {
                if self.at_start(io) {
                    return Entry::Go(self.after_to_start);
                }
                let goal = self
                    .task
                    .to_start(&self.tcp_now(io), self.tallest_m, self.in_contact);
                self.enter_move(goal, false, io, |m, io, f, d| {
                    m.fault_in_entry(io, FaultReason::Task(format!("{}: {d}", f.name())))
                })
            }
            StateKind::Look => {
                if let Some(end) = self.picking_over() {
                    self.picking_end = Some(end);
                    return Entry::Go(self.begin_unpacking());
                }
                if self.look.first_seq.is_none() {
                    self.look = Look::default();
                }
                Entry::Wait(
                    Activity::Frame {
                        after_ns: self.now_ns + (LOOK_SETTLE_S * 1e9) as u64,
                    },
                    Some(t.frame_s),
                )
            }
            StateKind::PlanGrasp => {
                let (seq, seq2) = match (self.look.first_seq, self.look.second_seq) {
                    (Some(a), Some(b)) => (b, Some(a)),
                    (Some(a), None) => (a, None),
                    _ => return Entry::Go(StateKind::Look),
                };
                match io
                    .planner
                    .request_grasp(seq, seq2, self.settings.method, self.now_ns)
                {
                    Ok(()) => Entry::Wait(Activity::Grasp, Some(t.planner_s)),
                    Err(e) => {
                        self.fail(Failure::PlannerTimeout, e.0, io);
                        self.look = Look::default();
                        Entry::Go(StateKind::Look)
                    }
                }
            }
            StateKind::StereoShift => {
                let goal = self.task.stereo_shift();
                self.enter_move(goal, false, io, |m, _io, f, d| {
                    // No second frame: plan with the first.
                    tracing::warn!(target: "supervisor::machine", "stereo shift not plannable ({}: {d}); one frame only", f.name());
                    m.look.plan = m.look.first.take();
                    m.choose_next()
                })
            }
            StateKind::PlanPlace => {
                let Some((choice, model)) = self.look.pending else {
                    return Entry::Go(StateKind::Look);
                };
                // The chosen object's slot is planned with everything else in view (the set
                // packer), so it leaves room for the objects still to come.
                let others = self.look.plan.as_ref().map_or_else(Vec::new, |plan| {
                    other_place_models(plan, choice.object, &self.look.excluded)
                });
                let mut req = PlaceRequest {
                    clearance: CLEARANCE_CONFIG,
                    object: model.object,
                    ..PlaceRequest::default()
                };
                if !others.is_empty() {
                    req.kind = PLACE_KIND_SET_GRIPPED;
                    req.set_set(&others);
                }
                let placed = self.ledger.entries();
                if placed.len() > PLACE_MAX_BOXES {
                    self.picking_end = Some(PickingEnd::TrayFull(1));
                    return Entry::Go(self.begin_unpacking());
                }
                for (i, e) in placed.iter().enumerate() {
                    req.placed[i] = PlacedBox {
                        x_m: e.x_m,
                        y_m: e.y_m,
                        w_m: e.w_m,
                        h_m: e.h_m,
                        grip_axis: e.grip_axis,
                        _pad: 0,
                    };
                }
                req.n_placed = placed.len() as u32;
                match io.planner.request_place(req, self.now_ns) {
                    Ok(()) => Entry::Wait(Activity::Place, Some(t.planner_s)),
                    Err(e) => {
                        self.fail(Failure::PlannerTimeout, e.0, io);
                        self.look = Look::default();
                        Entry::Go(StateKind::Look)
                    }
                }
            }
            StateKind::Approach => {
                let Some(a) = self.attempt.clone() else {
                    return Entry::Go(StateKind::Look);
                };
                let at = [a.choice.candidate.x_m, a.choice.candidate.y_m];
                let t_s = self.run_time_s();
                if self.journal(io, |l| l.picking(a.row, at, t_s)).is_none() {
                    return Entry::Go(StateKind::Stopping);
                }
                if let Err(f) = self.jaws_to(a.opening_m, io) {
                    return self.gripper_fault(f);
                }
                let (approach, _) = self
                    .task
                    .grasp_moves(&a.choice, a.model.height_m, a.opening_m);
                let e = self.enter_move(approach, false, io, |m, io, f, d| {
                    m.fail(f, d, io);
                    m.after_attempt()
                });
                Self::with_jaws(e)
            }
            StateKind::GuardedDescent => {
                let Some(a) = self.attempt.clone() else {
                    return Entry::Go(StateKind::Look);
                };
                let (_, descent) = self
                    .task
                    .grasp_moves(&a.choice, a.model.height_m, a.opening_m);
                self.enter_move(descent, false, io, |m, io, f, d| {
                    m.fail(f, d, io);
                    m.recover(RecoverMove::ToStart, StateKind::Look)
                })
            }
            StateKind::Grip | StateKind::UnpackGrip => {
                if let Err(e) = io
                    .gripper
                    .discard_ends()
                    .and_then(|()| io.gripper.grip(self.settings.grip_force_n))
                {
                    return self.gripper_fault(FaultReason::Gripper(e.0));
                }
                self.in_contact = true;
                Entry::Wait(Activity::Jaws, Some(t.jaws_s))
            }
            StateKind::Verify => match io.gripper.read() {
                Ok(r) => {
                    if r.opening_m.is_finite() {
                        self.jaw_opening_m = r.opening_m;
                        if let Some(a) = self.attempt.as_mut() {
                            a.grip_width_m = r.opening_m;
                        }
                    }
                    Entry::Wait(Activity::Instant, None)
                }
                Err(e) => self.gripper_fault(FaultReason::Gripper(e.0)),
            },
            StateKind::Transfer => {
                let Some(carry) = self.in_hand else {
                    return Entry::Go(
                        self.fault_in_entry(
                            io,
                            FaultReason::Task("transfer with empty jaws".into()),
                        ),
                    );
                };
                let from = self.tcp_now(io);
                let (transfer, _) =
                    self.task
                        .carry_moves(&from, &carry, self.tallest_m, self.in_contact);
                self.enter_move(transfer, true, io, |m, io, f, d| {
                    m.fault_in_entry(
                        io,
                        FaultReason::Task(format!(
                            "unable to carry the held object to its slot ({}: {d})",
                            f.name()
                        )),
                    )
                })
            }
            StateKind::PlaceDescent => {
                let Some(carry) = self.in_hand else {
                    return Entry::Go(self.fault_in_entry(
                        io,
                        FaultReason::Task("place descent with empty jaws".into()),
                    ));
                };
                let from = self.tcp_now(io);
                let (_, descent) = self.task.carry_moves(&from, &carry, self.tallest_m, false);
                self.enter_move(descent, true, io, |m, io, f, d| {
                    m.fault_in_entry(
                        io,
                        FaultReason::Task(format!(
                            "unable to plan the descent over the slot ({}: {d})",
                            f.name()
                        )),
                    )
                })
            }
            StateKind::Release => {
                let w = self.in_hand.map_or(self.task.opening_max_m, |c| c.width_m);
                match self.jaws_to(w + RELEASE_GAP_M, io) {
                    Ok(()) => Entry::Wait(Activity::Jaws, Some(t.jaws_s)),
                    Err(f) => self.gripper_fault(f),
                }
            }
            StateKind::Retreat => {
                let goal = self.task.to_start(&self.tcp_now(io), self.tallest_m, true);
                self.enter_move(goal, false, io, |m, io, f, d| {
                    m.fault_in_entry(
                        io,
                        FaultReason::Task(format!("unable to retreat ({}: {d})", f.name())),
                    )
                })
            }
            StateKind::UnpackApproach => {
                let Some(u) = self.unpack.clone() else {
                    return Entry::Go(self.next_unpack_state());
                };
                let opening = u.entry.grip_width_m
                    + 2.0 * TRAY_JAW_GAPS_M[u.gap.min(TRAY_JAW_GAPS_M.len() - 1)];
                if let Err(f) = self.jaws_to(opening, io) {
                    return self.gripper_fault(f);
                }
                let carry = carry_of(&u.entry);
                let (approach, _) = self.task.unpack_moves(&carry, self.tallest_m, opening);
                let e = self.enter_move(approach, false, io, |m, io, f, d| {
                    m.fail(Failure::RegraspFailed, format!("{}: {d}", f.name()), io);
                    m.next_unpack_state()
                });
                Self::with_jaws(e)
            }
            StateKind::UnpackDescent => {
                let Some(u) = self.unpack.clone() else {
                    return Entry::Go(self.next_unpack_state());
                };
                let opening = u.entry.grip_width_m
                    + 2.0 * TRAY_JAW_GAPS_M[u.gap.min(TRAY_JAW_GAPS_M.len() - 1)];
                let (_, descent) =
                    self.task
                        .unpack_moves(&carry_of(&u.entry), self.tallest_m, opening);
                self.enter_move(descent, false, io, |m, io, f, d| {
                    m.fail(Failure::RegraspFailed, format!("{}: {d}", f.name()), io);
                    let next = m.next_unpack_state();
                    m.recover(RecoverMove::Up, next)
                })
            }
            StateKind::ToHandover => {
                let Some(carry) = self.in_hand else {
                    return Entry::Go(
                        self.fault_in_entry(
                            io,
                            FaultReason::Task("handover with empty jaws".into()),
                        ),
                    );
                };
                let goal = self
                    .task
                    .to_handover(&self.tcp_now(io), &carry, self.tallest_m);
                self.enter_move(goal, true, io, |m, io, f, d| {
                    m.fault_in_entry(
                        io,
                        FaultReason::Task(format!(
                            "unable to reach the handover ({}: {d})",
                            f.name()
                        )),
                    )
                })
            }
            StateKind::HandoverWait => Entry::Wait(Activity::Pull, Some(t.handover_s)),
            StateKind::LetGo => {
                let w = self.in_hand.map_or(self.task.opening_max_m, |c| c.width_m);
                match self.jaws_to(w + LET_GO_GAP_M, io) {
                    Ok(()) => Entry::Wait(Activity::Jaws, Some(t.jaws_s)),
                    Err(f) => self.gripper_fault(f),
                }
            }
            StateKind::Recover => {
                if let Some(o) = self.recover_open_m.take() {
                    return match self.jaws_to(o, io) {
                        Ok(()) => Entry::Wait(Activity::Jaws, Some(t.jaws_s)),
                        Err(f) => self.gripper_fault(f),
                    };
                }
                let from = self.tcp_now(io);
                // A motion stopped short of its contact (a servo abort in a descent) leaves the
                // fingers within the clearance of the surface without a contact: the way out
                // may start there, like a lift-off.
                let lift_off = self.in_contact || self.near_surface(&from);
                let goal = match self.recover_move {
                    RecoverMove::ToStart => {
                        if self.at_start(io) {
                            self.in_contact = false;
                            return Entry::Go(self.recover_then);
                        }
                        self.task.to_start(&from, self.tallest_m, lift_off)
                    }
                    RecoverMove::Up => {
                        let up = self.task.travel_z(self.tallest_m);
                        if from.translation.z >= up - 1e-3 {
                            self.in_contact = false;
                            return Entry::Go(self.recover_then);
                        }
                        self.task.up(&from, self.tallest_m, lift_off)
                    }
                    RecoverMove::BackOff => {
                        let opening = self.unpack.as_ref().map_or(self.task.opening_max_m, |u| {
                            u.entry.grip_width_m + 2.0 * TRAY_JAW_GAPS_M[0]
                        });
                        self.task.back_off(&from, opening)
                    }
                };
                self.enter_move(goal, false, io, |m, io, f, d| {
                    m.fault_in_entry(
                        io,
                        FaultReason::Task(format!(
                            "unable to plan the recovery move ({}: {d})",
                            f.name()
                        )),
                    )
                })
            }
        }
    }

    fn fault_in_entry(&mut self, _io: &mut Io<'_>, f: FaultReason) -> StateKind {
        tracing::warn!(target: "supervisor::machine", "fault: {f}");
        self.last_error = f.to_string();
        self.fault = Some(f);
        self.acked = false;
        StateKind::Faulted
    }

    /// Sets the recovery move and returns the `recover` state.
    fn recover(&mut self, how: RecoverMove, then: StateKind) -> StateKind {
        self.recover_move = how;
        self.recover_then = then;
        StateKind::Recover
    }

    /// After a failed attempt on the table: back to the start pose, then look again.
    fn after_attempt(&mut self) -> StateKind {
        self.look = Look::default();
        self.recover(RecoverMove::ToStart, StateKind::Look)
    }

    /// Why picking is over, checked before every look.
    fn picking_over(&mut self) -> Option<PickingEnd> {
        if self.unpack_requested {
            return Some(PickingEnd::UnpackRequested);
        }
        if self.ledger.entries().len() >= self.settings.max_objects {
            return Some(PickingEnd::MaxObjects(self.ledger.entries().len()));
        }
        if self.failed_in_a_row >= MAX_FAILED_IN_A_ROW {
            return Some(PickingEnd::FailedInARow(self.failed_in_a_row));
        }
        None
    }

    /// Picking is over: unpack the tray in placement order (or go home if it is empty).
    pub(super) fn begin_unpacking(&mut self) -> StateKind {
        self.phase = RunPhase::Unpacking;
        self.attempt = None;
        self.look = Look::default();
        if self.unpack_queue.is_empty() {
            self.unpack_queue = self.ledger.entries().iter().map(|e| e.id).rev().collect();
        }
        tracing::info!(
            target: "supervisor::machine",
            "picking ended ({}); unpacking {} object(s)",
            self.picking_end.as_ref().map_or("requested".to_string(), ToString::to_string),
            self.unpack_queue.len()
        );
        self.next_unpack_state()
    }

    /// The next tray object to unpack, or home.
    pub(super) fn next_unpack_state(&mut self) -> StateKind {
        self.unpack = None;
        while let Some(id) = self.unpack_queue.pop() {
            if let Some(e) = self.ledger.entries().iter().find(|e| e.id == id).cloned() {
                let row = self.rows.iter().position(|r| r.ledger_id == Some(id));
                self.tallest_m = self.tallest_m.max(e.height_m);
                self.unpack = Some(Unpacking {
                    entry: e,
                    gap: 0,
                    row,
                    returning: false,
                });
                return StateKind::UnpackApproach;
            }
        }
        let left = self.ledger.entries().len();
        self.after_to_start = if left > 0 && self.settings.wait_for_clearing {
            StateKind::WaitCleared
        } else {
            self.run_end = Some(if left == 0 {
                RunEnd::Completed
            } else {
                RunEnd::LeftOnTray(left)
            });
            StateKind::Done
        };
        StateKind::ToStart
    }

    /// The best reachable grasp of the look's plan whose object may still fit: `plan_place`,
    /// or picking ends.
    fn choose_next(&mut self) -> StateKind {
        let Some(plan) = self.look.plan else {
            return StateKind::Look;
        };
        match self
            .task
            .choose(&plan, &self.look.excluded, &self.failed_at)
        {
            Some(choice) => match place_model(&plan, &choice) {
                Ok(model) => {
                    self.look.pending = Some((choice, model));
                    StateKind::PlanPlace
                }
                Err(e) => {
                    self.look.excluded.push(choice.object);
                    tracing::warn!(target: "supervisor::machine", "object {} has no placement model: {e:#}", choice.object);
                    self.choose_next()
                }
            },
            None => {
                self.picking_end = Some(if self.look.excluded.is_empty() {
                    PickingEnd::NothingReachable(plan.n_objects)
                } else {
                    PickingEnd::TrayFull(self.look.excluded.len())
                });
                if self.look.excluded.is_empty() && self.task.choose(&plan, &[], &[]).is_none() {
                    self.counts.failed[Failure::Unreachable.code() as usize] += 1;
                }
                self.begin_unpacking()
            }
        }
    }

    /// Exits: how each state's activity ending leads on.
    pub(super) fn exit(
        &mut self,
        state: StateKind,
        outcome: Outcome,
        io: &mut Io<'_>,
    ) -> StateKind {
        let outcome = if outcome == Outcome::Done && self.is_move_state(state) {
            Outcome::Moved
        } else {
            outcome
        };
        // Rows common to every moving state.
        match &outcome {
            Outcome::MoveFailed(f, d) => {
                let f = *f;
                self.fail(f, d.clone(), io);
                let reason = FaultReason::Servo(format!("{}: {d}", f.name()));
                self.last_error = reason.to_string();
                self.fault = Some(reason);
                self.acked = false;
                return StateKind::Faulted;
            }
            Outcome::TimedOut if self.is_move_state(state) => {
                self.phase_failed();
                let reason = FaultReason::Servo(format!(
                    "{} did not end within its planned duration and slack",
                    state.name()
                ));
                self.last_error = reason.to_string();
                self.fault = Some(reason);
                self.acked = false;
                return StateKind::Stopping;
            }
            Outcome::Contact { z_m, force_n } if state == StateKind::UnpackApproach => {
                // Something taller than the ledger says lies over the slot: as landing high.
                return self.on_unpack_contact(*z_m, *force_n, io);
            }
            Outcome::Contact { z_m, force_n }
                if state == StateKind::Transfer
                    && self.phase == RunPhase::Picking
                    && self.lifting(io) =>
            {
                let (z, f) = (*z_m, *force_n);
                self.fail(
                    Failure::LiftBlocked,
                    format!("the lift met {f:.1} N at z {z:.3} m: the object pivoted in the jaws or snagged"),
                    io,
                );
                self.in_hand = None;
                if self
                    .journal(io, |l| l.removed(0, Removal::Dropped))
                    .is_none()
                {
                    return StateKind::Stopping;
                }
                let open = self
                    .attempt
                    .as_ref()
                    .map_or(self.task.opening_max_m, |a| a.opening_m);
                self.recover_open_m = Some(open);
                self.look = Look::default();
                return self.recover(RecoverMove::ToStart, StateKind::Look);
            }
            Outcome::Contact { z_m, force_n } if !self.is_descent(state) => {
                let (z, f) = (*z_m, *force_n);
                if state == StateKind::Approach {
                    self.fail(
                        Failure::LandedHigh,
                        format!("contact of {f:.1} N at z {z:.3} m on the way over the object"),
                        io,
                    );
                    return self.after_attempt();
                }
                self.phase_failed();
                let reason = FaultReason::UnexpectedContact(format!(
                    "{f:.1} N at z {z:.3} m during {}",
                    state.name()
                ));
                self.last_error = reason.to_string();
                self.fault = Some(reason);
                self.acked = false;
                return StateKind::Faulted;
            }
            _ => {}
        }
        match (state, outcome) {
            (StateKind::Jogging, _) => StateKind::Idle,
            (StateKind::ReferenceGripper, Outcome::Jaws(_)) => StateKind::ToStart,
            (StateKind::ReferenceGripper, _) => {
                self.phase_failed();
                self.fault_in_entry(
                    io,
                    FaultReason::Gripper("the PG70 reference run did not end in time".into()),
                )
            }
            (StateKind::ToStart, Outcome::Moved) => {
                self.in_contact = false;
                self.after_to_start
            }
            (StateKind::Look, Outcome::Frame(seq)) => {
                if self.look.first_seq.is_none() {
                    self.look.first_seq = Some(seq);
                } else {
                    self.look.second_seq = Some(seq);
                }
                StateKind::PlanGrasp
            }
            (StateKind::Look, _) => {
                self.fail(
                    Failure::CameraTimeout,
                    "no camera frame arrived in time",
                    io,
                );
                self.look = Look::default();
                StateKind::Look
            }
            (StateKind::PlanGrasp, Outcome::Grasp(r)) => self.on_grasp_plan(*r, io),
            (StateKind::PlanGrasp, Outcome::Planner(f, d)) => {
                if self.look.second_seq.is_some()
                    && let Some(first) = self.look.first.take()
                {
                    tracing::warn!(target: "supervisor::machine", "the two-frame plan failed ({d}); using the first frame's");
                    self.look.plan = Some(first);
                    return self.choose_next();
                }
                self.fail(f, d, io);
                self.look = Look::default();
                StateKind::Look
            }
            (StateKind::PlanGrasp, _) => {
                self.fail(
                    Failure::PlannerTimeout,
                    "planner/grasp gave no answer in time",
                    io,
                );
                self.look = Look::default();
                StateKind::Look
            }
            (StateKind::StereoShift, Outcome::Moved) => StateKind::Look,
            (StateKind::PlanPlace, Outcome::Place(p)) => self.on_placement(*p, io),
            (StateKind::PlanPlace, Outcome::Planner(f, d)) => {
                self.fail(f, d, io);
                self.look = Look::default();
                StateKind::Look
            }
            (StateKind::PlanPlace, _) => {
                self.fail(
                    Failure::PlannerTimeout,
                    "planner/place gave no answer in time",
                    io,
                );
                self.look = Look::default();
                StateKind::Look
            }
            (StateKind::Approach, Outcome::Moved) => StateKind::GuardedDescent,
            (StateKind::GuardedDescent, Outcome::Contact { z_m, force_n }) => {
                let table_z = self.task.geo.table.translation.z;
                self.in_contact = true;
                if z_m > table_z + LANDED_HIGH_M {
                    self.fail(
                        Failure::LandedHigh,
                        format!(
                            "the guard stopped {:.1} mm above the table ({force_n:.1} N)",
                            (z_m - table_z) * 1e3
                        ),
                        io,
                    );
                    return self.after_attempt();
                }
                StateKind::Grip
            }
            (StateKind::GuardedDescent, Outcome::Moved) => {
                self.in_contact = true;
                self.fail(Failure::NoContact, "no contact in the guarded descent", io);
                self.after_attempt()
            }
            (StateKind::Grip, Outcome::Jaws(e)) => {
                let w = jaws_width(e);
                if let Some(a) = self.attempt.as_mut() {
                    a.grip_width_m = w;
                }
                if w < EMPTY_JAWS_M {
                    self.fail(
                        Failure::Missed,
                        format!("the jaws closed to {:.1} mm: nothing between them", w * 1e3),
                        io,
                    );
                    return self.after_attempt();
                }
                StateKind::Verify
            }
            (
                StateKind::Grip | StateKind::UnpackGrip | StateKind::Release | StateKind::LetGo,
                Outcome::TimedOut,
            ) => {
                self.phase_failed();
                self.fault_in_entry(
                    io,
                    FaultReason::Gripper(format!(
                        "the PG70 reported no end of motion in {}",
                        state.name()
                    )),
                )
            }
            (StateKind::Verify, _) => self.on_verify(io),
            (StateKind::Transfer, Outcome::Moved) => StateKind::PlaceDescent,
            (
                StateKind::Transfer | StateKind::PlaceDescent | StateKind::ToHandover,
                Outcome::JawsEmpty,
            ) => self.on_dropped(state, io),
            (StateKind::PlaceDescent, Outcome::Contact { .. }) => StateKind::Release,
            (StateKind::PlaceDescent, Outcome::Moved) => {
                self.phase_failed();
                self.fault_in_entry(
                    io,
                    FaultReason::Task(
                        "the descent over the slot ended without contact; the object is still held"
                            .into(),
                    ),
                )
            }
            (StateKind::Release, Outcome::Jaws(_)) => self.on_released(io),
            (StateKind::Retreat, Outcome::Moved) => {
                self.in_contact = false;
                self.attempt = None;
                self.look = Look::default();
                StateKind::Look
            }
            (StateKind::UnpackApproach, Outcome::Moved) => StateKind::UnpackDescent,
            (StateKind::UnpackDescent, Outcome::Contact { z_m, force_n }) => {
                self.on_unpack_contact(z_m, force_n, io)
            }
            (StateKind::UnpackDescent, Outcome::Moved) => {
                self.in_contact = true;
                self.fail(
                    Failure::RegraspFailed,
                    "no contact over the tray object: the tray does not match the ledger",
                    io,
                );
                let next = self.next_unpack_state();
                self.recover(RecoverMove::Up, next)
            }
            (StateKind::UnpackGrip, Outcome::Jaws(e)) => self.on_unpack_grip(jaws_width(e), io),
            (StateKind::ToHandover, Outcome::Moved) => {
                self.in_contact = false;
                StateKind::HandoverWait
            }
            (StateKind::HandoverWait, Outcome::Pulled) => StateKind::LetGo,
            (StateKind::HandoverWait, _) => {
                self.fail(
                    Failure::NotTaken,
                    format!(
                        "nobody took the object at the handover within {} s; putting it back",
                        self.settings.timeouts.handover_s
                    ),
                    io,
                );
                if let Some(u) = self.unpack.as_mut() {
                    u.returning = true;
                }
                StateKind::Transfer
            }
            (StateKind::LetGo, Outcome::Jaws(_)) => {
                let Some(u) = self.unpack.clone() else {
                    return self.next_unpack_state();
                };
                if self
                    .journal(io, |l| l.removed(u.entry.id, Removal::HandedOver))
                    .is_none()
                {
                    return StateKind::Stopping;
                }
                self.in_hand = None;
                self.counts.handed_over += 1;
                if let Some(r) = u.row.and_then(|i| self.rows.get_mut(i)) {
                    r.handed_over = true;
                }
                self.next_unpack_state()
            }
            (StateKind::Recover, Outcome::Jaws(_)) => StateKind::Recover,
            (StateKind::Recover, Outcome::Moved) => {
                self.in_contact = false;
                self.recover_then
            }
            (StateKind::Paused, Outcome::AtRest) => {
                self.resume_requested = false;
                self.paused_from.take().unwrap_or(StateKind::Look)
            }
            (StateKind::Stopping, Outcome::AtRest) => StateKind::Faulted,
            (s, o) => {
                self.phase_failed();
                self.fault_in_entry(
                    io,
                    FaultReason::Task(format!("{} ended unexpectedly with {o:?}", s.name())),
                )
            }
        }
    }

    /// Whether the arm is still within its lift-off distance of the table (a transfer's start).
    fn lifting(&self, io: &Io<'_>) -> bool {
        let z = self.tcp_now(io).translation.z;
        z < self.task.geo.table.translation.z + self.task.geo.lift_off_m()
    }

    fn is_move_state(&self, s: StateKind) -> bool {
        matches!(
            s,
            StateKind::ToStart
                | StateKind::StereoShift
                | StateKind::Approach
                | StateKind::GuardedDescent
                | StateKind::Transfer
                | StateKind::PlaceDescent
                | StateKind::Retreat
                | StateKind::UnpackApproach
                | StateKind::UnpackDescent
                | StateKind::ToHandover
                | StateKind::Recover
        )
    }

    fn is_descent(&self, s: StateKind) -> bool {
        matches!(
            s,
            StateKind::GuardedDescent | StateKind::PlaceDescent | StateKind::UnpackDescent
        )
    }

    fn on_unpack_contact(&mut self, z_m: f64, force_n: f64, io: &mut Io<'_>) -> StateKind {
        self.in_contact = true;
        let floor = self.task.geo.tray.translation.z;
        let above = z_m - floor;
        if above <= LANDED_HIGH_M {
            return StateKind::UnpackGrip;
        }
        let tried = self.unpack.as_ref().map_or(0, |u| u.gap);
        if tried + 1 < TRAY_JAW_GAPS_M.len() {
            tracing::info!(
                target: "supervisor::machine",
                "unpack: landed {:.1} mm above the tray floor ({force_n:.1} N); backing off to try narrower",
                above * 1e3
            );
            if let Some(u) = self.unpack.as_mut() {
                u.gap += 1;
            }
            return self.recover(RecoverMove::BackOff, StateKind::UnpackApproach);
        }
        self.fail(
            Failure::RegraspFailed,
            format!(
                "every descent landed on something {:.1} mm above the tray floor",
                above * 1e3
            ),
            io,
        );
        let next = self.next_unpack_state();
        self.recover(RecoverMove::Up, next)
    }

    fn on_grasp_plan(&mut self, r: GraspResponse, io: &mut Io<'_>) -> StateKind {
        let second = self.look.second_seq.is_some();
        io.events.emit(
            event_kind::GRASP_PLAN,
            None,
            self.now_ns,
            r.summary_json(second),
        );
        self.counts.seen = r.n_objects;
        let seen = r
            .objects()
            .iter()
            .map(|o| o.height_m)
            .filter(|h| h.is_finite() && *h < 0.3)
            .fold(0.0, f64::max);
        self.tallest_m = self.tallest_m.max(seen);
        match r.status() {
            Some(GraspStatus::Planned) => {
                if self.settings.stereo && !second {
                    self.look.first = Some(r);
                    return StateKind::StereoShift;
                }
                self.look.plan = Some(r);
                self.choose_next()
            }
            _ if second && self.look.first.is_some() => {
                tracing::warn!(target: "supervisor::machine", "the two-frame plan failed ({}); using the first frame's", r.reason_text());
                self.look.plan = self.look.first.take();
                self.choose_next()
            }
            _ if r.n_objects == 0 => {
                self.picking_end = Some(PickingEnd::TableClear);
                self.begin_unpacking()
            }
            _ => {
                self.fail(Failure::NoGrasp, r.reason_text(), io);
                self.picking_end = Some(PickingEnd::NoGrasp(r.reason_text()));
                self.begin_unpacking()
            }
        }
    }

    fn on_placement(&mut self, p: PlaceResponse, io: &mut Io<'_>) -> StateKind {
        let Some((choice, model)) = self.look.pending.take() else {
            return StateKind::Look;
        };
        io.events.emit(
            event_kind::PLACEMENT,
            None,
            self.now_ns,
            serde_json::json!({
                "status": format!("{:?}", p.status()),
                "slot_m": [p.x_m, p.y_m, p.w_m, p.h_m],
                "rotated": p.rotated != 0,
                "reason": p.reason_text(),
                "object": choice.object,
            }),
        );
        if p.status() != Some(PlaceStatus::Placed) {
            tracing::info!(
                target: "supervisor::machine",
                "object {} fits nowhere on the tray ({})",
                choice.object,
                p.reason_text()
            );
            self.look.excluded.push(choice.object);
            if self.settings.skip_unfit {
                return self.choose_next();
            }
            self.picking_end = Some(PickingEnd::TrayFull(self.look.excluded.len()));
            return self.begin_unpacking();
        }
        let plan = self.look.plan.unwrap_or_default();
        let row = self.rows.len();
        let mut r = ObjectRow::from_plans(
            row,
            &plan,
            &choice.candidate,
            choice.rank,
            &p,
            model.height_m,
        );
        r.overlay = format!("overlays/grasp-{}.png", plan.request_id);
        self.rows.push(r);
        if self.tray_plan.is_none() {
            self.tray_plan = TrayPlan::from_answer(row, &p, self.ledger.entries());
        }
        let object = plan.objects().get(choice.object).copied();
        let model_box_table_m = object
            .map(|o| o.box_table_m)
            .filter(|b| b.iter().all(|v| v.is_finite()));
        let thumbnail_png = object.and_then(|o| io.camera.thumbnail_png(plan.frame_seq, o.box_px));
        self.attempt = Some(Attempt {
            row,
            choice,
            model,
            placement: p,
            opening_m: self.task.table_opening(&choice.candidate),
            grip_width_m: 0.0,
            model_box_table_m,
            thumbnail_png,
            thumbnail: None,
        });
        StateKind::Approach
    }

    fn on_verify(&mut self, io: &mut Io<'_>) -> StateKind {
        let Some(a) = self.attempt.clone() else {
            return StateKind::Look;
        };
        if a.grip_width_m.is_nan() || a.grip_width_m < EMPTY_JAWS_M {
            self.fail(
                Failure::Missed,
                format!("the jaws hold nothing ({:.1} mm)", a.grip_width_m * 1e3),
                io,
            );
            return self.after_attempt();
        }
        let yaw = jaw_yaw(&a.choice.pose);
        let place_pose = self.task.slot_pose(&a.placement.place_pose, yaw);
        let carry = Carry {
            place_pose,
            width_m: a.grip_width_m,
            length_m: a.model.length_m,
            height_m: a.model.height_m,
        };
        let mut a = a;
        if let Some(png) = a.thumbnail_png.take() {
            // kept before the record that names it; without it the object goes on, unpictured
            let name = format!("object-{}-{}.png", self.run, self.now_ns);
            match self.ledger.keep_thumbnail(&name, &png) {
                Ok(()) => a.thumbnail = Some(name),
                Err(e) => {
                    tracing::warn!(target: "supervisor::machine", "no thumbnail for this object: {e}")
                }
            }
            self.attempt = Some(a.clone());
        }
        let entry = self.entry_of(&a, &carry);
        if self.journal(io, |l| l.in_hand(entry)).is_none() {
            return StateKind::Stopping;
        }
        if let Some(r) = self.rows.get_mut(a.row) {
            r.grip_width_m = a.grip_width_m;
        }
        self.counts.grasped += 1;
        self.in_hand = Some(carry);
        StateKind::Transfer
    }

    fn entry_of(&self, a: &Attempt, carry: &Carry) -> LedgerEntry {
        LedgerEntry {
            id: 0,
            x_m: a.placement.x_m,
            y_m: a.placement.y_m,
            w_m: a.placement.w_m,
            h_m: a.placement.h_m,
            grip_axis: a.placement.grip_axis,
            height_m: a.model.height_m,
            grip_width_m: carry.width_m,
            place_pose: pose_to7(&carry.place_pose),
            picked_at_m: [a.choice.candidate.x_m, a.choice.candidate.y_m],
            robot_time_s: self.run_time_s(),
            model_box_table_m: a.model_box_table_m,
            thumbnail: a.thumbnail.clone(),
        }
    }

    fn on_dropped(&mut self, state: StateKind, io: &mut Io<'_>) -> StateKind {
        self.in_hand = None;
        self.fail(
            Failure::Dropped,
            format!(
                "the jaws closed during {}: the object slipped out",
                state.name()
            ),
            io,
        );
        // The jaws are empty: a tray object has left the tray, a new one never reached it (id 0).
        let id = match (self.phase, &self.unpack) {
            (RunPhase::Unpacking, Some(u)) => u.entry.id,
            _ => 0,
        };
        if self
            .journal(io, |l| l.removed(id, Removal::Dropped))
            .is_none()
        {
            return StateKind::Stopping;
        }
        if self.phase == RunPhase::Unpacking {
            let next = self.next_unpack_state();
            return self.recover(RecoverMove::Up, next);
        }
        self.after_attempt()
    }

    fn on_released(&mut self, io: &mut Io<'_>) -> StateKind {
        self.in_contact = true;
        if self.phase == RunPhase::Unpacking {
            // Not taken at the handover: back in its slot under its own id.
            let Some(u) = self.unpack.clone() else {
                return self.next_unpack_state();
            };
            let mut e = u.entry.clone();
            e.robot_time_s = self.run_time_s();
            if self.journal(io, |l| l.placed(e)).is_none() {
                return StateKind::Stopping;
            }
            self.in_hand = None;
            let next = self.next_unpack_state();
            return self.recover(RecoverMove::Up, next);
        }
        if let Some(mut e) = self.resume_entry.take() {
            // Placed by the recovery after a restart: the slot the ledger planned for it.
            e.robot_time_s = self.run_time_s();
            if let Some(c) = self.in_hand {
                e.grip_width_m = c.width_m;
            }
            if self.journal(io, |l| l.placed(e)).is_none() {
                return StateKind::Stopping;
            }
            self.in_hand = None;
            self.counts.placed += 1;
            return StateKind::Retreat;
        }
        let Some(a) = self.attempt.clone() else {
            return StateKind::Retreat;
        };
        let Some(carry) = self.in_hand else {
            return StateKind::Retreat;
        };
        let mut entry = self.entry_of(&a, &carry);
        entry.robot_time_s = self.run_time_s();
        let Some(id) = self.journal(io, |l| l.placed(entry)) else {
            return StateKind::Stopping;
        };
        self.in_hand = None;
        self.counts.placed += 1;
        self.failed_in_a_row = 0;
        if let Some(r) = self.rows.get_mut(a.row) {
            r.ledger_id = Some(id);
            r.outcome = AttemptOutcome::Placed;
        }
        StateKind::Retreat
    }

    fn on_unpack_grip(&mut self, w: f64, io: &mut Io<'_>) -> StateKind {
        let Some(u) = self.unpack.clone() else {
            return self.next_unpack_state();
        };
        self.jaw_opening_m = w;
        if w < EMPTY_JAWS_M {
            self.fail(
                Failure::RegraspFailed,
                format!("the jaws closed on nothing at tray object {} (the tray does not match the ledger)", u.entry.id),
                io,
            );
            let next = self.next_unpack_state();
            return self.recover(RecoverMove::Up, next);
        }
        let mut e = u.entry.clone();
        e.grip_width_m = w;
        e.robot_time_s = self.run_time_s();
        if self.journal(io, |l| l.in_hand(e.clone())).is_none() {
            return StateKind::Stopping;
        }
        self.counts.grasped += 1;
        self.in_hand = Some(Carry {
            width_m: w,
            ..carry_of(&e)
        });
        StateKind::ToHandover
    }
}

/// Drops the first `n` waypoints of a move (a resume: they are behind the arm), keeping at
/// least the last, with their labels and the guarded segment's index.
fn trim_waypoints(m: &mut SequenceMove, n: usize) {
    let r = &mut m.request;
    let n = n.min(r.waypoints.len().saturating_sub(1));
    if n == 0 {
        return;
    }
    r.waypoints.drain(..n);
    r.labels.drain(..n.min(r.labels.len()));
    let t = n.min(m.thesis_moves.len());
    m.thesis_moves.drain(..t);
    if let Some(g) = r.guarded_from.as_mut() {
        *g = g.saturating_sub(n);
    }
    // Resumed mid-air: the move no longer starts in contact.
    r.lift_off_m = 0.0;
}

fn jaws_width(e: JawsEnd) -> f64 {
    match e {
        JawsEnd::Reached(w) | JawsEnd::Blocked(w) => w,
    }
}

/// The carry of a tray object (where it lies, how it was held).
pub(super) fn carry_of(e: &LedgerEntry) -> Carry {
    Carry {
        place_pose: super::super::task::pose7(&e.place_pose),
        width_m: e.grip_width_m,
        length_m: e.w_m.max(e.h_m),
        height_m: e.height_m,
    }
}
