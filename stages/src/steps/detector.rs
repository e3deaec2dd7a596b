//! Step detection from the acceleration's walking pattern: band-limited
//! signal, peaks with hysteresis, and a rhythm test (a bout of several
//! peaks 0.3–1 s apart) so that squats and single bumps are not steps.

use super::config::{StepConfig, StepSignal, MAX_BOUT_PEAKS};

/// A detected step: from the previous footfall peak to this one.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Step {
    pub t_start_s: f64,
    pub t_end_s: f64,
    /// Height change between the two peaks (same gait phase, so the body's
    /// bobbing cancels): see [`Level`].
    pub rise_m: f64,
    /// The share of the fused height's change in `rise_m` (the rest is the
    /// velocity integral's), 0–1; NaN when the rise is unknown.
    pub height_weight: f64,
}

impl Step {
    /// The fused height is too noisy to resolve this step's rise: it came
    /// mostly from the velocity integral.
    pub fn height_blind(&self) -> bool {
        self.height_weight < 0.5
    }
}

/// Where the wearer is, as two estimates of the same height change.
///
/// Over one step the fused height carries the barometer corrections of a
/// few samples: with a 1 m barometer (MTi-G) these are ±0.2 m, more than a
/// stair. The fused velocity is the accelerometer's, corrected only slowly,
/// and its integral over a step is good to a few cm, but it can be biased
/// where the accelerometer's vertical is (a phone swinging in the hand).
/// The step's rise is therefore both changes weighted by their variances:
/// the height's from its std (two samples), the integral's
/// `step_travel_std_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Level {
    /// Fused height, m.
    pub height_m: f64,
    /// Running integral of the fused velocity, m (any origin).
    pub travel_m: f64,
    /// Std of the fused height, m.
    pub height_std_m: f64,
}

impl Level {
    /// The height is not trusted: the rise of every step touching it is NaN.
    pub const UNKNOWN: Level = Level {
        height_m: f64::NAN,
        travel_m: f64::NAN,
        height_std_m: f64::NAN,
    };
}

impl Default for Level {
    fn default() -> Self {
        Self::UNKNOWN
    }
}

/// Recent levels, every `RECENT_DT_S`, for the first step of a bout.
const RECENT_LEN: usize = 48;
const RECENT_DT_S: f64 = 0.05;

#[derive(Debug, Clone, Copy, Default)]
struct Peak {
    t_s: f64,
    level: Level,
}

/// First-order low-pass with a time constant, for any sample spacing.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Ema {
    value: f64,
    primed: bool,
}

impl Ema {
    pub(crate) fn update(&mut self, x: f64, dt: f64, tau: f64) -> f64 {
        if self.primed {
            let k = 1.0 - (-dt / tau).exp();
            self.value += k * (x - self.value);
        } else {
            self.value = x;
            self.primed = true;
        }
        self.value
    }
}

#[derive(Debug, Clone)]
pub struct StepDetector {
    lp1: Ema,
    lp2: Ema,
    mean: Ema,
    /// Last band-limited value (for the transit detector's smoothness test).
    signal: f64,
    armed: bool,
    in_peak: bool,
    peak: Peak,
    peak_value: f64,
    last_peak: Option<Peak>,
    /// Peaks in the current rhythmic chain.
    chain: usize,
    pending: [Step; MAX_BOUT_PEAKS],
    n_pending: usize,
    /// (t, level) ring covering 2.4 s: with the first interval of a bout
    /// known, its first footfall's step starts one interval before it.
    recent: [(f64, Level); RECENT_LEN],
    n_recent: usize,
    cfg: DetectorParams,
}

#[derive(Debug, Clone, Copy)]
struct DetectorParams {
    signal: StepSignal,
    lp_tau: f64,
    hp_tau: f64,
    high: f64,
    low: f64,
    iv_min: f64,
    iv_max: f64,
    bout: usize,
    travel_var: f64,
}

impl StepDetector {
    pub fn new(cfg: &StepConfig) -> Self {
        Self::with(DetectorParams {
            signal: cfg.step_signal,
            lp_tau: cfg.accel_lowpass_tau_s,
            hp_tau: cfg.accel_highpass_tau_s,
            high: cfg.peak_high_mps2,
            low: cfg.peak_low_mps2,
            iv_min: cfg.step_interval_min_s,
            iv_max: cfg.step_interval_max_s,
            bout: cfg.bout_min_peaks,
            travel_var: cfg.step_travel_std_m * cfg.step_travel_std_m,
        })
    }

