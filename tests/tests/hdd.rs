//! The HDD stream end to end without a board: the virtual HDD (virtual Mini45 →
//! shared driver → shared scheduler → link frames) writes to a pseudo-terminal, and
//! the host's reader (`host::hdd`, what `pegctl hdd --device` runs) opens the pty's
//! slave as a serial port, sends its commands as link frames and checks every slot.
//! The virtual board runs on a simulated clock, as fast as the pty drains: 60 s of
//! 1 kHz board time take well under that of wall time (not asserted).
use std::time::Duration;

use host::hdd::{ReadLimits, StreamEnd, StreamReport, open_device, read_stream, send_commands};
use shared::link::{Command, Message};
use tools::devices::virtual_hdd::{Pty, ServeLimits, VirtualHdd, serve};
use tools::devices::virtual_mini45::{Mini45Config, VirtualMini45};

const SLOTS: u64 = 60_000; // 60 s at 1 kHz

fn load(t_us: u64) -> [f64; 6] {
    let t = t_us as f64 * 1e-6;
    [
        2.0 * (3.0 * t).sin(),
        0.0,
        10.0 + 5.0 * (0.5 * t).sin(),
        0.0,
        0.05 * (t).cos(),
        0.0,
    ]
}

/// Streams `SLOTS` slots through a pty, the board corrupting every `corrupt_every`-th
/// frame; returns the reader's report and the frames the board wrote and corrupted.
fn stream_through_pty(corrupt_every: Option<u64>) -> (StreamReport, (u64, u64), u64) {
    let pty = Pty::open().expect("openpty");
    let mut master = pty.master.try_clone().expect("dup master");
    let sensor = VirtualMini45::new(Mini45Config::default(), Box::new(load)).expect("sensor");
    // Start near the 32-bit wrap of the board's µs counter (71.6 min).
    let mut hdd = VirtualHdd::new(sensor, u64::from(u32::MAX) - 20_000_000).expect("session");
    if let Some(k) = corrupt_every {
        hdd.corrupt_every(k);
    }
    let wall = std::time::Instant::now();
    let board = std::thread::spawn(move || {
        serve(&mut hdd, &mut master, &ServeLimits::simulated(SLOTS)).expect("virtual HDD serves");
        hdd
    });
    let mut port = open_device(&pty.slave_path, 1_000_000, Duration::from_secs(10))
        .expect("the pty opens as a serial port");
    send_commands(&mut port, &[Command::Bias, Command::Start]).expect("commands go out");
    let mut previous_time = None;
    let mut monotonic = true;
    let report = read_stream(
        &mut port,
        ReadLimits { slots: Some(SLOTS) },
        |m: &Message| {
            if let Message::Sample(s) = m {
                monotonic &= previous_time.is_none_or(|t| s.time_us > t);
                previous_time = Some(s.time_us);
            }
        },
    );
    assert_eq!(report.end, StreamEnd::SlotLimit, "{}", report.summary());
    let hdd = board.join().expect("board thread");
    // For docs/hdd.md (printed with --nocapture, never asserted).
    eprintln!(
        "{} bytes, {} frames in {:.2} s wall time",
        report.bytes,
        hdd.frames().0,
        wall.elapsed().as_secs_f64()
    );
    assert!(
        monotonic,
        "board timestamps increase across the counter wrap"
    );
    (report, hdd.frames(), hdd.scheduler().stats().slots)
}

#[test]
fn sixty_seconds_at_1khz_through_a_pty_arrive_complete() {
    let (report, (written, corrupted), slots) = stream_through_pty(None);
    assert_eq!(slots, SLOTS);
    assert_eq!((written, corrupted), (SLOTS, 0));
    assert_eq!(report.samples, SLOTS, "{}", report.summary());
    assert_eq!(report.slots(), SLOTS);
    assert_eq!(report.lost_slots, 0);
    assert_eq!(report.gap_slots, [0, 0, 0]);
    assert_eq!(report.rejected.total(), 0);
    assert_eq!(report.restarts, 0);
    assert_eq!(report.status_errors, 0);
    let rate = report.rate_hz().expect("a rate");
    assert!((rate - 1000.0).abs() < 1e-6, "board-time rate {rate}");
    let span = report.last_time_us.unwrap() - report.first_time_us.unwrap();
    assert_eq!(span, (SLOTS - 1) * 1000);
}

#[test]
fn corrupted_frames_are_counted_exactly_and_the_reader_resynchronises() {
    let (report, (written, corrupted), _) = stream_through_pty(Some(97));
    assert_eq!(written, SLOTS);
    assert_eq!(corrupted, SLOTS / 97);
    assert_eq!(report.rejected.total(), corrupted, "{}", report.summary());
    assert_eq!(report.rejected.truncated, 0);
    // Each damaged frame costs exactly its own slot: the next frame decodes.
    assert_eq!(report.lost_slots, corrupted);
    assert_eq!(report.samples, SLOTS - corrupted);
    assert_eq!(report.slots(), SLOTS);
}
