//! `altifuse-bench`: accuracy, throughput, latency and real-recording benchmarks.

mod accuracy;
mod budget;
mod latency;
mod real;
mod steps;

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
    Latency(latency::Args),
    /// Estimator on the real recordings in ../shared/data.
    Real(real::Args),
    /// One stage of the bench's own chains (spawned by `latency`).
    #[command(hide = true)]
    LatencyStage(latency::procs::StageArgs),
}

fn main() -> std::process::ExitCode {
    let r = match Cli::parse().command {
        Command::Accuracy(a) => accuracy::run(a),
        Command::Latency(args) => latency::run(args),
        Command::Real(a) => real::run(a),
        Command::LatencyStage(args) => latency::procs::run(args),
    };
    // as `altifuse` does: the error and its causes on one line, no backtrace
    // dump (anyhow's Debug form prints one whenever RUST_BACKTRACE is set)
    match r {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("altifuse-bench: error: {}", altifuse::error_line(&e));
            std::process::ExitCode::FAILURE
        }
    }
}
