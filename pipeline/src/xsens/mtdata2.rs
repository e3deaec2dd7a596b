//! MTData2 (MID 0x36) decoder (SENSORS.md 1.5, 1.6).
//!
//! Walks the `DataID | Size | bytes` packets, decodes every number format
//! (float32, fixed 12.20, fixed 16.32, float64), converts orientation- and
//! velocity-group outputs from NED/NWU to ENU, and skips unknown IDs by
//! their size. The result is a fixed-size [`Measurement`]: decoding
//! allocates nothing.

/// Number format of a real-valued output (data-ID bits 1..0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Precision {
    #[default]
    Float32,
    Fp1220,
    Fp1632,
    Float64,
}

impl Precision {
    pub fn from_bits(bits: u16) -> Self {
        match bits & 0x3 {
            0 => Precision::Float32,
            1 => Precision::Fp1220,
            2 => Precision::Fp1632,
            _ => Precision::Float64,
        }
    }

    pub fn bits(self) -> u16 {
        match self {
            Precision::Float32 => 0,
            Precision::Fp1220 => 1,
            Precision::Fp1632 => 2,
            Precision::Float64 => 3,
        }
    }

    /// Bytes per real.
    pub fn size(self) -> usize {
        match self {
            Precision::Float32 | Precision::Fp1220 => 4,
            Precision::Fp1632 => 6,
            Precision::Float64 => 8,
        }
    }

    /// Decodes one real from the first [`size`](Self::size) bytes of `b`.
    pub fn read(self, b: &[u8]) -> f64 {
        match self {
            Precision::Float32 => f32::from_be_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Precision::Fp1220 => i32::from_be_bytes([b[0], b[1], b[2], b[3]]) as f64 / 1048576.0,
            Precision::Fp1632 => {
                // 32-bit fraction first, then the signed 16-bit integer part (1.6, E3).
                let frac = u32::from_be_bytes([b[0], b[1], b[2], b[3]]) as i64;
                let int = i16::from_be_bytes([b[4], b[5]]) as i64;
                ((int << 32) | frac) as f64 / 4294967296.0
            }
            Precision::Float64 => {
                f64::from_be_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])
            }
        }
    }

    /// Encodes `v` (for the fake device and tests).
    pub fn write(self, v: f64, out: &mut Vec<u8>) {
        match self {
            Precision::Float32 => out.extend_from_slice(&(v as f32).to_be_bytes()),
            Precision::Fp1220 => {
                out.extend_from_slice(&((v * 1048576.0).round() as i32).to_be_bytes())
            }
            Precision::Fp1632 => {
                let x = (v * 4294967296.0).round() as i64;
                out.extend_from_slice(&(x as u32).to_be_bytes());
                out.extend_from_slice(&((x >> 32) as i16).to_be_bytes());
            }
            Precision::Float64 => out.extend_from_slice(&v.to_be_bytes()),
        }
    }
}

/// Local earth frame of orientation/velocity outputs (data-ID bits 3..2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CoordFrame {
    #[default]
    Enu,
    Ned,
    Nwu,
}

impl CoordFrame {
    /// `None` for the reserved value 0xC.
    pub fn from_bits(bits: u16) -> Option<Self> {
        match bits & 0xC {
            0x0 => Some(CoordFrame::Enu),
            0x4 => Some(CoordFrame::Ned),
            0x8 => Some(CoordFrame::Nwu),
            _ => None,
        }
    }

    pub fn bits(self) -> u16 {
        match self {
            CoordFrame::Enu => 0x0,
            CoordFrame::Ned => 0x4,
            CoordFrame::Nwu => 0x8,
        }
    }

    /// The rotation taking this frame's vectors to ENU, as `[w, x, y, z]`.
    fn to_enu_quat(self) -> [f64; 4] {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        match self {
            CoordFrame::Enu => [1.0, 0.0, 0.0, 0.0],
            // NED → ENU swaps x/y and flips z: 180° about (1,1,0)/√2.
            CoordFrame::Ned => [0.0, h, h, 0.0],
            // NWU → ENU: +90° about z (north → y, west → −x).
            CoordFrame::Nwu => [h, 0.0, 0.0, h],
        }
    }

