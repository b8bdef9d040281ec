//! The run report of `supervisor run`: per object what was planned and what happened,
//! the state machine's phases on the robot-time axis, the tray as the set packer planned it
//! beside the tray as placed, the time per phase against a previous run, and pictures (run
//! timeline, tray plan and layout, time per phase, TCP speed).

use anyhow::{Context, Result, anyhow};
use rt_config::Config;
use serde::Serialize;
use shared_types::grasp::{GraspCandidate, GraspResponse};
use shared_types::place::PlaceResponse;
use shared_types::provenance::Provenance;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use super::ledger::LedgerEntry;
use super::machine::{Failure, RunRecord};
use crate::motion::execute::Sample;

/// The timeline lane of a phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PhaseKind {
    /// Looking and planning (robot time stands still in lockstep).
    LookPlan,
    /// The PG70 moves.
    Gripper,
    /// The arm moves.
    Motion,
    /// Waiting for the person at the handover.
    Handover,
    /// Waiting for an operator (paused, stopping, faulted).
    Operator,
}

/// How an attempt on the table ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum AttemptOutcome {
    /// Under way.
    Started,
    /// Placed on the tray.
    Placed,
    /// A step failed.
    Failed(Failure),
}

impl std::fmt::Display for AttemptOutcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Started => write!(f, "started"),
            Self::Placed => write!(f, "placed"),
            Self::Failed(x) => write!(f, "{}", x.name()),
        }
    }
}

/// One phase of the state machine.
#[derive(Debug, Clone, Serialize)]
pub struct Phase {
    /// The state.
    pub name: String,
    /// Its lane.
    pub kind: PhaseKind,
    /// The object it concerned (index into `objects`).
    pub object: Option<usize>,
    /// Robot time, s.
    pub start_s: f64,
    pub end_s: f64,
    /// Wall time the phase took (planning happens while robot time is frozen), ms.
    pub wall_ms: f64,
    /// Whether it completed.
    pub ok: bool,
}

/// One pick attempt.
#[derive(Debug, Clone, Serialize)]
pub struct ObjectRow {
    pub index: usize,
    /// The planned grasp (table frame).
    pub grasp_x_m: f64,
    pub grasp_y_m: f64,
    pub grasp_yaw_rad: f64,
    pub opening_m: f64,
    /// Which of the plan's candidates the arm could reach (0 = the planner's choice).
    pub candidate_rank: usize,
    /// The planner's height estimate (0 = unknown).
    pub height_est_m: f64,
    pub max_mass_kg: f64,
    pub planning_ms: f64,
    /// Objects the planner saw in the frame.
    pub objects_seen: u32,
    /// The slot (tray frame, minimum corner and size).
    pub slot_m: [f64; 4],
    pub rotated: bool,
    /// Jaw opening when they closed on the object (0 if they did not).
    pub grip_width_m: f64,
    /// How it ended.
    pub outcome: AttemptOutcome,
    /// Why, in words (failures).
    pub detail: String,
    /// Why unpacking it failed, if it did.
    pub unpack_failure: Option<Failure>,
    /// The ledger entry of a placed object.
    pub ledger_id: Option<u64>,
    /// Handed to the person.
    pub handed_over: bool,
    /// The planner's overlay of the grasp plan (relative to the report).
    pub overlay: String,
}

impl ObjectRow {
    /// The row of an attempt from its plans.
    pub fn from_plans(
        index: usize,
        g: &GraspResponse,
        c: &GraspCandidate,
        rank: usize,
        p: &PlaceResponse,
        height_est: f64,
    ) -> Self {
        ObjectRow {
            index,
            grasp_x_m: c.x_m,
            grasp_y_m: c.y_m,
            grasp_yaw_rad: c.yaw_rad,
            opening_m: c.opening_m,
            candidate_rank: rank,
            height_est_m: height_est,
            max_mass_kg: g.max_mass_kg,
            planning_ms: g.total_ms,
            objects_seen: g.n_objects,
            slot_m: [p.x_m, p.y_m, p.w_m, p.h_m],
            rotated: p.rotated != 0,
            grip_width_m: 0.0,
            outcome: AttemptOutcome::Started,
            detail: String::new(),
            unpack_failure: None,
            ledger_id: None,
            handed_over: false,
            overlay: String::new(),
        }
    }
}

