//! `altifuse steps`: the step classifier attached to the running daemon.
//!
//! One classifier publishes on `<prefix>/events`; every further `steps`
//! (or your code) subscribes to that. Without `--serve` / `--listen` the
//! command picks: it classifies (and publishes) when no classifier
//! publishes yet, otherwise it listens. Either way it prints each event as
//! it is decided. Ctrl-C detaches cleanly; nothing is left in /dev/shm.

use std::io::Write;
use std::path::PathBuf;

use altifuse_pipeline::events::{EventWriter, StepEvent};
use altifuse_pipeline::transport::{
    install_stop_handlers, is_eos, stop_requested, Transport, WaitOutcome, Waiter, EVENTS,
};
use altifuse_pipeline::wire::monotonic_ns;

use crate::pipeline::classifier::{classify, ClassifierPorts, ClassifyOptions};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// The events CSV of `replay --events`: t_start,t_end,kind,mode,rise_m.
    Csv,
    /// One JSON object a line, with the floor, the steps of a transit and the latency.
    Ndjson,
}

const MODES: &str = "\
Modes:
  (default)  classify here and publish on <prefix>/events, unless a classifier
             already publishes there: then only subscribe to events
  --serve    classify and publish, print nothing (fails if another classifier publishes)
  --listen   only subscribe to <prefix>/events

The classifier subscribes to <prefix>/estimate and <prefix>/vertical, pairs the
two samples of each IMU sample by header.seq (a lost one is skipped and counted)
and runs the step classifier with [steps] of the config. Like a tap it is outside
the replay flow control and never slows the daemon. Each event is printed as it is
decided (a transit a few seconds after it ended). A replay's end reaches listeners
as an event with header.seq = u64::MAX (not printed). Ctrl-C detaches cleanly.";

#[derive(Debug, clap::Args)]
#[command(after_help = MODES)]
pub struct Args {
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "csv")]
    pub format: Format,
    /// Classify and publish on `events` without printing (a headless service).
    #[arg(long, conflicts_with = "listen")]
    pub serve: bool,
    /// Only subscribe to `events` (another classifier publishes).
    #[arg(long)]
    pub listen: bool,
    /// Count floors of this height (overrides `steps.floor_height_m`).
    #[arg(long, value_name = "M")]
    pub floor_height_m: Option<f64>,
    /// Stop after this many events (default: until Ctrl-C).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub count: Option<u64>,
    /// Exit when a replay ends (its end-of-stream marker), after its last event.
    #[arg(long)]
    pub exit_at_end: bool,
}

/// Where events are printed; a closed stdout (e.g. `| head`) detaches.
enum Sink<W: Write> {
    Csv(EventWriter<W>),
    Ndjson(W),
    Nothing,
}

struct Printer<W: Write> {
    sink: Sink<W>,
    printed: u64,
    count: Option<u64>,
}

impl<W: Write> Printer<W> {
    /// Returns false to stop.
    fn print(&mut self, ev: &StepEvent) -> bool {
        let ok = match &mut self.sink {
            Sink::Csv(w) => w.write(ev).and_then(|_| w.flush()),
            Sink::Ndjson(w) => ndjson(w, ev).and_then(|_| w.flush()),
            Sink::Nothing => Ok(()),
        };
        self.printed += 1;
        ok.is_ok() && self.count.is_none_or(|c| self.printed < c)
    }

    fn flush(&mut self) {
        let _ = match &mut self.sink {
            Sink::Csv(w) => w.flush(),
            Sink::Ndjson(w) => w.flush(),
            Sink::Nothing => Ok(()),
        };
    }
}

/// A JSON number, or `null` for NaN (a step whose rise is unknown); no allocation.
struct JsonNum(f64);

impl std::fmt::Display for JsonNum {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.is_finite() {
            write!(f, "{}", self.0)
        } else {
            f.write_str("null")
        }
    }
}

