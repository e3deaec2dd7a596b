//! `altifuse-bench real`: the estimator on the real recordings in ../shared/data.
//!
//! None of them has a reference barometer or surveyed heights, so what they
//! show is floor consistency (IPIN landmarks), start = end (phyphox), and
//! agreement with Apple's own fused altitude (CoreMotion).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use altifuse::plot::{self, Line, Panel};
use altifuse_pipeline::events::{EventKind, EventMode};
use altifuse_pipeline::import::{self, coremotion, Format};
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::wire::HeightEstimate;
use altifuse_pipeline::Config;
use altifuse_stages::estimator::smooth_records;
use altifuse_stages::eval;
use altifuse_stages::steps::StepConfig;
use altifuse_stages::Estimator;
use anyhow::Context;
use serde::Serialize;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The shared data folder.
    #[arg(long, default_value = "../shared/data")]
    pub data: PathBuf,
    /// Where to write the plots (PNG).
    #[arg(long, default_value = "docs/img")]
    pub plots: PathBuf,
    /// Write every figure as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Run the estimator with this configuration instead of the built-in
    /// defaults (the same file `altifuse --config` takes).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

pub const IPIN_TRIALS: [&str; 4] = [
    "T51r2_stairs_mezzanine_S7.txt",
    "T52r1_stairs_S7.txt",
    "T53r1_elevator_A5.txt",
    "T21r1_flat_S7.txt",
];

/// A run of the default estimator over imported records.
pub struct Run {
    pub t: Vec<f64>,
    pub h: Vec<f64>,
    /// The same estimator smoothed offline (`replay --smooth`), at `t`.
    pub h_smoothed: Vec<f64>,
    pub non_finite: usize,
    /// Barometer-only height (1 s trailing moving average): (t, h).
    pub baro: (Vec<f64>, Vec<f64>),
    /// The same with a centred 1 s average (non-causal, like the smoothed height).
    pub baro_centred: (Vec<f64>, Vec<f64>),
    pub check: SelfCheck,
}

pub use altifuse::check::{SelfCheck, DELAY_SCAN_S};

pub fn run_estimator(records: &[Record], cfg: &Config) -> Run {
    let mut est = Estimator::new(cfg);
    let mut e = HeightEstimate::default();
    let (mut t, mut h) = (Vec::new(), Vec::new());
    let mut non_finite = 0;
    let mut rest = Vec::new();
    for r in records {
        if est.push(r, &mut e) {
            rest.push(e.stationary());
            let fields = [
                e.height_m,
                e.velocity_mps,
                e.height_std_m,
                e.accel_bias_mps2,
            ];
            if fields.iter().any(|v| !v.is_finite()) {
                non_finite += 1;
            }
            t.push(e.header.sensor_time_s);
            h.push(e.height_m);
        }
    }
    let baro = eval::baro_only(records, &cfg.barometer, 1.0, eval::Window::Trailing);
    // relative to the start, like the fused height
    let b0 = baro.1.first().copied().unwrap_or(0.0);
    let baro = (baro.0, baro.1.iter().map(|v| v - b0).collect());
    let centred = eval::baro_only(records, &cfg.barometer, 1.0, eval::Window::Centred);
    let c0 = centred.1.first().copied().unwrap_or(0.0);
    let baro_centred = (centred.0, centred.1.iter().map(|v| v - c0).collect());
    let h_smoothed = smooth_records(records, cfg)
        .iter()
        .map(|e| e.height_m)
        .collect();
    let check = SelfCheck::of_run(records, cfg, &est, &t, &rest);
    Run {
        t,
        h,
        h_smoothed,
        non_finite,
        baro,
        baro_centred,
        check,
    }
}

