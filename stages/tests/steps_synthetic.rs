//! The step classifier on synthetic motion with known steps and transits.

mod steps_common;

use altifuse_pipeline::events::EventMode;
use altifuse_stages::steps::{StepClassifier, StepConfig, StepInput};
use altifuse_stages::Stage;
use steps_common::*;

const SEEDS: [u64; 3] = [1, 2, 3];

/// What a step's rise can be held to, given the fused height's quality: with a
/// phone-grade estimate every step is classified right; with an MTi-G-grade
/// one (0.1 m slow error, ~0.04 m over one step) a few level steps read as
/// stairs.
struct Grade {
    noise: Noise,
    /// Steps whose up/down/level is allowed to be wrong.
    wrong_max: usize,
    rise_tol_m: f64,
    /// A transit's height is the difference of two plateau levels averaged
    /// over seconds: measured over 40 seeds, RMS error 0.03 m (phone grade)
    /// and 0.12 m (MTi-G grade, max 0.30 m).
    transit_tol_m: f64,
}

const GRADES: [Grade; 2] = [
    Grade {
        noise: PHONE,
        wrong_max: 0,
        rise_tol_m: 0.05,
        transit_tol_m: 0.15,
    },
    Grade {
        noise: MTIG,
        wrong_max: 6,
        rise_tol_m: 0.15,
        transit_tol_m: 0.35,
    },
];

fn cfg() -> StepConfig {
    StepConfig::default()
}

#[test]
fn level_walk_gives_level_steps_and_no_transit() {
    for g in GRADES {
        for seed in SEEDS {
            let m = motion(&[Seg::Stand(8.0), Seg::Walk(40, 1.8, 0.0), Seg::Stand(8.0)]);
            let evs = classify(&cfg(), &inputs(&m, g.noise, seed));
            let steps = steps_of(&evs);
            let truth = m.steps.len() as i64;
            assert!(
                (steps.len() as i64 - truth).abs() <= 1,
                "seed {seed}: {} steps found, truth {truth}",
                steps.len()
            );
            let wrong = steps.len() - count_mode(&steps, EventMode::Level);
            assert!(
                wrong <= g.wrong_max,
                "seed {seed}: {wrong} level steps read as stairs"
            );
            assert!(
                transits_of(&evs).is_empty(),
                "seed {seed}: {}",
                describe(&evs)
            );
        }
    }
}

#[test]
fn staircase_up_and_down_every_step_and_two_transits() {
    // 3.42 m in 20 stairs, a landing of 3 level steps halfway, as the paper's experiment 2.
    let rise = 3.42 / 20.0;
    let segs = [
        Seg::Stand(8.0),
        Seg::Walk(10, 1.6, rise),
        Seg::Walk(3, 1.6, 0.0),
        Seg::Walk(10, 1.6, rise),
        Seg::Stand(10.0),
        Seg::Walk(10, 1.8, -rise),
        Seg::Walk(3, 1.8, 0.0),
        Seg::Walk(10, 1.8, -rise),
        Seg::Stand(10.0),
    ];
    for g in GRADES {
        for seed in SEEDS {
            let m = motion(&segs);
            let evs = classify(&cfg(), &inputs(&m, g.noise, seed));
            let steps = steps_of(&evs);
            let truth = m.steps.len() as i64;
            assert!(
                (steps.len() as i64 - truth).abs() <= 1,
                "seed {seed}: {} steps, truth {truth}",
                steps.len()
            );
            let up = count_mode(&steps, EventMode::Up) as i64;
            let down = count_mode(&steps, EventMode::Down) as i64;
            let tol = 1 + g.wrong_max as i64;
            assert!(
                (up - 20).abs() <= tol,
                "seed {seed}: {up} steps up, truth 20"
            );
            assert!(
                (down - 20).abs() <= tol,
                "seed {seed}: {down} steps down, truth 20"
            );
            // A step straddling the start or end of a flight rises by part of a stair.
            let whole = |s: &&altifuse_pipeline::events::StepEvent| {
                !m.boundaries
                    .iter()
                    .any(|&b| s.t_start_s - 0.1 < b && b < s.t_end_s + 0.1)
            };
            for s in steps
                .iter()
                .filter(|s| s.mode() != Some(EventMode::Level))
                .filter(whole)
            {
                assert!(
                    (s.rise_m.abs() - rise).abs() < g.rise_tol_m,
                    "seed {seed}: a stair of {:.3} m, truth {rise:.3}",
                    s.rise_m
                );
            }
            let tr = transits_of(&evs);
            assert_eq!(tr.len(), 2, "seed {seed}: {}", describe(&evs));
            assert_eq!(count_mode(&tr, EventMode::Stairs), 2, "{}", describe(&evs));
            let tol = g.transit_tol_m;
            assert!((tr[0].rise_m - 3.42).abs() < tol, "{}", describe(&evs));
            assert!((tr[1].rise_m + 3.42).abs() < tol, "{}", describe(&evs));
            assert!(tr[0].steps >= 19, "{}", describe(&evs));
        }
    }
}

