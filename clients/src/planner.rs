//! The planner client: `planner/grasp` and `planner/place` request–response (DESIGN.md §4),
//! non-blocking, with timeouts in **robot time** (DESIGN.md §3) and a typed
//! [`PlannerError::FrameGone`].
//!
//! A request is sent once and polled: [`PlannerClient::poll_grasp`] returns `None` until the
//! answer is there (or the request failed). It resends by itself when the planner could not have
//! answered yet:
//! * a `FrameGone` whose `newest_seq` is below the requested frame: the planner has not taken that
//!   frame off `camera/frame` yet (a `FrameGone` naming a frame older than its newest means the
//!   frame is gone for good: [`PlannerError::FrameGone`]);
//! * no planner was connected when it was sent, or the planner dropped the request unanswered (a
//!   restarted planner keeps no state that matters, DESIGN.md §4).
//!
//! Resends are spaced by [`RESEND_GAP`] of wall time (the planner's own pace, not protocol time).
//!
//! ```no_run
//! use shared_types::grasp::GraspRequest;
//! use shared_types::ipc::{IpcSetup, create_node};
//! use tidyarm_client::planner::PlannerClient;
//!
//! let node = create_node(&IpcSetup::new("tidyarm_").config().unwrap(), "supervisor").unwrap();
//! let mut planner = PlannerClient::open(&node).unwrap();
//! let now_ns = 12_000_000_000; // the newest RobotState's robot time
//! let req = GraspRequest { frame_seq: 41, ..GraspRequest::default() };
//! let mut pending = planner.request_grasp(req, now_ns, 5.0).unwrap();
//! let robot_time_ns = || now_ns; // from the motion client, as robot time advances
//! let plan = loop {
//!     if let Some(answer) = planner.poll_grasp(&mut pending, robot_time_ns()) {
//!         break answer; // Ok(plan), or FrameGone / Timeout / Refused
//!     }
//!     // ... tick the clock, watch the robot ...
//! };
//! ```

use std::time::{Duration, Instant};

use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::prelude::*;
use shared_types::clock::{monotonic_ns, s_to_ns};
use shared_types::grasp::{
    GRASP_FLAG_LATEST, GRASP_FLAG_TWO_FRAMES, GraspRequest, GraspResponse, GraspService,
    GraspStatus, PLANNER_GRASP, open_planner_grasp,
};
use shared_types::ipc::IpcError;
use shared_types::place::{
    CLEARANCE_CONFIG, PLACE_KIND_SET, PLACE_KIND_SET_GRIPPED, PLACE_MAX_BOXES, PLACE_SET_MAX_BOXES,
    PLANNER_PLACE, PlaceObject, PlaceRequest, PlaceResponse, PlaceService, PlaceStatus, PlacedBox,
    open_planner_place,
};

/// Wall time between a request that could not be answered yet and its resend.
pub const RESEND_GAP: Duration = Duration::from_millis(5);

