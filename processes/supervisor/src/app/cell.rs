//! The ports of the state machine over a running cell's services and devices (`tidyarm-client`):
//! `robot/state` + `robot/motion` (the motion client, a lockstep participant when a simulator
//! runs the clock), `robot/stop`, `planner/grasp` + `planner/place`, `camera/frame`,
//! `supervisor/events`, and the PG70 on `gripper.serial_device` (a real serial port, or the
//! simulator's PTY — the same code either way).

use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use shared_types::frame::{FrameHeader, FrameSubscriber, frame_subscriber, open_camera_frame};
use shared_types::grasp::{GRASP_FLAG_TWO_FRAMES, GraspRequest, GraspResponse};
use shared_types::pg70::Reply;
use shared_types::place::{PlaceRequest, PlaceResponse};
use shared_types::services::PubSub;
use shared_types::state::RobotState;
use shared_types::supervisor::{SupervisorEvent, open_supervisor_events};
use std::collections::VecDeque;
use std::time::Duration;
use tidyarm_client::gripper::{Gripper, GripperState};
use tidyarm_client::motion::{MotionClient, MotionStatus, MotionTicket};
use tidyarm_client::planner::{PendingGrasp, PendingPlace, PlannerClient, PlannerError};
use tidyarm_client::stop::StopClient;

use super::ports::{
    CameraPort, EventSink, GripperPort, JawsEnd, JawsReading, MotionPort, MotionProgress,
    PlannerFailure, PlannerPort, PortError,
};

/// The arm: the motion client and `robot/stop`.
pub struct CellMotion {
    /// The motion client (ticked by the service loop).
    pub client: MotionClient,
    stop: StopClient,
    ticket: Option<MotionTicket>,
    /// The client's own lease (`[supervisor] lease_s`), s.
    lease_s: f64,
}

impl CellMotion {
    /// Over an open motion client and stop client.
    pub fn new(client: MotionClient, stop: StopClient) -> Self {
        Self {
            lease_s: client.options().lease_s,
            client,
            stop,
            ticket: None,
        }
    }
}

impl MotionPort for CellMotion {
    fn set_lease_s(&mut self, lease_s: Option<f64>) {
        self.client.set_lease_s(lease_s.unwrap_or(self.lease_s));
    }

    fn state(&self) -> Option<RobotState> {
        self.client.latest().copied()
    }

    fn begin(&mut self, commands: &[shared_types::motion::MotionCommand]) -> Result<(), PortError> {
        let t = self.client.begin(commands).map_err(PortError::new)?;
        self.ticket = Some(t);
        Ok(())
    }

    fn progress(&self) -> MotionProgress {
        let Some(t) = &self.ticket else {
            return MotionProgress::Finished;
        };
        match self.client.status(t) {
            MotionStatus::Pending => MotionProgress::Pending,
            MotionStatus::Running { traj_time_s, .. } => {
                MotionProgress::Running { t_s: traj_time_s }
            }
            MotionStatus::Stopping { .. } => MotionProgress::Stopping,
            MotionStatus::GuardTriggered { at_rest: false, .. } => MotionProgress::Stopping,
            MotionStatus::Finished { .. } => MotionProgress::Finished,
            MotionStatus::GuardTriggered {
                tcp_pos_m, force_n, ..
            } => MotionProgress::Guard { tcp_pos_m, force_n },
            MotionStatus::Stopped { cause } => MotionProgress::Stopped { cause },
            MotionStatus::Rejected { reason, .. } => MotionProgress::Rejected {
                reason: reason.map_or("unknown", |r| r.name()),
            },
            MotionStatus::Aborted { cause } => MotionProgress::Aborted { cause },
        }
    }

    fn forget(&mut self) {
        self.client.forget();
    }

    fn hold(&mut self) -> Result<(), PortError> {
        let now = self.client.robot_time_ns();
        // robot/stop first (never behind motion traffic), then a Hold on robot/motion behind
        // whatever trajectory is still queued there, so a motion sent just before cannot start
        // after the pause.
        self.stop.hold(now).map_err(PortError::new)?;
        self.client.hold().map_err(PortError::new)
    }

    fn stop(&mut self) -> Result<(), PortError> {
        let now = self.client.robot_time_ns();
        self.stop.stop(now).map(|_| ()).map_err(PortError::new)
    }

    fn ack_faults(&mut self) -> Result<(), PortError> {
        let now = self.client.robot_time_ns();
        self.stop
            .ack_faults(now)
            .map(|_| ())
            .map_err(PortError::new)
    }
}

/// The PG70 on its serial line.
pub struct CellGripper {
    drv: Gripper,
    ends: VecDeque<JawsEnd>,
    reading: Option<JawsReading>,
}