/// `"schema"` of report.json.
pub const SCHEMA: &str = "tidyarm.run/1";

/// The report.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// [`SCHEMA`].
    pub schema: &'static str,
    /// The build, configuration, host and command line; `started_at` is when the supervisor
    /// attached to the cell (where `wall_s` starts).
    pub provenance: Provenance,
    pub scenario: String,
    pub method: String,
    /// Robot time of the whole run (reference run to the last move), s.
    pub total_robot_s: f64,
    /// Robot time the arm moved, s.
    pub motion_robot_s: f64,
    /// Wall time of the run (processes started to report), s.
    pub wall_s: f64,
    pub attempts: usize,
    pub placed: usize,
    pub handed_over: usize,
    /// Objects still on the tray at the end (per the ledger).
    pub left_on_tray: usize,
    pub servo_rejections: u64,
    pub speed_overrides: u64,
    /// Why picking stopped.
    pub stop_reason: String,
    /// How the run ended.
    pub run_end: super::machine::RunEnd,
    /// Failed attempts and steps by outcome.
    pub failures: std::collections::BTreeMap<String, u32>,
    pub objects: Vec<ObjectRow>,
    pub phases: Vec<Phase>,
    /// Robot time per phase name summed over the run, s.
    pub phase_totals: BTreeMap<String, f64>,
    /// The run compared with (`supervisor run --compare-with`, or a service's run before).
    pub previous: Option<PreviousRun>,
    /// The set packer's plan at the run's first placement (null if nothing was placed).
    pub tray_plan: Option<TrayPlan>,
}

/// One slot of a [`TrayPlan`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlannedSlot {
    /// Position in the pick order (0 = the object picked when the plan was made).
    pub pick: u32,
    /// The box on the tray (tray frame, minimum corner and size after the turn), m.
    pub slot_m: [f64; 4],
    /// Turned by 90°.
    pub rotated: bool,
}

/// The tray as the set packer planned it (look-once): the slot of the object picked then and
/// the slots it left for the other objects in view with a planned grasp.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrayPlan {
    /// The attempt (index into `objects`) whose placement request made the plan.
    pub attempt: usize,
    /// Objects the plan was made for: the gripped one and the others in view.
    pub objects: usize,
    /// How many of them the plan puts on the tray.
    pub planned: usize,
    /// Whether that count is proved the most that fit under the clearance model.
    pub proved: bool,
    /// Area of the largest box that could still go on the tray after the plan, m².
    pub free_piece_m2: f64,
    /// The planned slots in pick order.
    pub slots: Vec<PlannedSlot>,
    /// Boxes already on the tray when it was planned (tray frame x, y, w, h), m.
    pub on_tray_before_m: Vec<[f64; 4]>,
}

impl TrayPlan {
    /// The plan in a `Placed` answer of the planner (`None` for any other status).
    pub fn from_answer(attempt: usize, p: &PlaceResponse, on_tray: &[LedgerEntry]) -> Option<Self> {
        if p.status() != Some(shared_types::place::PlaceStatus::Placed) {
            return None;
        }
        let mut slots = vec![PlannedSlot {
            pick: 0,
            slot_m: [p.x_m, p.y_m, p.w_m, p.h_m],
            rotated: p.rotated != 0,
        }];
        let n_set = (p.n_set as usize).min(p.set.len());
        slots.extend(
            p.set[..n_set]
                .iter()
                .filter(|s| s.placed != 0)
                .map(|s| PlannedSlot {
                    pick: s.pick,
                    slot_m: [s.x_m, s.y_m, s.w_m, s.h_m],
                    rotated: s.rotated != 0,
                }),
        );
        slots.sort_by_key(|s| s.pick);
        Some(Self {
            attempt,
            objects: 1 + n_set,
            planned: slots.len(),
            proved: p.set_proved != 0,
            free_piece_m2: p.set_piece_m2,
            slots,
            on_tray_before_m: on_tray
                .iter()
                .map(|e| [e.x_m, e.y_m, e.w_m, e.h_m])
                .collect(),
        })
    }
}

