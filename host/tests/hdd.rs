//! The HDD stream reader on hand-made streams: every slot accounted for (sampled,
//! reported as a gap, or lost), every rejected frame counted by cause, and
//! `pegctl hdd --file` on a recording.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking
mod common;

use common::pegctl;
use host::hdd::{ReadLimits, StreamReader, read_stream};
use shared::ati::Status;
use shared::link::{Gap, GapReason, MAX_FRAME, Message, Reading, Sample, encode};

fn sample(seq: u32) -> Message {
    Message::Sample(Sample {
        seq,
        time_us: 1_000 * u64::from(seq),
        reading: Reading::Wrench([0.5, -1.0, 10.0, 0.01, 0.02, -0.03]),
        status: Status::default(),
    })
}

fn frame(msg: &Message) -> Vec<u8> {
    let mut f = [0u8; MAX_FRAME];
    let n = encode(msg, &mut f).expect("encodes");
    f[..n].to_vec()
}

fn stream(messages: &[Message]) -> Vec<u8> {
    messages.iter().flat_map(frame).collect()
}

#[test]
fn gaps_lost_slots_and_restarts_are_told_apart() {
    let mut messages: Vec<Message> = (0..5).map(sample).collect();
    messages.push(Message::Gap(Gap {
        first_seq: 5,
        count: 3,
        time_us: 5_000,
        reason: GapReason::Overrun,
    }));
    messages.extend((8..10).map(sample));
    messages.extend((12..14).map(sample)); // 10 and 11 never arrive
    messages.push(sample(0)); // the board restarted
    let mut reader = StreamReader::new();
    let mut seen = 0;
    reader.push(&stream(&messages), |_| seen += 1);
    reader.finish();
    let r = reader.report();
    assert_eq!(seen, messages.len());
    assert_eq!(r.samples, 10);
    assert_eq!(r.gap_messages, 1);
    assert_eq!(r.gap_slots, [0, 0, 3]);
    assert_eq!(r.lost_slots, 2);
    assert_eq!(r.restarts, 1);
    assert_eq!(r.rejected.total(), 0);
}

#[test]
fn damaged_and_truncated_frames_are_counted_by_cause_and_lose_only_themselves() {
    let mut bytes = stream(&[sample(0), sample(1)]);
    let mut bad = frame(&sample(2));
    bad[5] ^= 0x01; // a flipped bit: the CRC catches it
    if bad[5] == 0 {
        bad[5] = 0x7F;
    }
    bytes.extend(bad);
    bytes.extend(frame(&sample(3)));
    bytes.extend(
        frame(&sample(4))
            .split_last()
            .map(|(_, body)| body.to_vec())
            .unwrap(),
    );
    let report = read_stream(&mut bytes.as_slice(), ReadLimits::default(), |_| {});
    assert_eq!(report.samples, 3);
    assert_eq!(report.lost_slots, 1, "sample 2");
    assert_eq!(report.rejected.crc + report.rejected.framing, 1);
    assert_eq!(report.rejected.truncated, 1, "sample 4 has no delimiter");
}

#[test]
fn the_reader_stops_at_the_slot_limit() {
    let bytes = stream(&(0..100).map(sample).collect::<Vec<_>>());
    // The source hands out small reads, as a serial port does.
    let mut source = ChunkedReader(&bytes, 7);
    let report = read_stream(&mut source, ReadLimits { slots: Some(10) }, |_| {});
    assert_eq!(report.end, host::hdd::StreamEnd::SlotLimit);
    assert!(report.slots() >= 10 && report.slots() < 12, "{report:?}");
    // The read stopped inside a frame (7-byte reads): not a truncated frame.
    assert_eq!(report.rejected.total(), 0, "{report:?}");
}

struct ChunkedReader<'a>(&'a [u8], usize);

impl std::io::Read for ChunkedReader<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.0.len().min(self.1).min(buf.len());
        buf[..n].copy_from_slice(&self.0[..n]);
        self.0 = &self.0[n..];
        Ok(n)
    }
}

#[test]
fn pegctl_hdd_reads_a_recording_and_fails_on_damage() {
    let dir = std::env::temp_dir().join(format!("pegctl-hdd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let clean = dir.join("clean.bin");
    std::fs::write(&clean, stream(&(0..50).map(sample).collect::<Vec<_>>())).unwrap();
    let (code, out, err) = pegctl(&["hdd", "--file", clean.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("50 samples"), "{out}");
    assert!(out.contains("1000.0 Hz"), "{out}");

    let mut bytes = stream(&(0..50).map(sample).collect::<Vec<_>>());
    bytes[100] = if bytes[100] == 0xFF { 0x01 } else { 0xFF };
    let damaged = dir.join("damaged.bin");
    std::fs::write(&damaged, bytes).unwrap();
    let (code, out, _) = pegctl(&["hdd", "--file", damaged.to_str().unwrap()]);
    assert_eq!(code, 4, "{out}");
    assert!(out.contains("lost on the link: 1 slots"), "{out}");
    std::fs::remove_dir_all(&dir).ok();
}
