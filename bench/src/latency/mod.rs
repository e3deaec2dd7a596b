//! `altifuse-bench latency`: how late a height estimate is, and how steady,
//! on the real pipeline and against the baselines, in one run.
//!
//! Variants run in rounds (A/B/C…, A/B/C…) so machine drift hits them all
//! alike; each round starts a variant's chain afresh, lets it warm up, then
//! measures. See docs/LATENCY.md.

pub mod chains;
pub mod cpu;
pub mod daemon;
pub mod iox;
pub mod measure;
pub mod procs;
pub mod report;
pub mod stats;
pub mod work;

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};

use altifuse_pipeline::wire::monotonic_ns;

use chains::Placement;
use cpu::CpuAccount;
use iox::WaitStrategy;
use measure::Slice;
use report::{Kind, RateStep, Summary, VariantReport};
use stats::Recorder;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Measured seconds per variant (split over the rounds).
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// Acquisition rate, Hz.
    #[arg(long, default_value_t = 200.0)]
    pub rate: f64,
    /// Write every figure as JSON to FILE.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Measure a daemon that is already running, as one more consumer,
    /// without starting or changing anything.
    #[arg(long)]
    pub attach: bool,
    /// Config of the running daemon (`--attach`), for its service names.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Rounds of A/B/A/B alternation.
    #[arg(long, default_value_t = 2)]
    pub rounds: u32,
    /// Warm-up per round before measuring, seconds.
    #[arg(long, default_value_t = 0.5)]
    pub warmup: f64,
    /// Only the variants whose name contains one of these (comma-separated).
    #[arg(long, value_delimiter = ',')]
    pub variants: Vec<String>,
    /// Also run the pipeline variants holding /dev/cpu_dma_latency at 0.
    #[arg(long)]
    pub cpu_dma_latency: bool,
    /// Skip the max-rate search.
    #[arg(long)]
    pub no_max_rate: bool,
    /// Seconds per step of the max-rate search.
    #[arg(long, default_value_t = 1.0)]
    pub max_rate_step_seconds: f64,
    /// The `altifuse` binary whose daemon is measured (default: next to this one).
    #[arg(long)]
    pub altifuse: Option<PathBuf>,
}

/// One configuration to measure.
#[derive(Debug, Clone)]
pub struct Spec {
    pub kind: Kind,
    pub wait: WaitStrategy,
    pub placement: Placement,
    pub dma: bool,
    /// Every stage (and the consumer) under SCHED_FIFO (`[stages.*] fifo_priority`).
    pub fifo: bool,
}

impl Spec {
    pub fn name(&self) -> String {
        let kind = match self.kind {
            Kind::Daemon => "daemon",
            Kind::Attached => "attached",
            Kind::IoxChain => "iox-chain",
            Kind::IoxHop => "iox-hop",
            Kind::UdsChain => "uds-chain",
            Kind::ThreadsChain => "threads-chain",
        };
        let wait = match self.kind {
            Kind::UdsChain | Kind::ThreadsChain => "blocking",
            _ => self.wait.name(),
        };
        format!(
            "{kind}/{wait}/{}{}{}",
            self.placement.name(),
            if self.fifo { "+fifo" } else { "" },
            if self.dma { "+dma" } else { "" }
        )
    }
}

/// The default matrix (daemon variants only when its binary is there).
pub fn default_specs(daemon: bool, dma: bool) -> Vec<Spec> {
    use Kind::*;
    use Placement::*;
    use WaitStrategy::*;
    let s = |kind, wait, placement| Spec {
        kind,
        wait,
        placement,
        dma: false,
        fifo: false,
    };
    let fifo = |kind, wait, placement| Spec {
        fifo: true,
        ..s(kind, wait, placement)
    };
    let mut v = vec![
        s(IoxHop, Event, OneCore),
        s(IoxHop, Event, Spread),
        s(IoxHop, Hybrid, OneCore),
    ];
    if daemon {
        v.extend([
            s(Daemon, Event, Free),
            s(Daemon, Event, OneCore),
            s(Daemon, Event, Spread),
            s(Daemon, Hybrid, OneCore),
            s(Daemon, Hybrid, Spread),
            s(Daemon, Hybrid, Split),
            fifo(Daemon, Hybrid, Spread),
            fifo(Daemon, Hybrid, Split),
        ]);
    }
    v.extend([
        s(IoxChain, Event, Free),
        s(IoxChain, Event, OneCore),
        s(IoxChain, Event, Spread),
        s(IoxChain, Hybrid, OneCore),
        s(IoxChain, Hybrid, Spread),
        s(UdsChain, Event, Free),
        s(UdsChain, Event, OneCore),
        s(ThreadsChain, Event, Free),
        s(ThreadsChain, Event, OneCore),
    ]);
    if dma {
        let extra: Vec<Spec> = v
            .iter()
            .filter(|x| {
                // the event-driven chains, and the daemon's hybrid under FIFO
                (matches!(x.kind, Daemon | IoxChain | UdsChain)
                    && x.placement != Spread
                    && x.wait == Event
                    && !x.fifo)
                    || (x.kind == Daemon && x.fifo)
            })
            .map(|x| Spec {
                dma: true,
                ..x.clone()
            })
            .collect();
        v.extend(extra);
    }
    v
}

