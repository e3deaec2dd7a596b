//! The IIO source against a fake sysfs tree and a fake buffer file.

use std::path::Path;

use altifuse_pipeline::config::IioConfig;
use altifuse_pipeline::iio::sysfs::{find, list_devices};
use altifuse_pipeline::iio::{source::read_layout, IioSource, Kind};
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::source::SampleSource;

fn put(dir: &Path, rel: &str, text: &str) {
    let p = dir.join(rel);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, text).unwrap();
}

const ACC_SCALE: f64 = 0.000598550;
const GYR_SCALE: f64 = 0.000152716;

/// An IMU like st_lsm6dsx (accel + gyro, one buffer, s16 + s64 timestamp)
/// as iio:device0 and an LPS22HB barometer (direct mode) as iio:device1.
fn fake_tree(root: &Path, with_buffer: bool) {
    let d0 = root.join("sys/iio:device0");
    put(&d0, "name", "lsm6dsx\n");
    put(&d0, "in_accel_scale", "0.000598550\n");
    put(&d0, "in_anglvel_scale", "0.000152716\n");
    put(&d0, "sampling_frequency", "104\n");
    for (i, a) in ["x", "y", "z"].iter().enumerate() {
        put(
            &d0,
            &format!("in_accel_{a}_raw"),
            &format!("{}\n", [100, -200, 16384][i]),
        );
        put(
            &d0,
            &format!("in_anglvel_{a}_raw"),
            &format!("{}\n", [10, 20, -30][i]),
        );
    }
    put(&d0, "in_anglvel_z_offset", "5\n"); // per-axis offset beats the shared one
    if with_buffer {
        put(&d0, "current_timestamp_clock", "realtime\n");
        put(&d0, "buffer/enable", "0\n");
        put(&d0, "buffer/length", "128\n");
        for (i, c) in [
            "accel_x",
            "accel_y",
            "accel_z",
            "anglvel_x",
            "anglvel_y",
            "anglvel_z",
        ]
        .iter()
        .enumerate()
        {
            put(&d0, &format!("scan_elements/in_{c}_en"), "0\n");
            put(
                &d0,
                &format!("scan_elements/in_{c}_index"),
                &format!("{i}\n"),
            );
            put(&d0, &format!("scan_elements/in_{c}_type"), "le:s16/16>>0\n");
        }
        put(&d0, "scan_elements/in_timestamp_en", "0\n");
        put(&d0, "scan_elements/in_timestamp_index", "6\n");
        put(&d0, "scan_elements/in_timestamp_type", "le:s64/64>>0\n");
    }
    let d1 = root.join("sys/iio:device1");
    put(&d1, "name", "lps22hb\n");
    put(&d1, "in_pressure_raw", "4150272\n");
    put(&d1, "in_pressure_scale", "0.000024414\n");
    put(&d1, "in_temp_raw", "2500\n");
    put(&d1, "in_temp_scale", "10\n"); // 100 LSB/°C → 10 m°C per LSB
    put(root, "sys/not-a-device/name", "x\n");
    put(root, "sys/trigger0/name", "lsm6dsx-trigger\n");
    std::fs::create_dir_all(root.join("dev")).unwrap();
}

fn cfg(root: &Path) -> IioConfig {
    IioConfig {
        sysfs_root: root.join("sys").display().to_string(),
        dev_dir: root.join("dev").display().to_string(),
        ..IioConfig::default()
    }
}

/// One 24-byte scan: 6 × s16 at 0..12, padding to 16, s64 timestamp at 16.
fn scan(a: [i16; 3], g: [i16; 3], t_ns: i64) -> Vec<u8> {
    let mut v = Vec::with_capacity(24);
    for x in a.iter().chain(&g) {
        v.extend_from_slice(&x.to_le_bytes());
    }
    v.extend_from_slice(&[0xAA; 4]); // padding is ignored
    v.extend_from_slice(&t_ns.to_le_bytes());
    v
}

