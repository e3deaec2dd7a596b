//! What a process killed while it was creating its node, a service or a
//! port leaves in the iceoryx2 root folder, and its removal once the caller
//! knows the process is dead (the daemon has reaped its stage).
//!
//! iceoryx2 0.10.0 cleans a dead node only when it can see it and its every
//! file is finished. A `kill -9` at the wrong moment of a process's first
//! ~30 ms leaves one of these for good (measured: 5–30 ms after the start of
//! a stage, most kills leave one):
//!
//! * the node's details but no monitor token yet: `Node::list` lists
//!   monitor tokens, so the node is invisible;
//! * a monitor token still being created (its context file keeps its
//!   initial permissions): `NodeState` maps it to "does not exist";
//! * a service or port tag still being created (a 0600 file; finished tags
//!   are 0400): `Node::list` reports the node dead, its cleanup skips the
//!   unfinished tag, removes the details, then fails on the node's folder,
//!   which is not empty; from then on the node is dead without details, and
//!   a cleanup without details looks in iceoryx2's default namespace, not
//!   this one, and fails every time.
//!
//! Any of these keeps the namespace's node counter in /dev/shm after the
//! daemon stops (it is removed only when no node is left), and a dead node
//! in every `Node::list`. An unfinished tag has nothing behind it yet (the
//! tag is made before the service registration or the port's resources), a
//! node without a finished token has no service yet, so removing these
//! files is all there is to do; a finished dead node is iceoryx2's to clean,
//! with this namespace's configuration when its details are gone.
//!
//! Nothing here touches a node unless the caller vouches that the process
//! that created it is dead: [`remove_nodes_of_dead_process`] takes the pid
//! and the time span the process lived, and only nodes whose id (which holds
//! the creating process's pid and creation time) falls in it are touched.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

use iceoryx2::node::{DeadNodeView, NodeDetails, NodeState, NodeView};
use iceoryx2::prelude::*;

use super::{iceoryx2_config, service, TransportError};
use crate::config::IpcConfig;

/// Mode of a static storage file (service/port tag, node details) that is
/// still being written (iceoryx2-cal 0.10.0 `static_storage::file`).
const STORAGE_UNFINISHED_MODE: u32 = 0o600;
/// Mode of a monitor token's context file while the token is being created
/// (iceoryx2-bb-posix 0.10.0 `process_state`, `INIT_PERMISSION`).
const TOKEN_UNFINISHED_MODE: u32 = 0o200;
/// The monitor token's two companions (iceoryx2-bb-posix 0.10.0).
const OWNER_LOCK_SUFFIX: &str = "_owner_lock";
const CONTEXT_SUFFIX: &str = "_context";

/// The creating process (host pid) and creation time (CLOCK_MONOTONIC, ns)
/// a node id holds: iceoryx2 0.10.0 makes a node id from a
/// `UniqueSystemId { seconds: u32, nanoseconds: u32, pid: u32, counter: u32 }`
/// (`repr(C)`, read as a little-endian u128).
pub fn node_id_origin(id: u128) -> (u32, u64) {
    let seconds = id as u32;
    let nanoseconds = (id >> 32) as u32;
    let pid = (id >> 64) as u32;
    (pid, seconds as u64 * 1_000_000_000 + nanoseconds as u64)
}

/// The pid iceoryx2 puts into the node ids of process `pid`: its pid on the
/// host (the first `NSpid` in /proc, as iceoryx2 reads it) — differs from
/// `pid` inside a container. Read while the process (or its zombie) exists.
pub fn node_pid_of(pid: u32) -> u32 {
    let Ok(status) = std::fs::read_to_string(format!("/proc/{pid}/status")) else {
        return pid;
    };
    status
        .lines()
        .find_map(|l| l.strip_prefix("NSpid:"))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|p| p.parse().ok())
        .unwrap_or(pid)
}

/// What one pass of [`remove_nodes_of_dead_process`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Leftovers {
    /// Nodes of the process removed by this pass.
    pub removed: usize,
    /// Nodes of the process still there (another cleaner is at work, or a
    /// state this does not know: try again later).
    pub remaining: usize,
}

