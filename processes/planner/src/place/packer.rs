//! Online packer: a clearance model (inflate / grip-axis, optional tray rim) on top of the
//! free-space engine, and the placement rules (thesis objectives × corner heuristics, the
//! MaxRects reference rules, and our own rules).
//!
//! Boxes arrive one at a time and are never moved once placed; the decision for a box depends
//! only on the boxes before it.
//!
//! Units: the caller's lengths (metres in the cell, `planner place`, the `planner/place` service
//! and the benchmark alike) are rounded to the grid of the geometric quantum `eps`, and every
//! geometric decision is exact arithmetic on that integer grid. Every score is dimensionless (a
//! length is always divided by another length, in one division), so a stream scaled by any
//! factor that keeps it on the grid gets the identical placements, scaled.

use super::engine::FreeSpace;
use super::geom::{Axis, Rect};
use super::method::{Corner, Method, Objective, TidyWeights};

/// The geometric quantum for metre inputs (1 nm): lengths are rounded to multiples of it.
pub const EPS_M: f64 = 1e-9;

/// Largest length in quanta: sums and differences of grid values stay exact in `f64`.
const MAX_QUANTA: f64 = (1u64 << 50) as f64;

/// Jaw-clearance model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Clearance {
    /// Thesis §3.3.3: every box grown by g/2 on every side.
    Inflate,
    /// Clearance-zone model: free strips of width g on the two gripped sides only.
    GripAxis,
}

impl Clearance {
    pub fn name(self) -> &'static str {
        match self {
            Clearance::Inflate => "inflate",
            Clearance::GripAxis => "grip-axis",
        }
    }
}

impl std::str::FromStr for Clearance {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "inflate" => Ok(Clearance::Inflate),
            "grip-axis" | "grip_axis" | "gripaxis" => Ok(Clearance::GripAxis),
            _ => Err(format!(
                "unknown clearance model {s:?} (allowed: inflate, grip-axis)"
            )),
        }
    }
}

/// How the grip axis of an arriving box is given.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Grip {
    /// The jaws close along this axis of the box as it arrives (unturned).
    Fixed(Axis),
    /// The packer may choose (upper bound: needs a jaw stroke ≥ the long side).
    Free,
}

impl Grip {
    /// The grip after a 90° turn of the box.
    pub fn turned(self) -> Grip {
        match self {
            Grip::Fixed(a) => Grip::Fixed(a.other()),
            Grip::Free => Grip::Free,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PackerConfig {
    /// Tray floor size (metres in the cell and the benchmark).
    pub tray_w: f64,
    pub tray_h: f64,
    /// Jaw thickness g: minimum separation between neighbours on clearance sides.
    pub gap: f64,
    pub clearance: Clearance,
    /// A tray rim blocks the jaws: boxes keep g to the walls on their clearance sides.
    pub rim: bool,
    pub method: Method,
    /// Geometric quantum ([`EPS_M`] for metres): every length is rounded to a multiple of it.
    pub eps: f64,
}

/// A configuration the packer cannot work with.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("unable to pack since eps = {0} is not a positive finite length")]
    Eps(f64),
    #[error(
        "unable to pack since {field} = {value} is not a finite length in [0, {max}] (eps = {eps})"
    )]
    Length {
        field: &'static str,
        value: f64,
        max: f64,
        eps: f64,
    },
}

impl PackerConfig {
    /// Checks the configuration: `eps` positive, tray sides positive and gap non-negative, all
    /// within the exact range of the grid (2⁵⁰ quanta).
    pub fn check(&self) -> Result<(), ConfigError> {
        let e = self.eps;
        if !(e.is_finite() && e > 0.0) {
            return Err(ConfigError::Eps(e));
        }
        let max = MAX_QUANTA * e / 4.0;
        for (field, value, min_q) in [
            ("tray_w", self.tray_w, 1.0),
            ("tray_h", self.tray_h, 1.0),
            ("gap", self.gap, 0.0),
        ] {
            if !(value.is_finite() && (value / e).round() >= min_q && value <= max) {
                return Err(ConfigError::Length {
                    field,
                    value,
                    max,
                    eps: e,
                });
            }
        }
        Ok(())
    }
}

/// What a fill does with a box that fits nowhere.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The fill ends at the first box that does not fit (the tray is closed).
    Stop,
    /// The box goes elsewhere and the rest of the stream is still tried.
    Skip,
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "stop" => Ok(Mode::Stop),
            "skip" => Ok(Mode::Skip),
            _ => Err(format!("unknown mode {s:?} (allowed: stop, skip)")),
        }
    }
}

/// One box of a stream: real size as it arrives (unturned) and its grip.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StreamBox {
    pub w: f64,
    pub h: f64,
    pub grip: Grip,
}

