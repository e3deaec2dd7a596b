//! CPU accounting from /proc: utime + stime of a process (or one thread)
//! over a wall-clock interval, as a percentage of one core.

use std::time::Instant;

/// utime + stime in clock ticks, from the text of /proc/<pid>/stat.
///
/// The command name (field 2) may hold spaces and parentheses, so fields
/// are counted from the last ')'. utime and stime are fields 14 and 15.
pub fn parse_stat_ticks(stat: &str) -> Option<u64> {
    let rest = &stat[stat.rfind(')')? + 1..];
    // rest starts at field 3 (state): utime is the 12th field after it
    let mut it = rest.split_ascii_whitespace().skip(11);
    let utime: u64 = it.next()?.parse().ok()?;
    let stime: u64 = it.next()?.parse().ok()?;
    Some(utime + stime)
}

/// Percentage of one core: `ticks` of CPU over `wall_s` seconds.
pub fn cpu_percent(ticks: u64, clk_tck: u64, wall_s: f64) -> f64 {
    if wall_s <= 0.0 || clk_tck == 0 {
        return f64::NAN;
    }
    ticks as f64 / clk_tck as f64 / wall_s * 100.0
}

pub fn clk_tck() -> u64 {
    // SAFETY: sysconf has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as u64
    } else {
        100
    }
}

/// What to account: a process, or one thread of this process.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    Process(u32),
    Thread(i32),
}

impl Target {
    fn path(&self) -> String {
        match self {
            Target::Process(pid) => format!("/proc/{pid}/stat"),
            Target::Thread(tid) => format!("/proc/self/task/{tid}/stat"),
        }
    }

    pub fn ticks(&self) -> Option<u64> {
        parse_stat_ticks(&std::fs::read_to_string(self.path()).ok()?)
    }
}

/// Accumulates CPU ticks and wall time of named targets over one or more
/// measurement windows (one per round).
#[derive(Debug, Default, Clone)]
pub struct CpuAccount {
    /// (name, ticks used in all windows)
    pub per_target: Vec<(String, u64)>,
    pub wall_s: f64,
}

/// One open measurement window.
pub struct CpuWindow {
    start: Instant,
    targets: Vec<(String, Target, Option<u64>)>,
}

impl CpuWindow {
    pub fn open(targets: Vec<(String, Target)>) -> Self {
        let targets = targets
            .into_iter()
            .map(|(n, t)| {
                let s = t.ticks();
                (n, t, s)
            })
            .collect();
        Self {
            start: Instant::now(),
            targets,
        }
    }

    /// Closes the window into `acc` (a target that vanished counts what it had).
    pub fn close(self, acc: &mut CpuAccount) {
        acc.wall_s += self.start.elapsed().as_secs_f64();
        for (name, t, start) in self.targets {
            let used = match (start, t.ticks()) {
                (Some(a), Some(b)) => b.saturating_sub(a),
                _ => 0,
            };
            match acc.per_target.iter_mut().find(|(n, _)| *n == name) {
                Some(e) => e.1 += used,
                None => acc.per_target.push((name, used)),
            }
        }
    }
}

impl CpuAccount {
    /// (name, % of one core) per target.
    pub fn percents(&self) -> Vec<(String, f64)> {
        let tck = clk_tck();
        self.per_target
            .iter()
            .map(|(n, t)| (n.clone(), cpu_percent(*t, tck, self.wall_s)))
            .collect()
    }

    pub fn total_percent(&self) -> f64 {
        let ticks = self.per_target.iter().map(|(_, t)| t).sum();
        cpu_percent(ticks, clk_tck(), self.wall_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_utime_and_stime_even_with_a_strange_comm() {
        // pid (comm) state ppid pgrp session tty tpgid flags minflt cminflt majflt cmajflt utime stime …
        let stat = "1234 (alti fuse) (x)) S 1 1234 1234 0 -1 4194560 100 0 0 0 37 5 0 0 20 0 1 0";
        assert_eq!(parse_stat_ticks(stat), Some(42));
    }

    #[test]
    fn malformed_stat_is_none_not_a_panic() {
        assert_eq!(parse_stat_ticks(""), None);
        assert_eq!(parse_stat_ticks("1 (x) S 1 2"), None);
        assert_eq!(parse_stat_ticks("1 (x) S 1 1 1 0 -1 0 0 0 0 0 ab 5"), None);
    }

    #[test]
    fn percent_of_one_core() {
        // 50 ticks of 100 Hz = 0.5 s of CPU in 10 s = 5 %
        assert!((cpu_percent(50, 100, 10.0) - 5.0).abs() < 1e-12);
        assert!(cpu_percent(1, 100, 0.0).is_nan());
    }

    #[test]
    fn a_busy_thread_reads_near_a_full_core_and_windows_accumulate() {
        let tid = crate::latency::work::gettid();
        let mut acc = CpuAccount::default();
        for _ in 0..2 {
            let w = CpuWindow::open(vec![("me".into(), Target::Thread(tid))]);
            let t = Instant::now();
            let mut x = 0u64;
            while t.elapsed().as_millis() < 300 {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
            }
            std::hint::black_box(x);
            w.close(&mut acc);
        }
        assert_eq!(acc.per_target.len(), 1);
        assert!(acc.wall_s >= 0.6);
        // a spinning thread: well above zero even on a shared 2-core machine
        let pct = acc.total_percent();
        assert!(pct > 10.0 && pct <= 120.0, "{pct}");
    }
}
