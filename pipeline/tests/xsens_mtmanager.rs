//! The MT Manager text-export importer on files laid out like real exports
//! (MT Manager 4.x MTw export with TAB, zero-padded counters and empty
//! fields; 2022-style with NaN, a coordinate-system line and other delimiters).

use std::path::PathBuf;

use altifuse_pipeline::import::mtmanager;
use altifuse_pipeline::recording::Record;

fn write(dir: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
    let p = dir.path().join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn imu(r: &[Record]) -> Vec<altifuse_pipeline::wire::ImuSample> {
    r.iter()
        .filter_map(|r| {
            if let Record::Imu(s) = r {
                Some(*s)
            } else {
                None
            }
        })
        .collect()
}

fn baro(r: &[Record]) -> Vec<altifuse_pipeline::wire::BaroSample> {
    r.iter()
        .filter_map(|r| {
            if let Record::Baro(s) = r {
                Some(*s)
            } else {
                None
            }
        })
        .collect()
}

/// Rotation by `deg` about z, row-major.
fn rot_z(deg: f64) -> [f64; 9] {
    let (s, c) = deg.to_radians().sin_cos();
    [c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0]
}

#[test]
fn mt_manager_4x_tab_export_with_matrix_and_empty_fields() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = String::from(
        "// Start Time: Unknown\n// Update Rate: 100.0Hz\n// Filter Profile: human (46.1)\n\
         // Option Flags: AHS Disabled ICC Disabled \n// Firmware Version: 4.0.2\n",
    );
    let names = [
        "PacketCounter",
        "SampleTimeFine",
        "Year",
        "Month",
        "Day",
        "Second",
        "UTC_Nano",
        "UTC_Year",
        "UTC_Month",
        "UTC_Day",
        "UTC_Hour",
        "UTC_Minute",
        "UTC_Second",
        "UTC_Valid",
        "Acc_X",
        "Acc_Y",
        "Acc_Z",
        "Gyr_X",
        "Gyr_Y",
        "Gyr_Z",
        "Mat[1][1]",
        "Mat[2][1]",
        "Mat[3][1]",
        "Mat[1][2]",
        "Mat[2][2]",
        "Mat[3][2]",
        "Mat[1][3]",
        "Mat[2][3]",
        "Mat[3][3]",
    ];
    t.push_str(&names.join("\t"));
    t.push('\n');
    let m = rot_z(90.0);
    for k in 0..5 {
        let mut row = vec![format!("{:05}", 472 + k)];
        row.extend(std::iter::repeat_n(String::new(), 13));
        row.extend(
            ["0.102257", "4.888482", "-8.503300", "0.01", "-0.02", "0.03"].map(String::from),
        );
        // Column-major, as MT Manager writes it.
        for c in 0..3 {
            for r in 0..3 {
                row.push(format!("{:.6}", m[3 * r + c]));
            }
        }
        t.push_str(&row.join("\t"));
        t.push('\n');
    }
    // A truncated last line, as in real exports cut off by a crash.
    t.push_str("00477\t\t\t\t\n");
    let p = write(&dir, "MT_012005D6_009-001_00B421E6.txt", &t);
    let imp = mtmanager::import(&p).unwrap();
    let s = imu(&imp.records);
    assert_eq!(s.len(), 5);
    assert!((s[0].header.sensor_time_s - 4.72).abs() < 1e-12);
    assert!((s[4].header.sensor_time_s - 4.76).abs() < 1e-12);
    assert_eq!(s[0].accel_mps2, [0.102257, 4.888482, -8.5033]);
    assert_eq!(s[0].gyro_rps, [0.01, -0.02, 0.03]);
    assert_eq!(s[0].has_orientation, 1);
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let q = s[0].orientation_wxyz;
    for (a, b) in q.iter().zip([h, 0.0, 0.0, h]) {
        assert!((a - b).abs() < 1e-6, "{q:?}");
    }
    assert!(
        imp.notes
            .iter()
            .any(|n| n.contains("PacketCounter at 100 Hz on 6")),
        "{:?}",
        imp.notes
    );
    assert!(
        imp.notes.iter().any(|n| n.contains("1 rows with neither")),
        "{:?}",
        imp.notes
    );
}

