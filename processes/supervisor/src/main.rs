//! `supervisor`: the tidyarm application process and its tools (subcommands).

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use rt_config::cli::IpcArgs;
use rt_config::lifecycle::{Heartbeat, Notifier};
use shared_types::supervisor::OperatorCommandKind;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;
use supervisor::app::service::{GraspMethod, Lifecycle, Mode, ServiceOptions};
use supervisor::ctl::{CtlAction, CtlOptions, CtlOutcome};

#[derive(Parser)]
#[command(
    name = "supervisor",
    version = shared_types::provenance::VERSION_LINE,
    about = "tidyarm supervisor: the application state machine on a running cell, its operator tools, motion planning tools"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum CalibrateCmd {
    /// Intrinsics, distortion, the hand-eye transform and the table plane from views of a
    /// chessboard lying on the table: the views are listed first (and written to
    /// OUT/calibration-poses.json), the arm moves only after the operator confirms (or with
    /// --yes); writes OUT/calibration.toml (name it in the config: [paths] calibration),
    /// OUT/calibration.md/.json and OUT/calibration-corners.png. On a real cell: T1 mode, the
    /// enabling switch held, the cell clear.
    Camera {
        /// System configuration.
        #[arg(long, default_value = "config/tidyarm.toml")]
        config: PathBuf,
        #[command(flatten)]
        ipc: IpcArgs,
        /// The board: inner corners along x and y and the square size in metres, `NxMxS`
        /// (e.g. 9x6x0.025 for the simulated board).
        #[arg(long, default_value = "9x6x0.025")]
        board: String,
        /// Where the board's centre lies on the table, table frame `X,Y` (m).
        #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.0], allow_negative_numbers = true)]
        board_center: Vec<f64>,
        /// The board's turn about the table normal (rad).
        #[arg(long, default_value_t = 0.0)]
        board_yaw_rad: f64,
        /// Paper or plate thickness (m): the table lies this far below the board's face.
        #[arg(long, default_value_t = 0.0)]
        board_thickness_m: f64,
        /// Number of views.
        #[arg(long, default_value_t = 15)]
        views: usize,
        #[command(flatten)]
        run: CalibrationRunArgs,
    },
    /// The table plane and the tray by guarded touches of the TCP (the table at three or more
    /// points, the tray floor), and the tray's position and turn from a frame taken straight
    /// above it with the calibrated camera. The touches are listed first (and written to
    /// OUT/calibration-touch-points.json); the arm moves only after the operator confirms (or
    /// with --yes). Writes OUT/calibration.toml: the calibration it started from (--calibration,
    /// else the config's [paths] calibration) with [cell.table] T_base_table and [cell.tray]
    /// T_base_tray set; OUT/calibration-touch.md/.json and OUT/calibration-tray.png. On a real
    /// cell: T1 mode, the enabling switch held, the table clear at the touches, the tray empty.
    Touch {
        /// System configuration.
        #[arg(long, default_value = "config/tidyarm.toml")]
        config: PathBuf,
        /// A calibration file (the camera's) loaded over the config; its keys are kept in the
        /// output.
        #[arg(long)]
        calibration: Option<PathBuf>,
        #[command(flatten)]
        ipc: IpcArgs,
        /// Touches on the table (at least 3; more give a residual).
        #[arg(long, default_value_t = 4)]
        table_points: usize,
        /// Touches on the tray floor.
        #[arg(long, default_value_t = 2)]
        tray_points: usize,
        /// Each descent starts this far above the surface's nominal height and ends this far
        /// below it (m).
        #[arg(long, default_value_t = 0.015)]
        search_m: f64,
        /// Speed of the guarded descents (m/s, at most 0.03).
        #[arg(long, default_value_t = 0.01)]
        speed_mps: f64,
        /// The table's touches may lie this far from one plane (m).
        #[arg(long, default_value_t = 0.0015)]
        max_plane_residual_m: f64,
        #[command(flatten)]
        run: CalibrationRunArgs,
    },
}

/// What every calibration on a running cell takes: where it writes, whether it asks, how long
/// the arm rests before a frame counts and how long it waits.
#[derive(Args)]
struct CalibrationRunArgs {
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Move without asking.
    #[arg(long)]
    yes: bool,
    /// Seconds (robot time) the arm rests at a view before its frame counts.
    #[arg(long, default_value_t = 0.3)]
    settle_s: f64,
    /// Seconds (wall) to wait for the servo's first state, a move's end or a frame.
    #[arg(long, default_value_t = 60.0)]
    timeout_s: f64,
}