impl CellGripper {
    /// Over an open gripper.
    pub fn new(drv: Gripper) -> Self {
        Self {
            drv,
            ends: VecDeque::new(),
            reading: None,
        }
    }

    fn collect(&mut self, replies: Vec<Reply>) -> Result<(), PortError> {
        for r in replies {
            tracing::debug!(target: "supervisor::pg70", "{r:?}");
            match r {
                Reply::PosReached { position_mm } => {
                    self.ends
                        .push_back(JawsEnd::Reached(f64::from(position_mm) * 1e-3));
                }
                Reply::MoveBlocked { position_mm } => {
                    self.ends
                        .push_back(JawsEnd::Blocked(f64::from(position_mm) * 1e-3));
                }
                Reply::State { .. } => {
                    if let Some(st) = GripperState::from_reply(&r) {
                        self.reading = Some(JawsReading {
                            opening_m: st.opening_m,
                            referenced: st.referenced(),
                            error: st.error,
                        });
                    }
                }
                Reply::Error { code } => {
                    return Err(PortError(format!(
                        "the PG70 on {} reports error {code:#04x}",
                        self.drv.path().display()
                    )));
                }
                Reply::Failed { command, code } => {
                    return Err(PortError(format!(
                        "the PG70 on {} refused command {command:#04x} with code {code:#04x}",
                        self.drv.path().display()
                    )));
                }
                _ => {}
            }
        }
        Ok(())
    }
}

impl GripperPort for CellGripper {
    fn reference(&mut self) -> Result<(), PortError> {
        self.drv.send_reference().map_err(PortError::new)
    }

    fn move_to(&mut self, opening_m: f64) -> Result<(), PortError> {
        self.drv
            .send_move(opening_m, None, None)
            .map_err(PortError::new)
    }

    fn grip(&mut self, force_n: f64) -> Result<(), PortError> {
        self.drv.send_grip(force_n, None).map_err(PortError::new)
    }

    fn stop(&mut self) -> Result<(), PortError> {
        self.drv.send_stop().map_err(PortError::new)
    }

    fn read(&mut self) -> Result<JawsReading, PortError> {
        let s: GripperState = self.drv.state().map_err(PortError::new)?;
        // The request kept the spontaneous messages that arrived meanwhile.
        let events = self.drv.take_events();
        self.collect(events)?;
        Ok(JawsReading {
            opening_m: s.opening_m,
            referenced: s.referenced(),
            error: s.error,
        })
    }

    fn request_reading(&mut self) -> Result<(), PortError> {
        self.drv.send_get_state().map_err(PortError::new)
    }

    fn reading(&mut self) -> Result<Option<JawsReading>, PortError> {
        let events = self.drv.take_events();
        self.collect(events)?;
        let fresh = self.drv.poll(Duration::ZERO).map_err(PortError::new)?;
        self.collect(fresh)?;
        Ok(self.reading.take())
    }

    fn poll_end(&mut self) -> Result<Option<JawsEnd>, PortError> {
        let events = self.drv.take_events();
        self.collect(events)?;
        let fresh = self.drv.poll(Duration::ZERO).map_err(PortError::new)?;
        self.collect(fresh)?;
        Ok(self.ends.pop_front())
    }

    fn discard_ends(&mut self) -> Result<(), PortError> {
        let _ = self.drv.take_events();
        while !self
            .drv
            .poll(Duration::ZERO)
            .map_err(PortError::new)?
            .is_empty()
        {}
        self.ends.clear();
        Ok(())
    }
}

/// The planners.
pub struct CellPlanner {
    client: PlannerClient,
    timeout_s: f64,
    grasp: Option<PendingGrasp>,
    place: Option<PendingPlace>,
}

impl CellPlanner {
    /// Over an open planner client; requests time out after `timeout_s` of robot time.
    pub fn new(client: PlannerClient, timeout_s: f64) -> Self {
        Self {
            client,
            timeout_s,
            grasp: None,
            place: None,
        }
    }
}

fn failure(e: PlannerError) -> PlannerFailure {
    match e {
        PlannerError::Timeout { .. } => PlannerFailure::Timeout,
        PlannerError::FrameGone { .. } => PlannerFailure::FrameGone,
        e => PlannerFailure::Transport(e.to_string()),
    }
}

impl PlannerPort for CellPlanner {
    fn request_grasp(
        &mut self,
        frame: u64,
        frame2: Option<u64>,
        method: u32,
        now_ns: u64,
    ) -> Result<(), PortError> {
        let req = GraspRequest {
            frame_seq: frame,
            frame2_seq: frame2.unwrap_or(0),
            flags: if frame2.is_some() {
                GRASP_FLAG_TWO_FRAMES
            } else {
                0
            },
            method,
            ..GraspRequest::default()
        };
        let p = self
            .client
            .request_grasp(req, now_ns, self.timeout_s)
            .map_err(PortError::new)?;
        self.grasp = Some(p);
        Ok(())
    }

