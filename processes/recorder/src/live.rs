//! The live view's front door. The Foxglove SDK's WebSocket server speaks the
//! `foxglove.websocket.v1` protocol under its current name, `foxglove.sdk.v1` (the same
//! messages), and refuses a viewer that offers only the old name (Lichtblick before late 2025,
//! older Foxglove apps). So the recorder listens on the live port itself: a connection that
//! offers `foxglove.sdk.v1` (or `.v1.1`) is passed to the SDK's server unchanged; one that offers
//! only `foxglove.websocket.v1` is passed with that name replaced in its handshake and gets the
//! old name back in the answer. After the handshake it is a plain byte pipe both ways.

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use anyhow::{Context, Result};

/// The old name of the protocol.
pub const OLD_NAME: &str = "foxglove.websocket.v1";
/// The name the SDK's server negotiates.
pub const SDK_NAME: &str = "foxglove.sdk.v1";

/// The subprotocols a WebSocket upgrade request offers (`Sec-WebSocket-Protocol`, any case).
fn offered(head: &str) -> Vec<String> {
    head.lines()
        .filter_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.trim()
                .eq_ignore_ascii_case("sec-websocket-protocol")
                .then(|| v.to_string())
        })
        .flat_map(|v| {
            v.split(',')
                .map(|s| s.trim().to_string())
                .collect::<Vec<_>>()
        })
        .collect()
}

/// The request head to pass on: unchanged, or with `foxglove.websocket.v1` offered as the SDK's
/// name when it is the only Foxglove protocol offered (then `true`).
pub fn translate_request(head: &str) -> (String, bool) {
    let names = offered(head);
    let new_name = names.iter().any(|n| n.starts_with("foxglove.sdk."));
    if new_name || !names.iter().any(|n| n == OLD_NAME) {
        return (head.to_string(), false);
    }
    let out = head
        .split("\r\n")
        .map(|l| match l.split_once(':') {
            Some((k, _)) if k.trim().eq_ignore_ascii_case("sec-websocket-protocol") => {
                format!("{k}: {SDK_NAME}")
            }
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\r\n");
    (out, true)
}

/// The answer head for a viewer that offered the old name: the SDK's name replaced by it.
pub fn translate_response(head: &str) -> String {
    head.split("\r\n")
        .map(|l| match l.split_once(':') {
            Some((k, v))
                if k.trim().eq_ignore_ascii_case("sec-websocket-protocol")
                    && v.trim() == SDK_NAME =>
            {
                format!("{k}: {OLD_NAME}")
            }
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\r\n")
}

/// Reads up to the end of an HTTP head (`\r\n\r\n`); the head and any bytes after it.
fn read_head(s: &mut TcpStream) -> std::io::Result<(String, Vec<u8>)> {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 2048];
    loop {
        let n = s.read(&mut chunk)?;
        if n == 0 {
            return Err(std::io::ErrorKind::UnexpectedEof.into());
        }
        buf.extend_from_slice(&chunk[..n]);
        if let Some(p) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            let rest = buf.split_off(p + 4);
            return Ok((String::from_utf8_lossy(&buf).into_owned(), rest));
        }
        if buf.len() > 16 * 1024 {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                "an HTTP head over 16 KiB",
            ));
        }
    }
}

fn pipe(mut from: TcpStream, mut to: TcpStream) {
    let mut buf = [0u8; 64 * 1024];
    while let Ok(n) = from.read(&mut buf) {
        if n == 0 || to.write_all(&buf[..n]).is_err() {
            break;
        }
    }
    let _ = to.shutdown(Shutdown::Write);
}

fn relay(mut viewer: TcpStream, sdk: SocketAddr) -> std::io::Result<()> {
    viewer.set_read_timeout(Some(Duration::from_secs(10)))?;
    let (head, rest) = read_head(&mut viewer)?;
    let (head, renamed) = translate_request(&head);
    let mut server = TcpStream::connect(sdk)?;
    server.write_all(head.as_bytes())?;
    server.write_all(&rest)?;
    let (answer, rest) = read_head(&mut server)?;
    let answer = if renamed {
        translate_response(&answer)
    } else {
        answer
    };
    viewer.write_all(answer.as_bytes())?;
    viewer.write_all(&rest)?;
    viewer.set_read_timeout(None)?;
    let (v2, s2) = (viewer.try_clone()?, server.try_clone()?);
    std::thread::spawn(move || pipe(v2, s2));
    pipe(server, viewer);
    Ok(())
}

/// The front door: listens on `listener`, passes every viewer to the SDK's server at `sdk`.
pub struct FrontDoor {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl FrontDoor {
    /// Serves `listener` in a thread of its own.
    pub fn start(listener: TcpListener, sdk: SocketAddr) -> Result<FrontDoor> {
        let addr = listener.local_addr()?;
        listener.set_nonblocking(true)?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("recorder-live".into())
            .spawn(move || {
                while !flag.load(Ordering::Relaxed) {
                    match listener.accept() {
                        Ok((viewer, _)) => {
                            let _ = viewer.set_nonblocking(false);
                            std::thread::spawn(move || {
                                if let Err(e) = relay(viewer, sdk) {
                                    tracing::debug!("live view: a viewer's connection ended: {e}");
                                }
                            });
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                            std::thread::sleep(Duration::from_millis(20));
                        }
                        Err(e) => {
                            tracing::warn!("live view: accept failed: {e}");
                            std::thread::sleep(Duration::from_millis(200));
                        }
                    }
                }
            })
            .context("unable to start the live view's thread")?;
        Ok(FrontDoor {
            addr,
            stop,
            thread: Some(thread),
        })
    }

    /// The address viewers connect to.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
}

impl Drop for FrontDoor {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const REQ: &str = "GET / HTTP/1.1\r\nHost: 127.0.0.1:8765\r\nUpgrade: websocket\r\nSec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n";

    #[test]
    fn only_a_viewer_with_the_old_name_alone_is_renamed_and_gets_it_back() {
        let (out, renamed) = translate_request(REQ);
        assert!(renamed);
        assert!(
            out.contains("Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n"),
            "{out}"
        );
        assert!(out.ends_with("\r\n\r\n") && out.contains("Host: 127.0.0.1:8765"));
        let both = REQ.replace(
            "foxglove.websocket.v1",
            "foxglove.websocket.v1, foxglove.sdk.v1",
        );
        assert_eq!(translate_request(&both), (both.clone(), false));
        let none = REQ.replace("Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n", "");
        assert_eq!(translate_request(&none), (none.clone(), false));
        let answer =
            "HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.sdk.v1\r\n\r\n";
        assert_eq!(
            translate_response(answer),
            "HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.websocket.v1\r\n\r\n"
        );
    }
}
