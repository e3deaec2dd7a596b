//! Fusion: Kalman filter of height, vertical velocity and (default mode)
//! accelerometer bias (paper eq. 6–7 and its discussion).
//!
//! [`kalman`] is the pure math; the decisions beside it live here and in the
//! sibling modules: the time step from timestamps (clamped, gaps inflate the
//! covariance instead of integrating), which barometer samples to fuse
//! ([`gate`]), when the wearer is at rest ([`rest`]) and how noisy the
//! sensors are ([`noise`]). Nothing on the per-sample path allocates, locks,
//! logs or formats; what happened is counted in [`FuseCounters`].

pub mod delay;
pub mod gate;
pub mod kalman;
pub mod noise;
pub mod rest;
pub mod smooth;

use altifuse_pipeline::config::{BiasFrame, FilterConfig, FilterMode};
use altifuse_pipeline::wire::{
    BaroHeight, HeightEstimate, VerticalAccel, EST_BARO_FUSED, EST_BARO_REJECTED, EST_STATIONARY,
    EST_ZUPT,
};
use nalgebra::{Matrix2, SMatrix, SVector, Vector2};

use crate::Stage;
use delay::DelayLine;
use gate::{GateDecision, InnovationGate};
use kalman::{Innovation, Kalman, KalmanError};
use noise::{AccelNoiseEstimator, BaroNoiseEstimator, NoiseLevels};
use rest::{BaroRate, ImuStillness};
use smooth::Trace;

/// The two inputs of `fuse`, in acquisition order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FuseInput {
    Vertical(VerticalAccel),
    Baro(BaroHeight),
}

/// The normalised innovation squared (NIS, y²/s) of the fused barometer
/// samples: 1 on average when the filter's noise model is right, more when
/// it trusts itself too much. Its height std is then too small, by how much
/// the NIS alone cannot tell: a coloured barometer error is followed as if
/// it were height and shows in the innovations only in part (see the test
/// `the_innovations_show_a_barometer_noise_that_is_not_white`).
/// Kept apart for the samples taken at rest and in motion, since the
/// accelerometer's share of the model differs.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Consistency {
    /// (sum of NIS, samples): [in motion, at rest].
    parts: [(f64, u64); 2],
}

impl Consistency {
    #[inline]
    fn push(&mut self, nis: f64, at_rest: bool) {
        if nis.is_finite() {
            let p = &mut self.parts[at_rest as usize];
            p.0 += nis;
            p.1 += 1;
        }
    }

    fn mean(sum: f64, n: u64) -> Option<f64> {
        (n > 0).then(|| sum / n as f64)
    }

    /// The mean NIS of all fused barometer samples so far (`None` before any).
    pub fn mean_nis(&self) -> Option<f64> {
        let [m, r] = self.parts;
        Self::mean(m.0 + r.0, m.1 + r.1)
    }

    /// The mean NIS of the samples fused in motion.
    pub fn mean_nis_moving(&self) -> Option<f64> {
        Self::mean(self.parts[0].0, self.parts[0].1)
    }

    /// The mean NIS of the samples fused at rest.
    pub fn mean_nis_at_rest(&self) -> Option<f64> {
        Self::mean(self.parts[1].0, self.parts[1].1)
    }

    /// (sum of NIS, samples): [in motion, at rest].
    pub fn parts(&self) -> [(f64, u64); 2] {
        self.parts
    }

    /// The value [`parts`](Self::parts) gave (a report read back).
    pub fn from_parts(parts: [(f64, u64); 2]) -> Self {
        Self { parts }
    }

    /// Barometer samples it is taken over.
    pub fn samples(&self) -> u64 {
        self.parts[0].1 + self.parts[1].1
    }
}

/// What the filter did, for a side thread to read and log (plain counts).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FuseCounters {
    pub imu_samples: u64,
    /// IMU samples whose acceleration was not finite / not plausible (not integrated).
    pub accel_invalid: u64,
    /// Timestamp gaps longer than `max_dt_s` (covariance inflated, not integrated).
    pub time_gaps: u64,
    /// IMU timestamps that went backwards, repeated or were not finite (dt = 0).
    pub time_backwards: u64,
    pub baro_fused: u64,
    /// Barometer samples rejected by the innovation gate.
    pub baro_rejected: u64,
    /// Barometer samples flagged invalid or non-finite.
    pub baro_invalid: u64,
    /// Barometer samples more than [`BARO_AHEAD_S`] past the last IMU sample
    /// (the IMU stream ended or paused), or before the IMU began (all but
    /// the newest, and that one too when it is more than `BARO_AHEAD_S`
    /// older than the first IMU sample): not fused, since the filter has no
    /// state at their time.
    pub baro_without_imu: u64,
    /// Times the gate re-opened after rejecting everything for `gate_reopen_s`.
    pub gate_reopens: u64,
    /// Zero-velocity updates applied.
    pub zupts: u64,
    /// IMU samples classified as at rest.
    pub stationary_samples: u64,
    /// Numerical failures of the filter (covariance re-initialised).
    pub filter_resets: u64,
}

/// The paper's noise levels (II-E): σ_a = 0.08 m/s², σ_baro = 1 m.
pub const PAPER_SIGMA_ACCEL_MPS2: f64 = 0.08;
pub const PAPER_SIGMA_BARO_M: f64 = 1.0;

/// A barometer sample this far past the last IMU sample is not fused, s.
pub const BARO_AHEAD_S: f64 = 0.5;

/// Vertical net acceleration beyond this is not a person's (or a sensor fault).
const MAX_PLAUSIBLE_ACCEL_MPS2: f64 = 100.0;
/// Acceleration std assumed for a sample whose acceleration is unusable.
const UNKNOWN_ACCEL_STD_MPS2: f64 = 2.0;
/// Vertical speed a person may reach during a timestamp gap (covariance growth), m/s.
const GAP_SPEED_MPS: f64 = 1.5;
/// Initial velocity std, m/s (the run may start while moving).
const INITIAL_VELOCITY_STD_MPS: f64 = 0.5;
/// Rest (IMU still, barometer flat, velocity small) must hold this long, s:
/// smooth motion (a sway, a lift) has a net acceleration under the rest limit
/// for ~0.8 s around each zero crossing while it moves fastest, and a
/// 0.1 s hold let zero-velocity updates fire there.
const REST_HOLD_S: f64 = 0.5;
/// Zero-velocity updates are applied at most this often (20 Hz), s.
const ZUPT_INTERVAL_S: f64 = 0.05;
/// A barometer rest verdict older than this is stale, s — or than one and a
/// half of the barometer's last interval, for one slower than 1.5 Hz (a
/// verdict can be no newer than the last sample).
const BARO_STILL_MAX_AGE_S: f64 = 1.0;
/// Baro samples fused without gating at start (noise estimate settling).
const GATE_WARMUP_SAMPLES: u32 = 20;
/// A barometer silence longer than this breaks the noise estimator's sequence, s.
const BARO_GAP_S: f64 = 2.0;
/// Without a barometer sample for this long the accelerometer is not
/// integrated any more (a double integral of a biased, tilted accelerometer
/// runs away by metres within a minute): the height is held, the velocity
/// decays and the height's std grows instead, s.
pub const BARO_STALE_S: f64 = 5.0;
/// The fastest a person's height changes (a fast lift), m/s: a barometer
/// series that jumps by more than this allows (plus its noise) is a pressure
/// spike; one that moves smoothly away from the filter means the filter is off.
const MAX_VERTICAL_SPEED_MPS: f64 = 5.0;
/// Time constant of the velocity's decay while the barometer is stale, s.
const STALE_VELOCITY_DECAY_S: f64 = 1.0;

