//! The grasp plan of one frame (or two): object models, ranked candidates with every score
//! component, the selected grasp, its gripper pose in the base frame, and per-stage timings.
//!
//! The `improved` method, in order:
//! 1. the thesis contours become regions against the table (`vision::region`): fragments of one
//!    object are merged, two objects grown together are not (`MERGED_REGION_SOLIDITY`); a
//!    region that was a fragment grows to the object's whole extent in a whole-image table model
//!    (`vision::discover`); a dull top that only lacks the table's grain joins the wall the
//!    threshold saw (`attach_smooth_tops`); objects the threshold missed whole are found against
//!    the table model, and the thesis contours of their print, shadow and walls merge into them;
//! 2. heights from the second frame (`footprint::stereo_height`; dark silhouettes, which hold their
//!    walls, compare the two views' prism footprints);
//! 3. footprints on the table at that height, the walls removed, and a dark object's cast shadow
//!    cut off with the calibrated light (`footprint::without_cast_shadow`);
//! 4. candidates (interior Hough pairs, antipodal contour pairs, axes through the centroid), each
//!    checked against the estimated footprint and its neighbours (`quality`), perturbed by ±σ, and
//!    ranked by the positioning share × the share of friction / contact / centre-of-mass cases in
//!    which the grip holds the torque, with a mass from the footprint's volume.

use super::footprint;
use super::geom::{self, P2};
use super::quality::{self, Eval, Jaws, Physics, Predicted};
use super::segments::{self, Pair, Segment};
use crate::vision::camera::Camera;
use crate::vision::model::{self, ModelTimings, ObjectModel};
use crate::vision::{discover, region};
use nalgebra::{Matrix3, Point3, Rotation3, UnitQuaternion, Vector3};
use opencv::core::Mat;
use opencv::prelude::*;
use rt_config::GraspConfig;
use serde::Serialize;
use std::time::Instant;

/// Which planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The thesis baseline: longest projected overlap of two parallel Hough segments.
    Thesis,
    /// Torsion, interior, clearance, antipodal curved grasps, parallax and robustness.
    Improved,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Thesis => "thesis",
            Method::Improved => "improved",
        }
    }
}

/// Everything the planner needs besides the frames.
#[derive(Debug, Clone)]
pub struct Params {
    pub grasp: GraspConfig,
    pub jaws: Jaws,
}

impl Params {
    /// Parameters from the system configuration.
    pub fn from_config(cfg: &rt_config::Config) -> Self {
        Self {
            grasp: cfg.grasp.clone(),
            jaws: crate::grasp::jaws_from_config(cfg),
        }
    }
}

/// One camera frame with its camera.
#[derive(Clone, Copy)]
pub struct Frame<'a> {
    pub gray: &'a Mat,
    pub camera: &'a Camera,
}

/// Why planning failed (bad input; "no grasp" is a plan with `selected: null`).
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("unable to plan since OpenCV failed: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("unable to plan since the frame is {0}×{1}, not 8-bit grey 640×480")]
    BadFrame(i32, i32),
}

#[derive(Debug, Clone, Serialize)]
pub struct ImageInfo {
    pub width: i32,
    pub height: i32,
}

#[derive(Debug, Clone, Serialize)]
pub struct BoxPx {
    pub center: P2,
    pub size: P2,
    pub angle_deg: f64,
    pub corners: [P2; 4],
}

