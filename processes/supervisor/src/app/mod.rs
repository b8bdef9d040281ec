//! The supervisor's application (DESIGN.md §1, thesis §4.1.3): the state machine that looks at
//! the table from the start pose, asks the planner for a grasp and a tray slot, grasps with a
//! guarded descent and the PG70, places with a guarded descent and opens 2 mm, returns to look
//! again, and once the table is clear (or the tray full) unpacks the tray object by object to
//! the handover pose, where it lets go when the person pulls. Every placement and removal is
//! journalled in the tray ledger before the robot acts on the next step.
//!
//! `supervisor run --sim` starts the whole simulated cell (robot-sim in lockstep, fri-servo,
//! camera-grabber, planner) as child processes on a private iceoryx2 prefix.

pub mod ledger;
pub mod report;

use anyhow::{Context, Result, anyhow, bail};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rt_config::Config;
use shared_types::frame::{FrameSubscriber, frame_subscriber, open_camera_frame};
use shared_types::grasp::{
    GRASP_FLAG_TWO_FRAMES, GRASP_METHOD_IMPROVED, GRASP_METHOD_THESIS, GraspCandidate,
    GraspRequest, GraspResponse, GraspStatus, open_planner_grasp,
};
use shared_types::kinematics::JointVector;
use shared_types::pg70::Reply;
use shared_types::place::{
    CLEARANCE_CONFIG, PLACE_MAX_BOXES, PlaceObject, PlaceRequest, PlaceResponse, PlaceStatus,
    PlacedBox, open_planner_place,
};
use shared_types::state::RobotState;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::gripper::{DriverConfig, Gripper};
use crate::motion::bench::{self, BenchOptions, Executor, Sample};
use crate::motion::collision::HeldObject;
use crate::motion::live::{ChildProc, LiveRun, sibling_binary};
use crate::motion::plan::{MoveRequest, PlannedMove, Planner};
use crate::motion::sequence::{SequenceGeometry, SequenceMove, jaw_yaw, nearest_equivalent_yaw};
use ledger::{Ledger, LedgerEntry};
use report::{ObjectRow, Phase, RunReport};

/// Options of `supervisor run`.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Config file.
    pub config: PathBuf,
    /// Scenario for robot-sim (objects on the table).
    pub scenario: PathBuf,
    /// Output directory (report, logs, ledger).
    pub out: PathBuf,
    /// iceoryx2 prefix (default: unique per process).
    pub prefix: Option<String>,
    /// Grasp method (`thesis` or `improved`).
    pub method: String,
    /// Stop picking after this many objects on the tray.
    pub max_objects: usize,
    /// Tray ledger (default: `ledger.jsonl` in `out`, started empty like the simulated tray).
    pub ledger: Option<PathBuf>,
    /// Take a second frame a stereo baseline away for the objects' heights.
    pub stereo: bool,
}

/// Jaw gap on each side of the object while approaching it on the table, m.
const TABLE_JAW_GAP_M: f64 = 0.008;
/// Jaw gaps on each side tried in turn when regrasping on the tray (the packer keeps one jaw
/// thickness plus `place.regrasp_margin_m` beside the box along its grip axis; the thesis
/// opened 2 mm to let go), m.
const TRAY_JAW_GAPS_M: [f64; 2] = [0.003, 0.0015];
/// Object height assumed when the planner has no estimate (the guarded segment starts above
/// it), m.
const UNKNOWN_HEIGHT_M: f64 = 0.06;
/// A guard that stops this far above the expected table contact landed on something else, m.
const LANDED_HIGH_M: f64 = 0.006;
/// The jaws closed to less than this: nothing between them, m.
const EMPTY_JAWS_M: f64 = 0.002;
/// Force along the tool axis at the handover that means "the person pulls", N.
const PULL_THRESHOLD_N: f64 = 10.0;
/// Robot time the robot waits at the handover for the person, s.
const HANDOVER_WAIT_S: f64 = 30.0;
/// Transfers pass this far above the tallest object seen, m.
const TRAVEL_CLEARANCE_M: f64 = 0.02;
/// Candidates this close (table frame) to a grasp that failed are not tried again, m.
const FAILED_GRASP_RADIUS_M: f64 = 0.02;
/// Consecutive failed attempts after which picking stops.
const MAX_FAILED_ATTEMPTS: usize = 3;

struct Cell<'a> {
    cfg: &'a Config,
    planner: Planner,
    geo: SequenceGeometry,
    live: LiveRun,
    drv: Gripper,
    grasp_client: iceoryx2::port::client::Client<ipc::Service, GraspRequest, (), GraspResponse, ()>,
    frames: FrameSubscriber,
    place_client: iceoryx2::port::client::Client<ipc::Service, PlaceRequest, (), PlaceResponse, ()>,
    q: JointVector,
    next_request: u64,
    samples: Vec<Sample>,
    phases: Vec<Phase>,
    rejections: u64,
    overrides: u64,
    start_psi: f64,
    method: u32,
    /// The tallest object height seen (planner estimates, ledger), m.
    tallest_m: f64,
}

use iceoryx2::prelude::ipc;