// One Core per filter, inline: boxing the large variant would add a
// pointer chase to every IMU sample for no memory worth saving.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
enum Core {
    Paper(Kalman<2>),
    /// [h, v, c, b_x, b_y, b_z]
    Bias(Kalman<6>),
    /// [h, v, c, b_x, b_y, b_z, weather residual]: a separate variant so that
    /// the 6-state filter does not pay for the seventh state (~25 % of its
    /// step, measured) when the weather is not estimated.
    Weather(Kalman<7>),
}

/// `u'` of the vertical-only bias model: [1, 0, 0, 0].
const VERTICAL_ONLY: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

const H: usize = 0;
const V: usize = 1;
/// The weather residual's index in the `Weather` filter's state.
const W: usize = 6;
/// Variance of the weather residual at the start (0 by definition; the
/// covariance's diagonal must stay positive), m².
const WEATHER_START_VAR: f64 = 1e-12;

/// The same code for every filter; with `paper => …` the paper filter (no
/// bias states) gets its own value and only the bias filters (6 and 7
/// states) run the code.
macro_rules! each_core {
    ($core:expr, $k:ident => $body:expr, paper => $paper:expr) => {
        match $core {
            Core::Paper(_) => $paper,
            Core::Bias($k) => $body,
            Core::Weather($k) => $body,
        }
    };
    ($core:expr, $k:ident => $body:expr) => {
        match $core {
            Core::Paper($k) => $body,
            Core::Bias($k) => $body,
            Core::Weather($k) => $body,
        }
    };
}

impl Core {
    fn height(&self) -> f64 {
        each_core!(self, k => k.x[H])
    }
    fn velocity(&self) -> f64 {
        each_core!(self, k => k.x[V])
    }
    /// The accelerometer error along the vertical, m/s²; `u` = [1, the
    /// world's up in the sensor frame].
    fn bias(&self, u: &[f64; 4]) -> f64 {
        each_core!(self,
            k => u[0] * k.x[2] + u[1] * k.x[3] + u[2] * k.x[4] + u[3] * k.x[5],
            paper => 0.0)
    }
    /// The bias states [c, b_x, b_y, b_z] (zero for the paper filter).
    fn bias_vector(&self) -> [f64; 4] {
        each_core!(self, k => [k.x[2], k.x[3], k.x[4], k.x[5]], paper => [0.0; 4])
    }
    /// Variance of r·x over the first six states [h, v, c, b_x, b_y, b_z]
    /// (the first two for the paper filter).
    fn var_along(&self, r: &[f64; 6]) -> f64 {
        each_core!(self, k => {
            let n = k.x.len().min(6);
            let mut s = 0.0;
            for i in 0..n {
                for j in 0..n {
                    s += r[i] * k.p[(i, j)] * r[j];
                }
            }
            s
        })
    }
    /// Variance of that vertical bias, (m/s²)².
    fn bias_var(&self, u: &[f64; 4]) -> f64 {
        each_core!(self, k => {
            let mut s = 0.0;
            for i in 0..4 {
                for j in 0..4 {
                    s += u[i] * k.p[(2 + i, 2 + j)] * u[j];
                }
            }
            s
        }, paper => 0.0)
    }
    fn var(&self, i: usize) -> f64 {
        if i >= 2 {
            return 0.0;
        }
        each_core!(self, k => k.p[(i, i)])
    }
    #[inline]
    fn predict(
        &mut self,
        dt: f64,
        a_m: f64,
        var_a: f64,
        bias_rw: &[f64; 4],
        u: &[f64; 4],
        weather: (f64, f64),
    ) -> Result<f64, KalmanError> {
        match self {
            Core::Paper(k) => k.predict_paper(dt, a_m, var_a).map(|_| 0.0),
            Core::Bias(k) => k.predict_bias_vector(dt, a_m, var_a, *bias_rw, u),
            Core::Weather(k) => k.predict_bias_vector_with(dt, a_m, var_a, *bias_rw, u, weather),
        }
    }
    /// The barometer's innovation: it measures h, plus the weather residual
    /// when that is estimated.
    fn baro_innovation(&self, z: f64, r: f64) -> Result<Innovation, KalmanError> {
        match self {
            Core::Weather(k) => k.innovation_of_sum(H, W, z, r),
            _ => self.innovation(H, z, r),
        }
    }
    fn baro_update(&mut self, z: f64, r: f64) -> Result<Innovation, KalmanError> {
        match self {
            Core::Weather(k) => k.update_sum(H, W, z, r),
            _ => self.update(H, z, r),
        }
    }
    /// The weather residual is a state (default mode with `weather_state`).
    #[inline]
    fn has_weather(&self) -> bool {
        matches!(self, Core::Weather(_))
    }
    /// The weather residual, m.
    fn weather(&self) -> f64 {
        match self {
            Core::Weather(k) => k.x[W],
            _ => 0.0,
        }
    }
    fn inflate_weather(&mut self, d: f64) {
        if let Core::Weather(k) = self {
            k.p[(W, W)] += d;
        }
    }
    fn innovation(&self, i: usize, z: f64, r: f64) -> Result<Innovation, KalmanError> {
        each_core!(self, k => k.innovation_of_state(i, z, r))
    }
    fn update(&mut self, i: usize, z: f64, r: f64) -> Result<Innovation, KalmanError> {
        each_core!(self, k => k.update_state(i, z, r))
    }
    /// Scales the velocity (its decay while the barometer is stale).
    fn scale_velocity(&mut self, f: f64) {
        each_core!(self, k => k.x[V] *= f)
    }
    /// Scales the height's and velocity's rows and columns by √f (their
    /// variances by f): P ← D·P·D with D = diag(√f, √f, 1, …), positive
    /// definite as P was.
    fn scale_motion(&mut self, f: f64) {
        let s = f.sqrt();
        each_core!(self, k => {
            let n = k.x.len();
            for i in [H, V] {
                for j in 0..n {
                    k.p[(i, j)] *= s;
                    k.p[(j, i)] *= s;
                }
            }
        })
    }
    /// Adds to the diagonal (uncertainty grows; stays positive definite).
    fn inflate(&mut self, d: [f64; 3]) {
        each_core!(self, k => {
            k.p[(0, 0)] += d[0];
            k.p[(1, 1)] += d[1];
        });
        each_core!(self, k => for i in 2..6 {
            k.p[(i, i)] += d[2];
        }, paper => ())
    }
    /// The bias prior: `var_v` for the error along the vertical (δg, scale),
    /// `var_s` for each axis of the sensor-frame bias; no correlations.
    fn set_bias_prior(&mut self, var_v: f64, var_s: f64) {
        each_core!(self, k => {
            let n = k.x.len();
            for i in 2..6 {
                for j in 0..n {
                    k.p[(i, j)] = 0.0;
                    k.p[(j, i)] = 0.0;
                }
                k.p[(i, i)] = if i == 2 { var_v } else { var_s };
            }
        }, paper => ())
    }
    /// Re-initialises the covariance (and any non-finite state) after a numerical failure.
    fn reset(&mut self, p0: [f64; 3]) {
        match self {
            Core::Paper(k) => {
                if !k.x.iter().all(|v| v.is_finite()) {
                    k.x = Vector2::zeros();
                }
                k.p = Matrix2::from_diagonal(&Vector2::new(p0[0], p0[1]));
            }
            Core::Bias(k) => {
                if !k.x.iter().all(|v| v.is_finite()) {
                    k.x = SVector::zeros();
                }
                let d = SVector::<f64, 6>::from([p0[0], p0[1], p0[2], p0[2], p0[2], p0[2]]);
                k.p = SMatrix::from_diagonal(&d);
            }
            Core::Weather(k) => {
                if !k.x.iter().all(|v| v.is_finite()) {
                    k.x = SVector::zeros();
                }
                let pw = k.p[(W, W)].max(WEATHER_START_VAR);
                let d = SVector::<f64, 7>::from([p0[0], p0[1], p0[2], p0[2], p0[2], p0[2], pw]);
                k.p = SMatrix::from_diagonal(&d);
            }
        }
    }
}

