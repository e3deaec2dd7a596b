//! Per-stage counters: updated on the per-sample path with plain integer
//! arithmetic, turned into a [`StageStats`] once a second.

use altifuse_pipeline::transport::StageStats;
use altifuse_pipeline::wire::monotonic_ns;

pub const REPORT_PERIOD_NS: u64 = 1_000_000_000;

#[derive(Debug)]
pub struct Counters {
    stage: u32,
    started_ns: u64,
    pub next_report_ns: u64,
    last_report_ns: u64,
    last_out: u64,
    pub samples_in: u64,
    pub samples_out: u64,
    pub dropped: u64,
    pub flow_waits: u64,
    lat_sum_ns: u64,
    lat_n: u64,
    lat_max_ns: u64,
    pub jitter_max_ns: u64,
}

impl Counters {
    pub fn new(stage: u32) -> Self {
        let now = monotonic_ns();
        Self {
            stage,
            started_ns: now,
            next_report_ns: now + REPORT_PERIOD_NS,
            last_report_ns: now,
            last_out: 0,
            samples_in: 0,
            samples_out: 0,
            dropped: 0,
            flow_waits: 0,
            lat_sum_ns: 0,
            lat_n: 0,
            lat_max_ns: 0,
            jitter_max_ns: 0,
        }
    }

    /// One output published at `published_ns` for a sample acquired at `acquired_ns`.
    #[inline]
    pub fn output(&mut self, acquired_ns: u64, published_ns: u64) {
        self.samples_out += 1;
        let l = published_ns.saturating_sub(acquired_ns);
        self.lat_sum_ns += l;
        self.lat_n += 1;
        self.lat_max_ns = self.lat_max_ns.max(l);
    }

    pub fn due(&self, now_ns: u64) -> bool {
        now_ns >= self.next_report_ns
    }

    /// The report for the period that ends now; resets the period.
    pub fn report(&mut self, now_ns: u64) -> StageStats {
        let period_s = (now_ns - self.last_report_ns) as f64 * 1e-9;
        let s = StageStats {
            stage: self.stage,
            pid: std::process::id(),
            at_ns: now_ns,
            uptime_s: (now_ns - self.started_ns) as f64 * 1e-9,
            samples_in: self.samples_in,
            samples_out: self.samples_out,
            dropped: self.dropped,
            rate_hz: if period_s > 0.0 {
                (self.samples_out - self.last_out) as f64 / period_s
            } else {
                0.0
            },
            latency_mean_us: if self.lat_n > 0 {
                self.lat_sum_ns as f64 / self.lat_n as f64 * 1e-3
            } else {
                0.0
            },
            latency_max_us: self.lat_max_ns as f64 * 1e-3,
            jitter_max_us: self.jitter_max_ns as f64 * 1e-3,
            flow_waits: self.flow_waits,
        };
        self.last_report_ns = now_ns;
        self.last_out = self.samples_out;
        self.lat_sum_ns = 0;
        self.lat_n = 0;
        self.lat_max_ns = 0;
        self.jitter_max_ns = 0;
        while self.next_report_ns <= now_ns {
            self.next_report_ns += REPORT_PERIOD_NS;
        }
        s
    }
}

/// Counts samples missing from a stream numbered 1, 2, 3, … (a header
/// counter); a counter going backwards means the producer restarted.
#[derive(Debug, Default, Clone, Copy)]
pub struct GapCounter {
    last: u64,
}

impl GapCounter {
    /// Returns (missing samples, restarted).
    #[inline]
    pub fn observe(&mut self, count: u64) -> (u64, bool) {
        let r = if count > self.last + 1 && self.last != 0 {
            (count - self.last - 1, false)
        } else if count <= self.last {
            (0, true)
        } else {
            (0, false)
        };
        self.last = count;
        r
    }
}

/// Logs a report (the once-a-second side of the stage loop).
pub fn log_report(name: &str, s: &StageStats) {
    tracing::debug!(
        stage = name,
        rate_hz = format_args!("{:.1}", s.rate_hz),
        out = s.samples_out,
        dropped = s.dropped,
        latency_mean_us = format_args!("{:.1}", s.latency_mean_us),
        latency_max_us = format_args!("{:.1}", s.latency_max_us),
        "stats"
    );
}
