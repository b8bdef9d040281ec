//! The wrist-camera renderer (issue 3 §2, grasp-judge.md §4): per-pixel ray casting with
//! supersampling over the extruded objects and the table, seen by the simulator's **true** camera
//! (`[sim.camera]`: intrinsics, Brown–Conrady distortion, hand-eye on the flange), posed by the
//! LBR4 forward kinematics, with every photometric effect of §4.2 switchable from the scenario's
//! `[scene] effects`.
//!
//! Library use (the planner's evaluation does this):
//! ```no_run
//! # fn f(cfg: &rt_config::Config, scene: &robot_sim::scene::Scene) {
//! use robot_sim::render::{self, RenderOptions};
//! let cam = render::camera_pose_from_joints(cfg, &cfg.cell.start_q_rad);   // T_base_camera
//! let (image, truth) = render::render(cfg, scene, &cam, &RenderOptions::default());
//! image.write_png("frame.png".as_ref()).unwrap();
//! println!("{}", serde_json::to_string_pretty(&truth).unwrap());
//! # }
//! ```
//! `image` is 8-bit grey, row-major, `width × height` (stride = width). `truth` is the contract
//! of issue 3 §2 (`truth.json`).

pub mod camera;
pub mod cli;
pub mod photometry;
pub mod publish;
#[cfg(test)]
mod tests;
pub mod tracer;

use std::path::Path;

use nalgebra::{Isometry3, Matrix4, Point3};
use serde::{Deserialize, Serialize};

pub use camera::CameraModel;

use crate::scene::{Effects, Scene, TopProfile};
use photometry::{gauss, mix64};
use tracer::{Surface, TRAY_OBJECT, Tracer};

/// The simulated sensor and render quality (config `[sim.camera.sensor]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorModel {
    /// Supersampling per axis (4 → 16 rays per pixel).
    pub supersample: u32,
    /// Fraction of light that is ambient (not shadowed, not shaded).
    pub ambient: f64,
    /// Radiance → linear signal scale (1 = albedo 1 under the light at full scale).
    pub exposure: f64,
    /// Full-well capacity (electrons at full scale): shot noise.
    pub full_well_e: f64,
    /// Read noise (8-bit DN, linear domain).
    pub read_noise_dn: f64,
    /// Photo-response non-uniformity (σ of the per-pixel gain).
    pub prnu: f64,
    /// Tone-curve exponent (output = signal^(1/γ)).
    pub gamma: f64,
    /// Brightness lost in the image corners when vignetting is on.
    pub vignetting_corner_loss: f64,
}

impl Default for SensorModel {
    fn default() -> Self {
        SensorModel {
            supersample: 4,
            ambient: 0.25,
            exposure: 1.0,
            full_well_e: 10_000.0,
            read_noise_dn: 2.0,
            prnu: 0.01,
            gamma: 2.2,
            vignetting_corner_loss: 0.3,
        }
    }
}

/// Per-pixel surface codes of [`Rendered::surfaces`].
pub const SURF_NONE: u8 = 0;
pub const SURF_TABLE: u8 = 1;
pub const SURF_TOP: u8 = 2;
pub const SURF_BOTTOM: u8 = 3;
pub const SURF_WALL: u8 = 4;

/// Mean linear signal auto-exposure aims at (≈ 150 DN after the tone curve).
pub const AUTO_EXPOSURE_TARGET: f64 = 0.35;

/// Everything the renderer needs besides the scene and the camera pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderSetup {
    /// The true camera (intrinsics + distortion).
    pub camera: CameraModel,
    pub sensor: SensorModel,
    /// Pickup-table frame in base coordinates.
    pub t_base_table: Isometry3<f64>,
    /// The tray's floor, if it is drawn.
    pub tray: Option<TrayLook>,
}

/// How the tray looks: its floor, a slab from the table plane up to the tray frame's floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrayLook {
    /// Tray frame (minimum corner of the floor) in base coordinates.
    pub t_base_tray: Isometry3<f64>,
    pub size_m: [f64; 2],
    /// Grey level of the floor and its sides, 0..1.
    pub albedo: f64,
}

impl RenderSetup {
    /// From the config: the simulator's true camera `[sim.camera]`, true table and tray
    /// (`[sim.truth]`, else `[cell.table]`, `[cell.tray]`; the tray with `[cell.tray]` size
    /// and albedo).
    pub fn from_config(cfg: &rt_config::Config) -> RenderSetup {
        let c = &cfg.sim.camera;
        RenderSetup {
            camera: camera_model(c),
            sensor: sensor_model(c),
            t_base_table: cfg.true_t_base_table(),
            tray: Some(TrayLook {
                t_base_tray: cfg.true_t_base_tray(),
                size_m: cfg.cell.tray.size_m,
                albedo: cfg.cell.tray.albedo,
            }),
        }
    }
}

