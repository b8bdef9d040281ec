//! `[servo]`: the FRI servo's control behaviour.

use serde::{Deserialize, Serialize};

use crate::validate::Checker;

/// The FRI control strategy the servo asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlMode {
    /// Joint impedance (compliant contacts; the default).
    JointImpedance,
    /// Joint position.
    JointPosition,
}

/// The frame in which the KRC reports `estExtTcpFT` (`$STIFFNESS.TASKFRAME` of the KRL program).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WrenchFrame {
    /// Robot base frame (what `robot-sim` sends).
    Base,
    /// Tool (TCP) frame.
    Tool,
}

/// Servo settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServoConfig {
    /// Control strategy.
    pub control_mode: ControlMode,
    /// Joint stiffness in joint impedance mode, Nm/rad.
    pub joint_stiffness_nm_per_rad: f64,
    /// Normalised joint damping in joint impedance mode.
    pub joint_damping: f64,
    /// How far a trajectory's first knot may be from the current command.
    pub start_tolerance_rad: f64,
    /// Deceleration used for smooth stops, as a fraction of the joint acceleration limits.
    pub stop_decel_fraction: f64,
    /// Receive timeout in FRI periods.
    pub recv_timeout_periods: f64,
    /// How far a trajectory's first knot velocity may be from the current commanded velocity.
    pub start_velocity_tolerance_radps: f64,
    /// Deceleration of a force-guard stop, as a fraction of the joint acceleration limits.
    pub guard_decel_fraction: f64,
    /// Ask the KRL program for command mode at start (false: stay in monitor mode and mirror).
    pub request_command_mode: bool,
    /// Commands the helper thread can queue for the RT thread (preallocated SPSC ring).
    pub command_ring_capacity: usize,
    /// Frame of the KRC's estimated external TCP wrench (force guard axes depend on it).
    pub ext_wrench_frame: WrenchFrame,
    /// Contact monitor of every motion: the estimated external TCP force minus the payload's
    /// weight above this stops the motion smoothly (with the guard deceleration) and latches
    /// `COLLISION`, N.
    pub collision_force_n: f64,
    /// ... and an estimated external joint torque (minus the payload's) above this, per joint,
    /// Nm: catches contacts on the links, which the TCP force estimate misreads.
    pub collision_joint_torque_nm: [f64; 7],
    /// Longest lease the servo grants: every `valid_until_robot_time_ns` is capped at the robot
    /// time it arrived plus this, s.
    pub lease_max_s: f64,
}

/// Default `collision_force_n`, N: above the thesis's 15 N guard (so a guarded contact ends as
/// a guard stop, not a collision) with room for a payload mass estimate off by 0.5 kg, and low
/// enough that a stop from the 0.25 m/s TCP limit with the guard deceleration (a few mm against
/// the ~1500 N/m of the joint impedance) stays within 20 % above it.
pub const DEFAULT_COLLISION_FORCE_N: f64 = 25.0;

impl Default for ServoConfig {
    fn default() -> Self {
        Self {
            control_mode: ControlMode::JointImpedance,
            joint_stiffness_nm_per_rad: 1000.0,
            joint_damping: 0.7,
            start_tolerance_rad: 1e-3,
            stop_decel_fraction: 0.5,
            recv_timeout_periods: 1.5,
            start_velocity_tolerance_radps: 0.02,
            guard_decel_fraction: 1.0,
            request_command_mode: true,
            command_ring_capacity: 8,
            ext_wrench_frame: WrenchFrame::Base,
            collision_force_n: DEFAULT_COLLISION_FORCE_N,
            // above the torque a TCP force of 25 N causes anywhere in the LBR4's workspace
            // (levers ≤ 1.05 m for A1/A2, 0.65 m for E1/A3, 0.25 m at the wrist)
            collision_joint_torque_nm: [30.0, 30.0, 20.0, 20.0, 10.0, 8.0, 5.0],
            lease_max_s: 1.0,
        }
    }
}

impl ServoConfig {
    pub(crate) fn validate(&self, c: &mut Checker<'_>) {
        c.range_open_low(
            "joint_stiffness_nm_per_rad",
            self.joint_stiffness_nm_per_rad,
            0.0,
            5000.0,
        );
        c.range("joint_damping", self.joint_damping, 0.0, 1.0);
        c.range_open_low("start_tolerance_rad", self.start_tolerance_rad, 0.0, 0.1);
        c.range_open_low("stop_decel_fraction", self.stop_decel_fraction, 0.0, 1.0);
        c.range("recv_timeout_periods", self.recv_timeout_periods, 1.0, 10.0);
        c.range_open_low(
            "start_velocity_tolerance_radps",
            self.start_velocity_tolerance_radps,
            0.0,
            1.0,
        );
        c.range_open_low("guard_decel_fraction", self.guard_decel_fraction, 0.0, 1.0);
        c.range_int(
            "command_ring_capacity",
            self.command_ring_capacity as i64,
            2,
            64,
        );
        c.range("collision_force_n", self.collision_force_n, 5.0, 150.0);
        c.each_range(
            "collision_joint_torque_nm",
            &self.collision_joint_torque_nm,
            1.0,
            200.0,
        );
        c.range("lease_max_s", self.lease_max_s, 0.05, 5.0);
    }
}

#[cfg(test)]
mod tests {
    use crate::Config;

    #[test]
    fn contact_and_lease_keys_are_range_checked() {
        let c = Config::default();
        assert_eq!(c.servo.collision_force_n, super::DEFAULT_COLLISION_FORCE_N);
        assert_eq!(c.servo.lease_max_s, 1.0);
        for (text, key) in [
            (
                "[servo]\ncollision_force_n = 1.0\n",
                "servo.collision_force_n",
            ),
            ("[servo]\nlease_max_s = 10.0\n", "servo.lease_max_s"),
            (
                "[servo]\ncollision_joint_torque_nm = [30.0, 30.0, 20.0, 20.0, 10.0, 8.0, 0.0]\n",
                "servo.collision_joint_torque_nm",
            ),
        ] {
            let e = Config::from_toml_str(text, "t.toml").unwrap_err();
            assert!(e.to_string().contains(key), "{e}");
        }
    }
}
