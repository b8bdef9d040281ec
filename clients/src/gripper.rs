//! The PG70 gripper client: the host side of the Schunk PG70's RS232 line (a real
//! `/dev/ttyUSB0`, or robot-sim's PTY, also through the `gripper.sim_pty_link` symlink), speaking
//! the SCHUNK Motion Protocol subset of [`shared_types::pg70`]. The device is opened with the
//! `serialport` crate, exclusively (a second opener, another supervisor say, is refused), raw
//! 9600 8N1 without flow control.
//!
//! Two layers:
//! - non-blocking, for a state machine that keeps its own timeouts in robot time (DESIGN.md §3):
//!   [`Gripper::send`] or the checked senders ([`Gripper::send_move`], [`Gripper::send_grip`],
//!   [`Gripper::send_get_state`], [`Gripper::send_stop`], [`Gripper::send_reference`],
//!   [`Gripper::send_ack`]) write a request; [`Gripper::poll`] returns whatever arrived within a
//!   timeout (answers and spontaneous messages alike); [`GripperState::from_reply`] and
//!   [`MotionEnd::from_reply`] read them;
//! - blocking conveniences ([`Gripper::reference`], [`Gripper::move_to`], [`Gripper::grip`],
//!   [`Gripper::state`], …) that wait for the module's immediate answer with a wall-clock
//!   timeout (a watchdog against a dead line, not a protocol timeout) and keep the other messages
//!   for [`Gripper::take_events`], and [`Gripper::wait_motion_end`] for the spontaneous
//!   `CMD_POS_REACHED` / `CMD_MOVE_BLOCKED`.
//!
//! Units at this API are SI (m, m/s, N); the wire uses mm and A (`newton_per_amp` converts).
//!
//! ```no_run
//! use std::time::Duration;
//! use tidyarm_client::gripper::{DriverConfig, Gripper, GripperState, MotionEnd};
//!
//! let cfg = rt_config::Config::default();
//! let mut g = Gripper::open(&cfg.gripper.serial_device, DriverConfig::from_config(&cfg)).unwrap();
//! g.send_grip(14.0, None).unwrap();
//! g.send_get_state().unwrap();
//! loop {
//!     for r in g.poll(Duration::from_millis(1)).unwrap() {
//!         if let Some(s) = GripperState::from_reply(&r) {
//!             println!("opening {:.4} m", s.opening_m);
//!         }
//!         if let Some(end) = MotionEnd::from_reply(&r) {
//!             println!("{end:?}");
//!             return;
//!         }
//!     }
//!     // ... tick the robot's clock, check the robot-time timeout ...
//! }
//! ```

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serialport::{DataBits, FlowControl, Parity, SerialPort, StopBits, TTYPort};
use shared_types::pg70::{Command, FrameReader, Reply, cmd, state_mode, status};
use thiserror::Error;

/// The PG70's RS232 rate (a PTY ignores it).
pub const BAUD: u32 = 9600;

/// Gripper errors.
#[derive(Debug, Error)]
pub enum GripperError {
    /// The serial device could not be opened or configured (missing, not a terminal, or in use
    /// by another process: the open is exclusive).
    #[error("unable to open the PG70 line {path} since {source}")]
    Open {
        /// The device path as given.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// Reading or writing the line failed.
    #[error("unable to {what} on the PG70 line {path} since {source}")]
    Io {
        /// What was attempted.
        what: &'static str,
        /// The device path.
        path: PathBuf,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// No answer within the timeout.
    #[error(
        "unable to {what} since the PG70 (module {module_id}) did not answer within {timeout_s} s"
    )]
    Timeout {
        /// What was attempted.
        what: String,
        /// The module id asked.
        module_id: u8,
        /// The wall-clock watchdog, s.
        timeout_s: f64,
    },
    /// The module refused the request (D-Len 2 answer).
    #[error("unable to {what} since the PG70 refused it with code {code:#04x}")]
    Refused {
        /// What was attempted.
        what: String,
        /// The module's error code.
        code: u8,
    },
    /// The module reported an error (it must be acknowledged).
    #[error("unable to {what} since the PG70 reports error {code:#04x} (acknowledge it first)")]
    ModuleError {
        /// What was attempted.
        what: String,
        /// The module's error code.
        code: u8,
    },
    /// A value is outside what the gripper can do.
    #[error("unable to {what} since {key} = {value} is outside {allowed}")]
    Range {
        /// What was attempted.
        what: String,
        /// The argument.
        key: &'static str,
        /// Its value.
        value: f64,
        /// The allowed range, as text.
        allowed: String,
    },
}

