//! Determinism: a recording replayed through the daemon's four processes,
//! and through the in-process `run`, gives estimates bit-identical to the
//! offline chain (`Estimator`) over the same file.

mod pipeline_support;

use std::time::Duration;

use altifuse_pipeline::recording::{Record, RecordingReader};
use pipeline_support::*;

fn records(path: &std::path::Path) -> Vec<Record> {
    let mut r = RecordingReader::open(path).unwrap();
    let mut v = Vec::new();
    while let Some(x) = r.next_checked() {
        v.push(x.unwrap());
    }
    v
}

/// `rec` through the daemon's processes as fast as they go, recorded:
/// the recording folder.
fn daemon_replay(ns: &Namespace, rec: &std::path::Path) -> std::path::PathBuf {
    let out = ns.path("out");
    let mut d = ns.daemon(&[
        "--replay",
        rec.to_str().unwrap(),
        "--speed",
        "1000000",
        "--exit-at-end",
        "--record",
        out.to_str().unwrap(),
    ]);
    assert!(d.wait(Duration::from_secs(120)), "{}", d.log());
    out
}

/// Imu/Baro fields compared bit for bit (the header is the daemon's own).
fn same_raw(a: &Record, b: &Record) -> bool {
    match (a, b) {
        (Record::Imu(x), Record::Imu(y)) => {
            x.header.sensor_time_s.to_bits() == y.header.sensor_time_s.to_bits()
                && x.accel_mps2.map(f64::to_bits) == y.accel_mps2.map(f64::to_bits)
                && x.gyro_rps.map(f64::to_bits) == y.gyro_rps.map(f64::to_bits)
                && x.orientation_wxyz.map(f64::to_bits) == y.orientation_wxyz.map(f64::to_bits)
        }
        (Record::Baro(x), Record::Baro(y)) => {
            x.header.sensor_time_s.to_bits() == y.header.sensor_time_s.to_bits()
                && x.pressure_pa.to_bits() == y.pressure_pa.to_bits()
                && x.source == y.source
        }
        _ => false,
    }
}

#[test]
fn daemon_replay_is_bit_identical_to_offline_and_records_everything() {
    let ns = Namespace::new("par", "");
    let rec = ns.path("input.csv");
    write_recording(&rec, 30.0);
    let out = ns.path("out");
    let offline = offline_estimates(&rec, &altifuse_pipeline::Config::default());

    // far faster than real time: the flow control must keep it lossless
    let start = std::time::Instant::now();
    let mut d = ns.daemon(&[
        "--replay",
        rec.to_str().unwrap(),
        "--speed",
        "1000000",
        "--exit-at-end",
        "--record",
        out.to_str().unwrap(),
    ]);
    let ok = d.wait(Duration::from_secs(90));
    let took = start.elapsed();
    assert!(ok, "daemon failed:\n{}", d.log());
    eprintln!("30 s recording through the daemon at --speed 1e6: {took:?}");

    let daemon = std::fs::read(out.join("estimates.csv")).unwrap();
    let rows = daemon.iter().filter(|&&c| c == b'\n').count() - 1;
    assert_eq!(rows, 6000, "one estimate per IMU sample");
    assert!(
        daemon == offline,
        "daemon estimates differ from offline (first differing line {:?})\n{}",
        String::from_utf8_lossy(&daemon)
            .lines()
            .zip(String::from_utf8_lossy(&offline).lines())
            .position(|(a, b)| a != b),
        d.log()
    );

    // the recorder saw every raw sample, in acquisition order
    let input = records(&rec);
    let recorded = records(&out.join("recording.csv"));
    assert_eq!(recorded.len(), input.len());
    assert!(input.iter().zip(&recorded).all(|(a, b)| same_raw(a, b)));

    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
    assert!(ns.root_files().is_empty(), "left: {:?}", ns.root_files());
}

#[test]
fn daemon_replay_at_real_time_pace_is_identical_too() {
    let ns = Namespace::new("rt", "");
    let rec = ns.path("input.csv");
    write_recording(&rec, 2.0);
    let out = ns.path("out");
    let mut d = ns.daemon(&[
        "--replay",
        rec.to_str().unwrap(),
        "--exit-at-end",
        "--record",
        out.to_str().unwrap(),
    ]);
    let start = std::time::Instant::now();
    assert!(d.wait(Duration::from_secs(60)), "{}", d.log());
    // paced at 1× real time: a 2 s recording cannot take much less
    assert!(start.elapsed() >= Duration::from_millis(1900));
    let offline = offline_estimates(&rec, &altifuse_pipeline::Config::default());
    assert!(std::fs::read(out.join("estimates.csv")).unwrap() == offline);
}

