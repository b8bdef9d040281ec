//! Frame sources: `v4l2:/dev/videoN` (OpenCV VideoCapture, V4L2 backend), `files:GLOB` and `sim`
//! (`sim/frame` from robot-sim), plus the reconnect-with-backoff wrapper every source runs in.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc, videoio};
use shared_types::frame::{FrameService, FrameSource, FrameSubscriber, PixelFormat, monotonic_ns};

/// A parsed source (`[camera] source` or `--source`): `v4l2:/dev/videoN` | `files:GLOB` | `sim`.
pub use rt_config::{CameraSource as SourceSpec, CameraSourceError};

/// A grabbed frame (owned pixels, tightly packed rows).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
    pub data: Vec<u8>,
    /// CLOCK_MONOTONIC at capture.
    pub capture_wall_time_ns: u64,
    /// Joints and robot time at capture when the source knows them (the simulator does).
    pub q_rad: Option<[f64; 7]>,
    pub capture_robot_time_ns: Option<u64>,
    /// Sequence number at the source (sim/frame seq, file index, camera frame count).
    pub source_seq: u64,
    pub source: FrameSource,
}

/// What one grab produced.
#[derive(Debug)]
pub enum Grab {
    Frame(Frame),
    /// Nothing yet (timeout); try again.
    Idle,
    /// The source is exhausted (`files:` without `--loop`).
    End,
}

/// Errors of a source.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error(transparent)]
    Spec(#[from] CameraSourceError),
    #[error(
        "unable to open {spec} since the device {device} does not exist (video devices present: {present})"
    )]
    DeviceMissing {
        spec: String,
        device: String,
        present: String,
    },
    #[error("unable to open {spec} since {reason}")]
    Open { spec: String, reason: String },
    #[error("unable to read a frame from {spec} since {reason}")]
    Read { spec: String, reason: String },
    #[error("unable to read {spec} since no file matches the pattern")]
    NoFiles { spec: String },
}

impl SourceError {
    /// Errors where waiting and reopening may help (device unplugged, files removed).
    pub fn is_transient(&self) -> bool {
        !matches!(self, SourceError::Spec(_))
    }

    /// The device is not there at all (exit 69 at start-up, DESIGN.md §9).
    pub fn is_device_missing(&self) -> bool {
        matches!(self, SourceError::DeviceMissing { .. })
    }
}

/// Reconnect counters of a source.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SourceHealth {
    pub reconnects: u64,
    pub failures: u64,
    pub last_error: Option<String>,
}

/// A frame source.
pub trait Capture {
    /// Wait (briefly) for the next frame.
    fn grab(&mut self) -> Result<Grab, SourceError>;
    /// Reconnect counters (sources that never reconnect report zeros).
    fn health(&self) -> SourceHealth {
        SourceHealth::default()
    }
}

// ---------------------------------------------------------------- files

/// Match `name` against a glob with `*` and `?`.
pub fn glob_match(pat: &str, name: &str) -> bool {
    let p: Vec<char> = pat.chars().collect();
    let n: Vec<char> = name.chars().collect();
    let (mut pi, mut ni, mut star, mut mark) = (0, 0, None, 0);
    while ni < n.len() {
        if pi < p.len() && (p[pi] == '?' || p[pi] == n[ni]) {
            pi += 1;
            ni += 1;
        } else if pi < p.len() && p[pi] == '*' {
            star = Some(pi);
            mark = ni;
            pi += 1;
        } else if let Some(s) = star {
            pi = s + 1;
            mark += 1;
            ni = mark;
        } else {
            return false;
        }
    }
    while pi < p.len() && p[pi] == '*' {
        pi += 1;
    }
    pi == p.len()
}

/// Expand a glob whose wildcards are in the file name (`dir/frame-*.png`), sorted by name.
pub fn expand_glob(pattern: &str) -> Vec<PathBuf> {
    let path = Path::new(pattern);
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let Some(fname) = path.file_name().and_then(|f| f.to_str()) else {
        return Vec::new();
    };
    let mut out: Vec<PathBuf> = match std::fs::read_dir(dir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| {
                p.is_file()
                    && p.file_name()
                        .and_then(|f| f.to_str())
                        .is_some_and(|f| glob_match(fname, f))
            })
            .collect(),
        Err(_) => Vec::new(),
    };
    out.sort();
    out
}

