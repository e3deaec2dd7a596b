//! The step classifier (issue 6): an extra consumer of the fused estimate
//! that reports what a person did vertically.
//!
//! - Steps: footfall peaks of the band-limited acceleration (1–3.3 Hz, with
//!   hysteresis and a minimum interval) that come in a rhythmic bout; each is
//!   classified up / down / level by its rise between two footfalls (same
//!   gait phase; a stair: ~0.15–0.20 m): the fused height's change and the
//!   fused velocity's integral over the step, weighted by their variances
//!   (a 1 m barometer's height cannot resolve a stair, its velocity can).
//! - Transits: a contiguous change of height between two plateaus, as
//!   stairs (steps present), elevator (no steps, smooth acceleration, a
//!   constant-speed cruise; a lift, or an escalator stood on) or other
//!   (nothing of either, or an excursion that came back: squats, lifting the
//!   device). Rides with short walks between them are split at the walks. With a floor height set, a
//!   floor counter.
//!
//! Pure: a value fed one sample at a time; nothing allocated, locked or
//! logged per sample (the two histories are allocated in [`StepClassifier::new`]).

pub mod config;
pub mod detector;
pub mod smooth;
pub mod transit;

use altifuse_pipeline::events::{EventMode, StepEvent};
use altifuse_pipeline::wire::{Header, HeightEstimate, VerticalAccel};

pub use config::{StepConfig, StepConfigError, StepSignal};
pub use detector::{Level, Step, StepDetector};
pub use smooth::{SmoothedStep, StepSmoother};
pub use transit::TransitDetector;

use crate::Stage;

/// Steps and transits from the fused estimate and the vertical acceleration.
#[derive(Debug, Clone)]
pub struct StepClassifier {
    step_rise_min: f64,
    gap_s: f64,
    max_height_std: f64,
    counting_floors: bool,
    detector: StepDetector,
    smoother: StepSmoother,
    transits: TransitDetector,
    last_t: Option<f64>,
    /// Running integral of the fused vertical velocity, m (only its
    /// differences over a step are used), and the last velocity.
    travel_m: f64,
    last_v: f64,
    steps: u64,
    skipped: u64,
}

impl StepClassifier {
    pub fn new(cfg: &StepConfig) -> Result<Self, StepConfigError> {
        cfg.validate()?;
        Ok(Self {
            step_rise_min: cfg.step_rise_min_m,
            gap_s: cfg.gap_s,
            max_height_std: cfg.max_height_std_m,
            counting_floors: cfg.floor_height_m.is_some(),
            detector: StepDetector::new(cfg),
            smoother: StepSmoother::new(cfg.step_interval_max_s),
            transits: TransitDetector::new(cfg),
            last_t: None,
            travel_m: 0.0,
            last_v: 0.0,
            steps: 0,
            skipped: 0,
        })
    }

    /// One IMU sample: the fused estimate and the vertical acceleration of
    /// the same sample. Calls `emit` for every event decided by it (a few at
    /// most; a transit is decided `settle_s` after the height settles, a
    /// stairs transit up to `landing_max_s` after its arrival: see `transit`).
    pub fn push(
        &mut self,
        est: &HeightEstimate,
        vertical: &VerticalAccel,
        emit: &mut impl FnMut(&StepEvent),
    ) {
        let t = est.header.sensor_time_s;
        let accel = self
            .detector
            .pick(vertical.accel_up_mps2, vertical.specific_force_norm_mps2);
        if !(t.is_finite()
            && est.height_m.is_finite()
            && est.velocity_mps.is_finite()
            && accel.is_finite())
        {
            self.skipped += 1;
            return;
        }
        let mut dt = match self.last_t {
            Some(l) if t < l => {
                self.skipped += 1;
                return;
            }
            Some(l) => t - l,
            None => 0.0,
        };
        self.last_t = Some(t);
        if dt > self.gap_s {
            self.detector.reset();
            dt = 0.0;
        }
        let header = est.header;
        let floor = self.floor_now();
        // NaN height std is as untrusted as a large one.
        let trusted = est.height_std_m <= self.max_height_std;
        let (rise_min, steps, transits) = (self.step_rise_min, &mut self.steps, &mut self.transits);
        let mut release = |s: SmoothedStep| {
            let ev = step_event(&s, rise_min, header, floor);
            *steps += 1;
            transits.record_step(s.step.t_end_s, step_dir(&ev), s.step.height_blind());
            emit(&ev);
        };
        let smoother = &mut self.smoother;
        // The velocity integral, for the step's rise (see `detector::Level`).
        self.travel_m += 0.5 * (self.last_v + est.velocity_mps) * dt;
        self.last_v = est.velocity_mps;
        // An untrusted height (no barometer) has an uncorrected velocity
        // too: the rise of every step touching it is NaN.
        let level = if trusted {
            Level {
                height_m: est.height_m,
                travel_m: self.travel_m,
                height_std_m: est.height_std_m,
            }
        } else {
            Level::UNKNOWN
        };
        self.detector.push(t, dt, accel, level, &mut |s: Step| {
            smoother.push(s, &mut release)
        });
        self.smoother.tick(t, &mut release);
        if !trusted {
            self.transits.suspend(&mut |mut ev: StepEvent| {
                ev.header = header;
                emit(&ev);
            });
            return;
        }
        let signal = self.detector.signal();
        self.transits.push(
            t,
            dt,
            est.height_m,
            est.velocity_mps,
            signal,
            &mut |mut ev: StepEvent| {
                ev.header = header;
                emit(&ev);
            },
        );
    }