/// Robot time per phase name summed over `phases`, s.
pub fn phase_totals(phases: &[Phase]) -> BTreeMap<String, f64> {
    let mut t = BTreeMap::new();
    for p in phases {
        *t.entry(p.name.clone()).or_insert(0.0) += p.end_s - p.start_s;
    }
    t
}

/// A previous run's time per phase, read from its report.json.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PreviousRun {
    /// Where it came from (the file, or the service's run folder).
    pub source: String,
    /// Its `scenario` label.
    pub scenario: String,
    pub total_robot_s: f64,
    pub placed: usize,
    pub phase_totals: BTreeMap<String, f64>,
}

impl PreviousRun {
    /// Reads a report.json; errors name the file and the key.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| {
            format!(
                "unable to read the previous run's report {}",
                path.display()
            )
        })?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
        Self::from_json(&v, &path.display().to_string())
    }

    /// The comparison figures of a report's JSON (`phases[].name`, `start_s`, `end_s`,
    /// `total_robot_s`, `placed`, `scenario`).
    pub fn from_json(v: &serde_json::Value, source: &str) -> Result<Self> {
        let num = |v: &serde_json::Value, key: &str| {
            v.get(key)
                .and_then(serde_json::Value::as_f64)
                .filter(|x| x.is_finite())
                .ok_or_else(|| anyhow!("{source}: key `{key}` is missing or not a finite number"))
        };
        let phases = v
            .get("phases")
            .and_then(serde_json::Value::as_array)
            .ok_or_else(|| anyhow!("{source}: key `phases` is missing or not a list"))?;
        let mut phase_totals = BTreeMap::new();
        for (i, p) in phases.iter().enumerate() {
            let name = p
                .get("name")
                .and_then(serde_json::Value::as_str)
                .ok_or_else(|| {
                    anyhow!("{source}: key `phases[{i}].name` is missing or not text")
                })?;
            let d = num(p, "end_s").map_err(|e| anyhow!("{e} (in phases[{i}])"))?
                - num(p, "start_s").map_err(|e| anyhow!("{e} (in phases[{i}])"))?;
            *phase_totals.entry(name.to_string()).or_insert(0.0) += d;
        }
        Ok(Self {
            source: source.to_string(),
            scenario: v
                .get("scenario")
                .and_then(serde_json::Value::as_str)
                .unwrap_or_default()
                .to_string(),
            total_robot_s: num(v, "total_robot_s")?,
            placed: num(v, "placed")? as usize,
            phase_totals,
        })
    }
}

impl RunReport {
    /// The report of a finished run.
    pub fn new(
        label: &str,
        method: &str,
        r: &RunRecord,
        wall_s: f64,
        provenance: Provenance,
    ) -> Self {
        let motion_robot_s = r
            .phases
            .iter()
            .filter(|p| p.kind == PhaseKind::Motion)
            .map(|p| p.end_s - p.start_s)
            .sum();
        let mut failures = std::collections::BTreeMap::new();
        for o in &r.rows {
            if let AttemptOutcome::Failed(f) = o.outcome {
                *failures.entry(f.name().to_string()).or_insert(0) += 1;
            }
            if let Some(f) = o.unpack_failure {
                *failures.entry(f.name().to_string()).or_insert(0) += 1;
            }
        }
        RunReport {
            schema: SCHEMA,
            provenance,
            scenario: label.to_string(),
            method: method.to_string(),
            total_robot_s: r.total_robot_s,
            motion_robot_s,
            wall_s,
            attempts: r.rows.len(),
            placed: r.rows.iter().filter(|o| o.ledger_id.is_some()).count(),
            handed_over: r.rows.iter().filter(|o| o.handed_over).count(),
            left_on_tray: r.left_on_tray,
            servo_rejections: r.servo_rejections,
            speed_overrides: r.speed_overrides,
            stop_reason: match (&r.picking_end, &r.end) {
                (Some(p), _) => p.to_string(),
                (None, super::machine::RunEnd::Faulted(f)) => format!("faulted while picking: {f}"),
                (None, _) => "picking did not start".to_string(),
            },
            run_end: r.end.clone(),
            failures,
            objects: r.rows.clone(),
            phase_totals: phase_totals(&r.phases),
            phases: r.phases.clone(),
            previous: None,
            tray_plan: r.tray_plan.clone(),
        }
    }

