//! The set packer against an exhaustive enumeration (integer positions, the independent checker
//! only) on small sets, and every returned layout against the checker.

use proptest::prelude::*;

use super::{SetBox, SetError, plan_set};
use crate::place::checker::{CheckSpec, check};
use crate::place::geom::Axis;
use crate::place::method::Method;
use crate::place::packer::{Clearance, PackerConfig, Placed};

fn cfg(w: f64, h: f64, gap: f64, clearance: Clearance, rim: bool) -> PackerConfig {
    PackerConfig {
        tray_w: w,
        tray_h: h,
        gap,
        clearance,
        rim,
        method: Method::Tidy,
        eps: 1.0,
    }
}

fn spec(c: &PackerConfig) -> CheckSpec {
    CheckSpec {
        tray_w: c.tray_w,
        tray_h: c.tray_h,
        gap: c.gap,
        clearance: c.clearance,
        rim: c.rim,
        tol: 1e-9,
    }
}

/// The most boxes of `boxes` that fit beside `existing` (with `must` among them, if given), by
/// trying every integer position and turn (sizes, tray and gap are integers, so a layout pushed
/// left and down has integer coordinates); `None` when `must` fits in no layout.
fn exhaustive(
    c: &PackerConfig,
    existing: &[Placed],
    boxes: &[SetBox],
    must: Option<usize>,
) -> Option<usize> {
    fn go(
        s: &CheckSpec,
        boxes: &[SetBox],
        must: Option<usize>,
        i: usize,
        chosen: &mut Vec<Placed>,
        n: usize,
        best: &mut Option<usize>,
    ) {
        if i == boxes.len() {
            if best.is_none_or(|b| n > b) {
                *best = Some(n);
            }
            return;
        }
        if best.is_some_and(|b| n + (boxes.len() - i) <= b) {
            return;
        }
        let b = boxes[i];
        for rot in [false, true] {
            let (w, h, a) = if rot {
                (b.h, b.w, b.grip.other())
            } else {
                (b.w, b.h, b.grip)
            };
            let mut y = 0.0;
            while y + h <= s.tray_h {
                let mut x = 0.0;
                while x + w <= s.tray_w {
                    chosen.push(Placed {
                        x,
                        y,
                        w,
                        h,
                        rotated: rot,
                        grip_axis: a,
                    });
                    if check(s, chosen).is_ok() {
                        go(s, boxes, must, i + 1, chosen, n + 1, best);
                    }
                    chosen.pop();
                    x += 1.0;
                }
                y += 1.0;
            }
        }
        if must != Some(i) {
            go(s, boxes, must, i + 1, chosen, n, best);
        }
    }
    let s = spec(c);
    let mut chosen = existing.to_vec();
    let mut best = None;
    go(&s, boxes, must, 0, &mut chosen, 0, &mut best);
    best
}

/// Checks a plan's layout (with the existing boxes) and its bookkeeping.
fn check_plan(c: &PackerConfig, existing: &[Placed], boxes: &[SetBox], plan: &super::SetPlan) {
    let mut all = existing.to_vec();
    for (i, s) in plan.slots.iter().enumerate() {
        if let Some(p) = s {
            let (w, h) = if p.rotated {
                (boxes[i].h, boxes[i].w)
            } else {
                (boxes[i].w, boxes[i].h)
            };
            assert_eq!((p.w, p.h), (w, h), "box {i} keeps its size");
            let a = if p.rotated {
                boxes[i].grip.other()
            } else {
                boxes[i].grip
            };
            assert_eq!(p.grip_axis, a, "box {i}'s grip axis turns with it");
            all.push(*p);
        }
    }
    check(&spec(c), &all).unwrap_or_else(|v| panic!("{v}: {all:?}"));
    let mut order = plan.order.clone();
    order.sort_unstable();
    let placed: Vec<usize> = (0..boxes.len())
        .filter(|&i| plan.slots[i].is_some())
        .collect();
    assert_eq!(
        order, placed,
        "the pick order lists exactly the placed boxes"
    );
    assert_eq!(plan.n_placed, placed.len());
}

