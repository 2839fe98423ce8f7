//! The insertion controller in the virtual cell, over real loopback UDP (Stream Motion,
//! lock-step) and the CAN driver on an in-process bus: a whole insertion, and each
//! supervisor condition injected, which must stop the robot at the cycle it appears
//! with the right reason and no command after it.

use host::controller::{Outcome, SensorFault, StopReason};
use host::stream_motion::RobotFault;
use nalgebra::SMatrix;
use shared::ati::SessionError;
use shared::gmr::{CellGmr, JointGaussian};
use tools::cell::misalignment::Misalignment;
use tools::cell::physics::sim::{CellConfig, JointParams};
use tools::cell::robot::RobotProfile;
use tools::experiment::trials::{self, CellTrial, Injection, SampleFilter};

/// Stream Motion at 8 ms, the profile these trials were written for.
const J519_8MS: RobotProfile = RobotProfile::J519 {
    cycle: std::time::Duration::from_millis(8),
};

/// A constant admittance: 2 mm/s per N laterally, 0.5 °/s per N·m in tilt.
fn damper() -> CellGmr {
    let mut a = SMatrix::<f64, 4, 6>::zeros();
    a[(0, 0)] = 2e-3;
    a[(1, 1)] = 2e-3;
    a[(2, 3)] = 0.5f64.to_radians();
    a[(3, 4)] = 0.5f64.to_radians();
    CellGmr::compile(&[JointGaussian::constant_admittance(&a)]).expect("a valid damper")
}

fn cell() -> CellConfig {
    CellConfig {
        joint: JointParams::soft(),
        ..CellConfig::default()
    }
}

const ALIGNED: Misalignment = Misalignment {
    offset: [0.0, 0.0],
    tilt: [0.0, 0.0],
};

fn trial(injection: Injection) -> CellTrial {
    trials::run(
        &damper(),
        cell(),
        J519_8MS,
        &ALIGNED,
        |_| {},
        None,
        injection,
    )
    .expect("the cell starts")
}

fn sensor_fault(
    at: u64,
    f: impl FnMut(&mut Result<host::controller::SensorSample, SensorFault>) + 'static,
) -> Injection {
    let mut f = f;
    let filter: SampleFilter = Box::new(move |k, mut s| {
        if k >= at {
            f(&mut s);
        }
        s
    });
    Injection {
        sensor: Some(filter),
        ..Injection::default()
    }
}

