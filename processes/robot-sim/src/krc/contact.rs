//! External forces on the simulated arm: the [`ExternalForces`] trait through which contacts
//! (the table plane and intruders here; fingers, objects and the tray in `crate::cell`) push on
//! the robot, the table-plane contact of `cell.table`, and [`Intruder`]s: spheres in the arm's way
//! (`[sim.contacts]`: fixed obstacles, an obstacle that appears on a transfer, the person's hand
//! reaching into the handover approach) with a spring–damper on the tool.
//!
//! Every contact returns the wrench the environment applies **on the robot**, in base
//! coordinates, at a point of application. The controller sums them, maps them to joint torques
//! through the tool Jacobian (τ = Jᵀ·[F; M_tcp]) and reports the sum at the TCP in
//! `estExtTcpFT` (base frame, `[Fx, Fy, Fz, Tz, Ty, Tx]`) and per joint in `estExtJntTrq`.

use nalgebra::{Isometry3, Vector3};

/// What a contact model sees of the arm at one dynamics substep.
#[derive(Debug, Clone, Copy)]
pub struct ContactState<'a> {
    /// Robot time, s.
    pub robot_time_s: f64,
    /// Measured joints, rad.
    pub q_rad: &'a [f64; 7],
    /// Joint velocities, rad/s.
    pub qd_radps: &'a [f64; 7],
    /// Tool (TCP) pose in base coordinates.
    pub t_base_tool: &'a Isometry3<f64>,
    /// Flange pose in base coordinates.
    pub t_base_flange: &'a Isometry3<f64>,
    /// Linear TCP velocity in base coordinates, m/s.
    pub tcp_vel_mps: Vector3<f64>,
    /// Angular velocity of the tool in base coordinates, rad/s.
    pub tool_angvel_radps: Vector3<f64>,
}

/// A wrench on the robot (base coordinates) applied at a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AppliedWrench {
    /// Force on the robot, N (base frame).
    pub force_n: Vector3<f64>,
    /// Pure moment on the robot, N·m (base frame), in addition to the force's moment.
    pub torque_nm: Vector3<f64>,
    /// Point of application, base frame, m.
    pub point_base_m: Vector3<f64>,
}

impl AppliedWrench {
    /// A pure force at a point.
    pub fn force_at(force_n: Vector3<f64>, point_base_m: Vector3<f64>) -> Self {
        Self {
            force_n,
            torque_nm: Vector3::zeros(),
            point_base_m,
        }
    }

    /// The moment of this wrench about `p` (base frame).
    pub fn moment_about(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.torque_nm + (self.point_base_m - p).cross(&self.force_n)
    }
}

/// A source of external forces on the arm, evaluated on the controller thread at every dynamics
/// substep. Implementations must be quick and must not block (no I/O, no waiting on locks held
/// by slow threads: use `try_lock` or atomics to read state shared with a worker).
pub trait ExternalForces: Send {
    /// Name for logs and stats.
    fn name(&self) -> &str;
    /// Appends the wrenches this source applies now (usually zero or one).
    fn wrenches(&mut self, s: &ContactState<'_>, out: &mut dyn FnMut(AppliedWrench));
    /// What it did, for the run statistics (`contacts` of `--stats-out`), if anything to say.
    fn report(&self) -> Option<serde_json::Value> {
        None
    }
}

/// The pickup table as a one-sided plane with a penalty contact at the TCP and the flange
/// origin: k·depth + c·(approach speed), along the table normal, no friction. Points outside the
/// table's extent (`cell.table.extent_m`) do not touch.
#[derive(Debug, Clone)]
pub struct TablePlane {
    t_base_table: Isometry3<f64>,
    extent_m: [f64; 4],
    stiffness_n_per_m: f64,
    damping_n_s_per_m: f64,
}

impl TablePlane {
    /// A table at `t_base_table` (z up, surface at z = 0) with extent `[x_min, x_max, y_min, y_max]`.
    pub fn new(
        t_base_table: Isometry3<f64>,
        extent_m: [f64; 4],
        stiffness_n_per_m: f64,
        damping_n_s_per_m: f64,
    ) -> Self {
        Self {
            t_base_table,
            extent_m,
            stiffness_n_per_m,
            damping_n_s_per_m,
        }
    }

