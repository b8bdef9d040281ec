//! One timeline for a recording: robot time (DESIGN.md §3), placed on the Unix epoch where the
//! recorder first saw it. Every payload carries the robot time it refers to, so frames, states,
//! plans and events line up in Foxglove exactly as the cell lived them — in lockstep simulation
//! too, where robot time runs faster than the wall clock.

/// A robot time that runs backwards by more than this starts a new base (a restarted servo).
const REBASE_BACK_NS: u64 = 1_000_000_000;

/// Maps robot time to Unix nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TimeBase {
    /// Unix ns at robot time zero, once a `robot/state` was seen.
    unix_at_robot_zero_ns: Option<i128>,
    last_robot_ns: u64,
}

impl TimeBase {
    /// A base not yet set: times map to the wall clock given.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes the robot time of a `robot/state` seen at `unix_now_ns`: the first sets the base, a
    /// jump back of more than a second (a restarted servo) sets it again.
    pub fn observe(&mut self, robot_time_ns: u64, unix_now_ns: u64) {
        let rebase = match self.unix_at_robot_zero_ns {
            None => true,
            Some(_) => robot_time_ns + REBASE_BACK_NS < self.last_robot_ns,
        };
        if rebase {
            self.unix_at_robot_zero_ns = Some(i128::from(unix_now_ns) - i128::from(robot_time_ns));
        }
        self.last_robot_ns = robot_time_ns;
    }

    /// Unix ns of a robot time; the wall clock `unix_now_ns` while no base is set or for a robot
    /// time of 0 (unknown).
    pub fn unix_ns(&self, robot_time_ns: u64, unix_now_ns: u64) -> u64 {
        match self.unix_at_robot_zero_ns {
            Some(base) if robot_time_ns > 0 => {
                (base + i128::from(robot_time_ns)).clamp(0, i128::from(u64::MAX)) as u64
            }
            _ => unix_now_ns,
        }
    }

    /// Robot time the last `robot/state` carried, ns.
    pub fn robot_now_ns(&self) -> u64 {
        self.last_robot_ns
    }
}

/// Unix time now, ns.
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// A Foxglove timestamp of Unix nanoseconds.
pub fn timestamp(unix_ns: u64) -> foxglove::messages::Timestamp {
    let sec = (unix_ns / 1_000_000_000).min(u64::from(u32::MAX)) as u32;
    foxglove::messages::Timestamp::new(sec, (unix_ns % 1_000_000_000) as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_time_lands_on_the_epoch_where_it_was_first_seen_and_a_servo_restart_rebases() {
        let mut t = TimeBase::new();
        assert_eq!(t.unix_ns(5, 1_000), 1_000, "no base yet: the wall clock");
        t.observe(2_000_000_000, 10_000_000_000);
        assert_eq!(t.unix_ns(3_000_000_000, 99), 11_000_000_000);
        assert_eq!(t.unix_ns(0, 77), 77, "unknown robot time: the wall clock");
        // lockstep: robot time runs ahead of the wall clock, the base stays
        t.observe(9_000_000_000, 10_500_000_000);
        assert_eq!(t.unix_ns(9_000_000_000, 0), 17_000_000_000);
        // a restarted servo counts from zero again
        t.observe(1_000_000, 20_000_000_000);
        assert_eq!(t.unix_ns(1_000_000, 0), 20_000_000_000);
        assert_eq!(t.robot_now_ns(), 1_000_000);
        assert_eq!(timestamp(1_500_000_000).nsec(), 500_000_000);
    }
}
