//! Smooth (C2) motion primitives and their analytic derivatives.
//!
//! Every channel of the truth trajectory (height, the two horizontal axes,
//! roll, pitch, yaw) is a sum of primitives, each giving position, velocity
//! and acceleration in closed form. Every primitive starts with zero value,
//! velocity and acceleration and ends with zero acceleration, so any sum is
//! twice continuously differentiable: the accelerations the IMU sees are
//! physical, and the truth height is exactly the double integral of them.

use std::f64::consts::PI;

/// Position, velocity, acceleration of one channel at one time.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Pva {
    pub p: f64,
    pub v: f64,
    pub a: f64,
}

impl std::ops::AddAssign for Pva {
    fn add_assign(&mut self, o: Pva) {
        self.p += o.p;
        self.v += o.v;
        self.a += o.a;
    }
}

/// Septic smoothstep on `[0, 1]`: value, first and second derivative.
/// Zero velocity, acceleration and jerk at both ends, so it joins anything
/// at rest with continuous acceleration and jerk (C3): the sampled
/// accelerations integrate back to the height without cusp errors.
pub fn smoothstep(u: f64) -> (f64, f64, f64) {
    if u <= 0.0 {
        return (0.0, 0.0, 0.0);
    }
    if u >= 1.0 {
        return (1.0, 0.0, 0.0);
    }
    let v = 1.0 - u;
    let u2 = u * u;
    let s = u2 * u2 * (35.0 - 84.0 * u + 70.0 * u2 - 20.0 * u2 * u);
    let ds = 140.0 * u2 * u * v * v * v;
    let dds = 420.0 * u2 * v * v * (1.0 - 2.0 * u);
    (s, ds, dds)
}

/// Peak of the smoothstep's first derivative (at u = ½).
pub const SMOOTHSTEP_PEAK_SLOPE: f64 = 2.1875;
/// Peak of the smoothstep's |second derivative| (at u ≈ 0.276).
pub const SMOOTHSTEP_PEAK_CURVATURE: f64 = 7.513;

/// Integral of [`smoothstep`] from 0 to `u` (u in [0, 1]); ½ at u = 1.
fn smoothstep_integral(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    let u2 = u * u;
    u2 * u2 * u * (7.0 - 14.0 * u + 10.0 * u2 - 2.5 * u2 * u)
}

/// One motion primitive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Primitive {
    /// Smooth (smoothstep) move by `disp` over `[t0, t0 + dur]` (a hand move, a squat, sitting down).
    Move { t0: f64, dur: f64, disp: f64 },
    /// Smooth change of velocity by `dv` over `[t0, t0 + dur]`; the channel keeps
    /// moving at the new velocity afterwards (walking speed, an elevator's cruise).
    /// Peak acceleration is 2.1875·dv/dur, jerk stays bounded and continuous.
    VelStep { t0: f64, dur: f64, dv: f64 },
    /// `E(t)·(offset + amp·sin(2πf(t − t0) + phase))` on `[t0, t1]`, with `E` a
    /// smoothstep envelope rising over `ramp` after `t0` and falling over `ramp`
    /// before `t1` (gait bounce, sway, trunk rotation while walking).
    Osc {
        t0: f64,
        t1: f64,
        ramp: f64,
        offset: f64,
        amp: f64,
        freq: f64,
        phase: f64,
    },
}

impl Primitive {
    pub fn start(&self) -> f64 {
        match *self {
            Primitive::Move { t0, .. }
            | Primitive::VelStep { t0, .. }
            | Primitive::Osc { t0, .. } => t0,
        }
    }

    pub fn end(&self) -> f64 {
        match *self {
            Primitive::Move { t0, dur, .. } | Primitive::VelStep { t0, dur, .. } => t0 + dur,
            Primitive::Osc { t1, .. } => t1,
        }
    }

    /// Contribution at `t` (any `t`; before the start it is zero).
    pub fn eval(&self, t: f64) -> Pva {
        match *self {
            Primitive::Move { t0, dur, disp } => {
                let (s, ds, dds) = smoothstep((t - t0) / dur);
                Pva {
                    p: disp * s,
                    v: disp * ds / dur,
                    a: disp * dds / (dur * dur),
                }
            }
            Primitive::VelStep { t0, dur, dv } => {
                if t <= t0 {
                    return Pva::default();
                }
                let u = (t - t0) / dur;
                if u >= 1.0 {
                    // ∫S over the ramp is dur/2, then constant velocity
                    return Pva {
                        p: dv * (0.5 * dur + (t - t0 - dur)),
                        v: dv,
                        a: 0.0,
                    };
                }
                let (s, ds, _) = smoothstep(u);
                Pva {
                    p: dv * dur * smoothstep_integral(u),
                    v: dv * s,
                    a: dv * ds / dur,
                }
            }
            Primitive::Osc {
                t0,
                t1,
                ramp,
                offset,
                amp,
                freq,
                phase,
            } => {
                if t <= t0 || t >= t1 {
                    return Pva::default();
                }
                // envelope = rise(t) · fall(t), both smoothsteps
                let (r, dr, ddr) = smoothstep((t - t0) / ramp);
                let (f, df, ddf) = smoothstep((t1 - t) / ramp);
                let (dr, ddr) = (dr / ramp, ddr / (ramp * ramp));
                let (df, ddf) = (-df / ramp, ddf / (ramp * ramp));
                let e = r * f;
                let de = dr * f + r * df;
                let dde = ddr * f + 2.0 * dr * df + r * ddf;
                let w = 2.0 * PI * freq;
                let arg = w * (t - t0) + phase;
                let (sn, cs) = arg.sin_cos();
                let s = offset + amp * sn;
                let ds = amp * w * cs;
                let dds = -amp * w * w * sn;
                Pva {
                    p: e * s,
                    v: de * s + e * ds,
                    a: dde * s + 2.0 * de * ds + e * dds,
                }
            }
        }
    }

