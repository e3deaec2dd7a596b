//! The scenarios: scripted, seeded human motion built from the C2
//! primitives of [`traj`](super::traj).
//!
//! Walking is a sequence of gait segments (level, stairs up/down, turning
//! in place) with one cadence each, crossfaded at the boundaries: the chest
//! bounces at the step frequency, sways sideways at the stride frequency,
//! surges forwards and backwards, and rotates (roll/yaw at stride
//! frequency, pitch at step frequency). On stairs each step's rise is a
//! smoothstep move on top of a smooth ramp, so the steps show in the
//! vertical velocity as in the paper's Fig. 10. Amplitudes and cadences are
//! drawn per segment from the seed.

use std::f64::consts::PI;

use nalgebra::Matrix3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use altifuse_pipeline::recording::TruthStep;

use super::traj::{Channel, Primitive, SMOOTHSTEP_PEAK_CURVATURE, SMOOTHSTEP_PEAK_SLOPE};
use super::Scenario;

/// Channels of the truth trajectory.
pub const H: usize = 0;
pub const X: usize = 1;
pub const Y: usize = 2;
pub const ROLL: usize = 3;
pub const PITCH: usize = 4;
pub const YAW: usize = 5;

/// A scenario's trajectory and what goes with it.
#[derive(Debug, Clone)]
pub struct Script {
    /// height, x, y (world ENU, m) and roll, pitch, yaw of the body (rad, ZYX).
    pub ch: [Channel; 6],
    /// Height at t = 0 (m above the floor of the start).
    pub h0: f64,
    /// Sensor axes expressed in the body frame (columns): sensor → body.
    pub mount: Matrix3<f64>,
    pub duration_s: f64,
    pub steps: Vec<TruthStep>,
    /// Weather trend (Pa/h) and slow wander amplitude (Pa) for this scenario.
    pub weather_drift_pa_per_h: f64,
    pub weather_wander_pa: f64,
}

/// Body frame: x forward, y left, z up. Chest strap / shirt pocket: the
/// sensor lies flat against the chest, its z axis pointing forward, x up.
fn chest_mount() -> Matrix3<f64> {
    Matrix3::new(0.0, 0.0, 1.0, 0.0, -1.0, 0.0, 1.0, 0.0, 0.0)
}

/// A phone held in front, screen tilted ~35° towards the face.
fn hand_mount() -> Matrix3<f64> {
    let a: f64 = 35f64.to_radians();
    // sensor z (screen normal) points up and back towards the user, y forward-up
    let z = nalgebra::Vector3::new(-a.sin(), 0.0, a.cos());
    let y = nalgebra::Vector3::new(a.cos(), 0.0, a.sin());
    let x = y.cross(&z);
    Matrix3::from_columns(&[x, y, z])
}

/// One gait segment of a walking bout.
#[derive(Debug, Clone, Copy)]
enum Gait {
    Level(usize),
    /// Stairs: steps, rise per step (negative: down).
    Stairs(usize, f64),
    /// Steps in place while turning by the angle (rad).
    Turn(usize, f64),
}

struct Builder {
    ch: [Channel; 6],
    t: f64,
    yaw: f64,
    rng: ChaCha8Rng,
    steps: Vec<TruthStep>,
}

impl Builder {
    fn new(rng: ChaCha8Rng) -> Self {
        Self {
            ch: Default::default(),
            t: 0.0,
            yaw: 0.0,
            rng,
            steps: Vec::new(),
        }
    }

    fn jitter(&mut self, x: f64, rel: f64) -> f64 {
        x * (1.0 + self.rng.gen_range(-rel..=rel))
    }

    fn mv(&mut self, c: usize, t0: f64, dur: f64, disp: f64) {
        self.ch[c].push(Primitive::Move { t0, dur, disp });
    }

    /// A move by `disp` and back, e.g. a weight shift or a fidget.
    fn there_and_back(&mut self, c: usize, t0: f64, dur: f64, disp: f64) {
        self.mv(c, t0, dur, disp);
        self.mv(c, t0 + dur, dur, -disp);
    }

