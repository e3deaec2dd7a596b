//! The offline events path end to end: simulated stairs → the chain
//! (`Estimator`) and the step classifier (`OfflineSteps`) → the events CSV
//! on disk → read back, against the simulator's truth.

use altifuse_pipeline::events::{read_events, EventKind, EventMode, EventWriter, EVENTS_HEADER};
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::wire::HeightEstimate;
use altifuse_pipeline::Config;
use altifuse_stages::sim::{Scenario, SensorKind, SimSpec, Simulator};
use altifuse_stages::steps::{OfflineSteps, StepConfig};
use altifuse_stages::Estimator;

#[test]
fn stairs_events_written_and_read_back() {
    let records: Vec<Record> =
        Simulator::new(&SimSpec::new(Scenario::Stairs, SensorKind::Phone, 4))
            .unwrap()
            .collect();
    let cfg = Config::default();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("events.csv");
    let mut w = EventWriter::new(std::io::BufWriter::new(
        std::fs::File::create(&path).unwrap(),
    ))
    .unwrap();
    let mut est = Estimator::new(&cfg);
    let mut steps = OfflineSteps::new(&cfg, &StepConfig::default()).unwrap();
    let mut e = HeightEstimate::default();
    let mut write = |ev: &altifuse_pipeline::events::StepEvent| w.write(ev).unwrap();
    for r in &records {
        steps.observe(r);
        if est.push(r, &mut e) {
            steps.push(&e, &mut write);
        }
    }
    steps.finish(&mut write);
    assert_eq!(steps.mismatched(), 0);
    w.flush().unwrap();
    drop(w);

    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(text.lines().next(), Some(EVENTS_HEADER));
    let rows = read_events(&path).unwrap();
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