    fn poll_grasp(&mut self, now_ns: u64) -> Option<Result<GraspResponse, PlannerFailure>> {
        let p = self.grasp.as_mut()?;
        let r = self.client.poll_grasp(p, now_ns)?;
        self.grasp = None;
        Some(r.map_err(failure))
    }

    fn request_place(&mut self, req: PlaceRequest, now_ns: u64) -> Result<(), PortError> {
        let p = self
            .client
            .request_place(req, now_ns, self.timeout_s)
            .map_err(PortError::new)?;
        self.place = Some(p);
        Ok(())
    }

    fn poll_place(&mut self, now_ns: u64) -> Option<Result<PlaceResponse, PlannerFailure>> {
        let p = self.place.as_mut()?;
        let r = self.client.poll_place(p, now_ns)?;
        self.place = None;
        Some(r.map_err(failure))
    }
}

/// Frames whose pixels the camera port keeps (for the placed objects' thumbnails).
const PIXEL_FRAMES: usize = 8;

/// `camera/frame`: which frames have been captured when, and the pixels of the last few.
pub struct CellCamera {
    _service: shared_types::frame::FrameService,
    frames: FrameSubscriber,
    /// (sequence, capture robot time) of recent frames, oldest first.
    seen: VecDeque<(u64, u64)>,
    /// The last [`PIXEL_FRAMES`] frames with their pixels, oldest first (buffers reused).
    pixels: VecDeque<(FrameHeader, Vec<u8>)>,
}

impl CellCamera {
    /// Subscribes `camera/frame`.
    pub fn open(node: &Node<ipc::Service>) -> Result<Self, PortError> {
        let svc = open_camera_frame(node).map_err(PortError::new)?;
        let frames = frame_subscriber(&svc).map_err(PortError::new)?;
        Ok(Self {
            _service: svc,
            frames,
            seen: VecDeque::new(),
            pixels: VecDeque::with_capacity(PIXEL_FRAMES),
        })
    }
}

impl CameraPort for CellCamera {
    fn frame_since(&mut self, robot_time_ns: u64) -> Result<Option<u64>, PortError> {
        while let Some(f) = self
            .frames
            .receive()
            .map_err(|e| PortError(format!("unable to receive camera/frame since {e:?}")))?
        {
            let h = *f.user_header();
            self.seen.push_back((h.seq, h.capture_robot_time_ns));
            if self.seen.len() > 64 {
                self.seen.pop_front();
            }
            let mut buf = if self.pixels.len() >= PIXEL_FRAMES {
                self.pixels.pop_front().map(|(_, b)| b).unwrap_or_default()
            } else {
                Vec::new()
            };
            buf.clear();
            buf.extend_from_slice(f.payload());
            self.pixels.push_back((h, buf));
        }
        Ok(self
            .seen
            .iter()
            .find(|(_, t)| *t >= robot_time_ns)
            .map(|(s, _)| *s))
    }

    fn thumbnail_png(&mut self, seq: u64, box_px: [f64; 5]) -> Option<Vec<u8>> {
        let (h, px) = self.pixels.iter().find(|(h, _)| h.seq == seq)?;
        super::thumbnail::thumbnail_png(h, px, box_px)
    }
}

/// `supervisor/events` and the log.
pub struct CellEvents {
    _service: PubSub<SupervisorEvent>,
    publisher: Publisher<ipc::Service, SupervisorEvent, ()>,
    seq: u64,
}

impl CellEvents {
    /// Opens the publisher.
    pub fn open(node: &Node<ipc::Service>) -> Result<Self, PortError> {
        let svc = open_supervisor_events(node).map_err(PortError::new)?;
        let publisher = svc
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| PortError(format!("unable to publish supervisor/events since {e:?}")))?;
        Ok(Self {
            _service: svc,
            publisher,
            seq: 0,
        })
    }
}

impl EventSink for CellEvents {
    fn emit(
        &mut self,
        kind: u32,
        object: Option<usize>,
        robot_time_ns: u64,
        body: serde_json::Value,
    ) {
        self.seq += 1;
        let e = SupervisorEvent::new(
            kind,
            self.seq,
            robot_time_ns,
            object.map_or(-1, |i| i as i32),
            &body,
        );
        tracing::debug!(target: "supervisor::events", kind = e.kind_name(), "{}", e.json_text());
        if let Err(err) = self.publisher.send_copy(e) {
            tracing::warn!("unable to publish a supervisor event since {err:?}");
        }
    }
}
