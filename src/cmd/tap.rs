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

use crate::pipeline::stats::{LossSplit, NewRun};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum What {
    /// Fused height estimates.
    Estimate,
    /// Vertical acceleration from project.
    Vertical,
    /// Barometric height from barocorr.
    Baro,
    /// Fused height estimates smoothed with `--lag` s of what came after
    /// them (a fixed-lag smoother of the daemon's filter, run by this tap
    /// on the vertical and barometric streams): delayed by the lag.
    Smoothed,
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
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub count: Option<u64>,
    /// With `--what smoothed`: each estimate is smoothed with this much of
    /// what came after it, and printed that much later, s.
    #[arg(long, value_name = "S", default_value_t = 5.0)]
    pub lag: f64,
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
        What::Estimate => tap::<HeightEstimate>(
            t.subscriber(&ESTIMATE)?,
            &args,
            &cfg.ipc.prefix,
            ESTIMATE.suffix,
        ),
        What::Vertical => tap::<VerticalAccel>(
            t.subscriber(&VERTICAL)?,
            &args,
            &cfg.ipc.prefix,
            VERTICAL.suffix,
        ),
        What::Baro => tap::<BaroHeight>(
            t.subscriber(&HEIGHT)?,
            &args,
            &cfg.ipc.prefix,
            HEIGHT.suffix,
        ),
        What::Smoothed => {
            if !(args.lag > 0.0 && args.lag.is_finite()) {
                anyhow::bail!("--lag {} is not a duration: give seconds > 0", args.lag);
            }
            smoothed(&t, &cfg, &args)
        }
    }
}

/// Prints one row of `T` (false: stdout is closed).
fn print_row<T: Row>(out: &mut impl Write, s: &T, format: Format) -> bool {
    let h = *s.header();
    let latency_us = monotonic_ns().saturating_sub(h.acquired_ns) as f64 * 1e-3;
    let vals = s.values();
    let r = match format {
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
    r.is_ok()
}

fn csv_header<T: Row>(out: &mut impl Write, format: Format) -> std::io::Result<()> {
    if format == Format::Csv {
        write!(out, "seq,t")?;
        for c in T::COLUMNS {
            write!(out, ",{c}")?;
        }
        writeln!(out, ",latency_us")?;
        out.flush()?;
    }
    Ok(())
}

/// `--what smoothed`: the fusion run here on the daemon's vertical and
/// barometric streams (merged in acquisition order as the fuse stage merges
/// them, so the same filter), recording its trace; every second the
/// estimates older than the lag are smoothed with everything since and
/// printed. Memory: the last lag + 1 s. The reference correction is the
/// daemon's (causal) one. The filter starts from the daemon's estimate
/// (height, velocity) of the first sample it sees after attaching, so its
/// heights continue the daemon's, on the daemon's origin.
fn smoothed(t: &Transport, cfg: &altifuse_pipeline::Config, args: &Args) -> anyhow::Result<()> {
    use crate::pipeline::stages::FuseMerge;
    use altifuse_stages::merge::Merged;
    use altifuse_stages::{Fuse, FuseInput, Stage};
    let vin: Inlet<VerticalAccel> = t.subscriber(&VERTICAL)?;
    let hin: Inlet<BaroHeight> = t.subscriber(&HEIGHT)?;
    let ein: Inlet<HeightEstimate> = t.subscriber(&ESTIMATE)?;
    crate::pipeline::note_if_waiting(
        "altifuse tap",
        &cfg.ipc.prefix,
        ESTIMATE.suffix,
        ein.publishers(),
    );
    let waiter = Waiter::new(&[vin.fd(), hin.fd(), ein.fd()])?;
    // the daemon's estimate this filter starts from; inputs up to its seq are dropped
    let mut start: Option<HeightEstimate> = None;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    csv_header::<HeightEstimate>(&mut out, args.format)?;
    let mut fuse = Fuse::new(&cfg.filter);
    fuse.record_trace();
    let mut m = FuseMerge::new(2 * cfg.ipc.subscriber_buffer);
    let mut est = HeightEstimate::default();
    let mut held: Vec<HeightEstimate> = Vec::new();
    let splits = || {
        (
            LossSplit::new(vin.buffer_size()),
            LossSplit::new(hin.buffer_size()),
        )
    };
    let (mut loss_a, mut loss_b) = splits();
    // of the runs before a new one
    let (mut own_before, mut upstream_before) = (0u64, 0u64);
    let mut run = NewRun::default();
    let mut printed = 0u64;
    'outer: while !stop_requested() {
        waiter.wait(200);
        vin.clear_events();
        hin.clear_events();
        ein.clear_events();
        while let Some(e) = ein.receive() {
            if is_eos(&e.header) {
                continue;
            }
            // acquire restarted with its clock: the daemon's fuse starts
            // afresh, and so does this filter, from the new run's estimate
            // (the old run's seq would hold back every input of the new one)
            if run.observe(&e.header) {
                eprintln!(
                    "altifuse tap: acquire restarted and its source's clock with it (a new run): \
                     the smoothing starts afresh from the daemon's estimate; the old run's last \
                     {} estimates, less than the lag before its end, are not printed",
                    held.len()
                );
                fuse = Fuse::new(&cfg.filter);
                fuse.record_trace();
                m = FuseMerge::new(2 * cfg.ipc.subscriber_buffer);
                held.clear();
                for l in [&mut loss_a, &mut loss_b] {
                    l.drained();
                    own_before += l.own;
                    upstream_before += l.upstream;
                }
                (loss_a, loss_b) = splits();
                start = None;
            }
            if start.is_none() && fuse.start_from(e.height_m, e.velocity_mps, e.stationary()) {
                start = Some(e);
            }
        }
        // the inputs after the start: later in its run (an input of an
        // older run may have a higher seq, but was acquired before it)
        let after = |h: &Header| {
            start.is_some_and(|e| h.seq > e.header.seq && h.acquired_ns >= e.header.acquired_ns)
        };
        loop {
            let mut got = false;
            match vin.receive() {
                Some(v) => {
                    got = true;
                    if !is_eos(&v.header) && after(&v.header) {
                        loss_a.received(v.header.imu_count);
                        m.push_a(v);
                    }
                }
                None => loss_a.drained(),
            }
            match hin.receive() {
                Some(b) => {
                    got = true;
                    if after(&b.header) {
                        loss_b.received(b.header.baro_count);
                        m.push_b(b);
                    }
                }
                None => loss_b.drained(),
            }
            while let Some(x) = m.pop(false) {
                match x {
                    Merged::A(v) => {
                        fuse.process_vertical(&v, &mut est);
                        held.push(est);
                    }
                    Merged::B(b) => {
                        fuse.process(&FuseInput::Baro(b), &mut est);
                    }
                }
            }
            if !got {
                break;
            }
        }
        let (Some(first), Some(last)) = (held.first(), held.last()) else {
            continue;
        };
        let newest = last.header.sensor_time_s;
        if newest - first.header.sensor_time_s < args.lag + 1.0 {
            continue;
        }
        let cut = held.partition_point(|e| e.header.sensor_time_s <= newest - args.lag);
        let n = fuse
            .smooth_prefix(cut)
            .map(|sm| {
                for (s, e) in sm.iter().zip(held.iter_mut()) {
                    s.apply_to(e);
                }
                sm.len()
            })
            .unwrap_or(0);
        for e in held.drain(..n) {
            if !print_row(&mut out, &e, args.format) {
                break 'outer;
            }
            printed += 1;
            if args.count.is_some_and(|c| printed >= c) {
                break 'outer;
            }
        }
        if out.flush().is_err() {
            break;
        }
    }
    let _ = out.flush();
    settle(&vin, &mut loss_a);
    settle(&hin, &mut loss_b);
    eprintln!(
        "altifuse tap: {printed} smoothed estimates (lag {} s); input samples {}",
        args.lag,
        loss_line(
            own_before + loss_a.own + loss_b.own,
            upstream_before + loss_a.upstream + loss_b.upstream,
            vin.buffer_size()
        )
    );
    Ok(())
}

