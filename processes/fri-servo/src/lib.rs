//! `fri-servo`: the real-time FRI servo (DESIGN.md §1, §5). One RT thread answers every MSR of the
//! KRC; helper threads do all iceoryx2 I/O and exchange data with it through preallocated
//! lock-free buffers.

pub mod alloc_count;
pub mod core;
pub mod drops;
pub mod hist;
pub mod input;
pub mod krl;
pub mod link;
pub mod mailbox;
pub mod notify;
pub mod peer;
pub mod runtime;
pub mod testkit;

/// The lock-free buffers (the command ring, the state triple buffer) live in `rt-sync`, where the
/// loom models check them.
pub use rt_sync::{spsc, triple};
