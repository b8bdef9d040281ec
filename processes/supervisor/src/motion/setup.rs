//! The motion side of a cell from its configuration: the task planner (IK margins, the global
//! configuration of the start pose, the servo's limits, the cell's collision model), the
//! sequence geometry (table, tray, start and handover poses, approach heights) and the start
//! camera's view. One place, used by the application and by the harness's benchmarks and
//! showcase.

use nalgebra::{Isometry3, Point3};
use rt_config::Config;
use shared_types::kinematics::Lbr4;
use shared_types::trajectory::TrajectoryLimits;

use super::collision::CellModel;
use super::ik::{ArmIk, GlobalConfig, IkMargins};
use super::plan::{Planner, PlannerSettings};
use super::sequence::SequenceGeometry;

/// The planner settings of a config (`accel` overrides the TCP acceleration limit).
pub fn settings(cfg: &Config, accel: Option<f64>) -> PlannerSettings {
    let m = &cfg.motion;
    PlannerSettings {
        tcp_speed_mps: cfg.limits.tcp_speed_max_mps,
        tcp_accel_mps2: accel.unwrap_or(cfg.limits.tcp_accel_max_mps2),
        speed_fraction: m.speed_fraction,
        joint_fraction: m.joint_fraction,
        grid_step_m: m.grid_step_m,
        rho_m: m.rotation_length_m,
        period_s: cfg.fri.period_s,
        psi_margin_cap_rad: m.psi_margin_cap_rad,
    }
}

/// The servo's trajectory limits from the config.
pub fn trajectory_limits(cfg: &Config) -> TrajectoryLimits {
    let mut l = TrajectoryLimits::lbr4_default();
    l.position_margin_rad = cfg.limits.joint_margin_rad;
    l.qd_max_radps = cfg.limits.qd_max_radps;
    l.qdd_max_radps2 = cfg.limits.qdd_max_radps2;
    l.tcp_speed_max_mps = cfg.limits.tcp_speed_max_mps;
    l
}

/// Builds the task planner for a config.
pub fn planner(cfg: &Config, accel: Option<f64>) -> Planner {
    let arm = Lbr4::new(cfg.cell.t_flange_tool.isometry());
    let margins = IkMargins {
        joint_limit_rad: cfg.limits.joint_margin_rad + cfg.motion.ik_joint_margin_rad,
        singular_rad: cfg.motion.ik_singular_margin_rad,
        shoulder_axis_m: 1e-3,
    };
    let g = &cfg.gripper;
    Planner {
        ik: ArmIk::with_margins(arm, margins),
        gc: GlobalConfig::of(&cfg.cell.start_q_rad),
        settings: settings(cfg, accel),
        limits: trajectory_limits(cfg),
        cell: CellModel::from_config(
            &cfg.cell,
            g.finger_length_m,
            0.5 * g.opening_max_m + g.finger_thickness_m,
        ),
    }
}

/// The sequence geometry of a config.
pub fn geometry(cfg: &Config, arm: &Lbr4) -> SequenceGeometry {
    let m = &cfg.motion;
    SequenceGeometry {
        table: cfg.cell.table.t_base_table.isometry(),
        tray: cfg.cell.tray.t_base_tray.isometry(),
        start: arm.fk_tool(&cfg.cell.start_q_rad),
        handover: cfg.cell.t_base_handover.isometry(),
        travel_height_m: cfg.cell.tray.travel_height_m,
        blend_m: m.blend_m,
        pre_approach_m: m.pre_approach_m,
        guarded_clearance_m: m.guarded_clearance_m,
        overtravel_m: m.guarded_overtravel_m,
        guarded_speed_mps: m.guarded_speed_mps,
        guard_force_n: m.guard_force_n,
        finger_thickness_m: cfg.gripper.finger_thickness_m,
        jaw_clearance_m: 0.01,
    }
}

/// The start camera as a pinhole (distortion is covered by the margin).
#[derive(Debug, Clone, Copy)]
pub struct StartView {
    /// Camera pose in the base frame (OpenCV axes: z along the view).
    pub t_base_camera: Isometry3<f64>,
    /// Focal lengths and principal point, px.
    pub fx: f64,
    /// Focal length y, px.
    pub fy: f64,
    /// Principal point x, px.
    pub cx: f64,
    /// Principal point y, px.
    pub cy: f64,
    /// Image size, px.
    pub width: f64,
    /// Image height, px.
    pub height: f64,
    /// Every corner of the object must be this far inside the image, px.
    pub margin_px: f64,
}

impl StartView {
    /// Whether a base-frame point projects inside the image with the margin.
    pub fn sees(&self, p: &Point3<f64>) -> bool {
        let c = self.t_base_camera.inverse_transform_point(p);
        if c.z <= 1e-6 {
            return false;
        }
        let u = self.fx * c.x / c.z + self.cx;
        let v = self.fy * c.y / c.z + self.cy;
        let m = self.margin_px;
        u >= m && u <= self.width - m && v >= m && v <= self.height - m
    }
}

/// Keeps the benchmark block this far inside the start image (the thesis's grasps degraded at
/// the image border).
const LAYOUT_VIEW_MARGIN_PX: f64 = 40.0;

/// The start camera of a config as the benchmark's layout search sees it.
pub fn start_view(cfg: &Config, arm: &Lbr4) -> StartView {
    let c = &cfg.camera;
    StartView {
        t_base_camera: arm.fk_flange(&cfg.cell.start_q_rad) * c.t_flange_camera.isometry(),
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
        width: f64::from(c.width),
        height: f64::from(c.height),
        margin_px: LAYOUT_VIEW_MARGIN_PX,
    }
}
