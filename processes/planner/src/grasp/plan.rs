//! The grasp plan of one frame (or two): object models, ranked candidates with every score
//! component, the selected grasp, its gripper pose in the base frame, and per-stage timings.
//!
//! [`plan`] runs a pipeline of stages, each its own module with typed inputs and outputs, over
//! one record per object ([`ObjectRecord`]):
//!
//! | stage | module | thesis | improved |
//! |---|---|---|---|
//! | segment | `vision::model` | threshold, CLOSE, contours, boxes | same |
//! | refine | [`super::refine`] | — | regions against the table, fragments merged, missed objects found |
//! | model | [`super::model`] | — | heights from the second frame, footprints without walls and cast shadow |
//! | candidates | [`super::candidates`] | Hough pairs within the opening, overlap > jaw | interior Hough pairs, antipodal pairs, centroid axes |
//! | quality | [`super::quality`] | the projected overlap | the physics on the estimated footprint under ±σ |
//! | select | [`super::select`] | best object's best candidate | same |

use super::candidates;
use super::geom::P2;
use super::object::ObjectRecord;
use super::quality::{self, Eval, Jaws, Predicted};
use crate::vision::camera::Camera;
use crate::vision::model::{self, ModelTimings};
use opencv::core::Mat;
use opencv::prelude::*;
use rt_config::GraspConfig;
use serde::Serialize;
use std::time::Instant;

pub use super::select::gripper_pose;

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
    /// Improved method: the predicted probability that the grasp holds
    /// ([`quality::predicted_p_success`]); `null` for thesis, which predicts none.
    pub p_success: Option<f64>,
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
    /// The selected candidate's predicted p_success (`null` for thesis).
    pub p_success: Option<f64>,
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

    // segment
    let mut mt = ModelTimings::default();
    let mut recs: Vec<ObjectRecord> = model::model_objects(gray, cfg, &mut mt)?
        .into_iter()
        .map(ObjectRecord::new)
        .collect();
    // refine
    if method == Method::Improved {
        super::refine::refine(gray, cam, cfg, &mut recs)?;
    }
    let mut timings = Timings {
        threshold_ms: mt.threshold_ms,
        close_ms: mt.close_ms,
        contours_ms: mt.contours_ms,
        boxes_ms: mt.boxes_ms,
        ..Default::default()
    };

    // model (heights; the footprints follow the pairs below)
    let th = Instant::now();
    if method == Method::Improved {
        super::model::heights(cfg, cam, &mut recs, f2)?;
    }
    timings.height_ms = model::ms(th, Instant::now());

    // candidates: Hough segments and pairs
    let t0 = Instant::now();
    candidates::segments(cfg, &mut recs, (w, h))?;
    let t1 = Instant::now();
    timings.hough_ms = model::ms(t0, t1);
    candidates::pairs(cfg, cam, &mut recs);
    let t2 = Instant::now();
    timings.pairing_ms = model::ms(t1, t2);

    // candidates per method, quality
    let mut objects: Vec<ObjectPlan> = Vec::with_capacity(recs.len());
    match method {
        Method::Thesis => {
            for (i, r) in recs.iter().enumerate() {
                let mut op = object_summary(i, r, cam);
                let (cands, considered, reason) = candidates::thesis(r, cfg, jaws);
                op.candidates_considered = considered;
                op.planned = !cands.is_empty();
                op.reason = reason;
                op.candidates = cands;
                objects.push(op);
            }
        }
        Method::Improved => {
            super::model::footprints(cfg, cam, &mut recs)?;
            for (i, r) in recs.iter().enumerate() {
                let mut op = object_summary(i, r, cam);
                let others: Vec<Vec<P2>> = recs
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .filter_map(|(_, o)| o.footprint.clone())
                    .collect();
                match &r.footprint {
                    None => {
                        op.reason =
                            Some("the object's outline does not project onto the table".into())
                    }
                    Some(poly) => {
                        let com = super::geom::centroid(poly);
                        let raws = candidates::improved(poly, com, &r.pairs, cfg, jaws);
                        op.candidates_considered = raws.len();
                        let cands = quality::rank(
                            params,
                            cam,
                            poly,
                            com,
                            r.height.m,
                            &others,
                            &r.pairs,
                            &raws,
                            (w, h),
                        );
                        // geometry must work; mass and friction are unknown, so a grasp that only
                        // fails the conservative torsion/lift check is still the best there is
                        let best = cands.first();
                        let geometry_ok = best.is_some_and(|c| {
                            c.score
                                .predicted
                                .is_some_and(|p| p == Predicted::Success || p.is_physics_only())
                        });
                        let p_best = best.and_then(|c| c.p_success).unwrap_or(0.0);
                        op.planned = geometry_ok && p_best >= cfg.min_p_success;
                        if !op.planned {
                            op.reason = Some(match best.and_then(|c| c.score.predicted) {
                                Some(p) if geometry_ok => format!(
                                    "the best grasp's predicted p_success {p_best:.2} is below \
                                     [grasp] min_p_success {:.2} (it predicts {p:?})",
                                    cfg.min_p_success
                                ),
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

    // select
    let (selected, reason, pose) = super::select::select(&objects, cam, jaws);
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

/// The report of one object before its candidates: its outline, box, height, footprint and
/// segments.
fn object_summary(i: usize, r: &ObjectRecord, cam: &Camera) -> ObjectPlan {
    let m = &r.model;
    let foot = r.footprint.as_deref();
    let z = r.height.m.unwrap_or(0.0);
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
            Some(f) => Some(super::geom::centroid(f)),
            None => proj(m.centroid_px),
        },
        min_area_box_px: BoxPx {
            center: [m.min_rect.center.x as f64, m.min_rect.center.y as f64],
            size: [m.min_rect.size.width as f64, m.min_rect.size.height as f64],
            angle_deg: m.min_rect.angle as f64,
            corners,
        },
        min_area_box_table_m: box_table,
        height_m: r.height.m,
        height_source: r.height.source,
        footprint_table_m: foot.map(|f| f.to_vec()),
        segments_px: r.segments.iter().map(|s| s.as_array()).collect(),
        pairs_considered: r.pairs.len(),
        candidates_considered: 0,
        candidates: Vec::new(),
        planned: false,
        reason: None,
    }
}
