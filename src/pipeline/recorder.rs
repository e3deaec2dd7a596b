//! The recorder: raw streams → `DIR/recording.csv` (recording v1),
//! estimates → `DIR/estimates.csv` (estimate v1). Used by `altifuse record`,
//! `altifuse daemon --record DIR` (in a thread of the daemon) and `run`.

use std::collections::VecDeque;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use altifuse_pipeline::config::Config;
use altifuse_pipeline::estimate::EstimateWriter;
use altifuse_pipeline::recording::{Record, RecordingWriter};
use altifuse_pipeline::transport::{
    is_eos, stop_requested, Inlet, Outlet, Progress, Transport, Waiter, BARO, ESTIMATE, IMU,
    PROGRESS, STAGE_RECORDER,
};
use altifuse_pipeline::wire::{monotonic_ns, BaroSample, HeightEstimate, ImuSample};
use anyhow::Context;

/// The two files of a recording session.
pub struct RecordSink {
    dir: PathBuf,
    rec: RecordingWriter<BufWriter<File>>,
    est: EstimateWriter<BufWriter<File>>,
    pub raw_rows: u64,
}

impl RecordSink {
    /// `replayed`: the recording the source replays, if it does; the record
    /// folder's files must not be it.
    pub fn create(dir: &Path, provenance: &str, replayed: Option<&Path>) -> anyhow::Result<Self> {
        let (rec_p, est_p) = (dir.join("recording.csv"), dir.join("estimates.csv"));
        let inputs: Vec<crate::paths::Named> = replayed
            .map(|r| ("the recording replayed", r))
            .into_iter()
            .collect();
        crate::paths::distinct(
            &inputs,
            &[
                ("the record's recording", &rec_p),
                ("the record's estimates", &est_p),
            ],
        )?;
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create record folder {}", dir.display()))?;
        let open = |name: &str| -> anyhow::Result<BufWriter<File>> {
            let p = dir.join(name);
            Ok(BufWriter::new(File::create(&p).with_context(|| {
                format!("cannot create {}", p.display())
            })?))
        };
        let mut rec = RecordingWriter::new(open("recording.csv")?)?;
        rec.comment(provenance)?;
        let est = EstimateWriter::new(open("estimates.csv")?)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            rec,
            est,
            raw_rows: 0,
        })
    }

    pub fn raw(&mut self, r: &Record) -> anyhow::Result<()> {
        self.raw_rows += 1;
        self.rec
            .write(r)
            .with_context(|| format!("writing {}/recording.csv", self.dir.display()))
    }

    pub fn estimate(&mut self, e: &HeightEstimate) -> anyhow::Result<()> {
        self.est
            .write(e)
            .with_context(|| format!("writing {}/estimates.csv", self.dir.display()))
    }

    pub fn estimates(&self) -> u64 {
        self.est.rows()
    }

    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.rec.flush()?;
        self.est.flush()?;
        Ok(())
    }
}

/// Puts the IMU and barometer streams (two services) back into acquisition
/// order by `seq`, which numbers every raw sample 1, 2, 3, …
#[derive(Default)]
pub struct RawMerge {
    imu: VecDeque<ImuSample>,
    baro: VecDeque<BaroSample>,
    last_seq: u64,
    waiting_since_ns: Option<u64>,
    /// Samples missing from the sequence.
    pub lost: u64,
}

/// A lone stream waits this long for a sample of the other one that may be in flight.
const MERGE_WAIT_NS: u64 = 200_000_000;

impl RawMerge {
    pub fn push_imu(&mut self, s: ImuSample) {
        self.imu.push_back(s);
    }
    pub fn push_baro(&mut self, s: BaroSample) {
        self.baro.push_back(s);
    }

    /// The sequence number of everything released so far.
    pub fn released(&self) -> u64 {
        self.last_seq
    }

    /// The next record in acquisition order, if known; `flush` releases
    /// whatever is queued (end of stream).
    pub fn pop(&mut self, flush: bool) -> Option<Record> {
        let si = self.imu.front().map(|s| s.header.seq);
        let sb = self.baro.front().map(|s| s.header.seq);
        let take_imu = match (si, sb) {
            (None, None) => {
                self.waiting_since_ns = None;
                return None;
            }
            (Some(a), Some(b)) => a < b,
            (Some(a), None) | (None, Some(a)) => {
                let next = a == self.last_seq + 1;
                let now = monotonic_ns();
                let waited = now - *self.waiting_since_ns.get_or_insert(now);
                if !(next || flush || waited > MERGE_WAIT_NS) {
                    return None;
                }
                si.is_some()
            }
        };
        self.waiting_since_ns = None;
        let (seq, rec) = if take_imu {
            let s = self.imu.pop_front()?;
            (s.header.seq, Record::Imu(s))
        } else {
            let s = self.baro.pop_front()?;
            (s.header.seq, Record::Baro(s))
        };
        if self.last_seq != 0 && seq > self.last_seq + 1 {
            self.lost += seq - self.last_seq - 1;
        }
        self.last_seq = self.last_seq.max(seq);
        Some(rec)
    }
}

/// What a recording session wrote.
#[derive(Debug, Clone, Copy, Default)]
pub struct RecordSummary {
    pub raw_rows: u64,
    pub estimates: u64,
    pub raw_lost: u64,
    pub estimates_lost: u64,
    pub end_of_stream: bool,
}

