//! The operator page in a real browser: a simulated cell, `supervisor serve` attached to it with
//! its page, and headless Chromium driven over the DevTools protocol. The page loads during the
//! run and a screenshot is kept; a click on Pause makes `supervisor/status` say paused; a click on
//! a tray object's thumbnail during unpacking hands that object over next.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde_json::{Value, json};
use shared_types::ipc::create_node;
use shared_types::supervisor::{SupervisorStatus, open_supervisor_status};
use tidyarm_client::procgroup::ManagedChild;
use tidyarm_harness::cell::{SimCell, SimCellOptions};
use tidyarm_tests::{cell_binaries, config_path, repo_root, temp_path, unique_prefix};

const CHROMIUM: &str = "/usr/bin/chromium";

/// Headless Chromium with a DevTools WebSocket to its one page.
struct Browser {
    child: Child,
    ws: tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<TcpStream>>,
    next_id: u64,
}

impl Drop for Browser {
    fn drop(&mut self) {
        // /usr/bin/chromium is a wrapper script: the browser and its helpers are its group
        // SAFETY: kill(2) on the process group this test created.
        unsafe { libc::kill(-(self.child.id() as libc::pid_t), libc::SIGKILL) };
        let _ = self.child.wait();
    }
}

/// A GET on Chromium's DevTools HTTP endpoint (HTTP/1.1; it keeps the connection open, so the
/// body is read by its Content-Length).
fn http_get(port: u16, path: &str) -> String {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let n = s.read(&mut buf).unwrap_or(0);
        if n == 0 {
            break;
        }
        got.extend_from_slice(&buf[..n]);
        let text = String::from_utf8_lossy(&got).to_string();
        if let Some((head, body)) = text.split_once("\r\n\r\n") {
            let len = head
                .lines()
                .find_map(|l| {
                    l.to_ascii_lowercase()
                        .strip_prefix("content-length:")
                        .map(|v| v.trim().to_string())
                })
                .and_then(|v| v.parse::<usize>().ok())
                .unwrap_or(0);
            if body.len() >= len {
                return body.to_string();
            }
        }
    }
    String::new()
}

impl Browser {
    fn open(url: &str, profile: &Path) -> Browser {
        let mut child = Command::new(CHROMIUM)
            .process_group(0)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--window-size=1300,1000",
                "--remote-debugging-port=0",
            ])
            .arg(format!("--user-data-dir={}", profile.display()))
            .arg(url)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("chromium starts");
        // "DevTools listening on ws://127.0.0.1:PORT/devtools/browser/ID" on stderr
        let mut err = child.stderr.take().unwrap();
        let mut text = String::new();
        let mut buf = [0u8; 1024];
        let port = loop {
            let n = err.read(&mut buf).unwrap();
            assert!(n > 0, "chromium exited: {text}");
            text.push_str(&String::from_utf8_lossy(&buf[..n]));
            if let Some(i) = text.find("ws://127.0.0.1:") {
                let rest = &text[i + "ws://127.0.0.1:".len()..];
                if let Some(j) = rest.find('/') {
                    break rest[..j].parse::<u16>().unwrap();
                }
            }
        };
        // keep draining chromium's stderr so it never blocks on a full pipe
        std::thread::spawn(move || while err.read(&mut buf).is_ok_and(|n| n > 0) {});
        let end = Instant::now() + Duration::from_secs(30);
        let ws_url = loop {
            let list: Value =
                serde_json::from_str(&http_get(port, "/json/list")).unwrap_or(Value::Null);
            if let Some(u) = list
                .as_array()
                .into_iter()
                .flatten()
                .find(|t| t["type"] == "page")
                .and_then(|t| t["webSocketDebuggerUrl"].as_str())
            {
                break u.to_string();
            }
            assert!(Instant::now() < end, "no page target: {list}");
            std::thread::sleep(Duration::from_millis(100));
        };
        let (ws, _) = tungstenite::connect(ws_url.as_str()).unwrap();
        Browser {
            child,
            ws,
            next_id: 0,
        }
    }

    fn call(&mut self, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let m = json!({"id": id, "method": method, "params": params});
        self.ws
            .send(tungstenite::Message::Text(m.to_string().into()))
            .unwrap();
        loop {
            if let tungstenite::Message::Text(t) = self.ws.read().unwrap() {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["id"] == id {
                    assert!(v.get("error").is_none(), "{method}: {v}");
                    return v["result"].clone();
                }
            }
        }
    }

    /// Evaluates a JavaScript expression in the page; its value.
    fn eval(&mut self, js: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({"expression": js, "returnByValue": true}),
        );
        r["result"]["value"].clone()
    }

    fn screenshot(&mut self, to: &Path) {
        let r = self.call("Page.captureScreenshot", json!({"format": "png"}));
        let b64 = r["data"].as_str().unwrap();
        std::fs::write(to, decode_base64(b64)).unwrap();
    }
}

