//! Tests across the placement modules: engine invariants, the checker over random streams for
//! every rule and clearance model (property tests), the online (truncation) property, and the
//! benchmark's reproduction on a small sample.

use proptest::prelude::*;

use super::bench::{self, GripMode, Mode, Setting};
use super::checker::{CheckSpec, Violation, check};
use super::engine::FreeSpace;
use super::geom::{Axis, Rect};
use super::method::{ALL_METHODS, Method};
use super::packer::{Clearance, EPS_M, Grip, Packer, PackerConfig, Placed};

/// Benchmark units (mm) to metres.
fn mm(v: f64) -> f64 {
    v * 0.001
}

/// The benchmark tray in metres; `gap` in mm.
fn cfg(method: Method, clearance: Clearance, gap: f64, rim: bool) -> PackerConfig {
    PackerConfig {
        tray_w: mm(587.0),
        tray_h: mm(233.0),
        gap: mm(gap),
        clearance,
        rim,
        method,
        eps: EPS_M,
    }
}

fn spec_of(c: &PackerConfig, tol: f64) -> CheckSpec {
    CheckSpec {
        tray_w: c.tray_w,
        tray_h: c.tray_h,
        gap: c.gap,
        clearance: c.clearance,
        rim: c.rim,
        tol,
    }
}

fn all_methods() -> Vec<Method> {
    ALL_METHODS
        .iter()
        .map(|m| Method::parse(m).unwrap())
        .collect()
}

