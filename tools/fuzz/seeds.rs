//! Writes the seed corpus (`corpus/<target>/`) from the project's own encoders: the
//! virtual sensor's answers, link frames, Stream Motion packets, a model and its
//! compiled form, a demonstration log and the example cell configuration.
//! `cargo run --example seeds` from `tools/fuzz`; the output is committed.

use std::fs;
use std::path::{Path, PathBuf};

use host::controller::config::RunConfig;
use host::model::{CompiledModel, ModelFile, synthetic_mixture};
use host::record::{Durability, Header, LogWriter, Placement, Record};
use host::stream_motion::wire::{
    Command, CommandPosition, DataStyle, FromRobot, Io, LimitKind, LimitRequest, LimitTable,
    Status as SmStatus, StatusFlags, ToRobot,
};
use pegctl_fuzz::{
    BASE_ID, BATCH_END, FRAMED, FakeBus, RAW, StepClock, join_bodies, push_session_frame, unframe,
};
use shared::ati::codec::{Answer, FirmwareVersion};
use shared::ati::{Session, Status};
use shared::link::{Command as LinkCommand, Gap, GapReason, MAX_FRAME, Message, Reading, Sample};

fn write(dir: &Path, target: &str, name: &str, bytes: &[u8]) {
    let d = dir.join(target);
    fs::create_dir_all(&d).unwrap();
    fs::write(d.join(name), bytes).unwrap();
}

/// A framed stream as two seeds: as it is, and as its bodies (`<name>-bodies`).
fn write_framed(dir: &Path, target: &str, name: &str, stream: &[u8]) {
    write(dir, target, name, &with_mode(RAW, stream));
    let bodies = join_bodies(&unframe(stream));
    write(
        dir,
        target,
        &format!("{name}-bodies"),
        &with_mode(FRAMED, &bodies),
    );
}

/// Datagrams as `packet-0`, `packet-1`, …
fn write_packets<'a>(dir: &Path, target: &str, packets: impl Iterator<Item = &'a [u8]>) {
    for (i, p) in packets.enumerate() {
        write(dir, target, &format!("packet-{i}"), p);
    }
}

fn with_mode(mode: u8, bytes: &[u8]) -> Vec<u8> {
    let mut v = vec![mode];
    v.extend_from_slice(bytes);
    v
}

/// The answers of a Mini45 opening a session and answering `polls` gauge polls.
fn session(firmware_minor: u8, polls: usize, status: Status) -> Vec<u8> {
    let mut out = Vec::new();
    let mut batch = |answers: &[Answer]| {
        for a in answers {
            push_session_frame(&mut out, &a.encode(BASE_ID));
        }
        out.push(BATCH_END);
    };
    let firmware = FirmwareVersion {
        major: if firmware_minor > 7 { 4 } else { 3 },
        minor: firmware_minor,
        build: 7,
    };
    batch(&[Answer::FirmwareVersion(firmware)]);
    batch(&[Answer::SerialNumber(*b"FT24601 ")]);
    batch(&[Answer::Units {
        force: 2,
        torque: 3,
    }]);
    if firmware.has_counts_per_unit() {
        batch(&[Answer::CountsPerUnit {
            force: 1_000_000,
            torque: 1_000_000,
        }]);
    }
    for row in 0..6u8 {
        let parts: Vec<Answer> = (0..3u8)
            .map(|part| Answer::CalibrationPart {
                part,
                coefficients: [7250.0 * f32::from(row + 1), -580.0 * f32::from(part)],
            })
            .collect();
        batch(&parts);
    }
    for k in 0..polls as i16 {
        batch(&[
            Answer::GaugesFirst {
                status,
                gauges: [100 * k, -3, 20_000],
            },
            Answer::GaugesSecond([5, -20_000, k]),
        ]);
    }
    out
}

fn link_frame(msg: &Message) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    let n = shared::link::encode(msg, &mut buf).unwrap();
    buf[..n].to_vec()
}

