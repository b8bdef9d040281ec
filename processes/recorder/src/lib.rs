//! `recorder`: the cell's observability process, outside the real-time path (DESIGN.md §1). It
//! subscribes to `robot/state` (decimated), `camera/frame` (every planned frame, every N-th
//! other), `supervisor/status` and `supervisor/events`, and writes MCAP files with the Foxglove
//! SDK's schemas — images with the grasp overlay, frame transforms, the cell as scene entities,
//! the TCP path, logs — so Foxglove or Lichtblick opens a run without a plugin. The same channels
//! are served live over Foxglove's WebSocket protocol. It only ever subscribes, with QoS that
//! drops for it: nobody waits for the recorder.
//!
//! - [`record`]: the core ([`record::Recorder`], fed by plain calls) and the loop over the services;
//! - [`select`]: what is kept (state decimation, the frame ring);
//! - [`convert`]: payloads → Foxglove messages;
//! - [`live`]: the live view's front door (the protocol's old and new names);
//! - [`read`]: a recording read back; [`replay`]: its frames published again;
//! - [`topics`], [`time`]: the channels and the one timeline (robot time on the epoch).

pub mod convert;
pub mod live;
pub mod read;
pub mod record;
pub mod replay;
pub mod select;
pub mod time;
pub mod topics;
