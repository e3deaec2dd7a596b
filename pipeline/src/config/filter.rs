use serde::{Deserialize, Serialize};

use super::{at_most, non_negative, positive, Invalid};

/// Which Kalman filter `fuse` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FilterMode {
    /// The paper's 2-state [h, v] filter, σ_a = 0.08 m/s², σ_baro = 1 m.
    Paper,
    /// [h, v] and the accelerometer bias (see [`BiasFrame`]), gating, rest
    /// detection, adapted noise.
    #[default]
    Default,
}

/// How the default filter models the accelerometer bias.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BiasFrame {
    /// A vector in the sensor frame (3 states), projected on the vertical
    /// with the orientation, plus an error along the vertical (eq. 4's δg):
    /// a turn of the sensor does not look like motion.
    #[default]
    Sensor,
    /// One number along the vertical (the paper's proposal): re-learned
    /// after every change of attitude.
    Vertical,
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
    pub bias_frame: BiasFrame,
    /// Accelerometer (vertical) white noise std per sample, m/s²; 0 = from profile / adapted.
    pub accel_noise_mps2: f64,
    /// Barometer height noise std, m; 0 = from profile / adapted.
    pub baro_noise_m: f64,
    /// Barometer quantisation step, m (adds step²/12 to the variance); 0 = from profile.
    pub baro_quantization_m: f64,
    /// Bias random walk, m/s² per √s.
    pub bias_random_walk: f64,
    /// Initial std of the accelerometer error along the vertical (eq. 4's
    /// error in the assumed g, a common scale error; with `bias_frame =
    /// "vertical"` all of the bias), m/s².
    pub initial_bias_std_mps2: f64,
    /// Initial std of each axis of the sensor-frame bias vector
    /// (`bias_frame = "sensor"`), m/s².
    pub initial_bias_sensor_std_mps2: f64,
    /// Acceleration error during motion as a fraction of the net vertical
    /// acceleration (gain error, eq. 2, and tilt-coupled horizontal
    /// acceleration), added to the accelerometer noise.
    pub motion_accel_error: f64,
    /// Estimate the weather the reference barometer did not remove as a
    /// state of its own (a first-order Gauss–Markov process), learned from
    /// the barometer while at rest.
    pub weather_state: bool,
    /// Its std, as a multiple of the reference's own drift uncertainty
    /// (the std of the reference filter's error) …
    pub weather_reference_factor: f64,
    /// … or, without a reference barometer, this std, m (0: not estimated) …
    pub weather_unreferenced_std_m: f64,
    /// … and its time constant, s.
    pub weather_tau_s: f64,
    /// Innovation gate in standard deviations; barometer samples beyond it are rejected.
    pub gate_sigma: f64,
    /// After rejecting every barometer sample for this long, the gate re-opens
    /// (the covariance is inflated so the filter follows the barometer again), s.
    pub gate_reopen_s: f64,
    /// A timestamp gap longer than this is not integrated; the covariance grows instead, s.
    pub max_dt_s: f64,
    /// Zero-velocity updates when at rest.
    pub zupt: bool,
    /// Std of the zero-velocity pseudo-measurement, m/s.
    pub zupt_velocity_std_mps: f64,
    /// Rest: the low-passed (≈ 3 Hz) net vertical acceleration must stay within
    /// this (plus the bias uncertainty, at most as much again) for 0.3 s, m/s².
    pub rest_accel_std_mps2: f64,
    /// Rest: the low-passed gyro norm must stay below this, rad/s.
    pub rest_gyro_rps: f64,
    /// Rest: the barometer's height rate over `rest_baro_window_s` must be below this
    /// (plus its own 3σ noise), m/s; this is what keeps a cruising elevator from a ZUPT.
    pub rest_baro_rate_mps: f64,
    /// Window of the barometer height rate, s.
    pub rest_baro_window_s: f64,
    /// How late the barometer's samples are, s: each measured the pressure
    /// this long before its timestamp (Apple's altimeter output: ~3 s;
    /// `altifuse-bench real`'s delay scan tells). The filter then runs this
    /// far behind, where the barometer's samples belong, and each estimate
    /// is carried forward to the newest IMU sample. 0 = on time; at most 10.
    pub baro_delay_s: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            mode: FilterMode::Default,
            profile: SensorProfile::Auto,
            bias_frame: BiasFrame::Sensor,
            accel_noise_mps2: 0.0,
            baro_noise_m: 0.0,
            baro_quantization_m: 0.0,
            bias_random_walk: 0.0005,
            initial_bias_std_mps2: 0.1,
            initial_bias_sensor_std_mps2: 0.05,
            motion_accel_error: 0.03,
            weather_state: false,
            weather_reference_factor: 2.0,
            weather_unreferenced_std_m: 0.0,
            weather_tau_s: 60.0,
            gate_sigma: 5.0,
            gate_reopen_s: 2.0,
            max_dt_s: 0.5,
            zupt: true,
            zupt_velocity_std_mps: 0.02,
            rest_accel_std_mps2: 0.1,
            rest_gyro_rps: 0.2,
            rest_baro_rate_mps: 0.15,
            rest_baro_window_s: 2.0,
            baro_delay_s: 0.0,
        }
    }
}