#[derive(Debug, Clone)]
pub struct Fuse {
    mode: FilterMode,
    core: Core,
    noise: NoiseLevels,
    baro_noise: BaroNoiseEstimator,
    accel_noise: AccelNoiseEstimator,
    gate: InnovationGate,
    gate_reopen_s: f64,
    gate_sigma: f64,
    /// The last barometer sample fused (time, height): what a spike jumps from.
    last_fused: Option<(f64, f64)>,
    imu_still: ImuStillness,
    baro_rate: BaroRate,
    /// Time of the last barometer verdict "flat", or −∞.
    baro_still_t: f64,
    /// How old the barometer's rest verdict may be (see `BARO_STILL_MAX_AGE_S`).
    baro_still_max_age_s: f64,
    /// The barometer's rate has been judged at least once.
    baro_judged: bool,
    rest_since: Option<f64>,
    last_zupt_t: f64,
    last_t: Option<f64>,
    last_baro_t: Option<f64>,
    /// Before the first IMU sample: the first barometer sample's time.
    /// The newest barometer height before the first IMU sample: fused as
    /// the IMU begins (it is counted in `baro_without_imu` until then).
    before_imu: Option<BaroHeight>,
    /// Time of the first IMU sample (the barometer is stale this long after it).
    first_t: Option<f64>,
    origin_m: Option<f64>,
    /// Nothing has moved since the start (see [`Fuse::follow_start_rest`]).
    start_rest: bool,
    /// Subtracted from the filter's height in every estimate: its height
    /// at the end of the rest the run began with (0 without one).
    start_shift_m: f64,
    /// The height the start's rest is held at: 0, or the other filter's
    /// height a consumer started from ([`Fuse::start_from`]).
    start_base_m: f64,
    pending_flags: u32,
    counters: FuseCounters,
    consistency: Consistency,
    /// The last IMU sample was at rest.
    resting: bool,
    /// Variance of the weather the reference barometer may have left in the
    /// barometric height (its filter's drift std, squared), m²: part of the
    /// height's error the filter itself does not see, so added to the stated
    /// std. 0 without a reference, and with the weather state (which holds it).
    weather_left_var: f64,
    /// [1, the world's up in the sensor frame] of the last valid sample.
    up: [f64; 4],
    // Parameters.
    bias_frame: BiasFrame,
    motion_rel: f64,
    bias_rw_var: f64,
    /// The random walk per error state [c, b_x, b_y, b_z], (m/s²)²/s: the
    /// sensor's bias instability lives on the sensor-frame vector, or on the
    /// one vertical number when that is all there is.
    bias_rw: [f64; 4],
    initial_bias_var: f64,
    sensor_bias_var: f64,
    /// Its stationary variance now (m²; set by each barometer sample from
    /// the reference's uncertainty) and its time constant (s).
    weather_var: f64,
    weather_tau_s: f64,
    weather_factor: f64,
    weather_unreferenced_var: f64,
    max_dt_s: f64,
    zupt: bool,
    zupt_var: f64,
    rest_accel_std: f64,
    rest_gyro_rps: f64,
    rest_baro_rate: f64,
    /// The forward states for the offline smoother, when recording
    /// ([`Fuse::record_trace`]); `None` in the daemon.
    trace: Option<Box<Trace>>,
    /// `filter_resets` when the last posterior was recorded.
    trace_resets: u64,
    /// A late barometer (`baro_delay_s` > 0): the IMU samples the filter,
    /// running that far behind, has not taken yet ([`delay`]).
    delay: Option<Box<DelayLine>>,
}

