//! The seed inputs each target's corpus started from, built with the real encoders (so a format
//! change shows up as a failing seed test, not as a silently shallow corpus). `tidyarm-fuzz
//! seeds DIR` writes them; `fuzz/corpus/<target>/seed-*` are these files plus what AFL++ found.

use shared_types::fri::{MSR_SIZE, Msr, encode_msr};
use shared_types::kinematics::THESIS_START_Q_RAD;
use shared_types::motion::{ForceGuard, Knot, MotionCommand, guard_axis, guard_frame};
use shared_types::pg70::{Command, Frame, GROUP_MODULE, Reply, state_mode};
use shared_types::stop::{StopKind, StopRequest};
use std::path::Path;

/// Bytes of a `#[repr(C)]` value whose fields leave no implicit padding.
fn raw_bytes<T: Copy>(v: &T) -> Vec<u8> {
    let n = std::mem::size_of::<T>();
    // SAFETY: `v` is a valid T of n bytes; the payload types used here have explicit padding
    // fields only, so every byte is initialised.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), n) }.to_vec()
}

/// A program for the `servo_cycle` target (ops of `targets::servo`).
#[derive(Default)]
pub struct ServoProgram(pub Vec<u8>);

impl ServoProgram {
    /// `n` (1..=64) clean cycles.
    pub fn clean(mut self, n: usize) -> Self {
        let n = n.clamp(1, 64);
        self.0.extend([0, (n - 1) as u8]);
        self
    }
    /// About `n` clean cycles.
    pub fn run(mut self, n: usize) -> Self {
        let mut left = n;
        while left > 0 {
            let k = left.min(64);
            self = self.clean(k);
            left -= k;
        }
        self
    }
    /// A trajectory of one segment from the commanded position: `dq` per joint in units of
    /// 0.05/127 rad, over (dt + 1) × 10 ms, ending at rest; `extras` bits of `build`.
    pub fn trajectory(mut self, op: u8, dq: i8, dt: u8, extras: &[u8]) -> Self {
        self.0.push(op);
        if op == 5 {
            self.0.push(0); // follows the last trajectory sent
        }
        self.0.extend([0x10, 1, dt]);
        for _ in 0..7 {
            self.0.extend([dq as u8, 1]);
        }
        self.0.extend(extras);
        self
    }
    /// A sticky change of the KRC (`Krc::set_field`).
    pub fn set(mut self, bytes: &[u8]) -> Self {
        self.0.push(3);
        self.0.extend(bytes);
        self
    }
    /// A `robot/stop` request (0 Stop, 1 Hold, 2 AckFaults).
    pub fn stop_request(mut self, kind: u8) -> Self {
        self.0.extend([9, kind]);
        self
    }
    /// A raw MSR (op 1) of the clean KRC at the start pose with sequence counter `seq`.
    pub fn raw_msr(mut self, seq: u16) -> Self {
        let mut m = Msr::default();
        m.head.send_seq_count = seq;
        m.intf.state = shared_types::fri::FRI_STATE_CMD;
        m.intf.quality = shared_types::fri::FRI_QUALITY_PERFECT;
        m.intf.desired_cmd_sample_time = 0.002;
        m.intf.desired_msr_sample_time = 0.002;
        m.robot.power = 0x7f;
        for (j, q) in THESIS_START_Q_RAD.iter().enumerate() {
            m.data.msr_jnt_pos[j] = *q as f32;
            m.data.cmd_jnt_pos[j] = *q as f32;
        }
        let mut b = [0u8; MSR_SIZE];
        encode_msr(&m, &mut b);
        self.0.push(1);
        self.0.extend(b);
        self
    }
}

