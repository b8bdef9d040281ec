//! `place-bench` output: report.json, report.md and SVG plots (utilisation per class per method —
//! the thesis's Fig. 23; time per class — Fig. 25; tray pictures numbered in placement order —
//! Fig. 24).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context as _;
use plotkit::{Drawing, LinePlot, Series};
use shared_types::provenance::{Provenance, stamp};

use super::bench::{BenchResult, GripMode, Mode, RunResult, Setting};
use super::br;
use super::geom::Axis;
use super::packer::{Clearance, Placed};

/// `"schema"` of report.json.
pub const SCHEMA: &str = "tidyarm.place-bench/1";

/// Selects the methods of one plot.
type MethodFilter = dyn Fn(&str) -> bool;

/// Short label of a setting: `g0-stop-inflate`, `g10-skip-grip-axis-short`, `…-rim`.
pub fn setting_label(s: &Setting) -> String {
    let mut l = format!(
        "g{}-{}-{}",
        s.gap,
        match s.mode {
            Mode::Stop => "stop",
            Mode::Skip => "skip",
        },
        s.clearance.name()
    );
    if s.clearance == Clearance::GripAxis {
        l += match s.grip {
            GripMode::Short => "-short",
            GripMode::Free => "-free",
        };
    }
    if s.rim {
        l += "-rim";
    }
    l
}

pub fn run_setting(r: &RunResult) -> Setting {
    Setting {
        mode: r.mode,
        gap: r.gap,
        clearance: r.clearance,
        grip: r.grip,
        rim: r.tray_rim,
    }
}

/// A tray picture of a benchmark fill (placements in metres, drawn in benchmark units): boxes
/// numbered in placement order, clearance strips of grip-axis boxes.
pub fn tray_svg(title: &str, s: &Setting, boxes: &[Placed]) -> String {
    let u = super::bench::BR_UNIT_M;
    let boxes: Vec<Placed> = boxes
        .iter()
        .map(|b| Placed {
            x: b.x / u,
            y: b.y / u,
            w: b.w / u,
            h: b.h / u,
            ..*b
        })
        .collect();
    let boxes = &boxes[..];
    let (tw, th) = (br::CONTAINER[0] as f64, br::CONTAINER[1] as f64);
    let m = s.gap.max(1.0);
    let mut d = Drawing::new(title, -m, -m, tw + m, th + m, 1.6);
    d.rect((0.0, 0.0), (tw, th), "#f4f4f4", "#1565c0", None);
    let util = boxes.iter().map(|b| b.w * b.h).sum::<f64>() / (tw * th);
    if s.gap > 0.0 {
        for b in boxes {
            let r = match s.clearance {
                Clearance::Inflate => b.rect().grow(s.gap / 2.0),
                Clearance::GripAxis => b.rect().dilate(b.grip_axis, s.gap),
            };
            d.rect((r.x0, r.y0), (r.w(), r.h()), "#ffe0b2", "none", None);
        }
    }
    for (i, b) in boxes.iter().enumerate() {
        let label = format!("{}", i + 1);
        d.rect((b.x, b.y), (b.w, b.h), "#90caf9", "#0d47a1", Some(&label));
        if s.clearance == Clearance::GripAxis {
            // a short tick on the gripped sides
            let (cx, cy) = (b.x + b.w / 2.0, b.y + b.h / 2.0);
            match b.grip_axis {
                Axis::X => d.polyline(&[(b.x, cy - 4.0), (b.x, cy + 4.0)], "#d32f2f", false),
                Axis::Y => d.polyline(&[(cx - 4.0, b.y), (cx + 4.0, b.y)], "#d32f2f", false),
            };
        }
    }
    d.text(
        0.0,
        -m + 1.0,
        &format!("{} boxes, utilisation {:.1} %", boxes.len(), 100.0 * util),
    );
    d.to_svg()
}

fn sorted_settings(res: &BenchResult) -> Vec<Setting> {
    let mut v: Vec<Setting> = Vec::new();
    for r in &res.runs {
        let s = run_setting(r);
        if !v.contains(&s) {
            v.push(s);
        }
    }
    v
}

