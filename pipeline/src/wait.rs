//! The stages' wait strategies (config `[stages] wait`, docs/LATENCY.md).
//!
//! `event`: sleep on the inputs' iceoryx2 listeners until a publisher
//! notifies. On a VM whose idle vCPU halts, every hand-off then pays the
//! wake-up of the receiver's core (~40–50 µs here).
//!
//! `hybrid`: the samples come on a schedule (acquire paces them), so a
//! receiver can be awake before its sample is published. It learns the
//! schedule from the samples' headers ([`Schedule`]: sensor time →
//! CLOCK_MONOTONIC), sleeps (ppoll on the listeners, so an unscheduled
//! sample still wakes it) until `margin` before the next sample is due,
//! then spins on the subscribers — yielding, so a producer sharing the core
//! runs — for at most `spin_limit` past the due time, and then falls back
//! to the event. The margin grows by the learned lateness of its own timer
//! wake-ups ([`Lateness`]), which on this VM is 50–130 µs (the host's own
//! timer slack, measured: it stays with SCHED_FIFO and cpu_dma_latency 0).
//! After publishing, a hybrid stage yields ([`StageWait::handoff`]) so a
//! receiver spinning on the same core runs before this stage's tail. A sample
//! is never lost (the inputs are the same subscribers) and nothing
//! deadlocks: the fallback is the event wait.
//!
//! Per-sample path: arithmetic, ppoll/clock_nanosleep, sched_yield and the
//! subscribers' own probes; nothing allocates, locks or logs.

use crate::config::{StagesConfig, WaitMode};
use crate::sources::sleep_until_ns;
use crate::transport::{stop_requested, WaitOutcome, Waiter};
use crate::wire::{monotonic_ns, Header};

/// Samples per block of the schedule's sliding minimum.
const BLOCK: u32 = 64;

/// The schedule of one stream: when its next sample is due on
/// CLOCK_MONOTONIC, learned from the headers.
///
/// acquire paces sample `t` (sensor time, s) to `origin + t / speed` and
/// never wakes early, so `acquired_ns − t / speed` over recent samples has
/// its minimum at the schedule's origin (a sliding minimum over two blocks
/// of [`BLOCK`] samples: a late wake-up never moves it, a new origin — a
/// restart, a pause — is followed within two blocks). The period is the
/// last step of the sensor time.
#[derive(Debug, Clone)]
pub struct Schedule {
    speed: f64,
    n: u32,
    cur_min: i64,
    prev_min: i64,
    last_s_ns: Option<i64>,
    period_ns: i64,
}

impl Schedule {
    pub fn new(speed: f64) -> Self {
        Self {
            speed: if speed.is_finite() && speed > 0.0 {
                speed
            } else {
                1.0
            },
            n: 0,
            cur_min: i64::MAX,
            prev_min: i64::MAX,
            last_s_ns: None,
            period_ns: 0,
        }
    }

    fn reset(&mut self) {
        *self = Self::new(self.speed);
    }

    /// A sample of this stream was received.
    pub fn observe(&mut self, h: &Header) {
        if h.acquired_ns == 0 || !h.sensor_time_s.is_finite() {
            return;
        }
        let s_ns = (h.sensor_time_s * 1e9 / self.speed) as i64;
        if let Some(last) = self.last_s_ns {
            let d = s_ns - last;
            if d <= 0 {
                // time went backwards: acquire restarted (or a replay looped)
                self.reset();
            } else if d < 1_000_000_000 {
                self.period_ns = d;
            }
        }
        self.last_s_ns = Some(s_ns);
        let off = h.acquired_ns as i64 - s_ns;
        self.cur_min = self.cur_min.min(off);
        self.n += 1;
        if self.n >= BLOCK {
            self.prev_min = self.cur_min;
            self.cur_min = i64::MAX;
            self.n = 0;
        }
    }

    /// When the next sample is due (CLOCK_MONOTONIC ns), once known.
    pub fn next_due_ns(&self) -> Option<u64> {
        let origin = self.cur_min.min(self.prev_min);
        let last = self.last_s_ns?;
        if self.period_ns <= 0 || origin == i64::MAX {
            return None;
        }
        u64::try_from(origin + last + self.period_ns).ok()
    }
}

/// Lateness of the timer wake-ups: a decaying maximum (what the margin
/// adds) and a log2 histogram (what the exit report shows).
#[derive(Debug, Clone, Default)]
pub struct Lateness {
    hi_ns: u64,
    /// bucket i: lateness in [2^(i-1), 2^i) µs; bucket 0: < 1 µs
    pub hist: [u64; 16],
    pub max_ns: u64,
}

