//! The two robot profiles of the virtual cell (issue 15): the `paper` arm (a dynamic arm
//! end under a torque-level Cartesian velocity PI) against the closed forms of its loop,
//! and both profiles running trials end to end.

use std::time::Duration;

use host::controller::Outcome;
use nalgebra::{Isometry3, Vector3};
use tools::cell::misalignment::Misalignment;
use tools::cell::physics::arm::VelocityPi;
use tools::cell::physics::sim::{ArmStructure, Cell, CellConfig, Drive, JointParams};
use tools::cell::robot::{ProfileError, RobotProfile};
use tools::experiment::demo::models::feed_only;
use tools::experiment::trials::{self, CellError, CellTrial};

const ALIGNED: Misalignment = Misalignment {
    offset: [0.0, 0.0],
    tilt: [0.0, 0.0],
};

/// One feed-only trial from an aligned start.
fn aligned_trial(physics: CellConfig, profile: RobotProfile) -> Result<CellTrial, CellError> {
    let Ok(gmr) = feed_only() else {
        unreachable!("the feed-only model compiles")
    };
    trials::run(
        &gmr,
        physics,
        profile,
        &ALIGNED,
        |_| {},
        None,
        Default::default(),
    )
}

/// Off the axis by half the chamfer, square: the peg meets the hole's chamfer and must
/// be steered in by it.
const ON_THE_CHAMFER: Misalignment = Misalignment {
    offset: [0.5e-3, 0.0],
    tilt: [0.0, 0.0],
};

/// A trial from [`ON_THE_CHAMFER`] with a constant damper (0.3 mm/s/N, 0.5 °/s/N·m)
/// under both profiles' delay-check caps (paper 2.4, j519 0.35 mm/s/N): a controller
/// any working cell must run in.
fn chamfer_trial(profile: RobotProfile) -> CellTrial {
    let Ok(gmr) = tools::experiment::calibration::damper(0.3e-3, 0.5f64.to_radians()) else {
        unreachable!("a diagonal damper compiles")
    };
    let t = trials::run(
        &gmr,
        profile.physics(),
        profile,
        &ON_THE_CHAMFER,
        |_| {},
        None,
        Default::default(),
    );
    let Ok(t) = t else {
        panic!("the cell starts: {:?}", t.err())
    };
    t
}

/// The paper profile's arm with other gains and PI period (the mass and inertia its own).
fn arm(kp: f64, ki: f64, period: f64) -> VelocityPi {
    let VelocityPi { mass, inertia, .. } = match RobotProfile::paper() {
        RobotProfile::Paper(a) => a,
        RobotProfile::J519 { .. } => unreachable!("paper() is the paper profile"),
    };
    VelocityPi {
        mass,
        inertia,
        kp: (kp, 1.0),
        ki: (ki, 1.0),
        period,
    }
}

/// The paper profile's chain and `drive` on a rigid arm structure (the motor side's PI
/// alone, whose closed forms these tests check), no gravity (the arm compensates the
/// payload's anyway; without it the peg does not settle first).
fn cell_with(drive: VelocityPi, mount: Isometry3<f64>) -> Cell {
    let base = RobotProfile::paper().physics();
    let config = CellConfig {
        drive: Drive::VelocityPi(drive),
        structure: ArmStructure::RIGID,
        gravity: 0.0,
        ..base
    };
    Cell::new(config, mount)
}

/// The step response of `m ẍ = K_P (v − ẋ) − K_I (x − v t)` from rest at 0: the velocity
/// at `t`. With `e = x − v t`: `m ë + K_P ė + K_I e = 0`, `e(0) = 0`, `ė(0) = −v`.
fn step_velocity(m: f64, kp: f64, ki: f64, v: f64, t: f64) -> f64 {
    let (a, b) = (kp / (2.0 * m), ki / m); // ë + 2a ė + b e = 0
    let d = a * a - b;
    let e_dot = if d > 0.0 {
        let r = d.sqrt();
        let (s1, s2) = (-a + r, -a - r);
        // e = −v (e^{s1 t} − e^{s2 t}) / (s1 − s2)
        -v * (s1 * (s1 * t).exp() - s2 * (s2 * t).exp()) / (s1 - s2)
    } else {
        let w = (-d).sqrt();
        // e = −v e^{−a t} sin(w t) / w
        -v * (-a * t).exp() * ((w * t).cos() - a / w * (w * t).sin())
    };
    v + e_dot
}

