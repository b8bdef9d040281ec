//! `planner/grasp`: supervisor → planner request–response for the object models and grasp plan of
//! one frame (or two, for object heights from parallax) (DESIGN.md §4, issue 4 §4).
//!
//! The planner keeps the last few `camera/frame` frames by sequence number; a request names one or
//! two of them (or "latest") and the method. A frame the planner no longer holds gets a
//! [`GraspStatus::FrameGone`] reply, never a hang. "No grasp" is a normal answer
//! ([`GraspStatus::NoGrasp`] with a reason). Everything is fixed-size and `#[repr(C)]`.

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::request_response::PortFactory;

use crate::ipc::{IpcError, retry_open, service_name};

/// Service name.
pub const PLANNER_GRASP: &str = "planner/grasp";
/// Most objects a response describes (the largest first).
pub const GRASP_MAX_OBJECTS: usize = 16;
/// Ranked candidates per object in a response.
pub const GRASP_MAX_CANDIDATES: usize = 4;
/// Bytes of the NUL-padded reason text.
pub const GRASP_REASON_BYTES: usize = 160;

/// Request flag: plan the newest frame the planner holds (`frame_seq` is ignored).
pub const GRASP_FLAG_LATEST: u32 = 1;
/// Request flag: `frame2_seq` names a second frame (taken a known baseline away) for heights.
pub const GRASP_FLAG_TWO_FRAMES: u32 = 2;

/// Method codes.
pub const GRASP_METHOD_DEFAULT: u32 = 0;
pub const GRASP_METHOD_THESIS: u32 = 1;
pub const GRASP_METHOD_IMPROVED: u32 = 2;

/// Candidate source codes.
pub const GRASP_SOURCE_HOUGH_PAIR: u32 = 0;
pub const GRASP_SOURCE_HOUGH_PAIR_AT_CENTROID: u32 = 1;
pub const GRASP_SOURCE_ANTIPODAL: u32 = 2;
pub const GRASP_SOURCE_CENTROID_AXIS: u32 = 3;

#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tidyarm::v1::GraspRequest")]
#[repr(C)]
pub struct GraspRequest {
    pub request_id: u64,
    /// Robot time and monotonic wall time the request refers to, ns.
    pub robot_time_ns: u64,
    pub wall_time_ns: u64,
    /// Sequence number of the frame to plan (see [`GRASP_FLAG_LATEST`]).
    pub frame_seq: u64,
    /// Second frame (with [`GRASP_FLAG_TWO_FRAMES`]).
    pub frame2_seq: u64,
    /// `GRASP_FLAG_*` bits.
    pub flags: u32,
    /// `GRASP_METHOD_*`.
    pub method: u32,
}

/// Outcome of a grasp request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum GraspStatus {
    /// `selected` holds the grasp.
    Planned = 0,
    /// No object has a feasible grasp (or no object was found): a normal answer, see `reason`.
    NoGrasp = 1,
    /// A named frame is no longer (or not yet) held by the planner; ask again with a newer one.
    FrameGone = 2,
    /// Bad request or planning error; see `reason`.
    Error = 3,
}

/// One ranked grasp candidate (pickup-table frame).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tidyarm::v1::GraspCandidate")]
#[repr(C)]
pub struct GraspCandidate {
    pub x_m: f64,
    pub y_m: f64,
    /// Direction the jaws close along, from table x, in (−π/2, π/2].
    pub yaw_rad: f64,
    pub opening_m: f64,
    pub overlap_m: f64,
    /// Width between the contacts.
    pub distance_m: f64,
    /// The method's ranking score (thesis: overlap in m).
    pub score: f64,
    /// Improved method: F / N_required − 1 of the torsion check (NaN for thesis).
    pub torsion_margin: f64,
    /// Improved method: share of ±σ perturbed copies that hold (NaN for thesis).
    pub robust_pass: f64,
    /// `GRASP_SOURCE_*`.
    pub source: u32,
    pub _pad: u32,
}