    /// From the cell and simulator configuration.
    pub fn from_config(cfg: &rt_config::Config) -> Self {
        Self::new(
            cfg.true_t_base_table(),
            cfg.cell.table.extent_m,
            cfg.sim.krc.table_stiffness_n_per_m,
            cfg.sim.krc.table_damping_n_s_per_m,
        )
    }

    /// Table normal in base coordinates.
    pub fn normal(&self) -> Vector3<f64> {
        self.t_base_table.rotation * Vector3::z()
    }

    /// Height of a base point above the table surface (negative = below).
    pub fn height_of(&self, p_base: &Vector3<f64>) -> f64 {
        let local = self.t_base_table.inverse_transform_point(&(*p_base).into());
        local.z
    }

    fn inside(&self, p_base: &Vector3<f64>) -> bool {
        let l = self.t_base_table.inverse_transform_point(&(*p_base).into());
        let [x0, x1, y0, y1] = self.extent_m;
        l.x >= x0 && l.x <= x1 && l.y >= y0 && l.y <= y1
    }

    fn point_force(&self, p: &Vector3<f64>, v: &Vector3<f64>) -> Option<AppliedWrench> {
        let h = self.height_of(p);
        if h >= 0.0 || !self.inside(p) {
            return None;
        }
        let n = self.normal();
        let approach = -v.dot(&n); // > 0 while moving into the table
        let f = (self.stiffness_n_per_m * (-h) + self.damping_n_s_per_m * approach).max(0.0);
        Some(AppliedWrench::force_at(n * f, *p))
    }
}

impl ExternalForces for TablePlane {
    fn name(&self) -> &str {
        "table"
    }

    fn wrenches(&mut self, s: &ContactState<'_>, out: &mut dyn FnMut(AppliedWrench)) {
        let tcp = s.t_base_tool.translation.vector;
        if let Some(w) = self.point_force(&tcp, &s.tcp_vel_mps) {
            out(w);
        }
        let fl = s.t_base_flange.translation.vector;
        if (fl - tcp).norm() > 1e-6 {
            let v_fl = s.tcp_vel_mps + s.tool_angvel_radps.cross(&(fl - tcp));
            if let Some(w) = self.point_force(&fl, &v_fl) {
                out(w);
            }
        }
    }
}

/// When an [`Intruder`] enters the arm's way.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Appears {
    /// Always there, at this centre (base frame).
    Fixed(Vector3<f64>),
    /// Ahead of the tool, the first time the TCP moves faster than this (a transfer), m/s.
    OnTransfer { min_speed_mps: f64 },
    /// Ahead of the tool, the first time the person reaches for the approaching robot
    /// ([`crate::person::reaches_into_approach`]).
    AtHandover {
        /// The handover pose's position (base frame).
        handover_m: Vector3<f64>,
        /// Reach radius around it, m.
        reach_m: f64,
        /// Approach speed towards it, m/s.
        min_speed_mps: f64,
    },
}

/// A sphere in the arm's way: it pushes on the nearest point of the tool (the flange → TCP
/// segment) with `k·depth + c·(approach speed)` along the contact normal, never pulling. One that
/// appears ahead of the tool does so once, `ahead_m` in front of the TCP along its velocity, and
/// is gone `hold_s` later (cleared by the person or the operator).
#[derive(Debug, Clone)]
pub struct Intruder {
    name: &'static str,
    appears: Appears,
    radius_m: f64,
    ahead_m: f64,
    stiffness_n_per_m: f64,
    damping_n_s_per_m: f64,
    hold_s: f64,
    center: Option<Vector3<f64>>,
    placed_at_s: Option<f64>,
    gone: bool,
    peak_force_n: f64,
    first_contact_s: Option<f64>,
    peak_at_s: Option<f64>,
    /// Appears only after SIGUSR1 (`[sim.contacts] at_signal`).
    after_signal: bool,
}

