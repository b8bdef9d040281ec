//! The set packer (look-once tray planning): given every object's box (real size and grip axis
//! from its planned grasp) and the boxes already on the tray, choose which boxes go on the tray,
//! their order, turns and slots — the most boxes, then the largest free piece left (the area of
//! the largest box that could still go on the tray).
//!
//! Branch and bound over bottom-left-stable layouts: any valid layout can be pushed left and down
//! until every box is blocked on both sides (by a wall, a box already on the tray or another box
//! of the set, with the clearance model's gaps); placing its boxes in a blocker-first order, each
//! lands at the min corner of a maximal free rectangle of the boxes before it
//! ([`Packer::corner_positions`]). So the search over those positions, in every order, reaches
//! every layout up to that push, and a completed search proves its count is the maximum. The
//! order is made canonical (the smallest-index box whose blockers are placed goes next: a box
//! may follow one of larger index only if that one touches its left or bottom side), and a node
//! is cut when its count plus the most remaining boxes that fit (by the free area left) cannot
//! beat the best found; the largest free piece only shrinks as boxes are added, so it bounds
//! the tie-break too. The search starts from the online rule's layout (the boxes largest first)
//! and stops after a node budget: then the answer is the best found, and its count is proved
//! only if every box has a slot.
//!
//! Layout validity under the pairwise clearance models does not depend on the order the boxes
//! are put down, so the pick order is free; the plan lists the gripped box (if any) first, then
//! the search's order.

use super::geom::{Axis, Rect};
use super::packer::{Clearance, ConfigError, CornerAt, Grip, Packer, PackerConfig, Placed};

/// Sets up to this many boxes get the exact search's node budget by default.
pub const EXACT_MAX: usize = 10;
/// Default node budgets: exact (≤ [`EXACT_MAX`] boxes) and heuristic (more).
pub const NODES_EXACT: u64 = 300_000;
pub const NODES_HEURISTIC: u64 = 30_000;
/// Once every box has a slot, the search for a larger free piece stops after this many nodes.
pub const NODES_POLISH: u64 = 20_000;

/// One box of the set: its real size as it lies on the table (unturned) and its grip axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SetBox {
    pub w: f64,
    pub h: f64,
    pub grip: Axis,
}

/// A set the packer cannot plan.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SetError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(
        "unable to plan the set since box {index} has {field} = {value} (not a positive finite length)"
    )]
    Size {
        index: usize,
        field: &'static str,
        value: f64,
    },
    #[error("unable to plan the set since the gripped box index {0} is not in the set of {1}")]
    Must(usize, usize),
}

/// The plan for a set.
#[derive(Clone, Debug, PartialEq)]
pub struct SetPlan {
    /// Per input box: its slot on the tray, or `None` (it does not go on the tray).
    pub slots: Vec<Option<Placed>>,
    /// Input indices of the boxes that go on the tray, in pick order.
    pub order: Vec<usize>,
    pub n_placed: usize,
    /// Area of the largest box that could still go on the tray after the plan (unit²).
    pub largest_piece: f64,
    /// Real area of the tray's boxes (the existing ones and the plan's) / tray area.
    pub utilisation: f64,
    /// `n_placed` is proved the most that fit (every box placed, or the search completed: no
    /// layout of this clearance model holds more). With `n_placed` < the set's size this proves
    /// the rest cannot fit beside them.
    pub proved: bool,
    /// The search completed: also no layout with as many boxes has a larger free piece.
    pub complete: bool,
    /// Search nodes visited.
    pub nodes: u64,
}

struct Best {
    n: usize,
    piece: i128,
    /// (search index, placement) in placement order.
    seq: Vec<(usize, Placed)>,
    util: f64,
}

struct Search<'a> {
    boxes: &'a [SetBox],
    /// Search index → input index (the boxes largest first).
    orig: &'a [usize],
    must: Option<usize>,
    /// Tray area each box takes (quanta²): its real area, or its inflated area under inflate.
    cost: Vec<i128>,
    /// Quantised rectangles of the boxes placed so far in this branch, with their search index.
    seq: Vec<(usize, CornerAt)>,
    g: f64,
    best: Option<Best>,
    nodes: u64,
    budget: u64,
    aborted: bool,
}

