//! The parent side of every bench-built variant: spawn the chain (processes
//! of this binary, or threads), consume its estimates into a [`Measure`],
//! and tear it down. One call = one slice of one variant.

use std::os::fd::{AsRawFd, RawFd};
use std::os::unix::net::UnixStream;
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use crossbeam_channel::{bounded, select, RecvTimeoutError};

use altifuse_pipeline::wire::{monotonic_ns, BaroHeight, HeightEstimate, VerticalAccel};

use super::cpu::{CpuAccount, Target};
use super::iox::{Hybrid, In, Namespace, WaitStrategy, Wake};
use super::measure::{Measure, Slice};
use super::procs::{StageName, Transport, SVC_ESTIMATE};
use super::stats::Recorder;
use super::work::{
    as_bytes_mut, barocorr, gettid, period_ns, pin_current, project, Acquired, Acquisition, Stages,
};

/// Where the stages and the consumer run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Placement {
    /// No pinning: the scheduler decides.
    Free,
    /// Every stage and the consumer on core 0: hand-offs never wake another vCPU.
    OneCore,
    /// Every hop of the IMU path crosses cores (acquire 0, project 1, fuse 0, consumer 1).
    Spread,
    /// acquire alone on core 0, every receiver (project, barocorr, fuse, the
    /// consumer) on core 1: with the hybrid the receivers are awake on the
    /// other core when acquire publishes, and no receiver's spin ever
    /// competes with acquire's timer.
    Split,
}

/// Roles in a chain, for placement.
#[derive(Debug, Clone, Copy)]
pub enum Role {
    Acquire,
    Project,
    Barocorr,
    Fuse,
    Consumer,
}

impl Placement {
    pub fn name(self) -> &'static str {
        match self {
            Placement::Free => "free",
            Placement::OneCore => "one-core",
            Placement::Spread => "spread",
            Placement::Split => "split",
        }
    }

    pub fn core(self, role: Role) -> Option<usize> {
        let spread = match role {
            Role::Acquire | Role::Fuse => 0,
            Role::Project | Role::Barocorr | Role::Consumer => 1,
        };
        match self {
            Placement::Free => None,
            Placement::OneCore => Some(0),
            Placement::Spread => Some(spread),
            Placement::Split => Some(match role {
                Role::Acquire => 0,
                _ => 1,
            }),
        }
    }
}

/// Children that are killed if the slice fails half-way.
#[derive(Default)]
pub struct Children {
    pub list: Vec<(String, Child)>,
}

impl Children {
    pub fn targets(&self) -> Vec<(String, Target)> {
        self.list
            .iter()
            .map(|(n, c)| (n.clone(), Target::Process(c.id())))
            .collect()
    }

    /// Waits for every child to exit by itself, killing those still alive at `timeout`.
    pub fn wait_all(&mut self, timeout: Duration) -> Vec<String> {
        let t = Instant::now();
        let mut notes = Vec::new();
        for (name, c) in &mut self.list {
            loop {
                match c.try_wait() {
                    Ok(Some(st)) => {
                        if !st.success() {
                            notes.push(format!("{name} exited with {st}"));
                        }
                        break;
                    }
                    Ok(None) if t.elapsed() < timeout => {
                        std::thread::sleep(Duration::from_millis(10))
                    }
                    _ => {
                        let _ = c.kill();
                        let _ = c.wait();
                        notes.push(format!("{name} did not stop in time: killed"));
                        break;
                    }
                }
            }
        }
        self.list.clear();
        notes
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c) in &mut self.list {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// What every spawned stage is told.
pub struct Spawn<'a> {
    pub transport: Transport,
    pub rate_hz: f64,
    pub slice: Slice,
    pub wait: WaitStrategy,
    pub placement: Placement,
    pub ns: Option<&'a Namespace>,
}

impl Spawn<'_> {
    fn spawn(
        &self,
        stage: StageName,
        role: Role,
        fds: &[RawFd],
        kids: &mut Children,
    ) -> Result<()> {
        let exe = std::env::current_exe().context("locating the bench binary")?;
        let mut cmd = Command::new(exe);
        cmd.arg("latency-stage")
            .arg("--transport")
            .arg(match self.transport {
                Transport::Uds => "uds",
                Transport::Iox => "iox",
            })
            .arg("--stage")
            .arg(format!("{stage:?}").to_lowercase())
            .arg("--rate")
            .arg(self.rate_hz.to_string())
            .arg("--start-ns")
            .arg(self.slice.start_ns.to_string())
            .arg("--end-ns")
            .arg(self.slice.end_ns.to_string())
            .arg("--wait")
            .arg(self.wait.name())
            .stdin(Stdio::null());
        if let Some(c) = self.placement.core(role) {
            cmd.arg("--core").arg(c.to_string());
        }
        if let Some(ns) = self.ns {
            cmd.arg("--iox-prefix")
                .arg(&ns.prefix)
                .arg("--iox-root")
                .arg(&ns.root);
        }
        let mut map = [-1; 8];
        map[..fds.len()].copy_from_slice(fds);
        let n = fds.len();
        // SAFETY: only async-signal-safe calls (fcntl, dup2, close) between
        // fork and exec, on fds this process owns; maps fds[i] to 3 + i.
        unsafe {
            cmd.pre_exec(move || {
                let mut tmp = [-1; 8];
                for (t, &src) in tmp.iter_mut().zip(&map).take(n) {
                    *t = libc::fcntl(src, libc::F_DUPFD, 64);
                    if *t < 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                }
                for (i, &t) in tmp.iter().enumerate().take(n) {
                    if libc::dup2(t, 3 + i as i32) < 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    libc::close(t);
                }
                Ok(())
            });
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("spawning stage {stage:?}"))?;
        kids.list.push((format!("{stage:?}").to_lowercase(), child));
        Ok(())
    }
}

