//! The four stage processes: each opens its services, then loops
//! wait → drain → process → publish. The wait is `[stages] wait`
//! (`altifuse_pipeline::wait`): event-driven (epoll on the iceoryx2
//! listeners; the loop wakes on its own only for the once-a-second report,
//! a merge timeout, or a signal), or the hybrid, which is awake and
//! spinning when the next sample is due and falls back to the event.
//!
//! A drain is: receive everything, clear the listener, receive again — the
//! clear is off the sample's path, and a sample published between the two
//! still has its notification pending for the next wait.
//!
//! Per-sample path: receive (copy out of shared memory), the stage's
//! `process`, a header stamp, send + notify, integer counters. Nothing
//! there allocates, locks, logs or formats.

use altifuse_pipeline::config::Config;
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::sources::Pacer;
use altifuse_pipeline::transport::{
    eos_header, is_eos, ms_until, stop_requested, FilterHealth, Inlet, Outlet, Progress,
    StageStats, Transport, WaitOutcome, Waiter, BARO, ESTIMATE, FILTER, HEIGHT, IMU, PROGRESS,
    STAGE_ACQUIRE, STAGE_BAROCORR, STAGE_FUSE, STAGE_NAMES, STAGE_PROJECT, STAGE_RECORDER, STATUS,
    VERTICAL,
};
use altifuse_pipeline::wait::StageWait;
use altifuse_pipeline::wire::{
    monotonic_ns, BaroHeight, BaroSample, HeightEstimate, ImuSample, VerticalAccel, BARO_MOBILE,
    HOP_ACQUIRE, HOP_BAROCORR, HOP_FUSE, HOP_PROJECT,
};
use altifuse_stages::merge::Merged;
use altifuse_stages::{BaroCorrect, Fuse, FuseInput, InOrder, Project, Sequencer, Stage};
use anyhow::Context;

use super::stats::{log_new_run, log_report, Counters, GapCounter, NewRun};

/// Which stage a process runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum StageKind {
    Acquire,
    Project,
    Barocorr,
    Fuse,
}

impl StageKind {
    pub const ALL: [StageKind; 4] = [
        StageKind::Acquire,
        StageKind::Project,
        StageKind::Barocorr,
        StageKind::Fuse,
    ];

    pub fn id(self) -> u32 {
        match self {
            StageKind::Acquire => STAGE_ACQUIRE,
            StageKind::Project => STAGE_PROJECT,
            StageKind::Barocorr => STAGE_BAROCORR,
            StageKind::Fuse => STAGE_FUSE,
        }
    }

    pub fn name(self) -> &'static str {
        STAGE_NAMES[self.id() as usize]
    }
}

/// Options the daemon passes to a stage beyond the config.
#[derive(Debug, Clone, Copy, Default)]
pub struct StageOptions {
    /// acquire (replay): also wait for the recorder's progress.
    pub gate_on_recorder: bool,
}

/// Runs one stage until SIGINT/SIGTERM (or, for acquire without a
/// supervisor, until the source ends).
pub fn run_stage(kind: StageKind, cfg: &Config, opts: StageOptions) -> anyhow::Result<()> {
    let rt = match kind {
        StageKind::Acquire => &cfg.stages.acquire,
        StageKind::Project => &cfg.stages.project,
        StageKind::Barocorr => &cfg.stages.barocorr,
        StageKind::Fuse => &cfg.stages.fuse,
    };
    let started = std::time::Instant::now();
    let _rt = super::realtime::apply(kind.name(), rt);
    let node = format!("altifuse.{}", kind.name());
    let t = Transport::new(&node, &cfg.ipc).with_context(|| format!("stage {}", kind.name()))?;
    tracing::debug!(
        stage = kind.name(),
        ms = started.elapsed().as_millis() as u64,
        "node up"
    );
    match kind {
        StageKind::Acquire => acquire(&t, cfg, opts),
        StageKind::Project => project(&t, cfg),
        StageKind::Barocorr => barocorr(&t, cfg),
        StageKind::Fuse => fuse(&t, cfg),
    }
}

struct Reporter {
    out: Outlet<StageStats>,
    counters: Counters,
    name: &'static str,
}

impl Reporter {
    fn new(t: &Transport, stage: u32) -> anyhow::Result<Self> {
        Ok(Self {
            out: t.publisher(&STATUS)?,
            counters: Counters::new(stage),
            name: STAGE_NAMES[stage as usize],
        })
    }