/// Score components of a candidate (those a method does not use are absent).
#[derive(Debug, Clone, Serialize)]
pub struct Score {
    /// What the ranking sorts by (thesis: the projected overlap in metres).
    pub total: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub predicted: Option<Predicted>,
    /// The planner's own check on the estimated footprint.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval: Option<Eval>,
    /// Share of the ±σ perturbed copies that still hold.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robust_pass: Option<f64>,
    /// Share of the friction, contact and centre-of-mass cases in which the grip also holds the
    /// torque (see `torsion_hold_share`); the ranking multiplies it with `robust_pass`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub torsion_hold: Option<f64>,
    /// Share of the samples between the two edges that are inside the object.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interior_frac: Option<f64>,
    /// Distance of the grasp centre from the silhouette centroid.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub centroid_offset_m: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    /// `hough_pair`, `hough_pair_at_centroid`, `antipodal` or `centroid_axis`.
    pub source: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub segments_px: Option<[[f64; 4]; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub common_px: Option<[P2; 2]>,
    pub midpoint_px: P2,
    pub x_m: f64,
    pub y_m: f64,
    /// The direction the jaws close along (table frame), in (−π/2, π/2].
    pub yaw_rad: f64,
    pub opening_m: f64,
    pub overlap_m: f64,
    /// Width between the jaw contacts (D of the thesis for Hough pairs).
    pub distance_m: f64,
    pub score: Score,
}

#[derive(Debug, Clone, Serialize)]
pub struct ObjectPlan {
    pub index: usize,
    pub contour_points: usize,
    pub area_px: f64,
    pub touches_border: bool,
    pub centroid_px: P2,
    pub centroid_table_m: Option<P2>,
    pub min_area_box_px: BoxPx,
    pub min_area_box_table_m: Option<[P2; 4]>,
    pub height_m: Option<f64>,
    /// `stereo`, `prior` or `none` (projected at the table plane).
    pub height_source: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub footprint_table_m: Option<Vec<P2>>,
    pub segments_px: Vec<[f64; 4]>,
    pub pairs_considered: usize,
    pub candidates_considered: usize,
    /// Best first, at most `top_k`.
    pub candidates: Vec<Candidate>,
    /// The grasp planned for this object, if any (= `candidates[0]`).
    pub planned: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Selected {
    pub object_index: usize,
    pub x_m: f64,
    pub y_m: f64,
    /// Grasp height of the TCP above the table.
    pub z_m: f64,
    pub yaw_rad: f64,
    pub opening_m: f64,
    pub overlap_m: f64,
    pub source: &'static str,
    pub score_total: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct GripperPose {
    pub position_m: [f64; 3],
    /// x, y, z, w.
    pub quaternion_xyzw: [f64; 4],
    /// Row-major 4×4 base ← tool.
    #[serde(rename = "T_base_tool")]
    pub t_base_tool: [f64; 16],
}

#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Timings {
    pub threshold_ms: f64,
    pub close_ms: f64,
    pub contours_ms: f64,
    pub boxes_ms: f64,
    pub hough_ms: f64,
    pub pairing_ms: f64,
    pub scoring_ms: f64,
    /// Second frame's modelling and the height estimate.
    pub height_ms: f64,
    pub total_ms: f64,
}

/// The grasp plan (JSON of `planner grasp` and the payload behind `planner/grasp`).
#[derive(Debug, Clone, Serialize)]
pub struct GraspPlan {
    pub method: &'static str,
    pub image: ImageInfo,
    pub objects: Vec<ObjectPlan>,
    pub selected: Option<Selected>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    pub gripper_pose_base: Option<GripperPose>,
    /// The heaviest object this grasp can lift: 2·μ·F/g.
    pub max_mass_kg: f64,
    pub timings_ms: Timings,
}

/// Plans grasps for every object of `f1` (`f2`, when given, is the second view for heights).
pub fn plan(
    params: &Params,
    method: Method,
    f1: Frame<'_>,
    f2: Option<Frame<'_>>,
) -> Result<GraspPlan, PlanError> {
    let t_start = Instant::now();
    let gray = f1.gray;
    if gray.typ() != opencv::core::CV_8UC1 || gray.cols() < 16 || gray.rows() < 16 {
        return Err(PlanError::BadFrame(gray.cols(), gray.rows()));
    }
    let cfg = &params.grasp;
    let jaws = &params.jaws;
    let cam = f1.camera;
    let (w, h) = (gray.cols() as f64, gray.rows() as f64);
    let mut mt = ModelTimings::default();
    let mut models = model::model_objects(gray, cfg, &mut mt)?;
    let mut polarity: Vec<Refined> = vec![Refined::default(); models.len()];
    if method == Method::Improved {
        // the improved method models the object's region against the table, without its shadow
        polarity = refine_regions(gray, cam, cfg, &mut models)?;
    }
    let mut timings = Timings {
        threshold_ms: mt.threshold_ms,
        close_ms: mt.close_ms,
        contours_ms: mt.contours_ms,
        boxes_ms: mt.boxes_ms,
        ..Default::default()
    };

    // heights (improved only)
    let th = Instant::now();
    let mut heights: Vec<(Option<f64>, &'static str)> = vec![(None, "none"); models.len()];
    if method == Method::Improved {
        let stereo = match f2 {
            Some(f2) => {
                let mut mt2 = ModelTimings::default();
                let mut m2 = model::model_objects(f2.gray, cfg, &mut mt2)?;
                refine_regions(f2.gray, f2.camera, cfg, &mut m2)?;
                // a bright object's region is its top alone; any other silhouette holds walls
                let prism: Vec<bool> = polarity.iter().map(|p| !p.bright()).collect();
                footprint::stereo_heights(&models, cam, &m2, f2.camera, &prism)?
            }
            None => vec![None; models.len()],
        };
        for (i, s) in stereo.into_iter().enumerate() {
            heights[i] = match s {
                Some(hh) => (Some(hh), "stereo"),
                None if cfg.prior_height_m > 0.0 => (Some(cfg.prior_height_m), "prior"),
                None => (None, "none"),
            };
        }
    }
    timings.height_ms = model::ms(th, Instant::now());

    // Hough segments per object
    let t0 = Instant::now();
    let margin = cfg.border_margin_px;
    let mut segs: Vec<Vec<Segment>> = Vec::with_capacity(models.len());
    for m in &models {
        let s = segments::object_segments(m, cfg)?;
        segs.push(
            s.into_iter()
                .filter(|s| !segments::on_border(s, w, h, margin))
                .collect(),
        );
    }
    let t1 = Instant::now();
    timings.hough_ms = model::ms(t0, t1);

    // pairs
    let mut pairs_all: Vec<Vec<Pair>> = Vec::with_capacity(models.len());
    for (i, s) in segs.iter().enumerate() {
        let z = heights[i].0.unwrap_or(0.0);
        pairs_all.push(segments::pairs(s, cfg, cam, z));
    }
    let t2 = Instant::now();
    timings.pairing_ms = model::ms(t1, t2);

    let mut objects: Vec<ObjectPlan> = Vec::with_capacity(models.len());
    match method {
        Method::Thesis => {
            for (i, m) in models.iter().enumerate() {
                let mut op = object_summary(
                    i,
                    m,
                    cam,
                    None,
                    (None, "none"),
                    &segs[i],
                    pairs_all[i].len(),
                );
                let mut cands: Vec<Candidate> = pairs_all[i]
                    .iter()
                    .filter(|p| {
                        p.distance_m < jaws.max_opening_m
                            && p.distance_m > cfg.min_pair_distance_m
                            && p.overlap_m > jaws.pad_width_m
                    })
                    .map(|p| pair_candidate(p, "hough_pair", p.mid_table, jaws, p.overlap_m))
                    .collect();
                op.candidates_considered = cands.len();
                cands.sort_by(|a, b| b.score.total.total_cmp(&a.score.total));
                cands.truncate(cfg.top_k as usize);
                op.planned = !cands.is_empty();
                if !op.planned {
                    op.reason = Some(if pairs_all[i].is_empty() {
                        "no pair of parallel straight edges".into()
                    } else {
                        "no parallel pair within the jaw opening with an overlap longer than the jaw".into()
                    });
                }
                op.candidates = cands;
                objects.push(op);
            }
        }
        Method::Improved => {
            let feet: Vec<Option<Vec<P2>>> = models
                .iter()
                .enumerate()
                .map(|(i, m)| {
                    let h = heights[i].0.unwrap_or(0.0);
                    let f = footprint::footprint(m, cam, h, polarity[i].bright())?;
                    // a dark object's region holds its cast shadow unless it was split off
                    let shadow_in = !polarity[i].bright() && !polarity[i].shadow_removed;
                    Ok(match (f, shadow_in) {
                        (Some(f), true) => {
                            let e = cam.centre_table;
                            Some(footprint::without_cast_shadow(
                                &f,
                                h,
                                cfg.light_pos_m,
                                [e.x, e.y, e.z],
                            )?)
                        }
                        (f, _) => f,
                    })
                })
                .collect::<opencv::Result<_>>()?;
            for (i, m) in models.iter().enumerate() {
                let mut op = object_summary(
                    i,
                    m,
                    cam,
                    feet[i].as_deref(),
                    heights[i],
                    &segs[i],
                    pairs_all[i].len(),
                );
                let others: Vec<Vec<P2>> = feet
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .filter_map(|(_, f)| f.clone())
                    .collect();
                match &feet[i] {
                    None => {
                        op.reason =
                            Some("the object's outline does not project onto the table".into())
                    }
                    Some(poly) => {
                        let (cands, considered) = improved_candidates(
                            params,
                            cam,
                            poly,
                            heights[i].0,
                            &others,
                            &pairs_all[i],
                            (w, h),
                        );
                        op.candidates_considered = considered;
                        // geometry must work; mass and friction are unknown, so a grasp that only
                        // fails the conservative torsion/lift check is still the best there is
                        op.planned = cands.first().is_some_and(|c| {
                            c.score
                                .predicted
                                .is_some_and(|p| p == Predicted::Success || p.is_physics_only())
                        });
                        if !op.planned {
                            op.reason = Some(match cands.first().and_then(|c| c.score.predicted) {
                                Some(p) => format!(
                                    "no grasp predicted to hold; best candidate predicts {p:?}"
                                ),
                                None => "no candidate grasp".into(),
                            });
                        }
                        op.candidates = cands;
                        op.candidates.truncate(cfg.top_k as usize);
                    }
                }
                objects.push(op);
            }
        }
    }
    timings.scoring_ms = model::ms(t2, Instant::now());

    // the selected grasp: best planned object
    let best = objects.iter().filter(|o| o.planned).max_by(|a, b| {
        a.candidates[0]
            .score
            .total
            .total_cmp(&b.candidates[0].score.total)
    });
    let (selected, reason, pose) = match best {
        Some(o) => {
            let c = &o.candidates[0];
            let z = match o.height_m {
                Some(hh) => (hh - 0.01).min(jaws.finger_length_m).max(0.005),
                None => 0.005,
            };
            let sel = Selected {
                object_index: o.index,
                x_m: c.x_m,
                y_m: c.y_m,
                z_m: z,
                yaw_rad: c.yaw_rad,
                opening_m: c.opening_m,
                overlap_m: c.overlap_m,
                source: c.source,
                score_total: c.score.total,
            };
            let pose = gripper_pose(cam, &sel);
            (Some(sel), None, Some(pose))
        }
        None => (
            None,
            Some(if objects.is_empty() {
                "no object found in the image".to_string()
            } else {
                "no object has a feasible grasp".to_string()
            }),
            None,
        ),
    };
    timings.total_ms = model::ms(t_start, Instant::now());
    let mu = jaws.friction_mu;
    Ok(GraspPlan {
        method: method.name(),
        image: ImageInfo {
            width: gray.cols(),
            height: gray.rows(),
        },
        objects,
        selected,
        reason,
        gripper_pose_base: pose,
        max_mass_kg: 2.0 * mu * jaws.force_n / 9.81,
        timings_ms: timings,
    })
}

/// A region of the whole-image comparison this many times the object's region means the object's
/// region was a fragment.
const FRAGMENT_RATIO: f64 = 2.0;

/// Below this solidity (area over convex-hull area) a region that swallowed another object's
/// centroid is two objects, not one object's fragments.
const MERGED_REGION_SOLIDITY: f64 = 0.8;
/// … when both thesis contours already were at least this share of it (a fragment is smaller).
const WHOLE_SHARE: f64 = 0.3;

/// Whether the image point q lies inside or on the contour.
fn contains_px(c: &opencv::core::Vector<opencv::core::Point>, q: [f64; 2]) -> opencv::Result<bool> {
    opencv::imgproc::point_polygon_test(
        c,
        opencv::core::Point2f::new(q[0] as f32, q[1] as f32),
        false,
    )
    .map(|d| d >= 0.0)
}

fn pixel_solidity(contour: &[opencv::core::Point]) -> f64 {
    let pts: Vec<P2> = contour.iter().map(|p| [p.x as f64, p.y as f64]).collect();
    geom::solidity(&pts)
}

/// Direction in the image from the object towards its cast shadow, when the light is calibrated.
fn shadow_dir(cam: &Camera, light: [f64; 3], m: &ObjectModel) -> Option<[f64; 2]> {
    if light[2] <= 0.0 {
        return None;
    }
    let p = cam.pixel_to_table(m.centroid_px[0], m.centroid_px[1], 0.0)?;
    let d = [p.x - light[0], p.y - light[1]];
    let l = d[0].hypot(d[1]);
    if l < 1e-6 {
        return None;
    }
    let q = Point3::new(p.x + 0.01 * d[0] / l, p.y + 0.01 * d[1] / l, 0.0);
    let (u0, v0) = cam.table_to_pixel(&Point3::new(p.x, p.y, 0.0))?;
    let (u1, v1) = cam.table_to_pixel(&q)?;
    let n = (u1 - u0).hypot(v1 - v0);
    (n > 1e-9).then(|| [(u1 - u0) / n, (v1 - v0) / n])
}

/// What the region refinement found out about an object's region.
#[derive(Debug, Clone, Copy, Default)]
struct Refined {
    /// `None`: the thesis contour stayed.
    polarity: Option<region::Polarity>,
    /// A dark object's cast shadow was split off its region.
    shadow_removed: bool,
}

impl Refined {
    /// The region is a bright object's top alone (no walls, no shadow).
    fn bright(&self) -> bool {
        self.polarity == Some(region::Polarity::Bright)
    }
}

/// The improved method's object regions (`vision::region`): the thesis contour of every object
/// is replaced by its region against the table, the cast shadow removed.
fn refine_regions(
    gray: &Mat,
    cam: &Camera,
    cfg: &GraspConfig,
    models: &mut Vec<ObjectModel>,
) -> opencv::Result<Vec<Refined>> {
    let light = cfg.light_pos_m;
    let thesis = models.clone();
    let mut pol = Vec::with_capacity(models.len());
    for m in models.iter_mut() {
        let rp = region::RegionParams {
            shadow_dir_px: shadow_dir(cam, light, m),
            ..Default::default()
        };
        match region::object_region(gray, m, &rp)? {
            Some(r) => {
                pol.push(Refined {
                    polarity: Some(r.polarity),
                    shadow_removed: r.shadow_removed,
                });
                region::apply(m, r.contour)?;
            }
            None => pol.push(Refined::default()),
        }
    }
    let mut before: Vec<f64> = thesis.iter().map(|m| m.area_px).collect();
    merge_fragments(models, &mut pol, &mut before, Some(&thesis))?;
    // a region far larger than the object's, around its centroid and no other's, in the whole-
    // image comparison with the table: the local step saw a fragment of a low-contrast object
    let regions = discover::deviating_regions(gray, models, &Default::default())?;
    let whole: Vec<opencv::core::Vector<opencv::core::Point>> = regions
        .into_iter()
        .map(|c| opencv::core::Vector::from_slice(&c))
        .collect();
    let centroids: Vec<[f64; 2]> = models.iter().map(|m| m.centroid_px).collect();
    for i in 0..models.len() {
        for c in &whole {
            if !contains_px(c, centroids[i])? {
                continue;
            }
            let area = opencv::imgproc::contour_area(c, false)?;
            let alone = centroids
                .iter()
                .enumerate()
                .all(|(j, q)| j == i || !contains_px(c, *q).unwrap_or(true));
            if alone && area >= FRAGMENT_RATIO * models[i].area_px {
                region::apply(&mut models[i], c.to_vec())?;
                pol[i] = Refined::default();
            }
            break;
        }
    }
    attach_smooth_tops(gray, cam, models, &mut pol)?;
    let first_discovered = models.len();
    // objects the threshold missed whole
    for mut m in discover::unmodelled_objects(gray, models, cfg, &Default::default())? {
        let rp = region::RegionParams {
            shadow_dir_px: shadow_dir(cam, light, &m),
            ..Default::default()
        };
        let area = m.area_px;
        before.push(area);
        match region::object_region(gray, &m, &rp)? {
            Some(r) => {
                let mut refined = m.clone();
                region::apply(&mut refined, r.contour)?;
                if refined.area_px >= 0.6 * area {
                    m = refined;
                    pol.push(Refined {
                        polarity: Some(r.polarity),
                        shadow_removed: r.shadow_removed,
                    });
                } else {
                    pol.push(Refined::default());
                }
            }
            None => pol.push(Refined::default()),
        }
        models.push(m);
    }
    drop_shadows_of_discovered(
        gray,
        cam,
        light,
        models,
        &mut pol,
        &mut before,
        first_discovered,
    )?;
    // a discovered object may hold thesis contours that were only its texture or print
    merge_fragments(models, &mut pol, &mut before, None)?;
    Ok(pol)
}

/// A smooth surface this close to an object's region belongs to it (pixels) …
const TOP_TOUCH_PX: i32 = 12;
/// … when it is at least this share of the region's area.
const MIN_TOP_SHARE: f64 = 0.5;

/// A dull object's top may differ from a textured table only by lacking its grain: the thesis
/// threshold and the region step then see the object's dark wall and shadow alone. A smooth
/// surface (`discover::smooth_surfaces`) that touches exactly one non-bright object's region, on
/// the side away from the camera's nadir (a higher face images further from it than the wall
/// below it), is that object's top: its region becomes the top, a top-only region like a bright
/// object's, which the stereo height projects without walls or shadow.
fn attach_smooth_tops(
    gray: &Mat,
    cam: &Camera,
    models: &mut [ObjectModel],
    pol: &mut [Refined],
) -> opencv::Result<()> {
    use opencv::core::{Point, Vector};
    use opencv::imgproc;
    if models.is_empty() {
        return Ok(());
    }
    let tops = discover::smooth_surfaces(gray, models, &Default::default())?;
    if tops.is_empty() {
        return Ok(());
    }
    let e = cam.centre_table;
    let Some(nadir) = cam.table_to_pixel(&Point3::new(e.x, e.y, 0.0)) else {
        return Ok(());
    };
    let (w, h) = (gray.cols(), gray.rows());
    let mut taken = vec![false; models.len()];
    for top in tops {
        // the top grown by the touching distance; a region touches it when its outline enters it
        let grown = region::morph_rect(
            &region::filled_mask(w, h, &top)?,
            imgproc::MORPH_DILATE,
            2 * TOP_TOUCH_PX + 1,
        )?;
        let mut touching = Vec::new();
        for (i, m) in models.iter().enumerate() {
            let mut hit = false;
            for p in &m.contour {
                if *grown.at_2d::<u8>(p.y, p.x)? != 0 {
                    hit = true;
                    break;
                }
            }
            if hit {
                touching.push(i);
            }
        }
        let [i] = touching[..] else {
            continue;
        };
        if taken[i] || pol[i].bright() {
            continue;
        }
        let cv = Vector::<Point>::from_slice(&top);
        let mo = imgproc::moments(&cv, false)?;
        if mo.m00 < MIN_TOP_SHARE * models[i].area_px {
            continue;
        }
        let tc = [mo.m10 / mo.m00, mo.m01 / mo.m00];
        let oc = models[i].centroid_px;
        let outward = (tc[0] - oc[0]) * (oc[0] - nadir.0) + (tc[1] - oc[1]) * (oc[1] - nadir.1);
        if outward <= 0.0 {
            continue;
        }
        region::apply(&mut models[i], top)?;
        pol[i] = Refined {
            polarity: Some(region::Polarity::Bright),
            shadow_removed: false,
        };
        taken[i] = true;
    }
    Ok(())
}

/// Height of the tallest object whose cast shadow a discovered object's neighbour may be.
const SHADOW_SEARCH_HEIGHT_M: f64 = 0.12;
/// Band around a discovered object's top in which its visible walls lie (pixels).
const WALL_BAND_PX: i32 = 7;
/// Share of a neighbour's pixels inside the sweep that makes it the shadow or wall.
const SHADOW_SHARE: f64 = 0.9;

/// A bright object the thesis threshold missed is found by `discover`, but its cast shadow and its
/// darker walls were thesis objects of their own, so they stood beside it as neighbours. A
/// non-bright thesis object that lies (at least [`SHADOW_SHARE`] of it) in the discovered
/// object's top swept away from the light by the shadow of a [`SHADOW_SEARCH_HEIGHT_M`] object,
/// or in a [`WALL_BAND_PX`] band around it, and is smaller than it, is that shadow or wall.
fn drop_shadows_of_discovered(
    gray: &Mat,
    cam: &Camera,
    light: [f64; 3],
    models: &mut Vec<ObjectModel>,
    pol: &mut Vec<Refined>,
    before: &mut Vec<f64>,
    first_discovered: usize,
) -> opencv::Result<()> {
    use opencv::core::{self, Point, Scalar};
    use opencv::imgproc;
    if first_discovered >= models.len() || light[2] <= SHADOW_SEARCH_HEIGHT_M {
        return Ok(());
    }
    let (w, h) = (gray.cols(), gray.rows());
    let mut drop = vec![false; models.len()];
    for d in first_discovered..models.len() {
        if !pol[d].bright() {
            continue;
        }
        let Some(c) = cam.pixel_to_table(models[d].centroid_px[0], models[d].centroid_px[1], 0.0)
        else {
            continue;
        };
        let k = SHADOW_SEARCH_HEIGHT_M / (light[2] - SHADOW_SEARCH_HEIGHT_M);
        let tip = Point3::new(c.x + (c.x - light[0]) * k, c.y + (c.y - light[1]) * k, 0.0);
        let (Some((u0, v0)), Some((u1, v1))) = (
            cam.table_to_pixel(&Point3::new(c.x, c.y, 0.0)),
            cam.table_to_pixel(&tip),
        ) else {
            continue;
        };
        let len = (u1 - u0).hypot(v1 - v0);
        let steps = (len / 2.0).ceil().max(1.0) as i32;
        let mut sweep = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0))?;
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (dx, dy) = (
                ((u1 - u0) * t).round() as i32,
                ((v1 - v0) * t).round() as i32,
            );
            region::fill_contour(&mut sweep, &models[d].contour, Point::new(dx, dy))?;
        }
        let sweep = region::morph_rect(&sweep, imgproc::MORPH_DILATE, 2 * WALL_BAND_PX + 1)?;
        for k in 0..first_discovered {
            if drop[k] || pol[k].bright() || models[k].area_px >= models[d].area_px {
                continue;
            }
            let mk = region::filled_mask(w, h, &models[k].contour)?;
            let total = core::count_non_zero(&mk)?;
            let mut inside = Mat::default();
            core::bitwise_and(&mk, &sweep, &mut inside, &core::no_array())?;
            if total > 0 && core::count_non_zero(&inside)? as f64 >= SHADOW_SHARE * total as f64 {
                drop[k] = true;
            }
        }
    }
    let keep: Vec<bool> = drop.iter().map(|d| !d).collect();
    retain_where(models, &keep);
    retain_where(pol, &keep);
    retain_where(before, &keep);
    Ok(())
}

