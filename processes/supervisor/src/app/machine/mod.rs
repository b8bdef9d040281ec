//! The application as an explicit state machine (thesis §4.1.3, Fig. 30; DESIGN.md §1).
//!
//! Every state has an **entry action** (it starts a motion, a jaw motion, a planner request, …
//! through the [`ports`](super::ports)), an **activity** it waits on, a **timeout in robot time**,
//! and **exits** chosen by how the activity ended. [`Machine::step`] is called once per robot
//! cycle (after the motion port's tick); it polls the activity and, when it ended, takes the
//! exit and enters the next state. Operator commands ([`Machine::command`]) are taken between
//! steps: `pause` and `stop` begin a smooth stop at once in every state (guarded descents
//! included) and nothing else moves until `resume` (pause) or `ack` then `start` (stop).
//! Recovery moves are planned after that, in the `recover` state, never as part of the stop.
//!
//! Outcomes and reasons are enums ([`Failure`], [`FaultReason`], [`PickingEnd`], [`RunEnd`]).
//! Ledger records are written by the states that own them: `picking` on entering `approach`,
//! `in_hand` in `verify` (with the slot) and `unpack_grip`, `placed` in `release`, `removed` in
//! `let_go` and on `confirm-cleared`.
//!
//! # Transitions
//!
//! | state | entry action (activity) | timeout (robot time) | exit on | next |
//! |---|---|---|---|---|
//! | `idle` | — (operator) | — | `start` / `unpack` | `reference_gripper` / `to_start` → unpacking |
//! | `reference_gripper` | reference the PG70 unless referenced (jaws) | `reference_s` | reference run ended | `to_start` |
//! | | | | timeout, PG70 error | `faulted(gripper)` |
//! | `to_start` | plan a move to the start pose unless there (move) | plan + slack | moved | `look` (picking) / `wait_cleared` or `done` (after unpacking) |
//! | `look` | wait for a frame captured at rest (frame) | `frame_s` | frame | `plan_grasp` |
//! | | | | timeout | failure `CAMERA_TIMEOUT` → `look`, or picking ends after 3 in a row |
//! | `plan_grasp` | `planner/grasp` request (grasp) | `planner_s` | planned, first of two frames | `stereo_shift` |
//! | | | | planned (or second frame failed: first frame's plan) | `plan_place` with the best reachable grasp; none reachable: picking ends (`NOTHING_REACHABLE`) → unpacking |
//! | | | | no objects | picking ends (`TABLE_CLEAR`) → unpacking |
//! | | | | no feasible grasp | failure `NO_GRASP`, picking ends → unpacking |
//! | | | | timeout / frame gone | failure `PLANNER_TIMEOUT` / `FRAME_GONE` → `look` |
//! | `stereo_shift` | move the camera a baseline (move) | plan + slack | moved | `look` (second frame) |
//! | `plan_place` | `planner/place` request with the ledger's boxes (place) | `planner_s` | placed | `approach` |
//! | | | | fits nowhere | skip mode: next reachable object → `plan_place`; stop mode or none left: picking ends (`TRAY_FULL`) |
//! | | | | timeout | failure `PLANNER_TIMEOUT` → `look` |
//! | `approach` | ledger `picking`; open the jaws and move over the object at once (move + jaws) | plan + slack | both done | `guarded_descent` |
//! | | | | not plannable | failure `NOT_PLANNABLE` → `look` |
//! | | | | contact | failure `LANDED_HIGH` → `recover` (to start) → `look` |
//! | `guarded_descent` | slow descent, guard armed (move) | plan + slack | contact at the table | `grip` |
//! | | | | contact far above the table | failure `LANDED_HIGH` → `recover` → `look` |
//! | | | | no contact | failure `NO_CONTACT` → `recover` → `look` |
//! | `grip` | close with the grip force (jaws) | `jaws_s` | blocked / reached at a width | `verify`; jaws closed fully: failure `MISSED` → `recover` → `look` |
//! | | | | timeout | `faulted(gripper)` |
//! | `verify` | read the jaws (instant) | — | width held | ledger `in_hand` → `transfer` |
//! | | | | jaws closed | failure `MISSED` → `recover` → `look` |
//! | `transfer` | lift, across, down over the slot; jaws watched (move) | plan + slack | moved | `place_descent` |
//! | | | | jaws closed on the way | hold; failure `DROPPED` → `recover` → `look` |
//! | | | | contact while lifting (the object pivoted or snagged) | failure `LIFT_BLOCKED` → `recover`: open the jaws, up, to start → `look` |
//! | `place_descent` | slow descent onto the tray floor (move) | plan + slack | contact | `release` |
//! | | | | no contact | `faulted(no contact over the slot)` (the object is still held) |
//! | `release` | open 2 mm (jaws) | `jaws_s` | opened | ledger `placed` → `retreat`; returned by the handover: next tray object |
//! | `retreat` | back to the start pose (move) | plan + slack | moved | `look`; picking ends at `max_objects`, after 3 failures in a row, or on `unpack` |
//! | `unpack_approach` | open to the held width + gap and move over the tray object (move + jaws) | plan + slack | both done | `unpack_descent` |
//! | | | | not plannable | failure `REGRASP_FAILED` → next tray object |
//! | `unpack_descent` | slow descent onto the object (move) | plan + slack | contact at the floor | `unpack_grip` |
//! | | | | landed high, a narrower gap left | `recover` (back off) → `unpack_approach` |
//! | | | | landed high twice / no contact | failure `REGRASP_FAILED` → `recover` (up) → next tray object |
//! | `unpack_grip` | close (jaws) | `jaws_s` | width held | ledger `in_hand` → `to_handover` |
//! | | | | jaws closed | failure `REGRASP_FAILED` → `recover` (up) → next tray object |
//! | `to_handover` | lift and move to the handover pose; jaws watched (move) | plan + slack | moved | `handover_wait` |
//! | | | | jaws closed on the way | failure `DROPPED`, ledger `removed` → next tray object |
//! | `handover_wait` | wait for the person's pull (pull) | `handover_s` | pull along the tool axis | `let_go` |
//! | | | | timeout | failure `NOT_TAKEN` → `transfer` back to its slot → `place_descent` → `release` |
//! | `let_go` | open wide (jaws) | `jaws_s` | opened | ledger `removed` → next tray object, or `to_start` |
//! | `recover` | open the jaws first if asked (jaws), then the planned recovery move: to the start pose, straight up, or back off (move) | plan + slack | jaws opened | `recover` (its move) |
//! | | | | moved | as decided by the failure |
//! | `wait_cleared` | — (operator) | — | `confirm-cleared` | ledger `removed` (cleared) for each → `done` |
//! | `done` | write the report (operator) | — | `start` / `unpack` | `reference_gripper` / unpacking |
//! | `idle`, `done`, `wait_cleared` | | | `jog STEP` | `jogging` |
//! | `jogging` | one step from rest per held `jog STEP` (move, the jog's 0.2 s lease; see `jogging.rs`) | — | the command stopped coming for 0.2 s (wall) | hold (robot/stop Hold); stays `jogging` |
//! | | | | `jog 0` at rest | `idle` |
//! | | | | `start` / `unpack` at rest (no step running) | as from `idle` |
//! | any moving state | | | servo rejects, aborts, lease expires; unexpected contact; move stuck | `faulted(reason)` |
//! | any but idle/done/faulted/wait_cleared | | | `pause` | hold (robot/stop Hold), jaws stopped → `paused` |
//! | `paused` | wait for rest, then `resume` | — | `resume` at rest | the paused state, entered again (its move planned from where the arm stands, passed waypoints dropped) |
//! | any | | | `stop` | robot/stop Stop (latched at the servo), jaws stopped → `stopping` |
//! | `stopping` | wait for rest | — | at rest | `faulted(operator stop)` |
//! | (attach) | the ledger's last record shows unfinished work (an object in the jaws, a pick under way, objects on the tray) | — | — | `faulted(restarted)`, the jaws read; an object the ledger has in the jaws that the jaws do not hold is journalled `removed` (dropped) |
//! | `faulted` | — (operator) | — | `ack` | robot/stop AckFaults (acknowledged) |
//! | | | | `start` after `ack` | `recover`: an object in the jaws goes to its slot (`transfer`) or to the handover; empty jaws: up and to the start pose → `look` / next tray object |