    /// The once-a-second side: publish and log the counters.
    fn tick(&mut self, now: u64) {
        if self.counters.due(now) {
            let s = self.counters.report(now);
            self.out.send(&s);
            log_report(self.name, &s);
        }
    }

    fn timeout_ms(&self, now: u64) -> i32 {
        ms_until(now, self.counters.next_report_ns)
    }
}

/// The stage's wait per `[stages] wait`, with its process settings applied.
fn stage_wait(cfg: &Config) -> StageWait {
    let w = StageWait::new(&cfg.stages, super::source::speed(&cfg.source));
    if !w.apply_process_settings() {
        tracing::warn!("cannot set the timer slack to 1 ns; hybrid wake-ups may come late");
    }
    w
}

/// The wait's own figures, once, when the stage stops (hybrid only).
fn log_wait(name: &str, w: &StageWait) {
    if w.mode() == altifuse_pipeline::config::WaitMode::Hybrid {
        tracing::info!(stage = name, "{}", w.summary());
    }
}

fn project(t: &Transport, cfg: &Config) -> anyhow::Result<()> {
    let input: Inlet<ImuSample> = t.stage_subscriber(&IMU)?;
    let mut out: Outlet<VerticalAccel> = t.publisher(&VERTICAL)?;
    let mut rep = Reporter::new(t, STAGE_PROJECT)?;
    let fds = [input.fd()];
    let waiter = Waiter::new(&fds)?;
    let mut w = stage_wait(cfg);
    let mut stage = Project::new(&cfg.calibration, &cfg.orientation);
    let mut gaps = GapCounter::default();
    let mut run = NewRun::default();
    let mut v = VerticalAccel::default();
    tracing::info!(pid = std::process::id(), "project running");
    while !stop_requested() {
        let now = monotonic_ns();
        rep.tick(now);
        let timeout = rep.timeout_ms(now);
        if w.wait(&waiter, &fds, timeout, || input.has_samples()) == WaitOutcome::Interrupted {
            continue;
        }
        for pass in 0..2 {
            if pass == 1 {
                input.clear_events();
            }
            while let Some(s) = input.receive() {
                rep.counters.samples_in += 1;
                if is_eos(&s.header) {
                    let mut e = VerticalAccel {
                        header: s.header,
                        ..VerticalAccel::default()
                    };
                    e.header.hop_ns[HOP_PROJECT] = monotonic_ns();
                    out.send(&e);
                    continue;
                }
                rep.counters.dropped += gaps.observe(s.header.imu_count).0;
                if run.observe(&s.header) {
                    stage = Project::new(&cfg.calibration, &cfg.orientation);
                    log_new_run("project", s.header.sensor_time_s);
                }
                if stage.process(&s, &mut v) {
                    let now = monotonic_ns();
                    v.header.hop_ns[HOP_PROJECT] = now;
                    out.send(&v);
                    w.handoff();
                    rep.counters.output(v.header.acquired_ns, now);
                }
                w.observe(&s.header);
            }
        }
    }
    log_wait("project", &w);
    Ok(())
}

