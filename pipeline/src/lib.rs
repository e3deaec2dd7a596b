//! altifuse pipeline: the fixed-size wire types, the configuration schema,
//! the recording and estimate formats, the sources and the iceoryx2 transport.

pub mod config;
pub mod estimate;
pub mod events;
pub mod iio;
pub mod import;
pub mod recording;
pub mod source;
pub mod sources;
pub mod transport;
pub mod wait;
pub mod wire;
pub mod xsens;

pub use config::Config;