/// The gripper's state from GET_STATE.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperState {
    /// Total opening between the jaws (m; NaN when the report carries no position).
    pub opening_m: f64,
    /// Opening rate (m/s) if reported.
    pub velocity_mps: Option<f64>,
    /// Motor current (A) if reported.
    pub current_a: Option<f64>,
    /// [`status`] bits.
    pub status: u8,
    /// Error code (0 = none).
    pub error: u8,
}

impl GripperState {
    /// The state a `GET_STATE` answer or a periodic state report carries (None for other messages).
    pub fn from_reply(r: &Reply) -> Option<Self> {
        match *r {
            Reply::State {
                position_mm,
                velocity_mm_s,
                current_a,
                status,
                error,
            } => Some(Self {
                opening_m: position_mm.map_or(f64::NAN, |p| f64::from(p) * 1e-3),
                velocity_mps: velocity_mm_s.map(|v| f64::from(v) * 1e-3),
                current_a: current_a.map(f64::from),
                status,
                error,
            }),
            _ => None,
        }
    }
    /// Referenced?
    pub fn referenced(&self) -> bool {
        self.status & status::REFERENCED != 0
    }
    /// Moving?
    pub fn moving(&self) -> bool {
        self.status & status::MOVING != 0
    }
}

/// How a motion ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotionEnd {
    /// The target opening was reached (m).
    Reached {
        /// Opening, m.
        opening_m: f64,
    },
    /// The jaws were blocked, e.g. by the grasped object (m).
    Blocked {
        /// Opening, m.
        opening_m: f64,
    },
}

impl MotionEnd {
    /// The end a spontaneous `CMD_POS_REACHED` / `CMD_MOVE_BLOCKED` reports (None otherwise).
    pub fn from_reply(r: &Reply) -> Option<Self> {
        match *r {
            Reply::PosReached { position_mm } => Some(Self::Reached {
                opening_m: f64::from(position_mm) * 1e-3,
            }),
            Reply::MoveBlocked { position_mm } => Some(Self::Blocked {
                opening_m: f64::from(position_mm) * 1e-3,
            }),
            _ => None,
        }
    }
    /// The opening at the end, m.
    pub fn opening_m(&self) -> f64 {
        match *self {
            Self::Reached { opening_m } | Self::Blocked { opening_m } => opening_m,
        }
    }
}

/// Gripper settings.
#[derive(Debug, Clone, PartialEq)]
pub struct DriverConfig {
    /// SMP module id.
    pub module_id: u8,
    /// Largest opening, m.
    pub opening_max_m: f64,
    /// Largest jaw speed, m/s.
    pub speed_max_mps: f64,
    /// Largest jaw acceleration, m/s².
    pub accel_max_mps2: f64,
    /// Grip force per jaw per ampere of motor current, N/A.
    pub newton_per_amp: f64,
    /// Largest grip current, A.
    pub current_max_a: f64,
    /// Wall-clock watchdog for immediate answers (and for writing).
    pub answer_timeout: Duration,
}

impl DriverConfig {
    /// From `[gripper]`.
    pub fn from_config(cfg: &rt_config::Config) -> DriverConfig {
        let g = &cfg.gripper;
        DriverConfig {
            module_id: g.module_id,
            opening_max_m: g.opening_max_m,
            speed_max_mps: g.speed_max_mps,
            accel_max_mps2: g.accel_max_mps2,
            newton_per_amp: g.newton_per_amp,
            current_max_a: g.current_max_a,
            answer_timeout: Duration::from_secs(1),
        }
    }