    fn with(cfg: DetectorParams) -> Self {
        Self {
            lp1: Ema::default(),
            lp2: Ema::default(),
            mean: Ema::default(),
            signal: 0.0,
            armed: false,
            in_peak: false,
            peak: Peak::default(),
            peak_value: 0.0,
            last_peak: None,
            chain: 0,
            pending: [Step::default(); MAX_BOUT_PEAKS],
            n_pending: 0,
            recent: [(f64::NEG_INFINITY, Level::UNKNOWN); RECENT_LEN],
            n_recent: 0,
            cfg,
        }
    }

    /// Forgets the signal history and the current bout (after a gap).
    pub fn reset(&mut self) {
        *self = Self::with(self.cfg);
    }

    /// The band-limited acceleration of the last sample, m/s².
    pub fn signal(&self) -> f64 {
        self.signal
    }

    /// Which raw value the detector uses.
    /// (the norm's constant g is removed by the high-pass).
    pub fn pick(&self, accel_up_mps2: f64, specific_force_norm_mps2: f64) -> f64 {
        match self.cfg.signal {
            StepSignal::Vertical => accel_up_mps2,
            StepSignal::Norm => specific_force_norm_mps2,
        }
    }

    /// One sample; calls `emit` for every step confirmed by it (at most
    /// `bout_min_peaks − 1`, when a bout is first recognised).
    pub fn push(
        &mut self,
        t_s: f64,
        dt: f64,
        accel: f64,
        level: Level,
        emit: &mut impl FnMut(Step),
    ) {
        let c = self.cfg;
        let a = self
            .lp2
            .update(self.lp1.update(accel, dt, c.lp_tau), dt, c.lp_tau);
        let sig = a - self.mean.update(a, dt, c.hp_tau);
        self.signal = sig;
        let last = self.recent[(self.n_recent + RECENT_LEN - 1) % RECENT_LEN].0;
        if t_s - last >= RECENT_DT_S {
            self.recent[self.n_recent % RECENT_LEN] = (t_s, level);
            self.n_recent += 1;
        }
        if !self.armed {
            if sig < -c.low {
                self.armed = true;
            }
            return;
        }
        if sig > c.high {
            if !self.in_peak || sig > self.peak_value {
                self.peak = Peak { t_s, level };
                self.peak_value = sig;
            }
            self.in_peak = true;
        } else if self.in_peak && sig < 0.0 {
            self.in_peak = false;
            self.armed = false;
            self.on_peak(self.peak, emit);
        }
    }

    /// The level at `t` from the recent ring (nearest kept sample), if still kept.
    fn level_at(&self, t: f64) -> Option<Level> {
        let kept = self.n_recent.min(RECENT_LEN);
        (0..kept)
            .map(|k| self.recent[(self.n_recent - 1 - k) % RECENT_LEN])
            .find(|&(ts, _)| ts <= t + 0.5 * RECENT_DT_S)
            .filter(|&(ts, _)| t - ts <= 3.0 * RECENT_DT_S)
            .map(|(_, h)| h)
    }

    /// The step from `a` at `t0` to `b` at `t1`: its rise from both
    /// estimates, weighted by their variances (see [`Level`]).
    fn step(&self, t0: f64, a: &Level, t1: f64, b: &Level) -> Step {
        let var_h = a.height_std_m * a.height_std_m + b.height_std_m * b.height_std_m;
        let w = self.cfg.travel_var / (self.cfg.travel_var + var_h);
        let rise = w * (b.height_m - a.height_m) + (1.0 - w) * (b.travel_m - a.travel_m);
        Step {
            t_start_s: t0,
            t_end_s: t1,
            rise_m: rise,
            height_weight: w,
        }
    }

    fn on_peak(&mut self, p: Peak, emit: &mut impl FnMut(Step)) {
        let c = self.cfg;
        let Some(last) = self.last_peak else {
            self.last_peak = Some(p);
            self.chain = 1;
            return;
        };
        let iv = p.t_s - last.t_s;
        if iv < c.iv_min {
            // A double bump of one footfall: keep the first.
            return;
        }
        self.last_peak = Some(p);
        if iv > c.iv_max {
            self.chain = 1;
            self.n_pending = 0;
            return;
        }
        let step = self.step(last.t_s, &last.level, p.t_s, &p.level);
        self.chain += 1;
        if self.chain == 2 {
            // The bout's first footfall: its step began one interval before it.
            if let Some(l0) = self.level_at(last.t_s - iv) {
                self.pending[self.n_pending] = self.step(last.t_s - iv, &l0, last.t_s, &last.level);
                self.n_pending += 1;
            }
        }
        if self.chain < c.bout {
            self.pending[self.n_pending] = step;
            self.n_pending += 1;
            return;
        }
        for s in &self.pending[..self.n_pending] {
            emit(*s);
        }
        self.n_pending = 0;
        emit(step);
    }
}
