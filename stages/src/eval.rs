//! Scoring an estimate against ground truth (issue 2, `altifuse eval`).
//!
//! Height is relative, so the mean offset between estimate and truth is
//! removed before scoring; the first seconds are warm-up and not scored.
//! The barometer-only baseline is the corrected barometric height (the
//! same `BaroCorrect` stage, reference subtracted) smoothed by a 1 s moving
//! average. [`Window::Trailing`] (causal: what a real-time barometer-only
//! altimeter can output, and what the fused estimate, also causal, is
//! compared with) is the default; [`Window::Centred`] (non-causal, no lag:
//! the most generous baseline) is reported beside it.

use altifuse_pipeline::config::BarometerConfig;
use altifuse_pipeline::recording::{Record, TruthSample};
use altifuse_pipeline::wire::BaroHeight;

use crate::{BaroCorrect, Stage};

/// Warm-up excluded from every score, s.
pub const WARMUP_S: f64 = 5.0;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Score {
    /// RMS of the error after removing its mean, m.
    pub rms_m: f64,
    /// Largest absolute error after removing the mean, m.
    pub max_m: f64,
    /// Slope of the error, m per hour.
    pub drift_m_per_h: f64,
    /// The removed mean offset, m.
    pub mean_offset_m: f64,
    /// Samples scored.
    pub n: usize,
    /// Times of the first and last sample scored, s: the stretch of truth
    /// the figures are of (another estimate is compared over the same).
    pub first_s: f64,
    pub last_s: f64,
}

/// Linear interpolation of `(t, v)` (sorted by `t`) at `x`; clamps at the ends.
pub fn interp(t: &[f64], v: &[f64], x: f64) -> Option<f64> {
    if t.is_empty() {
        return None;
    }
    let i = t.partition_point(|&ti| ti <= x);
    if i == 0 {
        return Some(v[0]);
    }
    if i == t.len() {
        return Some(v[t.len() - 1]);
    }
    let (t0, t1) = (t[i - 1], t[i]);
    let w = if t1 > t0 { (x - t0) / (t1 - t0) } else { 0.0 };
    Some(v[i - 1] + w * (v[i] - v[i - 1]))
}

/// Scores the series `(t, h)` against `truth`, skipping `warmup_s` from the first sample.
/// `None` when nothing is left to score.
pub fn score(truth: &[TruthSample], t: &[f64], h: &[f64], warmup_s: f64) -> Option<Score> {
    let tt: Vec<f64> = truth.iter().map(|s| s.t_s).collect();
    let th: Vec<f64> = truth.iter().map(|s| s.height_m).collect();
    let t_first = *t.first()?;
    let (t_lo, t_hi) = (*tt.first()?, *tt.last()?);
    let mut errs = Vec::with_capacity(t.len());
    for (&ti, &hi) in t.iter().zip(h) {
        if ti < t_first + warmup_s || ti < t_lo || ti > t_hi {
            continue;
        }
        errs.push((ti, hi - interp(&tt, &th, ti)?));
    }
    if errs.len() < 2 {
        return None;
    }
    let n = errs.len() as f64;
    let mean = errs.iter().map(|e| e.1).sum::<f64>() / n;
    let mut ss = 0.0;
    let mut max: f64 = 0.0;
    for &(_, e) in &errs {
        let d = e - mean;
        ss += d * d;
        max = max.max(d.abs());
    }
    // least-squares slope of the error over time
    let tm = errs.iter().map(|e| e.0).sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for &(ti, e) in &errs {
        sxy += (ti - tm) * (e - mean);
        sxx += (ti - tm) * (ti - tm);
    }
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    Some(Score {
        rms_m: (ss / n).sqrt(),
        max_m: max,
        drift_m_per_h: slope * 3600.0,
        mean_offset_m: mean,
        n: errs.len(),
        first_s: errs[0].0,
        last_s: errs[errs.len() - 1].0,
    })
}

/// How honest an estimate's stated height std is against the truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StdCheck {
    /// Share of the scored samples whose error (mean offset removed) is
    /// within ±1 and ±2 of their stated std: 0.68 and 0.95 for an honest
    /// Gaussian error.
    pub within_1: f64,
    pub within_2: f64,
    /// Mean of (error / std)²: 1 for an honest std.
    pub nees: f64,
    pub n: usize,
}

