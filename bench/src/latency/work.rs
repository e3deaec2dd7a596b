//! What every chain variant does, whatever its transport: the synthetic
//! 200 Hz acquisition (absolute deadlines), the real stage values from
//! `altifuse_stages`, and the small OS helpers (pinning, sleeping, clocks).
//!
//! Only the transport differs between the UDS, crossbeam and bench-iceoryx2
//! chains; this module is the part they share, so the comparison is fair.

use altifuse_pipeline::wire::{
    monotonic_ns, BaroHeight, BaroSample, HeightEstimate, ImuSample, VerticalAccel, BARO_MOBILE,
    HOP_ACQUIRE, HOP_BAROCORR, HOP_FUSE, HOP_PROJECT,
};
use altifuse_pipeline::Config;
use altifuse_stages::merge::Merged;
use altifuse_stages::{BaroCorrect, Fuse, FuseInput, InOrder, Project, Sequencer, Stage};

/// One mobile-barometer sample every this many IMU samples (25 Hz at 200 Hz).
pub const BARO_EVERY: u64 = 8;

/// What acquire emits at one tick.
#[derive(Debug, Clone, Copy)]
pub enum Acquired {
    Imu(ImuSample),
    Baro(BaroSample),
}

/// The acquisition schedule: IMU at `rate_hz` on absolute deadlines, a
/// mobile barometer sample after every [`BARO_EVERY`]-th IMU sample.
#[derive(Debug)]
pub struct Acquisition {
    seq: Sequencer,
    period_ns: u64,
    t0_ns: u64,
    k: u64,
}

impl Acquisition {
    pub fn new(rate_hz: f64, t0_ns: u64) -> Self {
        Self {
            seq: Sequencer::new(),
            period_ns: period_ns(rate_hz),
            t0_ns,
            k: 0,
        }
    }

    /// When the next IMU sample is due (CLOCK_MONOTONIC ns).
    pub fn next_deadline_ns(&self) -> u64 {
        self.t0_ns + self.k * self.period_ns
    }

    /// Sleeps until the next sample is due, then emits it (and a baro sample
    /// when one is due) through `emit`. A late wake-up does not shift the
    /// schedule: the following deadlines stay where they were (catch-up).
    /// With `spin_lead_ns` > 0 the timer fires that much early and the
    /// rest is spun (the hybrid wait strategy: less wake-up jitter).
    pub fn tick(&mut self, spin_lead_ns: u64, mut emit: impl FnMut(Acquired)) {
        let due = self.next_deadline_ns();
        sleep_until_ns(due.saturating_sub(spin_lead_ns));
        while spin_lead_ns > 0 && monotonic_ns() < due {
            std::hint::spin_loop();
        }
        let now = monotonic_ns();
        let t_s = self.k as f64 * self.period_ns as f64 * 1e-9;
        let mut imu = ImuSample {
            accel_mps2: [0.01, -0.02, 9.81 + 0.001 * (self.k % 7) as f64],
            gyro_rps: [0.001, 0.0, -0.001],
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            has_orientation: 1,
            ..Default::default()
        };
        imu.header.sensor_time_s = t_s;
        imu.header.acquired_ns = now;
        self.seq.stamp_imu(&mut imu);
        imu.header.hop_ns[HOP_ACQUIRE] = monotonic_ns();
        emit(Acquired::Imu(imu));
        self.k += 1;
        if self.k.is_multiple_of(BARO_EVERY) {
            let mut b = BaroSample {
                pressure_pa: 101_325.0 - 0.01 * (self.k % 13) as f64,
                temperature_c: 21.0,
                source: BARO_MOBILE,
                ..Default::default()
            };
            b.header.sensor_time_s = t_s;
            b.header.acquired_ns = now;
            self.seq.stamp_baro(&mut b);
            b.header.hop_ns[HOP_ACQUIRE] = monotonic_ns();
            emit(Acquired::Baro(b));
        }
    }
}

pub fn period_ns(rate_hz: f64) -> u64 {
    (1e9 / rate_hz).round().max(1.0) as u64
}

/// The three downstream stages, the real values from `altifuse_stages`.
pub struct Stages {
    pub project: Project,
    pub barocorr: BaroCorrect,
    pub fuse: FuseMerge,
}

impl Stages {
    pub fn new() -> Self {
        let cfg = Config::default();
        Self {
            project: Project::new(&cfg.calibration, &cfg.orientation),
            barocorr: BaroCorrect::new(&cfg.barometer),
            fuse: FuseMerge::new(&cfg),
        }
    }
}

impl Default for Stages {
    fn default() -> Self {
        Self::new()
    }
}

/// project: IMU → vertical acceleration, stamps its hop.
pub fn project(p: &mut Project, s: &ImuSample, out: &mut VerticalAccel) -> bool {
    let ok = p.process(s, out);
    out.header.hop_ns[HOP_PROJECT] = monotonic_ns();
    ok
}

/// barocorr: barometer → height, stamps its hop.
pub fn barocorr(b: &mut BaroCorrect, s: &BaroSample, out: &mut BaroHeight) -> bool {
    let ok = b.process(s, out);
    out.header.hop_ns[HOP_BAROCORR] = monotonic_ns();
    ok
}

/// fuse with its two inputs merged in acquisition order, as the daemon does.
pub struct FuseMerge {
    fuse: Fuse,
    order: InOrder<VerticalAccel, BaroHeight>,
}

