//! Every frame of the five real MTi-G-710 captures decodes to the values
//! in their `.golden` files (einride/xsens-go test data).

use std::path::{Path, PathBuf};

use altifuse_pipeline::import::xbus;
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::xsens::frame::{mid, Scanned, Scanner};
use altifuse_pipeline::xsens::mtdata2::{self, CoordFrame, Measurement};

#[path = "common/xbus_synth.rs"]
mod xbus_synth;
use xbus_synth::synthetic_capture;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/xsens-xbus");

fn capture(n: u32, file: &str) -> PathBuf {
    Path::new(DATA).join(n.to_string()).join(file)
}

fn read(n: u32, file: &str) -> Vec<u8> {
    let p = capture(n, file);
    std::fs::read(&p).unwrap_or_else(|e| panic!("test data {} missing: {e}", p.display()))
}

/// One output of one message: label (e.g. `Acceleration(Float32)`) and its value lines.
#[derive(Debug)]
struct Field {
    label: String,
    lines: Vec<String>,
}

/// `output.golden`: blocks of fields separated by blank lines, one per message.
fn parse_golden(text: &str) -> Vec<Vec<Field>> {
    let mut msgs = Vec::new();
    let mut cur: Vec<Field> = Vec::new();
    for line in text.lines() {
        if line.trim().is_empty() {
            if !cur.is_empty() {
                msgs.push(std::mem::take(&mut cur));
            }
        } else if let Some(v) = line.strip_prefix("  ") {
            cur.last_mut()
                .unwrap_or_else(|| panic!("value before label: {line:?}"))
                .lines
                .push(v.to_string());
        } else {
            let label = line
                .strip_suffix(':')
                .unwrap_or_else(|| panic!("bad label {line:?}"));
            cur.push(Field {
                label: label.to_string(),
                lines: Vec::new(),
            });
        }
    }
    if !cur.is_empty() {
        msgs.push(cur);
    }
    msgs
}

impl Field {
    fn base(&self) -> &str {
        self.label.split('(').next().unwrap()
    }
    fn format(&self) -> &str {
        let inner = self
            .label
            .split('(')
            .nth(1)
            .unwrap_or("")
            .trim_end_matches(')');
        inner.rsplit(',').next().unwrap_or("")
    }
    fn scalar(&self) -> &str {
        assert_eq!(self.lines.len(), 1, "{self:?}");
        &self.lines[0]
    }
    fn named(&self, name: &str) -> &str {
        self.lines
            .iter()
            .find_map(|l| l.strip_prefix(name).and_then(|r| r.strip_prefix(':')))
            .unwrap_or_else(|| panic!("{} has no {name}: {:?}", self.label, self.lines))
    }
    fn num(&self, name: &str) -> f64 {
        self.named(name).parse().unwrap()
    }
    fn int(&self, name: &str) -> i64 {
        self.named(name).parse().unwrap()
    }
}

/// Largest deviation seen per number format, to report.
#[derive(Default, Debug)]
struct Worst {
    fp1220: f64,
    fp1632: f64,
    float64: f64,
    values: usize,
}

/// Tolerance by number format: the golden values are the device's numbers
/// printed in decimal, so float32 must round to the same f32, fixed point
/// must agree to half a least significant bit, float64 to its last digits.
fn check(fmt: &str, got: f64, want: f64, what: &str, worst: &mut Worst) {
    worst.values += 1;
    let d = (got - want).abs();
    let ok = match fmt {
        "Float32" => got as f32 == want as f32,
        "FP1220" => {
            worst.fp1220 = worst.fp1220.max(d);
            d <= 0.5 / 1048576.0
        }
        "FP1632" => {
            worst.fp1632 = worst.fp1632.max(d);
            d <= 0.5 / 4294967296.0
        }
        "Float64" => {
            worst.float64 = worst.float64.max(d / want.abs().max(1e-300));
            d <= 1e-15 * want.abs()
        }
        other => panic!("{what}: unknown number format {other:?}"),
    };
    assert!(ok, "{what} ({fmt}): decoded {got:e}, golden {want:e}");
}

