//! The HDD link reader (`shared::link::FrameReader`): raw bytes as from the serial
//! port, or (mode byte odd) postcard bodies wrapped in valid CRC and COBS so the
//! message decoding behind the checksum is reached. Every decoded message must
//! re-encode and decode to the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pegctl_fuzz::stream;
use shared::link::{FrameReader, MAX_FRAME, Message, encode};

fn feed(reader: &mut FrameReader, bytes: &[u8]) -> Vec<Message> {
    bytes
        .iter()
        .filter_map(|b| reader.push(*b))
        .filter_map(Result::ok)
        .collect()
}

fuzz_target!(|data: &[u8]| {
    let stream = stream(data);
    let mut reader = FrameReader::new();
    let messages = feed(&mut reader, &stream);
    let _ = reader.finish();
    let stats = reader.stats();
    assert_eq!(stats.frames, messages.len() as u64);
    assert!(stats.bytes_dropped <= stream.len() as u64);
    for msg in messages {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&msg, &mut buf).expect("a decoded message encodes");
        let again = feed(&mut FrameReader::new(), &buf[..n]);
        assert_eq!(again.len(), 1, "a re-encoded message decodes");
        let mut buf2 = [0u8; MAX_FRAME];
        let m = encode(&again[0], &mut buf2).expect("encodes");
        assert_eq!(buf[..n], buf2[..m]);
    }
});
