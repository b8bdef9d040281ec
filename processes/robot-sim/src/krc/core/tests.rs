//! State machine, quality model, handshakes, limits and contacts of the KRC core, driven by an
//! in-process fake servo (no sockets, deterministic).

use super::*;
use crate::krc::contact::TablePlane;
use rt_config::KrlConvention;
use shared_types::fri::{
    Cmd, FRI_CMD_JNTDAMP, FRI_CMD_JNTSTIFF, FRI_STATE_CMD, FRI_STATE_MON, decode_msr,
};

const T: f64 = 0.002;

/// A minimal remote: mirrors in MON, asks for command mode with the given convention, and in
/// CMD sends `target(cycle, msr)` (or mirrors when `None`).
struct FakeServo {
    conv: KrlConvention,
    seq: u16,
    want_cmd: bool,
    strategy: i32,
}

impl FakeServo {
    fn new(conv: KrlConvention) -> Self {
        Self {
            conv,
            seq: 100,
            want_cmd: true,
            strategy: 30,
        }
    }

    fn answer(&mut self, msr: &Msr, target: Option<[f64; 7]>) -> [u8; fri::CMD_SIZE] {
        let mut c = Cmd::default();
        self.seq = self.seq.wrapping_add(1);
        c.head.send_seq_count = self.seq;
        c.head.refl_seq_count = msr.head.send_seq_count;
        let (si, ri, start, stop) = match self.conv {
            KrlConvention::Stanford => (14, 15, 10, 20),
            KrlConvention::Piaggio => (0, 1, 1, 0),
        };
        c.krl.int_data[si] = self.strategy;
        c.krl.int_data[ri] = if self.want_cmd { start } else { stop };
        c.cmd.cmd_flags = FRI_CMD_JNTPOS | FRI_CMD_JNTSTIFF | FRI_CMD_JNTDAMP;
        c.cmd.jnt_stiffness = [1000.0; 7];
        c.cmd.jnt_damping = [0.7; 7];
        let mirror: [f32; 7] =
            std::array::from_fn(|j| msr.data.cmd_jnt_pos[j] + msr.data.cmd_jnt_pos_fri_offset[j]);
        c.cmd.jnt_pos = match (msr.intf.state, target) {
            (FRI_STATE_CMD, Some(t)) => t.map(|x| x as f32),
            _ => mirror,
        };
        let mut b = [0u8; fri::CMD_SIZE];
        fri::encode_cmd(&c, &mut b);
        b
    }
}

fn krc_with(cfg: &Config, contacts: Vec<Box<dyn ExternalForces>>) -> Krc {
    Krc::new(cfg, T, cfg.cell.start_q_rad, contacts, true)
}

/// Runs `n` cycles; `answer` decides per cycle (None = no answer).
fn run(
    k: &mut Krc,
    n: usize,
    mut answer: impl FnMut(&Msr, u64) -> Option<[u8; fri::CMD_SIZE]>,
) -> Vec<Msr> {
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let mut b = [0u8; MSR_SIZE];
        k.build_msr(&mut b);
        let m = decode_msr(&b).unwrap();
        if let Some(a) = answer(&m, k.cycle()) {
            k.on_datagram(&a, 0.0001);
        }
        k.end_cycle(0);
        out.push(m);
    }
    out
}

fn first_cmd_cycle(msrs: &[Msr]) -> Option<usize> {
    msrs.iter().position(|m| m.intf.state == FRI_STATE_CMD)
}

#[test]
fn starts_in_mon_unacceptable_and_enters_cmd_only_after_good_timing() {
    let cfg = Config::default();
    let mut k = krc_with(&cfg, vec![]);
    let mut s = FakeServo::new(KrlConvention::Stanford);
    let msrs = run(&mut k, 300, |m, _| Some(s.answer(m, None)));
    assert_eq!(msrs[0].intf.state, FRI_STATE_MON);
    assert_eq!(msrs[0].intf.quality, 0);
    assert_eq!(msrs[0].krl.int_data[15], 10);
    let c = first_cmd_cycle(&msrs).expect("enters command mode");
    // needs ≥ 95 answered packets of the 100-window (OK), then the next 50 ms KRL poll
    assert!((95..=95 + 26).contains(&c), "entered at {c}");
    assert!(msrs[c].intf.quality >= 2);
    assert_eq!(msrs[c].intf.safety_limits, 1.0);
    // status word follows at the poll that started it
    assert_eq!(msrs[c].krl.int_data[15], 20);
    assert_eq!(
        msrs[299].intf.quality, 3,
        "PERFECT with every answer in time"
    );
    // sizes, ids, sequence counting, reflected counter
    for w in msrs.windows(2) {
        assert_eq!(
            w[1].head.send_seq_count,
            w[0].head.send_seq_count.wrapping_add(1)
        );
    }
    assert_eq!(msrs[299].head.refl_seq_count, s.seq.wrapping_sub(1));
    assert_eq!(msrs[10].robot.power, 0x7F);
    assert_eq!(msrs[10].robot.control, 3);
    assert_eq!(msrs[10].intf.desired_cmd_sample_time, T as f32);
}