/// A config camera as a [`CameraModel`].
pub fn camera_model(c: &rt_config::CameraConfig) -> CameraModel {
    CameraModel {
        width: c.width,
        height: c.height,
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
        dist: c.dist,
    }
}

/// A config camera's sensor as a [`SensorModel`].
pub fn sensor_model(c: &rt_config::CameraConfig) -> SensorModel {
    let s = &c.sensor;
    SensorModel {
        supersample: s.supersample,
        ambient: s.ambient,
        exposure: s.exposure,
        full_well_e: s.full_well_e,
        read_noise_dn: s.read_noise_dn,
        prnu: s.prnu,
        gamma: s.gamma,
        vignetting_corner_loss: s.vignetting_corner_loss,
    }
}

/// T_base_camera of the simulator's true camera for measured joints `q`
/// (FK to the flange × the true hand-eye transform).
pub fn camera_pose_from_joints(cfg: &rt_config::Config, q: &[f64; 7]) -> Isometry3<f64> {
    let arm = shared_types::kinematics::Lbr4::default();
    arm.fk_flange(q) * cfg.sim.camera.t_flange_camera.isometry()
}

/// Per-call options.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RenderOptions {
    /// Seed of this frame's temporal noise (combine with the scene seed); e.g. the frame number.
    pub frame_seed: u64,
    /// Worker threads; 0 = all available cores.
    pub threads: usize,
    /// Override the scene's effects (None = `scene.effects`).
    pub effects: Option<Effects>,
}

/// An 8-bit grey image, row-major, stride = width.
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl GrayImage {
    pub fn get(&self, u: u32, v: u32) -> u8 {
        self.data[(v * self.width + u) as usize]
    }
    /// Write as an 8-bit grey PNG.
    pub fn write_png(&self, path: &Path) -> std::io::Result<()> {
        write_png_gray(path, self.width, self.height, &self.data)
    }
}

/// Write an 8-bit grey PNG.
pub fn write_png_gray(path: &Path, w: u32, h: u32, data: &[u8]) -> std::io::Result<()> {
    let f = std::fs::File::create(path)?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), w, h);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut wr = enc.write_header().map_err(std::io::Error::other)?;
    wr.write_image_data(data).map_err(std::io::Error::other)?;
    Ok(())
}