impl CalibrationRunArgs {
    /// The wait, with both bounds checked.
    fn timeout(&self) -> anyhow::Result<std::time::Duration> {
        if !(self.settle_s.is_finite() && (0.0..=10.0).contains(&self.settle_s)) {
            anyhow::bail!("--settle-s {} is outside 0 ..= 10 s", self.settle_s);
        }
        if !(self.timeout_s.is_finite() && self.timeout_s > 0.0) {
            anyhow::bail!(
                "--timeout-s {} must be a positive number of seconds",
                self.timeout_s
            );
        }
        Ok(std::time::Duration::from_secs_f64(self.timeout_s))
    }
}

/// `NxMxS` → inner corners and square size.
fn parse_board(s: &str) -> anyhow::Result<([u32; 2], f64)> {
    let parts: Vec<&str> = s.split('x').collect();
    let bad = || {
        anyhow::anyhow!(
            "--board {s:?}: expected NxMxS, e.g. 9x6x0.025 (inner corners along x and y, square in m)"
        )
    };
    if parts.len() != 3 {
        return Err(bad());
    }
    let nx: u32 = parts[0].parse().map_err(|_| bad())?;
    let ny: u32 = parts[1].parse().map_err(|_| bad())?;
    let sq: f64 = parts[2].parse().map_err(|_| bad())?;
    Ok(([nx, ny], sq))
}

#[derive(Args, Clone)]
struct AppArgs {
    /// System configuration.
    #[arg(long, default_value = "config/tidyarm.toml")]
    config: PathBuf,
    #[command(flatten)]
    ipc: IpcArgs,
    /// Tray ledger journal (default: [supervisor] ledger_path of the config).
    #[arg(long)]
    ledger: Option<PathBuf>,
    /// Grasp method.
    #[arg(long, value_enum, default_value = "improved")]
    method: GraspMethod,
    /// Stop picking once this many objects are on the tray.
    #[arg(long, default_value_t = 16)]
    max_objects: usize,
    /// Plan from the start frame only (no second frame a stereo baseline away, so no object
    /// heights: the guarded descents start higher).
    #[arg(long)]
    single_frame: bool,
    /// Seconds to wait for the servo's first state and for command mode.
    #[arg(long, default_value_t = 60.0)]
    attach_timeout_s: f64,
    /// A previous run's report.json: the report shows the time per phase against it (`serve`
    /// compares each later run with the one before).
    #[arg(long)]
    compare_with: Option<PathBuf>,
    /// Jogging (`supervisor jog`): TCP speed, m/s (at most 0.05).
    #[arg(long, default_value_t = 0.03)]
    jog_speed_mps: f64,
    /// Jogging: Cartesian step, m (at most 0.010).
    #[arg(long, default_value_t = 0.005)]
    jog_step_m: f64,
    /// Jogging: joint step, rad (at most 0.05).
    #[arg(long, default_value_t = 0.02)]
    jog_joint_step_rad: f64,
}

#[derive(Clone, Copy, ValueEnum)]
enum CtlVerb {
    Status,
    Start,
    Pause,
    Resume,
    Stop,
    Unpack,
    ConfirmCleared,
    Ack,
}

#[derive(Subcommand)]
enum LedgerCmd {
    /// What replaying the journal yields: the objects on the tray, the jaws, the records.
    Show {
        /// The journal.
        file: PathBuf,
        /// JSON on stdout: {"on_tray", "in_hand", "records", "torn_bytes", ...}.
        #[arg(long)]
        json: bool,
        /// Truncate a torn or NUL-filled tail back to the last complete record.
        #[arg(long)]
        repair: bool,
    },
}

