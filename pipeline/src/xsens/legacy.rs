//! Legacy MTData (MID 0x32, SENSORS.md 1.9): a fixed block layout chosen by
//! OutputMode and OutputSettings, which the message itself does not carry.
//! The caller passes them ([`LegacyLayout`]), e.g. read from the device's
//! Configuration message ([`LegacyLayout::from_configuration`]).

use super::mtdata2::{CoordFrame, Measurement, Precision, UtcTime};

/// OutputMode bits.
pub mod mode {
    pub const TEMPERATURE: u16 = 0x0001;
    pub const CALIBRATED: u16 = 0x0002;
    pub const ORIENTATION: u16 = 0x0004;
    pub const AUXILIARY: u16 = 0x0008;
    pub const POSITION: u16 = 0x0010;
    pub const VELOCITY: u16 = 0x0020;
    pub const STATUS: u16 = 0x0800;
    pub const RAW_GPS: u16 = 0x1000;
    pub const RAW_INERTIAL: u16 = 0x4000;
}

/// How a legacy MTData payload is laid out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegacyLayout {
    pub output_mode: u16,
    pub output_settings: u32,
    /// Sample period in seconds (SetPeriod / 115200), for time from the sample counter.
    pub period_s: f64,
    /// Frame of the orientation output when settings bit 31 (NED) is clear:
    /// NWU on Mk IV in legacy mode (MT0605P); confirm on a recording.
    pub default_frame: CoordFrame,
}

impl Default for LegacyLayout {
    /// Factory default of the MTi: calibrated data + quaternion, sample counter, 100 Hz.
    fn default() -> Self {
        Self {
            output_mode: mode::CALIBRATED | mode::ORIENTATION,
            output_settings: 0x0000_0001,
            period_s: 1152.0 / 115200.0,
            default_frame: CoordFrame::Nwu,
        }
    }
}

/// What is wrong with a legacy MTData payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LegacyError {
    #[error("legacy MTData has {got} bytes, the layout needs {expected}")]
    Size { got: usize, expected: usize },
    #[error("Configuration message has {0} bytes, expected 118")]
    Configuration(usize),
}

impl LegacyLayout {
    /// Reads OutputMode, OutputSettings and the sample period from a
    /// Configuration (0x0D) payload: 118 bytes, the first device's mode at
    /// offset 104, settings at 106, period at 4 (ethz mtdevice layout).
    pub fn from_configuration(data: &[u8]) -> Result<Self, LegacyError> {
        if data.len() != 118 {
            return Err(LegacyError::Configuration(data.len()));
        }
        let period = u16::from_be_bytes([data[4], data[5]]);
        Ok(Self {
            output_mode: u16::from_be_bytes([data[104], data[105]]),
            output_settings: u32::from_be_bytes([data[106], data[107], data[108], data[109]]),
            period_s: if period == 0 {
                0.01
            } else {
                period as f64 / 115200.0
            },
            ..Self::default()
        })
    }

    fn has(&self, bit: u16) -> bool {
        self.output_mode & bit != 0
    }

    pub fn precision(&self) -> Precision {
        Precision::from_bits(((self.output_settings >> 8) & 0x3) as u16)
    }

    fn frame(&self) -> CoordFrame {
        if self.output_settings & 0x8000_0000 != 0 {
            CoordFrame::Ned
        } else {
            self.default_frame
        }
    }

    fn calibrated_sensors(&self) -> [bool; 3] {
        let s = self.output_settings;
        [s & 0x10 == 0, s & 0x20 == 0, s & 0x40 == 0]
    }

    fn orientation_reals(&self) -> usize {
        match (self.output_settings >> 2) & 0x3 {
            0 => 4,
            1 => 3,
            _ => 9,
        }
    }

    fn aux_channels(&self) -> usize {
        let s = self.output_settings;
        (s & 0x400 == 0) as usize + (s & 0x800 == 0) as usize
    }

