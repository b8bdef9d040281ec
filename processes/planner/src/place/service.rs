//! The `planner/place` server: boxes already on the tray + the new object's model → placement.
//! The planner keeps no state between requests: the engine is rebuilt from the request's boxes.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use shared_types::place::{
    CLEARANCE_CONFIG, CLEARANCE_GRIP_AXIS, CLEARANCE_INFLATE, GRIP_AXIS_X, GRIP_AXIS_Y,
    PLACE_MAX_BOXES, PlaceRequest, PlaceResponse, PlaceStatus, open_planner_place,
};

use super::cli::{EPS_M, resolve_method};
use super::geom::Axis;
use super::model::{ObjectModel, check_side, object_box, placement_poses};
use super::packer::{Clearance, Grip, Packer, PackerConfig, Placed};

fn axis_code(a: Axis) -> u32 {
    match a {
        Axis::X => GRIP_AXIS_X,
        Axis::Y => GRIP_AXIS_Y,
    }
}

fn pose7(t: &nalgebra::Isometry3<f64>) -> [f64; 7] {
    let v = t.translation.vector;
    let q = t.rotation.coords; // x, y, z, w
    [v.x, v.y, v.z, q.x, q.y, q.z, q.w]
}

fn error(id: u64, why: String) -> PlaceResponse {
    let mut r = PlaceResponse {
        request_id: id,
        status: PlaceStatus::Error as u32,
        ..PlaceResponse::default()
    };
    r.set_reason(&why);
    r
}

/// Answers one request (pure: no I/O), with the defaults of `cfg`.
pub fn handle(req: &PlaceRequest, cfg: &rt_config::Config) -> PlaceResponse {
    let t0 = Instant::now();
    let mut r = match handle_inner(req, cfg) {
        Ok(r) => r,
        Err(e) => error(req.request_id, format!("{e:#}")),
    };
    r.compute_ns = t0.elapsed().as_nanos() as u64;
    r
}

fn handle_inner(req: &PlaceRequest, cfg: &rt_config::Config) -> anyhow::Result<PlaceResponse> {
    let clearance = match req.clearance {
        CLEARANCE_CONFIG => cfg
            .place
            .clearance
            .parse::<Clearance>()
            .map_err(|e| anyhow::anyhow!("unable to use [place] clearance since {e}"))?,
        CLEARANCE_INFLATE => Clearance::Inflate,
        CLEARANCE_GRIP_AXIS => Clearance::GripAxis,
        c => anyhow::bail!(
            "unable to place since clearance code {c} is unknown (0 config, 1 inflate, 2 grip-axis)"
        ),
    };
    let name = req.method_name();
    let name = if name.is_empty() {
        cfg.place.method.clone()
    } else {
        name
    };
    let method = resolve_method(&name, clearance, cfg.place.mode == "skip")?;
    if req.n_placed as usize > PLACE_MAX_BOXES {
        anyhow::bail!(
            "unable to place since n_placed = {} exceeds {PLACE_MAX_BOXES}",
            req.n_placed
        );
    }
    let tray = cfg.cell.tray.size_m;
    let pc = PackerConfig {
        tray_w: tray[0],
        tray_h: tray[1],
        gap: cfg.gripper.finger_thickness_m + cfg.place.regrasp_margin_m,
        clearance,
        rim: cfg.cell.tray.rim,
        method,
        eps: EPS_M,
    };
    pc.check()?;
    let mut packer = Packer::new(pc);
    for (i, b) in req.placed().iter().enumerate() {
        for (f, v) in [("x_m", b.x_m), ("y_m", b.y_m)] {
            if !v.is_finite() {
                anyhow::bail!("unable to place since placed box {i} has {f} = {v}");
            }
        }
        check_side("w_m", b.w_m).with_context(|| format!("placed box {i}"))?;
        check_side("h_m", b.h_m).with_context(|| format!("placed box {i}"))?;
        let grip_axis = match b.grip_axis {
            GRIP_AXIS_X => Axis::X,
            GRIP_AXIS_Y => Axis::Y,
            c => anyhow::bail!(
                "unable to place since placed box {i} has grip_axis code {c} (0 x, 1 y)"
            ),
        };
        packer.add_existing(&Placed {
            x: b.x_m,
            y: b.y_m,
            w: b.w_m,
            h: b.h_m,
            rotated: false,
            grip_axis,
        });
    }
    let o = &req.object;
    let model = ObjectModel {
        center_m: o.center_m,
        size_m: o.size_m,
        angle_rad: o.angle_rad,
        grasp_point_m: o.grasp_point_m,
        grasp_yaw_rad: o.grasp_yaw_rad,
        grasp_height_m: o.grasp_height_m,
    };
    let ob = object_box(&model)?;
    let mut r = PlaceResponse {
        request_id: req.request_id,
        ..PlaceResponse::default()
    };
    match packer.insert(ob.w_m, ob.h_m, Grip::Fixed(ob.grip_axis)) {
        None => {
            r.status = PlaceStatus::TrayFull as u32;
            r.w_m = ob.w_m;
            r.h_m = ob.h_m;
            r.grip_axis = axis_code(ob.grip_axis);
            r.utilisation = packer.utilisation();
            r.set_reason("tray full: the object's box fits in no free space");
        }
        Some(p) => {
            let t_base_tray = cfg.cell.tray.t_base_tray.isometry();
            let poses = placement_poses(
                &ob,
                o.grasp_height_m,
                &p,
                &t_base_tray,
                cfg.cell.tray.travel_height_m,
            );
            r.status = PlaceStatus::Placed as u32;
            r.x_m = p.x;
            r.y_m = p.y;
            r.w_m = p.w;
            r.h_m = p.h;
            r.rotated = p.rotated as u32;
            r.grip_axis = axis_code(p.grip_axis);
            r.object_turn_rad = poses.object_turn_rad;
            r.tcp_in_tray_m = poses.tcp_in_tray_m;
            r.yaw_in_tray_rad = poses.yaw_in_tray_rad;
            r.place_pose = pose7(&poses.place);
            r.approach_pose = pose7(&poses.approach);
            r.utilisation = packer.utilisation();
        }
    }
    Ok(r)
}

/// Serves `planner/place` until `stop` is set (polling every millisecond).
pub fn run(
    iceoryx_cfg: &iceoryx2::config::Config,
    cfg: &rt_config::Config,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let node = shared_types::ipc::create_node(iceoryx_cfg, "planner-place")?;
    let svc = open_planner_place(&node)?;
    let server = svc
        .server_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("unable to create the planner/place server since {e:?}"))?;
    tracing::info!("planner/place: serving");
    while !stop.load(Ordering::Relaxed) {
        let mut busy = false;
        while let Some(active) = server
            .receive()
            .map_err(|e| anyhow::anyhow!("unable to receive a planner/place request since {e:?}"))?
        {
            busy = true;
            let resp = handle(active.payload(), cfg);
            tracing::debug!(
                id = resp.request_id,
                status = resp.status,
                "planner/place answered"
            );
            if let Err(e) = active.send_copy(resp) {
                tracing::warn!("planner/place: unable to send the response since {e:?}");
            }
        }
        if !busy {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    Ok(())
}
