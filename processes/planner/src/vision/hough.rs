//! OpenCV's probabilistic Hough transform (`cv::HoughLinesP`, Matas et al.) ported step for
//! step, so that it gives the same segments in the same order: the same fixed-seed `cv::RNG`
//! picking the points, the same single-precision trigonometric table and rounding, the same
//! fixed-point walk along the line and the same "un-voting" of the points of a found line.
//! What differs is only how it runs: the votes of a point for all angles are computed as one
//! vector loop before they are added, the buffers are reused from call to call, and the input is
//! the object's contour pixels directly (no image to scan).
//!
//! The tests compare it with `cv::HoughLinesP` on contour images of rendered, synthetic and
//! random shapes and on random point clouds, for the thesis's parameter sets and others.

/// Parameters as `cv::HoughLinesP` takes them.
#[derive(Debug, Clone, Copy)]
pub struct HoughParams {
    pub rho: f64,
    pub theta: f64,
    pub threshold: i32,
    pub min_line_length: f64,
    pub max_line_gap: f64,
}

/// The `cv::RNG` multiply-with-carry generator.
struct CvRng(u64);

impl CvRng {
    const COEFF: u64 = 4_164_903_690;
    fn next(&mut self) -> u32 {
        self.0 = (self.0 & 0xffff_ffff) * Self::COEFF + (self.0 >> 32);
        self.0 as u32
    }
    /// `RNG::uniform(0, n)` for n > 0.
    fn below(&mut self, n: u32) -> u32 {
        self.next() % n
    }
}

/// `cvRound` of a float (round half to even, as `cvtss2si` does).
#[inline(always)]
fn round_f32(v: f32) -> i32 {
    v.round_ties_even() as i32
}

/// `cvRound` of a double.
fn round_f64(v: f64) -> i32 {
    v.round_ties_even() as i32
}

/// The number of angles, or `None` when OpenCV versions would disagree on it (then the caller
/// uses OpenCV itself): `computeNumangle(0, π, θ)` of newer versions and `cvRound(π / θ)` of
/// older ones agree for steps that divide π (1°, 3°, …).
fn numangle(theta: f64) -> Option<usize> {
    let pi = std::f64::consts::PI;
    let mut n = (pi / theta).floor() as i64 + 1;
    if n > 1 && (pi - (n - 1) as f64 * theta).abs() < theta / 2.0 {
        n -= 1;
    }
    let old = round_f64(pi / theta) as i64;
    (n == old && n >= 1).then_some(n as usize)
}

/// Reused buffers of the transform.
#[derive(Debug, Default)]
pub struct HoughP {
    mask: Vec<u8>,
    nz: Vec<(i32, i32)>,
    accum: Vec<i32>,
    accum16: Vec<i16>,
    cos: Vec<f32>,
    sin: Vec<f32>,
    base: Vec<i32>,
    r: Vec<i32>,
    vals: Vec<i32>,
}

impl HoughP {
    /// Whether the port covers these parameters (else use OpenCV).
    pub fn supports(p: &HoughParams) -> bool {
        p.rho > 0.0
            && p.theta > 0.0
            && (p.theta as f32) > 0.0
            && (p.rho as f32) > 0.0
            && numangle(f64::from(p.theta as f32)).is_some()
            && p.min_line_length.abs() < 1e9
            && p.max_line_gap.abs() < 1e9
    }

