//! The daemon's supervision of its stages at odd moments: a stage killed
//! while it is still creating its iceoryx2 node and ports, a stage whose
//! restart finds its service full of consumers.

mod pipeline_support;

use std::time::{Duration, Instant};

use pipeline_support::*;

/// Polls `done` until it holds (bounded); false when it never did.
fn eventually(timeout: Duration, mut done: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if done() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    done()
}

/// `kill -9` of a freshly restarted stage 0–60 ms after it appeared: in its
/// first milliseconds it creates its node, service tags and ports, and a
/// kill there left files that iceoryx2's dead-node cleanup never removes
/// (a node without its monitor token, one whose tag was not finished), so
/// a dead node stayed listed and the namespace's node counter stayed in
/// /dev/shm after the daemon stopped. Every stage is still restarted, the
/// estimates flow, and nothing of the dead is left, running or stopped.
#[test]
fn a_stage_killed_while_it_creates_its_node_leaves_nothing() {
    let ns = Namespace::new(
        "early",
        "[daemon]\nrestart_backoff_ms = 20\nrestart_backoff_max_ms = 100\n",
    );
    let mut d = ns.daemon(&[]);
    ns.wait_for_stages(Duration::from_secs(30));
    let stages = ["project", "barocorr", "fuse", "acquire"];
    let delays_ms = [0u64, 2, 4, 6, 8, 10, 13, 16, 20, 24, 28, 33, 38, 44, 50, 60];
    for (i, delay) in delays_ms.iter().enumerate() {
        let stage = stages[i % stages.len()];
        let pid = d.wait_stage_pid(stage, None, Duration::from_secs(20));
        unsafe { libc::kill(pid as i32, libc::SIGKILL) };
        let new = d.wait_stage_pid(stage, Some(pid), Duration::from_secs(20));
        std::thread::sleep(Duration::from_millis(*delay));
        unsafe { libc::kill(new as i32, libc::SIGKILL) };
        // the next one is restarted before this stage is killed again
        d.wait_stage_pid(stage, Some(new), Duration::from_secs(20));
    }
    // every stage runs again and the chain delivers
    ns.wait_for_stages(Duration::from_secs(30));
    let tap = ns.tap("estimate");
    tap.wait_rows(50, Duration::from_secs(20));
    // nothing of the dead processes is left while the daemon runs
    assert!(
        eventually(Duration::from_secs(10), || ns.dead_nodes() == 0
            && ns.nodes_of_gone_processes().is_empty()),
        "dead nodes {}, nodes of gone processes {:?}\n{}",
        ns.dead_nodes(),
        ns.nodes_of_gone_processes(),
        d.log()
    );
    drop(tap);
    assert!(d.stop(Duration::from_secs(20)), "{}", d.log());
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
    assert!(ns.root_files().is_empty(), "left: {:?}", ns.root_files());
}

