//! Vertical transits: a contiguous change of height between two plateaus
//! (floors), classified as stairs, elevator or other.
//!
//! The fused height, smoothed, is kept as a short fixed-size history (one
//! entry per `history_dt_s`). A plateau is the height staying within
//! `plateau_band_m` for `settle_s`; when a new plateau is confirmed after
//! the previous one was left, the history between them is examined: where
//! the height left the old level and reached the new one (the transit), and
//! excursions that came back (squats, lifting the device) before or after it.
//! Decisions therefore come `settle_s` after the height settles, which is
//! what makes them robust to the fused height's noise.

use altifuse_pipeline::events::{EventMode, StepEvent};

use super::config::StepConfig;
use super::detector::Ema;

/// Entries of height history kept (at 0.1 s: 204.8 s, the longest transit examined in full).
pub const HISTORY_LEN: usize = 2048;
/// Step times kept for counting the steps of a transit.
pub const STEP_HISTORY_LEN: usize = 1024;
/// How far before the moment a plateau was left the departure is searched.
const LOOKBACK_S: f64 = 3.0;
/// Time constant with which a confirmed plateau's level follows slow drift.
const LEVEL_TAU_S: f64 = 10.0;
/// A new plateau's level is averaged from this fraction of `settle_s` on
/// (the arrival's tail stays out of it).
const LEVEL_FROM: f64 = 0.2;
/// At the end of the data, a plateau this long is accepted as the arrival.
const FINISH_MIN_S: f64 = 1.0;

#[derive(Debug, Clone, Copy, Default)]
struct Entry {
    t_s: f64,
    height_m: f64,
    velocity_mps: f64,
    /// Mean square of the band-limited acceleration, (m/s²)².
    accel_sq: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Block {
    t0_s: f64,
    n: u32,
    t: f64,
    h: f64,
    v: f64,
    a2: f64,
}

/// The plateau being tried: every entry since `seq0` within a range of
/// `plateau_band_m` (a range, not a distance from the first entry: else a
/// plateau started mid-squat would hold the whole squat).
#[derive(Debug, Clone, Copy, Default)]
struct Candidate {
    min_m: f64,
    max_m: f64,
    t0_s: f64,
    seq0: u64,
    sum_all: f64,
    n_all: u32,
    /// From `LEVEL_FROM · settle_s` on.
    sum_late: f64,
    n_late: u32,
    confirmed: bool,
}

impl Candidate {
    fn start(e: &Entry, seq: u64) -> Self {
        Self {
            min_m: e.height_m,
            max_m: e.height_m,
            t0_s: e.t_s,
            seq0: seq,
            sum_all: e.height_m,
            n_all: 1,
            ..Self::default()
        }
    }

    /// One more entry within the band; entries from `late_s` after the
    /// start also count towards the level.
    fn add(&mut self, e: &Entry, late_s: f64) {
        self.min_m = self.min_m.min(e.height_m);
        self.max_m = self.max_m.max(e.height_m);
        self.sum_all += e.height_m;
        self.n_all += 1;
        if e.t_s - self.t0_s >= late_s {
            self.sum_late += e.height_m;
            self.n_late += 1;
        }
    }

