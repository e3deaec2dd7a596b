//! Shared by the pipeline tests: a private namespace per test (its own
//! `ipc.prefix` and iceoryx2 prefix + root folder), a daemon child with a
//! bounded stop, taps, and checks that nothing is left in /dev/shm.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use altifuse_pipeline::recording::{Record, RecordingWriter};
use altifuse_pipeline::wire::{BaroSample, Header, ImuSample, BARO_MOBILE, BARO_REFERENCE};

pub const EXE: &str = env!("CARGO_BIN_EXE_altifuse");

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// A private namespace: nothing of another test (or a real daemon) is visible.
pub struct Namespace {
    pub dir: tempfile::TempDir,
    pub config: PathBuf,
    pub iox_prefix: String,
}

impl Namespace {
    /// `extra` is appended to the generated config (other sections).
    pub fn new(tag: &str, extra: &str) -> Self {
        Self::with_ipc(tag, "", extra)
    }

    /// As [`Namespace::new`], with `ipc` (lines) added to its `[ipc]` section.
    pub fn with_ipc(tag: &str, ipc: &str, extra: &str) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let n = COUNTER.fetch_add(1, Ordering::SeqCst);
        let id = format!("aft{}{}{}", tag, std::process::id(), n);
        let iox_prefix = format!("{id}_");
        let root = dir.path().join("iox2");
        let config = dir.path().join("config.toml");
        std::fs::write(
            &config,
            format!(
                "[ipc]\nprefix = \"{id}\"\niceoryx2_prefix = \"{iox_prefix}\"\niceoryx2_root = \"{}\"\n{ipc}\n{extra}",
                root.display()
            ),
        )
        .unwrap();
        Self {
            dir,
            config,
            iox_prefix,
        }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// Files of this namespace in /dev/shm.
    pub fn shm_files(&self) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir("/dev/shm")
            .map(|d| {
                d.filter_map(|e| e.ok())
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.starts_with(&self.iox_prefix))
                    .collect()
            })
            .unwrap_or_default();
        v.sort();
        v
    }

    /// Files (not folders) left under this namespace's iceoryx2 root.
    pub fn root_files(&self) -> Vec<PathBuf> {
        fn walk(p: &Path, out: &mut Vec<PathBuf>) {
            if let Ok(d) = std::fs::read_dir(p) {
                for e in d.flatten() {
                    let p = e.path();
                    if p.is_dir() {
                        walk(&p, out);
                    } else {
                        out.push(p);
                    }
                }
            }
        }
        let mut v = Vec::new();
        walk(&self.dir.path().join("iox2"), &mut v);
        v
    }

    /// Nodes of this namespace whose process died and whose resources are still there.
    pub fn dead_nodes(&self) -> usize {
        use iceoryx2::prelude::*;
        let (cfg, _) = altifuse_pipeline::Config::load(Some(&self.config)).unwrap();
        let iox = altifuse_pipeline::transport::iceoryx2_config(&cfg.ipc).unwrap();
        let mut dead = 0;
        Node::<altifuse_pipeline::transport::service::Service>::list(&iox, |n| {
            if let NodeState::Dead(_) = n {
                dead += 1;
            }
            CallbackProgression::Continue
        })
        .unwrap();
        dead
    }

    /// Nodes in this namespace's iceoryx2 nodes folder (a node's folder or
    /// monitor files) whose creating process is gone: what a killed process
    /// left, whether iceoryx2 lists it or not.
    pub fn nodes_of_gone_processes(&self) -> Vec<(u128, u32)> {
        let mut ids = std::collections::BTreeSet::new();
        if let Ok(d) = std::fs::read_dir(self.dir.path().join("iox2").join("nodes")) {
            for e in d.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                let name = name.strip_prefix(&self.iox_prefix).unwrap_or(&name);
                let digits: String = name.chars().take_while(|c| c.is_ascii_digit()).collect();
                if let Ok(id) = digits.parse::<u128>() {
                    ids.insert(id);
                }
            }
        }
        ids.into_iter()
            .map(|id| (id, altifuse_pipeline::transport::node_id_origin(id).0))
            .filter(|(_, pid)| !Path::new(&format!("/proc/{pid}")).exists())
            .collect()
    }

    /// Publisher data segments of this namespace in /dev/shm.
    pub fn shm_data_segments(&self) -> usize {
        self.shm_files()
            .iter()
            .filter(|f| f.ends_with(".data"))
            .count()
    }

    pub fn cmd(&self, sub: &str) -> Command {
        let mut c = Command::new(EXE);
        c.arg(sub).arg("--config").arg(&self.config);
        c
    }

    /// Starts `altifuse daemon` with `args`; its log goes to `daemon.log`.
    pub fn daemon(&self, args: &[&str]) -> Daemon {
        let log = std::fs::File::create(self.path("daemon.log")).unwrap();
        let child = self
            .cmd("daemon")
            .args(args)
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap();
        Daemon {
            child: Some(child),
            log: self.path("daemon.log"),
        }
    }

    /// `altifuse status --json`'s lines.
    fn status_json(&self) -> Vec<serde_json::Value> {
        let out = self
            .cmd("status")
            .args(["--json", "--wait", "1.2"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .collect()
    }

    /// `altifuse status --json`'s filter report (fuse's `<prefix>/filter`), if any.
    pub fn filter_status(&self) -> Option<serde_json::Value> {
        self.status_json()
            .into_iter()
            .find_map(|v| v.get("filter").cloned())
    }

    /// `altifuse status --json` → (stage, pid, rate_hz, dropped) per reporting stage.
    pub fn status(&self) -> Vec<(String, u32, f64, u64)> {
        self.status_json()
            .into_iter()
            .filter(|v| v.get("stage").is_some())
            .map(|v| {
                (
                    v["stage"].as_str().unwrap_or("").to_string(),
                    v["pid"].as_u64().unwrap_or(0) as u32,
                    v["rate_hz"].as_f64().unwrap_or(0.0),
                    v["dropped"].as_u64().unwrap_or(0),
                )
            })
            .collect()
    }

    /// Polls `status` until the four stages report (bounded).
    pub fn wait_for_stages(&self, timeout: Duration) -> Vec<(String, u32, f64, u64)> {
        let start = Instant::now();
        loop {
            let s = self.status();
            let names: Vec<&str> = s.iter().map(|x| x.0.as_str()).collect();
            if ["acquire", "project", "barocorr", "fuse"]
                .iter()
                .all(|n| names.contains(n))
                && s.iter().all(|x| x.2 > 0.0)
            {
                return s;
            }
            assert!(
                start.elapsed() < timeout,
                "stages did not all report within {timeout:?}: {s:?}"
            );
        }
    }

    /// Starts a tap (csv) whose rows are collected with their arrival time.
    pub fn tap(&self, what: &str) -> Tap {
        self.tap_with(&["--what", what])
    }

    /// Starts a tap (csv) with `args` (`--what …`, `--lag …`).
    pub fn tap_with(&self, args: &[&str]) -> Tap {
        let mut child = self
            .cmd("tap")
            .args(args)
            .args(["--format", "csv"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let rows = Arc::new(Mutex::new(Vec::new()));
        let stdout = child.stdout.take().unwrap();
        let r2 = rows.clone();
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if line.starts_with("seq") {
                    continue;
                }
                let f: Vec<&str> = line.split(',').collect();
                let seq: u64 = f[0].parse().unwrap();
                let t: f64 = f[1].parse().unwrap();
                r2.lock().unwrap().push((Instant::now(), seq, t));
            }
        });
        Tap {
            child: Some(child),
            rows,
            reader: Some(reader),
        }
    }
}

