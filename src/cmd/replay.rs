//! `altifuse replay RECORDING --out EST.csv`: the estimator offline, as fast as it goes.
//!
//! The same stage values as the daemon's processes (`altifuse_stages::Estimator`),
//! driven in recording order.

use std::fs::File;
use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use altifuse_pipeline::config::FilterMode;
use altifuse_pipeline::estimate::EstimateWriter;
use altifuse_pipeline::events::EventWriter;
use altifuse_pipeline::import::Format;
use altifuse_pipeline::recording::{Gap, Record, RecordingReader};
use altifuse_pipeline::wire::{HeightEstimate, VerticalAccel, BARO_REFERENCE};
use altifuse_pipeline::Config;
use altifuse_stages::estimator::Prepass;
use altifuse_stages::steps::StepClassifier;
use altifuse_stages::{Consistency, Estimator, FuseCounters};
use anyhow::{bail, Context};

use crate::pipeline::stats::filter_line;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FilterArg {
    /// The seed's 2-state filter.
    Paper,
    /// 3 states with bias, gating, rest detection (the default).
    Default,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Recording v1 (or another format, with --from); - reads standard input.
    pub recording: PathBuf,
    /// Estimate file to write (estimate v1); - writes standard output.
    #[arg(long)]
    pub out: PathBuf,
    /// Configuration file (default: $ALTIFUSE_CONFIG, ./config.toml, built-in).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override `filter.mode`.
    #[arg(long, value_enum)]
    pub filter: Option<FilterArg>,
    /// Skip malformed lines (counted and reported) instead of stopping at the first.
    #[arg(long)]
    pub skip_bad_lines: bool,
    /// Read another format through its importer (ipin, phyphox, coremotion, xbus, mtmanager).
    #[arg(long, value_name = "FORMAT")]
    pub from: Option<String>,
    /// With --from coremotion: the episode of the folder RECORDING (a row of its episodes.csv).
    #[arg(long, value_name = "EPISODE")]
    pub episode: Option<String>,
    /// Also run the step classifier and write its events (steps, stairs,
    /// elevator rides) as CSV: t_start,t_end,kind,mode,rise_m.
    #[arg(long, value_name = "EVENTS.csv")]
    pub events: Option<PathBuf>,
    /// With --events: count floors of this height (overrides `steps.floor_height_m`;
    /// neither set: transits only).
    #[arg(long, value_name = "M", requires = "events")]
    pub floor_height_m: Option<f64>,
    /// Smooth the estimates offline (Rauch–Tung–Striebel: each height from
    /// the barometer before and after it, not only before).
    #[arg(long)]
    pub smooth: bool,
    /// With --smooth: smooth each estimate with this much of what came
    /// after it, holding ~2× this in memory (~0.65 KB per IMU sample);
    /// 0 = the whole recording at once, written at the end.
    #[arg(long, value_name = "S", default_value_t = DEFAULT_SMOOTH_LAG_S, requires = "smooth")]
    pub smooth_lag: f64,
    /// Also write the summary as JSON (counts, what the filter did, the
    /// NIS), for scripts; - writes standard output.
    #[arg(long, value_name = "FILE.json")]
    pub json: Option<PathBuf>,
    /// No progress bar and no summary.
    #[arg(long, short)]
    pub quiet: bool,
}

/// The summary as JSON (`replay --json`).
pub fn summary_json(
    recording: &Path,
    s: &Summary,
    smoothed: bool,
    events: bool,
) -> serde_json::Value {
    let c = &s.filter;
    let secs = s.elapsed.as_secs_f64();
    let gaps: Vec<serde_json::Value> = s
        .gaps
        .iter()
        .map(|g| {
            serde_json::json!({"line": g.line, "stream": g.stream, "from_s": g.from_s, "to_s": g.to_s})
        })
        .collect();
    serde_json::json!({
        "recording": recording.display().to_string(),
        "imu_samples": s.imu,
        "baro_samples": s.baro,
        "reference_samples": s.reference,
        "reference_changes": s.reference_changes,
        "estimates": s.estimates,
        "elapsed_s": secs,
        "imu_samples_per_s": if secs > 0.0 { s.imu as f64 / secs } else { 0.0 },
        "skipped_lines": s.skipped,
        "first_skipped": s.first_skipped,
        "gap_count": s.gap_count,
        "gaps": gaps,
        "events": if events { Some(s.events) } else { None },
        "smoothed": smoothed,
        "unbridged": s.unbridged,
        "filter": {
            "imu_samples": c.imu_samples,
            "baro_fused": c.baro_fused,
            "baro_rejected": c.baro_rejected,
            "baro_invalid": c.baro_invalid,
            "baro_without_imu": c.baro_without_imu,
            "gate_reopens": c.gate_reopens,
            "zupts": c.zupts,
            "stationary_fraction": if c.imu_samples > 0 {
                c.stationary_samples as f64 / c.imu_samples as f64
            } else {
                0.0
            },
            "accel_invalid": c.accel_invalid,
            "time_gaps": c.time_gaps,
            "time_backwards": c.time_backwards,
            "filter_resets": c.filter_resets,
        },
        "nis": {
            "mean": s.consistency.mean_nis(),
            "moving": s.consistency.mean_nis_moving(),
            "at_rest": s.consistency.mean_nis_at_rest(),
        },
    })
}

