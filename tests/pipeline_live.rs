//! The live daemon on the simulator: 200 Hz end to end through the four
//! processes, consumers that come and go, and `kill -9` of each stage.

mod pipeline_support;

use std::time::{Duration, Instant};

use pipeline_support::*;

#[test]
fn flows_at_200_hz_and_late_consumers_come_and_go_undisturbed() {
    let ns = Namespace::new("flow", "");
    let mut d = ns.daemon(&[]);
    let stages = ns.wait_for_stages(Duration::from_secs(20));
    let first = ns.tap("estimate");
    let rows = first.wait_rows(1, Duration::from_secs(10));
    let t0 = rows[0].0;

    // a late consumer gets data; detaching it (Ctrl-C) is clean
    let mut late = ns.tap("vertical");
    late.wait_rows(50, Duration::from_secs(10));
    let (ok, err) = late.detach();
    assert!(ok, "tap did not exit cleanly: {err}");
    assert!(err.contains("lost by this tap"), "{err}");
    let mut baro = ns.tap("baro");
    baro.wait_rows(5, Duration::from_secs(10));
    assert!(baro.detach().0);

    // 3 s of estimates at the first consumer, measured by wall clock
    std::thread::sleep(Duration::from_secs(3).saturating_sub(t0.elapsed()));
    let rows = first.rows();
    let wall = rows
        .last()
        .unwrap()
        .0
        .duration_since(rows[0].0)
        .as_secs_f64();
    let rate = (rows.len() - 1) as f64 / wall;
    eprintln!("end-to-end estimate rate at a consumer: {rate:.1} Hz over {wall:.2} s");
    assert!((180.0..=220.0).contains(&rate), "rate {rate} Hz");
    // consecutive estimates: the sensor clock advances by exactly one IMU period
    let gaps = rows
        .windows(2)
        .filter(|w| (w[1].2 - w[0].2 - 0.005).abs() > 1e-6)
        .count();
    assert_eq!(
        gaps, 0,
        "the first consumer missed samples while others came and went"
    );

    // nothing was dropped anywhere in the chain
    let st = ns.status();
    for (name, _, rate, dropped) in &st {
        eprintln!("status {name}: {rate:.1} Hz, {dropped} dropped");
        assert_eq!(*dropped, 0, "{name} dropped samples: {st:?}");
    }
    let fuse = st.iter().find(|s| s.0 == "fuse").unwrap();
    assert!((180.0..=220.0).contains(&fuse.2), "{st:?}");
    // the filter's own report: barometer samples fused, none rejected on the
    // plain simulator, and a noise model that fits it (mean NIS near 1; the
    // real phones in ../shared/data give 13 and more)
    let f = ns.filter_status().expect("no filter report");
    assert_eq!(f["pid"].as_u64(), Some(fuse.1 as u64), "{f}");
    assert!(f["baro_fused"].as_u64().unwrap() > 20, "{f}");
    assert_eq!(f["baro_rejected"].as_u64(), Some(0), "{f}");
    let nis = f["mean_nis"].as_f64().unwrap();
    assert!(nis > 0.3 && nis < 3.0, "{f}");
    drop(stages);

    drop(first);
    assert!(d.stop(Duration::from_secs(10)), "{}", d.log());
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
    assert!(ns.root_files().is_empty(), "left: {:?}", ns.root_files());
}

