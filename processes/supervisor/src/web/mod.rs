//! The operator page: a small local web page the supervisor serves (static HTML and JS compiled
//! in, no build step) with the cell's state, counts, the latest planned frame with its grasp
//! overlay, the tray as planned and as placed with each object's thumbnail (a click asks for that
//! object next), the run timeline, and the operator's buttons.
//!
//! The page is one more client of the supervisor's services, in a thread of its own with its
//! own iceoryx2 node: it reads `supervisor/status`, `supervisor/events` and `camera/frame`, and
//! its buttons send `supervisor/command` requests (a stop also goes on `robot/stop` directly, as
//! `supervisor ctl stop` does, so it stops the arm with the supervisor's loop hung). Bound to
//! 127.0.0.1 by default; bound to any other address it offers only pause and stop. It is never an
//! emergency stop, and says so.

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use serde_json::{Value, json};
use shared_types::camera::GraspOverlay;
use shared_types::frame::{FrameHeader, frame_subscriber, open_camera_frame};
use shared_types::ipc::create_node;
use shared_types::supervisor::{
    EVENTS_QUEUE, OperatorCommand, OperatorCommandKind, SupervisorStatus, event_kind,
    open_supervisor_command, open_supervisor_events, open_supervisor_status, state_code,
};

use crate::app::ledger::{Replay, thumbnails_dir_of};

const PAGE_HTML: &str = include_str!("page.html");
const PAGE_JS: &str = include_str!("page.js");
/// State changes kept for the timeline.
const TIMELINE: usize = 400;
/// Frames held so the latest plan's frame can be shown.
const FRAMES: usize = 8;

/// Where and what the page serves.
#[derive(Debug, Clone)]
pub struct WebOptions {
    /// Address and port (port 0: any free one).
    pub bind: IpAddr,
    pub port: u16,
    /// The tray ledger (its entries and thumbnails).
    pub ledger: PathBuf,
    /// The cell's configuration (camera model, table and tray).
    pub cfg: rt_config::Config,
    /// The iceoryx2 set-up of the supervisor.
    pub ipc: iceoryx2::config::Config,
}

/// The running page; dropping it stops the thread.
pub struct WebServer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl WebServer {
    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Its URL.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }
}

impl Drop for WebServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Binds the page (errors here, in the caller) and serves it from a thread of its own.
pub fn start(o: WebOptions) -> Result<WebServer> {
    let listener = TcpListener::bind((o.bind, o.port))
        .with_context(|| format!("unable to bind the operator page to {}:{}", o.bind, o.port))?;
    listener.set_nonblocking(true)?;
    let addr = listener.local_addr()?;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let thread = std::thread::Builder::new()
        .name("supervisor-web".into())
        .spawn(move || {
            if let Err(e) = serve(listener, o, &flag) {
                tracing::error!("operator page: {e:#}");
            }
        })?;
    tracing::info!(
        "operator page: http://{addr}/{}",
        if addr.ip().is_loopback() {
            ""
        } else {
            " (not loopback: only pause and stop)"
        }
    );
    Ok(WebServer {
        addr,
        stop,
        thread: Some(thread),
    })
}

/// What the page shows, kept from the services.
struct Seen {
    status: Option<SupervisorStatus>,
    timeline: VecDeque<(f64, String)>,
    plan: Option<Value>,
    planned_slots: Vec<Value>,
    frames: VecDeque<(FrameHeader, Vec<u8>)>,
    plan_frame: Option<(FrameHeader, Vec<u8>)>,
    run: u32,
}

impl Seen {
    fn on_event(&mut self, kind: u32, robot_time_ns: u64, body: Value) {
        match kind {
            event_kind::STATE => {
                if self.timeline.len() >= TIMELINE {
                    self.timeline.pop_front();
                }
                let to = body
                    .get("to")
                    .and_then(Value::as_str)
                    .unwrap_or("")
                    .to_string();
                self.timeline.push_back((robot_time_ns as f64 * 1e-9, to));
            }
            event_kind::GRASP_PLAN => {
                let seq = body.get("frame_seq").and_then(Value::as_u64).unwrap_or(0);
                if let Some(f) = self.frames.iter().find(|(h, _)| h.seq == seq) {
                    self.plan_frame = Some(f.clone());
                }
                self.plan = Some(body);
            }
            event_kind::PLACEMENT
                if body.get("status").and_then(Value::as_str) == Some("Some(Placed)") =>
            {
                self.planned_slots.push(body);
            }
            _ => {}
        }
    }
}

