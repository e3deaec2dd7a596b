//! Barometer correction (paper eq. 5), reference-barometer drift removed.
//!
//! The stationary reference barometer sees the weather's pressure change
//! only; its height change since its first sample is subtracted from every
//! mobile sample (paper II-D). The reference runs at any rate (0.1–50 Hz),
//! with gaps, or not at all, and its samples arrive interleaved with the
//! mobile ones in acquisition order. The stage is causal: a mobile sample is
//! corrected with the reference samples received before it, so the daemon
//! and an offline replay compute the same bits.
//!
//! The reference is read through a small Kalman filter whose model is what
//! weather is: an unknown level, a change since the start that follows a
//! rate, and a rate that starts near 0 (`reference_rate_std_mps`) and wanders
//! slowly (`reference_rate_walk`). Its noise is estimated from its own
//! samples unless configured. What it outputs is the *change* since the
//! start: because that change is known to be 0 at the start and to grow
//! only as fast as weather can, the first noisy samples go into the unknown
//! level, not into the correction — a noisy reference (1 m class, averaged
//! to 1 Hz) no longer shakes every mobile height by its own noise, and a
//! precise one is followed closely (the filter's bandwidth follows from the
//! two noise levels). The rate carries the reference to the mobile sample's
//! time — between slow reference samples and past the last one. Past
//! `reference_extrapolate_s` without a reference sample the drift is held,
//! not extrapolated further, and `referenced` is 0.
//!
//! A pressure change faster than weather (a building's ventilation, a door,
//! a squall: tens to hundreds of Pa in a minute) is seen by both barometers
//! and must be taken out too, but the weather model follows it only at the
//! pace of its slow rate: +200 Pa in 60 s left 3–7 m in the corrected
//! height for minutes. Such a change shows in the reference's innovations
//! as a run of one sign; a CUSUM finds it (two reference samples at least,
//! no false alarm in a day of white noise at 1 Hz), and the change and the
//! rate are then reopened by what the run missed and learnt again
//! (`reference_changes` counts them).

use altifuse_pipeline::config::BarometerConfig;
use altifuse_pipeline::wire::{BaroHeight, BaroSample, BARO_REFERENCE};

use crate::fuse::noise::BaroNoiseEstimator;
use crate::Stage;

/// eq. 5: h = 44330 · (1 − (P / P0)^(1/5.255)).
pub fn pressure_to_height_m(pressure_pa: f64, p0_pa: f64) -> f64 {
    44330.0 * (1.0 - (pressure_pa / p0_pa).powf(1.0 / 5.255))
}

/// The reference's filter: state [level at the start, change since the
/// start, rate], covariance `p` (symmetric, upper triangle used).
#[derive(Debug, Clone, Copy)]
struct Reference {
    t_s: f64,
    x: [f64; 3],
    p: [[f64; 3]; 3],
    noise: BaroNoiseEstimator,
    change: ChangeDetector,
}

/// A change of the weather faster than the reference's model lets its
/// rate follow (a front, a building's ventilation, a door: tens to hundreds
/// of Pa in a minute) shows in the reference's own innovations as a run of
/// one sign. A two-sided CUSUM over the normalised innovations, each
/// clipped so that one spike alone never decides, finds it; the filter then
/// reopens the change and the rate by what the run says (see
/// [`BaroCorrect::update_reference`]) and learns them again from the next
/// samples. With white innovations a false alarm comes once in ~10⁵
/// samples (more than a day at 1 Hz).
#[derive(Debug, Clone, Copy, Default)]
struct ChangeDetector {
    up: f64,
    down: f64,
    /// When each sum last left 0 (the run's start).
    up_since_s: f64,
    down_since_s: f64,
}

/// CUSUM slack per sample (σ): runs of innovations beyond ~2σ add up.
const CHANGE_SLACK: f64 = 1.0;
/// CUSUM threshold (σ).
const CHANGE_THRESHOLD: f64 = 6.0;
/// One innovation counts at most this much (σ): two in a row are needed.
const CHANGE_CLIP: f64 = 4.5;

impl ChangeDetector {
    /// Takes one normalised innovation at time `t`; on an alarm returns the
    /// time the run began and clears both sums.
    fn push(&mut self, t: f64, nu: f64) -> Option<f64> {
        let nu = nu.clamp(-CHANGE_CLIP, CHANGE_CLIP);
        if self.up == 0.0 {
            self.up_since_s = t;
        }
        if self.down == 0.0 {
            self.down_since_s = t;
        }
        self.up = (self.up + nu - CHANGE_SLACK).max(0.0);
        self.down = (self.down - nu - CHANGE_SLACK).max(0.0);
        let since = if self.up > CHANGE_THRESHOLD {
            self.up_since_s
        } else if self.down > CHANGE_THRESHOLD {
            self.down_since_s
        } else {
            return None;
        };
        *self = Self::default();
        Some(since)
    }
}

