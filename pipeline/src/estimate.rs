//! Estimate output format v1 (`FORMAT.md`): writer and reader.

use std::io::{self, BufRead, Write};
use std::path::{Path, PathBuf};

use crate::wire::HeightEstimate;

/// The six columns every estimate file starts with, in this order.
pub const ESTIMATE_HEADER: &str = "t,height_m,velocity_mps,height_std_m,accel_bias_mps2,stationary";

/// Writes estimate v1 rows. Floats in shortest exact form (bit-exact round trip).
pub struct EstimateWriter<W: Write> {
    out: W,
    fmt: ryu::Buffer,
    fast: zmij::Buffer,
    rows: u64,
}

/// Where zmij (faster) writes exactly what ryu writes: the same shortest
/// digits, in plain decimal notation. Outside it (exponent notation, where
/// zmij writes `e+16` and ryu `1e16`) ryu keeps the format as it was.
#[inline]
fn plain_range(v: f64) -> bool {
    v == 0.0 || (1e-4..1e15).contains(&v.abs())
}

/// `src` (at most 24 bytes) into `row[at..]` by two overlapping fixed-size
/// moves instead of a call to `memcpy` for a few bytes (which cost a third of
/// the row's formatting time).
#[inline(always)]
fn put(row: &mut [u8], at: usize, src: &[u8]) {
    let n = src.len();
    let dst = &mut row[at..at + n];
    if n >= 16 {
        dst[..16].copy_from_slice(&src[..16]);
        dst[n - 16..].copy_from_slice(&src[n - 16..]);
    } else if n >= 8 {
        dst[..8].copy_from_slice(&src[..8]);
        dst[n - 8..].copy_from_slice(&src[n - 8..]);
    } else if n >= 4 {
        dst[..4].copy_from_slice(&src[..4]);
        dst[n - 4..].copy_from_slice(&src[n - 4..]);
    } else {
        dst.copy_from_slice(src);
    }
}

impl<W: Write> EstimateWriter<W> {
    pub fn new(mut out: W) -> io::Result<Self> {
        out.write_all(ESTIMATE_HEADER.as_bytes())?;
        out.write_all(b"\n")?;
        Ok(Self {
            out,
            fmt: ryu::Buffer::new(),
            fast: zmij::Buffer::new(),
            rows: 0,
        })
    }

    pub fn write(&mut self, e: &HeightEstimate) -> io::Result<()> {
        // The whole row goes to a stack buffer, then out in one write: one
        // call into `out` per row instead of eleven. A shortest f64 is at
        // most 24 bytes, so 5 × (24 + 1) + 3 fit.
        let mut row = [0u8; 5 * 25 + 3];
        let mut n = 0;
        for (i, v) in [
            e.header.sensor_time_s,
            e.height_m,
            e.velocity_mps,
            e.height_std_m,
            e.accel_bias_mps2,
        ]
        .into_iter()
        .enumerate()
        {
            if i > 0 {
                row[n] = b',';
                n += 1;
            }
            let text: &[u8] = if !v.is_finite() {
                b"NaN"
            } else if plain_range(v) {
                self.fast.format_finite(v).as_bytes()
            } else {
                self.fmt.format_finite(v).as_bytes()
            };
            put(&mut row, n, text);
            n += text.len();
        }
        row[n..n + 3].copy_from_slice(if e.stationary() { b",1\n" } else { b",0\n" });
        n += 3;
        self.out.write_all(&row[..n])?;
        self.rows += 1;
        Ok(())
    }

    pub fn rows(&self) -> u64 {
        self.rows
    }

    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    pub fn into_inner(self) -> W {
        self.out
    }
}

/// One row of an estimate file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateRow {
    pub t_s: f64,
    pub height_m: f64,
    pub velocity_mps: f64,
    pub height_std_m: f64,
    pub accel_bias_mps2: f64,
    pub stationary: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum EstimateReadError {
    #[error("cannot read estimates {}: {source}", path.display())]
    Io { path: PathBuf, source: io::Error },
    #[error("{}:1: not an estimate file: header must start with {ESTIMATE_HEADER:?}", path.display())]
    Header { path: PathBuf },
    #[error("{}:{line}: {what}", path.display())]
    Line {
        path: PathBuf,
        line: u64,
        what: String,
    },
}