/// What a replay did.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    pub imu: u64,
    /// The worn barometer's samples (the ones fused).
    pub baro: u64,
    /// The reference barometer's (it corrects the weather, not the height).
    pub reference: u64,
    /// Pressure changes faster than weather that the reference saw and its
    /// correction followed (a ventilation, a door, a front).
    pub reference_changes: u64,
    pub estimates: u64,
    pub skipped: u64,
    pub first_skipped: Vec<String>,
    pub gaps: Vec<Gap>,
    pub gap_count: u64,
    pub elapsed: Duration,
    pub events: u64,
    /// What the filter did (gate, zero-velocity updates, resets).
    pub filter: FuseCounters,
    /// NIS of the fused barometer samples (1 on average when the noise model fits).
    pub consistency: Consistency,
    /// With smoothing: links of the filter's chain it could not bridge
    /// (0 normally; there it kept the filter's own estimate).
    pub unbridged: Option<u64>,
}

/// The step classifier and where its events go (`--events`).
pub struct EventsOut<W: Write> {
    pub classifier: StepClassifier,
    pub writer: EventWriter<W>,
    error: Option<std::io::Error>,
}

impl<W: Write> EventsOut<W> {
    pub fn new(classifier: StepClassifier, writer: EventWriter<W>) -> Self {
        Self {
            classifier,
            writer,
            error: None,
        }
    }

    fn push(&mut self, vertical: &VerticalAccel, e: &HeightEstimate) {
        let (w, err) = (&mut self.writer, &mut self.error);
        self.classifier.push(e, vertical, &mut |ev| {
            if let Err(x) = w.write(ev) {
                err.get_or_insert(x);
            }
        });
    }

    fn finish(&mut self) -> anyhow::Result<u64> {
        let (w, err) = (&mut self.writer, &mut self.error);
        self.classifier.finish(&mut |ev| {
            if let Err(x) = w.write(ev) {
                err.get_or_insert(x);
            }
        });
        if let Some(e) = self.error.take() {
            return Err(e).context("cannot write events");
        }
        self.writer.flush().context("cannot write events")?;
        Ok(self.writer.rows())
    }
}

/// Options of [`replay`].
#[derive(Debug, Clone, Default)]
pub struct Options {
    pub skip_bad_lines: bool,
    pub progress: bool,
    /// Smooth offline (`--smooth`).
    pub smooth: bool,
    /// Its lag (`--smooth-lag`): 0 = the whole recording at once.
    pub smooth_lag_s: f64,
}

/// `--smooth-lag`'s default, s: each estimate is smoothed with at least
/// this much of what came after it.
pub const DEFAULT_SMOOTH_LAG_S: f64 = 120.0;

/// Where the estimates go: written as they come, or, when smoothing, held
/// until the recording is in, smoothed, and then written.
struct Sink<'a, W: Write, V: Write> {
    out: &'a mut EstimateWriter<W>,
    events: Option<&'a mut EventsOut<V>>,
    /// Smoothing: the estimates not written yet, and what the step
    /// classifier reads of each sample's vertical acceleration (its value,
    /// the specific force).
    held: Option<(Vec<HeightEstimate>, Vec<[f64; 2]>)>,
    /// Smoothing with bounded memory: estimates older than this behind the
    /// newest are smoothed and written once twice this much is held; 0 =
    /// the whole recording at once.
    lag_s: f64,
}

impl<'a, W: Write, V: Write> Sink<'a, W, V> {
    fn new(
        smooth: bool,
        lag_s: f64,
        out: &'a mut EstimateWriter<W>,
        events: Option<&'a mut EventsOut<V>>,
    ) -> Self {
        Self {
            out,
            events,
            held: smooth.then(|| (Vec::new(), Vec::new())),
            lag_s,
        }
    }

    #[inline]
    fn push(&mut self, est: &mut Estimator, e: &HeightEstimate) -> anyhow::Result<()> {
        match &mut self.held {
            None => {
                self.out.write(e).context("cannot write estimates")?;
                if let Some(ev) = self.events.as_deref_mut() {
                    ev.push(est.last_vertical(), e);
                }
            }
            Some((held, verticals)) => {
                held.push(*e);
                if self.events.is_some() {
                    let v = est.last_vertical();
                    verticals.push([v.accel_up_mps2, v.specific_force_norm_mps2]);
                }
                let t = e.header.sensor_time_s;
                if self.lag_s > 0.0 && t - held[0].header.sensor_time_s >= 2.0 * self.lag_s {
                    self.write_smoothed(est, t - self.lag_s)?;
                }
            }
        }
        Ok(())
    }

