//! `altifuse check RECORDING`: does the filter's noise model fit this
//! recording? No truth needed: the barometer innovations (NIS), the
//! barometer's noise at rest, and whether the barometer is late — and what
//! to change in the configuration when something does not fit
//! (docs/TUNING.md §1 explains each).

use std::path::PathBuf;

use altifuse_pipeline::recording::Record;
use altifuse_pipeline::wire::{HeightEstimate, BARO_MOBILE, BARO_REFERENCE};
use altifuse_pipeline::Config;
use altifuse_stages::fuse::FuseCounters;
use altifuse_stages::Estimator;
use anyhow::Context;
use serde::Serialize;
use std::io::Write;

use crate::check::SelfCheck;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Recording v1 (or, with --from, another format `altifuse import` reads)
    pub recording: PathBuf,
    /// Configuration (default: ALTIFUSE_CONFIG, else ./config.toml, else built-in)
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Read RECORDING as this format: v1 (default), ipin, phyphox, coremotion, xbus, mtmanager
    #[arg(long, value_name = "FORMAT")]
    pub from: Option<String>,
    /// With --from coremotion: the episode of the folder RECORDING (a row of its episodes.csv).
    #[arg(long, value_name = "EPISODE")]
    pub episode: Option<String>,
    /// Also write the figures as JSON; - writes standard output (the report then goes to stderr)
    #[arg(long, value_name = "FILE.json")]
    pub json: Option<PathBuf>,
}

/// What the check found on one recording.
#[derive(Debug, Clone, Serialize)]
pub struct Checked {
    pub recording: String,
    pub imu_samples: u64,
    pub imu_rate_hz: f64,
    pub baro_samples: u64,
    pub reference_samples: u64,
    pub duration_s: f64,
    /// The filter's summary line (what `altifuse replay` prints).
    pub filter: String,
    pub self_check: SelfCheck,
    /// The delay the barometer fits best at, s, where it fits clearly better.
    pub baro_late_s: Option<f64>,
    /// What to change, one finding per entry.
    pub findings: Vec<String>,
}

/// NIS within this of 1 (×/÷) is taken as fitting.
const NIS_FITS: f64 = 2.0;

/// Runs the check on records in memory.
pub fn check(name: &str, records: &[Record], cfg: &Config) -> Checked {
    let mut est = Estimator::new(cfg);
    let mut e = HeightEstimate::default();
    let (mut t, mut rest) = (Vec::new(), Vec::new());
    let (mut baro, mut reference) = (0u64, 0u64);
    for r in records {
        if let Record::Baro(b) = r {
            match b.source {
                BARO_MOBILE => baro += 1,
                BARO_REFERENCE => reference += 1,
                _ => {}
            }
        }
        if est.push(r, &mut e) {
            t.push(e.header.sensor_time_s);
            rest.push(e.stationary());
        }
    }
    est.fuse.flush();
    let (counters, consistency) = (est.fuse.counters(), est.fuse.consistency());
    let c = SelfCheck::of_run(records, cfg, &est, &t, &rest);
    let duration_s = match (t.first(), t.last()) {
        (Some(a), Some(b)) => b - a,
        _ => 0.0,
    };
    let imu_rate_hz = if duration_s > 0.0 {
        (t.len() - 1) as f64 / duration_s
    } else {
        f64::NAN
    };
    let findings = findings(&c, &counters, cfg);
    Checked {
        recording: name.to_string(),
        imu_samples: t.len() as u64,
        imu_rate_hz,
        baro_samples: baro,
        reference_samples: reference,
        duration_s,
        filter: crate::pipeline::stats::filter_line(&counters, &consistency),
        baro_late_s: c.late_by().map(|x| x.0),
        self_check: c,
        findings,
    }
}

