//! Innovation gating of barometer samples, with a re-open so that a long run
//! of rejections (the filter, not the barometer, is wrong) cannot lock the
//! filter out for good.

/// What to do with one barometer sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GateDecision {
    Accept,
    /// A spike: drop it (counted by the caller).
    Reject,
    /// Every sample was rejected for `reopen_s`: inflate the covariance and fuse.
    Reopen,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InnovationGate {
    gate_sq: f64,
    reopen_s: f64,
    first_reject_t: Option<f64>,
}

impl InnovationGate {
    pub fn new(gate_sigma: f64, reopen_s: f64) -> Self {
        Self {
            gate_sq: gate_sigma * gate_sigma,
            reopen_s,
            first_reject_t: None,
        }
    }

    /// `nis`: y²/s of the sample at time `t`.
    pub fn check(&mut self, t: f64, nis: f64) -> GateDecision {
        if nis <= self.gate_sq {
            self.first_reject_t = None;
            return GateDecision::Accept;
        }
        match self.first_reject_t {
            None => {
                self.first_reject_t = Some(t);
                GateDecision::Reject
            }
            Some(t0) if t - t0 >= self.reopen_s => {
                self.first_reject_t = None;
                GateDecision::Reopen
            }
            Some(_) => GateDecision::Reject,
        }
    }

    pub fn reset(&mut self) {
        self.first_reject_t = None;
    }
}
