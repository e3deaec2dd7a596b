//! Six-position accelerometer calibration (paper II-B, eq. 2).
//!
//! At rest the accelerometer measures gravity only, so for every static
//! orientation j, with the model y = K·f + b (eq. 2, K diagonal):
//!
//! ```text
//!     | K⁻¹ (y_j − b) | = g
//! ```
//!
//! [`Calibrator`] finds the static segments of a recording (accelerometer
//! and gyro quiet for at least `min_static_s`), averages the specific force
//! of each, and solves this for b and K by Levenberg–Marquardt (damped
//! Gauss–Newton) least squares over ≥ 6 distinct orientations.
//!
//! **Scale.** K and g appear only as the products k_i·g (the accelerometer
//! reads k·g at rest): scaling every gain by s and g by 1/s fits equally well, so g is not observable from the
//! accelerometer alone. Either g is given (e.g. from
//! [`normal_gravity_mps2`] for the site's latitude and altitude) and the
//! gains are absolute, or the gains' mean is fixed to 1 and g is what the
//! recording's own |y| says. Both make a = z·K⁻¹(y − b) − g vanish at rest,
//! which is what the height needs; they differ only by a common gain error
//! (≈ 1e-3 of the acceleration), which the barometer absorbs.

use altifuse_pipeline::config::CalibrationConfig;
use altifuse_pipeline::wire::ImuSample;
use nalgebra::{Matrix6, SymmetricEigen, Vector3, Vector6};

/// At least this many distinct orientations: 6 unknowns (b, K/g).
pub const MIN_ORIENTATIONS: usize = 6;
/// Condition number of the normal equations beyond which the orientations
/// do not determine the parameters.
const MAX_CONDITION: f64 = 1e10;
const MAX_ITERATIONS: usize = 200;

/// How static segments are found and the scale fixed.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrateOptions {
    /// A static segment lasts at least this long, s.
    pub min_static_s: f64,
    /// Statistics are taken over windows of this length, s.
    pub window_s: f64,
    /// Largest per-axis accelerometer std of a static window, m/s²;
    /// `None`: 4× the recording's quietest windows (its noise floor),
    /// within [0.02, 0.3].
    pub accel_std_max_mps2: Option<f64>,
    /// Largest per-axis gyro std of a static window, rad/s; `None`: 4× the
    /// noise floor, within [0.005, 0.05].
    pub gyro_std_max_rps: Option<f64>,
    /// Largest |mean gyro| of a static window, rad/s (a slow turn is not rest).
    pub gyro_mean_max_rps: f64,
    /// Two segments whose mean specific force directions differ by less
    /// than this are the same orientation, degrees.
    pub min_separation_deg: f64,
    /// Local g, m/s², when known: fixes the scale (see the module docs).
    pub gravity_mps2: Option<f64>,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        Self {
            min_static_s: 4.0,
            window_s: 0.5,
            accel_std_max_mps2: None,
            gyro_std_max_rps: None,
            gyro_mean_max_rps: 0.1,
            min_separation_deg: 30.0,
            gravity_mps2: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrateError {
    #[error("no IMU samples")]
    NoSamples,
    #[error(
        "found {found} distinct static orientation(s) in {segments} static segment(s) of at \
         least {min_static_s} s; a six-position calibration needs at least {MIN_ORIENTATIONS} \
         (e.g. each axis pointing up and down, held still for {min_static_s} s)"
    )]
    TooFewOrientations {
        found: usize,
        segments: usize,
        min_static_s: f64,
    },
    #[error("the static orientations do not determine the calibration: {0}")]
    IllConditioned(String),
    #[error("the least-squares fit did not converge in {0} iterations")]
    NotConverged(usize),
}

/// One static segment found in the recording.
#[derive(Debug, Clone, PartialEq)]
pub struct StaticSegment {
    pub t_start_s: f64,
    pub t_end_s: f64,
    pub samples: u64,
    /// Mean raw specific force, sensor frame, m/s².
    pub mean_mps2: [f64; 3],
    /// Which distinct orientation (0-based) it belongs to.
    pub orientation: usize,
    /// | K⁻¹(ȳ − b) | − g after the fit, m/s².
    pub residual_mps2: f64,
}

/// How the K/g scale was fixed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    /// g given; gains absolute.
    GravityGiven,
    /// Mean of the gains fixed to 1; g from the recording.
    MeanGainOne,
}

