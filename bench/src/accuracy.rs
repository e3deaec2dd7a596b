//! `altifuse-bench accuracy`: every scenario × sensor × estimator against
//! the simulator's truth, replay throughput, and the paper's error analysis.

use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::time::Instant;

use altifuse::cmd::replay;
use altifuse_pipeline::config::FilterMode;
use altifuse_pipeline::estimate::EstimateWriter;
use altifuse_pipeline::recording::{Record, RecordingWriter};
use altifuse_pipeline::wire::HeightEstimate;
use altifuse_pipeline::Config;
use altifuse_stages::estimator::smooth_records;
use altifuse_stages::eval::{self, Score, StdCheck, Window, WARMUP_S};
use altifuse_stages::sim::{Scenario, SensorKind, SimSpec, Simulator};
use altifuse_stages::Estimator;
use anyhow::Context;
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Seeds per scenario × sensor.
    #[arg(long, default_value_t = 10)]
    pub seeds: u64,
    /// Only these scenarios (comma separated).
    #[arg(long, value_delimiter = ',')]
    pub scenarios: Vec<String>,
    /// Write every figure as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Skip the throughput measurement.
    #[arg(long)]
    pub no_throughput: bool,
    /// Run only this part of the benchmark.
    #[arg(long, value_enum)]
    pub only: Option<Part>,
    /// Configuration (TOML) for the estimators, e.g. with `[filter]
    /// weather_state = true`; the built-in default when not given. The
    /// `paper` filter keeps the seed's numbers whatever it says.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// A part of the benchmark that `--only` runs alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Part {
    /// Offline replay throughput (parse + fuse + write).
    Throughput,
    /// The error budget: the default filter with one error source taken away at a time.
    Budget,
}

/// Targets of issue 2 for the default filter with no calibration given.
pub fn targets(sensor: SensorKind) -> (f64, f64) {
    match sensor {
        SensorKind::Phone => (0.04, 0.12),
        SensorKind::Mtig => (0.12, 0.35),
    }
}

/// The RMS ratio to barometer-only every scenario must reach.
pub const MIN_RATIO: f64 = 2.5;

#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub scenario: String,
    pub sensor: String,
    pub seeds: u64,
    pub baro_rms_m: f64,
    pub baro_max_m: f64,
    pub paper_rms_m: f64,
    pub paper_max_m: f64,
    pub default_rms_m: f64,
    pub default_max_m: f64,
    /// Worst seed's RMS and max for the default filter.
    pub default_worst_rms_m: f64,
    /// Barometer-only RMS over default RMS (1 s trailing MA baseline).
    pub ratio: f64,
    /// Barometer only with a centred (non-causal) 1 s MA, and its ratio.
    pub baro_centred_rms_m: f64,
    pub ratio_centred: f64,
    pub meets_targets: bool,
    /// The default filter's stated height std against its error: NEES
    /// (1 if honest) mean and worst over the seeds, and the shares of the
    /// samples within 1σ and 2σ (0.68 and 0.95 if honest), mean over seeds.
    pub std_nees_mean: f64,
    pub std_nees_max: f64,
    pub std_within_1: f64,
    pub std_within_2: f64,
    /// The default filter smoothed offline (`replay --smooth`): mean RMS,
    /// worst max, worst-seed RMS, whether that meets the same targets, its
    /// ratio to the centred (non-causal) barometer average, and its std's NEES.
    pub smoothed_rms_m: f64,
    pub smoothed_max_m: f64,
    pub smoothed_worst_rms_m: f64,
    pub smoothed_meets_targets: bool,
    pub smoothed_ratio_centred: f64,
    pub smoothed_nees_mean: f64,
}

pub(crate) fn run_filter(records: &[Record], cfg: &Config) -> (Vec<f64>, Vec<f64>) {
    let (t, h, _) = run_filter_std(records, cfg);
    (t, h)
}

/// [`run_filter`] with the stated height std of every estimate.
pub(crate) fn run_filter_std(records: &[Record], cfg: &Config) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut est = Estimator::new(cfg);
    let mut e = HeightEstimate::default();
    let (mut t, mut h, mut sd) = (Vec::new(), Vec::new(), Vec::new());
    for r in records {
        if est.push(r, &mut e) {
            t.push(e.header.sensor_time_s);
            h.push(e.height_m);
            sd.push(e.height_std_m);
        }
    }
    (t, h, sd)
}