/// One modelled object.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tidyarm::v1::GraspObject")]
#[repr(C)]
pub struct GraspObject {
    /// Silhouette centroid, pixels and table frame.
    pub centroid_px: [f64; 2],
    pub centroid_m: [f64; 2],
    /// Minimum-area box in pixels: centre, size, angle (deg, OpenCV convention).
    pub box_px: [f64; 5],
    /// The same box's corners on the table (x0, y0, … x3, y3).
    pub box_table_m: [f64; 8],
    /// Estimated height (NaN = unknown).
    pub height_m: f64,
    pub area_px: f64,
    pub touches_border: u32,
    /// 1 if the object has a planned grasp (= `candidates[0]`).
    pub planned: u32,
    pub n_candidates: u32,
    pub _pad: u32,
    pub candidates: [GraspCandidate; GRASP_MAX_CANDIDATES],
}

#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tidyarm::v1::GraspResponse")]
#[repr(C)]
pub struct GraspResponse {
    pub request_id: u64,
    /// [`GraspStatus`] as u32.
    pub status: u32,
    /// `GRASP_METHOD_*` used.
    pub method: u32,
    /// The frames planned (sequence numbers), and the capture times of the first.
    pub frame_seq: u64,
    pub frame2_seq: u64,
    pub frame_robot_time_ns: u64,
    pub frame_wall_time_ns: u64,
    /// Oldest and newest frame the planner holds (for `FrameGone` retries).
    pub oldest_seq: u64,
    pub newest_seq: u64,
    pub n_objects: u32,
    /// Index of the selected object (valid with `Planned`).
    pub selected_object: u32,
    /// The selected grasp (table frame), TCP height above the table.
    pub selected: GraspCandidate,
    pub selected_z_m: f64,
    /// TCP pose in the base frame: translation xyz, then quaternion x, y, z, w.
    pub gripper_pose: [f64; 7],
    /// The heaviest object this grasp can lift: 2·μ·F/g.
    pub max_mass_kg: f64,
    /// Modelling, planning and total planner time for this request, ms.
    pub modelling_ms: f64,
    pub planning_ms: f64,
    pub total_ms: f64,
    pub objects: [GraspObject; GRASP_MAX_OBJECTS],
    /// NUL-padded reason (`NoGrasp`, `FrameGone`, `Error`).
    pub reason: [u8; GRASP_REASON_BYTES],
}

impl Default for GraspResponse {
    fn default() -> Self {
        Self {
            request_id: 0,
            status: GraspStatus::Error as u32,
            method: 0,
            frame_seq: 0,
            frame2_seq: 0,
            frame_robot_time_ns: 0,
            frame_wall_time_ns: 0,
            oldest_seq: 0,
            newest_seq: 0,
            n_objects: 0,
            selected_object: 0,
            selected: GraspCandidate::default(),
            selected_z_m: 0.0,
            gripper_pose: [0.0; 7],
            max_mass_kg: 0.0,
            modelling_ms: 0.0,
            planning_ms: 0.0,
            total_ms: 0.0,
            objects: [GraspObject::default(); GRASP_MAX_OBJECTS],
            reason: [0; GRASP_REASON_BYTES],
        }
    }
}

/// The min-area box of one object of a `grasp_plan` body ([`GraspResponse::summary_json`]): its
/// four corners on the table (x, y each, table frame, m), when all eight are finite numbers.
pub fn plan_object_box(object: &serde_json::Value) -> Option<[f64; 8]> {
    let a = object.get("box_table_m")?.as_array()?;
    let mut c = [0.0; 8];
    if a.len() != 8 {
        return None;
    }
    for (o, v) in c.iter_mut().zip(a) {
        *o = v.as_f64().filter(|x| x.is_finite())?;
    }
    Some(c)
}

