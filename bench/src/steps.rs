//! The step classifier's figures for `altifuse-bench accuracy` (issue 6):
//! per scenario × sensor × seed, through the whole chain (`Estimator`),
//! against the simulator's truth (heights and the `step,t,rise_m` rows).
//!
//! The truth's floor changes are found from the truth height alone: where
//! its 1 s means climb or fall faster than 0.08 m/s (pauses of under 5 s in
//! the same direction, landings, joined) by more than 1.5 m in all, from a
//! level held for 3 s to another; stairs when the truth has stair steps in
//! it, elevator otherwise. Squats, sitting down and a device lifted by hand
//! are none.

use std::io::Write;

use altifuse_pipeline::events::{EventKind, EventMode, StepEvent};
use altifuse_pipeline::recording::Record;
use altifuse_pipeline::wire::HeightEstimate;
use altifuse_pipeline::Config;
use altifuse_stages::estimator::smooth_records;
use altifuse_stages::sim::{Scenario, SensorKind, SimSpec, Simulator};
use altifuse_stages::steps::{StepClassifier, StepConfig};
use altifuse_stages::Estimator;
use serde::Serialize;

/// The paper's staircase (experiment 2): 2 × 10 steps of 0.171 m.
pub const STAIRS_RISE_M: f64 = 3.42;
/// Truth movement: speed of the 1 s means, shortest pause that ends it, smallest change.
const MOVE_SPEED_MPS: f64 = 0.08;
const MOVE_PAUSE_S: f64 = 5.0;
const MOVE_MIN_M: f64 = 1.5;
/// ... between two floors: the height stays within this for this long
/// before and after (a device lifted to the floor and up is no floor change).
const REST_S: f64 = 3.0;
const REST_RANGE_M: f64 = 0.3;
/// A transit matches a truth movement it overlaps with this much slack, s.
const MATCH_SLACK_S: f64 = 3.0;

#[derive(Debug, Clone, Serialize)]
pub struct StepsRow {
    pub scenario: String,
    pub sensor: String,
    pub seed: u64,
    pub steps_up: u32,
    pub steps_up_truth: u32,
    pub steps_down: u32,
    pub steps_down_truth: u32,
    pub steps_level: u32,
    /// Both counts within ±1 of the truth.
    pub counts_within_1: bool,
    /// Truth vertical movements (floor changes) and those found as a
    /// transit of the right mode and direction.
    pub moves_truth: u32,
    pub moves_found: u32,
    /// Stairs / elevator transits matching no movement, or a second one
    /// matching the same movement (a split).
    pub transits_invented: u32,
    /// (mode, rise) of every stairs / elevator transit.
    pub transits: Vec<(String, f64)>,
    /// `other` transits (squats, sitting down, the device lifted by hand).
    pub transits_other: u32,
    /// Worst |reported − truth| height change of a matched transit, m.
    pub worst_height_error_m: f64,
    /// The same for the fused height's change over the same windows: the
    /// estimator's part of the error.
    pub worst_fused_error_m: f64,
    /// Stairs: steps and floor changes reported during the squats.
    pub squat_steps: Option<u32>,
    pub squat_floor_changes: Option<u32>,
}

/// (t, height) samples.
type Series = Vec<(f64, f64)>;

/// Runs records through the chain and the classifier (floor height set for
/// the stairs, so that floor changes are counted).
pub fn run_chain(
    records: &[Record],
    step_cfg: &StepConfig,
) -> anyhow::Result<(Vec<StepEvent>, Series)> {
    run_chain_with(records, step_cfg, false)
}

/// [`run_chain`], the classifier reading the estimate smoothed offline
/// (`replay --smooth --events`) when `smooth`.
pub fn run_chain_with(
    records: &[Record],
    step_cfg: &StepConfig,
    smooth: bool,
) -> anyhow::Result<(Vec<StepEvent>, Series)> {
    let cfg = Config::default();
    let mut est = Estimator::new(&cfg);
    let mut steps = StepClassifier::new(step_cfg).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut out = HeightEstimate::default();
    let mut events = Vec::new();
    let mut fused = Vec::new();
    // the vertical acceleration of each IMU sample does not depend on the fusion
    let mut pairs = Vec::new();
    for r in records {
        if est.push(r, &mut out) {
            pairs.push((out, *est.last_vertical()));
        }
    }
    if smooth {
        let smoothed = smooth_records(records, &cfg);
        anyhow::ensure!(
            smoothed.len() == pairs.len(),
            "smoothed estimates do not match"
        );
        for (p, s) in pairs.iter_mut().zip(smoothed) {
            p.0 = s;
        }
    }
    for (e, v) in &pairs {
        fused.push((e.header.sensor_time_s, e.height_m));
        steps.push(e, v, &mut |ev| events.push(*ev));
    }
    steps.finish(&mut |e| events.push(*e));
    Ok((events, fused))
}

