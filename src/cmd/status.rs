//! `altifuse status`: each stage's pid, rate, drops and latency, from the
//! once-a-second reports the stages publish on `<prefix>/status`, and what
//! the filter has done, from fuse's report on `<prefix>/filter`.

use std::path::PathBuf;

use altifuse_pipeline::transport::{
    install_stop_handlers, stop_requested, Transport, Waiter, FILTER, STAGE_NAMES, STATUS,
};
use altifuse_pipeline::wire::monotonic_ns;

use crate::pipeline::stats::REPORT_PERIOD_NS;

/// The longest `--wait`, s (a day).
const MAX_WAIT_S: f64 = 86_400.0;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// How long to listen for reports, seconds (1, one report period, to 86400).
    #[arg(long, default_value_t = 1.5)]
    pub wait: f64,
    /// One JSON object per stage instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // shorter than a report period misses stages that run (shown as `-`);
    // the bound keeps the deadline's nanoseconds within range
    let min = REPORT_PERIOD_NS as f64 * 1e-9;
    if !(args.wait >= min && args.wait <= MAX_WAIT_S) {
        anyhow::bail!(
            "--wait {} is out of range: give seconds from {min} (the stages report once every {min} s) to {MAX_WAIT_S}",
            args.wait
        );
    }
    install_stop_handlers();
    let cfg = crate::pipeline::load_config(args.config.as_deref())?;
    let t = Transport::new("altifuse.status", &cfg.ipc)?;
    let input = t.subscriber(&STATUS)?;
    let filter = t.subscriber(&FILTER)?;
    let waiter = Waiter::new(&[input.fd(), filter.fd()])?;
    let mut latest = [None; STAGE_NAMES.len()];
    let mut health = None;
    let end = monotonic_ns() + (args.wait * 1e9) as u64;
    while !stop_requested() && monotonic_ns() < end {
        waiter.wait(100);
        input.clear_events();
        filter.clear_events();
        while let Some(s) = input.receive() {
            if let Some(slot) = latest.get_mut(s.stage as usize) {
                *slot = Some(s);
            }
        }
        while let Some(h) = filter.receive() {
            health = Some(h);
        }
    }
    if latest.iter().all(Option::is_none) {
        anyhow::bail!(
            "no stage reported within {:.1} s: is the daemon running (ipc.prefix = {:?})?",
            args.wait,
            cfg.ipc.prefix
        );
    }
    if !args.json {
        println!(
            "{:<9} {:>7} {:>9} {:>10} {:>8} {:>11} {:>11} {:>9} {:>13}",
            "stage",
            "pid",
            "rate_hz",
            "out",
            "dropped",
            "lat_mean_us",
            "lat_max_us",
            "uptime_s",
            "jitter_max_us"
        );
    }
    for (i, s) in latest.iter().enumerate() {
        let name = STAGE_NAMES[i];
        match s {
            Some(s) if args.json => println!(
                "{}",
                serde_json::json!({
                    "stage": name, "pid": s.pid, "rate_hz": s.rate_hz,
                    "samples_in": s.samples_in, "samples_out": s.samples_out,
                    "dropped": s.dropped, "latency_mean_us": s.latency_mean_us,
                    "latency_max_us": s.latency_max_us, "jitter_max_us": s.jitter_max_us,
                    "flow_waits": s.flow_waits, "uptime_s": s.uptime_s,
                })
            ),
            Some(s) => println!(
                "{:<9} {:>7} {:>9.1} {:>10} {:>8} {:>11.1} {:>11.1} {:>9.1} {:>13}",
                name,
                s.pid,
                s.rate_hz,
                s.samples_out,
                s.dropped,
                s.latency_mean_us,
                s.latency_max_us,
                s.uptime_s,
                // acquire's wake-up jitter; the other stages do not pace
                if s.stage == altifuse_pipeline::transport::STAGE_ACQUIRE {
                    format!("{:.1}", s.jitter_max_us)
                } else {
                    "-".to_string()
                }
            ),
            None if i < 4 && !args.json => println!("{name:<9} {:>7}", "-"),
            None => {}
        }
    }
    if let Some(h) = health {
        let (counters, nis) = crate::pipeline::stats::from_health(&h);
        if args.json {
            println!(
                "{}",
                serde_json::json!({
                    "filter": {
                        "pid": h.pid, "imu_samples": h.imu_samples,
                        "stationary_samples": h.stationary_samples, "zupts": h.zupts,
                        "baro_fused": h.baro_fused, "baro_rejected": h.baro_rejected,
                        "baro_invalid": h.baro_invalid, "gate_reopens": h.gate_reopens,
                        "accel_invalid": h.accel_invalid, "time_gaps": h.time_gaps,
                        "time_backwards": h.time_backwards, "filter_resets": h.filter_resets,
                        "mean_nis": nis.mean_nis(), "mean_nis_moving": nis.mean_nis_moving(),
                        "mean_nis_at_rest": nis.mean_nis_at_rest(),
                        "baro_noise_std_m": h.baro_noise_std_m,
                    }
                })
            );
        } else {
            println!("{}", crate::pipeline::stats::filter_line(&counters, &nis));
        }
    }
    Ok(())
}
