//! The machine's driver: one step per robot cycle (poll the activity, take the exit, enter the
//! next state), operator commands, pause/resume/stop, and the run's bookkeeping (phases,
//! samples, failures, events, the report record).

use super::*;

impl Machine {
    /// One step: reads the newest robot state, polls the current activity and, when it ended,
    /// takes the state's exit. Call once per robot cycle, after the motion port's tick.
    pub fn step(&mut self, io: &mut Io<'_>) {
        let Some(st) = io.motion.state() else {
            return;
        };
        self.now_ns = st.robot_time_ns;
        if self.stats_base.is_none() && self.phase != RunPhase::Idle {
            self.stats_base = Some((st.stats.commands_rejected, st.stats.speed_override_cycles));
        }
        self.last_stats = (st.stats.commands_rejected, st.stats.speed_override_cycles);
        if matches!(
            self.activity,
            Activity::Move(_) | Activity::MoveAndJaws { .. } | Activity::Rest | Activity::Resume
        ) {
            self.record_sample(&st);
        }
        let outcome = match self.poll_activity(io, &st) {
            Ok(Some(o)) => o,
            Ok(None) => match self.deadline_ns {
                Some(d) if self.now_ns >= d => {
                    if self.is_moving_activity() {
                        // A move that never ends: stop it, then fault.
                        let _ = io.motion.hold();
                        io.motion.forget();
                    }
                    Outcome::TimedOut
                }
                _ => return,
            },
            Err(fault) => {
                let next = self.fault_now(fault, io);
                self.go(next, io);
                return;
            }
        };
        let next = self.exit(self.state, outcome, io);
        self.go(next, io);
    }

    fn is_moving_activity(&self) -> bool {
        matches!(
            self.activity,
            Activity::Move(_) | Activity::MoveAndJaws { .. }
        )
    }

    fn record_sample(&mut self, st: &RobotState) {
        if !st.q_msr_rad.iter().all(|v| v.is_finite()) {
            return;
        }
        let t_s = st.robot_time_ns.saturating_sub(self.t0_ns) as f64 * 1e-9;
        if self.samples.last().is_some_and(|s| s.t_s >= t_s) {
            return;
        }
        let tcp = self.task.tcp(&st.q_msr_rad).translation.vector;
        self.samples.push(Sample {
            t_s,
            q: st.q_msr_rad,
            qd: st.qd_cmd_radps,
            tcp: tcp.into(),
            tcp_speed_mps: st.tcp_speed_mps,
        });
    }

