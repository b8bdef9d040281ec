//! Procedurally generated scenes for measuring grasp planners on objects nobody tuned for
//! (issue 14 §2): `robot-sim gen-scenarios --seed S --count N --out DIR` writes
//! `scene-0000.toml` … `scene-{N-1}.toml`; scene i depends only on (S, i), so a longer run holds
//! a shorter one's files unchanged. `tidyarm-sim eval-grasp --generated S:N` evaluates the same
//! scenes without writing them ([`scene_text`]).
//!
//! What a scene holds:
//! - 1–8 objects (fewer when the footprints would crowd the view), each a shape of one family —
//!   convex and concave random polygons, stars, superellipses, discs, rings, unions of primitives
//!   (L, T, U, cross, handle + head: spoon, pan, hammer, key), thin sticks, shapes with holes — with
//!   its longest side 0.02–0.25 m (log-uniform), a height 0.003–0.10 m, a flat, cylindrical or
//!   dome-shaded top;
//! - physics: density 150–2500 kg/m³ (mass from the volume), centre of mass up to a quarter of the
//!   longest side off the area centroid (inside the outline), friction 0.2–0.8;
//! - appearance: albedo 0.05–0.95, specular and shininess, textured or printed tops, the table's
//!   texture and brightness, the light's position, size and intensity, the defocus;
//! - clutter: random poses drawn when the scene is loaded (a new layout per trial), some objects
//!   placed touching an earlier one, some across the image border;
//! - a share of objects infeasible by design: wider than the stroke in every direction, too flat
//!   for the fingertips, or too heavy for the grip (2·μ·F < m·g).
//!
//! Planners get nothing of this: their configuration is the same for every scene.

use std::f64::consts::{PI, TAU};
use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

use super::geom;

/// Arguments of `robot-sim gen-scenarios`.
#[derive(Debug, clap::Args)]
pub struct GenArgs {
    /// Generator seed S (tune on S < 1000; 7000001 is the held-out set).
    #[arg(long)]
    pub seed: u64,
    /// Number of scenes N.
    #[arg(long)]
    pub count: u32,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
}

/// Writes the scenes and prints `{seed, count, out, objects}` as JSON.
pub fn run_cli(a: &GenArgs) -> Result<()> {
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("unable to create {}", a.out.display()))?;
    let mut objects = 0usize;
    for i in 0..a.count {
        let g = generate(a.seed, i);
        objects += g.objects;
        let path = a.out.join(file_name(i));
        std::fs::write(&path, &g.text)
            .with_context(|| format!("unable to write {}", path.display()))?;
    }
    tracing::info!(
        "gen-scenarios: {} scenes, {objects} objects in {}",
        a.count,
        a.out.display()
    );
    println!(
        "{}",
        serde_json::json!({"seed": a.seed, "count": a.count, "out": a.out, "objects": objects})
    );
    Ok(())
}

/// `scene-0000.toml` for i = 0.
pub fn file_name(i: u32) -> String {
    format!("scene-{i:04}.toml")
}

/// Parses `SEED:COUNT`.
pub fn parse_spec(s: &str) -> Result<(u64, u32), String> {
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?} is not SEED:COUNT"))?;
    let seed = a
        .trim()
        .parse::<u64>()
        .map_err(|e| format!("seed {a:?} of {s:?}: {e}"))?;
    let count = b
        .trim()
        .parse::<u32>()
        .map_err(|e| format!("count {b:?} of {s:?}: {e}"))?;
    Ok((seed, count))
}

/// The TOML text of scene `i` of generator seed `seed` (what `gen-scenarios` writes).
pub fn scene_text(seed: u64, i: u32) -> String {
    generate(seed, i).text
}

/// A generated scene.
pub struct Generated {
    pub text: String,
    pub objects: usize,
}

/// Why an object was made infeasible on purpose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Infeasible {
    Wide,
    Flat,
    Heavy,
}

struct Shape {
    family: String,
    outer: Vec<[f64; 2]>,
    holes: Vec<Vec<[f64; 2]>>,
    /// Whether a cylindrical / dome top shading suits it.
    elongated: bool,
    roundish: bool,
}

