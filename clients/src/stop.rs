//! The stop client: `Stop`, `Hold` and `AckFaults` on `robot/stop` (DESIGN.md §4), the channel
//! the servo reads before `robot/motion` every cycle, so a stop is never queued behind motion
//! traffic. Any process may publish: the supervisor (pause, stop), `supervisor ctl stop` (so the
//! arm stops even when the supervisor is hung or dead), an operator tool.
//!
//! ```no_run
//! use shared_types::ipc::{IpcSetup, create_node};
//! use tidyarm_client::stop::StopClient;
//!
//! let node = create_node(&IpcSetup::new("tidyarm_").config().unwrap(), "ctl").unwrap();
//! let mut stop = StopClient::open(&node, "supervisor ctl").unwrap();
//! // A smooth stop, latched: nothing moves again until an AckFaults.
//! let servos = stop.stop(0).unwrap();
//! if servos == 0 {
//!     eprintln!("no servo subscribes to robot/stop on this prefix");
//! }
//! stop.ack_faults(0).unwrap();
//! ```
//!
//! Each request carries the newest robot time the sender saw (0 if none) and the monotonic wall
//! time it was sent; `seq` counts this client's requests.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use shared_types::ipc::IpcError;
use shared_types::services::PubSub;
use shared_types::stop::{ROBOT_STOP, StopKind, StopRequest, open_robot_stop};

/// Errors of the stop client.
#[derive(Debug, thiserror::Error)]
pub enum StopError {
    /// `robot/stop` could not be opened.
    #[error("unable to open robot/stop for {origin} since {source}")]
    Open {
        /// The client's origin name.
        origin: String,
        /// Cause.
        #[source]
        source: IpcError,
    },
    /// The publisher could not be created (e.g. the service's publisher limit is reached).
    #[error("unable to create a publisher on {service} for {origin} since {message}")]
    Port {
        /// The client's origin name.
        origin: String,
        /// Service.
        service: &'static str,
        /// iceoryx2's error.
        message: String,
    },
    /// A request could not be published.
    #[error("unable to send {kind:?} on robot/stop for {origin} since {message}")]
    Send {
        /// What was sent.
        kind: StopKind,
        /// The client's origin name.
        origin: String,
        /// iceoryx2's error.
        message: String,
    },
}

/// A publisher of `robot/stop` requests (holds an iceoryx2 port: `!Send`).
pub struct StopClient {
    origin: String,
    _service: PubSub<StopRequest>,
    publisher: Publisher<ipc::Service, StopRequest, ()>,
    seq: u64,
}

impl StopClient {
    /// Opens `robot/stop` on `node`; `origin` names the sender in the servo's log (at most 32
    /// bytes are carried).
    pub fn open(node: &Node<ipc::Service>, origin: &str) -> Result<Self, StopError> {
        let service = open_robot_stop(node).map_err(|source| StopError::Open {
            origin: origin.to_string(),
            source,
        })?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| StopError::Port {
                origin: origin.to_string(),
                service: ROBOT_STOP,
                message: format!("{e:?}"),
            })?;
        Ok(Self {
            origin: origin.to_string(),
            _service: service,
            publisher,
            seq: 0,
        })
    }

    /// The origin name.
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// Requests sent so far (the `seq` of the last one).
    pub fn sent(&self) -> u64 {
        self.seq
    }

    /// Publishes one request; returns how many subscribers (servos, recorders) received it.
    pub fn send(&mut self, kind: StopKind, robot_time_ns: u64) -> Result<usize, StopError> {
        self.seq += 1;
        let mut r = StopRequest::new(kind, self.seq, &self.origin);
        r.stamp_robot_time_ns = robot_time_ns;
        let n = self.publisher.send_copy(r).map_err(|e| StopError::Send {
            kind,
            origin: self.origin.clone(),
            message: format!("{e:?}"),
        })?;
        tracing::info!(
            "{}: {kind:?} on robot/stop (seq {}, robot time {:.3} s) reached {n} subscriber(s)",
            self.origin,
            self.seq,
            robot_time_ns as f64 * 1e-9
        );
        Ok(n)
    }

    /// `Stop`: a smooth stop, latched (`STOP_REQUESTED`) until [`ack_faults`](Self::ack_faults).
    pub fn stop(&mut self, robot_time_ns: u64) -> Result<usize, StopError> {
        self.send(StopKind::Stop, robot_time_ns)
    }

    /// `Hold`: a smooth stop without a latch.
    pub fn hold(&mut self, robot_time_ns: u64) -> Result<usize, StopError> {
        self.send(StopKind::Hold, robot_time_ns)
    }

    /// `AckFaults`: clears every latched fault.
    pub fn ack_faults(&mut self, robot_time_ns: u64) -> Result<usize, StopError> {
        self.send(StopKind::AckFaults, robot_time_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::ipc::{IpcSetup, create_node};

    #[test]
    fn a_subscriber_receives_each_kind_in_order_with_origin_seq_and_stamps() {
        let cfg = IpcSetup::unique_for_test("stop_client").config().unwrap();
        let node = create_node(&cfg, "t").unwrap();
        let svc = open_robot_stop(&node).unwrap();
        let sub = svc.subscriber_builder().create().unwrap();
        let mut c = StopClient::open(&node, "supervisor ctl").unwrap();
        assert_eq!(c.stop(1_000).unwrap(), 1);
        assert_eq!(c.hold(2_000).unwrap(), 1);
        assert_eq!(c.ack_faults(3_000).unwrap(), 1);
        assert_eq!(c.sent(), 3);
        let mut got = Vec::new();
        while let Some(s) = sub.receive().unwrap() {
            got.push(*s.payload());
        }
        let kinds: Vec<_> = got.iter().map(|r| r.kind()).collect();
        assert_eq!(
            kinds,
            vec![
                Some(StopKind::Stop),
                Some(StopKind::Hold),
                Some(StopKind::AckFaults)
            ]
        );
        for (i, r) in got.iter().enumerate() {
            assert_eq!(r.seq, i as u64 + 1);
            assert_eq!(r.stamp_robot_time_ns, (i as u64 + 1) * 1_000);
            assert!(r.stamp_wall_ns > 0);
            assert_eq!(r.origin_text(), "supervisor ctl");
        }
    }

    #[test]
    fn without_a_servo_nobody_receives_it() {
        let cfg = IpcSetup::unique_for_test("stop_client_alone")
            .config()
            .unwrap();
        let node = create_node(&cfg, "t").unwrap();
        let mut c = StopClient::open(&node, "operator").unwrap();
        assert_eq!(c.stop(0).unwrap(), 0);
        // Several clients may publish at once (the supervisor and a ctl invocation).
        let mut other = StopClient::open(&node, "supervisor").unwrap();
        assert_eq!(other.hold(0).unwrap(), 0);
        assert_eq!(c.origin(), "operator");
    }
}
