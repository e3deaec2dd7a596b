//! The classifier beside an [`Estimator`](crate::Estimator) for offline
//! replay (`altifuse replay … --events FILE`).
//!
//! The estimator does not expose the vertical acceleration it computed, so
//! this keeps its own [`Project`] and [`Sequencer`] with the same
//! configuration and feeds them the same records: the stages are
//! deterministic, so the values are the ones inside the estimator. (When the
//! estimator exposes its `VerticalAccel`, this can take it from there.)

use altifuse_pipeline::events::StepEvent;
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::wire::{HeightEstimate, VerticalAccel};
use altifuse_pipeline::Config;

use super::{StepClassifier, StepConfig, StepConfigError};
use crate::{Project, Sequencer, Stage};

/// Use: for every record, `observe(&rec)`; when the estimator produced an
/// estimate for it, `push(&estimate, …)`; at the end, `finish(…)`.
#[derive(Debug, Clone)]
pub struct OfflineSteps {
    project: Project,
    sequencer: Sequencer,
    vertical: VerticalAccel,
    classifier: StepClassifier,
    mismatched: u64,
}

impl OfflineSteps {
    pub fn new(cfg: &Config, steps: &StepConfig) -> Result<Self, StepConfigError> {
        Ok(Self {
            project: Project::new(&cfg.calibration, &cfg.orientation),
            sequencer: Sequencer::new(),
            vertical: VerticalAccel::default(),
            classifier: StepClassifier::new(steps)?,
            mismatched: 0,
        })
    }

    /// Every record, in the order the estimator gets them.
    pub fn observe(&mut self, rec: &Record) {
        match rec {
            Record::Imu(s) => {
                let mut s = *s;
                self.sequencer.stamp_imu(&mut s);
                self.project.process(&s, &mut self.vertical);
            }
            Record::Baro(s) => {
                let mut s = *s;
                self.sequencer.stamp_baro(&mut s);
            }
            _ => {}
        }
    }

    /// The estimate the estimator made for the record just observed.
    pub fn push(&mut self, est: &HeightEstimate, emit: &mut impl FnMut(&StepEvent)) {
        if est.header.seq != self.vertical.header.seq {
            // Not the sample just projected (records observed out of step):
            // classifying it against another sample's acceleration would be wrong.
            self.mismatched += 1;
            return;
        }
        self.classifier.push(est, &self.vertical, emit);
    }

    /// End of the data.
    pub fn finish(&mut self, emit: &mut impl FnMut(&StepEvent)) {
        self.classifier.finish(emit);
    }

    pub fn classifier(&self) -> &StepClassifier {
        &self.classifier
    }

    /// Estimates ignored because they did not belong to the observed sample.
    pub fn mismatched(&self) -> u64 {
        self.mismatched
    }
}
