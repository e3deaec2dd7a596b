//! Synthetic motion for the step classifier's tests: a body height built from
//! segments (standing, walking with a given rise per step, elevator rides,
//! squats, lifting the device), its acceleration by differentiation, and a
//! fused-estimate-like height with slow correlated noise.

#![allow(dead_code)]

use altifuse_pipeline::events::{EventKind, EventMode, StepEvent};
use altifuse_pipeline::wire::{Header, HeightEstimate, VerticalAccel};
use altifuse_stages::steps::{StepClassifier, StepConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

pub const FS: f64 = 200.0;

#[derive(Debug, Clone, Copy)]
pub enum Seg {
    Stand(f64),
    /// Steps, cadence (Hz), rise per step (m).
    Walk(u32, f64, f64),
    /// Height change (m), cruise speed (m/s), ramp time (s).
    Elevator(f64, f64, f64),
    /// Count, depth (m), period (s) — then back at the same height.
    Squats(u32, f64, f64),
    /// Lift the device by (m) over (s), and hold it there.
    Lift(f64, f64),
}

/// The truth: a footfall at `t` changes the level by `rise`.
#[derive(Debug, Clone, Copy)]
pub struct TruthStep {
    pub t: f64,
    pub rise: f64,
}

pub struct Motion {
    pub t: Vec<f64>,
    pub h: Vec<f64>,
    pub steps: Vec<TruthStep>,
    /// Times where one segment ends and the next begins.
    pub boundaries: Vec<f64>,
}

/// Body height for the segments at `FS`. The level (without the walking
/// bob) is smoothed with a 0.15 s Gaussian so that no motion starts with
/// an infinite acceleration.
pub fn motion(segs: &[Seg]) -> Motion {
    let dt = 1.0 / FS;
    let mut level = Vec::new();
    let mut bob = Vec::new();
    let mut steps = Vec::new();
    let mut h = 0.0f64;
    let mut boundaries = Vec::new();
    for seg in segs {
        boundaries.push(level.len() as f64 * dt);
        match *seg {
            Seg::Stand(d) => {
                for _ in 0..(d * FS) as usize {
                    level.push(h);
                    bob.push(0.0);
                }
            }
            Seg::Walk(n, f, rise) => {
                let dur = n as f64 / f;
                let n_s = (dur * FS).round() as usize;
                let t0 = level.len() as f64 * dt;
                for k in 0..n_s {
                    let tp = k as f64 * dt;
                    level.push(h + rise * f * tp);
                    // Lowest (footfall, acceleration peak) at (k + ½)/f.
                    bob.push(0.025 * ((2.0 * std::f64::consts::PI * f * tp).cos() - 1.0));
                }
                for k in 0..n {
                    steps.push(TruthStep {
                        t: t0 + (k as f64 + 0.5) / f,
                        rise,
                    });
                }
                h += rise * n as f64;
            }
            Seg::Elevator(dh, v, ramp) => {
                let cruise = (dh.abs() - v * ramp) / v;
                assert!(cruise > 0.0, "ride too short for its speed");
                let total = 2.0 * ramp + cruise;
                let mut x = h;
                let n_s = (total * FS).round() as usize;
                for k in 0..n_s {
                    let tp = k as f64 * dt;
                    let s = |u: f64| {
                        let u = u.clamp(0.0, 1.0);
                        u * u * (3.0 - 2.0 * u)
                    };
                    let speed = v * s(tp / ramp).min(s((total - tp) / ramp));
                    level.push(x);
                    bob.push(0.0);
                    x += dh.signum() * speed * dt;
                }
                h = x;
            }
            Seg::Squats(n, depth, period) => {
                for _ in 0..n {
                    for k in 0..(period * FS) as usize {
                        let u = k as f64 * dt / period;
                        level
                            .push(h - depth * 0.5 * (1.0 - (2.0 * std::f64::consts::PI * u).cos()));
                        bob.push(0.0);
                    }
                    for _ in 0..FS as usize {
                        level.push(h);
                        bob.push(0.0);
                    }
                }
            }
            Seg::Lift(dh, d) => {
                for k in 0..(d * FS) as usize {
                    let u = k as f64 * dt / d;
                    level.push(h + dh * 0.5 * (1.0 - (std::f64::consts::PI * u).cos()));
                    bob.push(0.0);
                }
                h += dh;
            }
        }
    }
    let level = gaussian(&level, 0.15 * FS);
    let h: Vec<f64> = level.iter().zip(&bob).map(|(l, b)| l + b).collect();
    let t = (0..h.len()).map(|i| i as f64 * dt).collect();
    Motion {
        t,
        h,
        steps,
        boundaries,
    }
}

fn gaussian(x: &[f64], sigma: f64) -> Vec<f64> {
    let r = (3.0 * sigma).ceil() as isize;
    let w: Vec<f64> = (-r..=r)
        .map(|k| (-(k as f64).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    let ws: f64 = w.iter().sum();
    let n = x.len() as isize;
    (0..n)
        .map(|i| {
            (-r..=r)
                .map(|k| x[(i + k).clamp(0, n - 1) as usize] * w[(k + r) as usize])
                .sum::<f64>()
                / ws
        })
        .collect()
}

/// How far the fused estimate is from the truth.
#[derive(Debug, Clone, Copy)]
pub struct Noise {
    /// Slow, smooth height error (std, m; correlated over seconds).
    pub height_m: f64,
    pub accel_mps2: f64,
    pub velocity_mps: f64,
}

pub const PHONE: Noise = Noise {
    height_m: 0.03,
    accel_mps2: 0.05,
    velocity_mps: 0.03,
};

pub const MTIG: Noise = Noise {
    height_m: 0.10,
    accel_mps2: 0.2,
    velocity_mps: 0.08,
};

/// The classifier's inputs for a motion, seeded.
pub fn inputs(m: &Motion, noise: Noise, seed: u64) -> Vec<(HeightEstimate, VerticalAccel)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n01 = Normal::new(0.0, 1.0).unwrap();
    let dt = 1.0 / FS;
    // A fused height error is smooth (integrated velocity error, baro at low
    // frequency): an OU process (2 s) through a 1 s low-pass, scaled to std.
    let (tau, tau2) = (2.0, 1.0);
    let phi = (-dt / tau).exp();
    let k2 = 1.0 - (-dt / tau2).exp();
    let scale = ((tau + tau2) / tau).sqrt();
    let mut ou = 0.0;
    let mut err = 0.0;
    let n = m.h.len();
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(n - 1));
            let v = (m.h[b] - m.h[a]) / ((b - a).max(1) as f64 * dt);
            let acc = if i == 0 || i == n - 1 {
                0.0
            } else {
                (m.h[i + 1] - 2.0 * m.h[i] + m.h[i - 1]) / (dt * dt)
            };
            ou = phi * ou + (1.0 - phi * phi).sqrt() * n01.sample(&mut rng);
            err += k2 * (ou - err);
            let header = Header {
                seq: i as u64 + 1,
                imu_count: i as u64 + 1,
                sensor_time_s: m.t[i],
                ..Header::default()
            };
            let a_noisy = acc + noise.accel_mps2 * n01.sample(&mut rng);
            (
                HeightEstimate {
                    header,
                    height_m: m.h[i] + scale * noise.height_m * err,
                    velocity_mps: v + noise.velocity_mps * n01.sample(&mut rng),
                    height_std_m: noise.height_m,
                    accel_up_mps2: a_noisy,
                    ..HeightEstimate::default()
                },
                VerticalAccel {
                    header,
                    accel_up_mps2: a_noisy,
                    specific_force_norm_mps2: 9.81 + a_noisy,
                    ..VerticalAccel::default()
                },
            )
        })
        .collect()
}

