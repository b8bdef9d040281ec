//! The shipped cell's stations are reachable in the task's global configuration (the one of the
//! start configuration), so no task ever needs a configuration change.

use nalgebra::Point3;
use rt_config::Config;
use std::path::Path;
use supervisor::motion::sequence::down_pose;
use supervisor::motion::setup::planner;

fn config() -> Config {
    Config::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/tidyarm.toml")).unwrap()
}

#[test]
fn handover_pose_is_reachable_with_joint_margin() {
    let cfg = config();
    let p = planner(&cfg, None);
    let family =
        p.ik.family(&cfg.cell.t_base_handover.isometry(), p.gc)
            .unwrap_or_else(|e| panic!("{e}"));
    let (_, margin) = family
        .best()
        .expect("a feasible arm angle at the handover pose");
    assert!(margin > 0.2, "handover joint margin {margin} rad");
}

#[test]
fn every_tray_corner_is_reachable_at_travel_height_and_on_the_floor() {
    let cfg = config();
    let p = planner(&cfg, None);
    let tray = &cfg.cell.tray;
    let t = tray.t_base_tray.isometry();
    let inset = cfg.gripper.finger_thickness_m + 0.01;
    let (w, h) = (tray.size_m[0] - inset, tray.size_m[1] - inset);
    for (x, y) in [(inset, inset), (w, inset), (inset, h), (w, h)] {
        for z in [0.01, tray.travel_height_m] {
            let c = t * Point3::new(x, y, z);
            let pose = down_pose(&t, c.coords, 0.0);
            let family =
                p.ik.family(&pose, p.gc)
                    .unwrap_or_else(|e| panic!("tray ({x}, {y}, {z}): {e}"));
            assert!(
                family.best().is_some(),
                "no feasible arm angle over tray ({x}, {y}, {z})"
            );
        }
    }
}