/// The consumer's own thread runs where the placement says, for this slice.
struct PinGuard;
impl PinGuard {
    fn new(p: Placement) -> Self {
        pin_current(p.core(Role::Consumer));
        PinGuard
    }
}
impl Drop for PinGuard {
    fn drop(&mut self) {
        pin_current(None);
    }
}

const GRACE_NS: u64 = 300_000_000;

/// The bench's four-stage chain over iceoryx2, or (`hop_only`) the raw hop.
pub fn iox_slice(
    hop_only: bool,
    wait: WaitStrategy,
    placement: Placement,
    rate_hz: f64,
    slice: Slice,
    rec: &mut Recorder,
    cpu: &mut CpuAccount,
) -> Result<Vec<String>> {
    let ns = Namespace::unique(if hop_only { "h" } else { "c" });
    let node = ns.node("bench-consumer")?;
    let rx = In::<HeightEstimate>::open(&node, SVC_ESTIMATE)?;
    let wake = Wake::open(&node, SVC_ESTIMATE)?;
    let sp = Spawn {
        transport: Transport::Iox,
        rate_hz,
        slice,
        wait,
        placement,
        ns: Some(&ns),
    };
    let mut kids = Children::default();
    if hop_only {
        sp.spawn(StageName::Hop, Role::Acquire, &[], &mut kids)?;
    } else {
        sp.spawn(StageName::Fuse, Role::Fuse, &[], &mut kids)?;
        sp.spawn(StageName::Project, Role::Project, &[], &mut kids)?;
        sp.spawn(StageName::Barocorr, Role::Barocorr, &[], &mut kids)?;
        sp.spawn(StageName::Acquire, Role::Acquire, &[], &mut kids)?;
    }
    let _pin = PinGuard::new(placement);
    let mut meas = Measure::new(rec, cpu, slice, kids.targets());
    let mut h = Hybrid::new(period_ns(rate_hz));
    loop {
        let now = monotonic_ns();
        if meas.over(now, GRACE_NS) {
            break;
        }
        let mut last = None;
        h.wait(wait, &wake, Duration::from_millis(50), || {
            let mut any = false;
            while let Some(e) = rx.try_recv() {
                let t = monotonic_ns();
                meas.sample(&e.header, e.header.imu_count, t);
                last = Some(e.header.acquired_ns);
                any = true;
            }
            any
        });
        if let Some(a) = last {
            h.got(a);
        }
        meas.tick(monotonic_ns());
    }
    meas.finish();
    let notes = kids.wait_all(Duration::from_secs(3));
    drop((rx, wake, node));
    ns.remove_leftovers();
    Ok(notes)
}

/// The four stages as processes over Unix stream sockets, blocking reads.
pub fn uds_slice(
    placement: Placement,
    rate_hz: f64,
    slice: Slice,
    rec: &mut Recorder,
    cpu: &mut CpuAccount,
) -> Result<Vec<String>> {
    let pair = || UnixStream::pair().context("socketpair");
    let (imu_w, imu_r) = pair()?;
    let (baro_w, baro_r) = pair()?;
    let (va_w, va_r) = pair()?;
    let (bh_w, bh_r) = pair()?;
    let (est_w, mut est_r) = pair()?;
    let sp = Spawn {
        transport: Transport::Uds,
        rate_hz,
        slice,
        wait: WaitStrategy::Event,
        placement,
        ns: None,
    };
    let mut kids = Children::default();
    let fd = |s: &UnixStream| s.as_raw_fd();
    sp.spawn(
        StageName::Fuse,
        Role::Fuse,
        &[fd(&va_r), fd(&bh_r), fd(&est_w)],
        &mut kids,
    )?;
    sp.spawn(
        StageName::Project,
        Role::Project,
        &[fd(&imu_r), fd(&va_w)],
        &mut kids,
    )?;
    sp.spawn(
        StageName::Barocorr,
        Role::Barocorr,
        &[fd(&baro_r), fd(&bh_w)],
        &mut kids,
    )?;
    sp.spawn(
        StageName::Acquire,
        Role::Acquire,
        &[fd(&imu_w), fd(&baro_w)],
        &mut kids,
    )?;
    // only the children hold the chain's sockets now, so EOF cascades at the end
    drop((imu_w, imu_r, baro_w, baro_r, va_w, va_r, bh_w, bh_r, est_w));
    let _pin = PinGuard::new(placement);
    let mut meas = Measure::new(rec, cpu, slice, kids.targets());
    let mut e = HeightEstimate::default();
    use std::io::Read;
    while est_r.read_exact(as_bytes_mut(&mut e)).is_ok() {
        let t = monotonic_ns();
        meas.sample(&e.header, e.header.imu_count, t);
    }
    meas.finish();
    Ok(kids.wait_all(Duration::from_secs(3)))
}