/// Holds /dev/cpu_dma_latency at 0 while alive (the kernel drops the
/// request when the file is closed).
pub struct DmaLatencyHold(#[allow(dead_code)] std::fs::File);

impl DmaLatencyHold {
    pub fn acquire() -> Result<Self> {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/cpu_dma_latency")
            .context("opening /dev/cpu_dma_latency (needs root)")?;
        f.write_all(&0i32.to_ne_bytes())
            .context("writing 0 to /dev/cpu_dma_latency")?;
        Ok(Self(f))
    }
}

/// A variant's accumulated state over the rounds.
struct Running {
    spec: Spec,
    rec: Recorder,
    cpu: CpuAccount,
    measured_s: f64,
    notes: Vec<String>,
}

pub fn run(args: Args) -> Result<()> {
    if !(args.rate.is_finite() && args.rate > 0.0) {
        bail!("--rate must be a positive number of Hz, got {}", args.rate);
    }
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        bail!("--seconds must be positive, got {}", args.seconds);
    }
    if args.rounds == 0 {
        bail!("--rounds must be at least 1");
    }
    if args.attach {
        return daemon::attach(&args);
    }
    let altifuse = daemon::locate_altifuse(args.altifuse.as_deref());
    let mut specs = default_specs(altifuse.is_some(), args.cpu_dma_latency);
    if !args.variants.is_empty() {
        specs.retain(|s| args.variants.iter().any(|f| s.name().contains(f.as_str())));
    }
    if specs.is_empty() {
        bail!("no variant matches --variants {:?}", args.variants);
    }
    if altifuse.is_none() {
        eprintln!(
            "note: no `altifuse` binary found next to this one (build it, or pass --altifuse): \
             the real daemon is not measured, the bench's own iceoryx2 chain stands in"
        );
    }
    let per_slice = args.seconds / args.rounds as f64;
    // jitter samples kept per slice: the whole slice at the asked rate
    let cap = ((per_slice + args.warmup + 1.0) * args.rate) as usize + 1024;
    let mut running: Vec<Running> = specs
        .into_iter()
        .map(|spec| Running {
            spec,
            rec: Recorder::new(args.rate, cap),
            cpu: CpuAccount::default(),
            measured_s: 0.0,
            notes: Vec::new(),
        })
        .collect();
    let total = running.len() as u32 * args.rounds;
    let mut done = 0;
    for round in 0..args.rounds {
        for r in &mut running {
            done += 1;
            eprint!(
                "\r[{done}/{total}] round {} {:<40}",
                round + 1,
                r.spec.name()
            );
            let _ = std::io::stderr().flush();
            match run_slice(
                &r.spec,
                args.rate,
                per_slice,
                args.warmup,
                altifuse.as_deref(),
                None,
                &mut r.rec,
                &mut r.cpu,
            ) {
                Ok((s, notes)) => {
                    r.measured_s += s;
                    for n in notes {
                        if !r.notes.contains(&n) {
                            r.notes.push(n);
                        }
                    }
                }
                Err(e) => r.notes.push(format!("round {}: {e:#}", round + 1)),
            }
        }
    }
    eprintln!();
    let variants: Vec<VariantReport> = running
        .iter()
        .map(|r| {
            let mut v = VariantReport::from_recorder(
                &r.spec.name(),
                r.spec.kind,
                match r.spec.kind {
                    Kind::UdsChain | Kind::ThreadsChain => "blocking",
                    _ => r.spec.wait.name(),
                },
                r.spec.placement.name(),
                r.spec.dma,
                args.rate,
                args.rounds,
                r.measured_s,
                &r.rec,
                &r.cpu,
                r.notes.clone(),
            );
            v.sched_fifo = r.spec.fifo;
            v
        })
        .collect();
    let max_rate = if args.no_max_rate {
        (0.0, "not measured (--no-max-rate)".to_string(), Vec::new())
    } else {
        let best = report::choose_best(&variants).map(|b| b.name.clone());
        let spec = running
            .iter()
            .map(|r| &r.spec)
            .find(|s| Some(s.name()) == best)
            .cloned();
        match spec {
            Some(mut s) => {
                // the search runs event-driven: the hybrid's timer assumes a fixed period
                s.wait = WaitStrategy::Event;
                max_rate_search(&s, &args, altifuse.as_deref())
            }
            None => (0.0, "no pipeline variant measured".into(), Vec::new()),
        }
    };
    let mut summary = Summary::build(variants, max_rate, args.rate, args.seconds, args.rounds);
    summary.daemon_binary = altifuse.as_ref().map(|p| p.display().to_string());
    summary.daemon_binary_built_unix_s = altifuse.as_deref().and_then(built_unix_s);
    print!("{}", summary.table());
    for v in &summary.variants {
        for n in &v.notes {
            println!("note {}: {n}", v.name);
        }
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&summary.to_json())?;
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    let _ = std::fs::remove_dir_all(format!("/tmp/altifuse-bench-{}", std::process::id()));
    Ok(())
}