/// Runs the classifier over inputs, `finish` included.
pub fn classify(cfg: &StepConfig, inputs: &[(HeightEstimate, VerticalAccel)]) -> Vec<StepEvent> {
    let mut c = StepClassifier::new(cfg).expect("valid config");
    let mut out = Vec::new();
    for (e, v) in inputs {
        c.push(e, v, &mut |ev| out.push(*ev));
    }
    c.finish(&mut |ev| out.push(*ev));
    out
}

pub fn steps_of(evs: &[StepEvent]) -> Vec<StepEvent> {
    evs.iter()
        .filter(|e| e.kind() == Some(EventKind::Step))
        .copied()
        .collect()
}

pub fn transits_of(evs: &[StepEvent]) -> Vec<StepEvent> {
    evs.iter()
        .filter(|e| e.kind() == Some(EventKind::Transit))
        .copied()
        .collect()
}

/// Transits partition time: each has a span and none starts before the
/// previous one ended (steps do overlap them: a step is inside a transit).
pub fn assert_transits_disjoint(evs: &[StepEvent], what: &str) {
    let tr = transits_of(evs);
    for e in &tr {
        assert!(
            e.t_end_s > e.t_start_s,
            "{what}: a transit with no span: {}",
            describe(evs)
        );
    }
    for w in tr.windows(2) {
        assert!(
            w[1].t_start_s >= w[0].t_end_s,
            "{what}: transits {:.2}-{:.2} and {:.2}-{:.2} s overlap: {}",
            w[0].t_start_s,
            w[0].t_end_s,
            w[1].t_start_s,
            w[1].t_end_s,
            describe(evs)
        );
    }
}

pub fn count_mode(evs: &[StepEvent], m: EventMode) -> usize {
    evs.iter().filter(|e| e.mode() == Some(m)).count()
}

pub fn describe(evs: &[StepEvent]) -> String {
    transits_of(evs)
        .iter()
        .map(|e| {
            format!(
                "{} {:.1}-{:.1} {:+.2} m ({} steps)",
                e.mode().map_or("?", |m| m.name()),
                e.t_start_s,
                e.t_end_s,
                e.rise_m,
                e.steps
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// Runs records through the chain (`Estimator`) and the classifier. The
/// estimator does not expose its vertical acceleration, so a second
/// `Project` with the same configuration computes it from the same stamped
/// samples (the stage is deterministic: the same values as inside).
pub fn run_chain(
    records: &[altifuse_pipeline::recording::Record],
    cfg: &altifuse_pipeline::Config,
    step_cfg: &StepConfig,
) -> Vec<StepEvent> {
    run_chain_with(records, cfg, step_cfg, &mut |_| {})
}

/// [`run_chain`], showing every fused estimate to `seen`.
pub fn run_chain_with(
    records: &[altifuse_pipeline::recording::Record],
    cfg: &altifuse_pipeline::Config,
    step_cfg: &StepConfig,
    seen: &mut impl FnMut(&HeightEstimate),
) -> Vec<StepEvent> {
    use altifuse_stages::steps::StepClassifier;
    use altifuse_stages::Estimator;
    let mut est = Estimator::new(cfg);
    let mut steps = StepClassifier::new(step_cfg).expect("valid step config");
    let mut out = HeightEstimate::default();
    let mut events = Vec::new();
    for r in records {
        if est.push(r, &mut out) {
            seen(&out);
            assert_eq!(est.last_vertical().header.seq, out.header.seq);
            steps.push(&out, est.last_vertical(), &mut |e| events.push(*e));
        }
    }
    steps.finish(&mut |e| events.push(*e));
    events
}