/// Fills the (emptied) tray from `stream` in order — the one path of `planner place` and the
/// benchmark. `on(i, placement)` is called for every box tried (`None` = it fits nowhere); with
/// [`Mode::Stop`] the boxes after the first that does not fit are not tried. Returns the number
/// of boxes tried.
pub fn fill_stream(
    p: &mut Packer,
    stream: &[StreamBox],
    mode: Mode,
    mut on: impl FnMut(usize, Option<&Placed>),
) -> usize {
    p.reset();
    for (i, b) in stream.iter().enumerate() {
        let r = p.insert(b.w, b.h, b.grip);
        on(i, r.as_ref());
        if r.is_none() && mode == Mode::Stop {
            return i + 1;
        }
    }
    stream.len()
}

/// A placed box: its real footprint in the tray frame after the turn.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Placed {
    pub x: f64,
    pub y: f64,
    pub w: f64,
    pub h: f64,
    pub rotated: bool,
    pub grip_axis: Axis,
}

impl Placed {
    pub fn rect(&self) -> Rect {
        Rect::from_xywh(self.x, self.y, self.w, self.h)
    }
}

/// One way to put the box down: which engine, engine-space size (quanta), turn, grip axis after
/// the turn.
#[derive(Clone, Copy, Debug)]
struct Variant {
    core: usize,
    w: f64,
    h: f64,
    rotated: bool,
    grip: Axis,
}

/// A candidate placement in one engine's coordinates (quanta).
#[derive(Clone, Copy, Debug)]
struct Cand {
    vi: usize,
    x: f64,
    y: f64,
}

type Key = [f64; 6];

#[inline]
fn less(a: &Key, b: &Key) -> bool {
    for i in 0..6 {
        if a[i] < b[i] {
            return true;
        }
        if a[i] > b[i] {
            return false;
        }
    }
    false
}

/// Corner c of free rect f for a box w×h: 0 = min-min, 1 = max-x, 2 = max-y, 3 = max-max.
#[inline]
fn corner_pos(f: &Rect, c: usize, w: f64, h: f64) -> (f64, f64) {
    match c {
        0 => (f.x0, f.y0),
        1 => (f.x1 - w, f.y0),
        2 => (f.x0, f.y1 - h),
        _ => (f.x1 - w, f.y1 - h),
    }
}

/// The corner of `f` nearest to a corner of `t` (lexicographic on the sorted per-axis distance)
/// and that distance: the thesis's (p_near, d_f).
#[inline]
fn nearest_corner(f: &Rect, t: &Rect) -> (usize, f64, f64) {
    let l = f.x0 - t.x0;
    let r = t.x1 - f.x1;
    let b = f.y0 - t.y0;
    let u = t.y1 - f.y1;
    let d = [(l, b), (r, b), (l, u), (r, u)];
    let mut best = 0;
    let mut bd = (l.min(b), l.max(b));
    for (c, &(dx, dy)) in d.iter().enumerate().skip(1) {
        let s = (dx.min(dy), dx.max(dy));
        if s.0 < bd.0 || (s.0 == bd.0 && s.1 < bd.1) {
            best = c;
            bd = s;
        }
    }
    (best, bd.0, bd.1)
}

/// Exact `a·b − c·d` of grid values (areas exceed f64's exact range), as f64 for a key.
#[inline]
fn area_diff(a: f64, b: f64, c: f64, d: f64) -> f64 {
    ((a as i128) * (b as i128) - (c as i128) * (d as i128)) as f64
}

/// A seen box size for the look rule: canonical (long side first, grip turned along), in quanta.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Seen {
    w: f64,
    h: f64,
    grip: Grip,
    count: u32,
}

pub struct Packer {
    cfg: PackerConfig,
    /// Tray and gap in quanta.
    tw: f64,
    th: f64,
    g: f64,
    cores: Vec<FreeSpace>,
    placed: Vec<Placed>,
    area: f64,
    /// Σ (w/W)·(h/H) of the placed boxes on the grid: the utilisation, identical at every scale.
    fill: f64,
    /// Smallest box side placed so far, quanta (online statistic for waste-aware rules).
    min_side: f64,
    variants: Vec<Variant>,
    pre: Vec<Pre>,
    /// Distinct box sizes on the tray (and the one being placed) with counts (the look rule).
    seen: Vec<Seen>,
    /// Pareto frontier of `seen` per grip.
    frontier: Vec<(f64, f64, Grip)>,
    frontier_backup: Vec<(f64, f64, Grip)>,
    tmp: Vec<FreeSpace>,
    cands: Vec<(Key, Cand)>,
}

