//! The servo's input check: every MSR field the servo uses must be finite and in range before the
//! cycle takes a decision from it (DESIGN.md §5: everything the servo receives is untrusted). A
//! violation names the first bad field ([`msr_field`] code); the cycle then keeps the last good
//! measurement, changes no mode and stops a running motion smoothly (`fault::BAD_MSR`).
//!
//! Runs on the RT thread: no allocation, a few hundred comparisons.

use shared_types::fri::{FRI_QUALITY_PERFECT, FRI_STATE_CMD, Msr};
use shared_types::kinematics::{JOINTS, Q_MAX_RAD, Q_MIN_RAD, TAU_MAX_NM};
use shared_types::state::msr_field;

/// The commanded period may differ from `fri.period_s` by this fraction.
pub const PERIOD_TOLERANCE: f64 = 0.10;
/// Joint positions may lie this far outside the hardware limits (encoder offsets, the KRC's own
/// overshoot), rad.
pub const JOINT_TOLERANCE_RAD: f64 = 0.1;
/// Torques may reach this multiple of the joint's torque limit (peaks of a hard contact).
pub const TORQUE_FACTOR: f64 = 2.0;
/// Largest plausible external TCP force component, N (the LBR4 pushes a few hundred).
pub const TCP_FORCE_MAX_N: f64 = 1000.0;
/// Largest plausible external TCP moment component, Nm.
pub const TCP_MOMENT_MAX_NM: f64 = 300.0;
/// Largest plausible Jacobian entry (m/rad on the linear rows, 1 on the angular rows).
pub const JACOBIAN_MAX: f64 = 5.0;
/// Largest plausible TCP distance from the base, m (reach 1.2 m with a tool).
pub const REACH_MAX_M: f64 = 2.5;
/// Tolerance of the rotation part of msrCartPos: |RᵀR − I| per entry (f32 data).
pub const ROTATION_TOLERANCE: f64 = 0.02;

/// What the check compares against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputLimits {
    /// The configured FRI period, s.
    pub period_s: f64,
}

fn finite_within(v: &[f32], bound: f64) -> bool {
    v.iter()
        .all(|x| x.is_finite() && (*x as f64).abs() <= bound)
}

fn joints_within_limits(q: impl Fn(usize) -> f64) -> bool {
    (0..JOINTS).all(|j| {
        let v = q(j);
        v.is_finite()
            && v >= Q_MIN_RAD[j] - JOINT_TOLERANCE_RAD
            && v <= Q_MAX_RAD[j] + JOINT_TOLERANCE_RAD
    })
}

fn torques_within_limits(t: &[f32; JOINTS]) -> bool {
    (0..JOINTS).all(|j| t[j].is_finite() && (t[j] as f64).abs() <= TORQUE_FACTOR * TAU_MAX_NM[j])
}

fn frame_ok(m: &[f32; 12]) -> bool {
    if !m.iter().all(|v| v.is_finite()) {
        return false;
    }
    let r = |i: usize, k: usize| m[i * 4 + k] as f64;
    for a in 0..3 {
        for b in 0..3 {
            let dot: f64 = (0..3).map(|i| r(i, a) * r(i, b)).sum();
            let want = if a == b { 1.0 } else { 0.0 };
            if (dot - want).abs() > ROTATION_TOLERANCE {
                return false;
            }
        }
    }
    let p = [m[3] as f64, m[7] as f64, m[11] as f64];
    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() <= REACH_MAX_M
}

/// The MSR's period (`desiredCmdSampleTime`, s) when it matches `period_s` within
/// [`PERIOD_TOLERANCE`].
pub fn period_of(msr: &Msr, period_s: f64) -> Option<f64> {
    let p = msr.intf.desired_cmd_sample_time as f64;
    (p.is_finite() && (p - period_s).abs() <= PERIOD_TOLERANCE * period_s).then_some(p)
}

