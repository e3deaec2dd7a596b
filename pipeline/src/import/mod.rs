//! Importers: other recording formats read as they are and turned into
//! recording-v1 records, in time order. `altifuse import` writes them out;
//! the acquire stage can replay them directly.

pub mod coremotion;
pub mod ipin;
pub mod mtmanager;
pub mod phyphox;
pub mod xbus;

use std::path::{Path, PathBuf};

use crate::recording::Record;

/// The formats `altifuse import --from` knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Ipin,
    Phyphox,
    Coremotion,
    Xbus,
    Mtmanager,
}

impl Format {
    pub const ALL: [Format; 5] = [
        Format::Ipin,
        Format::Phyphox,
        Format::Coremotion,
        Format::Xbus,
        Format::Mtmanager,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Format::Ipin => "ipin",
            Format::Phyphox => "phyphox",
            Format::Coremotion => "coremotion",
            Format::Xbus => "xbus",
            Format::Mtmanager => "mtmanager",
        }
    }

    pub fn from_name(name: &str) -> Option<Format> {
        Format::ALL.into_iter().find(|f| f.name() == name)
    }
}

/// What an importer produced.
#[derive(Debug, Clone, Default)]
pub struct Imported {
    /// Records in non-decreasing time order.
    pub records: Vec<Record>,
    /// Provenance and anything worth telling the user (written as comments).
    pub notes: Vec<String>,
    /// Every file the importer read (a folder's or an episode's files, not
    /// only the path it was given): a command's outputs must not be one of them.
    pub files: Vec<PathBuf>,
}

/// An input that could not be imported: names the file and where in it.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("cannot read {}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// `at` is "line N", "byte N", or a field name.
    #[error("{}: {at}: {what}", path.display())]
    Bad {
        path: PathBuf,
        at: String,
        what: String,
    },
}

/// Imports `input` (a file, or a folder for multi-file formats).
pub fn import(format: Format, input: &Path) -> Result<Imported, ImportError> {
    match format {
        Format::Ipin => ipin::import(input),
        Format::Phyphox => phyphox::import(input),
        Format::Coremotion => coremotion::import(input),
        Format::Xbus => xbus::import(input),
        Format::Mtmanager => mtmanager::import(input),
    }
}

/// Imports a one-file format from bytes already read (standard input);
/// `name` names them in messages. `files` is empty: no file was read.
/// A folder format (phyphox, coremotion) cannot come as one stream of bytes.
pub fn import_bytes(format: Format, bytes: Vec<u8>, name: &Path) -> Result<Imported, ImportError> {
    let mut imported = match format {
        Format::Ipin => ipin::import_text(&text_of(bytes), name),
        Format::Xbus => xbus::import_bytes(&bytes, name),
        Format::Mtmanager => mtmanager::import_bytes(&bytes, name),
        Format::Phyphox | Format::Coremotion => Err(ImportError::Bad {
            path: name.to_path_buf(),
            at: "input".into(),
            what: format!(
                "a {} import reads several files: give the folder or episode, not one stream",
                format.name()
            ),
        }),
    }?;
    imported.files.clear();
    Ok(imported)
}

// ---------------------------------------------------------------------------
// Helpers shared by the importers.

use crate::wire::{BaroSample, Header, ImuSample, BARO_MOBILE};

/// Standard gravity, m/s² (converts readings in g).
pub const STANDARD_GRAVITY: f64 = 9.806_65;

/// How many bad lines are listed one by one in the notes; the rest are counted.
pub const MAX_LISTED_PROBLEMS: usize = 20;