fn mix(seed: u64, i: u32) -> u64 {
    let mut z = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (u64::from(i) + 0x632b_e59b_d9b4_e019);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Footprint budget of a scene: sum of the objects' bounding-box areas (m²), about a third of
/// the table the camera sees from the start pose.
const AREA_BUDGET_M2: f64 = 0.021;
/// Share of objects made infeasible on purpose.
const INFEASIBLE_SHARE: f64 = 0.15;
/// The PG70's stroke and force the infeasible designs are measured against (the default config).
const STROKE_M: f64 = 0.069;
const GRIP_FORCE_N: f64 = 14.0;
const G: f64 = 9.81;
const HEAVY_MIN_HEIGHT_M: f64 = 0.06;

fn generate(seed: u64, i: u32) -> Generated {
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, i));
    let scene_seed = rng.random::<u64>() >> 12;
    let textures = ["none", "wood", "gravel", "noise"];
    let table_texture = textures[rng.random_range(0..textures.len())];
    let table_albedo = rng.random_range(0.35..0.9);
    let light_r = rng.random_range(0.25..0.7);
    let light_a = rng.random_range(0.0..TAU);
    let light = [
        light_r * light_a.cos(),
        light_r * light_a.sin(),
        rng.random_range(0.6..1.5),
    ];
    let light_radius = rng.random_range(0.0..0.06);
    let intensity = rng.random_range(0.75..1.25);
    let blur = rng.random_range(0.4..1.1);
    let min_gap = rng.random_range(0.004..0.02);
    let n_target = rng.random_range(1..=8usize);

    let mut text = String::new();
    let _ = writeln!(
        text,
        "# Generated by `robot-sim gen-scenarios --seed {seed}` (scene {i}); do not edit: the\n\
         # held-out hashes cover these files. Poses are drawn when the scene is loaded.\n\
         [scene]\nseed = {scene_seed}\n\
         description = \"generated {seed}/{i}: {n_target} objects drawn\"\n\
         table_texture = \"{table_texture}\"\ntable_albedo = {table_albedo:.3}\n\
         random_poses = true\nmin_gap_m = {min_gap:.4}\n\
         light = {{ pos_m = [{:.3}, {:.3}, {:.3}], radius_m = {light_radius:.3}, intensity = {intensity:.3} }}\n\
         effects = {{ blur_px = {blur:.2} }}",
        light[0], light[1], light[2]
    );
    let mut budget = AREA_BUDGET_M2;
    let mut written = 0usize;
    for k in 0..n_target {
        let Some(obj) = object(&mut rng, k, written, &mut budget) else {
            continue;
        };
        text.push('\n');
        text.push_str(&obj);
        written += 1;
    }
    Generated {
        text,
        objects: written,
    }
}

fn log_uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    (rng.random_range(lo.ln()..hi.ln())).exp()
}

fn fmt_ring(r: &[[f64; 2]]) -> String {
    let v: Vec<String> = r
        .iter()
        .map(|p| format!("[{:.5}, {:.5}]", p[0], p[1]))
        .collect();
    format!("[{}]", v.join(", "))
}

