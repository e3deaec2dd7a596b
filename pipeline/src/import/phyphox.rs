//! Importer for phyphox exports: a folder with `Accelerometer.csv`,
//! `Gyroscope.csv`, optionally `Barometer.csv` (or `Pressure.csv`), and `meta/`.
//!
//! Each CSV has a header and columns time, x, y, z (barometer: time,
//! pressure). Columns are taken by position after the header is checked;
//! the separator (`,` `;` tab) is detected from the header and a decimal
//! comma is accepted when the separator is not a comma. Time is phyphox's
//! experiment time (s since start, pauses excluded).
//!
//! Conventions: phyphox reports the accelerometer *with* gravity in m/s² in
//! Android's sense on every platform (its iOS app multiplies CoreMotion's g
//! by −9.81), so a phone lying flat reads +9.81 on z — FORMAT.md's
//! convention, no sign change here. No orientation: imu rows leave the
//! quaternion empty and the projection stage's attitude filter estimates it.
//! Gyro is linearly interpolated onto the accelerometer's timeline
//! (non-causal). Pressure hPa → Pa.

use std::path::{Path, PathBuf};

use super::{
    baro_record, drop_non_finite, imu_record, number, rate_note, read_text, sort_by_time,
    ImportError, Imported, Skipped, Track,
};

/// Longest gyro gap interpolated across, s.
pub const MAX_GAP_S: f64 = 0.1;

pub fn import(input: &Path) -> Result<Imported, ImportError> {
    if !input.is_dir() {
        return Err(ImportError::Bad {
            path: input.to_path_buf(),
            at: "path".into(),
            what: "a phyphox import is a folder (the unzipped export) holding Accelerometer.csv, \
                   Gyroscope.csv and Barometer.csv"
                .into(),
        });
    }
    let mut skipped = Skipped::default();
    let mut notes = vec![format!("imported from phyphox export {}", input.display())];
    let acc_path = input.join("Accelerometer.csv");
    let gyr_path = input.join("Gyroscope.csv");
    let baro_path = ["Barometer.csv", "Pressure.csv"]
        .iter()
        .map(|n| input.join(n))
        .find(|p| p.is_file());

    let acc = read_csv::<3>(&acc_path, &mut skipped)?;
    let mut gyr = read_csv::<3>(&gyr_path, &mut skipped)?;
    let (baro, baro_scale) = match &baro_path {
        Some(p) => {
            let t = read_csv::<1>(p, &mut skipped)?;
            (t, pressure_scale(p)?)
        }
        None => {
            notes.push("no Barometer.csv: the recording has no baro rows".into());
            (Track::new(), 100.0)
        }
    };
    if acc.is_empty() {
        return Err(ImportError::Bad {
            path: acc_path,
            at: "line 2".into(),
            what: "no accelerometer samples".into(),
        });
    }
    if gyr.is_empty() {
        return Err(ImportError::Bad {
            path: gyr_path,
            at: "line 2".into(),
            what: "no gyroscope samples".into(),
        });
    }

    let mut records = Vec::with_capacity(acc.len() + baro.len());
    let mut imu_t = Vec::with_capacity(acc.len());
    let mut dropped = 0usize;
    for (k, &t) in acc.t.iter().enumerate() {
        match gyr.at(t, MAX_GAP_S) {
            Some(g) => {
                imu_t.push(t);
                records.push(imu_record(t, acc.v[k], g, None));
            }
            None => dropped += 1,
        }
    }
    for (k, &t) in baro.t.iter().enumerate() {
        records.push(baro_record(t, baro.v[k][0] * baro_scale, f64::NAN));
    }
    let baro_file = baro_path.as_deref().unwrap_or(&acc_path);
    drop_non_finite(&mut records, &mut skipped, &acc_path, baro_file);
    sort_by_time(&mut records);

    notes.extend(meta_notes(input));
    notes.push(
        "clock: phyphox experiment time (s, pauses excluded); gyro linearly interpolated onto the \
         accelerometer's timeline (non-causal)"
            .into(),
    );
    notes.push(
        "accelerometer: m/s² with gravity, Android sign (flat phone reads +9.81 on z); \
         no quaternion (attitude filter needed)"
            .into(),
    );
    notes.push(rate_note("Accelerometer", &acc.t));
    notes.push(rate_note("Gyroscope", &gyr.t));
    notes.push(rate_note("Barometer", &baro.t));
    if dropped > 0 {
        notes.push(format!(
            "dropped {dropped} accelerometer sample(s) outside the gyro's span or across a gyro gap"
        ));
    }
    skipped.report(&mut notes);
    // meta_notes reads both meta files: an output must not be one of them either
    let meta = input.join("meta");
    let mut files = vec![
        acc_path,
        gyr_path,
        meta.join("device.csv"),
        meta.join("time.csv"),
    ];
    files.extend(baro_path);
    Ok(Imported {
        records,
        notes,
        files,
    })
}

/// Column separator and whether numbers use a decimal comma.
fn detect_separator(header: &str) -> (char, bool) {
    let count = |c: char| header.chars().filter(|&x| x == c).count();
    let (tab, semi, comma) = (count('\t'), count(';'), count(','));
    if tab > 0 && tab >= semi && tab >= comma {
        ('\t', true)
    } else if semi > 0 && semi >= comma {
        (';', true)
    } else {
        (',', false)
    }
}

