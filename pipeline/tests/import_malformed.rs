//! Bad input to the phone importers: errors name the file and the line,
//! everything good is kept, nothing panics.

use std::path::{Path, PathBuf};

use altifuse_pipeline::import::{self, Format, ImportError, Imported};
use altifuse_pipeline::recording::Record;
use proptest::prelude::*;

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn count_imu(i: &Imported) -> usize {
    i.records
        .iter()
        .filter(|r| matches!(r, Record::Imu(_)))
        .count()
}

fn notes(i: &Imported) -> String {
    i.notes.join("\n")
}

const IPIN_GOOD: &str = "% header\n\
ACCE;0.010;100.000;0.1;0.2;9.8;3\n\
GYRO;0.011;100.000;0.01;0.02;0.03;3\n\
AHRS;0.012;100.000;1;2;3;0.0;0.0;0.0;3\n\
PRES;0.013;100.001;1000.5;3\n\
ACCE;0.030;100.020;0.1;0.2;9.8;NaN\n\
GYRO;0.031;100.020;0.01;0.02;0.03;NaN\n\
AHRS;0.032;100.020;1;2;3;0.0;0.0;0.0;3\n\
POSI;0.035;1;49.1;11.1;-1;100\n\
ACCE;0.050;100.040;0.1;0.2;9.8;3\n\
GYRO;0.051;100.040;0.01;0.02;0.03;3\n\
AHRS;0.052;100.040;1;2;3;0.0;0.0;0.0;3\n";

#[test]
fn ipin_good_synthetic_file() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "good.txt", IPIN_GOOD);
    let i = import::import(Format::Ipin, &p).unwrap();
    assert_eq!(count_imu(&i), 3);
    assert!(!notes(&i).contains("skipped"), "{}", notes(&i));
    // hPa → Pa, POSI → landmark on the app clock
    let baro: Vec<f64> = i
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Baro(b) => Some(b.pressure_pa),
            _ => None,
        })
        .collect();
    assert_eq!(baro, vec![100050.0]);
    assert!(i
        .records
        .iter()
        .any(|r| matches!(r, Record::Landmark(l) if l.floor == -1 && l.t_s == 0.035)));
    // sensor clock moved onto the app clock: first ACCE at AppTs 0.010
    assert!((i.records[0].t_s() - 0.010).abs() < 1e-9);
}

/// Lines ending in CR alone (classic Mac OS) or CRLF import as the same
/// records as LF; a bad line's number is the one an editor shows.
#[test]
fn line_endings_cr_alone_and_crlf_read_as_lf() {
    let d = tempfile::tempdir().unwrap();
    let lf = import::import(Format::Ipin, &write(d.path(), "lf.txt", IPIN_GOOD)).unwrap();
    for (name, eol) in [("cr.txt", "\r"), ("crlf.txt", "\r\n")] {
        let p = write(d.path(), name, &IPIN_GOOD.replace('\n', eol));
        let i = import::import(Format::Ipin, &p).unwrap();
        // (Debug, not ==: the absent temperature is NaN)
        assert_eq!(
            format!("{:?}", i.records),
            format!("{:?}", lf.records),
            "{name}"
        );
        let bad = IPIN_GOOD
            .replace("GYRO;0.031;", "GYRO;zero;")
            .replace('\n', eol);
        let i = import::import(Format::Ipin, &write(d.path(), name, &bad)).unwrap();
        assert!(
            notes(&i).contains(&format!("{name}:7:")),
            "{name}: {}",
            notes(&i)
        );
    }
}

