//! Stage `select`: the grasp of the frame is the best candidate of the object whose best
//! candidate scores highest among the planned ones, at a TCP height 1 cm below the object's
//! top (within the fingers' length, at least 5 mm above the table), with its gripper pose in the
//! base frame.

use super::plan::{GripperPose, ObjectPlan, Selected};
use super::quality::Jaws;
use crate::vision::camera::Camera;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// The selected grasp and its pose, or the reason there is none.
pub fn select(
    objects: &[ObjectPlan],
    cam: &Camera,
    jaws: &Jaws,
) -> (Option<Selected>, Option<String>, Option<GripperPose>) {
    let best = objects.iter().filter(|o| o.planned).max_by(|a, b| {
        a.candidates[0]
            .score
            .total
            .total_cmp(&b.candidates[0].score.total)
    });
    match best {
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
                p_success: c.p_success,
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
    }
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