    /// `cv::HoughLinesP` on a `w × h` image whose non-zero pixels are `points` (image
    /// coordinates, duplicates allowed): appends `[x0, y0, x1, y1]` per segment to `out`.
    pub fn lines(
        &mut self,
        points: &[(i32, i32)],
        w: usize,
        h: usize,
        p: &HoughParams,
        out: &mut Vec<[i32; 4]>,
    ) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above)
            unsafe { self.lines_avx2(points, w, h, p, out) };
            return;
        }
        self.lines_body(points, w, h, p, out);
    }

    /// The same code compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn lines_avx2(
        &mut self,
        points: &[(i32, i32)],
        w: usize,
        h: usize,
        p: &HoughParams,
        out: &mut Vec<[i32; 4]>,
    ) {
        self.lines_body(points, w, h, p, out);
    }

    #[inline(always)]
    fn lines_body(
        &mut self,
        points: &[(i32, i32)],
        w: usize,
        h: usize,
        p: &HoughParams,
        out: &mut Vec<[i32; 4]>,
    ) {
        assert!(Self::supports(p), "unsupported Hough parameters {p:?}");
        // HoughLinesP → HoughLinesProbabilistic((float)rho, (float)theta, threshold,
        // cvRound(minLineLength), cvRound(maxGap))
        let rho = p.rho as f32;
        let theta = p.theta as f32;
        let threshold = p.threshold;
        let line_length = round_f64(p.min_line_length);
        let line_gap = round_f64(p.max_line_gap);
        let irho = 1.0f32 / rho;
        let na = numangle(f64::from(theta)).expect("checked by supports");
        // OpenCV allocates round((2(w + h) + 1) / rho) rho bins centred on 0; every vote lies
        // within ±hypot(w, h)/rho, so a narrower row with the same centre holds the same counts
        // (smaller accumulator to clear and to scatter into)
        let reach = ((w as f64).hypot(h as f64) / f64::from(rho)).ceil() as usize + 2;
        let numrho = (2 * reach + 1).min(round_f32(((w + h) * 2 + 1) as f32 / rho) as usize);
        let half = ((numrho as i32) - 1) / 2;
        let (wi, hi) = (w as i32, h as i32);

        self.cos.clear();
        self.sin.clear();
        for n in 0..na {
            let a = n as f64 * f64::from(theta);
            self.cos.push((a.cos() * f64::from(irho)) as f32);
            self.sin.push((a.sin() * f64::from(irho)) as f32);
        }
        self.r.clear();
        self.r.resize(na, 0);
        self.vals.clear();
        self.vals.resize(na, 0);
        self.base.clear();
        self.base
            .extend((0..na).map(|n| (n * numrho) as i32 + half));

        // stage 1: the non-zero points in raster order, and the mask
        self.mask.clear();
        self.mask.resize(w * h, 0);
        for &(x, y) in points {
            assert!(
                x >= 0 && y >= 0 && x < wi && y < hi,
                "point ({x}, {y}) outside"
            );
            self.mask[y as usize * w + x as usize] = 1;
        }
        self.nz.clear();
        for y in 0..h {
            let row = &self.mask[y * w..(y + 1) * w];
            for (x, &m) in row.iter().enumerate() {
                if m != 0 {
                    self.nz.push((x as i32, y as i32));
                }
            }
        }

        // stage 2: all points in random order; counts stay within ±(number of points), so a
        // 16-bit accumulator (half the memory to clear and scatter into) holds them when there
        // are fewer than 32768 points
        let (na_, numrho_) = (na, numrho);
        let HoughP {
            mask,
            nz,
            accum,
            accum16,
            cos,
            sin,
            base,
            r: rbuf,
            vals,
        } = self;
        let st = Stage2 {
            w,
            h,
            threshold,
            line_length,
            line_gap,
            cos: &cos[..na_],
            sin: &sin[..na_],
            base: &base[..na_],
        };
        let (rbuf, vals) = (&mut rbuf[..na_], &mut vals[..na_]);
        if nz.len() < i16::MAX as usize {
            accum16.clear();
            accum16.resize(na_ * numrho_, 0);
            st.run(mask, nz, accum16, rbuf, vals, out);
        } else {
            accum.clear();
            accum.resize(na_ * numrho_, 0);
            st.run(mask, nz, accum, rbuf, vals, out);
        }
    }
}

/// A cell of the accumulator.
trait Cell: Copy {
    /// Adds a vote; returns the new count.
    fn vote(&mut self) -> i32;
    fn unvote(&mut self);
}

impl Cell for i16 {
    #[inline(always)]
    fn vote(&mut self) -> i32 {
        *self += 1;
        i32::from(*self)
    }
    #[inline(always)]
    fn unvote(&mut self) {
        *self -= 1;
    }
}

impl Cell for i32 {
    #[inline(always)]
    fn vote(&mut self) -> i32 {
        *self += 1;
        *self
    }
    #[inline(always)]
    fn unvote(&mut self) {
        *self -= 1;
    }
}

/// What stage 2 (voting, walking, un-voting) reads.
struct Stage2<'a> {
    w: usize,
    h: usize,
    threshold: i32,
    line_length: i32,
    line_gap: i32,
    cos: &'a [f32],
    sin: &'a [f32],
    base: &'a [i32],
}