impl Fuse {
    pub fn new(cfg: &FilterConfig) -> Self {
        let paper = cfg.mode == FilterMode::Paper;
        let noise = if paper {
            NoiseLevels {
                accel_var: PAPER_SIGMA_ACCEL_MPS2 * PAPER_SIGMA_ACCEL_MPS2,
                baro_var: PAPER_SIGMA_BARO_M * PAPER_SIGMA_BARO_M,
                adapt_accel: false,
                adapt_baro: false,
            }
        } else {
            NoiseLevels::resolve(cfg)
        };
        let initial_bias_var = cfg.initial_bias_std_mps2 * cfg.initial_bias_std_mps2;
        let sensor_bias_var = if cfg.bias_frame == BiasFrame::Sensor {
            cfg.initial_bias_sensor_std_mps2.powi(2).max(1e-12)
        } else {
            1e-12
        };
        // Before the first barometer sample the height is 0 by definition.
        let p0 = [
            1e-6,
            INITIAL_VELOCITY_STD_MPS.powi(2),
            initial_bias_var.max(1e-12),
        ];
        let core = if paper {
            Core::Paper(Kalman::new(
                Vector2::zeros(),
                Matrix2::from_diagonal(&Vector2::new(p0[0], p0[1])),
            ))
        } else {
            let (b, w) = (sensor_bias_var, WEATHER_START_VAR);
            let diagonal = [p0[0], p0[1], p0[2], b, b, b, w];
            if cfg.weather_state {
                Core::Weather(Kalman::new(
                    SVector::zeros(),
                    SMatrix::from_diagonal(&SVector::<f64, 7>::from(diagonal)),
                ))
            } else {
                Core::Bias(Kalman::new(
                    SVector::zeros(),
                    SMatrix::from_diagonal(&SVector::<f64, 6>::from_fn(|i, _| diagonal[i])),
                ))
            }
        };
        Self {
            mode: cfg.mode,
            core,
            noise,
            baro_noise: BaroNoiseEstimator::new(noise.baro_var),
            accel_noise: AccelNoiseEstimator::new(noise.accel_var),
            gate: InnovationGate::new(cfg.gate_sigma, cfg.gate_reopen_s),
            gate_reopen_s: cfg.gate_reopen_s,
            gate_sigma: cfg.gate_sigma,
            last_fused: None,
            imu_still: ImuStillness::new(),
            baro_rate: BaroRate::new(cfg.rest_baro_window_s),
            baro_still_t: f64::NEG_INFINITY,
            baro_still_max_age_s: BARO_STILL_MAX_AGE_S,
            rest_since: None,
            last_zupt_t: f64::NEG_INFINITY,
            last_t: None,
            last_baro_t: None,
            before_imu: None,
            first_t: None,
            origin_m: None,
            start_rest: cfg.mode != FilterMode::Paper,
            baro_judged: false,
            start_shift_m: 0.0,
            start_base_m: 0.0,
            pending_flags: 0,
            counters: FuseCounters::default(),
            consistency: Consistency::default(),
            resting: false,
            weather_left_var: 0.0,
            up: [1.0, 0.0, 0.0, 1.0],
            bias_frame: cfg.bias_frame,
            motion_rel: cfg.motion_accel_error,
            bias_rw_var: cfg.bias_random_walk * cfg.bias_random_walk,
            bias_rw: {
                let q = cfg.bias_random_walk * cfg.bias_random_walk;
                if cfg.bias_frame == BiasFrame::Vertical {
                    [q, 0.0, 0.0, 0.0]
                } else {
                    [0.0, q, q, q]
                }
            },
            initial_bias_var,
            sensor_bias_var,
            weather_var: 0.0,
            weather_tau_s: cfg.weather_tau_s,
            weather_factor: cfg.weather_reference_factor,
            weather_unreferenced_var: cfg.weather_unreferenced_std_m.powi(2),
            max_dt_s: cfg.max_dt_s,
            zupt: cfg.zupt,
            zupt_var: cfg.zupt_velocity_std_mps * cfg.zupt_velocity_std_mps,
            rest_accel_std: cfg.rest_accel_std_mps2,
            rest_gyro_rps: cfg.rest_gyro_rps,
            rest_baro_rate: cfg.rest_baro_rate_mps,
            trace: None,
            trace_resets: 0,
            delay: (cfg.baro_delay_s > 0.0)
                .then(|| Box::new(DelayLine::new(cfg.baro_delay_s, cfg.max_dt_s))),
        }
    }

    /// Starts from another filter's estimate (a consumer attaching to a
    /// running daemon): height and vertical velocity. Before the first
    /// barometer sample only — the barometer's origin is then put where this
    /// height is, so the heights continue the other filter's, on its origin.
    /// Returns false (and changes nothing) once a barometer sample was fused.
    /// `at_rest`: the other filter said so; then, while nothing moves, the
    /// estimate is held at `height_m` (as the start's rest holds a run at 0).
    pub fn start_from(&mut self, height_m: f64, velocity_mps: f64, at_rest: bool) -> bool {
        if self.origin_m.is_some() || !(height_m.is_finite() && velocity_mps.is_finite()) {
            return false;
        }
        each_core!(&mut self.core, k => {
            k.x[H] = height_m;
            k.x[V] = velocity_mps;
        });
        // held at the other filter's height while nothing moves
        self.start_base_m = height_m;
        self.start_rest &= at_rest;
        true
    }

    /// Starts with the noise levels another run of the same configuration
    /// ended with (offline: a first pass over the whole recording), as if
    /// they had been learned already: the smoother then weighs the first
    /// samples with what the whole recording says, not with the starting
    /// guess the real-time filter has to use until it has learned them.
    pub fn learn_noise_from(&mut self, other: &Fuse) {
        self.baro_noise = other.baro_noise;
        self.baro_noise.break_sequence();
        self.accel_noise = other.accel_noise;
        self.accel_noise.interrupt();
    }

    /// From the next IMU sample on, records what the offline smoother needs
    /// ([`smooth`]); offline replay only: it grows by ~0.5 KB per IMU sample.
    pub fn record_trace(&mut self) {
        let n = each_core!(&self.core, k => k.x.len());
        self.trace = Some(Box::new(Trace::new(n)));
        self.trace_resets = self.counters.filter_resets;
    }

    /// The recorded trace, with the last sample's posterior (the state now)
    /// written; recording stops.
    pub fn take_trace(&mut self) -> Option<Trace> {
        self.trace_close();
        self.trace.take().map(|t| *t)
    }

    /// Fixed-lag smoothing of the oldest `cut` recorded samples, which the
    /// trace then forgets ([`Trace::smooth_prefix`]); `None` when no trace
    /// is recorded.
    pub fn smooth_prefix(&mut self, cut: usize) -> Option<Vec<smooth::Smoothed>> {
        let mut sm = self.trace.as_deref_mut()?.smooth_prefix(cut);
        self.shift_smoothed(&mut sm);
        Some(sm)
    }

    /// Smoothed heights on the estimates' origin: what the filter takes off
    /// its height for the start's rest (see [`Fuse::follow_start_rest`]) is
    /// taken off them too, as it stands now (its final value once the rest
    /// ended). The smoother knows the rest's height from the whole rest, so
    /// it stays flat there, near 0.
    pub fn shift_smoothed(&self, sm: &mut [smooth::Smoothed]) {
        for s in sm {
            s.height_m -= self.start_shift_m;
        }
    }