/// One `[[object]]` table, or `None` when the budget is spent.
fn object(rng: &mut ChaCha8Rng, k: usize, placed: usize, budget: &mut f64) -> Option<String> {
    let infeasible = if rng.random::<f64>() < INFEASIBLE_SHARE {
        Some(match rng.random_range(0..3) {
            0 => Infeasible::Wide,
            1 => Infeasible::Flat,
            _ => Infeasible::Heavy,
        })
    } else {
        None
    };
    let mut friction = rng.random_range(0.2..0.8);
    let mut density = rng.random_range(150.0..2500.0);
    let mut tries = 0;
    let (shape, scale_len) = loop {
        tries += 1;
        let (shape, len) = match infeasible {
            Some(Infeasible::Wide) => wide_shape(rng),
            Some(Infeasible::Heavy) => heavy_shape(rng, &mut friction, &mut density),
            _ => {
                let s = any_shape(rng);
                let lo = if s.elongated { 0.05 } else { 0.02 };
                (s, log_uniform(rng, lo, 0.25))
            }
        };
        let b = geom::bounds(&shape.outer);
        let longest = (b[2] - b[0]).max(b[3] - b[1]);
        let f = len / longest;
        let area = (b[2] - b[0]) * (b[3] - b[1]) * f * f;
        // an object this large crowds out the rest; the first one always fits
        if area <= *budget || (placed == 0 && area <= 1.5 * AREA_BUDGET_M2) {
            *budget -= area;
            break (shape, f);
        }
        if tries >= 6 {
            return None;
        }
    };
    let scale = |r: &[[f64; 2]]| -> Vec<[f64; 2]> {
        r.iter()
            .map(|p| [p[0] * scale_len, p[1] * scale_len])
            .collect()
    };
    let mut outer = scale(&shape.outer);
    let mut holes: Vec<Vec<[f64; 2]>> = shape.holes.iter().map(|h| scale(h)).collect();
    // centre the bounding box on the object frame's origin (the cylinder/dome shading is
    // symmetric about it)
    let b = geom::bounds(&outer);
    let c = [0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3])];
    for p in outer.iter_mut().chain(holes.iter_mut().flatten()) {
        p[0] -= c[0];
        p[1] -= c[1];
    }
    let b = geom::bounds(&outer);
    let longest = (b[2] - b[0]).max(b[3] - b[1]);
    let shortest = (b[2] - b[0]).min(b[3] - b[1]);

    let height = match infeasible {
        Some(Infeasible::Flat) => rng.random_range(0.003..0.0045),
        Some(Infeasible::Heavy) => rng.random_range(HEAVY_MIN_HEIGHT_M..0.10),
        _ => {
            let hi = (1.2 * longest).clamp(0.008, 0.10);
            log_uniform(rng, 0.004, hi)
        }
    };
    let profile = if shape.elongated && rng.random::<f64>() < 0.45 {
        "cylinder"
    } else if shape.roundish && rng.random::<f64>() < 0.35 {
        "dome"
    } else {
        "flat"
    };
    let fill = match profile {
        "cylinder" => PI / 4.0,
        "dome" => 2.0 / 3.0,
        _ => 1.0,
    };
    let area = geom::signed_area(&outer).abs()
        - holes
            .iter()
            .map(|h| geom::signed_area(h).abs())
            .sum::<f64>();
    let mass = (density * area * height * fill).clamp(1e-4, 19.0);
    // centre of mass: up to a quarter of the longest side off the centroid, inside the outline
    let centroid = geom::region_centroid(&outer, &holes);
    let mut com = [0.0, 0.0];
    if rng.random::<f64>() < 0.75 {
        let r = 0.25 * longest * rng.random::<f64>().sqrt();
        let a = rng.random_range(0.0..TAU);
        let mut d = [r * a.cos(), r * a.sin()];
        for _ in 0..6 {
            let p = [centroid[0] + d[0], centroid[1] + d[1]];
            if geom::point_in_ring(p, &outer) {
                com = d;
                break;
            }
            d = [0.5 * d[0], 0.5 * d[1]];
        }
    }
    let albedo = rng.random_range(0.05..0.95);
    let specular = if rng.random::<f64>() < 0.35 {
        0.0
    } else {
        rng.random_range(0.05..0.9)
    };
    let shininess = log_uniform(rng, 10.0, 200.0);
    let texture = ["none", "none", "stripes", "label", "noise"][rng.random_range(0..5)];
    let placement = match rng.random::<f64>() {
        x if x < 0.2 && placed > 0 => "touching",
        x if x < 0.3 => "border",
        _ => "free",
    };
    let design = match infeasible {
        None => "".to_string(),
        Some(Infeasible::Wide) => "; infeasible by design: wider than the stroke".into(),
        Some(Infeasible::Flat) => "; infeasible by design: too flat".into(),
        Some(Infeasible::Heavy) => "; infeasible by design: too heavy for the grip".into(),
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        "[[object]]\nname = \"g{k}-{}\"\nnote = \"{}, {:.0} × {:.0} mm{design}\"",
        shape.family.split(' ').next().unwrap_or("shape"),
        shape.family,
        1e3 * longest,
        1e3 * shortest
    );
    if holes.is_empty() {
        let _ = writeln!(
            s,
            "shape = {{ kind = \"polygon\", points_m = {} }}",
            fmt_ring(&outer)
        );
    } else {
        let hs: Vec<String> = holes.iter().map(|h| fmt_ring(h)).collect();
        let _ = writeln!(
            s,
            "shape = {{ kind = \"polygon\", points_m = {}, holes_m = [{}] }}",
            fmt_ring(&outer),
            hs.join(", ")
        );
    }
    let _ = writeln!(
        s,
        "height_m = {height:.4}\nmass_kg = {mass:.4}\ncom_offset_m = [{:.4}, {:.4}]\n\
         friction = {friction:.3}\nalbedo = {albedo:.3}\nspecular = {specular:.3}\n\
         shininess = {shininess:.1}\ntexture = \"{texture}\"\ntop_profile = \"{profile}\"\n\
         placement = \"{placement}\"",
        com[0], com[1]
    );
    Some(s)
}

