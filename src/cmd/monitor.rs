//! `altifuse monitor`: a live view of the running daemon, redrawn once a
//! second: the height now and its course over the last minute, the step
//! classifier's last transits (when one publishes on `<prefix>/events`),
//! each stage's rate and latency, and what the filter has done.
//!
//! On a terminal each frame replaces the last; otherwise (a pipe, a log)
//! the frames follow one another, separated by a blank line.

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;

use altifuse_pipeline::events::{EventKind, StepEvent};
use altifuse_pipeline::transport::{
    install_stop_handlers, is_eos, stop_requested, FilterHealth, StageStats, Transport, Waiter,
    ESTIMATE, EVENTS, FILTER, STAGE_ACQUIRE, STAGE_FUSE, STAGE_NAMES, STAGE_PROJECT, STATUS,
};
use altifuse_pipeline::wire::{monotonic_ns, HeightEstimate, EST_STATIONARY};

use crate::pipeline::stats::LossSplit;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The span of the height's course shown, seconds.
    #[arg(long, default_value_t = 60.0, value_name = "S")]
    pub window: f64,
    /// Show the floor the height is on, for floors of this height (default:
    /// `steps.floor_height_m`; unset: no floor line).
    #[arg(long, value_name = "M")]
    pub floor_height_m: Option<f64>,
    /// Stop after this many frames (default: until Ctrl-C).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub count: Option<u64>,
}

/// Columns of the height's course.
const COURSE_WIDTH: usize = 60;
/// One point of the course per this much sensor time, s.
const COURSE_STEP_S: f64 = 0.1;
/// The course's vertical scale spans at least this, m (so that the
/// barometer's centimetres do not fill it at rest).
const COURSE_MIN_SPAN_M: f64 = 0.2;
/// Transits shown.
const TRANSITS_SHOWN: usize = 3;
const BARS: [char; 8] = ['▁', '▂', '▃', '▄', '▅', '▆', '▇', '█'];

/// What the monitor has seen; [`Screen::render`] draws it. No I/O, so the
/// drawing is tested without a daemon.
pub struct Screen {
    prefix: String,
    window_s: f64,
    floor_height_m: Option<f64>,
    latest: Option<HeightEstimate>,
    /// (sensor time, height), one per [`COURSE_STEP_S`], the last window.
    course: VecDeque<(f64, f64)>,
    estimates: u64,
    /// Estimates missing: lost by this monitor, or before they reached it.
    lost: LossSplit,
    stages: [Option<StageStats>; STAGE_NAMES.len()],
    health: Option<FilterHealth>,
    classifier_seen: bool,
    transits: VecDeque<StepEvent>,
    /// Step events since the monitor attached: up, down, level.
    steps: [u64; 3],
    /// Seconds since the last estimate and the last stage report arrived
    /// (set by the caller before each frame).
    silent_s: (f64, f64),
    /// The end-of-stream marker came (a replay ended).
    ended: bool,
    /// The pid of the daemon holding the namespace's lock, if one runs
    /// (set by the caller before each frame).
    daemon: Option<u32>,
    /// CLOCK_MONOTONIC now (the stages stamp their reports on it), and how
    /// long the monitor has been attached, s (set before each frame).
    now_ns: u64,
    attached_s: f64,
}

/// The subscriber queue assumed until [`Screen::buffer`] says (`[ipc]`'s default).
const DEFAULT_BUFFER: usize = 256;

/// Silence longer than this is shown: the values are no longer live.
const STALE_S: f64 = 2.0;

impl Screen {
    pub fn new(prefix: &str, window_s: f64, floor_height_m: Option<f64>) -> Self {
        let points = (window_s / COURSE_STEP_S).ceil() as usize + 2;
        Self {
            prefix: prefix.to_owned(),
            window_s,
            floor_height_m,
            latest: None,
            course: VecDeque::with_capacity(points),
            estimates: 0,
            lost: LossSplit::new(DEFAULT_BUFFER),
            stages: [None; STAGE_NAMES.len()],
            silent_s: (0.0, 0.0),
            ended: false,
            daemon: None,
            now_ns: 0,
            attached_s: 0.0,
            health: None,
            classifier_seen: false,
            transits: VecDeque::with_capacity(TRANSITS_SHOWN + 1),
            steps: [0; 3],
        }
    }

