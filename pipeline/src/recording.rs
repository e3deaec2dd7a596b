//! Recording format v1 (`FORMAT.md`): reader and writer.
//!
//! The reader streams line by line, reuses one buffer, never panics, and
//! reports every problem with its line number. It returns problems as
//! items so the caller decides whether to stop or skip (and count).

use std::fmt;
use std::io::{self, BufRead, Write};
use std::path::{Path, PathBuf};

use crate::wire::{BaroSample, Header, ImuSample, BARO_MOBILE, BARO_REFERENCE};

mod decimal;
mod pow5;

/// Ground-truth height of the IMU (never read by the estimator).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    pub t_s: f64,
    pub height_m: f64,
}

/// A surveyed landmark reached at `t_s` on integer floor `floor` (IPIN POSI lines).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Landmark {
    pub t_s: f64,
    pub floor: i32,
}

/// One ground-truth step (simulator): a foot placed at `t_s`, the IMU rising by `rise_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthStep {
    pub t_s: f64,
    pub rise_m: f64,
}

/// One line of a recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Record {
    Imu(ImuSample),
    /// `baro` (source = mobile) or `refbaro` (source = reference).
    Baro(BaroSample),
    Truth(TruthSample),
    Landmark(Landmark),
    Step(TruthStep),
}

impl Record {
    pub fn t_s(&self) -> f64 {
        match self {
            Record::Imu(s) => s.header.sensor_time_s,
            Record::Baro(s) => s.header.sensor_time_s,
            Record::Truth(s) => s.t_s,
            Record::Landmark(s) => s.t_s,
            Record::Step(s) => s.t_s,
        }
    }

    /// The first field of the record's line (named as in `FORMAT.md`) that
    /// must be a number but is not finite. The optional ones — a missing
    /// temperature, an IMU row without orientation — are not asked for: an
    /// empty field is how they are written.
    pub fn non_finite_field(&self) -> Option<&'static str> {
        fn first<const N: usize>(names: [&'static str; N], v: [f64; N]) -> Option<&'static str> {
            names
                .into_iter()
                .zip(v)
                .find(|(_, v)| !v.is_finite())
                .map(|(n, _)| n)
        }
        match self {
            Record::Imu(s) => {
                let [ax, ay, az] = s.accel_mps2;
                let [gx, gy, gz] = s.gyro_rps;
                first(
                    ["t", "ax", "ay", "az", "gx", "gy", "gz"],
                    [s.header.sensor_time_s, ax, ay, az, gx, gy, gz],
                )
                .or_else(|| {
                    (s.has_orientation != 0)
                        .then(|| first(["qw", "qx", "qy", "qz"], s.orientation_wxyz))
                        .flatten()
                })
            }
            Record::Baro(s) => first(
                ["t", "pressure_pa"],
                [s.header.sensor_time_s, s.pressure_pa],
            ),
            Record::Truth(s) => first(["t", "height_m"], [s.t_s, s.height_m]),
            Record::Landmark(s) => first(["t"], [s.t_s]),
            Record::Step(s) => first(["t", "rise_m"], [s.t_s, s.rise_m]),
        }
    }
}

/// What is wrong with a line.
#[derive(Debug, Clone, PartialEq)]
pub enum LineProblem {
    NotUtf8,
    UnknownType(String),
    FieldCount {
        kind: &'static str,
        expected: usize,
        got: usize,
    },
    BadNumber {
        field: &'static str,
        text: String,
    },
    NonFinite {
        field: &'static str,
    },
    TimeBackwards {
        t_s: f64,
        previous_s: f64,
    },
    /// A time far ahead of both the good line before it and the line after
    /// it, or after the run of lines it belongs to (which continues from the
    /// line before): this line's time is wrong.
    TimeJumpsAhead {
        t_s: f64,
        before_s: f64,
        after_s: f64,
    },
    PartialQuaternion,
    /// A carriage return inside the line: the file's lines end in CR alone.
    CrOnly,
    Io(String),
}

impl fmt::Display for LineProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LineProblem::NotUtf8 => write!(f, "not valid UTF-8"),
            LineProblem::UnknownType(t) => write!(
                f,
                "unknown row type {t:?} (expected imu, baro, refbaro, truth, landmark or step)"
            ),
            LineProblem::FieldCount {
                kind,
                expected,
                got,
            } => write!(f, "{kind} row has {got} fields, expected {expected}"),
            LineProblem::BadNumber { field, text } => {
                write!(f, "field {field}: {text:?} is not a number")
            }
            LineProblem::NonFinite { field } => write!(f, "field {field} is not finite"),
            LineProblem::TimeBackwards { t_s, previous_s } => {
                write!(f, "time goes backwards: t = {t_s} after t = {previous_s}")
            }
            LineProblem::TimeJumpsAhead {
                t_s,
                before_s,
                after_s,
            } if before_s.is_finite() => write!(
                f,
                "time jumps ahead: t = {t_s} between t = {before_s} and t = {after_s} (the good lines around it)"
            ),
            LineProblem::TimeJumpsAhead { t_s, after_s, .. } => write!(
                f,
                "time jumps ahead: t = {t_s} on the first data line, then t = {after_s} on the lines after it"
            ),
            LineProblem::PartialQuaternion => {
                write!(f, "quaternion fields must be all given or all empty")
            }
            LineProblem::CrOnly => f.write_str(crate::estimate::CR_ONLY),
            LineProblem::Io(e) => write!(f, "read error: {e}"),
        }
    }
}

/// A bad line, with where it is.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}:{line}: {problem}", path.display())]
pub struct LineError {
    pub path: PathBuf,
    pub line: u64,
    pub problem: LineProblem,
}

impl LineError {
    /// The input could not be read (an I/O error, not a bad line): nothing
    /// after it can be read either, so it is never skipped.
    pub fn is_read_error(&self) -> bool {
        matches!(self.problem, LineProblem::Io(_))
    }
}

/// A gap in one stream: a silence longer than [`RecordingReader::gap_threshold_s`]
/// and than [`GAP_INTERVALS`] of the stream's typical interval.
#[derive(Debug, Clone, PartialEq)]
pub struct Gap {
    pub line: u64,
    pub stream: &'static str,
    pub from_s: f64,
    pub to_s: f64,
}

/// Errors opening a recording.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error("cannot open recording {}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
}

const MAX_GAPS_KEPT: usize = 64;

/// A stream is silent (a gap) when its samples are further apart than this
/// many of its typical intervals (and than the reader's `gap_threshold_s`):
/// a 1 Hz barometer is not silent until 3 s pass without a sample, a 200 Hz
/// IMU after 1 s as before. Not 2: one sample lost, or jitter (phone
/// barometers deliver up to 1.9 typical intervals apart), is no gap.
pub const GAP_INTERVALS: f64 = 3.0;

/// A stream's typical interval is the (lower) median of its last this many.
const TYPICAL_OF: usize = 8;

/// A stream's typical interval before its first is known: the slowest rate
/// `FORMAT.md` expects of it (1 Hz; the reference barometer 0.1 Hz).
const SLOWEST_INTERVAL_S: [f64; 4] = [1.0, 1.0, 10.0, 1.0];

/// Most records held after a jump ahead before the jump is taken as a real
/// gap: a run of up to `AHEAD_MAX − 1` lines with a wrong time (a clock
/// glitch stamps the barometer's and the IMU's lines alike) costs those
/// lines, not every line after them.
const AHEAD_MAX: usize = 16;

/// A placeholder for the slots of the held-records ring.
const NO_RECORD: Record = Record::Step(TruthStep {
    t_s: 0.0,
    rise_m: 0.0,
});

/// Streaming reader of recording v1.
pub struct RecordingReader<R> {
    input: R,
    path: PathBuf,
    line_no: u64,
    buf: Vec<u8>,
    last_t: f64,
    /// Per stream (imu, baro, refbaro, truth): the time of its last sample,
    last_stream_t: [f64; 4],
    /// its last [`TYPICAL_OF`] intervals (a ring) …
    intervals_s: [[f64; TYPICAL_OF]; 4],
    /// … and how many intervals it has had.
    interval_count: [u64; 4],
    /// The shortest silence of a stream that is a gap: a stream whose
    /// consecutive samples are further apart than this and than
    /// [`GAP_INTERVALS`] of its typical interval (the median of its last
    /// few) is reported as a gap. Also the jump ahead that holds a line.
    pub gap_threshold_s: f64,
    gaps: Vec<Gap>,
    gap_count: u64,
    done: bool,
    /// The first record, and its line, while the start is judged (see `starting`).
    held: Option<(Record, u64)>,
    /// A record whose time jumped ahead by more than the gap threshold and
    /// the records going on from it, with their lines: held back until a
    /// record shows whether time jumped (`AHEAD_MAX` of them in order: a
    /// gap, they are returned) or these lines are wrong (the next goes on
    /// from before the jump: each is reported and dropped, and nothing
    /// after them is lost).
    ahead: [(Record, u64); AHEAD_MAX],
    ahead_len: usize,
    /// Judged: `ahead` is being given out from `drain` on, as records or,
    /// when `drain_wrong`, as errors (the time they jumped from is
    /// `last_t`, the one the next record went on with `resume_t`).
    draining: bool,
    drain: usize,
    drain_wrong: bool,
    resume_t: f64,
    /// The record read after a held one, returned next, and its line …
    pending: Option<(Record, u64)>,
    /// … and the one after that (only at the start, see `starting`).
    pending2: Option<(Record, u64)>,
    /// No record taken yet. The first has no line before it to tell a wrong
    /// time from a right one, so it is held until the next shows, and when
    /// the next goes back from it, until a third says which of the two
    /// agrees with what follows.
    starting: bool,
    /// At the start, a second record whose time went back from the held first.
    second: Option<(Record, u64)>,
    /// A bad line met while records were held: returned after them, so
    /// that what comes out stays in line order.
    pending_err: Option<LineError>,
    /// Line of the record returned last.
    returned_line: u64,
}