    /// Polls the activity; `Ok(Some)` when it ended, `Err` when a port failed.
    fn poll_activity(
        &mut self,
        io: &mut Io<'_>,
        st: &RobotState,
    ) -> Result<Option<Outcome>, FaultReason> {
        if matches!(self.activity, Activity::Jog) {
            return self.poll_jog(io, st);
        }
        let now = self.now_ns;
        let gripper_err = |e: super::super::ports::PortError| FaultReason::Gripper(e.0);
        match &mut self.activity {
            Activity::Instant => Ok(Some(Outcome::Done)),
            Activity::Operator => Ok(None),
            Activity::Rest => Ok((!st.is_moving()).then_some(Outcome::AtRest)),
            Activity::Resume => {
                Ok((self.resume_requested && !st.is_moving()).then_some(Outcome::AtRest))
            }
            Activity::Jog => Ok(None),
            Activity::Frame { after_ns } => {
                let after = *after_ns;
                Ok(io
                    .camera
                    .frame_since(after)
                    .map_err(|e| FaultReason::Port(e.0))?
                    .map(Outcome::Frame))
            }
            Activity::Grasp => Ok(io.planner.poll_grasp(now).map(|r| match r {
                Ok(r) if r.status() == Some(GraspStatus::FrameGone) => {
                    Outcome::Planner(Failure::FrameGone, r.reason_text())
                }
                Ok(r) => Outcome::Grasp(Box::new(r)),
                Err(f) => planner_outcome(f),
            })),
            Activity::Place => Ok(io.planner.poll_place(now).map(|r| match r {
                Ok(r) => Outcome::Place(Box::new(r)),
                Err(f) => planner_outcome(f),
            })),
            Activity::Jaws => Ok(io.gripper.poll_end().map_err(gripper_err)?.map(|e| {
                self.jaw_opening_m = jaw_width(e);
                Outcome::Jaws(e)
            })),
            Activity::Pull => {
                let tool_z = self.task.tcp(&st.q_msr_rad).rotation * nalgebra::Vector3::z();
                let pull = nalgebra::Vector3::from(st.ext_force_base_n).dot(&tool_z);
                Ok((pull > PULL_THRESHOLD_N).then_some(Outcome::Pulled))
            }
            Activity::Move(mv) => poll_move(mv, io, now),
            Activity::MoveAndJaws { mv, moved, jaws } => {
                if moved.is_none()
                    && let Some(o) = poll_move(mv, io, now)?
                {
                    *moved = Some(Box::new(o));
                }
                if jaws.is_none()
                    && let Some(e) = io.gripper.poll_end().map_err(gripper_err)?
                {
                    self.jaw_opening_m = jaw_width(e);
                    *jaws = Some(e);
                }
                match (moved.as_deref(), jaws) {
                    // A failed or contacted move ends the state at once (the jaws finish on their own).
                    (Some(o), _) if *o != Outcome::Moved => Ok(Some(o.clone())),
                    (Some(_), Some(_)) => Ok(Some(Outcome::Moved)),
                    _ => Ok(None),
                }
            }
        }
    }

    /// Enters `next` (and whatever it passes straight on to).
    pub(super) fn go(&mut self, mut next: StateKind, io: &mut Io<'_>) {
        if self.state == StateKind::Jogging && next != StateKind::Jogging {
            self.end_jogging(io);
        }
        for _ in 0..64 {
            self.close_phase(true);
            let from = self.state;
            self.state = next;
            self.deadline_ns = None;
            if from != next || !matches!(next, StateKind::Look) {
                io.events.emit(
                    event_kind::STATE,
                    self.current_object(),
                    self.now_ns,
                    serde_json::json!({"from": from.name(), "to": next.name(), "phase": self.describe()}),
                );
            }
            tracing::info!(
                target: "supervisor::machine",
                "[{:8.3} s] {} -> {}",
                self.run_time_s(),
                from.name(),
                next.name()
            );
            match self.enter(next, io) {
                Entry::Wait(activity, timeout_s) => {
                    self.activity = activity;
                    self.deadline_ns = timeout_s.map(|t| self.now_ns + (t.max(0.0) * 1e9) as u64);
                    self.open_phase = Some(OpenPhase {
                        kind: next,
                        object: self.current_object(),
                        start_ns: self.now_ns,
                        wall: Instant::now(),
                    });
                    return;
                }
                Entry::Go(k) => next = k,
            }
        }
        // A loop of states that pass straight on: stop where we are.
        let _ = self.fault_now(
            FaultReason::Task(format!(
                "the state machine did not settle after entering {}",
                next.name()
            )),
            io,
        );
        self.state = StateKind::Stopping;
        self.activity = Activity::Rest;
    }

    /// Robot time since the run started, s.
    pub fn run_time_s(&self) -> f64 {
        self.now_ns.saturating_sub(self.t0_ns) as f64 * 1e-9
    }

    fn close_phase(&mut self, ok: bool) {
        if let Some(p) = self.open_phase.take() {
            if p.kind.is_resting() && p.kind != StateKind::Paused && p.kind != StateKind::Stopping {
                return;
            }
            let t = |ns: u64| ns.saturating_sub(self.t0_ns) as f64 * 1e-9;
            self.phases.push(Phase {
                name: p.kind.name().to_string(),
                kind: p.kind.phase_kind(),
                object: p.object,
                start_s: t(p.start_ns),
                end_s: t(self.now_ns),
                wall_ms: p.wall.elapsed().as_secs_f64() * 1e3,
                ok,
            });
        }
    }

