//! `planner/place`: supervisor → planner request–response for one placement (DESIGN.md §4).
//!
//! A request carries the boxes already on the tray (the planner keeps no state: the maximal free
//! rectangles are a function of the placed boxes) and the new object's model; the response is the
//! placement: the box on the tray, its turn and grip axis, and the gripper poses in the base frame.
//! "Tray full" is a normal answer ([`PlaceStatus::TrayFull`]), bad input an error with a reason.

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::request_response::PortFactory;

use crate::ipc::{IpcError, retry_open, service_name};

/// Service name.
pub const PLANNER_PLACE: &str = "planner/place";
/// Most boxes a request can list as already placed.
pub const PLACE_MAX_BOXES: usize = 128;
/// Bytes of the NUL-padded method name and of the reason text.
pub const PLACE_NAME_BYTES: usize = 32;
pub const PLACE_REASON_BYTES: usize = 160;

/// Grip axis codes (tray frame): the jaws close along x or y.
pub const GRIP_AXIS_X: u32 = 0;
pub const GRIP_AXIS_Y: u32 = 1;

/// Request kinds: one object by the online rule (the default), a whole set
/// ([`PlaceRequest::set`]: which boxes go on the tray, their pick order, turns and slots), or the
/// gripped object (`object`, placed first, its placement in the response's single fields) with
/// the set of the objects still to come.
pub const PLACE_KIND_ONE: u32 = 0;
pub const PLACE_KIND_SET: u32 = 1;
pub const PLACE_KIND_SET_GRIPPED: u32 = 2;
/// Most objects in a set request.
pub const PLACE_SET_MAX_BOXES: usize = 32;
/// [`SetSlot::pick`] of a box that does not go on the tray.
pub const PICK_NONE: u32 = u32::MAX;

/// Clearance model codes; `CONFIG` = use the planner's `[place] clearance`.
pub const CLEARANCE_CONFIG: u32 = 0;
pub const CLEARANCE_INFLATE: u32 = 1;
pub const CLEARANCE_GRIP_AXIS: u32 = 2;

/// A box already on the tray: its real footprint in the tray frame, as placed.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tidyarm::v1::PlacedBox")]
#[repr(C)]
pub struct PlacedBox {
    pub x_m: f64,
    pub y_m: f64,
    pub w_m: f64,
    pub h_m: f64,
    /// [`GRIP_AXIS_X`] or [`GRIP_AXIS_Y`].
    pub grip_axis: u32,
    pub _pad: u32,
}

/// The plan for one box of a set request.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tidyarm::v1::SetSlot")]
#[repr(C)]
pub struct SetSlot {
    /// The box on the tray (tray frame, minimum corner and size after the turn); 0 if not placed.
    pub x_m: f64,
    pub y_m: f64,
    pub w_m: f64,
    pub h_m: f64,
    /// 1 if the box goes on the tray.
    pub placed: u32,
    /// 1 if turned by 90°.
    pub rotated: u32,
    /// Grip axis after the turn.
    pub grip_axis: u32,
    /// Position in the pick order (0 = first; with [`PLACE_KIND_SET_GRIPPED`] the gripped object
    /// is 0 and the set starts at 1), [`PICK_NONE`] if not placed.
    pub pick: u32,
}