/// The learned lateness added to the margin at most, ns: the timer path
/// here is late by 50–250 µs; a wake-up later than this was a preemption,
/// which no margin fixes (it would only make every spin long for a while).
const LATENESS_CAP_NS: u64 = 250_000;

impl Lateness {
    pub fn record(&mut self, late_ns: u64) {
        // halves in ~22 wake-ups: a burst of late wakes widens the margin
        // for a while, a quiet spell narrows it again
        self.hi_ns = late_ns.max(self.hi_ns - (self.hi_ns >> 5));
        self.max_ns = self.max_ns.max(late_ns);
        self.hist[log2_bucket(late_ns)] += 1;
    }

    pub fn margin_ns(&self) -> u64 {
        self.hi_ns.min(LATENESS_CAP_NS)
    }

    /// The upper edge (µs) of the bucket holding quantile `q`.
    pub fn quantile_us(&self, q: f64) -> u64 {
        quantile_us(&self.hist, q)
    }
}

fn log2_bucket(ns: u64) -> usize {
    let us = ns / 1000;
    ((64 - us.leading_zeros()) as usize).min(15)
}

fn quantile_us(hist: &[u64; 16], q: f64) -> u64 {
    let total: u64 = hist.iter().sum();
    if total == 0 {
        return 0;
    }
    let want = (q * total as f64).ceil() as u64;
    let mut acc = 0;
    for (i, n) in hist.iter().enumerate() {
        acc += n;
        if acc >= want {
            return 1u64 << i;
        }
    }
    1 << 15
}

/// What the hybrid did (reported once, at the stage's exit).
#[derive(Debug, Clone, Default)]
pub struct WaitStats {
    /// Timer wake-ups before a due sample.
    pub timer_wakes: u64,
    /// Spins that saw their sample.
    pub spin_hits: u64,
    /// Spins that gave up (then the event).
    pub spin_misses: u64,
    /// Wakes by the event while sleeping toward a due time (an unscheduled sample).
    pub event_wakes: u64,
    /// How long a successful spin spun, log2 µs buckets as [`Lateness::hist`].
    pub spin_hist: [u64; 16],
}

/// One stage's wait, per `[stages] wait`.
#[derive(Debug, Clone)]
pub struct StageWait {
    mode: WaitMode,
    margin_ns: u64,
    spin_ns: u64,
    adaptive: bool,
    pub schedule: Schedule,
    pub lateness: Lateness,
    pub stats: WaitStats,
    /// The due time a spin was already spent on: never spin twice for one.
    spun_for: u64,
}

impl StageWait {
    /// `speed`: the real-time factor acquire paces at (replay speed, else 1).
    pub fn new(cfg: &StagesConfig, speed: f64) -> Self {
        Self {
            mode: cfg.wait,
            margin_ns: cfg.hybrid_margin_us * 1000,
            spin_ns: cfg.hybrid_spin_limit_us * 1000,
            adaptive: cfg.hybrid_adaptive,
            schedule: Schedule::new(speed),
            lateness: Lateness::default(),
            stats: WaitStats::default(),
            spun_for: 0,
        }
    }

    pub fn mode(&self) -> WaitMode {
        self.mode
    }

    /// Right after publishing: the hybrid yields the core, so a receiver
    /// spinning on this core takes the sample now rather than after this
    /// stage's own tail (notify, the drain's second pass, going to sleep).
    pub fn handoff(&self) {
        if self.mode == WaitMode::Hybrid {
            // SAFETY: plain syscall.
            unsafe { libc::sched_yield() };
        }
    }

