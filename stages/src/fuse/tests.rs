use super::kalman::{bias_model, measure, paper_model};
use super::*;
use altifuse_pipeline::config::SensorProfile;
use altifuse_pipeline::wire::Header;
use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn header(t: f64) -> Header {
    Header {
        sensor_time_s: t,
        ..Header::default()
    }
}

fn vertical(t: f64, a: f64, gyro: f64) -> FuseInput {
    FuseInput::Vertical(VerticalAccel {
        header: header(t),
        accel_up_mps2: a,
        specific_force_norm_mps2: 9.81 + a,
        gyro_norm_rps: gyro,
        ..VerticalAccel::default()
    })
}

fn baro(t: f64, h: f64) -> FuseInput {
    FuseInput::Baro(BaroHeight {
        header: header(t),
        height_m: h,
        raw_height_m: h,
        valid: 1,
        ..BaroHeight::default()
    })
}

fn cfg(mode: FilterMode, profile: SensorProfile) -> FilterConfig {
    FilterConfig {
        mode,
        profile,
        ..FilterConfig::default()
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

// ---------------------------------------------------------------- kalman.rs

#[test]
fn paper_predict_matches_hand_computation() {
    // eq. 6 with T = 0.005, a = 3, from x = [1, 2], P = I, σ_a = 0.08.
    let t = 0.005;
    let mut k = Kalman::<2>::new(Vector2::new(1.0, 2.0), Matrix2::identity());
    let (f, u, q) = paper_model(t, 3.0, 0.08 * 0.08);
    k.predict(&f, &u, &q).unwrap();
    // h⁺ = 1 + 0.005·2 + ½·0.005²·3 = 1.0100375, v⁺ = 2 + 0.005·3 = 2.015
    assert!(close(k.x[0], 1.0100375, 1e-14), "{}", k.x[0]);
    assert!(close(k.x[1], 2.015, 1e-14), "{}", k.x[1]);
    // F P Fᵀ = [[1 + T², T], [T, 1]]; Q = 0.0064·[[T⁴/4, T³/2], [T³/2, T²]]
    assert!(close(k.p[(0, 0)], 1.000025 + 1.0e-12, 1e-14));
    assert!(close(k.p[(0, 1)], 0.005 + 4.0e-10, 1e-14));
    assert!(close(k.p[(1, 0)], 0.005 + 4.0e-10, 1e-14));
    assert!(close(k.p[(1, 1)], 1.0 + 1.6e-7, 1e-14));
}

#[test]
fn joseph_update_matches_hand_computation() {
    // P = [[1, 0.2], [0.2, 0.5]], z = 2, R = 1: s = 2, K = [0.5, 0.1],
    // x = [1, 0.2], P = P − K s Kᵀ = [[0.5, 0.1], [0.1, 0.48]].
    let mut k = Kalman::<2>::new(Vector2::zeros(), Matrix2::new(1.0, 0.2, 0.2, 0.5));
    let inn = k.update(&measure(0), 2.0, 1.0).unwrap();
    assert_eq!(inn, Innovation { y: 2.0, s: 2.0 });
    assert!(close(k.x[0], 1.0, 1e-15) && close(k.x[1], 0.2, 1e-15));
    assert!(close(k.p[(0, 0)], 0.5, 1e-15));
    assert!(close(k.p[(0, 1)], 0.1, 1e-15) && close(k.p[(1, 0)], 0.1, 1e-15));
    assert!(close(k.p[(1, 1)], 0.48, 1e-15));
}

#[test]
fn bias_model_matches_hand_computation() {
    // With the bias equal to the measured acceleration the net acceleration is 0:
    // h⁺ = h + T·v, v⁺ = v, b⁺ = b; Q has q_b·T on the bias.
    let t = 0.01;
    let mut k = Kalman::<3>::new(Vector3::new(0.5, 1.0, 0.1), Matrix3::identity() * 0.01);
    let (f, u, q) = bias_model(t, 0.1, 0.04, 1e-6);
    k.predict(&f, &u, &q).unwrap();
    assert!(close(k.x[0], 0.5 + 0.01, 1e-14), "{}", k.x[0]);
    assert!(close(k.x[1], 1.0, 1e-14) && close(k.x[2], 0.1, 1e-14));
    assert!(close(q[(2, 2)], 1e-8, 1e-12));
    assert!(close(q[(0, 0)], 0.04 * 0.25e-8, 1e-12));
    // P⁺(v, b) = P(v, b) − T·P(b, b) = 0 − 0.01·0.01
    assert!(close(k.p[(1, 2)], -1e-4, 1e-12));
    // An unbiased measured 1 m/s² over T with bias 0.1 drives v by T·0.9.
    let mut k = Kalman::<3>::new(Vector3::new(0.0, 0.0, 0.1), Matrix3::identity());
    let (f, u, q) = bias_model(t, 1.0, 0.0, 0.0);
    k.predict(&f, &u, &q).unwrap();
    assert!(close(k.x[1], 0.009, 1e-12) && close(k.x[0], 0.5 * 1e-4 * 0.9, 1e-12));
}

/// The bias-vector model as a plain F, B·a, Q (for checking the written-out predict).
fn bias_vector_model(
    t: f64,
    a_m: f64,
    var_a: f64,
    qb: f64,
    u: &[f64; 4],
) -> (SMatrix<f64, 6, 6>, SVector<f64, 6>, SMatrix<f64, 6, 6>) {
    let c = 0.5 * t * t;
    let mut f = SMatrix::<f64, 6, 6>::identity();
    f[(0, 1)] = t;
    for i in 0..4 {
        f[(0, 2 + i)] = -c * u[i];
        f[(1, 2 + i)] = -t * u[i];
    }
    let g = SVector::<f64, 6>::from([c, t, 0.0, 0.0, 0.0, 0.0]);
    let mut q = g * g.transpose() * var_a;
    for i in 3..6 {
        q[(i, i)] += qb * t;
    }
    (f, g * a_m, q)
}

#[test]
fn bias_vector_predict_equals_the_generic_one_and_the_scalar_model() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n = Normal::<f64>::new(0.0, 1.0).unwrap();
    for _ in 0..1000 {
        let (t, a, var_a, qb) = (
            0.001 + 0.01 * n.sample(&mut rng).abs(),
            n.sample(&mut rng),
            0.01 * n.sample(&mut rng).abs(),
            1e-6 * n.sample(&mut rng).abs(),
        );
        let v = Vector3::from_fn(|_, _| n.sample(&mut rng)).normalize();
        let u = [1.0, v.x, v.y, v.z];
        let m = SMatrix::<f64, 6, 6>::from_fn(|_, _| n.sample(&mut rng));
        let p = m * m.transpose() + SMatrix::<f64, 6, 6>::identity() * 0.01;
        let x = SVector::<f64, 6>::from_fn(|_, _| n.sample(&mut rng));
        let (mut g, mut w) = (Kalman::<6>::new(x, p), Kalman::<6>::new(x, p));
        let (f, bu, q) = bias_vector_model(t, a, var_a, qb, &u);
        g.predict(&f, &bu, &q).unwrap();
        w.predict_bias_vector(t, a, var_a, [0.0, qb, qb, qb], &u)
            .unwrap();
        assert!((g.x - w.x).norm() < 1e-12 && (g.p - w.p).norm() < 1e-12 * p.norm());
        assert_eq!(w.p, w.p.transpose());
    }
    // With the sensor-frame part fixed at 0 it is the scalar-bias model on [h, v, c].
    let p3 = Matrix3::new(0.5, 0.1, 0.02, 0.1, 0.4, -0.01, 0.02, -0.01, 0.03);
    let mut p6 = SMatrix::<f64, 6, 6>::zeros();
    for i in 0..3 {
        for j in 0..3 {
            p6[(i, j)] = p3[(i, j)];
        }
    }
    let x3 = Vector3::new(0.3, -0.2, 0.05);
    let x6 = SVector::<f64, 6>::from([0.3, -0.2, 0.05, 0.0, 0.0, 0.0]);
    let (mut k3, mut k6) = (Kalman::<3>::new(x3, p3), Kalman::<6>::new(x6, p6));
    k3.predict_bias(0.005, 0.4, 0.01, 1e-6).unwrap();
    k6.predict_bias_vector(
        0.005,
        0.4,
        0.01,
        [1e-6, 0.0, 0.0, 0.0],
        &[1.0, 0.3, -0.2, 0.93],
    )
    .unwrap();
    for i in 0..3 {
        assert!(close(k3.x[i], k6.x[i], 1e-15));
        for j in 0..2 {
            assert!(close(k3.p[(i, j)], k6.p[(i, j)], 1e-15), "{i}{j}");
        }
    }
    assert!(close(k3.p[(2, 2)], k6.p[(2, 2)], 1e-15));
}

#[test]
fn state_update_equals_the_joseph_form() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let n = Normal::<f64>::new(0.0, 1.0).unwrap();
    for _ in 0..1000 {
        let m = SMatrix::<f64, 6, 6>::from_fn(|_, _| n.sample(&mut rng));
        let p = m * m.transpose() + SMatrix::<f64, 6, 6>::identity() * 0.01;
        let x = SVector::<f64, 6>::from_fn(|_, _| n.sample(&mut rng));
        let (z, r) = (n.sample(&mut rng), 0.01 + n.sample(&mut rng).abs());
        for i in [0, 1] {
            let (mut j, mut w) = (Kalman::<6>::new(x, p), Kalman::<6>::new(x, p));
            let a = j.update(&measure(i), z, r).unwrap();
            let b = w.update_state(i, z, r).unwrap();
            assert_eq!(a.y, b.y);
            assert!(close(a.s, b.s, 1e-12));
            assert!((j.x - w.x).norm() < 1e-12 * (1.0 + x.norm()));
            assert!((j.p - w.p).norm() < 1e-10 * p.norm());
            assert_eq!(w.p, w.p.transpose());
        }
    }
}