/// `truth.json` (issue 3 §2; a contract — extra keys are additions).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    pub image: TruthImage,
    pub camera: TruthCamera,
    pub objects: Vec<TruthObject>,
    /// Pickup-table frame in base coordinates, row-major 4×4.
    #[serde(rename = "T_base_table")]
    pub t_base_table: [f64; 16],
    /// The effects the frame was rendered with.
    pub effects: TruthEffects,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthImage {
    pub width: u32,
    pub height: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthCamera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// The true camera's k1, k2, p1, p2, k3.
    pub dist: [f64; 5],
    /// Whether `dist` was applied to this frame (the `distortion` effect).
    pub distortion_applied: bool,
    /// Camera (OpenCV axes) → base, row-major 4×4.
    #[serde(rename = "T_base_camera")]
    pub t_base_camera: [f64; 16],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthObject {
    pub name: String,
    pub height_m: f64,
    /// Outer ring of the footprint, table frame (CCW).
    pub polygon_table_m: Vec<[f64; 2]>,
    /// Holes of the footprint, table frame.
    #[serde(default)]
    pub holes_table_m: Vec<Vec<[f64; 2]>>,
    /// The top outline (outer ring at z = h) in base coordinates.
    pub top_outline_base_m: Vec<[f64; 3]>,
    /// Projected top / bottom outlines in pixels (null entries behind the camera).
    pub top_outline_px: Vec<[f64; 2]>,
    pub bottom_outline_px: Vec<[f64; 2]>,
    /// Pixels whose area is at least half covered by this object.
    pub visible_px: u64,
    /// Centre of mass, table frame.
    #[serde(default)]
    pub com_table_m: [f64; 3],
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthEffects {
    pub shading: bool,
    pub shadows: bool,
    pub specular: bool,
    pub vignetting: bool,
    pub texture: bool,
    pub noise: bool,
    pub gamma: bool,
    pub distortion: bool,
    pub blur_px: f64,
    pub auto_exposure: bool,
    pub motion_blur_px: f64,
    pub motion_blur_dir_rad: f64,
    /// The exposure the frame was taken with (auto-exposure changes it).
    pub exposure: f64,
    pub supersample: u32,
}

/// Row-major 16 numbers of an isometry.
pub fn iso_to_row_major(t: &Isometry3<f64>) -> [f64; 16] {
    let m: Matrix4<f64> = t.to_homogeneous();
    let mut out = [0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            out[r * 4 + c] = m[(r, c)];
        }
    }
    out
}

/// Row-major 16 numbers → isometry (the rotation is re-orthonormalised).
pub fn iso_from_row_major(v: &[f64; 16]) -> Isometry3<f64> {
    let m = nalgebra::Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
    let rot = nalgebra::Rotation3::from_matrix(&m);
    Isometry3::from_parts(
        nalgebra::Translation3::new(v[3], v[7], v[11]),
        nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// Everything one render produces.
#[derive(Debug, Clone)]
pub struct Rendered {
    pub image: GrayImage,
    /// Per pixel: 0 = table/background, i + 1 = object i covers at least half of the pixel.
    pub labels: Vec<u16>,
    /// Per pixel, the surface most of its rays hit: [`SURF_NONE`], [`SURF_TABLE`], [`SURF_TOP`],
    /// [`SURF_BOTTOM`] or [`SURF_WALL`].
    pub surfaces: Vec<u8>,
    pub truth: Truth,
}

/// Render with the setup taken from the config (see the module docs).
pub fn render(
    cfg: &rt_config::Config,
    scene: &Scene,
    t_base_camera: &Isometry3<f64>,
    opts: &RenderOptions,
) -> (GrayImage, Truth) {
    let r = render_with(&RenderSetup::from_config(cfg), scene, t_base_camera, opts);
    (r.image, r.truth)
}

struct Frame<'a> {
    setup: &'a RenderSetup,
    scene: &'a Scene,
    fx: Effects,
    tracer: Tracer,
    cam_o: [f64; 3],
    rot: [[f64; 3]; 3],
    /// undistorted normalised coordinates at pixel corners, (W+1)×(H+1)
    corner_map: Option<Vec<[f64; 2]>>,
    light_samples: Vec<[f64; 3]>,
    half_extent: Vec<[f64; 2]>,
    light_h2: f64,
}

/// Render with an explicit setup.
pub fn render_with(
    setup: &RenderSetup,
    scene: &Scene,
    t_base_camera: &Isometry3<f64>,
    opts: &RenderOptions,
) -> Rendered {
    let fx = opts.effects.unwrap_or(scene.effects);
    let cam = if fx.distortion {
        setup.camera
    } else {
        setup.camera.without_distortion()
    };
    let (w, h) = (cam.width as usize, cam.height as usize);
    let t_table_camera = setup.t_base_table.inverse() * t_base_camera;
    let o = t_table_camera.translation.vector;
    let rm = t_table_camera.rotation.to_rotation_matrix();
    let mut rot = [[0.0; 3]; 3];
    for (r, row) in rot.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = rm[(r, c)];
        }
    }
    let corner_map = if cam.has_distortion() {
        let mut m = Vec::with_capacity((w + 1) * (h + 1));
        for v in 0..=h {
            for u in 0..=w {
                let (x, y) = cam.pixel_to_normalised(u as f64 - 0.5, v as f64 - 0.5);
                m.push([x, y]);
            }
        }
        Some(m)
    } else {
        None
    };
    let ss = setup.sensor.supersample.max(1) as usize;
    let n_ls = (ss * ss).max(1);
    let l = scene.light;
    let light_samples = (0..n_ls)
        .map(|k| {
            if !fx.shadows || l.radius_m <= 0.0 {
                return l.pos_m;
            }
            let r = l.radius_m * ((k as f64 + 0.5) / n_ls as f64).sqrt();
            let a = k as f64 * 2.399_963_229_728_653;
            [
                l.pos_m[0] + r * a.cos(),
                l.pos_m[1] + r * a.sin(),
                l.pos_m[2],
            ]
        })
        .collect();
    let half_extent = scene
        .objects
        .iter()
        .map(|ob| {
            let b = crate::scene::geom::bounds(&ob.outer_obj_m);
            [0.5 * (b[2] - b[0]), 0.5 * (b[3] - b[1])]
        })
        .collect();
    let frame = Frame {
        setup,
        scene,
        fx,
        tracer: match &setup.tray {
            Some(t) => Tracer::new(scene)
                .with_tray(&(setup.t_base_table.inverse() * t.t_base_tray), t.size_m),
            None => Tracer::new(scene),
        },
        cam_o: [o.x, o.y, o.z],
        rot,
        corner_map,
        light_samples,
        half_extent,
        light_h2: l.pos_m[2] * l.pos_m[2],
    };

    // --- ray casting, rows interleaved over the worker threads ---
    let threads = if opts.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        opts.threads
    };
    let mut radiance = vec![0f32; w * h];
    let mut labels = vec![0u16; w * h];
    let mut surfaces = vec![0u8; w * h];
    {
        type Rows<'a> = Vec<(usize, &'a mut [f32], &'a mut [u16], &'a mut [u8])>;
        let mut work: Vec<Rows> = (0..threads).map(|_| Vec::new()).collect();
        for (y, ((rr, lr), sr)) in radiance
            .chunks_mut(w)
            .zip(labels.chunks_mut(w))
            .zip(surfaces.chunks_mut(w))
            .enumerate()
        {
            work[y % threads].push((y, rr, lr, sr));
        }
        let frame = &frame;
        // pass 1: one ray through every pixel centre
        let mut centres = vec![Sample::default(); w * h];
        {
            let mut cwork: Vec<Vec<(usize, &mut [Sample])>> =
                (0..threads).map(|_| Vec::new()).collect();
            for (y, row) in centres.chunks_mut(w).enumerate() {
                cwork[y % threads].push((y, row));
            }
            std::thread::scope(|s| {
                for rows in cwork {
                    s.spawn(move || {
                        for (y, row) in rows {
                            frame.centre_row(y, &cam, row);
                        }
                    });
                }
            });
        }
        // pass 2: pixels whose centre ray agrees with its 4 neighbours keep it; the others
        // (edges, shadow borders, highlights' rims) get the full supersampling grid
        let centres = &centres;
        std::thread::scope(|s| {
            for rows in work {
                s.spawn(move || {
                    for (y, rr, lr, sr) in rows {
                        frame.render_row(y, &cam, centres, rr, lr, sr);
                    }
                });
            }
        });
    }

    // --- sensor pipeline ---
    let sensor = &setup.sensor;
    if fx.blur_px > 0.0 {
        photometry::gaussian_blur(&mut radiance, w, h, fx.blur_px);
    }
    if fx.motion_blur_px > 0.0 {
        photometry::line_blur(
            &mut radiance,
            w,
            h,
            fx.motion_blur_px,
            fx.motion_blur_dir_rad,
        );
    }
    let vig_a = {
        let (x, y) = cam.pixel_to_normalised(-0.5, -0.5);
        let c4 = (1.0 / (1.0 + x * x + y * y)).powi(2);
        if 1.0 - c4 > 1e-9 {
            sensor.vignetting_corner_loss / (1.0 - c4)
        } else {
            0.0
        }
    };
    let noise_seed = mix64(scene.seed ^ mix64(opts.frame_seed.wrapping_add(0xF00D)));
    let exposure = if fx.auto_exposure {
        // mean linear signal → AUTO_EXPOSURE_TARGET, within ±2 stops of the set exposure
        let mean = radiance.iter().map(|&r| r as f64).sum::<f64>() / radiance.len().max(1) as f64;
        if mean > 1e-9 {
            (AUTO_EXPOSURE_TARGET / mean).clamp(0.25 * sensor.exposure, 4.0 * sensor.exposure)
        } else {
            sensor.exposure
        }
    } else {
        sensor.exposure
    };
    let mut data = vec![0u8; w * h];
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let mut s = radiance[i] as f64 * exposure;
            if fx.vignetting {
                let (x, y) = match &frame.corner_map {
                    Some(_) => cam.pixel_to_normalised(u as f64, v as f64),
                    None => ((u as f64 - cam.cx) / cam.fx, (v as f64 - cam.cy) / cam.fy),
                };
                let c4 = (1.0 / (1.0 + x * x + y * y)).powi(2);
                s *= 1.0 - vig_a * (1.0 - c4);
            }
            if fx.noise {
                let prnu = 1.0 + sensor.prnu * gauss(mix64(0xC0FF_EE00 ^ i as u64));
                let e = (s * sensor.full_well_e * prnu).max(0.0);
                let hsh = mix64(noise_seed ^ (i as u64).wrapping_mul(0x2545_F491_4F6C_DD1D));
                let e = e + e.sqrt() * gauss(hsh);
                s = e / sensor.full_well_e + sensor.read_noise_dn / 255.0 * gauss(mix64(hsh));
            }
            let s = s.clamp(0.0, 1.0);
            let out = if fx.gamma {
                s.powf(1.0 / sensor.gamma)
            } else {
                s
            };
            data[i] = (out * 255.0).round().clamp(0.0, 255.0) as u8;
        }
    }

    let truth = make_truth(setup, scene, &cam, fx, t_base_camera, &labels, exposure);
    Rendered {
        image: GrayImage {
            width: cam.width,
            height: cam.height,
            data,
        },
        labels,
        surfaces,
        truth,
    }
}