#[test]
fn elevator_rides_are_elevator_transits_without_steps() {
    let segs = [
        Seg::Stand(8.0),
        Seg::Elevator(7.0, 1.5, 1.5),
        Seg::Stand(10.0),
        Seg::Elevator(-10.5, 2.0, 2.0),
        Seg::Stand(10.0),
        Seg::Elevator(3.5, 1.0, 1.0),
        Seg::Stand(10.0),
    ];
    for g in GRADES {
        for seed in SEEDS {
            let m = motion(&segs);
            let evs = classify(&cfg(), &inputs(&m, g.noise, seed));
            assert!(steps_of(&evs).is_empty(), "seed {seed}: steps in a lift");
            let tr = transits_of(&evs);
            assert_eq!(tr.len(), 3, "seed {seed}: {}", describe(&evs));
            for (e, want) in tr.iter().zip([7.0, -10.5, 3.5]) {
                assert_eq!(e.mode(), Some(EventMode::Elevator), "{}", describe(&evs));
                assert!(
                    (e.rise_m - want).abs() < g.transit_tol_m,
                    "{}",
                    describe(&evs)
                );
            }
        }
    }
}

#[test]
fn squats_are_neither_steps_nor_floor_changes() {
    let c = StepConfig {
        floor_height_m: Some(3.42),
        ..cfg()
    };
    for noise in [PHONE, MTIG] {
        for seed in SEEDS {
            let m = motion(&[Seg::Stand(8.0), Seg::Squats(5, 0.45, 2.5), Seg::Stand(8.0)]);
            let evs = classify(&c, &inputs(&m, noise, seed));
            assert!(
                steps_of(&evs).is_empty(),
                "seed {seed}: squats counted as steps"
            );
            for e in transits_of(&evs) {
                assert_eq!(e.mode(), Some(EventMode::Other), "{}", describe(&evs));
                assert_eq!(e.floor_change, 0);
                // Far below a floor (a split excursion measures from a mid-squat plateau).
                assert!(e.rise_m.abs() < 0.5, "{}", describe(&evs));
            }
            // Reported as `other` excursions: one, or two when a plateau is
            // confirmed between squats (the band, 0.4 m, holds a 0.45 m squat's middle).
            let others = count_mode(&evs, EventMode::Other);
            assert!(
                (1..=2).contains(&others),
                "seed {seed}: the squats should be one or two `other` excursions: {}",
                describe(&evs)
            );
        }
    }
}

