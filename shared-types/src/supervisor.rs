//! The supervisor's services (DESIGN.md §4): `supervisor/status` (latest value),
//! `supervisor/command` (operator commands, request–response) and `supervisor/events` (what
//! happened, as it happens).
//!
//! Enumerations cross the process boundary as raw integers with one name table each here, so
//! `supervisor ctl`, a recorder and the supervisor itself agree on every name.
//!
//! ```
//! use shared_types::supervisor::{OperatorCommandKind, SupervisorStatus, outcome, state_code};
//! let mut s = SupervisorStatus::default();
//! s.state = state_code::GUARDED_DESCENT;
//! s.failed[outcome::MISSED as usize] = 2;
//! assert_eq!(s.state_name(), "guarded_descent");
//! assert_eq!(s.failed_counts(), vec![("MISSED", 2)]);
//! assert_eq!(OperatorCommandKind::parse("confirm-cleared"), Some(OperatorCommandKind::ConfirmCleared));
//! ```

use crate::ipc::{IpcError, retry_open, service_name};
use crate::services::PubSub;
use crate::text::{get_text, put_text};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::request_response::PortFactory;

/// `supervisor/status`.
pub const SUPERVISOR_STATUS: &str = "supervisor/status";
/// `supervisor/command`.
pub const SUPERVISOR_COMMAND: &str = "supervisor/command";
/// `supervisor/events`.
pub const SUPERVISOR_EVENTS: &str = "supervisor/events";

/// Outcome slots in [`SupervisorStatus::failed`] (codes are indices).
pub const OUTCOME_SLOTS: usize = 24;
/// Bytes of the phase text.
pub const PHASE_BYTES: usize = 96;
/// Bytes of the error and reason texts.
pub const REASON_BYTES: usize = 240;
/// Bytes of an event's JSON body.
pub const EVENT_JSON_BYTES: usize = 6144;
/// Events a subscriber buffers (safe overflow: a slow observer loses the oldest).
pub const EVENTS_QUEUE: usize = 256;

/// State codes of the application state machine (`SupervisorStatus::state`).
pub mod state_code {
    /// Attached to the cell, waiting for `start`.
    pub const IDLE: u32 = 0;
    /// Referencing the PG70.
    pub const REFERENCE_GRIPPER: u32 = 1;
    /// Moving to the start pose (the look pose).
    pub const TO_START: u32 = 2;
    /// Waiting for a frame taken at rest.
    pub const LOOK: u32 = 3;
    /// Waiting for `planner/grasp`.
    pub const PLAN_GRASP: u32 = 4;
    /// Moving the camera a stereo baseline for the second frame.
    pub const STEREO_SHIFT: u32 = 5;
    /// Waiting for `planner/place`.
    pub const PLAN_PLACE: u32 = 6;
    /// Opening the jaws and moving over the object.
    pub const APPROACH: u32 = 7;
    /// Descending with the force guard armed.
    pub const GUARDED_DESCENT: u32 = 8;
    /// Closing the jaws.
    pub const GRIP: u32 = 9;
    /// Checking the grip (jaw width, load).
    pub const VERIFY: u32 = 10;
    /// Lifting and carrying to the slot.
    pub const TRANSFER: u32 = 11;
    /// Descending onto the tray floor with the guard armed.
    pub const PLACE_DESCENT: u32 = 12;
    /// Opening the jaws on the tray.
    pub const RELEASE: u32 = 13;
    /// Moving back (to the start pose, or up and away).
    pub const RETREAT: u32 = 14;
    /// Opening the jaws and moving over a tray object.
    pub const UNPACK_APPROACH: u32 = 15;
    /// Descending over a tray object with the guard armed.
    pub const UNPACK_DESCENT: u32 = 16;
    /// Closing the jaws on a tray object.
    pub const UNPACK_GRIP: u32 = 17;
    /// Carrying a tray object to the handover pose.
    pub const TO_HANDOVER: u32 = 18;
    /// Holding the object out, waiting for the person's pull.
    pub const HANDOVER_WAIT: u32 = 19;
    /// Letting go at the handover.
    pub const LET_GO: u32 = 20;
    /// Planned recovery after a failed step or a stop (back off, open, retreat).
    pub const RECOVER: u32 = 21;
    /// Paused: the arm holds; `resume` continues.
    pub const PAUSED: u32 = 22;
    /// Decelerating after `stop` (or a fault).
    pub const STOPPING: u32 = 23;
    /// Stopped by a fault or an operator; `ack` then `start`.
    pub const FAULTED: u32 = 24;
    /// The run ended; `start` begins another, `unpack` unpacks the tray.
    pub const DONE: u32 = 25;
    /// Waiting for the operator to confirm the person cleared the tray.
    pub const WAIT_CLEARED: u32 = 26;
    /// Commissioning: the arm moves hold-to-run while `jog` commands keep coming.
    pub const JOGGING: u32 = 27;

