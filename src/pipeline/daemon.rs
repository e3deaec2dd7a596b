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
use altifuse_pipeline::config::IpcConfig;
use altifuse_pipeline::transport::{
    is_eos, node_pid_of, remove_dead_nodes, remove_events_of_gone_processes,
    remove_nodes_of_dead_process, remove_nodes_of_gone_processes, stop_requested, Held, Poller,
    Transport, BARO, ESTIMATE, FILTER, HEIGHT, IMU, PROGRESS, STATUS, VERTICAL,
};
use altifuse_pipeline::wire::{monotonic_ns, HeightEstimate, ImuSample};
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
    /// `--exit-at-end` gave up on the end of the replay: acquire sent it,
    /// but it never came out of fuse (what was lost, and why).
    pub end_lost: Option<String>,
}

/// After the source's end, with a downstream stage that died (or was
/// restarting) since: the end of stream it had in flight is gone, and a
/// restarted stage never sees what was sent before it subscribed. What was
/// already past it arrives within this.
const END_LOST_AFTER_RESTART: Duration = Duration::from_secs(2);
/// After the source's end, with every stage up: the end of stream is at
/// most `ipc.replay_window` samples behind the source; nothing coming for
/// this long means a stage stalled (or lost it unseen).
const END_LOST_AFTER_SILENCE: Duration = Duration::from_secs(10);

/// `--exit-at-end`: watches for the end of the replay to come out of fuse
/// once acquire has sent it, and says when it will not. Without this the
/// daemon waited forever when fuse (or project, barocorr) was restarted
/// after acquire's end of stream: the restarted stage never saw it.
#[derive(Debug, Default)]
struct EndWatch {
    /// Acquire's end of stream: when seen, and after how many IMU samples.
    source_end: Option<(Instant, u64)>,
    /// A downstream stage that died since, or was restarting then: what
    /// happened ("then fuse (pid 12) died: signal 9 and was restarted").
    broken: Option<String>,
    /// The IMU sample of the newest estimate, and when the last came.
    last_estimate: u64,
    last_activity: Option<Instant>,
}

impl EndWatch {
    /// Acquire sent its end of stream after `imu` IMU samples; `down`: a
    /// downstream stage not running through it (restarting, or restarted
    /// around it).
    fn source_ended(&mut self, now: Instant, imu: u64, down: Option<String>) {
        self.source_end = Some((now, imu));
        self.broken = down;
        self.last_activity = Some(now);
    }

    /// A sample of the source after its end: acquire restarted and replays
    /// again (a new run), so the end is to come again.
    fn source_goes_on(&mut self) {
        self.source_end = None;
        self.broken = None;
    }

    fn estimate(&mut self, now: Instant, imu_count: u64) {
        self.last_estimate = imu_count;
        self.last_activity = Some(now);
    }

    /// A downstream stage died (`what`: as [`EndWatch::broken`] says it).
    fn stage_died(&mut self, now: Instant, what: String) {
        if self.source_end.is_some() && self.broken.is_none() {
            self.broken = Some(what);
            self.last_activity = Some(now);
        }
    }

    /// The end will not come: why, and what was lost.
    fn lost(&self, now: Instant) -> Option<String> {
        let (_, imu) = self.source_end?;
        let waited = now.duration_since(self.last_activity?);
        let patience = if self.broken.is_some() {
            END_LOST_AFTER_RESTART
        } else {
            END_LOST_AFTER_SILENCE
        };
        if waited < patience {
            return None;
        }
        let why = match &self.broken {
            Some(w) => format!(
                "{w}: the end of stream was in flight there, and a restarted stage never sees what was sent before it subscribed"
            ),
            None => format!(
                "then nothing came out of fuse for {} s (a stage stalled?)",
                patience.as_secs()
            ),
        };
        let gave_up = match &self.broken {
            Some(_) => format!("; gave up {} s later", patience.as_secs()),
            None => String::new(),
        };
        let k = self.last_estimate.min(imu);
        let lost = if k >= imu {
            "every estimate came, only the end of stream was lost".to_string()
        } else if k == 0 {
            format!("no estimate came: all {imu} are lost")
        } else {
            format!(
                "the last estimate that came is of IMU sample {k}: the last {} are lost",
                imu - k
            )
        };
        Some(format!(
            "--exit-at-end: the end of the replay never came out of fuse: acquire sent its end of stream after {imu} IMU samples, {why}; {lost}{gave_up}"
        ))
    }
}

