//! `tidyarm-sim eval-recorded FILE`: the regression check for field failures. Every grasp request
//! a recording holds is asked again of the planner's own answering code
//! ([`planner::serve::HeldFrames`]) with the recorded frames and the configuration the cell ran
//! with, and each answer is compared with the recorded one, field by field.

use std::path::PathBuf;

use anyhow::{Context, Result};
use planner::grasp::plan::{Method, Params};
use planner::serve::{HeldFrames, ServeOptions};
use recorder::read::Recording;
use serde::Serialize;
use serde_json::Value;
use shared_types::grasp::{GRASP_FLAG_TWO_FRAMES, GraspRequest};

/// Arguments of `eval-recorded`.
#[derive(Debug, clap::Args)]
pub struct EvalRecordedArgs {
    /// The recording (`recorder record`, `tidyarm-sim run --record`).
    pub file: PathBuf,
    /// The configuration to plan with when the recording holds none (`/tidyarm/config`).
    #[arg(long, default_value = "config/tidyarm.toml")]
    pub config: PathBuf,
    /// Fail (exit 1) when a re-plan differs from its recorded answer or cannot be made.
    #[arg(long)]
    pub expect_identical: bool,
}

/// One field that differs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FieldDifference {
    /// JSON path in the `grasp_plan` body (`selected.x_m`, `objects.2.box_table_m.5`).
    pub path: String,
    pub recorded: Value,
    pub replanned: Value,
}

/// What became of one recorded request.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "result", rename_all = "snake_case")]
pub enum Replan {
    /// Planned again with the same answer.
    Identical { request_id: u64, frame_seq: u64 },
    /// Planned again with another answer.
    Differs {
        request_id: u64,
        frame_seq: u64,
        fields: Vec<FieldDifference>,
    },
    /// Not planned again, and why.
    Skipped { request_id: u64, reason: String },
}

/// The evaluation of one recording.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordedEval {
    pub file: PathBuf,
    /// Where the configuration came from (`recording` or the file given).
    pub config_from: String,
    pub requests: usize,
    pub identical: usize,
    pub differing: usize,
    pub skipped: usize,
    /// The recording ends early (a torn file), and why.
    pub torn: Option<String>,
    pub replans: Vec<Replan>,
}

/// Keys of a `grasp_plan` body that are not the plan (timing, the request's own number).
const NOT_THE_PLAN: [&str; 2] = ["total_ms", "request_id"];

fn diff(path: &str, a: &Value, b: &Value, out: &mut Vec<FieldDifference>) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                if path.is_empty() && NOT_THE_PLAN.contains(&k.as_str()) {
                    continue;
                }
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                diff(
                    &p,
                    x.get(k).unwrap_or(&Value::Null),
                    y.get(k).unwrap_or(&Value::Null),
                    out,
                );
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            for (i, (u, v)) in x.iter().zip(y).enumerate() {
                diff(&format!("{path}.{i}"), u, v, out);
            }
        }
        _ if a == b => {}
        _ => out.push(FieldDifference {
            path: path.to_string(),
            recorded: a.clone(),
            replanned: b.clone(),
        }),
    }
}

