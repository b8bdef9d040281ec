//! The ports through which the application state machine talks to the world: the arm (motion and
//! stops), the PG70, the planners, the camera, and an observer for events. The machine never
//! touches a service, a device or a clock directly, so its unit tests drive every branch with
//! fakes (`machine/tests.rs`), and `cell.rs` implements the ports over the real services
//! (`tidyarm-client`) for a running cell, simulated or real.
//!
//! Every port call is non-blocking in robot time: it starts something or reports how it went.
//! Waiting is the machine's business (a state's activity, with a timeout in robot time).

use shared_types::grasp::GraspResponse;
use shared_types::motion::MotionCommand;
use shared_types::place::{PlaceRequest, PlaceResponse};
use shared_types::state::RobotState;

/// A port operation failed (transport, device): the machine faults with this text.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct PortError(pub String);

impl PortError {
    /// A port error from anything printable.
    pub fn new(what: impl std::fmt::Display) -> Self {
        Self(what.to_string())
    }
}

/// What the servo says about the motion the machine started last.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotionProgress {
    /// Sent; the servo has not started it yet.
    Pending,
    /// Running; `t_s` on the servo's trajectory clock.
    Running {
        /// Trajectory time, s.
        t_s: f64,
    },
    /// Decelerating (a stop, the guard, an expiry).
    Stopping,
    /// Reached its last knot, at rest.
    Finished,
    /// The force guard stopped it; at rest.
    Guard {
        /// TCP position (base) where it triggered, m.
        tcp_pos_m: [f64; 3],
        /// Force at the trigger, N.
        force_n: f64,
    },
    /// Stopped smoothly before its end (`shared_types::state::stop_cause`); at rest.
    Stopped {
        /// Stop cause code.
        cause: u32,
    },
    /// The servo rejected it whole; nothing moved.
    Rejected {
        /// `RejectReason` name.
        reason: &'static str,
    },
    /// Aborted at once (monitor mode, drives off, quality unacceptable).
    Aborted {
        /// Stop cause code.
        cause: u32,
    },
}

/// The arm: `robot/state`, `robot/motion` and `robot/stop`.
pub trait MotionPort {
    /// The newest robot state (robot time, joints, forces, servo faults).
    fn state(&self) -> Option<RobotState>;
    /// Sends a motion (a `Trajectory` then `Append`s); it replaces the previous one as the
    /// motion `progress` reports on, and is kept alive while it runs.
    fn begin(&mut self, commands: &[MotionCommand]) -> Result<(), PortError>;
    /// How the last motion is doing.
    fn progress(&self) -> MotionProgress;
    /// Stops keeping the last motion alive (it has ended, or the machine gives it up).
    fn forget(&mut self);
    /// A smooth stop on the path, no latch (`robot/stop` Hold): `pause`.
    fn hold(&mut self) -> Result<(), PortError>;
    /// A smooth stop that latches at the servo until acknowledged (`robot/stop` Stop): `stop`.
    fn stop(&mut self) -> Result<(), PortError>;
    /// Clears the servo's latched faults (`robot/stop` AckFaults): `ack`.
    fn ack_faults(&mut self) -> Result<(), PortError>;
    /// The lease of the motions sent from now on and of their keep-alives, s of robot time
    /// (`None`: the port's own, `[supervisor] lease_s`): jogging's is shorter.
    fn set_lease_s(&mut self, _lease_s: Option<f64>) {}
}

/// How a jaw motion ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JawsEnd {
    /// The target opening was reached, m.
    Reached(f64),
    /// The jaws were blocked (by the object), m.
    Blocked(f64),
}

/// A PG70 state reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JawsReading {
    /// Opening, m (NaN if the module did not say).
    pub opening_m: f64,
    /// Referenced since power-on.
    pub referenced: bool,
    /// Error code (0 = none).
    pub error: u8,
}