/// The new object's model (pickup table frame), as the grasp planner saw it.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("tidyarm::v1::PlaceObject")]
#[repr(C)]
pub struct PlaceObject {
    /// Centre of the min-area rectangle.
    pub center_m: [f64; 2],
    /// Side lengths; `size_m[0]` is the side at `angle_rad` from table x.
    pub size_m: [f64; 2],
    pub angle_rad: f64,
    /// Midpoint of the jaws' common segment.
    pub grasp_point_m: [f64; 2],
    /// Jaw closing direction (tool y) from table x.
    pub grasp_yaw_rad: f64,
    /// TCP height above the table at the grasp.
    pub grasp_height_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tidyarm::v1::PlaceRequest")]
#[repr(C)]
pub struct PlaceRequest {
    pub request_id: u64,
    /// Robot time and monotonic wall time the request refers to, ns.
    pub robot_time_ns: u64,
    pub wall_time_ns: u64,
    /// Method name (NUL-padded ASCII); empty = the planner's `[place] method`.
    pub method: [u8; PLACE_NAME_BYTES],
    /// One of the `CLEARANCE_*` codes.
    pub clearance: u32,
    /// Number of valid entries in `placed`.
    pub n_placed: u32,
    pub placed: [PlacedBox; PLACE_MAX_BOXES],
    pub object: PlaceObject,
    /// One of the `PLACE_KIND_*` codes.
    pub kind: u32,
    /// Number of valid entries in `set`.
    pub n_set: u32,
    /// The objects to plan as a whole (set kinds), as the grasp planner saw them (each one's
    /// box and grip axis on the tray follow from its model and planned grasp, as for `object`).
    pub set: [PlaceObject; PLACE_SET_MAX_BOXES],
}

impl Default for PlaceRequest {
    fn default() -> Self {
        Self {
            request_id: 0,
            robot_time_ns: 0,
            wall_time_ns: 0,
            method: [0; PLACE_NAME_BYTES],
            clearance: CLEARANCE_CONFIG,
            n_placed: 0,
            placed: [PlacedBox::default(); PLACE_MAX_BOXES],
            object: PlaceObject::default(),
            kind: PLACE_KIND_ONE,
            n_set: 0,
            set: [PlaceObject::default(); PLACE_SET_MAX_BOXES],
        }
    }
}

impl PlaceRequest {
    /// Sets the method name (truncated to fit).
    pub fn set_method(&mut self, name: &str) {
        self.method = [0; PLACE_NAME_BYTES];
        let b = name.as_bytes();
        let n = b.len().min(PLACE_NAME_BYTES);
        self.method[..n].copy_from_slice(&b[..n]);
    }
    /// The method name ("" = the planner's default).
    pub fn method_name(&self) -> String {
        let n = self
            .method
            .iter()
            .position(|&c| c == 0)
            .unwrap_or(PLACE_NAME_BYTES);
        String::from_utf8_lossy(&self.method[..n]).into_owned()
    }
    /// The valid placed boxes (at most [`PLACE_MAX_BOXES`]).
    pub fn placed(&self) -> &[PlacedBox] {
        &self.placed[..(self.n_placed as usize).min(PLACE_MAX_BOXES)]
    }
    /// Sets the boxes already on the tray; returns how many were taken (at most
    /// [`PLACE_MAX_BOXES`]).
    pub fn set_placed(&mut self, boxes: &[PlacedBox]) -> usize {
        let n = boxes.len().min(PLACE_MAX_BOXES);
        self.placed[..n].copy_from_slice(&boxes[..n]);
        self.n_placed = n as u32;
        n
    }
    /// The valid set objects (at most [`PLACE_SET_MAX_BOXES`]).
    pub fn set(&self) -> &[PlaceObject] {
        &self.set[..(self.n_set as usize).min(PLACE_SET_MAX_BOXES)]
    }
    /// Sets the set's objects; returns how many were taken (at most [`PLACE_SET_MAX_BOXES`]).
    pub fn set_set(&mut self, objects: &[PlaceObject]) -> usize {
        let n = objects.len().min(PLACE_SET_MAX_BOXES);
        self.set[..n].copy_from_slice(&objects[..n]);
        self.n_set = n as u32;
        n
    }
}

/// Outcome of a placement request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum PlaceStatus {
    Placed = 0,
    /// The box fits nowhere: a normal answer.
    TrayFull = 1,
    /// Bad request (NaN, negative or absurd sizes, too many boxes, unknown method); see `reason`.
    Error = 2,
}

#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("tidyarm::v1::PlaceResponse")]
#[repr(C)]
pub struct PlaceResponse {
    pub request_id: u64,
    /// [`PlaceStatus`] as u32.
    pub status: u32,
    /// Grip axis after the turn ([`GRIP_AXIS_X`]/[`GRIP_AXIS_Y`]).
    pub grip_axis: u32,
    /// The box on the tray (tray frame, minimum corner and size after the turn).
    pub x_m: f64,
    pub y_m: f64,
    pub w_m: f64,
    pub h_m: f64,
    /// 1 if the packer turned the box by 90°.
    pub rotated: u32,
    pub _pad: u32,
    /// Total turn of the object from pickup to tray (α/β + 90°), rad.
    pub object_turn_rad: f64,
    /// TCP on the tray (tray frame) and jaw direction from tray x.
    pub tcp_in_tray_m: [f64; 3],
    pub yaw_in_tray_rad: f64,
    /// TCP pose in the base frame for putting the object down (and regrasping it later):
    /// translation xyz, then quaternion x, y, z, w.
    pub place_pose: [f64; 7],
    /// The same at the tray's travel height.
    pub approach_pose: [f64; 7],
    /// Real footprint area on the tray after this placement / tray area.
    pub utilisation: f64,
    /// Planner compute time, ns.
    pub compute_ns: u64,
    /// NUL-padded reason for `Error` (and "tray full" text).
    pub reason: [u8; PLACE_REASON_BYTES],
    /// Set kinds: entries of `set` (one per request set box), how many go on the tray (the
    /// gripped object not counted), and whether that count is proved the most that fit (1) and
    /// the search completed (1).
    pub n_set: u32,
    pub n_set_placed: u32,
    pub set_proved: u32,
    pub set_complete: u32,
    /// Area of the largest box that could still go on the tray after the plan, m².
    pub set_piece_m2: f64,
    /// Search nodes visited.
    pub set_nodes: u64,
    pub set: [SetSlot; PLACE_SET_MAX_BOXES],
}

