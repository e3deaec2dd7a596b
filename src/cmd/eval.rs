//! `altifuse eval RECORDING EST.csv [--plot FILE.png]`: score estimates against truth.

use std::path::{Path, PathBuf};

use altifuse_pipeline::estimate::{
    read_scorable_estimates, read_scorable_estimates_from, EstimateRow,
};
use altifuse_pipeline::recording::{Record, RecordingReader, TruthSample};
use altifuse_pipeline::wire::BARO_REFERENCE;
use altifuse_pipeline::Config;
use altifuse_stages::eval::{self, Score, StdCheck, Window, WARMUP_S};
use anyhow::{bail, Context};

use crate::plot::{self, Line, Panel};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording (v1) with truth rows; - reads standard input.
    pub recording: PathBuf,
    /// The estimates (estimate v1) written by `replay` or the recorder; - reads standard input.
    pub estimates: PathBuf,
    /// Write a plot: height vs truth, the error, the velocity (.png, .jpg or .svg: the name decides).
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// Configuration (for the barometer-only baseline's barometer settings).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print the scores as one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// A second estimate file to score and plot beside the first (e.g. the
    /// same recording replayed with `--smooth`).
    #[arg(long, value_name = "EST2.csv")]
    pub compare: Option<PathBuf>,
}

/// The second estimate file's scores (`--compare`).
struct Compared {
    name: String,
    est: Vec<EstimateRow>,
    score: Score,
    std: Option<StdCheck>,
}

fn compared(path: &Path, records: &[Record]) -> anyhow::Result<Compared> {
    let est = estimates_of(path)?;
    let truth = eval::truth_of(records);
    let t: Vec<f64> = est.iter().map(|r| r.t_s).collect();
    let h: Vec<f64> = est.iter().map(|r| r.height_m).collect();
    let sd: Vec<f64> = est.iter().map(|r| r.height_std_m).collect();
    let score = eval::score(&truth, &t, &h, WARMUP_S).with_context(|| {
        format!(
            "{}: no estimates overlap the truth after the 5 s warm-up",
            path.display()
        )
    })?;
    let std = eval::std_check(&truth, &t, &h, &sd, WARMUP_S, score.mean_offset_m);
    Ok(Compared {
        name: path
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned(),
        est,
        score,
        std,
    })
}

/// Scores of one evaluation.
#[derive(Debug, Clone)]
pub struct Evaluation {
    pub fused: Score,
    /// Barometer only, 1 s trailing (causal) moving average, over the
    /// fused score's span; `None` when it cannot be scored there, and
    /// [`Evaluation::baro_unavailable`] says why.
    pub baro_only: Option<Score>,
    /// Barometer only, 1 s centred (non-causal) moving average, likewise.
    pub baro_only_centred: Option<Score>,
    /// Why there is no barometer-only baseline (no worn barometer, say).
    pub baro_unavailable: Option<String>,
    /// The fused height std against the fused error (`None` without stds).
    pub std: Option<StdCheck>,
    /// The times of the first and last truth row and estimate, s.
    pub truth_span_s: (f64, f64),
    pub estimates_span_s: (f64, f64),
}

/// An estimate starting or ending this much inside the truth covers only
/// part of it (less is a sample or two of a different rate).
const COVER_TOLERANCE_S: f64 = 1.0;

/// `(t, h)` (barometer-only heights, all of the recording's) scored over
/// `span` only (the fused score's), after their own warm-up: the two
/// figures are then of the same stretch of truth (a baseline over all of
/// it beside estimates of a part was no comparison).
fn score_within(truth: &[TruthSample], t: &[f64], h: &[f64], span: (f64, f64)) -> Option<Score> {
    let from = span.0.max(t.first()? + WARMUP_S);
    let (t, h): (Vec<f64>, Vec<f64>) = t
        .iter()
        .zip(h)
        .filter(|(&x, _)| x >= from && x <= span.1)
        .unzip();
    eval::score(truth, &t, &h, 0.0)
}