    /// Names, indexed by code (snake_case, as `ctl status --json` prints them).
    pub const NAMES: [&str; 28] = [
        "idle",
        "reference_gripper",
        "to_start",
        "look",
        "plan_grasp",
        "stereo_shift",
        "plan_place",
        "approach",
        "guarded_descent",
        "grip",
        "verify",
        "transfer",
        "place_descent",
        "release",
        "retreat",
        "unpack_approach",
        "unpack_descent",
        "unpack_grip",
        "to_handover",
        "handover_wait",
        "let_go",
        "recover",
        "paused",
        "stopping",
        "faulted",
        "done",
        "wait_cleared",
        "jogging",
    ];
}

/// The name of a state code (`"unknown"` for a code no build knows).
pub fn state_name(code: u32) -> &'static str {
    state_code::NAMES
        .get(code as usize)
        .copied()
        .unwrap_or("unknown")
}

/// Outcome codes of an attempt that did not succeed (indices into [`SupervisorStatus::failed`]).
pub mod outcome {
    /// No object on the table.
    pub const NO_OBJECTS: u32 = 1;
    /// The planner found objects but no feasible grasp.
    pub const NO_GRASP: u32 = 2;
    /// No planned grasp (or slot) is reachable in the task configuration.
    pub const UNREACHABLE: u32 = 3;
    /// The object fits nowhere on the tray.
    pub const TRAY_FULL: u32 = 4;
    /// The jaws closed fully: nothing between them.
    pub const MISSED: u32 = 5;
    /// The object left the jaws in transport.
    pub const DROPPED: u32 = 6;
    /// The guard stopped far above the expected contact.
    pub const LANDED_HIGH: u32 = 7;
    /// A guarded descent ended without contact.
    pub const NO_CONTACT: u32 = 8;
    /// The planner did not answer in time (robot time).
    pub const PLANNER_TIMEOUT: u32 = 9;
    /// The planner no longer held the frame.
    pub const FRAME_GONE: u32 = 10;
    /// A tray object could not be regrasped.
    pub const REGRASP_FAILED: u32 = 11;
    /// The person did not take the object.
    pub const NOT_TAKEN: u32 = 12;
    /// The servo latched a fault or aborted the motion.
    pub const SERVO_FAULT: u32 = 13;
    /// A motion's lease expired at the servo.
    pub const LEASE_EXPIRED: u32 = 14;
    /// The servo rejected a trajectory.
    pub const MOTION_REJECTED: u32 = 15;
    /// The PG70 reported an error or did not answer.
    pub const GRIPPER_ERROR: u32 = 16;
    /// No camera frame arrived in time.
    pub const CAMERA_TIMEOUT: u32 = 17;
    /// An operator stop interrupted it.
    pub const STOPPED: u32 = 18;
    /// A move could not be planned (IK, limits, collision).
    pub const NOT_PLANNABLE: u32 = 19;
    /// The ledger could not be written.
    pub const LEDGER_ERROR: u32 = 20;
    /// The lift met resistance (the object pivoted in the jaws or snagged): let go on the table.
    pub const LIFT_BLOCKED: u32 = 21;