fn barocorr(t: &Transport, cfg: &Config) -> anyhow::Result<()> {
    let input: Inlet<BaroSample> = t.stage_subscriber(&BARO)?;
    let mut out: Outlet<BaroHeight> = t.publisher(&HEIGHT)?;
    let mut rep = Reporter::new(t, STAGE_BAROCORR)?;
    let fds = [input.fd()];
    let waiter = Waiter::new(&fds)?;
    let mut w = stage_wait(cfg);
    let mut stage = BaroCorrect::new(&cfg.barometer);
    let mut gaps = GapCounter::default();
    let mut run = NewRun::default();
    let mut h = BaroHeight::default();
    tracing::info!(pid = std::process::id(), "barocorr running");
    while !stop_requested() {
        let now = monotonic_ns();
        rep.tick(now);
        let timeout = rep.timeout_ms(now);
        if w.wait(&waiter, &fds, timeout, || input.has_samples()) == WaitOutcome::Interrupted {
            continue;
        }
        for pass in 0..2 {
            if pass == 1 {
                input.clear_events();
            }
            while let Some(s) = input.receive() {
                rep.counters.samples_in += 1;
                if s.source == BARO_MOBILE {
                    rep.counters.dropped += gaps.observe(s.header.baro_count).0;
                }
                if run.observe(&s.header) {
                    stage = BaroCorrect::new(&cfg.barometer);
                    log_new_run("barocorr", s.header.sensor_time_s);
                }
                let changes = stage.reference_changes();
                let produced = stage.process(&s, &mut h);
                if stage.reference_changes() > changes {
                    // rare: a few times an hour at most (two reference
                    // samples at least between two)
                    tracing::info!(
                        t = s.header.sensor_time_s,
                        "barocorr: the reference barometer saw a pressure change faster than weather; the correction follows it"
                    );
                }
                if produced {
                    let now = monotonic_ns();
                    h.header.hop_ns[HOP_BAROCORR] = now;
                    out.send(&h);
                    w.handoff();
                    rep.counters.output(h.header.acquired_ns, now);
                }
                // the mobile barometer is the scheduled stream; the reference
                // comes rarely and is left to the event
                if s.source == BARO_MOBILE {
                    w.observe(&s.header);
                }
            }
        }
    }
    log_wait("barocorr", &w);
    Ok(())
}

/// fuse's two inputs, merged in acquisition order (see `altifuse_stages::merge`).
pub(crate) struct FuseMerge {
    merge: InOrder<VerticalAccel, BaroHeight>,
    len_a: usize,
    len_b: usize,
    last_imu: u64,
    last_baro: u64,
}

fn ha(v: &VerticalAccel) -> altifuse_pipeline::wire::Header {
    v.header
}
fn hb(b: &BaroHeight) -> altifuse_pipeline::wire::Header {
    b.header
}

impl FuseMerge {
    pub(crate) fn new(capacity: usize) -> Self {
        Self {
            merge: InOrder::new(capacity),

            len_a: 0,
            len_b: 0,
            last_imu: 0,
            last_baro: 0,
        }
    }

    /// A stream's own counter going backwards means acquire restarted:
    /// start a fresh merge (allocates, but only on that rare event).
    pub(crate) fn restarted_a(&mut self, imu_count: u64) -> bool {
        let r = imu_count < self.last_imu;
        self.last_imu = imu_count;
        r
    }

    pub(crate) fn restarted_b(&mut self, baro_count: u64) -> bool {
        let r = baro_count < self.last_baro;
        self.last_baro = baro_count;
        r
    }

    pub(crate) fn push_a(&mut self, v: VerticalAccel) {
        let before = self.merge.overflows;
        self.merge.push_a(v);
        if self.merge.overflows == before {
            self.len_a += 1;
        }
    }

    pub(crate) fn push_b(&mut self, b: BaroHeight) {
        let before = self.merge.overflows;
        self.merge.push_b(b);
        if self.merge.overflows == before {
            self.len_b += 1;
        }
    }

    /// The next input in acquisition order. With both queues non-empty one
    /// front is always releasable in a lossless stream; when neither is, a
    /// sample was lost (or a stage restarted), and the lower `seq` goes first.
    pub(crate) fn pop(&mut self, force: bool) -> Option<Merged<VerticalAccel, BaroHeight>> {
        let m = match self.merge.pop(ha, hb) {
            Some(m) => Some(m),
            None if force || (self.len_a > 0 && self.len_b > 0) => self.merge.pop_any(ha, hb),
            None => None,
        };
        match m {
            Some(Merged::A(_)) => self.len_a -= 1,
            Some(Merged::B(_)) => self.len_b -= 1,
            None => {}
        }
        m
    }

    /// Queued (vertical, height) inputs.
    pub(crate) fn queued(&self) -> (usize, usize) {
        (self.len_a, self.len_b)
    }

    pub(crate) fn pending(&self) -> usize {
        self.len_a + self.len_b
    }
}

