//! Time helpers and the `sim/clock` payload of the lockstep clock (DESIGN.md §3).
//!
//! Every non-RT participant (supervisor, planner, the simulator's renderer, tests) that must stop
//! robot time while it thinks publishes [`ClockFlag`]s on `sim/clock`: `busy = 1` before it
//! starts thinking, `busy = 0` when it is done. `robot-sim --clock lockstep` sends the next MSR only
//! when no registered participant is busy. A participant is keyed by `participant_id`; a
//! participant whose process (`pid`) is gone counts as idle, so a SIGKILLed busy peer cannot freeze
//! the clock. In `realtime` mode the flags are ignored.
//!
//! Publishing uses the opener [`crate::services::open_sim_clock`]; [`crate::ipc::ClockParticipant`]
//! wraps the publisher.

use iceoryx2::prelude::*;

/// CLOCK_MONOTONIC now, ns.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid pointer to a timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Robot time of a cycle count at a period, ns.
pub fn robot_time_ns(cycles: u64, period_s: f64) -> u64 {
    (cycles as f64 * period_s * 1e9).round() as u64
}

/// Seconds → ns (saturating, non-negative).
pub fn s_to_ns(s: f64) -> u64 {
    if s.is_finite() && s > 0.0 {
        (s * 1e9).round().min(u64::MAX as f64) as u64
    } else {
        0
    }
}

/// One busy/idle flag of a lockstep participant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("tidyarm::v2::ClockFlag")]
#[repr(C)]
pub struct ClockFlag {
    /// Unique per participant (e.g. `pid << 16 | index`).
    pub participant_id: u64,
    /// Process id of the participant (liveness: a gone pid counts as idle).
    pub pid: u32,
    /// One of [`clock_busy`]: 1 = busy (robot time must not advance), 0 = idle, 2 = leaving
    /// (deregister), 3 = idle for `idle_cycles` more cycles, then busy.
    pub busy: u32,
    /// Increments with every flag the participant sends.
    pub seq: u64,
    /// Robot time the participant last saw when it sent this flag, ns.
    pub robot_time_ns: u64,
    /// CLOCK_MONOTONIC when sent, ns.
    pub wall_time_ns: u64,
    /// With [`clock_busy::IDLE_FOR`]: how many more MSRs may go out before the participant
    /// counts as busy (a deterministic step, whatever the participant's scheduling).
    pub idle_cycles: u64,
    /// Participant name, NUL-padded ASCII (for reports).
    pub name: [u8; 32],
}

/// `ClockFlag::busy` values.
pub mod clock_busy {
    /// Idle.
    pub const IDLE: u32 = 0;
    /// Busy: hold robot time.
    pub const BUSY: u32 = 1;
    /// Leaving: forget this participant.
    pub const LEAVING: u32 = 2;
    /// Idle for `idle_cycles` more cycles, then busy until the next flag.
    pub const IDLE_FOR: u32 = 3;
}

impl ClockFlag {
    /// A flag with `name` truncated to 32 bytes.
    pub fn new(participant_id: u64, name: &str, busy: u32, seq: u64, robot_time_ns: u64) -> Self {
        let mut n = [0u8; 32];
        let b = name.as_bytes();
        let len = b.len().min(32);
        n[..len].copy_from_slice(&b[..len]);
        Self {
            participant_id,
            pid: std::process::id(),
            busy,
            seq,
            robot_time_ns,
            wall_time_ns: monotonic_ns(),
            idle_cycles: 0,
            name: n,
        }
    }
    /// The name as a string (lossy).
    pub fn name_str(&self) -> String {
        let end = self.name.iter().position(|&c| c == 0).unwrap_or(32);
        String::from_utf8_lossy(&self.name[..end]).into_owned()
    }
    /// True when the participant's process still exists.
    pub fn process_alive(&self) -> bool {
        // SAFETY: kill with signal 0 only checks existence/permission.
        let r = unsafe { libc::kill(self.pid as libc::pid_t, 0) };
        r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flag_name_and_liveness() {
        let f = ClockFlag::new(
            7,
            "a-very-long-participant-name-that-overflows",
            clock_busy::BUSY,
            1,
            0,
        );
        assert_eq!(f.name_str().len(), 32);
        assert!(f.process_alive());
        let mut g = f;
        g.pid = 0x3fff_fff0; // beyond pid_max
        assert!(!g.process_alive());
        assert!(monotonic_ns() > 0);
        assert_eq!(robot_time_ns(500, 0.002), 1_000_000_000);
        assert_eq!(s_to_ns(f64::NAN), 0);
    }
}