mod driver;
pub(crate) use driver::joints_of;
mod jogging;
pub use jogging::{JOG_END, JOG_RELOAD};
mod states;
#[cfg(test)]
mod tests;

use serde::Serialize;
use shared_types::grasp::{GraspResponse, GraspStatus};
use shared_types::kinematics::{JOINTS, JointVector};
use shared_types::place::{
    CLEARANCE_CONFIG, PLACE_KIND_SET_GRIPPED, PLACE_MAX_BOXES, PlaceRequest, PlaceResponse,
    PlaceStatus, PlacedBox,
};
use shared_types::state::{RobotState, stop_cause};
use shared_types::supervisor::{
    OUTCOME_SLOTS, OperatorCommandKind, SupervisorStatus, event_kind, state_code,
};
use std::time::Instant;

use super::ledger::{Ledger, LedgerEntry, Removal};
use super::ports::{Io, JawsEnd, MotionProgress, PlannerFailure};
use super::report::{AttemptOutcome, ObjectRow, Phase, PhaseKind, TrayPlan};
use super::task::{
    Carry, Choice, LET_GO_GAP_M, PlaceModel, RELEASE_GAP_M, TRAY_JAW_GAPS_M, Task,
    other_place_models, place_model, pose_to7,
};
use crate::motion::execute::Sample;
use crate::motion::plan::PlannedMove;
use crate::motion::sequence::{SequenceMove, jaw_yaw};

