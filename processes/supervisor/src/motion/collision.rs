//! The cell collision model: the arm as capsules (forearm, wrist, gripper body, fingers) and the
//! held object as a box, against the table plane, the tray (floor and rim walls) and the robot's
//! own base column. Coarse on purpose: capsules and boxes, checked at every grid point of a
//! path.
//!
//! The upper arm starts on the base column's axis (the shoulder sits on top of it), so it is not
//! checked against the column; everything from the elbow outwards is.

use nalgebra::{Isometry3, Point3, Vector3};
use rt_config::schema::CellConfig;
use shared_types::kinematics::{FLANGE_OFFSET_M, JointVector, Lbr4};

const FINGER_RADIUS_M: f64 = 0.01;

/// (part, axis start, axis end, radius, is a finger or the held object)
type Capsule = (&'static str, Vector3<f64>, Vector3<f64>, f64, bool);

/// An axis-aligned box in some frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Minimum corner.
    pub min: Vector3<f64>,
    /// Maximum corner.
    pub max: Vector3<f64>,
}

impl Aabb {
    fn distance(&self, p: &Vector3<f64>) -> f64 {
        let mut d2 = 0.0;
        let mut inside = f64::INFINITY;
        for k in 0..3 {
            let lo = self.min[k] - p[k];
            let hi = p[k] - self.max[k];
            let o = lo.max(hi);
            if o > 0.0 {
                d2 += o * o;
            }
            inside = inside.min(-o);
        }
        if d2 > 0.0 { d2.sqrt() } else { -inside }
    }
}

/// The object held between the jaws: a box in tool coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeldObject {
    /// Box in tool coordinates.
    pub tool_box: Aabb,
}

impl HeldObject {
    /// An object of `length × width × height` gripped across its width with the jaw tips at
    /// its bottom: it spans tool x (length), tool y (between the jaws) and −z (up from the tips).
    pub fn gripped(length_m: f64, width_m: f64, height_m: f64) -> Self {
        HeldObject {
            tool_box: Aabb {
                min: Vector3::new(-0.5 * length_m, -0.5 * width_m, -height_m),
                max: Vector3::new(0.5 * length_m, 0.5 * width_m, 0.0),
            },
        }
    }
}

/// What hit what.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "unable to accept the path since the {part} comes within {clearance_m:.4} m of the {obstacle} (needs {needed_m:.4} m)"
)]
pub struct Collision {
    /// Arm part.
    pub part: &'static str,
    /// Cell part.
    pub obstacle: &'static str,
    /// Clearance found.
    pub clearance_m: f64,
    /// Clearance needed.
    pub needed_m: f64,
}

/// The modelled cell.
#[derive(Debug, Clone)]
pub struct CellModel {
    /// Table surface height (base z) and its extent as a base-frame box in xy.
    pub table_z_m: f64,
    /// Tray frame in base coordinates.
    pub tray: Isometry3<f64>,
    /// Tray inner size.
    pub tray_size_m: [f64; 2],
    /// Tray rim height.
    pub tray_rim_m: f64,
    /// Tray wall thickness.
    pub tray_wall_m: f64,
    /// Base column radius and height.
    pub column_radius_m: f64,
    /// Base column height.
    pub column_height_m: f64,
    /// Clearance every part keeps.
    pub margin_m: f64,
    /// Finger length along the approach axis (the fingers end at the TCP).
    pub finger_length_m: f64,
    /// Half the maximum opening plus the finger thickness: lateral extent of the fingers.
    pub finger_half_span_m: f64,
}

impl CellModel {
    /// The model of a configured cell.
    pub fn from_config(cell: &CellConfig, finger_length_m: f64, finger_half_span_m: f64) -> Self {
        let t = cell.table.t_base_table.isometry();
        Self {
            table_z_m: t.translation.vector.z,
            tray: cell.tray.t_base_tray.isometry(),
            tray_size_m: cell.tray.size_m,
            // `rim = false`: a flat tray, nothing stands above its floor.
            tray_rim_m: if cell.tray.rim {
                cell.tray.rim_height_m
            } else {
                0.0
            },
            tray_wall_m: 0.005,
            column_radius_m: cell.base_column_radius_m,
            column_height_m: cell.base_column_height_m,
            margin_m: 0.005,
            finger_length_m,
            finger_half_span_m,
        }
    }

    /// Height of the tray floor in base z.
    pub fn tray_floor_z(&self) -> f64 {
        self.tray.translation.vector.z
    }

    fn tray_walls(&self) -> [Aabb; 4] {
        let (sx, sy, h, w) = (
            self.tray_size_m[0],
            self.tray_size_m[1],
            self.tray_rim_m,
            self.tray_wall_m,
        );
        let b = |x0: f64, y0: f64, x1: f64, y1: f64| Aabb {
            min: Vector3::new(x0, y0, 0.0),
            max: Vector3::new(x1, y1, h),
        };
        [
            b(-w, -w, sx + w, 0.0),
            b(-w, sy, sx + w, sy + w),
            b(-w, 0.0, 0.0, sy),
            b(sx, 0.0, sx + w, sy),
        ]
    }

