//! Importer for IPIN competition logfiles (GetSensorData Android app).
//!
//! Text, `;`-separated, `%` starts a comment. Used lines:
//! `ACCE;AppTs;SensorTs;ax;ay;az;acc` (m/s², with gravity),
//! `GYRO;AppTs;SensorTs;gx;gy;gz;acc` (rad/s),
//! `AHRS;AppTs;SensorTs;pitch;roll;yaw;x;y;z;acc` (Android rotation vector,
//! device → ENU; qw = sqrt(1 − x² − y² − z²)),
//! `PRES;AppTs;SensorTs;hPa;acc`, `POSI;AppTs;counter;lat;lon;floor;building`.
//! Every other tag is ignored; the accuracy fields are not read (the T53
//! file has `NaN` there).
//!
//! Clock: the sensor timestamps (`SensorTs`, the sensor's own clock, accurate
//! sample spacing) are moved onto the app clock (`AppTs`, the clock of the
//! POSI landmarks) by one constant offset: the smallest `AppTs − SensorTs` over
//! the ACCE lines (the app reads an event after it happened, so the smallest
//! difference is the least-delayed read). A line whose difference is more
//! than [`EARLY_S`] below its stream's lower decile claims a read before the
//! sample was taken: one of its two times is wrong, and it is skipped and
//! named rather than let set the clock of the whole stream. Streams whose
//! own smallest difference is further than 1 s from that one are on another
//! clock and get their own offset.
//!
//! IMU rows are emitted on the accelerometer timeline; gyro and rotation
//! vector are linearly interpolated (non-causal, offline) at each
//! accelerometer time. Accelerometer samples outside the gyro's span, or
//! across a gyro gap longer than [`MAX_GAP_S`], are dropped and counted.

use std::path::Path;

use super::{
    baro_record, drop_non_finite, imu_record, number, rate_note, read_text, sort_by_time,
    ImportError, Imported, Skipped, Track,
};
use crate::recording::{Landmark, Record};

/// Longest gap in the gyro / rotation-vector streams interpolated across, s.
pub const MAX_GAP_S: f64 = 0.25;

/// Largest floor number a POSI line may give, in either direction.
const MAX_FLOOR: f64 = 1000.0;

/// Separate-clock threshold for the per-stream offset, s.
const SAME_CLOCK_S: f64 = 1.0;

/// How far a line's `AppTs − SensorTs` may lie below its stream's lower
/// decile, s. The real logfiles' lowest tenth spans under 0.01 s (the app's
/// delay varies upwards only); a line further below cannot be a late read.
pub const EARLY_S: f64 = 0.1;

#[derive(Default)]
struct Stream<const N: usize> {
    /// (line, AppTs, SensorTs, values)
    rows: Vec<(usize, f64, f64, [f64; N])>,
}

impl<const N: usize> Stream<N> {
    fn min_offset(&self) -> Option<f64> {
        self.rows
            .iter()
            .map(|r| r.1 - r.2)
            .min_by(|a, b| a.total_cmp(b))
    }

    /// Skips and names the lines whose `AppTs − SensorTs` is more than
    /// [`EARLY_S`] below the stream's lower decile (of fewer than ten lines,
    /// the median: the majority), so that one wrong time costs its line and
    /// not the clock of every other. A difference far above is kept: a late
    /// read (the app stalled) is possible, and the time used is SensorTs,
    /// which [`Track::from_rows`] checks against its neighbours.
    fn skip_early(&mut self, tag: &str, input: &Path, skipped: &mut Skipped) {
        let n = self.rows.len();
        if n == 0 {
            return;
        }
        let mut d: Vec<f64> = self.rows.iter().map(|r| r.1 - r.2).collect();
        let k = if n >= 10 { n / 10 } else { (n - 1) / 2 };
        let reference = *d.select_nth_unstable_by(k, f64::total_cmp).1;
        self.rows.retain(|&(line, app, sensor, _)| {
            let below = reference - (app - sensor);
            if below <= EARLY_S {
                return true;
            }
            skipped.add(
                input,
                line,
                format!(
                    "{tag}: AppTimestamp {app} − SensorTimestamp {sensor} is {below:.3} s below \
                     the other lines' difference: one of the two times is wrong (the app cannot \
                     read a sample before it was taken)"
                ),
            );
            false
        });
    }
}

pub fn import(input: &Path) -> Result<Imported, ImportError> {
    import_text(&read_text(input)?, input)
}