fn mean_over(series: &[(f64, f64)], a: f64, b: f64) -> f64 {
    let (mut s, mut n) = (0.0, 0.0);
    for &(t, h) in series {
        if t >= a && t <= b {
            s += h;
            n += 1.0;
        }
    }
    if n > 0.0 {
        s / n
    } else {
        f64::NAN
    }
}

fn range_over(series: &[(f64, f64)], a: f64, b: f64) -> f64 {
    let (lo, hi) = series
        .iter()
        .filter(|x| x.0 >= a && x.0 <= b)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(x.1), hi.max(x.1))
        });
    hi - lo
}

/// The change of level across `[t0, t1]`: the 2 s before and after it.
fn rise_over(series: &[(f64, f64)], t0: f64, t1: f64) -> f64 {
    mean_over(series, t1 + 0.5, t1 + 2.5) - mean_over(series, t0 - 2.5, t0 - 0.5)
}

#[derive(Debug, Clone, Copy)]
struct Move {
    t0: f64,
    t1: f64,
    rise: f64,
    stairs: bool,
}

fn truth_moves(truth: &[(f64, f64)], stair_steps: &[f64]) -> Vec<Move> {
    let Some(&(t_first, _)) = truth.first() else {
        return Vec::new();
    };
    let t_last = truth.last().map_or(t_first, |x| x.0);
    let n = (t_last - t_first).floor() as usize;
    let means: Vec<f64> = (0..n)
        .map(|k| {
            let a = t_first + k as f64;
            mean_over(truth, a, a + 1.0)
        })
        .collect();
    // (start, end, direction) of the moving seconds, then joined over pauses.
    let mut runs: Vec<(f64, f64, f64)> = Vec::new();
    for k in 1..means.len().saturating_sub(1) {
        let v = 0.5 * (means[k + 1] - means[k - 1]);
        if v.abs() < MOVE_SPEED_MPS {
            continue;
        }
        let t = t_first + k as f64 + 0.5;
        let dir = v.signum();
        match runs.last_mut() {
            Some(r) if r.2 == dir && t - r.1 <= MOVE_PAUSE_S => r.1 = t,
            _ => runs.push((t, t, dir)),
        }
    }
    runs.into_iter()
        .filter_map(|(a, b, _)| {
            let (t0, t1) = (a - 1.0, b + 1.0);
            let rise = mean_over(truth, t1, t1 + 1.0) - mean_over(truth, t0 - 1.0, t0);
            let at_rest = |a: f64, b: f64| range_over(truth, a, b) < REST_RANGE_M;
            let floors = at_rest(t0 - REST_S, t0) && at_rest(t1, t1 + REST_S);
            (floors && rise.abs() > MOVE_MIN_M).then(|| Move {
                t0,
                t1,
                rise,
                stairs: stair_steps.iter().any(|&t| t >= t0 && t <= t1),
            })
        })
        .collect()
}

