//! `frame-pub`: the camera of `scripts/latency-test --recorder`: publishes 640×480 grey frames on
//! `camera/frame` (the shipped opener and publisher, as the grabber does) at `--fps` (default 30)
//! until SIGINT/SIGTERM or `--duration-s`, so the recorder has the stream a cell gives it.
//!
//! Stdout: `{"frame_pub": "ready"}` once the publisher exists, and at exit
//! `{"frame_pub": "done", "frames": N}`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use serde_json::json;
use shared_types::frame::{
    FRAME_JOINTS_VALID, FrameHeader, PixelFormat, frame_publisher, open_camera_frame,
};
use shared_types::ipc::{IpcSetup, create_node};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

fn main() -> Result<()> {
    let mut prefix = None;
    let mut fps = 30.0f64;
    let mut duration_s = f64::INFINITY;
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        if k == "--version" || k == "-V" {
            println!("frame-pub {}", shared_types::provenance::VERSION_LINE);
            return Ok(());
        }
        let v = it
            .next()
            .with_context(|| format!("unable to parse {k} since it needs a value"))?;
        match k.as_str() {
            "--prefix" => prefix = Some(v),
            "--fps" => fps = v.parse()?,
            "--duration-s" => duration_s = v.parse()?,
            other => anyhow::bail!(
                "frame-pub: unknown argument {other} (--prefix P, --fps F, --duration-s S)"
            ),
        }
    }
    if !(fps > 0.0 && fps.is_finite()) {
        anyhow::bail!("--fps {fps}: a frame rate is > 0");
    }
    // SAFETY: the handler only stores to an atomic.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
    let ice = IpcSetup::from_cli(prefix.as_deref(), None).config()?;
    let node = create_node(&ice, "frame-pub")?;
    let svc = open_camera_frame(&node)?;
    let publisher = frame_publisher(&svc)?;
    println!("{}", json!({"frame_pub": "ready"}));
    let (w, h) = (640u32, 480u32);
    let period = Duration::from_secs_f64(1.0 / fps);
    let t0 = Instant::now();
    let mut seq = 0u64;
    while !STOP.load(Ordering::Relaxed) && t0.elapsed().as_secs_f64() < duration_s {
        seq += 1;
        let mut header = FrameHeader::new(seq, w, h, PixelFormat::Gray8);
        header.flags = FRAME_JOINTS_VALID;
        header.q_rad = shared_types::kinematics::THESIS_START_Q_RAD;
        let mut s = publisher
            .loan_slice_uninit((w * h) as usize)
            .map_err(|e| anyhow!("unable to loan a camera/frame sample since {e:?}"))?;
        *s.user_header_mut() = header;
        // a moving gradient with sensor noise (the low 3 bits): about as compressible as a camera
        // image, never twice the same
        let mut x = seq.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let s = s.write_from_fn(|i| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let base = (i % w as usize + i / w as usize + seq as usize) % 256;
            ((base as u64 & !7) | (x & 7)) as u8
        });
        s.send()
            .map_err(|e| anyhow!("unable to send a camera/frame sample since {e:?}"))?;
        let next = period * seq as u32;
        if let Some(wait) = next.checked_sub(t0.elapsed()) {
            std::thread::sleep(wait);
        }
    }
    println!("{}", json!({"frame_pub": "done", "frames": seq}));
    Ok(())
}