    /// `v` in this frame, expressed in ENU.
    pub fn vector_to_enu(self, v: [f64; 3]) -> [f64; 3] {
        match self {
            CoordFrame::Enu => v,
            CoordFrame::Ned => [v[1], v[0], -v[2]],
            CoordFrame::Nwu => [-v[1], v[0], v[2]],
        }
    }

    /// A sensor → this-frame quaternion `[w, x, y, z]` as sensor → ENU.
    pub fn quat_to_enu(self, q: [f64; 4]) -> [f64; 4] {
        match self {
            CoordFrame::Enu => q,
            _ => quat_mul(self.to_enu_quat(), q),
        }
    }

    /// A sensor → this-frame rotation matrix (row-major) as sensor → ENU.
    pub fn matrix_to_enu(self, m: [f64; 9]) -> [f64; 9] {
        if self == CoordFrame::Enu {
            return m;
        }
        let mut out = [0.0; 9];
        for c in 0..3 {
            let col = self.vector_to_enu([m[c], m[3 + c], m[6 + c]]);
            out[c] = col[0];
            out[3 + c] = col[1];
            out[6 + c] = col[2];
        }
        out
    }

    /// Roll, pitch, yaw (degrees, Z-Y'-X'') relative to this frame, relative to ENU.
    pub fn euler_to_enu(self, rpy_deg: [f64; 3]) -> [f64; 3] {
        if self == CoordFrame::Enu {
            return rpy_deg;
        }
        matrix_to_euler_deg(self.matrix_to_enu(euler_deg_to_matrix(rpy_deg)))
    }
}

/// Hamilton product `a ⊗ b`, `[w, x, y, z]`.
pub fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Rotation matrix (row-major, sensor → local) of aerospace Z-Y'-X'' angles in degrees.
pub fn euler_deg_to_matrix(rpy_deg: [f64; 3]) -> [f64; 9] {
    let [r, p, y] = rpy_deg.map(f64::to_radians);
    let (sr, cr) = r.sin_cos();
    let (sp, cp) = p.sin_cos();
    let (sy, cy) = y.sin_cos();
    [
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    ]
}

/// Inverse of [`euler_deg_to_matrix`].
pub fn matrix_to_euler_deg(m: [f64; 9]) -> [f64; 3] {
    [
        m[7].atan2(m[8]).to_degrees(),
        (-m[6]).clamp(-1.0, 1.0).asin().to_degrees(),
        m[3].atan2(m[0]).to_degrees(),
    ]
}

/// Unit quaternion `[w, x, y, z]` of a rotation matrix (row-major).
pub fn matrix_to_quat(m: [f64; 9]) -> [f64; 4] {
    let t = m[0] + m[4] + m[8];
    let q = if t > 0.0 {
        let s = (t + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (m[7] - m[5]) / s,
            (m[2] - m[6]) / s,
            (m[3] - m[1]) / s,
        ]
    } else if m[0] > m[4] && m[0] > m[8] {
        let s = (1.0 + m[0] - m[4] - m[8]).sqrt() * 2.0;
        [
            (m[7] - m[5]) / s,
            0.25 * s,
            (m[1] + m[3]) / s,
            (m[2] + m[6]) / s,
        ]
    } else if m[4] > m[8] {
        let s = (1.0 + m[4] - m[0] - m[8]).sqrt() * 2.0;
        [
            (m[2] - m[6]) / s,
            (m[1] + m[3]) / s,
            0.25 * s,
            (m[5] + m[7]) / s,
        ]
    } else {
        let s = (1.0 + m[8] - m[0] - m[4]).sqrt() * 2.0;
        [
            (m[3] - m[1]) / s,
            (m[2] + m[6]) / s,
            (m[5] + m[7]) / s,
            0.25 * s,
        ]
    };
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if n > 0.0 && n.is_finite() {
        q.map(|v| v / n)
    } else {
        [1.0, 0.0, 0.0, 0.0]
    }
}

/// XDI_UtcTime.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UtcTime {
    pub nanos: u32,
    pub year: u16,
    pub month: u8,
    pub day: u8,
    pub hour: u8,
    pub minute: u8,
    pub second: u8,
    pub flags: u8,
}

