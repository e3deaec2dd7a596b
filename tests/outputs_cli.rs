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

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data");

/// A copy of the real phyphox export and of a CoreMotion episode, writable.
fn real_inputs(dir: &Path) -> (PathBuf, PathBuf) {
    let phy = dir.join("phyphox");
    std::fs::create_dir_all(phy.join("meta")).unwrap();
    for f in [
        "Accelerometer.csv",
        "Gyroscope.csv",
        "Barometer.csv",
        "meta/device.csv",
        "meta/time.csv",
    ] {
        std::fs::copy(Path::new(DATA).join("phyphox-iphone").join(f), phy.join(f)).unwrap();
    }
    let cm = dir.join("cm");
    std::fs::create_dir_all(&cm).unwrap();
    for suf in ["accel", "gyro", "attitude", "baro"] {
        let name = format!("stairway_workout_{suf}.csv");
        std::fs::copy(
            Path::new(DATA).join("coremotion-iphone").join(&name),
            cm.join(&name),
        )
        .unwrap();
    }
    (phy, cm)
}

/// A folder or an episode is read as several files: none of them may be an
/// output (each of these used to be overwritten, or emptied).
#[test]
fn no_output_may_be_a_file_an_import_reads() {
    let dir = tempfile::tempdir().unwrap();
    let (phy, cm) = real_inputs(dir.path());
    let baro = phy.join("Barometer.csv");
    let acc = phy.join("Accelerometer.csv");
    let gyr = phy.join("Gyroscope.csv");
    let cm_baro = cm.join("stairway_workout_baro.csv");
    let cm_gyro = cm.join("stairway_workout_gyro.csv");
    let episode = cm.join("stairway_workout");
    let cm_accel = cm.join("stairway_workout_accel.csv");
    let time = phy.join("meta").join("time.csv");
    let device = phy.join("meta").join("device.csv");
    let before: Vec<Vec<u8>> = [&baro, &acc, &gyr, &cm_baro, &cm_gyro, &time, &device]
        .iter()
        .map(|f| std::fs::read(f).unwrap())
        .collect();
    let phyphox = p("phyphox");
    let coremotion = p("coremotion");
    let runs: [Vec<&Path>; 8] = [
        vec![p("replay"), p("--from"), phyphox, &phy, p("--out"), &baro],
        // the meta files, read for the notes (time.csv was overwritten)
        vec![p("import"), p("--from"), phyphox, &phy, p("--out"), &time],
        vec![p("replay"), p("--from"), phyphox, &phy, p("--out"), &device],
        vec![
            p("replay"),
            p("--from"),
            phyphox,
            &phy,
            p("--out"),
            p("/dev/null"),
            p("--json"),
            &gyr,
        ],
        vec![p("import"), p("--from"), phyphox, &phy, p("--out"), &acc],
        vec![p("check"), p("--from"), phyphox, &phy, p("--json"), &gyr],
        vec![
            p("import"),
            p("--from"),
            coremotion,
            &episode,
            p("--out"),
            &cm_baro,
        ],
        vec![
            p("replay"),
            p("--from"),
            coremotion,
            &cm_accel,
            p("--out"),
            &cm_gyro,
        ],
    ];
    for args in &runs {
        let o = altifuse(args);
        refused(&o, &["read by the import"]);
    }
    for (f, b) in [&baro, &acc, &gyr, &cm_baro, &cm_gyro, &time, &device]
        .iter()
        .zip(&before)
    {
        assert_eq!(&std::fs::read(f).unwrap(), b, "{} changed", f.display());
    }
    // the episode by its prefix, and by --episode, as import takes it
    let est = dir.path().join("est.csv");
    let o = altifuse(&[
        p("replay"),
        p("--from"),
        coremotion,
        &episode,
        p("--out"),
        &est,
        p("-q"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let by_prefix = std::fs::read(&est).unwrap();
    let o = altifuse(&[
        p("replay"),
        p("--from"),
        coremotion,
        &cm,
        p("--episode"),
        p("stairway_workout"),
        p("--out"),
        &est,
        p("-q"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read(&est).unwrap(), by_prefix);
    assert!(by_prefix.len() > 1000);
}

/// What fails before the replay starts (an unknown format, a failed import,
/// a folder given as the recording, an output that cannot be created) costs
/// no output that was there; the summary file is written only with a
/// summary, so a replay stopped by a bad line leaves the old one.
#[test]
fn nothing_is_truncated_until_every_input_and_output_is_ready() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording(dir.path());
    let est = dir.path().join("est.csv");
    let json = dir.path().join("s.json");
    let nodir = dir.path().join("no").join("such.csv");
    let folder = dir.path().join("folder");
    std::fs::create_dir(&folder).unwrap();
    let reset = || {
        std::fs::write(&est, "kept\n").unwrap();
        std::fs::write(&json, "kept\n").unwrap();
    };
    let kept = |case: &str| {
        assert_eq!(
            std::fs::read_to_string(&est).unwrap(),
            "kept\n",
            "{case}: --out"
        );
        assert_eq!(
            std::fs::read_to_string(&json).unwrap(),
            "kept\n",
            "{case}: --json"
        );
    };
    let cases: [(&str, Vec<&Path>, &[&str]); 5] = [
        (
            "unknown format",
            vec![
                &rec,
                p("--from"),
                p("foo"),
                p("--out"),
                &est,
                p("--json"),
                &json,
            ],
            &["unknown format"],
        ),
        (
            "failed import",
            vec![
                &rec,
                p("--from"),
                p("ipin"),
                p("--out"),
                &est,
                p("--json"),
                &json,
            ],
            &["ACCE"],
        ),
        (
            "a folder",
            vec![&folder, p("--out"), &est, p("--json"), &json],
            &["is a folder"],
        ),
        (
            "--events cannot be created",
            vec![
                &rec,
                p("--out"),
                &est,
                p("--json"),
                &json,
                p("--events"),
                &nodir,
            ],
            &["--events", "such.csv"],
        ),
        (
            "--out cannot be created",
            vec![&rec, p("--out"), &nodir, p("--json"), &json],
            &["--out", "such.csv"],
        ),
    ];
    for (case, args, needles) in cases {
        if case == "--out cannot be created" {
            std::fs::write(&est, "kept\n").unwrap();
        }
        reset();
        let mut a = vec![p("replay")];
        a.extend(args);
        refused(&altifuse(&a), needles);
        kept(case);
    }
    // a bad line stops the replay: the estimates up to it are written (as
    // before), the old summary stays; a new summary file is not left empty
    reset();
    let mut text = std::fs::read_to_string(&rec).unwrap();
    text.truncate(text.len() / 2);
    text.push_str("imu,5\n");
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, text).unwrap();
    let o = altifuse(&[p("replay"), &bad, p("--out"), &est, p("--json"), &json]);
    refused(&o, &["bad.csv:"]);
    assert!(std::fs::read_to_string(&est).unwrap().lines().count() > 100);
    assert_eq!(std::fs::read_to_string(&json).unwrap(), "kept\n");
    let new_json = dir.path().join("new.json");
    let o = altifuse(&[p("replay"), &bad, p("--out"), &est, p("--json"), &new_json]);
    refused(&o, &["bad.csv:"]);
    assert!(!new_json.exists());
}

/// A pipe can be read once: `--smooth` (two passes) used to find it empty on
/// the second and write no estimate, exit 0.
#[test]
fn smoothing_a_named_pipe_replays_all_of_it() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording(dir.path());
    let fifo = dir.path().join("rec.fifo");
    let ok = Command::new("mkfifo").arg(&fifo).status().unwrap();
    assert!(ok.success());
    let (est_file, est_fifo) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
    let o = altifuse(&[
        p("replay"),
        &rec,
        p("--out"),
        &est_file,
        p("--smooth"),
        p("-q"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let writer = {
        let (rec, fifo) = (rec.clone(), fifo.clone());
        std::thread::spawn(move || std::fs::write(fifo, std::fs::read(rec).unwrap()).unwrap())
    };
    let o = altifuse(&[
        p("replay"),
        &fifo,
        p("--out"),
        &est_fifo,
        p("--smooth"),
        p("-q"),
    ]);
    writer.join().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (
        std::fs::read(&est_file).unwrap(),
        std::fs::read(&est_fifo).unwrap(),
    );
    assert_eq!(String::from_utf8_lossy(&a).lines().count(), 2001);
    assert!(a == b, "the pipe's estimates differ from the file's");
}

/// `check --json -` writes the JSON to standard output (it used to create a
/// file named `-`), and its report then goes to standard error.
#[test]
fn check_json_to_standard_output() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording(dir.path());
    let o = Command::new(env!("CARGO_BIN_EXE_altifuse"))
        .current_dir(dir.path())
        .args([p("check"), &rec, p("--json"), p("-")])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("stdout is the JSON");
    assert_eq!(j["imu_samples"], 2000);
    assert!(String::from_utf8_lossy(&o.stderr).contains("2000 IMU samples"));
    assert!(!dir.path().join("-").exists());
}