struct Supervised {
    kind: StageKind,
    child: Option<Child>,
    /// The child's pid as its iceoryx2 node ids hold it, and CLOCK_MONOTONIC
    /// before it was started.
    node_pid: u32,
    spawned_ns: u64,
    started: Instant,
    /// `started` on the samples' clock (CLOCK_MONOTONIC, `acquired_ns`).
    started_ns: u64,
    backoff: Duration,
    restart_at: Option<Instant>,
    restarts: u32,
    /// How it died last ("fuse (pid 12) died: signal 9").
    last_death: Option<String>,
}

/// A stage process that died, whose nodes may still have left something.
struct Reaped {
    kind: StageKind,
    pid: u32,
    node_pid: u32,
    alive_ns: std::ops::RangeInclusive<u64>,
    since: Instant,
    warned: bool,
}

/// Removes what the nodes of dead stages left (see
/// `transport::remove_nodes_of_dead_process`: iceoryx2 cleans a node killed
/// in its first milliseconds never); keeps those with something left, to be
/// tried again.
fn clean_reaped(ipc: &IpcConfig, reaped: &mut Vec<Reaped>) {
    reaped.retain_mut(|r| {
        match remove_nodes_of_dead_process(ipc, r.node_pid, r.alive_ns.clone()) {
            Ok(l) if l.remaining == 0 => {
                if l.removed > 0 {
                    tracing::info!(
                        stage = r.kind.name(),
                        pid = r.pid,
                        nodes = l.removed,
                        "removed what the dead stage's iceoryx2 nodes left"
                    );
                }
                false
            }
            res => {
                if !r.warned && r.since.elapsed() > Duration::from_secs(10) {
                    r.warned = true;
                    tracing::warn!(
                        stage = r.kind.name(),
                        pid = r.pid,
                        result = ?res,
                        "what the dead stage's iceoryx2 nodes left is still there; trying on"
                    );
                }
                true
            }
        }
    });
}

/// What processes that no longer exist (consumers killed while attaching,
/// stages of a daemon killed hard) left in the namespace: see
/// `transport::remove_nodes_of_gone_processes`.
fn sweep_gone_processes(ipc: &IpcConfig) {
    match remove_nodes_of_gone_processes(ipc) {
        Ok(l) if l.removed > 0 || l.remaining > 0 => tracing::info!(
            removed = l.removed,
            remaining = l.remaining,
            "what iceoryx2 nodes of processes that are gone left"
        ),
        Ok(_) => {}
        Err(e) => tracing::warn!(error = %e, "cannot look for what processes that are gone left"),
    }
    match remove_events_of_gone_processes(ipc) {
        Ok(0) => {}
        Ok(n) => tracing::info!(
            events = n,
            "removed the events of listeners whose processes are gone"
        ),
        Err(e) => tracing::warn!(error = %e, "cannot look for the events of gone listeners"),
    }
}