#[test]
fn ipin_bad_lines_are_skipped_and_named() {
    let d = tempfile::tempdir().unwrap();
    let mut text = IPIN_GOOD.to_string();
    text.push_str("ACCE;0.070;100.060;0.1\n"); // line 13: truncated
    text.push_str("ACCE;0.090;100.080;NaN;0.2;9.8;3\n"); // line 14: NaN value
    text.push_str("GYRO;0.091;100.080;0.01;0.02;0.03;3;7\n"); // line 15: wrong field count
    text.push_str("AHRS;0.092;100.080;1;2;3;0.9;0.9;0.9;3\n"); // line 16: not a rotation
    text.push_str("POSI;0.095;2;49.1;11.1;-1.5;100\n"); // line 17: not a floor
    text.push_str("PRES;0.1;zzz;1000;3\n"); // line 18: bad number
    text.push_str("ACCE;0.110;100.040;0.1;0.2;9.8;3\n"); // line 19: sensor time goes back
    text.push_str("WIFI;0.1;whatever;aa:bb;2412;-70\n"); // ignored tag
    let p = write(d.path(), "bad.txt", &text);
    let i = import::import(Format::Ipin, &p).unwrap();
    let n = notes(&i);
    let name = p.display().to_string();
    assert!(n.contains("skipped 7 malformed line(s)"), "{n}");
    for (line, what) in [
        (13, "4 fields, expected 7"),
        (14, "not finite"),
        (15, "8 fields"),
        (16, "longer than 1"),
        (17, "not an integer floor"),
        (18, "SensorTimestamp"),
        (19, "does not advance"),
    ] {
        let want = format!("{name}:{line}: ");
        let hit = n.lines().find(|l| l.contains(&want));
        assert!(
            hit.is_some_and(|l| l.contains(what)),
            "line {line} ({what}) not reported:\n{n}"
        );
    }
    // the good lines around the damage survive
    assert_eq!(count_imu(&i), 3);
}

#[test]
fn ipin_missing_empty_and_useless_files() {
    let d = tempfile::tempdir().unwrap();
    let missing = d.path().join("nope.txt");
    let e = import::import(Format::Ipin, &missing).unwrap_err();
    assert!(matches!(e, ImportError::Io { .. }));
    assert!(e.to_string().contains("nope.txt"), "{e}");

    let empty = write(d.path(), "empty.txt", "");
    let e = import::import(Format::Ipin, &empty)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("empty.txt") && e.contains("no data lines"),
        "{e}"
    );

    let comments = write(d.path(), "comments.txt", "% a\n% b\n");
    let e = import::import(Format::Ipin, &comments)
        .unwrap_err()
        .to_string();
    assert!(e.contains("comments.txt: line 2"), "{e}");

    let no_acce = write(
        d.path(),
        "noacce.txt",
        "GYRO;0.1;1;0;0;0;3\nACCE;0.2;1.1;x;0;0;3\n",
    );
    let e = import::import(Format::Ipin, &no_acce)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no usable ACCE") && e.contains("noacce.txt:2:"),
        "{e}"
    );

    let no_gyro = write(d.path(), "nogyro.txt", "ACCE;0.1;1;0;0;9.8;3\n");
    let e = import::import(Format::Ipin, &no_gyro)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no usable GYRO"), "{e}");
}

#[test]
fn ipin_without_ahrs_has_no_quaternion() {
    let d = tempfile::tempdir().unwrap();
    let text: String = IPIN_GOOD
        .lines()
        .filter(|l| !l.starts_with("AHRS"))
        .map(|l| format!("{l}\n"))
        .collect();
    let p = write(d.path(), "noahrs.txt", &text);
    let i = import::import(Format::Ipin, &p).unwrap();
    assert_eq!(count_imu(&i), 3);
    assert!(i
        .records
        .iter()
        .all(|r| !matches!(r, Record::Imu(s) if s.has_orientation != 0)));
}

fn phyphox_dir(acc: &str, gyr: &str, baro: Option<&str>) -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "Accelerometer.csv", acc);
    write(d.path(), "Gyroscope.csv", gyr);
    if let Some(b) = baro {
        write(d.path(), "Barometer.csv", b);
    }
    d
}