#[test]
fn kill_9_of_each_stage_is_restarted_and_flow_resumes_within_1_s() {
    let ns = Namespace::new("kill", "");
    let mut d = ns.daemon(&[]);
    ns.wait_for_stages(Duration::from_secs(20));
    let tap = ns.tap("estimate");
    tap.wait_rows(100, Duration::from_secs(10));
    let data_before = ns.shm_data_segments();

    for stage in ["acquire", "project", "barocorr", "fuse"] {
        let st = ns.status();
        let pid = st.iter().find(|s| s.0 == stage).unwrap().1;
        let killed_at = Instant::now();
        unsafe { libc::kill(pid as i32, libc::SIGKILL) };
        // the first estimate computed after the kill reaches the consumer
        let resumed = loop {
            let rows = tap.rows();
            if let Some(r) = rows
                .iter()
                .find(|r| r.0 > killed_at + Duration::from_millis(30))
            {
                break r.0.duration_since(killed_at);
            }
            assert!(
                killed_at.elapsed() < Duration::from_secs(5),
                "no estimate within 5 s after killing {stage}\n{}",
                d.log()
            );
            std::thread::sleep(Duration::from_millis(5));
        };
        // a new process took its place
        let new_pid = loop {
            let st = ns.status();
            match st.iter().find(|s| s.0 == stage) {
                Some(s) if s.1 != pid => break s.1,
                _ => assert!(
                    killed_at.elapsed() < Duration::from_secs(10),
                    "{stage} not restarted"
                ),
            }
        };
        // flow keeps going after the restart
        let n = tap.rows().len();
        tap.wait_rows(n + 100, Duration::from_secs(5));
        eprintln!("kill -9 {stage} (pid {pid} → {new_pid}): estimates again after {resumed:?}");
        assert!(
            resumed < Duration::from_secs(1),
            "{stage}: flow resumed after {resumed:?}"
        );
        // what the dead process left was removed: no dead node, and as
        // many publisher data segments as before
        let start = Instant::now();
        while (ns.dead_nodes() != 0 || ns.shm_data_segments() != data_before)
            && start.elapsed() < Duration::from_secs(2)
        {
            std::thread::sleep(Duration::from_millis(20));
        }
        assert_eq!(ns.dead_nodes(), 0, "stale node after killing {stage}");
        assert_eq!(
            ns.shm_data_segments(),
            data_before,
            "stale shared memory after killing {stage}: {:?}",
            ns.shm_files()
        );
    }
    drop(tap);
    assert!(d.stop(Duration::from_secs(10)), "{}", d.log());
    assert!(d_log_mentions_restarts(&ns));
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
    assert!(ns.root_files().is_empty(), "left: {:?}", ns.root_files());
}

/// fuse's filter report: (imu_samples, pid), polled until there is one.
fn fuse_filter(ns: &Namespace) -> (u64, u64) {
    let start = Instant::now();
    loop {
        if let Some(f) = ns.filter_status() {
            return (
                f["imu_samples"].as_u64().unwrap(),
                f["pid"].as_u64().unwrap(),
            );
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "no filter report"
        );
    }
}