/// Runs a velocity step of `v` along x from rest, far from the hole, and returns the
/// largest deviation of the arm's velocity from the closed form over 0.2 s, relative
/// to `v`.
fn step_error(drive: VelocityPi, v: f64) -> f64 {
    let mount = Isometry3::translation(0.0, 0.0, 0.1);
    let mut cell = cell_with(drive, mount);
    assert!(cell.command_twist(mount, Vector3::new(v, 0.0, 0.0), Vector3::zeros()));
    // The stiff chain carries the peg with the arm: the PI moves M + m.
    let m = drive.mass + cell.config().peg_mass;
    let dt = 1e-3;
    let mut worst = 0.0f64;
    for k in 1..=200 {
        cell.advance(dt);
        let t = k as f64 * dt;
        let measured = cell.mount_velocity().0.x;
        let expected = step_velocity(m, drive.kp.0, drive.ki.0, v, t);
        worst = worst.max((measured - expected).abs() / v);
    }
    worst
}

#[test]
fn the_paper_arm_in_free_space_follows_the_closed_form_step_response() {
    let v = 0.01;
    // The profile's gains: K_P = 1000 N·s/m, K_I = 1 N/m on 10.1 kg: overdamped,
    // τ = M/K_P ≈ 10 ms to the reference velocity.
    let RobotProfile::Paper(paper) = RobotProfile::paper() else {
        unreachable!()
    };
    let (kp, ki) = (paper.kp.0, paper.ki.0);
    // Sampled as fast as the physics (nearly continuous): the closed form to 0.5 %.
    let fine = step_error(arm(kp, ki, 5e-5), v);
    assert!(fine < 5e-3, "continuous PI, profile gains: {fine}");
    // At the profile's 1 kHz the zero-order hold lags by about half a period of
    // T/τ ≈ 0.1: within 6 % of the step.
    let sampled = step_error(paper, v);
    assert!(sampled < 0.06, "1 kHz PI, profile gains: {sampled}");
    assert!(sampled > fine, "the hold must cost something");
    // An underdamped pair (ζ ≈ 0.16) exercises the oscillatory closed form.
    let ringing = step_error(arm(200.0, 4e4, 5e-5), v);
    assert!(ringing < 5e-3, "continuous PI, ζ ≈ 0.16: {ringing}");
}

#[test]
fn the_paper_arm_tracks_an_angular_velocity_reference() {
    let mount = Isometry3::translation(0.0, 0.0, 0.1);
    let RobotProfile::Paper(paper) = RobotProfile::paper() else {
        unreachable!()
    };
    let mut cell = cell_with(paper, mount);
    let w = Vector3::new(0.0, 0.05, 0.0);
    cell.command_twist(mount, Vector3::zeros(), w);
    cell.advance(0.5);
    let measured = cell.mount_velocity().1;
    // The same closed form about y, on J plus the peg's inertia about the arm end
    // (small): K_P = 1 N·m·s/rad, K_I = 1 N·m/rad on 0.05 kg·m² is overdamped with a
    // slow root near −1/s, so the integral term still pushes 3.5 % over at 0.5 s.
    let g = cell.config().geometry;
    let (m, r, l) = (cell.config().peg_mass, g.peg_diameter / 2.0, g.peg_length);
    let end = m * (3.0 * r * r + l * l) / 12.0 + m * (l / 2.0).powi(2);
    let expected = step_velocity(paper.inertia + end, paper.kp.1, paper.ki.1, w.y, 0.5);
    assert!(expected > 1.03 * w.y, "{expected}");
    assert!(
        (measured.y - expected).abs() < 0.01 * w.y && measured.x.abs() + measured.z.abs() < 1e-6,
        "{measured:?} against {expected}"
    );
}