/// The result: the `[calibration]` section and how well it fits.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub config: CalibrationConfig,
    pub scale: Scale,
    pub segments: Vec<StaticSegment>,
    pub orientations: usize,
    pub imu_samples: u64,
    pub rms_residual_mps2: f64,
    pub max_residual_mps2: f64,
    /// Segments − 6 unknowns.
    pub degrees_of_freedom: usize,
    /// 1σ of bias and gains from the residual scatter (`None` with 0 dof).
    pub bias_std_mps2: Option<[f64; 3]>,
    pub gain_std: Option<[f64; 3]>,
    pub iterations: usize,
    /// The thresholds used for static windows.
    pub accel_std_max_mps2: f64,
    pub gyro_std_max_rps: f64,
}

/// Normal gravity on the WGS84 ellipsoid (Somigliana) with the free-air
/// correction for altitude: a good local g where it was not measured.
pub fn normal_gravity_mps2(latitude_deg: f64, altitude_m: f64) -> f64 {
    let s2 = latitude_deg.to_radians().sin().powi(2);
    9.780_325_335_9 * (1.0 + 0.001_931_852_652_41 * s2) / (1.0 - 0.006_694_379_990_13 * s2).sqrt()
        - 3.086e-6 * altitude_m
}

#[derive(Debug, Clone, Copy, Default)]
struct Window {
    t0: f64,
    t1: f64,
    n: u64,
    /// Sums of (a − first a) and squares, for a cancellation-free variance.
    a_ref: [f64; 3],
    a_sum: [f64; 3],
    a_sq: [f64; 3],
    g_ref: [f64; 3],
    g_sum: [f64; 3],
    g_sq: [f64; 3],
}

impl Window {
    fn start(s: &ImuSample) -> Self {
        let mut w = Window {
            t0: s.header.sensor_time_s,
            a_ref: s.accel_mps2,
            g_ref: s.gyro_rps,
            ..Default::default()
        };
        w.add(s);
        w
    }
    fn add(&mut self, s: &ImuSample) {
        self.t1 = s.header.sensor_time_s;
        self.n += 1;
        for i in 0..3 {
            let da = s.accel_mps2[i] - self.a_ref[i];
            self.a_sum[i] += da;
            self.a_sq[i] += da * da;
            let dg = s.gyro_rps[i] - self.g_ref[i];
            self.g_sum[i] += dg;
            self.g_sq[i] += dg * dg;
        }
    }
    fn mean_accel(&self) -> Vector3<f64> {
        Vector3::from_fn(|i, _| self.a_ref[i] + self.a_sum[i] / self.n as f64)
    }
    fn mean_gyro(&self) -> Vector3<f64> {
        Vector3::from_fn(|i, _| self.g_ref[i] + self.g_sum[i] / self.n as f64)
    }
    fn max_std(n: u64, sum: &[f64; 3], sq: &[f64; 3]) -> f64 {
        let n = n as f64;
        (0..3)
            .map(|i| (sq[i] / n - (sum[i] / n).powi(2)).max(0.0).sqrt())
            .fold(0.0, f64::max)
    }
    fn accel_std(&self) -> f64 {
        Self::max_std(self.n, &self.a_sum, &self.a_sq)
    }
    fn gyro_std(&self) -> f64 {
        Self::max_std(self.n, &self.g_sum, &self.g_sq)
    }
}

/// Streams IMU samples in; [`finish`](Self::finish) finds the static
/// segments and solves. Keeps one small record per window, not the samples.
#[derive(Debug, Clone)]
pub struct Calibrator {
    opts: CalibrateOptions,
    windows: Vec<Window>,
    current: Option<Window>,
    samples: u64,
}

impl Calibrator {
    pub fn new(opts: CalibrateOptions) -> Self {
        Self {
            opts,
            windows: Vec::new(),
            current: None,
            samples: 0,
        }
    }

    /// Feeds one IMU sample (time order). Non-finite samples are skipped.
    pub fn push(&mut self, s: &ImuSample) {
        let finite = s.header.sensor_time_s.is_finite()
            && s.accel_mps2
                .iter()
                .chain(&s.gyro_rps)
                .all(|v| v.is_finite());
        if !finite {
            return;
        }
        self.samples += 1;
        match &mut self.current {
            Some(w) if s.header.sensor_time_s < w.t0 + self.opts.window_s => w.add(s),
            _ => {
                if let Some(w) = self.current.take() {
                    self.windows.push(w);
                }
                self.current = Some(Window::start(s));
            }
        }
    }