/// The seeds of `servo_cycle`.
pub fn servo() -> Vec<(&'static str, Vec<u8>)> {
    let mv = |p: ServoProgram| p.clean(4).trajectory(4, 64, 99, &[0]);
    vec![
        ("move-and-finish", mv(ServoProgram::default()).run(700).0),
        (
            "stop-mid-move-then-ack",
            mv(ServoProgram::default())
                .run(200)
                .stop_request(0)
                .run(300)
                .stop_request(2)
                .trajectory(4, -64, 49, &[0])
                .run(400)
                .0,
        ),
        (
            "quality-bad-mid-move",
            mv(ServoProgram::default())
                .run(200)
                .set(&[1, 1, 0])
                .run(300)
                .set(&[1, 3, 0])
                .run(10)
                .0,
        ),
        (
            "monitor-mode-and-drives-off",
            mv(ServoProgram::default())
                .run(150)
                .set(&[0, 1, 0])
                .run(20)
                .set(&[0, 2, 0])
                .run(20)
                .set(&[2, 0])
                .run(20)
                .0,
        ),
        (
            "guard-trips",
            ServoProgram::default()
                .clean(4)
                .trajectory(4, 64, 99, &[1, 2, 0, 0, 0, 0, 0, 0, 0, 20])
                .run(100)
                .set(&[5, 2, 1, 60])
                .run(200)
                .0,
        ),
        (
            "append-chain-and-keepalive",
            mv(ServoProgram::default())
                .trajectory(5, 32, 49, &[0])
                .run(100)
                .0
                .into_iter()
                .chain([6, 0, 0xe8, 0x03])
                .chain(ServoProgram::default().run(800).0)
                .collect(),
        ),
        (
            "raw-msrs-and-gaps",
            ServoProgram::default()
                .raw_msr(1)
                .raw_msr(2)
                .raw_msr(2)
                .raw_msr(7)
                .clean(8)
                .0
                .into_iter()
                .chain([10, 0xfd, 0xff, 0, 4, 10, 5, 0, 0, 4])
                .collect(),
        ),
        (
            "period-and-jacobian",
            mv(ServoProgram::default())
                .set(&[4, 2])
                .run(100)
                .set(&[7, 1, 64])
                .run(300)
                .0,
        ),
    ]
}

/// The seeds of `pg70_reader`.
pub fn pg70() -> Vec<(&'static str, Vec<u8>)> {
    let id = 12;
    let commands = [
        Command::Reference,
        Command::Stop,
        Command::FastStop,
        Command::Ack,
        Command::MovePos {
            position_mm: 35.0,
            velocity_mm_s: Some(50.0),
            acceleration_mm_s2: Some(200.0),
            current_a: Some(1.5),
        },
        Command::MoveGrip {
            current_a: 2.0,
            velocity_mm_s: Some(20.0),
        },
        Command::MoveCur { current_a: -1.0 },
        Command::GetState {
            period_s: 0.05,
            mode: state_mode::POSITION_VELOCITY_CURRENT,
        },
    ];
    let replies = [
        Reply::Ok { command: 0xB0 },
        Reply::Failed {
            command: 0xB0,
            code: 0x1E,
        },
        Reply::MovePosTime { time_s: 0.4 },
        Reply::PosReached { position_mm: 35.0 },
        Reply::MoveBlocked { position_mm: 12.5 },
        Reply::Error { code: 0xD9 },
        Reply::Warning { code: 0x04 },
        Reply::Info { code: 0x0019 },
        Reply::State {
            position_mm: Some(35.0),
            velocity_mm_s: Some(-3.0),
            current_a: Some(0.7),
            status: 0x11,
            error: 0,
        },
    ];
    let stream = |reader: u8, pacing: u8, frames: &[Frame], noise: &[u8]| {
        let mut v = vec![reader, id, pacing];
        v.extend(noise);
        for f in frames {
            v.extend(f.to_bytes());
        }
        v
    };
    let cmd_frames: Vec<Frame> = commands.iter().map(|c| c.to_frame(id)).collect();
    let reply_frames: Vec<Frame> = replies.iter().map(|r| r.to_frame(id)).collect();
    let other = Frame::new(GROUP_MODULE, 3, &[0xB0, b'O', b'K']).expect("frame");
    let mut torn = reply_frames[2].to_bytes();
    torn.truncate(4);
    vec![
        ("device-commands", stream(2, 0x1f, &cmd_frames, &[])),
        ("host-replies", stream(1, 0x07, &reply_frames, &[])),
        (
            "any-with-noise",
            stream(
                0,
                0x43,
                &reply_frames[..4],
                &[0x05, 0x0c, 0xff, 0x00, 0x07, 0x0c],
            ),
        ),
        ("host-other-module-and-torn", {
            let mut v = stream(1, 0x22, &[other, reply_frames[8]], &torn);
            v.extend(&torn);
            v
        }),
    ]
}