#[test]
fn discovery_by_name_and_by_capability() {
    let d = tempfile::tempdir().unwrap();
    fake_tree(d.path(), true);
    let root = d.path().join("sys");
    let devs = list_devices(&root).unwrap();
    assert_eq!(
        devs.iter().map(|d| d.name.as_str()).collect::<Vec<_>>(),
        ["lsm6dsx", "lps22hb"]
    );
    assert_eq!(find(&root, Kind::Accel, "").unwrap().name, "lsm6dsx");
    assert_eq!(find(&root, Kind::Gyro, "lsm6dsx").unwrap().number, 0);
    assert_eq!(find(&root, Kind::Pressure, "").unwrap().name, "lps22hb");
    let e = find(&root, Kind::Pressure, "bmp280")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no pressure sensor named \"bmp280\"")
            && e.contains("iio:device1 = \"lps22hb\""),
        "{e}"
    );
    let e = find(&d.path().join("nope"), Kind::Accel, "")
        .unwrap_err()
        .to_string();
    assert!(e.contains("nope") && e.contains("cannot list"), "{e}");
    let dev = find(&root, Kind::Gyro, "").unwrap();
    assert_eq!(dev.conversion("anglvel_z").unwrap(), (GYR_SCALE, 5.0));
    assert_eq!(dev.conversion("anglvel_x").unwrap(), (GYR_SCALE, 0.0));
}

#[test]
fn buffered_capture_decodes_the_fake_buffer() {
    let d = tempfile::tempdir().unwrap();
    fake_tree(d.path(), true);
    let mut bytes = Vec::new();
    let n = 300; // more than one read's worth (64 scans)
    for i in 0..n {
        let k = i as i16;
        bytes.extend(scan(
            [k, -k, 16384],
            [10 * k, 0, -1],
            1_000_000_000 + i as i64 * 5_000_000,
        ));
    }
    bytes.extend_from_slice(&[1, 2, 3, 4, 5]); // an incomplete scan at the end
    std::fs::write(d.path().join("dev/iio:device0"), &bytes).unwrap();

    let mut c = cfg(d.path());
    c.pressure_rate_hz = 0.001; // one pressure sample, at the start
    let mut src = IioSource::open(&c).unwrap();
    assert!(!src.needs_pacing());
    let desc = src.describe();
    assert!(
        desc.contains("buffered from")
            && desc.contains("24 bytes a scan")
            && desc.contains("lps22hb"),
        "{desc}"
    );
    // the source configured the buffer through sysfs
    let s0 = d.path().join("sys/iio:device0");
    for c in ["accel_x", "anglvel_z", "timestamp"] {
        assert_eq!(
            std::fs::read_to_string(s0.join(format!("scan_elements/in_{c}_en"))).unwrap(),
            "1"
        );
    }
    assert_eq!(
        std::fs::read_to_string(s0.join("buffer/enable")).unwrap(),
        "1"
    );
    assert_eq!(
        std::fs::read_to_string(s0.join("buffer/length")).unwrap(),
        "256"
    );
    assert_eq!(
        std::fs::read_to_string(s0.join("sampling_frequency")).unwrap(),
        "200"
    );
    assert_eq!(
        std::fs::read_to_string(s0.join("current_timestamp_clock")).unwrap(),
        "monotonic"
    );

    let mut imu = Vec::new();
    let mut baro = Vec::new();
    while let Some(r) = src.next_record().unwrap() {
        match r {
            Record::Imu(s) => imu.push(s),
            Record::Baro(b) => baro.push(b),
            other => panic!("{other:?}"),
        }
    }
    assert_eq!(imu.len(), n);
    assert_eq!(src.trailing_bytes, 5);
    for (i, s) in imu.iter().enumerate() {
        let k = i as f64;
        assert!((s.header.sensor_time_s - (1.0 + k * 0.005)).abs() < 1e-12);
        assert_eq!(
            s.accel_mps2,
            [k * ACC_SCALE, -k * ACC_SCALE, 16384.0 * ACC_SCALE]
        );
        assert_eq!(
            s.gyro_rps,
            [10.0 * k * GYR_SCALE, 0.0, (-1.0 + 5.0) * GYR_SCALE]
        );
        assert_eq!(s.has_orientation, 0);
        assert!(s.header.acquired_ns > 0);
    }
    assert!((imu[0].accel_mps2[2] - 9.8067).abs() < 1e-3);
    // LPS22HB: 4150272 × 0.000024414 kPa = 101324.7 Pa; 2500 × 10 m°C = 25 °C
    assert_eq!(baro.len(), 1);
    assert!(
        (baro[0].pressure_pa - 101_324.7).abs() < 0.1,
        "{}",
        baro[0].pressure_pa
    );
    assert!((baro[0].temperature_c - 25.0).abs() < 1e-9);
    drop(src);
    assert_eq!(
        std::fs::read_to_string(s0.join("buffer/enable")).unwrap(),
        "0"
    );
}