#[test]
fn engine_keeps_maximal_disjoint_free_list() {
    let mut s = FreeSpace::new(Rect::new(0.0, 0.0, 100.0, 50.0));
    s.add_obstacle(Rect::new(10.0, 10.0, 20.0, 20.0)); // inside: 4 pieces
    assert_eq!(s.free().len(), 4);
    s.check_invariants().unwrap();
    s.add_obstacle(Rect::new(-5.0, -5.0, 5.0, 60.0)); // across the left wall
    s.check_invariants().unwrap();
    // the point (50, 25) is still covered by a free rectangle; (15, 15) is not
    let covered = |x: f64, y: f64| {
        s.free()
            .iter()
            .any(|f| f.x0 <= x && x <= f.x1 && f.y0 <= y && y <= f.y1)
    };
    assert!(covered(50.0, 25.0));
    assert!(!covered(15.0, 15.0));
    assert!(!covered(2.0, 25.0));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Free rectangles stay inside the tray, obstacle-free, non-contained, and together cover
    /// every free grid point (maximality).
    #[test]
    fn engine_invariants_over_random_obstacles(obs in prop::collection::vec((0u32..60, 0u32..30, 1u32..25, 1u32..15), 1..25)) {
        let tray = Rect::new(0.0, 0.0, 60.0, 30.0);
        let mut s = FreeSpace::new(tray);
        let mut rs = Vec::new();
        for (x, y, w, h) in obs {
            let r = Rect::from_xywh(x as f64, y as f64, w as f64, h as f64);
            s.add_obstacle(r);
            rs.push(r);
            prop_assert!(s.check_invariants().is_ok(), "{:?}", s.check_invariants());
        }
        // every free unit cell lies in some free rectangle
        for cx in 0..60 {
            for cy in 0..30 {
                let cell = Rect::from_xywh(cx as f64, cy as f64, 1.0, 1.0);
                let blocked = rs.iter().any(|r| r.intersects(&cell, 0.0));
                let covered = s.free().iter().any(|f| cell.inside(f, 0.0));
                prop_assert_eq!(!blocked, covered, "cell ({}, {})", cx, cy);
            }
        }
    }

    /// Every rule under both clearance models, with and without rim and gap, only makes
    /// placements the independent checker accepts.
    #[test]
    fn checker_accepts_every_placement(
        boxes in prop::collection::vec((20u32..121, 20u32..101, any::<bool>()), 1..60),
        gap in prop::sample::select(vec![0.0, 3.0, 10.0]),
        rim in any::<bool>(),
        free in any::<bool>(),
    ) {
        for clearance in [Clearance::Inflate, Clearance::GripAxis] {
            for m in all_methods() {
                let c = cfg(m, clearance, gap, rim);
                let mut p = Packer::new(c);
                for &(a, b, gx) in &boxes {
                    let grip = if free && clearance == Clearance::GripAxis { Grip::Free } else if gx { Grip::Fixed(Axis::X) } else { Grip::Fixed(Axis::Y) };
                    let _ = p.insert(mm(a as f64), mm(b as f64), grip);
                }
                let r = check(&spec_of(&c, 1e-12), p.placed());
                prop_assert!(r.is_ok(), "{} {:?} gap {} rim {}: {:?}", m.name(), clearance, gap, rim, r);
                for core in p.cores() {
                    prop_assert!(core.check_invariants().is_ok());
                }
            }
        }
    }

    /// Metre-scale, non-integer sizes with the metre tolerance.
    #[test]
    fn checker_accepts_metre_placements(boxes in prop::collection::vec((0.01f64..0.12, 0.01f64..0.1, any::<bool>()), 1..40)) {
        for clearance in [Clearance::Inflate, Clearance::GripAxis] {
            for m in [Method::Tidy, Method::TidyFill, Method::MrBssf, Method::Cp4] {
                let c = PackerConfig { tray_w: 0.3, tray_h: 0.188, gap: 0.01, clearance, rim: true, method: m, eps: 1e-9 };
                let mut p = Packer::new(c);
                for &(a, b, gx) in &boxes {
                    let _ = p.insert(a, b, Grip::Fixed(if gx { Axis::X } else { Axis::Y }));
                }
                let r = check(&spec_of(&c, 1e-8), p.placed());
                prop_assert!(r.is_ok(), "{:?}", r);
                for (q, &(a, b, _)) in p.placed().iter().zip(boxes.iter()) {
                    // sizes are the input's, maybe turned
                    prop_assert!((q.w == a && q.h == b) || (q.w == b && q.h == a) || p.placed().len() < boxes.len());
                }
            }
        }
    }

    /// Scale-free: a stream packed at 0.001, 0.01, 1 and 100 m per unit (the same quantum, 1 nm)
    /// gets the identical placements, scaled, by every method under every clearance model —
    /// and the identical utilisation, to the bit.
    #[test]
    fn placements_are_scale_free(
        boxes in prop::collection::vec((20u32..121, 20u32..101, 0u8..3), 1..70),
        gap in prop::sample::select(vec![0u32, 3, 10]),
        rim in any::<bool>(),
    ) {
        let scales = [0.001, 0.01, 1.0, 100.0];
        for clearance in [Clearance::Inflate, Clearance::GripAxis] {
            for m in all_methods() {
                let runs: Vec<(Vec<Option<Placed>>, f64)> = scales.iter().map(|&k| {
                    let c = PackerConfig {
                        tray_w: 587.0 * k,
                        tray_h: 233.0 * k,
                        gap: gap as f64 * k,
                        clearance,
                        rim,
                        method: m,
                        eps: EPS_M,
                    };
                    let mut p = Packer::new(c);
                    let out = boxes.iter().map(|&(a, b, gr)| {
                        let grip = match gr {
                            0 => Grip::Fixed(Axis::X),
                            1 => Grip::Fixed(Axis::Y),
                            _ => Grip::Free,
                        };
                        p.insert(a as f64 * k, b as f64 * k, grip).map(|q| Placed {
                            x: q.x / k,
                            y: q.y / k,
                            w: q.w / k,
                            h: q.h / k,
                            ..q
                        })
                    }).collect();
                    (out, p.utilisation())
                }).collect();
                for (si, run) in runs.iter().enumerate().skip(1) {
                    prop_assert_eq!(run.1.to_bits(), runs[0].1.to_bits(), "{} {:?} scale {}", m.name(), clearance, scales[si]);
                    for (i, (a, b)) in run.0.iter().zip(&runs[0].0).enumerate() {
                        let same = match (a, b) {
                            (None, None) => true,
                            (Some(a), Some(b)) => {
                                a.rotated == b.rotated && a.grip_axis == b.grip_axis
                                    && [(a.x, b.x), (a.y, b.y), (a.w, b.w), (a.h, b.h)].iter().all(|(u, v)| (u - v).abs() <= 1e-9)
                            }
                            _ => false,
                        };
                        prop_assert!(same, "{} {:?} scale {} box {}: {:?} vs {:?}", m.name(), clearance, scales[si], i, a, b);
                    }
                }
            }
        }
    }

    /// Online: the decisions for the first k boxes of a stream do not depend on later boxes.
    #[test]
    fn decisions_are_online(boxes in prop::collection::vec((20u32..121, 20u32..101), 2..50), k in 1usize..50) {
        let k = k.min(boxes.len());
        for clearance in [Clearance::Inflate, Clearance::GripAxis] {
            for m in all_methods() {
                let run = |n: usize| {
                    let mut p = Packer::new(cfg(m, clearance, 10.0, false));
                    boxes[..n].iter().map(|&(a, b)| p.insert(mm(a as f64), mm(b as f64), Grip::Fixed(Axis::Y))).collect::<Vec<_>>()
                };
                let full = run(boxes.len());
                let trunc = run(k);
                prop_assert_eq!(&full[..k], &trunc[..], "{}", m.name());
            }
        }
    }
}