/// Reads a whole text file; bytes that are not UTF-8 become U+FFFD, so the
/// line holding them fails to parse and is reported, not the whole file. A
/// byte order mark at the start (Excel's "CSV UTF-8", Notepad) is dropped,
/// and lines may end in LF, CRLF or CR alone.
pub fn read_text(path: &Path) -> Result<String, ImportError> {
    let bytes = std::fs::read(path).map_err(|source| ImportError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(text_of(bytes))
}

/// [`read_text`] of bytes already read.
pub fn text_of(mut bytes: Vec<u8>) -> String {
    if bytes.starts_with(crate::recording::UTF8_BOM) {
        bytes.drain(..crate::recording::UTF8_BOM.len());
    }
    let mut text = match String::from_utf8(bytes) {
        Ok(s) => s,
        Err(e) => String::from_utf8_lossy(e.as_bytes()).into_owned(),
    };
    // Lines that end in a carriage return alone (classic Mac OS, some
    // exporters) are lines too: a lone CR becomes a line feed, so that line
    // numbers are the ones an editor shows.
    if text.contains('\r') && text.replace("\r\n", "").contains('\r') {
        text = text.replace("\r\n", "\n").replace('\r', "\n");
    }
    text
}

/// Lines that were skipped, with where they are, for the notes.
#[derive(Debug, Clone, Default)]
pub struct Skipped {
    pub count: usize,
    pub listed: Vec<String>,
}

impl Skipped {
    pub fn add(&mut self, path: &Path, line: usize, what: impl std::fmt::Display) {
        self.add_at(path, &format!("{line}"), what);
    }

    /// Like [`add`](Self::add) with a free-form place (`t = …`).
    pub fn add_at(&mut self, path: &Path, at: &str, what: impl std::fmt::Display) {
        self.count += 1;
        if self.listed.len() < MAX_LISTED_PROBLEMS {
            self.listed.push(format!("{}:{at}: {what}", path.display()));
        }
    }

    /// Appends the skip report to `notes` (nothing when nothing was skipped).
    pub fn report(&self, notes: &mut Vec<String>) {
        if self.count == 0 {
            return;
        }
        notes.push(format!("skipped {} malformed line(s):", self.count));
        for l in &self.listed {
            notes.push(format!("  {l}"));
        }
        if self.count > self.listed.len() {
            notes.push(format!("  … and {} more", self.count - self.listed.len()));
        }
    }
}

/// Drops the records with a required field that is not finite — finite
/// readings scaled or interpolated past f64's range, e.g. 1e308 hPa — each
/// named in `skipped` by its file (`baro_file` for barometer records) and
/// time: recording v1 cannot write them, and the rest is kept.
pub fn drop_non_finite(
    records: &mut Vec<Record>,
    skipped: &mut Skipped,
    file: &Path,
    baro_file: &Path,
) {
    records.retain(|r| {
        let Some(field) = r.non_finite_field() else {
            return true;
        };
        let path = if matches!(r, Record::Baro(_)) {
            baro_file
        } else {
            file
        };
        skipped.add_at(
            path,
            &format!("t = {}", r.t_s()),
            format!("field {field} is not finite (sample skipped)"),
        );
        false
    });
}

/// A finite number, or a message saying what is wrong with `text`.
pub fn number(text: &str, field: &str) -> Result<f64, String> {
    let t = text.trim().trim_matches('"');
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("field {field} is not finite ({t:?})")),
        Err(_) => Err(format!(
            "field {field}: {:?} is not a number",
            t.chars().take(40).collect::<String>()
        )),
    }
}

/// Which of `t` (in order) form the longest strictly increasing
/// subsequence — of several, the one that takes the earliest element at
/// each step. Non-finite times are never in it. O(n log n).
pub fn longest_increasing(t: &[f64]) -> Vec<bool> {
    let n = t.len();
    // length of the longest increasing run ending at i, and starting at i
    let (mut end, mut start) = (vec![0usize; n], vec![0usize; n]);
    let mut tails: Vec<f64> = Vec::new();
    for (i, &x) in t.iter().enumerate() {
        if !x.is_finite() {
            continue;
        }
        let k = tails.partition_point(|&y| y < x);
        if k == tails.len() {
            tails.push(x);
        } else {
            tails[k] = x;
        }
        end[i] = k + 1;
    }
    let best = tails.len();
    tails.clear();
    for (i, &x) in t.iter().enumerate().rev() {
        if !x.is_finite() {
            continue;
        }
        // increasing forward = decreasing backward: on −t
        let k = tails.partition_point(|&y| y < -x);
        if k == tails.len() {
            tails.push(-x);
        } else {
            tails[k] = -x;
        }
        start[i] = k + 1;
    }
    let mut keep = vec![false; n];
    let (mut len, mut last) = (0usize, f64::NEG_INFINITY);
    for i in 0..n {
        if end[i] > 0 && end[i] + start[i] == best + 1 && end[i] == len + 1 && t[i] > last {
            keep[i] = true;
            len += 1;
            last = t[i];
        }
    }
    keep
}

