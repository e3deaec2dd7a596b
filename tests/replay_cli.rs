//! `altifuse replay` and `altifuse eval` as a user runs them: bad input,
//! skipped lines, and what survives an error.

use std::path::Path;
use std::process::Command;

fn altifuse() -> Command {
    Command::new(env!("CARGO_BIN_EXE_altifuse"))
}

fn imu(t: f64) -> String {
    format!("imu,{t},0.01,-0.02,9.81,0.001,0.002,0.003,1,0,0,0\n")
}

/// 10 s at rest: 200 Hz IMU, 10 Hz barometer, truth at 0.
fn at_rest() -> String {
    let mut s = String::from("# altifuse recording v1\n");
    for i in 0..2000 {
        let t = i as f64 * 0.005;
        s += &imu(t);
        if i % 20 == 0 {
            s += &format!("baro,{t},101000.0,20.5\n");
        }
        s += &format!("truth,{t},0\n");
    }
    s
}

/// `altifuse replay REC --out EST`.
fn replay(rec: &str, est: &str) -> std::process::Output {
    altifuse()
        .args(["replay", rec, "--out", est])
        .output()
        .unwrap()
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The at-rest recording in `dir` and its replayed estimates.
fn replayed_rest(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let rec = write(dir, "rest.csv", &at_rest());
    let est = dir.join("est.csv");
    assert!(altifuse()
        .args([
            "replay",
            rec.to_str().unwrap(),
            "--out",
            est.to_str().unwrap()
        ])
        .status()
        .unwrap()
        .success());
    (rec, est)
}

fn rows(p: &Path) -> usize {
    std::fs::read_to_string(p).unwrap().lines().count() - 1
}

#[test]
fn replay_writes_one_estimate_per_imu_sample() {
    let dir = tempfile::tempdir().unwrap();
    let rec = write(dir.path(), "rest.csv", &at_rest());
    let est = dir.path().join("est.csv");
    let out = replay(rec.to_str().unwrap(), est.to_str().unwrap());
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&est).unwrap();
    assert!(text.starts_with("t,height_m,velocity_mps,height_std_m,accel_bias_mps2,stationary\n"));
    assert_eq!(rows(&est), 2000);
    // at rest the height stays near the start
    let last: Vec<f64> = text
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|f| f.parse().unwrap())
        .collect();
    assert!(last[1].abs() < 0.5, "height drifted to {}", last[1]);
}

#[test]
fn a_bad_line_stops_with_its_line_number_and_keeps_what_was_good() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::from("# header\n");
    for i in 0..100 {
        text += &imu(i as f64 * 0.005);
    }
    text += "imu,0.5,0.01,NaN,9.81,0,0,0,1,0,0,0\n"; // line 102
    for i in 101..200 {
        text += &imu(i as f64 * 0.005);
    }
    let rec = write(dir.path(), "bad.csv", &text);
    let est = dir.path().join("est.csv");
    let out = replay(rec.to_str().unwrap(), est.to_str().unwrap());
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.csv:102"), "{err}");
    assert!(err.contains("ay"), "{err}");
    assert_eq!(
        rows(&est),
        100,
        "the estimates before the bad line are kept"
    );

    let out = altifuse()
        .args([
            "replay",
            rec.to_str().unwrap(),
            "--out",
            est.to_str().unwrap(),
            "--skip-bad-lines",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("skipped 1 bad line:"), "{err}");
    assert_eq!(rows(&est), 199);
}

/// A recording saved with a UTF-8 byte order mark (Excel's "CSV UTF-8",
/// Notepad) replays as without it: the mark was read as part of the first
/// line ("unknown row type \"\\u{feff}# altifuse recording v1\"").
#[test]
fn a_byte_order_mark_before_the_recording_is_not_a_bad_line() {
    let dir = tempfile::tempdir().unwrap();
    let text = at_rest();
    let plain = write(dir.path(), "plain.csv", &text);
    let bom = write(dir.path(), "bom.csv", &format!("\u{feff}{text}"));
    let no_header = text.split_once('\n').unwrap().1;
    let bom_data = write(dir.path(), "bom_data.csv", &format!("\u{feff}{no_header}"));
    let (a, b, c) = (
        dir.path().join("a.csv"),
        dir.path().join("b.csv"),
        dir.path().join("c.csv"),
    );
    for (rec, est) in [(&plain, &a), (&bom, &b), (&bom_data, &c)] {
        let out = replay(rec.to_str().unwrap(), est.to_str().unwrap());
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let want = std::fs::read(&a).unwrap();
    assert_eq!(rows(&a), 2000);
    assert_eq!(std::fs::read(&b).unwrap(), want);
    assert_eq!(std::fs::read(&c).unwrap(), want);
}

#[test]
fn time_going_backwards_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let text = format!("{}{}{}", imu(1.0), imu(2.0), imu(1.5));
    let rec = write(dir.path(), "back.csv", &text);
    let est = dir.path().join("est.csv");
    let out = replay(rec.to_str().unwrap(), est.to_str().unwrap());
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("back.csv:3") && err.contains("backwards"),
        "{err}"
    );
}

