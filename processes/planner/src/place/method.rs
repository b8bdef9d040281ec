//! Placement-rule names.

use super::packer::Clearance;

/// The thesis's space-choice objectives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Objective {
    FirstFit,
    BestFitVolume,
    BestFitDistance,
}

/// The thesis's corner heuristics.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Corner {
    /// 4CH: the free-space corner nearest to a tray corner.
    Four,
    /// 1CH: always towards the tray's min corner.
    One,
}

/// Weights of the tidy score `short·s/T − contact·c/perimeter + dead·dead/area` (every term
/// dimensionless; see `Packer::choose_tidy`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TidyWeights {
    pub short: f64,
    pub contact: f64,
    pub dead: f64,
}

impl TidyWeights {
    /// `tidy` (stop filling) and `tidy-look`'s base rule.
    pub fn tidy(_clearance: Clearance) -> TidyWeights {
        TidyWeights {
            short: 1.0,
            contact: 150.0 / 233.0,
            dead: 20.0 / 233.0,
        }
    }
    /// `tidy-fill` (skip filling): more weight on contact and dead strips; under grip-axis,
    /// neighbours sharing a strip show up as contact, so it weighs contact more.
    pub fn fill(clearance: Clearance) -> TidyWeights {
        match clearance {
            Clearance::Inflate => TidyWeights {
                short: 1.0,
                contact: 800.0 / 233.0,
                dead: 400.0 / 233.0,
            },
            Clearance::GripAxis => TidyWeights {
                short: 1.0,
                contact: 1200.0 / 233.0,
                dead: 400.0 / 233.0,
            },
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// Thesis objective + corner heuristic (`firstfit-4ch`, `bestfit-distance-4ch`, ...).
    Thesis(Objective, Corner),
    /// MaxRects best short side fit, min corner (Jylänki's reference rule).
    MrBssf,
    /// MaxRects best area fit, min corner.
    MrBaf,
    /// MaxRects bottom-left.
    MrBl,
    /// MaxRects contact point (library scoring, min corner only).
    MrCp,
    /// Contact over all four corners of every free space, ties by BSSF.
    Cp4,
    /// BSSF space choice, then the corner of that space with the most contact.
    Bssf4Cp,
    /// Our rule: every corner of every free space scored by BSSF leftover, contact and dead strips.
    Tidy,
    /// Our rule tuned for skip (reject-lane) filling: more weight on contact and dead space.
    TidyFill,
    /// Tidy plus a one-step check: once the tray is 45 % full, if the tidy choice would take the
    /// last home of a seen box size, its k best candidates compete by the frequency-weighted
    /// share of the (16 most frequent) seen sizes that still fit afterwards.
    TidyLook(u8),
    /// The tidy score with explicit weights (`tidy[short,contact,dead]`, for tuning runs).
    TidyWith(TidyWeights),
}

pub const ALL_METHODS: &[&str] = &[
    "firstfit-4ch",
    "bestfit-volume-4ch",
    "bestfit-distance-4ch",
    "firstfit-1ch",
    "bestfit-volume-1ch",
    "bestfit-distance-1ch",
    "mr-bssf",
    "mr-baf",
    "mr-bl",
    "mr-cp",
    "cp4",
    "bssf4-cp",
    "tidy",
    "tidy-fill",
    "tidy-look",
];

impl Method {
    pub fn name(&self) -> String {
        match self {
            Method::Thesis(o, c) => {
                let o = match o {
                    Objective::FirstFit => "firstfit",
                    Objective::BestFitVolume => "bestfit-volume",
                    Objective::BestFitDistance => "bestfit-distance",
                };
                let c = match c {
                    Corner::Four => "4ch",
                    Corner::One => "1ch",
                };
                format!("{o}-{c}")
            }
            Method::MrBssf => "mr-bssf".into(),
            Method::MrBaf => "mr-baf".into(),
            Method::MrBl => "mr-bl".into(),
            Method::MrCp => "mr-cp".into(),
            Method::Cp4 => "cp4".into(),
            Method::Bssf4Cp => "bssf4-cp".into(),
            Method::Tidy => "tidy".into(),
            Method::TidyFill => "tidy-fill".into(),
            Method::TidyLook(3) => "tidy-look".into(),
            Method::TidyLook(k) => format!("tidy-look{k}"),
            Method::TidyWith(w) => format!("tidy[{},{},{}]", w.short, w.contact, w.dead),
        }
    }

    /// The method we recommend for a setting (`--method best`): skip (reject-lane) filling →
    /// `tidy-fill`; stop filling → `tidy` with inflate (fast: the ≤ 25 µs budget applies there)
    /// and `tidy-look` with grip-axis (its one-step check adds ~1 point for ~2× the time).
    pub fn best(clearance: Clearance, skip: bool) -> Method {
        match (skip, clearance) {
            (true, _) => Method::TidyFill,
            (false, Clearance::Inflate) => Method::Tidy,
            (false, Clearance::GripAxis) => Method::TidyLook(3),
        }
    }

    /// Parses a method name; `best` is resolved by the caller with [`Method::best`].
    pub fn parse(s: &str) -> Result<Method, String> {
        let s = s.trim().to_ascii_lowercase();
        let thesis = |rest: &str, o| match rest {
            "4ch" | "4c" => Some(Method::Thesis(o, Corner::Four)),
            "1ch" | "1c" => Some(Method::Thesis(o, Corner::One)),
            _ => None,
        };
        let m = if let Some(r) = s.strip_prefix("firstfit-").or(s.strip_prefix("ff-")) {
            thesis(r, Objective::FirstFit)
        } else if let Some(r) = s.strip_prefix("bestfit-volume-").or(s.strip_prefix("bfv-")) {
            thesis(r, Objective::BestFitVolume)
        } else if let Some(r) = s
            .strip_prefix("bestfit-distance-")
            .or(s.strip_prefix("bfd-"))
        {
            thesis(r, Objective::BestFitDistance)
        } else {
            match s.as_str() {
                "mr-bssf" => Some(Method::MrBssf),
                "mr-baf" => Some(Method::MrBaf),
                "mr-bl" => Some(Method::MrBl),
                "mr-cp" => Some(Method::MrCp),
                "cp4" => Some(Method::Cp4),
                "bssf4-cp" => Some(Method::Bssf4Cp),
                "tidy" => Some(Method::Tidy),
                "tidy-fill" => Some(Method::TidyFill),
                "tidy-look" => Some(Method::TidyLook(3)),
                x if x.starts_with("tidy[") && x.ends_with(']') => {
                    let v: Vec<f64> = x[5..x.len() - 1]
                        .split(',')
                        .filter_map(|t| t.trim().parse().ok())
                        .collect();
                    (v.len() == 3 && v.iter().all(|w| w.is_finite())).then(|| {
                        Method::TidyWith(TidyWeights {
                            short: v[0],
                            contact: v[1],
                            dead: v[2],
                        })
                    })
                }
                x if x.starts_with("tidy-look") => x[9..]
                    .parse()
                    .ok()
                    .filter(|k| (1..=16).contains(k))
                    .map(Method::TidyLook),
                _ => None,
            }
        };
        m.ok_or_else(|| {
            format!(
                "unknown method {s:?} (allowed: best, {}, tidy[short,contact,dead])",
                ALL_METHODS.join(", ")
            )
        })
    }
}
