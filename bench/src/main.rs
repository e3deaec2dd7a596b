//! `altifuse-bench`: accuracy, throughput, latency and real-recording benchmarks.

mod accuracy;
mod real;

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
    Accuracy(accuracy::Args),
    /// End-to-end latency of the real pipeline, against baselines.
    Latency,
    /// Estimator on the real recordings in ../shared/data.
    Real(real::Args),
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Real(a) => real::run(a),
        Command::Accuracy(a) => accuracy::run(a),
        Command::Latency => {
            anyhow::bail!("this benchmark is not built yet")
        }
    }
}