#[test]
fn missing_and_empty_files() {
    let dir = tempfile::tempdir().unwrap();
    let est = dir.path().join("est.csv");
    let missing = dir.path().join("nope.csv");
    let out = replay(missing.to_str().unwrap(), est.to_str().unwrap());
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nope.csv"));

    let empty = write(dir.path(), "empty.csv", "");
    let out = replay(empty.to_str().unwrap(), est.to_str().unwrap());
    assert!(out.status.success(), "an empty recording is not an error");
    assert_eq!(rows(&est), 0);
    // but it is said
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("warning: ") && err.contains("no IMU sample"),
        "{err}"
    );
    // IMU rows without a barometer: estimates, and a warning that they drift
    let no_baro = write(
        dir.path(),
        "nobaro.csv",
        &(0..400).map(|i| imu(i as f64 * 0.005)).collect::<String>(),
    );
    let out = replay(no_baro.to_str().unwrap(), est.to_str().unwrap());
    assert!(out.status.success());
    assert_eq!(rows(&est), 400);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no barometer sample"), "{err}");
    assert!(!err.contains("no IMU sample"), "{err}");
}

/// A recording with only the reference barometer's rows: the reference
/// corrects the weather, it does not hold the heights, so they drift as with
/// no barometer, and that is said (the reference's samples were counted as
/// barometer samples and nothing was said). The summary counts the two apart.
#[test]
fn a_reference_barometer_alone_is_said_to_be_no_barometer() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::new();
    for i in 0..400 {
        let t = i as f64 * 0.005;
        text += &imu(t);
        if i % 50 == 0 {
            text += &format!("refbaro,{t},101000.0,20.5\n");
        }
    }
    let rec = write(dir.path(), "refonly.csv", &text);
    let est = dir.path().join("est.csv");
    let json = dir.path().join("s.json");
    let out = altifuse()
        .args(["replay", rec.to_str().unwrap(), "--out"])
        .arg(&est)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(rows(&est), 400);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("warning: ")
            && err.contains("refonly.csv holds no worn barometer sample, only the reference's 8"),
        "{err}"
    );
    assert!(
        err.contains("replayed 400 IMU and 0 barometer samples (and 8 of the reference barometer)"),
        "{err}"
    );
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(j["baro_samples"].as_u64(), Some(0), "{j}");
    assert_eq!(j["reference_samples"].as_u64(), Some(8), "{j}");
}

