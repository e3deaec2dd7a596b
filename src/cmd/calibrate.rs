//! `altifuse calibrate RECORDING [--min-static-s S]`: six-position
//! accelerometer calibration (paper II-B). Prints a report as TOML comments
//! and a `[calibration]` section, so the whole output can be pasted into
//! config.toml.

use std::fmt::Write as _;
use std::path::PathBuf;

use altifuse_pipeline::recording::{Record, RecordingReader};
use altifuse_stages::calibrate::{
    normal_gravity_mps2, CalibrateOptions, Calibration, Calibrator, Scale,
};
use anyhow::Context;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Recording (v1) of the sensor held still in ≥ 6 orientations; - reads standard input.
    pub recording: PathBuf,
    /// A static segment lasts at least this long, s.
    #[arg(long, default_value_t = 4.0)]
    pub min_static_s: f64,
    /// Local g, m/s², if known (9.7 to 9.9): makes the gains absolute (otherwise their mean is fixed to 1).
    #[arg(long, conflicts_with = "latitude", allow_hyphen_values = true)]
    pub gravity: Option<f64>,
    /// Latitude of the site, degrees (-90 to 90): g from the WGS84 normal gravity formula.
    #[arg(long, allow_hyphen_values = true)]
    pub latitude: Option<f64>,
    /// Altitude of the site, m (-500 to 9000; with --latitude).
    #[arg(long, requires = "latitude", allow_hyphen_values = true)]
    pub altitude: Option<f64>,
    /// Largest accelerometer std of a static window, m/s² (default: from the recording's noise).
    #[arg(long)]
    pub max_accel_std: Option<f64>,
    /// Largest gyro std of a static window, rad/s (default: from the recording's noise).
    #[arg(long)]
    pub max_gyro_std: Option<f64>,
    /// Skip malformed lines (counted and reported) instead of stopping at the first.
    #[arg(long)]
    pub skip_bad_lines: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let text = calibrate(&args)?;
    print!("{text}");
    Ok(())
}

/// Local g on the Earth's surface, m/s²: 9.76 (the Andes' summits) to 9.83
/// (the poles), with a margin. Beyond, the gains come out absurd (or
/// infinite: a g of 1e308 overflows the residuals).
pub const GRAVITY_RANGE_MPS2: (f64, f64) = (9.7, 9.9);
/// Altitudes a site can have, m: the Dead Sea's shore (-430 m) to above
/// Everest's summit. Beyond, the normal gravity formula's free-air term is
/// meaningless (2e7 m gave g = -51.9 m/s² and negative gains).
pub const ALTITUDE_RANGE_M: (f64, f64) = (-500.0, 9000.0);
pub const LATITUDE_RANGE_DEG: (f64, f64) = (-90.0, 90.0);

/// `v` within `[lo, hi]` (in `unit`), naming the flag and the range otherwise.
fn check_range(name: &str, v: f64, (lo, hi): (f64, f64), unit: &str) -> anyhow::Result<()> {
    anyhow::ensure!(
        v.is_finite() && (lo..=hi).contains(&v),
        "{name} must be within [{lo}, {hi}]{unit}, got {}",
        altifuse_pipeline::config::shown(v)
    );
    Ok(())
}

fn check_positive(name: &str, v: f64) -> anyhow::Result<()> {
    anyhow::ensure!(
        v.is_finite() && v > 0.0,
        "{name} must be a positive number, got {v}"
    );
    Ok(())
}

/// Runs the calibration and returns the text to print.
pub fn calibrate(args: &Args) -> anyhow::Result<String> {
    check_positive("--min-static-s", args.min_static_s)?;
    let gravity = match (args.gravity, args.latitude) {
        (Some(g), _) => {
            check_range("--gravity", g, GRAVITY_RANGE_MPS2, " m/s2")?;
            Some(g)
        }
        (None, Some(lat)) => {
            check_range("--latitude", lat, LATITUDE_RANGE_DEG, " degrees")?;
            let alt = args.altitude.unwrap_or(0.0);
            check_range("--altitude", alt, ALTITUDE_RANGE_M, " m")?;
            Some(normal_gravity_mps2(lat, alt))
        }
        (None, None) => None,
    };
    for (name, v) in [
        ("--max-accel-std", args.max_accel_std),
        ("--max-gyro-std", args.max_gyro_std),
    ] {
        if let Some(v) = v {
            check_positive(name, v)?;
        }
    }
    let opts = CalibrateOptions {
        min_static_s: args.min_static_s,
        accel_std_max_mps2: args.max_accel_std,
        gyro_std_max_rps: args.max_gyro_std,
        gravity_mps2: gravity,
        ..Default::default()
    };

    let name = crate::paths::input_name(&args.recording);
    let mut reader: RecordingReader<Box<dyn std::io::BufRead>> =
        if crate::paths::is_std(&args.recording) {
            RecordingReader::new(Box::new(std::io::stdin().lock()), name)
        } else {
            let f = std::fs::File::open(&args.recording).map_err(|source| {
                altifuse_pipeline::recording::OpenError::Io {
                    path: args.recording.clone(),
                    source,
                }
            })?;
            RecordingReader::new(
                Box::new(std::io::BufReader::with_capacity(1 << 16, f)),
                name,
            )
        };
    let mut cal = Calibrator::new(opts);
    let mut skipped = 0u64;
    let mut first_skipped = None;
    while let Some(rec) = reader.next_checked() {
        match rec {
            Ok(Record::Imu(s)) => cal.push(&s),
            Ok(_) => {}
            Err(e) if e.is_read_error() => return Err(e.into()),
            Err(e) if args.skip_bad_lines => {
                skipped += 1;
                first_skipped.get_or_insert(e);
            }
            Err(e) => return Err(e).context("use --skip-bad-lines to skip malformed lines"),
        }
    }
    let result = cal
        .finish()
        .with_context(|| format!("calibrating from {}", name.display()))?;
    Ok(render(
        args,
        &result,
        skipped,
        first_skipped.map(|e| e.to_string()),
    ))
}