impl Frame<'_> {
    /// One ray through pixel (u, v) at sub-pixel offset (fu, fv) in [0, 1).
    #[inline]
    fn sample(&self, cam: &CameraModel, u: usize, v: usize, fu: f64, fv: f64, k: usize) -> Sample {
        let (x, y) = match &self.corner_map {
            Some(m) => {
                let c = cam.width as usize + 1;
                let a = m[v * c + u];
                let b = m[v * c + u + 1];
                let cc = m[(v + 1) * c + u];
                let d = m[(v + 1) * c + u + 1];
                let x0 = a[0] + (b[0] - a[0]) * fu;
                let x1 = cc[0] + (d[0] - cc[0]) * fu;
                let y0 = a[1] + (b[1] - a[1]) * fu;
                let y1 = cc[1] + (d[1] - cc[1]) * fu;
                (x0 + (x1 - x0) * fv, y0 + (y1 - y0) * fv)
            }
            None => (
                (u as f64 - 0.5 + fu - cam.cx) / cam.fx,
                (v as f64 - 0.5 + fv - cam.cy) / cam.fy,
            ),
        };
        let r = &self.rot;
        let d = [
            r[0][0] * x + r[0][1] * y + r[0][2],
            r[1][0] * x + r[1][1] * y + r[1][2],
            r[2][0] * x + r[2][1] * y + r[2][2],
        ];
        self.shade(&d, k % self.light_samples.len())
    }

    /// Adaptive supersampling, pass 1: the pixel-centre ray of every pixel of row `v`.
    fn centre_row(&self, v: usize, cam: &CameraModel, row: &mut [Sample]) {
        let nl = self.light_samples.len();
        let w = row.len();
        for (u, s) in row.iter_mut().enumerate() {
            let rot_k = (mix64((v * w + u) as u64) % nl as u64) as usize;
            *s = self.sample(cam, u, v, 0.5, 0.5, rot_k);
        }
    }

    /// Adaptive supersampling, pass 2: a pixel whose centre ray hit the same surface of the same
    /// object with the same shadow visibility as its 4 neighbours' keeps it; the others get the
    /// full ss×ss grid.
    fn render_row(
        &self,
        v: usize,
        cam: &CameraModel,
        centres: &[Sample],
        out: &mut [f32],
        lab: &mut [u16],
        surf: &mut [u8],
    ) {
        let ss = self.setup.sensor.supersample.max(1) as usize;
        let inv = 1.0 / ss as f64;
        let n = (ss * ss) as f32;
        let nl = self.light_samples.len();
        let w = out.len();
        let h = centres.len() / w.max(1);
        for u in 0..w {
            let rot_k = (mix64((v * w + u) as u64) % nl as u64) as usize;
            let c = centres[v * w + u];
            let same = |uu: usize, vv: usize| centres[vv * w + uu].key == c.key;
            let uniform = (u == 0 || same(u - 1, v))
                && (u + 1 == w || same(u + 1, v))
                && (v == 0 || same(u, v - 1))
                && (v + 1 == h || same(u, v + 1));
            if ss == 1 || uniform {
                out[u] = c.rad as f32;
                lab[u] = c.obj.map_or(0, |o| o as u16 + 1);
                surf[u] = surface_code(c.key);
                continue;
            }
            let mut acc = 0.0f64;
            let mut counts: [(u16, u16); 4] = [(0, 0); 4];
            let mut scount = [0u16; 5];
            for j in 0..ss {
                for i in 0..ss {
                    let fu = (i as f64 + 0.5) * inv;
                    let fv = (j as f64 + 0.5) * inv;
                    let s = self.sample(cam, u, v, fu, fv, j * ss + i + rot_k);
                    acc += s.rad;
                    scount[surface_code(s.key) as usize] += 1;
                    if let Some(o) = s.obj {
                        let o = o as u16 + 1;
                        if let Some(c) = counts.iter_mut().find(|c| c.0 == o || c.0 == 0) {
                            c.0 = o;
                            c.1 += 1;
                        }
                    }
                }
            }
            out[u] = acc as f32 / n;
            let best = counts.iter().max_by_key(|c| c.1).copied().unwrap_or((0, 0));
            lab[u] = if best.1 as f32 * 2.0 >= n { best.0 } else { 0 };
            // an object pixel gets the object surface most of its rays hit
            let range = if lab[u] > 0 { 2..5 } else { 0..5 };
            surf[u] = range.max_by_key(|&i| scount[i]).unwrap_or(0) as u8;
        }
    }

    /// Radiance along one ray and the object it hit.
    fn shade(&self, d: &[f64; 3], k: usize) -> Sample {
        let Some(hit) = self.tracer.trace(&self.cam_o, d) else {
            return Sample {
                rad: 0.0,
                obj: None,
                key: u32::MAX,
            };
        };
        let on_tray = hit.object == TRAY_OBJECT;
        // the tray is background to the truth's labels and surfaces, as the table is
        let key_surface = if on_tray { Surface::Table } else { hit.surface };
        let surf_key = |vis: bool| -> u32 {
            let o = hit.object.wrapping_add(1) as u32 & 0xFFFF;
            (o << 8) | ((key_surface as u32) << 1) | vis as u32
        };
        let fx = &self.fx;
        let scene = self.scene;
        let board = if hit.surface == Surface::Table {
            scene.target.and_then(|b| b.albedo_at(hit.p[0], hit.p[1]))
        } else {
            None
        };
        let (albedo, ks, shin, obj) = if on_tray {
            let a = self.setup.tray.map_or(scene.table_albedo, |t| t.albedo);
            (a, 0.0, 1.0, None)
        } else if let Some(a) = board {
            (a, 0.0, 1.0, None)
        } else if hit.surface == Surface::Table {
            let t = if fx.texture {
                photometry::table_texture(scene.table_texture, scene.seed, hit.p[0], hit.p[1])
            } else {
                1.0
            };
            ((scene.table_albedo * t).clamp(0.0, 1.0), 0.0, 1.0, None)
        } else {
            let o = &scene.objects[hit.object];
            let a = if fx.texture && hit.surface == Surface::Top {
                photometry::object_albedo(
                    o.texture,
                    scene.seed ^ hit.object as u64,
                    o.albedo,
                    hit.q[0],
                    hit.q[1],
                    self.half_extent[hit.object],
                )
            } else {
                o.albedo
            };
            (a, o.specular, o.shininess, Some(hit.object))
        };
        let intensity = scene.light.intensity;
        if !fx.shading && !fx.shadows && !fx.specular {
            return Sample {
                rad: albedo * intensity,
                obj,
                key: surf_key(true),
            };
        }
        let ls = self.light_samples[k];
        let lv = [ls[0] - hit.p[0], ls[1] - hit.p[1], ls[2] - hit.p[2]];
        let dist2 = lv[0] * lv[0] + lv[1] * lv[1] + lv[2] * lv[2];
        let dist = dist2.sqrt();
        let l = [lv[0] / dist, lv[1] / dist, lv[2] / dist];
        let mut n = hit.n;
        let profile = obj.map(|i| scene.objects[i].top_profile);
        if hit.surface == Surface::Top && profile.is_some_and(|p| p != TopProfile::Flat) {
            let i = hit.object;
            let he = self.half_extent[i];
            let sy = (hit.q[1] / he[1].max(1e-6)).clamp(-0.97, 0.97);
            let nl = if profile == Some(TopProfile::Dome) {
                // a cap over the bounding box: the normal of an ellipsoid with the box's axes
                let sx = (hit.q[0] / he[0].max(1e-6)).clamp(-0.97, 0.97);
                let r2 = sx * sx + sy * sy;
                let k = if r2 > 0.94 { (0.94 / r2).sqrt() } else { 1.0 };
                nalgebra::Vector3::new(k * sx, k * sy, (1.0 - (k * k * r2)).sqrt())
            } else {
                nalgebra::Vector3::new(0.0, sy, (1.0 - sy * sy).sqrt())
            };
            let nt = self.tracer.prisms[i].pose.rotation * nl;
            n = [nt.x, nt.y, nt.z];
        }
        let ndl = n[0] * l[0] + n[1] * l[1] + n[2] * l[2];
        let falloff = self.light_h2 / dist2;
        let vis = if fx.shadows && ndl > 0.0 {
            let p = [
                hit.p[0] + n[0] * 1e-6,
                hit.p[1] + n[1] * 1e-6,
                hit.p[2] + n[2] * 1e-6,
            ];
            if self.tracer.occluded(&p, &ls) {
                0.0
            } else {
                1.0
            }
        } else {
            1.0
        };
        let direct = if fx.shading {
            ndl.max(0.0) * falloff
        } else {
            1.0
        };
        let amb = self.setup.sensor.ambient;
        let mut rad = albedo * intensity * (amb + (1.0 - amb) * direct * vis);
        if fx.specular && ks > 0.0 && ndl > 0.0 {
            let vv = [
                self.cam_o[0] - hit.p[0],
                self.cam_o[1] - hit.p[1],
                self.cam_o[2] - hit.p[2],
            ];
            let vn = (vv[0] * vv[0] + vv[1] * vv[1] + vv[2] * vv[2]).sqrt();
            let hv = [l[0] + vv[0] / vn, l[1] + vv[1] / vn, l[2] + vv[2] / vn];
            let hn = (hv[0] * hv[0] + hv[1] * hv[1] + hv[2] * hv[2]).sqrt();
            let ndh = ((n[0] * hv[0] + n[1] * hv[1] + n[2] * hv[2]) / hn).max(0.0);
            rad += ks * ndh.powf(shin) * intensity * vis * falloff.min(1.5) * 2.0;
        }
        Sample {
            rad,
            obj,
            key: surf_key(vis > 0.5),
        }
    }
}

