//! Monte Carlo checks of the paper's error analysis (section II-B), as
//! plain results for the benchmark to print and the tests to assert.
//!
//! (a) Pure white accelerometer noise double-integrated at rate 1/T gives a
//!     second-order random walk, σ_h(t) = σ·t^{3/2}·sqrt(T/3). The paper calls
//!     σ the "noise density", but the formula holds for σ = the *per-sample*
//!     standard deviation: h_n = T²·Σ(n−i+1)·a_i has variance
//!     σ²·T⁴·n³/3 = σ²·T·t³/3. With the density N (m/s²/√Hz, σ = N/√T) the
//!     same is σ_h(t) = N·t^{3/2}/√3, independent of the rate.
//! (b) eq. 4: a static sensor with tilt error φ of the assumed vertical and a
//!     bias b at angle α to it, projected with the tilted quaternion (eq. 1)
//!     and an assumed g off by δg, has mean vertical-acceleration error
//!     e ≈ −g·φ²/2 + b·cos α − δg (exactly g·(cos φ − 1) + b·cos α − δg).
//! (c) Not in the paper: the height error the best causal estimator keeps
//!     while the wearer moves, when the only errors left are the
//!     accelerometer's and the barometer's white noise (every bias, the
//!     calibration and the weather known). It is the steady state of the
//!     Kalman filter for [h, v] driven by the acceleration:
//!     σ_h∞² = √2·q^{1/4}·R^{3/4}, q = N² the accelerometer noise density
//!     squared (m²/s³), R = σ_b²/f_b the barometer's variance per sample over
//!     its rate (m²·s). From the continuous Riccati equation
//!     0 = AP + PAᵀ + Q − PHᵀR⁻¹HP: P_vv-term q = P_hv²/R, P_hv-term
//!     P_vv = P_hh·P_hv/R, P_hh-term 2·P_hv = P_hh²/R. No filter beats it on
//!     a long walk; rests (velocity known) do better.

use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// One time point of check (a).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomWalkPoint {
    pub t_s: f64,
    /// Standard deviation of the double-integrated height over the runs, m.
    pub empirical_std_m: f64,
    /// σ·t^{3/2}·sqrt(T/3), m.
    pub predicted_std_m: f64,
}

/// Result of check (a).
#[derive(Debug, Clone, PartialEq)]
pub struct RandomWalkCheck {
    /// Per-sample noise std σ, m/s².
    pub sigma_mps2: f64,
    /// The same noise as a density σ·√T, m/s²/√Hz.
    pub density_mps2_per_rthz: f64,
    pub rate_hz: f64,
    pub runs: usize,
    pub points: Vec<RandomWalkPoint>,
}

/// Check (a): `runs` independent runs of white noise of per-sample std
/// `sigma` at `rate_hz`, double-integrated as the filter's prediction does
/// (v⁺ = v + T·a, h⁺ = h + T·v⁺), std of h at each of `times_s`.
pub fn random_walk(
    sigma: f64,
    rate_hz: f64,
    times_s: &[f64],
    runs: usize,
    seed: u64,
) -> RandomWalkCheck {
    let dt = 1.0 / rate_hz;
    let idx: Vec<usize> = times_s
        .iter()
        .map(|t| (t * rate_hz).round() as usize)
        .collect();
    let n_max = idx.iter().copied().max().unwrap_or(0);
    let mut sum_sq = vec![0.0f64; idx.len()];
    let mut sum = vec![0.0f64; idx.len()];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..runs {
        let (mut v, mut h) = (0.0f64, 0.0f64);
        let mut next = 0usize;
        for n in 1..=n_max {
            let a = sigma * rng.sample::<f64, _>(StandardNormal);
            v += dt * a;
            h += dt * v;
            for (j, &i) in idx.iter().enumerate().skip(next) {
                if i == n {
                    sum[j] += h;
                    sum_sq[j] += h * h;
                    next = j + 1;
                }
            }
        }
    }
    let points = times_s
        .iter()
        .enumerate()
        .map(|(j, &t)| {
            let mean = sum[j] / runs as f64;
            let var = (sum_sq[j] / runs as f64 - mean * mean) * runs as f64 / (runs as f64 - 1.0);
            RandomWalkPoint {
                t_s: t,
                empirical_std_m: var.max(0.0).sqrt(),
                predicted_std_m: sigma * t.powf(1.5) * (dt / 3.0).sqrt(),
            }
        })
        .collect();
    RandomWalkCheck {
        sigma_mps2: sigma,
        density_mps2_per_rthz: sigma * dt.sqrt(),
        rate_hz,
        runs,
        points,
    }
}

