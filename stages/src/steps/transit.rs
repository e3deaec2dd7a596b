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
//!
//! A walked change of level (stairs, or a walked half-flight below the
//! minimum rise) is held back until it is known whether it goes on: a
//! floor's two flights with a landing between them are one transit (issue
//! 6: "a contiguous change of height"). If the height leaves the landing
//! again the same way within `landing_max_s` of the arrival, with nothing
//! else in between (no excursion: the landing stayed at one level), and
//! that next change is walked too, the two merge (start of the first, end
//! of the last, rise the sum). A walked transit is therefore published
//! `landing_max_s` after its arrival when the wearer stays on the floor (at
//! least `settle_s` after the height settles, as before), when the height
//! leaves the other way, or, when it went on, with the part it merged into.
//! Elevator rides, unwalked changes and excursions are never merged or held.
//!
//! An unwalked change is an elevator when the ride itself (the middle
//! `RIDE_SHARE` of the height change: walking in and out happens at the
//! levels) is smooth and takes long enough at a lift's speed; this is
//! judged from the height's own course, not the fused velocity (see
//! `ride_mode`). A powered ride stood on is the same to these sensors
//! whether it is a lift or an escalator: both are `elevator` (walking up an
//! escalator: `stairs`). A change that is neither stairs nor one clean ride
//! but has walking bouts in it is split at them (`split_at_walks`): walking
//! is not part of a ride, and walking too sparse for stairs is on a floor, so
//! several rides with the walks in and out between them (none of the floors
//! between settling for `settle_s`) come out as one ride each.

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
/// Share of a transit's height change that makes up the ride's cruise
/// (the rest: starting, stopping, and walking in and out at either level).
const RIDE_SHARE: f64 = 0.8;
/// Most walking bouts a transit is split at (more: not split; the events
/// one sample can decide are bounded, see `MAX_EVENTS_PER_SAMPLE`).
const MAX_SPLIT_BOUTS: usize = 3;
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

