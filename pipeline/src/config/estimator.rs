use serde::{Deserialize, Serialize};

use super::{at_most, non_negative, positive, shown, Invalid};

/// Accelerometer calibration (paper eq. 2: y = K·(a − g) + b + n, K = I + D).
/// `altifuse calibrate` prints this section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationConfig {
    /// Bias b, sensor frame, m/s²; subtracted before the gain is undone.
    pub accel_bias_mps2: [f64; 3],
    /// Diagonal of K (1 = no gain error).
    pub accel_gain: [f64; 3],
    /// Local gravity g, m/s².
    pub gravity_mps2: f64,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self {
            accel_bias_mps2: [0.0; 3],
            accel_gain: [1.0; 3],
            gravity_mps2: 9.81,
        }
    }
}

impl CalibrationConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        for (i, g) in self.accel_gain.iter().enumerate() {
            positive(&format!("calibration.accel_gain[{i}]"), *g)?;
        }
        for (i, b) in self.accel_bias_mps2.iter().enumerate() {
            if !b.is_finite() {
                return Err(Invalid::new(
                    format!("calibration.accel_bias_mps2[{i}]"),
                    "must be finite",
                ));
            }
        }
        positive("calibration.gravity_mps2", self.gravity_mps2)
    }
}

/// Attitude filter used when a recording has no AHRS quaternion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OrientationConfig {
    /// Use the attitude filter even when a quaternion is given.
    pub always_estimate: bool,
    /// Mahony proportional gain (accelerometer correction), 1/s.
    pub kp: f64,
    /// Mahony integral gain (gyro bias), 1/s².
    pub ki: f64,
    /// An IMU time step longer than this resets the attitude from the
    /// accelerometer (the gyro cannot be integrated across a gap), s.
    pub max_gap_s: f64,
    /// The accelerometer correction fades to zero as | |y| − g | grows to
    /// this (the person is accelerating, y is not gravity), m/s².
    pub accel_tolerance_mps2: f64,
}

impl Default for OrientationConfig {
    fn default() -> Self {
        Self {
            always_estimate: false,
            kp: 1.0,
            ki: 0.05,
            max_gap_s: 0.5,
            accel_tolerance_mps2: 2.0,
        }
    }
}

impl OrientationConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        non_negative("orientation.kp", self.kp)?;
        non_negative("orientation.ki", self.ki)?;
        positive("orientation.max_gap_s", self.max_gap_s)?;
        positive(
            "orientation.accel_tolerance_mps2",
            self.accel_tolerance_mps2,
        )
    }
}

/// `barometer.sea_level_pa` (P0 of eq. 5) within this, Pa: the pressures a
/// barometer reads (as `min_pa`/`max_pa` by default), and never hPa.
pub const SEA_LEVEL_RANGE_PA: (f64, f64) = (30_000.0, 120_000.0);

/// Pressure → height, and the reference barometer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BarometerConfig {
    /// P0 of eq. 5, Pa.
    pub sea_level_pa: f64,
    /// Subtract the stationary reference barometer's height change when present.
    pub use_reference: bool,
    /// The reference barometer's height noise std, m; 0 = estimated from its
    /// own samples (their scatter about the line through their neighbours).
    pub reference_noise_m: f64,
    /// Prior std of the weather's rate of height change when the reference
    /// starts, m/s (0.005 m/s ≈ 18 m/h ≈ 210 Pa/h: a fast-moving front).
    pub reference_rate_std_mps: f64,
    /// How fast that rate may wander: random walk of the rate, m/s per √s
    /// (fronts, a building's ventilation; it sets how quickly the reference
    /// follows a change of trend and how much of its noise it lets through).
    pub reference_rate_walk: f64,
    /// How far past its last sample the reference is extrapolated with its
    /// trend, s; beyond, its drift is held and `referenced` drops to 0.
    pub reference_extrapolate_s: f64,
    /// Pressures outside this range are invalid, Pa.
    pub min_pa: f64,
    pub max_pa: f64,
}

impl Default for BarometerConfig {
    fn default() -> Self {
        Self {
            sea_level_pa: 101_325.0,
            use_reference: true,
            reference_noise_m: 0.0,
            reference_rate_std_mps: 0.005,
            reference_rate_walk: 1e-4,
            reference_extrapolate_s: 600.0,
            min_pa: 30_000.0,
            max_pa: 120_000.0,
        }
    }
}

impl BarometerConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        let (lo, hi) = SEA_LEVEL_RANGE_PA;
        let p0 = self.sea_level_pa;
        if !(p0.is_finite() && (lo..=hi).contains(&p0)) {
            // 1013.25 (hPa) gave heights off by a factor and 2 m of RMS error
            let hint = if (lo / 100.0..=hi / 100.0).contains(&p0) {
                format!(
                    " (that looks like hPa: {p0} hPa is {} Pa)",
                    shown(p0 * 100.0)
                )
            } else {
                String::new()
            };
            return Err(Invalid::new(
                "barometer.sea_level_pa",
                format!("must be within [{lo}, {hi}] Pa, got {}{hint}", shown(p0)),
            ));
        }
        non_negative("barometer.reference_noise_m", self.reference_noise_m)?;
        at_most(
            "barometer.reference_noise_m",
            self.reference_noise_m,
            100.0,
            " m",
        )?;
        positive(
            "barometer.reference_rate_std_mps",
            self.reference_rate_std_mps,
        )?;
        at_most(
            "barometer.reference_rate_std_mps",
            self.reference_rate_std_mps,
            1.0,
            " m/s",
        )?;
        non_negative("barometer.reference_rate_walk", self.reference_rate_walk)?;
        at_most(
            "barometer.reference_rate_walk",
            self.reference_rate_walk,
            1.0,
            " m/s per sqrt(s)",
        )?;
        non_negative(
            "barometer.reference_extrapolate_s",
            self.reference_extrapolate_s,
        )?;
        positive("barometer.min_pa", self.min_pa)?;
        if self.max_pa <= self.min_pa {
            return Err(Invalid::new(
                "barometer.max_pa",
                "must be greater than barometer.min_pa",
            ));
        }
        Ok(())
    }
}
