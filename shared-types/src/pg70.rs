//! Schunk PG70 gripper: the subset of the SCHUNK Motion Protocol (SMP) over RS232 that a PG70
//! driver needs. The simulator (`robot-sim`, device side, on a pseudo-terminal) and the
//! supervisor's driver (host side) share this codec.
//!
//! Sources (read, not copied):
//! - SCHUNK Motion Protocol v1.41 documentation, public copy at
//!   <https://www.cs.unc.edu/Research/stc/FAQs/Schunk/SMP_v_1_41/Doc/HTML_Eng/docu304.htm>
//!   (command codes, complete RS232 example telegrams with CRC; the golden frames of the tests
//!   below are taken from its example tables) and `docu47.htm` (MOVE GRIP);
//! - the SMP chapter of the Schunk STM-48V / PW V6 manuals (D-Len semantics: a failed request is
//!   answered with D-Len = 0x02; MOVE CUR example);
//! - `SmartRoboticSystems/schunk_grippers`, `schunk_pg70/src/pg70_rs232_control_lib.cpp` and
//!   `include/pg70_rs232_control.h` (a public PG70 RS232 driver: which commands a PG70 driver uses,
//!   MOVE_POS with position/velocity/acceleration floats, GET_STATE with period and mode, the
//!   0–69 mm / 0–83 mm/s / 0–320 mm/s² limits, CRC16 low byte first).
//!
//! # Wire format
//! ```text
//! [group] [module id] [D-Len] [command] [parameters ...] [CRC16 lo] [CRC16 hi]
//! ```
//! - `group`: 0x05 master → module, 0x07 module → master, 0x03 module → master error/warning
//!   (the two bytes `group, id` are the RS232 form of the CAN identifier 0x500/0x700/0x300 + id);
//! - `D-Len`: number of bytes from the command byte to the end of the parameters (1..=255);
//! - parameters: IEEE-754 `f32` little endian (mm, mm/s, mm/s², A, s), bytes, `u16` little endian;
//! - CRC16: CRC-16/ARC (reflected polynomial 0xA001, initial value 0) over every byte from the
//!   group byte to the last parameter, sent low byte first.
//!
//! A request that fails is answered with D-Len = 2: `[command, error code]`. A successful command
//! is answered with `[command, 'O', 'K']` (D-Len 3) or with data (MOVE POS: the time to reach the
//! target; GET STATE: the state). Motion ends with a spontaneous ("impulse") message:
//! `CMD_POS_REACHED` or `CMD_MOVE_BLOCKED` with the actual position.
//!
//! The PG70 position is the total opening between the jaws in mm (0 = closed, 69 = fully open).

use thiserror::Error;

/// Group byte of a message from the master (host) to the module.
pub const GROUP_MASTER: u8 = 0x05;
/// Group byte of a message from the module to the master.
pub const GROUP_MODULE: u8 = 0x07;
/// Group byte of an error/warning message from the module.
pub const GROUP_ERROR: u8 = 0x03;

/// Smallest frame: group, id, D-Len, command, CRC (2).
pub const MIN_FRAME_LEN: usize = 6;
/// Largest frame: 3 header bytes + 255 data bytes + CRC.
pub const MAX_FRAME_LEN: usize = 3 + 255 + 2;

/// Command codes (SMP v1.41).
pub mod cmd {
    /// Spontaneous error message (group 0x03), parameter: error code.
    pub const CMD_ERROR: u8 = 0x88;
    /// Spontaneous warning message (group 0x03), parameter: error code.
    pub const CMD_WARNING: u8 = 0x89;
    /// Spontaneous info message, parameter: u16 info code.
    pub const CMD_INFO: u8 = 0x8A;
    /// Acknowledge (clear) a pending error.
    pub const CMD_ACK: u8 = 0x8B;
    /// Emergency stop.
    pub const CMD_FAST_STOP: u8 = 0x90;
    /// Stop the current motion.
    pub const CMD_STOP: u8 = 0x91;
    /// Reference (homing) motion.
    pub const CMD_REFERENCE: u8 = 0x92;
    /// Impulse: the motion was blocked (e.g. the jaws met an object), parameter: position.
    pub const CMD_MOVE_BLOCKED: u8 = 0x93;
    /// Impulse: target position reached, parameter: position.
    pub const CMD_POS_REACHED: u8 = 0x94;
    /// Get state once (period 0) or periodically, parameters: period (s), mode flags.
    pub const GET_STATE: u8 = 0x95;
    /// Move to a position, parameters: position, optional velocity, acceleration, current.
    pub const MOVE_POS: u8 = 0xB0;
    /// Current (force) controlled move, parameter: current (A).
    pub const MOVE_CUR: u8 = 0xB3;
    /// Gripping move with a current limit, parameters: current (A), optional velocity.
    pub const MOVE_GRIP: u8 = 0xB7;
}

/// Bits of the status byte of a GET_STATE answer (SMP v1.41).
pub mod status {
    /// The module is referenced.
    pub const REFERENCED: u8 = 0x01;
    /// The module is moving.
    pub const MOVING: u8 = 0x02;
    /// Program mode.
    pub const PROG_MODE: u8 = 0x04;
    /// A warning is pending.
    pub const WARNING: u8 = 0x08;
    /// An error is pending (must be acknowledged).
    pub const ERROR: u8 = 0x10;
    /// The brake is engaged.
    pub const BRAKE: u8 = 0x20;
    /// The motion was interrupted (blocked).
    pub const MOVE_BLOCKED: u8 = 0x40;
    /// The target position was reached.
    pub const POS_REACHED: u8 = 0x80;
}

