//! The error budget (`altifuse-bench accuracy`, `--only budget`): the
//! default filter on the same simulated runs with one error source of the
//! simulator taken away at a time — the reference barometer's noise, the
//! accelerometer's calibration, the AHRS's tilt error — and with all three
//! away, beside the steady-state error of the optimal filter in motion
//! ([`steady_state_height_std`]), which nothing causal beats on a long walk,
//! and that filter scored as the table scores ten seeds
//! ([`optimal_in_motion`]). It says which error a shortfall comes from, and
//! how far the worn sensors' own white noise lets any estimator go.

use std::io::Write;

use altifuse_pipeline::Config;
use altifuse_stages::eval::{self, WARMUP_S};
use altifuse_stages::sim::analysis::{optimal_in_motion, steady_state_height_std};
use altifuse_stages::sim::{pressure_gradient, Exact, Scenario, SensorKind, SimSpec, Simulator};
use anyhow::Context;
use serde::Serialize;

use crate::accuracy::{run_filter, targets};

/// One column of the budget: what is taken away.
#[derive(Debug, Clone, Copy)]
pub struct Variant {
    pub name: &'static str,
    pub exact: Exact,
    /// The estimator is given the true calibration (bias, gain, g), and its
    /// bias prior is the in-run instability that a calibration leaves.
    pub calibrated: bool,
}

pub const VARIANTS: [Variant; 5] = [
    Variant {
        name: "as simulated",
        exact: Exact {
            reference: false,
            ahrs: false,
        },
        calibrated: false,
    },
    Variant {
        name: "exact reference",
        exact: Exact {
            reference: true,
            ahrs: false,
        },
        calibrated: false,
    },
    Variant {
        name: "calibrated",
        exact: Exact {
            reference: false,
            ahrs: false,
        },
        calibrated: true,
    },
    Variant {
        name: "exact AHRS",
        exact: Exact {
            reference: false,
            ahrs: true,
        },
        calibrated: false,
    },
    Variant {
        name: "all three",
        exact: Exact {
            reference: true,
            ahrs: true,
        },
        calibrated: true,
    },
];

#[derive(Debug, Clone, Serialize)]
pub struct Cell {
    pub variant: &'static str,
    /// Mean over the seeds of the RMS error, m.
    pub mean_rms_m: f64,
    pub worst_rms_m: f64,
    /// Worst seed's max error, m.
    pub max_m: f64,
    /// The RMS and max targets of issue 2 (the ratio to barometer-only is
    /// not part of it here).
    pub meets_rms_and_max: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub scenario: String,
    pub sensor: String,
    pub seeds: u64,
    pub cells: Vec<Cell>,
    /// Steady-state height std of the optimal filter in continuous motion
    /// with only the accelerometer's and worn barometer's white noise, m.
    pub bound_in_motion_m: f64,
    /// That filter by Monte Carlo on runs as long as this scenario's scored
    /// part, all of it in motion, scored as the table scores ten seeds.
    pub optimal: Optimal,
}

#[derive(Debug, Clone, Serialize)]
pub struct Optimal {
    pub run_s: f64,
    /// Median, over groups of ten runs, of the worst run's RMS, m.
    pub worst_rms_m: f64,
    /// Median, over groups of ten runs, of the worst run's max, m.
    pub worst_max_m: f64,
    /// Fraction of the groups of ten that meet the RMS and max targets.
    pub groups_meeting: f64,
    pub groups: usize,
}

/// Groups of ten runs in the Monte Carlo of the optimal filter.
const OPTIMAL_GROUPS: usize = 100;

/// The configuration a perfect calibration gives for this run.
fn calibrated(cfg: &Config, sim: &Simulator) -> Config {
    let p = sim.params();
    let mut cfg = cfg.clone();
    cfg.calibration.accel_bias_mps2 = p.accel_bias_mps2;
    cfg.calibration.accel_gain = p.accel_gain_error.map(|d| 1.0 + d);
    cfg.calibration.gravity_mps2 = p.gravity_mps2;
    // what is left: the bias's in-run instability, on every axis
    let left = p.accel_bias_instability_mps2.max(1e-4);
    cfg.filter.initial_bias_std_mps2 = left;
    cfg.filter.initial_bias_sensor_std_mps2 = left;
    cfg
}

