//! The orientation and barometer stages on simulated phone data, and their
//! allocation-free per-sample path (and the whole chain's, fusion included).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use altifuse_pipeline::config::{BarometerConfig, CalibrationConfig, OrientationConfig};
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::wire::{BaroHeight, ImuSample, VerticalAccel};
use altifuse_stages::sim::{Scenario, SensorKind, SimSpec, Simulator};
use altifuse_stages::{BaroCorrect, Project, Stage};

/// Counts allocations per thread, so parallel tests do not disturb each other.
struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> u64 {
    ALLOCS.with(|c| c.get())
}

fn records(scenario: Scenario, seed: u64) -> Vec<Record> {
    Simulator::new(&SimSpec::new(scenario, SensorKind::Phone, seed))
        .unwrap()
        .collect()
}

#[test]
fn project_and_barocorr_allocate_nothing_per_sample() {
    let recs = records(Scenario::Stairs, 1);
    let cal = CalibrationConfig::default();
    let mut with_q = Project::new(&cal, &OrientationConfig::default());
    let mut without_q = Project::new(&cal, &OrientationConfig::default());
    let mut baro = BaroCorrect::new(&BarometerConfig::default());
    let (mut v, mut h) = (VerticalAccel::default(), BaroHeight::default());
    let mut nan = ImuSample::default();
    nan.accel_mps2[0] = f64::NAN;
    let before = allocs();
    let (mut imu, mut baros) = (0u64, 0u64);
    for r in &recs {
        match r {
            Record::Imu(s) => {
                with_q.process(s, &mut v);
                let mut s = *s;
                s.has_orientation = 0;
                without_q.process(&s, &mut v);
                imu += 1;
            }
            Record::Baro(b) => {
                baro.process(b, &mut h);
                baros += 1;
            }
            _ => {}
        }
    }
    without_q.process(&nan, &mut v);
    assert_eq!(allocs() - before, 0);
    assert!(imu > 10_000 && baros > 1_000, "{imu} {baros}");
}

/// The whole chain per sample, fusion included, in each filter
/// configuration: the paper's, the default, with the weather state, and
/// with a late barometer's delay line (allocated once, when the filter is
/// made).
#[test]
fn the_chain_allocates_nothing_per_sample_in_any_filter() {
    use altifuse_pipeline::config::FilterMode;
    use altifuse_pipeline::wire::HeightEstimate;
    use altifuse_pipeline::Config;
    use altifuse_stages::Estimator;
    let recs = records(Scenario::Elevator, 2);
    let mut cfgs = vec![Config::default(); 4];
    cfgs[1].filter.mode = FilterMode::Paper;
    cfgs[2].filter.weather_state = true;
    cfgs[3].filter.baro_delay_s = 3.0;
    for cfg in &cfgs {
        let mut est = Estimator::new(cfg);
        let mut e = HeightEstimate::default();
        let before = allocs();
        let mut n = 0u64;
        for r in &recs {
            n += est.push(r, &mut e) as u64;
        }
        est.fuse.flush();
        assert_eq!(allocs() - before, 0, "{:?}", cfg.filter);
        assert!(n > 10_000 && est.fuse.counters().baro_fused > 1_000);
    }
}

/// A phone recording without the AHRS quaternion: the attitude filter's
/// vertical acceleration against the one from the simulated AHRS (which has
/// its own 0.5° tilt error). Both see the same accelerometer, so their
/// difference is the attitude difference alone.
#[test]
fn phone_without_quaternion_matches_the_ahrs_vertical() {
    for (scenario, seed) in [
        (Scenario::Stairs, 1),
        (Scenario::Office, 2),
        (Scenario::Lift, 3),
    ] {
        let recs = records(scenario, seed);
        let cal = CalibrationConfig::default();
        let mut ahrs = Project::new(&cal, &OrientationConfig::default());
        let mut filter = Project::new(&cal, &OrientationConfig::default());
        let (mut a, mut b) = (VerticalAccel::default(), VerticalAccel::default());
        let (mut sum, mut sq, mut n, mut worst_tilt) = (0.0, 0.0, 0.0, 0.0f64);
        for r in &recs {
            let Record::Imu(s) = r else { continue };
            ahrs.process(s, &mut a);
            let mut s = *s;
            s.has_orientation = 0;
            filter.process(&s, &mut b);
            assert_eq!((a.attitude_estimated, b.attitude_estimated), (0, 1));
            assert!(b.accel_up_mps2.is_finite());
            if s.header.sensor_time_s > 10.0 {
                let d = b.accel_up_mps2 - a.accel_up_mps2;
                sum += d;
                sq += d * d;
                n += 1.0;
                worst_tilt = worst_tilt.max((b.tilt_deg - a.tilt_deg).abs());
            }
        }
        let (mean, rms) = (sum / n, (sq / n).sqrt());
        eprintln!(
            "{}: filter − AHRS vertical accel: mean {mean:+.5} m/s², rms {rms:.4} m/s², \
             worst tilt difference {worst_tilt:.2}°",
            scenario.name()
        );
        // A mean of 0.005 m/s² would be 0.25 m in 10 s of dead reckoning;
        // the fuse's bias state and the barometer take the rest.
        assert!(mean.abs() < 0.005, "{}: mean {mean}", scenario.name());
        assert!(rms < 0.06, "{}: rms {rms}", scenario.name());
    }
}

