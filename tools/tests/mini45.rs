//! The shared driver against the virtual Mini45, in-process (the same pair runs over
//! vcan in the integration tests): 10,000 samples at 1 kHz within one count of
//! quantisation and none lost, and every injected fault reported as its own error.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking
use shared::ati::codec::FirmwareVersion;
use shared::ati::session::{Clock, SessionError};
use shared::ati::{Opcode, Session, Status};
use tools::devices::virtual_mini45::{
    FaultPlan, InjectedFault, LoopbackBus, Mini45Config, NoBusError, SimClock, VirtualMini45,
    test_load,
};

fn signal(t_us: u64) -> [f64; 6] {
    test_load(t_us as f64 * 1e-6)
}

fn session(
    config: Mini45Config,
    source: fn(u64) -> [f64; 6],
) -> (
    Session<LoopbackBus, SimClock>,
    std::sync::Arc<std::sync::Mutex<FaultPlan>>,
) {
    let sensor = VirtualMini45::new(config, Box::new(source)).expect("invertible calibration");
    let faults = sensor.faults();
    let clock = SimClock::default();
    let bus = LoopbackBus::new(sensor, clock.clone());
    (
        Session::open(bus, clock, 0x20, 800).expect("session opens"),
        faults,
    )
}

#[test]
fn ten_thousand_samples_at_1khz_match_the_source_within_one_count() {
    let config = Mini45Config::default();
    // Bias at zero load first: the virtual gauges have zero offsets, like a real sensor.
    let (mut s, _) = session(config.clone(), |_| [0.0; 6]);
    let bias = s.take_bias(16).unwrap();
    let (mut s, _) = session(config.clone(), signal);
    s.set_bias(bias);
    assert_eq!(s.info().calibration, config.calibration);
    let mut worst = [0.0f64; 6];
    for k in 0..10_000u64 {
        let t = s.clock().now_us();
        let next_tick = (k + 1) * 1000;
        let w = s
            .read_wrench()
            .expect("no fault injected: no sample lost")
            .to_array();
        let truth = signal(t);
        for i in 0..6 {
            let e = (f64::from(w[i]) - truth[i]).abs();
            worst[i] = worst[i].max(e / config.quantisation(i));
            assert!(
                e <= config.quantisation(i) + 1e-6 * truth[i].abs(),
                "sample {k} channel {i}: {} vs {}",
                w[i],
                truth[i]
            );
        }
        let now = s.clock().now_us();
        assert!(now < next_tick, "a poll fits in its 1 ms slot ({now} µs)");
        s.clock().advance_to(next_tick);
    }
    assert_eq!(s.stats().samples, 10_000);
    assert_eq!(s.stats().failed_polls, 0);
    eprintln!("worst error in units of one count of quantisation: {worst:?}");
}

#[test]
fn every_injected_fault_is_its_own_typed_error() {
    type E = SessionError<NoBusError>;
    let cases = [
        (
            InjectedFault::Silence,
            E::Timeout {
                awaiting: Opcode::Gauges,
            },
        ),
        (InjectedFault::DropSecondFrame, E::MissingSecondFrame),
        (
            InjectedFault::DelaySecondFrame(5_000),
            E::MissingSecondFrame,
        ),
        (
            InjectedFault::CorruptLength,
            E::WrongLength { opcode: 0, len: 7 },
        ),
        (InjectedFault::SwapFrames, E::OutOfOrder),
    ];
    for (fault, expected) in cases {
        let (mut s, faults) = session(Mini45Config::default(), signal);
        assert!(s.poll().is_ok());
        *faults.lock().unwrap() = FaultPlan { fault, every: 1 };
        assert_eq!(s.poll(), Err(expected), "{fault:?}");
        // Back to normal: the next poll is clean, whatever the fault left on the bus.
        *faults.lock().unwrap() = FaultPlan::NONE;
        for _ in 0..1000 {
            s.clock().idle(); // let a delayed frame arrive, to be drained as stale
        }
        assert!(s.poll().is_ok(), "{fault:?}: recovers");
    }
    let (mut s, faults) = session(Mini45Config::default(), signal);
    *faults.lock().unwrap() = FaultPlan {
        fault: InjectedFault::ErrorFlags(Status::SUPPLY_LOW),
        every: 1,
    };
    match s.poll() {
        Err(SessionError::Status(sample)) => assert!(sample.status.contains(Status::SUPPLY_LOW)),
        other => panic!("{other:?}"),
    }
}

