//! `altifuse simulate` end to end, and the simulator's allocation-free `next()`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;
use std::process::Command;

use altifuse_pipeline::recording::{Record, RecordingReader};
use altifuse_pipeline::wire::BARO_REFERENCE;
use altifuse_stages::sim::{Scenario, SensorKind, SimSpec, Simulator};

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

fn altifuse(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_altifuse"))
        .args(args)
        .output()
        .expect("run altifuse")
}

fn simulate(out: &Path, extra: &[&str]) -> String {
    let mut args = vec!["simulate", "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = altifuse(&args);
    assert!(
        o.status.success(),
        "simulate failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

#[derive(Debug, Default, PartialEq)]
struct Counts {
    imu: u64,
    baro: u64,
    refbaro: u64,
    truth: u64,
    step: u64,
    with_quaternion: u64,
}

fn read(path: &Path) -> Counts {
    let mut c = Counts::default();
    let mut reader = RecordingReader::open(path).unwrap();
    for r in reader.by_ref() {
        match r.unwrap_or_else(|e| panic!("bad line: {e}")) {
            Record::Imu(s) => {
                c.imu += 1;
                c.with_quaternion += u64::from(s.has_orientation != 0);
            }
            Record::Baro(b) if b.source == BARO_REFERENCE => c.refbaro += 1,
            Record::Baro(_) => c.baro += 1,
            Record::Truth(_) => c.truth += 1,
            Record::Step(_) => c.step += 1,
            Record::Landmark(_) => {}
        }
    }
    assert_eq!(reader.gaps().1, 0, "gaps in a simulated recording");
    c
}

#[test]
fn writes_a_recording_the_reader_reads_without_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stairs.csv");
    let summary = simulate(
        &out,
        &["--scenario", "stairs", "--sensor", "phone", "--seed", "1"],
    );
    let c = read(&out);
    assert!(c.imu > 60 * 200 && c.imu == c.truth, "{c:?}");
    assert_eq!(c.with_quaternion, c.imu);
    // phone barometer 25 Hz, reference 1 Hz
    let dur = c.imu as f64 / 200.0;
    assert!((c.baro as f64 - 25.0 * dur).abs() <= 1.0, "{c:?}");
    assert!((c.refbaro as f64 - dur).abs() <= 1.0, "{c:?}");
    assert!(c.step >= 40, "{c:?}");
    // the one-line summary gives the same counts
    for (n, what) in [
        (c.imu, "imu"),
        (c.baro, "baro"),
        (c.refbaro, "refbaro"),
        (c.step, "step rows"),
    ] {
        assert!(summary.contains(&format!("{n} {what}")), "{summary}");
    }
    assert_eq!(summary.lines().count(), 1);
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.starts_with("# altifuse recording v1\n"));
    for needle in [
        "# scenario = stairs",
        "# sensor = phone",
        "# seed = 1",
        "# true gravity_mps2 = 9.8123",
        "# true accel_bias_mps2",
        "# true accel_gain",
        "# true weather drift = -93 Pa/h",
    ] {
        assert!(text.contains(needle), "missing {needle:?}");
    }
}

#[test]
fn same_seed_same_file_other_seed_other_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let args = |seed: &'static str| ["--scenario", "lift", "--sensor", "mtig", "--seed", seed];
    simulate(&p("a"), &args("7"));
    simulate(&p("b"), &args("7"));
    simulate(&p("c"), &args("8"));
    let (a, b, c) = (
        std::fs::read(p("a")).unwrap(),
        std::fs::read(p("b")).unwrap(),
        std::fs::read(p("c")).unwrap(),
    );
    assert_eq!(a, b);
    assert_ne!(a, c);
    // mtig: barometer at 7 Hz
    let n = read(&p("a"));
    assert!(
        (n.baro as f64 - 7.0 * n.imu as f64 / 200.0).abs() <= 1.0,
        "{n:?}"
    );
}

