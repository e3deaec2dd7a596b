//! A late barometer (`filter.baro_delay_s`, see `fuse::delay`): the
//! simulator's recordings with the worn barometer's samples stamped later
//! than the pressure they measured, as Apple's altimeter output is, against
//! the simulator's truth; and the filter behind the output predictor is the
//! filter on the barometer's samples moved back to their time.

use altifuse_pipeline::import::baro_earlier;
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::wire::HeightEstimate;
use altifuse_pipeline::Config;
use altifuse_stages::estimator::smooth_records;
use altifuse_stages::eval::{score, std_check, truth_of, Score, StdCheck};
use altifuse_stages::sim::{Scenario, SensorKind, SimSpec, Simulator};
use altifuse_stages::Estimator;

mod steps_common;

const DELAY_S: f64 = 3.0;

fn simulated(scenario: Scenario, sensor: SensorKind, seed: u64) -> Vec<Record> {
    Simulator::new(&SimSpec::new(scenario, sensor, seed))
        .expect("valid spec")
        .collect()
}

/// The recording with the worn barometer's samples `delay_s` late.
fn late(records: &[Record], delay_s: f64) -> Vec<Record> {
    let mut r = records.to_vec();
    baro_earlier(&mut r, -delay_s);
    r
}

fn estimates(records: &[Record], cfg: &Config) -> Vec<HeightEstimate> {
    let mut est = Estimator::new(cfg);
    let mut e = HeightEstimate::default();
    let mut out = Vec::new();
    for r in records {
        if est.push(r, &mut e) {
            out.push(e);
        }
    }
    out
}

fn scored(records: &[Record], est: &[HeightEstimate]) -> (Score, StdCheck) {
    scored_after(records, est, 5.0 + DELAY_S)
}

fn scored_after(records: &[Record], est: &[HeightEstimate], warmup_s: f64) -> (Score, StdCheck) {
    let truth = truth_of(records);
    let t: Vec<f64> = est.iter().map(|e| e.header.sensor_time_s).collect();
    let h: Vec<f64> = est.iter().map(|e| e.height_m).collect();
    let sd: Vec<f64> = est.iter().map(|e| e.height_std_m).collect();
    let sc = score(&truth, &t, &h, warmup_s).expect("scored");
    let sd = std_check(&truth, &t, &h, &sd, warmup_s, sc.mean_offset_m).expect("scored");
    (sc, sd)
}

fn delayed(delay_s: f64) -> Config {
    let mut cfg = Config::default();
    cfg.filter.baro_delay_s = delay_s;
    cfg
}

/// Scored after 5 s and the delay: until the filter behind has had 5 s of
/// barometer, the estimate is the IMU's alone, carried from an unknown
/// velocity and bias (its stated std says so: 1–3 m on the MTi-G).
/// Measured (seeds 1–3, RMS, m): phone elevator 0.067 0.059 0.076, stairs
/// 0.093 0.073 0.082, lift 0.072 0.046 0.087 with the delay set, against
/// 2.25–2.65, 0.49–0.51, 0.54–0.56 taking the late samples as current and
/// 0.021–0.040 on time; NEES 0.39–1.24.
#[test]
fn a_phone_whose_barometer_is_3_s_late_is_tracked_with_the_delay_configured() {
    for scenario in [Scenario::Elevator, Scenario::Stairs, Scenario::Lift] {
        for seed in 1..=3 {
            let rec = late(&simulated(scenario, SensorKind::Phone, seed), DELAY_S);
            let taken = scored(&rec, &estimates(&rec, &Config::default()));
            let (fixed, honest) = scored(&rec, &estimates(&rec, &delayed(DELAY_S)));
            let what = format!(
                "{scenario:?} phone seed {seed}: late as current {:.3} m RMS, with the delay set {:.3} m (max {:.3}), NEES {:.2}",
                taken.0.rms_m, fixed.rms_m, fixed.max_m, honest.nees
            );
            assert!(fixed.rms_m <= 0.15, "{what}");
            assert!(fixed.rms_m <= 0.3 * taken.0.rms_m, "{what}");
            assert!(honest.nees <= 2.5, "the stated std is too small: {what}");
        }
    }
}

/// The MTi-G's 1 m barometer is what limits it on time, so a 3 s delay
/// costs little once configured: measured RMS (seeds 1–3) elevator 0.046
/// 0.129 0.058 against 0.039 0.120 0.054 on time, stairs 0.103 0.207 0.175
/// against 0.079 0.165 0.136; taking the late samples as current 0.36–1.13.
#[test]
fn an_mtig_whose_barometer_is_3_s_late_loses_little_with_the_delay_configured() {
    for scenario in [Scenario::Elevator, Scenario::Stairs] {
        for seed in 1..=3 {
            let on_time = simulated(scenario, SensorKind::Mtig, seed);
            let rec = late(&on_time, DELAY_S);
            let base = scored(&on_time, &estimates(&on_time, &Config::default())).0;
            let taken = scored(&rec, &estimates(&rec, &Config::default())).0;
            let (fixed, honest) = scored(&rec, &estimates(&rec, &delayed(DELAY_S)));
            let what = format!(
                "{scenario:?} MTi-G seed {seed}: on time {:.3} m RMS, late as current {:.3}, with the delay set {:.3}, NEES {:.2}",
                base.rms_m, taken.rms_m, fixed.rms_m, honest.nees
            );
            assert!(fixed.rms_m <= 1.6 * base.rms_m, "{what}");
            assert!(fixed.rms_m < taken.rms_m, "{what}");
            assert!(honest.nees <= 2.5, "{what}");
        }
    }
}

