//! The transport's per-sample path (send + notify, wait, drain, receive),
//! counted by a global allocator on this thread only. Our code allocates
//! nothing; iceoryx2 0.10.0 itself allocates one small Arc per loan
//! (`ChunkMutSharedState::new` in `Publisher::loan_uninit`, also behind
//! `send_copy`), which this test pins down so a change either way shows.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use altifuse_pipeline::config::IpcConfig;
use altifuse_pipeline::transport::{Transport, WaitOutcome, Waiter, ESTIMATE};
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

#[test]
fn per_sample_path_allocates_nothing_beyond_iceoryx2s_loan() {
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
    // warm up: first sends create the connections
    for i in 0..10 {
        e.header.seq = i;
        out.send(&e);
        input.clear_events();
        while input.receive().is_some() {}
    }
    let probe = |name: &str, f: &mut dyn FnMut()| -> u64 {
        let before = ALLOCS.with(|a| a.get());
        COUNT.with(|c| c.set(true));
        for _ in 0..10 {
            f();
        }
        COUNT.with(|c| c.set(false));
        let n = ALLOCS.with(|a| a.get()) - before;
        eprintln!("{name}: {n} allocations in 10 calls");
        n
    };
    let send = probe("send", &mut || {
        out.send(&e);
    });
    {
        use iceoryx2::prelude::*;
        let cfg = altifuse_pipeline::transport::iceoryx2_config(&ipc).unwrap();
        let node = NodeBuilder::new()
            .config(&cfg)
            .create::<ipc::Service>()
            .unwrap();
        let name: ServiceName = "probe".try_into().unwrap();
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
        let loan = probe("raw loan_uninit", &mut || {
            let _ = p.loan_uninit().unwrap();
        });
        let notify = probe("raw notify", &mut || {
            n.notify().unwrap();
        });
        // all of Outlet::send's allocations are iceoryx2's loan
        assert_eq!(send, loan, "Outlet::send allocates beyond iceoryx2's loan");
        assert!(
            loan <= 10,
            "iceoryx2 loan allocates more than once per sample"
        );
        assert_eq!(notify, 0);
    }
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
    // one per sample, all of it iceoryx2's loan (see above)
    assert!(
        ALLOCS.with(|a| a.get()) <= 1000,
        "allocations on the per-sample path"
    );
}
