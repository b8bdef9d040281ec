//! Stage `model` (improved method): each object's height (`footprint::stereo_heights` from the
//! second frame, else the configured prior) and its footprint on the table at that height, the
//! visible walls removed and a dark object's cast shadow cut off with the calibrated light
//! (`footprint::without_cast_shadow`).

use super::footprint;
use super::object::{Height, ObjectRecord};
use super::plan::Frame;
use crate::vision::camera::Camera;
use crate::vision::model::{self, ModelTimings, ObjectModel};
use rt_config::GraspConfig;

/// Heights of every record from the second frame `f2` (modelled and refined like the first),
/// else the configured prior.
pub fn heights(
    cfg: &GraspConfig,
    cam: &Camera,
    recs: &mut [ObjectRecord],
    f2: Option<Frame<'_>>,
) -> opencv::Result<()> {
    let stereo = match f2 {
        Some(f2) => {
            let mut mt2 = ModelTimings::default();
            let mut recs2: Vec<ObjectRecord> = model::model_objects(f2.gray, cfg, &mut mt2)?
                .into_iter()
                .map(ObjectRecord::new)
                .collect();
            super::refine::refine(f2.gray, f2.camera, cfg, &mut recs2)?;
            let m2: Vec<&ObjectModel> = recs2.iter().map(|r| &r.model).collect();
            let m1: Vec<&ObjectModel> = recs.iter().map(|r| &r.model).collect();
            // a bright object's region is its top alone; any other silhouette holds walls
            let prism: Vec<bool> = recs.iter().map(|r| !r.refined.bright()).collect();
            footprint::stereo_heights(&m1, cam, &m2, f2.camera, &prism)?
        }
        None => vec![None; recs.len()],
    };
    for (r, s) in recs.iter_mut().zip(stereo) {
        r.height = match s {
            Some(hh) => Height {
                m: Some(hh),
                source: "stereo",
            },
            None if cfg.prior_height_m > 0.0 => Height {
                m: Some(cfg.prior_height_m),
                source: "prior",
            },
            None => Height::default(),
        };
    }
    Ok(())
}

/// The footprint of every record on the table at its height.
pub fn footprints(
    cfg: &GraspConfig,
    cam: &Camera,
    recs: &mut [ObjectRecord],
) -> opencv::Result<()> {
    for r in recs.iter_mut() {
        let h = r.height.m.unwrap_or(0.0);
        let bright = r.refined.bright();
        let f = footprint::footprint(&r.model, cam, h, bright)?;
        // a dark object's region holds its cast shadow unless it was split off
        let shadow_in = !bright && !r.refined.shadow_removed;
        r.footprint = match (f, shadow_in) {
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
        };
    }
    Ok(())
}
