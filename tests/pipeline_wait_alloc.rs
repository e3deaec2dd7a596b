//! The hybrid wait's per-sample path (schedule, timed sleep, spin on the
//! subscriber's probe, drain) allocates nothing, counted by a global
//! allocator on this thread only; and a spin that sees nothing falls back
//! to the event without losing the sample.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use altifuse_pipeline::config::{IpcConfig, StagesConfig, WaitMode};
use altifuse_pipeline::transport::{Transport, Waiter, ESTIMATE};
use altifuse_pipeline::wait::StageWait;
use altifuse_pipeline::wire::{monotonic_ns, HeightEstimate};

struct Counting;

thread_local! {
    static COUNT: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNT.with(|c| c.get()) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn hybrid_wait_allocates_nothing_and_falls_back_to_the_event() {
    let dir = tempfile::tempdir().unwrap();
    let id = format!("aftwalloc{}", std::process::id());
    let ipc = IpcConfig {
        prefix: id.clone(),
        iceoryx2_prefix: format!("{id}_"),
        iceoryx2_root: dir.path().join("iox2").to_string_lossy().into_owned(),
        ..IpcConfig::default()
    };
    let t = Transport::new("wait-alloc-test", &ipc).unwrap();
    let input = t.subscriber(&ESTIMATE).unwrap();
    let fds = [input.fd()];
    let waiter = Waiter::new(&fds).unwrap();
    let cfg = StagesConfig {
        wait: WaitMode::Hybrid,
        ..StagesConfig::default()
    };
    let mut w = StageWait::new(&cfg, 1.0);
    assert!(w.apply_process_settings());
    let period = 2_000_000u64;
    let t0 = monotonic_ns() + 100_000_000;
    let mut received = Vec::with_capacity(64);
    std::thread::scope(|s| {
        // the publisher (its own node: iceoryx2 ports stay on their thread),
        // on schedule as acquire would publish
        let ipc = ipc.clone();
        s.spawn(move || {
            let t = Transport::new("wait-alloc-pub", &ipc).unwrap();
            let mut out = t.publisher(&ESTIMATE).unwrap();
            let mut e = HeightEstimate::default();
            for k in 0..40u64 {
                let due = t0 + k * period;
                while monotonic_ns() < due {}
                // sample 20 is skipped: the spin for it must give up and fall back
                if k == 20 {
                    continue;
                }
                e.header.seq = k;
                e.header.sensor_time_s = k as f64 * period as f64 * 1e-9;
                e.header.acquired_ns = monotonic_ns();
                out.send(&e);
            }
            // the subscriber's side must see everything before the node goes
            std::thread::sleep(std::time::Duration::from_millis(200));
        });
        let give_up = t0 + 2_000_000_000;
        while received.len() < 39 && monotonic_ns() < give_up {
            // counted once the schedule is learned and the connection is up
            COUNT.with(|c| c.set(received.len() >= 3));
            w.wait(&waiter, &fds, 50, || input.has_samples());
            for pass in 0..2 {
                if pass == 1 {
                    input.clear_events();
                }
                while let Some(s) = input.receive() {
                    w.observe(&s.header);
                    received.push(s.header.seq);
                }
            }
        }
        COUNT.with(|c| c.set(false));
    });
    assert_eq!(ALLOCS.with(|a| a.get()), 0, "the hybrid wait allocated");
    let want: Vec<u64> = (0..40).filter(|k| *k != 20).collect();
    assert_eq!(received, want, "{}", w.summary());
    eprintln!("{}", w.summary());
    // the hybrid path ran (how often a spin met its sample depends on the
    // machine's load, so it is reported, not asserted); sample 20 never
    // came and everything after it still arrived: the fallback held
    let st = &w.stats;
    assert!(
        st.timer_wakes + st.spin_hits + st.spin_misses > 0,
        "{}",
        w.summary()
    );
}
