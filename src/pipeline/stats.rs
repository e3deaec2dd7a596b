//! Per-stage counters: updated on the per-sample path with plain integer
//! arithmetic, turned into a [`StageStats`] once a second; and the fuse
//! stage's [`FilterHealth`] and its one-line summary.

use altifuse_pipeline::transport::{FilterHealth, StageStats};
use altifuse_pipeline::wire::{monotonic_ns, Header};
use altifuse_stages::{Consistency, Fuse, FuseCounters};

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

/// Splits the samples missing from a stream a consumer receives (gaps in
/// its counter, as [`GapCounter`] finds them) into those it lost itself
/// (its subscriber queue overflowed: the publisher dropped its oldest) and
/// those that never reached it (lost upstream: a stage restarted, or
/// dropped them). Both used to be reported as lost by the consumer.
///
/// An overflow leaves the queue full, and it stays full until the consumer
/// receives: the sample after such a gap comes with `buffer − 1` more
/// behind it, all received before the queue is empty again. So a gap with
/// fewer behind it in its drain (the receives up to the first that finds
/// the queue empty) is upstream's; one with as many may be either, and is
/// counted as the consumer's. Allocates nothing after [`LossSplit::new`].
#[derive(Debug)]
pub struct LossSplit {
    gaps: GapCounter,
    buffer: u64,
    /// Samples received in this drain.
    position: u64,
    /// This drain's gaps not yet decided: (position of the sample after it, missing).
    open: std::collections::VecDeque<(u64, u64)>,
    /// Missing samples this consumer lost itself (or may have).
    pub own: u64,
    /// Missing samples that never reached it.
    pub upstream: u64,
}

impl LossSplit {
    /// `buffer`: the subscriber's queue, in samples.
    pub fn new(buffer: usize) -> Self {
        let buffer = buffer.max(1);
        Self {
            gaps: GapCounter::default(),
            buffer: buffer as u64,
            position: 0,
            // a gap is decided `buffer` samples after it at the latest: at
            // most one open gap per sample in between
            open: std::collections::VecDeque::with_capacity(buffer),
            own: 0,
            upstream: 0,
        }
    }

    /// A sample numbered `count` (1, 2, 3, … per run) was received.
    #[inline]
    pub fn received(&mut self, count: u64) {
        let (missing, _) = self.gaps.observe(count);
        if missing > 0 {
            self.open.push_back((self.position, missing));
        }
        self.position += 1;
        while let Some(&(p, m)) = self.open.front() {
            if self.position - p < self.buffer {
                break;
            }
            // `buffer` samples from the gap on: the queue may have been full
            self.own += m;
            self.open.pop_front();
        }
    }

    /// A receive found the queue empty: the drain ends, and the gaps still
    /// open had too few samples behind them to be this consumer's.
    #[inline]
    pub fn drained(&mut self) {
        while let Some((_, m)) = self.open.pop_front() {
            self.upstream += m;
        }
        self.position = 0;
    }

    /// Every missing sample, decided or not.
    pub fn lost(&self) -> u64 {
        self.own + self.upstream + self.open.iter().map(|g| g.1).sum::<u64>()
    }
}

/// How far the clock must go back for a new run, s.
pub const NEW_RUN_BACK_S: f64 = 1.0;

/// A new run of the source: acquire restarted (its `seq` starts again) and
/// the source's clock with it (a simulator or a replay starts again at its
/// beginning). A stage's state belongs to the old run then: a filter would
/// reject every sample as going back in time until the new run's clock
/// passed the old one's. A device whose clock goes on (an Xsens' sample
/// time) is not a new run, and the filter carries on across the restart.
/// The clock must go back by more than [`NEW_RUN_BACK_S`], so that samples
/// a lossy merge releases slightly out of order are never taken for one.
///
/// A sample released late (a stalled stage's backlog, after fuse's merge
/// skipped that input) has its `seq` and its clock behind too, by as long
/// as the stall; what tells it from a new run is `acquired_ns`, acquire's
/// CLOCK_MONOTONIC stamp, which goes on across processes: a late sample
/// was acquired before the one seen last, a new run's first sample after
/// every sample of the run before (the new acquire starts once the old
/// one is gone).
#[derive(Debug, Clone, Copy, Default)]
pub struct NewRun {
    last_seq: u64,
    last_t: f64,
    /// The latest acquisition seen: a late sample does not move it back.
    last_acquired_ns: u64,
}