/// A node's files in the nodes folder.
#[derive(Debug, Default)]
struct NodeFiles {
    /// The node's own folder (details, service and port tags).
    folder: Option<PathBuf>,
    /// The monitor token: state file, owner lock, context.
    state: Option<PathBuf>,
    owner_lock: Option<PathBuf>,
    context: Option<PathBuf>,
}

fn mode(p: &Path) -> Option<u32> {
    std::fs::symlink_metadata(p)
        .ok()
        .map(|m| m.permissions().mode() & 0o7777)
}

struct Layout {
    nodes: PathBuf,
    prefix: String,
    monitor_suffix: String,
    tag_suffixes: [String; 2],
    details_suffix: String,
}

impl Layout {
    fn new(cfg: &iceoryx2::config::Config) -> Self {
        let n = &cfg.global.node;
        Self {
            nodes: PathBuf::from(cfg.global.root_path().to_string()).join(n.directory.to_string()),
            prefix: cfg.global.prefix.to_string(),
            monitor_suffix: n.monitor_suffix.to_string(),
            tag_suffixes: [
                n.service_tag_suffix.to_string(),
                n.port_tag_suffix.to_string(),
            ],
            details_suffix: n.static_config_suffix.to_string(),
        }
    }

    /// The nodes in the folder whose id passes `keep`.
    fn scan(&self, keep: impl Fn(u128) -> bool) -> std::collections::BTreeMap<u128, NodeFiles> {
        let mut out = std::collections::BTreeMap::<u128, NodeFiles>::new();
        let Ok(dir) = std::fs::read_dir(&self.nodes) else {
            return out;
        };
        for e in dir.flatten() {
            let name = e.file_name();
            let Some(name) = name.to_str() else { continue };
            let path = e.path();
            if path.is_dir() {
                if let Ok(id) = name.parse::<u128>() {
                    if keep(id) {
                        out.entry(id).or_default().folder = Some(path);
                    }
                }
                continue;
            }
            let Some(rest) = name.strip_prefix(&self.prefix) else {
                continue;
            };
            let Some(at) = rest.find(&self.monitor_suffix) else {
                continue;
            };
            let Ok(id) = rest[..at].parse::<u128>() else {
                continue;
            };
            if !keep(id) {
                continue;
            }
            let f = out.entry(id).or_default();
            match &rest[at + self.monitor_suffix.len()..] {
                "" => f.state = Some(path),
                OWNER_LOCK_SUFFIX => f.owner_lock = Some(path),
                CONTEXT_SUFFIX => f.context = Some(path),
                _ => {}
            }
        }
        out
    }

    fn is_tag(&self, name: &str) -> bool {
        name.starts_with(&self.prefix) && self.tag_suffixes.iter().any(|s| name.ends_with(s))
    }

    fn is_details(&self, name: &str) -> bool {
        name.starts_with(&self.prefix) && name.ends_with(&self.details_suffix)
    }
}

/// Removes the unfinished tags in a node's folder (nothing stands behind
/// them, and iceoryx2 does not see them); returns how many.
fn remove_unfinished_tags(layout: &Layout, folder: &Path) -> usize {
    let mut n = 0;
    for e in std::fs::read_dir(folder).into_iter().flatten().flatten() {
        let name = e.file_name();
        let Some(name) = name.to_str() else { continue };
        if layout.is_tag(name)
            && mode(&e.path()) == Some(STORAGE_UNFINISHED_MODE)
            && std::fs::remove_file(e.path()).is_ok()
        {
            n += 1;
        }
    }
    n
}

/// Removes a node that never got a finished monitor token: its folder,
/// when it holds nothing but its details (no service can have been opened
/// through a node that did not exist yet), then the token's files. False
/// (nothing removed) when the folder holds anything else.
fn remove_unborn(layout: &Layout, f: &NodeFiles) -> bool {
    if let Some(folder) = &f.folder {
        let mut files = Vec::new();
        for e in std::fs::read_dir(folder).into_iter().flatten().flatten() {
            let name = e.file_name();
            match name.to_str() {
                Some(n) if layout.is_details(n) => files.push(e.path()),
                _ => return false,
            }
        }
        for p in files {
            let _ = std::fs::remove_file(p);
        }
        if std::fs::remove_dir(folder).is_err() {
            return false;
        }
    }
    // iceoryx2's own order: state, owner lock, context
    for p in [&f.state, &f.owner_lock, &f.context].into_iter().flatten() {
        let _ = std::fs::remove_file(p);
    }
    true
}

