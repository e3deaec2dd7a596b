//! `altifuse daemon`.

use std::path::PathBuf;

use altifuse_pipeline::transport::install_stop_handlers;

use crate::pipeline::daemon::{run_daemon, DaemonOptions};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Config file (default: $ALTIFUSE_CONFIG, ./config.toml, built-in).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Replay this recording instead of the configured source.
    #[arg(long)]
    pub replay: Option<PathBuf>,
    /// Replay speed factor (1 = real time).
    #[arg(long)]
    pub speed: Option<f64>,
    /// Replay a recording with bad lines, skipping them (logged and counted),
    /// as `altifuse replay --skip-bad-lines` does; without it the first bad
    /// line is an error before anything starts.
    #[arg(long)]
    pub skip_bad_lines: bool,
    /// Stop once the recording is exhausted and every estimate is written.
    #[arg(long)]
    pub exit_at_end: bool,
    /// Record raw streams and estimates into DIR from the first sample.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    crate::pipeline::init_tracing();
    install_stop_handlers();
    let cfg = crate::pipeline::load_config(args.config.as_deref())?;
    let cfg =
        crate::pipeline::with_replay(cfg, args.replay.as_ref(), args.speed, args.skip_bad_lines)?;
    let opts = DaemonOptions {
        record: args.record,
        exit_at_end: args.exit_at_end,
    };
    let s = run_daemon(&cfg, &opts)?;
    if let Some(r) = s.recorded {
        tracing::info!(
            raw_rows = r.raw_rows,
            runs = r.runs,
            estimates = r.estimates,
            raw_lost = r.raw_lost,
            estimates_lost = r.estimates_lost,
            estimates_lost_at_end = r.estimates_lost_at_end,
            estimates_lost_by_recorder = r.estimates_lost_by_recorder,
            "recorded"
        );
    }
    tracing::info!(restarts = ?s.restarts, reached_end = s.reached_end, "daemon stopped");
    if let Some(why) = s.end_lost {
        // the replay did not end as asked: not a success
        anyhow::bail!("{why}");
    }
    Ok(())
}