    /// Standing still for `dur`; `fidget` adds the weight shifts and small
    /// trunk rotations of a standing person (none for a device on a table).
    fn stand(&mut self, dur: f64, fidget: f64) {
        let end = self.t + dur;
        if fidget > 0.0 {
            let mut t = self.t + self.rng.gen_range(0.3..1.5);
            while t + 2.5 < end {
                let d = self.rng.gen_range(0.6..1.2);
                let dh = self.rng.gen_range(-0.012..0.012) * fidget;
                let dr = self.rng.gen_range(-1.5..1.5f64).to_radians() * fidget;
                let dp = self.rng.gen_range(-1.5..1.5f64).to_radians() * fidget;
                let dx = self.rng.gen_range(-0.02..0.02) * fidget;
                self.there_and_back(H, t, d, dh);
                self.there_and_back(ROLL, t, d, dr);
                self.there_and_back(PITCH, t + 0.1, d, dp);
                self.there_and_back(X, t, d, dx * self.yaw.cos());
                self.there_and_back(Y, t, d, dx * self.yaw.sin());
                t += 2.0 * d + self.rng.gen_range(0.3..2.5);
            }
        }
        self.t = end;
    }

    /// One walking bout; starts and ends standing.
    fn walk(&mut self, segs: &[Gait]) {
        // per-bout gait style
        let bounce = self.rng.gen_range(0.035..0.05); // chest vertical excursion, peak-to-peak (m)
        let step_len = self.rng.gen_range(0.65..0.75); // level step length (m)
        let harmonic = self.rng.gen_range(0.1..0.25); // 2nd harmonic share of the bounce
        let h_phase = self.rng.gen_range(0.0..2.0 * PI);
        let mut vel = [0.0f64; 2]; // world horizontal velocity at the current boundary
        let mut stride_phase = 0.0f64; // phase of the stride-frequency sway
        for (i, seg) in segs.iter().enumerate() {
            let (n, cadence) = match *seg {
                Gait::Level(n) => (n, self.jitter(1.8, 0.05)),
                Gait::Stairs(n, r) if r > 0.0 => (n, self.jitter(1.5, 0.06)),
                Gait::Stairs(n, _) => (n, self.jitter(1.75, 0.06)),
                Gait::Turn(n, _) => (n, self.jitter(1.4, 0.05)),
            };
            let ts = 1.0 / cadence;
            let t_start = self.t;
            let t_end = t_start + n as f64 * ts;
            let r = 0.5 * ts; // crossfade half-width
            let w = 2.0 * PI * cadence;
            // vertical
            let (bounce_amp, speed, rise) = match *seg {
                Gait::Level(n) => {
                    let pace = (0.4 + 0.15 * n as f64).min(1.0);
                    (bounce * pace.max(0.8), pace * step_len * cadence, 0.0)
                }
                Gait::Stairs(_, rise) => (0.3 * bounce, 0.28 * cadence, rise),
                // a quarter turn is walked through at reduced speed, an about-turn in place
                Gait::Turn(_, a) if a.abs() <= PI / 2.0 + 1e-9 => {
                    (0.6 * bounce, 0.6 * step_len * cadence, 0.0)
                }
                Gait::Turn(_, _) => (0.4 * bounce, 0.0, 0.0),
            };
            // lowest at each foot placement (t_start + k·ts), highest mid-stance
            self.ch[H].push(Primitive::Osc {
                t0: t_start - r,
                t1: t_end + r,
                ramp: 2.0 * r,
                offset: bounce_amp / 2.0,
                amp: bounce_amp / 2.0,
                freq: cadence,
                phase: -PI / 2.0 - w * r,
            });
            self.ch[H].push(Primitive::Osc {
                t0: t_start - r,
                t1: t_end + r,
                ramp: 2.0 * r,
                offset: 0.0,
                amp: harmonic * bounce_amp / 2.0,
                freq: 2.0 * cadence,
                phase: h_phase,
            });
            if rise != 0.0 {
                // 60 % of each step's rise as its own smoothstep move, 40 % as a ramp
                let beta = 0.6;
                let v = (1.0 - beta) * rise / ts;
                self.ch[H].push(Primitive::VelStep {
                    t0: t_start - r,
                    dur: ts,
                    dv: v,
                });
                self.ch[H].push(Primitive::VelStep {
                    t0: t_end - r,
                    dur: ts,
                    dv: -v,
                });
                for k in 0..n {
                    let tk = t_start + k as f64 * ts;
                    self.mv(H, tk + 0.1 * ts, 0.8 * ts, beta * rise);
                }
                // trunk leans forward on stairs (more going up)
                let lean = if rise > 0.0 { 8f64 } else { 3.0 }.to_radians();
                self.mv(PITCH, t_start - r, ts, lean);
                self.mv(PITCH, t_end - r, ts, -lean);
            }
            for k in 0..n {
                self.steps.push(TruthStep {
                    t_s: t_start + k as f64 * ts,
                    rise_m: rise,
                });
            }
            // horizontal velocity change at the segment start (world frame):
            // over two steps (gait initiation peaks at ~2.5 m/s²), over the
            // whole turn when turning; short level segments are walked slowly
            let heading = match *seg {
                Gait::Turn(_, a) => self.yaw + a,
                _ => self.yaw,
            };
            let dir = [heading.cos(), heading.sin()];
            let new_vel = [speed * dir[0], speed * dir[1]];
            let ramp = match *seg {
                Gait::Turn(..) => (t_end - t_start).max(2.0 * ts),
                _ => 2.0 * ts,
            };
            for (c, j) in [(X, 0), (Y, 1)] {
                let dv = new_vel[j] - vel[j];
                if dv != 0.0 {
                    self.ch[c].push(Primitive::VelStep {
                        t0: t_start - r,
                        dur: ramp,
                        dv,
                    });
                }
            }
            vel = new_vel;
            // forward surge at step frequency, lateral sway at stride frequency
            let surge = 0.012 * speed.min(1.3) / 1.3;
            let sway = 0.02;
            let side = [-dir[1], dir[0]];
            for (c, j) in [(X, 0), (Y, 1)] {
                self.ch[c].push(Primitive::Osc {
                    t0: t_start - r,
                    t1: t_end + r,
                    ramp: 2.0 * r,
                    offset: 0.0,
                    amp: surge * dir[j],
                    freq: cadence,
                    phase: -w * r,
                });
                self.ch[c].push(Primitive::Osc {
                    t0: t_start - r,
                    t1: t_end + r,
                    ramp: 2.0 * r,
                    offset: 0.0,
                    amp: sway * side[j],
                    freq: cadence / 2.0,
                    phase: stride_phase - 0.5 * w * r,
                });
            }
            // trunk rotation: roll and yaw at stride frequency, pitch at step frequency
            for (c, amp, f, ph) in [
                (ROLL, 2.0f64, cadence / 2.0, stride_phase),
                (YAW, 3.0, cadence / 2.0, stride_phase + PI / 2.0),
                (PITCH, 1.0, cadence, 0.0),
            ] {
                self.ch[c].push(Primitive::Osc {
                    t0: t_start - r,
                    t1: t_end + r,
                    ramp: 2.0 * r,
                    offset: 0.0,
                    amp: amp.to_radians(),
                    freq: f,
                    phase: ph - 2.0 * PI * f * r,
                });
            }
            stride_phase += PI * n as f64;
            if let Gait::Turn(_, angle) = *seg {
                self.mv(YAW, t_start, t_end - t_start, angle);
                self.yaw += angle;
            }
            self.t = t_end;
            // stop at the end of the bout, over two steps' time
            if i + 1 == segs.len() {
                for (c, j) in [(X, 0), (Y, 1)] {
                    if vel[j] != 0.0 {
                        self.ch[c].push(Primitive::VelStep {
                            t0: t_end - ts,
                            dur: 2.0 * ts,
                            dv: -vel[j],
                        });
                    }
                }
                self.t = t_end + ts;
            }
        }
    }