    /// Payload size this layout implies.
    pub fn size(&self) -> usize {
        let r = self.precision().size();
        let mut n = 0;
        if self.has(mode::RAW_INERTIAL) {
            n += 20;
        }
        if self.has(mode::RAW_GPS) {
            n += 44;
        }
        if self.has(mode::TEMPERATURE) {
            n += r;
        }
        if self.has(mode::CALIBRATED) {
            n += 3 * r * self.calibrated_sensors().iter().filter(|b| **b).count();
        }
        if self.has(mode::ORIENTATION) {
            n += self.orientation_reals() * r;
        }
        if self.has(mode::AUXILIARY) {
            n += 2 * self.aux_channels();
        }
        if self.has(mode::POSITION) {
            n += 3 * r;
        }
        if self.has(mode::VELOCITY) {
            n += 3 * r;
        }
        if self.has(mode::STATUS) {
            n += 1;
        }
        match self.output_settings & 0x3 {
            1 => n += 2,
            2 => n += 12,
            _ => {}
        }
        n
    }
}

/// A legacy raw-GPS block's pressure: value and age (in packets).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LegacyPressure {
    pub pressure_pa: u32,
    /// bPrs: packets since the pressure was measured; 255 = invalid.
    pub age: u8,
}

/// Decodes a legacy MTData payload with `layout`. The sample counter goes
/// to `packet_counter`; raw-GPS pressure (2 Pa/LSB) is returned beside the
/// measurement because its validity is signalled by its age.
pub fn decode(
    layout: &LegacyLayout,
    data: &[u8],
) -> Result<(Measurement, Option<LegacyPressure>), LegacyError> {
    let expected = layout.size();
    if data.len() != expected {
        return Err(LegacyError::Size {
            got: data.len(),
            expected,
        });
    }
    let p = layout.precision();
    let r = p.size();
    let mut m = Measurement::default();
    let mut press = None;
    let mut at = 0;
    let mut take = |n: usize| {
        let s = &data[at..at + n];
        at += n;
        s
    };
    let vec3 = |b: &[u8]| [p.read(b), p.read(&b[r..]), p.read(&b[2 * r..])];
    if layout.has(mode::RAW_INERTIAL) {
        let b = take(20);
        m.raw_acc_gyr_mag = Some(std::array::from_fn(|i| {
            u16::from_be_bytes([b[2 * i], b[2 * i + 1]])
        }));
        m.raw_temperature = Some(i16::from_be_bytes([b[18], b[19]]));
    }
    if layout.has(mode::RAW_GPS) {
        let b = take(44);
        press = Some(LegacyPressure {
            pressure_pa: u16::from_be_bytes([b[0], b[1]]) as u32 * 2,
            age: b[2],
        });
    }
    if layout.has(mode::TEMPERATURE) {
        m.temperature_c = Some(p.read(take(r)));
    }
    if layout.has(mode::CALIBRATED) {
        let [acc, gyr, mag] = layout.calibrated_sensors();
        if acc {
            m.acceleration = Some(vec3(take(3 * r)));
        }
        if gyr {
            m.rate_of_turn = Some(vec3(take(3 * r)));
        }
        if mag {
            m.magnetic_field = Some(vec3(take(3 * r)));
        }
    }
    if layout.has(mode::ORIENTATION) {
        let f = layout.frame();
        let n = layout.orientation_reals();
        let b = take(n * r);
        m.orientation_frame = Some(f);
        match n {
            4 => m.quaternion = Some(f.quat_to_enu(std::array::from_fn(|i| p.read(&b[i * r..])))),
            3 => m.euler_deg = Some(f.euler_to_enu(vec3(b))),
            _ => {
                // Legacy matrix is sent column by column like MTData2's.
                let c: [f64; 9] = std::array::from_fn(|i| p.read(&b[i * r..]));
                m.rotation_matrix =
                    Some(f.matrix_to_enu([c[0], c[3], c[6], c[1], c[4], c[7], c[2], c[5], c[8]]));
            }
        }
    }
    if layout.has(mode::AUXILIARY) {
        take(2 * layout.aux_channels());
    }
    if layout.has(mode::POSITION) {
        let v = vec3(take(3 * r));
        m.lat_lon_deg = Some([v[0], v[1]]);
        m.altitude_ellipsoid_m = Some(v[2]);
    }
    if layout.has(mode::VELOCITY) {
        // Legacy velocity is ENU unless NED is selected.
        let f = if layout.output_settings & 0x8000_0000 != 0 {
            CoordFrame::Ned
        } else {
            CoordFrame::Enu
        };
        m.velocity = Some(f.vector_to_enu(vec3(take(3 * r))));
        m.velocity_frame = Some(f);
    }
    if layout.has(mode::STATUS) {
        m.status_byte = Some(take(1)[0]);
    }
    match layout.output_settings & 0x3 {
        1 => {
            let b = take(2);
            m.packet_counter = Some(u16::from_be_bytes([b[0], b[1]]));
        }
        2 => {
            let b = take(12);
            m.utc = Some(UtcTime {
                nanos: u32::from_be_bytes([b[0], b[1], b[2], b[3]]),
                year: u16::from_be_bytes([b[4], b[5]]),
                month: b[6],
                day: b[7],
                hour: b[8],
                minute: b[9],
                second: b[10],
                flags: b[11],
            });
        }
        _ => {}
    }
    Ok((m, press))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_layout_decodes_calibrated_quaternion_counter() {
        let l = LegacyLayout {
            default_frame: CoordFrame::Enu,
            ..Default::default()
        };
        assert_eq!(l.size(), 36 + 16 + 2);
        let mut d = Vec::new();
        for v in [
            0.1, 0.2, 9.8, 0.01, 0.02, 0.03, 0.5, 0.6, 0.7, 1.0, 0.0, 0.0, 0.0,
        ] {
            Precision::Float32.write(v, &mut d);
        }
        d.extend_from_slice(&[0x01, 0x02]);
        let (m, p) = decode(&l, &d).unwrap();
        assert!(p.is_none());
        assert_eq!(m.packet_counter, Some(0x0102));
        assert_eq!(m.acceleration.unwrap()[2] as f32, 9.8);
        assert_eq!(m.quaternion, Some([1.0, 0.0, 0.0, 0.0]));
        assert!(matches!(decode(&l, &d[1..]), Err(LegacyError::Size { .. })));
    }

    #[test]
    fn raw_gps_pressure_and_fp1632_and_ned() {
        // raw GPS + calibrated acc only (drop gyr, mag) + Euler, fp16.32, NED, no timestamp.
        let l = LegacyLayout {
            output_mode: mode::RAW_GPS | mode::CALIBRATED | mode::ORIENTATION,
            output_settings: 0x8000_0000 | (2 << 8) | 0x60 | (1 << 2),
            ..Default::default()
        };
        assert_eq!(l.size(), 44 + 18 + 18);
        let mut d = vec![0u8; 44];
        d[0..2].copy_from_slice(&50_662u16.to_be_bytes());
        d[2] = 3;
        for v in [0.0, 0.0, -9.81, 0.0, 0.0, 90.0] {
            Precision::Fp1632.write(v, &mut d);
        }
        let (m, p) = decode(&l, &d).unwrap();
        assert_eq!(
            p,
            Some(LegacyPressure {
                pressure_pa: 101_324,
                age: 3
            })
        );
        assert!((m.acceleration.unwrap()[2] + 9.81).abs() < 1e-9);
        // Yaw 90° from north (NED) is heading east: ENU yaw 0; the sensor z
        // axis still points down, which in ENU is a roll of 180°.
        let e = m.euler_deg.unwrap();
        assert!((e[0].abs() - 180.0).abs() < 1e-6, "{e:?}");
        assert!(e[1].abs() < 1e-6 && e[2].abs() < 1e-6, "{e:?}");
    }
}
