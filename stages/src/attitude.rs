//! Attitude from gyro + accelerometer (Mahony-type complementary filter),
//! for recordings without an AHRS quaternion.
//!
//! Only the tilt matters for the vertical (eq. 1 uses the vertical alone,
//! heading errors have no effect), so there is no magnetometer: the yaw is
//! whatever the gyro integrates to. The accelerometer pulls the estimated
//! vertical towards the measured specific force; that pull fades out as
//! | |y| − g | grows, because then the person is accelerating and y is not
//! gravity. An integral term learns the gyro bias (only its horizontal
//! components are observable, which are the ones that tilt the vertical).

use altifuse_pipeline::config::OrientationConfig;
use nalgebra::{UnitQuaternion, Vector3};

/// Cap on the learned gyro bias, rad/s: stops integral wind-up while the
/// accelerometer lies (long accelerations) from growing without bound.
const MAX_GYRO_BIAS_RPS: f64 = 0.2;
/// IMU steps longer than this (rates below 50 Hz) strengthen the
/// accelerometer correction in proportion, up to [`MAX_LOW_RATE_BOOST`]×:
/// a gyro sampled at 10 Hz cannot follow a phone swinging in a pocket
/// (measured on the CoreMotion logs: tilt errors of 10–20° otherwise).
const LOW_RATE_STEP_S: f64 = 0.02;
const MAX_LOW_RATE_BOOST: f64 = 3.0;
/// Below this |y| (free fall, a dead sensor) the accelerometer says nothing
/// about the vertical: no initialisation and no correction from it.
const MIN_FORCE_FRACTION_OF_G: f64 = 0.3;

/// Mahony filter state. `update` allocates nothing.
#[derive(Debug, Clone)]
pub struct AttitudeFilter {
    /// Sensor frame → local level frame (z up).
    q: UnitQuaternion<f64>,
    /// Integral term: minus the learned gyro bias, rad/s.
    bias_correction: Vector3<f64>,
    /// The previous gyro sample: the rate over a step is the mean of its two ends.
    last_gyro: Vector3<f64>,
    last_t: f64,
    initialised: bool,
    kp: f64,
    ki: f64,
    max_gap_s: f64,
    accel_tolerance: f64,
    gravity: f64,
    resets: u64,
    rejected: u64,
}

impl AttitudeFilter {
    /// `gravity_mps2` is the local g the accelerometer is compared with.
    pub fn new(cfg: &OrientationConfig, gravity_mps2: f64) -> Self {
        Self {
            q: UnitQuaternion::identity(),
            bias_correction: Vector3::zeros(),
            last_gyro: Vector3::zeros(),
            last_t: f64::NAN,
            initialised: false,
            kp: cfg.kp,
            ki: cfg.ki,
            max_gap_s: cfg.max_gap_s,
            accel_tolerance: cfg.accel_tolerance_mps2,
            gravity: gravity_mps2,
            resets: 0,
            rejected: 0,
        }
    }

    /// Whether an attitude exists yet (a usable accelerometer sample was seen).
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    /// Sensor → level quaternion (yaw arbitrary).
    pub fn quaternion(&self) -> UnitQuaternion<f64> {
        self.q
    }

    /// The vertical (up) expressed in the sensor frame: the `z` of eq. 1.
    pub fn up_in_sensor(&self) -> Vector3<f64> {
        self.q.inverse_transform_vector(&Vector3::z())
    }

    /// The learned gyro bias, rad/s (sensor frame).
    pub fn gyro_bias_rps(&self) -> Vector3<f64> {
        -self.bias_correction
    }

    /// Re-initialisations after gaps (the first initialisation not counted).
    pub fn resets(&self) -> u64 {
        self.resets
    }

    /// Samples not used because they were not finite.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Takes the attitude `q` (sensor → level) of a trusted AHRS at `t_s`
    /// instead of integrating: while every sample carries one, the filter's
    /// own estimate is never used, and following costs a copy where `update`
    /// costs a sin/cos and a quaternion product per sample. When the AHRS
    /// stops, `update` goes on from its last attitude (a better start than the
    /// filter's own estimate). The learned gyro bias is kept as it is. A
    /// sample with a non-finite time or gyro is not used (counted as rejected).
    #[inline]
    pub fn follow(&mut self, t_s: f64, q: &UnitQuaternion<f64>, gyro: &Vector3<f64>) {
        if !(t_s.is_finite() && gyro.iter().all(|v| v.is_finite())) {
            self.rejected += 1;
            return;
        }
        self.q = *q;
        self.last_t = t_s;
        self.last_gyro = *gyro;
        self.initialised = true;
    }

