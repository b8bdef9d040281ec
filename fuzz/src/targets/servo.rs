//! `servo_cycle`: the servo core's cycle driven by a program of operations decoded from the
//! input — clean cycles of a KRC that follows the servo, MSRs decoded with `decode_msr` from raw
//! or patched bytes, sticky changes of the KRC's state (mode, quality, drives, period, forces,
//! Jacobian), sequence-counter jumps, trajectories/appends/keep-alives/stops on the command ring
//! (built near the commanded position so they get accepted, or from raw bytes), `robot/stop`
//! requests and a shutdown — without threads or sockets, as the core's unit tests drive it.
//!
//! After every cycle it asserts the safety invariants of DESIGN.md §5 on what the KRC would
//! execute: unless the CMD just repeats the KRC's own command (mirroring), every commanded joint
//! position is finite and inside the limits minus the margin, every step from the previous CMD
//! (for the first CMD: from the KRC's own command) is inside the velocity limit for the robot
//! time that passed (the final filter's 5 % slack), a duplicate MSR is answered with the last CMD
//! unchanged, and the cycle made no allocation (when the binary installs
//! `fri_servo::alloc_count::CountingAlloc`).

use crate::input::{Input, from_bytes};
use fri_servo::alloc_count;
use fri_servo::core::{QueuedCommand, ServoCore, ServoParams, StopRequests};
use shared_types::fri::{
    FRI_QUALITY_PERFECT, FRI_STATE_CMD, MSR_SIZE, Msr, decode_msr, encode_msr,
};
use shared_types::kinematics::{JOINTS, JointVector, Lbr4, THESIS_START_Q_RAD};
use shared_types::motion::{ForceGuard, Knot, LimitOverride, MotionCommand};
use shared_types::state::servo_mode;
use shared_types::stop::StopKind;
use shared_types::trajectory::validate_shape;
use std::collections::VecDeque;
use std::sync::OnceLock;

/// Cycles one input may run (bounds the time per execution).
const MAX_CYCLES: usize = 3000;
/// Longest prefix of a raw `MotionCommand` taken from the input (the header, guard, limits and
/// the first knots; the rest stays zero).
const RAW_COMMAND_BYTES: usize = 1024;

fn params() -> &'static ServoParams {
    static P: OnceLock<ServoParams> = OnceLock::new();
    P.get_or_init(|| ServoParams::from_config(&rt_config::Config::default()))
}

/// A KRC in command mode that executes what the servo commands, with sticky faults the input
/// switches on and off.
struct Krc {
    template: Msr,
    q: JointVector,
    seq: u16,
    kin: Lbr4,
    /// Raw f32 overrides of `template`'s encoded bytes (offset into the MSR, value).
    overrides: Vec<(usize, [u8; 4])>,
    /// Scale of the Jacobian the KRC reports (1 = true).
    jacobian_scale: f32,
}

impl Krc {
    fn new(kin: Lbr4, period_s: f64) -> Self {
        let mut m = Msr::default();
        m.intf.state = FRI_STATE_CMD;
        m.intf.quality = FRI_QUALITY_PERFECT;
        m.intf.desired_cmd_sample_time = period_s as f32;
        m.intf.desired_msr_sample_time = period_s as f32;
        m.robot.power = 0x7f;
        Self {
            template: m,
            q: THESIS_START_Q_RAD,
            seq: 0,
            kin,
            overrides: Vec::new(),
            jacobian_scale: 1.0,
        }
    }

