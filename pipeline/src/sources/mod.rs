//! Sources of the acquire stage that need nothing but this crate: replay
//! of a recording v1 or of an imported format, and the real-time pacer.
//! (The simulator source lives in the root crate beside the stages, which
//! this crate cannot depend on.)

mod pacing;
mod replay;

pub use pacing::{sleep_until_ns, Pacer};
pub use replay::{open_replay, ReplaySource};
