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

use super::stats::{LossSplit, NewRun};

/// The two files of a recording session. When acquire restarts with its
/// source's clock (a new run: see [`NewRun`]), each stream goes on in a new
/// folder, `DIR/run2/`, `DIR/run3/`, …, with the same two file names, so
/// that every file the recorder writes replays on its own (one file with
/// its time starting again would not).
pub struct RecordSink {
    /// The record folder, opened and `flock`ed for as long as the session
    /// writes into it (see [`RecordSink::create`]).
    _lock: File,
    dir: PathBuf,
    provenance: String,
    replayed: Option<PathBuf>,
    rec: RecordingWriter<BufWriter<File>>,
    est: EstimateWriter<BufWriter<File>>,
    /// The run each file belongs to (1: `DIR` itself).
    rec_run: u32,
    est_run: u32,
    est_rows: u64,
    pub raw_rows: u64,
}

/// The folder of run `run` of a recording in `dir`.
pub fn run_dir(dir: &Path, run: u32) -> PathBuf {
    if run <= 1 {
        dir.to_path_buf()
    } else {
        dir.join(format!("run{run}"))
    }
}

impl RecordSink {
    /// `replayed`: the recording the source replays, if it does; the record
    /// folder's files must not be it.
    ///
    /// Nothing recorded before is lost: a folder that holds a session
    /// already (its `recording.csv`, `estimates.csv` or a `runN/` of a later
    /// run) is refused, naming what is there, as is a folder another
    /// recorder is writing into (a daemon's `--record`, an `altifuse
    /// record`): each holds an exclusive `flock` on the folder itself, which
    /// the kernel drops however the process ends. The two used to overwrite
    /// the old session (its `runN/` left behind, claiming to continue the
    /// new one) or interleave their lines in one file.
    pub fn create(dir: &Path, provenance: &str, replayed: Option<&Path>) -> anyhow::Result<Self> {
        let inputs: Vec<crate::paths::Named> = replayed
            .map(|r| ("the recording replayed", r))
            .into_iter()
            .collect();
        for (what, name) in [
            ("the record's recording", "recording.csv"),
            ("the record's estimates", "estimates.csv"),
        ] {
            crate::paths::distinct(&inputs, &[(what, &dir.join(name))])?;
        }
        let lock = lock_folder(dir)?;
        refuse_a_session_in(dir)?;
        let rec = Self::open_recording(dir, 1, provenance, replayed)?;
        let est = Self::open_estimates(dir, 1, replayed)?;
        Ok(Self {
            _lock: lock,
            dir: dir.to_path_buf(),
            provenance: provenance.to_string(),
            replayed: replayed.map(Path::to_path_buf),
            rec,
            est,
            rec_run: 1,
            est_run: 1,
            est_rows: 0,
            raw_rows: 0,
        })
    }

    fn open(
        dir: &Path,
        run: u32,
        name: &str,
        what: &str,
        replayed: Option<&Path>,
    ) -> anyhow::Result<BufWriter<File>> {
        let dir = run_dir(dir, run);
        let p = dir.join(name);
        let inputs: Vec<crate::paths::Named> = replayed
            .map(|r| ("the recording replayed", r))
            .into_iter()
            .collect();
        crate::paths::distinct(&inputs, &[(what, &p)])?;
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create record folder {}", dir.display()))?;
        // never over a file: the folder held no session when it was locked
        let f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&p)
            .with_context(|| format!("cannot create {}", p.display()))?;
        Ok(BufWriter::new(f))
    }

    fn open_recording(
        dir: &Path,
        run: u32,
        provenance: &str,
        replayed: Option<&Path>,
    ) -> anyhow::Result<RecordingWriter<BufWriter<File>>> {
        let f = Self::open(
            dir,
            run,
            "recording.csv",
            "the record's recording",
            replayed,
        )?;
        let mut rec = RecordingWriter::new(f)?;
        rec.comment(provenance)?;
        if run > 1 {
            rec.comment(&format!(
                "run {run}: acquire restarted and its source's clock with it; run {} is in {}",
                run - 1,
                run_dir(dir, run - 1).display()
            ))?;
        }
        Ok(rec)
    }

    fn open_estimates(
        dir: &Path,
        run: u32,
        replayed: Option<&Path>,
    ) -> anyhow::Result<EstimateWriter<BufWriter<File>>> {
        let f = Self::open(
            dir,
            run,
            "estimates.csv",
            "the record's estimates",
            replayed,
        )?;
        Ok(EstimateWriter::new(f)?)
    }

    /// The raw stream begins a new run: its file is finished, the next opened.
    pub fn new_raw_run(&mut self) -> anyhow::Result<()> {
        self.rec.flush()?;
        self.rec_run += 1;
        self.rec = Self::open_recording(
            &self.dir,
            self.rec_run,
            &self.provenance,
            self.replayed.as_deref(),
        )?;
        Ok(())
    }

    /// The estimate stream begins a new run.
    pub fn new_estimate_run(&mut self) -> anyhow::Result<()> {
        self.est.flush()?;
        self.est_rows += self.est.rows();
        self.est_run += 1;
        self.est = Self::open_estimates(&self.dir, self.est_run, self.replayed.as_deref())?;
        Ok(())
    }

    /// Runs recorded (1 unless acquire restarted with a new clock).
    pub fn runs(&self) -> u32 {
        self.rec_run.max(self.est_run)
    }

    pub fn raw(&mut self, r: &Record) -> anyhow::Result<()> {
        self.raw_rows += 1;
        let (dir, run) = (&self.dir, self.rec_run);
        self.rec
            .write(r)
            .with_context(|| format!("writing {}/recording.csv", run_dir(dir, run).display()))
    }

    pub fn estimate(&mut self, e: &HeightEstimate) -> anyhow::Result<()> {
        let dir = &self.dir;
        let run = self.est_run;
        self.est
            .write(e)
            .with_context(|| format!("writing {}/estimates.csv", run_dir(dir, run).display()))
    }

    pub fn estimates(&self) -> u64 {
        self.est_rows + self.est.rows()
    }

    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.rec.flush()?;
        self.est.flush()?;
        Ok(())
    }
}

