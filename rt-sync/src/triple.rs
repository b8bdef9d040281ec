//! A triple buffer with a wake-up: the RT thread publishes the newest value without ever waiting;
//! a helper thread reads the newest complete value. Writes never block and never allocate; the
//! optional wake-up is a single non-blocking `futex(FUTEX_WAKE)` syscall, issued only when the
//! reader is actually sleeping.

use crate::sync::{Arc, AtomicU8, AtomicU32, Ordering, UnsafeCell, fence};
use std::time::Duration;

const DIRTY: u8 = 4;

struct Shared<T> {
    slots: [UnsafeCell<T>; 3],
    /// Index of the middle slot, | DIRTY when it holds a value the reader has not taken.
    middle: AtomicU8,
    /// Publication counter (futex word).
    seq: AtomicU32,
    /// 1 while the reader sleeps in `wait`.
    sleeping: AtomicU32,
    futex: Futex,
}

// SAFETY: each slot is owned by exactly one side at a time; ownership moves through `middle`.
unsafe impl<T: Send> Sync for Shared<T> {}
unsafe impl<T: Send> Send for Shared<T> {}

/// Writer half (RT thread).
pub struct Writer<T> {
    shared: Arc<Shared<T>>,
    back: u8,
}

/// Reader half (helper thread).
pub struct Reader<T> {
    shared: Arc<Shared<T>>,
    front: u8,
    last_seq: u32,
}

/// A triple buffer initialised with `init`.
pub fn triple<T: Copy + Send>(init: T) -> (Writer<T>, Reader<T>) {
    let shared = Arc::new(Shared {
        slots: [
            UnsafeCell::new(init),
            UnsafeCell::new(init),
            UnsafeCell::new(init),
        ],
        middle: AtomicU8::new(1),
        seq: AtomicU32::new(0),
        sleeping: AtomicU32::new(0),
        futex: Futex::new(),
    });
    (
        Writer {
            shared: shared.clone(),
            back: 0,
        },
        Reader {
            shared,
            front: 2,
            last_seq: 0,
        },
    )
}

impl<T: Copy + Send> Writer<T> {
    /// The slot being written (fill it, then [`publish`](Self::publish)).
    pub fn back_mut(&mut self) -> &mut T {
        // SAFETY: the back slot belongs to the writer.
        unsafe { &mut *self.shared.slots[self.back as usize].write_ptr() }
    }
    /// Publishes the back slot as the newest value and wakes a sleeping reader.
    pub fn publish(&mut self) {
        let s = &*self.shared;
        // the borrow `back_mut` handed out ended with this `&mut self`
        s.slots[self.back as usize].end_write();
        let prev = s.middle.swap(self.back | DIRTY, Ordering::AcqRel);
        self.back = prev & 3;
        s.seq.fetch_add(1, Ordering::Release);
        // Pairs with the fence in `Reader::wait`: either the reader sees this publication before
        // it sleeps, or this thread sees `sleeping` set and wakes it (each side stores one word,
        // then loads the other: only SeqCst orders that, and loom models it as fences, not as
        // SeqCst accesses, which it treats as AcqRel).
        fence(Ordering::SeqCst);
        if s.sleeping.load(Ordering::Relaxed) != 0 {
            s.futex.wake(&s.seq);
        }
    }
    /// Copies `v` in and publishes it.
    pub fn write(&mut self, v: &T) {
        *self.back_mut() = *v;
        self.publish();
    }
}

