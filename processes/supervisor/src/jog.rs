//! `supervisor jog`: moving the arm by hand during commissioning, and teaching the cell's poses
//! (issue 16 §3).
//!
//! **Hold-to-run.** A motion command moves the arm only while it keeps arriving: a held key
//! repeats it (a terminal's auto-repeat, every 30–50 ms), a script repeats the line. Each
//! command starts or continues a step of at most 10 mm (Cartesian, the TCP in the base frame),
//! 2° (tool yaw) or 0.02 rad (one joint) at most 0.05 m/s of TCP speed; the step's motion is kept
//! alive only while the command came within the last [`JogLimits::hold_s`] of wall time, and its
//! lease is at most 0.2 s of robot time, so the servo stops the arm when the key is released,
//! the terminal is lost or this process dies. Every servo limit applies (the servo checks each
//! command); a servo stop (`supervisor ctl stop`, a contact) ends the step and is reported.
//!
//! **Teach.** `teach start` stores the measured joints as `[cell] start_q_rad`, `teach handover`
//! the TCP pose as `[cell] T_base_handover`, in the calibration file (`--calibration FILE`, else
//! the config's `[paths] calibration`); the file must still load over the config afterwards, and
//! the tool reloads it, so `goto start` / `goto handover` go to the taught pose.
//!
//! Commands (one per line, or keys on a terminal): `x+ x- y+ y- z+ z-` (keys `d a w s r f`),
//! `yaw+ yaw-` (`e q`), `j1+` … `j7-` (`1`…`7` +, `!@#$%^&` −), `goto start|handover`,
//! `teach start|handover`, `where` (prints the pose as JSON), `quit` (`Q`, Ctrl-C, end of input).
//!
//! On a real cell: jog only with the KRC in T1 and its enabling switch held; this tool is not an
//! emergency stop.

use std::io::{BufRead, IsTerminal, Read, Write as _};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rt_config::{Config, Pose};
use shared_types::ipc::IpcSetup;
use shared_types::kinematics::{JOINTS, JointVector};
use shared_types::motion::{Knot, MotionCommand};
use tidyarm_client::motion::{MotionClient, MotionClientOptions, MotionStatus, MotionTicket};

use crate::app::task::Task;

/// A cell pose that can be taught.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellPose {
    /// `[cell] start_q_rad`.
    Start,
    /// `[cell] T_base_handover`.
    Handover,
}

impl CellPose {
    fn parse(s: &str) -> Result<Self, String> {
        match s {
            "start" => Ok(Self::Start),
            "handover" => Ok(Self::Handover),
            other => Err(format!("unknown cell pose {other:?} (start | handover)")),
        }
    }
}

/// One jog command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JogCommand {
    /// A TCP step along base x, y or z (axis 0, 1, 2), sign ±1.
    Cartesian { axis: usize, sign: f64 },
    /// A turn of the tool about its own z.
    Yaw { sign: f64 },
    /// A step of joint `joint` (0-based).
    Joint { joint: usize, sign: f64 },
    /// To a taught pose (hold-to-run as the steps).
    Goto(CellPose),
    /// Store the current pose.
    Teach(CellPose),
    /// Print the pose.
    Where,
    /// End.
    Quit,
}

impl JogCommand {
    /// Parses one line.
    pub fn parse(line: &str) -> Result<Self, String> {
        let words: Vec<&str> = line.split_whitespace().collect();
        let sign = |s: &str| if s.ends_with('+') { 1.0 } else { -1.0 };
        match words.as_slice() {
            [w] if matches!(*w, "x+" | "x-" | "y+" | "y-" | "z+" | "z-") => Ok(Self::Cartesian {
                axis: usize::from(w.as_bytes()[0] - b'x'),
                sign: sign(w),
            }),
            [w] if matches!(*w, "yaw+" | "yaw-") => Ok(Self::Yaw { sign: sign(w) }),
            [w] if w.len() == 3
                && w.starts_with('j')
                && (w.ends_with('+') || w.ends_with('-'))
                && (b'1'..=b'7').contains(&w.as_bytes()[1]) =>
            {
                Ok(Self::Joint {
                    joint: usize::from(w.as_bytes()[1] - b'1'),
                    sign: sign(w),
                })
            }
            ["goto", p] => CellPose::parse(p).map(Self::Goto),
            ["teach", p] => CellPose::parse(p).map(Self::Teach),
            ["where"] => Ok(Self::Where),
            ["quit"] | ["exit"] => Ok(Self::Quit),
            _ => Err(format!(
                "unknown jog command {line:?} (x± y± z± yaw± j1±..j7± | goto start|handover | teach start|handover | where | quit)"
            )),
        }
    }

