//! The delay-aware check (`host::check::delay_check`) against the virtual cell's own contact
//! physics, both ways: a lateral admittance the check passes settles against a peg
//! held in the bore, one it refuses rings and grows. The loop here is the check's: the
//! admittance of the sensed lateral force each cycle, integrated into the commanded
//! mount position, one cycle of command buffer, then the physics' own servo latency
//! and 25 Hz servo; the contact is the peg held on both sides in a 2 µm-clearance bore
//! behind the soft 2 kN/m mount (in series with the 5e6 N/m contact).
//!
//! Measured across the boundary (300 cycles from a 0.2 N load): up to 1.3× the
//! critical gain the force still dies out, from 1.4× it grows (to 4.7 N; 1.5×: 398 N).
//! The check is conservative here: the bore's 2 µm of free play is a dead zone that
//! lowers the loop gain at small amplitudes, which the linear check does not credit.
//!
//! The feed row, on the sourced stiff chain with the tip landing on the flat top face
//! from 50 µm above: the derived feed (0.29 mm/s on this loop) peaks at 29 N and holds
//! there; twice its critical speed peaks at 87 N; the paper's 10 mm/s at 624 N. On the
//! `paper` arm behind the calibrated structure the check passes the paper's own feed,
//! which peaks at 9 N and settles at the closed form's 6.7 N; behind a rigid one
//! (the cell before issue 22) it derives 1.76 mm/s and the paper's feed peaks at 85 N.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking
use std::collections::VecDeque;