fn check_vec(f: &Field, names: &[&str], got: &[f64], what: &str, worst: &mut Worst) {
    assert_eq!(f.lines.len(), names.len(), "{what}: {:?}", f.lines);
    for (n, g) in names.iter().zip(got) {
        check(f.format(), *g, f.num(n), &format!("{what} {n}"), worst);
    }
}

fn parse_utc(s: &str) -> (u16, u8, u8, u8, u8, u8, u32) {
    // 2019-01-20T13:47:24.1219Z
    let s = s.strip_suffix('Z').unwrap();
    let (date, time) = s.split_once('T').unwrap();
    let d: Vec<u32> = date.split('-').map(|x| x.parse().unwrap()).collect();
    let (hms, frac) = time.split_once('.').unwrap_or((time, ""));
    let t: Vec<u32> = hms.split(':').map(|x| x.parse().unwrap()).collect();
    let nanos = if frac.is_empty() {
        0
    } else {
        format!("{frac:0<9}").parse().unwrap()
    };
    (
        d[0] as u16,
        d[1] as u8,
        d[2] as u8,
        t[0] as u8,
        t[1] as u8,
        t[2] as u8,
        nanos,
    )
}

/// The golden labels the decoded message has, so nothing decoded is unchecked.
fn present(m: &Measurement) -> Vec<&'static str> {
    let mut v = Vec::new();
    let mut add = |b: bool, s| {
        if b {
            v.push(s)
        }
    };
    add(m.packet_counter.is_some(), "PacketCounter");
    add(m.sample_time_fine.is_some(), "SampleTimeFine");
    add(m.sample_time_coarse.is_some(), "SampleTimeCoarse");
    add(m.utc.is_some(), "UTCTime");
    add(m.status_word.is_some(), "StatusWord");
    add(m.status_byte.is_some(), "StatusByte");
    add(m.temperature_c.is_some(), "Temperature");
    add(m.quaternion.is_some(), "Quaternion");
    add(m.rotation_matrix.is_some(), "RotationMatrix");
    add(m.euler_deg.is_some(), "EulerAngles");
    add(m.baro_pressure_pa.is_some(), "BaroPressure");
    add(m.acceleration.is_some(), "Acceleration");
    add(m.free_acceleration.is_some(), "FreeAcceleration");
    add(m.delta_v.is_some(), "DeltaV");
    add(m.rate_of_turn.is_some(), "RateOfTurn");
    add(m.delta_q.is_some(), "DeltaQ");
    add(m.magnetic_field.is_some(), "MagneticField");
    add(m.velocity.is_some(), "VelocityXYZ");
    add(m.altitude_ellipsoid_m.is_some(), "AltitudeEllipsoid");
    add(m.position_ecef_m.is_some(), "PositionECEF");
    add(m.lat_lon_deg.is_some(), "LatLon");
    add(m.gnss_pvt.is_some(), "GNSSPVTData");
    add(m.gnss_sat_info.is_some(), "GNSSSatInfo");
    add(m.acceleration_hr.is_some(), "AccelerationHR");
    add(m.rate_of_turn_hr.is_some(), "RateOfTurnHR");
    add(m.raw_acc_gyr_mag.is_some(), "RawAccGyrMagTemp");
    v
}

