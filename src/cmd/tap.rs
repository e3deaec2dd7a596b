//! `altifuse tap`: attach to the running daemon and print live samples.
//!
//! A tap is one more subscriber: when it is slower than the stream it
//! loses its own oldest samples (counted, reported at the end) and never
//! blocks a publisher. Ctrl-C detaches cleanly.

use std::io::Write;
use std::path::PathBuf;

use altifuse_pipeline::transport::{
    install_stop_handlers, is_eos, stop_requested, Inlet, Transport, Waiter, ESTIMATE, HEIGHT,
    VERTICAL,
};
use altifuse_pipeline::wire::{monotonic_ns, BaroHeight, Header, HeightEstimate, VerticalAccel};

use crate::pipeline::stats::GapCounter;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum What {
    /// Fused height estimates.
    Estimate,
    /// Vertical acceleration from project.
    Vertical,
    /// Barometric height from barocorr.
    Baro,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Csv,
    Ndjson,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "estimate")]
    pub what: What,
    #[arg(long, value_enum, default_value = "csv")]
    pub format: Format,
    /// Stop after this many samples (default: until Ctrl-C).
    #[arg(long)]
    pub count: Option<u64>,
}

/// One printable sample.
trait Row: Copy + core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static {
    const COLUMNS: &'static [&'static str];
    fn header(&self) -> &Header;
    /// The stream counter that numbers this topic 1, 2, 3, …
    fn count(&self) -> u64;
    fn values(&self) -> Vec<f64>;
}

impl Row for HeightEstimate {
    const COLUMNS: &'static [&'static str] = &[
        "height_m",
        "velocity_mps",
        "height_std_m",
        "accel_bias_mps2",
        "accel_up_mps2",
        "flags",
    ];
    fn header(&self) -> &Header {
        &self.header
    }
    fn count(&self) -> u64 {
        self.header.imu_count
    }
    fn values(&self) -> Vec<f64> {
        vec![
            self.height_m,
            self.velocity_mps,
            self.height_std_m,
            self.accel_bias_mps2,
            self.accel_up_mps2,
            self.flags as f64,
        ]
    }
}

impl Row for VerticalAccel {
    const COLUMNS: &'static [&'static str] = &[
        "accel_up_mps2",
        "specific_force_norm_mps2",
        "gyro_norm_rps",
        "tilt_deg",
    ];
    fn header(&self) -> &Header {
        &self.header
    }
    fn count(&self) -> u64 {
        self.header.imu_count
    }
    fn values(&self) -> Vec<f64> {
        vec![
            self.accel_up_mps2,
            self.specific_force_norm_mps2,
            self.gyro_norm_rps,
            self.tilt_deg,
        ]
    }
}

impl Row for BaroHeight {
    const COLUMNS: &'static [&'static str] = &[
        "height_m",
        "raw_height_m",
        "reference_drift_m",
        "referenced",
        "valid",
        // new columns go last: scripts read the older ones by position
        "reference_drift_std_m",
    ];
    fn header(&self) -> &Header {
        &self.header
    }
    fn count(&self) -> u64 {
        self.header.baro_count
    }
    fn values(&self) -> Vec<f64> {
        vec![
            self.height_m,
            self.raw_height_m,
            self.reference_drift_m,
            self.referenced as f64,
            self.valid as f64,
            self.reference_drift_std_m,
        ]
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    install_stop_handlers();
    let cfg = crate::pipeline::load_config(args.config.as_deref())?;
    let t = Transport::new("altifuse.tap", &cfg.ipc)?;
    match args.what {
        What::Estimate => tap::<HeightEstimate>(t.subscriber(&ESTIMATE)?, &args),
        What::Vertical => tap::<VerticalAccel>(t.subscriber(&VERTICAL)?, &args),
        What::Baro => tap::<BaroHeight>(t.subscriber(&HEIGHT)?, &args),
    }
}

fn tap<T: Row>(input: Inlet<T>, args: &Args) -> anyhow::Result<()> {
    let waiter = Waiter::new(&[input.fd()])?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    if args.format == Format::Csv {
        write!(out, "seq,t")?;
        for c in T::COLUMNS {
            write!(out, ",{c}")?;
        }
        writeln!(out, ",latency_us")?;
        out.flush()?;
    }
    let mut gaps = GapCounter::default();
    let (mut received, mut lost) = (0u64, 0u64);
    'outer: while !stop_requested() {
        waiter.wait(200);
        input.clear_events();
        while let Some(s) = input.receive() {
            let h = *s.header();
            if is_eos(&h) {
                continue;
            }
            let now = monotonic_ns();
            received += 1;
            lost += gaps.observe(s.count()).0;
            let latency_us = now.saturating_sub(h.acquired_ns) as f64 * 1e-3;
            let vals = s.values();
            let r = match args.format {
                Format::Csv => write!(out, "{},{}", h.seq, h.sensor_time_s).and_then(|_| {
                    for v in &vals {
                        write!(out, ",{v}")?;
                    }
                    writeln!(out, ",{latency_us:.1}")
                }),
                Format::Ndjson => {
                    let mut m = serde_json::Map::new();
                    m.insert("seq".into(), h.seq.into());
                    m.insert("t".into(), h.sensor_time_s.into());
                    for (c, v) in T::COLUMNS.iter().zip(&vals) {
                        m.insert((*c).into(), (*v).into());
                    }
                    m.insert("latency_us".into(), latency_us.into());
                    writeln!(out, "{}", serde_json::Value::Object(m))
                }
            };
            if r.is_err() {
                // stdout closed (e.g. `| head`): detach quietly
                break 'outer;
            }
            if args.count.is_some_and(|c| received >= c) {
                break 'outer;
            }
        }
        if out.flush().is_err() {
            break;
        }
    }
    let _ = out.flush();
    eprintln!("altifuse tap: {received} samples, {lost} lost by this tap");
    Ok(())
}
