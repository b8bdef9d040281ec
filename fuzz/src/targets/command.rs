//! `command_bytes`: the payloads of `robot/motion` and `robot/stop` are untrusted shared memory,
//! so any bit pattern of the `#[repr(C)]` structs may arrive. The input's first bytes are a
//! `StopRequest` image, the rest a prefix of a `MotionCommand` image (the remainder zero), each
//! read with `read_unaligned`.
//!
//! Asserts: no panic in `StopRequest::kind`/`origin_text`, `MotionCommand::kind`/`knots`/
//! `duration_s`, `validate_shape` (at the configured and the shortest period the servo accepts)
//! and `check_start`; a shape that validates really is what the checks promise (a known kind
//! with knots, a non-zero id, 2..=MAX_KNOTS finite knots starting at t = 0 and strictly
//! increasing, a valid guard) and starts cleanly from its own first knot.

use crate::input::{Input, from_bytes};
use shared_types::kinematics::Lbr4;
use shared_types::motion::{MAX_KNOTS, MotionCommand, MotionKind};
use shared_types::stop::StopRequest;
use shared_types::trajectory::{
    MIN_KNOT_INTERVAL_S, StartState, TrajectoryLimits, check_start, validate_guard, validate_shape,
};

/// Runs one input.
pub fn run(data: &[u8]) {
    let mut inp = Input::new(data);
    // SAFETY: StopRequest is #[repr(C)] of u64/u32 fields, an explicit padding field and a
    // byte array: every bit pattern is a value.
    let stop: StopRequest = unsafe { from_bytes(inp.take(std::mem::size_of::<StopRequest>())) };
    let _ = stop.kind();
    let _ = stop.origin_text();

    let period_choice = inp.u8();
    let rest = inp.take(inp.remaining());
    // SAFETY: MotionCommand is #[repr(C)] of u32/u64/f64 fields, arrays of them and explicit
    // padding fields: every bit pattern is a value.
    let cmd: MotionCommand = unsafe { from_bytes(rest) };
    let kind = cmd.kind();
    assert!(cmd.knots().len() <= MAX_KNOTS);
    let _ = cmd.duration_s();

    let limits = TrajectoryLimits::lbr4_default();
    let kin = Lbr4::default();
    // the configured default, and the shortest period the servo takes from an MSR
    let period = if period_choice & 1 == 0 {
        0.002
    } else {
        0.0005
    };
    let verdict = validate_shape(&cmd, &limits, &kin, period);
    let start = StartState::at_rest(cmd.knots().first().map_or([0.0; 7], |k| k.q_rad));
    let started = check_start(&cmd, &start, &limits);
    let Ok(info) = verdict else { return };

    assert!(matches!(
        kind,
        Ok(MotionKind::Trajectory | MotionKind::Append { .. })
    ));
    assert_ne!(cmd.id, 0);
    let k = cmd.knots();
    assert!((2..=MAX_KNOTS).contains(&k.len()) && cmd.n_knots as usize == k.len());
    assert_eq!(k[0].t_s, 0.0);
    for w in k.windows(2) {
        assert!(w[1].t_s - w[0].t_s >= MIN_KNOT_INTERVAL_S);
    }
    for knot in k {
        assert!(
            knot.q_rad
                .iter()
                .chain(&knot.qd_radps)
                .all(|v| v.is_finite())
        );
    }
    assert!(validate_guard(&cmd).is_ok());
    assert_eq!(info.duration_s, cmd.duration_s());
    assert!(info.max_tcp_speed_mps.is_finite());
    if k[0]
        .qd_radps
        .iter()
        .all(|v| v.abs() <= limits.start_velocity_tolerance_radps)
    {
        assert!(
            started.is_ok(),
            "a valid shape does not start at its own first knot"
        );
    }
}