/// Why the barometer-only baseline could not be scored over `span`.
fn no_baseline_reason(records: &[Record], heights: usize, span: (f64, f64)) -> String {
    let (mut worn, mut reference) = (0u64, 0u64);
    for r in records {
        if let Record::Baro(b) = r {
            if b.source == BARO_REFERENCE {
                reference += 1;
            } else {
                worn += 1;
            }
        }
    }
    if worn == 0 && reference > 0 {
        format!("the recording holds no worn barometer sample, only the reference's {reference}")
    } else if worn == 0 {
        "the recording holds no barometer sample".to_string()
    } else if heights == 0 {
        format!("none of its {worn} barometer samples gives a corrected height (`altifuse check` tells more)")
    } else {
        format!(
            "fewer than 2 barometer samples within the span scored, {:.1}–{:.1} s (after the barometer's own {WARMUP_S} s warm-up)",
            span.0, span.1
        )
    }
}

/// "3.0x lower" or "2.0x higher": the fused RMS against the baseline's
/// (a ratio below 1 read "0.5x lower").
fn rms_words(fused: f64, baro: f64) -> String {
    if fused < baro {
        if fused > 0.0 {
            format!("{:.1}x lower", baro / fused)
        } else {
            "far lower".to_string()
        }
    } else if fused > baro {
        if baro > 0.0 {
            format!("{:.1}x higher", fused / baro)
        } else {
            "far higher".to_string()
        }
    } else {
        "no lower".to_string()
    }
}

/// A note when `est` (named `name`) starts or ends well inside the truth:
/// its figures are of a part of it only.
fn coverage_note(name: &str, est: (f64, f64), truth: (f64, f64), scored: &Score) -> Option<String> {
    if est.0 <= truth.0 + COVER_TOLERANCE_S && est.1 >= truth.1 - COVER_TOLERANCE_S {
        return None;
    }
    Some(format!(
        "note: {name} cover {:.1}–{:.1} s of the truth's {:.1}–{:.1} s: scored over {:.1}–{:.1} s only",
        est.0, est.1, truth.0, truth.1, scored.first_s, scored.last_s
    ))
}

/// The first and last time of `rows`, s.
fn span_of(rows: &[EstimateRow]) -> (f64, f64) {
    match (rows.first(), rows.last()) {
        (Some(a), Some(b)) => (a.t_s, b.t_s),
        _ => (f64::NAN, f64::NAN),
    }
}

/// Reads a whole recording, stopping at the first bad line with its location.
/// A whole recording v1; `-` reads standard input.
pub fn read_recording(path: &Path) -> anyhow::Result<Vec<Record>> {
    let mut out = Vec::new();
    if crate::paths::is_std(path) {
        let stdin = std::io::stdin().lock();
        for r in RecordingReader::new(stdin, crate::paths::input_name(path)) {
            out.push(r?);
        }
        return Ok(out);
    }
    for r in RecordingReader::open(path)? {
        out.push(r?);
    }
    Ok(out)
}

/// A whole estimate file, to be scored: a value that is not finite or a
/// time that goes backwards is an error naming its line (scored, the first
/// would make every figure NaN, the second would drop rows unsaid);
/// `-` reads standard input (`altifuse replay REC --out - | altifuse eval REC -`).
pub fn estimates_of(path: &Path) -> anyhow::Result<Vec<EstimateRow>> {
    Ok(if crate::paths::is_std(path) {
        read_scorable_estimates_from(std::io::stdin().lock(), crate::paths::input_name(path))?
    } else {
        read_scorable_estimates(path)?
    })
}

