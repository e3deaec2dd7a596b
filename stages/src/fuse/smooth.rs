//! Offline smoothing of the fusion filter (Rauch–Tung–Striebel).
//!
//! The real-time filter estimates the height at each IMU sample from what
//! came before it. Replaying a recording, the whole of it is known: the
//! fixed-interval smoother adds what came after, in one backward pass over
//! the filter's own states. It is the same model, the same noise and the
//! same decisions (gating, rest, zero-velocity updates) as the forward
//! filter, which it only re-weighs: the height at a sample is then known
//! from the barometer on both sides of it, so the lag of the causal filter
//! after a fast move and the drift it integrates between barometer samples
//! are gone.
//!
//! The forward filter records into a [`Trace`] (enabled by
//! [`Fuse::record_trace`](super::Fuse::record_trace); off, it costs a
//! branch per sample): per IMU sample its state after the time update (the
//! prior), its state after every update up to the next IMU sample (the
//! posterior), and the transition between the two. Then [`Trace::smooth`]:
//!
//!   C_k = P_k Fᵀ (P⁻_{k+1})⁻¹,  x̂_k = x_k + C_k (x̂_{k+1} − x⁻_{k+1}),
//!   P̂_k = P_k + C_k (P̂_{k+1} − P⁻_{k+1}) C_kᵀ
//!
//! A covariance reset of the forward filter (a numerical failure) breaks
//! the chain there: the smoother starts again from the filter's state. So
//! do the steps that are no Kalman prediction, the hold while the barometer
//! is stale (the span keeps the filter's estimate).
//! Memory: the trace holds two states with their covariances per IMU
//! sample, ~0.5 KB for the 6-state filter (~370 MB per hour at 200 Hz);
//! this is an offline tool, the daemon never records one.

use altifuse_pipeline::wire::HeightEstimate;
use nalgebra::{SMatrix, SVector};

/// What the smoother gives for one IMU sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Smoothed {
    pub height_m: f64,
    pub velocity_mps: f64,
    /// The smoothed height's std, plus what the forward filter added to its
    /// own (the weather the reference may have left), m.
    pub height_std_m: f64,
    /// The accelerometer error along the vertical, m/s² (0 in paper mode).
    pub accel_bias_mps2: f64,
}

impl Smoothed {
    /// Writes the smoothed values into the forward filter's estimate of the
    /// same sample; the bias-free acceleration follows the smoothed bias.
    pub fn apply_to(&self, e: &mut HeightEstimate) {
        if e.accel_up_mps2 != 0.0 {
            e.accel_up_mps2 += e.accel_bias_mps2 - self.accel_bias_mps2;
        }
        e.height_m = self.height_m;
        e.velocity_mps = self.velocity_mps;
        e.height_std_m = self.height_std_m;
        e.accel_bias_mps2 = self.accel_bias_mps2;
    }
}

/// The transition parameters stored with each prior, and bookkeeping.
const LINK: usize = 8;
const L_DT: usize = 0;
const L_U: usize = 1; // four values
const L_PHI: usize = 5;
const L_LEFT_VAR: usize = 6;
const L_LINKED: usize = 7;

/// The forward filter's states per IMU sample (see the module's text).
#[derive(Debug, Clone)]
pub struct Trace {
    n: usize,
    data: Vec<f64>,
    /// The last sample's posterior has not been written yet.
    open: bool,
    /// Chain breaks the smoother could not bridge (a prior covariance it
    /// could not factor), counted by [`Trace::smooth`].
    unbridged: u64,
}

fn tri(n: usize) -> usize {
    n * (n + 1) / 2
}

impl Trace {
    pub(super) fn new(n: usize) -> Self {
        Self {
            n,
            data: Vec::new(),
            open: false,
            unbridged: 0,
        }
    }

    fn stride(&self) -> usize {
        2 * self.n + 2 * tri(self.n) + LINK
    }

