//! The real pipeline: `altifuse daemon` started with a private namespace
//! and the variant's placement, measured as one more consumer of its
//! fused-estimate service; and `--attach` to a daemon already running.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

use altifuse_pipeline::config::{SourceKind, WaitMode};
use altifuse_pipeline::transport::{
    is_eos, Inlet, Transport, Waiter, ESTIMATE, STAGE_NAMES, STATUS,
};
use altifuse_pipeline::wait::StageWait;
use altifuse_pipeline::wire::{monotonic_ns, HeightEstimate};
use altifuse_pipeline::Config;

use super::chains::{Children, Role};
use super::cpu::{CpuAccount, Target};
use super::iox::{Namespace, WaitStrategy};
use super::measure::{Measure, Slice};
use super::report::{Kind, Summary, VariantReport};
use super::stats::Recorder;
use super::work::pin_current;
use super::{Args, Spec};

/// The `altifuse` binary: the one given, or the one built next to this bench.
pub fn locate_altifuse(given: Option<&Path>) -> Option<PathBuf> {
    if let Some(p) = given {
        return Some(p.to_path_buf());
    }
    let exe = std::env::current_exe().ok()?;
    let dir = exe.parent()?;
    // target/<profile>/altifuse-bench, or target/<profile>/deps/… under tests
    [dir.join("altifuse"), dir.parent()?.join("altifuse")]
        .into_iter()
        .find(|p| p.is_file())
}

/// The stage an `altifuse stage <name>` command line runs (NUL-separated argv).
pub fn stage_of_cmdline(cmdline: &[u8]) -> Option<&'static str> {
    let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
    let exe = std::str::from_utf8(args.first()?).ok()?;
    if exe.rsplit('/').next() != Some("altifuse") {
        return None;
    }
    let i = args.iter().position(|a| *a == b"stage")?;
    let name = args.get(i + 1)?;
    ["acquire", "project", "barocorr", "fuse"]
        .into_iter()
        .find(|s| s.as_bytes() == *name)
}