    /// End of the data: decides a transit that has arrived but not yet settled.
    pub fn finish(&mut self, emit: &mut impl FnMut(&StepEvent)) {
        let floor = self.floor_now();
        let (steps, transits) = (&mut self.steps, &mut self.transits);
        let header = Header {
            sensor_time_s: self.last_t.unwrap_or(0.0),
            ..Default::default()
        };
        let rise_min = self.step_rise_min;
        self.smoother.flush(&mut |s: SmoothedStep| {
            let ev = step_event(&s, rise_min, header, floor);
            *steps += 1;
            transits.record_step(s.step.t_end_s, step_dir(&ev), s.step.height_blind());
            emit(&ev);
        });
        self.transits.finish(&mut |ev: StepEvent| emit(&ev));
    }

    /// The floor counted from 0 at the start, when a floor height is set.
    pub fn floor(&self) -> Option<i32> {
        self.counting_floors.then(|| self.transits.floor())
    }

    fn floor_now(&self) -> i32 {
        self.transits.floor()
    }

    /// Steps reported so far.
    pub fn step_count(&self) -> u64 {
        self.steps
    }

    /// Samples ignored (non-finite values, time going backwards).
    pub fn skipped(&self) -> u64 {
        self.skipped
    }
}

/// A released step as an event: up / down / level by its median rise.
fn step_event(s: &SmoothedStep, rise_min: f64, header: Header, floor: i32) -> StepEvent {
    // NaN (height not trusted) compares false both ways: level.
    let mode = if s.rise_m > rise_min {
        EventMode::Up
    } else if s.rise_m < -rise_min {
        EventMode::Down
    } else {
        EventMode::Level
    };
    let mut ev = StepEvent::new(mode, s.step.t_start_s, s.step.t_end_s, s.rise_m);
    ev.header = header;
    ev.floor = floor;
    ev
}

fn step_dir(ev: &StepEvent) -> i8 {
    match ev.mode() {
        Some(EventMode::Up) => 1,
        Some(EventMode::Down) => -1,
        _ => 0,
    }
}

/// Input of the classifier as a [`Stage`]: the two values of one IMU sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepInput {
    pub estimate: HeightEstimate,
    pub vertical: VerticalAccel,
}

/// Most events one sample can decide: a bout's first steps at once (at most
/// `MAX_BOUT_PEAKS`), plus a held transit, a transit (or the rides it was
/// split into at walking bouts, at most 4) and an excursion before and
/// after it.
pub const MAX_EVENTS_PER_SAMPLE: usize = 16;

/// The events decided by one sample, in a fixed-size buffer.
#[derive(Debug, Clone, Copy)]
pub struct EventBatch {
    len: usize,
    events: [StepEvent; MAX_EVENTS_PER_SAMPLE],
}

impl Default for EventBatch {
    fn default() -> Self {
        Self {
            len: 0,
            events: [StepEvent::default(); MAX_EVENTS_PER_SAMPLE],
        }
    }
}

impl EventBatch {
    pub fn as_slice(&self) -> &[StepEvent] {
        &self.events[..self.len]
    }

    pub fn clear(&mut self) {
        self.len = 0;
    }

    fn push(&mut self, e: &StepEvent) {
        // Bounded by construction (≤ bout_min_peaks steps, ≤ 7 transits).
        if self.len < MAX_EVENTS_PER_SAMPLE {
            self.events[self.len] = *e;
            self.len += 1;
        }
    }
}

impl Stage for StepClassifier {
    type Input = StepInput;
    type Output = EventBatch;

    fn process(&mut self, input: &StepInput, out: &mut EventBatch) -> bool {
        out.clear();
        self.push(&input.estimate, &input.vertical, &mut |e| out.push(e));
        out.len > 0
    }
}