    /// IMU samples recorded.
    pub fn len(&self) -> usize {
        self.data.len() / self.stride()
    }

    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.data.capacity() * core::mem::size_of::<f64>()
    }

    /// Links the smoother could not bridge, over all its passes (0 normally).
    pub fn unbridged(&self) -> u64 {
        self.unbridged
    }

    fn push_state(&mut self, x: &[f64], p: &[f64], n: usize) {
        self.data.extend_from_slice(&x[..n]);
        for i in 0..n {
            for j in i..n {
                self.data.push(p[i * n + j]);
            }
        }
    }

    /// A new IMU sample's prior (after its time update) and the transition
    /// from the previous posterior; `linked` is false when the covariance
    /// was reset in between.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn open(
        &mut self,
        x: &[f64],
        p: &[f64],
        dt: f64,
        u: &[f64; 4],
        phi: f64,
        left_var: f64,
        linked: bool,
    ) {
        let n = self.n;
        // every open is closed first; were one not, its posterior is this
        self.close(x, p);
        self.push_state(x, p, n);
        // the posterior's place, written by `close`
        self.data.resize(self.data.len() + n + tri(n), f64::NAN);
        self.data.extend_from_slice(&[
            dt,
            u[0],
            u[1],
            u[2],
            u[3],
            phi,
            left_var,
            if linked { 1.0 } else { 0.0 },
        ]);
        self.open = true;
    }

    /// Adds `dp` (n × n, symmetric) to the open sample's prior covariance.
    pub(super) fn amend_prior(&mut self, dp: &[f64]) {
        if !self.open {
            return;
        }
        let n = self.n;
        let mut k = self.data.len() - LINK - 2 * (n + tri(n)) + n;
        for i in 0..n {
            for j in i..n {
                self.data[k] += dp[i * n + j];
                k += 1;
            }
        }
    }

    /// The open sample's posterior (its state just before the next IMU
    /// sample's time update, or at the end).
    pub(super) fn close(&mut self, x: &[f64], p: &[f64]) {
        if !self.open {
            return;
        }
        let n = self.n;
        let at = self.data.len() - LINK - n - tri(n);
        self.data[at..at + n].copy_from_slice(&x[..n]);
        let mut k = at + n;
        for i in 0..n {
            for j in i..n {
                self.data[k] = p[i * n + j];
                k += 1;
            }
        }
        self.open = false;
    }

    fn state<const N: usize>(&self, k: usize, post: bool) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
        let s = &self.data[k * self.stride()..];
        let s = if post { &s[N + tri(N)..] } else { s };
        let x = SVector::<f64, N>::from_fn(|i, _| s[i]);
        let mut p = SMatrix::<f64, N, N>::zeros();
        let mut at = N;
        for i in 0..N {
            for j in i..N {
                p[(i, j)] = s[at];
                p[(j, i)] = s[at];
                at += 1;
            }
        }
        (x, p)
    }

    fn link(&self, k: usize) -> &[f64] {
        let s = (k + 1) * self.stride();
        &self.data[s - LINK..s]
    }

    /// The transition from sample k−1's posterior to sample k's prior.
    fn transition<const N: usize>(link: &[f64]) -> SMatrix<f64, N, N> {
        let dt = link[L_DT];
        let mut f = SMatrix::<f64, N, N>::identity();
        f[(0, 1)] = dt;
        if N >= 6 {
            let c = 0.5 * dt * dt;
            for j in 0..4 {
                let u = link[L_U + j];
                f[(0, 2 + j)] = -c * u;
                f[(1, 2 + j)] = -dt * u;
            }
            for k in 6..N {
                f[(k, k)] = link[L_PHI];
            }
        }
        f
    }

    fn output<const N: usize>(
        &self,
        k: usize,
        x: &SVector<f64, N>,
        p: &SMatrix<f64, N, N>,
    ) -> Smoothed {
        let link = self.link(k);
        let bias = if N >= 6 {
            (0..4).map(|j| link[L_U + j] * x[2 + j]).sum()
        } else {
            0.0
        };
        Smoothed {
            height_m: x[0],
            velocity_mps: x[1],
            height_std_m: (p[(0, 0)] + link[L_LEFT_VAR]).sqrt(),
            accel_bias_mps2: bias,
        }
    }

    /// The backward pass from sample `last` (closed) down to 0; the
    /// smoothed values of samples `0..cut` (`cut` ≤ `last` + 1).
    fn smooth_n<const N: usize>(&mut self, last: usize, cut: usize) -> Vec<Smoothed> {
        let mut out = vec![Smoothed::default(); cut];
        let mut unbridged = 0;
        let (mut xs, mut ps) = self.state::<N>(last, true);
        if last < cut {
            out[last] = self.output(last, &xs, &ps);
        }
        for k in (0..last).rev() {
            let (xf, pf) = self.state::<N>(k, true);
            let link = self.link(k + 1);
            let bridged = if link[L_LINKED] != 0.0 {
                let (xp, pp) = self.state::<N>(k + 1, false);
                let f = Self::transition::<N>(link);
                // Cᵀ = (P⁻)⁻¹ F P, P⁻ symmetric positive definite
                match pp.cholesky() {
                    Some(ch) => {
                        let ct = ch.solve(&(f * pf));
                        let c = ct.transpose();
                        let x = xf + c * (xs - xp);
                        let p = pf + c * (ps - pp) * ct;
                        let p = (p + p.transpose()) * 0.5;
                        // a variance that is not positive is a link the
                        // model does not describe, never a known height
                        let positive = (0..N).all(|i| p[(i, i)] > 0.0);
                        if positive && x.iter().chain(p.iter()).all(|v| v.is_finite()) {
                            xs = x;
                            ps = p;
                            true
                        } else {
                            unbridged += 1;
                            false
                        }
                    }
                    None => {
                        unbridged += 1;
                        false
                    }
                }
            } else {
                false
            };
            if !bridged {
                xs = xf;
                ps = pf;
            }
            if k < cut {
                out[k] = self.output(k, &xs, &ps);
            }
        }
        self.unbridged += unbridged;
        out
    }

    fn smooth_range(&mut self, last: usize, cut: usize) -> Vec<Smoothed> {
        match self.n {
            2 => self.smooth_n::<2>(last, cut),
            6 => self.smooth_n::<6>(last, cut),
            7 => self.smooth_n::<7>(last, cut),
            n => unreachable!("no filter has {n} states"),
        }
    }

    /// Fixed-lag smoothing, for bounded memory: the backward pass from the
    /// newest closed sample, and the smoothed values of the oldest `cut`
    /// samples, which are then forgotten (the next pass starts again from
    /// the newest). Each is smoothed with everything up to the newest
    /// sample: exact for a lag of (newest − its time). `cut` is clamped to
    /// the closed samples.
    pub fn smooth_prefix(&mut self, cut: usize) -> Vec<Smoothed> {
        let closed = self.len() - usize::from(self.open);
        let cut = cut.min(closed);
        if cut == 0 {
            return Vec::new();
        }
        let out = self.smooth_range(closed - 1, cut);
        self.data.drain(..cut * self.stride());
        out
    }

    /// The smoothed height, velocity, std and bias at every recorded IMU
    /// sample, in order.
    pub fn smooth(&mut self) -> Vec<Smoothed> {
        let m = self.len();
        if m == 0 {
            return Vec::new();
        }
        self.smooth_range(m - 1, m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::{smooth_records, Estimator};
    use crate::eval::{score, truth_of, Score};
    use crate::sim::{Scenario, SensorKind, SimSpec, Simulator};
    use altifuse_pipeline::recording::Record;
    use altifuse_pipeline::wire::BARO_REFERENCE;
    use altifuse_pipeline::Config;
    use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const DT: f64 = 0.01;

    /// A linear-Gaussian 2-state problem: a known input, a full-rank process
    /// noise, the height measured every fourth step; `breaks`: steps whose
    /// link is marked broken (a reset).
    struct Problem {
        steps: usize,
        accel: Vec<f64>,
        z: Vec<Option<f64>>,
        q: Matrix2<f64>,
        r: f64,
        p0: Matrix2<f64>,
        /// A widening of the covariance at one step, after its time update
        /// (the fusion's gate reopening, its origin): (step, added).
        widen: Option<(usize, Matrix2<f64>)>,
    }

    fn problem(seed: u64) -> Problem {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = Normal::new(0.0, 1.0).unwrap();
        let steps = 80;
        let accel = (0..steps).map(|_| 0.5 * n.sample(&mut rng)).collect();
        let z = (0..steps)
            .map(|k| (k % 4 == 1).then(|| 0.3 * n.sample(&mut rng)))
            .collect();
        Problem {
            steps,
            accel,
            z,
            q: Matrix2::new(1e-6, 2e-6, 2e-6, 1e-4),
            r: 0.05 * 0.05,
            p0: Matrix2::new(0.01, 0.0, 0.0, 0.04),
            widen: None,
        }
    }

    fn f() -> Matrix2<f64> {
        Matrix2::new(1.0, DT, 0.0, 1.0)
    }

    fn b(a: f64) -> Vector2<f64> {
        Vector2::new(0.5 * DT * DT * a, DT * a)
    }

    /// The forward Kalman filter, recording its trace as the fusion does.
    /// A state and its covariance.
    type Gaussian = (Vector2<f64>, Matrix2<f64>);

    fn forward(pr: &Problem, breaks: &[usize]) -> (Trace, Vec<Gaussian>) {
        let mut tr = Trace::new(2);
        let (mut x, mut p) = (Vector2::zeros(), pr.p0);
        let mut posts = Vec::new();
        for k in 0..pr.steps {
            tr.close(x.as_slice(), p.as_slice());
            let dt = if k == 0 { 0.0 } else { DT };
            if k > 0 {
                x = f() * x + b(pr.accel[k]);
                p = f() * p * f().transpose() + pr.q;
            }
            let u = [1.0, 0.0, 0.0, 1.0];
            tr.open(
                x.as_slice(),
                p.as_slice(),
                dt,
                &u,
                1.0,
                0.0,
                !breaks.contains(&k),
            );
            if let Some((_, d)) = pr.widen.filter(|w| w.0 == k) {
                p += d;
                tr.amend_prior(d.as_slice());
            }
            if let Some(z) = pr.z[k] {
                let s = p[(0, 0)] + pr.r;
                let k_gain = p.column(0) / s;
                x += k_gain * (z - x[0]);
                p -= k_gain * k_gain.transpose() * s;
            }
            posts.push((x, p));
        }
        tr.close(x.as_slice(), p.as_slice());
        (tr, posts)
    }

    /// The posterior of all states given all measurements, by solving the
    /// normal equations of the whole problem at once: its mean and the
    /// height's variance at every step.
    fn batch(pr: &Problem) -> (DVector<f64>, Vec<f64>) {
        let n = 2 * pr.steps;
        let mut info = DMatrix::<f64>::zeros(n, n);
        let mut rhs = DVector::<f64>::zeros(n);
        let p0i = pr.p0.try_inverse().unwrap();
        let qi = pr.q.try_inverse().unwrap();
        let add = |info: &mut DMatrix<f64>, i: usize, j: usize, m: &Matrix2<f64>| {
            for a in 0..2 {
                for c in 0..2 {
                    info[(2 * i + a, 2 * j + c)] += m[(a, c)];
                }
            }
        };
        add(&mut info, 0, 0, &p0i);
        let f = f();
        for k in 1..pr.steps {
            // (x_k − F x_{k−1} − b)ᵀ Q⁻¹ (…), a widening being process noise
            let qi = match pr.widen {
                Some((at, d)) if at == k => (pr.q + d).try_inverse().unwrap(),
                _ => qi,
            };
            add(&mut info, k, k, &qi);
            add(&mut info, k - 1, k - 1, &(f.transpose() * qi * f));
            add(&mut info, k, k - 1, &(-qi * f));
            add(&mut info, k - 1, k, &(-f.transpose() * qi));
            let bq = qi * b(pr.accel[k]);
            let fbq = -f.transpose() * qi * b(pr.accel[k]);
            for a in 0..2 {
                rhs[2 * k + a] += bq[a];
                rhs[2 * (k - 1) + a] += fbq[a];
            }
        }
        for (k, z) in pr.z.iter().enumerate() {
            if let Some(z) = z {
                info[(2 * k, 2 * k)] += 1.0 / pr.r;
                rhs[2 * k] += z / pr.r;
            }
        }
        let cov = info.clone().try_inverse().unwrap();
        let mean = &cov * rhs;
        let var = (0..pr.steps).map(|k| cov[(2 * k, 2 * k)]).collect();
        (mean, var)
    }

    #[test]
    fn the_smoother_gives_the_posterior_of_the_whole_record() {
        for seed in 1..=3 {
            let pr = problem(seed);
            let (mut tr, posts) = forward(&pr, &[]);
            assert_eq!(tr.len(), pr.steps);
            let sm = tr.smooth();
            assert_eq!(tr.unbridged(), 0);
            let (mean, var) = batch(&pr);
            for k in 0..pr.steps {
                let s = &sm[k];
                assert!(
                    (s.height_m - mean[2 * k]).abs() < 1e-9,
                    "seed {seed} step {k}: {} vs {}",
                    s.height_m,
                    mean[2 * k]
                );
                assert!((s.velocity_mps - mean[2 * k + 1]).abs() < 1e-8);
                assert!((s.height_std_m.powi(2) - var[k]).abs() < 1e-12, "step {k}");
                // knowing the future can only narrow it
                assert!(s.height_std_m.powi(2) <= posts[k].1[(0, 0)] + 1e-15);
            }
            // the last sample has no future: the filter's own
            let last = posts.last().unwrap().0;
            assert_eq!(sm[pr.steps - 1].height_m, last[0]);
        }
    }

    #[test]
    fn a_widening_between_prior_and_posterior_is_process_noise_to_the_smoother() {
        let mut pr = problem(6);
        pr.widen = Some((33, Matrix2::new(0.02, 0.0, 0.0, 0.01)));
        let (mut tr, _) = forward(&pr, &[]);
        let sm = tr.smooth();
        let (mean, var) = batch(&pr);
        for k in 0..pr.steps {
            assert!((sm[k].height_m - mean[2 * k]).abs() < 1e-9, "step {k}");
            assert!(
                (sm[k].height_std_m.powi(2) - var[k]).abs() < 1e-12,
                "step {k}"
            );
        }
    }

    #[test]
    fn a_prefix_is_smoothed_with_everything_so_far_and_then_forgotten() {
        let mut pr = problem(7);
        pr.steps = 60;
        pr.accel.truncate(60);
        pr.z.truncate(60);
        let (mut tr, _) = forward(&pr, &[]);
        let sm = tr.smooth_prefix(25);
        assert_eq!((sm.len(), tr.len()), (25, 35));
        let (mean, var) = batch(&pr);
        for (k, s) in sm.iter().enumerate() {
            assert!((s.height_m - mean[2 * k]).abs() < 1e-9, "step {k}");
            assert!((s.height_std_m.powi(2) - var[k]).abs() < 1e-12, "step {k}");
        }
        // what is left smooths as the tail of the whole
        let rest = tr.smooth();
        for (k, s) in rest.iter().enumerate() {
            assert!(
                (s.height_m - mean[2 * (25 + k)]).abs() < 1e-9,
                "step {}",
                25 + k
            );
        }
        // never the open sample
        let mut open = Trace::new(2);
        open.open(
            &[0.0; 2],
            &[1.0, 0.0, 0.0, 1.0],
            0.0,
            &[1.0, 0.0, 0.0, 1.0],
            1.0,
            0.0,
            true,
        );
        assert!(open.smooth_prefix(1).is_empty());
    }

    #[test]
    fn a_reset_of_the_filter_cuts_the_chain_there() {
        let pr = problem(4);
        let (mut tr, posts) = forward(&pr, &[40]);
        let sm = tr.smooth();
        // before the cut, nothing after it is known: the sample before it is
        // the filter's own, and the two halves are smoothed on their own
        // (the last measurement before the cut is at 37: 37–39 are the
        // filter's own, 36 learns from 37)
        assert_eq!(sm[39].height_m, posts[39].0[0]);
        assert_eq!(sm[37].height_m, posts[37].0[0]);
        assert_ne!(sm[36].height_m, posts[36].0[0]);
        assert_ne!(sm[41].height_m, posts[41].0[0]);
        let (mut whole, _) = forward(&pr, &[]);
        let joined = whole.smooth();
        assert_ne!(sm[20].height_m, joined[20].height_m);
        assert_eq!(sm[60].height_m, joined[60].height_m);
    }

    #[test]
    fn a_variance_the_link_cannot_give_is_no_smoothed_height() {
        // a prior narrower than the propagated posterior (an inconsistent
        // record): the backward step makes the height's variance negative
        let mut tr = Trace::new(2);
        let u = [1.0, 0.0, 0.0, 1.0];
        tr.open(&[0.0; 2], &[1.0, 0.0, 0.0, 1.0], 0.0, &u, 1.0, 0.0, true);
        tr.close(&[0.0; 2], &[1.0, 0.0, 0.0, 1.0]);
        tr.open(&[0.0; 2], &[0.01, 0.0, 0.0, 1.0], DT, &u, 1.0, 0.0, true);
        tr.close(&[0.5, 0.0], &[0.001, 0.0, 0.0, 1.0]);
        let sm = tr.smooth();
        // counted, and the filter's own estimate kept (was: a std of 0)
        assert_eq!(tr.unbridged(), 1);
        assert_eq!((sm[0].height_m, sm[0].height_std_m), (0.0, 1.0));
    }

    /// The simulated stairs run (phone, seed 1: `altifuse simulate
    /// --scenario stairs`) without the worn barometer's samples in `from..to` s.
    fn stairs_without_baro(from: f64, to: f64) -> Vec<Record> {
        Simulator::new(&SimSpec::new(Scenario::Stairs, SensorKind::Phone, 1))
            .unwrap()
            .filter(|r| match r {
                Record::Baro(b) => {
                    let t = b.header.sensor_time_s;
                    b.source == BARO_REFERENCE || !(from < t && t < to)
                }
                _ => true,
            })
            .collect()
    }

    fn scored(rec: &[Record], est: &[HeightEstimate]) -> Score {
        let t: Vec<f64> = est.iter().map(|e| e.header.sensor_time_s).collect();
        let h: Vec<f64> = est.iter().map(|e| e.height_m).collect();
        score(&truth_of(rec), &t, &h, 5.0).unwrap()
    }

    /// No barometer for more than `BARO_STALE_S`: the filter holds the
    /// height, which is no Kalman prediction. Taken as one, the smoother
    /// went 22 m off with a std of exactly 0 (the barometer 10 s late) and
    /// 3.4 m off where the filter was 0.8 m (a 10 s gap). Now it keeps the
    /// filter's estimate over the hold (and so before a barometer more than
    /// 5 s late), and smooths the rest.
    #[test]
    fn a_silent_barometer_leaves_the_filter_s_estimate_where_it_held_the_height() {
        let cfg = Config::default();
        for (from, to) in [(-1.0, 10.0), (30.0, 40.0), (30.0, 35.0)] {
            let rec = stairs_without_baro(from, to);
            // the same forward filter, before and after the backward pass
            let mut est = Estimator::new(&cfg);
            est.record_trace();
            let mut e = HeightEstimate::default();
            let (mut filtered, mut own) = (Vec::new(), Vec::new());
            for r in &rec {
                if est.push(r, &mut e) {
                    filtered.push(e);
                    // before the start's rest is taken off (both estimates
                    // are then on its origin, the smoothed one as it ends)
                    own.push(est.fuse.filter_height_m());
                }
            }
            let mut sm = filtered.clone();
            assert_eq!(est.smooth(&mut sm), Some(0), "{from}..{to}");
            let shift = est.fuse.start_shift_m();
            // the IMU sample the first barometer sample follows: its
            // estimate is from before it, its smoothed state (the posterior)
            // from after the origin widened the height
            let first_baro = rec
                .iter()
                .find_map(|r| match r {
                    Record::Baro(b) if b.source != BARO_REFERENCE => Some(b.header.sensor_time_s),
                    _ => None,
                })
                .unwrap();
            for ((f, s), own) in filtered.iter().zip(&sm).zip(&own) {
                let t = f.header.sensor_time_s;
                assert!(
                    s.height_std_m > 0.0,
                    "{from}..{to}: std {} at {t}",
                    s.height_std_m
                );
                if t < first_baro && t + 0.005 >= first_baro {
                    continue;
                }
                // the barometer 10 s late: the height integrated before its
                // first sample is the filter's, none made up from the
                // barometer after it
                if from < 0.0 && t < first_baro {
                    assert!(
                        (s.height_m + shift - own).abs() < 1e-12
                            && (s.height_std_m - f.height_std_m).abs() < 1e-12,
                        "{from}..{to}: {} ± {} where the filter has {} ± {} at {t}",
                        s.height_m + shift,
                        s.height_std_m,
                        own,
                        f.height_std_m
                    );
                }
                // knowing the future can only narrow it
                assert!(
                    s.height_std_m <= f.height_std_m * (1.0 + 1e-9) + 1e-12,
                    "{from}..{to}: std {} > the filter's {} at {t}",
                    s.height_std_m,
                    f.height_std_m
                );
            }
            // `replay --smooth` against the filter it smooths: the filter's
            // heights on its own origin. (`replay` itself holds the start's
            // rest at 0, which the smoother does not know: 10 s late it
            // scores 0.059 / 0.179 m.)
            let (f, s) = (
                scored(&rec, &filtered_of(&rec, &cfg)),
                scored(&rec, &smooth_records(&rec, &cfg)),
            );
            // measured: 10 s late 0.060 / 0.210 m, smoothed 0.047 / 0.207;
            // a 10 s gap 0.169 / 0.825, smoothed 0.165 / 0.822
            assert!(
                s.max_m <= f.max_m + 0.01 && s.rms_m <= f.rms_m,
                "{from}..{to}: filter {:.3} / {:.3} m, smoothed {:.3} / {:.3} m",
                f.rms_m,
                f.max_m,
                s.rms_m,
                s.max_m
            );
        }
    }

    /// The filter's estimates with its own heights, before the start's
    /// rest is taken off (on the origin it has at the end, as the smoothed
    /// heights are).
    fn filtered_of(rec: &[Record], cfg: &Config) -> Vec<HeightEstimate> {
        let mut est = Estimator::new(cfg);
        let mut e = HeightEstimate::default();
        let mut out = Vec::new();
        for r in rec {
            if est.push(r, &mut e) {
                e.height_m = est.fuse.filter_height_m();
                out.push(e);
            }
        }
        let shift = est.fuse.start_shift_m();
        for e in &mut out {
            e.height_m -= shift;
        }
        out
    }

    #[test]
    fn the_trace_keeps_its_layout_and_reports_its_size() {
        let pr = problem(5);
        let (tr, _) = forward(&pr, &[]);
        assert_eq!(tr.len(), pr.steps);
        assert!(!tr.is_empty());
        // 2 states: two of (x, upper triangle) plus the link, per sample
        assert!(tr.bytes() >= pr.steps * (2 * (2 + 3) + LINK) * 8);
        assert!(Trace::new(6).smooth().is_empty());
    }
}