/// The four stages as threads of this process, joined by crossbeam channels.
pub fn threads_slice(
    placement: Placement,
    rate_hz: f64,
    slice: Slice,
    rec: &mut Recorder,
    cpu: &mut CpuAccount,
) -> Result<Vec<String>> {
    let (imu_tx, imu_rx) = bounded(256);
    let (baro_tx, baro_rx) = bounded(256);
    let (va_tx, va_rx) = bounded::<VerticalAccel>(256);
    let (bh_tx, bh_rx) = bounded::<BaroHeight>(256);
    let (est_tx, est_rx) = bounded::<HeightEstimate>(256);
    let (tid_tx, tid_rx) = bounded::<(String, i32)>(4);
    let mut handles = Vec::new();
    let spawn = |name: &str, role: Role, f: Box<dyn FnOnce() + Send>| {
        let tid_tx = tid_tx.clone();
        let name = name.to_string();
        std::thread::Builder::new()
            .name(format!("bench-{name}"))
            .spawn(move || {
                pin_current(placement.core(role));
                let _ = tid_tx.send((name, gettid()));
                f();
            })
    };
    handles.push(spawn(
        "acquire",
        Role::Acquire,
        Box::new(move || {
            let mut acq = Acquisition::new(rate_hz, slice.start_ns);
            while acq.next_deadline_ns() < slice.end_ns {
                acq.tick(0, |x| match x {
                    Acquired::Imu(s) => {
                        let _ = imu_tx.send(s);
                    }
                    Acquired::Baro(s) => {
                        let _ = baro_tx.send(s);
                    }
                });
            }
        }),
    )?);
    handles.push(spawn(
        "project",
        Role::Project,
        Box::new(move || {
            let mut st = Stages::new();
            let mut out = VerticalAccel::default();
            while let Ok(s) = imu_rx.recv() {
                if project(&mut st.project, &s, &mut out) && va_tx.send(out).is_err() {
                    break;
                }
            }
        }),
    )?);
    handles.push(spawn(
        "barocorr",
        Role::Barocorr,
        Box::new(move || {
            let mut st = Stages::new();
            let mut out = BaroHeight::default();
            while let Ok(s) = baro_rx.recv() {
                if barocorr(&mut st.barocorr, &s, &mut out) && bh_tx.send(out).is_err() {
                    break;
                }
            }
        }),
    )?);
    handles.push(spawn(
        "fuse",
        Role::Fuse,
        Box::new(move || {
            let mut st = Stages::new();
            let never_v = crossbeam_channel::never();
            let never_b = crossbeam_channel::never();
            let (mut v_open, mut b_open) = (true, true);
            while v_open || b_open {
                let rv = if v_open { &va_rx } else { &never_v };
                let rb = if b_open { &bh_rx } else { &never_b };
                select! {
                    recv(rv) -> m => match m {
                        Ok(v) => st.fuse.push_vertical(v),
                        Err(_) => v_open = false,
                    },
                    recv(rb) -> m => match m {
                        Ok(b) => st.fuse.push_height(b),
                        Err(_) => b_open = false,
                    },
                }
                st.fuse.drain(|e| {
                    let _ = est_tx.send(*e);
                });
            }
        }),
    )?);
    drop(tid_tx);
    let targets: Vec<(String, Target)> = tid_rx
        .iter()
        .take(4)
        .map(|(n, t)| (n, Target::Thread(t)))
        .collect();
    let _pin = PinGuard::new(placement);
    let mut meas = Measure::new(rec, cpu, slice, targets);
    loop {
        match est_rx.recv_timeout(Duration::from_millis(50)) {
            Ok(e) => {
                let t = monotonic_ns();
                meas.sample(&e.header, e.header.imu_count, t);
            }
            Err(RecvTimeoutError::Timeout) => meas.tick(monotonic_ns()),
            Err(RecvTimeoutError::Disconnected) => break,
        }
    }
    meas.finish();
    let mut notes = Vec::new();
    for h in handles {
        if h.join().is_err() {
            notes.push("a stage thread panicked".to_string());
        }
    }
    Ok(notes)
}
