//! Where offline replay's time goes, per IMU sample: reading (parse),
//! the estimator chain, and writing, each alone, in memory (no file I/O),
//! timed by the thread's CPU clock (which does not count the time the thread
//! waits for a core on a busy machine). Complements `altifuse-bench accuracy`,
//! which times the whole replay from and to files.
//!
//! `cargo bench -p altifuse-bench --bench replay_parts`
//! (`REPLAY_PARTS_ONLY=read|chain|write|all` times one part alone, for a profiler)
//!
//! The recording is the throughput benchmark's: the office scenario, phone,
//! sensor rows only, seeds 1–3 one after the other.

use std::hint::black_box;
use std::path::Path;

use altifuse_pipeline::estimate::EstimateWriter;
use altifuse_pipeline::recording::{Record, RecordingReader, RecordingWriter};
use altifuse_pipeline::wire::HeightEstimate;
use altifuse_pipeline::Config;
use altifuse_stages::sim::{Scenario, SensorKind, SimSpec, Simulator};
use altifuse_stages::Estimator;

/// Runs per part (the least CPU time counts); `REPLAY_PARTS_RUNS` overrides.
fn runs() -> usize {
    std::env::var("REPLAY_PARTS_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5)
}

fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec it is given.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// The least CPU time of [`runs`] runs of `f`, seconds.
fn best(f: &mut dyn FnMut()) -> f64 {
    (0..runs())
        .map(|_| {
            let c0 = thread_cpu_s();
            f();
            thread_cpu_s() - c0
        })
        .fold(f64::INFINITY, f64::min)
}

/// A writer that throws the bytes away, but only after the compiler must
/// assume they were read (`std::io::sink()` lets it drop the row's copies).
struct Discard;

impl std::io::Write for Discard {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        black_box(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn recording() -> Vec<u8> {
    let mut w = RecordingWriter::new(Vec::new()).expect("writing to memory");
    for seed in 1..=3 {
        let spec = SimSpec {
            scenario: Scenario::Office,
            sensor: SensorKind::Phone,
            seed,
            imu_rate_hz: 200.0,
        };
        let offset = (seed - 1) as f64 * 1e5;
        for mut r in Simulator::new(&spec).expect("simulator") {
            match &mut r {
                Record::Imu(s) => s.header.sensor_time_s += offset,
                Record::Baro(s) => s.header.sensor_time_s += offset,
                _ => continue,
            }
            w.write(&r).expect("writing to memory");
        }
    }
    w.into_inner()
}

fn main() {
    let text = recording();
    let cfg = Config::default();
    let records: Vec<Record> = RecordingReader::new(&text[..], Path::new("office.csv"))
        .map(|r| r.expect("the simulator writes good rows"))
        .collect();
    let imu = records
        .iter()
        .filter(|r| matches!(r, Record::Imu(_)))
        .count() as f64;
    let mut estimates = Vec::with_capacity(imu as usize);
    {
        let mut est = Estimator::new(&cfg);
        let mut e = HeightEstimate::default();
        for r in &records {
            if est.push(r, &mut e) {
                estimates.push(e);
            }
        }
    }

    // REPLAY_PARTS_ONLY=read|chain|write|all times one part alone (for a
    // profiler); the others print as NaN
    let only = std::env::var("REPLAY_PARTS_ONLY").ok();
    let part = |name: &str, f: &mut dyn FnMut()| match &only {
        Some(o) if o != name => f64::NAN,
        _ => best(f),
    };
    let read = part("read", &mut || {
        let mut rec = Record::Imu(Default::default());
        let mut reader = RecordingReader::new(&text[..], Path::new("office.csv"));
        while let Some(r) = reader.next_checked_into(&mut rec) {
            black_box((&r, &rec));
        }
    });
    let chain = part("chain", &mut || {
        let mut est = Estimator::new(&cfg);
        let mut e = HeightEstimate::default();
        for r in &records {
            let mut r = *r;
            black_box(est.push_stamping(&mut r, &mut e));
        }
    });
    let write = part("write", &mut || {
        let mut w = EstimateWriter::new(Discard).expect("discard");
        for e in &estimates {
            w.write(black_box(e)).expect("discard");
        }
    });
    let all = part("all", &mut || {
        let mut reader = RecordingReader::new(&text[..], Path::new("office.csv"));
        let mut est = Estimator::new(&cfg);
        let mut w = EstimateWriter::new(Discard).expect("discard");
        let mut rec = Record::Imu(Default::default());
        let mut e = HeightEstimate::default();
        while let Some(r) = reader.next_checked_into(&mut rec) {
            if r.is_ok() && est.push_stamping(&mut rec, &mut e) {
                w.write(&e).expect("discard");
            }
        }
    });
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "replay parts, {imu} IMU samples, {} bytes, best of {} by thread CPU time (load average {}):",
        text.len(),
        runs(),
        load.split_whitespace().next().unwrap_or("?")
    );
    for (name, s) in [
        ("read (parse, time order, gaps)", read),
        ("estimator chain", chain),
        ("write estimates", write),
        ("all three, in memory", all),
    ] {
        println!(
            "  {name:32} {:7.1} ns per IMU sample  ({:.2} M IMU samples/s)",
            s / imu * 1e9,
            imu / s / 1e6
        );
    }
}