/// A guard that stops this far above the expected contact landed on something else, m.
pub const LANDED_HIGH_M: f64 = 0.006;
/// The jaws closed to less than this: nothing between them, m.
pub const EMPTY_JAWS_M: f64 = 0.002;
/// Force along the tool axis at the handover that means "the person pulls", N.
pub const PULL_THRESHOLD_N: f64 = 10.0;
/// Failed attempts in a row after which picking stops.
pub const MAX_FAILED_IN_A_ROW: usize = 3;
/// How often the jaws are read while carrying an object (drop detection), s of robot time.
pub const JAW_WATCH_PERIOD_S: f64 = 0.2;
/// A frame for a look is taken this long after the arm came to rest, s.
pub const LOOK_SETTLE_S: f64 = 0.05;
/// Joint distance below which the arm counts as being at the start pose, rad.
const AT_START_RAD: f64 = 1e-3;

/// The states (their codes and names are `shared_types::supervisor::state_code`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StateKind {
    Idle,
    ReferenceGripper,
    ToStart,
    Look,
    PlanGrasp,
    StereoShift,
    PlanPlace,
    Approach,
    GuardedDescent,
    Grip,
    Verify,
    Transfer,
    PlaceDescent,
    Release,
    Retreat,
    UnpackApproach,
    UnpackDescent,
    UnpackGrip,
    ToHandover,
    HandoverWait,
    LetGo,
    Recover,
    Paused,
    Stopping,
    Faulted,
    Done,
    WaitCleared,
    Jogging,
}

impl StateKind {
    /// Every state.
    pub const ALL: [StateKind; 28] = [
        Self::Idle,
        Self::ReferenceGripper,
        Self::ToStart,
        Self::Look,
        Self::PlanGrasp,
        Self::StereoShift,
        Self::PlanPlace,
        Self::Approach,
        Self::GuardedDescent,
        Self::Grip,
        Self::Verify,
        Self::Transfer,
        Self::PlaceDescent,
        Self::Release,
        Self::Retreat,
        Self::UnpackApproach,
        Self::UnpackDescent,
        Self::UnpackGrip,
        Self::ToHandover,
        Self::HandoverWait,
        Self::LetGo,
        Self::Recover,
        Self::Paused,
        Self::Stopping,
        Self::Faulted,
        Self::Done,
        Self::WaitCleared,
        Self::Jogging,
    ];