/// When `p` was last written (Unix seconds).
fn built_unix_s(p: &std::path::Path) -> Option<u64> {
    let t = std::fs::metadata(p).ok()?.modified().ok()?;
    Some(t.duration_since(std::time::UNIX_EPOCH).ok()?.as_secs())
}

/// One slice of one variant; returns the seconds measured and any notes.
#[allow(clippy::too_many_arguments)]
fn run_slice(
    spec: &Spec,
    rate_hz: f64,
    seconds: f64,
    warmup: f64,
    altifuse: Option<&std::path::Path>,
    replay: Option<&std::path::Path>,
    rec: &mut Recorder,
    cpu: &mut CpuAccount,
) -> Result<(f64, Vec<String>)> {
    let _dma = if spec.dma {
        Some(DmaLatencyHold::acquire()?)
    } else {
        None
    };
    // the chain gets time to start its processes before the first sample
    let start_ns = monotonic_ns() + 400_000_000;
    let slice = Slice {
        start_ns,
        measure_from_ns: start_ns + (warmup * 1e9) as u64,
        end_ns: start_ns + ((warmup + seconds) * 1e9) as u64,
    };
    let notes = match spec.kind {
        Kind::IoxHop => {
            chains::iox_slice(true, spec.wait, spec.placement, rate_hz, slice, rec, cpu)?
        }
        Kind::IoxChain => {
            chains::iox_slice(false, spec.wait, spec.placement, rate_hz, slice, rec, cpu)?
        }
        Kind::UdsChain => chains::uds_slice(spec.placement, rate_hz, slice, rec, cpu)?,
        Kind::ThreadsChain => chains::threads_slice(spec.placement, rate_hz, slice, rec, cpu)?,
        Kind::Daemon => {
            let bin = altifuse.context("no altifuse binary")?;
            daemon::daemon_slice(bin, spec, rate_hz, replay, slice, rec, cpu)?
        }
        Kind::Attached => bail!("attach is measured by `--attach`"),
    };
    Ok((slice.measured_s(), notes))
}

/// Raises the rate until samples are lost (or the chain cannot keep up);
/// returns the highest rate that held, the variant searched and each step.
fn max_rate_search(
    spec: &Spec,
    args: &Args,
    altifuse: Option<&std::path::Path>,
) -> (f64, String, Vec<RateStep>) {
    let mut steps = Vec::new();
    let mut best = 0.0;
    // the daemon's simulator caps its rate: the daemon is driven by a
    // recording replayed faster than real time instead
    let replay = match (spec.kind, altifuse) {
        (Kind::Daemon, Some(bin)) => {
            let dir = PathBuf::from(format!("/tmp/altifuse-bench-{}", std::process::id()));
            match daemon::make_replay_recording(bin, &dir) {
                Ok(p) => Some(p),
                Err(e) => {
                    steps.push(RateStep {
                        rate_hz: 0.0,
                        received: 0,
                        expected: 0,
                        lost: 0,
                        e2e_p99_us: f64::NAN,
                        sustained: false,
                        error: Some(format!("{e:#}")),
                    });
                    return (0.0, spec.name(), steps);
                }
            }
        }
        _ => None,
    };
    for rate in [
        1_000.0, 2_000.0, 5_000.0, 10_000.0, 15_000.0, 20_000.0, 30_000.0, 40_000.0, 50_000.0,
        70_000.0, 100_000.0,
    ] {
        eprint!("\rmax rate: {} at {rate} Hz{:<20}", spec.name(), "");
        let _ = std::io::stderr().flush();
        let secs = args.max_rate_step_seconds;
        let cap = ((secs + 1.5) * rate) as usize;
        let mut rec = Recorder::new(rate, cap);
        let mut cpu = CpuAccount::default();
        let res = run_slice(
            spec,
            rate,
            secs,
            0.3,
            altifuse,
            replay.as_deref(),
            &mut rec,
            &mut cpu,
        );
        let expected = (secs * rate) as u64;
        let (received, lost) = (rec.seq.received, rec.seq.lost);
        // lossless, and (nearly) every due sample arrived: acquire kept up too
        let sustained = res.is_ok() && lost == 0 && received as f64 >= 0.98 * expected as f64;
        steps.push(RateStep {
            rate_hz: rate,
            received,
            expected,
            lost,
            e2e_p99_us: rec.e2e.percentiles().p99_us,
            sustained,
            error: res.err().map(|e| format!("{e:#}")),
        });
        if !sustained {
            break;
        }
        best = rate;
    }
    eprintln!();
    (best, spec.name(), steps)
}