/// One gap and one skipped line are said in the singular (it read
/// "1 gaps in the input; the first:").
#[test]
fn one_gap_and_one_bad_line_are_singular() {
    let dir = tempfile::tempdir().unwrap();
    // the barometer silent from 4 to 6 s: one gap, in its stream alone
    let mut text: String = at_rest()
        .lines()
        .filter(|l| {
            let mut f = l.split(',');
            let (kind, t) = (
                f.next().unwrap(),
                f.next().and_then(|t| t.parse::<f64>().ok()),
            );
            !(kind == "baro" && t.is_some_and(|t| t > 4.0 && t < 6.0))
        })
        .map(|l| format!("{l}\n"))
        .collect();
    text += "imu,not a number\n";
    let rec = write(dir.path(), "gap.csv", &text);
    let est = dir.path().join("est.csv");
    let out = altifuse()
        .args([
            "replay",
            rec.to_str().unwrap(),
            "--out",
            est.to_str().unwrap(),
            "--skip-bad-lines",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("warning: 1 gap in the input:\n  "), "{err}");
    assert!(
        err.contains("baro stream silent from t = 4 to t = 6"),
        "{err}"
    );
    assert!(err.contains("skipped 1 bad line:\n  "), "{err}");
    assert!(
        !err.contains("1 gaps") && !err.contains("1 bad lines"),
        "{err}"
    );
}

#[test]
fn eval_needs_truth_and_scores_it() {
    let dir = tempfile::tempdir().unwrap();
    let (rec, est) = replayed_rest(dir.path());
    let plot = dir.path().join("p.png");
    let out = altifuse()
        .args([
            "eval",
            rec.to_str().unwrap(),
            est.to_str().unwrap(),
            "--json",
            "--plot",
        ])
        .arg(&plot)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rms = j["fused"]["rms_m"].as_f64().unwrap();
    assert!(rms.is_finite() && rms < 0.2, "{j}");
    let png = std::fs::read(&plot).unwrap();
    assert_eq!(&png[..4], b"\x89PNG");

    let no_truth = write(dir.path(), "nt.csv", &imu(0.0));
    let out = altifuse()
        .args(["eval", no_truth.to_str().unwrap(), est.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no truth rows"));
}

/// eval scores only what can be scored: a NaN height (which would make
/// every figure NaN), rows out of time order (which were dropped unsaid) and
/// rows all reversed (which "did not overlap the truth") are refused at
/// their line, and nothing is printed.
#[test]
fn eval_refuses_estimates_that_are_not_finite_or_not_in_time_order() {
    let dir = tempfile::tempdir().unwrap();
    let (rec, est) = replayed_rest(dir.path());
    let text = std::fs::read_to_string(&est).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let mut nan: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    let mut f: Vec<&str> = lines[1500].split(',').collect();
    f[1] = "NaN";
    nan[1500] = f.join(",");
    let t = |i: usize| lines[i].split(',').next().unwrap().parse::<f64>().unwrap();
    let mut swapped: Vec<&str> = lines.clone();
    swapped.swap(1000, 1001);
    let mut reversed = vec![lines[0]];
    reversed.extend(lines[1..].iter().rev());
    for (name, rows, want) in [
        (
            "nan.csv",
            nan.join("\n"),
            "nan.csv:1501: height_m is not finite".to_string(),
        ),
        (
            "swapped.csv",
            swapped.join("\n"),
            format!(
                "swapped.csv:1002: time goes backwards: t = {} after t = {}",
                t(1000),
                t(1001)
            ),
        ),
        (
            "reversed.csv",
            reversed.join("\n"),
            format!(
                "reversed.csv:3: time goes backwards: t = {} after t = {}",
                t(lines.len() - 2),
                t(lines.len() - 1)
            ),
        ),
    ] {
        let bad = write(dir.path(), name, &(rows + "\n"));
        for json in [false, true] {
            let mut cmd = altifuse();
            cmd.args(["eval", rec.to_str().unwrap(), bad.to_str().unwrap()]);
            if json {
                cmd.arg("--json");
            }
            let out = cmd.output().unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success(), "{name}: {err}");
            assert!(err.contains(&want), "{name}: {err}");
            assert!(
                out.stdout.is_empty(),
                "{name}: {}",
                String::from_utf8_lossy(&out.stdout)
            );
        }
        // and as --compare beside a good file
        let out = altifuse()
            .args([
                "eval",
                rec.to_str().unwrap(),
                est.to_str().unwrap(),
                "--compare",
            ])
            .arg(&bad)
            .output()
            .unwrap();
        assert!(!out.status.success());
        assert!(String::from_utf8_lossy(&out.stderr).contains(&want));
    }
}

/// A configuration that would give wrong or non-finite heights is refused
/// before replay writes anything: the sea-level pressure in hPa (2 m RMS
/// error) with a hint, a barometer noise of 1e200 m (NaN stds).
#[test]
fn replay_refuses_a_config_in_hpa_or_with_a_noise_out_of_bounds() {
    let dir = tempfile::tempdir().unwrap();
    let rec = write(dir.path(), "rest.csv", &at_rest());
    for (name, text, want) in [
        (
            "hpa.toml",
            "[barometer]\nsea_level_pa = 1013.25\n",
            "`barometer.sea_level_pa` must be within [30000, 120000] Pa, got 1013.25 (that looks like hPa: 1013.25 hPa is 101325 Pa)",
        ),
        (
            "noise.toml",
            "[filter]\nbaro_noise_m = 1e200\n",
            "`filter.baro_noise_m` must be at most 100 m, got 1e200",
        ),
    ] {
        let cfg = write(dir.path(), name, text);
        let est = dir.path().join(format!("{name}.csv"));
        let out = altifuse()
            .args(["replay", rec.to_str().unwrap(), "--out", est.to_str().unwrap(), "--config"])
            .arg(&cfg)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name}: {err}");
        assert!(err.contains(want) && err.contains(name), "{name}: {err}");
        assert!(!est.exists(), "{name}");
    }
}

/// `altifuse eval … | head` : the reader goes away before eval prints. eval
/// ends as Unix tools do, by SIGPIPE, without a panic message.
#[test]
fn eval_into_a_closed_pipe_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let dir = tempfile::tempdir().unwrap();
    let (rec, est) = replayed_rest(dir.path());
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = altifuse()
        .args(["eval", rec.to_str().unwrap(), est.to_str().unwrap()])
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(
        out.status.signal(),
        Some(libc::SIGPIPE),
        "{:?} {stderr}",
        out.status
    );
}

