//! The simulator: a 6-DoF truth trajectory of the IMU for each scenario,
//! seen through the seed's error model (paper eq. 2, orientation error,
//! error in assumed g, barometer noise/quantisation/rate, weather drift,
//! a stationary reference barometer).
//!
//! The truth (height, specific force, body rates, orientation on the IMU
//! grid) is precomputed at construction; [`Simulator::next`] only draws
//! noise and merges the streams in time order, without allocating, so the
//! daemon can pull 200 samples/s from it. Same seed, same output.
//!
//! Frames: world ENU (z up); the quaternion rotates sensor → world. The
//! accelerometer measures specific force f_s = Rᵀ·(a_world + g·ẑ), so a
//! sensor lying flat at rest reads (0, 0, +g).

pub mod analysis;
mod profile;
mod scenario;
pub mod traj;

use nalgebra::{Quaternion, Rotation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use altifuse_pipeline::recording::{Record, TruthSample, TruthStep};
use altifuse_pipeline::wire::{BaroSample, Header, ImuSample, BARO_MOBILE, BARO_REFERENCE};

pub use profile::{
    altitude_of, pressure_at, pressure_gradient, SensorProfile, SimParams, MTIG, PHONE,
    TRUE_GRAVITY_MPS2,
};

/// A scripted motion scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Scenario {
    /// Paper experiment 1: on a table, rapid ±0.5 m hand moves, floor to 2 m.
    Lift,
    /// Paper experiment 2: chest-mounted, 3.42 m staircase with a landing, five squats.
    Stairs,
    /// Several elevator rides, standing inside.
    Elevator,
    /// ≥ 10 min of office life: desks, corridors, stairs and lifts, weather drift.
    Office,
}

impl Scenario {
    pub const ALL: [Scenario; 4] = [
        Scenario::Lift,
        Scenario::Stairs,
        Scenario::Elevator,
        Scenario::Office,
    ];

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    pub fn name(self) -> &'static str {
        match self {
            Scenario::Lift => "lift",
            Scenario::Stairs => "stairs",
            Scenario::Elevator => "elevator",
            Scenario::Office => "office",
        }
    }
}

/// The simulated sensor class (see [`SensorProfile`] for the numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SensorKind {
    /// The paper's Xsens MTi-G.
    Mtig,
    /// A current phone-class IMU and barometer.
    Phone,
}

impl SensorKind {
    pub const ALL: [SensorKind; 2] = [SensorKind::Mtig, SensorKind::Phone];

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    pub fn name(self) -> &'static str {
        match self {
            SensorKind::Mtig => "mtig",
            SensorKind::Phone => "phone",
        }
    }
}

/// What to simulate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimSpec {
    pub scenario: Scenario,
    pub sensor: SensorKind,
    pub seed: u64,
    pub imu_rate_hz: f64,
}

impl SimSpec {
    /// The given scenario and sensor at the default 200 Hz IMU rate (the paper's T = 0.005 s).
    pub fn new(scenario: Scenario, sensor: SensorKind, seed: u64) -> Self {
        Self {
            scenario,
            sensor,
            seed,
            imu_rate_hz: 200.0,
        }
    }
}

/// Opt-in imperfections beyond the seed's error model; none by default, so
/// a plain [`Simulator::new`] is the paper's setting. They let the
/// estimator's gating and its handling of irregular timestamps be tested.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Disturbances {
    /// Mean number of pressure transients per minute on the worn barometer
    /// (a door slamming, a lift's doors, a gust in a stairwell): half-sine
    /// pulses of 8–40 Pa (0.7–3.3 m) lasting 0.2–1.5 s.
    pub pressure_spikes_per_min: f64,
    /// Std of the IMU timestamp error, s (stamped early or late; sampling stays
    /// regular). Clipped to ±0.45 sample periods, so time never goes backwards.
    pub imu_jitter_s: f64,
    /// Probability that an IMU sample (and its truth row) is lost.
    pub imu_drop_prob: f64,
    /// A coloured error of the worn barometer besides its white noise: a
    /// first-order Gauss-Markov height error of this std, m (0 = none), as
    /// the phones in ../shared/data show (a low-passed sensor, indoor air).
    pub baro_coloured_m: f64,
    /// Its time constant, s.
    pub baro_coloured_tau_s: f64,
    /// The worn barometer's output low-passed by a first-order IIR filter
    /// of this time constant, s (0 = none), as MEMS barometers' own IIR
    /// filters do (and a phone's filtered altimeter output): its samples
    /// then lag the pressure by about this much.
    pub baro_lowpass_s: f64,
}

