//! The acquire stage's sources: the simulator, replay, and real devices all
//! implement [`SampleSource`].

use crate::recording::Record;

/// A source failure, with where it happened.
#[derive(Debug, thiserror::Error)]
#[error("{source_name}: {message}")]
pub struct SourceError {
    pub source_name: String,
    pub message: String,
}

/// Produces records in time order.
pub trait SampleSource: Send {
    /// The next record; `Ok(None)` when the source is exhausted. A device
    /// blocks until a sample arrives; a file or the simulator returns at once.
    fn next_record(&mut self) -> Result<Option<Record>, SourceError>;

    /// True when the records' timestamps must be paced by the caller (files,
    /// the simulator); false for devices, which deliver in real time.
    fn needs_pacing(&self) -> bool;

    /// Human-readable description for logs and `status`.
    fn describe(&self) -> String;

    /// Lines skipped as bad so far, and the first one's error (a file's
    /// replay skips them, as `altifuse replay --skip-bad-lines` does).
    fn skipped(&self) -> Option<(u64, &str)> {
        None
    }
}
