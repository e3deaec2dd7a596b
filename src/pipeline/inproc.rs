//! `altifuse run`: the same stages as threads in one process, joined by
//! bounded crossbeam channels (for small devices, tests and debugging).
//! Same config, same stage values, same merge, same outputs as the daemon.
//! A bounded channel blocks its sender when full, so this mode is lossless
//! by construction (a replay runs as fast as the slowest stage allows).

use std::path::PathBuf;
use std::thread;

use altifuse_pipeline::config::Config;
use altifuse_pipeline::estimate::EstimateWriter;
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::sources::Pacer;
use altifuse_pipeline::transport::{eos_header, is_eos, stop_requested};
use altifuse_pipeline::wire::{
    monotonic_ns, BaroHeight, BaroSample, HeightEstimate, ImuSample, VerticalAccel, BARO_MOBILE,
    HOP_ACQUIRE, HOP_BAROCORR, HOP_FUSE, HOP_PROJECT,
};
use altifuse_stages::merge::Merged;
use altifuse_stages::{BaroCorrect, Fuse, FuseInput, Project, Sequencer, Stage};
use anyhow::Context;
use crossbeam_channel::{bounded, select, Receiver, Sender};

use super::recorder::RecordSink;
use super::stages::FuseMerge;

/// Where `run` writes.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// DIR/recording.csv + DIR/estimates.csv; None = estimates (v1) on stdout.
    pub record: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, Default)]
pub struct RunSummary {
    pub raw_rows: u64,
    pub estimates: u64,
    pub reached_end: bool,
}

fn acquire(
    cfg: &Config,
    imu_tx: Sender<ImuSample>,
    baro_tx: Sender<BaroSample>,
    raw_tx: Option<Sender<Record>>,
) -> anyhow::Result<()> {
    let _rt = super::realtime::apply("acquire", &cfg.stages.acquire);
    let mut source = super::source::open(&cfg.source)?;
    let pace = source.needs_pacing();
    let mut pacer = Pacer::new(super::source::speed(&cfg.source));
    let mut seq = Sequencer::new();
    let (mut n_imu, mut n_baro, mut last_t) = (0u64, 0u64, 0.0);
    let mut skip_warned = false;
    while !stop_requested() {
        super::source::warn_first_skip(source.as_ref(), &mut skip_warned);
        let rec = match source.next_record().context("acquire: source failed")? {
            Some(r) => r,
            None => {
                super::source::report_end(source.as_ref(), n_imu, n_baro, &mut skip_warned);
                let mut s = ImuSample {
                    header: eos_header(n_imu, n_baro, last_t),
                    ..ImuSample::default()
                };
                s.header.acquired_ns = monotonic_ns();
                let _ = imu_tx.send(s);
                return Ok(());
            }
        };
        if matches!(rec, Record::Imu(_) | Record::Baro(_)) && pace && !pacer.wait_for(rec.t_s()) {
            continue;
        }
        match rec {
            Record::Imu(mut s) => {
                seq.stamp_imu(&mut s);
                let now = monotonic_ns();
                s.header.acquired_ns = now;
                s.header.hop_ns[HOP_ACQUIRE] = now;
                last_t = s.header.sensor_time_s;
                n_imu += 1;
                if let Some(r) = &raw_tx {
                    let _ = r.send(Record::Imu(s));
                }
                if imu_tx.send(s).is_err() {
                    break;
                }
            }
            Record::Baro(mut s) => {
                seq.stamp_baro(&mut s);
                let now = monotonic_ns();
                s.header.acquired_ns = now;
                s.header.hop_ns[HOP_ACQUIRE] = now;
                last_t = s.header.sensor_time_s;
                n_baro += (s.source == BARO_MOBILE) as u64;
                if let Some(r) = &raw_tx {
                    let _ = r.send(Record::Baro(s));
                }
                if baro_tx.send(s).is_err() {
                    break;
                }
            }
            _ => {}
        }
    }
    Ok(())
}

fn project(cfg: &Config, rx: Receiver<ImuSample>, tx: Sender<VerticalAccel>) {
    let _rt = super::realtime::apply("project", &cfg.stages.project);
    let mut stage = Project::new(&cfg.calibration, &cfg.orientation);
    let mut v = VerticalAccel::default();
    for s in rx {
        if is_eos(&s.header) {
            let _ = tx.send(VerticalAccel {
                header: s.header,
                ..VerticalAccel::default()
            });
            continue;
        }
        if stage.process(&s, &mut v) {
            v.header.hop_ns[HOP_PROJECT] = monotonic_ns();
            if tx.send(v).is_err() {
                return;
            }
        }
    }
}

fn barocorr(cfg: &Config, rx: Receiver<BaroSample>, tx: Sender<BaroHeight>) {
    let _rt = super::realtime::apply("barocorr", &cfg.stages.barocorr);
    let mut stage = BaroCorrect::new(&cfg.barometer);
    let mut h = BaroHeight::default();
    for s in rx {
        if stage.process(&s, &mut h) {
            h.header.hop_ns[HOP_BAROCORR] = monotonic_ns();
            if tx.send(h).is_err() {
                return;
            }
        }
    }
}

