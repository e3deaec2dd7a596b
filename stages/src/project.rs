//! Orientation projection (paper eq. 1): vertical net acceleration.
//!
//! The accelerometer is calibrated first (eq. 2 inverted), then projected on
//! the vertical `z` expressed in the sensor frame: a = z·y − g. `z` comes
//! from the AHRS quaternion when the sample has one, otherwise (or with
//! `orientation.always_estimate`) from the gyro + accelerometer attitude
//! filter ([`crate::attitude`]). While the AHRS quaternion is used the filter
//! follows it instead of integrating (its own estimate would not be used, and
//! integrating costs a sin/cos per sample), so that it goes on from the AHRS
//! attitude if an AHRS stream drops out.
//!
//! Exactly one output per IMU sample, always finite: the fuse stage's merge
//! counts IMU samples. A sample with a non-finite accelerometer repeats the
//! previous output (counted in [`Project::invalid_samples`]).

use altifuse_pipeline::config::{CalibrationConfig, OrientationConfig};
use altifuse_pipeline::wire::{ImuSample, VerticalAccel};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::attitude::{tilt_deg, AttitudeFilter};
use crate::Stage;

/// An AHRS quaternion whose norm is outside this range is not trusted.
const QUATERNION_NORM_RANGE: (f64, f64) = (0.9, 1.1);

/// Projects the calibrated accelerometer onto the vertical.
#[derive(Debug, Clone)]
pub struct Project {
    bias: Vector3<f64>,
    inv_gain: Vector3<f64>,
    gravity: f64,
    always_estimate: bool,
    attitude: AttitudeFilter,
    last: VerticalAccel,
    invalid: u64,
}

impl Project {
    pub fn new(cal: &CalibrationConfig, ori: &OrientationConfig) -> Self {
        Self {
            bias: Vector3::from(cal.accel_bias_mps2),
            inv_gain: Vector3::from(cal.accel_gain).map(|g| 1.0 / g),
            gravity: cal.gravity_mps2,
            always_estimate: ori.always_estimate,
            attitude: AttitudeFilter::new(ori, cal.gravity_mps2),
            last: VerticalAccel::default(),
            invalid: 0,
        }
    }

    /// The attitude filter (for diagnostics: learned gyro bias, resets).
    pub fn attitude(&self) -> &AttitudeFilter {
        &self.attitude
    }

    /// IMU samples whose accelerometer was not finite (output repeated).
    pub fn invalid_samples(&self) -> u64 {
        self.invalid
    }

    /// eq. 2 inverted: a_s − g_s = K⁻¹ (y − b).
    fn calibrated(&self, raw: &[f64; 3]) -> Vector3<f64> {
        (Vector3::from(*raw) - self.bias).component_mul(&self.inv_gain)
    }
}

/// The AHRS attitude (sensor → level), if the sample carries a usable quaternion.
#[inline]
fn ahrs_attitude(s: &ImuSample) -> Option<UnitQuaternion<f64>> {
    if s.has_orientation == 0 {
        return None;
    }
    let [w, x, y, z] = s.orientation_wxyz;
    let q = Quaternion::new(w, x, y, z);
    let n = q.norm();
    if !(n.is_finite() && n >= QUATERNION_NORM_RANGE.0 && n <= QUATERNION_NORM_RANGE.1) {
        return None;
    }
    Some(UnitQuaternion::new_normalize(q))
}

impl Stage for Project {
    type Input = ImuSample;
    type Output = VerticalAccel;