/// Creates the record folder and takes its exclusive `flock` (held by the
/// returned descriptor), or says that another recorder writes into it.
fn lock_folder(dir: &Path) -> anyhow::Result<File> {
    use std::os::fd::AsRawFd;
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create record folder {}", dir.display()))?;
    let f =
        File::open(dir).with_context(|| format!("cannot open record folder {}", dir.display()))?;
    // SAFETY: flock on a descriptor this process owns.
    if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        anyhow::bail!(
            "another recorder is writing into {} (a daemon's --record or an `altifuse record`): give this one a folder of its own",
            dir.display()
        );
    }
    Ok(f)
}

/// Refuses a folder that holds a recorded session: its two files, or the
/// folder of a later run.
fn refuse_a_session_in(dir: &Path) -> anyhow::Result<()> {
    let mut found: Option<PathBuf> = ["recording.csv", "estimates.csv"]
        .iter()
        .map(|n| dir.join(n))
        .find(|p| p.symlink_metadata().is_ok());
    if found.is_none() {
        let entries = std::fs::read_dir(dir)
            .with_context(|| format!("cannot read record folder {}", dir.display()))?;
        let mut runs: Vec<PathBuf> = entries
            .flatten()
            .filter(|e| {
                e.file_name()
                    .to_str()
                    .and_then(|n| n.strip_prefix("run"))
                    .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
            })
            .map(|e| e.path())
            .collect();
        runs.sort();
        found = runs.into_iter().next();
    }
    match found {
        None => Ok(()),
        Some(p) => anyhow::bail!(
            "{} holds a recording already ({} is there): record into a new folder, or move that session away first (its recording.csv, estimates.csv and run2/, run3/, … go together)",
            dir.display(),
            p.display()
        ),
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
        // a restarted acquire numbers from 1 again: what is released (and
        // acknowledged to its flow control) is counted in its numbers
        self.last_seq = seq;
        Some(rec)
    }
}

/// A raw record into `sink`, in a new run's files if it begins one.
fn raw(
    sink: &mut RecordSink,
    run: &mut NewRun,
    tally: &mut EstimateTally,
    r: &Record,
) -> anyhow::Result<()> {
    let h = match r {
        Record::Imu(s) => &s.header,
        Record::Baro(s) => &s.header,
        _ => return sink.raw(r),
    };
    if run.observe(h) {
        sink.new_raw_run()?;
    }
    if let Record::Imu(s) = r {
        tally.imu(sink.rec_run, s.header.imu_count);
    }
    sink.raw(r)
}

/// One run's IMU samples as far as the recorder knows them, and its estimates.
#[derive(Debug, Default, Clone, Copy)]
struct RunTally {
    /// The IMU sample of the first raw IMU sample recorded (0: none).
    first_imu: u64,
    /// The highest IMU sample known: recorded raw, estimated, or counted
    /// by the end of stream (IMU samples are numbered 1, 2, 3, … per run).
    last_imu: u64,
    /// The IMU samples of the first and last estimate (0: none).
    first_estimate: u64,
    last_estimate: u64,
    estimates: u64,
}

