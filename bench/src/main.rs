//! `altifuse-bench`: accuracy, throughput, latency and real-recording benchmarks.

mod latency;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "altifuse-bench", version, about = "altifuse benchmarks")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Accuracy table: scenarios × sensors × estimators, and replay throughput.
    Accuracy,
    /// End-to-end latency of the real pipeline, against baselines.
    Latency(latency::Args),
    /// Estimator on the real recordings in ../shared/data.
    Real,
    /// One stage of the bench's own chains (spawned by `latency`).
    #[command(hide = true)]
    LatencyStage(latency::procs::StageArgs),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Latency(args) => latency::run(args),
        Command::LatencyStage(args) => latency::procs::run(args),
        Command::Accuracy | Command::Real => {
            anyhow::bail!("this benchmark is not built yet")
        }
    }
}