    #[cold]
    #[inline(never)]
    fn trace_close(&mut self) {
        if let Some(tr) = self.trace.as_deref_mut() {
            each_core!(&self.core, k => tr.close(k.x.as_slice(), k.p.as_slice()));
            self.trace_resets = self.counters.filter_resets;
        }
    }

    /// The covariance was widened between the open sample's prior and its
    /// posterior (`before` is the filter before that): to the smoother it is
    /// process noise of the transition into this sample, so the prior takes
    /// the same widening (otherwise the posterior would be wider than the
    /// prior, and the smoother would carry that back in time).
    #[cold]
    #[inline(never)]
    fn trace_amend(&mut self, before: Option<Core>) {
        let (Some(tr), Some(before)) = (self.trace.as_deref_mut(), before) else {
            return;
        };
        match (&before, &self.core) {
            (Core::Paper(a), Core::Paper(b)) => tr.amend_prior((b.p - a.p).as_slice()),
            (Core::Bias(a), Core::Bias(b)) => tr.amend_prior((b.p - a.p).as_slice()),
            (Core::Weather(a), Core::Weather(b)) => tr.amend_prior((b.p - a.p).as_slice()),
            _ => {}
        }
    }

    #[cold]
    #[inline(never)]
    fn trace_open(&mut self, dt: f64, phi: f64, predicted: bool) {
        let linked = predicted && self.counters.filter_resets == self.trace_resets;
        if let Some(tr) = self.trace.as_deref_mut() {
            let (up, left) = (self.up, self.weather_left_var);
            each_core!(&self.core, k => tr.open(
                k.x.as_slice(), k.p.as_slice(), dt, &up, phi, left, linked));
        }
    }

    /// The filter's height on its own origin (its first barometer
    /// sample), before the start's rest is taken off (see
    /// [`Fuse::follow_start_rest`]), m.
    pub fn filter_height_m(&self) -> f64 {
        self.core.height()
    }

    /// What the estimates' heights have taken off the filter's for the
    /// start's rest, now (0 when the run did not begin at rest), m.
    pub fn start_shift_m(&self) -> f64 {
        self.start_shift_m
    }

    pub fn counters(&self) -> FuseCounters {
        self.counters
    }

    /// How the barometer's innovations compare with what the filter
    /// expected of them (see [`Consistency`]).
    pub fn consistency(&self) -> Consistency {
        self.consistency
    }

    /// The estimated weather residual (what the barometer shows beyond the
    /// height), m; 0 unless `[filter] weather_state` is on.
    pub fn weather_residual_m(&self) -> f64 {
        self.core.weather()
    }

    pub fn mode(&self) -> FilterMode {
        self.mode
    }

    /// Accelerometer white-noise variance in use, (m/s²)².
    pub fn accel_noise_var(&self) -> f64 {
        if self.noise.adapt_accel {
            self.accel_noise.variance()
        } else {
            self.noise.accel_var
        }
    }

    /// Is the barometer noise estimated from the data (`auto` profile, no
    /// `baro_noise_m`), not taken from the configuration?
    pub fn baro_noise_adapted(&self) -> bool {
        self.noise.adapt_baro
    }

    /// Barometer measurement variance in use (noise + quantisation), m².
    pub fn baro_noise_var(&self) -> f64 {
        if self.noise.adapt_baro {
            self.baro_noise.variance().max(1e-6)
        } else {
            self.noise.baro_var
        }
    }

    fn reset_covariance(&mut self) {
        let r = self.baro_noise_var();
        self.core.reset([
            r,
            INITIAL_VELOCITY_STD_MPS.powi(2),
            self.initial_bias_var.max(1e-12),
        ]);
        self.core
            .set_bias_prior(self.initial_bias_var.max(1e-12), self.sensor_bias_var);
        self.counters.filter_resets += 1;
    }

    /// The time step of an IMU sample: 0 for a first, repeated, backwards or
    /// non-finite timestamp, and 0 with the covariance inflated for a gap.
    #[inline]
    fn time_step(&mut self, t: f64) -> f64 {
        if !t.is_finite() {
            self.counters.time_backwards += 1;
            return 0.0;
        }
        let Some(last) = self.last_t else {
            self.last_t = Some(t);
            return 0.0;
        };
        let dt = t - last;
        if dt <= 0.0 {
            self.counters.time_backwards += 1;
            return 0.0;
        }
        self.last_t = Some(t);
        if dt > self.max_dt_s {
            // Integrating the last acceleration over a long gap is garbage;
            // instead admit what a person can do in that time.
            self.counters.time_gaps += 1;
            let s = GAP_SPEED_MPS;
            self.core
                .inflate([(s * dt).powi(2), s * s, self.bias_rw_var * dt]);
            if self.core.has_weather() {
                let phi = (-dt / self.weather_tau_s).exp();
                self.core
                    .inflate_weather(self.weather_var * (1.0 - phi * phi));
            }
            self.rest_since = None;
            self.imu_still.interrupt();
            return 0.0;
        }
        dt
    }