#[test]
fn mt_manager_2022_export_with_nan_ned_quaternion_pressure_and_wrap() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = String::from(
        "// General information:\n//  MT Manager version: 2022.2.0\n// Device information:\n\
         //  DeviceId: 0x03880001\n// Device settings:\n// Coordinate system: NED\n",
    );
    t.push_str(
        "PacketCounter;SampleTimeFine;Quat_q0;Quat_q1;Quat_q2;Quat_q3;Acc_X;Acc_Y;Acc_Z;\
         Gyr_X;Gyr_Y;Gyr_Z;Pressure;Temperature\n",
    );
    // SampleTimeFine wraps at one day (864,000,000 ticks); pressure every other row.
    let ticks = [863_999_900u32, 863_999_950, 0, 50, 100];
    for (k, tick) in ticks.iter().enumerate() {
        let p = if k % 2 == 0 {
            format!("{}", 101_325 + k)
        } else {
            "NaN".into()
        };
        t.push_str(&format!(
            "{:05};{tick};1;0;0;0;0.1;0.2;-9.8;0;0;0.5;{p};25.5\n",
            65_534 + k as u32 - if k >= 2 { 65_536 } else { 0 }
        ));
    }
    let p = write(&dir, "export.txt", &t);
    let imp = mtmanager::import(&p).unwrap();
    let s = imu(&imp.records);
    let b = baro(&imp.records);
    assert_eq!((s.len(), b.len()), (5, 3));
    let t_expect = [86_399.99, 86_399.995, 86_400.0, 86_400.005, 86_400.01];
    for (x, e) in s.iter().zip(t_expect) {
        assert!(
            (x.header.sensor_time_s - e).abs() < 1e-9,
            "{}",
            x.header.sensor_time_s
        );
    }
    // NED identity → ENU: 180° about (1,1,0)/√2.
    let h = std::f64::consts::FRAC_1_SQRT_2;
    for (a, e) in s[0].orientation_wxyz.iter().zip([0.0, h, h, 0.0]) {
        assert!((a - e).abs() < 1e-12, "{:?}", s[0].orientation_wxyz);
    }
    assert_eq!(b[1].pressure_pa, 101_327.0);
    assert_eq!(b[1].temperature_c, 25.5);
    let ts: Vec<f64> = imp.records.iter().map(Record::t_s).collect();
    assert!(ts.windows(2).all(|w| w[0] <= w[1]));
    assert!(
        imp.notes.iter().any(|n| n.contains("from Ned to ENU")),
        "{:?}",
        imp.notes
    );
}

#[test]
fn hpa_pressure_is_normalised_and_comma_delimiter_detected() {
    let dir = tempfile::tempdir().unwrap();
    let t = "// Update Rate: 50Hz\nPacketCounter,Pressure\n1,1013.25\n2,1013.5\n";
    let imp = mtmanager::import(&write(&dir, "p.csv", t)).unwrap();
    let b = baro(&imp.records);
    assert_eq!(b.len(), 2);
    assert!((b[0].pressure_pa - 101_325.0).abs() < 1e-9);
    assert!((b[1].header.sensor_time_s - 0.04).abs() < 1e-12);
    assert!(b[0].temperature_c.is_nan());
    assert!(
        imp.notes.iter().any(|n| n.contains("hPa")),
        "{:?}",
        imp.notes
    );
}

#[test]
fn bad_rows_are_reported_by_line_and_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let t = "// Update Rate: 100.0Hz\nPacketCounter\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n\
             1\t0\t0\t9.8\t0\t0\t0\n\
             2\t0\tzero\t9.8\t0\t0\t0\n\
             3\t0\t0\t9.8\t0\t0\t0\t7\t8\n\
             4\t0\t0\t9.8\t0\t0\t0\n";
    let p = write(&dir, "bad.txt", t);
    let imp = mtmanager::import(&p).unwrap();
    assert_eq!(imu(&imp.records).len(), 2);
    assert!(
        imp.notes
            .iter()
            .any(|n| n.starts_with("line 4:") && n.contains("Acc_Y") && n.contains("zero")),
        "{:?}",
        imp.notes
    );
    assert!(
        imp.notes
            .iter()
            .any(|n| n.starts_with("line 5:") && n.contains("9 fields")),
        "{:?}",
        imp.notes
    );
    // Every row bad: an error naming the file and the first bad line.
    let p = write(&dir, "allbad.txt", "// Update Rate: 100.0Hz\nPacketCounter\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n1\tx\t0\t0\t0\t0\t0\n");
    let e = mtmanager::import(&p).unwrap_err().to_string();
    assert!(
        e.contains("allbad.txt") && e.contains("line 3") && e.contains("Acc_X"),
        "{e}"
    );
}