fn ellipse_pts(n: usize, a: f64, b: f64) -> Vec<[f64; 2]> {
    (0..n)
        .map(|k| {
            let t = TAU * k as f64 / n as f64;
            [a * t.cos(), b * t.sin()]
        })
        .collect()
}

fn reversed(mut r: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    r.reverse();
    r
}

fn ccw(r: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    if geom::signed_area(&r) < 0.0 {
        reversed(r)
    } else {
        r
    }
}

/// Andrew's monotone chain, counter-clockwise.
fn convex_hull(mut p: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut h: Vec<[f64; 2]> = Vec::new();
    for pass in 0..2 {
        let start = h.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
    }
    h
}

fn superellipse(n_exp: f64, a: f64, b: f64, n: usize) -> Vec<[f64; 2]> {
    (0..n)
        .map(|k| {
            let t = TAU * k as f64 / n as f64;
            let (s, c) = t.sin_cos();
            let e = 2.0 / n_exp;
            [
                a * c.signum() * c.abs().powf(e),
                b * s.signum() * s.abs().powf(e),
            ]
        })
        .collect()
}

/// A rectilinear outline from a list of axis-aligned rectangles that share edges is awkward to
/// union in general, so each union family is written out as its outline.
fn rectilinear(rng: &mut ChaCha8Rng, kind: &str) -> Vec<[f64; 2]> {
    let w1 = rng.random_range(0.15..0.4);
    let w2 = rng.random_range(0.15..0.4);
    match kind {
        "L" => {
            let h = rng.random_range(0.5..1.0);
            vec![
                [0.0, 0.0],
                [1.0, 0.0],
                [1.0, w1],
                [w2, w1],
                [w2, h],
                [0.0, h],
            ]
        }
        "T" => {
            let h = rng.random_range(0.5..1.0);
            let c = 0.5;
            vec![
                [c - w2 / 2.0, 0.0],
                [c + w2 / 2.0, 0.0],
                [c + w2 / 2.0, h - w1],
                [1.0, h - w1],
                [1.0, h],
                [0.0, h],
                [0.0, h - w1],
                [c - w2 / 2.0, h - w1],
            ]
        }
        "U" => {
            let h = rng.random_range(0.4..0.9);
            let w3 = rng.random_range(0.15..0.35);
            vec![
                [0.0, 0.0],
                [1.0, 0.0],
                [1.0, h],
                [1.0 - w3, h],
                [1.0 - w3, w1],
                [w2, w1],
                [w2, h],
                [0.0, h],
            ]
        }
        _ => {
            // cross, arms of different lengths
            let (l, r) = (rng.random_range(0.2..0.45), rng.random_range(0.2..0.45));
            let (d, u) = (rng.random_range(0.2..0.45), rng.random_range(0.2..0.45));
            let (hw, hv) = (w1 / 2.0, w2 / 2.0);
            vec![
                [-hv, -d],
                [hv, -d],
                [hv, -hw],
                [r, -hw],
                [r, hw],
                [hv, hw],
                [hv, u],
                [-hv, u],
                [-hv, hw],
                [-l, hw],
                [-l, -hw],
                [-hv, -hw],
            ]
        }
    }
}