#[test]
fn written_out_predicts_equal_the_generic_one() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let u = Normal::<f64>::new(0.0, 1.0).unwrap();
    for _ in 0..1000 {
        let (t, a, var_a, qb) = (
            0.001 + 0.01 * u.sample(&mut rng).abs(),
            u.sample(&mut rng),
            0.01 * u.sample(&mut rng).abs(),
            1e-6 * u.sample(&mut rng).abs(),
        );
        let m = Matrix3::<f64>::from_fn(|_, _| u.sample(&mut rng));
        let p = m * m.transpose() + Matrix3::identity() * 0.01;
        let x = Vector3::from_fn(|_, _| u.sample(&mut rng));
        let (mut g, mut w) = (Kalman::<3>::new(x, p), Kalman::<3>::new(x, p));
        let (f, uu, q) = bias_model(t, a, var_a, qb);
        g.predict(&f, &uu, &q).unwrap();
        w.predict_bias(t, a, var_a, qb).unwrap();
        assert!((g.x - w.x).norm() < 1e-12 && (g.p - w.p).norm() < 1e-12 * p.norm());
        assert_eq!(w.p, w.p.transpose());
        let p2 = p.fixed_view::<2, 2>(0, 0).into_owned();
        let x2 = x.fixed_rows::<2>(0).into_owned();
        let (mut g, mut w) = (Kalman::<2>::new(x2, p2), Kalman::<2>::new(x2, p2));
        let (f, uu, q) = paper_model(t, a, var_a);
        g.predict(&f, &uu, &q).unwrap();
        w.predict_paper(t, a, var_a).unwrap();
        assert!((g.x - w.x).norm() < 1e-12 && (g.p - w.p).norm() < 1e-12 * p.norm());
    }
}

#[test]
fn kalman_refuses_bad_steps_without_changing_state() {
    let mut k = Kalman::<2>::new(Vector2::new(1.0, 0.0), Matrix2::identity());
    let before = k;
    assert_eq!(
        k.update(&measure(0), 1.0, -5.0),
        Err(KalmanError::MeasurementVariance(-5.0))
    );
    assert!(k.update(&measure(0), f64::NAN, 1.0).is_err());
    assert!(k.update(&measure(0), 1.0, f64::INFINITY).is_err());
    assert_eq!(k, before);
    // Zero variance measured exactly: innovation variance 0.
    let mut z = Kalman::<2>::new(Vector2::zeros(), Matrix2::new(0.0, 0.0, 0.0, 1.0));
    assert_eq!(
        z.update(&measure(0), 1.0, 0.0),
        Err(KalmanError::InnovationVariance(0.0))
    );
    // A predict that would make the covariance non-positive.
    let mut n = Kalman::<2>::new(Vector2::zeros(), Matrix2::identity());
    let q = Matrix2::new(-2.0, 0.0, 0.0, 0.0);
    assert_eq!(
        n.predict(&Matrix2::identity(), &Vector2::zeros(), &q),
        Err(KalmanError::Covariance)
    );
    let f = Matrix2::new(f64::NAN, 0.0, 0.0, 1.0);
    assert!(n.predict(&f, &Vector2::zeros(), &Matrix2::zeros()).is_err());
    assert_eq!(n.p, Matrix2::identity());
}

// ---------------------------------------------------------------- synthetic runs

/// A synthetic sensor: truth h(t), a(t); IMU at 200 Hz with bias and noise,
/// barometer at `baro_hz` with noise and quantisation.
struct Synth {
    imu_hz: f64,
    baro_hz: f64,
    accel_bias: f64,
    accel_std: f64,
    baro_std: f64,
    baro_q: f64,
    baro_offset: f64,
    /// A coloured part of the barometer's error besides the white one:
    /// first-order Gauss-Markov (std m, time constant s), as a phone's
    /// low-passed pressure and the air indoors give.
    baro_coloured: Option<(f64, f64)>,
}

impl Synth {
    fn phone() -> Self {
        Self {
            imu_hz: 200.0,
            baro_hz: 25.0,
            accel_bias: 0.05,
            accel_std: 0.03,
            baro_std: 0.1,
            baro_q: 0.0,
            baro_offset: 350.0,
            baro_coloured: None,
        }
    }
    fn mtig() -> Self {
        Self {
            baro_hz: 7.0,
            accel_std: 0.02,
            baro_std: 1.0,
            baro_q: 0.2,
            ..Self::phone()
        }
    }

