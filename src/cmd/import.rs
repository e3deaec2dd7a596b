//! `altifuse import`: another recording format → recording v1.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use altifuse_pipeline::import::{self, Format};
use altifuse_pipeline::recording::{Record, RecordingWriter};
use altifuse_pipeline::wire::BARO_REFERENCE;

#[derive(Debug, clap::Args)]
#[command(after_long_help = "\
INPUT per format:
  ipin        one GetSensorData logfile (.txt): ACCE/GYRO/AHRS/PRES rows become imu and baro
              rows on the accelerometer's timeline; POSI lines become `landmark,t,floor` rows.
  phyphox     the unzipped export folder (Accelerometer.csv, Gyroscope.csv, Barometer.csv, meta/).
  coremotion  one episode: its prefix (DIR/stairway_workout), any of its four files
              (DIR/stairway_workout_accel.csv), or the folder DIR with --episode stairway_workout.
              Without --episode a folder is refused and its episodes (episodes.csv) are listed.
              Apple's relativeAltitude_m is written as comment lines
              `# cmaltimeter,t,relative_altitude_m` (not truth, not read by the estimator).
  xbus        a raw Xsens byte stream (MTData2 frames).
  mtmanager   an Xsens MT Manager text export.

Provenance and the importer's notes (clock, conventions, rates, skipped lines) are written as
`#` comment lines at the top of the output; a summary goes to stderr.")]
pub struct Args {
    /// Input format: ipin | phyphox | coremotion | xbus | mtmanager.
    #[arg(long = "from", value_name = "FORMAT", value_parser = parse_format)]
    pub from: Format,
    /// The file, folder or episode prefix to import (see below); - reads
    /// standard input (one-file formats: ipin, xbus, mtmanager).
    #[arg(value_name = "INPUT")]
    pub input: PathBuf,
    /// Recording v1 to write; - writes standard output.
    #[arg(long, value_name = "FILE.csv")]
    pub out: PathBuf,
    /// coremotion only: the episode of the folder INPUT (a row of its episodes.csv).
    #[arg(long, value_name = "NAME")]
    pub episode: Option<String>,
    /// The worn barometer's samples are stamped this many seconds late: move
    /// their times earlier by it (offline only; CoreMotion's altimeter is ~3 s
    /// late by the NIS scan of `altifuse-bench real`). Default 0: as logged.
    #[arg(
        long,
        value_name = "S",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub baro_delay: f64,
    /// Do not print the summary.
    #[arg(long)]
    pub quiet: bool,
}

fn parse_format(s: &str) -> Result<Format, String> {
    Format::from_name(s).ok_or_else(|| {
        let names: Vec<&str> = Format::ALL.iter().map(|f| f.name()).collect();
        format!("unknown format {s:?}; one of {}", names.join(", "))
    })
}

/// The path an importer reads: INPUT, or with `--episode` (CoreMotion only)
/// that episode of the folder INPUT (`import`, `replay`, `check`).
pub fn episode_input(
    input: &Path,
    episode: Option<&str>,
    format: Option<Format>,
) -> anyhow::Result<PathBuf> {
    match (episode, format) {
        (Some(ep), Some(Format::Coremotion)) => Ok(input.join(ep)),
        (Some(_), f) => bail!(
            "--episode applies to --from coremotion only, not {}",
            f.map_or("v1", Format::name)
        ),
        (None, _) => Ok(input.to_path_buf()),
    }
}