/// One simulated run through the classifier against its truth; on the
/// estimate smoothed offline when `smooth`.
pub fn evaluate_with(
    scenario: Scenario,
    sensor: SensorKind,
    seed: u64,
    smooth: bool,
) -> anyhow::Result<StepsRow> {
    let spec = SimSpec {
        scenario,
        sensor,
        seed,
        imu_rate_hz: 200.0,
    };
    let records: Vec<Record> = Simulator::new(&spec)?.collect();
    let cfg = StepConfig {
        floor_height_m: (scenario == Scenario::Stairs).then_some(STAIRS_RISE_M),
        ..StepConfig::default()
    };
    let (events, fused) = run_chain_with(&records, &cfg, smooth)?;
    let truth: Vec<(f64, f64)> = records
        .iter()
        .filter_map(|r| match r {
            Record::Truth(t) => Some((t.t_s, t.height_m)),
            _ => None,
        })
        .collect();
    let truth_steps: Vec<(f64, f64)> = records
        .iter()
        .filter_map(|r| match r {
            Record::Step(s) => Some((s.t_s, s.rise_m)),
            _ => None,
        })
        .collect();
    let steps: Vec<&StepEvent> = events
        .iter()
        .filter(|e| e.kind() == Some(EventKind::Step))
        .collect();
    let count = |m: EventMode| steps.iter().filter(|e| e.mode() == Some(m)).count() as u32;
    let count_truth = |sign: f64| truth_steps.iter().filter(|s| s.1 * sign > 0.0).count() as u32;
    let (up, down, level) = (
        count(EventMode::Up),
        count(EventMode::Down),
        count(EventMode::Level),
    );
    let (up_t, down_t) = (count_truth(1.0), count_truth(-1.0));

    let stair_t: Vec<f64> = truth_steps
        .iter()
        .filter(|s| s.1 != 0.0)
        .map(|s| s.0)
        .collect();
    let moves = truth_moves(&truth, &stair_t);
    let moving: Vec<&StepEvent> = events
        .iter()
        .filter(|e| {
            e.kind() == Some(EventKind::Transit)
                && matches!(e.mode(), Some(EventMode::Stairs | EventMode::Elevator))
        })
        .collect();
    let overlaps = |e: &StepEvent, m: &Move| {
        e.t_start_s < m.t1 + MATCH_SLACK_S && e.t_end_s > m.t0 - MATCH_SLACK_S
    };
    let mut found = 0;
    let mut matched = vec![0u32; moving.len()];
    for m in &moves {
        let want = if m.stairs {
            EventMode::Stairs
        } else {
            EventMode::Elevator
        };
        let mut hit = false;
        for (i, e) in moving.iter().enumerate() {
            if overlaps(e, m) {
                matched[i] += 1;
                hit |= e.mode() == Some(want) && (e.rise_m > 0.0) == (m.rise > 0.0);
            }
        }
        found += u32::from(hit);
    }
    // Unmatched transits, and the second of two matching one movement.
    let mut per_move = vec![0u32; moves.len()];
    for e in &moving {
        for (j, m) in moves.iter().enumerate() {
            if overlaps(e, m) {
                per_move[j] += 1;
            }
        }
    }
    let invented = matched.iter().filter(|&&k| k == 0).count() as u32
        + per_move.iter().map(|&k| k.saturating_sub(1)).sum::<u32>();
    let (mut worst, mut worst_fused) = (0.0f64, 0.0f64);
    for (e, _) in moving.iter().zip(&matched).filter(|(_, &k)| k > 0) {
        let t = rise_over(&truth, e.t_start_s, e.t_end_s);
        worst = worst.max((e.rise_m - t).abs());
        worst_fused = worst_fused.max((rise_over(&fused, e.t_start_s, e.t_end_s) - t).abs());
    }

    // The squats: the longest pause between truth steps (stairs only).
    let (squat_steps, squat_floor_changes) = if scenario == Scenario::Stairs {
        let (a, b) =
            truth_steps
                .windows(2)
                .map(|w| (w[0].0, w[1].0))
                .fold((0.0, 0.0), |best, w| {
                    if w.1 - w.0 > best.1 - best.0 {
                        w
                    } else {
                        best
                    }
                });
        let (a, b) = (a + 1.5, b - 1.5);
        let n_steps = steps
            .iter()
            .filter(|e| e.t_end_s > a && e.t_start_s < b)
            .count() as u32;
        let n_floor = events
            .iter()
            .filter(|e| {
                e.kind() == Some(EventKind::Transit)
                    && e.t_start_s > a
                    && e.t_end_s < b
                    && (e.floor_change != 0 || e.mode() != Some(EventMode::Other))
            })
            .count() as u32;
        (Some(n_steps), Some(n_floor))
    } else {
        (None, None)
    };

    Ok(StepsRow {
        scenario: scenario.name().into(),
        sensor: sensor.name().into(),
        seed,
        steps_up: up,
        steps_up_truth: up_t,
        steps_down: down,
        steps_down_truth: down_t,
        steps_level: level,
        counts_within_1: up.abs_diff(up_t) <= 1 && down.abs_diff(down_t) <= 1,
        moves_truth: moves.len() as u32,
        moves_found: found,
        transits_invented: invented,
        transits: moving
            .iter()
            .map(|e| (e.mode().map_or("?", |m| m.name()).to_string(), e.rise_m))
            .collect(),
        transits_other: events
            .iter()
            .filter(|e| e.kind() == Some(EventKind::Transit) && e.mode() == Some(EventMode::Other))
            .count() as u32,
        worst_height_error_m: worst,
        worst_fused_error_m: worst_fused,
        squat_steps,
        squat_floor_changes,
    })
}

pub fn table(scenarios: &[Scenario], seeds: u64) -> anyhow::Result<Vec<StepsRow>> {
    table_with(scenarios, seeds, false)
}