/// Lets iceoryx2 clean every dead node `keep` selects, with this
/// namespace's configuration when the node's details are gone.
fn clean_dead_nodes(
    cfg: &iceoryx2::config::Config,
    keep: &impl Fn(u128) -> bool,
) -> Result<usize, TransportError> {
    let mut dead = Vec::new();
    Node::<service::Service>::list(cfg, |n| {
        if let NodeState::Dead(v) = n {
            if keep(v.id().value()) {
                dead.push(v);
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::new("list nodes", e))?;
    let mut cleaned = 0;
    for v in dead {
        // iceoryx2 0.10.0 cleans a node without details in its default
        // namespace (`Config::global_config()`); give it this one's
        let details = v
            .details()
            .clone()
            .unwrap_or_else(|| NodeDetails::__internal_new(&None, cfg));
        if DeadNodeView::<service::Service>::__internal_try_remove_stale_resources(*v.id(), details)
            .is_ok()
        {
            cleaned += 1;
        }
    }
    Ok(cleaned)
}

/// Removes what the nodes of a process left in `ipc`'s namespace. The
/// caller vouches that the process is dead: `node_pid` is its pid as node
/// ids hold it ([`node_pid_of`]), and only nodes created within
/// `alive_ns` (CLOCK_MONOTONIC, from before its start to after its death)
/// are touched, so a later process with the same pid is safe. Call again
/// while [`Leftovers::remaining`] is not 0.
pub fn remove_nodes_of_dead_process(
    ipc: &IpcConfig,
    node_pid: u32,
    alive_ns: std::ops::RangeInclusive<u64>,
) -> Result<Leftovers, TransportError> {
    let cfg = iceoryx2_config(ipc)?;
    let layout = Layout::new(&cfg);
    let keep = |id: u128| {
        let (pid, at) = node_id_origin(id);
        pid == node_pid && alive_ns.contains(&at)
    };
    let before = layout.scan(keep).len();
    if before == 0 {
        return Ok(Leftovers::default());
    }
    // what iceoryx2 can clean by itself
    clean_dead_nodes(&cfg, &keep)?;
    let mut retry = false;
    for f in layout.scan(keep).values() {
        let token_unfinished = match &f.context {
            None => true,
            Some(c) => mode(c) == Some(TOKEN_UNFINISHED_MODE),
        };
        let token_complete = f.state.is_some() && f.owner_lock.is_some() && f.context.is_some();
        if token_unfinished {
            // killed before its node existed
            remove_unborn(&layout, f);
        } else if let Some(folder) = &f.folder {
            // killed while making a tag: without it iceoryx2 can finish
            retry |= remove_unfinished_tags(&layout, folder) > 0 || token_complete;
        } else if f.state.is_none() {
            // a cleaner killed while removing the token, the last step
            remove_unborn(&layout, f);
        }
    }
    if retry {
        clean_dead_nodes(&cfg, &keep)?;
    }
    let remaining = layout.scan(keep).len();
    Ok(Leftovers {
        removed: before.saturating_sub(remaining),
        remaining,
    })
}

/// Whether `pid` is no process at all (a zombie, a live process or another
/// process that now holds the pid is one). Only meaningful outside a pid
/// namespace of our own (see [`host_pids_are_ours`]).
fn is_gone(pid: u32) -> bool {
    let Ok(p) = libc::pid_t::try_from(pid) else {
        return false;
    };
    // SAFETY: signal 0 only asks whether the process exists.
    p > 0
        && unsafe { libc::kill(p, 0) } != 0
        && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH)
}

/// Whether the host pids iceoryx2 puts into its ids are this process's
/// pids (not so inside a container's pid namespace).
fn host_pids_are_ours() -> bool {
    let me = std::process::id();
    node_pid_of(me) == me
}

type Event = <service::Service as iceoryx2::service::Service>::Event;

/// iceoryx2's configuration of the listeners' event resources (its
/// `config_scheme::event_config`, 0.10.0): a trigger (a Unix datagram socket
/// in the root folder) and a management segment in /dev/shm, both named by
/// the listener's id.
fn event_config(
    cfg: &iceoryx2::config::Config,
) -> <Event as iceoryx2_cal::named_concept::NamedConceptMgmt>::Configuration {
    use iceoryx2_cal::named_concept::{NamedConceptConfiguration, NamedConceptMgmt};
    <<Event as NamedConceptMgmt>::Configuration>::default()
        .prefix(&cfg.global.prefix)
        .suffix(&cfg.global.service.event_connection_suffix)
        .path_hint(cfg.global.root_path())
}

/// Removes the event resources of listeners whose creating process no
/// longer exists (a listener id holds its creator's pid as a node id does):
/// a process killed while it created a listener, before the listener was
/// registered with its service, leaves them (its port tag is cleaned, its
/// event is not: iceoryx2 0.10.0 removes a listener's event only when the
/// service lists the listener). Returns how many. Does nothing in a pid
/// namespace other than the host's.
pub fn remove_events_of_gone_processes(ipc: &IpcConfig) -> Result<usize, TransportError> {
    use iceoryx2_cal::named_concept::NamedConceptMgmt;
    if !host_pids_are_ours() {
        return Ok(0);
    }
    let cfg = iceoryx2_config(ipc)?;
    let ecfg = event_config(&cfg);
    let names = Event::list_cfg(&ecfg).map_err(|e| TransportError::new("list events", e))?;
    let mut removed = 0;
    for name in names {
        let Ok(id) = name.to_string().parse::<u128>() else {
            continue;
        };
        if is_gone(node_id_origin(id).0) {
            // SAFETY: the listener's process is gone, so is the listener
            // (Err when one of its two halves was gone already)
            let _ = unsafe { Event::remove_cfg(&name, &ecfg) };
            if Event::does_exist_cfg(&name, &ecfg) == Ok(false) {
                removed += 1;
            }
        }
    }
    Ok(removed)
}

/// [`remove_nodes_of_dead_process`] for every process that created a node
/// in `ipc`'s namespace and no longer exists (a consumer killed early, a
/// stage of a daemon killed hard): the daemon calls it when it starts and
/// when it stops. A pid that exists (a live process, a zombie, or another
/// process now holding that pid) is left alone. Does nothing in a pid
/// namespace other than the host's (node ids hold host pids, which cannot
/// be looked up from inside).
pub fn remove_nodes_of_gone_processes(ipc: &IpcConfig) -> Result<Leftovers, TransportError> {
    if !host_pids_are_ours() {
        return Ok(Leftovers::default());
    }
    let cfg = iceoryx2_config(ipc)?;
    let pids: std::collections::BTreeSet<u32> = Layout::new(&cfg)
        .scan(|_| true)
        .keys()
        .map(|id| node_id_origin(*id).0)
        .collect();
    let mut sum = Leftovers::default();
    let now = crate::wire::monotonic_ns();
    for pid in pids {
        if is_gone(pid) {
            let l = remove_nodes_of_dead_process(ipc, pid, 0..=now)?;
            sum.removed += l.removed;
            sum.remaining += l.remaining;
        }
    }
    Ok(sum)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ipc(dir: &Path, tag: &str) -> IpcConfig {
        IpcConfig {
            prefix: format!("lt{tag}{}", std::process::id()),
            iceoryx2_prefix: format!("lt{tag}{}_", std::process::id()),
            iceoryx2_root: dir.join("iox2").to_string_lossy().into_owned(),
            ..IpcConfig::default()
        }
    }

    #[test]
    fn a_node_id_holds_its_creator_and_creation_time() {
        let dir = tempfile::tempdir().unwrap();
        let ipc = ipc(dir.path(), "id");
        let before = crate::wire::monotonic_ns();
        let t = super::super::Transport::new("leftovers.test", &ipc).unwrap();
        let after = crate::wire::monotonic_ns();
        let id = *t.node().id();
        let (pid, at) = node_id_origin(id.value());
        assert_eq!(pid, id.pid::<service::Service>().unwrap().value() as u32);
        assert_eq!(pid, node_pid_of(std::process::id()));
        assert!((before..=after).contains(&at), "{before} {at} {after}");
        // a live node of this process is never touched: it was not created
        // in the span given, and with the span it is alive (iceoryx2 keeps it)
        let r = remove_nodes_of_dead_process(&ipc, pid, 0..=before - 1).unwrap();
        assert_eq!(r, Leftovers::default());
        let r = remove_nodes_of_dead_process(&ipc, pid, before..=after).unwrap();
        assert_eq!(r.remaining, 1);
        let layout = Layout::new(&super::super::iceoryx2_config(&ipc).unwrap());
        let f = layout.scan(|i| i == id.value());
        let f = &f[&id.value()];
        assert!(f.folder.is_some() && f.state.is_some() && f.owner_lock.is_some());
        assert!(f.context.is_some());
        drop(t);
        assert!(layout.scan(|_| true).is_empty());
    }

    #[test]
    fn a_listener_event_is_named_by_an_id_holding_its_creator() {
        use iceoryx2_cal::named_concept::NamedConceptMgmt;
        let dir = tempfile::tempdir().unwrap();
        let ipc = ipc(dir.path(), "event");
        let t = super::super::Transport::new("leftovers.test", &ipc).unwrap();
        let inlet = t.subscriber(&super::super::ESTIMATE).unwrap();
        let cfg = super::super::iceoryx2_config(&ipc).unwrap();
        let names = Event::list_cfg(&event_config(&cfg)).unwrap();
        // the consumer slot's listener and the data service's
        assert_eq!(names.len(), 2, "{names:?}");
        for n in &names {
            let id: u128 = n.to_string().parse().unwrap();
            assert_eq!(node_id_origin(id).0, node_pid_of(std::process::id()));
        }
        // ours is alive: left alone
        assert_eq!(remove_events_of_gone_processes(&ipc).unwrap(), 0);
        assert_eq!(Event::list_cfg(&event_config(&cfg)).unwrap().len(), 2);
        drop(inlet);
        drop(t);
    }

    #[test]
    fn an_unborn_node_is_removed_only_with_nothing_but_its_details() {
        let dir = tempfile::tempdir().unwrap();
        let ipc = ipc(dir.path(), "unborn");
        let cfg = super::super::iceoryx2_config(&ipc).unwrap();
        let layout = Layout::new(&cfg);
        // ids of a dead pid 4000000 (above any pid_max), created at 5 s
        let id = |counter: u128| 5u128 | (4_000_000u128 << 64) | (counter << 96);
        let mk = |id: u128, extra: &str| {
            let folder = layout.nodes.join(id.to_string());
            std::fs::create_dir_all(&folder).unwrap();
            std::fs::write(folder.join(format!("{}node.details", layout.prefix)), "x").unwrap();
            if !extra.is_empty() {
                std::fs::write(folder.join(extra), "").unwrap();
            }
        };
        mk(id(1), "");
        mk(id(2), "somebody-else's");
        let r = remove_nodes_of_dead_process(&ipc, 4_000_000, 0..=10_000_000_000).unwrap();
        assert_eq!(
            r,
            Leftovers {
                removed: 1,
                remaining: 1
            }
        );
        assert!(!layout.nodes.join(id(1).to_string()).exists());
        assert!(layout.nodes.join(id(2).to_string()).exists());
        // another pid, or a node created after the span: not touched
        mk(id(3), "");
        let r = remove_nodes_of_dead_process(&ipc, 4_000_001, 0..=10_000_000_000).unwrap();
        assert_eq!(r, Leftovers::default());
        let r = remove_nodes_of_dead_process(&ipc, 4_000_000, 0..=4_000_000_000).unwrap();
        assert_eq!(r, Leftovers::default());
        assert!(layout.nodes.join(id(3).to_string()).exists());
    }
}