    // always inlined: `process_vertical` compiles it a second time with AVX2
    #[inline(always)]
    fn on_vertical<const TRACE: bool>(&mut self, v: &VerticalAccel, out: &mut HeightEstimate) {
        if self.last_t.is_none() && self.before_imu.is_some() {
            self.baro_before_imu(v.header.sensor_time_s);
        }
        self.counters.imu_samples += 1;
        if TRACE {
            self.trace_close();
        }
        let t = v.header.sensor_time_s;
        let dt = self.time_step(t);
        let a = v.accel_up_mps2;
        let valid = usable_accel(a);
        self.up = next_up(self.up, self.bias_frame, valid, v);
        let paper = self.mode == FilterMode::Paper;
        if t.is_finite() && self.first_t.is_none() {
            self.first_t = Some(t);
        }
        let stale = !paper && self.baro_stale(t);
        let (a_m, var_a) = if stale {
            // No barometer to bound it: assume no acceleration, admit any.
            (
                self.core.bias(&self.up),
                UNKNOWN_ACCEL_STD_MPS2 * UNKNOWN_ACCEL_STD_MPS2,
            )
        } else if valid {
            (a, self.accel_var(a - self.core.bias(&self.up)))
        } else {
            self.counters.accel_invalid += 1;
            // No acceleration known: assume none, with a wide uncertainty.
            (
                self.core.bias(&self.up),
                UNKNOWN_ACCEL_STD_MPS2 * UNKNOWN_ACCEL_STD_MPS2,
            )
        };
        let (mut phi, mut held) = (1.0, false);
        if dt > 0.0 {
            // the bias and its variance before the prediction (which keeps the bias)
            let b = self.core.bias(&self.up);
            let weather = self.weather_step(dt);
            phi = weather.0;
            let bias_var = match self
                .core
                .predict(dt, a_m, var_a, &self.bias_rw, &self.up, weather)
            {
                Ok(bias_var) => bias_var,
                Err(_) => {
                    self.reset_covariance();
                    self.core.bias_var(&self.up)
                }
            };
            if valid {
                let gyro = if v.gyro_norm_rps.is_finite() {
                    v.gyro_norm_rps
                } else {
                    f64::INFINITY
                };
                // At rest the net acceleration is 0, as far as the bias is known.
                self.imu_still.push(
                    dt,
                    a,
                    gyro,
                    b,
                    bias_var,
                    self.rest_accel_std,
                    self.rest_gyro_rps,
                );
            } else {
                self.imu_still.interrupt();
            }
            if stale {
                self.core
                    .scale_velocity((-dt / STALE_VELOCITY_DECAY_S).exp());
                held = true;
            }
        }
        if TRACE {
            // The hold is no Kalman prediction: the velocity's mean decays
            // while its covariance is the prediction's, so that the height's
            // std keeps growing. No transition gives both (taken as one, the
            // smoother went metres off, with negative variances), so the
            // smoother keeps the filter's estimate over the held span and
            // starts again on the far side of it.
            self.trace_open(dt, phi, !held);
        }

        let mut flags = core::mem::take(&mut self.pending_flags);
        let rest = !paper && valid && t.is_finite() && self.at_rest(t);
        self.resting = rest;
        if !rest {
            self.accel_noise.interrupt();
        }
        if rest {
            flags |= EST_STATIONARY;
            self.counters.stationary_samples += 1;
            if self.noise.adapt_accel && dt > 0.0 {
                self.accel_noise.push_rest(dt, a);
            }
            if self.zupt && t - self.last_zupt_t >= ZUPT_INTERVAL_S {
                self.last_zupt_t = t;
                match self.core.update(V, 0.0, self.zupt_var) {
                    Ok(_) => {
                        flags |= EST_ZUPT;
                        self.counters.zupts += 1;
                    }
                    Err(_) => self.reset_covariance(),
                }
            }
        }

        if self.start_rest {
            self.follow_start_rest(t);
        }

        let b = self.core.bias(&self.up);
        *out = HeightEstimate {
            header: v.header,
            height_m: self.core.height() - self.start_shift_m,
            velocity_mps: self.core.velocity(),
            height_std_m: (self.core.var(H).max(0.0) + self.weather_left_var).sqrt(),
            accel_bias_mps2: b,
            accel_up_mps2: if valid { a - b } else { 0.0 },
            flags,
            _reserved: 0,
        };
    }

    /// The variance of a usable acceleration whose net part (bias
    /// removed) is `net`: the sensor's noise, plus in the default filter the
    /// motion error (`motion_accel_error` × net).
    #[inline(always)]
    fn accel_var(&self, net: f64) -> f64 {
        if self.mode == FilterMode::Paper {
            self.noise.accel_var
        } else {
            let rel = self.motion_rel * net;
            self.accel_noise_var() + rel * rel
        }
    }

    /// The weather residual's decay and process noise over `dt` (first
    /// order in dt/τ, which is < 10⁻⁴ at IMU rates: no exp per sample).
    /// The floor keeps its variance positive when there is nothing to estimate.
    #[inline]
    fn weather_step(&self, dt: f64) -> (f64, f64) {
        if self.core.has_weather() {
            let a = dt / self.weather_tau_s;
            (1.0 - a, 2.0 * a * self.weather_var.max(WEATHER_START_VAR))
        } else {
            (1.0, 0.0)
        }
    }

    /// No barometer sample for `BARO_STALE_S` (since the last one, or since
    /// the first IMU sample when none came yet).
    #[inline]
    fn baro_stale(&self, t: f64) -> bool {
        match self.last_baro_t.or(self.first_t) {
            Some(t0) => t - t0 > BARO_STALE_S,
            None => false,
        }
    }

    /// Rest: a quiet IMU, a flat barometer and a small filter velocity, held
    /// for `REST_HOLD_S`. The barometer is what tells a cruising lift apart.
    #[inline]
    fn at_rest(&mut self, t: f64) -> bool {
        let v_limit = 0.1 + 3.0 * self.core.var(V).max(0.0).sqrt();
        let still = self.imu_still.still()
            && t - self.baro_still_t <= self.baro_still_max_age_s
            && self.core.velocity().abs() < v_limit;
        if !still {
            self.rest_since = None;
            return false;
        }
        t - *self.rest_since.get_or_insert(t) >= REST_HOLD_S
    }

    /// "Height relative to the start" while the run begins at rest. The
    /// filter's heights are relative to its first barometer sample, one
    /// noisy reading (1 m for an MTi-G class barometer), and while it lies
    /// still the filter averages the barometer and its height wanders from
    /// that reading to the mean (simulated MTi-G, seeds 3/6/8: +1.0–1.7 m
    /// at 5 s on a table). As long as nothing has moved, the height now is
    /// the height at the start, so it is the origin: the estimate stays 0
    /// and, once the wearer moves, continues from the filter's height then
    /// (the whole rest's average), not from the first reading. Nothing has
    /// moved while every IMU sample was quiet and the barometer, once it
    /// can tell, says flat as often as rest needs. When the barometer says
    /// the height changes while the IMU never moved (a lift cruising from
    /// the start), there was no rest to take the origin from, nor a moment
    /// the motion began: the first barometer sample is the origin again.
    #[inline]
    fn follow_start_rest(&mut self, t: f64) {
        // a NaN age (a NaN time) is no verdict of rest either
        let still_recently = t - self.baro_still_t <= self.baro_still_max_age_s;
        let baro_moving = self.baro_judged && !still_recently;
        if baro_moving {
            self.start_shift_m = 0.0;
            self.start_rest = false;
        } else if self.imu_still.never_moved() {
            self.start_shift_m = self.core.height() - self.start_base_m;
        } else {
            self.start_rest = false;
        }
    }

    fn on_baro(&mut self, b: &BaroHeight) {
        if b.valid == 0 || !b.height_m.is_finite() {
            self.counters.baro_invalid += 1;
            return;
        }
        let t = b.header.sensor_time_s;
        if !t.is_finite() {
            self.counters.baro_invalid += 1;
            return;
        }
        // The filter's clock is the IMU's: a height far past it would be
        // fused at a time it does not belong to (after the IMU stream ended,
        // every one of them disagreed with a height no longer predicted).
        let Some(imu_t) = self.last_t else {
            // Before the IMU begins there is no state to fuse into: the
            // newest height waits for the first IMU sample (fusing them all
            // made the origin the first, and a barometer 30 s ahead of the
            // IMU left the height to jump by what the wearer climbed since).
            self.counters.baro_without_imu += 1;
            self.before_imu = Some(*b);
            return;
        };
        if t - imu_t > BARO_AHEAD_S {
            self.counters.baro_without_imu += 1;
            return;
        }
        self.fuse_baro(b, t);
    }