/// What the figures say, and what to change (TUNING.md §1).
fn findings(c: &SelfCheck, counters: &FuseCounters, cfg: &Config) -> Vec<String> {
    let mut f = Vec::new();
    if counters.imu_samples == 0 {
        f.push("no IMU sample: the filter has nothing to run on, so there is nothing to check (a recording of another format needs --from)".to_string());
        return f;
    }
    if counters.baro_fused == 0 {
        f.push("no barometer sample was fused: there is nothing to check".to_string());
        return f;
    }
    if c.nis_moving.is_none() && c.nis_at_rest.is_none() {
        f.push(format!(
            "no NIS was computed, so the noise model is not checked{}",
            if cfg.filter.mode == altifuse_pipeline::config::FilterMode::Paper {
                ": the paper filter keeps none; check with the default filter (filter.mode = \"default\")"
            } else {
                ""
            }
        ));
        return f;
    }
    let high = |v: Option<f64>| v.is_some_and(|v| v > NIS_FITS);
    let low = |v: Option<f64>| v.is_some_and(|v| v < 1.0 / NIS_FITS);
    let coloured = c
        .baro_allan_at_rest
        .iter()
        .any(|&(tau, m, w)| tau >= 0.5 && m > 2.0 * w);
    if high(c.nis_at_rest) {
        f.push(format!(
            "at rest the NIS is {:.1}: the barometer's error is not what the filter assumes{}. \
             The stated height std is optimistic. A slow (coloured) error can be modelled: \
             [filter] weather_state = true with weather_unreferenced_std_m (TUNING.md §1)",
            c.nis_at_rest.unwrap_or(f64::NAN),
            if coloured {
                ": its Allan deviation at rest is over twice what white noise would give, so it is slow (coloured)"
            } else {
                ""
            }
        ));
    }
    // at rest the zero-velocity updates hold the accelerometer's part: an
    // excess there is the barometer's, and explains as much in motion
    let barometer_explains =
        high(c.nis_at_rest) && c.nis_moving.unwrap_or(0.0) < 2.0 * c.nis_at_rest.unwrap_or(0.0);
    if high(c.nis_moving) {
        match c.late_by() {
            Some((tau, best)) if cfg.filter.baro_delay_s == 0.0 => f.push(format!(
                "the barometer fits best {tau} s late (mean NIS {:.1} → {best:.1} with its times moved {tau} s earlier). \
                 [filter] baro_delay_s = {tau} fuses each sample where it belongs: offline, \
                 `altifuse replay --smooth` with it is the filter on the barometer moved back; in real time \
                 each estimate is carried forward by the accelerometer, which pays only if that can be \
                 integrated over {tau} s (a body-worn IMU at 100 Hz or more; not a hand-held 10 Hz phone, TUNING.md §1)",
                c.baro_delay_scan[0].1
            )),
            Some((tau, _)) => f.push(format!(
                "with baro_delay_s = {} the barometer still fits best {tau} s later",
                cfg.filter.baro_delay_s
            )),
            None if barometer_explains => {}
            None => f.push(format!(
                "in motion the NIS is {:.1}: the accelerometer is trusted too much between barometer \
                 samples (a low IMU rate, a phone in a pocket, a poor attitude). \
                 [filter] motion_accel_error (now {}) widens it in motion (TUNING.md §1)",
                c.nis_moving.unwrap_or(f64::NAN),
                cfg.filter.motion_accel_error
            )),
        }
    }
    if low(c.nis_moving) && (c.nis_at_rest.is_none() || low(c.nis_at_rest)) {
        f.push(
            "the NIS is under 0.5: the filter expects more noise than there is, and its stated \
             std is pessimistic; set the sensor's noise (baro_noise_m, accel_noise_mps2) or its \
             profile (TUNING.md)"
                .to_string(),
        );
    }
    if f.is_empty() {
        // only what was measured: a recording never at rest has no NIS there
        f.push(
            match (c.nis_moving, c.nis_at_rest) {
                (Some(_), Some(_)) => {
                    "the noise model fits: mean NIS within 0.5–2 in motion and at rest"
                }
                (Some(_), None) => {
                    "the noise model fits in motion (mean NIS within 0.5–2); it was never at rest, \
                 so the barometer's own noise was not checked there"
                }
                (None, Some(_)) => {
                    "the noise model fits at rest (mean NIS within 0.5–2); it never moved"
                }
                (None, None) => "no barometer innovation was measured: nothing to check",
            }
            .to_string(),
        );
    }
    f
}

