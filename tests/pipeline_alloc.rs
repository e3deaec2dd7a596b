//! The transport's per-sample path (send + notify, wait, drain, receive),
//! counted by a global allocator on this thread only: nothing allocates,
//! iceoryx2's loan included. A plain `ipc::Service` loan allocates one `Rc`
//! per sample (`ChunkMutSharedState::new` in `Publisher::loan_uninit`, also
//! behind `send_copy`); `transport::service::Service` recycles that block
//! (`transport::pool`). The plain loan is measured too, so the counter is
//! seen to work.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use altifuse_pipeline::config::IpcConfig;
use altifuse_pipeline::transport::{service, Transport, WaitOutcome, Waiter, ESTIMATE};
use altifuse_pipeline::wire::HeightEstimate;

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

fn probe(name: &str, f: &mut dyn FnMut()) -> u64 {
    let before = ALLOCS.with(|a| a.get());
    COUNT.with(|c| c.set(true));
    for _ in 0..10 {
        f();
    }
    COUNT.with(|c| c.set(false));
    let n = ALLOCS.with(|a| a.get()) - before;
    eprintln!("{name}: {n} allocations in 10 calls");
    n
}

/// Loans (and drops) one u64 sample `S` 10 times on a fresh service,
/// after one warm-up send; returns the allocations counted.
fn raw_loans<S: iceoryx2::service::Service>(cfg: &iceoryx2::config::Config, what: &str) -> u64 {
    use iceoryx2::prelude::*;
    let node = NodeBuilder::new().config(cfg).create::<S>().unwrap();
    let name: ServiceName = format!("probe/{what}").as_str().try_into().unwrap();
    let ps = node
        .service_builder(&name)
        .publish_subscribe::<u64>()
        .open_or_create()
        .unwrap();
    let ev = node
        .service_builder(&name)
        .event()
        .open_or_create()
        .unwrap();
    let p = ps.publisher_builder().create().unwrap();
    let _s = ps.subscriber_builder().create().unwrap();
    let n = ev.notifier_builder().create().unwrap();
    let _l = ev.listener_builder().create().unwrap();
    p.send_copy(1).unwrap();
    n.notify().unwrap();
    let loans = probe(&format!("{what} loan_uninit"), &mut || {
        let _ = p.loan_uninit().unwrap();
    });
    assert_eq!(
        probe(&format!("{what} notify"), &mut || {
            n.notify().unwrap();
        }),
        0
    );
    loans
}

#[test]
fn per_sample_path_allocates_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let id = format!("aftalloc{}", std::process::id());
    let ipc = IpcConfig {
        prefix: id.clone(),
        iceoryx2_prefix: format!("{id}_"),
        iceoryx2_root: dir.path().join("iox2").to_string_lossy().into_owned(),
        ..IpcConfig::default()
    };
    let t = Transport::new("alloc-test", &ipc).unwrap();
    let mut out = t.publisher(&ESTIMATE).unwrap();
    let input = t.subscriber(&ESTIMATE).unwrap();
    let waiter = Waiter::new(&[input.fd()]).unwrap();
    let mut e = HeightEstimate::default();
    // warm up: the first sends create the connections and the pool's block
    for i in 0..10 {
        e.header.seq = i;
        out.send(&e);
        input.clear_events();
        while input.receive().is_some() {}
    }
    {
        let cfg = altifuse_pipeline::transport::iceoryx2_config(&ipc).unwrap();
        // the counter sees iceoryx2's own allocation per plain loan …
        let plain = raw_loans::<iceoryx2::prelude::ipc::Service>(&cfg, "ipc");
        assert!(plain >= 10, "a plain ipc::Service loan no longer allocates");
        // … and none with the pooled policy
        assert_eq!(raw_loans::<service::Service>(&cfg, "pooled"), 0);
    }
    assert_eq!(probe("send", &mut || assert!(out.send(&e))), 0);
    assert_eq!(
        probe("wait", &mut || {
            waiter.wait(0);
        }),
        0
    );
    assert_eq!(probe("clear_events", &mut || input.clear_events()), 0);
    assert_eq!(
        probe("receive", &mut || while input.receive().is_some() {}),
        0
    );
    ALLOCS.with(|a| a.set(0));
    COUNT.with(|c| c.set(true));
    let mut received = 0;
    for i in 10..1010 {
        e.header.seq = i;
        assert!(out.send(&e));
        assert!(matches!(waiter.wait(1000), WaitOutcome::Ready(_)));
        input.clear_events();
        while let Some(s) = input.receive() {
            assert_eq!(s.header.seq, i);
            received += 1;
        }
    }
    COUNT.with(|c| c.set(false));
    assert_eq!(received, 1000);
    let n = ALLOCS.with(|a| a.get());
    eprintln!("1000 samples sent, waited for and received: {n} allocations");
    assert_eq!(n, 0, "allocations on the per-sample path");
}
