//! `supervisor ctl`: the operator's command line. `status` prints `supervisor/status` (once, or
//! on every change with `--watch`); the commands go over `supervisor/command` and print the
//! supervisor's answer. `stop` first publishes a `Stop` on `robot/stop` itself, so the arm stops
//! even when the supervisor is hung or dead, then asks the supervisor.

use anyhow::{Result, anyhow};
use shared_types::ipc::{IpcSetup, create_node};
use shared_types::services::open_robot_state;
use shared_types::state::{RobotState, fault};
use shared_types::supervisor::{
    OperatorCommand, OperatorCommandKind, SupervisorStatus, open_supervisor_command,
    open_supervisor_status,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tidyarm_client::stop::StopClient;

fn newest_state(
    sub: &iceoryx2::port::subscriber::Subscriber<iceoryx2::prelude::ipc::Service, RobotState, ()>,
) -> Option<RobotState> {
    let mut newest = None;
    while let Ok(Some(s)) = sub.receive() {
        newest = Some(*s.payload());
    }
    newest
}

/// What `ctl` does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CtlAction {
    /// Print the status.
    Status,
    /// Send a command.
    Command(OperatorCommandKind),
}

/// Options of `supervisor ctl`.
#[derive(Debug, Clone)]
pub struct CtlOptions {
    /// iceoryx2 set-up.
    pub ipc: IpcSetup,
    /// What to do.
    pub action: CtlAction,
    /// `unpack --id N`.
    pub arg: u64,
    /// JSON on stdout.
    pub json: bool,
    /// `status`: print every change until SIGINT.
    pub watch: bool,
    /// How long to wait for the supervisor (wall).
    pub timeout: Duration,
}

/// How `ctl` ended (the process exit code follows it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CtlOutcome {
    /// Status printed or command accepted (or, for `stop`, at least `robot/stop` sent).
    Ok,
    /// The supervisor refused the command.
    Refused,
    /// No supervisor answered.
    NoSupervisor,
}

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigint(_: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
}

/// Runs `supervisor ctl`.
pub fn run(o: &CtlOptions) -> Result<CtlOutcome> {
    let cfg = o.ipc.config()?;
    let node = create_node(&cfg, &format!("supervisor-ctl-{}", std::process::id()))?;
    match o.action {
        CtlAction::Status => status(&node, o),
        CtlAction::Command(kind) => command(&node, o, kind),
    }
}

fn print_status(s: &SupervisorStatus, json: bool) {
    if json {
        println!("{}", s.to_json());
        return;
    }
    let failed: Vec<String> = s
        .failed_counts()
        .iter()
        .map(|(k, n)| format!("{k} {n}"))
        .collect();
    println!(
        "{}{} — {} | seen {} grasped {} placed {} handed over {} | failed: {} | ledger {} | servo faults {:#x} | robot time {:.2} s{}",
        s.state_name(),
        if s.paused != 0 { " (paused)" } else { "" },
        s.phase_text(),
        s.seen,
        s.grasped,
        s.placed,
        s.handed_over,
        if failed.is_empty() {
            "none".to_string()
        } else {
            failed.join(", ")
        },
        s.ledger_records,
        s.servo_faults,
        s.robot_time_ns as f64 * 1e-9,
        match s.last_error_text() {
            e if e.is_empty() => String::new(),
            e => format!(" | last error: {e}"),
        }
    );
}