/// Inputs of check (b).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Eq4Case {
    /// Tilt error of the AHRS vertical, rad.
    pub tilt_error_rad: f64,
    /// |b|, m/s².
    pub bias_mps2: f64,
    /// Angle between b and the (assumed) vertical in the sensor frame, rad.
    pub bias_angle_rad: f64,
    /// Assumed g minus true g, m/s².
    pub delta_g_mps2: f64,
    /// True local gravity, m/s².
    pub gravity_mps2: f64,
    /// Per-sample accelerometer white-noise std, m/s².
    pub noise_mps2: f64,
    pub samples: usize,
}

/// Result of check (b).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Eq4Check {
    pub case: Eq4Case,
    /// Mean of the projected vertical acceleration of the static samples, m/s².
    pub measured_mps2: f64,
    /// Its Monte Carlo standard error, m/s².
    pub standard_error_mps2: f64,
    /// eq. 4: −g·φ²/2 + b·cos α − δg.
    pub eq4_mps2: f64,
    /// eq. 3 without the gain term: g·(cos φ − 1) + b·cos α − δg.
    pub exact_mps2: f64,
}

/// Check (b): static samples of a sensor in a random attitude, with the bias
/// placed at angle α to the AHRS's (tilted) vertical, projected by eq. 1.
pub fn eq4(case: Eq4Case, seed: u64) -> Eq4Check {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let tau = std::f64::consts::TAU;
    // random true attitude
    let q_true = UnitQuaternion::from_euler_angles(
        rng.gen_range(-0.5..0.5),
        rng.gen_range(-0.5..0.5),
        rng.gen_range(0.0..tau),
    );
    // AHRS attitude: tilted by φ about a random horizontal world axis
    let az: f64 = rng.gen_range(0.0..tau);
    let axis = Vector3::new(az.cos(), az.sin(), 0.0);
    let q_ahrs = UnitQuaternion::from_scaled_axis(axis * case.tilt_error_rad) * q_true;
    let g = case.gravity_mps2;
    let force = q_true.inverse_transform_vector(&Vector3::new(0.0, 0.0, g));
    // z: the vertical as the AHRS believes it, in the sensor frame (eq. 1)
    let z = q_ahrs.inverse_transform_vector(&Vector3::z());
    // a unit vector ⟂ z, at a random azimuth, for the bias direction
    let u0 = z.cross(&Vector3::new(1.0, 0.3, -0.2)).normalize();
    let u1 = z.cross(&u0);
    let beta: f64 = rng.gen_range(0.0..tau);
    let u = u0 * beta.cos() + u1 * beta.sin();
    let bias = (z * case.bias_angle_rad.cos() + u * case.bias_angle_rad.sin()) * case.bias_mps2;
    let g_assumed = g + case.delta_g_mps2;
    let (mut sum, mut sum_sq) = (0.0f64, 0.0f64);
    for _ in 0..case.samples {
        let n = Vector3::new(
            rng.sample::<f64, _>(StandardNormal),
            rng.sample::<f64, _>(StandardNormal),
            rng.sample::<f64, _>(StandardNormal),
        ) * case.noise_mps2;
        let y = force + bias + n;
        let a = z.dot(&y) - g_assumed; // eq. 1; the true value is 0 (at rest)
        sum += a;
        sum_sq += a * a;
    }
    let m = case.samples as f64;
    let mean = sum / m;
    let var = (sum_sq / m - mean * mean).max(0.0);
    let phi = case.tilt_error_rad;
    let b_term = case.bias_mps2 * case.bias_angle_rad.cos();
    Eq4Check {
        case,
        measured_mps2: mean,
        standard_error_mps2: (var / m).sqrt(),
        eq4_mps2: -g * phi * phi / 2.0 + b_term - case.delta_g_mps2,
        exact_mps2: g * (phi.cos() - 1.0) + b_term - case.delta_g_mps2,
    }
}