#[test]
fn lifting_the_device_is_other() {
    let segs = [
        Seg::Stand(8.0),
        Seg::Lift(0.5, 0.8),
        Seg::Stand(2.0),
        Seg::Lift(-0.5, 0.8),
        Seg::Stand(8.0),
        Seg::Lift(2.0, 1.5),
        Seg::Stand(8.0),
        Seg::Lift(-2.0, 1.5),
        Seg::Stand(8.0),
    ];
    for seed in SEEDS {
        let m = motion(&segs);
        let evs = classify(&cfg(), &inputs(&m, PHONE, seed));
        let tr = transits_of(&evs);
        assert!(!tr.is_empty(), "seed {seed}: the lifts went unseen");
        assert_eq!(
            count_mode(&tr, EventMode::Other),
            tr.len(),
            "seed {seed}: {}",
            describe(&evs)
        );
        assert!(steps_of(&evs).is_empty());
    }
}

#[test]
fn floor_counter_follows_stairs_and_lift() {
    let c = StepConfig {
        floor_height_m: Some(3.5),
        ..cfg()
    };
    let segs = [
        Seg::Stand(8.0),
        Seg::Walk(20, 1.7, 3.5 / 20.0),
        Seg::Walk(14, 1.7, 0.0),
        Seg::Walk(20, 1.7, 3.5 / 20.0),
        Seg::Stand(10.0),
        Seg::Elevator(-10.5, 1.5, 1.5),
        Seg::Stand(10.0),
        Seg::Squats(3, 0.45, 2.5),
        Seg::Stand(10.0),
    ];
    for seed in SEEDS {
        let m = motion(&segs);
        let inp = inputs(&m, PHONE, seed);
        let mut k = StepClassifier::new(&c).unwrap();
        let mut evs = Vec::new();
        for (e, v) in &inp {
            k.push(e, v, &mut |ev| evs.push(*ev));
        }
        k.finish(&mut |ev| evs.push(*ev));
        let floors: Vec<i32> = transits_of(&evs)
            .iter()
            .filter(|e| e.floor_change != 0)
            .map(|e| e.floor)
            .collect();
        // 14 level steps between the flights: 8 s on the floor between, so two transits.
        assert_eq!(floors, [1, 2, -1], "seed {seed}: {}", describe(&evs));
        assert_eq!(k.floor(), Some(-1));
    }
    assert_eq!(StepClassifier::new(&cfg()).unwrap().floor(), None);
}

#[test]
fn long_noisy_rest_invents_nothing() {
    let noisy = Noise {
        height_m: 0.12,
        accel_mps2: 0.3,
        velocity_mps: 0.1,
    };
    for seed in SEEDS {
        let m = motion(&[Seg::Stand(600.0)]);
        let evs = classify(&cfg(), &inputs(&m, noisy, seed));
        assert!(
            evs.is_empty(),
            "seed {seed}: {} events: {}",
            evs.len(),
            describe(&evs)
        );
    }
}

#[test]
fn transit_still_settling_at_the_end_is_decided_by_finish() {
    let m = motion(&[
        Seg::Stand(8.0),
        Seg::Elevator(6.0, 1.5, 1.5),
        Seg::Stand(2.0),
    ]);
    let inp = inputs(&m, PHONE, 7);
    let mut k = StepClassifier::new(&cfg()).unwrap();
    let mut evs = Vec::new();
    for (e, v) in &inp {
        k.push(e, v, &mut |ev| evs.push(*ev));
    }
    assert!(transits_of(&evs).is_empty(), "not settled yet");
    k.finish(&mut |ev| evs.push(*ev));
    let tr = transits_of(&evs);
    assert_eq!(tr.len(), 1, "{}", describe(&evs));
    assert_eq!(tr[0].mode(), Some(EventMode::Elevator));
    assert!((tr[0].rise_m - 6.0).abs() < 0.2, "{}", describe(&evs));
}