    fn level(&self) -> f64 {
        if self.n_late > 0 {
            self.sum_late / self.n_late as f64
        } else {
            self.sum_all / self.n_all.max(1) as f64
        }
    }
}

/// The last confirmed plateau.
#[derive(Debug, Clone, Copy)]
struct Settled {
    level_m: f64,
    /// The first history entry outside its band, once it was left.
    left_seq: Option<u64>,
}

#[derive(Debug, Clone, Copy)]
struct Params {
    dt: f64,
    height_tau: f64,
    band: f64,
    settle: f64,
    near: f64,
    min_rise: f64,
    other_min: f64,
    stairs_min_steps: u32,
    stairs_per_m: f64,
    cruise_min: f64,
    speed_min: f64,
    rms_max: f64,
    floor_height: Option<f64>,
}

#[derive(Debug, Clone)]
pub struct TransitDetector {
    p: Params,
    smooth: Ema,
    block: Block,
    history: Box<[Entry]>,
    /// Entries pushed so far; the newest is `seq − 1`.
    seq: u64,
    candidate: Option<Candidate>,
    settled: Option<Settled>,
    step_times: Box<[f64]>,
    n_steps: u64,
    /// Direction of the last step (+1 up, −1 down, 0 level, unknown or not
    /// height-blind).
    last_step_dir: i8,
    /// End of the last step that was climbing (see `record_step`).
    climb_t_s: f64,
    floor: i32,
}

impl TransitDetector {
    pub fn new(cfg: &StepConfig) -> Self {
        Self {
            p: Params {
                dt: cfg.history_dt_s,
                height_tau: cfg.height_tau_s,
                band: cfg.plateau_band_m,
                settle: cfg.settle_s,
                near: cfg.near_m,
                min_rise: cfg.min_rise_m(),
                other_min: cfg.other_min_excursion_m,
                stairs_min_steps: cfg.stairs_min_steps,
                stairs_per_m: cfg.stairs_steps_per_m,
                cruise_min: cfg.elevator_cruise_min_s,
                speed_min: cfg.elevator_speed_min_mps,
                rms_max: cfg.elevator_accel_rms_max_mps2,
                floor_height: cfg.floor_height_m,
            },
            smooth: Ema::default(),
            block: Block::default(),
            // Allocated once here; the per-sample path only indexes them.
            history: vec![Entry::default(); HISTORY_LEN].into_boxed_slice(),
            seq: 0,
            candidate: None,
            settled: None,
            step_times: vec![0.0; STEP_HISTORY_LEN].into_boxed_slice(),
            n_steps: 0,
            last_step_dir: 0,
            climb_t_s: f64::NEG_INFINITY,
            floor: 0,
        }
    }

    /// The floor counted from 0 at the start (only meaningful with a floor height).
    pub fn floor(&self) -> i32 {
        self.floor
    }

    /// The height is not trusted (no barometer): forget the plateaus and the
    /// partial history block; the floor count stays. Detection restarts on
    /// the next plateau once heights are trusted again.
    pub fn suspend(&mut self) {
        self.candidate = None;
        self.settled = None;
        self.block = Block::default();
        self.smooth = Ema::default();
    }

    /// Records a detected step: its end time (for the stairs test), its
    /// direction (+1 up, −1 down, 0 level) and whether its rise came mostly
    /// from the accelerometer because the fused height is too noisy to
    /// resolve a stair (`height_blind`).
    ///
    /// Two such steps in a row going the same way mean the wearer is on
    /// stairs, not on a floor: a plateau can only be confirmed `settle_s`
    /// after them. With a 1 m barometer the fused height can stall for
    /// `settle_s` mid-flight, and the flight would split into two transits.
    /// Where the height does resolve a stair (its std a fraction of one) it
    /// is the better judge of a plateau, and steps do not interfere.
    pub fn record_step(&mut self, t_end_s: f64, dir: i8, height_blind: bool) {
        self.step_times[(self.n_steps % STEP_HISTORY_LEN as u64) as usize] = t_end_s;
        self.n_steps += 1;
        let dir = if height_blind { dir } else { 0 };
        if dir != 0 && dir == self.last_step_dir {
            self.climb_t_s = self.climb_t_s.max(t_end_s);
        }
        self.last_step_dir = dir;
    }

    /// One sample of fused height, velocity and band-limited acceleration.
    pub fn push(
        &mut self,
        t_s: f64,
        dt: f64,
        height_m: f64,
        velocity_mps: f64,
        accel_signal: f64,
        emit: &mut impl FnMut(StepEvent),
    ) {
        let h = self.smooth.update(height_m, dt, self.p.height_tau);
        let b = &mut self.block;
        if b.n == 0 {
            b.t0_s = t_s;
        }
        b.n += 1;
        b.t += t_s;
        b.h += h;
        b.v += velocity_mps;
        b.a2 += accel_signal * accel_signal;
        if t_s - b.t0_s >= self.p.dt * 0.999 {
            self.close_block(emit);
        }
    }

