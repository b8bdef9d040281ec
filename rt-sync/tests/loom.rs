//! loom models of the two buffers: one producer and one consumer thread, every interleaving of
//! their atomic operations (no preemption bound) and every value a relaxed or acquire load may
//! return. Run by scripts/loom (`RUSTFLAGS="--cfg loom"`); without that cfg this file is empty.
//!
//! Each half of the ring keeps its own index locally rather than loading the atomic only it
//! stores; besides saving a load, that matters to loom, whose search remembers only an object's
//! last access and so would miss the other side's load behind a thread's load of its own index.
//!
//! Each model prints how many executions loom explored. A data race on a slot (the other side
//! touching a slot while a borrow of it is live), a lost wake-up (a deadlock: the futex is
//! modelled without a timeout) or a failed assertion fails the test with the interleaving.
#![cfg(loom)]

use loom::thread;
use rt_sync::{spsc, triple};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

/// Runs `model` under loom's exhaustive search, prints the number of executions and returns it.
fn explore(name: &str, model: impl Fn() + Sync + Send + 'static) -> usize {
    let executions = std::sync::Arc::new(AtomicUsize::new(0));
    let counter = executions.clone();
    let mut builder = loom::model::Builder::new();
    builder.preemption_bound = None;
    builder.check(move || {
        counter.fetch_add(1, Ordering::Relaxed);
        model();
    });
    let n = executions.load(Ordering::Relaxed);
    println!("loom: {name}: {n} executions explored");
    assert!(
        n > 1,
        "{name}: loom explored a single execution: the model has no concurrency"
    );
    n
}

/// A slot value of two words written separately, so a torn read shows as unequal halves.
type Pair = [u64; 2];

fn pair(v: u64) -> Pair {
    [v, v.wrapping_mul(1_000_003)]
}

fn unpair(p: &Pair) -> u64 {
    assert_eq!(p[1], p[0].wrapping_mul(1_000_003), "torn slot {p:?}");
    p[0]
}

/// Capacity 2, three entries: the producer wraps around (the third entry reuses the first
/// entry's slot) while the consumer reads each entry in place (peek), then releases it (pop).
/// Every entry arrives once, whole, in order.
#[test]
fn ring_wraps_around_in_order() {
    const ENTRIES: u64 = 3;
    explore("ring_wraps_around_in_order", || {
        let (mut tx, mut rx) = spsc::channel(2, || pair(0));
        let producer = thread::spawn(move || {
            for v in 1..=ENTRIES {
                while !tx.try_push_with(|slot| *slot = pair(v)) {
                    thread::yield_now();
                }
            }
        });
        for expect in 1..=ENTRIES {
            let got = loop {
                if let Some(entry) = rx.peek() {
                    break unpair(entry);
                }
                thread::yield_now();
            };
            assert_eq!(got, expect, "out of order");
            rx.pop();
        }
        assert!(rx.peek().is_none(), "an entry twice");
        producer.join().unwrap();
    });
}

/// Capacity 2, three pushes tried once each while the consumer takes at most one entry: a push
/// is refused exactly when the ring is full (so the third only fits after the consumer released
/// the first), a refused push changes nothing, and what was accepted drains in order.
#[test]
fn full_ring_refuses_and_keeps_its_entries() {
    explore("full_ring_refuses_and_keeps_its_entries", || {
        let (mut tx, mut rx) = spsc::channel(2, || pair(0));
        let producer = thread::spawn(move || {
            let accepted: Vec<u64> = (1..=3)
                .filter(|&v| tx.try_push_with(|slot| *slot = pair(v)))
                .collect();
            (tx, accepted)
        });
        let popped_early = rx.peek().map(unpair);
        if popped_early.is_some() {
            rx.pop();
        }
        let (tx, accepted) = producer.join().unwrap();
        assert!(
            accepted.starts_with(&[1, 2]),
            "an empty ring of 2 refused one of the first two pushes: {accepted:?}"
        );
        if accepted.len() == 3 {
            assert_eq!(
                popped_early,
                Some(1),
                "a third entry was accepted while the ring held two"
            );
        }
        if let Some(first) = popped_early {
            assert_eq!(first, 1, "the consumer's first entry");
        }
        let mut drained = Vec::new();
        while let Some(entry) = rx.peek() {
            drained.push(unpair(entry));
            rx.pop();
        }
        let mut delivered: Vec<u64> = popped_early.into_iter().collect();
        delivered.extend(drained);
        assert_eq!(
            delivered, accepted,
            "accepted entries lost, duplicated or reordered"
        );
        assert!(tx.is_empty());
    });
}

/// The writer publishes three values (the second and third overwrite a middle slot the reader
/// may not have taken) while the reader reads twice: a value is whole, never older than one the
/// reader saw before, and the newest one is not lost (a read after the writer finished returns
/// it unless the reader already has it).
#[test]
fn triple_overwrites_never_tear_or_go_back() {
    explore("triple_overwrites_never_tear_or_go_back", || {
        let (mut w, mut r) = triple::triple(pair(0));
        let writer = thread::spawn(move || {
            for v in 1..=3 {
                *w.back_mut() = pair(v);
                w.publish();
            }
        });
        let mut newest = 0;
        for _ in 0..2 {
            if let Some(v) = r.read_new() {
                let v = unpair(v);
                assert!(v > newest, "read {v} after {newest}");
                newest = v;
            }
        }
        writer.join().unwrap();
        match r.read_new() {
            Some(v) => assert_eq!(unpair(v), 3, "the last read after the writer finished"),
            None => assert_eq!(newest, 3, "the newest value was lost"),
        }
        assert!(r.read_new().is_none(), "the same value twice");
    });
}

/// The reader sleeps in `wait` until the writer's publication arrives: the writer's check of the
/// `sleeping` flag and the reader's check of the publication counter never both miss each other
/// (a missed wake-up would leave the reader asleep, which loom reports as a deadlock). One
/// publication: with two the exhaustive search does not finish in minutes.
#[test]
fn triple_wait_is_always_woken() {
    const VALUES: u64 = 1;
    explore("triple_wait_is_always_woken", || {
        let (mut w, mut r) = triple::triple(pair(0));
        let writer = thread::spawn(move || {
            for v in 1..=VALUES {
                w.write(&pair(v));
            }
        });
        let mut newest = 0;
        while newest < VALUES {
            r.wait(Duration::from_secs(3600));
            if let Some(v) = r.read_new() {
                let v = unpair(v);
                assert!(v > newest, "read {v} after {newest}");
                newest = v;
            }
        }
        writer.join().unwrap();
    });
}
