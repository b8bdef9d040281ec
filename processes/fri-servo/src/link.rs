//! Which datagrams on the FRI socket come from the controller: the source address must be
//! `fri.controller_addr`, and within an FRI session the source port must be the one of the
//! session's first valid MSR (fri-1x.md §8: which port the KRC sends from is not documented, so it
//! is learnt, then held). A session ends after [`SESSION_IDLE_NS`] without a valid MSR from it (a
//! KRC that was switched off or restarted its interface); the next valid MSR then starts a new
//! one. Everything else is foreign: counted and ignored, never answered.
//!
//! Runs on the RT thread: no allocation, no system call.

use std::net::{IpAddr, SocketAddr};

/// A session without a valid MSR for this long is over, ns of CLOCK_MONOTONIC. Longer than any
/// pause of the lockstep simulator between cycles; shorter than a KRC's `friClose` + `friOpen`.
pub const SESSION_IDLE_NS: u64 = 2_000_000_000;

/// What [`FriLink::admit`] decided about a datagram's source.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// From the controller (the session's port, or no session yet): decode it.
    Controller,
    /// From another address.
    ForeignAddress,
    /// From the controller's address but not the session's port.
    ForeignPort,
}

/// The controller's address and the current session's port.
#[derive(Debug, Clone, Copy)]
pub struct FriLink {
    controller: IpAddr,
    session_port: Option<u16>,
    last_valid_ns: u64,
    sessions: u64,
}

impl FriLink {
    /// A link that accepts `controller` only.
    pub fn new(controller: IpAddr) -> Self {
        Self {
            controller,
            session_port: None,
            last_valid_ns: 0,
            sessions: 0,
        }
    }

    /// Judges the source of a datagram that arrived at `now_ns` (before it is decoded); ends an
    /// idle session first.
    pub fn admit(&mut self, src: SocketAddr, now_ns: u64) -> Source {
        if src.ip() != self.controller {
            return Source::ForeignAddress;
        }
        if self.session_port.is_some()
            && now_ns.saturating_sub(self.last_valid_ns) > SESSION_IDLE_NS
        {
            self.session_port = None;
        }
        match self.session_port {
            Some(p) if p != src.port() => Source::ForeignPort,
            _ => Source::Controller,
        }
    }

    /// A datagram [`admit`](Self::admit)ted as `Controller` decoded into a valid MSR: starts the
    /// session on its port if none runs, and keeps the session alive.
    pub fn valid_msr(&mut self, src: SocketAddr, now_ns: u64) {
        if self.session_port.is_none() {
            self.session_port = Some(src.port());
            self.sessions += 1;
        }
        self.last_valid_ns = now_ns;
    }

    /// The port of the current session.
    pub fn session_port(&self) -> Option<u16> {
        self.session_port
    }

    /// Sessions started so far.
    pub fn sessions(&self) -> u64 {
        self.sessions
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(ip: [u8; 4], port: u16) -> SocketAddr {
        SocketAddr::from((ip, port))
    }

    #[test]
    fn the_first_valid_msr_fixes_the_port_until_the_session_goes_idle() {
        let mut l = FriLink::new("127.0.0.1".parse().unwrap());
        let krc = at([127, 0, 0, 1], 49939);
        let other = at([127, 0, 0, 1], 50000);
        assert_eq!(
            l.admit(at([127, 0, 0, 2], 49939), 0),
            Source::ForeignAddress
        );
        // before a session, any port of the controller may start one ...
        assert_eq!(l.admit(other, 0), Source::Controller);
        // ... but only a valid MSR does
        assert_eq!(l.admit(krc, 1), Source::Controller);
        l.valid_msr(krc, 1);
        assert_eq!((l.session_port(), l.sessions()), (Some(49939), 1));
        assert_eq!(l.admit(other, 2), Source::ForeignPort);
        assert_eq!(l.admit(krc, 3), Source::Controller);
        l.valid_msr(krc, 3);
        // a foreign port never keeps the session alive; silence ends it
        assert_eq!(l.admit(other, 3 + SESSION_IDLE_NS), Source::ForeignPort);
        assert_eq!(l.admit(other, 4 + SESSION_IDLE_NS), Source::Controller);
        l.valid_msr(other, 4 + SESSION_IDLE_NS);
        assert_eq!((l.session_port(), l.sessions()), (Some(50000), 2));
        assert_eq!(l.admit(krc, 5 + SESSION_IDLE_NS), Source::ForeignPort);
    }
}
