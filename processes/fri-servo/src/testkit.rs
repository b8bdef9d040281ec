//! Test kit: a minimal KRC peer speaking real FRI 1.x datagrams over UDP (lockstep: one MSR, wait
//! for its answer), and a motion client. Used by this crate's tests and `tests/tests/servo_*.rs`
//! where the full `robot-sim` is not needed (fault timing, allocation counting). The controller
//! model is deliberately simple: in command mode the measured joints follow the commanded ones
//! exactly, and an optional table plane at base z pushes back with a spring.

use rt_config::KrlConvention;
use shared_types::fri::{
    CMD_SIZE, Cmd, FRI_QUALITY_OK, FRI_QUALITY_PERFECT, FRI_STATE_CMD, FRI_STATE_MON, MSR_SIZE,
    Msr, decode_cmd, encode_msr,
};
use shared_types::kinematics::{JOINTS, JointVector, Lbr4, THESIS_START_Q_RAD};
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::time::Duration;

/// A lockstep KRC peer.
pub struct FakeKrc {
    sock: UdpSocket,
    servo: SocketAddr,
    /// The next MSR (edit `intf`/`robot` fields to inject faults).
    pub msr: Msr,
    /// Measured joints.
    pub q: JointVector,
    /// KRL-side command (`cmdJntPos`, "before FRI").
    pub q_krl: JointVector,
    /// Kinematics for msrCartPos / Jacobian.
    pub kin: Lbr4,
    /// KRL handshake convention.
    pub conv: KrlConvention,
    /// Automatically follow the servo's start/stop requests.
    pub auto_handshake: bool,
    /// Quality reported.
    pub quality: u16,
    /// Table plane height in base z (None = no contact), and its stiffness N/m.
    pub table: Option<(f64, f64)>,
    /// Last CMD received.
    pub last_cmd: Option<Cmd>,
    /// MSRs sent.
    pub sent: u64,
    /// Answers received in time.
    pub answered: u64,
    /// MSRs without a (valid) answer.
    pub missed: u64,
    /// Consecutive missed answers after which command mode falls back to monitor mode (a KRC
    /// does this when the remote stops answering).
    pub misses_to_monitor: u32,
    /// Times command mode was dropped for missed answers.
    pub cmd_mode_drops: u64,
    consecutive_missed: u32,
    seq: u16,
    period_s: f64,
    time_s: f64,
    answer_timeout: Duration,
}

impl FakeKrc {
    /// A KRC on `bind_ip` (port chosen by the OS) sending to the servo on `127.0.0.1:servo_port`.
    pub fn new(
        bind_ip: IpAddr,
        servo_port: u16,
        period_s: f64,
        conv: KrlConvention,
    ) -> std::io::Result<Self> {
        let sock = UdpSocket::bind(SocketAddr::new(bind_ip, 0))?;
        let mut msr = Msr::default();
        msr.intf.state = FRI_STATE_MON;
        msr.intf.quality = FRI_QUALITY_PERFECT;
        msr.intf.desired_cmd_sample_time = period_s as f32;
        msr.intf.desired_msr_sample_time = period_s as f32;
        msr.robot.power = 0x7f;
        msr.robot.control = 3;
        let k = Self {
            sock,
            servo: SocketAddr::from(([127, 0, 0, 1], servo_port)),
            msr,
            q: THESIS_START_Q_RAD,
            q_krl: THESIS_START_Q_RAD,
            kin: Lbr4::default(),
            conv,
            auto_handshake: true,
            quality: FRI_QUALITY_PERFECT,
            table: None,
            last_cmd: None,
            sent: 0,
            answered: 0,
            missed: 0,
            misses_to_monitor: 3,
            cmd_mode_drops: 0,
            consecutive_missed: 0,
            seq: 1000,
            period_s,
            time_s: 0.0,
            answer_timeout: Duration::from_millis(500),
        };
        k.sock.set_read_timeout(Some(k.answer_timeout))?;
        Ok(k)
    }

    /// Sets how long [`step`](Self::step) waits for an answer.
    pub fn set_answer_timeout(&mut self, t: Duration) {
        self.answer_timeout = t;
        let _ = self.sock.set_read_timeout(Some(t));
    }

    /// Robot time of the simulated controller, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// TCP position by the kinematics (tool = flange unless `kin` was replaced), base frame.
    pub fn tcp(&self) -> [f64; 3] {
        let t = self.kin.fk_tool(&self.q).translation.vector;
        [t.x, t.y, t.z]
    }