fn decode_base64(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        _ => 63,
    };
    let bytes: Vec<u8> = s
        .bytes()
        .filter(|c| *c != b'=' && !c.is_ascii_whitespace())
        .collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let n = chunk
            .iter()
            .fold(0u32, |acc, c| (acc << 6) | u32::from(val(*c)))
            << (6 * (4 - chunk.len()));
        let b = n.to_be_bytes();
        out.extend_from_slice(&b[1..chunk.len()]);
    }
    out
}

fn newest(
    sub: &Subscriber<ipc::Service, SupervisorStatus, ()>,
    last: &mut Option<SupervisorStatus>,
) -> Option<SupervisorStatus> {
    while let Ok(Some(s)) = sub.receive() {
        *last = Some(*s.payload());
    }
    *last
}

fn wait_status(
    sub: &Subscriber<ipc::Service, SupervisorStatus, ()>,
    last: &mut Option<SupervisorStatus>,
    seconds: f64,
    what: &str,
    pred: impl Fn(&SupervisorStatus) -> bool,
) -> SupervisorStatus {
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    loop {
        if let Some(s) = newest(sub, last)
            && pred(&s)
        {
            return s;
        }
        assert!(
            Instant::now() < end,
            "{what} within {seconds} s; last status {:?}",
            last.map(|s| s.to_json())
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn the_operator_page_pauses_the_cell_and_hands_over_the_clicked_object_next() {
    if !Path::new(CHROMIUM).exists() {
        assert!(
            std::env::var_os("CI").is_none(),
            "{CHROMIUM} is missing on CI: scripts/bootstrap installs it"
        );
        eprintln!(
            "SKIPPED: {CHROMIUM} is not installed here (scripts/bootstrap installs it as root)"
        );
        return;
    }
    cell_binaries();
    let prefix = unique_prefix("op_page");
    let out = temp_path(&format!("{prefix}page"));
    let _ = std::fs::remove_dir_all(&out);
    let cell = SimCell::start(
        SimCellOptions::new(config_path(), &out)
            .scenario(repo_root().join("scenarios/thesis/prototype-run.toml"))
            .prefix(prefix.clone()),
    )
    .expect("the simulated cell starts");
    let spec = cell
        .participant("supervisor", "supervisor")
        .args([
            "serve".to_string(),
            "--config".into(),
            cell.config_path().to_string_lossy().into_owned(),
            "--ipc-config".into(),
            cell.ipc_config().to_string_lossy().into_owned(),
            "--out".into(),
            out.join("runs").to_string_lossy().into_owned(),
            "--max-objects".into(),
            "3".into(),
        ])
        .stderr_to(out.join("supervisor.log"));
    let mut sup = ManagedChild::spawn(spec).unwrap();
    let url = sup
        .wait_json_key("operator_page", Duration::from_secs(60))
        .unwrap()
        .as_str()
        .unwrap()
        .to_string();
    let node = create_node(&cell.ipc().config().unwrap(), "test-op-page").unwrap();
    let status = open_supervisor_status(&node)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let mut last = None;
    wait_status(&status, &mut last, 60.0, "the supervisor idle", |s| {
        s.state_name() == "idle"
    });

    let mut b = Browser::open(&url, &out.join("chromium-profile"));
    let end = Instant::now() + Duration::from_secs(30);
    while b.eval("document.body.dataset.state || ''") != "idle" {
        assert!(Instant::now() < end, "the page shows the state");
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(
        b.eval("document.getElementById('estop').textContent.includes('not an emergency stop')"),
        true
    );
    b.eval("document.getElementById('start').click()");
    wait_status(&status, &mut last, 60.0, "a transfer", |s| {
        s.state_name() == "transfer"
    });
    b.eval("document.getElementById('pause').click()");
    wait_status(&status, &mut last, 20.0, "paused after the click", |s| {
        s.paused == 1
    });
    // the page shows it too, with the frame and its overlay
    let end = Instant::now() + Duration::from_secs(10);
    while b.eval("document.body.dataset.paused") != "true" {
        assert!(Instant::now() < end, "the page shows paused");
        std::thread::sleep(Duration::from_millis(100));
    }
    let shot = out.join("operator-page.png");
    b.screenshot(&shot);
    assert!(
        std::fs::metadata(&shot).unwrap().len() > 10_000,
        "a screenshot of the page"
    );
    eprintln!("operator page screenshot: {}", shot.display());
    b.eval("document.getElementById('resume').click()");
    wait_status(&status, &mut last, 20.0, "resumed", |s| s.paused == 0);

    // unpacking: the first placed goes first; a click on the last placed one's thumbnail
    wait_status(&status, &mut last, 400.0, "unpacking", |s| {
        s.state_name().starts_with("unpack")
    });
    let ledger = cell.config().supervisor.ledger_path.clone();
    let ids: Vec<u64> = b
        .eval("Array.from(document.querySelectorAll('#thumbs button')).map(b => Number(b.id.slice(6)))")
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_u64)
        .collect();
    assert!(ids.len() >= 2, "thumbnails of the tray objects: {ids:?}");
    let chosen = *ids.iter().max().unwrap();
    b.eval(&format!(
        "document.getElementById('thumb-{chosen}').click()"
    ));
    let end = Instant::now() + Duration::from_secs(10);
    while !b
        .eval("document.getElementById('reply').textContent")
        .as_str()
        .unwrap_or("")
        .contains("next")
    {
        assert!(
            Instant::now() < end,
            "the page says the chosen object goes next"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    // the tray objects in the order the arm went for them ("… tray object N" in the phase)
    let mut approached: Vec<u64> = Vec::new();
    let end = Instant::now() + Duration::from_secs(400);
    loop {
        let s = newest(&status, &mut last).unwrap();
        if let Some(n) = s
            .phase_text()
            .rsplit_once("tray object ")
            .and_then(|(_, n)| n.trim().parse::<u64>().ok())
            && approached.last() != Some(&n)
        {
            approached.push(n);
        }
        if approached.len() >= 2 {
            break;
        }
        assert!(
            Instant::now() < end,
            "two tray objects approached: {approached:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(
        approached[1], chosen,
        "the clicked object was the next one the arm went for: {approached:?}"
    );
    wait_status(&status, &mut last, 400.0, "the unpacking over", |s| {
        s.handed_over >= 1 && matches!(s.state_name(), "done" | "wait_cleared" | "idle")
    });
    let journal = std::fs::read_to_string(PathBuf::from(&ledger)).unwrap();
    let handed: Vec<u64> = journal
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| v["op"] == "removed")
        .filter_map(|v| v["id"].as_u64())
        .collect();
    // the first went first; what followed depends on the regrasps (a failed one stays on the tray)
    assert_eq!(handed.first(), approached.first(), "{journal}");
    // the thumbnails the page showed are the ledger's
    assert!(Path::new(&format!("{ledger}.thumbs")).is_dir());
    drop(b);
    drop(sup);
    drop(cell);
}
