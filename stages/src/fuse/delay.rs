//! A late barometer: its sample reaches the filter `delay` after the
//! pressure it measured (Apple's altimeter output: ~3 s, see
//! `altifuse-bench real`'s delay scan). Taken as current, each sample pulls
//! the height towards where it was `delay` ago, and a ride's start and stop
//! show as metre-sized jumps.
//!
//! With `filter.baro_delay_s` set, the filter runs `delay` behind, where the
//! barometer's samples belong: the IMU samples wait here that long before
//! the filter takes them, and the barometer's are fused at their time less
//! the delay. Each estimate is then that filter's state carried forward to
//! the newest IMU sample through the samples still waiting (an output
//! predictor, as PX4's EKF does for its delayed sensors), so it comes as
//! soon as before, and the filter behind it sees the data in its true
//! order — the same filter, on the same sequence, as with the barometer's
//! times moved earlier (`altifuse import --baro-delay`; tested).
//!
//! Carrying forward is the filter's own kinematics over the waiting
//! samples, h ← h + v·dt + ½(a − b)·dt², v ← v + (a − b)·dt, with the
//! filter's present bias vector projected on each sample's own vertical.
//! That is linear in the bias, so running sums over the waiting samples
//! give it in O(1) per sample, whatever the delay:
//!
//! - e is an effective clock that advances by each sample's integrated dt
//!   (none over a gap, as the filter itself does not integrate a gap);
//! - with sample j integrated over (e_j − dt_j, e_j], its share of the
//!   height at e is (a_j − u_j·b)·dt_j·(e − e_j + dt_j/2);
//! - so h = h_d + v_d·T + e·(A − U₁·b) − (S − U₂·b) and
//!   v = v_d + A − U₁·b, with A = Σ a_j dt_j, S = Σ a_j dt_j (e_j − dt_j/2),
//!   U₁ = Σ u_j dt_j, U₂ = Σ u_j dt_j (e_j − dt_j/2) over the waiting samples
//!   and T the effective time they span.
//!
//! The sums are recomputed from the samples once per ring length (no
//! rounding builds up over hours), and the ring is allocated once: nothing
//! on the per-sample path allocates.

use std::collections::VecDeque;

use altifuse_pipeline::config::MAX_BARO_DELAY_S;
use altifuse_pipeline::wire::VerticalAccel;
/// The ring holds this many IMU samples per second of delay: beyond this
/// rate the oldest sample goes to the filter early (the filter then runs a
/// little less far behind; nothing else breaks).
const MAX_IMU_RATE_HZ: f64 = 1000.0;

/// An IMU sample waiting for the filter.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Held {
    pub v: VerticalAccel,
    /// The time it integrates (0 for a gap, a first or repeated time), s.
    dt: f64,
    /// The effective clock at its end, s.
    e: f64,
    /// Its acceleration along the vertical, m/s² (0 when not usable).
    a: f64,
    /// [1, the world's up in the sensor frame] (0 when not usable): the bias
    /// vector's projection on this sample's vertical.
    u: [f64; 4],
    /// Its acceleration's variance as the filter will take it, (m/s²)².
    var_a: f64,
}

/// What the waiting samples add to the filter's height and velocity (see
/// the module's documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Ahead {
    /// The effective time spanned, s.
    pub t: f64,
    /// Height added: `h_gain − db_h·b`, m.
    pub h_gain: f64,
    /// Velocity added: `v_gain − db_v·b`, m/s.
    pub v_gain: f64,
    /// The height's sensitivity to the bias vector (negated), s².
    pub db_h: [f64; 4],
    /// The velocity's sensitivity to the bias vector (negated), s.
    pub db_v: [f64; 4],
    /// The variance the waiting samples' acceleration noise adds to the
    /// height, m²: Σ σ²_j dt_j² (e − m_j)², m_j the middle of sample j.
    pub noise_var: f64,
    /// Samples waiting.
    pub n: usize,
}

#[derive(Debug, Clone)]
pub(crate) struct DelayLine {
    pub delay_s: f64,
    ring: VecDeque<Held>,
    cap: usize,
    max_dt_s: f64,
    last_t: Option<f64>,
    e_now: f64,
    /// e at the last sample the filter took.
    e_taken: f64,
    a: f64,
    s: f64,
    u1: [f64; 4],
    u2: [f64; 4],
    /// Σ w_j, Σ w_j m_j, Σ w_j m_j² with w_j = σ²_j dt_j²: the noise variance.
    w: [f64; 3],
    /// Samples taken since the sums were last recomputed.
    since_resum: usize,
    /// Flags of the filter's estimates since the last one given out.
    pub flags: u32,
    /// The filter's last estimate was at rest.
    pub stationary: bool,
    /// [1, up] of the newest sample (as the filter's own `up`).
    pub up: [f64; 4],
}

