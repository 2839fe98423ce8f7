//! Demonstration logs: the round trip, crash and corruption behaviour of the reader,
//! the raw demonstration a log gives, and `pegctl record` / `pegctl export` end to end.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking
mod common;

use std::path::{Path, PathBuf};

use common::pegctl;
use host::learn::kinematics::MarkerBody;
use host::record::{
    Durability, FrameFault, Header, LogError, LogWriter, Placement, Record, parse_log,
    raw_demonstration, read_log,
};
use nalgebra::{Rotation3, Vector3};
use shared::ati::Status;
use shared::frames::{Sensor, Tip, Transform};
use shared::link::{Gap, GapReason, MAX_FRAME, Message, Reading, Sample, encode};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("record-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn header() -> Header {
    let marker = Transform::<MarkerBody, Tip>::new(
        Rotation3::from_euler_angles(0.1, -0.2, 0.3).cast::<f32>(),
        Vector3::new(0.01, -0.02, -0.15),
    );
    Header::new(
        "trial-1",
        Placement::from(&Transform::<Sensor, Tip>::along_z(-0.085)),
        Placement::from(&marker),
        "test: hand-made records",
    )
}

fn sample(seq: u32, host_us: Option<u64>) -> Record {
    let t = f32::from(seq as u16) * 1e-3;
    Record::Sample {
        host_us,
        sample: Sample {
            seq,
            time_us: 3_200_000 + 1_000 * u64::from(seq),
            reading: if seq % 7 == 3 {
                Reading::Gauges([seq as i16, -1, 2, -3, 4, -5])
            } else {
                Reading::Wrench([0.5 + t, -1.0, 10.0 - t, 0.01, 0.02, -0.03])
            },
            status: Status::default(),
        },
    }
}

fn pose(i: u32, host_us: Option<u64>) -> Record {
    let t = f64::from(i) / 960.0;
    Record::Pose {
        host_us,
        mocap_time: -1.7 + t,
        position: [0.1 + t * 1e-3, 0.2, 0.3 - t * 1e-2],
        orientation: [0.9, 0.1 * t, -0.2, 0.3],
    }
}

/// A varied set of records: samples (wrench and gauges), a gap, poses, sync pairs, a
/// rejected pose line.
fn records() -> Vec<Record> {
    let mut out = vec![
        Record::Sync {
            mocap_time: -1.7,
            sensor_time: 3.2,
        },
        Record::Sync {
            mocap_time: -1.6,
            sensor_time: 3.3000025,
        },
    ];
    for i in 0..40 {
        out.push(sample(
            i,
            Some(1_765_000_000_000_000 + u64::from(i) * 1_000),
        ));
        if i % 2 == 0 {
            out.push(pose(
                i / 2,
                Some(1_765_000_000_000_500 + u64::from(i) * 1_000),
            ));
        }
    }
    out.push(Record::Gap {
        host_us: None,
        gap: Gap {
            first_seq: 40,
            count: 3,
            time_us: 3_240_000,
            reason: GapReason::SensorTimeout,
        },
    });
    out.push(Record::RejectedPoseLine {
        line: 99,
        text: "0.1,nan,\"x\"".into(),
        reason: "field \"x\" is not a finite number".into(),
    });
    out
}

/// Writes `records` (live durability, so every record is in the file at once) and
/// returns the file's length after the header and after each record.
fn write(path: &Path, records: &[Record], finish: bool) -> Vec<u64> {
    let mut log = LogWriter::create(path, &header(), Durability::Live).expect("creates");
    let len = || std::fs::metadata(path).expect("exists").len();
    let mut ends = vec![len()];
    for r in records {
        log.append(r.clone()).expect("appends");
        ends.push(len());
    }
    if finish {
        log.finish("test done").expect("finishes");
    }
    ends
}

