//! Random damage to the files altifuse reads besides recordings and Xbus
//! streams (those have their own property tests): the phone importers, and
//! the estimate and events files `altifuse eval` and the benchmarks read.
//! Nothing panics; an importer keeps every line the damage did not touch;
//! a reader that refuses the file names the line.

use std::path::Path;

use altifuse_pipeline::estimate::{read_estimates, read_scorable_estimates};
use altifuse_pipeline::events::read_events;
use altifuse_pipeline::import::{self, Format, Imported};
use altifuse_pipeline::recording::Record;
use proptest::prelude::*;

/// `cases` cases from a fixed seed, so that CI runs the cases run here. A
/// random seed found new failures in some runs and not in others; each is
/// fixed (or, where noted, excluded) and kept in
/// readers_fuzz.proptest-regressions. To look for more, change the seed or
/// raise `cases` locally.
fn fixed(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x616c_7469_6675_7365),
        ..ProptestConfig::default()
    }
}

fn count_imu(i: &Imported) -> usize {
    i.records
        .iter()
        .filter(|r| matches!(r, Record::Imu(_)))
        .count()
}

/// `text` with `junk` inserted at byte `at` (clamped to the text).
fn damaged(text: &str, junk: &[u8], at: usize) -> Vec<u8> {
    let mut bytes = text.as_bytes().to_vec();
    let at = at.min(bytes.len());
    bytes.splice(at..at, junk.iter().copied());
    bytes
}

