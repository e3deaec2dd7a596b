//! `altifuse-bench real` on the recordings in ../shared/data (needed: the
//! test fails without them): what #5 asks of every IPIN trial holds, no
//! estimate is non-finite, and the filter's self-check is reported.

use std::path::PathBuf;
use std::process::Command;

fn data() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data");
    assert!(
        d.is_dir(),
        "{} is missing: the real recordings are needed",
        d.display()
    );
    d
}

#[test]
fn the_real_recordings_hold_their_floors_and_report_the_self_check() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("real.json");
    let out = Command::new(env!("CARGO_BIN_EXE_altifuse-bench"))
        .arg("real")
        .arg("--data")
        .arg(data())
        .arg("--plots")
        .arg(dir.path())
        .arg("--json")
        .arg(&json)
        .output()
        .expect("running altifuse-bench");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("| recording | NIS in motion / at rest |"),
        "{stdout}"
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let ipin = j["ipin"].as_array().unwrap();
    assert_eq!(ipin.len(), 4);
    for t in ipin {
        let name = t["trial"].as_str().unwrap();
        assert_eq!(
            t["assigned_right"], t["landmarks"],
            "{name}: a landmark off its floor"
        );
        assert_eq!(t["non_finite"], 0, "{name}");
        for f in t["floors"].as_array().unwrap() {
            let (lo, hi) = (
                f["shifted_excess_min_m"].as_f64().unwrap(),
                f["shifted_excess_max_m"].as_f64().unwrap(),
            );
            let at = f["spread_m"].as_f64().unwrap() - f["baro_spread_m"].as_f64().unwrap();
            // δ = 0 is one of the shifts
            assert!(lo <= at + 1e-12 && at <= hi + 1e-12, "{name}: {f}");
            assert!(
                f["shifts_over_target"].as_u64().unwrap() <= 21,
                "{name}: {f}"
            );
            // smoothed offline, each floor's spread is within #5's 0.05 m of
            // the barometer's centred average (both see the barometer on
            // both sides of the landmark); measured: −0.21 … +0.04 m
            let smoothed = f["smoothed_spread_m"].as_f64().unwrap()
                - f["baro_centred_spread_m"].as_f64().unwrap();
            assert!(smoothed <= 0.05, "{name}: smoothed {f}");
        }
        let nis = t["self_check"]["nis_moving"].as_f64().unwrap();
        assert!(nis.is_finite() && nis > 0.0, "{name}: NIS {nis}");
        assert!(dir
            .path()
            .join(format!("real_{}.png", name.trim_end_matches(".txt")))
            .is_file());
    }
    assert_eq!(j["phyphox"]["non_finite"], 0);
    // smoothed, the storey agrees with the barometer's (measured −2.66 against
    // −2.69 m): before the smoother started from the noise the first pass
    // learned, the 13 s the filter took to learn it put the start 1.5 m off
    // and the storey at −3.05 m
    let ph = &j["phyphox"];
    let storey = ph["smoothed_storey_m"].as_f64().unwrap() - ph["baro_storey_m"].as_f64().unwrap();
    assert!(storey.abs() < 0.15, "{ph}");
    let cm = j["coremotion"].as_array().unwrap();
    assert_eq!(cm.len(), 6);
    for e in cm {
        assert_eq!(e["non_finite"], 0, "{}", e["episode"]);
    }
    // smoothed offline, our height is nearer Apple's fused altitude:
    // measured, mean RMS difference 0.53 m real time, 0.28 m smoothed
    let mean = |k: &str| cm.iter().map(|e| e[k].as_f64().unwrap()).sum::<f64>() / 6.0;
    let (real_time, smoothed) = (mean("rms_vs_apple_m"), mean("smoothed_rms_vs_apple_m"));
    assert!(smoothed < 0.75 * real_time, "{real_time} vs {smoothed}");
    // CoreMotion's barometer is late: on the lift episodes the filter fits
    // it best ≥ 2 s late, at under 0.8 of the NIS it has taking it as
    // current (measured: 3 s, 134 → 29, 272 → 174, 185 → 87)
    for e in cm.iter().filter(|e| {
        let n = e["episode"].as_str().unwrap();
        n.contains("elevator") || n == "getting_in_and_out"
    }) {
        let scan = e["self_check"]["baro_delay_scan"].as_array().unwrap();
        let at = |i: usize| scan[i][1].as_f64().unwrap();
        let best = (0..scan.len())
            .min_by(|&a, &b| at(a).total_cmp(&at(b)))
            .unwrap();
        let tau = scan[best][0].as_f64().unwrap();
        assert!(
            tau >= 2.0 && at(best) < 0.8 * at(0),
            "{}: {scan:?}",
            e["episode"]
        );
        // the real-time filter with `filter.baro_delay_s = 3` fits the
        // barometer as the recording with its times moved 3 s earlier does
        // (the filter behind the output predictor is that filter)
        let three = scan.iter().find(|x| x[0].as_f64() == Some(3.0)).unwrap();
        let delayed = e["delayed_nis_moving"].as_f64().unwrap();
        let moved = three[1].as_f64().unwrap();
        assert!(
            (delayed - moved).abs() <= 1e-6 * moved,
            "{}: {delayed} vs {moved}",
            e["episode"]
        );
    }
    // and its estimates are finite on every episode, carried forward or not
    for e in cm {
        for k in ["delayed_rms_vs_apple_moved_m", "delayed_largest_jump_m"] {
            assert!(e[k].as_f64().is_some_and(f64::is_finite), "{k}: {e}");
        }
    }
}
