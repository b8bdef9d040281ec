//! `recorder replay`: a recording's frames (and robot states) published again on `camera/frame`
//! and `robot/state` of a private iceoryx2 prefix, paced by their log times, so a planner (or any
//! subscriber) started on that prefix sees what the cell saw.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Result;
use iceoryx2::prelude::*;
use serde::Serialize;
use shared_types::frame::{frame_publisher, open_camera_frame};
use shared_types::services::open_robot_state;

use crate::read::Recording;

/// How to replay.
#[derive(Debug, Clone, Copy)]
pub struct ReplayOptions {
    /// Playback speed (1 = as recorded; 0 = as fast as possible).
    pub speed: f64,
    /// Publish the robot states too.
    pub states: bool,
}

/// What a replay published.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct ReplayStats {
    pub frames: u64,
    pub states: u64,
    /// Wall time the replay took, s.
    pub wall_s: f64,
    /// Log time it covered, s.
    pub recorded_s: f64,
}

enum Item<'a> {
    Frame(&'a crate::read::RecordedFrame),
    State(&'a crate::read::RecordedState),
}

/// Publishes `rec` on the node's prefix until done or `stop`.
pub fn replay(
    node: &Node<ipc::Service>,
    rec: &Recording,
    o: &ReplayOptions,
    stop: &AtomicBool,
) -> Result<ReplayStats> {
    let frames_svc = open_camera_frame(node)?;
    let frames_pub = frame_publisher(&frames_svc)?;
    let states_svc = open_robot_state(node)?;
    let states_pub = if o.states {
        Some(states_svc.publisher_builder().create().map_err(|e| {
            anyhow::anyhow!(
                "unable to publish robot/state (is a servo on this prefix?) since {e:?}"
            )
        })?)
    } else {
        None
    };
    let mut items: Vec<(u64, Item<'_>)> = rec
        .frames
        .iter()
        .map(|f| (f.log_time_ns, Item::Frame(f)))
        .collect();
    if o.states {
        items.extend(rec.states.iter().map(|s| (s.log_time_ns, Item::State(s))));
    }
    items.sort_by_key(|(t, _)| *t);
    let first = items.first().map(|(t, _)| *t).unwrap_or(0);
    let last = items.last().map(|(t, _)| *t).unwrap_or(0);
    let t0 = Instant::now();
    let mut st = ReplayStats::default();
    for (t, item) in items {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        if o.speed > 0.0 {
            let due = Duration::from_secs_f64((t - first) as f64 * 1e-9 / o.speed);
            if let Some(wait) = due.checked_sub(t0.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        match item {
            Item::Frame(f) => {
                let mut s = frames_pub.loan_slice_uninit(f.pixels.len()).map_err(|e| {
                    anyhow::anyhow!("unable to loan a camera/frame sample since {e:?}")
                })?;
                *s.user_header_mut() = f.header;
                s.write_from_slice(&f.pixels).send().map_err(|e| {
                    anyhow::anyhow!("unable to send a camera/frame sample since {e:?}")
                })?;
                st.frames += 1;
            }
            Item::State(s) => {
                if let Some(p) = &states_pub {
                    p.send_copy(s.state)
                        .map_err(|e| anyhow::anyhow!("unable to send robot/state since {e:?}"))?;
                    st.states += 1;
                }
            }
        }
    }
    st.wall_s = t0.elapsed().as_secs_f64();
    st.recorded_s = (last - first) as f64 * 1e-9;
    Ok(st)
}
