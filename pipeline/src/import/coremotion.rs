//! Importer for CoreMotion episode logs (`data/coremotion-iphone/`).
//!
//! An episode is four files sharing a prefix: `<prefix>_accel.csv`
//! (t_unix_s, ax_g, ay_g, az_g), `<prefix>_gyro.csv` (t, rad/s),
//! `<prefix>_attitude.csv` (t, qw, qx, qy, qz, rotation rate) and
//! `<prefix>_baro.csv` (t, pressure_kPa, relativeAltitude_m); the folder's
//! `episodes.csv` gives each episode's label, labelled window and description.
//! `input` is the prefix (`…/stairway_workout`) or any one of the four files.
//!
//! Conventions (checked on the real files, see tests/import_coremotion.rs):
//! * accelerometer in g, CoreMotion's sign (−1 on z lying flat): multiplied by
//!   −9.80665 to get FORMAT.md's specific force (+9.81 on z lying flat);
//! * the attitude quaternion rotates device vectors into CoreMotion's
//!   reference frame (z vertical up, x arbitrary — not ENU, but only the tilt
//!   is used, a heading offset is harmless): R(q)·f has +g on z at rest;
//! * pressure kPa → Pa;
//! * t stays Unix time, the clock of `episodes.csv`.
//!
//! Gyro and quaternion are linearly interpolated onto the accelerometer's
//! timeline (non-causal; nlerp for the quaternion).
//!
//! Apple's CMAltimeter `relativeAltitude_m` is not truth (it is a commercial
//! estimator's output): it is kept as notes of the form
//! `cmaltimeter,<t>,<relative_altitude_m>` — in a written recording these are
//! comment lines `# cmaltimeter,t,relative_altitude_m`, which the recording
//! reader ignores and a benchmark can grep — and through [`altimeter`].

use std::path::{Path, PathBuf};

use super::{
    baro_record, drop_non_finite, imu_record, number, rate_note, read_text, sort_by_time,
    ImportError, Imported, Skipped, Track, STANDARD_GRAVITY,
};

/// Longest gap interpolated across at 10 Hz, s.
pub const MAX_GAP_S: f64 = 0.3;

/// The prefix of the note lines carrying Apple's relative altitude.
pub const ALTIMETER_NOTE: &str = "cmaltimeter,";

const SUFFIXES: [&str; 4] = ["_accel.csv", "_gyro.csv", "_attitude.csv", "_baro.csv"];

/// One row of `episodes.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub name: String,
    pub start_unix_s: f64,
    pub end_unix_s: f64,
    pub description: String,
}

/// The episode prefix `input` names (the prefix itself or one of its files).
pub fn episode_prefix(input: &Path) -> Result<PathBuf, ImportError> {
    let s = input.to_string_lossy();
    for suf in SUFFIXES {
        if let Some(p) = s.strip_suffix(suf) {
            return Ok(PathBuf::from(p));
        }
    }
    if input.is_dir() {
        let names = episodes(&input.join("episodes.csv"))
            .map(|e| e.into_iter().map(|e| e.name).collect::<Vec<_>>().join(", "))
            .unwrap_or_else(|_| "(no episodes.csv there)".into());
        return Err(ImportError::Bad {
            path: input.to_path_buf(),
            at: "path".into(),
            what: format!(
                "is a folder: name one episode, as FOLDER/EPISODE or with --episode EPISODE; \
                 episodes: {names}"
            ),
        });
    }
    let accel = PathBuf::from(format!("{s}_accel.csv"));
    if !accel.is_file() {
        return Err(ImportError::Bad {
            path: input.to_path_buf(),
            at: "path".into(),
            what: format!(
                "not a CoreMotion episode: {} does not exist",
                accel.display()
            ),
        });
    }
    Ok(input.to_path_buf())
}

/// Imports the episode `name` of `folder`.
pub fn import_episode(folder: &Path, name: &str) -> Result<Imported, ImportError> {
    import(&folder.join(name))
}