/// Area of the union of `rects` clipped to `clip` (quanta², exact).
fn union_area(rects: &[Rect], clip: &Rect) -> i128 {
    let rs: Vec<Rect> = rects
        .iter()
        .map(|r| {
            Rect::new(
                r.x0.max(clip.x0),
                r.y0.max(clip.y0),
                r.x1.min(clip.x1),
                r.y1.min(clip.y1),
            )
        })
        .filter(|r| r.x1 > r.x0 && r.y1 > r.y0)
        .collect();
    let mut xs: Vec<f64> = rs.iter().flat_map(|r| [r.x0, r.x1]).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let mut total = 0i128;
    for w in xs.windows(2) {
        let (a, b) = (w[0], w[1]);
        let mut ys: Vec<(f64, f64)> = rs
            .iter()
            .filter(|r| r.x0 <= a && r.x1 >= b)
            .map(|r| (r.y0, r.y1))
            .collect();
        ys.sort_by(|p, q| p.0.total_cmp(&q.0));
        let mut len = 0i128;
        let mut cur: Option<(f64, f64)> = None;
        for (y0, y1) in ys {
            match cur {
                Some((c0, c1)) if y0 <= c1 => cur = Some((c0, c1.max(y1))),
                Some((c0, c1)) => {
                    len += (c1 - c0) as i128;
                    cur = Some((y0, y1));
                }
                None => cur = Some((y0, y1)),
            }
        }
        if let Some((c0, c1)) = cur {
            len += (c1 - c0) as i128;
        }
        total += len * (b - a) as i128;
    }
    total
}

impl Search<'_> {
    fn record(&mut self, p: &Packer, piece: i128) {
        let n = self.seq.len();
        if self
            .must
            .is_some_and(|m| !self.seq.iter().any(|(i, _)| *i == m))
        {
            return;
        }
        if self
            .best
            .as_ref()
            .is_none_or(|b| (n, piece) > (b.n, b.piece))
        {
            self.best = Some(Best {
                n,
                piece,
                seq: self.seq.iter().map(|(i, c)| (*i, c.placed)).collect(),
                util: p.utilisation(),
            });
        }
    }

    /// Whether `a` (a placed box) may block `b` on its left or bottom side: generous (a
    /// superset of the true blocking under either clearance model), so the canonical-order cut
    /// never removes a canonical order.
    fn may_block(&self, p: &Packer, a: &Placed, b: &Placed) -> bool {
        let g = self.g;
        let q = |v: f64| p.quanta(v);
        let (ax0, ay0, ax1, ay1) = (q(a.x), q(a.y), q(a.x + a.w), q(a.y + a.h));
        let (bx0, by0, bx1, by1) = (q(b.x), q(b.y), q(b.x + b.w), q(b.y + b.h));
        let near = |edge: f64, at: f64| at >= edge - 1.0 && at <= edge + g + 1.0;
        let rows = ay0 - g - 1.0 < by1 && by0 < ay1 + g + 1.0;
        let cols = ax0 - g - 1.0 < bx1 && bx0 < ax1 + g + 1.0;
        (near(ax1, bx0) && rows) || (near(ay1, by0) && cols)
    }

    fn dfs(&mut self, p: &Packer, avail: i128, used: &mut [bool]) {
        self.nodes += 1;
        let piece = p.largest_piece_q2();
        self.record(p, piece);
        let all = self.best.as_ref().is_some_and(|b| b.n == self.boxes.len());
        if self.nodes >= self.budget || (all && self.nodes >= NODES_POLISH) {
            self.aborted = true;
            return;
        }
        let n = self.seq.len();
        let mut scratch = p.clone();
        let mut cands: Vec<(usize, Vec<CornerAt>)> = Vec::new();
        let mut fit_costs: Vec<i128> = Vec::new();
        for (i, b) in self.boxes.iter().enumerate() {
            if used[i] {
                continue;
            }
            let mut v = Vec::new();
            scratch.corner_positions(b.w, b.h, Grip::Fixed(b.grip), &mut v);
            if v.is_empty() {
                if self.must == Some(i) {
                    return; // the gripped box can no longer go anywhere
                }
                continue;
            }
            fit_costs.push(self.cost[i]);
            if let Some((j, last)) = self.seq.last()
                && *j > i
            {
                v.retain(|c| self.may_block(p, &last.placed, &c.placed));
            }
            if !v.is_empty() {
                cands.push((i, v));
            }
        }
        fit_costs.sort_unstable();
        let mut room = avail;
        let mut k = 0;
        for c in fit_costs {
            if c > room {
                break;
            }
            room -= c;
            k += 1;
        }
        let upper = n + k;
        let beaten = |s: &Self| {
            s.best
                .as_ref()
                .is_some_and(|b| (upper, piece) <= (b.n, b.piece))
        };
        if beaten(self) {
            return;
        }
        for (i, v) in cands {
            for c in v {
                let mut child = p.clone();
                child.place_corner(&c);
                used[i] = true;
                self.seq.push((i, c));
                self.dfs(&child, avail - self.cost[i], used);
                self.seq.pop();
                used[i] = false;
                if self.aborted || beaten(self) {
                    return;
                }
            }
        }
    }
}

