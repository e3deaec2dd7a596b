//! Synthetic Xbus captures for the tests (one module, used by several).

use altifuse_pipeline::xsens::frame::{self, mid};

/// A 200 Hz MTData2 stream of `n` messages: PacketCounter k, SampleTimeFine
/// `tick(k)`, acceleration, rate of turn and quaternion from `values(k)`,
/// and a barometer reading every 4th message. With each frame's offset.
pub fn synthetic_capture(
    n: u16,
    tick: impl Fn(u16) -> u32,
    values: impl Fn(u16) -> ([f32; 3], [f32; 3], [f32; 4]),
) -> (Vec<u8>, Vec<usize>) {
    fn put(d: &mut Vec<u8>, id: u16, v: &[u8]) {
        d.extend(id.to_be_bytes());
        d.push(v.len() as u8);
        d.extend(v);
    }
    let f32s = |v: &[f32]| v.iter().flat_map(|x| x.to_be_bytes()).collect::<Vec<u8>>();
    let (mut out, mut offsets) = (Vec::new(), Vec::new());
    for k in 0..n {
        let (acc, gyr, q) = values(k);
        let mut d = Vec::new();
        put(&mut d, 0x1020, &k.to_be_bytes());
        put(&mut d, 0x1060, &tick(k).to_be_bytes());
        put(&mut d, 0x2010, &f32s(&q));
        put(&mut d, 0x4020, &f32s(&acc));
        put(&mut d, 0x8020, &f32s(&gyr));
        if k % 4 == 0 {
            put(&mut d, 0x3010, &101_325u32.to_be_bytes());
        }
        offsets.push(out.len());
        out.extend(frame::frame(mid::MTDATA2, &d));
    }
    (out, offsets)
}
