//! Noise levels: from the sensor profile, overridden by explicit config
//! values, and — for the `auto` profile — adapted from the data. Fixed-size
//! state only: a few numbers per estimator, no buffers that grow.

use altifuse_pipeline::config::{FilterConfig, SensorProfile};

/// Starting noise levels of one sensor class.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfileNoise {
    /// Vertical accelerometer white noise std per sample, m/s².
    pub accel_mps2: f64,
    /// Barometer height noise std (thermal + electronic), m.
    pub baro_m: f64,
    /// Barometer quantisation step, m.
    pub baro_quantization_m: f64,
}

impl ProfileNoise {
    pub fn of(profile: SensorProfile) -> Self {
        match profile {
            // The paper (II-C): ~1 m std in total, of which a good part is the
            // coarse 0.2 m resolution.
            // Accelerometer 0.002 m/s²/√Hz (datasheet class) at 200 Hz.
            SensorProfile::Mtig => Self {
                accel_mps2: 0.028,
                baro_m: 1.0,
                baro_quantization_m: 0.2,
            },
            // Current phone-class barometers (~1 Pa rms ≈ 0.1 m, 25 Hz, LSB
            // 1/4096 hPa ≈ 2 mm); accelerometers in low-power mode with handling
            // vibration ≈ 0.01 m/s²/√Hz, 0.14 m/s² per sample at 200 Hz.
            SensorProfile::Phone => Self {
                accel_mps2: 0.14,
                baro_m: 0.1,
                baro_quantization_m: 0.002,
            },
            // Unknown: a typical MEMS accelerometer (~0.002 m/s²/√Hz at 200 Hz)
            // until the first rest corrects it; the barometer in between.
            SensorProfile::Auto => Self {
                accel_mps2: 0.03,
                baro_m: 0.5,
                baro_quantization_m: 0.0,
            },
        }
    }
}

/// The noise levels the filter uses, and which of them adapt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseLevels {
    pub accel_var: f64,
    /// Barometer measurement variance σ² + q²/12 (quantisation as uniform noise).
    pub baro_var: f64,
    pub adapt_accel: bool,
    pub adapt_baro: bool,
}

impl NoiseLevels {
    /// Profile values, explicit non-zero config values override them; with the
    /// `auto` profile whatever was not given explicitly is adapted from the data.
    pub fn resolve(cfg: &FilterConfig) -> Self {
        let p = ProfileNoise::of(cfg.profile);
        let pick = |explicit: f64, profile: f64| if explicit > 0.0 { explicit } else { profile };
        let accel = pick(cfg.accel_noise_mps2, p.accel_mps2);
        let baro = pick(cfg.baro_noise_m, p.baro_m);
        let q = pick(cfg.baro_quantization_m, p.baro_quantization_m);
        let auto = cfg.profile == SensorProfile::Auto;
        Self {
            accel_var: accel * accel,
            baro_var: baro * baro + q * q / 12.0,
            adapt_accel: auto && cfg.accel_noise_mps2 == 0.0,
            adapt_baro: auto && cfg.baro_noise_m == 0.0,
        }
    }
}

/// Barometer noise variance from the data: the residual of each height
/// against the straight line through its two neighbours (a local fit that
/// follows any smooth motion: ½·a·Δt² is mm at 7–25 Hz). For white noise of
/// variance σ², Var(r) = σ²·(1 + w² + (1 − w)²), w the neighbour weight; the
/// estimate therefore includes the quantisation, as it should. Residuals
/// beyond 4σ are clipped so that spikes do not inflate it. The starting
/// value is used until `BARO_FIRST_RESIDUALS` residuals are in: one residual
/// is a χ²(1) draw (a quantised barometer gives exact zeros), and the first
/// one alone used to set the variance, to nothing at worst, after which the
/// 4σ clip held it there and one spike threw the filter metres off
/// (simulated MTi-G lift, seed 5: 12.9 m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroNoiseEstimator {
    prev: [(f64, f64); 2],
    have: u8,
    n: u32,
    var: f64,
    prior: f64,
}

/// Memory of the adaptive estimates, in samples.
const BARO_MEMORY: f64 = 300.0;
/// Residuals averaged before the estimate replaces the starting value.
const BARO_FIRST_RESIDUALS: u32 = 10;

impl BaroNoiseEstimator {
    pub fn new(initial_var: f64) -> Self {
        Self {
            prev: [(0.0, 0.0); 2],
            have: 0,
            n: 0,
            var: initial_var,
            prior: initial_var,
        }
    }

    pub fn variance(&self) -> f64 {
        if self.settled() {
            self.var
        } else {
            self.prior
        }
    }

    /// Number of residuals seen so far.
    pub fn count(&self) -> u32 {
        self.n
    }

