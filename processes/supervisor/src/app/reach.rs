//! The reachable part of the table (issue 15 §3): on a grid over the table's extent, whether a
//! top-down grasp reaches each point in the task's fixed global configuration — for every jaw
//! direction, for some, or for none — with the same test [`Task::choose`] applies to the
//! planner's candidates ([`Task::reaches_grasp`]: the overtravel below the contact, the contact,
//! the start of the guarded segment and travel height), and whether the start camera sees it.
//! `supervisor reach` writes the picture and prints the areas.

use nalgebra::{Isometry3, Point3, Vector3};
use rt_config::Config;
use serde::Serialize;

use super::task::Task;
use crate::motion::sequence::down_pose;
use crate::motion::setup::{StartView, start_view};

/// What the map is computed with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachOptions {
    /// Grid step on the table, m.
    pub step_m: f64,
    /// Jaw directions tried over [0, π) (a direction counts when the grasp at yaw or yaw + π
    /// reaches: the same grasp with the jaws swapped).
    pub directions: u32,
    /// Height of the object grasped, m (the guarded segment starts above it).
    pub object_height_m: f64,
}

impl Default for ReachOptions {
    fn default() -> Self {
        Self {
            step_m: 0.01,
            directions: 12,
            object_height_m: super::task::UNKNOWN_HEIGHT_M,
        }
    }
}

/// One grid point of the table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReachPoint {
    /// Table-frame position, m.
    pub table_xy_m: [f64; 2],
    /// The start camera sees the point (on the table, with the image margin).
    pub in_view: bool,
    /// Jaw directions (of [`ReachOptions::directions`]) a grasp here reaches in.
    pub directions_reached: u32,
}

/// Areas of the map, m² (each grid point stands for step² of table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReachSummary {
    /// Grid step, m.
    pub step_m: f64,
    /// Jaw directions tried per point.
    pub directions: u32,
    /// Object height assumed, m.
    pub object_height_m: f64,
    /// Table area in the start view.
    pub in_view_m2: f64,
    /// ... of it reachable with every jaw direction.
    pub in_view_every_direction_m2: f64,
    /// ... with some jaw direction (including every).
    pub in_view_some_direction_m2: f64,
    /// ... with none.
    pub in_view_unreachable_m2: f64,
    /// Table area outside the view reachable with some jaw direction.
    pub out_of_view_reachable_m2: f64,
}

/// The map over the table.
#[derive(Debug, Clone)]
pub struct ReachMap {
    /// What it was computed with.
    pub options: ReachOptions,
    /// Table extent (x_min, x_max, y_min, y_max), table frame, m.
    pub extent_m: [f64; 4],
    /// The tray floor's corners in the table frame, m.
    pub tray_table_m: [[f64; 2]; 4],
    /// Grid points, row by row.
    pub points: Vec<ReachPoint>,
}