    /// Marks the open phase failed (its state's exit was a failure).
    pub(super) fn phase_failed(&mut self) {
        self.close_phase(false);
    }

    /// Faults now: a smooth stop (the jaws stopped too); returns `stopping`, which becomes
    /// `faulted` once the arm is at rest.
    pub(super) fn fault_now(&mut self, reason: FaultReason, io: &mut Io<'_>) -> StateKind {
        tracing::warn!(target: "supervisor::machine", "fault in {}: {reason}", self.state.name());
        self.halt(io, true);
        self.last_error = reason.to_string();
        self.fault = Some(reason);
        self.acked = false;
        StateKind::Stopping
    }

    /// Smooth stop of everything that moves: `latch` = robot/stop Stop, else Hold.
    pub(super) fn halt(&mut self, io: &mut Io<'_>, latch: bool) {
        let r = if latch {
            io.motion.stop()
        } else {
            io.motion.hold()
        };
        if let Err(e) = r {
            tracing::error!(target: "supervisor::machine", "unable to stop the arm on robot/stop since {e}");
        }
        io.motion.forget();
        if matches!(self.activity, Activity::Jaws | Activity::MoveAndJaws { .. })
            && let Err(e) = io.gripper.stop()
        {
            tracing::error!(target: "supervisor::machine", "unable to stop the jaws since {e}");
        }
    }

    /// Records a failure of the current attempt (or tray object): counts, the row, the event.
    pub(super) fn fail(&mut self, f: Failure, detail: impl Into<String>, io: &mut Io<'_>) {
        let detail = detail.into();
        tracing::warn!(target: "supervisor::machine", "{}: {detail}", f.name());
        self.counts.failed[f.code() as usize] += 1;
        self.last_error = format!("{}: {detail}", f.name());
        let row = self.current_object();
        if let Some(r) = row.and_then(|i| self.rows.get_mut(i)) {
            if self.phase == RunPhase::Unpacking {
                r.unpack_failure = Some(f);
            } else {
                r.outcome = AttemptOutcome::Failed(f);
            }
            r.detail = detail.clone();
        }
        if self.phase == RunPhase::Picking {
            self.failed_in_a_row += 1;
            if let Some(a) = &self.attempt
                && matches!(
                    f,
                    Failure::Missed
                        | Failure::LandedHigh
                        | Failure::NoContact
                        | Failure::NotPlannable
                        | Failure::Dropped
                        | Failure::LiftBlocked
                )
            {
                self.failed_at
                    .push([a.choice.candidate.x_m, a.choice.candidate.y_m]);
            }
        }
        io.events.emit(
            event_kind::OUTCOME,
            row,
            self.now_ns,
            serde_json::json!({"outcome": f.name(), "detail": detail, "state": self.state.name()}),
        );
        self.phase_failed();
    }

    /// Journals a ledger record through `write`; a failure faults the machine (the tray is no
    /// longer known, so nothing may move until an operator looks): `None`, and the caller goes
    /// to `stopping`.
    pub(super) fn journal<T>(
        &mut self,
        io: &mut Io<'_>,
        write: impl FnOnce(&mut Ledger) -> Result<T, super::super::ledger::LedgerError>,
    ) -> Option<T> {
        match write(&mut self.ledger) {
            Ok(v) => {
                if let Some(r) = &self.ledger.replay().last {
                    io.events.emit(
                        event_kind::LEDGER,
                        self.current_object(),
                        self.now_ns,
                        serde_json::to_value(r).unwrap_or_default(),
                    );
                }
                Some(v)
            }
            Err(e) => {
                self.counts.failed[Failure::LedgerError.code() as usize] += 1;
                let _ = self.fault_now(FaultReason::Ledger(e.to_string()), io);
                None
            }
        }
    }