impl DelayLine {
    pub fn new(delay_s: f64, max_dt_s: f64) -> Self {
        let cap = (delay_s.clamp(0.0, MAX_BARO_DELAY_S) * MAX_IMU_RATE_HZ).ceil() as usize + 16;
        Self {
            delay_s,
            ring: VecDeque::with_capacity(cap),
            cap,
            max_dt_s,
            last_t: None,
            e_now: 0.0,
            e_taken: 0.0,
            a: 0.0,
            s: 0.0,
            u1: [0.0; 4],
            u2: [0.0; 4],
            w: [0.0; 3],
            since_resum: 0,
            flags: 0,
            stationary: false,
            up: [1.0, 0.0, 0.0, 1.0],
        }
    }

    pub fn is_full(&self) -> bool {
        self.ring.len() >= self.cap
    }

    pub fn is_empty(&self) -> bool {
        self.ring.is_empty()
    }

    /// Holds an IMU sample; `a`, `u` and the variance `var_a` as the filter
    /// will take them (`u` and `a` zero when the acceleration is not
    /// usable). The time step
    /// follows the filter's own rule: nothing for a first, repeated,
    /// backwards or non-finite time, nothing over a gap beyond `max_dt_s`.
    /// The caller makes room first ([`DelayLine::is_full`]).
    pub fn push(&mut self, v: &VerticalAccel, a: f64, u: [f64; 4], var_a: f64) {
        let t = v.header.sensor_time_s;
        let mut dt = 0.0;
        if t.is_finite() {
            match self.last_t {
                Some(last) if t > last => {
                    if t - last <= self.max_dt_s {
                        dt = t - last;
                    }
                    self.last_t = Some(t);
                }
                Some(_) => {}
                None => self.last_t = Some(t),
            }
        }
        self.e_now += dt;
        let h = Held {
            v: *v,
            dt,
            e: self.e_now,
            a,
            u,
            var_a,
        };
        self.add(&h, 1.0);
        debug_assert!(self.ring.len() < self.cap);
        self.ring.push_back(h);
    }

    /// The oldest sample, if the filter is due to take it: its time is at
    /// most `cut` (the newest time less the delay), or is not finite (no
    /// time makes such a sample due, so it goes at once).
    pub fn due(&self, cut: f64) -> Option<&Held> {
        let h = self.ring.front()?;
        let t = h.v.header.sensor_time_s;
        (!t.is_finite() || t <= cut).then_some(h)
    }

    /// The oldest sample, out of the ring, for the filter.
    pub fn take(&mut self) -> Option<Held> {
        let h = self.ring.pop_front()?;
        self.e_taken = h.e;
        self.since_resum += 1;
        if self.since_resum >= self.cap {
            self.resum();
        } else {
            self.add(&h, -1.0);
        }
        Some(h)
    }

    /// What the waiting samples add to the filter's state.
    pub fn ahead(&self) -> Ahead {
        let e = self.e_now;
        let mut db_h = [0.0; 4];
        for (i, d) in db_h.iter_mut().enumerate() {
            *d = e * self.u1[i] - self.u2[i];
        }
        Ahead {
            t: e - self.e_taken,
            h_gain: e * self.a - self.s,
            v_gain: self.a,
            db_h,
            db_v: self.u1,
            noise_var: (e * e * self.w[0] - 2.0 * e * self.w[1] + self.w[2]).max(0.0),
            n: self.ring.len(),
        }
    }

    #[inline]
    fn add(&mut self, h: &Held, sign: f64) {
        let w = sign * h.dt;
        let mid = h.e - 0.5 * h.dt;
        self.a += w * h.a;
        self.s += w * h.a * mid;
        for i in 0..4 {
            self.u1[i] += w * h.u[i];
            self.u2[i] += w * h.u[i] * mid;
        }
        let q = sign * h.var_a * h.dt * h.dt;
        self.w[0] += q;
        self.w[1] += q * mid;
        self.w[2] += q * mid * mid;
    }