/// The `altifuse stage …` processes (of parent `ppid`, or any): (stage, pid).
pub fn stage_processes(ppid: Option<u32>) -> Vec<(String, Target)> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in dir.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        if let Some(want) = ppid {
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
            if parent_of_stat(&stat) != Some(want) {
                continue;
            }
        }
        let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        if let Some(s) = stage_of_cmdline(&cmd) {
            out.push((s.to_string(), Target::Process(pid)));
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// Field 4 (ppid) of /proc/<pid>/stat.
pub fn parent_of_stat(stat: &str) -> Option<u32> {
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_ascii_whitespace().nth(1)?.parse().ok()
}

/// Sleeps on the estimate service's event (at most `timeout_ms`), then
/// hands every queued estimate to `on`, stamped with its arrival time.
fn drain_estimates(
    inlet: &Inlet<HeightEstimate>,
    timeout_ms: i32,
    mut on: impl FnMut(&HeightEstimate, u64),
) {
    let mut pfd = libc::pollfd {
        fd: inlet.fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one pollfd we own; the listener's fd outlives the call.
    unsafe { libc::poll(&mut pfd, 1, timeout_ms) };
    inlet.clear_events();
    while let Some(e) = inlet.receive() {
        let t = monotonic_ns();
        if !is_eos(&e.header) {
            on(&e, t);
        }
    }
}

/// Waits per `w` (the stages' own strategy), then hands every queued
/// estimate to `on`, stamped with its arrival time (drain, clear, drain:
/// the clear is off the estimate's path).
fn wait_estimates(
    inlet: &Inlet<HeightEstimate>,
    w: &mut StageWait,
    waiter: &Waiter,
    timeout_ms: i32,
    mut on: impl FnMut(&HeightEstimate, u64),
) {
    let fds = [inlet.fd()];
    w.wait(waiter, &fds, timeout_ms, || inlet.has_samples());
    for pass in 0..2 {
        if pass == 1 {
            inlet.clear_events();
        }
        while let Some(e) = inlet.receive() {
            let t = monotonic_ns();
            if !is_eos(&e.header) {
                on(&e, t);
                w.observe(&e.header);
            }
        }
    }
}

/// SCHED_FIFO priority of every stage (and the consumer) in `+fifo` variants.
pub const FIFO_PRIORITY: i32 = 10;

/// The calling thread under SCHED_FIFO at `prio`, or back to normal (None).
pub fn set_fifo(prio: Option<i32>) -> bool {
    let (policy, p) = match prio {
        Some(p) => (libc::SCHED_FIFO, p),
        None => (libc::SCHED_OTHER, 0),
    };
    let sp = libc::sched_param { sched_priority: p };
    // SAFETY: plain syscall on the calling thread with a valid sched_param.
    unsafe { libc::sched_setscheduler(0, policy, &sp) == 0 }
}

/// Longest the daemon may take to deliver its first estimate.
const DAEMON_STARTUP_MAX_NS: u64 = 20_000_000_000;

/// One slice of the real pipeline: `altifuse daemon` in a private
/// namespace, the variant's placement in its config, the simulator at
/// `rate_hz`; we are one more subscriber of its estimate service.
///
/// With `replay` (a recording at [`REPLAY_RATE_HZ`]) the source is that
/// recording replayed at `rate_hz / REPLAY_RATE_HZ` × real time instead of
/// the simulator (whose rate is capped): the max-rate search uses it.
pub fn daemon_slice(
    bin: &Path,
    spec: &Spec,
    rate_hz: f64,
    replay: Option<&Path>,
    slice: Slice,
    rec: &mut Recorder,
    cpu: &mut CpuAccount,
) -> Result<Vec<String>> {
    let ns = Namespace::unique("d");
    let mut cfg = Config::default();
    cfg.ipc.iceoryx2_prefix = ns.prefix.clone();
    cfg.ipc.iceoryx2_root = ns.root.clone();
    match replay {
        None => cfg.source.imu_rate_hz = rate_hz,
        Some(file) => {
            cfg.source.kind = SourceKind::Replay;
            cfg.source.file = file.to_string_lossy().into_owned();
            cfg.source.speed = rate_hz / REPLAY_RATE_HZ;
        }
    }
    let res = daemon_slice_in(bin, spec, &ns, &cfg, slice, rec, cpu);
    ns.remove_leftovers();
    res
}

/// IMU rate of the recording the max-rate search replays.
pub const REPLAY_RATE_HZ: f64 = 200.0;

/// Writes the recording the max-rate search replays (the simulator, office scenario).
pub fn make_replay_recording(bin: &Path, dir: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let out = dir.join("max-rate-office.csv");
    let st = Command::new(bin)
        .args([
            "simulate",
            "--scenario",
            "office",
            "--imu-rate-hz",
            "200",
            "--out",
        ])
        .arg(&out)
        .stdout(Stdio::null())
        .status()
        .with_context(|| format!("running {} simulate", bin.display()))?;
    if !st.success() {
        bail!("{} simulate failed: {st}", bin.display());
    }
    Ok(out)
}

fn daemon_slice_in(
    bin: &Path,
    spec: &Spec,
    ns: &Namespace,
    cfg: &Config,
    slice: Slice,
    rec: &mut Recorder,
    cpu: &mut CpuAccount,
) -> Result<Vec<String>> {
    let mut cfg = cfg.clone();
    let p = spec.placement;
    cfg.stages.acquire.core = p.core(Role::Acquire);
    cfg.stages.project.core = p.core(Role::Project);
    cfg.stages.barocorr.core = p.core(Role::Barocorr);
    cfg.stages.fuse.core = p.core(Role::Fuse);
    cfg.stages.wait = match spec.wait {
        WaitStrategy::Event => WaitMode::Event,
        WaitStrategy::Hybrid => WaitMode::Hybrid,
    };
    if spec.fifo {
        for st in [
            &mut cfg.stages.acquire,
            &mut cfg.stages.project,
            &mut cfg.stages.barocorr,
            &mut cfg.stages.fuse,
        ] {
            st.fifo_priority = Some(FIFO_PRIORITY);
        }
    }
    std::fs::create_dir_all(&ns.root).with_context(|| format!("creating {}", ns.root))?;
    let cfg_path = PathBuf::from(&ns.root).join("daemon.toml");
    std::fs::write(&cfg_path, toml::to_string(&cfg).context("config to TOML")?)
        .with_context(|| format!("writing {}", cfg_path.display()))?;
    let log_path = PathBuf::from(&ns.root).join("daemon.log");
    let log = std::fs::File::create(&log_path).context("daemon log")?;

    // subscribe first, so the first estimates are not missed
    let t = Transport::new("bench-consumer", &cfg.ipc)?;
    let inlet = t.subscriber(&ESTIMATE)?;
    let mut kids = Children::default();
    let child = Command::new(bin)
        .arg("daemon")
        .arg("--config")
        .arg(&cfg_path)
        // the stages' exit line has the hybrid wait's own figures
        .env("RUST_LOG", "warn,altifuse::pipeline::stages=info")
        .stdin(Stdio::null())
        .stdout(log.try_clone().context("daemon log")?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("starting {} daemon", bin.display()))?;
    let daemon_pid = child.id();
    kids.list.push(("daemon".into(), child));

    // the daemon sets its own schedule (and its simulator needs a while to
    // build the scenario, longer at high rates): measure from its first estimate
    let mut notes = Vec::new();
    let mut stages = Vec::new();
    let warmup_ns = slice.measure_from_ns - slice.start_ns;
    let length_ns = slice.end_ns - slice.measure_from_ns;
    let give_up = monotonic_ns() + DAEMON_STARTUP_MAX_NS;
    let mut first = None;
    while first.is_none() && monotonic_ns() < give_up {
        drain_estimates(&inlet, 20, |e, t| {
            rec.observe_counter_only(e.header.imu_count);
            first.get_or_insert(t);
        });
        if kids
            .list
            .iter_mut()
            .any(|(_, c)| c.try_wait().ok().flatten().is_some())
        {
            let log = std::fs::read_to_string(&log_path).unwrap_or_default();
            let last = log.lines().last().unwrap_or("").to_string();
            bail!("the daemon exited during start-up: {last}");
        }
    }
    let Some(first) = first else {
        // SAFETY: kill(2) of the daemon we started, so it stops its stages in order
        unsafe { libc::kill(daemon_pid as i32, libc::SIGTERM) };
        kids.wait_all(Duration::from_secs(5));
        let log = std::fs::read_to_string(&log_path).unwrap_or_default();
        let why = log
            .lines()
            .find(|l| l.contains("error"))
            .unwrap_or("no error in its log")
            .to_string();
        bail!(
            "no estimate from the daemon within {} s: {why}",
            DAEMON_STARTUP_MAX_NS / 1_000_000_000
        );
    };
    let slice = Slice {
        start_ns: first,
        measure_from_ns: first + warmup_ns,
        end_ns: first + warmup_ns + length_ns,
    };
    while monotonic_ns() < slice.measure_from_ns {
        drain_estimates(&inlet, 20, |e, _| {
            rec.observe_counter_only(e.header.imu_count)
        });
        if stages.len() < 4 {
            stages = stage_processes(Some(daemon_pid));
        }
    }
    if stages.len() < 4 {
        notes.push(format!(
            "found {} of 4 stage processes for CPU accounting",
            stages.len()
        ));
    }
    let first_pids: Vec<(String, Target)> = stages.clone();
    pin_current(p.core(Role::Consumer));
    // the consumer waits as the stages do
    let mut w = StageWait::new(&cfg.stages, 1.0);
    w.apply_process_settings();
    let waiter = Waiter::new(&[inlet.fd()]).context("consumer epoll")?;
    if spec.fifo && !set_fifo(Some(FIFO_PRIORITY)) {
        notes.push("the consumer could not switch to SCHED_FIFO".into());
    }
    let mut meas = Measure::new(rec, cpu, slice, stages);
    while !meas.over(monotonic_ns(), 300_000_000) {
        wait_estimates(&inlet, &mut w, &waiter, 50, |e, t| {
            meas.sample(&e.header, e.header.imu_count, t)
        });
        meas.tick(monotonic_ns());
    }
    meas.finish();
    if spec.fifo {
        set_fifo(None);
    }
    // SAFETY: plain prctl; 0 restores the thread's default timer slack.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 0 as libc::c_ulong, 0, 0, 0) };
    pin_current(None);
    if w.mode() == WaitMode::Hybrid {
        notes.push(format!("consumer {}", w.summary()));
    }
    if stage_processes(Some(daemon_pid)) != first_pids {
        notes.push("a stage process was restarted during the slice".into());
    }
    // SAFETY: plain kill(2) of the daemon we started; it stops its stages in order.
    unsafe { libc::kill(daemon_pid as i32, libc::SIGTERM) };
    notes.extend(kids.wait_all(Duration::from_secs(5)));
    drop((inlet, t));
    let log = std::fs::read_to_string(&log_path).unwrap_or_default();
    notes.extend(wait_lines(&log));
    if notes
        .iter()
        .any(|n| n.contains("exited") || n.contains("killed"))
    {
        let tail = std::fs::read_to_string(&log_path).unwrap_or_default();
        let tail: String = tail.lines().rev().take(3).collect::<Vec<_>>().join(" | ");
        notes.push(format!("daemon log: {tail}"));
    }
    Ok(notes)
}

/// The stages' "wait hybrid: …" exit lines of a daemon log, ANSI colours removed.
pub fn wait_lines(log: &str) -> Vec<String> {
    log.lines()
        .filter_map(|l| {
            let mut plain = String::with_capacity(l.len());
            let mut esc = false;
            for c in l.chars() {
                match (esc, c) {
                    (false, '\u{1b}') => esc = true,
                    (true, 'm') => esc = false,
                    (true, _) => {}
                    (false, c) => plain.push(c),
                }
            }
            let i = plain.find("wait hybrid:")?;
            let stage = plain
                .split("stage=")
                .nth(1)
                .map(|s| s.trim_matches('"').to_string())
                .unwrap_or_default();
            let body = plain[i..].split(" stage=").next().unwrap_or("").trim();
            Some(format!("{stage} {body}"))
        })
        .collect()
}

/// `--attach`: one more consumer of a running daemon (its config names the
/// services), for `--seconds`; nothing is started or changed.
pub fn attach(args: &Args) -> Result<()> {
    let (cfg, path) = Config::load(args.config.as_deref())?;
    let rate = cfg.source.imu_rate_hz;
    let t = Transport::new("bench-attach", &cfg.ipc)
        .context("attaching to the daemon's iceoryx2 namespace")?;
    let inlet = t.subscriber(&ESTIMATE)?;
    let status = t.subscriber(&STATUS)?;
    if inlet.publishers() == 0 {
        bail!(
            "no daemon is publishing {}/{} (config {}): start one with `altifuse daemon`",
            cfg.ipc.prefix,
            ESTIMATE.suffix,
            path.map_or("built-in defaults".into(), |p| p.display().to_string())
        );
    }
    let cap = ((args.seconds + 3.0) * rate) as usize + 1024;
    let mut rec = Recorder::new(rate, cap);
    let mut cpu = CpuAccount::default();
    // the stages' pids, from their once-a-second status reports
    let mut stages: Vec<(String, Target)> = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(2200) && stages.len() < 4 {
        drain_estimates(&inlet, 50, |e, _| {
            rec.observe_counter_only(e.header.imu_count)
        });
        while let Some(s) = status.receive() {
            let name = STAGE_NAMES
                .get(s.stage as usize)
                .copied()
                .unwrap_or("stage");
            if s.stage < 4 && !stages.iter().any(|(n, _)| n == name) {
                stages.push((name.to_string(), Target::Process(s.pid)));
            }
        }
    }
    if stages.len() < 4 {
        stages = stage_processes(None);
    }
    let now = monotonic_ns();
    let slice = Slice {
        start_ns: now,
        measure_from_ns: now,
        end_ns: now + (args.seconds * 1e9) as u64,
    };
    let mut meas = Measure::new(&mut rec, &mut cpu, slice, stages);
    while !meas.over(monotonic_ns(), 100_000_000) {
        drain_estimates(&inlet, 50, |e, t| {
            meas.sample(&e.header, e.header.imu_count, t)
        });
        meas.tick(monotonic_ns());
    }
    meas.finish();
    let v = VariantReport::from_recorder(
        "attached",
        Kind::Attached,
        "event",
        "as running",
        false,
        rate,
        1,
        slice.measured_s(),
        &rec,
        &cpu,
        vec![],
    );
    let summary = Summary::build(
        vec![v],
        (f64::NAN, "not measured (--attach)".into(), Vec::new()),
        rate,
        args.seconds,
        1,
    );
    print!("{}", summary.table());
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_string_pretty(&summary.to_json())?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recognises_stage_command_lines() {
        assert_eq!(
            stage_of_cmdline(b"/x/target/release/altifuse\0stage\0fuse\0--config\0c.toml\0"),
            Some("fuse")
        );
        assert_eq!(
            stage_of_cmdline(b"altifuse\0stage\0acquire\0"),
            Some("acquire")
        );
        assert_eq!(stage_of_cmdline(b"altifuse\0daemon\0"), None);
        assert_eq!(stage_of_cmdline(b"altifuse-bench\0stage\0fuse\0"), None);
        assert_eq!(stage_of_cmdline(b"altifuse\0stage\0"), None);
        assert_eq!(stage_of_cmdline(b""), None);
    }

    #[test]
    fn wait_lines_are_found_without_colours() {
        let log = "\u{1b}[2m2026\u{1b}[0m \u{1b}[32m INFO\u{1b}[0m x: wait hybrid: 3 timer wakes \u{1b}[3mstage\u{1b}[0m\u{1b}[2m=\u{1b}[0m\"fuse\"\nother line\n";
        assert_eq!(
            wait_lines(log),
            vec!["fuse wait hybrid: 3 timer wakes".to_string()]
        );
    }

    #[test]
    fn parent_pid_from_stat() {
        assert_eq!(parent_of_stat("42 (a b) S 7 42 42 0"), Some(7));
        assert_eq!(parent_of_stat("garbage"), None);
    }
}