    fn process(&mut self, s: &ImuSample, out: &mut VerticalAccel) -> bool {
        let y = self.calibrated(&s.accel_mps2);
        let gyro = Vector3::from(s.gyro_rps);
        let ahrs = if self.always_estimate {
            None
        } else {
            ahrs_attitude(s)
        };
        match &ahrs {
            Some(q) => self.attitude.follow(s.header.sensor_time_s, q, &gyro),
            None => {
                self.attitude.update(s.header.sensor_time_s, &y, &gyro);
            }
        }

        if !y.iter().all(|v| v.is_finite()) {
            self.invalid += 1;
            *out = VerticalAccel {
                header: s.header,
                ..self.last
            };
            return true;
        }
        let (up, estimated) = match ahrs {
            Some(q) => (q.inverse_transform_vector(&Vector3::z()), false),
            None => (self.attitude.up_in_sensor(), true),
        };
        let gyro_norm = gyro.norm();
        self.last = VerticalAccel {
            header: s.header,
            accel_up_mps2: up.dot(&y) - self.gravity, // eq. 1
            specific_force_norm_mps2: y.norm(),
            gyro_norm_rps: if gyro_norm.is_finite() {
                gyro_norm
            } else {
                self.last.gyro_norm_rps
            },
            tilt_deg: tilt_deg(&up),
            up_in_sensor: [up.x, up.y, up.z],
            attitude_estimated: estimated as u32,
            _reserved: 0,
        };
        *out = self.last;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.81;

    fn sample(t: f64, accel: [f64; 3], q: Option<[f64; 4]>) -> ImuSample {
        let mut s = ImuSample {
            accel_mps2: accel,
            ..Default::default()
        };
        s.header.sensor_time_s = t;
        if let Some(q) = q {
            s.orientation_wxyz = q;
            s.has_orientation = 1;
        }
        s
    }

    fn project(cal: &CalibrationConfig, s: &ImuSample) -> VerticalAccel {
        let mut p = Project::new(cal, &OrientationConfig::default());
        let mut out = VerticalAccel::default();
        assert!(p.process(s, &mut out));
        out
    }

    /// Rotation matrix of a unit quaternion [w, x, y, z], written out by
    /// hand (sensor → level), so the test does not trust nalgebra's.
    fn rot(q: [f64; 4]) -> [[f64; 3]; 3] {
        let [w, x, y, z] = q;
        [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ]
    }

    #[test]
    fn identity_attitude() {
        let out = project(
            &CalibrationConfig::default(),
            &sample(0.0, [0.3, -0.2, G + 1.25], Some([1.0, 0.0, 0.0, 0.0])),
        );
        assert!((out.accel_up_mps2 - 1.25).abs() < 1e-12);
        assert!(out.tilt_deg.abs() < 1e-9);
        assert_eq!(out.attitude_estimated, 0);
    }

    #[test]
    fn ninety_degree_roll() {
        // q = rotation of +90° about x: the sensor's y axis points up.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let out = project(
            &CalibrationConfig::default(),
            &sample(0.0, [0.4, G - 0.5, 0.7], Some([h, h, 0.0, 0.0])),
        );
        assert!((out.accel_up_mps2 + 0.5).abs() < 1e-12, "{out:?}");
        assert!((out.tilt_deg - 90.0).abs() < 1e-9);
    }

    #[test]
    fn forty_five_degree_pitch() {
        // +45° about y: up in the sensor frame is (−sin 45°, 0, cos 45°).
        let (s45, c45) = (45f64.to_radians().sin(), 45f64.to_radians().cos());
        let q = [
            (22.5f64).to_radians().cos(),
            0.0,
            (22.5f64).to_radians().sin(),
            0.0,
        ];
        let f = G + 0.2;
        // A horizontal component (along the sensor's y, horizontal here) must not leak in.
        let out = project(
            &CalibrationConfig::default(),
            &sample(0.0, [-s45 * f, 3.0, c45 * f], Some(q)),
        );
        assert!((out.accel_up_mps2 - 0.2).abs() < 1e-12, "{out:?}");
        assert!((out.tilt_deg - 45.0).abs() < 1e-9);
    }

    #[test]
    fn random_quaternion_against_a_hand_rotated_vector() {
        let n = (0.8f64 * 0.8 + 0.2 * 0.2 + 0.3 * 0.3 + 0.4 * 0.4).sqrt();
        let q = [0.8 / n, 0.2 / n, -0.3 / n, 0.4 / n];
        let r = rot(q);
        // Net acceleration in the level frame, and the specific force it gives.
        let a_world = [0.3, -0.2, 1.5];
        let f_world = [a_world[0], a_world[1], a_world[2] + G];
        // Sensor frame = Rᵀ · level frame.
        let y: [f64; 3] =
            std::array::from_fn(|i| (0..3).map(|j| r[j][i] * f_world[j]).sum::<f64>());
        let out = project(&CalibrationConfig::default(), &sample(0.0, y, Some(q)));
        assert!((out.accel_up_mps2 - 1.5).abs() < 1e-12, "{out:?}");
        // An unnormalised but plausible quaternion is normalised, not rejected.
        let q_scaled = q.map(|v| v * 1.05);
        let out2 = project(
            &CalibrationConfig::default(),
            &sample(0.0, y, Some(q_scaled)),
        );
        assert!((out2.accel_up_mps2 - 1.5).abs() < 1e-12);
        assert_eq!(out2.attitude_estimated, 0);
    }

