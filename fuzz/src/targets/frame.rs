//! `frame_header`: the `FrameHeader` of `camera/frame` and `sim/frame` samples is untrusted
//! shared memory. The input's first 4 bytes are the payload length (bounded by the services'
//! `MAX_FRAME_BYTES` plus a little, as a slice sample can be), the rest a `FrameHeader` image
//! read with `read_unaligned`.
//!
//! Asserts: `check`, `format`, `byte_len` never panic; an accepted header names a known pixel
//! format, has `stride × height` equal to the payload and every row of `width × bpp` bytes
//! inside the payload, so the consumers' row slicing (the grabber's repacking of padded rows,
//! the planner's grey conversion) stays in bounds; the grabber's repacking itself is run.

use crate::input::{Input, from_bytes};
use shared_types::frame::{FrameHeader, MAX_FRAME_BYTES};

/// Runs one input.
pub fn run(data: &[u8]) {
    let mut inp = Input::new(data);
    let payload_len = inp.u32() as usize % (MAX_FRAME_BYTES + 4096);
    // SAFETY: FrameHeader is #[repr(C)] of u64/u32/f64 fields and arrays of f64 with no
    // implicit padding: every bit pattern is a value.
    let h: FrameHeader = unsafe { from_bytes(inp.take(std::mem::size_of::<FrameHeader>())) };
    let _ = h.byte_len();
    let Ok(()) = h.check(payload_len) else {
        return;
    };
    let f = h
        .format()
        .expect("an accepted header has a known pixel format");
    let row = h.width as usize * f.bytes_per_pixel();
    let stride = h.stride as usize;
    assert!(stride >= row);
    assert_eq!(stride * h.height as usize, payload_len);
    if h.height > 0 {
        assert!((h.height as usize - 1) * stride + row <= payload_len);
    }
    if payload_len > 1 << 16 {
        return; // the row arithmetic above covers it; repacking a megabyte costs executions
    }
    // the grabber's repacking of rows with padding (camera-grabber source.rs, SimSource)
    let payload = vec![0u8; payload_len];
    let packed: Vec<u8> = if stride == row {
        payload.clone()
    } else {
        payload
            .chunks(stride)
            .flat_map(|r| r[..row].iter().copied())
            .collect()
    };
    assert_eq!(packed.len(), row * h.height as usize);
}