/// Errors of the planner client.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// A service could not be opened.
    #[error("unable to open the planner client since {source}")]
    Open {
        /// Cause.
        #[source]
        source: IpcError,
    },
    /// The client port could not be created.
    #[error("unable to create a client port on {service} since {message}")]
    Port {
        /// Service.
        service: &'static str,
        /// iceoryx2's error.
        message: String,
    },
    /// A request could not be sent.
    #[error("unable to send request {request_id} on {service} since {message}")]
    Send {
        /// Service.
        service: &'static str,
        /// Request id.
        request_id: u64,
        /// iceoryx2's error.
        message: String,
    },
    /// A response could not be received.
    #[error("unable to receive the response to request {request_id} on {service} since {message}")]
    Receive {
        /// Service.
        service: &'static str,
        /// Request id.
        request_id: u64,
        /// iceoryx2's error.
        message: String,
    },
    /// The planner no longer holds a frame the request names.
    #[error(
        "unable to plan a grasp since the planner no longer holds frame {seq} (it holds {oldest}..={newest})"
    )]
    FrameGone {
        /// The frame that is gone.
        seq: u64,
        /// Oldest frame the planner holds.
        oldest: u64,
        /// Newest frame the planner holds.
        newest: u64,
    },
    /// No answer before the robot-time deadline.
    #[error(
        "unable to get an answer to request {request_id} on {service} since none came within {timeout_s} s of robot time ({attempts} attempt(s))"
    )]
    Timeout {
        /// Service.
        service: &'static str,
        /// Request id.
        request_id: u64,
        /// The timeout, s of robot time.
        timeout_s: f64,
        /// Requests sent.
        attempts: u32,
    },
    /// The planner answered with its `Error` status (bad request, planning error).
    #[error(
        "unable to get a plan for request {request_id} on {service} since the planner refused it: {reason}"
    )]
    Refused {
        /// Service.
        service: &'static str,
        /// Request id.
        request_id: u64,
        /// The planner's reason text.
        reason: String,
    },
    /// A set request lists more entries than the request can carry.
    #[error(
        "unable to plan the tray since {what} lists {n} entries, more than the {max} a request carries"
    )]
    TooMany {
        /// `placed` or `set`.
        what: &'static str,
        /// Entries given.
        n: usize,
        /// Capacity.
        max: usize,
    },
    /// The answer's status code is unknown (a planner of another version).
    #[error(
        "unable to read the answer to request {request_id} on {service} since its status {code} is unknown"
    )]
    BadStatus {
        /// Service.
        service: &'static str,
        /// Request id.
        request_id: u64,
        /// The raw status.
        code: u32,
    },
}

type GraspClient = Client<ipc::Service, GraspRequest, (), GraspResponse, ()>;
type PlaceClient = Client<ipc::Service, PlaceRequest, (), PlaceResponse, ()>;
type GraspPending = PendingResponse<ipc::Service, GraspRequest, (), GraspResponse, ()>;
type PlacePending = PendingResponse<ipc::Service, PlaceRequest, (), PlaceResponse, ()>;

/// Where a request stands between polls.
struct Flight<P> {
    pending: Option<P>,
    resend_at: Option<Instant>,
    done: bool,
}

impl<P> Flight<P> {
    fn new(p: P) -> Self {
        Self {
            pending: Some(p),
            resend_at: None,
            done: false,
        }
    }
    fn resend_later(&mut self) {
        self.pending = None;
        self.resend_at = Some(Instant::now() + RESEND_GAP);
    }
    fn resend_due(&self) -> bool {
        self.pending.is_none() && self.resend_at.is_none_or(|t| Instant::now() >= t)
    }
}

/// A grasp request in flight.
pub struct PendingGrasp {
    /// The request as sent (its `request_id` assigned by the client).
    pub request: GraspRequest,
    /// Robot time it was first sent, ns.
    pub sent_robot_ns: u64,
    /// Robot time after which it times out, ns.
    pub deadline_robot_ns: u64,
    /// The timeout, s of robot time.
    pub timeout_s: f64,
    /// Requests sent so far (resends included).
    pub attempts: u32,
    flight: Flight<GraspPending>,
}

impl PendingGrasp {
    /// Its request id.
    pub fn request_id(&self) -> u64 {
        self.request.request_id
    }
}

/// The `planner/place` request for a set ([`PlannerClient::request_place_set`]).
pub fn place_set_request(
    placed: &[PlacedBox],
    set: &[PlaceObject],
    gripped: Option<&PlaceObject>,
) -> Result<PlaceRequest, PlannerError> {
    for (what, n, max) in [
        ("placed", placed.len(), PLACE_MAX_BOXES),
        ("set", set.len(), PLACE_SET_MAX_BOXES),
    ] {
        if n > max {
            return Err(PlannerError::TooMany { what, n, max });
        }
    }
    let mut req = PlaceRequest {
        clearance: CLEARANCE_CONFIG,
        kind: if gripped.is_some() {
            PLACE_KIND_SET_GRIPPED
        } else {
            PLACE_KIND_SET
        },
        object: gripped.copied().unwrap_or_default(),
        ..PlaceRequest::default()
    };
    req.set_placed(placed);
    req.set_set(set);
    Ok(req)
}