/// Mode flags of GET_STATE: which values the answer carries (position, velocity, current).
pub mod state_mode {
    /// Status and error byte only.
    pub const ONLY_STATE: u8 = 0x00;
    /// Position.
    pub const POSITION: u8 = 0x01;
    /// Position and velocity.
    pub const POSITION_VELOCITY: u8 = 0x03;
    /// Position, velocity and current.
    pub const POSITION_VELOCITY_CURRENT: u8 = 0x07;
}

/// Error codes (SMP v1.41) used by the simulator.
pub mod error_code {
    /// No error.
    pub const NONE: u8 = 0x00;
    /// Motor voltage low.
    pub const MOTOR_VOLTAGE_LOW: u8 = 0x74;
    /// Software limit low (target below the minimum position).
    pub const SOFT_LOW: u8 = 0xD5;
    /// Software limit high (target above the maximum position).
    pub const SOFT_HIGH: u8 = 0xD6;
    /// Emergency stop (fast stop).
    pub const FAST_STOP: u8 = 0xD9;
    /// Too fast.
    pub const TOO_FAST: u8 = 0xE4;
}

/// Info codes carried by `CMD_INFO` / failure answers.
pub mod info_code {
    /// The module was just booted.
    pub const BOOT: u16 = 0x0001;
    /// Unknown command.
    pub const UNKNOWN_COMMAND: u16 = 0x0004;
    /// The command failed.
    pub const FAILED: u16 = 0x0005;
    /// The module is not referenced.
    pub const NOT_REFERENCED: u16 = 0x0006;
    /// No error (e.g. after CMD_ACK).
    pub const NO_ERROR: u16 = 0x0008;
    /// Checksum error.
    pub const CHECKSUM: u16 = 0x0019;
    /// Wrong message length.
    pub const MESSAGE_LENGTH: u16 = 0x001D;
    /// Wrong parameter.
    pub const WRONG_PARAMETER: u16 = 0x001E;
}

/// Codec errors. Offsets are byte offsets in the stream fed to a [`FrameReader`] (or in the slice
/// given to [`Frame::decode`]).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Pg70Error {
    /// A frame's checksum does not match.
    #[error(
        "unable to accept the PG70 frame at byte {offset} since its CRC16 is {got:#06x} but the bytes give {expected:#06x}"
    )]
    Crc {
        /// Stream offset of the frame's first byte.
        offset: u64,
        /// CRC carried by the frame.
        got: u16,
        /// CRC computed over the frame.
        expected: u16,
    },
    /// Bytes that cannot start a frame were skipped.
    #[error(
        "unable to parse {count} byte(s) at byte {offset} since they do not start a PG70 frame (group byte must be 0x03, 0x05 or 0x07)"
    )]
    Garbage {
        /// Stream offset of the first skipped byte.
        offset: u64,
        /// Number of bytes skipped.
        count: usize,
    },
    /// A slice is too short / has the wrong length for the frame it holds.
    #[error("unable to decode a PG70 frame since it needs {needed} bytes but {got} were given")]
    Length {
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        got: usize,
    },
    /// A frame's D-Len is zero or its payload too long.
    #[error("unable to build a PG70 frame since its D-Len would be {0} (allowed 1..=255)")]
    DLen(usize),
    /// The group byte is not one of 0x03/0x05/0x07.
    #[error(
        "unable to decode a PG70 frame since its group byte is {0:#04x} (allowed 0x03, 0x05, 0x07)"
    )]
    Group(u8),
    /// The command code is not part of the supported subset.
    #[error(
        "unable to decode PG70 command {0:#04x} since it is not in the supported subset (0x8B, 0x90, 0x91, 0x92, 0x95, 0xB0, 0xB3, 0xB7)"
    )]
    UnknownCommand(u8),
    /// The parameters of a known command have the wrong length.
    #[error(
        "unable to decode PG70 command {command:#04x} since its D-Len is {dlen} (allowed {allowed})"
    )]
    Params {
        /// Command code.
        command: u8,
        /// D-Len found.
        dlen: usize,
        /// Allowed D-Len values, human readable.
        allowed: &'static str,
    },
}

/// CRC-16/ARC (reflected polynomial 0xA001, init 0, no final xor) as used by SMP over RS232.
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    for &b in bytes {
        crc ^= u16::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xA001
            } else {
                crc >> 1
            };
        }
    }
    crc
}

/// One SMP frame: group, module id and data (command byte + parameters). No allocation.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    /// Group byte (0x05 master → module, 0x07 module → master, 0x03 error).
    pub group: u8,
    /// Module id (the PG70's bus address, 1..=255; 12 is a common default).
    pub module_id: u8,
    len: u8,
    data: [u8; 255],
}

impl std::fmt::Debug for Frame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Frame({:#04x} id {} [", self.group, self.module_id)?;
        for (i, b) in self.data().iter().enumerate() {
            if i > 0 {
                write!(f, " ")?;
            }
            write!(f, "{b:02X}")?;
        }
        write!(f, "])")
    }
}

impl Frame {
    /// A frame with the given data (`data[0]` is the command byte). D-Len = `data.len()`.
    pub fn new(group: u8, module_id: u8, data: &[u8]) -> Result<Frame, Pg70Error> {
        if data.is_empty() || data.len() > 255 {
            return Err(Pg70Error::DLen(data.len()));
        }
        if !is_group(group) {
            return Err(Pg70Error::Group(group));
        }
        let mut d = [0u8; 255];
        d[..data.len()].copy_from_slice(data);
        Ok(Frame {
            group,
            module_id,
            len: data.len() as u8,
            data: d,
        })
    }

