//! The simulated cell end to end (issue 3 "Done when"): a real `fri-servo` and a real
//! `robot-sim run --clock lockstep --scenario S`, a `tidyarm_client` motion client that is a
//! lockstep participant (motions sent with its ids, short lease and keep-alives), and the PG70
//! `Gripper` client on the simulator's PTY. The arm descends (force guard 15 N)
//! onto an object's top and stops there; lifted, jaws opened, it descends around the object onto
//! the table; the jaws close on the object's true outline (CMD_MOVE_BLOCKED at its width) and the
//! judge's outcome follows: a light block stays between the jaws when lifted (SUCCESS), a heavy
//! one slides out (SLIP_LIFT) and the jaws close fully.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Result;
use iceoryx2::prelude::*;
use nalgebra::{DMatrix, DVector, Isometry3, Vector3};
use shared_types::ipc::{IpcSetup, create_node};
use shared_types::kinematics::{JOINTS, Lbr4};
use shared_types::motion::{ForceGuard, Knot, MotionCommand, guard_axis, guard_frame};
use shared_types::pg70::{Command, Reply};
use shared_types::state::{RobotState, motion_result, servo_mode};
use tidyarm_client::gripper::{DriverConfig, Gripper};
use tidyarm_client::motion::{MotionClient, MotionClientOptions};
use tidyarm_tests::servo_rig::start_servo;
use tidyarm_tests::sim_rig::start_sim;
use tidyarm_tests::{Proc, config_path, temp_path, unique_prefix};

/// Wall time one tick waits for the cycle it let go.
const TICK_WAIT: Duration = Duration::from_millis(200);

/// Servo + simulator with a scenario + a lockstep motion client.
struct Rig {
    _servo: Proc,
    sim: Proc,
    motion: MotionClient,
    _node: Node<ipc::Service>,
}

impl Rig {
    fn start(tag: &str, scenario: &Path) -> Result<Rig> {
        let prefix = unique_prefix(tag);
        let config = config_path();
        let ipc = IpcSetup::new(&prefix).config()?;
        let node = create_node(&ipc, "cell-grasp-test")?;
        let cfg = rt_config::Config::load(&config)?;
        let motion = MotionClient::open(
            &node,
            MotionClientOptions::from_config(&cfg, "cell-grasp-test"),
        )?;
        let servo_stats = temp_path(&format!("{prefix}servo.json"));
        let sim_stats = temp_path(&format!("{prefix}sim.json"));
        let (servo, port) = start_servo(&prefix, &config, &servo_stats, 0)?;
        let sim = start_sim(
            &prefix,
            &config,
            port,
            &sim_stats,
            &["--scenario", scenario.to_str().unwrap()],
        )?;
        let mut rig = Rig {
            _servo: servo,
            sim,
            motion,
            _node: node,
        };
        rig.motion.wait_until(Duration::from_secs(60), |s| {
            s.servo_mode == servo_mode::COMMAND
        })?;
        Ok(rig)
    }

    fn last(&self) -> RobotState {
        *self.motion.latest().expect("a robot state")
    }

    /// One cycle of robot time.
    fn tick(&mut self) {
        self.motion.tick(TICK_WAIT).expect("tick");
    }

    /// Runs a trajectory to its end (finished, guard, stopped, rejected) and returns the state
    /// that ended it.
    fn run(&mut self, c: MotionCommand) -> RobotState {
        let end = self
            .motion
            .execute_blocking(&[c], Duration::from_secs(60), |_| {})
            .unwrap_or_else(|e| panic!("motion did not end: {e}"));
        assert!(!end.end_state.is_moving(), "{:?}", end.status);
        end.end_state
    }

    /// Ticks the clock while the driver's messages come in, until `pred` accepts one.
    fn gripper_until(
        &mut self,
        drv: &mut Gripper,
        what: &str,
        mut pred: impl FnMut(&Reply) -> bool,
    ) -> Reply {
        let end = Instant::now() + Duration::from_secs(30);
        while Instant::now() < end {
            self.tick();
            for r in drv.poll(Duration::from_millis(1)).expect("poll") {
                if pred(&r) {
                    return r;
                }
            }
        }
        panic!("no gripper message for {what}");
    }
}