    pub fn finish(mut self) -> Result<Calibration, CalibrateError> {
        if let Some(w) = self.current.take() {
            self.windows.push(w);
        }
        let opts = &self.opts;
        let usable: Vec<&Window> = self.windows.iter().filter(|w| w.n >= 3).collect();
        if usable.is_empty() {
            return Err(CalibrateError::NoSamples);
        }
        let floor = |f: &dyn Fn(&Window) -> f64| {
            let mut v: Vec<f64> = usable.iter().map(|w| f(w)).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 10]
        };
        let accel_thr = opts
            .accel_std_max_mps2
            .unwrap_or_else(|| (4.0 * floor(&Window::accel_std)).clamp(0.02, 0.3));
        let gyro_thr = opts
            .gyro_std_max_rps
            .unwrap_or_else(|| (4.0 * floor(&Window::gyro_std)).clamp(0.005, 0.05));
        let is_static = |w: &Window| {
            w.n >= 3
                && w.accel_std() <= accel_thr
                && w.gyro_std() <= gyro_thr
                && w.mean_gyro().norm() <= opts.gyro_mean_max_rps
        };
        // A slow drift of the mean ends a segment: one orientation per segment.
        let join_tol = (3.0 * accel_thr).max(0.1);

        let mut runs: Vec<Vec<&Window>> = Vec::new();
        let mut run: Vec<&Window> = Vec::new();
        let mut run_sum = Vector3::zeros();
        let mut run_n = 0u64;
        for w in &self.windows {
            let joins = is_static(w)
                && run.last().is_some_and(|p: &&Window| {
                    w.t0 - p.t1 <= 2.0 * opts.window_s
                        && (w.mean_accel() - run_sum / run_n as f64).norm() <= join_tol
                });
            if !joins {
                if !run.is_empty() {
                    runs.push(std::mem::take(&mut run));
                }
                run_sum = Vector3::zeros();
                run_n = 0;
                if !is_static(w) {
                    continue;
                }
            }
            run_sum += w.mean_accel() * w.n as f64;
            run_n += w.n;
            run.push(w);
        }
        if !run.is_empty() {
            runs.push(run);
        }

        let mut segments: Vec<StaticSegment> = Vec::new();
        let mut directions: Vec<Vector3<f64>> = Vec::new();
        for r in &runs {
            // The edge windows may hold the end of the motion: drop them.
            if r.len() < 3 {
                continue;
            }
            let kept = &r[1..r.len() - 1];
            let (t0, t1) = (kept[0].t0, kept[kept.len() - 1].t1);
            if t1 - t0 < opts.min_static_s {
                continue;
            }
            let n: u64 = kept.iter().map(|w| w.n).sum();
            let mean = kept
                .iter()
                .fold(Vector3::zeros(), |acc, w| acc + w.mean_accel() * w.n as f64)
                / n as f64;
            let dir = mean.normalize();
            let cos_sep = opts.min_separation_deg.to_radians().cos();
            let orientation = match directions.iter().position(|d| d.dot(&dir) > cos_sep) {
                Some(i) => i,
                None => {
                    directions.push(dir);
                    directions.len() - 1
                }
            };
            segments.push(StaticSegment {
                t_start_s: t0,
                t_end_s: t1,
                samples: n,
                mean_mps2: mean.into(),
                orientation,
                residual_mps2: f64::NAN,
            });
        }
        if directions.len() < MIN_ORIENTATIONS {
            return Err(CalibrateError::TooFewOrientations {
                found: directions.len(),
                segments: segments.len(),
                min_static_s: opts.min_static_s,
            });
        }