impl Packer {
    /// A packer for `cfg`, which must pass [`PackerConfig::check`] (callers check it and report).
    pub fn new(cfg: PackerConfig) -> Packer {
        debug_assert!(cfg.check().is_ok(), "{:?}", cfg.check());
        let n = match cfg.clearance {
            Clearance::Inflate => 1,
            Clearance::GripAxis => 2,
        };
        let cores = (0..n)
            .map(|_| FreeSpace::new(Rect::new(0.0, 0.0, 1.0, 1.0), 0.0))
            .collect();
        let q = |v: f64| (v / cfg.eps).round();
        let mut p = Packer {
            cfg,
            tw: q(cfg.tray_w),
            th: q(cfg.tray_h),
            g: q(cfg.gap),
            cores,
            placed: Vec::with_capacity(64),
            area: 0.0,
            fill: 0.0,
            min_side: f64::INFINITY,
            variants: Vec::with_capacity(4),
            pre: Vec::with_capacity(128),
            seen: Vec::with_capacity(128),
            frontier: Vec::with_capacity(32),
            frontier_backup: Vec::with_capacity(32),
            tmp: Vec::new(),
            cands: Vec::with_capacity(256),
        };
        p.reset();
        p
    }

    pub fn config(&self) -> &PackerConfig {
        &self.cfg
    }

    /// A length in quanta (at least one quantum for sizes).
    #[inline]
    fn q(&self, v: f64) -> f64 {
        (v / self.cfg.eps).round()
    }

    /// Quanta back to the caller's unit.
    #[inline]
    fn unq(&self, v: f64) -> f64 {
        v * self.cfg.eps
    }

    /// Empties the tray.
    pub fn reset(&mut self) {
        let (w, h, g) = (self.tw, self.th, self.g);
        let rim = self.cfg.rim;
        self.placed.clear();
        self.area = 0.0;
        self.fill = 0.0;
        self.min_side = f64::INFINITY;
        self.seen.clear();
        self.frontier.clear();
        match self.cfg.clearance {
            Clearance::Inflate => {
                // engine space = boxes grown by g/2 per side; the tray grown by g/2 (boxes may
                // touch the walls) or shrunk by g/2 (rim: g between box and wall)
                let d = if rim { -g / 2.0 } else { g / 2.0 };
                self.cores[0].reset(Rect::new(0.0, 0.0, w, h).grow(d));
            }
            Clearance::GripAxis => {
                for a in [Axis::X, Axis::Y] {
                    let t = Rect::new(0.0, 0.0, w, h);
                    let t = if rim { t.dilate(a, -g) } else { t };
                    self.cores[a.index()].reset(t);
                }
            }
        }
    }

    pub fn placed(&self) -> &[Placed] {
        &self.placed
    }

    /// Real footprint area placed (the caller's unit squared).
    pub fn area(&self) -> f64 {
        self.area
    }

    /// Real footprint area placed / tray area (computed on the grid: scale-invariant).
    pub fn utilisation(&self) -> f64 {
        self.fill
    }

    /// The engines (one for inflate, [x, y] for grip-axis), in quanta — for tests and pictures.
    pub fn cores(&self) -> &[FreeSpace] {
        &self.cores
    }

    fn build_variants(&mut self, w: f64, h: f64, grip: Grip) {
        self.variants.clear();
        let g = self.g;
        match self.cfg.clearance {
            Clearance::Inflate => {
                let a = match grip {
                    Grip::Fixed(a) => a,
                    Grip::Free => Axis::X,
                };
                self.variants.push(Variant {
                    core: 0,
                    w: w + g,
                    h: h + g,
                    rotated: false,
                    grip: a,
                });
                self.variants.push(Variant {
                    core: 0,
                    w: h + g,
                    h: w + g,
                    rotated: true,
                    grip: a.other(),
                });
            }
            Clearance::GripAxis => match grip {
                Grip::Fixed(a) => {
                    self.variants.push(Variant {
                        core: a.index(),
                        w,
                        h,
                        rotated: false,
                        grip: a,
                    });
                    let b = a.other();
                    self.variants.push(Variant {
                        core: b.index(),
                        w: h,
                        h: w,
                        rotated: true,
                        grip: b,
                    });
                }
                Grip::Free => {
                    for (rot, a) in [
                        (false, Axis::X),
                        (false, Axis::Y),
                        (true, Axis::X),
                        (true, Axis::Y),
                    ] {
                        let (vw, vh) = if rot { (h, w) } else { (w, h) };
                        self.variants.push(Variant {
                            core: a.index(),
                            w: vw,
                            h: vh,
                            rotated: rot,
                            grip: a,
                        });
                    }
                }
            },
        }
    }

    /// Records a box size as seen (the look rule's statistics). Returns whether it was recorded.
    fn see(&mut self, w: f64, h: f64, grip: Grip) -> bool {
        if !matches!(self.cfg.method, Method::TidyLook(..)) {
            return false;
        }
        // canonical orientation: long side first (the grip axis turns with the box)
        let (cw, ch, cg) = if w >= h {
            (w, h, grip)
        } else {
            (h, w, grip.turned())
        };
        match self
            .seen
            .iter_mut()
            .find(|s| s.w == cw && s.h == ch && s.grip == cg)
        {
            Some(s) => s.count += 1,
            None => self.seen.push(Seen {
                w: cw,
                h: ch,
                grip: cg,
                count: 1,
            }),
        }
        let dominated = self
            .frontier
            .iter()
            .any(|f| f.2 == cg && f.0 >= cw && f.1 >= ch);
        if !dominated {
            self.frontier
                .retain(|f| !(f.2 == cg && cw >= f.0 && ch >= f.1));
            self.frontier.push((cw, ch, cg));
        }
        true
    }

