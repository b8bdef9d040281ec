//! One module per fuzz target; each exposes `run(&[u8])`.

pub mod command;
pub mod config;
pub mod frame;
pub mod ledger;
pub mod pg70;
pub mod scenario;
pub mod servo;
