//! An object's thumbnail: the part of the frame it was planned from around its min-area box, as
//! a grey PNG, for the tray ledger and the operator page.

use shared_types::frame::{FrameHeader, PixelFormat};

/// Pixels kept around the box.
const MARGIN_PX: f64 = 12.0;
/// The longest side of a thumbnail, pixels (a bigger crop is subsampled).
const MAX_SIDE_PX: usize = 160;

/// The crop of a frame (`h`, `pixels`) around a min-area box (centre x, y, size w, h, angle in
/// degrees) as PNG bytes; `None` for a frame whose format has no grey reading, or a box off the
/// image.
pub fn thumbnail_png(h: &FrameHeader, pixels: &[u8], box_px: [f64; 5]) -> Option<Vec<u8>> {
    let bpp = match h.format()? {
        PixelFormat::Gray8 => 1,
        PixelFormat::Bgr8 | PixelFormat::Rgb8 => 3,
        PixelFormat::Yuyv => 2,
    };
    h.check(pixels.len()).ok()?;
    let [cx, cy, w, hh, angle_deg] = box_px;
    if !box_px.iter().all(|v| v.is_finite()) {
        return None;
    }
    let (s, c) = angle_deg.to_radians().sin_cos();
    let (ex, ey) = (
        0.5 * (w * c).abs() + 0.5 * (hh * s).abs(),
        0.5 * (w * s).abs() + 0.5 * (hh * c).abs(),
    );
    let clamp = |v: f64, hi: u32| v.clamp(0.0, f64::from(hi)) as usize;
    let (x0, x1) = (
        clamp(cx - ex - MARGIN_PX, h.width),
        clamp(cx + ex + MARGIN_PX, h.width),
    );
    let (y0, y1) = (
        clamp(cy - ey - MARGIN_PX, h.height),
        clamp(cy + ey + MARGIN_PX, h.height),
    );
    if x1 <= x0 + 1 || y1 <= y0 + 1 {
        return None;
    }
    let step = (x1 - x0).max(y1 - y0).div_ceil(MAX_SIDE_PX).max(1);
    grey_png(h, pixels, bpp, (x0, y0), (x1, y1), step)
}

/// A whole frame as a grey PNG (the operator page's latest frame).
pub fn frame_png(h: &FrameHeader, pixels: &[u8]) -> Option<Vec<u8>> {
    let bpp = h.format()?.bytes_per_pixel();
    h.check(pixels.len()).ok()?;
    grey_png(
        h,
        pixels,
        bpp,
        (0, 0),
        (h.width as usize, h.height as usize),
        1,
    )
}

/// The pixels of `[x0, x1) × [y0, y1)`, every `step`-th, read as grey, PNG-encoded.
fn grey_png(
    h: &FrameHeader,
    pixels: &[u8],
    bpp: usize,
    (x0, y0): (usize, usize),
    (x1, y1): (usize, usize),
    step: usize,
) -> Option<Vec<u8>> {
    let (tw, th) = ((x1 - x0).div_ceil(step), (y1 - y0).div_ceil(step));
    let mut grey = Vec::with_capacity(tw * th);
    for ty in 0..th {
        let row = &pixels[(y0 + ty * step) * h.stride as usize..];
        for tx in 0..tw {
            let p = &row[(x0 + tx * step) * bpp..];
            grey.push(match bpp {
                // BGR or RGB: the mean is close enough for a picture
                3 => ((u16::from(p[0]) + u16::from(p[1]) + u16::from(p[2])) / 3) as u8,
                // grey, or YUYV's luma byte
                _ => p[0],
            });
        }
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, tw as u32, th as u32);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header().ok()?;
        w.write_image_data(&grey).ok()?;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_crop_holds_the_box_with_its_margin_and_a_big_one_is_subsampled() {
        let h = FrameHeader::new(1, 640, 480, PixelFormat::Gray8);
        let px: Vec<u8> = (0..640 * 480).map(|i| (i % 640) as u8).collect();
        let png = thumbnail_png(&h, &px, [100.0, 100.0, 40.0, 20.0, 0.0]).unwrap();
        let d = png::Decoder::new(std::io::Cursor::new(png));
        let r = d.read_info().unwrap();
        assert_eq!((r.info().width, r.info().height), (64, 44));
        // a box rotated by 90° swaps its extent
        let png = thumbnail_png(&h, &px, [100.0, 100.0, 40.0, 20.0, 90.0]).unwrap();
        let r = png::Decoder::new(std::io::Cursor::new(png))
            .read_info()
            .unwrap();
        assert_eq!((r.info().width, r.info().height), (44, 64));
        let big = thumbnail_png(&h, &px, [320.0, 240.0, 600.0, 400.0, 0.0]).unwrap();
        let r = png::Decoder::new(std::io::Cursor::new(big))
            .read_info()
            .unwrap();
        assert!(r.info().width as usize <= MAX_SIDE_PX && r.info().height as usize <= MAX_SIDE_PX);
        assert!(
            thumbnail_png(&h, &px, [-500.0, -500.0, 10.0, 10.0, 0.0]).is_none(),
            "off the image"
        );
        assert!(
            thumbnail_png(&h, &px[..10], [100.0, 100.0, 40.0, 20.0, 0.0]).is_none(),
            "short payload"
        );
    }
}
