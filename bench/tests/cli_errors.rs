//! The bench's errors read like the CLI's: one line naming the problem and
//! its causes, exit status 1, no backtrace dump even with RUST_BACKTRACE set.

use std::process::Command;

#[test]
fn a_bad_argument_is_one_clear_line() {
    let out = Command::new(env!("CARGO_BIN_EXE_altifuse-bench"))
        .args(["accuracy", "--only", "budget", "--scenarios", "nope"])
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("running altifuse-bench");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        err.trim_end(),
        "altifuse-bench: error: unknown scenario \"nope\"",
        "{err}"
    );
    assert!(out.stdout.is_empty());
}

#[test]
fn a_missing_config_names_the_file() {
    let out = Command::new(env!("CARGO_BIN_EXE_altifuse-bench"))
        .args([
            "accuracy",
            "--only",
            "budget",
            "--config",
            "/nonexistent/altifuse.toml",
        ])
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("running altifuse-bench");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.starts_with("altifuse-bench: error: "), "{err}");
    assert!(err.contains("/nonexistent/altifuse.toml"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
}
