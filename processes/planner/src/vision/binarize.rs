//! The modelling's binarisation without OpenCV calls or per-frame allocation: the adaptive mean
//! threshold (`ADAPTIVE_THRESH_MEAN_C`, `THRESH_BINARY_INV`, block × block, offset C) and the
//! rectangular morphological CLOSE (`BORDER_CONSTANT` with the default border value), computed
//! bit for bit as OpenCV computes them, in buffers reused from frame to frame.
//!
//! OpenCV's arithmetic, reproduced exactly:
//! - `boxFilter(src, mean, CV_8U, block × block, normalize, BORDER_REPLICATE)` sums in 16 bits
//!   (block² ≤ 256) and divides with its fixed-point `ColumnSum<ushort, uchar>` rule
//!   `mean = ((sum + divDelta) · divScale) >> 23`;
//! - the threshold is `src − mean ≤ −⌊C⌋ → 255, else 0`;
//! - CLOSE is a dilation then an erosion with the same k × k rectangle and anchor k/2; pixels
//!   outside the image never win (0 for the maximum, 255 for the minimum).
//!
//! The tests compare every pixel with `cv::adaptiveThreshold` + `cv::morphologyEx` on rendered,
//! synthetic and random images.

/// Reused buffers; one per thread.
#[derive(Debug, Default)]
pub struct Binarizer {
    colsum: Vec<u16>,
    padded: Vec<u16>,
    sum: Vec<u16>,
    row: Vec<u8>,
    bin: Vec<u8>,
    tmp: Vec<u8>,
    bits: Vec<u64>,
    h5: Vec<u64>,
    s2: Vec<u64>,
}

/// OpenCV's fixed-point division of a box sum by `d` (`ColumnSum<ushort, uchar>`).
fn div_params(d: u32) -> (u32, u32) {
    const SHIFT: u32 = 23;
    let scalef = f64::from(1u32 << SHIFT) / f64::from(d);
    let mut div_scale = scalef.floor() as u32;
    let frac = scalef - f64::from(div_scale);
    let mut div_delta = d / 2;
    if frac < 0.5 {
        div_delta += 1;
    } else {
        div_scale += 1;
    }
    (div_delta, div_scale)
}

impl Binarizer {
    /// Whether the exact fast path covers these parameters (else use OpenCV).
    pub fn supports(block: u32, kernel: u32) -> bool {
        block % 2 == 1 && block >= 3 && block * block <= 256 && (1..=63).contains(&kernel)
    }