    /// Process-wide settings the hybrid needs: a 1 ns timer slack (the
    /// default 50 µs would let every timed wake-up come up to 50 µs late).
    pub fn apply_process_settings(&self) -> bool {
        if self.mode != WaitMode::Hybrid {
            return true;
        }
        // SAFETY: plain prctl on the calling thread.
        unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) == 0 }
    }

    /// A sample of the stream this stage's schedule follows was received.
    pub fn observe(&mut self, h: &Header) {
        if self.mode == WaitMode::Hybrid {
            self.schedule.observe(h);
        }
    }

    fn margin_total_ns(&self) -> u64 {
        self.margin_ns
            + if self.adaptive {
                self.lateness.margin_ns()
            } else {
                0
            }
    }

    /// Waits until an input may have samples (`ready` probes them without
    /// receiving), `timeout_ms` passes (-1 = no limit) or a signal comes.
    /// `fds` are the inputs' listener descriptors, the ones `waiter` watches.
    pub fn wait(
        &mut self,
        waiter: &Waiter,
        fds: &[i32],
        timeout_ms: i32,
        mut ready: impl FnMut() -> bool,
    ) -> WaitOutcome {
        if self.mode == WaitMode::Event {
            return waiter.wait(timeout_ms);
        }
        if ready() {
            return WaitOutcome::Ready(0);
        }
        let now = monotonic_ns();
        let fallback_at = if timeout_ms < 0 {
            u64::MAX
        } else {
            now + timeout_ms as u64 * 1_000_000
        };
        // (waking by the learned arrival phase instead of the due time was
        // tried: it saved little CPU and, in the split placement, woke
        // project after its sample more often than not)
        if let Some(due) = self.schedule.next_due_ns() {
            if due != self.spun_for && due + self.spin_ns > now {
                let wake_at = due.saturating_sub(self.margin_total_ns());
                if wake_at > now {
                    let until = wake_at.min(fallback_at);
                    match ppoll(fds, until - now) {
                        PollOutcome::Events => {
                            self.stats.event_wakes += 1;
                            return WaitOutcome::Ready(0);
                        }
                        PollOutcome::Interrupted => return WaitOutcome::Interrupted,
                        PollOutcome::Timeout if until < wake_at => return WaitOutcome::Timeout,
                        PollOutcome::Timeout => {
                            self.stats.timer_wakes += 1;
                            self.lateness.record(monotonic_ns().saturating_sub(wake_at));
                        }
                    }
                }
                self.spun_for = due;
                let start = monotonic_ns();
                let give_up = due + self.spin_ns;
                loop {
                    if ready() {
                        self.stats.spin_hits += 1;
                        self.stats.spin_hist[log2_bucket(monotonic_ns().saturating_sub(start))] +=
                            1;
                        return WaitOutcome::Ready(0);
                    }
                    if stop_requested() {
                        return WaitOutcome::Interrupted;
                    }
                    if monotonic_ns() > give_up {
                        break;
                    }
                    // a stage sharing this core may be the one we wait for
                    // SAFETY: plain syscall.
                    unsafe { libc::sched_yield() };
                }
                self.stats.spin_misses += 1;
            }
        }
        let now = monotonic_ns();
        if fallback_at == u64::MAX {
            waiter.wait(-1)
        } else if now >= fallback_at {
            WaitOutcome::Timeout
        } else {
            waiter.wait(crate::transport::ms_until(now, fallback_at))
        }
    }

    /// acquire: sleeps until CLOCK_MONOTONIC reaches `deadline_ns`; the
    /// hybrid wakes `margin` early and spins the rest, so the sample is
    /// stamped and sent on time even when the timer wake-up is late.
    /// Returns the lateness against the deadline (ns), or None on a signal.
    pub fn pace_until(&mut self, deadline_ns: u64) -> Option<u64> {
        let now = monotonic_ns();
        if now >= deadline_ns {
            return Some(now - deadline_ns);
        }
        if self.mode == WaitMode::Event {
            if !sleep_until_ns(deadline_ns) {
                return None;
            }
            return Some(monotonic_ns().saturating_sub(deadline_ns));
        }
        let wake_at = deadline_ns.saturating_sub(self.margin_total_ns());
        if wake_at > now {
            if !sleep_until_ns(wake_at) {
                return None;
            }
            self.stats.timer_wakes += 1;
            self.lateness.record(monotonic_ns().saturating_sub(wake_at));
        }
        loop {
            let t = monotonic_ns();
            if t >= deadline_ns {
                return Some(t - deadline_ns);
            }
            if stop_requested() {
                return None;
            }
            // SAFETY: plain syscall.
            unsafe { libc::sched_yield() };
        }
    }

    /// One line for the stage's exit log.
    pub fn summary(&self) -> String {
        let s = &self.stats;
        format!(
            "wait {}: {} timer wakes (lateness p50 ≤ {} µs, p99 ≤ {} µs, max {} µs), \
             spins {} hit / {} missed (spin p50 ≤ {} µs, p99 ≤ {} µs), {} event wakes",
            self.mode.name(),
            s.timer_wakes,
            self.lateness.quantile_us(0.5),
            self.lateness.quantile_us(0.99),
            self.lateness.max_ns / 1000,
            s.spin_hits,
            s.spin_misses,
            quantile_us(&s.spin_hist, 0.5),
            quantile_us(&s.spin_hist, 0.99),
            s.event_wakes,
        )
    }
}

