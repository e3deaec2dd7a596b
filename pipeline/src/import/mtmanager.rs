//! Importer for Xsens MT Manager text exports (`--from mtmanager`,
//! SENSORS.md section 2): `//` comment lines (update rate, coordinate
//! system), one header row containing `PacketCounter`, then one row per
//! sample. The delimiter is detected from the header (TAB by default);
//! columns are found by name; empty fields and `NaN` are missing values.
//!
//! Rows with acceleration and rate of turn become IMU records (with the
//! quaternion, else the rotation matrix, else Euler angles as orientation);
//! rows with `Pressure` become barometer records. Time is SampleTimeFine
//! (10 kHz ticks, unwrapped), else PacketCounter / update rate. Of the IMU
//! and of the barometer records the most rows whose times increase are
//! kept; a row left out is named (`does not advance`).

use std::path::Path;

use super::{ImportError, Imported};
use crate::recording::Record;
use crate::wire::{BaroSample, Header, ImuSample, BARO_MOBILE};
use crate::xsens::convert::{SampleClock, Tick, TickWrap, TICKS_PER_S};
use crate::xsens::mtdata2::{euler_deg_to_matrix, matrix_to_quat, CoordFrame};

const MAX_LINE_NOTES: usize = 20;

/// What one data row gave; `None` when the row has no timestamp.
type RowRecords = (Option<ImuSample>, Option<BaroSample>);

