//! Xsens MTi: Xbus framing, the MTData2 and legacy MTData decoders, the
//! conversion to altifuse records, and the serial device source
//! (SENSORS.md section 1).

pub mod convert;
pub mod device;
pub mod frame;
pub mod legacy;
pub mod mtdata2;

pub use convert::{Converter, CounterTracker, Dropped, SampleClock, Tick, TickWrap};
pub use device::XsensSource;
pub use frame::{Frame, FrameDecoder, Scanned, Scanner};
pub use legacy::LegacyLayout;
pub use mtdata2::{CoordFrame, Measurement, Precision};