    /// Command byte plus parameters (D-Len bytes).
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// The command byte.
    pub fn command(&self) -> u8 {
        self.data[0]
    }

    /// Parameters after the command byte.
    pub fn params(&self) -> &[u8] {
        &self.data()[1..]
    }

    /// Encoded length in bytes.
    pub fn wire_len(&self) -> usize {
        usize::from(self.len) + 5
    }

    /// Writes the frame into `out` (at least [`Frame::wire_len`] bytes); returns the length.
    pub fn encode_into(&self, out: &mut [u8]) -> Result<usize, Pg70Error> {
        let n = self.wire_len();
        if out.len() < n {
            return Err(Pg70Error::Length {
                needed: n,
                got: out.len(),
            });
        }
        out[0] = self.group;
        out[1] = self.module_id;
        out[2] = self.len;
        out[3..3 + usize::from(self.len)].copy_from_slice(self.data());
        let crc = crc16(&out[..n - 2]);
        out[n - 2] = (crc & 0xFF) as u8;
        out[n - 1] = (crc >> 8) as u8;
        Ok(n)
    }

    /// The encoded bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = vec![0u8; self.wire_len()];
        // Cannot fail: the buffer has exactly the needed length.
        let _ = self.encode_into(&mut v);
        v
    }

    /// Decodes exactly one frame from `bytes` (which must hold exactly one frame).
    pub fn decode(bytes: &[u8]) -> Result<Frame, Pg70Error> {
        if bytes.len() < MIN_FRAME_LEN {
            return Err(Pg70Error::Length {
                needed: MIN_FRAME_LEN,
                got: bytes.len(),
            });
        }
        if !is_group(bytes[0]) {
            return Err(Pg70Error::Group(bytes[0]));
        }
        let dlen = usize::from(bytes[2]);
        if dlen == 0 {
            return Err(Pg70Error::DLen(0));
        }
        let n = dlen + 5;
        if bytes.len() != n {
            return Err(Pg70Error::Length {
                needed: n,
                got: bytes.len(),
            });
        }
        let got = u16::from(bytes[n - 2]) | (u16::from(bytes[n - 1]) << 8);
        let expected = crc16(&bytes[..n - 2]);
        if got != expected {
            return Err(Pg70Error::Crc {
                offset: 0,
                got,
                expected,
            });
        }
        Frame::new(bytes[0], bytes[1], &bytes[3..3 + dlen])
    }
}

fn is_group(b: u8) -> bool {
    matches!(b, GROUP_MASTER | GROUP_MODULE | GROUP_ERROR)
}

/// Incremental frame parser for a byte stream (serial port / PTY). Feed bytes with
/// [`FrameReader::push`], take frames with [`FrameReader::next_frame`]. On a CRC error or bytes
/// that cannot start a frame it reports the error and resynchronises one byte later.
#[derive(Debug, Default)]
pub struct FrameReader {
    buf: Vec<u8>,
    /// Stream offset of `buf[0]`.
    offset: u64,
    /// Only accept frames of these group bytes (empty = every group).
    groups: Vec<u8>,
    /// Only accept frames for/from this module id.
    module_id: Option<u8>,
}

impl FrameReader {
    /// A reader accepting every group and module id.
    pub fn new() -> FrameReader {
        FrameReader::default()
    }

    /// Host side: accepts module → host frames (groups 0x07 and 0x03) of module `module_id`; its
    /// own requests (an echo) and other modules' frames are skipped as garbage.
    pub fn for_host(module_id: u8) -> FrameReader {
        FrameReader {
            groups: vec![GROUP_MODULE, GROUP_ERROR],
            module_id: Some(module_id),
            ..FrameReader::default()
        }
    }

    /// Device side: accepts host → module frames (group 0x05) addressed to `module_id`.
    pub fn for_device(module_id: u8) -> FrameReader {
        FrameReader {
            groups: vec![GROUP_MASTER],
            module_id: Some(module_id),
            ..FrameReader::default()
        }
    }

