//! The step classifier as a consumer of the running daemon: it subscribes
//! to `vertical` and `estimate`, pairs the two samples of each IMU sample by
//! `header.seq`, runs [`StepClassifier`] and publishes its events on
//! `<prefix>/events` (see `altifuse steps` and docs/PIPELINE.md).
//!
//! Like a tap it is outside the replay flow control: when it is slower than
//! the stream it loses its own oldest samples (counted) and never blocks
//! the chain. Per sample: two copies out of shared memory, a ring store or
//! look-up, the classifier's `push`; nothing allocated, locked or logged.

use altifuse_pipeline::config::StepsConfig;
use altifuse_pipeline::events::StepEvent;
use altifuse_pipeline::transport::{
    is_eos, stop_requested, Inlet, Outlet, Transport, WaitOutcome, Waiter, ESTIMATE, EVENTS,
    VERTICAL,
};
use altifuse_pipeline::wire::{HeightEstimate, VerticalAccel};
use altifuse_stages::steps::{StepClassifier, StepConfig};
use anyhow::Context;

use super::stats::GapCounter;

/// The classifier for `[steps]`, `floor_height_m` overridden by `floor_override`.
pub fn build(steps: &StepsConfig, floor_override: Option<f64>) -> anyhow::Result<StepClassifier> {
    let cfg = StepConfig {
        floor_height_m: floor_override.or(steps.floor_height_m),
        landing_max_s: steps.landing_max_s,
        ..StepConfig::default()
    };
    StepClassifier::new(&cfg).map_err(|e| anyhow::anyhow!("{e}"))
}

/// The verticals received and not yet paired with their estimate, in a
/// fixed ring indexed by `imu_count` (dense: 1, 2, 3, … per IMU sample);
/// the slot's `seq` must match the estimate's, otherwise its vertical was lost.
pub struct Pairing {
    slots: Vec<VerticalAccel>,
    /// `seq` of the newest vertical stored.
    pub newest_seq: u64,
}

impl Pairing {
    /// `capacity` verticals may wait for their estimate (allocated once here).
    pub fn new(capacity: usize) -> Self {
        Self {
            slots: vec![VerticalAccel::default(); capacity.max(1)],
            newest_seq: 0,
        }
    }

    fn slot(&self, imu_count: u64) -> usize {
        (imu_count % self.slots.len() as u64) as usize
    }

    pub fn store(&mut self, v: &VerticalAccel) {
        let i = self.slot(v.header.imu_count);
        self.slots[i] = *v;
        self.newest_seq = v.header.seq;
    }

    /// The vertical of the same IMU sample as `e`, once (the slot is spent).
    pub fn take(&mut self, e: &HeightEstimate) -> Option<VerticalAccel> {
        let i = self.slot(e.header.imu_count);
        let v = self.slots[i];
        if v.header.seq == e.header.seq && v.header.seq != 0 {
            self.slots[i].header.seq = 0;
            Some(v)
        } else {
            None
        }
    }

    pub fn clear(&mut self) {
        for s in &mut self.slots {
            s.header.seq = 0;
        }
        self.newest_seq = 0;
    }
}

/// What a classifier run did.
#[derive(Debug, Clone, Copy, Default)]
pub struct ClassifierStats {
    /// Pairs fed to the classifier.
    pub classified: u64,
    pub events: u64,
    /// Samples missing from this consumer's own streams (lost here or upstream).
    pub lost_estimates: u64,
    pub lost_verticals: u64,
    /// Estimates whose vertical never arrived (skipped).
    pub unpaired: u64,
    /// Events that could not be published.
    pub publish_failed: u64,
    /// End-of-stream markers seen (replays that ended).
    pub ends: u64,
    /// Producer restarts seen (a stream counter going backwards).
    pub restarts: u64,
}

/// Options of [`classify`].
#[derive(Debug, Clone, Copy, Default)]
pub struct ClassifyOptions {
    pub floor_height_m: Option<f64>,
    /// Return after the first end-of-stream marker (a replay's end).
    pub exit_at_end: bool,
}

/// The classifier's ports: open them before the stream starts to miss nothing.
pub struct ClassifierPorts {
    vertical: Inlet<VerticalAccel>,
    estimate: Inlet<HeightEstimate>,
    events: Outlet<StepEvent>,
}

impl ClassifierPorts {
    /// Subscribes to `vertical` and `estimate` and opens the `events` publisher.
    pub fn open(t: &Transport) -> anyhow::Result<Self> {
        // the subscribers first: an event service subscriber sees a
        // publisher only once it can already be fed
        let vertical = t.subscriber(&VERTICAL)?;
        let estimate = t.subscriber(&ESTIMATE)?;
        let events = t.publisher(&EVENTS).context("publisher on events")?;
        Ok(Self {
            vertical,
            estimate,
            events,
        })
    }

    /// Publishers on the estimate service (0: the daemon is not there yet).
    pub fn estimate_publishers(&self) -> usize {
        self.estimate.publishers()
    }
}