/// Keeps the elements whose flag in `keep` is set (the parallel per-object vectors).
fn retain_where<T>(v: &mut Vec<T>, keep: &[bool]) {
    let mut it = keep.iter();
    v.retain(|_| *it.next().unwrap_or(&true));
}

/// Fragments of one object (several thesis contours) grow into the same region: of regions that
/// contain each other's centroid the largest stays. `before[i]` is object i's area before its
/// region replaced its contour: when both were already whole objects and the region is not
/// compact, the region has grown over two objects side by side and both keep their contours
/// (`revert`, with `thesis`).
fn merge_fragments(
    models: &mut Vec<ObjectModel>,
    pol: &mut Vec<Refined>,
    before: &mut Vec<f64>,
    thesis: Option<&[ObjectModel]>,
) -> opencv::Result<()> {
    let n = models.len();
    let mut keep = vec![true; n];
    let mut revert = vec![false; n];
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| models[b].area_px.total_cmp(&models[a].area_px));
    for (k, &i) in order.iter().enumerate() {
        if !keep[i] {
            continue;
        }
        let ci = opencv::core::Vector::<opencv::core::Point>::from_slice(&models[i].contour);
        for &j in &order[k + 1..] {
            if !keep[j] {
                continue;
            }
            if contains_px(&ci, models[j].centroid_px)? {
                let region_area = models[i].area_px;
                let both_whole = before[i] >= WHOLE_SHARE * region_area
                    && before[j] >= WHOLE_SHARE * region_area;
                if !both_whole || pixel_solidity(&models[i].contour) >= MERGED_REGION_SOLIDITY {
                    keep[j] = false;
                } else {
                    revert[i] = true;
                    revert[j] = true;
                }
            }
        }
    }
    if let Some(thesis) = thesis {
        for i in 0..n {
            if revert[i] {
                models[i] = thesis[i].clone();
                pol[i] = Refined::default();
            }
        }
    }
    retain_where(models, &keep);
    retain_where(pol, &keep);
    retain_where(before, &keep);
    Ok(())
}