fn check_message(m: &Measurement, golden: &[Field], what: &str, worst: &mut Worst) {
    let mut want: Vec<&str> = golden.iter().map(Field::base).collect();
    let mut got = present(m);
    want.sort_unstable();
    got.sort_unstable();
    assert_eq!(
        got, want,
        "{what}: decoded outputs differ from the golden ones"
    );
    assert_eq!(m.unknown_packets, 0, "{what}");
    for f in golden {
        let w = format!("{what} {}", f.label);
        let frame_enu = || assert!(f.label.contains("EastNorthUp"), "{w}");
        match f.base() {
            "PacketCounter" => assert_eq!(m.packet_counter.unwrap().to_string(), f.scalar(), "{w}"),
            "SampleTimeFine" => {
                assert_eq!(m.sample_time_fine.unwrap().to_string(), f.scalar(), "{w}")
            }
            "SampleTimeCoarse" => {
                assert_eq!(m.sample_time_coarse.unwrap().to_string(), f.scalar(), "{w}")
            }
            "BaroPressure" => {
                assert_eq!(m.baro_pressure_pa.unwrap().to_string(), f.scalar(), "{w}")
            }
            "StatusWord" => assert_eq!(
                format!("{:032b}", m.status_word.unwrap()),
                f.scalar(),
                "{w}"
            ),
            "StatusByte" => {
                assert_eq!(format!("{:08b}", m.status_byte.unwrap()), f.scalar(), "{w}")
            }
            "UTCTime" => {
                let u = m.utc.unwrap();
                assert_eq!(
                    (u.year, u.month, u.day, u.hour, u.minute, u.second, u.nanos),
                    parse_utc(f.scalar()),
                    "{w}"
                );
            }
            "Temperature" => check(
                f.format(),
                m.temperature_c.unwrap(),
                f.scalar().parse().unwrap(),
                &w,
                worst,
            ),
            "AltitudeEllipsoid" => check(
                f.format(),
                m.altitude_ellipsoid_m.unwrap(),
                f.scalar().parse().unwrap(),
                &w,
                worst,
            ),
            "EulerAngles" => {
                frame_enu();
                assert_eq!(m.orientation_frame, Some(CoordFrame::Enu));
                check_vec(f, &["X", "Y", "Z"], &m.euler_deg.unwrap(), &w, worst)
            }
            "Quaternion" => {
                frame_enu();
                check_vec(
                    f,
                    &["Q0", "Q1", "Q2", "Q3"],
                    &m.quaternion.unwrap(),
                    &w,
                    worst,
                )
            }
            "RotationMatrix" => {
                frame_enu();
                let r = m.rotation_matrix.unwrap();
                // Golden A..I is the order on the wire: column by column.
                let wire = [r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]];
                check_vec(
                    f,
                    &["A", "B", "C", "D", "E", "F", "G", "H", "I"],
                    &wire,
                    &w,
                    worst,
                )
            }
            "VelocityXYZ" => {
                frame_enu();
                assert_eq!(m.velocity_frame, Some(CoordFrame::Enu));
                check_vec(f, &["X", "Y", "Z"], &m.velocity.unwrap(), &w, worst)
            }
            "Acceleration" => check_vec(f, &["X", "Y", "Z"], &m.acceleration.unwrap(), &w, worst),
            "FreeAcceleration" => check_vec(
                f,
                &["X", "Y", "Z"],
                &m.free_acceleration.unwrap(),
                &w,
                worst,
            ),
            "DeltaV" => check_vec(f, &["X", "Y", "Z"], &m.delta_v.unwrap(), &w, worst),
            "RateOfTurn" => check_vec(f, &["X", "Y", "Z"], &m.rate_of_turn.unwrap(), &w, worst),
            "DeltaQ" => check_vec(f, &["Q0", "Q1", "Q2", "Q3"], &m.delta_q.unwrap(), &w, worst),
            "MagneticField" => {
                check_vec(f, &["X", "Y", "Z"], &m.magnetic_field.unwrap(), &w, worst)
            }
            "PositionECEF" => {
                check_vec(f, &["X", "Y", "Z"], &m.position_ecef_m.unwrap(), &w, worst)
            }
            "LatLon" => check_vec(f, &["Lat", "Lon"], &m.lat_lon_deg.unwrap(), &w, worst),
            "GNSSPVTData" => {
                let p = m.gnss_pvt.unwrap();
                let got: [(&str, i64); 35] = [
                    ("ITOW", p.itow_ms as i64),
                    ("Year", p.year as i64),
                    ("Month", p.month as i64),
                    ("Day", p.day as i64),
                    ("Hour", p.hour as i64),
                    ("Min", p.min as i64),
                    ("Sec", p.sec as i64),
                    ("Valid", p.valid as i64),
                    ("TAcc", p.t_acc_ns as i64),
                    ("Nano", p.nano as i64),
                    ("FixType", p.fix_type as i64),
                    ("Flags", p.flags as i64),
                    ("NumSV", p.num_sv as i64),
                    ("Reserved1", p.reserved1 as i64),
                    ("Lon", p.lon as i64),
                    ("Lat", p.lat as i64),
                    ("Height", p.height as i64),
                    ("HMSL", p.hmsl as i64),
                    ("HAcc", p.h_acc as i64),
                    ("VAcc", p.v_acc as i64),
                    ("VelN", p.vel_n as i64),
                    ("VelE", p.vel_e as i64),
                    ("VelD", p.vel_d as i64),
                    ("GSpeed", p.g_speed as i64),
                    ("HeadMot", p.head_mot as i64),
                    ("SAcc", p.s_acc as i64),
                    ("HeadAcc", p.head_acc as i64),
                    ("HeadVeh", p.head_veh as i64),
                    ("GDOP", p.dop[0] as i64),
                    ("PDOP", p.dop[1] as i64),
                    ("TDOP", p.dop[2] as i64),
                    ("VDOP", p.dop[3] as i64),
                    ("HDOP", p.dop[4] as i64),
                    ("NDOP", p.dop[5] as i64),
                    ("EDOP", p.dop[6] as i64),
                ];
                assert_eq!(f.lines.len(), got.len(), "{w}");
                for (n, v) in got {
                    assert_eq!(v, f.int(n), "{w} {n}");
                }
            }
            "GNSSSatInfo" => {
                let s = m.gnss_sat_info.unwrap();
                assert_eq!(s.itow_ms as i64, f.int("ITOW"), "{w}");
                assert_eq!(s.num_svs as i64, f.int("NumSVS"), "{w}");
                assert_eq!(s.res[0] as i64, f.int("Res1"), "{w}");
                assert_eq!(s.res[1] as i64, f.int("Res2"), "{w}");
                assert_eq!(s.res[2] as i64, f.int("Res3"), "{w}");
                assert_eq!(s.entries, s.num_svs, "{w}: one entry per satellite");
            }
            other => panic!("{w}: golden output {other:?} not checked"),
        }
    }
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