/// Reads a time + N-value CSV. Bad lines are skipped and reported.
fn read_csv<const N: usize>(path: &Path, skipped: &mut Skipped) -> Result<Track<N>, ImportError> {
    let text = read_text(path)?;
    let mut lines = text.lines().enumerate();
    let header = loop {
        match lines.next() {
            Some((_, l)) if l.trim().is_empty() => continue,
            Some((_, l)) => break l.trim_end_matches('\r'),
            None => {
                return Err(ImportError::Bad {
                    path: path.to_path_buf(),
                    at: "line 1".into(),
                    what: "empty file (expected a header line such as \"Time (s)\",…)".into(),
                })
            }
        }
    };
    let (sep, decimal_comma) = detect_separator(header);
    let names: Vec<String> = header
        .split(sep)
        .map(|s| s.trim().trim_matches('"').to_string())
        .collect();
    let first = names
        .first()
        .map(|s| s.to_ascii_lowercase())
        .unwrap_or_default();
    if names.len() < N + 1 || !(first.contains("time") || first == "ts" || first == "t") {
        return Err(ImportError::Bad {
            path: path.to_path_buf(),
            at: "line 1".into(),
            what: format!(
                "header {header:?} is not a phyphox header (time then {N} value column(s))"
            ),
        });
    }
    let (mut rows, mut row_lines) = (Vec::new(), Vec::new());
    for (i, raw) in lines {
        let line_no = i + 1;
        let line = raw.trim_end_matches('\r').trim();
        if line.is_empty() {
            continue;
        }
        let owned;
        let line = if decimal_comma && line.contains(',') {
            owned = line.replace(',', ".");
            owned.as_str()
        } else {
            line
        };
        let fields: Vec<&str> = line.split(sep).collect();
        if fields.len() != names.len() {
            skipped.add(
                path,
                line_no,
                format!(
                    "{} fields, expected {} as in the header",
                    fields.len(),
                    names.len()
                ),
            );
            continue;
        }
        let parsed = (|| -> Result<(f64, [f64; N]), String> {
            let t = number(fields[0], &names[0])?;
            let mut v = [0.0; N];
            for (k, o) in v.iter_mut().enumerate() {
                *o = number(fields[1 + k], &names[1 + k])?;
            }
            Ok((t, v))
        })();
        match parsed {
            Ok((t, v)) => {
                rows.push((t, v));
                row_lines.push(line_no);
            }
            Err(what) => skipped.add(path, line_no, what),
        }
    }
    let (track, left_out) = Track::from_rows(&rows);
    for i in left_out {
        let t = rows[i].0;
        skipped.add(path, row_lines[i], format!("time {t} does not advance"));
    }
    Ok(track)
}

/// Factor to Pa from the unit in the pressure column's header (hPa if none).
fn pressure_scale(path: &Path) -> Result<f64, ImportError> {
    let text = read_text(path)?;
    let header = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
    let h = header.to_ascii_lowercase();
    Ok(if h.contains("(kpa)") {
        1000.0
    } else if h.contains("(pa)") {
        1.0
    } else {
        100.0
    })
}

/// Device and start-time notes from `meta/` (missing meta is not an error).
fn meta_notes(input: &Path) -> Vec<String> {
    let mut notes = Vec::new();
    let cell = |s: &str| s.trim().trim_matches('"').to_string();
    let dev: PathBuf = input.join("meta").join("device.csv");
    if let Ok(text) = read_text(&dev) {
        let want = ["deviceModel", "deviceBrand", "deviceRelease", "version"];
        let kv: Vec<String> = text
            .lines()
            .filter_map(|l| l.split_once(','))
            .map(|(k, v)| (cell(k), cell(v)))
            .filter(|(k, _)| want.contains(&k.as_str()))
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        if !kv.is_empty() {
            notes.push(format!("phyphox meta/device.csv: {}", kv.join(", ")));
        }
    }
    let time = input.join("meta").join("time.csv");
    if let Ok(text) = read_text(&time) {
        let mut last_pause: Option<(f64, f64)> = None;
        for l in text.lines().skip(1) {
            let f: Vec<String> = l.split(',').map(cell).collect();
            if f.len() < 4 {
                continue;
            }
            let (Ok(exp), Ok(sys)) = (f[1].parse::<f64>(), f[2].parse::<f64>()) else {
                continue;
            };
            match f[0].as_str() {
                "START" => {
                    if let Some((pe, ps)) = last_pause.take() {
                        if (exp - pe).abs() < 1e-6 && sys - ps > 0.0 {
                            notes.push(format!(
                                "paused at experiment time {pe:.3} s for {:.2} s of wall-clock time: \
                                 t does not jump there, but the world moved on (a pressure step is possible)",
                                sys - ps
                            ));
                        }
                    } else if notes.iter().all(|n| !n.starts_with("started")) {
                        notes.push(format!("started {} (Unix {sys:.3} s at t = {exp} s)", f[3]));
                    }
                }
                "PAUSE" => last_pause = Some((exp, sys)),
                _ => {}
            }
        }
    }
    notes
}
