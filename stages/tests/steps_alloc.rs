//! The classifier's per-sample path allocates nothing (a counting allocator proves it).

mod steps_common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use altifuse_stages::steps::{EventBatch, StepClassifier, StepConfig, StepInput};
use altifuse_stages::Stage;
use steps_common::*;

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator, only counting.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn per_sample_path_does_not_allocate() {
    let rise = 3.42 / 20.0;
    let m = motion(&[
        Seg::Stand(8.0),
        Seg::Walk(20, 1.7, rise),
        Seg::Stand(8.0),
        Seg::Squats(3, 0.45, 2.5),
        Seg::Stand(8.0),
        Seg::Elevator(-6.0, 1.5, 1.5),
        Seg::Stand(3.0),
    ]);
    let inp: Vec<StepInput> = inputs(&m, PHONE, 9)
        .into_iter()
        .map(|(estimate, vertical)| StepInput { estimate, vertical })
        .collect();
    let cfg = StepConfig {
        floor_height_m: Some(3.42),
        ..StepConfig::default()
    };
    let mut k = StepClassifier::new(&cfg).unwrap();
    let mut batch = EventBatch::default();
    let mut events = 0usize;
    let mut transits = 0usize;
    let before = ALLOCS.load(Ordering::Relaxed);
    for s in &inp {
        if k.process(s, &mut batch) {
            events += batch.as_slice().len();
            transits += batch
                .as_slice()
                .iter()
                .filter(|e| e.steps > 0 || e.kind == 1)
                .count();
        }
    }
    k.finish(&mut |_| events += 1);
    let after = ALLOCS.load(Ordering::Relaxed);
    // The run must exercise the whole path: steps, the stairs transit, the squats, the lift.
    assert!(
        events > 20 && transits >= 2,
        "{events} events, {transits} transits"
    );
    assert_eq!(after - before, 0, "allocations on the per-sample path");
}