pub struct Daemon {
    pub child: Option<Child>,
    pub log: PathBuf,
}

impl Daemon {
    pub fn pid(&self) -> u32 {
        self.child.as_ref().unwrap().id()
    }

    /// The pid of the daemon's child running `altifuse stage <stage>`, if any.
    pub fn stage_pid(&self, stage: &str) -> Option<u32> {
        let pid = self.pid();
        let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).ok()?;
        for t in tasks.flatten() {
            let children = std::fs::read_to_string(t.path().join("children")).unwrap_or_default();
            for c in children.split_whitespace() {
                let cmd = std::fs::read(format!("/proc/{c}/cmdline")).unwrap_or_default();
                let args: Vec<&[u8]> = cmd.split(|b| *b == 0).collect();
                if args.len() > 2 && args[1] == b"stage" && args[2] == stage.as_bytes() {
                    return c.parse().ok();
                }
            }
        }
        None
    }

    /// Waits (bounded) for a stage process other than `not`; its pid.
    pub fn wait_stage_pid(&self, stage: &str, not: Option<u32>, timeout: Duration) -> u32 {
        let start = Instant::now();
        loop {
            match self.stage_pid(stage) {
                Some(p) if Some(p) != not => return p,
                _ => assert!(
                    start.elapsed() < timeout,
                    "no new {stage} process within {timeout:?}\n{}",
                    self.log()
                ),
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// SIGTERM, then waits (bounded); returns the exit status success.
    pub fn stop(&mut self, timeout: Duration) -> bool {
        self.stop_with(libc::SIGTERM, timeout)
    }

    /// Sends `signal`, then waits (bounded); returns the exit status success.
    pub fn stop_with(&mut self, signal: i32, timeout: Duration) -> bool {
        let mut c = self.child.take().unwrap();
        unsafe { libc::kill(c.id() as i32, signal) };
        wait_bounded(&mut c, timeout)
    }

    /// Waits until the log holds `needle` (bounded); the log then.
    pub fn wait_log(&self, needle: &str, timeout: Duration) -> String {
        let start = Instant::now();
        loop {
            let log = self.log();
            if log.contains(needle) {
                return log;
            }
            assert!(
                start.elapsed() < timeout,
                "no {needle:?} in the daemon's log within {timeout:?}:\n{log}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The pid of the running `stage` process, from its "<stage> running
    /// pid=N" log line (the first, or the `nth` after restarts; bounded).
    pub fn stage_pid_from_log(&self, stage: &str, nth: usize, timeout: Duration) -> u32 {
        let needle = format!("{stage} running pid=");
        let start = Instant::now();
        loop {
            let log = self.log();
            if let Some(pid) = log
                .match_indices(&needle)
                .nth(nth)
                .and_then(|(i, _)| log[i + needle.len()..].split_whitespace().next())
                .and_then(|p| p.parse().ok())
            {
                return pid;
            }
            assert!(
                start.elapsed() < timeout,
                "{stage} not running within {timeout:?}:\n{log}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for the daemon to exit by itself (bounded).
    pub fn wait(&mut self, timeout: Duration) -> bool {
        let mut c = self.child.take().unwrap();
        wait_bounded(&mut c, timeout)
    }
}

fn wait_bounded(c: &mut Child, timeout: Duration) -> bool {
    let start = Instant::now();
    loop {
        if let Ok(Some(s)) = c.try_wait() {
            return s.success();
        }
        if start.elapsed() > timeout {
            let _ = c.kill();
            let _ = c.wait();
            panic!("process {} did not exit within {timeout:?}", c.id());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            let start = Instant::now();
            while start.elapsed() < Duration::from_secs(5) {
                if let Ok(Some(_)) = c.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

pub struct Tap {
    pub child: Option<Child>,
    /// (arrival, seq, sensor time).
    pub rows: Arc<Mutex<Vec<(Instant, u64, f64)>>>,
    reader: Option<std::thread::JoinHandle<()>>,
}

impl Tap {
    pub fn rows(&self) -> Vec<(Instant, u64, f64)> {
        self.rows.lock().unwrap().clone()
    }

    /// Waits until at least `n` rows arrived (bounded).
    pub fn wait_rows(&self, n: usize, timeout: Duration) -> Vec<(Instant, u64, f64)> {
        let start = Instant::now();
        loop {
            let r = self.rows();
            if r.len() >= n {
                return r;
            }
            assert!(
                start.elapsed() < timeout,
                "tap got {} of {n} rows in {timeout:?}",
                r.len()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Ctrl-C; returns (exit success, stderr).
    pub fn detach(&mut self) -> (bool, String) {
        let mut c = self.child.take().unwrap();
        unsafe { libc::kill(c.id() as i32, libc::SIGINT) };
        let ok = wait_bounded(&mut c, Duration::from_secs(5));
        let mut err = String::new();
        if let Some(mut e) = c.stderr.take() {
            use std::io::Read;
            let _ = e.read_to_string(&mut err);
        }
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        (ok, err)
    }
}

impl Drop for Tap {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A synthetic recording: IMU at 200 Hz with an AHRS quaternion, a mobile
/// barometer at 50 Hz and a reference at 10 Hz, a slow up-down motion.
pub fn write_recording(path: &Path, seconds: f64) {
    let mut w = RecordingWriter::new(std::io::BufWriter::new(
        std::fs::File::create(path).unwrap(),
    ))
    .unwrap();
    let n = (seconds * 200.0) as usize;
    // a tiny LCG: deterministic noise without another dependency
    let mut state = 0x2545F4914F6CDD1Du64;
    let mut noise = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    for i in 0..n {
        let t = i as f64 * 0.005;
        let h = 1.5 * (1.0 - (0.5 * t).cos());
        let a = 1.5 * 0.25 * (0.5 * t).cos();
        let imu = ImuSample {
            header: Header {
                sensor_time_s: t,
                ..Header::default()
            },
            accel_mps2: [0.05 * noise(), 0.05 * noise(), 9.81 + a + 0.05 * noise()],
            gyro_rps: [0.01 * noise(), 0.01 * noise(), 0.01 * noise()],
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            has_orientation: 1,
            _reserved: 0,
        };
        w.write(&Record::Imu(imu)).unwrap();
        let baro = |src: u32, p: f64| BaroSample {
            header: Header {
                sensor_time_s: t,
                ..Header::default()
            },
            pressure_pa: p,
            temperature_c: 20.0,
            source: src,
            _reserved: 0,
        };
        if i % 4 == 1 {
            let p = 101325.0 - 12.0 * h + 0.5 * noise();
            w.write(&Record::Baro(baro(BARO_MOBILE, p))).unwrap();
        }
        if i % 20 == 3 {
            let p = 101300.0 + 0.02 * t + 0.3 * noise();
            w.write(&Record::Baro(baro(BARO_REFERENCE, p))).unwrap();
        }
    }
    w.flush().unwrap();
}

/// The offline chain over `path`, as `altifuse replay` reads a file
/// (bad lines skipped): the estimate v1 text.
pub fn offline_estimates(path: &Path, cfg: &altifuse_pipeline::Config) -> Vec<u8> {
    use altifuse_pipeline::estimate::EstimateWriter;
    use altifuse_pipeline::recording::RecordingReader;
    use altifuse_pipeline::wire::HeightEstimate;
    let mut r = RecordingReader::open(path).unwrap();
    let mut est = altifuse_stages::Estimator::new(cfg);
    let mut w = EstimateWriter::new(Vec::new()).unwrap();
    let mut out = HeightEstimate::default();
    while let Some(rec) = r.next_checked() {
        if let Ok(rec) = rec {
            if est.push(&rec, &mut out) {
                w.write(&out).unwrap();
            }
        }
    }
    w.into_inner()
}