/// Error sources the simulator can leave out, one at a time, to show what
/// each costs the estimator (the benchmark's error budget). Everything else
/// — every random draw included — stays as in the plain run of the same seed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Exact {
    /// The reference barometer reads the weather exactly: no noise, no
    /// quantisation (so the weather is removed exactly).
    pub reference: bool,
    /// The AHRS quaternion has no tilt error.
    pub ahrs: bool,
}

/// A spec the simulator cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("imu_rate_hz must be a finite rate between 10 and 10000 Hz, got {0}")]
    BadImuRate(f64),
    #[error("{name} must be {range}, got {value}")]
    BadDisturbance {
        name: &'static str,
        range: &'static str,
        value: f64,
    },
}

/// Noise-free state of the IMU at one IMU sample.
#[derive(Debug, Clone, Copy)]
struct TruthPoint {
    height_m: f64,
    /// True specific force, sensor frame.
    force: [f64; 3],
    /// True body rates, sensor frame.
    rate: [f64; 3],
    /// True orientation sensor → world, [w, x, y, z].
    q: [f64; 4],
}

/// Random-number streams, one per purpose, so changing one stream's use
/// leaves the others' draws alone.
const STREAM_TRAJECTORY: u64 = 1;
const STREAM_PARAMS: u64 = 2;
const STREAM_IMU: u64 = 3;
const STREAM_BARO: u64 = 4;
const STREAM_REF: u64 = 5;
const STREAM_TIMING: u64 = 6;
const STREAM_SPIKES: u64 = 7;
const STREAM_COLOURED: u64 = 8;

fn stream(seed: u64, s: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(s);
    r
}

/// A first-order Gauss–Markov process x⁺ = a·x + s·w sampled at a fixed step.
#[derive(Debug, Clone, Copy)]
struct GaussMarkov {
    a: f64,
    s: f64,
}

impl GaussMarkov {
    fn new(std: f64, tau_s: f64, dt_s: f64) -> Self {
        let a = (-dt_s / tau_s).exp();
        Self {
            a,
            s: std * (1.0 - a * a).sqrt(),
        }
    }
    #[inline]
    fn step(&self, x: f64, rng: &mut ChaCha8Rng) -> f64 {
        self.a * x + self.s * rng.sample::<f64, _>(StandardNormal)
    }
}

/// The simulated sensors of one scenario run (or of endless runs, [`Simulator::looping`]).
pub struct Simulator {
    spec: SimSpec,
    params: SimParams,
    truth: Vec<TruthPoint>,
    steps: Vec<TruthStep>,
    /// One run's length: `truth.len() / imu_rate_hz` (the next run starts there).
    period_s: f64,
    /// Height change over one run (0 for the scripted scenarios, which end where they start).
    height_per_loop_m: f64,
    looping: bool,
    // stream cursors (global sample indices)
    imu_n: u64,
    /// Stamped time of IMU sample `imu_n` (nominal time plus jitter).
    imu_t: f64,
    truth_pending: Option<TruthSample>,
    baro_j: u64,
    ref_j: u64,
    step_k: u64,
    baro_phase: f64,
    ref_phase: f64,
    // error-model state
    rng_imu: ChaCha8Rng,
    rng_baro: ChaCha8Rng,
    rng_ref: ChaCha8Rng,
    bias_gm: [f64; 3],
    tilt: [f64; 2],
    bias_proc: GaussMarkov,
    tilt_proc: GaussMarkov,
    /// Slow weather wander: (amplitude Pa, frequency Hz, phase rad).
    wander: [(f64, f64, f64); 3],
    disturbances: Disturbances,
    rng_timing: ChaCha8Rng,
    /// Pressure transients of one run: (start s, duration s, amplitude Pa).
    spikes: Vec<(f64, f64, f64)>,
    /// The worn barometer's coloured error: its process, its value (m) and
    /// its own random stream (so the other draws stay as without it).
    coloured_proc: Option<GaussMarkov>,
    coloured_m: f64,
    rng_coloured: ChaCha8Rng,
    /// The worn barometer's low-pass filter state (Pa), once it has a sample.
    lowpass_pa: Option<f64>,
}