    /// Wire code (`state_code`).
    pub fn code(self) -> u32 {
        use state_code as c;
        match self {
            Self::Idle => c::IDLE,
            Self::ReferenceGripper => c::REFERENCE_GRIPPER,
            Self::ToStart => c::TO_START,
            Self::Look => c::LOOK,
            Self::PlanGrasp => c::PLAN_GRASP,
            Self::StereoShift => c::STEREO_SHIFT,
            Self::PlanPlace => c::PLAN_PLACE,
            Self::Approach => c::APPROACH,
            Self::GuardedDescent => c::GUARDED_DESCENT,
            Self::Grip => c::GRIP,
            Self::Verify => c::VERIFY,
            Self::Transfer => c::TRANSFER,
            Self::PlaceDescent => c::PLACE_DESCENT,
            Self::Release => c::RELEASE,
            Self::Retreat => c::RETREAT,
            Self::UnpackApproach => c::UNPACK_APPROACH,
            Self::UnpackDescent => c::UNPACK_DESCENT,
            Self::UnpackGrip => c::UNPACK_GRIP,
            Self::ToHandover => c::TO_HANDOVER,
            Self::HandoverWait => c::HANDOVER_WAIT,
            Self::LetGo => c::LET_GO,
            Self::Recover => c::RECOVER,
            Self::Paused => c::PAUSED,
            Self::Stopping => c::STOPPING,
            Self::Faulted => c::FAULTED,
            Self::Done => c::DONE,
            Self::WaitCleared => c::WAIT_CLEARED,
            Self::Jogging => c::JOGGING,
        }
    }

    /// snake_case name.
    pub fn name(self) -> &'static str {
        shared_types::supervisor::state_name(self.code())
    }

    /// States that wait for the operator; `pause` has nothing to pause there.
    pub fn is_resting(self) -> bool {
        matches!(
            self,
            Self::Idle
                | Self::Done
                | Self::Faulted
                | Self::WaitCleared
                | Self::Paused
                | Self::Stopping
        )
    }

    /// The timeline lane of the report.
    pub fn phase_kind(self) -> PhaseKind {
        match self {
            Self::Look | Self::PlanGrasp | Self::PlanPlace => PhaseKind::LookPlan,
            Self::ReferenceGripper
            | Self::Grip
            | Self::Verify
            | Self::Release
            | Self::UnpackGrip
            | Self::LetGo => PhaseKind::Gripper,
            Self::HandoverWait => PhaseKind::Handover,
            Self::Idle
            | Self::Paused
            | Self::Stopping
            | Self::Faulted
            | Self::Done
            | Self::WaitCleared => PhaseKind::Operator,
            _ => PhaseKind::Motion,
        }
    }
}

/// Why an attempt (or one of its steps) did not succeed (codes: `shared_types::supervisor::outcome`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Failure {
    NoObjects,
    NoGrasp,
    Unreachable,
    TrayFull,
    Missed,
    Dropped,
    LandedHigh,
    NoContact,
    PlannerTimeout,
    FrameGone,
    RegraspFailed,
    NotTaken,
    ServoFault,
    LeaseExpired,
    MotionRejected,
    GripperError,
    CameraTimeout,
    Stopped,
    NotPlannable,
    LedgerError,
    LiftBlocked,
}

impl Failure {
    /// Wire code.
    pub fn code(self) -> u32 {
        use shared_types::supervisor::outcome as o;
        match self {
            Self::NoObjects => o::NO_OBJECTS,
            Self::NoGrasp => o::NO_GRASP,
            Self::Unreachable => o::UNREACHABLE,
            Self::TrayFull => o::TRAY_FULL,
            Self::Missed => o::MISSED,
            Self::Dropped => o::DROPPED,
            Self::LandedHigh => o::LANDED_HIGH,
            Self::NoContact => o::NO_CONTACT,
            Self::PlannerTimeout => o::PLANNER_TIMEOUT,
            Self::FrameGone => o::FRAME_GONE,
            Self::RegraspFailed => o::REGRASP_FAILED,
            Self::NotTaken => o::NOT_TAKEN,
            Self::ServoFault => o::SERVO_FAULT,
            Self::LeaseExpired => o::LEASE_EXPIRED,
            Self::MotionRejected => o::MOTION_REJECTED,
            Self::GripperError => o::GRIPPER_ERROR,
            Self::CameraTimeout => o::CAMERA_TIMEOUT,
            Self::Stopped => o::STOPPED,
            Self::NotPlannable => o::NOT_PLANNABLE,
            Self::LedgerError => o::LEDGER_ERROR,
            Self::LiftBlocked => o::LIFT_BLOCKED,
        }
    }

