//! What a calibration writes: the calibration file in the config's own keys (`[camera]`,
//! `[cell.table]`, `[cell.tray]`, the taught cell poses), which `[paths] calibration` loads over
//! the config, and pictures of what was detected.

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

/// Sets keys of a calibration file and writes it: starts from `from` (its keys and its header
/// comments; `None` or a missing file: empty), lets `edit` change the keys, heads the result with
/// the header plus `comment` (unless the header already says it), checks that it loads over the
/// configuration `config` as that file says (without the calibration it may name) and writes it
/// to `to` atomically. Returns the configuration with the new file loaded over it.
pub fn update_calibration_file(
    config: &std::path::Path,
    from: Option<&std::path::Path>,
    to: &std::path::Path,
    comment: &str,
    edit: impl FnOnce(&mut toml::Table) -> anyhow::Result<()>,
) -> anyhow::Result<rt_config::Config> {
    use anyhow::Context as _;
    let text = match from {
        Some(f) if f.exists() => {
            std::fs::read_to_string(f).with_context(|| format!("unable to read {}", f.display()))?
        }
        _ => String::new(),
    };
    let origin = from.unwrap_or(to);
    let mut header: String = text
        .lines()
        .take_while(|l| l.starts_with('#'))
        .map(|l| format!("{l}\n"))
        .collect();
    let line = format!("# {comment}\n");
    if !header.contains(&line) {
        header.push_str(&line);
    }
    let mut table: toml::Table =
        toml::from_str(&text).with_context(|| format!("unable to parse {}", origin.display()))?;
    edit(&mut table)?;
    let new_text = format!("{header}\n{}", toml::to_string(&table)?);
    let base_text = std::fs::read_to_string(config)
        .with_context(|| format!("unable to read {}", config.display()))?;
    let base = rt_config::Config::from_toml_str(&base_text, config)?;
    base.with_calibration_str(&new_text, to)
        .with_context(|| format!("the new values would make {} invalid", to.display()))?;
    let tmp = to.with_extension("toml.tmp");
    std::fs::write(&tmp, &new_text)
        .with_context(|| format!("unable to write {}", tmp.display()))?;
    std::fs::rename(&tmp, to).with_context(|| format!("unable to replace {}", to.display()))?;
    let mut loaded = base.with_calibration_file(to)?;
    loaded.source = Some(config.to_path_buf());
    Ok(loaded)
}

/// `table.section.subsection…` as a table, made where missing; an error names a key that holds
/// something else.
pub fn table_at<'a>(
    table: &'a mut toml::Table,
    path: &[&str],
) -> anyhow::Result<&'a mut toml::Table> {
    let mut t = table;
    for (i, key) in path.iter().enumerate() {
        let v = t
            .entry(key.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let toml::Value::Table(next) = v else {
            anyhow::bail!("`{}` is not a table", path[..=i].join("."));
        };
        t = next;
    }
    Ok(t)
}

/// A pose as the config writes it (`{ xyz_m = [...], rpy_rad = [...] }`).
pub fn pose_value(p: &Isometry3<f64>) -> toml::Value {
    let p = Pose::from_isometry(p);
    let arr = |v: [f64; 3]| toml::Value::Array(v.iter().map(|x| toml::Value::Float(*x)).collect());
    let mut t = toml::Table::new();
    t.insert("xyz_m".into(), arr(p.xyz_m));
    t.insert("rpy_rad".into(), arr(p.rpy_rad));
    toml::Value::Table(t)
}

/// The tray's frame with what was found drawn on it: the outline where the config places the
/// tray (red), every edge point (yellow), the found outline and its corners (green), the minimum
/// corner labelled.
pub fn write_tray_picture(
    path: &std::path::Path,
    img: &super::tray::GreyImage<'_>,
    nominal_px: &[[f64; 2]; 4],
    found: &super::tray::TrayFound,
) -> anyhow::Result<()> {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut grey =
        Mat::new_rows_cols_with_default(h as i32, w as i32, core::CV_8UC1, Scalar::all(0.0))?;
    {
        let bytes = grey.data_bytes_mut()?;
        for y in 0..h {
            bytes[y * w..(y + 1) * w]
                .copy_from_slice(&img.data[y * img.stride..y * img.stride + w]);
        }
    }
    let mut bgr = Mat::default();
    opencv::imgproc::cvt_color_def(&grey, &mut bgr, opencv::imgproc::COLOR_GRAY2BGR)?;
    let pt = |p: &[f64; 2]| Point::new(p[0].round() as i32, p[1].round() as i32);
    let outline = |bgr: &mut Mat, c: &[[f64; 2]; 4], colour: Scalar| -> opencv::Result<()> {
        for i in 0..4 {
            opencv::imgproc::line(
                bgr,
                pt(&c[i]),
                pt(&c[(i + 1) % 4]),
                colour,
                1,
                opencv::imgproc::LINE_AA,
                0,
            )?;
        }
        Ok(())
    };
    let red = Scalar::new(0.0, 0.0, 255.0, 0.0);
    let green = Scalar::new(0.0, 200.0, 0.0, 0.0);
    let yellow = Scalar::new(0.0, 220.0, 255.0, 0.0);
    outline(&mut bgr, nominal_px, red)?;
    for p in &found.edge_px {
        opencv::imgproc::circle(&mut bgr, pt(p), 1, yellow, -1, opencv::imgproc::LINE_8, 0)?;
    }
    outline(&mut bgr, &found.corners_px, green)?;
    for c in &found.corners_px {
        opencv::imgproc::circle(&mut bgr, pt(c), 4, green, 1, opencv::imgproc::LINE_AA, 0)?;
    }
    opencv::imgproc::put_text_def(
        &mut bgr,
        "tray origin",
        Point::new(
            found.corners_px[0][0] as i32 + 6,
            found.corners_px[0][1] as i32 - 6,
        ),
        opencv::imgproc::FONT_HERSHEY_SIMPLEX,
        0.45,
        green,
    )?;
    opencv::imgproc::put_text_def(
        &mut bgr,
        "red: the config's tray   yellow: edges found   green: the tray found",
        Point::new(8, 18),
        opencv::imgproc::FONT_HERSHEY_SIMPLEX,
        0.45,
        Scalar::new(255.0, 255.0, 255.0, 0.0),
    )?;
    if !opencv::imgcodecs::imwrite_def(path, &bgr)? {
        anyhow::bail!("unable to write the tray picture {}", path.display());
    }
    Ok(())
}
