//! The importers on the real recordings in ../shared/data (these tests fail,
//! never skip, when the data is missing).

use std::path::{Path, PathBuf};

use altifuse_pipeline::import::{self, coremotion, rotate, Format, Imported};
use altifuse_pipeline::recording::{Record, RecordingReader, RecordingWriter};
use altifuse_pipeline::wire::{ImuSample, BARO_MOBILE};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data");

fn data(rel: &str) -> PathBuf {
    let p = Path::new(DATA).join(rel);
    assert!(
        p.exists(),
        "real data missing: {} (the tests need ../shared/data)",
        p.display()
    );
    p
}

fn imus(imp: &Imported) -> Vec<ImuSample> {
    imp.records
        .iter()
        .filter_map(|r| match r {
            Record::Imu(s) => Some(*s),
            _ => None,
        })
        .collect()
}

fn baros(imp: &Imported) -> Vec<(f64, f64)> {
    imp.records
        .iter()
        .filter_map(|r| match r {
            Record::Baro(b) => {
                assert_eq!(b.source, BARO_MOBILE);
                Some((b.header.sensor_time_s, b.pressure_pa))
            }
            _ => None,
        })
        .collect()
}

fn rate(t: &[f64]) -> f64 {
    (t.len() - 1) as f64 / (t[t.len() - 1] - t[0])
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Every record in non-decreasing time, every number finite, and the
/// recording-v1 round trip reads back without a single error.
fn check_ordered_and_round_trips(imp: &Imported) {
    let mut last = f64::NEG_INFINITY;
    for r in &imp.records {
        assert!(r.t_s() >= last, "out of order at t = {}", r.t_s());
        last = r.t_s();
        if let Record::Imu(s) = r {
            assert!(s
                .accel_mps2
                .iter()
                .chain(&s.gyro_rps)
                .all(|v| v.is_finite()));
            if s.has_orientation != 0 {
                let n: f64 = s.orientation_wxyz.iter().map(|x| x * x).sum::<f64>().sqrt();
                assert!((n - 1.0).abs() < 1e-9, "quaternion norm {n}");
            }
        }
    }
    let mut w = RecordingWriter::new(Vec::new()).unwrap();
    for n in &imp.notes {
        w.comment(n).unwrap();
    }
    for r in &imp.records {
        w.write(r).unwrap();
    }
    let bytes = w.into_inner();
    let back: Vec<_> = RecordingReader::new(&bytes[..], Path::new("mem")).collect();
    assert_eq!(back.len(), imp.records.len());
    for (a, b) in back.iter().zip(&imp.records) {
        let a = a.as_ref().expect("written recording reads back");
        match (a, b) {
            (Record::Baro(x), Record::Baro(y)) => {
                assert_eq!(x.pressure_pa, y.pressure_pa);
                assert_eq!(x.header.sensor_time_s, y.header.sensor_time_s);
            }
            _ => assert!(a == b, "round trip changed {b:?}"),
        }
    }
}

/// The stillest `win_s` window (lowest mean gyro norm plus accel-norm spread).
fn stillest(imu: &[ImuSample], win_s: f64) -> &[ImuSample] {
    let mut best = (f64::INFINITY, 0, 0);
    let mut j = 0;
    for i in 0..imu.len() {
        while j < imu.len() && imu[j].header.sensor_time_s < imu[i].header.sensor_time_s + win_s {
            j += 1;
        }
        if j == imu.len() {
            break;
        }
        let w = &imu[i..j];
        let n = w.len() as f64;
        let g: f64 = w.iter().map(|s| norm(s.gyro_rps)).sum::<f64>() / n;
        let m: f64 = w.iter().map(|s| norm(s.accel_mps2)).sum::<f64>() / n;
        let sd = (w
            .iter()
            .map(|s| (norm(s.accel_mps2) - m).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let score = g + sd;
        if score < best.0 {
            best = (score, i, j);
        }
    }
    &imu[best.1..best.2]
}

/// Over a still window: mean of z·(R(q) f) (the vertical specific force),
/// the angle between the mean of R(q) f and +z, and the largest such angle of
/// a single sample, degrees.
fn gravity_after_rotation(w: &[ImuSample]) -> (f64, f64, f64) {
    let mut m = [0.0; 3];
    let mut worst: f64 = 0.0;
    for s in w {
        let up = rotate(s.orientation_wxyz, s.accel_mps2);
        for k in 0..3 {
            m[k] += up[k] / w.len() as f64;
        }
        worst = worst.max((up[2] / norm(up)).clamp(-1.0, 1.0).acos().to_degrees());
    }
    let tilt = (m[2] / norm(m)).clamp(-1.0, 1.0).acos().to_degrees();
    (m[2], tilt, worst)
}

/// Gyro/accelerometer axis consistency: propagating the accelerometer vector
/// with the gyro over `h` samples predicts the later reading better with the
/// axes as imported than with any single axis of the accelerometer flipped
/// (a flipped axis is a handedness error the attitude filter cannot survive).
/// While walking, holding can beat both (linear acceleration dominates), so
/// only the comparison with the flipped axes is asserted.
/// Returns (rms as imported, smallest rms with one axis flipped, rms holding).
fn axis_consistency(imu: &[ImuSample], h: usize) -> (f64, f64, f64) {
    let run = |flip: [f64; 3]| -> (f64, f64) {
        let (mut e_pred, mut e_hold, mut n) = (0.0, 0.0, 0usize);
        let mut i = 0;
        while i + h < imu.len() {
            let f0: [f64; 3] = std::array::from_fn(|k| imu[i].accel_mps2[k] * flip[k]);
            let mut g = f0;
            for j in i..i + h {
                let dt = imu[j + 1].header.sensor_time_s - imu[j].header.sensor_time_s;
                let w = imu[j].gyro_rps;
                // body-frame vector of a fixed world vector: dg/dt = −ω × g
                let c = [
                    w[1] * g[2] - w[2] * g[1],
                    w[2] * g[0] - w[0] * g[2],
                    w[0] * g[1] - w[1] * g[0],
                ];
                for k in 0..3 {
                    g[k] -= c[k] * dt;
                }
            }
            let tgt: [f64; 3] = std::array::from_fn(|k| imu[i + h].accel_mps2[k] * flip[k]);
            i += (h / 2).max(1);
            // Only where both ends are close to gravity alone: there the
            // change of f is rotation, not linear acceleration.
            if (norm(f0) - 9.81).abs() > 0.5 || (norm(tgt) - 9.81).abs() > 0.5 {
                continue;
            }
            e_pred += (0..3).map(|k| (g[k] - tgt[k]).powi(2)).sum::<f64>();
            e_hold += (0..3).map(|k| (f0[k] - tgt[k]).powi(2)).sum::<f64>();
            n += 1;
        }
        ((e_pred / n as f64).sqrt(), (e_hold / n as f64).sqrt())
    };
    let (ok, hold) = run([1.0, 1.0, 1.0]);
    let flipped = [[-1.0, 1.0, 1.0], [1.0, -1.0, 1.0], [1.0, 1.0, -1.0]]
        .into_iter()
        .map(|f| run(f).0)
        .fold(f64::INFINITY, f64::min);
    (ok, flipped, hold)
}

/// Gyro/quaternion consistency: the body rate implied by consecutive
/// quaternions, ω = 2·vec(q̄ᵢ ⊗ qᵢ₊₁)/Δt, against the gyro, as imported and
/// with one gyro axis flipped. Returns (rms as imported, smallest rms flipped).
fn gyro_matches_quaternion(imu: &[ImuSample]) -> (f64, f64) {
    let run = |flip: [f64; 3]| -> f64 {
        let (mut e, mut n) = (0.0, 0usize);
        for p in imu.windows(2) {
            let dt = p[1].header.sensor_time_s - p[0].header.sensor_time_s;
            let [aw, ax, ay, az] = p[0].orientation_wxyz;
            let [bw, bx, by, bz] = p[1].orientation_wxyz;
            // conj(a) ⊗ b
            let w = aw * bw + ax * bx + ay * by + az * bz;
            let v = [
                aw * bx - ax * bw - (ay * bz - az * by),
                aw * by - ay * bw - (az * bx - ax * bz),
                aw * bz - az * bw - (ax * by - ay * bx),
            ];
            let s = if w < 0.0 { -1.0 } else { 1.0 };
            for k in 0..3 {
                let om = 2.0 * s * v[k] / dt;
                let g = 0.5 * (p[0].gyro_rps[k] + p[1].gyro_rps[k]) * flip[k];
                e += (om - g).powi(2);
            }
            n += 1;
        }
        (e / n as f64).sqrt()
    };
    let ok = run([1.0, 1.0, 1.0]);
    let flipped = [[-1.0, 1.0, 1.0], [1.0, -1.0, 1.0], [1.0, 1.0, -1.0]]
        .into_iter()
        .map(run)
        .fold(f64::INFINITY, f64::min);
    (ok, flipped)
}

fn no_skips(imp: &Imported) {
    for n in &imp.notes {
        assert!(!n.starts_with("skipped"), "unexpected: {n}");
    }
}

// ---------------------------------------------------------------------- IPIN

fn check_ipin(file: &str, landmarks: usize, floors: &[i32], pres_hz: (f64, f64)) {
    let imp = import::import(Format::Ipin, &data(&format!("ipin2023/{file}")))
        .unwrap_or_else(|e| panic!("{e}"));
    no_skips(&imp);
    check_ordered_and_round_trips(&imp);
    let imu = imus(&imp);
    let t: Vec<f64> = imu.iter().map(|s| s.header.sensor_time_s).collect();
    let r = rate(&t);
    assert!((49.0..51.0).contains(&r), "{file}: ACCE rate {r}");
    assert!(imu.iter().all(|s| s.has_orientation == 1));
    // ACCE line count == imu rows (nothing dropped on these files)
    let acce_lines = std::fs::read_to_string(data(&format!("ipin2023/{file}")))
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("ACCE;"))
        .count();
    assert_eq!(imu.len(), acce_lines, "{file}");

    let still = stillest(&imu, 5.0);
    let (z, tilt, worst) = gravity_after_rotation(still);
    eprintln!(
        "{file}: {} imu rows at {r:.2} Hz, still window at t = {:.1} s: z·Rf = {z:.3} m/s², mean Rf {tilt:.2}° off +z (worst sample {worst:.2}°)",
        imu.len(),
        still[0].header.sensor_time_s
    );
    assert!(
        (z - 9.81).abs() < 0.2,
        "{file}: vertical specific force {z}"
    );
    assert!(tilt < 2.0, "{file}: rotated gravity {tilt}° off +z");
    // all session long gravity dominates the rotated vertical
    let mut zs: Vec<f64> = imu
        .iter()
        .map(|s| rotate(s.orientation_wxyz, s.accel_mps2)[2])
        .collect();
    zs.sort_by(f64::total_cmp);
    let med = zs[zs.len() / 2];
    assert!((med - 9.81).abs() < 0.3, "{file}: median z·Rf {med}");

    let (ok, flipped) = gyro_matches_quaternion(&imu);
    eprintln!(
        "{file}: gyro vs quaternion rate rms {ok:.3} rad/s (one gyro axis flipped ≥ {flipped:.3})"
    );
    assert!(ok < 0.5 * flipped, "{file}: {ok} {flipped}");

    let b = baros(&imp);
    let bt: Vec<f64> = b.iter().map(|x| x.0).collect();
    let br = rate(&bt);
    assert!(
        (pres_hz.0..pres_hz.1).contains(&br),
        "{file}: PRES rate {br}"
    );
    assert!(
        b.iter().all(|x| (95_000.0..100_000.0).contains(&x.1)),
        "{file}: pressure range"
    );

    let lm: Vec<_> = imp
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Landmark(l) => Some(*l),
            _ => None,
        })
        .collect();
    assert_eq!(lm.len(), landmarks, "{file}: landmarks");
    let mut seen: Vec<i32> = lm.iter().map(|l| l.floor).collect();
    seen.sort();
    seen.dedup();
    assert_eq!(seen, floors, "{file}: floors");
    // landmarks fall inside the sensor data
    assert!(lm.iter().all(|l| l.t_s > t[0] && l.t_s < t[t.len() - 1]));
}