#[test]
fn a_log_reads_back_exactly_as_written() {
    let dir = temp_dir("roundtrip");
    let path = dir.join("t.log");
    let written = records();
    write(&path, &written, true);
    let log = read_log(&path).expect("reads");
    assert_eq!(log.header, header());
    assert_eq!(log.records.len(), written.len() + 1);
    assert_eq!(&log.records[..written.len()], &written[..]);
    assert!(matches!(
        log.records.last(),
        Some(Record::End { records, .. }) if *records == written.len() as u64
    ));
    assert!(log.report.is_clean(), "{}", log.report.summary());
    // The geometry comes back bit for bit as the shared transforms.
    let marker: Transform<MarkerBody, Tip> = log.header.marker_to_tip.transform();
    assert_eq!(Placement::from(&marker), header().marker_to_tip);
    // A second writer never overwrites a recording.
    assert!(matches!(
        LogWriter::create(&path, &header(), Durability::Batch),
        Err(LogError::Io(_))
    ));
}

#[test]
fn a_log_cut_at_any_byte_of_its_last_records_reads_up_to_the_last_complete_one() {
    let dir = temp_dir("truncate");
    let path = dir.join("t.log");
    let written = records();
    let ends = write(&path, &written, false);
    let bytes = std::fs::read(&path).expect("reads");
    let n = written.len();
    // Every cut from the start of the fourth-last record to the end of the file.
    for cut in ends[n - 4]..=ends[n] {
        let log = parse_log(&bytes[..cut as usize]).expect("a cut log still has its header");
        let complete = ends.iter().filter(|&&e| e <= cut).count() - 1;
        assert_eq!(log.records, written[..complete], "cut at {cut}");
        let r = &log.report;
        assert_eq!(r.good_until, ends[complete], "cut at {cut}");
        assert!(!r.closed);
        if cut == ends[complete] {
            assert!(r.damage.is_empty(), "cut at {cut}: {r:?}");
            assert_eq!(r.lost_records, 0);
        } else {
            assert_eq!(r.lost_records, 1, "cut at {cut}");
            assert_eq!(r.damage.len(), 1);
            assert_eq!(r.damage[0].fault, FrameFault::Truncated);
            assert_eq!(r.damage[0].offset, ends[complete]);
            assert_eq!(r.lost_bytes(), cut - ends[complete]);
        }
    }
    // Cut inside the header: no log, a typed error.
    for cut in 0..ends[0] as usize {
        assert!(
            matches!(parse_log(&bytes[..cut]), Err(LogError::NoHeader(_))),
            "cut at {cut}"
        );
    }
}

#[test]
fn a_corrupted_byte_loses_only_its_record_and_the_reader_resyncs() {
    let dir = temp_dir("corrupt");
    let path = dir.join("t.log");
    let written = records();
    let ends = write(&path, &written, true);
    let bytes = std::fs::read(&path).expect("reads");
    let k = 20; // the damaged record
    let (start, end) = (ends[k] as usize, ends[k + 1] as usize);
    for at in start..end {
        let mut damaged = bytes.clone();
        damaged[at] ^= 0x55;
        let log = parse_log(&damaged).expect("reads");
        let r = &log.report;
        // Flipping the delimiter merges the record with the next: both are lost.
        let lost = if at == end - 1 { 2 } else { 1 };
        assert_eq!(r.lost_records, lost, "byte {at}: {r:?}");
        assert!(!r.damage.is_empty() && r.damage[0].offset == start as u64);
        assert!(r.closed);
        let mut expected = written.clone();
        expected.drain(k..k + lost as usize);
        assert_eq!(&log.records[..expected.len()], &expected[..], "byte {at}");
    }
}

#[test]
fn files_that_are_not_logs_are_typed_errors() {
    assert!(matches!(parse_log(&[]), Err(LogError::NoHeader(_))));
    assert!(matches!(
        parse_log(b"t,x,y,z\n1,2,3,4\n"),
        Err(LogError::NoHeader(_))
    ));
    // A valid frame that is not a header: an HDD link frame.
    let mut frame = [0u8; MAX_FRAME];
    let n = encode(&Message::Gap(gap(0, 1)), &mut frame).expect("encodes");
    assert!(parse_log(&frame[..n]).is_err());
    // A newer version.
    let dir = temp_dir("version");
    let path = dir.join("v2.log");
    let mut h = header();
    h.version = 2;
    LogWriter::create(&path, &h, Durability::Batch)
        .and_then(|w| w.finish(""))
        .expect("writes");
    assert!(matches!(
        read_log(&path),
        Err(LogError::Version { found: 2 })
    ));
}