impl Stage2<'_> {
    #[inline(always)]
    fn run<C: Cell>(
        &self,
        mask: &mut [u8],
        nz: &mut [(i32, i32)],
        accum: &mut [C],
        rbuf: &mut [i32],
        vals: &mut [i32],
        out: &mut Vec<[i32; 4]>,
    ) {
        let (w, threshold, line_length, line_gap) =
            (self.w, self.threshold, self.line_length, self.line_gap);
        let (wi, hi) = (self.w as i32, self.h as i32);
        let (cos, sin, base) = (self.cos, self.sin, self.base);
        let mut rng = CvRng(u64::MAX);
        let mut count = nz.len();
        while count > 0 {
            let idx = rng.below(count as u32) as usize;
            let (j, i) = nz[idx];
            nz[idx] = nz[count - 1];
            count -= 1;
            if mask[i as usize * w + j as usize] == 0 {
                continue;
            }
            // the point's rho bin for every angle (one vector loop), then the votes
            votes(j, i, cos, sin, base, rbuf);
            for (&r, v) in rbuf.iter().zip(vals.iter_mut()) {
                let cell = &mut accum[r as usize];
                *v = cell.vote();
            }
            // OpenCV keeps the first angle with the strictly largest count above threshold − 1
            let max_val = vals.iter().copied().max().unwrap_or(i32::MIN);
            if max_val < threshold {
                continue;
            }
            let max_n = vals.iter().position(|&v| v == max_val).unwrap_or(0);
            // walk from the point both ways along the found line
            let a = -sin[max_n];
            let b = cos[max_n];
            const SHIFT: i32 = 16;
            let (mut x0, mut y0) = (j, i);
            let (dx0, dy0, xflag);
            if a.abs() > b.abs() {
                xflag = true;
                dx0 = if a > 0.0 { 1 } else { -1 };
                dy0 = round_f32(b * (1 << SHIFT) as f32 / a.abs());
                y0 = (y0 << SHIFT) + (1 << (SHIFT - 1));
            } else {
                xflag = false;
                dy0 = if b > 0.0 { 1 } else { -1 };
                dx0 = round_f32(a * (1 << SHIFT) as f32 / b.abs());
                x0 = (x0 << SHIFT) + (1 << (SHIFT - 1));
            }
            let at = |x: i32, y: i32| {
                if xflag {
                    (x, y >> SHIFT)
                } else {
                    (x >> SHIFT, y)
                }
            };
            let mut line_end = [(0i32, 0i32); 2];
            for (k, end) in line_end.iter_mut().enumerate() {
                let (dx, dy) = if k > 0 { (-dx0, -dy0) } else { (dx0, dy0) };
                let (mut x, mut y) = (x0, y0);
                let mut gap = 0;
                loop {
                    let (j1, i1) = at(x, y);
                    if j1 < 0 || j1 >= wi || i1 < 0 || i1 >= hi {
                        break;
                    }
                    if mask[i1 as usize * w + j1 as usize] != 0 {
                        gap = 0;
                        *end = (j1, i1);
                    } else {
                        gap += 1;
                        if gap > line_gap {
                            break;
                        }
                    }
                    x += dx;
                    y += dy;
                }
            }
            let good_line = (line_end[1].0 - line_end[0].0).abs() >= line_length
                || (line_end[1].1 - line_end[0].1).abs() >= line_length;
            // clear the line's points; a kept line takes back their votes
            for (k, end) in line_end.iter().enumerate() {
                let (dx, dy) = if k > 0 { (-dx0, -dy0) } else { (dx0, dy0) };
                let (mut x, mut y) = (x0, y0);
                loop {
                    let (j1, i1) = at(x, y);
                    let m = i1 as usize * w + j1 as usize;
                    if mask[m] != 0 {
                        if good_line {
                            votes(j1, i1, cos, sin, base, rbuf);
                            for &r in rbuf.iter() {
                                accum[r as usize].unvote();
                            }
                        }
                        mask[m] = 0;
                    }
                    if (j1, i1) == *end {
                        break;
                    }
                    x += dx;
                    y += dy;
                }
            }
            if good_line {
                out.push([line_end[0].0, line_end[0].1, line_end[1].0, line_end[1].1]);
            }
        }
    }
}