/// The steady-state bound in motion and the Monte Carlo of the optimal
/// filter, for the worn sensors of this scenario and sensor class (their
/// noise levels do not depend on the seed; seed 1's site gives the Pa → m).
fn ceilings(
    scenario: Scenario,
    sensor: SensorKind,
    targets: (f64, f64),
) -> anyhow::Result<(f64, Optimal)> {
    let sim = Simulator::new(&SimSpec::new(scenario, sensor, 1))?;
    let p = sim.params();
    let quant_m = p.baro_quant_pa / pressure_gradient(p.site_altitude_m);
    let baro_var = p.baro_noise_m.powi(2) + quant_m * quant_m / 12.0;
    let bound = steady_state_height_std(p.accel_noise_density, baro_var, p.baro_rate_hz);
    let run_s = (sim.duration_s() - WARMUP_S).max(1.0);
    let m = optimal_in_motion(
        p.accel_noise_density,
        baro_var,
        p.baro_rate_hz,
        p.imu_rate_hz,
        run_s,
        10,
        OPTIMAL_GROUPS,
        targets,
        1,
    );
    let optimal = Optimal {
        run_s,
        worst_rms_m: m.worst_rms_median_m,
        worst_max_m: m.worst_max_median_m,
        groups_meeting: m.groups_meeting,
        groups: OPTIMAL_GROUPS,
    };
    Ok((bound, optimal))
}

pub fn table(scenarios: &[Scenario], seeds: u64, cfg: &Config) -> anyhow::Result<Vec<Row>> {
    let bar = indicatif::ProgressBar::new(
        (scenarios.len() * SensorKind::ALL.len() * VARIANTS.len()) as u64 * seeds,
    );
    let mut rows = Vec::new();
    for &scenario in scenarios {
        for sensor in SensorKind::ALL {
            let (rms_t, max_t) = targets(sensor);
            let mut cells = Vec::new();
            let (bound, optimal) = ceilings(scenario, sensor, (rms_t, max_t))?;
            for v in VARIANTS {
                let (mut sum, mut worst, mut max) = (0.0f64, 0.0f64, 0.0f64);
                for seed in 1..=seeds {
                    let spec = SimSpec::new(scenario, sensor, seed);
                    let sim = Simulator::new(&spec)?.with_exact(v.exact);
                    let run_cfg = if v.calibrated {
                        calibrated(cfg, &sim)
                    } else {
                        cfg.clone()
                    };
                    let records: Vec<_> = sim.collect();
                    let truth = eval::truth_of(&records);
                    let (t, h) = run_filter(&records, &run_cfg);
                    let s = eval::score(&truth, &t, &h, WARMUP_S).with_context(|| {
                        format!(
                            "{} {} seed {seed} ({}): nothing scored",
                            scenario.name(),
                            sensor.name(),
                            v.name
                        )
                    })?;
                    sum += s.rms_m;
                    worst = worst.max(s.rms_m);
                    max = max.max(s.max_m);
                    bar.inc(1);
                }
                cells.push(Cell {
                    variant: v.name,
                    mean_rms_m: sum / seeds as f64,
                    worst_rms_m: worst,
                    max_m: max,
                    meets_rms_and_max: worst <= rms_t && max <= max_t,
                });
            }
            rows.push(Row {
                scenario: scenario.name().into(),
                sensor: sensor.name().into(),
                seeds,
                cells,
                bound_in_motion_m: bound,
                optimal,
            });
        }
    }
    bar.finish_and_clear();
    Ok(rows)
}

pub fn print(out: &mut impl Write, rows: &[Row]) -> std::io::Result<()> {
    let Some(first) = rows.first() else {
        return Ok(());
    };
    writeln!(
        out,
        "\nError budget: the default filter with one error source of the simulator taken away, worst-seed RMS / max (m) over {} seeds (same runs, same noise otherwise; * = RMS and max targets met). \"calibrated\" gives the filter the true bias, gain and g; \"exact reference\" a noise-free reference barometer; \"exact AHRS\" no tilt error. Bound = steady-state height std of the optimal filter in continuous motion with only the accelerometer's and barometer's white noise; \"optimal, all in motion\" = that filter by Monte Carlo on runs as long as the scenario's scored part, all of it in motion: the median over {} groups of ten runs of the worst run's RMS / max, and how many of the groups meet the targets.",
        first.seeds, first.optimal.groups
    )?;
    write!(out, "| scenario | sensor |")?;
    for c in &first.cells {
        write!(out, " {} |", c.variant)?;
    }
    writeln!(out, " bound in motion (m) | optimal, all in motion: worst of 10 RMS / max (m), groups meeting |")?;
    writeln!(out, "|---|---|{}---|---|", "---|".repeat(first.cells.len()))?;
    for r in rows {
        write!(out, "| {} | {} |", r.scenario, r.sensor)?;
        for c in &r.cells {
            write!(
                out,
                " {:.3} / {:.3}{} |",
                c.worst_rms_m,
                c.max_m,
                if c.meets_rms_and_max { " *" } else { "" }
            )?;
        }
        writeln!(
            out,
            " {:.3} | {:.3} / {:.3}, {:.0} % ({:.0} s runs) |",
            r.bound_in_motion_m,
            r.optimal.worst_rms_m,
            r.optimal.worst_max_m,
            100.0 * r.optimal.groups_meeting,
            r.optimal.run_s
        )?;
    }
    Ok(())
}