    /// Takes back [`Packer::see`] for a box that was not placed.
    fn unsee(&mut self, w: f64, h: f64, grip: Grip) {
        let (cw, ch, cg) = if w >= h {
            (w, h, grip)
        } else {
            (h, w, grip.turned())
        };
        if let Some(i) = self
            .seen
            .iter()
            .position(|s| s.w == cw && s.h == ch && s.grip == cg)
        {
            self.seen[i].count -= 1;
            if self.seen[i].count == 0 {
                self.seen.remove(i);
            }
        }
        std::mem::swap(&mut self.frontier, &mut self.frontier_backup);
    }

    /// Places one box of real size `w`×`h` (unturned, in the tray frame); `None` = it fits
    /// nowhere (tray full for this box). Sizes must be finite and positive (checked by callers).
    pub fn insert(&mut self, w: f64, h: f64, grip: Grip) -> Option<Placed> {
        let (wq, hq) = (self.q(w).max(1.0), self.q(h).max(1.0));
        self.frontier_backup.clone_from(&self.frontier);
        let seen = self.see(wq, hq, grip);
        self.build_variants(wq, hq, grip);
        let cand = match self.cfg.method {
            Method::Thesis(obj, corner) => self.choose_thesis(obj, corner),
            Method::MrBssf => self.choose_mr(|f, v| {
                let lw = f.w() - v.w;
                let lh = f.h() - v.h;
                [lw.min(lh), lw.max(lh), 0.0, 0.0, 0.0, 0.0]
            }),
            Method::MrBaf => self.choose_mr(|f, v| {
                let lw = f.w() - v.w;
                let lh = f.h() - v.h;
                [
                    area_diff(f.w(), f.h(), v.w, v.h),
                    lw.min(lh),
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                ]
            }),
            Method::MrBl => self.choose_mr(|f, v| [f.y0 + v.h, f.x0, 0.0, 0.0, 0.0, 0.0]),
            Method::MrCp => self.choose_mr_cp(),
            Method::Cp4 => self.choose_cp4(),
            Method::Bssf4Cp => self.choose_bssf4_cp(),
            Method::Tidy => self.choose_tidy(TidyWeights::tidy(self.cfg.clearance)),
            Method::TidyFill => self.choose_tidy(TidyWeights::fill(self.cfg.clearance)),
            Method::TidyLook(k) => {
                self.choose_tidy_look(TidyWeights::tidy(self.cfg.clearance), k as usize)
            }
            Method::TidyWith(wt) => self.choose_tidy(wt),
        };
        let Some(cand) = cand else {
            if seen {
                self.unsee(wq, hq, grip);
            }
            return None;
        };
        let v = self.variants[cand.vi];
        let g = self.g;
        let (x, y) = match self.cfg.clearance {
            Clearance::Inflate => (cand.x + g / 2.0, cand.y + g / 2.0),
            Clearance::GripAxis => (cand.x, cand.y),
        };
        // the real sizes exactly as given (turned), not recomputed from the grid
        let (rw, rh) = if v.rotated { (h, w) } else { (w, h) };
        let p = Placed {
            x: self.unq(x),
            y: self.unq(y),
            w: rw,
            h: rh,
            rotated: v.rotated,
            grip_axis: v.grip,
        };
        let (qw, qh) = if v.rotated { (hq, wq) } else { (wq, hq) };
        self.commit(
            &p,
            Rect::from_xywh(x, y, qw, qh),
            Rect::from_xywh(cand.x, cand.y, v.w, v.h),
        );
        Some(p)
    }

    /// Marks a box that is already on the tray (e.g. from the supervisor's ledger) as occupied,
    /// without any decision. Its grip axis decides its clearance strips. The look rule counts it
    /// as seen, so a packer rebuilt from the boxes on the tray decides as the one that placed them.
    pub fn add_existing(&mut self, p: &Placed) {
        let b = Rect::from_xywh(
            self.q(p.x),
            self.q(p.y),
            self.q(p.w).max(1.0),
            self.q(p.h).max(1.0),
        );
        let grip = Grip::Fixed(if p.rotated {
            p.grip_axis.other()
        } else {
            p.grip_axis
        });
        let (w0, h0) = if p.rotated {
            (b.h(), b.w())
        } else {
            (b.w(), b.h())
        };
        self.see(w0, h0, grip);
        let engine_rect = match self.cfg.clearance {
            Clearance::Inflate => b.grow(self.g / 2.0),
            Clearance::GripAxis => b,
        };
        self.commit(p, b, engine_rect);
    }