    /// The barometer height held from before the IMU began, as it does (at
    /// `imu_t`): fused, in the order it came, when that recent.
    #[cold]
    #[inline(never)]
    fn baro_before_imu(&mut self, imu_t: f64) {
        let Some(b) = self.before_imu.take() else {
            return;
        };
        let t = b.header.sensor_time_s;
        if imu_t.is_finite() && imu_t - t <= BARO_AHEAD_S {
            self.counters.baro_without_imu -= 1;
            self.fuse_baro(&b, t);
        }
    }

    /// A valid barometer height at `t`, near the IMU's time: fused.
    fn fuse_baro(&mut self, b: &BaroHeight, t: f64) {
        // The first valid barometer height is the origin; subtract the height
        // integrated so far so the estimate does not jump.
        let origin = match self.origin_m {
            Some(o) => o,
            None => {
                let o = b.height_m - self.core.height();
                self.origin_m = Some(o);
                // The origin is one noisy sample: the height is that uncertain.
                let r = self.baro_noise_var();
                let d = (r - self.core.var(H)).max(0.0);
                let before = self.trace.is_some().then_some(self.core);
                self.core.inflate([d, 0.0, 0.0]);
                self.trace_amend(before);
                o
            }
        };
        let z = b.height_m - origin;
        if self.mode == FilterMode::Paper {
            match self.core.update(H, z, self.noise.baro_var) {
                Ok(_) => {
                    self.counters.baro_fused += 1;
                    self.pending_flags |= EST_BARO_FUSED;
                }
                Err(_) => self.reset_covariance(),
            }
            return;
        }

        // Back after a stale spell the height was coasting on a wide
        // covariance: the barometer is the only truth, do not gate it.
        let returning = self.baro_stale(t);
        if let Some(last) = self.last_baro_t {
            if t - last > BARO_GAP_S || t <= last {
                self.baro_noise.break_sequence();
                self.baro_rate.clear();
            } else {
                self.baro_still_max_age_s = BARO_STILL_MAX_AGE_S.max(1.5 * (t - last));
            }
        }
        self.last_baro_t = Some(t);
        if self.noise.adapt_baro {
            let before = self.baro_noise_var();
            let settling = !self.baro_noise.settled();
            self.baro_noise.push(t, z);
            if settling && self.baro_noise.settled() {
                // The first heights were fused with the starting guess of the
                // noise. Where the data says it is larger, what they taught the
                // height and velocity was overrated by that much: a 1 m MTi-G
                // barometer taken for 0.5 m in its first 1.5 s held the start
                // 0.5 m off at 3σ (simulated lift, seed 10).
                let f = self.baro_noise_var() / before;
                if f > 1.0 && f.is_finite() {
                    let before = self.trace.is_some().then_some(self.core);
                    self.core.scale_motion(f);
                    self.trace_amend(before);
                }
            }
        }
        let r = self.baro_noise_var();
        self.baro_rate.push(t, z);
        if let Some(rate) = self.baro_rate.rate(r) {
            self.baro_judged = true;
            if rate.mps.abs() < self.rest_baro_rate + 2.0 * rate.std_mps {
                self.baro_still_t = t;
            }
        }

        self.weather_left_var = if !paper_or_weather(self.mode, self.core.has_weather())
            && b.referenced != 0
            && b.reference_drift_std_m.is_finite()
        {
            b.reference_drift_std_m * b.reference_drift_std_m
        } else {
            0.0
        };
        if self.core.has_weather() {
            self.weather_var = if b.referenced != 0 && b.reference_drift_std_m.is_finite() {
                (self.weather_factor * b.reference_drift_std_m).powi(2)
            } else {
                self.weather_unreferenced_var
            };
        }
        let inn = match self.core.baro_innovation(z, r) {
            Ok(i) => i,
            Err(_) => {
                self.reset_covariance();
                return;
            }
        };
        if returning {
            self.gate.reset();
        } else if self.counters.baro_fused >= GATE_WARMUP_SAMPLES as u64 {
            // Only a jump of the barometer series itself is a spike; a filter
            // that drifted from a smooth barometer is corrected, not protected.
            let jump = match self.last_fused {
                Some((t0, z0)) => {
                    let reach = self.gate_sigma * (2.0 * r).sqrt()
                        + MAX_VERTICAL_SPEED_MPS * (t - t0).max(0.0);
                    (z - z0).abs() > reach
                }
                None => true,
            };
            match self.gate.check(t, if jump { inn.nis() } else { 0.0 }) {
                GateDecision::Accept => {}
                GateDecision::Reject => {
                    self.counters.baro_rejected += 1;
                    self.pending_flags |= EST_BARO_REJECTED;
                    return;
                }
                GateDecision::Reopen => {
                    // The filter, not the barometer, is off: let it follow again.
                    self.counters.gate_reopens += 1;
                    // A disagreement that lasts is most likely a wrong bias (a
                    // tilt error while the phone was handled): admit the bias
                    // that would explain it over the rejection time, ½·b·T² = y.
                    let y2 = inn.y * inn.y;
                    let t2 = self.gate_reopen_s * self.gate_reopen_s;
                    let before = self.trace.is_some().then_some(self.core);
                    self.core.inflate([y2, y2 / t2, 4.0 * y2 / (t2 * t2)]);
                    self.trace_amend(before);
                }
            }
        }
        match self.core.baro_update(z, r) {
            Ok(_) => {
                self.consistency.push(inn.nis(), self.resting);
                self.counters.baro_fused += 1;
                self.pending_flags |= EST_BARO_FUSED;
                self.last_fused = Some((t, z));
            }
            Err(_) => self.reset_covariance(),
        }
    }
}

/// [1, the world's up in the sensor frame] for the bias vector's projection
/// after sample `v`, the last one (`prev`) kept when `v`'s is unusable.
#[inline(always)]
fn next_up(prev: [f64; 4], frame: BiasFrame, valid: bool, v: &VerticalAccel) -> [f64; 4] {
    let [ux, uy, uz] = v.up_in_sensor;
    let n2 = ux * ux + uy * uy + uz * uz;
    if frame == BiasFrame::Vertical {
        // one bias along whatever is vertical now
        VERTICAL_ONLY
    } else if valid && n2 > 0.5 && n2 < 1.5 {
        let n = n2.sqrt();
        [1.0, ux / n, uy / n, uz / n]
    } else if n2 == 0.0 {
        // not given: the sensor's z axis
        [1.0, 0.0, 0.0, 1.0]
    } else {
        prev
    }
}