    fn fill(&mut self) {
        self.seq = self.seq.wrapping_add(1);
        let m = &mut self.msr;
        m.head.send_seq_count = self.seq;
        m.intf.quality = self.quality;
        m.intf.timestamp = self.time_s as f32;
        let in_cmd = m.intf.state == FRI_STATE_CMD;
        for j in 0..JOINTS {
            m.data.msr_jnt_pos[j] = self.q[j] as f32;
            m.data.cmd_jnt_pos[j] = self.q_krl[j] as f32;
            m.data.cmd_jnt_pos_fri_offset[j] = if in_cmd {
                (self.q[j] - self.q_krl[j]) as f32
            } else {
                0.0
            };
        }
        let jac = self.kin.jacobian_tool(&self.q);
        for r in 0..6 {
            for c in 0..JOINTS {
                m.data.jacobian[r * JOINTS + c] = jac[(r, c)] as f32;
            }
        }
        let h = self.kin.fk_tool(&self.q).to_homogeneous();
        for r in 0..3 {
            for c in 0..4 {
                m.data.msr_cart_pos[r * 4 + c] = h[(r, c)] as f32;
            }
        }
        // table contact: base +z force, reported in the base frame (like robot-sim)
        let mut f_base = [0.0; 3];
        if let Some((z0, k)) = self.table {
            let z = h[(2, 3)];
            if z < z0 {
                f_base[2] = k * (z0 - z);
            }
        }
        for (o, f) in m.data.est_ext_tcp_ft.iter_mut().zip(f_base) {
            *o = f as f32;
        }
    }

    /// Reads the servo's KRL request and moves the state machine (MON ↔ CMD).
    fn handshake(&mut self, cmd: &Cmd) {
        let (want, report_idx, started, stopped) = match self.conv {
            KrlConvention::Stanford => (
                match cmd.krl.int_data[15] {
                    10 => Some(true),
                    20 => Some(false),
                    _ => None,
                },
                15,
                20,
                10,
            ),
            KrlConvention::Piaggio => (
                match cmd.krl.int_data[1] {
                    1 => Some(true),
                    0 => Some(false),
                    _ => None,
                },
                1,
                1,
                0,
            ),
        };
        let m = &mut self.msr;
        match want {
            Some(true) if m.intf.state == FRI_STATE_MON && self.quality >= FRI_QUALITY_OK => {
                m.intf.state = FRI_STATE_CMD;
                self.q_krl = self.q;
            }
            Some(false) if m.intf.state == FRI_STATE_CMD => {
                m.intf.state = FRI_STATE_MON;
                self.q_krl = self.q;
            }
            _ => {}
        }
        m.krl.int_data[report_idx] = if m.intf.state == FRI_STATE_CMD {
            started
        } else {
            stopped
        };
    }

    /// Sends one MSR and waits for its answer; in command mode the joints follow the command.
    /// Returns the CMD (None on timeout / invalid answer).
    pub fn step(&mut self) -> Option<Cmd> {
        self.fill();
        let mut buf = [0u8; MSR_SIZE];
        encode_msr(&self.msr, &mut buf);
        self.sent += 1;
        self.time_s += self.period_s;
        if self.sock.send_to(&buf, self.servo).is_err() {
            self.on_miss();
            return None;
        }
        let mut rb = [0u8; 1024];
        loop {
            match self.sock.recv_from(&mut rb) {
                Ok((n, _)) => {
                    let Ok(cmd) = decode_cmd(&rb[..n]) else {
                        continue;
                    };
                    if n != CMD_SIZE || cmd.head.refl_seq_count != self.seq {
                        continue; // stale answer of an earlier MSR
                    }
                    self.answered += 1;
                    self.consecutive_missed = 0;
                    if self.msr.intf.state == FRI_STATE_CMD && self.msr.robot.power != 0 {
                        for j in 0..JOINTS {
                            self.q[j] = cmd.cmd.jnt_pos[j] as f64;
                        }
                    }
                    if self.auto_handshake {
                        self.handshake(&cmd);
                    }
                    self.last_cmd = Some(cmd);
                    return Some(cmd);
                }
                Err(_) => {
                    self.on_miss();
                    return None;
                }
            }
        }
    }

    fn on_miss(&mut self) {
        self.missed += 1;
        self.consecutive_missed += 1;
        if self.consecutive_missed >= self.misses_to_monitor && self.msr.intf.state == FRI_STATE_CMD
        {
            self.msr.intf.state = FRI_STATE_MON;
            self.q_krl = self.q;
            self.cmd_mode_drops += 1;
        }
    }

    /// Points the KRC at another servo port (a restarted servo).
    pub fn set_servo_port(&mut self, port: u16) {
        self.servo = SocketAddr::from(([127, 0, 0, 1], port));
    }

    /// Points the KRC at another servo address.
    pub fn set_servo_addr(&mut self, addr: SocketAddr) {
        self.servo = addr;
    }

    /// The address the KRC sends from.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.sock.local_addr()
    }

    /// Steps until `pred` holds (or `max` cycles); returns whether it held.
    pub fn step_until(&mut self, max: usize, mut pred: impl FnMut(&Self) -> bool) -> bool {
        for _ in 0..max {
            self.step();
            if pred(self) {
                return true;
            }
        }
        false
    }

    /// True in command mode.
    pub fn in_command_mode(&self) -> bool {
        self.msr.intf.state == FRI_STATE_CMD
    }
}
