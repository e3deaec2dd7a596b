//! An output named like an input: every command that writes files refuses,
//! before it creates any, and the file that was there is untouched
//! (`altifuse replay rec.csv --out rec.csv` used to truncate the recording
//! and report an empty replay as a success).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn altifuse(args: &[&Path]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_altifuse"))
        .args(args)
        .output()
        .unwrap()
}

fn p(s: &str) -> &Path {
    Path::new(s)
}

/// 10 s at rest: 200 Hz IMU, 10 Hz barometer, truth at 0.
fn recording(dir: &Path) -> PathBuf {
    let mut s = String::from("# altifuse recording v1\n");
    for i in 0..2000 {
        let t = i as f64 * 0.005;
        s += &format!("imu,{t},0.01,-0.02,9.81,0.001,0.002,0.003,1,0,0,0\n");
        if i % 20 == 0 {
            s += &format!("baro,{t},101000.0,20.5\n");
        }
        s += &format!("truth,{t},0\n");
    }
    let rec = dir.join("rec.csv");
    std::fs::write(&rec, s).unwrap();
    rec
}

fn refused(o: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "accepted: {err}");
    for n in needles {
        assert!(err.contains(n), "{n:?} not in {err}");
    }
}

#[test]
fn replay_refuses_to_write_over_its_recording_or_its_other_output() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording(dir.path());
    let before = std::fs::read(&rec).unwrap();
    // the same path, another spelling of it, a symlink to it
    let dotted = dir.path().join(".").join("rec.csv");
    let link = dir.path().join("link.csv");
    std::os::unix::fs::symlink(&rec, &link).unwrap();
    for out in [&rec, &dotted, &link] {
        let o = altifuse(&[p("replay"), &rec, p("--out"), out]);
        refused(&o, &["--out", "the recording", "rec.csv"]);
        let o = altifuse(&[
            p("replay"),
            &rec,
            p("--out"),
            p("/dev/null"),
            p("--events"),
            out,
        ]);
        refused(&o, &["--events", "the recording"]);
        assert_eq!(std::fs::read(&rec).unwrap(), before);
    }
    let est = dir.path().join("est.csv");
    let o = altifuse(&[p("replay"), &rec, p("--out"), &est, p("--events"), &est]);
    refused(&o, &["--out", "--events", "same file"]);
    assert!(!est.exists(), "nothing is created when refused");

    // the guard does not stand in the way of a good run, nor of /dev/null twice
    let o = altifuse(&[p("replay"), &rec, p("--out"), &est]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let null = p("/dev/null");
    let o = altifuse(&[p("replay"), &rec, p("--out"), null, p("--events"), null]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn a_missing_recording_or_a_bad_setting_costs_no_existing_estimate_file() {
    let dir = tempfile::tempdir().unwrap();
    let est = dir.path().join("est.csv");
    std::fs::write(&est, "kept\n").unwrap();
    let o = altifuse(&[p("replay"), &dir.path().join("nope.csv"), p("--out"), &est]);
    refused(&o, &["nope.csv"]);
    assert_eq!(std::fs::read_to_string(&est).unwrap(), "kept\n");
    // nor does a setting that is refused (the step classifier's floor height)
    let rec = recording(dir.path());
    let ev = dir.path().join("ev.csv");
    let o = altifuse(&[
        p("replay"),
        &rec,
        p("--out"),
        &est,
        p("--events"),
        &ev,
        p("--floor-height-m=-1"),
    ]);
    refused(&o, &["floor_height_m"]);
    assert_eq!(std::fs::read_to_string(&est).unwrap(), "kept\n");
    assert!(!ev.exists());
}

#[test]
fn eval_check_and_import_refuse_an_output_that_is_an_input() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording(dir.path());
    let est = dir.path().join("est.csv");
    assert!(altifuse(&[p("replay"), &rec, p("--out"), &est])
        .status
        .success());
    let (rec_before, est_before) = (std::fs::read(&rec).unwrap(), std::fs::read(&est).unwrap());

    // a plot's name must say .png/.jpg/.svg, so the input is reached
    // through a link with such a name
    let (est_png, rec_svg) = (dir.path().join("e.png"), dir.path().join("r.svg"));
    std::os::unix::fs::symlink(&est, &est_png).unwrap();
    std::os::unix::fs::symlink(&rec, &rec_svg).unwrap();
    let o = altifuse(&[p("eval"), &rec, &est, p("--plot"), &est_png]);
    refused(&o, &["--plot", "the estimates"]);
    let o = altifuse(&[p("eval"), &rec, &est, p("--plot"), &rec_svg]);
    refused(&o, &["--plot", "the recording"]);
    let o = altifuse(&[p("eval"), &rec, &est, p("--plot"), &est]);
    refused(&o, &["est.csv", ".png, .jpg or .svg"]);
    let o = altifuse(&[p("check"), &rec, p("--json"), &rec]);
    refused(&o, &["--json", "the recording"]);
    let o = altifuse(&[p("import"), p("--from"), p("ipin"), &rec, p("--out"), &rec]);
    refused(&o, &["--out", "the input"]);
    assert_eq!(std::fs::read(&rec).unwrap(), rec_before);
    assert_eq!(std::fs::read(&est).unwrap(), est_before);

    // and with other outputs they run
    let plot = dir.path().join("p.png");
    let o = altifuse(&[p("eval"), &rec, &est, p("--plot"), &plot]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json = dir.path().join("c.json");
    let o = altifuse(&[p("check"), &rec, p("--json"), &json]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn run_refuses_to_record_over_the_recording_it_replays() {
    let dir = tempfile::tempdir().unwrap();
    // the record folder is the recording's own folder, and the recording is
    // named as the recorder names its raw file
    let rec = dir.path().join("recording.csv");
    std::fs::rename(recording(dir.path()), &rec).unwrap();
    let before = std::fs::read(&rec).unwrap();
    let o = altifuse(&[p("run"), p("--replay"), &rec, p("--record"), dir.path()]);
    refused(&o, &["the recording replayed", "recording.csv"]);
    assert_eq!(std::fs::read(&rec).unwrap(), before);
}

/// `-` is standard input or output: `simulate --out - | replay - --out -`
/// gives the estimates `replay FILE --out FILE` gives, byte for byte, with
/// and without smoothing; the summaries stay on standard error.
#[test]
fn dash_pipes_a_recording_through_replay() {
    use std::io::Write;
    use std::process::Stdio;
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("lift.csv");
    let sim = |out: &Path| {
        altifuse(&[
            p("simulate"),
            p("--scenario"),
            p("lift"),
            p("--sensor"),
            p("phone"),
            p("--seed"),
            p("2"),
            p("--out"),
            out,
        ])
    };
    let o = sim(&rec);
    assert!(o.status.success());
    let piped = sim(p("-"));
    assert!(piped.status.success());
    assert_eq!(
        piped.stdout,
        std::fs::read(&rec).unwrap(),
        "the recording on stdout"
    );
    assert!(String::from_utf8_lossy(&piped.stderr).contains("wrote standard output"));

    for smooth in [false, true] {
        let est = dir.path().join("est.csv");
        let mut args = vec![p("replay"), &rec, p("--out"), &est];
        if smooth {
            args.push(p("--smooth"));
        }
        assert!(altifuse(&args).status.success());
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_altifuse"));
        cmd.args(["replay", "-", "--out", "-"]);
        if smooth {
            cmd.arg("--smooth");
        }
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut stdin = child.stdin.take().unwrap();
        let text = piped.stdout.clone();
        let feeder = std::thread::spawn(move || stdin.write_all(&text).unwrap());
        let o = child.wait_with_output().unwrap();
        feeder.join().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(o.stdout, std::fs::read(&est).unwrap(), "smooth {smooth}");
        assert!(String::from_utf8_lossy(&o.stderr).contains("-> standard output"));
    }

    // and into eval: `replay REC --out - | eval REC -` scores what the file does
    let est = dir.path().join("est.csv");
    assert!(altifuse(&[p("replay"), &rec, p("--out"), &est])
        .status
        .success());
    let from_file = altifuse(&[p("eval"), &rec, &est, p("--json")]);
    assert!(from_file.status.success());
    let mut child = Command::new(env!("CARGO_BIN_EXE_altifuse"))
        .args(["eval", rec.to_str().unwrap(), "-", "--json"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let text = std::fs::read(&est).unwrap();
    let feeder = std::thread::spawn(move || stdin.write_all(&text).unwrap());
    let piped_eval = child.wait_with_output().unwrap();
    feeder.join().unwrap();
    assert!(piped_eval.status.success());
    assert_eq!(piped_eval.stdout, from_file.stdout);
    let o = altifuse(&[p("eval"), p("-"), p("-")]);
    refused(&o, &["only one of", "standard input"]);

    // a bad line read from standard input is named as such
    let mut child = Command::new(env!("CARGO_BIN_EXE_altifuse"))
        .args(["replay", "-", "--out", "/dev/null"])
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"# altifuse recording v1\nimu,0,1,2\n")
        .unwrap();
    let o = child.wait_with_output().unwrap();
    refused(&o, &["<stdin>:2:", "4 fields"]);
}
