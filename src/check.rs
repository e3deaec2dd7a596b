//! The filter's check of its own noise model on a recording, which needs no
//! truth (`altifuse check`, and `altifuse-bench real` for the recordings in
//! ../shared/data): the barometer innovations' NIS (1 on average when the
//! model fits), the barometer's Allan deviation while the filter saw a
//! rest beside what the white noise the filter estimated would give, and
//! the NIS with the worn barometer's times moved earlier (a late barometer
//! fits best near its delay).

use altifuse_pipeline::import;
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::wire::HeightEstimate;
use altifuse_pipeline::Config;
use altifuse_stages::eval;
use altifuse_stages::Estimator;
use serde::Serialize;

#[derive(Debug, Clone, Default, Serialize)]
pub struct SelfCheck {
    pub nis_moving: Option<f64>,
    pub nis_at_rest: Option<f64>,
    /// The barometer noise std the filter used at the end (white), m.
    pub baro_white_std_m: f64,
    /// Whether that std was estimated from the data (else it is the
    /// configuration's: a profile or `baro_noise_m`).
    pub baro_noise_estimated: bool,
    pub baro_rate_hz: f64,
    /// Time at rest in spans of at least [`MIN_REST_SPAN_S`], s.
    pub rest_s: f64,
    /// (τ s, Allan deviation m, the same for white noise of `baro_white_std_m`)
    /// over those rests, where they hold at least [`MIN_ALLAN_PAIRS`] pairs
    /// of neighbouring blocks of τ.
    pub baro_allan_at_rest: Vec<(f64, f64, f64)>,
    /// (τ s, mean NIS) with the worn barometer's times moved τ earlier: a
    /// barometer that reports late (a low-passed sensor, a phone's filtered
    /// altimeter) fits best, NIS lowest, near its delay.
    pub baro_delay_scan: Vec<(f64, f64)>,
}

/// The delays tried by [`SelfCheck::baro_delay_scan`], s.
pub const DELAY_SCAN_S: [f64; 9] = [0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0];
/// Rest spans shorter than this are not used for the Allan deviation.
pub const MIN_REST_SPAN_S: f64 = 2.0;
/// Fewer pairs of blocks than this give no Allan deviation (one pair is one
/// squared difference, not a statistic).
pub const MIN_ALLAN_PAIRS: usize = 4;
/// The averaging times of the Allan deviation at rest.
pub const ALLAN_TAUS_S: [f64; 3] = [0.2, 0.5, 1.0];
/// A delay is worth naming when it brings the mean NIS below this share of
/// the NIS with the barometer's samples taken as stamped.
pub const DELAY_WORTH: f64 = 0.8;

/// The mean NIS of the chain over `records`.
fn mean_nis(records: &[Record], cfg: &Config) -> Option<f64> {
    let mut est = Estimator::new(cfg);
    let mut e = HeightEstimate::default();
    for r in records {
        est.push(r, &mut e);
    }
    est.fuse.consistency().mean_nis()
}

/// The spans (first, last time) where `rest` holds, of at least [`MIN_REST_SPAN_S`].
pub fn rest_spans(t: &[f64], rest: &[bool]) -> Vec<(f64, f64)> {
    let mut spans = Vec::new();
    let mut from: Option<f64> = None;
    for (i, (&ti, &r)) in t.iter().zip(rest).enumerate() {
        match (r, from) {
            (true, None) => from = Some(ti),
            (false, Some(a)) => {
                spans.push((a, t[i - 1]));
                from = None;
            }
            _ => {}
        }
    }
    if let (Some(a), Some(&b)) = (from, t.last()) {
        spans.push((a, b));
    }
    spans.retain(|(a, b)| b - a >= MIN_REST_SPAN_S);
    spans
}

