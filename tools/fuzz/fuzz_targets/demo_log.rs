//! Demonstration logs (`host::record::parse_log`): raw bytes as a file, or (mode byte
//! odd) postcard bodies wrapped in valid COBS and CRC frames, so header and record
//! decoding are reached. A log that parses must write back with `LogWriter` and parse
//! again to the same header and records.
#![no_main]

use host::record::{Durability, LogWriter, parse_log};
use libfuzzer_sys::fuzz_target;
use pegctl_fuzz::{scratch, stream};

fuzz_target!(|data: &[u8]| {
    let bytes = stream(data);
    let Ok(log) = parse_log(&bytes) else {
        return;
    };
    let r = &log.report;
    assert!(r.good_until <= r.bytes && r.lost_bytes() <= r.bytes);
    let path = scratch("demo.log");
    let _ = std::fs::remove_file(&path);
    {
        let mut w = LogWriter::create(&path, &log.header, Durability::Batch).unwrap();
        for rec in &log.records {
            w.append(rec.clone()).unwrap();
        }
    }
    let again = parse_log(&std::fs::read(&path).unwrap()).expect("a rewritten log parses");
    assert!(
        again.report.damage.is_empty(),
        "a rewritten log has no damage"
    );
    // Compared as bytes: a record may hold a NaN, which is not equal to itself.
    assert_eq!(
        postcard::to_stdvec(&again.header).unwrap(),
        postcard::to_stdvec(&log.header).unwrap()
    );
    assert_eq!(
        postcard::to_stdvec(&again.records).unwrap(),
        postcard::to_stdvec(&log.records).unwrap()
    );
});