/// The estimates missing from what the recorder writes: per run, every IMU
/// sample it knows of (each gets one estimate) whose estimate is not in the
/// run's estimates.csv. It used to count only the gaps between two
/// estimates of a run, so the estimates lost at a run's start or end (a
/// stage restarted there: the tail a killed fuse held, the first ones of a
/// new run) were missing from estimates.csv but not from the count.
#[derive(Debug)]
pub struct EstimateTally {
    runs: Vec<RunTally>,
    /// The recorder attached to a running source: the first run's
    /// estimates before the first it could see are not missing.
    attached: bool,
    /// The gaps between estimates, lost by the recorder or upstream.
    split: LossSplit,
}

impl EstimateTally {
    /// `attached`: the source was running when the recorder subscribed;
    /// `buffer`: its estimate subscriber's queue.
    pub fn new(attached: bool, buffer: usize) -> Self {
        Self {
            runs: Vec::with_capacity(4),
            attached,
            split: LossSplit::new(buffer),
        }
    }

    fn run(&mut self, run: u32) -> &mut RunTally {
        let i = run.max(1) as usize - 1;
        if self.runs.len() <= i {
            // rare (a new run): allocates
            self.runs.resize(i + 1, RunTally::default());
        }
        &mut self.runs[i]
    }

    /// A raw IMU sample of run `run` (1: the first) recorded.
    pub fn imu(&mut self, run: u32, imu_count: u64) {
        let r = self.run(run);
        if r.first_imu == 0 {
            r.first_imu = imu_count;
        }
        r.last_imu = r.last_imu.max(imu_count);
    }

    /// The end of stream, after `imu_count` IMU samples of run `run`.
    pub fn end_of_stream(&mut self, run: u32, imu_count: u64) {
        let r = self.run(run);
        r.last_imu = r.last_imu.max(imu_count);
    }

    /// An estimate of run `run` written, of IMU sample `imu_count`.
    pub fn estimate(&mut self, run: u32, imu_count: u64) {
        let r = self.run(run);
        if r.first_estimate == 0 {
            r.first_estimate = imu_count;
        }
        r.last_estimate = imu_count;
        r.last_imu = r.last_imu.max(imu_count);
        r.estimates += 1;
        self.split.received(imu_count);
    }

    /// The estimate subscriber's queue was found empty.
    pub fn drained(&mut self) {
        self.split.drained();
    }

    /// Whether the newest estimate lags the newest IMU sample recorded
    /// (estimates still in flight, or lost).
    pub fn behind(&self) -> bool {
        self.runs
            .last()
            .is_some_and(|r| r.last_estimate < r.last_imu)
    }

    /// (estimates missing in all, of them after the last run's last
    /// estimate, of them lost by the recorder itself: its queue overflowed).
    pub fn missing(&self) -> (u64, u64, u64) {
        let mut total = 0;
        for (i, r) in self.runs.iter().enumerate() {
            let first = if i == 0 && self.attached {
                // what came before the recorder is not missing
                match (r.first_imu, r.first_estimate) {
                    (0, e) => e,
                    (m, 0) => m,
                    (m, e) => m.min(e),
                }
            } else {
                1
            };
            if r.last_imu >= first && first > 0 {
                total += (r.last_imu - first + 1).saturating_sub(r.estimates);
            }
        }
        let at_end = self
            .runs
            .last()
            .map_or(0, |r| r.last_imu.saturating_sub(r.last_estimate));
        (total, at_end.min(total), self.split.own.min(total))
    }
}

/// What a recording session wrote.
#[derive(Debug, Clone, Copy, Default)]
pub struct RecordSummary {
    pub raw_rows: u64,
    pub estimates: u64,
    pub raw_lost: u64,
    /// Estimates missing from the estimates files: IMU samples the recorder
    /// knows of (each gets one estimate) whose estimate it did not write.
    pub estimates_lost: u64,
    /// Of them, after the last estimate written: the end, lost by a stage
    /// (or not yet made when the recording stopped).
    pub estimates_lost_at_end: u64,
    /// Of them, lost by the recorder itself (its queue overflowed); the
    /// others were lost upstream (a stage restarted or dropped them).
    pub estimates_lost_by_recorder: u64,
    pub end_of_stream: bool,
    /// Runs of the source recorded (more than 1: acquire restarted with its
    /// clock; each further run is in `DIR/runN/`).
    pub runs: u32,
}

