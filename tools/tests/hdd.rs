//! The HDD's scheduler (`shared::hdd`) driving the shared driver against the
//! virtual Mini45, in-process on a simulated clock: one sequence number per slot,
//! every missing slot an explicit gap with its reason, status flags with the
//! sample, commands, bias, rate changes, the counter wrap, and the virtual HDD's
//! frames.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking
use std::sync::{Arc, Mutex};

use shared::ati::session::Clock;
use shared::ati::{Session, Status};
use shared::hdd::{
    BIAS_SAMPLES, CommandError, Effect, FAULT_AFTER_SLOTS, Indicator, Mode, Scheduler,
};
use shared::link::{Command, FrameReader, Gap, GapReason, LinkError, Message, Reading, Sample};
use tools::devices::virtual_hdd::VirtualHdd;
use tools::devices::virtual_mini45::{
    FaultPlan, InjectedFault, LoopbackBus, Mini45Config, SimClock, VirtualMini45,
};

const LOAD: [f64; 6] = [3.0, -2.0, 12.0, 0.1, -0.05, 0.02];

struct Rig {
    session: Session<LoopbackBus, SimClock>,
    clock: SimClock,
    faults: Arc<Mutex<FaultPlan>>,
    scheduler: Scheduler,
}

fn rig(load: fn(u64) -> [f64; 6], start_us: u64) -> Rig {
    let sensor = VirtualMini45::new(Mini45Config::default(), Box::new(load)).expect("sensor");
    let faults = sensor.faults();
    let clock = SimClock::default();
    clock.advance_to(start_us);
    let bus = LoopbackBus::new(sensor, clock.clone());
    let session = Session::open(bus, clock.clone(), 0x20, 600).expect("session opens");
    Rig {
        session,
        clock,
        faults,
        scheduler: Scheduler::new(),
    }
}

impl Rig {
    /// Advances to the next slot boundary `slots` periods on and ticks.
    fn tick(&mut self, slots: u32) -> Vec<Message> {
        let now = self.clock.clone().now_us();
        let period = u64::from(self.scheduler.period_us());
        self.clock
            .advance_to((now / period + u64::from(slots)) * period);
        let raw = self.clock.clone().now_us() as u32;
        self.scheduler
            .tick(&mut self.session, raw, slots)
            .into_iter()
            .collect()
    }
    fn fault(&self, fault: InjectedFault, every: u32) {
        *self.faults.lock().unwrap() = FaultPlan { fault, every };
    }
}

fn sample(m: &Message) -> Sample {
    match m {
        Message::Sample(s) => *s,
        other => panic!("expected a sample, got {other:?}"),
    }
}

fn gap(m: &Message) -> Gap {
    match m {
        Message::Gap(g) => *g,
        other => panic!("expected a gap, got {other:?}"),
    }
}

#[test]
fn idle_ticks_send_nothing_and_consume_no_sequence_numbers() {
    let mut r = rig(|_| LOAD, 0);
    for _ in 0..10 {
        assert!(r.tick(1).is_empty());
    }
    assert_eq!(r.scheduler.next_seq(), 0);
    assert_eq!(r.scheduler.indicator(), Indicator::Idle);
    assert_eq!(r.session.stats().polls, 0);
}

#[test]
fn streaming_sends_one_sample_per_slot_with_consecutive_numbers_and_slot_times() {
    let mut r = rig(|_| LOAD, 0);
    assert_eq!(r.scheduler.command(Command::Start), Ok(Effect::None));
    let mut last: Option<Sample> = None;
    for k in 0..1000u32 {
        let out = r.tick(1);
        assert_eq!(out.len(), 1);
        let s = sample(&out[0]);
        assert_eq!(s.seq, k);
        assert!(!s.status.is_error());
        if let Some(prev) = last {
            assert_eq!(s.time_us - prev.time_us, 1000);
        }
        last = Some(s);
    }
    assert_eq!(r.scheduler.indicator(), Indicator::Streaming);
    let stats = r.scheduler.stats();
    assert_eq!(
        (stats.slots, stats.samples, stats.gap_slots),
        (1000, 1000, 0)
    );
}