/// Scores `est` and the barometer-only baseline against the truth in `records`.
pub fn evaluate(
    records: &[Record],
    est: &[EstimateRow],
    cfg: &Config,
) -> anyhow::Result<Evaluation> {
    let truth = eval::truth_of(records);
    if truth.is_empty() {
        bail!("the recording has no truth rows: nothing to score against");
    }
    let t: Vec<f64> = est.iter().map(|r| r.t_s).collect();
    let h: Vec<f64> = est.iter().map(|r| r.height_m).collect();
    let fused = eval::score(&truth, &t, &h, WARMUP_S)
        .context("no estimates overlap the truth after the 5 s warm-up")?;
    // averaged over all of the recording, scored over the fused span
    let span = (fused.first_s, fused.last_s);
    let mut heights = 0;
    let mut baro = |w| {
        let (bt, bh) = eval::baro_only(records, &cfg.barometer, 1.0, w);
        heights = bt.len();
        score_within(&truth, &bt, &bh, span)
    };
    let baro_only = baro(Window::Trailing);
    let baro_only_centred = baro(Window::Centred);
    // the fused score stands without the baseline (a recording with no
    // worn barometer was refused unscored)
    let baro_unavailable = (baro_only.is_none() || baro_only_centred.is_none())
        .then(|| no_baseline_reason(records, heights, span));
    let sd: Vec<f64> = est.iter().map(|r| r.height_std_m).collect();
    let std = eval::std_check(&truth, &t, &h, &sd, WARMUP_S, fused.mean_offset_m);
    Ok(Evaluation {
        fused,
        baro_only,
        baro_only_centred,
        baro_unavailable,
        std,
        truth_span_s: (truth[0].t_s, truth[truth.len() - 1].t_s),
        estimates_span_s: span_of(est),
    })
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(p) = &args.plot {
        plot::image_kind(p)?;
        let mut inputs = vec![
            ("the recording", args.recording.as_path()),
            ("the estimates", args.estimates.as_path()),
        ];
        inputs.extend(args.compare.as_deref().map(|c| ("--compare", c)));
        inputs.extend(args.config.as_deref().map(|c| ("--config", c)));
        crate::paths::distinct(&inputs, &[("--plot", p)])?;
    }
    let dashes = [
        Some(&args.recording),
        Some(&args.estimates),
        args.compare.as_ref(),
    ]
    .into_iter()
    .flatten()
    .filter(|p| crate::paths::is_std(p))
    .count();
    if dashes > 1 {
        bail!("only one of the recording, the estimates and --compare can be - (standard input)");
    }
    let (cfg, _) = Config::load(args.config.as_deref())?;
    let records = read_recording(&args.recording)?;
    let est = estimates_of(&args.estimates)?;
    let ev = evaluate(&records, &est, &cfg)
        .with_context(|| format!("cannot evaluate {}", args.recording.display()))?;
    let other = match &args.compare {
        Some(p) => Some(compared(p, &records)?),
        None => None,
    };
    let mut notes: Vec<String> = coverage_note(
        "the estimates",
        ev.estimates_span_s,
        ev.truth_span_s,
        &ev.fused,
    )
    .into_iter()
    .collect();
    if let Some(o) = &other {
        let name = format!("the estimates of {}", o.name);
        notes.extend(coverage_note(
            &name,
            span_of(&o.est),
            ev.truth_span_s,
            &o.score,
        ));
        let (a, b) = (&o.score, &ev.fused);
        if (a.first_s - b.first_s).abs() > COVER_TOLERANCE_S
            || (a.last_s - b.last_s).abs() > COVER_TOLERANCE_S
        {
            notes.push(format!(
                "note: {} is scored over {:.1}–{:.1} s, the estimates (and barometer only) over {:.1}–{:.1} s: its figures are of another stretch",
                o.name, a.first_s, a.last_s, b.first_s, b.last_s
            ));
        }
    }
    if args.json {
        let j = |s: &Score| {
            serde_json::json!({"rms_m": s.rms_m, "max_m": s.max_m, "drift_m_per_h": s.drift_m_per_h, "n": s.n,
            "from_s": s.first_s, "to_s": s.last_s})
        };
        let jo = |s: &Option<Score>| s.as_ref().map(j);
        let js = |c: &Option<StdCheck>| {
            c.map(|c| {
                serde_json::json!({
                "within_1_sigma": c.within_1, "within_2_sigma": c.within_2,
                "nees": c.nees, "n": c.n})
            })
        };
        let mut v = serde_json::json!({"fused": j(&ev.fused), "baro_only": jo(&ev.baro_only),
            "baro_only_centred": jo(&ev.baro_only_centred),
            "baro_only_unavailable": ev.baro_unavailable,
            "rms_ratio": ev.baro_only.map(|b| b.rms_m / ev.fused.rms_m),
            "height_std": js(&ev.std),
            "truth_span_s": [ev.truth_span_s.0, ev.truth_span_s.1],
            "estimates_span_s": [ev.estimates_span_s.0, ev.estimates_span_s.1],
            "notes": notes});
        if let Some(o) = &other {
            let mut c = j(&o.score);
            c["file"] = o.name.clone().into();
            c["height_std"] = js(&o.std).into();
            v["compare"] = c;
        }
        println!("{v}");
        // said to a reader too (the JSON has them under "notes")
        for n in &notes {
            eprintln!("{n}");
        }
    } else {
        println!(
            "{:<28} {:>9} {:>9} {:>12}",
            "estimator", "RMS (m)", "max (m)", "drift (m/h)"
        );
        let mut rows = vec![
            ("fused".to_string(), Some(&ev.fused)),
            (
                "baro only, 1 s trailing MA".to_string(),
                ev.baro_only.as_ref(),
            ),
            (
                "baro only, 1 s centred MA".to_string(),
                ev.baro_only_centred.as_ref(),
            ),
        ];
        if let Some(o) = &other {
            rows.insert(1, (o.name.clone(), Some(&o.score)));
        }
        for (name, s) in rows {
            match s {
                Some(s) => println!(
                    "{:<28} {:>9.3} {:>9.3} {:>12.3}",
                    name, s.rms_m, s.max_m, s.drift_m_per_h
                ),
                None => println!("{name:<28} {:>9} {:>9} {:>12}", "-", "-", "-"),
            }
        }
        match (&ev.baro_only, &ev.baro_only_centred, &ev.baro_unavailable) {
            (Some(b), Some(c), _) => println!(
                "fused RMS is {} than barometer only with the causal average, {} with the centred one ({} samples scored, first {WARMUP_S} s skipped)",
                rms_words(ev.fused.rms_m, b.rms_m),
                rms_words(ev.fused.rms_m, c.rms_m),
                ev.fused.n
            ),
            (_, _, why) => println!(
                "barometer only is unavailable: {}; the fused estimate alone is scored ({} samples, first {WARMUP_S} s skipped)",
                why.as_deref().unwrap_or("it could not be scored"),
                ev.fused.n
            ),
        }
        if let Some(c) = ev.std {
            println!(
                "fused height std: the error is within 1σ / 2σ of it {:.0} % / {:.0} % of the time (68 / 95 % if honest), NEES {:.2} (1 if honest)",
                100.0 * c.within_1,
                100.0 * c.within_2,
                c.nees
            );
        }
        for n in &notes {
            println!("{n}");
        }
    }
    if let Some(p) = &args.plot {
        plot_eval(
            p,
            &args.recording,
            &records,
            &est,
            &cfg,
            &ev,
            other.as_ref(),
        )?;
        eprintln!("plot written to {}", p.display());
    }
    Ok(())
}