    /// The obstacles a placed box (`b`: its real footprint in quanta) adds to each engine.
    fn obstacles_of(&self, grip: Axis, b: Rect, engine_rect: Rect) -> ([(usize, Rect); 4], usize) {
        let mut out = [(0, engine_rect); 4];
        let mut n = 0;
        match self.cfg.clearance {
            Clearance::Inflate => n = 1,
            Clearance::GripAxis => {
                let g = self.g;
                let own = b.dilate(grip, g);
                for a in [Axis::X, Axis::Y] {
                    out[n] = (a.index(), own);
                    n += 1;
                    if a != grip && g > 0.0 {
                        out[n] = (a.index(), b.dilate(a, g));
                        n += 1;
                    }
                }
            }
        }
        (out, n)
    }

    fn commit(&mut self, p: &Placed, b: Rect, engine_rect: Rect) {
        let (obs, n) = self.obstacles_of(p.grip_axis, b, engine_rect);
        for &(c, r) in &obs[..n] {
            self.cores[c].add_obstacle(r);
        }
        self.placed.push(*p);
        self.area += p.w * p.h;
        self.fill += (b.w() / self.tw) * (b.h() / self.th);
        self.min_side = self.min_side.min(b.w().min(b.h()));
    }

    #[inline]
    fn fits(f: &Rect, v: &Variant) -> bool {
        f.w() >= v.w && f.h() >= v.h
    }

    /// Reference MaxRects rules: placed at the free rectangle's min corner; ties → earlier free
    /// rectangle, then the unturned orientation (the library's scan order).
    fn choose_mr(&self, score: impl Fn(&Rect, &Variant) -> Key) -> Option<Cand> {
        let mut best: Option<(Key, Cand)> = None;
        for (vi, v) in self.variants.iter().enumerate() {
            for (fi, f) in self.cores[v.core].free().iter().enumerate() {
                if !Self::fits(f, v) {
                    continue;
                }
                let mut k = score(f, v);
                k[4] = fi as f64;
                k[5] = vi as f64;
                if best.as_ref().is_none_or(|(bk, _)| less(&k, bk)) {
                    best = Some((
                        k,
                        Cand {
                            vi,
                            x: f.x0,
                            y: f.y0,
                        },
                    ));
                }
            }
        }
        best.map(|b| b.1)
    }

    fn choose_mr_cp(&self) -> Option<Cand> {
        let mut best: Option<(Key, Cand)> = None;
        for (vi, v) in self.variants.iter().enumerate() {
            let core = &self.cores[v.core];
            for (fi, f) in core.free().iter().enumerate() {
                if !Self::fits(f, v) {
                    continue;
                }
                let c = core.contact_juj(&Rect::from_xywh(f.x0, f.y0, v.w, v.h));
                let k = [-c, fi as f64, vi as f64, 0.0, 0.0, 0.0];
                if best.as_ref().is_none_or(|(bk, _)| less(&k, bk)) {
                    best = Some((
                        k,
                        Cand {
                            vi,
                            x: f.x0,
                            y: f.y0,
                        },
                    ));
                }
            }
        }
        best.map(|b| b.1)
    }

    /// The thesis's objectives with 4CH (nearest tray corner) or 1CH (towards the min corner).
    /// L_FR is ordered by d_f; ties keep the object unturned, then the earlier space in L_FR.
    fn choose_thesis(&self, obj: Objective, corner: Corner) -> Option<Cand> {
        let mut best: Option<(Key, Cand)> = None;
        for (vi, v) in self.variants.iter().enumerate() {
            let core = &self.cores[v.core];
            let t = core.tray();
            for (fi, f) in core.free().iter().enumerate() {
                if !Self::fits(f, v) {
                    continue;
                }
                let (c, d0, d1) = match corner {
                    Corner::Four => nearest_corner(f, t),
                    Corner::One => {
                        let (dx, dy) = (f.x0 - t.x0, f.y0 - t.y0);
                        (0, dx.min(dy), dx.max(dy))
                    }
                };
                let lw = f.w() - v.w;
                let lh = f.h() - v.h;
                let r = if v.rotated { 1.0 } else { 0.0 };
                let k = match obj {
                    Objective::FirstFit => [r, d0, d1, fi as f64, 0.0, 0.0],
                    Objective::BestFitVolume => {
                        [area_diff(f.w(), f.h(), v.w, v.h), r, d0, d1, fi as f64, 0.0]
                    }
                    Objective::BestFitDistance => [lw.min(lh), lw.max(lh), r, d0, d1, fi as f64],
                };
                if best.as_ref().is_none_or(|(bk, _)| less(&k, bk)) {
                    let (x, y) = corner_pos(f, c, v.w, v.h);
                    best = Some((k, Cand { vi, x, y }));
                }
            }
        }
        best.map(|b| b.1)
    }

