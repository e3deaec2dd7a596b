//! `altifuse check` run as a binary: on simulated recordings, on time and
//! with the barometer 3 s late, and on a real CoreMotion episode.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use altifuse_pipeline::import::baro_earlier;
use altifuse_pipeline::recording::{Record, RecordingReader, RecordingWriter};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data");

fn altifuse(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_altifuse"))
        .args(args)
        .output()
        .expect("run altifuse")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn ok(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout.clone()).unwrap()
}

/// A simulated phone elevator recording, its barometer `late_s` late.
fn simulated(dir: &Path, late_s: f64) -> PathBuf {
    let sim = dir.join("sim.csv");
    ok(&altifuse(&[
        "simulate",
        "--scenario",
        "elevator",
        "--sensor",
        "phone",
        "--seed",
        "3",
        "--out",
        s(&sim),
    ]));
    let mut records: Vec<Record> = RecordingReader::open(&sim)
        .unwrap()
        .map(|r| r.unwrap())
        .collect();
    baro_earlier(&mut records, -late_s);
    let out = dir.join(format!("late{late_s}.csv"));
    let mut w = RecordingWriter::new(std::fs::File::create(&out).unwrap()).unwrap();
    for r in &records {
        w.write(r).unwrap();
    }
    w.into_inner();
    out
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn on_time_the_noise_model_fits_and_no_delay_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let rec = simulated(dir.path(), 0.0);
    let j = dir.path().join("check.json");
    let out = ok(&altifuse(&["check", s(&rec), "--json", s(&j)]));
    assert!(out.contains("the noise model fits"), "{out}");
    // replay's summary points to the check only when the NIS is high
    let est = dir.path().join("est.csv");
    let o = altifuse(&["replay", s(&rec), "--out", s(&est)]);
    assert!(o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("hint:"));
    let j = json(&j);
    assert!(j["baro_late_s"].is_null(), "{j}");
    let nis = j["self_check"]["nis_moving"].as_f64().unwrap();
    assert!((0.5..=2.0).contains(&nis), "{nis}");
    assert!(j["reference_samples"].as_u64().unwrap() > 0);
}

#[test]
fn a_barometer_3_s_late_is_found_and_the_key_that_fixes_it_named() {
    let dir = tempfile::tempdir().unwrap();
    let rec = simulated(dir.path(), 3.0);
    let j = dir.path().join("check.json");
    let out = ok(&altifuse(&["check", s(&rec), "--json", s(&j)]));
    assert!(out.contains("fits best 3 s late"), "{out}");
    assert!(out.contains("baro_delay_s = 3"), "{out}");
    assert_eq!(json(&j)["baro_late_s"].as_f64(), Some(3.0));
    let est = dir.path().join("est.csv");
    let o = altifuse(&["replay", s(&rec), "--out", s(&est)]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("hint: `altifuse check"), "{err}");

    // with the delay configured, the model fits again
    let cfg = dir.path().join("late.toml");
    std::fs::write(&cfg, "[filter]\nbaro_delay_s = 3.0\n").unwrap();
    let out = ok(&altifuse(&["check", s(&rec), "--config", s(&cfg)]));
    assert!(out.contains("the noise model fits"), "{out}");
}

#[test]
fn a_real_coremotion_episode_read_directly() {
    let ep = Path::new(DATA).join("coremotion-iphone/riding_the_elevator_is_fun");
    assert!(
        ep.with_file_name("riding_the_elevator_is_fun_baro.csv")
            .is_file(),
        "real data missing: {}",
        ep.display()
    );
    let dir = tempfile::tempdir().unwrap();
    let j = dir.path().join("check.json");
    let out = ok(&altifuse(&[
        "check",
        "--from",
        "coremotion",
        s(&ep),
        "--json",
        s(&j),
    ]));
    // the delay scan of `altifuse-bench real`: 3 s, mean NIS 185 → 87
    assert!(out.contains("fits best 3 s late"), "{out}");
    assert!(out.contains("no reference barometer"), "{out}");
    assert_eq!(json(&j)["baro_late_s"].as_f64(), Some(3.0));
}

#[test]
fn a_missing_file_is_named() {
    let o = altifuse(&["check", "/nonexistent/rec.csv"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("/nonexistent/rec.csv"), "{err}");
}

#[test]
fn without_a_barometer_there_is_nothing_to_check() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("imu.csv");
    let rows: String = (0..400)
        .map(|i| format!("imu,{},0,0,9.81,0,0,0,1,0,0,0\n", i as f64 * 0.005))
        .collect();
    std::fs::write(&rec, rows).unwrap();
    let out = ok(&altifuse(&["check", s(&rec)]));
    assert!(out.contains("nothing to check"), "{out}");
    assert!(out.contains("0 barometer samples,"), "{out}");
    assert!(!out.contains("NaN"), "{out}");
}