/// The summary says what the filter did: barometer samples fused and
/// rejected (a spike), zero-velocity updates, and the innovations' NIS.
#[test]
fn replay_reports_what_the_filter_did() {
    let dir = tempfile::tempdir().unwrap();
    let spiked = at_rest().replace("baro,5,101000.0,20.5", "baro,5,100800.0,20.5");
    assert_ne!(spiked, at_rest(), "the spike is in");
    let rec = write(dir.path(), "spike.csv", &spiked);
    let est = dir.path().join("spike.est");
    let out = replay(rec.to_str().unwrap(), est.to_str().unwrap());
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let line = err
        .lines()
        .find(|l| l.starts_with("filter: "))
        .unwrap_or_else(|| panic!("no filter line in {err}"));
    assert!(
        line.starts_with("filter: 99 barometer samples fused, 1 rejected by the gate;"),
        "{line}"
    );
    assert!(line.contains("zero-velocity updates, at rest"), "{line}");
    assert!(line.contains("barometer innovations: mean NIS"), "{line}");
}

/// `altifuse ARGS…`, which must succeed (its stderr shown when not).
fn run_ok(args: &[&str]) -> std::process::Output {
    let out = altifuse().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "altifuse {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `altifuse eval REC EST --json`'s fused RMS and max, m.
fn fused_score(rec: &Path, est: &Path) -> (f64, f64) {
    let out = run_ok(&[
        "eval",
        rec.to_str().unwrap(),
        est.to_str().unwrap(),
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    (
        v["fused"]["rms_m"].as_f64().unwrap(),
        v["fused"]["max_m"].as_f64().unwrap(),
    )
}

#[test]
fn smoothing_offline_knows_each_height_from_both_sides() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("lift.csv");
    let r = rec.to_str().unwrap();
    run_ok(&[
        "simulate",
        "--scenario",
        "lift",
        "--sensor",
        "phone",
        "--seed",
        "10",
        "--out",
        r,
    ]);
    let causal = dir.path().join("causal.est");
    assert!(replay(r, causal.to_str().unwrap()).status.success());
    let smoothed = dir.path().join("smoothed.est");
    let events = dir.path().join("smoothed.events");
    let out = run_ok(&[
        "replay",
        r,
        "--smooth",
        "--out",
        smoothed.to_str().unwrap(),
        "--events",
        events.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("smoothed offline"), "{err}");
    assert_eq!(rows(&smoothed), rows(&causal));
    assert!(events.exists());
    let (c_rms, c_max) = fused_score(&rec, &causal);
    let (s_rms, s_max) = fused_score(&rec, &smoothed);
    // measured: causal 0.038 / 0.122 m, smoothed 0.009 / 0.031 m
    assert!(
        s_rms < 0.5 * c_rms && s_max < 0.5 * c_max,
        "causal {c_rms:.3} / {c_max:.3} m, smoothed {s_rms:.3} / {s_max:.3} m"
    );
    assert!(s_rms < 0.02 && s_max < 0.06, "{s_rms} / {s_max}");

    // eval --compare scores (and plots) the smoothed file beside the first
    let png = dir.path().join("both.png");
    let out = run_ok(&[
        "eval",
        r,
        causal.to_str().unwrap(),
        "--json",
        "--compare",
        smoothed.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["fused"]["rms_m"].as_f64().unwrap(), c_rms);
    assert_eq!(v["compare"]["rms_m"].as_f64().unwrap(), s_rms);
    assert_eq!(v["compare"]["file"], "smoothed.est");
    assert!(v["compare"]["height_std"]["nees"].as_f64().unwrap() > 0.0);
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);

    // bounded memory: a 5 s lag smooths and writes in windows as it goes
    // (measured: within 0.007 m of the whole recording at once, here 10 s
    // windows over 60 s)
    let heights = |p: &Path| -> Vec<f64> {
        std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
            .collect()
    };
    let whole = dir.path().join("whole.est");
    let lagged = dir.path().join("lagged.est");
    for (lag, p) in [("0", &whole), ("5", &lagged)] {
        run_ok(&[
            "replay",
            r,
            "--smooth",
            "--smooth-lag",
            lag,
            "--out",
            p.to_str().unwrap(),
        ]);
    }
    let (a, b) = (heights(&whole), heights(&lagged));
    assert_eq!(a.len(), b.len());
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(worst > 0.0 && worst < 0.03, "lagged vs whole: {worst} m");
    let (l_rms, _) = fused_score(&rec, &lagged);
    assert!(l_rms < 0.5 * c_rms, "{l_rms}");

    let out = altifuse()
        .args([
            "replay",
            r,
            "--smooth",
            "--smooth-lag=-1",
            "--out",
            lagged.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--smooth-lag"));
}

#[test]
fn smoothing_keeps_what_came_before_a_bad_line() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = at_rest();
    let at = text.match_indices("imu,").nth(1500).unwrap().0;
    text.insert_str(at, "baro,7.5,not-a-pressure,20.5\n");
    let rec = write(dir.path(), "bad.csv", &text);
    let est = dir.path().join("est.csv");
    let out = altifuse()
        .args(["replay", rec.to_str().unwrap(), "--smooth"])
        .args(["--out", est.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.csv:"), "{err}");
    assert_eq!(
        rows(&est),
        1500,
        "the estimates before the bad line, smoothed"
    );
    let last = std::fs::read_to_string(&est).unwrap();
    let h: f64 = last
        .lines()
        .last()
        .unwrap()
        .split(',')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    assert!(h.abs() < 0.5, "{h}");
}

/// A read error is not a bad line: `--skip-bad-lines` does not turn it into
/// a successful empty replay, and the message names the file, with no hint
/// to skip lines (a folder given as the recording fails on its first read).
#[test]
fn a_read_error_stops_the_replay_even_when_skipping_bad_lines() {
    let dir = tempfile::tempdir().unwrap();
    let est = dir.path().join("est.csv");
    // a file whose every read fails (EIO): reading a process's memory at
    // offset 0, which is never mapped
    let eio = "/proc/self/mem";
    for skip in [false, true] {
        let mut cmd = altifuse();
        cmd.args(["replay", eio, "--out", est.to_str().unwrap()]);
        if skip {
            cmd.arg("--skip-bad-lines");
        }
        let out = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "skip {skip}: {err}");
        assert!(err.contains("/proc/self/mem:1: read error"), "{err}");
        assert!(!err.contains("--skip-bad-lines"), "{err}");
    }
    let out = altifuse()
        .args(["calibrate", eio, "--skip-bad-lines"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("read error"), "{err}");
    // a folder is refused before it is read, and before any output is made
    let folder = dir.path().join("rec.csv");
    std::fs::create_dir(&folder).unwrap();
    let out = altifuse()
        .args([
            "replay",
            folder.to_str().unwrap(),
            "--out",
            est.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("rec.csv is a folder"),
        "{err}"
    );
}

/// `replay --json F`: the summary for scripts, the same counts as the
/// estimate file and the text summary.
#[test]
fn the_summary_as_json() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = at_rest();
    text.push_str("imu,10.0,not-a-number,0,9.81,0,0,0,1,0,0,0\n");
    let rec = write(dir.path(), "rest.csv", &text);
    let (est, json) = (dir.path().join("est.csv"), dir.path().join("s.json"));
    let out = altifuse()
        .args([
            "replay",
            rec.to_str().unwrap(),
            "--out",
            est.to_str().unwrap(),
        ])
        .arg("--json")
        .arg(&json)
        .arg("--skip-bad-lines")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(j["imu_samples"].as_u64(), Some(2000), "{j}");
    assert_eq!(j["estimates"].as_u64(), Some(rows(&est) as u64), "{j}");
    assert_eq!(j["baro_samples"].as_u64(), Some(100), "{j}");
    assert_eq!(j["skipped_lines"].as_u64(), Some(1), "{j}");
    assert!(
        j["first_skipped"][0]
            .as_str()
            .unwrap()
            .contains("rest.csv:"),
        "{j}"
    );
    let f = &j["filter"];
    assert_eq!(f["baro_fused"].as_u64(), Some(100), "{j}");
    assert!(f["zupts"].as_u64().unwrap() > 0, "at rest: {j}");
    assert!(f["stationary_fraction"].as_f64().unwrap() > 0.5, "{j}");
    assert!(j["nis"]["mean"].as_f64().unwrap().is_finite(), "{j}");
    assert_eq!(j["smoothed"], false);
    // the text summary says the same
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("replayed 2000 IMU and 100 barometer samples"),
        "{err}"
    );
}

/// A flag that only means something with another was accepted alone and
/// ignored (`--smooth-lag 5` without `--smooth`).
#[test]
fn a_flag_without_the_one_it_qualifies_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.est");
    for (flag, needs) in [
        (["--smooth-lag", "5"], "--smooth"),
        (["--floor-height-m", "3"], "--events"),
    ] {
        let o = altifuse()
            .args(["replay", "no-matter.csv", "--out", out.to_str().unwrap()])
            .args(flag)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(needs), "{err}");
    }
    assert!(!out.exists());
}

/// A pressure change faster than weather, seen by both barometers (+200 Pa,
/// ≈ 17 m, over 60 s: a building's ventilation, a door): the reference's
/// weather filter followed it only at its slow rate, and the replay was
/// metres off for minutes (simulated elevator, phone, seed 2: RMS / max
/// 1.73 / 4.38 m, against 0.024 / 0.064 m without the change). The
/// reference now finds the change and its correction follows it; the
/// replay says so.
#[test]
fn a_fast_pressure_change_seen_by_both_barometers_is_taken_out() {
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("elevator.csv");
    run_ok(&[
        "simulate",
        "--scenario",
        "elevator",
        "--sensor",
        "phone",
        "--seed",
        "2",
        "--out",
        plain.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&plain).unwrap();
    let mut changed = String::new();
    let mut t0 = None;
    for line in text.lines() {
        let f: Vec<&str> = line.split(',').collect();
        let t = f.get(1).and_then(|t| t.parse::<f64>().ok());
        if t0.is_none() && !line.starts_with('#') {
            t0 = t;
        }
        if let (["baro" | "refbaro", _, p, rest @ ..], Some(t), Some(t0)) = (&f[..], t, t0) {
            let dp = 200.0 * ((t - t0 - 30.0) / 60.0).clamp(0.0, 1.0);
            let p: f64 = p.parse().unwrap();
            changed += &format!("{},{},{}", f[0], f[1], p + dp);
            for r in rest {
                changed += &format!(",{r}");
            }
        } else {
            changed += line;
        }
        changed.push('\n');
    }
    let rec = write(dir.path(), "changed.csv", &changed);
    let mut scores = Vec::new();
    for r in [&plain, &rec] {
        let est = r.with_extension("est.csv");
        let json = r.with_extension("json");
        let out = run_ok(&[
            "replay",
            r.to_str().unwrap(),
            "--out",
            est.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ]);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).to_string();
        scores.push((
            fused_score(r, &est),
            v["reference_changes"].as_u64(),
            stderr,
        ));
    }
    let ((plain_rms, _), plain_changes, plain_err) = &scores[0];
    assert_eq!(*plain_changes, Some(0), "no change in the plain run");
    assert!(!plain_err.contains("faster than weather"), "{plain_err}");
    let ((rms, max), changes, stderr) = &scores[1];
    assert!(
        *rms < 0.2 && *max < 1.0,
        "with the change: RMS {rms:.3} / max {max:.3} m (plain RMS {plain_rms:.3})"
    );
    assert!(changes.is_some_and(|c| c >= 1), "{changes:?}");
    assert!(
        stderr.contains("the reference barometer saw") && stderr.contains("faster than weather"),
        "{stderr}"
    );
}
