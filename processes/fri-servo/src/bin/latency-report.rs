//! `latency-report`: the report half of `scripts/latency-test`. Reads what the run left in
//! `--dir` and writes `report.json`, `report.md` and histogram SVGs there; prints a one-line JSON
//! summary on stdout and a readable summary on stderr.
//!
//! Inputs in `--dir`: `meta.json` (written by the script: period, duration, load, kill count,
//! cyclictest command line and policy), `servo.json` (`fri-servo --stats-out`), `robot.json`
//! (`robot-sim run --stats-out`), `cyclictest.txt` (cyclictest `-q -h N` output), `kills.json`
//! (`[{"kill_ns": .., "ready_ns": ..}]`, CLOCK_REALTIME).
//!
//! `--gate FILE` (JSON `{"max": {"dotted.key": limit, ..}}`) is applied only on a PREEMPT_RT
//! host (a failed gate exits 3); elsewhere the verdicts are reported but do not fail the run.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Parser;
use serde_json::{Value, json};
use shared_types::provenance::{Provenance, stamp};

#[derive(Parser)]
#[command(
    name = "latency-report",
    version = shared_types::provenance::VERSION_LINE,
    about = "Build the latency-test report from a run folder"
)]
struct Cli {
    /// The run folder (inputs and outputs).
    #[arg(long)]
    dir: PathBuf,
    /// Gate thresholds (applied on PREEMPT_RT hosts only).
    #[arg(long)]
    gate: Option<PathBuf>,
    /// The configuration the run used, hashed into the provenance (default: `--dir`/tidyarm.toml,
    /// which scripts/latency-test writes; none when that is absent).
    #[arg(long)]
    config: Option<PathBuf>,
}

/// `"schema"` of report.json.
const SCHEMA: &str = "tidyarm.latency-test/1";

fn read_json(p: &Path) -> Result<Value> {
    let t =
        std::fs::read_to_string(p).with_context(|| format!("unable to read {}", p.display()))?;
    serde_json::from_str(&t).with_context(|| format!("unable to parse {} as JSON", p.display()))
}

fn read_text(p: &str) -> Option<String> {
    std::fs::read_to_string(p)
        .ok()
        .map(|s| s.trim().to_string())
}

fn host_info() -> Value {
    // what `uname -r` and `uname -v` print, without starting a process (scripts/check-deps)
    let release = read_text("/proc/sys/kernel/osrelease").unwrap_or_default();
    let version = read_text("/proc/sys/kernel/version").unwrap_or_default();
    let rt_sys = read_text("/sys/kernel/realtime").map(|s| s == "1");
    let preempt_rt = rt_sys.unwrap_or(false) || version.contains("PREEMPT_RT");
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let isolated = read_text("/sys/devices/system/cpu/isolated").unwrap_or_default();
    let governor = read_text("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor")
        .unwrap_or_else(|| "unknown (no cpufreq)".into());
    json!({
        "kernel": format!("{release} {version}"),
        "kernel_release": release,
        "preempt_rt": preempt_rt,
        "cpus": cpus,
        "isolated_cpus": isolated,
        "governor": governor,
    })
}

/// (latency µs → count) from cyclictest `-h` output, plus its overflow count and max.
struct Cyclic {
    hist: Vec<(u64, u64)>,
    overflows: u64,
    max_us: f64,
    total: u64,
}

fn parse_cyclictest(text: &str) -> Cyclic {
    let mut hist = Vec::new();
    let mut overflows = 0;
    let mut max_us = 0.0;
    let mut total = 0;
    for line in text.lines() {
        let l = line.trim();
        if let Some(rest) = l.strip_prefix("# Histogram Overflows:") {
            overflows = rest
                .split_whitespace()
                .filter_map(|x| x.parse::<u64>().ok())
                .sum();
        } else if let Some(rest) = l.strip_prefix("# Max Latencies:") {
            max_us = rest
                .split_whitespace()
                .filter_map(|x| x.parse::<f64>().ok())
                .fold(0.0, f64::max);
        } else if let Some(rest) = l.strip_prefix("# Total:") {
            total = rest
                .split_whitespace()
                .filter_map(|x| x.parse::<u64>().ok())
                .sum();
        } else if !l.starts_with('#') {
            let mut it = l.split_whitespace();
            if let (Some(a), Some(b)) = (it.next(), it.next())
                && let (Ok(us), Ok(c)) = (a.parse::<u64>(), b.parse::<u64>())
            {
                let c: u64 = c + it.filter_map(|x| x.parse::<u64>().ok()).sum::<u64>();
                if c > 0 {
                    hist.push((us, c));
                }
            }
        }
    }
    Cyclic {
        hist,
        overflows,
        max_us,
        total,
    }
}