/// The seeds of `config_toml`: the shipped config, an empty file (all defaults) and a few
/// sections alone.
pub fn config(repo: &Path) -> std::io::Result<Vec<(&'static str, Vec<u8>)>> {
    let shipped = std::fs::read(repo.join("config/tidyarm.toml"))?;
    Ok(vec![
        ("shipped", shipped),
        ("empty", Vec::new()),
        (
            "servo-and-limits",
            b"[fri]\nperiod_s = 0.004\n\n[limits]\njoint_margin_rad = 0.1\nqd_max_radps = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]\n\n[servo]\nstop_decel_fraction = 0.5\n"
                .to_vec(),
        ),
    ])
}

/// The seeds of `scenario_toml`: a few shipped scenarios of each kind and one of every shape.
pub fn scenario(repo: &Path) -> std::io::Result<Vec<(&'static str, Vec<u8>)>> {
    let read = |p: &str| std::fs::read(repo.join("scenarios").join(p));
    Ok(vec![
        ("black-block", read("thesis/black-block.toml")?),
        ("pocket-knife", read("thesis/pocket-knife.toml")?),
        ("clutter-tools", read("mpeg7/clutter-tools.toml")?),
        (
            "every-shape-posed",
            br#"[scene]
seed = 7
table_texture = "gravel"
min_gap_m = 0.02

[[object]]
name = "box"
shape = { kind = "box", size_m = [0.05, 0.03] }
height_m = 0.02
mass_kg = 0.05
pose = { x_m = 0.05, y_m = 0.02, yaw_rad = 0.3 }

[[object]]
name = "disc"
shape = { kind = "circle", radius_m = 0.02, segments = 12 }
height_m = 0.01
mass_kg = 0.02
pose = { x_m = -0.05, y_m = 0.0, yaw_rad = 0.0 }

[[object]]
name = "wedge"
shape = { kind = "polygon", points_m = [[0.0, 0.0], [0.04, 0.0], [0.0, 0.03]] }
height_m = 0.015
mass_kg = 0.01
com_offset_m = [0.001, 0.0]
pose = { x_m = 0.0, y_m = -0.06, yaw_rad = -1.0 }
"#
            .to_vec(),
        ),
    ])
}

/// The seeds of `command_bytes`: a stop request and the byte image of trajectories.
pub fn command() -> Vec<(&'static str, Vec<u8>)> {
    let stop = raw_bytes(&StopRequest::new(StopKind::Stop, 7, "supervisor ctl"));
    let prefix = |c: &MotionCommand, period: u8| {
        let n = std::mem::offset_of!(MotionCommand, knots)
            + c.n_knots as usize * std::mem::size_of::<Knot>();
        let mut v = stop.clone();
        v.push(period);
        v.extend(&raw_bytes(c)[..n]);
        v
    };
    let q0 = THESIS_START_Q_RAD;
    let mut q1 = q0;
    q1[3] += 0.1;
    let mut t = MotionCommand::trajectory(1, 5_000_000_000);
    t.push_knot(Knot::new(0.0, q0, [0.0; 7])).expect("knot");
    t.push_knot(Knot::new(1.0, q1, [0.0; 7])).expect("knot");
    let mut a = MotionCommand::append(2, 1, u64::MAX).with_guard(ForceGuard::new(
        guard_axis::Z,
        guard_frame::TOOL,
        8.0,
    ));
    a.has_qdd = 1;
    a.push_knot(Knot::with_qdd(0.0, q1, [0.0; 7], [0.0; 7]))
        .expect("knot");
    a.push_knot(Knot::with_qdd(0.5, q0, [0.0; 7], [0.0; 7]))
        .expect("knot");
    let ka = MotionCommand::keep_alive(3, 1, 9_000_000_000);
    vec![
        ("trajectory", prefix(&t, 0)),
        ("append-quintic-guard", prefix(&a, 1)),
        ("keep-alive", prefix(&ka, 0)),
    ]
}

