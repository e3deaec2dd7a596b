//! The step classifier on the real IPIN 2023 recordings (phone in the hand,
//! Samsung S7 / A5), through the whole chain, against the POSI landmarks'
//! floor labels: every floor change one transit of the right mode and
//! direction, between the landmarks that bracket it; none on flat walking.
//! The data must be there: a missing file fails the test.

mod steps_common;

use altifuse_pipeline::events::{EventMode, StepEvent};
use altifuse_pipeline::import::{import, Format};
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::Config;
use altifuse_stages::steps::StepConfig;
use steps_common::*;

const IPIN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/ipin2023/");

/// The chain's configuration for these tests: the defaults. (An earlier
/// filter's innovation gate locked the barometer out after the opening
/// phone motion and these tests had to open it; the gate now rejects only
/// jumps of the barometer series, and the defaults pass.)
fn chain_config() -> Config {
    Config::default()
}

struct Trial {
    events: Vec<StepEvent>,
    /// (t, floor) of every POSI landmark.
    landmarks: Vec<(f64, i32)>,
}

fn trial(file: &str) -> Trial {
    let path = format!("{IPIN}{file}");
    let imp = import(Format::Ipin, std::path::Path::new(&path))
        .unwrap_or_else(|e| panic!("real recording needed: {e}"));
    let landmarks = imp
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Landmark(l) => Some((l.t_s, l.floor)),
            _ => None,
        })
        .collect();
    let events = run_chain(&imp.records, &chain_config(), &StepConfig::default());
    assert_transits_disjoint(&events, file);
    Trial { events, landmarks }
}

impl Trial {
    /// Floor changes between consecutive landmarks: (t_before, t_after, up?).
    fn floor_changes(&self) -> Vec<(f64, f64, bool)> {
        self.landmarks
            .windows(2)
            .filter(|w| w[0].1 != w[1].1)
            .map(|w| (w[0].0, w[1].0, w[1].1 > w[0].1))
            .collect()
    }

    fn moving(&self) -> Vec<StepEvent> {
        transits_of(&self.events)
            .into_iter()
            .filter(|e| e.mode() != Some(EventMode::Other))
            .collect()
    }

    fn check(&self, file: &str, mode: EventMode) {
        let changes = self.floor_changes();
        let mv = self.moving();
        assert_eq!(
            mv.len(),
            changes.len(),
            "{file}: {} floor changes in POSI {changes:?}, transits: {}",
            changes.len(),
            describe(&self.events)
        );
        for (e, &(a, b, up)) in mv.iter().zip(&changes) {
            assert_eq!(e.mode(), Some(mode), "{file}: {}", describe(&self.events));
            assert_eq!(e.rise_m > 0.0, up, "{file}: {}", describe(&self.events));
            // Overlaps the time between the landmarks before and after the change.
            assert!(
                e.t_start_s < b && e.t_end_s > a,
                "{file}: transit {:.1}–{:.1} s outside the change {a:.1}–{b:.1} s",
                e.t_start_s,
                e.t_end_s
            );
            assert!(
                (1.5..8.0).contains(&e.rise_m.abs()),
                "{file}: {:+.2} m is not one or two storeys",
                e.rise_m
            );
        }
    }
}

#[test]
fn ipin_stairs_0_to_minus_2_twice() {
    let f = "T52r1_stairs_S7.txt";
    trial(f).check(f, EventMode::Stairs);
}

#[test]
fn ipin_stairs_with_mezzanine_eight_floor_changes() {
    let f = "T51r2_stairs_mezzanine_S7.txt";
    let t = trial(f);
    assert_eq!(t.floor_changes().len(), 8);
    t.check(f, EventMode::Stairs);
}

#[test]
fn ipin_elevator_four_rides() {
    let f = "T53r1_elevator_A5.txt";
    let t = trial(f);
    assert_eq!(t.floor_changes().len(), 4);
    t.check(f, EventMode::Elevator);
    for e in t.moving() {
        assert_eq!(e.steps, 0, "steps inside the lift: {}", describe(&t.events));
    }
}

#[test]
fn ipin_flat_walking_no_floor_change() {
    let f = "T21r1_flat_S7.txt";
    let t = trial(f);
    assert!(t.floor_changes().is_empty());
    assert!(t.moving().is_empty(), "{f}: {}", describe(&t.events));
    let steps = steps_of(&t.events);
    assert!(
        steps.len() > 50,
        "{f}: only {} steps while walking",
        steps.len()
    );
}

/// With floors counted, the smallest transit is half a floor: down to the
/// smallest floor height accepted (twice the plateau band), the transits of
/// every recording still partition time (the look back before a transit
/// stopped where the last one ended; transits used to overlap by up to 3 s,
/// and came out with no span when half a floor was below `near_m`).
#[test]
fn ipin_transits_never_overlap_at_any_floor_height() {
    for f in [
        "T21r1_flat_S7.txt",
        "T51r2_stairs_mezzanine_S7.txt",
        "T52r1_stairs_S7.txt",
        "T53r1_elevator_A5.txt",
    ] {
        let imp = import(Format::Ipin, std::path::Path::new(&format!("{IPIN}{f}")))
            .unwrap_or_else(|e| panic!("real recording needed: {e}"));
        for fh in [None, Some(0.8), Some(3.0)] {
            let cfg = StepConfig {
                floor_height_m: fh,
                ..StepConfig::default()
            };
            let events = run_chain(&imp.records, &chain_config(), &cfg);
            assert_transits_disjoint(&events, &format!("{f} floor height {fh:?}"));
        }
    }
}