    /// SCREAMING_SNAKE name.
    pub fn name(self) -> &'static str {
        shared_types::supervisor::outcome_name(self.code())
    }
}

/// Why the machine faulted (it waits for `ack` then `start`).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", content = "detail", rename_all = "snake_case")]
pub enum FaultReason {
    /// `stop` from an operator.
    OperatorStop,
    /// SIGTERM/SIGINT.
    Signal,
    /// The servo rejected, aborted or expired a motion, or a move never ended.
    Servo(String),
    /// Contact where none was expected.
    UnexpectedContact(String),
    /// The PG70 failed or did not answer.
    Gripper(String),
    /// The ledger could not be written: nothing may move until the tray is known again.
    Ledger(String),
    /// A port (service) failed.
    Port(String),
    /// A step that cannot go on safely by itself.
    Task(String),
    /// A supervisor came up where an earlier one left work (the ledger's last intent); it moves
    /// only after `ack` and `start`.
    Restarted(String),
}

impl std::fmt::Display for FaultReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::OperatorStop => write!(f, "stopped by an operator"),
            Self::Signal => write!(f, "stopped by a signal"),
            Self::Servo(d) => write!(f, "servo: {d}"),
            Self::UnexpectedContact(d) => write!(f, "unexpected contact: {d}"),
            Self::Gripper(d) => write!(f, "gripper: {d}"),
            Self::Ledger(d) => write!(f, "ledger: {d}"),
            Self::Port(d) => write!(f, "port: {d}"),
            Self::Task(d) => write!(f, "{d}"),
            Self::Restarted(d) => write!(f, "restarted after: {d}"),
        }
    }
}

/// Why picking ended (the report's stop reason).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", content = "detail", rename_all = "snake_case")]
pub enum PickingEnd {
    /// No object left on the table.
    TableClear,
    /// The remaining objects fit nowhere on the tray.
    TrayFull(usize),
    /// `max_objects` on the tray.
    MaxObjects(usize),
    /// Too many failed attempts in a row.
    FailedInARow(usize),
    /// No planned grasp is reachable.
    NothingReachable(u32),
    /// Objects, but no feasible grasp.
    NoGrasp(String),
    /// An operator asked to unpack.
    UnpackRequested,
}

impl std::fmt::Display for PickingEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TableClear => write!(f, "the table is clear"),
            Self::TrayFull(n) => write!(
                f,
                "tray full: {n} reachable object(s) fit nowhere on the tray"
            ),
            Self::MaxObjects(n) => write!(f, "{n} objects on the tray (--max-objects)"),
            Self::FailedInARow(n) => write!(f, "{n} failed attempts in a row"),
            Self::NothingReachable(n) => write!(
                f,
                "none of the {n} objects' planned grasps is reachable in the task configuration and away from the failed grasps"
            ),
            Self::NoGrasp(r) => write!(f, "no grasp planned: {r}"),
            Self::UnpackRequested => write!(f, "an operator asked to unpack"),
        }
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", content = "detail", rename_all = "snake_case")]
pub enum RunEnd {
    /// Everything picked was unpacked.
    Completed,
    /// Objects stayed on the tray (a person was asked to clear them).
    LeftOnTray(usize),
    /// A fault ended it.
    Faulted(FaultReason),
}

/// Robot-time timeouts of the waiting states, s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeouts {
    /// A frame captured after the look began.
    pub frame_s: f64,
    /// A planner answer.
    pub planner_s: f64,
    /// A jaw motion's end.
    pub jaws_s: f64,
    /// The PG70's reference run.
    pub reference_s: f64,
    /// The person's pull at the handover.
    pub handover_s: f64,
    /// Slack of a move beyond its planned duration (plus 20 %).
    pub motion_slack_s: f64,
}