fn bad(path: &Path, line: usize, what: impl Into<String>) -> ImportError {
    ImportError::Bad {
        path: path.to_path_buf(),
        at: format!("line {line}"),
        what: what.into(),
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Delim {
    Char(char),
    Whitespace,
}

fn split(line: &str, d: Delim) -> Vec<&str> {
    match d {
        Delim::Char(c) => line.split(c).map(str::trim).collect(),
        Delim::Whitespace => line.split_whitespace().collect(),
    }
}

/// Column indices by name.
struct Columns {
    counter: usize,
    fine: Option<usize>,
    acc: Option<[usize; 3]>,
    gyr: Option<[usize; 3]>,
    quat: Option<[usize; 4]>,
    /// Row-major: `Mat[r][c]` at index 3(r−1)+(c−1).
    mat: Option<[usize; 9]>,
    euler: Option<[usize; 3]>,
    pressure: Option<usize>,
    temperature: Option<usize>,
}

impl Columns {
    fn find(names: &[&str]) -> Option<Self> {
        let col = |n: &str| names.iter().position(|c| *c == n);
        let cols = |ns: &[&str]| -> Option<Vec<usize>> { ns.iter().map(|n| col(n)).collect() };
        let three = |ns: [&str; 3]| cols(&ns).map(|v| [v[0], v[1], v[2]]);
        let mut mat = [0usize; 9];
        let mut have_mat = true;
        for r in 1..=3 {
            for c in 1..=3 {
                match col(&format!("Mat[{r}][{c}]")) {
                    Some(i) => mat[3 * (r - 1) + (c - 1)] = i,
                    None => have_mat = false,
                }
            }
        }
        Some(Self {
            counter: col("PacketCounter")?,
            fine: col("SampleTimeFine"),
            acc: three(["Acc_X", "Acc_Y", "Acc_Z"]),
            gyr: three(["Gyr_X", "Gyr_Y", "Gyr_Z"]),
            quat: cols(&["Quat_q0", "Quat_q1", "Quat_q2", "Quat_q3"])
                .map(|v| [v[0], v[1], v[2], v[3]]),
            mat: have_mat.then_some(mat),
            euler: three(["Roll", "Pitch", "Yaw"])
                .or_else(|| three(["Euler_X", "Euler_Y", "Euler_Z"])),
            pressure: col("Pressure"),
            temperature: col("Temperature"),
        })
    }
}

/// A field: `Ok(None)` when empty or NaN.
fn field(fields: &[&str], i: usize, name: &str) -> Result<Option<f64>, String> {
    let Some(t) = fields.get(i).map(|s| s.trim()) else {
        return Ok(None);
    };
    if t.is_empty() || t.eq_ignore_ascii_case("nan") {
        return Ok(None);
    }
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(Some(v)),
        Ok(_) => Err(format!("non-finite {name} {t:?}")),
        Err(_) => Err(format!(
            "{name}: {:?} is not a number",
            t.chars().take(40).collect::<String>()
        )),
    }
}

fn fields_n<const N: usize>(
    fields: &[&str],
    idx: Option<[usize; N]>,
    names: &[String],
) -> Result<Option<[f64; N]>, String> {
    let Some(idx) = idx else { return Ok(None) };
    let mut out = [0.0; N];
    for (k, i) in idx.iter().enumerate() {
        match field(fields, *i, &names[*i])? {
            Some(v) => out[k] = v,
            None => return Ok(None),
        }
    }
    Ok(Some(out))
}

/// Pressure unit of the export, from the first value (the unit is not printed).
fn pressure_scale(v: f64) -> Option<(f64, &'static str)> {
    match v {
        v if (20_000.0..=200_000.0).contains(&v) => Some((1.0, "Pa")),
        v if (200.0..=2000.0).contains(&v) => Some((100.0, "hPa")),
        v if (20.0..=200.0).contains(&v) => Some((1000.0, "kPa")),
        _ => None,
    }
}

/// A binary file, not a text export with a bad byte: NUL or control bytes
/// (other than tab, line feed, carriage return, form feed) are more than
/// 1/64 of its first KiB. An .mtb log (Xbus frames) has 4–25 % there.
fn looks_binary(bytes: &[u8]) -> bool {
    let head = &bytes[..bytes.len().min(1024)];
    let control = head
        .iter()
        .filter(|&&b| (b < 0x20 && !matches!(b, b'\t' | b'\n' | b'\r' | 0x0c)) || b == 0x7f)
        .count();
    control * 64 > head.len()
}

pub fn import(input: &Path) -> Result<Imported, ImportError> {
    let bytes = std::fs::read(input).map_err(|source| ImportError::Io {
        path: input.to_path_buf(),
        source,
    })?;
    import_bytes(&bytes, input)
}

/// Imports an export already read; `input` names it in messages.
pub fn import_bytes(bytes: &[u8], input: &Path) -> Result<Imported, ImportError> {
    let text = match std::str::from_utf8(bytes) {
        Ok(t) => std::borrow::Cow::Borrowed(t),
        Err(e) if looks_binary(bytes) => {
            let line = bytes[..e.valid_up_to()]
                .iter()
                .filter(|b| **b == b'\n')
                .count()
                + 1;
            return Err(bad(
                input,
                line,
                "not UTF-8 text (is this an .mtb binary log?)",
            ));
        }
        // A text file with a stray byte (a Latin-1 `// Operator: Müller`, a
        // flipped bit): it becomes U+FFFD and only its row fails, as with
        // `read_text`.
        Err(_) => String::from_utf8_lossy(bytes),
    };
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);

    let mut rate_hz: Option<f64> = None;
    let mut frame = CoordFrame::Enu;
    let mut header: Option<(usize, Delim, Vec<String>)> = None;
    let mut lines = text.lines().enumerate();
    for (i, raw) in lines.by_ref() {
        let line = raw.trim_end_matches('\r');
        if let Some(c) = line.strip_prefix("//") {
            let c = c.trim();
            if let Some(r) = c.strip_prefix("Update Rate:") {
                let r = r.trim().trim_end_matches("Hz").trim();
                rate_hz = r.parse::<f64>().ok().filter(|v| *v > 0.0 && v.is_finite());
            } else if let Some(cs) = c.strip_prefix("Coordinate system:") {
                frame = match cs.trim() {
                    "ENU" => CoordFrame::Enu,
                    "NED" => CoordFrame::Ned,
                    "NWU" => CoordFrame::Nwu,
                    other => {
                        return Err(bad(
                            input,
                            i + 1,
                            format!("unknown coordinate system {other:?}"),
                        ))
                    }
                };
            }
            continue;
        }
        if !line.contains("PacketCounter") {
            continue;
        }
        let d = [
            Delim::Char('\t'),
            Delim::Char(','),
            Delim::Char(';'),
            Delim::Char('|'),
            Delim::Whitespace,
        ]
        .into_iter()
        .find(|d| split(line, *d).contains(&"PacketCounter"))
        .ok_or_else(|| bad(input, i + 1, "cannot tell the delimiter of the header row"))?;
        let names = split(line, d)
            .into_iter()
            .map(|s| s.trim_matches('"').to_string())
            .collect();
        header = Some((i + 1, d, names));
        break;
    }
    let Some((header_line, delim, names)) = header else {
        return Err(bad(
            input,
            text.lines().count().max(1),
            "no header row containing PacketCounter: not an MT Manager export",
        ));
    };
    let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let Some(cols) = Columns::find(&name_refs) else {
        return Err(bad(
            input,
            header_line,
            "header has no PacketCounter column",
        ));
    };
    if cols.fine.is_none() && rate_hz.is_none() {
        return Err(bad(
            input,
            header_line,
            "no SampleTimeFine column and no `// Update Rate:` line: cannot time the samples",
        ));
    }
    let imu_possible = cols.acc.is_some() && cols.gyr.is_some();
    if !imu_possible && cols.pressure.is_none() {
        let mut missing = Vec::new();
        if cols.acc.is_none() {
            missing.push("Acc_X/Y/Z");
        }
        if cols.gyr.is_none() {
            missing.push("Gyr_X/Y/Z");
        }
        return Err(bad(
            input,
            header_line,
            format!(
                "no {} columns for IMU rows and no Pressure column: nothing to import",
                missing.join(" and ")
            ),
        ));
    }

    let mut clock = SampleClock::new(TickWrap::Day);
    let mut counter_base = 0u64;
    let mut last_counter: Option<u64> = None;
    let mut p_scale: Option<(f64, &'static str)> = None;
    let mut records = Vec::new();
    // the line of each record, to name the ones whose time does not advance
    let mut record_lines = Vec::new();
    let mut line_notes = Vec::new();
    let mut bad_rows = 0usize;
    let mut first_bad: Option<(usize, String)> = None;
    let mut rows = 0usize;
    let mut untimed = 0usize;
    let mut first_untimed: Option<usize> = None;
    let mut incomplete = 0usize;
    let mut first_incomplete: Option<(usize, usize)> = None;
    let (mut by_fine, mut by_counter) = (0usize, 0usize);
    let mut note = |line: usize, what: String, line_notes: &mut Vec<String>| {
        bad_rows += 1;
        if first_bad.is_none() {
            first_bad = Some((line, what.clone()));
        }
        if line_notes.len() < MAX_LINE_NOTES {
            line_notes.push(format!("line {line}: {what} (row skipped)"));
        }
    };
    for (i, raw) in lines {
        let n = i + 1;
        let line = raw.trim_end_matches('\r');
        // A line of delimiters only (`\t\t\t`) is a row with every field
        // empty: counted as one without a time, not passed over.
        let only_delims = matches!(delim, Delim::Char(c) if line.contains(c));
        if (line.trim().is_empty() && !only_delims) || line.starts_with("//") {
            continue;
        }
        rows += 1;
        let f = split(line, delim);
        if f.len() > names.len() {
            note(
                n,
                format!("{} fields, the header has {}", f.len(), names.len()),
                &mut line_notes,
            );
            continue;
        }
        let row = (|| -> Result<Option<RowRecords>, String> {
            let t_s = match cols
                .fine
                .map(|c| field(&f, c, "SampleTimeFine"))
                .transpose()?
                .flatten()
            {
                Some(tick) if tick >= 0.0 && tick <= u32::MAX as f64 && tick.fract() == 0.0 => {
                    // PacketCounter, if it reads as one, tells how far the
                    // time may have moved since the row before (16-bit on
                    // the device: an export's wider count is cut to it)
                    let counter = field(&f, cols.counter, "PacketCounter")
                        .ok()
                        .flatten()
                        .filter(|c| *c >= 0.0 && c.fract() == 0.0 && *c <= u32::MAX as f64)
                        .map(|c| c as u64 as u16);
                    let t = match clock.time(tick as u32, counter) {
                        Tick::At(t) | Tick::Jumped(t) => t,
                        Tick::Wild => {
                            return Err(format!(
                                "SampleTimeFine {tick} does not follow the rows before it"
                            ))
                        }
                    };
                    by_fine += 1;
                    t as f64 / TICKS_PER_S
                }
                Some(tick) => return Err(format!("SampleTimeFine {tick} is not a tick count")),
                None => {
                    let (Some(rate), Some(c)) =
                        (rate_hz, field(&f, cols.counter, "PacketCounter")?)
                    else {
                        return Ok(None);
                    };
                    if c < 0.0 || c.fract() != 0.0 || c > u32::MAX as f64 {
                        return Err(format!("PacketCounter {c} is not a counter"));
                    }
                    let c = c as u64;
                    if let Some(l) = last_counter {
                        // The counter is 16-bit on the device and wraps.
                        if c < l && l - c > 1 << 15 {
                            counter_base += 1 << 16;
                        }
                    }
                    last_counter = Some(c);
                    by_counter += 1;
                    (counter_base + c) as f64 / rate
                }
            };
            let header = Header {
                sensor_time_s: t_s,
                ..Default::default()
            };
            let acc = fields_n(&f, cols.acc, &names)?;
            let gyr = fields_n(&f, cols.gyr, &names)?;
            let q = match fields_n(&f, cols.quat, &names)? {
                Some(q) => Some(q),
                None => match fields_n(&f, cols.mat, &names)? {
                    Some(m) => Some(matrix_to_quat(m)),
                    None => fields_n(&f, cols.euler, &names)?
                        .map(|e| matrix_to_quat(euler_deg_to_matrix(e))),
                },
            }
            .map(|q| {
                let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                frame.quat_to_enu(q.map(|v| v / n))
            })
            .filter(|q| q.iter().all(|v| v.is_finite()));
            let imu = match (acc, gyr) {
                (Some(a), Some(g)) => Some(ImuSample {
                    header,
                    accel_mps2: a,
                    gyro_rps: g,
                    orientation_wxyz: q.unwrap_or([1.0, 0.0, 0.0, 0.0]),
                    has_orientation: q.is_some() as u32,
                    _reserved: 0,
                }),
                _ => None,
            };
            let baro = match cols
                .pressure
                .map(|c| field(&f, c, "Pressure"))
                .transpose()?
                .flatten()
            {
                Some(p) => {
                    let (scale, _) = match p_scale {
                        Some(s) => s,
                        None => {
                            let s = pressure_scale(p).ok_or_else(|| {
                                format!("Pressure {p} is not a pressure in Pa, hPa or kPa")
                            })?;
                            p_scale = Some(s);
                            s
                        }
                    };
                    let temperature_c = cols
                        .temperature
                        .map(|c| field(&f, c, "Temperature"))
                        .transpose()?
                        .flatten()
                        .unwrap_or(f64::NAN);
                    Some(BaroSample {
                        header,
                        pressure_pa: p * scale,
                        temperature_c,
                        source: BARO_MOBILE,
                        _reserved: 0,
                    })
                }
                None => None,
            };
            // a finite reading scaled past f64's range: recording v1 cannot write it
            let records = [imu.map(Record::Imu), baro.map(Record::Baro)];
            if let Some(f) = records.iter().flatten().find_map(Record::non_finite_field) {
                return Err(format!("field {f} is not finite"));
            }
            Ok(Some((imu, baro)))
        })();
        match row {
            Ok(Some((None, None))) => {
                incomplete += 1;
                first_incomplete.get_or_insert((n, f.len()));
            }
            Ok(Some((imu, baro))) => {
                for r in [imu.map(Record::Imu), baro.map(Record::Baro)]
                    .into_iter()
                    .flatten()
                {
                    records.push(r);
                    record_lines.push(n);
                }
            }
            Ok(None) => {
                untimed += 1;
                first_untimed.get_or_insert(n);
            }
            Err(e) => note(n, e, &mut line_notes),
        }
    }
    // Of each stream the most rows whose times increase are kept, as in the
    // other importers: one wrong SampleTimeFine costs its row, instead of the
    // sample being moved to the time it claims. The streams are apart
    // because a baro-only row may carry a time before the IMU row above it
    // (SENSORS.md 1.7).
    let mut keep = vec![false; records.len()];
    for want_imu in [true, false] {
        let idx: Vec<usize> = (0..records.len())
            .filter(|&k| matches!(records[k], Record::Imu(_)) == want_imu)
            .collect();
        let t: Vec<f64> = idx.iter().map(|&k| records[k].t_s()).collect();
        for (&k, kept) in idx.iter().zip(super::longest_increasing(&t)) {
            keep[k] = kept;
        }
    }
    let mut k = 0;
    while k < records.len() {
        let (line, first) = (record_lines[k], k);
        let (mut imu_out, mut baro_out, t) = (false, false, records[k].t_s());
        while k < records.len() && record_lines[k] == line {
            if !keep[k] {
                match records[k] {
                    Record::Imu(_) => imu_out = true,
                    _ => baro_out = true,
                }
            }
            k += 1;
        }
        let (out, kept) = match (imu_out, baro_out) {
            (false, false) => continue,
            (true, false) => ("IMU", "barometer"),
            (false, true) => ("barometer", "IMU"),
            (true, true) => {
                note(
                    line,
                    format!("time {t} s does not advance"),
                    &mut line_notes,
                );
                continue;
            }
        };
        if k - first == 1 {
            note(
                line,
                format!("time {t} s does not advance"),
                &mut line_notes,
            );
        } else if line_notes.len() < MAX_LINE_NOTES {
            // half a row: not counted as a bad row
            line_notes.push(format!(
                "line {line}: time {t} s does not advance for the {out} sample (its {kept} sample is used)"
            ));
        }
    }
    let mut keep = keep.into_iter();
    records.retain(|_| keep.next().unwrap_or(false));
    if records.is_empty() {
        // why no row gave a record: no time (an empty SampleTimeFine, and no
        // rate to time PacketCounter by), or nothing to record
        let why_untimed = if rate_hz.is_none() {
            "SampleTimeFine is empty, and without a `// Update Rate:` line PacketCounter cannot time a row"
        } else {
            "neither SampleTimeFine nor PacketCounter has a value"
        };
        return Err(match (first_bad, first_untimed) {
            (Some((line, what)), _) => bad(input, line, what),
            (None, Some(line)) if incomplete == 0 => bad(
                input,
                line,
                format!("{rows} data rows, none with a time: {why_untimed}"),
            ),
            (None, Some(line)) => bad(
                input,
                line,
                format!(
                    "{rows} data rows: {untimed} without a time ({why_untimed}), \
                     {incomplete} without a complete Acc/Gyr set or a Pressure value"
                ),
            ),
            (None, None) => bad(
                input,
                header_line,
                format!("{rows} data rows, none with a complete Acc/Gyr set or a Pressure value"),
            ),
        });
    }
    records.sort_by(|a, b| a.t_s().total_cmp(&b.t_s()));
    let imu = records
        .iter()
        .filter(|r| matches!(r, Record::Imu(_)))
        .count();
    let mut notes = vec![
        format!("imported from Xsens MT Manager export {}", input.display()),
        format!(
            "{rows} data rows: {imu} IMU and {} barometer records; {bad_rows} rows skipped as bad; \
             time from SampleTimeFine on {by_fine} rows, from PacketCounter at {} Hz on {by_counter}",
            records.len() - imu,
            rate_hz.unwrap_or(0.0)
        ),
    ];
    if let Some((_, unit)) = p_scale {
        notes.push(format!("Pressure read as {unit}"));
    }
    if frame != CoordFrame::Enu {
        notes.push(format!("orientation converted from {frame:?} to ENU"));
    }
    if incomplete > 0 {
        let (line, got) = first_incomplete.unwrap_or_default();
        let short = if got < names.len() {
            format!(", which has {got} of the header's {} fields", names.len())
        } else {
            String::new()
        };
        notes.push(format!(
            "{incomplete} rows with neither a complete Acc/Gyr set nor a Pressure value were not used \
             (first: line {line}{short})"
        ));
    }
    if untimed > 0 {
        notes.push(format!("{untimed} rows without a timestamp were not used"));
    }
    if !imu_possible {
        notes.push("no Acc and Gyr columns: no IMU records".into());
    }
    notes.extend(line_notes);
    if bad_rows > MAX_LINE_NOTES {
        notes.push(format!("… and {} more bad rows", bad_rows - MAX_LINE_NOTES));
    }
    Ok(Imported {
        records,
        notes,
        files: vec![input.to_path_buf()],
    })
}
