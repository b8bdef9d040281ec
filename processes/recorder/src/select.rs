//! What the recorder keeps, decided without threads or iceoryx2 so it is tested like the servo's
//! cycle: `robot/state` at a rate of robot time plus every state whose guard, fault or mode
//! changed; camera frames every N-th plus every frame a grasp plan was asked for.

use std::collections::VecDeque;

use shared_types::frame::FrameHeader;
use shared_types::state::RobotState;

/// Why a state was kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Keep {
    /// Not kept.
    No,
    /// Its turn at the configured rate.
    Rate,
    /// A guard, fault, mode, result or rejection changed.
    Change,
}

/// The parts of a state whose change is always recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Salient {
    fri_state: u32,
    fri_quality: u32,
    servo_mode: u32,
    faults: u32,
    guard_triggered: u32,
    collision_kind: u32,
    stop_cause: u32,
    result: u32,
    result_id: u64,
    rejected_id: u64,
    speed_override: u32,
}

impl Salient {
    fn of(s: &RobotState) -> Self {
        Self {
            fri_state: s.fri_state,
            fri_quality: s.fri_quality,
            servo_mode: s.servo_mode,
            faults: s.faults,
            guard_triggered: s.guard_triggered,
            collision_kind: s.collision_kind,
            stop_cause: s.stop_cause,
            result: s.result,
            result_id: s.result_id,
            rejected_id: s.rejected_id,
            speed_override: s.speed_override,
        }
    }
}

/// Decimates `robot/state` by robot time.
#[derive(Debug, Clone)]
pub struct StateDecimator {
    period_ns: u64,
    next_ns: u64,
    last: Option<Salient>,
    last_robot_ns: u64,
}

impl StateDecimator {
    /// Keeps one state per `1 / rate_hz` of robot time (plus every salient change).
    pub fn new(rate_hz: f64) -> Self {
        Self {
            period_ns: (1e9 / rate_hz.max(1e-3)).round() as u64,
            next_ns: 0,
            last: None,
            last_robot_ns: 0,
        }
    }

    /// Whether to keep `s`.
    pub fn keep(&mut self, s: &RobotState) -> Keep {
        let salient = Salient::of(s);
        let t = s.robot_time_ns;
        if t < self.last_robot_ns {
            // a restarted servo: robot time counts from zero again
            self.next_ns = 0;
        }
        self.last_robot_ns = t;
        let changed = self.last != Some(salient);
        self.last = Some(salient);
        if changed {
            self.next_ns = t + self.period_ns;
            return Keep::Change;
        }
        if t >= self.next_ns {
            // the next turn is a period after this one's due time, so the rate holds on average
            // even when states arrive a little late
            self.next_ns = (self.next_ns + self.period_ns).max(t + self.period_ns / 2);
            return Keep::Rate;
        }
        Keep::No
    }
}

/// A frame the recorder holds.
#[derive(Debug, Clone)]
pub struct HeldFrame {
    pub header: FrameHeader,
    pub pixels: Vec<u8>,
    /// Already in the recording.
    pub written: bool,
}

/// The last few frames, so a grasp plan that names one is recorded with it even when it was not
/// an N-th frame. Bounded: `capacity` frames, their buffers reused.
#[derive(Debug)]
pub struct FrameRing {
    frames: VecDeque<HeldFrame>,
    capacity: usize,
    every: u64,
    received: u64,
}

impl FrameRing {
    /// Holds `capacity` frames; every `every`-th received frame is due at once.
    pub fn new(capacity: usize, every: u32) -> Self {
        Self {
            frames: VecDeque::with_capacity(capacity.max(1)),
            capacity: capacity.max(1),
            every: u64::from(every.max(1)),
            received: 0,
        }
    }

    /// Takes a frame; `true` when it is due now (an N-th frame; the first is one). The caller
    /// writes it and calls [`FrameRing::mark_written`].
    pub fn push(&mut self, header: FrameHeader, pixels: &[u8]) -> bool {
        let mut slot = if self.frames.len() >= self.capacity {
            self.frames.pop_front().expect("a full ring has a front")
        } else {
            HeldFrame {
                header,
                pixels: Vec::with_capacity(pixels.len()),
                written: false,
            }
        };
        slot.header = header;
        slot.pixels.clear();
        slot.pixels.extend_from_slice(pixels);
        slot.written = false;
        self.frames.push_back(slot);
        let due = self.received.is_multiple_of(self.every);
        self.received += 1;
        due
    }

    /// The held frame with this sequence number.
    pub fn get(&self, seq: u64) -> Option<&HeldFrame> {
        self.frames.iter().find(|f| f.header.seq == seq)
    }

    /// Notes that the frame `seq` is in the recording.
    pub fn mark_written(&mut self, seq: u64) {
        if let Some(f) = self.frames.iter_mut().find(|f| f.header.seq == seq) {
            f.written = true;
        }
    }

    /// The newest frame.
    pub fn newest(&self) -> Option<&HeldFrame> {
        self.frames.back()
    }

    /// Frames received so far.
    pub fn received(&self) -> u64 {
        self.received
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(t_ms: u64) -> RobotState {
        RobotState {
            robot_time_ns: t_ms * 1_000_000,
            ..RobotState::default()
        }
    }

    #[test]
    fn states_are_kept_at_the_rate_of_robot_time_and_on_every_change() {
        let mut d = StateDecimator::new(50.0);
        let mut kept = 0;
        for ms in 0..1000 {
            match d.keep(&state(ms)) {
                Keep::No => {}
                Keep::Rate | Keep::Change => kept += 1,
            }
        }
        assert_eq!(kept, 50, "1 s of 1 ms cycles at 50 Hz");
        let mut s = state(1000);
        s.guard_triggered = 1;
        assert_eq!(d.keep(&s), Keep::Change, "a guard trips: kept at once");
        s.robot_time_ns += 1_000_000;
        assert_eq!(d.keep(&s), Keep::No);
        s.faults = 4;
        assert_eq!(d.keep(&s), Keep::Change);
        // a restarted servo: robot time from zero, the rate goes on
        s.robot_time_ns = 0;
        assert_eq!(d.keep(&s), Keep::Rate);
    }

    #[test]
    fn the_ring_holds_the_last_frames_and_says_which_are_due() {
        let mut r = FrameRing::new(3, 4);
        let mut due = Vec::new();
        for seq in 1..=9u64 {
            let h = FrameHeader {
                seq,
                ..FrameHeader::default()
            };
            if r.push(h, &[seq as u8; 8]) {
                due.push(seq);
                r.mark_written(seq);
            }
        }
        assert_eq!(due, vec![1, 5, 9], "the first and every 4th");
        assert!(r.get(6).is_none(), "only the last three are held");
        let f = r.get(8).unwrap();
        assert_eq!(f.pixels, vec![8u8; 8]);
        assert!(!f.written);
        assert!(r.get(9).unwrap().written);
        assert_eq!(r.newest().unwrap().header.seq, 9);
        assert_eq!(r.received(), 9);
    }
}