    /// Takes an operator command: `Ok(what it did)` or `Err(why refused)`.
    pub fn command(
        &mut self,
        kind: OperatorCommandKind,
        arg: u64,
        io: &mut Io<'_>,
    ) -> Result<String, String> {
        if let Some(st) = io.motion.state() {
            self.now_ns = self.now_ns.max(st.robot_time_ns);
        }
        let r = self.take_command(kind, arg, io);
        io.events.emit(
            event_kind::COMMAND,
            self.current_object(),
            self.now_ns,
            serde_json::json!({
                "command": kind.name(),
                "arg": arg,
                "accepted": r.is_ok(),
                "reason": match &r { Ok(s) | Err(s) => s.clone() },
                "state": self.state.name(),
            }),
        );
        r
    }

    fn take_command(
        &mut self,
        kind: OperatorCommandKind,
        arg: u64,
        io: &mut Io<'_>,
    ) -> Result<String, String> {
        use OperatorCommandKind as K;
        match kind {
            K::Jog => self.jog_command(arg, io),
            K::Stop => {
                let was = self.state;
                self.halt(io, true);
                self.fault = Some(FaultReason::OperatorStop);
                self.acked = false;
                self.paused_from = None;
                self.last_error = FaultReason::OperatorStop.to_string();
                if was != StateKind::Stopping {
                    self.go(StateKind::Stopping, io);
                }
                Ok(format!("stopping (was {})", was.name()))
            }
            K::Pause => {
                if self.state.is_resting() {
                    return Err(format!(
                        "nothing to pause: the supervisor is {}",
                        self.state.name()
                    ));
                }
                self.resume_trim = self.passed_waypoints();
                self.halt(io, false);
                self.paused_from = Some(self.state);
                self.resume_requested = false;
                let from = self.state;
                self.go(StateKind::Paused, io);
                Ok(format!("paused in {}", from.name()))
            }
            K::Resume => {
                if self.state != StateKind::Paused {
                    return Err(format!(
                        "not paused: the supervisor is {}",
                        self.state.name()
                    ));
                }
                self.resume_requested = true;
                Ok(format!(
                    "resuming {} once the arm is at rest",
                    self.paused_from.map_or("?", StateKind::name)
                ))
            }
            K::Ack => {
                let servo_faults = io.motion.state().map_or(0, |s| s.faults);
                if self.state != StateKind::Faulted && servo_faults == 0 {
                    return Err(format!(
                        "nothing to acknowledge: the supervisor is {}",
                        self.state.name()
                    ));
                }
                io.motion
                    .ack_faults()
                    .map_err(|e| format!("unable to acknowledge at the servo since {e}"))?;
                if self.state == StateKind::Faulted {
                    self.acked = true;
                }
                Ok("acknowledged; start to continue".to_string())
            }
            K::Start => match self.state {
                // jogging at rest ends with a start (a jog tool that died leaves no trap)
                StateKind::Jogging if self.jog.stepping => {
                    Err("jogging: release the jog key (or quit the jog) first".to_string())
                }
                StateKind::Idle | StateKind::Done | StateKind::Jogging => {
                    self.begin_run();
                    self.phase = RunPhase::Picking;
                    self.after_to_start = StateKind::Look;
                    self.go(StateKind::ReferenceGripper, io);
                    Ok(format!("run {} started", self.run))
                }
                StateKind::Faulted if self.acked => {
                    self.fault = None;
                    self.acked = false;
                    if self.phase == RunPhase::Idle {
                        self.begin_run();
                        self.phase = RunPhase::Picking;
                    }
                    self.plan_recovery_after_stop();
                    self.go(StateKind::Recover, io);
                    Ok("recovering, then continuing the run".to_string())
                }
                StateKind::Faulted => Err("faulted: ack first, then start".to_string()),
                StateKind::Paused => Err("paused: resume continues".to_string()),
                s => Err(format!("already running ({})", s.name())),
            },
            K::Unpack => {
                if self.phase == RunPhase::Unpacking && arg != 0 {
                    // "that one, please": the chosen tray object is the next one handed over
                    if self.unpack.as_ref().is_some_and(|u| u.entry.id == arg) {
                        return Ok(format!("object {arg} is the one being handed over"));
                    }
                    if !self.ledger.entries().iter().any(|e| e.id == arg) {
                        return Err(format!("no object {arg} on the tray"));
                    }
                    self.unpack_queue.retain(|id| *id != arg);
                    // the queue is taken from its end
                    self.unpack_queue.push(arg);
                    return Ok(format!("object {arg} is handed over next"));
                }
                if self.phase == RunPhase::Picking && !self.state.is_resting() {
                    self.unpack_requested = true;
                    return Ok("unpacking after the current object".to_string());
                }
                if self.ledger.entries().is_empty() {
                    return Err("the tray is empty".to_string());
                }
                if arg != 0 && !self.ledger.entries().iter().any(|e| e.id == arg) {
                    return Err(format!("no object {arg} on the tray"));
                }
                let jogging_at_rest = self.state == StateKind::Jogging && !self.jog.stepping;
                match self.state {
                    StateKind::Idle | StateKind::Done | StateKind::WaitCleared => {
                        self.begin_run();
                        self.unpack_only(arg);
                        let next = self.begin_unpacking();
                        self.go(next, io);
                        Ok("unpacking".to_string())
                    }
                    StateKind::Jogging if jogging_at_rest => {
                        self.begin_run();
                        self.unpack_only(arg);
                        let next = self.begin_unpacking();
                        self.go(next, io);
                        Ok("unpacking".to_string())
                    }
                    s => Err(format!("unable to unpack while {}", s.name())),
                }
            }
            K::ConfirmCleared => {
                if !matches!(
                    self.state,
                    StateKind::WaitCleared | StateKind::Idle | StateKind::Done
                ) {
                    return Err(format!(
                        "the arm is working ({}); stop or wait first",
                        self.state.name()
                    ));
                }
                let ids: Vec<u64> = self.ledger.entries().iter().map(|e| e.id).collect();
                if ids.is_empty() {
                    return Err("the ledger lists nothing on the tray".to_string());
                }
                for id in &ids {
                    if self
                        .journal(io, |l| l.removed(*id, Removal::Cleared))
                        .is_none()
                    {
                        self.go(StateKind::Stopping, io);
                        return Err("unable to journal the clearing; see the fault".to_string());
                    }
                }
                if self.state == StateKind::WaitCleared {
                    self.run_end = Some(RunEnd::Completed);
                    self.go(StateKind::Done, io);
                }
                Ok(format!("{} object(s) cleared from the ledger", ids.len()))
            }
        }
    }

