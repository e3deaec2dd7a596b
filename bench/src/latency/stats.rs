//! The measurement core, pure: latency histograms, samples lost, deadline
//! misses, acquisition wake-up jitter and per-hop latencies, from the
//! headers a consumer receives and the time it received them.

use altifuse_pipeline::wire::{Header, HOPS};
use hdrhistogram::Histogram;
use serde::Serialize;

/// Names of the hops a received header can tell apart: acquisition →
/// acquire's publish, then each stage's publish, then delivery to us.
pub const HOP_NAMES: [&str; HOPS + 1] = ["acquire", "project", "barocorr", "fuse", "deliver"];

/// Highest latency a histogram holds, ns (60 s: a paused VM, not a bug).
const MAX_NS: u64 = 60_000_000_000;

/// An HDR histogram of nanoseconds (3 significant digits).
#[derive(Debug, Clone)]
pub struct Latency {
    h: Histogram<u64>,
}

impl Default for Latency {
    fn default() -> Self {
        Self::new()
    }
}

/// p50 / p99 / p99.9 / max of one histogram, in µs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl Latency {
    pub fn new() -> Self {
        Self {
            // bounds are constants that are valid for hdrhistogram
            h: Histogram::new_with_bounds(1, MAX_NS, 3).expect("valid histogram bounds"),
        }
    }

    /// Records one latency; values beyond the range are clamped (never fails).
    pub fn record_ns(&mut self, ns: u64) {
        self.h.saturating_record(ns.max(1));
    }

    pub fn count(&self) -> u64 {
        self.h.len()
    }

    pub fn percentiles(&self) -> Percentiles {
        let us = |ns: u64| ns as f64 / 1000.0;
        if self.h.is_empty() {
            return Percentiles {
                count: 0,
                p50_us: f64::NAN,
                p99_us: f64::NAN,
                p999_us: f64::NAN,
                max_us: f64::NAN,
            };
        }
        Percentiles {
            count: self.h.len(),
            p50_us: us(self.h.value_at_quantile(0.50)),
            p99_us: us(self.h.value_at_quantile(0.99)),
            p999_us: us(self.h.value_at_quantile(0.999)),
            max_us: us(self.h.max()),
        }
    }
}

/// Samples lost, from gaps in a per-stream counter (for estimates: the IMU
/// count in the header, since one estimate is made per IMU sample).
#[derive(Debug, Clone, Default)]
pub struct SeqTracker {
    last: Option<u64>,
    pub received: u64,
    pub lost: u64,
    /// Counters that went backwards or repeated (should never happen).
    pub out_of_order: u64,
}

impl SeqTracker {
    pub fn observe(&mut self, counter: u64) {
        self.received += 1;
        match self.last {
            Some(l) if counter > l => {
                self.lost += counter - l - 1;
                self.last = Some(counter);
            }
            Some(_) => self.out_of_order += 1,
            None => self.last = Some(counter),
        }
    }

    /// Forget the position (a new run starts its counters again), keep the totals.
    pub fn restart(&mut self) {
        self.last = None;
    }
}

/// Wake-up jitter of the acquisition: how late each sample was acquired
/// against the ideal schedule `t0 + k·period`. acquire sleeps to absolute
/// deadlines and can never wake early, so the earliest offset seen in a run
/// is taken as the schedule's origin and the jitter is each sample's
/// lateness relative to it.
#[derive(Debug)]
pub struct Jitter {
    period_ns: u64,
    /// `acquired_ns − k·period` of this run, preallocated (no allocation per sample).
    offsets: Vec<u64>,
    /// Runs folded in so far.
    pub hist: Latency,
}

impl Jitter {
    pub fn new(period_ns: u64, capacity: usize) -> Self {
        Self {
            period_ns,
            offsets: Vec::with_capacity(capacity),
            hist: Latency::new(),
        }
    }

    /// `k` is the sample's index in the schedule (0 for the first IMU sample).
    pub fn observe(&mut self, acquired_ns: u64, k: u64) {
        if self.offsets.len() < self.offsets.capacity() {
            let ideal_from_zero = k.saturating_mul(self.period_ns);
            self.offsets.push(acquired_ns.wrapping_sub(ideal_from_zero));
        }
    }

    /// Ends one run: its offsets relative to their minimum go into `hist`.
    pub fn finish_run(&mut self) {
        if let Some(&min) = self.offsets.iter().min() {
            for &o in &self.offsets {
                self.hist.record_ns(o.wrapping_sub(min));
            }
        }
        self.offsets.clear();
    }
}

/// One run's latency measurements, from what a consumer received.
#[derive(Debug)]
pub struct Recorder {
    pub period_ns: u64,
    pub e2e: Latency,
    pub hops: [Latency; HOPS + 1],
    pub seq: SeqTracker,
    pub deadline_misses: u64,
    pub jitter: Jitter,
}

impl Recorder {
    /// `capacity`: how many samples the jitter estimate keeps per run.
    pub fn new(rate_hz: f64, capacity: usize) -> Self {
        let period_ns = (1e9 / rate_hz).round().max(1.0) as u64;
        Self {
            period_ns,
            e2e: Latency::new(),
            hops: Default::default(),
            seq: SeqTracker::default(),
            deadline_misses: 0,
            jitter: Jitter::new(period_ns, capacity),
        }
    }