/// Per-floor statistics of the heights at the landmarks.
#[derive(Debug, Clone, Serialize)]
pub struct FloorStats {
    pub floor: i32,
    pub visits: usize,
    /// max − min of the heights at this floor's landmarks, m.
    pub spread_m: f64,
    pub baro_spread_m: f64,
    /// Mean height relative to floor 0's mean, m.
    pub rel_height_m: f64,
    pub baro_rel_height_m: f64,
    /// The spread's excess over barometer-only (fused − baro, m) when every
    /// landmark time is shifted by the same δ in [−1, 1] s (steps of 0.1 s,
    /// [`SHIFTS`] of them): its least and largest value, and at how many
    /// shifts it is over the 0.05 m that #5 allows. A POSI landmark is a tap
    /// while walking, so its time is uncertain by some tenths of a second.
    pub shifted_excess_min_m: f64,
    pub shifted_excess_max_m: f64,
    pub shifts_over_target: usize,
    /// The same for the estimate smoothed offline (`replay --smooth`),
    /// beside barometer-only with a centred 1 s average: both see the
    /// barometer after the landmark as well as before it, and the spread
    /// depends on that (the trailing average lags a walker by 0.5 s).
    pub smoothed_spread_m: f64,
    pub baro_centred_spread_m: f64,
    pub smoothed_shifted_excess_min_m: f64,
    pub smoothed_shifted_excess_max_m: f64,
    pub smoothed_shifts_over_target: usize,
}

/// Landmark time shifts tried (δ = −1.0, −0.9, …, +1.0 s).
pub const SHIFTS: usize = 21;
/// How much larger than barometer-only a floor's spread may be (#5).
pub const SPREAD_EXCESS_TARGET_M: f64 = 0.05;

#[derive(Debug, Clone, Serialize)]
pub struct IpinResult {
    pub trial: String,
    pub landmarks: usize,
    /// Landmarks whose estimated height is nearest their own floor's level
    /// (levels = the height at the first visit of each floor).
    pub assigned_right: usize,
    pub baro_assigned_right: usize,
    pub floors: Vec<FloorStats>,
    pub non_finite: usize,
    pub duration_s: f64,
    pub self_check: SelfCheck,
}

fn floor_table(lm: &[(f64, i32)], at: impl Fn(f64) -> f64) -> (usize, BTreeMap<i32, Vec<f64>>) {
    let mut by_floor: BTreeMap<i32, Vec<f64>> = BTreeMap::new();
    let mut level: BTreeMap<i32, f64> = BTreeMap::new();
    let heights: Vec<(i32, f64)> = lm.iter().map(|&(t, f)| (f, at(t))).collect();
    for &(f, h) in &heights {
        level.entry(f).or_insert(h);
        by_floor.entry(f).or_default().push(h);
    }
    let right = heights
        .iter()
        .filter(|&&(f, h)| {
            let nearest = level
                .iter()
                .min_by(|a, b| (a.1 - h).abs().total_cmp(&(b.1 - h).abs()))
                .map(|(k, _)| *k);
            nearest == Some(f)
        })
        .count();
    (right, by_floor)
}