impl Simulator {
    /// One run of the scenario.
    pub fn new(spec: &SimSpec) -> Result<Self, SimError> {
        Self::build(spec, false)
    }

    /// Repeats the scenario forever: time continues, each run draws new noise.
    pub fn looping(spec: &SimSpec) -> Result<Self, SimError> {
        Self::build(spec, true)
    }

    fn build(spec: &SimSpec, looping: bool) -> Result<Self, SimError> {
        let rate = spec.imu_rate_hz;
        if !(rate.is_finite() && (10.0..=10_000.0).contains(&rate)) {
            return Err(SimError::BadImuRate(rate));
        }
        let script = scenario::build(spec.scenario, stream(spec.seed, STREAM_TRAJECTORY));
        let mut prng = stream(spec.seed, STREAM_PARAMS);
        let profile = spec.sensor.profile();
        let params = SimParams::draw(
            &profile,
            rate,
            script.weather_drift_pa_per_h,
            script.weather_wander_pa,
            &mut prng,
        );

        let n = (script.duration_s * rate).round().max(2.0) as usize;
        let times = || (0..n).map(|i| i as f64 / rate);
        let ch: Vec<Vec<traj::Pva>> = script.ch.iter().map(|c| c.sample(times())).collect();
        let mount = Rotation3::from_matrix_unchecked(script.mount);
        let q_mount = UnitQuaternion::from_rotation_matrix(&mount);
        let g = params.gravity_mps2;
        let truth: Vec<TruthPoint> = (0..n)
            .map(|i| {
                let [h, x, y, roll, pitch, yaw] = [0, 1, 2, 3, 4, 5].map(|c| ch[c][i]);
                let q_body = UnitQuaternion::from_euler_angles(roll.p, pitch.p, yaw.p);
                let q = q_body * q_mount;
                let force = q.inverse_transform_vector(&Vector3::new(x.a, y.a, h.a + g));
                // body rates of the ZYX Euler angles
                let (sr, cr) = roll.p.sin_cos();
                let (sp, cp) = pitch.p.sin_cos();
                let w_body = Vector3::new(
                    roll.v - yaw.v * sp,
                    pitch.v * cr + yaw.v * sr * cp,
                    -pitch.v * sr + yaw.v * cr * cp,
                );
                let rate_s = mount.inverse_transform_vector(&w_body);
                TruthPoint {
                    height_m: script.h0 + h.p,
                    force: force.into(),
                    rate: rate_s.into(),
                    q: [q.w, q.i, q.j, q.k],
                }
            })
            .collect();
        let end = script.ch[0].eval(n as f64 / rate).p;
        let height_per_loop_m = end;

        let bias_proc = GaussMarkov::new(
            params.accel_bias_instability_mps2,
            params.accel_bias_tau_s,
            1.0 / rate,
        );
        let tilt_proc = GaussMarkov::new(
            params.tilt_error_std_rad,
            params.tilt_error_tau_s,
            1.0 / rate,
        );
        // start the slow processes in their stationary distribution
        let bias_gm = [0; 3]
            .map(|_| params.accel_bias_instability_mps2 * prng.sample::<f64, _>(StandardNormal));
        let tilt =
            [0; 2].map(|_| params.tilt_error_std_rad * prng.sample::<f64, _>(StandardNormal));
        let wander = [0; 3].map(|_| {
            (
                params.weather_wander_pa / 3.0,
                1.0 / prng.gen_range(400.0..1500.0),
                prng.gen_range(0.0..std::f64::consts::TAU),
            )
        });
        Ok(Self {
            spec: *spec,
            baro_phase: prng.gen_range(0.0..1.0),
            ref_phase: prng.gen_range(0.0..1.0),
            params,
            truth,
            steps: script.steps,
            period_s: n as f64 / rate,
            height_per_loop_m,
            looping,
            imu_n: 0,
            imu_t: 0.0,
            truth_pending: None,
            baro_j: 0,
            ref_j: 0,
            step_k: 0,
            rng_imu: stream(spec.seed, STREAM_IMU),
            rng_baro: stream(spec.seed, STREAM_BARO),
            rng_ref: stream(spec.seed, STREAM_REF),
            bias_gm,
            tilt,
            bias_proc,
            tilt_proc,
            wander,
            disturbances: Disturbances::default(),
            rng_timing: stream(spec.seed, STREAM_TIMING),
            spikes: Vec::new(),
            coloured_proc: None,
            coloured_m: 0.0,
            rng_coloured: stream(spec.seed, STREAM_COLOURED),
            lowpass_pa: None,
        })
    }