    /// The next MSR: the sequence counter advanced, the measured and commanded joints at `q`,
    /// the Jacobian and pose of `q`, then the raw overrides.
    fn next_msr(&mut self) -> Msr {
        self.seq = self.seq.wrapping_add(1);
        let m = &mut self.template;
        m.head.send_seq_count = self.seq;
        for j in 0..JOINTS {
            m.data.msr_jnt_pos[j] = self.q[j] as f32;
            m.data.cmd_jnt_pos[j] = self.q[j] as f32;
        }
        let jac = self.kin.jacobian_tool(&self.q);
        for r in 0..6 {
            for c in 0..JOINTS {
                m.data.jacobian[r * JOINTS + c] = jac[(r, c)] as f32 * self.jacobian_scale;
            }
        }
        let t = self.kin.fk_tool(&self.q).to_homogeneous();
        for r in 0..3 {
            for c in 0..4 {
                m.data.msr_cart_pos[r * 4 + c] = t[(r, c)] as f32;
            }
        }
        if self.overrides.is_empty() {
            return *m;
        }
        let mut bytes = [0u8; MSR_SIZE];
        encode_msr(m, &mut bytes);
        for (at, v) in &self.overrides {
            bytes[*at..*at + 4].copy_from_slice(v);
        }
        decode_msr(&bytes).unwrap_or(*m)
    }

    /// The KRC executes the CMD when it is in command mode with the drives on.
    fn follow(&mut self, msr: &Msr, out: &[f32; JOINTS]) {
        if msr.intf.state == FRI_STATE_CMD && msr.robot.power != 0 && msr.robot.error == 0 {
            for (q, o) in self.q.iter_mut().zip(out) {
                if o.is_finite() {
                    *q = *o as f64;
                }
            }
        }
    }

    fn set_field(&mut self, inp: &mut Input) {
        let m = &mut self.template;
        match inp.below(10) {
            0 => m.intf.state = inp.u16() % 4,
            1 => m.intf.quality = inp.u16() % 5,
            2 => m.robot.power = if inp.flag() { 0x7f } else { 0 },
            3 => m.robot.error = inp.u16() & 1,
            4 => {
                let p = [0.001f32, 0.002, 0.004, 0.0022, 0.01];
                let i = inp.below(p.len() + 1);
                let v = if i < p.len() { p[i] } else { inp.f32_bits() };
                m.intf.desired_cmd_sample_time = v;
                m.intf.desired_msr_sample_time = v;
            }
            5 => {
                let i = inp.below(6);
                m.data.est_ext_tcp_ft[i] = if inp.flag() {
                    (inp.u8() as i8) as f32 * 0.5
                } else {
                    inp.f32_bits()
                };
            }
            6 => {
                let j = inp.below(JOINTS);
                m.data.cmd_jnt_pos_fri_offset[j] = (inp.unit() * 0.01) as f32;
            }
            7 => {
                self.jacobian_scale = if inp.flag() {
                    (inp.u8() as f32) / 16.0
                } else {
                    inp.f32_bits()
                }
            }
            8 => {
                let at = 8 + inp.u16() as usize % (MSR_SIZE - 12);
                self.overrides.truncate(7);
                self.overrides.push((at, inp.array()));
            }
            _ => {
                let seq = self.seq;
                let (q, kin) = (self.q, self.kin);
                *self = Krc::new(kin, params().default_period_s);
                self.seq = seq;
                self.q = q;
            }
        }
    }
}

/// What the harness remembers of the commands it sent.
struct Sender {
    next_id: u64,
    last_traj_id: u64,
    /// Last knot of the last trajectory or append sent (what an append continues from).
    last_end: Option<Knot>,
}

fn knot_value(inp: &mut Input, scale: f64) -> f64 {
    inp.unit() * scale
}