    /// Runs `fuse` over [0, duration) and calls `each(t, truth_h, truth_v, &estimate)`.
    fn run(
        &self,
        fuse: &mut Fuse,
        seed: u64,
        duration: f64,
        truth: impl Fn(f64) -> (f64, f64, f64),
        mut each: impl FnMut(&Fuse, f64, f64, f64, &HeightEstimate),
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let na = Normal::new(0.0, self.accel_std).unwrap();
        let nb = Normal::new(0.0, self.baro_std).unwrap();
        let n = (duration * self.imu_hz) as u64;
        let baro_every = self.imu_hz / self.baro_hz;
        let mut next_baro = 0.0;
        let mut out = HeightEstimate::default();
        let unit = Normal::new(0.0, 1.0).unwrap();
        let mut coloured = match self.baro_coloured {
            Some((std, _)) => std * unit.sample(&mut rng),
            None => 0.0,
        };
        for i in 0..n {
            let t = i as f64 / self.imu_hz;
            let (h, v, a) = truth(t);
            if i as f64 >= next_baro {
                next_baro += baro_every;
                if let Some((std, tau)) = self.baro_coloured {
                    let phi = (-1.0 / (self.baro_hz * tau)).exp();
                    coloured =
                        phi * coloured + std * (1.0 - phi * phi).sqrt() * unit.sample(&mut rng);
                }
                let mut z = h + coloured + nb.sample(&mut rng);
                if self.baro_q > 0.0 {
                    z = (z / self.baro_q).round() * self.baro_q;
                }
                fuse.process(&baro(t, z + self.baro_offset), &mut out);
            }
            let am = a + self.accel_bias + na.sample(&mut rng);
            assert!(fuse.process(&vertical(t, am, 0.01), &mut out));
            each(fuse, t, h, v, &out);
        }
    }
}

fn rest(_t: f64) -> (f64, f64, f64) {
    (0.0, 0.0, 0.0)
}

/// Vertical sinusoid, amplitude 1 m, period 10 s: never at rest.
fn sway(t: f64) -> (f64, f64, f64) {
    let w = std::f64::consts::TAU / 10.0;
    ((w * t).sin(), w * (w * t).cos(), -w * w * (w * t).sin())
}

/// An elevator ride: rest until 20 s, +1 m/s² for 1.5 s, cruise at 1.5 m/s for
/// 12 s, −1 m/s² for 1.5 s, rest from 35 s.
fn elevator(t: f64) -> (f64, f64, f64) {
    let (t0, ta, tc) = (20.0, 1.5, 12.0);
    let (vmax, acc) = (1.5, 1.0);
    let ha = 0.5 * acc * ta * ta;
    if t < t0 {
        (0.0, 0.0, 0.0)
    } else if t < t0 + ta {
        let s = t - t0;
        (0.5 * acc * s * s, acc * s, acc)
    } else if t < t0 + ta + tc {
        let s = t - t0 - ta;
        (ha + vmax * s, vmax, 0.0)
    } else if t < t0 + 2.0 * ta + tc {
        let s = t - t0 - ta - tc;
        (
            ha + vmax * tc + vmax * s - 0.5 * acc * s * s,
            vmax - acc * s,
            -acc,
        )
    } else {
        (2.0 * ha + vmax * tc, 0.0, 0.0)
    }
}

fn is_spd<const N: usize>(p: &SMatrix<f64, N, N>) -> bool {
    *p == p.transpose() && p.cholesky().is_some()
}

fn core_p6(f: &Fuse) -> SMatrix<f64, 6, 6> {
    match f.core {
        Core::Bias(k) => k.p,
        _ => panic!("not the 6-state default filter"),
    }
}

#[test]
fn covariance_stays_symmetric_positive_definite_over_a_million_steps() {
    for (mode, weather_state) in [
        (FilterMode::Default, false),
        (FilterMode::Default, true),
        (FilterMode::Paper, false),
    ] {
        let mut fuse = Fuse::new(&FilterConfig {
            weather_state,
            ..cfg(mode, SensorProfile::Auto)
        });
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let na = Normal::new(0.0, 0.05).unwrap();
        let nb = Normal::new(0.0, 0.3).unwrap();
        let mut out = HeightEstimate::default();
        let mut t = 0.0;
        for i in 0u64..1_000_000 {
            // Jittery 200 Hz; a 3 s gap every 100 000 samples; baro only in
            // the first half and in every other 50 s slice of the second.
            t += 0.005 * (1.0 + 0.2 * (i as f64 * 0.37).sin());
            if i % 100_000 == 99_999 {
                t += 3.0;
            }
            let with_baro = i < 500_000 || (i / 10_000) % 2 == 0;
            if with_baro && i % 8 == 0 {
                // referenced (the weather residual is a state) in every
                // other 25 000 samples, unreferenced in between
                let referenced = (i / 25_000) % 2 == 0;
                fuse.process(
                    &FuseInput::Baro(BaroHeight {
                        header: header(t),
                        height_m: 100.0 + nb.sample(&mut rng),
                        valid: 1,
                        referenced: referenced as u32,
                        reference_drift_std_m: if referenced { 0.15 } else { 0.0 },
                        ..BaroHeight::default()
                    }),
                    &mut out,
                );
            }
            let a = na.sample(&mut rng) + 0.03;
            assert!(fuse.process(&vertical(t, a, 0.05), &mut out));
            assert!(out.height_m.is_finite() && out.height_std_m.is_finite());
            if i % 997 == 0 {
                match fuse.core {
                    Core::Bias(k) => assert!(is_spd(&k.p), "step {i}: {}", k.p),
                    Core::Weather(k) => assert!(is_spd(&k.p), "step {i}: {}", k.p),
                    Core::Paper(k) => {
                        assert!(k.p == k.p.transpose() && k.p.cholesky().is_some(), "{i}")
                    }
                }
            }
        }
        let c = fuse.counters();
        assert_eq!(c.time_gaps, 10, "{c:?}");
        assert_eq!(c.filter_resets, 0, "{c:?}");
        assert_eq!(c.imu_samples, 1_000_000);
    }
}

#[test]
fn bias_converges_on_a_constant_bias_while_moving() {
    // Never at rest (no ZUPT help): the bias is learnt from the barometer alone.
    for (synth, after_s, tol) in [(Synth::phone(), 60.0, 0.01), (Synth::mtig(), 240.0, 0.02)] {
        for seed in 1..=3 {
            let mut fuse = Fuse::new(&cfg(FilterMode::Default, SensorProfile::Auto));
            let mut worst: f64 = 0.0;
            synth.run(&mut fuse, seed, after_s + 60.0, sway, |_, t, _, _, e| {
                if t > after_s {
                    worst = worst.max((e.accel_bias_mps2 - synth.accel_bias).abs());
                }
            });
            assert!(
                worst < tol,
                "baro {} m seed {seed}: bias error {worst}",
                synth.baro_std
            );
        }
    }
}

#[test]
fn bias_converges_fast_at_rest() {
    let mut fuse = Fuse::new(&cfg(FilterMode::Default, SensorProfile::Mtig));
    let mut last = HeightEstimate::default();
    Synth::mtig().run(&mut fuse, 3, 30.0, rest, |_, _, _, _, e| last = *e);
    assert!(
        (last.accel_bias_mps2 - 0.05).abs() < 0.005,
        "{}",
        last.accel_bias_mps2
    );
    assert!(last.stationary());
    assert!(fuse.counters().zupts > 300);
}

#[test]
fn first_estimate_is_zero_and_origin_is_the_first_baro_height() {
    let mut fuse = Fuse::new(&FilterConfig::default());
    let mut first = None;
    let mut last = HeightEstimate::default();
    Synth::phone().run(&mut fuse, 1, 20.0, rest, |_, _, _, _, e| {
        first.get_or_insert(*e);
        last = *e;
    });
    assert_eq!(first.unwrap().height_m, 0.0);
    // 350 m of absolute baro height removed; ~0.1 m noise of the first sample remains.
    assert!(last.height_m.abs() < 0.4, "{}", last.height_m);
}

