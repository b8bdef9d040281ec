//! `planner grasp`: plan one frame (or two) from files, write `grasp.json` (also to stdout) and
//! `overlay.png`.

use super::plan::{self, Frame, Method, Params};
use crate::vision::camera::{Camera, CameraJson};
use crate::vision::{image, model, overlay};
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// Arguments of `planner grasp`.
#[derive(Debug, clap::Args)]
pub struct GraspArgs {
    /// The tidyarm configuration.
    #[arg(long, default_value = "config/tidyarm.toml")]
    pub config: PathBuf,
    /// The 640×480 frame (PNG).
    #[arg(long)]
    pub image: PathBuf,
    /// `truth.json` of the renderer: only its `camera` object is read.
    #[arg(
        long,
        conflicts_with = "camera_pose",
        required_unless_present = "camera_pose"
    )]
    pub truth: Option<PathBuf>,
    /// A JSON file holding a `camera` object (fx, fy, cx, cy, dist[5], T_base_camera[16]).
    #[arg(long)]
    pub camera_pose: Option<PathBuf>,
    /// A second frame from a camera pose a known baseline away (object heights from parallax).
    #[arg(long, requires = "camera_pose2")]
    pub image2: Option<PathBuf>,
    /// The camera of the second frame (a `camera` object, as for `--camera-pose`).
    #[arg(long, requires = "image2")]
    pub camera_pose2: Option<PathBuf>,
    /// Which planner.
    #[arg(long, value_enum, default_value = "improved")]
    pub method: Method,
    /// Use the intrinsics of the camera file instead of the calibrated `[camera]` of the config
    /// (the pose always comes from the file).
    #[arg(long)]
    pub file_intrinsics: bool,
    /// Output folder for grasp.json and overlay.png.
    #[arg(long)]
    pub out: PathBuf,
}

/// Builds the planner's camera for a frame from a camera file.
pub fn camera_from_file(
    cfg: &rt_config::Config,
    path: &Path,
    file_intrinsics: bool,
) -> Result<Camera> {
    let mut json = CameraJson::from_file(path)?;
    if !file_intrinsics {
        let c = &cfg.camera;
        json.fx = c.fx;
        json.fy = c.fy;
        json.cx = c.cx;
        json.cy = c.cy;
        json.dist = c.dist;
    }
    let cam = Camera::new(
        &json,
        cfg.cell.table.t_base_table.isometry(),
        image::WIDTH as u32,
        image::HEIGHT as u32,
        &path.display().to_string(),
    )?;
    Ok(cam)
}

/// Runs `planner grasp`.
pub fn run(a: &GraspArgs) -> Result<()> {
    let cfg = rt_config::Config::load(&a.config)?;
    let params = Params::from_config(&cfg);
    let gray = image::load_gray(&a.image)?;
    let cam_file = a
        .truth
        .as_ref()
        .or(a.camera_pose.as_ref())
        .context("--truth or --camera-pose is required")?;
    let cam = camera_from_file(&cfg, cam_file, a.file_intrinsics)?;
    let second = match (&a.image2, &a.camera_pose2) {
        (Some(i2), Some(c2)) => Some((
            image::load_gray(i2)?,
            camera_from_file(&cfg, c2, a.file_intrinsics)?,
        )),
        _ => None,
    };
    let f2 = second.as_ref().map(|(g, c)| Frame { gray: g, camera: c });
    let p = plan::plan(
        &params,
        a.method,
        Frame {
            gray: &gray,
            camera: &cam,
        },
        f2,
    )?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("unable to create {}", a.out.display()))?;
    let text = serde_json::to_string_pretty(&p)?;
    std::fs::write(a.out.join("grasp.json"), &text)?;
    println!("{text}");
    // overlay: contours again (modelling is cheap and keeps GraspPlan free of pixel lists)
    let mut mt = model::ModelTimings::default();
    let models = model::model_objects(&gray, &params.grasp, &mut mt)?;
    let contours: Vec<_> = models.into_iter().map(|m| m.contour).collect();
    let img = overlay::draw(&gray, &p, &contours)?;
    overlay::write_png(&a.out.join("overlay.png"), &img)?;
    match &p.selected {
        Some(s) => tracing::info!(
            "planner grasp: {} object(s); selected object {} at ({:.4}, {:.4}) m yaw {:.3} rad; {:.2} ms",
            p.objects.len(),
            s.object_index,
            s.x_m,
            s.y_m,
            s.yaw_rad,
            p.timings_ms.total_ms
        ),
        None => tracing::info!(
            "planner grasp: {} object(s); no grasp: {}",
            p.objects.len(),
            p.reason.as_deref().unwrap_or("")
        ),
    }
    Ok(())
}
