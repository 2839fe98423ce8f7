//! Nothing lost (docs/reliability.md): the real `pegctl` binary killed with SIGKILL at
//! seeded random points, again and again.
//!
//! - `pegctl record` on a live HDD stream (a pipe on its standard input, fed in odd-sized
//!   pieces as a device would deliver them): every time, the log reads back with
//!   `read_log` up to its last complete frame, the reader says where it stopped, the
//!   frame indices (read here from the bytes, independently of the reader) are
//!   consecutive up to there, the samples are the stream's first ones in order, and the
//!   loss is counted in frames.
//! - `pegctl model synth --out X`: X is always absent, the old complete model or the
//!   new complete one, and whatever is there loads and verifies.
//!
//! `pegctl` is built from the `host` package into this test's target directory (it is
//! not this package's binary, so cargo does not build it for us).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use host::model::ModelFile;
use host::record::{FrameFault, LogError, Record, read_log};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use shared::ati::Status;
use shared::link::{MAX_FRAME, Message, Reading, Sample, encode};

const SEED: u64 = 0x6b11;
const RECORD_KILLS: usize = 30;
const MODEL_KILLS: usize = 40;

/// `target/<profile>/pegctl`, built once per test run.
fn pegctl() -> &'static Path {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        let exe = std::env::current_exe().expect("test binary path");
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>/deps/<test>");
        let mut build = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
        build.args(["build", "--quiet", "-p", "host", "--bin", "pegctl"]);
        if profile_dir.file_name().is_some_and(|n| n == "release") {
            build.arg("--release");
        }
        if let Some(target) = profile_dir.parent() {
            build.arg("--target-dir").arg(target);
        }
        let status = build.status().expect("runs cargo build");
        assert!(status.success(), "cargo build -p host --bin pegctl failed");
        let path = profile_dir.join("pegctl");
        assert!(path.exists(), "{} not built", path.display());
        path
    })
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("kill-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// `n` HDD sample frames, seq 0.., and the byte offset where each one ends.
fn hdd_stream(n: u32) -> (Vec<u8>, Vec<usize>) {
    let mut bytes = Vec::new();
    let mut ends = Vec::new();
    for seq in 0..n {
        let msg = Message::Sample(Sample {
            seq,
            time_us: 1_000_000 + 1_000 * u64::from(seq),
            reading: Reading::Wrench([0.1, -0.2, f32::from(seq as u16) * 1e-3, 0., 0., 0.]),
            status: Status::default(),
        });
        let mut frame = [0u8; MAX_FRAME];
        let len = encode(&msg, &mut frame).expect("encodes");
        bytes.extend_from_slice(&frame[..len]);
        ends.push(bytes.len());
    }
    (bytes, ends)
}

/// The index of every complete frame in `bytes[..good_until]` after the header, read
/// from the bytes: COBS-decode, drop the 4-byte CRC, the body's first field (varint).
fn frame_indices(bytes: &[u8]) -> Vec<u64> {
    bytes
        .split(|&b| b == 0)
        .filter(|f| !f.is_empty())
        .skip(1)
        .map(|f| {
            let body = cobs::decode_vec(f).expect("a good frame decodes");
            let (index, _) =
                postcard::take_from_bytes::<u64>(&body[..body.len() - 4]).expect("an index");
            index
        })
        .collect()
}

#[derive(Debug, Default)]
struct Worst {
    /// Frames lost in the log itself (the partial last frame), per kill.
    log_frames: u64,
    /// HDD frames fed into the pipe but not in the log (in the pipe, in the recorder's
    /// buffers, or the partial last frame), per kill.
    in_flight: u64,
}

#[test]
fn pegctl_record_killed_at_random_points_loses_at_most_the_frame_being_written() {
    let bin = pegctl();
    let dir = temp_dir("record");
    let poses = dir.join("p.csv");
    let mut text = String::from("t,x,y,z,qw,qx,qy,qz\n");
    for i in 0..200 {
        text += &format!("{},0,0,0.1,1,0,0,0\n", f64::from(i) / 960.0);
    }
    std::fs::write(&poses, text).expect("writes");
    // The poses come from a file: the clocks are tied by sync events.
    let sync = dir.join("s.csv");
    std::fs::write(&sync, "mocap_time,sensor_time\n0.0,1.0\n1.0,2.0\n").expect("writes");
    let (stream, ends) = hdd_stream(40_000);
    let stream = std::sync::Arc::new(stream);
    let mut rng = StdRng::seed_from_u64(SEED);
    let (mut worst, mut before_header, mut readable, mut records_total) =
        (Worst::default(), 0, 0, 0u64);
    let started = Instant::now();
    for kill in 0..RECORD_KILLS {
        let trial = format!("k{kill}");
        let mut child = Command::new(bin)
            .args(["record", "--file", "-", "--poses"])
            .arg(&poses)
            .arg("--sync")
            .arg(&sync)
            .args(["--trial", &trial, "--dir"])
            .arg(&dir)
            .args([
                "--tip-below-sensor",
                "0.085",
                "--marker-to-tip",
                "0,0,-0.15,1,0,0,0",
            ])
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawns pegctl record");
        // The live stream: 997-byte pieces (frames cut across writes), one a millisecond.
        let mut stdin = child.stdin.take().expect("piped");
        let feed = {
            let stream = stream.clone();
            std::thread::spawn(move || {
                let mut fed = 0usize;
                for piece in stream.chunks(997) {
                    if stdin.write_all(piece).is_err() {
                        break;
                    }
                    fed += piece.len();
                    std::thread::sleep(Duration::from_millis(1));
                }
                fed
            })
        };
        let delay = Duration::from_micros(rng.random_range(0..400_000));
        std::thread::sleep(delay);
        child.kill().expect("SIGKILL");
        child.wait().expect("reaped");
        let fed = feed.join().expect("feeder");
        let fed_frames = ends.partition_point(|&e| e <= fed) as u64;

        let path = dir.join(format!("{trial}.log"));
        let log = match read_log(&path) {
            // Killed before the header was complete: no log, or a partial header.
            Err(LogError::Io(e)) if e.kind() == std::io::ErrorKind::NotFound => {
                before_header += 1;
                continue;
            }
            Err(LogError::NoHeader(FrameFault::Truncated)) => {
                before_header += 1;
                continue;
            }
            Err(e) => panic!("kill {kind} after {delay:?}: {e}", kind = kill),
            Ok(log) => log,
        };
        readable += 1;
        let r = &log.report;
        let bytes = std::fs::read(&path).expect("reads");
        // Readable up to the last complete frame, and the reader says where it stopped.
        let last_delimiter = bytes.iter().rposition(|&b| b == 0).map_or(0, |p| p + 1);
        assert_eq!(
            r.good_until as usize,
            last_delimiter,
            "kill {kill}: {}",
            r.summary()
        );
        assert_eq!(r.good_until + r.lost_bytes(), r.bytes, "kill {kill}");
        // At most the frame being written is lost, and it is counted as a frame.
        assert!(r.damage.len() <= 1, "kill {kill}: {}", r.summary());
        assert!(
            r.damage.iter().all(|d| d.fault == FrameFault::Truncated),
            "kill {kill}: {:?}",
            r.damage
        );
        assert_eq!(r.lost_records, r.damage.len() as u64, "kill {kill}");
        assert!(!r.closed, "kill {kill}: the stream was still live");
        // Frame indices consecutive up to there, read from the bytes themselves.
        let indices = frame_indices(&bytes[..r.good_until as usize]);
        assert_eq!(indices.len() as u64, r.records, "kill {kill}");
        assert!(
            indices.iter().enumerate().all(|(i, &x)| x == i as u64),
            "kill {kill}: indices not consecutive"
        );
        // The samples are the stream's first ones, in order, none missing.
        let mut samples = 0u32;
        for record in &log.records {
            if let Record::Sample { sample, .. } = record {
                assert_eq!(sample.seq, samples, "kill {kill}: samples out of order");
                samples += 1;
            }
        }
        records_total += r.records;
        worst.log_frames = worst.log_frames.max(r.lost_records);
        worst.in_flight = worst
            .in_flight
            .max(fed_frames.saturating_sub(u64::from(samples)));
    }
    println!(
        "pegctl record: {RECORD_KILLS} SIGKILLs (seed {SEED:#x}) in {:.1} s: {readable} logs \
         read ({records_total} records), {before_header} killed before the header was written; \
         worst case {} frame(s) lost in a log (the partial last frame), {} HDD frames fed but \
         not logged (pipe and recorder buffers)",
        started.elapsed().as_secs_f64(),
        worst.log_frames,
        worst.in_flight
    );
    assert!(
        readable >= RECORD_KILLS / 2,
        "most kills come after the header"
    );
    assert!(worst.log_frames <= 1);
}

#[test]
fn pegctl_model_synth_killed_at_random_points_leaves_the_old_model_or_the_new_one() {
    let bin = pegctl();
    let dir = temp_dir("model");
    let synth = |seed: u64, out: &Path| {
        Command::new(bin)
            .args(["model", "synth", "--seed", &seed.to_string(), "--out"])
            .arg(out)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawns pegctl model synth")
    };
    // The two complete models, and how long a whole run takes.
    let mut reference = Vec::new();
    let mut longest = Duration::ZERO;
    for seed in [1, 2] {
        let out = dir.join(format!("ref-{seed}.json"));
        let t = Instant::now();
        assert!(synth(seed, &out).wait().expect("runs").success());
        longest = longest.max(t.elapsed());
        ModelFile::load(&out).expect("a complete model loads");
        reference.push(std::fs::read(&out).expect("reads"));
    }
    assert_ne!(reference[0], reference[1]);

    let target = dir.join("model.json");
    let mut rng = StdRng::seed_from_u64(SEED);
    let (mut absent, mut old, mut new) = (0, 0, 0);
    let mut current: Option<usize> = None;
    for kill in 0..MODEL_KILLS {
        let next = kill % 2;
        let mut child = synth(next as u64 + 1, &target);
        let limit = (longest.as_micros() as u64 * 12 / 10).max(1);
        std::thread::sleep(Duration::from_micros(rng.random_range(0..limit)));
        let _ = child.kill();
        child.wait().expect("reaped");
        match std::fs::read(&target) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                assert_eq!(
                    current, None,
                    "kill {kill}: a model that was there vanished"
                );
                absent += 1;
            }
            Err(e) => panic!("kill {kill}: {e}"),
            Ok(bytes) => {
                let which = reference
                    .iter()
                    .position(|r| *r == bytes)
                    .unwrap_or_else(|| panic!("kill {kill}: a partial model ({} B)", bytes.len()));
                assert!(
                    which == next || Some(which) == current,
                    "kill {kill}: neither the old model nor the new one"
                );
                if Some(which) == current {
                    old += 1;
                } else {
                    new += 1;
                }
                current = Some(which);
                ModelFile::load(&target).expect("what is there loads and verifies");
            }
        }
    }
    println!(
        "pegctl model synth: {MODEL_KILLS} SIGKILLs within {:.1} ms (a whole run): {absent} \
         left no model yet, {old} the old complete model, {new} the new complete one, never \
         a partial one",
        longest.as_secs_f64() * 1e3 * 1.2
    );
}
