//! The per-object record the planning pipeline fills in, stage by stage (`segment` → `refine` →
//! `model` → `candidates` → `quality` → `select`): one record per object instead of parallel
//! per-object vectors.

use super::geom::P2;
use super::segments::{Pair, Segment};
use crate::vision::model::ObjectModel;
use crate::vision::region;

/// What the region refinement found out about an object's region.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Refined {
    /// `None`: the thesis contour stayed.
    pub polarity: Option<region::Polarity>,
    /// A dark object's cast shadow was split off its region.
    pub shadow_removed: bool,
}

impl Refined {
    /// The region is a bright object's top alone (no walls, no shadow).
    pub fn bright(&self) -> bool {
        self.polarity == Some(region::Polarity::Bright)
    }
}

/// The object's height and where it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Height {
    pub m: Option<f64>,
    /// `stereo`, `prior` or `none` (projected at the table plane).
    pub source: &'static str,
}

impl Default for Height {
    fn default() -> Self {
        Height {
            m: None,
            source: "none",
        }
    }
}

/// One object through the pipeline.
#[derive(Debug, Clone)]
pub struct ObjectRecord {
    /// The image outline (`segment`: the thesis contour; `refine`: the region against the table).
    pub model: ObjectModel,
    /// `refine`'s findings.
    pub refined: Refined,
    /// The object's area (px²) before `refine` replaced its contour with a region.
    pub area_before_px: f64,
    /// `model`: height …
    pub height: Height,
    /// … and the footprint on the table (counter-clockwise, metres); `None` when the outline
    /// does not project onto the table.
    pub footprint: Option<Vec<P2>>,
    /// `candidates`: the Hough segments (image border segments dropped) and their parallel pairs.
    pub segments: Vec<Segment>,
    pub pairs: Vec<Pair>,
}

impl ObjectRecord {
    /// A record for a freshly modelled object.
    pub fn new(model: ObjectModel) -> Self {
        let area = model.area_px;
        ObjectRecord {
            model,
            refined: Refined::default(),
            area_before_px: area,
            height: Height::default(),
            footprint: None,
            segments: Vec::new(),
            pairs: Vec::new(),
        }
    }
}
