//! `supervisor jog`: moving the arm by hand during commissioning, and teaching the cell's poses
//! (issue 16 §3).
//!
//! **Through the state machine.** This tool moves nothing itself: each motion command goes to
//! `supervisor serve` as a `jog` operator command (`supervisor/command`), and serve's state
//! machine jogs (`jogging`, see `app::machine::jogging`), so `pause`, `stop`, the operator page
//! and every fault apply as in a run. Start serve first.
//!
//! **Hold-to-run.** A motion command moves the arm only while it keeps arriving: a held key
//! repeats it (a terminal's auto-repeat, every 30–50 ms), a script repeats the line. Each
//! command starts or continues a step of at most 10 mm (Cartesian, the TCP in the base frame),
//! 2° (tool yaw) or 0.02 rad (one joint) at most 0.05 m/s of TCP speed; serve holds the arm once
//! the command has not come for [`JogLimits::hold_s`] of wall time, and every step's lease is at
//! most 0.2 s of robot time, so the arm stops when the key is released, the terminal is lost or
//! a process dies. Every servo limit applies (the servo checks each command); a servo stop or a
//! contact ends the step.
//!
//! **Teach.** `teach start` stores the measured joints as `[cell] start_q_rad`, `teach handover`
//! the TCP pose as `[cell] T_base_handover`, in the calibration file (`--calibration FILE`, else
//! the config's `[paths] calibration`); the file must still load over the config afterwards, and
//! the tool reloads it; when it is the file the config names, it asks serve to reload too, so
//! `goto start` / `goto handover` go to the taught pose.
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
use shared_types::services::open_robot_state;
use shared_types::state::RobotState;
use shared_types::supervisor::{OperatorCommand, OperatorCommandKind, open_supervisor_command};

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

    /// The `jog` operator command's argument for a motion command (never 0: that ends jogging).
    pub fn to_arg(&self) -> Option<u64> {
        let neg = |sign: f64| u64::from(sign < 0.0);
        match *self {
            Self::Cartesian { axis, sign } if axis < 3 => Some(0x10 + 2 * axis as u64 + neg(sign)),
            Self::Yaw { sign } => Some(0x20 + neg(sign)),
            Self::Joint { joint, sign } if joint < JOINTS => {
                Some(0x30 + 2 * joint as u64 + neg(sign))
            }
            Self::Goto(CellPose::Start) => Some(0x40),
            Self::Goto(CellPose::Handover) => Some(0x41),
            _ => None,
        }
    }

    /// The motion command of a `jog` argument.
    pub fn from_arg(arg: u64) -> Option<Self> {
        let sign = |a: u64| if a & 1 == 1 { -1.0 } else { 1.0 };
        match arg {
            0x10..=0x15 => Some(Self::Cartesian {
                axis: ((arg - 0x10) / 2) as usize,
                sign: sign(arg),
            }),
            0x20 | 0x21 => Some(Self::Yaw { sign: sign(arg) }),
            0x30..=0x3d => Some(Self::Joint {
                joint: ((arg - 0x30) / 2) as usize,
                sign: sign(arg),
            }),
            0x40 => Some(Self::Goto(CellPose::Start)),
            0x41 => Some(Self::Goto(CellPose::Handover)),
            _ => None,
        }
    }

    /// Whether it moves the arm.
    pub fn moves(&self) -> bool {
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
    let mut cfg = Config::load(&opts.config)?;
    let calibration = opts
        .calibration
        .clone()
        .or_else(|| cfg.calibration_source.clone());
    let serve_loads = cfg.calibration_source.clone();
    let ipc = opts.ipc.config().context("unable to set up iceoryx2")?;
    let node = shared_types::ipc::create_node(&ipc, "supervisor-jog")
        .context("unable to create the jog's node")?;
    let states = open_robot_state(&node)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow!("unable to subscribe robot/state since {e:?}"))?;
    let commands = open_supervisor_command(&node)?
        .client_builder()
        .create()
        .map_err(|e| anyhow!("unable to create a supervisor/command client since {e:?}"))?;
    let mut latest: Option<RobotState> = None;
    let deadline = Instant::now() + opts.timeout;
    while latest.is_none() {
        if Instant::now() > deadline {
            bail!(
                "no robot state within {:?}: is fri-servo running on this prefix?",
                opts.timeout
            );
        }
        latest = newest(&states, latest)?;
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut task = Task::from_config(&cfg)?;
    let (input, _raw) = spawn_input();
    eprintln!(
        "supervisor jog: hold-to-run through supervisor serve's state machine (pause and stop apply); a step stops when its command stops repeating{}",
        calibration
            .as_ref()
            .map_or(String::new(), |c| format!("; teach writes {}", c.display()))
    );
    let mut stdout = std::io::stdout().lock();
    let mut pending: Vec<Pending> = Vec::new();
    let mut answered = false;
    let mut last_refusal = String::new();
    let mut goto: Option<CellPose> = None;
    let mut request_id = (std::process::id() as u64) << 32;
    let mut send = |arg: u64, pending: &mut Vec<Pending>| -> Result<()> {
        request_id += 1;
        let mut c = OperatorCommand::new(OperatorCommandKind::Jog, request_id, "supervisor jog");
        c.arg = arg;
        let p = commands
            .send_copy(c)
            .map_err(|e| anyhow!("unable to send the jog command since {e:?}"))?;
        pending.push(Pending {
            p,
            sent: Instant::now(),
        });
        Ok(())
    };
    'outer: loop {
        latest = newest(&states, latest)?;
        let s = latest.expect("a state arrived");
        // the supervisor's answers: refusals are shown (once per reason)
        let mut i = 0;
        while i < pending.len() {
            match pending[i].p.receive() {
                Ok(Some(r)) => {
                    answered = true;
                    let r = *r.payload();
                    if r.accepted == 0 && r.reason_text() != last_refusal {
                        last_refusal = r.reason_text().to_string();
                        eprintln!("supervisor jog: refused: {last_refusal}");
                    } else if r.accepted != 0 {
                        last_refusal.clear();
                    }
                    pending.swap_remove(i);
                }
                Ok(None) if pending[i].sent.elapsed() > Duration::from_secs(2) => {
                    pending.swap_remove(i);
                }
                Ok(None) => i += 1,
                Err(e) => bail!("unable to receive the supervisor's answer since {e:?}"),
            }
        }
        if !answered
            && pending
                .iter()
                .any(|p| p.sent.elapsed() > opts.timeout.min(Duration::from_secs(2)))
        {
            bail!(
                "no supervisor answered on this prefix: jogging runs through `supervisor serve` (start it first)"
            );
        }
        if let Some(pose) = goto
            && !s.is_moving()
            && at_pose(&cfg, &task, &s.q_msr_rad, pose)
        {
            goto = None;
            writeln!(
                stdout,
                "{}",
                serde_json::json!({"event": "reached", "goto": key_line(JogCommand::Goto(pose))})
            )?;
            stdout.flush()?;
        }
        let msg = match input.recv_timeout(Duration::from_millis(5)) {
            Ok(m) => m,
            Err(mpsc::RecvTimeoutError::Timeout) => continue,
            Err(mpsc::RecvTimeoutError::Disconnected) => Input::End,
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
                if s.is_moving() {
                    eprintln!("supervisor jog: teach refused while the arm moves");
                    continue;
                }
                let Some(file) = &calibration else {
                    eprintln!(
                        "supervisor jog: teach needs a calibration file: --calibration FILE, or [paths] calibration in the config"
                    );
                    continue;
                };
                match teach(&opts.config, file, which, &s.q_msr_rad, &task) {
                    Ok(reloaded) => {
                        cfg = reloaded;
                        task = Task::from_config(&cfg)?;
                        if serve_loads
                            .as_deref()
                            .map(std::fs::canonicalize)
                            .and_then(Result::ok)
                            == std::fs::canonicalize(file).ok()
                        {
                            // supervisor serve loads this file: it reloads, so goto goes there
                            send(crate::app::machine::JOG_RELOAD, &mut pending)?;
                        } else {
                            eprintln!(
                                "supervisor jog: {} is not the calibration the config names: supervisor serve goes on with the poses it loaded",
                                file.display()
                            );
                        }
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
            c => {
                let Some(arg) = c.to_arg() else { continue };
                if let JogCommand::Goto(p) = c {
                    goto = Some(p);
                }
                send(arg, &mut pending)?;
            }
        }
    }
    // the end: jogging ends in the supervisor (the arm holds)
    send(crate::app::machine::JOG_END, &mut pending)?;
    let until = Instant::now() + Duration::from_secs(2);
    while Instant::now() < until && !pending.is_empty() {
        pending.retain(|p| !matches!(p.p.receive(), Ok(Some(_))));
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

/// A jog command on its way.
struct Pending {
    p: iceoryx2::pending_response::PendingResponse<
        iceoryx2::prelude::ipc::Service,
        OperatorCommand,
        (),
        shared_types::supervisor::CommandReply,
        (),
    >,
    sent: Instant,
}

/// The newest `robot/state`, else `previous`.
fn newest(
    sub: &iceoryx2::port::subscriber::Subscriber<iceoryx2::prelude::ipc::Service, RobotState, ()>,
    previous: Option<RobotState>,
) -> Result<Option<RobotState>> {
    let mut latest = previous;
    while let Some(s) = sub
        .receive()
        .map_err(|e| anyhow!("unable to receive robot/state since {e:?}"))?
    {
        latest = Some(*s.payload());
    }
    Ok(latest)
}

/// The task with the jog's speed as its TCP limit.
fn jog_task(cfg: &Config, l: &JogLimits) -> Result<Task> {
    let mut c = cfg.clone();
    c.limits.tcp_speed_max_mps = l.speed_mps.min(cfg.limits.tcp_speed_max_mps);
    c.limits.tcp_accel_max_mps2 = c.limits.tcp_accel_max_mps2.min(0.5);
    Task::from_config(&c)
}

/// What the supervisor's state machine jogs with: the config (for the joint limits and the taught
/// poses), the task at the jog's speed, and the bounds.
#[derive(Debug, Clone)]
pub struct JogSetup {
    pub cfg: Config,
    pub task: Task,
    pub limits: JogLimits,
}

impl JogSetup {
    /// Refuses bounds beyond the issue's.
    pub fn new(cfg: &Config, limits: JogLimits) -> Result<Self> {
        limits
            .check()
            .map_err(|e| anyhow!("unable to jog with these bounds: {e}"))?;
        Ok(Self {
            task: jog_task(cfg, &limits)?,
            cfg: cfg.clone(),
            limits,
        })
    }

    /// The motion of one step (or the move to a taught pose) from joints `q0` at rest; `None`
    /// when there is nothing to do (already there).
    pub fn plan_step(
        &self,
        q0: &JointVector,
        cmd: JogCommand,
    ) -> Result<Option<Vec<MotionCommand>>> {
        let (task, cfg, l) = (&self.task, &self.cfg, &self.limits);
        let here = task.tcp(q0);
        let cmds: Vec<MotionCommand> = match cmd {
            JogCommand::Cartesian { axis, sign } => {
                let mut to = here;
                to.translation.vector[axis] += sign * l.step_m;
                plan(task, q0, task.move_to("jog", to))?
            }
            JogCommand::Yaw { sign } => {
                let to = Isometry3::from_parts(
                    here.translation,
                    here.rotation
                        * UnitQuaternion::from_axis_angle(
                            &Vector3::z_axis(),
                            sign * l.yaw_step_rad,
                        ),
                );
                plan(task, q0, task.move_to("jog", to))?
            }
            JogCommand::Joint { joint, sign } => {
                joint_step(task, cfg, l, q0, joint, sign * l.joint_step_rad)?
            }
            JogCommand::Goto(pose) => {
                if at_pose(cfg, task, q0, pose) {
                    return Ok(None);
                }
                match pose {
                    CellPose::Start => plan(task, q0, task.to_start(&here, 0.0, false))?,
                    CellPose::Handover => plan(
                        task,
                        q0,
                        task.move_to("to handover", cfg.cell.t_base_handover.isometry()),
                    )?,
                }
            }
            _ => return Ok(None),
        };
        Ok((!cmds.is_empty()).then_some(cmds))
    }
}

/// Whether joints `q` are at the taught pose (the start configuration within 2e-3 rad per joint,
/// the handover TCP within 1 mm and 0.1°).
pub fn at_pose(cfg: &Config, task: &Task, q: &JointVector, pose: CellPose) -> bool {
    match pose {
        CellPose::Start => q
            .iter()
            .zip(&cfg.cell.start_q_rad)
            .all(|(a, b)| (a - b).abs() < 2e-3),
        CellPose::Handover => {
            let here = task.tcp(q);
            let there = cfg.cell.t_base_handover.isometry();
            (there.translation.vector - here.translation.vector).norm() < 1e-3
                && here.rotation.angle_to(&there.rotation) < 0.1f64.to_radians()
        }
    }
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
