//! Real-time pacing with absolute deadlines (clock_nanosleep TIMER_ABSTIME):
//! sleeping to a deadline computed from the start never accumulates the
//! wake-up latency of the previous samples, so the rate does not drift.

use crate::wire::monotonic_ns;

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns`. Returns false when a
/// signal interrupted the sleep (the caller checks its stop flag).
pub fn sleep_until_ns(deadline_ns: u64) -> bool {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: `ts` is a valid timespec; no remaining-time out-parameter with TIMER_ABSTIME.
    let r = unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    };
    r != libc::EINTR
}

/// Maps sensor time to CLOCK_MONOTONIC deadlines at `speed` × real time.
#[derive(Debug, Clone)]
pub struct Pacer {
    speed: f64,
    origin: Option<(f64, u64)>,
    /// Largest lateness of a wake-up against its deadline since the last `take_jitter`, ns.
    jitter_max_ns: u64,
}

impl Pacer {
    pub fn new(speed: f64) -> Self {
        Self {
            speed,
            origin: None,
            jitter_max_ns: 0,
        }
    }

    /// The deadline of a sample stamped `t_s` (the first sample is due now).
    pub fn deadline_ns(&mut self, t_s: f64) -> u64 {
        let (t0, m0) = *self.origin.get_or_insert_with(|| (t_s, monotonic_ns()));
        let dt = ((t_s - t0) / self.speed).max(0.0);
        m0 + (dt * 1e9) as u64
    }

    /// Sleeps until the deadline of `t_s`; false when interrupted by a signal.
    pub fn wait_for(&mut self, t_s: f64) -> bool {
        let d = self.deadline_ns(t_s);
        if monotonic_ns() < d {
            if !sleep_until_ns(d) {
                return false;
            }
            let late = monotonic_ns().saturating_sub(d);
            self.jitter_max_ns = self.jitter_max_ns.max(late);
        }
        true
    }

    /// Restarts the time origin (after a pause, e.g. waiting for the chain).
    pub fn rebase(&mut self) {
        self.origin = None;
    }

    pub fn take_jitter_ns(&mut self) -> u64 {
        std::mem::take(&mut self.jitter_max_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_are_absolute_from_the_first_sample() {
        let mut p = Pacer::new(2.0);
        let d0 = p.deadline_ns(10.0);
        let d1 = p.deadline_ns(11.0);
        assert_eq!(d1 - d0, 500_000_000);
        let d2 = p.deadline_ns(12.0);
        assert_eq!(d2 - d0, 1_000_000_000);
    }

    #[test]
    fn paced_sleep_reaches_the_deadline() {
        let mut p = Pacer::new(1.0);
        let start = monotonic_ns();
        assert!(p.wait_for(0.0));
        assert!(p.wait_for(0.02));
        assert!(monotonic_ns() - start >= 20_000_000);
    }
}