/// A run that begins at rest: its heights are relative to the start, and
/// while nothing has moved the height is the start's. They were relative
/// to the first barometer sample, one reading of a 1 m barometer, and
/// wandered from it to the barometer's mean while the device lay still:
/// on these seeds up to 1–2 m on a table (simulated MTi-G lift seeds 3, 6,
/// 8: +0.9 to +1.9 m at 5 s). The ride after the rest then starts from the
/// rest's average, not from that one reading.
#[test]
fn a_run_that_begins_at_rest_is_at_zero_until_it_moves() {
    let (mut worst_rest, mut after) = (0.0f64, Vec::new());
    for seed in 1..=8 {
        let mut fuse = Fuse::new(&FilterConfig::default());
        let mut end_err = Vec::new();
        Synth::mtig().run(&mut fuse, seed, 50.0, elevator, |_, t, h, _, e| {
            if t < 19.9 {
                worst_rest = worst_rest.max(e.height_m.abs());
            }
            if t >= 40.0 {
                end_err.push(e.height_m - h);
            }
        });
        after.push(end_err.iter().sum::<f64>() / end_err.len() as f64);
    }
    assert!(worst_rest < 1e-9, "at rest before the ride: {worst_rest} m");
    // after the 18 m ride, relative to the start: the rest's average
    // (≈ 1 m / √140 ≈ 0.1 m) is the origin's error, not a 1 m reading
    let rms = (after.iter().map(|e| e * e).sum::<f64>() / after.len() as f64).sqrt();
    assert!(rms < 0.3, "after the ride, mean errors {after:?}");
}

/// A lift cruising from the start: the IMU is quiet, but the barometer
/// says the height changes, so there was no rest to hold the start at;
/// the heights follow the ride from the first barometer sample.
#[test]
fn a_lift_cruising_from_the_start_is_not_held_at_zero() {
    let cruise = |t: f64| (1.5 * t, 1.5, 0.0);
    let mut fuse = Fuse::new(&FilterConfig::default());
    let mut worst = 0.0f64;
    Synth::phone().run(&mut fuse, 3, 20.0, cruise, |_, t, h, _, e| {
        if t >= 5.0 {
            worst = worst.max((e.height_m - h).abs());
        }
    });
    assert!(worst < 0.5, "{worst} m off a ride from the start");
}

#[test]
fn gate_rejects_a_pressure_spike_and_counts_it() {
    let mut fuse = Fuse::new(&cfg(FilterMode::Default, SensorProfile::Phone));
    let mut out = HeightEstimate::default();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let nb = Normal::new(0.0, 0.1).unwrap();
    let mut before = 0.0;
    let mut max_dev: f64 = 0.0;
    let mut rejected_flag = 0;
    for i in 0..(60 * 200) {
        let t = i as f64 * 0.005;
        if i % 8 == 0 {
            let spike = if i == 30 * 200 { 5.0 } else { 0.0 };
            fuse.process(&baro(t, nb.sample(&mut rng) + spike), &mut out);
        }
        fuse.process(&vertical(t, 0.0, 0.0), &mut out);
        if i == 30 * 200 - 1 {
            before = out.height_m;
        }
        if i >= 30 * 200 {
            max_dev = max_dev.max((out.height_m - before).abs());
            rejected_flag += (out.flags & EST_BARO_REJECTED != 0) as u32;
        }
    }
    let c = fuse.counters();
    assert_eq!(c.baro_rejected, 1, "{c:?}");
    assert_eq!(rejected_flag, 1);
    assert_eq!(c.gate_reopens, 0);
    assert!(max_dev < 0.05, "the spike moved the estimate by {max_dev}");
}

#[test]
fn long_rejection_reopens_the_gate() {
    // The barometer steps by 20 m with no acceleration seen (e.g. the IMU
    // stream is wrong): after `gate_reopen_s` the filter must follow. (20 m:
    // more than a person climbs in `gate_reopen_s`, so it stays a jump of the
    // barometer series until the re-open.)
    let mut fuse = Fuse::new(&cfg(FilterMode::Default, SensorProfile::Phone));
    let mut out = HeightEstimate::default();
    for i in 0..(60 * 200) {
        let t = i as f64 * 0.005;
        if i % 8 == 0 {
            let z = if t >= 30.0 { 20.0 } else { 0.0 };
            fuse.process(&baro(t, z + 0.01 * ((i / 8) % 3) as f64), &mut out);
        }
        fuse.process(&vertical(t, 0.0, 0.0), &mut out);
    }
    let c = fuse.counters();
    assert!(c.gate_reopens >= 1, "{c:?}");
    assert!(c.baro_rejected >= 40 && c.baro_rejected < 200, "{c:?}");
    assert!((out.height_m - 20.0).abs() < 0.1, "{}", out.height_m);
}

#[test]
fn zupt_fires_at_rest_but_not_in_a_cruising_elevator() {
    for (name, synth) in [("phone", Synth::phone()), ("mtig", Synth::mtig())] {
        for seed in 1..=3 {
            let mut fuse = Fuse::new(&FilterConfig::default());
            let (mut rest_zupts, mut ride_zupts, mut ride_stationary) = (0, 0, 0);
            let mut err: f64 = 0.0;
            synth.run(&mut fuse, seed, 60.0, elevator, |_, t, h, _, e| {
                let zupt = e.flags & EST_ZUPT != 0;
                if (5.0..20.0).contains(&t) || t > 40.0 {
                    rest_zupts += zupt as u32;
                }
                // The ride: from the first sample after the lift starts (at
                // t = 20 s exactly the velocity is still 0) to the stop.
                if t > 20.0 && t < 35.0 {
                    ride_zupts += zupt as u32;
                    ride_stationary += e.stationary() as u32;
                }
                if t > 10.0 {
                    err = err.max((e.height_m - h).abs());
                }
            });
            assert_eq!(ride_zupts, 0, "{name} seed {seed}: ZUPT during the ride");
            assert_eq!(ride_stationary, 0, "{name} seed {seed}");
            assert!(
                rest_zupts > 300,
                "{name} seed {seed}: {rest_zupts} ZUPTs at rest"
            );
            // Offset of the first baro sample included: within a few σ_baro/√N.
            assert!(
                err < 1.5 * synth.baro_std,
                "{name} seed {seed}: error {err}"
            );
        }
    }
}

/// A barometer as slow as FORMAT.md allows (1 Hz; phyphox's iPhone 0.93 Hz):
/// its rate is fitted to its last five samples (a 2 s window held two or
/// three, and rest was never detected), and its verdict lasts until the next.
#[test]
fn a_slow_barometer_still_tells_rest_from_a_cruising_elevator() {
    for (name, base) in [("phone", Synth::phone()), ("mtig", Synth::mtig())] {
        for baro_hz in [1.0, 0.93, 1.5] {
            let synth = Synth { baro_hz, ..base };
            for seed in 1..=2 {
                let mut fuse = Fuse::new(&FilterConfig::default());
                let (mut rest_zupts, mut ride_zupts) = (0, 0);
                synth.run(&mut fuse, seed, 60.0, elevator, |_, t, _, _, e| {
                    let zupt = e.flags & EST_ZUPT != 0;
                    if (10.0..20.0).contains(&t) || t > 45.0 {
                        rest_zupts += zupt as u32;
                    }
                    if t > 20.0 && t < 35.0 {
                        ride_zupts += zupt as u32;
                    }
                });
                let what = format!("{name} {baro_hz} Hz seed {seed}");
                assert_eq!(ride_zupts, 0, "{what}: ZUPT during the ride");
                // 15 s at rest, ZUPTs at up to 20 Hz: most of it
                assert!(rest_zupts > 150, "{what}: {rest_zupts} ZUPTs at rest");
            }
        }
    }
}