fn status(
    node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    o: &CtlOptions,
) -> Result<CtlOutcome> {
    let svc = open_supervisor_status(node)?;
    let sub = svc
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow!("unable to subscribe supervisor/status since {e:?}"))?;
    if o.watch {
        // SAFETY: the handler only stores to an atomic.
        unsafe { libc::signal(libc::SIGINT, on_sigint as *const () as libc::sighandler_t) };
    }
    let deadline = Instant::now() + o.timeout;
    let mut last: Option<SupervisorStatus> = None;
    loop {
        let mut newest = None;
        while let Some(s) = sub
            .receive()
            .map_err(|e| anyhow!("unable to receive supervisor/status since {e:?}"))?
        {
            newest = Some(*s.payload());
        }
        if let Some(s) = newest {
            let changed = last.as_ref().is_none_or(|l| {
                let mut a = *l;
                let mut b = s;
                a.seq = 0;
                b.seq = 0;
                a.wall_time_ns = 0;
                b.wall_time_ns = 0;
                a.robot_time_ns = 0;
                b.robot_time_ns = 0;
                a != b
            });
            if changed {
                print_status(&s, o.json);
            }
            last = Some(s);
            if !o.watch {
                return Ok(CtlOutcome::Ok);
            }
        }
        if INTERRUPTED.load(Ordering::SeqCst) {
            return Ok(CtlOutcome::Ok);
        }
        if last.is_none() && Instant::now() > deadline {
            tracing::warn!(
                "supervisor ctl: no supervisor/status within {:.1} s on prefix {:?} (is the supervisor running?)",
                o.timeout.as_secs_f64(),
                o.ipc.prefix
            );
            return Ok(CtlOutcome::NoSupervisor);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn command(
    node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    o: &CtlOptions,
    kind: OperatorCommandKind,
) -> Result<CtlOutcome> {
    let mut stop_sent = false;
    let mut stop_confirmed = false;
    if kind == OperatorCommandKind::Stop {
        // A fresh publisher reaches only the subscribers it has connected to: send until the
        // servo's subscriber took it (a stop nobody received is no stop).
        let mut stop = StopClient::open(node, "supervisor ctl")?;
        let states = open_robot_state(node)?;
        let sub = states
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("unable to subscribe robot/state since {e:?}"))?;
        let before = newest_state(&sub).map_or(0, |s| s.stats.stop_requests);
        let deadline = Instant::now() + o.timeout.max(Duration::from_secs(1));
        loop {
            if stop.stop(0)? > 0 {
                stop_sent = true;
                break;
            }
            if Instant::now() > deadline {
                tracing::warn!(
                    "supervisor ctl: no servo subscribes robot/stop on prefix {:?}: the Stop reached nobody",
                    o.ipc.prefix
                );
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        // The sample lives in this process's shared memory: stay until the servo has taken it
        // (its robot/state counts it), or a second has passed.
        let confirm = Instant::now() + Duration::from_secs(1);
        while stop_sent && Instant::now() < confirm {
            if newest_state(&sub).is_some_and(|s| {
                s.stats.stop_requests > before || s.faults & fault::STOP_REQUESTED != 0
            }) {
                stop_confirmed = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let svc = open_supervisor_command(node)?;
    let client = svc
        .client_builder()
        .create()
        .map_err(|e| anyhow!("unable to create a supervisor/command client since {e:?}"))?;
    let request_id =
        (std::process::id() as u64) << 20 | (shared_types::clock::monotonic_ns() & 0xfffff);
    let mut c = OperatorCommand::new(kind, request_id, "supervisor ctl");
    c.arg = o.arg;
    let deadline = Instant::now() + o.timeout;
    let mut reply = None;
    'outer: while Instant::now() < deadline {
        let pending = client
            .send_copy(c)
            .map_err(|e| anyhow!("unable to send the {} command since {e:?}", kind.name()))?;
        let resend = Instant::now() + Duration::from_millis(500);
        while Instant::now() < resend.min(deadline) {
            if let Some(r) = pending
                .receive()
                .map_err(|e| anyhow!("unable to receive the answer since {e:?}"))?
            {
                reply = Some(*r.payload());
                break 'outer;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        // No server yet (or it restarted): ask again.
    }
    let Some(r) = reply else {
        if o.json {
            println!(
                "{}",
                serde_json::json!({"command": kind.name(), "robot_stop": stop_sent, "robot_stop_confirmed": stop_confirmed, "accepted": null, "reason": "no supervisor answered"})
            );
        } else if stop_sent {
            println!(
                "robot/stop: Stop sent; the supervisor did not answer within {:.1} s",
                o.timeout.as_secs_f64()
            );
        } else {
            tracing::warn!(
                "supervisor ctl: no supervisor answered {} within {:.1} s on prefix {:?}",
                kind.name(),
                o.timeout.as_secs_f64(),
                o.ipc.prefix
            );
        }
        return Ok(if stop_sent {
            CtlOutcome::Ok
        } else {
            CtlOutcome::NoSupervisor
        });
    };
    let accepted = r.accepted != 0;
    if o.json {
        println!(
            "{}",
            serde_json::json!({
                "command": kind.name(),
                "robot_stop": stop_sent,
                "robot_stop_confirmed": stop_confirmed,
                "accepted": accepted,
                "reason": r.reason_text(),
                "state": shared_types::supervisor::state_name(r.state),
            })
        );
    } else {
        println!(
            "{}: {} ({}) — now {}",
            kind.name(),
            if accepted { "accepted" } else { "refused" },
            r.reason_text(),
            shared_types::supervisor::state_name(r.state)
        );
    }
    Ok(if accepted || stop_sent {
        CtlOutcome::Ok
    } else {
        CtlOutcome::Refused
    })
}