/// A placement request in flight.
pub struct PendingPlace {
    /// The request as sent.
    pub request: PlaceRequest,
    /// Robot time it was first sent, ns.
    pub sent_robot_ns: u64,
    /// Robot time after which it times out, ns.
    pub deadline_robot_ns: u64,
    /// The timeout, s of robot time.
    pub timeout_s: f64,
    /// Requests sent so far (resends included).
    pub attempts: u32,
    flight: Flight<PlacePending>,
}

impl PendingPlace {
    /// Its request id.
    pub fn request_id(&self) -> u64 {
        self.request.request_id
    }
}

/// What a `FrameGone` answer means for the request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FrameGoneIs {
    /// The planner has not taken the frame yet.
    NotYet,
    /// The frame is gone.
    Gone { seq: u64 },
}

fn classify_frame_gone(req: &GraspRequest, r: &GraspResponse) -> FrameGoneIs {
    if req.flags & GRASP_FLAG_LATEST != 0 || (r.oldest_seq == 0 && r.newest_seq == 0) {
        // Nothing held yet: the first frame is still to come.
        return FrameGoneIs::NotYet;
    }
    // The planner names the second frame (frame2_seq) when that is the missing one.
    let seq = if req.flags & GRASP_FLAG_TWO_FRAMES != 0 && r.frame2_seq != 0 {
        r.frame2_seq
    } else {
        req.frame_seq
    };
    if seq > r.newest_seq {
        FrameGoneIs::NotYet
    } else {
        FrameGoneIs::Gone { seq }
    }
}

/// The planner client (holds iceoryx2 ports: `!Send`).
pub struct PlannerClient {
    _grasp_service: GraspService,
    grasp: GraspClient,
    _place_service: PlaceService,
    place: PlaceClient,
    next_request: u64,
}

impl PlannerClient {
    /// Opens `planner/grasp` and `planner/place` on `node`.
    pub fn open(node: &Node<ipc::Service>) -> Result<Self, PlannerError> {
        let grasp_service =
            open_planner_grasp(node).map_err(|source| PlannerError::Open { source })?;
        let place_service =
            open_planner_place(node).map_err(|source| PlannerError::Open { source })?;
        let grasp = grasp_service
            .client_builder()
            .create()
            .map_err(|e| PlannerError::Port {
                service: PLANNER_GRASP,
                message: format!("{e:?}"),
            })?;
        let place = place_service
            .client_builder()
            .create()
            .map_err(|e| PlannerError::Port {
                service: PLANNER_PLACE,
                message: format!("{e:?}"),
            })?;
        Ok(Self {
            _grasp_service: grasp_service,
            grasp,
            _place_service: place_service,
            place,
            // Distinct per client instance, like the motion client's ids (overlay file names).
            next_request: monotonic_ns() / 1000,
        })
    }

    fn request_id(&mut self) -> u64 {
        self.next_request += 1;
        self.next_request
    }

    fn send_grasp(&self, req: &GraspRequest) -> Result<GraspPending, PlannerError> {
        self.grasp.send_copy(*req).map_err(|e| PlannerError::Send {
            service: PLANNER_GRASP,
            request_id: req.request_id,
            message: format!("{e:?}"),
        })
    }

    fn send_place(&self, req: &PlaceRequest) -> Result<PlacePending, PlannerError> {
        self.place.send_copy(*req).map_err(|e| PlannerError::Send {
            service: PLANNER_PLACE,
            request_id: req.request_id,
            message: format!("{e:?}"),
        })
    }

    /// Sends a grasp request; the client assigns `request_id` and fills `robot_time_ns` /
    /// `wall_time_ns` when they are 0. It times out `timeout_s` of robot time after `now_robot_ns`.
    pub fn request_grasp(
        &mut self,
        mut req: GraspRequest,
        now_robot_ns: u64,
        timeout_s: f64,
    ) -> Result<PendingGrasp, PlannerError> {
        req.request_id = self.request_id();
        if req.robot_time_ns == 0 {
            req.robot_time_ns = now_robot_ns;
        }
        if req.wall_time_ns == 0 {
            req.wall_time_ns = monotonic_ns();
        }
        let pending = self.send_grasp(&req)?;
        let mut flight = Flight::new(pending);
        if flight
            .pending
            .as_ref()
            .is_some_and(|p| p.number_of_server_connections() == 0)
        {
            flight.resend_later();
        }
        Ok(PendingGrasp {
            request: req,
            sent_robot_ns: now_robot_ns,
            deadline_robot_ns: now_robot_ns.saturating_add(s_to_ns(timeout_s)),
            timeout_s,
            attempts: 1,
            flight,
        })
    }