#[test]
fn paper_mode_uses_the_seeds_numbers() {
    let mut cfg = cfg(FilterMode::Paper, SensorProfile::Phone);
    cfg.baro_noise_m = 0.3; // ignored: the paper's configuration is fixed
    let mut fuse = Fuse::new(&cfg);
    assert_eq!(fuse.accel_noise_var(), 0.08 * 0.08);
    assert_eq!(fuse.baro_noise_var(), 1.0);
    assert!(matches!(fuse.core, Core::Paper(_)));
    let mut out = HeightEstimate::default();
    fuse.process(&vertical(0.0, 0.0, 0.0), &mut out);
    fuse.process(&vertical(0.005, 2.0, 0.0), &mut out);
    // One step of eq. 6 from rest with a = 2, T = 0.005.
    assert!(close(out.height_m, 0.5 * 0.005 * 0.005 * 2.0, 1e-12));
    assert!(close(out.velocity_mps, 0.01, 1e-12));
    assert_eq!(out.accel_bias_mps2, 0.0);
    // eq. 7: the first baro sets the origin (P_hh = 1 m²); the next one, 1 m
    // above, fuses with R = 1 m²: K_h = P_hh / (P_hh + 1).
    let p_hh = match fuse.core {
        Core::Paper(k) => k.p[(0, 0)],
        _ => unreachable!(),
    };
    fuse.process(&baro(0.006, 0.0), &mut out);
    let (h0, p0) = match fuse.core {
        Core::Paper(k) => (k.x[0], k.p[(0, 0)]),
        _ => unreachable!(),
    };
    assert!(
        close(p0, 0.5, 1e-9),
        "P_hh {p_hh} → inflated to 1 → fused to {p0}"
    );
    fuse.process(&baro(0.007, 1.0), &mut out);
    let h1 = match fuse.core {
        Core::Paper(k) => k.x[0],
        _ => unreachable!(),
    };
    let k_h = p0 / (p0 + 1.0);
    // The origin absorbed the integrated h0, so z = 1 + h0 and y = 1.
    assert!(close(h1 - h0, k_h, 1e-9), "{h0} {h1}");
    // No ZUPT, no gate in paper mode.
    let mut ppr = Fuse::new(&FilterConfig {
        mode: FilterMode::Paper,
        ..FilterConfig::default()
    });
    Synth::phone().run(&mut ppr, 1, 20.0, rest, |_, _, _, _, e| {
        assert_eq!(e.flags & (EST_ZUPT | EST_STATIONARY), 0)
    });
    assert_eq!(ppr.counters().zupts, 0);
}

#[test]
fn bad_inputs_never_produce_a_non_finite_estimate() {
    for mode in [FilterMode::Default, FilterMode::Paper] {
        let mut fuse = Fuse::new(&cfg(mode, SensorProfile::Auto));
        let mut out = HeightEstimate::default();
        let bad_a = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300, -1e9];
        let mut t = 0.0;
        for i in 0..20_000u64 {
            t += 0.005;
            let ts = match i % 500 {
                100 => f64::NAN,
                200 => t - 1.0, // backwards
                300 => t,       // repeated below
                _ => t,
            };
            if i % 8 == 0 {
                let b = match i % 64 {
                    0 => FuseInput::Baro(BaroHeight {
                        header: header(t),
                        height_m: f64::NAN,
                        valid: 1,
                        ..BaroHeight::default()
                    }),
                    8 => FuseInput::Baro(BaroHeight {
                        header: header(t),
                        height_m: 5.0,
                        valid: 0,
                        ..BaroHeight::default()
                    }),
                    16 => baro(f64::NAN, 1.0),
                    24 => baro(t, f64::INFINITY),
                    _ => baro(t, 0.0),
                };
                fuse.process(&b, &mut out);
            }
            let a = if i % 7 == 0 {
                bad_a[(i / 7) as usize % 5]
            } else {
                0.01
            };
            let g = if i % 11 == 0 { f64::NAN } else { 0.0 };
            assert!(fuse.process(&vertical(ts, a, g), &mut out));
            if i % 500 == 300 {
                assert!(fuse.process(&vertical(ts, a, g), &mut out));
            }
            for v in [
                out.height_m,
                out.velocity_mps,
                out.height_std_m,
                out.accel_bias_mps2,
            ] {
                assert!(v.is_finite(), "{mode:?} step {i}: {out:?}");
            }
            assert!(out.accel_up_mps2.is_finite());
        }
        let c = fuse.counters();
        assert!(c.accel_invalid > 2000, "{c:?}");
        assert!(c.baro_invalid >= 4 * 312, "{c:?}");
        assert!(c.time_backwards >= 3 * 40, "{c:?}");
        assert!(out.height_m.abs() < 0.5, "{mode:?}: {out:?}");
    }
}

#[test]
fn a_timestamp_gap_inflates_instead_of_integrating() {
    let mut fuse = Fuse::new(&cfg(FilterMode::Default, SensorProfile::Phone));
    let mut out = HeightEstimate::default();
    fuse.process(&baro(0.0, 0.0), &mut out);
    fuse.process(&vertical(0.0, 1.0, 0.0), &mut out);
    fuse.process(&vertical(0.005, 1.0, 0.0), &mut out);
    let std_before = out.height_std_m;
    // 5 s gap while reading 1 m/s²: integrating would give ½·1·25 = 12.5 m.
    fuse.process(&vertical(5.005, 1.0, 0.0), &mut out);
    assert!(out.height_m.abs() < 0.01, "{}", out.height_m);
    assert!(
        out.height_std_m > 5.0 * std_before + 1.0,
        "{}",
        out.height_std_m
    );
    assert_eq!(fuse.counters().time_gaps, 1);
    assert!(is_spd(&core_p6(&fuse)));
}

#[test]
fn baro_noise_is_adapted_from_the_data_in_auto_mode() {
    for (std, q) in [(0.3, 0.0), (0.05, 0.0), (1.0, 0.2), (0.05, 0.2)] {
        let synth = Synth {
            baro_std: std,
            baro_q: q,
            ..Synth::mtig()
        };
        let mut fuse = Fuse::new(&FilterConfig::default());
        synth.run(&mut fuse, 11, 120.0, sway, |_, _, _, _, _| {});
        // Quantisation of a moving height adds uniform noise: σ² + q²/12.
        let expect = std * std + q * q / 12.0;
        let got = fuse.baro_noise_var();
        assert!(
            got > 0.6 * expect && got < 1.4 * expect,
            "σ {std} q {q}: {got} vs {expect}"
        );
    }
}

/// The first barometer heights are fused with the starting guess of the
/// noise (0.5 m in auto mode); a 1 m MTi-G barometer is then trusted 4× too
/// much until the estimate takes over, and the velocity the first samples
/// suggested must not keep the confidence they were wrongly given.
#[test]
fn a_barometer_noisier_than_the_starting_guess_leaves_an_honest_velocity_std() {
    let synth = Synth::mtig();
    let seeds = 400;
    let mut nees = 0.0;
    let mut n = 0;
    for seed in 0..seeds {
        let mut fuse = Fuse::new(&FilterConfig::default());
        let mut taken = false;
        synth.run(&mut fuse, 1000 + seed, 2.0, rest, |f, t, _, v_true, e| {
            // 1.9 s: the estimate has taken over (after 10 residuals, 1.7 s),
            // and the rest is not yet confirmed (that takes a 2 s barometer window)
            if !taken && t >= 1.9 {
                taken = true;
                assert_eq!(e.flags & EST_STATIONARY, 0, "rest already at {t}");
                let err = e.velocity_mps - v_true;
                nees += err * err / f.core.var(V);
                n += 1;
            }
        });
    }
    let nees = nees / n as f64;
    // consistent: E[e²/σ²] = 1 (its standard error over 400 runs is ~0.07);
    // measured 1.16; with the starting guess left alone, 2.67
    assert!(nees > 0.5 && nees < 1.6, "velocity NEES {nees}");
}