impl RecordingReader<io::BufReader<std::fs::File>> {
    pub fn open(path: &Path) -> Result<Self, OpenError> {
        let f = std::fs::File::open(path).map_err(|source| OpenError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self::new(io::BufReader::with_capacity(1 << 16, f), path))
    }
}

impl<R: BufRead> RecordingReader<R> {
    /// `path` names the input in error messages.
    pub fn new(input: R, path: &Path) -> Self {
        Self {
            input,
            path: path.to_path_buf(),
            line_no: 0,
            buf: Vec::with_capacity(256),
            last_t: f64::NEG_INFINITY,
            last_stream_t: [f64::NAN; 4],
            intervals_s: [[0.0; TYPICAL_OF]; 4],
            interval_count: [0; 4],
            gap_threshold_s: 1.0,
            gaps: Vec::new(),
            gap_count: 0,
            done: false,
            held: None,
            ahead: [(NO_RECORD, 0); AHEAD_MAX],
            ahead_len: 0,
            draining: false,
            drain: 0,
            drain_wrong: false,
            resume_t: 0.0,
            pending: None,
            pending2: None,
            starting: true,
            second: None,
            pending_err: None,
            returned_line: 0,
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Line number of the record returned last.
    pub fn line(&self) -> u64 {
        self.returned_line
    }

    /// The first gaps found (at most 64) and how many there were in all.
    pub fn gaps(&self) -> (&[Gap], u64) {
        (&self.gaps, self.gap_count)
    }

    /// The next record; `None` at the end. A bad line is `Some(Err)`, and
    /// reading may go on after it (nothing already good is lost).
    pub fn next_record(&mut self) -> Option<Result<Record, LineError>> {
        let mut rec = Record::Step(TruthStep {
            t_s: 0.0,
            rise_m: 0.0,
        });
        match self.read_into(&mut rec)? {
            Ok(()) => Some(Ok(rec)),
            Err(e) => Some(Err(e)),
        }
    }

    /// [`next_record`](Self::next_record) into `out` (unspecified after an
    /// error or at the end): the common rows are parsed straight into it,
    /// not built and then moved through the layers (a record is 168 bytes).
    #[inline]
    fn read_into(&mut self, out: &mut Record) -> Option<Result<(), LineError>> {
        loop {
            if self.done {
                return None;
            }
            // Lines are parsed in place in the input's buffer; only a line
            // that straddles the buffer's end is copied (into `self.buf`).
            let avail = match self.input.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => {
                    self.done = true;
                    return Some(Err(self.read_err(e)));
                }
            };
            if avail.is_empty() {
                self.done = true;
                return None;
            }
            if let Some(n) = fast_line(avail, out) {
                self.line_no += 1;
                self.input.consume(n);
                return Some(Ok(()));
            }
            if let Some(i) = memchr::memchr(b'\n', avail) {
                self.line_no += 1;
                let r = classify(&avail[..i], &self.path, self.line_no);
                self.input.consume(i + 1);
                match r {
                    Some(r) => return Some(r.map(|r| *out = r)),
                    None => continue,
                }
            }
            self.buf.clear();
            match self.input.read_until(b'\n', &mut self.buf) {
                Ok(0) => {
                    self.done = true;
                    return None;
                }
                Ok(_) => {}
                Err(e) => {
                    self.done = true;
                    return Some(Err(self.read_err(e)));
                }
            }
            self.line_no += 1;
            if let Some(r) = classify(&self.buf, &self.path, self.line_no) {
                return Some(r.map(|r| *out = r));
            }
        }
    }

    fn err(&self, problem: LineProblem) -> LineError {
        LineError {
            path: self.path.clone(),
            line: self.line_no,
            problem,
        }
    }

    /// A read error, at the line that was being read.
    #[cold]
    fn read_err(&self, e: io::Error) -> LineError {
        LineError {
            line: self.line_no + 1,
            ..self.err(LineProblem::Io(e.to_string()))
        }
    }
}

impl<R: BufRead> RecordingReader<R> {
    /// Like [`next_record`](Self::next_record), and also checks time order
    /// and notes gaps. Use this one; `next_record` is the raw parse.
    pub fn next_checked(&mut self) -> Option<Result<Record, LineError>> {
        let mut rec = Record::Step(TruthStep {
            t_s: 0.0,
            rise_m: 0.0,
        });
        match self.next_checked_into(&mut rec)? {
            Ok(()) => Some(Ok(rec)),
            Err(e) => Some(Err(e)),
        }
    }

    /// [`next_checked`](Self::next_checked) into `out`, for a caller that
    /// reads many records through one value (replay): `Some(Ok(()))` when
    /// `out` holds the next record; after an error or at the end what `out`
    /// holds is unspecified.
    #[inline]
    pub fn next_checked_into(&mut self, out: &mut Record) -> Option<Result<(), LineError>> {
        loop {
            if self.draining {
                return Some(self.drain_one(out));
            }
            let line = if let Some((rec, line)) = self.pending.take() {
                *out = rec;
                self.pending = self.pending2.take();
                line
            } else if let Some(e) = self.pending_err.take() {
                return Some(Err(e));
            } else {
                match self.read_into(out) {
                    Some(Ok(())) => self.line_no,
                    Some(Err(e)) => {
                        if self.ahead_len > 0 {
                            // a bad line after a jump: what is held comes
                            // out first, as it is (the bad line cannot judge it)
                            self.pending_err = Some(e);
                            self.start_drain(false);
                            continue;
                        }
                        let Some((rec, line)) = self.held.take() else {
                            return Some(Err(e));
                        };
                        // a bad line while holding: what is held comes out
                        // first, as it is (the bad line cannot judge it)
                        self.starting = false;
                        self.pending = self.second.take();
                        self.pending_err = Some(e);
                        *out = rec;
                        self.accept(out, line);
                        return Some(Ok(()));
                    }
                    None => {
                        if self.ahead_len > 0 {
                            // the end: the records after a jump were the last, and right
                            self.start_drain(false);
                            continue;
                        }
                        // the end: a record held back was the last, and right
                        // (at the start, a second one that went back from it
                        // is then taken as wrong)
                        let (rec, line) = self.held.take()?;
                        self.starting = false;
                        self.pending = self.second.take();
                        *out = rec;
                        self.accept(out, line);
                        return Some(Ok(()));
                    }
                }
            };
            let t = out.t_s();
            if self.starting {
                match self.start(out, line) {
                    Some(r) => return Some(r),
                    None => continue,
                }
            }
            if self.ahead_len > 0 {
                let first_t = self.ahead[0].0.t_s();
                let last_t = self.ahead[self.ahead_len - 1].0.t_s();
                if t >= last_t {
                    // goes on from the jump: once enough do, time did jump (a gap)
                    self.ahead[self.ahead_len] = (*out, line);
                    self.ahead_len += 1;
                    if self.ahead_len == AHEAD_MAX {
                        self.start_drain(false);
                    }
                    continue;
                }
                if t >= self.last_t {
                    self.pending = Some((*out, line));
                    if t < first_t {
                        // this one continues from before the jump: the held lines are wrong
                        self.resume_t = t;
                        self.start_drain(true);
                    } else {
                        // back into the held run, not before it: the jump
                        // stands, and this one is judged after them
                        self.start_drain(false);
                    }
                    continue;
                }
            }
            if t < self.last_t {
                return Some(Err(LineError {
                    path: self.path.clone(),
                    line,
                    problem: LineProblem::TimeBackwards {
                        t_s: t,
                        previous_s: self.last_t,
                    },
                }));
            }
            if self.ahead_len == 0
                && t - self.last_t > self.gap_threshold_s
                && self.last_t.is_finite()
            {
                self.ahead[0] = (*out, line);
                self.ahead_len = 1;
                continue;
            }
            self.accept(out, line);
            return Some(Ok(()));
        }
    }

