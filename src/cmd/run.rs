//! `altifuse run`: the four stages as threads in one process (no iceoryx2).

use std::path::PathBuf;

use altifuse_pipeline::transport::install_stop_handlers;

use crate::pipeline::inproc::{run_inproc, RunOptions};

#[derive(Debug, clap::Args)]
pub struct Args {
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
    /// Write DIR/recording.csv and DIR/estimates.csv (default: estimates on stdout).
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    crate::pipeline::init_tracing();
    install_stop_handlers();
    let cfg = crate::pipeline::load_config(args.config.as_deref())?;
    let cfg =
        crate::pipeline::with_replay(cfg, args.replay.as_ref(), args.speed, args.skip_bad_lines)?;
    let s = run_inproc(
        &cfg,
        &RunOptions {
            record: args.record,
        },
    )?;
    tracing::info!(
        estimates = s.estimates,
        raw_rows = s.raw_rows,
        reached_end = s.reached_end,
        "run finished"
    );
    Ok(())
}