/// A handle along −x joined to a head: an elliptic (spoon), round (pan) or round-with-hole (key)
/// head, or a rectangular head across the handle's end (hammer).
fn handle_head(rng: &mut ChaCha8Rng, kind: &str) -> (Vec<[f64; 2]>, Vec<Vec<[f64; 2]>>) {
    let handle_len = rng.random_range(1.0..2.5);
    let w = rng.random_range(0.06..0.16); // handle half-width (head radius 0.5 … 1)
    match kind {
        "hammer" => {
            let head_h = rng.random_range(0.6..1.2);
            let head_w = rng.random_range(0.15..0.35);
            let ring = vec![
                [-handle_len, -w],
                [0.0, -w],
                [0.0, -head_h / 2.0],
                [head_w, -head_h / 2.0],
                [head_w, head_h / 2.0],
                [0.0, head_h / 2.0],
                [0.0, w],
                [-handle_len, w],
            ];
            (ring, vec![])
        }
        _ => {
            let (a, b): (f64, f64) = match kind {
                "spoon" => (rng.random_range(0.35..0.7), rng.random_range(0.22..0.4)),
                _ => {
                    let r = rng.random_range(0.3..0.55);
                    (r, r)
                }
            };
            let b = b.max(1.5 * w);
            let phi0 = (w / b).asin();
            let mut ring = vec![[-handle_len, -w]];
            let n = 40;
            for k in 0..=n {
                let phi = PI + phi0 + (TAU - 2.0 * phi0) * k as f64 / n as f64;
                ring.push([a + a * phi.cos(), b * phi.sin()]);
            }
            ring.push([-handle_len, w]);
            if kind == "key" {
                // bit teeth on the handle's lower side near its end
                let mut teeth = Vec::new();
                let x0 = -handle_len;
                let tw = 0.12 * handle_len;
                for t in 0..3 {
                    let xa = x0 + 0.1 * handle_len + t as f64 * tw;
                    let depth = rng.random_range(0.5..1.2) * w;
                    teeth.push([xa + 0.5 * tw, -w - depth]);
                    teeth.push([xa + 0.9 * tw, -w]);
                }
                // insert after the first vertex (the handle's lower left)
                let mut r2 = vec![ring[0]];
                r2.push([x0 + 0.1 * handle_len, -w]);
                r2.extend(teeth);
                r2.extend_from_slice(&ring[1..]);
                ring = r2;
                let hole = reversed(
                    ellipse_pts(20, 0.35 * a, 0.35 * b)
                        .into_iter()
                        .map(|p| [p[0] + 1.2 * a, p[1]])
                        .collect(),
                );
                return (ring, vec![hole]);
            }
            (ring, vec![])
        }
    }
}