/// Scores of one simulated run.
pub struct RunScores {
    pub baro: Score,
    pub paper: Score,
    pub default: Score,
    pub baro_centred: Score,
    /// The default filter's stated height std against its error.
    pub default_std: Option<StdCheck>,
    /// The default filter smoothed offline, and its std against its error.
    pub smoothed: Score,
    pub smoothed_std: Option<StdCheck>,
}

/// Scores of one simulated run.
pub fn score_run(spec: &SimSpec, cfg: &Config) -> anyhow::Result<RunScores> {
    let records: Vec<Record> = Simulator::new(spec)?.collect();
    let truth = eval::truth_of(&records);
    let mut cfg = cfg.clone();
    let (bt, bh) = eval::baro_only(&records, &cfg.barometer, 1.0, Window::Trailing);
    let baro = eval::score(&truth, &bt, &bh, WARMUP_S).context("baro-only: nothing scored")?;
    let (bt, bh) = eval::baro_only(&records, &cfg.barometer, 1.0, Window::Centred);
    let centred = eval::score(&truth, &bt, &bh, WARMUP_S).context("baro-only: nothing scored")?;
    cfg.filter.mode = FilterMode::Paper;
    let (t, h) = run_filter(&records, &cfg);
    let paper = eval::score(&truth, &t, &h, WARMUP_S).context("paper: nothing scored")?;
    cfg.filter.mode = FilterMode::Default;
    let (t, h, sd) = run_filter_std(&records, &cfg);
    let default = eval::score(&truth, &t, &h, WARMUP_S).context("default: nothing scored")?;
    let default_std = eval::std_check(&truth, &t, &h, &sd, WARMUP_S, default.mean_offset_m);
    let sm = smooth_records(&records, &cfg);
    let (st, sh, ssd): (Vec<f64>, Vec<f64>, Vec<f64>) = (
        sm.iter().map(|e| e.header.sensor_time_s).collect(),
        sm.iter().map(|e| e.height_m).collect(),
        sm.iter().map(|e| e.height_std_m).collect(),
    );
    let smoothed = eval::score(&truth, &st, &sh, WARMUP_S).context("smoothed: nothing scored")?;
    let smoothed_std = eval::std_check(&truth, &st, &sh, &ssd, WARMUP_S, smoothed.mean_offset_m);
    Ok(RunScores {
        baro,
        paper,
        default,
        baro_centred: centred,
        default_std,
        smoothed,
        smoothed_std,
    })
}

pub fn accuracy_table(
    scenarios: &[Scenario],
    seeds: u64,
    cfg: &Config,
) -> anyhow::Result<Vec<Row>> {
    let mut rows = Vec::new();
    let bar = indicatif::ProgressBar::new((scenarios.len() * SensorKind::ALL.len()) as u64 * seeds);
    for &scenario in scenarios {
        for sensor in SensorKind::ALL {
            let mut acc = [[0.0f64; 2]; 3];
            let mut centred = 0.0;
            let mut worst = [0.0f64; 3];
            let mut worst_rms = 0.0f64;
            let mut nees = Vec::new();
            let (mut within_1, mut within_2) = (0.0, 0.0);
            let (mut s_rms, mut s_max, mut s_worst_rms) = (0.0, 0.0f64, 0.0f64);
            let mut s_nees = Vec::new();
            for seed in 1..=seeds {
                let spec = SimSpec {
                    scenario,
                    sensor,
                    seed,
                    imu_rate_hz: 200.0,
                };
                let scores = score_run(&spec, cfg)?;
                for (k, s) in [scores.baro, scores.paper, scores.default]
                    .iter()
                    .enumerate()
                {
                    acc[k][0] += s.rms_m;
                    worst[k] = worst[k].max(s.max_m);
                }
                worst_rms = worst_rms.max(scores.default.rms_m);
                s_rms += scores.smoothed.rms_m;
                s_max = s_max.max(scores.smoothed.max_m);
                s_worst_rms = s_worst_rms.max(scores.smoothed.rms_m);
                if let Some(c) = scores.smoothed_std {
                    s_nees.push(c.nees);
                }
                centred += scores.baro_centred.rms_m;
                if let Some(c) = scores.default_std {
                    nees.push(c.nees);
                    within_2 += c.within_2;
                    within_1 += c.within_1;
                }
                bar.inc(1);
            }
            let n = seeds as f64;
            let (rms_t, max_t) = targets(sensor);
            let ratio = acc[0][0] / acc[2][0];
            rows.push(Row {
                scenario: scenario.name().into(),
                sensor: sensor.name().into(),
                seeds,
                baro_rms_m: acc[0][0] / n,
                baro_max_m: worst[0],
                paper_rms_m: acc[1][0] / n,
                paper_max_m: worst[1],
                default_rms_m: acc[2][0] / n,
                default_max_m: worst[2],
                default_worst_rms_m: worst_rms,
                ratio,
                baro_centred_rms_m: centred / n,
                ratio_centred: centred / acc[2][0],
                meets_targets: worst_rms <= rms_t && worst[2] <= max_t && ratio >= MIN_RATIO,
                std_nees_mean: nees.iter().sum::<f64>() / nees.len().max(1) as f64,
                std_nees_max: nees.iter().copied().fold(f64::NAN, f64::max),
                std_within_1: within_1 / nees.len().max(1) as f64,
                std_within_2: within_2 / nees.len().max(1) as f64,
                smoothed_rms_m: s_rms / n,
                smoothed_max_m: s_max,
                smoothed_worst_rms_m: s_worst_rms,
                smoothed_meets_targets: s_worst_rms <= rms_t && s_max <= max_t,
                smoothed_ratio_centred: centred / s_rms,
                smoothed_nees_mean: s_nees.iter().sum::<f64>() / s_nees.len().max(1) as f64,
            });
        }
    }
    bar.finish_and_clear();
    Ok(rows)
}

