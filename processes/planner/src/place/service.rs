//! The `planner/place` server: boxes already on the tray + the new object's model → placement
//! (the online rule), or + a whole set of objects → the set plan ([`super::set::plan_set`]).
//! The planner keeps no state between requests: the engine is rebuilt from the request's boxes.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use shared_types::place::{
    CLEARANCE_CONFIG, CLEARANCE_GRIP_AXIS, CLEARANCE_INFLATE, GRIP_AXIS_X, GRIP_AXIS_Y, PICK_NONE,
    PLACE_KIND_ONE, PLACE_KIND_SET, PLACE_KIND_SET_GRIPPED, PLACE_MAX_BOXES, PLACE_SET_MAX_BOXES,
    PlaceObject, PlaceRequest, PlaceResponse, PlaceStatus, SetSlot, open_planner_place,
};

use super::cli::{EPS_M, resolve_method};
use super::geom::Axis;
use super::model::{ObjectBox, ObjectModel, check_side, object_box, placement_poses};
use super::packer::{Clearance, Grip, Packer, PackerConfig, Placed};
use super::set::{SetBox, plan_set};

fn axis_code(a: Axis) -> u32 {
    match a {
        Axis::X => GRIP_AXIS_X,
        Axis::Y => GRIP_AXIS_Y,
    }
}

