//! The daemon: owns the topology (creates every service), starts the four
//! stage processes (this same binary, `altifuse stage <name>`), restarts a
//! dead one with backoff while the others run on, removes what dead nodes
//! leave behind, and on SIGINT/SIGTERM stops everything in order.

use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use altifuse_pipeline::config::Config;
use altifuse_pipeline::transport::{
    is_eos, remove_dead_nodes, stop_requested, Held, Inlet, Transport, BARO, ESTIMATE, FILTER,
    HEIGHT, IMU, PROGRESS, STATUS, VERTICAL,
};
use altifuse_pipeline::wire::HeightEstimate;
use anyhow::Context;

use super::recorder::{record_ipc, RecordSummary};
use super::stages::StageKind;

/// Flags over the config.
#[derive(Debug, Clone, Default)]
pub struct DaemonOptions {
    /// Start the recorder (in this process) before the first sample.
    pub record: Option<PathBuf>,
    /// Stop once the source is exhausted and every estimate is written.
    pub exit_at_end: bool,
}

/// What happened, for the caller's report.
#[derive(Debug, Clone, Default)]
pub struct DaemonSummary {
    pub restarts: [u32; 4],
    pub recorded: Option<RecordSummary>,
    pub reached_end: bool,
}

struct Supervised {
    kind: StageKind,
    child: Option<Child>,
    started: Instant,
    backoff: Duration,
    restart_at: Option<Instant>,
    restarts: u32,
}

fn spawn(kind: StageKind, config_file: &Path, gate_on_recorder: bool) -> anyhow::Result<Child> {
    let exe = std::env::current_exe().context("cannot find the altifuse executable")?;
    let mut cmd = Command::new(exe);
    cmd.arg("stage")
        .arg(kind.name())
        .arg("--config")
        .arg(config_file);
    if gate_on_recorder && kind == StageKind::Acquire {
        cmd.arg("--gate-on-recorder");
    }
    // Own process group: a Ctrl-C on the terminal reaches only the daemon,
    // which then stops the stages in order. PDEATHSIG: a daemon killed with
    // SIGKILL still takes its stages with it.
    cmd.process_group(0);
    // SAFETY: prctl is async-signal-safe and touches only the child.
    unsafe {
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            Ok(())
        });
    }
    cmd.spawn()
        .with_context(|| format!("cannot start stage {}", kind.name()))
}

fn describe(status: std::process::ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("signal {s}"),
        _ => "unknown status".into(),
    }
}

/// Stops one child: SIGTERM, then SIGKILL after `timeout`.
fn stop_child(kind: StageKind, child: &mut Child, timeout: Duration) {
    let pid = child.id() as libc::pid_t;
    // SAFETY: signalling our own child.
    unsafe { libc::kill(pid, libc::SIGTERM) };
    let start = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(_)) => return,
            Ok(None) if start.elapsed() < timeout => std::thread::sleep(Duration::from_millis(5)),
            _ => {
                tracing::warn!(
                    stage = kind.name(),
                    pid,
                    "did not stop after SIGTERM; killing"
                );
                let _ = child.kill();
                let _ = child.wait();
                return;
            }
        }
    }
}

/// The temp file the stages read the effective config from.
fn write_effective_config(cfg: &Config) -> anyhow::Result<PathBuf> {
    let text = toml::to_string(cfg).context("cannot serialise the effective config")?;
    let p = std::env::temp_dir().join(format!("altifuse-daemon-{}.toml", std::process::id()));
    std::fs::write(&p, text).with_context(|| format!("cannot write {}", p.display()))?;
    Ok(p)
}

