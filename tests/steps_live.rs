//! The step classifier as a process attached to a running daemon
//! (`altifuse steps`): it finds the stairs transits and the steps of a
//! simulated recording replayed through the daemon, identically to
//! `altifuse replay --events` when it lost nothing, and attaching and
//! detaching it (or a listener of its events) never disturbs the daemon.

mod pipeline_support;

use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use altifuse_pipeline::events::{read_events, read_events_from, EventKind, EventMode, EventRow};
use pipeline_support::*;

fn wait_for(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let start = Instant::now();
    while !f() {
        assert!(start.elapsed() < timeout, "{what}: not within {timeout:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

/// Waits (bounded) for a child to exit by itself; returns its success.
fn wait_exit(c: &mut Child, timeout: Duration) -> bool {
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

fn sigint(c: &Child) {
    unsafe { libc::kill(c.id() as i32, libc::SIGINT) };
}

/// `altifuse steps ARGS` with stdout and stderr to files of the namespace.
fn steps(ns: &Namespace, name: &str, args: &[&str]) -> Child {
    let out = std::fs::File::create(ns.path(&format!("{name}.out"))).unwrap();
    let err = std::fs::File::create(ns.path(&format!("{name}.err"))).unwrap();
    ns.cmd("steps")
        .args(args)
        .stdout(out)
        .stderr(err)
        .spawn()
        .unwrap()
}

/// The stairs scenario, phone, seed 4, simulated into the namespace.
fn simulate_stairs(ns: &Namespace) -> std::path::PathBuf {
    let rec = ns.path("stairs.csv");
    let ok = std::process::Command::new(EXE)
        .arg("simulate")
        .args(["--scenario", "stairs", "--sensor", "phone", "--seed", "4"])
        .arg("--out")
        .arg(&rec)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap()
        .success();
    assert!(ok, "simulate failed");
    rec
}

/// (estimates, verticals, unpaired) this classifier says it lost.
fn losses(stderr: &str) -> (u64, u64, u64) {
    let l = stderr
        .lines()
        .find(|l| l.contains("lost by this consumer"))
        .unwrap_or_else(|| panic!("no summary in {stderr:?}"));
    let nums: Vec<u64> = l
        .split("lost by this consumer:")
        .nth(1)
        .unwrap()
        .split(',')
        .take(3)
        .map(|f| f.split_whitespace().next().unwrap().parse().unwrap())
        .collect();
    (nums[0], nums[1], nums[2])
}

fn transits(rows: &[EventRow]) -> Vec<&EventRow> {
    rows.iter()
        .filter(|r| r.kind == EventKind::Transit)
        .collect()
}

fn step_count(rows: &[EventRow]) -> usize {
    rows.iter().filter(|r| r.kind == EventKind::Step).count()
}

#[test]
fn classifier_process_finds_the_stairs_and_leaves_the_replay_lossless() {
    let ns = Namespace::new("stl", "");
    let rec = simulate_stairs(&ns);
    let truth_steps = read(&rec)
        .lines()
        .filter(|l| l.starts_with("step,"))
        .count();
    let (est, ev) = (ns.path("offline_est.csv"), ns.path("offline_ev.csv"));
    let ok = ns
        .cmd("replay")
        .arg(&rec)
        .arg("--out")
        .arg(&est)
        .arg("--events")
        .arg(&ev)
        .arg("--quiet")
        .status()
        .unwrap()
        .success();
    assert!(ok, "offline replay failed");

    // the classifier first, so it sees the replay from its first sample
    let mut a = steps(&ns, "a", &["--exit-at-end"]);
    let a_err = ns.path("a.err");
    wait_for("classifier up", Duration::from_secs(30), || {
        read(&a_err).contains("classifying")
    });
    // a listener of its events from the start: it gets every one (71
    // events, fewer than the subscriber buffer, so none can be overwritten)
    let mut e = steps(&ns, "e", &["--listen", "--exit-at-end"]);
    let e_err = ns.path("e.err");
    wait_for("listener up", Duration::from_secs(30), || {
        read(&e_err).contains("listening")
    });
    let out = ns.path("out");
    let mut d = ns.daemon(&[
        "--replay",
        rec.to_str().unwrap(),
        "--speed",
        "20",
        "--exit-at-end",
        "--record",
        out.to_str().unwrap(),
    ]);

    // mid-run: a listener of the classifier's events attaches, then detaches
    // (`--listen`: on a slow machine the replay may be over by the time it is up)
    let a_out = ns.path("a.out");
    wait_for("first events", Duration::from_secs(60), || {
        read(&a_out).lines().count() > 1
    });
    let mut b = steps(&ns, "b", &["--listen"]);
    let b_err = ns.path("b.err");
    wait_for("listener up", Duration::from_secs(30), || {
        read(&b_err).contains("listening")
    });
    std::thread::sleep(Duration::from_millis(300));
    sigint(&b);
    assert!(
        wait_exit(&mut b, Duration::from_secs(10)),
        "listener: {}",
        read(&b_err)
    );
    assert!(read(&b_err).contains("events received"), "{}", read(&b_err));
    assert!(read(&ns.path("b.out")).starts_with("t_start,t_end,kind,mode,rise_m\n"));

    assert!(
        d.wait(Duration::from_secs(120)),
        "daemon failed:\n{}",
        d.log()
    );
    assert!(
        wait_exit(&mut a, Duration::from_secs(30)),
        "classifier: {}",
        read(&a_err)
    );
    assert!(
        wait_exit(&mut e, Duration::from_secs(30)),
        "listener: {}",
        read(&e_err)
    );
    let log = d.log();
    assert!(!log.contains("restarting"), "a stage restarted:\n{log}");

    // the daemon was not disturbed: its estimates are those of the offline chain
    let daemon_est = std::fs::read(out.join("estimates.csv")).unwrap();
    assert!(
        daemon_est == std::fs::read(&est).unwrap(),
        "daemon estimates differ from offline replay\n{log}"
    );

    let live_text = read(&a_out);
    let live = read_events_from(live_text.as_bytes(), &a_out).unwrap();
    let offline = read_events(&ev).unwrap();
    let (le, lv, lu) = losses(&read(&a_err));
    eprintln!(
        "live: {} events ({} steps), offline {} ({} steps), truth {truth_steps} steps; lost {le} estimates, {lv} verticals, {lu} unpaired",
        live.len(),
        step_count(&live),
        offline.len(),
        step_count(&offline)
    );
    assert_eq!(read(&ns.path("e.out")), live_text, "the listener's events");
    let t = transits(&live);
    assert_eq!(t.len(), 2, "{t:?}");
    assert!(t.iter().all(|r| r.mode == EventMode::Stairs), "{t:?}");
    assert!((t[0].rise_m - 3.42).abs() < 0.25, "{t:?}");
    assert!((t[1].rise_m + 3.42).abs() < 0.25, "{t:?}");
    if (le, lv, lu) == (0, 0, 0) {
        // nothing lost: exactly what `replay --events` writes
        assert_eq!(live_text, read(&ev));
    } else {
        // samples lost by this consumer (a loaded machine): steps near them
        // may be missed, never invented
        let n = step_count(&live);
        assert!(n <= truth_steps + 1 && n + 6 >= truth_steps, "{n} steps");
    }
    let (ups, downs) = (
        live.iter().filter(|r| r.mode == EventMode::Up).count(),
        live.iter().filter(|r| r.mode == EventMode::Down).count(),
    );
    assert!(ups >= 15 && downs >= 15, "{ups} up, {downs} down");

    assert_eq!(ns.dead_nodes(), 0);
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

#[test]
fn attaching_and_detaching_classifiers_does_not_disturb_a_live_daemon() {
    let ns = Namespace::new("stv", "");
    let mut d = ns.daemon(&[]);
    let before = ns.wait_for_stages(Duration::from_secs(60));
    let pids = |s: &[(String, u32, f64, u64)]| {
        let mut v: Vec<(String, u32)> = s.iter().map(|x| (x.0.clone(), x.1)).collect();
        v.sort();
        v
    };
    for round in 0..2 {
        let mut c = steps(&ns, &format!("c{round}"), &["--format", "ndjson"]);
        let c_err = ns.path(&format!("c{round}.err"));
        wait_for("classifier up", Duration::from_secs(30), || {
            read(&c_err).contains("classifying")
        });
        // a second one listens to the first
        let mut l = steps(&ns, &format!("l{round}"), &[]);
        let l_err = ns.path(&format!("l{round}.err"));
        wait_for("listener up", Duration::from_secs(30), || {
            read(&l_err).contains("listening")
        });
        std::thread::sleep(Duration::from_millis(1500));
        sigint(&l);
        assert!(
            wait_exit(&mut l, Duration::from_secs(10)),
            "{}",
            read(&l_err)
        );
        sigint(&c);
        assert!(
            wait_exit(&mut c, Duration::from_secs(10)),
            "{}",
            read(&c_err)
        );
        let err = read(&c_err);
        assert!(err.contains("samples classified"), "{err}");
        eprintln!("round {round}: {}", err.lines().last().unwrap_or(""));
        // every ndjson line parses
        for line in read(&ns.path(&format!("c{round}.out"))).lines() {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            assert!(v["kind"].is_string(), "{line}");
        }
    }
    let after = ns.wait_for_stages(Duration::from_secs(30));
    assert_eq!(pids(&before), pids(&after), "a stage restarted");
    for (name, _, rate, dropped) in &after {
        let was = before.iter().find(|x| &x.0 == name).map_or(0.0, |x| x.2);
        assert!(
            *rate > 0.8 * was,
            "{name} at {rate} Hz, was {was}: {after:?}"
        );
        assert_eq!(*dropped, 0, "{name} dropped samples: {after:?}");
    }
    assert!(d.stop(Duration::from_secs(30)), "daemon:\n{}", d.log());
    assert!(!d.log().contains("restarting"), "{}", d.log());
    assert_eq!(ns.dead_nodes(), 0);
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

#[test]
fn a_classifier_attached_and_detached_mid_replay_leaves_it_lossless() {
    let ns = Namespace::new("stm", "");
    let rec = simulate_stairs(&ns);
    let est = ns.path("offline_est.csv");
    let ok = ns
        .cmd("replay")
        .arg(&rec)
        .arg("--out")
        .arg(&est)
        .arg("--quiet")
        .status()
        .unwrap()
        .success();
    assert!(ok, "offline replay failed");
    let out = ns.path("out");
    // 73.7 s at 5 × real time: ~15 s, the classifier comes and goes in it
    let mut d = ns.daemon(&[
        "--replay",
        rec.to_str().unwrap(),
        "--speed",
        "5",
        "--exit-at-end",
        "--record",
        out.to_str().unwrap(),
    ]);
    ns.wait_for_stages(Duration::from_secs(60));
    let mut c = steps(&ns, "c", &[]);
    let c_err = ns.path("c.err");
    wait_for("classifier up", Duration::from_secs(30), || {
        read(&c_err).contains("classifying")
    });
    std::thread::sleep(Duration::from_millis(1000));
    let running = d.child.as_mut().unwrap().try_wait().unwrap().is_none();
    sigint(&c);
    assert!(
        wait_exit(&mut c, Duration::from_secs(10)),
        "{}",
        read(&c_err)
    );
    assert!(running, "the replay ended before the classifier detached");
    let err = read(&c_err);
    let classified: u64 = err
        .lines()
        .find_map(|l| {
            l.split(" samples classified")
                .next()?
                .rsplit(' ')
                .next()?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("no summary: {err}"));
    eprintln!(
        "mid-replay classifier: {}",
        err.lines().last().unwrap_or("")
    );
    assert!(classified > 100, "{err}");

    assert!(
        d.wait(Duration::from_secs(120)),
        "daemon failed:\n{}",
        d.log()
    );
    assert!(!d.log().contains("restarting"), "{}", d.log());
    assert!(
        std::fs::read(out.join("estimates.csv")).unwrap() == std::fs::read(&est).unwrap(),
        "daemon estimates differ from offline replay"
    );
    assert_eq!(ns.dead_nodes(), 0);
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

/// The last frame of `altifuse monitor`'s output (frames end with a blank line).
fn last_frame(text: &str) -> &str {
    text.trim_end().rsplit("\n\n").next().unwrap_or_default()
}

#[test]
fn the_monitor_shows_the_height_the_stages_and_the_classifiers_events() {
    let ns = Namespace::new("mon", "");
    let rec = simulate_stairs(&ns);
    // the classifier and the monitor first, so they see the whole replay
    let mut a = steps(&ns, "a", &["--exit-at-end", "--floor-height-m", "3.42"]);
    let a_err = ns.path("a.err");
    wait_for("classifier up", Duration::from_secs(30), || {
        read(&a_err).contains("classifying")
    });
    let mon_out = ns.path("monitor.out");
    let mut m = ns
        .cmd("monitor")
        .args(["--floor-height-m", "3.42"])
        .stdout(std::fs::File::create(&mon_out).unwrap())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for("monitor's first frame", Duration::from_secs(30), || {
        read(&mon_out).contains("waiting for the daemon")
    });
    let mut d = ns.daemon(&[
        "--replay",
        rec.to_str().unwrap(),
        "--speed",
        "10",
        "--exit-at-end",
    ]);
    assert!(
        d.wait(Duration::from_secs(120)),
        "daemon failed:\n{}",
        d.log()
    );
    assert!(
        wait_exit(&mut a, Duration::from_secs(30)),
        "classifier: {}",
        read(&a_err)
    );
    // one more frame after the classifier's last event
    std::thread::sleep(Duration::from_millis(2500));
    sigint(&m);
    assert!(wait_exit(&mut m, Duration::from_secs(10)), "monitor failed");

    let text = read(&mon_out);
    let frames: Vec<&str> = text.trim_end().split("\n\n").collect();
    assert!(frames.len() >= 5, "{} frames:\n{text}", frames.len());
    // while the replay ran: the fuse stage at about 10 × 200 Hz (wide: a loaded machine may lag)
    let rates: Vec<f64> = frames
        .iter()
        .filter_map(|f| {
            let rest = &f[f.find(" fuse ")? + 6..];
            rest.split(' ').next()?.parse().ok()
        })
        .collect();
    assert!(
        rates.iter().any(|r| (1000.0..2600.0).contains(r)),
        "fuse rates {rates:?}:\n{text}"
    );
    // the last frame: the classifier's own events, counted and listed
    let f = last_frame(&text);
    eprintln!("{} frames, the last:\n{f}", frames.len());
    let live = read_events(&ns.path("a.out")).unwrap();
    let count = |m: EventMode| live.iter().filter(|r| r.mode == m).count();
    let steps_line = format!(
        "steps     up {} · down {} · level {}",
        count(EventMode::Up),
        count(EventMode::Down),
        count(EventMode::Level)
    );
    assert!(f.contains(&steps_line), "want {steps_line:?} in:\n{f}");
    let t = transits(&live);
    assert_eq!(t.len(), 2, "{t:?}");
    // newest first: down the stairs to floor 0, after up to floor 1
    let want_last = format!("transits  stairs {:+.2} m", t[1].rise_m);
    assert!(f.contains(&want_last), "want {want_last:?} in:\n{f}");
    assert!(f.contains(", floor +0, "), "{f}");
    assert!(f.contains(&format!("stairs {:+.2} m", t[0].rise_m)), "{f}");
    assert!(f.contains(", floor +1, "), "{f}");
    assert!(
        f.contains("floor     +0 (from the height, 3.42 m floors)"),
        "{f}"
    );
    assert!(f.contains("height    "), "{f}");
    assert!(f.contains(" lost by this monitor"), "{f}");
    assert_eq!(ns.dead_nodes(), 0);
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}