/// The accumulator cell of the point for every angle n: `base[n] + cvRound(j·cos[n] +
/// i·sin[n])` in single precision as OpenCV computes it (`base[n] = n·numrho + (numrho − 1)/2`,
/// numrho the row length).
#[inline(always)]
fn votes(j: i32, i: i32, cos: &[f32], sin: &[f32], base: &[i32], r: &mut [i32]) {
    let (jf, if_) = (j as f32, i as f32);
    for (((r, &c), &s), &b) in r.iter_mut().zip(cos).zip(sin).zip(base) {
        let v = (jf * c + if_ * s).round_ties_even();
        debug_assert!(v.is_finite() && v.abs() < 1e8);
        // SAFETY: |v| ≤ (w + h) / rho: finite and far inside the i32 range (the image is small)
        *r = unsafe { v.to_int_unchecked::<i32>() } + b;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{self, Mat, Vec4i, Vector};
    use opencv::imgproc;
    use opencv::prelude::*;
    use rand::{Rng, RngExt, SeedableRng};

    /// `cv::HoughLinesP` on the image of the points.
    pub(crate) fn opencv_lines(
        points: &[(i32, i32)],
        w: usize,
        h: usize,
        p: &HoughParams,
    ) -> Vec<[i32; 4]> {
        let mut img =
            Mat::new_rows_cols_with_default(h as i32, w as i32, core::CV_8UC1, 0.0.into()).unwrap();
        {
            let d = img.data_bytes_mut().unwrap();
            for &(x, y) in points {
                d[y as usize * w + x as usize] = 255;
            }
        }
        let mut lines: Vector<Vec4i> = Vector::new();
        imgproc::hough_lines_p(
            &img,
            &mut lines,
            p.rho,
            p.theta,
            p.threshold,
            p.min_line_length,
            p.max_line_gap,
        )
        .unwrap();
        lines.iter().map(|l| [l[0], l[1], l[2], l[3]]).collect()
    }

    pub(crate) fn thesis_sets() -> Vec<HoughParams> {
        let g = rt_config::GraspConfig::default();
        [g.hough_small, g.hough_large]
            .iter()
            .map(|h| HoughParams {
                rho: h.rho_px,
                theta: h.theta_deg.to_radians(),
                threshold: h.threshold,
                min_line_length: h.min_line_length_px,
                max_line_gap: h.max_line_gap_px,
            })
            .collect()
    }

    fn check(points: &[(i32, i32)], w: usize, h: usize, p: &HoughParams, what: &str) -> usize {
        let want = opencv_lines(points, w, h, p);
        let mut hp = HoughP::default();
        for round in 0..3 {
            let mut got = Vec::new();
            if round < 2 {
                hp.lines(points, w, h, p, &mut got);
            } else {
                hp.lines_body(points, w, h, p, &mut got);
            }
            assert_eq!(got, want, "{what}: {p:?}");
        }
        want.len()
    }

    /// The outline of a filled random polygon (what contours of objects look like).
    fn polygon_outline(rng: &mut impl Rng, w: i32, h: i32) -> Vec<(i32, i32)> {
        let n = rng.random_range(3..9);
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        let mut pts = Vector::<core::Point>::new();
        let rot = rng.random_range(0.0..6.3);
        for k in 0..n {
            let a = rot + k as f64 * std::f64::consts::TAU / n as f64;
            let r = rng.random_range(0.3..0.48) * (w.min(h) as f64);
            pts.push(core::Point::new(
                (cx + r * a.cos()).round() as i32,
                (cy + r * a.sin()).round() as i32,
            ));
        }
        let mut img = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, 0.0.into()).unwrap();
        let mut v = Vector::<Vector<core::Point>>::new();
        v.push(pts);
        imgproc::fill_poly(
            &mut img,
            &v,
            255.0.into(),
            imgproc::LINE_8,
            0,
            core::Point::new(0, 0),
        )
        .unwrap();
        let mut cs = Vector::<Vector<core::Point>>::new();
        imgproc::find_contours(
            &img,
            &mut cs,
            imgproc::RETR_EXTERNAL,
            imgproc::CHAIN_APPROX_NONE,
            core::Point::new(0, 0),
        )
        .unwrap();
        cs.iter()
            .flat_map(|c| c.iter().map(|p| (p.x, p.y)).collect::<Vec<_>>())
            .collect()
    }

    #[test]
    fn rng_matches_opencv() {
        let mut ours = CvRng(u64::MAX);
        let mut theirs = core::RNG::new(u64::MAX).unwrap();
        for n in 1..2000u32 {
            assert_eq!(ours.below(n) as i32, theirs.uniform(0, n as i32).unwrap());
        }
    }

    #[test]
    fn matches_opencv_on_polygon_outlines_and_clouds() {
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(4);
        let mut sets = thesis_sets();
        sets.push(HoughParams {
            rho: 2.0,
            theta: 2f64.to_radians(),
            threshold: 20,
            min_line_length: 10.4,
            max_line_gap: 2.5,
        });
        let mut lines = 0;
        for case in 0..60 {
            let (w, h) = (rng.random_range(20..260), rng.random_range(20..200));
            let pts = if case % 5 == 4 {
                // scattered points with some collinear runs
                let mut v: Vec<(i32, i32)> = (0..rng.random_range(10..400))
                    .map(|_| (rng.random_range(0..w), rng.random_range(0..h)))
                    .collect();
                let y = rng.random_range(0..h);
                v.extend((0..w).step_by(2).map(|x| (x, y)));
                v
            } else {
                polygon_outline(&mut rng, w, h)
            };
            for p in &sets {
                lines += check(&pts, w as usize, h as usize, p, &format!("case {case}"));
            }
        }
        assert!(
            lines > 200,
            "only {lines} lines: the comparison saw too little"
        );
    }

    #[test]
    fn matches_opencv_with_many_points() {
        // more than 32767 points: the 32-bit accumulator
        let (w, h) = (200usize, 190usize);
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(9);
        let pts: Vec<(i32, i32)> = (0..h as i32)
            .flat_map(|y| (0..w as i32).map(move |x| (x, y)))
            .filter(|_| rng.random_bool(0.95))
            .collect();
        assert!(pts.len() > 33_000);
        let p = thesis_sets()[0];
        assert!(check(&pts, w, h, &p, "dense") > 10);
    }
}