/// The seeds of `frame_header`.
pub fn frame() -> Vec<(&'static str, Vec<u8>)> {
    use shared_types::frame::{FrameHeader, PixelFormat};
    let mut out = Vec::new();
    for (name, w, h, f, pad) in [
        ("gray-640x480", 640u32, 480u32, PixelFormat::Gray8, 0u32),
        ("bgr-padded", 33, 5, PixelFormat::Bgr8, 5),
        ("yuyv-2x1", 2, 1, PixelFormat::Yuyv, 0),
    ] {
        let mut hd = FrameHeader::new(1, w, h, f);
        hd.stride += pad;
        hd.capture_wall_time_ns = 0;
        let mut v = (hd.byte_len() as u32).to_le_bytes().to_vec();
        v.extend(raw_bytes(&hd));
        out.push((name, v));
    }
    out
}

/// The seeds of `ledger_replay`.
pub fn ledger() -> Vec<(&'static str, Vec<u8>)> {
    let entry = |id: u64| {
        format!(
            r#"{{"id":{id},"x_m":0.01,"y_m":0.02,"w_m":0.1,"h_m":0.02,"grip_axis":1,"height_m":0.02,"grip_width_m":0.021,"place_pose":[0.5,0.1,0.2,0.0,1.0,0.0,0.0],"picked_at_m":[0.03,-0.01],"robot_time_s":{}.5}}"#,
            id * 10
        )
    };
    let journal = [
        r#"{"op":"picking","attempt":0,"at_m":[0.03,-0.01],"robot_time_s":1.0}"#.to_string(),
        format!(r#"{{"op":"in_hand","entry":{}}}"#, entry(0)),
        format!(r#"{{"op":"placed","entry":{}}}"#, entry(1)),
        format!(r#"{{"op":"placed","entry":{}}}"#, entry(2)),
        format!(r#"{{"op":"in_hand","entry":{}}}"#, entry(1)),
        r#"{"op":"removed","id":1,"how":"handed_over"}"#.to_string(),
        r#"{"op":"removed","id":2,"how":"cleared"}"#.to_string(),
        r#"{"op":"removed","id":3}"#.to_string(),
    ]
    .join("\n")
        + "\n";
    let mut torn = journal.clone().into_bytes();
    torn.extend(br#"{"op":"placed","entry":{"id":3,"x_m":0.1"#);
    let mut nul = journal.clone().into_bytes();
    nul.extend([0u8; 24]);
    nul.push(b'\n');
    nul.extend([0u8; 8]);
    vec![
        ("full-cycle", journal.into_bytes()),
        ("torn-tail", torn),
        ("nul-tail", nul),
        ("blank-lines", b"\n  \r\n\t\n".to_vec()),
    ]
}

/// A target's seeds: (file name without the `seed-` prefix, bytes).
pub type Seeds = Vec<(&'static str, Vec<u8>)>;

/// Every target's seeds, by target name.
pub fn all(repo: &Path) -> std::io::Result<Vec<(&'static str, Seeds)>> {
    Ok(vec![
        ("servo_cycle", servo()),
        ("pg70_reader", pg70()),
        ("config_toml", config(repo)?),
        ("scenario_toml", scenario(repo)?),
        ("command_bytes", command()),
        ("frame_header", frame()),
        ("ledger_replay", ledger()),
    ])
}

/// Writes every seed as `DIR/<target>/seed-<name>`; returns how many.
pub fn write_all(repo: &Path, dir: &Path) -> std::io::Result<usize> {
    let mut n = 0;
    for (target, seeds) in all(repo)? {
        let d = dir.join(target);
        std::fs::create_dir_all(&d)?;
        for (name, bytes) in seeds {
            std::fs::write(d.join(format!("seed-{name}")), bytes)?;
            n += 1;
        }
    }
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::targets;

    fn repo() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
    }

    #[test]
    fn every_target_has_seeds_and_every_target_is_seeded() {
        let all = all(&repo()).unwrap();
        let names: Vec<_> = all.iter().map(|(t, _)| *t).collect();
        let targets: Vec<_> = crate::TARGETS.iter().map(|t| t.name).collect();
        assert_eq!(names, targets);
        assert!(all.iter().all(|(_, s)| !s.is_empty()));
    }

    #[test]
    fn servo_seeds_reach_command_mode_and_move() {
        for (name, bytes) in servo() {
            let s = targets::servo::drive(&bytes);
            assert!(s.cycles > 10, "{name}: {s:?}");
            // raw MSRs with gaps never command; a period of 4 ms against the configured 2 ms is
            // outside ±10 %, so the servo refuses those MSRs (BAD_MSR) and holds still
            if name != "raw-msrs-and-gaps" && name != "period-and-jacobian" {
                assert!(s.moving_cycles > 50, "{name} never moved: {s:?}");
                assert!(s.commanding_cycles > 100, "{name}: {s:?}");
            }
        }
        let done = targets::servo::drive(&servo()[0].1);
        assert!(
            done.moving_cycles < done.cycles - 100,
            "the move finishes: {done:?}"
        );
    }

    #[test]
    fn the_seed_journal_replays_to_an_empty_tray_with_three_placements() {
        let (_, full) = &ledger()[0];
        let r = supervisor::app::ledger::Replay::from_bytes(full, Path::new("x")).unwrap();
        assert_eq!(r.records, 8);
        assert!(r.on_tray.is_empty());
        assert_eq!(r.placed_history.len(), 2);
        assert_eq!(r.next_id, 3);
        let (_, torn) = &ledger()[1];
        let t = supervisor::app::ledger::Replay::from_bytes(torn, Path::new("x")).unwrap();
        assert_eq!(t.records, 8);
        assert!(t.torn_bytes > 0);
    }

    #[test]
    fn seed_configs_and_scenes_are_accepted() {
        for (name, text) in config(&repo()).unwrap() {
            let t = std::str::from_utf8(&text).unwrap();
            rt_config::Config::from_toml_str(t, name).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
        let opts = robot_sim::scene::LoadOptions::default();
        for (name, text) in scenario(&repo()).unwrap() {
            let t = std::str::from_utf8(&text).unwrap();
            let r =
                robot_sim::scene::Scene::from_toml_str(t, &repo().join("scenarios/x.toml"), &opts);
            // a crowded scene may find no random poses without the cell's camera view
            use robot_sim::scene::SceneError;
            match r {
                Ok(s) => assert!(!s.objects.is_empty(), "{name}"),
                Err(SceneError::Placement { .. } | SceneError::DatasetMissing { .. }) => {}
                Err(e) => panic!("{name}: {e}"),
            }
        }
    }

    #[test]
    fn seed_commands_validate_and_seed_frames_check() {
        use shared_types::trajectory::{TrajectoryLimits, validate_shape};
        let l = TrajectoryLimits::lbr4_default();
        let kin = shared_types::kinematics::Lbr4::default();
        for (name, bytes) in command().into_iter().take(2) {
            let body = &bytes[std::mem::size_of::<StopRequest>() + 1..];
            // SAFETY: see targets::command.
            let c: MotionCommand = unsafe { crate::input::from_bytes(body) };
            validate_shape(&c, &l, &kin, 0.002).unwrap_or_else(|e| panic!("{name}: {e:?}"));
        }
        for (name, bytes) in frame() {
            let len = u32::from_le_bytes(bytes[..4].try_into().unwrap()) as usize;
            // SAFETY: see targets::frame.
            let h: shared_types::frame::FrameHeader =
                unsafe { crate::input::from_bytes(&bytes[4..]) };
            h.check(len).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }
}