/// The cases the benchmark prints: tilt errors 0.3°–5°, MTi-G-class bias
/// at several angles, the simulator's true g against an assumed 9.81.
pub fn eq4_cases(samples: usize) -> Vec<Eq4Case> {
    let mut v = Vec::new();
    for (phi_deg, b, alpha_deg) in [
        (0.3, 0.04, 0.0),
        (1.0, 0.04, 60.0),
        (2.0, 0.02, 90.0),
        (5.0, 0.05, 120.0),
        (3.0, 0.0, 0.0),
    ] {
        v.push(Eq4Case {
            tilt_error_rad: f64::to_radians(phi_deg),
            bias_mps2: b,
            bias_angle_rad: f64::to_radians(alpha_deg),
            delta_g_mps2: 9.81 - super::TRUE_GRAVITY_MPS2,
            gravity_mps2: super::TRUE_GRAVITY_MPS2,
            noise_mps2: 0.03,
            samples,
        });
    }
    v
}

/// Check (c): the steady-state height std, m, of the optimal [h, v] filter
/// in continuous motion with white accelerometer noise of density
/// `accel_density` (m/s²/√Hz) and a barometer of per-sample variance
/// `baro_var_m2` (noise and quantisation, m²) at `baro_rate_hz`.
pub fn steady_state_height_std(accel_density: f64, baro_var_m2: f64, baro_rate_hz: f64) -> f64 {
    let q = accel_density * accel_density;
    let r = baro_var_m2 / baro_rate_hz;
    (std::f64::consts::SQRT_2 * q.powf(0.25) * r.powf(0.75)).sqrt()
}

/// Check (c) by Monte Carlo, scored as the benchmark scores a scenario:
/// the optimal [h, v] filter (everything known but the white noise) on
/// continuous motion, in runs of `run_s`, each run's error with its mean
/// removed; the worst run of every `group` runs, as the accuracy table takes
/// the worst of its seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimalInMotion {
    pub run_s: f64,
    pub group: usize,
    pub groups: usize,
    /// Mean over all runs of the mean-square error without removing the
    /// mean, as a std: the ergodic estimate of σ_h∞, m.
    pub std_m: f64,
    /// Median over the groups of the worst run's RMS (mean removed), m.
    pub worst_rms_median_m: f64,
    /// Median over the groups of the worst run's max |error| (mean removed), m.
    pub worst_max_median_m: f64,
    /// Fraction of the groups whose worst run stays within the `targets`
    /// (RMS, max) given (the probability that ten seeds would meet them).
    pub groups_meeting: f64,
}