/// Line (1-based) of byte `at` in `text`.
fn line_of(text: &str, at: usize) -> usize {
    1 + text.as_bytes()[..at.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
}

/// An IPIN log: 40 ACCE/GYRO/AHRS triplets at 50 Hz, a pressure every 5th.
fn ipin_good() -> String {
    let mut s = String::from("% header\n");
    for i in 0..40 {
        let t = 0.01 + 0.02 * i as f64;
        let st = 100.0 + 0.02 * i as f64;
        s += &format!("ACCE;{t:.3};{st:.3};0.1;0.2;9.8;3\n");
        s += &format!("GYRO;{:.3};{st:.3};0.01;0.02;0.03;3\n", t + 0.001);
        s += &format!("AHRS;{:.3};{st:.3};1;2;3;0.0;0.0;0.0;3\n", t + 0.002);
        if i % 5 == 0 {
            s += &format!("PRES;{:.3};{st:.3};1000.5;3\n", t + 0.003);
        }
    }
    s
}

/// A phyphox export's accelerometer (100 Hz, 1 s) and gyroscope files.
fn phyphox_good() -> (String, String) {
    let mut acc = String::from("\"Time (s)\",\"x\",\"y\",\"z\"\n");
    let mut gyr = acc.clone();
    for i in 0..100 {
        let t = 0.01 * i as f64;
        acc += &format!("{t:.3},0.1,0.2,9.8\n");
        gyr += &format!("{:.4},0.01,0.02,0.03\n", t + 0.002);
    }
    (acc, gyr)
}

/// A CoreMotion episode's accelerometer (10 Hz, 4 s), gyro, attitude and
/// barometer files.
fn coremotion_good() -> [(String, String); 4] {
    let mut acc = String::from("t_unix_s,ax_g,ay_g,az_g\n");
    let mut gyr = String::from("t_unix_s,gx_rad_s,gy_rad_s,gz_rad_s\n");
    let mut att = String::from("t_unix_s,qw,qx,qy,qz,rx,ry,rz\n");
    let mut baro = String::from("t_unix_s,pressure_kPa,relativeAltitude_m\n");
    gyr += "9.95,0,0,0\n";
    att += "9.95,1,0,0,0,0,0,0\n";
    for i in 0..40 {
        let t = 10.0 + 0.1 * i as f64;
        acc += &format!("{t:.2},0,0,-1\n");
        gyr += &format!("{:.3},0,0,0\n", t + 0.01);
        att += &format!("{:.3},1,0,0,0,0,0,0\n", t + 0.02);
        if i % 7 == 0 {
            baro += &format!("{:.3},101.325,0\n", t + 0.03);
        }
    }
    [
        ("ep_accel.csv".into(), acc),
        ("ep_gyro.csv".into(), gyr),
        ("ep_attitude.csv".into(), att),
        ("ep_baro.csv".into(), baro),
    ]
}

/// `FILE:LINE: …` with the file named.
fn names_file_and_line(e: &str, file: &str) -> bool {
    let line_named = e
        .split(':')
        .nth(1)
        .is_some_and(|l| l.parse::<u64>().is_ok());
    e.contains(file) && line_named
}

const ESTIMATES_GOOD: &str = "t,height_m,velocity_mps,height_std_m,accel_bias_mps2,stationary\n\
0.0,0.0,0.0,0.001,0.0,0\n\
0.005,0.01,0.1,0.05,0.001,0\n\
0.01,0.02,0.1,0.05,0.001,1\n\
0.015,0.03,0.1,0.05,0.001,1\n";

const EVENTS_GOOD: &str = "t_start,t_end,kind,mode,rise_m\n\
1.0,1.5,step,up,0.17\n\
1.5,2.0,step,up,0.18\n\
0.5,12.0,transit,stairs,3.4\n";

proptest! {
    #![proptest_config(fixed(200))]

    /// The damaged line is lost (the importer names it); every other is kept.
    #[test]
    fn ipin_damage_loses_only_the_damaged_line(
        junk in proptest::collection::vec(any::<u8>(), 1..40),
        at in 0usize..6000,
    ) {
        let good = ipin_good();
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("good.txt");
        std::fs::write(&p, &good).unwrap();
        let base = count_imu(&import::import(Format::Ipin, &p).unwrap());
        prop_assert_eq!(base, 40);
        let p = d.path().join("junk.txt");
        std::fs::write(&p, damaged(&good, &junk, at)).unwrap();
        let i = import::import(Format::Ipin, &p);
        prop_assert!(i.is_ok(), "{:?}", i.err().map(|e| e.to_string()));
        let n = count_imu(&i.unwrap());
        // one triplet at most: the damaged line's (an ACCE, GYRO or AHRS)
        prop_assert!(n + 1 >= base, "{} of {} IMU rows after damage at line {}", n, base, line_of(&good, at));
    }

    #[test]
    fn phyphox_damage_loses_only_the_damaged_line(
        junk in proptest::collection::vec(any::<u8>(), 1..40),
        at in 0usize..3000,
        in_gyro in any::<bool>(),
    ) {
        let (acc, gyr) = phyphox_good();
        let d = tempfile::tempdir().unwrap();
        std::fs::write(d.path().join("Accelerometer.csv"), &acc).unwrap();
        std::fs::write(d.path().join("Gyroscope.csv"), &gyr).unwrap();
        let base = count_imu(&import::import(Format::Phyphox, d.path()).unwrap());
        prop_assert!(base >= 98, "{}", base);
        let (name, text) = if in_gyro { ("Gyroscope.csv", &gyr) } else { ("Accelerometer.csv", &acc) };
        std::fs::write(d.path().join(name), damaged(text, &junk, at)).unwrap();
        let i = import::import(Format::Phyphox, d.path());
        if line_of(text, at) == 1 {
            // a damaged header may no longer be phyphox's: an error naming the file
            if let Err(e) = &i {
                prop_assert!(e.to_string().contains(name), "{}", e);
            }
            return Ok(());
        }
        prop_assert!(i.is_ok(), "{:?}", i.err().map(|e| e.to_string()));
        let n = count_imu(&i.unwrap());
        // a lost accelerometer line is one row; a lost gyro line at most
        // the rows it brackets (2 ms from the next, 8 ms from the last)
        prop_assert!(n + 2 >= base, "{} of {} IMU rows after damage in {} line {}", n, base, name, line_of(text, at));
    }

    #[test]
    fn coremotion_damage_loses_only_the_damaged_line(
        junk in proptest::collection::vec(any::<u8>(), 1..40),
        at in 0usize..2000,
        file in 0usize..4,
    ) {
        let files = coremotion_good();
        let d = tempfile::tempdir().unwrap();
        for (name, text) in &files {
            std::fs::write(d.path().join(name), text).unwrap();
        }
        let ep = d.path().join("ep");
        let base = count_imu(&import::import(Format::Coremotion, &ep).unwrap());
        prop_assert!(base >= 39, "{}", base);
        let (name, text) = &files[file];
        std::fs::write(d.path().join(name), damaged(text, &junk, at)).unwrap();
        let i = import::import(Format::Coremotion, &ep);
        if line_of(text, at) == 1 {
            if let Err(e) = &i {
                prop_assert!(e.to_string().contains(name.as_str()), "{}", e);
            }
            return Ok(());
        }
        prop_assert!(i.is_ok(), "{:?}", i.err().map(|e| e.to_string()));
        let n = count_imu(&i.unwrap());
        // a lost gyro or attitude line at most drops the rows it brackets
        prop_assert!(n + 2 >= base, "{} of {} IMU rows after damage in {} line {}", n, base, name, line_of(text, at));
    }

    /// The estimate file `eval` reads: a refusal names the line.
    #[test]
    fn estimates_damage_never_panics_and_names_the_line(
        junk in proptest::collection::vec(any::<u8>(), 0..40),
        at in 0usize..400,
    ) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("est.csv");
        std::fs::write(&p, damaged(ESTIMATES_GOOD, &junk, at)).unwrap();
        match read_estimates(&p) {
            Ok(rows) => prop_assert!(rows.len() <= 6),
            Err(e) => prop_assert!(names_file_and_line(&e.to_string(), "est.csv"), "{}", e),
        }
        // what eval reads: finite, in time order, or refused at a line
        match read_scorable_estimates(&p) {
            Ok(rows) => prop_assert!(
                rows.len() <= 6
                    && rows.windows(2).all(|w| w[1].t_s >= w[0].t_s)
                    && rows.iter().all(|r| r.height_m.is_finite() && r.t_s.is_finite())
            ),
            Err(e) => prop_assert!(names_file_and_line(&e.to_string(), "est.csv"), "{}", e),
        }
        prop_assert_eq!(read_estimates(Path::new(&d.path().join("none.csv"))).is_err(), true);
    }

    #[test]
    fn events_damage_never_panics_and_names_the_line(
        junk in proptest::collection::vec(any::<u8>(), 0..40),
        at in 0usize..200,
    ) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("ev.csv");
        std::fs::write(&p, damaged(EVENTS_GOOD, &junk, at)).unwrap();
        match read_events(&p) {
            Ok(rows) => prop_assert!(rows.len() <= 5),
            Err(e) => prop_assert!(names_file_and_line(&e.to_string(), "ev.csv"), "{}", e),
        }
    }
}