/// Plans the set `boxes` on a tray that already holds `existing`. `must`: the index of a box
/// that has to be in the plan (the gripped one; it comes first in the pick order; if it fits
/// nowhere the plan is empty). `nodes`: the search budget (`None`: [`NODES_EXACT`] up to
/// [`EXACT_MAX`] boxes, [`NODES_HEURISTIC`] beyond; [`NODES_POLISH`] once all have a slot). `cfg.method` is the rule of the start layout.
pub fn plan_set(
    cfg: PackerConfig,
    existing: &[Placed],
    boxes: &[SetBox],
    must: Option<usize>,
    nodes: Option<u64>,
) -> Result<SetPlan, SetError> {
    cfg.check()?;
    for (index, b) in boxes.iter().enumerate() {
        for (field, value) in [("w", b.w), ("h", b.h)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(SetError::Size {
                    index,
                    field,
                    value,
                });
            }
        }
    }
    if let Some(m) = must
        && m >= boxes.len()
    {
        return Err(SetError::Must(m, boxes.len()));
    }
    let mut base = Packer::new(cfg);
    for e in existing {
        base.add_existing(e);
    }
    let [tw, th, g] = base.grid();
    // the boxes largest first (the search order and the start layout's order)
    let mut orig: Vec<usize> = (0..boxes.len()).collect();
    orig.sort_by(|&a, &b| {
        (boxes[b].w * boxes[b].h)
            .total_cmp(&(boxes[a].w * boxes[a].h))
            .then(a.cmp(&b))
    });
    let sorted: Vec<SetBox> = orig.iter().map(|&i| boxes[i]).collect();
    let inflate = cfg.clearance == Clearance::Inflate;
    let q = |v: f64| base.quanta(v).max(1.0) as i128;
    let gi = g as i128;
    let cost: Vec<i128> = sorted
        .iter()
        .map(|b| {
            if inflate {
                (q(b.w) + gi) * (q(b.h) + gi)
            } else {
                q(b.w) * q(b.h)
            }
        })
        .collect();
    // free area: the engine tray under inflate (boxes grown by g/2), the real tray otherwise,
    // less what the existing boxes take of it
    let d = if !inflate {
        0.0
    } else if cfg.rim {
        -g / 2.0
    } else {
        g / 2.0
    };
    let space = Rect::new(-d, -d, tw + d, th + d);
    let grow = if inflate { g / 2.0 } else { 0.0 };
    let taken: Vec<Rect> = existing
        .iter()
        .map(|e| {
            Rect::from_xywh(
                base.quanta(e.x),
                base.quanta(e.y),
                base.quanta(e.w).max(1.0),
                base.quanta(e.h).max(1.0),
            )
            .grow(grow)
        })
        .collect();
    let full = ((space.x1 - space.x0) as i128) * ((space.y1 - space.y0) as i128);
    let avail = full - union_area(&taken, &space);
    let smust = must.map(|m| orig.iter().position(|&o| o == m).unwrap_or(0));
    let budget = nodes.unwrap_or(if boxes.len() <= EXACT_MAX {
        NODES_EXACT
    } else {
        NODES_HEURISTIC
    });
    let mut s = Search {
        boxes: &sorted,
        orig: &orig,
        must: smust,
        cost,
        seq: Vec::new(),
        g,
        best: None,
        nodes: 0,
        budget,
        aborted: false,
    };
    // start layout: the online rule, largest first (the gripped box first), skipping misfits
    {
        let mut p = base.clone();
        let mut seq = Vec::new();
        let order = smust
            .into_iter()
            .chain((0..sorted.len()).filter(|&i| Some(i) != smust));
        for i in order {
            let b = sorted[i];
            match p.insert(b.w, b.h, Grip::Fixed(b.grip)) {
                Some(pl) => seq.push((i, pl)),
                None if Some(i) == smust => {
                    seq.clear();
                    break;
                }
                None => {}
            }
        }
        if smust.is_none() || !seq.is_empty() {
            s.best = Some(Best {
                n: seq.len(),
                piece: p.largest_piece_q2(),
                seq,
                util: p.utilisation(),
            });
        }
    }
    let mut used = vec![false; sorted.len()];
    s.dfs(&base, avail, &mut used);
    let complete = !s.aborted;
    let nodes_used = s.nodes;
    let best = s.best.unwrap_or(Best {
        n: 0,
        piece: base.largest_piece_q2(),
        seq: Vec::new(),
        util: base.utilisation(),
    });
    let mut slots = vec![None; boxes.len()];
    let mut order = Vec::with_capacity(best.n);
    if let Some(m) = must
        && best.seq.iter().any(|(i, _)| s.orig[*i] == m)
    {
        order.push(m);
    }
    for (i, pl) in &best.seq {
        let o = s.orig[*i];
        slots[o] = Some(*pl);
        if Some(o) != must {
            order.push(o);
        }
    }
    let e = cfg.eps;
    Ok(SetPlan {
        slots,
        order,
        n_placed: best.n,
        largest_piece: best.piece as f64 * e * e,
        utilisation: best.util,
        proved: complete || best.n == boxes.len(),
        complete,
        nodes: nodes_used,
    })
}

#[cfg(test)]
#[path = "set_tests.rs"]
mod tests;
