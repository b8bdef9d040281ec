//! `pg70_reader`: a byte stream from the gripper's serial line into a [`FrameReader`] (any of
//! the three filters), pushed in chunks with `resync` calls in between, every frame into
//! `Reply::from_frame` and `Command::from_frame`.
//!
//! Input: byte 0 picks the reader (`new`, `for_host(id)`, `for_device(id)` with id byte 1),
//! byte 2 the chunk size (1–32) and how often a quiet line triggers `resync`; the rest is the
//! stream. Asserts: every `next_frame` answer consumes bytes (no endless loop), a frame
//! re-encodes to the bytes it came from and decodes again with `Frame::decode`, a decoded reply
//! encodes back to the same frame, a decoded command's frame decodes to the same command.

use crate::input::Input;
use shared_types::pg70::{Command, Frame, FrameReader, Reply};

/// Runs one input.
pub fn run(data: &[u8]) {
    let mut inp = Input::new(data);
    let kind = inp.u8();
    let id = inp.u8();
    let pacing = inp.u8();
    let mut r = match kind % 3 {
        0 => FrameReader::new(),
        1 => FrameReader::for_host(id),
        _ => FrameReader::for_device(id),
    };
    let chunk = 1 + (pacing as usize & 31);
    let resync_every = (pacing >> 5) as usize; // 0 = never
    let mut pushed = 0usize;
    let mut chunks = 0usize;
    while !inp.is_empty() {
        let bytes = inp.take(chunk);
        r.push(bytes);
        pushed += bytes.len();
        chunks += 1;
        drain(&mut r, pushed);
        if resync_every != 0 && chunks.is_multiple_of(resync_every) {
            let before = r.pending();
            assert_eq!(r.resync(), before > 0);
            assert_eq!(r.pending(), before.saturating_sub(1));
            drain(&mut r, pushed);
        }
    }
    // the line went quiet: resync until the buffer is empty
    let mut guard = 0;
    while r.resync() {
        drain(&mut r, pushed);
        guard += 1;
        assert!(guard <= pushed, "resync does not empty the buffer");
    }
    assert_eq!(r.pending(), 0);
}

fn drain(r: &mut FrameReader, pushed: usize) {
    let mut answers = 0usize;
    loop {
        let before = r.pending();
        let Some(x) = r.next_frame() else { break };
        answers += 1;
        assert!(
            r.pending() < before,
            "next_frame answered without consuming a byte"
        );
        assert!(answers <= pushed);
        if let Ok(f) = x {
            check_frame(&f);
        }
    }
}

fn check_frame(f: &Frame) {
    let bytes = f.to_bytes();
    assert_eq!(bytes.len(), f.wire_len());
    let back = Frame::decode(&bytes).expect("an accepted frame decodes from its own bytes");
    assert_eq!(&back, f);
    if let Ok(reply) = Reply::from_frame(f) {
        assert_eq!(
            &reply.to_frame(f.module_id),
            f,
            "reply {reply:?} encodes to another frame"
        );
    }
    if let Ok(c) = Command::from_frame(f) {
        let frame = c.to_frame(f.module_id);
        let again = Command::from_frame(&frame).expect("an encoded command decodes");
        assert_eq!(
            again.to_frame(f.module_id),
            frame,
            "command {c:?} does not survive encode/decode"
        );
    }
}
