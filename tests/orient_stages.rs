//! The orientation and barometer stages on simulated phone data, and their
//! allocation-free per-sample path.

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