fn main() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("corpus");
    let tmp = std::env::temp_dir().join(format!("pegctl-seeds-{}", std::process::id()));
    fs::create_dir_all(&tmp).unwrap();

    // ATI session: leading script byte, then the answers; each seed opens and polls.
    let good = session(1, 3, Status(0));
    let mut s = Session::open(FakeBus::new(&good), StepClock::default(), BASE_ID, 2000)
        .expect("the seed session opens");
    s.poll().expect("the seed session polls");
    write(
        &dir,
        "ati_session",
        "open-v4-3-polls",
        &with_mode(0, &session(1, 3, Status(0))),
    );
    write(
        &dir,
        "ati_session",
        "open-v3-bias",
        &with_mode(0x41, &session(7, 4, Status(0))),
    );
    write(
        &dir,
        "ati_session",
        "open-status-error",
        &with_mode(0, &session(1, 1, Status(0x8000 | Status::SUPPLY_LOW.0))),
    );

    // HDD link: a stream of real frames, raw and as bodies.
    let status = Status(0);
    let messages = [
        Message::Sample(Sample {
            seq: 1,
            time_us: 1_000,
            reading: Reading::Gauges([1, -2, 3, -4, 5, -6]),
            status,
        }),
        Message::Sample(Sample {
            seq: 2,
            time_us: 2_000,
            reading: Reading::Wrench([0.5, -1.0, 12.0, 0.01, -0.02, 0.0]),
            status,
        }),
        Message::Gap(Gap {
            first_seq: 3,
            count: 2,
            time_us: 3_000,
            reason: GapReason::SensorTimeout,
        }),
        Message::Command(LinkCommand::SetRate { hz: 1000 }),
        Message::Command(LinkCommand::Start),
    ];
    let stream: Vec<u8> = messages.iter().flat_map(link_frame).collect();
    write_framed(&dir, "link_reader", "stream", &stream);

    // Stream Motion, both directions.
    let io = Io {
        kind: 2,
        index: 16,
        mask: 0xFF,
    };
    let from = [
        FromRobot::Status(SmStatus {
            seq: 7,
            flags: StatusFlags(0x0D),
            read_io: io,
            read_io_value: 0xA5,
            timestamp_ms: 3000,
            cartesian: [550.0, 0.0, 400.0, 180.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            joints_deg: [0.0, 10.0, -20.0, 0.0, 90.0, 0.0, 0.0, 0.0, 0.0],
            motor_current: [1.5; 9],
        }),
        FromRobot::LimitTable(LimitTable {
            axis: 1,
            kind: LimitKind::Velocity,
            vmax_mm_s: 2000,
            interval_ms: 8,
            no_payload: [100.0; 20],
            full_payload: [80.0; 20],
        }),
        FromRobot::Version(3),
        FromRobot::Position(CommandPosition {
            timestamp_ms: 12,
            cartesian: [550.0, 0.0, 400.0, 180.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            joints_deg: [0.0; 9],
        }),
    ];
    let from_packets: Vec<_> = from.iter().map(|p| p.encode()).collect();
    write_packets(
        &dir,
        "sm_from_robot",
        from_packets.iter().map(|d| d.as_bytes()),
    );
    let to = [
        ToRobot::Start,
        ToRobot::Stop,
        ToRobot::VersionRequest,
        ToRobot::PositionRequest,
        ToRobot::LimitRequest(LimitRequest {
            axis: 3,
            kind: LimitKind::Acceleration,
        }),
        ToRobot::Command(Command::motion(
            42,
            DataStyle::Cartesian,
            [550.0, 0.0, 399.5, 180.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            false,
        )),
        ToRobot::Command(Command::motion(43, DataStyle::Joint, [1.0; 9], true)),
    ];
    let to_packets: Vec<_> = to.iter().map(|p| p.encode()).collect();
    write_packets(&dir, "sm_to_robot", to_packets.iter().map(|d| d.as_bytes()));

    // Models: two components of the synthetic mixture, as JSON and compiled.
    let mut mixture: Vec<_> = synthetic_mixture(1).into_iter().take(2).collect();
    let total: f64 = mixture.iter().map(|g| g.weight).sum();
    for g in &mut mixture {
        g.weight /= total;
    }
    let model = ModelFile::new("synthetic (fuzz seed)", mixture);
    let json = tmp.join("model.json");
    model.save(&json).unwrap();
    let text = fs::read(&json).unwrap();
    write(&dir, "model_json", "model", &with_mode(RAW, &text));
    write(
        &dir,
        "model_json",
        "model-resealed",
        &with_mode(FRAMED, &text),
    );
    assert_eq!(ModelFile::load(&json).unwrap(), model);
    let gmr = model.compile(&json).unwrap();
    let compiled = tmp.join("model.gmr");
    CompiledModel::save(&gmr, &compiled).unwrap();
    let bytes = fs::read(&compiled).unwrap();
    write(&dir, "model_compiled", "model", &with_mode(RAW, &bytes));
    let body = &bytes[CompiledModel::MAGIC.len()..bytes.len() - 4];
    write(
        &dir,
        "model_compiled",
        "model-body",
        &with_mode(FRAMED, body),
    );

    // A demonstration log with one record of each kind.
    let placement = Placement {
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        origin: [0.0, 0.0, -0.06],
    };
    let header = Header::new("seed", placement, placement, "fuzz seed");
    let log = tmp.join("demo.log");
    let mut w = LogWriter::create(&log, &header, Durability::Batch).unwrap();
    for msg in &messages[..3] {
        w.append(match *msg {
            Message::Sample(sample) => Record::Sample {
                host_us: Some(1),
                sample,
            },
            Message::Gap(gap) => Record::Gap { host_us: None, gap },
            Message::Command(_) => unreachable!(),
        })
        .unwrap();
    }
    w.append(Record::Pose {
        host_us: None,
        mocap_time: 0.5,
        position: [0.5, 0.0, 0.4],
        orientation: [1.0, 0.0, 0.0, 0.0],
    })
    .unwrap();
    w.append(Record::Sync {
        mocap_time: 0.5,
        sensor_time: 0.001,
    })
    .unwrap();
    w.append(Record::RejectedPoseLine {
        line: 3,
        text: "1.0,x".into(),
        reason: "bad number".into(),
    })
    .unwrap();
    w.finish("seed").unwrap();
    let bytes = fs::read(&log).unwrap();
    assert!(host::record::parse_log(&bytes).unwrap().report.is_clean());
    write_framed(&dir, "demo_log", "log", &bytes);

    // The cell configuration: the documented example, and with the optional keys set.
    let example = include_str!("../../host/examples/cell.toml");
    write(&dir, "cell_config", "example", example.as_bytes());
    let full = example
        .replace("# local = ", "local = ")
        .replace("# status_timeout_ms", "status_timeout_ms")
        .replace("# bias_samples", "bias_samples")
        .replace("# [stability]", "[stability]")
        .replace("# kd_", "kd_")
        .replace("# ki", "ki")
        .replace("# preload_", "preload_");
    for text in [example, full.as_str()] {
        RunConfig::parse(text, Path::new("/cell"), "seed").expect("the seed configuration parses");
    }
    write(&dir, "cell_config", "full", full.as_bytes());

    fs::remove_dir_all(&tmp).unwrap();
}
