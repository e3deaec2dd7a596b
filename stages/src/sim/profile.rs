//! Sensor profiles (the numbers, with where they come from) and the error
//! parameters drawn from them for one simulated device.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::SensorKind;

/// True local gravity of the simulated site. Deliberately not the 9.81 a
/// configuration assumes, so the "error in assumed g" of eq. 3/4 is present
/// (9.8123 m/s² is about the value at 50° N near sea level).
pub const TRUE_GRAVITY_MPS2: f64 = 9.8123;

/// Standard pressure of eq. 5.
pub const P0_PA: f64 = 101_325.0;

/// Pressure at absolute altitude `alt_m`: the inverse of eq. 5.
pub fn pressure_at(alt_m: f64) -> f64 {
    P0_PA * (1.0 - alt_m / 44_330.0).powf(5.255)
}

/// Altitude of pressure `p_pa`: eq. 5.
pub fn altitude_of(p_pa: f64) -> f64 {
    44_330.0 * (1.0 - (p_pa / P0_PA).powf(1.0 / 5.255))
}

/// |dP/dh| at absolute altitude `alt_m`, Pa/m (≈ 12.0 Pa/m at sea level).
pub fn pressure_gradient(alt_m: f64) -> f64 {
    P0_PA * 5.255 / 44_330.0 * (1.0 - alt_m / 44_330.0).powf(4.255)
}

/// The fixed characteristics of a sensor class.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorProfile {
    /// Accelerometer white-noise density, m/s²/√Hz. Per-sample std = density·√rate.
    pub accel_noise_density: f64,
    /// Range of |D_ii| of the gain error K = I + D (eq. 2), drawn per axis.
    pub accel_gain_error: (f64, f64),
    /// Range of |b_i| of the constant accelerometer bias (eq. 2), m/s², drawn per axis.
    pub accel_bias: (f64, f64),
    /// Bias instability: a first-order Gauss–Markov process per axis, std (m/s²) and time constant (s).
    pub accel_bias_instability: f64,
    pub accel_bias_tau_s: f64,
    /// Gyroscope white-noise density, rad/s/√Hz.
    pub gyro_noise_density: f64,
    /// Largest |constant gyro bias| per axis, rad/s.
    pub gyro_bias_max: f64,
    /// AHRS tilt error: Gauss–Markov per horizontal axis, std (rad) and time constant (s).
    pub tilt_error_std: f64,
    pub tilt_error_tau_s: f64,
    /// Largest constant heading error of the AHRS, rad (irrelevant to height, present for realism).
    pub heading_error_max: f64,
    /// Worn barometer: rate (Hz), white height noise (m), quantisation step (Pa).
    pub baro_rate_hz: f64,
    pub baro_noise_m: f64,
    pub baro_quant_pa: f64,
    /// Stationary reference barometer: rate, noise, quantisation.
    pub ref_rate_hz: f64,
    pub ref_noise_m: f64,
    pub ref_quant_pa: f64,
}

impl SensorKind {
    pub fn profile(self) -> SensorProfile {
        match self {
            SensorKind::Mtig => MTIG,
            SensorKind::Phone => PHONE,
        }
    }
}

/// The paper's Xsens MTi-G (2008).
pub const MTIG: SensorProfile = SensorProfile {
    // MTi-G datasheet class: accelerometer noise 0.002 m/s²/√Hz.
    accel_noise_density: 0.002,
    // Xsens calibrates every unit for gain and temperature; residual gain
    // errors of 0.1–0.3 % (the paper's D stays in the model).
    accel_gain_error: (0.001, 0.003),
    // Paper: the bias must be calibrated beforehand ("bias not calibrated"
    // here). A few mg of residual bias per axis: 0.02–0.06 m/s².
    accel_bias: (0.02, 0.06),
    // In-run bias instability: slow drift of a few mm/s² over minutes (paper
    // discussion: "bias of MEMS accelerometers do change with time").
    accel_bias_instability: 0.003,
    accel_bias_tau_s: 300.0,
    // MTi-G datasheet: gyro noise 0.05 °/s/√Hz, bias stability ~1 °/s.
    gyro_noise_density: 0.05 * std::f64::consts::PI / 180.0,
    gyro_bias_max: 0.5 * std::f64::consts::PI / 180.0,
    // Paper Fig. 7: inclination error stays below 1°, typically a few tenths.
    tilt_error_std: 0.3 * std::f64::consts::PI / 180.0,
    tilt_error_tau_s: 20.0,
    heading_error_max: 3.0 * std::f64::consts::PI / 180.0,
    // Paper II-C: 7 Hz, ~1 m noise std overall, ~0.2 m quantisation
    // (0.2 m ≈ 2.4 Pa at 12.0 Pa/m).
    baro_rate_hz: 7.0,
    baro_noise_m: 1.0,
    baro_quant_pa: 2.4,
    // Paper: a second MTi-G left stationary as reference; here read at 1 Hz
    // as the mean of its 7 Hz samples (1 m / √7 ≈ 0.38 m), same quantisation.
    ref_rate_hz: 1.0,
    ref_noise_m: 0.38,
    ref_quant_pa: 2.4,
};