    /// Drops the first buffered byte. Call it when a partial frame has waited longer than a
    /// message gap (the line went quiet): a corrupted D-Len otherwise waits for bytes that never
    /// come. Returns whether a byte was dropped.
    pub fn resync(&mut self) -> bool {
        if self.buf.is_empty() {
            return false;
        }
        self.drop_front(1);
        true
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes buffered but not yet parsed.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    fn accepts(&self, b: u8) -> bool {
        if self.groups.is_empty() {
            is_group(b)
        } else {
            self.groups.contains(&b)
        }
    }

    fn drop_front(&mut self, n: usize) {
        self.buf.drain(..n);
        self.offset += n as u64;
    }

    /// The next complete frame, an error for skipped bytes, or `None` if more bytes are needed.
    pub fn next_frame(&mut self) -> Option<Result<Frame, Pg70Error>> {
        // Skip bytes that cannot start a frame.
        let skip = self.buf.iter().take_while(|&&b| !self.accepts(b)).count();
        if skip > 0 {
            let offset = self.offset;
            self.drop_front(skip);
            return Some(Err(Pg70Error::Garbage {
                offset,
                count: skip,
            }));
        }
        if self.buf.len() < 3 {
            return None;
        }
        let dlen = usize::from(self.buf[2]);
        if dlen == 0 || self.module_id.is_some_and(|id| id != self.buf[1]) {
            let offset = self.offset;
            self.drop_front(1);
            return Some(Err(Pg70Error::Garbage { offset, count: 1 }));
        }
        let n = dlen + 5;
        if self.buf.len() < n {
            return None;
        }
        let got = u16::from(self.buf[n - 2]) | (u16::from(self.buf[n - 1]) << 8);
        let expected = crc16(&self.buf[..n - 2]);
        if got != expected {
            let offset = self.offset;
            self.drop_front(1);
            return Some(Err(Pg70Error::Crc {
                offset,
                got,
                expected,
            }));
        }
        let frame = Frame::new(self.buf[0], self.buf[1], &self.buf[3..3 + dlen]);
        self.drop_front(n);
        Some(frame)
    }
}

fn f32_at(p: &[u8], i: usize) -> f32 {
    f32::from_le_bytes([p[i], p[i + 1], p[i + 2], p[i + 3]])
}

/// A request from the host (master) to the PG70 (the supported subset).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// `CMD_REFERENCE` (0x92): reference (homing) motion.
    Reference,
    /// `MOVE_POS` (0xB0): move to an opening; optional velocity, acceleration and current limit
    /// (each requires the previous one, as on the wire).
    MovePos {
        /// Target opening (mm).
        position_mm: f32,
        /// Velocity limit (mm/s).
        velocity_mm_s: Option<f32>,
        /// Acceleration limit (mm/s²).
        acceleration_mm_s2: Option<f32>,
        /// Current limit (A).
        current_a: Option<f32>,
    },
    /// `MOVE_GRIP` (0xB7): close with the given current (grip force ∝ current), optional
    /// velocity; ends with `CMD_MOVE_BLOCKED` when the jaws meet an object.
    MoveGrip {
        /// Gripping current (A).
        current_a: f32,
        /// Closing velocity (mm/s).
        velocity_mm_s: Option<f32>,
    },
    /// `MOVE_CUR` (0xB3): current controlled move; positive current closes.
    MoveCur {
        /// Current (A).
        current_a: f32,
    },
    /// `CMD_STOP` (0x91).
    Stop,
    /// `CMD_FAST_STOP` (0x90).
    FastStop,
    /// `CMD_ACK` (0x8B): acknowledge an error.
    Ack,
    /// `GET_STATE` (0x95): `period_s` 0 = once, otherwise periodic; `mode` = [`state_mode`] flags.
    GetState {
        /// Reporting period (s); 0 = answer once.
        period_s: f32,
        /// Which values to report ([`state_mode`]).
        mode: u8,
    },
}

impl Command {
    /// The command code.
    pub fn code(&self) -> u8 {
        match self {
            Command::Reference => cmd::CMD_REFERENCE,
            Command::MovePos { .. } => cmd::MOVE_POS,
            Command::MoveGrip { .. } => cmd::MOVE_GRIP,
            Command::MoveCur { .. } => cmd::MOVE_CUR,
            Command::Stop => cmd::CMD_STOP,
            Command::FastStop => cmd::CMD_FAST_STOP,
            Command::Ack => cmd::CMD_ACK,
            Command::GetState { .. } => cmd::GET_STATE,
        }
    }

    /// The frame for module `module_id`.
    pub fn to_frame(&self, module_id: u8) -> Frame {
        let mut d = [0u8; 17];
        d[0] = self.code();
        let mut n = 1;
        let mut put = |v: f32, n: &mut usize| {
            d[*n..*n + 4].copy_from_slice(&v.to_le_bytes());
            *n += 4;
        };
        match *self {
            Command::MovePos {
                position_mm,
                velocity_mm_s,
                acceleration_mm_s2,
                current_a,
            } => {
                put(position_mm, &mut n);
                if let Some(v) = velocity_mm_s {
                    put(v, &mut n);
                    if let Some(a) = acceleration_mm_s2 {
                        put(a, &mut n);
                        if let Some(c) = current_a {
                            put(c, &mut n);
                        }
                    }
                }
            }
            Command::MoveGrip {
                current_a,
                velocity_mm_s,
            } => {
                put(current_a, &mut n);
                if let Some(v) = velocity_mm_s {
                    put(v, &mut n);
                }
            }
            Command::MoveCur { current_a } => put(current_a, &mut n),
            Command::GetState { period_s, mode } => {
                put(period_s, &mut n);
                d[n] = mode;
                n += 1;
            }
            Command::Reference | Command::Stop | Command::FastStop | Command::Ack => {}
        }
        // Cannot fail: 1 <= n <= 17 and the group is valid.
        Frame::new(GROUP_MASTER, module_id, &d[..n]).unwrap_or_else(|_| unreachable!())
    }

    /// Decodes a master → module frame's data.
    pub fn from_frame(frame: &Frame) -> Result<Command, Pg70Error> {
        let d = frame.data();
        let code = d[0];
        let dlen = d.len();
        let bad = |allowed: &'static str| Pg70Error::Params {
            command: code,
            dlen,
            allowed,
        };
        Ok(match code {
            cmd::CMD_REFERENCE | cmd::CMD_STOP | cmd::CMD_FAST_STOP | cmd::CMD_ACK => {
                if dlen != 1 {
                    return Err(bad("1"));
                }
                match code {
                    cmd::CMD_REFERENCE => Command::Reference,
                    cmd::CMD_STOP => Command::Stop,
                    cmd::CMD_FAST_STOP => Command::FastStop,
                    _ => Command::Ack,
                }
            }
            cmd::MOVE_POS => {
                if !matches!(dlen, 5 | 9 | 13 | 17) {
                    return Err(bad("5, 9, 13 or 17"));
                }
                let opt = |i: usize| (dlen > i).then(|| f32_at(d, i));
                Command::MovePos {
                    position_mm: f32_at(d, 1),
                    velocity_mm_s: opt(5),
                    acceleration_mm_s2: opt(9),
                    current_a: opt(13),
                }
            }
            cmd::MOVE_GRIP => {
                if !matches!(dlen, 5 | 9) {
                    return Err(bad("5 or 9"));
                }
                Command::MoveGrip {
                    current_a: f32_at(d, 1),
                    velocity_mm_s: (dlen == 9).then(|| f32_at(d, 5)),
                }
            }
            cmd::MOVE_CUR => {
                if dlen != 5 {
                    return Err(bad("5"));
                }
                Command::MoveCur {
                    current_a: f32_at(d, 1),
                }
            }
            cmd::GET_STATE => match dlen {
                // A bare GET_STATE (some drivers) means "once, position".
                1 => Command::GetState {
                    period_s: 0.0,
                    mode: state_mode::POSITION,
                },
                6 => Command::GetState {
                    period_s: f32_at(d, 1),
                    mode: d[5],
                },
                _ => return Err(bad("1 or 6")),
            },
            other => return Err(Pg70Error::UnknownCommand(other)),
        })
    }
}