/// At the end: the samples still queued decide the last drain's gaps.
fn settle<T: Row>(input: &Inlet<T>, loss: &mut LossSplit) {
    // bounded: a live stream refills the queue as it is read
    for _ in 0..4 * input.buffer_size() {
        match input.receive() {
            Some(s) if !is_eos(s.header()) => loss.received(s.count()),
            Some(_) => {}
            None => break,
        }
    }
    loss.drained();
}

/// "N lost by this tap (…), M lost upstream (…)".
fn loss_line(own: u64, upstream: u64, buffer: usize) -> String {
    format!(
        "{own} lost by this tap (dropped from its queue of {buffer} when it fell behind), \
         {upstream} lost upstream (missing before they reached this tap: a stage of the daemon \
         restarted or dropped them; `altifuse status` counts the drops)"
    )
}

fn tap<T: Row>(input: Inlet<T>, args: &Args, prefix: &str, suffix: &str) -> anyhow::Result<()> {
    crate::pipeline::note_if_waiting("altifuse tap", prefix, suffix, input.publishers());
    let waiter = Waiter::new(&[input.fd()])?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    csv_header::<T>(&mut out, args.format)?;
    let mut loss = LossSplit::new(input.buffer_size());
    let mut received = 0u64;
    'outer: while !stop_requested() {
        waiter.wait(200);
        input.clear_events();
        loop {
            let Some(s) = input.receive() else {
                loss.drained();
                break;
            };
            let h = *s.header();
            if is_eos(&h) {
                continue;
            }
            received += 1;
            loss.received(s.count());
            if !print_row(&mut out, &s, args.format) {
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
    settle(&input, &mut loss);
    eprintln!(
        "altifuse tap: {}, {}",
        crate::counted(received, "sample", "samples"),
        loss_line(loss.own, loss.upstream, input.buffer_size())
    );
    Ok(())
}