/// Decode an image file with OpenCV into a packed frame.
pub fn read_image(path: &Path, format: PixelFormat) -> Result<Frame, String> {
    let flags = match format {
        PixelFormat::Gray8 => imgcodecs::IMREAD_GRAYSCALE,
        _ => imgcodecs::IMREAD_COLOR,
    };
    let m = imgcodecs::imread(path, flags).map_err(|e| e.to_string())?;
    if m.empty() {
        return Err(format!("{} could not be decoded", path.display()));
    }
    let mut f = mat_to_frame(&m, FrameSource::Files)?;
    if format == PixelFormat::Rgb8 && f.format == PixelFormat::Bgr8 {
        for px in f.data.chunks_exact_mut(3) {
            px.swap(0, 2);
        }
        f.format = PixelFormat::Rgb8;
    }
    Ok(f)
}

fn mat_to_frame(m: &Mat, source: FrameSource) -> Result<Frame, String> {
    let ch = m.channels();
    let format = match ch {
        1 => PixelFormat::Gray8,
        3 => PixelFormat::Bgr8,
        n => return Err(format!("{n} channels are not supported")),
    };
    let m = if m.is_continuous() {
        m.clone()
    } else {
        m.try_clone().map_err(|e| e.to_string())?
    };
    let data = m.data_bytes().map_err(|e| e.to_string())?.to_vec();
    Ok(Frame {
        width: m.cols() as u32,
        height: m.rows() as u32,
        format,
        data,
        capture_wall_time_ns: monotonic_ns(),
        q_rad: None,
        capture_robot_time_ns: None,
        source_seq: 0,
        source,
    })
}

/// `files:GLOB`: every matching file in name order, once or looping, at `rate_hz`.
pub struct FilesSource {
    spec: String,
    pattern: String,
    files: Vec<PathBuf>,
    next: usize,
    looping: bool,
    period: Duration,
    next_due: Instant,
    format: PixelFormat,
    count: u64,
}

impl FilesSource {
    pub fn open(
        pattern: &str,
        looping: bool,
        rate_hz: f64,
        format: PixelFormat,
    ) -> Result<Self, SourceError> {
        let spec = format!("files:{pattern}");
        let files = expand_glob(pattern);
        if files.is_empty() {
            return Err(SourceError::NoFiles { spec });
        }
        Ok(FilesSource {
            spec,
            pattern: pattern.into(),
            files,
            next: 0,
            looping,
            period: Duration::from_secs_f64(1.0 / rate_hz.max(1e-3)),
            next_due: Instant::now(),
            format,
            count: 0,
        })
    }
}

impl Capture for FilesSource {
    fn grab(&mut self) -> Result<Grab, SourceError> {
        if self.next >= self.files.len() {
            if !self.looping {
                return Ok(Grab::End);
            }
            // re-scan: files may have been added or removed
            self.files = expand_glob(&self.pattern);
            self.next = 0;
            if self.files.is_empty() {
                return Err(SourceError::NoFiles {
                    spec: self.spec.clone(),
                });
            }
        }
        let now = Instant::now();
        if now < self.next_due {
            std::thread::sleep((self.next_due - now).min(Duration::from_millis(20)));
            if Instant::now() < self.next_due {
                return Ok(Grab::Idle);
            }
        }
        self.next_due = self.next_due.max(now - self.period) + self.period;
        let path = self.files[self.next].clone();
        self.next += 1;
        match read_image(&path, self.format) {
            Ok(mut f) => {
                self.count += 1;
                f.source_seq = self.count;
                Ok(Grab::Frame(f))
            }
            Err(reason) => Err(SourceError::Read {
                spec: format!("{} ({})", self.spec, path.display()),
                reason,
            }),
        }
    }
}

// ---------------------------------------------------------------- v4l2