/// Quantile of a sparse 1-µs histogram (upper bin edge); overflow samples count as `max`.
fn quantile(hist: &[(u64, u64)], overflow: u64, max: f64, p: f64) -> f64 {
    let n: u64 = hist.iter().map(|h| h.1).sum::<u64>() + overflow;
    if n == 0 {
        return 0.0;
    }
    let rank = ((p * n as f64).ceil() as u64).clamp(1, n);
    let mut acc = 0;
    for &(us, c) in hist {
        acc += c;
        if acc >= rank {
            return ((us + 1) as f64).min(max.max(us as f64));
        }
    }
    max
}

fn pct(hist: &[(u64, u64)], overflow: u64, max: f64) -> Value {
    json!({
        "p50": quantile(hist, overflow, max, 0.5),
        "p90": quantile(hist, overflow, max, 0.9),
        "p99": quantile(hist, overflow, max, 0.99),
        "p999": quantile(hist, overflow, max, 0.999),
        "p9999": quantile(hist, overflow, max, 0.9999),
        "max": max,
    })
}

fn get<'a>(v: &'a Value, dotted: &str) -> Option<&'a Value> {
    dotted.split('.').try_fold(v, |v, k| v.get(k))
}

fn f(v: &Value, dotted: &str) -> f64 {
    get(v, dotted).and_then(Value::as_f64).unwrap_or(f64::NAN)
}

fn buckets(hist: &[(u64, u64)], width_us: u64) -> Vec<plotkit::Bucket> {
    let mut out: Vec<plotkit::Bucket> = Vec::new();
    for &(us, c) in hist {
        let lo = us / width_us * width_us;
        match out.last_mut() {
            Some(b) if b.0 == lo as f64 => b.2 += c,
            _ => out.push((lo as f64, (lo + width_us) as f64, c)),
        }
    }
    out
}

fn width_for(max_us: f64) -> u64 {
    match max_us {
        m if m <= 200.0 => 1,
        m if m <= 1000.0 => 5,
        m if m <= 5000.0 => 20,
        _ => 100,
    }
}