    /// `n` squats: chest down ~0.3 m and up, trunk leaning forward.
    fn squats(&mut self, n: usize) {
        for _ in 0..n {
            // quick partial squats (paper: five in ~7 s): chest 0.28–0.38 m
            // down and up, peaks of ~4–6 m/s²
            let depth = self.rng.gen_range(0.28..0.38);
            let down = self.rng.gen_range(0.65..0.75);
            let up = self.rng.gen_range(0.62..0.72);
            let lean = self.rng.gen_range(15.0..25.0f64).to_radians();
            self.mv(H, self.t, down, -depth);
            self.mv(PITCH, self.t, down, lean);
            self.mv(H, self.t + down, up, depth);
            self.mv(PITCH, self.t + down, up, -lean);
            self.t += down + up + self.rng.gen_range(0.1..0.3);
        }
    }

    /// Sitting down on a chair: chest ~0.45 m lower, trunk leans forward then back.
    fn sit_down(&mut self) -> f64 {
        let drop = self.rng.gen_range(0.4..0.5);
        let d = self.rng.gen_range(1.3..1.8);
        self.mv(H, self.t, d, -drop);
        self.there_and_back(PITCH, self.t, d / 2.0, 25f64.to_radians());
        self.mv(PITCH, self.t + d, 0.8, -8f64.to_radians());
        self.t += d + 0.8;
        drop
    }

