//! Deterministic merge of a two-input stage's inputs in acquisition order.
//!
//! `fuse` reads vertical accelerations and barometric heights from two
//! services; the scheduler decides which arrives first. Each header says
//! how many IMU and mobile-barometer samples acquire had emitted up to it,
//! so an input is released only once every sample of the other stream that
//! was acquired before it has been released. The order is then exactly the
//! acquisition order, whatever the arrival order.

use altifuse_pipeline::wire::Header;

/// Fixed-capacity FIFO (no allocation after construction).
#[derive(Debug)]
struct Ring<T: Copy + Default> {
    buf: Box<[T]>,
    head: usize,
    len: usize,
}

impl<T: Copy + Default> Ring<T> {
    fn new(cap: usize) -> Self {
        Self {
            buf: vec![T::default(); cap.max(1)].into_boxed_slice(),
            head: 0,
            len: 0,
        }
    }
    fn push(&mut self, v: T) -> bool {
        if self.len == self.buf.len() {
            return false;
        }
        let i = (self.head + self.len) % self.buf.len();
        self.buf[i] = v;
        self.len += 1;
        true
    }
    fn front(&self) -> Option<&T> {
        (self.len > 0).then(|| &self.buf[self.head])
    }
    fn pop(&mut self) -> Option<T> {
        let v = *self.front()?;
        self.head = (self.head + 1) % self.buf.len();
        self.len -= 1;
        Some(v)
    }
}

/// What [`InOrder::pop`] releases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Merged<A, B> {
    A(A),
    B(B),
}

/// Merges stream A (counted by `imu_count`) and stream B (counted by `baro_count`).
#[derive(Debug)]
pub struct InOrder<A: Copy + Default, B: Copy + Default> {
    a: Ring<A>,
    b: Ring<B>,
    released_a: u64,
    released_b: u64,
    /// Inputs dropped because a queue was full.
    pub overflows: u64,
}

impl<A: Copy + Default, B: Copy + Default> InOrder<A, B> {
    pub fn new(capacity: usize) -> Self {
        Self {
            a: Ring::new(capacity),
            b: Ring::new(capacity),
            released_a: 0,
            released_b: 0,
            overflows: 0,
        }
    }

    pub fn push_a(&mut self, v: A) {
        if !self.a.push(v) {
            self.overflows += 1;
        }
    }

    pub fn push_b(&mut self, v: B) {
        if !self.b.push(v) {
            self.overflows += 1;
        }
    }

    /// The next input in acquisition order, if it is already known to be next.
    pub fn pop(
        &mut self,
        ha: impl Fn(&A) -> Header,
        hb: impl Fn(&B) -> Header,
    ) -> Option<Merged<A, B>> {
        if let Some(a) = self.a.front() {
            // every mobile-baro sample acquired before this IMU sample is released?
            let h = ha(a);
            if h.baro_count <= self.released_b {
                // its own count: after a lost sample the counters catch up at once
                self.released_a = (self.released_a + 1).max(h.imu_count);
                return self.a.pop().map(Merged::A);
            }
        }
        if let Some(b) = self.b.front() {
            let h = hb(b);
            if h.imu_count <= self.released_a {
                self.released_b = (self.released_b + 1).max(h.baro_count);
                return self.b.pop().map(Merged::B);
            }
        }
        None
    }

    /// Releases whatever is queued, oldest first by `seq`, ignoring missing
    /// predecessors (use when a stream has gone silent or at shutdown).
    pub fn pop_any(
        &mut self,
        ha: impl Fn(&A) -> Header,
        hb: impl Fn(&B) -> Header,
    ) -> Option<Merged<A, B>> {
        let sa = self.a.front().map(|a| ha(a).seq);
        let sb = self.b.front().map(|b| hb(b).seq);
        match (sa, sb) {
            (Some(x), Some(y)) if y < x => {
                self.released_b = self.released_b.max(hb(self.b.front()?).baro_count);
                self.b.pop().map(Merged::B)
            }
            (Some(_), _) => {
                self.released_a = self.released_a.max(ha(self.a.front()?).imu_count);
                self.a.pop().map(Merged::A)
            }
            (None, Some(_)) => {
                self.released_b = self.released_b.max(hb(self.b.front()?).baro_count);
                self.b.pop().map(Merged::B)
            }
            (None, None) => None,
        }
    }

    pub fn pending(&self) -> usize {
        self.a.len + self.b.len
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Sequencer;
    use altifuse_pipeline::wire::{BaroSample, ImuSample, BARO_MOBILE, BARO_REFERENCE};

    #[test]
    fn any_arrival_order_gives_acquisition_order() {
        // acquisition: i i b i r i b b i  (r = reference baro: not a fuse input)
        let mut seq = Sequencer::new();
        let pattern = "iibiribbi";
        let mut imu = Vec::new();
        let mut baro = Vec::new();
        for c in pattern.chars() {
            match c {
                'i' => {
                    let mut s = ImuSample::default();
                    seq.stamp_imu(&mut s);
                    imu.push(s.header);
                }
                _ => {
                    let mut s = BaroSample {
                        source: if c == 'b' {
                            BARO_MOBILE
                        } else {
                            BARO_REFERENCE
                        },
                        ..BaroSample::default()
                    };
                    seq.stamp_baro(&mut s);
                    if c == 'b' {
                        baro.push(s.header);
                    }
                }
            }
        }
        let expected: Vec<u64> = {
            let mut all: Vec<u64> = imu.iter().chain(&baro).map(|h| h.seq).collect();
            all.sort();
            all
        };
        // deliver all IMU first, then all baro; and the reverse; and interleaved
        for order in [0, 1, 2] {
            let mut m: InOrder<Header, Header> = InOrder::new(16);
            let mut out = Vec::new();
            let (mut ia, mut ib) = (0, 0);
            while ia < imu.len() || ib < baro.len() {
                let take_a = match order {
                    0 => ia < imu.len(),
                    1 => ib >= baro.len(),
                    _ => (ia + ib) % 2 == 0 && ia < imu.len() || ib >= baro.len(),
                };
                if take_a {
                    m.push_a(imu[ia]);
                    ia += 1;
                } else {
                    m.push_b(baro[ib]);
                    ib += 1;
                }
                while let Some(x) = m.pop(|h| *h, |h| *h) {
                    out.push(match x {
                        Merged::A(h) | Merged::B(h) => h.seq,
                    });
                }
            }
            assert_eq!(out, expected, "delivery order {order}");
            assert_eq!(m.pending(), 0);
        }
    }
}