/// Scores the stated height std `sd` against the truth, over the samples
/// [`score`] scores, with its mean offset removed (height is relative).
pub fn std_check(
    truth: &[TruthSample],
    t: &[f64],
    h: &[f64],
    sd: &[f64],
    warmup_s: f64,
    mean_offset_m: f64,
) -> Option<StdCheck> {
    let tt: Vec<f64> = truth.iter().map(|s| s.t_s).collect();
    let th: Vec<f64> = truth.iter().map(|s| s.height_m).collect();
    let t_first = *t.first()?;
    let (t_lo, t_hi) = (*tt.first()?, *tt.last()?);
    let (mut n, mut w1, mut w2, mut nees) = (0usize, 0usize, 0usize, 0.0);
    for ((&ti, &hi), &si) in t.iter().zip(h).zip(sd) {
        if ti < t_first + warmup_s || ti < t_lo || ti > t_hi || !(si > 0.0 && si.is_finite()) {
            continue;
        }
        let z = (hi - interp(&tt, &th, ti)? - mean_offset_m) / si;
        n += 1;
        w1 += (z.abs() <= 1.0) as usize;
        w2 += (z.abs() <= 2.0) as usize;
        nees += z * z;
    }
    (n > 0).then(|| StdCheck {
        within_1: w1 as f64 / n as f64,
        within_2: w2 as f64 / n as f64,
        nees: nees / n as f64,
        n,
    })
}

/// Where the moving-average window of the barometer-only baseline sits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Window {
    /// The last `window_s` up to the sample (causal).
    Trailing,
    /// `window_s` centred on the sample (non-causal).
    Centred,
}

/// The corrected barometric height of every valid mobile sample (reference
/// subtracted), unaveraged: (t, h).
pub fn baro_heights(records: &[Record], cfg: &BarometerConfig) -> (Vec<f64>, Vec<f64>) {
    let mut stage = BaroCorrect::new(cfg);
    let mut out = BaroHeight::default();
    let (mut t, mut h) = (Vec::new(), Vec::new());
    for r in records {
        if let Record::Baro(b) = r {
            if stage.process(b, &mut out) && out.valid != 0 && out.height_m.is_finite() {
                t.push(b.header.sensor_time_s);
                h.push(out.height_m);
            }
        }
    }
    (t, h)
}

/// Barometer-only height: corrected barometric height (reference removed),
/// moving average over `window_s`. Returns `(t, h)`.
pub fn baro_only(
    records: &[Record],
    cfg: &BarometerConfig,
    window_s: f64,
    window: Window,
) -> (Vec<f64>, Vec<f64>) {
    let (t, h) = baro_heights(records, cfg);
    let avg = match window {
        Window::Trailing => trailing_average(&t, &h, window_s),
        Window::Centred => moving_average(&t, &h, window_s),
    };
    (t, avg)
}

/// Causal moving average: the mean of the samples in `(t − window_s, t]` (O(n)).
pub fn trailing_average(t: &[f64], v: &[f64], window_s: f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(v.len());
    let (mut lo, mut sum) = (0usize, 0.0);
    for i in 0..t.len() {
        sum += v[i];
        // the current sample stays, whatever the window (a window below
        // the timestamps' resolution would otherwise pass it)
        while lo < i && t[lo] <= t[i] - window_s {
            sum -= v[lo];
            lo += 1;
        }
        out.push(sum / (i + 1 - lo) as f64);
    }
    out
}

/// Centred moving average of an irregular series over `window_s` (O(n)).
pub fn moving_average(t: &[f64], v: &[f64], window_s: f64) -> Vec<f64> {
    let half = window_s / 2.0;
    let mut out = Vec::with_capacity(v.len());
    let (mut lo, mut hi, mut sum) = (0usize, 0usize, 0.0);
    for i in 0..t.len() {
        while hi < t.len() && t[hi] <= t[i] + half {
            sum += v[hi];
            hi += 1;
        }
        while t[lo] < t[i] - half {
            sum -= v[lo];
            lo += 1;
        }
        out.push(sum / (hi - lo) as f64);
    }
    out
}