enum PollOutcome {
    Events,
    Timeout,
    Interrupted,
}

/// ppoll on up to 8 descriptors for `ns` (ns resolution, unlike epoll_wait's ms).
fn ppoll(fds: &[i32], ns: u64) -> PollOutcome {
    let mut p = [libc::pollfd {
        fd: -1,
        events: libc::POLLIN,
        revents: 0,
    }; 8];
    let n = fds.len().min(p.len());
    for (slot, fd) in p.iter_mut().zip(fds) {
        slot.fd = *fd;
    }
    let ts = libc::timespec {
        tv_sec: (ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: `p` holds n valid pollfd entries; `ts` lives across the call.
    let r = unsafe { libc::ppoll(p.as_mut_ptr(), n as libc::nfds_t, &ts, std::ptr::null()) };
    match r {
        0 => PollOutcome::Timeout,
        r if r > 0 => PollOutcome::Events,
        _ => PollOutcome::Interrupted,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(t_s: f64, acquired_ns: u64) -> Header {
        Header {
            sensor_time_s: t_s,
            acquired_ns,
            ..Header::default()
        }
    }

    #[test]
    fn schedule_follows_the_earliest_wake_not_the_late_ones() {
        let mut s = Schedule::new(1.0);
        assert_eq!(s.next_due_ns(), None);
        let origin = 1_000_000_000u64;
        // 5 ms period; wake-ups 3, 50, 10 µs late
        s.observe(&h(0.000, origin + 3_000));
        assert_eq!(s.next_due_ns(), None, "no period yet");
        s.observe(&h(0.005, origin + 5_000_000 + 50_000));
        assert_eq!(s.next_due_ns(), Some(origin + 10_000_000 + 3_000));
        s.observe(&h(0.010, origin + 10_000_000 + 10_000));
        assert_eq!(s.next_due_ns(), Some(origin + 15_000_000 + 3_000));
    }

    #[test]
    fn schedule_follows_a_new_origin_within_two_blocks_and_a_restart_at_once() {
        let mut s = Schedule::new(2.0);
        // speed 2: sensor 10 ms apart are 5 ms apart on the clock
        for k in 0..10u64 {
            s.observe(&h(k as f64 * 0.010, 1_000_000 + k * 5_000_000));
        }
        assert_eq!(s.next_due_ns(), Some(1_000_000 + 10 * 5_000_000));
        // a 1 s pause (flow control): the origin moves up 1 s
        for k in 10..(10 + 2 * BLOCK as u64 + 1) {
            s.observe(&h(k as f64 * 0.010, 1_001_000_000 + k * 5_000_000));
        }
        let k = 11 + 2 * BLOCK as u64;
        assert_eq!(s.next_due_ns(), Some(1_001_000_000 + k * 5_000_000));
        // time going backwards: start afresh
        s.observe(&h(0.0, 9_000_000_000));
        assert_eq!(s.next_due_ns(), None);
    }

    #[test]
    fn lateness_margin_rises_at_once_and_decays() {
        let mut l = Lateness::default();
        l.record(40_000);
        assert_eq!(l.margin_ns(), 40_000);
        for _ in 0..100 {
            l.record(1_000);
        }
        assert!(l.margin_ns() < 5_000, "{}", l.margin_ns());
        assert!(l.margin_ns() >= 1_000);
        assert_eq!(l.max_ns, 40_000);
        l.record(5_000_000);
        assert_eq!(l.margin_ns(), LATENESS_CAP_NS);
        // 100 wakes < 1 µs … ≤ 2 µs, one of 40 µs, one of 5 ms
        assert_eq!(l.quantile_us(0.5), 2);
        assert_eq!(l.quantile_us(1.0), 1 << 13);
    }

    #[test]
    fn hybrid_pacing_is_never_early() {
        let cfg = StagesConfig {
            wait: WaitMode::Hybrid,
            ..StagesConfig::default()
        };
        let mut w = StageWait::new(&cfg, 1.0);
        assert!(w.apply_process_settings());
        for _ in 0..5 {
            let d = monotonic_ns() + 2_000_000;
            let late = w.pace_until(d).expect("no signal");
            assert!(monotonic_ns() >= d);
            assert!(late < 1_000_000_000);
        }
        assert_eq!(w.stats.timer_wakes, 5);
    }
}