impl Cell<'_> {
    fn now_s(&mut self) -> f64 {
        let s = self.live.poll();
        s.map_or(0.0, |s| self.live.t(&s))
    }

    fn phase<T>(
        &mut self,
        name: &str,
        object: Option<usize>,
        f: impl FnOnce(&mut Self) -> Result<T>,
    ) -> Result<T> {
        let t0 = self.now_s();
        let w0 = Instant::now();
        eprintln!("supervisor: [{t0:8.3} s] {name}");
        let r = f(self);
        let t1 = self.now_s();
        self.phases.push(Phase {
            name: name.to_string(),
            object,
            start_s: t0,
            end_s: t1,
            wall_ms: w0.elapsed().as_secs_f64() * 1e3,
            ok: r.is_ok(),
        });
        r
    }

    /// Plans a move from the current joints (a retry that starts where its first waypoint is
    /// loses that zero-length segment).
    fn plan(&self, mut m: SequenceMove) -> Result<(PlannedMove, SequenceMove)> {
        m.drop_coincident_waypoints(Some(&self.planner.ik.arm().fk_tool(&self.q)));
        if m.ends_at_start {
            m.request.end_psi = Some(self.start_psi);
        }
        let mv = self
            .planner
            .plan(&self.q, &m.request)
            .with_context(|| format!("planning move {}", m.request.name))?;
        Ok((mv, m))
    }

    /// Executes a planned move on the robot.
    fn run(&mut self, (mv, m): (PlannedMove, SequenceMove)) -> Result<bench::Executed> {
        let ex = self.live.execute(&mv, &m, 0.0)?;
        self.q = ex.end_q;
        self.samples.extend(ex.samples.iter().copied());
        self.rejections += ex.rejections;
        self.overrides += ex.speed_override_cycles;
        Ok(ex)
    }

    /// Plans and executes a move from the current joints.
    fn execute(&mut self, m: SequenceMove) -> Result<bench::Executed> {
        let planned = self.plan(m)?;
        self.run(planned)
    }

    /// Ticks the lockstep clock until the gripper reports what `pred` accepts.
    fn gripper_until<T>(
        &mut self,
        what: &str,
        mut pred: impl FnMut(&Reply) -> Option<T>,
    ) -> Result<T> {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            for r in self.drv.take_events() {
                if let Some(v) = pred(&r) {
                    return Ok(v);
                }
            }
            for r in self.drv.poll(Duration::from_millis(1))? {
                if let Some(v) = pred(&r) {
                    return Ok(v);
                }
            }
            if Instant::now() > deadline {
                bail!("unable to {what} since the PG70 reported no end of motion within 60 s");
            }
            self.live.tick();
        }
    }

    /// Drops gripper messages that arrived before the next command (a late impulse of the
    /// previous motion must not end the next one).
    fn drain_gripper(&mut self) -> Result<()> {
        let _ = self.drv.take_events();
        while !self.drv.poll(Duration::ZERO)?.is_empty() {}
        Ok(())
    }

    /// Moves the jaws to `opening_m` and waits for the end of the motion.
    fn jaws_to(&mut self, opening_m: f64) -> Result<f64> {
        let o = opening_m.clamp(0.0, self.cfg.gripper.opening_max_m);
        self.drain_gripper()?;
        self.drv.move_to(o, None, None)?;
        self.gripper_until(&format!("open the jaws to {o:.3} m"), |r| match r {
            Reply::PosReached { position_mm } | Reply::MoveBlocked { position_mm } => {
                Some(f64::from(*position_mm) * 1e-3)
            }
            _ => None,
        })
    }

    /// Grips; `Ok(width)` when blocked by an object, `Ok(0.0..EMPTY)` when the jaws closed.
    fn grip(&mut self) -> Result<f64> {
        self.drain_gripper()?;
        self.drv.grip(self.cfg.gripper.grip_force_n, None)?;
        self.gripper_until("grip", |r| match r {
            Reply::MoveBlocked { position_mm } | Reply::PosReached { position_mm } => {
                Some(f64::from(*position_mm) * 1e-3)
            }
            _ => None,
        })
    }

    fn request_id(&mut self) -> u64 {
        self.next_request += 1;
        self.next_request
    }

    /// A grasp plan of a frame taken at rest at or after `after_s` (robot time).
    /// The sequence number of the first camera frame captured at or after `after_s` (robot
    /// time), letting robot time run until the camera delivers one.
    fn fresh_frame(&mut self, after_s: f64) -> Result<u64> {
        let t0 = self.live.t0_ns();
        let deadline = Instant::now() + Duration::from_secs(120);
        loop {
            let mut fresh = None;
            while let Some(f) = self
                .frames
                .receive()
                .map_err(|e| anyhow!("unable to receive camera/frame since {e:?}"))?
            {
                let h = *f.user_header();
                let t = h.capture_robot_time_ns.saturating_sub(t0) as f64 * 1e-9;
                if t + 1e-9 >= after_s && fresh.is_none() {
                    fresh = Some(h.seq);
                }
            }
            if let Some(seq) = fresh {
                return Ok(seq);
            }
            if Instant::now() > deadline {
                bail!(
                    "unable to look at the table since no camera frame arrived within 120 s of wall time"
                );
            }
            self.live.tick();
        }
    }

    /// A grasp plan of the first frame taken at rest at or after `after_s` (robot time), with
    /// `earlier` (a frame from a pose a baseline away) as the second frame for the heights.
    fn plan_grasp(&mut self, after_s: f64, earlier: Option<u64>) -> Result<(GraspResponse, u64)> {
        let seq = self.fresh_frame(after_s)?;
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let s = self.live.poll().ok_or_else(|| anyhow!("no robot state"))?;
            let req = GraspRequest {
                request_id: self.request_id(),
                robot_time_ns: s.robot_time_ns,
                wall_time_ns: shared_types::clock::monotonic_ns(),
                frame_seq: seq,
                flags: earlier.map_or(0, |_| GRASP_FLAG_TWO_FRAMES),
                frame2_seq: earlier.unwrap_or(0),
                method: self.method,
            };
            let pending = self
                .grasp_client
                .send_copy(req)
                .map_err(|e| anyhow!("unable to send a planner/grasp request since {e:?}"))?;
            let asked = Instant::now();
            let mut answer = None;
            while answer.is_none() && asked.elapsed() < Duration::from_secs(10) {
                answer = pending
                    .receive()
                    .map_err(|e| {
                        anyhow!("unable to receive the planner/grasp response since {e:?}")
                    })?
                    .map(|r| *r.payload());
                if answer.is_none() {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
            match answer {
                Some(r) if r.status() == Some(GraspStatus::FrameGone) && r.newest_seq > seq => {
                    bail!(
                        "unable to plan a grasp since the planner no longer holds frame {seq} (it holds {}..={})",
                        r.oldest_seq,
                        r.newest_seq
                    );
                }
                // The planner may not have taken the frame off camera/frame yet.
                Some(r) if r.status() == Some(GraspStatus::FrameGone) => {}
                Some(r) => return Ok((r, seq)),
                None => {}
            }
            if Instant::now() > deadline {
                bail!(
                    "unable to plan a grasp since planner/grasp gave no answer for frame {seq} within 30 s"
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn plan_place(&mut self, ledger: &Ledger, object: PlaceObject) -> Result<PlaceResponse> {
        let mut req = PlaceRequest {
            request_id: self.request_id(),
            clearance: CLEARANCE_CONFIG,
            object,
            ..PlaceRequest::default()
        };
        let placed = ledger.entries();
        if placed.len() > PLACE_MAX_BOXES {
            bail!(
                "unable to plan a placement since the ledger lists {} boxes (at most {PLACE_MAX_BOXES})",
                placed.len()
            );
        }
        for (i, e) in placed.iter().enumerate() {
            req.placed[i] = PlacedBox {
                x_m: e.x_m,
                y_m: e.y_m,
                w_m: e.w_m,
                h_m: e.h_m,
                grip_axis: e.grip_axis,
                _pad: 0,
            };
        }
        req.n_placed = placed.len() as u32;
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let pending = self
                .place_client
                .send_copy(req)
                .map_err(|e| anyhow!("unable to send a planner/place request since {e:?}"))?;
            let asked = Instant::now();
            while asked.elapsed() < Duration::from_secs(2) {
                if let Some(r) = pending.receive().map_err(|e| {
                    anyhow!("unable to receive the planner/place response since {e:?}")
                })? {
                    return Ok(*r.payload());
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            if Instant::now() > deadline {
                bail!("unable to plan a placement since planner/place did not answer within 30 s");
            }
        }
    }

    fn state(&mut self) -> Result<RobotState> {
        self.live.poll().ok_or_else(|| anyhow!("no robot state"))
    }

    fn return_to_start(&mut self, name: &str, object: Option<usize>, lift_off: bool) -> Result<()> {
        let here = self.planner.ik.arm().fk_tool(&self.q);
        let travel_z = self.travel_z();
        let up = SequenceGeometry::above(&here, (travel_z - here.translation.z).max(0.0));
        let mut wps = Vec::new();
        if (up.translation.vector - here.translation.vector).norm() > 1e-3 {
            wps.push(self.geo.wp(up));
        }
        wps.push(self.geo.sharp(self.geo.start));
        let labels = (0..wps.len())
            .map(|_| "back to start".to_string())
            .collect();
        let m = SequenceMove {
            request: MoveRequest {
                name: name.into(),
                waypoints: wps,
                labels,
                guarded_from: None,
                slow_speed_mps: self.geo.guarded_speed_mps,
                guard: None,
                held: None,
                end_psi: None,
                lift_off_m: if lift_off { self.geo.lift_off_m() } else { 0.0 },
                finger_half_span_m: Some(
                    0.5 * self.cfg.gripper.opening_max_m + self.cfg.gripper.finger_thickness_m,
                ),
            },
            contact: None,
            ends_at_start: true,
            thesis_moves: vec![],
        };
        self.phase(name, object, |c| c.execute(m).map(|_| ()))
    }

    /// Transfer height: the configured travel height, or higher above the tallest object
    /// seen on the table or journalled on the tray.
    fn travel_z(&self) -> f64 {
        let floor = self.geo.tray.translation.z;
        let table = self.geo.table.translation.z;
        floor.max(table)
            + self
                .geo
                .travel_height_m
                .max(self.tallest_m + TRAVEL_CLEARANCE_M)
    }
}

fn pose7(p: &[f64; 7]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(p[6], p[3], p[4], p[5])),
    )
}

/// A grasp the arm can execute: the object, the candidate and the tool pose at the table.
#[derive(Debug, Clone, Copy)]
struct Choice {
    object: usize,
    candidate: GraspCandidate,
    /// Tool pose with the jaw tips on the table.
    pose: Isometry3<f64>,
    /// Rank among the plan's candidates (0 = the planner's own choice).
    rank: usize,
}

/// The planner's selected grasp if the arm reaches it (at the table, at the start of the
/// guarded segment and at travel height) in the task configuration, else the best-scored
/// reachable candidate of any object; each with the jaw direction nearer the start's
/// first and the other one (yaw + π, the same grasp) second.
fn choose_grasp(
    cell: &Cell<'_>,
    r: &GraspResponse,
    exclude: &[usize],
    failed_at: &[[f64; 2]],
) -> Option<Choice> {
    let mut cands: Vec<(usize, GraspCandidate)> = vec![(r.selected_object as usize, r.selected)];
    let mut rest: Vec<(usize, GraspCandidate)> = r
        .objects()
        .iter()
        .enumerate()
        .flat_map(|(i, o)| {
            o.candidates[..(o.n_candidates as usize).min(o.candidates.len())]
                .iter()
                .map(move |c| (i, *c))
        })
        .filter(|(_, c)| c.x_m.is_finite() && c.y_m.is_finite() && c.yaw_rad.is_finite())
        .collect();
    rest.sort_by(|a, b| b.1.score.total_cmp(&a.1.score));
    cands.extend(rest);
    let table_z = cell.geo.table.translation.z;
    let ref_yaw = jaw_yaw(&cell.geo.start);
    let reach = |p: &Isometry3<f64>| {
        cell.planner
            .ik
            .family(p, cell.planner.gc)
            .ok()
            .and_then(|f| f.best())
            .is_some()
    };
    for (rank, (object, c)) in cands.into_iter().enumerate() {
        // Not an excluded object, and not where a grasp already failed (the same plan would
        // fail again).
        let near_failure = failed_at
            .iter()
            .any(|p| (p[0] - c.x_m).hypot(p[1] - c.y_m) < FAILED_GRASP_RADIUS_M);
        if exclude.contains(&object) || near_failure {
            continue;
        }
        let h = r
            .objects()
            .get(object)
            .map(|o| o.height_m)
            .filter(|h| h.is_finite() && *h > 1e-3)
            .unwrap_or(UNKNOWN_HEIGHT_M);
        let centre = cell.geo.table * nalgebra::Point3::new(c.x_m, c.y_m, 0.0);
        let centre = Vector3::new(centre.x, centre.y, table_z);
        let yaw0 = jaw_yaw(&crate::motion::sequence::down_pose(
            &cell.geo.table,
            centre,
            c.yaw_rad,
        ));
        let near = nearest_equivalent_yaw(yaw0, ref_yaw);
        for yaw in [near, near + std::f64::consts::PI] {
            let pose = crate::motion::sequence::down_pose(&Isometry3::identity(), centre, yaw);
            let approach = h + cell.geo.guarded_clearance_m + cell.geo.pre_approach_m;
            if [
                -cell.geo.overtravel_m,
                0.0,
                approach,
                cell.geo.travel_height_m.max(approach),
            ]
            .iter()
            .all(|dz| reach(&SequenceGeometry::above(&pose, *dz)))
            {
                return Some(Choice {
                    object,
                    candidate: c,
                    pose,
                    rank,
                });
            }
        }
    }
    None
}

/// The table-frame model of the chosen object for `planner/place`.
fn place_object(r: &GraspResponse, choice: &Choice) -> Result<(PlaceObject, f64, [f64; 2])> {
    let objs = r.objects();
    let o = objs.get(choice.object).ok_or_else(|| {
        anyhow!(
            "the grasp plan has no object {} (of {})",
            choice.object,
            objs.len()
        )
    })?;
    let c: Vec<[f64; 2]> = (0..4)
        .map(|i| [o.box_table_m[2 * i], o.box_table_m[2 * i + 1]])
        .collect();
    let d01 = [c[1][0] - c[0][0], c[1][1] - c[0][1]];
    let d12 = [c[2][0] - c[1][0], c[2][1] - c[1][1]];
    let size = [d01[0].hypot(d01[1]), d12[0].hypot(d12[1])];
    if !(size[0] > 1e-4 && size[1] > 1e-4) {
        bail!(
            "the grasp plan's min-area box of object {} is degenerate ({size:?})",
            r.selected_object
        );
    }
    let center = [
        0.25 * c.iter().map(|p| p[0]).sum::<f64>(),
        0.25 * c.iter().map(|p| p[1]).sum::<f64>(),
    ];
    Ok((
        PlaceObject {
            center_m: center,
            size_m: size,
            angle_rad: d01[1].atan2(d01[0]),
            grasp_point_m: [choice.candidate.x_m, choice.candidate.y_m],
            grasp_yaw_rad: choice.candidate.yaw_rad,
            grasp_height_m: 0.0,
        },
        if o.height_m.is_finite() {
            o.height_m.max(0.0)
        } else {
            0.0
        },
        [size[0].max(size[1]), size[0].min(size[1])],
    ))
}

/// Runs the whole cell and writes the report.
pub fn run(opts: &RunOptions) -> Result<RunReport> {
    let cfg =
        Config::load(&opts.config).with_context(|| format!("loading {}", opts.config.display()))?;
    let method = match opts.method.as_str() {
        "thesis" => GRASP_METHOD_THESIS,
        "improved" => GRASP_METHOD_IMPROVED,
        m => bail!("unable to run since --method {m} is neither thesis nor improved"),
    };
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let scenario = opts
        .scenario
        .canonicalize()
        .with_context(|| format!("unable to read the scenario {}", opts.scenario.display()))?;
    let ledger_path = opts
        .ledger
        .clone()
        .unwrap_or_else(|| opts.out.join("ledger.jsonl"));
    if opts.ledger.is_none() {
        // The simulated tray starts empty; so does the run's own ledger.
        let _ = std::fs::remove_file(&ledger_path);
    }
    let mut ledger = Ledger::open(&ledger_path)?;
    // The planner writes this run's grasp overlays here.
    let _ = std::fs::remove_dir_all(opts.out.join("overlays"));
    let wall0 = Instant::now();
    let planner = bench::planner(&cfg, None);
    let arm = *planner.ik.arm();
    let geo = bench::geometry(&cfg, &arm);
    let bopts = BenchOptions::live(&opts.config, &opts.out, opts.prefix.clone());
    let mut live = LiveRun::start_with(
        &bopts,
        &cfg,
        &["--scenario".into(), scenario.to_string_lossy().into()],
    )?;
    let pty = live.sim_json("gripper_pty", Duration::from_secs(30))?["gripper_pty"]
        .as_str()
        .ok_or_else(|| anyhow!("robot-sim printed a gripper_pty that is not a path"))?
        .to_string();
    let prefix = live.prefix().to_string();
    let config = opts.config.to_string_lossy().to_string();
    let mut grabber = ChildProc::spawn(
        "camera-grabber",
        &sibling_binary("camera-grabber")?,
        &[
            "run", "--config", &config, "--source", "sim", "--prefix", &prefix,
        ]
        .map(String::from),
        &opts.out.join("camera-grabber.log"),
    )?;
    let mut planner_proc = ChildProc::spawn(
        "planner",
        &sibling_binary("planner")?,
        &[
            "serve",
            "--config",
            &config,
            "--prefix",
            &prefix,
            "--method",
            &opts.method,
            "--overlay-dir",
            &opts.out.join("overlays").to_string_lossy(),
        ]
        .map(String::from),
        &opts.out.join("planner.log"),
    )?;
    let grasp_svc = open_planner_grasp(live.node()).map_err(|e| anyhow!("{e}"))?;
    let place_svc = open_planner_place(live.node()).map_err(|e| anyhow!("{e}"))?;
    let grasp_client = grasp_svc
        .client_builder()
        .create()
        .map_err(|e| anyhow!("unable to create the planner/grasp client since {e:?}"))?;
    let place_client = place_svc
        .client_builder()
        .create()
        .map_err(|e| anyhow!("unable to create the planner/place client since {e:?}"))?;
    let frames_svc = open_camera_frame(live.node()).map_err(|e| anyhow!("{e}"))?;
    let frames = frame_subscriber(&frames_svc).map_err(|e| anyhow!("{e}"))?;
    let drv = Gripper::open(&pty, DriverConfig::from_config(&cfg))?;
    let start_psi = planner
        .ik
        .arm_angle(&cfg.cell.start_q_rad)
        .map_err(|e| anyhow!("{e}"))?
        .0;
    let mut cell = Cell {
        cfg: &cfg,
        planner,
        geo,
        live,
        drv,
        grasp_client,
        frames,
        place_client,
        q: cfg.cell.start_q_rad,
        next_request: 0,
        samples: Vec::new(),
        phases: Vec::new(),
        rejections: 0,
        overrides: 0,
        start_psi,
        method,
        tallest_m: 0.0,
    };
    let mut rows = Vec::new();
    let stop_reason = match run_cell(&mut cell, &mut ledger, opts, &mut rows) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("supervisor: run failed: {e:#}");
            format!("error: {e:#}")
        }
    };
    let end_s = cell.now_s();
    grabber.terminate();
    planner_proc.terminate();
    cell.live.shutdown();
    let report = RunReport::new(
        &opts.scenario,
        &opts.method,
        rows,
        std::mem::take(&mut cell.phases),
        end_s,
        wall0.elapsed().as_secs_f64(),
        cell.rejections,
        cell.overrides,
        ledger.entries().len(),
        stop_reason,
    );
    report.write(
        &opts.out,
        &cell.samples,
        &cfg,
        &ledger_history(&ledger_path),
    )?;
    Ok(report)
}

/// Every placement the ledger ever journalled (for the tray picture).
fn ledger_history(path: &Path) -> Vec<LedgerEntry> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["op"] == "placed")
        .filter_map(|v| serde_json::from_value(v["entry"].clone()).ok())
        .collect()
}