/// Allan deviation of a series at averaging time `tau_s`, over the spans in
/// `spans` only (e.g. the rests): the spans are cut into consecutive blocks
/// of `tau_s`, and σ²(τ) = ½·mean((m_{k+1} − m_k)²) over neighbouring blocks
/// of the same span. For white noise of std σ at rate f it is σ/√(τ·f); a
/// coloured error (drift, a low-passed sensor) shows as a σ(τ) that falls
/// slower or rises. Returns (σ, number of block pairs), `None` without a pair.
pub fn allan_deviation(
    t: &[f64],
    v: &[f64],
    spans: &[(f64, f64)],
    tau_s: f64,
) -> Option<(f64, usize)> {
    if tau_s.is_nan() || tau_s <= 0.0 {
        return None;
    }
    let (mut sum, mut pairs) = (0.0, 0usize);
    for &(a, b) in spans {
        let lo = t.partition_point(|&x| x < a);
        let hi = t.partition_point(|&x| x <= b);
        let mut prev: Option<f64> = None;
        let mut k = lo;
        let mut start = a;
        while start + tau_s <= b {
            let (mut s, mut n) = (0.0, 0usize);
            while k < hi && t[k] < start + tau_s {
                s += v[k];
                n += 1;
                k += 1;
            }
            let m = (n > 0).then(|| s / n as f64);
            if let (Some(p), Some(m)) = (prev, m) {
                sum += (m - p) * (m - p);
                pairs += 1;
            }
            prev = m;
            start += tau_s;
        }
    }
    (pairs > 0).then(|| ((0.5 * sum / pairs as f64).sqrt(), pairs))
}