/// A recording v1: 5 s of IMU rows at 100 Hz and barometer rows at 25 Hz.
fn recording_good() -> (String, Vec<f64>) {
    let mut s = String::from("# altifuse recording v1\n");
    let mut times = Vec::new();
    for i in 0..500 {
        let t = 0.01 * i as f64;
        s += &format!("imu,{t:.2},0.1,0.2,9.81,0.01,0.02,0.03,1,0,0,0\n");
        times.push(t);
        if i % 4 == 0 {
            let tb = t + 0.005;
            s += &format!("baro,{tb:.3},101325.5,21.5\n");
            times.push(tb);
        }
    }
    (s, times)
}

/// Damage for a recording: any bytes, or digits (a time pushed ahead by a
/// digit more).
fn junk() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        proptest::collection::vec(any::<u8>(), 1..30),
        "[0-9]{1,3}".prop_map(String::into_bytes),
    ]
}

/// Damage to one line of a recording costs that line, and at most the
/// lines of the second after it (a time pushed less than the 1 s gap
/// threshold ahead passes, and the lines behind it are then reported as
/// going backwards); never the rest of the file.
fn recording_damage(junk: &[u8], at: usize) -> Result<(), TestCaseError> {
    use altifuse_pipeline::recording::RecordingReader;
    let (good, times) = recording_good();
    let at = at.min(good.len());
    let bytes = damaged(&good, junk, at);
    let mut r = RecordingReader::new(&bytes[..], Path::new("junk.csv"));
    let mut ok = 0usize;
    while let Some(x) = r.next_checked() {
        if let Ok(rec) = x {
            prop_assert!(rec.t_s().is_finite());
            ok += 1;
        }
    }
    // the damaged line's time, and the good rows within 1 s after it
    let line = line_of(&good, at);
    let t_damaged = times[line.saturating_sub(2).min(times.len() - 1)];
    let next_second = times
        .iter()
        .filter(|&&t| t > t_damaged && t <= t_damaged + 1.0)
        .count();
    prop_assert!(
        ok + 1 + next_second >= times.len(),
        "{} of {} rows after damage at line {}",
        ok,
        times.len(),
        line
    );
    Ok(())
}

proptest! {
    #![proptest_config(fixed(300))]

    /// See [`recording_damage`].
    #[test]
    fn recording_damage_costs_at_most_the_next_second(
        junk in junk(),
        at in 0usize..40_000,
    ) {
        recording_damage(&junk, at)?;
    }

    /// The same on the first data line, which has no line before it: the
    /// reader holds it until the lines after it show whether its time is right.
    #[test]
    fn first_line_damage_costs_at_most_the_next_second(
        junk in junk(),
        at in 0usize..60,
    ) {
        let header = recording_good().0.find('\n').unwrap() + 1;
        recording_damage(&junk, header + at)?;
    }
}