#[test]
fn every_frame_of_every_capture_matches_its_golden_decoding() {
    for n in 1..=5 {
        let bin = read(n, "output.bin");
        let messages = String::from_utf8(read(n, "messages.golden")).unwrap();
        let golden = parse_golden(&String::from_utf8(read(n, "output.golden")).unwrap());
        let mut frames = Vec::new();
        for ev in Scanner::new(&bin) {
            match ev {
                Scanned::Frame { offset, len, frame } => frames.push((offset as usize, len, frame)),
                Scanned::Skipped { offset, len } => {
                    panic!("capture {n}: {len} bytes skipped at {offset}")
                }
            }
        }
        // The frames tile the file and are exactly the golden hex lines.
        let hexes: Vec<&str> = messages.lines().filter(|l| !l.is_empty()).collect();
        assert_eq!(frames.len(), hexes.len(), "capture {n}");
        assert_eq!(frames.len(), golden.len(), "capture {n}");
        let mut worst = Worst::default();
        for (i, ((off, len, frame), want_hex)) in frames.iter().zip(&hexes).enumerate() {
            assert_eq!(
                hex(&bin[*off..off + len]),
                *want_hex,
                "capture {n} frame {i}"
            );
            assert_eq!(frame.mid, mid::MTDATA2);
            let m = mtdata2::decode(frame.data)
                .unwrap_or_else(|e| panic!("capture {n} frame {i}: {e}"));
            check_message(
                &m,
                &golden[i],
                &format!("capture {n} frame {i}"),
                &mut worst,
            );
        }
        let covered: usize = frames.iter().map(|f| f.1).sum();
        assert_eq!(covered, bin.len(), "capture {n}");
        eprintln!(
            "capture {n}: {} frames, {} values checked; worst |err| fp12.20 {:e}, fp16.32 {:e}, float64 rel {:e}",
            frames.len(),
            worst.values,
            worst.fp1220,
            worst.fp1632,
            worst.float64
        );
    }
}