/// Surface code of a sample key.
fn surface_code(key: u32) -> u8 {
    if key == u32::MAX {
        return SURF_NONE;
    }
    match (key >> 1) & 3 {
        x if x == Surface::Table as u32 => SURF_TABLE,
        x if x == Surface::Top as u32 => SURF_TOP,
        x if x == Surface::Bottom as u32 => SURF_BOTTOM,
        _ => SURF_WALL,
    }
}

/// One traced ray: radiance, object hit, and a key (object, surface, shadow visibility) used to
/// decide whether a pixel needs full supersampling.
#[derive(Debug, Clone, Copy, Default)]
struct Sample {
    rad: f64,
    obj: Option<usize>,
    key: u32,
}

fn make_truth(
    setup: &RenderSetup,
    scene: &Scene,
    cam: &CameraModel,
    fx: Effects,
    t_base_camera: &Isometry3<f64>,
    labels: &[u16],
    exposure: f64,
) -> Truth {
    let mut visible = vec![0u64; scene.objects.len()];
    for &l in labels {
        if l > 0 {
            visible[l as usize - 1] += 1;
        }
    }
    let nan2 = [f64::NAN, f64::NAN];
    let objects = scene
        .objects
        .iter()
        .enumerate()
        .map(|(i, o)| {
            let tto = setup.t_base_table * o.table_from_object();
            let tt = o.table_from_object();
            let ring = |z: f64| -> Vec<[f64; 3]> {
                o.outer_obj_m
                    .iter()
                    .map(|p| {
                        let q = tto * Point3::new(p[0], p[1], z);
                        [q.x, q.y, q.z]
                    })
                    .collect()
            };
            let top = ring(o.height_m);
            let bottom = ring(0.0);
            let proj = |pts: &[[f64; 3]]| -> Vec<[f64; 2]> {
                pts.iter()
                    .map(|p| cam.project_base(t_base_camera, *p).unwrap_or(nan2))
                    .collect()
            };
            let to_table2 = |r: &[[f64; 2]]| -> Vec<[f64; 2]> {
                r.iter()
                    .map(|p| {
                        let q = tt * Point3::new(p[0], p[1], 0.0);
                        [q.x, q.y]
                    })
                    .collect()
            };
            TruthObject {
                name: o.name.clone(),
                height_m: o.height_m,
                polygon_table_m: to_table2(&o.outer_obj_m),
                holes_table_m: o.holes_obj_m.iter().map(|h| to_table2(h)).collect(),
                top_outline_px: proj(&top),
                bottom_outline_px: proj(&bottom),
                top_outline_base_m: top,
                visible_px: visible[i],
                com_table_m: o.com_table(),
            }
        })
        .collect();
    Truth {
        image: TruthImage {
            width: cam.width,
            height: cam.height,
        },
        camera: TruthCamera {
            fx: cam.fx,
            fy: cam.fy,
            cx: cam.cx,
            cy: cam.cy,
            dist: setup.camera.dist,
            distortion_applied: fx.distortion && setup.camera.has_distortion(),
            t_base_camera: iso_to_row_major(t_base_camera),
        },
        objects,
        t_base_table: iso_to_row_major(&setup.t_base_table),
        effects: TruthEffects {
            shading: fx.shading,
            shadows: fx.shadows,
            specular: fx.specular,
            vignetting: fx.vignetting,
            texture: fx.texture,
            noise: fx.noise,
            gamma: fx.gamma,
            distortion: fx.distortion,
            blur_px: fx.blur_px,
            auto_exposure: fx.auto_exposure,
            motion_blur_px: fx.motion_blur_px,
            motion_blur_dir_rad: fx.motion_blur_dir_rad,
            exposure,
            supersample: setup.sensor.supersample,
        },
    }
}