/// Before the reference's noise can be estimated (three samples): a guess, m².
const REFERENCE_NOISE_GUESS_VAR: f64 = 0.1 * 0.1;
/// Residuals before the estimated noise is used on its own.
const REFERENCE_NOISE_SETTLE: u32 = 20;
/// No barometer is better than 1 cm (0.12 Pa), m².
const REFERENCE_NOISE_FLOOR_VAR: f64 = 0.01 * 0.01;

/// One accepted reference sample in the reference filter's log (for the
/// offline smoother): its time, its state before and after the update, and
/// the time step the prediction took.
#[derive(Debug, Clone, Copy)]
struct ReferenceStep {
    t_s: f64,
    dt: f64,
    prior: ([f64; 3], [[f64; 3]; 3]),
    post: ([f64; 3], [[f64; 3]; 3]),
}

#[derive(Debug, Clone)]
pub struct BaroCorrect {
    cfg: BarometerConfig,
    reference: Option<Reference>,
    /// Offline: the reference filter's steps, recorded for smoothing.
    reference_log: Option<Vec<ReferenceStep>>,
    /// Offline: the smoothed reference, used instead of the causal filter.
    track: Option<ReferenceTrack>,
    last_height_m: f64,
    last_raw_m: f64,
    invalid_mobile: u64,
    invalid_reference: u64,
    late_reference: u64,
    reference_changes: u64,
}

impl BaroCorrect {
    pub fn new(cfg: &BarometerConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            reference: None,
            reference_log: None,
            track: None,
            last_height_m: 0.0,
            last_raw_m: 0.0,
            invalid_mobile: 0,
            invalid_reference: 0,
            late_reference: 0,
            reference_changes: 0,
        }
    }

    /// Mobile samples with an unusable pressure (output with `valid = 0`).
    pub fn invalid_mobile(&self) -> u64 {
        self.invalid_mobile
    }

    /// Reference samples with an unusable pressure (ignored).
    pub fn invalid_reference(&self) -> u64 {
        self.invalid_reference
    }

    /// Reference samples not newer than the previous one (ignored).
    pub fn late_reference(&self) -> u64 {
        self.late_reference
    }

    /// Fast weather changes found in the reference's innovations, after
    /// which its filter learnt the change and the rate again.
    pub fn reference_changes(&self) -> u64 {
        self.reference_changes
    }

    fn usable(&self, p: f64) -> bool {
        p.is_finite() && p >= self.cfg.min_pa && p <= self.cfg.max_pa
    }

    fn reference_var(&self, noise: &BaroNoiseEstimator) -> f64 {
        if self.cfg.reference_noise_m > 0.0 {
            self.cfg.reference_noise_m.powi(2)
        } else if noise.count() < REFERENCE_NOISE_SETTLE {
            // A few residuals can be all 0 (a quantised, quiet reference):
            // do not trust such an estimate while it is settling.
            noise.variance().max(REFERENCE_NOISE_GUESS_VAR)
        } else {
            noise.variance().max(REFERENCE_NOISE_FLOOR_VAR)
        }
    }

    fn update_reference(&mut self, t: f64, h: f64) {
        let Some(mut r) = self.reference else {
            let mut noise = BaroNoiseEstimator::new(REFERENCE_NOISE_GUESS_VAR);
            noise.push(t, h);
            let var = self.reference_var(&noise);
            let s0 = self.cfg.reference_rate_std_mps;
            // The first sample is the level plus noise; the change is 0 by definition.
            let r = Reference {
                t_s: t,
                x: [h, 0.0, 0.0],
                p: [[var, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, s0 * s0]],
                noise,
                change: ChangeDetector::default(),
            };
            if let Some(log) = &mut self.reference_log {
                log.push(ReferenceStep {
                    t_s: t,
                    dt: 0.0,
                    prior: (r.x, r.p),
                    post: (r.x, r.p),
                });
            }
            self.reference = Some(r);
            return;
        };
        let dt = t - r.t_s;
        if dt.is_nan() || dt <= 0.0 {
            self.late_reference += 1;
            return;
        }
        r.t_s = t;
        r.noise.push(t, h);
        let var = self.reference_var(&r.noise);
        // Predict: change += rate·dt; the rate walks (q per second).
        let q = self.cfg.reference_rate_walk.powi(2);
        let p = &mut r.p;
        r.x[1] += r.x[2] * dt;
        let (p01, p02, p11, p12, p22) = (p[0][1], p[0][2], p[1][1], p[1][2], p[2][2]);
        p[0][1] = p01 + dt * p02;
        p[1][1] = p11 + 2.0 * dt * p12 + dt * dt * p22 + q * dt * dt * dt / 3.0;
        p[1][2] = p12 + dt * p22 + q * dt * dt / 2.0;
        p[2][2] = p22 + q * dt;
        // Update with z = level + change + noise.
        let y = h - (r.x[0] + r.x[1]);
        let gain_of = |p: &[[f64; 3]; 3]| {
            let ph = [p[0][0] + p[0][1], p[0][1] + p[1][1], p[0][2] + p[1][2]];
            (ph, ph[0] + ph[1] + var)
        };
        let (mut ph, mut s) = gain_of(p);
        if !(s > 0.0 && s.is_finite() && y.is_finite()) {
            self.late_reference += 1;
            return;
        }
        // Innovations are normalised by the reference's noise, so they say
        // nothing before that is known (a 1 m class reference taken for the
        // 0.1 m guess would look like a change in its first seconds).
        let known = self.cfg.reference_noise_m > 0.0 || r.noise.count() >= REFERENCE_NOISE_SETTLE;
        let alarm = if known {
            r.change.push(t, y / s.sqrt())
        } else {
            None
        };
        if let Some(since) = alarm {
            // The weather changed faster than the model's rate can follow:
            // the change is uncertain by what the prediction missed, and
            // the rate by that over the run's length (a ramp that began
            // `since` leaves y ≈ rate · span). The prior is widened, so
            // the smoother sees the same model.
            let span = (t - since).max(dt);
            p[1][1] += y * y;
            p[2][2] += (2.0 * y / span).powi(2);
            (ph, s) = gain_of(p);
            self.reference_changes += 1;
        }
        let prior = (r.x, *p);
        for (xi, phi) in r.x.iter_mut().zip(ph) {
            *xi += phi / s * y;
        }
        for i in 0..3 {
            for j in i..3 {
                p[i][j] -= ph[i] * ph[j] / s;
            }
        }
        // Keep the diagonal non-negative against rounding.
        for (i, row) in p.iter_mut().enumerate() {
            row[i] = row[i].max(0.0);
        }
        if let Some(log) = &mut self.reference_log {
            log.push(ReferenceStep {
                t_s: t,
                dt,
                prior,
                post: (r.x, r.p),
            });
        }
        self.reference = Some(r);
    }

    /// The reference's height change since its first sample at time `t`,
    /// the std of its error, and whether it is still current there.
    fn drift_at(&self, t: f64) -> (f64, f64, bool) {
        if let Some(track) = &self.track {
            return track.at(t, self.cfg.reference_extrapolate_s);
        }
        match &self.reference {
            None => (0.0, 0.0, false),
            Some(r) => {
                let age = t - r.t_s;
                let horizon = self.cfg.reference_extrapolate_s;
                let reach = age.clamp(-horizon, horizon);
                let p = &r.p;
                // the change's variance carried to `t` by the rate, plus the
                // rate's own walk over that reach
                let q = self.cfg.reference_rate_walk.powi(2);
                let var = p[1][1]
                    + 2.0 * reach * p[1][2]
                    + reach * reach * p[2][2]
                    + q * reach.max(0.0).powi(3) / 3.0;
                (r.x[1] + r.x[2] * reach, var.max(0.0).sqrt(), age <= horizon)
            }
        }
    }
}