fn serve(listener: TcpListener, o: WebOptions, stop: &AtomicBool) -> Result<()> {
    let node = create_node(&o.ipc, "supervisor-web")?;
    let status_sub = open_supervisor_status(&node)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow!("unable to subscribe to supervisor/status since {e:?}"))?;
    let events_sub = open_supervisor_events(&node)?
        .subscriber_builder()
        .buffer_size(EVENTS_QUEUE)
        .create()
        .map_err(|e| anyhow!("unable to subscribe to supervisor/events since {e:?}"))?;
    let frames_sub = frame_subscriber(&open_camera_frame(&node)?)?;
    let command_svc = open_supervisor_command(&node)?;
    let client = command_svc
        .client_builder()
        .create()
        .map_err(|e| anyhow!("unable to create a supervisor/command client since {e:?}"))?;
    let mut stopper = tidyarm_client::stop::StopClient::open(&node, "operator page")?;
    let remote = !o.bind.is_loopback();
    let mut seen = Seen {
        status: None,
        timeline: VecDeque::new(),
        plan: None,
        planned_slots: Vec::new(),
        frames: VecDeque::with_capacity(FRAMES),
        plan_frame: None,
        run: 0,
    };
    let mut request_id = u64::from(std::process::id()) << 32;
    let mut last_copy = Instant::now() - Duration::from_secs(1);
    while !stop.load(Ordering::Relaxed) {
        while let Ok(Some(s)) = status_sub.receive() {
            let s = *s.payload();
            if s.run != seen.run {
                // a new run: its own timeline and tray plan
                seen.run = s.run;
                seen.timeline.clear();
                seen.planned_slots.clear();
            }
            seen.status = Some(s);
        }
        // Pixels are copied only while the supervisor looks (the frames a plan can name), and
        // otherwise one every half second for the page: a cell's CPU is the servo's and the
        // planners' first.
        let looking = seen.status.is_some_and(|s| {
            matches!(
                s.state,
                state_code::LOOK | state_code::PLAN_GRASP | state_code::STEREO_SHIFT
            )
        });
        while let Ok(Some(f)) = frames_sub.receive() {
            if !looking && last_copy.elapsed() < Duration::from_millis(500) {
                continue;
            }
            last_copy = Instant::now();
            let mut buf = if seen.frames.len() >= FRAMES {
                seen.frames.pop_front().map(|(_, b)| b).unwrap_or_default()
            } else {
                Vec::new()
            };
            buf.clear();
            buf.extend_from_slice(f.payload());
            seen.frames.push_back((*f.user_header(), buf));
        }
        while let Ok(Some(e)) = events_sub.receive() {
            let e = e.payload();
            if let Some(body) = e.body() {
                seen.on_event(e.kind, e.robot_time_ns, body);
            }
        }
        match listener.accept() {
            Ok((stream, _)) => {
                let mut ctx = Ctx {
                    o: &o,
                    seen: &seen,
                    remote,
                    client: &client,
                    stopper: &mut stopper,
                    request_id: &mut request_id,
                };
                if let Err(e) = handle(stream, &mut ctx) {
                    tracing::debug!("operator page: a request failed: {e:#}");
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => return Err(e).context("operator page: accept"),
        }
    }
    Ok(())
}

type CommandClient = iceoryx2::port::client::Client<
    iceoryx2::service::ipc::Service,
    OperatorCommand,
    (),
    shared_types::supervisor::CommandReply,
    (),
>;

struct Ctx<'a> {
    o: &'a WebOptions,
    seen: &'a Seen,
    remote: bool,
    client: &'a CommandClient,
    stopper: &'a mut tidyarm_client::stop::StopClient,
    request_id: &'a mut u64,
}