fn gap(first_seq: u32, count: u32) -> Gap {
    Gap {
        first_seq,
        count,
        time_us: 0,
        reason: GapReason::Overrun,
    }
}

/// A log whose clocks are known: the sensor clock 3.2 s ahead and 25 ppm fast, the
/// motion capture 1.7 s behind and 40 ppm slow, against true time.
fn clocked_log(with_sync: bool, with_host: bool) -> host::record::Log {
    let sensor = |t: f64| 3.2 + t * (1.0 + 25e-6);
    let mocap = |t: f64| -1.7 + t * (1.0 - 40e-6);
    let host = |t: f64| with_host.then_some(1_765_000_000_000_000 + (t * 1e6).round() as u64);
    let mut records = Vec::new();
    if with_sync {
        for i in 0..20 {
            let t = f64::from(i) * 0.1;
            records.push(Record::Sync {
                mocap_time: mocap(t),
                sensor_time: sensor(t),
            });
        }
    }
    for i in 0..2000u32 {
        let t = f64::from(i) * 1e-3;
        records.push(Record::Sample {
            host_us: host(t),
            sample: Sample {
                seq: i,
                time_us: (sensor(t) * 1e6).round() as u64,
                reading: Reading::Wrench([1.0, 2.0, 3.0, 0.1, 0.2, 0.3]),
                status: Status::default(),
            },
        });
    }
    for i in 0..1920u32 {
        let t = f64::from(i) / 960.0;
        records.push(Record::Pose {
            host_us: host(t),
            mocap_time: mocap(t),
            position: [t, 0.0, 0.0],
            orientation: [2.0, 0.0, 0.0, 0.0], // not normalised: the reader normalises
        });
    }
    host::record::Log {
        header: header(),
        records,
        report: Default::default(),
    }
}

#[test]
fn a_log_gives_the_raw_demonstration_with_its_clock_map() {
    let expected_rate = (1.0 + 25e-6) / (1.0 - 40e-6);
    let expected_offset = 3.2 + 1.7 * expected_rate;
    for (sync, host_times) in [(true, false), (false, true)] {
        let raw = raw_demonstration(&clocked_log(sync, host_times)).expect("converts");
        assert_eq!(raw.wrenches.len(), 2000);
        assert_eq!(raw.poses.len(), 1920);
        assert_eq!(
            raw.wrenches[5],
            [1.0, 2.0, 3.0, 0.1f32, 0.2f32, 0.3f32].map(f64::from)
        );
        assert_eq!(raw.poses[3].rotation, Rotation3::identity());
        // Within 2 ppm and 2 µs (host times are whole µs).
        assert!(
            (raw.clock.rate - expected_rate).abs() < 2e-6,
            "{:?}",
            raw.clock
        );
        assert!(
            (raw.clock.offset - expected_offset).abs() < 2e-6,
            "{:?}",
            raw.clock
        );
    }
    assert!(matches!(
        raw_demonstration(&clocked_log(false, false)),
        Err(host::record::RawError::NoClockPairs)
    ));
    // Gauge readings cannot be converted without the calibration.
    let mut log = clocked_log(true, false);
    log.records.push(sample(3, None));
    assert!(matches!(
        raw_demonstration(&log),
        Err(host::record::RawError::Gauges { seq: 3 })
    ));
}

/// An HDD stream file: samples 0..n with a gap message for slots 100..103.
fn hdd_file(path: &Path, n: u32) -> u64 {
    let mut bytes = Vec::new();
    let mut samples = 0;
    for seq in 0..n {
        let msg = match seq {
            100 => Message::Gap(gap(100, 3)),
            101..103 => continue,
            _ => {
                samples += 1;
                Message::Sample(Sample {
                    seq,
                    time_us: 5_000_000 + 1_000 * u64::from(seq),
                    reading: Reading::Wrench([0.1, 0.2, f32::from(seq as u16) * 1e-3, 0., 0., 0.]),
                    status: Status::default(),
                })
            }
        };
        let mut frame = [0u8; MAX_FRAME];
        let len = encode(&msg, &mut frame).expect("encodes");
        bytes.extend_from_slice(&frame[..len]);
    }
    std::fs::write(path, bytes).expect("writes");
    samples
}

