//! A 2-second run of the real binary: every figure is present and finite.
//! No timing assertions (the machine is shared and noisy).

use std::process::Command;

#[test]
fn two_second_run_writes_every_figure() {
    let dir = std::env::temp_dir().join(format!("latency-smoke-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let json = dir.join("latency.json");
    let out = Command::new(env!("CARGO_BIN_EXE_altifuse-bench"))
        .args([
            "latency",
            "--seconds",
            "2",
            "--max-rate-step-seconds",
            "0.5",
            "--json",
        ])
        .arg(&json)
        .output()
        .expect("running altifuse-bench");
    assert!(
        out.status.success(),
        "altifuse-bench latency failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&json).expect("the --json file");
    let v: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
    for k in [
        "e2e_p50_us",
        "e2e_p99_us",
        "e2e_p999_us",
        "e2e_max_us",
        "lost",
        "cpu_percent_total",
        "uds_e2e_p99_us",
        "iox_hop_p999_us",
        "max_rate_hz",
    ] {
        let x = v[k].as_f64();
        assert!(x.is_some_and(f64::is_finite), "top-level {k} = {}", v[k]);
    }
    assert!(
        v["best"].as_str().is_some_and(|b| b != "none"),
        "best = {}",
        v["best"]
    );
    let variants = v["variants"].as_array().expect("variants");
    assert!(variants.len() >= 5, "{} variants", variants.len());
    let names: Vec<&str> = variants.iter().filter_map(|x| x["name"].as_str()).collect();
    for kind in ["iox-hop/", "iox-chain/", "uds-chain/", "threads-chain/"] {
        assert!(
            names.iter().any(|n| n.starts_with(kind)),
            "no {kind} variant in {names:?}"
        );
    }
    for x in variants {
        for k in [
            "e2e_p50_us",
            "e2e_p99_us",
            "e2e_p999_us",
            "e2e_max_us",
            "wake_jitter_p99_us",
            "cpu_percent_total",
        ] {
            assert!(
                x[k].as_f64().is_some_and(f64::is_finite),
                "{} {k} = {} (notes {})",
                x["name"],
                x[k],
                x["notes"]
            );
        }
        assert!(
            x["received"].as_u64().is_some_and(|n| n > 0),
            "{}",
            x["name"]
        );
        assert!(x["hops"].as_object().is_some_and(|h| !h.is_empty()));
    }
    // the terminal table is there too
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("best: "), "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}