fn any_shape(rng: &mut ChaCha8Rng) -> Shape {
    let pick = rng.random::<f64>();
    let mk = |family: String, outer: Vec<[f64; 2]>, elongated: bool, roundish: bool| Shape {
        family,
        outer: ccw(outer),
        holes: vec![],
        elongated,
        roundish,
    };
    if pick < 0.12 {
        let n = rng.random_range(5..=12);
        let asp = rng.random_range(1.0..3.0);
        let pts: Vec<[f64; 2]> = (0..n)
            .map(|_| {
                let t = rng.random_range(0.0..TAU);
                let r = rng.random_range(0.85..1.15);
                [r * t.cos(), r * t.sin() / asp]
            })
            .collect();
        let hull = convex_hull(pts);
        mk(
            format!("convex {} vertices", hull.len()),
            hull,
            asp > 2.2,
            false,
        )
    } else if pick < 0.22 {
        let n = rng.random_range(7..=14);
        let asp = rng.random_range(1.0..2.5);
        let mut ts: Vec<f64> = (0..n).map(|_| rng.random_range(0.0..TAU)).collect();
        ts.sort_by(f64::total_cmp);
        ts.dedup_by(|a, b| (*a - *b).abs() < 0.05);
        let pts: Vec<[f64; 2]> = ts
            .iter()
            .map(|&t| {
                let r = rng.random_range(0.45..1.0);
                [r * t.cos(), r * t.sin() / asp]
            })
            .collect();
        mk(
            format!("concave {} vertices", pts.len()),
            pts,
            asp > 2.0,
            false,
        )
    } else if pick < 0.30 {
        let k = rng.random_range(4..=8);
        let inner = rng.random_range(0.35..0.75);
        let asp = rng.random_range(1.0..1.6);
        let rot = rng.random_range(0.0..PI);
        let pts: Vec<[f64; 2]> = (0..2 * k)
            .map(|j| {
                let t = rot + PI * j as f64 / k as f64;
                let r = if j % 2 == 0 { 1.0 } else { inner };
                [r * t.cos(), r * t.sin() / asp]
            })
            .collect();
        mk(format!("star {k} points"), pts, false, false)
    } else if pick < 0.42 {
        let e = log_uniform(rng, 0.7, 5.0);
        let asp = log_uniform(rng, 1.0, 5.0);
        mk(
            format!("superellipse n {e:.1} aspect {asp:.1}"),
            superellipse(e, 1.0, 1.0 / asp, 56),
            asp > 2.5,
            e >= 1.5,
        )
    } else if pick < 0.48 {
        mk("disc".into(), ellipse_pts(48, 1.0, 1.0), false, true)
    } else if pick < 0.53 {
        let inner = rng.random_range(0.4..0.75);
        Shape {
            family: format!("ring inner {inner:.2}"),
            outer: ellipse_pts(48, 1.0, 1.0),
            holes: vec![reversed(ellipse_pts(36, inner, inner))],
            elongated: false,
            roundish: false,
        }
    } else if pick < 0.65 {
        let kind = ["L", "T", "U", "cross"][rng.random_range(0..4)];
        let r = rectilinear(rng, kind);
        mk(format!("{kind} union"), r, false, false)
    } else if pick < 0.80 {
        let kind = ["spoon", "pan", "hammer", "key"][rng.random_range(0..4)];
        let (outer, holes) = handle_head(rng, kind);
        Shape {
            family: format!("{kind} handle and head"),
            outer: ccw(outer),
            holes,
            elongated: true,
            roundish: false,
        }
    } else if pick < 0.92 {
        let len = 1.0;
        let w = rng.random_range(0.03..0.12) / 2.0;
        let taper = rng.random_range(0.5..1.0);
        let pts = if rng.random::<f64>() < 0.5 {
            vec![
                [-len / 2.0, -w * taper],
                [len / 2.0, -w],
                [len / 2.0, w],
                [-len / 2.0, w * taper],
            ]
        } else {
            // rounded ends
            let mut v = Vec::new();
            for k in 0..=8 {
                let t = -PI / 2.0 + PI * k as f64 / 8.0;
                v.push([len / 2.0 - w + w * t.cos(), w * t.sin()]);
            }
            for k in 0..=8 {
                let t = PI / 2.0 + PI * k as f64 / 8.0;
                v.push([-len / 2.0 + w + w * t.cos(), w * t.sin()]);
            }
            v
        };
        mk(format!("stick width {:.3}", 2.0 * w), pts, true, false)
    } else {
        let base = if rng.random::<f64>() < 0.5 {
            superellipse(
                log_uniform(rng, 1.5, 4.0),
                1.0,
                rng.random_range(0.5..1.0),
                48,
            )
        } else {
            convex_hull(
                (0..10)
                    .map(|_| {
                        let t = rng.random_range(0.0..TAU);
                        [t.cos(), 0.8 * t.sin()]
                    })
                    .collect(),
            )
        };
        let s = rng.random_range(0.25..0.5);
        let off = [rng.random_range(-0.2..0.2), rng.random_range(-0.15..0.15)];
        let hole: Vec<[f64; 2]> = base
            .iter()
            .map(|p| [s * p[0] + off[0], s * p[1] + off[1]])
            .collect();
        Shape {
            family: format!("holed plate hole {s:.2}"),
            outer: ccw(base),
            holes: vec![reversed(ccw(hole))],
            elongated: false,
            roundish: false,
        }
    }
}

/// Wider than the stroke in every direction: a disc, a square or a rounded square whose
/// narrowest width exceeds the jaws' opening.
fn wide_shape(rng: &mut ChaCha8Rng) -> (Shape, f64) {
    let min_w = rng.random_range(STROKE_M + 0.006..0.14);
    let (family, outer, longest) = match rng.random_range(0..3) {
        0 => ("disc wide".to_string(), ellipse_pts(48, 1.0, 1.0), min_w),
        1 => {
            let asp = rng.random_range(1.0..1.5);
            (
                "box wide".into(),
                vec![[-asp, -1.0], [asp, -1.0], [asp, 1.0], [-asp, 1.0]],
                min_w * asp,
            )
        }
        _ => {
            let e = rng.random_range(2.5..5.0);
            (
                format!("superellipse wide n {e:.1}"),
                superellipse(e, 1.0, 1.0, 56),
                min_w,
            )
        }
    };
    (
        Shape {
            family,
            outer: ccw(outer),
            holes: vec![],
            elongated: false,
            roundish: true,
        },
        longest,
    )
}