#[test]
fn unusable_files_fail_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("noheader.txt", "// Update Rate: 100Hz\n1\t2\t3\n", "line 2", "PacketCounter"),
        ("untimed.txt", "PacketCounter\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n1\t0\t0\t0\t0\t0\t0\n", "line 1", "Update Rate"),
        (
            // The layout of a real MTw export without gyroscope columns.
            "nogyro.txt",
            "// Update Rate: 100.0Hz\nPacketCounter\tSampleTimeFine\tAcc_X\tAcc_Y\tAcc_Z\tMat[1][1]\n00472\t\t0.1\t4.8\t-8.5\t1\n",
            "line 2",
            "Gyr_X/Y/Z",
        ),
        ("frame.txt", "// Coordinate system: XYZ\nPacketCounter\n", "line 1", "coordinate system"),
    ];
    for (name, text, line, what) in cases {
        let e = mtmanager::import(&write(&dir, name, text))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(name) && e.contains(line) && e.contains(what),
            "{name}: {e}"
        );
    }
    // A long non-ASCII field is quoted, cut on a character boundary.
    let long = "é".repeat(50);
    let p = write(
        &dir,
        "utf8.txt",
        &format!("// Update Rate: 100.0Hz\nPacketCounter\tPressure\n1\t{long}\n"),
    );
    let e = mtmanager::import(&p).unwrap_err().to_string();
    assert!(
        e.contains("line 3") && e.contains("Pressure") && e.contains(&"é".repeat(40)),
        "{e}"
    );
    let p = dir.path().join("binary.mtb");
    std::fs::write(&p, [b'/', b'/', b'\n', 0xFF, 0xFE, 0x00]).unwrap();
    let e = mtmanager::import(&p).unwrap_err().to_string();
    assert!(e.contains("line 2") && e.contains("UTF-8"), "{e}");
    let e = mtmanager::import(&dir.path().join("missing.txt"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.txt"), "{e}");
}

/// Rows that cannot be timed (SampleTimeFine empty, as MT Manager leaves it
/// when the time was not exported, and no `// Update Rate:` line) are said
/// to be the cause: the error used to say no row had a complete Acc/Gyr set.
#[test]
fn rows_without_a_time_are_named_as_the_cause() {
    let dir = tempfile::tempdir().unwrap();
    let header = "// Firmware Version: 4.0.2\nPacketCounter\tSampleTimeFine\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n";
    let row = |i: usize| format!("{i:05}\t\t0.1\t0.2\t9.8\t0\t0\t0\n");
    let text: String = std::iter::once(header.to_string())
        .chain((1..=2000).map(row))
        .collect();
    let e = mtmanager::import(&write(&dir, "notime.txt", &text))
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        format!(
            "{}: line 3: 2000 data rows, none with a time: SampleTimeFine is empty, and without a \
             `// Update Rate:` line PacketCounter cannot time a row",
            dir.path().join("notime.txt").display()
        )
    );
    // with a rate, PacketCounter times them
    let rated = format!("// Update Rate: 100.0Hz\n{text}");
    let imp = mtmanager::import(&write(&dir, "rated.txt", &rated)).unwrap();
    assert_eq!(imu(&imp.records).len(), 2000);
    // with a rate but no counter either
    let text = format!("// Update Rate: 100.0Hz\n{header}\t\t0.1\t0.2\t9.8\t0\t0\t0\n");
    let e = mtmanager::import(&write(&dir, "nocounter.txt", &text))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("line 4: 1 data rows, none with a time: neither SampleTimeFine nor PacketCounter has a value"),
        "{e}"
    );
    // untimed rows beside rows with nothing to record: both counted
    let text = format!("{header}{}00002\t1000\t\t\t\t\t\t\n", row(1));
    let e = mtmanager::import(&write(&dir, "both.txt", &text))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("line 3: 2 data rows: 1 without a time (")
            && e.contains("1 without a complete Acc/Gyr set or a Pressure value"),
        "{e}"
    );
    // rows with a time and nothing to record: as before
    let text = format!("{header}00001\t1000\t\t\t\t\t\t\n");
    let e = mtmanager::import(&write(&dir, "empty.txt", &text))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("line 2: 1 data rows, none with a complete Acc/Gyr set or a Pressure value"),
        "{e}"
    );
}

