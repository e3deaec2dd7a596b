//! Up / down / level of a step from the median of its rise and its two
//! neighbours' in the same bout: one noisy step among level ones stays
//! level, while the first and last stair of a flight keep their edge.
//! Costs one step of latency; a bout's last step is released when no
//! further step can follow.

use super::detector::Step;

/// A step with its classification rise (the median) decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothedStep {
    pub step: Step,
    /// Median of the rises of this step and its neighbours, m.
    pub rise_m: f64,
}

#[derive(Debug, Clone, Copy, Default)]
pub struct StepSmoother {
    prev: Option<Step>,
    cur: Option<Step>,
    /// A step ending later than this after the current one cannot follow it.
    max_gap_s: f64,
}

/// NaN (an untrusted rise) anywhere gives NaN: no opinion is made up.
fn median3(a: f64, b: f64, c: f64) -> f64 {
    if a.is_nan() || b.is_nan() || c.is_nan() {
        return f64::NAN;
    }
    a.max(b).min(a.min(b).max(c))
}

/// Of two rises, the one nearer zero: without a third opinion, a stair is
/// only claimed when both agree.
fn cautious(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else if a.abs() <= b.abs() {
        a
    } else {
        b
    }
}

impl StepSmoother {
    pub fn new(step_interval_max_s: f64) -> Self {
        Self {
            max_gap_s: step_interval_max_s,
            ..Self::default()
        }
    }

    /// A step from the detector (in time order).
    pub fn push(&mut self, s: Step, emit: &mut impl FnMut(SmoothedStep)) {
        match self.cur {
            Some(c) if (s.t_start_s - c.t_end_s).abs() < 1e-9 => {
                let rise = match self.prev {
                    Some(p) => median3(p.rise_m, c.rise_m, s.rise_m),
                    None => cautious(c.rise_m, s.rise_m),
                };
                emit(SmoothedStep {
                    step: c,
                    rise_m: rise,
                });
                self.prev = Some(c);
            }
            Some(_) => {
                self.flush(emit);
            }
            None => {}
        }
        self.cur = Some(s);
    }

    /// Releases a bout's last step once `t_s` shows that no step continues it.
    pub fn tick(&mut self, t_s: f64, emit: &mut impl FnMut(SmoothedStep)) {
        if let Some(c) = self.cur {
            if t_s - c.t_end_s > self.max_gap_s {
                self.flush(emit);
            }
        }
    }

    /// Releases the held step (end of a bout or of the data).
    pub fn flush(&mut self, emit: &mut impl FnMut(SmoothedStep)) {
        if let Some(c) = self.cur.take() {
            let rise = self.prev.map_or(c.rise_m, |p| cautious(p.rise_m, c.rise_m));
            emit(SmoothedStep {
                step: c,
                rise_m: rise,
            });
        }
        self.prev = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(rises: &[f64]) -> Vec<f64> {
        let mut s = StepSmoother::new(1.0);
        let mut out = Vec::new();
        for (k, &r) in rises.iter().enumerate() {
            let st = Step {
                t_start_s: k as f64 * 0.5,
                t_end_s: (k + 1) as f64 * 0.5,
                rise_m: r,
                ..Step::default()
            };
            s.push(st, &mut |x| out.push(x.rise_m));
        }
        s.tick(100.0, &mut |x| out.push(x.rise_m));
        out
    }

    #[test]
    fn an_outlier_is_removed_and_edges_kept() {
        assert_eq!(run(&[0.0, 0.1, 0.0, 0.0]), [0.0, 0.0, 0.0, 0.0]);
        assert_eq!(
            run(&[0.0, 0.17, 0.17, 0.17, 0.0]),
            [0.0, 0.17, 0.17, 0.17, 0.0]
        );
        assert_eq!(run(&[0.17, 0.17]), [0.17, 0.17]);
        assert_eq!(run(&[0.17]), [0.17]);
    }

    #[test]
    fn a_new_bout_does_not_borrow_from_the_last() {
        let mut s = StepSmoother::new(1.0);
        let mut out = Vec::new();
        let st = |a: f64, r: f64| Step {
            t_start_s: a,
            t_end_s: a + 0.5,
            rise_m: r,
            ..Step::default()
        };
        for x in [st(0.0, 0.17), st(0.5, 0.17), st(10.0, 0.0), st(10.5, 0.0)] {
            s.push(x, &mut |x| out.push(x.rise_m));
        }
        s.flush(&mut |x| out.push(x.rise_m));
        assert_eq!(out, [0.17, 0.17, 0.0, 0.0]);
    }
}