/// Graspable in width but heavier than the grip carries: 2·μ·F < m·g with 30 % to spare.
fn heavy_shape(rng: &mut ChaCha8Rng, friction: &mut f64, density: &mut f64) -> (Shape, f64) {
    *density = rng.random_range(2000.0..2500.0);
    let w = rng.random_range(0.04..0.058);
    let len_max: f64 = 0.22;
    // sized for the lowest height it may get: taller is only heavier
    let mass_max = *density * w * len_max * HEAVY_MIN_HEIGHT_M;
    let mu_max = (mass_max * G / (2.0 * GRIP_FORCE_N) / 1.3).min(0.8);
    *friction = rng.random_range(0.2..mu_max.max(0.2001));
    let mass_needed = 1.3 * 2.0 * *friction * GRIP_FORCE_N / G;
    let len = (mass_needed / (*density * w * HEAVY_MIN_HEIGHT_M)).clamp(w, len_max);
    let outer = vec![
        [-len / 2.0, -w / 2.0],
        [len / 2.0, -w / 2.0],
        [len / 2.0, w / 2.0],
        [-len / 2.0, w / 2.0],
    ];
    (
        Shape {
            family: "brick heavy".into(),
            outer,
            holes: vec![],
            elongated: false,
            roundish: false,
        },
        len,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{LoadOptions, Scene};
    use std::path::Path;

    #[test]
    fn scenes_depend_only_on_seed_and_index() {
        for i in [0, 5, 17] {
            assert_eq!(scene_text(3, i), scene_text(3, i));
        }
        assert_ne!(scene_text(3, 0), scene_text(4, 0));
        assert_ne!(scene_text(3, 0), scene_text(3, 1));
    }

    /// SHA-256 (FIPS 180-4), for checking the generator against the committed held-out hashes.
    fn sha256_hex(data: &[u8]) -> String {
        const K: [u32; 64] = [
            0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4,
            0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe,
            0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f,
            0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7,
            0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc,
            0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b,
            0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116,
            0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
            0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
            0xc67178f2,
        ];
        let mut h: [u32; 8] = [
            0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab,
            0x5be0cd19,
        ];
        let mut msg = data.to_vec();
        let bits = (data.len() as u64).wrapping_mul(8);
        msg.push(0x80);
        while msg.len() % 64 != 56 {
            msg.push(0);
        }
        msg.extend_from_slice(&bits.to_be_bytes());
        for chunk in msg.chunks(64) {
            let mut w = [0u32; 64];
            for t in 0..16 {
                w[t] = u32::from_be_bytes([
                    chunk[4 * t],
                    chunk[4 * t + 1],
                    chunk[4 * t + 2],
                    chunk[4 * t + 3],
                ]);
            }
            for t in 16..64 {
                let s0 = w[t - 15].rotate_right(7) ^ w[t - 15].rotate_right(18) ^ (w[t - 15] >> 3);
                let s1 = w[t - 2].rotate_right(17) ^ w[t - 2].rotate_right(19) ^ (w[t - 2] >> 10);
                w[t] = w[t - 16]
                    .wrapping_add(s0)
                    .wrapping_add(w[t - 7])
                    .wrapping_add(s1);
            }
            let mut v = h;
            for t in 0..64 {
                let s1 = v[4].rotate_right(6) ^ v[4].rotate_right(11) ^ v[4].rotate_right(25);
                let ch = (v[4] & v[5]) ^ (!v[4] & v[6]);
                let t1 = v[7]
                    .wrapping_add(s1)
                    .wrapping_add(ch)
                    .wrapping_add(K[t])
                    .wrapping_add(w[t]);
                let s0 = v[0].rotate_right(2) ^ v[0].rotate_right(13) ^ v[0].rotate_right(22);
                let maj = (v[0] & v[1]) ^ (v[0] & v[2]) ^ (v[1] & v[2]);
                let t2 = s0.wrapping_add(maj);
                v = [
                    t1.wrapping_add(t2),
                    v[0],
                    v[1],
                    v[2],
                    v[3].wrapping_add(t1),
                    v[4],
                    v[5],
                    v[6],
                ];
            }
            for (a, b) in h.iter_mut().zip(v) {
                *a = a.wrapping_add(b);
            }
        }
        h.iter().map(|x| format!("{x:08x}")).collect()
    }

    #[test]
    fn the_generator_still_writes_the_committed_held_out_scenes() {
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/generated/HELD_OUT.sha256");
        let text = std::fs::read_to_string(&path).expect("HELD_OUT.sha256");
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 300);
        // every 7th scene (all 300 take a few seconds in a debug build)
        for (i, line) in lines.iter().enumerate().step_by(7) {
            let (hash, name) = line.split_once("  ").expect("sha256sum format");
            assert_eq!(name, file_name(i as u32));
            assert_eq!(
                sha256_hex(scene_text(7_000_001, i as u32).as_bytes()),
                hash,
                "{name}"
            );
        }
    }

    #[test]
    fn parse_spec_reads_seed_and_count() {
        assert_eq!(parse_spec("7000001:300"), Ok((7_000_001, 300)));
        assert!(parse_spec("7000001").is_err());
        assert!(parse_spec("x:3").is_err());
    }

    #[test]
    fn every_generated_scene_loads_places_and_holds_what_the_issue_lists() {
        let mut families = std::collections::BTreeSet::new();
        let (mut n, mut infeasible, mut touching, mut border, mut holed) = (0, 0, 0, 0, 0);
        let mut profiles = std::collections::BTreeSet::new();
        for i in 0..80 {
            let text = scene_text(11, i);
            let s = Scene::from_toml_str(&text, Path::new(&file_name(i)), &LoadOptions::default())
                .unwrap_or_else(|e| panic!("scene {i}: {e}\n{text}"));
            assert!((1..=8).contains(&s.objects.len()), "scene {i}");
            for o in &s.objects {
                n += 1;
                families.insert(o.name.split('-').nth(1).unwrap_or("").to_string());
                let b = geom::bounds(&o.outer_obj_m);
                let longest = (b[2] - b[0]).max(b[3] - b[1]);
                assert!((0.019..=0.26).contains(&longest), "{} {longest}", o.name);
                assert!((0.003..=0.1).contains(&o.height_m), "{}", o.name);
                assert!((0.2..=0.8).contains(&o.friction), "{}", o.name);
                let c = o.centroid_obj();
                let com = [c[0] + o.com_offset_m[0], c[1] + o.com_offset_m[1]];
                assert!(
                    o.com_offset_m[0].hypot(o.com_offset_m[1]) <= 0.25 * longest + 1e-4,
                    "{}",
                    o.name
                );
                assert!(
                    o.com_offset_m == [0.0, 0.0] || geom::point_in_ring(com, &o.outer_obj_m),
                    "{}",
                    o.name
                );
                holed += usize::from(!o.holes_obj_m.is_empty());
                profiles.insert(format!("{:?}", o.top_profile));
                let note = o.note.clone().unwrap_or_default();
                infeasible += usize::from(note.contains("infeasible by design"));
                if note.contains("too heavy") {
                    assert!(
                        2.0 * o.friction * GRIP_FORCE_N < o.mass_kg * G,
                        "{}",
                        o.name
                    );
                }
                if note.contains("wider than the stroke") {
                    let w = (b[2] - b[0]).min(b[3] - b[1]);
                    assert!(w > STROKE_M, "{}", o.name);
                }
            }
            touching += text.matches("placement = \"touching\"").count();
            border += text.matches("placement = \"border\"").count();
        }
        for f in [
            "convex",
            "concave",
            "star",
            "superellipse",
            "disc",
            "ring",
            "L",
            "spoon",
            "stick",
            "holed",
        ] {
            assert!(families.contains(f), "{f} missing from {families:?}");
        }
        assert!(profiles.len() == 3, "{profiles:?}");
        let share = infeasible as f64 / n as f64;
        assert!((0.07..0.25).contains(&share), "{infeasible}/{n}");
        assert!(
            touching > 10 && border > 10 && holed > 5,
            "{touching} {border} {holed}"
        );
    }
}