impl Intruder {
    /// An intruder named `name` (for stats and logs).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        name: &'static str,
        appears: Appears,
        radius_m: f64,
        ahead_m: f64,
        stiffness_n_per_m: f64,
        damping_n_s_per_m: f64,
        hold_s: f64,
    ) -> Self {
        let center = match appears {
            Appears::Fixed(c) => Some(c),
            _ => None,
        };
        Self {
            name,
            appears,
            radius_m,
            ahead_m,
            stiffness_n_per_m,
            damping_n_s_per_m,
            hold_s,
            center,
            placed_at_s: None,
            gone: false,
            peak_force_n: 0.0,
            first_contact_s: None,
            peak_at_s: None,
            after_signal: false,
        }
    }

    /// Waits for SIGUSR1 before it appears.
    pub fn after_signal(mut self, yes: bool) -> Self {
        self.after_signal = yes;
        self
    }

    /// The intruders `[sim.contacts]` asks for.
    pub fn from_config(cfg: &rt_config::Config) -> Vec<Intruder> {
        let c = &cfg.sim.contacts;
        let mut v: Vec<Intruder> = c
            .obstacles
            .iter()
            .map(|o| {
                Intruder::new(
                    "obstacle",
                    Appears::Fixed(Vector3::from(o.center_base_m)),
                    o.radius_m,
                    0.0,
                    c.obstacle_stiffness_n_per_m,
                    c.obstacle_damping_n_s_per_m,
                    f64::INFINITY,
                )
            })
            .collect();
        if c.obstacle_on_transfer {
            v.push(
                Intruder::new(
                    "obstacle_on_transfer",
                    Appears::OnTransfer {
                        min_speed_mps: c.transfer_speed_mps,
                    },
                    c.obstacle_radius_m,
                    c.obstacle_ahead_m,
                    c.obstacle_stiffness_n_per_m,
                    c.obstacle_damping_n_s_per_m,
                    c.hold_s,
                )
                .after_signal(c.at_signal),
            );
        }
        if c.hand_at_handover {
            v.push(
                Intruder::new(
                    "hand_at_handover",
                    Appears::AtHandover {
                        handover_m: cfg.cell.t_base_handover.isometry().translation.vector,
                        reach_m: c.hand_reach_m,
                        min_speed_mps: c.approach_speed_mps,
                    },
                    c.hand_radius_m,
                    c.hand_ahead_m,
                    c.hand_stiffness_n_per_m,
                    c.hand_damping_n_s_per_m,
                    c.hold_s,
                )
                .after_signal(c.at_signal),
            );
        }
        v
    }

    /// The largest force it applied so far, N.
    pub fn peak_force_n(&self) -> f64 {
        self.peak_force_n
    }

    /// Where it is now (base frame).
    pub fn center(&self) -> Option<Vector3<f64>> {
        self.center
    }

    fn maybe_appear(&mut self, s: &ContactState<'_>) {
        if self.center.is_some() || self.gone || (self.after_signal && !super::arming_signal_seen())
        {
            return;
        }
        let tcp = s.t_base_tool.translation.vector;
        let v = s.tcp_vel_mps;
        let now = match self.appears {
            Appears::Fixed(_) => false,
            Appears::OnTransfer { min_speed_mps } => v.norm() > min_speed_mps,
            Appears::AtHandover {
                handover_m,
                reach_m,
                min_speed_mps,
            } => {
                crate::person::reaches_into_approach(&tcp, &v, &handover_m, reach_m, min_speed_mps)
            }
        };
        if now {
            let dir = v / v.norm();
            let c = tcp + dir * (self.ahead_m + self.radius_m);
            self.center = Some(c);
            self.placed_at_s = Some(s.robot_time_s);
            eprintln!(
                "robot-sim: {} appears at [{:.3}, {:.3}, {:.3}] m (base), {:.3} m ahead of the tool moving at {:.3} m/s",
                self.name,
                c.x,
                c.y,
                c.z,
                self.ahead_m,
                v.norm()
            );
        }
    }
}