fn spread(v: &[f64]) -> f64 {
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    hi - lo
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Each floor's spread minus barometer-only's, with every landmark time
/// shifted by the same δ, for each of the [`SHIFTS`] shifts.
fn shifted_excess(
    lm: &[(f64, i32)],
    fused_at: &dyn Fn(f64) -> f64,
    baro_at: &dyn Fn(f64) -> f64,
) -> BTreeMap<i32, Vec<f64>> {
    let mut shifted: BTreeMap<i32, Vec<f64>> = BTreeMap::new();
    for k in 0..SHIFTS {
        let d = (k as f64 - (SHIFTS / 2) as f64) * 0.1;
        let at = |f: &dyn Fn(f64) -> f64| {
            let mut m: BTreeMap<i32, Vec<f64>> = BTreeMap::new();
            for &(t, fl) in lm {
                m.entry(fl).or_default().push(f(t + d));
            }
            m
        };
        let (fs, bs) = (at(fused_at), at(baro_at));
        for (fl, v) in &fs {
            shifted
                .entry(*fl)
                .or_default()
                .push(spread(v) - spread(&bs[fl]));
        }
    }
    shifted
}

pub fn ipin(path: &Path, cfg: &Config, plot_to: Option<&Path>) -> anyhow::Result<IpinResult> {
    let imported = import::import(Format::Ipin, path)?;
    let recs = &imported.records;
    let run = run_estimator(recs, cfg);
    let lm: Vec<(f64, i32)> = recs
        .iter()
        .filter_map(|r| match r {
            Record::Landmark(l) => Some((l.t_s, l.floor)),
            _ => None,
        })
        .collect();
    let fused_at = |t: f64| eval::interp(&run.t, &run.h, t).unwrap_or(f64::NAN);
    let baro_at = |t: f64| eval::interp(&run.baro.0, &run.baro.1, t).unwrap_or(f64::NAN);
    let (right, fused) = floor_table(&lm, fused_at);
    let (baro_right, baro) = floor_table(&lm, baro_at);
    let smoothed_at = |t: f64| eval::interp(&run.t, &run.h_smoothed, t).unwrap_or(f64::NAN);
    let (_, smoothed) = floor_table(&lm, smoothed_at);
    let centred_at =
        |t: f64| eval::interp(&run.baro_centred.0, &run.baro_centred.1, t).unwrap_or(f64::NAN);
    let (_, centred) = floor_table(&lm, centred_at);
    let f0 = fused.get(&0).map(|v| mean(v));
    let b0 = baro.get(&0).map(|v| mean(v));
    let shifted = shifted_excess(&lm, &fused_at, &baro_at);
    let smoothed_shifted = shifted_excess(&lm, &smoothed_at, &centred_at);
    let range = |ex: &[f64]| {
        (
            ex.iter().copied().fold(f64::INFINITY, f64::min),
            ex.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            ex.iter().filter(|&&e| e > SPREAD_EXCESS_TARGET_M).count(),
        )
    };
    let floors = fused
        .iter()
        .map(|(&f, v)| {
            let bv = &baro[&f];
            let (lo, hi, over) = range(&shifted[&f]);
            let (s_lo, s_hi, s_over) = range(&smoothed_shifted[&f]);
            FloorStats {
                floor: f,
                visits: v.len(),
                spread_m: spread(v),
                baro_spread_m: spread(bv),
                rel_height_m: f0.map_or(f64::NAN, |z| mean(v) - z),
                baro_rel_height_m: b0.map_or(f64::NAN, |z| mean(bv) - z),
                shifted_excess_min_m: lo,
                shifted_excess_max_m: hi,
                shifts_over_target: over,
                smoothed_spread_m: spread(&smoothed[&f]),
                baro_centred_spread_m: spread(&centred[&f]),
                smoothed_shifted_excess_min_m: s_lo,
                smoothed_shifted_excess_max_m: s_hi,
                smoothed_shifts_over_target: s_over,
            }
        })
        .collect();
    let name = path
        .file_name()
        .unwrap_or_default()
        .to_string_lossy()
        .to_string();
    if let Some(dir) = plot_to {
        let lt: Vec<f64> = lm.iter().map(|l| l.0).collect();
        let lh: Vec<f64> = lm.iter().map(|l| fused_at(l.0)).collect();
        plot::plot_panels(
            &dir.join(format!("real_{}.png", name.trim_end_matches(".txt"))),
            &format!("{name}: fused height, barometer only, and the height at each POSI landmark"),
            &[Panel {
                y_label: "height (m)",
                lines: vec![
                    Line {
                        label: "barometer only (1 s trailing MA)",
                        t: &run.baro.0,
                        v: &run.baro.1,
                        color: plot::BARO,
                    },
                    Line {
                        label: "fused",
                        t: &run.t,
                        v: &run.h,
                        color: plot::FUSED,
                    },
                    Line {
                        label: "smoothed offline (replay --smooth)",
                        t: &run.t,
                        v: &run.h_smoothed,
                        color: plot::SMOOTHED,
                    },
                    Line {
                        label: "at landmarks",
                        t: &lt,
                        v: &lh,
                        color: plot::OTHER,
                    },
                ],
            }],
        )?;
    }
    Ok(IpinResult {
        trial: name,
        landmarks: lm.len(),
        assigned_right: right,
        baro_assigned_right: baro_right,
        floors,
        non_finite: run.non_finite,
        duration_s: run.t.last().copied().unwrap_or(0.0) - run.t.first().copied().unwrap_or(0.0),
        self_check: run.check,
    })
}

#[derive(Debug, Clone, Serialize)]
pub struct PhyphoxResult {
    /// Height at the end minus at the start (means over 5 s), m.
    pub end_minus_start_m: f64,
    pub baro_end_minus_start_m: f64,
    /// Mean height over 95–110 s minus the start, m (the storey down).
    pub storey_m: f64,
    pub baro_storey_m: f64,
    /// The same two, smoothed offline (`replay --smooth`).
    pub smoothed_end_minus_start_m: f64,
    pub smoothed_storey_m: f64,
    pub non_finite: usize,
    pub self_check: SelfCheck,
}

fn window_mean(t: &[f64], v: &[f64], a: f64, b: f64) -> f64 {
    let w: Vec<f64> = t
        .iter()
        .zip(v)
        .filter(|(x, _)| **x >= a && **x <= b)
        .map(|(_, y)| *y)
        .collect();
    mean(&w)
}

pub fn phyphox(dir: &Path, cfg: &Config, plot_to: Option<&Path>) -> anyhow::Result<PhyphoxResult> {
    let imported = import::import(Format::Phyphox, dir)?;
    let run = run_estimator(&imported.records, cfg);
    let (t0, t1) = (run.t[0], *run.t.last().context("no estimates")?);
    let (s0, s1) = (t0 + 5.0, t0 + 10.0);
    let (e0, e1) = (t1 - 5.0, t1);
    let f = |t: &[f64], v: &[f64]| {
        let start = window_mean(t, v, s0, s1);
        (
            window_mean(t, v, e0, e1) - start,
            window_mean(t, v, 95.0, 110.0) - start,
        )
    };
    let (fe, fs) = f(&run.t, &run.h);
    let (se, ss) = f(&run.t, &run.h_smoothed);
    let (be, bs) = f(&run.baro.0, &run.baro.1);
    if let Some(d) = plot_to {
        plot::plot_panels(
            &d.join("real_phyphox.png"),
            "phyphox iPhone 13 mini: one storey down and back (no quaternion: attitude filter)",
            &[Panel {
                y_label: "height (m)",
                lines: vec![
                    Line {
                        label: "barometer only (1 s trailing MA)",
                        t: &run.baro.0,
                        v: &run.baro.1,
                        color: plot::BARO,
                    },
                    Line {
                        label: "fused",
                        t: &run.t,
                        v: &run.h,
                        color: plot::FUSED,
                    },
                    Line {
                        label: "smoothed offline (replay --smooth)",
                        t: &run.t,
                        v: &run.h_smoothed,
                        color: plot::SMOOTHED,
                    },
                ],
            }],
        )?;
    }
    Ok(PhyphoxResult {
        end_minus_start_m: fe,
        baro_end_minus_start_m: be,
        storey_m: fs,
        baro_storey_m: bs,
        smoothed_end_minus_start_m: se,
        smoothed_storey_m: ss,
        non_finite: run.non_finite,
        self_check: run.check,
    })
}

#[derive(Debug, Clone, Serialize)]
pub struct CoremotionResult {
    pub episode: String,
    /// RMS of (ours − Apple's relativeAltitude) after removing the mean, m.
    pub rms_vs_apple_m: f64,
    pub baro_rms_vs_apple_m: f64,
    /// The same, smoothed offline (`replay --smooth`).
    pub smoothed_rms_vs_apple_m: f64,
    /// Height change over the episode: ours and Apple's, m.
    pub net_m: f64,
    pub apple_net_m: f64,
    pub non_finite: usize,
    /// The step classifier on the whole episode (default config): its
    /// transits as "mode ±rise", and steps up / down / level.
    pub transits: Vec<String>,
    pub steps_up_down_level: [u32; 3],
    pub self_check: SelfCheck,
    /// The largest change of our height between two neighbouring estimates
    /// (0.1 s apart), m: a late barometer taken as current makes the height
    /// jump at its samples.
    pub largest_jump_m: f64,
    /// The same with `filter.baro_delay_s` = [`COREMOTION_BARO_DELAY_S`]: …
    pub delayed_largest_jump_m: f64,
    /// … its RMS difference to Apple's relativeAltitude moved that much
    /// earlier (Apple's is as late as the barometer it comes from), m …
    pub delayed_rms_vs_apple_moved_m: f64,
    /// … and the undelayed filter's against the same, m.
    pub rms_vs_apple_moved_m: f64,
    /// Its barometer innovations' mean NIS in motion.
    pub delayed_nis_moving: Option<f64>,
}

/// How late CoreMotion's barometer is, s (the delay scan's lowest NIS on
/// the lift episodes): the episodes are run with `filter.baro_delay_s` set
/// to it too.
pub const COREMOTION_BARO_DELAY_S: f64 = 3.0;

/// The real-time estimator alone over `records`: its heights and NIS.
struct Fused {
    t: Vec<f64>,
    h: Vec<f64>,
    nis_moving: Option<f64>,
}

fn fused_only(records: &[Record], cfg: &Config) -> Fused {
    let mut est = Estimator::new(cfg);
    let mut e = HeightEstimate::default();
    let (mut t, mut h) = (Vec::new(), Vec::new());
    for r in records {
        if est.push(r, &mut e) {
            t.push(e.header.sensor_time_s);
            h.push(e.height_m);
        }
    }
    Fused {
        t,
        h,
        nis_moving: est.fuse.consistency().mean_nis_moving(),
    }
}

/// The largest change between neighbouring values.
fn largest_jump(h: &[f64]) -> f64 {
    h.windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(0.0, f64::max)
}

pub fn coremotion_episode(
    folder: &Path,
    name: &str,
    cfg: &Config,
    plot_to: Option<&Path>,
) -> anyhow::Result<CoremotionResult> {
    let prefix = folder.join(name);
    let imported = coremotion::import(&prefix)?;
    let run = run_estimator(&imported.records, cfg);
    let apple = coremotion::altimeter(&prefix)?;
    let at: Vec<f64> = apple.iter().map(|a| a.0).collect();
    let ah: Vec<f64> = apple.iter().map(|a| a.1).collect();
    let diff_rms_to = |at: &[f64], t: &[f64], h: &[f64]| {
        let d: Vec<f64> = at
            .iter()
            .zip(&ah)
            .filter(|(x, _)| **x >= t[0] && **x <= t[t.len() - 1])
            .map(|(x, y)| eval::interp(t, h, *x).unwrap_or(f64::NAN) - y)
            .collect();
        let m = mean(&d);
        (d.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / d.len().max(1) as f64).sqrt()
    };
    let diff_rms = |t: &[f64], h: &[f64]| diff_rms_to(&at, t, h);
    let rms = diff_rms(&run.t, &run.h);
    let mut late_cfg = cfg.clone();
    late_cfg.filter.baro_delay_s = COREMOTION_BARO_DELAY_S;
    let late = fused_only(&imported.records, &late_cfg);
    let at_moved: Vec<f64> = at.iter().map(|x| x - COREMOTION_BARO_DELAY_S).collect();
    let brms = diff_rms(&run.baro.0, &run.baro.1);
    let srms = diff_rms(&run.t, &run.h_smoothed);
    let (events, _) = crate::steps::run_chain(&imported.records, &StepConfig::default())?;
    let mut transits = Vec::new();
    let mut steps = [0u32; 3];
    for e in &events {
        match e.mode() {
            Some(m) if m.kind() == EventKind::Transit => {
                transits.push(format!("{} {:+.1}", m.name(), e.rise_m))
            }
            Some(EventMode::Up) => steps[0] += 1,
            Some(EventMode::Down) => steps[1] += 1,
            Some(EventMode::Level) => steps[2] += 1,
            _ => {}
        }
    }
    if let Some(d) = plot_to {
        // Apple's altitude starts at 0 with the episode; put ours on its origin
        let off = eval::interp(&run.t, &run.h, at[0]).unwrap_or(0.0) - ah[0];
        let h: Vec<f64> = run.h.iter().map(|v| v - off).collect();
        let soff = eval::interp(&run.t, &run.h_smoothed, at[0]).unwrap_or(0.0) - ah[0];
        let sh: Vec<f64> = run.h_smoothed.iter().map(|v| v - soff).collect();
        let boff = eval::interp(&run.baro.0, &run.baro.1, at[0]).unwrap_or(0.0) - ah[0];
        let bh: Vec<f64> = run.baro.1.iter().map(|v| v - boff).collect();
        let t0 = at[0];
        let rel = |t: &[f64]| t.iter().map(|x| x - t0).collect::<Vec<f64>>();
        // ours only where the barometer file has data (it stops early in every episode)
        let t_end = at[at.len() - 1];
        let n = run.t.partition_point(|&x| x <= t_end);
        let (tt, bt, att) = (rel(&run.t[..n]), rel(&run.baro.0), rel(&at));
        let (h, sh) = (&h[..n], &sh[..n]);
        let loff = eval::interp(&late.t, &late.h, at[0]).unwrap_or(0.0) - ah[0];
        let ln = late.t.partition_point(|&x| x <= t_end);
        let lh: Vec<f64> = late.h[..ln].iter().map(|v| v - loff).collect();
        let (lt, lh) = (rel(&late.t[..ln]), &lh[..]);
        let att_moved = rel(&at_moved);
        plot::plot_panels(
            &d.join(format!("real_coremotion_{name}.png")),
            &format!("CoreMotion {name} (10 Hz IMU): ours vs Apple CMAltimeter relativeAltitude"),
            &[
                Panel {
                    y_label: "height (m)",
                    lines: vec![
                        Line {
                            label: "barometer only (1 s trailing MA)",
                            t: &bt,
                            v: &bh,
                            color: plot::BARO,
                        },
                        Line {
                            label: "Apple relativeAltitude",
                            t: &att,
                            v: &ah,
                            color: plot::TRUTH,
                        },
                        Line {
                            label: "fused (ours)",
                            t: &tt,
                            v: h,
                            color: plot::FUSED,
                        },
                        Line {
                            label: "smoothed offline (ours, replay --smooth)",
                            t: &tt,
                            v: sh,
                            color: plot::SMOOTHED,
                        },
                    ],
                },
                Panel {
                    y_label: "barometer delay set (m)",
                    lines: vec![
                        Line {
                            label: "Apple relativeAltitude, 3 s earlier",
                            t: &att_moved,
                            v: &ah,
                            color: plot::TRUTH,
                        },
                        Line {
                            label: "fused, filter.baro_delay_s = 3 (ours)",
                            t: &lt,
                            v: lh,
                            color: plot::DELAYED,
                        },
                    ],
                },
            ],
        )?;
    }
    Ok(CoremotionResult {
        episode: name.into(),
        rms_vs_apple_m: rms,
        baro_rms_vs_apple_m: brms,
        smoothed_rms_vs_apple_m: srms,
        // over the span the barometer file covers (it stops early in every episode)
        net_m: eval::interp(&run.t, &run.h, at[at.len() - 1]).unwrap_or(f64::NAN)
            - eval::interp(&run.t, &run.h, at[0]).unwrap_or(f64::NAN),
        apple_net_m: ah.last().copied().unwrap_or(0.0) - ah[0],
        non_finite: run.non_finite,
        transits,
        steps_up_down_level: steps,
        largest_jump_m: largest_jump(&run.h),
        delayed_largest_jump_m: largest_jump(&late.h),
        delayed_rms_vs_apple_moved_m: diff_rms_to(&at_moved, &late.t, &late.h),
        rms_vs_apple_moved_m: diff_rms_to(&at_moved, &run.t, &run.h),
        delayed_nis_moving: late.nis_moving,
        self_check: run.check,
    })
}

/// One table row per IPIN trial: its floors, each as `cell` writes it.
fn floor_rows(
    out: &mut impl Write,
    results: &[IpinResult],
    cell: impl Fn(&FloorStats) -> String,
) -> std::io::Result<()> {
    for r in results {
        let floors: Vec<String> = r.floors.iter().map(&cell).collect();
        writeln!(out, "| {} | {} |", r.trial, floors.join("; "))?;
    }
    Ok(())
}

fn self_check_row(name: &str, c: &SelfCheck) -> String {
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
    let allan: Vec<String> = c
        .baro_allan_at_rest
        .iter()
        .map(|(tau, m, w)| format!("{tau} s: {m:.3} / {w:.3}"))
        .collect();
    let delay = match (
        c.baro_delay_scan.first(),
        c.baro_delay_scan.iter().min_by(|a, b| a.1.total_cmp(&b.1)),
    ) {
        (Some(&(_, at0)), Some(&(tau, best))) => format!("{tau} s: {best:.1} (0 s: {at0:.1})"),
        _ => "-".to_string(),
    };
    format!(
        "| {name} | {} / {} | {:.3}, {:.1} | {:.0} | {} | {delay} |",
        opt(c.nis_moving),
        opt(c.nis_at_rest),
        c.baro_white_std_m,
        c.baro_rate_hz,
        c.rest_s,
        if allan.is_empty() {
            "-".to_string()
        } else {
            allan.join("; ")
        }
    )
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = match &args.config {
        Some(p) => Config::load(Some(p))?.0,
        None => Config::default(),
    };
    if !args.data.is_dir() {
        anyhow::bail!(
            "data folder {} not found (run from the repository root)",
            args.data.display()
        );
    }
    std::fs::create_dir_all(&args.plots)
        .with_context(|| format!("cannot create {}", args.plots.display()))?;
    let plots = Some(args.plots.as_path());
    let mut out = std::io::stdout().lock();
    let mut ipin_results = Vec::new();
    writeln!(out, "IPIN 2023 trials (phone in the hand; no reference barometer): height at each POSI landmark.")?;
    writeln!(out, "| trial | landmarks on their true floor (fused / baro only) | floor: visits, spread fused / baro only (m), height vs floor 0 fused / baro only (m) | non-finite |")?;
    writeln!(out, "|---|---|---|---|")?;
    for trial in IPIN_TRIALS {
        let r = ipin(&args.data.join("ipin2023").join(trial), &cfg, plots)
            .with_context(|| format!("IPIN trial {trial}"))?;
        let floors: Vec<String> = r
            .floors
            .iter()
            .map(|f| {
                format!(
                    "{}: {}×, {:.2} / {:.2}, {:+.2} / {:+.2}",
                    f.floor,
                    f.visits,
                    f.spread_m,
                    f.baro_spread_m,
                    f.rel_height_m,
                    f.baro_rel_height_m
                )
            })
            .collect();
        writeln!(
            out,
            "| {} | {}/{} / {}/{} | {} | {} |",
            r.trial,
            r.assigned_right,
            r.landmarks,
            r.baro_assigned_right,
            r.landmarks,
            floors.join("; "),
            r.non_finite
        )?;
        ipin_results.push(r);
    }
    writeln!(
        out,
        "\nEach floor's spread beyond barometer-only (fused − baro, m; target ≤ {SPREAD_EXCESS_TARGET_M}), at the landmark times and with all of them shifted by the same δ in [−1, 1] s (a landmark is a tap while walking):"
    )?;
    writeln!(out, "| trial | floor: excess at the landmark times; over all {SHIFTS} shifts min … max, shifts over the target |")?;
    writeln!(out, "|---|---|")?;
    floor_rows(&mut out, &ipin_results, |f| {
        format!(
            "{}: {:+.2}; {:+.2} … {:+.2}, {}/{SHIFTS}",
            f.floor,
            f.spread_m - f.baro_spread_m,
            f.shifted_excess_min_m,
            f.shifted_excess_max_m,
            f.shifts_over_target
        )
    })?;
    writeln!(
        out,
        "\nThe same, smoothed offline (`altifuse replay --smooth`: each height from the barometer before and after it), beside barometer-only with a centred 1 s average (which also sees both sides):"
    )?;
    writeln!(out, "| trial | floor: spread smoothed / baro only centred (m), excess at the landmark times; over all {SHIFTS} shifts min … max, shifts over the target |")?;
    writeln!(out, "|---|---|")?;
    floor_rows(&mut out, &ipin_results, |f| {
        format!(
            "{}: {:.2} / {:.2}, {:+.2}; {:+.2} … {:+.2}, {}/{SHIFTS}",
            f.floor,
            f.smoothed_spread_m,
            f.baro_centred_spread_m,
            f.smoothed_spread_m - f.baro_centred_spread_m,
            f.smoothed_shifted_excess_min_m,
            f.smoothed_shifted_excess_max_m,
            f.smoothed_shifts_over_target
        )
    })?;
    let ph = phyphox(&args.data.join("phyphox-iphone"), &cfg, plots)?;
    writeln!(
        out,
        "\nphyphox iPhone 13 mini: end − start {:+.2} m (baro only {:+.2} m, smoothed {:+.2} m); storey (95–110 s vs start) {:+.2} m (baro only {:+.2} m, smoothed {:+.2} m); non-finite {}",
        ph.end_minus_start_m, ph.baro_end_minus_start_m, ph.smoothed_end_minus_start_m, ph.storey_m, ph.baro_storey_m, ph.smoothed_storey_m, ph.non_finite
    )?;
    let folder = args.data.join("coremotion-iphone");
    let episodes = coremotion::episodes(&folder.join("episodes.csv"))?;
    writeln!(out, "\nCoreMotion iPhone (10 Hz IMU, ~0.7 Hz barometer): ours vs Apple CMAltimeter relativeAltitude.")?;
    writeln!(out, "| episode | RMS difference fused / baro only / smoothed (m) | net height change ours / Apple (m) | non-finite | step classifier: transits (m); steps up/down/level |")?;
    writeln!(out, "|---|---|---|---|---|")?;
    let mut cm = Vec::new();
    for ep in &episodes {
        let r = coremotion_episode(&folder, &ep.name, &cfg, plots)
            .with_context(|| format!("CoreMotion episode {}", ep.name))?;
        writeln!(
            out,
            "| {} | {:.2} / {:.2} / {:.2} | {:+.2} / {:+.2} | {} | {}; {}/{}/{} |",
            r.episode,
            r.rms_vs_apple_m,
            r.baro_rms_vs_apple_m,
            r.smoothed_rms_vs_apple_m,
            r.net_m,
            r.apple_net_m,
            r.non_finite,
            if r.transits.is_empty() {
                "none".to_string()
            } else {
                r.transits.join(", ")
            },
            r.steps_up_down_level[0],
            r.steps_up_down_level[1],
            r.steps_up_down_level[2]
        )?;
        cm.push(r);
    }
    writeln!(out, "\nThe same episodes with the barometer's delay set (`filter.baro_delay_s = {COREMOTION_BARO_DELAY_S}`, the delay scan's best below): the filter runs that far behind and each estimate is carried forward to the newest IMU sample. Apple's altitude is as late as the barometer it comes from, so it is compared moved {COREMOTION_BARO_DELAY_S} s earlier.")?;
    writeln!(out, "| episode | largest height change between neighbouring estimates: late samples taken as current / delay set (m) | RMS difference to Apple's altitude moved earlier: as current / delay set (m) | NIS in motion: as current / delay set |")?;
    writeln!(out, "|---|---|---|---|")?;
    for r in &cm {
        let nis = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1}"));
        writeln!(
            out,
            "| {} | {:.2} / {:.2} | {:.2} / {:.2} | {} / {} |",
            r.episode,
            r.largest_jump_m,
            r.delayed_largest_jump_m,
            r.rms_vs_apple_moved_m,
            r.delayed_rms_vs_apple_moved_m,
            nis(r.self_check.nis_moving),
            nis(r.delayed_nis_moving)
        )?;
    }
    writeln!(out, "\nThe filter's check of its noise model (barometer innovations' NIS: 1 when it fits; the barometer's Allan deviation at rest beside white noise of the std the filter estimated; the barometer's times moved earlier by τ, the τ of {:?} s where the mean NIS is lowest).", DELAY_SCAN_S)?;
    writeln!(out, "| recording | NIS in motion / at rest | barometer white std (m), rate (Hz) | rest (s) | Allan deviation at rest, τ: measured / white (m) | barometer earlier by τ: lowest mean NIS (at 0 s) |")?;
    writeln!(out, "|---|---|---|---|---|---|")?;
    let rows = ipin_results
        .iter()
        .map(|r| (r.trial.trim_end_matches(".txt").to_string(), &r.self_check))
        .chain(std::iter::once(("phyphox".to_string(), &ph.self_check)))
        .chain(
            cm.iter()
                .map(|r| (format!("coremotion {}", r.episode), &r.self_check)),
        );
    for (name, c) in rows {
        writeln!(out, "{}", self_check_row(&name, c))?;
    }
    writeln!(out, "\nplots in {}", args.plots.display())?;
    if let Some(p) = &args.json {
        let j = serde_json::json!({"ipin": ipin_results, "phyphox": ph, "coremotion": cm});
        std::fs::write(p, serde_json::to_string_pretty(&j)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}