/// The report as printed.
pub fn report(k: &Checked) -> String {
    let c = &k.self_check;
    let rate = |hz: f64| {
        if hz.is_finite() {
            format!(" ({hz:.1} Hz)")
        } else {
            String::new()
        }
    };
    let mut s = format!(
        "{}: {}{}, {}{}, {}, {:.0} s\n{}\n",
        k.recording,
        crate::counted(k.imu_samples, "IMU sample", "IMU samples"),
        rate(k.imu_rate_hz),
        crate::counted(k.baro_samples, "barometer sample", "barometer samples"),
        rate(c.baro_rate_hz),
        if k.reference_samples > 0 {
            crate::counted(
                k.reference_samples,
                "reference barometer sample",
                "reference barometer samples",
            )
        } else {
            "no reference barometer".to_string()
        },
        k.duration_s,
        k.filter
    );
    if k.baro_samples == 0 {
        for f in &k.findings {
            s += &format!("- {f}\n");
        }
        return s;
    }
    s += &format!(
        "barometer noise: white {:.3} m ({}); at rest {:.0} s (spans of {} s or more)",
        c.baro_white_std_m,
        if c.baro_noise_estimated {
            "from successive samples"
        } else {
            "as configured, not measured: the profile or baro_noise_m sets it"
        },
        c.rest_s,
        crate::check::MIN_REST_SPAN_S
    );
    if c.baro_allan_at_rest.is_empty() {
        s += "\n";
    } else {
        let a: Vec<String> = c
            .baro_allan_at_rest
            .iter()
            .map(|(tau, m, w)| format!("{tau} s {m:.3} m (white: {w:.3})"))
            .collect();
        s += &format!(", Allan deviation there {}\n", a.join(", "));
    }
    if !c.baro_delay_scan.is_empty() {
        let d: Vec<String> = c
            .baro_delay_scan
            .iter()
            .map(|(tau, n)| format!("{tau} s {n:.2}"))
            .collect();
        s += &format!(
            "mean NIS with the barometer's times moved earlier by: {}\n",
            d.join(", ")
        );
    }
    for f in &k.findings {
        s += &format!("- {f}\n");
    }
    s
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (cfg, _) = Config::load(args.config.as_deref())?;
    let format = super::replay::from_format(args.from.as_deref())?;
    let recording = super::import::episode_input(&args.recording, args.episode.as_deref(), format)?;
    let mut inputs = vec![("the recording", recording.as_path())];
    inputs.extend(args.config.as_deref().map(|c| ("--config", c)));
    let outputs: Vec<crate::paths::Named> =
        args.json.iter().map(|p| ("--json", p.as_path())).collect();
    let records = match format {
        None => {
            crate::paths::distinct(&inputs, &outputs)?;
            super::eval::read_recording(&recording)?
        }
        Some(f) => super::import::import_checked(f, &recording, &inputs, &outputs)?.records,
    };
    let name = crate::paths::input_name(&recording).display().to_string();
    let k = check(&name, &records, &cfg);
    let json_to_stdout = args.json.as_deref().is_some_and(crate::paths::is_std);
    if json_to_stdout {
        eprint!("{}", report(&k));
    } else {
        print!("{}", report(&k));
    }
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&k).context("cannot encode the check as JSON")?;
        let mut w = crate::paths::create(p, "--json")?;
        w.write_all(text.as_bytes())
            .and_then(|()| w.write_all(b"\n"))
            .and_then(|()| w.flush())
            .with_context(|| format!("cannot write {}", crate::paths::output_name(p)))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn counters() -> FuseCounters {
        FuseCounters {
            imu_samples: 1000,
            baro_fused: 100,
            ..FuseCounters::default()
        }
    }

    fn with(moving: f64, rest: Option<f64>, scan: &[(f64, f64)]) -> Vec<String> {
        let c = SelfCheck {
            nis_moving: Some(moving),
            nis_at_rest: rest,
            baro_delay_scan: scan.to_vec(),
            ..SelfCheck::default()
        };
        findings(&c, &counters(), &Config::default())
    }

    #[test]
    fn each_finding_names_its_cause() {
        let fits = with(1.1, Some(0.9), &[(0.0, 1.0), (1.0, 1.5)]);
        assert_eq!(fits.len(), 1);
        assert!(fits[0].contains("fits"), "{fits:?}");

        let late = with(40.0, Some(1.8), &[(0.0, 34.0), (2.0, 7.0), (3.0, 1.0)]);
        assert_eq!(late.len(), 1);
        assert!(late[0].contains("3 s late") && late[0].contains("baro_delay_s = 3"));

        let accel = with(40.0, None, &[(0.0, 40.0), (1.0, 39.0)]);
        assert!(accel[0].contains("motion_accel_error"), "{accel:?}");

        // an excess at rest explains one of the same size in motion
        let coloured = with(14.6, Some(9.0), &[(0.0, 14.6), (0.5, 13.4)]);
        assert_eq!(coloured.len(), 1, "{coloured:?}");
        assert!(coloured[0].contains("weather_state"));

        let low = with(0.2, None, &[(0.0, 0.2)]);
        assert!(low[0].contains("pessimistic"), "{low:?}");
    }

    #[test]
    fn nothing_fused_is_said_first() {
        let c = SelfCheck::default();
        let imu = FuseCounters {
            imu_samples: 10,
            ..FuseCounters::default()
        };
        let f = findings(&c, &imu, &Config::default());
        assert_eq!(f.len(), 1);
        assert!(f[0].contains("no barometer sample was fused"), "{f:?}");
        // no IMU at all: said so, not advice on the noise
        let f = findings(&c, &counters_no_imu(), &Config::default());
        assert_eq!(f.len(), 1);
        assert!(f[0].contains("no IMU sample"), "{f:?}");
    }

    /// The paper filter keeps no NIS: "the noise model fits" was said of
    /// figures never computed.
    #[test]
    fn no_nis_is_not_a_fit() {
        let mut cfg = Config::default();
        cfg.filter.mode = altifuse_pipeline::config::FilterMode::Paper;
        let f = findings(&SelfCheck::default(), &counters(), &cfg);
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(
            f[0].contains("no NIS was computed") && f[0].contains("paper filter"),
            "{f:?}"
        );
    }

    /// Never at rest (a 1 Hz barometer once kept rest from being detected):
    /// the fit is claimed only where the NIS was measured.
    #[test]
    fn a_fit_is_claimed_only_where_it_was_measured() {
        let c = SelfCheck {
            nis_moving: Some(1.1),
            nis_at_rest: None,
            ..SelfCheck::default()
        };
        let f = findings(&c, &counters(), &Config::default());
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(
            f[0].contains("fits in motion") && f[0].contains("never at rest"),
            "{f:?}"
        );
        let c = SelfCheck {
            nis_at_rest: Some(0.9),
            ..c
        };
        let f = findings(&c, &counters(), &Config::default());
        assert!(f[0].contains("in motion and at rest"), "{f:?}");
    }

    fn counters_no_imu() -> FuseCounters {
        FuseCounters {
            baro_fused: 13,
            ..FuseCounters::default()
        }
    }
}
