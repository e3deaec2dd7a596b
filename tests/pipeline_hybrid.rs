//! The daemon with `[stages] wait = "hybrid"`: 200 Hz end to end through
//! the four processes, nothing lost, the spins actually taken, a clean stop;
//! and a paced replay through it still bit-identical to offline.

mod pipeline_support;

use std::time::Duration;

use pipeline_support::*;

const HYBRID: &str = "[stages]\nwait = \"hybrid\"\n";

/// (spin hits, spin misses) of `stage` from its "wait hybrid:" exit line.
fn spins(log: &str, stage: &str) -> Option<(u64, u64)> {
    let line = log
        .lines()
        .find(|l| l.contains("wait hybrid:") && l.contains(&format!("\"{stage}\"")))?;
    let rest = &line[line.find("spins ")? + 6..];
    let mut it = rest.split_whitespace();
    let hit = it.next()?.parse().ok()?;
    it.next(); // "hit"
    it.next(); // "/"
    let miss = it.next()?.parse().ok()?;
    Some((hit, miss))
}

#[test]
fn hybrid_flows_at_200_hz_without_loss_and_stops_cleanly() {
    let ns = Namespace::new("hyb", HYBRID);
    let mut d = ns.daemon(&[]);
    ns.wait_for_stages(Duration::from_secs(20));
    let tap = ns.tap("estimate");
    let rows = tap.wait_rows(1, Duration::from_secs(10));
    let t0 = rows[0].0;
    std::thread::sleep(Duration::from_secs(3).saturating_sub(t0.elapsed()));
    let rows = tap.rows();
    let wall = rows
        .last()
        .unwrap()
        .0
        .duration_since(rows[0].0)
        .as_secs_f64();
    let rate = (rows.len() - 1) as f64 / wall;
    eprintln!("hybrid: {rate:.1} Hz at the consumer over {wall:.2} s");
    assert!((180.0..=220.0).contains(&rate), "rate {rate} Hz");
    let gaps = rows
        .windows(2)
        .filter(|w| (w[1].2 - w[0].2 - 0.005).abs() > 1e-6)
        .count();
    assert_eq!(gaps, 0, "the consumer missed estimates");
    let st = ns.status();
    for (name, _, _, dropped) in &st {
        assert_eq!(*dropped, 0, "{name} dropped samples: {st:?}");
    }
    drop(tap);
    assert!(d.stop(Duration::from_secs(10)), "{}", d.log());
    // every receiving stage took the hybrid path: most samples were met by
    // a spin (a loaded machine misses some; those fall back to the event)
    let log = d.log();
    for stage in ["project", "fuse"] {
        let (hit, miss) =
            spins(&log, stage).unwrap_or_else(|| panic!("no wait line of {stage}:\n{log}"));
        eprintln!("{stage}: spins {hit} hit / {miss} missed");
        assert!(
            hit > 100,
            "{stage}: only {hit} spins met their sample\n{log}"
        );
    }
    assert!(log.contains("\"acquire\""), "{log}");
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
    assert!(ns.root_files().is_empty(), "left: {:?}", ns.root_files());
}

#[test]
fn hybrid_replay_at_real_time_pace_is_bit_identical_to_offline() {
    let ns = Namespace::new("hybrt", HYBRID);
    let rec = ns.path("input.csv");
    write_recording(&rec, 2.0);
    let out = ns.path("out");
    let mut d = ns.daemon(&[
        "--replay",
        rec.to_str().unwrap(),
        "--exit-at-end",
        "--record",
        out.to_str().unwrap(),
    ]);
    assert!(d.wait(Duration::from_secs(60)), "{}", d.log());
    let offline = offline_estimates(&rec, &altifuse_pipeline::Config::default());
    let daemon = std::fs::read(out.join("estimates.csv")).unwrap();
    assert!(daemon == offline, "hybrid replay differs from offline");
    assert!(
        ns.shm_files().is_empty(),
        "left in /dev/shm: {:?}",
        ns.shm_files()
    );
}

#[test]
fn a_bad_hybrid_setting_is_named() {
    let ns = Namespace::new("hybbad", "[stages]\nhybrid_spin_limit_us = 0\n");
    let o = ns.cmd("daemon").output().unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("stages.hybrid_spin_limit_us"), "{err}");
}