    /// Ends the run at once (SIGTERM in `run` mode): a latched smooth stop.
    pub fn signal_stop(&mut self, io: &mut Io<'_>) {
        if self.state == StateKind::Stopping || self.state == StateKind::Faulted {
            return;
        }
        self.halt(io, true);
        self.fault = Some(FaultReason::Signal);
        self.last_error = FaultReason::Signal.to_string();
        self.go(StateKind::Stopping, io);
    }

    /// Attaches to the cell as the ledger and the jaws say it is: idle, or — when the ledger's last
    /// records show work an earlier supervisor left (an object in the jaws, a pick under way,
    /// objects on the tray) — `faulted(restarted)`, waiting for `ack` then `start`. An object
    /// the ledger has in the jaws stays in hand only if the jaws hold something now; otherwise
    /// it is journalled as dropped.
    pub fn attach(&mut self, io: &mut Io<'_>) {
        if let Some(st) = io.motion.state() {
            self.now_ns = st.robot_time_ns;
        }
        let replay = self.ledger.replay().clone();
        let unfinished = replay.in_hand.is_some()
            || matches!(
                replay.last,
                Some(crate::app::ledger::Record::Picking { .. })
            )
            || !replay.on_tray.is_empty();
        if !unfinished {
            return;
        }
        let jaws = io.gripper.read();
        if let Ok(r) = &jaws {
            self.jaw_opening_m = r.opening_m;
        }
        let holding = jaws
            .as_ref()
            .is_ok_and(|r| r.opening_m.is_finite() && r.opening_m >= EMPTY_JAWS_M);
        self.begin_run();
        self.phase = match &replay.last {
            Some(crate::app::ledger::Record::Removed { .. }) => RunPhase::Unpacking,
            Some(crate::app::ledger::Record::InHand { entry }) if entry.id != 0 => {
                RunPhase::Unpacking
            }
            _ => RunPhase::Picking,
        };
        if let Some(e) = replay.in_hand.clone() {
            if holding {
                let width = jaws.as_ref().map_or(e.grip_width_m, |r| r.opening_m);
                self.in_hand = Some(Carry {
                    width_m: width,
                    ..states::carry_of(&e)
                });
                if e.id != 0 {
                    self.unpack = Some(Unpacking {
                        entry: e.clone(),
                        gap: 0,
                        row: None,
                        returning: false,
                    });
                    self.phase = RunPhase::Unpacking;
                } else {
                    self.resume_entry = Some(e);
                }
            } else if self
                .journal(io, |l| l.removed(e.id, Removal::Dropped))
                .is_none()
            {
                return;
            }
        }
        let what = replay
            .last
            .as_ref()
            .map_or_else(String::new, |r| r.describe());
        let reason = FaultReason::Restarted(format!(
            "{what}; {} object(s) on the tray; the jaws {}",
            self.ledger.entries().len(),
            match (&jaws, holding) {
                (Ok(r), true) => format!("hold something {:.1} mm wide", r.opening_m * 1e3),
                (Ok(_), false) => "are empty".to_string(),
                (Err(e), _) => format!("could not be read ({e})"),
            }
        ));
        tracing::warn!(target: "supervisor::machine", "{reason}: ack, then start");
        self.last_error = reason.to_string();
        self.fault = Some(reason);
        self.acked = false;
        self.state = StateKind::Faulted;
        self.activity = Activity::Operator;
    }