/// XDI_GnssPvtData (94 bytes, u-blox NAV-PVT-like).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GnssPvt {
    pub itow_ms: u32,
    pub year: u16,
    pub month: u8,
    pub day: u8,
    pub hour: u8,
    pub min: u8,
    pub sec: u8,
    pub valid: u8,
    pub t_acc_ns: u32,
    pub nano: i32,
    pub fix_type: u8,
    pub flags: u8,
    pub num_sv: u8,
    pub reserved1: u8,
    /// 1e-7 degrees.
    pub lon: i32,
    pub lat: i32,
    /// mm.
    pub height: i32,
    pub hmsl: i32,
    pub h_acc: u32,
    pub v_acc: u32,
    /// mm/s.
    pub vel_n: i32,
    pub vel_e: i32,
    pub vel_d: i32,
    pub g_speed: i32,
    pub head_mot: i32,
    pub s_acc: u32,
    pub head_acc: u32,
    pub head_veh: i32,
    /// 0.01 each: gdop, pdop, tdop, vdop, hdop, ndop, edop.
    pub dop: [u16; 7],
}

/// Header of XDI_GnssSatInfo (the per-satellite entries are counted, not kept).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GnssSatInfo {
    pub itow_ms: u32,
    pub num_svs: u8,
    pub res: [u8; 3],
    /// Satellite entries actually present in the packet.
    pub entries: u8,
}

/// One decoded MTData2 (or legacy MTData) message. Orientation and
/// velocity are already in ENU; `orientation_frame` / `velocity_frame`
/// say which frame the device sent.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    pub packet_counter: Option<u16>,
    pub sample_time_fine: Option<u32>,
    pub sample_time_coarse: Option<u32>,
    pub utc: Option<UtcTime>,
    pub status_word: Option<u32>,
    pub status_byte: Option<u8>,
    /// °C.
    pub temperature_c: Option<f64>,
    /// Sensor → ENU, `[w, x, y, z]`.
    pub quaternion: Option<[f64; 4]>,
    /// Sensor → ENU, row-major `[a b c; d e f; g h i]` as the device sends it.
    pub rotation_matrix: Option<[f64; 9]>,
    /// Roll, pitch, yaw in degrees, relative to ENU.
    pub euler_deg: Option<[f64; 3]>,
    pub orientation_frame: Option<CoordFrame>,
    /// Pa.
    pub baro_pressure_pa: Option<u32>,
    /// Sensor frame, m/s², includes gravity.
    pub acceleration: Option<[f64; 3]>,
    /// Local frame, gravity removed, m/s².
    pub free_acceleration: Option<[f64; 3]>,
    pub acceleration_hr: Option<[f64; 3]>,
    pub delta_v: Option<[f64; 3]>,
    /// rad/s, sensor frame.
    pub rate_of_turn: Option<[f64; 3]>,
    pub rate_of_turn_hr: Option<[f64; 3]>,
    pub delta_q: Option<[f64; 4]>,
    pub magnetic_field: Option<[f64; 3]>,
    /// m/s, ENU.
    pub velocity: Option<[f64; 3]>,
    pub velocity_frame: Option<CoordFrame>,
    pub altitude_ellipsoid_m: Option<f64>,
    pub position_ecef_m: Option<[f64; 3]>,
    /// Degrees.
    pub lat_lon_deg: Option<[f64; 2]>,
    /// Raw ADC acc, gyr, mag (9 × u16) and temperature (1/256 °C).
    pub raw_acc_gyr_mag: Option<[u16; 9]>,
    pub raw_temperature: Option<i16>,
    pub gnss_pvt: Option<GnssPvt>,
    pub gnss_sat_info: Option<GnssSatInfo>,
    /// Packets skipped because their ID is unknown.
    pub unknown_packets: u16,
}

/// What is wrong with an MTData2 payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Mtdata2Error {
    #[error("packet 0x{id:04X} at data byte {at} runs past the end of the message")]
    Truncated { id: u16, at: usize },
    #[error("packet 0x{id:04X} at data byte {at} has size {size}, expected {expected}")]
    BadSize {
        id: u16,
        at: usize,
        size: usize,
        expected: usize,
    },
    #[error("packet 0x{id:04X} at data byte {at} uses the reserved coordinate-system value")]
    BadFrame { id: u16, at: usize },
    #[error("packet 0x{id:04X} at data byte {at} has reserved ID bits 10..8 set")]
    ReservedBits { id: u16, at: usize },
}