/// The longest barometer delay the filter can run behind by, s.
pub const MAX_BARO_DELAY_S: f64 = 10.0;

impl FilterConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        // noise and std keys: 0 (from the profile, adapted, or off) up to a bound
        for (key, v, max, unit) in [
            (
                "filter.accel_noise_mps2",
                self.accel_noise_mps2,
                10.0,
                " m/s2",
            ),
            ("filter.baro_noise_m", self.baro_noise_m, 100.0, " m"),
            (
                "filter.baro_quantization_m",
                self.baro_quantization_m,
                100.0,
                " m",
            ),
            (
                "filter.bias_random_walk",
                self.bias_random_walk,
                1.0,
                " m/s2 per sqrt(s)",
            ),
            (
                "filter.initial_bias_std_mps2",
                self.initial_bias_std_mps2,
                10.0,
                " m/s2",
            ),
            (
                "filter.initial_bias_sensor_std_mps2",
                self.initial_bias_sensor_std_mps2,
                10.0,
                " m/s2",
            ),
            (
                "filter.motion_accel_error",
                self.motion_accel_error,
                1.0,
                "",
            ),
            (
                "filter.weather_reference_factor",
                self.weather_reference_factor,
                100.0,
                "",
            ),
            (
                "filter.weather_unreferenced_std_m",
                self.weather_unreferenced_std_m,
                1000.0,
                " m",
            ),
        ] {
            non_negative(key, v)?;
            at_most(key, v, max, unit)?;
        }
        positive("filter.weather_tau_s", self.weather_tau_s)?;
        positive("filter.gate_sigma", self.gate_sigma)?;
        positive("filter.gate_reopen_s", self.gate_reopen_s)?;
        positive("filter.max_dt_s", self.max_dt_s)?;
        for (key, v, max, unit) in [
            (
                "filter.zupt_velocity_std_mps",
                self.zupt_velocity_std_mps,
                10.0,
                " m/s",
            ),
            (
                "filter.rest_accel_std_mps2",
                self.rest_accel_std_mps2,
                10.0,
                " m/s2",
            ),
        ] {
            positive(key, v)?;
            at_most(key, v, max, unit)?;
        }
        positive("filter.rest_gyro_rps", self.rest_gyro_rps)?;
        positive("filter.rest_baro_rate_mps", self.rest_baro_rate_mps)?;
        positive("filter.rest_baro_window_s", self.rest_baro_window_s)?;
        non_negative("filter.baro_delay_s", self.baro_delay_s)?;
        if self.baro_delay_s > MAX_BARO_DELAY_S {
            return Err(Invalid::new(
                "filter.baro_delay_s",
                format!(
                    "must be at most {MAX_BARO_DELAY_S} s, got {}",
                    self.baro_delay_s
                ),
            ));
        }
        Ok(())
    }
}