/// The point of segment a–b nearest to `p`.
fn nearest_on_segment(a: &Vector3<f64>, b: &Vector3<f64>, p: &Vector3<f64>) -> Vector3<f64> {
    let ab = b - a;
    let l2 = ab.norm_squared();
    if l2 < 1e-18 {
        return *a;
    }
    let t = ((p - a).dot(&ab) / l2).clamp(0.0, 1.0);
    a + ab * t
}

impl ExternalForces for Intruder {
    fn name(&self) -> &str {
        self.name
    }

    fn wrenches(&mut self, s: &ContactState<'_>, out: &mut dyn FnMut(AppliedWrench)) {
        self.maybe_appear(s);
        if let Some(t0) = self.placed_at_s
            && s.robot_time_s - t0 > self.hold_s
            && self.center.is_some()
        {
            self.center = None;
            self.gone = true;
            eprintln!("robot-sim: {} cleared", self.name);
        }
        let Some(c) = self.center else { return };
        let tcp = s.t_base_tool.translation.vector;
        let fl = s.t_base_flange.translation.vector;
        let p = nearest_on_segment(&fl, &tcp, &c);
        let d = (p - c).norm();
        let depth = self.radius_m - d;
        if depth <= 0.0 || d < 1e-9 {
            return;
        }
        let n = (p - c) / d; // out of the sphere, onto the tool
        let v_p = s.tcp_vel_mps + s.tool_angvel_radps.cross(&(p - tcp));
        let approach = -v_p.dot(&n);
        let f = (self.stiffness_n_per_m * depth + self.damping_n_s_per_m * approach).max(0.0);
        if f > 0.0 {
            self.first_contact_s.get_or_insert(s.robot_time_s);
            if f > self.peak_force_n {
                self.peak_force_n = f;
                self.peak_at_s = Some(s.robot_time_s);
            }
            out(AppliedWrench::force_at(n * f, p));
        }
    }

    fn report(&self) -> Option<serde_json::Value> {
        Some(serde_json::json!({
            "name": self.name,
            "appeared_at_s": self.placed_at_s,
            "center_base_m": self.center.map(|c| [c.x, c.y, c.z]),
            "radius_m": self.radius_m,
            "stiffness_n_per_m": self.stiffness_n_per_m,
            "first_contact_s": self.first_contact_s,
            "peak_force_n": self.peak_force_n,
            "peak_at_s": self.peak_at_s,
            "cleared": self.gone,
        }))
    }
}

/// `robot-sim run` options that put things in the arm's way (they set `[sim.contacts]`).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ContactArgs {
    /// An obstacle appears ahead of the tool on the first transfer
    /// (`sim.contacts.obstacle_on_transfer`).
    #[arg(long)]
    pub obstacle_on_transfer: bool,
    /// The person's hand reaches into the handover approach (`sim.contacts.hand_at_handover`).
    #[arg(long)]
    pub hand_at_handover: bool,
    /// A fixed sphere obstacle `X,Y,Z,R` (base frame, m); repeatable.
    #[arg(long, value_parser = parse_sphere)]
    pub obstacle: Vec<rt_config::SphereObstacle>,
}

impl ContactArgs {
    /// Applies the options to the configuration's `[sim.contacts]`.
    pub fn apply(&self, c: &mut rt_config::ContactsConfig) {
        c.obstacle_on_transfer |= self.obstacle_on_transfer;
        c.hand_at_handover |= self.hand_at_handover;
        c.obstacles.extend(self.obstacle.iter().cloned());
    }
}