/// The mean axial sensor force over `duration` s.
fn mean_axial(cell: &mut Cell, duration: f64) -> f64 {
    let n = (duration / 1e-3) as usize;
    let mut sum = 0.0;
    for _ in 0..n {
        cell.advance(1e-3);
        sum += cell.sensor_wrench()[2];
    }
    sum / n as f64
}

#[test]
fn against_a_stiff_wall_the_paper_arm_settles_at_the_force_the_pi_predicts() {
    // The peg 20 mm beside the hole, its tip 1 mm above the top face: a flat wall (the
    // contact is the physics' own, stiff: ~5e6 N/m per contact point).
    let (l, h) = (0.06, 1e-3);
    let mount = Isometry3::translation(0.02, 0.0, l + h);

    // A reference that goes 1 mm past the wall and stops: the PI's spring K_I holds it
    // there, F = K_I (x − x_c) → K_I · 1 mm (less the chain's and contact's share).
    let ki = 1e4;
    let mut cell = cell_with(arm(300.0, ki, 1e-3), mount);
    let (v, travel) = (-5e-3, h + 1e-3);
    cell.command_twist(mount, Vector3::new(0.0, 0.0, v), Vector3::zeros());
    cell.advance(travel / -v);
    let reference = cell.arm_reference().expect("a PI arm");
    cell.command_twist(reference, Vector3::zeros(), Vector3::zeros());
    cell.advance(1.0);
    let force = mean_axial(&mut cell, 0.1);
    let predicted = ki * 1e-3;
    assert!(
        (force.abs() - predicted).abs() < 0.01 * predicted,
        "{force} N against K_I·Δ = {predicted} N"
    );
    // What the PI says of the state it settled in, exactly: K_I (x − x_c).
    let x = cell.mount_pose().translation.z;
    let gap = x - cell.arm_reference().expect("a PI arm").translation.z;
    assert!((force.abs() - ki * gap).abs() < 1e-3 * predicted);

    // The profile's own gains pushing at a constant velocity: stalled at the wall, the
    // arm's force is the velocity error through K_P plus the integral term,
    // F = K_P |v_c| + K_I (x − x_c), about 2 N at 2 mm/s.
    let RobotProfile::Paper(paper) = RobotProfile::paper() else {
        unreachable!()
    };
    let mut cell = cell_with(paper, mount);
    let v = -2e-3;
    cell.command_twist(mount, Vector3::new(0.0, 0.0, v), Vector3::zeros());
    cell.advance(1.0);
    let force = mean_axial(&mut cell, 0.1);
    let x = cell.mount_pose().translation.z;
    let gap = x - cell.arm_reference().expect("a PI arm").translation.z;
    let predicted = paper.kp.0 * -v + paper.ki.0 * gap;
    assert!(
        (force.abs() - predicted).abs() < 0.01 * predicted,
        "{force} N against K_P|v| + K_I(x − x_c) = {predicted} N"
    );
}

#[test]
fn the_profiles_chains_are_the_sourced_series_stiffnesses() {
    let g = CellConfig::default().geometry;
    let paper = JointParams::sensor_and_peg(&g);
    let j519 = JointParams::stiff_chain(&g);
    // docs/cell-parameters.md §2: sensor + peg 1.54e7 lateral; with the arm 9.4e5
    // lateral, 1.95e6 axial; Mini45 tilt 2.5e4.
    assert!(
        (paper.lateral / 1.54e7 - 1.0).abs() < 0.01,
        "{}",
        paper.lateral
    );
    assert!((paper.axial / 8.4e7 - 1.0).abs() < 0.01, "{}", paper.axial);
    assert!(
        (j519.lateral / 9.4e5 - 1.0).abs() < 0.01,
        "{}",
        j519.lateral
    );
    assert!((j519.axial / 1.95e6 - 1.0).abs() < 0.01, "{}", j519.axial);
    assert_eq!(j519.tilt, 2.5e4);
    // Neither is the compliant mount.
    for p in [
        RobotProfile::paper(),
        RobotProfile::j519(Duration::from_millis(8)),
    ] {
        assert!(p.physics().joint.lateral > 1e5, "{}", p.name());
    }
}