/// A message from the PG70 (module) to the host.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reply {
    /// `[command, 'O', 'K']`: the command was accepted.
    Ok {
        /// The command answered.
        command: u8,
    },
    /// D-Len 2 `[command, code]`: the command failed.
    Failed {
        /// The command answered.
        command: u8,
        /// Error/info code (low byte).
        code: u8,
    },
    /// Answer to MOVE_POS: the expected time to reach the target (s).
    MovePosTime {
        /// Time to reach the target (s).
        time_s: f32,
    },
    /// Answer to GET_STATE. The floats present follow the request's mode in the order position,
    /// velocity, current (the decoder assigns them in that order).
    State {
        /// Opening (mm).
        position_mm: Option<f32>,
        /// Velocity (mm/s), positive = opening.
        velocity_mm_s: Option<f32>,
        /// Motor current (A).
        current_a: Option<f32>,
        /// [`status`] bits.
        status: u8,
        /// [`error_code`].
        error: u8,
    },
    /// Impulse `CMD_POS_REACHED` with the position (mm).
    PosReached {
        /// Opening (mm).
        position_mm: f32,
    },
    /// Impulse `CMD_MOVE_BLOCKED` with the position (mm).
    MoveBlocked {
        /// Opening (mm).
        position_mm: f32,
    },
    /// Spontaneous error (group 0x03, `CMD_ERROR`).
    Error {
        /// [`error_code`].
        code: u8,
    },
    /// Spontaneous warning (group 0x03, `CMD_WARNING`).
    Warning {
        /// [`error_code`].
        code: u8,
    },
    /// Spontaneous info (`CMD_INFO`) with a u16 code.
    Info {
        /// [`info_code`].
        code: u16,
    },
}

impl Reply {
    /// The frame for module `module_id`.
    pub fn to_frame(&self, module_id: u8) -> Frame {
        let mut d = [0u8; 15];
        let mut n = 0;
        let mut push = |bytes: &[u8], n: &mut usize| {
            d[*n..*n + bytes.len()].copy_from_slice(bytes);
            *n += bytes.len();
        };
        let mut group = GROUP_MODULE;
        match *self {
            Reply::Ok { command } => push(&[command, b'O', b'K'], &mut n),
            Reply::Failed { command, code } => push(&[command, code], &mut n),
            Reply::MovePosTime { time_s } => {
                push(&[cmd::MOVE_POS], &mut n);
                push(&time_s.to_le_bytes(), &mut n);
            }
            Reply::State {
                position_mm,
                velocity_mm_s,
                current_a,
                status,
                error,
            } => {
                push(&[cmd::GET_STATE], &mut n);
                for v in [position_mm, velocity_mm_s, current_a]
                    .into_iter()
                    .flatten()
                {
                    push(&v.to_le_bytes(), &mut n);
                }
                push(&[status, error], &mut n);
            }
            Reply::PosReached { position_mm } => {
                push(&[cmd::CMD_POS_REACHED], &mut n);
                push(&position_mm.to_le_bytes(), &mut n);
            }
            Reply::MoveBlocked { position_mm } => {
                push(&[cmd::CMD_MOVE_BLOCKED], &mut n);
                push(&position_mm.to_le_bytes(), &mut n);
            }
            Reply::Error { code } => {
                group = GROUP_ERROR;
                push(&[cmd::CMD_ERROR, code], &mut n);
            }
            Reply::Warning { code } => {
                group = GROUP_ERROR;
                push(&[cmd::CMD_WARNING, code], &mut n);
            }
            Reply::Info { code } => {
                push(&[cmd::CMD_INFO], &mut n);
                push(&code.to_le_bytes(), &mut n);
            }
        }
        Frame::new(group, module_id, &d[..n]).unwrap_or_else(|_| unreachable!())
    }