    /// Names, indexed by code (`""` = no outcome).
    pub const NAMES: [&str; 22] = [
        "",
        "NO_OBJECTS",
        "NO_GRASP",
        "UNREACHABLE",
        "TRAY_FULL",
        "MISSED",
        "DROPPED",
        "LANDED_HIGH",
        "NO_CONTACT",
        "PLANNER_TIMEOUT",
        "FRAME_GONE",
        "REGRASP_FAILED",
        "NOT_TAKEN",
        "SERVO_FAULT",
        "LEASE_EXPIRED",
        "MOTION_REJECTED",
        "GRIPPER_ERROR",
        "CAMERA_TIMEOUT",
        "STOPPED",
        "NOT_PLANNABLE",
        "LEDGER_ERROR",
        "LIFT_BLOCKED",
    ];
}

/// The name of an outcome code.
pub fn outcome_name(code: u32) -> &'static str {
    outcome::NAMES
        .get(code as usize)
        .copied()
        .unwrap_or("UNKNOWN")
}

/// The `supervisor/status` payload: published at ≥ 10 Hz and on every change.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tidyarm::v1::SupervisorStatus")]
#[repr(C)]
pub struct SupervisorStatus {
    /// Increments per publication.
    pub seq: u64,
    /// Robot time of the newest `RobotState` the supervisor saw, ns.
    pub robot_time_ns: u64,
    /// CLOCK_MONOTONIC at publication, ns.
    pub wall_time_ns: u64,
    /// [`state_code`]: the state the machine is in (for `paused`, the state it will resume).
    pub state: u32,
    /// 1 while paused.
    pub paused: u32,
    /// The object being handled: index of the attempt in this run, or -1.
    pub object: i32,
    /// Runs started since the supervisor started.
    pub run: u32,
    /// Objects the planner saw in the newest plan.
    pub seen: u32,
    /// Objects gripped (table and tray).
    pub grasped: u32,
    /// Objects placed on the tray.
    pub placed: u32,
    /// Objects handed to the person.
    pub handed_over: u32,
    /// Failed attempts by [`outcome`] code.
    pub failed: [u32; OUTCOME_SLOTS],
    /// The servo's latched fault bits (`state::fault`).
    pub servo_faults: u32,
    /// Records in the tray ledger (objects on the tray).
    pub ledger_records: u32,
    /// 1 when the supervisor holds a `start` it has not acted on, etc.: reserved, 0.
    pub flags: u32,
    /// Explicit padding.
    pub _pad: u32,
    /// Jaw opening last reported by the PG70, m (NaN = unknown).
    pub jaw_opening_m: f64,
    /// What the machine is doing, in words.
    pub phase: [u8; PHASE_BYTES],
    /// The reason of `faulted` / `done`, or the last error.
    pub last_error: [u8; REASON_BYTES],
    /// The ledger's last intent record (`picking`, `in_hand`, `placed`, `removed`), in words.
    pub last_intent: [u8; PHASE_BYTES],
}

impl Default for SupervisorStatus {
    fn default() -> Self {
        Self {
            seq: 0,
            robot_time_ns: 0,
            wall_time_ns: 0,
            state: state_code::IDLE,
            paused: 0,
            object: -1,
            run: 0,
            seen: 0,
            grasped: 0,
            placed: 0,
            handed_over: 0,
            failed: [0; OUTCOME_SLOTS],
            servo_faults: 0,
            ledger_records: 0,
            flags: 0,
            _pad: 0,
            jaw_opening_m: f64::NAN,
            phase: [0; PHASE_BYTES],
            last_error: [0; REASON_BYTES],
            last_intent: [0; PHASE_BYTES],
        }
    }
}