/// The data identifier a golden label names, from the decoder's constants.
fn data_id(label: &str) -> u16 {
    use altifuse_pipeline::xsens::mtdata2::xdi;
    let base = label.split('(').next().unwrap();
    let kind = match base {
        "PacketCounter" => xdi::PACKET_COUNTER,
        "SampleTimeFine" => xdi::SAMPLE_TIME_FINE,
        "SampleTimeCoarse" => xdi::SAMPLE_TIME_COARSE,
        "UTCTime" => xdi::UTC_TIME,
        "StatusWord" => xdi::STATUS_WORD,
        "StatusByte" => xdi::STATUS_BYTE,
        "EulerAngles" => xdi::EULER_ANGLES,
        "Quaternion" => xdi::QUATERNION,
        "RotationMatrix" => xdi::ROTATION_MATRIX,
        "Acceleration" => xdi::ACCELERATION,
        "FreeAcceleration" => xdi::FREE_ACCELERATION,
        "DeltaV" => xdi::DELTA_V,
        "RateOfTurn" => xdi::RATE_OF_TURN,
        "DeltaQ" => xdi::DELTA_Q,
        "LatLon" => xdi::LAT_LON,
        "AltitudeEllipsoid" => xdi::ALTITUDE_ELLIPSOID,
        "VelocityXYZ" => xdi::VELOCITY_XYZ,
        "Temperature" => xdi::TEMPERATURE,
        "PositionECEF" => xdi::POSITION_ECEF,
        "MagneticField" => xdi::MAGNETIC_FIELD,
        "BaroPressure" => xdi::BARO_PRESSURE,
        "GNSSPVTData" => xdi::GNSS_PVT_DATA,
        "GNSSSatInfo" => xdi::GNSS_SAT_INFO,
        other => panic!("unknown output {other}"),
    };
    let mut low = 0;
    if label.contains("FP1220") {
        low |= 1;
    } else if label.contains("FP1632") {
        low |= 2;
    } else if label.contains("Float64") {
        low |= 3;
    }
    if label.contains("NorthEastDown") {
        low |= 4;
    }
    kind | low
}

#[test]
fn output_configuration_payloads_match_their_golden_and_frame() {
    // outputconfig.bin is the DATA of the SetOutputConfiguration that set
    // up the capture: (DataID, Hz) entries, one per golden output.
    for n in 1..=5 {
        let data = read(n, "outputconfig.bin");
        let golden = String::from_utf8(read(n, "outputconfig.golden")).unwrap();
        let mut labels = Vec::new();
        let mut rates = Vec::new();
        for l in golden.lines() {
            match l.strip_prefix("  ") {
                Some(r) => rates.push(r),
                None => labels.push(l.trim_end_matches(':')),
            }
        }
        assert_eq!(labels.len() * 4, data.len(), "capture {n}");
        for ((c, label), want) in data.chunks(4).zip(&labels).zip(&rates) {
            let id = u16::from_be_bytes([c[0], c[1]]);
            assert_eq!(id, data_id(label), "capture {n} {label}: 0x{id:04X}");
            let hz = u16::from_be_bytes([c[2], c[3]]);
            let got = if hz == 0xFFFF {
                "Max".to_string()
            } else {
                format!("{hz} Hz")
            };
            assert_eq!(got, *want, "capture {n} {label}");
        }
        // Framed by the builder, it scans back to the same payload.
        let f = altifuse_pipeline::xsens::frame::frame(mid::SET_OUTPUT_CONFIGURATION, &data);
        let back: Vec<_> = Scanner::new(&f).collect();
        assert!(
            matches!(back[..], [Scanned::Frame { frame, .. }] if frame.data == &data[..]),
            "capture {n}"
        );
    }
}