#[test]
fn an_aligned_insertion_reaches_the_depth_and_is_logged() {
    let dir = std::env::temp_dir().join(format!("insertion-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let log = dir.join("trial.log");
    let _ = std::fs::remove_file(&log);
    let t = trials::run(
        &damper(),
        cell(),
        J519_8MS,
        &ALIGNED,
        |_| {},
        Some(&log),
        Injection::default(),
    )
    .expect("the cell starts");
    assert_eq!(t.report.outcome, Outcome::Success, "{:?}", t.report.outcome);
    assert!(t.report.depth >= 20e-3);
    // The robot is stiff and lags the command by its latency: the true depth is within
    // the last cycles' travel of the commanded one, and the peg is really in the bore.
    assert!(
        t.true_depth > 19e-3 && t.true_depth < 20.5e-3,
        "true depth {}",
        t.true_depth
    );
    // Feed-limited: 22 mm at 10 mm/s is 2.2 s; the ramp and the settling add a little.
    assert!(
        t.report.duration > 2.2 && t.report.duration < 2.6,
        "{}",
        t.report.duration
    );
    // Every motion command and the final hold reached the robot.
    assert_eq!(t.robot_commands, t.report.cycles + 1);
    assert!(t.report.log_error.is_none(), "{:?}", t.report.log_error);
    let read = host::record::read_log(&log).expect("the trial log reads back");
    assert!(read.report.is_clean(), "{}", read.report.summary());
    let samples = read
        .records
        .iter()
        .filter(|r| matches!(r, host::record::Record::Sample { .. }))
        .count();
    assert_eq!(samples as u64, t.report.trace.len() as u64);
    assert!(matches!(
        read.records.last(),
        Some(host::record::Record::End { summary, .. }) if summary.starts_with("success")
    ));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Asserts the trial stopped at cycle `at` for `reason` and the robot got nothing after.
fn stopped_at(t: &CellTrial, at: u64, reason: impl Fn(&StopReason) -> bool) {
    match &t.report.outcome {
        Outcome::Abort(r) if reason(r) => {}
        other => panic!("expected the injected stop, got {other:?}"),
    }
    assert_eq!(
        t.report.cycles, at,
        "stopped at the cycle the fault appeared"
    );
    assert_eq!(t.robot_commands, at, "no command after the stop");
}

#[test]
fn sensor_silence_stops_the_robot_at_once() {
    let t = trial(sensor_fault(30, |s| *s = Err(SensorFault::Silent)));
    stopped_at(&t, 30, |r| *r == StopReason::SensorSilent);
}

#[test]
fn a_failed_poll_a_late_sample_and_a_status_error_each_stop_it() {
    let t = trial(sensor_fault(25, |s| {
        *s = Err(SensorFault::Poll(SessionError::MissingSecondFrame))
    }));
    stopped_at(&t, 25, |r| matches!(r, StopReason::SensorPoll(_)));
    let t = trial(sensor_fault(25, |s| {
        if let Ok(x) = s {
            x.age_us = 9_000;
        }
    }));
    stopped_at(&t, 25, |r| *r == StopReason::SensorLate { age_us: 9_000 });
    let t = trial(sensor_fault(25, |s| {
        if let Ok(x) = s {
            x.status = 0x8040; // any error + bad active calibration
        }
    }));
    stopped_at(&t, 25, |r| {
        *r == StopReason::SensorStatus { status: 0x8040 }
    });
}

#[test]
fn a_nan_a_force_spike_and_a_torque_spike_each_stop_it() {
    let t = trial(sensor_fault(40, |s| {
        if let Ok(x) = s {
            x.wrench.force.y = f32::NAN;
        }
    }));
    stopped_at(&t, 40, |r| *r == StopReason::NonFiniteWrench);
    let t = trial(sensor_fault(40, |s| {
        if let Ok(x) = s {
            x.wrench.force.z = 80.0;
        }
    }));
    stopped_at(&t, 40, |r| matches!(r, StopReason::Force { .. }));
    let t = trial(sensor_fault(40, |s| {
        if let Ok(x) = s {
            x.wrench.torque.x = 4.0;
        }
    }));
    stopped_at(&t, 40, |r| matches!(r, StopReason::Torque { .. }));
}

#[test]
fn a_setpoint_outside_the_workspace_is_never_sent() {
    // A box that ends 5 mm below the start: the feed reaches it after the ramp.
    let floor = std::cell::Cell::new(f64::NAN);
    let t = trials::run(
        &damper(),
        cell(),
        J519_8MS,
        &ALIGNED,
        |s| {
            s.supervisor.workspace_min[2] = s.supervisor.workspace_max[2] - 0.1 - 5e-3;
            floor.set(s.supervisor.workspace_min[2]);
        },
        None,
        Injection::default(),
    )
    .expect("the cell starts");
    let Outcome::Abort(StopReason::Workspace { position }) = t.report.outcome else {
        panic!("expected a workspace stop, got {:?}", t.report.outcome);
    };
    assert_eq!(
        t.robot_commands, t.report.cycles,
        "the offending setpoint was not sent"
    );
    // The stop names the setpoint that left the box: just under its floor (one 8 ms
    // cycle of a 10 mm/s feed is 80 µm). Catches a stop that reports the wrong
    // position (the box's corner, the last good setpoint, zeros).
    let floor = floor.get();
    assert!(
        position[2] < floor && position[2] > floor - 0.2e-3,
        "{position:?} against the floor {floor}"
    );
}

#[test]
fn a_lost_link_ends_the_trial_as_a_robot_fault() {
    let t = trial(Injection {
        link_lost_at: Some(20),
        ..Injection::default()
    });
    match &t.report.outcome {
        Outcome::Abort(StopReason::Robot(RobotFault::Late { .. })) => {}
        other => panic!("expected a late status, got {other:?}"),
    }
    assert_eq!(t.robot_commands, 20);
}

#[test]
fn a_trial_is_reproducible_bit_for_bit() {
    let start = Misalignment {
        offset: [0.4e-3, -0.3e-3],
        tilt: [0.5f64.to_radians(), -0.3f64.to_radians()],
    };
    let run = || {
        trials::run(
            &damper(),
            cell(),
            J519_8MS,
            &start,
            |_| {},
            None,
            Injection::default(),
        )
        .expect("the cell starts")
    };
    let (a, b) = (run(), run());
    assert!(a.report.trace.len() > 100);
    assert_eq!(a.report.outcome, b.report.outcome);
    assert_eq!(a.report.trace, b.report.trace, "every cycle identical");
    assert_eq!(a.true_depth.to_bits(), b.true_depth.to_bits());
}