/// Parses `X,Y,Z,R`.
pub fn parse_sphere(s: &str) -> Result<rt_config::SphereObstacle, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("unable to parse obstacle {s:?} since {e}; expected X,Y,Z,R in m"))?;
    match v.as_slice() {
        [x, y, z, r] if v.iter().all(|a| a.is_finite()) && *r > 0.0 => {
            Ok(rt_config::SphereObstacle {
                center_base_m: [*x, *y, *z],
                radius_m: *r,
            })
        }
        _ => Err(format!(
            "unable to use obstacle {s:?} since it is not X,Y,Z,R with a radius > 0 (m)"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    fn state_at<'a>(
        tool: &'a Isometry3<f64>,
        q: &'a [f64; 7],
        v: Vector3<f64>,
    ) -> ContactState<'a> {
        ContactState {
            robot_time_s: 0.0,
            q_rad: q,
            qd_radps: q,
            t_base_tool: tool,
            t_base_flange: tool,
            tcp_vel_mps: v,
            tool_angvel_radps: Vector3::zeros(),
        }
    }

    #[test]
    fn table_pushes_up_only_below_surface_and_inside_extent() {
        let table = Isometry3::from_parts(Translation3::new(0.5, 0.0, 0.1), Default::default());
        let mut t = TablePlane::new(table, [-0.3, 0.3, -0.3, 0.3], 10000.0, 0.0);
        let q = [0.0; 7];
        let mut got = Vec::new();
        let above = Isometry3::translation(0.5, 0.0, 0.11);
        t.wrenches(&state_at(&above, &q, Vector3::zeros()), &mut |w| {
            got.push(w)
        });
        assert!(got.is_empty());
        let below = Isometry3::translation(0.5, 0.0, 0.099);
        t.wrenches(&state_at(&below, &q, Vector3::zeros()), &mut |w| {
            got.push(w)
        });
        assert_eq!(got.len(), 1);
        assert!((got[0].force_n - Vector3::new(0.0, 0.0, 10.0)).norm() < 1e-9);
        got.clear();
        let outside = Isometry3::translation(1.0, 0.0, 0.05);
        t.wrenches(&state_at(&outside, &q, Vector3::zeros()), &mut |w| {
            got.push(w)
        });
        assert!(got.is_empty());
    }

    #[test]
    fn damping_never_pulls() {
        let mut t = TablePlane::new(
            Isometry3::identity(),
            [-1.0, 1.0, -1.0, 1.0],
            1000.0,
            1000.0,
        );
        let q = [0.0; 7];
        let p = Isometry3::translation(0.0, 0.0, -0.001);
        let mut got = Vec::new();
        // leaving fast: spring 1 N, damping −100 N → clamped at zero
        t.wrenches(&state_at(&p, &q, Vector3::new(0.0, 0.0, 0.1)), &mut |w| {
            got.push(w)
        });
        assert_eq!(got[0].force_n.z, 0.0);
        let w = AppliedWrench::force_at(Vector3::new(0.0, 0.0, 1.0), Vector3::new(1.0, 0.0, 0.0));
        assert!((w.moment_about(&Vector3::zeros()) - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
    }

    fn moving_state<'a>(
        tool: &'a Isometry3<f64>,
        flange: &'a Isometry3<f64>,
        q: &'a [f64; 7],
        v: Vector3<f64>,
        t: f64,
    ) -> ContactState<'a> {
        ContactState {
            robot_time_s: t,
            q_rad: q,
            qd_radps: q,
            t_base_tool: tool,
            t_base_flange: flange,
            tcp_vel_mps: v,
            tool_angvel_radps: Vector3::zeros(),
        }
    }

    #[test]
    fn an_obstacle_appears_ahead_on_the_first_transfer_pushes_back_and_is_cleared() {
        let mut o = Intruder::new(
            "obstacle_on_transfer",
            Appears::OnTransfer {
                min_speed_mps: 0.15,
            },
            0.05,
            0.03,
            2000.0,
            0.0,
            1.0,
        );
        let q = [0.0; 7];
        let flange = Isometry3::translation(0.5, 0.0, 0.4);
        let tool = Isometry3::translation(0.5, 0.0, 0.3);
        let mut got = Vec::new();
        // slow: nothing
        o.wrenches(
            &moving_state(&tool, &flange, &q, Vector3::new(0.1, 0.0, 0.0), 0.0),
            &mut |w| got.push(w),
        );
        assert!(o.center().is_none() && got.is_empty());
        // a transfer along +x: appears 3 cm + r ahead, not touching yet
        o.wrenches(
            &moving_state(&tool, &flange, &q, Vector3::new(0.25, 0.0, 0.0), 0.1),
            &mut |w| got.push(w),
        );
        let c = o.center().unwrap();
        assert!((c - Vector3::new(0.58, 0.0, 0.3)).norm() < 1e-12, "{c:?}");
        assert!(got.is_empty());
        // the tool 1 cm into it: 20 N along −x on the tool
        let tool = Isometry3::translation(0.54, 0.0, 0.3);
        let flange = Isometry3::translation(0.54, 0.0, 0.4);
        o.wrenches(
            &moving_state(&tool, &flange, &q, Vector3::zeros(), 0.5),
            &mut |w| got.push(w),
        );
        assert_eq!(got.len(), 1);
        assert!(
            (got[0].force_n - Vector3::new(-20.0, 0.0, 0.0)).norm() < 1e-9,
            "{:?}",
            got[0].force_n
        );
        assert!((o.peak_force_n() - 20.0).abs() < 1e-9);
        // hold_s later it is gone for good
        got.clear();
        o.wrenches(
            &moving_state(&tool, &flange, &q, Vector3::new(0.25, 0.0, 0.0), 1.2),
            &mut |w| got.push(w),
        );
        assert!(got.is_empty() && o.center().is_none());
        assert_eq!(o.report().unwrap()["cleared"], true);
    }

    #[test]
    fn the_hand_reaches_only_into_an_approach_of_the_handover() {
        let handover = Vector3::new(0.55, -0.15, 0.2);
        let mut h = Intruder::new(
            "hand_at_handover",
            Appears::AtHandover {
                handover_m: handover,
                reach_m: 0.35,
                min_speed_mps: 0.05,
            },
            0.04,
            0.03,
            500.0,
            0.0,
            2.0,
        );
        let q = [0.0; 7];
        let far = Isometry3::translation(0.1, 0.5, 0.3);
        h.wrenches(
            &moving_state(&far, &far, &q, Vector3::new(0.2, -0.2, 0.0), 0.0),
            &mut |_| {},
        );
        assert!(h.center().is_none(), "too far away");
        let near = Isometry3::translation(0.55, -0.40, 0.25);
        // moving away from the handover: no reach
        h.wrenches(
            &moving_state(&near, &near, &q, Vector3::new(0.0, -0.2, 0.0), 0.1),
            &mut |_| {},
        );
        assert!(h.center().is_none());
        h.wrenches(
            &moving_state(&near, &near, &q, Vector3::new(0.0, 0.2, 0.0), 0.2),
            &mut |_| {},
        );
        let c = h.center().expect("reaches in");
        assert!((c - Vector3::new(0.55, -0.33, 0.25)).norm() < 1e-9, "{c:?}");
    }

    #[test]
    fn obstacle_options_parse() {
        let o = parse_sphere("0.5, -0.1,0.3,0.05").unwrap();
        assert_eq!((o.center_base_m, o.radius_m), ([0.5, -0.1, 0.3], 0.05));
        assert!(parse_sphere("0.5,0.1,0.3").unwrap_err().contains("X,Y,Z,R"));
        assert!(parse_sphere("0.5,0.1,0.3,-1").is_err());
        assert!(
            parse_sphere("a,b,c,d")
                .unwrap_err()
                .contains("unable to parse obstacle")
        );
    }
}