/// The truth rows of a recording.
pub fn truth_of(records: &[Record]) -> Vec<TruthSample> {
    records
        .iter()
        .filter_map(|r| match r {
            Record::Truth(s) => Some(*s),
            _ => None,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(f: impl Fn(f64) -> f64) -> Vec<TruthSample> {
        (0..=2000)
            .map(|i| {
                let t = i as f64 * 0.01;
                TruthSample {
                    t_s: t,
                    height_m: f(t),
                }
            })
            .collect()
    }

    #[test]
    fn offset_is_removed_and_warmup_skipped() {
        let tr = truth(|t| t.sin());
        let t: Vec<f64> = tr.iter().map(|s| s.t_s).collect();
        // estimate = truth + 3 m offset, with garbage during warm-up
        let h: Vec<f64> = t
            .iter()
            .map(|&x| if x < 5.0 { 100.0 } else { x.sin() + 3.0 })
            .collect();
        let s = score(&tr, &t, &h, WARMUP_S).unwrap();
        assert!(s.rms_m < 1e-9 && s.max_m < 1e-9, "{s:?}");
        assert!((s.mean_offset_m - 3.0).abs() < 1e-9);
        // the span scored: after the warm-up, to the end of the truth
        assert!((s.first_s - 5.0).abs() < 1e-9 && s.last_s == 20.0, "{s:?}");
    }

    #[test]
    fn rms_max_and_drift_of_a_known_error() {
        let tr = truth(|_| 0.0);
        let t: Vec<f64> = tr.iter().map(|s| s.t_s).collect();
        // square wave ±0.1 → RMS 0.1, max 0.1
        let h: Vec<f64> = (0..t.len())
            .map(|i| if i % 2 == 0 { 0.1 } else { -0.1 })
            .collect();
        let s = score(&tr, &t, &h, 0.0).unwrap();
        assert!(
            (s.rms_m - 0.1).abs() < 1e-3 && (s.max_m - 0.1).abs() < 1e-3,
            "{s:?}"
        );
        // ramp of 1 m per 10 s = 360 m/h
        let h: Vec<f64> = t.iter().map(|&x| x / 10.0).collect();
        let s = score(&tr, &t, &h, 0.0).unwrap();
        assert!((s.drift_m_per_h - 360.0).abs() < 1e-6, "{s:?}");
    }

    #[test]
    fn std_check_counts_errors_against_their_std() {
        let tr = truth(|_| 0.0);
        let t: Vec<f64> = tr.iter().map(|s| s.t_s).collect();
        // errors ±0.09 around an offset of 2 m, with stated stds of 0.2 and 0.05
        let h: Vec<f64> = (0..t.len())
            .map(|i| 2.0 + if i % 2 == 0 { 0.09 } else { -0.09 })
            .collect();
        let sd: Vec<f64> = (0..t.len())
            .map(|i| if i % 4 < 2 { 0.2 } else { 0.05 })
            .collect();
        let c = std_check(&tr, &t, &h, &sd, 0.0, 2.0).unwrap();
        assert_eq!(c.n, t.len());
        // half within 1σ (0.45σ of 0.2), the other half at 1.8σ (of 0.05)
        assert!((c.within_1 - 0.5).abs() < 0.01, "{c:?}");
        assert!((c.within_2 - 1.0).abs() < 1e-12, "{c:?}");
        assert!(
            (c.nees - (0.45f64.powi(2) + 1.8f64.powi(2)) / 2.0).abs() < 0.01,
            "{c:?}"
        );
        // stds that are not positive and finite are not scored
        let bad = vec![f64::NAN; t.len()];
        assert!(std_check(&tr, &t, &h, &bad, 0.0, 2.0).is_none());
    }

    #[test]
    fn moving_average_of_constant_and_ramp() {
        let t: Vec<f64> = (0..100).map(|i| i as f64 * 0.1).collect();
        let c = moving_average(&t, &vec![2.0; 100], 1.0);
        assert!(c.iter().all(|&x| (x - 2.0).abs() < 1e-12));
        let r = moving_average(&t, &t, 1.0);
        // centred: interior points equal the ramp itself
        assert!((r[50] - t[50]).abs() < 1e-9);
        // trailing over (t − 1, t]: the last 10 samples, lagging the ramp by 0.45 s
        let r = trailing_average(&t, &t, 1.0);
        assert!((r[50] - (t[50] - 0.45)).abs() < 1e-9, "{}", r[50]);
        assert_eq!(trailing_average(&t, &vec![2.0; 100], 1.0)[0], 2.0);
        // a window below the timestamps' resolution is the series itself
        let late: Vec<f64> = t.iter().map(|x| 1e9 + x).collect();
        let same = |a: Vec<f64>| a.iter().zip(&t).all(|(x, y)| (x - y).abs() < 1e-9);
        assert!(same(trailing_average(&late, &t, 1e-9)));
        assert!(same(trailing_average(&t, &t, 0.0)));
    }

    #[test]
    fn allan_deviation_of_white_noise_falls_as_the_root_of_the_block() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = Normal::new(0.0, 0.1).unwrap();
        let t: Vec<f64> = (0..20_000).map(|i| i as f64 * 0.1).collect();
        let v: Vec<f64> = t.iter().map(|_| n.sample(&mut rng)).collect();
        let spans = [(0.0, 1000.0), (1000.0, 2000.0)];
        let (s1, p1) = allan_deviation(&t, &v, &spans, 0.1).unwrap();
        assert!((s1 - 0.1).abs() < 0.005, "{s1}");
        assert!(p1 > 19_000, "{p1}");
        let (s10, _) = allan_deviation(&t, &v, &spans, 1.0).unwrap();
        assert!((s10 - 0.1 / 10f64.sqrt()).abs() < 0.003, "{s10}");
        // a ramp of 0.01 per second: neighbouring 1 s blocks differ by 0.01
        let r: Vec<f64> = t.iter().map(|x| 0.01 * x).collect();
        let (s, _) = allan_deviation(&t, &r, &spans, 1.0).unwrap();
        assert!((s - 0.01 / 2f64.sqrt()).abs() < 1e-9, "{s}");
        // nothing to pair: a span shorter than two blocks, no span, τ ≤ 0
        assert!(allan_deviation(&t, &v, &[(0.0, 1.5)], 1.0).is_none());
        assert!(allan_deviation(&t, &v, &[], 1.0).is_none());
        assert!(allan_deviation(&t, &v, &spans, 0.0).is_none());
    }

    #[test]
    fn interp_clamps_and_interpolates() {
        let t = [0.0, 1.0, 2.0];
        let v = [0.0, 10.0, 0.0];
        assert_eq!(interp(&t, &v, -1.0), Some(0.0));
        assert_eq!(interp(&t, &v, 0.5), Some(5.0));
        assert_eq!(interp(&t, &v, 3.0), Some(0.0));
        assert_eq!(interp(&[], &[], 0.0), None);
    }
}