    /// The same report compared with a previous run's time per phase.
    pub fn compared_with(mut self, previous: Option<PreviousRun>) -> Self {
        self.previous = previous;
        self
    }

    /// Writes report.json, report.md, timeline.svg, tray.svg (as planned beside as placed),
    /// phases.svg (time per phase, against the previous run) and tcp_speed.svg.
    pub fn write(
        &self,
        out: &Path,
        samples: &[Sample],
        cfg: &Config,
        placed: &[LedgerEntry],
    ) -> Result<()> {
        std::fs::write(out.join("report.json"), serde_json::to_string_pretty(self)?)
            .context("writing report.json")?;
        std::fs::write(out.join("report.md"), self.markdown()).context("writing report.md")?;
        plotkit::save(out.join("timeline.svg"), &self.timeline_svg())?;
        plotkit::save(
            out.join("tray.svg"),
            &tray_svg(cfg, placed, &self.objects, self.tray_plan.as_ref()),
        )?;
        plotkit::save(out.join("phases.svg"), &self.phases_svg())?;
        let step = (samples.len() / 4000).max(1);
        let speed =
            plotkit::LinePlot::new("TCP speed over the run", "robot time [s]", "speed [m/s]")
                .series(plotkit::Series::new(
                    "TCP speed",
                    samples
                        .iter()
                        .step_by(step)
                        .map(|s| (s.t_s, s.tcp_speed_mps))
                        .collect(),
                ))
                .hline(cfg.limits.tcp_speed_max_mps, "limit");
        plotkit::save(out.join("tcp_speed.svg"), &speed.to_svg())?;
        Ok(())
    }