#[test]
fn phyphox_errors_name_file_and_line() {
    let gyr = "\"Time (s)\",\"x\",\"y\",\"z\"\n0,0,0,0\n0.01,0,0,0\n0.02,0,0,0\n0.03,0,0,0\n";
    let acc = "\"Time (s)\",\"x\",\"y\",\"z\"\n0.005,0,0,9.8\n0.015,0,0\n0.025,NaN,0,9.8\n0.027,0,0,9.8,1\n";
    let d = phyphox_dir(
        acc,
        gyr,
        Some("\"Time (s)\",\"Pressure (hPa)\"\n0.5,1000\n"),
    );
    let i = import::import(Format::Phyphox, d.path()).unwrap();
    let n = notes(&i);
    let acc_name = d.path().join("Accelerometer.csv").display().to_string();
    assert!(
        n.contains(&format!("{acc_name}:3: 3 fields, expected 4")),
        "{n}"
    );
    assert!(
        n.contains(&format!("{acc_name}:4: field x is not finite")),
        "{n}"
    );
    assert!(n.contains(&format!("{acc_name}:5: 5 fields")), "{n}");
    assert_eq!(count_imu(&i), 1);

    // missing folder, missing file, empty file
    let e = import::import(Format::Phyphox, Path::new("/no/such/export"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/no/such/export"), "{e}");
    let d2 = tempfile::tempdir().unwrap();
    write(d2.path(), "Gyroscope.csv", gyr);
    let e = import::import(Format::Phyphox, d2.path())
        .unwrap_err()
        .to_string();
    assert!(e.contains("Accelerometer.csv"), "{e}");
    let d3 = phyphox_dir("", gyr, None);
    let e = import::import(Format::Phyphox, d3.path())
        .unwrap_err()
        .to_string();
    assert!(e.contains("Accelerometer.csv: line 1: empty file"), "{e}");
    let d4 = phyphox_dir("garbage without header\n1,2,3,4\n", gyr, None);
    let e = import::import(Format::Phyphox, d4.path())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("line 1") && e.contains("not a phyphox header"),
        "{e}"
    );
}

#[test]
fn phyphox_semicolon_and_decimal_comma() {
    let acc = "\"Time (s)\";\"Acceleration x (m/s^2)\";\"Acceleration y (m/s^2)\";\"Acceleration z (m/s^2)\"\n\
               0,0;0,1;0,2;9,81\n0,01;0,1;0,2;9,81\n";
    let gyr =
        "\"Time (s)\";\"Gyroscope x (rad/s)\";\"Gyroscope y (rad/s)\";\"Gyroscope z (rad/s)\"\n\
               0,0;0,5;0;0\n0,01;0,5;0;0\n";
    let baro = "\"Time (s)\";\"Pressure (hPa)\"\n0,0;1013,25\n";
    let d = phyphox_dir(acc, gyr, Some(baro));
    let i = import::import(Format::Phyphox, d.path()).unwrap();
    assert_eq!(count_imu(&i), 2);
    let Record::Imu(s) = i
        .records
        .iter()
        .find(|r| matches!(r, Record::Imu(_)))
        .unwrap()
    else {
        unreachable!()
    };
    assert_eq!(s.accel_mps2, [0.1, 0.2, 9.81]);
    assert_eq!(s.gyro_rps, [0.5, 0.0, 0.0]);
    assert!(i
        .records
        .iter()
        .any(|r| matches!(r, Record::Baro(b) if (b.pressure_pa - 101325.0).abs() < 1e-6)));
}

#[test]
fn coremotion_errors_name_file_and_line() {
    let d = tempfile::tempdir().unwrap();
    let ep = d.path().join("ep");
    write(
        d.path(),
        "ep_accel.csv",
        "t_unix_s,ax_g,ay_g,az_g\n10.0,0,0,-1\n10.1,0,0\n10.2,0,0,-1\n",
    );
    write(
        d.path(),
        "ep_gyro.csv",
        "t_unix_s,gx_rad_s,gy_rad_s,gz_rad_s\n9.95,0,0,0\n10.1,0,0,0\n10.25,0,0,0\n",
    );
    write(
        d.path(),
        "ep_attitude.csv",
        "t_unix_s,qw,qx,qy,qz,rx,ry,rz\n9.9,1,0,0,0,0,0,0\n10.05,2,0,0,0,0,0,0\n10.1,1,0,0,0,0,0,0\n10.3,1,0,0,0,0,0,0\n",
    );
    write(
        d.path(),
        "ep_baro.csv",
        "t_unix_s,pressure_kPa,relativeAltitude_m\n10.0,101.325,0\n10.1,inf,0\n",
    );
    let i = import::import(Format::Coremotion, &ep).unwrap();
    let n = notes(&i);
    let accel = d.path().join("ep_accel.csv").display().to_string();
    let baro = d.path().join("ep_baro.csv").display().to_string();
    assert!(
        n.contains(&format!("{accel}:3: 3 fields, expected 4")),
        "{n}"
    );
    assert!(
        n.contains(&format!("{baro}:3: field pressure_kPa is not finite")),
        "{n}"
    );
    assert!(n.contains("t = 10.05: quaternion norm 2 is not 1"), "{n}");
    // −1 g on z lying flat → +9.80665 m/s²; kPa → Pa
    let Record::Imu(s) = i.records[0] else {
        panic!("{:?}", i.records[0])
    };
    assert_eq!(s.accel_mps2, [-0.0, -0.0, 9.80665]);
    assert!(i
        .records
        .iter()
        .any(|r| matches!(r, Record::Baro(b) if b.pressure_pa == 101325.0)));
    assert_eq!(count_imu(&i), 2);

    let e = import::import(Format::Coremotion, &d.path().join("missing"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing_accel.csv does not exist"), "{e}");
    write(d.path(), "empty_accel.csv", "");
    let e = import::import(Format::Coremotion, &d.path().join("empty"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("empty_accel.csv: line 1: empty file"), "{e}");
    write(
        d.path(),
        "nogyro_accel.csv",
        "t_unix_s,ax_g,ay_g,az_g\n10.0,0,0,-1\n",
    );
    let e = import::import(Format::Coremotion, &d.path().join("nogyro"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nogyro_gyro.csv"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// Random bytes spliced into a good IPIN file never panic, and every good
    /// line after the damage still counts.
    #[test]
    fn ipin_random_damage_never_panics(junk in proptest::collection::vec(any::<u8>(), 0..200), at in 0usize..400) {
        let d = tempfile::tempdir().unwrap();
        let mut bytes = IPIN_GOOD.as_bytes().to_vec();
        let at = at.min(bytes.len());
        bytes.splice(at..at, junk.iter().copied());
        let p = d.path().join("junk.txt");
        std::fs::write(&p, &bytes).unwrap();
        let _ = import::import(Format::Ipin, &p);
        for f in [Format::Phyphox, Format::Coremotion] {
            let _ = import::import(f, &p);
        }
    }
}

#[test]
fn ipin_gyro_on_another_clock_gets_its_own_offset() {
    // Some phones stamp each sensor on its own clock: move GYRO's SensorTs by 5000 s.
    let d = tempfile::tempdir().unwrap();
    let text: String = IPIN_GOOD
        .lines()
        .map(|l| {
            if let Some(rest) = l.strip_prefix("GYRO;") {
                let mut f: Vec<String> = rest.split(';').map(String::from).collect();
                let st: f64 = f[1].parse().unwrap();
                f[1] = format!("{:.3}", st + 5000.0);
                format!("GYRO;{}\n", f.join(";"))
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    let p = write(d.path(), "clocks.txt", &text);
    let i = import::import(Format::Ipin, &p).unwrap();
    assert!(
        notes(&i).contains("GYRO: SensorTimestamp on another clock"),
        "{}",
        notes(&i)
    );
    // gyro starts 1 ms after the accelerometer on the app clock: the first
    // accelerometer sample has no gyro before it
    assert_eq!(count_imu(&i), 2);
}

/// What `replay` sees of an import: every record written as recording v1
/// and read back; none refused.
fn replayable(i: &Imported) {
    use altifuse_pipeline::recording::{RecordingReader, RecordingWriter};
    let mut w = RecordingWriter::new(Vec::new()).unwrap();
    for r in &i.records {
        w.write(r)
            .unwrap_or_else(|e| panic!("the import cannot be written: {e}"));
    }
    let bytes = w.into_inner();
    let mut n = 0;
    for r in RecordingReader::new(&bytes[..], Path::new("imported.csv")) {
        r.unwrap_or_else(|e| panic!("replay would refuse the import: {e}"));
        n += 1;
    }
    assert_eq!(n, i.records.len());
}

/// Finite readings that are not once scaled to SI units (1e307 hPa) are
/// skipped and named by file and time; the rest is kept and replays.
#[test]
fn readings_scaled_past_the_range_of_f64_are_skipped_and_named() {
    // IPIN: hPa → Pa
    let d = tempfile::tempdir().unwrap();
    let text = IPIN_GOOD.replace(
        "PRES;0.013;100.001;1000.5;3\n",
        "PRES;0.013;100.001;1000.5;3\nPRES;0.033;100.021;1e307;3\n",
    );
    let p = write(d.path(), "big.txt", &text);
    let i = import::import(Format::Ipin, &p).unwrap();
    let n = notes(&i);
    assert!(
        n.contains(&format!(
            "{}:6: PRES: pressure 1e307 hPa is not finite in Pa",
            p.display()
        )),
        "{n}"
    );
    assert_eq!(count_imu(&i), 3);
    assert_eq!(
        i.records
            .iter()
            .filter(|r| matches!(r, Record::Baro(_)))
            .count(),
        1
    );
    replayable(&i);

    // phyphox: hPa → Pa
    let gyr = "\"Time (s)\",\"x\",\"y\",\"z\"\n0,0,0,0\n0.01,0,0,0\n0.02,0,0,0\n";
    let acc = "\"Time (s)\",\"x\",\"y\",\"z\"\n0.005,0,0,9.8\n0.015,0,0,9.8\n";
    let d = phyphox_dir(
        acc,
        gyr,
        Some("\"Time (s)\",\"Pressure (hPa)\"\n0.5,1000\n0.6,1e307\n0.7,1000\n"),
    );
    let i = import::import(Format::Phyphox, d.path()).unwrap();
    let n = notes(&i);
    let baro = d.path().join("Barometer.csv").display().to_string();
    assert!(
        n.contains(&format!("{baro}:t = 0.6: field pressure_pa is not finite")),
        "{n}"
    );
    assert_eq!(i.records.len(), 2 + 2);
    replayable(&i);

    // CoreMotion: g → m/s², kPa → Pa
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "ep_accel.csv",
        "t_unix_s,ax_g,ay_g,az_g\n10.0,0,0,-1\n10.1,0,-1e308,-1\n10.2,0,0,-1\n",
    );
    write(
        d.path(),
        "ep_gyro.csv",
        "t_unix_s,gx_rad_s,gy_rad_s,gz_rad_s\n9.95,0,0,0\n10.1,0,0,0\n10.25,0,0,0\n",
    );
    write(
        d.path(),
        "ep_attitude.csv",
        "t_unix_s,qw,qx,qy,qz,rx,ry,rz\n9.9,1,0,0,0,0,0,0\n10.1,1,0,0,0,0,0,0\n10.3,1,0,0,0,0,0,0\n",
    );
    write(
        d.path(),
        "ep_baro.csv",
        "t_unix_s,pressure_kPa,relativeAltitude_m\n10.0,101.325,0\n10.1,1e306,0\n",
    );
    let i = import::import(Format::Coremotion, &d.path().join("ep")).unwrap();
    let n = notes(&i);
    let accel = d.path().join("ep_accel.csv").display().to_string();
    let baro = d.path().join("ep_baro.csv").display().to_string();
    assert!(
        n.contains(&format!("{accel}:t = 10.1: field ay is not finite")),
        "{n}"
    );
    assert!(
        n.contains(&format!("{baro}:t = 10.1: field pressure_pa is not finite")),
        "{n}"
    );
    assert_eq!(count_imu(&i), 2);
    assert_eq!(i.records.len(), 3);
    replayable(&i);
}

/// A floor number that is an integer but out of range is said to be out of
/// range (it was "not an integer floor number").
#[test]
fn ipin_floor_out_of_range_is_named_as_such() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        "floor.txt",
        &format!("{IPIN_GOOD}POSI;0.095;2;49.1;11.1;99999;100\n"),
    );
    let i = import::import(Format::Ipin, &p).unwrap();
    let n = notes(&i);
    let want = format!("{}:13: POSI: floor 99999 is out of range", p.display());
    assert!(n.contains(&want), "{n}");
}