impl SelfCheck {
    /// The check of the run of `est` over `records` (done: every record
    /// pushed), whose estimates had times `t` and rest flags `rest`. Runs the
    /// chain again once per delay of the scan.
    pub fn of_run(
        records: &[Record],
        cfg: &Config,
        est: &Estimator,
        t: &[f64],
        rest: &[bool],
    ) -> SelfCheck {
        let consistency = est.fuse.consistency();
        let raw = eval::baro_heights(records, &cfg.barometer);
        let spans = rest_spans(t, rest);
        let baro_rate_hz = match (raw.0.first(), raw.0.last()) {
            (Some(a), Some(b)) if b > a => (raw.0.len() - 1) as f64 / (b - a),
            _ => f64::NAN,
        };
        let white = est.fuse.baro_noise_var().sqrt();
        SelfCheck {
            nis_moving: consistency.mean_nis_moving(),
            nis_at_rest: consistency.mean_nis_at_rest(),
            baro_white_std_m: white,
            baro_noise_estimated: est.fuse.baro_noise_adapted(),
            baro_rate_hz,
            rest_s: spans.iter().map(|(a, b)| b - a).sum::<f64>().max(0.0),
            baro_allan_at_rest: ALLAN_TAUS_S
                .iter()
                .filter_map(|&tau| {
                    eval::allan_deviation(&raw.0, &raw.1, &spans, tau)
                        .filter(|&(_, pairs)| pairs >= MIN_ALLAN_PAIRS)
                        .map(|(s, _)| (tau, s, white / (tau * baro_rate_hz).max(1.0).sqrt()))
                })
                .collect(),
            baro_delay_scan: DELAY_SCAN_S
                .iter()
                .filter_map(|&tau| {
                    let mut moved = records.to_vec();
                    import::baro_earlier(&mut moved, tau);
                    Some((tau, mean_nis(&moved, cfg)?))
                })
                .collect(),
        }
    }

    /// The delay of the scan with the lowest mean NIS, and that NIS, when it
    /// is not 0 and brings the NIS under [`DELAY_WORTH`] of the NIS at 0.
    pub fn late_by(&self) -> Option<(f64, f64)> {
        let at0 = self.baro_delay_scan.first().filter(|x| x.0 == 0.0)?.1;
        let &(tau, best) = self
            .baro_delay_scan
            .iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        (tau > 0.0 && best < DELAY_WORTH * at0).then_some((tau, best))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rest_spans_keep_the_long_ones() {
        let t: Vec<f64> = (0..100).map(|i| i as f64 * 0.1).collect();
        // rest 1.0–4.0 s (long), 5.0–5.5 s (short), 8.0 s to the end (long)
        let rest: Vec<bool> = t
            .iter()
            .map(|&x| (1.0..=4.0).contains(&x) || (5.0..=5.5).contains(&x) || x >= 7.95)
            .collect();
        let s = rest_spans(&t, &rest);
        assert_eq!(s.len(), 1, "{s:?}");
        assert!((s[0].0 - 1.0).abs() < 1e-9 && (s[0].1 - 4.0).abs() < 1e-9);
        let rest: Vec<bool> = t.iter().map(|&x| x >= 7.0).collect();
        let s = rest_spans(&t, &rest);
        assert!((s[0].0 - 7.0).abs() < 1e-9 && (s[0].1 - 9.9).abs() < 1e-9);
    }

    #[test]
    fn a_delay_is_named_only_where_it_fits_clearly_better() {
        let mut c = SelfCheck {
            baro_delay_scan: vec![(0.0, 100.0), (1.0, 60.0), (3.0, 30.0), (4.0, 40.0)],
            ..SelfCheck::default()
        };
        assert_eq!(c.late_by(), Some((3.0, 30.0)));
        c.baro_delay_scan = vec![(0.0, 10.0), (0.5, 9.0), (1.0, 9.5)];
        assert_eq!(c.late_by(), None);
        c.baro_delay_scan = vec![(0.0, 1.0), (0.5, 1.2)];
        assert_eq!(c.late_by(), None);
        c.baro_delay_scan.clear();
        assert_eq!(c.late_by(), None);
    }
}
