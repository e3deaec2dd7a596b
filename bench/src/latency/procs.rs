//! The bench's own stage processes (hidden subcommand `latency-stage`):
//! the four stages over Unix sockets or over iceoryx2, and the raw
//! iceoryx2 hop's publisher. The parent spawns this same binary once per
//! stage; every process runs on the shared CLOCK_MONOTONIC schedule it is
//! given (`--start-ns`, `--end-ns`).

use std::io::{Read, Write};
use std::os::fd::FromRawFd;
use std::os::unix::net::UnixStream;
use std::time::Duration;

use anyhow::{bail, Result};

use altifuse_pipeline::wire::{
    monotonic_ns, BaroHeight, BaroSample, HeightEstimate, ImuSample, VerticalAccel, HOP_ACQUIRE,
};

use super::iox::{Hybrid, In, Namespace, Out, WaitStrategy, Wake, HYBRID_LEAD_NS};
use super::work::{
    as_bytes, as_bytes_mut, barocorr, period_ns, pin_current, project, Acquired, Acquisition,
    Stages, BARO_EVERY,
};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    Uds,
    Iox,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StageName {
    Acquire,
    Project,
    Barocorr,
    Fuse,
    /// The raw iceoryx2 hop's publisher (HeightEstimate at the rate).
    Hop,
}

#[derive(Debug, Clone, clap::Args)]
pub struct StageArgs {
    #[arg(long, value_enum)]
    pub transport: Transport,
    #[arg(long, value_enum)]
    pub stage: StageName,
    #[arg(long)]
    pub rate: f64,
    /// CLOCK_MONOTONIC ns of the first acquisition.
    #[arg(long)]
    pub start_ns: u64,
    /// CLOCK_MONOTONIC ns after which acquisition stops.
    #[arg(long)]
    pub end_ns: u64,
    #[arg(long)]
    pub core: Option<usize>,
    #[arg(long, value_enum, default_value = "event")]
    pub wait: WaitStrategy,
    #[arg(long, default_value = "")]
    pub iox_prefix: String,
    #[arg(long, default_value = "")]
    pub iox_root: String,
}

/// Service names of the bench's own chain (inside its private namespace).
pub const SVC_IMU: &str = "bench/imu";
pub const SVC_BARO: &str = "bench/baro";
pub const SVC_VERTICAL: &str = "bench/vertical";
pub const SVC_HEIGHT: &str = "bench/baro_height";
pub const SVC_FUSE_IN: &str = "bench/fuse_in";
pub const SVC_ESTIMATE: &str = "bench/estimate";

/// Downstream iceoryx2 stages give up this long after acquisition ended.
const LINGER_NS: u64 = 400_000_000;

pub fn run(a: StageArgs) -> Result<()> {
    // a refused pin is reported by the parent (it checks the affinity); run on
    pin_current(a.core);
    match a.transport {
        Transport::Uds => run_uds(&a),
        Transport::Iox => run_iox(&a),
    }
}

/// fd `n` handed over by the parent (it maps our sockets to 3, 4, 5).
fn inherited(n: i32) -> UnixStream {
    // SAFETY: the parent dup2'ed a socket onto fd n before exec; we own it now.
    unsafe { UnixStream::from_raw_fd(n) }
}

fn read_struct<T: Copy + Default>(s: &mut UnixStream) -> Option<T> {
    let mut v = T::default();
    s.read_exact(as_bytes_mut(&mut v)).ok().map(|_| v)
}

fn run_uds(a: &StageArgs) -> Result<()> {
    let mut st = Stages::new();
    match a.stage {
        StageName::Acquire => {
            let (mut imu, mut baro) = (inherited(3), inherited(4));
            let mut acq = Acquisition::new(a.rate, a.start_ns);
            while acq.next_deadline_ns() < a.end_ns {
                let mut ok = true;
                acq.tick(0, |x| {
                    ok &= match x {
                        Acquired::Imu(s) => imu.write_all(as_bytes(&s)).is_ok(),
                        Acquired::Baro(s) => baro.write_all(as_bytes(&s)).is_ok(),
                    }
                });
                if !ok {
                    bail!("acquire: downstream socket closed");
                }
            }
        }
        StageName::Project => {
            let (mut rx, mut tx) = (inherited(3), inherited(4));
            let mut out = VerticalAccel::default();
            while let Some(s) = read_struct::<ImuSample>(&mut rx) {
                if project(&mut st.project, &s, &mut out) && tx.write_all(as_bytes(&out)).is_err() {
                    break;
                }
            }
        }
        StageName::Barocorr => {
            let (mut rx, mut tx) = (inherited(3), inherited(4));
            let mut out = BaroHeight::default();
            while let Some(s) = read_struct::<BaroSample>(&mut rx) {
                if barocorr(&mut st.barocorr, &s, &mut out) && tx.write_all(as_bytes(&out)).is_err()
                {
                    break;
                }
            }
        }
        StageName::Fuse => {
            let (mut va, mut bh, mut tx) = (inherited(3), inherited(4), inherited(5));
            let mut open = [true, true];
            let mut fds = [
                libc::pollfd {
                    fd: 3,
                    events: libc::POLLIN,
                    revents: 0,
                },
                libc::pollfd {
                    fd: 4,
                    events: libc::POLLIN,
                    revents: 0,
                },
            ];
            while open[0] || open[1] {
                for (f, o) in fds.iter_mut().zip(open) {
                    f.fd = if o { f.fd.abs() } else { -f.fd.abs() };
                    f.revents = 0;
                }
                // SAFETY: two pollfd we own; a negative fd is ignored by poll.
                let n = unsafe { libc::poll(fds.as_mut_ptr(), 2, -1) };
                if n < 0 {
                    continue; // EINTR
                }
                if fds[0].revents != 0 {
                    match read_struct::<VerticalAccel>(&mut va) {
                        Some(v) => st.fuse.push_vertical(v),
                        None => open[0] = false,
                    }
                }
                if fds[1].revents != 0 {
                    match read_struct::<BaroHeight>(&mut bh) {
                        Some(h) => st.fuse.push_height(h),
                        None => open[1] = false,
                    }
                }
                let mut ok = true;
                st.fuse.drain(|e| ok &= tx.write_all(as_bytes(e)).is_ok());
                if !ok {
                    break;
                }
            }
        }
        StageName::Hop => bail!("the raw hop is an iceoryx2 baseline only"),
    }
    Ok(())
}