#[test]
fn checker_rejects_bad_layouts() {
    let b = |x, y, w, h, a| Placed {
        x,
        y,
        w,
        h,
        rotated: false,
        grip_axis: a,
    };
    let s = CheckSpec {
        tray_w: 100.0,
        tray_h: 50.0,
        gap: 10.0,
        clearance: Clearance::GripAxis,
        rim: false,
        tol: 0.0,
    };
    // gripped along x, side by side along x with 5 < g: violation
    let r = check(
        &s,
        &[
            b(0.0, 0.0, 20.0, 20.0, Axis::X),
            b(25.0, 0.0, 20.0, 20.0, Axis::Y),
        ],
    );
    assert!(
        matches!(r, Err(Violation::Clearance { axis: Axis::X, .. })),
        "{r:?}"
    );
    // both gripped along y, touching along x: fine (non-gripped sides)
    check(
        &s,
        &[
            b(0.0, 0.0, 20.0, 20.0, Axis::Y),
            b(20.0, 0.0, 20.0, 20.0, Axis::Y),
        ],
    )
    .unwrap();
    // diagonal neighbours are unconstrained
    check(
        &s,
        &[
            b(0.0, 0.0, 20.0, 20.0, Axis::X),
            b(21.0, 21.0, 20.0, 20.0, Axis::X),
        ],
    )
    .unwrap();
    // overlap and outside
    assert!(matches!(
        check(
            &s,
            &[
                b(0.0, 0.0, 20.0, 20.0, Axis::Y),
                b(10.0, 10.0, 20.0, 20.0, Axis::Y)
            ]
        ),
        Err(Violation::Overlap { .. })
    ));
    assert!(matches!(
        check(&s, &[b(90.0, 0.0, 20.0, 20.0, Axis::Y)]),
        Err(Violation::OutsideTray { .. })
    ));
    // rim: gripped sides need g to the wall
    let rim = CheckSpec { rim: true, ..s };
    assert!(check(&rim, &[b(0.0, 15.0, 20.0, 20.0, Axis::X)]).is_err());
    check(&rim, &[b(10.0, 0.0, 20.0, 20.0, Axis::X)]).unwrap();
    // inflate: g in x or y between every pair
    let inf = CheckSpec {
        clearance: Clearance::Inflate,
        ..s
    };
    assert!(
        check(
            &inf,
            &[
                b(0.0, 0.0, 20.0, 20.0, Axis::Y),
                b(25.0, 25.0, 20.0, 20.0, Axis::Y)
            ]
        )
        .is_err()
    );
    check(
        &inf,
        &[
            b(0.0, 0.0, 20.0, 20.0, Axis::Y),
            b(30.0, 0.0, 20.0, 20.0, Axis::Y),
        ],
    )
    .unwrap();
}