    /// The estimate has replaced the starting value.
    pub fn settled(&self) -> bool {
        self.n >= BARO_FIRST_RESIDUALS
    }

    pub fn push(&mut self, t: f64, h: f64) {
        if self.have == 2 {
            let (t0, h0) = self.prev[0];
            let (t1, h1) = self.prev[1];
            let span = t - t0;
            if span > 0.0 && t1 > t0 && t > t1 {
                let w = (t1 - t0) / span;
                let line = h0 + (h - h0) * w;
                let r = h1 - line;
                let gain = 1.0 + w * w + (1.0 - w) * (1.0 - w);
                let sample = r * r / gain;
                // The first residuals are averaged as they come: clipping them
                // against an estimate made of one or two would hold it down.
                let sample = if self.n < BARO_FIRST_RESIDUALS {
                    sample
                } else {
                    sample.min(16.0 * self.var.max(1e-8))
                };
                self.n = self.n.saturating_add(1);
                // Running mean first, then an exponential memory.
                let alpha = (1.0 / self.n as f64).max(1.0 / BARO_MEMORY);
                self.var += alpha * (sample - self.var);
            }
        }
        self.prev[0] = self.prev[1];
        self.prev[1] = (t, h);
        self.have = (self.have + 1).min(2);
    }

    /// Forget the neighbours (after a gap the local line means nothing).
    pub fn break_sequence(&mut self) {
        self.have = 0;
    }
}

/// Accelerometer noise from the data, at rest, as the filter needs it: the
/// level of the acceleration error's spectrum near 0 Hz (what integrates into
/// height), expressed as the per-sample variance of white noise with that
/// level. It is measured from the differences of consecutive block means
/// (blocks of `ACCEL_BLOCK_S`): for white noise of variance σ² over n-sample
/// blocks, Var(m_k − m_{k−1})/2 · n = σ²; noise that the sensor low-passes
/// internally is measured at its real low-frequency level, not at its
/// (smaller) per-sample variance; and a standing person's slow sway, which
/// is not sensor noise, hardly differs between neighbouring blocks. The
/// first `ACCEL_SETTLE_S` of every rest are skipped (the motion before it
/// still rings), and single blocks beyond 16× the estimate are clipped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelNoiseEstimator {
    var: f64,
    weight_s: f64,
    rest_s: f64,
    block_sum: f64,
    block_n: u32,
    block_s: f64,
    prev_mean: Option<f64>,
}

/// Memory of the at-rest accelerometer noise, s.
const ACCEL_MEMORY_S: f64 = 30.0;
/// Block length of the block-mean differences, s.
pub const ACCEL_BLOCK_S: f64 = 0.05;
/// Skipped at the start of every rest, s.
pub const ACCEL_SETTLE_S: f64 = 0.5;

impl AccelNoiseEstimator {
    pub fn new(initial_var: f64) -> Self {
        Self {
            var: initial_var,
            weight_s: 0.0,
            rest_s: 0.0,
            block_sum: 0.0,
            block_n: 0,
            block_s: 0.0,
            prev_mean: None,
        }
    }

    /// Per-sample variance of white noise with the measured low-frequency level, (m/s²)².
    pub fn variance(&self) -> f64 {
        self.var
    }

    /// Seconds of rest the estimate is based on (saturates at the memory).
    pub fn weight_s(&self) -> f64 {
        self.weight_s
    }

    /// One IMU sample at rest: `dt` its time step, `accel` its vertical acceleration.
    #[inline]
    pub fn push_rest(&mut self, dt: f64, accel: f64) {
        self.rest_s += dt;
        if self.rest_s < ACCEL_SETTLE_S {
            return;
        }
        self.block_sum += accel;
        self.block_n += 1;
        self.block_s += dt;
        if self.block_s < ACCEL_BLOCK_S {
            return;
        }
        let n = self.block_n as f64;
        let mean = self.block_sum / n;
        let span = self.block_s;
        self.block_sum = 0.0;
        self.block_n = 0;
        self.block_s = 0.0;
        if let Some(prev) = self.prev_mean.replace(mean) {
            let d = mean - prev;
            let sample = (0.5 * d * d * n).min(16.0 * self.var.max(1e-8));
            self.weight_s = (self.weight_s + span).min(ACCEL_MEMORY_S);
            let alpha = span / self.weight_s.max(span);
            self.var += alpha * (sample - self.var);
        }
    }

    /// The rest ended (or a sample was unusable): the next rest starts afresh.
    #[inline]
    pub fn interrupt(&mut self) {
        self.rest_s = 0.0;
        self.block_sum = 0.0;
        self.block_n = 0;
        self.block_s = 0.0;
        self.prev_mean = None;
    }
}
