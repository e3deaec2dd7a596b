//! The figures of every variant, the choice of the best configuration, the
//! JSON document (`--json FILE`) and the terminal table.

use serde::Serialize;
use std::collections::BTreeMap;

use super::stats::{Percentiles, Recorder};

/// What a variant's chain is made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// The real pipeline: `altifuse daemon` and its four stage processes.
    Daemon,
    /// A daemon that was already running (`--attach`).
    Attached,
    /// The four stages as processes over iceoryx2, built by the bench.
    IoxChain,
    /// One raw iceoryx2 hop, same payload and wait: the floor.
    IoxHop,
    /// The four stages as processes over Unix sockets, blocking reads.
    UdsChain,
    /// The four stages as threads over crossbeam channels.
    ThreadsChain,
}

impl Kind {
    /// The variants that stand for "the pipeline" when choosing `best`.
    pub fn is_pipeline(self) -> bool {
        matches!(self, Kind::Daemon | Kind::Attached | Kind::IoxChain)
    }
}

/// Every figure of one variant, over all its rounds.
#[derive(Debug, Clone, Serialize)]
pub struct VariantReport {
    pub name: String,
    pub kind: Kind,
    pub wait: String,
    pub placement: String,
    pub cpu_dma_latency_zero: bool,
    /// Every stage and the consumer ran under SCHED_FIFO.
    pub sched_fifo: bool,
    pub rate_hz: f64,
    pub rounds: u32,
    pub measured_s: f64,
    pub e2e_p50_us: f64,
    pub e2e_p99_us: f64,
    pub e2e_p999_us: f64,
    pub e2e_max_us: f64,
    pub received: u64,
    pub lost: u64,
    pub out_of_order: u64,
    pub deadline_misses: u64,
    pub wake_jitter_p50_us: f64,
    pub wake_jitter_p99_us: f64,
    pub wake_jitter_max_us: f64,
    pub hops: BTreeMap<String, Percentiles>,
    pub cpu_percent_total: f64,
    pub cpu_percent: BTreeMap<String, f64>,
    /// Anything that did not go as asked (a refused pin, a stage restart).
    pub notes: Vec<String>,
}

impl VariantReport {
    #[allow(clippy::too_many_arguments)]
    pub fn from_recorder(
        name: &str,
        kind: Kind,
        wait: &str,
        placement: &str,
        dma: bool,
        rate_hz: f64,
        rounds: u32,
        measured_s: f64,
        r: &Recorder,
        cpu: &super::cpu::CpuAccount,
        notes: Vec<String>,
    ) -> Self {
        let e = r.e2e.percentiles();
        let j = r.jitter.hist.percentiles();
        let hop_order = |n: &str| super::stats::HOP_NAMES.iter().position(|h| *h == n);
        let hops = r
            .hop_percentiles()
            .into_iter()
            .map(|(n, p)| {
                // keep the chain's order visible in the sorted map
                (format!("{}_{n}", hop_order(n).unwrap_or(9)), p)
            })
            .collect();
        Self {
            name: name.into(),
            kind,
            wait: wait.into(),
            placement: placement.into(),
            cpu_dma_latency_zero: dma,
            sched_fifo: false,
            rate_hz,
            rounds,
            measured_s,
            e2e_p50_us: e.p50_us,
            e2e_p99_us: e.p99_us,
            e2e_p999_us: e.p999_us,
            e2e_max_us: e.max_us,
            received: r.seq.received,
            lost: r.seq.lost,
            out_of_order: r.seq.out_of_order,
            deadline_misses: r.deadline_misses,
            wake_jitter_p50_us: j.p50_us,
            wake_jitter_p99_us: j.p99_us,
            wake_jitter_max_us: j.max_us,
            hops,
            cpu_percent_total: cpu.total_percent(),
            cpu_percent: cpu.percents().into_iter().collect(),
            notes,
        }
    }
}

/// One step of the max-rate search.
#[derive(Debug, Clone, Serialize)]
pub struct RateStep {
    pub rate_hz: f64,
    pub received: u64,
    pub expected: u64,
    pub lost: u64,
    pub e2e_p99_us: f64,
    pub sustained: bool,
    /// Why the step could not run, if it could not.
    pub error: Option<String>,
}

