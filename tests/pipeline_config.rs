//! Config errors reach the user as clear messages naming the key or path.

mod pipeline_support;

use pipeline_support::*;

fn fails_naming(args: &[&str], config: Option<&str>, needle: &str) {
    let dir = tempfile::tempdir().unwrap();
    let mut c = std::process::Command::new(EXE);
    c.arg("daemon");
    if let Some(text) = config {
        let p = dir.path().join("c.toml");
        std::fs::write(&p, text).unwrap();
        c.arg("--config").arg(&p);
    }
    let o = c.args(args).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "should fail: {args:?}");
    assert!(
        err.contains(needle),
        "stderr does not name {needle:?}:\n{err}"
    );
}

#[test]
fn unknown_key_is_named() {
    fails_naming(
        &[],
        Some("[ipc]\nprefix = \"x\"\nbogus_capacity = 3\n"),
        "bogus_capacity",
    );
}

#[test]
fn zero_rate_is_named() {
    fails_naming(
        &[],
        Some("[source]\nimu_rate_hz = 0\n"),
        "source.imu_rate_hz",
    );
}

#[test]
fn window_not_below_buffer_is_named() {
    fails_naming(
        &[],
        Some("[ipc]\nsubscriber_buffer = 32\nreplay_window = 32\n"),
        "ipc.replay_window",
    );
}

#[test]
fn missing_config_file_is_named() {
    let o = std::process::Command::new(EXE)
        .args(["daemon", "--config", "/no/such/altifuse-test.toml"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("/no/such/altifuse-test.toml"));
}

#[test]
fn missing_recording_is_named() {
    fails_naming(
        &["--replay", "/no/such/recording.csv", "--exit-at-end"],
        Some(""),
        "/no/such/recording.csv",
    );
}

#[test]
fn zero_speed_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("r.csv");
    write_recording(&rec, 0.1);
    fails_naming(
        &["--replay", rec.to_str().unwrap(), "--speed", "0"],
        Some(""),
        "source.speed",
    );
    // the option that gave it is named too
    fails_naming(
        &["--replay", rec.to_str().unwrap(), "--speed=-2"],
        Some(""),
        "--speed (`source.speed`) must be a positive number, got -2",
    );
}

/// The output of a command that must fail by itself within 20 s (it is
/// killed if not: the old code ran the simulator with the option ignored).
fn refused_within(mut cmd: std::process::Command) -> String {
    use std::process::Stdio;
    let mut c = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while c.try_wait().unwrap().is_none() {
        if start.elapsed() > std::time::Duration::from_secs(20) {
            // SAFETY: a signal to our own child.
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            let o = c.wait_with_output().unwrap();
            panic!(
                "{cmd:?} still running after 20 s: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let o = c.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!o.status.success(), "{cmd:?} succeeded: {err}");
    err
}

/// `--speed` and `--skip-bad-lines` on the simulator were ignored without a
/// word, while `--exit-at-end` was refused: all three need a replay.
#[test]
fn replay_options_without_a_replay_are_refused() {
    let ns = Namespace::new("replopt", "");
    for args in [&["--speed", "5"][..], &["--skip-bad-lines"]] {
        for sub in ["daemon", "run"] {
            let mut c = ns.cmd(sub);
            c.args(args);
            let err = refused_within(c);
            let needle = format!("{} needs a recording to replay", args[0]);
            assert!(err.contains(&needle), "{sub} {args:?}: {err}");
        }
    }
    // a config whose source replays takes them (and names the option)
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("r.csv");
    write_recording(&rec, 0.1);
    let extra = format!(
        "[source]\nkind = \"replay\"\nfile = {:?}\n",
        rec.to_str().unwrap()
    );
    let ns = Namespace::new("replcfg", &extra);
    let mut c = ns.cmd("daemon");
    c.args(["--speed", "0"]);
    let err = refused_within(c);
    assert!(err.contains("--speed (`source.speed`)"), "{err}");
    assert!(ns.shm_files().is_empty(), "{:?}", ns.shm_files());
}

/// `status --wait` below a report period, negative or not a number was
/// taken as 0.1 s (running stages shown as `-`), and 1e12 overflowed the
/// deadline: each is refused, naming the option and the range.
#[test]
fn a_status_wait_out_of_range_is_refused() {
    for w in ["0.5", "-1", "nan", "inf", "1e12"] {
        let start = std::time::Instant::now();
        let o = std::process::Command::new(EXE)
            .args(["status", &format!("--wait={w}")])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "--wait {w}: {err}");
        assert!(
            err.contains(&format!("--wait {}", w.parse::<f64>().unwrap()))
                && err.contains("out of range")
                && err.contains("once every 1 s"),
            "--wait {w}: {err}"
        );
        assert!(start.elapsed() < std::time::Duration::from_secs(5));
    }
}

/// A buffer of 10^8 samples used to pass: its stages never came up, and
/// ignored SIGTERM while they tried.
#[test]
fn an_enormous_buffer_or_subscriber_count_is_named() {
    fails_naming(
        &[],
        Some("[ipc]\nsubscriber_buffer = 100000000\nreplay_window = 64\n"),
        "ipc.subscriber_buffer",
    );
    fails_naming(
        &[],
        Some("[ipc]\nmax_subscribers = 100000\n"),
        "ipc.max_subscribers",
    );
    fails_naming(&[], Some("[ipc]\nhistory = 1000000\n"), "ipc.history");
}
