//! `config_toml`: configuration text into `Config::from_toml_str` (the loader every process
//! runs on `config/tidyarm.toml` and the harness on the cell configs it writes).
//!
//! Asserts: no panic; an accepted config has no `issues()`; the servo parameters it yields are
//! usable (every joint's range inside the margin is non-empty, velocity and stop deceleration
//! limits finite and positive, the period inside the schema's range), so the servo's final
//! filter cannot be handed an empty clamp range; the arm model's forward kinematics of the start
//! pose is finite; the config written back with `toml::to_string` loads again to the same text.

use fri_servo::core::ServoParams;
use rt_config::Config;
use shared_types::kinematics::{JOINTS, THESIS_START_Q_RAD};

/// Runs one input.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(cfg) = Config::from_toml_str(text, "fuzz.toml") else {
        return;
    };
    let issues = cfg.issues();
    assert!(issues.is_empty(), "accepted with issues: {issues:?}");

    let p = ServoParams::from_config(&cfg);
    let l = &p.limits;
    for j in 0..JOINTS {
        let lo = l.q_min_rad[j] + l.position_margin_rad;
        let hi = l.q_max_rad[j] - l.position_margin_rad;
        assert!(
            lo < hi,
            "joint {j}: empty range [{lo}, {hi}] inside the margin"
        );
        assert!(l.qd_max_radps[j].is_finite() && l.qd_max_radps[j] > 0.0);
        assert!(p.stop_decel_radps2[j].is_finite() && p.stop_decel_radps2[j] > 0.0);
        assert!(p.guard_decel_radps2[j].is_finite() && p.guard_decel_radps2[j] > 0.0);
    }
    assert!((0.001..=0.1).contains(&p.default_period_s));
    assert!(l.tcp_speed_max_mps.is_finite() && l.tcp_speed_max_mps > 0.0);
    let t = p.kin.fk_tool(&THESIS_START_Q_RAD).to_homogeneous();
    assert!(t.iter().all(|v| v.is_finite()), "tool transform not finite");

    let written = toml::to_string(&cfg).expect("an accepted config serialises");
    let again = Config::from_toml_str(&written, "fuzz-written.toml")
        .unwrap_or_else(|e| panic!("the written config does not load: {e}\n{written}"));
    let rewritten = toml::to_string(&again).expect("serialises");
    assert_eq!(
        written, rewritten,
        "the config changed when written and read back"
    );
}