/// The whole `--json` document.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Name of the best pipeline variant; the top-level figures are its.
    pub best: String,
    pub e2e_p50_us: f64,
    pub e2e_p99_us: f64,
    pub e2e_p999_us: f64,
    pub e2e_max_us: f64,
    pub lost: u64,
    pub cpu_percent_total: f64,
    /// Best (lowest) e2e p99 of the Unix-socket chain variants.
    pub uds_e2e_p99_us: f64,
    /// uds_e2e_p99_us / e2e_p99_us (the issue asks for ≥ 3).
    pub uds_over_best_p99: f64,
    /// Best (lowest) p99.9 of the raw iceoryx2 hop variants.
    pub iox_hop_p999_us: f64,
    /// Highest rate with no sample lost (0 when not measured or none held).
    pub max_rate_hz: f64,
    pub max_rate_variant: String,
    pub max_rate_steps: Vec<RateStep>,
    pub rate_hz: f64,
    pub seconds_per_variant: f64,
    pub rounds: u32,
    pub started_unix_s: u64,
    pub cores: usize,
    /// The `altifuse` binary whose daemon was measured, and when it was built
    /// (a stale binary is measured as it is).
    pub daemon_binary: Option<String>,
    pub daemon_binary_built_unix_s: Option<u64>,
    pub variants: Vec<VariantReport>,
}

/// The best pipeline variant: no loss first, then the lowest p99, then p50.
pub fn choose_best(variants: &[VariantReport]) -> Option<&VariantReport> {
    variants
        .iter()
        .filter(|v| v.kind.is_pipeline() && v.received > 0)
        .min_by(|a, b| {
            let key = |v: &VariantReport| (v.lost > 0, v.e2e_p99_us, v.e2e_p50_us);
            let (la, pa, ma) = key(a);
            let (lb, pb, mb) = key(b);
            la.cmp(&lb).then(pa.total_cmp(&pb)).then(ma.total_cmp(&mb))
        })
}

fn min_of(variants: &[VariantReport], kind: Kind, f: impl Fn(&VariantReport) -> f64) -> f64 {
    variants
        .iter()
        .filter(|v| v.kind == kind && v.received > 0)
        .map(f)
        .filter(|x| x.is_finite())
        .fold(f64::NAN, f64::min)
}