#[test]
fn a_quantised_barometer_does_not_collapse_the_adapted_noise() {
    // A 0.2 m-step barometer at rest repeats its value: the first residuals
    // are exact zeros. The starting value must survive them (the first
    // residual used to set it, to 0 here, and the 4σ clip then held it down).
    let mut n = super::noise::BaroNoiseEstimator::new(0.25);
    for i in 0..5 {
        n.push(i as f64 / 7.0, 0.4);
    }
    assert!(n.variance() > 0.15, "{}", n.variance());
    // and it still adapts: a quiet series brings it down over time
    for i in 5..400 {
        n.push(i as f64 / 7.0, 0.4 + 0.01 * ((i % 2) as f64));
    }
    assert!(n.variance() < 0.01, "{}", n.variance());
}

/// Simulated MTi-G lift, seed 5: a −1.4 m barometer spike 0.9 s in, after
/// the adapted noise had collapsed on repeated quantised values, used to
/// throw the height 12.9 m off and leave it 1.3 m off for the rest of the run.
#[test]
fn an_early_barometer_spike_does_not_throw_the_filter_off() {
    use crate::eval::{self, WARMUP_S};
    use crate::sim::{Scenario, SensorKind, SimSpec, Simulator};
    use crate::Estimator;
    use altifuse_pipeline::recording::Record;
    use altifuse_pipeline::Config;

    let records: Vec<Record> = Simulator::new(&SimSpec::new(Scenario::Lift, SensorKind::Mtig, 5))
        .unwrap()
        .collect();
    let truth = eval::truth_of(&records);
    let mut est = Estimator::new(&Config::default());
    let mut e = HeightEstimate::default();
    let (mut t, mut h) = (Vec::new(), Vec::new());
    let mut worst_early_speed = 0.0f64;
    for r in &records {
        if est.push(r, &mut e) {
            t.push(e.header.sensor_time_s);
            h.push(e.height_m);
            if e.header.sensor_time_s < 5.0 {
                worst_early_speed = worst_early_speed.max(e.velocity_mps.abs());
            }
        }
    }
    // the device lies on a table for the first seconds
    assert!(worst_early_speed < 1.0, "{worst_early_speed} m/s at rest");
    let s = eval::score(&truth, &t, &h, WARMUP_S).unwrap();
    // measured 0.062 / 0.264 m (was 3.14 / 12.9 m)
    assert!(s.rms_m < 0.12 && s.max_m < 0.4, "{s:?}");
}

#[test]
fn accel_noise_is_adapted_from_rest_in_auto_mode() {
    let synth = Synth {
        accel_std: 0.05,
        ..Synth::phone()
    };
    let mut fuse = Fuse::new(&FilterConfig::default());
    synth.run(&mut fuse, 2, 60.0, rest, |_, _, _, _, _| {});
    let got = fuse.accel_noise_var().sqrt();
    assert!((got - 0.05).abs() < 0.01, "{got}");
    // A profile does not adapt.
    let mut fixed = Fuse::new(&cfg(FilterMode::Default, SensorProfile::Phone));
    synth.run(&mut fixed, 2, 60.0, rest, |_, _, _, _, _| {});
    assert_eq!(fixed.accel_noise_var(), 0.14 * 0.14);
}

#[test]
fn explicit_config_values_override_the_profile() {
    let mut c = cfg(FilterMode::Default, SensorProfile::Mtig);
    let f = Fuse::new(&c);
    assert!(close(f.baro_noise_var(), 1.0 + 0.04 / 12.0, 1e-12));
    c.baro_noise_m = 0.5;
    c.baro_quantization_m = 0.1;
    c.accel_noise_mps2 = 0.07;
    let f = Fuse::new(&c);
    assert!(close(f.baro_noise_var(), 0.25 + 0.01 / 12.0, 1e-12));
    assert!(close(f.accel_noise_var(), 0.0049, 1e-12));
    // Explicit values are not adapted even with the auto profile.
    c.profile = SensorProfile::Auto;
    let mut f = Fuse::new(&c);
    Synth::phone().run(&mut f, 1, 20.0, rest, |_, _, _, _, _| {});
    assert!(close(f.baro_noise_var(), 0.25 + 0.01 / 12.0, 1e-12));
}

#[test]
fn counters_and_flags_report_fusion() {
    let mut fuse = Fuse::new(&FilterConfig::default());
    let mut fused_flags = 0u64;
    Synth::phone().run(&mut fuse, 4, 10.0, rest, |_, _, _, _, e| {
        fused_flags += (e.flags & EST_BARO_FUSED != 0) as u64;
    });
    let c = fuse.counters();
    assert_eq!(c.imu_samples, 2000);
    assert_eq!(c.baro_fused, 250);
    assert_eq!(fused_flags, 250);
    assert!(c.zupts > 0 && c.stationary_samples > 0);
}

// ---------------------------------------------------------------- the simulator

/// The chain on simulated recordings: the default filter beats the
/// barometer alone (and the paper's filter), and no zero-velocity update
/// fires while the truth moves (elevator rides included).
#[test]
fn on_the_simulator_default_beats_baro_only_and_never_zupts_while_moving() {
    use crate::eval::{self, WARMUP_S};
    use crate::sim::{Scenario, SensorKind, SimSpec, Simulator};
    use crate::Estimator;
    use altifuse_pipeline::recording::Record;
    use altifuse_pipeline::Config;

    // (scenario, sensor, largest default/baro-only RMS ratio allowed); measured
    // on seed 1: lift 0.07 / 0.33, elevator 0.13 / 0.67.
    let cases = [
        (Scenario::Lift, SensorKind::Mtig, 0.2),
        (Scenario::Lift, SensorKind::Phone, 0.5),
        (Scenario::Elevator, SensorKind::Mtig, 0.3),
        (Scenario::Elevator, SensorKind::Phone, 0.85),
    ];
    for (scenario, sensor, max_ratio) in cases {
        let records: Vec<Record> = Simulator::new(&SimSpec::new(scenario, sensor, 1))
            .unwrap()
            .collect();
        let truth = eval::truth_of(&records);
        let run = |mode: FilterMode| {
            let mut cfg = Config::default();
            cfg.filter.mode = mode;
            let mut est = Estimator::new(&cfg);
            let mut e = HeightEstimate::default();
            let (mut t, mut h) = (Vec::new(), Vec::new());
            let mut last_truth = None;
            let mut zupt_while_moving = 0;
            for r in &records {
                if let Record::Truth(s) = r {
                    last_truth = Some(*s);
                }
                if est.push(r, &mut e) {
                    t.push(e.header.sensor_time_s);
                    h.push(e.height_m);
                    if e.flags & EST_ZUPT != 0 {
                        // Truth speed over ±0.1 s around the sample.
                        let ts = e.header.sensor_time_s;
                        let at = |x: f64| {
                            let tt: Vec<f64> = truth.iter().map(|s| s.t_s).collect();
                            let th: Vec<f64> = truth.iter().map(|s| s.height_m).collect();
                            eval::interp(&tt, &th, x).unwrap()
                        };
                        if ((at(ts + 0.1) - at(ts - 0.1)) / 0.2).abs() > 0.5 {
                            zupt_while_moving += 1;
                        }
                    }
                }
            }
            assert!(last_truth.is_some());
            let c = est.fuse.counters();
            (
                eval::score(&truth, &t, &h, WARMUP_S).unwrap(),
                zupt_while_moving,
                c,
            )
        };
        let (bt, bh) = eval::baro_only(
            &records,
            &Config::default().barometer,
            1.0,
            eval::Window::Centred,
        );
        let baro = eval::score(&truth, &bt, &bh, WARMUP_S).unwrap();
        let (default, moving_zupts, c) = run(FilterMode::Default);
        let (paper, _, _) = run(FilterMode::Paper);
        let name = format!("{} {}", scenario.name(), sensor.name());
        assert!(
            default.rms_m <= max_ratio * baro.rms_m,
            "{name}: default {default:?} vs baro-only {baro:?}"
        );
        assert!(
            default.rms_m < paper.rms_m,
            "{name}: default {default:?} paper {paper:?}"
        );
        assert_eq!(moving_zupts, 0, "{name}: ZUPTs while the truth moves");
        assert!(c.zupts > 100, "{name}: {c:?}");
        assert_eq!(c.filter_resets, 0, "{name}: {c:?}");
    }
}

