//! Golden replay: a short committed recording in, the committed expected
//! estimate out, compared with a tolerance. Any numerical change to the
//! estimator shows here and in the diff of the expected file; regenerate it
//! on purpose with `tests/golden/regenerate.sh`.

use std::path::Path;
use std::process::Command;

use altifuse_pipeline::estimate::read_estimates;

const GOLDEN: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden/");

#[test]
fn stairs_replay_matches_the_committed_estimate() {
    let input = Path::new(GOLDEN).join("stairs_phone_30s.csv");
    let expected =
        read_estimates(&Path::new(GOLDEN).join("stairs_phone_30s.expected.csv")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("est.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_altifuse"))
        .arg("replay")
        .arg(&input)
        .arg("--out")
        .arg(&out)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let got = read_estimates(&out).unwrap();
    assert_eq!(got.len(), expected.len(), "one estimate per IMU sample");
    assert!(got.len() > 1000);
    // libm may differ in the last bits between machines; anything beyond this is a real change
    const TOL: f64 = 1e-6;
    for (i, (g, e)) in got.iter().zip(&expected).enumerate() {
        let row = i + 2;
        assert_eq!(g.t_s, e.t_s, "row {row}: time");
        for (name, a, b) in [
            ("height_m", g.height_m, e.height_m),
            ("velocity_mps", g.velocity_mps, e.velocity_mps),
            ("height_std_m", g.height_std_m, e.height_std_m),
            ("accel_bias_mps2", g.accel_bias_mps2, e.accel_bias_mps2),
        ] {
            assert!(
                (a - b).abs() <= TOL,
                "row {row}: {name} = {a}, golden {b} (regenerate with tests/golden/regenerate.sh if intended)"
            );
        }
        assert_eq!(g.stationary, e.stationary, "row {row}: stationary");
    }
}

#[test]
fn stairs_events_match_the_committed_events() {
    let input = Path::new(GOLDEN).join("stairs_phone_30s.csv");
    let dir = tempfile::tempdir().unwrap();
    let ev = dir.path().join("ev.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_altifuse"))
        .arg("replay")
        .arg(&input)
        .arg("--out")
        .arg(dir.path().join("est.csv"))
        .arg("--events")
        .arg(&ev)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let got = altifuse_pipeline::events::read_events(&ev).unwrap();
    let expected = altifuse_pipeline::events::read_events(
        &Path::new(GOLDEN).join("stairs_phone_30s.expected-events.csv"),
    )
    .unwrap();
    assert!(!expected.is_empty());
    assert_eq!(got.len(), expected.len(), "{got:?}");
    for (g, e) in got.iter().zip(&expected) {
        assert_eq!((g.kind, g.mode), (e.kind, e.mode));
        assert!((g.t_start_s - e.t_start_s).abs() < 1e-6 && (g.t_end_s - e.t_end_s).abs() < 1e-6);
        assert!(g.rise_m.is_nan() && e.rise_m.is_nan() || (g.rise_m - e.rise_m).abs() < 1e-6);
    }
}
