//! `altifuse calibrate` end to end: a synthetic six-position recording with
//! known bias, gains and g, through the built binary, back into a Config.

use std::io::Write;
use std::path::Path;
use std::process::{Command, Output};

use altifuse_pipeline::recording::{Record, RecordingWriter};
use altifuse_pipeline::Config;
use altifuse_stages::calibrate::synthetic::{samples, six_faces_and, Session};

fn session(positions: usize) -> Session {
    let mut attitudes = six_faces_and(&[(30.0, 25.0), (-60.0, 45.0)]);
    attitudes.truncate(positions);
    Session {
        bias_mps2: [-0.11, 0.07, 0.19],
        gain: [0.988, 1.009, 1.015],
        gravity_mps2: 9.8123,
        rate_hz: 200.0,
        static_s: 7.0,
        turn_s: 2.5,
        accel_noise_mps2: 0.04,
        gyro_noise_rps: 0.004,
        attitudes,
    }
}

fn write_recording(path: &Path, s: &Session) {
    let f = std::fs::File::create(path).unwrap();
    let mut w = RecordingWriter::new(std::io::BufWriter::new(f)).unwrap();
    w.comment("synthetic six-position calibration session")
        .unwrap();
    for x in samples(s, 3) {
        w.write(&Record::Imu(x)).unwrap();
    }
    w.flush().unwrap();
}

fn calibrate(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_altifuse"))
        .arg("calibrate")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn prints_a_calibration_section_that_recovers_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("six.csv");
    let truth = session(8);
    write_recording(&rec, &truth);

    let g = truth.gravity_mps2.to_string();
    let out = calibrate(&[
        rec.to_str().unwrap(),
        "--min-static-s",
        "5",
        "--gravity",
        &g,
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("8 static segment(s)"), "{stdout}");
    assert!(stdout.contains("8 distinct orientation(s)"), "{stdout}");
    assert!(stdout.contains("residual"), "{stdout}");

    // The whole output pastes into config.toml.
    let cfg = Config::from_toml(&stdout, None).unwrap();
    let c = &cfg.calibration;
    for i in 0..3 {
        assert!(
            (c.accel_bias_mps2[i] - truth.bias_mps2[i]).abs() < 0.005,
            "bias {:?} vs {:?}",
            c.accel_bias_mps2,
            truth.bias_mps2
        );
        assert!(
            (c.accel_gain[i] - truth.gain[i]).abs() < 5e-4,
            "gain {:?} vs {:?}",
            c.accel_gain,
            truth.gain
        );
    }
    assert!((c.gravity_mps2 - truth.gravity_mps2).abs() < 1e-6);

    // Without g: gains' mean 1, the products k·g kept.
    let out = calibrate(&[rec.to_str().unwrap(), "--min-static-s", "5"]);
    assert!(out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("gains' mean is fixed to 1"), "{stdout}");
    let c = Config::from_toml(&stdout, None).unwrap().calibration;
    let mean_k = truth.gain.iter().sum::<f64>() / 3.0;
    assert!((c.gravity_mps2 - truth.gravity_mps2 * mean_k).abs() < 5e-3);

    // From latitude and altitude: the normal gravity formula.
    let out = calibrate(&[
        rec.to_str().unwrap(),
        "--latitude",
        "52.0",
        "--altitude",
        "30",
    ]);
    assert!(out.status.success());
    let c = Config::from_toml(&String::from_utf8_lossy(&out.stdout), None)
        .unwrap()
        .calibration;
    assert!(
        (c.gravity_mps2 - 9.812381).abs() < 1e-5,
        "{}",
        c.gravity_mps2
    );
}

/// A site's g, latitude and altitude out of range are refused, naming the
/// flag and the range, before the recording is read: `--altitude 2e7` gave
/// g = -51.9 m/s² and negative gains, `--gravity 1e308` infinite residuals.
#[test]
fn a_site_out_of_range_names_the_flag_and_the_range() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("six.csv");
    write_recording(&rec, &session(8));
    let rec = rec.to_str().unwrap();
    for (args, want) in [
        (
            &["--latitude", "45", "--altitude", "2e7"][..],
            "--altitude must be within [-500, 9000] m, got 20000000",
        ),
        (
            &["--latitude", "45", "--altitude", "-600"],
            "--altitude must be within [-500, 9000] m, got -600",
        ),
        (
            &["--latitude", "45", "--altitude", "nan"],
            "--altitude must be within [-500, 9000] m, got NaN",
        ),
        (
            &["--latitude", "91"],
            "--latitude must be within [-90, 90] degrees, got 91",
        ),
    ] {
        let out = calibrate(&[&[rec][..], args].concat());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}");
    }
    for g in ["1e308", "9.5", "10", "-9.81", "inf"] {
        let out = calibrate(&[rec, "--gravity", g]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{g}: {err}");
        let want = format!("--gravity must be within [9.7, 9.9] m/s2, got {g}\n");
        assert!(err.ends_with(&want), "{g}: {err}");
    }
    // the ends of the ranges are sites
    for args in [
        &["--latitude", "-90", "--altitude", "-500"][..],
        &["--latitude", "90", "--altitude", "9000"],
        &["--gravity", "9.7"],
        &["--gravity", "9.9"],
    ] {
        let out = calibrate(&[&[rec][..], args].concat());
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let c = Config::from_toml(&String::from_utf8_lossy(&out.stdout), None).unwrap();
        assert!(
            c.calibration
                .accel_gain
                .iter()
                .all(|k| (0.9..1.1).contains(k)),
            "{args:?}"
        );
    }
}

#[test]
fn too_few_orientations_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("four.csv");
    write_recording(&rec, &session(4));
    let out = calibrate(&[rec.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("found 4 distinct static orientation"), "{err}");
    assert!(err.contains("four.csv"), "{err}");
}

#[test]
fn bad_input_names_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.csv");
    let out = calibrate(&[missing.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nope.csv"));

    let rec = dir.path().join("bad.csv");
    write_recording(&rec, &session(8));
    let mut f = std::fs::OpenOptions::new().append(true).open(&rec).unwrap();
    writeln!(f, "imu,1000,not-a-number,0,9.8,0,0,0,,,,").unwrap();
    drop(f);
    let out = calibrate(&[rec.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.csv:") && err.contains("ax"), "{err}");
    let out = calibrate(&[rec.to_str().unwrap(), "--skip-bad-lines"]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("skipped 1 bad line"));

    let out = calibrate(&[rec.to_str().unwrap(), "--min-static-s", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--min-static-s"));
}

/// `calibrate -` reads the recording from standard input, as replay, eval
/// and check read `-` (it failed: "cannot open recording -").
#[test]
fn standard_input_is_read_as_the_recording() {
    use std::process::Stdio;
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("six.csv");
    write_recording(&rec, &session(8));
    let from_file = calibrate(&[rec.to_str().unwrap(), "--min-static-s", "5"]);
    assert!(from_file.status.success());
    let mut child = Command::new(env!("CARGO_BIN_EXE_altifuse"))
        .args(["calibrate", "-", "--min-static-s", "5"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(&std::fs::read(&rec).unwrap()).unwrap();
    drop(stdin);
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (
        String::from_utf8_lossy(&from_file.stdout).into_owned(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
    );
    assert_eq!(
        b.lines().next(),
        Some("# altifuse calibrate <stdin>"),
        "{b}"
    );
    assert_eq!(
        a.lines().skip(1).collect::<Vec<_>>(),
        b.lines().skip(1).collect::<Vec<_>>()
    );
}