use host::check::delay_check::{
    AxisLoop, CellLoops, GainMargin, LoopProfile, StiffnessRange, critical_gain, derived_feed,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use shared::admittance::FeedLaw;
use tools::cell::cell_file::VirtualCell;
use tools::cell::physics::sim::{ArmStructure, Cell, CellConfig, JointParams};
use tools::cell::robot::RobotProfile;
use tools::experiment::demo::models::cell_loop;

const CYCLE: f64 = 8e-3;

fn held_peg() -> CellConfig {
    let mut config = CellConfig {
        joint: JointParams::soft(),
        ..CellConfig::default()
    };
    config.geometry.peg_diameter = config.geometry.hole_diameter - 2e-6;
    config
}

/// The lateral force (N) each cycle with admittance `a` (m/s per N), from a 0.1 mm
/// offset of the mount.
fn run(config: CellConfig, a: f64, cycles: usize) -> Vec<f64> {
    let length = config.geometry.peg_length;
    let at = |x: f64| Isometry3::from(Translation3::new(x, 0.0, length - 10e-3));
    let mut cell = Cell::new(config, at(0.0));
    let mut x = 1e-4;
    cell.command_mount(at(x));
    cell.advance(0.3); // the offset taken up: the peg pressed on the wall
    let mut buffer = VecDeque::from([x]);
    let mut forces = Vec::with_capacity(cycles);
    for _ in 0..cycles {
        let f = cell.sensor_wrench()[0];
        forces.push(f);
        x += a * f * CYCLE;
        buffer.push_back(x);
        if let Some(command) = buffer.pop_front() {
            cell.command_mount(at(command));
        }
        cell.advance(CYCLE);
    }
    forces
}

/// The loop [`run`] and [`feed_run`] close, as the check models it: the cycle, one
/// buffered command plus the servo's latency, the servo's bandwidth, no shaping.
fn harness_loop(config: &CellConfig) -> LoopProfile {
    LoopProfile::new(
        CYCLE,
        CYCLE + config.servo.latency,
        0.0,
        Some(config.servo.bandwidth_hz),
    )
    .unwrap()
}

fn peak(forces: &[f64]) -> f64 {
    forces.iter().fold(0.0f64, |m, f| m.max(f.abs()))
}

#[test]
fn an_admittance_the_check_passes_settles_and_one_it_refuses_rings_in_the_cell() {
    let config = held_peg();
    let k = 1.0 / (1.0 / config.joint.lateral + 1.0 / config.contact.stiffness);
    let profile = harness_loop(&config);
    let critical = critical_gain(&profile, k).unwrap();
    let start = run(config, 0.0, 5);
    assert!(peak(&start) > 0.1, "the offset loads the sensor: {start:?}");

    // Half the critical gain (6 dB, the check's default margin): the force decays.
    let passed = run(config, 0.5 * critical, 150);
    let (first, last) = (peak(&passed[..25]), peak(&passed[125..]));
    assert!(last < 0.2 * first, "{first} N → {last} N at 0.5× critical");

    // Twice the critical gain: the loop rings and grows.
    let refused = run(config, 2.0 * critical, 150);
    let (first, last) = (peak(&refused[..25]), peak(&refused[125..]));
    assert!(last > 2.0 * first, "{first} N → {last} N at 2× critical");
    let sign_changes = refused.windows(2).filter(|w| w[0] * w[1] < 0.0).count();
    assert!(
        sign_changes > 10,
        "it oscillates: {sign_changes} sign changes"
    );
}

/// The tip `OFFSET` m beside the hole's axis lands on the flat top face: a purely
/// axial contact, the feed row's.
const OFFSET: f64 = 5e-3;

/// The resisting axial force (N) each cycle under the feed law alone, the tip starting
/// `gap` m above the flat top face, on the sourced stiff chain: the law's speed of the
/// sensed force integrated into the commanded mount height, one cycle of command
/// buffer, the physics' servo latency and bandwidth, as in [`run`].
fn feed_run(feed: FeedLaw, gap: f64, cycles: usize) -> Vec<f64> {
    let mut config = CellConfig::default();
    config.joint = JointParams::stiff_chain(&config.geometry);
    let length = config.geometry.peg_length;
    let at = |z: f64| Isometry3::from(Translation3::new(OFFSET, 0.0, length + z));
    let mut cell = Cell::new(config, at(gap));
    cell.advance(0.05);
    let hanging = cell.sensor_wrench()[2];
    let mut z = gap;
    let mut buffer = VecDeque::from([z]);
    let mut forces = Vec::with_capacity(cycles);
    for _ in 0..cycles {
        let f = cell.sensor_wrench()[2] - hanging;
        forces.push(f);
        z -= f64::from(feed.speed(f as f32)) * CYCLE;
        buffer.push_back(z);
        if let Some(command) = buffer.pop_front() {
            cell.command_mount(at(command));
        }
        cell.advance(CYCLE);
    }
    forces
}

#[test]
fn the_derived_feed_meets_the_top_face_under_the_force_limit_and_the_papers_trips_it() {
    let config = CellConfig {
        joint: JointParams::stiff_chain(&CellConfig::default().geometry),
        ..CellConfig::default()
    };
    let k = 1.0 / (1.0 / config.joint.axial + 1.0 / config.contact.stiffness);
    let profile = harness_loop(&config);
    let axis = AxisLoop::new(profile, StiffnessRange::single(k).unwrap()).unwrap();
    let loops = CellLoops {
        lateral: axis,
        tilt: axis,
        axial: axis,
    };
    let paper = FeedLaw::default();
    let derived = derived_feed(&loops, GainMargin::SIX_DB, paper).unwrap();
    let limit = 40.0; // the supervisor's force limit (InsertionSettings::paper)

    // The derived feed from 50 µm above: contact, then the force settles at the stop
    // force without passing the limit.
    let gap = 50e-6;
    let cycles = (2.0 * gap / f64::from(derived.feed_speed) / CYCLE) as usize + 200;
    let forces = feed_run(derived, gap, cycles);
    let first = forces
        .iter()
        .position(|&f| f > 0.5)
        .expect("it reaches the face");
    let peak_derived = peak(&forces);
    let settled = forces[cycles - 25..].iter().sum::<f64>() / 25.0;
    println!(
        "derived {:.3} mm/s: contact at cycle {first}, peak {peak_derived:.1} N, settled {settled:.2} N",
        derived.feed_speed * 1e3
    );
    assert!(peak_derived < limit, "peak {peak_derived} N");
    // The law never retracts (v_z ≥ 0): the force holds what it reached, steady.
    let tail = &forces[cycles - 25..];
    let spread = tail.iter().fold(0.0f64, |m, &f| m.max((f - settled).abs()));
    assert!(settled >= 19.0 && spread < 0.5, "{settled} N ± {spread} N");

    // The paper's 10 mm/s from the same gap: the first contact trips the limit.
    let forces = feed_run(paper, gap, 100);
    let peak_paper = peak(&forces);
    println!("the paper's 10 mm/s: peak {peak_paper:.1} N");
    assert!(peak_paper > limit, "peak {peak_paper} N");

    // Twice the critical speed (the check refuses it) overshoots further: the one-sided
    // law cannot ring back, so the loop's lost margin shows as a larger first peak.
    let critical = axis.limit(GainMargin::NONE).unwrap().critical;
    let refused = FeedLaw {
        feed_speed: (2.0 * critical * 20.0) as f32,
        ..paper
    };
    let peak_refused = peak(&feed_run(refused, gap, 300));
    println!("2× critical: peak {peak_refused:.1} N");
    assert!(peak_refused > peak_derived + 10.0, "{peak_refused} N");
}

/// The resisting axial force (N) each 1 ms cycle under the feed law alone on the
/// `paper` profile (the arm under its velocity PI, behind `structure` and the sensor–peg
/// chain), the tip starting `gap` m above the flat top face, the peg tilted by `tilt`
/// rad: as `tools::cell::wiring`'s arm link drives it, each cycle the wrench of the last one sets
/// the velocity reference for this one.
fn paper_feed_run(
    structure: ArmStructure,
    tilt: f64,
    feed: FeedLaw,
    gap: f64,
    cycles: usize,
) -> Vec<f64> {
    let robot = RobotProfile::paper();
    let config = CellConfig {
        structure,
        ..robot.physics()
    };
    let cycle = robot.cycle();
    let length = config.geometry.peg_length;
    let at = |z: f64| {
        Isometry3::from_parts(
            Translation3::new(OFFSET, 0.0, length + z),
            UnitQuaternion::from_euler_angles(tilt, 0.0, 0.0),
        )
    };
    let mut cell = Cell::new(config, at(gap));
    cell.advance(1.0); // the arm's mode (ζ 2.6 %) rung out
    let hanging = cell.sensor_wrench()[2];
    let mut reference = at(gap);
    let mut forces = Vec::with_capacity(cycles);
    for _ in 0..cycles {
        let f = cell.sensor_wrench()[2] - hanging;
        forces.push(f);
        let v = f64::from(feed.speed(f as f32));
        cell.command_twist(reference, Vector3::new(0.0, 0.0, -v), Vector3::zeros());
        cell.advance(cycle);
        reference.translation.vector.z -= v * cycle;
    }
    forces
}

/// The mean, the rms spread and the range of `tail`.
fn settled(tail: &[f64]) -> (f64, f64, f64, f64) {
    let mean = tail.iter().sum::<f64>() / tail.len() as f64;
    let spread = (tail.iter().map(|f| (f - mean).powi(2)).sum::<f64>() / tail.len() as f64).sqrt();
    let (lo, hi) = tail.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &f| {
        (lo.min(f), hi.max(f))
    });
    (mean, spread, lo, hi)
}

