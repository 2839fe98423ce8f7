//! `pegctl identify` against the virtual cell with hidden, randomised servo latency,
//! servo bandwidth and contact stiffness (issue 17, item 7): the delay the check needs
//! and the axial stiffness are recovered within 10 %; written into the cell file, they
//! load back; a start pose the robot is not at is refused before anything moves.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking

use host::controller::config::RunConfig;
use host::identify::{self, IdentifyError};
use integration::run_cell::{self, APPROACH_MM, VirtualCell};
use nalgebra::{Isometry3, Translation3};
use rand::{Rng, SeedableRng};
use tools::cell::physics::sim::{CellConfig, JointParams, ServoParams};
use tools::cell::wiring::PhysicsHook;
use tools::devices::virtual_fanuc::{Cycle, Phase};
use tools::devices::virtual_mini45::MEASURED_GAUGE_NOISE_COUNTS;

/// The axial stiffness the loop closes against, measured on the physics itself (not
/// through the robot): the flange held still at two depths over the press point, the
/// settled sensor force's difference over the depths'.
fn true_axial_stiffness(physics: CellConfig, home: &Isometry3<f64>, peg_length: f64) -> f64 {
    let layout = run_cell::layout(home, peg_length);
    let still = CellConfig {
        servo: ServoParams {
            latency: 0.0,
            ..physics.servo
        },
        ..physics
    };
    let force_at = |depth_mm: f64| {
        let mut hook = PhysicsHook::new(still, layout, home, 0.008);
        let flange = Translation3::new(30e-3, 0.0, -(APPROACH_MM + depth_mm) * 1e-3) * home;
        for seq in 0..150 {
            hook.on_cycle(&Cycle {
                seq,
                time: f64::from(seq) * 0.008,
                executed: None,
                joints: [0.0; 6],
                flange,
                phase: Phase::Streaming,
            });
        }
        let cell = hook.cell();
        cell.lock().unwrap().sensor_wrench()[2]
    };
    // Two depths 8 µm apart inside the press's force range (the sensor's z is the peg's
    // axis; the difference takes the peg's weight out).
    let (f1, f2) = (force_at(0.006), force_at(0.014));
    assert!((f2 - f1).abs() > 1.0, "in contact at both: {f1} N, {f2} N");
    (f2 - f1).abs() / 8e-6
}

fn config_for(cell: &VirtualCell, dir: &std::path::Path) -> RunConfig {
    let text = run_cell::config_text(cell) + run_cell::IDENTIFY;
    let path = dir.join("cell.toml");
    std::fs::write(&path, text).expect("written");
    RunConfig::load(&path).expect("the config is valid")
}