    /// Adds the given [`Disturbances`]; call before drawing the first record.
    pub fn with_disturbances(mut self, d: Disturbances) -> Result<Self, SimError> {
        let bad = |name, range, value| SimError::BadDisturbance { name, range, value };
        if !(d.pressure_spikes_per_min.is_finite()
            && (0.0..=60.0).contains(&d.pressure_spikes_per_min))
        {
            return Err(bad(
                "pressure_spikes_per_min",
                "between 0 and 60",
                d.pressure_spikes_per_min,
            ));
        }
        if !(d.imu_jitter_s.is_finite() && (0.0..=0.1).contains(&d.imu_jitter_s)) {
            return Err(bad("imu_jitter_s", "between 0 and 0.1 s", d.imu_jitter_s));
        }
        if !(d.imu_drop_prob.is_finite() && (0.0..=0.5).contains(&d.imu_drop_prob)) {
            return Err(bad("imu_drop_prob", "between 0 and 0.5", d.imu_drop_prob));
        }
        if !(d.baro_coloured_m.is_finite() && (0.0..=10.0).contains(&d.baro_coloured_m)) {
            return Err(bad(
                "baro_coloured_m",
                "between 0 and 10 m",
                d.baro_coloured_m,
            ));
        }
        if d.baro_coloured_m > 0.0
            && !(d.baro_coloured_tau_s.is_finite()
                && (0.01..=3600.0).contains(&d.baro_coloured_tau_s))
        {
            return Err(bad(
                "baro_coloured_tau_s",
                "between 0.01 and 3600 s",
                d.baro_coloured_tau_s,
            ));
        }
        if !(d.baro_lowpass_s.is_finite() && (0.0..=10.0).contains(&d.baro_lowpass_s)) {
            return Err(bad(
                "baro_lowpass_s",
                "between 0 and 10 s",
                d.baro_lowpass_s,
            ));
        }
        self.disturbances = d;
        self.lowpass_pa = None;
        self.coloured_proc = (d.baro_coloured_m > 0.0).then(|| {
            GaussMarkov::new(
                d.baro_coloured_m,
                d.baro_coloured_tau_s,
                1.0 / self.params.baro_rate_hz,
            )
        });
        self.rng_coloured = stream(self.spec.seed, STREAM_COLOURED);
        self.coloured_m = match self.coloured_proc {
            Some(_) => d.baro_coloured_m * self.rng_coloured.sample::<f64, _>(StandardNormal),
            None => 0.0,
        };
        let mut rng = stream(self.spec.seed, STREAM_SPIKES);
        self.spikes.clear();
        if d.pressure_spikes_per_min > 0.0 {
            let rate = d.pressure_spikes_per_min / 60.0;
            let mut t = 0.0;
            loop {
                // Poisson arrivals
                t += -(1.0 - rng.gen::<f64>()).ln() / rate;
                if t >= self.period_s {
                    break;
                }
                let dur = rng.gen_range(0.2..1.5);
                let amp = rng.gen_range(8.0..40.0) * if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
                self.spikes.push((t, dur, amp));
            }
        }
        self.imu_n = 0;
        if d.imu_drop_prob > 0.0 {
            // the first sample may be lost too
            self.imu_n = u64::MAX;
            self.advance_imu();
        } else {
            self.imu_t = self.jitter(0);
        }
        Ok(self)
    }