    /// One estimate (or sample) received at `now_ns`; `counter` is its
    /// position in its stream (1-based, as `imu_count`).
    pub fn observe(&mut self, h: &Header, counter: u64, now_ns: u64) {
        self.seq.observe(counter);
        let e2e = now_ns.saturating_sub(h.acquired_ns);
        self.e2e.record_ns(e2e);
        if e2e > self.period_ns {
            self.deadline_misses += 1;
        }
        let mut prev = h.acquired_ns;
        for (i, &t) in h.hop_ns.iter().enumerate() {
            if t != 0 {
                self.hops[i].record_ns(t.saturating_sub(prev));
                prev = t;
            }
        }
        self.hops[HOPS].record_ns(now_ns.saturating_sub(prev));
        self.jitter
            .observe(h.acquired_ns, counter.saturating_sub(1));
    }

    /// Counts a sample for loss accounting only (during warm-up).
    pub fn observe_counter_only(&mut self, counter: u64) {
        let received = self.seq.received;
        let lost = self.seq.lost;
        self.seq.observe(counter);
        // warm-up samples are not part of the measurement
        self.seq.received = received;
        self.seq.lost = lost;
    }

    /// Ends one run (a round of an A/B/A/B series).
    pub fn finish_run(&mut self) {
        self.seq.restart();
        self.jitter.finish_run();
    }

    pub fn hop_percentiles(&self) -> Vec<(&'static str, Percentiles)> {
        HOP_NAMES
            .iter()
            .zip(&self.hops)
            .filter(|(_, h)| h.count() > 0)
            .map(|(n, h)| (*n, h.percentiles()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_distribution() {
        let mut l = Latency::new();
        for us in 1..=1000u64 {
            l.record_ns(us * 1000);
        }
        let p = l.percentiles();
        assert_eq!(p.count, 1000);
        // 3 significant digits: within 0.1 %
        assert!((p.p50_us - 500.0).abs() <= 0.5, "{p:?}");
        assert!((p.p99_us - 990.0).abs() <= 1.0, "{p:?}");
        assert!((p.p999_us - 999.0).abs() <= 1.0, "{p:?}");
        assert!((p.max_us - 1000.0).abs() <= 1.0, "{p:?}");
    }

    #[test]
    fn empty_histogram_is_nan_not_zero() {
        let p = Latency::new().percentiles();
        assert_eq!(p.count, 0);
        assert!(p.p50_us.is_nan() && p.max_us.is_nan());
    }

    #[test]
    fn one_outlier_moves_max_and_p999_but_not_p50() {
        let mut l = Latency::new();
        for _ in 0..10_000 {
            l.record_ns(20_000);
        }
        l.record_ns(5_000_000);
        let p = l.percentiles();
        assert!((p.p50_us - 20.0).abs() < 0.1);
        assert!((p.p999_us - 20.0).abs() < 0.1);
        assert!((p.max_us - 5000.0).abs() < 5.0);
    }

    #[test]
    fn gaps_count_as_lost_and_restart_forgets_position() {
        let mut s = SeqTracker::default();
        for c in [5, 6, 9, 10, 10, 8, 11] {
            s.observe(c);
        }
        assert_eq!(s.lost, 2); // 7, 8 missing when 9 came
        assert_eq!(s.out_of_order, 2); // the second 10, the late 8
        assert_eq!(s.received, 7);
        s.restart();
        s.observe(1);
        s.observe(2);
        assert_eq!(s.lost, 2);
    }

    #[test]
    fn jitter_is_lateness_against_the_best_wake() {
        let period = 5_000_000;
        let mut j = Jitter::new(period, 16);
        let t0 = 1_000_000_000;
        let late_us = [10u64, 3, 50, 3, 3, 200, 3, 3];
        for (k, l) in late_us.iter().enumerate() {
            j.observe(t0 + k as u64 * period + l * 1000, k as u64);
        }
        j.finish_run();
        let p = j.hist.percentiles();
        assert_eq!(p.count, 8);
        assert!((p.p50_us - 0.0).abs() < 0.01, "{p:?}");
        assert!((p.max_us - 197.0).abs() < 0.5, "{p:?}");
    }

    #[test]
    fn jitter_stops_at_capacity_without_allocating() {
        let mut j = Jitter::new(1000, 4);
        for k in 0..10 {
            j.observe(1_000_000 + k * 1000, k);
        }
        assert_eq!(j.offsets.len(), 4);
        assert_eq!(j.offsets.capacity(), 4);
    }

    #[test]
    fn recorder_splits_hops_and_counts_deadline_misses() {
        let mut r = Recorder::new(200.0, 16);
        let mut h = Header {
            acquired_ns: 1_000_000,
            ..Default::default()
        };
        h.hop_ns = [1_002_000, 1_010_000, 0, 1_030_000];
        r.observe(&h, 1, 1_040_000);
        let hops = r.hop_percentiles();
        let names: Vec<_> = hops.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, ["acquire", "project", "fuse", "deliver"]);
        let us: Vec<_> = hops.iter().map(|(_, p)| p.p50_us.round()).collect();
        assert_eq!(us, [2.0, 8.0, 20.0, 10.0]);
        assert_eq!(r.e2e.percentiles().p50_us.round(), 40.0);
        assert_eq!(r.deadline_misses, 0);
        // 6 ms > one 5 ms period
        h.acquired_ns = 10_000_000;
        h.hop_ns = [0; HOPS];
        r.observe(&h, 2, 16_000_000);
        assert_eq!(r.deadline_misses, 1);
    }

    #[test]
    fn warm_up_samples_set_position_but_are_not_counted() {
        let mut r = Recorder::new(200.0, 16);
        r.observe_counter_only(3);
        r.observe_counter_only(5);
        assert_eq!((r.seq.received, r.seq.lost), (0, 0));
        r.observe(&Header::default(), 7, 1);
        assert_eq!((r.seq.received, r.seq.lost), (1, 1));
    }
}