    /// Smooths the held estimates up to time `until` (with all that came
    /// after them so far), writes them and lets them go.
    #[cold]
    fn write_smoothed(&mut self, est: &mut Estimator, until: f64) -> anyhow::Result<()> {
        let Some((held, verticals)) = &mut self.held else {
            return Ok(());
        };
        let cut = held.partition_point(|e| e.header.sensor_time_s <= until);
        let n = est.smooth_prefix(held, cut);
        for (i, e) in held[..n].iter().enumerate() {
            self.out.write(e).context("cannot write estimates")?;
            if let Some(ev) = self.events.as_deref_mut() {
                ev.push(&vertical_of(e, verticals[i]), e);
            }
        }
        held.drain(..n);
        if !verticals.is_empty() {
            verticals.drain(..n);
        }
        Ok(())
    }

    /// Smooths what is held (if anything), writes it, flushes, and finishes
    /// the events; on a bad line too, so that nothing good is lost.
    fn finish(mut self, est: &mut Estimator, s: &mut Summary) -> anyhow::Result<()> {
        if let Some((mut held, verticals)) = self.held.take() {
            s.unbridged = est.smooth(&mut held);
            if s.unbridged.is_none() {
                bail!("internal error: the smoother's trace does not match the estimates");
            }
            for (i, e) in held.iter().enumerate() {
                self.out.write(e).context("cannot write estimates")?;
                if let Some(ev) = self.events.as_deref_mut() {
                    ev.push(&vertical_of(e, verticals[i]), e);
                }
            }
        }
        self.out.flush().context("cannot write estimates")?;
        if let Some(ev) = self.events {
            s.events = ev.finish()?;
        }
        Ok(())
    }
}

/// What the step classifier reads of a sample's vertical acceleration,
/// as the smoothing sink holds it.
fn vertical_of(e: &HeightEstimate, [a, f]: [f64; 2]) -> VerticalAccel {
    VerticalAccel {
        header: e.header,
        accel_up_mps2: a,
        specific_force_norm_mps2: f,
        ..VerticalAccel::default()
    }
}

/// Counts bytes read, for the progress bar.
struct Counting<R> {
    inner: R,
    count: Arc<AtomicU64>,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
}

/// Delays showing a progress bar until the run has taken a second.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    enabled: bool,
    start: Instant,
    total: u64,
    done: Arc<AtomicU64>,
}

impl Progress {
    fn new(enabled: bool, total: u64, done: Arc<AtomicU64>) -> Self {
        Self {
            bar: None,
            enabled,
            start: Instant::now(),
            total,
            done,
        }
    }

    fn tick(&mut self) {
        if !self.enabled {
            return;
        }
        if self.bar.is_none() && self.start.elapsed() > Duration::from_secs(1) {
            let bar = indicatif::ProgressBar::new(self.total);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{spinner} replay [{bar:40}] {bytes}/{total_bytes} {bytes_per_sec} eta {eta}",
                )
                .expect("static template")
                .progress_chars("=> "),
            );
            self.bar = Some(bar);
        }
        if let Some(b) = &self.bar {
            b.set_position(self.done.load(Ordering::Relaxed));
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// Files at least this big are mapped into memory instead of read: the
/// parse then runs on the page cache itself, without the kernel's copy of
/// every byte into a buffer (~20 ns per IMU sample, measured).
const MIN_MAPPED_BYTES: u64 = 1 << 20;

/// A whole recording file mapped read-only (private). Reading it is only
/// undefined if another process truncates the file while it is replayed
/// (then the kernel raises SIGBUS) — the same bargain every tool that maps
/// its input makes; a file being appended to is simply read as far as it was.
#[cfg(unix)]
struct Mapped {
    ptr: *mut libc::c_void,
    len: usize,
}

#[cfg(unix)]
impl Mapped {
    /// `None` when the file is small, not a regular file, or the kernel
    /// refuses the mapping: the caller reads it instead.
    fn new(file: &File) -> Option<Self> {
        use std::os::fd::AsRawFd;
        let meta = file.metadata().ok()?;
        if !meta.is_file() || meta.len() < MIN_MAPPED_BYTES {
            return None;
        }
        let len = usize::try_from(meta.len()).ok()?;
        // SAFETY: maps `len` bytes of an open regular file read-only; the
        // pointer is only used through `bytes` while `self` lives.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ,
                libc::MAP_PRIVATE,
                file.as_raw_fd(),
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            return None;
        }
        // SAFETY: advice on the mapping just made; a failure only loses the hint.
        unsafe { libc::madvise(ptr, len, libc::MADV_SEQUENTIAL) };
        Some(Self { ptr, len })
    }

    fn bytes(&self) -> &[u8] {
        // SAFETY: `ptr` maps `len` readable bytes until `drop`.
        unsafe { std::slice::from_raw_parts(self.ptr.cast::<u8>(), self.len) }
    }
}

