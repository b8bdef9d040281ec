//! The free-space engine: the list of overlapping maximal free rectangles (Parreño's maximal
//! spaces = Jylänki's MAXRECTS free list), in exact grid coordinates (the packer's quanta).
//!
//! Every obstacle inserted splits each free rectangle it intersects into its up-to-four maximal
//! remainders (left, right, bottom, top strips); empty pieces are never created, pieces contained
//! in another new piece or in an untouched old free rectangle are dropped. Two facts keep an
//! insert cheap (exact arithmetic makes them exact):
//! * a new piece can only be contained in a new piece of the same side of the obstacle (a left
//!   piece spans its rectangle's full height, which overlaps the obstacle, so it lies in no
//!   bottom, top or right piece), so only pieces of one side are compared;
//! * an old rectangle containing a new left piece must end exactly at the obstacle's left edge
//!   (it overlaps the obstacle's rows and does not intersect it), and likewise for the other
//!   sides, so only the old rectangles touching the obstacle are compared with new pieces.
//!
//! The list order (which decides ties between equal scores): the surviving old rectangles in
//! swap-remove order, then the new bottom, top, left and right pieces, each in creation order.
//! All buffers are reused between fills.

use super::geom::Rect;

#[derive(Clone, Debug)]
pub struct FreeSpace {
    tray: Rect,
    free: Vec<Rect>,
    obstacles: Vec<Rect>,
    /// New pieces of the current insert by side of the obstacle: bottom, top, left, right.
    new_side: [Vec<Rect>; 4],
}

/// `a` lies inside `b` (closed).
#[inline(always)]
fn inside(a: &Rect, b: &Rect) -> bool {
    (a.x0 >= b.x0) & (a.y0 >= b.y0) & (a.x1 <= b.x1) & (a.y1 <= b.y1)
}

/// Open-interior intersection (touching edges do not intersect).
#[inline(always)]
fn intersects(a: &Rect, b: &Rect) -> bool {
    (a.x0 < b.x1) & (b.x0 < a.x1) & (a.y0 < b.y1) & (b.y0 < a.y1)
}

/// Adds `r` to the new pieces of one side unless one of them contains it; drops those it
/// contains (pieces of one split never contain each other, and pieces of one side are few).
#[inline(always)]
fn add_piece(v: &mut Vec<Rect>, r: Rect) {
    let mut within = false;
    let mut contains = false;
    for q in v.iter() {
        within |= inside(&r, q);
        contains |= inside(q, &r);
    }
    if within {
        return;
    }
    if contains {
        v.retain(|q| !inside(q, &r));
    }
    v.push(r);
}

impl FreeSpace {
    /// An empty tray (exact coordinates: grid values).
    pub fn new(tray: Rect) -> FreeSpace {
        let mut s = FreeSpace {
            tray,
            free: Vec::with_capacity(64),
            obstacles: Vec::with_capacity(64),
            new_side: std::array::from_fn(|_| Vec::with_capacity(16)),
        };
        s.reset(tray);
        s
    }

    pub fn reset(&mut self, tray: Rect) {
        self.tray = tray;
        self.free.clear();
        self.obstacles.clear();
        if tray.w() > 0.0 && tray.h() > 0.0 {
            self.free.push(tray);
        }
    }

    #[inline]
    pub fn tray(&self) -> &Rect {
        &self.tray
    }
    #[inline]
    pub fn free(&self) -> &[Rect] {
        &self.free
    }
    #[inline]
    pub fn obstacles(&self) -> &[Rect] {
        &self.obstacles
    }

    /// Marks `u` as occupied (it may extend past the tray).
    pub fn add_obstacle(&mut self, u: Rect) {
        let [nb, nt, nl, nr] = &mut self.new_side;
        let mut i = 0;
        while i < self.free.len() {
            let f = self.free[i];
            if !intersects(&f, &u) {
                i += 1;
                continue;
            }
            // the maximal remainders: below and above (full width of f), left and right (full
            // height of f)
            if u.y0 > f.y0 {
                add_piece(nb, Rect::new(f.x0, f.y0, f.x1, u.y0));
            }
            if u.y1 < f.y1 {
                add_piece(nt, Rect::new(f.x0, u.y1, f.x1, f.y1));
            }
            if u.x0 > f.x0 {
                add_piece(nl, Rect::new(f.x0, f.y0, u.x0, f.y1));
            }
            if u.x1 < f.x1 {
                add_piece(nr, Rect::new(u.x1, f.y0, f.x1, f.y1));
            }
            self.free.swap_remove(i);
        }
        // drop new pieces contained in an old rectangle: only one touching u can contain one
        for f in &self.free {
            if f.y1 == u.y0 {
                nb.retain(|q| !inside(q, f));
            }
            if f.y0 == u.y1 {
                nt.retain(|q| !inside(q, f));
            }
            if f.x1 == u.x0 {
                nl.retain(|q| !inside(q, f));
            }
            if f.x0 == u.x1 {
                nr.retain(|q| !inside(q, f));
            }
        }
        for v in [nb, nt, nl, nr] {
            self.free.extend_from_slice(v);
            v.clear();
        }
        self.obstacles.push(u);
    }