    /// Decodes a module → host frame.
    pub fn from_frame(frame: &Frame) -> Result<Reply, Pg70Error> {
        let d = frame.data();
        let code = d[0];
        let dlen = d.len();
        let bad = |allowed: &'static str| Pg70Error::Params {
            command: code,
            dlen,
            allowed,
        };
        if frame.group == GROUP_ERROR {
            return match (code, dlen) {
                (cmd::CMD_ERROR, 2) => Ok(Reply::Error { code: d[1] }),
                (cmd::CMD_WARNING, 2) => Ok(Reply::Warning { code: d[1] }),
                (cmd::CMD_ERROR | cmd::CMD_WARNING, _) => Err(bad("2")),
                (other, _) => Err(Pg70Error::UnknownCommand(other)),
            };
        }
        if frame.group != GROUP_MODULE {
            return Err(Pg70Error::Group(frame.group));
        }
        // GET_STATE answers are decoded before the generic OK / failure forms: a mode-0 answer
        // has D-Len 3 like an OK.
        if code == cmd::GET_STATE && dlen >= 3 && (dlen - 3).is_multiple_of(4) && dlen <= 15 {
            let k = (dlen - 3) / 4;
            let v = |i: usize| (k > i).then(|| f32_at(d, 1 + 4 * i));
            return Ok(Reply::State {
                position_mm: v(0),
                velocity_mm_s: v(1),
                current_a: v(2),
                status: d[dlen - 2],
                error: d[dlen - 1],
            });
        }
        if dlen == 2 {
            return Ok(Reply::Failed {
                command: code,
                code: d[1],
            });
        }
        // CMD_INFO is spontaneous, never a command the host sends, so never acknowledged:
        // [CMD_INFO, 'O', 'K'] is the info code 0x4B4F, not an "OK".
        if dlen == 3 && d[1] == b'O' && d[2] == b'K' && code != cmd::CMD_INFO {
            return Ok(Reply::Ok { command: code });
        }
        match code {
            cmd::MOVE_POS if dlen == 5 => Ok(Reply::MovePosTime {
                time_s: f32_at(d, 1),
            }),
            cmd::CMD_POS_REACHED if dlen == 5 => Ok(Reply::PosReached {
                position_mm: f32_at(d, 1),
            }),
            cmd::CMD_MOVE_BLOCKED if dlen == 5 => Ok(Reply::MoveBlocked {
                position_mm: f32_at(d, 1),
            }),
            cmd::CMD_INFO if dlen == 3 => Ok(Reply::Info {
                code: u16::from_le_bytes([d[1], d[2]]),
            }),
            cmd::MOVE_POS | cmd::CMD_POS_REACHED | cmd::CMD_MOVE_BLOCKED => Err(bad("2, 3 or 5")),
            cmd::CMD_INFO => Err(bad("3")),
            other if dlen == 3 => Err(Pg70Error::Params {
                command: other,
                dlen,
                allowed: "2 or 3 ('OK')",
            }),
            other => Err(Pg70Error::UnknownCommand(other)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    // Golden frames: the complete RS232 example telegrams (ID, D-Len, command, data, CRC16) of
    // the SMP v1.41 documentation (public copy, docu304.htm), module id 1.
    const REFERENCE_REQ: &str = "05 01 01 92 D1 31";
    const REFERENCE_OK: &str = "07 01 03 92 4F 4B E9 D9";
    const REFERENCE_BLOCKED: &str = "07 01 05 93 21 56 B9 40 4D 22";
    const MOVE_POS_10: &str = "05 01 05 B0 00 00 20 41 48 80";
    const MOVE_POS_TIME: &str = "07 01 05 B0 EE EE 56 40 7B E4";
    const POS_REACHED: &str = "07 01 05 94 B6 F3 1F 41 7E D5";
    const GET_STATE_1S: &str = "05 01 06 95 00 00 80 3F 01 54 41";
    const STATE_A: &str = "07 01 07 95 36 89 81 3F 02 00 F9 BC";
    const STATE_B: &str = "07 01 07 95 76 BE A1 40 02 00 38 A0";
    const ERROR_VOLTAGE: &str = "03 01 02 88 74 82 1B";
    const ACK_REQ: &str = "05 01 01 8B 10 FB";
    const ACK_OK: &str = "07 01 03 8B 4F 4B 38 1E";
    const INFO_NO_ERROR: &str = "07 01 03 8A 08 00 1A 19";

    #[test]
    fn crc_matches_every_golden_frame() {
        for s in [
            REFERENCE_REQ,
            REFERENCE_OK,
            REFERENCE_BLOCKED,
            MOVE_POS_10,
            MOVE_POS_TIME,
            POS_REACHED,
            GET_STATE_1S,
            STATE_A,
            STATE_B,
            ERROR_VOLTAGE,
            ACK_REQ,
            ACK_OK,
            INFO_NO_ERROR,
        ] {
            let b = hex(s);
            let n = b.len();
            let crc = crc16(&b[..n - 2]);
            assert_eq!(
                [(crc & 0xFF) as u8, (crc >> 8) as u8],
                [b[n - 2], b[n - 1]],
                "{s}"
            );
            let f = Frame::decode(&b).unwrap();
            assert_eq!(f.to_bytes(), b, "{s}");
        }
    }

    #[test]
    fn golden_commands_encode_byte_exact() {
        assert_eq!(
            Command::Reference.to_frame(1).to_bytes(),
            hex(REFERENCE_REQ)
        );
        assert_eq!(Command::Ack.to_frame(1).to_bytes(), hex(ACK_REQ));
        let mv = Command::MovePos {
            position_mm: 10.0,
            velocity_mm_s: None,
            acceleration_mm_s2: None,
            current_a: None,
        };
        assert_eq!(mv.to_frame(1).to_bytes(), hex(MOVE_POS_10));
        let gs = Command::GetState {
            period_s: 1.0,
            mode: state_mode::POSITION,
        };
        assert_eq!(gs.to_frame(1).to_bytes(), hex(GET_STATE_1S));
    }

    #[test]
    fn golden_commands_decode() {
        let f = Frame::decode(&hex(MOVE_POS_10)).unwrap();
        assert_eq!(f.group, GROUP_MASTER);
        assert_eq!(
            Command::from_frame(&f).unwrap(),
            Command::MovePos {
                position_mm: 10.0,
                velocity_mm_s: None,
                acceleration_mm_s2: None,
                current_a: None
            }
        );
        let f = Frame::decode(&hex(GET_STATE_1S)).unwrap();
        assert_eq!(
            Command::from_frame(&f).unwrap(),
            Command::GetState {
                period_s: 1.0,
                mode: 1
            }
        );
    }

    #[test]
    fn golden_replies_decode_and_encode() {
        let cases: Vec<(&str, Reply)> = vec![
            (
                REFERENCE_OK,
                Reply::Ok {
                    command: cmd::CMD_REFERENCE,
                },
            ),
            (
                ACK_OK,
                Reply::Ok {
                    command: cmd::CMD_ACK,
                },
            ),
            (
                INFO_NO_ERROR,
                Reply::Info {
                    code: info_code::NO_ERROR,
                },
            ),
            (
                ERROR_VOLTAGE,
                Reply::Error {
                    code: error_code::MOTOR_VOLTAGE_LOW,
                },
            ),
        ];
        for (s, want) in cases {
            let f = Frame::decode(&hex(s)).unwrap();
            assert_eq!(Reply::from_frame(&f).unwrap(), want, "{s}");
            assert_eq!(want.to_frame(1).to_bytes(), hex(s), "{s}");
        }
        // Float-carrying replies: values as the documentation states them.
        let f = Frame::decode(&hex(MOVE_POS_TIME)).unwrap();
        match Reply::from_frame(&f).unwrap() {
            Reply::MovePosTime { time_s } => assert!((time_s - 3.358).abs() < 1e-3),
            r => panic!("{r:?}"),
        }
        let f = Frame::decode(&hex(POS_REACHED)).unwrap();
        match Reply::from_frame(&f).unwrap() {
            Reply::PosReached { position_mm } => assert!((position_mm - 9.9969).abs() < 1e-3),
            r => panic!("{r:?}"),
        }
        let f = Frame::decode(&hex(REFERENCE_BLOCKED)).unwrap();
        assert!(matches!(
            Reply::from_frame(&f).unwrap(),
            Reply::MoveBlocked { .. }
        ));
        let f = Frame::decode(&hex(STATE_A)).unwrap();
        match Reply::from_frame(&f).unwrap() {
            r @ Reply::State {
                position_mm: Some(p),
                velocity_mm_s: None,
                status,
                error,
                ..
            } => {
                assert!((p - 1.0120).abs() < 1e-3);
                assert_eq!(status, status::MOVING);
                assert_eq!(error, 0);
                assert_eq!(r.to_frame(1).to_bytes(), hex(STATE_A));
            }
            r => panic!("{r:?}"),
        }
    }

    #[test]
    fn move_grip_and_move_cur_payloads_match_the_manual_examples() {
        // SMP v1.41 docu47.htm / STM-48V manual table 28: 3.5 A = 00 00 60 40.
        let g = Command::MoveGrip {
            current_a: 3.5,
            velocity_mm_s: None,
        }
        .to_frame(12);
        assert_eq!(g.data(), &hex("B7 00 00 60 40")[..]);
        let c = Command::MoveCur { current_a: 3.5 }.to_frame(12);
        assert_eq!(c.data(), &hex("B3 00 00 60 40")[..]);
        // "S->M 0x03 0xB7 0x4F 0x4B" (D-Len 3, OK).
        assert_eq!(
            Reply::Ok {
                command: cmd::MOVE_GRIP
            }
            .to_frame(12)
            .data(),
            &hex("B7 4F 4B")[..]
        );
    }

    #[test]
    fn reader_resynchronises_after_garbage_and_bad_crc() {
        let mut r = FrameReader::for_host(1);
        let mut stream = vec![0xFF, 0x00];
        stream.extend(hex(REFERENCE_OK));
        let mut bad = hex(ACK_OK);
        bad[4] ^= 0x01;
        stream.extend(&bad);
        stream.extend(hex(POS_REACHED));
        // Feed byte by byte.
        let mut frames = vec![];
        let mut errors = vec![];
        for b in stream {
            r.push(&[b]);
            while let Some(x) = r.next_frame() {
                match x {
                    Ok(f) => frames.push(f),
                    Err(e) => errors.push(e),
                }
            }
        }
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0].to_bytes(), hex(REFERENCE_OK));
        assert_eq!(frames[1].to_bytes(), hex(POS_REACHED));
        // Fed byte by byte, the two leading noise bytes are reported one at a time.
        assert_eq!(
            errors[0],
            Pg70Error::Garbage {
                offset: 0,
                count: 1
            }
        );
        assert_eq!(
            errors[1],
            Pg70Error::Garbage {
                offset: 1,
                count: 1
            }
        );
        assert!(
            matches!(errors[2], Pg70Error::Crc { offset: 10, .. }),
            "{errors:?}"
        );
    }