    /// Leaves out the error sources `exact` names; call before drawing the
    /// first record. The random streams are drawn as before, so the rest of
    /// the run (trajectory, the worn barometer's and the IMU's noise) is the
    /// same sample for sample.
    pub fn with_exact(mut self, exact: Exact) -> Self {
        if exact.reference {
            self.params.ref_noise_pa = 0.0;
            self.params.ref_noise_m = 0.0;
            // rounding to 1 nPa is no quantisation at 10⁵ Pa (2⁵³ ≫ 10¹⁴)
            self.params.ref_quant_pa = 1e-9;
        }
        if exact.ahrs {
            self.params.tilt_error_std_rad = 0.0;
            self.tilt = [0.0; 2];
            self.tilt_proc = GaussMarkov::new(
                0.0,
                self.params.tilt_error_tau_s,
                1.0 / self.spec.imu_rate_hz,
            );
        }
        self
    }

    /// Nominal time of IMU sample `n` plus its timestamp error.
    fn jitter(&mut self, n: u64) -> f64 {
        let period = 1.0 / self.spec.imu_rate_hz;
        let mut t = n as f64 * period;
        if self.disturbances.imu_jitter_s > 0.0 {
            let e =
                self.disturbances.imu_jitter_s * self.rng_timing.sample::<f64, _>(StandardNormal);
            t += e.clamp(-0.45 * period, 0.45 * period);
        }
        t
    }

    /// Moves to the next IMU sample that is not lost.
    fn advance_imu(&mut self) {
        loop {
            self.imu_n = self.imu_n.wrapping_add(1);
            let p = self.disturbances.imu_drop_prob;
            if p == 0.0 || self.rng_timing.gen::<f64>() >= p {
                break;
            }
        }
        self.imu_t = self.jitter(self.imu_n);
    }

    /// The disturbances in effect.
    pub fn disturbances(&self) -> &Disturbances {
        &self.disturbances
    }

    /// Pressure transient on the worn barometer at `t`, Pa.
    fn spike_pa(&self, t: f64) -> f64 {
        let local = t - (t / self.period_s).floor() * self.period_s;
        let mut p = 0.0;
        for &(t0, dur, amp) in &self.spikes {
            if local >= t0 && local < t0 + dur {
                p += amp * (std::f64::consts::PI * (local - t0) / dur).sin();
            }
        }
        p
    }

    /// One run's duration, s.
    pub fn duration_s(&self) -> f64 {
        self.period_s
    }

    pub fn spec(&self) -> &SimSpec {
        &self.spec
    }

    /// The true error parameters of this simulated device.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// IMU samples in one run.
    pub fn imu_samples_per_run(&self) -> usize {
        self.truth.len()
    }

    /// The truth steps (foot placements) of one run, times from the run's start.
    pub fn truth_steps(&self) -> &[TruthStep] {
        &self.steps
    }

    /// Time of the last IMU sample of a single run.
    fn t_last(&self) -> f64 {
        (self.truth.len() - 1) as f64 / self.spec.imu_rate_hz
    }