/// Attaches a tap on `what`: Ok once it prints rows, Err(its stderr) when
/// it exits first (bounded).
fn attach(ns: &Namespace, what: &str) -> Result<Tap, String> {
    let mut tap = ns.tap(what);
    let start = Instant::now();
    loop {
        if !tap.rows().is_empty() {
            return Ok(tap);
        }
        let exited = tap.child.as_mut().unwrap().try_wait().unwrap().is_some();
        if exited {
            use std::io::Read;
            let mut err = String::new();
            let mut c = tap.child.take().unwrap();
            c.stderr.take().unwrap().read_to_string(&mut err).unwrap();
            let _ = c.wait();
            return Err(err);
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "a tap on {what} neither printed nor failed in 20 s"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// With every consumer slot of `vertical` taken, `kill -9` of fuse (its
/// subscriber): the stage's slot was the one a consumer attaching during the
/// restart's backoff took, so the restarted fuse failed on `ExceedsMax`
/// again and again while the consumer stayed, and no estimate came. The
/// stages now have slots of their own: the consumer is refused, naming the
/// limit, and fuse runs again.
#[test]
fn a_restarting_stage_gets_its_slot_while_consumers_fill_the_service() {
    let ns = Namespace::with_ipc(
        "slots",
        "max_subscribers = 3",
        "[daemon]\nrestart_backoff_ms = 1000\nrestart_backoff_max_ms = 1000\n",
    );
    let mut d = ns.daemon(&[]);
    ns.wait_for_stages(Duration::from_secs(30));
    // taps on vertical until one is refused
    let mut taps = Vec::new();
    let refused = loop {
        match attach(&ns, "vertical") {
            Ok(t) => taps.push(t),
            Err(e) => break e,
        }
        assert!(
            taps.len() <= 3,
            "more than ipc.max_subscribers taps attached"
        );
    };
    assert!(
        refused.contains("ipc.max_subscribers, 3 in this configuration"),
        "{refused}"
    );
    let fuse = d.wait_stage_pid("fuse", None, Duration::from_secs(10));
    unsafe { libc::kill(fuse as i32, libc::SIGKILL) };
    let killed = Instant::now();
    // consumers try to attach while fuse waits for its restart
    while killed.elapsed() < Duration::from_millis(700) {
        match attach(&ns, "vertical") {
            Ok(t) => {
                taps.push(t);
                break;
            }
            Err(e) => assert!(e.contains("ipc.max_subscribers"), "{e}"),
        }
    }
    // fuse runs again and the estimates flow
    let start = Instant::now();
    loop {
        let st = ns.status();
        if st.iter().any(|s| s.0 == "fuse" && s.1 != fuse && s.2 > 0.0) {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "fuse not running again 20 s after kill -9 with the consumer slots full: {st:?}\n{}",
            d.log()
        );
    }
    let est = ns.tap("estimate");
    est.wait_rows(50, Duration::from_secs(20));
    drop(est);
    drop(taps);
    assert!(d.stop(Duration::from_secs(20)), "{}", d.log());
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
    assert!(ns.root_files().is_empty(), "left: {:?}", ns.root_files());
}

/// A stage stopped (SIGSTOP) when the daemon is asked to stop: the SIGTERM
/// stayed pending in the stopped process, so the daemon waited out
/// `daemon.stop_timeout_ms` and killed it (its final report lost, its node
/// left for the dead-node cleanup). It is now continued after the SIGTERM
/// and stops in order.
#[test]
fn a_stopped_stage_stops_in_order_with_the_daemon() {
    let ns = Namespace::new("sigstop", "[daemon]\nstop_timeout_ms = 10000\n");
    let mut d = ns.daemon(&[]);
    ns.wait_for_stages(Duration::from_secs(30));
    let fuse = d.wait_stage_pid("fuse", None, Duration::from_secs(10));
    unsafe { libc::kill(fuse as i32, libc::SIGSTOP) };
    assert!(d.stop(Duration::from_secs(60)), "{}", d.log());
    let log = d.log();
    assert!(
        !log.contains("did not stop after SIGTERM"),
        "the stopped fuse was killed:\n{log}"
    );
    // fuse's last words: its filter report (only fuse writes one)
    assert!(
        log.lines()
            .any(|l| l.contains("filter: ") && l.contains("fused")),
        "no final filter report of fuse:\n{log}"
    );
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
    assert!(ns.root_files().is_empty(), "left: {:?}", ns.root_files());
}

/// Taps killed (kill -9) 0–60 ms after they started, while they create
/// their node and attach: what they leave (nodes iceoryx2 never cleans, as
/// for a stage killed early, and now and then a listener's event, which it
/// removes only for a listener its service lists) is no child of the daemon
/// to clean when it is reaped, so it stayed, and the namespace's node
/// counter with it in /dev/shm, after the daemon stopped. The daemon now
/// removes what processes that are gone left when it starts and stops.
#[test]
fn consumers_killed_while_they_attach_leave_nothing_once_the_daemon_stops() {
    let ns = Namespace::new("tapkill", "");
    let mut d = ns.daemon(&[]);
    ns.wait_for_stages(Duration::from_secs(30));
    for delay in [0u64, 3, 6, 9, 12, 15, 18, 21, 25, 30, 35, 40, 50, 60] {
        let mut tap = ns
            .cmd("tap")
            .args(["--what", "vertical"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay));
        let _ = tap.kill();
        let _ = tap.wait();
    }
    assert!(d.stop(Duration::from_secs(20)), "{}", d.log());
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}\n{}",
        ns.shm_files(),
        d.log()
    );
    assert!(ns.root_files().is_empty(), "left: {:?}", ns.root_files());
}