    /// The subscriber's queue, in samples (before the first estimate).
    pub fn buffer(&mut self, samples: usize) {
        self.lost = LossSplit::new(samples);
    }

    /// One estimate of the daemon (allocates nothing once the course is full).
    pub fn estimate(&mut self, e: &HeightEstimate) {
        self.estimates += 1;
        self.lost.received(e.header.imu_count);
        let t = e.header.sensor_time_s;
        if self.latest.is_some_and(|l| t < l.header.sensor_time_s) {
            // a looping replay or a restarted source starts its clock again
            self.course.clear();
        }
        self.latest = Some(*e);
        if self
            .course
            .back()
            .is_none_or(|&(tb, _)| t - tb >= COURSE_STEP_S)
        {
            if self.course.len() == self.course.capacity() {
                self.course.pop_front();
            }
            self.course.push_back((t, e.height_m));
        }
        while self
            .course
            .front()
            .is_some_and(|&(tf, _)| tf < t - self.window_s)
        {
            self.course.pop_front();
        }
    }

    pub fn stage(&mut self, s: &StageStats) {
        if let Some(slot) = self.stages.get_mut(s.stage as usize) {
            *slot = Some(*s);
        }
    }

    pub fn filter(&mut self, h: &FilterHealth) {
        self.health = Some(*h);
    }

    /// Whether a step classifier publishes on `events` now.
    pub fn classifier_present(&mut self, present: bool) {
        self.classifier_seen |= present;
    }

    pub fn event(&mut self, ev: &StepEvent) {
        self.classifier_seen = true;
        match ev.kind() {
            Some(EventKind::Transit) => {
                if self.transits.len() == TRANSITS_SHOWN {
                    self.transits.pop_front();
                }
                self.transits.push_back(*ev);
            }
            Some(EventKind::Step) => {
                let i = match ev.mode().map(|m| m.name()) {
                    Some("up") => 0,
                    Some("down") => 1,
                    _ => 2,
                };
                self.steps[i] += 1;
            }
            None => {}
        }
    }

    /// The frame, lines ending in '\n'.
    /// How long nothing came: since the last estimate, the last stage report.
    pub fn silence(&mut self, estimates_s: f64, reports_s: f64) {
        self.silent_s = (estimates_s, reports_s);
    }

    /// Whether a daemon runs in the namespace (its pid), before each frame.
    pub fn daemon(&mut self, pid: Option<u32>) {
        self.daemon = pid;
    }

    /// The time now (CLOCK_MONOTONIC) and how long the monitor has been
    /// attached, before each frame.
    pub fn clock(&mut self, now_ns: u64, attached_s: f64) {
        self.now_ns = now_ns;
        self.attached_s = attached_s;
    }

    /// Seconds since `stage`'s last report; `None`: it has not reported
    /// since the monitor attached.
    fn report_age_s(&self, stage: u32) -> Option<f64> {
        self.stages[stage as usize].map(|st| self.now_ns.saturating_sub(st.at_ns) as f64 * 1e-9)
    }

    /// Why no estimates come though the daemon is up: the stages of the
    /// IMU's path to the estimates (fuse, project, acquire) that have not
    /// reported for longer than [`STALE_S`] (a stage reports once a
    /// second: one stopped, hung, or dead and waiting for its restart).
    fn stalled(&self) -> Option<String> {
        let stale: Vec<(&str, String)> = [STAGE_FUSE, STAGE_PROJECT, STAGE_ACQUIRE]
            .into_iter()
            .filter_map(|id| {
                let name = STAGE_NAMES[id as usize];
                match self.report_age_s(id) {
                    Some(age) if age > STALE_S => {
                        Some((name, format!("no report from it for {age:.0} s")))
                    }
                    None if self.attached_s > STALE_S => {
                        Some((name, "no report from it since the monitor attached".into()))
                    }
                    _ => None,
                }
            })
            .collect();
        match stale.as_slice() {
            [] => None,
            [(name, why)] => Some(format!(
                "the {name} stage is stalled or restarting ({why}; `altifuse status`)"
            )),
            more => Some(format!(
                "these stages are stalled or restarting: {} (`altifuse status`)",
                more.iter()
                    .map(|(n, w)| format!("{n}, {w}"))
                    .collect::<Vec<_>>()
                    .join("; ")
            )),
        }
    }

