//! `robot/stop`: any process → servo (DESIGN.md §4). A channel of its own, so that a stop is never
//! queued behind motion traffic: the servo reads it before `robot/motion` every cycle.
//!
//! * `Stop` — a smooth stop along the path, appended trajectories discarded, and a latched
//!   `STOP_REQUESTED` fault: every new trajectory is rejected until an `AckFaults`. This is what
//!   `supervisor ctl stop` sends, so a hung or dead supervisor cannot move the arm again after an
//!   operator's stop.
//! * `Hold` — a smooth stop without a latch (the supervisor's `pause`).
//! * `AckFaults` — clears every latched fault bit and nothing else (the only way to clear
//!   `STOP_REQUESTED`; a `Stop` on `robot/motion` clears nothing). A `Stop` and an `AckFaults`
//!   that reach the servo in the same cycle leave the stop latched.
//! * A request of an unknown kind counts as a `Stop` at the servo (the stop channel fails closed).
//!
//! ```
//! use shared_types::stop::{StopKind, StopRequest};
//! let r = StopRequest::new(StopKind::Stop, 1, "supervisor ctl");
//! assert_eq!(r.kind(), Some(StopKind::Stop));
//! assert_eq!(r.origin_text(), "supervisor ctl");
//! ```

use crate::ipc::{IpcError, retry_open, service_name};
use crate::services::PubSub;
use crate::text::{get_text, put_text};
use iceoryx2::prelude::*;

/// Service name.
pub const ROBOT_STOP: &str = "robot/stop";
/// Requests a subscriber (the servo) buffers between two of its reads. Safe overflow: under a
/// flood the newest requests survive.
pub const ROBOT_STOP_QUEUE: usize = 16;
/// Publishers the service supports (supervisor, `ctl` invocations, operator tools, tests).
pub const ROBOT_STOP_MAX_PUBLISHERS: usize = 16;
/// Bytes of the NUL-padded origin name.
pub const STOP_ORIGIN_BYTES: usize = 32;

/// Raw `kind` codes.
pub mod stop_kind_code {
    /// Smooth stop and latch `STOP_REQUESTED`.
    pub const STOP: u32 = 1;
    /// Smooth stop, no latch.
    pub const HOLD: u32 = 2;
    /// Clear the latched faults.
    pub const ACK_FAULTS: u32 = 3;
}

/// Decoded kind of a [`StopRequest`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopKind {
    /// Smooth stop, latched until `AckFaults`.
    Stop,
    /// Smooth stop.
    Hold,
    /// Clear latched faults.
    AckFaults,
}

impl StopKind {
    /// Wire code.
    pub fn code(self) -> u32 {
        match self {
            Self::Stop => stop_kind_code::STOP,
            Self::Hold => stop_kind_code::HOLD,
            Self::AckFaults => stop_kind_code::ACK_FAULTS,
        }
    }
    /// Decodes a wire code.
    pub fn from_code(c: u32) -> Option<Self> {
        match c {
            stop_kind_code::STOP => Some(Self::Stop),
            stop_kind_code::HOLD => Some(Self::Hold),
            stop_kind_code::ACK_FAULTS => Some(Self::AckFaults),
            _ => None,
        }
    }
}

/// The `robot/stop` payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("tidyarm::v1::StopRequest")]
#[repr(C)]
pub struct StopRequest {
    /// Increments per request of one sender.
    pub seq: u64,
    /// [`stop_kind_code`] value.
    pub kind: u32,
    /// Explicit padding.
    pub _pad: u32,
    /// Robot time the sender last saw, ns (0 if none).
    pub stamp_robot_time_ns: u64,
    /// CLOCK_MONOTONIC when sent, ns.
    pub stamp_wall_ns: u64,
    /// Who sent it (NUL-padded), for the servo's log and the recorder.
    pub origin: [u8; STOP_ORIGIN_BYTES],
}

impl StopRequest {
    /// A request of `kind` from `origin`.
    pub fn new(kind: StopKind, seq: u64, origin: &str) -> Self {
        let mut r = Self {
            seq,
            kind: kind.code(),
            stamp_wall_ns: crate::clock::monotonic_ns(),
            ..Self::default()
        };
        put_text(&mut r.origin, origin);
        r
    }
    /// The kind, if valid.
    pub fn kind(&self) -> Option<StopKind> {
        StopKind::from_code(self.kind)
    }
    /// The origin text.
    pub fn origin_text(&self) -> String {
        get_text(&self.origin)
    }
}

/// Opens (or creates) `robot/stop`: many publishers, the servo (and a recorder) subscribe; a
/// buffer of [`ROBOT_STOP_QUEUE`] with safe overflow, so a sender never blocks and the newest
/// request always arrives; no history (a stop is an event, not a state: a servo started later
/// must not stop on an old request).
pub fn open_robot_stop(node: &Node<ipc::Service>) -> Result<PubSub<StopRequest>, IpcError> {
    let name = service_name(ROBOT_STOP)?;
    retry_open(ROBOT_STOP, || {
        node.service_builder(&name)
            .publish_subscribe::<StopRequest>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(ROBOT_STOP_QUEUE)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .max_publishers(ROBOT_STOP_MAX_PUBLISHERS)
            .max_subscribers(2)
            .max_nodes(ROBOT_STOP_MAX_PUBLISHERS + 4)
            .open_or_create()
            .map_err(|e| format!("{e:?}"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::{IpcSetup, create_node};

    #[test]
    fn kinds_round_trip_and_unknown_codes_are_refused() {
        for k in [StopKind::Stop, StopKind::Hold, StopKind::AckFaults] {
            assert_eq!(StopKind::from_code(k.code()), Some(k));
        }
        assert_eq!(StopKind::from_code(0), None);
        assert_eq!(StopKind::from_code(99), None);
    }

    #[test]
    fn a_stop_reaches_the_subscriber_through_a_flood_of_older_ones() {
        let cfg = IpcSetup::unique_for_test("robot_stop").config().unwrap();
        let node = create_node(&cfg, "t").unwrap();
        let svc = open_robot_stop(&node).unwrap();
        let publ = svc.publisher_builder().create().unwrap();
        let sub = svc.subscriber_builder().create().unwrap();
        for i in 0..100 {
            publ.send_copy(StopRequest::new(StopKind::Hold, i, "flood"))
                .unwrap();
        }
        publ.send_copy(StopRequest::new(StopKind::Stop, 100, "operator"))
            .unwrap();
        let mut last = None;
        let mut n = 0;
        while let Some(s) = sub.receive().unwrap() {
            n += 1;
            last = Some(*s.payload());
        }
        assert!(n <= ROBOT_STOP_QUEUE, "{n}");
        let last = last.unwrap();
        assert_eq!(last.kind(), Some(StopKind::Stop));
        assert_eq!(last.origin_text(), "operator");
    }
}