    /// Whether the machine needs robot time cycle by cycle (it moves or waits for a motion, a
    /// frame, a planner, the jaws or the person); false while it waits for an operator.
    pub fn wants_ticks(&self) -> bool {
        !matches!(
            self.state,
            StateKind::Idle
                | StateKind::Done
                | StateKind::Faulted
                | StateKind::WaitCleared
                | StateKind::Paused
        )
    }

    /// The process watchdog saw no fresh robot state for `waited` of wall time while working:
    /// the servo or the controller is gone.
    pub fn lost_robot_state(&mut self, io: &mut Io<'_>, waited: std::time::Duration) {
        if !self.wants_ticks() || self.state == StateKind::Stopping {
            return;
        }
        let next = self.fault_now(
            FaultReason::Port(format!(
                "no fresh robot/state for {:.0} s of wall time during {} (fri-servo or the KRC is gone)",
                waited.as_secs_f64(),
                self.state.name()
            )),
            io,
        );
        self.go(next, io);
    }

    /// Ends the current run as it stands (a fault or a signal ended it) and returns its record.
    pub fn finish_run(&mut self) -> Option<RunRecord> {
        if self.run == 0 || self.run_end.is_some() && !self.report_due {
            return None;
        }
        self.close_phase(false);
        self.run_end = Some(match &self.fault {
            Some(f) => RunEnd::Faulted(f.clone()),
            None => RunEnd::LeftOnTray(self.ledger.entries().len()),
        });
        self.report_due = true;
        self.take_report()
    }