/// One timed stream of N-vectors, strictly increasing in time, that can be
/// read at any time by linear interpolation between its two neighbours.
/// Queries must come in non-decreasing time (a cursor walks forward).
#[derive(Debug, Clone, Default)]
pub struct Track<const N: usize> {
    pub t: Vec<f64>,
    pub v: Vec<[f64; N]>,
    cursor: usize,
}

impl<const N: usize> Track<N> {
    pub fn new() -> Self {
        Self {
            t: Vec::new(),
            v: Vec::new(),
            cursor: 0,
        }
    }

    /// Appends a sample; returns false (and keeps nothing) when `t` does not
    /// move forward, so the caller can report the line.
    pub fn push(&mut self, t: f64, v: [f64; N]) -> bool {
        if let Some(&last) = self.t.last() {
            if t <= last {
                return false;
            }
        }
        self.t.push(t);
        self.v.push(v);
        true
    }

    /// A track of `rows` (time, values) in file order: the most rows whose
    /// times increase are kept (the longest strictly increasing run, the
    /// earliest of equals), so one wild timestamp costs its own line instead
    /// of every line after it. Returns the track and the indices into `rows`
    /// of those left out, in order.
    pub fn from_rows(rows: &[(f64, [f64; N])]) -> (Self, Vec<usize>) {
        let t: Vec<f64> = rows.iter().map(|r| r.0).collect();
        let keep = longest_increasing(&t);
        let mut track = Self::new();
        let mut left_out = Vec::new();
        for (i, (r, k)) in rows.iter().zip(keep).enumerate() {
            if k {
                track.t.push(r.0);
                track.v.push(r.1);
            } else {
                left_out.push(i);
            }
        }
        (track, left_out)
    }

    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The two samples around `t` and the weight of the later one; `None`
    /// outside the track's span or across a gap longer than `max_gap_s`.
    fn bracket(&mut self, t: f64, max_gap_s: f64) -> Option<(usize, usize, f64)> {
        let n = self.t.len();
        if n == 0 || t < self.t[0] || t > self.t[n - 1] {
            return None;
        }
        while self.cursor + 1 < n && self.t[self.cursor + 1] < t {
            self.cursor += 1;
        }
        let i = self.cursor;
        if self.t[i] == t || i + 1 == n {
            return Some((i, i, 0.0));
        }
        let (t0, t1) = (self.t[i], self.t[i + 1]);
        if t1 - t0 > max_gap_s {
            return None;
        }
        Some((i, i + 1, (t - t0) / (t1 - t0)))
    }

    /// Linear interpolation at `t` (non-causal: uses the next sample).
    pub fn at(&mut self, t: f64, max_gap_s: f64) -> Option<[f64; N]> {
        let (i, j, w) = self.bracket(t, max_gap_s)?;
        let mut out = [0.0; N];
        for (k, o) in out.iter_mut().enumerate() {
            *o = self.v[i][k] + w * (self.v[j][k] - self.v[i][k]);
        }
        Some(out)
    }
}

impl Track<4> {
    /// Normalised linear interpolation of unit quaternions (w, x, y, z),
    /// taking the shorter way round (q and −q are the same rotation).
    pub fn quat_at(&mut self, t: f64, max_gap_s: f64) -> Option<[f64; 4]> {
        let (i, j, w) = self.bracket(t, max_gap_s)?;
        let (a, b) = (self.v[i], self.v[j]);
        let dot: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        let s = if dot < 0.0 { -1.0 } else { 1.0 };
        let mut q = [0.0; 4];
        for k in 0..4 {
            q[k] = (1.0 - w) * a[k] + w * s * b[k];
        }
        let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if n.is_nan() || n <= 0.5 {
            return None;
        }
        Some(q.map(|x| x / n))
    }
}

/// An IMU record at `t_s`; `orientation` = sensor → ENU quaternion (w, x, y, z).
pub fn imu_record(
    t_s: f64,
    accel_mps2: [f64; 3],
    gyro_rps: [f64; 3],
    orientation: Option<[f64; 4]>,
) -> Record {
    Record::Imu(ImuSample {
        header: Header {
            sensor_time_s: t_s,
            ..Header::default()
        },
        accel_mps2,
        gyro_rps,
        orientation_wxyz: orientation.unwrap_or([1.0, 0.0, 0.0, 0.0]),
        has_orientation: u32::from(orientation.is_some()),
        _reserved: 0,
    })
}