    fn markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "# tidyarm run: pick, place, unpack\n");
        let _ = writeln!(
            s,
            "Run `{}`, grasp method `{}`: the supervisor attached to a running cell (fri-servo, camera-grabber, planner serve, the PG70 on `gripper.serial_device`).\n",
            self.scenario, self.method
        );
        let _ = writeln!(
            s,
            "**{} of {} attempts placed, {} handed over**, {} left on the tray. Robot time {:.2} s ({:.2} s of arm motion); wall time {:.1} s. Servo rejections {}, speed-override cycles {}. Picking stopped: {}.\n",
            self.placed,
            self.attempts,
            self.handed_over,
            self.left_on_tray,
            self.total_robot_s,
            self.motion_robot_s,
            self.wall_s,
            self.servo_rejections,
            self.speed_overrides,
            self.stop_reason
        );
        let _ = writeln!(s, "{}\n", self.provenance.markdown_line());
        let _ = writeln!(
            s,
            "| # | grasp (table) x, y [m] | yaw [rad] | opening [mm] | height est. [mm] | planning [ms] | slot on tray x, y, w, h [mm] | gripped [mm] | outcome | handed over | overlay |"
        );
        let _ = writeln!(s, "|---:|---|---:|---:|---:|---:|---|---:|---|---|---|");
        for o in &self.objects {
            let _ = writeln!(
                s,
                "| {} | {:.3}, {:.3} | {:.2} | {:.1} | {:.1} | {:.1} | {:.0}, {:.0}, {:.0}, {:.0}{} | {:.1} | {} | {} | [png]({}) |",
                o.index + 1,
                o.grasp_x_m,
                o.grasp_y_m,
                o.grasp_yaw_rad,
                o.opening_m * 1e3,
                o.height_est_m * 1e3,
                o.planning_ms,
                o.slot_m[0] * 1e3,
                o.slot_m[1] * 1e3,
                o.slot_m[2] * 1e3,
                o.slot_m[3] * 1e3,
                if o.rotated { " (turned)" } else { "" },
                o.grip_width_m * 1e3,
                match (&o.outcome, o.detail.is_empty()) {
                    (x, true) => x.to_string(),
                    (x, false) => format!("{x}: {}", o.detail),
                },
                match (o.handed_over, o.unpack_failure) {
                    (true, _) => "yes".to_string(),
                    (false, Some(f)) => format!("no ({})", f.name()),
                    (false, None) => "no".to_string(),
                },
                o.overlay
            );
        }
        let _ = writeln!(s, "\n## Phases (robot time)\n");
        let _ = writeln!(
            s,
            "| phase | object | start [s] | duration [s] | wall [ms] |"
        );
        let _ = writeln!(s, "|---|---:|---:|---:|---:|");
        for p in &self.phases {
            let _ = writeln!(
                s,
                "| {}{} | {} | {:.3} | {:.3} | {:.1} |",
                p.name,
                if p.ok { "" } else { " (failed)" },
                p.object.map_or("–".to_string(), |i| (i + 1).to_string()),
                p.start_s,
                p.end_s - p.start_s,
                p.wall_ms
            );
        }
        self.phase_totals_markdown(&mut s);
        self.tray_plan_markdown(&mut s);
        let _ = writeln!(
            s,
            "\nPictures: `timeline.svg` (phases over robot time), `tray.svg` (the tray as the set packer planned it beside the tray as placed), `phases.svg` (time per phase against the previous run), `tcp_speed.svg`, and per attempt the planner's grasp overlay in `overlays/` (thesis colours: red regions, green common segment, pink midpoint, light-blue min-area box)."
        );
        s
    }

    /// The phase names of this run and the previous one, this run's first.
    fn phase_names(&self) -> Vec<String> {
        let mut names: Vec<String> = Vec::new();
        for p in &self.phases {
            if !names.contains(&p.name) {
                names.push(p.name.clone());
            }
        }
        if let Some(prev) = &self.previous {
            for n in prev.phase_totals.keys() {
                if !names.contains(n) {
                    names.push(n.clone());
                }
            }
        }
        names
    }

    fn phase_totals_markdown(&self, s: &mut String) {
        let _ = writeln!(s, "\n## Time per phase, summed over the run (robot time)\n");
        let this = |n: &str| self.phase_totals.get(n).copied().unwrap_or(0.0);
        match &self.previous {
            Some(prev) => {
                let _ = writeln!(
                    s,
                    "Against the previous run `{}` ({}: {} placed, {:.2} s).\n",
                    prev.source, prev.scenario, prev.placed, prev.total_robot_s
                );
                let _ = writeln!(
                    s,
                    "| phase | this run [s] | previous run [s] | change [s] |"
                );
                let _ = writeln!(s, "|---|---:|---:|---:|");
                for n in self.phase_names() {
                    let before = prev.phase_totals.get(&n).copied().unwrap_or(0.0);
                    let _ = writeln!(
                        s,
                        "| {n} | {:.2} | {before:.2} | {:+.2} |",
                        this(&n),
                        this(&n) - before
                    );
                }
                let _ = writeln!(
                    s,
                    "| **whole run** | {:.2} | {:.2} | {:+.2} |",
                    self.total_robot_s,
                    prev.total_robot_s,
                    self.total_robot_s - prev.total_robot_s
                );
            }
            None => {
                let _ = writeln!(s, "No previous run to compare with (`--compare-with`).\n");
                let _ = writeln!(s, "| phase | this run [s] |");
                let _ = writeln!(s, "|---|---:|");
                for n in self.phase_names() {
                    let _ = writeln!(s, "| {n} | {:.2} |", this(&n));
                }
            }
        }
    }

    fn tray_plan_markdown(&self, s: &mut String) {
        let _ = writeln!(s, "\n## Tray as planned and as placed\n");
        let Some(plan) = &self.tray_plan else {
            let _ = writeln!(s, "Nothing was planned on the tray.");
            return;
        };
        let _ = writeln!(
            s,
            "At attempt {} the set packer planned the tray for {} object(s) in view: {} on the tray ({}), largest free piece left {:.0} mm²; {} box(es) were on the tray before. {} placed in the run.\n",
            plan.attempt + 1,
            plan.objects,
            plan.planned,
            if plan.proved {
                "proved the most that fit"
            } else {
                "not proved the most"
            },
            plan.free_piece_m2 * 1e6,
            plan.on_tray_before_m.len(),
            self.placed
        );
        let _ = writeln!(s, "| pick | planned slot x, y, w, h [mm] |");
        let _ = writeln!(s, "|---:|---|");
        for sl in &plan.slots {
            let _ = writeln!(
                s,
                "| {} | {:.0}, {:.0}, {:.0}, {:.0}{} |",
                sl.pick + 1,
                sl.slot_m[0] * 1e3,
                sl.slot_m[1] * 1e3,
                sl.slot_m[2] * 1e3,
                sl.slot_m[3] * 1e3,
                if sl.rotated { " (turned)" } else { "" }
            );
        }
    }

    fn phases_svg(&self) -> String {
        let names = self.phase_names();
        let this: Vec<f64> = names
            .iter()
            .map(|n| self.phase_totals.get(n).copied().unwrap_or(0.0))
            .collect();
        let mut chart = plotkit::BarChart::new(
            "Robot time per phase, summed over the run",
            "robot time [s]",
            names.clone(),
        )
        .series("this run", this);
        if let Some(prev) = &self.previous {
            chart = chart.series(
                &format!("previous run ({})", prev.source),
                names
                    .iter()
                    .map(|n| prev.phase_totals.get(n).copied().unwrap_or(0.0))
                    .collect(),
            );
        }
        chart.to_svg()
    }

    fn timeline_svg(&self) -> String {
        let end = self.phases.iter().map(|p| p.end_s).fold(1.0, f64::max);
        let lanes = ["look, plan", "gripper", "arm motion", "handover wait"];
        let lane_of = |p: &Phase| match p.kind {
            PhaseKind::LookPlan => 0,
            PhaseKind::Gripper | PhaseKind::Operator => 1,
            PhaseKind::Motion => 2,
            PhaseKind::Handover => 3,
        };
        let colors = ["#8fb8de", "#f2c14e", "#7bc47f", "#b39ddb"];
        let (left, width, lane_h, top) = (110.0, 1100.0, 34.0, 40.0);
        let x = |t: f64| left + width * t / end;
        let height = top + lane_h * lanes.len() as f64 + 40.0;
        let mut svg = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{height:.0}\" font-family=\"sans-serif\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{c:.0}\" y=\"22\" font-size=\"14\" text-anchor=\"middle\">{}</text>\n",
            plotkit::escape(&format!(
                "Run timeline: {} placed, {} handed over, {:.1} s robot time (numbers = objects, red = failed)",
                self.placed, self.handed_over, self.total_robot_s
            )),
            w = left + width + 20.0,
            c = (left + width) / 2.0,
        );
        for (k, name) in lanes.iter().enumerate() {
            let y = top + lane_h * k as f64;
            let _ = writeln!(
                svg,
                "<text x=\"{:.0}\" y=\"{:.1}\" font-size=\"12\" text-anchor=\"end\">{name}</text>",
                left - 8.0,
                y + lane_h / 2.0 + 4.0
            );
        }
        for p in &self.phases {
            let k = lane_of(p);
            let y = top + lane_h * k as f64 + 3.0;
            let (x0, x1) = (x(p.start_s), x(p.end_s).max(x(p.start_s) + 1.0));
            let fill = if p.ok { colors[k] } else { "#d62828" };
            let _ = writeln!(
                svg,
                "<rect x=\"{x0:.2}\" y=\"{y:.1}\" width=\"{:.2}\" height=\"{:.1}\" fill=\"{fill}\" stroke=\"#333\" stroke-width=\"0.4\"><title>{}</title></rect>",
                x1 - x0,
                lane_h - 6.0,
                plotkit::escape(&format!("{} ({:.2} s)", p.name, p.end_s - p.start_s))
            );
            if let Some(i) = p.object
                && x1 - x0 > 14.0
            {
                let _ = writeln!(
                    svg,
                    "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"10\" text-anchor=\"middle\">{}</text>",
                    0.5 * (x0 + x1),
                    y + lane_h / 2.0,
                    i + 1
                );
            }
        }
        let axis_y = top + lane_h * lanes.len() as f64 + 4.0;
        for t in plotkit::ticks(0.0, end, 10) {
            let _ = writeln!(
                svg,
                "<line x1=\"{0:.1}\" y1=\"{top:.0}\" x2=\"{0:.1}\" y2=\"{axis_y:.0}\" stroke=\"#ccc\" stroke-width=\"0.5\"/><text x=\"{0:.1}\" y=\"{1:.0}\" font-size=\"11\" text-anchor=\"middle\">{t:.0}</text>",
                x(t),
                axis_y + 14.0
            );
        }
        let _ = writeln!(
            svg,
            "<text x=\"{:.0}\" y=\"{:.0}\" font-size=\"11\" text-anchor=\"middle\">robot time [s]</text>\n</svg>",
            left + width / 2.0,
            axis_y + 30.0
        );
        svg
    }
}