#[derive(Subcommand)]
enum Cmd {
    /// One run on the running cell (attached by prefix, the PG70 on gripper.serial_device):
    /// starts at once, writes report.json, report.md and pictures to --out, exits when it ends.
    Run {
        #[command(flatten)]
        app: AppArgs,
        /// Report folder.
        #[arg(long, default_value = "out/run")]
        out: PathBuf,
        /// A name for the run in the report (e.g. the simulated scenario).
        #[arg(long, default_value = "")]
        label: String,
    },
    /// The service (systemd unit): attached to the running cell, idle until `ctl start`; after a
    /// run it waits for the next command. Reports go to --out/run-NNN.
    Serve {
        #[command(flatten)]
        app: AppArgs,
        /// Report folder (default: [supervisor] reports_dir of the config).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Operator control of a running supervisor: status | start | pause | resume | stop |
    /// unpack | confirm-cleared | ack. `stop` also publishes a Stop on robot/stop itself.
    Ctl {
        /// What to do.
        #[arg(value_enum)]
        verb: CtlVerb,
        /// `unpack`: hand over only the tray object with this ledger id.
        #[arg(long)]
        id: Option<u64>,
        /// JSON on stdout.
        #[arg(long)]
        json: bool,
        /// `status`: print every change until SIGINT.
        #[arg(long)]
        watch: bool,
        /// Seconds to wait for the supervisor.
        #[arg(long, default_value_t = 5.0)]
        timeout_s: f64,
        #[command(flatten)]
        ipc: IpcArgs,
    },
    /// The tray ledger journal.
    Ledger {
        #[command(subcommand)]
        cmd: LedgerCmd,
    },
    /// The reachable part of the table in the start view: writes the picture (SVG) and prints
    /// the areas as JSON (`in_view_m2`, `in_view_every_direction_m2`,
    /// `in_view_some_direction_m2`, `in_view_unreachable_m2`, ...). Runs on the config alone.
    Reach {
        /// System configuration.
        #[arg(long, default_value = "config/tidyarm.toml")]
        config: PathBuf,
        /// The picture.
        #[arg(long, default_value = "reach.svg")]
        out: PathBuf,
        /// Grid step on the table, m.
        #[arg(long, default_value_t = 0.01)]
        step_m: f64,
        /// Jaw directions tried over [0, π).
        #[arg(long, default_value_t = 12)]
        directions: u32,
        /// Height of the object grasped, m (default: the height the supervisor assumes for an
        /// object it has none for).
        #[arg(long, default_value_t = supervisor::app::task::UNKNOWN_HEIGHT_M)]
        object_height_m: f64,
    },
    /// Commissioning on a running cell (issue 16 §2): the wrist camera (`camera`), the table
    /// plane and the tray (`touch`).
    Calibrate {
        #[command(subcommand)]
        what: CalibrateCmd,
    },
    /// Commissioning: move the arm hold-to-run and teach the cell's poses (start, handover)
    /// into the calibration file. Commands from stdin, one per line, repeated while held (a
    /// terminal: keys, auto-repeat); see the module docs (`x± y± z± yaw± j1±..j7±`,
    /// `goto start|handover`, `teach start|handover`, `where`, `quit`). On a real cell: KRC in
    /// T1, enabling switch held.
    Jog {
        /// System configuration.
        #[arg(long, default_value = "config/tidyarm.toml")]
        config: PathBuf,
        #[command(flatten)]
        ipc: IpcArgs,
        /// Where `teach` writes (default: the config's [paths] calibration; supervisor serve
        /// reloads it when the config names it, so `goto` goes to the taught pose).
        #[arg(long)]
        calibration: Option<PathBuf>,
        /// Seconds (wall) to wait for the servo's first state.
        #[arg(long, default_value_t = 30.0)]
        timeout_s: f64,
    },
    /// Closed-form vs damped-least-squares IK on random reachable poses; prints JSON.
    IkBench {
        /// Config file (tool transform, limits).
        #[arg(long, default_value = "config/tidyarm.toml")]
        config: PathBuf,
        /// Number of random poses.
        #[arg(long, default_value_t = 2000)]
        poses: usize,
        /// RNG seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

fn service_options(app: AppArgs, out: PathBuf, mode: Mode, label: String) -> ServiceOptions {
    ServiceOptions {
        config: app.config,
        ipc: app.ipc.setup(),
        out,
        ledger: app.ledger,
        mode,
        method: app.method,
        max_objects: app.max_objects,
        stereo: !app.single_frame,
        label,
        attach_timeout: Duration::from_secs_f64(app.attach_timeout_s.max(0.1)),
        compare_with: app.compare_with,
        jog: supervisor::jog::JogLimits {
            speed_mps: app.jog_speed_mps,
            step_m: app.jog_step_m,
            joint_step_rad: app.jog_joint_step_rad,
            ..Default::default()
        },
    }
}

/// Runs the service with systemd's notifications (DESIGN §9): `READY=1` once attached,
/// `WATCHDOG=1` from a helper thread only while the service loop iterates, `STATUS=` with what
/// the machine does, `STOPPING=1` on SIGTERM/SIGINT. Without `NOTIFY_SOCKET` they are no-ops.
fn with_systemd<T>(f: impl FnOnce(&mut dyn FnMut(Lifecycle<'_>)) -> Result<T>) -> Result<T> {
    let notifier = Notifier::from_env();
    let heartbeat = Heartbeat::new();
    let _watchdog = notifier.spawn_watchdog(heartbeat.advanced())?;
    let r = f(&mut |e| match e {
        Lifecycle::Ready => notifier.ready(),
        Lifecycle::Alive => heartbeat.beat(),
        Lifecycle::Status(s) => notifier.status(s),
        Lifecycle::Stopping => notifier.stopping(),
    });
    notifier.stopping();
    r
}

fn run(cmd: Cmd) -> Result<ExitCode> {
    match cmd {
        Cmd::Run { app, out, label } => {
            let opts = service_options(app, out, Mode::Run, label);
            let end = with_systemd(|notify| supervisor::app::service::run(&opts, notify))?;
            if let Some(r) = &end.report {
                println!("{r}");
            }
            Ok(match end.last_run {
                Some(supervisor::app::machine::RunEnd::Faulted(
                    supervisor::app::machine::FaultReason::Signal,
                )) => ExitCode::SUCCESS,
                Some(supervisor::app::machine::RunEnd::Faulted(_)) => ExitCode::from(1),
                _ => ExitCode::SUCCESS,
            })
        }
        Cmd::Serve { app, out } => {
            let out = match out {
                Some(o) => o,
                None => PathBuf::from(rt_config::Config::load(&app.config)?.supervisor.reports_dir),
            };
            let opts = service_options(app, out, Mode::Serve, String::new());
            with_systemd(|notify| supervisor::app::service::run(&opts, notify))?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Ctl {
            verb,
            id,
            json,
            watch,
            timeout_s,
            ipc,
        } => {
            let action = match verb {
                CtlVerb::Status => CtlAction::Status,
                CtlVerb::Start => CtlAction::Command(OperatorCommandKind::Start),
                CtlVerb::Pause => CtlAction::Command(OperatorCommandKind::Pause),
                CtlVerb::Resume => CtlAction::Command(OperatorCommandKind::Resume),
                CtlVerb::Stop => CtlAction::Command(OperatorCommandKind::Stop),
                CtlVerb::Unpack => CtlAction::Command(OperatorCommandKind::Unpack),
                CtlVerb::ConfirmCleared => CtlAction::Command(OperatorCommandKind::ConfirmCleared),
                CtlVerb::Ack => CtlAction::Command(OperatorCommandKind::Ack),
            };
            let o = CtlOptions {
                ipc: ipc.setup(),
                action,
                arg: id.unwrap_or(0),
                json,
                watch,
                timeout: Duration::from_secs_f64(timeout_s.max(0.0)),
            };
            Ok(match supervisor::ctl::run(&o)? {
                CtlOutcome::Ok => ExitCode::SUCCESS,
                CtlOutcome::Refused => ExitCode::from(1),
                CtlOutcome::NoSupervisor => ExitCode::from(69),
            })
        }
        Cmd::Ledger {
            cmd: LedgerCmd::Show { file, json, repair },
        } => {
            let replay = if repair {
                let l = supervisor::app::ledger::Ledger::open(&file)?;
                let mut r = l.replay().clone();
                // What was cut off is reported as it was found.
                r.torn_bytes = supervisor::app::ledger::Replay::read(&file)?.torn_bytes;
                r
            } else {
                supervisor::app::ledger::Replay::read(&file)?
            };
            if json {
                println!("{}", replay.to_json());
            } else {
                println!(
                    "{}: {} record(s), {} object(s) on the tray, jaws {}, torn tail {} byte(s){}",
                    file.display(),
                    replay.records,
                    replay.on_tray.len(),
                    replay
                        .in_hand
                        .as_ref()
                        .map_or("empty".to_string(), |e| format!(
                            "holding {}",
                            if e.id == 0 {
                                "a new object".to_string()
                            } else {
                                format!("tray object {}", e.id)
                            }
                        )),
                    replay.torn_bytes,
                    if repair && replay.torn_bytes > 0 {
                        " (truncated)"
                    } else {
                        ""
                    }
                );
                for e in &replay.on_tray {
                    println!(
                        "  {:>3}: slot ({:.0}, {:.0}) mm, {:.0} × {:.0} mm, height {:.0} mm, held at {:.1} mm",
                        e.id,
                        e.x_m * 1e3,
                        e.y_m * 1e3,
                        e.w_m * 1e3,
                        e.h_m * 1e3,
                        e.height_m * 1e3,
                        e.grip_width_m * 1e3
                    );
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Reach {
            config,
            out,
            step_m,
            directions,
            object_height_m,
        } => {
            if !(step_m.is_finite() && (0.001..=0.2).contains(&step_m)) {
                anyhow::bail!("--step-m {step_m} is outside 0.001 ..= 0.2 m");
            }
            if !(object_height_m.is_finite() && (0.0..=0.5).contains(&object_height_m)) {
                anyhow::bail!("--object-height-m {object_height_m} is outside 0 ..= 0.5 m");
            }
            let cfg = rt_config::Config::load(&config)?;
            let map = supervisor::app::reach::ReachMap::of_config(
                &cfg,
                supervisor::app::reach::ReachOptions {
                    step_m,
                    directions: directions.clamp(1, 360),
                    object_height_m,
                },
            )?;
            plotkit::save(&out, &map.to_svg())
                .with_context(|| format!("unable to write {}", out.display()))?;
            println!("{}", serde_json::to_string(&map.summary())?);
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Calibrate {
            what:
                CalibrateCmd::Camera {
                    config,
                    ipc,
                    board,
                    board_center,
                    board_yaw_rad,
                    board_thickness_m,
                    views,
                    run,
                },
        } => {
            let (inner_corners, square_m) = parse_board(&board)?;
            if board_center.len() != 2 || !board_center.iter().all(|v| v.is_finite()) {
                anyhow::bail!(
                    "--board-center needs two numbers X,Y (m, table frame), got {board_center:?}"
                );
            }
            let board = supervisor::calibrate::Board {
                inner_corners,
                square_m,
                center_m: [board_center[0], board_center[1]],
                yaw_rad: board_yaw_rad,
                thickness_m: board_thickness_m,
            };
            let timeout = run.timeout()?;
            let r = supervisor::calibrate::run::calibrate_camera(
                &supervisor::calibrate::run::CameraCalibrationOptions {
                    config,
                    ipc: ipc.setup(),
                    board,
                    views,
                    out: run.out,
                    yes: run.yes,
                    settle_s: run.settle_s,
                    timeout,
                },
            )?;
            let c = &r.calibration;
            println!(
                "{}",
                serde_json::json!({
                    "calibration_file": r.calibration_file,
                    "rms_px": c.rms_px,
                    "views_used": c.per_view_rms_px.len(),
                    "hand_eye_method": c.hand_eye[0].method,
                    "fx": c.intrinsics.fx, "fy": c.intrinsics.fy,
                    "cx": c.intrinsics.cx, "cy": c.intrinsics.cy,
                })
            );
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Calibrate {
            what:
                CalibrateCmd::Touch {
                    config,
                    calibration,
                    ipc,
                    table_points,
                    tray_points,
                    search_m,
                    speed_mps,
                    max_plane_residual_m,
                    run,
                },
        } => {
            let timeout = run.timeout()?;
            if !(max_plane_residual_m.is_finite() && max_plane_residual_m > 0.0) {
                anyhow::bail!("--max-plane-residual-m {max_plane_residual_m} must be positive");
            }
            let r = supervisor::calibrate::touch_run::calibrate_touch(
                &supervisor::calibrate::touch_run::TouchCalibrationOptions {
                    config,
                    calibration,
                    ipc: ipc.setup(),
                    touch: supervisor::calibrate::touch::TouchOptions {
                        table_points,
                        tray_points,
                        search_m,
                        ..Default::default()
                    },
                    speed_mps,
                    max_plane_residual_m,
                    max_floor_spread_m: 0.002,
                    out: run.out,
                    yes: run.yes,
                    settle_s: run.settle_s,
                    timeout,
                },
            )?;
            println!(
                "{}",
                serde_json::json!({
                    "calibration_file": r.calibration_file,
                    "table_touches": r.table_touches.len(),
                    "plane_max_residual_mm": r.plane.max_residual_m() * 1e3,
                    "T_base_table": r.t_base_table,
                    "tray_floor_z_m": r.tray_floor_z_m,
                    "T_base_tray": r.t_base_tray,
                })
            );
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Jog {
            config,
            ipc,
            calibration,
            timeout_s,
        } => {
            if !(timeout_s.is_finite() && timeout_s > 0.0) {
                anyhow::bail!("--timeout-s {timeout_s} must be a positive number of seconds");
            }
            supervisor::jog::run(&supervisor::jog::JogOptions {
                config,
                ipc: ipc.setup(),
                calibration,
                timeout: std::time::Duration::from_secs_f64(timeout_s),
            })?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::IkBench {
            config,
            poses,
            seed,
        } => {
            let r = supervisor::motion::ikbench::run(&config, poses, seed)?;
            println!("{}", serde_json::to_string(&r)?);
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn main() -> ExitCode {
    let cli: Cli = rt_config::cli::parse();
    let mut code = None;
    // logging, the final error and its exit code (78 config, 69 unavailable, 1) as DESIGN §9 says
    let failed = rt_config::lifecycle::run_main("supervisor", || {
        code = Some(run(cli.cmd)?);
        Ok(())
    });
    code.unwrap_or(failed)
}