    /// Feeds one sample: time (s), calibrated specific force (m/s²) and
    /// gyro (rad/s), sensor frame. Returns `false` when the sample was not
    /// used (non-finite, or before any usable accelerometer sample); the
    /// attitude is then held.
    pub fn update(&mut self, t_s: f64, accel: &Vector3<f64>, gyro: &Vector3<f64>) -> bool {
        let finite = t_s.is_finite()
            && accel.iter().all(|v| v.is_finite())
            && gyro.iter().all(|v| v.is_finite());
        if !finite {
            self.rejected += 1;
            return false;
        }
        let norm = accel.norm();
        let usable_force = norm > MIN_FORCE_FRACTION_OF_G * self.gravity;
        if !self.initialised {
            if !usable_force {
                return false;
            }
            self.q = level_from_force(accel, norm);
            self.last_t = t_s;
            self.last_gyro = *gyro;
            self.initialised = true;
            return true;
        }
        let dt = t_s - self.last_t;
        if dt > self.max_gap_s {
            // The gyro cannot be integrated across the gap: start again from
            // gravity. The gyro bias is a property of the sensor: keep it.
            self.last_t = t_s;
            self.last_gyro = *gyro;
            if usable_force {
                self.q = level_from_force(accel, norm);
                self.resets += 1;
            }
            return true;
        }
        if dt <= 0.0 {
            // A repeated or backwards timestamp: nothing to integrate.
            return true;
        }
        self.last_t = t_s;
        // Trapezoidal rule: matters at low IMU rates (10 Hz phones).
        let mut omega = (gyro + self.last_gyro) * 0.5 + self.bias_correction;
        self.last_gyro = *gyro;
        if usable_force {
            let boost = (dt / LOW_RATE_STEP_S).clamp(1.0, MAX_LOW_RATE_BOOST);
            let tolerance = self.accel_tolerance * boost;
            let weight = (1.0 - (norm - self.gravity).abs() / tolerance).max(0.0);
            if weight > 0.0 {
                // The error is measured × estimated vertical: rotating the
                // estimate by kp·e moves it towards the measurement.
                let error = (accel / norm).cross(&self.up_in_sensor()) * weight;
                omega += error * (self.kp * boost);
                self.bias_correction += error * (self.ki * dt);
                let b = self.bias_correction.norm();
                if b > MAX_GYRO_BIAS_RPS {
                    self.bias_correction *= MAX_GYRO_BIAS_RPS / b;
                }
            }
        }
        // Body rates: the increment multiplies on the right (sensor frame).
        self.q *= UnitQuaternion::from_scaled_axis(omega * dt);
        self.q.renormalize_fast();
        true
    }
}