    /// Contact over all four corners of every free rectangle; ties by BSSF.
    fn choose_cp4(&self) -> Option<Cand> {
        let mut best: Option<(Key, Cand)> = None;
        for (vi, v) in self.variants.iter().enumerate() {
            let core = &self.cores[v.core];
            for (fi, f) in core.free().iter().enumerate() {
                if !Self::fits(f, v) {
                    continue;
                }
                let lw = f.w() - v.w;
                let lh = f.h() - v.h;
                for c in 0..4 {
                    if (c & 1 == 1 && lw <= 0.0) || (c & 2 == 2 && lh <= 0.0) {
                        continue; // same position as an earlier corner
                    }
                    let (x, y) = corner_pos(f, c, v.w, v.h);
                    let ct = core.contact(&Rect::from_xywh(x, y, v.w, v.h));
                    let k = [-ct, lw.min(lh), lw.max(lh), fi as f64, vi as f64, c as f64];
                    if best.as_ref().is_none_or(|(bk, _)| less(&k, bk)) {
                        best = Some((k, Cand { vi, x, y }));
                    }
                }
            }
        }
        best.map(|b| b.1)
    }

    /// BSSF space choice, then the corner of that space with the most contact (OWN-BSSF4-CP).
    fn choose_bssf4_cp(&self) -> Option<Cand> {
        let mut best_k = [f64::INFINITY; 2];
        let mut at: Option<(usize, usize)> = None;
        for (vi, v) in self.variants.iter().enumerate() {
            for (fi, f) in self.cores[v.core].free().iter().enumerate() {
                if !Self::fits(f, v) {
                    continue;
                }
                let lw = f.w() - v.w;
                let lh = f.h() - v.h;
                let k = [lw.min(lh), lw.max(lh)];
                if k[0] < best_k[0] || (k[0] == best_k[0] && k[1] < best_k[1]) {
                    best_k = k;
                    at = Some((vi, fi));
                }
            }
        }
        let (vi, fi) = at?;
        let v = &self.variants[vi];
        let core = &self.cores[v.core];
        let f = core.free()[fi];
        let lw = f.w() - v.w;
        let lh = f.h() - v.h;
        let mut best: Option<(f64, Cand)> = None;
        for c in 0..4 {
            if (c & 1 == 1 && lw <= 0.0) || (c & 2 == 2 && lh <= 0.0) {
                continue;
            }
            let (x, y) = corner_pos(&f, c, v.w, v.h);
            let ct = core.contact(&Rect::from_xywh(x, y, v.w, v.h));
            if best.as_ref().is_none_or(|(bc, _)| ct > *bc) {
                best = Some((ct, Cand { vi, x, y }));
            }
        }
        best.map(|b| b.1)
    }

    /// Leftover strips narrower than this are dead space for the tidy rules: the smallest box
    /// side placed so far plus the gap a box needs beside it (none under grip-axis, whose
    /// clearance strips may overlap).
    fn tidy_dead_threshold(&self) -> f64 {
        let g = match self.cfg.clearance {
            Clearance::Inflate => self.g,
            Clearance::GripAxis => 0.0,
        };
        if self.min_side.is_finite() {
            self.min_side + g
        } else {
            0.0
        }
    }

    /// The reference length of the tidy rules' leftover term: the tray's short side.
    fn tidy_ref(&self) -> f64 {
        self.tw.min(self.th)
    }

    /// Our rule ("tidy"): every corner of every free space × orientation is scored by
    /// `s·s/T − c·contact/perimeter + d·dead`, where `s` is the short leftover side (BSSF) and
    /// `T` the tray's short side, `contact` the perimeter length touching walls or obstacles
    /// (neighbours sharing a clearance strip count as contact under grip-axis), and `dead` the
    /// leftover strips narrower than the smallest box side placed so far (plus g under inflate),
    /// as a share of the box's area — strips no later box can use. Every term is dimensionless.
    /// Ties: long leftover, earlier space, unturned. Branch and bound: contact is only computed
    /// where its upper bound (the box sides lying on the free space's boundary) could still beat
    /// the best score so far.
    fn choose_tidy(&mut self, wt: TidyWeights) -> Option<Cand> {
        let m = self.tidy_dead_threshold();
        let t = self.tidy_ref();
        // pass 1: every fitting (space, orientation) with its score without contact and the
        // contact's upper bound
        let mut pre = std::mem::take(&mut self.pre);
        pre.clear();
        for (vi, v) in self.variants.iter().enumerate() {
            let core = &self.cores[v.core];
            let per = 2.0 * (v.w + v.h);
            for (fi, f) in core.free().iter().enumerate() {
                if !Self::fits(f, v) {
                    continue;
                }
                let b = tidy_base(f, v, m, t, &wt);
                // box sides on the boundary of f: one per axis, both if the leftover is zero
                let ub = v.h * if b.zw { 2.0 } else { 1.0 } + v.w * if b.zh { 2.0 } else { 1.0 };
                pre.push(Pre {
                    lb: b.base - wt.contact * (ub / per),
                    base: b.base,
                    per,
                    long: b.lw.max(b.lh),
                    vi,
                    fi,
                    zw: b.zw,
                    zh: b.zh,
                });
            }
        }
        // pass 2: in order of the lower bound (selection; only a few are ever evaluated), until
        // no candidate can beat the best
        let mut best: Option<(Key, Cand)> = None;
        while !pre.is_empty() {
            let mut qi = 0;
            for (i, p) in pre.iter().enumerate().skip(1) {
                let b = &pre[qi];
                if p.lb < b.lb || (p.lb == b.lb && (p.vi, p.fi) < (b.vi, b.fi)) {
                    qi = i;
                }
            }
            let q = pre.swap_remove(qi);
            if let Some((bk, _)) = &best
                && q.lb > bk[0]
            {
                break;
            }
            let v = &self.variants[q.vi];
            let core = &self.cores[v.core];
            let f = &core.free()[q.fi];
            let cts = core.corner_contacts(f, v.w, v.h);
            for (c, &ct) in cts.iter().enumerate() {
                if (c & 1 == 1 && q.zw) || (c & 2 == 2 && q.zh) {
                    continue;
                }
                let (x, y) = corner_pos(f, c, v.w, v.h);
                let k = [
                    q.base - wt.contact * (ct / q.per),
                    q.long,
                    q.vi as f64,
                    q.fi as f64,
                    c as f64,
                    0.0,
                ];
                if best.as_ref().is_none_or(|(bk, _)| less(&k, bk)) {
                    best = Some((k, Cand { vi: q.vi, x, y }));
                }
            }
        }
        self.pre = pre;
        best.map(|b| b.1)
    }
}