/// A trajectory (or an append) of 2–6 knots from `start`, with optional accelerations, guard,
/// limit override, expiry and one poisoned (arbitrary bit pattern) value.
fn build(inp: &mut Input, cmd: MotionCommand, start: &Knot) -> MotionCommand {
    let mut c = cmd;
    let shape = inp.u8();
    let n = 2 + (shape as usize & 7) % 5;
    let quintic = shape & 0x08 != 0;
    c.has_qdd = quintic as u32;
    let pos_scale = [0.002, 0.05, 0.3, 1.5][(shape >> 4) as usize & 3];
    let vel_scale = [0.0, 0.05, 0.5, 2.0][(shape >> 6) as usize & 3];
    let mut k0 = *start;
    k0.t_s = 0.0;
    if inp.u8() & 0x0f == 0 {
        let j = inp.below(JOINTS);
        k0.q_rad[j] += knot_value(inp, 0.01);
    }
    c.push_knot(k0).expect("capacity");
    let mut prev = k0;
    for i in 1..n {
        let mut k = prev;
        k.t_s = prev.t_s + (1 + inp.u8() as usize) as f64 * 0.01;
        for j in 0..JOINTS {
            k.q_rad[j] = prev.q_rad[j] + knot_value(inp, pos_scale);
            k.qd_radps[j] = if i + 1 == n && inp.u8() & 3 != 0 {
                0.0
            } else {
                knot_value(inp, vel_scale)
            };
            k.qdd_radps2[j] = if quintic { knot_value(inp, 1.0) } else { 0.0 };
        }
        c.push_knot(k).expect("capacity");
        prev = k;
    }
    let extras = inp.u8();
    if extras & 1 != 0 {
        c.guard = ForceGuard::new(inp.u32() % 5, inp.u32() % 3, inp.u8() as f64 - 8.0);
    }
    if extras & 2 != 0 {
        let mut l = LimitOverride {
            enabled: 1,
            ..LimitOverride::default()
        };
        let v = inp.u8() as f64 / 64.0;
        l.qd_max_radps = [v; JOINTS];
        l.qdd_max_radps2 = [v * 4.0; JOINTS];
        l.tcp_speed_max_mps = inp.u8() as f64 / 512.0;
        c.limits = l;
    }
    if extras & 4 != 0 {
        c.valid_until_robot_time_ns = c
            .valid_until_robot_time_ns
            .wrapping_add(inp.u16() as u64 * 1_000_000);
    }
    if extras & 8 != 0 {
        // one arbitrary bit pattern somewhere in the knots
        let k = inp.below(c.n_knots as usize);
        let v = inp.f64_bits();
        let j = inp.below(JOINTS);
        match inp.below(4) {
            0 => c.knots[k].t_s = v,
            1 => c.knots[k].q_rad[j] = v,
            2 => c.knots[k].qd_radps[j] = v,
            _ => c.knots[k].qdd_radps2[j] = v,
        }
    }
    if extras & 16 != 0 {
        c.n_knots = inp.u32();
    }
    c
}

/// Queues `cmd` with the shape verdict the servo's helper thread computes.
fn queue(q: &mut VecDeque<QueuedCommand>, cmd: MotionCommand, core: &ServoCore) {
    let p = params();
    let period = core.state().period_s;
    let shape = if cmd.carries_knots() {
        validate_shape(&cmd, &p.limits, &p.kin, period)
            .err()
            .map_or(0, |r| r.reason.code())
    } else {
        0
    };
    q.push_back(QueuedCommand {
        cmd,
        shape,
        received_wall_ns: 0,
    });
}

/// The last CMD sent, for the step check.
struct Last {
    out: [f32; JOINTS],
    robot_time_ns: u64,
    cycle: u64,
    /// The servo commanded its own positions (not a mirror).
    commanded: bool,
}

/// What one input did (for the tests that check the seeds reach deep states).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Summary {
    /// Cycles run.
    pub cycles: usize,
    /// Cycles that ended with a motion running or stopping.
    pub moving_cycles: usize,
    /// Cycles in command mode.
    pub commanding_cycles: usize,
}