pub fn table_with(
    scenarios: &[Scenario],
    seeds: u64,
    smooth: bool,
) -> anyhow::Result<Vec<StepsRow>> {
    let mut rows = Vec::new();
    for &scenario in scenarios {
        for sensor in SensorKind::ALL {
            for seed in 1..=seeds {
                rows.push(evaluate_with(scenario, sensor, seed, smooth)?);
            }
        }
    }
    Ok(rows)
}

/// Per scenario × sensor, over the seeds: runs with both step counts within
/// ±1, floor changes found / truth, invented transits, and the worst
/// transit height error — real time beside smoothed offline.
pub fn print_comparison(
    out: &mut impl Write,
    real_time: &[StepsRow],
    smoothed: &[StepsRow],
) -> anyhow::Result<()> {
    writeln!(
        out,
        "\nThe step classifier on the real-time estimate and on the estimate smoothed offline (`altifuse replay --smooth --events`), same runs, over the seeds: runs with both step counts within ±1; floor changes found / truth; invented transits; worst transit height error (m)."
    )?;
    writeln!(
        out,
        "| scenario | sensor | counts within ±1, real time / smoothed | floor changes found | invented | worst height error (m) |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|")?;
    let mut keys: Vec<(String, String)> = Vec::new();
    for r in real_time {
        let k = (r.scenario.clone(), r.sensor.clone());
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (sc, se) in keys {
        let pick = |rows: &[StepsRow]| -> (u32, u32, u32, u32, u32, f64) {
            let rs: Vec<&StepsRow> = rows
                .iter()
                .filter(|r| r.scenario == sc && r.sensor == se)
                .collect();
            (
                rs.iter().filter(|r| r.counts_within_1).count() as u32,
                rs.len() as u32,
                rs.iter().map(|r| r.moves_found).sum(),
                rs.iter().map(|r| r.moves_truth).sum(),
                rs.iter().map(|r| r.transits_invented).sum(),
                rs.iter()
                    .map(|r| r.worst_height_error_m)
                    .fold(0.0, f64::max),
            )
        };
        let (a, b) = (pick(real_time), pick(smoothed));
        writeln!(
            out,
            "| {sc} | {se} | {}/{} / {}/{} | {}/{} / {}/{} | {} / {} | {:.2} / {:.2} |",
            a.0, a.1, b.0, b.1, a.2, a.3, b.2, b.3, a.4, b.4, a.5, b.5
        )?;
    }
    Ok(())
}

pub fn print(out: &mut impl Write, rows: &[StepsRow]) -> anyhow::Result<()> {
    writeln!(
        out,
        "\nStep classifier (issue 6), through the whole chain against the simulator's truth. Steps: found / truth (need ±1). Floor changes: truth movements found as a transit of the right mode and direction; invented: a stairs / elevator transit matching none (or splitting one). Height error: worst |reported − truth| change of level of a found transit; fused: the fused height's own error over the same windows. Other: transits reported as `other`. Stairs: floor height {STAIRS_RISE_M} m; squats = steps / floor changes reported during the squats (need 0)."
    )?;
    writeln!(
        out,
        "| scenario | sensor | seed | steps up | steps down | level steps | floor changes found | invented | transits (m) | height error / fused (m) | other transits | squats |"
    )?;
    writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|")?;
    for r in rows {
        let transits: Vec<String> = r
            .transits
            .iter()
            .map(|(m, h)| format!("{m} {h:+.2}"))
            .collect();
        let squats = match (r.squat_steps, r.squat_floor_changes) {
            (Some(s), Some(f)) => format!("{s} / {f}"),
            _ => "–".into(),
        };
        writeln!(
            out,
            "| {} | {} | {} | {}/{}{} | {}/{}{} | {} | {}/{} | {} | {} | {:.2} / {:.2} | {} | {} |",
            r.scenario,
            r.sensor,
            r.seed,
            r.steps_up,
            r.steps_up_truth,
            if r.steps_up.abs_diff(r.steps_up_truth) > 1 {
                " ✗"
            } else {
                ""
            },
            r.steps_down,
            r.steps_down_truth,
            if r.steps_down.abs_diff(r.steps_down_truth) > 1 {
                " ✗"
            } else {
                ""
            },
            r.steps_level,
            r.moves_found,
            r.moves_truth,
            r.transits_invented,
            if transits.is_empty() {
                "–".into()
            } else {
                transits.join(", ")
            },
            r.worst_height_error_m,
            r.worst_fused_error_m,
            r.transits_other,
            squats
        )?;
    }
    Ok(())
}