impl FuseMerge {
    pub fn new(cfg: &Config) -> Self {
        Self {
            fuse: Fuse::new(&cfg.filter),
            order: InOrder::new(256),
        }
    }

    pub fn push_vertical(&mut self, v: VerticalAccel) {
        self.order.push_a(v);
    }

    pub fn push_height(&mut self, h: BaroHeight) {
        self.order.push_b(h);
    }

    /// Releases what is ready in acquisition order; calls `emit` per estimate.
    pub fn drain(&mut self, mut emit: impl FnMut(&HeightEstimate)) {
        let mut out = HeightEstimate::default();
        while let Some(m) = self.order.pop(|v| v.header, |h| h.header) {
            let input = match m {
                Merged::A(v) => FuseInput::Vertical(v),
                Merged::B(h) => FuseInput::Baro(h),
            };
            if self.fuse.process(&input, &mut out) {
                out.header.hop_ns[HOP_FUSE] = monotonic_ns();
                emit(&out);
            }
        }
    }
}

/// Sleeps until `deadline_ns` on CLOCK_MONOTONIC (absolute, so no drift).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: plain syscall on a timespec we own; EINTR just returns early,
    // which the callers tolerate (they re-check the clock).
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    };
}

/// Pins the calling thread to `core`, or lets it run on every core (None);
/// false when the kernel refused.
pub fn pin_current(core: Option<usize>) -> bool {
    match core {
        Some(id) => core_affinity::set_for_current(core_affinity::CoreId { id }),
        None => {
            // SAFETY: a zeroed cpu_set_t is valid; CPU_SET stays in bounds for
            // ids below CPU_SETSIZE; sched_setaffinity(0) is the calling thread.
            unsafe {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                let n = online_cores();
                for i in 0..n.min(libc::CPU_SETSIZE as usize) {
                    libc::CPU_SET(i, &mut set);
                }
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
            }
        }
    }
}

/// The calling thread's kernel id (for /proc/self/task/<tid>/stat).
pub fn gettid() -> i32 {
    // SAFETY: gettid has no preconditions.
    unsafe { libc::gettid() }
}

/// Views a plain `#[repr(C)]` wire struct as bytes (for the socket baseline).
pub fn as_bytes<T: Copy>(v: &T) -> &[u8] {
    // SAFETY: T is one of the padding-free, Copy wire types (their size
    // assertions in altifuse_pipeline::wire add up field by field).
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), std::mem::size_of::<T>()) }
}

/// Mutable byte view of a wire struct, to read one from a socket.
pub fn as_bytes_mut<T: Copy>(v: &mut T) -> &mut [u8] {
    // SAFETY: as in `as_bytes`; every bit pattern of the wire types' fields
    // (integers and floats) is a valid value.
    unsafe { std::slice::from_raw_parts_mut((v as *mut T).cast::<u8>(), std::mem::size_of::<T>()) }
}

/// Cores online (not the ones this thread may use now, which pinning narrows).
pub fn online_cores() -> usize {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    n.max(1) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn acquisition_stamps_counts_and_baro_every_eighth() {
        let mut a = Acquisition::new(100_000.0, monotonic_ns());
        let mut imu = 0;
        let mut baro = 0;
        let mut last_seq = 0;
        for _ in 0..16 {
            a.tick(0, |x| match x {
                Acquired::Imu(s) => {
                    imu += 1;
                    assert_eq!(s.header.imu_count, imu);
                    assert!(s.header.seq > last_seq);
                    last_seq = s.header.seq;
                    assert!(s.header.hop_ns[HOP_ACQUIRE] >= s.header.acquired_ns);
                }
                Acquired::Baro(s) => {
                    baro += 1;
                    assert_eq!(s.header.baro_count, baro);
                    last_seq = s.header.seq;
                }
            });
        }
        assert_eq!((imu, baro), (16, 2));
    }

    #[test]
    fn the_real_stages_give_one_estimate_per_imu_sample() {
        let mut st = Stages::new();
        let mut a = Acquisition::new(100_000.0, monotonic_ns());
        let mut n = 0;
        let mut va = VerticalAccel::default();
        let mut bh = BaroHeight::default();
        for _ in 0..32 {
            let mut got = Vec::new();
            a.tick(0, |x| got.push(x));
            for x in got {
                match x {
                    Acquired::Imu(s) => {
                        assert!(project(&mut st.project, &s, &mut va));
                        st.fuse.push_vertical(va);
                    }
                    Acquired::Baro(s) => {
                        assert!(barocorr(&mut st.barocorr, &s, &mut bh));
                        st.fuse.push_height(bh);
                    }
                }
                st.fuse.drain(|e| {
                    n += 1;
                    assert!(e.height_m.is_finite());
                    assert!(e.header.hop_ns[HOP_FUSE] >= e.header.hop_ns[HOP_PROJECT]);
                });
            }
        }
        assert_eq!(n, 32);
    }

    #[test]
    fn byte_views_round_trip() {
        let mut e = HeightEstimate {
            height_m: 1.5,
            ..Default::default()
        };
        e.header.seq = 7;
        let bytes = as_bytes(&e).to_vec();
        let mut back = HeightEstimate::default();
        as_bytes_mut(&mut back).copy_from_slice(&bytes);
        assert_eq!(back, e);
    }
}