fn pose_csv(path: &Path, n: u32, bad_line: bool) {
    // Columns in another order than the reader's, to show they are found by name.
    let mut text = String::from("x,y,z,t,qw,qx,qy,qz\n");
    for i in 0..n {
        let t = -1.0 + f64::from(i) / 960.0;
        text += &format!("{},0.2,0.3,{t},1,0,0,0\n", f64::from(i) * 1e-5);
        if bad_line && i == 10 {
            text += "0.1,0.2,oops,1,0,0,0\n";
        }
    }
    let mut bytes = text.into_bytes();
    if bad_line {
        bytes.extend_from_slice(b"\xff\xfe,1,2\n"); // not UTF-8: kept, rejected
    }
    std::fs::write(path, bytes).expect("writes");
}

fn sync_csv(path: &Path) {
    std::fs::write(
        path,
        "mocap_time,sensor_time\n-1.0,5.0\n-0.5,5.5\n0.0,6.0\n",
    )
    .expect("writes");
}

/// `pegctl record` on an HDD stream and a pose file with its sync events.
fn record_args<'a>(
    dir: &'a str,
    trial: &'a str,
    poses: &'a str,
    hdd: &'a str,
    sync: &'a str,
) -> Vec<&'a str> {
    vec![
        "record",
        "--file",
        hdd,
        "--poses",
        poses,
        "--trial",
        trial,
        "--dir",
        dir,
        "--tip-below-sensor",
        "0.085",
        "--marker-to-tip",
        "0,0,-0.15,1,0,0,0",
        "--sync",
        sync,
    ]
}