    /// True height at any time (linear between IMU samples), m.
    fn height_at(&self, t: f64) -> f64 {
        let n = self.truth.len();
        let loops = (t / self.period_s).floor();
        let local = (t - loops * self.period_s) * self.spec.imu_rate_hz;
        let i0 = (local.floor() as usize).min(n - 1);
        let frac = local - i0 as f64;
        let h0 = self.truth[i0].height_m;
        let h1 = if i0 + 1 < n {
            self.truth[i0 + 1].height_m
        } else {
            self.truth[0].height_m + self.height_per_loop_m
        };
        h0 + frac * (h1 - h0) + loops * self.height_per_loop_m
    }

    /// Atmospheric pressure change since t = 0 seen by both barometers, Pa.
    fn weather_pa(&self, t: f64) -> f64 {
        let mut p = self.params.weather_drift_pa_per_h * t / 3600.0;
        for (amp, f, ph) in self.wander {
            p += amp * ((std::f64::consts::TAU * f * t + ph).sin() - ph.sin());
        }
        p
    }

    fn imu_time(&self) -> f64 {
        self.imu_t
    }
    fn baro_time(&self) -> f64 {
        (self.baro_j as f64 + self.baro_phase) / self.params.baro_rate_hz
    }
    fn ref_time(&self) -> f64 {
        (self.ref_j as f64 + self.ref_phase) / self.params.ref_rate_hz
    }
    fn step_time(&self) -> f64 {
        if self.steps.is_empty() {
            return f64::INFINITY;
        }
        let len = self.steps.len() as u64;
        let loops = self.step_k / len;
        loops as f64 * self.period_s + self.steps[(self.step_k % len) as usize].t_s
    }

    fn next_imu(&mut self) -> Record {
        let t = self.imu_time();
        let i = (self.imu_n % self.truth.len() as u64) as usize;
        let loops = self.imu_n / self.truth.len() as u64;
        self.advance_imu();
        let p = self.truth[i];
        let prm = &self.params;
        let rng = &mut self.rng_imu;
        let mut accel = [0.0; 3];
        let mut gyro = [0.0; 3];
        for a in 0..3 {
            self.bias_gm[a] = self.bias_proc.step(self.bias_gm[a], rng);
            // eq. 2: y = K·(a − g) + b + n, K = I + D
            accel[a] = (1.0 + prm.accel_gain_error[a]) * p.force[a]
                + prm.accel_bias_mps2[a]
                + self.bias_gm[a]
                + prm.accel_noise_std_mps2 * rng.sample::<f64, _>(StandardNormal);
            gyro[a] = p.rate[a]
                + prm.gyro_bias_rps[a]
                + prm.gyro_noise_std_rps * rng.sample::<f64, _>(StandardNormal);
        }
        for e in &mut self.tilt {
            *e = self.tilt_proc.step(*e, rng);
        }
        // AHRS output: the true attitude rotated by a small world-frame
        // error (tilt about x and y, heading about z)
        let q_true = UnitQuaternion::new_unchecked(Quaternion::new(p.q[0], p.q[1], p.q[2], p.q[3]));
        let q_err = UnitQuaternion::from_scaled_axis(Vector3::new(
            self.tilt[0],
            self.tilt[1],
            prm.heading_error_rad,
        ));
        let q = q_err * q_true;
        self.truth_pending = Some(TruthSample {
            t_s: t,
            height_m: p.height_m + loops as f64 * self.height_per_loop_m,
        });
        Record::Imu(ImuSample {
            header: Header {
                sensor_time_s: t,
                ..Header::default()
            },
            accel_mps2: accel,
            gyro_rps: gyro,
            orientation_wxyz: [q.w, q.i, q.j, q.k],
            has_orientation: 1,
            _reserved: 0,
        })
    }