impl BaroCorrect {
    /// For an offline replay that knows the whole reference record
    /// beforehand: from now on the weather subtracted at each mobile sample
    /// is the smoothed one (see [`ReferenceTrack`]), not the causal filter's.
    pub fn use_reference_track(&mut self, track: ReferenceTrack) {
        self.track = Some(track);
    }
}

/// The reference barometer's weather over a whole recording, smoothed
/// (offline): the causal filter of [`BaroCorrect`] run over every reference
/// sample, then a Rauch–Tung–Striebel pass back over it, so that the change
/// at each time is known from the reference samples on both sides. The
/// causal filter has to guess the weather's rate from the samples so far
/// (at the start, from few); the smoothed track does not.
#[derive(Debug, Clone, Default)]
pub struct ReferenceTrack {
    t_s: Vec<f64>,
    change_m: Vec<f64>,
    rate_mps: Vec<f64>,
    var_m2: Vec<f64>,
}

impl ReferenceTrack {
    /// Smooths the reference samples among `samples` (others are ignored; a
    /// disabled reference, `use_reference = false`, gives an empty track).
    pub fn from_samples<'a>(
        cfg: &BarometerConfig,
        samples: impl IntoIterator<Item = &'a BaroSample>,
    ) -> Self {
        let mut stage = BaroCorrect::new(cfg);
        stage.reference_log = Some(Vec::new());
        let mut out = BaroHeight::default();
        for s in samples {
            if s.source == BARO_REFERENCE {
                stage.process(s, &mut out);
            }
        }
        let log = stage.reference_log.take().unwrap_or_default();
        Self::smooth(&log)
    }

    /// Reference samples in the track.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    fn smooth(log: &[ReferenceStep]) -> Self {
        use nalgebra::{Matrix3, Vector3};
        let m = log.len();
        let mut track = Self {
            t_s: vec![0.0; m],
            change_m: vec![0.0; m],
            rate_mps: vec![0.0; m],
            var_m2: vec![0.0; m],
        };
        let Some(last) = log.last() else {
            return track;
        };
        let vec = |x: &[f64; 3]| Vector3::new(x[0], x[1], x[2]);
        let mat = |p: &[[f64; 3]; 3]| Matrix3::from_fn(|i, j| p[i.min(j)][i.max(j)]);
        let (mut xs, mut ps) = (vec(&last.post.0), mat(&last.post.1));
        for k in (0..m).rev() {
            let step = &log[k];
            if k + 1 < m {
                let next = &log[k + 1];
                let (xf, pf) = (vec(&step.post.0), mat(&step.post.1));
                let (xp, pp) = (vec(&next.prior.0), mat(&next.prior.1));
                let f = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, next.dt, 0.0, 0.0, 1.0);
                let bridged = pp.cholesky().map(|ch| {
                    let ct = ch.solve(&(f * pf));
                    let c = ct.transpose();
                    let p = pf + c * (ps - pp) * ct;
                    (xf + c * (xs - xp), (p + p.transpose()) * 0.5)
                });
                match bridged {
                    Some((x, p)) if x.iter().chain(p.iter()).all(|v| v.is_finite()) => {
                        xs = x;
                        ps = p;
                    }
                    _ => {
                        xs = xf;
                        ps = pf;
                    }
                }
            }
            track.t_s[k] = step.t_s;
            track.change_m[k] = xs[1];
            track.rate_mps[k] = xs[2];
            track.var_m2[k] = ps[(1, 1)].max(0.0);
        }
        track
    }

    /// The smoothed change at time `t`, its std, and whether a reference
    /// sample is within `horizon_s` of `t`: between samples interpolated,
    /// past either end carried by the rate for at most `horizon_s`.
    fn at(&self, t: f64, horizon_s: f64) -> (f64, f64, bool) {
        let n = self.t_s.len();
        if n == 0 {
            return (0.0, 0.0, false);
        }
        let i = self.t_s.partition_point(|&x| x <= t);
        let carry = |k: usize| {
            let d = t - self.t_s[k];
            let reach = d.clamp(-horizon_s, horizon_s);
            (
                self.change_m[k] + self.rate_mps[k] * reach,
                self.var_m2[k].sqrt(),
                d.abs() <= horizon_s,
            )
        };
        if i == 0 {
            return carry(0);
        }
        if i == n {
            return carry(n - 1);
        }
        let (a, b) = (i - 1, i);
        let w = (t - self.t_s[a]) / (self.t_s[b] - self.t_s[a]);
        let change = self.change_m[a] + w * (self.change_m[b] - self.change_m[a]);
        let var = self.var_m2[a] + w * (self.var_m2[b] - self.var_m2[a]);
        let near = (t - self.t_s[a]).min(self.t_s[b] - t);
        (change, var.max(0.0).sqrt(), near <= horizon_s)
    }
}