/// What a reader of estimates checks beyond the format's syntax.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Check {
    /// The columns parse: a value the writer wrote as `NaN` reads back as NaN.
    Syntax,
    /// Also every value finite and time never going backwards: rows that
    /// can be scored (`eval`), each refusal naming its line.
    Scorable,
}

/// The names of the five numeric columns, as in [`ESTIMATE_HEADER`].
const VALUE_COLUMNS: [&str; 5] = [
    "t",
    "height_m",
    "velocity_mps",
    "height_std_m",
    "accel_bias_mps2",
];

/// Reads a whole estimate file as written (tests comparing files): the
/// syntax is checked, the values are not (`NaN` reads back as NaN).
pub fn read_estimates(path: &Path) -> Result<Vec<EstimateRow>, EstimateReadError> {
    read_file(path, Check::Syntax)
}

/// [`read_estimates`] from a reader; `path` names it in errors.
pub fn read_estimates_from<R: BufRead>(
    input: R,
    path: &Path,
) -> Result<Vec<EstimateRow>, EstimateReadError> {
    read_rows(input, path, Check::Syntax)
}

/// Reads a whole estimate file to score it (`eval`): as [`read_estimates`],
/// and a value that is not finite (`FILE:LINE: height_m is not finite`) or a
/// time that goes backwards (`FILE:LINE: time goes backwards: t = X after
/// t = Y`) is an error. Equal times are allowed.
pub fn read_scorable_estimates(path: &Path) -> Result<Vec<EstimateRow>, EstimateReadError> {
    read_file(path, Check::Scorable)
}

/// [`read_scorable_estimates`] from a reader; `path` names it in errors.
pub fn read_scorable_estimates_from<R: BufRead>(
    input: R,
    path: &Path,
) -> Result<Vec<EstimateRow>, EstimateReadError> {
    read_rows(input, path, Check::Scorable)
}