    /// Whether the arm holds still and the machine waits for an operator.
    pub fn at_rest(&self, io: &Io<'_>) -> bool {
        matches!(
            self.state,
            StateKind::Idle | StateKind::Done | StateKind::Faulted | StateKind::WaitCleared
        ) && io.motion.state().is_none_or(|s| !s.is_moving())
    }

    /// Waypoints of the running move already behind the arm (for a resume).
    fn passed_waypoints(&self) -> usize {
        let mv = match &self.activity {
            Activity::Move(mv) => mv,
            Activity::MoveAndJaws { mv, .. } => mv,
            _ => return 0,
        };
        // waypoint_t[0] is the start; request waypoint k sits at waypoint_t[k + 1].
        mv.planned
            .waypoint_t
            .iter()
            .skip(1)
            .take_while(|t| **t <= mv.t_s + 1e-9)
            .count()
    }

    fn begin_run(&mut self) {
        self.run += 1;
        self.t0_ns = self.now_ns;
        self.rows.clear();
        self.tray_plan = None;
        self.phases.clear();
        self.samples.clear();
        self.look = Look::default();
        self.attempt = None;
        self.unpack = None;
        self.unpack_queue.clear();
        self.unpack_requested = false;
        self.failed_at.clear();
        self.failed_in_a_row = 0;
        self.picking_end = None;
        self.run_end = None;
        self.counts = Counts::default();
        self.last_error.clear();
        self.stats_base = None;
        self.tallest_m = self
            .ledger
            .entries()
            .iter()
            .map(|e| e.height_m)
            .fold(0.0, f64::max);
    }

    fn unpack_only(&mut self, id: u64) {
        self.unpack_queue = if id == 0 {
            self.ledger.entries().iter().map(|e| e.id).rev().collect()
        } else {
            vec![id]
        };
    }

    /// After `ack` and `start`: what the recovery move is and where the run goes on.
    fn plan_recovery_after_stop(&mut self) {
        let holding = self.in_hand.is_some();
        match (self.phase, holding) {
            (RunPhase::Picking, true) => {
                // Put it in its slot: the placement was planned for it.
                self.recover_move = RecoverMove::Up;
                self.recover_then = StateKind::Transfer;
            }
            (RunPhase::Unpacking, true) => {
                self.recover_move = RecoverMove::Up;
                self.recover_then = StateKind::ToHandover;
            }
            (RunPhase::Unpacking, false) => {
                self.recover_move = RecoverMove::Up;
                self.recover_then = if self.unpack.is_some() {
                    StateKind::UnpackApproach
                } else {
                    self.next_unpack_state()
                };
            }
            _ => {
                self.recover_move = RecoverMove::ToStart;
                self.recover_then = StateKind::Look;
                self.attempt = None;
            }
        }
    }

    /// The record of the run for its report (once, when the run ended).
    pub fn take_report(&mut self) -> Option<RunRecord> {
        if !self.report_due {
            return None;
        }
        self.report_due = false;
        let (r0, o0) = self.stats_base.unwrap_or(self.last_stats);
        Some(RunRecord {
            run: self.run,
            rows: self.rows.clone(),
            phases: self.phases.clone(),
            samples: std::mem::take(&mut self.samples),
            picking_end: self.picking_end.clone(),
            end: self.run_end.clone().unwrap_or(RunEnd::Completed),
            total_robot_s: self.run_time_s(),
            servo_rejections: self.last_stats.0.saturating_sub(r0),
            speed_overrides: self.last_stats.1.saturating_sub(o0),
            left_on_tray: self.ledger.entries().len(),
            placed_history: self.ledger.replay().placed_history.clone(),
            tray_plan: self.tray_plan.clone(),
        })
    }
}

fn jaw_width(e: JawsEnd) -> f64 {
    match e {
        JawsEnd::Reached(w) | JawsEnd::Blocked(w) => w,
    }
}