/// Imports a logfile already read; `input` names it in messages.
pub fn import_text(text: &str, input: &Path) -> Result<Imported, ImportError> {
    let mut skipped = Skipped::default();
    let mut notes = vec![format!("imported from IPIN logfile {}", input.display())];
    let mut acce = Stream::<3>::default();
    let mut gyro = Stream::<3>::default();
    let mut ahrs = Stream::<4>::default();
    let mut pres = Stream::<1>::default();
    let mut posi: Vec<(usize, f64, i32)> = Vec::new();
    let mut data_lines = 0usize;

    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.trim_end_matches('\r').trim();
        if line.is_empty() {
            continue;
        }
        if let Some(c) = line.strip_prefix('%') {
            let c = c.trim();
            for key in ["Manufacturer:", "Model:", "Date of creation:", "Version"] {
                if c.starts_with(key) {
                    notes.push(format!(
                        "log header: {}",
                        c.split_whitespace().collect::<Vec<_>>().join(" ")
                    ));
                }
            }
            continue;
        }
        data_lines += 1;
        let mut fields: Vec<&str> = line.split(';').collect();
        // A trailing `;` (seen in the header's POSI description) adds one empty field.
        if fields.len() > 1 && fields.last().is_some_and(|f| f.trim().is_empty()) {
            fields.pop();
        }
        let tag = fields[0].trim();
        let expected = match tag {
            "ACCE" | "GYRO" => 7,
            "AHRS" => 10,
            "PRES" => 5,
            "POSI" => 7,
            _ => continue,
        };
        if fields.len() != expected {
            skipped.add(
                input,
                line_no,
                format!(
                    "{tag} line has {} fields, expected {expected}",
                    fields.len()
                ),
            );
            continue;
        }
        let parsed = parse_line(tag, &fields);
        match parsed {
            Err(what) => skipped.add(input, line_no, format!("{tag}: {what}")),
            Ok(Parsed::Vec3(app, sensor, v)) => {
                let s = if tag == "ACCE" { &mut acce } else { &mut gyro };
                s.rows.push((line_no, app, sensor, v));
            }
            Ok(Parsed::Quat(app, sensor, q)) => ahrs.rows.push((line_no, app, sensor, q)),
            Ok(Parsed::Pres(app, sensor, hpa)) => pres.rows.push((line_no, app, sensor, [hpa])),
            Ok(Parsed::Posi(app, floor)) => posi.push((line_no, app, floor)),
        }
    }

    if data_lines == 0 {
        return Err(ImportError::Bad {
            path: input.to_path_buf(),
            at: format!("line {}", text.lines().count()),
            what: "no data lines (empty file or only % comments)".into(),
        });
    }
    acce.skip_early("ACCE", input, &mut skipped);
    gyro.skip_early("GYRO", input, &mut skipped);
    ahrs.skip_early("AHRS", input, &mut skipped);
    pres.skip_early("PRES", input, &mut skipped);
    let Some(acce_offset) = acce.min_offset() else {
        return Err(ImportError::Bad {
            path: input.to_path_buf(),
            at: "ACCE".into(),
            what: format!(
                "no usable ACCE line (an IPIN logfile has one per accelerometer sample){}",
                first_problem(&skipped)
            ),
        });
    };
    if gyro.rows.is_empty() {
        return Err(ImportError::Bad {
            path: input.to_path_buf(),
            at: "GYRO".into(),
            what: format!("no usable GYRO line{}", first_problem(&skipped)),
        });
    }
    notes.push(format!(
        "clock: t = SensorTimestamp {acce_offset:+.4} s (the app clock of POSI); IMU rows on the \
         accelerometer's timeline, gyro and rotation vector linearly interpolated onto it \
         (non-causal), max gap {MAX_GAP_S} s"
    ));

    let offset_for = |name: &str, s: Option<f64>, notes: &mut Vec<String>| -> f64 {
        match s {
            Some(o) if (o - acce_offset).abs() > SAME_CLOCK_S => {
                notes.push(format!(
                    "{name}: SensorTimestamp on another clock than ACCE; own offset {o:.4} s"
                ));
                o
            }
            _ => acce_offset,
        }
    };
    let gyro_off = offset_for("GYRO", gyro.min_offset(), &mut notes);
    let ahrs_off = offset_for("AHRS", ahrs.min_offset(), &mut notes);
    let pres_off = offset_for("PRES", pres.min_offset(), &mut notes);

    fn track<const N: usize>(
        s: &Stream<N>,
        off: f64,
        tag: &str,
        input: &Path,
        skipped: &mut Skipped,
    ) -> Track<N> {
        let rows: Vec<_> = s.rows.iter().map(|r| (r.2 + off, r.3)).collect();
        let (t, left_out) = Track::from_rows(&rows);
        for i in left_out {
            let (line, _, sensor, _) = s.rows[i];
            skipped.add(
                input,
                line,
                format!("{tag}: SensorTimestamp {sensor} does not advance"),
            );
        }
        t
    }
    let acc_t = track(&acce, acce_offset, "ACCE", input, &mut skipped);
    let mut gyr_t = track(&gyro, gyro_off, "GYRO", input, &mut skipped);
    let mut ahrs_t = track(&ahrs, ahrs_off, "AHRS", input, &mut skipped);
    let pres_t = track(&pres, pres_off, "PRES", input, &mut skipped);

    let mut records = Vec::with_capacity(acc_t.len() + pres_t.len() + posi.len());
    let (mut no_gyro, mut no_ahrs) = (0usize, 0usize);
    let mut imu_t = Vec::with_capacity(acc_t.len());
    for (k, &t) in acc_t.t.iter().enumerate() {
        let Some(g) = gyr_t.at(t, MAX_GAP_S) else {
            no_gyro += 1;
            continue;
        };
        let q = if ahrs_t.is_empty() {
            None
        } else {
            match ahrs_t.quat_at(t, MAX_GAP_S) {
                Some(q) => Some(q),
                None => {
                    no_ahrs += 1;
                    continue;
                }
            }
        };
        imu_t.push(t);
        records.push(imu_record(t, acc_t.v[k], g, q));
    }
    if imu_t.is_empty() {
        return Err(ImportError::Bad {
            path: input.to_path_buf(),
            at: "ACCE".into(),
            what:
                "no accelerometer sample falls inside the gyro's (and rotation vector's) time span"
                    .into(),
        });
    }
    for (k, &t) in pres_t.t.iter().enumerate() {
        // hPa (mbar) → Pa
        records.push(baro_record(t, pres_t.v[k][0] * 100.0, f64::NAN));
    }
    let landmarks = posi.len();
    for &(_, t, floor) in &posi {
        records.push(Record::Landmark(Landmark { t_s: t, floor }));
    }
    drop_non_finite(&mut records, &mut skipped, input, input);
    sort_by_time(&mut records);

    notes.push(rate_note("ACCE", &acc_t.t));
    notes.push(rate_note("GYRO", &gyr_t.t));
    notes.push(rate_note("AHRS", &ahrs_t.t));
    notes.push(rate_note("PRES", &pres_t.t));
    notes.push(rate_note("imu rows", &imu_t));
    if ahrs_t.is_empty() {
        notes.push("no AHRS lines: imu rows carry no quaternion (attitude filter needed)".into());
    } else {
        notes.push(
            "quaternion: Android rotation vector, device → ENU, qw = sqrt(1 − x² − y² − z²)".into(),
        );
    }
    notes.push(format!(
        "landmarks: {landmarks} POSI lines kept as landmark rows"
    ));
    if no_gyro > 0 {
        notes.push(format!(
            "dropped {no_gyro} accelerometer sample(s) outside the gyro's span or across a gyro gap"
        ));
    }
    if no_ahrs > 0 {
        notes.push(format!(
            "dropped {no_ahrs} accelerometer sample(s) outside the rotation vector's span or across an AHRS gap"
        ));
    }
    skipped.report(&mut notes);
    Ok(Imported {
        records,
        notes,
        files: vec![input.to_path_buf()],
    })
}