/// A response: status, content type, body.
struct Reply(u16, &'static str, Vec<u8>);

fn json_reply(code: u16, v: &Value) -> Reply {
    Reply(code, "application/json", v.to_string().into_bytes())
}

fn handle(mut stream: TcpStream, ctx: &mut Ctx<'_>) -> Result<()> {
    stream.set_nonblocking(false)?;
    stream.set_read_timeout(Some(Duration::from_secs(2)))?;
    let mut buf = Vec::with_capacity(4096);
    let mut chunk = [0u8; 4096];
    let (head_end, content_length) = loop {
        let n = stream.read(&mut chunk)?;
        if n == 0 {
            return Ok(());
        }
        buf.extend_from_slice(&chunk[..n]);
        if let Some(p) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            let head = String::from_utf8_lossy(&buf[..p]).to_ascii_lowercase();
            let len = head
                .lines()
                .find_map(|l| l.strip_prefix("content-length:"))
                .and_then(|v| v.trim().parse::<usize>().ok())
                .unwrap_or(0);
            break (p + 4, len.min(64 * 1024));
        }
        if buf.len() > 64 * 1024 {
            return write_reply(
                &mut stream,
                Reply(431, "text/plain", b"request too large".to_vec()),
            );
        }
    };
    while buf.len() < head_end + content_length {
        let n = stream.read(&mut chunk)?;
        if n == 0 {
            break;
        }
        buf.extend_from_slice(&chunk[..n]);
    }
    let head = String::from_utf8_lossy(&buf[..head_end]).to_string();
    let mut first = head.lines().next().unwrap_or("").split_whitespace();
    let (method, target) = (first.next().unwrap_or(""), first.next().unwrap_or("/"));
    let path = target.split('?').next().unwrap_or("/");
    let body = &buf[head_end..buf.len().min(head_end + content_length)];
    let reply = route(method, path, body, ctx);
    write_reply(&mut stream, reply)
}

fn write_reply(stream: &mut TcpStream, Reply(code, ctype, body): Reply) -> Result<()> {
    let reason = match code {
        200 => "OK",
        400 => "Bad Request",
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        431 => "Request Header Fields Too Large",
        _ => "Error",
    };
    let head = format!(
        "HTTP/1.1 {code} {reason}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n",
        body.len()
    );
    stream.write_all(head.as_bytes())?;
    stream.write_all(&body)?;
    Ok(())
}

fn route(method: &str, path: &str, body: &[u8], ctx: &mut Ctx<'_>) -> Reply {
    match (method, path) {
        ("GET", "/") | ("GET", "/index.html") => Reply(
            200,
            "text/html; charset=utf-8",
            PAGE_HTML.as_bytes().to_vec(),
        ),
        ("GET", "/page.js") => Reply(
            200,
            "text/javascript; charset=utf-8",
            PAGE_JS.as_bytes().to_vec(),
        ),
        ("GET", "/api/state") => json_reply(200, &state_json(ctx)),
        ("GET", "/api/frame.png") => match frame_png(ctx.seen) {
            Some(png) => Reply(200, "image/png", png),
            None => Reply(404, "text/plain", b"no frame yet".to_vec()),
        },
        ("GET", p) if p.starts_with("/api/thumb/") => thumbnail(ctx, p),
        ("POST", "/api/command") => command(ctx, body),
        (_, "/api/command") => Reply(405, "text/plain", b"POST a command".to_vec()),
        _ => Reply(404, "text/plain", b"not found".to_vec()),
    }
}

/// The commands the page offers: all of the operator's on this host, pause and stop elsewhere.
fn allowed(remote: bool) -> &'static [OperatorCommandKind] {
    use OperatorCommandKind as K;
    if remote {
        &[K::Pause, K::Stop]
    } else {
        &[
            K::Start,
            K::Pause,
            K::Resume,
            K::Stop,
            K::ConfirmCleared,
            K::Unpack,
        ]
    }
}

fn ledger(ctx: &Ctx<'_>) -> Option<Replay> {
    let bytes = std::fs::read(&ctx.o.ledger).ok()?;
    Replay::from_bytes(&bytes, &ctx.o.ledger).ok()
}

fn state_json(ctx: &Ctx<'_>) -> Value {
    let seen = ctx.seen;
    let cfg = &ctx.o.cfg;
    let overlay = match (&seen.plan, &seen.plan_frame) {
        (Some(body), Some((h, _))) => {
            h.camera_pose(&cfg.camera.t_flange_camera.isometry())
                .map(|pose| {
                    GraspOverlay::of_plan(
                        body,
                        &cfg.camera.intrinsics(),
                        &pose,
                        &cfg.cell.table.t_base_table.isometry(),
                    )
                })
        }
        _ => None,
    };
    let tray = ledger(ctx);
    let placed: Vec<Value> = tray
        .as_ref()
        .map(|r| {
            r.on_tray
                .iter()
                .map(|e| {
                    json!({"id": e.id, "slot_m": [e.x_m, e.y_m, e.w_m, e.h_m], "height_m": e.height_m,
                           "thumbnail": e.thumbnail.is_some()})
                })
                .collect()
        })
        .unwrap_or_default();
    json!({
        "status": seen.status.as_ref().map(SupervisorStatus::to_json),
        "remote": ctx.remote,
        "commands": allowed(ctx.remote).iter().map(|k| k.name()).collect::<Vec<_>>(),
        "frame": seen.plan_frame.as_ref().or(seen.frames.back()).map(|(h, _)| json!({"seq": h.seq, "width": h.width, "height": h.height})),
        "overlay": overlay,
        "timeline": seen.timeline.iter().map(|(t, s)| json!([t, s])).collect::<Vec<_>>(),
        "tray": {
            "size_m": cfg.cell.tray.size_m,
            "planned": seen.planned_slots.iter().map(|b| json!({"object": b.get("object"), "slot_m": b.get("slot_m")})).collect::<Vec<_>>(),
            "placed": placed,
            "in_hand": tray.as_ref().and_then(|r| r.in_hand.as_ref().map(|e| e.id)),
        },
    })
}