/// The stages' configuration files of daemons that were killed (SIGKILL
/// leaves no chance to remove them): `altifuse-daemon-PID.toml` whose PID
/// is no longer a process.
fn remove_stale_config_files() {
    let Ok(dir) = std::fs::read_dir(std::env::temp_dir()) else {
        return;
    };
    for e in dir.flatten() {
        let name = e.file_name();
        let Some(pid) = name
            .to_str()
            .and_then(|n| n.strip_prefix("altifuse-daemon-"))
            .and_then(|n| n.strip_suffix(".toml"))
            .and_then(|p| p.parse::<i32>().ok())
        else {
            continue;
        };
        // SAFETY: signal 0 only asks whether the process exists.
        let gone = unsafe { libc::kill(pid, 0) } != 0
            && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH);
        if gone && std::fs::remove_file(e.path()).is_ok() {
            tracing::info!(file = %e.path().display(), "removed a killed daemon's stage configuration");
        }
    }
}

/// Runs the daemon until a signal (or the end of the replay with `exit_at_end`).
pub fn run_daemon(cfg: &Config, opts: &DaemonOptions) -> anyhow::Result<DaemonSummary> {
    let replay = super::source::is_replay(&cfg.source);
    if opts.exit_at_end && !replay {
        anyhow::bail!(
            "--exit-at-end needs a finite source (--replay FILE or source.kind = \"replay\")"
        );
    }
    // before anything is touched: another daemon of this namespace would
    // have its nodes taken for dead ones, and its services shared
    let _lock = super::lock::lock(&cfg.ipc, super::replayed(cfg))?;
    remove_stale_config_files();
    // a previous daemon killed hard leaves its nodes behind
    let stale = remove_dead_nodes(&cfg.ipc)?;
    if stale > 0 {
        tracing::info!(stale, "removed the resources of dead nodes");
    }
    let t = Transport::new("altifuse.daemon", &cfg.ipc)?;
    let held: Vec<Held> = vec![
        t.hold(&IMU)?,
        t.hold(&BARO)?,
        t.hold(&VERTICAL)?,
        t.hold(&HEIGHT)?,
        t.hold(&ESTIMATE)?,
        t.hold(&STATUS)?,
        t.hold(&FILTER)?,
        t.hold(&PROGRESS)?,
    ];
    let config_file = write_effective_config(cfg)?;
    let result = supervise(cfg, opts, &t, &config_file, replay);
    let _ = std::fs::remove_file(&config_file);
    drop(held);
    t.remove_dead_nodes();
    drop(t);
    let _ = remove_dead_nodes(&cfg.ipc);
    let _ = altifuse_pipeline::transport::remove_namespace_if_unused(&cfg.ipc);
    result
}