/// The state machine: pick and place until the table is clear, the tray is full or
/// `max_objects` are on the tray; then unpack everything to the handover.
fn run_cell(
    cell: &mut Cell<'_>,
    ledger: &mut Ledger,
    opts: &RunOptions,
    rows: &mut Vec<ObjectRow>,
) -> Result<String> {
    cell.phase("reference the gripper", None, |c| {
        c.drv.reference()?;
        c.gripper_until("reference the PG70", |r| {
            matches!(r, Reply::PosReached { .. }).then_some(())
        })
    })?;
    let mut failed_in_a_row = 0;
    let mut failed_at: Vec<[f64; 2]> = Vec::new();
    let stop_reason;
    let mut at_rest_s = cell.now_s();
    loop {
        if ledger.entries().len() >= opts.max_objects {
            stop_reason = format!(
                "{} objects on the tray (--max-objects)",
                ledger.entries().len()
            );
            break;
        }
        if failed_in_a_row >= MAX_FAILED_ATTEMPTS {
            stop_reason = format!("{MAX_FAILED_ATTEMPTS} failed attempts in a row");
            break;
        }
        let index = rows.len();
        let (first, first_seq) = cell.phase("look and plan a grasp", Some(index), |c| {
            c.plan_grasp(at_rest_s + 0.05, None)
        })?;
        let plan = if opts.stereo && first.status() == Some(GraspStatus::Planned) {
            // Heights from parallax: a second frame from the start pose shifted by the
            // stereo baseline along the camera's x axis (as eval-grasp renders it).
            let cam_x = (cell.planner.ik.arm().fk_flange(&cell.cfg.cell.start_q_rad)
                * cell.cfg.camera.t_flange_camera.isometry())
            .rotation
                * Vector3::x();
            let mut shifted = cell.geo.start;
            shifted.translation.vector += cam_x * cell.cfg.grasp.stereo_baseline_m;
            let m = SequenceMove {
                request: MoveRequest {
                    name: "stereo shift".into(),
                    waypoints: vec![cell.geo.sharp(shifted)],
                    labels: vec!["camera baseline".into()],
                    guarded_from: None,
                    slow_speed_mps: cell.geo.guarded_speed_mps,
                    guard: None,
                    held: None,
                    end_psi: None,
                    lift_off_m: 0.0,
                    finger_half_span_m: None,
                },
                contact: None,
                ends_at_start: false,
                thesis_moves: vec![],
            };
            cell.phase("stereo shift of the camera", Some(index), |c| {
                c.execute(m).map(|_| ())
            })?;
            let rest = cell.now_s();
            let (two, _) = cell.phase("look again, plan with two frames", Some(index), |c| {
                c.plan_grasp(rest + 0.05, Some(first_seq))
            })?;
            if two.status() == Some(GraspStatus::Planned) {
                two
            } else {
                eprintln!(
                    "supervisor: the two-frame plan failed ({}); using the first frame's",
                    two.reason_text()
                );
                first
            }
        } else {
            first
        };
        match plan.status() {
            Some(GraspStatus::Planned) => {}
            _ => {
                stop_reason = format!("no grasp planned: {}", plan.reason_text());
                break;
            }
        }
        let seen = plan
            .objects()
            .iter()
            .map(|o| o.height_m)
            .filter(|h| h.is_finite() && *h < 0.3)
            .fold(0.0, f64::max);
        cell.tallest_m = cell.tallest_m.max(seen);
        // The best reachable grasp whose object still fits on the tray (`[place] mode =
        // skip`: an object that fits nowhere stays on the table and the others are tried).
        let mut too_big = Vec::new();
        let chosen = loop {
            let Some(choice) = choose_grasp(cell, &plan, &too_big, &failed_at) else {
                break None;
            };
            let (object, height_est, [length, _]) = place_object(&plan, &choice)?;
            let placement = cell.phase("plan the placement", Some(index), |c| {
                c.plan_place(ledger, object)
            })?;
            if placement.status() == Some(PlaceStatus::Placed) {
                break Some((choice, height_est, length, placement));
            }
            eprintln!(
                "supervisor: object {} fits nowhere on the tray ({}); trying another",
                choice.object,
                placement.reason_text()
            );
            too_big.push(choice.object);
            if cell.cfg.place.mode == "stop" {
                break None;
            }
        };
        let Some((choice, height_est, length, placement)) = chosen else {
            stop_reason = if too_big.is_empty() {
                format!(
                    "none of the {} objects' planned grasps is reachable in the task configuration {} and away from the {} failed grasp(s)",
                    plan.n_objects,
                    cell.planner.gc,
                    failed_at.len()
                )
            } else {
                format!(
                    "tray full: {} reachable object(s) on the table fit nowhere on the tray",
                    too_big.len()
                )
            };
            break;
        };
        let mut row = ObjectRow::from_plans(
            index,
            &plan,
            &choice.candidate,
            choice.rank,
            &placement,
            height_est,
        );
        row.overlay = format!("overlays/grasp-{}.png", plan.request_id);
        let outcome = pick_and_place(
            cell, ledger, &choice, &placement, height_est, length, &mut row,
        );
        match outcome {
            Ok(true) => failed_in_a_row = 0,
            Ok(false) => {
                failed_in_a_row += 1;
                failed_at.push([choice.candidate.x_m, choice.candidate.y_m]);
            }
            Err(e) => {
                row.outcome = format!("error: {e:#}");
                rows.push(row);
                return Err(e);
            }
        }
        rows.push(row);
        at_rest_s = cell.now_s();
    }
    eprintln!("supervisor: picking stopped: {stop_reason}");
    // Unpack in placement order.
    let entries: Vec<LedgerEntry> = ledger.entries().to_vec();
    for e in entries {
        let row = rows.iter_mut().find(|r| r.ledger_id == Some(e.id));
        let index = row.as_ref().map(|r| r.index);
        cell.tallest_m = cell.tallest_m.max(e.height_m);
        let res = unpack(cell, ledger, &e, index);
        if let Some(r) = row {
            r.handed_over = res.is_ok();
            if let Err(err) = &res {
                r.outcome = format!("{}; unpack failed: {err:#}", r.outcome);
            }
        }
        if let Err(err) = res {
            // Left on the tray (the ledger still lists it); back to the start and go on.
            eprintln!(
                "supervisor: ledger entry {} stays on the tray: {err:#}",
                e.id
            );
            cell.phase("open the jaws", index, |c| {
                c.jaws_to(c.cfg.gripper.opening_max_m)
            })?;
            cell.return_to_start("back to start (recover)", index, true)?;
        }
    }
    if !ledger.entries().is_empty() || cell.q != cell.cfg.cell.start_q_rad {
        cell.return_to_start("back to start", None, false)?;
    }
    Ok(stop_reason)
}