fn plot_eval(
    path: &Path,
    rec_path: &Path,
    records: &[Record],
    est: &[EstimateRow],
    cfg: &Config,
    ev: &Evaluation,
    other: Option<&Compared>,
) -> anyhow::Result<()> {
    let truth = eval::truth_of(records);
    let tt: Vec<f64> = truth.iter().map(|s| s.t_s).collect();
    let th: Vec<f64> = truth.iter().map(|s| s.height_m).collect();
    let t: Vec<f64> = est.iter().map(|r| r.t_s).collect();
    // offsets removed, as scored
    let h: Vec<f64> = est
        .iter()
        .map(|r| r.height_m - ev.fused.mean_offset_m)
        .collect();
    // with no baseline scored there is no offset to remove: not drawn
    let (bt, bh) = match &ev.baro_only {
        Some(b) => {
            let (bt, bh) = eval::baro_only(records, &cfg.barometer, 1.0, Window::Trailing);
            let bh: Vec<f64> = bh.iter().map(|v| v - b.mean_offset_m).collect();
            (bt, bh)
        }
        None => (Vec::new(), Vec::new()),
    };
    let err = |ts: &[f64], hs: &[f64]| -> Vec<f64> {
        ts.iter()
            .zip(hs)
            .map(|(&x, &y)| y - eval::interp(&tt, &th, x).unwrap_or(f64::NAN))
            .collect()
    };
    let fe = err(&t, &h);
    let be = err(&bt, &bh);
    let v: Vec<f64> = est.iter().map(|r| r.velocity_mps).collect();
    // the compared estimate, offset removed as scored
    let (ot, oh, ov) = match other {
        Some(o) => (
            o.est.iter().map(|r| r.t_s).collect(),
            o.est
                .iter()
                .map(|r| r.height_m - o.score.mean_offset_m)
                .collect(),
            o.est.iter().map(|r| r.velocity_mps).collect(),
        ),
        None => (Vec::new(), Vec::new(), Vec::new()),
    };
    let oe = err(&ot, &oh);
    let other_label = other.map(|o| o.name.as_str()).unwrap_or("");
    let tv: Vec<f64> = (0..tt.len())
        .map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(tt.len() - 1));
            if tt[b] > tt[a] {
                (th[b] - th[a]) / (tt[b] - tt[a])
            } else {
                0.0
            }
        })
        .collect();
    let mut title = format!(
        "{}: fused RMS {:.3} m, max {:.3} m; barometer only {}",
        rec_path.file_name().unwrap_or_default().to_string_lossy(),
        ev.fused.rms_m,
        ev.fused.max_m,
        match &ev.baro_only {
            Some(b) => format!("RMS {:.3} m", b.rms_m),
            None => "unavailable".to_string(),
        }
    );
    if let Some(o) = other {
        title += &format!(
            "; {} RMS {:.3} m, max {:.3} m",
            o.name, o.score.rms_m, o.score.max_m
        );
    }

    plot::plot_panels(
        path,
        &title,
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
                        label: "truth",
                        t: &tt,
                        v: &th,
                        color: plot::TRUTH,
                    },
                    Line {
                        label: "fused",
                        t: &t,
                        v: &h,
                        color: plot::FUSED,
                    },
                    Line {
                        label: other_label,
                        t: &ot,
                        v: &oh,
                        color: plot::SMOOTHED,
                    },
                ],
            },
            Panel {
                y_label: "error (m)",
                lines: vec![
                    Line {
                        label: "barometer only",
                        t: &bt,
                        v: &be,
                        color: plot::BARO,
                    },
                    Line {
                        label: "fused",
                        t: &t,
                        v: &fe,
                        color: plot::FUSED,
                    },
                    Line {
                        label: other_label,
                        t: &ot,
                        v: &oe,
                        color: plot::SMOOTHED,
                    },
                ],
            },
            Panel {
                y_label: "vertical velocity (m/s)",
                lines: vec![
                    Line {
                        label: "truth",
                        t: &tt,
                        v: &tv,
                        color: plot::TRUTH,
                    },
                    Line {
                        label: "fused",
                        t: &t,
                        v: &v,
                        color: plot::FUSED,
                    },
                    Line {
                        label: other_label,
                        t: &ot,
                        v: &ov,
                        color: plot::SMOOTHED,
                    },
                ],
            },
        ],
    )
}
