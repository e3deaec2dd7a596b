//! One measured slice of a variant, as the consumer sees it: warm-up, then
//! the measurement window (latencies recorded, CPU accounted), then the end.

use super::cpu::{CpuAccount, CpuWindow, Target};
use super::stats::Recorder;
use altifuse_pipeline::wire::Header;

/// A slice's schedule on CLOCK_MONOTONIC (ns).
#[derive(Debug, Clone, Copy)]
pub struct Slice {
    /// First acquisition.
    pub start_ns: u64,
    /// Samples acquired from here on are measured.
    pub measure_from_ns: u64,
    /// Acquisition stops here.
    pub end_ns: u64,
}

impl Slice {
    pub fn measured_s(&self) -> f64 {
        (self.end_ns - self.measure_from_ns) as f64 * 1e-9
    }
}

/// Feeds one slice's samples into a variant's recorder and CPU account.
pub struct Measure<'a> {
    pub rec: &'a mut Recorder,
    cpu: &'a mut CpuAccount,
    slice: Slice,
    targets: Vec<(String, Target)>,
    window: Option<CpuWindow>,
    closed: bool,
}

impl<'a> Measure<'a> {
    pub fn new(
        rec: &'a mut Recorder,
        cpu: &'a mut CpuAccount,
        slice: Slice,
        targets: Vec<(String, Target)>,
    ) -> Self {
        Self {
            rec,
            cpu,
            slice,
            targets,
            window: None,
            closed: false,
        }
    }

    /// A sample received at `now_ns`; `counter` is its 1-based position.
    pub fn sample(&mut self, h: &Header, counter: u64, now_ns: u64) {
        if h.acquired_ns < self.slice.measure_from_ns || h.acquired_ns > self.slice.end_ns {
            self.rec.observe_counter_only(counter);
        } else {
            self.rec.observe(h, counter, now_ns);
        }
        self.tick(now_ns);
    }

    /// Opens / closes the CPU window on time; call whenever the consumer wakes.
    pub fn tick(&mut self, now_ns: u64) {
        if self.window.is_none() && !self.closed && now_ns >= self.slice.measure_from_ns {
            self.window = Some(CpuWindow::open(std::mem::take(&mut self.targets)));
        }
        if now_ns >= self.slice.end_ns {
            self.close_window();
        }
    }

    fn close_window(&mut self) {
        if let Some(w) = self.window.take() {
            w.close(self.cpu);
        }
        self.closed = true;
    }

    /// True once the slice's samples have all been due (plus `grace_ns`).
    pub fn over(&self, now_ns: u64, grace_ns: u64) -> bool {
        now_ns > self.slice.end_ns + grace_ns
    }

    pub fn finish(mut self) {
        self.close_window();
        self.rec.finish_run();
    }
}