impl GraspResponse {
    /// The body of the supervisor's `grasp_plan` event (`supervisor/events`): what a recorder
    /// keeps of a plan and what a re-plan of its recorded frames is compared with. `frame_seq`,
    /// `frame2_seq` and `method` say how to ask again; `two_frames` whether the request named a
    /// second frame.
    pub fn summary_json(&self, two_frames: bool) -> serde_json::Value {
        serde_json::json!({
            "request_id": self.request_id,
            "frame_seq": self.frame_seq,
            "frame2_seq": self.frame2_seq,
            "method": self.method,
            "status": format!("{:?}", self.status()),
            "reason": self.reason_text(),
            "two_frames": two_frames,
            "n_objects": self.n_objects,
            "selected_object": self.selected_object,
            "selected": {
                "x_m": self.selected.x_m,
                "y_m": self.selected.y_m,
                "yaw_rad": self.selected.yaw_rad,
                "opening_m": self.selected.opening_m,
                "score": self.selected.score,
            },
            "objects": self.objects().iter().map(|o| serde_json::json!({
                "box_table_m": o.box_table_m,
                "height_m": if o.height_m.is_finite() { Some(o.height_m) } else { None },
                "n_candidates": o.n_candidates,
            })).collect::<Vec<_>>(),
            "total_ms": self.total_ms,
        })
    }

    /// Sets the reason (truncated at a character boundary).
    pub fn set_reason(&mut self, text: &str) {
        self.reason = [0; GRASP_REASON_BYTES];
        let b = text.as_bytes();
        let mut n = b.len().min(GRASP_REASON_BYTES);
        while n > 0 && !text.is_char_boundary(n) {
            n -= 1;
        }
        self.reason[..n].copy_from_slice(&b[..n]);
    }
    /// The reason text.
    pub fn reason_text(&self) -> String {
        let n = self
            .reason
            .iter()
            .position(|&c| c == 0)
            .unwrap_or(GRASP_REASON_BYTES);
        String::from_utf8_lossy(&self.reason[..n]).into_owned()
    }
    /// The status, if valid.
    pub fn status(&self) -> Option<GraspStatus> {
        match self.status {
            0 => Some(GraspStatus::Planned),
            1 => Some(GraspStatus::NoGrasp),
            2 => Some(GraspStatus::FrameGone),
            3 => Some(GraspStatus::Error),
            _ => None,
        }
    }
    /// The valid objects.
    pub fn objects(&self) -> &[GraspObject] {
        &self.objects[..(self.n_objects as usize).min(GRASP_MAX_OBJECTS)]
    }
}

/// Request–response service handle.
pub type GraspService = PortFactory<ipc::Service, GraspRequest, (), GraspResponse, ()>;

/// Opens (or creates) `planner/grasp`: one answer per request (response buffer 2), at most 2
/// active requests per client, up to 2 servers (a restarted planner may overlap its predecessor)
/// and 8 clients (supervisor, tools, tests, benchmarks).
pub fn open_planner_grasp(node: &Node<ipc::Service>) -> Result<GraspService, IpcError> {
    let name = service_name(PLANNER_GRASP)?;
    retry_open(PLANNER_GRASP, || {
        node.service_builder(&name)
            .request_response::<GraspRequest, GraspResponse>()
            .max_active_requests_per_client(2)
            .max_response_buffer_size(2)
            .enable_fire_and_forget_requests(false)
            .max_servers(2)
            .max_clients(8)
            .max_nodes(12)
            .open_or_create()
            .map_err(|e| format!("{e:?}"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reason_round_trips_and_truncates_on_char_boundary() {
        let mut r = GraspResponse::default();
        r.set_reason("frame 7 is gone");
        assert_eq!(r.reason_text(), "frame 7 is gone");
        r.set_reason(&"ü".repeat(200));
        assert!(r.reason_text().len() <= GRASP_REASON_BYTES);
        assert_eq!(r.status(), Some(GraspStatus::Error));
        r.status = GraspStatus::FrameGone as u32;
        assert_eq!(r.status(), Some(GraspStatus::FrameGone));
        r.n_objects = 99;
        assert_eq!(r.objects().len(), GRASP_MAX_OBJECTS);
    }
}