#[test]
fn late_ticks_become_one_overrun_gap_before_the_sample() {
    let mut r = rig(|_| LOAD, 0);
    r.scheduler.command(Command::Start).unwrap();
    r.tick(1);
    let out = r.tick(4);
    assert_eq!(out.len(), 2);
    let g = gap(&out[0]);
    let s = sample(&out[1]);
    assert_eq!((g.first_seq, g.count, g.reason), (1, 3, GapReason::Overrun));
    assert_eq!(g.time_us, s.time_us - 3000);
    assert_eq!(s.seq, 4);
    assert_eq!(sample(&r.tick(1)[0]).seq, 5);
}

#[test]
fn failed_polls_are_gaps_and_a_silent_sensor_shows_a_fault_until_it_answers() {
    let mut r = rig(|_| LOAD, 0);
    r.scheduler.command(Command::Start).unwrap();
    r.fault(InjectedFault::DropSecondFrame, 3);
    let out: Vec<Message> = (0..9).flat_map(|_| r.tick(1)).collect();
    assert_eq!(out.len(), 9, "one message per slot");
    for (k, m) in out.iter().enumerate() {
        match m {
            Message::Gap(g) => {
                assert_eq!(k % 3, 2, "every third answer is cut short");
                assert_eq!((g.first_seq, g.count), (k as u32, 1));
                assert_eq!(g.reason, GapReason::SensorTimeout);
            }
            Message::Sample(s) => assert_eq!(s.seq, k as u32),
            Message::Command(_) => panic!("no commands from the board"),
        }
    }
    r.fault(InjectedFault::Silence, 1);
    for _ in 0..FAULT_AFTER_SLOTS {
        let out = r.tick(1);
        assert_eq!(gap(&out[0]).reason, GapReason::SensorTimeout);
    }
    assert_eq!(r.scheduler.indicator(), Indicator::Fault);
    r.fault(InjectedFault::None, 1);
    r.tick(1);
    assert_eq!(r.scheduler.indicator(), Indicator::Streaming);
}

#[test]
fn status_flags_travel_with_the_sample() {
    let mut r = rig(|_| LOAD, 0);
    r.scheduler.command(Command::Start).unwrap();
    r.fault(InjectedFault::ErrorFlags(Status::SUPPLY_LOW), 1);
    let s = sample(&r.tick(1)[0]);
    assert!(s.status.contains(Status::SUPPLY_LOW));
    assert!(s.status.is_error());
}

fn wrench(s: &Sample) -> [f32; 6] {
    match s.reading {
        Reading::Wrench(w) => w,
        Reading::Gauges(_) => panic!("the board converts"),
    }
}

#[test]
fn bias_averages_the_next_samples_without_interrupting_the_stream() {
    // Unloaded for the first 200 ms, then the load.
    let mut r = rig(|t| if t < 200_000 { [0.0; 6] } else { LOAD }, 0);
    r.scheduler.command(Command::Start).unwrap();
    let before = wrench(&sample(&r.tick(1)[0]));
    assert!(before[2].abs() > 0.1, "gauge offsets show before a bias");
    r.scheduler.command(Command::Bias).unwrap();
    for k in 0..BIAS_SAMPLES {
        assert!(r.scheduler.biasing(), "bias still collecting at {k}");
        assert_eq!(r.tick(1).len(), 1, "the stream goes on");
    }
    assert!(!r.scheduler.biasing());
    assert_eq!(r.scheduler.stats().biases, 1);
    let zero = wrench(&sample(&r.tick(1)[0]));
    assert!(zero.iter().all(|x| x.abs() < 0.05), "{zero:?}");
    while r.clock.clone().now_us() < 200_000 {
        r.tick(1);
    }
    let loaded = wrench(&sample(&r.tick(1)[0]));
    for (got, want) in loaded.iter().zip(LOAD) {
        assert!((f64::from(*got) - want).abs() < 0.05, "{loaded:?}");
    }
}

#[test]
fn bias_while_idle_polls_silently() {
    let mut r = rig(|_| [0.0; 6], 0);
    r.scheduler.command(Command::Bias).unwrap();
    for _ in 0..BIAS_SAMPLES {
        assert!(r.tick(1).is_empty());
    }
    assert_eq!(r.scheduler.next_seq(), 0);
    assert!(r.session.bias().iter().any(|b| *b != 0.0));
    r.scheduler.command(Command::Start).unwrap();
    let w = wrench(&sample(&r.tick(1)[0]));
    assert!(w.iter().all(|x| x.abs() < 0.05), "{w:?}");
}