    /// "the daemon is up (pid N)" when one runs, else what the reports say.
    fn daemon_up(&self) -> String {
        match self.daemon {
            Some(pid) => format!("the daemon is up (pid {pid})"),
            None => "stages report".into(),
        }
    }

    /// The estimates' queue was found empty (what was missing since is decided).
    pub fn estimates_drained(&mut self) {
        self.lost.drained();
    }

    /// The end-of-stream marker arrived.
    pub fn end_of_stream(&mut self) {
        self.ended = true;
    }

    pub fn render(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "altifuse monitor · ipc.prefix {} · Ctrl-C to stop",
            self.prefix
        );
        let (quiet, unreported) = self.silent_s;
        let reported = self.stages.iter().any(Option::is_some);
        if self.latest.is_some() && (self.ended || quiet > STALE_S) {
            let why = if self.ended {
                "the replay ended".to_string()
            } else if unreported > STALE_S {
                match self.daemon {
                    Some(pid) => format!("no estimate and no stage report for {quiet:.0} s, though the daemon is up (pid {pid}): its stages are stalled? (`altifuse status`)"),
                    None => format!("no estimate and no stage report for {quiet:.0} s: the daemon stopped? (`altifuse status`)"),
                }
            } else if let Some(stalled) = self.stalled() {
                format!(
                    "no estimate for {quiet:.0} s: {}, but {stalled}",
                    self.daemon_up()
                )
            } else {
                format!("no estimate for {quiet:.0} s, though the stages report")
            };
            let _ = writeln!(s, "NOT LIVE  {why}; below are the last values received");
        }
        let Some(e) = self.latest else {
            // "waiting for the daemon" only when there is none: a daemon
            // whose fuse is stopped or restarting used to be waited for too
            let line = if self.daemon.is_none() && !reported {
                "no estimate yet: waiting for the daemon (`altifuse daemon`, same ipc.prefix)"
                    .to_string()
            } else if let Some(stalled) = self.stalled() {
                format!(
                    "no estimate in the {:.0} s since the monitor attached: {}, but {stalled}",
                    self.attached_s,
                    self.daemon_up()
                )
            } else if !reported {
                format!(
                    "no estimate yet: {}, its stages not reporting yet",
                    self.daemon_up()
                )
            } else if self.stages[STAGE_FUSE as usize].is_none() {
                format!(
                    "no estimate yet: {}, fuse not reporting yet",
                    self.daemon_up()
                )
            } else {
                format!(
                    "no estimate yet: {} and its stages report, but fuse publishes none (a replay that ended before the monitor attached? `altifuse status`)",
                    self.daemon_up()
                )
            };
            let _ = writeln!(s, "{line}");
            self.render_stages(&mut s);
            return s;
        };
        let state = if e.flags & EST_STATIONARY != 0 {
            "at rest"
        } else {
            "moving"
        };
        let _ = writeln!(
            s,
            "height    {:+.2} m ± {:.2} m   velocity {:+.2} m/s   {state}   t {:.1} s",
            e.height_m, e.height_std_m, e.velocity_mps, e.header.sensor_time_s
        );
        if let Some(fh) = self.floor_height_m.filter(|h| *h > 0.0) {
            let _ = writeln!(
                s,
                "floor     {:+} (from the height, {fh} m floors)",
                (e.height_m / fh).round() as i64
            );
        }
        let (line, lo, hi) = course_line(&self.course, e.header.sensor_time_s, self.window_s);
        let _ = writeln!(
            s,
            "last {:.0} s {line}  {lo:+.2} … {hi:+.2} m",
            self.window_s
        );
        if self.classifier_seen {
            let [up, down, level] = self.steps;
            let _ = writeln!(
                s,
                "steps     up {up} · down {down} · level {level} (since the monitor attached)"
            );
            if self.transits.is_empty() {
                let _ = writeln!(s, "transits  none yet");
            }
            for (i, ev) in self.transits.iter().rev().enumerate() {
                let mode = ev.mode().map(|m| m.name()).unwrap_or("?");
                // a classifier without a floor height counts no floors (its
                // events say floor 0): no floor is shown then
                let counts_floors =
                    self.floor_height_m.is_some() || ev.floor != 0 || ev.floor_change != 0;
                let floor = if counts_floors {
                    format!(", floor {:+}", ev.floor)
                } else {
                    String::new()
                };
                let _ = writeln!(
                    s,
                    "{} {mode} {:+.2} m, {}{floor}, ended {:.0} s ago",
                    if i == 0 { "transits " } else { "         " },
                    ev.rise_m,
                    crate::counted(ev.steps, "step", "steps"),
                    (e.header.sensor_time_s - ev.t_end_s).max(0.0)
                );
            }
        } else {
            let _ = writeln!(
                s,
                "steps     no step classifier publishes (start one: `altifuse steps --serve`)"
            );
        }
        let _ = writeln!(
            s,
            "received  {}, {} lost upstream, {} lost by this monitor",
            crate::counted(self.estimates, "estimate", "estimates"),
            self.lost.upstream,
            self.lost.own
        );
        self.render_stages(&mut s);
        s
    }

    fn render_stages(&self, s: &mut String) {
        let parts: Vec<String> = self
            .stages
            .iter()
            .zip(STAGE_NAMES)
            .filter_map(|(st, name)| {
                st.map(|st| {
                    let age = self.now_ns.saturating_sub(st.at_ns) as f64 * 1e-9;
                    if self.now_ns > 0 && age > STALE_S {
                        format!("{name} silent for {age:.0} s")
                    } else if st.latency_mean_us > 0.0 {
                        format!(
                            "{name} {:.0} Hz {:.0} µs (max {:.0})",
                            st.rate_hz, st.latency_mean_us, st.latency_max_us
                        )
                    } else {
                        format!("{name} {:.0} Hz", st.rate_hz)
                    }
                })
            })
            .collect();
        if parts.is_empty() {
            let _ = writeln!(s, "stages    no report yet");
        } else if self.silent_s.1 > STALE_S {
            let _ = writeln!(
                s,
                "stages    no report for {:.0} s (the last: {})",
                self.silent_s.1,
                parts.join(" · ")
            );
        } else {
            let dropped: u64 = self.stages.iter().flatten().map(|st| st.dropped).sum();
            let _ = writeln!(s, "stages    {} · dropped {dropped}", parts.join(" · "));
        }
        if let Some(h) = &self.health {
            let (counters, nis) = crate::pipeline::stats::from_health(h);
            let _ = writeln!(
                s,
                "{}",
                crate::pipeline::stats::filter_line(&counters, &nis)
            );
        }
    }
}