/// The table region the camera at `t_base_camera` sees (for random poses): bounds of the image
/// corners projected on the table, and a containment test (a table point at height z projects
/// inside the image with a 4-pixel margin).
pub fn view_region(
    setup: &RenderSetup,
    t_base_camera: &Isometry3<f64>,
) -> crate::scene::ViewRegion {
    let cam = setup.camera;
    let t_table_camera = setup.t_base_table.inverse() * t_base_camera;
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    let (w, h) = (cam.width as f64, cam.height as f64);
    for &(u, v) in &[
        (0.0, 0.0),
        (w, 0.0),
        (0.0, h),
        (w, h),
        (w / 2.0, 0.0),
        (w / 2.0, h),
        (0.0, h / 2.0),
        (w, h / 2.0),
    ] {
        let (x, y) = cam.pixel_to_normalised(u, v);
        let d = t_table_camera.rotation * nalgebra::Vector3::new(x, y, 1.0);
        let o = t_table_camera.translation.vector;
        if d.z < -1e-9 {
            let t = -o.z / d.z;
            b[0] = b[0].min(o.x + t * d.x);
            b[1] = b[1].min(o.y + t * d.y);
            b[2] = b[2].max(o.x + t * d.x);
            b[3] = b[3].max(o.y + t * d.y);
        }
    }
    if !b[0].is_finite() {
        b = [-0.15, -0.11, 0.15, 0.11];
    }
    let t_camera_table = t_table_camera.inverse();
    crate::scene::ViewRegion {
        bounds_table_m: b,
        contains: Box::new(move |p: [f64; 3]| {
            let pc = t_camera_table * Point3::new(p[0], p[1], p[2]);
            match cam.project_cam([pc.x, pc.y, pc.z]) {
                Some(px) => px[0] >= 4.0 && px[1] >= 4.0 && px[0] <= w - 5.0 && px[1] <= h - 5.0,
                None => false,
            }
        }),
    }
}