fn fuse(
    cfg: &Config,
    vrx: Receiver<VerticalAccel>,
    hrx: Receiver<BaroHeight>,
    tx: Sender<HeightEstimate>,
) {
    let _rt = super::realtime::apply("fuse", &cfg.stages.fuse);
    let mut stage = Fuse::new(&cfg.filter);
    let capacity = 2 * cfg.ipc.subscriber_buffer;
    let mut m = FuseMerge::new(capacity);
    // An input whose queue is full is not read: it stays in its bounded
    // channel and blocks the stages behind it, so the merge never overflows
    // (the other input holds what releases it: it was acquired earlier).
    let limit = capacity / 2;
    let mut est = HeightEstimate::default();
    let (never_v, never_h) = (
        crossbeam_channel::never::<VerticalAccel>(),
        crossbeam_channel::never::<BaroHeight>(),
    );
    let (mut v_open, mut h_open) = (true, true);
    loop {
        let (qa, qb) = m.queued();
        let (read_v, read_h) = (v_open && qa < limit, h_open && qb < limit);
        let flush = !read_v && !read_h;
        if !flush {
            select! {
                recv(if read_v { &vrx } else { &never_v }) -> r => match r {
                    Ok(v) => m.push_a(v),
                    Err(_) => v_open = false,
                },
                recv(if read_h { &hrx } else { &never_h }) -> r => match r {
                    Ok(b) => m.push_b(b),
                    Err(_) => h_open = false,
                },
            }
        }
        // nothing more can be read (inputs closed or both queues full): release by seq
        while let Some(x) = m.pop(flush) {
            match x {
                Merged::A(v) if is_eos(&v.header) => {
                    let _ = tx.send(HeightEstimate {
                        header: v.header,
                        ..HeightEstimate::default()
                    });
                }
                Merged::A(v) => {
                    if stage.process(&FuseInput::Vertical(v), &mut est) {
                        est.header.hop_ns[HOP_FUSE] = monotonic_ns();
                        if tx.send(est).is_err() {
                            return;
                        }
                    }
                }
                Merged::B(b) => {
                    stage.process(&FuseInput::Baro(b), &mut est);
                }
            }
        }
        if !v_open && !h_open && m.pending() == 0 {
            tracing::info!(
                stage = "fuse",
                "{}",
                super::stats::filter_line(&stage.counters(), &stage.consistency())
            );
            return;
        }
    }
}

/// Runs the chain until the source ends or SIGINT/SIGTERM.
pub fn run_inproc(cfg: &Config, opts: &RunOptions) -> anyhow::Result<RunSummary> {
    let cap = cfg.ipc.subscriber_buffer;
    let (imu_tx, imu_rx) = bounded::<ImuSample>(cap);
    let (baro_tx, baro_rx) = bounded::<BaroSample>(cap);
    let (v_tx, v_rx) = bounded::<VerticalAccel>(cap);
    let (h_tx, h_rx) = bounded::<BaroHeight>(cap);
    let (e_tx, e_rx) = bounded::<HeightEstimate>(cap);
    let (raw_tx, raw_rx) = match opts.record {
        Some(_) => {
            let (t, r) = bounded::<Record>(cap);
            (Some(t), Some(r))
        }
        None => (None, None),
    };
    let mut sink = match &opts.record {
        Some(d) => Some(RecordSink::create(
            d,
            "recorded by altifuse run",
            super::replayed(cfg),
        )?),
        None => None,
    };
    let mut stdout_est = match &opts.record {
        None => Some(EstimateWriter::new(std::io::BufWriter::new(
            std::io::stdout(),
        ))?),
        Some(_) => None,
    };
    let mut summary = RunSummary::default();
    thread::scope(|sc| -> anyhow::Result<()> {
        let acq = sc.spawn(|| acquire(cfg, imu_tx, baro_tx, raw_tx));
        sc.spawn(|| project(cfg, imu_rx, v_tx));
        sc.spawn(|| barocorr(cfg, baro_rx, h_tx));
        sc.spawn(|| fuse(cfg, v_rx, h_rx, e_tx));
        let never = crossbeam_channel::never::<Record>();
        let never_e = crossbeam_channel::never::<HeightEstimate>();
        let mut raw_rx = raw_rx;
        let mut est_open = true;
        while est_open || raw_rx.is_some() {
            select! {
                recv(raw_rx.as_ref().unwrap_or(&never)) -> r => match r {
                    Ok(rec) => {
                        if let Some(s) = sink.as_mut() {
                            s.raw(&rec)?;
                        }
                    }
                    Err(_) => raw_rx = None,
                },
                recv(if est_open { &e_rx } else { &never_e }) -> r => match r {
                    Ok(e) if is_eos(&e.header) => summary.reached_end = true,
                    Ok(e) => {
                        summary.estimates += 1;
                        if let Some(s) = sink.as_mut() {
                            s.estimate(&e)?;
                        } else if let Some(w) = stdout_est.as_mut() {
                            if w.write(&e).is_err() {
                                break;
                            }
                        }
                    }
                    Err(_) => est_open = false,
                },
            }
        }
        match acq.join() {
            Ok(r) => r,
            Err(_) => Err(anyhow::anyhow!("acquire thread panicked")),
        }
    })?;
    if let Some(mut s) = sink {
        s.flush()?;
        summary.raw_rows = s.raw_rows;
    }
    if let Some(mut w) = stdout_est {
        let _ = w.flush();
    }
    Ok(summary)
}