    /// `None` while the answer is not there yet; then once `Some`: the planner's answer (`Planned`
    /// or `NoGrasp`: both normal answers), or why there is none. After that it returns `None`.
    pub fn poll_grasp(
        &mut self,
        p: &mut PendingGrasp,
        now_robot_ns: u64,
    ) -> Option<Result<GraspResponse, PlannerError>> {
        if p.flight.done {
            return None;
        }
        let out = self.poll_grasp_inner(p, now_robot_ns);
        if out.is_some() {
            p.flight.done = true;
            p.flight.pending = None;
        }
        out
    }

    fn poll_grasp_inner(
        &mut self,
        p: &mut PendingGrasp,
        now_robot_ns: u64,
    ) -> Option<Result<GraspResponse, PlannerError>> {
        let id = p.request.request_id;
        if let Some(pending) = &p.flight.pending {
            // Read the connection first: a planner that answers and lets go between the two
            // calls must not look like one that let go without answering.
            let connected = pending.is_connected();
            match pending.receive() {
                Err(e) => {
                    return Some(Err(PlannerError::Receive {
                        service: PLANNER_GRASP,
                        request_id: id,
                        message: format!("{e:?}"),
                    }));
                }
                Ok(Some(r)) => {
                    let r = *r.payload();
                    match r.status() {
                        Some(GraspStatus::Planned | GraspStatus::NoGrasp) => return Some(Ok(r)),
                        Some(GraspStatus::Error) => {
                            return Some(Err(PlannerError::Refused {
                                service: PLANNER_GRASP,
                                request_id: id,
                                reason: r.reason_text(),
                            }));
                        }
                        None => {
                            return Some(Err(PlannerError::BadStatus {
                                service: PLANNER_GRASP,
                                request_id: id,
                                code: r.status,
                            }));
                        }
                        Some(GraspStatus::FrameGone) => match classify_frame_gone(&p.request, &r) {
                            FrameGoneIs::Gone { seq } => {
                                return Some(Err(PlannerError::FrameGone {
                                    seq,
                                    oldest: r.oldest_seq,
                                    newest: r.newest_seq,
                                }));
                            }
                            FrameGoneIs::NotYet => {
                                tracing::debug!(
                                    "planner/grasp request {id}: the planner holds frames up to {}, not yet {}: asking again",
                                    r.newest_seq,
                                    p.request.frame_seq
                                );
                                p.flight.resend_later();
                            }
                        },
                    }
                }
                Ok(None) if !connected => p.flight.resend_later(),
                Ok(None) => {}
            }
        }
        if now_robot_ns >= p.deadline_robot_ns {
            return Some(Err(PlannerError::Timeout {
                service: PLANNER_GRASP,
                request_id: id,
                timeout_s: p.timeout_s,
                attempts: p.attempts,
            }));
        }
        if p.flight.resend_due() {
            match self.send_grasp(&p.request) {
                Ok(pending) => {
                    p.attempts += 1;
                    let nobody = pending.number_of_server_connections() == 0;
                    p.flight.pending = Some(pending);
                    p.flight.resend_at = None;
                    if nobody {
                        p.flight.resend_later();
                    }
                }
                Err(e) => return Some(Err(e)),
            }
        }
        None
    }