fn axis_of(code: u32, what: &str) -> anyhow::Result<Axis> {
    match code {
        GRIP_AXIS_X => Ok(Axis::X),
        GRIP_AXIS_Y => Ok(Axis::Y),
        c => anyhow::bail!("unable to place since {what} has grip_axis code {c} (0 x, 1 y)"),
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
    let mut existing = Vec::with_capacity(req.placed().len());
    for (i, b) in req.placed().iter().enumerate() {
        for (f, v) in [("x_m", b.x_m), ("y_m", b.y_m)] {
            if !v.is_finite() {
                anyhow::bail!("unable to place since placed box {i} has {f} = {v}");
            }
        }
        check_side("w_m", b.w_m).with_context(|| format!("placed box {i}"))?;
        check_side("h_m", b.h_m).with_context(|| format!("placed box {i}"))?;
        existing.push(Placed {
            x: b.x_m,
            y: b.y_m,
            w: b.w_m,
            h: b.h_m,
            rotated: false,
            grip_axis: axis_of(b.grip_axis, &format!("placed box {i}"))?,
        });
    }
    let mut r = PlaceResponse {
        request_id: req.request_id,
        ..PlaceResponse::default()
    };
    match req.kind {
        PLACE_KIND_ONE => {
            let ob = object_box(&model_of(&req.object))?;
            let mut packer = Packer::new(pc);
            for e in &existing {
                packer.add_existing(e);
            }
            match packer.insert(ob.w_m, ob.h_m, Grip::Fixed(ob.grip_axis)) {
                None => tray_full(&mut r, &ob, packer.utilisation()),
                Some(p) => placed(&mut r, &ob, &req.object, &p, packer.utilisation(), cfg),
            }
        }
        PLACE_KIND_SET | PLACE_KIND_SET_GRIPPED => {
            let gripped = req.kind == PLACE_KIND_SET_GRIPPED;
            if req.n_set as usize > PLACE_SET_MAX_BOXES {
                anyhow::bail!(
                    "unable to plan the set since n_set = {} exceeds {PLACE_SET_MAX_BOXES}",
                    req.n_set
                );
            }
            let ob = if gripped {
                Some(object_box(&model_of(&req.object))?)
            } else {
                None
            };
            let mut boxes: Vec<SetBox> = ob
                .iter()
                .map(|o| SetBox {
                    w: o.w_m,
                    h: o.h_m,
                    grip: o.grip_axis,
                })
                .collect();
            for (i, o) in req.set().iter().enumerate() {
                let b = object_box(&model_of(o)).with_context(|| format!("set object {i}"))?;
                boxes.push(SetBox {
                    w: b.w_m,
                    h: b.h_m,
                    grip: b.grip_axis,
                });
            }
            let plan = plan_set(pc, &existing, &boxes, gripped.then_some(0), None)?;
            let off = gripped as usize;
            r.n_set = req.set().len() as u32;
            r.n_set_placed = (plan.n_placed - plan.slots[..off].iter().flatten().count()) as u32;
            r.set_proved = plan.proved as u32;
            r.set_complete = plan.complete as u32;
            r.set_piece_m2 = plan.largest_piece;
            r.set_nodes = plan.nodes;
            for (k, slot) in plan.slots[off..].iter().enumerate() {
                let pick = plan
                    .order
                    .iter()
                    .position(|&o| o == k + off)
                    .map_or(PICK_NONE, |p| p as u32);
                r.set[k] = match slot {
                    Some(p) => SetSlot {
                        x_m: p.x,
                        y_m: p.y,
                        w_m: p.w,
                        h_m: p.h,
                        placed: 1,
                        rotated: p.rotated as u32,
                        grip_axis: axis_code(p.grip_axis),
                        pick,
                    },
                    None => SetSlot {
                        w_m: boxes[k + off].w,
                        h_m: boxes[k + off].h,
                        grip_axis: axis_code(boxes[k + off].grip),
                        pick: PICK_NONE,
                        ..SetSlot::default()
                    },
                };
            }
            let proof = if plan.proved { "proved" } else { "not proved" };
            match (ob, plan.slots.first().copied().flatten()) {
                (Some(ob), Some(p)) if gripped => {
                    placed(&mut r, &ob, &req.object, &p, plan.utilisation, cfg);
                    if r.n_set_placed < r.n_set {
                        r.set_reason(&format!(
                            "{} of the {} other objects fit beside it ({proof})",
                            r.n_set_placed, r.n_set
                        ));
                    }
                }
                (Some(ob), _) => {
                    tray_full(&mut r, &ob, plan.utilisation);
                    r.n_set_placed = 0;
                }
                (None, _) => {
                    r.utilisation = plan.utilisation;
                    if r.n_set_placed == r.n_set {
                        r.status = PlaceStatus::Placed as u32;
                    } else {
                        r.status = PlaceStatus::TrayFull as u32;
                        r.set_reason(&format!(
                            "tray full: {} of the {} objects fit ({proof})",
                            r.n_set_placed, r.n_set
                        ));
                    }
                }
            }
        }
        k => anyhow::bail!(
            "unable to place since request kind {k} is unknown (0 one object, 1 set, 2 gripped + set)"
        ),
    }
    Ok(r)
}

fn model_of(o: &PlaceObject) -> ObjectModel {
    ObjectModel {
        center_m: o.center_m,
        size_m: o.size_m,
        angle_rad: o.angle_rad,
        grasp_point_m: o.grasp_point_m,
        grasp_yaw_rad: o.grasp_yaw_rad,
        grasp_height_m: o.grasp_height_m,
    }
}

fn tray_full(r: &mut PlaceResponse, ob: &ObjectBox, utilisation: f64) {
    r.status = PlaceStatus::TrayFull as u32;
    r.w_m = ob.w_m;
    r.h_m = ob.h_m;
    r.grip_axis = axis_code(ob.grip_axis);
    r.utilisation = utilisation;
    r.set_reason("tray full: the object's box fits in no free space");
}

/// Fills the single placement (and its gripper poses) of the request's object.
fn placed(
    r: &mut PlaceResponse,
    ob: &ObjectBox,
    o: &PlaceObject,
    p: &Placed,
    utilisation: f64,
    cfg: &rt_config::Config,
) {
    let t_base_tray = cfg.cell.tray.t_base_tray.isometry();
    let poses = placement_poses(
        ob,
        o.grasp_height_m,
        p,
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
    r.utilisation = utilisation;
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
