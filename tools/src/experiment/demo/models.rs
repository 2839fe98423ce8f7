//! The models Table I runs: teaching, then the baselines and the capped models derived
//! from what was taught and held to the delay-aware check of the run's own loop.

use std::path::Path;

use host::check::capping::hold_to_check;
use host::check::loop_settings::LoopSettings;
use host::controller::FeedSchedule;
use host::model::ModelFile;
use nalgebra::SMatrix;
use shared::admittance::FeedLaw;
use shared::gmr::{CellGmr, JointGaussian};

use crate::cell::cell_file::VirtualCell;
use crate::cell::robot::RobotProfile;
use crate::experiment::teach::{Taught, TeachOptions, learn_options, teach};

use super::{DemoError, DemoOptions, Error};

/// The controllers every condition runs, in the table's order. Two run the paper's
/// feed law as the paper ran it (10 mm/s, stopping at 20 N): the feed alone and the
/// model as learned. The others run the feed the delay check derives for the run's
/// loop (`host::check::delay_check::derived_feed`: the paper's stop force, the speed lowered
/// until the feed row passes). The last two are beyond the paper: the capped model
/// with a feed scheduled by depth at its own speeds ([`FeedSchedule::FAST`], which the
/// feed row does not hold), and with a spiral search when the tip lands on the top
/// face ([`SearchSettings::CHAMFER_1MM`]). The intended-velocity model is beyond the
/// paper too: fitted to the same logs with the hand's give removed
/// (`host::learn::intent`), capped as the capped model.
pub const CONTROLLERS: [&str; 8] = [
    "feed only, the paper's feed",
    "feed only, derived feed",
    "constant admittance (K = 1, capped), derived feed",
    "learned GMR, as learned, the paper's feed",
    "learned GMR, capped, derived feed",
    "learned GMR from the intended velocity, capped, derived feed",
    "learned GMR, capped, scheduled feed",
    "learned GMR, capped, spiral search, derived feed",
];

/// The feed law alone: a one-component model with no lateral admittance.
pub fn feed_only() -> Result<CellGmr, Error> {
    let g = JointGaussian::constant_admittance(&SMatrix::<f64, 4, 6>::zeros());
    Ok(CellGmr::compile(&[g])?)
}

/// The loop the delay-aware check models for this cell: its own cycle, buffer, servo
/// (or velocity loop) and chain, its profile's shaping lag for the largest step the law
/// commands (pessimistic: Stream Motion's jerk limiter on `j519`, the law's acceleration
/// ramp alone on `paper`), and the chain behind the arm's structure in series with the
/// contact as the stiffness:
/// laterally and axially the contact's normal stiffness; in tilt the contact's rotational one,
/// that stiffness at the peg's radius (`k r²`, a rim contact rotating the peg about the
/// opposite one: the stiffest lever a contact on the peg has).
/// `paper`: the arm's own dynamics under its velocity PI (`[delay.arm]`), which the
/// contact loads, one cycle from the wrench to the new velocity reference.
pub fn cell_loop(cell: &VirtualCell, gain_margin: f64) -> Result<LoopSettings, DemoError> {
    // The profile's own shaping: Stream Motion's jerk limiter, or the torque-level
    // loop's acceleration ramp alone.
    let preset = match cell.robot {
        RobotProfile::Paper(_) => LoopSettings::paper()?,
        RobotProfile::J519 { cycle } => LoopSettings::j519(cycle.as_secs_f64() * 1e3)?,
    };
    let physics = &cell.physics;
    let series = |a: f64, b: f64| 1.0 / (1.0 / a + 1.0 / b);
    let chain = physics.joint.behind(&physics.structure);
    let lateral = series(chain.lateral, physics.contact.stiffness);
    let axial = series(chain.axial, physics.contact.stiffness);
    let radius = physics.geometry.peg_diameter / 2.0;
    let tilt = series(chain.tilt, physics.contact.stiffness * radius * radius);
    let (transport, servo, arm) = match (cell.robot, cell.robot.fanuc()) {
        (RobotProfile::Paper(arm), _) => (
            arm.period,
            None,
            Some(crate::cell::robot::arm_settings(&arm)),
        ),
        (RobotProfile::J519 { cycle }, fanuc) => {
            let depth = fanuc.map_or(1, |f| f.start_depth) as f64;
            (
                depth * cycle.as_secs_f64() + physics.servo.latency,
                Some(physics.servo.bandwidth_hz),
                None,
            )
        }
    };
    Ok(LoopSettings {
        cycle_ms: cell.robot.cycle() * 1e3,
        transport_delay_ms: transport * 1e3,
        servo_bandwidth_hz: servo,
        arm,
        lateral_stiffness_n_per_m: [lateral, lateral],
        tilt_stiffness_nm_per_rad: [tilt, tilt],
        axial_stiffness_n_per_m: [axial, axial],
        gain_margin,
        ..preset
    })
}