/// The PG70. The commands only send (the machine steps while the arm moves and the servo's
/// lease runs: it never waits for the serial line then); the module's refusal of one comes back
/// as the error of a later [`poll_end`](Self::poll_end) or [`reading`](Self::reading), a silent
/// module as a jaw motion that never ends (the state's timeout).
pub trait GripperPort {
    /// Starts the reference run.
    fn reference(&mut self) -> Result<(), PortError>;
    /// Starts a move to `opening_m`.
    fn move_to(&mut self, opening_m: f64) -> Result<(), PortError>;
    /// Starts closing with `force_n` per jaw.
    fn grip(&mut self, force_n: f64) -> Result<(), PortError>;
    /// Stops the jaws.
    fn stop(&mut self) -> Result<(), PortError>;
    /// Reads the state now (blocks for the module's answer: only where no motion runs).
    fn read(&mut self) -> Result<JawsReading, PortError>;
    /// Asks for the state without waiting; the answer comes through [`reading`](Self::reading).
    fn request_reading(&mut self) -> Result<(), PortError>;
    /// The newest state that arrived since the last call, if any (never blocks).
    fn reading(&mut self) -> Result<Option<JawsReading>, PortError>;
    /// The end of the current jaw motion, if it came.
    fn poll_end(&mut self) -> Result<Option<JawsEnd>, PortError>;
    /// Drops motion ends that arrived before the next command (a late impulse of the previous
    /// motion must not end the next one).
    fn discard_ends(&mut self) -> Result<(), PortError>;
}

/// Why a planner request failed.
#[derive(Debug, Clone, PartialEq)]
pub enum PlannerFailure {
    /// No answer within the timeout (robot time).
    Timeout,
    /// The planner no longer holds the frame.
    FrameGone,
    /// The request could not be sent or the answer not read.
    Transport(String),
}

/// `planner/grasp` and `planner/place`.
pub trait PlannerPort {
    /// Asks for the grasp plan of frame `frame` (with `frame2` for heights).
    fn request_grasp(
        &mut self,
        frame: u64,
        frame2: Option<u64>,
        method: u32,
        now_ns: u64,
    ) -> Result<(), PortError>;
    /// The answer to the last grasp request, if it came.
    fn poll_grasp(&mut self, now_ns: u64) -> Option<Result<GraspResponse, PlannerFailure>>;
    /// Asks for a placement.
    fn request_place(&mut self, req: PlaceRequest, now_ns: u64) -> Result<(), PortError>;
    /// The answer to the last placement request, if it came.
    fn poll_place(&mut self, now_ns: u64) -> Option<Result<PlaceResponse, PlannerFailure>>;
}

/// `camera/frame`.
pub trait CameraPort {
    /// The sequence number of the first frame captured at or after `robot_time_ns`, if one has
    /// arrived.
    fn frame_since(&mut self, robot_time_ns: u64) -> Result<Option<u64>, PortError>;

    /// A thumbnail of a recent frame (`seq`) around a min-area box in pixels (centre x, y, size
    /// w, h, angle in degrees, as the planner reports it): PNG bytes, or `None` when the frame is
    /// no longer held (a camera without pixels keeps none).
    fn thumbnail_png(&mut self, _seq: u64, _box_px: [f64; 5]) -> Option<Vec<u8>> {
        None
    }
}

/// Observers of what happens (`supervisor/events`, the log).
pub trait EventSink {
    /// One event ([`shared_types::supervisor::event_kind`]) with its JSON body.
    fn emit(
        &mut self,
        kind: u32,
        object: Option<usize>,
        robot_time_ns: u64,
        body: serde_json::Value,
    );
}

/// The ports of one machine step.
pub struct Io<'a> {
    /// The arm.
    pub motion: &'a mut dyn MotionPort,
    /// The PG70.
    pub gripper: &'a mut dyn GripperPort,
    /// The planners.
    pub planner: &'a mut dyn PlannerPort,
    /// The camera.
    pub camera: &'a mut dyn CameraPort,
    /// Observers.
    pub events: &'a mut dyn EventSink,
}