    /// The command of a key on a terminal.
    pub fn of_key(k: u8) -> Option<Self> {
        let c = |axis, sign| Some(Self::Cartesian { axis, sign });
        match k {
            b'd' => c(0, 1.0),
            b'a' => c(0, -1.0),
            b'w' => c(1, 1.0),
            b's' => c(1, -1.0),
            b'r' => c(2, 1.0),
            b'f' => c(2, -1.0),
            b'e' => Some(Self::Yaw { sign: 1.0 }),
            b'q' => Some(Self::Yaw { sign: -1.0 }),
            b'1'..=b'7' => Some(Self::Joint {
                joint: usize::from(k - b'1'),
                sign: 1.0,
            }),
            b'!' | b'@' | b'#' | b'$' | b'%' | b'^' | b'&' => Some(Self::Joint {
                joint: b"!@#$%^&".iter().position(|&x| x == k).unwrap_or(0),
                sign: -1.0,
            }),
            b'g' => Some(Self::Goto(CellPose::Start)),
            b'h' => Some(Self::Goto(CellPose::Handover)),
            b'p' => Some(Self::Where),
            b'Q' | 3 | 4 => Some(Self::Quit),
            _ => None,
        }
    }

    fn moves(&self) -> bool {
        matches!(
            self,
            Self::Cartesian { .. } | Self::Yaw { .. } | Self::Joint { .. } | Self::Goto(_)
        )
    }
}

/// The jog's bounds (every one at most the issue's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JogLimits {
    /// TCP speed, m/s (≤ 0.05).
    pub speed_mps: f64,
    /// Cartesian step, m (≤ 0.010).
    pub step_m: f64,
    /// Tool yaw step, rad.
    pub yaw_step_rad: f64,
    /// Joint step, rad.
    pub joint_step_rad: f64,
    /// A motion is kept alive while its command came within this much wall time.
    pub hold_s: f64,
    /// The servo's lease on every command and keep-alive, s of robot time (≤ 0.2).
    pub lease_s: f64,
}

impl Default for JogLimits {
    fn default() -> Self {
        Self {
            speed_mps: 0.03,
            step_m: 0.005,
            yaw_step_rad: 2f64.to_radians(),
            joint_step_rad: 0.02,
            hold_s: 0.2,
            lease_s: 0.2,
        }
    }
}

impl JogLimits {
    /// Refuses bounds beyond the issue's.
    pub fn check(&self) -> Result<(), String> {
        let mut bad = Vec::new();
        if !(self.speed_mps > 0.0 && self.speed_mps <= 0.05) {
            bad.push(format!("speed {} m/s (0 < v ≤ 0.05)", self.speed_mps));
        }
        if !(self.step_m > 0.0 && self.step_m <= 0.010) {
            bad.push(format!("step {} m (0 < s ≤ 0.010)", self.step_m));
        }
        if !(self.yaw_step_rad > 0.0 && self.yaw_step_rad <= 5f64.to_radians()) {
            bad.push(format!("yaw step {} rad (0 < s ≤ 5°)", self.yaw_step_rad));
        }
        if !(self.joint_step_rad > 0.0 && self.joint_step_rad <= 0.05) {
            bad.push(format!(
                "joint step {} rad (0 < s ≤ 0.05)",
                self.joint_step_rad
            ));
        }
        if !(self.hold_s > 0.0 && self.hold_s <= 0.5) {
            bad.push(format!("hold window {} s (0 < t ≤ 0.5)", self.hold_s));
        }
        if !(self.lease_s >= 0.05 && self.lease_s <= 0.2) {
            bad.push(format!("lease {} s (0.05 ≤ t ≤ 0.2)", self.lease_s));
        }
        if bad.is_empty() {
            Ok(())
        } else {
            Err(bad.join("; "))
        }
    }
}

/// What `supervisor jog` is asked to do.
#[derive(Debug, Clone)]
pub struct JogOptions {
    pub config: PathBuf,
    pub ipc: IpcSetup,
    /// Where `teach` writes (default: the config's `[paths] calibration`).
    pub calibration: Option<PathBuf>,
    pub limits: JogLimits,
    /// Wall time for the servo's first state.
    pub timeout: Duration,
}