    /// Sends a placement request; `request_id` assigned, `robot_time_ns` / `wall_time_ns` filled
    /// when 0. It times out `timeout_s` of robot time after `now_robot_ns`.
    pub fn request_place(
        &mut self,
        mut req: PlaceRequest,
        now_robot_ns: u64,
        timeout_s: f64,
    ) -> Result<PendingPlace, PlannerError> {
        req.request_id = self.request_id();
        if req.robot_time_ns == 0 {
            req.robot_time_ns = now_robot_ns;
        }
        if req.wall_time_ns == 0 {
            req.wall_time_ns = monotonic_ns();
        }
        let pending = self.send_place(&req)?;
        let mut flight = Flight::new(pending);
        if flight
            .pending
            .as_ref()
            .is_some_and(|p| p.number_of_server_connections() == 0)
        {
            flight.resend_later();
        }
        Ok(PendingPlace {
            request: req,
            sent_robot_ns: now_robot_ns,
            deadline_robot_ns: now_robot_ns.saturating_add(s_to_ns(timeout_s)),
            timeout_s,
            attempts: 1,
            flight,
        })
    }

    /// Sends a set request (look-once tray planning, with the planner's `[place]` clearance
    /// model): `set`, the models of the objects still to pick, planned as a whole beside
    /// `placed`, the boxes on the tray; with `gripped`, that object is planned first and the
    /// answer's single fields are its placement and gripper poses (as for
    /// [`PlannerClient::request_place`]), the `set` slots the plan for the others. Poll it with
    /// [`PlannerClient::poll_place`]; `TrayFull` is a normal answer (`set_proved` says whether the
    /// count left out is proved).
    pub fn request_place_set(
        &mut self,
        placed: &[PlacedBox],
        set: &[PlaceObject],
        gripped: Option<&PlaceObject>,
        now_robot_ns: u64,
        timeout_s: f64,
    ) -> Result<PendingPlace, PlannerError> {
        self.request_place(
            place_set_request(placed, set, gripped)?,
            now_robot_ns,
            timeout_s,
        )
    }

    /// `None` while the answer is not there yet; then once `Some`: the placement (`Placed` or
    /// `TrayFull`: both normal answers), or why there is none. After that it returns `None`.
    pub fn poll_place(
        &mut self,
        p: &mut PendingPlace,
        now_robot_ns: u64,
    ) -> Option<Result<PlaceResponse, PlannerError>> {
        if p.flight.done {
            return None;
        }
        let out = self.poll_place_inner(p, now_robot_ns);
        if out.is_some() {
            p.flight.done = true;
            p.flight.pending = None;
        }
        out
    }