#[test]
fn layout_is_read_from_scan_elements() {
    let d = tempfile::tempdir().unwrap();
    fake_tree(d.path(), true);
    let s0 = d.path().join("sys/iio:device0/scan_elements");
    for c in ["accel_x", "accel_y", "accel_z", "timestamp"] {
        std::fs::write(s0.join(format!("in_{c}_en")), "1\n").unwrap();
    }
    std::fs::write(s0.join("in_timestamp_index"), "3\n").unwrap();
    let dev = find(&d.path().join("sys"), Kind::Accel, "").unwrap();
    let l = read_layout(&dev).unwrap();
    let names: Vec<(&str, usize)> = l
        .elements
        .iter()
        .map(|e| (e.name.as_str(), e.offset))
        .collect();
    assert_eq!(
        names,
        [
            ("accel_x", 0),
            ("accel_y", 2),
            ("accel_z", 4),
            ("timestamp", 8)
        ]
    );
    assert_eq!(l.scan_bytes, 16);
    // a broken type names its file
    std::fs::write(s0.join("in_accel_y_type"), "le:s16/16\n").unwrap();
    let e = read_layout(&dev).unwrap_err().to_string();
    assert!(
        e.contains("in_accel_y_type") && e.contains(">>SHIFT"),
        "{e}"
    );
}

#[test]
fn polled_fallback_without_a_buffer() {
    let d = tempfile::tempdir().unwrap();
    fake_tree(d.path(), false);
    let mut c = cfg(d.path());
    c.imu_rate_hz = 500.0;
    c.pressure_device = "none".into();
    let mut src = IioSource::open(&c).unwrap();
    let desc = src.describe();
    assert!(
        desc.contains("polled from sysfs at 500 Hz (no buffer)") && desc.contains("no barometer"),
        "{desc}"
    );
    let mut last = f64::NEG_INFINITY;
    for i in 0..5 {
        let Some(Record::Imu(s)) = src.next_record().unwrap() else {
            panic!()
        };
        assert_eq!(
            s.accel_mps2,
            [100.0 * ACC_SCALE, -200.0 * ACC_SCALE, 16384.0 * ACC_SCALE]
        );
        assert_eq!(
            s.gyro_rps,
            [
                10.0 * GYR_SCALE,
                20.0 * GYR_SCALE,
                (-30.0 + 5.0) * GYR_SCALE
            ]
        );
        assert!(s.header.sensor_time_s > last, "sample {i}");
        last = s.header.sensor_time_s;
        // the sysfs value changes between polls
        std::fs::write(d.path().join("sys/iio:device0/in_accel_x_raw"), "100\n").unwrap();
    }
    // buffered = false forces polling even with a buffer
    let d2 = tempfile::tempdir().unwrap();
    fake_tree(d2.path(), true);
    let mut c2 = cfg(d2.path());
    c2.buffered = false;
    c2.pressure_device = "lps22hb".into();
    let src = IioSource::open(&c2).unwrap();
    assert!(
        src.describe()
            .contains("polled from sysfs at 200 Hz, baro lps22hb"),
        "{}",
        src.describe()
    );
}