    /// `dst = adaptiveThreshold(src, 255, MEAN_C, BINARY_INV, block, offset)` for a continuous
    /// `w × h` 8-bit image.
    pub fn threshold_inv(
        &mut self,
        src: &[u8],
        w: usize,
        h: usize,
        block: u32,
        offset: f64,
        dst: &mut [u8],
    ) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above)
            unsafe { self.threshold_inv_avx2(src, w, h, block, offset, dst) };
            return;
        }
        self.threshold_inv_body(src, w, h, block, offset, dst);
    }

    /// The same code compiled for AVX2 (wider vectors; OpenCV dispatches the same way).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn threshold_inv_avx2(
        &mut self,
        src: &[u8],
        w: usize,
        h: usize,
        block: u32,
        offset: f64,
        dst: &mut [u8],
    ) {
        self.threshold_inv_body(src, w, h, block, offset, dst);
    }

    #[inline(always)]
    fn threshold_inv_body(
        &mut self,
        src: &[u8],
        w: usize,
        h: usize,
        block: u32,
        offset: f64,
        dst: &mut [u8],
    ) {
        assert!(Self::supports(block, 1) && src.len() >= w * h && dst.len() >= w * h);
        let r = (block / 2) as usize;
        let b = block as usize;
        let (dd, ds) = div_params(block * block);
        let idelta = offset.floor() as i32;
        self.colsum.clear();
        self.colsum.resize(w, 0);
        self.padded.clear();
        self.padded.resize(w + 2 * r, 0);
        self.sum.clear();
        self.sum.resize(w, 0);
        let row = |y: isize| -> &[u8] {
            let y = y.clamp(0, h as isize - 1) as usize;
            &src[y * w..(y + 1) * w]
        };
        // column sums of the first output row (rows −r..r, replicated)
        for dy in -(r as isize)..=(r as isize) {
            for (c, &v) in self.colsum.iter_mut().zip(row(dy)) {
                *c += u16::from(v);
            }
        }
        for y in 0..h {
            if y > 0 {
                let add = row((y + r) as isize);
                let sub = row(y as isize - r as isize - 1);
                for ((c, &a), &s) in self.colsum.iter_mut().zip(add).zip(sub) {
                    *c = *c + u16::from(a) - u16::from(s);
                }
            }
            // horizontal sums with the replicated border
            let (first, last) = (self.colsum[0], self.colsum[w - 1]);
            self.padded[..r].fill(first);
            self.padded[r..r + w].copy_from_slice(&self.colsum);
            self.padded[r + w..].fill(last);
            if b == 5 {
                // the thesis's block: one pass, five inputs in registers
                let p = &self.padded;
                let (p0, p1, p2, p3, p4) = (
                    &p[..w],
                    &p[1..w + 1],
                    &p[2..w + 2],
                    &p[3..w + 3],
                    &p[4..w + 4],
                );
                let ins = p0.iter().zip(p1).zip(p2).zip(p3).zip(p4);
                for (s, ((((&a, &b), &c), &d), &e)) in self.sum.iter_mut().zip(ins) {
                    *s = a + b + c + d + e;
                }
            } else {
                self.sum.copy_from_slice(&self.padded[..w]);
                for k in 1..b {
                    for (s, &p) in self.sum.iter_mut().zip(&self.padded[k..k + w]) {
                        *s += p;
                    }
                }
            }
            let srow = &src[y * w..(y + 1) * w];
            let drow = &mut dst[y * w..(y + 1) * w];
            for ((d, &s), &v) in drow.iter_mut().zip(&self.sum).zip(srow) {
                let mean = ((u32::from(s) + dd) * ds) >> 23;
                *d = if i32::from(v) - mean as i32 <= -idelta {
                    255
                } else {
                    0
                };
            }
        }
    }

    /// `dst = morphologyEx(src, MORPH_CLOSE, k × k rectangle)` (BORDER_CONSTANT, default value)
    /// for a continuous `w × h` 8-bit image.
    pub fn close(&mut self, src: &[u8], w: usize, h: usize, k: u32, dst: &mut [u8]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above)
            unsafe { self.close_avx2(src, w, h, k, dst) };
            return;
        }
        self.close_body(src, w, h, k, dst);
    }

    /// The same code compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn close_avx2(&mut self, src: &[u8], w: usize, h: usize, k: u32, dst: &mut [u8]) {
        self.close_body(src, w, h, k, dst);
    }

    #[inline(always)]
    fn close_body(&mut self, src: &[u8], w: usize, h: usize, k: u32, dst: &mut [u8]) {
        assert!((1..=63).contains(&k) && src.len() >= w * h && dst.len() >= w * h);
        let mut bin = std::mem::take(&mut self.bin);
        bin.resize(w * h, 0); // every pixel is written below
        self.morph(src, w, h, k as usize, true, &mut bin);
        self.morph(&bin, w, h, k as usize, false, dst);
        self.bin = bin;
    }

    /// Clears every 8-connected foreground component of a binary `w × h` image that lies inside
    /// the 3 × 3 block around one of its pixels (no foreground pixel at Chebyshev distance 2).
    ///
    /// Such a speck encloses at most 4 square pixels and has no hole that could hold another
    /// component, so removing it changes no other external contour (a contour depends only on its
    /// own component's pixels; whether it is outermost only on the holes of others) and no object
    /// with `min_object_area_px > 4`. `findContours` then traces the objects, not the texture
    /// noise: on rendered frames ~90 % of the external contours are such specks. Works on the
    /// image packed into bits (64 pixels per word), so it costs little next to `findContours`.
    pub fn remove_specks(&mut self, img: &mut [u8], w: usize, h: usize) {
        assert!(img.len() >= w * h);
        let words = w.div_ceil(64);
        // the foreground as bits (bit x of a row = pixel x; the image holds 0 or 255)
        self.bits.clear();
        self.bits.resize(h * words, 0);
        for y in 0..h {
            let row = &img[y * w..(y + 1) * w];
            let out = &mut self.bits[y * words..(y + 1) * words];
            let mut blocks = row.chunks_exact(64);
            for (o, b) in out.iter_mut().zip(blocks.by_ref()) {
                let mut word = 0u64;
                for (k, c) in b.chunks_exact(8).enumerate() {
                    let v = u64::from_le_bytes(c.try_into().expect("8 bytes"));
                    // the top bit of each byte gathered into one byte (byte k → bit k)
                    let packed =
                        ((v & 0x8080_8080_8080_8080).wrapping_mul(0x0002_0408_1020_4081)) >> 56;
                    word |= packed << (8 * k);
                }
                *o = word;
            }
            let done = w - blocks.remainder().len();
            for (k, &v) in blocks.remainder().iter().enumerate() {
                if v != 0 {
                    let x = done + k;
                    out[x / 64] |= 1 << (x % 64);
                }
            }
        }
        // per row: h5 = any of x−2..x+2, s = x−2 or x+2 (outside the image is background)
        self.h5.clear();
        self.h5.resize(h * words, 0);
        self.s2.clear();
        self.s2.resize(h * words, 0);
        for y in 0..h {
            let r = &self.bits[y * words..(y + 1) * words];
            for i in 0..words {
                let prev = if i > 0 { r[i - 1] } else { 0 };
                let next = if i + 1 < words { r[i + 1] } else { 0 };
                let left = |s: u32| (r[i] << s) | (prev >> (64 - s)); // bit x = pixel x − s
                let right = |s: u32| (r[i] >> s) | (next << (64 - s)); // bit x = pixel x + s
                self.s2[y * words + i] = left(2) | right(2);
                self.h5[y * words + i] = left(2) | left(1) | r[i] | right(1) | right(2);
            }
        }
        let row = |buf: &[u64], y: isize, i: usize| -> u64 {
            if y < 0 || y >= h as isize {
                0
            } else {
                buf[y as usize * words + i]
            }
        };
        for y in 0..h {
            let yi = y as isize;
            for i in 0..words {
                let ring = row(&self.h5, yi - 2, i)
                    | row(&self.h5, yi + 2, i)
                    | row(&self.s2, yi - 1, i)
                    | row(&self.s2, yi, i)
                    | row(&self.s2, yi + 1, i);
                let mut m = self.bits[y * words + i] & !ring;
                // each clears only its own component's pixels (all within its 3 × 3 block)
                while m != 0 {
                    let x = i * 64 + m.trailing_zeros() as usize;
                    m &= m - 1;
                    for yy in y.saturating_sub(1)..(y + 2).min(h) {
                        img[yy * w + x.saturating_sub(1)..yy * w + (x + 2).min(w)].fill(0);
                    }
                }
            }
        }
    }

    /// One rectangular dilation (`max`) or erosion; out-of-image pixels are ignored. Maximum and
    /// minimum are idempotent, so instead the window is clamped to the image (a border pixel
    /// counted twice changes nothing).
    #[inline(always)]
    fn morph(&mut self, src: &[u8], w: usize, h: usize, k: usize, max: bool, dst: &mut [u8]) {
        match (k, max) {
            (3, true) => self.morph_k::<3, true>(src, w, h, dst),
            (3, false) => self.morph_k::<3, false>(src, w, h, dst),
            (5, true) => self.morph_k::<5, true>(src, w, h, dst),
            (5, false) => self.morph_k::<5, false>(src, w, h, dst),
            (7, true) => self.morph_k::<7, true>(src, w, h, dst),
            (7, false) => self.morph_k::<7, false>(src, w, h, dst),
            _ => self.morph_any(src, w, h, k, max, dst),
        }
    }

    /// [`Self::morph`] for a kernel size known at compile time (one pass per direction, each
    /// output pixel combines K inputs in registers).
    #[inline(always)]
    fn morph_k<const K: usize, const MAX: bool>(
        &mut self,
        src: &[u8],
        w: usize,
        h: usize,
        dst: &mut [u8],
    ) {
        let a = K / 2;
        self.tmp.resize(w * h, 0); // every pixel is written below
        self.row.resize(w + K - 1, 0);
        for y in 0..h {
            let s = &src[y * w..(y + 1) * w];
            self.row[..a].fill(s[0]);
            self.row[a..a + w].copy_from_slice(s);
            self.row[a + w..].fill(s[w - 1]);
            let row = &self.row;
            let ins: [&[u8]; K] = std::array::from_fn(|i| &row[i..i + w]);
            combine::<K, MAX>(ins, &mut self.tmp[y * w..(y + 1) * w]);
        }
        for y in 0..h {
            let tmp = &self.tmp;
            let ins: [&[u8]; K] = std::array::from_fn(|i| {
                let yy = (y + i).saturating_sub(a).min(h - 1);
                &tmp[yy * w..(yy + 1) * w]
            });
            combine::<K, MAX>(ins, &mut dst[y * w..(y + 1) * w]);
        }
    }

    /// [`Self::morph`] for any kernel size.
    fn morph_any(&mut self, src: &[u8], w: usize, h: usize, k: usize, max: bool, dst: &mut [u8]) {
        let a = k / 2;
        let op = |x: u8, y: u8| if max { x.max(y) } else { x.min(y) };
        self.tmp.resize(w * h, 0); // every pixel is written below
        self.row.resize(w + k - 1, 0);
        for y in 0..h {
            let s = &src[y * w..(y + 1) * w];
            self.row[..a].fill(s[0]);
            self.row[a..a + w].copy_from_slice(s);
            self.row[a + w..].fill(s[w - 1]);
            let out = &mut self.tmp[y * w..(y + 1) * w];
            out.copy_from_slice(&self.row[..w]);
            for i in 1..k {
                for (o, &v) in out.iter_mut().zip(&self.row[i..i + w]) {
                    *o = op(*o, v);
                }
            }
        }
        for y in 0..h {
            let out = &mut dst[y * w..(y + 1) * w];
            out.copy_from_slice(&self.tmp[y.saturating_sub(a) * w..][..w]);
            for i in 1..k {
                let yy = (y + i).saturating_sub(a).min(h - 1);
                for (o, &v) in out.iter_mut().zip(&self.tmp[yy * w..(yy + 1) * w]) {
                    *o = op(*o, v);
                }
            }
        }
    }
}

