//! `altifuse eval` on what a user may give it: estimates worse than the
//! barometer alone.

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
