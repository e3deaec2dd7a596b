//! `altifuse record --out DIR`: attach to the running daemon and write
//! `DIR/recording.csv` (recording v1) and `DIR/estimates.csv` (estimate v1)
//! until Ctrl-C or the end of a replay.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use altifuse_pipeline::transport::install_stop_handlers;

use crate::pipeline::recorder::record_ipc;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Folder to write recording.csv and estimates.csv into.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    install_stop_handlers();
    let cfg = crate::pipeline::load_config(args.config.as_deref())?;
    let (stop, ready) = (AtomicBool::new(false), AtomicBool::new(false));
    let s = record_ipc(&cfg, &args.out, &stop, &ready, false)?;
    eprintln!(
        "altifuse record: {}, {} into {} ({} raw lost by the recorder; {}{})",
        crate::counted(s.raw_rows, "raw row", "raw rows"),
        crate::counted(s.estimates, "estimate", "estimates"),
        args.out.display(),
        s.raw_lost,
        crate::pipeline::recorder::estimates_lost_line(&s),
        if s.end_of_stream {
            "; end of stream"
        } else {
            ""
        }
    );
    if s.runs > 1 {
        let d = args.out.display();
        let where_ = if s.runs == 2 {
            format!("the second run is in {d}/run2")
        } else {
            format!("runs 2 to {} are in {d}/run2 … {d}/run{}", s.runs, s.runs)
        };
        eprintln!(
            "acquire restarted with its source's clock (a new run): {where_}, each replayable on its own"
        );
    }
    Ok(())
}