#[test]
fn pegctl_record_writes_one_log_per_trial_and_export_writes_csv_and_mcap() {
    let dir = temp_dir("cli");
    let s = |p: PathBuf| p.to_string_lossy().into_owned();
    let (hdd, poses, sync) = (
        s(dir.join("hdd.bin")),
        s(dir.join("p.csv")),
        s(dir.join("s.csv")),
    );
    let samples = hdd_file(Path::new(&hdd), 2000);
    pose_csv(Path::new(&poses), 1900, false);
    sync_csv(Path::new(&sync));
    let logs = s(dir.join("demos"));
    // A pose file without sync events: refused before a log exists (its poses arrive
    // all at once, so their receive times cannot fit the clocks).
    let mut no_sync = record_args(&logs, "trial-a", &poses, &hdd, &sync);
    no_sync.truncate(no_sync.len() - 2);
    let (code, out, err) = pegctl(&no_sync);
    assert_eq!(code, 2, "{out}{err}");
    assert!(err.contains("give --sync"), "{err}");
    assert!(!dir.join("demos/trial-a.log").exists());

    let args = record_args(&logs, "trial-a", &poses, &hdd, &sync);
    let (code, out, err) = pegctl(&args);
    assert_eq!(code, 0, "{out}{err}");
    let log_path = dir.join("demos/trial-a.log");
    let log = read_log(&log_path).expect("reads");
    assert!(log.report.is_clean(), "{}", log.report.summary());
    assert_eq!(log.header.trial, "trial-a");
    let count = |f: fn(&Record) -> bool| log.records.iter().filter(|r| f(r)).count() as u64;
    assert_eq!(count(|r| matches!(r, Record::Sample { .. })), samples);
    assert_eq!(count(|r| matches!(r, Record::Gap { .. })), 1);
    assert_eq!(count(|r| matches!(r, Record::Pose { .. })), 1900);
    assert_eq!(count(|r| matches!(r, Record::Sync { .. })), 3);
    // Live records carry their receive time.
    assert!(
        log.records
            .iter()
            .all(|r| !matches!(r, Record::Sample { host_us: None, .. }))
    );
    let raw = raw_demonstration(&log).expect("a raw demonstration");
    assert_eq!(raw.wrench_times.len() as u64, samples);
    assert!((raw.clock.offset - 6.0).abs() < 1e-9 && (raw.clock.rate - 1.0).abs() < 1e-9);

    // The same trial name again: refused, the first recording kept.
    let (code, _, err) = pegctl(&args);
    assert_eq!(code, 2, "{err}");
    assert!(read_log(&log_path).is_ok());

    // A bad pose line: kept as a record, exit status 4.
    pose_csv(Path::new(&poses), 50, true);
    let (code, out, err) = pegctl(&record_args(&logs, "trial-b", &poses, &hdd, &sync));
    assert_eq!(code, 4, "{out}{err}");
    let b = read_log(&dir.join("demos/trial-b.log")).expect("reads");
    assert!(b.records.iter().any(
        |r| matches!(r, Record::RejectedPoseLine { line: 13, text, .. } if text.contains("oops"))
    ));
    assert!(b.records.iter().any(
        |r| matches!(r, Record::RejectedPoseLine { line: 53, reason, .. } if reason == "not UTF-8")
    ));

    // A pose stream with no pose in it: the log is written, exit status 4.
    std::fs::write(&poses, "t,x,y,z,qw,qx,qy,qz\n").expect("writes");
    let (code, out, err) = pegctl(&record_args(&logs, "trial-no-poses", &poses, &hdd, &sync));
    assert_eq!(code, 4, "{out}{err}");
    assert!(err.contains("no pose arrived"), "{err}");
    let empty = read_log(&dir.join("demos/trial-no-poses.log")).expect("reads");
    assert!(
        !empty
            .records
            .iter()
            .any(|r| matches!(r, Record::Pose { .. }))
    );

    // Export.
    let csv = dir.join("csv");
    let mcap_path = dir.join("t.mcap");
    let (code, out, err) = pegctl(&[
        "export",
        &s(log_path),
        "--csv",
        &s(csv.clone()),
        "--mcap",
        &s(mcap_path.clone()),
    ]);
    assert_eq!(code, 0, "{out}{err}");
    let rows = |name: &str| {
        std::fs::read_to_string(csv.join(name))
            .expect("exported")
            .lines()
            .count() as u64
            - 1
    };
    assert_eq!(rows("samples.csv"), samples);
    assert_eq!(rows("gaps.csv"), 1);
    assert_eq!(rows("poses.csv"), 1900);
    assert_eq!(rows("sync.csv"), 3);
    assert_eq!(rows("rejected_pose_lines.csv"), 0);
    assert!(std::fs::read_to_string(csv.join("header.json")).is_ok_and(|h| h.contains("trial-a")));
    // The exported pose CSV is a pose stream `pegctl record` reads.
    let (code, out, err) = pegctl(&record_args(
        &logs,
        "trial-c",
        &s(csv.join("poses.csv")),
        &hdd,
        &sync,
    ));
    assert_eq!(code, 0, "{out}{err}");

    // The MCAP file reads back with the mcap crate: messages per topic.
    let bytes = std::fs::read(&mcap_path).expect("exported");
    let mut per_topic = std::collections::BTreeMap::<String, u64>::new();
    for message in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let message = message.expect("a message");
        assert_eq!(message.channel.message_encoding, "json");
        serde_json::from_slice::<serde_json::Value>(&message.data).expect("JSON");
        *per_topic.entry(message.channel.topic.clone()).or_default() += 1;
    }
    let got = |t: &str| per_topic.get(t).copied().unwrap_or(0);
    assert_eq!(got("/hdd/sample"), samples);
    assert_eq!(got("/hdd/gap"), 1);
    assert_eq!(got("/mocap/pose"), 1900);
    assert_eq!(got("/sync"), 3);
    let summary = mcap::Summary::read(&bytes)
        .expect("a summary")
        .expect("present");
    assert_eq!(summary.channels.len(), 5);
}