    /// Checks one configuration. `contact_ok` allows the fingers and the held object to touch
    /// the table and the tray floor (guarded segments).
    pub fn check(
        &self,
        arm: &Lbr4,
        q: &JointVector,
        held: Option<&HeldObject>,
        contact_ok: bool,
    ) -> Result<(), Collision> {
        let frames = arm.joint_frames(q);
        let elbow = frames[3].translation.vector;
        let wrist = frames[5].translation.vector;
        let flange = (frames[7] * nalgebra::Translation3::new(0.0, 0.0, FLANGE_OFFSET_M))
            .translation
            .vector;
        let tool = arm.fk_tool(q);
        let tcp = tool.translation.vector;
        let approach = tool.rotation * Vector3::z();
        let finger_root = tcp - approach * self.finger_length_m;
        let tip = tcp - approach * FINGER_RADIUS_M;
        let jaw = tool.rotation * Vector3::y() * self.finger_half_span_m;
        // (part, a, b, radius, is_finger)
        let caps: [Capsule; 5] = [
            ("forearm", elbow, wrist, 0.06, false),
            ("wrist", wrist, flange, 0.06, false),
            // The body's rounded end stops where the fingers begin.
            (
                "gripper body",
                flange,
                finger_root - approach * 0.05,
                0.05,
                false,
            ),
            // The finger tips end at the TCP plane: capsule axis one radius short of it.
            (
                "finger",
                finger_root + jaw,
                tip + jaw,
                FINGER_RADIUS_M,
                true,
            ),
            (
                "finger",
                finger_root - jaw,
                tip - jaw,
                FINGER_RADIUS_M,
                true,
            ),
        ];
        let walls: &[Aabb] = if self.tray_rim_m > 0.0 {
            &self.tray_walls()
        } else {
            &[]
        };
        let tray_inv = self.tray.inverse();
        let floor = self.tray_floor_z();
        let in_tray_xy = |p: &Vector3<f64>| {
            let l = tray_inv * Point3::from(*p);
            l.x >= 0.0 && l.x <= self.tray_size_m[0] && l.y >= 0.0 && l.y <= self.tray_size_m[1]
        };
        let m = self.margin_m;
        let check_point =
            |part: &'static str, p: Vector3<f64>, r: f64, finger: bool| -> Result<(), Collision> {
                let need = r + m;
                let relax = finger && contact_ok;
                // Table plane (and the tray floor under the tray).
                let surface = if in_tray_xy(&p) {
                    floor
                } else {
                    self.table_z_m
                };
                let above = p.z - surface;
                if !relax && above < need {
                    return Err(Collision {
                        part,
                        obstacle: if in_tray_xy(&p) {
                            "tray floor"
                        } else {
                            "table"
                        },
                        clearance_m: above - r,
                        needed_m: m,
                    });
                }
                if relax && above < -0.03 {
                    return Err(Collision {
                        part,
                        obstacle: "table (beyond the guarded overtravel)",
                        clearance_m: above,
                        needed_m: -0.03,
                    });
                }
                let local = tray_inv * Point3::from(p);
                for w in walls {
                    let d = w.distance(&local.coords);
                    if d < need {
                        return Err(Collision {
                            part,
                            obstacle: "tray rim",
                            clearance_m: d - r,
                            needed_m: m,
                        });
                    }
                }
                if p.z < self.column_height_m + need {
                    let radial = p.x.hypot(p.y);
                    if radial < self.column_radius_m + need {
                        return Err(Collision {
                            part,
                            obstacle: "base column",
                            clearance_m: radial - self.column_radius_m - r,
                            needed_m: m,
                        });
                    }
                }
                Ok(())
            };
        for (part, a, b, r, finger) in caps {
            for k in 0..=8 {
                let p = a + (b - a) * (k as f64 / 8.0);
                check_point(part, p, r, finger)?;
            }
        }
        if let Some(h) = held {
            let bx = &h.tool_box;
            for i in 0..=4 {
                for j in 0..=2 {
                    for k in 0..=1 {
                        let l = Vector3::new(
                            bx.min.x + (bx.max.x - bx.min.x) * i as f64 / 4.0,
                            bx.min.y + (bx.max.y - bx.min.y) * j as f64 / 2.0,
                            bx.min.z + (bx.max.z - bx.min.z) * k as f64,
                        );
                        let p = tool * Point3::from(l);
                        check_point("held object", p.coords, 0.0, true)?;
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rt_config::schema::CellConfig;

    fn model() -> (CellModel, Lbr4) {
        let cell = CellConfig::default();
        (
            CellModel::from_config(&cell, 0.06, 0.04),
            Lbr4::new(cell.t_flange_tool.isometry()),
        )
    }

    #[test]
    fn start_configuration_is_free_and_a_table_dive_is_not() {
        let (m, arm) = model();
        let cell = CellConfig::default();
        m.check(&arm, &cell.start_q_rad, None, false).unwrap();
        // The same orientation with the TCP 1.5 cm below the table surface.
        let ik = crate::motion::ik::ArmIk::new(arm);
        let mut pose = arm.fk_tool(&cell.start_q_rad);
        pose.translation.vector.z = m.table_z_m - 0.01;
        let gc = crate::motion::ik::GlobalConfig::of(&cell.start_q_rad);
        let (q, _) = ik.solve_best(&pose, gc).unwrap();
        let e = m.check(&arm, &q, None, false).unwrap_err();
        assert!(e.obstacle.contains("table"), "{e}");
        // Allowed in a guarded segment (contact), but not far beyond it.
        m.check(&arm, &q, None, true).unwrap();
        pose.translation.vector.z = m.table_z_m - 0.05;
        let (q, _) = ik.solve_best(&pose, gc).unwrap();
        assert!(m.check(&arm, &q, None, true).is_err());
    }

    #[test]
    fn box_distance() {
        let b = Aabb {
            min: Vector3::zeros(),
            max: Vector3::new(1.0, 1.0, 1.0),
        };
        assert!((b.distance(&Vector3::new(2.0, 0.5, 0.5)) - 1.0).abs() < 1e-12);
        assert!((b.distance(&Vector3::new(0.5, 0.5, 0.4)) + 0.4).abs() < 1e-12);
    }
}