fn run(cli: Cli) -> Result<bool> {
    let started = std::time::SystemTime::now();
    let d = &cli.dir;
    let config_sha256 = match &cli.config {
        Some(c) => Some(rt_config::Config::load(c)?.effective_sha256()),
        None => {
            let c = d.join("tidyarm.toml");
            if c.is_file() {
                Some(rt_config::Config::load(&c)?.effective_sha256())
            } else {
                None
            }
        }
    };
    let provenance = Provenance::new(started, config_sha256);
    let meta = read_json(&d.join("meta.json"))?;
    let servo = read_json(&d.join("servo.json"))?;
    let robot = read_json(&d.join("robot.json"))?;
    let kills: Value = read_json(&d.join("kills.json")).unwrap_or(json!([]));
    let ct_text = std::fs::read_to_string(d.join("cyclictest.txt")).unwrap_or_default();
    let ct = parse_cyclictest(&ct_text);
    let host = host_info();

    // servo compute time from its 1-µs histogram
    let servo_hist: Vec<(u64, u64)> = servo["compute_hist_1us"]
        .as_array()
        .map(|a| {
            a.iter()
                .enumerate()
                .filter_map(|(i, c)| c.as_u64().filter(|&c| c > 0).map(|c| (i as u64, c)))
                .collect()
        })
        .unwrap_or_default();
    let compute = json!({
        "p50": f(&servo, "compute_us.p50"), "p90": f(&servo, "compute_us.p90"),
        "p99": f(&servo, "compute_us.p99"), "p999": f(&servo, "compute_us.p999"),
        "p9999": f(&servo, "compute_us.p9999"), "max": f(&servo, "compute_us.max"),
    });
    let robot_hist: Vec<(u64, u64)> = robot["answer_latency_us"]["bins"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|b| Some((b.get(0)?.as_u64()?, b.get(1)?.as_u64()?)))
                .collect()
        })
        .unwrap_or_default();
    let lat = &robot["answer_latency_us"];
    let answer = json!({
        "p50": lat["p50"], "p90": lat["p90"], "p99": lat["p99"], "p999": lat["p999"],
        "p9999": lat["p9999"], "max": lat["max"], "count": lat["count"],
    });
    // missed answers inside the kill windows (kill → restarted peer ready + 0.5 s)
    let missed: Vec<u64> = robot["missed_at_realtime_ns"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_u64).collect())
        .unwrap_or_default();
    let windows: Vec<(u64, u64)> = kills
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|k| {
                    let s = k["kill_ns"].as_u64()?;
                    let e = k["ready_ns"].as_u64().unwrap_or(s + 2_000_000_000) + 500_000_000;
                    Some((s, e))
                })
                .collect()
        })
        .unwrap_or_default();
    let missed_during = missed
        .iter()
        .filter(|&&t| windows.iter().any(|&(s, e)| t >= s && t <= e))
        .count();
    // baseline: the miss rate outside the kill windows, scaled to the windows' length, tells
    // whether the kills themselves cost answers
    let window_s: f64 = windows.iter().map(|(s, e)| (e - s) as f64 * 1e-9).sum();
    let run_s = meta["duration_s"].as_f64().unwrap_or(0.0);
    let outside = missed.len().saturating_sub(missed_during) as f64;
    let expected_from_baseline = if run_s > window_s {
        outside / (run_s - window_s) * window_s
    } else {
        0.0
    };
    let ct_lat = pct(&ct.hist, ct.overflows, ct.max_us);
    let rt = host["preempt_rt"].as_bool().unwrap_or(false);
    let p99_gap = f(&answer, "p99") - f(&ct_lat, "p99");
    let allowed_gap = if rt { 50.0 } else { 150.0 };
    let quality_names = ["unacceptable", "bad", "ok", "perfect"];
    let qmin = robot["quality_min"].as_u64();
    let report = json!({
        "host": host,
        "period_s": meta["period_s"],
        "duration_s": meta["duration_s"],
        "cycles": robot["cycles"],
        "load": meta["load"],
        "sched": {
            "servo": {"policy": servo["policy"], "host_checks": servo["host_checks"]},
            "robot": robot["sched"],
        },
        "servo": {
            "compute_us": compute,
            "allocations_in_cycle": servo["allocations_in_cycle"],
            "allocation_counter_active": servo["allocation_counter_active"],
            "cycles": servo["cycles"],
            "timeouts": servo["timeouts"],
            "msr_gaps": servo["msr_gaps"],
            "inter_arrival_us": servo["inter_arrival_us"],
        },
        "robot": {
            "answer_latency_us": answer,
            "missed_answers": robot["missed_answers"],
            "missed_before_first_answer": robot["missed_before_first_answer"],
            "max_consecutive_missed": robot["max_consecutive_missed"],
            "quality_min": qmin,
            "quality_min_name": qmin.map(|q| quality_names[(q as usize).min(3)]),
            "cmd_mode_drops": robot["cmd_mode_drops"],
            "cmd_entries": robot["cmd_entries"],
            "late_answers": robot["late_answers"],
            "send_lateness_us": {
                "p99": robot["send_lateness_us"]["p99"], "max": robot["send_lateness_us"]["max"]
            },
        },
        "kill_peer": {
            "count": meta["kill_peer"],
            "kills_done": windows.len(),
            "missed_answers_during": missed_during,
            "windows_s": window_s,
            "expected_during_from_baseline": expected_from_baseline,
        },
        "cyclictest": {
            "command": meta["cyclictest_command"],
            "policy": meta["cyclictest_policy"],
            "latency_us": ct_lat,
            "samples": ct.total,
            "overflows": ct.overflows,
        },
        "derived": {
            "answer_minus_cyclictest_p99_us": p99_gap,
            "expected_max_gap_us": allowed_gap,
            "expectation_met": p99_gap <= allowed_gap,
        },
        "meta": meta,
    });

    // --- plots
    let mx = f(&report, "servo.compute_us.max").max(1.0);
    plotkit::save(
        d.join("servo_compute_hist.svg"),
        &plotkit::Histogram::new("fri-servo compute time (MSR in → CMD out)", "µs")
            .buckets("compute", buckets(&servo_hist, width_for(mx)))
            .marker(f(&report, "servo.compute_us.p99"), "p99")
            .marker(f(&report, "servo.compute_us.p999"), "p99.9")
            .to_svg(),
    )?;
    let ma = f(&answer, "max").max(f(&ct_lat, "max")).max(1.0);
    let w = width_for(ma);
    plotkit::save(
        d.join("answer_latency_hist.svg"),
        &plotkit::Histogram::new(
            "answer latency at the KRC (SO_TIMESTAMPNS of CMD − MSR send) vs cyclictest",
            "µs",
        )
        .buckets("answer latency", buckets(&robot_hist, w))
        .buckets("cyclictest", buckets(&ct.hist, w))
        .marker(f(&answer, "p99"), "answer p99")
        .marker(f(&ct_lat, "p99"), "cyclictest p99")
        .to_svg(),
    )?;

    // --- gate
    let mut gate_results = Vec::new();
    let mut gate_failed = false;
    if let Some(g) = &cli.gate {
        let gate = read_json(g)?;
        let Some(max) = gate["max"].as_object() else {
            bail!(
                "unable to use gate {} since it has no \"max\" object",
                g.display()
            );
        };
        for (k, lim) in max {
            let v = f(&report, k);
            let lim = lim.as_f64().unwrap_or(f64::NAN);
            let ok = v <= lim;
            gate_failed |= !ok && rt;
            gate_results.push(json!({"key": k, "value": v, "max": lim, "ok": ok}));
        }
    }
    let mut report = report;
    report["gate"] = json!({
        "file": cli.gate.as_ref().map(|p| p.display().to_string()),
        "applied": cli.gate.is_some() && rt,
        "note": if rt { "PREEMPT_RT host: thresholds applied" } else { "not a PREEMPT_RT host: thresholds reported only" },
        "results": gate_results,
        "passed": !gate_failed,
    });
    stamp(&mut report, SCHEMA, &provenance);
    std::fs::write(
        d.join("report.json"),
        serde_json::to_string_pretty(&report)?,
    )?;
    std::fs::write(d.join("report.md"), markdown(&report))?;
    let summary = json!({
        "report": d.join("report.json"),
        "servo_compute_p999_us": report["servo"]["compute_us"]["p999"],
        "servo_compute_max_us": report["servo"]["compute_us"]["max"],
        "answer_latency_p999_us": report["robot"]["answer_latency_us"]["p999"],
        "missed_answers": report["robot"]["missed_answers"],
        "missed_answers_during_kills": missed_during,
        "allocations_in_cycle": report["servo"]["allocations_in_cycle"],
        "cyclictest_p999_us": report["cyclictest"]["latency_us"]["p999"],
        "gate_passed": !gate_failed,
    });
    println!("{summary}");
    tracing::info!("{}", markdown_summary(&report));
    Ok(!gate_failed)
}