#[test]
fn xbus_importer_turns_captures_into_records_matching_golden() {
    for n in 1..=5 {
        let golden = parse_golden(&String::from_utf8(read(n, "output.golden")).unwrap());
        let imported = xbus::import(&capture(n, "output.bin")).unwrap();
        let mut want_imu = Vec::new();
        let mut want_baro = Vec::new();
        for g in &golden {
            let get = |b: &str| g.iter().find(|f| f.base() == b);
            let t = get("SampleTimeFine")
                .unwrap()
                .scalar()
                .parse::<f64>()
                .unwrap()
                / 1e4;
            if let (Some(a), Some(r)) = (get("Acceleration"), get("RateOfTurn")) {
                want_imu.push((
                    t,
                    [a.num("X"), a.num("Y"), a.num("Z")],
                    [r.num("X"), r.num("Y"), r.num("Z")],
                    (get("EulerAngles").is_some() || get("Quaternion").is_some())
                        // StatusWord / StatusByte bit 1: filter valid.
                        && get("StatusWord")
                            .or(get("StatusByte"))
                            .is_none_or(|f| f.scalar().as_bytes()[f.scalar().len() - 2] == b'1'),
                ));
            }
            if let Some(p) = get("BaroPressure") {
                want_baro.push((t, p.scalar().parse::<f64>().unwrap()));
            }
        }
        let imu: Vec<_> = imported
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
        let baro: Vec<_> = imported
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
        assert_eq!(imu.len(), want_imu.len(), "capture {n}");
        assert_eq!(baro.len(), want_baro.len(), "capture {n}");
        for (s, (t, a, g, ori)) in imu.iter().zip(&want_imu) {
            assert!((s.header.sensor_time_s - t).abs() < 1e-9, "capture {n}");
            for k in 0..3 {
                assert!((s.accel_mps2[k] - a[k]).abs() < 1e-6, "capture {n}");
                assert!((s.gyro_rps[k] - g[k]).abs() < 1e-6, "capture {n}");
            }
            assert_eq!(s.has_orientation != 0, *ori, "capture {n}");
            let norm: f64 = s.orientation_wxyz.iter().map(|v| v * v).sum();
            assert!((norm - 1.0).abs() < 1e-6, "capture {n}");
        }
        for (s, (t, p)) in baro.iter().zip(&want_baro) {
            assert!((s.header.sensor_time_s - t).abs() < 1e-9, "capture {n}");
            assert_eq!(s.pressure_pa, *p, "capture {n}");
        }
        let ts: Vec<f64> = imported.records.iter().map(Record::t_s).collect();
        assert!(
            ts.windows(2).all(|w| w[0] <= w[1]),
            "capture {n}: records out of time order"
        );
        assert!(
            imported.notes.iter().any(|l| l.contains("0 bytes skipped")),
            "{:?}",
            imported.notes
        );
        eprintln!(
            "capture {n}: {} IMU, {} baro records; notes {:?}",
            imu.len(),
            baro.len(),
            &imported.notes[1]
        );
    }
}

#[test]
fn xbus_importer_reports_damage_by_byte_offset_and_keeps_the_rest() {
    let mut bin = read(1, "output.bin");
    let total = xbus::import(&capture(1, "output.bin"))
        .unwrap()
        .records
        .len();
    // Corrupt one byte inside the third frame (checksum then fails).
    let third = Scanner::new(&bin)
        .filter_map(|e| {
            if let Scanned::Frame { offset, .. } = e {
                Some(offset)
            } else {
                None
            }
        })
        .nth(2)
        .unwrap() as usize;
    bin[third + 10] ^= 0x55;
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("damaged.bin");
    std::fs::write(&p, &bin).unwrap();
    let imp = xbus::import(&p).unwrap();
    assert_eq!(imp.records.len(), total - 1);
    assert!(
        imp.notes
            .iter()
            .any(|n| n.starts_with(&format!("byte {third}:")) && n.contains("skipped")),
        "{:?}",
        imp.notes
    );
    // Nothing usable: an error naming the file.
    std::fs::write(&p, [0u8, 1, 2, 3, 0xFA, 0xFF]).unwrap();
    let e = xbus::import(&p).unwrap_err().to_string();
    assert!(
        e.contains("damaged.bin") && e.contains("no valid Xbus frame"),
        "{e}"
    );
}