fn be_u16(b: &[u8], at: usize) -> u16 {
    u16::from_be_bytes([b[at], b[at + 1]])
}
fn be_u32(b: &[u8], at: usize) -> u32 {
    u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}
fn be_i32(b: &[u8], at: usize) -> i32 {
    be_u32(b, at) as i32
}

fn reals<const N: usize>(p: Precision, b: &[u8]) -> [f64; N] {
    let s = p.size();
    std::array::from_fn(|i| p.read(&b[i * s..]))
}

/// Output kinds by `group | type` (`id & 0xF8F0`).
pub mod xdi {
    pub const TEMPERATURE: u16 = 0x0810;
    pub const UTC_TIME: u16 = 0x1010;
    pub const PACKET_COUNTER: u16 = 0x1020;
    pub const SAMPLE_TIME_FINE: u16 = 0x1060;
    pub const SAMPLE_TIME_COARSE: u16 = 0x1070;
    pub const QUATERNION: u16 = 0x2010;
    pub const ROTATION_MATRIX: u16 = 0x2020;
    pub const EULER_ANGLES: u16 = 0x2030;
    pub const BARO_PRESSURE: u16 = 0x3010;
    pub const DELTA_V: u16 = 0x4010;
    pub const ACCELERATION: u16 = 0x4020;
    pub const FREE_ACCELERATION: u16 = 0x4030;
    pub const ACCELERATION_HR: u16 = 0x4040;
    pub const ALTITUDE_ELLIPSOID: u16 = 0x5020;
    pub const POSITION_ECEF: u16 = 0x5030;
    pub const LAT_LON: u16 = 0x5040;
    pub const GNSS_PVT_DATA: u16 = 0x7010;
    pub const GNSS_SAT_INFO: u16 = 0x7020;
    pub const RATE_OF_TURN: u16 = 0x8020;
    pub const DELTA_Q: u16 = 0x8030;
    pub const RATE_OF_TURN_HR: u16 = 0x8040;
    pub const RAW_ACC_GYR_MAG_TEMP: u16 = 0xA010;
    pub const MAGNETIC_FIELD: u16 = 0xC020;
    pub const VELOCITY_XYZ: u16 = 0xD010;
    pub const STATUS_BYTE: u16 = 0xE010;
    pub const STATUS_WORD: u16 = 0xE020;
}