/// Gap between the two trays of the picture, m.
const TRAY_PANEL_GAP_M: f64 = 0.06;

/// The tray as the set packer planned it (left: slots in pick order, boxes already on the tray
/// grey) beside the tray as packed (right: every box the ledger placed, labelled with its
/// attempt, red = the jaws at the placement).
fn tray_svg(
    cfg: &Config,
    placed: &[LedgerEntry],
    rows: &[ObjectRow],
    plan: Option<&TrayPlan>,
) -> String {
    let [w, h] = cfg.cell.tray.size_m;
    let dx = w + TRAY_PANEL_GAP_M;
    let mut d = plotkit::Drawing::new(
        "Tray as planned (left: pick order) and as placed (right: attempt; red = the jaws)",
        -0.01,
        -0.01,
        dx + w + 0.01,
        h + 0.03,
        2500.0,
    );
    d.rect((0.0, 0.0), (w, h), "#f4f1ea", "#555", None);
    d.rect((dx, 0.0), (w, h), "#f4f1ea", "#555", None);
    match plan {
        Some(plan) => {
            d.text(
                0.0,
                h + 0.012,
                &format!(
                    "as planned at attempt {}: {} of {} in view{}",
                    plan.attempt + 1,
                    plan.planned,
                    plan.objects,
                    if plan.proved { " (proved most)" } else { "" }
                ),
            );
            for b in &plan.on_tray_before_m {
                d.rect((b[0], b[1]), (b[2], b[3]), "#d9d9d9", "#737373", None);
            }
            for sl in &plan.slots {
                d.rect(
                    (sl.slot_m[0], sl.slot_m[1]),
                    (sl.slot_m[2], sl.slot_m[3]),
                    "#c7e9c0",
                    "#238b45",
                    Some(&format!("pick {}", sl.pick + 1)),
                );
            }
        }
        None => {
            d.text(0.0, h + 0.012, "as planned: nothing planned");
        }
    }
    d.text(
        dx,
        h + 0.012,
        &format!("as placed: {} box(es)", placed.len()),
    );
    for e in placed {
        let label = rows
            .iter()
            .find(|r| r.ledger_id == Some(e.id))
            .map_or_else(|| "earlier".to_string(), |r| format!("#{}", r.index + 1));
        d.rect(
            (dx + e.x_m, e.y_m),
            (e.w_m, e.h_m),
            "#9ecae1",
            "#08519c",
            Some(&label),
        );
        // The jaws at the placement (TCP in the tray frame), along their closing direction.
        let tcp = cfg.cell.tray.t_base_tray.isometry().inverse()
            * nalgebra::Point3::new(e.place_pose[0], e.place_pose[1], e.place_pose[2]);
        let (cx, cy) = (dx + tcp.x, tcp.y);
        let half = 0.5 * e.grip_width_m + 0.005;
        let pts = if e.grip_axis == 0 {
            [(cx - half, cy), (cx + half, cy)]
        } else {
            [(cx, cy - half), (cx, cy + half)]
        };
        d.polyline(&pts, "#d62828", false);
    }
    d.to_svg()
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::place::{PICK_NONE, PlaceStatus, SetSlot};

    fn slot(x_m: f64, placed: bool, pick: u32) -> SetSlot {
        SetSlot {
            x_m,
            y_m: 0.01,
            w_m: 0.03,
            h_m: 0.1,
            placed: placed.into(),
            rotated: 0,
            grip_axis: 0,
            pick: if placed { pick } else { PICK_NONE },
        }
    }

    #[test]
    fn a_set_answer_becomes_a_plan_in_pick_order_without_the_boxes_left_out() {
        let mut p = PlaceResponse {
            status: PlaceStatus::Placed as u32,
            x_m: 0.2,
            w_m: 0.04,
            h_m: 0.12,
            n_set: 3,
            n_set_placed: 2,
            set_piece_m2: 1.5e-3,
            ..PlaceResponse::default()
        };
        p.set[0] = slot(0.1, true, 2);
        p.set[1] = slot(0.0, false, 0);
        p.set[2] = slot(0.05, true, 1);
        let plan = TrayPlan::from_answer(3, &p, &[]).unwrap();
        assert_eq!((plan.attempt, plan.objects, plan.planned), (3, 4, 3));
        assert!(!plan.proved);
        let order: Vec<(u32, f64)> = plan.slots.iter().map(|s| (s.pick, s.slot_m[0])).collect();
        assert_eq!(order, vec![(0, 0.2), (1, 0.05), (2, 0.1)]);
        p.status = PlaceStatus::TrayFull as u32;
        assert_eq!(TrayPlan::from_answer(3, &p, &[]), None);
    }

    #[test]
    fn a_previous_report_is_read_by_phase_name_and_a_bad_one_names_its_key() {
        let v = serde_json::json!({
            "scenario": "s", "total_robot_s": 10.0, "placed": 2,
            "phases": [
                {"name": "approach", "start_s": 0.0, "end_s": 1.5},
                {"name": "look", "start_s": 1.5, "end_s": 2.0},
                {"name": "approach", "start_s": 2.0, "end_s": 3.0}
            ]
        });
        let p = PreviousRun::from_json(&v, "old.json").unwrap();
        assert_eq!(p.phase_totals["approach"], 2.5);
        assert_eq!(p.phase_totals["look"], 0.5);
        assert_eq!((p.placed, p.total_robot_s), (2, 10.0));
        let mut bad = v.clone();
        bad["phases"][1]["end_s"] = serde_json::json!("soon");
        let e = PreviousRun::from_json(&bad, "old.json")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("old.json") && e.contains("end_s") && e.contains("phases[1]"),
            "{e}"
        );
        let e = PreviousRun::from_json(&serde_json::json!({}), "x.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.json: key `phases`"), "{e}");
        let dir = std::env::temp_dir().join(format!("tidyarm-prev-{}", std::process::id()));
        let e = PreviousRun::load(&dir.join("missing.json")).unwrap_err();
        assert!(format!("{e:#}").contains("missing.json"), "{e:#}");
    }
}