/// Joint knots that move the TCP by `dz` (base z) along a straight line at `speed` with the
/// orientation kept (damped least squares on the geometric Jacobian).
fn vertical_line(
    kin: &Lbr4,
    q0: [f64; JOINTS],
    dz: f64,
    speed: f64,
) -> (MotionCommand, [f64; JOINTS]) {
    let t0 = kin.fk_tool(&q0);
    let dur = (dz.abs() / speed).max(0.5);
    let n = (dur / 0.1).ceil() as usize;
    let mut qs = vec![q0];
    let mut q = q0;
    for k in 1..=n {
        let s = k as f64 / n as f64;
        // Smooth (cosine) progress so the line starts and ends at rest.
        let u = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
        let target = Isometry3::from_parts(
            (t0.translation.vector + Vector3::new(0.0, 0.0, dz * u)).into(),
            t0.rotation,
        );
        for _ in 0..20 {
            let t = kin.fk_tool(&q);
            let ep = target.translation.vector - t.translation.vector;
            let er = (target.rotation * t.rotation.inverse()).scaled_axis();
            let e = DVector::from_vec(vec![ep.x, ep.y, ep.z, er.x, er.y, er.z]);
            if e.norm() < 1e-10 {
                break;
            }
            let j = kin.jacobian_tool(&q);
            let j = DMatrix::from_iterator(6, 7, j.iter().copied());
            let jjt = &j * j.transpose() + DMatrix::identity(6, 6) * 1e-8;
            let dq = j.transpose() * jjt.try_inverse().expect("invertible") * e;
            for i in 0..JOINTS {
                q[i] += dq[i];
            }
        }
        qs.push(q);
    }
    let dt = dur / n as f64;
    let mut c = MotionCommand::trajectory(0, u64::MAX);
    for k in 0..=n {
        let qd: [f64; JOINTS] = if k == 0 || k == n {
            [0.0; JOINTS]
        } else {
            std::array::from_fn(|i| (qs[k + 1][i] - qs[k - 1][i]) / (2.0 * dt))
        };
        c.push_knot(Knot::new(k as f64 * dt, qs[k], qd))
            .expect("knot capacity");
    }
    (c, q)
}

fn guarded(c: MotionCommand) -> MotionCommand {
    c.with_guard(ForceGuard::new(guard_axis::Z, guard_frame::BASE, 15.0))
}