#[test]
fn ipin_t51_stairs_mezzanine() {
    check_ipin(
        "T51r2_stairs_mezzanine_S7.txt",
        16,
        &[-2, -1, 0],
        (9.9, 10.1),
    );
}

#[test]
fn ipin_t52_stairs() {
    check_ipin("T52r1_stairs_S7.txt", 12, &[-2, 0], (9.9, 10.1));
}

#[test]
fn ipin_t53_elevator_nan_accuracy() {
    // A5: gyro at 100 Hz, accelerometer at 50 Hz, accuracy fields NaN.
    check_ipin("T53r1_elevator_A5.txt", 16, &[-2, 0], (6.0, 6.5));
}

#[test]
fn ipin_t21_flat() {
    check_ipin("T21r1_flat_S7.txt", 10, &[-2], (9.9, 10.1));
}

/// One wrong time on one ACCE/GYRO/AHRS line of T21 costs that line: the
/// rest of the import is as without it (the smallest AppTs − SensorTs set
/// the clock of the whole stream: a line 100 s early moved the accelerometer
/// off the gyro's span and lost 2/3 of the rows, 1 s early shifted every row,
/// 1 day early lost the file).
#[test]
fn ipin_t21_one_wrong_time_costs_one_line() {
    let path = data("ipin2023/T21r1_flat_S7.txt");
    let text = std::fs::read_to_string(&path).unwrap();
    let good = import::import(Format::Ipin, &path).unwrap();
    let others = |imp: &Imported| -> Vec<(f64, bool)> {
        imp.records
            .iter()
            .filter(|r| !matches!(r, Record::Imu(_)))
            .map(|r| (r.t_s(), matches!(r, Record::Baro(_))))
            .collect()
    };
    let imu_t =
        |imp: &Imported| -> Vec<f64> { imus(imp).iter().map(|s| s.header.sensor_time_s).collect() };
    let d = tempfile::tempdir().unwrap();
    // (line, field, replacement, whether the line is an accelerometer sample)
    for (line, field, value, acce) in [
        (17015, 1, "-25.3838", true),
        (17015, 1, "73.6162", true),
        (17015, 1, "-86325.3838", true),
        (17015, 2, "102743.0049", true),
        (17017, 2, "102743.0049", false),
        (17018, 1, "-86325.3810", false),
        (17018, 2, "102743.0049", false),
    ] {
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        let mut f: Vec<&str> = lines[line - 1].split(';').collect();
        f[field] = value;
        let tag = f[0].to_string();
        lines[line - 1] = f.join(";");
        let p = d.path().join("damaged.txt");
        std::fs::write(&p, lines.join("\n") + "\n").unwrap();
        let what = format!("{tag} line {line} field {field} = {value}");
        let imp = import::import(Format::Ipin, &p).unwrap_or_else(|e| panic!("{what}: {e}"));
        let n = imp.notes.join("\n");
        assert!(n.contains("skipped 1 malformed line(s)"), "{what}:\n{n}");
        let want = format!("{}:{line}: {tag}: ", p.display());
        assert!(n.contains(&want), "{what}: line not named:\n{n}");
        let mut t = imu_t(&good);
        if acce {
            // that line's accelerometer sample (every ACCE line is an imu row on T21)
            let k = text
                .lines()
                .take(line - 1)
                .filter(|l| l.starts_with("ACCE;"))
                .count();
            t.remove(k);
        }
        assert_eq!(imu_t(&imp), t, "{what}");
        assert_eq!(others(&imp), others(&good), "{what}");
    }
}