impl Stage for BaroCorrect {
    type Input = BaroSample;
    type Output = BaroHeight;

    fn process(&mut self, s: &BaroSample, out: &mut BaroHeight) -> bool {
        let t = s.header.sensor_time_s;
        let valid = self.usable(s.pressure_pa) && t.is_finite();
        if s.source == BARO_REFERENCE {
            if !self.cfg.use_reference {
                return false;
            }
            if valid {
                let h = pressure_to_height_m(s.pressure_pa, self.cfg.sea_level_pa);
                self.update_reference(t, h);
            } else {
                self.invalid_reference += 1;
            }
            return false;
        }
        let (drift, drift_std, current) = if t.is_finite() {
            self.drift_at(t)
        } else {
            (0.0, 0.0, false)
        };
        if valid {
            let h = pressure_to_height_m(s.pressure_pa, self.cfg.sea_level_pa);
            self.last_raw_m = h;
            self.last_height_m = h - drift;
        } else {
            // Finite placeholders (the last usable heights) keep NaN off the wire.
            self.invalid_mobile += 1;
        }
        *out = BaroHeight {
            header: s.header,
            height_m: self.last_height_m,
            raw_height_m: self.last_raw_m,
            reference_drift_m: drift,
            reference_drift_std_m: drift_std,
            referenced: current as u32,
            valid: valid as u32,
        };
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use altifuse_pipeline::wire::BARO_MOBILE;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const P0: f64 = 101_325.0;

    #[test]
    fn eq5_hand_computed_values() {
        assert_eq!(pressure_to_height_m(P0, P0), 0.0);
        // (100000/101325)^(1/5.255) = exp(ln(0.9869233)/5.255) = exp(−0.00250491)
        // = 0.99749822; 44330 · 0.00250178 = 110.901 m.
        assert!((pressure_to_height_m(100_000.0, P0) - 110.901).abs() < 1e-3);
        // 90 kPa: 44330 · (1 − 0.977698) = 988.65 m.
        assert!((pressure_to_height_m(90_000.0, P0) - 988.647).abs() < 1e-3);
        // Near sea level 1 Pa ≈ 0.0843 m (dh/dP = −44330/(5.255·P0)).
        let slope = pressure_to_height_m(P0 - 1.0, P0);
        assert!((slope - 44330.0 / (5.255 * P0)).abs() < 1e-5);
    }

    fn baro(t: f64, p: f64, source: u32) -> BaroSample {
        let mut s = BaroSample {
            pressure_pa: p,
            temperature_c: f64::NAN,
            source,
            ..Default::default()
        };
        s.header.sensor_time_s = t;
        s
    }

    /// Result of one hour of a stationary mobile barometer under a weather
    /// drift of +190 Pa/h, interleaved in time order with a reference. The
    /// figures are over 1 s means (so the mobile's own 0.1 m noise, 0.02 m
    /// in 1 s, barely counts) after the first minute.
    struct HourRun {
        /// Least-squares slope of the corrected height, m/h.
        drift_m_per_h: f64,
        /// The same for the raw height (eq. 5 alone).
        raw_drift_m_per_h: f64,
        /// RMS and largest deviation of the corrected height from its mean, m.
        rms_m: f64,
        worst_m: f64,
        all_valid: bool,
        referenced_at_end: bool,
        corrected_equals_raw: bool,
    }

    /// (slope per hour, rms about the mean, worst) of 1 s means of (t, h).
    fn stats(points: &[(f64, f64)]) -> (f64, f64, f64) {
        let n = points.len() as f64;
        let (mt, mh) = points
            .iter()
            .fold((0.0, 0.0), |(a, b), (t, h)| (a + t / n, b + h / n));
        let (stt, sth) = points.iter().fold((0.0, 0.0), |(a, b), (t, h)| {
            (a + (t - mt) * (t - mt), b + (t - mt) * (h - mh))
        });
        let rms = (points.iter().map(|(_, h)| (h - mh).powi(2)).sum::<f64>() / n).sqrt();
        let worst = points
            .iter()
            .map(|(_, h)| (h - mh).abs())
            .fold(0.0, f64::max);
        (sth / stt * 3600.0, rms, worst)
    }

    /// `ref_period_s` = None: no reference barometer. `ref_gap` = a span
    /// (s) without reference samples.
    fn hour(ref_period_s: Option<f64>, ref_gap: Option<(f64, f64)>, seed: u64) -> HourRun {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Phone-class: ~0.1 m (1.2 Pa) noise on both barometers.
        let noise = Normal::new(0.0, 1.2).unwrap();
        let drift_pa_per_s = 190.0 / 3600.0;
        let mobile_p0 = 100_500.0;
        let ref_p0 = 100_540.0; // the reference sits ~3.4 m lower
        let mobile_period = 1.0 / 25.0;
        let mut stage = BaroCorrect::new(&BarometerConfig::default());
        let mut out = BaroHeight::default();
        let (mut tm, mut tr) = (0.0, 0.3);
        let mut corrected = Vec::new();
        let mut raw = Vec::new();
        let (mut sum_c, mut sum_r, mut n) = (0.0, 0.0, 0);
        let mut all_valid = true;
        let mut corrected_equals_raw = true;
        while tm < 3600.0 {
            let ref_due = ref_period_s.is_some() && tr <= tm;
            if ref_due {
                let in_gap = ref_gap.is_some_and(|(a, b)| tr >= a && tr < b);
                if !in_gap {
                    let p = ref_p0 + drift_pa_per_s * tr + noise.sample(&mut rng);
                    assert!(!stage.process(&baro(tr, p, BARO_REFERENCE), &mut out));
                }
                tr += ref_period_s.unwrap_or(1.0);
            } else {
                let p = mobile_p0 + drift_pa_per_s * tm + noise.sample(&mut rng);
                assert!(stage.process(&baro(tm, p, BARO_MOBILE), &mut out));
                all_valid &= out.valid == 1;
                corrected_equals_raw &= out.height_m == out.raw_height_m;
                if tm >= 60.0 {
                    sum_c += out.height_m;
                    sum_r += out.raw_height_m;
                    n += 1;
                    if n == 25 {
                        corrected.push((tm, sum_c / 25.0));
                        raw.push((tm, sum_r / 25.0));
                        (sum_c, sum_r, n) = (0.0, 0.0, 0);
                    }
                }
                tm += mobile_period;
            }
        }
        let (drift_m_per_h, rms_m, worst_m) = stats(&corrected);
        HourRun {
            drift_m_per_h,
            raw_drift_m_per_h: stats(&raw).0,
            rms_m,
            worst_m,
            all_valid,
            referenced_at_end: out.referenced == 1,
            corrected_equals_raw,
        }
    }

    #[test]
    fn reference_at_1_hz_cancels_weather_drift() {
        let r = hour(Some(1.0), None, 1);
        assert!(r.all_valid && r.referenced_at_end);
        // Uncorrected: +190 Pa/h ≈ −16 m/h.
        assert!(
            (r.raw_drift_m_per_h + 16.0).abs() < 1.0,
            "{}",
            r.raw_drift_m_per_h
        );
        assert!(
            r.drift_m_per_h.abs() < 0.05,
            "residual drift {} m/h",
            r.drift_m_per_h
        );
        assert!(r.rms_m < 0.04, "rms {} m", r.rms_m);
        assert!(r.worst_m < 0.15, "worst {} m", r.worst_m);
    }

    #[test]
    fn reference_at_0_1_hz_cancels_weather_drift() {
        let r = hour(Some(10.0), None, 2);
        assert!(r.all_valid && r.referenced_at_end);
        assert!((r.raw_drift_m_per_h + 16.0).abs() < 1.0);
        assert!(
            r.drift_m_per_h.abs() < 0.1,
            "residual drift {} m/h",
            r.drift_m_per_h
        );
        assert!(r.rms_m < 0.1, "rms {} m", r.rms_m);
        assert!(r.worst_m < 0.3, "worst {} m", r.worst_m);
    }

    /// A stationary mobile barometer (25 Hz, 1.2 Pa ≈ 0.1 m noise) beside a
    /// reference at `ref_period_s` with `ref_noise_pa`, both seeing the
    /// common-mode pressure `change(t)` (Pa) for `seconds`.
    struct CommonMode {
        /// 1 s means of (t, corrected height, raw height), each minus its
        /// mean over 30–60 s (before any change).
        means: Vec<(f64, f64, f64)>,
        changes: u64,
    }

    impl CommonMode {
        fn run(
            ref_noise_pa: f64,
            ref_period_s: f64,
            seconds: f64,
            change: impl Fn(f64) -> f64,
            seed: u64,
        ) -> Self {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mobile_noise = Normal::new(0.0, 1.2).unwrap();
            let ref_noise = Normal::new(0.0, ref_noise_pa).unwrap();
            let mut stage = BaroCorrect::new(&BarometerConfig::default());
            let mut out = BaroHeight::default();
            let (mut tm, mut tr) = (0.0, 0.3);
            let mut means = Vec::new();
            let (mut sum_c, mut sum_r, mut n) = (0.0, 0.0, 0);
            while tm < seconds {
                if tr <= tm {
                    let p = 100_540.0 + change(tr) + ref_noise.sample(&mut rng);
                    stage.process(&baro(tr, p, BARO_REFERENCE), &mut out);
                    tr += ref_period_s;
                } else {
                    let p = 100_500.0 + change(tm) + mobile_noise.sample(&mut rng);
                    assert!(stage.process(&baro(tm, p, BARO_MOBILE), &mut out));
                    (sum_c, sum_r, n) = (sum_c + out.height_m, sum_r + out.raw_height_m, n + 1);
                    if n == 25 {
                        means.push((tm, sum_c / 25.0, sum_r / 25.0));
                        (sum_c, sum_r, n) = (0.0, 0.0, 0);
                    }
                    tm += 1.0 / 25.0;
                }
            }
            let calm: Vec<_> = means.iter().filter(|m| m.0 >= 30.0 && m.0 < 60.0).collect();
            let level = |pick: fn(&(f64, f64, f64)) -> f64| {
                calm.iter().map(|m| pick(m)).sum::<f64>() / calm.len() as f64
            };
            let (lc, lr) = (level(|m| m.1), level(|m| m.2));
            let means = means
                .iter()
                .filter(|m| m.0 >= 30.0)
                .map(|m| (m.0, m.1 - lc, m.2 - lr))
                .collect();
            Self {
                means,
                changes: stage.reference_changes(),
            }
        }

        /// Worst |corrected| and |raw| 1 s mean; `settled`: not within 10 s
        /// after any of `onsets` (the times the change begins or ends).
        fn worst(&self, onsets: &[f64], settled: bool) -> (f64, f64) {
            let near = |t: f64| onsets.iter().any(|&o| t >= o && t < o + 10.0);
            self.means
                .iter()
                .filter(|m| !settled || !near(m.0))
                .fold((0.0, 0.0), |(c, r), m| {
                    (f64::max(c, m.1.abs()), f64::max(r, m.2.abs()))
                })
        }
    }

    /// +200 Pa (≈ 17 m) over 60 s, seen by both barometers: a ventilation
    /// or a door, far faster than weather. The reference's filter, built
    /// for weather, followed it with its slow rate and left metres in the
    /// corrected height for minutes (2.9 m with a phone-class reference,
    /// 6.9 m with a 1 m class one averaged to 1 Hz; a 20 Pa step: 1.1 m
    /// still 10 s later); it now finds the change in its innovations and
    /// follows it. What is left is the few seconds it takes to see it.
    #[test]
    fn a_fast_common_mode_change_is_followed_by_the_reference() {
        let ramp = |t: f64| 200.0 * ((t - 120.0) / 60.0).clamp(0.0, 1.0);
        // (reference noise, settled worst allowed, worst allowed in the 10 s after)
        for (noise_pa, settled_max, transient_max) in [(0.6, 0.15, 0.7), (4.5, 0.6, 2.0)] {
            let run = CommonMode::run(noise_pa, 1.0, 400.0, ramp, 3);
            let (settled, raw) = run.worst(&[120.0, 180.0], true);
            let (transient, _) = run.worst(&[], false);
            assert!(raw > 15.0, "the change is in the raw height: {raw}");
            assert!(
                settled < settled_max && transient < transient_max,
                "reference noise {noise_pa} Pa: corrected height {settled:.3} m off \
                 ({transient:.3} m while the change is being found), {} changes",
                run.changes
            );
            assert!(
                run.changes >= 1,
                "reference noise {noise_pa} Pa: no change found"
            );
        }
        // a step of 20 Pa (1.7 m) at once, and a pulse of 60 Pa up and back down
        let step = |t: f64| if t >= 200.0 { 20.0 } else { 0.0 };
        let pulse = |t: f64| 60.0 * (1.0 - ((t - 220.0) / 20.0).abs()).max(0.0);
        for (name, run, onsets) in [
            (
                "step",
                CommonMode::run(0.6, 1.0, 400.0, step, 4),
                &[200.0][..],
            ),
            (
                "pulse",
                CommonMode::run(0.6, 1.0, 400.0, pulse, 5),
                &[200.0, 220.0, 240.0][..],
            ),
        ] {
            let (settled, _) = run.worst(onsets, true);
            assert!(
                run.changes >= 1 && settled < 0.15,
                "{name}: {settled:.3} m, {} changes",
                run.changes
            );
        }
    }

    /// The change detector stays quiet on weather: an hour of +190 Pa/h and
    /// white noise, at 1 Hz and at 10 Hz, finds no change (so such runs are
    /// corrected exactly as before it).
    #[test]
    fn weather_alone_is_no_fast_change() {
        let weather = |t: f64| 190.0 / 3600.0 * t;
        for (period, seed) in [(1.0, 6), (0.1, 7)] {
            let run = CommonMode::run(0.6, period, 3600.0, weather, seed);
            let (worst, _) = run.worst(&[], false);
            assert_eq!(run.changes, 0, "reference every {period} s: false alarms");
            assert!(worst < 0.15, "reference every {period} s: {worst:.3} m");
        }
    }

    #[test]
    fn reference_with_a_ten_minute_gap() {
        let r = hour(Some(1.0), Some((1500.0, 2100.0)), 3);
        assert!(r.referenced_at_end);
        assert!(
            r.drift_m_per_h.abs() < 0.1,
            "residual drift {} m/h",
            r.drift_m_per_h
        );
        assert!(r.rms_m < 0.05, "rms {} m", r.rms_m);
        assert!(r.worst_m < 0.2, "worst {} m", r.worst_m);
    }

    #[test]
    fn without_reference_nothing_is_subtracted() {
        let r = hour(None, None, 4);
        assert!(!r.referenced_at_end && r.all_valid && r.corrected_equals_raw);
        assert!((r.drift_m_per_h + 16.0).abs() < 1.0, "{}", r.drift_m_per_h);
    }

    #[test]
    fn reference_gone_for_good_is_held_and_flagged() {
        let mut stage = BaroCorrect::new(&BarometerConfig::default());
        let mut out = BaroHeight::default();
        for k in 0..3000 {
            let t = k as f64;
            let p = 100_000.0 + 0.05 * t;
            stage.process(&baro(t, p, BARO_REFERENCE), &mut out);
        }
        stage.process(&baro(3100.0, 100_000.0, BARO_MOBILE), &mut out);
        assert_eq!(out.referenced, 1);
        let early = out.reference_drift_m;
        stage.process(&baro(8000.0, 100_000.0, BARO_MOBILE), &mut out);
        assert_eq!(out.referenced, 0);
        assert!(out.reference_drift_m.is_finite());
        // Held at the extrapolation horizon: 600 s past the last sample.
        let per_pa =
            44330.0 / (5.255 * 101_325.0) * (101_325.0f64 / 100_000.0).powf(1.0 - 1.0 / 5.255);
        let expected = -0.05 * (2999.0 + 600.0) * per_pa;
        assert!(
            (out.reference_drift_m - expected).abs() < 0.05,
            "{} vs {expected}",
            out.reference_drift_m
        );
        assert!(out.reference_drift_m < early);
    }

    #[test]
    fn invalid_pressures_give_valid_zero_and_finite_values() {
        let mut stage = BaroCorrect::new(&BarometerConfig::default());
        let mut out = BaroHeight::default();
        assert!(stage.process(&baro(0.0, 100_000.0, BARO_MOBILE), &mut out));
        assert_eq!(out.valid, 1);
        for (k, p) in [f64::NAN, f64::INFINITY, -5.0, 0.0, 29_999.0, 120_001.0]
            .into_iter()
            .enumerate()
        {
            assert!(stage.process(&baro(0.1 * k as f64 + 0.1, p, BARO_MOBILE), &mut out));
            assert_eq!(out.valid, 0, "pressure {p}");
            assert!(out.height_m.is_finite() && out.raw_height_m.is_finite());
        }
        assert_eq!(stage.invalid_mobile(), 6);
        // Bad reference samples are ignored; they do not start the reference.
        assert!(!stage.process(&baro(1.0, f64::NAN, BARO_REFERENCE), &mut out));
        assert!(!stage.process(&baro(1.1, 1.0e6, BARO_REFERENCE), &mut out));
        stage.process(&baro(1.2, 100_000.0, BARO_MOBILE), &mut out);
        assert_eq!((out.valid, out.referenced), (1, 0));
        assert_eq!(stage.invalid_reference(), 2);
        // Non-finite time on a mobile sample.
        stage.process(&baro(f64::NAN, 100_000.0, BARO_MOBILE), &mut out);
        assert_eq!(out.valid, 0);
    }

    #[test]
    fn reference_samples_write_nothing_and_late_ones_are_ignored() {
        let mut stage = BaroCorrect::new(&BarometerConfig::default());
        let mut out = BaroHeight {
            height_m: 123.0,
            ..Default::default()
        };
        assert!(!stage.process(&baro(5.0, 100_000.0, BARO_REFERENCE), &mut out));
        assert_eq!(out.height_m, 123.0);
        assert!(!stage.process(&baro(4.0, 99_000.0, BARO_REFERENCE), &mut out));
        assert_eq!(stage.late_reference(), 1);
        stage.process(&baro(5.5, 100_000.0, BARO_MOBILE), &mut out);
        assert_eq!(out.referenced, 1);
        assert_eq!(out.reference_drift_m, 0.0);
    }

    #[test]
    fn same_input_same_bits() {
        let run = || {
            let mut stage = BaroCorrect::new(&BarometerConfig::default());
            let mut out = BaroHeight::default();
            let mut acc = Vec::new();
            for k in 0..2000 {
                let t = k as f64 * 0.04;
                let src = if k % 7 == 0 {
                    BARO_REFERENCE
                } else {
                    BARO_MOBILE
                };
                let p = 100_000.0 + (k as f64 * 0.37).sin() * 3.0 + 0.01 * k as f64;
                if stage.process(&baro(t, p, src), &mut out) {
                    acc.push(out.height_m.to_bits());
                }
            }
            acc
        };
        assert_eq!(run(), run());
    }

    /// Two minutes of a 1 Hz reference (0.05 m, 0.6 Pa noise) under +190
    /// Pa/h: the change the causal filter and the smoothed track subtract
    /// at each mobile time (25 Hz), against the true change.
    fn reference_errors(seed: u64) -> (f64, f64, ReferenceTrack) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, 0.6).unwrap();
        let drift_pa_per_s = 190.0 / 3600.0;
        let cfg = BarometerConfig::default();
        let mut refs = Vec::new();
        let mut tr = 0.3;
        while tr < 120.0 {
            let p = 100_540.0 + drift_pa_per_s * tr + noise.sample(&mut rng);
            refs.push(baro(tr, p, BARO_REFERENCE));
            tr += 1.0;
        }
        let track = ReferenceTrack::from_samples(&cfg, &refs);
        let mut causal = BaroCorrect::new(&cfg);
        let mut smoothed = BaroCorrect::new(&cfg);
        smoothed.use_reference_track(track.clone());
        let (mut out_c, mut out_s) = (BaroHeight::default(), BaroHeight::default());
        let (mut se_c, mut se_s, mut n) = (0.0, 0.0, 0.0);
        let mut next_ref = refs.iter().peekable();
        let mut tm = 0.0;
        while tm < 120.0 {
            while let Some(r) = next_ref.next_if(|r| r.header.sensor_time_s <= tm) {
                causal.process(r, &mut out_c);
                smoothed.process(r, &mut out_s);
            }
            let m = baro(tm, 100_500.0, BARO_MOBILE);
            assert!(causal.process(&m, &mut out_c));
            assert!(smoothed.process(&m, &mut out_s));
            if tm >= 0.3 {
                // the true height change of the reference since its first sample
                let truth = pressure_to_height_m(100_540.0 + drift_pa_per_s * tm, P0)
                    - pressure_to_height_m(100_540.0 + drift_pa_per_s * 0.3, P0);
                se_c += (out_c.reference_drift_m - truth).powi(2);
                se_s += (out_s.reference_drift_m - truth).powi(2);
                n += 1.0;
                assert!(out_s.reference_drift_std_m.is_finite());
                assert_eq!(out_s.referenced, 1);
            }
            tm += 0.04;
        }
        ((se_c / n).sqrt(), (se_s / n).sqrt(), track)
    }

    #[test]
    fn the_smoothed_reference_knows_the_weather_from_both_sides() {
        let (mut sc, mut ss) = (0.0, 0.0);
        for seed in 1..=10 {
            let (causal, smoothed, track) = reference_errors(seed);
            assert_eq!(track.len(), 120);
            // the causal filter must learn the rate from the samples so far
            assert!(
                smoothed < causal,
                "seed {seed}: causal {causal:.4} m, smoothed {smoothed:.4} m"
            );
            sc += causal * causal;
            ss += smoothed * smoothed;
        }
        let (sc, ss) = ((sc / 10.0).sqrt(), (ss / 10.0).sqrt());
        // measured: 0.028 and 0.012 m
        assert!(ss < 0.6 * sc, "causal {sc:.4} m, smoothed {ss:.4} m");
        // its change is 0 at the first reference sample, by definition
        let (_, _, track) = reference_errors(6);
        assert_eq!(track.at(0.3, 600.0).0, 0.0);
        // past the ends it is carried by the rate, then no longer current
        let (d_end, _, current) = track.at(119.3 + 10.0, 600.0);
        assert!(current && d_end < track.at(119.3, 600.0).0);
        assert!(!track.at(119.3 + 601.0, 600.0).2);
        assert!(!ReferenceTrack::default().at(1.0, 600.0).2);
    }
}