/// Asserts the invariants on one cycle's CMD; returns whether the servo commanded its own
/// positions (false while it mirrors the KRC).
fn check(
    core: &ServoCore,
    msr: &Msr,
    out: &[f32; JOINTS],
    last: &Option<Last>,
    allocs: u64,
) -> bool {
    assert_eq!(allocs, 0, "the servo cycle allocated {allocs} times");
    let st = core.state();
    if let Some(p) = last
        && st.cycle == p.cycle
    {
        // a duplicate or late MSR: answered with the last CMD unchanged
        assert!(
            (0..JOINTS).all(|j| out[j].to_bits() == p.out[j].to_bits()),
            "a stale MSR changed the CMD"
        );
        return p.commanded;
    }
    let krc: [f32; JOINTS] = std::array::from_fn(|j| {
        (msr.data.cmd_jnt_pos[j] as f64 + msr.data.cmd_jnt_pos_fri_offset[j] as f64) as f32
    });
    let mirroring = (0..JOINTS).all(|j| out[j].to_bits() == krc[j].to_bits());
    if mirroring && st.servo_mode != servo_mode::COMMAND {
        return false;
    }
    // the step is measured from the last CMD, or for the first commanded one from where the KRC
    // stands (its own command)
    let (prev, dt) = match last {
        Some(p) if p.commanded => (
            p.out,
            st.robot_time_ns.saturating_sub(p.robot_time_ns) as f64 * 1e-9,
        ),
        _ => (krc, st.period_s),
    };
    let l = &params().limits;
    // f32 rounding of the CMD
    let eps = 1e-6;
    for j in 0..JOINTS {
        let q = out[j] as f64;
        assert!(
            q.is_finite(),
            "joint {j}: commanded position {q} is not finite (servo mode {}, MSR state {} quality {})",
            st.servo_mode,
            msr.intf.state,
            msr.intf.quality
        );
        let lo = l.q_min_rad[j] + l.position_margin_rad;
        let hi = l.q_max_rad[j] - l.position_margin_rad;
        assert!(
            q >= lo - eps && q <= hi + eps,
            "joint {j}: commanded {q} rad outside the limits minus the margin [{lo}, {hi}] \
             (previous CMD {}, the KRC's command {})",
            prev[j],
            krc[j]
        );
        if prev[j].is_finite() {
            let step = (q - prev[j] as f64).abs();
            let max = l.qd_max_radps[j] * dt * 1.05 + 2.0 * eps;
            assert!(
                step <= max,
                "joint {j}: step {step} rad in {dt} s exceeds the velocity limit ({max} rad; \
                 from {} to {q})",
                prev[j]
            );
        }
    }
    true
}

/// Runs one input.
pub fn run(data: &[u8]) {
    drive(data);
}

