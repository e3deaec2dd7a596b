//! Legacy MTData (0x32) through the xbus importer: the layout comes from
//! the Configuration message (0x0D) earlier in the capture.

use altifuse_pipeline::import::xbus;
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::xsens::frame::{frame, mid};
use altifuse_pipeline::xsens::legacy::mode;
use altifuse_pipeline::xsens::Precision;

fn configuration(period: u16, output_mode: u16, settings: u32) -> Vec<u8> {
    let mut c = vec![0u8; 118];
    c[0..4].copy_from_slice(&0x0050_0001u32.to_be_bytes());
    c[4..6].copy_from_slice(&period.to_be_bytes());
    c[104..106].copy_from_slice(&output_mode.to_be_bytes());
    c[106..110].copy_from_slice(&settings.to_be_bytes());
    c
}

#[test]
fn legacy_capture_with_configuration_header() {
    // 200 Hz (576/115200 s), raw GPS (pressure) + calibrated + quaternion, sample counter, float32.
    let mut capture = frame(
        mid::CONFIGURATION,
        &configuration(
            576,
            mode::RAW_GPS | mode::CALIBRATED | mode::ORIENTATION,
            0x1,
        ),
    );
    for k in 0u16..12 {
        let mut d = vec![0u8; 44];
        // A new pressure sample every 4 packets: its age restarts at 0.
        let press = 50_000 + k / 4;
        d[0..2].copy_from_slice(&press.to_be_bytes());
        d[2] = (k % 4) as u8;
        for v in [
            0.1, 0.2, 9.8, 0.01, 0.02, 0.03, 0.4, 0.5, 0.6, 1.0, 0.0, 0.0, 0.0,
        ] {
            Precision::Float32.write(v, &mut d);
        }
        d.extend_from_slice(&(65_530u16.wrapping_add(k)).to_be_bytes());
        capture.extend(frame(mid::MTDATA, &d));
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("legacy.bin");
    std::fs::write(&p, &capture).unwrap();
    let imp = xbus::import(&p).unwrap();
    let imu: Vec<_> = imp
        .records
        .iter()
        .filter_map(|r| {
            if let Record::Imu(s) = r {
                Some(*s)
            } else {
                None
            }
        })
        .collect();
    let baro: Vec<_> = imp
        .records
        .iter()
        .filter_map(|r| {
            if let Record::Baro(s) = r {
                Some(*s)
            } else {
                None
            }
        })
        .collect();
    assert_eq!(imu.len(), 12);
    assert_eq!(baro.len(), 3, "one record per new pressure sample");
    assert_eq!(baro[0].pressure_pa, 100_000.0, "2 Pa per LSB");
    assert_eq!(baro[2].pressure_pa, 100_004.0);
    // The sample counter unwraps across 65535 → 0 at 5 ms a count.
    for w in imu.windows(2) {
        let dt = w[1].header.sensor_time_s - w[0].header.sensor_time_s;
        assert!((dt - 0.005).abs() < 1e-9, "{dt}");
    }
    // Mk IV legacy orientation is NWU: identity there is +90° about z in ENU.
    let h = std::f64::consts::FRAC_1_SQRT_2;
    for (a, e) in imu[0].orientation_wxyz.iter().zip([h, 0.0, 0.0, h]) {
        assert!((a - e).abs() < 1e-7, "{:?}", imu[0].orientation_wxyz);
    }
    assert!(
        !imp.notes.iter().any(|n| n.contains("factory-default")),
        "{:?}",
        imp.notes
    );
    assert!(imp.notes[1].contains("12 legacy MTData"), "{:?}", imp.notes);
}

#[test]
fn legacy_capture_without_configuration_uses_the_factory_layout_and_says_so() {
    let mut capture = Vec::new();
    for k in 0u16..3 {
        let mut d = Vec::new();
        for v in [
            0.0, 0.0, 9.8, 0.0, 0.0, 0.0, 0.3, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0,
        ] {
            Precision::Float32.write(v, &mut d);
        }
        d.extend_from_slice(&k.to_be_bytes());
        capture.extend(frame(mid::MTDATA, &d));
    }
    // A message that does not fit the layout is reported by byte offset.
    capture.extend(frame(mid::MTDATA, &[1, 2, 3]));
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("legacy.bin");
    std::fs::write(&p, &capture).unwrap();
    let imp = xbus::import(&p).unwrap();
    assert_eq!(imp.records.len(), 3);
    assert!(
        (imp.records[1].t_s() - 0.01).abs() < 1e-12,
        "100 Hz default period"
    );
    assert!(
        imp.notes.iter().any(|n| n.contains("factory-default")),
        "{:?}",
        imp.notes
    );
    let off = 3 * 59;
    assert!(
        imp.notes
            .iter()
            .any(|n| n.starts_with(&format!("byte {off}:")) && n.contains("layout needs 54")),
        "{:?}",
        imp.notes
    );
}
