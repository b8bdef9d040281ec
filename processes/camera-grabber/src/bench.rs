//! Frame transport benchmark (issue 3 §8): publish-to-receive latency and copies per frame of a
//! 640×480×3 frame at 30 fps through iceoryx2 (`camera/frame` QoS), beside a plain memcpy of the
//! same frame, a loopback UDP transfer (chunked datagrams) and a Unix stream socket.
//!
//! Latency is CLOCK_MONOTONIC from "the producer has a frame in its own buffer" to "the consumer
//! can read the whole frame in its address space". Copies count the payload copies on the way
//! (user→shm for iceoryx2; user→kernel→user for sockets, plus reassembly for UDP).

use std::io::{Read, Write};
use std::net::UdpSocket;
use std::os::unix::net::UnixStream;
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::Serialize;
use shared_types::frame::{
    FrameHeader, PixelFormat, frame_publisher, frame_subscriber, monotonic_ns, open_camera_frame,
};
use shared_types::ipc::create_node;

/// Latency summary in microseconds.
#[derive(Debug, Clone, Serialize)]
pub struct LatencyUs {
    pub mean: f64,
    pub median: f64,
    pub p90: f64,
    pub p99: f64,
    pub min: f64,
    pub max: f64,
}

impl LatencyUs {
    pub fn from_ns(v: &mut [u64]) -> Option<LatencyUs> {
        if v.is_empty() {
            return None;
        }
        v.sort_unstable();
        let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize] as f64 / 1e3;
        Some(LatencyUs {
            mean: v.iter().sum::<u64>() as f64 / v.len() as f64 / 1e3,
            median: q(0.5),
            p90: q(0.9),
            p99: q(0.99),
            min: v[0] as f64 / 1e3,
            max: v[v.len() - 1] as f64 / 1e3,
        })
    }
}

/// One transport's result.
#[derive(Debug, Clone, Serialize)]
pub struct TransportResult {
    pub name: String,
    pub copies_per_frame: u32,
    pub sent: usize,
    pub received: usize,
    pub lost: usize,
    pub latency_us: Option<LatencyUs>,
    pub note: String,
}

/// Benchmark settings.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub frames: usize,
    pub fps: f64,
    pub width: u32,
    pub height: u32,
}

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions {
            frames: 150,
            fps: 30.0,
            width: 640,
            height: 480,
        }
    }
}

fn frame_bytes(o: &BenchOptions) -> usize {
    o.width as usize * o.height as usize * 3
}

fn pattern(n: usize, seq: u64) -> Vec<u8> {
    (0..n).map(|i| (i as u64 ^ seq) as u8).collect()
}

fn pace(t0: Instant, i: usize, fps: f64) {
    let due = t0 + Duration::from_secs_f64(i as f64 / fps);
    let now = Instant::now();
    if due > now {
        std::thread::sleep(due - now);
    }
}

/// iceoryx2: publisher and subscriber in two threads with their own nodes (ports are `!Send`).
pub fn bench_iceoryx2(o: &BenchOptions, ipc: &iceoryx2::config::Config) -> Result<TransportResult> {
    let n = frame_bytes(o);
    let frames = o.frames;
    let ready = Arc::new(Barrier::new(2));
    let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let rx = {
        let ipc = ipc.clone();
        let ready = ready.clone();
        let done = done.clone();
        std::thread::spawn(move || -> Result<Vec<u64>> {
            let node = create_node(&ipc, "bench-sub")?;
            let svc = open_camera_frame(&node)?;
            let sub = frame_subscriber(&svc)?;
            ready.wait();
            let mut lat = Vec::with_capacity(frames);
            let mut check = 0u64;
            let deadline = Instant::now() + Duration::from_secs_f64(frames as f64 / 1.0 + 10.0);
            while lat.len() < frames && Instant::now() < deadline {
                match sub.receive() {
                    Ok(Some(s)) => {
                        let now = monotonic_ns();
                        let h = s.user_header();
                        lat.push(now.saturating_sub(h.capture_wall_time_ns));
                        check = check.wrapping_add(s.payload()[n - 1] as u64);
                    }
                    Ok(None) => {
                        if done.load(std::sync::atomic::Ordering::Relaxed) {
                            break;
                        }
                        std::hint::spin_loop();
                        std::thread::yield_now();
                    }
                    Err(e) => anyhow::bail!("receive failed: {e:?}"),
                }
            }
            std::hint::black_box(check);
            Ok(lat)
        })
    };
    let node = create_node(ipc, "bench-pub")?;
    let svc = open_camera_frame(&node)?;
    let publisher = frame_publisher(&svc)?;
    ready.wait();
    std::thread::sleep(Duration::from_millis(50));
    let src = pattern(n, 1);
    let t0 = Instant::now();
    for i in 0..frames {
        pace(t0, i, o.fps);
        let stamp = monotonic_ns();
        let mut s = publisher
            .loan_slice_uninit(n)
            .map_err(|e| anyhow::anyhow!("loan failed: {e:?}"))?;
        let mut h = FrameHeader::new(i as u64 + 1, o.width, o.height, PixelFormat::Bgr8);
        h.capture_wall_time_ns = stamp;
        *s.user_header_mut() = h;
        s.write_from_slice(&src)
            .send()
            .map_err(|e| anyhow::anyhow!("send failed: {e:?}"))?;
    }
    std::thread::sleep(Duration::from_millis(200));
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let mut lat = rx
        .join()
        .map_err(|_| anyhow::anyhow!("subscriber panicked"))??;
    Ok(TransportResult {
        name: "iceoryx2".into(),
        copies_per_frame: 1,
        sent: frames,
        received: lat.len(),
        lost: frames - lat.len(),
        latency_us: LatencyUs::from_ns(&mut lat),
        note: "loan_slice_uninit + write_from_slice (1 copy into shared memory), subscriber reads in place (0 copies); camera/frame QoS, safe overflow".into(),
    })
}

