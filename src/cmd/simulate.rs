//! `altifuse simulate`: a scenario through the seed's error model, written
//! as recording v1 with ground truth (FORMAT.md).

use std::path::PathBuf;

use anyhow::{bail, Context};

use altifuse_pipeline::recording::{Record, RecordingWriter};
use altifuse_pipeline::wire::BARO_REFERENCE;
use altifuse_stages::sim::{Disturbances, Exact, Scenario, SensorKind, SimSpec, Simulator};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario: lift, stairs, elevator or office.
    #[arg(long)]
    pub scenario: String,
    /// Sensor class: mtig (the paper's Xsens MTi-G) or phone.
    #[arg(long, default_value = "phone")]
    pub sensor: String,
    /// Random seed: the same seed gives the same recording.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output recording (v1); - writes standard output (the summary then goes to standard error).
    #[arg(long)]
    pub out: PathBuf,
    /// IMU sample rate, Hz.
    #[arg(long, default_value_t = 200.0)]
    pub imu_rate_hz: f64,
    /// Leave the AHRS quaternion empty (as a phone without a rotation vector),
    /// so the estimator must find the attitude from gyro and accelerometer.
    #[arg(long)]
    pub no_orientation: bool,
    /// Pressure transients per minute on the worn barometer (doors, lifts; 0.7–3.3 m, 0.2–1.5 s).
    #[arg(long, default_value_t = 0.0)]
    pub pressure_spikes_per_min: f64,
    /// Std of the IMU timestamp error, ms (clipped to ±0.45 sample periods).
    #[arg(long, default_value_t = 0.0)]
    pub imu_jitter_ms: f64,
    /// Probability that an IMU sample is lost.
    #[arg(long, default_value_t = 0.0)]
    pub imu_drop_prob: f64,
    /// A coloured error of the worn barometer besides its white noise:
    /// Gauss-Markov, this std in m (0 = none; the phones in ../shared/data
    /// show about 0.1 m). Its time constant: --baro-coloured-tau-s.
    #[arg(long, default_value_t = 0.0)]
    pub baro_coloured_m: f64,
    /// Time constant of --baro-coloured-m, s.
    #[arg(long, default_value_t = 3.0)]
    pub baro_coloured_tau_s: f64,
    /// The worn barometer's output low-passed (first-order IIR, this time
    /// constant in s; 0 = none), as a MEMS barometer's own IIR filter does:
    /// its samples then lag the pressure by about this much
    /// (`filter.baro_delay_s`, `altifuse check`).
    #[arg(long, default_value_t = 0.0)]
    pub baro_lowpass_s: f64,
    /// A noise-free reference barometer (the weather exactly), to see what
    /// the reference's noise costs (`altifuse-bench accuracy`'s error budget).
    #[arg(long)]
    pub exact_reference: bool,
    /// An AHRS quaternion without tilt error.
    #[arg(long)]
    pub exact_ahrs: bool,
}

fn names<T: Copy>(all: &[T], name: fn(T) -> &'static str) -> String {
    all.iter().map(|x| name(*x)).collect::<Vec<_>>().join(", ")
}

/// Counts of what was written.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Written {
    pub imu: u64,
    pub baro: u64,
    pub refbaro: u64,
    pub truth: u64,
    pub step: u64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let Some(scenario) = Scenario::from_name(&args.scenario) else {
        bail!(
            "unknown scenario {:?}: expected one of {}",
            args.scenario,
            names(&Scenario::ALL, Scenario::name)
        );
    };
    let Some(sensor) = SensorKind::from_name(&args.sensor) else {
        bail!(
            "unknown sensor {:?}: expected one of {}",
            args.sensor,
            names(&SensorKind::ALL, SensorKind::name)
        );
    };
    let spec = SimSpec {
        scenario,
        sensor,
        seed: args.seed,
        imu_rate_hz: args.imu_rate_hz,
    };
    let disturbances = Disturbances {
        pressure_spikes_per_min: args.pressure_spikes_per_min,
        imu_jitter_s: args.imu_jitter_ms / 1000.0,
        imu_drop_prob: args.imu_drop_prob,
        baro_coloured_m: args.baro_coloured_m,
        // the time constant is only one with a coloured error
        baro_coloured_tau_s: if args.baro_coloured_m != 0.0 {
            args.baro_coloured_tau_s
        } else {
            0.0
        },
        baro_lowpass_s: args.baro_lowpass_s,
    };
    let sim = Simulator::new(&spec)
        .and_then(|s| s.with_disturbances(disturbances))
        .context("cannot simulate")?
        .with_exact(Exact {
            reference: args.exact_reference,
            ahrs: args.exact_ahrs,
        });
    let duration = sim.duration_s();
    let mut w = RecordingWriter::new(crate::paths::create(&args.out, "recording")?)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    let mut header = vec![
        format!("simulated by altifuse {}", env!("CARGO_PKG_VERSION")),
        format!("scenario = {}", scenario.name()),
        format!("sensor = {}", sensor.name()),
        format!("seed = {}", args.seed),
        format!("imu_rate_hz = {}", args.imu_rate_hz),
        format!("duration_s = {duration:.3}"),
        format!(
            "quaternion = {}",
            if args.no_orientation {
                "omitted"
            } else {
                "AHRS, sensor -> ENU, with the tilt error below"
            }
        ),
    ];
    header.extend(sim.params().describe());
    if disturbances != Disturbances::default() {
        let mut line = format!(
            "disturbances = {} pressure spikes/min, IMU timestamp jitter {} ms, IMU drop probability {}",
            args.pressure_spikes_per_min, args.imu_jitter_ms, args.imu_drop_prob
        );
        if disturbances.baro_coloured_m > 0.0 {
            line += &format!(
                ", coloured barometer error {} m (tau {} s)",
                disturbances.baro_coloured_m, disturbances.baro_coloured_tau_s
            );
        }
        if disturbances.baro_lowpass_s > 0.0 {
            line += &format!(
                ", barometer low-passed (first order, tau {} s)",
                disturbances.baro_lowpass_s
            );
        }
        header.push(line);
    }
    header.push(format!(
        "truth steps = {} (step,t,rise_m: one row per foot placement)",
        sim.truth_steps().len()
    ));
    w.comment(&header.join("\n"))
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    let mut n = Written::default();
    for mut rec in sim {
        match &mut rec {
            Record::Imu(s) => {
                n.imu += 1;
                if args.no_orientation {
                    s.has_orientation = 0;
                }
            }
            Record::Baro(b) if b.source == BARO_REFERENCE => n.refbaro += 1,
            Record::Baro(_) => n.baro += 1,
            Record::Truth(_) => n.truth += 1,
            Record::Step(_) => n.step += 1,
            Record::Landmark(_) => {}
        }
        w.write(&rec)
            .with_context(|| format!("cannot write {}", args.out.display()))?;
    }
    w.flush()
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    let line = format!(
        "wrote {}: {} / {} seed {}, {duration:.1} s: {} imu ({} Hz), {} baro, {} refbaro, {} truth, {} step rows",
        crate::paths::output_name(&args.out),
        scenario.name(),
        sensor.name(),
        args.seed,
        n.imu,
        args.imu_rate_hz,
        n.baro,
        n.refbaro,
        n.truth,
        n.step
    );
    // with the recording on standard output, the summary goes beside it
    if crate::paths::is_std(&args.out) {
        eprintln!("{line}");
    } else {
        println!("{line}");
    }
    Ok(())
}