/// A scenario with one block right under the start pose's TCP, its width along the jaws.
fn scenario(tag: &str, cfg: &rt_config::Config, mass_kg: f64) -> std::path::PathBuf {
    let kin = Lbr4::new(cfg.cell.t_flange_tool.isometry());
    let t = cfg.cell.table.t_base_table.isometry().inverse() * kin.fk_tool(&cfg.cell.start_q_rad);
    let y = t.rotation * Vector3::y();
    let yaw = y.y.atan2(y.x) - std::f64::consts::FRAC_PI_2;
    let text = format!(
        "[scene]\nseed = 5\n\n[[object]]\nname = \"black block\"\nshape = {{ kind = \"box\", size_m = [0.10, 0.02] }}\nheight_m = 0.02\nmass_kg = {mass_kg}\nfriction = 0.4\npose = {{ x_m = {}, y_m = {}, yaw_rad = {yaw} }}\n",
        t.translation.x, t.translation.y
    );
    let p = temp_path(&format!("{tag}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

fn pick(tag: &str, mass_kg: f64) -> (f64, f64) {
    let cfg = rt_config::Config::load(config_path()).unwrap();
    let kin = Lbr4::new(cfg.cell.t_flange_tool.isometry());
    let table_z = cfg.cell.table.t_base_table.isometry().translation.z;
    let h = 0.02;
    let mut rig = Rig::start(tag, &scenario(tag, &cfg, mass_kg)).expect("rig");
    let pty = rig
        .sim
        .wait_json(|v| v.get("gripper_pty").is_some(), Duration::from_secs(20))
        .expect("gripper_pty line")["gripper_pty"]
        .as_str()
        .unwrap()
        .to_string();
    let mut drv = Gripper::open(&pty, DriverConfig::from_config(&cfg)).expect("open the PG70 PTY");
    let mm = |m: f64| (m * 1e3) as f32;
    drv.send(&Command::Reference).unwrap();
    rig.gripper_until(&mut drv, "reference", |r| {
        matches!(r, Reply::PosReached { .. })
    });
    drv.send(&Command::MovePos {
        position_mm: mm(0.010),
        velocity_mm_s: None,
        acceleration_mm_s2: None,
        current_a: None,
    })
    .unwrap();
    rig.gripper_until(&mut drv, "close to 10 mm", |r| {
        matches!(r, Reply::PosReached { .. })
    });

    // 1. Jaws nearly closed: fast down to 1.5 cm above the block's top, then guarded: the fingers
    //    land on the top and the guard stops at 15 N.
    let s = rig.last();
    let z0 = kin.fk_tool(&s.q_cmd_rad).translation.z;
    let top = table_z + h;
    let (c, q) = vertical_line(&kin, s.q_cmd_rad, top + 0.015 - z0, 0.15);
    let s = rig.run(c);
    assert_eq!(s.result, motion_result::FINISHED, "fast approach");
    let (c, _) = vertical_line(&kin, q, -0.03, 0.03);
    let s = rig.run(guarded(c));
    assert_eq!(
        s.result,
        motion_result::GUARD_TRIGGERED,
        "guard on the object's top"
    );
    assert!(
        s.guard_tcp_pos_m[2] - top < 0.004 && s.guard_tcp_pos_m[2] - top > -0.004,
        "stopped at z {} (top {top})",
        s.guard_tcp_pos_m[2]
    );

    // 2. Up 2 cm, jaws open to 40 mm, guarded descent around the block onto the table.
    let (c, q) = vertical_line(&kin, s.q_cmd_rad, 0.02, 0.1);
    rig.run(c);
    drv.send(&Command::MovePos {
        position_mm: mm(0.040),
        velocity_mm_s: None,
        acceleration_mm_s2: None,
        current_a: None,
    })
    .unwrap();
    rig.gripper_until(&mut drv, "open to 40 mm", |r| {
        matches!(r, Reply::PosReached { .. })
    });
    let (c, _) = vertical_line(&kin, q, -0.05, 0.03);
    let s = rig.run(guarded(c));
    assert_eq!(
        s.result,
        motion_result::GUARD_TRIGGERED,
        "guard on the table"
    );
    assert!(
        (s.guard_tcp_pos_m[2] - table_z).abs() < 0.004,
        "stopped at z {}",
        s.guard_tcp_pos_m[2]
    );

    // 3. Grip with 14 N: the jaws stop at the block's true width.
    drv.grip(14.0, None).expect("grip accepted");
    let blocked =
        match rig.gripper_until(&mut drv, "grip", |r| matches!(r, Reply::MoveBlocked { .. })) {
            Reply::MoveBlocked { position_mm } => f64::from(position_mm) * 1e-3,
            _ => unreachable!(),
        };

    // 4. Lift 5 cm and read the opening: held (judge SUCCESS) or slid out (SLIP_LIFT).
    let (c, _) = vertical_line(&kin, s.q_cmd_rad, 0.05, 0.1);
    rig.run(c);
    // A second of robot time for a block that slides out to leave the jaws (they close on it).
    let lifted = rig.last().robot_time_ns;
    while rig.last().robot_time_ns < lifted + 1_000_000_000 {
        rig.tick();
    }
    drv.send(&Command::GetState {
        period_s: 0.0,
        mode: 1,
    })
    .unwrap();
    let after = match rig.gripper_until(&mut drv, "state", |r| matches!(r, Reply::State { .. })) {
        Reply::State {
            position_mm: Some(p),
            ..
        } => f64::from(p) * 1e-3,
        r => panic!("{r:?}"),
    };
    (blocked, after)
}

#[test]
fn cell_guarded_descent_grip_and_a_held_block() {
    let (blocked, after) = pick("cell_grasp_ok", 0.05);
    assert!(
        (blocked - 0.020).abs() < 0.0005,
        "jaws blocked at {blocked} m"
    );
    assert!(
        (after - 0.020).abs() < 0.0005,
        "the block stays between the jaws: {after} m"
    );
}

#[test]
fn cell_a_block_too_heavy_for_the_grip_slides_out() {
    // 5 kg: mg / 2μ = 61 N > 14 N, SLIP_LIFT; lifted, the jaws close fully.
    let (blocked, after) = pick("cell_grasp_heavy", 5.0);
    assert!(
        (blocked - 0.020).abs() < 0.0005,
        "jaws blocked at {blocked} m"
    );
    assert!(after < 0.001, "the jaws closed once it slid out: {after} m");
}
