//! tidyarm payloads → Foxglove messages (and back, where a replay needs it). Pure functions:
//! each takes what it shows and the timestamp to give it.

use foxglove::messages::{
    CameraCalibration, CircleAnnotation, Color, CubePrimitive, FrameTransform, FrameTransforms,
    ImageAnnotations, KeyValuePair, LinePrimitive, Log, Point2, Point3, PointsAnnotation, Pose,
    Quaternion, RawImage, SceneEntity, SceneEntityDeletion, SceneUpdate, TextAnnotation, Timestamp,
    Vector3,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use serde_json::{Value, json};
use shared_types::camera::{GraspOverlay, Intrinsics};
use shared_types::frame::{FrameHeader, PixelFormat};
use shared_types::kinematics::{FLANGE_OFFSET_M, JOINTS, Lbr4};
use shared_types::state::RobotState;
use shared_types::supervisor::{SupervisorEvent, SupervisorStatus, event_kind};

/// The link frames of the arm, as the URDF in `description/` names them (index i: after joint i).
pub const LINK_FRAMES: [&str; JOINTS + 1] = [
    "base", "link1", "link2", "link3", "link4", "link5", "link6", "link7",
];

/// Thesis Fig. 12 colours: light-blue object boxes, green jaw line, pink midpoint.
const BOX_BLUE: Color = Color {
    r: 0.35,
    g: 0.75,
    b: 1.0,
    a: 1.0,
};
const JAW_GREEN: Color = Color {
    r: 0.1,
    g: 0.85,
    b: 0.2,
    a: 1.0,
};
const MID_PINK: Color = Color {
    r: 1.0,
    g: 0.4,
    b: 0.75,
    a: 1.0,
};

fn vec3(v: &nalgebra::Vector3<f64>) -> Vector3 {
    Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn quat(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn pose(t: &Isometry3<f64>) -> Pose {
    Pose {
        position: Some(vec3(&t.translation.vector)),
        orientation: Some(quat(&t.rotation)),
    }
}

/// One transform `parent → child` (`child` expressed in `parent`).
pub fn frame_transform(
    parent: &str,
    child: &str,
    t: &Isometry3<f64>,
    ts: Timestamp,
) -> FrameTransform {
    FrameTransform {
        timestamp: Some(ts),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(vec3(&t.translation.vector)),
        rotation: Some(quat(&t.rotation)),
    }
}

/// The arm at joints `q`: base → link1 → … → link7 → flange, each relative to its parent.
pub fn arm_transforms(q: &[f64; JOINTS], ts: Timestamp) -> Vec<FrameTransform> {
    let frames = Lbr4::default().joint_frames(q);
    let mut out = Vec::with_capacity(JOINTS + 1);
    for i in 0..JOINTS {
        let rel = frames[i].inverse() * frames[i + 1];
        out.push(frame_transform(
            LINK_FRAMES[i],
            LINK_FRAMES[i + 1],
            &rel,
            ts,
        ));
    }
    out.push(frame_transform(
        LINK_FRAMES[JOINTS],
        "flange",
        &Isometry3::from_parts(
            Translation3::new(0.0, 0.0, FLANGE_OFFSET_M),
            UnitQuaternion::identity(),
        ),
        ts,
    ));
    out
}

/// The cell's fixed frames: flange → tool and camera, base → table and tray (the planners'
/// calibrated ones: what the cell believes).
pub fn cell_transforms(cfg: &rt_config::Config, ts: Timestamp) -> Vec<FrameTransform> {
    vec![
        frame_transform("flange", "tool", &cfg.cell.t_flange_tool.isometry(), ts),
        frame_transform(
            "flange",
            "camera",
            &cfg.camera.t_flange_camera.isometry(),
            ts,
        ),
        frame_transform("base", "table", &cfg.cell.table.t_base_table.isometry(), ts),
        frame_transform("base", "tray", &cfg.cell.tray.t_base_tray.isometry(), ts),
    ]
}

/// `FrameTransforms` of a list.
pub fn transforms(list: Vec<FrameTransform>) -> FrameTransforms {
    FrameTransforms { transforms: list }
}

/// The image encoding Foxglove knows a pixel format by.
pub fn encoding(format: PixelFormat) -> &'static str {
    match format {
        PixelFormat::Gray8 => "mono8",
        PixelFormat::Bgr8 => "bgr8",
        PixelFormat::Rgb8 => "rgb8",
        PixelFormat::Yuyv => "yuyv",
    }
}

/// A frame as a `RawImage` in the `camera` frame.
pub fn raw_image(h: &FrameHeader, pixels: &[u8], ts: Timestamp) -> RawImage {
    RawImage {
        timestamp: Some(ts),
        frame_id: "camera".into(),
        width: h.width,
        height: h.height,
        encoding: h.format().map(encoding).unwrap_or("mono8").into(),
        step: h.stride,
        data: foxglove::bytes::Bytes::copy_from_slice(pixels),
    }
}

/// The planners' camera model as Foxglove's `CameraCalibration` (`plumb_bob` = OpenCV's k1, k2,
/// p1, p2, k3).
pub fn camera_calibration(k: &Intrinsics, ts: Timestamp) -> CameraCalibration {
    CameraCalibration {
        timestamp: Some(ts),
        frame_id: "camera".into(),
        width: k.width,
        height: k.height,
        distortion_model: "plumb_bob".into(),
        d: k.dist.to_vec(),
        k: k.k_row_major().to_vec(),
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![
            k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    }
}

/// The camera pose of a frame: from its header, else forward kinematics of its joints with the
/// calibrated hand-eye transform (as the planner does).
pub fn frame_camera_pose(h: &FrameHeader, cfg: &rt_config::Config) -> Option<Isometry3<f64>> {
    h.camera_pose(&cfg.camera.t_flange_camera.isometry())
}

fn point2(p: [f64; 2]) -> Point2 {
    Point2 { x: p[0], y: p[1] }
}

/// The grasp overlay of a `grasp_plan` event body on its frame ([`GraspOverlay`], projected
/// with the planners' camera `[camera]` at the frame's pose) as image annotations, with a line of
/// text.
pub fn grasp_overlay(
    body: &Value,
    h: &FrameHeader,
    cfg: &rt_config::Config,
    ts: Timestamp,
) -> Option<ImageAnnotations> {
    let o = GraspOverlay::of_plan(
        body,
        &cfg.camera.intrinsics(),
        &frame_camera_pose(h, cfg)?,
        &cfg.cell.table.t_base_table.isometry(),
    );
    let mut ann = ImageAnnotations {
        timestamp: Some(ts),
        ..ImageAnnotations::default()
    };
    for (i, b) in o.boxes.iter().enumerate() {
        ann.points.push(PointsAnnotation {
            timestamp: Some(ts),
            r#type: foxglove::messages::points_annotation::Type::LineLoop as i32,
            points: b.iter().map(|p| point2(*p)).collect(),
            outline_color: Some(BOX_BLUE),
            thickness: 2.0,
            metadata: vec![KeyValuePair {
                key: "object".into(),
                value: i.to_string(),
            }],
            ..PointsAnnotation::default()
        });
    }
    if let (Some([a, b]), Some(m)) = (o.jaw, o.mid) {
        ann.points.push(PointsAnnotation {
            timestamp: Some(ts),
            r#type: foxglove::messages::points_annotation::Type::LineStrip as i32,
            points: vec![point2(a), point2(b)],
            outline_color: Some(JAW_GREEN),
            thickness: 3.0,
            ..PointsAnnotation::default()
        });
        ann.circles.push(CircleAnnotation {
            timestamp: Some(ts),
            position: Some(point2(m)),
            diameter: 10.0,
            thickness: 2.0,
            fill_color: Some(MID_PINK),
            outline_color: Some(MID_PINK),
            ..CircleAnnotation::default()
        });
        ann.texts.push(TextAnnotation {
            timestamp: Some(ts),
            position: Some(point2([m[0] + 8.0, m[1] - 8.0])),
            text: format!(
                "object {} score {:.2}",
                o.selected_object.unwrap_or(0),
                o.score.unwrap_or(f64::NAN)
            ),
            font_size: 14.0,
            text_color: Some(JAW_GREEN),
            background_color: Some(Color {
                r: 0.0,
                g: 0.0,
                b: 0.0,
                a: 0.6,
            }),
            ..TextAnnotation::default()
        });
    }
    Some(ann)
}

fn cube(frame_id: &str, id: &str, at: Isometry3<f64>, size: [f64; 3], color: Color) -> SceneEntity {
    SceneEntity {
        frame_id: frame_id.into(),
        id: id.into(),
        cubes: vec![CubePrimitive {
            pose: Some(pose(&at)),
            size: Some(Vector3 {
                x: size[0],
                y: size[1],
                z: size[2],
            }),
            color: Some(color),
        }],
        ..SceneEntity::default()
    }
}

fn at(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

/// The table (its extent, 1 cm thick below its surface) and the tray floor with its rim.
pub fn cell_scene(cfg: &rt_config::Config, ts: Timestamp) -> SceneUpdate {
    let [x0, x1, y0, y1] = cfg.cell.table.extent_m;
    let [w, d] = cfg.cell.tray.size_m;
    let rim = cfg.cell.tray.rim_height_m.max(0.002);
    let grey = Color {
        r: 0.6,
        g: 0.6,
        b: 0.6,
        a: 0.5,
    };
    let tray_colour = Color {
        r: 0.55,
        g: 0.4,
        b: 0.25,
        a: 0.35,
    };
    let mut table = cube(
        "table",
        "table",
        at(0.5 * (x0 + x1), 0.5 * (y0 + y1), -0.005, 0.0),
        [x1 - x0, y1 - y0, 0.01],
        grey,
    );
    let mut tray = cube(
        "tray",
        "tray",
        at(0.5 * w, 0.5 * d, 0.5 * rim, 0.0),
        [w, d, rim],
        tray_colour,
    );
    for e in [&mut table, &mut tray] {
        e.timestamp = Some(ts);
    }
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![table, tray],
    }
}

/// The objects of a `grasp_plan` event as modelled (boxes on the table, their estimated height,
/// 2 cm where none), replacing those of the previous plan (`previous` of them).
pub fn objects_scene(body: &Value, previous: usize, ts: Timestamp) -> (SceneUpdate, usize) {
    let deletions = (0..previous)
        .map(|i| SceneEntityDeletion {
            timestamp: Some(ts),
            r#type: foxglove::messages::scene_entity_deletion::Type::MatchingId as i32,
            id: format!("object-{i}"),
        })
        .collect();
    let mut entities = Vec::new();
    for (i, o) in body
        .get("objects")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
        .enumerate()
    {
        let Some(c) = shared_types::grasp::plan_object_box(o) else {
            continue;
        };
        let h = o
            .get("height_m")
            .and_then(Value::as_f64)
            .filter(|h| h.is_finite() && *h > 0.0)
            .unwrap_or(0.02);
        let (cx, cy) = (
            (c[0] + c[2] + c[4] + c[6]) / 4.0,
            (c[1] + c[3] + c[5] + c[7]) / 4.0,
        );
        let (ex, ey) = (c[2] - c[0], c[3] - c[1]);
        let (fx, fy) = (c[4] - c[2], c[5] - c[3]);
        let mut e = cube(
            "table",
            &format!("object-{i}"),
            at(cx, cy, 0.5 * h, ey.atan2(ex)),
            [ex.hypot(ey), fx.hypot(fy), h],
            Color {
                r: 0.35,
                g: 0.75,
                b: 1.0,
                a: 0.6,
            },
        );
        e.timestamp = Some(ts);
        entities.push(e);
    }
    let n = entities.len();
    (
        SceneUpdate {
            deletions,
            entities,
        },
        n,
    )
}

/// A box placed on the tray (a `placement` event with status `Placed`): its slot, `height_m`
/// tall, in the tray frame.
pub fn placed_scene(body: &Value, n: usize, height_m: f64, ts: Timestamp) -> Option<SceneUpdate> {
    if body.get("status").and_then(Value::as_str) != Some("Some(Placed)") {
        return None;
    }
    let s: Vec<f64> = body
        .get("slot_m")?
        .as_array()?
        .iter()
        .filter_map(Value::as_f64)
        .collect();
    let [x, y, w, d] = <[f64; 4]>::try_from(s).ok()?;
    let h = if height_m.is_finite() && height_m > 0.0 {
        height_m
    } else {
        0.02
    };
    let mut e = cube(
        "tray",
        &format!("placed-{n}"),
        at(x + 0.5 * w, y + 0.5 * d, 0.5 * h, 0.0),
        [w, d, h],
        Color {
            r: 0.2,
            g: 0.8,
            b: 0.3,
            a: 0.7,
        },
    );
    e.timestamp = Some(ts);
    Some(SceneUpdate {
        deletions: Vec::new(),
        entities: vec![e],
    })
}

/// The TCP's path as one line strip in base.
pub fn tcp_path(points: &[[f64; 3]], ts: Timestamp) -> SceneUpdate {
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity {
            timestamp: Some(ts),
            frame_id: "base".into(),
            id: "tcp-path".into(),
            lines: vec![LinePrimitive {
                r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
                pose: Some(pose(&Isometry3::identity())),
                thickness: 2.0,
                scale_invariant: true,
                points: points
                    .iter()
                    .map(|p| Point3 {
                        x: p[0],
                        y: p[1],
                        z: p[2],
                    })
                    .collect(),
                color: Some(Color {
                    r: 1.0,
                    g: 0.6,
                    b: 0.0,
                    a: 1.0,
                }),
                ..LinePrimitive::default()
            }],
            ..SceneEntity::default()
        }],
    }
}

fn finite_or_null(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

fn arr(v: &[f64]) -> Value {
    Value::Array(v.iter().map(|x| finite_or_null(*x)).collect())
}

/// The recorded view of a `RobotState`: time, modes, joints, TCP, forces, the running motion,
/// guard and faults (non-finite values as null).
pub fn state_json(s: &RobotState) -> Value {
    json!({
        "cycle": s.cycle,
        "robot_time_ns": s.robot_time_ns,
        "wall_time_ns": s.wall_time_ns,
        "period_s": s.period_s,
        "fri_state": s.fri_state,
        "fri_quality": s.fri_quality,
        "servo_mode": s.servo_mode,
        "q_msr_rad": arr(&s.q_msr_rad),
        "q_cmd_rad": arr(&s.q_cmd_rad),
        "qd_cmd_radps": arr(&s.qd_cmd_radps),
        "tau_ext_nm": arr(&s.tau_ext_nm),
        "tcp_msr_pose": arr(&s.tcp_msr_pose),
        "tcp_cmd_pos_m": arr(&s.tcp_cmd_pos_m),
        "tcp_speed_mps": finite_or_null(s.tcp_speed_mps),
        "ext_force_base_n": arr(&s.ext_force_base_n),
        "contact_force_n": finite_or_null(s.contact_force_n),
        "active_id": s.active_id,
        "progress": finite_or_null(s.progress),
        "time_scale": finite_or_null(s.time_scale),
        "speed_override": s.speed_override,
        "result": s.result,
        "result_id": s.result_id,
        "stop_cause": s.stop_cause,
        "rejected_id": s.rejected_id,
        "reject_reason": s.reject_reason,
        "guard_triggered": s.guard_triggered,
        "guard_force_n": finite_or_null(s.guard_force_n),
        "faults": s.faults,
        "collision_kind": s.collision_kind,
        "payload_kg": finite_or_null(s.payload_kg),
    })
}

fn get_arr<const N: usize>(v: &Value, k: &str, out: &mut [f64; N]) {
    if let Some(a) = v.get(k).and_then(Value::as_array) {
        for (o, x) in out.iter_mut().zip(a) {
            *o = x.as_f64().unwrap_or(f64::NAN);
        }
    }
}

fn get_u64(v: &Value, k: &str) -> u64 {
    v.get(k).and_then(Value::as_u64).unwrap_or(0)
}

fn get_u32(v: &Value, k: &str) -> u32 {
    get_u64(v, k).min(u64::from(u32::MAX)) as u32
}

fn get_f64(v: &Value, k: &str) -> f64 {
    v.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN)
}

/// A `RobotState` of its recorded view (the fields [`state_json`] keeps; the others default).
pub fn state_from_json(v: &Value) -> RobotState {
    let mut s = RobotState {
        cycle: get_u64(v, "cycle"),
        robot_time_ns: get_u64(v, "robot_time_ns"),
        wall_time_ns: get_u64(v, "wall_time_ns"),
        period_s: get_f64(v, "period_s"),
        fri_state: get_u32(v, "fri_state"),
        fri_quality: get_u32(v, "fri_quality"),
        servo_mode: get_u32(v, "servo_mode"),
        tcp_speed_mps: get_f64(v, "tcp_speed_mps"),
        contact_force_n: get_f64(v, "contact_force_n"),
        active_id: get_u64(v, "active_id"),
        progress: get_f64(v, "progress"),
        time_scale: get_f64(v, "time_scale"),
        speed_override: get_u32(v, "speed_override"),
        result: get_u32(v, "result"),
        result_id: get_u64(v, "result_id"),
        stop_cause: get_u32(v, "stop_cause"),
        rejected_id: get_u64(v, "rejected_id"),
        reject_reason: get_u32(v, "reject_reason"),
        guard_triggered: get_u32(v, "guard_triggered"),
        guard_force_n: get_f64(v, "guard_force_n"),
        faults: get_u32(v, "faults"),
        collision_kind: get_u32(v, "collision_kind"),
        payload_kg: get_f64(v, "payload_kg"),
        ..RobotState::default()
    };
    get_arr(v, "q_msr_rad", &mut s.q_msr_rad);
    get_arr(v, "q_cmd_rad", &mut s.q_cmd_rad);
    get_arr(v, "qd_cmd_radps", &mut s.qd_cmd_radps);
    get_arr(v, "tau_ext_nm", &mut s.tau_ext_nm);
    get_arr(v, "tcp_msr_pose", &mut s.tcp_msr_pose);
    get_arr(v, "tcp_cmd_pos_m", &mut s.tcp_cmd_pos_m);
    get_arr(v, "ext_force_base_n", &mut s.ext_force_base_n);
    s
}

/// `supervisor/status` as recorded: `supervisor ctl status --json`'s keys plus its sequence
/// number and times.
pub fn status_json(s: &SupervisorStatus) -> Value {
    let mut v = s.to_json();
    if let Some(o) = v.as_object_mut() {
        o.insert("seq".into(), json!(s.seq));
        o.insert("robot_time_ns".into(), json!(s.robot_time_ns));
    }
    v
}

/// A `supervisor/events` payload as recorded.
pub fn event_json(e: &SupervisorEvent) -> Value {
    json!({
        "seq": e.seq,
        "robot_time_ns": e.robot_time_ns,
        "kind": e.kind_name(),
        "object": (e.object >= 0).then_some(e.object),
        "truncated": e.truncated != 0,
        "body": e.body().unwrap_or_else(|| Value::String(e.json_text())),
    })
}

/// The log line of an event worth reading in words (state changes, outcomes, commands,
/// placements, reports).
pub fn event_log(e: &SupervisorEvent, ts: Timestamp) -> Option<Log> {
    use foxglove::messages::log::Level;
    let body = e.body().unwrap_or(Value::Null);
    let text = |k: &str| {
        body.get(k)
            .and_then(Value::as_str)
            .unwrap_or("")
            .to_string()
    };
    let (level, message) = match e.kind {
        event_kind::STATE => (
            Level::Info,
            format!("state {} → {} {}", text("from"), text("to"), text("detail")),
        ),
        event_kind::OUTCOME => {
            let outcome = text("outcome");
            let level = if outcome == "OK" || outcome.is_empty() {
                Level::Info
            } else {
                Level::Warning
            };
            (
                level,
                format!("object {}: {outcome} {}", e.object, text("detail")),
            )
        }
        event_kind::COMMAND => (Level::Info, format!("operator command {body}")),
        event_kind::PLACEMENT => (
            Level::Info,
            format!("object {}: placement {}", e.object, text("status")),
        ),
        event_kind::REPORT => (Level::Info, format!("run report {body}")),
        _ => return None,
    };
    Some(Log {
        timestamp: Some(ts),
        level: level as i32,
        message,
        name: "supervisor".into(),
        file: String::new(),
        line: 0,
    })
}

/// A log line of the servo (a fault latched, a guard or collision stop).
pub fn servo_log(message: String, error: bool, ts: Timestamp) -> Log {
    use foxglove::messages::log::Level;
    Log {
        timestamp: Some(ts),
        level: if error { Level::Error } else { Level::Warning } as i32,
        message,
        name: "fri-servo".into(),
        file: String::new(),
        line: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::frame::FRAME_JOINTS_VALID;

    fn cfg() -> rt_config::Config {
        rt_config::Config::load(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/tidyarm.toml"),
        )
        .unwrap()
    }

    #[test]
    fn the_arm_transforms_compose_to_the_flange_of_forward_kinematics() {
        let q = [0.3, -0.5, 0.2, 1.1, -0.4, 0.7, -0.2];
        let tf = arm_transforms(&q, Timestamp::new(1, 0));
        assert_eq!(tf.len(), JOINTS + 1);
        let mut t = Isometry3::identity();
        for f in &tf {
            let tr = f.translation.unwrap();
            let r = f.rotation.unwrap();
            t *= Isometry3::from_parts(
                Translation3::new(tr.x, tr.y, tr.z),
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z)),
            );
        }
        let fk = Lbr4::default().fk_flange(&q);
        assert!((t.translation.vector - fk.translation.vector).norm() < 1e-12);
        assert!(t.rotation.angle_to(&fk.rotation) < 1e-12);
        assert_eq!(tf.last().unwrap().child_frame_id, "flange");
    }

    #[test]
    fn a_planned_grasp_is_drawn_where_the_camera_sees_the_table_point() {
        let cfg = cfg();
        let q = cfg.cell.start_q_rad;
        let h = FrameHeader {
            seq: 3,
            width: 640,
            height: 480,
            flags: FRAME_JOINTS_VALID,
            q_rad: q,
            ..FrameHeader::default()
        };
        // the start pose looks at the table origin: the grasp there lands near the image centre
        let body = json!({
            "status": "Some(Planned)",
            "selected_object": 0,
            "selected": {"x_m": 0.0, "y_m": 0.0, "yaw_rad": 0.0, "opening_m": 0.05, "score": 0.9},
            "objects": [{"box_table_m": [-0.02, -0.01, 0.02, -0.01, 0.02, 0.01, -0.02, 0.01], "height_m": 0.02}],
        });
        let ann = grasp_overlay(&body, &h, &cfg, Timestamp::new(1, 0)).unwrap();
        assert_eq!(ann.points.len(), 2, "one object box and the jaw line");
        let mid = ann.circles[0].position.unwrap();
        assert!(
            (mid.x - 320.0).abs() < 60.0 && (mid.y - 240.0).abs() < 60.0,
            "{mid:?}"
        );
        let unplanned = json!({"status": "Some(NoGrasp)", "objects": []});
        let none = grasp_overlay(&unplanned, &h, &cfg, Timestamp::new(1, 0)).unwrap();
        assert!(none.points.is_empty() && none.circles.is_empty());
        let no_pose = FrameHeader { flags: 0, ..h };
        assert!(grasp_overlay(&body, &no_pose, &cfg, Timestamp::new(1, 0)).is_none());
    }

    #[test]
    fn the_state_view_round_trips_with_non_finite_values_as_nan() {
        let s = RobotState {
            robot_time_ns: 42,
            q_msr_rad: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7],
            faults: 3,
            payload_kg: f64::NAN,
            ..RobotState::default()
        };
        let v = state_json(&s);
        assert!(v["payload_kg"].is_null());
        let back = state_from_json(&serde_json::from_str(&v.to_string()).unwrap());
        assert_eq!(back.q_msr_rad, s.q_msr_rad);
        assert_eq!(back.robot_time_ns, 42);
        assert_eq!(back.faults, 3);
        assert!(back.payload_kg.is_nan());
    }

    #[test]
    fn placed_boxes_and_modelled_objects_become_scene_entities() {
        let ts = Timestamp::new(1, 0);
        let placed = json!({"status": "Some(Placed)", "slot_m": [0.01, 0.02, 0.1, 0.05]});
        let u = placed_scene(&placed, 2, 0.03, ts).unwrap();
        let c = u.entities[0].cubes[0];
        assert_eq!(u.entities[0].frame_id, "tray");
        assert!((c.pose.unwrap().position.unwrap().x - 0.06).abs() < 1e-12);
        assert!(placed_scene(&json!({"status": "Some(NoFit)"}), 0, 0.03, ts).is_none());
        let plan = json!({"objects": [
            {"box_table_m": [0.0, 0.0, 0.1, 0.0, 0.1, 0.04, 0.0, 0.04], "height_m": null},
            {"box_table_m": [null, 0.0, 0.1, 0.0, 0.1, 0.04, 0.0, 0.04]},
        ]});
        let (u, n) = objects_scene(&plan, 3, ts);
        assert_eq!(n, 1, "a box with a missing corner is skipped");
        assert_eq!(u.deletions.len(), 3, "the previous plan's objects go");
        let s = u.entities[0].cubes[0].size.unwrap();
        assert!((s.x - 0.1).abs() < 1e-12 && (s.y - 0.04).abs() < 1e-12 && s.z == 0.02);
    }
}
