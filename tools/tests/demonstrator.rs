//! The simulated demonstrator: a person with a hidden compliant skill inserts the HDD
//! peg in the physics; what the rig records goes through the learning pipeline, and
//! the fit recovers the skill's character.
use host::learn::align_demonstrations;
use host::learn::gmm::{self, FitOptions};
use host::learn::kinematics::VelocityOptions;
use host::learn::pipeline::{Processing, process};
use host::learn::trim::ContactRule;
use shared::frames::{Sensor, Tip, Transform};
use shared::gmr::Gmr;
use tools::demonstrator::{Expert, Rig, Variability, demonstrate, hand_config};

#[test]
fn the_demonstrator_inserts_and_the_fit_learns_a_yielding_admittance() {
    let (expert, variability, rig) = (Expert::default(), Variability::default(), Rig::default());
    let length = hand_config().geometry.peg_length;
    let processing = Processing {
        sensor_to_tip: Transform::<Sensor, Tip>::along_z(-length as f32),
        marker_to_tip: rig.marker_to_tip(),
        rate_hz: 1000.0,
        smoothing: 15,
        velocity: VelocityOptions::default(),
        contact: ContactRule::default(),
    };
    let mut demos = Vec::new();
    for seed in 0..6 {
        let d = demonstrate(&expert, &variability, &rig, 20e-3, 8.0, seed).expect("clocks fit");
        eprintln!(
            "demo {seed}: reached {} in {:.2} s, {} wrench and {} pose samples",
            d.reached,
            d.duration,
            d.raw.wrenches.len(),
            d.raw.poses.len()
        );
        assert!(d.reached, "demo {seed}: the person inserts the peg");
        demos.push(process(&d.raw, &processing).expect("processes"));
    }
    let aligned = align_demonstrations(&demos, 0.1).expect("aligns");
    let fit = gmm::fit(
        &aligned.samples,
        &FitOptions {
            components: 1,
            seed: 1,
            ..FitOptions::default()
        },
    )
    .expect("fits");
    let gmr = Gmr::<1>::compile(&fit.mixture).expect("compiles");
    let a = gmr.component(0).expect("one component").admittance();
    eprintln!("learned A (4×6):\n{a}");
    // The person yields along the contact force and moment: positive on-axis gains.
    for (row, col) in [(0, 0), (1, 1), (2, 3), (3, 4)] {
        assert!(
            a[(row, col)] > 0.0,
            "yielding on ({row},{col}): {}",
            a[(row, col)]
        );
    }
}