#[test]
fn bad_samples_are_skipped_not_fatal() {
    let m = motion(&[Seg::Stand(8.0), Seg::Walk(30, 1.8, 0.0), Seg::Stand(8.0)]);
    let inp = inputs(&m, PHONE, 4);
    let clean = classify(&cfg(), &inp);
    let mut k = StepClassifier::new(&cfg()).unwrap();
    let mut evs = Vec::new();
    for (i, (e, v)) in inp.iter().enumerate() {
        if i % 997 == 5 {
            let mut bad = *e;
            bad.height_m = f64::NAN;
            k.push(&bad, v, &mut |ev| evs.push(*ev));
            let mut back = *e;
            back.header.sensor_time_s -= 3.0;
            k.push(&back, v, &mut |ev| evs.push(*ev));
        }
        k.push(e, v, &mut |ev| evs.push(*ev));
    }
    k.finish(&mut |ev| evs.push(*ev));
    assert_eq!(
        k.skipped(),
        2 * inp.iter().enumerate().filter(|(i, _)| i % 997 == 5).count() as u64
    );
    assert_eq!(steps_of(&evs).len(), steps_of(&clean).len());
}

#[test]
fn stage_contract_gives_the_same_events() {
    let rise = 3.42 / 20.0;
    let m = motion(&[Seg::Stand(8.0), Seg::Walk(20, 1.7, rise), Seg::Stand(8.0)]);
    let inp = inputs(&m, PHONE, 5);
    let direct: Vec<_> = {
        let mut k = StepClassifier::new(&cfg()).unwrap();
        let mut v = Vec::new();
        for (e, va) in &inp {
            k.push(e, va, &mut |ev| v.push(*ev));
        }
        v
    };
    let mut k = StepClassifier::new(&cfg()).unwrap();
    let mut batch = Default::default();
    let mut staged = Vec::new();
    for (e, va) in &inp {
        let input = StepInput {
            estimate: *e,
            vertical: *va,
        };
        if k.process(&input, &mut batch) {
            staged.extend_from_slice(batch.as_slice());
        }
    }
    assert!(!direct.is_empty());
    assert_eq!(direct, staged);
}

#[test]
fn config_errors_name_the_key() {
    let bad = StepConfig {
        settle_s: 0.0,
        ..cfg()
    };
    let e = StepClassifier::new(&bad).unwrap_err();
    assert_eq!(e.key, "settle_s");
    assert!(e.to_string().contains("settle_s"));
    let bad = StepConfig {
        step_interval_max_s: 0.2,
        ..cfg()
    };
    assert_eq!(
        StepClassifier::new(&bad).unwrap_err().key,
        "step_interval_max_s"
    );
    let bad = StepConfig {
        bout_min_peaks: 20,
        ..cfg()
    };
    assert_eq!(StepClassifier::new(&bad).unwrap_err().key, "bout_min_peaks");
    let bad = StepConfig {
        floor_height_m: Some(-3.0),
        ..cfg()
    };
    assert_eq!(StepClassifier::new(&bad).unwrap_err().key, "floor_height_m");
    // Half a floor below the plateau band is not a transit that can be told.
    // The config's bound is the classifier's.
    let least = altifuse_pipeline::config::MIN_FLOOR_HEIGHT_M;
    for (fh, ok) in [
        (0.1, false),
        (least - 1e-9, false),
        (least, true),
        (3.0, true),
    ] {
        let c = StepConfig {
            floor_height_m: Some(fh),
            ..cfg()
        };
        match StepClassifier::new(&c) {
            Ok(_) => assert!(ok, "floor height {fh} accepted"),
            Err(e) => {
                assert!(!ok, "floor height {fh} refused: {}", e.problem);
                assert_eq!(e.key, "floor_height_m");
                assert!(e.problem.contains("plateau_band_m"), "{}", e.problem);
            }
        }
    }
    let bad = StepConfig {
        transit_min_rise_m: Some(0.2),
        ..cfg()
    };
    assert_eq!(
        StepClassifier::new(&bad).unwrap_err().key,
        "transit_min_rise_m"
    );
    for v in [-1.0, f64::NAN] {
        let bad = StepConfig {
            landing_max_s: v,
            ..cfg()
        };
        assert_eq!(StepClassifier::new(&bad).unwrap_err().key, "landing_max_s");
    }
    // 0 turns merging off and is valid.
    assert!(StepClassifier::new(&StepConfig {
        landing_max_s: 0.0,
        ..cfg()
    })
    .is_ok());
    assert_eq!(
        StepConfig {
            floor_height_m: Some(3.0),
            ..cfg()
        }
        .min_rise_m(),
        1.5
    );
}