impl SupervisorStatus {
    /// The state's name.
    pub fn state_name(&self) -> &'static str {
        state_name(self.state)
    }
    /// Sets the phase text.
    pub fn set_phase(&mut self, text: &str) {
        put_text(&mut self.phase, text);
    }
    /// The phase text.
    pub fn phase_text(&self) -> String {
        get_text(&self.phase)
    }
    /// Sets the last error text.
    pub fn set_last_error(&mut self, text: &str) {
        put_text(&mut self.last_error, text);
    }
    /// The last error text.
    pub fn last_error_text(&self) -> String {
        get_text(&self.last_error)
    }
    /// Sets the last intent text.
    pub fn set_last_intent(&mut self, text: &str) {
        put_text(&mut self.last_intent, text);
    }
    /// The last intent text.
    pub fn last_intent_text(&self) -> String {
        get_text(&self.last_intent)
    }
    /// Non-zero failure counts by outcome name.
    pub fn failed_counts(&self) -> Vec<(&'static str, u32)> {
        self.failed
            .iter()
            .enumerate()
            .filter(|(_, n)| **n > 0)
            .map(|(i, n)| (outcome_name(i as u32), *n))
            .collect()
    }
    /// The JSON `supervisor ctl status --json` prints.
    pub fn to_json(&self) -> serde_json::Value {
        let failed: serde_json::Map<String, serde_json::Value> = self
            .failed_counts()
            .into_iter()
            .map(|(k, n)| (k.to_string(), n.into()))
            .collect();
        let err = self.last_error_text();
        serde_json::json!({
            "state": self.state_name(),
            "paused": self.paused != 0,
            "object": (self.object >= 0).then_some(self.object),
            "phase": self.phase_text(),
            "counts": {
                "seen": self.seen,
                "grasped": self.grasped,
                "placed": self.placed,
                "handed_over": self.handed_over,
                "failed": failed,
            },
            "last_error": (!err.is_empty()).then_some(err),
            "robot_time_s": self.robot_time_ns as f64 * 1e-9,
            "servo_faults": self.servo_faults,
            "ledger_records": self.ledger_records,
            "last_intent": self.last_intent_text(),
            "jaw_opening_m": self.jaw_opening_m.is_finite().then_some(self.jaw_opening_m),
            "run": self.run,
        })
    }
}

/// Raw operator command codes.
pub mod command_code {
    /// Begin a run (or continue after `ack`).
    pub const START: u32 = 1;
    /// Smooth stop; continue with `resume`.
    pub const PAUSE: u32 = 2;
    /// Continue after `pause`.
    pub const RESUME: u32 = 3;
    /// Smooth stop; `ack` then `start` to continue.
    pub const STOP: u32 = 4;
    /// Unpack the tray now (`arg` = ledger id, 0 = every object).
    pub const UNPACK: u32 = 5;
    /// The person cleared the tray (the thesis's confirmation).
    pub const CONFIRM_CLEARED: u32 = 6;
    /// Acknowledge a fault or a stop.
    pub const ACK: u32 = 7;
    /// Jog hold-to-run (`arg` = the jog step, `supervisor::jog::JogCommand::to_arg`; 0 = end
    /// jogging); a step continues only while the command keeps coming.
    pub const JOG: u32 = 8;
}

/// Decoded operator command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OperatorCommandKind {
    /// `start`.
    Start,
    /// `pause`.
    Pause,
    /// `resume`.
    Resume,
    /// `stop`.
    Stop,
    /// `unpack`.
    Unpack,
    /// `confirm-cleared`.
    ConfirmCleared,
    /// `ack`.
    Ack,
    /// `jog`.
    Jog,
}

impl OperatorCommandKind {
    /// Every command.
    pub const ALL: [Self; 8] = [
        Self::Start,
        Self::Pause,
        Self::Resume,
        Self::Stop,
        Self::Unpack,
        Self::ConfirmCleared,
        Self::Ack,
        Self::Jog,
    ];
    /// Wire code.
    pub fn code(self) -> u32 {
        match self {
            Self::Start => command_code::START,
            Self::Pause => command_code::PAUSE,
            Self::Resume => command_code::RESUME,
            Self::Stop => command_code::STOP,
            Self::Unpack => command_code::UNPACK,
            Self::ConfirmCleared => command_code::CONFIRM_CLEARED,
            Self::Ack => command_code::ACK,
            Self::Jog => command_code::JOG,
        }
    }
    /// Decodes a wire code.
    pub fn from_code(c: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.code() == c)
    }
    /// The command's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Start => "start",
            Self::Pause => "pause",
            Self::Resume => "resume",
            Self::Stop => "stop",
            Self::Unpack => "unpack",
            Self::ConfirmCleared => "confirm-cleared",
            Self::Ack => "ack",
            Self::Jog => "jog",
        }
    }
    /// Parses a command-line name.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// A `supervisor/command` request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("tidyarm::v1::OperatorCommand")]
