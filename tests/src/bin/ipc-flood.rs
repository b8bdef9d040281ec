//! `ipc-flood`: the `--load ipc` of `scripts/latency-test`. Floods 640×480×3 frames through
//! iceoryx2 (a `[u8]` slice service `load/flood` with a small header) from a publisher thread to
//! a subscriber thread that reads every byte, as fast as possible (or at `--fps`), so the shared
//! memory, page cache and scheduler see a camera-sized stream next to the servo.
//!
//! Stdout: `{"ipc_flood": "ready"}` once both ports exist, and at exit
//! `{"ipc_flood": "done", "frames_sent": .., "frames_received": .., "bytes_received": ..}`.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use iceoryx2::prelude::*;
use serde_json::json;
use shared_types::ipc::{IpcSetup, create_node};

const W: usize = 640;
const H: usize = 480;
const FRAME_BYTES: usize = W * H * 3;
const SERVICE: &str = "load/flood";

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("tidyarm::v1::FloodHeader")]
#[repr(C)]
struct FloodHeader {
    seq: u64,
    stamp_ns: u64,
}

fn open(
    node: &Node<ipc::Service>,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        ipc::Service,
        [u8],
        FloodHeader,
    >,
> {
    let name: ServiceName = SERVICE.try_into().map_err(|e| anyhow!("{e:?}"))?;
    shared_types::ipc::retry_open(SERVICE, || {
        node.service_builder(&name)
            .publish_subscribe::<[u8]>()
            .user_header::<FloodHeader>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(2)
            .subscriber_max_borrowed_samples(2)
            .max_subscribers(2)
            .max_publishers(1)
            .history_size(0)
            .open_or_create()
            .map_err(|e| format!("{e:?}"))
    })
    .map_err(Into::into)
}

fn main() -> Result<()> {
    let mut prefix = None;
    let mut fps = 0.0f64;
    let mut duration_s = 0.0f64;
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        if k == "--version" || k == "-V" {
            println!("ipc-flood {}", shared_types::provenance::VERSION_LINE);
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
                "unable to parse arguments since {other:?} is unknown; usage: ipc-flood [--prefix P] [--fps F (0 = max)] [--duration-s S]"
            ),
        }
    }
    // SAFETY: the handler only stores to an atomic.
    unsafe {
        let h = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
        libc::signal(libc::SIGTERM, h);
        libc::signal(libc::SIGINT, h);
    }
    let ipc = IpcSetup::from_cli(prefix.as_deref(), None).config()?;
    let received = Arc::new(AtomicU64::new(0));
    let bytes = Arc::new(AtomicU64::new(0));
    let ready = Arc::new(AtomicBool::new(false));
    let sub_thread = {
        let (ipc, received, bytes, ready) =
            (ipc.clone(), received.clone(), bytes.clone(), ready.clone());
        std::thread::spawn(move || -> Result<()> {
            let node = create_node(&ipc, "ipc-flood-sub")?;
            let svc = open(&node)?;
            let sub = svc
                .subscriber_builder()
                .create()
                .map_err(|e| anyhow!("{e:?}"))?;
            ready.store(true, Ordering::SeqCst);
            let mut sum = 0u64;
            while !STOP.load(Ordering::Relaxed) {
                match sub.receive().map_err(|e| anyhow!("{e:?}"))? {
                    Some(s) => {
                        // touch every byte, as a consumer of frames would
                        sum = sum.wrapping_add(s.payload().iter().map(|&b| b as u64).sum::<u64>());
                        bytes.fetch_add(s.payload().len() as u64, Ordering::Relaxed);
                        received.fetch_add(1, Ordering::Relaxed);
                    }
                    None => std::thread::sleep(Duration::from_micros(200)),
                }
            }
            std::hint::black_box(sum);
            Ok(())
        })
    };
    let node = create_node(&ipc, "ipc-flood-pub")?;
    let svc = open(&node)?;
    let publisher = svc
        .publisher_builder()
        .initial_max_slice_len(FRAME_BYTES)
        .allocation_strategy(AllocationStrategy::Static)
        .max_loaned_samples(2)
        .create()
        .map_err(|e| anyhow!("unable to create the flood publisher since {e:?}"))?;
    let t_ready = Instant::now();
    while !ready.load(Ordering::SeqCst) && t_ready.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(1));
    }
    println!("{}", json!({"ipc_flood": "ready"}));
    let t0 = Instant::now();
    let mut seq = 0u64;
    let mut frame = vec![0u8; FRAME_BYTES];
    while !STOP.load(Ordering::Relaxed) {
        if duration_s > 0.0 && t0.elapsed().as_secs_f64() > duration_s {
            break;
        }
        let fill = (seq & 0xff) as u8;
        frame.iter_mut().step_by(4096).for_each(|b| *b = fill);
        let mut s = publisher
            .loan_slice_uninit(FRAME_BYTES)
            .map_err(|e| anyhow!("unable to loan a frame since {e:?}"))?;
        *s.user_header_mut() = FloodHeader {
            seq,
            stamp_ns: t0.elapsed().as_nanos() as u64,
        };
        let s = s.write_from_slice(&frame);
        s.send()
            .map_err(|e| anyhow!("unable to send a frame since {e:?}"))?;
        seq += 1;
        if fps > 0.0 {
            let due = t0 + Duration::from_secs_f64(seq as f64 / fps);
            if let Some(d) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
        }
    }
    STOP.store(true, Ordering::SeqCst);
    let _ = sub_thread.join();
    println!(
        "{}",
        json!({
            "ipc_flood": "done",
            "frames_sent": seq,
            "frames_received": received.load(Ordering::Relaxed),
            "bytes_received": bytes.load(Ordering::Relaxed),
            "seconds": t0.elapsed().as_secs_f64(),
        })
    );
    Ok(())
}
