//! `rt-sync`: the preallocated lock-free buffers between fri-servo's RT thread and its helper
//! threads (DESIGN.md §5): [`spsc`], the command ring the RT thread reads in place, and
//! [`triple`], the triple buffer it publishes the newest robot state through. Neither allocates,
//! locks or makes a blocking system call after it is created.
//!
//! Built with `RUSTFLAGS="--cfg loom"` (scripts/loom) both run on loom's atomics and cells, and
//! `tests/loom.rs` checks them over every interleaving of one producer and one consumer.

mod sync;

pub mod spsc;
pub mod triple;