    /// Length of the perimeter of `r` that touches the tray walls or obstacles (exact edge
    /// coincidence), each wall and each obstacle side counted once.
    #[inline]
    pub fn contact(&self, r: &Rect) -> f64 {
        let t = &self.tray;
        let mut c = 0.0;
        if r.x0 == t.x0 {
            c += r.h();
        }
        if r.x1 == t.x1 {
            c += r.h();
        }
        if r.y0 == t.y0 {
            c += r.w();
        }
        if r.y1 == t.y1 {
            c += r.w();
        }
        for o in &self.obstacles {
            if o.x1 == r.x0 || o.x0 == r.x1 {
                c += super::geom::common_interval(o.y0, o.y1, r.y0, r.y1);
            }
            if o.y1 == r.y0 || o.y0 == r.y1 {
                c += super::geom::common_interval(o.x0, o.x1, r.x0, r.x1);
            }
        }
        c
    }

    /// Contact lengths (as [`FreeSpace::contact`]) of a `w`×`h` box put into each of the four
    /// corners of the free rectangle `f` (corner order as in the packer: min-min, max-x, max-y,
    /// max-max), in one pass over the obstacles. Only the box sides lying on the boundary of `f`
    /// can touch anything, since `f` is free.
    #[inline]
    pub fn corner_contacts(&self, f: &Rect, w: f64, h: f64) -> [f64; 4] {
        let zw = f.w() - w <= 0.0;
        let zh = f.h() - h <= 0.0;
        // box intervals per corner
        let xs = [
            (f.x0, f.x0 + w),
            (f.x1 - w, f.x1),
            (f.x0, f.x0 + w),
            (f.x1 - w, f.x1),
        ];
        let ys = [
            (f.y0, f.y0 + h),
            (f.y0, f.y0 + h),
            (f.y1 - h, f.y1),
            (f.y1 - h, f.y1),
        ];
        // which f-edges each corner's box lies on: left, right, bottom, top
        let on = |c: usize| -> [bool; 4] {
            let right = c & 1 == 1;
            let top = c & 2 == 2;
            [!right || zw, right || zw, !top || zh, top || zh]
        };
        let ons = [on(0), on(1), on(2), on(3)];
        let mut out = [0.0; 4];
        let t = &self.tray;
        let walls = [f.x0 == t.x0, f.x1 == t.x1, f.y0 == t.y0, f.y1 == t.y1];
        for c in 0..4 {
            for k in 0..4 {
                if walls[k] && ons[c][k] {
                    out[c] += if k < 2 { h } else { w };
                }
            }
        }
        for o in &self.obstacles {
            let touch = [o.x1 == f.x0, o.x0 == f.x1, o.y1 == f.y0, o.y0 == f.y1];
            if !(touch[0] | touch[1] | touch[2] | touch[3]) {
                continue;
            }
            for c in 0..4 {
                for k in 0..4 {
                    if touch[k] && ons[c][k] {
                        out[c] += if k < 2 {
                            super::geom::common_interval(o.y0, o.y1, ys[c].0, ys[c].1)
                        } else {
                            super::geom::common_interval(o.x0, o.x1, xs[c].0, xs[c].1)
                        };
                    }
                }
            }
        }
        out
    }

    /// Jylänki's contact-point score (the library's MaxRects-CP): a wall counts once per axis.
    #[inline]
    pub fn contact_juj(&self, r: &Rect) -> f64 {
        let t = &self.tray;
        let mut c = 0.0;
        if r.x0 == t.x0 || r.x1 == t.x1 {
            c += r.h();
        }
        if r.y0 == t.y0 || r.y1 == t.y1 {
            c += r.w();
        }
        for o in &self.obstacles {
            if o.x0 == r.x1 || o.x1 == r.x0 {
                c += super::geom::common_interval(o.y0, o.y1, r.y0, r.y1);
            }
            if o.y0 == r.y1 || o.y1 == r.y0 {
                c += super::geom::common_interval(o.x0, o.x1, r.x0, r.x1);
            }
        }
        c
    }

    /// Checks the engine's invariants (used by tests): every free rectangle is inside the tray,
    /// non-empty, free of obstacles, and no free rectangle is contained in another.
    pub fn check_invariants(&self) -> Result<(), String> {
        for (i, f) in self.free.iter().enumerate() {
            if !(f.w() > 0.0 && f.h() > 0.0) {
                return Err(format!("free rectangle {i} {f:?} is empty"));
            }
            if !inside(f, &self.tray) {
                return Err(format!("free rectangle {i} {f:?} leaves the tray"));
            }
            for (k, o) in self.obstacles.iter().enumerate() {
                if intersects(f, o) {
                    return Err(format!(
                        "free rectangle {i} {f:?} intersects obstacle {k} {o:?}"
                    ));
                }
            }
            for (j, g) in self.free.iter().enumerate() {
                if i != j && inside(f, g) {
                    return Err(format!(
                        "free rectangle {i} {f:?} is contained in {j} {g:?}"
                    ));
                }
            }
        }
        Ok(())
    }
}