impl<T: Copy + Send> Reader<T> {
    /// The newest published value, `None` when nothing new since the last call.
    pub fn read_new(&mut self) -> Option<&T> {
        let s = &*self.shared;
        if s.middle.load(Ordering::Acquire) & DIRTY == 0 {
            return None;
        }
        // the borrow of the previous call ended with this `&mut self`
        s.slots[self.front as usize].end_read();
        let prev = s.middle.swap(self.front, Ordering::AcqRel);
        self.front = prev & 3;
        // SAFETY: the front slot belongs to the reader now.
        Some(unsafe { &*s.slots[self.front as usize].read_ptr() })
    }
    /// Sleeps until something is published or `timeout` passes.
    pub fn wait(&mut self, timeout: Duration) {
        let s = &*self.shared;
        s.sleeping.store(1, Ordering::Relaxed);
        fence(Ordering::SeqCst); // see `Writer::publish`
        let seq = s.seq.load(Ordering::Relaxed);
        if seq == self.last_seq && s.middle.load(Ordering::Acquire) & DIRTY == 0 {
            s.futex.wait(&s.seq, seq, timeout);
        }
        s.sleeping.store(0, Ordering::Relaxed);
        self.last_seq = s.seq.load(Ordering::Relaxed);
    }
}

/// The reader's sleep: `futex(2)` on the publication counter.
#[cfg(not(loom))]
struct Futex;

#[cfg(not(loom))]
impl Futex {
    fn new() -> Self {
        Futex
    }

    fn wake(&self, word: &AtomicU32) {
        // SAFETY: FUTEX_WAKE on a valid, aligned u32; never blocks.
        unsafe {
            libc::syscall(
                libc::SYS_futex,
                word.as_ptr(),
                libc::FUTEX_WAKE | libc::FUTEX_PRIVATE_FLAG,
                1,
            );
        }
    }

    fn wait(&self, word: &AtomicU32, expected: u32, timeout: Duration) {
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: FUTEX_WAIT on a valid aligned u32 with a valid relative timeout.
        unsafe {
            libc::syscall(
                libc::SYS_futex,
                word.as_ptr(),
                libc::FUTEX_WAIT | libc::FUTEX_PRIVATE_FLAG,
                expected,
                &ts as *const libc::timespec,
            );
        }
    }
}

/// The futex as loom sees it: the kernel's check of the word and queueing of the waiter are atomic
/// with respect to a wake, which a mutex and a condition variable reproduce. The model waits
/// without a timeout, so a wake-up lost between the reader's check and its sleep is a deadlock
/// loom reports.
#[cfg(loom)]
struct Futex {
    queue: loom::sync::Mutex<()>,
    woken: loom::sync::Condvar,
}

#[cfg(loom)]
impl Futex {
    fn new() -> Self {
        Futex {
            queue: loom::sync::Mutex::new(()),
            woken: loom::sync::Condvar::new(),
        }
    }

    fn wake(&self, _word: &AtomicU32) {
        let _queue = self.queue.lock().unwrap();
        self.woken.notify_one();
    }

    fn wait(&self, word: &AtomicU32, expected: u32, _timeout: Duration) {
        let queue = self.queue.lock().unwrap();
        if word.load(Ordering::Relaxed) == expected {
            drop(self.woken.wait(queue).unwrap());
        }
    }
}

#[cfg(all(test, not(loom)))]
mod tests {
    use super::*;

    #[test]
    fn reader_gets_newest_complete_value() {
        let (mut w, mut r) = triple([0u64; 8]);
        assert!(r.read_new().is_none());
        w.write(&[1; 8]);
        w.write(&[2; 8]);
        assert_eq!(r.read_new(), Some(&[2; 8]));
        assert!(r.read_new().is_none());
        w.write(&[3; 8]);
        assert_eq!(r.read_new(), Some(&[3; 8]));
    }

    #[test]
    fn concurrent_values_are_never_torn_and_wait_wakes() {
        let (mut w, mut r) = triple([0u64; 32]);
        let t = std::thread::spawn(move || {
            for i in 1..=200_000u64 {
                w.write(&[i; 32]);
            }
        });
        let mut last = 0;
        while last < 200_000 {
            r.wait(Duration::from_millis(50));
            if let Some(v) = r.read_new() {
                assert!(v.iter().all(|&x| x == v[0]), "torn");
                assert!(v[0] >= last, "went backwards");
                last = v[0];
            }
        }
        t.join().unwrap();
    }
}