/// A static orientation's fit error above this (≈ 0.5 % of g, ten times what
/// a MEMS accelerometer's noise leaves after averaging) means a bad segment.
const LARGE_RESIDUAL_MPS2: f64 = 0.05;

fn render(args: &Args, c: &Calibration, skipped: u64, first_skipped: Option<String>) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# altifuse calibrate {}",
        crate::paths::input_name(&args.recording).display()
    );
    if skipped > 0 {
        let _ = writeln!(
            s,
            "# skipped {skipped} bad line(s), first: {}",
            first_skipped.unwrap_or_default()
        );
    }
    let _ = writeln!(
        s,
        "# {} IMU samples; {} static segment(s) of at least {} s in {} distinct orientation(s)",
        c.imu_samples,
        c.segments.len(),
        args.min_static_s,
        c.orientations
    );
    let _ = writeln!(
        s,
        "# static: accelerometer std <= {:.4} m/s2, gyro std <= {:.4} rad/s",
        c.accel_std_max_mps2, c.gyro_std_max_rps
    );
    let _ = writeln!(
        s,
        "#   seg  orient   t_start     t_end  samples      mean_x      mean_y      mean_z   residual"
    );
    for (i, seg) in c.segments.iter().enumerate() {
        let [x, y, z] = seg.mean_mps2;
        let _ = writeln!(
            s,
            "# {:5} {:7} {:9.2} {:9.2} {:8} {:11.5} {:11.5} {:11.5} {:+10.5}",
            i + 1,
            seg.orientation + 1,
            seg.t_start_s,
            seg.t_end_s,
            seg.samples,
            x,
            y,
            z,
            seg.residual_mps2
        );
    }
    let _ = writeln!(
        s,
        "# residual | |K^-1 (y - b)| - g |: rms {:.5} m/s2, max {:.5} m/s2 ({} degree(s) of freedom{})",
        c.rms_residual_mps2,
        c.max_residual_mps2,
        c.degrees_of_freedom,
        if c.degrees_of_freedom == 0 {
            ": exact fit, the residual proves nothing; use more orientations"
        } else {
            ""
        }
    );
    if c.max_residual_mps2 > LARGE_RESIDUAL_MPS2 {
        let _ = writeln!(
            s,
            "# WARNING: a residual above {LARGE_RESIDUAL_MPS2} m/s2: a segment may not be static \
             (try a larger --min-static-s or a smaller --max-accel-std), or the sensor does not \
             fit a bias + diagonal gain model"
        );
    }
    if let (Some(b), Some(k)) = (c.bias_std_mps2, c.gain_std) {
        let _ = writeln!(
            s,
            "# 1-sigma: bias [{:.5}, {:.5}, {:.5}] m/s2, gain [{:.6}, {:.6}, {:.6}]",
            b[0], b[1], b[2], k[0], k[1], k[2]
        );
    }
    let _ = match c.scale {
        Scale::GravityGiven => writeln!(
            s,
            "# scale: g given ({:.5} m/s2), gains absolute",
            c.config.gravity_mps2
        ),
        Scale::MeanGainOne => writeln!(
            s,
            "# scale: g not given, so the gains' mean is fixed to 1 and g is the recording's |y| \
             (only gain x g is observable); pass --gravity or --latitude for absolute gains"
        ),
    };
    let b = c.config.accel_bias_mps2;
    let k = c.config.accel_gain;
    let _ = writeln!(s, "[calibration]");
    let _ = writeln!(
        s,
        "accel_bias_mps2 = [{:.6}, {:.6}, {:.6}]",
        b[0], b[1], b[2]
    );
    let _ = writeln!(s, "accel_gain = [{:.7}, {:.7}, {:.7}]", k[0], k[1], k[2]);
    let _ = writeln!(s, "gravity_mps2 = {:.6}", c.config.gravity_mps2);
    s
}
