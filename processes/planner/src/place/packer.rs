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
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum Clearance {
    /// Thesis §3.3.3: every box grown by g/2 on every side.
    Inflate,
    /// Clearance-zone model: free strips of width g on the two gripped sides only.
    #[value(alias = "grip_axis", alias = "gripaxis")]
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
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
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

/// A bottom-left-stable position of a box ([`Packer::corner_positions`]): the placement and
/// the engine data to commit it exactly ([`Packer::place_corner`]).
#[derive(Clone, Copy, Debug)]
pub struct CornerAt {
    pub placed: Placed,
    v: Variant,
    x: f64,
    y: f64,
    wq: f64,
    hq: f64,
}

#[derive(Clone)]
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
            .map(|_| FreeSpace::new(Rect::new(0.0, 0.0, 1.0, 1.0)))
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
        let at = self.corner_at(self.variants[cand.vi], cand.x, cand.y, w, h, wq, hq);
        self.place_corner(&at);
        Some(at.placed)
    }

    /// The placement of variant `v` at engine position (`cx`, `cy`).
    #[allow(clippy::too_many_arguments)]
    fn corner_at(
        &self,
        v: Variant,
        cx: f64,
        cy: f64,
        w: f64,
        h: f64,
        wq: f64,
        hq: f64,
    ) -> CornerAt {
        let g = self.g;
        let (x, y) = match self.cfg.clearance {
            Clearance::Inflate => (cx + g / 2.0, cy + g / 2.0),
            Clearance::GripAxis => (cx, cy),
        };
        // the real sizes exactly as given (turned), not recomputed from the grid
        let (rw, rh) = if v.rotated { (h, w) } else { (w, h) };
        CornerAt {
            placed: Placed {
                x: self.unq(x),
                y: self.unq(y),
                w: rw,
                h: rh,
                rotated: v.rotated,
                grip_axis: v.grip,
            },
            v,
            x: cx,
            y: cy,
            wq,
            hq,
        }
    }

    /// Puts a box at a position from [`Packer::corner_positions`] of this packer's state (no rule,
    /// no look-rule statistics).
    pub fn place_corner(&mut self, at: &CornerAt) {
        let v = at.v;
        let (qw, qh) = if v.rotated {
            (at.hq, at.wq)
        } else {
            (at.wq, at.hq)
        };
        let (x, y) = match self.cfg.clearance {
            Clearance::Inflate => (at.x + self.g / 2.0, at.y + self.g / 2.0),
            Clearance::GripAxis => (at.x, at.y),
        };
        self.commit(
            &at.placed,
            Rect::from_xywh(x, y, qw, qh),
            Rect::from_xywh(at.x, at.y, v.w, v.h),
        );
    }

    /// Appends every bottom-left-stable position of a box of real size `w`×`h` (unturned) with
    /// grip `grip`, both turns: the min corner of every maximal free rectangle it fits in. Any
    /// valid layout can be pushed left and down until every box is blocked on both sides; then
    /// each box sits at such a corner of the boxes blocking it, so placing boxes in a suitable
    /// order at these positions reaches every layout up to that push.
    pub fn corner_positions(&mut self, w: f64, h: f64, grip: Grip, out: &mut Vec<CornerAt>) {
        let (wq, hq) = (self.q(w).max(1.0), self.q(h).max(1.0));
        self.build_variants(wq, hq, grip);
        for vi in 0..self.variants.len() {
            let v = self.variants[vi];
            for fi in 0..self.cores[v.core].free().len() {
                let f = self.cores[v.core].free()[fi];
                if Self::fits(&f, &v) {
                    out.push(self.corner_at(v, f.x0, f.y0, w, h, wq, hq));
                }
            }
        }
    }

    /// Area (quanta²) of the largest box that could still go on the tray: the largest maximal
    /// free rectangle of any engine, less the inflation.
    pub fn largest_piece_q2(&self) -> i128 {
        let g = match self.cfg.clearance {
            Clearance::Inflate => self.g,
            Clearance::GripAxis => 0.0,
        };
        let mut best = 0i128;
        for c in &self.cores {
            for f in c.free() {
                let w = (f.w() - g).max(0.0) as i128;
                let h = (f.h() - g).max(0.0) as i128;
                best = best.max(w * h);
            }
        }
        best
    }

    /// [`Packer::largest_piece_q2`] in the caller's unit squared.
    pub fn largest_piece(&self) -> f64 {
        self.largest_piece_q2() as f64 * self.cfg.eps * self.cfg.eps
    }

    /// Tray and gap in quanta (`[w, h, g]`).
    pub fn grid(&self) -> [f64; 3] {
        [self.tw, self.th, self.g]
    }

    /// A length in quanta (rounded to the grid).
    pub fn quanta(&self, v: f64) -> f64 {
        self.q(v)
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
    /// Ties: long leftover, earlier orientation, earlier space, corner.
    fn choose_tidy(&mut self, wt: TidyWeights) -> Option<Cand> {
        let mut top = std::mem::take(&mut self.cands);
        self.tidy_top(wt, 1, &mut top);
        let r = top.first().map(|c| c.1);
        self.cands = top;
        r
    }

    /// The `k` best tidy candidates in key order into `out`. Branch and bound: the contact is
    /// only computed where its upper bound (the box sides lying on the free space's boundary)
    /// could still beat the k-th best so far. The bounds are computed with reciprocals and a
    /// margin (they only order the search and must not exceed the exact score); the keys of the
    /// evaluated candidates are exact, so the result is the exact argmin, at every scale.
    fn tidy_top(&mut self, wt: TidyWeights, k: usize, out: &mut Vec<(Key, Cand)>) {
        out.clear();
        let m = self.tidy_dead_threshold();
        let t = self.tidy_ref();
        let ks = wt.short / t;
        let margin = 1e-9 * (wt.short.abs() + 2.0 * wt.dead.abs() + 2.0 * wt.contact.abs() + 1.0);
        let mut pre = std::mem::take(&mut self.pre);
        pre.clear();
        for (vi, v) in self.variants.iter().enumerate() {
            let core = &self.cores[v.core];
            let (rw, rh) = (1.0 / v.w, 1.0 / v.h);
            let kc = wt.contact / (2.0 * (v.w + v.h));
            for (fi, f) in core.free().iter().enumerate() {
                let lw = f.w() - v.w;
                let lh = f.h() - v.h;
                if lw < 0.0 || lh < 0.0 {
                    continue;
                }
                let zw = lw == 0.0;
                let zh = lh == 0.0;
                let mut dead = 0.0;
                if !zw && lw < m {
                    dead += lw * rw;
                }
                if !zh && lh < m {
                    dead += lh * rh;
                }
                // box sides on the boundary of f: one per axis, both if the leftover is zero
                let ub = v.h * if zw { 2.0 } else { 1.0 } + v.w * if zh { 2.0 } else { 1.0 };
                pre.push(Pre {
                    lb: ks * lw.min(lh) + wt.dead * dead - kc * ub - margin,
                    vi: vi as u32,
                    fi: fi as u32,
                });
            }
        }
        // in order of the lower bound (selection: only a few are ever evaluated), until no
        // candidate can beat the k-th best
        while !pre.is_empty() {
            let mut qi = 0;
            let mut ql = pre[0].lb;
            for (i, p) in pre.iter().enumerate().skip(1) {
                if p.lb < ql {
                    qi = i;
                    ql = p.lb;
                }
            }
            let q = pre.swap_remove(qi);
            if out.len() >= k && q.lb > out[k - 1].0[0] {
                break;
            }
            let (vi, fi) = (q.vi as usize, q.fi as usize);
            let v = &self.variants[vi];
            let core = &self.cores[v.core];
            let f = &core.free()[fi];
            let b = tidy_base(f, v, m, t, &wt);
            let per = 2.0 * (v.w + v.h);
            let cts = core.corner_contacts(f, v.w, v.h);
            for (c, &ct) in cts.iter().enumerate() {
                if (c & 1 == 1 && b.zw) || (c & 2 == 2 && b.zh) {
                    continue; // same position as an earlier corner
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
                if out.len() < k || less(&key, &out[out.len() - 1].0) {
                    let at = out.partition_point(|e| less(&e.0, &key));
                    out.insert(at, (key, Cand { vi, x, y }));
                    out.truncate(k);
                }
            }
        }
        self.pre = pre;
    }
}

/// A (space, orientation) pair with a lower bound of its tidy score.
#[derive(Clone, Copy, Debug)]
struct Pre {
    lb: f64,
    vi: u32,
    fi: u32,
}

/// The look rule checks only once the tray is this full (real area / tray area).
const LOOK_FROM_FILL: f64 = 0.45;

/// The look rule weighs this many of the most frequent seen sizes.
const LOOK_N: usize = 16;

/// Whether a `w`×`h` box still fits in the free space of `core` once the obstacles `obs` are
/// added: every maximal free rectangle of the result lies in a piece of an old one cut by the
/// obstacles (no list is built, nothing is allocated).
fn fits_after(core: &FreeSpace, obs: &[Rect], w: f64, h: f64) -> bool {
    fn survives(f: &Rect, obs: &[Rect], w: f64, h: f64) -> bool {
        if f.w() < w || f.h() < h {
            return false;
        }
        let Some((u, rest)) = obs.split_first() else {
            return true;
        };
        if !f.intersects(u, 0.0) {
            return survives(f, rest, w, h);
        }
        (u.y0 > f.y0 && survives(&Rect::new(f.x0, f.y0, f.x1, u.y0), rest, w, h))
            || (u.y1 < f.y1 && survives(&Rect::new(f.x0, u.y1, f.x1, f.y1), rest, w, h))
            || (u.x0 > f.x0 && survives(&Rect::new(f.x0, f.y0, u.x0, f.y1), rest, w, h))
            || (u.x1 < f.x1 && survives(&Rect::new(u.x1, f.y0, f.x1, f.y1), rest, w, h))
    }
    core.free().iter().any(|f| survives(f, obs, w, h))
}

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

    /// Could a box of this size (quanta, canonical) and grip still go anywhere once `cand` is
    /// placed?
    fn fits_after_cand(&self, cand: &Cand, w: f64, h: f64, grip: Grip) -> bool {
        let v = self.variants[cand.vi];
        let (b, ga) = self.real_of(cand);
        let (obs, n) = self.obstacles_of(ga, b, Rect::from_xywh(cand.x, cand.y, v.w, v.h));
        let obs = &obs[..n];
        let mut per_core: [([Rect; 2], usize); 2] = [([b; 2], 0), ([b; 2], 0)];
        for &(c, r) in obs {
            let e = &mut per_core[c];
            e.0[e.1] = r;
            e.1 += 1;
        }
        let ok = |core: usize, vw: f64, vh: f64| {
            let (rs, n) = &per_core[core];
            fits_after(&self.cores[core], &rs[..*n], vw, vh)
        };
        let g = self.g;
        match self.cfg.clearance {
            Clearance::Inflate => ok(0, w + g, h + g) || ok(0, h + g, w + g),
            Clearance::GripAxis => match grip {
                Grip::Fixed(a) => ok(a.index(), w, h) || ok(a.other().index(), h, w),
                Grip::Free => ok(0, w, h) || ok(0, h, w) || ok(1, w, h) || ok(1, h, w),
            },
        }
    }

    /// Tidy with a one-step check: once the tray is 45 % full, if tidy's choice would leave no
    /// room for some size on the frontier of the sizes seen, the `k` best tidy candidates
    /// compete by the frequency-weighted share of the (16 most frequent) seen sizes that still
    /// fit afterwards; ties keep tidy's order.
    fn choose_tidy_look(&mut self, wt: TidyWeights, k: usize) -> Option<Cand> {
        let mut top = std::mem::take(&mut self.cands);
        let look = self.fill >= LOOK_FROM_FILL;
        self.tidy_top(wt, if look { k.max(1) } else { 1 }, &mut top);
        let Some(&(_, first)) = top.first() else {
            self.cands = top;
            return None;
        };
        if !look
            || self
                .frontier
                .iter()
                .all(|&(w, h, g)| self.fits_after_cand(&first, w, h, g))
        {
            self.cands = top;
            return Some(first);
        }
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
        let mut best: Option<(u32, Cand)> = None;
        for (_, cand) in &top {
            let fit: u32 = self.seen[..nmax]
                .iter()
                .filter(|s| self.fits_after_cand(cand, s.w, s.h, s.grip))
                .map(|s| s.count)
                .sum();
            if best.as_ref().is_none_or(|(bf, _)| fit > *bf) {
                best = Some((fit, *cand));
            }
            if fit >= total {
                break;
            }
        }
        self.cands = top;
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