    /// The records held after a jump are judged: give them out next, as
    /// records or (`wrong`) as errors.
    #[cold]
    fn start_drain(&mut self, wrong: bool) {
        self.draining = true;
        self.drain = 0;
        self.drain_wrong = wrong;
    }

    /// The next of the judged records held after a jump, into `out`.
    fn drain_one(&mut self, out: &mut Record) -> Result<(), LineError> {
        let (rec, line) = self.ahead[self.drain];
        self.drain += 1;
        if self.drain == self.ahead_len {
            self.draining = false;
            self.ahead_len = 0;
        }
        if self.drain_wrong {
            return Err(LineError {
                path: self.path.clone(),
                line,
                problem: LineProblem::TimeJumpsAhead {
                    t_s: rec.t_s(),
                    before_s: self.last_t,
                    after_s: self.resume_t,
                },
            });
        }
        *out = rec;
        self.accept(out, line);
        Ok(())
    }

    /// The first records, `out` from line `line` the latest: `None` while
    /// they are held, else what to return (the later ones queued).
    #[cold]
    fn start(&mut self, out: &mut Record, line: u64) -> Option<Result<(), LineError>> {
        let t = out.t_s();
        let Some((first, first_line)) = self.held else {
            self.held = Some((*out, line));
            return None;
        };
        let t0 = first.t_s();
        let Some((second, second_line)) = self.second else {
            if t >= t0 {
                // in order: the first is right; this one is looked at next
                self.starting = false;
                self.held = None;
                self.pending = Some((*out, line));
                *out = first;
                self.accept(out, first_line);
                return Some(Ok(()));
            }
            self.second = Some((*out, line));
            return None;
        };
        // the second went back from the first: the third tells which is wrong
        let t1 = second.t_s();
        self.starting = false;
        self.held = None;
        self.second = None;
        if t < t0 && t >= t1 {
            // the second and third agree: the first line's time is wrong
            self.pending = Some((second, second_line));
            self.pending2 = Some((*out, line));
            return Some(Err(LineError {
                path: self.path.clone(),
                line: first_line,
                problem: LineProblem::TimeJumpsAhead {
                    t_s: t0,
                    before_s: f64::NEG_INFINITY,
                    after_s: t1,
                },
            }));
        }
        // the third continues from the first (the second is wrong, and is
        // reported as going back), or no two agree: in file order
        self.pending = Some((second, second_line));
        self.pending2 = Some((*out, line));
        *out = first;
        self.accept(out, first_line);
        Some(Ok(()))
    }

    /// Takes `rec` (from line `line`) as the next record: time and gaps.
    #[inline]
    fn accept(&mut self, rec: &Record, line: u64) {
        let t = rec.t_s();
        self.last_t = t;
        self.returned_line = line;
        let (idx, stream) = match rec {
            Record::Imu(_) => (0, "imu"),
            Record::Baro(b) if b.source == BARO_MOBILE => (1, "baro"),
            Record::Baro(_) => (2, "refbaro"),
            Record::Truth(_) => (3, "truth"),
            Record::Landmark(_) | Record::Step(_) => return,
        };
        let prev = self.last_stream_t[idx];
        if prev.is_finite() {
            let dt = t - prev;
            // the typical interval only when the silence is long (rare but
            // for a stream as slow as 1 Hz): the hot path is a store
            if dt > self.gap_threshold_s {
                self.long_silence(idx, stream, line, prev, t);
            }
            let n = self.interval_count[idx];
            self.intervals_s[idx][n as usize % TYPICAL_OF] = dt;
            self.interval_count[idx] = n.wrapping_add(1);
        }
        self.last_stream_t[idx] = t;
    }

    /// Stream `idx` silent for longer than the threshold from `from_s` to
    /// `to_s` (at `line`): a gap if also longer than [`GAP_INTERVALS`] of its
    /// typical interval.
    #[cold]
    #[inline(never)]
    fn long_silence(
        &mut self,
        idx: usize,
        stream: &'static str,
        line: u64,
        from_s: f64,
        to_s: f64,
    ) {
        if to_s - from_s > GAP_INTERVALS * self.typical_interval_s(idx) {
            self.gap_count += 1;
            if self.gaps.len() < MAX_GAPS_KEPT {
                self.gaps.push(Gap {
                    line,
                    stream,
                    from_s,
                    to_s,
                });
            }
        }
    }