    /// State at the end (acceleration is zero there for every primitive).
    fn end_state(&self) -> Pva {
        self.eval(self.end())
    }
}

/// A sum of primitives: one coordinate of the trajectory.
#[derive(Debug, Clone, Default)]
pub struct Channel {
    prims: Vec<Primitive>,
}

impl Channel {
    pub fn push(&mut self, p: Primitive) {
        self.prims.push(p);
    }

    /// Evaluates the channel at every `t` of `times` (ascending). Primitives that
    /// are over are folded into `p0 + v0·t`, so the cost is per active primitive.
    pub fn sample(&self, times: impl Iterator<Item = f64>) -> Vec<Pva> {
        let mut prims = self.prims.clone();
        prims.sort_by(|a, b| a.start().total_cmp(&b.start()));
        let mut next = 0usize;
        let mut active: Vec<Primitive> = Vec::new();
        let (mut p_acc, mut v_acc) = (0.0f64, 0.0f64);
        let mut out = Vec::new();
        for t in times {
            while next < prims.len() && prims[next].start() <= t {
                active.push(prims[next]);
                next += 1;
            }
            active.retain(|pr| {
                if pr.end() < t {
                    let e = pr.end_state();
                    p_acc += e.p - e.v * pr.end();
                    v_acc += e.v;
                    false
                } else {
                    true
                }
            });
            let mut s = Pva {
                p: p_acc + v_acc * t,
                v: v_acc,
                a: 0.0,
            };
            for pr in &active {
                s += pr.eval(t);
            }
            out.push(s);
        }
        out
    }

    /// The value long after every primitive is over, at time `t`.
    pub fn eval(&self, t: f64) -> Pva {
        let mut s = Pva::default();
        for pr in &self.prims {
            s += pr.eval(t);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Numerical derivatives agree with the analytic ones, and the channel
    /// sampler (with folding) agrees with the direct sum.
    #[test]
    fn analytic_derivatives_match_finite_differences() {
        let prims = [
            Primitive::Move {
                t0: 0.3,
                dur: 0.7,
                disp: -0.45,
            },
            Primitive::VelStep {
                t0: 0.1,
                dur: 0.5,
                dv: 1.3,
            },
            Primitive::Osc {
                t0: 0.2,
                t1: 2.0,
                ramp: 0.5,
                offset: 0.02,
                amp: 0.03,
                freq: 1.8,
                phase: 0.4,
            },
        ];
        let h = 1e-5;
        for pr in prims {
            for i in 0..300 {
                let t = i as f64 * 0.01;
                let (m, c, p) = (pr.eval(t - h), pr.eval(t), pr.eval(t + h));
                assert!(
                    (c.v - (p.p - m.p) / (2.0 * h)).abs() < 1e-6,
                    "{pr:?} v at {t}"
                );
                assert!(
                    (c.a - (p.v - m.v) / (2.0 * h)).abs() < 1e-3,
                    "{pr:?} a at {t}"
                );
            }
            // C2 at the ends: acceleration is zero at start and end
            assert!(pr.eval(pr.start()).a.abs() < 1e-9);
            assert!(pr.eval(pr.end()).a.abs() < 1e-9);
        }
        let mut ch = Channel::default();
        for p in prims {
            ch.push(p);
        }
        let times: Vec<f64> = (0..400).map(|i| i as f64 * 0.01).collect();
        let s = ch.sample(times.iter().copied());
        for (t, got) in times.iter().zip(&s) {
            let want = ch.eval(*t);
            assert!((got.p - want.p).abs() < 1e-12 && (got.v - want.v).abs() < 1e-12);
            assert!((got.a - want.a).abs() < 1e-12);
        }
    }

    #[test]
    fn velocity_step_pair_moves_exactly_v_times_interval() {
        let mut ch = Channel::default();
        ch.push(Primitive::VelStep {
            t0: 1.0,
            dur: 0.6,
            dv: 0.5,
        });
        ch.push(Primitive::VelStep {
            t0: 5.0,
            dur: 0.6,
            dv: -0.5,
        });
        let end = ch.eval(10.0);
        assert!((end.p - 2.0).abs() < 1e-12 && end.v.abs() < 1e-12);
    }
}