#[cfg(unix)]
impl Drop for Mapped {
    fn drop(&mut self) {
        // SAFETY: unmaps exactly the mapping `new` made, once.
        unsafe { libc::munmap(self.ptr, self.len) };
    }
}

/// A mapped file as a `BufRead` whose buffer is the whole rest of the file
/// (no line ever straddles two buffers), counting what was consumed for
/// the progress bar.
struct MappedInput<'a> {
    data: &'a [u8],
    pos: usize,
    done: Arc<AtomicU64>,
}

impl Read for MappedInput<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = (&self.data[self.pos..]).read(buf)?;
        std::io::BufRead::consume(self, n);
        Ok(n)
    }
}

impl std::io::BufRead for MappedInput<'_> {
    fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
        Ok(&self.data[self.pos..])
    }
    fn consume(&mut self, n: usize) {
        self.pos = (self.pos + n).min(self.data.len());
        self.done.store(self.pos as u64, Ordering::Relaxed);
    }
}

/// Replays a recording-v1 file through a fresh [`Estimator`], writing each
/// estimate to `out`. On a bad line without `skip_bad_lines` it stops with
/// an error naming the line, after flushing every estimate made so far.
pub fn replay<W: Write, V: Write>(
    path: &Path,
    cfg: &Config,
    opts: &Options,
    out: &mut EstimateWriter<W>,
    events: Option<&mut EventsOut<V>>,
) -> anyhow::Result<Summary> {
    let start = Instant::now();
    let mut file = open_recording(path)?;
    #[cfg(unix)]
    if let Some(map) = Mapped::new(&file) {
        return replay_in_memory(map.bytes(), path, cfg, opts, out, events, start);
    }
    if !file.metadata().is_ok_and(|m| m.is_file()) {
        // a pipe or a device: it can be read once only, and `--smooth`
        // reads twice, so it is read to its end first (as standard input is)
        let mut data = Vec::new();
        std::io::Read::read_to_end(&mut file, &mut data)
            .with_context(|| format!("cannot read recording {}", path.display()))?;
        return replay_in_memory(&data, path, cfg, opts, out, events, start);
    }
    let prepared = if opts.smooth {
        Some(prepass(path, cfg, opts.skip_bad_lines)?)
    } else {
        None
    };
    let total = file.metadata().map(|m| m.len()).unwrap_or(0);
    let done = Arc::new(AtomicU64::new(0));
    let progress = Progress::new(opts.progress, total, done.clone());
    let input = BufReader::with_capacity(
        1 << 16,
        Counting {
            inner: file,
            count: done,
        },
    );
    let reader = RecordingReader::new(input, path);
    replay_from(reader, cfg, opts, prepared, out, events, progress, start)
}

/// What a recording's path must be before anything is written: there, and
/// not a folder (which opens, then fails at its first read).
pub fn check_recording(path: &Path) -> anyhow::Result<()> {
    let m = std::fs::metadata(path)
        .with_context(|| format!("cannot open recording {}", path.display()))?;
    if m.is_dir() {
        bail!(
            "{} is a folder, not a recording v1 (a phyphox export or a CoreMotion episode is read with --from)",
            path.display()
        );
    }
    Ok(())
}

fn open_recording(path: &Path) -> anyhow::Result<File> {
    check_recording(path)?;
    File::open(path).with_context(|| format!("cannot open recording {}", path.display()))
}

/// The first pass of `--smooth` ([`Prepass`]) over the recording, as far as
/// the replay will read it (to the first bad line unless skipping): an
/// estimator prepared for the smoothing pass.
fn prepass(path: &Path, cfg: &Config, skip_bad_lines: bool) -> anyhow::Result<Estimator> {
    // opened again: a clone of the replay's handle would share its offset
    let file =
        File::open(path).with_context(|| format!("cannot open recording {}", path.display()))?;
    let reader = RecordingReader::new(BufReader::with_capacity(1 << 16, file), path);
    Ok(prepass_from(reader, cfg, skip_bad_lines))
}

fn prepass_from<R: std::io::BufRead>(
    mut reader: RecordingReader<R>,
    cfg: &Config,
    skip_bad_lines: bool,
) -> Estimator {
    let mut rec = Record::Step(altifuse_pipeline::recording::TruthStep {
        t_s: 0.0,
        rise_m: 0.0,
    });
    let mut pre = Prepass::new(cfg);
    while let Some(item) = reader.next_checked_into(&mut rec) {
        match item {
            Ok(()) => pre.push(&rec),
            Err(_) if skip_bad_lines => {}
            Err(_) => break,
        }
    }
    pre.finish(cfg)
}