fn object_summary(
    i: usize,
    m: &ObjectModel,
    cam: &Camera,
    foot: Option<&[P2]>,
    height: (Option<f64>, &'static str),
    segs: &[Segment],
    n_pairs: usize,
) -> ObjectPlan {
    let z = height.0.unwrap_or(0.0);
    let proj = |p: P2| cam.pixel_to_table(p[0], p[1], z).map(|q| [q.x, q.y]);
    let corners = m.box_corners_px;
    let box_table = (|| {
        Some([
            proj(corners[0])?,
            proj(corners[1])?,
            proj(corners[2])?,
            proj(corners[3])?,
        ])
    })();
    ObjectPlan {
        index: i,
        contour_points: m.contour.len(),
        area_px: m.area_px,
        touches_border: m.touches_border,
        centroid_px: m.centroid_px,
        centroid_table_m: match foot {
            Some(f) => Some(geom::centroid(f)),
            None => proj(m.centroid_px),
        },
        min_area_box_px: BoxPx {
            center: [m.min_rect.center.x as f64, m.min_rect.center.y as f64],
            size: [m.min_rect.size.width as f64, m.min_rect.size.height as f64],
            angle_deg: m.min_rect.angle as f64,
            corners,
        },
        min_area_box_table_m: box_table,
        height_m: height.0,
        height_source: height.1,
        footprint_table_m: foot.map(|f| f.to_vec()),
        segments_px: segs.iter().map(|s| s.as_array()).collect(),
        pairs_considered: n_pairs,
        candidates_considered: 0,
        candidates: Vec::new(),
        planned: false,
        reason: None,
    }
}

fn pair_candidate(
    p: &Pair,
    source: &'static str,
    centre: P2,
    jaws: &Jaws,
    total: f64,
) -> Candidate {
    Candidate {
        source,
        segments_px: Some([p.a.as_array(), p.b.as_array()]),
        common_px: Some(p.common_px),
        midpoint_px: p.midpoint_px,
        x_m: centre[0],
        y_m: centre[1],
        yaw_rad: p.yaw_rad,
        // the thesis opens the jaws fully before the descent
        opening_m: jaws.max_opening_m,
        overlap_m: p.overlap_m,
        distance_m: p.distance_m,
        score: Score {
            total,
            predicted: None,
            eval: None,
            robust_pass: None,
            torsion_hold: None,
            interior_frac: None,
            centroid_offset_m: None,
        },
    }
}

/// Share of sample points between the two edges of a pair that lie inside the footprint.
fn interior_fraction(p: &Pair, poly: &[P2]) -> f64 {
    let mut n = 0;
    let mut inside = 0;
    for k in 0..5 {
        let f = (k as f64 + 0.5) / 5.0;
        let a = geom::add(
            p.a_table[0],
            geom::scale(geom::sub(p.a_table[1], p.a_table[0]), f),
        );
        let b = geom::add(
            p.b_table[0],
            geom::scale(geom::sub(p.b_table[1], p.b_table[0]), f),
        );
        for j in 1..8 {
            let g = j as f64 / 8.0;
            let q = geom::add(a, geom::scale(geom::sub(b, a), g));
            n += 1;
            if geom::contains(poly, q) {
                inside += 1;
            }
        }
    }
    inside as f64 / n as f64
}

struct Raw {
    source: &'static str,
    pair: Option<usize>,
    centre: P2,
    yaw: f64,
    interior: Option<f64>,
}

#[allow(clippy::too_many_arguments)]
fn improved_candidates(
    params: &Params,
    cam: &Camera,
    poly: &[P2],
    height: Option<f64>,
    others: &[Vec<P2>],
    pairs: &[Pair],
    (w, h): (f64, f64),
) -> (Vec<Candidate>, usize) {
    let cfg = &params.grasp;
    let jaws = &params.jaws;
    let com = geom::centroid(poly);
    let mut raws: Vec<Raw> = Vec::new();
    // 1. Hough pairs that bound the object's interior, at their midpoint and nearest the centroid
    for (k, p) in pairs.iter().enumerate() {
        if p.distance_m <= cfg.min_pair_distance_m || p.distance_m >= jaws.max_opening_m {
            continue;
        }
        let inter = interior_fraction(p, poly);
        if inter < 0.9 {
            continue;
        }
        raws.push(Raw {
            source: "hough_pair",
            pair: Some(k),
            centre: p.mid_table,
            yaw: p.yaw_rad,
            interior: Some(inter),
        });
        let e = geom::sub(p.common_table[1], p.common_table[0]);
        let l = geom::norm(e);
        let eu = geom::scale(e, 1.0 / l);
        let half = jaws.pad_width_m / 2.0;
        if l > 2.0 * half {
            let t = geom::dot(geom::sub(com, p.common_table[0]), eu).clamp(half, l - half);
            let c = geom::add(p.common_table[0], geom::scale(eu, t));
            if geom::dist(c, p.mid_table) > 0.002 {
                raws.push(Raw {
                    source: "hough_pair_at_centroid",
                    pair: Some(k),
                    centre: c,
                    yaw: p.yaw_rad,
                    interior: Some(inter),
                });
            }
        }
    }
    // 2. antipodal pairs from contour normals (Dex-Net style sampler on the footprint)
    antipodal(poly, jaws.friction_mu, &mut raws);
    // 3. axes through the centroid
    for k in 0..30 {
        raws.push(Raw {
            source: "centroid_axis",
            pair: None,
            centre: com,
            yaw: geom::wrap_axis(k as f64 * std::f64::consts::PI / 30.0),
            interior: None,
        });
    }
    let considered = raws.len();
    let margin = cfg.border_margin_px;
    let in_view = move |p: P2, z: f64| match cam.table_to_pixel(&Point3::new(p[0], p[1], z)) {
        Some((u, v)) => {
            u >= margin && v >= margin && u <= w - 1.0 - margin && v <= h - 1.0 - margin
        }
        None => false,
    };
    let scene = quality::Scene {
        poly,
        com,
        height_m: height,
        others,
        in_view: &in_view,
    };
    let mass_kg = assumed_mass(cfg, poly, height);
    let phys = Physics {
        mass_kg,
        mu: jaws.friction_mu,
        com_uncertainty_m: cfg.com_uncertainty_m,
        contact_tolerance_m: cfg.contact_tolerance_m,
    };
    // without a height the positions are less certain: widen the tolerance
    let widen = if height.is_some() { 1.0 } else { 1.5 };
    let sp = cfg.sigma_position_m * widen;
    let sy = cfg.sigma_yaw_rad * widen;
    let mut out: Vec<Candidate> = raws
        .iter()
        .map(|r| {
            let mut jw = *jaws;
            let mut e = quality::evaluate(&scene, &jw, &phys, r.centre, r.yaw, None);
            // an estimated extent just over the limit may be the outline's error (a wall pixel,
            // a hair of shadow): such a grasp is checked with the clearance cut by that error and
            // ranks below every grasp that fits, above those predicted to pivot
            let mut tight = false;
            if e.outcome == Predicted::TooWide
                && e.extent_m <= jaws.max_opening_m - jaws.clearance_m + WIDTH_TOLERANCE_M
            {
                jw.clearance_m = (jaws.clearance_m - WIDTH_TOLERANCE_M).max(0.0);
                let relaxed = quality::evaluate(&scene, &jw, &phys, r.centre, r.yaw, None);
                if relaxed.outcome == Predicted::Success {
                    e = relaxed;
                    tight = true;
                }
            }
            let jaws = &jw;
            if e.outcome == Predicted::Success {
                // open as wide as the neighbours allow: tolerates positioning error
                let min_open = e.opening_m;
                let mut o = jaws.max_opening_m;
                while o > min_open + 1e-9 {
                    let w = quality::evaluate(&scene, jaws, &phys, e.centre, r.yaw, Some(o));
                    if w.outcome == Predicted::Success {
                        e.opening_m = o;
                        break;
                    }
                    o -= 0.005;
                }
            }
            let mut robust = None;
            let mut torsion = None;
            let total = if e.outcome == Predicted::Success {
                let a = geom::unit(r.yaw);
                let b = [-a[1], a[0]];
                let perturb = [
                    (geom::scale(a, sp), 0.0),
                    (geom::scale(a, -sp), 0.0),
                    (geom::scale(b, sp), 0.0),
                    (geom::scale(b, -sp), 0.0),
                    ([0.0, 0.0], sy),
                    ([0.0, 0.0], -sy),
                    (geom::scale(geom::add(a, b), sp), sy),
                    (geom::scale(geom::sub(b, a), sp), -sy),
                ];
                let ok = perturb
                    .iter()
                    .filter(|(d, dy)| {
                        let c = geom::add(e.centre, *d);
                        let o = Some(e.opening_m);
                        match quality::evaluate(&scene, jaws, &phys, c, r.yaw + dy, o).outcome {
                            Predicted::Success => true,
                            // as the judge does: the squeeze turns the object back into the
                            // jaws' stable orientation, the nominal one's
                            Predicted::SlipYaw if *dy != 0.0 => {
                                quality::evaluate(&scene, jaws, &phys, c, r.yaw, o).outcome
                                    == Predicted::Success
                            }
                            _ => false,
                        }
                    })
                    .count();
                let frac = ok as f64 / perturb.len() as f64;
                robust = Some(frac);
                let held = torsion_hold_share(&e, jaws, &phys);
                torsion = Some(held);
                let fits = 1.0 + 2.0 * frac * held + 0.1 * e.torsion_margin.tanh();
                if tight {
                    TIGHT_BASE + 0.25 * (fits - 1.0)
                } else {
                    fits
                }
            } else if e.outcome.is_physics_only() {
                -1.0 + 0.5 * e.torsion_margin.tanh()
            } else {
                -3.0
            };
            let pair = r.pair.map(|k| &pairs[k]);
            let centre = e.centre;
            let mid_px = cam
                .table_to_pixel(&Point3::new(centre[0], centre[1], height.unwrap_or(0.0)))
                .map(|(u, v)| [u, v])
                .unwrap_or([f64::NAN, f64::NAN]);
            Candidate {
                source: r.source,
                segments_px: pair.map(|p| [p.a.as_array(), p.b.as_array()]),
                common_px: pair.map(|p| p.common_px),
                midpoint_px: mid_px,
                x_m: centre[0],
                y_m: centre[1],
                yaw_rad: geom::wrap_axis(r.yaw),
                opening_m: if e.opening_m > 0.0 {
                    e.opening_m
                } else {
                    jaws.max_opening_m
                },
                overlap_m: pair.map(|p| p.overlap_m).unwrap_or(e.contact_length_m),
                distance_m: e.extent_m,
                score: Score {
                    total,
                    predicted: Some(e.outcome),
                    eval: Some(e),
                    robust_pass: robust,
                    torsion_hold: torsion,
                    interior_frac: r.interior,
                    centroid_offset_m: Some(geom::dist(centre, com)),
                },
            }
        })
        .collect();
    out.sort_by(|a, b| {
        b.score.total.total_cmp(&a.score.total).then(
            a.score
                .centroid_offset_m
                .unwrap_or(0.0)
                .total_cmp(&b.score.centroid_offset_m.unwrap_or(0.0)),
        )
    });
    (out, considered)
}

/// How much an estimated extent may exceed the jaws' limit and still be tried (m) …
const WIDTH_TOLERANCE_M: f64 = 0.002;
/// … ranked from here (below every grasp that fits, ≥ 1; above those that pivot, ≤ −0.5).
const TIGHT_BASE: f64 = -0.45;

/// The mass the torsion checks assume: footprint area × height × the conservative density, at
/// most the conservative mass (which is all there is without a height).
fn assumed_mass(cfg: &GraspConfig, poly: &[P2], height: Option<f64>) -> f64 {
    match height {
        Some(h) if cfg.conservative_density_kg_m3 > 0.0 => {
            (geom::signed_area(poly).abs() * h.max(0.0) * cfg.conservative_density_kg_m3)
                .clamp(MIN_ASSUMED_MASS_KG, cfg.conservative_mass_kg)
        }
        _ => cfg.conservative_mass_kg,
    }
}

/// Lightest mass assumed (a thin sheet's estimated height may be near zero).
const MIN_ASSUMED_MASS_KG: f64 = 0.02;

/// Share of the cases in which the grip holds the lift torque (soft-finger limit, grasp-judge.md
/// §5.1 step 7): μ over the judge's range (0.25–0.5), the contact a line or, when the jaw is
/// turned by more than the edge tolerance (about half the time under 2° of yaw error), a vertex
/// of pad radius, and the centre of mass anywhere within its uncertainty of the estimated distance
/// from the contact line. A grasp far from the centroid of a heavy object holds in few of
/// them; the additive torsion margin alone let the positioning-error share outweigh it.
fn torsion_hold_share(e: &Eval, jaws: &Jaws, phys: &Physics) -> f64 {
    let w = phys.mass_kg * 9.81;
    let u = phys.com_uncertainty_m;
    // `com_distance_m` holds one uncertainty already (quality::evaluate's conservative distance)
    let d0 = (e.com_distance_m - u).max(0.0);
    let mut held = 0.0;
    let mut total = 0.0;
    for mu in [0.25, 0.3125, 0.375, 0.4375, 0.5] {
        for (r, weight) in [(e.r_eff_m, 0.55), (jaws.pad_radius_m, 0.45)] {
            for d in [-u, -0.5 * u, 0.0, 0.5 * u, u].map(|t| (d0 + t).abs()) {
                let n_req = w / (2.0 * mu) * (1.0 + (d / r.max(1e-4)).powi(2)).sqrt();
                total += weight;
                if n_req <= jaws.force_n {
                    held += weight;
                }
            }
        }
    }
    held / total
}

/// Antipodal contact pairs from the footprint's edge normals: from points spaced along the
/// outline, a ray into the object along the inward normal; the exit point's normal must be inside
/// the friction cone of the ray.
fn antipodal(poly: &[P2], mu: f64, out: &mut Vec<Raw>) {
    let n = poly.len();
    if n < 3 {
        return;
    }
    let perim: f64 = (0..n).map(|i| geom::dist(poly[i], poly[(i + 1) % n])).sum();
    let step = (perim / 120.0).max(0.002);
    let cos_cone = mu.atan().cos();
    let normal = |i: usize| {
        let d = geom::sub(poly[(i + 1) % n], poly[i]);
        let l = geom::norm(d).max(1e-12);
        [d[1] / l, -d[0] / l] // outward for CCW
    };
    let mut acc = 0.0;
    for i in 0..n {
        let p0 = poly[i];
        let p1 = poly[(i + 1) % n];
        let el = geom::dist(p0, p1);
        let nrm = normal(i);
        // smoothed normal over the neighbouring edges, weighted by length
        let prev = (i + n - 1) % n;
        let next = (i + 1) % n;
        let wsum = |k: usize| geom::scale(normal(k), geom::dist(poly[k], poly[(k + 1) % n]));
        let sm = geom::add(
            geom::add(wsum(prev), wsum(next)),
            geom::scale(nrm, 2.0 * el),
        );
        let sm = geom::scale(sm, 1.0 / geom::norm(sm).max(1e-12));
        let mut s = step - acc;
        while s < el {
            let p = geom::add(p0, geom::scale(geom::sub(p1, p0), s / el));
            if let Some((q, nq)) = ray_exit(poly, i, p, geom::scale(sm, -1.0), &normal) {
                let d = geom::sub(q, p);
                let l = geom::norm(d);
                if l > 0.002 && geom::dot(d, nq) / l >= cos_cone {
                    let a = geom::scale(d, 1.0 / l);
                    out.push(Raw {
                        source: "antipodal",
                        pair: None,
                        centre: geom::scale(geom::add(p, q), 0.5),
                        yaw: a[1].atan2(a[0]),
                        interior: None,
                    });
                }
            }
            s += step;
        }
        acc = el - (s - step);
    }
}

/// The farthest crossing of the ray p + t·d (t > 0) with the polygon boundary is where the jaw
/// would touch from the other side; returns it and its edge's outward normal.
fn ray_exit(
    poly: &[P2],
    own: usize,
    p: P2,
    d: P2,
    normal: &dyn Fn(usize) -> P2,
) -> Option<(P2, P2)> {
    let n = poly.len();
    let mut best: Option<(f64, usize)> = None;
    for j in 0..n {
        if j == own {
            continue;
        }
        let a = poly[j];
        let b = poly[(j + 1) % n];
        let e = geom::sub(b, a);
        let den = geom::cross(d, e);
        if den.abs() < 1e-15 {
            continue;
        }
        let ap = geom::sub(a, p);
        let t = geom::cross(ap, e) / den;
        let u = geom::cross(ap, d) / den;
        if t > 1e-4 && (0.0..=1.0).contains(&u) && best.is_none_or(|(bt, _)| t > bt) {
            best = Some((t, j));
        }
    }
    best.map(|(t, j)| (geom::add(p, geom::scale(d, t)), normal(j)))
}

/// Gripper pose in the base frame: tool z = approach (table −z), tool y = closing direction.
pub fn gripper_pose(cam: &Camera, s: &Selected) -> GripperPose {
    let y = Vector3::new(s.yaw_rad.cos(), s.yaw_rad.sin(), 0.0);
    let z = Vector3::new(0.0, 0.0, -1.0);
    let x = y.cross(&z);
    let r_table_tool = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    let t_table_tool = nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::new(s.x_m, s.y_m, s.z_m),
        UnitQuaternion::from_rotation_matrix(&r_table_tool),
    );
    let t = cam.t_base_table * t_table_tool;
    let q = t.rotation;
    let v = t.translation.vector;
    GripperPose {
        position_m: [v.x, v.y, v.z],
        quaternion_xyzw: [q.i, q.j, q.k, q.w],
        t_base_tool: crate::vision::camera::CameraJson::matrix_of(&t),
    }
}

