//! A preallocated, lock-free single-producer single-consumer ring. The producer (the servo's
//! command helper thread) copies entries in; the consumer (the RT thread) reads the oldest entry
//! in place with [`Consumer::peek`] and releases it with [`Consumer::pop`]. No allocation after
//! [`channel`], no locks, no system calls.

use crate::sync::{Arc, AtomicUsize, Ordering, UnsafeCell};

struct Shared<T> {
    slots: Box<[UnsafeCell<T>]>,
    /// Next index the consumer reads (monotonic).
    head: AtomicUsize,
    /// Next index the producer writes (monotonic).
    tail: AtomicUsize,
}

// SAFETY: a slot is accessed by the producer only while it is free (tail - head < cap) and by the
// consumer only while it is full; the Acquire/Release pairs on head/tail order those accesses.
unsafe impl<T: Send> Sync for Shared<T> {}
unsafe impl<T: Send> Send for Shared<T> {}

/// Producer half. Each half keeps its own index besides the shared one it alone stores: it never
/// loads what only it writes.
pub struct Producer<T> {
    shared: Arc<Shared<T>>,
    tail: usize,
}

/// Consumer half.
pub struct Consumer<T> {
    shared: Arc<Shared<T>>,
    head: usize,
}

/// A ring of `capacity` slots, each initialised by `init` (all memory allocated here).
pub fn channel<T: Send>(
    capacity: usize,
    mut init: impl FnMut() -> T,
) -> (Producer<T>, Consumer<T>) {
    assert!(capacity > 0, "ring capacity must be positive");
    let slots: Box<[UnsafeCell<T>]> = (0..capacity).map(|_| UnsafeCell::new(init())).collect();
    let shared = Arc::new(Shared {
        slots,
        head: AtomicUsize::new(0),
        tail: AtomicUsize::new(0),
    });
    (
        Producer {
            shared: shared.clone(),
            tail: 0,
        },
        Consumer { shared, head: 0 },
    )
}

impl<T: Send> Producer<T> {
    /// Fills the next free slot with `fill` and publishes it; `false` when the ring is full.
    pub fn try_push_with(&mut self, fill: impl FnOnce(&mut T)) -> bool {
        let s = &*self.shared;
        let head = s.head.load(Ordering::Acquire);
        if self.tail - head >= s.slots.len() {
            return false;
        }
        // SAFETY: the slot at `tail` is free (see Shared) and only this producer writes it.
        let slot = &s.slots[self.tail % s.slots.len()];
        fill(unsafe { &mut *slot.write_ptr() });
        slot.end_write();
        self.tail += 1;
        s.tail.store(self.tail, Ordering::Release);
        true
    }
    /// Entries waiting.
    pub fn len(&self) -> usize {
        self.tail - self.shared.head.load(Ordering::Acquire)
    }
    /// True when nothing waits.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Capacity.
    pub fn capacity(&self) -> usize {
        self.shared.slots.len()
    }
}

impl<T: Send> Consumer<T> {
    /// The oldest entry, if any (stays in the ring until [`pop`](Self::pop)).
    pub fn peek(&self) -> Option<&T> {
        let s = &*self.shared;
        if self.head == s.tail.load(Ordering::Acquire) {
            return None;
        }
        // SAFETY: the slot at `head` is full and the producer does not touch it until `pop`.
        Some(unsafe { &*s.slots[self.head % s.slots.len()].read_ptr() })
    }
    /// Releases the oldest entry (no-op when empty).
    pub fn pop(&mut self) {
        let s = &*self.shared;
        if self.head != s.tail.load(Ordering::Acquire) {
            // the borrow `peek` handed out ended with this `&mut self`; the slot goes back now
            s.slots[self.head % s.slots.len()].end_read();
            self.head += 1;
            s.head.store(self.head, Ordering::Release);
        }
    }
}

#[cfg(all(test, not(loom)))]
mod tests {
    use super::*;

    #[test]
    fn fifo_order_full_and_empty() {
        let (mut p, mut c) = channel(3, || 0u64);
        assert!(c.peek().is_none());
        for i in 1..=3 {
            assert!(p.try_push_with(|s| *s = i));
        }
        assert!(!p.try_push_with(|s| *s = 4), "full");
        assert_eq!(p.len(), 3);
        assert_eq!(c.peek(), Some(&1));
        c.pop();
        assert!(p.try_push_with(|s| *s = 4));
        for i in 2..=4 {
            assert_eq!(c.peek(), Some(&i));
            c.pop();
        }
        assert!(c.peek().is_none());
        c.pop();
        assert!(p.is_empty());
    }

    #[test]
    fn threads_see_every_entry_in_order() {
        let (mut p, mut c) = channel(4, || [0u64; 64]);
        let n = 100_000u64;
        let t = std::thread::spawn(move || {
            let mut i = 0;
            while i < n {
                if p.try_push_with(|s| s.iter_mut().for_each(|x| *x = i)) {
                    i += 1;
                }
            }
        });
        let mut expect = 0;
        while expect < n {
            if let Some(v) = c.peek() {
                assert!(v.iter().all(|&x| x == expect), "torn or out of order");
                c.pop();
                expect += 1;
            }
        }
        t.join().unwrap();
    }
}