/// Angle between two orientations, degrees (q and −q are the same).
fn angle_deg(a: [f64; 4], b: [f64; 4]) -> f64 {
    let d: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
    2.0 * d.abs().min(1.0).acos().to_degrees()
}

#[test]
fn orientation_outputs_agree_with_each_other_on_real_data() {
    use altifuse_pipeline::xsens::mtdata2::{euler_deg_to_matrix, matrix_to_quat};
    // Capture 5 carries the quaternion and the rotation matrix of the same
    // instant: the matrix read column by column gives the same rotation.
    let bin = read(5, "output.bin");
    let mut pairs = 0;
    let mut q5 = None;
    let mut worst: f64 = 0.0;
    for ev in Scanner::new(&bin) {
        let Scanned::Frame { frame, .. } = ev else {
            continue;
        };
        let m = mtdata2::decode(frame.data).unwrap();
        if let (Some(q), Some(r)) = (m.quaternion, m.rotation_matrix) {
            // The device rounds both to float32 and does not re-orthonormalise
            // the matrix: a few hundredths of a degree apart.
            let a = angle_deg(q, matrix_to_quat(r));
            assert!(a < 0.1, "matrix and quaternion differ by {a}°");
            worst = worst.max(a);
            // Read row by row instead, it would be the inverse rotation; this
            // one is close to 180° (q0 ≈ 0.004), so the inverse is only
            // 4·q0 rad ≈ 0.9° away — still far beyond the rounding.
            let t = [r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]];
            let at = angle_deg(q, matrix_to_quat(t));
            assert!(at > 0.5, "transposed matrix only {at}° away");
            pairs += 1;
            q5.get_or_insert(q);
        }
    }
    assert_eq!(pairs, 92);
    eprintln!("quaternion vs rotation matrix, capture 5: worst {worst:.4}°");
    // Captures 1 and 5 were taken 4 s apart on the same device: the Euler
    // angles of capture 1 read as aerospace Z-Y'-X'' give capture 5's
    // quaternion to 1.5° (the X-Y-Z order would be 161° off). The device
    // sits near a 180° rotation, so this cannot tell a rotation from its
    // inverse; the NED/NWU unit tests pin the direction.
    let bin = read(1, "output.bin");
    let e = Scanner::new(&bin)
        .filter_map(|ev| match ev {
            Scanned::Frame { frame, .. } => mtdata2::decode(frame.data).unwrap().euler_deg,
            _ => None,
        })
        .last()
        .unwrap();
    let a = angle_deg(matrix_to_quat(euler_deg_to_matrix(e)), q5.unwrap());
    assert!(a < 3.0, "capture 1 Euler vs capture 5 quaternion: {a}°");
    eprintln!("Euler (capture 1) vs quaternion (capture 5): {a:.3}°");
}

/// The records written as recording v1 and read back: what `replay` sees.
fn written_and_read_back(records: &[Record]) -> Vec<Record> {
    use altifuse_pipeline::recording::{RecordingReader, RecordingWriter};
    let mut w = RecordingWriter::new(Vec::new()).unwrap();
    for r in records {
        w.write(r).unwrap();
    }
    let bytes = w.into_inner();
    RecordingReader::new(&bytes[..], Path::new("imported.csv"))
        .map(|r| r.unwrap_or_else(|e| panic!("replay would refuse the import: {e}")))
        .collect()
}