/// [`replay`] of a recording held in memory: a mapped file, or standard
/// input read to its end (`name` is what errors call it). Both passes of
/// `--smooth` read the same bytes; `start` is when the replay began.
pub fn replay_in_memory<W: Write, V: Write>(
    data: &[u8],
    name: &Path,
    cfg: &Config,
    opts: &Options,
    out: &mut EstimateWriter<W>,
    events: Option<&mut EventsOut<V>>,
    start: Instant,
) -> anyhow::Result<Summary> {
    let prepared = opts
        .smooth
        .then(|| prepass_from(RecordingReader::new(data, name), cfg, opts.skip_bad_lines));
    let done = Arc::new(AtomicU64::new(0));
    let progress = Progress::new(opts.progress, data.len() as u64, done.clone());
    let input = MappedInput { data, pos: 0, done };
    let reader = RecordingReader::new(input, name);
    replay_from(reader, cfg, opts, prepared, out, events, progress, start)
}

#[allow(clippy::too_many_arguments)]
fn replay_from<R: std::io::BufRead, W: Write, V: Write>(
    mut reader: RecordingReader<R>,
    cfg: &Config,
    opts: &Options,
    prepared: Option<Estimator>,
    out: &mut EstimateWriter<W>,
    events: Option<&mut EventsOut<V>>,
    mut progress: Progress,
    start: Instant,
) -> anyhow::Result<Summary> {
    let mut sink = Sink::new(prepared.is_some(), opts.smooth_lag_s, out, events);
    let mut est = prepared.unwrap_or_else(|| Estimator::new(cfg));
    let mut e = HeightEstimate::default();
    let mut s = Summary::default();
    let mut n = 0u64;
    // every record is read into this one value and stamped in place
    let mut rec = Record::Step(altifuse_pipeline::recording::TruthStep {
        t_s: 0.0,
        rise_m: 0.0,
    });
    while let Some(item) = reader.next_checked_into(&mut rec) {
        n += 1;
        if n.is_multiple_of(65536) {
            progress.tick();
        }
        match item {
            Ok(()) => {}
            Err(err) if opts.skip_bad_lines && !err.is_read_error() => {
                s.skipped += 1;
                if s.first_skipped.len() < 5 {
                    s.first_skipped.push(err.to_string());
                }
                continue;
            }
            Err(err) => {
                progress.finish();
                sink.finish(&mut est, &mut s)?;
                if err.is_read_error() {
                    bail!("{err}");
                }
                bail!("{err} (use --skip-bad-lines to skip bad lines)");
            }
        }
        count(&mut s, &rec);
        if est.push_stamping(&mut rec, &mut e) {
            sink.push(&mut est, &e)?;
            s.estimates += 1;
        }
    }
    progress.finish();
    sink.finish(&mut est, &mut s)?;
    let (gaps, gap_count) = reader.gaps();
    s.gaps = gaps.to_vec();
    s.gap_count = gap_count;
    s.filter = est.fuse.counters();
    s.reference_changes = est.barocorr.reference_changes();
    s.consistency = est.fuse.consistency();
    s.elapsed = start.elapsed();
    Ok(s)
}

/// Replays records already in memory (an imported format).
pub fn replay_records<W: Write, V: Write>(
    records: &[Record],
    cfg: &Config,
    smooth_lag_s: Option<f64>,
    out: &mut EstimateWriter<W>,
    events: Option<&mut EventsOut<V>>,
) -> anyhow::Result<Summary> {
    let start = Instant::now();
    let smooth = smooth_lag_s.is_some();
    let mut est = if smooth {
        Prepass::over(records, cfg)
    } else {
        Estimator::new(cfg)
    };
    let mut e = HeightEstimate::default();
    let mut s = Summary::default();
    let mut sink = Sink::new(smooth, smooth_lag_s.unwrap_or(0.0), out, events);
    for rec in records {
        count(&mut s, rec);
        if est.push(rec, &mut e) {
            sink.push(&mut est, &e)?;
            s.estimates += 1;
        }
    }
    sink.finish(&mut est, &mut s)?;
    s.filter = est.fuse.counters();
    s.reference_changes = est.barocorr.reference_changes();
    s.consistency = est.fuse.consistency();
    s.elapsed = start.elapsed();
    Ok(s)
}

fn count(s: &mut Summary, rec: &Record) {
    match rec {
        Record::Imu(_) => s.imu += 1,
        Record::Baro(b) if b.source == BARO_REFERENCE => s.reference += 1,
        Record::Baro(_) => s.baro += 1,
        _ => {}
    }
}

