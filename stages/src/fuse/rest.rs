//! Rest detection. The accelerometer and gyro alone cannot tell standing
//! still from an elevator cruising at constant speed (both read a steady
//! 1 g); the barometer can: at rest its height rate over a few seconds is ~0,
//! in a lift it is ~1.5 m/s. Rest therefore needs all three — a quiet IMU, a
//! flat barometer and a small filter velocity (checked by the caller).

/// Quiet-IMU test, O(1) per sample.
///
/// The vertical acceleration and the gyro norm are first low-passed
/// (`PREFILTER_S`): a person's motion lives below a few Hz, the sensors'
/// white noise is spread to half the sample rate, so a phone-class
/// 0.14 m/s² per-sample noise shrinks ~5× and one threshold fits every
/// sensor. A sample is quiet when the low-passed net acceleration and
/// rotation are small; the IMU is still after `QUIET_HOLD_S` of quiet
/// samples. (A windowed variance would lag: after a vigorous move it takes
/// seconds to decay, and the velocity error integrates meanwhile.) The raw
/// variance over ~0.5 s is kept as well: at rest it is the accelerometer's noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuStillness {
    lp: f64,
    gyro: f64,
    raw_mean: f64,
    raw_var: f64,
    quiet_s: f64,
    started: bool,
    /// A sample since the start was not quiet, or the stream was broken.
    moved: bool,
}

/// Time constant of the raw variance, s.
pub const IMU_WINDOW_S: f64 = 0.5;
/// Time constant of the low-pass before the quiet test, s (≈ 3 Hz).
pub const PREFILTER_S: f64 = 0.05;
/// Quiet for this long = still, s.
pub const QUIET_HOLD_S: f64 = 0.3;

impl Default for ImuStillness {
    fn default() -> Self {
        Self::new()
    }
}

/// |net| < limit + min(√bias_var, limit), without the square root: past
/// `limit`, the excess squared against the variance (a negative variance,
/// rounding, or a NaN one count as 0, as `f64::max(0.0)` made them before).
#[inline]
fn accel_quiet(net: f64, bias_var: f64, limit: f64) -> bool {
    let over = net.abs() - limit;
    over < 0.0 || (over < limit && over * over < bias_var)
}

impl ImuStillness {
    pub fn new() -> Self {
        Self {
            lp: 0.0,
            gyro: 0.0,
            raw_mean: 0.0,
            raw_var: 1.0,
            quiet_s: 0.0,
            started: false,
            moved: false,
        }
    }

    /// Variance of the raw vertical acceleration over ~0.5 s, (m/s²)².
    pub fn raw_variance(&self) -> f64 {
        self.raw_var
    }

    /// The low-passed vertical acceleration now, m/s².
    pub fn current(&self) -> f64 {
        self.lp
    }

    /// Feeds one valid sample; `bias`: the current accelerometer bias
    /// estimate and `bias_var` its variance; `gyro_limit`: rad/s. The
    /// sample is quiet while |net acceleration| < `accel_limit` + min(σ_bias,
    /// `accel_limit`) (a slow sway must not pass for rest while the bias is
    /// unknown), compared without a square root.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        dt: f64,
        accel: f64,
        gyro_norm: f64,
        bias: f64,
        bias_var: f64,
        accel_limit: f64,
        gyro_limit: f64,
    ) {
        if !self.started {
            self.lp = accel;
            self.raw_mean = accel;
            self.gyro = gyro_norm;
            self.started = true;
            return;
        }
        let beta = (dt / PREFILTER_S).clamp(0.0, 1.0);
        self.lp += beta * (accel - self.lp);
        self.gyro += beta * (gyro_norm - self.gyro);
        let alpha = (dt / IMU_WINDOW_S).clamp(0.0, 1.0);
        let d = accel - self.raw_mean;
        self.raw_mean += alpha * d;
        self.raw_var = (1.0 - alpha) * (self.raw_var + alpha * d * d);
        let quiet = accel_quiet(self.lp - bias, bias_var, accel_limit) && self.gyro < gyro_limit;
        self.quiet_s = if quiet { self.quiet_s + dt } else { 0.0 };
        self.moved |= !quiet;
    }

    /// Forget the quiet time (after a gap or an invalid sample).
    pub fn interrupt(&mut self) {
        self.quiet_s = 0.0;
        self.moved = true;
    }

    /// Every sample since the first was quiet: the IMU may not have moved
    /// since the start.
    #[inline]
    pub fn never_moved(&self) -> bool {
        !self.moved
    }

    #[inline]
    pub fn still(&self) -> bool {
        self.started && self.quiet_s >= QUIET_HOLD_S
    }
}

/// Capacity of the barometer window: 2 s of a 25 Hz barometer with room to
/// spare; faster barometers are thinned to fit.
pub const BARO_WINDOW_CAP: usize = 64;