#[test]
fn rate_changes_are_checked_and_change_the_slot_period() {
    let mut r = rig(|_| LOAD, 0);
    for hz in [0, 1001, u16::MAX] {
        assert_eq!(
            r.scheduler.command(Command::SetRate { hz }),
            Err(CommandError::RateOutOfRange { hz })
        );
    }
    assert_eq!(r.scheduler.rate_hz(), 1000);
    assert_eq!(
        r.scheduler.command(Command::SetRate { hz: 250 }),
        Ok(Effect::SetPeriod { period_us: 4000 })
    );
    r.scheduler.command(Command::Start).unwrap();
    let a = sample(&r.tick(1)[0]);
    let b = sample(&r.tick(1)[0]);
    assert_eq!(b.time_us - a.time_us, 4000);
}

#[test]
fn stop_and_start_continue_the_numbering() {
    let mut r = rig(|_| LOAD, 0);
    r.scheduler.command(Command::Start).unwrap();
    r.tick(1);
    r.tick(1);
    r.scheduler.command(Command::Stop).unwrap();
    assert_eq!(r.scheduler.mode(), Mode::Idle);
    assert!(r.tick(1).is_empty());
    r.scheduler.command(Command::Start).unwrap();
    assert_eq!(sample(&r.tick(1)[0]).seq, 2);
}

#[test]
fn timestamps_stay_monotonic_across_the_32_bit_counter_wrap() {
    let start = u64::from(u32::MAX) - 5_500;
    let mut r = rig(|_| LOAD, start);
    r.scheduler.command(Command::Start).unwrap();
    let times: Vec<u64> = (0..20).map(|_| sample(&r.tick(1)[0]).time_us).collect();
    assert!(times.windows(2).all(|w| w[1] - w[0] == 1000), "{times:?}");
    assert!(*times.last().unwrap() > u64::from(u32::MAX));
}

fn virtual_hdd() -> VirtualHdd {
    let sensor = VirtualMini45::new(Mini45Config::default(), Box::new(|_| LOAD)).expect("sensor");
    VirtualHdd::new(sensor, 0).expect("virtual HDD opens its session")
}

fn decode_all(bytes: &[u8]) -> (Vec<Message>, Vec<LinkError>) {
    let mut reader = FrameReader::new();
    let mut ok = Vec::new();
    let mut bad = Vec::new();
    for &b in bytes {
        match reader.push(b) {
            Some(Ok(m)) => ok.push(m),
            Some(Err(e)) => bad.push(e),
            None => {}
        }
    }
    (ok, bad)
}

#[test]
fn the_virtual_hdd_takes_commands_as_link_frames_and_writes_decodable_frames() {
    let mut hdd = virtual_hdd();
    let mut wire = Vec::new();
    for c in [Command::SetRate { hz: 500 }, Command::Start] {
        let mut f = [0u8; 64];
        let n = shared::link::encode(&Message::Command(c), &mut f).unwrap();
        wire.extend_from_slice(&f[..n]);
    }
    wire.extend_from_slice(&[0x13, 0x37, 0x00]); // garbage: rejected, counted
    hdd.feed_commands(&wire);
    assert_eq!(hdd.rejected_commands(), 1);
    assert!(hdd.active());
    let mut out = Vec::new();
    for _ in 0..100 {
        hdd.step(&mut out).unwrap();
    }
    let (messages, errors) = decode_all(&out);
    assert!(errors.is_empty());
    assert_eq!(messages.len(), 100);
    let first = sample(&messages[0]);
    let last = sample(&messages[99]);
    assert_eq!((first.seq, last.seq), (0, 99));
    assert_eq!(last.time_us - first.time_us, 99 * 2000);
    let frame_len = out.len() / 100;
    assert!(frame_len <= shared::link::MAX_FRAME);
}

#[test]
fn injected_corruption_damages_exactly_the_chosen_frames() {
    let mut hdd = virtual_hdd();
    hdd.command(Command::Start).unwrap();
    hdd.corrupt_every(7);
    let mut out = Vec::new();
    for _ in 0..700 {
        hdd.step(&mut out).unwrap();
    }
    let (messages, errors) = decode_all(&out);
    assert_eq!(hdd.frames(), (700, 100));
    assert_eq!(errors.len(), 100);
    assert_eq!(messages.len(), 600);
}
