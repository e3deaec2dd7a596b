use clap::{Parser, Subcommand};

use crate::cmd;

#[derive(Debug, Parser)]
#[command(
    name = "altifuse",
    version,
    about = "Drift-free real-time height from an accelerometer and a barometer"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate a scenario and write a recording (v1) with ground truth.
    Simulate(cmd::simulate::Args),
    /// Run the estimator offline over a recording, as fast as it goes.
    Replay(cmd::replay::Args),
    /// Score an estimate file against the recording's truth; optional plot.
    Eval(cmd::eval::Args),
    /// Six-position accelerometer calibration from a recording.
    Calibrate(cmd::calibrate::Args),
    /// Convert another recording format to recording v1.
    Import(cmd::import::Args),
    /// Run the four stage processes over iceoryx2 and supervise them.
    Daemon(cmd::daemon::Args),
    /// Run one stage process (started by the daemon).
    Stage(cmd::stage::Args),
    /// Show the running daemon's stages: pid, rate, drops, latency.
    Status(cmd::status::Args),
    /// Run the same stages as threads in one process (no iceoryx2).
    Run(cmd::run::Args),
    /// Attach to the running daemon and print live samples.
    Tap(cmd::tap::Args),
    /// Attach to the running daemon and record raw streams and estimates.
    Record(cmd::record::Args),
    /// Attach to the running daemon and print step and transit events.
    Steps(cmd::steps::Args),
    /// Attach to the running daemon and show it live: height, its course, transits, stages.
    Monitor(cmd::monitor::Args),
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell).
    Completions(CompletionsArgs),
    /// Does the filter's noise model fit a recording? (NIS, barometer noise, a late barometer; no truth needed)
    Check(cmd::check::Args),
}

/// Commands that print for a reader (`altifuse eval … | head`, `tap |
/// head`) end quietly when the reader goes away, as Unix tools do, instead
/// of panicking on a broken pipe. The daemon and the processes it runs keep
/// Rust's default (SIGPIPE ignored, EPIPE an error they handle).
fn quiet_on_broken_pipe(command: &Command) {
    let prints = !matches!(
        command,
        Command::Daemon(_) | Command::Stage(_) | Command::Run(_) | Command::Record(_)
    );
    if prints {
        // SAFETY: restores the default disposition of one signal before any
        // thread is started; no handler runs Rust code.
        unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    }
}

pub fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    quiet_on_broken_pipe(&cli.command);
    match cli.command {
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Calibrate(a) => cmd::calibrate::run(a),
        Command::Import(a) => cmd::import::run(a),
        Command::Daemon(a) => cmd::daemon::run(a),
        Command::Stage(a) => cmd::stage::run(a),
        Command::Status(a) => cmd::status::run(a),
        Command::Run(a) => cmd::run::run(a),
        Command::Tap(a) => cmd::tap::run(a),
        Command::Record(a) => cmd::record::run(a),
        Command::Steps(a) => cmd::steps::run(a),
        Command::Monitor(a) => cmd::monitor::run(a),
        Command::Check(a) => cmd::check::run(a),
        Command::Completions(a) => {
            completions(a.shell, &mut std::io::stdout());
            Ok(())
        }
    }
}

#[derive(Debug, clap::Args)]
pub struct CompletionsArgs {
    /// The shell, e.g. `altifuse completions bash > /etc/bash_completion.d/altifuse`,
    /// or `source <(altifuse completions bash)` for this shell only.
    pub shell: clap_complete::Shell,
}

/// The completion script of `shell` for every subcommand and flag.
pub fn completions(shell: clap_complete::Shell, out: &mut dyn std::io::Write) {
    use clap::CommandFactory;
    clap_complete::generate(shell, &mut Cli::command(), "altifuse", out);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn completions_know_the_subcommands_and_their_flags() {
        for shell in [
            clap_complete::Shell::Bash,
            clap_complete::Shell::Zsh,
            clap_complete::Shell::Fish,
        ] {
            let mut out = Vec::new();
            completions(shell, &mut out);
            let text = String::from_utf8(out).unwrap();
            // fish writes a long flag as `-l name`
            for word in [
                "replay",
                "daemon",
                "smooth-lag",
                "exit-at-end",
                "skip-bad-lines",
            ] {
                assert!(text.contains(word), "{shell}: {word} missing");
            }
        }
    }
}
