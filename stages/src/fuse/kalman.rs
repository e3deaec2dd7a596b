//! Pure Kalman filter math on small fixed-size states: predict and a
//! Joseph-form scalar update. No decisions here (when to fuse, gating, rest,
//! resets live in the sibling modules); every failure is an `Err`, never a
//! panic, and the covariance is symmetrised after every step.

use nalgebra::{RowSVector, SMatrix, SVector};

/// Why a step was refused; the filter state is left unchanged.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum KalmanError {
    #[error("innovation variance {0} is not positive")]
    InnovationVariance(f64),
    #[error("measurement variance {0} is negative or not finite")]
    MeasurementVariance(f64),
    #[error("covariance is not positive definite")]
    Covariance,
    #[error("state or covariance is not finite")]
    NonFinite,
}

/// The innovation of a scalar measurement: `y = z − H x`, `s = H P Hᵀ + R`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation {
    pub y: f64,
    pub s: f64,
}

impl Innovation {
    /// Squared Mahalanobis distance y²/s.
    pub fn nis(&self) -> f64 {
        self.y * self.y / self.s
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kalman<const N: usize> {
    pub x: SVector<f64, N>,
    pub p: SMatrix<f64, N, N>,
}

/// (A + Aᵀ)/2: symmetric by construction, whatever the rounding did.
#[inline]
fn symmetrise<const N: usize>(a: SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    (a + a.transpose()) * 0.5
}

/// An innovation from `r` and what `parts` gives, (y, H P Hᵀ), each
/// checked: `r` first (before anything is computed), then s = H P Hᵀ + r, then y.
#[inline]
fn checked_innovation(
    r: f64,
    parts: impl FnOnce() -> (f64, f64),
) -> Result<Innovation, KalmanError> {
    if !(r >= 0.0 && r.is_finite()) {
        return Err(KalmanError::MeasurementVariance(r));
    }
    let (y, hph) = parts();
    let s = hph + r;
    if !(s > 0.0 && s.is_finite()) {
        return Err(KalmanError::InnovationVariance(s));
    }
    if !y.is_finite() {
        return Err(KalmanError::NonFinite);
    }
    Ok(Innovation { y, s })
}

#[inline]
fn diagonal_positive<const N: usize>(p: &SMatrix<f64, N, N>) -> bool {
    (0..N).all(|i| p[(i, i)] > 0.0 && p[(i, i)].is_finite())
}

impl<const N: usize> Kalman<N> {
    pub fn new(x: SVector<f64, N>, p: SMatrix<f64, N, N>) -> Self {
        Self {
            x,
            p: symmetrise(p),
        }
    }

    /// Time update: `x ← F x + u`, `P ← F P Fᵀ + Q` (u: the known input, B·a).
    /// Checks the diagonal only (cheap, every IMU sample); F P Fᵀ + Q with Q ⪰ 0
    /// keeps P positive definite.
    #[inline]
    pub fn predict(
        &mut self,
        f: &SMatrix<f64, N, N>,
        u: &SVector<f64, N>,
        q: &SMatrix<f64, N, N>,
    ) -> Result<(), KalmanError> {
        let x = f * self.x + u;
        let p = symmetrise(f * self.p * f.transpose() + q);
        if !x.iter().all(|v| v.is_finite()) {
            return Err(KalmanError::NonFinite);
        }
        if !diagonal_positive(&p) {
            return Err(KalmanError::Covariance);
        }
        self.x = x;
        self.p = p;
        Ok(())
    }

    /// The innovation of `z = H x + w`, `w ~ N(0, r)`, without updating (for gating).
    #[inline]
    pub fn innovation(
        &self,
        h: &RowSVector<f64, N>,
        z: f64,
        r: f64,
    ) -> Result<Innovation, KalmanError> {
        checked_innovation(r, || {
            let y = z - (h * self.x)[(0, 0)];
            (y, (h * self.p * h.transpose())[(0, 0)])
        })
    }

    /// Measurement update, Joseph form:
    /// `K = P Hᵀ / s`, `x ← x + K y`, `P ← (I − K H) P (I − K H)ᵀ + K r Kᵀ`.
    pub fn update(
        &mut self,
        h: &RowSVector<f64, N>,
        z: f64,
        r: f64,
    ) -> Result<Innovation, KalmanError> {
        let inn = self.innovation(h, z, r)?;
        let k = self.p * h.transpose() / inn.s;
        let a = SMatrix::<f64, N, N>::identity() - k * h;
        let p = symmetrise(a * self.p * a.transpose() + k * k.transpose() * r);
        let x = self.x + k * inn.y;
        if !x.iter().all(|v| v.is_finite()) {
            return Err(KalmanError::NonFinite);
        }
        if !Self::positive_definite(&p) {
            return Err(KalmanError::Covariance);
        }
        self.x = x;
        self.p = p;
        Ok(inn)
    }

    /// The innovation of a measurement of state `i` itself (H = eᵢ), without updating.
    #[inline]
    pub fn innovation_of_state(&self, i: usize, z: f64, r: f64) -> Result<Innovation, KalmanError> {
        checked_innovation(r, || (z - self.x[i], self.p[(i, i)]))
    }

    /// [`Kalman::update`] for a measurement of state `i` itself (H = eᵢ: the
    /// barometer measures h, a ZUPT measures v), written out: K = P·eᵢ / s,
    /// P ← P − K·Kᵀ·s (with the optimal gain the Joseph form reduces to it;
    /// K·Kᵀ is symmetric to the bit). N² work instead of the Joseph form's N³.
    #[inline]
    pub fn update_state(&mut self, i: usize, z: f64, r: f64) -> Result<Innovation, KalmanError> {
        let inn = self.innovation_of_state(i, z, r)?;
        let col: SVector<f64, N> = self.p.column(i).into_owned();
        self.apply_column(col, inn)
    }

    /// The update with K = col / s for `col` = P·Hᵀ: x ← x + col·y/s,
    /// P ← P − col·colᵀ/s; the state is left as it was if that fails.
    #[inline]
    fn apply_column(
        &mut self,
        col: SVector<f64, N>,
        inn: Innovation,
    ) -> Result<Innovation, KalmanError> {
        let g = inn.y / inn.s;
        let x = self.x + col * g;
        let p = self.p - col * col.transpose() / inn.s;
        if !x.iter().all(|v| v.is_finite()) {
            return Err(KalmanError::NonFinite);
        }
        if !diagonal_positive(&p) {
            return Err(KalmanError::Covariance);
        }
        self.x = x;
        self.p = p;
        Ok(inn)
    }

    /// Symmetric positive definite (Cholesky succeeds).
    pub fn positive_definite(p: &SMatrix<f64, N, N>) -> bool {
        diagonal_positive(p) && p.cholesky().is_some()
    }
}

impl Kalman<2> {
    /// [`Kalman::predict`] with [`paper_model`], written out (the per-IMU-sample
    /// path): the same numbers with a third of the work.
    #[inline]
    pub fn predict_paper(&mut self, t: f64, a: f64, var_a: f64) -> Result<(), KalmanError> {
        let (h, v) = (self.x[0], self.x[1]);
        let c = 0.5 * t * t;
        let x = SVector::<f64, 2>::new(h + t * v + c * a, v + t * a);
        let (p00, p01, p11) = (self.p[(0, 0)], self.p[(0, 1)], self.p[(1, 1)]);
        // A = F P, P⁺ = A Fᵀ + G Gᵀ σ²
        let (a00, a01) = (p00 + t * p01, p01 + t * p11);
        let n00 = a00 + t * a01 + c * c * var_a;
        let n01 = a01 + c * t * var_a;
        let n11 = p11 + t * t * var_a;
        if !(x[0].is_finite() && x[1].is_finite()) {
            return Err(KalmanError::NonFinite);
        }
        if !(n00 > 0.0 && n11 > 0.0 && n00.is_finite() && n11.is_finite() && n01.is_finite()) {
            return Err(KalmanError::Covariance);
        }
        self.x = x;
        self.p = SMatrix::<f64, 2, 2>::new(n00, n01, n01, n11);
        Ok(())
    }
}

impl Kalman<3> {
    /// [`Kalman::predict`] with [`bias_model`], written out (the per-IMU-sample
    /// path); symmetric by construction (only the upper triangle is computed).
    #[inline]
    pub fn predict_bias(
        &mut self,
        t: f64,
        a_m: f64,
        var_a: f64,
        bias_rw_var_per_s: f64,
    ) -> Result<(), KalmanError> {
        let (h, v, b) = (self.x[0], self.x[1], self.x[2]);
        let c = 0.5 * t * t;
        let net = a_m - b;
        let x = SVector::<f64, 3>::new(h + t * v + c * net, v + t * net, b);
        let p = &self.p;
        let (p00, p01, p02) = (p[(0, 0)], p[(0, 1)], p[(0, 2)]);
        let (p11, p12, p22) = (p[(1, 1)], p[(1, 2)], p[(2, 2)]);
        // A = F P (rows 0 and 1; row 2 is P's), P⁺ = A Fᵀ + Q
        let a00 = p00 + t * p01 - c * p02;
        let a01 = p01 + t * p11 - c * p12;
        let a02 = p02 + t * p12 - c * p22;
        let a11 = p11 - t * p12;
        let a12 = p12 - t * p22;
        let n00 = a00 + t * a01 - c * a02 + c * c * var_a;
        let n01 = a01 - t * a02 + c * t * var_a;
        let n02 = a02;
        let n11 = a11 - t * a12 + t * t * var_a;
        let n12 = a12;
        let n22 = p22 + bias_rw_var_per_s * t;
        if !(x[0].is_finite() && x[1].is_finite() && x[2].is_finite()) {
            return Err(KalmanError::NonFinite);
        }
        let diag_ok = n00 > 0.0 && n11 > 0.0 && n22 > 0.0;
        if !(diag_ok && (n00 + n11 + n22 + n01 + n02 + n12).is_finite()) {
            return Err(KalmanError::Covariance);
        }
        self.x = x;
        #[rustfmt::skip]
        let p = SMatrix::<f64, 3, 3>::new(
            n00, n01, n02,
            n01, n11, n12,
            n02, n12, n22,
        );
        self.p = p;
        Ok(())
    }
}

impl<const N: usize> Kalman<N> {
    /// The default model with the accelerometer error split the way eq. 4
    /// splits it: a vector bias b in the sensor frame, which projects on the
    /// vertical along u (the world's up in the sensor frame), and an error
    /// c along the vertical itself (the error in the assumed g, a common
    /// scale error). State [h, v, c, b_x, b_y, b_z, …]; with u' = [1, u] the
    /// measured vertical acceleration is a_m = a + u'·β + n, β = [c, b], so
    ///   h⁺ = h + T·v + ½T²·(a_m − u'·β),   v⁺ = v + T·(a_m − u'·β),   β⁺ = β + random walk
    /// (per component: the bias instability lives in the sensor, δg does not walk).
    /// Only u'·β is seen while the sensor keeps its attitude; when it turns,
    /// the covariance knows which part is still unknown, so the new vertical
    /// error is learned at once instead of being mistaken for motion.
    /// States from index 6 on (the weather residual) are first-order
    /// Gauss–Markov processes that the dynamics of h and v do not involve
    /// (see [`Kalman::predict_bias_vector_with`]).
    /// Written out with F = [[T, −g u'ᵀ], [0, I]], g = [½T², T]ᵀ (the
    /// per-IMU-sample path); symmetric by construction.
    #[inline]
    pub fn predict_bias_vector(
        &mut self,
        t: f64,
        a_m: f64,
        var_a: f64,
        bias_rw_var_per_s: [f64; 4],
        u: &[f64; 4],
    ) -> Result<f64, KalmanError> {
        self.predict_bias_vector_with(t, a_m, var_a, bias_rw_var_per_s, u, (1.0, 0.0))
    }

    /// [`Kalman::predict_bias_vector`] (which returns the vertical bias's
    /// variance u'ᵀ·Pββ·u' before the prediction, which does not change it)
    /// with the states after the bias (index 6 on) decaying as `x ← φ·x` with process noise `q` added to their
    /// variance: `extra = (φ, q)`; (1, 0) holds them.
    #[inline]
    pub fn predict_bias_vector_with(
        &mut self,
        t: f64,
        a_m: f64,
        var_a: f64,
        bias_rw_var_per_s: [f64; 4],
        u: &[f64; 4],
        extra: (f64, f64),
    ) -> Result<f64, KalmanError> {
        let (phi, q_extra) = extra;
        const { assert!(N >= 6, "the bias-vector model has at least 6 states") };
        let x = &self.x;
        let ub = u[0] * x[2] + u[1] * x[3] + u[2] * x[4] + u[3] * x[5];
        let c = 0.5 * t * t;
        let net = a_m - ub;
        let h = x[0] + t * x[1] + c * net;
        let v = x[1] + t * net;
        if !(h.is_finite() && v.is_finite()) {
            return Err(KalmanError::NonFinite);
        }
        let p = &self.p;
        let (p00, p01, p11) = (p[(0, 0)], p[(0, 1)], p[(1, 1)]);
        // per error state e (index 2 + e): its covariance with h and v, and
        // w = P(e, β)·u'; m = Phβ·u', Pvβ·u'; s = u'ᵀ·Pββ·u'
        let mut r0 = [0.0; N];
        let mut r1 = [0.0; N];
        let mut w = [0.0; N];
        let (mut m0, mut m1, mut sv, mut bias_var) = (0.0, 0.0, var_a, 0.0);
        for e in 0..N - 2 {
            r0[e] = p[(0, 2 + e)];
            r1[e] = p[(1, 2 + e)];
            let mut acc = 0.0;
            for (j, uj) in u.iter().enumerate() {
                acc += p[(2 + e, 2 + j)] * uj;
            }
            w[e] = acc;
            if e < 4 {
                m0 += r0[e] * u[e];
                m1 += r1[e] * u[e];
                sv += u[e] * acc;
                bias_var += u[e] * acc;
            }
        }
        let tm0 = m0 + t * m1;
        let n00 = p00 + 2.0 * t * p01 + t * t * p11 - 2.0 * c * tm0 + sv * c * c;
        let n01 = p01 + t * p11 - t * tm0 - c * m1 + sv * c * t;
        let n11 = p11 - 2.0 * t * m1 + sv * t * t;
        if !(n00 > 0.0 && n11 > 0.0 && (n00 + n01 + n11).is_finite()) {
            return Err(KalmanError::Covariance);
        }
        let p = &mut self.p;
        p[(0, 0)] = n00;
        p[(0, 1)] = n01;
        p[(1, 0)] = n01;
        p[(1, 1)] = n11;
        for e in 0..N - 2 {
            let k0 = r0[e] + t * r1[e] - c * w[e];
            let k1 = r1[e] - t * w[e];
            p[(0, 2 + e)] = k0;
            p[(2 + e, 0)] = k0;
            p[(1, 2 + e)] = k1;
            p[(2 + e, 1)] = k1;
            if e < 4 {
                p[(2 + e, 2 + e)] += bias_rw_var_per_s[e] * t;
            }
        }
        // F's diagonal is φ for the extra states: their rows and columns
        // scale by it (their own variance by φ²), then the noise is added.
        for k in 6..N {
            for j in 0..N {
                p[(k, j)] *= phi;
                p[(j, k)] *= phi;
            }
            p[(k, k)] += q_extra;
            self.x[k] *= phi;
        }
        self.x[0] = h;
        self.x[1] = v;
        Ok(bias_var)
    }

    /// The innovation of a measurement of the sum of states `i` and `j`
    /// (H = eᵢ + eⱼ: the barometer measures the height plus the weather
    /// residual), without updating.
    #[inline]
    pub fn innovation_of_sum(
        &self,
        i: usize,
        j: usize,
        z: f64,
        r: f64,
    ) -> Result<Innovation, KalmanError> {
        checked_innovation(r, || {
            let y = z - (self.x[i] + self.x[j]);
            (y, self.p[(i, i)] + 2.0 * self.p[(i, j)] + self.p[(j, j)])
        })
    }

    /// [`Kalman::update_state`] for H = eᵢ + eⱼ: K = P·Hᵀ / s, P ← P − K·Kᵀ·s.
    #[inline]
    pub fn update_sum(
        &mut self,
        i: usize,
        j: usize,
        z: f64,
        r: f64,
    ) -> Result<Innovation, KalmanError> {
        let inn = self.innovation_of_sum(i, j, z, r)?;
        let col: SVector<f64, N> = self.p.column(i) + self.p.column(j);
        self.apply_column(col, inn)
    }
}

/// The row `H` that measures state `i`.
pub fn measure<const N: usize>(i: usize) -> RowSVector<f64, N> {
    let mut h = RowSVector::<f64, N>::zeros();
    h[i] = 1.0;
    h
}

/// The paper's model (eq. 6): state [h, v], input the vertical net acceleration a,
///   h⁺ = h + T·v + ½T²·a,   v⁺ = v + T·a,
/// with white acceleration noise σ_a: Q = G Gᵀ σ_a², G = [½T², T]ᵀ.
#[inline]
pub fn paper_model(
    t: f64,
    a: f64,
    var_a: f64,
) -> (SMatrix<f64, 2, 2>, SVector<f64, 2>, SMatrix<f64, 2, 2>) {
    let g = SVector::<f64, 2>::new(0.5 * t * t, t);
    let f = SMatrix::<f64, 2, 2>::new(1.0, t, 0.0, 1.0);
    (f, g * a, g * g.transpose() * var_a)
}

/// The default model: state [h, v, b], the measured acceleration a_m = a + b + n
/// (the paper's discussion: the bias as a Kalman state),
///   h⁺ = h + T·v + ½T²·(a_m − b),   v⁺ = v + T·(a_m − b),   b⁺ = b + random walk,
/// Q = G Gᵀ σ_a² + diag(0, 0, q_b·T).
#[inline]
pub fn bias_model(
    t: f64,
    a_m: f64,
    var_a: f64,
    bias_rw_var_per_s: f64,
) -> (SMatrix<f64, 3, 3>, SVector<f64, 3>, SMatrix<f64, 3, 3>) {
    let g = SVector::<f64, 3>::new(0.5 * t * t, t, 0.0);
    #[rustfmt::skip]
    let f = SMatrix::<f64, 3, 3>::new(
        1.0, t, -0.5 * t * t,
        0.0, 1.0, -t,
        0.0, 0.0, 1.0,
    );
    let mut q = g * g.transpose() * var_a;
    q[(2, 2)] += bias_rw_var_per_s * t;
    (f, g * a_m, q)
}