/// The pose as `where` and `teach` print it.
#[derive(Debug, Clone, serde::Serialize)]
struct PoseReport<'a> {
    event: &'a str,
    robot_time_s: f64,
    q_rad: JointVector,
    tcp: Pose,
    #[serde(skip_serializing_if = "Option::is_none")]
    file: Option<&'a Path>,
}

struct Active {
    cmd: JogCommand,
    ticket: MotionTicket,
    last_seen: Instant,
}

/// The input: stdin lines, or keys of a terminal in raw mode.
enum Input {
    Line(String),
    End,
}

fn spawn_input() -> (mpsc::Receiver<Input>, Option<RawTerminal>) {
    let (tx, rx) = mpsc::channel();
    let stdin = std::io::stdin();
    if stdin.is_terminal() {
        let raw = RawTerminal::enter();
        std::thread::spawn(move || {
            let mut b = [0u8; 1];
            let mut lock = std::io::stdin().lock();
            while lock.read(&mut b).is_ok_and(|n| n == 1) {
                let line = match JogCommand::of_key(b[0]) {
                    Some(c) => key_line(c),
                    None => continue,
                };
                if tx.send(Input::Line(line)).is_err() {
                    return;
                }
            }
            let _ = tx.send(Input::End);
        });
        (rx, raw)
    } else {
        std::thread::spawn(move || {
            for line in std::io::stdin().lock().lines() {
                let Ok(line) = line else { break };
                if tx.send(Input::Line(line)).is_err() {
                    return;
                }
            }
            let _ = tx.send(Input::End);
        });
        (rx, None)
    }
}

fn key_line(c: JogCommand) -> String {
    match c {
        JogCommand::Cartesian { axis, sign } => {
            format!(
                "{}{}",
                ["x", "y", "z"][axis],
                if sign > 0.0 { '+' } else { '-' }
            )
        }
        JogCommand::Yaw { sign } => format!("yaw{}", if sign > 0.0 { '+' } else { '-' }),
        JogCommand::Joint { joint, sign } => {
            format!("j{}{}", joint + 1, if sign > 0.0 { '+' } else { '-' })
        }
        JogCommand::Goto(CellPose::Start) => "goto start".into(),
        JogCommand::Goto(CellPose::Handover) => "goto handover".into(),
        JogCommand::Teach(CellPose::Start) => "teach start".into(),
        JogCommand::Teach(CellPose::Handover) => "teach handover".into(),
        JogCommand::Where => "where".into(),
        JogCommand::Quit => "quit".into(),
    }
}

/// The terminal in raw mode (keys without Enter, no echo) until dropped.
struct RawTerminal(libc::termios);

impl RawTerminal {
    fn enter() -> Option<Self> {
        let mut t = std::mem::MaybeUninit::<libc::termios>::uninit();
        // SAFETY: tcgetattr fills the struct for a valid descriptor; we read it only on success.
        if unsafe { libc::tcgetattr(libc::STDIN_FILENO, t.as_mut_ptr()) } != 0 {
            return None;
        }
        // SAFETY: initialised by the successful tcgetattr above.
        let old = unsafe { t.assume_init() };
        let mut raw = old;
        raw.c_lflag &= !(libc::ICANON | libc::ECHO | libc::ISIG);
        raw.c_cc[libc::VMIN] = 1;
        raw.c_cc[libc::VTIME] = 0;
        // SAFETY: a valid termios for the same descriptor.
        if unsafe { libc::tcsetattr(libc::STDIN_FILENO, libc::TCSANOW, &raw) } != 0 {
            return None;
        }
        Some(Self(old))
    }
}

impl Drop for RawTerminal {
    fn drop(&mut self) {
        // SAFETY: restores the settings read at entry.
        unsafe {
            libc::tcsetattr(libc::STDIN_FILENO, libc::TCSANOW, &self.0);
        }
    }
}

