//! The offline events path as a user runs it: `altifuse simulate` stairs →
//! `altifuse replay --out EST.csv --events EVENTS.csv` → the CSV read back
//! and compared with the simulator's step truth.

use std::process::Command;

use altifuse_pipeline::events::{read_events, EventKind, EventMode, EVENTS_HEADER};
use altifuse_pipeline::recording::{Record, RecordingReader};

fn altifuse() -> Command {
    Command::new(env!("CARGO_BIN_EXE_altifuse"))
}

#[test]
fn stairs_events_written_and_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("stairs.csv");
    let est = dir.path().join("est.csv");
    let path = dir.path().join("events.csv");
    let ok = altifuse()
        .args([
            "simulate",
            "--scenario",
            "stairs",
            "--sensor",
            "phone",
            "--seed",
            "4",
            "--out",
        ])
        .arg(&rec)
        .status()
        .unwrap();
    assert!(ok.success());
    let out = altifuse()
        .arg("replay")
        .arg(&rec)
        .arg("--out")
        .arg(&est)
        .arg("--events")
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("step and transit events"));

    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(text.lines().next(), Some(EVENTS_HEADER));
    let rows = read_events(&path).unwrap();
    let records: Vec<Record> = RecordingReader::open(&rec)
        .unwrap()
        .map(|r| r.unwrap())
        .collect();
    let truth = |sign: f64| {
        records
            .iter()
            .filter(|r| matches!(r, Record::Step(s) if s.rise_m * sign > 0.0))
            .count() as i64
    };
    let count = |m: EventMode| rows.iter().filter(|r| r.mode == m).count() as i64;
    assert!((count(EventMode::Up) - truth(1.0)).abs() <= 1);
    assert!((count(EventMode::Down) - truth(-1.0)).abs() <= 1);
    let stairs: Vec<_> = rows
        .iter()
        .filter(|r| r.mode == EventMode::Stairs)
        .collect();
    assert_eq!(stairs.len(), 2, "{rows:?}");
    assert!((stairs[0].rise_m - 3.42).abs() < 0.15 && (stairs[1].rise_m + 3.42).abs() < 0.15);
    assert!(rows
        .iter()
        .filter(|r| r.kind == EventKind::Transit)
        .all(|r| matches!(r.mode, EventMode::Stairs | EventMode::Other)));
}