#[test]
fn clear_errors() {
    let d = tempfile::tempdir().unwrap();
    fake_tree(d.path(), true);
    // buffered, but the character device is missing
    let e = IioSource::open(&cfg(d.path())).err().unwrap().to_string();
    assert!(
        e.contains("dev/iio:device0") && e.contains("cannot open the buffer"),
        "{e}"
    );
    // an unreadable number in a channel names the file
    let d2 = tempfile::tempdir().unwrap();
    fake_tree(d2.path(), false);
    std::fs::write(d2.path().join("sys/iio:device0/in_accel_scale"), "abc\n").unwrap();
    let e = IioSource::open(&cfg(d2.path())).err().unwrap().to_string();
    assert!(
        e.contains("in_accel_scale") && e.contains("not a number"),
        "{e}"
    );
    // no accelerometer at all
    let d3 = tempfile::tempdir().unwrap();
    put(d3.path(), "sys/iio:device0/name", "lps22hb\n");
    put(d3.path(), "sys/iio:device0/in_pressure_input", "101.3\n");
    let e = IioSource::open(&cfg(d3.path())).err().unwrap().to_string();
    assert!(
        e.contains("no accelerometer found") && e.contains("lps22hb"),
        "{e}"
    );
    // one axis missing: named by its usual file (it used to name the
    // `_input` file, which a raw driver never has)
    let d4 = tempfile::tempdir().unwrap();
    fake_tree(d4.path(), false);
    std::fs::remove_file(d4.path().join("sys/iio:device0/in_accel_z_raw")).unwrap();
    let e = IioSource::open(&cfg(d4.path())).err().unwrap().to_string();
    assert!(
        e.contains("in_accel_z_raw") && e.contains("no accel_z channel"),
        "{e}"
    );
    // bad config is named
    let mut c = cfg(d.path());
    c.imu_rate_hz = 0.0;
    let e = IioSource::open(&c).err().unwrap().to_string();
    assert!(e.contains("source.iio.imu_rate_hz"), "{e}");
}

/// A device with its own buffer holding the x, y, z channels of `chan`
/// (s16) and a timestamp: 6 bytes, padding to 8, timestamp at 8 → 16 bytes.
fn buffered_dev(root: &Path, n: u32, name: &str, chan: &str, scale: f64) {
    let d = root.join(format!("sys/iio:device{n}"));
    put(&d, "name", &format!("{name}\n"));
    put(&d, &format!("in_{chan}_scale"), &format!("{scale}\n"));
    put(&d, "buffer/enable", "0\n");
    for (i, a) in ["x", "y", "z"].iter().enumerate() {
        put(&d, &format!("in_{chan}_{a}_raw"), "0\n");
        put(&d, &format!("scan_elements/in_{chan}_{a}_en"), "0\n");
        put(
            &d,
            &format!("scan_elements/in_{chan}_{a}_index"),
            &format!("{i}\n"),
        );
        put(
            &d,
            &format!("scan_elements/in_{chan}_{a}_type"),
            "be:s16/16>>0\n",
        );
    }
    put(&d, "scan_elements/in_timestamp_en", "0\n");
    put(&d, "scan_elements/in_timestamp_index", "3\n");
    put(&d, "scan_elements/in_timestamp_type", "le:s64/64>>0\n");
}

fn scan16(v: [i16; 3], t_ns: i64) -> Vec<u8> {
    let mut out = Vec::with_capacity(16);
    for x in v {
        out.extend_from_slice(&x.to_be_bytes());
    }
    out.extend_from_slice(&[0, 0]);
    out.extend_from_slice(&t_ns.to_le_bytes());
    out
}

#[test]
fn separate_accel_and_gyro_devices_are_paired_by_time() {
    // st_lsm6dsx exposes accel and gyro as two IIO devices with their own buffers.
    let d = tempfile::tempdir().unwrap();
    let root = d.path();
    buffered_dev(root, 0, "lsm6dsx_accel", "accel", ACC_SCALE);
    buffered_dev(root, 1, "lsm6dsx_gyro", "anglvel", GYR_SCALE);
    std::fs::create_dir_all(root.join("dev")).unwrap();
    // accel at 100 Hz from t = 0; gyro at 200 Hz from t = 2.5 ms, its x
    // channel counting up, so the interpolated value is known exactly
    let (na, ng) = (150, 290);
    let acc: Vec<u8> = (0..na)
        .flat_map(|i| scan16([i as i16, 0, 16384], i as i64 * 10_000_000))
        .collect();
    let gyr: Vec<u8> = (0..ng)
        .flat_map(|i| scan16([i as i16, 7, 0], 2_500_000 + i as i64 * 5_000_000))
        .collect();
    std::fs::write(root.join("dev/iio:device0"), acc).unwrap();
    std::fs::write(root.join("dev/iio:device1"), gyr).unwrap();
    let mut c = cfg(root);
    c.pressure_device = "none".into();
    c.accel_device = "lsm6dsx_accel".into();
    c.gyro_device = "lsm6dsx_gyro".into();
    let mut src = IioSource::open(&c).unwrap();
    assert!(
        src.describe().contains("gyro lsm6dsx_gyro"),
        "{}",
        src.describe()
    );
    let mut imu = Vec::new();
    while let Some(r) = src.next_record().unwrap() {
        let Record::Imu(s) = r else { panic!("{r:?}") };
        imu.push(s);
    }
    // accel t = 0 is before the first gyro scan; the last gyro is at
    // 1.4475 s, so accel 1.45 … 1.49 have no gyro after them
    assert_eq!(src.dropped_without_gyro, 1 + 5);
    assert_eq!(imu.len(), na - 6);
    for s in &imu {
        let t = s.header.sensor_time_s;
        let want_raw = (t - 0.0025) / 0.005;
        assert!(
            (s.gyro_rps[0] / GYR_SCALE - want_raw).abs() < 1e-6,
            "t {t}: {}",
            s.gyro_rps[0] / GYR_SCALE
        );
        assert!((s.gyro_rps[1] / GYR_SCALE - 7.0).abs() < 1e-9);
        assert!((s.accel_mps2[0] / ACC_SCALE - (t / 0.01).round()).abs() < 1e-6);
    }
    let ts: Vec<f64> = imu.iter().map(|s| s.header.sensor_time_s).collect();
    assert!(ts.windows(2).all(|w| w[1] > w[0]));
}