/// A (space, orientation) pair prepared for the tidy rule's branch and bound.
#[derive(Clone, Copy, Debug)]
struct Pre {
    lb: f64,
    base: f64,
    per: f64,
    long: f64,
    vi: usize,
    fi: usize,
    zw: bool,
    zh: bool,
}

/// The look rule checks only once the tray is this full (real area / tray area).
const LOOK_FROM_FILL: f64 = 0.45;

/// The look rule weighs this many of the most frequent seen sizes.
const LOOK_N: usize = 16;

impl Packer {
    /// The real box (quanta) a candidate would place, and its grip axis.
    fn real_of(&self, cand: &Cand) -> (Rect, Axis) {
        let v = self.variants[cand.vi];
        let g = self.g;
        let r = match self.cfg.clearance {
            Clearance::Inflate => {
                Rect::from_xywh(cand.x + g / 2.0, cand.y + g / 2.0, v.w - g, v.h - g)
            }
            Clearance::GripAxis => Rect::from_xywh(cand.x, cand.y, v.w, v.h),
        };
        (r, v.grip)
    }

    /// Could a box of this size (quanta) and grip go anywhere in `cores`?
    fn fits_in(&self, cores: &[FreeSpace], w: f64, h: f64, grip: Grip) -> bool {
        let g = self.g;
        let ok =
            |c: &FreeSpace, vw: f64, vh: f64| c.free().iter().any(|f| f.w() >= vw && f.h() >= vh);
        match self.cfg.clearance {
            Clearance::Inflate => ok(&cores[0], w + g, h + g) || ok(&cores[0], h + g, w + g),
            Clearance::GripAxis => match grip {
                Grip::Fixed(a) => {
                    ok(&cores[a.index()], w, h) || ok(&cores[a.other().index()], h, w)
                }
                Grip::Free => {
                    ok(&cores[0], w, h)
                        || ok(&cores[0], h, w)
                        || ok(&cores[1], w, h)
                        || ok(&cores[1], h, w)
                }
            },
        }
    }