/// A plain memcpy of the same frame into a second buffer.
pub fn bench_memcpy(o: &BenchOptions) -> TransportResult {
    let n = frame_bytes(o);
    let src = pattern(n, 2);
    let mut dst = vec![0u8; n];
    let mut lat = Vec::with_capacity(o.frames);
    let t0 = Instant::now();
    for i in 0..o.frames {
        pace(t0, i, o.fps);
        let a = monotonic_ns();
        dst.copy_from_slice(&src);
        std::hint::black_box(&mut dst);
        lat.push(monotonic_ns() - a);
    }
    TransportResult {
        name: "memcpy".into(),
        copies_per_frame: 1,
        sent: o.frames,
        received: o.frames,
        lost: 0,
        latency_us: LatencyUs::from_ns(&mut lat),
        note: "copy_from_slice of the frame, same thread (the lower bound of any 1-copy transport)"
            .into(),
    }
}

const UDP_CHUNK: usize = 60_000;
const UDP_HDR: usize = 24;

fn set_rcvbuf(sock: &UdpSocket, bytes: i32) {
    use std::os::fd::AsRawFd;
    // SAFETY: setsockopt on a valid socket with a pointer to an int.
    unsafe {
        libc::setsockopt(
            sock.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            &bytes as *const i32 as *const libc::c_void,
            std::mem::size_of::<i32>() as libc::socklen_t,
        );
    }
}

/// Loopback UDP: the frame in 60 kB datagrams with (seq, offset, total, stamp) headers,
/// reassembled by the receiver.
pub fn bench_udp(o: &BenchOptions) -> Result<TransportResult> {
    let n = frame_bytes(o);
    let frames = o.frames;
    let rx = UdpSocket::bind("127.0.0.1:0").context("bind udp receiver")?;
    set_rcvbuf(&rx, 8 << 20);
    rx.set_read_timeout(Some(Duration::from_millis(500)))?;
    let addr = rx.local_addr()?;
    let h = std::thread::spawn(move || -> Vec<u64> {
        let mut buf = vec![0u8; UDP_CHUNK + UDP_HDR];
        let mut frame = vec![0u8; n];
        let mut lat = Vec::new();
        let (mut cur, mut got) = (0u64, 0usize);
        while let Ok(k) = rx.recv(&mut buf) {
            if k < UDP_HDR {
                continue;
            }
            let seq = u64::from_le_bytes(buf[0..8].try_into().unwrap());
            let off = u32::from_le_bytes(buf[8..12].try_into().unwrap()) as usize;
            let total = u32::from_le_bytes(buf[12..16].try_into().unwrap()) as usize;
            let stamp = u64::from_le_bytes(buf[16..24].try_into().unwrap());
            if seq == u64::MAX {
                break;
            }
            if seq != cur {
                cur = seq;
                got = 0;
            }
            let len = k - UDP_HDR;
            frame[off..off + len].copy_from_slice(&buf[UDP_HDR..k]);
            got += len;
            if got == total {
                lat.push(monotonic_ns().saturating_sub(stamp));
                std::hint::black_box(&frame);
            }
        }
        lat
    });
    let tx = UdpSocket::bind("127.0.0.1:0")?;
    let src = pattern(n, 3);
    let mut pkt = vec![0u8; UDP_CHUNK + UDP_HDR];
    let t0 = Instant::now();
    for i in 0..frames {
        pace(t0, i, o.fps);
        let stamp = monotonic_ns();
        let mut off = 0;
        while off < n {
            let len = UDP_CHUNK.min(n - off);
            pkt[0..8].copy_from_slice(&(i as u64 + 1).to_le_bytes());
            pkt[8..12].copy_from_slice(&(off as u32).to_le_bytes());
            pkt[12..16].copy_from_slice(&(n as u32).to_le_bytes());
            pkt[16..24].copy_from_slice(&stamp.to_le_bytes());
            pkt[UDP_HDR..UDP_HDR + len].copy_from_slice(&src[off..off + len]);
            tx.send_to(&pkt[..UDP_HDR + len], addr)?;
            off += len;
        }
    }
    std::thread::sleep(Duration::from_millis(100));
    let mut end = [0u8; UDP_HDR];
    end[0..8].copy_from_slice(&u64::MAX.to_le_bytes());
    tx.send_to(&end, addr)?;
    let mut lat = h
        .join()
        .map_err(|_| anyhow::anyhow!("udp receiver panicked"))?;
    Ok(TransportResult {
        name: "udp-loopback".into(),
        copies_per_frame: 3,
        sent: frames,
        received: lat.len(),
        lost: frames - lat.len(),
        latency_us: LatencyUs::from_ns(&mut lat),
        note: format!(
            "{} datagrams of ≤{} kB per frame: user→kernel, kernel→user, reassembly",
            n.div_ceil(UDP_CHUNK),
            UDP_CHUNK / 1000
        ),
    })
}

