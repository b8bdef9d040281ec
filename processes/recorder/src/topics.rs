//! The channels of a recording (and of the live view): topic, what it carries, its schema.
//! Foxglove's well-known schemas where one fits, so Foxglove or Lichtblick shows a run without a
//! plugin; JSON (with a JSON schema) for tidyarm's own payloads.

/// Camera frames (`foxglove.RawImage`, frame id `camera`): every frame a grasp plan was asked
/// for, and every `frame_every`-th other.
pub const IMAGE: &str = "/camera/image";
/// The `FrameHeader` of each recorded frame (JSON, logged just before its image): sequence
/// number, capture times, joints and camera pose, exactly, so a replay republishes the frame.
pub const FRAME_HEADER: &str = "/camera/frame_header";
/// The planners' camera model (`foxglove.CameraCalibration`, `plumb_bob`).
pub const CALIBRATION: &str = "/camera/calibration";
/// The grasp overlay on the planned frame (`foxglove.ImageAnnotations`, the image's timestamp):
/// each object's box, the chosen jaw line and its midpoint.
pub const GRASP_OVERLAY: &str = "/camera/grasp_overlay";
/// Frame transforms (`foxglove.FrameTransforms`): base → link1 … link7 → flange → tool, camera;
/// base → table, tray.
pub const TF: &str = "/tf";
/// The cell (`foxglove.SceneUpdate`): table, tray, the objects as modelled, the boxes placed.
pub const SCENE: &str = "/cell/scene";
/// The TCP's path (`foxglove.SceneUpdate`, one line strip in base).
pub const TCP_PATH: &str = "/cell/tcp_path";
/// `robot/state`, decimated (JSON).
pub const ROBOT_STATE: &str = "/robot/state";
/// `supervisor/status` (JSON, `supervisor ctl status --json`'s keys).
pub const STATUS: &str = "/supervisor/status";
/// `supervisor/events` (JSON: kind, seq, object, body).
pub const EVENTS: &str = "/supervisor/events";
/// What happened, in words (`foxglove.Log`).
pub const LOG: &str = "/log";
/// The effective configuration the cell ran with (JSON `{"toml": …}`, once per file): what a
/// re-plan of the recorded frames needs.
pub const CONFIG: &str = "/tidyarm/config";

/// Schema names of the topics, as a reader finds them in the file.
pub const SCHEMAS: [(&str, &str); 12] = [
    (IMAGE, "foxglove.RawImage"),
    (FRAME_HEADER, "tidyarm.v1.FrameHeader"),
    (CALIBRATION, "foxglove.CameraCalibration"),
    (GRASP_OVERLAY, "foxglove.ImageAnnotations"),
    (TF, "foxglove.FrameTransforms"),
    (SCENE, "foxglove.SceneUpdate"),
    (TCP_PATH, "foxglove.SceneUpdate"),
    (ROBOT_STATE, "tidyarm.v1.RobotState"),
    (STATUS, "tidyarm.v1.SupervisorStatus"),
    (EVENTS, "tidyarm.v1.SupervisorEvent"),
    (LOG, "foxglove.Log"),
    (CONFIG, "tidyarm.v1.Config"),
];

/// The schema name of a topic, if it is one of ours.
pub fn schema_of(topic: &str) -> Option<&'static str> {
    SCHEMAS.iter().find(|(t, _)| *t == topic).map(|(_, s)| *s)
}