/// A current phone-class IMU + barometer (e.g. LSM6DSO/BMI26x + LPS22HH/BMP390).
pub const PHONE: SensorProfile = SensorProfile {
    // Datasheets give 70–180 µg/√Hz in high-performance mode, but phones run
    // low-power modes and pick up handling vibration: 0.01 m/s²/√Hz effective
    // (the low end of the 0.01–0.02 class noise seen in phone logs).
    accel_noise_density: 0.01,
    // Consumer MEMS sensitivity tolerance is ±1–2 % factory-trimmed; after the
    // OS's calibration 0.3–1 % remains.
    accel_gain_error: (0.003, 0.01),
    // Zero-g offset ±20–40 mg untrimmed; OS calibration leaves 5–15 mg.
    accel_bias: (0.05, 0.15),
    accel_bias_instability: 0.005,
    accel_bias_tau_s: 300.0,
    // BMI26x/LSM6DSO class: 0.004–0.008 °/s/√Hz; 0.01 with vibration.
    gyro_noise_density: 0.01 * std::f64::consts::PI / 180.0,
    // Residual after the OS's runtime gyro calibration.
    gyro_bias_max: 0.1 * std::f64::consts::PI / 180.0,
    // Android game-rotation-vector class tilt accuracy: about half a degree.
    tilt_error_std: 0.5 * std::f64::consts::PI / 180.0,
    tilt_error_tau_s: 20.0,
    heading_error_max: 10.0 * std::f64::consts::PI / 180.0,
    // LPS22HH/BMP390 at 25 Hz: ~0.1 m noise (1.2 Pa) with phone
    // filtering; output LSB 1/4096 hPa = 0.0244 Pa.
    baro_rate_hz: 25.0,
    baro_noise_m: 0.1,
    baro_quant_pa: 100.0 / 4096.0,
    // A stationary barometer of the same class, averaged to 1 Hz.
    ref_rate_hz: 1.0,
    ref_noise_m: 0.05,
    ref_quant_pa: 100.0 / 4096.0,
};

/// The true error parameters of one simulated device (drawn from a profile
/// and the seed). Written into the recording's comments so a user can check
/// a calibration against them.
#[derive(Debug, Clone, PartialEq)]
pub struct SimParams {
    pub gravity_mps2: f64,
    /// Diagonal of D in K = I + D (eq. 2).
    pub accel_gain_error: [f64; 3],
    /// Constant part of the bias b (eq. 2), sensor frame, m/s².
    pub accel_bias_mps2: [f64; 3],
    pub accel_bias_instability_mps2: f64,
    pub accel_bias_tau_s: f64,
    pub accel_noise_density: f64,
    /// Per-sample std at the IMU rate, m/s².
    pub accel_noise_std_mps2: f64,
    pub gyro_bias_rps: [f64; 3],
    pub gyro_noise_std_rps: f64,
    pub tilt_error_std_rad: f64,
    pub tilt_error_tau_s: f64,
    pub heading_error_rad: f64,
    pub imu_rate_hz: f64,
    pub baro_rate_hz: f64,
    pub baro_noise_pa: f64,
    pub baro_noise_m: f64,
    pub baro_quant_pa: f64,
    pub ref_rate_hz: f64,
    pub ref_noise_pa: f64,
    pub ref_noise_m: f64,
    pub ref_quant_pa: f64,
    /// Absolute altitude (eq. 5) of the trajectory's height 0.
    pub site_altitude_m: f64,
    /// Height (trajectory frame) at which the reference barometer stands.
    pub ref_height_m: f64,
    /// Linear weather trend, Pa/h, seen by both barometers.
    pub weather_drift_pa_per_h: f64,
    /// Amplitude of the slow random weather wander on top of the trend, Pa.
    pub weather_wander_pa: f64,
}

fn signed(rng: &mut ChaCha8Rng, (lo, hi): (f64, f64)) -> f64 {
    let m = rng.gen_range(lo..=hi);
    if rng.gen_bool(0.5) {
        m
    } else {
        -m
    }
}