/// Decodes an MTData2 payload. A packet of known kind but wrong size is
/// an error (the message is damaged or not MTData2); unknown IDs are skipped.
pub fn decode(data: &[u8]) -> Result<Measurement, Mtdata2Error> {
    let mut m = Measurement::default();
    let mut at = 0;
    while at < data.len() {
        if at + 3 > data.len() {
            return Err(Mtdata2Error::Truncated {
                id: if at + 2 <= data.len() {
                    be_u16(data, at)
                } else {
                    0
                },
                at,
            });
        }
        let id = be_u16(data, at);
        let size = data[at + 2] as usize;
        let body = at + 3;
        if body + size > data.len() {
            return Err(Mtdata2Error::Truncated { id, at });
        }
        if id & 0x0700 != 0 {
            return Err(Mtdata2Error::ReservedBits { id, at });
        }
        let b = &data[body..body + size];
        let p = Precision::from_bits(id);
        let need = |expected: usize| {
            if size == expected {
                Ok(())
            } else {
                Err(Mtdata2Error::BadSize {
                    id,
                    at,
                    size,
                    expected,
                })
            }
        };
        let frame = || CoordFrame::from_bits(id).ok_or(Mtdata2Error::BadFrame { id, at });
        let r = p.size();
        match id & 0xF8F0 {
            xdi::TEMPERATURE => {
                need(r)?;
                m.temperature_c = Some(p.read(b));
            }
            xdi::UTC_TIME => {
                need(12)?;
                m.utc = Some(UtcTime {
                    nanos: be_u32(b, 0),
                    year: be_u16(b, 4),
                    month: b[6],
                    day: b[7],
                    hour: b[8],
                    minute: b[9],
                    second: b[10],
                    flags: b[11],
                });
            }
            xdi::PACKET_COUNTER => {
                need(2)?;
                m.packet_counter = Some(be_u16(b, 0));
            }
            xdi::SAMPLE_TIME_FINE => {
                need(4)?;
                m.sample_time_fine = Some(be_u32(b, 0));
            }
            xdi::SAMPLE_TIME_COARSE => {
                need(4)?;
                m.sample_time_coarse = Some(be_u32(b, 0));
            }
            xdi::QUATERNION => {
                need(4 * r)?;
                let f = frame()?;
                m.quaternion = Some(f.quat_to_enu(reals::<4>(p, b)));
                m.orientation_frame = Some(f);
            }
            xdi::ROTATION_MATRIX => {
                need(9 * r)?;
                let f = frame()?;
                // Sent column by column (a b c = first column, 1.6/MT0101P).
                let c: [f64; 9] = reals::<9>(p, b);
                let rm = [c[0], c[3], c[6], c[1], c[4], c[7], c[2], c[5], c[8]];
                m.rotation_matrix = Some(f.matrix_to_enu(rm));
                m.orientation_frame = Some(f);
            }
            xdi::EULER_ANGLES => {
                need(3 * r)?;
                let f = frame()?;
                m.euler_deg = Some(f.euler_to_enu(reals::<3>(p, b)));
                m.orientation_frame = Some(f);
            }
            xdi::BARO_PRESSURE => {
                need(4)?;
                m.baro_pressure_pa = Some(be_u32(b, 0));
            }
            xdi::DELTA_V => {
                need(3 * r)?;
                m.delta_v = Some(reals::<3>(p, b));
            }
            xdi::ACCELERATION => {
                need(3 * r)?;
                m.acceleration = Some(reals::<3>(p, b));
            }
            xdi::FREE_ACCELERATION => {
                need(3 * r)?;
                m.free_acceleration = Some(reals::<3>(p, b));
            }
            xdi::ACCELERATION_HR => {
                need(3 * r)?;
                m.acceleration_hr = Some(reals::<3>(p, b));
            }
            xdi::ALTITUDE_ELLIPSOID => {
                need(r)?;
                m.altitude_ellipsoid_m = Some(p.read(b));
            }
            xdi::POSITION_ECEF => {
                need(3 * r)?;
                m.position_ecef_m = Some(reals::<3>(p, b));
            }
            xdi::LAT_LON => {
                need(2 * r)?;
                m.lat_lon_deg = Some(reals::<2>(p, b));
            }
            xdi::GNSS_PVT_DATA => {
                need(94)?;
                m.gnss_pvt = Some(GnssPvt {
                    itow_ms: be_u32(b, 0),
                    year: be_u16(b, 4),
                    month: b[6],
                    day: b[7],
                    hour: b[8],
                    min: b[9],
                    sec: b[10],
                    valid: b[11],
                    t_acc_ns: be_u32(b, 12),
                    nano: be_i32(b, 16),
                    fix_type: b[20],
                    flags: b[21],
                    num_sv: b[22],
                    reserved1: b[23],
                    lon: be_i32(b, 24),
                    lat: be_i32(b, 28),
                    height: be_i32(b, 32),
                    hmsl: be_i32(b, 36),
                    h_acc: be_u32(b, 40),
                    v_acc: be_u32(b, 44),
                    vel_n: be_i32(b, 48),
                    vel_e: be_i32(b, 52),
                    vel_d: be_i32(b, 56),
                    g_speed: be_i32(b, 60),
                    head_mot: be_i32(b, 64),
                    s_acc: be_u32(b, 68),
                    head_acc: be_u32(b, 72),
                    head_veh: be_i32(b, 76),
                    dop: std::array::from_fn(|i| be_u16(b, 80 + 2 * i)),
                });
            }
            xdi::GNSS_SAT_INFO => {
                if size < 8 || !(size - 8).is_multiple_of(4) {
                    return Err(Mtdata2Error::BadSize {
                        id,
                        at,
                        size,
                        expected: 8,
                    });
                }
                m.gnss_sat_info = Some(GnssSatInfo {
                    itow_ms: be_u32(b, 0),
                    num_svs: b[4],
                    res: [b[5], b[6], b[7]],
                    entries: ((size - 8) / 4) as u8,
                });
            }
            xdi::RATE_OF_TURN => {
                need(3 * r)?;
                m.rate_of_turn = Some(reals::<3>(p, b));
            }
            xdi::DELTA_Q => {
                need(4 * r)?;
                m.delta_q = Some(reals::<4>(p, b));
            }
            xdi::RATE_OF_TURN_HR => {
                need(3 * r)?;
                m.rate_of_turn_hr = Some(reals::<3>(p, b));
            }
            xdi::RAW_ACC_GYR_MAG_TEMP => {
                need(20)?;
                m.raw_acc_gyr_mag = Some(std::array::from_fn(|i| be_u16(b, 2 * i)));
                m.raw_temperature = Some(be_u16(b, 18) as i16);
            }
            xdi::MAGNETIC_FIELD => {
                need(3 * r)?;
                m.magnetic_field = Some(reals::<3>(p, b));
            }
            xdi::VELOCITY_XYZ => {
                need(3 * r)?;
                let f = frame()?;
                m.velocity = Some(f.vector_to_enu(reals::<3>(p, b)));
                m.velocity_frame = Some(f);
            }
            xdi::STATUS_BYTE => {
                need(1)?;
                m.status_byte = Some(b[0]);
            }
            xdi::STATUS_WORD => {
                need(4)?;
                m.status_word = Some(be_u32(b, 0));
            }
            _ => m.unknown_packets = m.unknown_packets.saturating_add(1),
        }
        at = body + size;
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64], tol: f64) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= tol, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn documented_e2_sample_decodes() {
        let data = [
            0x10, 0x20, 0x02, 0x12, 0x34, 0x10, 0x60, 0x04, 0x07, 0x5B, 0xCD, 0x15, 0x20, 0x10,
            0x10, 0x3F, 0x35, 0x04, 0xF3, 0, 0, 0, 0, 0, 0, 0, 0, 0x3F, 0x35, 0x04, 0xF3, 0x40,
            0x20, 0x0C, 0x3E, 0, 0, 0, 0xBE, 0x80, 0, 0, 0x41, 0x1D, 0, 0, 0x80, 0x20, 0x0C, 0, 0,
            0, 0, 0x3C, 0x80, 0, 0, 0xBF, 0, 0, 0, 0x30, 0x10, 0x04, 0x00, 0x01, 0x8B, 0xCD, 0xE0,
            0x20, 0x04, 0, 0, 0, 3,
        ];
        let m = decode(&data).unwrap();
        assert_eq!(m.packet_counter, Some(4660));
        assert_eq!(m.sample_time_fine, Some(123456789));
        close(
            &m.quaternion.unwrap(),
            &[
                std::f64::consts::FRAC_1_SQRT_2,
                0.0,
                0.0,
                std::f64::consts::FRAC_1_SQRT_2,
            ],
            1e-7,
        );
        assert_eq!(m.acceleration, Some([0.125, -0.25, 9.8125]));
        assert_eq!(m.rate_of_turn, Some([0.0, 0.015625, -0.5]));
        assert_eq!(m.baro_pressure_pa, Some(101325));
        assert_eq!(m.status_word, Some(3));
        assert_eq!(m.orientation_frame, Some(CoordFrame::Enu));
    }

    #[test]
    fn fixed_point_encodings_match_the_documented_bytes() {
        assert!((Precision::Fp1220.read(&[0x00, 0x9C, 0xF5, 0xC3]) - 9.81).abs() < 1e-6);
        assert_eq!(Precision::Fp1632.read(&[0x80, 0, 0, 0, 0xFF, 0xFE]), -1.5);
        for p in [
            Precision::Float32,
            Precision::Fp1220,
            Precision::Fp1632,
            Precision::Float64,
        ] {
            for v in [-2047.5, -1.5, -1e-3, 0.0, 0.25, 9.81, 2000.125] {
                let mut b = Vec::new();
                p.write(v, &mut b);
                assert_eq!(b.len(), p.size());
                let tol = match p {
                    Precision::Float32 => 1e-4,
                    Precision::Fp1220 => 1e-6,
                    _ => 1e-9,
                };
                assert!((p.read(&b) - v).abs() <= tol, "{p:?} {v}");
            }
        }
    }

    fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
        let p = quat_mul(
            quat_mul(q, [0.0, v[0], v[1], v[2]]),
            [q[0], -q[1], -q[2], -q[3]],
        );
        [p[1], p[2], p[3]]
    }

    #[test]
    fn ned_and_nwu_orientation_is_converted_to_enu() {
        // A sensor whose x axis points north, z down (NED identity) has, in
        // ENU, x → north = (0,1,0) and z → down = (0,0,−1).
        let q = CoordFrame::Ned.quat_to_enu([1.0, 0.0, 0.0, 0.0]);
        close(&rotate(q, [1.0, 0.0, 0.0]), &[0.0, 1.0, 0.0], 1e-12);
        close(&rotate(q, [0.0, 0.0, 1.0]), &[0.0, 0.0, -1.0], 1e-12);
        // NWU identity: x → north, y → west = (−1,0,0).
        let q = CoordFrame::Nwu.quat_to_enu([1.0, 0.0, 0.0, 0.0]);
        close(&rotate(q, [1.0, 0.0, 0.0]), &[0.0, 1.0, 0.0], 1e-12);
        close(&rotate(q, [0.0, 1.0, 0.0]), &[-1.0, 0.0, 0.0], 1e-12);
        // The vector, matrix and Euler conversions agree with the quaternion one.
        let q_ned = [0.9, 0.1, -0.3, 0.2];
        let n = q_ned.iter().map(|v: &f64| v * v).sum::<f64>().sqrt();
        let q_ned = q_ned.map(|v| v / n);
        for f in [CoordFrame::Ned, CoordFrame::Nwu] {
            let q_enu = f.quat_to_enu(q_ned);
            let v = [0.3, -1.2, 2.0];
            close(&rotate(q_enu, v), &f.vector_to_enu(rotate(q_ned, v)), 1e-12);
            let m_local = quat_to_matrix(q_ned);
            close(&f.matrix_to_enu(m_local), &quat_to_matrix(q_enu), 1e-12);
            let e = f.euler_to_enu(matrix_to_euler_deg(m_local));
            close(&euler_deg_to_matrix(e), &quat_to_matrix(q_enu), 1e-9);
        }
    }

    fn quat_to_matrix(q: [f64; 4]) -> [f64; 9] {
        let c = |v| rotate(q, v);
        let (x, y, z) = (c([1.0, 0.0, 0.0]), c([0.0, 1.0, 0.0]), c([0.0, 0.0, 1.0]));
        [x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]]
    }

    #[test]
    fn ned_packet_ids_are_converted() {
        // Quaternion NED float64 (0x2017) and velocity NED float32 (0xD014).
        let mut d = vec![0x20, 0x17, 32];
        for v in [1.0, 0.0, 0.0, 0.0] {
            Precision::Float64.write(v, &mut d);
        }
        d.extend_from_slice(&[0xD0, 0x14, 12]);
        for v in [1.0f64, 2.0, 3.0] {
            Precision::Float32.write(v, &mut d);
        }
        let m = decode(&d).unwrap();
        assert_eq!(m.orientation_frame, Some(CoordFrame::Ned));
        close(
            &m.quaternion.unwrap(),
            &CoordFrame::Ned.to_enu_quat(),
            1e-15,
        );
        assert_eq!(m.velocity, Some([2.0, 1.0, -3.0]));
    }

    #[test]
    fn matrix_and_euler_to_quaternion_agree() {
        let e = [10.0, -20.0, 135.0];
        let m = euler_deg_to_matrix(e);
        close(&matrix_to_euler_deg(m), &e, 1e-9);
        let q = matrix_to_quat(m);
        close(&quat_to_matrix(q), &m, 1e-12);
    }

    #[test]
    fn unknown_ids_are_skipped_and_bad_sizes_rejected() {
        let d = [0x18, 0x80, 0x03, 1, 2, 3, 0x10, 0x20, 0x02, 0x00, 0x07];
        let m = decode(&d).unwrap();
        assert_eq!(m.unknown_packets, 1);
        assert_eq!(m.packet_counter, Some(7));
        assert!(matches!(
            decode(&[0x12, 0x34, 0x01, 0]),
            Err(Mtdata2Error::ReservedBits { .. })
        ));
        assert!(matches!(
            decode(&[0x10, 0x20, 0x03, 0, 0, 0]),
            Err(Mtdata2Error::BadSize { id: 0x1020, .. })
        ));
        assert!(matches!(
            decode(&[0x10, 0x20, 0x05, 0]),
            Err(Mtdata2Error::Truncated { .. })
        ));
        assert!(matches!(
            decode(&[0x20, 0x1C, 0x10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]),
            Err(Mtdata2Error::BadFrame { .. })
        ));
    }
}
