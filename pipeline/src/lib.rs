//! altifuse pipeline: the fixed-size wire types, the configuration schema,
//! the recording and estimate formats, and (later) the transport.

pub mod config;
pub mod estimate;
pub mod events;
pub mod import;
pub mod recording;
pub mod source;
pub mod wire;
pub mod xsens;

pub use config::Config;