/// `out[x] = max (or min) of ins[i][x]` over the K inputs.
#[inline(always)]
fn combine<const K: usize, const MAX: bool>(ins: [&[u8]; K], out: &mut [u8]) {
    let w = out.len();
    for s in &ins {
        assert_eq!(s.len(), w);
    }
    for x in 0..w {
        let mut m = ins[0][x];
        for s in &ins[1..] {
            let v = s[x];
            m = if MAX { m.max(v) } else { m.min(v) };
        }
        out[x] = m;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{self, Mat, Point, Size};
    use opencv::imgproc;
    use opencv::prelude::*;
    use rand::{RngExt, SeedableRng};

    fn opencv_reference(gray: &Mat, block: u32, offset: f64, k: u32) -> (Vec<u8>, Vec<u8>) {
        let mut bin = Mat::default();
        imgproc::adaptive_threshold(
            gray,
            &mut bin,
            255.0,
            imgproc::ADAPTIVE_THRESH_MEAN_C,
            imgproc::THRESH_BINARY_INV,
            block as i32,
            offset,
        )
        .unwrap();
        let kernel = imgproc::get_structuring_element(
            imgproc::MORPH_RECT,
            Size::new(k as i32, k as i32),
            Point::new(-1, -1),
        )
        .unwrap();
        let mut closed = Mat::default();
        imgproc::morphology_ex(
            &bin,
            &mut closed,
            imgproc::MORPH_CLOSE,
            &kernel,
            Point::new(-1, -1),
            1,
            core::BORDER_CONSTANT,
            imgproc::morphology_default_border_value().unwrap(),
        )
        .unwrap();
        (
            bin.data_bytes().unwrap().to_vec(),
            closed.data_bytes().unwrap().to_vec(),
        )
    }

    fn check(gray: &Mat, block: u32, offset: f64, k: u32, what: &str) {
        let (w, h) = (gray.cols() as usize, gray.rows() as usize);
        let (ref_bin, ref_closed) = opencv_reference(gray, block, offset, k);
        let mut b = Binarizer::default();
        let mut bin = vec![0u8; w * h];
        let mut closed = vec![0u8; w * h];
        // the dispatched (AVX2 where available) and the portable build of the same code, each
        // twice: reused buffers must not leak state between frames
        for round in 0..4 {
            if round < 2 {
                b.threshold_inv(gray.data_bytes().unwrap(), w, h, block, offset, &mut bin);
                b.close(&bin, w, h, k, &mut closed);
            } else {
                b.threshold_inv_body(gray.data_bytes().unwrap(), w, h, block, offset, &mut bin);
                b.close_body(&bin, w, h, k, &mut closed);
            }
            let bad = bin.iter().zip(&ref_bin).position(|(a, b)| a != b);
            assert!(
                bad.is_none(),
                "{what}: threshold differs at pixel {bad:?} (block {block}, C {offset})"
            );
            let bad = closed.iter().zip(&ref_closed).position(|(a, b)| a != b);
            assert!(
                bad.is_none(),
                "{what}: close differs at pixel {bad:?} (k {k})"
            );
        }
    }

    fn random_image(w: i32, h: i32, seed: u64, smooth: bool) -> Mat {
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(seed);
        let mut m = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, 0.0.into()).unwrap();
        {
            let d = m.data_bytes_mut().unwrap();
            for (i, v) in d.iter_mut().enumerate() {
                *v = if smooth {
                    // blobs and gradients with noise: many threshold decisions near the offset
                    let (x, y) = ((i as i32 % w) as f64, (i as i32 / w) as f64);
                    let base = 128.0 + 60.0 * ((x / 17.0).sin() * (y / 23.0).cos());
                    (base + rng.random_range(-9.0..9.0)).clamp(0.0, 255.0) as u8
                } else {
                    rng.random_range(0..=255u8)
                };
            }
        }
        m
    }

    #[test]
    fn matches_opencv_on_random_and_smooth_images() {
        for (seed, (w, h)) in [(640, 480), (37, 29), (5, 7), (1, 9), (64, 1)]
            .into_iter()
            .enumerate()
        {
            for smooth in [false, true] {
                let g = random_image(w, h, seed as u64, smooth);
                for (block, offset, k) in [
                    (5, 7.0, 5),
                    (3, 0.0, 3),
                    (7, 2.5, 4),
                    (15, -3.0, 1),
                    (9, 1.0, 7),
                    (5, 7.9, 6),
                ] {
                    check(&g, block, offset, k, &format!("{w}×{h} smooth={smooth}"));
                }
            }
        }
    }

    #[test]
    fn matches_opencv_on_synthetic_frames() {
        use crate::vision::synthetic::{self, box_prism, disc_prism};
        let (json, t) = synthetic::nadir_camera(0.0, 0.0, 0.40, [0.0; 5]);
        let cam = crate::vision::camera::Camera::new(&json, t, 640, 480, "test").unwrap();
        let prisms = [
            box_prism(0.01, -0.02, 0.3, 0.10, 0.02, 0.02, 35.0),
            disc_prism(-0.1, 0.06, 0.018, 0.02, 220.0),
            // crossing the image border
            box_prism(0.23, 0.0, 0.0, 0.08, 0.03, 0.02, 60.0),
        ];
        let img = synthetic::render(&cam, &prisms, 185.0, 3.0, 1).unwrap();
        check(&img, 5, 7.0, 5, "synthetic");
    }

    /// External contours that can be objects (≥ 8 points, area > 4 px²), in OpenCV's order.
    fn object_contours(img: &[u8], w: usize, h: usize) -> Vec<Vec<Point>> {
        let mut m =
            Mat::new_rows_cols_with_default(h as i32, w as i32, core::CV_8UC1, 0.0.into()).unwrap();
        m.data_bytes_mut().unwrap().copy_from_slice(img);
        let mut cs = opencv::core::Vector::<opencv::core::Vector<Point>>::new();
        imgproc::find_contours(
            &m,
            &mut cs,
            imgproc::RETR_EXTERNAL,
            imgproc::CHAIN_APPROX_NONE,
            Point::new(0, 0),
        )
        .unwrap();
        cs.iter()
            .filter(|c| c.len() >= 8 && imgproc::contour_area(c, false).unwrap() > 4.0)
            .map(|c| c.to_vec())
            .collect()
    }

    #[test]
    fn speck_removal_keeps_every_possible_object() {
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(11);
        let mut removed_any = 0;
        for case in 0..40 {
            let (w, h) = (rng.random_range(5..120usize), rng.random_range(5..90usize));
            let density = [0.02, 0.08, 0.2, 0.35, 0.5][case % 5];
            let mut img: Vec<u8> = (0..w * h)
                .map(|_| if rng.random_bool(density) { 255 } else { 0 })
                .collect();
            // rings around single dots and around specks (holes holding components)
            for _ in 0..3 {
                let (cx, cy) = (rng.random_range(3..w.max(4)), rng.random_range(3..h.max(4)));
                for (dx, dy) in [(-2i32, -2i32), (-1, -2), (0, -2), (1, -2), (2, -2), (2, -1)]
                    .iter()
                    .chain(&[(2, 0), (2, 1), (2, 2), (1, 2), (0, 2), (-1, 2), (-2, 2)])
                    .chain(&[(-2, 1), (-2, 0), (-2, -1)])
                {
                    let (x, y) = (cx as i32 + dx, cy as i32 + dy);
                    if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                        img[y as usize * w + x as usize] = 255;
                    }
                }
                for (dx, dy) in [(-1i32, -1i32), (0, -1), (1, -1), (-1, 0), (1, 0)]
                    .iter()
                    .chain(&[(-1, 1), (0, 1), (1, 1)])
                {
                    let (x, y) = (cx as i32 + dx, cy as i32 + dy);
                    if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                        img[y as usize * w + x as usize] = 0;
                    }
                }
                if cy < h && cx < w {
                    img[cy * w + cx] = 255;
                }
            }
            let want = object_contours(&img, w, h);
            let mut b = Binarizer::default();
            let mut a = img.clone();
            b.remove_specks(&mut a, w, h);
            assert_eq!(
                object_contours(&a, w, h),
                want,
                "case {case} ({w}×{h}, {density})"
            );
            removed_any += img.iter().zip(&a).filter(|(x, y)| x != y).count();
        }
        assert!(
            removed_any > 100,
            "the test removed only {removed_any} pixels"
        );
    }

    #[test]
    fn division_rule_is_rounding() {
        // OpenCV's fixed-point rule equals round(sum / d) for every possible 8-bit box sum
        for d in [9u32, 25, 49, 225] {
            let (dd, ds) = div_params(d);
            for s in 0..=255 * d {
                assert_eq!(((s + dd) * ds) >> 23, (s + d / 2) / d, "d {d} s {s}");
            }
        }
    }
}