/// A stage stopped (SIGSTOP) for 2.5 s on a live daemon, then continued:
/// its backlog reaches fuse after the merge skipped it, seq and clock 2.5 s
/// behind. fuse took that for a new run of the source: it threw its filter
/// away (height back to zero, counters reset) and logged "a new run" though
/// no stage had died. Now a late sample is told from a new run by when it
/// was acquired, and no stage starts afresh; the late heights are dropped
/// (the filter would take each as the height now).
#[test]
fn a_stage_stalled_for_seconds_is_not_a_new_run() {
    let ns = Namespace::new("stall", "");
    let mut d = ns.daemon(&[]);
    let st = ns.wait_for_stages(Duration::from_secs(20));
    let mut tap = ns.tap("estimate");
    tap.wait_rows(100, Duration::from_secs(10));
    // enough IMU samples in the filter that a reset shows: more than the
    // ~3 s (600 samples) that follow a stall
    let start = Instant::now();
    let mut before = fuse_filter(&ns);
    while before.0 < 1500 {
        assert!(start.elapsed() < Duration::from_secs(30), "{before:?}");
        std::thread::sleep(Duration::from_millis(500));
        before = fuse_filter(&ns);
    }
    for (stage, stall) in [
        ("barocorr", 2.5),
        ("project", 2.5),
        ("fuse", 2.5),
        ("acquire", 4.0),
    ] {
        let pid = st.iter().find(|s| s.0 == stage).unwrap().1 as i32;
        unsafe { libc::kill(pid, libc::SIGSTOP) };
        std::thread::sleep(Duration::from_secs_f64(stall));
        unsafe { libc::kill(pid, libc::SIGCONT) };
        std::thread::sleep(Duration::from_secs(3));
        let after = fuse_filter(&ns);
        eprintln!(
            "{stage} stopped {stall} s: fuse's filter took {before:?} → {after:?} IMU samples"
        );
        assert_eq!(after.1, before.1, "fuse restarted\n{}", d.log());
        assert!(
            after.0 > before.0,
            "fuse's filter started afresh after {stage} stopped {stall} s: {before:?} → {after:?}\n{}",
            d.log()
        );
        before = after;
        let log = d.log();
        assert!(
            !log.contains("new run"),
            "{stage} stopped {stall} s:\n{log}"
        );
        if stage == "barocorr" {
            // its backlog came after the IMU samples fused meanwhile: dropped
            assert!(log.contains("were dropped"), "{log}");
        }
    }
    // no stage died, and estimates still flow
    let n = tap.rows().len();
    tap.wait_rows(n + 100, Duration::from_secs(5));
    let (ok, err) = tap.detach();
    assert!(ok, "{err}");
    let now = ns.status();
    for (name, pid, _, _) in &st {
        assert!(
            now.iter().any(|s| &s.0 == name && s.1 == *pid),
            "{name} restarted: {now:?}"
        );
    }
    assert!(d.stop(Duration::from_secs(10)), "{}", d.log());
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

fn d_log_mentions_restarts(ns: &Namespace) -> bool {
    let log = std::fs::read_to_string(ns.path("daemon.log")).unwrap_or_default();
    ["acquire", "project", "barocorr", "fuse"]
        .iter()
        .all(|s| log.contains("stage died; restarting") && log.contains(s))
}

#[test]
fn record_and_tap_attach_to_a_running_daemon() {
    use altifuse_pipeline::recording::RecordingReader;
    let ns = Namespace::new("rec", "");
    let mut d = ns.daemon(&[]);
    ns.wait_for_stages(Duration::from_secs(20));
    let out = ns.path("session");
    let mut rec = ns
        .cmd("record")
        .arg("--out")
        .arg(&out)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // ndjson tap, bounded by --count
    let o = ns
        .cmd("tap")
        .args(["--what", "estimate", "--format", "ndjson", "--count", "20"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("waiting for the daemon"), "{err}");
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 20);
    assert!(lines
        .iter()
        .all(|v| v["height_m"].is_f64() && v["latency_us"].is_f64()));

    std::thread::sleep(Duration::from_millis(1500));
    unsafe { libc::kill(rec.id() as i32, libc::SIGINT) };
    let start = Instant::now();
    while rec.try_wait().unwrap().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "record did not stop"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut r = RecordingReader::open(&out.join("recording.csv")).unwrap();
    let (mut imu, mut bad) = (0, 0);
    while let Some(x) = r.next_checked() {
        match x {
            Ok(altifuse_pipeline::recording::Record::Imu(_)) => imu += 1,
            Ok(_) => {}
            Err(_) => bad += 1,
        }
    }
    assert_eq!(bad, 0);
    assert!(imu > 200, "{imu} IMU rows in 1.5 s");
    let est = altifuse_pipeline::estimate::read_estimates(&out.join("estimates.csv")).unwrap();
    assert!(est.len() > 200, "{} estimates", est.len());
    assert!(d.stop(Duration::from_secs(10)));
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

/// A record folder holds one session: a second recorder on the daemon's
/// own `--record` folder used to be accepted (their lines interleaved in
/// one recording.csv, which then failed to replay), and a folder holding an
/// older session was written over (`record --out` with no daemon running
/// truncated its recording.csv at once; a `run2/` of the old session stayed,
/// claiming to continue the new one). Both are refused now, the old files
/// untouched.
#[test]
fn a_record_folder_in_use_or_holding_a_session_is_refused() {
    let ns = Namespace::new("recdir", "");
    let out = ns.path("session");
    let mut d = ns.daemon(&["--record", out.to_str().unwrap()]);
    ns.wait_for_stages(Duration::from_secs(20));
    let mut record = ns.cmd("record");
    record.arg("--out").arg(&out);
    let o = output_within(record, Duration::from_secs(10));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "a second recorder ran: {err}");
    assert!(err.contains("another recorder is writing into"), "{err}");
    assert!(d.stop(Duration::from_secs(10)), "{}", d.log());
    // the daemon's session replays: nothing else wrote into it
    let recorded = std::fs::read(out.join("recording.csv")).unwrap();
    let o = std::process::Command::new(EXE)
        .arg("replay")
        .arg(out.join("recording.csv"))
        .args(["--out", "-"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // an older session's folder (with a later run's folder) is refused by
    // `record` (no daemon runs) and by `daemon --record`, before anything
    // starts, naming the file
    std::fs::create_dir_all(out.join("run2")).unwrap();
    let mut record = ns.cmd("record");
    record.arg("--out").arg(&out);
    let mut daemon = ns.cmd("daemon");
    daemon.arg("--record").arg(&out);
    for (what, cmd) in [("record", record), ("daemon --record", daemon)] {
        let o = output_within(cmd, Duration::from_secs(20));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{what} ran: {err}");
        assert!(
            err.contains("holds a recording already") && err.contains("recording.csv"),
            "{what}: {err}"
        );
        assert_eq!(
            std::fs::read(out.join("recording.csv")).unwrap(),
            recorded,
            "{what}"
        );
    }
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

#[test]
fn a_tap_started_before_the_daemon_says_it_waits_then_prints() {
    let ns = Namespace::new("early", "");
    let mut tap = ns.tap("estimate");
    std::thread::sleep(Duration::from_millis(300));
    assert!(tap.rows().is_empty());
    let mut d = ns.daemon(&[]);
    let rows = tap.wait_rows(50, Duration::from_secs(30));
    assert!(rows.windows(2).all(|w| w[1].1 > w[0].1), "seq not rising");
    let (ok, err) = tap.detach();
    assert!(ok, "{err}");
    assert!(
        err.contains("nothing publishes on") && err.contains("waiting for the daemon"),
        "{err}"
    );
    assert!(d.stop(Duration::from_secs(10)));
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

#[test]
fn a_smoothed_tap_prints_the_estimates_a_lag_later() {
    let ns = Namespace::new("smtap", "");
    let mut d = ns.daemon(&[]);
    ns.wait_for_stages(Duration::from_secs(20));
    // the daemon's own estimates meanwhile, to compare by seq
    let live = ns
        .cmd("tap")
        .args([
            "--what", "estimate", "--format", "ndjson", "--count", "1000",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let o = ns
        .cmd("tap")
        .args([
            "--what", "smoothed", "--lag", "1", "--format", "ndjson", "--count", "30",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("30 smoothed estimates (lag 1 s)"), "{err}");
    let rows: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 30);
    let f = |r: &serde_json::Value, k: &str| r[k].as_f64().unwrap();
    for w in rows.windows(2) {
        // consecutive IMU samples (200 Hz), in order
        assert!(w[1]["seq"].as_u64() > w[0]["seq"].as_u64());
        let dt = f(&w[1], "t") - f(&w[0], "t");
        assert!(dt > 0.0 && dt < 0.0075, "{dt}");
    }
    for r in &rows {
        assert!(
            f(r, "height_m").is_finite() && f(r, "height_std_m") > 0.0,
            "{r}"
        );
        // printed at least the lag after it was acquired
        assert!(f(r, "latency_us") >= 1e6, "{r}");
    }
    // it starts from the daemon's estimate, on the daemon's origin: its
    // first row continues the daemon's height, and the rest stay near it.
    // The two are different estimates of the same height: the daemon's
    // jumps by a few cm at each barometer sample, the smoothed one does not,
    // so they differ by up to about the daemon's stated std (a first row
    // 0.029 m off failed a fixed 0.02 m bound once, on a loaded machine).
    let live = live.wait_with_output().unwrap();
    let theirs: std::collections::HashMap<u64, (f64, f64)> = String::from_utf8_lossy(&live.stdout)
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .map(|v| {
            let g = |k: &str| v[k].as_f64().unwrap();
            (
                v["seq"].as_u64().unwrap(),
                (g("height_m"), g("height_std_m")),
            )
        })
        .collect();
    let common: Vec<(f64, f64)> = rows
        .iter()
        .filter_map(|r| {
            theirs
                .get(&r["seq"].as_u64().unwrap())
                .map(|(h, std)| (h - f(r, "height_m"), *std))
        })
        .collect();
    assert_eq!(
        common.len(),
        rows.len(),
        "rows the daemon's tap did not see"
    );
    let (d0, std0) = common[0];
    // over the 30 rows (4 barometer samples) the jumps average out, and what
    // is left is an offset between the two origins: ~0 from the daemon's
    // estimate; without starting from it, 0.077 m (session 7)
    let mean = common.iter().map(|c| c.0).sum::<f64>() / common.len() as f64;
    eprintln!("first smoothed row {d0:+.4} m from the daemon's (std {std0:.4}), mean {mean:+.4} m");
    assert!(mean.abs() < 0.04, "mean offset {mean} m: {common:?}");
    assert!(
        d0.abs() < 3.0 * std0,
        "first row {d0} m off, daemon's std {std0}: {common:?}"
    );
    assert!(common.iter().all(|(d, _)| d.abs() < 0.3), "{common:?}");
    let o = ns
        .cmd("tap")
        .args(["--what", "smoothed", "--lag", "0", "--count", "1"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--lag"));
    assert!(d.stop(Duration::from_secs(10)));
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

/// `kill -9` of acquire: the simulator starts again, a new run. The smoothed
/// tap kept the old run's seq as the one to start after, so it dropped every
/// input of the new run and printed nothing until the new run's seq passed
/// that one (as long as the tap had been attached after the daemon's start,
/// tens of seconds), and then fed the new run into the old run's filter. It
/// now starts afresh on the new run, as fuse does, and says so.
#[test]
fn a_smoothed_tap_follows_a_new_run() {
    let ns = Namespace::new("smrun", "");
    let mut d = ns.daemon(&[]);
    let st = ns.wait_for_stages(Duration::from_secs(20));
    // attached 12 s in: the old run's seq is then ~2700, which the new run
    // passes only ~12 s after the restart
    std::thread::sleep(Duration::from_secs(12));
    let mut tap = ns.tap_with(&["--what", "smoothed", "--lag", "1"]);
    let rows = tap.wait_rows(50, Duration::from_secs(30));
    let (n, last) = (rows.len(), rows.last().unwrap().1);
    let acquire = st.iter().find(|s| s.0 == "acquire").unwrap().1;
    unsafe { libc::kill(acquire as i32, libc::SIGKILL) };
    // rows of the new run (its seq starts again), and they go on
    let start = Instant::now();
    let new_run = loop {
        let rows = tap.rows();
        if let Some(i) = rows[n..].iter().position(|r| r.1 < last) {
            if rows.len() - (n + i) >= 100 {
                break rows[n + i..].to_vec();
            }
        }
        // ~3 s here (restart, lag + 1 s of samples, 100 rows): 8 s is ample
        assert!(
            start.elapsed() < Duration::from_secs(8),
            "no smoothed rows of the new run within 8 s: {} rows, the last seq {:?} (before the kill {last})\n{}",
            rows.len(),
            rows.last().map(|r| r.1),
            d.log()
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(new_run
        .windows(2)
        .all(|w| w[1].1 > w[0].1 && w[1].2 > w[0].2));
    let (ok, err) = tap.detach();
    assert!(ok, "{err}");
    assert!(err.contains("a new run"), "{err}");
    assert!(d.stop(Duration::from_secs(10)), "{}", d.log());
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

/// The output of a child that must end by itself within `limit` (killed if not).
fn output_within(mut cmd: std::process::Command, limit: Duration) -> std::process::Output {
    let mut c = cmd
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while c.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = c.kill();
            let o = c.wait_with_output().unwrap();
            panic!(
                "still running after {limit:?}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    c.wait_with_output().unwrap()
}

/// Two daemons of one namespace used to run side by side, both publishing
/// into the same services (timestamps back and forth, drops by the
/// hundred thousand). The second is refused and names the first; and
/// `altifuse record` will not write over the recording the daemon replays.
#[test]
fn a_second_daemon_is_refused_and_record_spares_the_replayed_recording() {
    let ns = Namespace::new("lock", "");
    // named as the recorder names its raw file, in the folder given to it
    let rec = ns.path("recording.csv");
    write_recording(&rec, 60.0);
    let before = std::fs::read(&rec).unwrap();
    let mut d = ns.daemon(&["--replay", rec.to_str().unwrap(), "--speed", "1"]);
    ns.wait_for_stages(Duration::from_secs(20));
    let o = output_within(ns.cmd("daemon"), Duration::from_secs(10));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "second daemon ran: {err}");
    assert!(
        err.contains("already running") && err.contains(&format!("pid {}", d.pid())),
        "{err}"
    );
    let mut record = ns.cmd("record");
    record.arg("--out").arg(ns.dir.path());
    let o = output_within(record, Duration::from_secs(10));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "record ran: {err}");
    assert!(err.contains("the recording replayed"), "{err}");
    assert_eq!(
        std::fs::read(&rec).unwrap(),
        before,
        "the recording changed"
    );
    // the first daemon ran on undisturbed, and stops in order
    let st = ns.status();
    assert!(st.iter().any(|s| s.0 == "fuse" && s.2 > 100.0), "{st:?}");
    assert!(d.stop(Duration::from_secs(10)), "{}", d.log());
}

/// A closed terminal (SIGHUP) stops the daemon as SIGINT and SIGTERM do:
/// it used to die at once (exit 129), its `--record` files cut mid-line.
#[test]
fn sighup_stops_the_daemon_in_order_and_its_record_replays() {
    let ns = Namespace::new("hup", "");
    let out = ns.path("session");
    let mut d = ns.daemon(&["--record", out.to_str().unwrap()]);
    ns.wait_for_stages(Duration::from_secs(20));
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        d.stop_with(libc::SIGHUP, Duration::from_secs(10)),
        "{}",
        d.log()
    );
    assert!(d.log().contains("daemon stopped"), "{}", d.log());
    let mut r =
        altifuse_pipeline::recording::RecordingReader::open(&out.join("recording.csv")).unwrap();
    let (mut rows, mut bad) = (0, 0);
    while let Some(x) = r.next_checked() {
        match x {
            Ok(_) => rows += 1,
            Err(e) => {
                bad += 1;
                eprintln!("{e}");
            }
        }
    }
    assert_eq!(bad, 0);
    assert!(rows > 200, "{rows} rows");
    assert!(ns.shm_files().is_empty(), "left: {:?}", ns.shm_files());
}

/// The pid of `stage` as `altifuse status` reports it (bounded).
fn status_pid(ns: &Namespace, stage: &str) -> u32 {
    let start = Instant::now();
    loop {
        if let Some(s) = ns.status().into_iter().find(|s| s.0 == stage) {
            return s.1;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "{stage} not in status"
        );
    }
}

/// Estimates missing from consecutive (sensor time) rows of the 200 Hz simulator.
fn missing_between(times: &[f64]) -> u64 {
    times
        .windows(2)
        .map(|w| ((w[1] - w[0]) / 0.005).round() as u64 - 1)
        .sum()
}

/// The two counts of a tap's summary: (lost by this tap, lost upstream).
fn tap_losses(err: &str) -> (u64, u64) {
    let number_before = |what: &str| -> u64 {
        let i = err
            .find(what)
            .unwrap_or_else(|| panic!("no {what:?} in {err}"));
        err[..i]
            .trim_end()
            .rsplit([' ', ','])
            .next()
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no count before {what:?} in {err}"))
    };
    (
        number_before(" lost by this tap"),
        number_before(" lost upstream"),
    )
}

/// A tap reported the estimates a restarted fuse never made (missing from
/// the daemon's own stream: `kill -9` of fuse, ~50 of them) as "N lost by
/// this tap", though its own queue never overflowed. It now says which it
/// lost itself (its queue overflowed) and which never reached it; a tap
/// that falls behind still counts its own losses as its own.
#[test]
fn a_tap_tells_the_estimates_lost_upstream_from_those_it_lost() {
    // a queue of 2.56 s: the first tap does not fall that far behind
    let ns = Namespace::new("tsplit", "subscriber_buffer = 512\n");
    let mut d = ns.daemon(&[]);
    ns.wait_for_stages(Duration::from_secs(20));
    let mut tap = ns.tap("estimate");
    tap.wait_rows(100, Duration::from_secs(10));
    let fuse = status_pid(&ns, "fuse");
    unsafe { libc::kill(fuse as i32, libc::SIGKILL) };
    let n = tap.rows().len();
    tap.wait_rows(n + 400, Duration::from_secs(20));
    let (ok, err) = tap.detach();
    assert!(ok, "{err}");
    let times: Vec<f64> = tap.rows().iter().map(|r| r.2).collect();
    let missing = missing_between(&times);
    assert!(missing > 0, "no estimate missing after a fuse restart");
    assert!(
        err.contains("0 lost by this tap (dropped from its queue of 512 when it fell behind)"),
        "{err}"
    );
    assert!(
        err.contains(&format!(
            "{missing} lost upstream (missing before they reached this tap"
        )),
        "want {missing} lost upstream: {err}"
    );
    // a tap whose output is not read for 8 s (the pipe fills, its writes
    // block): its queue overflows, and those it lost are its own
    let mut slow = ns
        .cmd("tap")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(8));
    let mut stdout = slow.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        std::io::Read::read_to_string(&mut stdout, &mut text).unwrap();
        text
    });
    std::thread::sleep(Duration::from_secs(1));
    unsafe { libc::kill(slow.id() as i32, libc::SIGINT) };
    let start = Instant::now();
    while slow.try_wait().unwrap().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "the slow tap did not stop"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let text = reader.join().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut slow.stderr.take().unwrap(), &mut err).unwrap();
    let times: Vec<f64> = text
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(1)?.parse().ok())
        .collect();
    let missing = missing_between(&times);
    let (own, upstream) = tap_losses(&err);
    assert!(own > 0, "the slow tap lost nothing itself: {err}");
    assert_eq!(own + upstream, missing, "{err}");
    assert!(d.stop(Duration::from_secs(10)), "{}", d.log());
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

/// `altifuse record` on a live daemon whose fuse is killed (a gap in the
/// estimates), restarted, then stopped (SIGSTOP: the raw stream goes on,
/// the estimates do not): the summary counted the gap only, not the
/// estimates of the IMU samples recorded after the last estimate. It now
/// counts every IMU sample of the recording whose estimate is missing.
#[test]
fn record_counts_every_estimate_missing_from_its_files() {
    use altifuse_pipeline::recording::{Record, RecordingReader};
    let ns = Namespace::new("rlost", "subscriber_buffer = 2048\n");
    let mut d = ns.daemon(&[]);
    ns.wait_for_stages(Duration::from_secs(20));
    let out = ns.path("session");
    let mut rec = ns
        .cmd("record")
        .arg("--out")
        .arg(&out)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let fuse = d.stage_pid_from_log("fuse", 0, Duration::from_secs(5));
    unsafe { libc::kill(fuse as i32, libc::SIGKILL) };
    let fuse = d.stage_pid_from_log("fuse", 1, Duration::from_secs(20));
    std::thread::sleep(Duration::from_millis(1500));
    unsafe { libc::kill(fuse as i32, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(1000));
    unsafe { libc::kill(rec.id() as i32, libc::SIGINT) };
    let start = Instant::now();
    while rec.try_wait().unwrap().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "record did not stop"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    unsafe { libc::kill(fuse as i32, libc::SIGCONT) };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut rec.stderr.take().unwrap(), &mut err).unwrap();
    // what the files say: every IMU sample from the first recorded (raw or
    // estimated) to the last has one estimate, 5 ms apart
    let mut r = RecordingReader::open(&out.join("recording.csv")).unwrap();
    let mut imu = Vec::new();
    while let Some(x) = r.next_checked() {
        if let Ok(Record::Imu(s)) = x {
            imu.push(s.header.sensor_time_s);
        }
    }
    let est: Vec<f64> = altifuse_pipeline::estimate::read_estimates(&out.join("estimates.csv"))
        .unwrap()
        .iter()
        .map(|e| e.t_s)
        .collect();
    let first = imu[0].min(est[0]);
    let last = imu[imu.len() - 1].max(est[est.len() - 1]);
    let missing = ((last - first) / 0.005).round() as u64 + 1 - est.len() as u64;
    let at_end = ((imu[imu.len() - 1] - est[est.len() - 1]) / 0.005).round() as u64;
    eprintln!("{err}");
    assert!(
        missing_between(&est) > 0 && at_end > 50,
        "{missing} {at_end}: {err}"
    );
    assert!(
        err.contains(&format!(
            "; {missing} estimates lost: 0 by the recorder, the others upstream"
        )),
        "want {missing} estimates lost: {err}"
    );
    assert!(
        err.contains(&format!("{at_end} of them after the last one written")),
        "want {at_end} at the end: {err}"
    );
    assert!(d.stop(Duration::from_secs(10)), "{}", d.log());
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

/// `altifuse monitor` said "waiting for the daemon" when the daemon ran but
/// its fuse was stopped (SIGSTOP) when the monitor attached, and "though
/// the stages report" when fuse stopped later. It now says the daemon is up
/// and names fuse as stalled or restarting.
#[test]
fn the_monitor_names_a_stalled_fuse_of_a_running_daemon() {
    let ns = Namespace::new("mstall", "");
    let mut d = ns.daemon(&[]);
    ns.wait_for_stages(Duration::from_secs(20));
    let fuse = status_pid(&ns, "fuse");
    let daemon_up = format!("the daemon is up (pid {})", d.pid());
    unsafe { libc::kill(fuse as i32, libc::SIGSTOP) };
    let mut monitor = ns.cmd("monitor");
    monitor.args(["--count", "4"]);
    let o = output_within(monitor, Duration::from_secs(30));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(!text.contains("waiting for the daemon"), "{text}");
    assert!(
        text.contains(&format!("since the monitor attached: {daemon_up}, but the fuse stage is stalled or restarting (no report from it since the monitor attached")),
        "{text}"
    );
    // live first, then fuse stops: named in the NOT LIVE line
    unsafe { libc::kill(fuse as i32, libc::SIGCONT) };
    let mut monitor = ns
        .cmd("monitor")
        .args(["--count", "8"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(3));
    unsafe { libc::kill(fuse as i32, libc::SIGSTOP) };
    let start = Instant::now();
    while monitor.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(30) {
            let _ = monitor.kill();
            unsafe { libc::kill(fuse as i32, libc::SIGCONT) };
            panic!("monitor --count 8 still running after 30 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    unsafe { libc::kill(fuse as i32, libc::SIGCONT) };
    let mut text = String::new();
    std::io::Read::read_to_string(&mut monitor.stdout.take().unwrap(), &mut text).unwrap();
    assert!(text.contains("height    "), "never live: {text}");
    let last = text.trim_end().rsplit("\n\n").next().unwrap_or("");
    assert!(
        last.contains("NOT LIVE  no estimate for ")
            && last.contains(&format!(
                "{daemon_up}, but the fuse stage is stalled or restarting (no report from it for "
            )),
        "{last}"
    );
    assert!(d.stop(Duration::from_secs(10)), "{}", d.log());
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}