    /// The `MOVE_POS` request for `opening_m` with speed/acceleration limits (None = the
    /// configured maxima), checked against the gripper's range.
    pub fn move_command(
        &self,
        opening_m: f64,
        speed_mps: Option<f64>,
        accel_mps2: Option<f64>,
    ) -> Result<Command, GripperError> {
        if !(0.0..=self.opening_max_m).contains(&opening_m) {
            return Err(GripperError::Range {
                what: format!("move the PG70 to {opening_m:.4} m"),
                key: "opening_m",
                value: opening_m,
                allowed: format!("[0, {}] m", self.opening_max_m),
            });
        }
        let v = speed_mps
            .unwrap_or(self.speed_max_mps)
            .clamp(1e-4, self.speed_max_mps);
        let a = accel_mps2
            .unwrap_or(self.accel_max_mps2)
            .clamp(1e-4, self.accel_max_mps2);
        Ok(Command::MovePos {
            position_mm: (opening_m * 1e3) as f32,
            velocity_mm_s: Some((v * 1e3) as f32),
            acceleration_mm_s2: Some((a * 1e3) as f32),
            current_a: None,
        })
    }

    /// The `MOVE_GRIP` request for a grip force per jaw of `force_n` (converted to current).
    pub fn grip_command(
        &self,
        force_n: f64,
        speed_mps: Option<f64>,
    ) -> Result<Command, GripperError> {
        let amps = force_n / self.newton_per_amp;
        if !(amps > 0.0 && amps <= self.current_max_a) {
            return Err(GripperError::Range {
                what: format!("grip with {force_n} N"),
                key: "force_n",
                value: force_n,
                allowed: format!("(0, {}] N", self.current_max_a * self.newton_per_amp),
            });
        }
        Ok(Command::MoveGrip {
            current_a: amps as f32,
            velocity_mm_s: speed_mps.map(|v| (v.clamp(1e-4, self.speed_max_mps) * 1e3) as f32),
        })
    }
}

/// A one-shot `GET_STATE` with position, velocity and current.
const STATE_QUERY: Command = Command::GetState {
    period_s: 0.0,
    mode: state_mode::POSITION_VELOCITY_CURRENT,
};

/// The PG70 on its serial line.
pub struct Gripper {
    port: TTYPort,
    path: PathBuf,
    cfg: DriverConfig,
    reader: FrameReader,
    /// Messages a blocking request read that were not its answer, not yet taken.
    events: VecDeque<Reply>,
    last_error: u8,
}