fn supervise(
    cfg: &Config,
    opts: &DaemonOptions,
    t: &Transport,
    config_file: &Path,
    replay: bool,
) -> anyhow::Result<DaemonSummary> {
    let mut summary = DaemonSummary::default();
    let gate_on_recorder = replay && opts.record.is_some();

    // the recorder first, so it sees the first sample
    let rec_stop = Arc::new(AtomicBool::new(false));
    let rec_ready = Arc::new(AtomicBool::new(false));
    let mut recorder = match &opts.record {
        Some(dir) => {
            let (cfg2, dir2) = (cfg.clone(), dir.clone());
            let (stop2, ready2) = (rec_stop.clone(), rec_ready.clone());
            let h = std::thread::Builder::new()
                .name("recorder".into())
                .spawn(move || record_ipc(&cfg2, &dir2, &stop2, &ready2, gate_on_recorder))?;
            while !rec_ready.load(Ordering::SeqCst) && !h.is_finished() {
                std::thread::sleep(Duration::from_millis(2));
            }
            if h.is_finished() {
                return match h.join() {
                    Ok(Err(e)) => Err(e.context("recorder")),
                    _ => Err(anyhow::anyhow!("recorder stopped at start")),
                };
            }
            Some(h)
        }
        None => None,
    };
    // without a recorder the daemon itself watches for the end of stream
    let eos_watch: Option<Inlet<HeightEstimate>> = if opts.exit_at_end && recorder.is_none() {
        Some(t.subscriber(&ESTIMATE)?)
    } else {
        None
    };

    let initial = Duration::from_millis(cfg.daemon.restart_backoff_ms);
    let max_backoff = Duration::from_millis(cfg.daemon.restart_backoff_max_ms);
    let reset_after = Duration::from_millis(cfg.daemon.restart_reset_after_ms);
    let stop_timeout = Duration::from_millis(cfg.daemon.stop_timeout_ms);

    // downstream first, so every subscriber exists before acquire publishes
    let order = [
        StageKind::Fuse,
        StageKind::Barocorr,
        StageKind::Project,
        StageKind::Acquire,
    ];
    let mut stages: Vec<Supervised> = Vec::new();
    for kind in order {
        let child = spawn(kind, config_file, gate_on_recorder)?;
        tracing::info!(stage = kind.name(), pid = child.id(), "started");
        stages.push(Supervised {
            kind,
            child: Some(child),
            started: Instant::now(),
            backoff: initial,
            restart_at: None,
            restarts: 0,
        });
    }

    let mut failure: Option<anyhow::Error> = None;
    loop {
        if stop_requested() {
            tracing::info!("stop requested");
            break;
        }
        for s in stages.iter_mut() {
            if let Some(child) = s.child.as_mut() {
                if let Ok(Some(status)) = child.try_wait() {
                    let pid = child.id();
                    s.child = None;
                    if stop_requested() {
                        continue;
                    }
                    let cleaned = t.remove_dead_nodes();
                    if s.started.elapsed() >= reset_after {
                        s.backoff = initial;
                    }
                    tracing::warn!(
                        stage = s.kind.name(),
                        pid,
                        status = %describe(status),
                        cleaned,
                        restart_in_ms = s.backoff.as_millis() as u64,
                        "stage died; restarting"
                    );
                    s.restart_at = Some(Instant::now() + s.backoff);
                    s.backoff = (s.backoff * 2).min(max_backoff);
                }
            }
            if let Some(at) = s.restart_at {
                if Instant::now() >= at {
                    s.restart_at = None;
                    match spawn(s.kind, config_file, gate_on_recorder) {
                        Ok(c) => {
                            tracing::info!(stage = s.kind.name(), pid = c.id(), "restarted");
                            s.child = Some(c);
                            s.started = Instant::now();
                            s.restarts += 1;
                        }
                        Err(e) => {
                            tracing::warn!(stage = s.kind.name(), error = %e, "restart failed");
                            s.restart_at = Some(Instant::now() + s.backoff);
                        }
                    }
                }
            }
        }
        if let Some(h) = &recorder {
            if h.is_finished() {
                break;
            }
        }
        if let Some(w) = &eos_watch {
            w.clear_events();
            let mut seen = false;
            while let Some(e) = w.receive() {
                seen |= is_eos(&e.header);
            }
            if seen {
                summary.reached_end = true;
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }

    // in order: the source first, then downstream
    for kind in [
        StageKind::Acquire,
        StageKind::Project,
        StageKind::Barocorr,
        StageKind::Fuse,
    ] {
        if let Some(s) = stages.iter_mut().find(|s| s.kind == kind) {
            if let Some(mut c) = s.child.take() {
                stop_child(kind, &mut c, stop_timeout);
            }
            summary.restarts[kind.id() as usize] = s.restarts;
        }
    }
    rec_stop.store(true, Ordering::SeqCst);
    if let Some(h) = recorder.take() {
        match h.join() {
            Ok(Ok(sum)) => {
                summary.reached_end |= sum.end_of_stream;
                summary.recorded = Some(sum);
            }
            Ok(Err(e)) => failure = Some(e.context("recorder")),
            Err(_) => failure = Some(anyhow::anyhow!("recorder thread panicked")),
        }
    }
    t.remove_dead_nodes();
    if let Some(e) = failure {
        return Err(e);
    }
    if opts.exit_at_end && !summary.reached_end {
        tracing::warn!("stopped before the end of the replay");
    }
    Ok(summary)
}