#[test]
fn in_process_run_gives_the_same_estimates() {
    let ns = Namespace::new("run", "");
    let rec = ns.path("input.csv");
    write_recording(&rec, 30.0);
    let out = ns.path("out");
    let o = ns
        .cmd("run")
        .args([
            "--replay",
            rec.to_str().unwrap(),
            "--speed",
            "1000000",
            "--record",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let offline = offline_estimates(&rec, &altifuse_pipeline::Config::default());
    assert!(std::fs::read(out.join("estimates.csv")).unwrap() == offline);
    let input = records(&rec);
    let recorded = records(&out.join("recording.csv"));
    assert_eq!(recorded.len(), input.len());
    assert!(input.iter().zip(&recorded).all(|(a, b)| same_raw(a, b)));

    // without --record the estimates go to stdout, the same bytes
    let o = ns
        .cmd("run")
        .args(["--replay", rec.to_str().unwrap(), "--speed", "1000000"])
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(o.stdout == offline);
}

#[test]
fn simulated_stairs_through_the_daemon_equal_altifuse_replay() {
    let ns = Namespace::new("sim", "");
    let rec = ns.path("stairs.csv");
    let o = std::process::Command::new(EXE)
        .args(["simulate", "--scenario", "stairs", "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let offline = ns.path("offline.csv");
    let o = std::process::Command::new(EXE)
        .args(["replay", "-q", "--out"])
        .arg(&offline)
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = daemon_replay(&ns, &rec);
    let a = std::fs::read(out.join("estimates.csv")).unwrap();
    let b = std::fs::read(&offline).unwrap();
    assert!(a.len() > 100_000);
    assert!(a == b, "daemon and `altifuse replay` differ");
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

#[test]
fn a_real_ipin_recording_through_the_daemon_equals_altifuse_replay() {
    let data = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/data/ipin2023/T52r1_stairs_S7.txt"
    );
    assert!(
        std::path::Path::new(data).is_file(),
        "the real recordings are missing: {data}"
    );
    let ns = Namespace::new("ipin", "");
    let rec = ns.path("t52.csv");
    let o = std::process::Command::new(EXE)
        .args(["import", "--from", "ipin", data, "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let offline = ns.path("offline.csv");
    let o = std::process::Command::new(EXE)
        .args(["replay", "-q", "--out"])
        .arg(&offline)
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = daemon_replay(&ns, &rec);
    let a = std::fs::read_to_string(out.join("estimates.csv")).unwrap();
    let b = std::fs::read_to_string(&offline).unwrap();
    assert!(a.lines().count() > 12_000, "{} rows", a.lines().count());
    assert!(
        a == b,
        "daemon and `altifuse replay` differ on a real recording"
    );
    assert!(
        !a.contains("NaN") && !a.contains("inf"),
        "non-finite estimate"
    );
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

/// A late barometer's filter (`filter.baro_delay_s`) runs in the daemon's
/// fuse process as it does offline: a simulated phone whose barometer is
/// 3 s late, through the processes, equals `altifuse replay` with the same
/// configuration, and differs from the filter that takes the samples as
/// current.
#[test]
fn a_late_barometer_through_the_daemon_equals_altifuse_replay_with_its_delay() {
    use altifuse_pipeline::recording::RecordingWriter;
    let ns = Namespace::new("late", "[filter]\nbaro_delay_s = 3.0\n");
    let sim = ns.path("elevator.csv");
    let o = std::process::Command::new(EXE)
        .args([
            "simulate",
            "--scenario",
            "elevator",
            "--sensor",
            "phone",
            "--out",
        ])
        .arg(&sim)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut late = records(&sim);
    altifuse_pipeline::import::baro_earlier(&mut late, -3.0);
    let rec = ns.path("late.csv");
    let mut w = RecordingWriter::new(std::fs::File::create(&rec).unwrap()).unwrap();
    for r in &late {
        w.write(r).unwrap();
    }
    w.into_inner();
    let replay = |name: &str, config: Option<&std::path::Path>| {
        let out = ns.path(name);
        let mut c = std::process::Command::new(EXE);
        c.args(["replay", "-q", "--out"]).arg(&out).arg(&rec);
        if let Some(cfg) = config {
            c.arg("--config").arg(cfg);
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        std::fs::read(out).unwrap()
    };
    let offline = replay("offline.csv", Some(&ns.config));
    let as_current = replay("as_current.csv", None);
    let out = daemon_replay(&ns, &rec);
    let a = std::fs::read(out.join("estimates.csv")).unwrap();
    assert!(a.len() > 100_000);
    assert!(a == offline, "daemon and `altifuse replay` differ");
    assert!(a != as_current, "the delay made no difference");
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

/// `kill -9` of acquire in the middle of a replay: the new acquire replays
/// from the start again. Every stage used to keep its state, so fuse
/// rejected each sample as going back in time, the recorder's flow control
/// stalled (65 samples per 2 s) and the estimates froze. Now each stage
/// starts afresh on the new run, the replay goes on at its pace to the end,
/// and the recorder puts the new run in `DIR/run2/`: both runs' files
/// replay offline to the estimates recorded beside them.
#[test]
fn a_replay_goes_on_after_acquire_is_killed_and_each_run_is_recorded_apart() {
    let ns = Namespace::new("rerun", "");
    let rec = ns.path("input.csv");
    write_recording(&rec, 30.0);
    let out = ns.path("out");
    let mut d = ns.daemon(&[
        "--replay",
        rec.to_str().unwrap(),
        "--speed",
        "10",
        "--exit-at-end",
        "--record",
        out.to_str().unwrap(),
    ]);
    ns.wait_for_stages(Duration::from_secs(20));
    // some of the first run through (of 6000 samples, at 2000 a second)
    let mut tap = ns.tap("estimate");
    tap.wait_rows(200, Duration::from_secs(20));
    // detached in order: a tap killed later would leave its node behind
    let (ok, err) = tap.detach();
    assert!(ok, "{err}");
    let acquire = ns
        .status()
        .into_iter()
        .find(|s| s.0 == "acquire")
        .expect("acquire in status")
        .1;
    unsafe { libc::kill(acquire as i32, libc::SIGKILL) };
    // 30 s at 10× is 3 s; allow for the restart and a slow machine
    assert!(
        d.wait(Duration::from_secs(60)),
        "daemon failed:\n{}",
        d.log()
    );
    let log = d.log();
    assert!(log.contains("a new run, the stage starts afresh"), "{log}");
    assert!(!log.contains("no progress from the chain"), "{log}");
    let cfg = altifuse_pipeline::Config::default();
    for dir in [out.clone(), out.join("run2")] {
        let recorded = std::fs::read(dir.join("estimates.csv")).unwrap();
        let rows = recorded.iter().filter(|&&c| c == b'\n').count() - 1;
        assert!(rows > 0, "{}: no estimates", dir.display());
        let offline = offline_estimates(&dir.join("recording.csv"), &cfg);
        assert!(
            recorded == offline,
            "{}: recorded estimates differ from its recording's replay",
            dir.display()
        );
    }
    // the second run is the whole recording again
    let run2 = records(&out.join("run2").join("recording.csv"));
    assert_eq!(run2.len(), records(&rec).len());
    assert!(!out.join("run3").exists());
    // the killed acquire's resources were removed with the rest
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

/// `--exit-at-end` with fuse stopped (SIGSTOP) while acquire sends the
/// whole replay and its end of stream, then killed (`kill -9`): the end was
/// in the dead fuse's queue and the restarted fuse never sees it, so the
/// daemon used to wait for it forever. Now it gives up 2 s after the
/// restart, exits 1 and says that the end was lost and how many estimates
/// with it (all of them here: fuse stopped before the first sample). Both
/// with the daemon watching for the end itself and with `--record`.
#[test]
fn a_replay_whose_end_a_restarted_fuse_lost_stops_with_an_error() {
    let runs: Vec<_> = [false, true]
        .into_iter()
        .map(|record| {
            std::thread::spawn(move || {
                let ns = Namespace::new(if record { "endr" } else { "end" }, "");
                let rec = ns.path("input.csv");
                write_recording(&rec, 0.4);
                let out = ns.path("out");
                let mut args = vec![
                    "--replay".to_string(),
                    rec.to_str().unwrap().to_string(),
                    "--exit-at-end".to_string(),
                ];
                if record {
                    args.extend(["--record".to_string(), out.to_str().unwrap().to_string()]);
                }
                let args: Vec<&str> = args.iter().map(String::as_str).collect();
                let mut d = ns.daemon(&args);
                let fuse = d.stage_pid_from_log("fuse", 0, Duration::from_secs(30));
                unsafe { libc::kill(fuse as i32, libc::SIGSTOP) };
                // 80 IMU samples: the flow control lets them through after
                // a 2 s stall (no progress from the stopped fuse)
                d.wait_log("end of stream sent", Duration::from_secs(60));
                unsafe { libc::kill(fuse as i32, libc::SIGKILL) };
                let ok = d.wait(Duration::from_secs(60));
                let log = d.log();
                assert!(!ok, "the daemon exited 0 without the end:\n{log}");
                assert!(
                    log.contains(&format!(
                        "altifuse: error: --exit-at-end: the end of the replay never came out of fuse: acquire sent its end of stream after 80 IMU samples, then fuse (pid {fuse}) died: signal 9 and was restarted"
                    )),
                    "{log}"
                );
                // fuse may have made a few before it was stopped
                assert!(
                    log.contains("no estimate came: all 80 are lost")
                        || log.contains("are lost; gave up 2 s later"),
                    "{log}"
                );
                if record {
                    let est = std::fs::read_to_string(out.join("estimates.csv")).unwrap();
                    let rows = est.lines().count() as u64 - 1;
                    let lost = 80 - rows;
                    if rows > 0 {
                        assert!(
                            log.contains(&format!(
                                "the last estimate that came is of IMU sample {rows}: the last {lost} are lost"
                            )),
                            "{rows} estimates recorded:\n{log}"
                        );
                    }
                    // the recorder counts them too, all at the end
                    assert!(
                        log.contains(&format!("estimates={rows} raw_lost=0 estimates_lost={lost} estimates_lost_at_end={lost} ")),
                        "{rows} estimates recorded:\n{log}"
                    );
                }
                assert!(
                    ns.shm_files().is_empty(),
                    "left in /dev/shm: {:?}",
                    ns.shm_files()
                );
            })
        })
        .collect();
    for r in runs {
        r.join().unwrap();
    }
}

/// A bad line of the recording the daemon is to replay is an error before
/// anything starts, naming it, as `altifuse replay` makes it (the daemon
/// used to skip it unasked and exit 0). With `--skip-bad-lines` it skips
/// it as `altifuse replay --skip-bad-lines` does (the same estimates), and
/// its log names the line when it is met and counts them at the end; a file
/// with no sample at all (a config file given by mistake) is said to have
/// given nothing, and one with no worn barometer sample (a reference's
/// only) to give heights that drift.
#[test]
fn the_daemon_refuses_a_bad_line_or_says_which_lines_it_skipped() {
    let ns = Namespace::new("badline", "");
    let good = ns.path("good.csv");
    write_recording(&good, 10.0);
    let text = std::fs::read_to_string(&good).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines[500] = "imu,NOTANUMBER";
    let rec = ns.path("bad.csv");
    std::fs::write(&rec, lines.join("\n") + "\n").unwrap();
    let out = ns.path("out");
    for cmd in ["daemon", "run"] {
        let o = ns
            .cmd(cmd)
            .args(["--replay", rec.to_str().unwrap(), "--speed", "1000000"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{cmd} ran: {err}");
        assert!(
            err.contains("bad.csv:501:") && err.contains("--skip-bad-lines"),
            "{cmd}: {err}"
        );
    }
    assert!(!out.exists());
    let mut d = ns.daemon(&[
        "--replay",
        rec.to_str().unwrap(),
        "--skip-bad-lines",
        "--speed",
        "1000000",
        "--exit-at-end",
        "--record",
        out.to_str().unwrap(),
    ]);
    assert!(d.wait(Duration::from_secs(60)), "{}", d.log());
    let log = d.log();
    assert!(
        log.contains("skipping a bad line") && log.contains("bad.csv:501:"),
        "{log}"
    );
    assert!(log.contains("1 bad line was skipped: "), "{log}");
    let offline = offline_estimates(&rec, &altifuse_pipeline::Config::default());
    assert!(std::fs::read(out.join("estimates.csv")).unwrap() == offline);

    let toml = ns.path("not-a-recording.toml");
    std::fs::write(&toml, "[source]\nkind = \"sim\"\n").unwrap();
    let mut d = ns.daemon(&[
        "--replay",
        toml.to_str().unwrap(),
        "--skip-bad-lines",
        "--exit-at-end",
    ]);
    assert!(d.wait(Duration::from_secs(60)), "{}", d.log());
    let log = d.log();
    assert!(log.contains("the source gave no IMU sample"), "{log}");
    assert!(
        log.contains("not-a-recording.toml:1: unknown row type"),
        "{log}"
    );
    assert!(!log.contains("no worn barometer sample"), "{log}");

    // IMU rows and a reference barometer's, no worn one: estimates from the
    // accelerometer alone, and said (the daemon said nothing)
    let refonly = ns.path("refonly.csv");
    let kept: Vec<&str> = text.lines().filter(|l| !l.starts_with("baro,")).collect();
    assert!(kept.iter().any(|l| l.starts_with("refbaro,")));
    std::fs::write(&refonly, kept.join("\n") + "\n").unwrap();
    let mut d = ns.daemon(&[
        "--replay",
        refonly.to_str().unwrap(),
        "--speed",
        "1000000",
        "--exit-at-end",
    ]);
    assert!(d.wait(Duration::from_secs(60)), "{}", d.log());
    let log = d.log();
    assert!(
        log.contains("the source gave no worn barometer sample"),
        "{log}"
    );
    assert!(!log.contains("no IMU sample"), "{log}");
}