mod never_panics {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};

    fn token() -> impl Strategy<Value = String> {
        prop_oneof![
            Just("PacketCounter".to_string()),
            Just("SampleTimeFine".to_string()),
            Just("Acc_X".to_string()),
            Just("Acc_Y".to_string()),
            Just("Acc_Z".to_string()),
            Just("Gyr_X".to_string()),
            Just("Gyr_Y".to_string()),
            Just("Gyr_Z".to_string()),
            Just("Quat_q0".to_string()),
            Just("Mat[1][1]".to_string()),
            Just("Pressure".to_string()),
            Just("NaN".to_string()),
            Just(String::new()),
            Just("// Update Rate: 100.0Hz".to_string()),
            Just("// Coordinate system: NWU".to_string()),
            any::<i64>().prop_map(|v| v.to_string()),
            any::<u64>().prop_map(|v| v.to_string()),
            Just("1e300".to_string()),
            any::<f64>().prop_map(|v| v.to_string()),
            "[ -~é]{0,12}",
        ]
    }

    proptest! {
        #![proptest_config(Config {
            cases: 256,
            rng_seed: RngSeed::Fixed(0x05EE_D3D7),
            failure_persistence: None,
            ..Config::default()
        })]

        #[test]
        fn random_exports_never_panic(
            lines in prop::collection::vec(
                (prop::collection::vec(token(), 0..10), prop_oneof![Just('\t'), Just(','), Just(';')]),
                0..20
            )
        ) {
            let text: String = lines
                .iter()
                .map(|(t, d)| t.join(&d.to_string()) + "\n")
                .collect();
            let dir = tempfile::tempdir().unwrap();
            let p = write(&dir, "fuzz.txt", &text);
            if let Ok(imp) = mtmanager::import(&p) {
                let ts: Vec<f64> = imp.records.iter().map(Record::t_s).collect();
                prop_assert!(ts.windows(2).all(|w| w[0] <= w[1]));
                prop_assert!(ts.iter().all(|t| t.is_finite()));
            }
        }
    }
}

/// A byte that is not UTF-8 in a text export costs its row, not the file
/// (a Latin-1 `// Operator: Müller` line, or a flipped byte in a data row,
/// rejected the whole export as "not UTF-8 text"); a binary file is still
/// refused with the .mtb hint.
#[test]
fn a_stray_byte_costs_its_row_not_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let header = b"// Update Rate: 100.0Hz\n// Operator: M\xfcller\n\
                   PacketCounter\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n";
    let mut text = header.to_vec();
    for k in 1..=4 {
        text.extend_from_slice(format!("{k}\t0\t0\t9.8\t0\t0\t0\n").as_bytes());
    }
    let p = dir.path().join("latin1.txt");
    std::fs::write(&p, &text).unwrap();
    let imp = mtmanager::import(&p).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(imu(&imp.records).len(), 4);

    // a flipped byte on line 5 (row 2): that row goes, named
    let at = text.len() - 3 * "k\t0\t0\t9.8\t0\t0\t0\n".len() + 6;
    assert_eq!(&text[at..at + 3], b"9.8");
    text[at + 1] = 0xAE;
    std::fs::write(&p, &text).unwrap();
    let imp = mtmanager::import(&p).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(imu(&imp.records).len(), 3);
    assert!(
        imp.notes
            .iter()
            .any(|n| n.starts_with("line 5:") && n.contains("Acc_Z")),
        "{:?}",
        imp.notes
    );

    // a real Xbus capture (what an .mtb log holds) is refused with the hint
    let bin = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/xsens-xbus/1/output.bin"
    );
    let e = mtmanager::import(std::path::Path::new(bin))
        .unwrap_err()
        .to_string();
    assert!(e.contains("not UTF-8 text") && e.contains(".mtb"), "{e}");
}