/// Runs the jog until `quit` or the end of input; the arm is left at rest.
pub fn run(opts: &JogOptions) -> Result<()> {
    opts.limits
        .check()
        .map_err(|e| anyhow!("unable to jog with these bounds: {e}"))?;
    let mut cfg = Config::load(&opts.config)?;
    let calibration = opts
        .calibration
        .clone()
        .or_else(|| cfg.calibration_source.clone());
    let ipc = opts.ipc.config().context("unable to set up iceoryx2")?;
    let node = shared_types::ipc::create_node(&ipc, "supervisor-jog")
        .context("unable to create the jog's node")?;
    let lease = opts.limits.lease_s.min(cfg.servo.lease_max_s);
    let mut motion = MotionClient::open(
        &node,
        MotionClientOptions::from_config(&cfg, "supervisor-jog").lease_s(lease),
    )?;
    motion.wait_until(opts.timeout, |_| true).with_context(|| {
        format!(
            "no robot state within {:?}: is fri-servo running on this prefix?",
            opts.timeout
        )
    })?;
    let mut task = jog_task(&cfg, &opts.limits)?;
    let (input, _raw) = spawn_input();
    eprintln!(
        "supervisor jog: hold-to-run at ≤ {:.3} m/s, steps of {:.1} mm / {:.1}° / {:.3} rad; a motion stops {:.2} s after its command stops repeating{}",
        opts.limits.speed_mps,
        opts.limits.step_m * 1e3,
        opts.limits.yaw_step_rad.to_degrees(),
        opts.limits.joint_step_rad,
        opts.limits.hold_s,
        calibration
            .as_ref()
            .map_or(String::new(), |c| format!("; teach writes {}", c.display()))
    );
    let hold = Duration::from_secs_f64(opts.limits.hold_s);
    let mut active: Option<Active> = None;
    let mut stdout = std::io::stdout().lock();
    'outer: loop {
        motion.tick(Duration::from_millis(5))?;
        loop {
            let msg = match input.try_recv() {
                Ok(m) => m,
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => Input::End,
            };
            let line = match msg {
                Input::End => break 'outer,
                Input::Line(l) if l.trim().is_empty() => continue,
                Input::Line(l) => l,
            };
            let cmd = match JogCommand::parse(&line) {
                Ok(c) => c,
                Err(e) => {
                    eprintln!("supervisor jog: {e}");
                    continue;
                }
            };
            match cmd {
                JogCommand::Quit => break 'outer,
                JogCommand::Where => {
                    let s = *motion.latest().expect("a state arrived");
                    let r = PoseReport {
                        event: "where",
                        robot_time_s: s.robot_time_ns as f64 * 1e-9,
                        q_rad: s.q_msr_rad,
                        tcp: Pose::from_isometry(&task.tcp(&s.q_msr_rad)),
                        file: None,
                    };
                    writeln!(stdout, "{}", serde_json::to_string(&r)?)?;
                    stdout.flush()?;
                }
                JogCommand::Teach(which) => {
                    if active.is_some() {
                        eprintln!("supervisor jog: teach refused while the arm moves");
                        continue;
                    }
                    let Some(file) = &calibration else {
                        eprintln!(
                            "supervisor jog: teach needs a calibration file: --calibration FILE, or [paths] calibration in the config"
                        );
                        continue;
                    };
                    let s = *motion.latest().expect("a state arrived");
                    match teach(&opts.config, file, which, &s.q_msr_rad, &task) {
                        Ok(reloaded) => {
                            cfg = reloaded;
                            task = jog_task(&cfg, &opts.limits)?;
                            let r = PoseReport {
                                event: match which {
                                    CellPose::Start => "taught start",
                                    CellPose::Handover => "taught handover",
                                },
                                robot_time_s: s.robot_time_ns as f64 * 1e-9,
                                q_rad: s.q_msr_rad,
                                tcp: Pose::from_isometry(&task.tcp(&s.q_msr_rad)),
                                file: Some(file),
                            };
                            writeln!(stdout, "{}", serde_json::to_string(&r)?)?;
                            stdout.flush()?;
                        }
                        Err(e) => eprintln!("supervisor jog: teach refused: {e:#}"),
                    }
                }
                c if c.moves() => match &mut active {
                    Some(a) if a.cmd == c => a.last_seen = Instant::now(),
                    Some(_) => {
                        // another command: the current one stops first (its lease runs out)
                        motion.forget();
                        active = None;
                    }
                    // a step starts from rest (the stop of a released one runs out first)
                    None if motion.latest().is_some_and(|s| s.is_moving()) => {}
                    None => match start(&mut motion, &task, &cfg, &opts.limits, c) {
                        Ok(Some(ticket)) => {
                            active = Some(Active {
                                cmd: c,
                                ticket,
                                last_seen: Instant::now(),
                            })
                        }
                        Ok(None) => {}
                        Err(e) => eprintln!("supervisor jog: {e:#}"),
                    },
                },
                _ => unreachable!("every command is handled"),
            }
        }
        let Some((cmd, last_seen, status)) = active
            .as_ref()
            .map(|a| (a.cmd, a.last_seen, motion.status(&a.ticket)))
        else {
            continue;
        };
        if last_seen.elapsed() > hold {
            // released: no more keep-alives, the servo stops the arm within its lease
            motion.forget();
            active = None;
            eprintln!("supervisor jog: released");
            continue;
        }
        match status {
            MotionStatus::Finished { .. } => {
                active = None;
                if matches!(cmd, JogCommand::Goto(_)) {
                    writeln!(
                        stdout,
                        "{}",
                        serde_json::json!({"event": "reached", "goto": key_line(cmd)})
                    )?;
                    stdout.flush()?;
                    continue;
                }
                // still held: the next step
                match start(&mut motion, &task, &cfg, &opts.limits, cmd) {
                    Ok(Some(ticket)) => {
                        active = Some(Active {
                            cmd,
                            ticket,
                            last_seen,
                        })
                    }
                    Ok(None) => {}
                    Err(e) => eprintln!("supervisor jog: {e:#}"),
                }
            }
            st if st.is_terminal() => {
                eprintln!(
                    "supervisor jog: the step ended as {} (the arm stays where it stopped)",
                    st.name()
                );
                active = None;
            }
            _ => {}
        }
    }
    // the end: let the last motion run out its lease, then wait for rest
    motion.forget();
    let rest_by = Instant::now() + Duration::from_secs(5);
    while Instant::now() < rest_by {
        motion.tick(Duration::from_millis(5))?;
        if motion.latest().is_some_and(|s| !s.is_moving()) {
            break;
        }
    }
    Ok(())
}