fn data(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/")).join(rel)
}

/// Real phones (IPIN 2023, Samsung S7 / A5, Android rotation vector; an
/// iPhone's CoreMotion attitude at 10 Hz): the attitude filter's vertical
/// acceleration against the phone's own fusion.
/// The first 40 s (arbitrary handling, then holding still) are not scored.
#[test]
fn real_android_logs_filter_agrees_with_the_rotation_vector() {
    use altifuse_pipeline::import::{import, Format};
    for file in [
        "ipin2023/T51r2_stairs_mezzanine_S7.txt",
        "ipin2023/T52r1_stairs_S7.txt",
        "ipin2023/T53r1_elevator_A5.txt",
        // iPhone, CoreMotion attitude, IMU at only 10 Hz.
        "coremotion-iphone/stairway_workout",
        "coremotion-iphone/elevator_up_and_stairs_down",
    ] {
        let format = if file.starts_with("ipin") {
            Format::Ipin
        } else {
            Format::Coremotion
        };
        let recs = import(format, &data(file))
            .unwrap_or_else(|e| panic!("{file}: {e}"))
            .records;
        let cal = CalibrationConfig::default();
        let mut ahrs = Project::new(&cal, &OrientationConfig::default());
        let mut filter = Project::new(&cal, &OrientationConfig::default());
        let (mut a, mut b) = (VerticalAccel::default(), VerticalAccel::default());
        let (mut sum, mut sq, mut n) = (0.0, 0.0, 0.0);
        let mut t_first = None;
        for r in &recs {
            let Record::Imu(s) = r else { continue };
            if s.has_orientation == 0 {
                continue;
            }
            ahrs.process(s, &mut a);
            let mut s = *s;
            s.has_orientation = 0;
            filter.process(&s, &mut b);
            assert!(b.accel_up_mps2.is_finite());
            let t0 = *t_first.get_or_insert(s.header.sensor_time_s);
            if s.header.sensor_time_s - t0 > 40.0 {
                let d = b.accel_up_mps2 - a.accel_up_mps2;
                sum += d;
                sq += d * d;
                n += 1.0;
            }
        }
        assert!(n > 1_000.0, "{file}: {n} samples");
        let (mean, rms) = (sum / n, (sq / n).sqrt());
        eprintln!("{file}: filter − rotation vector: mean {mean:+.4} m/s², rms {rms:.4} m/s²");
        // At 10 Hz the gyro cannot follow a phone swinging in a pocket
        // (CoreMotion integrates at a higher rate inside the phone): tilt
        // differences of several degrees remain there, hence wider bounds.
        let (max_mean, max_rms) = match format {
            Format::Ipin => (0.01, 0.05),
            _ => (0.05, 0.6),
        };
        assert!(mean.abs() < max_mean, "{file}: mean {mean}");
        assert!(rms < max_rms, "{file}: rms {rms}");
    }
}

/// A real iPhone log without any quaternion (phyphox), starting and ending at
/// the same height at rest: the true mean vertical acceleration is 0.
#[test]
fn real_iphone_log_without_quaternion() {
    use altifuse_pipeline::import::{import, Format};
    let recs = import(Format::Phyphox, &data("phyphox-iphone"))
        .unwrap_or_else(|e| panic!("phyphox-iphone: {e}"))
        .records;
    let mut p = Project::new(&CalibrationConfig::default(), &OrientationConfig::default());
    let mut v = VerticalAccel::default();
    let (mut sum, mut n) = (0.0, 0.0);
    for r in &recs {
        let Record::Imu(s) = r else { continue };
        assert_eq!(s.has_orientation, 0);
        p.process(s, &mut v);
        assert_eq!(v.attitude_estimated, 1);
        assert!(v.accel_up_mps2.is_finite() && v.tilt_deg.is_finite());
        sum += v.accel_up_mps2;
        n += 1.0;
    }
    let mean = sum / n;
    eprintln!("phyphox-iphone: {n} samples, mean vertical acceleration {mean:+.4} m/s²");
    assert!(n > 10_000.0);
    // What is left is the uncalibrated bias and the assumed g (9.81).
    assert!(mean.abs() < 0.05, "mean {mean}");
}