/// A one-sided inflation (the unsafe model packing.md warns about: each box grown by g on the
/// + side of its grip axis only) is caught by the checker on a BR stream.
#[test]
fn checker_catches_one_sided_inflation() {
    let s = CheckSpec {
        tray_w: mm(587.0),
        tray_h: mm(233.0),
        gap: mm(10.0),
        clearance: Clearance::GripAxis,
        rim: false,
        tol: 1e-12,
    };
    let types = super::br::instance(8, 1).unwrap();
    let mut stream = super::br::footprints(&types);
    super::br::shuffle(&mut stream, 8, 1, 0);
    let mut p = Packer::new(cfg(Method::MrBssf, Clearance::Inflate, 0.0, false));
    let mut real = Vec::new();
    for (i, &(w, h)) in stream.iter().enumerate() {
        // alternate grip axes; grow on the + side of the grip axis
        let a = if i % 2 == 0 { Axis::X } else { Axis::Y };
        let (gw, gh) = if a == Axis::X {
            (w + 10.0, h)
        } else {
            (w, h + 10.0)
        };
        if let Some(q) = p.insert(mm(gw), mm(gh), Grip::Fixed(a)) {
            let (rw, rh) = if q.grip_axis == Axis::X {
                (q.w - mm(10.0), q.h)
            } else {
                (q.w, q.h - mm(10.0))
            };
            real.push(Placed { w: rw, h: rh, ..q });
        }
    }
    assert!(real.len() > 10);
    assert!(
        check(&s, &real).is_err(),
        "one-sided inflation passed the checker"
    );
}

#[test]
fn tray_full_is_a_normal_answer_and_the_stream_continues() {
    let mut p = Packer::new(cfg(Method::Tidy, Clearance::GripAxis, 10.0, false));
    assert!(
        p.insert(mm(600.0), mm(10.0), Grip::Fixed(Axis::Y))
            .is_none()
    );
    assert!(
        p.insert(mm(100.0), mm(60.0), Grip::Fixed(Axis::Y))
            .is_some()
    );
    assert_eq!(p.placed().len(), 1);
}

#[test]
fn existing_boxes_block_space() {
    let mut p = Packer::new(cfg(Method::Tidy, Clearance::GripAxis, 10.0, false));
    p.add_existing(&Placed {
        x: 0.0,
        y: 0.0,
        w: mm(587.0),
        h: mm(200.0),
        rotated: false,
        grip_axis: Axis::Y,
    });
    // 33 left above, minus the 10 mm strip of the gripped top side
    assert!(
        p.insert(mm(100.0), mm(24.0), Grip::Fixed(Axis::X))
            .is_none()
    );
    let q = p.insert(mm(100.0), mm(23.0), Grip::Fixed(Axis::X)).unwrap();
    assert!(q.y >= mm(210.0) - 1e-12);
}

/// Small-sample reproduction of packing.md §4 (BR1-15, 3 instances × 4 orderings): loose bounds,
/// the full figures come from `place-bench`.
#[test]
fn benchmark_small_sample_is_in_range() {
    let s = Setting {
        mode: Mode::Stop,
        gap: 0.0,
        clearance: Clearance::Inflate,
        grip: GripMode::Short,
        rim: false,
    };
    let spec = bench::Spec {
        classes: (1..=15).collect(),
        instances: 3,
        first_problem: 1,
        orders: 4,
        runs: vec![(s, Method::MrBssf), (s, Method::Tidy)],
        threads: 1,
        progress: false,
    };
    let r = bench::run(&spec);
    let mr = r.runs[0].mean_utilisation_pct;
    let tidy = r.runs[1].mean_utilisation_pct;
    assert!((79.0..84.0).contains(&mr), "MR-BSSF {mr}");
    assert!(tidy > mr, "tidy {tidy} vs MR-BSSF {mr}");
    assert_eq!(r.runs[0].fills, 15 * 3 * 4);
    for c in &r.runs[0].per_class {
        assert!(c.worst_pct <= c.mean_utilisation_pct && c.boxes_per_tray > 10.0);
    }
}