    fn stand_up(&mut self, drop: f64) {
        let d = self.rng.gen_range(1.2..1.6);
        self.mv(PITCH, self.t, 0.5, 8f64.to_radians());
        self.there_and_back(PITCH, self.t + 0.5, d / 2.0, 25f64.to_radians());
        self.mv(H, self.t + 0.5, d, drop);
        self.t += d + 0.5;
    }

    /// Seated at a desk: typing, leaning, reaching; the chest barely moves vertically.
    fn seated(&mut self, dur: f64) {
        let end = self.t + dur;
        let mut t = self.t + 0.5;
        while t + 3.0 < end {
            let d = self.rng.gen_range(0.8..2.0);
            let x = self.rng.gen_range(-0.03..0.03);
            self.there_and_back(H, t, d, x);
            let x = self.rng.gen_range(-6.0..6.0f64).to_radians();
            self.there_and_back(PITCH, t, d, x);
            let x = self.rng.gen_range(-3.0..3.0f64).to_radians();
            self.there_and_back(ROLL, t, d, x);
            let x = self.rng.gen_range(-15.0..15.0f64).to_radians();
            self.there_and_back(YAW, t, d, x);
            t += 2.0 * d + self.rng.gen_range(0.5..5.0);
        }
        self.t = end;
    }

    /// An elevator ride of `dist` m (negative: down), standing still inside.
    /// Peak acceleration ~1 m/s² (jerk-limited smoothstep velocity ramps),
    /// cruise ~1.5 m/s, lower on short rides so the cruise is reached.
    fn ride(&mut self, dist: f64) {
        let amax = self.jitter(1.0, 0.1);
        let vmax = self.jitter(1.5, 0.05);
        let d = dist.abs();
        let v = vmax.min((d * amax / SMOOTHSTEP_PEAK_SLOPE).sqrt());
        let ta = SMOOTHSTEP_PEAK_SLOPE * v / amax;
        let t_dec = d / v; // start of the deceleration after the start
        let s = dist.signum();
        self.ch[H].push(Primitive::VelStep {
            t0: self.t,
            dur: ta,
            dv: s * v,
        });
        self.ch[H].push(Primitive::VelStep {
            t0: self.t + t_dec,
            dur: ta,
            dv: -s * v,
        });
        // knees give a little at the start and end of the acceleration
        let dur = t_dec + ta;
        let t0 = self.t;
        self.stand(dur, 0.3);
        self.there_and_back(PITCH, t0, 0.6, 1f64.to_radians());
    }

    /// The device lifted by hand: a move of the height by `dh` over `dur`
    /// with the hand's horizontal wander and wrist rotation.
    fn hand_move(&mut self, dh: f64, dur: f64, rot_deg: f64) {
        self.mv(H, self.t, dur, dh);
        for c in [X, Y] {
            let d = self.rng.gen_range(-0.15..0.15);
            self.there_and_back(c, self.t, dur / 2.0, d);
        }
        for c in [ROLL, PITCH, YAW] {
            let d = self.rng.gen_range(-rot_deg..rot_deg).to_radians();
            self.there_and_back(c, self.t, dur / 2.0, d);
        }
        self.t += dur;
    }

    fn finish(self, h0: f64, mount: Matrix3<f64>, drift: f64, wander: f64) -> Script {
        Script {
            ch: self.ch,
            h0,
            mount,
            duration_s: self.t,
            steps: self.steps,
            weather_drift_pa_per_h: drift,
            weather_wander_pa: wander,
        }
    }
}