impl SimParams {
    pub fn draw(
        profile: &SensorProfile,
        imu_rate_hz: f64,
        weather_drift_pa_per_h: f64,
        weather_wander_pa: f64,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let gain = [0; 3].map(|_| signed(rng, profile.accel_gain_error));
        let bias = [0; 3].map(|_| signed(rng, profile.accel_bias));
        let gyro_bias = [0; 3].map(|_| rng.gen_range(-1.0..=1.0) * profile.gyro_bias_max);
        let heading = rng.gen_range(-1.0..=1.0) * profile.heading_error_max;
        // A site between sea level and 500 m, so eq. 5 is exercised off P0.
        let site_altitude_m = rng.gen_range(0.0..500.0);
        let grad = pressure_gradient(site_altitude_m);
        Self {
            gravity_mps2: TRUE_GRAVITY_MPS2,
            accel_gain_error: gain,
            accel_bias_mps2: bias,
            accel_bias_instability_mps2: profile.accel_bias_instability,
            accel_bias_tau_s: profile.accel_bias_tau_s,
            accel_noise_density: profile.accel_noise_density,
            accel_noise_std_mps2: profile.accel_noise_density * imu_rate_hz.sqrt(),
            gyro_bias_rps: gyro_bias,
            gyro_noise_std_rps: profile.gyro_noise_density * imu_rate_hz.sqrt(),
            tilt_error_std_rad: profile.tilt_error_std,
            tilt_error_tau_s: profile.tilt_error_tau_s,
            heading_error_rad: heading,
            imu_rate_hz,
            baro_rate_hz: profile.baro_rate_hz,
            baro_noise_pa: profile.baro_noise_m * grad,
            baro_noise_m: profile.baro_noise_m,
            baro_quant_pa: profile.baro_quant_pa,
            ref_rate_hz: profile.ref_rate_hz,
            ref_noise_pa: profile.ref_noise_m * grad,
            ref_noise_m: profile.ref_noise_m,
            ref_quant_pa: profile.ref_quant_pa,
            site_altitude_m,
            ref_height_m: 0.8,
            weather_drift_pa_per_h,
            weather_wander_pa,
        }
    }

    /// `key = value` lines for the recording's comments.
    pub fn describe(&self) -> Vec<String> {
        let v3 = |v: [f64; 3]| format!("{:.6} {:.6} {:.6}", v[0], v[1], v[2]);
        vec![
            format!("true gravity_mps2 = {}", self.gravity_mps2),
            format!("true accel_gain (1 + D, x y z) = {}", v3(self.accel_gain_error.map(|d| 1.0 + d))),
            format!("true accel_bias_mps2 (x y z, constant part) = {}", v3(self.accel_bias_mps2)),
            format!(
                "true accel_bias_instability = Gauss-Markov std {} m/s2, tau {} s",
                self.accel_bias_instability_mps2, self.accel_bias_tau_s
            ),
            format!(
                "true accel_noise = {} m/s2/sqrt(Hz) ({:.5} m/s2 per sample at {} Hz)",
                self.accel_noise_density, self.accel_noise_std_mps2, self.imu_rate_hz
            ),
            format!("true gyro_bias_rps (x y z) = {}", v3(self.gyro_bias_rps)),
            format!("true gyro_noise_std_rps per sample = {:.6}", self.gyro_noise_std_rps),
            format!(
                "true ahrs tilt error = Gauss-Markov std {:.3} deg, tau {} s; heading error {:.2} deg",
                self.tilt_error_std_rad.to_degrees(),
                self.tilt_error_tau_s,
                self.heading_error_rad.to_degrees()
            ),
            format!(
                "true baro = {} Hz, noise {} m ({:.3} Pa), quantisation {:.4} Pa",
                self.baro_rate_hz, self.baro_noise_m, self.baro_noise_pa, self.baro_quant_pa
            ),
            format!(
                "true refbaro = {} Hz, noise {} m ({:.3} Pa), quantisation {:.4} Pa, at height {} m",
                self.ref_rate_hz, self.ref_noise_m, self.ref_noise_pa, self.ref_quant_pa, self.ref_height_m
            ),
            format!("true site altitude (eq. 5) of height 0 = {:.2} m", self.site_altitude_m),
            format!(
                "true weather drift = {} Pa/h (plus slow wander of {} Pa)",
                self.weather_drift_pa_per_h, self.weather_wander_pa
            ),
        ]
    }
}