/// One pick and place; `Ok(false)` when the grasp failed (the arm is back at the start).
fn pick_and_place(
    cell: &mut Cell<'_>,
    ledger: &mut Ledger,
    choice: &Choice,
    placement: &PlaceResponse,
    height_est: f64,
    length: f64,
    row: &mut ObjectRow,
) -> Result<bool> {
    let i = Some(row.index);
    let table_z = cell.geo.table.translation.z;
    let known_h = height_est > 1e-3;
    let h = if known_h {
        height_est
    } else {
        UNKNOWN_HEIGHT_M
    };
    let opening =
        (choice.candidate.opening_m + 2.0 * TABLE_JAW_GAP_M).min(cell.cfg.gripper.opening_max_m);
    let grasp = choice.pose;
    let yaw = jaw_yaw(&grasp);
    cell.phase("open the jaws", i, |c| c.jaws_to(opening))?;
    let span = 0.5 * opening + cell.cfg.gripper.finger_thickness_m;
    let m = cell.geo.guarded_approach(
        "grasp",
        vec!["rotate + over the object".into()],
        vec![],
        &grasp,
        table_z,
        table_z + h,
        None,
        vec![],
        false,
        span,
    );
    let planned = match cell.plan(m) {
        Ok(p) => p,
        Err(e) => {
            // Nothing moved: a failed attempt, not a failed run.
            row.outcome = format!("grasp not plannable: {e:#}");
            cell.return_to_start("back to start (not plannable)", i, false)?;
            return Ok(false);
        }
    };
    let ex = cell.phase("grasp: over the object, guarded descent", i, |c| {
        c.run(planned)
    })?;
    let st = cell.state()?;
    if ex.guard.is_none() {
        row.outcome = "no contact in the guarded descent".into();
        cell.return_to_start("back to start (no contact)", i, true)?;
        return Ok(false);
    }
    let landed_z = st.guard_tcp_pos_m[2];
    eprintln!(
        "supervisor: grasp: guard at {:.1} mm above the table",
        (landed_z - table_z) * 1e3
    );
    if landed_z > table_z + LANDED_HIGH_M {
        row.outcome = format!(
            "landed on something {:.1} mm above the table",
            (landed_z - table_z) * 1e3
        );
        cell.return_to_start("back to start (landed high)", i, true)?;
        return Ok(false);
    }
    let width = cell.phase("grip", i, |c| c.grip())?;
    row.grip_width_m = width;
    if width < EMPTY_JAWS_M {
        row.outcome = "the jaws closed on nothing".into();
        cell.return_to_start("back to start (empty jaws)", i, true)?;
        return Ok(false);
    }
    let held = HeldObject::gripped(length, width, h);
    let travel_z = cell.travel_z();
    let lift = SequenceGeometry::above(&grasp, travel_z - table_z);
    let place = pose7(&placement.place_pose);
    let place = crate::motion::sequence::down_pose(
        &Isometry3::identity(),
        place.translation.vector,
        nearest_equivalent_yaw(jaw_yaw(&place), yaw),
    );
    let over_slot = Isometry3::from_parts(
        Translation3::new(place.translation.x, place.translation.y, travel_z),
        place.rotation,
    );
    let floor_z = cell.geo.tray.translation.z;
    let held_span = 0.5 * width + cell.cfg.gripper.finger_thickness_m;
    let m = cell.geo.guarded_approach(
        "place",
        vec![
            "lift".into(),
            "turn + across at travel height".into(),
            "down over the slot".into(),
        ],
        vec![cell.geo.wp(lift), cell.geo.wp(over_slot)],
        &place,
        floor_z,
        floor_z,
        Some(held),
        vec![],
        true,
        held_span,
    );
    let ex = cell.phase("place: lift, across, guarded descent", i, |c| c.execute(m))?;
    // Still held? The jaws stay at the object's width unless it slipped out.
    let now = cell.drv.state()?;
    let still = now.opening_m;
    if still < EMPTY_JAWS_M {
        row.outcome = "slipped out of the jaws on the way".into();
        cell.return_to_start("back to start (lost the object)", i, true)?;
        return Ok(false);
    }
    if ex.guard.is_none() {
        bail!(
            "the placement's guarded descent ended without contact over the tray; the object is still held"
        );
    }
    eprintln!(
        "supervisor: place: guard at {:.1} mm above the tray floor, jaws at {:.1} mm",
        (cell.state()?.guard_tcp_pos_m[2] - floor_z) * 1e3,
        still * 1e3
    );
    cell.phase("release: open 2 mm", i, |c| c.jaws_to(width + 0.002))?;
    let t = cell.now_s();
    let id = ledger.placed(LedgerEntry {
        id: 0,
        x_m: placement.x_m,
        y_m: placement.y_m,
        w_m: placement.w_m,
        h_m: placement.h_m,
        grip_axis: placement.grip_axis,
        height_m: if known_h { height_est } else { 0.0 },
        grip_width_m: width,
        place_pose: [
            place.translation.x,
            place.translation.y,
            place.translation.z,
            place.rotation.i,
            place.rotation.j,
            place.rotation.k,
            place.rotation.w,
        ],
        picked_at_m: [choice.candidate.x_m, choice.candidate.y_m],
        robot_time_s: t,
    })?;
    row.ledger_id = Some(id);
    row.outcome = "placed".into();
    cell.return_to_start("retreat, back to start", i, true)?;
    Ok(true)
}

