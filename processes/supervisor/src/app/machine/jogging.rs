//! Jogging as a state of the machine (issue 16 §3): `jog` commands (from `supervisor jog`, the
//! hold-to-run front-end) move the arm one step at a time while they keep coming, so `pause`,
//! `stop` and every fault apply to jogging as to any motion of a run.
//!
//! `jog ARG` in `idle`, `done` or `wait_cleared` enters `jogging`; in `jogging` it holds (or
//! switches to) that step. A step starts from rest; when it ends and its command came within
//! the hold window ([`JogLimits::hold_s`], wall time: a held key repeats in wall time whatever the
//! robot clock does), the next one starts. When the command stops coming, the machine holds the
//! arm at once (`robot/stop` Hold) and stops keeping the step alive, and every step's lease is
//! [`JogLimits::lease_s`] (≤ 0.2 s), so a dead supervisor stops it too. A step the servo refuses
//! or stops, or a contact, ends that step only. `jog 0` ends jogging (back to `idle`); so does a
//! `start` or `unpack` while no step runs (a jog tool that died leaves no trap).

use std::time::Instant;

use super::*;
use crate::jog::{JogCommand, JogSetup};

/// `jog` argument: end jogging.
pub const JOG_END: u64 = 0;
/// `jog` argument: reload the configuration (taught poses) — taken by the service, at rest.
pub const JOG_RELOAD: u64 = 0xff;

/// A jogging session.
#[derive(Debug, Default)]
pub(super) struct JogSession {
    /// The command being held and when it last came (wall time).
    pub(super) held: Option<(JogCommand, Instant)>,
    /// A step of `held` runs.
    pub(super) stepping: bool,
    /// `jog 0` came: back to idle once the arm rests.
    pub(super) end: bool,
}

impl Machine {
    /// What jogging moves with (none: `jog` is refused).
    pub fn with_jogging(mut self, setup: JogSetup) -> Self {
        self.jog_setup = Some(Box::new(setup));
        self
    }

    /// A new jog set-up (after a taught pose was reloaded); refused while a step runs.
    pub fn replace_jogging(&mut self, task: Task, setup: JogSetup) -> Result<(), String> {
        if self.jog.stepping || !matches!(self.state, StateKind::Idle | StateKind::Jogging) {
            return Err(format!(
                "the configuration reloads only at rest while idle or jogging (now {})",
                self.state.name()
            ));
        }
        self.task = task;
        self.jog_setup = Some(Box::new(setup));
        Ok(())
    }

    /// The `jog` command.
    pub(super) fn jog_command(&mut self, arg: u64, io: &mut Io<'_>) -> Result<String, String> {
        if arg == JOG_END {
            if self.state != StateKind::Jogging {
                return Err(format!(
                    "not jogging: the supervisor is {}",
                    self.state.name()
                ));
            }
            if self.jog.stepping {
                self.halt(io, false);
                self.jog.stepping = false;
            }
            self.jog.held = None;
            self.jog.end = true;
            return Ok("jogging ends once the arm is at rest".into());
        }
        if self.jog_setup.is_none() {
            return Err("this supervisor was started without jogging".into());
        }
        let Some(cmd) = JogCommand::from_arg(arg).filter(JogCommand::moves) else {
            return Err(format!("unknown jog step {arg:#x}"));
        };
        match self.state {
            StateKind::Jogging => {}
            StateKind::Idle | StateKind::Done | StateKind::WaitCleared => {
                self.jog = JogSession::default();
                self.go(StateKind::Jogging, io);
            }
            StateKind::Paused if self.paused_from == Some(StateKind::Jogging) => {
                return Err("jogging is paused: resume first".into());
            }
            s => return Err(format!("unable to jog while {}", s.name())),
        }
        let now = Instant::now();
        match self.jog.held {
            Some((held, _)) if held == cmd => {
                self.jog.held = Some((cmd, now));
                return Ok(format!("{cmd:?} held"));
            }
            Some(_) if self.jog.stepping => {
                // another command: the current step stops first
                self.halt(io, false);
                self.jog.stepping = false;
            }
            _ => {}
        }
        self.jog.held = Some((cmd, now));
        if io.motion.state().is_some_and(|s| !s.is_moving()) {
            self.start_jog_step(io).map(|()| format!("{cmd:?} started"))
        } else {
            Ok(format!("{cmd:?} starts once the arm is at rest"))
        }
    }

    /// The jogging state's activity: steps while held, holds the arm when released, ends after
    /// `jog 0` at rest.
    pub(super) fn poll_jog(
        &mut self,
        io: &mut Io<'_>,
        st: &RobotState,
    ) -> Result<Option<Outcome>, FaultReason> {
        let hold = self.jog_setup.as_ref().map_or(0.2, |s| s.limits.hold_s);
        let released = self
            .jog
            .held
            .is_some_and(|(_, t)| t.elapsed().as_secs_f64() > hold);
        if released {
            self.jog.held = None;
            if self.jog.stepping {
                io.motion.hold().map_err(|e| FaultReason::Port(e.0))?;
                io.motion.forget();
                self.jog.stepping = false;
            }
        }
        if self.jog.end {
            return Ok((!st.is_moving()).then_some(Outcome::Done));
        }
        if self.jog.stepping {
            match io.motion.progress() {
                MotionProgress::Pending
                | MotionProgress::Running { .. }
                | MotionProgress::Stopping => {}
                MotionProgress::Finished => {
                    io.motion.forget();
                    self.jog.stepping = false;
                    if matches!(self.jog.held, Some((JogCommand::Goto(_), _))) {
                        self.jog.held = None;
                    }
                }
                other => {
                    io.motion.forget();
                    self.jog.stepping = false;
                    self.jog.held = None;
                    self.last_error = format!("the jog step ended: {other:?}");
                    tracing::warn!(target: "supervisor::machine", "{}", self.last_error);
                }
            }
        }
        if !self.jog.stepping
            && self.jog.held.is_some()
            && !st.is_moving()
            && let Err(e) = self.start_jog_step(io)
        {
            self.jog.held = None;
            self.last_error = e.clone();
            tracing::warn!(target: "supervisor::machine", "{e}");
        }
        Ok(None)
    }

    /// Plans the held command's step from where the arm rests and sends it with the jog's lease.
    fn start_jog_step(&mut self, io: &mut Io<'_>) -> Result<(), String> {
        let (Some(setup), Some((cmd, _))) = (self.jog_setup.as_deref(), self.jog.held) else {
            return Ok(());
        };
        let Some(st) = io.motion.state() else {
            return Err("no robot state".into());
        };
        let q = joints_of(&st);
        match setup.plan_step(&q, cmd) {
            Ok(Some(cmds)) => {
                io.motion.set_lease_s(Some(setup.limits.lease_s));
                io.motion
                    .begin(&cmds)
                    .map_err(|e| format!("unable to send the jog step since {e}"))?;
                self.jog.stepping = true;
                Ok(())
            }
            Ok(None) => {
                self.jog.held = None;
                Ok(())
            }
            Err(e) => Err(format!("the jog step {cmd:?} is refused: {e:#}")),
        }
    }

    /// Leaving jogging: the run's lease again.
    pub(super) fn end_jogging(&mut self, io: &mut Io<'_>) {
        self.jog = JogSession::default();
        io.motion.set_lease_s(None);
    }
}