/// Load a scenario for this config: random poses are drawn inside the true camera's view from
/// the start configuration, the default table albedo is `[cell.table] albedo`, and the dataset
/// root is `TIDYARM_DATASETS`, else `[paths] datasets`, else `../shared/datasets`.
pub fn load_scene(cfg: &rt_config::Config, path: &Path) -> Result<Scene, crate::scene::SceneError> {
    Scene::load(path, &load_options(cfg))
}

/// [`load_scene`] with every object at a pose drawn from `layout_seed` (`None`: the scenario's
/// own poses or seed).
pub fn load_scene_with_layout(
    cfg: &rt_config::Config,
    path: &Path,
    layout_seed: Option<u64>,
) -> Result<Scene, crate::scene::SceneError> {
    Scene::load(
        path,
        &crate::scene::LoadOptions {
            layout_seed,
            ..load_options(cfg)
        },
    )
}

/// [`load_scene`] from the scenario's text (`path` names it in errors).
pub fn load_scene_text(
    cfg: &rt_config::Config,
    text: &str,
    path: &Path,
) -> Result<Scene, crate::scene::SceneError> {
    Scene::from_toml_str(text, path, &load_options(cfg))
}

fn load_options(cfg: &rt_config::Config) -> crate::scene::LoadOptions {
    let setup = RenderSetup::from_config(cfg);
    let cam = camera_pose_from_joints(cfg, &cfg.cell.start_q_rad);
    crate::scene::LoadOptions {
        datasets_root: cfg.paths.datasets.as_ref().map(|_| cfg.datasets_root()),
        default_table_albedo: cfg.cell.table.albedo,
        view: Some(view_region(&setup, &cam)),
        layout_seed: None,
    }
}