/// Unix stream socket: [stamp][len][pixels], read_exact into the receiver's frame buffer.
pub fn bench_unix(o: &BenchOptions) -> Result<TransportResult> {
    let n = frame_bytes(o);
    let frames = o.frames;
    let (mut a, mut b) = UnixStream::pair()?;
    let h = std::thread::spawn(move || -> Vec<u64> {
        let mut hdr = [0u8; 16];
        let mut frame = vec![0u8; n];
        let mut lat = Vec::new();
        while b.read_exact(&mut hdr).is_ok() {
            let stamp = u64::from_le_bytes(hdr[0..8].try_into().unwrap());
            let len = u64::from_le_bytes(hdr[8..16].try_into().unwrap()) as usize;
            if len == 0 || b.read_exact(&mut frame[..len]).is_err() {
                break;
            }
            lat.push(monotonic_ns().saturating_sub(stamp));
            std::hint::black_box(&frame);
        }
        lat
    });
    let src = pattern(n, 4);
    let t0 = Instant::now();
    for i in 0..frames {
        pace(t0, i, o.fps);
        let stamp = monotonic_ns();
        let mut hdr = [0u8; 16];
        hdr[0..8].copy_from_slice(&stamp.to_le_bytes());
        hdr[8..16].copy_from_slice(&(n as u64).to_le_bytes());
        a.write_all(&hdr)?;
        a.write_all(&src)?;
    }
    a.write_all(&[0u8; 16])?;
    drop(a);
    let mut lat = h
        .join()
        .map_err(|_| anyhow::anyhow!("unix receiver panicked"))?;
    Ok(TransportResult {
        name: "unix-stream".into(),
        copies_per_frame: 2,
        sent: frames,
        received: lat.len(),
        lost: frames - lat.len(),
        latency_us: LatencyUs::from_ns(&mut lat),
        note: "write_all / read_exact: user→kernel, kernel→user".into(),
    })
}

/// Run all four and return the report.
pub fn run_all(o: &BenchOptions, ipc: &iceoryx2::config::Config) -> Result<Vec<TransportResult>> {
    let mut out = Vec::new();
    tracing::info!("iceoryx2 …");
    out.push(bench_iceoryx2(o, ipc)?);
    tracing::info!("memcpy …");
    out.push(bench_memcpy(o));
    tracing::info!("udp loopback …");
    out.push(bench_udp(o)?);
    tracing::info!("unix stream …");
    out.push(bench_unix(o)?);
    Ok(out)
}

/// An SVG bar chart of median and p99 latency per transport.
pub fn chart(o: &BenchOptions, r: &[TransportResult]) -> String {
    let cats: Vec<String> = r
        .iter()
        .map(|t| format!("{} ({} copies)", t.name, t.copies_per_frame))
        .collect();
    let med: Vec<f64> = r
        .iter()
        .map(|t| t.latency_us.as_ref().map_or(0.0, |l| l.median))
        .collect();
    let p99: Vec<f64> = r
        .iter()
        .map(|t| t.latency_us.as_ref().map_or(0.0, |l| l.p99))
        .collect();
    plotkit::BarChart::new(
        &format!(
            "{}×{}×3 frame at {} fps: publish → receive latency",
            o.width, o.height, o.fps
        ),
        "µs",
        cats,
    )
    .series("median", med)
    .series("p99", p99)
    .to_svg()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_transport_delivers_small_frames() {
        let o = BenchOptions {
            frames: 5,
            fps: 200.0,
            width: 64,
            height: 48,
        };
        let ipc = shared_types::ipc::IpcSetup::unique_for_test("grabber_bench")
            .config()
            .unwrap();
        let r = run_all(&o, &ipc).unwrap();
        assert_eq!(r.len(), 4);
        for t in &r {
            assert_eq!(t.received, 5, "{}", t.name);
            assert!(t.latency_us.is_some());
        }
        assert!(chart(&o, &r).contains("<svg"));
    }
}