/// Fewest samples a rate is fitted to; a barometer too slow to give them
/// within the window (under 2.5 Hz for 2 s: FORMAT.md's barometers go down
/// to 1 Hz) keeps this many, over up to `SLOW_WINDOW_FACTOR` windows.
pub const RATE_MIN_SAMPLES: usize = 5;
/// How far a slow barometer's window may stretch, in windows: 4.5 s, in
/// which FORMAT.md's slowest, 1 Hz with some jitter, gives its five. Not
/// further: on the CoreMotion episodes (0.7 Hz, five samples in 5.7 s) rest
/// was then detected, but 3 of 6 came out further from Apple's altitude and a
/// lift ride was lost — a window that long still holds the samples from
/// before a ride has begun.
pub const SLOW_WINDOW_FACTOR: f64 = 2.25;

/// Barometer height rate by least squares over a sliding time window
/// (fixed-size ring buffer, barometer rate only).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroRate {
    t: [f64; BARO_WINDOW_CAP],
    h: [f64; BARO_WINDOW_CAP],
    head: usize,
    len: usize,
    window_s: f64,
    min_spacing_s: f64,
}

/// A rate estimate: slope and its standard deviation for the given noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rate {
    pub mps: f64,
    pub std_mps: f64,
}

impl BaroRate {
    pub fn new(window_s: f64) -> Self {
        Self {
            t: [0.0; BARO_WINDOW_CAP],
            h: [0.0; BARO_WINDOW_CAP],
            head: 0,
            len: 0,
            window_s,
            min_spacing_s: window_s / (BARO_WINDOW_CAP as f64 - 2.0),
        }
    }

    pub fn clear(&mut self) {
        self.len = 0;
    }

    fn newest_t(&self) -> Option<f64> {
        (self.len > 0).then(|| self.t[(self.head + BARO_WINDOW_CAP - 1) % BARO_WINDOW_CAP])
    }

    pub fn push(&mut self, t: f64, h: f64) {
        if let Some(last) = self.newest_t() {
            if t - last < self.min_spacing_s {
                return; // thinned: the window holds at most CAP samples
            }
        }
        self.t[self.head] = t;
        self.h[self.head] = h;
        self.head = (self.head + 1) % BARO_WINDOW_CAP;
        self.len = (self.len + 1).min(BARO_WINDOW_CAP);
        // Drop samples older than the window (a slow barometer's fewest
        // samples older than the stretched window).
        while self.len > 0 {
            let oldest = (self.head + BARO_WINDOW_CAP - self.len) % BARO_WINDOW_CAP;
            let age = t - self.t[oldest];
            if age > self.window_s
                && (self.len > RATE_MIN_SAMPLES || age > SLOW_WINDOW_FACTOR * self.window_s)
            {
                self.len -= 1;
            } else {
                break;
            }
        }
    }

    /// The slope, when the window spans at least 3/4 of its length with ≥ 5
    /// samples; `noise_var` is the barometer's variance (for the slope's std).
    pub fn rate(&self, noise_var: f64) -> Option<Rate> {
        if self.len < RATE_MIN_SAMPLES {
            return None;
        }
        let newest = self.newest_t()?;
        let start = (self.head + BARO_WINDOW_CAP - self.len) % BARO_WINDOW_CAP;
        if newest - self.t[start] < 0.75 * self.window_s {
            return None;
        }
        let n = self.len as f64;
        let (mut st, mut sh) = (0.0, 0.0);
        for i in 0..self.len {
            let k = (start + i) % BARO_WINDOW_CAP;
            st += self.t[k] - newest;
            sh += self.h[k];
        }
        let (mt, mh) = (st / n, sh / n);
        let (mut stt, mut sth) = (0.0, 0.0);
        for i in 0..self.len {
            let k = (start + i) % BARO_WINDOW_CAP;
            let dt = self.t[k] - newest - mt;
            stt += dt * dt;
            sth += dt * (self.h[k] - mh);
        }
        if stt <= 0.0 {
            return None;
        }
        Some(Rate {
            mps: sth / stt,
            std_mps: (noise_var / stt).sqrt(),
        })
    }
}

#[cfg(test)]
mod accel_quiet_tests {
    use super::accel_quiet;

    /// What the stage compared before, with the square root.
    fn with_sqrt(net: f64, bias_var: f64, limit: f64) -> bool {
        net.abs() < limit + bias_var.max(0.0).sqrt().min(limit)
    }

    #[test]
    fn agrees_with_the_square_root_form() {
        let limit = 0.05;
        let vars = [-1e-18, 0.0, 1e-6, 4e-4, 2.5e-3, 1e-2, 1.0, f64::NAN];
        let mut checked = 0;
        for &v in &vars {
            for i in -400..=400 {
                let net = i as f64 * 3.7e-4;
                // exactly on the boundary the two may round apart; nowhere else
                let sb = v.max(0.0).sqrt().min(limit);
                if (net.abs() - (limit + sb)).abs() < 1e-12 {
                    continue;
                }
                assert_eq!(
                    accel_quiet(net, v, limit),
                    with_sqrt(net, v, limit),
                    "net {net}, var {v}"
                );
                checked += 1;
            }
        }
        assert!(checked > 6000);
        assert!(accel_quiet(0.0699, 4e-4, limit)); // under 0.05 + 0.02
        assert!(!accel_quiet(0.071, 4e-4, limit));
        assert!(!accel_quiet(0.051, f64::NAN, limit));
        assert!(!accel_quiet(0.1, 1.0, limit));
    }
}
