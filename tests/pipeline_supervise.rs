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
