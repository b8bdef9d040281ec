//! Reading a recording back: its channels with their schemas and counts, the frames with their
//! exact headers, the robot states, the supervisor's events and the configuration. A file cut
//! short (a recorder killed before it finished) is read up to its last complete chunk and says so.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use foxglove::Decode;
use foxglove::messages::RawImage;
use serde::Serialize;
use serde_json::Value;
use shared_types::frame::FrameHeader;
use shared_types::state::RobotState;

use crate::convert::state_from_json;
use crate::topics;

/// Why a recording could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("unable to read {path} since {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not an MCAP file: {message}")]
    NotMcap { path: PathBuf, message: String },
    #[error("{path}: message {index} on {topic}: {message}")]
    Message {
        path: PathBuf,
        index: u64,
        topic: String,
        message: String,
    },
}

/// One channel of a recording.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ChannelSummary {
    pub schema: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub messages: u64,
}

/// A recorded camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedFrame {
    pub log_time_ns: u64,
    pub header: FrameHeader,
    pub pixels: Vec<u8>,
}

/// A recorded `robot/state` (its recorded view).
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedState {
    pub log_time_ns: u64,
    pub state: RobotState,
}

/// A recorded `supervisor/events` payload.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedEvent {
    pub log_time_ns: u64,
    pub kind: String,
    pub seq: u64,
    pub body: Value,
}

/// A recording, read whole.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    pub path: PathBuf,
    pub bytes: u64,
    pub channels: BTreeMap<String, ChannelSummary>,
    pub frames: Vec<RecordedFrame>,
    pub states: Vec<RecordedState>,
    pub events: Vec<RecordedEvent>,
    /// The configuration the cell ran with (`/tidyarm/config`).
    pub config_toml: Option<String>,
    /// First and last log time, ns.
    pub start_ns: u64,
    pub end_ns: u64,
    /// Why reading stopped before the end of the file (a torn file), if it did.
    pub torn: Option<String>,
}

impl Recording {
    /// Reads `path`.
    pub fn open(path: &Path) -> Result<Recording, ReadError> {
        let buf = std::fs::read(path).map_err(|source| ReadError::Io {
            path: path.into(),
            source,
        })?;
        Self::from_bytes(path, &buf)
    }

    /// Reads a recording held in memory (`path` names it in errors).
    pub fn from_bytes(path: &Path, buf: &[u8]) -> Result<Recording, ReadError> {
        if !buf.starts_with(mcap::MAGIC) {
            return Err(ReadError::NotMcap {
                path: path.into(),
                message: format!(
                    "it does not begin with the MCAP magic bytes ({} bytes long)",
                    buf.len()
                ),
            });
        }
        let stream =
            mcap::MessageStream::new_with_options(buf, mcap::read::Options::IgnoreEndMagic.into())
                .map_err(|e| ReadError::NotMcap {
                    path: path.into(),
                    message: e.to_string(),
                })?;
        let mut r = Recording {
            path: path.into(),
            bytes: buf.len() as u64,
            start_ns: u64::MAX,
            ..Recording::default()
        };
        let mut pending_header: Option<FrameHeader> = None;
        for (index, m) in stream.enumerate() {
            let m = match m {
                Ok(m) => m,
                Err(e) => {
                    r.torn = Some(e.to_string());
                    break;
                }
            };
            let topic = m.channel.topic.clone();
            let bad = |message: String| ReadError::Message {
                path: path.into(),
                index: index as u64,
                topic: topic.clone(),
                message,
            };
            let entry = r
                .channels
                .entry(topic.clone())
                .or_insert_with(|| ChannelSummary {
                    schema: m
                        .channel
                        .schema
                        .as_ref()
                        .map(|s| s.name.clone())
                        .unwrap_or_default(),
                    schema_encoding: m
                        .channel
                        .schema
                        .as_ref()
                        .map(|s| s.encoding.clone())
                        .unwrap_or_default(),
                    message_encoding: m.channel.message_encoding.clone(),
                    messages: 0,
                });
            entry.messages += 1;
            r.start_ns = r.start_ns.min(m.log_time);
            r.end_ns = r.end_ns.max(m.log_time);
            let json = || serde_json::from_slice::<Value>(&m.data).map_err(|e| bad(e.to_string()));
            match topic.as_str() {
                topics::FRAME_HEADER => {
                    pending_header =
                        Some(serde_json::from_value(json()?).map_err(|e| bad(e.to_string()))?);
                }
                topics::IMAGE => {
                    let img = RawImage::decode(&m.data[..]).map_err(|e| bad(e.to_string()))?;
                    let header = pending_header
                        .take()
                        .ok_or_else(|| bad("an image without its frame header before it".into()))?;
                    if header.width != img.width
                        || header.height != img.height
                        || header.stride != img.step
                    {
                        return Err(bad(format!(
                            "image {}x{} (step {}) does not match its header {}x{} (stride {})",
                            img.width,
                            img.height,
                            img.step,
                            header.width,
                            header.height,
                            header.stride
                        )));
                    }
                    r.frames.push(RecordedFrame {
                        log_time_ns: m.log_time,
                        header,
                        pixels: img.data.to_vec(),
                    });
                }
                topics::ROBOT_STATE => r.states.push(RecordedState {
                    log_time_ns: m.log_time,
                    state: state_from_json(&json()?),
                }),
                topics::EVENTS => {
                    let v = json()?;
                    r.events.push(RecordedEvent {
                        log_time_ns: m.log_time,
                        kind: v.get("kind").and_then(Value::as_str).unwrap_or("").into(),
                        seq: v.get("seq").and_then(Value::as_u64).unwrap_or(0),
                        body: v.get("body").cloned().unwrap_or(Value::Null),
                    });
                }
                topics::CONFIG if r.config_toml.is_none() => {
                    r.config_toml = json()?
                        .get("toml")
                        .and_then(Value::as_str)
                        .map(str::to_string);
                }
                _ => {}
            }
        }
        if r.start_ns == u64::MAX {
            r.start_ns = 0;
        }
        Ok(r)
    }

    /// The recorded frame with this sequence number.
    pub fn frame(&self, seq: u64) -> Option<&RecordedFrame> {
        self.frames.iter().find(|f| f.header.seq == seq)
    }

    /// The `grasp_plan` events, in order.
    pub fn grasp_plans(&self) -> impl Iterator<Item = &RecordedEvent> {
        self.events.iter().filter(|e| e.kind == "grasp_plan")
    }

    /// Length of the recording (log time), s.
    pub fn duration_s(&self) -> f64 {
        self.end_ns.saturating_sub(self.start_ns) as f64 * 1e-9
    }

    /// What `recorder info` prints.
    pub fn summary_json(&self) -> Value {
        serde_json::json!({
            "path": self.path,
            "bytes": self.bytes,
            "duration_s": self.duration_s(),
            "mb_per_minute": if self.duration_s() > 0.0 { self.bytes as f64 / 1e6 / (self.duration_s() / 60.0) } else { 0.0 },
            "channels": self.channels,
            "frames": self.frames.len(),
            "states": self.states.len(),
            "events": self.events.len(),
            "grasp_plans": self.grasp_plans().count(),
            "has_config": self.config_toml.is_some(),
            "torn": self.torn,
        })
    }
}
