//! Counting-allocator test (issue 2 §4): the servo runs in this process, whose global allocator
//! counts the RT thread's allocator calls; a fake KRC drives thousands of cycles over real UDP
//! while an iceoryx2 motion peer (a separate process) sends trajectories and is SIGKILLed and
//! restarted, and this test sends `Stop`, `AckFaults` and `Hold` on `robot/stop` in between.
//! Asserts zero allocations on the RT thread.

use fri_servo::alloc_count::{self, CountingAlloc};
use fri_servo::runtime::{self, ServoOptions};
use fri_servo::testkit::FakeKrc;
use rt_config::KrlConvention;
use shared_types::ipc::{IpcSetup, create_node};
use shared_types::stop::{StopKind, StopRequest, open_robot_stop};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn spawn_peer(prefix: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_fri-servo"))
        .args(["peer", "--prefix", prefix, "--motion-s", "0.4"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn peer")
}

#[test]
fn rt_thread_allocates_nothing_while_a_peer_is_killed_and_restarted() {
    assert!(
        alloc_count::counter_active(),
        "the counting allocator is installed"
    );
    let ipc = IpcSetup::unique_for_test("rt_alloc");
    let prefix = ipc.prefix.clone();
    let mut config = rt_config::Config::default();
    config.fri.period_s = 0.002;
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel();
    let opts = ServoOptions {
        config,
        ipc,
        fri_port: 0,
        stats_out: None,
        max_cycles: None,
        print_port: false,
        stop: stop.clone(),
        on_ready: Some(tx),
        lifecycle: Default::default(),
    };
    let servo = std::thread::spawn(move || runtime::run(opts));
    let port = rx
        .recv_timeout(Duration::from_secs(20))
        .expect("servo ready");
    let mut krc = FakeKrc::new(
        "127.0.0.1".parse().unwrap(),
        port,
        0.002,
        KrlConvention::Stanford,
    )
    .unwrap();
    assert!(
        krc.step_until(200, |k| k.in_command_mode()),
        "servo took command mode"
    );
    let node = create_node(&IpcSetup::new(&prefix).config().unwrap(), "rt-alloc-stop").unwrap();
    let stop_svc = open_robot_stop(&node).unwrap();
    let stop_pub = stop_svc.publisher_builder().create().unwrap();
    let mut stops_sent = 0u64;
    let mut peer = spawn_peer(&prefix);
    let mut kills = 0;
    let mut moved = 0.0_f64;
    let q0 = krc.q;
    for i in 0..6000 {
        krc.step();
        moved = moved.max((krc.q[0] - q0[0]).abs());
        if i % 1000 == 999 {
            // SIGKILL mid-motion and restart
            peer.kill().unwrap();
            peer.wait().unwrap();
            kills += 1;
            peer = spawn_peer(&prefix);
        }
        // mid-motion: a latching stop, its acknowledgement, a hold
        let stop = match i % 1000 {
            300 => Some(StopKind::Stop),
            450 => Some(StopKind::AckFaults),
            700 => Some(StopKind::Hold),
            _ => None,
        };
        if let Some(kind) = stop {
            stops_sent += 1;
            stop_pub
                .send_copy(StopRequest::new(kind, stops_sent, "rt_alloc"))
                .unwrap();
        }
        if i % 4 == 0 {
            // give the peer (a normal process) wall time to think; the clock is ours
            std::thread::sleep(Duration::from_micros(300));
        }
    }
    peer.kill().unwrap();
    peer.wait().unwrap();
    let missed_during_run = krc.missed;
    stop.store(true, Ordering::SeqCst);
    // answer until the servo has released command mode
    for _ in 0..2000 {
        if servo.is_finished() {
            break;
        }
        krc.step();
    }
    let report = servo.join().unwrap().expect("servo ran");
    assert_eq!(kills, 6);
    assert!(report.cycles >= 6000, "cycles {}", report.cycles);
    assert!(
        report.commands_received > 10,
        "the peer really sent commands: {}",
        report.commands_received
    );
    assert!(moved > 0.01, "the arm moved: {moved}");
    assert_eq!(
        report.stop_requests, stops_sent,
        "every robot/stop request reached the RT thread"
    );
    assert_eq!(
        missed_during_run, 0,
        "every MSR answered, also during the kills"
    );
    assert!(report.allocation_counter_active);
    assert_eq!(report.allocations_in_cycle, 0, "RT thread allocations");
    assert_eq!(report.frees_in_cycle, 0, "RT thread frees");
}