#[test]
fn without_a_barometer_the_height_is_held_not_integrated() {
    // A 0.3 m/s² error on the accelerometer and the barometer stopping after
    // 10 s: integrating blindly would reach ½·0.3·110² ≈ 1.8 km by the end.
    let mut fuse = Fuse::new(&cfg(FilterMode::Default, SensorProfile::Phone));
    let mut out = HeightEstimate::default();
    let mut std_at_stop = 0.0;
    let mut h_at_30 = 0.0;
    for i in 0..(120 * 200) {
        let t = i as f64 * 0.005;
        if i % 8 == 0 && t < 10.0 {
            fuse.process(&baro(t, 0.0), &mut out);
        }
        fuse.process(
            &vertical(t, if t < 10.0 { 0.0 } else { 0.3 }, 0.5),
            &mut out,
        );
        if i == 10 * 200 {
            std_at_stop = out.height_std_m;
        }
        if i == 30 * 200 {
            h_at_30 = out.height_m;
        }
    }
    // integrated for BARO_STALE_S (½·0.3·5² = 3.75 m, 1.5 m/s), then the
    // velocity decays (+1.5 m) and the height stays where it is
    assert!(out.height_m.abs() < 6.0, "{}", out.height_m);
    assert!(
        (out.height_m - h_at_30).abs() < 0.05,
        "{h_at_30} → {}",
        out.height_m
    );
    assert!(out.velocity_mps.abs() < 0.1, "{}", out.velocity_mps);
    // honest: the uncertainty grew while nothing bounded the height
    assert!(
        out.height_std_m > 10.0 * std_at_stop,
        "{} vs {std_at_stop}",
        out.height_std_m
    );
}

/// At rest, weather the reference left in the barometer (a ramp of 4 mm/s,
/// 190 Pa/h, with a reference whose own drift is uncertain by 0.1 m) goes
/// into the weather state, not into the height: the height stays where it
/// was. Without the state the height follows the ramp.
#[test]
fn weather_left_by_the_reference_is_learned_at_rest() {
    let run = |weather_state: bool| {
        let mut fuse = Fuse::new(&FilterConfig {
            weather_state,
            ..cfg(FilterMode::Default, SensorProfile::Phone)
        });
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let nb = Normal::new(0.0, 0.1).unwrap();
        let na = Normal::new(0.0, 0.1).unwrap();
        let mut out = HeightEstimate::default();
        for i in 0..200 * 60 {
            let t = i as f64 * 0.005;
            if i % 8 == 0 {
                let b = FuseInput::Baro(BaroHeight {
                    header: header(t),
                    height_m: 50.0 + 0.004 * t + nb.sample(&mut rng),
                    valid: 1,
                    referenced: 1,
                    reference_drift_std_m: 0.1,
                    ..BaroHeight::default()
                });
                fuse.process(&b, &mut out);
            }
            fuse.process(&vertical(t, na.sample(&mut rng), 0.01), &mut out);
        }
        assert!(out.stationary());
        // at rest since the start, the estimate is held at 0 (the start's
        // rest); what the filter makes of the barometer is its own height
        assert_eq!(out.height_m, 0.0);
        (fuse.filter_height_m(), fuse.weather_residual_m())
    };
    let (h_off, w_off) = run(false);
    let (h_on, w_on) = run(true);
    // the ramp reaches 0.24 m at 60 s
    assert!(
        h_off > 0.12,
        "without the state the height follows: {h_off}"
    );
    assert_eq!(w_off, 0.0);
    assert!(h_on.abs() < 0.06, "with it the height stays: {h_on}");
    assert!(w_on > 0.15, "and the state holds the weather: {w_on}");
}

/// The weather the reference barometer may have left in the barometric
/// height (its filter's drift std) is part of the height's error the filter
/// cannot see: the stated std includes it, unless the weather state holds it
/// or the paper's filter runs.
#[test]
fn the_stated_std_includes_the_weather_the_reference_may_have_left() {
    let run = |mode: FilterMode, weather_state: bool, drift_std: f64, referenced: u32| {
        let mut fuse = Fuse::new(&FilterConfig {
            weather_state,
            ..cfg(mode, SensorProfile::Phone)
        });
        let mut out = HeightEstimate::default();
        for i in 0..200 * 20 {
            let t = i as f64 * 0.005;
            if i % 8 == 0 {
                let b = FuseInput::Baro(BaroHeight {
                    header: header(t),
                    height_m: 50.0,
                    valid: 1,
                    referenced,
                    reference_drift_std_m: drift_std,
                    ..BaroHeight::default()
                });
                fuse.process(&b, &mut out);
            }
            fuse.process(&vertical(t, 0.0, 0.01), &mut out);
        }
        (out.height_std_m, fuse.core.var(H).sqrt())
    };
    let (sd, own) = run(FilterMode::Default, false, 0.3, 1);
    assert!(close(sd, (own * own + 0.09).sqrt(), 1e-12), "{sd} vs {own}");
    assert!(sd > 0.3);
    // without a reference, or a reference that cannot say, nothing is added
    for (drift, referenced) in [(0.3, 0), (f64::NAN, 1), (0.0, 1)] {
        let (sd, own) = run(FilterMode::Default, false, drift, referenced);
        assert_eq!(sd, own, "drift {drift} referenced {referenced}");
    }
    // the weather state holds it; the paper's filter states σ_baro alone
    let (sd, own) = run(FilterMode::Default, true, 0.3, 1);
    assert_eq!(sd, own);
    let (sd, own) = run(FilterMode::Paper, false, 0.3, 1);
    assert_eq!(sd, own);
}