    fn next_baro(&mut self, reference: bool) -> Record {
        let (t, h, noise, quant) = if reference {
            let t = self.ref_time();
            self.ref_j += 1;
            (
                t,
                self.params.ref_height_m,
                self.params.ref_noise_pa,
                self.params.ref_quant_pa,
            )
        } else {
            let t = self.baro_time();
            self.baro_j += 1;
            if let Some(g) = self.coloured_proc {
                self.coloured_m = g.step(self.coloured_m, &mut self.rng_coloured);
            }
            (
                t,
                self.height_at(t) + self.coloured_m,
                self.params.baro_noise_pa,
                self.params.baro_quant_pa,
            )
        };
        let mut weather = self.weather_pa(t);
        if !reference && !self.spikes.is_empty() {
            weather += self.spike_pa(t);
        }
        let rng = if reference {
            &mut self.rng_ref
        } else {
            &mut self.rng_baro
        };
        // inverse of eq. 5 at the site, plus weather, white noise, quantisation
        let mut p = pressure_at(self.params.site_altitude_m + h)
            + weather
            + noise * rng.sample::<f64, _>(StandardNormal);
        let tau = self.disturbances.baro_lowpass_s;
        if !reference && tau > 0.0 {
            // first order, at the barometer's own rate (the sensor filters
            // before it quantises its output)
            let a = 1.0 / (1.0 + tau * self.params.baro_rate_hz);
            let y = self.lowpass_pa.map_or(p, |y| y + a * (p - y));
            self.lowpass_pa = Some(y);
            p = y;
        }
        let p = (p / quant).round() * quant;
        // worn sensors sit warm near the body; the reference stays at room temperature
        let (base, swing) = if reference { (21.0, 0.2) } else { (25.0, 0.5) };
        let temp = base
            + swing * (std::f64::consts::TAU * t / 900.0).sin()
            + 0.02 * rng.sample::<f64, _>(StandardNormal);
        Record::Baro(BaroSample {
            header: Header {
                sensor_time_s: t,
                ..Header::default()
            },
            pressure_pa: p,
            temperature_c: (temp * 100.0).round() / 100.0,
            source: if reference {
                BARO_REFERENCE
            } else {
                BARO_MOBILE
            },
            _reserved: 0,
        })
    }
}

impl Iterator for Simulator {
    type Item = Record;

    /// The next record of any stream, in time order. Allocation-free.
    fn next(&mut self) -> Option<Record> {
        if let Some(t) = self.truth_pending.take() {
            return Some(Record::Truth(t));
        }
        let limit = if self.looping {
            f64::INFINITY
        } else {
            self.t_last()
        };
        let imu_done = !self.looping && self.imu_n >= self.truth.len() as u64;
        let cand = [
            if imu_done {
                f64::INFINITY
            } else {
                self.imu_time()
            },
            self.baro_time(),
            self.ref_time(),
            self.step_time(),
        ];
        let (which, t) = cand
            .iter()
            .enumerate()
            .fold(
                (0, f64::INFINITY),
                |(bi, bt), (i, &t)| if t < bt { (i, t) } else { (bi, bt) },
            );
        if t.is_nan() || t > limit {
            return None;
        }
        Some(match which {
            0 => self.next_imu(),
            1 => self.next_baro(false),
            2 => self.next_baro(true),
            _ => {
                let len = self.steps.len() as u64;
                let s = self.steps[(self.step_k % len) as usize];
                self.step_k += 1;
                Record::Step(TruthStep {
                    t_s: t,
                    rise_m: s.rise_m,
                })
            }
        })
    }
}

#[cfg(test)]
mod tests;

/// The simulator as the acquire stage's source (the daemon's default): it
/// never fails and must be paced by the caller.
impl altifuse_pipeline::source::SampleSource for Simulator {
    fn next_record(&mut self) -> Result<Option<Record>, altifuse_pipeline::source::SourceError> {
        Ok(self.next())
    }

    fn needs_pacing(&self) -> bool {
        true
    }

    fn describe(&self) -> String {
        format!(
            "simulator: {} / {} seed {}{}",
            self.spec.scenario.name(),
            self.spec.sensor.name(),
            self.spec.seed,
            if self.looping { ", looping" } else { "" }
        )
    }
}