/// What `summary` says of the estimates missing: "N estimates lost (M of
/// them by the recorder, K after the last one written)".
pub fn estimates_lost_line(s: &RecordSummary) -> String {
    let mut line = format!(
        "{} lost: {} by the recorder, the others upstream (a stage restarted or dropped them)",
        crate::counted(s.estimates_lost, "estimate", "estimates"),
        s.estimates_lost_by_recorder
    );
    if s.estimates_lost_at_end > 0 {
        line += &format!(
            ", {} of them after the last one written (the IMU samples recorded last)",
            s.estimates_lost_at_end
        );
    }
    line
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
    // `altifuse record` is not told what the daemon replays: the daemon's
    // lock file says it
    let daemon_replays = if progress {
        None
    } else {
        super::lock::running(&cfg.ipc).and_then(|r| r.replay)
    };
    // the folder first: a refused one is said before anything attaches
    let mut sink = RecordSink::create(
        dir,
        &format!(
            "recorded by altifuse from the daemon at ipc.prefix = {}",
            cfg.ipc.prefix
        ),
        daemon_replays.as_deref().or(super::replayed(cfg)),
    )?;
    let t = Transport::new("altifuse.recorder", &cfg.ipc)?;
    // the estimates first: an estimate comes after its IMU sample, so every
    // IMU sample recorded then has its estimate come (or lost)
    let est: Inlet<HeightEstimate> = t.subscriber(&ESTIMATE)?;
    let imu: Inlet<ImuSample> = t.subscriber(&IMU)?;
    let baro: Inlet<BaroSample> = t.subscriber(&BARO)?;
    // the daemon's own recorder starts before the source; `altifuse
    // record` may attach to a running one
    let attached = !progress && imu.publishers() > 0;
    if !progress {
        // `altifuse record`, not the daemon's own recorder
        super::note_if_waiting(
            "altifuse record",
            &cfg.ipc.prefix,
            IMU.suffix,
            imu.publishers(),
        );
    }
    let mut tally = EstimateTally::new(attached, est.buffer_size());
    let mut prog: Option<Outlet<Progress>> = if progress {
        Some(t.publisher(&PROGRESS)?)
    } else {
        None
    };
    let waiter = Waiter::new(&[imu.fd(), baro.fd(), est.fd()])?;
    ready.store(true, Ordering::SeqCst);
    let mut merge = RawMerge::default();
    let mut sum = RecordSummary::default();
    let (mut raw_run, mut est_run) = (NewRun::default(), NewRun::default());
    let mut acked = 0u64;
    let mut last_flush = monotonic_ns();
    let mut eos = false;
    let mut streams = Streams {
        imu: &imu,
        baro: &baro,
        est: &est,
    };
    while !stop.load(Ordering::Relaxed) && !stop_requested() {
        waiter.wait(100);
        eos = streams.receive(
            &mut sink,
            &mut merge,
            &mut tally,
            &mut raw_run,
            &mut est_run,
        )?;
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
    if !eos {
        // stopped: what is queued still belongs to the recording, and
        // `altifuse record`'s last estimates are still on their way (the
        // daemon's own recorder is stopped after the stages: nothing is)
        let until = monotonic_ns() + if progress { 0 } else { END_DRAIN_NS };
        loop {
            if streams.receive(
                &mut sink,
                &mut merge,
                &mut tally,
                &mut raw_run,
                &mut est_run,
            )? {
                sum.end_of_stream = true;
                break;
            }
            if !tally.behind() || monotonic_ns() >= until {
                break;
            }
            waiter.wait(10);
        }
    }
    while let Some(r) = merge.pop(true) {
        raw(&mut sink, &mut raw_run, &mut tally, &r)?;
    }
    sink.flush()?;
    sum.runs = sink.runs();
    sum.raw_rows = sink.raw_rows;
    sum.estimates = sink.estimates();
    sum.raw_lost = merge.lost;
    (
        sum.estimates_lost,
        sum.estimates_lost_at_end,
        sum.estimates_lost_by_recorder,
    ) = tally.missing();
    Ok(sum)
}

/// How long a stopped `altifuse record` waits for the estimates of the IMU
/// samples it recorded last (in flight: a few ms behind).
const END_DRAIN_NS: u64 = 500_000_000;

/// The recorder's three subscriptions.
struct Streams<'a> {
    imu: &'a Inlet<ImuSample>,
    baro: &'a Inlet<BaroSample>,
    est: &'a Inlet<HeightEstimate>,
}