fn fuse(t: &Transport, cfg: &Config) -> anyhow::Result<()> {
    let vin: Inlet<VerticalAccel> = t.stage_subscriber(&VERTICAL)?;
    let hin: Inlet<BaroHeight> = t.stage_subscriber(&HEIGHT)?;
    let mut out: Outlet<HeightEstimate> = t.publisher(&ESTIMATE)?;
    let replay = super::source::is_replay(&cfg.source);
    // flow control of a replay: tell acquire how far the chain got
    let mut progress: Option<Outlet<Progress>> = if replay {
        Some(t.publisher(&PROGRESS)?)
    } else {
        None
    };
    let mut rep = Reporter::new(t, STAGE_FUSE)?;
    let mut health: Outlet<FilterHealth> = t.publisher(&FILTER)?;
    let fds = [vin.fd(), hin.fd()];
    let waiter = Waiter::new(&fds)?;
    let mut w = stage_wait(cfg);
    let mut stage = Fuse::new(&cfg.filter);
    // over the merged order, in which seq and time both advance
    let mut run = NewRun::default();
    let capacity = 2 * cfg.ipc.subscriber_buffer;
    let mut m = FuseMerge::new(capacity);
    let (mut gap_a, mut gap_b) = (GapCounter::default(), GapCounter::default());
    let mut est = HeightEstimate::default();
    let merge_timeout_ns = cfg.daemon.merge_timeout_ms * 1_000_000;
    let mut last_release_ns = monotonic_ns();
    let mut released_seq = 0u64;
    let mut acked_seq = 0u64;
    // the seq of the last vertical the filter took (this run), and the
    // heights dropped for coming after it
    let mut vertical_seq = 0u64;
    let mut late_heights = 0u64;
    tracing::info!(pid = std::process::id(), replay, "fuse running");
    if cfg.filter.baro_delay_s > 0.0 {
        tracing::info!(
            "the barometer is taken as {} s late (filter.baro_delay_s): the filter runs that far behind, each estimate carried forward by the accelerometer",
            cfg.filter.baro_delay_s
        );
    }
    while !stop_requested() {
        let now = monotonic_ns();
        if rep.counters.due(now) {
            health.send(&super::stats::filter_health(&stage, now));
        }
        rep.tick(now);
        let mut timeout = rep.timeout_ms(now);
        if !replay && m.pending() > 0 {
            timeout = timeout.min(ms_until(now, last_release_ns + merge_timeout_ns));
        }
        let ready = || vin.has_samples() || hin.has_samples();
        if w.wait(&waiter, &fds, timeout, ready) == WaitOutcome::Interrupted {
            continue;
        }
        let mut cleared = false;
        loop {
            let mut got = false;
            if let Some(v) = vin.receive() {
                got = true;
                rep.counters.samples_in += 1;
                if !is_eos(&v.header) {
                    let (missing, _) = gap_a.observe(v.header.imu_count);
                    rep.counters.dropped += missing;
                    if m.restarted_a(v.header.imu_count) {
                        m = FuseMerge::new(capacity);
                        m.restarted_a(v.header.imu_count);
                    }
                    w.observe(&v.header);
                }
                m.push_a(v);
            }
            if let Some(b) = hin.receive() {
                got = true;
                rep.counters.samples_in += 1;
                let (missing, _) = gap_b.observe(b.header.baro_count);
                rep.counters.dropped += missing;
                if m.restarted_b(b.header.baro_count) {
                    m = FuseMerge::new(capacity);
                    m.restarted_b(b.header.baro_count);
                }
                m.push_b(b);
            }
            // live source: a silent input (a restarting stage) is skipped
            let force = !replay
                && m.pending() > 0
                && monotonic_ns().saturating_sub(last_release_ns) > merge_timeout_ns;
            while let Some(x) = m.pop(force) {
                last_release_ns = monotonic_ns();
                match x {
                    Merged::A(v) => {
                        if is_eos(&v.header) {
                            let mut e = HeightEstimate {
                                header: v.header,
                                ..HeightEstimate::default()
                            };
                            e.header.hop_ns[HOP_FUSE] = monotonic_ns();
                            out.send(&e);
                            continue;
                        }
                        released_seq = v.header.seq;
                        if run.observe(&v.header) {
                            stage = Fuse::new(&cfg.filter);
                            log_new_run("fuse", v.header.sensor_time_s);
                        }
                        vertical_seq = v.header.seq;
                        if stage.process(&FuseInput::Vertical(v), &mut est) {
                            let now = monotonic_ns();
                            est.header.hop_ns[HOP_FUSE] = now;
                            out.send(&est);
                            w.handoff();
                            rep.counters.output(est.header.acquired_ns, now);
                        }
                    }
                    Merged::B(b) => {
                        released_seq = b.header.seq;
                        if run.observe(&b.header) {
                            stage = Fuse::new(&cfg.filter);
                            log_new_run("fuse", b.header.sensor_time_s);
                            vertical_seq = 0;
                        }
                        // acquired before the IMU sample the filter took
                        // last: a stalled barocorr's backlog, released after
                        // the merge skipped it. The filter would take that
                        // old height as the height now; it is dropped, and
                        // the spell logged once it ends (rare: not per sample)
                        if b.header.seq < vertical_seq {
                            late_heights += 1;
                            continue;
                        }
                        if late_heights > 0 {
                            log_late_heights(late_heights);
                            late_heights = 0;
                        }
                        // the Estimator gives fuse the same output buffer; a
                        // barometer input never yields an estimate of its own
                        stage.process(&FuseInput::Baro(b), &mut est);
                    }
                }
            }
            if !got {
                if cleared {
                    break;
                }
                vin.clear_events();
                hin.clear_events();
                cleared = true;
            }
        }
        if let Some(p) = progress.as_mut() {
            if released_seq != acked_seq {
                acked_seq = released_seq;
                p.send(&Progress {
                    seq: released_seq,
                    stage: STAGE_FUSE,
                    _reserved: 0,
                });
            }
        }
    }
    log_wait("fuse", &w);
    tracing::info!(
        stage = "fuse",
        "{}",
        super::stats::filter_line(&stage.counters(), &stage.consistency())
    );
    Ok(())
}