/// The filter behind the output predictor takes the same samples in the
/// same order as the filter on the recording with the barometer's samples
/// moved back by the delay (`altifuse import --baro-delay`): after the last
/// samples are flushed to it, it has counted, gated and fused the same, and
/// the offline smoother — which uses that filter alone — gives the same
/// heights, bit for bit. (Without the reference barometer: its weather is
/// read at the sample's stamp, which the delay does not move.)
#[test]
fn the_filter_behind_is_the_filter_on_the_barometer_moved_back() {
    let mut cfg = delayed(DELAY_S);
    cfg.barometer.use_reference = false;
    let mut on_time_cfg = cfg.clone();
    on_time_cfg.filter.baro_delay_s = 0.0;
    for (scenario, sensor) in [
        (Scenario::Elevator, SensorKind::Phone),
        (Scenario::Stairs, SensorKind::Mtig),
    ] {
        let rec = late(&simulated(scenario, sensor, 4), DELAY_S);
        let mut moved = rec.clone();
        baro_earlier(&mut moved, DELAY_S);

        let (mut a, mut b) = (Estimator::new(&cfg), Estimator::new(&on_time_cfg));
        let mut e = HeightEstimate::default();
        let (mut na, mut nb) = (0, 0);
        for r in &rec {
            na += a.push(r, &mut e) as usize;
        }
        for r in &moved {
            nb += b.push(r, &mut e) as usize;
        }
        // one estimate per IMU sample, at once, in both
        assert_eq!(na, nb);
        a.fuse.flush();
        let (ca, cb) = (a.fuse.counters(), b.fuse.counters());
        assert_eq!(ca, cb, "{scenario:?} {sensor:?}");
        assert!(ca.baro_fused > 100 && ca.imu_samples as usize == na);
        assert_eq!(a.fuse.consistency(), b.fuse.consistency());

        let (sa, sb) = (
            smooth_records(&rec, &cfg),
            smooth_records(&moved, &on_time_cfg),
        );
        assert_eq!(sa.len(), sb.len());
        for (x, y) in sa.iter().zip(&sb) {
            assert_eq!(x.header.sensor_time_s, y.header.sensor_time_s);
            assert_eq!(
                x.height_m.to_bits(),
                y.height_m.to_bits(),
                "at {}",
                x.header.sensor_time_s
            );
            assert_eq!(x.velocity_mps.to_bits(), y.velocity_mps.to_bits());
            assert_eq!(x.height_std_m.to_bits(), y.height_std_m.to_bits());
        }
    }
}

/// No delay configured: the filter is the one it always was (the golden
/// replay checks that too), and a delay of 0 is what the default says.
#[test]
fn without_a_delay_nothing_waits() {
    assert_eq!(Config::default().filter.baro_delay_s, 0.0);
    let rec = simulated(Scenario::Lift, SensorKind::Phone, 1);
    let mut est = Estimator::new(&Config::default());
    let mut e = HeightEstimate::default();
    let before = est.fuse.counters();
    for r in rec.iter().take(2000) {
        est.push(r, &mut e);
    }
    let n = est.fuse.counters().imu_samples;
    est.fuse.flush();
    assert_eq!(est.fuse.counters().imu_samples, n);
    assert!(n > before.imu_samples);
}

/// The step classifier on a phone's stairs whose barometer is 3 s late:
/// taking the late samples as current it miscounts them (seeds 1–3: 15,
/// 18, 17 of 20 up and 18, 13, 22 for 20 down, measured); with the delay
/// set it counts 20 and 20 on each, as on time.
#[test]
fn the_step_classifier_counts_every_stair_again_with_the_delay_set() {
    use altifuse_pipeline::events::EventMode;
    use altifuse_stages::steps::StepConfig;
    use steps_common::{count_mode, run_chain, steps_of};
    let step_cfg = StepConfig {
        floor_height_m: Some(3.42),
        ..StepConfig::default()
    };
    let mut lost_as_current = 0;
    for seed in 1..=3 {
        let rec = late(
            &simulated(Scenario::Stairs, SensorKind::Phone, seed),
            DELAY_S,
        );
        let truth = |sign: f64| {
            rec.iter()
                .filter(|r| matches!(r, Record::Step(s) if s.rise_m * sign > 0.0))
                .count()
        };
        let (up, down) = (truth(1.0), truth(-1.0));
        assert!(up >= 20 && down >= 20, "{up} {down}");
        let count = |cfg: &Config| {
            let ev = steps_of(&run_chain(&rec, cfg, &step_cfg));
            (
                count_mode(&ev, EventMode::Up),
                count_mode(&ev, EventMode::Down),
            )
        };
        let (u, d) = count(&delayed(DELAY_S));
        assert!(
            u.abs_diff(up) <= 1 && d.abs_diff(down) <= 1,
            "seed {seed}: {u} up, {d} down with the delay set; truth {up} / {down}"
        );
        let (u0, d0) = count(&Config::default());
        eprintln!("seed {seed}: truth {up}/{down}, delay set {u}/{d}, as current {u0}/{d0}");
        lost_as_current += up.abs_diff(u0) + down.abs_diff(d0);
    }
    // the test sees a difference: taken as current, the late barometer costs steps
    assert!(
        lost_as_current >= 6,
        "{lost_as_current} steps lost as current"
    );
}