#[test]
fn pegctl_record_killed_mid_trial_leaves_a_readable_log() {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let dir = temp_dir("kill");
    let poses = dir.join("p.csv");
    pose_csv(&poses, 100, false);
    let sync = dir.join("s.csv");
    sync_csv(&sync);
    let hdd = dir.join("hdd.bin");
    hdd_file(&hdd, 3000);
    let stream = std::fs::read(&hdd).expect("reads");
    let logs = dir.join("demos");
    let mut child = Command::new(env!("CARGO_BIN_EXE_pegctl"))
        .args(record_args(
            &logs.to_string_lossy(),
            "killed",
            &poses.to_string_lossy(),
            "-",
            &sync.to_string_lossy(),
        ))
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .expect("spawns");
    let log_path = logs.join("killed.log");
    // Feed a seeded-random amount of the stream in odd-sized pieces (frames cut across
    // writes), wait until the recorder has logged part of it, then SIGKILL.
    let mut stdin = child.stdin.take().expect("piped");
    let cut = 20_000 + (std::process::id() as usize * 7919) % 60_000;
    for piece in stream[..cut].chunks(997) {
        stdin.write_all(piece).expect("writes");
    }
    stdin.flush().expect("flushes");
    // Wait on what is asserted below (over 100 samples logged), not on the file's size:
    // the poses come first and fill the first kilobytes.
    let logged = |path: &Path| {
        read_log(path).map_or(0, |log| {
            log.records
                .iter()
                .filter(|r| matches!(r, Record::Sample { .. }))
                .count()
        })
    };
    let waiting = std::time::Instant::now();
    while logged(&log_path) <= 100 {
        assert!(
            waiting.elapsed() < std::time::Duration::from_secs(60),
            "the recorder logged no more than 100 samples in 60 s"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    child.kill().expect("SIGKILL");
    child.wait().expect("reaped");
    let log = read_log(&log_path).expect("a killed recording reads");
    let r = &log.report;
    assert!(!r.closed);
    assert!(r.lost_records <= 1, "{}", r.summary());
    assert_eq!(r.good_until + r.lost_bytes(), r.bytes);
    // The samples that made it are the stream's first ones, in order, none missing.
    let seqs: Vec<u32> = log
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Sample { sample, .. } => Some(sample.seq),
            _ => None,
        })
        .collect();
    assert!(seqs.len() > 100, "{} samples", seqs.len());
    let expected: Vec<u32> = (0..3000).filter(|s| !(100..103).contains(s)).collect();
    assert_eq!(seqs, expected[..seqs.len()]);
}

/// Found by fuzzing (tools/fuzz, `demo_log`): record indices whose gaps add up past
/// `u64::MAX` overflowed the lost-record count (a panic in a debug build).
#[test]
fn record_indices_whose_gaps_overflow_u64_are_counted_saturated() {
    let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);
    let frame = |body: Vec<u8>| {
        let mut payload = body.clone();
        payload.extend_from_slice(&crc.checksum(&body).to_le_bytes());
        let mut f = cobs::encode_vec(&payload);
        f.push(0);
        f
    };
    let mut bytes = frame(postcard::to_stdvec(&header()).unwrap());
    for index in [u64::MAX - 1, 0, u64::MAX - 1] {
        let entry = host::record::Entry {
            index,
            record: sample(1, None),
        };
        bytes.extend(frame(postcard::to_stdvec(&entry).unwrap()));
    }
    let log = parse_log(&bytes).expect("a log with odd indices still reads");
    assert_eq!(log.records.len(), 3);
    assert_eq!(log.report.lost_records, u64::MAX);
}

#[test]
fn a_pose_on_the_command_line_is_read_as_written_and_bad_ones_are_refused() {
    use host::record::parse_pose;
    use nalgebra::Vector3;
    // 90° about z, written with a quaternion of length 2: x goes to y.
    let pose = parse_pose("0.01,-0.02,0.15, 1.4142136,0,0,1.4142136").expect("a pose");
    assert!((pose.translation.vector - Vector3::new(0.01, -0.02, 0.15)).norm() < 1e-12);
    assert!((pose.rotation * Vector3::x() - Vector3::y()).norm() < 1e-6);
    for bad in [
        "0,0,0.15,1,0,0",
        "0,0,0.15,1,0,0,0,0",
        "0,0,x,1,0,0,0",
        "0,0,NaN,1,0,0,0",
        "0,0,0.15,inf,0,0,0",
        "0,0,0.15,0,0,0,0",
    ] {
        assert!(parse_pose(bad).is_err(), "{bad} accepted");
    }
}