#[inline(always)]
fn usable_accel(a: f64) -> bool {
    a.is_finite() && a.abs() < MAX_PLAUSIBLE_ACCEL_MPS2
}

/// The paper's filter states σ_baro alone; the weather state holds the
/// reference's uncertainty itself.
#[inline]
fn paper_or_weather(mode: FilterMode, weather: bool) -> bool {
    mode == FilterMode::Paper || weather
}

impl Fuse {
    /// [`Stage::process`] of a vertical acceleration, without wrapping it in
    /// a [`FuseInput`] first (a 136-byte copy per IMU sample in replay).
    /// Runs the AVX2 build of the step where the CPU has it (~15 ns less per
    /// IMU sample in replay, measured; the isolated step's bench shows no
    /// difference): the same IEEE operations in the same order on wider
    /// registers (no FMA), so the same bits.
    /// Recording a trace for the smoother (offline) takes a build of its own,
    /// so that the real-time step is the same code as without the smoother.
    #[inline]
    pub fn process_vertical(&mut self, v: &VerticalAccel, out: &mut HeightEstimate) {
        if self.delay.is_some() {
            self.delayed_vertical(v, out);
            return;
        }
        self.step_vertical(v, out);
    }

    /// One IMU sample through the filter, now.
    #[inline]
    fn step_vertical(&mut self, v: &VerticalAccel, out: &mut HeightEstimate) {
        if self.trace.is_some() {
            self.on_vertical_traced(v, out);
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above; the check is cached).
            unsafe { self.on_vertical_avx2(v, out) };
            return;
        }
        self.on_vertical::<false>(v, out);
    }

    #[cold]
    #[inline(never)]
    fn on_vertical_traced(&mut self, v: &VerticalAccel, out: &mut HeightEstimate) {
        self.on_vertical::<true>(v, out);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn on_vertical_avx2(&mut self, v: &VerticalAccel, out: &mut HeightEstimate) {
        self.on_vertical::<false>(v, out);
    }
}

/// A late barometer ([`delay`]): the filter runs `baro_delay_s` behind.
impl Fuse {
    /// Holds the sample, gives the filter those now due, and carries the
    /// filter's state forward to this sample.
    #[inline(never)]
    fn delayed_vertical(&mut self, v: &VerticalAccel, out: &mut HeightEstimate) {
        let Some(mut d) = self.delay.take() else {
            return;
        };
        if d.is_full() {
            self.take_held(&mut d);
        }
        let a = v.accel_up_mps2;
        let valid = usable_accel(a);
        let up = next_up(d.up, self.bias_frame, valid, v);
        d.up = up;
        if valid {
            // the variance the filter will give it (with today's bias)
            d.push(v, a, up, self.accel_var(a - self.core.bias(&up)));
        } else {
            d.push(
                v,
                0.0,
                [0.0; 4],
                UNKNOWN_ACCEL_STD_MPS2 * UNKNOWN_ACCEL_STD_MPS2,
            );
        }
        let cut = v.header.sensor_time_s - d.delay_s;
        while d.due(cut).is_some() {
            self.take_held(&mut d);
        }
        self.carry_forward(&mut d, v, valid, out);
        self.delay = Some(d);
    }

    /// A barometer sample, at its time less the delay: the filter first
    /// takes the IMU samples up to then.
    fn delayed_baro(&mut self, b: &BaroHeight) {
        let Some(mut d) = self.delay.take() else {
            return;
        };
        let mut b = *b;
        // the same subtraction as `import --baro-delay` makes
        b.header.sensor_time_s -= d.delay_s;
        while d.due(b.header.sensor_time_s).is_some() {
            self.take_held(&mut d);
        }
        self.on_baro(&b);
        self.delay = Some(d);
    }

    fn take_held(&mut self, d: &mut DelayLine) {
        if let Some(h) = d.take() {
            let mut e = HeightEstimate::default();
            self.step_vertical(&h.v, &mut e);
            d.flags |= e.flags;
            d.stationary = e.flags & EST_STATIONARY != 0;
        }
    }

    /// The estimate at `v`: the filter's state (at the last sample it took,
    /// and any barometer sample since) carried through the waiting samples.
    fn carry_forward(
        &mut self,
        d: &mut DelayLine,
        v: &VerticalAccel,
        valid: bool,
        out: &mut HeightEstimate,
    ) {
        let b = self.core.bias_vector();
        let dot = |g: &[f64; 4]| g[0] * b[0] + g[1] * b[1] + g[2] * b[2] + g[3] * b[3];
        let (h, vel) = (self.core.height(), self.core.velocity());
        // the filter coasts while the barometer is stale; so does this
        let stale =
            self.mode != FilterMode::Paper && self.last_t.is_some_and(|t| self.baro_stale(t));
        let x = d.ahead();
        let (height, velocity, var) = if stale || x.n == 0 {
            (h, vel, self.core.var(H))
        } else {
            let r = [1.0, x.t, -x.db_h[0], -x.db_h[1], -x.db_h[2], -x.db_h[3]];
            (
                h + vel * x.t + x.h_gain - dot(&x.db_h),
                vel + x.v_gain - dot(&x.db_v),
                self.core.var_along(&r) + x.noise_var,
            )
        };
        let bias = dot(&d.up);
        let mut flags = core::mem::take(&mut d.flags) & !EST_STATIONARY;
        if d.stationary {
            flags |= EST_STATIONARY;
        }
        *out = HeightEstimate {
            header: v.header,
            height_m: height - self.start_shift_m,
            velocity_mps: velocity,
            height_std_m: (var.max(0.0) + self.weather_left_var).sqrt(),
            accel_bias_mps2: bias,
            accel_up_mps2: if valid { v.accel_up_mps2 - bias } else { 0.0 },
            flags,
            _reserved: 0,
        };
    }

    /// Gives the filter every IMU sample still waiting for it (a late
    /// barometer's delay line): at the end of a recording, before
    /// smoothing, so that the filter has taken every sample. No-op without
    /// a delay.
    pub fn flush(&mut self) {
        let Some(mut d) = self.delay.take() else {
            return;
        };
        while !d.is_empty() {
            self.take_held(&mut d);
        }
        self.delay = Some(d);
    }
}

impl Stage for Fuse {
    type Input = FuseInput;
    type Output = HeightEstimate;

    fn process(&mut self, input: &FuseInput, out: &mut HeightEstimate) -> bool {
        match input {
            FuseInput::Baro(b) => {
                if self.delay.is_some() {
                    self.delayed_baro(b);
                } else {
                    self.on_baro(b);
                }
                false
            }
            FuseInput::Vertical(v) => {
                self.process_vertical(v, out);
                true
            }
        }
    }
}

#[cfg(test)]
mod tests;