    #[cold]
    fn resum(&mut self) {
        self.since_resum = 0;
        self.a = 0.0;
        self.s = 0.0;
        self.u1 = [0.0; 4];
        self.u2 = [0.0; 4];
        self.w = [0.0; 3];
        for i in 0..self.ring.len() {
            let h = self.ring[i];
            self.add(&h, 1.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64) -> VerticalAccel {
        let mut v = VerticalAccel::default();
        v.header.sensor_time_s = t;
        v
    }

    /// The sums equal the samples integrated one by one, h += v·dt + ½a·dt².
    #[test]
    fn the_sums_carry_the_state_forward_as_stepping_would() {
        let mut d = DelayLine::new(1.0, 0.5);
        let b = [0.02, 0.01, -0.03, 0.05];
        let (mut h, mut v) = (0.3, -0.2);
        let (h0, v0) = (h, v);
        let mut last = None;
        for k in 0..150 {
            // an uneven rate, a turning sensor
            let t = k as f64 * 0.01 + if k % 7 == 0 { 0.003 } else { 0.0 };
            let a = (k as f64 * 0.1).sin();
            let ang = k as f64 * 0.02;
            let u = [1.0, ang.sin() * 0.3, 0.0, ang.cos()];
            d.push(&sample(t), a, u, 0.0);
            if let Some(l) = last {
                let dt: f64 = t - l;
                let net = a - (b[0] * u[0] + b[1] * u[1] + b[2] * u[2] + b[3] * u[3]);
                h += v * dt + 0.5 * net * dt * dt;
                v += net * dt;
            }
            last = Some(t);
        }
        let x = d.ahead();
        let dot = |g: &[f64; 4]| g.iter().zip(&b).map(|(g, b)| g * b).sum::<f64>();
        let h_pred = h0 + v0 * x.t + x.h_gain - dot(&x.db_h);
        let v_pred = v0 + x.v_gain - dot(&x.db_v);
        assert!((h_pred - h).abs() < 1e-12, "{h_pred} vs {h}");
        assert!((v_pred - v).abs() < 1e-12, "{v_pred} vs {v}");
        assert!((x.t - (1.49 - 0.003)).abs() < 1e-12, "{}", x.t);
    }

    /// Taking samples removes exactly their share, and a gap adds no time.
    #[test]
    fn taking_samples_leaves_the_sums_of_those_that_wait() {
        let mut d = DelayLine::new(0.5, 0.5);
        let mut fresh = DelayLine::new(0.5, 0.5);
        let u = [1.0, 0.0, 0.0, 1.0];
        for k in 0..400 {
            // a 2 s gap at k = 200
            let t = k as f64 * 0.005 + if k >= 200 { 2.0 } else { 0.0 };
            let a = 0.1 * k as f64 % 1.3;
            d.push(&sample(t), a, u, 0.0);
            while d.due(t - 0.5).is_some() {
                d.take();
            }
        }
        // the waiting samples pushed afresh after one that stands for the last taken
        let first = d.ring.front().unwrap().v.header.sensor_time_s;
        fresh.push(&sample(first - 0.005), 0.0, u, 0.0);
        fresh.take();
        for h in d.ring.iter() {
            fresh.push(&h.v, h.a, h.u, h.var_a);
        }
        let (x, y) = (d.ahead(), fresh.ahead());
        assert_eq!(x.n, y.n);
        assert!(x.n >= 99 && x.n <= 101, "{} waiting", x.n);
        assert!((x.t - y.t).abs() < 1e-9, "{} vs {}", x.t, y.t);
        assert!((x.v_gain - y.v_gain).abs() < 1e-9);
        // e·A − S does not depend on where the effective clock started
        assert!(
            (x.h_gain - y.h_gain).abs() < 1e-9,
            "{} vs {}",
            x.h_gain,
            y.h_gain
        );
        for i in 0..4 {
            assert!((x.db_h[i] - y.db_h[i]).abs() < 1e-9);
            assert!((x.db_v[i] - y.db_v[i]).abs() < 1e-9);
        }
    }

    #[test]
    fn a_sample_without_a_finite_time_is_due_at_once_and_adds_nothing() {
        let mut d = DelayLine::new(3.0, 0.5);
        d.push(&sample(1.0), 0.5, [1.0; 4], 0.0);
        d.take();
        d.push(&sample(f64::NAN), 5.0, [1.0; 4], 0.0);
        assert!(d.due(1.0 - 3.0).is_some());
        assert_eq!(d.ahead().t, 0.0);
        assert_eq!(d.ahead().h_gain, 0.0);
        // a NaN "now" makes nothing with a time due
        d.take();
        d.push(&sample(1.01), 0.5, [1.0; 4], 0.0);
        assert!(d.due(f64::NAN).is_none());
        assert!(d.due(1.01).is_some());
    }

    #[test]
    fn the_ring_holds_a_thousand_samples_per_second_of_delay() {
        let mut d = DelayLine::new(0.1, 0.5);
        let mut n = 0;
        while !d.is_full() {
            d.push(&sample(n as f64 * 1e-4), 0.0, [1.0, 0.0, 0.0, 1.0], 0.0);
            n += 1;
        }
        assert_eq!(n, 116);
    }
}