/// Records from the running daemon until the end-of-stream estimate, a
/// signal, or `stop`. `progress` publishes how far it got (the daemon's
/// replay waits for it). `ready` is set once every subscriber exists.
pub fn record_ipc(
    cfg: &Config,
    dir: &Path,
    stop: &AtomicBool,
    ready: &AtomicBool,
    progress: bool,
) -> anyhow::Result<RecordSummary> {
    let t = Transport::new("altifuse.recorder", &cfg.ipc)?;
    let imu: Inlet<ImuSample> = t.subscriber(&IMU)?;
    let baro: Inlet<BaroSample> = t.subscriber(&BARO)?;
    let est: Inlet<HeightEstimate> = t.subscriber(&ESTIMATE)?;
    if !progress {
        // `altifuse record`, not the daemon's own recorder
        super::note_if_waiting(
            "altifuse record",
            &cfg.ipc.prefix,
            IMU.suffix,
            imu.publishers(),
        );
    }
    let mut prog: Option<Outlet<Progress>> = if progress {
        Some(t.publisher(&PROGRESS)?)
    } else {
        None
    };
    let waiter = Waiter::new(&[imu.fd(), baro.fd(), est.fd()])?;
    // `altifuse record` is not told what the daemon replays: the daemon's
    // lock file says it
    let daemon_replays = if progress {
        None
    } else {
        super::lock::running(&cfg.ipc).and_then(|r| r.replay)
    };
    let mut sink = RecordSink::create(
        dir,
        &format!(
            "recorded by altifuse from the daemon at ipc.prefix = {}",
            cfg.ipc.prefix
        ),
        daemon_replays.as_deref().or(super::replayed(cfg)),
    )?;
    ready.store(true, Ordering::SeqCst);
    let mut merge = RawMerge::default();
    let mut sum = RecordSummary::default();
    let mut last_imu_count = 0u64;
    let mut acked = 0u64;
    let mut last_flush = monotonic_ns();
    while !stop.load(Ordering::Relaxed) && !stop_requested() {
        waiter.wait(100);
        imu.clear_events();
        baro.clear_events();
        est.clear_events();
        let mut eos = false;
        loop {
            let mut got = false;
            while let Some(s) = imu.receive() {
                got = true;
                if !is_eos(&s.header) {
                    merge.push_imu(s);
                }
            }
            while let Some(s) = baro.receive() {
                got = true;
                merge.push_baro(s);
            }
            while let Some(e) = est.receive() {
                got = true;
                if is_eos(&e.header) {
                    eos = true;
                    continue;
                }
                let c = e.header.imu_count;
                if last_imu_count != 0 && c > last_imu_count + 1 {
                    sum.estimates_lost += c - last_imu_count - 1;
                }
                last_imu_count = c;
                sink.estimate(&e)?;
            }
            while let Some(r) = merge.pop(eos) {
                sink.raw(&r)?;
            }
            if !got {
                break;
            }
        }
        if let Some(p) = prog.as_mut() {
            if merge.released() != acked {
                acked = merge.released();
                p.send(&Progress {
                    seq: acked,
                    stage: STAGE_RECORDER,
                    _reserved: 0,
                });
            }
        }
        if eos {
            sum.end_of_stream = true;
            break;
        }
        let now = monotonic_ns();
        if now - last_flush > 1_000_000_000 {
            sink.flush()?;
            last_flush = now;
        }
    }
    while let Some(r) = merge.pop(true) {
        sink.raw(&r)?;
    }
    sink.flush()?;
    sum.raw_rows = sink.raw_rows;
    sum.estimates = sink.estimates();
    sum.raw_lost = merge.lost;
    Ok(sum)
}

#[cfg(test)]
mod tests {
    use super::*;
    use altifuse_pipeline::wire::Header;

    fn imu(seq: u64) -> ImuSample {
        ImuSample {
            header: Header {
                seq,
                ..Header::default()
            },
            ..ImuSample::default()
        }
    }

    fn baro(seq: u64) -> BaroSample {
        BaroSample {
            header: Header {
                seq,
                ..Header::default()
            },
            ..BaroSample::default()
        }
    }

    fn seq(r: Record) -> u64 {
        match r {
            Record::Imu(s) => s.header.seq,
            Record::Baro(s) => s.header.seq,
            _ => 0,
        }
    }

    #[test]
    fn raw_streams_come_out_in_acquisition_order() {
        let mut m = RawMerge::default();
        m.push_imu(imu(1));
        m.push_imu(imu(2));
        m.push_imu(imu(4));
        assert_eq!(m.pop(false).map(seq), Some(1));
        assert_eq!(m.pop(false).map(seq), Some(2));
        // 3 may be a barometer sample still in flight
        assert!(m.pop(false).is_none());
        m.push_baro(baro(3));
        assert_eq!(m.pop(false).map(seq), Some(3));
        assert_eq!(m.pop(false).map(seq), Some(4));
        assert_eq!(m.lost, 0);
        m.push_imu(imu(7));
        assert!(m.pop(false).is_none());
        assert_eq!(m.pop(true).map(seq), Some(7));
        assert_eq!(m.lost, 2);
    }
}