/// Paper experiment 2: chest-mounted, 3.42 m staircase with a landing
/// (2 × 10 steps of 0.171 m), five squats at the top, back down.
fn stairs(rng: ChaCha8Rng) -> Script {
    let rise = 3.42 / 20.0;
    let mut b = Builder::new(rng);
    b.stand(7.0, 1.0); // paper: first 7 s without motion
    b.walk(&[
        Gait::Level(8),
        Gait::Stairs(10, rise),
        Gait::Level(1),
        Gait::Turn(3, PI),
        Gait::Stairs(10, rise),
        Gait::Level(3),
    ]);
    b.stand(4.0, 1.0);
    b.squats(5); // paper: top reached ~30 s after the start, squats 35–42 s
    b.stand(3.0, 1.0);
    b.walk(&[
        Gait::Turn(3, -PI),
        Gait::Level(2),
        Gait::Stairs(10, -rise),
        Gait::Level(1),
        Gait::Turn(3, PI),
        Gait::Stairs(10, -rise),
        Gait::Level(3),
        Gait::Turn(3, -PI),
    ]);
    b.stand(7.0, 1.0);
    // paper: −93 Pa/h during experiment 2
    b.finish(1.35, chest_mount(), -93.0, 0.0)
}

/// Paper experiment 1: on a table (1.10 m above the floor, as in the
/// paper), 20 s rest, ~8 s of rapid ±0.5 m moves by hand, back for 10 s,
/// then down to the floor, up to ~2 m and back to the table.
fn lift(rng: ChaCha8Rng) -> Script {
    let table = 1.10;
    let mut b = Builder::new(rng);
    b.stand(20.0, 0.0);
    b.hand_move(0.15, 0.8, 8.0); // picked up
    let mut level = 0.15;
    let end = b.t + 8.0;
    let mut up = true;
    while b.t < end {
        let amp = b.rng.gen_range(0.3..0.5);
        let target = if up { amp } else { -amp };
        // a hand's rapid move peaks at 6–9 m/s² (paper Fig. 4: |a| up to
        // ~20 m/s² with gravity); a smoothstep move peaks at 7.51·D/T²
        let a_peak = b.rng.gen_range(6.0..9.0);
        let dist: f64 = target - level;
        let dur = (SMOOTHSTEP_PEAK_CURVATURE * dist.abs() / a_peak)
            .sqrt()
            .max(b.rng.gen_range(0.5..0.7));
        b.hand_move(dist, dur, 15.0);
        level = target;
        up = !up;
    }
    b.hand_move(-level, 0.9, 8.0); // back onto the table
    b.stand(10.0, 0.0);
    b.hand_move(0.15, 0.8, 8.0);
    let floor = -table + b.rng.gen_range(0.05..0.15);
    b.hand_move(floor - 0.15, 1.6, 12.0);
    b.stand(1.0, 0.0);
    let top = 2.0 - table + b.rng.gen_range(-0.05..0.05);
    b.hand_move(top - floor, 2.2, 12.0);
    b.stand(1.0, 0.0);
    b.hand_move(-top, 1.5, 8.0);
    b.stand(12.0, 0.0);
    // paper: +190 Pa/h during experiment 1
    b.finish(table, Matrix3::identity(), 190.0, 0.0)
}

/// Floors a sequence of elevator rides visits: 1–4 floors per ride,
/// between floors 0 and 6, ending back on floor 0.
fn ride_plan(rng: &mut ChaCha8Rng, rides: usize) -> Vec<i32> {
    let mut floor = 0i32;
    let mut plan = Vec::new();
    for _ in 0..rides {
        let mut k = rng.gen_range(1..=4);
        if floor + k > 6 && floor - k < 0 {
            k = floor;
        }
        let up = floor + k <= 6 && (floor - k < 0 || rng.gen_bool(0.5));
        floor = if up { floor + k } else { floor - k };
        plan.push(floor);
    }
    while floor != 0 {
        floor = (floor - 4).max(0);
        plan.push(floor);
    }
    plan
}

/// Several elevator rides, phone in hand, standing inside.
fn elevator(rng: ChaCha8Rng) -> Script {
    let mut b = Builder::new(rng);
    let storey = b.rng.gen_range(3.0..4.0);
    b.stand(5.0, 1.0);
    b.walk(&[Gait::Level(5), Gait::Turn(3, PI)]);
    b.stand(4.0, 1.0); // doors close
    let n_rides = b.rng.gen_range(4..=5);
    let plan = ride_plan(&mut b.rng, n_rides);
    let mut floor = 0;
    for next in plan {
        b.ride((next - floor) as f64 * storey);
        floor = next;
        let pause = b.rng.gen_range(6.0..14.0);
        b.stand(pause, 1.0); // doors open and close, people shift weight
    }
    b.walk(&[Gait::Level(5), Gait::Turn(3, -PI)]);
    b.stand(5.0, 1.0);
    let drift = random_drift(&mut b.rng);
    b.finish(1.25, hand_mount(), drift, 0.0)
}

