//! Orientation projection (paper eq. 1): vertical net acceleration.

use altifuse_pipeline::config::{CalibrationConfig, OrientationConfig};
use altifuse_pipeline::wire::{ImuSample, VerticalAccel};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::Stage;

/// Projects the calibrated accelerometer onto the vertical.
#[derive(Debug, Clone)]
pub struct Project {
    bias: Vector3<f64>,
    inv_gain: Vector3<f64>,
    gravity: f64,
}

impl Project {
    pub fn new(cal: &CalibrationConfig, _ori: &OrientationConfig) -> Self {
        Self {
            bias: Vector3::from(cal.accel_bias_mps2),
            inv_gain: Vector3::from(cal.accel_gain).map(|g| 1.0 / g),
            gravity: cal.gravity_mps2,
        }
    }
}

impl Stage for Project {
    type Input = ImuSample;
    type Output = VerticalAccel;

    fn process(&mut self, s: &ImuSample, out: &mut VerticalAccel) -> bool {
        // eq. 2 inverted: a_s − g_s = K⁻¹ (y − b)
        let y = (Vector3::from(s.accel_mps2) - self.bias).component_mul(&self.inv_gain);
        let [w, x, yq, z] = s.orientation_wxyz;
        let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, yq, z));
        let up_in_sensor = q.inverse_transform_vector(&Vector3::z());
        *out = VerticalAccel {
            header: s.header,
            accel_up_mps2: up_in_sensor.dot(&y) - self.gravity, // eq. 1
            specific_force_norm_mps2: y.norm(),
            gyro_norm_rps: Vector3::from(s.gyro_rps).norm(),
            tilt_deg: up_in_sensor.z.clamp(-1.0, 1.0).acos().to_degrees(),
            attitude_estimated: 0,
            _reserved: 0,
        };
        true
    }
}