fn axis(b: bool) -> Axis {
    if b { Axis::X } else { Axis::Y }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]
    #[test]
    fn exact_counts_match_exhaustive_enumeration(
        sizes in prop::collection::vec((2u32..6, 2u32..6, any::<bool>()), 1..6),
        gap in 0u32..3,
        grip_axis in any::<bool>(),
        rim in any::<bool>(),
        existing in prop::option::of((0u32..4, 0u32..3, 2u32..4, 2u32..4)),
        must in prop::option::of(0usize..4),
    ) {
        let clearance = if grip_axis { Clearance::GripAxis } else { Clearance::Inflate };
        let c = cfg(9.0, 7.0, gap as f64, clearance, rim);
        let boxes: Vec<SetBox> = sizes
            .iter()
            .map(|&(w, h, a)| SetBox { w: w as f64, h: h as f64, grip: axis(a) })
            .collect();
        let must = must.filter(|&m| m < boxes.len());
        let existing: Vec<Placed> = existing
            .map(|(x, y, w, h)| Placed {
                x: x as f64,
                y: y as f64,
                w: w as f64,
                h: h as f64,
                rotated: false,
                grip_axis: Axis::X,
            })
            .filter(|p| check(&spec(&c), &[*p]).is_ok())
            .into_iter()
            .collect();
        let plan = plan_set(c, &existing, &boxes, must, None).unwrap();
        prop_assert!(plan.proved, "small sets are proved ({} nodes)", plan.nodes);
        check_plan(&c, &existing, &boxes, &plan);
        let want = exhaustive(&c, &existing, &boxes, must);
        prop_assert_eq!(Some(plan.n_placed).filter(|&n| n > 0 || must.is_none()), want);
        if let (Some(m), Some(_)) = (must, want) {
            prop_assert_eq!(plan.order.first(), Some(&m), "the gripped box is picked first");
        }
    }
}

#[test]
fn a_set_that_cannot_fit_is_proved_so() {
    // two 6×6 boxes on a 10×7 tray: each fits, both never
    let c = cfg(10.0, 7.0, 0.0, Clearance::Inflate, false);
    let b = SetBox {
        w: 6.0,
        h: 6.0,
        grip: Axis::X,
    };
    let plan = plan_set(c, &[], &[b, b], None, None).unwrap();
    assert!(plan.proved);
    assert_eq!(plan.n_placed, 1);
    assert_eq!(exhaustive(&c, &[], &[b, b], None), Some(1));
    check_plan(&c, &[], &[b, b], &plan);
}

#[test]
fn a_tight_set_fills_the_tray() {
    // 10×4 tray: the two 6×2 strips stacked and the square beside them is the only layout
    let c = cfg(10.0, 4.0, 0.0, Clearance::Inflate, false);
    let strip = SetBox {
        w: 6.0,
        h: 2.0,
        grip: Axis::Y,
    };
    let square = SetBox {
        w: 4.0,
        h: 4.0,
        grip: Axis::X,
    };
    let boxes = [strip, strip, square];
    let plan = plan_set(c, &[], &boxes, None, None).unwrap();
    assert!(plan.proved);
    assert_eq!(plan.n_placed, 3);
    assert_eq!(plan.largest_piece, 0.0, "the tray is full");
    check_plan(&c, &[], &boxes, &plan);
}

#[test]
fn bad_input_is_an_error_naming_the_box() {
    let c = cfg(10.0, 7.0, 0.0, Clearance::Inflate, false);
    let ok = SetBox {
        w: 1.0,
        h: 1.0,
        grip: Axis::X,
    };
    let bad = SetBox { w: f64::NAN, ..ok };
    assert!(matches!(
        plan_set(c, &[], &[ok, bad], None, None),
        Err(SetError::Size { index: 1, .. })
    ));
    assert!(matches!(
        plan_set(c, &[], &[ok], Some(3), None),
        Err(SetError::Must(3, 1))
    ));
}

#[test]
fn cell_sized_sets_are_valid_in_metres() {
    // eight prototype-like boxes on the cell's tray, jaws 12 mm, grip-axis clearance
    let mut c = cfg(0.300, 0.188, 0.012, Clearance::GripAxis, false);
    c.eps = crate::place::packer::EPS_M;
    let sizes = [
        (0.070, 0.050),
        (0.065, 0.045),
        (0.080, 0.040),
        (0.055, 0.055),
        (0.090, 0.030),
        (0.060, 0.060),
        (0.050, 0.035),
        (0.075, 0.045),
    ];
    let boxes: Vec<SetBox> = sizes
        .iter()
        .map(|&(w, h)| SetBox {
            w,
            h,
            grip: Axis::Y,
        })
        .collect();
    let plan = plan_set(c, &[], &boxes, Some(2), Some(20_000)).unwrap();
    assert!(plan.n_placed >= 1);
    assert_eq!(plan.order[0], 2);
    let mut s = spec(&c);
    s.tol = 1e-12;
    let all: Vec<Placed> = plan.slots.iter().flatten().copied().collect();
    check(&s, &all).unwrap();
}
