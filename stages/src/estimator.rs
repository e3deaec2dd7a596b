//! The whole chain in one value, for offline replay: the same stages, driven
//! in acquisition order, exactly as the daemon's processes drive them.

use altifuse_pipeline::recording::Record;
use altifuse_pipeline::wire::{
    BaroHeight, BaroSample, HeightEstimate, VerticalAccel, BARO_REFERENCE,
};
use altifuse_pipeline::Config;

use crate::barocorr::ReferenceTrack;
use crate::{BaroCorrect, Fuse, FuseInput, Project, Sequencer, Stage};

#[derive(Debug, Clone)]
pub struct Estimator {
    pub sequencer: Sequencer,
    pub project: Project,
    pub barocorr: BaroCorrect,
    pub fuse: Fuse,
    vertical: VerticalAccel,
    height: BaroHeight,
}

impl Estimator {
    pub fn new(cfg: &Config) -> Self {
        Self {
            sequencer: Sequencer::new(),
            project: Project::new(&cfg.calibration, &cfg.orientation),
            barocorr: BaroCorrect::new(&cfg.barometer),
            fuse: Fuse::new(&cfg.filter),
            vertical: VerticalAccel::default(),
            height: BaroHeight::default(),
        }
    }

    /// The vertical acceleration of the last IMU sample (what drove the last estimate).
    pub fn last_vertical(&self) -> &VerticalAccel {
        &self.vertical
    }

    /// Subtracts the smoothed reference weather (offline: the whole
    /// recording's reference samples, see [`ReferenceTrack`]) instead of the
    /// causal filter's.
    pub fn use_reference_track(&mut self, track: ReferenceTrack) {
        self.barocorr.use_reference_track(track);
    }

    /// Records what [`Estimator::smooth`] needs from now on (offline only:
    /// ~0.5 KB per IMU sample).
    pub fn record_trace(&mut self) {
        self.fuse.record_trace();
    }

    /// Replaces `estimates` — every estimate [`push`](Self::push) gave since
    /// [`record_trace`](Self::record_trace), in order — by the smoothed ones
    /// (see [`crate::fuse::smooth`]); recording stops. Returns the links the
    /// smoother could not bridge (0 normally), or `None` when no trace was
    /// recorded or its length differs from `estimates`'s.
    pub fn smooth(&mut self, estimates: &mut [HeightEstimate]) -> Option<u64> {
        // a late barometer's filter still holds the last samples back
        self.fuse.flush();
        let mut trace = self.fuse.take_trace()?;
        if trace.len() != estimates.len() {
            return None;
        }
        let mut sm = trace.smooth();
        self.fuse.shift_smoothed(&mut sm);
        for (s, e) in sm.iter().zip(estimates.iter_mut()) {
            s.apply_to(e);
        }
        Some(trace.unbridged())
    }

    /// Fixed-lag part of [`Estimator::smooth`], for bounded memory: the
    /// oldest `cut` of `estimates` (every estimate since recording began or
    /// since the last call, in order) are replaced by their smoothed values,
    /// each smoothed with everything pushed so far, and the trace forgets
    /// them. Returns how many were smoothed (at most `cut`; never the newest,
    /// whose state is still open), 0 without a trace.
    pub fn smooth_prefix(&mut self, estimates: &mut [HeightEstimate], cut: usize) -> usize {
        let Some(sm) = self.fuse.smooth_prefix(cut.min(estimates.len())) else {
            return 0;
        };
        for (s, e) in sm.iter().zip(estimates.iter_mut()) {
            s.apply_to(e);
        }
        sm.len()
    }

    /// Feeds one record; returns `true` when `out` holds a new estimate
    /// (once per IMU sample). Truth and landmark rows are ignored.
    pub fn push(&mut self, rec: &Record, out: &mut HeightEstimate) -> bool {
        let mut rec = *rec;
        self.push_stamping(&mut rec, out)
    }

    /// [`push`](Self::push) that stamps the acquisition order into `rec`'s
    /// header itself instead of into a copy (replay, which reads every
    /// record into one value, saves the copy).
    #[inline]
    pub fn push_stamping(&mut self, rec: &mut Record, out: &mut HeightEstimate) -> bool {
        match rec {
            Record::Imu(s) => {
                self.sequencer.stamp_imu(s);
                if !self.project.process(s, &mut self.vertical) {
                    return false;
                }
                self.fuse.process_vertical(&self.vertical, out);
                true
            }
            Record::Baro(s) => {
                self.sequencer.stamp_baro(s);
                if self.barocorr.process(s, &mut self.height) {
                    self.fuse.process(&FuseInput::Baro(self.height), out);
                }
                false
            }
            _ => false,
        }
    }
}

/// The first pass of offline smoothing: the whole recording through the
/// real-time estimator, keeping the reference barometer's samples. What it
/// learns ([`Prepass::finish`]) prepares the smoothing pass: the reference
/// weather smoothed over the whole run, and the noise levels the filter
/// settled on, in use from the first sample.
#[derive(Debug, Clone)]
pub struct Prepass {
    est: Estimator,
    references: Vec<BaroSample>,
    scratch: HeightEstimate,
}

impl Prepass {
    pub fn new(cfg: &Config) -> Self {
        Self {
            est: Estimator::new(cfg),
            references: Vec::new(),
            scratch: HeightEstimate::default(),
        }
    }

    pub fn push(&mut self, rec: &Record) {
        if let Record::Baro(b) = rec {
            if b.source == BARO_REFERENCE {
                self.references.push(*b);
            }
        }
        self.est.push(rec, &mut self.scratch);
    }

    /// The whole first pass over records in memory: the estimator for the
    /// smoothing pass ([`Prepass::finish`]).
    pub fn over(records: &[Record], cfg: &Config) -> Estimator {
        let mut pre = Prepass::new(cfg);
        for r in records {
            pre.push(r);
        }
        pre.finish(cfg)
    }

    /// A fresh estimator for the smoothing pass: the smoothed reference,
    /// the learned noise, and its trace recording.
    pub fn finish(mut self, cfg: &Config) -> Estimator {
        self.est.fuse.flush();
        let mut est = Estimator::new(cfg);
        est.use_reference_track(ReferenceTrack::from_samples(
            &cfg.barometer,
            &self.references,
        ));
        est.fuse.learn_noise_from(&self.est.fuse);
        est.record_trace();
        est
    }
}

/// Offline smoothing of records in memory, whole: the [`Prepass`], then the
/// estimator run over every record recording its trace, then the backward
/// pass. One estimate per IMU sample, as [`Estimator::push`] gives them
/// (`altifuse replay --smooth` does the same streaming from a file).
pub fn smooth_records(records: &[Record], cfg: &Config) -> Vec<HeightEstimate> {
    let mut est = Prepass::over(records, cfg);
    let mut e = HeightEstimate::default();
    let mut out = Vec::new();
    for r in records {
        if est.push(r, &mut e) {
            out.push(e);
        }
    }
    // the trace has one entry per estimate by construction
    let smoothed = est.smooth(&mut out);
    debug_assert!(smoothed.is_some());
    out
}
