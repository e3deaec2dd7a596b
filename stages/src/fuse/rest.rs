//! Rest detection. The accelerometer and gyro alone cannot tell standing
//! still from an elevator cruising at constant speed (both read a steady
//! 1 g); the barometer can: at rest its height rate over a few seconds is ~0,
//! in a lift it is ~1.5 m/s. Rest therefore needs all three — a quiet IMU, a
//! flat barometer and a small filter velocity (checked by the caller).

/// Quiet-IMU test on exponentially weighted statistics (O(1) per sample).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuStillness {
    mean: f64,
    var: f64,
    gyro: f64,
    started: bool,
}

/// Time constant of the IMU statistics, s.
pub const IMU_WINDOW_S: f64 = 0.5;

impl Default for ImuStillness {
    fn default() -> Self {
        Self::new()
    }
}

impl ImuStillness {
    pub fn new() -> Self {
        Self {
            mean: 0.0,
            var: 1.0,
            gyro: 1.0,
            started: false,
        }
    }

    /// Variance of the vertical acceleration over the window, (m/s²)².
    pub fn variance(&self) -> f64 {
        self.var
    }

    /// Mean vertical acceleration over the window, m/s².
    pub fn mean(&self) -> f64 {
        self.mean
    }

    /// Feeds one valid sample.
    #[inline]
    pub fn push(&mut self, dt: f64, accel: f64, gyro_norm: f64) {
        if !self.started {
            self.mean = accel;
            self.var = 1.0;
            self.gyro = gyro_norm;
            self.started = true;
            return;
        }
        let alpha = (dt / IMU_WINDOW_S).clamp(0.0, 1.0);
        let d = accel - self.mean;
        self.mean += alpha * d;
        self.var = (1.0 - alpha) * (self.var + alpha * d * d);
        self.gyro += alpha * (gyro_norm - self.gyro);
    }

    #[inline]
    pub fn still(&self, accel_std: f64, gyro_rps: f64) -> bool {
        self.started && self.var < accel_std * accel_std && self.gyro < gyro_rps
    }
}

/// Capacity of the barometer window: 2 s of a 25 Hz barometer with room to
/// spare; faster barometers are thinned to fit.
pub const BARO_WINDOW_CAP: usize = 64;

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
        // Drop samples older than the window.
        while self.len > 0 {
            let oldest = (self.head + BARO_WINDOW_CAP - self.len) % BARO_WINDOW_CAP;
            if t - self.t[oldest] > self.window_s {
                self.len -= 1;
            } else {
                break;
            }
        }
    }

    /// The slope, when the window spans at least 3/4 of its length with ≥ 5
    /// samples; `noise_var` is the barometer's variance (for the slope's std).
    pub fn rate(&self, noise_var: f64) -> Option<Rate> {
        if self.len < 5 {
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