/// Regrasps a ledger entry on the tray and hands it to the person.
fn unpack(
    cell: &mut Cell<'_>,
    ledger: &mut Ledger,
    e: &LedgerEntry,
    index: Option<usize>,
) -> Result<()> {
    let floor_z = cell.geo.tray.translation.z;
    let place = pose7(&e.place_pose);
    let h = if e.height_m > 1e-3 {
        e.height_m
    } else {
        UNKNOWN_HEIGHT_M
    };
    let travel_z = cell.travel_z();
    let over_slot = Isometry3::from_parts(
        Translation3::new(place.translation.x, place.translation.y, travel_z),
        place.rotation,
    );
    // The object lies where the jaws let go of it, to within the servo's tracking and the
    // release; a finger that lands on its top (guard high) backs off and tries narrower.
    let mut landed = None;
    for (attempt, gap) in TRAY_JAW_GAPS_M.iter().enumerate() {
        let opening = e.grip_width_m + 2.0 * gap;
        cell.phase("open the jaws", index, |c| c.jaws_to(opening))?;
        let span = 0.5 * opening + cell.cfg.gripper.finger_thickness_m;
        let m = cell.geo.guarded_approach(
            "unpack",
            vec!["over the object".into(), "down over the object".into()],
            vec![cell.geo.wp(over_slot)],
            &place,
            floor_z,
            floor_z + h,
            None,
            vec![],
            false,
            span,
        );
        let ex = cell.phase("unpack: over the object, guarded descent", index, |c| {
            c.execute(m)
        })?;
        if ex.guard.is_none() {
            bail!(
                "the unpacking descent over ledger entry {} ended without contact",
                e.id
            );
        }
        let landed_z = cell.state()?.guard_tcp_pos_m[2] - floor_z;
        eprintln!(
            "supervisor: unpack of ledger entry {} (jaw gap {:.1} mm): guard at {:.1} mm above the tray floor",
            e.id,
            gap * 1e3,
            landed_z * 1e3
        );
        if landed_z <= LANDED_HIGH_M {
            landed = Some(attempt);
            break;
        }
        let back = SequenceMove {
            request: MoveRequest {
                name: "back off".into(),
                waypoints: vec![cell.geo.sharp(over_slot)],
                labels: vec!["up over the slot".into()],
                guarded_from: None,
                slow_speed_mps: cell.geo.guarded_speed_mps,
                guard: None,
                held: None,
                end_psi: None,
                lift_off_m: cell.geo.lift_off_m(),
                finger_half_span_m: Some(span),
            },
            contact: None,
            ends_at_start: false,
            thesis_moves: vec![],
        };
        cell.phase("back off: landed on the object", index, |c| {
            c.execute(back).map(|_| ())
        })?;
    }
    if landed.is_none() {
        bail!(
            "unable to regrasp ledger entry {} since every descent landed on something above the tray floor",
            e.id
        );
    }
    let width = cell.phase("grip", index, |c| c.grip())?;
    if width < EMPTY_JAWS_M {
        bail!(
            "the jaws closed on nothing at ledger entry {} (the tray does not match the ledger)",
            e.id
        );
    }
    let length = e.w_m.max(e.h_m);
    let lift = SequenceGeometry::above(&place, travel_z - floor_z);
    let m = SequenceMove {
        request: MoveRequest {
            name: "handover".into(),
            waypoints: vec![cell.geo.wp(lift), cell.geo.sharp(cell.geo.handover)],
            labels: vec!["lift".into(), "to the handover pose".into()],
            guarded_from: None,
            slow_speed_mps: cell.geo.guarded_speed_mps,
            guard: None,
            held: Some(HeldObject::gripped(length, width, h)),
            end_psi: None,
            lift_off_m: cell.geo.lift_off_m(),
            finger_half_span_m: Some(0.5 * width + cell.cfg.gripper.finger_thickness_m),
        },
        contact: None,
        ends_at_start: false,
        thesis_moves: vec![],
    };
    cell.phase("lift, to the handover pose", index, |c| {
        c.execute(m).map(|_| ())
    })?;
    if cell.drv.state()?.opening_m < EMPTY_JAWS_M {
        bail!(
            "ledger entry {} slipped out of the jaws on the way to the handover",
            e.id
        );
    }
    cell.phase("wait for the person's pull", index, |c| {
        let t0 = c.now_s();
        loop {
            let s = c.live.tick().ok_or_else(|| anyhow!("no robot state"))?;
            let tool_z = c.planner.ik.arm().fk_tool(&s.q_msr_rad).rotation * Vector3::z();
            let pull = Vector3::from(s.ext_force_base_n).dot(&tool_z);
            if std::env::var_os("TIDYARM_DEBUG_HANDOVER").is_some() && s.cycle % 250 == 0 {
                let p = c.planner.ik.arm().fk_tool(&s.q_msr_rad).translation.vector;
                eprintln!(
                    "handover: t {:.2} tcp ({:.3}, {:.3}, {:.3}) speed {:.4} force {:?} pull {pull:.2}",
                    c.live.t(&s),
                    p.x,
                    p.y,
                    p.z,
                    s.tcp_speed_mps,
                    s.ext_force_base_n
                );
            }
            if pull > PULL_THRESHOLD_N {
                return Ok(());
            }
            if c.live.t(&s) - t0 > HANDOVER_WAIT_S {
                bail!("nobody took the object at the handover within {HANDOVER_WAIT_S} s");
            }
        }
    })?;
    cell.phase("let go", index, |c| c.jaws_to(width + 0.02))?;
    ledger.removed(e.id)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_placement_model_comes_from_the_chosen_objects_min_area_box() {
        let mut r = GraspResponse {
            n_objects: 2,
            ..GraspResponse::default()
        };
        // Object 1: a 0.10 × 0.02 box at (0.05, −0.02), turned by 0.3 rad, 18 mm tall.
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        let corners = [(-0.05, -0.01), (0.05, -0.01), (0.05, 0.01), (-0.05, 0.01)];
        for (i, (x, y)) in corners.iter().enumerate() {
            r.objects[1].box_table_m[2 * i] = 0.05 + c * x - s * y;
            r.objects[1].box_table_m[2 * i + 1] = -0.02 + s * x + c * y;
        }
        r.objects[1].height_m = 0.018;
        let cand = GraspCandidate {
            x_m: 0.052,
            y_m: -0.019,
            yaw_rad: 0.3 + std::f64::consts::FRAC_PI_2,
            opening_m: 0.04,
            ..GraspCandidate::default()
        };
        let choice = Choice {
            object: 1,
            candidate: cand,
            pose: Isometry3::identity(),
            rank: 3,
        };
        let (o, h, [long, short]) = place_object(&r, &choice).unwrap();
        assert!((o.center_m[0] - 0.05).abs() < 1e-12 && (o.center_m[1] + 0.02).abs() < 1e-12);
        assert!((o.size_m[0] - 0.10).abs() < 1e-12 && (o.size_m[1] - 0.02).abs() < 1e-12);
        assert!((o.angle_rad - 0.3).abs() < 1e-12);
        assert_eq!(o.grasp_point_m, [0.052, -0.019]);
        assert!((h - 0.018).abs() < 1e-12 && long == o.size_m[0] && short == o.size_m[1]);
        // A degenerate box (all corners in one point) is an error, not a zero-size placement.
        r.objects[1].box_table_m = [0.0; 8];
        let e = place_object(&r, &choice).unwrap_err().to_string();
        assert!(e.contains("degenerate"), "{e}");
        // NaN heights (no estimate) become 0 = unknown.
        r.objects[1].box_table_m[2] = 0.1;
        r.objects[1].box_table_m[4] = 0.1;
        r.objects[1].box_table_m[5] = 0.02;
        r.objects[1].box_table_m[7] = 0.02;
        r.objects[1].height_m = f64::NAN;
        assert_eq!(place_object(&r, &choice).unwrap().1, 0.0);
    }
}