/// The barometer innovations' NIS is 1 on average when the noise model is
/// right, and shows a barometer whose error is not white: a coloured part
/// (as the phones in ../shared/data have) is averaged by the filter as if it
/// were white, and its height std is then far too small.
#[test]
fn the_innovations_show_a_barometer_noise_that_is_not_white() {
    // (the barometer's coloured part, the one the filter models): (std m, τ s)
    let run = |coloured: Option<(f64, f64)>, model: Option<(f64, f64)>| {
        let synth = Synth {
            baro_std: 0.03,
            baro_coloured: coloured,
            ..Synth::phone()
        };
        let mut c = FilterConfig::default();
        if let Some((std, tau)) = model {
            // the coloured part as a state: the Gauss-Markov weather state
            c.weather_state = true;
            c.weather_unreferenced_std_m = std;
            c.weather_tau_s = tau;
        }
        let mut fuse = Fuse::new(&c);
        let mut err = Vec::new();
        synth.run(&mut fuse, 5, 600.0, sway, |_, t, h, _, e| {
            if t > 30.0 {
                err.push((e.height_m - h, e.height_std_m));
            }
        });
        // height is relative to the start: remove the mean offset
        let n = err.len() as f64;
        let m = err.iter().map(|x| x.0).sum::<f64>() / n;
        let nees = err
            .iter()
            .map(|x| (x.0 - m).powi(2) / (x.1 * x.1))
            .sum::<f64>()
            / n;
        let rms = (err.iter().map(|x| (x.0 - m).powi(2)).sum::<f64>() / n).sqrt();
        let c = fuse.consistency();
        assert_eq!(c.samples(), fuse.counters().baro_fused);
        (c.mean_nis().unwrap(), nees, rms)
    };
    let (nis, nees, white_rms) = run(None, None);
    assert!(nis > 0.9 && nis < 1.1, "white: NIS {nis}");
    assert!(nees > 0.5 && nees < 2.0, "white: height NEES {nees}");
    for coloured in [(0.1, 2.0), (0.1, 10.0)] {
        let (nis, nees, rms) = run(Some(coloured), None);
        assert!(nis > 1.6, "{coloured:?}: NIS {nis}");
        // what the NIS does not show: the height error is many times its std
        assert!(nees > 20.0, "{coloured:?}: height NEES {nees}");
        let (nis, nees, modelled_rms) = run(Some(coloured), Some(coloured));
        assert!(nis > 0.8 && nis < 1.25, "{coloured:?} modelled: NIS {nis}");
        assert!(
            nees > 0.5 && nees < 2.0,
            "{coloured:?} modelled: height NEES {nees}"
        );
        assert!(modelled_rms < rms, "{coloured:?}: {modelled_rms} vs {rms}");
    }
    // the model where the barometer is white: a worse height, its std overstated
    let (_, nees, rms) = run(None, Some((0.1, 2.0)));
    assert!(rms > 1.5 * white_rms, "{rms} vs {white_rms}");
    assert!(nees < 0.1, "height NEES {nees}");
}

#[test]
fn a_filter_started_from_another_continues_its_height_on_its_origin() {
    let c = cfg(FilterMode::Default, SensorProfile::Phone);
    let mut f = Fuse::new(&c);
    let mut out = HeightEstimate::default();
    // another filter says 2.5 m, rising at 0.1 m/s
    assert!(f.start_from(2.5, 0.1, false));
    f.process(&vertical(0.0, 0.0, 0.0), &mut out);
    assert_eq!(out.height_m, 2.5);
    // the barometer's own height here is 40 m: its origin goes where 2.5 m is
    f.process(&baro(0.0, 40.0), &mut out);
    for i in 1..200 {
        let t = i as f64 * 0.005;
        f.process(&vertical(t, 0.0, 0.0), &mut out);
        if i % 8 == 0 {
            f.process(&baro(t, 40.0 + 0.1 * t), &mut out);
        }
    }
    assert!((out.height_m - (2.5 + 0.1)).abs() < 0.1, "{}", out.height_m);
    // once a barometer sample is in, the origin is fixed
    assert!(!f.start_from(0.0, 0.0, false));
    assert!(!Fuse::new(&c).start_from(f64::NAN, 0.0, false));
    // started from a filter at rest, and nothing moves: held at its height
    let mut f = Fuse::new(&c);
    assert!(f.start_from(2.5, 0.0, true));
    for i in 0..400 {
        let t = i as f64 * 0.005;
        f.process(&vertical(t, 0.0, 0.0), &mut out);
        if i % 8 == 0 {
            f.process(
                &baro(t, 40.0 + if i % 16 == 0 { 0.1 } else { -0.1 }),
                &mut out,
            );
        }
    }
    assert_eq!(out.height_m, 2.5);
}

/// After the IMU stream ends the filter's state stays at its last sample:
/// barometer heights past it used to be fused there all the same, each one
/// disagreeing with a height no longer predicted (mean NIS 99 on a stairs
/// recording whose IMU stopped at 40 s). They are counted, not fused; so
/// are the heights of a recording with no IMU at all, past the first 0.5 s.
#[test]
fn barometer_heights_past_the_imu_stream_are_not_fused() {
    for mode in [FilterMode::Default, FilterMode::Paper] {
        let mut fuse = Fuse::new(&cfg(mode, SensorProfile::Auto));
        let mut out = HeightEstimate::default();
        // 10 s at rest with a 25 Hz barometer (0.1 m noise), then 10 s of
        // barometer alone climbing 3 m
        let mut lcg = 12345u64;
        for i in 0..4000u64 {
            let t = i as f64 * 0.005;
            if i % 8 == 0 {
                lcg = lcg
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let noise = ((lcg >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.35;
                let h = if t < 10.0 { 0.0 } else { 0.3 * (t - 10.0) };
                fuse.process(&baro(t, h + noise), &mut out);
            }
            if t < 10.0 {
                assert!(fuse.process(&vertical(t, 0.0, 0.0), &mut out));
            }
        }
        let c = fuse.counters();
        // the heights within 0.5 s of the last IMU sample are still fused
        assert_eq!(c.baro_fused + c.baro_rejected, 250 + 13, "{mode:?} {c:?}");
        assert_eq!(c.baro_without_imu, 250 - 13, "{mode:?} {c:?}");
        // (the paper filter keeps no NIS)
        if let Some(nis) = fuse.consistency().mean_nis() {
            assert!(nis < 3.0, "{mode:?}: mean NIS {nis}");
        }

        let mut alone = Fuse::new(&cfg(mode, SensorProfile::Auto));
        for i in 0..100 {
            alone.process(&baro(i as f64 * 0.04, 0.0), &mut out);
        }
        // none fused: there is no IMU to fuse them with (the first 0.5 s of
        // them used to be)
        let c = alone.counters();
        assert_eq!((c.baro_fused, c.baro_without_imu), (0, 100), "{mode:?}");
    }
}

/// A barometer that starts 30 s before the IMU, the wearer climbing 3.4 m in
/// that time: the height starts from the newest barometer sample when the
/// IMU begins (it jumped 3.4 m at 9 m/s towards where the wearer had gone,
/// from an origin 30 s old), and the earlier samples are counted as not fused.
#[test]
fn a_barometer_ahead_of_the_imu_starts_the_height_where_the_imu_begins() {
    for mode in [FilterMode::Default, FilterMode::Paper] {
        let mut fuse = Fuse::new(&cfg(mode, SensorProfile::Phone));
        let mut out = HeightEstimate::default();
        let h = |t: f64| (t / 30.0).min(1.0) * 3.4;
        let (mut first, mut max_jump, mut max_v) = (None, 0.0f64, 0.0f64);
        let mut n_baro = 0u64;
        for i in 0..(40 * 200) {
            let t = i as f64 * 0.005;
            if i % 8 == 0 {
                fuse.process(&baro(t, h(t)), &mut out);
                n_baro += 1;
            }
            if t >= 30.0 {
                assert!(fuse.process(&vertical(t, 0.0, 0.0), &mut out));
                let prev = *first.get_or_insert(out.height_m);
                max_jump = max_jump.max((out.height_m - prev).abs());
                max_v = max_v.max(out.velocity_mps.abs());
            }
        }
        assert!(
            max_jump < 0.1,
            "{mode:?}: height moved {max_jump} m at rest"
        );
        assert!(max_v < 0.1, "{mode:?}: velocity {max_v} m/s at rest");
        let c = fuse.counters();
        // 0–29.96 s of a 25 Hz barometer: 750 samples before the IMU; the
        // one at 30 s comes just before the first IMU sample and is fused
        assert_eq!(c.baro_without_imu, 750, "{mode:?} {c:?}");
        assert_eq!(c.baro_fused + c.baro_rejected, n_baro - 750, "{mode:?}");
    }
}
