//! `altifuse stage acquire|project|barocorr|fuse` (started by the daemon).

use std::path::PathBuf;

use altifuse_pipeline::transport::install_stop_handlers;

use crate::pipeline::stages::{run_stage, StageKind, StageOptions};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The stage to run.
    #[arg(value_enum)]
    pub stage: StageKind,
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// acquire, replay: also pace to the recorder's progress (set by the daemon).
    #[arg(long)]
    pub gate_on_recorder: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    crate::pipeline::init_tracing();
    install_stop_handlers();
    let cfg = crate::pipeline::load_config(args.config.as_deref())?;
    run_stage(
        args.stage,
        &cfg,
        StageOptions {
            gate_on_recorder: args.gate_on_recorder,
        },
    )
}