#[test]
fn on_the_calibrated_paper_arm_the_papers_feed_passes_the_check_and_settles_on_the_face() {
    let cell = VirtualCell::compiled(RobotProfile::paper());
    let (loops, _) = cell_loop(&cell, GainMargin::SIX_DB.value())
        .unwrap()
        .loops()
        .unwrap();
    let paper = FeedLaw::default();
    // Behind the arm's own compliance the feed row passes the paper's 10 mm/s.
    let derived = derived_feed(&loops, GainMargin::SIX_DB, paper).unwrap();
    assert_eq!(derived, paper);
    let RobotProfile::Paper(arm) = cell.robot else {
        unreachable!("the paper profile")
    };
    // From 50 µm above, the peg tilted 0.57° (so the rim meets the face at a point:
    // a rim lying flat on a face chatters in the contact model, docs/physics.md): no
    // force-limit peak, then a steady push where F = K_P a (F_stop − F), as below.
    let cycles = 1500;
    let forces = paper_feed_run(cell.physics.structure, 0.01, paper, 50e-6, cycles);
    let peak_paper = peak(&forces);
    let (mean, spread, lo, hi) = settled(&forces[cycles - 200..]);
    let ka = arm.kp.0 * f64::from(paper.admittance());
    let expected = f64::from(paper.stop_force) * ka / (1.0 + ka);
    println!(
        "calibrated arm, the paper's 10 mm/s: peak {peak_paper:.1} N, settled {mean:.3} ± {spread:.3} N ({lo:.3}–{hi:.3}), closed form {expected:.3} N"
    );
    assert!(peak_paper < 40.0, "peak {peak_paper} N");
    // Pressed on the face throughout: the arm's lightly damped mode (ζ 2.6 %) ripples
    // under the 1 kHz law (12 % rms measured at 3.97e4 N/m, 8 % at 3.12e4) and never
    // lifts the peg off.
    assert!(
        spread < 0.2 * mean && lo > 0.5 * mean,
        "{mean} ± {spread} N, {lo}–{hi} N"
    );
    assert!(
        (mean - expected).abs() < 0.05 * expected,
        "{mean} N against {expected} N"
    );
}

