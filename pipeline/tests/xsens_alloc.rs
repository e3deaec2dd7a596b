//! The per-sample path allocates nothing: streaming framing, MTData2
//! decoding and conversion to records, over a real capture.
//! (One test in this binary, so no other test allocates meanwhile.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use altifuse_pipeline::xsens::frame::{FrameDecoder, Scanned};
use altifuse_pipeline::xsens::{mtdata2, Converter, TickWrap};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator, only counting.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn framing_decoding_and_conversion_allocate_nothing() {
    let mut bytes = Vec::new();
    for n in [1, 4, 5] {
        let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/xsens-xbus/");
        let p = format!("{p}{n}/output.bin");
        bytes.extend(std::fs::read(&p).unwrap_or_else(|e| panic!("test data {p} missing: {e}")));
    }
    let mut dec = FrameDecoder::new();
    let mut conv = Converter::new(TickWrap::Day);
    let (mut frames, mut records) = (0u32, 0u32);
    let before = ALLOCS.load(Ordering::Relaxed);
    for chunk in bytes.chunks(173) {
        let mut at = 0;
        while at < chunk.len() {
            at += dec.push(&chunk[at..]);
            while let Some(ev) = dec.next_event() {
                if let Scanned::Frame { frame, .. } = ev {
                    frames += 1;
                    if let Ok(m) = mtdata2::decode(frame.data) {
                        let c = conv.convert(&m, None, 0);
                        records += c.imu.is_some() as u32 + c.baro.is_some() as u32;
                    }
                }
            }
        }
    }
    let after = ALLOCS.load(Ordering::Relaxed);
    assert_eq!(frames, 300);
    assert_eq!(records, 96 + 96 + 48);
    assert_eq!(after - before, 0, "allocations on the sample path");
}