fn ndjson(out: &mut impl Write, ev: &StepEvent) -> std::io::Result<()> {
    let kind = ev.kind().map_or("unknown", |k| k.name());
    let mode = ev.mode().map_or("unknown", |m| m.name());
    let latency_us = monotonic_ns().saturating_sub(ev.header.acquired_ns) as f64 * 1e-3;
    writeln!(
        out,
        "{{\"t_start\":{},\"t_end\":{},\"kind\":\"{kind}\",\"mode\":\"{mode}\",\"rise_m\":{},\"floor_change\":{},\"floor\":{},\"steps\":{},\"latency_us\":{latency_us:.1}}}",
        JsonNum(ev.t_start_s),
        JsonNum(ev.t_end_s),
        JsonNum(ev.rise_m),
        ev.floor_change,
        ev.floor,
        ev.steps,
    )
}

pub fn run(args: Args) -> anyhow::Result<()> {
    install_stop_handlers();
    let cfg = crate::pipeline::load_config(args.config.as_deref())?;
    let t = Transport::new("altifuse.steps", &cfg.ipc)?;
    let publishers = t.participants(&EVENTS)?.0;
    let classify_here = if args.serve {
        if publishers > 0 {
            anyhow::bail!(
                "a step classifier already publishes on {}/events (use `altifuse steps --listen`)",
                cfg.ipc.prefix
            );
        }
        true
    } else {
        !args.listen && publishers == 0
    };
    let stdout = std::io::stdout();
    let out = std::io::BufWriter::new(stdout.lock());
    let mut printer = Printer {
        sink: match (args.serve, args.format) {
            (true, _) => Sink::Nothing,
            (false, Format::Csv) => Sink::Csv(EventWriter::new(out)?),
            (false, Format::Ndjson) => Sink::Ndjson(out),
        },
        printed: 0,
        count: args.count,
    };
    printer.flush();

    if classify_here {
        let mut ports = ClassifierPorts::open(&t)?;
        eprintln!(
            "altifuse steps: classifying {0}/estimate + {0}/vertical, publishing on {0}/events",
            cfg.ipc.prefix
        );
        if !args.serve {
            crate::pipeline::note_if_waiting(
                "altifuse steps",
                &cfg.ipc.prefix,
                "estimate",
                ports.estimate_publishers(),
            );
        }
        let opts = ClassifyOptions {
            floor_height_m: args.floor_height_m,
            exit_at_end: args.exit_at_end,
        };
        let st = classify(
            &mut ports,
            &cfg.steps,
            cfg.ipc.subscriber_buffer,
            opts,
            &mut |ev| printer.print(ev),
        )?;
        eprintln!(
            "altifuse steps: {} classified, {}; lost by this consumer: {}, {}, {} unpaired; {}, {}, {}",
            crate::counted(st.classified, "sample", "samples"),
            crate::counted(st.events, "event", "events"),
            crate::counted(st.lost_estimates, "estimate", "estimates"),
            crate::counted(st.lost_verticals, "vertical", "verticals"),
            st.unpaired,
            crate::counted(st.ends, "end", "ends"),
            crate::counted(st.restarts, "restart", "restarts"),
            crate::counted(st.publish_failed, "publish failure", "publish failures")
        );
    } else {
        let input = t.subscriber(&EVENTS)?;
        eprintln!(
            "altifuse steps: listening on {}/events ({} classifier(s) publishing)",
            cfg.ipc.prefix, publishers
        );
        let waiter = Waiter::new(&[input.fd()])?;
        let mut received = 0u64;
        'outer: while !stop_requested() {
            if waiter.wait(200) == WaitOutcome::Interrupted {
                continue;
            }
            input.clear_events();
            while let Some(ev) = input.receive() {
                if is_eos(&ev.header) {
                    if args.exit_at_end {
                        break 'outer;
                    }
                    continue;
                }
                received += 1;
                if !printer.print(&ev) {
                    break 'outer;
                }
            }
        }
        eprintln!(
            "altifuse steps: {} received",
            crate::counted(received, "event", "events")
        );
    }
    printer.flush();
    Ok(())
}