fn random_drift(rng: &mut ChaCha8Rng) -> f64 {
    let m = rng.gen_range(50.0..200.0);
    if rng.gen_bool(0.5) {
        m
    } else {
        -m
    }
}

/// A working day's quarter hour: desk work, corridors, floors changed by
/// stairs and by lift, weather drift with a slow wander. Phone in a shirt pocket.
fn office(rng: ChaCha8Rng) -> Script {
    let mut b = Builder::new(rng);
    let storey: f64 = b.rng.gen_range(3.2..3.8);
    let n_steps = (storey / 0.17).round() as usize;
    let rise = storey / n_steps as f64;
    let (n1, n2) = (n_steps / 2, n_steps - n_steps / 2);
    let stairs_up = [
        Gait::Level(8),
        Gait::Stairs(n1, rise),
        Gait::Level(1),
        Gait::Turn(3, PI),
        Gait::Stairs(n2, rise),
        Gait::Level(10),
        Gait::Turn(3, -PI),
    ];
    let stairs_down = [
        Gait::Level(10),
        Gait::Stairs(n1, -rise),
        Gait::Level(1),
        Gait::Turn(3, PI),
        Gait::Stairs(n2, -rise),
        Gait::Level(8),
        Gait::Turn(3, -PI),
    ];
    b.stand(5.0, 1.0);
    let d = b.sit_down();
    let t = b.rng.gen_range(100.0..130.0);
    b.seated(t);
    b.stand_up(d);
    b.walk(&[Gait::Level(14), Gait::Turn(2, PI / 2.0), Gait::Level(12)]);
    b.stand(3.0, 1.0);
    b.walk(&stairs_up); // floor 0 → 1 by stairs
    b.stand(20.0, 1.0); // a chat in the corridor
    let d = b.sit_down();
    let t = b.rng.gen_range(80.0..100.0);
    b.seated(t);
    b.stand_up(d);
    b.walk(&[Gait::Level(20), Gait::Turn(3, PI)]);
    b.stand(6.0, 1.0); // waiting for the lift
    b.walk(&[Gait::Level(3), Gait::Turn(3, -PI)]);
    b.stand(3.0, 1.0);
    b.ride(2.0 * storey); // floor 1 → 3 by lift
    b.stand(3.0, 1.0);
    b.walk(&[Gait::Level(18), Gait::Turn(2, PI / 2.0), Gait::Level(6)]);
    b.stand(60.0, 1.0); // a meeting, standing at a whiteboard
    let d = b.sit_down();
    let t = b.rng.gen_range(70.0..90.0);
    b.seated(t);
    b.stand_up(d);
    b.walk(&[Gait::Level(6), Gait::Turn(2, -PI / 2.0), Gait::Level(18)]);
    b.walk(&stairs_down); // floor 3 → 2 by stairs
    b.stand(4.0, 1.0);
    b.walk(&[Gait::Level(5), Gait::Turn(3, PI)]);
    b.stand(5.0, 1.0);
    b.ride(-2.0 * storey); // floor 2 → 0 by lift
    b.stand(3.0, 1.0);
    b.walk(&[Gait::Level(3), Gait::Turn(2, -PI / 2.0), Gait::Level(12)]);
    b.walk(&[Gait::Turn(3, -PI), Gait::Level(4)]);
    let d = b.sit_down();
    // the last desk session makes the quarter hour at least 620 s long
    let t = b.rng.gen_range(40.0..60.0f64).max(612.0 - b.t);
    b.seated(t);
    b.stand_up(d);
    b.stand(5.0, 1.0);
    let drift = random_drift(&mut b.rng);
    b.finish(1.35, chest_mount(), drift, 4.0)
}

/// Builds the scenario's script from its own random stream.
pub fn build(scenario: Scenario, rng: ChaCha8Rng) -> Script {
    match scenario {
        Scenario::Lift => lift(rng),
        Scenario::Stairs => stairs(rng),
        Scenario::Elevator => elevator(rng),
        Scenario::Office => office(rng),
    }
}