/// The course of `points` over (`t_end` − `window_s`, `t_end`] as one bar
/// per column (the mean height in it; a blank where there is none), with
/// the heights the lowest and highest bars stand for.
fn course_line(points: &VecDeque<(f64, f64)>, t_end: f64, window_s: f64) -> (String, f64, f64) {
    let mut sum = [0.0; COURSE_WIDTH];
    let mut n = [0u32; COURSE_WIDTH];
    let t0 = t_end - window_s;
    for &(t, h) in points {
        if !(h.is_finite() && t >= t0) {
            continue;
        }
        let c = (((t - t0) / window_s) * COURSE_WIDTH as f64) as usize;
        let c = c.min(COURSE_WIDTH - 1);
        sum[c] += h;
        n[c] += 1;
    }
    let means: Vec<Option<f64>> = (0..COURSE_WIDTH)
        .map(|c| (n[c] > 0).then(|| sum[c] / n[c] as f64))
        .collect();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for m in means.iter().flatten() {
        lo = lo.min(*m);
        hi = hi.max(*m);
    }
    if !lo.is_finite() {
        return (" ".repeat(COURSE_WIDTH), 0.0, 0.0);
    }
    if hi - lo < COURSE_MIN_SPAN_M {
        let mid = 0.5 * (hi + lo);
        (lo, hi) = (mid - 0.5 * COURSE_MIN_SPAN_M, mid + 0.5 * COURSE_MIN_SPAN_M);
    }
    let line = means
        .iter()
        .map(|m| match m {
            None => ' ',
            Some(m) => {
                let i = ((m - lo) / (hi - lo) * BARS.len() as f64) as usize;
                BARS[i.min(BARS.len() - 1)]
            }
        })
        .collect();
    (line, lo, hi)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if !(args.window.is_finite() && args.window > 0.0) {
        anyhow::bail!(
            "--window {} is not a duration: give seconds > 0",
            args.window
        );
    }
    install_stop_handlers();
    let cfg = crate::pipeline::load_config(args.config.as_deref())?;
    let t = Transport::new("altifuse.monitor", &cfg.ipc)?;
    let est = t.subscriber(&ESTIMATE)?;
    let status = t.subscriber(&STATUS)?;
    let filter = t.subscriber(&FILTER)?;
    let events = t.subscriber(&EVENTS)?;
    let waiter = Waiter::new(&[est.fd(), status.fd(), filter.fd(), events.fd()])?;
    let floor = args.floor_height_m.or(cfg.steps.floor_height_m);
    let mut screen = Screen::new(&cfg.ipc.prefix, args.window, floor);
    screen.buffer(est.buffer_size());
    let tty = std::io::stdout().is_terminal();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut frames = 0u64;
    let mut next_ns = monotonic_ns() + 1_000_000_000;
    let (mut last_est_ns, mut last_report_ns) = (monotonic_ns(), monotonic_ns());
    let attached_ns = monotonic_ns();
    while !stop_requested() {
        waiter.wait(100);
        est.clear_events();
        status.clear_events();
        filter.clear_events();
        events.clear_events();
        while let Some(e) = est.receive() {
            last_est_ns = monotonic_ns();
            if is_eos(&e.header) {
                screen.end_of_stream();
            } else {
                screen.estimate(&e);
            }
        }
        screen.estimates_drained();
        while let Some(s) = status.receive() {
            last_report_ns = monotonic_ns();
            screen.stage(&s);
        }
        while let Some(h) = filter.receive() {
            screen.filter(&h);
        }
        while let Some(ev) = events.receive() {
            if !is_eos(&ev.header) {
                screen.event(&ev);
            }
        }
        let now = monotonic_ns();
        if now < next_ns {
            continue;
        }
        next_ns = now + 1_000_000_000;
        screen.silence(
            now.saturating_sub(last_est_ns) as f64 * 1e-9,
            now.saturating_sub(last_report_ns) as f64 * 1e-9,
        );
        screen.classifier_present(events.publishers() > 0);
        screen.daemon(crate::pipeline::lock::running(&cfg.ipc).and_then(|r| r.pid));
        screen.clock(now, now.saturating_sub(attached_ns) as f64 * 1e-9);
        let frame = screen.render();
        let r = if tty {
            // home, clear to the end: the frame replaces the last
            write!(out, "\x1b[H\x1b[J{frame}")
        } else {
            writeln!(out, "{frame}")
        };
        if r.and_then(|_| out.flush()).is_err() {
            break; // the reader went away
        }
        frames += 1;
        if args.count.is_some_and(|c| frames >= c) {
            break;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use altifuse_pipeline::events::EventMode;

    fn est(t: f64, h: f64, imu: u64) -> HeightEstimate {
        let mut e = HeightEstimate {
            height_m: h,
            height_std_m: 0.03,
            ..HeightEstimate::default()
        };
        e.header.sensor_time_s = t;
        e.header.imu_count = imu;
        e
    }

    #[test]
    fn the_course_rises_with_the_height_and_keeps_only_the_window() {
        let mut s = Screen::new("altifuse", 60.0, Some(3.0));
        // 90 s at 200 Hz: level for 60 s, then a 3 m climb over 30 s
        for i in 0..18_000u64 {
            let t = i as f64 / 200.0;
            let h = if t < 60.0 { 0.0 } else { (t - 60.0) / 10.0 };
            s.estimate(&est(t, h, i + 1));
        }
        assert!(s.course.len() <= s.course.capacity());
        assert!(s.course.front().unwrap().0 >= 90.0 - 60.0 - 0.01);
        let (line, lo, hi) = course_line(&s.course, 89.995, 60.0);
        let bars: Vec<char> = line.chars().collect();
        assert_eq!(bars.len(), COURSE_WIDTH);
        // flat for the first half of the window, then rising to the top
        assert_eq!(bars[0], BARS[0]);
        assert_eq!(bars[COURSE_WIDTH / 2 - 1], BARS[0]);
        assert_eq!(bars[COURSE_WIDTH - 1], BARS[7]);
        assert!(bars.windows(2).all(|w| w[1] >= w[0]), "{line}");
        assert!(lo.abs() < 0.01 && (hi - 3.0).abs() < 0.06, "{lo} {hi}");
        let frame = s.render();
        assert!(frame.contains("height    +3.00 m ± 0.03 m"), "{frame}");
        assert!(
            frame.contains("floor     +1 (from the height, 3 m floors)"),
            "{frame}"
        );
        assert!(
            frame.contains("received  18000 estimates, 0 lost"),
            "{frame}"
        );
        assert!(frame.contains("no step classifier publishes"), "{frame}");
    }

    #[test]
    fn a_flat_course_is_not_blown_up_to_full_scale() {
        let mut s = Screen::new("altifuse", 10.0, None);
        for i in 0..2000u64 {
            let t = i as f64 / 200.0;
            s.estimate(&est(t, 0.01 * (t * 3.0).sin(), i + 1));
        }
        let (line, lo, hi) = course_line(&s.course, 9.995, 10.0);
        assert!((hi - lo - COURSE_MIN_SPAN_M).abs() < 1e-9);
        // ±1 cm in a 20 cm scale: the middle bars only
        assert!(line.chars().all(|c| c == BARS[3] || c == BARS[4]), "{line}");
        assert!(!s.render().contains("floor"));
    }

    #[test]
    fn lost_estimates_and_classifier_events_are_shown() {
        let mut s = Screen::new("p", 60.0, None);
        s.estimate(&est(0.0, 0.0, 1));
        s.estimate(&est(0.005, 0.0, 2));
        s.estimate(&est(0.05, 0.0, 11)); // 8 lost
        let mut up = StepEvent::new(EventMode::Up, 0.0, 0.5, 0.17);
        s.event(&up);
        up.mode = EventMode::Down.wire();
        s.event(&up);
        let mut tr = StepEvent::new(EventMode::Stairs, 10.0, 20.0, 3.41);
        tr.steps = 20;
        tr.floor = 1;
        s.event(&tr);
        s.estimate(&est(30.0, 3.4, 12));
        s.estimates_drained();
        let f = s.render();
        // 2 behind the gap, in a queue of 256: not the monitor's
        assert!(
            f.contains("received  4 estimates, 8 lost upstream, 0 lost by this monitor"),
            "{f}"
        );
        assert!(f.contains("steps     up 1 · down 1 · level 0"), "{f}");
        assert!(
            f.contains("transits  stairs +3.41 m, 20 steps, floor +1, ended 10 s ago"),
            "{f}"
        );
        // with no floor height anywhere, no "floor +0"
        let mut s = Screen::new("p", 60.0, None);
        let mut tr = StepEvent::new(EventMode::Stairs, 10.0, 20.0, 3.36);
        tr.steps = 20;
        s.event(&tr);
        s.estimate(&est(30.0, 3.4, 1));
        let f = s.render();
        assert!(
            f.contains("transits  stairs +3.36 m, 20 steps, ended 10 s ago"),
            "{f}"
        );
    }

    /// It used to show the last values as if live, for as long as it ran
    /// after the daemon had gone.
    #[test]
    fn a_silent_daemon_or_an_ended_replay_is_shown_as_not_live() {
        let mut s = Screen::new("p", 60.0, None);
        s.estimate(&est(1.0, 0.5, 1));
        s.silence(0.3, 0.3);
        assert!(!s.render().contains("NOT LIVE"));
        s.silence(5.2, 0.4);
        let f = s.render();
        assert!(
            f.contains("NOT LIVE  no estimate for 5 s, though the stages report"),
            "{f}"
        );
        s.silence(7.0, 7.0);
        let f = s.render();
        assert!(f.contains("the daemon stopped?"), "{f}");
        s.silence(0.1, 0.1);
        s.end_of_stream();
        assert!(s.render().contains("NOT LIVE  the replay ended"));
    }

    fn report(stage: u32, pid: u32, at_s: f64) -> StageStats {
        StageStats {
            stage,
            pid,
            at_ns: (at_s * 1e9) as u64,
            rate_hz: 200.0,
            ..StageStats::default()
        }
    }

    /// A daemon whose fuse was stopped (SIGSTOP) or restarting was shown as
    /// no daemon at all ("waiting for the daemon") before the first
    /// estimate, and as "though the stages report" after it.
    #[test]
    fn a_stalled_fuse_is_named_and_the_daemon_not_waited_for() {
        let mut s = Screen::new("p", 60.0, None);
        s.daemon(Some(77));
        for st in [STAGE_ACQUIRE, STAGE_PROJECT, 2] {
            s.stage(&report(st, 10 + st, 100.0));
        }
        // attached a moment ago: nothing is known yet
        s.clock(100_500_000_000, 1.0);
        s.silence(1.0, 0.5);
        let f = s.render();
        assert!(
            f.contains("no estimate yet: the daemon is up (pid 77), fuse not reporting yet"),
            "{f}"
        );
        s.clock(100_500_000_000, 4.0);
        s.silence(4.0, 0.5);
        let f = s.render();
        assert!(!f.contains("waiting for the daemon"), "{f}");
        assert!(
            f.contains("no estimate in the 4 s since the monitor attached: the daemon is up (pid 77), but the fuse stage is stalled or restarting (no report from it since the monitor attached"),
            "{f}"
        );
        // live, then fuse stops reporting: named, and its report marked
        s.stage(&report(STAGE_FUSE, 13, 100.0));
        s.estimate(&est(1.0, 0.5, 1));
        s.clock(100_500_000_000, 4.0);
        s.silence(0.3, 0.3);
        assert!(!s.render().contains("NOT LIVE"));
        for st in [STAGE_ACQUIRE, STAGE_PROJECT, 2] {
            s.stage(&report(st, 10 + st, 105.0));
        }
        s.clock(105_500_000_000, 9.0);
        s.silence(5.0, 0.5);
        let f = s.render();
        assert!(
            f.contains("NOT LIVE  no estimate for 5 s: the daemon is up (pid 77), but the fuse stage is stalled or restarting (no report from it for 6 s"),
            "{f}"
        );
        assert!(f.contains("fuse silent for 6 s"), "{f}");
        // no daemon and no report: waited for, as before
        let mut s = Screen::new("p", 60.0, None);
        s.clock(1_000_000_000, 9.0);
        assert!(s.render().contains("waiting for the daemon"));
    }

    #[test]
    fn before_the_daemon_it_says_it_waits() {
        let f = Screen::new("p", 60.0, None).render();
        assert!(f.contains("waiting for the daemon"), "{f}");
        assert!(f.contains("stages    no report yet"), "{f}");
    }
}