    #[test]
    fn a_corrupt_dlen_stalls_until_resync() {
        let mut r = FrameReader::new();
        // 0x03 is a group byte; D-Len 0x4E asks for 83 bytes that never come.
        r.push(&hex("03 8B 4E"));
        r.push(&hex(POS_REACHED));
        assert!(r.next_frame().is_none());
        assert!(r.resync());
        let mut got = None;
        while let Some(x) = r.next_frame() {
            if let Ok(f) = x {
                got = Some(f);
            }
        }
        assert_eq!(got.unwrap().to_bytes(), hex(POS_REACHED));
    }

    #[test]
    fn wrong_lengths_are_errors_naming_the_command() {
        let f = Frame::new(GROUP_MASTER, 1, &[cmd::MOVE_POS, 0, 0]).unwrap();
        let e = Command::from_frame(&f).unwrap_err();
        assert!(e.to_string().contains("0xb0"), "{e}");
        assert!(Frame::new(0x42, 1, &[1]).is_err());
        assert!(Frame::new(GROUP_MASTER, 1, &[]).is_err());
        let f = Frame::new(GROUP_MASTER, 1, &[0x42]).unwrap();
        assert_eq!(
            Command::from_frame(&f),
            Err(Pg70Error::UnknownCommand(0x42))
        );
    }