#[test]
fn processed_pressure_input_in_kpa_and_milli_celsius() {
    // dps310 / bmp280 style: already processed `_input` files
    let d = tempfile::tempdir().unwrap();
    fake_tree(d.path(), false);
    let d1 = d.path().join("sys/iio:device1");
    for f in [
        "in_pressure_raw",
        "in_pressure_scale",
        "in_temp_raw",
        "in_temp_scale",
    ] {
        std::fs::remove_file(d1.join(f)).unwrap();
    }
    put(&d1, "name", "dps310\n");
    put(&d1, "in_pressure_input", "98.765432\n");
    put(&d1, "in_temp_input", "23456\n");
    let mut c = cfg(d.path());
    c.imu_rate_hz = 1000.0;
    let mut src = IioSource::open(&c).unwrap();
    let mut got = None;
    for _ in 0..20 {
        if let Some(Record::Baro(b)) = src.next_record().unwrap() {
            got = Some(b);
            break;
        }
    }
    let b = got.expect("a pressure sample");
    assert!(
        (b.pressure_pa - 98_765.432).abs() < 1e-6,
        "{}",
        b.pressure_pa
    );
    assert!((b.temperature_c - 23.456).abs() < 1e-9);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(32))]
    /// Any bytes in the buffer file decode to whole scans without a panic.
    #[test]
    fn random_buffer_bytes_never_panic(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..2000)) {
        let d = tempfile::tempdir().unwrap();
        fake_tree(d.path(), true);
        std::fs::write(d.path().join("dev/iio:device0"), &bytes).unwrap();
        let mut c = cfg(d.path());
        c.pressure_device = "none".into();
        let mut src = IioSource::open(&c).unwrap();
        let mut n = 0;
        while let Some(r) = src.next_record().unwrap() {
            proptest::prop_assert!(matches!(r, Record::Imu(_)));
            n += 1;
        }
        proptest::prop_assert_eq!(n, bytes.len() / 24);
        proptest::prop_assert_eq!(src.trailing_bytes, bytes.len() % 24);
    }
}

#[test]
fn buffer_node_named_by_uevent() {
    let d = tempfile::tempdir().unwrap();
    fake_tree(d.path(), true);
    put(
        &d.path().join("sys/iio:device0"),
        "uevent",
        "MAJOR=241\nMINOR=0\nDEVNAME=iio/imu0\nDEVTYPE=iio_device\n",
    );
    std::fs::create_dir_all(d.path().join("dev/iio")).unwrap();
    std::fs::write(d.path().join("dev/iio/imu0"), scan([1, 2, 3], [4, 5, 6], 7)).unwrap();
    let mut c = cfg(d.path());
    c.pressure_device = "none".into();
    let mut src = IioSource::open(&c).unwrap();
    assert!(
        src.describe().contains("dev/iio/imu0"),
        "{}",
        src.describe()
    );
    let Some(Record::Imu(s)) = src.next_record().unwrap() else {
        panic!()
    };
    assert_eq!(s.header.sensor_time_s, 7e-9);
    assert!(src.next_record().unwrap().is_none());
}
