//! The real-time pipeline: the four stage processes over iceoryx2, the
//! daemon that supervises them, the consumers (tap, record, status) and
//! the single-process mode (`run`). See `docs/PIPELINE.md`.

pub mod classifier;
pub mod daemon;
pub mod inproc;
pub mod lock;
pub mod realtime;
pub mod recorder;
pub mod sim;
pub mod source;
pub mod stages;
pub mod stats;

use std::path::{Path, PathBuf};

use altifuse_pipeline::config::{Config, SourceKind};
use anyhow::Context;

/// Logs to stderr (coloured on a terminal); `RUST_LOG` overrides the default `info`.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // colours only for a terminal: a log file or the journal gets plain text
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(ansi)
        .try_init();
}

/// A consumer started before the daemon waits for it, silently otherwise:
/// says so on stderr when nothing publishes on `prefix/suffix` yet.
pub fn note_if_waiting(who: &str, prefix: &str, suffix: &str, publishers: usize) {
    if publishers == 0 {
        eprintln!(
            "{who}: nothing publishes on {prefix}/{suffix} yet: waiting for the daemon \
             (`altifuse daemon`, same ipc.prefix); Ctrl-C to stop"
        );
    }
}

/// Loads the config (`--config FILE` or the search order).
pub fn load_config(path: Option<&Path>) -> anyhow::Result<Config> {
    let (cfg, _) = Config::load(path)?;
    Ok(cfg)
}

/// The recording the configured source replays, if it replays one.
pub fn replayed(cfg: &Config) -> Option<&Path> {
    (cfg.source.kind == SourceKind::Replay).then(|| Path::new(cfg.source.file.as_str()))
}

/// A recording v1 to replay is read once before anything starts, as
/// `altifuse replay` reads it: its first bad line is an error naming it,
/// unless `skip_bad_lines` (then the replay skips them and its log counts
/// them). Without this the daemon skipped bad lines unasked and exited 0
/// where `altifuse replay` exits 1. Reading costs ~0.3 µs per line.
fn check_replay_lines(path: &Path) -> anyhow::Result<()> {
    use altifuse_pipeline::recording::{Record, RecordingReader, TruthStep};
    let mut r = RecordingReader::open(path)
        .with_context(|| format!("cannot open recording to replay {}", path.display()))?;
    let mut rec = Record::Step(TruthStep {
        t_s: 0.0,
        rise_m: 0.0,
    });
    while let Some(x) = r.next_checked_into(&mut rec) {
        if let Err(e) = x {
            if e.is_read_error() {
                anyhow::bail!("{e}");
            }
            anyhow::bail!(
                "{e} (--skip-bad-lines replays without the bad lines, as `altifuse replay --skip-bad-lines` does)"
            );
        }
    }
    Ok(())
}

/// `--replay FILE [--speed X] [--skip-bad-lines]` over the config, validated again.
pub fn with_replay(
    mut cfg: Config,
    replay: Option<&PathBuf>,
    speed: Option<f64>,
    skip_bad_lines: bool,
) -> anyhow::Result<Config> {
    if let Some(f) = replay {
        cfg.source.kind = SourceKind::Replay;
        cfg.source.file = f.to_string_lossy().into_owned();
    }
    // options of a replay say so on any other source, as --exit-at-end
    // does: the simulator runs at real time and has no lines
    if cfg.source.kind != SourceKind::Replay {
        for (flag, given) in [
            ("--speed", speed.is_some()),
            ("--skip-bad-lines", skip_bad_lines),
        ] {
            if given {
                anyhow::bail!(
                    "{flag} needs a recording to replay (--replay FILE or source.kind = \"replay\")"
                );
            }
        }
    }
    if let Some(s) = speed {
        cfg.source.speed = s;
    }
    cfg.validate()
        .map_err(|i| match speed {
            // the value came from the command line: name the flag too
            Some(_) if i.key == "source.speed" => {
                anyhow::anyhow!("--speed (`{}`) {}", i.key, i.problem)
            }
            _ => anyhow::anyhow!("`{}` {}", i.key, i.problem),
        })
        .context("invalid options")?;
    if cfg.source.kind == SourceKind::Replay && !Path::new(&cfg.source.file).exists() {
        anyhow::bail!("recording to replay not found: {}", cfg.source.file);
    }
    if cfg.source.kind == SourceKind::Replay && cfg.source.format == "v1" && !skip_bad_lines {
        check_replay_lines(Path::new(&cfg.source.file))?;
    }
    Ok(cfg)
}