pub fn import(input: &Path) -> Result<Imported, ImportError> {
    let prefix = episode_prefix(input)?;
    let file = |suf: &str| PathBuf::from(format!("{}{suf}", prefix.display()));
    let mut skipped = Skipped::default();
    let mut notes = vec![format!(
        "imported from CoreMotion episode {}_{{accel,gyro,attitude,baro}}.csv",
        prefix.display()
    )];
    let name = prefix
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ep_file = prefix
        .parent()
        .unwrap_or(Path::new("."))
        .join("episodes.csv");
    if let Ok(eps) = episodes(&ep_file) {
        if let Some(e) = eps.iter().find(|e| e.name == name) {
            notes.push(format!(
                "episode {}: labelled window {} to {} (Unix s): {}",
                e.name, e.start_unix_s, e.end_unix_s, e.description
            ));
        }
    }

    let acc = read_csv::<3>(&file(SUFFIXES[0]), &mut skipped)?;
    let mut gyr = read_csv::<3>(&file(SUFFIXES[1]), &mut skipped)?;
    let att = read_csv::<7>(&file(SUFFIXES[2]), &mut skipped)?;
    let baro = read_csv::<2>(&file(SUFFIXES[3]), &mut skipped)?;
    for (track_len, suf) in [
        (acc.len(), SUFFIXES[0]),
        (gyr.len(), SUFFIXES[1]),
        (att.len(), SUFFIXES[2]),
    ] {
        if track_len == 0 {
            return Err(ImportError::Bad {
                path: file(suf),
                at: "line 2".into(),
                what: "no samples".into(),
            });
        }
    }
    let mut quat: Track<4> = Track::new();
    for (k, &t) in att.t.iter().enumerate() {
        let v = att.v[k];
        let q = [v[0], v[1], v[2], v[3]];
        let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        if (n - 1.0).abs() < 1e-3 {
            quat.push(t, q.map(|x| x / n));
        } else {
            skipped.add_at(
                &file(SUFFIXES[2]),
                &format!("t = {t}"),
                format!("quaternion norm {n} is not 1"),
            );
        }
    }

    let mut records = Vec::with_capacity(acc.len() + baro.len());
    let mut imu_t = Vec::with_capacity(acc.len());
    let mut dropped = 0usize;
    for (k, &t) in acc.t.iter().enumerate() {
        let (Some(g), Some(q)) = (gyr.at(t, MAX_GAP_S), quat.quat_at(t, MAX_GAP_S)) else {
            dropped += 1;
            continue;
        };
        // CoreMotion's g with −1 on z lying flat → specific force, +9.81 on z.
        let f = acc.v[k].map(|a| -a * STANDARD_GRAVITY);
        imu_t.push(t);
        records.push(imu_record(t, f, g, Some(q)));
    }
    if imu_t.is_empty() {
        return Err(ImportError::Bad {
            path: file(SUFFIXES[0]),
            at: "t_unix_s".into(),
            what: "no accelerometer sample falls inside the gyro's and attitude's time span".into(),
        });
    }
    for (k, &t) in baro.t.iter().enumerate() {
        records.push(baro_record(t, baro.v[k][0] * 1000.0, f64::NAN));
    }
    drop_non_finite(
        &mut records,
        &mut skipped,
        &file(SUFFIXES[0]),
        &file(SUFFIXES[3]),
    );
    sort_by_time(&mut records);

    notes.push(
        "clock: Unix time (s); gyro (_gyro.csv) and attitude quaternion linearly interpolated onto \
         the accelerometer's timeline (non-causal)"
            .into(),
    );
    notes.push(
        "accelerometer: g × −9.80665 (CoreMotion sign → specific force, +9.81 on z flat); \
         quaternion: CoreMotion attitude, device → reference frame with z up (heading arbitrary)"
            .into(),
    );
    notes.push(rate_note("accel", &acc.t));
    notes.push(rate_note("gyro", &gyr.t));
    notes.push(rate_note("attitude", &quat.t));
    notes.push(rate_note("baro", &baro.t));
    if let (Some(b1), Some(a0), Some(a1)) = (baro.t.last(), imu_t.first(), imu_t.last()) {
        if *b1 < a1 - 10.0 {
            notes.push(format!(
                "the barometer file ends at {b1:.3}, {:.1} s before the IMU data ({:.1} s of {:.1} s covered)",
                a1 - b1,
                b1 - a0.max(baro.t[0]),
                a1 - a0
            ));
        }
    }
    if dropped > 0 {
        notes.push(format!(
            "dropped {dropped} accelerometer sample(s) outside the gyro's or attitude's span or across a gap"
        ));
    }
    skipped.report(&mut notes);
    notes.push(format!(
        "Apple CMAltimeter relativeAltitude (not truth), one note per baro sample: {ALTIMETER_NOTE}t,relative_altitude_m"
    ));
    for (k, &t) in baro.t.iter().enumerate() {
        notes.push(format!("{ALTIMETER_NOTE}{t},{}", baro.v[k][1]));
    }
    let mut files: Vec<PathBuf> = SUFFIXES.iter().map(|s| file(s)).collect();
    files.push(ep_file);
    Ok(Imported {
        records,
        notes,
        files,
    })
}