#[test]
fn without_a_barometer_heights_are_not_trusted() {
    // The estimator's height std grows without a barometer: a climb then is
    // neither stairs steps nor a transit, the steps are still counted.
    let rise = 3.42 / 20.0;
    let m = motion(&[Seg::Stand(8.0), Seg::Walk(20, 1.7, rise), Seg::Stand(10.0)]);
    let mut inp = inputs(&m, PHONE, 11);
    for (e, _) in inp.iter_mut() {
        e.height_std_m = 3.0;
    }
    let evs = classify(&cfg(), &inp);
    let steps = steps_of(&evs);
    assert!(
        (steps.len() as i64 - 20).abs() <= 1,
        "{} steps",
        steps.len()
    );
    assert!(steps
        .iter()
        .all(|s| s.mode() == Some(EventMode::Level) && s.rise_m.is_nan()));
    assert!(transits_of(&evs).is_empty(), "{}", describe(&evs));
}

/// A barometer too noisy to resolve a stair (the MTi-G's: the fused height's
/// std 0.2 m) whose fused height stalls for 6 s mid-flight and then catches
/// up: the steps' rises come from the velocity, every stair is counted, and
/// the climbing steps keep the stall from being taken for a floor (one
/// transit, not two).
#[test]
fn a_height_that_cannot_see_the_stairs_and_stalls_mid_flight() {
    let rise = 3.42 / 20.0;
    let m = motion(&[
        Seg::Stand(8.0),
        Seg::Walk(20, 1.6, rise),
        Seg::Walk(3, 1.6, 0.0),
        Seg::Stand(10.0),
    ]);
    let (t_a, t_b, catch_up) = (11.0, 17.0, 2.0);
    let h_at = |t: f64| {
        let i = ((t * FS) as usize).min(m.h.len() - 1);
        m.h[i]
    };
    for seed in SEEDS {
        let mut inp = inputs(&m, PHONE, seed);
        for (e, _) in inp.iter_mut() {
            let t = e.header.sensor_time_s;
            e.height_std_m = 0.2;
            if (t_a..t_b).contains(&t) {
                e.height_m = h_at(t_a);
            } else if (t_b..t_b + catch_up).contains(&t) {
                let u = (t - t_b) / catch_up;
                e.height_m = (1.0 - u) * h_at(t_a) + u * e.height_m;
            }
        }
        let evs = classify(&cfg(), &inp);
        let steps = steps_of(&evs);
        let up = count_mode(&steps, EventMode::Up) as i64;
        assert!((up - 20).abs() <= 1, "seed {seed}: {up} steps up of 20");
        let tr = transits_of(&evs);
        assert_eq!(tr.len(), 1, "seed {seed}: {}", describe(&evs));
        assert_eq!(tr[0].mode(), Some(EventMode::Stairs));
        assert!((tr[0].rise_m - 3.42).abs() < 0.2, "{}", describe(&evs));
    }
}