    #[test]
    fn calibration_is_applied() {
        // True specific force on a flat sensor at rest, with +0.3 m/s² up.
        let truth = [0.0, 0.0, 9.79 + 0.3];
        let cal = CalibrationConfig {
            accel_bias_mps2: [0.05, -0.1, 0.2],
            accel_gain: [1.02, 0.97, 1.01],
            gravity_mps2: 9.79,
        };
        // eq. 2: y = K·f + b
        let raw: [f64; 3] =
            std::array::from_fn(|i| cal.accel_gain[i] * truth[i] + cal.accel_bias_mps2[i]);
        let out = project(&cal, &sample(0.0, raw, Some([1.0, 0.0, 0.0, 0.0])));
        assert!((out.accel_up_mps2 - 0.3).abs() < 1e-12, "{out:?}");
        assert!((out.specific_force_norm_mps2 - (9.79 + 0.3)).abs() < 1e-12);
        // Uncalibrated, the same raw sample is wrong by the bias and gain.
        let wrong = project(
            &CalibrationConfig::default(),
            &sample(0.0, raw, Some([1.0, 0.0, 0.0, 0.0])),
        );
        assert!((wrong.accel_up_mps2 - 0.3).abs() > 0.2);
    }

    #[test]
    fn without_quaternion_the_filter_gives_the_vertical() {
        let mut p = Project::new(&CalibrationConfig::default(), &OrientationConfig::default());
        let q = UnitQuaternion::from_euler_angles(0.4, -0.25, 1.0);
        let up = q.inverse_transform_vector(&Vector3::z());
        let mut out = VerticalAccel::default();
        for k in 0..2000 {
            let y = up * G;
            assert!(p.process(&sample(k as f64 * 0.005, y.into(), None), &mut out));
        }
        assert_eq!(out.attitude_estimated, 1);
        assert!(out.accel_up_mps2.abs() < 1e-6, "{out:?}");
        let tilt = tilt_deg(&up);
        assert!((out.tilt_deg - tilt).abs() < 0.01);
        // A short upward push along the true vertical shows up in full.
        let y = up * (G + 0.5);
        p.process(&sample(10.0, y.into(), None), &mut out);
        assert!((out.accel_up_mps2 - 0.5).abs() < 1e-3, "{out:?}");
    }