    fn arb_opt() -> impl Strategy<Value = Option<f32>> {
        proptest::option::of(-100.0f32..100.0)
    }

    fn arb_command() -> impl Strategy<Value = Command> {
        prop_oneof![
            Just(Command::Reference),
            Just(Command::Stop),
            Just(Command::FastStop),
            Just(Command::Ack),
            (-10.0f32..80.0, arb_opt(), arb_opt(), arb_opt()).prop_map(|(p, v, a, c)| {
                // Optional parameters are positional: later ones require earlier ones.
                let v2 = v;
                let a2 = v2.and(a);
                let c2 = a2.and(c);
                Command::MovePos {
                    position_mm: p,
                    velocity_mm_s: v2,
                    acceleration_mm_s2: a2,
                    current_a: c2,
                }
            }),
            (0.0f32..4.0, arb_opt()).prop_map(|(c, v)| Command::MoveGrip {
                current_a: c,
                velocity_mm_s: v
            }),
            (-4.0f32..4.0).prop_map(|c| Command::MoveCur { current_a: c }),
            (0.0f32..10.0, any::<u8>()).prop_map(|(p, m)| Command::GetState {
                period_s: p,
                mode: m
            }),
        ]
    }

    fn arb_reply() -> impl Strategy<Value = Reply> {
        prop_oneof![
            any::<u8>().prop_map(|c| Reply::Ok { command: c }),
            (any::<u8>(), any::<u8>())
                .prop_filter("not GET_STATE", |(c, _)| *c != cmd::GET_STATE)
                .prop_map(|(c, e)| Reply::Failed {
                    command: c,
                    code: e
                }),
            (0.0f32..100.0).prop_map(|t| Reply::MovePosTime { time_s: t }),
            (0.0f32..70.0).prop_map(|p| Reply::PosReached { position_mm: p }),
            (0.0f32..70.0).prop_map(|p| Reply::MoveBlocked { position_mm: p }),
            any::<u8>().prop_map(|c| Reply::Error { code: c }),
            any::<u8>().prop_map(|c| Reply::Warning { code: c }),
            any::<u16>().prop_map(|c| Reply::Info { code: c }),
            (0.0f32..70.0, arb_opt(), arb_opt(), any::<u8>(), any::<u8>()).prop_map(
                |(p, v, c, s, e)| Reply::State {
                    position_mm: Some(p),
                    velocity_mm_s: v,
                    current_a: v.and(c),
                    status: s,
                    error: e,
                }
            ),
        ]
    }

    #[test]
    fn an_info_code_that_spells_ok_is_info() {
        // found by the 10 000-case round trip: Info 0x4B4F is [CMD_INFO, 'O', 'K'] on the wire
        let r = Reply::Info { code: 0x4B4F };
        let f = Frame::decode(&r.to_frame(0).to_bytes()).unwrap();
        assert_eq!(Reply::from_frame(&f).unwrap(), r);
    }

    proptest! {
        // issue 13 §3: the codecs' property tests run at least 10 000 cases in scripts/test
        #![proptest_config(ProptestConfig::with_cases(10_000))]

        #[test]
        fn commands_round_trip(c in arb_command(), id in any::<u8>()) {
            let bytes = c.to_frame(id).to_bytes();
            let f = Frame::decode(&bytes).unwrap();
            prop_assert_eq!(f.module_id, id);
            prop_assert_eq!(Command::from_frame(&f).unwrap(), c);
        }

        #[test]
        fn replies_round_trip(r in arb_reply(), id in any::<u8>()) {
            // "OK" with a command byte whose failure form would collide is still unambiguous.
            if let Reply::Ok { command } = r { prop_assume!(command != cmd::GET_STATE); }
            // nobody sends CMD_INFO, so no "OK" answers it: those bytes are an info code
            if let Reply::Ok { command } = r { prop_assume!(command != cmd::CMD_INFO); }
            let bytes = r.to_frame(id).to_bytes();
            let f = Frame::decode(&bytes).unwrap();
            prop_assert_eq!(Reply::from_frame(&f).unwrap(), r);
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            let _ = Frame::decode(&bytes);
            let mut r = FrameReader::new();
            r.push(&bytes);
            let mut guard = 0;
            while let Some(x) = r.next_frame() {
                if let Ok(f) = x {
                    let _ = Command::from_frame(&f);
                    let _ = Reply::from_frame(&f);
                }
                guard += 1;
                prop_assert!(guard <= 400);
            }
        }

        #[test]
        fn a_frame_survives_any_prefix_of_noise(
            noise in proptest::collection::vec(any::<u8>(), 0..40),
            c in arb_command(),
        ) {
            let mut r = FrameReader::for_device(7);
            r.push(&noise);
            let good = c.to_frame(7).to_bytes();
            r.push(&good);
            let mut found = false;
            while let Some(x) = r.next_frame() {
                if let Ok(f) = x && f.to_bytes() == good { found = true; }
            }
            // Noise may end in a pseudo-header whose D-Len swallows the frame; once enough bytes
            // follow, that pseudo-frame fails its CRC and the reader rescans one byte later.
            if !found {
                r.push(&[0u8; 300]);
                while let Some(x) = r.next_frame() {
                    if let Ok(f) = x && f.to_bytes() == good { found = true; }
                }
            }
            prop_assert!(found);
        }
    }
}