/// Offline replay throughput (parse + fuse + write), IMU samples per second.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Throughput {
    pub imu_samples: u64,
    /// Best of the runs, wall clock.
    pub wall_per_s: f64,
    /// Best of the runs, the replaying thread's CPU time: what one core
    /// does, without the time the thread waited for a core on a busy machine.
    pub cpu_per_s: f64,
    /// 1-minute load average when the measurement ended.
    pub load_avg_1min: f64,
    pub runs: u32,
}

/// The calling thread's CPU time, seconds.
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec it is given.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn load_avg_1min() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
}

pub fn throughput() -> anyhow::Result<Throughput> {
    let dir = std::env::temp_dir().join(format!("altifuse-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let rec = dir.join("office.csv");
    {
        let mut w = RecordingWriter::new(BufWriter::new(std::fs::File::create(&rec)?))?;
        for seed in 1..=3 {
            let spec = SimSpec {
                scenario: Scenario::Office,
                sensor: SensorKind::Phone,
                seed,
                imu_rate_hz: 200.0,
            };
            // keep the file time-ordered across the runs
            let offset = (seed - 1) as f64 * 1e5;
            // a recording as users replay it: sensor rows only (no truth)
            for mut r in Simulator::new(&spec)? {
                if matches!(r, Record::Imu(_) | Record::Baro(_)) {
                    shift(&mut r, offset);
                    w.write(&r)?;
                }
            }
        }
        w.flush()?;
    }
    let cfg = Config::default();
    const RUNS: u32 = 5;
    let mut t = Throughput {
        imu_samples: 0,
        wall_per_s: 0.0,
        cpu_per_s: 0.0,
        load_avg_1min: f64::NAN,
        runs: RUNS,
    };
    for _ in 0..RUNS {
        let out = std::fs::File::create(dir.join("est.csv"))?;
        let mut w = EstimateWriter::new(BufWriter::with_capacity(1 << 16, out))?;
        let (t0, c0) = (Instant::now(), thread_cpu_s());
        let s = replay::replay(
            &rec,
            &cfg,
            &replay::Options::default(),
            &mut w,
            None::<&mut replay::EventsOut<std::io::Sink>>,
        )?;
        let (secs, cpu) = (t0.elapsed().as_secs_f64(), thread_cpu_s() - c0);
        t.imu_samples = s.imu;
        t.wall_per_s = t.wall_per_s.max(s.imu as f64 / secs);
        t.cpu_per_s = t.cpu_per_s.max(s.imu as f64 / cpu);
    }
    t.load_avg_1min = load_avg_1min();
    let _ = std::fs::remove_dir_all(&dir);
    Ok(t)
}

fn shift(r: &mut Record, dt: f64) {
    match r {
        Record::Imu(s) => s.header.sensor_time_s += dt,
        Record::Baro(s) => s.header.sensor_time_s += dt,
        Record::Truth(s) => s.t_s += dt,
        Record::Landmark(s) => s.t_s += dt,
        Record::Step(s) => s.t_s += dt,
    }
}

fn print_throughput(out: &mut impl Write, t: &Throughput) -> std::io::Result<()> {
    writeln!(
        out,
        "\nOffline replay throughput (parse + fuse + write, one core): {:.2} M IMU samples/s wall clock, {:.2} M/s per CPU second of the replaying thread ({:.0} ns per IMU sample), over {} samples, best of {} runs, load average {:.2} (target ≥ 2 M/s)",
        t.wall_per_s / 1e6,
        t.cpu_per_s / 1e6,
        1e9 / t.cpu_per_s,
        t.imu_samples,
        t.runs,
        t.load_avg_1min
    )
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if args.only == Some(Part::Throughput) {
        let t = throughput()?;
        print_throughput(&mut std::io::stdout().lock(), &t)?;
        if let Some(p) = &args.json {
            std::fs::write(p, serde_json::to_string_pretty(&t)?)
                .with_context(|| format!("cannot write {}", p.display()))?;
        }
        return Ok(());
    }
    let scenarios: Vec<Scenario> = if args.scenarios.is_empty() {
        Scenario::ALL.to_vec()
    } else {
        args.scenarios
            .iter()
            .map(|n| Scenario::from_name(n).with_context(|| format!("unknown scenario {n:?}")))
            .collect::<anyhow::Result<_>>()?
    };
    let t0 = Instant::now();
    let cfg = match &args.config {
        Some(p) => Config::load(Some(p))?.0,
        None => Config::default(),
    };
    if cfg.filter.mode != FilterMode::Default {
        anyhow::bail!(
            "--config: the table runs both filters itself; leave [filter] mode at \"default\""
        );
    }
    let seeds = args.seeds.max(1);
    if args.only == Some(Part::Budget) {
        let budget = crate::budget::table(&scenarios, seeds, &cfg)?;
        crate::budget::print(&mut std::io::stdout().lock(), &budget)?;
        if let Some(p) = &args.json {
            std::fs::write(p, serde_json::to_string_pretty(&budget)?)
                .with_context(|| format!("cannot write {}", p.display()))?;
        }
        return Ok(());
    }
    let rows = accuracy_table(&scenarios, seeds, &cfg)?;
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "Height error after the {WARMUP_S} s warm-up, mean offset removed; RMS = mean over {} seeds, max = worst seed. No calibration given. Barometer only = corrected barometric height, 1 s trailing (causal) moving average; the centred (non-causal) one is in the last column.",
        args.seeds
    )?;
    writeln!(
        out,
        "| scenario | sensor | baro only RMS / max (m) | paper RMS / max (m) | default RMS / max (m) | default worst-seed RMS | RMS ratio vs baro | targets | baro only, centred MA: RMS, ratio |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|---|")?;
    for r in &rows {
        let (rt, mt) = targets(SensorKind::from_name(&r.sensor).unwrap_or(SensorKind::Phone));
        writeln!(
            out,
            "| {} | {} | {:.3} / {:.3} | {:.3} / {:.3} | {:.3} / {:.3} | {:.3} | {:.1}× | {} (≤ {rt} / ≤ {mt}, ≥ {MIN_RATIO}×) | {:.3}, {:.1}× |",
            r.scenario,
            r.sensor,
            r.baro_rms_m,
            r.baro_max_m,
            r.paper_rms_m,
            r.paper_max_m,
            r.default_rms_m,
            r.default_max_m,
            r.default_worst_rms_m,
            r.ratio,
            if r.meets_targets { "met" } else { "MISSED" },
            r.baro_centred_rms_m,
            r.ratio_centred
        )?;
    }
    writeln!(
        out,
        "\nOffline, smoothed (`altifuse replay --smooth`: the same filter, each height from the barometer before and after it, and the reference barometer smoothed over the whole run), same runs; its non-causal counterpart is the centred barometer average."
    )?;
    writeln!(
        out,
        "| scenario | sensor | real time (default) RMS / max (m) | smoothed RMS / max (m) | smoothed worst-seed RMS | targets | RMS ratio vs baro centred MA | NEES of its std |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|")?;
    for r in &rows {
        let (rt, mt) = targets(SensorKind::from_name(&r.sensor).unwrap_or(SensorKind::Phone));
        writeln!(
            out,
            "| {} | {} | {:.3} / {:.3} | {:.3} / {:.3} | {:.3} | {} (≤ {rt} / ≤ {mt}) | {:.1}× | {:.2} |",
            r.scenario,
            r.sensor,
            r.default_rms_m,
            r.default_max_m,
            r.smoothed_rms_m,
            r.smoothed_max_m,
            r.smoothed_worst_rms_m,
            if r.smoothed_meets_targets { "met" } else { "MISSED" },
            r.smoothed_ratio_centred,
            r.smoothed_nees_mean
        )?;
    }
    writeln!(
        out,
        "\nThe default filter's height std against its error (NEES: 1 if the std is honest; shares of samples within 1σ / 2σ: 68 / 95 % if honest), same runs."
    )?;
    writeln!(
        out,
        "| scenario | sensor | NEES mean / worst seed | within 1σ / 2σ |"
    )?;
    writeln!(out, "|---|---|---|---|")?;
    for r in &rows {
        writeln!(
            out,
            "| {} | {} | {:.2} / {:.2} | {:.0} % / {:.0} % |",
            r.scenario,
            r.sensor,
            r.std_nees_mean,
            r.std_nees_max,
            100.0 * r.std_within_1,
            100.0 * r.std_within_2
        )?;
    }
    let budget = crate::budget::table(&scenarios, seeds, &cfg)?;
    crate::budget::print(&mut out, &budget)?;
    let steps_rows = crate::steps::table(&scenarios, seeds)?;
    crate::steps::print(&mut out, &steps_rows)?;
    let steps_smoothed = crate::steps::table_with(&scenarios, seeds, true)?;
    crate::steps::print_comparison(&mut out, &steps_rows, &steps_smoothed)?;
    let tp = if args.no_throughput {
        None
    } else {
        let t = throughput()?;
        print_throughput(&mut out, &t)?;
        Some(t)
    };
    // the paper's error analysis (section II), verified on the simulator's noise model
    let rw = altifuse_stages::sim::analysis::random_walk(0.028, 200.0, &[1.0, 10.0, 30.0], 2000, 7);
    writeln!(
        out,
        "\nSecond-order random walk of pure noise (σ = {} m/s² per sample at {} Hz, {} runs): σ_h(t) = σ·t^(3/2)·sqrt(T/3)",
        rw.sigma_mps2, rw.rate_hz, rw.runs
    )?;
    writeln!(
        out,
        "| t (s) | Monte Carlo std of h (m) | predicted (m) | ratio |"
    )?;
    writeln!(out, "|---|---|---|---|")?;
    for p in &rw.points {
        writeln!(
            out,
            "| {} | {:.4} | {:.4} | {:.3} |",
            p.t_s,
            p.empirical_std_m,
            p.predicted_std_m,
            p.empirical_std_m / p.predicted_std_m
        )?;
    }
    writeln!(out, "\neq. 4 (static error of the vertical acceleration, e ≈ −g·φ²/2 + b·cos α − δg), Monte Carlo through eq. 1:")?;
    writeln!(out, "| tilt φ (°) | bias b (m/s²) | α (°) | δg (m/s²) | measured (m/s²) | ± s.e. | eq. 4 (m/s²) | exact (m/s²) |")?;
    writeln!(out, "|---|---|---|---|---|---|---|---|")?;
    let mut eq4 = Vec::new();
    for (i, case) in altifuse_stages::sim::analysis::eq4_cases(200_000)
        .into_iter()
        .enumerate()
    {
        let c = altifuse_stages::sim::analysis::eq4(case, 100 + i as u64);
        writeln!(
            out,
            "| {:.2} | {:.3} | {:.0} | {:+.4} | {:+.5} | {:.5} | {:+.5} | {:+.5} |",
            case.tilt_error_rad.to_degrees(),
            case.bias_mps2,
            case.bias_angle_rad.to_degrees(),
            case.delta_g_mps2,
            c.measured_mps2,
            c.standard_error_mps2,
            c.eq4_mps2,
            c.exact_mps2
        )?;
        eq4.push(serde_json::json!({"tilt_deg": case.tilt_error_rad.to_degrees(), "bias_mps2": case.bias_mps2,
            "measured_mps2": c.measured_mps2, "eq4_mps2": c.eq4_mps2, "standard_error_mps2": c.standard_error_mps2}));
    }
    writeln!(
        out,
        "\n(accuracy run took {:.0} s)",
        t0.elapsed().as_secs_f64()
    )?;
    if let Some(p) = &args.json {
        let walk: Vec<_> = rw
            .points
            .iter()
            .map(|p| serde_json::json!({"t_s": p.t_s, "empirical_std_m": p.empirical_std_m, "predicted_std_m": p.predicted_std_m}))
            .collect();
        let j = serde_json::json!({ "rows": rows,
            "replay_imu_samples_per_s": tp.map(|t| t.wall_per_s),
            "replay_imu_samples_per_cpu_s": tp.map(|t| t.cpu_per_s),
            "replay_throughput": tp,
            "random_walk": walk, "eq4": eq4, "steps": steps_rows, "steps_smoothed": steps_smoothed, "budget": budget });
        std::fs::write(p, serde_json::to_string_pretty(&j)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}