#[cold]
#[inline(never)]
fn log_late_heights(n: u64) {
    tracing::info!(
        stage = "fuse",
        heights = n,
        "barometer heights acquired before the IMU samples already fused (a stalled input's backlog, after the merge skipped it) were dropped"
    );
}

/// acquire's replay flow control: the in-flight window against the
/// progress of fuse (and of the recorder when it records).
struct FlowControl {
    input: Inlet<Progress>,
    waiter: Waiter,
    window: u64,
    fuse_seq: u64,
    recorder_seq: u64,
    gate_on_recorder: bool,
}

/// Without progress for this long the chain has lost a stage; go on
/// rather than deadlock (the replay is no longer lossless then, and says so).
const FLOW_STALL_NS: u64 = 2_000_000_000;

impl FlowControl {
    fn acked(&self) -> u64 {
        if self.gate_on_recorder {
            self.fuse_seq.min(self.recorder_seq)
        } else {
            self.fuse_seq
        }
    }

    fn drain(&mut self) {
        self.input.clear_events();
        while let Some(p) = self.input.receive() {
            match p.stage {
                STAGE_FUSE => self.fuse_seq = self.fuse_seq.max(p.seq),
                STAGE_RECORDER => self.recorder_seq = self.recorder_seq.max(p.seq),
                _ => {}
            }
        }
    }

    /// Waits until sample `seq` may be sent. Returns false on a stop request.
    fn admit(&mut self, seq: u64, rep: &mut Reporter) -> bool {
        self.drain();
        if seq <= self.acked() + self.window {
            return true;
        }
        rep.counters.flow_waits += 1;
        let mut last_progress = monotonic_ns();
        let mut acked = self.acked();
        while seq > self.acked() + self.window {
            if stop_requested() {
                return false;
            }
            let now = monotonic_ns();
            rep.tick(now);
            if now - last_progress > FLOW_STALL_NS {
                tracing::warn!(
                    seq,
                    acked = self.acked(),
                    "replay flow control: no progress from the chain for 2 s; going on"
                );
                self.fuse_seq = seq;
                self.recorder_seq = seq;
                return true;
            }
            self.waiter.wait(100.min(rep.timeout_ms(now)));
            self.drain();
            if self.acked() != acked {
                acked = self.acked();
                last_progress = monotonic_ns();
            }
        }
        true
    }
}