    /// Stream `idx`'s typical interval: the lower median of its last
    /// [`TYPICAL_OF`] intervals (robust to a gap among them), or before it has
    /// one, the slowest interval expected of it.
    fn typical_interval_s(&self, idx: usize) -> f64 {
        let n = (self.interval_count[idx] as usize).min(TYPICAL_OF);
        if n == 0 {
            return SLOWEST_INTERVAL_S[idx];
        }
        let mut v = self.intervals_s[idx];
        let v = &mut v[..n];
        v.sort_unstable_by(f64::total_cmp);
        v[(n - 1) / 2]
    }
}

impl<R: BufRead> Iterator for RecordingReader<R> {
    type Item = Result<Record, LineError>;
    fn next(&mut self) -> Option<Self::Item> {
        self.next_checked()
    }
}

/// The UTF-8 byte order mark some editors (Windows Notepad, Excel's "CSV
/// UTF-8") put at the start of a file.
pub const UTF8_BOM: &[u8] = b"\xEF\xBB\xBF";

/// One raw line (without or with its `\n`): `None` for blank and comment
/// lines, else the record or the problem. A file's first line may start with
/// a byte order mark, which is not part of it (here only: no row type starts
/// with its bytes, so the fast path never takes such a line, and no other
/// line pays for the test).
#[inline]
fn classify(raw: &[u8], path: &Path, line_no: u64) -> Option<Result<Record, LineError>> {
    let mut line = raw;
    if line_no == 1 {
        line = line.strip_prefix(UTF8_BOM).unwrap_or(line);
    }
    while let [rest @ .., b'\n' | b'\r'] = line {
        line = rest;
    }
    let line = trim(line);
    // A carriage return inside a line: the lines end in CR alone, and the
    // whole file reads as this one line (a comment, when it starts with the
    // header comment). Comments and bad lines are rare: only they pay.
    let cr = |line: &[u8]| {
        memchr::memchr(b'\r', line).map(|_| LineError {
            path: path.to_path_buf(),
            line: line_no,
            problem: LineProblem::CrOnly,
        })
    };
    if line.is_empty() || line[0] == b'#' {
        return cr(line).map(Err);
    }
    if let Some(r) = fast_parse_line(line) {
        return Some(Ok(r));
    }
    match parse_line(path, line_no, line) {
        Err(e) => Some(Err(cr(line).unwrap_or(e))),
        ok => Some(ok),
    }
}

/// The row types the fast path takes.
#[derive(Clone, Copy)]
enum FastKind {
    Imu,
    Baro,
    RefBaro,
    Truth,
    Step,
}

/// The fast path for the common shape of a row: imu, baro, refbaro, truth
/// or step, no spaces, plain decimals. `Some` only when the row is good and
/// then exactly the record [`parse_line`] would build (the same correctly
/// rounded numbers); any doubt is `None`, and `parse_line` decides and names
/// the problem.
#[inline]
fn fast_parse_line(line: &[u8]) -> Option<Record> {
    let comma = memchr::memchr(b',', line)?;
    let kind = match &line[..comma] {
        b"imu" => FastKind::Imu,
        b"baro" => FastKind::Baro,
        b"refbaro" => FastKind::RefBaro,
        b"truth" => FastKind::Truth,
        b"step" => FastKind::Step,
        _ => return None,
    };
    let mut rec = Record::Step(TruthStep {
        t_s: 0.0,
        rise_m: 0.0,
    });
    let end = fast_fields(line, comma + 1, kind, &mut rec)?;
    (end == line.len()).then_some(rec)
}

/// The fast path straight on the input buffer: a whole row at the start of
/// `buf`, ended by `\n` (or `\r\n`), without searching for the line's end
/// first. Returns the record and the bytes it took with its line end; `None`
/// for any other line (or one not wholly in `buf`): the line-splitting path
/// reads it then, exactly as before.
#[inline]
fn fast_line(buf: &[u8], out: &mut Record) -> Option<usize> {
    let (kind, start) = match buf.first_chunk::<8>()? {
        [b'i', b'm', b'u', b',', ..] => (FastKind::Imu, 4),
        [b'b', b'a', b'r', b'o', b',', ..] => (FastKind::Baro, 5),
        b"refbaro," => (FastKind::RefBaro, 8),
        [b't', b'r', b'u', b't', b'h', b',', ..] => (FastKind::Truth, 6),
        [b's', b't', b'e', b'p', b',', ..] => (FastKind::Step, 5),
        _ => return None,
    };
    let end = fast_fields(buf, start, kind, out)?;
    match buf.get(end..end + 2) {
        Some([b'\n', _]) => Some(end + 1),
        Some(b"\r\n") => Some(end + 2),
        None if buf.get(end) == Some(&b'\n') => Some(end + 1),
        _ => None,
    }
}

/// The fields of a `kind` row from `buf[i..]` on, into `out` (which they
/// may leave half written when the row is not of the fast shape); returns
/// where the last field ends (the caller checks what follows).
#[inline]
fn fast_fields(buf: &[u8], mut i: usize, kind: FastKind, out: &mut Record) -> Option<usize> {
    let header = |t: f64| Header {
        sensor_time_s: t,
        ..Header::default()
    };
    match kind {
        FastKind::Imu => {
            let t = num_comma(buf, &mut i)?;
            // built in place: `out` is where the caller keeps it
            *out = Record::Imu(ImuSample {
                header: header(t),
                ..ImuSample::default()
            });
            let Record::Imu(s) = out else {
                return None;
            };
            for v in s.accel_mps2.iter_mut().chain(s.gyro_rps.iter_mut()) {
                *v = num_comma(buf, &mut i)?;
            }
            if buf.get(i..i + 3) == Some(b",,,") {
                s.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
                i += 3;
            } else {
                let [w, x, y, z] = &mut s.orientation_wxyz;
                *w = num_comma(buf, &mut i)?;
                *x = num_comma(buf, &mut i)?;
                *y = num_comma(buf, &mut i)?;
                *z = num_end(buf, &mut i)?;
                s.has_orientation = 1;
            }
        }
        FastKind::Baro | FastKind::RefBaro => {
            let t = num_comma(buf, &mut i)?;
            let pressure_pa = num_comma(buf, &mut i)?;
            // an empty temperature: the row ends right after the comma
            let temperature_c = match buf.get(i) {
                None | Some(b'\n' | b'\r') => f64::NAN,
                Some(_) => num_end(buf, &mut i)?,
            };
            *out = Record::Baro(BaroSample {
                header: header(t),
                pressure_pa,
                temperature_c,
                source: if matches!(kind, FastKind::Baro) {
                    BARO_MOBILE
                } else {
                    BARO_REFERENCE
                },
                _reserved: 0,
            });
        }
        FastKind::Truth => {
            let t_s = num_comma(buf, &mut i)?;
            let height_m = num_end(buf, &mut i)?;
            *out = Record::Truth(TruthSample { t_s, height_m });
        }
        FastKind::Step => {
            let t_s = num_comma(buf, &mut i)?;
            let rise_m = num_end(buf, &mut i)?;
            *out = Record::Step(TruthStep { t_s, rise_m });
        }
    }
    Some(i)
}

/// A number at `buf[*i..]` followed by a comma; advances past both.
#[inline]
fn num_comma(buf: &[u8], i: &mut usize) -> Option<f64> {
    let (v, n) = decimal::parse_partial(buf.get(*i..)?)?;
    if buf.get(*i + n) != Some(&b',') {
        return None;
    }
    *i += n + 1;
    Some(v)
}

/// A number at `buf[*i..]` (the row's last); advances past it.
#[inline]
fn num_end(buf: &[u8], i: &mut usize) -> Option<f64> {
    let (v, n) = decimal::parse_partial(buf.get(*i..)?)?;
    *i += n;
    Some(v)
}

/// The general (slow) parse of one trimmed, non-comment line: decides every
/// line the fast path declines, and names what is wrong.
fn parse_line(path: &Path, line_no: u64, line: &[u8]) -> Result<Record, LineError> {
    let err = |problem: LineProblem| LineError {
        path: path.to_path_buf(),
        line: line_no,
        problem,
    };
    let mut fields = [&[][..]; 16];
    let mut n = 0usize;
    let mut start = 0usize;
    for pos in memchr::memchr_iter(b',', line) {
        if n < fields.len() {
            fields[n] = trim(&line[start..pos]);
        }
        n += 1;
        start = pos + 1;
    }
    if n < fields.len() {
        fields[n] = trim(&line[start..]);
    }
    n += 1;
    let kind = fields[0];
    let (name, expected): (&'static str, usize) = match kind {
        b"imu" => ("imu", 12),
        b"baro" => ("baro", 4),
        b"refbaro" => ("refbaro", 4),
        b"truth" => ("truth", 3),
        b"landmark" => ("landmark", 3),
        b"step" => ("step", 3),
        other => {
            return Err(err(match std::str::from_utf8(other) {
                Ok(s) => LineProblem::UnknownType(s.chars().take(32).collect()),
                Err(_) => LineProblem::NotUtf8,
            }))
        }
    };
    if n != expected {
        return Err(err(LineProblem::FieldCount {
            kind: name,
            expected,
            got: n,
        }));
    }
    let num = |i: usize, field: &'static str| -> Result<f64, LineError> {
        parse_f64(fields[i], field).map_err(&err)
    };
    let t = num(1, "t")?;
    let rec = match name {
        "imu" => {
            let mut s = ImuSample {
                header: Header {
                    sensor_time_s: t,
                    ..Header::default()
                },
                ..ImuSample::default()
            };
            const A: [&str; 3] = ["ax", "ay", "az"];
            const G: [&str; 3] = ["gx", "gy", "gz"];
            const Q: [&str; 4] = ["qw", "qx", "qy", "qz"];
            for i in 0..3 {
                s.accel_mps2[i] = num(2 + i, A[i])?;
                s.gyro_rps[i] = num(5 + i, G[i])?;
            }
            let empty = fields[8..12].iter().filter(|f| f.is_empty()).count();
            match empty {
                4 => s.orientation_wxyz = [1.0, 0.0, 0.0, 0.0],
                0 => {
                    for (i, name) in Q.iter().enumerate() {
                        s.orientation_wxyz[i] = num(8 + i, name)?;
                    }
                    s.has_orientation = 1;
                }
                _ => return Err(err(LineProblem::PartialQuaternion)),
            }
            Record::Imu(s)
        }
        "baro" | "refbaro" => {
            let temperature_c = if fields[3].is_empty() {
                f64::NAN
            } else {
                num(3, "temperature_c")?
            };
            Record::Baro(BaroSample {
                header: Header {
                    sensor_time_s: t,
                    ..Header::default()
                },
                pressure_pa: num(2, "pressure_pa")?,
                temperature_c,
                source: if name == "baro" {
                    BARO_MOBILE
                } else {
                    BARO_REFERENCE
                },
                _reserved: 0,
            })
        }
        "truth" => Record::Truth(TruthSample {
            t_s: t,
            height_m: num(2, "height_m")?,
        }),
        "landmark" => {
            let f = num(2, "floor")?;
            if f.fract() != 0.0 || f.abs() > 1000.0 {
                return Err(err(LineProblem::BadNumber {
                    field: "floor",
                    text: String::from_utf8_lossy(fields[2]).into_owned(),
                }));
            }
            Record::Landmark(Landmark {
                t_s: t,
                floor: f as i32,
            })
        }
        _ => Record::Step(TruthStep {
            t_s: t,
            rise_m: num(2, "rise_m")?,
        }),
    };
    Ok(rec)
}

fn trim(mut s: &[u8]) -> &[u8] {
    while let [b' ' | b'\t', rest @ ..] = s {
        s = rest;
    }
    while let [rest @ .., b' ' | b'\t'] = s {
        s = rest;
    }
    s
}

fn parse_f64(text: &[u8], field: &'static str) -> Result<f64, LineProblem> {
    match fast_float2::parse::<f64, _>(text) {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(LineProblem::NonFinite { field }),
        Err(_) => Err(LineProblem::BadNumber {
            field,
            text: String::from_utf8_lossy(&text[..text.len().min(40)]).into_owned(),
        }),
    }
}

/// Why [`RecordingWriter::write`] refused a record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonFiniteRecord {
    pub field: &'static str,
    pub t_s: f64,
}

impl fmt::Display for NonFiniteRecord {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "record at t = {}: field {} is not finite (recording v1 has no way to write it)",
            self.t_s, self.field
        )
    }
}

impl std::error::Error for NonFiniteRecord {}

/// Writes recording v1. Floats are written in their shortest exact form,
/// so a written recording reads back bit for bit.
pub struct RecordingWriter<W: Write> {
    out: W,
    fmt: ryu::Buffer,
}

impl<W: Write> RecordingWriter<W> {
    /// Writes the header comment.
    pub fn new(mut out: W) -> io::Result<Self> {
        out.write_all(b"# altifuse recording v1\n")?;
        Ok(Self {
            out,
            fmt: ryu::Buffer::new(),
        })
    }

    /// A comment line (`# …`), e.g. provenance.
    pub fn comment(&mut self, text: &str) -> io::Result<()> {
        for l in text.lines() {
            writeln!(self.out, "# {l}")?;
        }
        Ok(())
    }

    /// A number, or an empty field for an optional one that is not finite.
    fn num(&mut self, v: f64) -> io::Result<()> {
        self.out.write_all(b",")?;
        if v.is_finite() {
            self.out.write_all(self.fmt.format_finite(v).as_bytes())
        } else {
            Ok(())
        }
    }

