//! `altifuse eval` on what a user may give it: a recording without a worn
//! barometer, estimates of a part of the recording only, estimates worse
//! than the barometer alone.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn altifuse() -> Command {
    Command::new(env!("CARGO_BIN_EXE_altifuse"))
}

/// `altifuse ARGS…`, which must succeed (its stderr shown when not).
fn run_ok(args: &[&str]) -> Output {
    let out = altifuse().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "altifuse {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The simulated stairs (73.1 s: 1827 worn barometer samples, 73 of the
/// reference) in `dir`.
fn stairs(dir: &Path) -> PathBuf {
    let rec = dir.join("st.csv");
    run_ok(&["simulate", "--scenario", "stairs", "--out", s(&rec)]);
    rec
}

/// `rec` replayed into `name` in its folder.
fn replayed(rec: &Path, name: &str) -> PathBuf {
    let est = rec.with_file_name(name);
    run_ok(&["replay", s(rec), "--out", s(&est)]);
    est
}

/// `rec` without the rows `drop` says to drop, as `name`.
fn without(rec: &Path, name: &str, drop: impl Fn(&str) -> bool) -> PathBuf {
    let text = std::fs::read_to_string(rec).unwrap();
    let kept: Vec<&str> = text.lines().filter(|l| !drop(l)).collect();
    let p = rec.with_file_name(name);
    std::fs::write(&p, kept.join("\n") + "\n").unwrap();
    p
}

/// The estimate rows of `est` for which `keep(t)` holds, as `name`.
fn estimates_where(est: &Path, name: &str, keep: impl Fn(f64) -> bool) -> PathBuf {
    let text = std::fs::read_to_string(est).unwrap();
    let mut lines = text.lines();
    let mut out = vec![lines.next().unwrap()];
    out.extend(lines.filter(|l| keep(l.split(',').next().unwrap().parse().unwrap())));
    let p = est.with_file_name(name);
    std::fs::write(&p, out.join("\n") + "\n").unwrap();
    p
}

fn eval_json(args: &[&str]) -> (serde_json::Value, String) {
    let mut a = vec!["eval"];
    a.extend(args);
    a.push("--json");
    let out = run_ok(&a);
    (
        serde_json::from_slice(&out.stdout).unwrap(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn eval_text(args: &[&str]) -> (String, String) {
    let mut a = vec!["eval"];
    a.extend(args);
    let out = run_ok(&a);
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Without a worn barometer (the reference's rows only, or none at all)
/// the fused estimate is still scored, and the barometer-only baseline is
/// said to be unavailable, with why (eval refused to score anything: "no
/// barometer samples overlap the truth"); in JSON the baseline is null.
#[test]
fn eval_scores_the_fused_estimate_without_a_worn_barometer() {
    let dir = tempfile::tempdir().unwrap();
    let rec = stairs(dir.path());
    let refonly = without(&rec, "refonly.csv", |l| l.starts_with("baro,"));
    let imuonly = without(&rec, "imuonly.csv", |l| {
        l.starts_with("baro,") || l.starts_with("refbaro,")
    });
    for (rec, why) in [
        (
            &refonly,
            "the recording holds no worn barometer sample, only the reference's 73",
        ),
        (&imuonly, "the recording holds no barometer sample"),
    ] {
        let est = replayed(rec, "x.est");
        let (out, _) = eval_text(&[s(rec), s(&est)]);
        assert!(
            out.contains(&format!("barometer only is unavailable: {why};")),
            "{out}"
        );
        let fused = out.lines().find(|l| l.starts_with("fused ")).unwrap();
        let rms: f64 = fused.split_whitespace().nth(1).unwrap().parse().unwrap();
        assert!(rms.is_finite() && rms > 0.0, "{out}");
        assert!(!out.contains("x lower"), "{out}");

        let (v, _) = eval_json(&[s(rec), s(&est)]);
        assert_eq!(v["fused"]["rms_m"].as_f64(), Some(rms_of(&v)), "{v}");
        assert!(v["fused"]["n"].as_u64().unwrap() > 10_000, "{v}");
        for k in ["baro_only", "baro_only_centred", "rms_ratio"] {
            assert!(v[k].is_null(), "{k}: {v}");
        }
        assert_eq!(v["baro_only_unavailable"], why, "{v}");
        // the plot too, without the barometer's line
        let png = dir.path().join("nobaro.png");
        run_ok(&["eval", s(rec), s(&est), "--plot", s(&png)]);
        assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
    }
    // with a worn barometer: no reason given
    let est = replayed(&rec, "st.est");
    let (v, _) = eval_json(&[s(&rec), s(&est)]);
    assert!(v["baro_only_unavailable"].is_null(), "{v}");
    assert!(v["rms_ratio"].as_f64().unwrap() > 1.0, "{v}");
}

fn rms_of(v: &serde_json::Value) -> f64 {
    v["fused"]["rms_m"].as_f64().unwrap()
}

/// Estimates of a part of the recording are scored beside a barometer-only
/// baseline of the same part (it was scored over all of the recording, and
/// the two RMS compared), and a note says they cover only part of the truth;
/// `--compare` with a file of another span says so too.
#[test]
fn eval_scores_the_baseline_over_the_span_of_the_estimates() {
    let dir = tempfile::tempdir().unwrap();
    let rec = stairs(dir.path());
    let est = replayed(&rec, "st.est");
    let (full, err) = eval_json(&[s(&rec), s(&est)]);
    assert!(!err.contains("note:"), "{err}");
    let n_full = full["baro_only"]["n"].as_u64().unwrap();
    // the first 25 s (0–24.995 s), and the last 30 s
    let head = estimates_where(&est, "head.est", |t| t < 24.999);
    let tail = estimates_where(&est, "tail.est", |t| t >= 43.0);
    for (part, from, to) in [(&head, 0.0, 25.0), (&tail, 43.0, 73.1)] {
        let (v, err) = eval_json(&[s(&rec), s(part)]);
        let f = |k: &str, x: &str| v[k][x].as_f64().unwrap();
        for b in ["baro_only", "baro_only_centred"] {
            // 25 Hz over the 20 or 25 s scored, not the 68 s of all of it
            let n = v[b]["n"].as_u64().unwrap();
            assert!(n < n_full / 2, "{b}: {n} of {n_full}: {v}");
        }
        assert!((f("fused", "from_s") - (from + 5.0)).abs() < 0.01, "{v}");
        assert!((f("fused", "to_s") - to).abs() < 0.01, "{v}");
        for b in ["baro_only", "baro_only_centred"] {
            assert!(f(b, "from_s") >= f("fused", "from_s"), "{b}: {v}");
            assert!(f(b, "to_s") <= f("fused", "to_s"), "{b}: {v}");
            assert!(f(b, "to_s") > f("fused", "to_s") - 0.1, "{b}: {v}");
        }
        let note = format!(
            "note: the estimates cover {from:.1}–{to:.1} s of the truth's 0.0–73.1 s: scored over {:.1}–{to:.1} s only",
            from + 5.0
        );
        assert!(err.contains(&note), "{err}");
        // the table says so too, under it
        let (out, _) = eval_text(&[s(&rec), s(part)]);
        assert!(out.trim_end().ends_with(&note), "{out}");
    }
    // --compare: the second file's span is not the first's
    let (v, err) = eval_json(&[s(&rec), s(&est), "--compare", s(&head)]);
    assert!(
        err.contains("note: the estimates of head.est cover 0.0–25.0 s of the truth's 0.0–73.1 s"),
        "{err}"
    );
    assert!(
        err.contains("note: head.est is scored over 5.0–25.0 s, the estimates (and barometer only) over 5.0–73.1 s"),
        "{err}"
    );
    assert_eq!(v["baro_only"]["n"].as_u64(), Some(n_full), "{v}");
    assert_eq!(v["notes"].as_array().unwrap().len(), 2, "{v}");
}

/// A fused RMS above the barometer's is "…x higher" (it read "0.1x lower").
#[test]
fn eval_says_higher_when_the_fused_rms_is_higher() {
    let dir = tempfile::tempdir().unwrap();
    let rec = stairs(dir.path());
    let est = replayed(&rec, "st.est");
    // heights off by a 1 m sine: some 0.7 m RMS against the barometer's 0.1 m
    let text = std::fs::read_to_string(&est).unwrap();
    let mut lines = text.lines();
    let mut bad = vec![lines.next().unwrap().to_string()];
    for l in lines {
        let mut f: Vec<String> = l.split(',').map(str::to_string).collect();
        let (t, h): (f64, f64) = (f[0].parse().unwrap(), f[1].parse().unwrap());
        f[1] = (h + t.sin()).to_string();
        bad.push(f.join(","));
    }
    let bad_est = dir.path().join("bad.est");
    std::fs::write(&bad_est, bad.join("\n") + "\n").unwrap();
    let (out, _) = eval_text(&[s(&rec), s(&bad_est)]);
    let (v, _) = eval_json(&[s(&rec), s(&bad_est)]);
    let ratio = v["rms_ratio"].as_f64().unwrap();
    assert!(ratio < 0.5, "{v}");
    assert!(
        out.contains(&format!(
            "fused RMS is {:.1}x higher than barometer only with the causal average, ",
            1.0 / ratio
        )) && out.contains("x higher with the centred one"),
        "{out}"
    );
    assert!(!out.contains("x lower"), "{out}");
    // and lower when it is
    let (out, _) = eval_text(&[s(&rec), s(&est)]);
    assert!(
        out.contains("x lower than barometer only with the causal average, ")
            && out.contains("x lower with the centred one"),
        "{out}"
    );
}