#[test]
fn faults_every_nth_sample_are_counted_exactly() {
    let (mut s, faults) = session(Mini45Config::default(), signal);
    *faults.lock().unwrap() = FaultPlan {
        fault: InjectedFault::DropSecondFrame,
        every: 10,
    };
    let mut missing = 0;
    for _ in 0..1000 {
        if let Err(e) = s.poll() {
            assert_eq!(e, SessionError::MissingSecondFrame);
            missing += 1;
        }
    }
    assert_eq!(missing, 100);
    assert_eq!(s.stats().failed_polls, 100);
}

#[test]
fn saturation_is_flagged_and_never_passed_off_as_data() {
    let (mut s, _) = session(Mini45Config::default(), |_| {
        [500.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    });
    match s.poll() {
        Err(SessionError::Status(sample)) => {
            assert!(sample.status.contains(Status::ADC_HIGH) && sample.status.is_error())
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn firmware_3_7_reports_no_counts_and_the_driver_assumes_the_default() {
    let config = Mini45Config {
        firmware: FirmwareVersion {
            major: 3,
            minor: 7,
            build: 0,
        },
        ..Mini45Config::default()
    };
    let (s, _) = session(config, signal);
    assert!(s.info().counts_assumed);
    assert_eq!(s.info().counts_per_force, 1_000_000);
}

/// Gauge noise of σ counts reaches each channel as `σ·√(Σ_j M_ij²)/counts` (the
/// calibration is linear): the measured spread of 20,000 samples at a constant load
/// matches that closed form on every channel, and the shipped cells' σ gives a measured
/// Mini45's 57 mN on Fz.
#[test]
fn gauge_noise_reaches_each_channel_through_the_calibration() {
    let sigma = tools::devices::virtual_mini45::MEASURED_GAUGE_NOISE_COUNTS;
    let config = Mini45Config {
        noise_counts: sigma,
        seed: 11,
        ..Mini45Config::default()
    };
    let (mut s, _) = session(config.clone(), |_| [3.0, -2.0, 10.0, 0.1, 0.05, -0.02]);
    let n = 20_000u64;
    let (mut sum, mut square) = ([0.0f64; 6], [0.0f64; 6]);
    for k in 0..n {
        let w = s.read_wrench().expect("no fault injected").to_array();
        for i in 0..6 {
            sum[i] += f64::from(w[i]);
            square[i] += f64::from(w[i]).powi(2);
        }
        s.clock().advance_to((k + 1) * 1000);
    }
    for i in 0..6 {
        let mean = sum[i] / n as f64;
        let measured = (square[i] / n as f64 - mean * mean).sqrt();
        let per_unit = if i < 3 {
            config.counts_per_force
        } else {
            config.counts_per_torque
        };
        let row: f64 = config.calibration[i]
            .iter()
            .map(|m| f64::from(*m).powi(2))
            .sum();
        // Rounding each gauge to a count adds a uniform error of variance 1/12.
        let expected = (sigma * sigma + 1.0 / 12.0).sqrt() * row.sqrt() / f64::from(per_unit);
        // 20,000 samples: the spread of a standard deviation estimate is σ/√(2n) ≈ 0.5 %.
        assert!(
            (measured / expected - 1.0).abs() < 0.03,
            "channel {i}: σ {measured} vs {expected}"
        );
        if i == 2 {
            assert!((measured - 0.057).abs() < 0.003, "Fz σ {measured} N");
        }
    }
}