impl Default for Timeouts {
    fn default() -> Self {
        Self {
            frame_s: 5.0,
            planner_s: 10.0,
            jaws_s: 5.0,
            reference_s: 10.0,
            handover_s: 30.0,
            motion_slack_s: 2.0,
        }
    }
}

/// How the machine runs.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// `GRASP_METHOD_*`.
    pub method: u32,
    /// Take a second frame a stereo baseline away for the heights.
    pub stereo: bool,
    /// Stop picking once this many objects are on the tray.
    pub max_objects: usize,
    /// An object that fits nowhere stays on the table and the next is tried (`[place] mode`).
    pub skip_unfit: bool,
    /// Grip force per jaw, N.
    pub grip_force_n: f64,
    /// After unpacking with objects left, wait for `confirm-cleared` (service mode); else end
    /// the run with them listed.
    pub wait_for_clearing: bool,
    /// Robot-time timeouts.
    pub timeouts: Timeouts,
}

/// Counts of the status (per run).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Counts {
    /// Objects in the newest plan.
    pub seen: u32,
    /// Objects gripped.
    pub grasped: u32,
    /// Objects placed.
    pub placed: u32,
    /// Objects handed over.
    pub handed_over: u32,
    /// Failures by outcome code.
    #[serde(skip)]
    pub failed: [u32; OUTCOME_SLOTS],
}

/// Where a recovery move goes, and what comes after it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum RecoverMove {
    /// Up to travel height and to the start pose.
    ToStart,
    /// Straight up to travel height.
    Up,
    /// Back up to the guarded start over the tray object.
    BackOff,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RunPhase {
    Idle,
    Picking,
    Unpacking,
}

/// The object on the table being handled.
#[derive(Debug, Clone)]
struct Attempt {
    row: usize,
    choice: Choice,
    model: PlaceModel,
    placement: PlaceResponse,
    opening_m: f64,
    grip_width_m: f64,
    /// The object as the plan modelled it: its min-area box on the table (for the ledger).
    model_box_table_m: Option<[f64; 8]>,
    /// Its thumbnail (PNG) from the planned frame, kept with the ledger once it is in hand.
    thumbnail_png: Option<Vec<u8>>,
    /// The thumbnail's file name once kept.
    thumbnail: Option<String>,
}

/// The tray object being unpacked.
#[derive(Debug, Clone)]
struct Unpacking {
    entry: LedgerEntry,
    gap: usize,
    row: Option<usize>,
    /// Not taken at the handover: on its way back to its slot.
    returning: bool,
}

/// The look in progress.
#[derive(Debug, Clone, Default)]
struct Look {
    first_seq: Option<u64>,
    second_seq: Option<u64>,
    first: Option<GraspResponse>,
    plan: Option<GraspResponse>,
    excluded: Vec<usize>,
    /// Object of the choice waiting for its placement.
    pending: Option<(Choice, PlaceModel)>,
}

/// A move in flight.
#[derive(Debug, Clone)]
struct MoveRun {
    planned: PlannedMove,
    watch_jaws: bool,
    next_jaw_check_ns: u64,
    /// The jaws were found empty: held, waiting for rest.
    dropped: bool,
    /// Largest trajectory time seen, s (which waypoints are behind).
    t_s: f64,
}

/// What a state waits on.
#[derive(Debug, Clone)]
enum Activity {
    Instant,
    Operator,
    Move(Box<MoveRun>),
    Jaws,
    MoveAndJaws {
        mv: Box<MoveRun>,
        moved: Option<Box<Outcome>>,
        jaws: Option<JawsEnd>,
    },
    Frame {
        after_ns: u64,
    },
    Grasp,
    Place,
    Pull,
    Rest,
    /// Paused: ends once the arm is at rest and `resume` came.
    Resume,
    /// Jogging: steps while `jog` commands keep coming.
    Jog,
}