    /// Writes one line. A record with a required field that is not finite
    /// is refused (`InvalidData`, nothing written): written as an empty
    /// field it made a file the reader rejects at that line.
    pub fn write(&mut self, rec: &Record) -> io::Result<()> {
        if let Some(field) = rec.non_finite_field() {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                NonFiniteRecord {
                    field,
                    t_s: rec.t_s(),
                },
            ));
        }
        match rec {
            Record::Imu(s) => {
                self.out.write_all(b"imu")?;
                self.num(s.header.sensor_time_s)?;
                for v in s.accel_mps2.iter().chain(&s.gyro_rps) {
                    self.num(*v)?;
                }
                if s.has_orientation != 0 {
                    for v in s.orientation_wxyz {
                        self.num(v)?;
                    }
                } else {
                    self.out.write_all(b",,,,")?;
                }
            }
            Record::Baro(s) => {
                self.out.write_all(if s.source == BARO_REFERENCE {
                    b"refbaro"
                } else {
                    b"baro"
                })?;
                self.num(s.header.sensor_time_s)?;
                self.num(s.pressure_pa)?;
                self.num(s.temperature_c)?;
            }
            Record::Truth(s) => {
                self.out.write_all(b"truth")?;
                self.num(s.t_s)?;
                self.num(s.height_m)?;
            }
            Record::Landmark(s) => {
                self.out.write_all(b"landmark")?;
                self.num(s.t_s)?;
                write!(self.out, ",{}", s.floor)?;
            }
            Record::Step(s) => {
                self.out.write_all(b"step")?;
                self.num(s.t_s)?;
                self.num(s.rise_m)?;
            }
        }
        self.out.write_all(b"\n")
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    pub fn into_inner(self) -> W {
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_all(text: &str) -> Vec<Result<Record, LineError>> {
        RecordingReader::new(text.as_bytes(), Path::new("test.csv")).collect()
    }

    #[test]
    fn parses_every_row_type() {
        let text = "# altifuse recording v1\n\
            imu,0.005,0.1,0.2,9.81,0.01,0.02,0.03,1,0,0,0\n\
            imu,0.010,0.1,0.2,9.81,0.01,0.02,0.03,,,,\n\
            baro,0.010,101325.5,21.5\n\
            refbaro,0.010,101300,\n\
            truth,0.010,1.25\n\
            landmark,0.02,-2\n\
            step,0.03,0.17\n";
        let recs: Vec<Record> = read_all(text).into_iter().map(|r| r.unwrap()).collect();
        assert_eq!(recs.len(), 7);
        let Record::Imu(a) = recs[0] else { panic!() };
        assert_eq!(a.accel_mps2, [0.1, 0.2, 9.81]);
        assert_eq!(a.has_orientation, 1);
        let Record::Imu(b) = recs[1] else { panic!() };
        assert_eq!(b.has_orientation, 0);
        let Record::Baro(p) = recs[2] else { panic!() };
        assert_eq!(
            (p.pressure_pa, p.temperature_c, p.source),
            (101325.5, 21.5, BARO_MOBILE)
        );
        let Record::Baro(r) = recs[3] else { panic!() };
        assert!(r.temperature_c.is_nan());
        assert_eq!(r.source, BARO_REFERENCE);
        assert_eq!(
            recs[5],
            Record::Landmark(Landmark {
                t_s: 0.02,
                floor: -2
            })
        );
        assert_eq!(
            recs[6],
            Record::Step(TruthStep {
                t_s: 0.03,
                rise_m: 0.17
            })
        );
    }

    /// (line, time) of each record, and (line, problem) of each error.
    type Read = (Vec<(u64, f64)>, Vec<(u64, LineProblem)>);

    fn times_and_errors(text: &str) -> Read {
        let mut r = RecordingReader::new(text.as_bytes(), Path::new("test.csv"));
        let (mut ok, mut bad) = (Vec::new(), Vec::new());
        while let Some(x) = r.next_checked() {
            match x {
                Ok(rec) => ok.push((r.line(), rec.t_s())),
                Err(e) => bad.push((e.line, e.problem)),
            }
        }
        (ok, bad)
    }

    fn baro_rows(times: &[f64]) -> String {
        times
            .iter()
            .map(|t| format!("baro,{t},101325,\n"))
            .collect()
    }

    #[test]
    fn one_wild_time_costs_its_own_line_not_the_rest() {
        // 0.0 … 0.9, with line 4's time 1000 s ahead of both neighbours
        let mut t: Vec<f64> = (0..10).map(|i| i as f64 * 0.1).collect();
        t[3] = 1000.0;
        let (ok, bad) = times_and_errors(&baro_rows(&t));
        assert_eq!(
            bad,
            vec![(
                4,
                LineProblem::TimeJumpsAhead {
                    t_s: 1000.0,
                    before_s: 0.2,
                    after_s: 0.4
                }
            )]
        );
        let lines: Vec<u64> = ok.iter().map(|x| x.0).collect();
        assert_eq!(lines, vec![1, 2, 3, 5, 6, 7, 8, 9, 10]);
        assert!(ok.iter().all(|&(l, t)| t == (l - 1) as f64 * 0.1));
    }

    #[test]
    fn a_run_of_wild_times_costs_its_own_lines_not_the_rest() {
        // a clock glitch stamps a few consecutive lines (the barometer's and
        // the IMU's) a day ahead; the lines after go on from before it
        for run in [2usize, 5, AHEAD_MAX - 1] {
            let mut t: Vec<f64> = (0..40).map(|i| i as f64 * 0.1).collect();
            for k in 0..run {
                t[10 + k] += 86400.0;
            }
            let (ok, bad) = times_and_errors(&baro_rows(&t));
            let wrong: Vec<u64> = (11..11 + run as u64).collect();
            assert_eq!(
                bad.iter().map(|b| b.0).collect::<Vec<_>>(),
                wrong,
                "run {run}"
            );
            for (k, (_, p)) in bad.iter().enumerate() {
                assert_eq!(
                    *p,
                    LineProblem::TimeJumpsAhead {
                        t_s: t[10 + k],
                        before_s: t[9],
                        after_s: t[10 + run]
                    },
                    "run {run}"
                );
            }
            let lines: Vec<u64> = ok.iter().map(|x| x.0).collect();
            let kept: Vec<u64> = (1..=40).filter(|l| !wrong.contains(l)).collect();
            assert_eq!(lines, kept, "run {run}");
        }
        // AHEAD_MAX lines going on from the jump: time did jump (a gap), and
        // the lines after it that go back are the wrong ones
        let mut t: Vec<f64> = (0..40).map(|i| i as f64 * 0.1).collect();
        for v in &mut t[10..10 + AHEAD_MAX] {
            *v += 86400.0;
        }
        let (ok, bad) = times_and_errors(&baro_rows(&t));
        assert_eq!(ok.len(), 10 + AHEAD_MAX);
        assert_eq!(bad.len(), 40 - 10 - AHEAD_MAX);
        assert!(bad
            .iter()
            .all(|b| matches!(b.1, LineProblem::TimeBackwards { .. })));
    }

    #[test]
    fn a_real_gap_comes_out_whole_whatever_follows_it() {
        // a gap followed by fewer than AHEAD_MAX lines, then the end, or a bad line
        let t = [0.0, 0.1, 0.2, 50.0, 50.1, 50.2];
        let (ok, bad) = times_and_errors(&baro_rows(&t));
        assert!(bad.is_empty());
        assert_eq!(ok.iter().map(|x| x.1).collect::<Vec<_>>(), t);
        let text = format!("{}baro,50.3,oops,\nbaro,50.4,101325,\n", baro_rows(&t));
        let out = read_all(&text);
        let lines: Vec<String> = out
            .iter()
            .map(|r| match r {
                Ok(r) => format!("{}", r.t_s()),
                Err(e) => format!("err {}", e.line),
            })
            .collect();
        assert_eq!(
            lines,
            ["0", "0.1", "0.2", "50", "50.1", "50.2", "err 7", "50.4"]
        );
    }

    #[test]
    fn a_wild_time_on_the_first_data_line_costs_that_line_alone() {
        let mut t: Vec<f64> = (0..10).map(|i| i as f64 * 0.1).collect();
        t[0] = 1e9;
        let (ok, bad) = times_and_errors(&baro_rows(&t));
        assert_eq!(
            bad,
            vec![(
                1,
                LineProblem::TimeJumpsAhead {
                    t_s: 1e9,
                    before_s: f64::NEG_INFINITY,
                    after_s: 0.1
                }
            )]
        );
        let lines: Vec<u64> = ok.iter().map(|x| x.0).collect();
        assert_eq!(lines, (2..=10).collect::<Vec<u64>>());
        let r = read_all(&baro_rows(&t));
        assert_eq!(
            r[0].as_ref().unwrap_err().to_string(),
            "test.csv:1: time jumps ahead: t = 1000000000 on the first data line, then t = 0.1 on the lines after it"
        );
    }

    #[test]
    fn a_second_line_that_goes_back_from_the_first_is_the_wrong_one_when_the_third_agrees() {
        // line 2 is wild (0 among 100.x): the first is kept
        let (ok, bad) = times_and_errors(&baro_rows(&[100.0, 0.0, 100.1, 100.2]));
        assert_eq!(
            bad,
            vec![(
                2,
                LineProblem::TimeBackwards {
                    t_s: 0.0,
                    previous_s: 100.0
                }
            )]
        );
        assert_eq!(ok, vec![(1, 100.0), (3, 100.1), (4, 100.2)]);
        // only two lines: nothing to tell them apart, in file order
        let (ok, bad) = times_and_errors(&baro_rows(&[100.0, 0.0]));
        assert_eq!(ok, vec![(1, 100.0)]);
        assert_eq!(bad.len(), 1);
        // no two of three agree: in file order, as before
        let (ok, bad) = times_and_errors(&baro_rows(&[100.0, 50.0, 20.0, 100.1]));
        assert_eq!(ok, vec![(1, 100.0), (4, 100.1)]);
        assert_eq!(bad.iter().map(|b| b.0).collect::<Vec<_>>(), vec![2, 3]);
        // a single line, and a first line followed by a gap, are kept
        assert_eq!(times_and_errors(&baro_rows(&[5.0])).0, vec![(1, 5.0)]);
        let (ok, bad) = times_and_errors(&baro_rows(&[0.0, 50.0, 50.1]));
        assert!(bad.is_empty());
        assert_eq!(ok, vec![(1, 0.0), (2, 50.0), (3, 50.1)]);
    }

    #[test]
    fn a_bad_line_right_after_the_first_lets_the_first_out_in_line_order() {
        let text = "baro,0.0,101325,\nbaro,0.1,oops,\nbaro,0.2,101325,\n";
        let out = read_all(text);
        assert_eq!(out.len(), 3);
        assert!(matches!(&out[0], Ok(r) if r.t_s() == 0.0));
        assert_eq!(out[1].as_ref().unwrap_err().line, 2);
        assert!(matches!(&out[2], Ok(r) if r.t_s() == 0.2));
    }

    #[test]
    fn a_real_gap_is_kept_and_noted_at_its_line() {
        // time jumps from 0.2 to 50 and goes on from there; the last one jumps too
        let (ok, bad) = times_and_errors(&baro_rows(&[0.0, 0.1, 0.2, 50.0, 50.1, 50.2, 90.0]));
        assert!(bad.is_empty(), "{bad:?}");
        assert_eq!(
            ok,
            vec![
                (1, 0.0),
                (2, 0.1),
                (3, 0.2),
                (4, 50.0),
                (5, 50.1),
                (6, 50.2),
                (7, 90.0)
            ]
        );
        let text = baro_rows(&[0.0, 0.1, 0.2, 50.0, 50.1]);
        let mut r = RecordingReader::new(text.as_bytes(), Path::new("test.csv"));
        while r.next_checked().is_some() {}
        let (gaps, n) = r.gaps();
        assert_eq!(n, 1);
        assert_eq!((gaps[0].line, gaps[0].from_s, gaps[0].to_s), (4, 0.2, 50.0));
    }

    #[test]
    fn behind_a_wild_time_a_line_from_before_is_still_backwards() {
        // 100 is wild; 0.05 goes back even from before it; 0.3 continues
        let (ok, bad) = times_and_errors(&baro_rows(&[0.1, 0.2, 100.0, 0.05, 0.3]));
        assert_eq!(
            bad,
            vec![
                (
                    4,
                    LineProblem::TimeBackwards {
                        t_s: 0.05,
                        previous_s: 0.2
                    }
                ),
                (
                    3,
                    LineProblem::TimeJumpsAhead {
                        t_s: 100.0,
                        before_s: 0.2,
                        after_s: 0.3
                    }
                )
            ]
        );
        assert_eq!(ok, vec![(1, 0.1), (2, 0.2), (5, 0.3)]);
    }

    #[test]
    fn reports_bad_lines_with_line_numbers_and_keeps_going() {
        let text = "imu,0,0,0,9.8,0,0,0,,,,\n\
            imu,0.1,0,0,NaN,0,0,0,,,,\n\
            imu,0.2,0,zero,9.8,0,0,0,,,,\n\
            baro,0.3,101325\n\
            wind,0.4,3\n\
            imu,0.5,0,0,9.8,0,0,0,1,0,,\n\
            baro,-1,101325,\n\
            imu,0.6,0,0,inf,0,0,0,,,,\n\
            baro,0.7,101325,\n";
        let out = read_all(text);
        assert_eq!(out.len(), 9);
        let problems: Vec<(u64, LineProblem)> = out
            .iter()
            .filter_map(|r| r.as_ref().err())
            .map(|e| (e.line, e.problem.clone()))
            .collect();
        assert_eq!(problems[0], (2, LineProblem::NonFinite { field: "az" }));
        assert!(matches!(
            problems[1],
            (3, LineProblem::BadNumber { field: "ay", .. })
        ));
        assert!(matches!(
            problems[2],
            (
                4,
                LineProblem::FieldCount {
                    expected: 4,
                    got: 3,
                    ..
                }
            )
        ));
        assert!(matches!(problems[3], (5, LineProblem::UnknownType(_))));
        assert_eq!(problems[4], (6, LineProblem::PartialQuaternion));
        assert!(matches!(
            problems[5],
            (7, LineProblem::TimeBackwards { .. })
        ));
        assert_eq!(problems[6], (8, LineProblem::NonFinite { field: "az" }));
        assert_eq!(problems.len(), 7);
        // the good lines around the damage survive
        assert!(out[0].is_ok() && out[8].is_ok());
        let msg = out[1].as_ref().unwrap_err().to_string();
        assert_eq!(msg, "test.csv:2: field az is not finite");
    }

    #[test]
    fn a_byte_order_mark_before_the_first_line_is_not_part_of_it() {
        let plain = "# altifuse recording v1\nimu,0,0,0,9.8,0,0,0,,,,\nbaro,0.01,101325,20\n";
        let want = read_all(plain);
        assert!(want.iter().all(Result::is_ok) && want.len() == 2);
        // before the header comment, and before a first data line
        assert_eq!(read_all(&format!("\u{feff}{plain}")), want);
        let data = plain.split_once('\n').unwrap().1;
        assert_eq!(read_all(&format!("\u{feff}{data}")), read_all(data));
        // straddling the input buffer's end: the first line read in pieces
        let text = format!("\u{feff}{plain}");
        let split = RecordingReader::new(
            io::BufReader::with_capacity(2, text.as_bytes()),
            Path::new("test.csv"),
        )
        .collect::<Vec<_>>();
        assert_eq!(split, want);
        // anywhere else it is a bad line, as before
        let later = format!("{data}\u{feff}baro,0.02,101325,20\n");
        let out = read_all(&later);
        assert!(matches!(
            &out[2],
            Err(LineError {
                line: 3,
                problem: LineProblem::UnknownType(_),
                ..
            })
        ));
    }

    #[test]
    fn lines_ending_in_cr_alone_are_an_error_that_says_so() {
        for text in [
            "# altifuse recording v1\rbaro,0.0,101325,\rbaro,0.1,101325,\r",
            "baro,0.0,101325,\rbaro,0.1,101325,\r",
        ] {
            let out = read_all(text);
            assert_eq!(out.len(), 1, "{text:?}");
            let e = out[0].as_ref().unwrap_err();
            assert_eq!((e.line, &e.problem), (1, &LineProblem::CrOnly));
            assert!(e.to_string().contains("carriage return"), "{e}");
        }
        // CRLF is read as before
        let out = read_all("# altifuse recording v1\r\nbaro,0.0,101325,\r\nbaro,0.1,101325,\r\n");
        assert_eq!(out.len(), 2);
        assert!(out.iter().all(|r| r.is_ok()));
    }

    #[test]
    fn empty_and_comment_only_inputs_yield_nothing() {
        assert!(read_all("").is_empty());
        assert!(read_all("# only\n\n   \n").is_empty());
    }

    #[test]
    fn missing_file_names_the_path() {
        let e = RecordingReader::open(Path::new("/nonexistent/rec.csv"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("/nonexistent/rec.csv"), "{e}");
    }

    #[test]
    fn gaps_are_reported_with_their_line() {
        let text =
            "imu,0,0,0,9.8,0,0,0,,,,\nimu,0.005,0,0,9.8,0,0,0,,,,\nimu,3.0,0,0,9.8,0,0,0,,,,\n";
        let mut r = RecordingReader::new(text.as_bytes(), Path::new("g.csv"));
        for x in r.by_ref() {
            x.unwrap();
        }
        let (gaps, n) = r.gaps();
        assert_eq!(n, 1);
        assert_eq!(gaps[0].line, 3);
        assert_eq!(gaps[0].stream, "imu");
    }

    /// (line, stream) of every gap the reader notes in `text`.
    fn gaps_in(text: &str) -> Vec<(u64, &'static str)> {
        let mut r = RecordingReader::new(text.as_bytes(), Path::new("g.csv"));
        for x in r.by_ref() {
            x.unwrap();
        }
        let (gaps, n) = r.gaps();
        assert_eq!(gaps.len() as u64, n);
        gaps.iter().map(|g| (g.line, g.stream)).collect()
    }

    /// Rows of each `(stream, times)`, interleaved by time, and a function
    /// giving the line of `stream`'s row at `t`.
    fn merged(streams: &[(&'static str, &[f64])]) -> (String, impl Fn(&str, f64) -> u64) {
        let mut rows: Vec<(f64, &'static str)> = streams
            .iter()
            .flat_map(|(s, ts)| ts.iter().map(move |&t| (t, *s)))
            .collect();
        rows.sort_by(|a, b| a.0.total_cmp(&b.0));
        let text = rows
            .iter()
            .map(|(t, s)| match *s {
                "imu" => format!("imu,{t},0,0,9.8,0,0,0,,,,\n"),
                s => format!("{s},{t},101325,\n"),
            })
            .collect();
        let line = move |s: &str, t: f64| {
            1 + rows.iter().position(|r| r.1 == s && r.0 == t).unwrap() as u64
        };
        (text, line)
    }

    /// A 100 Hz IMU from 0 to `end_s`.
    fn imu_100hz(end_s: f64) -> Vec<f64> {
        (0..=(end_s * 100.0) as usize)
            .map(|i| i as f64 * 0.01)
            .collect()
    }

    #[test]
    fn a_slow_stream_is_silent_only_after_three_of_its_intervals() {
        let imu = imu_100hz(70.0);
        // a 1.000 Hz barometer (times 1 s apart but for rounding, above 1 s
        // as often as not), its first interval included
        let t: Vec<f64> = (0..60).map(|i| 0.1 + i as f64 * 1.0).collect();
        assert!(t.windows(2).any(|w| w[1] - w[0] > 1.0));
        assert_eq!(gaps_in(&merged(&[("imu", &imu), ("baro", &t)]).0), []);
        assert_eq!(gaps_in(&baro_rows(&t)), []);
        // a phone's: 1.07 s, one pair 1.9 of that apart; a 0.7 Hz one
        let mut t: Vec<f64> = (0..60).map(|i| i as f64 * 1.0708).collect();
        t[20] += 0.95;
        assert_eq!(gaps_in(&merged(&[("imu", &imu), ("baro", &t)]).0), []);
        let t: Vec<f64> = (0..40).map(|i| i as f64 * 1.404).collect();
        assert_eq!(gaps_in(&baro_rows(&t)), []);
        // 3.5 s without a sample of it is a gap, at its line
        let mut t: Vec<f64> = (0..20).map(|i| i as f64).collect();
        t.extend((0..10).map(|i| 22.5 + i as f64));
        let (text, line) = merged(&[("imu", &imu), ("baro", &t)]);
        assert_eq!(gaps_in(&text), [(line("baro", 22.5), "baro")]);
        // a 0.1 Hz reference barometer, then silent 45 s
        let mut t: Vec<f64> = (0..7).map(|i| i as f64 * 10.0).collect();
        assert_eq!(gaps_in(&merged(&[("refbaro", &t)]).0), []);
        t.extend([105.0, 115.0]);
        let (text, line) = merged(&[("refbaro", &t)]);
        assert_eq!(gaps_in(&text), [(line("refbaro", 105.0), "refbaro")]);
        // a 1 Hz one silent 5 s (under the 30 s any reference was allowed)
        let t = [0.0, 1.0, 2.0, 3.0, 8.0, 9.0];
        let (text, line) = merged(&[("imu", &imu), ("refbaro", &t)]);
        assert_eq!(gaps_in(&text), [(line("refbaro", 8.0), "refbaro")]);
    }

    #[test]
    fn a_fast_stream_is_silent_after_a_second_as_before() {
        // a 100 Hz IMU silent 1.1 s, a 10 Hz barometer silent 1.2 s
        let imu: Vec<f64> = imu_100hz(10.0)
            .into_iter()
            .filter(|&t| t <= 5.0 || t >= 6.1)
            .collect();
        let baro: Vec<f64> = (0..=100)
            .map(|i| i as f64 * 0.1)
            .filter(|&t| t <= 3.0 || t >= 4.2)
            .collect();
        let (text, line) = merged(&[("imu", &imu), ("baro", &baro)]);
        // the first samples after the silences: 4.2 s and about 6.1 s
        let (imu_back, baro_back) = (imu[501], baro[31]);
        assert!((imu_back - 6.1).abs() < 1e-9 && (baro_back - 4.2).abs() < 1e-9);
        assert_eq!(
            gaps_in(&text),
            [
                (line("baro", baro_back), "baro"),
                (line("imu", imu_back), "imu")
            ]
        );
        // a gap among its last few intervals does not make a stream "slow"
        let t = [0.0, 0.1, 0.2, 0.3, 5.0, 5.1, 5.2, 6.5, 6.6];
        assert_eq!(gaps_in(&baro_rows(&t)), [(5, "baro"), (8, "baro")]);
    }

    #[test]
    fn writer_refuses_a_required_field_that_is_not_finite() {
        let imu = |t: f64, a: f64, q: f64, has_orientation: u32| {
            Record::Imu(ImuSample {
                header: Header {
                    sensor_time_s: t,
                    ..Header::default()
                },
                accel_mps2: [0.1, a, 9.8],
                gyro_rps: [0.0; 3],
                orientation_wxyz: [q, 0.0, 0.0, 0.0],
                has_orientation,
                _reserved: 0,
            })
        };
        let mut w = RecordingWriter::new(Vec::new()).unwrap();
        w.write(&imu(0.0, 0.2, 1.0, 1)).unwrap();
        for (bad, field) in [
            (imu(0.01, f64::NAN, 1.0, 1), "ay"),
            (imu(0.01, 0.2, f64::INFINITY, 1), "qw"),
            (imu(f64::NAN, 0.2, 1.0, 1), "t"),
        ] {
            let e = w.write(&bad).unwrap_err();
            assert_eq!(e.kind(), io::ErrorKind::InvalidData);
            assert!(
                e.to_string()
                    .contains(&format!("field {field} is not finite")),
                "{e}"
            );
        }
        // the optional fields are written empty, as before
        w.write(&imu(0.02, 0.2, f64::NAN, 0)).unwrap();
        w.write(&Record::Baro(BaroSample {
            header: Header {
                sensor_time_s: 0.03,
                ..Header::default()
            },
            pressure_pa: 101_325.0,
            temperature_c: f64::NAN,
            source: BARO_MOBILE,
            _reserved: 0,
        }))
        .unwrap();
        let e = w
            .write(&Record::Truth(TruthSample {
                t_s: 0.04,
                height_m: f64::NEG_INFINITY,
            }))
            .unwrap_err();
        assert!(e.to_string().contains("field height_m"), "{e}");
        // nothing of a refused record was written: the file reads back whole
        let bytes = w.into_inner();
        let back: Vec<_> = RecordingReader::new(&bytes[..], Path::new("m")).collect();
        assert_eq!(back.len(), 3, "{}", String::from_utf8_lossy(&bytes));
        assert!(back.iter().all(Result::is_ok), "{back:?}");
    }

    #[test]
    fn writer_round_trips_bit_for_bit() {
        let recs = [
            Record::Imu(ImuSample {
                header: Header {
                    sensor_time_s: 0.1 + 0.2,
                    ..Header::default()
                },
                accel_mps2: [1.0 / 3.0, -2e-9, 9.806_65],
                gyro_rps: [0.1, 0.2, 0.3],
                orientation_wxyz: [0.9, 0.1, 0.2, 0.3742],
                has_orientation: 1,
                _reserved: 0,
            }),
            Record::Baro(BaroSample {
                header: Header {
                    sensor_time_s: 0.5,
                    ..Header::default()
                },
                pressure_pa: 101_325.123_456_789,
                temperature_c: f64::NAN,
                source: BARO_REFERENCE,
                _reserved: 0,
            }),
            Record::Truth(TruthSample {
                t_s: 0.5,
                height_m: 3.42,
            }),
        ];
        let mut w = RecordingWriter::new(Vec::new()).unwrap();
        for r in &recs {
            w.write(r).unwrap();
        }
        let bytes = w.into_inner();
        let back: Vec<Record> = RecordingReader::new(&bytes[..], Path::new("m"))
            .map(|r| r.unwrap())
            .collect();
        assert_eq!(back[0], recs[0]);
        assert_eq!(back[2], recs[2]);
        let (Record::Baro(a), Record::Baro(b)) = (back[1], recs[1]) else {
            panic!()
        };
        assert_eq!(a.pressure_pa.to_bits(), b.pressure_pa.to_bits());
        assert!(a.temperature_c.is_nan());
    }

    #[test]
    fn fast_path_builds_exactly_what_the_general_parse_builds() {
        for line in [
            "imu,0.005,9.745289047826502,0.34035249141929835,-0.12513449044303468,0.0008933031701606682,-0.0030730963497651465,0.004169395852910044,-0.023860508202859895,0.7065695597823264,0.026706527137768627,0.7067367931171762",
            "imu,1e3,0,-0,9.81,1E-5,2.5e+2,3,,,,",
            "baro,0.03523384100176681,99494.62890625,24.99",
            "refbaro,12,101300,",
            "truth,0.5,3.42",
            "step,0.5,-0.17",
        ] {
            let fast = fast_parse_line(line.as_bytes()).expect(line);
            let slow = parse_line(Path::new("x"), 1, line.as_bytes()).unwrap();
            // compare bit patterns (NaN temperature included)
            let bits = |r: &Record| format!("{r:?}");
            assert_eq!(bits(&fast), bits(&slow), "{line}");
        }
        // shapes the fast path leaves to the general parse
        for line in [
            "imu, 0,0,0,9.8,0,0,0,,,,",
            "imu,0,0,0,9.8,0,0,0,1,0,,",
            "imu,0,0,0,9.8,0,0,0,,,,,",
            "imu,0,0,0,NaN,0,0,0,,,,",
            "baro,0.3,101325",
            "baro,0.3,101325,1,2",
            "landmark,0.02,-2",
        ] {
            assert_eq!(fast_parse_line(line.as_bytes()), None, "{line}");
        }
    }

    #[test]
    fn rows_read_straight_from_the_buffer_equal_the_line_splitting_path() {
        // shapes at the edges of the fast path: line ends, empty fields,
        // spaces, exponents, bad rows; a reader with a 4-byte buffer never
        // holds a whole row, so it reads every line through the split path
        let text = "imu,0.005,0.1,0.2,9.81,0.01,0.02,0.03,1,0,0,0\r\n\
            imu,0.010,0.1,0.2,9.81,0.01,0.02,0.03,,,,\n\
            imu,0.015,0.1,0.2,9.81,0.01,0.02,0.03,,,,\r\n\
            imu,0.016,0.1,0.2,9.81,0.01,0.02,0.03,,,,,\n\
            imu,0.017,0.1,0.2,9.81,0.01,0.02,0.03,1,0,0,\n\
            imu,0.018,1e-3,0.2,9.81,0.01,0.02,0.03,1,0,0,0 \n\
            imu,0.019,0.1,0.2,9.81,0.01,0.02,0.03,1,0,0,0\r\r\n\
            baro,0.020,101325.5,\r\n\
            baro,0.021,101325.5,\n\
            baro,0.022,101325.5,21.5\r\n\
            baro,0.023,101325.5\n\
            refbaro,0.024,101300,20\n\
            refbaro,0.025,101300,\n\
            truth,0.026,1.25\r\n\
            truth,0.027,-0.000123456789012345678\n\
            step,0.028,0.17\n\
            landmark,0.029,-2\n\
            step,0.030,0.17x\n\
            imu ,0.031,0.1,0.2,9.81,0.01,0.02,0.03,,,,\n\
            imu,0.032,0.1,0.2,9.81,0.01,0.02,0.03,,,,";
        let fast = format!("{:?}", read_all(text));
        let split = RecordingReader::new(
            io::BufReader::with_capacity(4, text.as_bytes()),
            Path::new("test.csv"),
        );
        assert_eq!(format!("{:?}", split.collect::<Vec<_>>()), fast);
        let out = read_all(text);
        assert_eq!(out.len(), 20);
        let bad: Vec<u64> = out
            .iter()
            .filter_map(|r| r.as_ref().err().map(|e| e.line))
            .collect();
        assert_eq!(bad, [4, 5, 11, 18]);
        let Record::Baro(b) = out[7].as_ref().unwrap() else {
            panic!("{:?}", out[7])
        };
        assert!(b.temperature_c.is_nan());
    }

    use proptest::prelude::Strategy;

    fn shortest_f64() -> impl Strategy<Value = String> {
        proptest::prelude::any::<f64>().prop_map(|v| {
            let mut b = ryu::Buffer::new();
            b.format(v).to_string()
        })
    }

    fn finite_f64() -> impl Strategy<Value = String> {
        proptest::prelude::any::<f64>()
            .prop_filter("finite", |v| v.is_finite())
            .prop_map(|v| {
                let mut b = ryu::Buffer::new();
                b.format_finite(v).to_string()
            })
    }

    fn any_field() -> impl Strategy<Value = String> {
        proptest::prop_oneof![
            shortest_f64(),
            (-1e6f64..1e6).prop_map(|v| format!("{v}")),
            "-?[0-9]{0,4}(\\.[0-9]{0,22})?([eE][+-]?[0-9]{0,3})?",
            proptest::prelude::Just(String::new()),
            "[ a-z.,+-]{0,3}",
        ]
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(3000))]

        /// Random rows (good, bad and odd fields, all line ends) read the
        /// same through the straight-from-the-buffer path and the
        /// line-splitting one.
        #[test]
        fn straight_and_split_paths_agree_on_random_rows(
            rows in proptest::collection::vec(
                (
                    proptest::prop_oneof![
                        // fields of any kind and count
                        (0usize..6, proptest::collection::vec(any_field(), 0..13)),
                        // well-formed: the count each kind has, finite
                        // numbers, optional fields left empty
                        (0usize..6).prop_flat_map(|k| (
                            proptest::prelude::Just(k),
                            proptest::collection::vec(finite_f64(), [11, 3, 3, 2, 2, 2][k]),
                            proptest::prelude::any::<bool>(),
                        )).prop_map(|(k, mut f, empty)| {
                            if empty && k == 0 {
                                f[7..].iter_mut().for_each(String::clear);
                            }
                            if empty && (k == 1 || k == 2) {
                                f[2].clear();
                            }
                            if k == 5 {
                                f[1] = "-3".into(); // a landmark's floor
                            }
                            (k, f)
                        }),
                    ],
                    proptest::prop_oneof![
                        proptest::prelude::Just("\n"),
                        proptest::prelude::Just("\r\n"),
                        proptest::prelude::Just(" \n"),
                        proptest::prelude::Just("\r\r\n"),
                        proptest::prelude::Just(""),
                    ],
                ),
                1..8,
            )
        ) {
            let mut text = String::new();
            for (i, ((kind, fields), end)) in rows.iter().enumerate() {
                text.push_str(["imu", "baro", "refbaro", "truth", "step", "landmark"][*kind]);
                for (j, f) in fields.iter().enumerate() {
                    // time runs forward, so that the rows' values are compared
                    let f = if j == 0 { format!("{i}") } else { f.clone() };
                    text.push(',');
                    text.push_str(&f);
                }
                text.push_str(end);
            }
            let fast = format!("{:?}", read_all(&text));
            let split = RecordingReader::new(
                io::BufReader::with_capacity(4, text.as_bytes()),
                Path::new("test.csv"),
            );
            proptest::prop_assert_eq!(format!("{:?}", split.collect::<Vec<_>>()), fast);
            // and each row the straight path takes is what the general parse builds
            for line in text.split_inclusive('\n') {
                let mut rec = Record::Step(TruthStep { t_s: 0.0, rise_m: 0.0 });
                if let Some(n) = fast_line(line.as_bytes(), &mut rec) {
                    proptest::prop_assert_eq!(n, line.len());
                    let general = parse_line(Path::new("x"), 1, trim(line.trim_end_matches(['\r', '\n']).as_bytes()));
                    proptest::prop_assert_eq!(format!("{:?}", Ok::<_, LineError>(rec)), format!("{general:?}"), "{:?}", line);
                }
            }
        }
    }

    #[test]
    fn lines_straddling_the_input_buffer_read_the_same() {
        let text = "# altifuse recording v1\r\n\
            imu,0.005,0.1,0.2,9.81,0.01,0.02,0.03,1,0,0,0\r\n\
            imu,0.010,0.1,0.2,9.81,0.01,0.02,0.03,,,,\n\
            \n\
            baro,0.010,101325.5,21.5\n\
            imu,0.2,0,zero,9.8,0,0,0,,,,\n\
            truth,0.010,1.25";
        let want = format!("{:?}", read_all(text));
        for cap in [1, 2, 7, 13, 64] {
            let r = RecordingReader::new(
                io::BufReader::with_capacity(cap, text.as_bytes()),
                Path::new("test.csv"),
            );
            let got: Vec<_> = r.collect();
            assert_eq!(format!("{got:?}"), want, "capacity {cap}");
            assert_eq!(got.len(), 5);
            assert_eq!(got[3].as_ref().unwrap_err().line, 6);
        }
    }
}