// ------------------------------------------------------------------- phyphox

#[test]
fn phyphox_iphone() {
    let imp =
        import::import(Format::Phyphox, &data("phyphox-iphone")).unwrap_or_else(|e| panic!("{e}"));
    no_skips(&imp);
    check_ordered_and_round_trips(&imp);
    let imu = imus(&imp);
    assert!(imu.iter().all(|s| s.has_orientation == 0));
    let t: Vec<f64> = imu.iter().map(|s| s.header.sensor_time_s).collect();
    let r = rate(&t);
    assert!((99.0..100.0).contains(&r), "rate {r}");
    // 20166 accelerometer rows; only the first and last fall outside the gyro's span
    assert_eq!(imu.len(), 20164);
    // m/s²: |f| is g during the session
    let mut n: Vec<f64> = imu.iter().map(|s| norm(s.accel_mps2)).collect();
    n.sort_by(f64::total_cmp);
    let med = n[n.len() / 2];
    assert!((med - 9.81).abs() < 0.15, "median |f| {med}");
    let still = stillest(&imu, 2.0);
    let m = still.iter().map(|s| norm(s.accel_mps2)).sum::<f64>() / still.len() as f64;
    eprintln!(
        "phyphox: {} imu rows at {r:.2} Hz, median |f| {med:.3}, still |f| {m:.3}",
        imu.len()
    );
    assert!((m - 9.81).abs() < 0.15, "still |f| {m}");
    let (ok, flipped, hold) = axis_consistency(&imu, 50);
    eprintln!("phyphox: axis check rms {ok:.3} (one axis flipped ≥ {flipped:.3}, hold {hold:.3})");
    assert!(ok < 0.97 * flipped, "{ok} {flipped} {hold}");

    let b = baros(&imp);
    assert_eq!(b.len(), 188);
    assert!(b.iter().all(|x| (98_000.0..99_500.0).contains(&x.1)));
    let bt: Vec<f64> = b.iter().map(|x| x.0).collect();
    let br = rate(&bt);
    assert!((0.85..1.0).contains(&br), "baro rate {br}");
    // the storey: ≈ 4 m down (≈ +45 Pa) between ~90 s and ~113 s, back by ~185 s
    let at = |t0: f64, t1: f64| {
        let v: Vec<f64> = b
            .iter()
            .filter(|x| x.0 >= t0 && x.0 <= t1)
            .map(|x| x.1)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let (start, down, end) = (at(0.0, 20.0), at(115.0, 150.0), at(188.0, 200.0));
    eprintln!("phyphox: pressure start {start:.1} Pa, lower floor {down:.1} Pa, end {end:.1} Pa");
    assert!(down - start > 25.0, "storey down: {start} → {down}");
    assert!(imp
        .notes
        .iter()
        .any(|n| n.contains("paused at experiment time 4.073")));
}

// ---------------------------------------------------------------- coremotion

#[test]
fn coremotion_all_episodes() {
    let folder = data("coremotion-iphone");
    let eps = coremotion::episodes(&folder.join("episodes.csv")).unwrap();
    assert_eq!(eps.len(), 6);
    for e in &eps {
        let imp =
            coremotion::import_episode(&folder, &e.name).unwrap_or_else(|err| panic!("{err}"));
        no_skips(&imp);
        check_ordered_and_round_trips(&imp);
        let imu = imus(&imp);
        assert!(imu.iter().all(|s| s.has_orientation == 1));
        let t: Vec<f64> = imu.iter().map(|s| s.header.sensor_time_s).collect();
        let r = rate(&t);
        assert!((9.8..10.2).contains(&r), "{}: rate {r}", e.name);
        // the labelled window lies inside the imported IMU data
        assert!(
            t[0] <= e.start_unix_s && t[t.len() - 1] >= e.end_unix_s - 15.0,
            "{}",
            e.name
        );

        let still = stillest(&imu, 3.0);
        let (z, tilt, worst) = gravity_after_rotation(still);
        let (ok, flipped) = gyro_matches_quaternion(&imu);
        eprintln!(
            "{}: {} imu rows at {r:.2} Hz, still z·Rf = {z:.3} m/s², mean Rf {tilt:.2}° off +z (worst sample {worst:.2}°), gyro vs quaternion rate rms {ok:.3} rad/s (flipped ≥ {flipped:.3})",
            e.name,
            imu.len()
        );
        assert!(
            (z - 9.81).abs() < 0.2,
            "{}: vertical specific force {z}",
            e.name
        );
        assert!(tilt < 2.0, "{}: {tilt}°", e.name);
        // At 10 Hz a finite difference of the attitude is a crude rate
        // (fast turns alias), so this check is weak here: ratios 0.24–0.85 measured.
        assert!(ok < 0.9 * flipped, "{}: {ok} {flipped}", e.name);

        let b = baros(&imp);
        assert!(b.len() >= 14, "{}", e.name);
        assert!(
            b.iter().all(|x| (95_000.0..98_000.0).contains(&x.1)),
            "{}",
            e.name
        );
        let bt: Vec<f64> = b.iter().map(|x| x.0).collect();
        assert!((0.65..0.75).contains(&rate(&bt)), "{}", e.name);
        // Apple's relative altitude rides along as notes, one per baro sample
        let alt = coremotion::altimeter(&folder.join(&e.name)).unwrap();
        assert_eq!(alt.len(), b.len());
        let alt_notes = imp
            .notes
            .iter()
            .filter(|n| n.starts_with(coremotion::ALTIMETER_NOTE))
            .count();
        assert_eq!(alt_notes, b.len());
        assert!(imp.notes.iter().any(|n| n.contains(&e.description)));
    }
}

#[test]
fn coremotion_input_forms_agree_and_folder_is_refused() {
    let folder = data("coremotion-iphone");
    let a = import::import(Format::Coremotion, &folder.join("escalator_fun")).unwrap();
    let b = import::import(Format::Coremotion, &folder.join("escalator_fun_baro.csv")).unwrap();
    let text = |i: &Imported| {
        let mut w = RecordingWriter::new(Vec::new()).unwrap();
        for r in &i.records {
            w.write(r).unwrap();
        }
        w.into_inner()
    };
    assert!(!a.records.is_empty());
    assert!(
        text(&a) == text(&b),
        "prefix and file name import differently"
    );
    let e = import::import(Format::Coremotion, &folder)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("--episode") && e.contains("stairway_workout"),
        "{e}"
    );
}