impl Streams<'_> {
    /// Receives everything queued into the files; true at the end of stream.
    fn receive(
        &mut self,
        sink: &mut RecordSink,
        merge: &mut RawMerge,
        tally: &mut EstimateTally,
        raw_run: &mut NewRun,
        est_run: &mut NewRun,
    ) -> anyhow::Result<bool> {
        self.imu.clear_events();
        self.baro.clear_events();
        self.est.clear_events();
        let mut eos = false;
        loop {
            let mut got = false;
            while let Some(s) = self.imu.receive() {
                got = true;
                if is_eos(&s.header) {
                    // the raw stream's run: the marker follows its last sample
                    tally.end_of_stream(sink.rec_run.max(sink.est_run), s.header.imu_count);
                } else {
                    merge.push_imu(s);
                }
            }
            while let Some(s) = self.baro.receive() {
                got = true;
                merge.push_baro(s);
            }
            while let Some(e) = self.est.receive() {
                got = true;
                if is_eos(&e.header) {
                    eos = true;
                    continue;
                }
                if est_run.observe(&e.header) {
                    sink.new_estimate_run()?;
                }
                tally.estimate(sink.est_run, e.header.imu_count);
                sink.estimate(&e)?;
            }
            tally.drained();
            while let Some(r) = merge.pop(eos) {
                raw(sink, raw_run, tally, &r)?;
            }
            if !got {
                return Ok(eos);
            }
        }
    }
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
    fn a_folder_with_a_session_or_another_recorder_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("rec");
        let sink = RecordSink::create(&dir, "first", None).unwrap();
        // a second recorder while the first writes: refused, the first's
        // files untouched
        let e = RecordSink::create(&dir, "second", None)
            .err()
            .expect("a second recorder refused")
            .to_string();
        assert!(e.contains("another recorder") && e.contains("rec"), "{e}");
        drop(sink);
        let held = std::fs::read(dir.join("recording.csv")).unwrap();
        assert!(String::from_utf8_lossy(&held).contains("# first"));
        // once it is done, the folder holds a session: refused, naming the file
        let e = RecordSink::create(&dir, "again", None)
            .err()
            .expect("a recorded session refused")
            .to_string();
        assert!(
            e.contains("holds a recording") && e.contains("recording.csv"),
            "{e}"
        );
        assert_eq!(std::fs::read(dir.join("recording.csv")).unwrap(), held);
        // a later run's folder alone is a session too
        let only_run = d.path().join("only_run");
        std::fs::create_dir_all(only_run.join("run2")).unwrap();
        let e = RecordSink::create(&only_run, "x", None)
            .err()
            .expect("a run2/ refused")
            .to_string();
        assert!(e.contains("run2"), "{e}");
        assert!(!only_run.join("recording.csv").exists());
        // an existing folder without a session is fine
        let empty = d.path().join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        std::fs::write(empty.join("notes.txt"), "mine").unwrap();
        drop(RecordSink::create(&empty, "x", None).unwrap());
        assert_eq!(std::fs::read(empty.join("notes.txt")).unwrap(), b"mine");
    }

    #[test]
    fn every_estimate_missing_is_counted_at_a_runs_start_and_end_too() {
        let mut t = EstimateTally::new(false, 256);
        // run 1: IMU 1..=20 recorded, estimates of 1..=15 but 4 and 5: two
        // in a gap, five at the end (a fuse killed with them)
        for c in 1..=20 {
            t.imu(1, c);
        }
        for c in (1..=15).filter(|c| ![4, 5].contains(c)) {
            t.estimate(1, c);
        }
        t.drained();
        assert_eq!(t.missing(), (7, 5, 0));
        // run 2 (acquire restarted): its first 3 estimates never came; it
        // ended (the end of stream after 30 IMU samples) with all the rest
        for c in 1..=30 {
            t.imu(2, c);
        }
        for c in 4..=30 {
            t.estimate(2, c);
        }
        t.end_of_stream(2, 30);
        t.drained();
        // the old count: the gap of run 1 only (2)
        assert_eq!(t.missing(), (10, 0, 0));
        assert!(!t.behind());
        // the end of stream counts IMU samples the recorder did not see
        t.end_of_stream(2, 32);
        assert_eq!(t.missing(), (12, 2, 0));
    }

    #[test]
    fn an_attached_recorder_misses_nothing_before_it_came() {
        let mut t = EstimateTally::new(true, 256);
        // estimates of IMU samples recorded before the raw stream's first
        t.estimate(1, 98);
        t.estimate(1, 99);
        for c in 100..=110 {
            t.imu(1, c);
            t.estimate(1, c);
        }
        t.drained();
        assert_eq!(t.missing(), (0, 0, 0));
        // raw ahead of the estimates: in flight, then lost if they never come
        t.imu(1, 111);
        assert!(t.behind());
        assert_eq!(t.missing(), (1, 1, 0));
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