/// The task with the jog's speed as its TCP limit.
fn jog_task(cfg: &Config, l: &JogLimits) -> Result<Task> {
    let mut c = cfg.clone();
    c.limits.tcp_speed_max_mps = l.speed_mps.min(cfg.limits.tcp_speed_max_mps);
    c.limits.tcp_accel_max_mps2 = c.limits.tcp_accel_max_mps2.min(0.5);
    Task::from_config(&c)
}

/// Plans and sends one step (or the move to a taught pose) from where the arm is; `None` when
/// there is nothing to do.
fn start(
    motion: &mut MotionClient,
    task: &Task,
    cfg: &Config,
    l: &JogLimits,
    cmd: JogCommand,
) -> Result<Option<MotionTicket>> {
    let q0 = motion.latest().expect("a state arrived").q_msr_rad;
    let here = task.tcp(&q0);
    let cmds: Vec<MotionCommand> = match cmd {
        JogCommand::Cartesian { axis, sign } => {
            let mut to = here;
            to.translation.vector[axis] += sign * l.step_m;
            plan(task, &q0, task.move_to("jog", to))?
        }
        JogCommand::Yaw { sign } => {
            let to = Isometry3::from_parts(
                here.translation,
                here.rotation
                    * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), sign * l.yaw_step_rad),
            );
            plan(task, &q0, task.move_to("jog", to))?
        }
        JogCommand::Joint { joint, sign } => {
            joint_step(task, cfg, l, &q0, joint, sign * l.joint_step_rad)?
        }
        JogCommand::Goto(CellPose::Start) => {
            let there = task.tcp(&cfg.cell.start_q_rad);
            if (there.translation.vector - here.translation.vector).norm() < 1e-4
                && here.rotation.angle_to(&there.rotation) < 1e-4
            {
                return Ok(None);
            }
            plan(task, &q0, task.to_start(&here, 0.0, false))?
        }
        JogCommand::Goto(CellPose::Handover) => {
            let there = cfg.cell.t_base_handover.isometry();
            plan(task, &q0, task.move_to("to handover", there))?
        }
        _ => return Ok(None),
    };
    if cmds.is_empty() {
        return Ok(None);
    }
    Ok(Some(
        motion.begin(&cmds).context("unable to send the jog step")?,
    ))
}

fn plan(
    task: &Task,
    q0: &JointVector,
    m: crate::motion::sequence::SequenceMove,
) -> Result<Vec<MotionCommand>> {
    let (mv, _) = task
        .plan(q0, m)
        .map_err(|e| anyhow!("the step is not possible: {e}"))?;
    Ok(mv.commands(1, 0))
}