impl NewRun {
    /// Does the sample with header `h` begin a new run?
    #[inline]
    pub fn observe(&mut self, h: &Header) -> bool {
        let new = self.last_seq != 0
            && h.seq <= self.last_seq
            && h.acquired_ns > self.last_acquired_ns
            && h.sensor_time_s < self.last_t - NEW_RUN_BACK_S;
        self.last_seq = h.seq;
        self.last_t = h.sensor_time_s;
        self.last_acquired_ns = self.last_acquired_ns.max(h.acquired_ns);
        new
    }
}

/// Logs that `stage` starts afresh on a new run of the source.
pub fn log_new_run(stage: &str, t_s: f64) {
    tracing::info!(
        stage,
        t_s,
        "acquire restarted and its source's clock with it: a new run, the stage starts afresh"
    );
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

/// One line on what the filter did: barometer samples fused and rejected by
/// the innovation gate, re-openings, zero-velocity updates, rest, resets.
pub fn filter_line(c: &FuseCounters, nis: &Consistency) -> String {
    let mut line = format!(
        "filter: {} fused, {} rejected by the gate",
        crate::counted(c.baro_fused, "barometer sample", "barometer samples"),
        c.baro_rejected
    );
    match c.gate_reopens {
        0 => {}
        1 => line += " (re-opened once)",
        n => line += &format!(" (re-opened {n} times)"),
    }
    if c.baro_without_imu > 0 {
        line += &format!(
            ", {} not fused (before the IMU began, or more than {} s past the last IMU sample)",
            c.baro_without_imu,
            altifuse_stages::fuse::BARO_AHEAD_S
        );
    }
    if c.baro_invalid > 0 {
        line += &format!(", {} invalid", c.baro_invalid);
    }
    let rest = if c.imu_samples > 0 {
        100.0 * c.stationary_samples as f64 / c.imu_samples as f64
    } else {
        0.0
    };
    line += &format!(
        "; {}, at rest {rest:.0} % of IMU samples",
        crate::counted(c.zupts, "zero-velocity update", "zero-velocity updates")
    );
    if c.accel_invalid > 0 {
        line += &format!(
            "; {} not integrated",
            crate::counted(c.accel_invalid, "IMU sample", "IMU samples")
        );
    }
    if c.time_gaps > 0 {
        line += &format!(
            "; {}",
            crate::counted(c.time_gaps, "IMU time gap", "IMU time gaps")
        );
    }
    if c.time_backwards > 0 {
        line += &format!(
            "; {} not increasing",
            crate::counted(c.time_backwards, "IMU timestamp", "IMU timestamps")
        );
    }
    if c.filter_resets > 0 {
        line += &format!(
            "; {}",
            crate::counted(c.filter_resets, "filter reset", "filter resets")
        );
    }
    if let Some(mean) = nis.mean_nis() {
        line += &format!("; barometer innovations: mean NIS {mean:.2}");
        let part = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
        line += &format!(
            " (in motion {}, at rest {})",
            part(nis.mean_nis_moving()),
            part(nis.mean_nis_at_rest())
        );
        if mean > 2.0 {
            line += &format!(
                " (more than the noise model expects: the height std is optimistic, √NIS = {:.1})",
                mean.sqrt()
            );
        }
    }
    line
}

/// The fuse stage's once-a-second [`FilterHealth`] report.
pub fn filter_health(f: &Fuse, now_ns: u64) -> FilterHealth {
    let c = f.counters();
    let [(sm, nm), (sr, nr)] = f.consistency().parts();
    FilterHealth {
        at_ns: now_ns,
        pid: std::process::id(),
        _reserved: 0,
        imu_samples: c.imu_samples,
        stationary_samples: c.stationary_samples,
        zupts: c.zupts,
        baro_fused: c.baro_fused,
        baro_rejected: c.baro_rejected,
        baro_invalid: c.baro_invalid,
        baro_without_imu: c.baro_without_imu,
        gate_reopens: c.gate_reopens,
        accel_invalid: c.accel_invalid,
        time_gaps: c.time_gaps,
        time_backwards: c.time_backwards,
        filter_resets: c.filter_resets,
        nis_sum_moving: sm,
        nis_count_moving: nm,
        nis_sum_at_rest: sr,
        nis_count_at_rest: nr,
        baro_noise_std_m: f.baro_noise_var().sqrt(),
    }
}

/// A [`FilterHealth`] report read back as the counters and the NIS it carries.
pub fn from_health(h: &FilterHealth) -> (FuseCounters, Consistency) {
    (
        FuseCounters {
            imu_samples: h.imu_samples,
            stationary_samples: h.stationary_samples,
            zupts: h.zupts,
            baro_fused: h.baro_fused,
            baro_rejected: h.baro_rejected,
            baro_invalid: h.baro_invalid,
            baro_without_imu: h.baro_without_imu,
            gate_reopens: h.gate_reopens,
            accel_invalid: h.accel_invalid,
            time_gaps: h.time_gaps,
            time_backwards: h.time_backwards,
            filter_resets: h.filter_resets,
        },
        Consistency::from_parts([
            (h.nis_sum_moving, h.nis_count_moving),
            (h.nis_sum_at_rest, h.nis_count_at_rest),
        ]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(seq: u64, t: f64, acquired_ms: u64) -> Header {
        Header {
            seq,
            sensor_time_s: t,
            acquired_ns: acquired_ms * 1_000_000,
            ..Header::default()
        }
    }

    #[test]
    fn a_gap_is_the_consumers_only_when_its_queue_may_have_been_full() {
        let mut s = LossSplit::new(4);
        // 1 2 | 5 6 | : 2 lost upstream (only 2 samples behind the gap)
        for c in [1, 2] {
            s.received(c);
        }
        s.drained();
        for c in [5, 6] {
            s.received(c);
        }
        s.drained();
        assert_eq!((s.own, s.upstream), (0, 2));
        // 10 11 12 13 | : 3 missing with a full queue's worth behind the
        // gap: the publisher may have dropped them for this consumer
        for c in [10, 11, 12, 13] {
            s.received(c);
        }
        assert_eq!((s.own, s.upstream), (3, 2));
        s.drained();
        // two gaps in one drain: the first has 4 behind it, the second 2
        for c in [15, 16, 18, 19] {
            s.received(c);
        }
        assert_eq!(s.lost(), 3 + 2 + 1 + 1);
        s.drained();
        assert_eq!((s.own, s.upstream), (4, 3));
        // a restarted producer numbers from 1 again: no gap
        s.received(1);
        s.drained();
        assert_eq!(s.lost(), 7);
    }

    #[test]
    fn a_late_sample_is_not_a_new_run_and_a_restart_is() {
        let mut r = NewRun::default();
        // 20 s of a run, acquired in real time
        for k in 1..=4000u64 {
            assert!(!r.observe(&h(k, k as f64 * 0.005, 5 * k)));
        }
        // a stalled stage's backlog of 2 s ago, released after the rest:
        // seq and clock back by 2 s, acquired before what came last
        for k in 3600..3700u64 {
            assert!(!r.observe(&h(k, k as f64 * 0.005, 5 * k)));
        }
        assert!(!r.observe(&h(4001, 20.005, 20_005)));
        // acquire restarted with its clock: seq and time start again, acquired after
        assert!(r.observe(&h(1, 0.005, 20_300)));
        assert!(!r.observe(&h(2, 0.010, 20_305)));
        // a device whose clock goes on across a restart is not a new run
        let mut r = NewRun::default();
        assert!(!r.observe(&h(500, 100.0, 1000)));
        assert!(!r.observe(&h(1, 100.3, 1300)));
    }

    #[test]
    fn the_filter_line_names_what_happened_and_only_that() {
        let quiet = FuseCounters {
            imu_samples: 200,
            stationary_samples: 50,
            baro_fused: 10,
            zupts: 3,
            ..FuseCounters::default()
        };
        assert_eq!(
            filter_line(&quiet, &Consistency::default()),
            "filter: 10 barometer samples fused, 0 rejected by the gate; \
             3 zero-velocity updates, at rest 25 % of IMU samples"
        );
        let busy = FuseCounters {
            baro_rejected: 2,
            gate_reopens: 1,
            baro_invalid: 4,
            accel_invalid: 5,
            time_gaps: 6,
            time_backwards: 7,
            filter_resets: 8,
            ..quiet
        };
        assert_eq!(
            filter_line(&busy, &Consistency::default()),
            "filter: 10 barometer samples fused, 2 rejected by the gate (re-opened once), \
             4 invalid; 3 zero-velocity updates, at rest 25 % of IMU samples; 5 IMU samples \
             not integrated; 6 IMU time gaps; 7 IMU timestamps not increasing; 8 filter resets"
        );
        // one of each: singular (it read "1 zero-velocity updates")
        let ones = FuseCounters {
            baro_fused: 1,
            zupts: 1,
            accel_invalid: 1,
            time_gaps: 1,
            time_backwards: 1,
            filter_resets: 1,
            ..quiet
        };
        assert_eq!(
            filter_line(&ones, &Consistency::default()),
            "filter: 1 barometer sample fused, 0 rejected by the gate; \
             1 zero-velocity update, at rest 25 % of IMU samples; 1 IMU sample \
             not integrated; 1 IMU time gap; 1 IMU timestamp not increasing; 1 filter reset"
        );
        // no IMU sample: no division by zero
        assert!(
            filter_line(&FuseCounters::default(), &Consistency::default()).contains("at rest 0 %")
        );
    }
}