impl ReachMap {
    /// The map of the cell `cfg` describes.
    pub fn of_config(cfg: &Config, options: ReachOptions) -> anyhow::Result<Self> {
        let task = Task::from_config(cfg)?;
        let view = start_view(cfg, task.planner.ik.arm());
        let t_base_tray = cfg.cell.tray.t_base_tray.isometry();
        let [w, h] = cfg.cell.tray.size_m;
        let t_table_tray = task.geo.table.inverse() * t_base_tray;
        let tray_table_m = [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]].map(|[x, y]| {
            let p = t_table_tray * Point3::new(x, y, 0.0);
            [p.x, p.y]
        });
        Ok(Self::compute(
            &task,
            &view,
            cfg.cell.table.extent_m,
            tray_table_m,
            options,
        ))
    }

    /// The map over `extent_m` (table frame) for `task`, seen from `view`.
    pub fn compute(
        task: &Task,
        view: &StartView,
        extent_m: [f64; 4],
        tray_table_m: [[f64; 2]; 4],
        options: ReachOptions,
    ) -> Self {
        let step = options.step_m.max(1e-3);
        let n = options.directions.max(1);
        let axis = |lo: f64, hi: f64| {
            let k = ((hi - lo) / step).floor().max(0.0) as usize;
            (0..=k)
                .map(move |i| lo + step * (i as f64 + 0.5))
                .filter(move |v| *v <= hi)
        };
        let table: Isometry3<f64> = task.geo.table;
        let table_z = table.translation.z;
        let mut points = Vec::new();
        for y in axis(extent_m[2], extent_m[3]) {
            for x in axis(extent_m[0], extent_m[1]) {
                let p = table * Point3::new(x, y, 0.0);
                let centre = Vector3::new(p.x, p.y, table_z);
                let directions_reached = (0..n)
                    .filter(|&k| {
                        let yaw = std::f64::consts::PI * k as f64 / n as f64;
                        [yaw, yaw + std::f64::consts::PI].iter().any(|&yaw| {
                            let pose = down_pose(&Isometry3::identity(), centre, yaw);
                            task.reaches_grasp(&pose, options.object_height_m)
                        })
                    })
                    .count() as u32;
                points.push(ReachPoint {
                    table_xy_m: [x, y],
                    in_view: view.sees(&p),
                    directions_reached,
                });
            }
        }
        Self {
            options: ReachOptions {
                step_m: step,
                directions: n,
                ..options
            },
            extent_m,
            tray_table_m,
            points,
        }
    }

    /// The areas.
    pub fn summary(&self) -> ReachSummary {
        let cell = self.options.step_m * self.options.step_m;
        let n = self.options.directions;
        let area = |f: &dyn Fn(&ReachPoint) -> bool| {
            self.points.iter().filter(|p| f(p)).count() as f64 * cell
        };
        ReachSummary {
            step_m: self.options.step_m,
            directions: n,
            object_height_m: self.options.object_height_m,
            in_view_m2: area(&|p| p.in_view),
            in_view_every_direction_m2: area(&|p| p.in_view && p.directions_reached == n),
            in_view_some_direction_m2: area(&|p| p.in_view && p.directions_reached > 0),
            in_view_unreachable_m2: area(&|p| p.in_view && p.directions_reached == 0),
            out_of_view_reachable_m2: area(&|p| !p.in_view && p.directions_reached > 0),
        }
    }

    /// The picture: the table seen from above (x right, y up, table frame), each grid point
    /// green (every jaw direction), amber (some) or red (none), paler outside the start view;
    /// the start view's outline and the tray.
    pub fn to_svg(&self) -> String {
        let [x0, x1, y0, y1] = self.extent_m;
        let t = &self.tray_table_m;
        let lo_x = t.iter().map(|p| p[0]).fold(x0, f64::min) - 0.02;
        let hi_x = t.iter().map(|p| p[0]).fold(x1, f64::max) + 0.02;
        let lo_y = t.iter().map(|p| p[1]).fold(y0, f64::min) - 0.02;
        let hi_y = t.iter().map(|p| p[1]).fold(y1, f64::max) + 0.09;
        let s = self.summary();
        let title = format!(
            "reachable table in the start view: {:.0} % every jaw direction, {:.0} % some, {:.0} % none",
            100.0 * s.in_view_every_direction_m2 / s.in_view_m2.max(1e-12),
            100.0 * s.in_view_some_direction_m2 / s.in_view_m2.max(1e-12),
            100.0 * s.in_view_unreachable_m2 / s.in_view_m2.max(1e-12),
        );
        let scale = (900.0 / (hi_x - lo_x)).min(700.0 / (hi_y - lo_y));
        let mut d = plotkit::Drawing::new(&title, lo_x, lo_y, hi_x, hi_y, scale);
        let step = self.options.step_m;
        let colour = |p: &ReachPoint| match (p.directions_reached, p.in_view) {
            (0, true) => "#d62728",
            (0, false) => "#f4c7c7",
            (k, true) if k == self.options.directions => "#2ca02c",
            (k, false) if k == self.options.directions => "#c7e9c0",
            (_, true) => "#ff9f1c",
            (_, false) => "#ffe0b0",
        };
        // One rectangle per run of equal colour along a row.
        let mut i = 0;
        while i < self.points.len() {
            let first = &self.points[i];
            let mut j = i + 1;
            while j < self.points.len()
                && self.points[j].table_xy_m[1] == first.table_xy_m[1]
                && colour(&self.points[j]) == colour(first)
            {
                j += 1;
            }
            let last = &self.points[j - 1];
            d.rect(
                (
                    first.table_xy_m[0] - 0.5 * step,
                    first.table_xy_m[1] - 0.5 * step,
                ),
                (last.table_xy_m[0] - first.table_xy_m[0] + step, step),
                colour(first),
                "none",
                None,
            );
            i = j;
        }
        d.polyline(&[(x0, y0), (x1, y0), (x1, y1), (x0, y1)], "#555555", true);
        let tray: Vec<(f64, f64)> = t.iter().map(|p| (p[0], p[1])).collect();
        d.polyline(&tray, "#1f77b4", true);
        d.text(t[0][0], t[0][1] - 0.015, "tray");
        // The view's outline: its grid points on the boundary of the in-view set.
        // Grid points sit at the extent's low corner + (k + ½)·step: k is the floor.
        let cell_of = |x: f64, y: f64| {
            (
                ((x - x0) / step).floor() as i64,
                ((y - y0) / step).floor() as i64,
            )
        };
        let seen: std::collections::HashSet<(i64, i64)> = self
            .points
            .iter()
            .filter(|p| p.in_view)
            .map(|p| cell_of(p.table_xy_m[0], p.table_xy_m[1]))
            .collect();
        for p in self.points.iter().filter(|p| p.in_view) {
            let [x, y] = p.table_xy_m;
            let (i, j) = cell_of(x, y);
            let h = 0.5 * step;
            for (di, dj, a, b) in [
                (-1, 0, (x - h, y - h), (x - h, y + h)),
                (1, 0, (x + h, y - h), (x + h, y + h)),
                (0, -1, (x - h, y - h), (x + h, y - h)),
                (0, 1, (x - h, y + h), (x + h, y + h)),
            ] {
                if !seen.contains(&(i + di, j + dj)) {
                    d.polyline(&[a, b], "#000000", false);
                }
            }
        }
        d.text(
            x0,
            y1 + 0.05,
            &format!(
                "green: every one of {} jaw directions, amber: some, red: none (object {:.0} mm high); pale: outside the start view (black outline); table frame, grid {:.0} mm",
                self.options.directions,
                1e3 * self.options.object_height_m,
                1e3 * step
            ),
        );
        d.text(
            x0,
            y1 + 0.025,
            &format!(
                "in view {:.3} m²: every direction {:.3} m², some {:.3} m², none {:.3} m²",
                s.in_view_m2,
                s.in_view_every_direction_m2,
                s.in_view_some_direction_m2,
                s.in_view_unreachable_m2
            ),
        );
        d.to_svg()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> Config {
        Config::from_toml_str("", std::path::Path::new("<defaults>")).expect("default config")
    }

    fn coarse() -> ReachOptions {
        ReachOptions {
            step_m: 0.04,
            directions: 6,
            ..ReachOptions::default()
        }
    }

    #[test]
    fn the_shipped_cell_reaches_most_of_its_start_view_and_the_areas_add_up() {
        let m = ReachMap::of_config(&cfg(), coarse()).unwrap();
        let s = m.summary();
        assert!(s.in_view_m2 > 0.05, "{s:?}");
        assert!(
            (s.in_view_some_direction_m2 + s.in_view_unreachable_m2 - s.in_view_m2).abs() < 1e-9
                && s.in_view_every_direction_m2 <= s.in_view_some_direction_m2,
            "{s:?}"
        );
        // Measured at 1 cm: 89 % (the view's corner farthest from the base is out of reach, and
        // the one nearest to it); a change of the cell that loses more of the view fails here.
        assert!(
            s.in_view_some_direction_m2 >= 0.85 * s.in_view_m2,
            "only {:.1} % of the start view is reachable: {s:?}",
            100.0 * s.in_view_some_direction_m2 / s.in_view_m2
        );
    }

    #[test]
    fn a_table_out_of_the_arms_reach_is_red_and_said_so() {
        let mut c = cfg();
        // 1.5 m further out along x: beyond the LBR4's 0.8 m reach.
        c.cell.table.t_base_table = rt_config::Pose::new([2.05, 0.25, 0.0], [0.0; 3]);
        let m = ReachMap::of_config(&c, coarse()).unwrap();
        assert!(m.points.iter().all(|p| p.directions_reached == 0));
        let svg = m.to_svg();
        assert!(svg.contains("#f4c7c7") || svg.contains("#d62728"));
        assert!(!svg.contains("#2ca02c") && !svg.contains("#c7e9c0"));
    }
}