    /// A chest-worn phone while walking, no quaternion: sway and bob at the
    /// step frequency, the trunk rocking, a biased noisy gyro. The vertical
    /// from the filter must give the true vertical acceleration.
    #[test]
    fn walking_without_quaternion_gives_the_vertical_acceleration() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        use std::f64::consts::TAU;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let an = Normal::new(0.0, 0.03).unwrap();
        let gn = Normal::new(0.0, 0.002).unwrap();
        let gyro_bias = Vector3::new(0.005, -0.004, 0.003);
        let attitude = |t: f64| {
            UnitQuaternion::from_euler_angles(
                0.15 * (TAU * 1.0 * t).sin(),
                0.2 + 0.1 * (TAU * 2.0 * t + 0.5).sin(),
                0.2 * t,
            )
        };
        let accel_world = |t: f64| {
            Vector3::new(
                1.0 * (TAU * 1.0 * t).sin(),
                0.5 * (TAU * 1.0 * t).cos(),
                1.5 * (TAU * 2.0 * t).sin(),
            )
        };
        let mut p = Project::new(&CalibrationConfig::default(), &OrientationConfig::default());
        let mut out = VerticalAccel::default();
        let dt = 0.005;
        let (mut sum, mut sq, mut n) = (0.0, 0.0, 0.0);
        for k in 0..(120 * 200) {
            let t = k as f64 * dt;
            let q = attitude(t);
            let f = accel_world(t) + Vector3::new(0.0, 0.0, G);
            let y = q.inverse_transform_vector(&f) + Vector3::from_fn(|_, _| an.sample(&mut rng));
            let w = (attitude(t - dt).inverse() * q).scaled_axis() / dt
                + gyro_bias
                + Vector3::from_fn(|_, _| gn.sample(&mut rng));
            let mut s = sample(t, y.into(), None);
            s.gyro_rps = w.into();
            p.process(&s, &mut out);
            if t > 30.0 {
                let e = out.accel_up_mps2 - accel_world(t).z;
                sum += e;
                sq += e * e;
                n += 1.0;
            }
        }
        let (mean, rms) = (sum / n, (sq / n).sqrt());
        // A mean error integrates into height drift (the fuse's bias state
        // absorbs what is left); the noise alone is 0.03 m/s².
        assert!(mean.abs() < 0.003, "mean vertical error {mean} m/s²");
        assert!(rms < 0.04, "rms vertical error {rms} m/s²");
    }

    #[test]
    fn always_estimate_and_bad_quaternions_use_the_filter() {
        let ori = OrientationConfig {
            always_estimate: true,
            ..Default::default()
        };
        let mut p = Project::new(&CalibrationConfig::default(), &ori);
        let mut out = VerticalAccel::default();
        // The quaternion claims 90° roll, the accelerometer says flat: the filter wins.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        p.process(
            &sample(0.0, [0.0, 0.0, G], Some([h, h, 0.0, 0.0])),
            &mut out,
        );
        assert_eq!(out.attitude_estimated, 1);
        assert!(out.accel_up_mps2.abs() < 1e-9);

        let mut p = Project::new(&CalibrationConfig::default(), &OrientationConfig::default());
        p.process(
            &sample(0.0, [0.0, 0.0, G], Some([f64::NAN, 0.0, 0.0, 0.0])),
            &mut out,
        );
        assert_eq!(out.attitude_estimated, 1);
        assert!(out.accel_up_mps2.abs() < 1e-9);
        p.process(&sample(0.005, [0.0, 0.0, G], Some([0.0; 4])), &mut out);
        assert_eq!(out.attitude_estimated, 1);
    }

    #[test]
    fn the_filter_follows_the_ahrs_and_takes_over_where_it_stops() {
        // 30° roll, 20° pitch, turning about the vertical, with a gyro that
        // says so; the accelerometer reads gravity plus a little noise.
        let mut p = Project::new(&CalibrationConfig::default(), &OrientationConfig::default());
        let mut out = VerticalAccel::default();
        let attitude = |t: f64| {
            UnitQuaternion::from_euler_angles(30f64.to_radians(), 20f64.to_radians(), 0.0)
                * UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2 * t)
        };
        // the body rate of that turn: about the sensor's own z axis
        let rate = Vector3::new(0.0, 0.0, 0.2);
        let sample_at = |k: u32, with_q: bool| {
            let t = f64::from(k) * 0.005;
            let q = attitude(t);
            let y = q.inverse_transform_vector(&Vector3::new(0.0, 0.0, G))
                + Vector3::new(0.02, -0.01, 0.015) * (f64::from(k) * 0.7).sin();
            let c = q.coords; // [x, y, z, w]
            let mut s = sample(t, [y.x, y.y, y.z], with_q.then_some([c.w, c.x, c.y, c.z]));
            s.gyro_rps = [rate.x, rate.y, rate.z];
            (s, q)
        };
        for k in 0..2000 {
            let (s, q) = sample_at(k, true);
            assert!(p.process(&s, &mut out));
            assert_eq!(out.attitude_estimated, 0);
            // following: the filter holds the AHRS attitude itself
            assert!(p.attitude().quaternion().angle_to(&q) < 1e-12);
        }
        // the AHRS stops: the filter goes on from its attitude, without a jump
        for k in 2000..2400 {
            let (s, q) = sample_at(k, false);
            assert!(p.process(&s, &mut out));
            assert_eq!(out.attitude_estimated, 1);
            let truth = q.inverse_transform_vector(&Vector3::z());
            let err = Vector3::from(out.up_in_sensor).angle(&truth).to_degrees();
            let max = if k < 2010 { 0.01 } else { 0.1 };
            assert!(err < max, "sample {k}: {err}° off the vertical");
        }
        assert_eq!(p.attitude().resets(), 0);
    }

    #[test]
    fn non_finite_accelerometer_repeats_a_finite_output() {
        let mut p = Project::new(&CalibrationConfig::default(), &OrientationConfig::default());
        let mut out = VerticalAccel::default();
        for k in 0..100 {
            p.process(
                &sample(k as f64 * 0.005, [0.0, 0.0, G + 0.1], None),
                &mut out,
            );
        }
        let before = out;
        let mut s = sample(0.5, [f64::NAN, 0.0, G], None);
        s.header.seq = 77;
        assert!(p.process(&s, &mut out));
        assert_eq!(out.header.seq, 77);
        assert_eq!(out.accel_up_mps2, before.accel_up_mps2);
        assert_eq!(p.invalid_samples(), 1);
        let mut s = sample(0.505, [0.0, 0.0, G + 0.1], None);
        s.gyro_rps = [f64::NAN, 0.0, 0.0];
        p.process(&s, &mut out);
        assert!(out.accel_up_mps2.is_finite() && out.gyro_norm_rps.is_finite());
        p.process(&sample(0.51, [0.0, 0.0, G + 0.1], None), &mut out);
        assert!((out.accel_up_mps2 - 0.1).abs() < 1e-6, "{out:?}");
    }
}