/// The level attitude (zero yaw by convention) whose vertical is along `force`.
fn level_from_force(force: &Vector3<f64>, norm: f64) -> UnitQuaternion<f64> {
    let up = force / norm;
    // rotation_between fails only for exactly opposite vectors (upside down).
    UnitQuaternion::rotation_between(&up, &Vector3::z()).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

/// Angle between the sensor z axis and the vertical, degrees.
pub fn tilt_deg(up_in_sensor: &Vector3<f64>) -> f64 {
    let n = up_in_sensor.norm();
    if n > 0.0 {
        (up_in_sensor.z / n).clamp(-1.0, 1.0).acos().to_degrees()
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const G: f64 = 9.81;

    fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
        (a.dot(b) / (a.norm() * b.norm()))
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees()
    }

    /// True attitude of a sensor rotating about its own centre (no linear
    /// acceleration): roll and pitch oscillate, yaw turns steadily.
    fn truth(t: f64) -> UnitQuaternion<f64> {
        let roll = 0.5 * (2.0 * std::f64::consts::PI * 0.4 * t).sin();
        let pitch = 0.35 * (2.0 * std::f64::consts::PI * 0.23 * t + 1.0).sin() + 0.1;
        let yaw = 0.3 * t;
        UnitQuaternion::from_euler_angles(roll, pitch, yaw)
    }

    /// Consistent gyro + accelerometer for `truth`: the gyro at sample k is
    /// the constant body rate that carries q(t_{k−1}) to q(t_k).
    fn synth(t_prev: f64, t: f64, gyro_bias: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let q0 = truth(t_prev);
        let q1 = truth(t);
        let gyro = (q0.inverse() * q1).scaled_axis() / (t - t_prev) + gyro_bias;
        let accel = q1.inverse_transform_vector(&Vector3::new(0.0, 0.0, G));
        (accel, gyro)
    }

    #[test]
    fn initialises_from_gravity_and_converges_to_a_fixed_tilt() {
        let cfg = OrientationConfig::default();
        let mut f = AttitudeFilter::new(&cfg, G);
        // 30° roll, 20° pitch, at rest; noisy accelerometer, biased gyro.
        let q = UnitQuaternion::from_euler_angles(30f64.to_radians(), 20f64.to_radians(), 0.0);
        let up = q.inverse_transform_vector(&Vector3::z());
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let an = Normal::new(0.0, 0.05).unwrap();
        let gn = Normal::new(0.0, 0.003).unwrap();
        let bias = Vector3::new(0.01, -0.008, 0.004);
        for k in 0..(60 * 200) {
            let t = k as f64 * 0.005;
            let a = up * G + Vector3::from_fn(|_, _| an.sample(&mut rng));
            let w = bias + Vector3::from_fn(|_, _| gn.sample(&mut rng));
            assert!(f.update(t, &a, &w));
            if k == 0 {
                assert!(angle_deg(&f.up_in_sensor(), &up) < 1.0);
            }
        }
        let err = angle_deg(&f.up_in_sensor(), &up);
        assert!(err < 0.2, "tilt error {err}°");
        assert!((tilt_deg(&f.up_in_sensor()) - tilt_deg(&up)).abs() < 0.2);
        // The horizontal part of the gyro bias is learned (the part along
        // the vertical is unobservable without a heading reference).
        let learned = f.gyro_bias_rps();
        let horiz = |v: Vector3<f64>| v - up * up.dot(&v);
        assert!(
            (horiz(learned) - horiz(bias)).norm() < 0.004,
            "learned {learned:?}, true {bias:?}"
        );
    }

    #[test]
    fn tracks_a_rotation_with_jittery_timestamps_and_survives_a_gap() {
        let cfg = OrientationConfig::default();
        let mut f = AttitudeFilter::new(&cfg, G);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let jitter = Normal::new(0.0f64, 0.0008).unwrap();
        let an = Normal::new(0.0, 0.03).unwrap();
        let bias = Vector3::new(0.006, 0.004, -0.005);
        let mut t_prev = 0.0;
        let (a0, _) = synth(-0.005, 0.0, &bias);
        f.update(0.0, &a0, &Vector3::zeros());
        let mut worst_after_settle: f64 = 0.0;
        let mut worst_just_after_gap: f64 = 0.0;
        let mut k = 0u64;
        while t_prev < 120.0 {
            k += 1;
            let mut t = t_prev + 0.005 + jitter.sample(&mut rng).clamp(-0.002, 0.002);
            if k == 12_000 {
                t += 3.0; // a 3 s gap in the IMU stream, mid-rotation
            }
            let (mut a, w) = synth(t_prev, t, &bias);
            a += Vector3::from_fn(|_, _| an.sample(&mut rng));
            f.update(t, &a, &w);
            let err = angle_deg(
                &f.up_in_sensor(),
                &truth(t).inverse_transform_vector(&Vector3::z()),
            );
            assert!(err.is_finite());
            if t > 20.0 {
                worst_after_settle = worst_after_settle.max(err);
            }
            if k > 12_000 && k < 12_400 {
                worst_just_after_gap = worst_just_after_gap.max(err);
            }
            t_prev = t;
        }
        assert_eq!(f.resets(), 1);
        assert!(
            worst_after_settle < 1.0,
            "worst tilt error {worst_after_settle}°"
        );
        assert!(
            worst_just_after_gap < 1.0,
            "worst tilt error in the 2 s after the gap {worst_just_after_gap}°"
        );
    }

    #[test]
    fn non_finite_samples_hold_the_attitude() {
        let mut f = AttitudeFilter::new(&OrientationConfig::default(), G);
        let a = Vector3::new(0.0, 3.0, 9.0);
        for k in 0..400 {
            f.update(k as f64 * 0.005, &a, &Vector3::zeros());
        }
        let before = f.quaternion();
        let nan = Vector3::new(f64::NAN, 0.0, 9.8);
        assert!(!f.update(2.0, &nan, &Vector3::zeros()));
        assert!(!f.update(2.005, &a, &Vector3::new(0.0, f64::INFINITY, 0.0)));
        assert!(!f.update(f64::NAN, &a, &Vector3::zeros()));
        assert_eq!(f.quaternion(), before);
        assert_eq!(f.rejected(), 3);
        assert!(f.update(2.01, &a, &Vector3::zeros()));
        assert!(f.quaternion().coords.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn upside_down_start_is_handled() {
        let mut f = AttitudeFilter::new(&OrientationConfig::default(), G);
        f.update(0.0, &Vector3::new(0.0, 0.0, -G), &Vector3::zeros());
        assert!(angle_deg(&f.up_in_sensor(), &-Vector3::z()) < 1e-9);
    }
}