fn first_problem(s: &Skipped) -> String {
    match s.listed.first() {
        Some(p) => format!("; {} malformed line(s), first: {p}", s.count),
        None => String::new(),
    }
}

enum Parsed {
    Vec3(f64, f64, [f64; 3]),
    Quat(f64, f64, [f64; 4]),
    Pres(f64, f64, f64),
    Posi(f64, i32),
}

fn parse_line(tag: &str, f: &[&str]) -> Result<Parsed, String> {
    let app = number(f[1], "AppTimestamp")?;
    if tag == "POSI" {
        let floor = number(f[5], "floor")?;
        if floor.fract() != 0.0 {
            return Err(format!("floor {floor} is not an integer floor number"));
        }
        if floor.abs() > MAX_FLOOR {
            return Err(format!(
                "floor {floor} is out of range (a floor number is within ±{MAX_FLOOR})"
            ));
        }
        return Ok(Parsed::Posi(app, floor as i32));
    }
    let sensor = number(f[2], "SensorTimestamp")?;
    match tag {
        "ACCE" | "GYRO" => Ok(Parsed::Vec3(
            app,
            sensor,
            [number(f[3], "x")?, number(f[4], "y")?, number(f[5], "z")?],
        )),
        "AHRS" => {
            let (x, y, z) = (
                number(f[6], "rotvec x")?,
                number(f[7], "rotvec y")?,
                number(f[8], "rotvec z")?,
            );
            let w2 = 1.0 - x * x - y * y - z * z;
            // Printed with 8 decimals: |v|² may exceed 1 by rounding only.
            if w2 < -1e-4 {
                return Err(format!(
                    "rotation vector ({x}, {y}, {z}) is longer than 1: not a unit quaternion"
                ));
            }
            let w = w2.max(0.0).sqrt();
            let n = (w * w + x * x + y * y + z * z).sqrt();
            Ok(Parsed::Quat(app, sensor, [w / n, x / n, y / n, z / n]))
        }
        _ => {
            let hpa = number(f[3], "pressure")?;
            // in Pa, as it is written
            if !(hpa * 100.0).is_finite() {
                return Err(format!(
                    "pressure {} hPa is not finite in Pa",
                    f[3].trim().chars().take(40).collect::<String>()
                ));
            }
            Ok(Parsed::Pres(app, sensor, hpa))
        }
    }
}