/// A mobile barometer record; `temperature_c` NaN when unknown.
pub fn baro_record(t_s: f64, pressure_pa: f64, temperature_c: f64) -> Record {
    Record::Baro(BaroSample {
        header: Header {
            sensor_time_s: t_s,
            ..Header::default()
        },
        pressure_pa,
        temperature_c,
        source: BARO_MOBILE,
        _reserved: 0,
    })
}

/// Stable sort into non-decreasing time (records of equal time keep their
/// relative order, so an IMU sample stays before the baro sample it preceded).
pub fn sort_by_time(records: &mut [Record]) {
    records.sort_by(|a, b| a.t_s().total_cmp(&b.t_s()));
}

/// Moves the worn barometer's samples `delay_s` earlier (a barometer that
/// stamps them late) and restores time order, stably; returns how many moved.
pub fn baro_earlier(records: &mut [Record], delay_s: f64) -> usize {
    let mut moved = 0;
    for r in records.iter_mut() {
        if let Record::Baro(b) = r {
            if b.source == BARO_MOBILE {
                b.header.sensor_time_s -= delay_s;
                moved += 1;
            }
        }
    }
    sort_by_time(records);
    moved
}

/// Rotates `v` by the unit quaternion `q` = (w, x, y, z): R(q)·v.
pub fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = q;
    [
        (1.0 - 2.0 * (y * y + z * z)) * v[0]
            + 2.0 * (x * y - w * z) * v[1]
            + 2.0 * (x * z + w * y) * v[2],
        2.0 * (x * y + w * z) * v[0]
            + (1.0 - 2.0 * (x * x + z * z)) * v[1]
            + 2.0 * (y * z - w * x) * v[2],
        2.0 * (x * z - w * y) * v[0]
            + 2.0 * (y * z + w * x) * v[1]
            + (1.0 - 2.0 * (x * x + y * y)) * v[2],
    ]
}

/// "N stream samples over S s (R Hz)" for the notes.
pub fn rate_note(name: &str, t: &[f64]) -> String {
    match (t.first(), t.last()) {
        (Some(a), Some(b)) if t.len() > 1 && b > a => format!(
            "{name}: {} samples, {:.3} s to {:.3} s, {:.2} Hz",
            t.len(),
            a,
            b,
            (t.len() - 1) as f64 / (b - a)
        ),
        _ => format!("{name}: {} samples", t.len()),
    }
}

#[cfg(test)]
mod tests {
    use super::longest_increasing;

    fn kept(t: &[f64]) -> Vec<f64> {
        t.iter()
            .zip(longest_increasing(t))
            .filter_map(|(&x, k)| k.then_some(x))
            .collect()
    }

    #[test]
    fn keeps_the_most_rows_whose_times_increase() {
        assert_eq!(kept(&[]), Vec::<f64>::new());
        assert_eq!(kept(&[1.0, 2.0, 3.0]), vec![1.0, 2.0, 3.0]);
        // one wild time ahead: it goes, not everything after it
        assert_eq!(
            kept(&[1.0, 2.0, 50.0, 3.0, 4.0, 5.0]),
            vec![1.0, 2.0, 3.0, 4.0, 5.0]
        );
        // one wild time behind
        assert_eq!(kept(&[1.0, 2.0, -7.0, 3.0, 4.0]), vec![1.0, 2.0, 3.0, 4.0]);
        // a repeated time: the earlier one stays (as the line-by-line check did)
        let t = [1.0, 2.0, 2.0, 3.0];
        assert_eq!(longest_increasing(&t), vec![true, true, false, true]);
        // a block of wild times shorter than the good run after it
        assert_eq!(
            kept(&[1.0, 90.0, 91.0, 2.0, 3.0, 4.0]),
            vec![1.0, 2.0, 3.0, 4.0]
        );
        // non-finite times never count
        assert_eq!(kept(&[1.0, f64::NAN, 2.0, f64::INFINITY]), vec![1.0, 2.0]);
        // of equal choices, the earliest elements
        assert_eq!(kept(&[1.0, 5.0, 3.0, 6.0]), vec![1.0, 5.0, 6.0]);
    }
}