fn planner_outcome(f: PlannerFailure) -> Outcome {
    match f {
        PlannerFailure::Timeout => {
            Outcome::Planner(Failure::PlannerTimeout, "no answer in time".into())
        }
        PlannerFailure::FrameGone => Outcome::Planner(
            Failure::FrameGone,
            "the planner no longer holds the frame".into(),
        ),
        PlannerFailure::Transport(e) => Outcome::Planner(Failure::PlannerTimeout, e),
    }
}

/// Polls a move: its progress, and (when carrying) the jaws.
fn poll_move(mv: &mut MoveRun, io: &mut Io<'_>, now: u64) -> Result<Option<Outcome>, FaultReason> {
    if mv.watch_jaws && !mv.dropped {
        // Never wait for the PG70 while the arm moves: ask, and look at the answer when it came.
        if now >= mv.next_jaw_check_ns {
            mv.next_jaw_check_ns = now + (JAW_WATCH_PERIOD_S * 1e9) as u64;
            io.gripper
                .request_reading()
                .map_err(|e| FaultReason::Gripper(e.0))?;
        }
        if let Some(r) = io
            .gripper
            .reading()
            .map_err(|e| FaultReason::Gripper(e.0))?
            && r.opening_m.is_finite()
            && r.opening_m < EMPTY_JAWS_M
        {
            mv.dropped = true;
            io.motion.hold().map_err(|e| FaultReason::Port(e.0))?;
        }
    }
    let p = io.motion.progress();
    if let MotionProgress::Running { t_s } = p {
        mv.t_s = mv.t_s.max(t_s);
    }
    let ended = match p {
        MotionProgress::Pending | MotionProgress::Running { .. } | MotionProgress::Stopping => None,
        _ if mv.dropped => Some(Outcome::JawsEmpty),
        MotionProgress::Finished => Some(Outcome::Moved),
        MotionProgress::Guard { tcp_pos_m, force_n } => Some(Outcome::Contact {
            z_m: tcp_pos_m[2],
            force_n,
        }),
        MotionProgress::Stopped { cause } => Some(Outcome::MoveFailed(
            if cause == stop_cause::EXPIRED {
                Failure::LeaseExpired
            } else {
                Failure::ServoFault
            },
            format!(
                "the servo stopped move {:?} ({})",
                mv.planned.name,
                stop_detail(cause, io.motion.state().as_ref())
            ),
        )),
        MotionProgress::Rejected { reason } => Some(Outcome::MoveFailed(
            Failure::MotionRejected,
            format!("the servo rejected move {:?} ({reason})", mv.planned.name),
        )),
        MotionProgress::Aborted { cause } => Some(Outcome::MoveFailed(
            Failure::ServoFault,
            format!(
                "the servo aborted move {:?} ({})",
                mv.planned.name,
                stop_detail(cause, io.motion.state().as_ref())
            ),
        )),
    };
    if ended.is_some() {
        io.motion.forget();
    }
    Ok(ended)
}

/// `"stop cause 12, collision: external TCP force 41.2 N at (…) m"`: the code (which scripts
/// and the fault matrix read), its name, and for a contact stop what tripped it.
fn stop_detail(cause: u32, st: Option<&RobotState>) -> String {
    let mut s = format!("stop cause {cause}, {}", stop_cause::name(cause));
    if cause == stop_cause::COLLISION
        && let Some(what) = st.and_then(RobotState::collision_description)
    {
        s.push_str(": ");
        s.push_str(&what);
    }
    s
}

/// The current joints for planning: the servo's command (where it holds the arm), else the
/// measurement.
pub(crate) fn joints_of(st: &RobotState) -> JointVector {
    let mut q = st.q_cmd_rad;
    for j in 0..JOINTS {
        if !q[j].is_finite() {
            q[j] = st.q_msr_rad[j];
        }
    }
    q
}