fn n(v: &Value) -> String {
    match v {
        Value::Number(x) => {
            let f = x.as_f64().unwrap_or(0.0);
            if f.fract() == 0.0 {
                format!("{f:.0}")
            } else {
                format!("{f:.1}")
            }
        }
        Value::Null => "–".into(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn markdown_summary(r: &Value) -> String {
    format!(
        "latency-test: servo compute p99.9 {} µs (max {}), answer latency p99 {} / p99.9 {} / max {} µs, \
         cyclictest p99 {} / p99.9 {} µs, missed answers {} ({} during {} peer kills), max {} in a row, \
         allocations in cycle {}, quality min {}, CMD→MON drops {}",
        n(&r["servo"]["compute_us"]["p999"]),
        n(&r["servo"]["compute_us"]["max"]),
        n(&r["robot"]["answer_latency_us"]["p99"]),
        n(&r["robot"]["answer_latency_us"]["p999"]),
        n(&r["robot"]["answer_latency_us"]["max"]),
        n(&r["cyclictest"]["latency_us"]["p99"]),
        n(&r["cyclictest"]["latency_us"]["p999"]),
        n(&r["robot"]["missed_answers"]),
        n(&r["kill_peer"]["missed_answers_during"]),
        n(&r["kill_peer"]["kills_done"]),
        n(&r["robot"]["max_consecutive_missed"]),
        n(&r["servo"]["allocations_in_cycle"]),
        n(&r["robot"]["quality_min_name"]),
        n(&r["robot"]["cmd_mode_drops"]),
    )
}

fn markdown(r: &Value) -> String {
    let row = |name: &str, v: &Value| {
        format!(
            "| {name} | {} | {} | {} | {} | {} | {} |\n",
            n(&v["p50"]),
            n(&v["p90"]),
            n(&v["p99"]),
            n(&v["p999"]),
            n(&v["p9999"]),
            n(&v["max"])
        )
    };
    let mut s = String::new();
    s.push_str("# tidyarm latency test\n\n");
    if let Ok(p) = serde_json::from_value::<Provenance>(r["provenance"].clone()) {
        s.push_str(&p.markdown_line());
        s.push_str("\n\n");
    }
    s.push_str(&format!(
        "Host: kernel `{}`, PREEMPT_RT: **{}**, {} CPUs, isolated: `{}`, governor: `{}`.\n\n",
        n(&r["host"]["kernel"]),
        r["host"]["preempt_rt"],
        n(&r["host"]["cpus"]),
        n(&r["host"]["isolated_cpus"]),
        n(&r["host"]["governor"])
    ));
    s.push_str(&format!(
        "Run: period {} ms, {} s, {} cycles, load `{}`, peer kills {} (done {}).\n\n",
        n(&json!(r["period_s"].as_f64().unwrap_or(0.0) * 1e3)),
        n(&r["duration_s"]),
        n(&r["cycles"]),
        n(&r["load"]),
        n(&r["kill_peer"]["count"]),
        n(&r["kill_peer"]["kills_done"])
    ));
    s.push_str(&format!(
        "Scheduling: robot-sim controller `{}` priority {}; servo policy `{}`; cyclictest policy `{}`.\n\n",
        n(&r["sched"]["robot"]["policy"]),
        n(&r["sched"]["robot"]["priority"]),
        n(&r["sched"]["servo"]["policy"]),
        n(&r["cyclictest"]["policy"])
    ));
    s.push_str("| µs | p50 | p90 | p99 | p99.9 | p99.99 | max |\n|---|---|---|---|---|---|---|\n");
    s.push_str(&row(
        "servo compute (MSR in → CMD out)",
        &r["servo"]["compute_us"],
    ));
    s.push_str(&row(
        "answer latency at the KRC",
        &r["robot"]["answer_latency_us"],
    ));
    s.push_str(&row("cyclictest (floor)", &r["cyclictest"]["latency_us"]));
    s.push_str(&format!(
        "\nMissed answers: **{}** (max {} in a row; {} during peer kills, {} expected there from the rate \
         outside them; {} before the servo's first answer). \
         Quality minimum after entering command mode: **{}**. CMD→MON drops: **{}**. \
         Allocations on the servo's RT thread in cycle: **{}** (counter active: {}).\n\n",
        n(&r["robot"]["missed_answers"]),
        n(&r["robot"]["max_consecutive_missed"]),
        n(&r["kill_peer"]["missed_answers_during"]),
        n(&r["kill_peer"]["expected_during_from_baseline"]),
        n(&r["robot"]["missed_before_first_answer"]),
        n(&r["robot"]["quality_min_name"]),
        n(&r["robot"]["cmd_mode_drops"]),
        n(&r["servo"]["allocations_in_cycle"]),
        n(&r["servo"]["allocation_counter_active"])
    ));
    s.push_str(&format!(
        "Expectation: answer-latency p99 within {} µs of cyclictest's p99: gap {} µs → **{}**.\n\n",
        n(&r["derived"]["expected_max_gap_us"]),
        n(&r["derived"]["answer_minus_cyclictest_p99_us"]),
        if r["derived"]["expectation_met"].as_bool() == Some(true) {
            "met"
        } else {
            "NOT met"
        }
    ));
    s.push_str(&format!(
        "cyclictest command: `{}`\n\n",
        n(&r["cyclictest"]["command"])
    ));
    s.push_str(&format!("Gate: {}.\n\n", n(&r["gate"]["note"])));
    for g in r["gate"]["results"].as_array().into_iter().flatten() {
        s.push_str(&format!(
            "- `{}` = {} (max {}): {}\n",
            n(&g["key"]),
            n(&g["value"]),
            n(&g["max"]),
            if g["ok"].as_bool() == Some(true) {
                "ok"
            } else {
                "FAIL"
            }
        ));
    }
    s.push_str(
        "\n![servo compute](servo_compute_hist.svg)\n\n![answer latency vs cyclictest](answer_latency_hist.svg)\n\n\
         How to read it: the answer latency is measured where the controller sees it — the kernel \
         receive timestamp of each CMD on the simulated KRC's socket minus the send time of the MSR \
         it answers — so it includes both wake-ups, the servo's compute and the loopback stack. \
         cyclictest, run afterwards under the same load, period, priority and CPU, is the floor the \
         scheduler gives any thread; the answer latency can only be judged relative to it.\n",
    );
    s
}

/// Exit 0 passed (or no gate), 3 the gate failed (DESIGN.md §9), else as `run_main` maps the error.
fn main() -> ExitCode {
    let cli: Cli = rt_config::cli::parse();
    let mut passed = true;
    let code = rt_config::lifecycle::run_main("latency-report", || {
        passed = run(cli)?;
        Ok(())
    });
    if passed {
        code
    } else {
        tracing::error!("latency-report: gate FAILED");
        ExitCode::from(rt_config::lifecycle::EXIT_GATE_FAILED)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The inputs of a run that measured nothing: the report is still complete and carries the
    /// schema and the provenance (with the run's config hashed).
    #[test]
    fn report_json_carries_schema_and_provenance() {
        let d = std::env::temp_dir().join(format!("tidyarm-latency-report-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(
            d.join("meta.json"),
            r#"{"period_s": 0.001, "duration_s": 1, "load": "none", "kill_peer": 0}"#,
        )
        .unwrap();
        std::fs::write(d.join("servo.json"), "{}").unwrap();
        std::fs::write(d.join("robot.json"), "{}").unwrap();
        let config = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/tidyarm.toml");
        std::fs::copy(&config, d.join("tidyarm.toml")).unwrap();
        let passed = run(Cli {
            dir: d.clone(),
            gate: None,
            config: None,
        })
        .unwrap();
        assert!(passed);
        let json = read_json(&d.join("report.json")).unwrap();
        let md = std::fs::read_to_string(d.join("report.md")).unwrap();
        let _ = std::fs::remove_dir_all(&d);
        let p = shared_types::provenance::check_report(&json, SCHEMA)
            .unwrap_or_else(|e| panic!("report.json: {e}"));
        assert_eq!(
            p.config_sha256,
            Some(rt_config::Config::load(&config).unwrap().effective_sha256())
        );
        for k in [
            "host",
            "servo",
            "robot",
            "cyclictest",
            "derived",
            "gate",
            "meta",
        ] {
            assert!(json.get(k).is_some(), "report.json lacks {k}");
        }
        assert!(
            md.lines().any(|l| l.starts_with("Provenance: tidyarm ")),
            "{md}"
        );
    }

    #[test]
    fn cyclictest_histogram_parses() {
        let t = "# /dev/cpu_dma_latency set to 0us\n# Histogram\n000003 000010\n000004 000080\n000120 000010\n\
                 # Total: 000000100\n# Min Latencies: 00003\n# Max Latencies: 00500\n# Histogram Overflows: 00000\n";
        let c = parse_cyclictest(t);
        assert_eq!(c.hist, vec![(3, 10), (4, 80), (120, 10)]);
        assert_eq!(c.total, 100);
        assert_eq!(c.max_us, 500.0);
        assert_eq!(quantile(&c.hist, 0, c.max_us, 0.5), 5.0);
        assert_eq!(quantile(&c.hist, 0, c.max_us, 0.95), 121.0);
        assert_eq!(
            buckets(&c.hist, 5),
            vec![(0.0, 5.0, 90), (120.0, 125.0, 10)]
        );
    }
}
