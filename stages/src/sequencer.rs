//! Stamps acquisition order into every sample's header (acquire stage and offline replay).

use altifuse_pipeline::wire::{BaroSample, Header, ImuSample, BARO_MOBILE};

#[derive(Debug, Default, Clone)]
pub struct Sequencer {
    seq: u64,
    imu: u64,
    baro: u64,
}

impl Sequencer {
    pub fn new() -> Self {
        Self::default()
    }

    fn next(&mut self, h: &mut Header) {
        self.seq += 1;
        h.seq = self.seq;
        h.imu_count = self.imu;
        h.baro_count = self.baro;
    }

    pub fn stamp_imu(&mut self, s: &mut ImuSample) {
        self.imu += 1;
        self.next(&mut s.header);
    }

    /// Reference-barometer samples get a `seq` but do not count as mobile
    /// barometer samples (they produce no output for `fuse`).
    pub fn stamp_baro(&mut self, s: &mut BaroSample) {
        if s.source == BARO_MOBILE {
            self.baro += 1;
        }
        self.next(&mut s.header);
    }
}