/// The importer a `--from NAME` names (`replay`, `check`);
/// `None` for v1 or no `--from` (the recording reader reads it).
pub fn from_format(from: Option<&str>) -> anyhow::Result<Option<Format>> {
    let Some(name) = from.filter(|f| *f != "v1") else {
        return Ok(None);
    };
    Format::from_name(name).map(Some).with_context(|| {
        format!(
            "unknown format {name:?} for --from (expected v1, {})",
            Format::ALL.map(Format::name).join(", ")
        )
    })
}

/// Loads the configuration with the command line's overrides applied.
pub fn load_config(path: Option<&Path>, filter: Option<FilterArg>) -> anyhow::Result<Config> {
    let (mut cfg, _) = Config::load(path)?;
    match filter {
        Some(FilterArg::Paper) => cfg.filter.mode = FilterMode::Paper,
        Some(FilterArg::Default) => cfg.filter.mode = FilterMode::Default,
        None => {}
    }
    Ok(cfg)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    use std::io::IsTerminal;
    if !(args.smooth_lag >= 0.0 && args.smooth_lag.is_finite()) {
        bail!(
            "--smooth-lag {} is not a duration: give seconds ≥ 0 (0 = the whole recording at once)",
            args.smooth_lag
        );
    }
    let cfg = load_config(args.config.as_deref(), args.filter)?;
    // Everything is read or checked before any output is opened: a missing
    // recording, a failed import or a refused setting must not cost the
    // files that were there, nor may an output be one of the inputs.
    let stdin = crate::paths::is_std(&args.recording);
    let format = from_format(args.from.as_deref())?;
    if stdin && format.is_some() {
        bail!(
            "--from reads a file or folder: give its path, not - (standard input reads recording v1)"
        );
    }
    let recording = super::import::episode_input(&args.recording, args.episode.as_deref(), format)?;
    let mut inputs = vec![("the recording", recording.as_path())];
    inputs.extend(args.config.as_deref().map(|c| ("--config", c)));
    let mut outputs = vec![("--out", args.out.as_path())];
    outputs.extend(args.events.as_deref().map(|e| ("--events", e)));
    outputs.extend(args.json.as_deref().map(|j| ("--json", j)));
    let start = Instant::now();
    let imported = match format {
        Some(f) => Some(super::import::import_checked(
            f, &recording, &inputs, &outputs,
        )?),
        None => {
            if !stdin {
                check_recording(&recording)?;
            }
            crate::paths::distinct(&inputs, &outputs)?;
            None
        }
    };
    let classifier = match &args.events {
        Some(_) => Some(crate::pipeline::classifier::build(
            &cfg.steps,
            args.floor_height_m,
        )?),
        None => None,
    };
    let data = if stdin {
        if std::io::stdin().is_terminal() && !args.quiet {
            eprintln!("reading the recording from standard input (a terminal): end it with Ctrl-D");
        }
        let mut data = Vec::new();
        std::io::Read::read_to_end(&mut std::io::stdin().lock(), &mut data)
            .context("cannot read the recording from standard input")?;
        Some(data)
    } else {
        None
    };
    // opened together, none truncated until all are open; the summary file
    // is truncated only when the summary is written, at the end
    let mut reserved = crate::paths::reserve(&outputs)?.into_iter();
    let (Some(out_file), events_file, json_out) = (
        reserved.next(),
        args.events.as_ref().and_then(|_| reserved.next()),
        args.json.as_ref().and_then(|_| reserved.next()),
    ) else {
        bail!("internal error: no estimate output was opened");
    };
    let mut out = EstimateWriter::new(out_file.writer()?)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    let mut events = match (&args.events, classifier, events_file) {
        (Some(p), Some(classifier), Some(f)) => {
            let w = EventWriter::new(f.writer()?)
                .with_context(|| format!("cannot write {}", p.display()))?;
            Some(EventsOut::new(classifier, w))
        }
        _ => None,
    };
    let opts = Options {
        skip_bad_lines: args.skip_bad_lines,
        progress: !args.quiet && std::io::stderr().is_terminal(),
        smooth: args.smooth,
        smooth_lag_s: args.smooth_lag,
    };
    let s = match (&imported, &data) {
        (Some(imported), _) => replay_records(
            &imported.records,
            &cfg,
            args.smooth.then_some(args.smooth_lag),
            &mut out,
            events.as_mut(),
        )?,
        (None, Some(data)) => {
            let name = crate::paths::input_name(&recording);
            replay_in_memory(data, name, &cfg, &opts, &mut out, events.as_mut(), start)?
        }
        (None, None) => replay(&recording, &cfg, &opts, &mut out, events.as_mut())?,
    };
    if let (Some(p), Some(json_out)) = (&args.json, json_out) {
        let j = summary_json(&recording, &s, args.smooth, args.events.is_some());
        let mut w = json_out.writer()?;
        serde_json::to_writer_pretty(&mut w, &j)
            .map_err(std::io::Error::from)
            .and_then(|()| w.write_all(b"\n"))
            .and_then(|()| w.flush())
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    if !args.quiet {
        let secs = s.elapsed.as_secs_f64().max(1e-9);
        eprintln!(
            "replayed {} IMU and {} barometer samples{} in {:.2} s ({:.2} M IMU samples/s); {} -> {}",
            s.imu,
            s.baro,
            if s.reference > 0 {
                format!(" (and {} of the reference barometer)", s.reference)
            } else {
                String::new()
            },
            secs,
            s.imu as f64 / secs / 1e6,
            crate::counted(s.estimates, "estimate", "estimates"),
            crate::paths::output_name(&args.out)
        );
        eprintln!("{}", filter_line(&s.filter, &s.consistency));
        if s.reference_changes > 0 {
            eprintln!(
                "the reference barometer saw {} faster than weather (a ventilation, a door, a front); the correction followed {}",
                crate::counted(s.reference_changes, "pressure change", "pressure changes"),
                if s.reference_changes == 1 { "it" } else { "them" }
            );
        }
        if s.consistency.mean_nis().is_some_and(|n| n > 2.0) {
            // the same input as this replay's: its format, episode, config
            let mut cmd = format!("altifuse check {}", args.recording.display());
            if let Some(f) = format {
                cmd += &format!(" --from {}", f.name());
            }
            if let Some(e) = &args.episode {
                cmd += &format!(" --episode {e}");
            }
            if let Some(c) = &args.config {
                cmd += &format!(" --config {}", c.display());
            }
            eprintln!(
                "hint: `{cmd}` tells what the NIS points to (a late barometer, a coloured error, the accelerometer trusted too much) and the key to change"
            );
        }
        if s.unbridged.is_some() && cfg.filter.mode == FilterMode::Paper {
            eprintln!(
                "note: the paper filter has no accelerometer-bias state; smoothing it spreads an unmodelled bias over longer spans and can make it worse (the default filter is the one to smooth)"
            );
        }
        match s.unbridged {
            Some(0) => eprintln!("smoothed offline (each height from the barometer before and after it)"),
            Some(n) => eprintln!(
                "smoothed offline; at {} the smoother could not bridge the filter's chain and kept its estimate",
                crate::counted(n, "sample", "samples")
            ),
            None => {}
        }
        if let Some(p) = &args.events {
            eprintln!(
                "{} -> {}",
                crate::counted(s.events, "step or transit event", "step and transit events"),
                p.display()
            );
        }
        if s.skipped > 0 {
            match s.skipped {
                1 => eprintln!("skipped 1 bad line:"),
                n => eprintln!("skipped {n} bad lines; the first:"),
            }
            for l in &s.first_skipped {
                eprintln!("  {l}");
            }
        }
        if s.imu == 0 {
            eprintln!(
                "warning: {} holds no IMU sample, so there is nothing to estimate (a recording v1 has imu rows; another format needs --from)",
                recording.display()
            );
        } else if s.baro == 0 && s.reference > 0 {
            // the reference only takes the weather out of the worn
            // barometer's heights: alone it says nothing of the wearer's
            eprintln!(
                "warning: {} holds no worn barometer sample, only the reference's {}: the heights are the accelerometer's alone and drift",
                recording.display(),
                s.reference
            );
        } else if s.baro == 0 {
            eprintln!(
                "warning: {} holds no barometer sample: the heights are the accelerometer's alone and drift",
                recording.display()
            );
        }
        if s.gap_count > 0 {
            match s.gap_count {
                1 => eprintln!("warning: 1 gap in the input:"),
                n => eprintln!("warning: {n} gaps in the input; the first:"),
            }
            for g in s.gaps.iter().take(5) {
                eprintln!(
                    "  {}:{}: {} stream silent from t = {} to t = {}",
                    recording.display(),
                    g.line,
                    g.stream,
                    g.from_s,
                    g.to_s
                );
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use altifuse_pipeline::recording::RecordingWriter;
    use altifuse_stages::sim::{Scenario, SensorKind, SimSpec, Simulator};
    use std::io::BufWriter;

    /// The mapped path (files of 1 MiB and more) reads exactly what the
    /// buffered one reads: the same estimates, byte for byte, the same bad
    /// line reported with the same number, and the progress count reaches
    /// the end of the file.
    /// `replay --smooth` from a file (its own first pass, in windows or
    /// whole) and `smooth_records` on the records in memory (what the
    /// benchmarks score) are one computation: the same heights.
    #[test]
    fn smoothing_a_file_equals_smoothing_its_records() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rec.csv");
        let spec = SimSpec::new(Scenario::Elevator, SensorKind::Mtig, 3);
        let records: Vec<Record> = Simulator::new(&spec).unwrap().collect();
        {
            let f = BufWriter::new(File::create(&path).unwrap());
            let mut w = RecordingWriter::new(f).unwrap();
            for r in &records {
                w.write(r).unwrap();
            }
            w.flush().unwrap();
        }
        let cfg = Config::default();
        let expected: Vec<f64> = altifuse_stages::estimator::smooth_records(&records, &cfg)
            .iter()
            .map(|e| e.height_m)
            .collect();
        let from_file = |lag: f64| {
            let mut out = EstimateWriter::new(Vec::new()).unwrap();
            let opts = Options {
                smooth: true,
                smooth_lag_s: lag,
                ..Options::default()
            };
            let s = replay(
                &path,
                &cfg,
                &opts,
                &mut out,
                None::<&mut EventsOut<std::io::Sink>>,
            )
            .unwrap();
            assert_eq!(s.unbridged, Some(0));
            let text = String::from_utf8(out.into_inner()).unwrap();
            text.lines()
                .skip(1)
                .map(|l| l.split(',').nth(1).unwrap().parse::<f64>().unwrap())
                .collect::<Vec<f64>>()
        };
        // written in shortest form, so read back bit for bit
        assert_eq!(from_file(0.0), expected);
        // a 10 s lag (windows of 20 s over the 111 s run): close to it, not
        // equal (measured: 0.058 m at worst)
        let windowed = from_file(10.0);
        assert_eq!(windowed.len(), expected.len());
        let worst = windowed
            .iter()
            .zip(&expected)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst > 0.0 && worst < 0.1, "{worst}");
    }

    #[test]
    fn mapped_and_buffered_replays_agree() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rec.csv");
        {
            let f = BufWriter::new(File::create(&path).unwrap());
            let mut w = RecordingWriter::new(f).unwrap();
            let spec = SimSpec::new(Scenario::Stairs, SensorKind::Phone, 2);
            for r in Simulator::new(&spec).unwrap() {
                w.write(&r).unwrap();
            }
            w.flush().unwrap();
        }
        let len = std::fs::metadata(&path).unwrap().len();
        assert!(len >= MIN_MAPPED_BYTES, "{len} bytes: not mapped");
        let cfg = Config::default();
        let buffered = |path: &Path| {
            let mut out = EstimateWriter::new(Vec::new()).unwrap();
            let file = File::open(path).unwrap();
            let reader = RecordingReader::new(BufReader::with_capacity(1 << 16, file), path);
            let done = Arc::new(AtomicU64::new(0));
            let r = replay_from(
                reader,
                &cfg,
                &Options::default(),
                None,
                &mut out,
                None::<&mut EventsOut<std::io::Sink>>,
                Progress::new(false, 0, done),
                Instant::now(),
            );
            (r.map(|s| s.estimates), out.into_inner())
        };
        let mapped = |path: &Path| {
            let mut out = EstimateWriter::new(Vec::new()).unwrap();
            let r = replay(
                path,
                &cfg,
                &Options::default(),
                &mut out,
                None::<&mut EventsOut<std::io::Sink>>,
            );
            (r.map(|s| s.estimates), out.into_inner())
        };
        let (a, a_out) = mapped(&path);
        let (b, b_out) = buffered(&path);
        assert_eq!(a.unwrap(), b.unwrap());
        assert!(a_out.len() > 100_000);
        assert_eq!(a_out, b_out);

        // a bad line in the middle: both stop there, naming the same line
        let mut text = std::fs::read(&path).unwrap();
        let mid = text.len() / 2;
        let line_start = mid + memchr_newline(&text[mid..]) + 1;
        text.splice(
            line_start..line_start,
            b"imu,not a number\n".iter().copied(),
        );
        std::fs::write(&path, &text).unwrap();
        let (a, a_out) = mapped(&path);
        let (b, b_out) = buffered(&path);
        let (a, b) = (a.unwrap_err().to_string(), b.unwrap_err().to_string());
        assert_eq!(a, b);
        assert!(a.contains("rec.csv:"), "{a}");
        assert_eq!(a_out, b_out);
    }

    fn memchr_newline(s: &[u8]) -> usize {
        s.iter().position(|&c| c == b'\n').unwrap()
    }

    #[test]
    fn mapped_input_counts_what_was_consumed() {
        let data = b"abc\ndef\n";
        let done = Arc::new(AtomicU64::new(0));
        let mut input = MappedInput {
            data,
            pos: 0,
            done: done.clone(),
        };
        use std::io::BufRead;
        assert_eq!(input.fill_buf().unwrap(), data);
        input.consume(4);
        assert_eq!(done.load(Ordering::Relaxed), 4);
        let mut rest = String::new();
        input.read_to_string(&mut rest).unwrap();
        assert_eq!(rest, "def\n");
        assert_eq!(done.load(Ordering::Relaxed), 8);
        input.consume(100);
        assert_eq!(input.fill_buf().unwrap(), b"");
    }
}