#[repr(C)]
pub struct OperatorCommand {
    /// Chosen by the sender, echoed in the reply.
    pub request_id: u64,
    /// [`command_code`].
    pub kind: u32,
    /// Explicit padding.
    pub _pad: u32,
    /// Argument (`unpack`: ledger id, 0 = all).
    pub arg: u64,
    /// Who sent it (NUL-padded).
    pub origin: [u8; 32],
}

impl OperatorCommand {
    /// A command from `origin`.
    pub fn new(kind: OperatorCommandKind, request_id: u64, origin: &str) -> Self {
        let mut c = Self {
            request_id,
            kind: kind.code(),
            ..Self::default()
        };
        put_text(&mut c.origin, origin);
        c
    }
    /// The kind, if valid.
    pub fn kind(&self) -> Option<OperatorCommandKind> {
        OperatorCommandKind::from_code(self.kind)
    }
    /// The origin text.
    pub fn origin_text(&self) -> String {
        get_text(&self.origin)
    }
}

/// The reply to an [`OperatorCommand`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("tidyarm::v1::CommandReply")]
#[repr(C)]
pub struct CommandReply {
    /// The request's id.
    pub request_id: u64,
    /// 1 accepted, 0 refused.
    pub accepted: u32,
    /// The state after the command ([`state_code`]).
    pub state: u32,
    /// Why it was refused (or what it did).
    pub reason: [u8; REASON_BYTES],
}

impl Default for CommandReply {
    fn default() -> Self {
        Self {
            request_id: 0,
            accepted: 0,
            state: 0,
            reason: [0; REASON_BYTES],
        }
    }
}

impl CommandReply {
    /// A reply.
    pub fn new(request_id: u64, accepted: bool, state: u32, reason: &str) -> Self {
        let mut r = Self {
            request_id,
            accepted: u32::from(accepted),
            state,
            ..Self::default()
        };
        put_text(&mut r.reason, reason);
        r
    }
    /// The reason text.
    pub fn reason_text(&self) -> String {
        get_text(&self.reason)
    }
}

/// Event kinds of `supervisor/events`.
pub mod event_kind {
    /// The machine entered a state (`json`: `{"from", "to", "detail"}`).
    pub const STATE: u32 = 1;
    /// A phase of the run report began or ended.
    pub const PHASE: u32 = 2;
    /// A grasp request and its plan.
    pub const GRASP_PLAN: u32 = 3;
    /// A placement request and its answer.
    pub const PLACEMENT: u32 = 4;
    /// A tray ledger record was journalled.
    pub const LEDGER: u32 = 5;
    /// An attempt ended (`json`: `{"outcome", "detail"}`).
    pub const OUTCOME: u32 = 6;
    /// An operator command and its answer.
    pub const COMMAND: u32 = 7;
    /// A run report was written.
    pub const REPORT: u32 = 8;

    /// Names, indexed by code.
    pub const NAMES: [&str; 9] = [
        "",
        "state",
        "phase",
        "grasp_plan",
        "placement",
        "ledger",
        "outcome",
        "command",
        "report",
    ];
}

/// A `supervisor/events` payload: a kind and a JSON body.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tidyarm::v1::SupervisorEvent")]
#[repr(C)]
pub struct SupervisorEvent {
    /// Increments per event of one supervisor.
    pub seq: u64,
    /// Robot time the event refers to, ns.
    pub robot_time_ns: u64,
    /// CLOCK_MONOTONIC when it happened, ns.
    pub wall_time_ns: u64,
    /// [`event_kind`].
    pub kind: u32,
    /// Attempt index, or -1.
    pub object: i32,
    /// Bytes of `json` in use.
    pub json_len: u32,
    /// 1 when the JSON body was too long and was cut (it is then not valid JSON).
    pub truncated: u32,
    /// The body, UTF-8 JSON.
    pub json: [u8; EVENT_JSON_BYTES],
}