#[test]
fn identify_recovers_a_hidden_delay_and_stiffness_within_ten_percent() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(0x1de);
    for draw in 0..3 {
        let base = CellConfig::default();
        let physics = CellConfig {
            joint: JointParams::stiff_chain(&base.geometry),
            servo: ServoParams {
                latency: rng.random_range(0.004..0.040),
                bandwidth_hz: rng.random_range(12.0..40.0),
            },
            contact: tools::cell::physics::sim::ContactParams {
                stiffness: 10f64.powf(rng.random_range(5.7..6.7)),
                ..base.contact
            },
            gauge_noise_counts: MEASURED_GAUGE_NOISE_COUNTS,
            ..base
        };
        let mut cell = run_cell::virtual_cell_with(physics);
        let dir =
            std::env::temp_dir().join(format!("pegctl-identify-{}-{draw}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let config = config_for(&cell, &dir);
        let measured = identify::run(&config, &mut cell.sensor).expect("identified");
        print!("draw {draw}: {physics:?}\n{}", measured.summary());

        // This cell's delay in the check's terms, from the virtual FANUC's timeline:
        // the setpoint sent after status n is executed at tick n + depth, whose hook
        // sets the servo's target at the start of that tick's interval, (n + depth − 1)T,
        // after the latency L, as a step: the check's linear ramp reaches it T/2 later.
        // The check holds the command of cycle n from nT + τ_d to (n + 1)T + τ_d, so
        // τ_d = (depth − 1.5)T + L. (`tools::experiment::demo::models::cell_loop` takes depth·T + L, 1.5
        // cycles more: pessimistic.)
        let cycle = config.robot.cycle_ms * 1e-3;
        let depth = config.robot.start_depth as f64;
        let delay = (depth - 1.5) * cycle + physics.servo.latency;
        let got = measured.transport_delay();
        assert!(
            (got - delay).abs() <= 0.1 * delay,
            "draw {draw}: transport delay {:.1} ms vs the cell's {:.1} ms",
            got * 1e3,
            delay * 1e3
        );
        // The split between delay and bandwidth is the loosest part of the fit; the
        // total lag at low frequency, τ + 2/ω, is what it pins.
        let omega = |hz: f64| std::f64::consts::TAU * hz;
        let lag = delay + 2.0 / omega(physics.servo.bandwidth_hz);
        let fitted = got + 2.0 / omega(measured.delay.bandwidth_hz);
        assert!(
            (fitted / lag - 1.0).abs() < 0.05,
            "draw {draw}: lag {:.1} ms vs {:.1} ms",
            fitted * 1e3,
            lag * 1e3
        );
        assert!(
            (measured.delay.bandwidth_hz / physics.servo.bandwidth_hz - 1.0).abs() < 0.2,
            "draw {draw}: bandwidth {:.1} vs {:.1} Hz",
            measured.delay.bandwidth_hz,
            physics.servo.bandwidth_hz
        );
        let k = true_axial_stiffness(physics, &cell.home, physics.geometry.peg_length);
        let s = measured.stiffness.stiffness;
        println!("the physics' axial stiffness: {k:.4e} N/m");
        assert!(
            (s / k - 1.0).abs() <= 0.1,
            "draw {draw}: stiffness {s:.4e} vs the physics' {k:.4e} N/m"
        );

        // Written into the file, the values load back as the check's.
        let path = dir.join("cell.toml");
        identify::write::write_identified(&path, &config, &measured).expect("written");
        let again = RunConfig::load(&path).expect("the updated file loads");
        let d = again.delay().unwrap();
        assert!((d.transport_delay_ms - got * 1e3).abs() < 0.01 * got * 1e3 + 0.01);
        assert_eq!(
            d.servo_bandwidth_hz
                .map(|b| (b - measured.delay.bandwidth_hz).abs() < 0.05),
            Some(true)
        );
        let [lo, hi] = d.axial_stiffness_n_per_m;
        assert!((lo / measured.stiffness.range[0] - 1.0).abs() < 1e-3);
        assert!((hi / measured.stiffness.range[1] - 1.0).abs() < 1e-3);
        // Everything else is as it was.
        assert_eq!(
            again.delay().unwrap().lateral_stiffness_n_per_m,
            [2000.0, 2000.0]
        );
        assert_eq!(again.task, config.task);
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("# on the top face, beside the hole and its chamfer"));
        assert!(text.contains("pegctl identify"));
    }
}

#[test]
fn identify_refuses_a_start_pose_the_robot_is_not_at_and_a_file_without_identify() {
    let mut cell = run_cell::virtual_cell();
    let dir = std::env::temp_dir().join(format!("pegctl-identify-start-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let plain = config_for(&cell, &dir);
    let moved = run_cell::with_start_pose(&dir, &cell, 10.0);
    let path = dir.join("cell.toml");
    let text = std::fs::read_to_string(&path).unwrap() + run_cell::IDENTIFY;
    std::fs::write(&path, text).unwrap();
    let moved = RunConfig {
        identify: RunConfig::load(&path).unwrap().identify,
        ..moved
    };
    match identify::run(&moved, &mut cell.sensor) {
        Err(IdentifyError::StartPose(e)) => assert!(e.offset_mm > 9.0, "{e}"),
        other => panic!("expected the start-pose refusal, got {other:?}"),
    }
    let none = RunConfig {
        identify: None,
        ..plain
    };
    assert!(matches!(
        identify::run(&none, &mut cell.sensor),
        Err(IdentifyError::NoSettings)
    ));
}
