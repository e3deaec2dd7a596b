//! Importer for raw Xbus captures (`--from xbus`): the bytes an MTi sent,
//! e.g. `output.bin` of `data/xsens-xbus/N/`. MTData2 messages become IMU
//! records (when they carry acceleration and rate of turn) and barometer
//! records (BaroPressure); legacy MTData (0x32) is decoded with the layout
//! of a Configuration message found earlier in the capture, or the factory
//! default layout. Damage is reported with its byte offset in the notes;
//! every valid frame after it is still read.

use std::path::Path;

use super::{ImportError, Imported};
use crate::recording::Record;
use crate::xsens::convert::{Converter, TickWrap};
use crate::xsens::frame::{mid, Scanned, Scanner};
use crate::xsens::legacy::{self, LegacyLayout};
use crate::xsens::mtdata2;

/// Individual damage notes kept before only counting.
const MAX_DAMAGE_NOTES: usize = 20;

pub fn import(input: &Path) -> Result<Imported, ImportError> {
    let bytes = std::fs::read(input).map_err(|source| ImportError::Io {
        path: input.to_path_buf(),
        source,
    })?;
    import_bytes(&bytes, input)
}

/// Imports a capture already in memory; `path` is only for messages.
pub fn import_bytes(bytes: &[u8], path: &Path) -> Result<Imported, ImportError> {
    let mut conv = Converter::new(TickWrap::Day);
    let mut layout: Option<LegacyLayout> = None;
    let mut records = Vec::new();
    let mut damage = Vec::new();
    let mut damage_count = 0usize;
    let (mut frames, mut mtdata2_msgs, mut legacy_msgs, mut other) = (0u64, 0u64, 0u64, 0u64);
    let (mut skipped, mut bad_msgs, mut imu, mut baro) = (0u64, 0u64, 0u64, 0u64);
    let mut legacy_default_used = false;
    let mut note_damage = |what: String, damage: &mut Vec<String>| {
        damage_count += 1;
        if damage.len() < MAX_DAMAGE_NOTES {
            damage.push(what);
        }
    };
    for ev in Scanner::new(bytes) {
        match ev {
            Scanned::Skipped { offset, len } => {
                skipped += len;
                note_damage(
                    format!("byte {offset}: {len} bytes skipped (no valid Xbus frame)"),
                    &mut damage,
                );
            }
            Scanned::Frame { offset, frame, .. } => {
                frames += 1;
                let decoded = match frame.mid {
                    mid::MTDATA2 => {
                        mtdata2_msgs += 1;
                        mtdata2::decode(frame.data)
                            .map(|m| (m, None))
                            .map_err(|e| e.to_string())
                    }
                    mid::MTDATA => {
                        legacy_msgs += 1;
                        let l = *layout.get_or_insert_with(|| {
                            legacy_default_used = true;
                            LegacyLayout::default()
                        });
                        conv.legacy_period_s = Some(l.period_s);
                        legacy::decode(&l, frame.data).map_err(|e| e.to_string())
                    }
                    mid::CONFIGURATION => {
                        other += 1;
                        match LegacyLayout::from_configuration(frame.data) {
                            Ok(l) => layout = Some(l),
                            Err(e) => note_damage(format!("byte {offset}: {e}"), &mut damage),
                        }
                        continue;
                    }
                    _ => {
                        other += 1;
                        continue;
                    }
                };
                match decoded {
                    Ok((m, p)) => {
                        let c = conv.convert(&m, p, 0);
                        if let Some(s) = c.imu {
                            imu += 1;
                            records.push(Record::Imu(s));
                        }
                        if let Some(s) = c.baro {
                            baro += 1;
                            records.push(Record::Baro(s));
                        }
                        if let Some(why) = c.dropped {
                            note_damage(format!("byte {offset}: {why}"), &mut damage);
                        }
                        if c.time_jumped {
                            note_damage(
                                format!(
                                    "byte {offset}: SampleTimeFine goes on from the jump of the \
                                     message before it (dropped): time jumps here"
                                ),
                                &mut damage,
                            );
                        }
                        if c.lost_before > 0 {
                            note_damage(
                                format!(
                                    "byte {offset}: {} message(s) missing before PacketCounter {}",
                                    c.lost_before,
                                    m.packet_counter.unwrap_or(0)
                                ),
                                &mut damage,
                            );
                        }
                    }
                    Err(e) => {
                        bad_msgs += 1;
                        note_damage(
                            format!(
                                "byte {offset}: message 0x{:02X} not decoded: {e}",
                                frame.mid
                            ),
                            &mut damage,
                        );
                    }
                }
            }
        }
    }
    if frames == 0 {
        return Err(ImportError::Bad {
            path: path.to_path_buf(),
            at: "byte 0".into(),
            what: format!("no valid Xbus frame in {} bytes", bytes.len()),
        });
    }
    if records.is_empty() {
        return Err(ImportError::Bad {
            path: path.to_path_buf(),
            at: "byte 0".into(),
            what: format!(
                "{frames} Xbus frames ({mtdata2_msgs} MTData2, {legacy_msgs} legacy MTData) \
                 but none carries acceleration + rate of turn or barometric pressure"
            ),
        });
    }
    // Messages arrive in PacketCounter order; low-rate outputs (baro) may
    // carry a slightly older sample time, so order by time, stably.
    records.sort_by(|a, b| a.t_s().total_cmp(&b.t_s()));
    let mut notes = vec![
        format!("imported from Xsens Xbus capture {}", path.display()),
        format!(
            "{frames} frames ({mtdata2_msgs} MTData2, {legacy_msgs} legacy MTData, {other} other); \
             {imu} IMU and {baro} barometer records; {skipped} bytes skipped; \
             {bad_msgs} messages not decoded; {} messages lost (PacketCounter gaps)",
            conv.counter.dropped
        ),
    ];
    if conv.untimed > 0 {
        notes.push(format!(
            "{} messages without SampleTimeFine or sample counter were not used",
            conv.untimed
        ));
    }
    if conv.wild_times + conv.non_finite > 0 {
        notes.push(format!(
            "{} messages dropped: {} with a SampleTimeFine that does not follow the messages \
             before it, {} with a value that is not finite",
            conv.wild_times + conv.non_finite,
            conv.wild_times,
            conv.non_finite
        ));
    }
    if conv.time_jumps > 0 {
        notes.push(format!(
            "SampleTimeFine jumped {} times (each confirmed by the next message)",
            conv.time_jumps
        ));
    }
    if conv.orientation_not_valid > 0 {
        notes.push(format!(
            "{} IMU samples without orientation: the device flagged its filter output as not valid",
            conv.orientation_not_valid
        ));
    }
    if legacy_default_used {
        notes.push(
            "legacy MTData decoded with the factory-default layout (no Configuration message \
             in the capture)"
                .into(),
        );
    }
    if imu == 0 {
        notes.push("no message carries both acceleration and rate of turn: no IMU records".into());
    }
    notes.extend(damage);
    if damage_count > MAX_DAMAGE_NOTES {
        notes.push(format!(
            "… and {} more damage reports",
            damage_count - MAX_DAMAGE_NOTES
        ));
    }
    Ok(Imported {
        records,
        notes,
        files: vec![path.to_path_buf()],
    })
}