impl Default for SupervisorEvent {
    fn default() -> Self {
        Self {
            seq: 0,
            robot_time_ns: 0,
            wall_time_ns: 0,
            kind: 0,
            object: -1,
            json_len: 0,
            truncated: 0,
            json: [0; EVENT_JSON_BYTES],
        }
    }
}

impl SupervisorEvent {
    /// An event with a JSON body (cut, and marked `truncated`, beyond [`EVENT_JSON_BYTES`]).
    pub fn new(
        kind: u32,
        seq: u64,
        robot_time_ns: u64,
        object: i32,
        body: &serde_json::Value,
    ) -> Self {
        let text = body.to_string();
        let mut e = Self {
            seq,
            robot_time_ns,
            wall_time_ns: crate::clock::monotonic_ns(),
            kind,
            object,
            ..Self::default()
        };
        put_text(&mut e.json, &text);
        e.json_len = get_text(&e.json).len() as u32;
        e.truncated = u32::from(text.len() > EVENT_JSON_BYTES);
        e
    }
    /// The kind's name.
    pub fn kind_name(&self) -> &'static str {
        event_kind::NAMES
            .get(self.kind as usize)
            .copied()
            .unwrap_or("unknown")
    }
    /// The body text.
    pub fn json_text(&self) -> String {
        let n = (self.json_len as usize).min(EVENT_JSON_BYTES);
        get_text(&self.json[..n])
    }
    /// The body parsed (`None` when truncated or not JSON).
    pub fn body(&self) -> Option<serde_json::Value> {
        serde_json::from_str(&self.json_text()).ok()
    }
}

/// Request–response handle of `supervisor/command`.
pub type CommandService = PortFactory<ipc::Service, OperatorCommand, (), CommandReply, ()>;

/// Opens (or creates) `supervisor/status`: latest value (buffer 1, history 1, safe overflow), two
/// publishers (a restarted supervisor may overlap its dead predecessor), many readers.
pub fn open_supervisor_status(
    node: &Node<ipc::Service>,
) -> Result<PubSub<SupervisorStatus>, IpcError> {
    let name = service_name(SUPERVISOR_STATUS)?;
    retry_open(SUPERVISOR_STATUS, || {
        node.service_builder(&name)
            .publish_subscribe::<SupervisorStatus>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(1)
            .subscriber_max_borrowed_samples(2)
            .history_size(1)
            .max_publishers(2)
            .max_subscribers(16)
            .max_nodes(20)
            .open_or_create()
            .map_err(|e| format!("{e:?}"))
    })
}

/// Opens (or creates) `supervisor/events`: FIFO of [`EVENTS_QUEUE`] per subscriber with safe
/// overflow (an observer that falls behind loses the oldest events; the supervisor never waits),
/// no history.
pub fn open_supervisor_events(
    node: &Node<ipc::Service>,
) -> Result<PubSub<SupervisorEvent>, IpcError> {
    let name = service_name(SUPERVISOR_EVENTS)?;
    retry_open(SUPERVISOR_EVENTS, || {
        node.service_builder(&name)
            .publish_subscribe::<SupervisorEvent>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(EVENTS_QUEUE)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .max_publishers(2)
            .max_subscribers(8)
            .max_nodes(12)
            .open_or_create()
            .map_err(|e| format!("{e:?}"))
    })
}

