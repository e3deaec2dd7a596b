//! One daemon per namespace. Two daemons with the same `[ipc]` prefixes
//! would both publish into the same services: each stage's input would mix
//! two streams (timestamps going back and forth, drops by the hundred
//! thousand), and neither would say so. The daemon therefore holds an
//! exclusive `flock` on a file named after its namespace for as long as it
//! runs; the kernel drops the lock when the process ends, however it ends,
//! so a daemon killed with SIGKILL never blocks the next one.
//!
//! The file also says what the running daemon replays (its absolute path),
//! so `altifuse record` can refuse to write over it.

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

use altifuse_pipeline::config::IpcConfig;
use anyhow::Context;

/// The lock file of a namespace (in the temporary folder):
/// `altifuse-daemon-<iceoryx2_prefix>+<prefix>.lock`, each prefix with every
/// byte but a letter, digit, `.`, `_` or `-` percent-encoded. Run together
/// the two names were ambiguous (`xb_x` + `b` and `xb_` + `xb` shared a
/// lock, and one daemon refused the other); the `+` cannot occur in an
/// encoded prefix, and a `/` in `ipc.prefix` does not make a path.
pub fn lock_path(ipc: &IpcConfig) -> PathBuf {
    std::env::temp_dir().join(format!(
        "altifuse-daemon-{}+{}.lock",
        encode(&ipc.iceoryx2_prefix),
        encode(&ipc.prefix)
    ))
}

/// `s` with every byte outside `[A-Za-z0-9._-]` as `%XX`.
fn encode(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for b in s.bytes() {
        if b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-') {
            out.push(b as char);
        } else {
            out += &format!("%{b:02X}");
        }
    }
    out
}

/// Held while the daemon runs; the lock goes with the process.
pub struct DaemonLock {
    /// Holds the lock: closing it would release it.
    _file: File,
    path: PathBuf,
}

impl Drop for DaemonLock {
    fn drop(&mut self) {
        // removed while still locked: a process that opened it meanwhile
        // finds, once it has the lock, that the name is no longer its file,
        // and starts again (see `lock`)
        let _ = std::fs::remove_file(&self.path);
    }
}

/// What the running daemon of a namespace wrote into its lock file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Running {
    pub pid: Option<u32>,
    /// The recording it replays, absolute.
    pub replay: Option<PathBuf>,
}

fn parse(text: &str) -> Running {
    let mut r = Running::default();
    for line in text.lines() {
        if let Some(p) = line.strip_prefix("pid=") {
            r.pid = p.trim().parse().ok();
        } else if let Some(p) = line.strip_prefix("replay=") {
            r.replay = Some(PathBuf::from(p));
        }
    }
    r
}

fn try_lock(f: &File, kind: libc::c_int) -> bool {
    // SAFETY: flock on a descriptor this process owns.
    unsafe { libc::flock(f.as_raw_fd(), kind | libc::LOCK_NB) == 0 }
}

/// Is `file` still the file named `path` (not removed or replaced since it
/// was opened)?
fn still_named(file: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

/// Takes the namespace's lock, or says which daemon holds it.
pub fn lock(ipc: &IpcConfig, replay: Option<&Path>) -> anyhow::Result<DaemonLock> {
    let path = lock_path(ipc);
    let mut file = loop {
        let opened = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path);
        let mut file = match opened {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => {
                // another user's daemon made it: running, or stopped hard
                let who = running(ipc).and_then(|r| r.pid);
                anyhow::bail!(
                    "the daemon's lock file {} belongs to another user{}: run as that user, or give this daemon its own [ipc] prefix and iceoryx2_prefix",
                    path.display(),
                    who.map_or_else(
                        || " (no daemon holds it now; it may be removed)".to_string(),
                        |p| format!(", whose daemon (pid {p}) is running")
                    )
                );
            }
            Err(e) => {
                return Err(e).with_context(|| {
                    format!("cannot open the daemon's lock file {}", path.display())
                })
            }
        };
        if !try_lock(&file, libc::LOCK_EX) {
            let mut text = String::new();
            let _ = file.read_to_string(&mut text);
            let pid = parse(&text).pid;
            anyhow::bail!(
                "a daemon is already running with ipc.prefix = {:?} and ipc.iceoryx2_prefix = {:?} ({}; lock {}): \
                 two would mix their samples in the same services. Stop it (`kill {}`), or give this one its own [ipc] prefix and iceoryx2_prefix",
                ipc.prefix,
                ipc.iceoryx2_prefix,
                pid.map_or_else(|| "a process".to_string(), |p| format!("pid {p}")),
                path.display(),
                pid.map_or_else(|| "PID".to_string(), |p| p.to_string()),
            );
        }
        if still_named(&file, &path) {
            break file;
        }
        // the daemon that held it stopped and removed it meanwhile
    };
    let mut text = format!("pid={}\n", std::process::id());
    if let Some(r) = replay {
        let abs = std::fs::canonicalize(r).unwrap_or_else(|_| r.to_path_buf());
        text += &format!("replay={}\n", abs.display());
    }
    file.set_len(0)
        .and_then(|()| file.rewind())
        .and_then(|()| file.write_all(text.as_bytes()))
        .and_then(|()| file.flush())
        .with_context(|| format!("cannot write the daemon's lock file {}", path.display()))?;
    Ok(DaemonLock { _file: file, path })
}