/// Video devices present, for error messages.
pub fn list_video_devices() -> String {
    let mut v: Vec<String> = std::fs::read_dir("/dev")
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().into_string().ok())
                .filter(|n| n.starts_with("video"))
                .map(|n| format!("/dev/{n}"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

/// V4L2 pixel format requested from the camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum V4l2Fourcc {
    Mjpg,
    Yuyv,
}

/// `v4l2:/dev/videoN` through OpenCV's V4L2 backend (frames arrive as BGR, converted to grey on
/// request).
pub struct V4l2Source {
    spec: String,
    cap: videoio::VideoCapture,
    format: PixelFormat,
    mat: Mat,
    count: u64,
}

impl V4l2Source {
    pub fn open(
        device: &Path,
        width: u32,
        height: u32,
        fourcc: V4l2Fourcc,
        fps: f64,
        format: PixelFormat,
    ) -> Result<Self, SourceError> {
        let spec = format!("v4l2:{}", device.display());
        if !device.exists() {
            return Err(SourceError::DeviceMissing {
                spec,
                device: device.display().to_string(),
                present: list_video_devices(),
            });
        }
        let open_err = |reason: String| SourceError::Open {
            spec: spec.clone(),
            reason,
        };
        let mut cap = videoio::VideoCapture::from_file(device, videoio::CAP_V4L2)
            .map_err(|e| open_err(e.to_string()))?;
        if !cap.is_opened().map_err(|e| open_err(e.to_string()))? {
            return Err(open_err(
                "the V4L2 backend could not open it (not a capture device, busy, or no permission)"
                    .into(),
            ));
        }
        let cc = match fourcc {
            V4l2Fourcc::Mjpg => videoio::VideoWriter::fourcc('M', 'J', 'P', 'G'),
            V4l2Fourcc::Yuyv => videoio::VideoWriter::fourcc('Y', 'U', 'Y', 'V'),
        }
        .map_err(|e| open_err(e.to_string()))?;
        let set = |cap: &mut videoio::VideoCapture, p: i32, v: f64| cap.set(p, v).unwrap_or(false);
        set(&mut cap, videoio::CAP_PROP_FOURCC, cc as f64);
        set(&mut cap, videoio::CAP_PROP_FRAME_WIDTH, width as f64);
        set(&mut cap, videoio::CAP_PROP_FRAME_HEIGHT, height as f64);
        set(&mut cap, videoio::CAP_PROP_FPS, fps);
        set(&mut cap, videoio::CAP_PROP_BUFFERSIZE, 1.0);
        let w = cap.get(videoio::CAP_PROP_FRAME_WIDTH).unwrap_or(0.0);
        let h = cap.get(videoio::CAP_PROP_FRAME_HEIGHT).unwrap_or(0.0);
        if (w as u32, h as u32) != (width, height) {
            tracing::warn!("{spec} delivers {w}x{h}, not the requested {width}x{height}");
        }
        Ok(V4l2Source {
            spec,
            cap,
            format,
            mat: Mat::default(),
            count: 0,
        })
    }
}

impl Capture for V4l2Source {
    fn grab(&mut self) -> Result<Grab, SourceError> {
        let read_err = |spec: &str, reason: String| SourceError::Read {
            spec: spec.into(),
            reason,
        };
        let ok = self
            .cap
            .read(&mut self.mat)
            .map_err(|e| read_err(&self.spec, e.to_string()))?;
        if !ok || self.mat.empty() {
            return Err(read_err(
                &self.spec,
                "the device returned no frame (unplugged?)".into(),
            ));
        }
        let stamp = monotonic_ns();
        let m = if self.format == PixelFormat::Gray8 && self.mat.channels() == 3 {
            let mut g = Mat::default();
            imgproc::cvt_color_def(&self.mat, &mut g, imgproc::COLOR_BGR2GRAY)
                .map_err(|e| read_err(&self.spec, e.to_string()))?;
            g
        } else {
            self.mat.clone()
        };
        let mut f = mat_to_frame(&m, FrameSource::V4l2).map_err(|r| read_err(&self.spec, r))?;
        self.count += 1;
        f.capture_wall_time_ns = stamp;
        f.source_seq = self.count;
        Ok(Grab::Frame(f))
    }
}

// ---------------------------------------------------------------- sim

/// `sim`: frames robot-sim renders of its live scene, from `sim/frame`. A restarted robot-sim is
/// picked up automatically (iceoryx2 connects new publishers on the next receive).
pub struct SimSource {
    _svc: FrameService,
    sub: FrameSubscriber,
    poll: Duration,
}

impl SimSource {
    pub fn new(svc: FrameService, sub: FrameSubscriber) -> Self {
        SimSource {
            _svc: svc,
            sub,
            poll: Duration::from_millis(1),
        }
    }
}

impl Capture for SimSource {
    fn grab(&mut self) -> Result<Grab, SourceError> {
        let read_err = |reason: String| SourceError::Read {
            spec: "sim".into(),
            reason,
        };
        match self.sub.receive().map_err(|e| read_err(format!("{e:?}")))? {
            Some(s) => {
                let h = *s.user_header();
                h.check(s.payload().len()).map_err(read_err)?;
                let format = h
                    .format()
                    .ok_or_else(|| read_err("unknown pixel format".into()))?;
                // repack rows if the stride has padding
                let row = h.width as usize * format.bytes_per_pixel();
                let data = if h.stride as usize == row {
                    s.payload().to_vec()
                } else {
                    s.payload()
                        .chunks(h.stride as usize)
                        .flat_map(|r| r[..row].iter().copied())
                        .collect()
                };
                let valid = h.flags & shared_types::frame::FRAME_JOINTS_VALID != 0;
                Ok(Grab::Frame(Frame {
                    width: h.width,
                    height: h.height,
                    format,
                    data,
                    capture_wall_time_ns: h.capture_wall_time_ns,
                    q_rad: valid.then_some(h.q_rad),
                    capture_robot_time_ns: valid.then_some(h.capture_robot_time_ns),
                    source_seq: h.seq,
                    source: FrameSource::Sim,
                }))
            }
            None => {
                std::thread::sleep(self.poll);
                Ok(Grab::Idle)
            }
        }
    }
}

// ---------------------------------------------------------------- reconnect

/// Exponential backoff: `initial`, ×2 each failure, capped at `max`; reset on success.
#[derive(Debug, Clone, Copy)]
pub struct Backoff {
    pub initial: Duration,
    pub max: Duration,
    current: Duration,
}

impl Backoff {
    pub fn new(initial: Duration, max: Duration) -> Self {
        Backoff {
            initial,
            max,
            current: initial,
        }
    }
    /// The next wait, then double it.
    pub fn next_wait(&mut self) -> Duration {
        let w = self.current;
        self.current = (self.current * 2).min(self.max);
        w
    }
    pub fn reset(&mut self) {
        self.current = self.initial;
    }
}

/// Runs a source and reopens it with backoff whenever it fails (a camera unplugged, the files
/// removed). The first open must succeed, so a missing device is a clear error at start-up.
pub struct Reconnecting<F: FnMut() -> Result<Box<dyn Capture>, SourceError>> {
    open: F,
    cur: Option<Box<dyn Capture>>,
    backoff: Backoff,
    retry_at: Option<Instant>,
    /// Successful reopenings after a failure.
    pub reconnects: u64,
    /// Failures seen (reads and opens).
    pub failures: u64,
    pub last_error: Option<String>,
}

impl<F: FnMut() -> Result<Box<dyn Capture>, SourceError>> Reconnecting<F> {
    pub fn new(mut open: F, backoff: Backoff) -> Result<Self, SourceError> {
        let first = open()?;
        Ok(Reconnecting {
            open,
            cur: Some(first),
            backoff,
            retry_at: None,
            reconnects: 0,
            failures: 0,
            last_error: None,
        })
    }
    pub fn connected(&self) -> bool {
        self.cur.is_some()
    }
}

impl<F: FnMut() -> Result<Box<dyn Capture>, SourceError>> Capture for Reconnecting<F> {
    fn grab(&mut self) -> Result<Grab, SourceError> {
        if self.cur.is_none() {
            let now = Instant::now();
            if let Some(t) = self.retry_at
                && now < t
            {
                std::thread::sleep((t - now).min(Duration::from_millis(10)));
                return Ok(Grab::Idle);
            }
            match (self.open)() {
                Ok(c) => {
                    tracing::info!("source reconnected");
                    self.cur = Some(c);
                    self.reconnects += 1;
                    self.retry_at = None;
                }
                Err(e) => {
                    self.failures += 1;
                    let w = self.backoff.next_wait();
                    tracing::warn!("{e}; retrying in {} ms", w.as_millis());
                    self.last_error = Some(e.to_string());
                    self.retry_at = Some(Instant::now() + w);
                    return Ok(Grab::Idle);
                }
            }
        }
        let cur = self.cur.as_mut().expect("connected");
        match cur.grab() {
            Ok(Grab::Frame(f)) => {
                self.backoff.reset();
                Ok(Grab::Frame(f))
            }
            Ok(g) => Ok(g),
            Err(e) if e.is_transient() => {
                self.failures += 1;
                let w = self.backoff.next_wait();
                tracing::warn!("{e}; reopening in {} ms", w.as_millis());
                self.last_error = Some(e.to_string());
                self.cur = None;
                self.retry_at = Some(Instant::now() + w);
                Ok(Grab::Idle)
            }
            Err(e) => Err(e),
        }
    }
    fn health(&self) -> SourceHealth {
        SourceHealth {
            reconnects: self.reconnects,
            failures: self.failures,
            last_error: self.last_error.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_specs_and_globs() {
        assert_eq!(SourceSpec::parse("sim").unwrap(), SourceSpec::Sim);
        assert_eq!(
            SourceSpec::parse("v4l2:/dev/video3").unwrap(),
            SourceSpec::V4l2 {
                device: "/dev/video3".into()
            }
        );
        let e = SourceSpec::parse("usb:0").unwrap_err().to_string();
        assert!(e.contains("usb:0") && e.contains("files:GLOB"), "{e}");
        assert!(glob_match("frame-*.png", "frame-0001.png"));
        assert!(glob_match("f?.png", "f1.png"));
        assert!(!glob_match("frame-*.png", "frame-0001.jpg"));
        assert!(glob_match("*", "x"));
    }

    #[test]
    fn missing_device_is_a_clear_error() {
        let e = V4l2Source::open(
            Path::new("/dev/video-tidyarm-missing"),
            640,
            480,
            V4l2Fourcc::Mjpg,
            30.0,
            PixelFormat::Bgr8,
        )
        .err()
        .expect("missing device must fail")
        .to_string();
        assert!(
            e.contains("/dev/video-tidyarm-missing") && e.contains("does not exist"),
            "{e}"
        );
    }

    /// A source that fails after `ok` frames; reopening succeeds only after `down` attempts.
    struct Flaky {
        ok: u32,
    }
    impl Capture for Flaky {
        fn grab(&mut self) -> Result<Grab, SourceError> {
            if self.ok == 0 {
                return Err(SourceError::Read {
                    spec: "flaky".into(),
                    reason: "unplugged".into(),
                });
            }
            self.ok -= 1;
            Ok(Grab::Frame(Frame {
                width: 1,
                height: 1,
                format: PixelFormat::Gray8,
                data: vec![0],
                capture_wall_time_ns: 0,
                q_rad: None,
                capture_robot_time_ns: None,
                source_seq: 0,
                source: FrameSource::V4l2,
            }))
        }
    }

    #[test]
    fn reconnects_with_backoff_after_the_source_goes_away() {
        let mut opens = 0;
        let mut r = Reconnecting::new(
            move || {
                opens += 1;
                // open #1 ok, #2 and #3 fail (device gone), #4 ok
                if opens == 2 || opens == 3 {
                    Err(SourceError::Open {
                        spec: "flaky".into(),
                        reason: "gone".into(),
                    })
                } else {
                    Ok(Box::new(Flaky { ok: 3 }) as Box<dyn Capture>)
                }
            },
            Backoff::new(Duration::from_millis(2), Duration::from_millis(8)),
        )
        .unwrap();
        let mut frames = 0;
        let t0 = Instant::now();
        while frames < 6 && t0.elapsed() < Duration::from_secs(5) {
            if let Grab::Frame(_) = r.grab().unwrap() {
                frames += 1;
            }
        }
        assert_eq!(frames, 6);
        assert_eq!(r.reconnects, 1);
        assert_eq!(r.failures, 3, "one read failure + two failed opens");
        let mut b = Backoff::new(Duration::from_millis(100), Duration::from_millis(350));
        let w: Vec<u128> = (0..4).map(|_| b.next_wait().as_millis()).collect();
        assert_eq!(w, vec![100, 200, 350, 350]);
    }
}