fn methods(res: &BenchResult) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for r in &res.runs {
        if !v.contains(&r.method) {
            v.push(r.method.clone());
        }
    }
    v
}

fn find<'a>(res: &'a BenchResult, s: &Setting, m: &str) -> Option<&'a RunResult> {
    res.runs
        .iter()
        .find(|r| r.method == m && run_setting(r) == *s)
}

/// Writes report.json, report.md and the SVGs into `out`; `pictures` are (setting, method,
/// placements) of the chosen instance; `best` names the recommended method per setting.
pub fn write(
    out: &Path,
    res: &BenchResult,
    pictures: &[(Setting, String, Vec<Placed>)],
    picture_instance: (usize, u32, u32),
    best: &dyn Fn(&Setting) -> String,
    command: &str,
    provenance: &Provenance,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("unable to create {}", out.display()))?;
    let settings = sorted_settings(res);
    let methods = methods(res);
    // report.json
    let mut json = serde_json::to_value(res)?;
    if let Some(runs) = json.get_mut("runs").and_then(|r| r.as_array_mut()) {
        for (r, run) in runs.iter_mut().zip(&res.runs) {
            r["setting"] = setting_label(&run_setting(run)).into();
            r["recommended"] = (best(&run_setting(run)) == run.method).into();
        }
    }
    json["command"] = command.into();
    stamp(&mut json, SCHEMA, provenance);
    let jp = out.join("report.json");
    std::fs::write(&jp, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("unable to write {}", jp.display()))?;

    // plots: at most 8 series each (the palette's size), grouped
    let groups: [(&str, &MethodFilter); 3] = [
        ("", &|m: &str| {
            [
                "bestfit-distance-4ch",
                "mr-bssf",
                "mr-cp",
                "cp4",
                "bssf4-cp",
                "tidy",
                "tidy-fill",
                "tidy-look",
            ]
            .contains(&m)
        }),
        ("_thesis", &|m: &str| {
            m.starts_with("firstfit-") || m.starts_with("bestfit-")
        }),
        ("_reference", &|m: &str| {
            m.starts_with("mr-") || m == "cp4" || m == "bssf4-cp"
        }),
    ];
    let mut files = Vec::new();
    for s in &settings {
        let lab = setting_label(s);
        let mut names = Vec::new();
        for (suffix, pick) in &groups {
            let chosen: Vec<&String> = methods.iter().filter(|m| pick(m)).collect();
            if chosen.is_empty() {
                continue;
            }
            let mut up = LinePlot::new(
                &format!("Utilisation per class ({lab})"),
                "BR class",
                "mean utilisation [%]",
            );
            let mut tp = LinePlot::new(
                &format!("Time per fill ({lab}, one core)"),
                "BR class",
                "µs per fill",
            );
            for m in chosen {
                if let Some(r) = find(res, s, m) {
                    let pts: Vec<(f64, f64)> = r
                        .per_class
                        .iter()
                        .map(|c| (c.class as f64, c.mean_utilisation_pct))
                        .collect();
                    up = up.series(Series::new(m.clone(), pts));
                    let pts: Vec<(f64, f64)> = r
                        .per_class
                        .iter()
                        .map(|c| (c.class as f64, c.us_per_fill))
                        .collect();
                    tp = tp.series(Series::new(m.clone(), pts));
                }
            }
            let f1 = format!("utilisation_{lab}{suffix}.svg");
            let f2 = format!("time_{lab}{suffix}.svg");
            plotkit::save(out.join(&f1), &up.to_svg())
                .with_context(|| format!("unable to write {f1}"))?;
            plotkit::save(out.join(&f2), &tp.to_svg())
                .with_context(|| format!("unable to write {f2}"))?;
            names.push((f1, f2));
        }
        files.push((lab.clone(), names));
    }
    let mut trays = Vec::new();
    let (pc, pp, po) = picture_instance;
    for (s, m, boxes) in pictures {
        let lab = setting_label(s);
        let f = format!("tray_{lab}_{m}.svg");
        let title = format!("{m}, {lab}, BR{pc} p{pp} order {po}");
        plotkit::save(out.join(&f), &tray_svg(&title, s, boxes))
            .with_context(|| format!("unable to write {f}"))?;
        trays.push((lab, m.clone(), f));
    }

    // report.md
    let mut md = String::new();
    let _ = writeln!(md, "# Placement benchmark\n");
    let _ = writeln!(md, "Command: `{command}`\n");
    let _ = writeln!(md, "{}\n", provenance.markdown_line());
    let _ = writeln!(
        md,
        "Bischoff–Ratcliff classes {:?}, problems {}..={} × {} orderings per class; tray 587×233 \
         (fed to the packer in metres: 1 unit = 1 mm, the cell's quantum); utilisation = real footprint area / tray area. Times are CPU time of one core per fill \
         (reset + all inserts); {} threads, wall time of the whole run {:.1} s.\n",
        res.classes,
        res.first_problem,
        res.first_problem + res.instances - 1,
        res.orders,
        res.threads,
        res.wall_s
    );
    let _ = writeln!(md, "## Summary (mean over the classes, %)\n");
    let mut hdr = String::from("| method |");
    let mut sep = String::from("|---|");
    for s in &settings {
        let _ = write!(hdr, " {} |", setting_label(s));
        sep.push_str("---|");
    }
    for s in &settings {
        let _ = write!(hdr, " µs/fill {} |", setting_label(s));
        sep.push_str("---|");
    }
    let _ = writeln!(md, "{hdr}\n{sep}");
    for m in &methods {
        let mut row = format!("| {m} |");
        for s in &settings {
            match find(res, s, m) {
                Some(r) => {
                    let star = if best(s) == *m { " **(best)**" } else { "" };
                    let _ = write!(row, " {:.2}{star} |", r.mean_utilisation_pct);
                }
                None => row.push_str(" – |"),
            }
        }
        for s in &settings {
            match find(res, s, m) {
                Some(r) => {
                    let _ = write!(row, " {:.1} |", r.us_per_fill);
                }
                None => row.push_str(" – |"),
            }
        }
        let _ = writeln!(md, "{row}");
    }
    for s in &settings {
        let lab = setting_label(s);
        let _ = writeln!(
            md,
            "\n## {lab}: per class (mean % ± instance-level standard error; worst fill)\n"
        );
        let mut hdr = String::from("| class |");
        let mut sep = String::from("|---|");
        for m in &methods {
            if find(res, s, m).is_some() {
                let _ = write!(hdr, " {m} |");
                sep.push_str("---|");
            }
        }
        let _ = writeln!(md, "{hdr}\n{sep}");
        for (ci, c) in res.classes.iter().enumerate() {
            let mut row = format!("| BR{c} |");
            for m in &methods {
                if let Some(r) = find(res, s, m) {
                    let k = &r.per_class[ci];
                    let _ = write!(
                        row,
                        " {:.2} ± {:.2} (worst {:.1}, {:.1} boxes) |",
                        k.mean_utilisation_pct, k.stderr_pct, k.worst_pct, k.boxes_per_tray
                    );
                }
            }
            let _ = writeln!(md, "{row}");
        }
        let mut row = String::from("| µs/fill |");
        for m in &methods {
            if let Some(r) = find(res, s, m) {
                let _ = write!(row, " {:.1} |", r.us_per_fill);
            }
        }
        let _ = writeln!(md, "{row}");
        if let Some((_, names)) = files.iter().find(|f| f.0 == lab) {
            for (f1, f2) in names {
                let _ = writeln!(md, "\n![utilisation]({f1})\n![time]({f2})");
            }
        }
        for (tl, m, f) in &trays {
            if *tl == lab {
                let _ = writeln!(md, "\n{m}: ![tray {m}]({f})");
            }
        }
    }
    let mp = out.join("report.md");
    std::fs::write(&mp, md).with_context(|| format!("unable to write {}", mp.display()))?;
    Ok(())
}