#[test]
fn xbus_importer_drops_a_message_with_a_value_that_is_not_finite() {
    let good = ([0.1, 0.2, 9.8], [0.0, 0.0, 0.01], [1.0, 0.0, 0.0, 0.0]);
    let (bin, offsets) = synthetic_capture(
        200,
        |k| 1000 + 50 * k as u32,
        |k| {
            let (mut a, mut g, mut q) = good;
            match k {
                100 => a[0] = f32::NAN,
                120 => q = [f32::NAN; 4],
                140 => g[2] = f32::INFINITY,
                _ => {}
            }
            (a, g, q)
        },
    );
    let imp = xbus::import_bytes(&bin, Path::new("nan.bin")).unwrap();
    let imu = imp
        .records
        .iter()
        .filter(|r| matches!(r, Record::Imu(_)))
        .count();
    // three messages lost, with their barometer readings; the rest kept
    assert_eq!(imu, 197, "{:?}", imp.notes);
    assert_eq!(imp.records.len() - imu, 50 - 3);
    for (k, field) in [(100, "ax"), (120, "qw"), (140, "gz")] {
        let want = format!("byte {}: field {field} is not finite", offsets[k]);
        assert!(
            imp.notes.iter().any(|n| n.starts_with(&want)),
            "{want}: {:?}",
            imp.notes
        );
    }
    assert!(
        imp.notes.iter().any(|n| n.contains("3 messages dropped")),
        "{:?}",
        imp.notes
    );
    let back = written_and_read_back(&imp.records);
    assert_eq!(back.len(), imp.records.len());
}

fn times(records: &[Record]) -> Vec<f64> {
    records
        .iter()
        .filter(|r| matches!(r, Record::Imu(_)))
        .map(Record::t_s)
        .collect()
}

#[test]
fn one_wild_sample_time_costs_one_message_and_real_wraps_are_kept() {
    let good = |_| ([0.1, 0.2, 9.8], [0.0, 0.0, 0.01], [1.0, 0.0, 0.0, 0.0]);
    // one message 80 000 s ahead: it used to be taken for time, the next
    // one for a wrap, and the 99 after it came out a day late
    let (bin, offsets) = synthetic_capture(
        200,
        |k| 1000 + 50 * k as u32 + if k == 100 { 800_000_000 } else { 0 },
        good,
    );
    let imp = xbus::import_bytes(&bin, Path::new("glitch.bin")).unwrap();
    let t = times(&imp.records);
    let want: Vec<f64> = (0..200u32)
        .filter(|k| *k != 100)
        .map(|k| (1000 + 50 * k) as f64 / 10_000.0)
        .collect();
    assert_eq!(t, want, "{:?}", imp.notes);
    let note = format!(
        "byte {}: SampleTimeFine 800006000 does not follow the messages before it",
        offsets[100]
    );
    assert!(
        imp.notes.iter().any(|n| n.starts_with(&note)),
        "{note}: {:?}",
        imp.notes
    );
    assert_eq!(written_and_read_back(&imp.records).len(), imp.records.len());

    // real wraps: one day (10/100-series), and 2^32 (1- and 600-series,
    // found from the first tick beyond one day), each with a wild tick
    // just before the wrap
    for start in [863_995_000u32, u32::MAX - 4_999] {
        let (bin, _) = synthetic_capture(
            200,
            |k| {
                let t = start.wrapping_add(50 * k as u32);
                if k == 90 {
                    t.wrapping_add(400_000_000)
                } else {
                    t
                }
            },
            good,
        );
        let imp = xbus::import_bytes(&bin, Path::new("wrap.bin")).unwrap();
        let t = times(&imp.records);
        assert_eq!(t.len(), 199, "{:?}", imp.notes);
        let steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        assert!(
            steps.iter().enumerate().all(|(i, s)| {
                let want = if i == 89 { 0.01 } else { 0.005 };
                (s - want).abs() < 1e-6
            }),
            "start {start}: {steps:?}"
        );
        assert!(t[0] == start as f64 / 10_000.0 && t[198] > t[0]);
    }
}