/// One wrong SampleTimeFine costs its row, named, as in the other
/// importers: the sample was moved to the time it claimed (#200 written at
/// 8.0 s, next to #700).
#[test]
fn a_wrong_sample_time_fine_costs_its_row() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::from(
        "// Update Rate: 100.0Hz\nPacketCounter\tSampleTimeFine\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\tPressure\n",
    );
    for k in 0..1000u32 {
        let fine = 10000 + 100 * k + if k == 200 { 50000 } else { 0 };
        text.push_str(&format!("{k:05}\t{fine}\t{k}\t0\t9.8\t0\t0\t0\t\n"));
        if k == 500 {
            // a barometer-only row 50 ticks before the IMU row above it: its
            // own stream, kept
            text.push_str(&format!("{k:05}\t{}\t\t\t\t\t\t\t1013.25\n", fine - 50));
        }
    }
    let p = write(&dir, "jump.txt", &text);
    let imp = mtmanager::import(&p).unwrap();
    let s = imu(&imp.records);
    let acc_x: Vec<f64> = s.iter().map(|s| s.accel_mps2[0]).collect();
    let want: Vec<f64> = (0..1000).filter(|&k| k != 200).map(f64::from).collect();
    assert_eq!(acc_x, want);
    assert!(s
        .windows(2)
        .all(|w| w[1].header.sensor_time_s > w[0].header.sensor_time_s));
    let b = baro(&imp.records);
    assert_eq!(b.len(), 1);
    assert!((b[0].header.sensor_time_s - 5.995).abs() < 1e-9);
    // row #200 is line 203: named (by the clock's check against
    // PacketCounter, which comes first, or else as not advancing)
    assert!(
        imp.notes.iter().any(|n| n.starts_with("line 203:")
            && (n.contains("does not follow the rows before it")
                || n.contains("does not advance"))),
        "{:?}",
        imp.notes
    );
    assert!(
        imp.notes
            .iter()
            .any(|n| n.contains("1 rows skipped as bad")),
        "{:?}",
        imp.notes
    );
}

#[test]
fn a_reading_scaled_past_the_range_of_f64_is_a_bad_row() {
    // 1e307 hPa is a finite number; in Pa it is not
    let dir = tempfile::tempdir().unwrap();
    let t = "// Update Rate: 50Hz\nPacketCounter,Pressure\n1,1013.25\n2,1e307\n3,1013.5\n";
    let imp = mtmanager::import(&write(&dir, "p.csv", t)).unwrap();
    assert_eq!(baro(&imp.records).len(), 2);
    assert!(
        imp.notes
            .iter()
            .any(|n| n.starts_with("line 4:") && n.contains("field pressure_pa is not finite")),
        "{:?}",
        imp.notes
    );
}

/// A row with too few fields is named (it was only counted), and a line of
/// delimiters only is counted (it was passed over unsaid).
#[test]
fn short_and_empty_rows_are_named_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let t = "// Update Rate: 100.0Hz\nPacketCounter\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n\
             1\t0\t0\t9.8\t0\t0\t0\n\
             2\t0\t0\n\
             \t\t\t\t\t\t\n\
             4\t0\t0\t9.8\t0\t0\t0\n";
    let imp = mtmanager::import(&write(&dir, "short.txt", t)).unwrap();
    assert_eq!(imu(&imp.records).len(), 2);
    let n = imp.notes.join("\n");
    assert!(
        n.contains("1 rows with neither a complete Acc/Gyr set nor a Pressure value were not used (first: line 4, which has 3 of the header's 7 fields)"),
        "{n}"
    );
    assert!(
        n.contains("1 rows without a timestamp were not used"),
        "{n}"
    );
    assert!(n.contains("4 data rows"), "{n}");
}

#[test]
fn one_wild_sample_time_is_a_bad_row_not_a_day_shift() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = String::from(
        "// Update Rate: 100.0Hz\nPacketCounter\tSampleTimeFine\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n",
    );
    for k in 0..20u32 {
        let tick = 1000 + 100 * k + if k == 10 { 800_000_000 } else { 0 };
        t.push_str(&format!("{k}\t{tick}\t0\t0\t9.8\t0\t0\t0\n"));
    }
    let imp = mtmanager::import(&write(&dir, "glitch.txt", &t)).unwrap();
    let got: Vec<f64> = imu(&imp.records)
        .iter()
        .map(|s| s.header.sensor_time_s)
        .collect();
    let want: Vec<f64> = (0..20u32)
        .filter(|k| *k != 10)
        .map(|k| (1000 + 100 * k) as f64 / 10_000.0)
        .collect();
    assert_eq!(got, want, "{:?}", imp.notes);
    assert!(
        imp.notes.iter().any(|n| n.starts_with("line 13:")
            && n.contains("SampleTimeFine 800002000 does not follow the rows before it")),
        "{:?}",
        imp.notes
    );
}