#[test]
fn piaggio_convention_start_and_stop() {
    let mut cfg = Config::default();
    cfg.fri.krl_convention = KrlConvention::Piaggio;
    let mut k = krc_with(&cfg, vec![]);
    let mut s = FakeServo::new(KrlConvention::Piaggio);
    s.strategy = 10;
    let msrs = run(&mut k, 200, |m, _| Some(s.answer(m, None)));
    assert_eq!(msrs[0].krl.int_data[1], 10, "init");
    let c = first_cmd_cycle(&msrs).expect("enters CMD");
    assert_eq!(msrs[c].krl.int_data[1], 1);
    assert_eq!(msrs[c].robot.control, 1, "strategy 10 = joint position");
    s.want_cmd = false;
    let msrs = run(&mut k, 60, |m, _| Some(s.answer(m, None)));
    let last = msrs.last().unwrap();
    assert_eq!(last.intf.state, FRI_STATE_MON);
    assert_eq!(last.krl.int_data[1], 0, "stopped");
    assert_eq!(k.stats.cmd_mode_drops, 0, "a requested stop is not a drop");
    // Stanford words do not start a Piaggio program
    let mut st = FakeServo::new(KrlConvention::Stanford);
    let msrs = run(&mut k, 200, |m, _| Some(st.answer(m, None)));
    assert!(first_cmd_cycle(&msrs).is_none());
}

fn enter_cmd(k: &mut Krc, s: &mut FakeServo) {
    let msrs = run(k, 200, |m, _| Some(s.answer(m, None)));
    assert!(first_cmd_cycle(&msrs).is_some());
    assert_eq!(k.state(), FRI_STATE_CMD);
}

#[test]
fn tracks_a_smooth_joint_motion_in_impedance_mode() {
    let cfg = Config::default();
    let mut k = krc_with(&cfg, vec![]);
    let mut s = FakeServo::new(KrlConvention::Stanford);
    enter_cmd(&mut k, &mut s);
    let q0 = k.q_cmd();
    let mut max_err: f64 = 0.0;
    let n = 1000; // 2 s, 0.3 rad on joint 0 and 3 with a smooth (cosine) profile
    for i in 0..n + 200 {
        let f = (i.min(n) as f64) / n as f64;
        let s_ = 0.5 - 0.5 * (std::f64::consts::PI * f).cos();
        let mut t = q0;
        t[0] += 0.3 * s_;
        t[3] += 0.3 * s_;
        let msr = run(&mut k, 1, |m, _| Some(s.answer(m, Some(t))));
        let m = &msr[0];
        for j in 0..7 {
            let cmd = (m.data.cmd_jnt_pos[j] + m.data.cmd_jnt_pos_fri_offset[j]) as f64;
            max_err = max_err.max((m.data.msr_jnt_pos[j] as f64 - cmd).abs());
        }
    }
    assert_eq!(k.state(), FRI_STATE_CMD);
    assert!(max_err < 0.002, "tracking error {max_err} rad");
    assert!((k.q()[0] - (q0[0] + 0.3)).abs() < 1e-3);
    assert_eq!(k.stats.cmd_mode_drops, 0);
}

#[test]
fn missed_answers_are_bridged_then_drop_to_mon_with_a_stop_and_a_new_servo_takes_over() {
    let cfg = Config::default();
    let mut k = krc_with(&cfg, vec![]);
    let mut s = FakeServo::new(KrlConvention::Stanford);
    enter_cmd(&mut k, &mut s);
    // two misses are bridged
    run(&mut k, 2, |_, _| None);
    assert_eq!(k.state(), FRI_STATE_CMD);
    run(&mut k, 1, |m, _| Some(s.answer(m, None)));
    // three in a row → MON
    run(&mut k, 3, |_, _| None);
    assert_eq!(k.state(), FRI_STATE_MON);
    assert_eq!(k.stats.cmd_mode_drops, 1);
    // a "restarted" servo (new counters) asks again and gets command mode back
    let mut s2 = FakeServo::new(KrlConvention::Stanford);
    s2.seq = 5000;
    let msrs = run(&mut k, 200, |m, _| Some(s2.answer(m, None)));
    assert!(first_cmd_cycle(&msrs).is_some());
    assert_eq!(k.state(), FRI_STATE_CMD);
}