/// Apple's `relativeAltitude_m` of an episode: (t_unix_s, metres).
pub fn altimeter(input: &Path) -> Result<Vec<(f64, f64)>, ImportError> {
    let prefix = episode_prefix(input)?;
    let mut skipped = Skipped::default();
    let t = read_csv::<2>(
        &PathBuf::from(format!("{}_baro.csv", prefix.display())),
        &mut skipped,
    )?;
    Ok(t.t.iter().zip(&t.v).map(|(t, v)| (*t, v[1])).collect())
}

/// Apple's relative altitude from the `# cmaltimeter,t,relative_altitude_m`
/// comment lines of a recording written by `altifuse import --from coremotion`.
/// Malformed comment lines are errors naming their line.
pub fn altimeter_from_recording(recording: &Path) -> Result<Vec<(f64, f64)>, ImportError> {
    let text = read_text(recording)?;
    let mut out = Vec::new();
    let prefix = format!("# {ALTIMETER_NOTE}");
    for (i, line) in text.lines().enumerate() {
        let Some(rest) = line.strip_prefix(&prefix) else {
            continue;
        };
        let bad = |what: String| ImportError::Bad {
            path: recording.to_path_buf(),
            at: format!("line {}", i + 1),
            what,
        };
        let (t, alt) = rest
            .split_once(',')
            .ok_or_else(|| bad("expected # cmaltimeter,t,relative_altitude_m".into()))?;
        out.push((
            number(t, "t").map_err(bad)?,
            number(alt, "relative_altitude_m").map_err(bad)?,
        ));
    }
    Ok(out)
}

/// The rows of an `episodes.csv`.
pub fn episodes(path: &Path) -> Result<Vec<Episode>, ImportError> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let line = line.trim_end_matches('\r');
        if line.trim().is_empty() {
            continue;
        }
        let f = split_quoted(line);
        let bad = |what: String| ImportError::Bad {
            path: path.to_path_buf(),
            at: format!("line {}", i + 1),
            what,
        };
        if f.len() < 5 {
            return Err(bad(format!("{} fields, expected 5", f.len())));
        }
        out.push(Episode {
            name: f[0].clone(),
            start_unix_s: number(&f[2], "start_unix_s").map_err(bad)?,
            end_unix_s: number(&f[3], "end_unix_s").map_err(bad)?,
            description: f[4].clone(),
        });
    }
    Ok(out)
}

/// Splits a CSV line honouring double quotes.
fn split_quoted(line: &str) -> Vec<String> {
    let mut out = vec![String::new()];
    let mut quoted = false;
    for c in line.chars() {
        match c {
            '"' => quoted = !quoted,
            ',' if !quoted => out.push(String::new()),
            c => {
                if let Some(last) = out.last_mut() {
                    last.push(c);
                }
            }
        }
    }
    out
}

/// Reads `t` + at least N numeric columns (extra columns ignored).
fn read_csv<const N: usize>(path: &Path, skipped: &mut Skipped) -> Result<Track<N>, ImportError> {
    let text = read_text(path)?;
    let mut lines = text.lines().enumerate();
    let Some((_, header)) = lines.next() else {
        return Err(ImportError::Bad {
            path: path.to_path_buf(),
            at: "line 1".into(),
            what: "empty file (expected a header starting with t_unix_s)".into(),
        });
    };
    let names: Vec<&str> = header
        .trim_end_matches('\r')
        .split(',')
        .map(str::trim)
        .collect();
    if names.first() != Some(&"t_unix_s") || names.len() < N + 1 {
        return Err(ImportError::Bad {
            path: path.to_path_buf(),
            at: "line 1".into(),
            what: format!("header {header:?}: expected t_unix_s and {N} more column(s)"),
        });
    }
    let (mut rows, mut row_lines) = (Vec::new(), Vec::new());
    for (i, raw) in lines {
        let line_no = i + 1;
        let line = raw.trim_end_matches('\r').trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != names.len() {
            skipped.add(
                path,
                line_no,
                format!("{} fields, expected {}", fields.len(), names.len()),
            );
            continue;
        }
        let parsed = (|| -> Result<(f64, [f64; N]), String> {
            let t = number(fields[0], names[0])?;
            let mut v = [0.0; N];
            for (k, o) in v.iter_mut().enumerate() {
                *o = number(fields[1 + k], names[1 + k])?;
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