/// How an activity ended: the input of a state's exits.
#[derive(Debug, Clone, PartialEq)]
enum Outcome {
    Done,
    Moved,
    Contact { z_m: f64, force_n: f64 },
    MoveFailed(Failure, String),
    JawsEmpty,
    Jaws(JawsEnd),
    Frame(u64),
    Grasp(Box<GraspResponse>),
    Place(Box<PlaceResponse>),
    Planner(Failure, String),
    Pulled,
    TimedOut,
    AtRest,
}

enum Entry {
    Wait(Activity, Option<f64>),
    Go(StateKind),
}

/// An open report phase.
#[derive(Debug, Clone)]
struct OpenPhase {
    kind: StateKind,
    object: Option<usize>,
    start_ns: u64,
    wall: Instant,
}

/// The application state machine.
pub struct Machine {
    task: Task,
    settings: Settings,
    ledger: Ledger,
    state: StateKind,
    activity: Activity,
    deadline_ns: Option<u64>,
    now_ns: u64,
    phase: RunPhase,
    after_to_start: StateKind,
    // pause / stop
    paused_from: Option<StateKind>,
    resume_requested: bool,
    resume_trim: usize,
    fault: Option<FaultReason>,
    acked: bool,
    // the run
    run: u32,
    t0_ns: u64,
    rows: Vec<ObjectRow>,
    /// The set packer's plan at this run's first placement (for the report).
    tray_plan: Option<TrayPlan>,
    look: Look,
    attempt: Option<Attempt>,
    unpack: Option<Unpacking>,
    unpack_queue: Vec<u64>,
    unpack_requested: bool,
    recover_move: RecoverMove,
    recover_then: StateKind,
    /// Open the jaws to this before the recovery move (let go of what they hold).
    recover_open_m: Option<f64>,
    /// After a restart: the ledger's entry of the object the jaws still hold (placed in its slot
    /// by the recovery).
    resume_entry: Option<LedgerEntry>,
    in_hand: Option<Carry>,
    in_contact: bool,
    failed_at: Vec<[f64; 2]>,
    failed_in_a_row: usize,
    picking_end: Option<PickingEnd>,
    run_end: Option<RunEnd>,
    report_due: bool,
    tallest_m: f64,
    counts: Counts,
    last_error: String,
    jaw_opening_m: f64,
    phases: Vec<Phase>,
    open_phase: Option<OpenPhase>,
    samples: Vec<Sample>,
    stats_base: Option<(u64, u64)>,
    last_stats: (u64, u64),
    jog: jogging::JogSession,
    jog_setup: Option<Box<crate::jog::JogSetup>>,
}

/// What a finished run leaves for its report.
#[derive(Debug, Clone)]
pub struct RunRecord {
    /// Run number.
    pub run: u32,
    /// Attempt rows.
    pub rows: Vec<ObjectRow>,
    /// Phases (robot time from the run's start).
    pub phases: Vec<Phase>,
    /// TCP samples.
    pub samples: Vec<Sample>,
    /// Why picking ended.
    pub picking_end: Option<PickingEnd>,
    /// How the run ended.
    pub end: RunEnd,
    /// Robot time of the run, s.
    pub total_robot_s: f64,
    /// Servo rejections and speed-override cycles during the run.
    pub servo_rejections: u64,
    /// Speed-override cycles.
    pub speed_overrides: u64,
    /// Objects left on the tray.
    pub left_on_tray: usize,
    /// Every placement of the ledger (for the tray picture).
    pub placed_history: Vec<LedgerEntry>,
    /// The set packer's plan at the run's first placement.
    pub tray_plan: Option<TrayPlan>,
}