#[test]
fn on_the_rigid_paper_arm_the_derived_feed_settles_on_the_face_and_a_refused_one_bounces() {
    // The paper profile's arm with no structure compliance: the 10 kg motor side behind
    // the sensor–peg chain alone (the cell before the arm's compliance, issue 22).
    let mut cell = VirtualCell::compiled(RobotProfile::paper());
    cell.physics.structure = ArmStructure::RIGID;
    let rigid = cell.physics.structure;
    let (loops, _) = cell_loop(&cell, GainMargin::SIX_DB.value())
        .unwrap()
        .loops()
        .unwrap();
    let paper = FeedLaw::default();
    let derived = derived_feed(&loops, GainMargin::SIX_DB, paper).unwrap();
    let critical = loops.axial.limit(GainMargin::NONE).unwrap().critical;
    let limit = 40.0; // the supervisor's force limit (InsertionSettings::paper)
    let RobotProfile::Paper(arm) = cell.robot else {
        unreachable!("the paper profile")
    };

    // The derived feed from 50 µm above: contact without passing the limit, then a
    // steady push. Against a stiff face the arm pushes with K_P times the commanded
    // speed (its K_I of 1 N/m adds nothing in a second), so the law settles where
    // F = K_P a (F_stop − F): F = F_stop K_P a / (1 + K_P a).
    let gap = 50e-6;
    let cycles = 1500;
    let forces = paper_feed_run(rigid, 0.0, derived, gap, cycles);
    let peak_derived = peak(&forces);
    let (mean, spread, lo, hi) = settled(&forces[cycles - 200..]);
    let ka = arm.kp.0 * f64::from(derived.admittance());
    let expected = f64::from(derived.stop_force) * ka / (1.0 + ka);
    println!(
        "rigid arm: derived {:.3} mm/s (critical {:.4} mm/s/N): peak {peak_derived:.1} N, settled {mean:.3} ± {spread:.3} N ({lo:.3}–{hi:.3}), closed form {expected:.3} N",
        derived.feed_speed * 1e3,
        critical * 1e3
    );
    assert!(peak_derived < limit, "peak {peak_derived} N");
    // It stays pressed on the face: the ripple (a few per cent to ~10 % rms of small
    // stick–slip bursts, which differ between builds' rounding) never lifts it off.
    assert!(
        spread < 0.15 * mean && lo > 0.5 * mean && hi < 2.0 * mean,
        "{mean} N ± {spread} N, {lo}–{hi} N"
    );
    assert!(
        (mean - expected).abs() < 0.1 * expected,
        "{mean} N against {expected} N"
    );

    // The paper's 10 mm/s: the 10 kg arm meets the face at 10 mm/s, an impact of
    // about v √(k m) = 68 N, past the limit before the loop can react.
    let peak_paper = peak(&paper_feed_run(rigid, 0.0, paper, gap, 100));
    println!("rigid arm, the paper's 10 mm/s: peak {peak_paper:.1} N");
    assert!(peak_paper > limit, "peak {peak_paper} N");

    // Twice the critical speed (the check refuses it): the arm's mass rings on the
    // face; the one-sided law cannot pull back, so the peg bounces.
    let refused = FeedLaw {
        feed_speed: (2.0 * critical * f64::from(paper.stop_force)) as f32,
        ..paper
    };
    let forces = paper_feed_run(rigid, 0.0, refused, gap, cycles);
    let (_, _, lo, hi) = settled(&forces[cycles - 200..]);
    println!("rigid arm, 2× critical: tail {lo:.2}–{hi:.2} N");
    assert!(hi - lo > 1.0 && lo < 0.1, "it bounces: {lo}–{hi} N");
}