#[test]
fn moving_arm_stops_smoothly_after_fallback() {
    let cfg = Config::default();
    let mut k = krc_with(&cfg, vec![]);
    let mut s = FakeServo::new(KrlConvention::Stanford);
    enter_cmd(&mut k, &mut s);
    let q0 = k.q_cmd();
    // accelerate joint 0 to 0.5 rad/s
    let mut t = q0;
    let mut v = 0.0;
    for _ in 0..250 {
        v = f64::min(v + 2.0 * T, 0.5);
        t[0] += v * T;
        run(&mut k, 1, |m, _| Some(s.answer(m, Some(t))));
    }
    // servo dies
    let mut msrs = Vec::new();
    let mut peak_accel: f64 = 0.0;
    let mut qd = k.qd()[0];
    for _ in 0..400 {
        msrs.extend(run(&mut k, 1, |_, _| None));
        peak_accel = peak_accel.max((k.qd()[0] - qd).abs() / T);
        qd = k.qd()[0];
    }
    assert_eq!(k.state(), FRI_STATE_MON);
    // the drives follow the brake ramp: the true arm decelerates within the joint's limit
    assert!(
        peak_accel <= QDD_MAX_RADPS2[0],
        "true deceleration {peak_accel:.2} rad/s² over the limit {}",
        QDD_MAX_RADPS2[0]
    );
    // the KRL command brakes (no jump, no reversal) and ends still
    let cmds: Vec<f64> = msrs
        .iter()
        .map(|m| (m.data.cmd_jnt_pos[0] + m.data.cmd_jnt_pos_fri_offset[0]) as f64)
        .collect();
    for w in cmds.windows(3) {
        let v1 = (w[1] - w[0]) / T;
        let v2 = (w[2] - w[1]) / T;
        assert!(
            v1 >= -1e-3 && v2 <= v1 + 1e-3,
            "braking must be monotone: {v1} → {v2}"
        );
    }
    let end = msrs.last().unwrap();
    assert!((end.data.msr_jnt_pos[0] as f64 - cmds[cmds.len() - 1]).abs() < 1e-3);
    assert!(cmds[cmds.len() - 1] - cmds[cmds.len() - 2] == 0.0);
}

#[test]
fn limit_violation_drops_to_mon() {
    let cfg = Config::default();
    let mut k = krc_with(&cfg, vec![]);
    let mut s = FakeServo::new(KrlConvention::Stanford);
    enter_cmd(&mut k, &mut s);
    let mut t = k.q_cmd();
    t[1] += 0.05; // 25 rad/s in one 2 ms cycle
    run(&mut k, 1, |m, _| Some(s.answer(m, Some(t))));
    assert_eq!(k.state(), FRI_STATE_MON);
    assert_eq!(k.stats.limit_violations, 1);
    assert!(
        (k.q_cmd()[1] - t[1]).abs() > 0.04,
        "the bad command was not executed"
    );
    // NaN and out of range positions as well
    let mut k = krc_with(&cfg, vec![]);
    enter_cmd(&mut k, &mut s);
    let mut t = k.q_cmd();
    t[2] = f64::NAN;
    run(&mut k, 1, |m, _| Some(s.answer(m, Some(t))));
    assert_eq!(k.state(), FRI_STATE_MON);
}

#[test]
fn quality_forced_bad_keeps_cmd_and_unacceptable_drops() {
    let mut cfg = Config::default();
    cfg.sim.faults.force_quality = vec![
        rt_config::ForcedQuality {
            from_cycle: 300,
            to_cycle: 320,
            quality: QualityLevel::Bad,
        },
        rt_config::ForcedQuality {
            from_cycle: 400,
            to_cycle: 401,
            quality: QualityLevel::Unacceptable,
        },
    ];
    let mut k = krc_with(&cfg, vec![]);
    let mut s = FakeServo::new(KrlConvention::Stanford);
    let msrs = run(&mut k, 500, |m, _| Some(s.answer(m, None)));
    assert_eq!(msrs[310].intf.quality, 1);
    assert_eq!(
        msrs[310].intf.state, FRI_STATE_CMD,
        "BAD still allows commanding"
    );
    assert_eq!(msrs[400].intf.quality, 0);
    assert_eq!(msrs[401].intf.state, FRI_STATE_MON);
    assert_eq!(k.stats.cmd_mode_drops, 1);
    // the "below OK" variant drops on BAD
    cfg.sim.quality.cmd_min_quality = QualityLevel::Ok;
    let mut k = krc_with(&cfg, vec![]);
    let msrs = run(&mut k, 330, |m, _| Some(s.answer(m, None)));
    assert_eq!(msrs[301].intf.state, FRI_STATE_MON);
}

