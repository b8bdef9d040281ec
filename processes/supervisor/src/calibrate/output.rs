//! What a calibration writes: the calibration file in the config's own keys (`[camera]`,
//! `[cell.table]`), which `[paths] calibration` loads over the config, and a picture of the
//! detected corners.

use std::fmt::Write as _;

use nalgebra::Isometry3;
use opencv::core::{self, Mat, Point, Scalar};
use opencv::prelude::*;
use rt_config::Pose;

use super::solve::Calibration;

/// The calibration file's text: `[camera]` (intrinsics, distortion, `T_flange_camera`) and
/// `[cell.table] T_base_table`, headed by a comment naming what made it. It loads with
/// [`rt_config::Config::with_calibration_file`].
pub fn calibration_toml(cal: &Calibration, t_base_table: &Isometry3<f64>, made_by: &str) -> String {
    let k = &cal.intrinsics;
    let pose = |p: &Pose| {
        format!(
            "{{ xyz_m = [{:.6}, {:.6}, {:.6}], rpy_rad = [{:.6}, {:.6}, {:.6}] }}",
            p.xyz_m[0], p.xyz_m[1], p.xyz_m[2], p.rpy_rad[0], p.rpy_rad[1], p.rpy_rad[2]
        )
    };
    let he = Pose::from_isometry(&cal.t_flange_camera);
    let table = Pose::from_isometry(t_base_table);
    let best = &cal.hand_eye[0];
    let mut s = String::new();
    let _ = writeln!(s, "# tidyarm calibration ({made_by})");
    let _ = writeln!(
        s,
        "# reprojection RMS {:.3} px over {} views; hand-eye by {} (board scatter {:.2} mm, {:.3}°)",
        cal.rms_px,
        cal.per_view_rms_px.len(),
        best.method,
        best.residual_mm,
        best.residual_deg
    );
    let _ = writeln!(
        s,
        "# Name this file in the config: [paths] calibration = \"<this file>\"\n"
    );
    let _ = writeln!(s, "[camera]");
    let _ = writeln!(s, "width = {}", k.width);
    let _ = writeln!(s, "height = {}", k.height);
    let _ = writeln!(s, "fx = {:.4}", k.fx);
    let _ = writeln!(s, "fy = {:.4}", k.fy);
    let _ = writeln!(s, "cx = {:.4}", k.cx);
    let _ = writeln!(s, "cy = {:.4}", k.cy);
    let _ = writeln!(
        s,
        "dist = [{:.6}, {:.6}, {:.6}, {:.6}, {:.6}]",
        k.dist[0], k.dist[1], k.dist[2], k.dist[3], k.dist[4]
    );
    let _ = writeln!(s, "T_flange_camera = {}", pose(&he));
    let _ = writeln!(s, "\n[cell.table]");
    let _ = writeln!(s, "T_base_table = {}", pose(&table));
    s
}

/// The frame (8-bit grey, stride = width) with the detected corners drawn as OpenCV draws them
/// (coloured, row by row), written as PNG.
pub fn write_corner_picture(
    path: &std::path::Path,
    data: &[u8],
    width: u32,
    height: u32,
    corners: &[[f64; 2]],
    inner_corners: [u32; 2],
) -> anyhow::Result<()> {
    let mut grey = Mat::new_rows_cols_with_default(
        height as i32,
        width as i32,
        core::CV_8UC1,
        Scalar::all(0.0),
    )?;
    grey.data_bytes_mut()?
        .copy_from_slice(&data[..(width * height) as usize]);
    let mut bgr = Mat::default();
    opencv::imgproc::cvt_color_def(&grey, &mut bgr, opencv::imgproc::COLOR_GRAY2BGR)?;
    let pts: opencv::core::Vector<core::Point2f> = corners
        .iter()
        .map(|c| core::Point2f::new(c[0] as f32, c[1] as f32))
        .collect();
    opencv::calib3d::draw_chessboard_corners(
        &mut bgr,
        core::Size::new(inner_corners[0] as i32, inner_corners[1] as i32),
        &pts,
        true,
    )?;
    if let Some(first) = corners.first() {
        opencv::imgproc::put_text_def(
            &mut bgr,
            "origin",
            Point::new(first[0] as i32 + 6, first[1] as i32 - 6),
            opencv::imgproc::FONT_HERSHEY_SIMPLEX,
            0.45,
            Scalar::new(0.0, 0.0, 255.0, 0.0),
        )?;
    }
    let ok = opencv::imgcodecs::imwrite_def(path, &bgr)?;
    if !ok {
        anyhow::bail!("unable to write the corner picture {}", path.display());
    }
    Ok(())
}

/// The planned views as the nominal camera would see the board: one outline per view in the
/// image (numbered in visiting order), so an operator sees the coverage of the image before the
/// arm moves.
pub fn poses_svg(
    cfg: &rt_config::Config,
    board: &super::Board,
    poses: &[super::CalibrationPose],
) -> String {
    let (w, h) = (f64::from(cfg.camera.width), f64::from(cfg.camera.height));
    let mut s = String::new();
    let _ = writeln!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" viewBox="-10 -30 {} {}" font-family="sans-serif" font-size="11">"##,
        w + 20.0,
        h + 40.0
    );
    let _ = writeln!(
        s,
        r##"<text x="0" y="-12">{} calibration views: the board's outline in the image as the config's camera predicts it</text>"##,
        poses.len()
    );
    let _ = writeln!(
        s,
        r##"<rect x="0" y="0" width="{w}" height="{h}" fill="#f4f4f4" stroke="#333"/>"##
    );
    let [nx, ny] = [
        board.inner_corners[0] as usize,
        board.inner_corners[1] as usize,
    ];
    for (i, p) in poses.iter().enumerate() {
        let Some(c) = super::predict_corners(cfg, board, &p.t_base_flange) else {
            continue;
        };
        let corners = [c[0], c[nx - 1], c[nx * ny - 1], c[nx * (ny - 1)]];
        let hue = (i * 360 / poses.len().max(1)) as u32;
        let pts: Vec<String> = corners
            .iter()
            .map(|q| format!("{:.1},{:.1}", q[0], q[1]))
            .collect();
        let _ = writeln!(
            s,
            r##"<polygon points="{}" fill="hsl({hue},70%,50%)" fill-opacity="0.08" stroke="hsl({hue},70%,40%)" stroke-width="1.2"/>"##,
            pts.join(" ")
        );
        let _ = writeln!(
            s,
            r##"<circle cx="{:.1}" cy="{:.1}" r="2.5" fill="hsl({hue},70%,40%)"/><text x="{:.1}" y="{:.1}" fill="hsl({hue},70%,30%)">{}</text>"##,
            corners[0][0],
            corners[0][1],
            p.board_centre_px[0] - 4.0,
            p.board_centre_px[1] + 4.0,
            i + 1
        );
    }
    let _ = writeln!(
        s,
        r##"<text x="0" y="{}">dot: the board's first inner corner; number at the board's centre, in visiting order</text>"##,
        h + 16.0
    );
    s.push_str("</svg>\n");
    s
}