/// Two flights of 10 stairs with a pause on the landing long enough for the
/// height to settle there (`settle_s`) but shorter than `landing_max_s`:
/// one stairs transit of the whole floor (issue 6: a contiguous change of
/// height), published within `landing_max_s` (+1 s) of its arrival; with
/// merging off, the two half-flights. The flight back down right after
/// (the other way) stays its own transit.
#[test]
fn two_flights_with_a_pause_on_the_landing_are_one_transit() {
    let rise = 3.4 / 20.0;
    let segs = [
        Seg::Stand(8.0),
        Seg::Walk(10, 1.7, rise),
        Seg::Walk(3, 1.7, 0.0),
        Seg::Stand(3.5), // 5.3 s on the landing
        Seg::Walk(10, 1.7, rise),
        Seg::Stand(7.0),
        Seg::Walk(10, 1.7, -rise),
        Seg::Stand(12.0),
    ];
    for g in GRADES {
        for seed in SEEDS {
            let m = motion(&segs);
            let inp = inputs(&m, g.noise, seed);
            let evs = classify(&cfg(), &inp);
            let tr: Vec<_> = transits_of(&evs)
                .into_iter()
                .filter(|e| e.mode() != Some(EventMode::Other))
                .collect();
            let rises: Vec<f64> = tr.iter().map(|e| e.rise_m).collect();
            assert_eq!(tr.len(), 2, "seed {seed}: {}", describe(&evs));
            assert!(tr.iter().all(|e| e.mode() == Some(EventMode::Stairs)));
            assert!(
                (rises[0] - 3.4).abs() < g.transit_tol_m
                    && (rises[1] + 1.7).abs() < g.transit_tol_m,
                "seed {seed}: {}",
                describe(&evs)
            );
            // Starts at the first flight, ends with the second.
            let (first_up, last_up) = (m.boundaries[1], m.boundaries[5]);
            assert!(
                (tr[0].t_start_s - first_up).abs() < 1.5 && (tr[0].t_end_s - last_up).abs() < 1.5,
                "seed {seed}: {:.1}–{:.1} s, flights {first_up:.1}–{last_up:.1} s",
                tr[0].t_start_s,
                tr[0].t_end_s
            );
            assert!(tr[0].steps >= 20, "seed {seed}: {} steps", tr[0].steps);
            // The delay is bounded: published by landing_max_s after the arrival.
            let published = tr[0].header.sensor_time_s;
            assert!(
                published <= tr[0].t_end_s + cfg().landing_max_s + 1.0,
                "seed {seed}: published at {published:.1} s for an arrival at {:.1} s",
                tr[0].t_end_s
            );

            let apart = StepConfig {
                landing_max_s: 0.0,
                ..cfg()
            };
            let evs = classify(&apart, &inp);
            let n = transits_of(&evs)
                .iter()
                .filter(|e| e.mode() == Some(EventMode::Stairs))
                .count();
            assert_eq!(n, 3, "seed {seed}, merging off: {}", describe(&evs));
        }
    }
}

/// Squats on the landing: the height did not stay at one level between the
/// flights, so they stay two transits even when the pause is within a
/// (here generous) `landing_max_s`; without the squats the same pause merges.
#[test]
fn an_excursion_on_the_landing_keeps_the_flights_apart() {
    let rise = 3.4 / 20.0;
    let c = StepConfig {
        landing_max_s: 40.0,
        ..cfg()
    };
    let with_squats = |squats: bool| {
        let mut segs = vec![Seg::Stand(8.0), Seg::Walk(10, 1.7, rise), Seg::Stand(7.0)];
        if squats {
            segs.push(Seg::Squats(3, 0.45, 2.5));
        } else {
            segs.push(Seg::Stand(7.5));
        }
        segs.extend([Seg::Stand(7.0), Seg::Walk(10, 1.7, rise), Seg::Stand(12.0)]);
        motion(&segs)
    };
    for seed in SEEDS {
        for squats in [true, false] {
            let evs = classify(&c, &inputs(&with_squats(squats), PHONE, seed));
            let stairs: Vec<f64> = transits_of(&evs)
                .iter()
                .filter(|e| e.mode() == Some(EventMode::Stairs))
                .map(|e| e.rise_m)
                .collect();
            let want = if squats { 2 } else { 1 };
            assert_eq!(stairs.len(), want, "seed {seed}: {}", describe(&evs));
            let total: f64 = stairs.iter().sum();
            assert!((total - 3.4).abs() < 0.2, "seed {seed}: {}", describe(&evs));
            for e in transits_of(&evs) {
                if e.mode() == Some(EventMode::Other) {
                    assert!(e.rise_m.abs() < 0.5, "seed {seed}: {}", describe(&evs));
                }
            }
        }
    }
}