impl Gripper {
    /// Opens the line exclusively (raw 9600 8N1, no flow control). `path` may be a symlink (the
    /// simulator's `gripper.sim_pty_link`).
    pub fn open(path: impl AsRef<Path>, cfg: DriverConfig) -> Result<Gripper, GripperError> {
        let path = path.as_ref().to_path_buf();
        let open_err = |source: std::io::Error| GripperError::Open {
            path: path.clone(),
            source,
        };
        let Some(name) = path.to_str() else {
            return Err(open_err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "the path is not UTF-8",
            )));
        };
        let port = serialport::new(name, BAUD)
            .data_bits(DataBits::Eight)
            .parity(Parity::None)
            .stop_bits(StopBits::One)
            .flow_control(FlowControl::None)
            .exclusive(true)
            .timeout(cfg.answer_timeout)
            .open_native()
            .map_err(|e| open_err(e.into()))?;
        let reader = FrameReader::for_host(cfg.module_id);
        Ok(Gripper {
            port,
            path,
            cfg,
            reader,
            events: VecDeque::new(),
            last_error: 0,
        })
    }

    /// The settings.
    pub fn config(&self) -> &DriverConfig {
        &self.cfg
    }

    /// The device path as opened.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn io(&self, what: &'static str, source: std::io::Error) -> GripperError {
        GripperError::Io {
            what,
            path: self.path.clone(),
            source,
        }
    }

    fn set_timeout(&mut self, t: Duration) -> Result<(), GripperError> {
        self.port
            .set_timeout(t)
            .map_err(|e| self.io("set the line timeout", e.into()))
    }

    /// Writes one request (non-blocking layer: its answer arrives through [`poll`](Self::poll)).
    pub fn send(&mut self, c: &Command) -> Result<(), GripperError> {
        let bytes = c.to_frame(self.cfg.module_id).to_bytes();
        self.set_timeout(self.cfg.answer_timeout)?;
        self.port
            .write_all(&bytes)
            .map_err(|e| self.io("write a request", e))
    }

    /// Starts a move to `opening_m` (checked; None = the configured speed/acceleration maxima).
    /// The answer (`MovePosTime` or `Failed`) and the end (`PosReached` / `MoveBlocked`) arrive
    /// through [`poll`](Self::poll).
    pub fn send_move(
        &mut self,
        opening_m: f64,
        speed_mps: Option<f64>,
        accel_mps2: Option<f64>,
    ) -> Result<(), GripperError> {
        let c = self.cfg.move_command(opening_m, speed_mps, accel_mps2)?;
        self.send(&c)
    }

    /// Starts a grip with `force_n` per jaw (checked). The end is usually `MoveBlocked` at the
    /// object's width, `PosReached` near 0 when the jaws closed on nothing.
    pub fn send_grip(&mut self, force_n: f64, speed_mps: Option<f64>) -> Result<(), GripperError> {
        let c = self.cfg.grip_command(force_n, speed_mps)?;
        self.send(&c)
    }

    /// Asks for the state once; the `State` answer arrives through [`poll`](Self::poll) (read it
    /// with [`GripperState::from_reply`]).
    pub fn send_get_state(&mut self) -> Result<(), GripperError> {
        self.send(&STATE_QUERY)
    }

    /// Stops the current motion (the `Ok` answer arrives through [`poll`](Self::poll)).
    pub fn send_stop(&mut self) -> Result<(), GripperError> {
        self.send(&Command::Stop)
    }

    /// Starts the reference run.
    pub fn send_reference(&mut self) -> Result<(), GripperError> {
        self.send(&Command::Reference)
    }

    /// Acknowledges a pending module error ([`last_error`](Self::last_error) clears with the
    /// module's `Ok`).
    pub fn send_ack(&mut self) -> Result<(), GripperError> {
        self.send(&Command::Ack)
    }

    /// Reads for up to `timeout` and returns every message decoded (possibly none); corrupt bytes
    /// are skipped (the reader resynchronises). `Duration::ZERO` only takes what has arrived.
    pub fn poll(&mut self, timeout: Duration) -> Result<Vec<Reply>, GripperError> {
        let mut out = Vec::new();
        self.drain_frames(&mut out);
        if !out.is_empty() {
            return Ok(out);
        }
        let mut buf = [0u8; 512];
        let mut wait = timeout;
        let mut got_any = false;
        loop {
            self.set_timeout(wait)?;
            match self.port.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => {
                    got_any = true;
                    self.reader.push(&buf[..n]);
                    // Then take whatever else is already there, without waiting.
                    wait = Duration::ZERO;
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
                    ) =>
                {
                    break;
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(self.io("read", e)),
            }
        }
        if !got_any && self.reader.pending() > 0 {
            // The line went quiet on a partial frame: resynchronise.
            self.reader.resync();
        }
        self.drain_frames(&mut out);
        Ok(out)
    }

    fn drain_frames(&mut self, out: &mut Vec<Reply>) {
        while let Some(x) = self.reader.next_frame() {
            if let Ok(f) = x
                && let Ok(r) = Reply::from_frame(&f)
            {
                match r {
                    Reply::Error { code } => self.last_error = code,
                    Reply::Ok {
                        command: cmd::CMD_ACK,
                    } => self.last_error = 0,
                    _ => {}
                }
                out.push(r);
            }
        }
    }

    /// Messages blocking requests read that were not their answer (motion ends, periodic
    /// states, errors, infos), oldest first.
    pub fn take_events(&mut self) -> Vec<Reply> {
        self.events.drain(..).collect()
    }

    /// Sends `c` and waits (wall clock, `answer_timeout`) for its immediate answer; other messages
    /// are kept for [`take_events`](Self::take_events).
    pub fn request(&mut self, c: &Command, what: &str) -> Result<Reply, GripperError> {
        self.send(c)?;
        let code = c.code();
        let deadline = Instant::now() + self.cfg.answer_timeout;
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Err(GripperError::Timeout {
                    what: what.to_string(),
                    module_id: self.cfg.module_id,
                    timeout_s: self.cfg.answer_timeout.as_secs_f64(),
                });
            }
            for r in self.poll(deadline - now)? {
                let answers = match r {
                    Reply::Ok { command } | Reply::Failed { command, .. } => command == code,
                    Reply::MovePosTime { .. } => code == cmd::MOVE_POS,
                    // A periodic state could be mistaken for the answer; both carry the state.
                    Reply::State { .. } => code == cmd::GET_STATE,
                    _ => false,
                };
                if answers {
                    if let Reply::Failed { code, .. } = r {
                        return Err(GripperError::Refused {
                            what: what.to_string(),
                            code,
                        });
                    }
                    return Ok(r);
                }
                self.events.push_back(r);
            }
        }
    }

    /// Acknowledges a pending error.
    pub fn acknowledge(&mut self) -> Result<(), GripperError> {
        self.request(&Command::Ack, "acknowledge the PG70 error")?;
        self.last_error = 0;
        Ok(())
    }

    /// Starts the reference run (required after power-on).
    pub fn reference(&mut self) -> Result<(), GripperError> {
        self.request(&Command::Reference, "reference the PG70")
            .map(|_| ())
    }

    /// Starts a move to `opening_m` with speed/acceleration limits (None = the configured
    /// maxima). Returns the module's estimate of the motion time (s) when it gives one.
    pub fn move_to(
        &mut self,
        opening_m: f64,
        speed_mps: Option<f64>,
        accel_mps2: Option<f64>,
    ) -> Result<Option<f64>, GripperError> {
        let c = self.cfg.move_command(opening_m, speed_mps, accel_mps2)?;
        match self.request(&c, &format!("move the PG70 to {opening_m:.4} m"))? {
            Reply::MovePosTime { time_s } => Ok(Some(f64::from(time_s))),
            _ => Ok(None),
        }
    }

    /// Starts closing with a grip force per jaw of `force_n` (converted to the MOVE_GRIP current).
    pub fn grip(&mut self, force_n: f64, speed_mps: Option<f64>) -> Result<(), GripperError> {
        let c = self.cfg.grip_command(force_n, speed_mps)?;
        self.request(&c, &format!("grip with {force_n} N"))
            .map(|_| ())
    }

    /// Stops the current motion.
    pub fn stop(&mut self) -> Result<(), GripperError> {
        self.request(&Command::Stop, "stop the PG70").map(|_| ())
    }

    /// Reads the state once (position, velocity, current).
    pub fn state(&mut self) -> Result<GripperState, GripperError> {
        let r = self.request(&STATE_QUERY, "read the PG70 state")?;
        Ok(GripperState::from_reply(&r).expect("request() only returns the GET_STATE answer"))
    }

    /// Asks for a state report every `period_s` (0 stops it); reports arrive as events.
    pub fn periodic_state(&mut self, period_s: f64) -> Result<(), GripperError> {
        let c = Command::GetState {
            period_s: period_s as f32,
            mode: state_mode::POSITION,
        };
        self.request(&c, "start periodic PG70 state reports")
            .map(|_| ())
    }

    /// Waits (wall clock) for the end of the current motion.
    pub fn wait_motion_end(&mut self, timeout: Duration) -> Result<MotionEnd, GripperError> {
        let deadline = Instant::now() + timeout;
        loop {
            while let Some(r) = self.events.pop_front() {
                if let Some(end) = MotionEnd::from_reply(&r) {
                    return Ok(end);
                }
                if let Reply::Error { code } = r {
                    return Err(GripperError::ModuleError {
                        what: "finish the PG70 motion".into(),
                        code,
                    });
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(GripperError::Timeout {
                    what: "finish the PG70 motion".into(),
                    module_id: self.cfg.module_id,
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            let got = self.poll((deadline - now).min(Duration::from_millis(50)))?;
            self.events.extend(got);
        }
    }

    /// The last error code the module reported spontaneously (0 = none since the last ack).
    pub fn last_error(&self) -> u8 {
        self.last_error
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs::File;

    /// A fake module on a PTY pair: a thread that answers a fixed script, so the client is
    /// checked against raw protocol bytes (the simulator's device is checked in
    /// `tests/tests/cell_grasp.rs`).
    fn pty_pair() -> (std::os::fd::OwnedFd, PathBuf) {
        use std::os::fd::FromRawFd;
        let mut m = -1;
        let mut s = -1;
        // SAFETY: openpty with null optional arguments.
        unsafe {
            assert_eq!(
                libc::openpty(
                    &mut m,
                    &mut s,
                    std::ptr::null_mut(),
                    std::ptr::null(),
                    std::ptr::null()
                ),
                0
            );
        }
        let mut buf = [0 as libc::c_char; 128];
        // SAFETY: ptsname_r into a local buffer.
        let name = unsafe {
            libc::ptsname_r(m, buf.as_mut_ptr(), buf.len());
            std::ffi::CStr::from_ptr(buf.as_ptr())
                .to_string_lossy()
                .into_owned()
        };
        // SAFETY: the slave fd is ours; keep it open by leaking it into the test's lifetime.
        let _slave = unsafe { std::os::fd::OwnedFd::from_raw_fd(s) };
        std::mem::forget(_slave);
        // SAFETY: the master fd is ours.
        (
            unsafe { std::os::fd::OwnedFd::from_raw_fd(m) },
            PathBuf::from(name),
        )
    }

    #[test]
    fn requests_are_golden_bytes_and_answers_are_matched() {
        let (master, path) = pty_pair();
        let mut cfg = DriverConfig::from_config(&rt_config::Config::default());
        cfg.module_id = 1;
        let mut drv = Gripper::open(&path, cfg).unwrap();
        let mut mfile = File::from(master);
        let module = std::thread::spawn(move || {
            let mut r = FrameReader::for_device(1);
            let mut buf = [0u8; 256];
            let mut got = Vec::new();
            while got.len() < 2 {
                let n = mfile.read(&mut buf).unwrap();
                r.push(&buf[..n]);
                while let Some(Ok(f)) = r.next_frame() {
                    got.push(f.to_bytes());
                    match f.command() {
                        cmd::CMD_REFERENCE => {
                            // OK, then an unrelated impulse before the next answer.
                            mfile
                                .write_all(
                                    &Reply::Ok {
                                        command: cmd::CMD_REFERENCE,
                                    }
                                    .to_frame(1)
                                    .to_bytes(),
                                )
                                .unwrap();
                        }
                        _ => {
                            mfile
                                .write_all(
                                    &Reply::PosReached { position_mm: 69.0 }
                                        .to_frame(1)
                                        .to_bytes(),
                                )
                                .unwrap();
                            mfile.write_all(&[0xAA, 0x55]).unwrap();
                            mfile
                                .write_all(
                                    &Reply::Failed {
                                        command: cmd::MOVE_GRIP,
                                        code: 0x06,
                                    }
                                    .to_frame(1)
                                    .to_bytes(),
                                )
                                .unwrap();
                        }
                    }
                }
            }
            // Keep the master open until joined: closing it hangs the line up and drops bytes.
            (got, mfile)
        });
        drv.reference().unwrap();
        let e = drv.grip(14.0, None).unwrap_err();
        assert!(matches!(e, GripperError::Refused { code: 0x06, .. }), "{e}");
        let (got, _master) = module.join().unwrap();
        // SMP v1.41 golden reference request for module 1.
        assert_eq!(got[0], vec![0x05, 0x01, 0x01, 0x92, 0xD1, 0x31]);
        // MOVE_GRIP with 14 N / 66.67 N/A.
        assert_eq!(got[1][3], cmd::MOVE_GRIP);
        let amps = f32::from_le_bytes([got[1][4], got[1][5], got[1][6], got[1][7]]);
        assert!((f64::from(amps) - 14.0 / 66.67).abs() < 1e-6);
        // The impulse that arrived in between is kept as an event.
        assert_eq!(
            drv.wait_motion_end(Duration::from_millis(100)).unwrap(),
            MotionEnd::Reached { opening_m: 0.069 }
        );
    }

    #[test]
    fn out_of_range_requests_are_refused_locally_and_silence_times_out() {
        let (_master, path) = pty_pair();
        let mut cfg = DriverConfig::from_config(&rt_config::Config::default());
        cfg.answer_timeout = Duration::from_millis(50);
        let mut drv = Gripper::open(&path, cfg).unwrap();
        assert!(matches!(
            drv.move_to(0.08, None, None),
            Err(GripperError::Range { .. })
        ));
        assert!(matches!(
            drv.grip(500.0, None),
            Err(GripperError::Range { .. })
        ));
        let e = drv.stop().unwrap_err();
        assert!(matches!(e, GripperError::Timeout { .. }), "{e}");
        assert!(e.to_string().contains("did not answer"));
        let e = Gripper::open(
            "/nonexistent/tty",
            DriverConfig::from_config(&rt_config::Config::default()),
        );
        assert!(matches!(e, Err(GripperError::Open { .. })));
    }

    #[test]
    fn the_non_blocking_layer_sends_checked_requests_and_polls_answers_and_ends() {
        let (master, path) = pty_pair();
        let mut cfg = DriverConfig::from_config(&rt_config::Config::default());
        cfg.module_id = 1;
        let mut g = Gripper::open(&path, cfg).unwrap();
        let mut mfile = File::from(master);
        let module = std::thread::spawn(move || {
            let mut r = FrameReader::for_device(1);
            let mut buf = [0u8; 256];
            let mut codes = Vec::new();
            while codes.len() < 3 {
                let n = mfile.read(&mut buf).unwrap();
                r.push(&buf[..n]);
                while let Some(Ok(f)) = r.next_frame() {
                    codes.push(f.command());
                    let answer: Vec<Reply> = match f.command() {
                        cmd::GET_STATE => vec![Reply::State {
                            position_mm: Some(42.5),
                            velocity_mm_s: Some(0.0),
                            current_a: Some(0.25),
                            status: status::REFERENCED,
                            error: 0,
                        }],
                        cmd::MOVE_GRIP => vec![
                            Reply::Ok {
                                command: cmd::MOVE_GRIP,
                            },
                            Reply::MoveBlocked { position_mm: 20.0 },
                        ],
                        _ => vec![Reply::Error { code: 0xD9 }],
                    };
                    for a in answer {
                        mfile.write_all(&a.to_frame(1).to_bytes()).unwrap();
                    }
                }
            }
            (codes, mfile)
        });
        // Out of range: refused before anything is written.
        assert!(matches!(
            g.send_move(0.5, None, None),
            Err(GripperError::Range {
                key: "opening_m",
                ..
            })
        ));
        assert!(matches!(
            g.send_grip(-1.0, None),
            Err(GripperError::Range { key: "force_n", .. })
        ));
        g.send_get_state().unwrap();
        g.send_grip(14.0, None).unwrap();
        g.send_stop().unwrap();
        let mut got = Vec::new();
        let end = Instant::now() + Duration::from_secs(10);
        while got.len() < 4 && Instant::now() < end {
            got.extend(g.poll(Duration::from_millis(20)).unwrap());
        }
        let (codes, _master) = module.join().unwrap();
        assert_eq!(codes, vec![cmd::GET_STATE, cmd::MOVE_GRIP, cmd::CMD_STOP]);
        let st = got
            .iter()
            .find_map(GripperState::from_reply)
            .expect("state");
        assert!((st.opening_m - 0.0425).abs() < 1e-9);
        assert_eq!(st.current_a, Some(0.25));
        assert!(st.referenced() && !st.moving());
        assert_eq!(
            got.iter().find_map(MotionEnd::from_reply),
            Some(MotionEnd::Blocked { opening_m: 0.020 })
        );
        assert_eq!(g.last_error(), 0xD9);
        // Nothing more on the line: an empty poll, at once with a zero timeout.
        assert!(g.poll(Duration::ZERO).unwrap().is_empty());
    }

    #[test]
    fn the_line_opens_through_a_symlink_and_only_once() {
        let (_master, path) = pty_pair();
        let dir = std::env::temp_dir().join(format!("tidyarm-gripper-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("pg70");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&path, &link).unwrap();
        let cfg = DriverConfig::from_config(&rt_config::Config::default());
        let g = Gripper::open(&link, cfg.clone()).unwrap();
        assert_eq!(g.path(), link.as_path());
        // Exclusive: a second opener (another supervisor) is refused, by path or by link.
        for p in [&path, &link] {
            let e = Gripper::open(p, cfg.clone()).err().expect("refused");
            assert!(matches!(e, GripperError::Open { .. }), "{e}");
            assert!(
                e.to_string().starts_with("unable to open the PG70 line"),
                "{e}"
            );
        }
        drop(g);
        Gripper::open(&link, cfg).expect("free again once closed");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
