//! Fixed-size sample types that travel between the stages.
//!
//! Every type is `#[repr(C)]`, `Copy`, has a versioned iceoryx2 type name
//! and a compile-time size assertion, so a process built against another
//! layout fails loudly when it opens a service instead of reading garbage.
//! Units are in the field names. nalgebra stays inside the stages.

use iceoryx2::prelude::*;

/// Index of each stage in [`Header::hop_ns`].
pub const HOP_ACQUIRE: usize = 0;
pub const HOP_PROJECT: usize = 1;
pub const HOP_BAROCORR: usize = 2;
pub const HOP_FUSE: usize = 3;
pub const HOPS: usize = 4;

/// Travels untouched with every sample from acquisition to the fused state.
///
/// `seq` orders every sample of every stream as acquire emitted them.
/// `imu_count` / `baro_count` are the number of IMU / mobile-barometer
/// samples emitted up to and including this one: a stage with two inputs
/// uses them to merge its inputs in acquisition order (see
/// `altifuse_stages::merge`), which makes the daemon deterministic.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("altifuse.Header.v1")]
pub struct Header {
    pub seq: u64,
    pub imu_count: u64,
    pub baro_count: u64,
    /// Time on the sensor / recording clock, seconds.
    pub sensor_time_s: f64,
    /// CLOCK_MONOTONIC when the sample was acquired, ns.
    pub acquired_ns: u64,
    /// CLOCK_MONOTONIC when each stage published it, ns (0 = not passed).
    pub hop_ns: [u64; HOPS],
}

/// Raw inertial sample as acquired.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("altifuse.ImuSample.v1")]
pub struct ImuSample {
    pub header: Header,
    /// Specific force in the sensor frame (a sensor lying flat at rest reads +g on z).
    pub accel_mps2: [f64; 3],
    pub gyro_rps: [f64; 3],
    /// AHRS orientation, sensor → local level (ENU), `[w, x, y, z]`;
    /// meaningful only when `has_orientation != 0`.
    pub orientation_wxyz: [f64; 4],
    pub has_orientation: u32,
    pub _reserved: u32,
}

/// Which barometer a [`BaroSample`] comes from.
pub const BARO_MOBILE: u32 = 0;
pub const BARO_REFERENCE: u32 = 1;

/// Raw barometer sample: the one worn with the IMU or the stationary reference.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("altifuse.BaroSample.v1")]
pub struct BaroSample {
    pub header: Header,
    pub pressure_pa: f64,
    /// NaN when the sensor gives no temperature.
    pub temperature_c: f64,
    /// [`BARO_MOBILE`] or [`BARO_REFERENCE`].
    pub source: u32,
    pub _reserved: u32,
}

/// Output of the orientation projection stage (paper eq. 1).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("altifuse.VerticalAccel.v2")]
pub struct VerticalAccel {
    pub header: Header,
    /// Vertical net acceleration a = z·y_acc − g, up positive, calibration applied.
    pub accel_up_mps2: f64,
    /// |y_acc| after calibration, for rest detection.
    pub specific_force_norm_mps2: f64,
    /// |ω|, for rest detection.
    pub gyro_norm_rps: f64,
    /// Angle between the sensor z axis and the vertical, degrees (diagnostic).
    pub tilt_deg: f64,
    /// The world's up direction in the sensor frame (unit vector; the z row
    /// of the orientation): the accelerometer's bias vector projects on the
    /// vertical along it, so fusion can tell the bias axes apart when the
    /// sensor turns. All zero = unknown (taken as the sensor's z axis).
    pub up_in_sensor: [f64; 3],
    /// 1 when the orientation came from the attitude filter, 0 from the AHRS.
    pub attitude_estimated: u32,
    pub _reserved: u32,
}

/// Output of the barometer correction stage (paper eq. 5, reference removed).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("altifuse.BaroHeight.v2")]
pub struct BaroHeight {
    pub header: Header,
    /// Height from pressure with the reference barometer's drift removed, m.
    pub height_m: f64,
    /// Height from pressure alone (eq. 5), m.
    pub raw_height_m: f64,
    /// Height change of the reference barometer since its first sample, m
    /// (0 when there is no reference).
    pub reference_drift_m: f64,
    /// Std of `reference_drift_m`'s error as the reference's weather filter
    /// sees it, m (0 when there is no reference): how much weather may be
    /// left in `height_m`.
    pub reference_drift_std_m: f64,
    /// 1 when a reference barometer contributed.
    pub referenced: u32,
    /// 0 when the pressure was not usable (non-finite, out of range).
    pub valid: u32,
}

/// Flags of [`HeightEstimate::flags`].
pub const EST_STATIONARY: u32 = 1 << 0;
/// A barometer measurement was fused since the previous estimate.
pub const EST_BARO_FUSED: u32 = 1 << 1;
/// A barometer measurement was rejected by the innovation gate since the previous estimate.
pub const EST_BARO_REJECTED: u32 = 1 << 2;
/// A zero-velocity update was applied at this sample.
pub const EST_ZUPT: u32 = 1 << 3;

/// The fused state, one per IMU sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("altifuse.HeightEstimate.v1")]
pub struct HeightEstimate {
    /// The header of the IMU sample this estimate belongs to.
    pub header: Header,
    /// Height relative to the start of the run, m.
    pub height_m: f64,
    pub velocity_mps: f64,
    /// Std of `height_m`'s error, m: the filter's own, plus the weather the
    /// reference barometer may have left in the barometric height (unless
    /// `[filter] weather_state` holds that as a state).
    pub height_std_m: f64,
    pub accel_bias_mps2: f64,
    /// The vertical acceleration that drove this step, bias removed.
    pub accel_up_mps2: f64,
    pub flags: u32,
    pub _reserved: u32,
}

impl HeightEstimate {
    pub fn stationary(&self) -> bool {
        self.flags & EST_STATIONARY != 0
    }
}

const _: () = assert!(core::mem::size_of::<Header>() == 72);
const _: () = assert!(core::mem::size_of::<ImuSample>() == 160);
const _: () = assert!(core::mem::size_of::<BaroSample>() == 96);
const _: () = assert!(core::mem::size_of::<VerticalAccel>() == 136);
const _: () = assert!(core::mem::size_of::<BaroHeight>() == 112);
const _: () = assert!(core::mem::size_of::<HeightEstimate>() == 120);

/// CLOCK_MONOTONIC now, ns: the clock of every `*_ns` field.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