fn frame_png(seen: &Seen) -> Option<Vec<u8>> {
    let (h, px) = seen.plan_frame.as_ref().or(seen.frames.back())?;
    crate::app::thumbnail::frame_png(h, px)
}

fn thumbnail(ctx: &Ctx<'_>, path: &str) -> Reply {
    let id = path
        .trim_start_matches("/api/thumb/")
        .trim_end_matches(".png")
        .parse::<u64>();
    let Ok(id) = id else {
        return Reply(400, "text/plain", b"/api/thumb/<ledger id>.png".to_vec());
    };
    let name = ledger(ctx).and_then(|r| {
        r.on_tray
            .iter()
            .chain(r.in_hand.iter())
            .find(|e| e.id == id)
            .and_then(|e| e.thumbnail.clone())
    });
    match name.and_then(|n| std::fs::read(thumbnails_dir_of(&ctx.o.ledger).join(n)).ok()) {
        Some(png) => Reply(200, "image/png", png),
        None => Reply(
            404,
            "text/plain",
            format!("no thumbnail of object {id}").into_bytes(),
        ),
    }
}

fn command(ctx: &mut Ctx<'_>, body: &[u8]) -> Reply {
    let Ok(v) = serde_json::from_slice::<Value>(body) else {
        return json_reply(
            400,
            &json!({"accepted": false, "reason": "the body is not JSON"}),
        );
    };
    let name = v.get("command").and_then(Value::as_str).unwrap_or("");
    let Some(kind) = OperatorCommandKind::parse(name) else {
        return json_reply(
            400,
            &json!({"accepted": false, "reason": format!("unknown command {name:?}")}),
        );
    };
    if !allowed(ctx.remote).contains(&kind) {
        return json_reply(
            403,
            &json!({"accepted": false, "reason": format!("{name} is offered only on the cell's own host (127.0.0.1); from elsewhere: pause and stop")}),
        );
    }
    let mut robot_stop = false;
    if kind == OperatorCommandKind::Stop {
        // as `supervisor ctl stop`: the arm stops even with the supervisor's loop hung
        robot_stop = ctx.stopper.stop(0).is_ok();
    }
    *ctx.request_id += 1;
    let mut c = OperatorCommand::new(kind, *ctx.request_id, "operator page");
    c.arg = v.get("id").and_then(Value::as_u64).unwrap_or(0);
    let reply = ask(ctx.client, c);
    match reply {
        Ok(r) => json_reply(
            200,
            &json!({"command": name, "accepted": r.accepted != 0, "reason": r.reason_text(),
                    "state": shared_types::supervisor::state_name(r.state), "robot_stop": robot_stop}),
        ),
        Err(e) => json_reply(
            200,
            &json!({"command": name, "accepted": false, "reason": e, "robot_stop": robot_stop}),
        ),
    }
}

fn ask(
    client: &CommandClient,
    c: OperatorCommand,
) -> Result<shared_types::supervisor::CommandReply, String> {
    let deadline = Instant::now() + Duration::from_secs(3);
    let pending = client
        .send_copy(c)
        .map_err(|e| format!("unable to send the command since {e:?}"))?;
    while Instant::now() < deadline {
        if let Some(r) = pending
            .receive()
            .map_err(|e| format!("unable to receive the answer since {e:?}"))?
        {
            return Ok(*r.payload());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Err("the supervisor did not answer within 3 s".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn away_from_the_host_the_page_offers_only_pause_and_stop() {
        use OperatorCommandKind as K;
        assert_eq!(allowed(true), &[K::Pause, K::Stop]);
        assert!(allowed(false).contains(&K::Resume) && allowed(false).contains(&K::Unpack));
    }

    #[test]
    fn the_page_says_it_is_not_an_emergency_stop() {
        assert!(PAGE_HTML.contains("not an emergency stop"));
        assert!(PAGE_HTML.contains("page.js"));
    }
}