    fn poll_place_inner(
        &mut self,
        p: &mut PendingPlace,
        now_robot_ns: u64,
    ) -> Option<Result<PlaceResponse, PlannerError>> {
        let id = p.request.request_id;
        if let Some(pending) = &p.flight.pending {
            let connected = pending.is_connected();
            match pending.receive() {
                Err(e) => {
                    return Some(Err(PlannerError::Receive {
                        service: PLANNER_PLACE,
                        request_id: id,
                        message: format!("{e:?}"),
                    }));
                }
                Ok(Some(r)) => {
                    let r = *r.payload();
                    return Some(match r.status() {
                        Some(PlaceStatus::Placed | PlaceStatus::TrayFull) => Ok(r),
                        Some(PlaceStatus::Error) => Err(PlannerError::Refused {
                            service: PLANNER_PLACE,
                            request_id: id,
                            reason: r.reason_text(),
                        }),
                        None => Err(PlannerError::BadStatus {
                            service: PLANNER_PLACE,
                            request_id: id,
                            code: r.status,
                        }),
                    });
                }
                Ok(None) if !connected => p.flight.resend_later(),
                Ok(None) => {}
            }
        }
        if now_robot_ns >= p.deadline_robot_ns {
            return Some(Err(PlannerError::Timeout {
                service: PLANNER_PLACE,
                request_id: id,
                timeout_s: p.timeout_s,
                attempts: p.attempts,
            }));
        }
        if p.flight.resend_due() {
            match self.send_place(&p.request) {
                Ok(pending) => {
                    p.attempts += 1;
                    let nobody = pending.number_of_server_connections() == 0;
                    p.flight.pending = Some(pending);
                    p.flight.resend_at = None;
                    if nobody {
                        p.flight.resend_later();
                    }
                }
                Err(e) => return Some(Err(e)),
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::port::server::Server;
    use shared_types::grasp::GraspCandidate;
    use shared_types::ipc::{IpcSetup, create_node};

    struct FakePlanner {
        _g: GraspService,
        _p: PlaceService,
        grasp: Server<ipc::Service, GraspRequest, (), GraspResponse, ()>,
        place: Server<ipc::Service, PlaceRequest, (), PlaceResponse, ()>,
    }

    impl FakePlanner {
        fn new(node: &Node<ipc::Service>) -> Self {
            let g = open_planner_grasp(node).unwrap();
            let p = open_planner_place(node).unwrap();
            Self {
                grasp: g.server_builder().create().unwrap(),
                place: p.server_builder().create().unwrap(),
                _g: g,
                _p: p,
            }
        }

        /// Answers every grasp request waiting with `answer(request)`; returns the requests.
        fn serve_grasp(
            &self,
            mut answer: impl FnMut(&GraspRequest) -> GraspResponse,
        ) -> Vec<GraspRequest> {
            let mut got = Vec::new();
            while let Some(active) = self.grasp.receive().unwrap() {
                let req = *active.payload();
                active.send_copy(answer(&req)).unwrap();
                got.push(req);
            }
            got
        }

        fn serve_place(
            &self,
            mut answer: impl FnMut(&PlaceRequest) -> PlaceResponse,
        ) -> Vec<PlaceRequest> {
            let mut got = Vec::new();
            while let Some(active) = self.place.receive().unwrap() {
                let req = *active.payload();
                active.send_copy(answer(&req)).unwrap();
                got.push(req);
            }
            got
        }
    }

    fn holding(req: &GraspRequest, oldest: u64, newest: u64) -> GraspResponse {
        let held = |s: u64| s >= oldest && s <= newest;
        let mut r = GraspResponse {
            request_id: req.request_id,
            oldest_seq: oldest,
            newest_seq: newest,
            ..GraspResponse::default()
        };
        if !held(req.frame_seq) {
            r.status = GraspStatus::FrameGone as u32;
            r.frame_seq = req.frame_seq;
            r.set_reason("frame not held");
        } else if req.flags & GRASP_FLAG_TWO_FRAMES != 0 && !held(req.frame2_seq) {
            r.status = GraspStatus::FrameGone as u32;
            r.frame_seq = req.frame_seq;
            r.frame2_seq = req.frame2_seq;
        } else {
            r.status = GraspStatus::Planned as u32;
            r.frame_seq = req.frame_seq;
            r.selected = GraspCandidate {
                x_m: 0.1,
                ..GraspCandidate::default()
            };
        }
        r
    }

    fn until_answer<T>(mut poll: impl FnMut() -> Option<T>) -> T {
        for _ in 0..2000 {
            if let Some(a) = poll() {
                return a;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        panic!("no answer");
    }

    #[test]
    fn a_grasp_request_gets_its_answer_with_the_assigned_id() {
        let cfg = IpcSetup::unique_for_test("planner_answer")
            .config()
            .unwrap();
        let node = create_node(&cfg, "t").unwrap();
        let fake = FakePlanner::new(&node);
        let mut c = PlannerClient::open(&node).unwrap();
        let req = GraspRequest {
            frame_seq: 7,
            ..GraspRequest::default()
        };
        let mut p = c.request_grasp(req, 1_000_000_000, 5.0).unwrap();
        assert_ne!(p.request_id(), 0);
        assert_eq!(p.deadline_robot_ns, 6_000_000_000);
        assert!(
            c.poll_grasp(&mut p, 1_000_000_000).is_none(),
            "not answered yet"
        );
        let got = fake.serve_grasp(|r| holding(r, 3, 9));
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].request_id, p.request_id());
        assert_eq!(got[0].robot_time_ns, 1_000_000_000);
        assert!(got[0].wall_time_ns > 0);
        let r = until_answer(|| c.poll_grasp(&mut p, 1_001_000_000)).unwrap();
        assert_eq!(r.request_id, p.request_id());
        assert_eq!(r.status(), Some(GraspStatus::Planned));
        assert_eq!(r.selected.x_m, 0.1);
        assert!(c.poll_grasp(&mut p, 1_002_000_000).is_none(), "over");
        // The next request gets the next id.
        let p2 = c.request_grasp(req, 1_100_000_000, 5.0).unwrap();
        assert!(p2.request_id() > p.request_id());
    }

    #[test]
    fn a_frame_not_taken_yet_is_asked_for_again_until_the_planner_holds_it() {
        let cfg = IpcSetup::unique_for_test("planner_not_yet")
            .config()
            .unwrap();
        let node = create_node(&cfg, "t").unwrap();
        let fake = FakePlanner::new(&node);
        let mut c = PlannerClient::open(&node).unwrap();
        let req = GraspRequest {
            frame_seq: 12,
            ..GraspRequest::default()
        };
        let mut p = c.request_grasp(req, 0, 5.0).unwrap();
        // The planner holds 8..=11: frame 12 is still on its way.
        assert_eq!(fake.serve_grasp(|r| holding(r, 8, 11)).len(), 1);
        let mut resent = Vec::new();
        let r = until_answer(|| {
            let a = c.poll_grasp(&mut p, 0);
            resent.extend(fake.serve_grasp(|r| holding(r, 9, 12)));
            a
        })
        .unwrap();
        assert_eq!(r.status(), Some(GraspStatus::Planned));
        assert_eq!(resent.len(), 1, "asked once more");
        assert_eq!(resent[0].request_id, p.request_id());
        assert_eq!(p.attempts, 2);
    }

    #[test]
    fn a_frame_older_than_the_newest_held_is_gone() {
        let cfg = IpcSetup::unique_for_test("planner_gone").config().unwrap();
        let node = create_node(&cfg, "t").unwrap();
        let fake = FakePlanner::new(&node);
        let mut c = PlannerClient::open(&node).unwrap();
        let mut p = c
            .request_grasp(
                GraspRequest {
                    frame_seq: 2,
                    ..GraspRequest::default()
                },
                0,
                5.0,
            )
            .unwrap();
        fake.serve_grasp(|r| holding(r, 8, 15));
        let e = until_answer(|| c.poll_grasp(&mut p, 0)).unwrap_err();
        assert!(
            matches!(
                e,
                PlannerError::FrameGone {
                    seq: 2,
                    oldest: 8,
                    newest: 15
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("no longer holds frame 2"), "{e}");
        // The second frame of a two-frame request, gone: it is the one named.
        let mut p = c
            .request_grasp(
                GraspRequest {
                    frame_seq: 10,
                    frame2_seq: 4,
                    flags: GRASP_FLAG_TWO_FRAMES,
                    ..GraspRequest::default()
                },
                0,
                5.0,
            )
            .unwrap();
        fake.serve_grasp(|r| holding(r, 8, 15));
        let e = until_answer(|| c.poll_grasp(&mut p, 0)).unwrap_err();
        assert!(matches!(e, PlannerError::FrameGone { seq: 4, .. }), "{e}");
    }

    #[test]
    fn no_answer_times_out_by_robot_time_not_wall_time() {
        let cfg = IpcSetup::unique_for_test("planner_timeout")
            .config()
            .unwrap();
        let node = create_node(&cfg, "t").unwrap();
        let fake = FakePlanner::new(&node);
        let mut c = PlannerClient::open(&node).unwrap();
        let mut p = c
            .request_grasp(GraspRequest::default(), 10_000_000_000, 2.0)
            .unwrap();
        // The planner takes the request and never answers; robot time creeps up to the deadline.
        let _held = fake.grasp.receive().unwrap().expect("request arrived");
        for k in 0..100u64 {
            let now = 10_000_000_000 + k * 19_000_000;
            assert!(c.poll_grasp(&mut p, now).is_none(), "at {now}");
        }
        // Wall time alone never times it out.
        std::thread::sleep(Duration::from_millis(20));
        assert!(c.poll_grasp(&mut p, 11_999_999_999).is_none());
        let e = c.poll_grasp(&mut p, 12_000_000_000).unwrap().unwrap_err();
        assert!(
            matches!(e, PlannerError::Timeout { service: PLANNER_GRASP, timeout_s, .. } if timeout_s == 2.0),
            "{e}"
        );
        assert_eq!(p.attempts, 1, "a connected planner is not asked twice");
    }

    #[test]
    fn without_a_planner_the_request_is_resent_until_one_answers() {
        let cfg = IpcSetup::unique_for_test("planner_late").config().unwrap();
        let node = create_node(&cfg, "t").unwrap();
        let mut c = PlannerClient::open(&node).unwrap();
        let mut p = c.request_grasp(GraspRequest::default(), 0, 5.0).unwrap();
        for _ in 0..3 {
            assert!(c.poll_grasp(&mut p, 0).is_none());
            std::thread::sleep(RESEND_GAP * 2);
        }
        // The planner starts (after a restart, say) and answers the next resend.
        let fake = FakePlanner::new(&node);
        let r = until_answer(|| {
            let a = c.poll_grasp(&mut p, 0);
            fake.serve_grasp(|r| GraspResponse {
                request_id: r.request_id,
                status: GraspStatus::NoGrasp as u32,
                ..GraspResponse::default()
            });
            a
        })
        .unwrap();
        assert_eq!(r.status(), Some(GraspStatus::NoGrasp), "a normal answer");
        assert!(p.attempts >= 2);
    }

    #[test]
    fn placements_answer_tray_full_as_normal_and_errors_as_refusals() {
        let cfg = IpcSetup::unique_for_test("planner_place").config().unwrap();
        let node = create_node(&cfg, "t").unwrap();
        let fake = FakePlanner::new(&node);
        let mut c = PlannerClient::open(&node).unwrap();
        let mut p = c.request_place(PlaceRequest::default(), 5, 1.0).unwrap();
        let got = fake.serve_place(|r| PlaceResponse {
            request_id: r.request_id,
            status: PlaceStatus::TrayFull as u32,
            ..PlaceResponse::default()
        });
        assert_eq!(got[0].request_id, p.request_id());
        let r = until_answer(|| c.poll_place(&mut p, 5)).unwrap();
        assert_eq!(r.status(), Some(PlaceStatus::TrayFull));

        let mut p = c.request_place(PlaceRequest::default(), 5, 1.0).unwrap();
        fake.serve_place(|r| {
            let mut a = PlaceResponse {
                request_id: r.request_id,
                ..PlaceResponse::default()
            };
            a.set_reason("object size is NaN");
            a
        });
        let e = until_answer(|| c.poll_place(&mut p, 5)).unwrap_err();
        assert!(
            matches!(&e, PlannerError::Refused { reason, .. } if reason == "object size is NaN"),
            "{e}"
        );

        // a set request carries its kind, boxes and objects
        let obj = PlaceObject {
            size_m: [0.05, 0.04],
            ..PlaceObject::default()
        };
        let on_tray = PlacedBox {
            w_m: 0.1,
            h_m: 0.1,
            ..PlacedBox::default()
        };
        let mut p = c
            .request_place_set(&[on_tray], &[obj, obj], Some(&obj), 5, 1.0)
            .unwrap();
        let got = fake.serve_place(|r| PlaceResponse {
            request_id: r.request_id,
            status: PlaceStatus::Placed as u32,
            n_set: r.n_set,
            n_set_placed: r.n_set,
            ..PlaceResponse::default()
        });
        assert_eq!(got[0].kind, PLACE_KIND_SET_GRIPPED);
        assert_eq!(got[0].set(), &[obj, obj]);
        assert_eq!(got[0].placed(), &[on_tray]);
        assert_eq!(got[0].object, obj);
        let r = until_answer(|| c.poll_place(&mut p, 5)).unwrap();
        assert_eq!(r.n_set_placed, 2);
        assert_eq!(
            place_set_request(&[], &[obj], None).unwrap().kind,
            PLACE_KIND_SET
        );
        assert!(matches!(
            place_set_request(&[], &[obj; PLACE_SET_MAX_BOXES + 1], None),
            Err(PlannerError::TooMany { what: "set", .. })
        ));

        let mut p = c.request_place(PlaceRequest::default(), 5, 1.0).unwrap();
        let _held = fake.place.receive().unwrap().expect("request arrived");
        assert!(c.poll_place(&mut p, 5).is_none());
        assert!(matches!(
            c.poll_place(&mut p, 1_000_000_005),
            Some(Err(PlannerError::Timeout {
                service: PLANNER_PLACE,
                ..
            }))
        ));
    }
}