impl Machine {
    /// A machine attached to a cell: idle, with the tray as the ledger says.
    pub fn new(task: Task, settings: Settings, ledger: Ledger) -> Self {
        Self {
            task,
            settings,
            ledger,
            state: StateKind::Idle,
            activity: Activity::Operator,
            deadline_ns: None,
            now_ns: 0,
            phase: RunPhase::Idle,
            after_to_start: StateKind::Look,
            paused_from: None,
            resume_requested: false,
            resume_trim: 0,
            fault: None,
            acked: false,
            run: 0,
            t0_ns: 0,
            rows: Vec::new(),
            tray_plan: None,
            look: Look::default(),
            attempt: None,
            unpack: None,
            unpack_queue: Vec::new(),
            unpack_requested: false,
            recover_move: RecoverMove::ToStart,
            recover_then: StateKind::Look,
            recover_open_m: None,
            resume_entry: None,
            in_hand: None,
            in_contact: false,
            failed_at: Vec::new(),
            failed_in_a_row: 0,
            picking_end: None,
            run_end: None,
            report_due: false,
            tallest_m: 0.0,
            counts: Counts::default(),
            last_error: String::new(),
            jaw_opening_m: f64::NAN,
            phases: Vec::new(),
            open_phase: None,
            samples: Vec::new(),
            stats_base: None,
            last_stats: (0, 0),
            jog: jogging::JogSession::default(),
            jog_setup: None,
        }
    }

    /// The current state.
    pub fn state(&self) -> StateKind {
        self.state
    }

    /// The fault, while faulted.
    pub fn fault(&self) -> Option<&FaultReason> {
        self.fault.as_ref()
    }

    /// The ledger.
    pub fn ledger(&self) -> &Ledger {
        &self.ledger
    }

    /// The task model.
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// Counts of the current run.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// Attempt rows of the current run.
    pub fn rows(&self) -> &[ObjectRow] {
        &self.rows
    }

    /// Why picking ended in this run.
    pub fn picking_end(&self) -> Option<&PickingEnd> {
        self.picking_end.as_ref()
    }

    /// The status snapshot (`supervisor/status`).
    pub fn status(&self) -> SupervisorStatus {
        let mut s = SupervisorStatus {
            robot_time_ns: self.now_ns,
            state: self.state.code(),
            paused: u32::from(self.state == StateKind::Paused),
            object: self.current_object().map_or(-1, |i| i as i32),
            run: self.run,
            seen: self.counts.seen,
            grasped: self.counts.grasped,
            placed: self.counts.placed,
            handed_over: self.counts.handed_over,
            failed: self.counts.failed,
            ledger_records: self.ledger.entries().len() as u32,
            jaw_opening_m: self.jaw_opening_m,
            ..SupervisorStatus::default()
        };
        s.set_phase(&self.describe());
        let err = match (&self.fault, &self.run_end) {
            (Some(f), _) => f.to_string(),
            _ => self.last_error.clone(),
        };
        s.set_last_error(&err);
        if let Some(r) = &self.ledger.replay().last {
            s.set_last_intent(&r.describe());
        }
        s
    }

    fn current_object(&self) -> Option<usize> {
        match self.phase {
            RunPhase::Picking => self.attempt.as_ref().map(|a| a.row),
            RunPhase::Unpacking => self.unpack.as_ref().and_then(|u| u.row),
            RunPhase::Idle => None,
        }
    }

    fn describe(&self) -> String {
        let base = match self.state {
            StateKind::Paused => format!(
                "paused in {}",
                self.paused_from.map_or("?", StateKind::name)
            ),
            StateKind::Faulted => format!(
                "faulted{}",
                if self.acked {
                    " (acknowledged: start to recover)"
                } else {
                    " (ack, then start)"
                }
            ),
            StateKind::Done => match &self.run_end {
                Some(RunEnd::Completed) => "done: every object handed over".to_string(),
                Some(RunEnd::LeftOnTray(n)) => format!("done: {n} object(s) left on the tray"),
                Some(RunEnd::Faulted(f)) => format!("done after a fault: {f}"),
                None => "done".to_string(),
            },
            s => s.name().replace('_', " "),
        };
        match (self.phase, &self.attempt, &self.unpack) {
            (RunPhase::Picking, Some(a), _) if !self.state.is_resting() => {
                format!("{base}: object {}", a.row + 1)
            }
            (RunPhase::Unpacking, _, Some(u)) if !self.state.is_resting() => {
                format!("{base}: tray object {}", u.entry.id)
            }
            _ => base,
        }
    }
}