/// Runs the classifier until a stop request (or the end of a replay with
/// `exit_at_end`), publishing every event and handing it to `on_event`
/// (which returns false to stop). An end-of-stream marker ends the
/// classifier's data (its pending transit is decided) and is forwarded on
/// `events` (`header.seq == EOS_SEQ`) so listeners know.
pub fn classify(
    ports: &mut ClassifierPorts,
    steps: &StepsConfig,
    ipc_buffer: usize,
    opts: ClassifyOptions,
    on_event: &mut dyn FnMut(&StepEvent) -> bool,
) -> anyhow::Result<ClassifierStats> {
    let mut classifier = build(steps, opts.floor_height_m)?;
    let waiter = Waiter::new(&[ports.vertical.fd(), ports.estimate.fd()])?;
    // an estimate trails its vertical by at most fuse's merge queue
    // (2 × subscriber_buffer) plus both subscriber buffers
    let mut pairs = Pairing::new(4 * ipc_buffer);
    let (mut gap_v, mut gap_e) = (GapCounter::default(), GapCounter::default());
    let mut st = ClassifierStats::default();
    let mut go_on = true;
    let ClassifierPorts {
        vertical,
        estimate,
        events,
    } = ports;

    let drain_verticals =
        |pairs: &mut Pairing, gap_v: &mut GapCounter, st: &mut ClassifierStats| {
            while let Some(v) = vertical.receive() {
                if is_eos(&v.header) {
                    continue;
                }
                let (missing, restarted) = gap_v.observe(v.header.imu_count);
                st.lost_verticals += missing;
                if restarted {
                    pairs.clear();
                }
                pairs.store(&v);
            }
        };

    'outer: while go_on && !stop_requested() {
        if waiter.wait(200) == WaitOutcome::Interrupted {
            continue;
        }
        vertical.clear_events();
        estimate.clear_events();
        drain_verticals(&mut pairs, &mut gap_v, &mut st);
        while let Some(e) = estimate.receive() {
            if is_eos(&e.header) {
                classifier.finish(&mut |ev: &StepEvent| {
                    publish(events, &mut st, &mut go_on, on_event, ev)
                });
                let end = StepEvent {
                    header: e.header,
                    ..StepEvent::default()
                };
                events.send(&end);
                st.ends += 1;
                if opts.exit_at_end {
                    break 'outer;
                }
                // a looping replay or a restarted acquire starts over
                classifier = build(steps, opts.floor_height_m)?;
                gap_e = GapCounter::default();
                gap_v = GapCounter::default();
                pairs.clear();
                continue;
            }
            let (missing, restarted) = gap_e.observe(e.header.imu_count);
            st.lost_estimates += missing;
            if restarted {
                st.restarts += 1;
                classifier = build(steps, opts.floor_height_m)?;
            }
            // its vertical was published before it: when newer than what
            // we hold, it is queued on the other inlet
            if e.header.seq > pairs.newest_seq {
                drain_verticals(&mut pairs, &mut gap_v, &mut st);
            }
            match pairs.take(&e) {
                Some(v) => {
                    st.classified += 1;
                    classifier.push(&e, &v, &mut |ev: &StepEvent| {
                        publish(events, &mut st, &mut go_on, on_event, ev)
                    });
                }
                None => st.unpaired += 1,
            }
            if !go_on {
                break 'outer;
            }
        }
    }
    Ok(st)
}

fn publish(
    events: &mut Outlet<StepEvent>,
    st: &mut ClassifierStats,
    go_on: &mut bool,
    on_event: &mut dyn FnMut(&StepEvent) -> bool,
    ev: &StepEvent,
) {
    st.events += 1;
    if !events.send(ev) {
        st.publish_failed += 1;
    }
    *go_on &= on_event(ev);
}

#[cfg(test)]
mod tests {
    use super::*;
    use altifuse_pipeline::wire::Header;

    fn v(seq: u64, imu: u64) -> VerticalAccel {
        VerticalAccel {
            header: Header {
                seq,
                imu_count: imu,
                ..Header::default()
            },
            ..VerticalAccel::default()
        }
    }

    fn e(seq: u64, imu: u64) -> HeightEstimate {
        HeightEstimate {
            header: Header {
                seq,
                imu_count: imu,
                ..Header::default()
            },
            ..HeightEstimate::default()
        }
    }

    #[test]
    fn floor_height_from_config_and_override() {
        let none = StepsConfig::default();
        let three = StepsConfig {
            floor_height_m: Some(3.0),
            ..StepsConfig::default()
        };
        assert_eq!(build(&none, None).unwrap().floor(), None);
        assert_eq!(build(&three, None).unwrap().floor(), Some(0));
        assert_eq!(build(&none, Some(3.0)).unwrap().floor(), Some(0));
        let e = build(&none, Some(-2.0)).unwrap_err().to_string();
        assert!(e.contains("floor_height_m"), "{e}");
    }

    #[test]
    fn the_config_default_is_the_classifier_default() {
        assert_eq!(
            StepsConfig::default().landing_max_s,
            StepConfig::default().landing_max_s
        );
        let off = StepsConfig {
            landing_max_s: 0.0,
            ..StepsConfig::default()
        };
        assert!(build(&off, None).is_ok());
    }

    #[test]
    fn pairs_by_seq_and_skips_the_lost() {
        let mut p = Pairing::new(4);
        p.store(&v(1, 1));
        p.store(&v(3, 2)); // a barometer sample was seq 2
        assert_eq!(p.take(&e(1, 1)).map(|x| x.header.seq), Some(1));
        assert!(p.take(&e(1, 1)).is_none(), "a slot pairs once");
        // vertical 3 (imu 3) lost; 5 (imu 4) arrives
        p.store(&v(5, 4));
        assert!(p.take(&e(4, 3)).is_none());
        assert_eq!(p.take(&e(3, 2)).map(|x| x.header.seq), Some(3));
        // a slot overwritten by a later lap is not paired with an old estimate
        p.store(&v(9, 8)); // same slot as imu 4
        assert!(p.take(&e(5, 4)).is_none());
        assert_eq!(p.take(&e(9, 8)).map(|x| x.header.seq), Some(9));
    }
}