/// A lift stopping on the way the same direction: every ride its own
/// elevator transit, never merged (nor held) whatever `landing_max_s`.
#[test]
fn lift_rides_the_same_way_are_never_merged() {
    let c = StepConfig {
        landing_max_s: 40.0,
        ..cfg()
    };
    let m = motion(&[
        Seg::Stand(8.0),
        Seg::Elevator(7.0, 1.5, 1.5),
        Seg::Stand(7.0),
        Seg::Elevator(7.0, 1.5, 1.5),
        Seg::Stand(10.0),
    ]);
    for seed in SEEDS {
        let evs = classify(&c, &inputs(&m, PHONE, seed));
        let tr = transits_of(&evs);
        assert_eq!(tr.len(), 2, "seed {seed}: {}", describe(&evs));
        for e in &tr {
            assert_eq!(e.mode(), Some(EventMode::Elevator), "{}", describe(&evs));
            assert!(
                (e.rise_m - 7.0).abs() < 0.2,
                "seed {seed}: {}",
                describe(&evs)
            );
        }
    }
}

/// Two lift rides with a short walk between them (out of one lift, into the
/// next: under `settle_s`, so the floor between never settles): walking has
/// no place in a ride and is too sparse for stairs, so the walk is a floor
/// between two rides, each its own elevator transit.
#[test]
fn rides_separated_by_a_short_walk_are_two_elevator_transits() {
    let m = motion(&[
        Seg::Stand(8.0),
        Seg::Elevator(7.0, 1.5, 1.5),
        Seg::Walk(5, 1.8, 0.0),
        Seg::Elevator(3.5, 1.0, 1.0),
        Seg::Stand(10.0),
    ]);
    for g in GRADES {
        for seed in SEEDS {
            let evs = classify(&cfg(), &inputs(&m, g.noise, seed));
            let tr = transits_of(&evs);
            assert_eq!(tr.len(), 2, "seed {seed}: {}", describe(&evs));
            for (e, want) in tr.iter().zip([7.0, 3.5]) {
                assert_eq!(e.mode(), Some(EventMode::Elevator), "{}", describe(&evs));
                assert!(
                    (e.rise_m - want).abs() < g.transit_tol_m,
                    "seed {seed}: {}",
                    describe(&evs)
                );
            }
        }
    }
}

/// Walking into the lift, the ride, walking out, with a fused velocity that
/// shows nothing (at a low IMU rate with the phone in a pocket it is too
/// poor to show the cruise): the ride is judged from the height's course
/// and the acceleration over the ride itself, and is an elevator transit.
#[test]
fn a_ride_is_judged_from_the_height_not_the_fused_velocity() {
    let m = motion(&[
        Seg::Stand(8.0),
        Seg::Walk(6, 1.8, 0.0),
        Seg::Elevator(-7.0, 1.5, 1.5),
        Seg::Walk(6, 1.8, 0.0),
        Seg::Stand(10.0),
    ]);
    for g in GRADES {
        for seed in SEEDS {
            let mut inp = inputs(&m, g.noise, seed);
            for (e, _) in &mut inp {
                e.velocity_mps = 0.0;
            }
            let evs = classify(&cfg(), &inp);
            let tr = transits_of(&evs);
            assert_eq!(tr.len(), 1, "seed {seed}: {}", describe(&evs));
            assert_eq!(
                tr[0].mode(),
                Some(EventMode::Elevator),
                "{}",
                describe(&evs)
            );
            assert!(
                (tr[0].rise_m + 7.0).abs() < g.transit_tol_m,
                "seed {seed}: {}",
                describe(&evs)
            );
        }
    }
}