#[test]
fn imu_rate_and_orientation_flags() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("e.csv");
    simulate(
        &out,
        &[
            "--scenario",
            "elevator",
            "--imu-rate-hz",
            "100",
            "--no-orientation",
        ],
    );
    let c = read(&out);
    assert_eq!(c.with_quaternion, 0);
    let sim = Simulator::new(&SimSpec::new(Scenario::Elevator, SensorKind::Phone, 1)).unwrap();
    assert!(
        (c.imu as f64 - sim.duration_s() * 100.0).abs() <= 1.0,
        "{c:?}"
    );
}

#[test]
fn unknown_names_and_bad_rates_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.csv");
    let o = out.to_str().unwrap();
    let cases: [(&[&str], &str); 3] = [
        (
            &["--scenario", "escalator"],
            "unknown scenario \"escalator\": expected one of lift, stairs, elevator, office",
        ),
        (
            &["--scenario", "lift", "--sensor", "gps"],
            "unknown sensor \"gps\": expected one of mtig, phone",
        ),
        (&["--scenario", "lift", "--imu-rate-hz", "0"], "imu_rate_hz"),
    ];
    for (args, msg) in cases {
        let mut a = vec!["simulate", "--out", o];
        a.extend_from_slice(args);
        let r = altifuse(&a);
        assert!(!r.status.success());
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(err.contains(msg), "{err}");
    }
    assert!(!out.exists(), "no file for a failed run");
}

/// The daemon pulls 200 samples/s from the looping simulator: `next()`
/// allocates nothing, also across a loop boundary.
#[test]
fn looping_next_does_not_allocate() {
    let spec = SimSpec::new(Scenario::Lift, SensorKind::Phone, 3);
    let mut sim = Simulator::looping(&spec).unwrap();
    let per_run = sim.imu_samples_per_run();
    for _ in 0..100 {
        sim.next();
    }
    let before = allocs();
    let mut imu = 0;
    let mut last_t = 0.0;
    while imu < 2 * per_run + 100 {
        let r = sim.next().expect("looping never ends");
        assert!(r.t_s() >= last_t);
        last_t = r.t_s();
        imu += usize::from(matches!(r, Record::Imu(_)));
    }
    assert_eq!(allocs() - before, 0, "next() allocated");
    // the counter does see allocations
    let v = std::hint::black_box(vec![0u8; 64]);
    assert!(allocs() > before && v.len() == 64);
    assert!(last_t > 2.0 * sim.duration_s());
}

#[test]
fn disturbance_flags_write_a_readable_irregular_recording() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d.csv");
    simulate(
        &out,
        &[
            "--scenario",
            "stairs",
            "--pressure-spikes-per-min",
            "4",
            "--imu-jitter-ms",
            "0.5",
            "--imu-drop-prob",
            "0.01",
            "--baro-coloured-m",
            "0.1",
        ],
    );
    let c = read(&out);
    let sim = Simulator::new(&SimSpec::new(Scenario::Stairs, SensorKind::Phone, 1)).unwrap();
    let lost = 1.0 - c.imu as f64 / sim.imu_samples_per_run() as f64;
    assert!(lost > 0.003 && lost < 0.02, "{lost}");
    assert_eq!(c.imu, c.truth);
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.contains("# disturbances = 4 pressure spikes/min"));
    assert!(
        text.contains("coloured barometer error 0.1 m (tau 3 s)"),
        "the default τ"
    );
    let bad = altifuse(&[
        "simulate",
        "--scenario",
        "lift",
        "--imu-drop-prob",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("imu_drop_prob must be between 0 and 0.5")
    );
    let bad = altifuse(&[
        "simulate",
        "--scenario",
        "lift",
        "--baro-coloured-m",
        "0.1",
        "--baro-coloured-tau-s",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("baro_coloured_tau_s must be between 0.01 and 3600 s"),
        "{err}"
    );
}