        let means: Vec<Vector3<f64>> = segments.iter().map(|s| s.mean_mps2.into()).collect();
        let fit = solve(&means)?;
        let (g, gains) = match opts.gravity_mps2 {
            Some(g) => (g, fit.m.map(|m| 1.0 / (m * g))),
            None => {
                let g = fit.m.map(|m| 1.0 / m).mean();
                (g, fit.m.map(|m| 1.0 / (m * g)))
            }
        };
        let mut sq = 0.0;
        let mut worst: f64 = 0.0;
        for (seg, y) in segments.iter_mut().zip(&means) {
            let r = (y - fit.b).component_div(&gains).norm() - g;
            seg.residual_mps2 = r;
            sq += r * r;
            worst = worst.max(r.abs());
        }
        let dof = segments.len() - 6;
        let (bias_std, gain_std) = match (dof, fit.covariance) {
            (d, Some(cov)) if d > 0 => {
                // Normalised residuals: r / g.
                let s2 = sq / (g * g) / d as f64;
                let b: [f64; 3] = std::array::from_fn(|i| (s2 * cov[(i, i)]).sqrt());
                let k: [f64; 3] = std::array::from_fn(|i| {
                    (s2 * cov[(i + 3, i + 3)]).sqrt() / (fit.m[i] * fit.m[i] * g)
                });
                (Some(b), Some(k))
            }
            _ => (None, None),
        };
        Ok(Calibration {
            config: CalibrationConfig {
                accel_bias_mps2: fit.b.into(),
                accel_gain: gains.into(),
                gravity_mps2: g,
            },
            scale: if opts.gravity_mps2.is_some() {
                Scale::GravityGiven
            } else {
                Scale::MeanGainOne
            },
            orientations: directions.len(),
            imu_samples: self.samples,
            rms_residual_mps2: (sq / segments.len() as f64).sqrt(),
            max_residual_mps2: worst,
            degrees_of_freedom: dof,
            bias_std_mps2: bias_std,
            gain_std,
            iterations: fit.iterations,
            accel_std_max_mps2: accel_thr,
            gyro_std_max_rps: gyro_thr,
            segments,
        })
    }
}

/// The scale-free fit: b and m = 1/(k·g) per axis, so |m ⊙ (y − b)| = 1.
#[derive(Debug, Clone)]
struct Fit {
    b: Vector3<f64>,
    m: Vector3<f64>,
    /// (JᵀJ)⁻¹ at the solution, for parameter uncertainties.
    covariance: Option<Matrix6<f64>>,
    iterations: usize,
}

fn residuals_and_normal(
    means: &[Vector3<f64>],
    p: &Vector6<f64>,
) -> (f64, Matrix6<f64>, Vector6<f64>) {
    let b = Vector3::new(p[0], p[1], p[2]);
    let m = Vector3::new(p[3], p[4], p[5]);
    let mut cost = 0.0;
    let mut jtj = Matrix6::zeros();
    let mut jtr = Vector6::zeros();
    for y in means {
        let d = y - b;
        let u = m.component_mul(&d);
        let n = u.norm();
        let r = n - 1.0;
        cost += r * r;
        let dir = if n > 0.0 { u / n } else { Vector3::zeros() };
        let mut j = Vector6::zeros();
        for i in 0..3 {
            j[i] = -dir[i] * m[i];
            j[i + 3] = dir[i] * d[i];
        }
        jtj += j * j.transpose();
        jtr += j * r;
    }
    (cost, jtj, jtr)
}

