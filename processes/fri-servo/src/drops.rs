//! Commands lost on `robot/motion` (a FIFO whose publishers discard when the servo's queue is
//! full): every `MotionClient` numbers its commands +1 each, so a gap in the ids of one publisher
//! is a lost command. A restarted sender is a new publisher (new iceoryx2 port id) and starts its
//! own count, so it is never a gap. An id at or below the publisher's newest is not counted
//! (a sender that reuses or reorders ids loses nothing by it).
//!
//! Runs on the servo's `fri-servo-motion` helper (not the RT thread); bounded memory.

/// Publishers remembered at once (the least recently seen is forgotten first).
pub const MAX_PUBLISHERS: usize = 8;

#[derive(Debug, Clone, Copy)]
struct Seen {
    publisher: u128,
    last_id: u64,
    last_use: u64,
}

/// Per-publisher newest ids and the drops counted.
#[derive(Debug, Clone, Default)]
pub struct DropCounter {
    seen: [Option<Seen>; MAX_PUBLISHERS],
    tick: u64,
    drops: u64,
}

impl DropCounter {
    /// A counter that has seen nothing.
    pub fn new() -> Self {
        Self::default()
    }

    /// Command `id` arrived from `publisher` (`sample.header().publisher_id().value()`); returns
    /// the commands lost right before it.
    pub fn observe(&mut self, publisher: u128, id: u64) -> u64 {
        self.tick += 1;
        let tick = self.tick;
        if let Some(s) = self
            .seen
            .iter_mut()
            .flatten()
            .find(|s| s.publisher == publisher)
        {
            s.last_use = tick;
            if id <= s.last_id {
                return 0;
            }
            let lost = id - s.last_id - 1;
            s.last_id = id;
            self.drops += lost;
            return lost;
        }
        let fresh = Seen {
            publisher,
            last_id: id,
            last_use: tick,
        };
        let slot = match self.seen.iter().position(Option::is_none) {
            Some(i) => i,
            None => (0..MAX_PUBLISHERS)
                .min_by_key(|&i| self.seen[i].map_or(0, |s| s.last_use))
                .unwrap_or(0),
        };
        self.seen[slot] = Some(fresh);
        0
    }

    /// Commands lost so far.
    pub fn drops(&self) -> u64 {
        self.drops
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_per_publisher_count_and_a_new_publisher_starts_afresh() {
        let mut d = DropCounter::new();
        assert_eq!(d.observe(1, 100), 0);
        assert_eq!(d.observe(1, 101), 0);
        assert_eq!(d.observe(1, 105), 3);
        // another sender, interleaved, with its own numbering
        assert_eq!(d.observe(2, 7), 0);
        assert_eq!(d.observe(2, 8), 0);
        assert_eq!(d.observe(1, 106), 0);
        // a restarted sender: new publisher id, ids far from the old ones either way
        assert_eq!(d.observe(3, 5), 0);
        assert_eq!(d.observe(4, 1_000_000), 0);
        // repeated or older ids lose nothing
        assert_eq!(d.observe(1, 106), 0);
        assert_eq!(d.observe(1, 50), 0);
        assert_eq!(d.observe(1, 107), 0);
        assert_eq!(d.drops(), 3);
    }

    #[test]
    fn the_least_recently_seen_publisher_is_forgotten_first() {
        let mut d = DropCounter::new();
        for p in 0..MAX_PUBLISHERS as u128 {
            d.observe(p, 10);
        }
        d.observe(0, 11); // publisher 0 is fresh again, 1 is now the oldest
        d.observe(99, 1); // evicts 1
        assert_eq!(d.observe(0, 12), 0);
        assert_eq!(d.observe(1, 20), 0, "forgotten: a first sight, not a gap");
        // (that evicted publisher 2, the oldest then)
        assert_eq!(d.observe(3, 12), 1, "still known");
        assert_eq!(d.drops(), 1);
    }
}