#[test]
fn j519_at_4_ms_runs_a_trial_end_to_end() {
    let profile = RobotProfile::j519(Duration::from_millis(4));
    let fanuc = profile.fanuc().expect("a Stream Motion profile");
    assert_eq!(fanuc.cycle, Duration::from_millis(4));
    assert_eq!(fanuc.start_depth, 1);
    // On the compliant mount an aligned start goes in.
    let soft = CellConfig {
        joint: JointParams::soft(),
        ..CellConfig::default()
    };
    let t = aligned_trial(soft, profile).expect("the cell starts");
    assert_eq!(t.report.outcome, Outcome::Success, "{:?}", t.report.outcome);
    assert!(t.true_depth > 19e-3, "{}", t.true_depth);
    // 4 ms cycles: the controller's clock and the robot's agree.
    let dt = t.report.trace[1].time - t.report.trace[0].time;
    assert!((dt - 4e-3).abs() < 1e-12, "{dt}");
    assert!((t.report.duration - t.report.trace.len() as f64 * 4e-3).abs() < 1e-9);
    // The last command is the hold: one more than the setpoints.
    assert_eq!(t.robot_commands, t.report.cycles + 1);
    // On the profile's own cell, behind the arm, a start on the chamfer goes in (only
    // `cycles > 0` was asserted here before). Checked by hand: with the arm's structure
    // left out of `RobotProfile::physics` (the stiff chain alone) it aborts.
    let t = chamfer_trial(profile);
    assert_eq!(t.report.outcome, Outcome::Success, "{:?}", t.report.outcome);
    assert!(t.true_depth > 19e-3, "{}", t.true_depth);
    assert!(t.report.contact.peak_force > 1.0, "it met the chamfer");
}

#[test]
fn the_paper_profile_runs_a_trial_end_to_end_at_1_khz() {
    let profile = RobotProfile::paper();
    let t = aligned_trial(profile.physics(), profile).expect("the cell starts");
    assert!(t.report.cycles > 100, "{:?}", t.report.outcome);
    let dt = t.report.trace[1].time - t.report.trace[0].time;
    assert!((dt - 1e-3).abs() < 1e-12, "{dt}");
    assert_eq!(t.robot.commands, t.robot_commands);
    // A start on the chamfer must go in (success was checked only if it happened
    // before: a controller that failed every trial passed). Checked by hand: with the
    // arm's structure left out of `RobotProfile::physics` it aborts on the force limit.
    let t = chamfer_trial(profile);
    assert_eq!(t.report.outcome, Outcome::Success, "{:?}", t.report.outcome);
    assert!(t.true_depth > 19e-3, "{}", t.true_depth);
    assert!(t.report.contact.peak_force > 1.0, "it met the chamfer");
}

#[test]
fn a_profile_that_cannot_run_is_refused() {
    let bad = RobotProfile::j519(Duration::from_millis(5));
    let e = aligned_trial(bad.physics(), bad);
    assert!(matches!(e, Err(CellError::Profile(ProfileError::Cycle(_)))));
    let RobotProfile::Paper(mut arm) = RobotProfile::paper() else {
        unreachable!()
    };
    arm.mass = f64::NAN;
    let bad = RobotProfile::Paper(arm);
    assert_eq!(bad.check(), Err(ProfileError::Arm));
}