/// Waits (polling every 10 ms; startup only) until the downstream stages
/// have their publishers, i.e. their subscribers exist and no sample is
/// missed. A replay waits for as long as it takes; a live source at most 2 s.
fn wait_for_chain(t: &Transport, replay: bool, opts: StageOptions) -> anyhow::Result<bool> {
    let start = monotonic_ns();
    loop {
        if stop_requested() {
            return Ok(false);
        }
        let v = t.participants(&VERTICAL)?.0;
        let h = t.participants(&HEIGHT)?.0;
        let e = t.participants(&ESTIMATE)?.0;
        let mut ready = v >= 1 && h >= 1 && e >= 1;
        if replay {
            let need = 1 + opts.gate_on_recorder as usize;
            ready &= t.participants(&PROGRESS)?.0 >= need;
        }
        if ready {
            return Ok(true);
        }
        if !replay && monotonic_ns() - start > 2_000_000_000 {
            tracing::warn!("downstream stages not up after 2 s; acquiring anyway");
            return Ok(true);
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

fn acquire(t: &Transport, cfg: &Config, opts: StageOptions) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let mut source = super::source::open(&cfg.source)?;
    tracing::debug!(ms = t0.elapsed().as_millis() as u64, "source open");
    let replay = super::source::is_replay(&cfg.source);
    let mut imu_out: Outlet<ImuSample> = t.publisher(&IMU)?;
    let mut baro_out: Outlet<BaroSample> = t.publisher(&BARO)?;
    let mut rep = Reporter::new(t, STAGE_ACQUIRE)?;
    let mut flow = if replay {
        let input = t.stage_subscriber(&PROGRESS)?;
        let waiter = Waiter::new(&[input.fd()])?;
        Some(FlowControl {
            input,
            waiter,
            window: cfg.ipc.replay_window as u64,
            fuse_seq: 0,
            recorder_seq: 0,
            gate_on_recorder: opts.gate_on_recorder,
        })
    } else {
        None
    };
    tracing::debug!(ms = t0.elapsed().as_millis() as u64, "ports open");
    if !wait_for_chain(t, replay, opts)? {
        return Ok(());
    }
    tracing::debug!(ms = t0.elapsed().as_millis() as u64, "chain ready");
    tracing::info!(pid = std::process::id(), source = %source.describe(), "acquire running");
    let mut pacer = Pacer::new(super::source::speed(&cfg.source));
    let pace = source.needs_pacing();
    let mut w = stage_wait(cfg);
    let mut seq = Sequencer::new();
    let mut next_seq = 1u64;
    let (mut n_imu, mut n_baro, mut last_t) = (0u64, 0u64, 0.0f64);
    let mut ended = false;
    let mut skip_warned = false;
    while !stop_requested() {
        let now = monotonic_ns();
        rep.counters.jitter_max_ns = rep.counters.jitter_max_ns.max(pacer.take_jitter_ns());
        rep.tick(now);
        super::source::warn_first_skip(source.as_ref(), &mut skip_warned);
        if ended {
            // the source is exhausted: stay up (a supervisor would restart
            // us otherwise) until told to stop
            // (clock_nanosleep returns on a signal; thread::sleep would not)
            altifuse_pipeline::sources::sleep_until_ns(rep.counters.next_report_ns);
            continue;
        }
        let rec = match source.next_record() {
            Ok(Some(r)) => r,
            Ok(None) => {
                ended = true;
                if let Some(f) = flow.as_mut() {
                    // the marker is the last sample: admit it like one
                    if !f.admit(next_seq, &mut rep) {
                        break;
                    }
                }
                let mut s = ImuSample {
                    header: eos_header(n_imu, n_baro, last_t),
                    ..ImuSample::default()
                };
                let now = monotonic_ns();
                s.header.acquired_ns = now;
                s.header.hop_ns[HOP_ACQUIRE] = now;
                imu_out.send(&s);
                tracing::info!(
                    imu = n_imu,
                    baro = n_baro,
                    "source exhausted; end of stream sent"
                );
                super::source::report_end(source.as_ref(), n_imu, n_baro, &mut skip_warned);
                continue;
            }
            Err(e) => return Err(e).context("acquire: source failed"),
        };
        match rec {
            Record::Imu(mut s) => {
                if pace && !pace_to(&mut pacer, &mut w, s.header.sensor_time_s, &mut rep) {
                    continue;
                }
                if let Some(f) = flow.as_mut() {
                    if !f.admit(next_seq, &mut rep) {
                        break;
                    }
                }
                seq.stamp_imu(&mut s);
                let now = monotonic_ns();
                s.header.acquired_ns = now;
                s.header.hop_ns[HOP_ACQUIRE] = now;
                last_t = s.header.sensor_time_s;
                n_imu += 1;
                next_seq += 1;
                rep.counters.samples_in += 1;
                if imu_out.send(&s) {
                    rep.counters.output(now, now);
                }
            }
            Record::Baro(mut s) => {
                if pace && !pace_to(&mut pacer, &mut w, s.header.sensor_time_s, &mut rep) {
                    continue;
                }
                if let Some(f) = flow.as_mut() {
                    if !f.admit(next_seq, &mut rep) {
                        break;
                    }
                }
                seq.stamp_baro(&mut s);
                let now = monotonic_ns();
                s.header.acquired_ns = now;
                s.header.hop_ns[HOP_ACQUIRE] = now;
                last_t = s.header.sensor_time_s;
                n_baro += (s.source == BARO_MOBILE) as u64;
                next_seq += 1;
                rep.counters.samples_in += 1;
                if baro_out.send(&s) {
                    rep.counters.output(now, now);
                }
            }
            _ => {}
        }
    }
    log_wait("acquire", &w);
    Ok(())
}

/// Sleeps until sample `t_s` is due; false on a signal. The hybrid wakes
/// early and spins to the deadline (so its lateness is what it reports).
fn pace_to(pacer: &mut Pacer, w: &mut StageWait, t_s: f64, rep: &mut Reporter) -> bool {
    if w.mode() == altifuse_pipeline::config::WaitMode::Event {
        return pacer.wait_for(t_s);
    }
    match w.pace_until(pacer.deadline_ns(t_s)) {
        Some(late) => {
            rep.counters.jitter_max_ns = rep.counters.jitter_max_ns.max(late);
            true
        }
        None => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use altifuse_pipeline::wire::Header;

    fn va(seq: u64, imu: u64, baro: u64) -> VerticalAccel {
        VerticalAccel {
            header: Header {
                seq,
                imu_count: imu,
                baro_count: baro,
                ..Header::default()
            },
            ..VerticalAccel::default()
        }
    }

    fn bh(seq: u64, imu: u64, baro: u64) -> BaroHeight {
        BaroHeight {
            header: Header {
                seq,
                imu_count: imu,
                baro_count: baro,
                ..Header::default()
            },
            ..BaroHeight::default()
        }
    }

    fn seq_of(m: Merged<VerticalAccel, BaroHeight>) -> u64 {
        match m {
            Merged::A(v) => v.header.seq,
            Merged::B(b) => b.header.seq,
        }
    }

    #[test]
    fn a_lost_sample_does_not_stall_the_merge() {
        // acquisition: i1 i2 b3 i4 b5; i2 was lost upstream
        let mut m = FuseMerge::new(16);
        m.push_b(bh(3, 2, 1));
        assert!(m.pop(false).is_none(), "b3 must wait for i1, i2");
        m.push_a(va(1, 1, 0));
        assert_eq!(m.pop(false).map(seq_of), Some(1));
        // b3 waits for i2, which never comes; i4 arrives: both queues
        // non-empty and nothing releasable → by seq
        m.push_a(va(4, 3, 1));
        let mut out = Vec::new();
        while let Some(x) = m.pop(false) {
            out.push(seq_of(x));
        }
        assert_eq!(out, vec![3, 4]);
        // after a loss InOrder's release counters lag: b5 waits for the
        // next IMU sample (one period, live), then both go by seq
        m.push_b(bh(5, 3, 2));
        m.push_a(va(6, 4, 2));
        let mut out = Vec::new();
        while let Some(x) = m.pop(false) {
            out.push(seq_of(x));
        }
        assert_eq!(out, vec![5, 6]);
        assert_eq!(m.pending(), 0);
    }

    #[test]
    fn a_silent_input_is_skipped_only_when_forced() {
        let mut m = FuseMerge::new(16);
        m.push_a(va(1, 1, 0));
        assert_eq!(m.pop(false).map(seq_of), Some(1));
        // i3 follows b2, which is still in flight
        m.push_a(va(3, 2, 1));
        assert!(m.pop(false).is_none());
        assert_eq!(m.pop(true).map(seq_of), Some(3));
    }

    #[test]
    fn restarts_are_seen_per_stream() {
        let mut m = FuseMerge::new(4);
        assert!(!m.restarted_a(10));
        // the barometer stream lags behind: not a restart
        assert!(!m.restarted_b(3));
        assert!(!m.restarted_a(11));
        assert!(m.restarted_a(1));
        assert!(m.restarted_b(1));
    }
}