    /// Tidy with a one-step check: among the `k` best tidy candidates, prefer the one after which
    /// the largest share of the box sizes seen (frequency-weighted) still fits somewhere.
    fn choose_tidy_look(&mut self, wt: TidyWeights, k: usize) -> Option<Cand> {
        let first = self.choose_tidy(wt)?;
        // early on nothing is at risk
        if self.fill < LOOK_FROM_FILL {
            return Some(first);
        }
        // quick sufficient test: every frontier size keeps a free rectangle that the new box
        // does not touch
        {
            let v = self.variants[first.vi];
            let (b, grip) = self.real_of(&first);
            let (obs, n) = self.obstacles_of(grip, b, Rect::from_xywh(first.x, first.y, v.w, v.h));
            let obs = &obs[..n];
            let gi = self.g;
            let inflate = self.cfg.clearance == Clearance::Inflate;
            let survives = |core: usize, vw: f64, vh: f64| {
                self.cores[core].free().iter().any(|f| {
                    f.w() >= vw
                        && f.h() >= vh
                        && !obs.iter().any(|(c, r)| *c == core && f.intersects(r, 0.0))
                })
            };
            let all = self.frontier.iter().all(|&(w, h, grip)| {
                if inflate {
                    survives(0, w + gi, h + gi) || survives(0, h + gi, w + gi)
                } else {
                    match grip {
                        Grip::Fixed(a) => {
                            survives(a.index(), w, h) || survives(a.other().index(), h, w)
                        }
                        Grip::Free => {
                            survives(0, w, h)
                                || survives(0, h, w)
                                || survives(1, w, h)
                                || survives(1, h, w)
                        }
                    }
                }
            });
            if all {
                return Some(first);
            }
        }
        let m = self.tidy_dead_threshold();
        let t = self.tidy_ref();
        let mut cands = std::mem::take(&mut self.cands);
        cands.clear();
        for (vi, v) in self.variants.iter().enumerate() {
            let core = &self.cores[v.core];
            let per = 2.0 * (v.w + v.h);
            for (fi, f) in core.free().iter().enumerate() {
                if !Self::fits(f, v) {
                    continue;
                }
                let b = tidy_base(f, v, m, t, &wt);
                let cts = core.corner_contacts(f, v.w, v.h);
                for (c, &ct) in cts.iter().enumerate() {
                    if (c & 1 == 1 && b.zw) || (c & 2 == 2 && b.zh) {
                        continue;
                    }
                    let (x, y) = corner_pos(f, c, v.w, v.h);
                    let key = [
                        b.base - wt.contact * (ct / per),
                        b.lw.max(b.lh),
                        vi as f64,
                        fi as f64,
                        c as f64,
                        0.0,
                    ];
                    cands.push((key, Cand { vi, x, y }));
                }
            }
        }
        cands.sort_unstable_by(|a, b| {
            if less(&a.0, &b.0) {
                std::cmp::Ordering::Less
            } else if less(&b.0, &a.0) {
                std::cmp::Ordering::Greater
            } else {
                std::cmp::Ordering::Equal
            }
        });
        // the most frequent seen sizes first; a total order, so the choice depends only on the
        // multiset of sizes on the tray (a rebuilt packer decides the same)
        self.seen.sort_unstable_by(|a, b| {
            b.count
                .cmp(&a.count)
                .then(b.w.total_cmp(&a.w))
                .then(b.h.total_cmp(&a.h))
                .then(grip_rank(a.grip).cmp(&grip_rank(b.grip)))
        });
        let nmax = self.seen.len().min(LOOK_N);
        let total: u32 = self.seen[..nmax].iter().map(|s| s.count).sum();
        let mut best: Option<(f64, Cand)> = None;
        let mut tmp = std::mem::take(&mut self.tmp);
        for (_, cand) in cands.iter().take(k) {
            let v = self.variants[cand.vi];
            let (b, grip) = self.real_of(cand);
            let (obs, n) = self.obstacles_of(grip, b, Rect::from_xywh(cand.x, cand.y, v.w, v.h));
            tmp.resize_with(self.cores.len(), || {
                FreeSpace::new(Rect::new(0.0, 0.0, 1.0, 1.0), 0.0)
            });
            for (t, c) in tmp.iter_mut().zip(&self.cores) {
                t.clone_from(c);
            }
            for &(c, r) in &obs[..n] {
                tmp[c].add_obstacle(r);
            }
            let fit: u32 = self.seen[..nmax]
                .iter()
                .filter(|s| self.fits_in(&tmp, s.w, s.h, s.grip))
                .map(|s| s.count)
                .sum();
            let frac = fit as f64 / total.max(1) as f64;
            if best.as_ref().is_none_or(|(bf, _)| frac > *bf) {
                best = Some((frac, *cand));
            }
            if frac >= 1.0 {
                break;
            }
        }
        self.tmp = tmp;
        self.cands = cands;
        best.map(|b| b.1)
    }
}

fn grip_rank(g: Grip) -> u8 {
    match g {
        Grip::Fixed(Axis::X) => 0,
        Grip::Fixed(Axis::Y) => 1,
        Grip::Free => 2,
    }
}

/// A tidy candidate's score without contact: the leftovers of `v` in `f`, whether each is zero,
/// and the weighted short leftover (over the reference length `t`) plus the weighted dead strips
/// (narrower than `m`) as a share of the box's area.
struct TidyBase {
    lw: f64,
    lh: f64,
    zw: bool,
    zh: bool,
    base: f64,
}

#[inline]
fn tidy_base(f: &Rect, v: &Variant, m: f64, t: f64, wt: &TidyWeights) -> TidyBase {
    let lw = f.w() - v.w;
    let lh = f.h() - v.h;
    let zw = lw <= 0.0;
    let zh = lh <= 0.0;
    // strip lw × v.h over the box area v.w × v.h is lw / v.w (one division: scale-exact)
    let mut dead = 0.0;
    if !zw && lw < m {
        dead += lw / v.w;
    }
    if !zh && lh < m {
        dead += lh / v.h;
    }
    TidyBase {
        lw,
        lh,
        zw,
        zh,
        base: wt.short * (lw.min(lh) / t) + wt.dead * dead,
    }
}