    /// End of the data: a transit that has arrived but not yet settled for
    /// `settle_s` is decided now.
    pub fn finish(&mut self, emit: &mut impl FnMut(StepEvent)) {
        if self.block.n > 0 {
            self.close_block(emit);
        }
        let (Some(c), Some(s)) = (self.candidate, self.settled) else {
            return;
        };
        let newest = self.seq.saturating_sub(1);
        let still_s = self.at(newest).t_s - self.still_since(&c);
        if !c.confirmed && s.left_seq.is_some() && still_s >= FINISH_MIN_S {
            self.decide(s, &c, newest, emit);
            self.settled = Some(Settled {
                level_m: c.level(),
                left_seq: None,
            });
            self.candidate = Some(Candidate {
                confirmed: true,
                ..c
            });
        }
    }

    /// Since when the candidate `c` counts as a plateau: its start, or the
    /// last climbing step when a plateau was left before it (mid-transit;
    /// before the first plateau there is no flight to split).
    fn still_since(&self, c: &Candidate) -> f64 {
        match self.settled {
            Some(Settled {
                left_seq: Some(_), ..
            }) => c.t0_s.max(self.climb_t_s),
            _ => c.t0_s,
        }
    }

    fn close_block(&mut self, emit: &mut impl FnMut(StepEvent)) {
        let b = std::mem::take(&mut self.block);
        let n = b.n as f64;
        let e = Entry {
            t_s: b.t / n,
            height_m: b.h / n,
            velocity_mps: b.v / n,
            accel_sq: b.a2 / n,
        };
        let seq = self.seq;
        self.history[(seq % HISTORY_LEN as u64) as usize] = e;
        self.seq += 1;
        self.on_entry(&e, seq, emit);
    }

    fn at(&self, seq: u64) -> &Entry {
        &self.history[(seq % HISTORY_LEN as u64) as usize]
    }

    fn oldest(&self) -> u64 {
        self.seq.saturating_sub(HISTORY_LEN as u64)
    }

    fn on_entry(&mut self, e: &Entry, seq: u64, emit: &mut impl FnMut(StepEvent)) {
        let p = self.p;
        let Some(mut c) = self.candidate else {
            self.candidate = Some(Candidate::start(e, seq));
            return;
        };
        // Unconfirmed: the range must stay within the band; confirmed: the
        // height within half the band of the plateau's (drift-following) level.
        let outside = match (c.confirmed, self.settled) {
            (true, Some(s)) => (e.height_m - s.level_m).abs() > 0.5 * p.band,
            _ => c.max_m.max(e.height_m) - c.min_m.min(e.height_m) > p.band,
        };
        if outside {
            if c.confirmed {
                if let Some(s) = self.settled.as_mut() {
                    s.left_seq = Some(seq);
                }
            }
            self.candidate = Some(Candidate::start(e, seq));
            return;
        }
        c.add(e, LEVEL_FROM * p.settle);
        if c.confirmed {
            if let Some(s) = self.settled.as_mut() {
                // Follow slow drift so that it does not break the plateau.
                let k = 1.0 - (-p.dt / LEVEL_TAU_S).exp();
                s.level_m += k * (e.height_m - s.level_m);
            }
        } else if e.t_s - self.still_since(&c) >= p.settle {
            let level = c.level();
            if let Some(s) = self.settled {
                if s.left_seq.is_some() {
                    self.decide(s, &c, seq, emit);
                }
            }
            self.settled = Some(Settled {
                level_m: level,
                left_seq: None,
            });
            c.confirmed = true;
        }
        self.candidate = Some(c);
    }

