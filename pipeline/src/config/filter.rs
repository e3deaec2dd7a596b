use serde::{Deserialize, Serialize};

use super::{non_negative, positive, Invalid};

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