/// A quintic step of one joint, slow enough that no joint exceeds a tenth of its speed limit
/// and the TCP stays below the jog speed; refused when it would leave the joint's range.
fn joint_step(
    task: &Task,
    cfg: &Config,
    l: &JogLimits,
    q0: &JointVector,
    joint: usize,
    dq: f64,
) -> Result<Vec<MotionCommand>> {
    use shared_types::kinematics::{Q_MAX_RAD, Q_MIN_RAD};
    let margin = cfg.limits.joint_margin_rad + cfg.motion.ik_joint_margin_rad;
    let target = q0[joint] + dq;
    if target < Q_MIN_RAD[joint] + margin || target > Q_MAX_RAD[joint] - margin {
        bail!(
            "joint A{} would leave its range ({:.3} rad; allowed {:.3} ..= {:.3})",
            joint + 1,
            target,
            Q_MIN_RAD[joint] + margin,
            Q_MAX_RAD[joint] - margin
        );
    }
    let qd_max = 0.1 * cfg.limits.qd_max_radps[joint];
    let mut duration = (1.875 * dq.abs() / qd_max).max(0.1);
    // TCP speed: the quintic's peak speed scales the step's TCP displacement rate
    let mut q1 = *q0;
    q1[joint] = target;
    let d_tcp = (task.tcp(&q1).translation.vector - task.tcp(q0).translation.vector).norm();
    duration = duration.max(1.875 * d_tcp / l.speed_mps);
    let period = cfg.fri.period_s;
    let n = (duration / period).ceil() as usize;
    let knots: Vec<Knot> = (0..=n)
        .map(|i| {
            let t = (i as f64 * period).min(duration);
            let tau = t / duration;
            let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
            let sd = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / duration;
            let mut q = *q0;
            let mut qd = [0.0; JOINTS];
            q[joint] = q0[joint] + dq * s;
            qd[joint] = dq * sd;
            Knot::new(t, q, qd)
        })
        .collect();
    Ok(crate::motion::commands::to_commands(&knots, 1, 0, None))
}

/// Writes `which` into the calibration file `file` (created if missing), checks that it still
/// loads over the config, and returns the reloaded config; the file is left as it was when the
/// result does not load.
fn teach(
    config: &Path,
    file: &Path,
    which: CellPose,
    q: &JointVector,
    task: &Task,
) -> Result<Config> {
    use crate::calibrate::output::{pose_value, table_at, update_calibration_file};
    update_calibration_file(
        config,
        Some(file),
        file,
        "tidyarm calibration file: cell poses taught by supervisor jog",
        |table| {
            let cell = table_at(table, &["cell"])?;
            match which {
                CellPose::Start => {
                    cell.insert(
                        "start_q_rad".into(),
                        toml::Value::Array(q.iter().map(|v| toml::Value::Float(*v)).collect()),
                    );
                }
                CellPose::Handover => {
                    cell.insert("T_base_handover".into(), pose_value(&task.tcp(q)));
                }
            }
            Ok(())
        },
    )
    .with_context(|| format!("unable to teach {which:?} into {}", file.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_parse_and_keys_map_to_them() {
        assert_eq!(
            JogCommand::parse("z-"),
            Ok(JogCommand::Cartesian {
                axis: 2,
                sign: -1.0
            })
        );
        assert_eq!(
            JogCommand::parse(" j7+ "),
            Ok(JogCommand::Joint {
                joint: 6,
                sign: 1.0
            })
        );
        assert_eq!(
            JogCommand::parse("teach handover"),
            Ok(JogCommand::Teach(CellPose::Handover))
        );
        assert!(JogCommand::parse("j8+").is_err());
        assert!(
            JogCommand::parse("teach somewhere")
                .unwrap_err()
                .contains("somewhere")
        );
        for k in [b'd', b'f', b'e', b'3', b'#', b'g', b'p', b'Q'] {
            let c = JogCommand::of_key(k).unwrap();
            assert_eq!(JogCommand::parse(&key_line(c)), Ok(c), "key {}", k as char);
        }
        assert_eq!(
            JogCommand::of_key(b'#'),
            Some(JogCommand::Joint {
                joint: 2,
                sign: -1.0
            })
        );
    }

    #[test]
    fn bounds_beyond_the_issues_are_refused() {
        assert!(JogLimits::default().check().is_ok());
        let too_fast = JogLimits {
            speed_mps: 0.06,
            ..JogLimits::default()
        };
        assert!(too_fast.check().unwrap_err().contains("speed"));
        let long_lease = JogLimits {
            lease_s: 0.3,
            ..JogLimits::default()
        };
        assert!(long_lease.check().unwrap_err().contains("lease"));
        let long_step = JogLimits {
            step_m: 0.02,
            ..JogLimits::default()
        };
        assert!(long_step.check().unwrap_err().contains("step"));
    }
}