/// Re-plans every grasp request of `rec` with `cfg`.
pub fn eval_recorded(
    rec: &Recording,
    cfg: &rt_config::Config,
    config_from: &str,
) -> Result<RecordedEval> {
    opencv::core::set_num_threads(1)?;
    let params = Params::from_config(cfg);
    let opts = ServeOptions {
        keep: 8,
        default_method: Method::Improved,
        overlay_dir: None,
    };
    let mut replans = Vec::new();
    for e in rec.grasp_plans() {
        let b = &e.body;
        let u = |k: &str| b.get(k).and_then(Value::as_u64).unwrap_or(0);
        let (request_id, frame_seq, frame2_seq) =
            (u("request_id"), u("frame_seq"), u("frame2_seq"));
        let skip = |reason: String| Replan::Skipped { request_id, reason };
        let status = b.get("status").and_then(Value::as_str).unwrap_or("");
        if status == "Some(FrameGone)" || frame_seq == 0 {
            replans.push(skip(format!(
                "the planner had not the frame then ({status})"
            )));
            continue;
        }
        let mut frames = HeldFrames::new(opts.keep);
        let mut missing = None;
        for seq in [frame_seq, frame2_seq].into_iter().filter(|s| *s > 0) {
            match rec.frame(seq) {
                Some(f) => {
                    if let Err(why) = frames.push(cfg, &f.header, &f.pixels) {
                        missing = Some(format!("frame {seq} cannot be used: {why}"));
                    }
                }
                None => missing = Some(format!("frame {seq} is not in the recording")),
            }
        }
        if let Some(why) = missing {
            replans.push(skip(why));
            continue;
        }
        let two_frames = frame2_seq > 0;
        let req = GraspRequest {
            request_id,
            frame_seq,
            frame2_seq,
            flags: if two_frames { GRASP_FLAG_TWO_FRAMES } else { 0 },
            method: u("method") as u32,
            ..GraspRequest::default()
        };
        let (resp, _) = frames.answer(&req, &params, &opts);
        let mut fields = Vec::new();
        diff("", b, &resp.summary_json(two_frames), &mut fields);
        replans.push(if fields.is_empty() {
            Replan::Identical {
                request_id,
                frame_seq,
            }
        } else {
            Replan::Differs {
                request_id,
                frame_seq,
                fields,
            }
        });
    }
    let count = |f: fn(&Replan) -> bool| replans.iter().filter(|r| f(r)).count();
    Ok(RecordedEval {
        file: rec.path.clone(),
        config_from: config_from.to_string(),
        requests: replans.len(),
        identical: count(|r| matches!(r, Replan::Identical { .. })),
        differing: count(|r| matches!(r, Replan::Differs { .. })),
        skipped: count(|r| matches!(r, Replan::Skipped { .. })),
        torn: rec.torn.clone(),
        replans,
    })
}

/// `tidyarm-sim eval-recorded`: prints the evaluation (JSON) and a line per request on stderr.
pub fn run_cli(a: &EvalRecordedArgs) -> Result<RecordedEval> {
    let rec = Recording::open(&a.file)?;
    let (cfg, from) = match &rec.config_toml {
        Some(text) => (
            rt_config::Config::from_toml_str(text, format!("{}#/tidyarm/config", a.file.display()))
                .with_context(|| format!("the configuration recorded in {}", a.file.display()))?,
            "recording".to_string(),
        ),
        None => {
            eprintln!(
                "eval-recorded: {} holds no configuration; planning with {}",
                a.file.display(),
                a.config.display()
            );
            (
                rt_config::Config::load(&a.config)?,
                a.config.display().to_string(),
            )
        }
    };
    let r = eval_recorded(&rec, &cfg, &from)?;
    for p in &r.replans {
        match p {
            Replan::Identical {
                request_id,
                frame_seq,
            } => {
                eprintln!("eval-recorded: request {request_id} (frame {frame_seq}): identical")
            }
            Replan::Differs {
                request_id,
                frame_seq,
                fields,
            } => eprintln!(
                "eval-recorded: request {request_id} (frame {frame_seq}): {} field(s) differ, first {} (recorded {}, now {})",
                fields.len(),
                fields[0].path,
                fields[0].recorded,
                fields[0].replanned
            ),
            Replan::Skipped { request_id, reason } => {
                eprintln!("eval-recorded: request {request_id}: skipped: {reason}")
            }
        }
    }
    eprintln!(
        "eval-recorded: {} requests: {} identical, {} differ, {} skipped",
        r.requests, r.identical, r.differing, r.skipped
    );
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn differences_are_listed_by_path_and_timing_is_not_one() {
        let a = json!({"request_id": 1, "total_ms": 3.0, "selected": {"x_m": 0.1, "y_m": 0.2}, "objects": [{"b": [1, 2]}]});
        let b = json!({"request_id": 9, "total_ms": 4.5, "selected": {"x_m": 0.1, "y_m": 0.25}, "objects": [{"b": [1, 3]}]});
        let mut d = Vec::new();
        diff("", &a, &b, &mut d);
        let paths: Vec<&str> = d.iter().map(|f| f.path.as_str()).collect();
        assert_eq!(paths, vec!["objects.0.b.1", "selected.y_m"]);
        let mut none = Vec::new();
        diff("", &a, &a, &mut none);
        assert!(none.is_empty());
        let mut len = Vec::new();
        diff(
            "",
            &json!({"objects": [1]}),
            &json!({"objects": [1, 2]}),
            &mut len,
        );
        assert_eq!(
            len[0].path, "objects",
            "a different count of objects is one difference"
        );
    }
}