/// Runs one input and says what it did.
pub fn drive(data: &[u8]) -> Summary {
    let p = params();
    let mut inp = Input::new(data);
    let mut core = ServoCore::new(p.clone());
    let mut krc = Krc::new(p.kin, p.default_period_s);
    let mut ring: VecDeque<QueuedCommand> = VecDeque::with_capacity(8);
    let mut stops = StopRequests::default();
    let mut sender = Sender {
        next_id: 1,
        last_traj_id: 0,
        last_end: None,
    };
    let mut last: Option<Last> = None;
    let counting = alloc_count::counter_active();
    let mut cycles = 0;
    let mut summary = Summary::default();

    let cycle = |core: &mut ServoCore,
                 krc: &mut Krc,
                 msr: &Msr,
                 ring: &mut VecDeque<QueuedCommand>,
                 stops: &mut StopRequests,
                 last: &mut Option<Last>,
                 summary: &mut Summary| {
        let before = alloc_count::tracked_allocations();
        if counting {
            alloc_count::track_current_thread(true);
        }
        let out = core.cycle(msr, 0, stops, ring).cmd.jnt_pos;
        alloc_count::track_current_thread(false);
        let allocs = alloc_count::tracked_allocations() - before;
        let commanded = check(core, msr, &out, last, allocs);
        krc.follow(msr, &out);
        let st = core.state();
        *last = Some(Last {
            out,
            robot_time_ns: st.robot_time_ns,
            cycle: st.cycle,
            commanded,
        });
        summary.cycles += 1;
        summary.moving_cycles += st.is_moving() as usize;
        summary.commanding_cycles += (st.servo_mode == servo_mode::COMMAND) as usize;
    };

    while !inp.is_empty() && cycles < MAX_CYCLES {
        match inp.below(12) {
            0 => {
                for _ in 0..1 + inp.below(64) {
                    let msr = krc.next_msr();
                    cycle(
                        &mut core,
                        &mut krc,
                        &msr,
                        &mut ring,
                        &mut stops,
                        &mut last,
                        &mut summary,
                    );
                    cycles += 1;
                }
            }
            1 => {
                let mut bytes = [0u8; MSR_SIZE];
                let b = inp.take(MSR_SIZE);
                bytes[..b.len()].copy_from_slice(b);
                if let Ok(msr) = decode_msr(&bytes) {
                    cycle(
                        &mut core,
                        &mut krc,
                        &msr,
                        &mut ring,
                        &mut stops,
                        &mut last,
                        &mut summary,
                    );
                    cycles += 1;
                }
            }
            2 => {
                let mut bytes = [0u8; MSR_SIZE];
                encode_msr(&krc.next_msr(), &mut bytes);
                for _ in 0..1 + inp.below(8) {
                    let at = inp.u16() as usize % MSR_SIZE;
                    bytes[at] = inp.u8();
                }
                if let Ok(msr) = decode_msr(&bytes) {
                    cycle(
                        &mut core,
                        &mut krc,
                        &msr,
                        &mut ring,
                        &mut stops,
                        &mut last,
                        &mut summary,
                    );
                    cycles += 1;
                }
            }
            3 => krc.set_field(&mut inp),
            4 => {
                let st = core.state();
                let start = Knot::new(0.0, st.q_cmd_rad, st.qd_cmd_radps);
                let id = sender.next_id;
                sender.next_id += 1;
                let valid = st.robot_time_ns.saturating_add(2_000_000_000);
                let c = build(&mut inp, MotionCommand::trajectory(id, valid), &start);
                sender.last_traj_id = id;
                sender.last_end = c.knots().last().copied();
                queue(&mut ring, c, &core);
            }
            5 => {
                let st = core.state();
                let start = sender
                    .last_end
                    .unwrap_or_else(|| Knot::new(0.0, st.q_cmd_rad, st.qd_cmd_radps));
                let id = sender.next_id;
                sender.next_id += 1;
                let follows = if inp.u8() < 240 {
                    sender.last_traj_id
                } else {
                    inp.u64()
                };
                let valid = st.robot_time_ns.saturating_add(2_000_000_000);
                let c = build(&mut inp, MotionCommand::append(id, follows, valid), &start);
                sender.last_traj_id = id;
                sender.last_end = c.knots().last().copied();
                queue(&mut ring, c, &core);
            }
            6 => {
                let id = sender.next_id;
                sender.next_id += 1;
                let motion = if inp.flag() {
                    core.state().active_id
                } else {
                    sender.last_traj_id
                };
                let valid = core
                    .state()
                    .robot_time_ns
                    .saturating_add(inp.u16() as u64 * 1_000_000);
                queue(
                    &mut ring,
                    MotionCommand::keep_alive(id, motion, valid),
                    &core,
                );
            }
            7 => {
                let id = sender.next_id;
                sender.next_id += 1;
                let c = if inp.flag() {
                    MotionCommand::stop(id)
                } else {
                    MotionCommand::hold(id)
                };
                queue(&mut ring, c, &core);
            }
            8 => {
                let n = inp.u16() as usize % RAW_COMMAND_BYTES;
                // SAFETY: MotionCommand is #[repr(C)] of u32/u64/f64 fields and arrays of them
                // with explicit padding fields: every bit pattern is a value.
                let c: MotionCommand = unsafe { from_bytes(inp.take(n)) };
                queue(&mut ring, c, &core);
            }
            9 => {
                let k = [StopKind::Stop, StopKind::Hold, StopKind::AckFaults];
                stops.post(k[inp.below(3)]);
            }
            10 => {
                let jump = inp.u16() as i16;
                krc.seq = krc.seq.wrapping_add(jump as u16);
            }
            _ => {
                if inp.u8() == 0xa5 {
                    core.request_shutdown();
                }
            }
        }
        // the ring is bounded like the real one
        while ring.len() > 16 {
            ring.pop_front();
        }
    }
    summary
}
