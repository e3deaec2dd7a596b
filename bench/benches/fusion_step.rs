//! The fusion step alone, per IMU sample (issue 2 target: ≤ 100 ns).
//!
//! `cargo bench -p altifuse-bench --bench fusion_step`
//!
//! One iteration is one IMU sample, plus the barometer sample(s) that arrive
//! before it (25 Hz barometer, 200 Hz IMU), through `Fuse::process`. The input
//! cycles through 5 s of vertical motion and 5 s of rest, so the gate, the
//! rest detector and the zero-velocity updates all run.
//!
//! Two measurements: criterion's wall clock, and the thread's CPU time
//! (`CLOCK_THREAD_CPUTIME_ID`), which does not count the time the thread
//! waits for a core on a loaded machine.

use altifuse_pipeline::config::{FilterConfig, FilterMode};
use altifuse_pipeline::wire::{BaroHeight, Header, HeightEstimate, VerticalAccel};
use altifuse_stages::{Fuse, FuseInput, Stage};
use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{criterion_group, criterion_main, BenchmarkGroup, Criterion, Throughput};
use std::hint::black_box;

const IMU_HZ: usize = 200;
const BARO_EVERY: usize = 8; // 25 Hz
const CYCLE_S: usize = 10;

/// One IMU step: the barometer sample due before it (if any) and the IMU sample.
#[derive(Clone, Copy)]
struct Step {
    baro: Option<BaroHeight>,
    imu: VerticalAccel,
}

fn cycle() -> Vec<Step> {
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut noise = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let w = std::f64::consts::TAU * 0.5;
    (0..CYCLE_S * IMU_HZ)
        .map(|i| {
            let t = i as f64 / IMU_HZ as f64;
            let moving = t < CYCLE_S as f64 / 2.0;
            let amp = if moving { 0.3 } else { 0.0 };
            let (h, a) = (amp * (w * t).sin(), -amp * w * w * (w * t).sin());
            let header = Header {
                sensor_time_s: t,
                ..Header::default()
            };
            Step {
                baro: (i % BARO_EVERY == 0).then(|| BaroHeight {
                    header,
                    height_m: 300.0 + h + 0.2 * noise(),
                    raw_height_m: 300.0 + h,
                    valid: 1,
                    // what the weather state reads; the others ignore it
                    referenced: 1,
                    reference_drift_std_m: 0.1,
                    ..BaroHeight::default()
                }),
                imu: VerticalAccel {
                    header,
                    accel_up_mps2: a + 0.05 + 0.05 * noise(),
                    specific_force_norm_mps2: 9.81 + a,
                    gyro_norm_rps: if moving { 0.3 } else { 0.01 },
                    ..VerticalAccel::default()
                },
            }
        })
        .collect()
}

fn run_group<M: Measurement>(group: &mut BenchmarkGroup<'_, M>, steps: &[Step]) {
    group.throughput(Throughput::Elements(1));
    for (name, mode, weather_state, baro_delay_s) in [
        ("default", FilterMode::Default, false, 0.0),
        ("default+weather", FilterMode::Default, true, 0.0),
        ("paper", FilterMode::Paper, false, 0.0),
        // a late barometer: the filter 3 s behind, estimates carried forward
        ("default+delay3s", FilterMode::Default, false, 3.0),
    ] {
        let cfg = FilterConfig {
            mode,
            weather_state,
            baro_delay_s,
            ..FilterConfig::default()
        };
        group.bench_function(format!("{name}/per_imu_sample"), |b| {
            let mut fuse = Fuse::new(&cfg);
            let mut out = HeightEstimate::default();
            let (mut i, mut offset) = (0usize, 0.0f64);
            b.iter(|| {
                let s = &steps[i];
                if let Some(mut baro) = s.baro {
                    baro.header.sensor_time_s += offset;
                    fuse.process(black_box(&FuseInput::Baro(baro)), &mut out);
                }
                let mut imu = s.imu;
                imu.header.sensor_time_s += offset;
                black_box(fuse.process(black_box(&FuseInput::Vertical(imu)), &mut out));
                i += 1;
                if i == steps.len() {
                    i = 0;
                    offset += CYCLE_S as f64;
                }
            });
            black_box(fuse.counters());
        });
    }
}

/// CPU time of the benchmarking thread, ns.
struct ThreadCpuTime;

fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

impl Measurement for ThreadCpuTime {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        thread_cpu_ns()
    }
    fn end(&self, start: u64) -> u64 {
        thread_cpu_ns().saturating_sub(start)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &CpuNs
    }
}

struct CpuNs;

impl ValueFormatter for CpuNs {
    fn scale_values(&self, typical: f64, values: &mut [f64]) -> &'static str {
        let (div, unit) = if typical < 1e3 {
            (1.0, "ns (cpu)")
        } else if typical < 1e6 {
            (1e3, "µs (cpu)")
        } else {
            (1e6, "ms (cpu)")
        };
        values.iter_mut().for_each(|v| *v /= div);
        unit
    }
    fn scale_throughputs(&self, _typical: f64, t: &Throughput, values: &mut [f64]) -> &'static str {
        let n = match *t {
            Throughput::Elements(n) => n as f64,
            _ => 1.0,
        };
        values.iter_mut().for_each(|v| *v = n * 1e9 / *v / 1e6);
        "Melem/s (cpu)"
    }
    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

fn wall(c: &mut Criterion<WallTime>) {
    let steps = cycle();
    let mut g = c.benchmark_group("fusion_step");
    run_group(&mut g, &steps);
    g.finish();
}

fn cpu(c: &mut Criterion<ThreadCpuTime>) {
    let steps = cycle();
    let mut g = c.benchmark_group("fusion_step_cpu");
    run_group(&mut g, &steps);
    g.finish();
}

criterion_group!(wall_clock, wall);
criterion_group! {
    name = cpu_time;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = cpu
}
criterion_main!(wall_clock, cpu_time);
