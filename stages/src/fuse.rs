//! Fusion: Kalman filter of height and vertical velocity (paper eq. 6–7).

use altifuse_pipeline::config::FilterConfig;
use altifuse_pipeline::wire::{BaroHeight, HeightEstimate, VerticalAccel, EST_BARO_FUSED};
use nalgebra::{Matrix2, Vector2};

use crate::Stage;

/// The two inputs of `fuse`, in acquisition order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FuseInput {
    Vertical(VerticalAccel),
    Baro(BaroHeight),
}

#[derive(Debug, Clone)]
pub struct Fuse {
    x: Vector2<f64>,
    p: Matrix2<f64>,
    sigma_a: f64,
    sigma_baro: f64,
    last_t: Option<f64>,
    origin_m: Option<f64>,
    flags: u32,
}

impl Fuse {
    pub fn new(_cfg: &FilterConfig) -> Self {
        Self {
            x: Vector2::zeros(),
            p: Matrix2::from_diagonal(&Vector2::new(1.0, 0.01)),
            sigma_a: 0.08,
            sigma_baro: 1.0,
            last_t: None,
            origin_m: None,
            flags: 0,
        }
    }
}

impl Stage for Fuse {
    type Input = FuseInput;
    type Output = HeightEstimate;

    fn process(&mut self, input: &FuseInput, out: &mut HeightEstimate) -> bool {
        match input {
            FuseInput::Baro(b) => {
                if b.valid == 0 {
                    return false;
                }
                let origin = *self.origin_m.get_or_insert(b.height_m);
                let z = b.height_m - origin;
                let s = self.p[(0, 0)] + self.sigma_baro * self.sigma_baro;
                let k = self.p.column(0) / s;
                self.x += k * (z - self.x[0]);
                self.p -= k * self.p.row(0);
                self.flags |= EST_BARO_FUSED;
                false
            }
            FuseInput::Vertical(v) => {
                let t = v.header.sensor_time_s;
                let dt = self.last_t.map_or(0.0, |l| (t - l).clamp(0.0, 0.1));
                self.last_t = Some(t);
                let a = v.accel_up_mps2;
                let f = Matrix2::new(1.0, dt, 0.0, 1.0);
                let g = Vector2::new(0.5 * dt * dt, dt);
                self.x = f * self.x + g * a;
                self.p =
                    f * self.p * f.transpose() + g * g.transpose() * (self.sigma_a * self.sigma_a);
                *out = HeightEstimate {
                    header: v.header,
                    height_m: self.x[0],
                    velocity_mps: self.x[1],
                    height_std_m: self.p[(0, 0)].sqrt(),
                    accel_bias_mps2: 0.0,
                    accel_up_mps2: a,
                    flags: std::mem::take(&mut self.flags),
                    _reserved: 0,
                };
                true
            }
        }
    }
}