impl Summary {
    pub fn build(
        variants: Vec<VariantReport>,
        max_rate: (f64, String, Vec<RateStep>),
        rate_hz: f64,
        seconds: f64,
        rounds: u32,
    ) -> Self {
        let nan = f64::NAN;
        let best = choose_best(&variants).cloned();
        let uds = min_of(&variants, Kind::UdsChain, |v| v.e2e_p99_us);
        let hop = min_of(&variants, Kind::IoxHop, |v| v.e2e_p999_us);
        let (name, p50, p99, p999, max, lost, cpu) = match &best {
            Some(b) => (
                b.name.clone(),
                b.e2e_p50_us,
                b.e2e_p99_us,
                b.e2e_p999_us,
                b.e2e_max_us,
                b.lost,
                b.cpu_percent_total,
            ),
            None => ("none".into(), nan, nan, nan, nan, 0, nan),
        };
        Self {
            best: name,
            e2e_p50_us: p50,
            e2e_p99_us: p99,
            e2e_p999_us: p999,
            e2e_max_us: max,
            lost,
            cpu_percent_total: cpu,
            uds_e2e_p99_us: uds,
            uds_over_best_p99: uds / p99,
            iox_hop_p999_us: hop,
            max_rate_hz: max_rate.0,
            max_rate_variant: max_rate.1,
            max_rate_steps: max_rate.2,
            rate_hz,
            seconds_per_variant: seconds,
            rounds,
            started_unix_s: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs())
                .unwrap_or(0),
            cores: super::work::online_cores(),
            daemon_binary: None,
            daemon_binary_built_unix_s: None,
            variants,
        }
    }

    pub fn to_json(&self) -> serde_json::Value {
        // NaN (a figure that could not be measured) becomes null: visible, not faked
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }

    /// The terminal table.
    pub fn table(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:<34} {:>8} {:>8} {:>9} {:>9} {:>6} {:>6} {:>8} {:>6}",
            "variant (µs)", "p50", "p99", "p99.9", "max", "lost", "miss", "jit p99", "CPU %"
        );
        for v in &self.variants {
            let _ = writeln!(
                s,
                "{:<34} {:>8.1} {:>8.1} {:>9.1} {:>9.1} {:>6} {:>6} {:>8.1} {:>6.2}",
                v.name,
                v.e2e_p50_us,
                v.e2e_p99_us,
                v.e2e_p999_us,
                v.e2e_max_us,
                v.lost,
                v.deadline_misses,
                v.wake_jitter_p99_us,
                v.cpu_percent_total
            );
        }
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "best: {}  p50 {:.1} µs  p99 {:.1} µs  p99.9 {:.1} µs  lost {}  CPU {:.2} %",
            self.best,
            self.e2e_p50_us,
            self.e2e_p99_us,
            self.e2e_p999_us,
            self.lost,
            self.cpu_percent_total
        );
        let _ = writeln!(
            s,
            "UDS chain p99 {:.1} µs ({:.2}× the best)   raw iceoryx2 hop p99.9 {:.1} µs   max rate {:.0} Hz ({})",
            self.uds_e2e_p99_us,
            self.uds_over_best_p99,
            self.iox_hop_p999_us,
            self.max_rate_hz,
            self.max_rate_variant
        );
        if let Some(b) = self.variants.iter().find(|v| v.name == self.best) {
            let hops: Vec<String> = b
                .hops
                .iter()
                .map(|(n, p)| format!("{} p50 {:.1}/p99 {:.1}", &n[2..], p.p50_us, p.p99_us))
                .collect();
            let _ = writeln!(s, "best per hop: {}", hops.join(", "));
            let cpu: Vec<String> = b
                .cpu_percent
                .iter()
                .map(|(n, c)| format!("{n} {c:.2} %"))
                .collect();
            let _ = writeln!(s, "best CPU per process: {}", cpu.join(", "));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::super::cpu::CpuAccount;
    use super::*;
    use altifuse_pipeline::wire::Header;

    fn variant(name: &str, kind: Kind, e2e_us: &[u64], lost_gap: bool) -> VariantReport {
        let mut r = Recorder::new(200.0, 1024);
        let mut c = 1;
        for &us in e2e_us {
            let h = Header {
                acquired_ns: 1_000_000 + c * 5_000_000,
                ..Default::default()
            };
            r.observe(&h, c, h.acquired_ns + us * 1000);
            c += if lost_gap { 2 } else { 1 };
        }
        r.finish_run();
        let cpu = CpuAccount {
            per_target: vec![("acquire".into(), 3)],
            wall_s: 10.0,
        };
        VariantReport::from_recorder(
            name,
            kind,
            "event",
            "one-core",
            false,
            200.0,
            2,
            10.0,
            &r,
            &cpu,
            vec![],
        )
    }

    #[test]
    fn best_is_lossless_pipeline_with_lowest_p99() {
        let v = vec![
            variant("uds", Kind::UdsChain, &[10, 10, 10], false),
            variant("a", Kind::Daemon, &[50, 60, 70], false),
            variant("b", Kind::Daemon, &[20, 30, 40], true),
            variant("c", Kind::Daemon, &[40, 55, 65], false),
        ];
        assert_eq!(choose_best(&v).map(|b| b.name.as_str()), Some("c"));
    }

    #[test]
    fn json_has_every_required_top_level_figure() {
        let v = vec![
            variant("uds", Kind::UdsChain, &[100, 200, 300], false),
            variant("hop", Kind::IoxHop, &[5, 6, 7], false),
            variant("d", Kind::Daemon, &[20, 30, 40], false),
        ];
        let s = Summary::build(v, (20_000.0, "d".into(), vec![]), 200.0, 10.0, 2);
        let j = s.to_json();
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
            let x = j[k].as_f64();
            assert!(x.is_some_and(f64::is_finite), "{k}: {:?}", j[k]);
        }
        assert_eq!(j["best"], "d");
        assert_eq!(j["variants"].as_array().map(Vec::len), Some(3));
        assert!((j["e2e_p50_us"].as_f64().unwrap_or(0.0) - 30.0).abs() < 0.1);
        assert!((j["uds_e2e_p99_us"].as_f64().unwrap_or(0.0) - 300.0).abs() < 0.5);
        // 3 ticks over 10 s at the machine's CLK_TCK
        let cpu = j["cpu_percent_total"].as_f64().unwrap_or(0.0);
        assert!((cpu - 3.0 / super::super::cpu::clk_tck() as f64 / 10.0 * 100.0).abs() < 1e-9);
        assert!(j["variants"][2]["hops"].is_object());
        assert!(s.table().contains("best: d"));
    }

    #[test]
    fn an_unmeasured_figure_is_null_not_a_number() {
        let s = Summary::build(vec![], (0.0, String::new(), vec![]), 200.0, 1.0, 1);
        let j = s.to_json();
        assert!(j["e2e_p99_us"].is_null());
        assert_eq!(j["best"], "none");
    }
}
