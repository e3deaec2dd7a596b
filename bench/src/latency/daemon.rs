//! The real pipeline: `altifuse daemon` started with a private namespace
//! and the variant's placement, measured as one more consumer of its
//! fused-estimate service; and `--attach` to a daemon already running.

#![allow(dead_code)] // until the daemon (branch ipc) is merged

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};

use super::cpu::{CpuAccount, Target};
use super::measure::Slice;
use super::stats::Recorder;
use super::{Args, Spec};

/// The `altifuse` binary: the one given, or the one built next to this bench.
pub fn locate_altifuse(given: Option<&Path>) -> Option<PathBuf> {
    if let Some(p) = given {
        return Some(p.to_path_buf());
    }
    let exe = std::env::current_exe().ok()?;
    let dir = exe.parent()?;
    // target/<profile>/altifuse-bench, or target/<profile>/deps/… under tests
    [dir.join("altifuse"), dir.parent()?.join("altifuse")]
        .into_iter()
        .find(|p| p.is_file())
}

/// The stage an `altifuse stage <name>` command line runs (NUL-separated argv).
pub fn stage_of_cmdline(cmdline: &[u8]) -> Option<&'static str> {
    let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
    let exe = std::str::from_utf8(args.first()?).ok()?;
    if exe.rsplit('/').next() != Some("altifuse") {
        return None;
    }
    let i = args.iter().position(|a| *a == b"stage")?;
    let name = args.get(i + 1)?;
    ["acquire", "project", "barocorr", "fuse"]
        .into_iter()
        .find(|s| s.as_bytes() == *name)
}

/// The `altifuse stage …` processes (of parent `ppid`, or any): (stage, pid).
pub fn stage_processes(ppid: Option<u32>) -> Vec<(String, Target)> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in dir.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        if let Some(want) = ppid {
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
            if parent_of_stat(&stat) != Some(want) {
                continue;
            }
        }
        let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        if let Some(s) = stage_of_cmdline(&cmd) {
            out.push((s.to_string(), Target::Process(pid)));
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// Field 4 (ppid) of /proc/<pid>/stat.
pub fn parent_of_stat(stat: &str) -> Option<u32> {
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_ascii_whitespace().nth(1)?.parse().ok()
}

pub fn daemon_slice(
    _bin: &Path,
    _spec: &Spec,
    _rate_hz: f64,
    _slice: Slice,
    _rec: &mut Recorder,
    _cpu: &mut CpuAccount,
) -> Result<Vec<String>> {
    bail!("the daemon is not merged yet")
}

pub fn attach(_args: &Args) -> Result<()> {
    bail!("the daemon is not merged yet")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recognises_stage_command_lines() {
        assert_eq!(
            stage_of_cmdline(b"/x/target/release/altifuse\0stage\0fuse\0--config\0c.toml\0"),
            Some("fuse")
        );
        assert_eq!(
            stage_of_cmdline(b"altifuse\0stage\0acquire\0"),
            Some("acquire")
        );
        assert_eq!(stage_of_cmdline(b"altifuse\0daemon\0"), None);
        assert_eq!(stage_of_cmdline(b"altifuse-bench\0stage\0fuse\0"), None);
        assert_eq!(stage_of_cmdline(b"altifuse\0stage\0"), None);
        assert_eq!(stage_of_cmdline(b""), None);
    }

    #[test]
    fn parent_pid_from_stat() {
        assert_eq!(parent_of_stat("42 (a b) S 7 42 42 0"), Some(7));
        assert_eq!(parent_of_stat("garbage"), None);
    }
}
