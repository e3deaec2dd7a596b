//! Replay of a recording (v1, or any importable format) as a [`SampleSource`].

use std::collections::VecDeque;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use crate::import::{import, Format};
use crate::recording::{Record, RecordingReader};
use crate::source::{SampleSource, SourceError};

enum Inner {
    /// Streamed line by line: constant memory, any length.
    V1(Box<RecordingReader<BufReader<std::fs::File>>>),
    /// An imported recording, converted up front.
    Imported(VecDeque<Record>),
}

/// Replays a recording in file order. Bad lines are skipped and counted
/// (the first one is kept for the report), exactly as `altifuse replay`
/// reads a file, so the daemon and the offline estimator see the same samples.
pub struct ReplaySource {
    inner: Inner,
    path: PathBuf,
    format: String,
    /// Lines skipped because they did not parse.
    pub skipped: u64,
    /// The first skipped line's error, with file and line.
    pub first_error: Option<String>,
}

/// Opens `file` as `format` ("v1" or an import format name).
pub fn open_replay(file: &Path, format: &str) -> Result<ReplaySource, SourceError> {
    let err = |message: String| SourceError {
        source_name: format!("replay {}", file.display()),
        message,
    };
    let inner = if format == "v1" {
        Inner::V1(Box::new(
            RecordingReader::open(file).map_err(|e| err(e.to_string()))?,
        ))
    } else {
        let f = Format::from_name(format).ok_or_else(|| {
            err(format!(
                "unknown format {format:?} (source.format: v1 or an import format)"
            ))
        })?;
        let imported = import(f, file).map_err(|e| err(e.to_string()))?;
        Inner::Imported(imported.records.into())
    };
    Ok(ReplaySource {
        inner,
        path: file.to_path_buf(),
        format: format.to_string(),
        skipped: 0,
        first_error: None,
    })
}

impl SampleSource for ReplaySource {
    fn next_record(&mut self) -> Result<Option<Record>, SourceError> {
        match &mut self.inner {
            Inner::Imported(q) => Ok(q.pop_front()),
            Inner::V1(r) => loop {
                match r.next_checked() {
                    None => return Ok(None),
                    Some(Ok(rec)) => return Ok(Some(rec)),
                    // the file itself failed: not a bad line to skip
                    Some(Err(e)) if e.is_read_error() => {
                        return Err(SourceError {
                            source_name: self.describe(),
                            message: e.to_string(),
                        })
                    }
                    Some(Err(e)) => {
                        self.skipped += 1;
                        if self.first_error.is_none() {
                            self.first_error = Some(e.to_string());
                        }
                    }
                }
            },
        }
    }

    fn needs_pacing(&self) -> bool {
        true
    }

    fn describe(&self) -> String {
        format!("replay {} ({})", self.path.display(), self.format)
    }

    fn skipped(&self) -> Option<(u64, &str)> {
        self.first_error.as_deref().map(|e| (self.skipped, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::RecordingWriter;
    use crate::wire::{BaroSample, ImuSample, BARO_MOBILE};

    #[test]
    fn a_read_error_is_an_error_not_a_skipped_line() {
        // a folder opens, and its first read fails
        let dir = tempfile::tempdir().unwrap();
        let mut src = open_replay(dir.path(), "v1").unwrap();
        let e = src.next_record().unwrap_err();
        assert!(e.to_string().contains("read error"), "{e}");
        assert_eq!(src.skipped, 0);
    }

    #[test]
    fn replays_a_v1_file_skipping_bad_lines() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.csv");
        let mut w = RecordingWriter::new(Vec::new()).unwrap();
        let mut imu = ImuSample::default();
        imu.header.sensor_time_s = 0.005;
        imu.accel_mps2 = [0.0, 0.0, 9.81];
        w.write(&Record::Imu(imu)).unwrap();
        let mut text = String::from_utf8(w.into_inner()).unwrap();
        text.push_str("imu,zzz\n");
        let mut w = RecordingWriter::new(Vec::new()).unwrap();
        let b = BaroSample {
            pressure_pa: 101000.0,
            temperature_c: f64::NAN,
            source: BARO_MOBILE,
            header: crate::wire::Header {
                sensor_time_s: 0.01,
                ..Default::default()
            },
            _reserved: 0,
        };
        w.write(&Record::Baro(b)).unwrap();
        let more = String::from_utf8(w.into_inner()).unwrap();
        text.push_str(more.lines().nth(1).unwrap());
        text.push('\n');
        std::fs::write(&p, text).unwrap();

        let mut s = open_replay(&p, "v1").unwrap();
        assert!(matches!(s.next_record().unwrap(), Some(Record::Imu(_))));
        assert!(matches!(s.next_record().unwrap(), Some(Record::Baro(_))));
        assert!(s.next_record().unwrap().is_none());
        assert_eq!(s.skipped, 1);
        assert!(s.first_error.as_deref().unwrap().contains(":3:"));
    }

    #[test]
    fn missing_file_and_unknown_format_are_named() {
        let e = open_replay(Path::new("/no/such/rec.csv"), "v1")
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("/no/such/rec.csv"), "{e}");
        let e = open_replay(Path::new("/no/such/rec.csv"), "bogus")
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("bogus"), "{e}");
    }
}