fn solve(means: &[Vector3<f64>]) -> Result<Fit, CalibrateError> {
    // Start: no bias, unit gains at the mean |y|.
    let scale = means.iter().map(|y| y.norm()).sum::<f64>() / means.len() as f64;
    if scale.is_nan() || scale <= 0.0 {
        return Err(CalibrateError::IllConditioned(
            "the accelerometer reads zero at rest".into(),
        ));
    }
    let mut p = Vector6::new(0.0, 0.0, 0.0, 1.0 / scale, 1.0 / scale, 1.0 / scale);
    let (mut cost, mut jtj, mut jtr) = residuals_and_normal(means, &p);
    let mut lambda = 1e-3;
    let mut converged = false;
    let mut iterations = 0;
    while iterations < MAX_ITERATIONS {
        iterations += 1;
        let mut a = jtj;
        for i in 0..6 {
            a[(i, i)] += lambda * jtj[(i, i)].max(1e-12);
        }
        let Some(chol) = a.cholesky() else {
            lambda *= 10.0;
            continue;
        };
        let step = chol.solve(&(-jtr));
        let candidate = p + step;
        let (c, jj, jr) = residuals_and_normal(means, &candidate);
        if c <= cost {
            let small = step.norm() <= 1e-13 * (1.0 + p.norm()) || cost - c <= 1e-24;
            p = candidate;
            (cost, jtj, jtr) = (c, jj, jr);
            lambda = (lambda * 0.1).max(1e-12);
            if small {
                converged = true;
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e12 {
                // No step improves: at the minimum to machine precision.
                converged = true;
                break;
            }
        }
    }
    if !converged {
        return Err(CalibrateError::NotConverged(iterations));
    }
    // Conditioning of the unit-free problem: scale columns to unit diagonal.
    let d = Vector6::from_fn(|i, _| jtj[(i, i)].sqrt());
    if d.iter().any(|v| v.is_nan() || *v <= 0.0) {
        return Err(CalibrateError::IllConditioned(
            "a parameter has no effect on the fit".into(),
        ));
    }
    let scaled = Matrix6::from_fn(|i, j| jtj[(i, j)] / (d[i] * d[j]));
    let eig = SymmetricEigen::new(scaled).eigenvalues;
    let (lo, hi) = (eig.min(), eig.max());
    if lo.is_nan() || lo <= 0.0 || hi / lo > MAX_CONDITION {
        return Err(CalibrateError::IllConditioned(format!(
            "condition number {:.1e}; turn every axis both up and down",
            hi / lo.max(f64::MIN_POSITIVE)
        )));
    }
    let m = Vector3::new(p[3], p[4], p[5]);
    if m.iter().any(|v| v.is_nan() || *v <= 0.0) {
        return Err(CalibrateError::IllConditioned(
            "the fit gives a non-positive gain".into(),
        ));
    }
    Ok(Fit {
        b: Vector3::new(p[0], p[1], p[2]),
        m,
        covariance: jtj.try_inverse(),
        iterations,
    })
}

/// A synthetic calibration session: the sensor held still in each given
/// orientation, turned between them, with the eq. 2 error model. For tests
/// and for trying `altifuse calibrate` without hardware.
pub mod synthetic {
    use altifuse_pipeline::wire::ImuSample;
    use nalgebra::{UnitQuaternion, Vector3};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// The truth the session is generated from.
    #[derive(Debug, Clone)]
    pub struct Session {
        pub bias_mps2: [f64; 3],
        pub gain: [f64; 3],
        pub gravity_mps2: f64,
        pub rate_hz: f64,
        pub static_s: f64,
        pub turn_s: f64,
        pub accel_noise_mps2: f64,
        pub gyro_noise_rps: f64,
        /// Sensor → level attitudes held still, in order.
        pub attitudes: Vec<UnitQuaternion<f64>>,
    }

    /// ±x, ±y, ±z up, then the extra tilted attitudes given as (roll, pitch) in degrees.
    pub fn six_faces_and(extra_roll_pitch_deg: &[(f64, f64)]) -> Vec<UnitQuaternion<f64>> {
        let mut v: Vec<UnitQuaternion<f64>> = [
            Vector3::z(),
            -Vector3::z(),
            Vector3::x(),
            -Vector3::x(),
            Vector3::y(),
            -Vector3::y(),
        ]
        .iter()
        .map(|axis| {
            UnitQuaternion::rotation_between(axis, &Vector3::z()).unwrap_or_else(|| {
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
            })
        })
        .collect();
        v.extend(
            extra_roll_pitch_deg.iter().map(|(r, p)| {
                UnitQuaternion::from_euler_angles(r.to_radians(), p.to_radians(), 0.3)
            }),
        );
        v
    }

    /// The IMU samples (no quaternion) of the session.
    pub fn samples(s: &Session, seed: u64) -> Vec<ImuSample> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let an =
            Normal::new(0.0, s.accel_noise_mps2.max(0.0)).unwrap_or(Normal::new(0.0, 0.0).unwrap());
        let gn =
            Normal::new(0.0, s.gyro_noise_rps.max(0.0)).unwrap_or(Normal::new(0.0, 0.0).unwrap());
        let dt = 1.0 / s.rate_hz;
        let mut out = Vec::new();
        let mut t = 0.0;
        let mut emit =
            |q: UnitQuaternion<f64>, rate: Vector3<f64>, t: f64, rng: &mut ChaCha8Rng| {
                let f = q.inverse_transform_vector(&Vector3::new(0.0, 0.0, s.gravity_mps2));
                let mut x = ImuSample::default();
                x.header.sensor_time_s = t;
                for i in 0..3 {
                    x.accel_mps2[i] = s.gain[i] * f[i] + s.bias_mps2[i] + an.sample(rng);
                    x.gyro_rps[i] = rate[i] + gn.sample(rng);
                }
                out.push(x);
            };
        for (k, q) in s.attitudes.iter().enumerate() {
            let n_static = (s.static_s * s.rate_hz) as usize;
            for _ in 0..n_static {
                emit(*q, Vector3::zeros(), t, &mut rng);
                t += dt;
            }
            if let Some(next) = s.attitudes.get(k + 1) {
                let n_turn = (s.turn_s * s.rate_hz).max(1.0) as usize;
                let mut prev = *q;
                for i in 1..=n_turn {
                    // Smooth start and stop (raised cosine), about the centre.
                    let x = i as f64 / n_turn as f64;
                    let frac = 0.5 - 0.5 * (std::f64::consts::PI * x).cos();
                    let qi = q.slerp(next, frac);
                    let rate = (prev.inverse() * qi).scaled_axis() / dt;
                    emit(qi, rate, t, &mut rng);
                    prev = qi;
                    t += dt;
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::synthetic::{samples, six_faces_and, Session};
    use super::*;

    fn session(extra: &[(f64, f64)]) -> Session {
        Session {
            bias_mps2: [0.06, -0.09, 0.15],
            gain: [1.012, 0.991, 1.004],
            gravity_mps2: 9.8062,
            rate_hz: 100.0,
            static_s: 6.0,
            turn_s: 2.0,
            accel_noise_mps2: 0.03,
            gyro_noise_rps: 0.003,
            attitudes: six_faces_and(extra),
        }
    }

    fn run(s: &Session, opts: CalibrateOptions) -> Result<Calibration, CalibrateError> {
        let mut c = Calibrator::new(opts);
        for x in samples(s, 42) {
            c.push(&x);
        }
        c.finish()
    }

    #[test]
    fn normal_gravity_formula() {
        assert!((normal_gravity_mps2(0.0, 0.0) - 9.780_325).abs() < 1e-5);
        assert!((normal_gravity_mps2(90.0, 0.0) - 9.832_185).abs() < 1e-5);
        assert!((normal_gravity_mps2(45.0, 0.0) - 9.806_198).abs() < 1e-5);
        assert!((normal_gravity_mps2(45.0, 1000.0) - 9.803_112).abs() < 1e-5);
    }

    #[test]
    fn recovers_bias_gain_and_gravity_from_nine_positions() {
        let s = session(&[(35.0, 20.0), (-50.0, 40.0), (120.0, -30.0)]);
        let opts = CalibrateOptions {
            gravity_mps2: Some(s.gravity_mps2),
            ..Default::default()
        };
        let c = run(&s, opts).unwrap();
        assert_eq!(c.segments.len(), 9);
        assert_eq!(c.orientations, 9);
        assert_eq!(c.scale, Scale::GravityGiven);
        assert_eq!(c.degrees_of_freedom, 3);
        for i in 0..3 {
            assert!(
                (c.config.accel_bias_mps2[i] - s.bias_mps2[i]).abs() < 0.005,
                "bias {:?} vs {:?}",
                c.config.accel_bias_mps2,
                s.bias_mps2
            );
            assert!(
                (c.config.accel_gain[i] - s.gain[i]).abs() < 5e-4,
                "gain {:?} vs {:?}",
                c.config.accel_gain,
                s.gain
            );
        }
        assert_eq!(c.config.gravity_mps2, s.gravity_mps2);
        // Mean of 500 samples of 0.03 noise: ~0.0013 per axis.
        assert!(c.rms_residual_mps2 < 0.005, "{}", c.rms_residual_mps2);
        assert!(c.bias_std_mps2.is_some() && c.gain_std.is_some());
        // Each segment lies inside its true 6 s rest (then 2 s of turning)
        // and keeps most of it (edge windows trimmed).
        for (k, seg) in c.segments.iter().enumerate() {
            let rest = k as f64 * 8.0;
            assert!(seg.t_start_s >= rest && seg.t_end_s < rest + 6.0, "{seg:?}");
            assert!(seg.t_end_s - seg.t_start_s > 4.0, "{seg:?}");
            assert_eq!(seg.orientation, k);
        }
    }

    #[test]
    fn without_gravity_the_gains_mean_is_one_and_the_ratio_is_kept() {
        let s = session(&[(35.0, 20.0)]);
        let c = run(&s, CalibrateOptions::default()).unwrap();
        assert_eq!(c.scale, Scale::MeanGainOne);
        let k = c.config.accel_gain;
        assert!(((k[0] + k[1] + k[2]) / 3.0 - 1.0).abs() < 1e-12);
        let true_mean = s.gain.iter().sum::<f64>() / 3.0;
        assert!(
            (c.config.gravity_mps2 - s.gravity_mps2 * true_mean).abs() < 5e-3,
            "{}",
            c.config.gravity_mps2
        );
        for (i, ki) in k.iter().enumerate() {
            // What is observable: the rest reading k·g of each axis.
            let product = ki * c.config.gravity_mps2;
            let true_product = s.gain[i] * s.gravity_mps2;
            assert!((product / true_product - 1.0).abs() < 5e-4);
            assert!((c.config.accel_bias_mps2[i] - s.bias_mps2[i]).abs() < 0.005);
        }
    }

    #[test]
    fn calibration_makes_rest_read_zero_vertical_acceleration() {
        use crate::{Project, Stage};
        use altifuse_pipeline::config::OrientationConfig;
        use altifuse_pipeline::wire::VerticalAccel;
        let s = session(&[]);
        let c = run(&s, CalibrateOptions::default()).unwrap();
        // A tilted attitude not in the calibration set, noise-free.
        let q = UnitQuaternion::from_euler_angles(0.7, -0.4, 0.0);
        let f = q.inverse_transform_vector(&Vector3::new(0.0, 0.0, s.gravity_mps2));
        let x = ImuSample {
            accel_mps2: std::array::from_fn(|i| s.gain[i] * f[i] + s.bias_mps2[i]),
            orientation_wxyz: [q.w, q.i, q.j, q.k],
            has_orientation: 1,
            ..Default::default()
        };
        let mut out = VerticalAccel::default();
        Project::new(&c.config, &OrientationConfig::default()).process(&x, &mut out);
        assert!(out.accel_up_mps2.abs() < 0.005, "{}", out.accel_up_mps2);
        let mut raw = VerticalAccel::default();
        Project::new(&CalibrationConfig::default(), &OrientationConfig::default())
            .process(&x, &mut raw);
        assert!(raw.accel_up_mps2.abs() > 0.05, "{}", raw.accel_up_mps2);
    }
    use nalgebra::UnitQuaternion;

    #[test]
    fn five_orientations_are_an_error_that_says_how_many() {
        let mut s = session(&[]);
        s.attitudes.truncate(5);
        let e = run(&s, CalibrateOptions::default()).unwrap_err();
        assert_eq!(
            e,
            CalibrateError::TooFewOrientations {
                found: 5,
                segments: 5,
                min_static_s: 4.0
            }
        );
        assert!(e.to_string().contains("found 5 distinct"), "{e}");
    }

    #[test]
    fn repeated_orientations_count_once_and_short_rests_are_not_segments() {
        let mut s = session(&[]);
        // Back to +z up at the end: 7 segments, 6 orientations.
        let first = s.attitudes[0];
        s.attitudes.push(first);
        let c = run(&s, CalibrateOptions::default()).unwrap();
        assert_eq!((c.segments.len(), c.orientations), (7, 6));
        assert_eq!(c.segments[6].orientation, 0);
        // Rests shorter than min_static_s do not count.
        let e = run(
            &s,
            CalibrateOptions {
                min_static_s: 8.0,
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(
            matches!(e, CalibrateError::TooFewOrientations { found: 0, .. }),
            "{e}"
        );
    }

    #[test]
    fn orientations_in_one_plane_are_ill_conditioned() {
        let mut s = session(&[]);
        // Rotations about x only: the x axis never sees gravity.
        s.attitudes = (0..8)
            .map(|k| UnitQuaternion::from_euler_angles(k as f64 * 0.785, 0.0, 0.0))
            .collect();
        let e = run(&s, CalibrateOptions::default()).unwrap_err();
        assert!(matches!(e, CalibrateError::IllConditioned(_)), "{e}");
    }

    #[test]
    fn no_samples() {
        assert_eq!(
            Calibrator::new(CalibrateOptions::default()).finish(),
            Err(CalibrateError::NoSamples)
        );
    }
}