/// The running daemon of a namespace, if there is one.
pub fn running(ipc: &IpcConfig) -> Option<Running> {
    let mut file = File::open(lock_path(ipc)).ok()?;
    if try_lock(&file, libc::LOCK_SH) {
        // nobody holds it: no daemon (the content is a stopped one's)
        // SAFETY: unlocking our own descriptor.
        unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_UN) };
        return None;
    }
    let mut text = String::new();
    file.read_to_string(&mut text).ok()?;
    Some(parse(&text))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ipc(tag: &str) -> IpcConfig {
        IpcConfig {
            prefix: format!("locktest{}{tag}", std::process::id()),
            ..IpcConfig::default()
        }
    }

    #[test]
    fn a_second_lock_of_a_namespace_is_refused_and_names_the_first() {
        let ipc = ipc("a");
        assert_eq!(running(&ipc), None);
        let rec = std::env::temp_dir();
        let first = lock(&ipc, Some(&rec)).unwrap();
        let r = running(&ipc).expect("running");
        assert_eq!(r.pid, Some(std::process::id()));
        assert_eq!(r.replay, Some(std::fs::canonicalize(&rec).unwrap()));
        let e = lock(&ipc, None)
            .err()
            .expect("second lock refused")
            .to_string();
        assert!(
            e.contains("already running") && e.contains(&format!("pid {}", std::process::id())),
            "{e}"
        );
        // another namespace is free
        let other = lock(&self::ipc("b"), None).unwrap();
        drop(first);
        assert_eq!(running(&ipc), None);
        assert!(!lock_path(&ipc).exists(), "removed at the end");
        let again = lock(&ipc, None).unwrap();
        drop((again, other));
        // one left by a daemon killed hard (not locked) is taken over
        std::fs::write(lock_path(&ipc), "pid=1\n").unwrap();
        assert_eq!(running(&ipc), None);
        drop(lock(&ipc, None).unwrap());
    }

    #[test]
    fn namespaces_whose_prefixes_run_together_alike_have_their_own_locks() {
        let id = std::process::id();
        let ns = |iox: &str, prefix: &str| IpcConfig {
            prefix: format!("{prefix}{id}"),
            iceoryx2_prefix: iox.to_string(),
            ..IpcConfig::default()
        };
        // "xb_" + "xb…" and "xb_x" + "b…" used to be one lock file
        let (a, b) = (ns("lkxb_", "xb"), ns("lkxb_x", "b"));
        assert_ne!(lock_path(&a), lock_path(&b));
        let first = lock(&a, None).unwrap();
        let second = lock(&b, None).expect("another namespace is free");
        drop((first, second));
        // a '/' in ipc.prefix is a character of the name, not a folder
        let c = ns("lk", "a/b");
        assert_eq!(lock_path(&c).parent(), Some(std::env::temp_dir().as_path()));
        drop(lock(&c, None).unwrap());
        // encoding keeps the characters that cannot collide, and '+' is not one of them
        assert_eq!(encode("aft_x-1.2"), "aft_x-1.2");
        assert_eq!(encode("a+b%/ ü"), "a%2Bb%25%2F%20%C3%BC");
    }

    #[test]
    fn parses_what_it_writes() {
        assert_eq!(
            parse("pid=12\nreplay=/a b/c.csv\n"),
            Running {
                pid: Some(12),
                replay: Some(PathBuf::from("/a b/c.csv"))
            }
        );
        assert_eq!(parse(""), Running::default());
    }
}
