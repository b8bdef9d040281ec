//! The `robot/stop` mailbox between the servo's command helper and the RT thread: a set of
//! pending [`StopKind`]s in one `AtomicU32` plus the count of requests received in an
//! `AtomicU64`. Posting ORs a bit in; the RT thread takes the whole set with one swap. Requests of
//! the same kind that arrive between two takes coalesce (a second `Stop` adds nothing to the
//! first), so the mailbox can never fill up or drop a kind. No allocation after [`stop_mailbox`],
//! no lock, no system call.
//!
//! Ordering: the helper posts a stop request *before* it pushes any later motion command into the
//! command ring, and the RT thread takes the mailbox *after* it peeked the ring (see
//! `ServoCore::cycle`). The ring's Release/Acquire pair then makes every stop posted before a
//! command visible to the RT thread before it acts on that command.
//!
//! ```
//! use fri_servo::core::StopSource;
//! use fri_servo::mailbox::stop_mailbox;
//! use shared_types::stop::StopKind;
//! let (poster, mut rx) = stop_mailbox();
//! poster.post(StopKind::Stop);
//! poster.post(StopKind::Stop);
//! let got = rx.take();
//! assert!(got.contains(StopKind::Stop) && !got.contains(StopKind::Hold));
//! assert_eq!(got.received(), 2);
//! assert!(rx.take().is_empty());
//! ```

use crate::core::{StopRequests, StopSource};
use shared_types::stop::StopKind;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

struct Shared {
    kinds: AtomicU32,
    received: AtomicU64,
}

/// The helper's half: posts requests.
#[derive(Clone)]
pub struct StopPoster {
    shared: Arc<Shared>,
}

/// The RT thread's half: takes the pending set.
pub struct StopReceiver {
    shared: Arc<Shared>,
}

/// A mailbox (all memory allocated here).
pub fn stop_mailbox() -> (StopPoster, StopReceiver) {
    let shared = Arc::new(Shared {
        kinds: AtomicU32::new(0),
        received: AtomicU64::new(0),
    });
    (
        StopPoster {
            shared: shared.clone(),
        },
        StopReceiver { shared },
    )
}

impl StopPoster {
    /// Marks `kind` pending and counts the request.
    pub fn post(&self, kind: StopKind) {
        self.shared.received.fetch_add(1, Ordering::Relaxed);
        self.shared
            .kinds
            .fetch_or(StopRequests::bit(kind), Ordering::Release);
    }
    /// Requests posted so far.
    pub fn received(&self) -> u64 {
        self.shared.received.load(Ordering::Relaxed)
    }
}

impl StopSource for StopReceiver {
    fn take(&mut self) -> StopRequests {
        let kinds = self.shared.kinds.swap(0, Ordering::AcqRel);
        StopRequests::from_raw(kinds, self.shared.received.load(Ordering::Relaxed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_coalesce_and_a_take_empties_the_set() {
        let (p, mut rx) = stop_mailbox();
        assert!(rx.take().is_empty());
        p.post(StopKind::AckFaults);
        p.post(StopKind::Stop);
        p.post(StopKind::Stop);
        let got = rx.take();
        assert!(got.contains(StopKind::AckFaults));
        assert!(got.contains(StopKind::Stop));
        assert!(!got.contains(StopKind::Hold));
        assert_eq!(got.received(), 3);
        let again = rx.take();
        assert!(again.is_empty());
        assert_eq!(
            again.received(),
            3,
            "the count is a total, not cleared by a take"
        );
    }

    #[test]
    fn every_kind_posted_by_another_thread_is_taken_once() {
        let (p, mut rx) = stop_mailbox();
        let n = 30_000u64;
        let t = std::thread::spawn(move || {
            for i in 0..n {
                p.post(match i % 3 {
                    0 => StopKind::Stop,
                    1 => StopKind::Hold,
                    _ => StopKind::AckFaults,
                });
            }
            p
        });
        let mut seen = [0u64; 3];
        loop {
            let done = t.is_finished();
            let got = rx.take();
            for (i, k) in [StopKind::Stop, StopKind::Hold, StopKind::AckFaults]
                .into_iter()
                .enumerate()
            {
                seen[i] += got.contains(k) as u64;
            }
            if done && got.is_empty() {
                break;
            }
        }
        let p = t.join().unwrap();
        assert_eq!(p.received(), n);
        // coalesced, but each kind was seen at least once and never more often than posted
        for s in seen {
            assert!((1..=n / 3).contains(&s), "{seen:?}");
        }
        assert!(rx.take().is_empty());
    }
}