impl Default for PlaceResponse {
    fn default() -> Self {
        Self {
            request_id: 0,
            status: PlaceStatus::Error as u32,
            grip_axis: 0,
            x_m: 0.0,
            y_m: 0.0,
            w_m: 0.0,
            h_m: 0.0,
            rotated: 0,
            _pad: 0,
            object_turn_rad: 0.0,
            tcp_in_tray_m: [0.0; 3],
            yaw_in_tray_rad: 0.0,
            place_pose: [0.0; 7],
            approach_pose: [0.0; 7],
            utilisation: 0.0,
            compute_ns: 0,
            reason: [0; PLACE_REASON_BYTES],
            n_set: 0,
            n_set_placed: 0,
            set_proved: 0,
            set_complete: 0,
            set_piece_m2: 0.0,
            set_nodes: 0,
            set: [SetSlot::default(); PLACE_SET_MAX_BOXES],
        }
    }
}

impl PlaceResponse {
    pub fn set_reason(&mut self, text: &str) {
        self.reason = [0; PLACE_REASON_BYTES];
        let b = text.as_bytes();
        let mut n = b.len().min(PLACE_REASON_BYTES);
        while n > 0 && !text.is_char_boundary(n) {
            n -= 1;
        }
        self.reason[..n].copy_from_slice(&b[..n]);
    }
    pub fn reason_text(&self) -> String {
        let n = self
            .reason
            .iter()
            .position(|&c| c == 0)
            .unwrap_or(PLACE_REASON_BYTES);
        String::from_utf8_lossy(&self.reason[..n]).into_owned()
    }
    /// The valid set slots (at most [`PLACE_SET_MAX_BOXES`]).
    pub fn set_slots(&self) -> &[SetSlot] {
        &self.set[..(self.n_set as usize).min(PLACE_SET_MAX_BOXES)]
    }
    pub fn status(&self) -> Option<PlaceStatus> {
        match self.status {
            0 => Some(PlaceStatus::Placed),
            1 => Some(PlaceStatus::TrayFull),
            2 => Some(PlaceStatus::Error),
            _ => None,
        }
    }
}

/// Request–response service handle.
pub type PlaceService = PortFactory<ipc::Service, PlaceRequest, (), PlaceResponse, ()>;

/// Opens (or creates) `planner/place`: one answer per request (response buffer 2), at most one
/// active request per client, up to 2 servers (a restarted planner may overlap its predecessor)
/// and 8 clients (supervisor, tools, tests).
pub fn open_planner_place(node: &Node<ipc::Service>) -> Result<PlaceService, IpcError> {
    let name = service_name(PLANNER_PLACE)?;
    retry_open(PLANNER_PLACE, || {
        node.service_builder(&name)
            .request_response::<PlaceRequest, PlaceResponse>()
            .max_active_requests_per_client(1)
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
    fn names_round_trip_and_truncate() {
        let mut r = PlaceRequest::default();
        r.set_method("tidy");
        assert_eq!(r.method_name(), "tidy");
        r.set_method(&"x".repeat(100));
        assert_eq!(r.method_name().len(), PLACE_NAME_BYTES);
        let mut p = PlaceResponse::default();
        p.set_reason("tray full");
        assert_eq!(p.reason_text(), "tray full");
        assert_eq!(p.status(), Some(PlaceStatus::Error));
    }

    #[test]
    fn placed_is_bounded_by_capacity() {
        let r = PlaceRequest {
            n_placed: 1000,
            ..PlaceRequest::default()
        };
        assert_eq!(r.placed().len(), PLACE_MAX_BOXES);
        let mut r = PlaceRequest::default();
        let b = PlaceObject {
            size_m: [0.05, 0.04],
            ..PlaceObject::default()
        };
        assert_eq!(r.set_set(&[b; 40]), PLACE_SET_MAX_BOXES);
        assert_eq!(r.set().len(), PLACE_SET_MAX_BOXES);
        assert_eq!(r.set_set(&[b; 3]), 3);
        assert_eq!(r.set(), &[b; 3]);
        let p = PlaceResponse {
            n_set: 99,
            ..PlaceResponse::default()
        };
        assert_eq!(p.set_slots().len(), PLACE_SET_MAX_BOXES);
    }
}