    /// What happened between the plateau `old` (left at `old.left_seq`) and
    /// the candidate `new` that has just settled; `now` is the newest entry.
    fn decide(
        &mut self,
        old: Settled,
        new: &Candidate,
        now: u64,
        emit: &mut impl FnMut(StepEvent),
    ) {
        let p = self.p;
        let left = old.left_seq.unwrap_or(new.seq0);
        let lookback = (LOOKBACK_S / p.dt).ceil() as u64;
        let scan0 = left.saturating_sub(lookback).max(self.oldest());
        let new_level = new.level();
        let rise = new_level - old.level_m;
        if rise.abs() < p.min_rise {
            self.excursion(scan0, now, old.level_m, Some(rise), emit);
            return;
        }
        // Departure: the last time at the old level; arrival: the first time at the new one.
        let near_old = |d: &Self, i: u64| (d.at(i).height_m - old.level_m).abs() <= p.near;
        let near_new = |d: &Self, i: u64| (d.at(i).height_m - new_level).abs() <= p.near;
        let start = (scan0..=new.seq0.max(scan0))
            .rev()
            .find(|&i| near_old(self, i))
            .unwrap_or(scan0);
        let end = (start..=now)
            .find(|&i| near_new(self, i))
            .unwrap_or(new.seq0.max(start));
        self.excursion(scan0, start, old.level_m, None, emit);

        let (t0, t1) = (self.at(start).t_s, self.at(end).t_s);
        let steps = self.steps_between(t0, t1);
        let dir = rise.signum();
        let mut v_peak = 0.0f64;
        let mut a2 = 0.0;
        for i in start..=end {
            let e = self.at(i);
            v_peak = v_peak.max(dir * e.velocity_mps);
            a2 += e.accel_sq;
        }
        let n = (end - start + 1) as f64;
        let accel_rms = (a2 / n).sqrt();
        let cruise_thr = p.speed_min.max(0.6 * v_peak);
        let cruise_s = (start..=end)
            .filter(|&i| dir * self.at(i).velocity_mps >= cruise_thr)
            .count() as f64
            * p.dt;
        let stairs_need = (p.stairs_per_m * rise.abs())
            .ceil()
            .max(p.stairs_min_steps as f64);
        let mode = if steps as f64 >= stairs_need {
            EventMode::Stairs
        } else if v_peak >= p.speed_min && cruise_s >= p.cruise_min && accel_rms <= p.rms_max {
            EventMode::Elevator
        } else {
            EventMode::Other
        };
        let floor_change = match (mode, p.floor_height) {
            (EventMode::Other, _) | (_, None) => 0,
            (_, Some(fh)) => {
                let n = (rise / fh).round() as i32;
                // Past the minimum rise it is at least one floor.
                if n == 0 {
                    dir as i32
                } else {
                    n
                }
            }
        };
        self.floor += floor_change;
        let mut ev = StepEvent::new(mode, t0, t1, rise);
        ev.steps = steps;
        ev.floor_change = floor_change;
        ev.floor = self.floor;
        emit(ev);

        self.excursion(end, now, new_level, None, emit);
    }

    /// Reports an excursion from `level` within entries `a..=b` that went at
    /// least `other_min` away, as an `other` transit. `rise`: the height
    /// change to report (default: between the excursion's ends).
    fn excursion(
        &mut self,
        a: u64,
        b: u64,
        level: f64,
        rise: Option<f64>,
        emit: &mut impl FnMut(StepEvent),
    ) {
        let p = self.p;
        if b <= a {
            return;
        }
        let off = |d: &Self, i: u64| (d.at(i).height_m - level).abs();
        let max = (a..=b).map(|i| off(self, i)).fold(0.0, f64::max);
        // Moved, as the accelerometer saw it: not the fused height's slow noise.
        let v_peak = (a..=b)
            .map(|i| self.at(i).velocity_mps.abs())
            .fold(0.0, f64::max);
        if max < p.other_min || v_peak < p.speed_min {
            return;
        }
        let first = (a..=b).find(|&i| off(self, i) > p.near).unwrap_or(a);
        let last = (a..=b).rev().find(|&i| off(self, i) > p.near).unwrap_or(b);
        let (s, e) = (first.saturating_sub(1).max(a), (last + 1).min(b));
        let (t0, t1) = (self.at(s).t_s, self.at(e).t_s);
        let rise = rise.unwrap_or(self.at(e).height_m - self.at(s).height_m);
        let mut ev = StepEvent::new(EventMode::Other, t0, t1, rise);
        ev.steps = self.steps_between(t0, t1);
        ev.floor = self.floor;
        emit(ev);
    }

    fn steps_between(&self, t0: f64, t1: f64) -> u32 {
        let kept = self.n_steps.min(STEP_HISTORY_LEN as u64);
        let mut n = 0;
        for k in 0..kept {
            let t = self.step_times[((self.n_steps - 1 - k) % STEP_HISTORY_LEN as u64) as usize];
            if t < t0 {
                break;
            }
            if t <= t1 {
                n += 1;
            }
        }
        n
    }
}