fn read_file(path: &Path, check: Check) -> Result<Vec<EstimateRow>, EstimateReadError> {
    let f = std::fs::File::open(path).map_err(|source| EstimateReadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    read_rows(io::BufReader::new(f), path, check)
}

/// The lines of a file whose lines end in a carriage return alone (classic
/// Mac OS) read as one: said so, not taken for one bad row.
pub const CR_ONLY: &str = "lines end in a carriage return (CR) alone, not a line feed: \
                           convert them first, e.g. `tr '\\r' '\\n' < FILE > FIXED`";

fn read_rows<R: BufRead>(
    input: R,
    path: &Path,
    check: Check,
) -> Result<Vec<EstimateRow>, EstimateReadError> {
    let mut rows = Vec::new();
    let mut last_t = f64::NEG_INFINITY;
    let mut lines = input.lines();
    let bad = |line: u64, what: String| EstimateReadError::Line {
        path: path.to_path_buf(),
        line,
        what,
    };
    // a line that is not UTF-8 is a bad line, named; other read errors are I/O
    let read_err = |line: u64, source: io::Error| {
        if source.kind() == io::ErrorKind::InvalidData {
            bad(line, "not UTF-8 text".into())
        } else {
            EstimateReadError::Io {
                path: path.to_path_buf(),
                source,
            }
        }
    };
    match lines.next() {
        // A byte order mark (an editor's "CSV UTF-8") is not part of the header.
        Some(Ok(h)) if h.trim_start_matches('\u{feff}').trim_end().contains('\r') => {
            return Err(bad(1, CR_ONLY.into()))
        }
        Some(Ok(h))
            if h.trim_start_matches('\u{feff}')
                .trim_end()
                .starts_with(ESTIMATE_HEADER) => {}
        Some(Err(source)) => return Err(read_err(1, source)),
        _ => {
            return Err(EstimateReadError::Header {
                path: path.to_path_buf(),
            })
        }
    }
    for (i, line) in lines.enumerate() {
        let n = i as u64 + 2;
        let line = line.map_err(|e| read_err(n, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let mut f = line.split(',');
        let mut v = [0f64; 5];
        for (k, slot) in v.iter_mut().enumerate() {
            let s = f
                .next()
                .ok_or_else(|| bad(n, format!("expected at least 6 fields, got {k}")))?;
            *slot = s
                .trim()
                .parse()
                .map_err(|_| bad(n, format!("field {}: {s:?} is not a number", k + 1)))?;
        }
        let st = match f.next().map(str::trim) {
            Some("0") => false,
            Some("1") => true,
            other => return Err(bad(n, format!("stationary must be 0 or 1, got {other:?}"))),
        };
        if check == Check::Scorable {
            if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                return Err(bad(n, format!("{} is not finite", VALUE_COLUMNS[k])));
            }
            if v[0] < last_t {
                return Err(bad(
                    n,
                    format!("time goes backwards: t = {} after t = {last_t}", v[0]),
                ));
            }
            last_t = v[0];
        }
        rows.push(EstimateRow {
            t_s: v[0],
            height_m: v[1],
            velocity_mps: v[2],
            height_std_m: v[3],
            accel_bias_mps2: v[4],
            stationary: st,
        });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{Header, EST_STATIONARY};

    #[test]
    fn round_trip() {
        let e = HeightEstimate {
            header: Header {
                sensor_time_s: 12.345,
                ..Header::default()
            },
            height_m: 1.0 / 3.0,
            velocity_mps: -0.25,
            height_std_m: 0.05,
            accel_bias_mps2: 0.012,
            flags: EST_STATIONARY,
            ..HeightEstimate::default()
        };
        let mut w = EstimateWriter::new(Vec::new()).unwrap();
        w.write(&e).unwrap();
        let bytes = w.into_inner();
        let rows = read_estimates_from(&bytes[..], Path::new("e.csv")).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].height_m.to_bits(), (1.0f64 / 3.0).to_bits());
        assert!(rows[0].stationary);
    }

    /// Rows of values of every text length (1 to 24 bytes, NaN, both
    /// formatters) are the values' shortest forms joined by commas.
    #[test]
    fn rows_are_the_shortest_forms_joined() {
        // 1.2, 1.23, … and their negatives, plain and with exponents: texts of 3 to 24 bytes
        let digits = "2345678901234567";
        let mut values: Vec<f64> = (1..=digits.len())
            .flat_map(|k| {
                ["", "e-7", "e-300"]
                    .map(|e| format!("1.{}{e}", &digits[..k]).parse::<f64>().unwrap())
            })
            .flat_map(|v| [v, -v])
            .collect();
        values.extend([
            0.0,
            -0.0,
            1.0,
            -2.5,
            0.125,
            12.345,
            -0.0625,
            1e-5,
            -1.2345678901234567e-300,
            1.0 / 3.0,
            -2.0 / 3.0,
            123456.789,
            4.0452183179645834e-6,
            0.0004045218317964583,
            f64::NAN,
            f64::INFINITY,
            1e22,
            -1.7976931348623157e308,
            9.5,
            -99.25,
        ]);
        let mut r = ryu::Buffer::new();
        let mut text = |v: f64| {
            if v.is_finite() {
                r.format_finite(v).to_string()
            } else {
                "NaN".to_string()
            }
        };
        let mut w = EstimateWriter::new(Vec::new()).unwrap();
        let mut want = format!("{ESTIMATE_HEADER}\n");
        let mut lengths = std::collections::BTreeSet::new();
        for (k, &t) in values.iter().enumerate() {
            let f = |i: usize| values[(k + i) % values.len()];
            let e = HeightEstimate {
                header: Header {
                    sensor_time_s: t,
                    ..Header::default()
                },
                height_m: f(1),
                velocity_mps: f(2),
                height_std_m: f(3),
                accel_bias_mps2: f(4),
                flags: if k % 2 == 0 { EST_STATIONARY } else { 0 },
                ..HeightEstimate::default()
            };
            w.write(&e).unwrap();
            let cols: Vec<String> = [t, f(1), f(2), f(3), f(4)].map(&mut text).into();
            lengths.extend(cols.iter().map(String::len));
            want += &format!("{},{}\n", cols.join(","), if k % 2 == 0 { 1 } else { 0 });
        }
        assert_eq!(String::from_utf8(w.into_inner()).unwrap(), want);
        assert!((3..=24).all(|n| lengths.contains(&n)), "{lengths:?}");
    }

    #[test]
    fn bad_rows_name_the_line() {
        let text = format!("{ESTIMATE_HEADER}\n0,1,2,3,4,0\n0.1,x,2,3,4,0\n");
        let e = read_estimates_from(text.as_bytes(), Path::new("e.csv")).unwrap_err();
        assert!(e.to_string().starts_with("e.csv:3:"), "{e}");
        let e = read_estimates_from(&b"a,b\n"[..], Path::new("e.csv")).unwrap_err();
        assert!(matches!(e, EstimateReadError::Header { .. }));
    }

    #[test]
    fn a_byte_order_mark_is_read_past_and_cr_alone_is_named() {
        let body = "0,1,2,3,4,0\n0.1,1,2,3,4,0\n";
        let text = format!("\u{feff}{ESTIMATE_HEADER}\n{body}");
        let rows = read_estimates_from(text.as_bytes(), Path::new("e.csv")).unwrap();
        assert_eq!(rows.len(), 2);
        let text = format!("{ESTIMATE_HEADER}\n{body}").replace('\n', "\r");
        let e = read_estimates_from(text.as_bytes(), Path::new("e.csv")).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("e.csv:1: lines end in a carriage return"),
            "{e}"
        );
    }

    #[test]
    fn scoring_refuses_non_finite_values_and_time_going_back() {
        let read = |body: &str| {
            let text = format!("{ESTIMATE_HEADER}\n{body}");
            (
                read_estimates_from(text.as_bytes(), Path::new("e.csv")),
                read_scorable_estimates_from(text.as_bytes(), Path::new("e.csv")),
            )
        };
        // what the writer writes for a non-finite value reads back as NaN …
        let (plain, scored) = read("0,1,2,3,4,0\n0.1,NaN,2,3,4,0\n");
        assert!(plain.unwrap()[1].height_m.is_nan());
        // … and cannot be scored
        assert_eq!(
            scored.unwrap_err().to_string(),
            "e.csv:3: height_m is not finite"
        );
        for (body, want) in [
            ("inf,1,2,3,4,0\n", "e.csv:2: t is not finite"),
            ("0,1,2,NaN,4,1\n", "e.csv:2: height_std_m is not finite"),
            ("0,1,-inf,3,4,1\n", "e.csv:2: velocity_mps is not finite"),
            (
                "0,1,2,3,4,0\n\n0.5,1,2,3,4,0\n0.25,1,2,3,4,0\n",
                "e.csv:5: time goes backwards: t = 0.25 after t = 0.5",
            ),
        ] {
            let (plain, scored) = read(body);
            assert!(plain.is_ok(), "{body:?}");
            assert_eq!(scored.unwrap_err().to_string(), want, "{body:?}");
        }
        // equal times are in order
        let (_, scored) = read("0,1,2,3,4,0\n0,1,2,3,4,0\n0.1,1,2,3,4,0\n");
        assert_eq!(scored.unwrap().len(), 3);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(200_000))]

        /// The estimate file is byte for byte what it was with ryu alone.
        #[test]
        fn zmij_writes_what_ryu_writes_where_it_is_used(
            mantissa in 0u64..(1 << 52),
            exp in 1010u64..1076,
            neg in proptest::prelude::any::<bool>(),
        ) {
            let v = f64::from_bits((u64::from(neg) << 63) | (exp << 52) | mantissa);
            let mut r = ryu::Buffer::new();
            let mut z = zmij::Buffer::new();
            if plain_range(v) {
                proptest::prop_assert_eq!(z.format_finite(v), r.format_finite(v));
            }
        }
    }

    #[test]
    fn zmij_and_ryu_agree_at_the_edges_of_the_plain_range() {
        let mut r = ryu::Buffer::new();
        let mut z = zmij::Buffer::new();
        for v in [
            0.0,
            -0.0,
            1e-4,
            1.0001e-4,
            1.0,
            3.0,
            0.5,
            123456.0,
            1e15 - 1.0,
            999999999999999.9,
        ] {
            assert!(plain_range(v), "{v}");
            assert_eq!(z.format_finite(v), r.format_finite(v), "{v}");
        }
        assert!(!plain_range(1e15) && !plain_range(9.9e-5));
    }
}