#[test]
fn answer_faults_count_as_missed() {
    let mut cfg = Config::default();
    cfg.sim.faults.freeze_answers = vec![[250, 260]];
    cfg.sim.faults.drop_answer.at_cycles = vec![220];
    let mut k = krc_with(&cfg, vec![]);
    let mut s = FakeServo::new(KrlConvention::Stanford);
    let msrs = run(&mut k, 300, |m, _| Some(s.answer(m, None)));
    assert_eq!(k.stats.missed_answers, 11);
    assert_eq!(k.stats.max_consecutive_missed, 10);
    assert_eq!(
        msrs[299].intf.stat.miss_counter,
        msrs[200].intf.stat.miss_counter + 11
    );
    assert_eq!(
        msrs[299].intf.state, FRI_STATE_MON,
        "frozen answers → fallback"
    );
}

#[test]
fn msr_carries_kinematics_gravity_and_mirrorable_command() {
    let cfg = Config::default();
    let k = krc_with(&cfg, vec![]);
    let m = k.msr();
    let arm = cfg.arm();
    let q = cfg.cell.start_q_rad;
    let tool = arm.fk_tool(&q);
    assert!((m.data.msr_cart_pos[3] as f64 - tool.translation.x).abs() < 1e-5);
    assert!((m.data.msr_cart_pos[7] as f64 - tool.translation.y).abs() < 1e-5);
    assert!((m.data.msr_cart_pos[11] as f64 - tool.translation.z).abs() < 1e-5);
    let j = arm.jacobian_tool(&q);
    // rows X, Y, Z, RZ, RY, RX
    assert!((m.data.jacobian[3 * 7 + 2] as f64 - j[(5, 2)]).abs() < 1e-5);
    assert!((m.data.jacobian[5 * 7 + 1] as f64 - j[(3, 1)]).abs() < 1e-5);
    assert!(
        m.data.gravity.iter().any(|g| g.abs() > 1.0),
        "{:?}",
        m.data.gravity
    );
    assert_eq!(
        m.data.mass_matrix[8],
        cfg.sim.krc.joint_inertia_kgm2[1] as f32
    );
    for i in 0..7 {
        assert_eq!(m.data.cmd_jnt_pos[i], q[i] as f32);
        assert_eq!(m.data.cmd_jnt_pos_fri_offset[i], 0.0);
    }
}

#[test]
fn guarded_descent_onto_the_table_builds_force_and_stops() {
    let cfg = Config::default();
    let table = TablePlane::from_config(&cfg);
    let mut k = krc_with(&cfg, vec![Box::new(table.clone())]);
    let mut s = FakeServo::new(KrlConvention::Stanford);
    enter_cmd(&mut k, &mut s);
    let arm = cfg.arm();
    let n = table.normal();
    let mut q = k.q_cmd();
    let start_h = table.height_of(&arm.fk_tool(&q).translation.vector);
    assert!(start_h > 0.05, "start {start_h} m above the table");
    // descend along −n at 0.05 m/s by resolved-rate (damped least squares) until Fz > 10 N
    let v = 0.05;
    let mut stopped_at = None;
    for _ in 0..20000 {
        let msr = k.msr();
        let f = Vector3::new(
            msr.data.est_ext_tcp_ft[0] as f64,
            msr.data.est_ext_tcp_ft[1] as f64,
            msr.data.est_ext_tcp_ft[2] as f64,
        );
        if f.dot(&n) > 10.0 {
            stopped_at = Some(table.height_of(&arm.fk_tool(&k.q()).translation.vector));
            break;
        }
        let j = arm.jacobian_tool(&q);
        let jv = j.fixed_rows::<3>(0).into_owned();
        let dx = -n * v * T;
        let jjt = jv * jv.transpose() + nalgebra::Matrix3::identity() * 1e-6;
        let dq = jv.transpose() * jjt.try_inverse().unwrap() * dx;
        for i in 0..7 {
            q[i] += dq[i];
        }
        run(&mut k, 1, |m, _| Some(s.answer(m, Some(q))));
        assert_eq!(k.state(), FRI_STATE_CMD);
    }
    let h = stopped_at.expect("contact force reached 10 N");
    assert!(h < 0.0 && h > -0.005, "stopped {h} m from the surface");
    // the joints feel it too
    assert!(k.msr().data.est_ext_jnt_trq.iter().any(|t| t.abs() > 0.5));
}