/// Writes a model file and compiles it, refusing one that fails Theorem 1.
fn save(path: &Path, provenance: &str, mixture: Vec<JointGaussian>) -> Result<CellGmr, Error> {
    let model = ModelFile::new(provenance, mixture);
    model.save(path)?;
    let gmr = model.compile(path)?;
    let (report, _) = host::check::report::stability(
        &gmr,
        &shared::admittance::FeedLaw::default(),
        &host::check::report::StabilitySettings::default(),
    );
    if !report.holds() {
        return Err(DemoError::Unstable(format!(
            "{}: fails Theorem 1",
            path.display()
        )));
    }
    Ok(gmr)
}

/// The models the table runs, one per controller, and what teaching produced.
pub(super) struct Models {
    pub(super) taught: Taught,
    /// In the order of [`CONTROLLERS`] (the array's length is checked against the names).
    pub(super) per_controller: [CellGmr; CONTROLLERS.len()],
    /// The feed the delay check derives for the run's loop.
    pub(super) derived_feed: FeedLaw,
}

/// Teaches, then derives the baselines and the capped model from what was taught.
pub(super) fn teach_models(options: &DemoOptions) -> Result<Models, Error> {
    let teach_options = TeachOptions {
        demos: options.demos,
        held_out: options.held_out,
        k_curve: options.k_curve.clone(),
        seed: options.seed,
        out: options.out.clone(),
        ..TeachOptions::default()
    };
    println!("== teaching: {} simulated demonstrations", options.demos);
    let taught = teach(&teach_options)?;
    if !taught.stable() {
        return Err(DemoError::Unstable(
            "the learned model fails Theorem 1".into(),
        ));
    }
    // The cap the run's own loop allows (delay, shaping, servo, chain): both the
    // lateral and the tilt admittance, from the delay-aware check, not set by hand.
    let loop_settings = cell_loop(&options.cell, options.gain_margin)?;
    let (loops, margin) = loop_settings.loops()?;
    let cap = host::check::delay_check::derived_cap(&loops, margin)?;
    let paper_feed = FeedLaw::default();
    let derived_feed = host::check::delay_check::derived_feed(&loops, margin, paper_feed)?;
    let pooled = learn_options(1, teach_options.reg_covar, options.seed);
    let single = host::chain::learn(&taught.recorded.samples, &pooled, &mut |_| {})?.mixture;
    let (as_learned, text) =
        host::check::report::delay(&taught.recorded.gmr, &paper_feed, &loop_settings)?;
    println!(
        "\nthe learned model on {}:\n{text}",
        options.cell.robot.name()
    );
    println!(
        "admittance cap from the delay check: lateral {:.4} mm/s/N, tilt {:.3} °/s/N·m (gain margin {:.1}); the learned model as learned, on the paper's feed, {} it",
        cap.linear * 1e3,
        cap.angular.to_degrees(),
        options.gain_margin,
        if as_learned.holds() {
            "passes"
        } else {
            "FAILS"
        }
    );
    println!(
        "what each part of the loop costs the cap:\n{}",
        loop_settings.cap_breakdown()?
    );
    println!(
        "feed from the delay check's feed row: {:.3} mm/s stopping at {} N ({:.4} mm/s/N; the paper's {} mm/s is {:.4} mm/s/N)",
        derived_feed.feed_speed * 1e3,
        derived_feed.stop_force,
        derived_feed.admittance() * 1e3,
        paper_feed.feed_speed * 1e3,
        paper_feed.admittance() * 1e3
    );
    // Each model held to the loop's check and saved (`save` refuses one that fails
    // Theorem 1).
    let held =
        |file: &str, provenance: &str, mixture: &[JointGaussian]| -> Result<CellGmr, Error> {
            let held = hold_to_check(mixture, cap, &derived_feed, &loop_settings)?;
            save(&options.out.join(file), provenance, held.mixture)
        };
    let single = held(
        "model-single.json",
        "one component fitted to the same samples, within the loop's admittance cap: the best constant admittance",
        &single,
    )?;
    let capped = held(
        "model-capped.json",
        "the learned model within the loop's admittance cap",
        &taught.recorded.mixture,
    )?;
    let intended = held(
        "model-intended-capped.json",
        "the model learned from the intended velocity within the loop's admittance cap",
        &taught.intended.mixture,
    )?;
    let (capped_check, text) = host::check::report::delay(&capped, &derived_feed, &loop_settings)?;
    println!(
        "\nthe capped model (model-capped.json) on the derived feed {} the delay check:\n{text}",
        if capped_check.holds() {
            "passes"
        } else {
            "FAILS"
        }
    );
    // The scheduled feed's fastest speed sets the feed row Theorem 1 is checked with.
    let fast_feed = FeedLaw {
        feed_speed: FeedSchedule::FAST.max_speed(paper_feed.feed_speed),
        ..paper_feed
    };
    let (fast_report, _) = host::check::report::stability(
        &capped,
        &fast_feed,
        &host::check::report::StabilitySettings::default(),
    );
    if !fast_report.holds() {
        return Err(DemoError::Unstable(
            "the capped model fails Theorem 1 with the scheduled feed".into(),
        ));
    }
    let per_controller = [
        feed_only()?,
        feed_only()?,
        single,
        taught.recorded.gmr.clone(),
        capped.clone(),
        intended,
        capped.clone(),
        capped,
    ];
    Ok(Models {
        taught,
        per_controller,
        derived_feed,
    })
}