/// Imports `input` as `format`, then refuses when an output is any file the
/// importer read (a folder's or an episode's files, not only INPUT).
pub fn import_checked(
    format: Format,
    input: &Path,
    inputs: &[crate::paths::Named],
    outputs: &[crate::paths::Named],
) -> anyhow::Result<import::Imported> {
    crate::paths::distinct(inputs, outputs)?;
    let imported = import::import(format, input)
        .with_context(|| format!("importing {} as {}", input.display(), format.name()))?;
    let mut all = inputs.to_vec();
    all.extend(
        imported
            .files
            .iter()
            .map(|f| ("read by the import as", f.as_path())),
    );
    crate::paths::distinct(&all, outputs)?;
    Ok(imported)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let input = episode_input(&args.input, args.episode.as_deref(), Some(args.from))?;
    if !args.baro_delay.is_finite() {
        bail!(
            "--baro-delay {} is not a duration: give seconds",
            args.baro_delay
        );
    }
    let stdin = crate::paths::is_std(&input);
    let name = crate::paths::input_name(&input);
    let mut imported = if stdin {
        if matches!(args.from, Format::Phyphox | Format::Coremotion) {
            bail!(
                "--from {} reads a folder or an episode's files: give its path, not - \
                 (standard input holds one file: ipin, xbus or mtmanager)",
                args.from.name()
            );
        }
        crate::paths::distinct(&[("the input", &input)], &[("--out", &args.out)])?;
        if std::io::IsTerminal::is_terminal(&std::io::stdin()) && !args.quiet {
            eprintln!("reading the input from standard input (a terminal): end it with Ctrl-D");
        }
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(&mut std::io::stdin().lock(), &mut bytes)
            .context("cannot read the input from standard input")?;
        import::import_bytes(args.from, bytes, name)
            .with_context(|| format!("importing {} as {}", name.display(), args.from.name()))?
    } else {
        import_checked(
            args.from,
            &input,
            &[("the input", &input)],
            &[("--out", &args.out)],
        )?
    };
    if args.baro_delay != 0.0 {
        let moved = import::baro_earlier(&mut imported.records, args.baro_delay);
        imported.notes.push(format!(
            "--baro-delay {}: the {moved} barometer samples' times moved {} s earlier (stamped late); \
             the reference barometer's and any Apple altimeter notes are as logged",
            args.baro_delay, args.baro_delay
        ));
    }

    let file = crate::paths::create(&args.out, "recording")?;
    let werr = |e: std::io::Error| anyhow::anyhow!("writing {}: {e}", args.out.display());
    let mut w = RecordingWriter::new(file).map_err(werr)?;
    w.comment(&format!(
        "imported by altifuse {} from {} ({})",
        env!("CARGO_PKG_VERSION"),
        name.display(),
        args.from.name()
    ))
    .map_err(werr)?;
    for n in &imported.notes {
        w.comment(n).map_err(werr)?;
    }
    let mut last = f64::NEG_INFINITY;
    for (i, r) in imported.records.iter().enumerate() {
        // The importers promise time order; check it rather than write a file replay rejects.
        if r.t_s() < last {
            bail!(
                "importer bug: record {i} at t = {} comes after t = {last}; nothing usable was written to {}",
                r.t_s(),
                args.out.display()
            );
        }
        last = r.t_s();
        w.write(r).map_err(werr)?;
    }
    w.flush().map_err(werr)?;
    w.into_inner().flush().map_err(werr)?;

    if !args.quiet {
        let s = summary(&imported.records);
        let mut e = std::io::stderr().lock();
        let _ = writeln!(
            e,
            "wrote {} ({}) from {} ({})",
            args.out.display(),
            crate::counted(imported.records.len() as u64, "row", "rows"),
            name.display(),
            args.from.name()
        );
        for line in s {
            let _ = writeln!(e, "  {line}");
        }
        for n in imported
            .notes
            .iter()
            .filter(|n| !n.starts_with(import::coremotion::ALTIMETER_NOTE))
        {
            let _ = writeln!(e, "  note: {n}");
        }
    }
    Ok(())
}

/// Rows per stream with time span and rate.
fn summary(records: &[Record]) -> Vec<String> {
    let mut streams: Vec<(&'static str, usize, f64, f64)> = Vec::new();
    for r in records {
        let name = match r {
            Record::Imu(s) if s.has_orientation != 0 => "imu (with quaternion)",
            Record::Imu(_) => "imu (no quaternion)",
            Record::Baro(b) if b.source == BARO_REFERENCE => "refbaro",
            Record::Baro(_) => "baro",
            Record::Truth(_) => "truth",
            Record::Landmark(_) => "landmark",
            Record::Step(_) => "step",
        };
        let t = r.t_s();
        match streams.iter_mut().find(|s| s.0 == name) {
            Some(s) => {
                s.1 += 1;
                s.3 = t;
            }
            None => streams.push((name, 1, t, t)),
        }
    }
    let mut out: Vec<String> = streams
        .iter()
        .map(|&(name, n, t0, t1)| {
            let rate = if n > 1 && t1 > t0 {
                format!(", {:.2} Hz", (n - 1) as f64 / (t1 - t0))
            } else {
                String::new()
            };
            format!(
                "{name}: {}, t {t0:.3} … {t1:.3} s ({:.1} s{rate})",
                crate::counted(n as u64, "row", "rows"),
                t1 - t0
            )
        })
        .collect();
    if let (Some(a), Some(b)) = (records.first(), records.last()) {
        out.push(format!("time span: {:.3} s", b.t_s() - a.t_s()));
    }
    out
}
