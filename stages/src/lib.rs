//! altifuse stage logic: pure functions of samples in, samples out.
//!
//! No I/O, no allocation, no locking and no logging on the per-sample path:
//! the daemon's stage processes, the in-process runner (`altifuse run`) and
//! offline replay all drive these same values through [`Stage::process`].

pub mod attitude;
pub mod barocorr;
pub mod calibrate;
pub mod estimator;
pub mod eval;
pub mod fuse;
pub mod merge;
pub mod project;
pub mod sequencer;
pub mod sim;
pub mod steps;

pub use barocorr::BaroCorrect;
pub use estimator::Estimator;
pub use fuse::{Consistency, Fuse, FuseCounters, FuseInput};
pub use merge::InOrder;
pub use project::Project;
pub use sequencer::Sequencer;

/// The one stage contract: a sample in, at most one sample out.
pub trait Stage {
    type Input;
    type Output;
    /// Processes one input; returns `true` when `out` was written.
    fn process(&mut self, input: &Self::Input, out: &mut Self::Output) -> bool;
}
