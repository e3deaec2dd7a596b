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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warm_up_and_late_samples_are_not_measured_and_cpu_window_follows_the_slice() {
        let mut rec = Recorder::new(200.0, 64);
        let mut cpu = CpuAccount::default();
        let slice = Slice {
            start_ns: 1_000_000_000,
            measure_from_ns: 1_010_000_000,
            end_ns: 1_030_000_000,
        };
        let me = Target::Thread(crate::latency::work::gettid());
        let mut m = Measure::new(&mut rec, &mut cpu, slice, vec![("me".into(), me)]);
        let at = |k: u64| Header {
            acquired_ns: slice.start_ns + k * 5_000_000,
            imu_count: k + 1,
            ..Default::default()
        };
        for k in 0..8 {
            // acquired at 0, 5, …, 35 ms; received 50 µs later
            let h = at(k);
            m.sample(&h, h.imu_count, h.acquired_ns + 50_000);
        }
        assert!(!m.over(slice.end_ns, 1));
        assert!(m.over(slice.end_ns + 2, 1));
        m.finish();
        // measured: acquired at 10, 15, 20, 25, 30 ms
        assert_eq!(rec.seq.received, 5);
        assert_eq!(rec.seq.lost, 0);
        assert_eq!(rec.e2e.count(), 5);
        assert!((rec.e2e.percentiles().p50_us - 50.0).abs() < 0.1);
        assert_eq!(cpu.per_target.len(), 1);
        assert!(cpu.wall_s >= 0.0);
    }
}