/// Starts `kind`: the child, its pid as node ids hold it, and the time before.
fn start(
    kind: StageKind,
    config_file: &Path,
    gate_on_recorder: bool,
) -> anyhow::Result<(Child, u32, u64)> {
    let spawned_ns = monotonic_ns();
    let child = spawn(kind, config_file, gate_on_recorder)?;
    // the child (or its zombie) exists until it is reaped
    let node_pid = node_pid_of(child.id());
    Ok((child, node_pid, spawned_ns))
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

/// Stops one child: SIGTERM, then SIGKILL after `timeout`. A child stopped
/// (SIGSTOP, SIGTSTP, a debugger's halt) is continued after the SIGTERM, so
/// it handles it and stops in order instead of being killed at the timeout.
fn stop_child(kind: StageKind, child: &mut Child, timeout: Duration) {
    let pid = child.id() as libc::pid_t;
    // SAFETY: signalling our own child (not yet reaped, so the pid is its).
    unsafe {
        libc::kill(pid, libc::SIGTERM);
        libc::kill(pid, libc::SIGCONT);
    }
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
    sweep_gone_processes(&cfg.ipc);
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
    sweep_gone_processes(&cfg.ipc);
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
    // --exit-at-end: the daemon watches for acquire's end of stream and for
    // estimates (the end itself ends it unless the recorder does), polled:
    // no wake-up added to the stages' notify
    let end_watch: Option<(Poller<ImuSample>, Poller<HeightEstimate>)> = if opts.exit_at_end {
        Some((t.poller(&IMU)?, t.poller(&ESTIMATE)?))
    } else {
        None
    };
    let mut end = EndWatch::default();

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
        let (child, node_pid, spawned_ns) = start(kind, config_file, gate_on_recorder)?;
        tracing::info!(stage = kind.name(), pid = child.id(), "started");
        stages.push(Supervised {
            kind,
            child: Some(child),
            node_pid,
            spawned_ns,
            started: Instant::now(),
            started_ns: monotonic_ns(),
            backoff: initial,
            restart_at: None,
            restarts: 0,
            last_death: None,
        });
    }

    let mut failure: Option<anyhow::Error> = None;
    let mut eos_seen = false;
    let mut reaped: Vec<Reaped> = Vec::new();
    loop {
        if stop_requested() {
            tracing::info!("stop requested");
            break;
        }
        // before the stages' deaths: a death seen with the end is after it
        if let Some((imu, est)) = &end_watch {
            let now = Instant::now();
            while let Some(s) = imu.receive() {
                if is_eos(&s.header) {
                    let down = stages
                        .iter()
                        .filter(|st| st.kind != StageKind::Acquire)
                        .find(|st| {
                            // down, or (re)started after it was sent, or
                            // shortly before (not yet subscribed then)
                            st.child.is_none()
                                || (st.restarts > 0
                                    && st.started_ns + 1_000_000_000 > s.header.acquired_ns)
                        })
                        .map(|st| {
                            format!(
                                "while {} was restarting ({})",
                                st.kind.name(),
                                st.last_death.as_deref().unwrap_or("it had died")
                            )
                        });
                    end.source_ended(now, s.header.imu_count, down);
                } else {
                    end.source_goes_on();
                }
            }
            while let Some(e) = est.receive() {
                if is_eos(&e.header) {
                    eos_seen = true;
                } else {
                    end.estimate(now, e.header.imu_count);
                }
            }
        }
        for s in stages.iter_mut() {
            if let Some(child) = s.child.as_mut() {
                if let Ok(Some(status)) = child.try_wait() {
                    let pid = child.id();
                    s.child = None;
                    reaped.push(Reaped {
                        kind: s.kind,
                        pid,
                        node_pid: s.node_pid,
                        alive_ns: s.spawned_ns..=monotonic_ns(),
                        since: Instant::now(),
                        warned: false,
                    });
                    if stop_requested() {
                        continue;
                    }
                    let cleaned = t.remove_dead_nodes();
                    clean_reaped(&cfg.ipc, &mut reaped);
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
                    let death = format!("{} (pid {pid}) died: {}", s.kind.name(), describe(status));
                    if s.kind != StageKind::Acquire {
                        end.stage_died(Instant::now(), format!("then {death} and was restarted"));
                    }
                    s.last_death = Some(death);
                    s.restart_at = Some(Instant::now() + s.backoff);
                    s.backoff = (s.backoff * 2).min(max_backoff);
                }
            }
            if let Some(at) = s.restart_at {
                if Instant::now() >= at {
                    s.restart_at = None;
                    match start(s.kind, config_file, gate_on_recorder) {
                        Ok((c, node_pid, spawned_ns)) => {
                            tracing::info!(stage = s.kind.name(), pid = c.id(), "restarted");
                            s.child = Some(c);
                            s.node_pid = node_pid;
                            s.spawned_ns = spawned_ns;
                            s.started = Instant::now();
                            s.started_ns = monotonic_ns();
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
        if !reaped.is_empty() {
            clean_reaped(&cfg.ipc, &mut reaped);
        }
        if let Some(h) = &recorder {
            if h.is_finished() {
                break;
            }
        }
        // without a recorder the daemon itself ends at the end of stream
        if eos_seen && recorder.is_none() {
            summary.reached_end = true;
            break;
        }
        if !eos_seen {
            if let Some(why) = end.lost(Instant::now()) {
                tracing::error!("{why}");
                summary.end_lost = Some(why);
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
                reaped.push(Reaped {
                    kind,
                    pid: c.id(),
                    node_pid: s.node_pid,
                    alive_ns: s.spawned_ns..=monotonic_ns(),
                    since: Instant::now(),
                    warned: false,
                });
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
    // what stages killed early (or at the stop timeout) left; bounded: a
    // cleaner still at work elsewhere gets a little time, then it is said
    let start = Instant::now();
    clean_reaped(&cfg.ipc, &mut reaped);
    while !reaped.is_empty() && start.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(20));
        clean_reaped(&cfg.ipc, &mut reaped);
    }
    for r in &reaped {
        tracing::warn!(
            stage = r.kind.name(),
            pid = r.pid,
            "what the dead stage's iceoryx2 nodes left could not be removed"
        );
    }
    if let Some(e) = failure {
        return Err(e);
    }
    if opts.exit_at_end && !summary.reached_end && summary.end_lost.is_none() {
        tracing::warn!("stopped before the end of the replay");
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_end_is_given_up_only_after_the_source_ended_and_nothing_came() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut w = EndWatch::default();
        // estimates, no end yet: never given up, however long
        w.estimate(at(0), 100);
        assert!(w.lost(at(60_000)).is_none());
        w.source_ended(at(60_000), 120, None);
        w.estimate(at(60_010), 110);
        assert!(w.lost(at(69_000)).is_none());
        let why = w.lost(at(70_020)).expect("10 s without anything");
        assert!(why.contains("after 120 IMU samples"), "{why}");
        assert!(why.contains("nothing came out of fuse for 10 s"), "{why}");
        assert!(
            why.contains("IMU sample 110: the last 10 are lost"),
            "{why}"
        );
        // a restarted acquire replays again: its end is to come
        w.source_goes_on();
        assert!(w.lost(at(100_000)).is_none());
    }

    #[test]
    fn a_stage_dead_after_the_end_gives_it_up_sooner() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut w = EndWatch::default();
        // a death before the end is not one after it
        w.stage_died(
            at(0),
            "then fuse (pid 1) died: signal 9 and was restarted".into(),
        );
        w.source_ended(at(10), 66, None);
        assert!(w.lost(at(2_100)).is_none());
        w.stage_died(
            at(20),
            "then fuse (pid 2) died: signal 9 and was restarted".into(),
        );
        assert!(w.lost(at(2_000)).is_none());
        let why = w.lost(at(2_030)).expect("2 s after the restart");
        assert!(why.contains("fuse (pid 2) died: signal 9"), "{why}");
        assert!(why.contains("no estimate came: all 66 are lost"), "{why}");
        assert!(why.contains("gave up 2 s later"), "{why}");
        // down when the end went by: the same
        let mut w = EndWatch::default();
        w.estimate(at(0), 66);
        w.source_ended(
            at(0),
            66,
            Some("while fuse was restarting (it had died)".into()),
        );
        let why = w.lost(at(2_000)).expect("2 s");
        assert!(why.contains("while fuse was restarting"), "{why}");
        assert!(why.contains("only the end of stream was lost"), "{why}");
    }
}