/// Opens (or creates) `supervisor/command`: two servers (restart overlap), many clients, one
/// active request per client.
pub fn open_supervisor_command(node: &Node<ipc::Service>) -> Result<CommandService, IpcError> {
    let name = service_name(SUPERVISOR_COMMAND)?;
    retry_open(SUPERVISOR_COMMAND, || {
        node.service_builder(&name)
            .request_response::<OperatorCommand, CommandReply>()
            .max_active_requests_per_client(2)
            .max_response_buffer_size(2)
            .enable_fire_and_forget_requests(false)
            .max_servers(2)
            .max_clients(16)
            .max_nodes(20)
            .open_or_create()
            .map_err(|e| format!("{e:?}"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::{IpcSetup, create_node};

    #[test]
    fn every_code_has_a_name_and_commands_parse_back() {
        for c in 0..state_code::NAMES.len() as u32 {
            assert_ne!(state_name(c), "unknown");
        }
        assert_eq!(state_name(999), "unknown");
        for k in OperatorCommandKind::ALL {
            assert_eq!(OperatorCommandKind::parse(k.name()), Some(k));
            assert_eq!(OperatorCommandKind::from_code(k.code()), Some(k));
        }
        assert!(outcome::NAMES.len() <= OUTCOME_SLOTS);
    }

    #[test]
    fn status_json_has_the_ctl_keys() {
        let mut s = SupervisorStatus {
            state: state_code::PAUSED,
            paused: 1,
            object: 3,
            placed: 2,
            ..SupervisorStatus::default()
        };
        s.failed[outcome::DROPPED as usize] = 1;
        s.set_phase("transfer to slot 2");
        let j = s.to_json();
        for k in [
            "state",
            "paused",
            "object",
            "phase",
            "counts",
            "last_error",
            "robot_time_s",
            "servo_faults",
            "ledger_records",
        ] {
            assert!(j.get(k).is_some(), "{k} missing in {j}");
        }
        for k in ["seen", "grasped", "placed", "handed_over", "failed"] {
            assert!(j["counts"].get(k).is_some(), "counts.{k} missing in {j}");
        }
        assert_eq!(j["counts"]["failed"]["DROPPED"], 1);
        assert_eq!(j["paused"], true);
        assert_eq!(j["state"], "paused");
    }

    #[test]
    fn a_long_event_body_is_cut_and_marked() {
        let small = SupervisorEvent::new(
            event_kind::OUTCOME,
            1,
            5,
            0,
            &serde_json::json!({"outcome": "MISSED"}),
        );
        assert_eq!(small.body().unwrap()["outcome"], "MISSED");
        assert_eq!(small.kind_name(), "outcome");
        let big = serde_json::json!({"x": "a".repeat(EVENT_JSON_BYTES)});
        let e = SupervisorEvent::new(event_kind::GRASP_PLAN, 2, 5, 0, &big);
        assert_eq!(e.truncated, 1);
        assert!(e.body().is_none());
    }

    #[test]
    fn services_open_and_carry_their_payloads() {
        let cfg = IpcSetup::unique_for_test("supervisor_services")
            .config()
            .unwrap();
        let node = create_node(&cfg, "t").unwrap();
        let st = open_supervisor_status(&node).unwrap();
        let p = st.publisher_builder().create().unwrap();
        let s = st.subscriber_builder().create().unwrap();
        p.send_copy(SupervisorStatus {
            placed: 4,
            ..SupervisorStatus::default()
        })
        .unwrap();
        assert_eq!(s.receive().unwrap().unwrap().payload().placed, 4);
        let ev = open_supervisor_events(&node).unwrap();
        let ep = ev.publisher_builder().create().unwrap();
        let es = ev.subscriber_builder().create().unwrap();
        ep.send_copy(SupervisorEvent::new(
            event_kind::STATE,
            1,
            0,
            -1,
            &serde_json::json!({"to": "look"}),
        ))
        .unwrap();
        assert_eq!(
            es.receive().unwrap().unwrap().payload().body().unwrap()["to"],
            "look"
        );
        let cmd = open_supervisor_command(&node).unwrap();
        let server = cmd.server_builder().create().unwrap();
        let client = cmd.client_builder().create().unwrap();
        let pending = client
            .send_copy(OperatorCommand::new(OperatorCommandKind::Pause, 9, "test"))
            .unwrap();
        let active = loop {
            if let Some(a) = server.receive().unwrap() {
                break a;
            }
        };
        assert_eq!(active.payload().kind(), Some(OperatorCommandKind::Pause));
        active
            .send_copy(CommandReply::new(9, true, state_code::PAUSED, "pausing"))
            .unwrap();
        let reply = loop {
            if let Some(r) = pending.receive().unwrap() {
                break *r.payload();
            }
        };
        assert_eq!(reply.accepted, 1);
        assert_eq!(reply.reason_text(), "pausing");
    }
}