fn run_iox(a: &StageArgs) -> Result<()> {
    let ns = Namespace {
        prefix: a.iox_prefix.clone(),
        root: a.iox_root.clone(),
    };
    let node = ns.node(&format!("bench-{:?}", a.stage).to_lowercase())?;
    let period = period_ns(a.rate);
    let lead = if a.wait == WaitStrategy::Hybrid {
        HYBRID_LEAD_NS
    } else {
        0
    };
    let until = a.end_ns + LINGER_NS;
    let tick = Duration::from_millis(50);
    let mut st = Stages::new();
    match a.stage {
        StageName::Acquire => {
            let imu = Out::<ImuSample>::open(&node, SVC_IMU, SVC_IMU)?;
            let baro = Out::<BaroSample>::open(&node, SVC_BARO, SVC_BARO)?;
            let mut acq = Acquisition::new(a.rate, a.start_ns);
            while acq.next_deadline_ns() < a.end_ns {
                acq.tick(lead, |x| {
                    match x {
                        Acquired::Imu(s) => imu.send(&s),
                        Acquired::Baro(s) => baro.send(&s),
                    };
                });
            }
        }
        StageName::Hop => {
            let out = Out::<HeightEstimate>::open(&node, SVC_ESTIMATE, SVC_ESTIMATE)?;
            let mut acq = Acquisition::new(a.rate, a.start_ns);
            while acq.next_deadline_ns() < a.end_ns {
                acq.tick(lead, |x| {
                    if let Acquired::Imu(s) = x {
                        let mut e = HeightEstimate {
                            header: s.header,
                            ..Default::default()
                        };
                        e.header.hop_ns[HOP_ACQUIRE] = monotonic_ns();
                        out.send(&e);
                    }
                });
            }
        }
        StageName::Project => {
            let rx = In::<ImuSample>::open(&node, SVC_IMU)?;
            let wake = Wake::open(&node, SVC_IMU)?;
            let tx = Out::<VerticalAccel>::open(&node, SVC_VERTICAL, SVC_FUSE_IN)?;
            let mut h = Hybrid::new(period);
            let mut out = VerticalAccel::default();
            while monotonic_ns() < until {
                h.wait(a.wait, &wake, tick, || {
                    let mut any = false;
                    while let Some(s) = rx.try_recv() {
                        any = true;
                        if project(&mut st.project, &s, &mut out) {
                            tx.send(&out);
                        }
                    }
                    any
                });
                h.got(out.header.acquired_ns);
            }
        }
        StageName::Barocorr => {
            let rx = In::<BaroSample>::open(&node, SVC_BARO)?;
            let wake = Wake::open(&node, SVC_BARO)?;
            let tx = Out::<BaroHeight>::open(&node, SVC_HEIGHT, SVC_FUSE_IN)?;
            let mut h = Hybrid::new(period * BARO_EVERY);
            let mut out = BaroHeight::default();
            while monotonic_ns() < until {
                h.wait(a.wait, &wake, tick, || {
                    let mut any = false;
                    while let Some(s) = rx.try_recv() {
                        any = true;
                        if barocorr(&mut st.barocorr, &s, &mut out) {
                            tx.send(&out);
                        }
                    }
                    any
                });
                h.got(out.header.acquired_ns);
            }
        }
        StageName::Fuse => {
            let rv = In::<VerticalAccel>::open(&node, SVC_VERTICAL)?;
            let rb = In::<BaroHeight>::open(&node, SVC_HEIGHT)?;
            let wake = Wake::open(&node, SVC_FUSE_IN)?;
            let tx = Out::<HeightEstimate>::open(&node, SVC_ESTIMATE, SVC_ESTIMATE)?;
            let mut h = Hybrid::new(period);
            let mut last_acq = 0;
            while monotonic_ns() < until {
                h.wait(a.wait, &wake, tick, || {
                    let mut any = false;
                    while let Some(v) = rv.try_recv() {
                        any = true;
                        last_acq = v.header.acquired_ns;
                        st.fuse.push_vertical(v);
                    }
                    while let Some(b) = rb.try_recv() {
                        st.fuse.push_height(b);
                    }
                    st.fuse.drain(|e| {
                        tx.send(e);
                    });
                    any
                });
                h.got(last_acq);
            }
        }
    }
    drop(node);
    Ok(())
}