/// A walked change of level decided but not yet published: it may go on
/// after a landing.
#[derive(Debug, Clone, Copy)]
struct Part {
    /// Departure from the old level and arrival at the new one.
    t0_s: f64,
    t1_s: f64,
    /// When the height left (by half the plateau band) the level this part
    /// departs from: the end of the landing before it.
    left_s: f64,
    rise_m: f64,
    /// What is published when nothing merges with it (a sub-minimum
    /// half-flight is an `other` excursion as before, and may be none).
    alone: Option<StepEvent>,
    /// Two or more parts merged: published as one transit over their span.
    merged: bool,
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
    landing_max: f64,
    floor_height: Option<f64>,
    step_gap: f64,
    bout_min: usize,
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
    /// A walked change of level waiting for a possible continuation.
    pending: Option<Part>,
    step_times: Box<[f64]>,
    n_steps: u64,
    /// Direction of the last step (+1 up, −1 down, 0 level, unknown or not
    /// height-blind).
    last_step_dir: i8,
    /// End of the last step that was climbing (see `record_step`).
    climb_t_s: f64,
    /// End of the last transit published or held: the next one starts no
    /// earlier (transits are a partition of time into disjoint spans).
    covered_t_s: f64,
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
                landing_max: cfg.landing_max_s,
                floor_height: cfg.floor_height_m,
                step_gap: cfg.step_interval_max_s,
                bout_min: cfg.bout_min_peaks,
            },
            smooth: Ema::default(),
            block: Block::default(),
            // Allocated once here; the per-sample path only indexes them.
            history: vec![Entry::default(); HISTORY_LEN].into_boxed_slice(),
            seq: 0,
            candidate: None,
            settled: None,
            pending: None,
            step_times: vec![0.0; STEP_HISTORY_LEN].into_boxed_slice(),
            n_steps: 0,
            last_step_dir: 0,
            climb_t_s: f64::NEG_INFINITY,
            covered_t_s: f64::NEG_INFINITY,
            floor: 0,
        }
    }

    /// The floor counted from 0 at the start (only meaningful with a floor height).
    pub fn floor(&self) -> i32 {
        self.floor
    }

    /// The height is not trusted (no barometer): publish a held transit,
    /// forget the plateaus and the partial history block; the floor count
    /// stays. Detection restarts on the next plateau once heights are
    /// trusted again.
    pub fn suspend(&mut self, emit: &mut impl FnMut(StepEvent)) {
        self.flush(emit);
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
        if let (Some(c), Some(s)) = (self.candidate, self.settled) {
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
        self.flush(emit);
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
        self.check_landing(e, emit);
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
        let mut scan0 = left.saturating_sub(lookback).max(self.oldest());
        // The look back stops where the last transit ended: its span is not
        // examined twice (it would come out again as an overlapping `other`).
        while scan0 < left && self.at(scan0).t_s < self.covered_t_s {
            scan0 += 1;
        }
        let new_level = new.level();
        let rise = new_level - old.level_m;
        // Departure: the last time at the old level; arrival: the first time at the new one.
        let near_old = |d: &Self, i: u64| (d.at(i).height_m - old.level_m).abs() <= p.near;
        let near_new = |d: &Self, i: u64| (d.at(i).height_m - new_level).abs() <= p.near;
        let start = (scan0..=new.seq0.max(scan0))
            .rev()
            .find(|&i| near_old(self, i))
            .unwrap_or(scan0);
        // After the departure: a change within `near` of both levels has no
        // span, and the validated minimum rise keeps it out anyway.
        let end = (start + 1..=now)
            .find(|&i| near_new(self, i))
            .unwrap_or(new.seq0.max(start));
        let (t0, t1) = (self.at(start).t_s, self.at(end).t_s);
        let steps = self.steps_between(t0, t1);
        let stairs_need = (p.stairs_per_m * rise.abs())
            .ceil()
            .max(p.stairs_min_steps as f64);
        let walked = steps as f64 >= stairs_need;
        if rise.abs() < p.min_rise {
            let ev = self.excursion(scan0, now, old.level_m, Some(rise));
            // A walked change of level that stayed (not a return): half a
            // floor's flights, which may go on after the landing.
            if walked && rise.abs() >= p.other_min {
                self.offer(
                    Part {
                        t0_s: t0,
                        t1_s: t1,
                        left_s: self.at(left).t_s,
                        rise_m: rise,
                        alone: ev,
                        merged: false,
                    },
                    emit,
                );
            } else if let Some(ev) = ev {
                self.flush(emit);
                self.publish(ev, emit);
            }
            return;
        }
        if let Some(ev) = self.excursion(scan0, start, old.level_m, None) {
            // Something came between: the landing did not stay at one level.
            self.flush(emit);
            self.publish(ev, emit);
        }

        let mode = if walked {
            EventMode::Stairs
        } else {
            self.ride_mode(start, end, old.level_m, rise)
        };
        let mut ev = StepEvent::new(mode, t0, t1, rise);
        ev.steps = steps;
        if mode == EventMode::Stairs {
            self.offer(
                Part {
                    t0_s: t0,
                    t1_s: t1,
                    left_s: self.at(left).t_s,
                    rise_m: rise,
                    alone: Some(ev),
                    merged: false,
                },
                emit,
            );
        } else {
            match self.split_at_walks(start, end, old.level_m, new_level, emit) {
                Some(true) => {} // published as the rides between the walks
                Some(false) => {
                    // Walked in mid-ride, but no ride of a transit's rise on
                    // either side: not a clean ride.
                    ev = StepEvent::new(EventMode::Other, t0, t1, rise);
                    ev.steps = steps;
                    self.flush(emit);
                    self.publish(ev, emit);
                }
                None => {
                    self.flush(emit);
                    self.publish(ev, emit);
                }
            }
        }

        if let Some(ev) = self.excursion(end, now, new_level, None) {
            self.flush(emit);
            self.publish(ev, emit);
        }
    }

    /// A walked change of level: merged into the held one when it goes on
    /// the same way from its landing within `landing_max_s`; otherwise the
    /// held one is published and this one held in turn.
    fn offer(&mut self, part: Part, emit: &mut impl FnMut(StepEvent)) {
        if self.p.landing_max <= 0.0 {
            if let Some(ev) = part.alone {
                self.publish(ev, emit);
            }
            return;
        }
        if let Some(q) = self.pending {
            // The landing as `check_landing` measures it: arrival to leaving.
            if q.rise_m.signum() == part.rise_m.signum()
                && part.left_s - q.t1_s <= self.p.landing_max
            {
                self.pending = Some(Part {
                    t0_s: q.t0_s,
                    t1_s: part.t1_s,
                    left_s: q.left_s,
                    rise_m: q.rise_m + part.rise_m,
                    alone: None,
                    merged: true,
                });
                self.covered_t_s = self.covered_t_s.max(part.t1_s);
                return;
            }
            self.flush(emit);
        }
        self.covered_t_s = self.covered_t_s.max(part.t1_s);
        self.pending = Some(part);
    }

    /// While the plateau after a held transit holds: publish the transit
    /// once the wearer has stayed `landing_max_s` (an arrival, not a
    /// landing), or as soon as the height leaves the other way.
    fn check_landing(&mut self, e: &Entry, emit: &mut impl FnMut(StepEvent)) {
        let Some(q) = self.pending else {
            return;
        };
        let level = match (self.candidate, self.settled) {
            (
                Some(Candidate {
                    confirmed: true, ..
                }),
                Some(Settled {
                    level_m,
                    left_seq: None,
                }),
            ) => level_m,
            // Left the landing the same way: wait for where it arrives.
            _ => return,
        };
        let away = e.height_m - level;
        let leaving_back = away.abs() > 0.5 * self.p.band && away.signum() != q.rise_m.signum();
        if e.t_s - q.t1_s > self.p.landing_max || leaving_back {
            self.flush(emit);
        }
    }

    /// Publishes the held transit, if any.
    fn flush(&mut self, emit: &mut impl FnMut(StepEvent)) {
        let Some(q) = self.pending.take() else {
            return;
        };
        let ev = if q.merged {
            // Every part walked: stairs once the whole reaches a transit's rise.
            let mode = if q.rise_m.abs() >= self.p.min_rise {
                EventMode::Stairs
            } else {
                EventMode::Other
            };
            let mut ev = StepEvent::new(mode, q.t0_s, q.t1_s, q.rise_m);
            ev.steps = self.steps_between(q.t0_s, q.t1_s);
            Some(ev)
        } else {
            q.alone
        };
        if let Some(ev) = ev {
            self.publish(ev, emit);
        }
    }

    /// Emits a transit with the floor count updated by it.
    fn publish(&mut self, mut ev: StepEvent, emit: &mut impl FnMut(StepEvent)) {
        let floor_change = match (ev.mode(), self.p.floor_height) {
            (Some(EventMode::Stairs | EventMode::Elevator), Some(fh)) => {
                let n = (ev.rise_m / fh).round() as i32;
                // Past the minimum rise it is at least one floor.
                if n == 0 {
                    ev.rise_m.signum() as i32
                } else {
                    n
                }
            }
            _ => 0,
        };
        self.floor += floor_change;
        self.covered_t_s = self.covered_t_s.max(ev.t_end_s);
        ev.floor_change = floor_change;
        ev.floor = self.floor;
        emit(ev);
    }

    /// Reports an excursion from `level` within entries `a..=b` that went at
    /// least `other_min` away, as an `other` transit. `rise`: the height
    /// change to report (default: between the excursion's ends).
    fn excursion(&self, a: u64, b: u64, level: f64, rise: Option<f64>) -> Option<StepEvent> {
        let p = self.p;
        if b <= a {
            return None;
        }
        let off = |d: &Self, i: u64| (d.at(i).height_m - level).abs();
        let max = (a..=b).map(|i| off(self, i)).fold(0.0, f64::max);
        // Moved, as the accelerometer saw it: not the fused height's slow noise.
        let v_peak = (a..=b)
            .map(|i| self.at(i).velocity_mps.abs())
            .fold(0.0, f64::max);
        if max < p.other_min || v_peak < p.speed_min {
            return None;
        }
        let first = (a..=b).find(|&i| off(self, i) > p.near).unwrap_or(a);
        let last = (a..=b).rev().find(|&i| off(self, i) > p.near).unwrap_or(b);
        let (s, e) = (first.saturating_sub(1).max(a), (last + 1).min(b));
        let (t0, t1) = (self.at(s).t_s, self.at(e).t_s);
        let rise = rise.unwrap_or(self.at(e).height_m - self.at(s).height_m);
        let mut ev = StepEvent::new(EventMode::Other, t0, t1, rise);
        ev.steps = self.steps_between(t0, t1);
        Some(ev)
    }

    /// Elevator or other: a change of height by `rise` from `level` over
    /// entries `start..=end` with too few steps for stairs. Judged on the
    /// ride alone (walking in and out happens at the levels), from the
    /// height's own course: the fused velocity between barometer samples is
    /// the accelerometer's, too poor at a low IMU rate (a phone in a pocket
    /// at 10 Hz) to show the cruise. Elevator: the ride's part of the change
    /// takes at least `cruise_min` at a mean speed of at least `speed_min`,
    /// with smooth acceleration.
    fn ride_mode(&self, start: u64, end: u64, level: f64, rise: f64) -> EventMode {
        let p = self.p;
        let (a, b) = self.ride_span(start, end, level, rise);
        let cruise_s = self.at(b).t_s - self.at(a).t_s;
        let speed = RIDE_SHARE * rise.abs() / cruise_s.max(p.dt);
        let a2: f64 = (a..=b).map(|i| self.at(i).accel_sq).sum();
        let accel_rms = (a2 / (b - a + 1) as f64).sqrt();
        if speed >= p.speed_min && cruise_s >= p.cruise_min && accel_rms <= p.rms_max {
            EventMode::Elevator
        } else {
            EventMode::Other
        }
    }

    /// An unwalked transit (entries `start..=end`, from the level `old` to
    /// `new`) with walking bouts in its ride (between 10 % and 90 % of the
    /// change: walking in and out at the levels is outside it): a ride has
    /// no steps, and walking too sparse for stairs is walking on a floor, so
    /// each bout is a level between two rides (several rides with the walks
    /// out of one lift and into the next between them, no floor holding
    /// still for `settle_s`; the level is the height's mean over the bout).
    /// Every part between bouts that changes the height by a transit's rise
    /// is published, classified on its own: `Some(true)`. `Some(false)`:
    /// bouts but no such part (nothing published); `None`: no bout in the
    /// ride (or more than `MAX_SPLIT_BOUTS`).
    fn split_at_walks(
        &mut self,
        start: u64,
        end: u64,
        old: f64,
        new: f64,
        emit: &mut impl FnMut(StepEvent),
    ) -> Option<bool> {
        let p = self.p;
        let (a, b) = self.ride_span(start, end, old, new - old);
        let mut bouts = [(0.0, 0.0); MAX_SPLIT_BOUTS];
        let n = self.bouts_between(self.at(a).t_s, self.at(b).t_s, &mut bouts)?;
        if n == 0 {
            return None;
        }
        // (first entry, last entry, level at the start, level at the end)
        let mut parts = [(0u64, 0u64, 0.0f64, 0.0f64); MAX_SPLIT_BOUTS + 1];
        let (mut from, mut from_level) = (start, old);
        for (k, &(b0, b1)) in bouts[..n].iter().enumerate() {
            let s0 = self.entry_at(b0, start, end);
            let s1 = self.entry_at(b1, s0, end);
            let level = (s0..=s1).map(|i| self.at(i).height_m).sum::<f64>() / (s1 - s0 + 1) as f64;
            parts[k] = (from, s0, from_level, level);
            (from, from_level) = (s1, level);
        }
        parts[n] = (from, end, from_level, new);
        let parts = &parts[..=n];
        if !parts.iter().any(|q| (q.3 - q.2).abs() >= p.min_rise) {
            return Some(false);
        }
        self.flush(emit);
        for &(a, b, l0, l1) in parts {
            let rise = l1 - l0;
            if rise.abs() < p.min_rise || b <= a {
                continue;
            }
            let mode = self.ride_mode(a, b, l0, rise);
            let (t0, t1) = (self.at(a).t_s, self.at(b).t_s);
            let mut ev = StepEvent::new(mode, t0, t1, rise);
            ev.steps = self.steps_between(t0, t1);
            self.publish(ev, emit);
        }
        Some(true)
    }

    /// The walking bouts (first and last step's end) among the recorded
    /// steps ending within `t0..=t1`, in time order: runs of at least
    /// `bout_min_peaks` steps no more than `step_interval_max_s` apart.
    /// None when there are more than `bouts` holds.
    fn bouts_between(&self, t0: f64, t1: f64, bouts: &mut [(f64, f64)]) -> Option<usize> {
        let kept = self.n_steps.min(STEP_HISTORY_LEN as u64);
        let first = self.n_steps - kept;
        let mut n = 0;
        let mut run: Option<(f64, f64, usize)> = None;
        let mut close = |run: Option<(f64, f64, usize)>, n: &mut usize| -> bool {
            match run {
                Some((a, b, len)) if len >= self.p.bout_min => {
                    if *n == bouts.len() {
                        return false;
                    }
                    bouts[*n] = (a, b);
                    *n += 1;
                    true
                }
                _ => true,
            }
        };
        for k in first..self.n_steps {
            let t = self.step_times[(k % STEP_HISTORY_LEN as u64) as usize];
            if t < t0 || t > t1 {
                continue;
            }
            run = match run {
                Some((a, b, len)) if t - b <= self.p.step_gap => Some((a, t, len + 1)),
                r => {
                    if !close(r, &mut n) {
                        return None;
                    }
                    Some((t, t, 1))
                }
            };
        }
        close(run, &mut n).then_some(n)
    }

    /// The first entry in `a..=b` at or after `t` (else `b`).
    fn entry_at(&self, t: f64, a: u64, b: u64) -> u64 {
        (a..=b).find(|&i| self.at(i).t_s >= t).unwrap_or(b)
    }

    /// The ride itself within the transit `start..=end` from `level` by
    /// `rise`: from the last entry short of `(1 − RIDE_SHARE)/2` of the
    /// change to the first past `(1 + RIDE_SHARE)/2` of it.
    fn ride_span(&self, start: u64, end: u64, level: f64, rise: f64) -> (u64, u64) {
        let edge = 0.5 * (1.0 - RIDE_SHARE);
        let dir = rise.signum();
        let covered = |d: &Self, i: u64| dir * (d.at(i).height_m - level) / rise.abs();
        let a = (start..=end)
            .rev()
            .find(|&i| covered(self, i) < edge)
            .unwrap_or(start);
        let b = (a..=end)
            .find(|&i| covered(self, i) >= 1.0 - edge)
            .unwrap_or(end);
        (a, b)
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