/// Runs check (c) by Monte Carlo: one long chain of the filter (started in
/// its steady state by a 20-time-constant burn-in) is cut into consecutive
/// runs; the filter's time constant (R/q)^{1/4} is 14 s for the MTi-G, so
/// runs of a minute are nearly independent. The truth is still (the error
/// of a linear filter does not depend on the trajectory).
#[allow(clippy::too_many_arguments)]
pub fn optimal_in_motion(
    accel_density: f64,
    baro_var_m2: f64,
    baro_rate_hz: f64,
    imu_rate_hz: f64,
    run_s: f64,
    group: usize,
    groups: usize,
    targets: (f64, f64),
    seed: u64,
) -> OptimalInMotion {
    use crate::fuse::kalman::Kalman;
    use nalgebra::{SMatrix, SVector};
    let (group, groups) = (group.max(1), groups.max(1));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dt = 1.0 / imu_rate_hz;
    let sa = accel_density * imu_rate_hz.sqrt();
    let var_a = sa * sa;
    let sb = baro_var_m2.sqrt();
    let tau = (baro_var_m2 / baro_rate_hz / (accel_density * accel_density)).powf(0.25);
    let mut k = Kalman::<2>::new(SVector::zeros(), SMatrix::identity());
    let baro_every = imu_rate_hz / baro_rate_hz;
    let (mut i, mut next_baro) = (0u64, 0.0f64);
    let mut step = |k: &mut Kalman<2>, rng: &mut ChaCha8Rng| {
        // the accelerometer reads 0 + noise; the barometer 0 + noise
        let a = sa * rng.sample::<f64, _>(StandardNormal);
        let _ = k.predict_paper(dt, a, var_a);
        if i as f64 >= next_baro {
            next_baro += baro_every;
            let z = sb * rng.sample::<f64, _>(StandardNormal);
            let _ = k.update_state(0, z, baro_var_m2);
        }
        i += 1;
    };
    for _ in 0..(20.0 * tau * imu_rate_hz) as u64 {
        step(&mut k, &mut rng);
    }
    let n = (run_s * imu_rate_hz).round().max(2.0) as usize;
    let mut errs = vec![0.0f64; n];
    let (mut ms_sum, mut ms_n) = (0.0f64, 0usize);
    let mut worst_rms = Vec::with_capacity(groups);
    let mut worst_max = Vec::with_capacity(groups);
    let mut meeting = 0usize;
    for _ in 0..groups {
        let (mut wr, mut wm) = (0.0f64, 0.0f64);
        for _ in 0..group {
            for e in errs.iter_mut() {
                step(&mut k, &mut rng);
                *e = k.x[0];
            }
            let mean = errs.iter().sum::<f64>() / n as f64;
            let (mut ss, mut mx) = (0.0f64, 0.0f64);
            for &e in &errs {
                ms_sum += e * e;
                ss += (e - mean) * (e - mean);
                mx = mx.max((e - mean).abs());
            }
            ms_n += n;
            wr = wr.max((ss / n as f64).sqrt());
            wm = wm.max(mx);
        }
        if wr <= targets.0 && wm <= targets.1 {
            meeting += 1;
        }
        worst_rms.push(wr);
        worst_max.push(wm);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    OptimalInMotion {
        run_s,
        group,
        groups,
        std_m: (ms_sum / ms_n as f64).sqrt(),
        worst_rms_median_m: median(&mut worst_rms),
        worst_max_median_m: median(&mut worst_max),
        groups_meeting: meeting as f64 / groups as f64,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn second_order_random_walk_matches_the_paper() {
        // 4000 runs: the relative std error of a std estimate is 1/sqrt(2·4000) ≈ 1.1 %;
        // allow 6 % (> 5 standard errors) plus the discretisation (n³/3 vs n(n+1)(2n+1)/6).
        let sigma = 0.028; // MTi-G: 0.002 m/s²/√Hz at 200 Hz
        let r = random_walk(sigma, 200.0, &[1.0, 2.0, 5.0, 10.0], 4000, 7);
        for p in &r.points {
            let rel = p.empirical_std_m / p.predicted_std_m - 1.0;
            assert!(rel.abs() < 0.06, "{p:?}: {rel}");
        }
        assert!((r.density_mps2_per_rthz - 0.028 / 200f64.sqrt()).abs() < 1e-12);
        // t^{3/2} growth: 10 s is 31.6× the 1 s value
        let ratio = r.points[3].empirical_std_m / r.points[0].empirical_std_m;
        assert!((ratio / 10f64.powf(1.5) - 1.0).abs() < 0.1, "{ratio}");
    }

    /// The formula against the filter code itself: the paper filter's
    /// discrete predict (every IMU sample) and barometer update (at its rate)
    /// with the profiles' noise levels settle at the continuous-time value.
    #[test]
    fn the_filter_settles_at_the_steady_state_height_std() {
        use crate::fuse::kalman::Kalman;
        use nalgebra::{SMatrix, SVector};
        for p in [super::super::MTIG, super::super::PHONE] {
            let imu_hz = 200.0;
            let q = 12.0; // Pa per m, only to express quantisation in m
            let baro_var = p.baro_noise_m.powi(2) + (p.baro_quant_pa / q).powi(2) / 12.0;
            let var_a = p.accel_noise_density.powi(2) * imu_hz;
            let mut k = Kalman::<2>::new(SVector::zeros(), SMatrix::identity());
            let dt = 1.0 / imu_hz;
            let mut next_baro = 0.0;
            let mut sum = 0.0;
            let mut n = 0u32;
            // 2000 s: the filter's time constant is (R/q)^{1/4} ≈ 14 s for the MTi-G
            for i in 0..(2000.0 * imu_hz) as u32 {
                let t = i as f64 * dt;
                k.predict_paper(dt, 0.0, var_a).unwrap();
                if t >= next_baro {
                    next_baro += 1.0 / p.baro_rate_hz;
                    k.update_state(0, 0.0, baro_var).unwrap();
                }
                if t > 1000.0 {
                    // the time average over the update cycle
                    sum += k.p[(0, 0)];
                    n += 1;
                }
            }
            let measured = (sum / n as f64).sqrt();
            let bound = steady_state_height_std(p.accel_noise_density, baro_var, p.baro_rate_hz);
            // the continuous formula against the sampled filter: a few %
            assert!(
                (measured / bound - 1.0).abs() < 0.05,
                "{measured} vs {bound}"
            );
        }
        // the MTi-G's value: 0.002 m/s²/√Hz, 1 m at 7 Hz
        let s = steady_state_height_std(0.002, 1.0, 7.0);
        assert!((s - 0.1212).abs() < 0.001, "{s}");
    }

    /// The Monte Carlo's own error std is the formula's (ergodicity), and
    /// removing each run's mean can only lower the RMS.
    #[test]
    fn the_optimal_filter_in_motion_keeps_the_steady_state_error() {
        let (d, var, hz) = (0.002, 1.0, 7.0);
        let m = optimal_in_motion(d, var, hz, 200.0, 70.0, 10, 20, (0.12, 0.35), 5);
        let bound = steady_state_height_std(d, var, hz);
        // 200 runs of 70 s, ~5 time constants each: ~1000 independent
        // stretches, the std of a std estimate ~2 %
        assert!(
            (m.std_m / bound - 1.0).abs() < 0.08,
            "{} vs {bound}",
            m.std_m
        );
        assert!(m.worst_rms_median_m < 2.0 * bound, "{m:?}");
        assert!(m.worst_max_median_m > m.worst_rms_median_m, "{m:?}");
        assert!((0.0..=1.0).contains(&m.groups_meeting));
    }

    #[test]
    fn eq4_predicts_the_static_vertical_error() {
        for (i, case) in eq4_cases(200_000).into_iter().enumerate() {
            let c = eq4(case, 11 + i as u64);
            // 5 standard errors of the mean, plus eq. 4's φ⁴ truncation (g·φ⁴/24)
            let phi = case.tilt_error_rad;
            let tol = 5.0 * c.standard_error_mps2 + case.gravity_mps2 * phi.powi(4) / 24.0 + 1e-9;
            assert!((c.measured_mps2 - c.eq4_mps2).abs() < tol, "{c:?}");
            assert!((c.measured_mps2 - c.exact_mps2).abs() < 5.0 * c.standard_error_mps2 + 1e-9);
        }
        // a 5° tilt alone costs −g·φ²/2 ≈ −0.037 m/s²: it must show
        let c = eq4(
            Eq4Case {
                tilt_error_rad: 5f64.to_radians(),
                bias_mps2: 0.0,
                bias_angle_rad: 0.0,
                delta_g_mps2: 0.0,
                gravity_mps2: 9.8123,
                noise_mps2: 0.03,
                samples: 100_000,
            },
            3,
        );
        assert!((c.measured_mps2 + 0.0373).abs() < 0.001, "{c:?}");
    }
}