/// Checks every MSR field the servo uses; `Err` carries the [`msr_field`] code of the first
/// one that is non-finite or out of range.
pub fn check_msr(msr: &Msr, lim: &InputLimits) -> Result<(), u32> {
    let i = &msr.intf;
    let d = &msr.data;
    if period_of(msr, lim.period_s).is_none() {
        return Err(msr_field::CMD_SAMPLE_TIME);
    }
    if i.state > FRI_STATE_CMD {
        return Err(msr_field::STATE);
    }
    if i.quality > FRI_QUALITY_PERFECT {
        return Err(msr_field::QUALITY);
    }
    if !i.timestamp.is_finite() {
        return Err(msr_field::TIMESTAMP);
    }
    if !joints_within_limits(|j| d.msr_jnt_pos[j] as f64) {
        return Err(msr_field::MSR_JNT_POS);
    }
    if !joints_within_limits(|j| d.cmd_jnt_pos[j] as f64 + d.cmd_jnt_pos_fri_offset[j] as f64) {
        return Err(msr_field::CMD_JNT_POS);
    }
    if !frame_ok(&d.msr_cart_pos) {
        return Err(msr_field::MSR_CART_POS);
    }
    if !torques_within_limits(&d.msr_jnt_trq) {
        return Err(msr_field::MSR_JNT_TRQ);
    }
    if !torques_within_limits(&d.est_ext_jnt_trq) {
        return Err(msr_field::EST_EXT_JNT_TRQ);
    }
    if !finite_within(&d.est_ext_tcp_ft[..3], TCP_FORCE_MAX_N)
        || !finite_within(&d.est_ext_tcp_ft[3..], TCP_MOMENT_MAX_NM)
    {
        return Err(msr_field::EST_EXT_TCP_FT);
    }
    if !finite_within(&d.jacobian, JACOBIAN_MAX) {
        return Err(msr_field::JACOBIAN);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::kinematics::{Lbr4, THESIS_START_Q_RAD};

    fn good() -> Msr {
        let mut m = Msr::default();
        m.intf.desired_cmd_sample_time = 0.002;
        m.intf.state = FRI_STATE_CMD;
        m.intf.quality = FRI_QUALITY_PERFECT;
        let kin = Lbr4::default();
        let q = THESIS_START_Q_RAD;
        m.data.msr_jnt_pos = q.map(|v| v as f32);
        m.data.cmd_jnt_pos = m.data.msr_jnt_pos;
        let h = kin.fk_tool(&q).to_homogeneous();
        for r in 0..3 {
            for c in 0..4 {
                m.data.msr_cart_pos[r * 4 + c] = h[(r, c)] as f32;
            }
        }
        let jac = kin.jacobian_tool(&q);
        for r in 0..6 {
            for c in 0..JOINTS {
                m.data.jacobian[r * JOINTS + c] = jac[(r, c)] as f32;
            }
        }
        m
    }

    const LIM: InputLimits = InputLimits { period_s: 0.002 };

    #[test]
    fn a_plausible_msr_passes() {
        assert_eq!(check_msr(&good(), &LIM), Ok(()));
        assert_eq!(period_of(&good(), 0.002), Some(0.002f32 as f64));
    }

    #[test]
    fn each_used_field_is_checked_finite_and_in_range() {
        type Edit = fn(&mut Msr);
        let cases: [(Edit, u32); 16] = [
            (
                |m| m.intf.desired_cmd_sample_time = 0.0023,
                msr_field::CMD_SAMPLE_TIME,
            ),
            (
                |m| m.intf.desired_cmd_sample_time = 0.0017,
                msr_field::CMD_SAMPLE_TIME,
            ),
            (
                |m| m.intf.desired_cmd_sample_time = f32::NAN,
                msr_field::CMD_SAMPLE_TIME,
            ),
            (|m| m.intf.state = 7, msr_field::STATE),
            (|m| m.intf.quality = 4, msr_field::QUALITY),
            (|m| m.intf.timestamp = f32::INFINITY, msr_field::TIMESTAMP),
            (|m| m.data.msr_jnt_pos[3] = f32::NAN, msr_field::MSR_JNT_POS),
            (|m| m.data.msr_jnt_pos[1] = 2.3, msr_field::MSR_JNT_POS),
            (
                |m| m.data.cmd_jnt_pos_fri_offset[0] = f32::NAN,
                msr_field::CMD_JNT_POS,
            ),
            (|m| m.data.msr_cart_pos[5] = 3.0, msr_field::MSR_CART_POS),
            (
                |m| m.data.msr_cart_pos[11] = f32::NAN,
                msr_field::MSR_CART_POS,
            ),
            (|m| m.data.msr_jnt_trq[6] = 1e9, msr_field::MSR_JNT_TRQ),
            (
                |m| m.data.est_ext_jnt_trq[2] = f32::NAN,
                msr_field::EST_EXT_JNT_TRQ,
            ),
            (
                |m| m.data.est_ext_tcp_ft[2] = f32::NAN,
                msr_field::EST_EXT_TCP_FT,
            ),
            (
                |m| m.data.est_ext_tcp_ft[4] = 1e6,
                msr_field::EST_EXT_TCP_FT,
            ),
            (
                |m| m.data.jacobian[17] = f32::NEG_INFINITY,
                msr_field::JACOBIAN,
            ),
        ];
        for (i, (edit, want)) in cases.iter().enumerate() {
            let mut m = good();
            edit(&mut m);
            assert_eq!(
                check_msr(&m, &LIM),
                Err(*want),
                "case {i}: {}",
                msr_field::name(*want)
            );
        }
        // ±10 % is fine
        let mut m = good();
        m.intf.desired_cmd_sample_time = 0.00215;
        assert_eq!(check_msr(&m, &LIM), Ok(()));
    }
}