#[cfg(test)]
mod torsion_tests {
    use super::*;

    fn eval_at(com_distance_m: f64, r_eff_m: f64) -> Eval {
        Eval {
            outcome: Predicted::Success,
            extent_m: 0.06,
            opening_m: 0.069,
            contact_length_m: 0.02,
            r_eff_m,
            antipodal_deg: 0.0,
            com_distance_m,
            n_required_n: 0.0,
            torsion_margin: 1.0,
            centre: [0.0, 0.0],
        }
    }

    #[test]
    fn a_heavy_object_held_far_from_its_centroid_holds_in_fewer_cases() {
        let jaws = Jaws::default();
        let heavy = Physics {
            mass_kg: 0.3,
            mu: 0.25,
            com_uncertainty_m: 0.005,
            contact_tolerance_m: 0.0009,
        };
        let near = torsion_hold_share(&eval_at(0.005, 0.02), &jaws, &heavy);
        let far = torsion_hold_share(&eval_at(0.045, 0.02), &jaws, &heavy);
        assert!(near > far + 0.2, "near {near} far {far}");
        // a light one holds wherever the contact is a line, and near the centre at a vertex too
        let light = Physics {
            mass_kg: 0.02,
            ..heavy
        };
        assert!(torsion_hold_share(&eval_at(0.005, 0.02), &jaws, &light) > 0.99);
        assert!(torsion_hold_share(&eval_at(0.045, 0.02), &jaws, &light) >= 0.55);
    }

    #[test]
    fn the_assumed_mass_follows_the_volume_up_to_the_conservative_mass() {
        let cfg = GraspConfig {
            conservative_mass_kg: 0.3,
            conservative_density_kg_m3: 2500.0,
            ..GraspConfig::default()
        };
        let pen = geom::rect([0.0, 0.0], [1.0, 0.0], 0.07, 0.0055); // 140 × 11 mm
        let m = assumed_mass(&cfg, &pen, Some(0.011));
        assert!((m - 0.0423).abs() < 0.001, "{m}");
        let brick = geom::rect([0.0, 0.0], [1.0, 0.0], 0.065, 0.031);
        assert_eq!(assumed_mass(&cfg, &brick, Some(0.085)), 0.3);
        assert_eq!(assumed_mass(&cfg, &pen, None), 0.3);
    }
}
