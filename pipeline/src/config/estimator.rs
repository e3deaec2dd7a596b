use serde::{Deserialize, Serialize};

use super::{non_negative, positive, Invalid};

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
}

impl Default for OrientationConfig {
    fn default() -> Self {
        Self {
            always_estimate: false,
            kp: 1.0,
            ki: 0.01,
        }
    }
}

impl OrientationConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        non_negative("orientation.kp", self.kp)?;
        non_negative("orientation.ki", self.ki)
    }
}

/// Pressure → height, and the reference barometer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BarometerConfig {
    /// P0 of eq. 5, Pa.
    pub sea_level_pa: f64,
    /// Subtract the stationary reference barometer's height change when present.
    pub use_reference: bool,
    /// Smoothing time constant of the reference barometer, s (0 = none).
    pub reference_smoothing_s: f64,
    /// Pressures outside this range are invalid, Pa.
    pub min_pa: f64,
    pub max_pa: f64,
}

impl Default for BarometerConfig {
    fn default() -> Self {
        Self {
            sea_level_pa: 101_325.0,
            use_reference: true,
            reference_smoothing_s: 10.0,
            min_pa: 30_000.0,
            max_pa: 120_000.0,
        }
    }
}

impl BarometerConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        positive("barometer.sea_level_pa", self.sea_level_pa)?;
        non_negative(
            "barometer.reference_smoothing_s",
            self.reference_smoothing_s,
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

/// Which Kalman filter `fuse` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FilterMode {
    /// The paper's 2-state [h, v] filter, σ_a = 0.08 m/s², σ_baro = 1 m.
    Paper,
    /// 3 states [h, v, bias], gating, rest detection, adapted noise.
    #[default]
    Default,
}

/// Sensor noise profile the filter starts from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorProfile {
    /// Unknown sensor: start generic and adapt the noise levels from the data.
    #[default]
    Auto,
    /// The paper's MTi-G: baro ~1 m noise, 0.2 m steps, 7 Hz.
    Mtig,
    /// Phone-class: baro ~0.1 m noise, ~25 Hz.
    Phone,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    pub mode: FilterMode,
    pub profile: SensorProfile,
    /// Accelerometer (vertical) white noise std, m/s²; 0 = from profile / adapted.
    pub accel_noise_mps2: f64,
    /// Barometer height noise std, m; 0 = from profile / adapted.
    pub baro_noise_m: f64,
    /// Barometer quantisation step, m (adds step²/12 to the variance); 0 = from profile.
    pub baro_quantization_m: f64,
    /// Bias random walk, m/s² per √s.
    pub bias_random_walk: f64,
    /// Initial bias std, m/s².
    pub initial_bias_std_mps2: f64,
    /// Innovation gate in standard deviations; barometer samples beyond it are rejected.
    pub gate_sigma: f64,
    /// Zero-velocity updates when at rest.
    pub zupt: bool,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            mode: FilterMode::Default,
            profile: SensorProfile::Auto,
            accel_noise_mps2: 0.0,
            baro_noise_m: 0.0,
            baro_quantization_m: 0.0,
            bias_random_walk: 0.0005,
            initial_bias_std_mps2: 0.1,
            gate_sigma: 5.0,
            zupt: true,
        }
    }
}

impl FilterConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        non_negative("filter.accel_noise_mps2", self.accel_noise_mps2)?;
        non_negative("filter.baro_noise_m", self.baro_noise_m)?;
        non_negative("filter.baro_quantization_m", self.baro_quantization_m)?;
        non_negative("filter.bias_random_walk", self.bias_random_walk)?;
        non_negative("filter.initial_bias_std_mps2", self.initial_bias_std_mps2)?;
        positive("filter.gate_sigma", self.gate_sigma)
    }
}
