//! The simulated demonstrator: a person with a hidden skill that depends on the contact
//! state, holding the HDD in a hand with mass, stiffness and damping, inserts the peg
//! in the physics; what the rig records goes through the learning pipeline, and the
//! fit recovers the skill's character.
use host::check::report::StabilitySettings;
use host::learn::gmm::{self, FitOptions};
use host::learn::pipeline::process;
use host::learn::structure::theorem1_structure;
use host::learn::{align_demonstrations, normalise_in_time};
use shared::admittance::FeedLaw;
use shared::frames::{Tip, Wrench};
use shared::gmr::CellGmr;
use shared::stability::check;
use tools::experiment::demonstrator::{
    Expert, Hand, Rig, Variability, demonstrate, demonstrate_with_truth, processing,
};
use tools::experiment::teach::LONGEST_DEMONSTRATION as LONGEST;

#[test]
fn the_demonstrator_inserts_and_the_fit_learns_a_stable_model_that_predicts_it() {
    let (expert, variability, rig) = (Expert::default(), Variability::default(), Rig::default());
    let processing = processing(&rig);
    let mut demos = Vec::new();
    for seed in 0..10 {
        let d = demonstrate(&expert, &variability, &rig, 20e-3, LONGEST, seed).expect("clocks fit");
        eprintln!(
            "demo {seed}: reached {} in {:.2} s, {} wrench and {} pose samples",
            d.reached(),
            d.duration(),
            d.raw.wrenches.len(),
            d.raw.poses.len()
        );
        // As teach: a demonstration that went in without a contact phase (it slid in
        // under 0.5 N) teaches nothing and is left out.
        if let (true, Ok(samples)) = (d.reached(), process(&d.raw, &processing)) {
            demos.push(samples);
        }
    }
    // Starts up to 3° and 2 mm off wedge a few trials at the bore's entrance, which the
    // person lifts and pushes again (48 of 50 go in at seeds 1..=50); most go in.
    assert!(demos.len() >= 5, "{} of 10 went in", demos.len());
    // As `teach` does: equal weight per demonstration by time normalisation onto the
    // DTW reference's length, then the fit and Theorem 1's structure.
    let aligned = align_demonstrations(&demos, 0.1).expect("aligns");
    let pooled = normalise_in_time(&demos, demos[aligned.reference].len()).expect("resamples");
    let fit = gmm::fit(
        &pooled,
        &FitOptions {
            components: 3,
            seed: 1,
            em_starts: 4, // EM's local optima differ on 6 demonstrations: keep the best
            ..FitOptions::default()
        },
    )
    .expect("fits");
    let structured = theorem1_structure(&fit.mixture).expect("projects");
    let gmr = CellGmr::compile(&structured).expect("compiles");
    let report = check(
        &gmr,
        &FeedLaw::default(),
        &StabilitySettings::default().gains(),
        1e-4,
    );
    assert!(
        report.holds(),
        "the projected model passes Theorem 1: {report:?}"
    );

    // The skill is recovered in behaviour: on demonstrations the fit never saw, the
    // model's lateral velocity (v_x and v_y pooled) follows the person's. Loosely: the
    // person reacts to the wrench of 60–120 ms before, trembles, and the velocity holds
    // the hand's passive give and the bore's constraint besides, and the wrench carries
    // a measured Mini45's noise, so the wrench explains little of the velocity. The
    // samples are autocorrelated and demonstrations differ in their means, so chance
    // is not 1/√n; hence twelve held-out demonstrations. Measured with issue 25's
    // person (r over seeds 100..112, and in brackets the model's own prediction half a
    // demonstration out of step, each demonstration's mean kept, the moment lost):
    // this fit 0.228 (0.163); EM seed 3 0.177 (0.129); trained on seeds 10..20 0.181
    // (0.083), on 20..30 0.154 (0.141). In step always beats out of step, by 0.013–0.098:
    // much of what the mixture predicts is each demonstration's mean, the finding of
    // issue 25 that one admittance does as well as a mixture (docs/learning.md). The
    // bar 0.1 is two thirds of the worst r. Issue 16's person gave 0.15–0.25 with
    // controls of 0.016–0.046 (0.145 for the fit on 20..30).
    const BAR: f64 = 0.1;
    let (mut demo, mut model, mut out_of_step) = (Vec::new(), Vec::new(), Vec::new());
    for seed in 100..112 {
        let held =
            demonstrate(&expert, &variability, &rig, 20e-3, LONGEST, seed).expect("clocks fit");
        let Ok(samples) = process(&held.raw, &processing) else {
            continue;
        };
        let mut predicted = Vec::new();
        for s in &samples {
            let w = Wrench::<Tip>::from_array(std::array::from_fn(|i| s[i] as f32));
            if let Ok(v) = gmr.evaluate(&w) {
                demo.extend([s[6], s[7]]);
                predicted.push([f64::from(v[0]), f64::from(v[1])]);
            }
        }
        let n = predicted.len();
        out_of_step.extend((0..n).flat_map(|i| predicted[(i + n / 2) % n]));
        model.extend(predicted.into_iter().flatten());
    }
    let (r, control) = (correlation(&demo, &model), correlation(&demo, &out_of_step));
    eprintln!(
        "held-out lateral velocity: correlation {r:.3} over {} values (out of step: {control:.3})",
        demo.len()
    );
    assert!(
        demo.len() > 50_000 && r > BAR && control < r,
        "correlation {r} (out of step {control}) over {} values",
        demo.len()
    );
}

#[test]
fn the_persons_intended_admittance_differs_by_contact_state() {
    let expert = Expert::default();
    // The same felt wrench, a lateral force and a moment, on the chamfer and in the bore.
    let felt = [1.0, 0.0, 2.0, 0.02, 0.0, 0.0];
    let chamfer = expert.intended(&felt, 0.5e-3, 1.0, [0.0, 0.0]);
    let bore = expert.intended(&felt, 6e-3, 1.0, [0.0, 0.0]);
    let (lateral, turn) = (|v: &[f64; 5]| v[0] / felt[0], |v: &[f64; 5]| v[3] / felt[3]);
    assert!(
        lateral(&chamfer) > 5.0 * lateral(&bore),
        "lateral yield: chamfer {:.2e}, bore {:.2e} m/s/N",
        lateral(&chamfer),
        lateral(&bore)
    );
    assert!(
        turn(&bore) > 1.5 * turn(&chamfer),
        "turn with the moment: chamfer {:.3}, bore {:.3} rad/s/N·m",
        turn(&chamfer),
        turn(&bore)
    );

    // And in the physics: over demonstrations, the person's intended lateral admittance
    // (their intended lateral velocity over the lateral force they reacted to) while
    // the physics has the peg in two-point contact in the bore is not the one on the
    // chamfer, and the hand they hold it in stiffens with the force.
    let (variability, rig) = (Variability::default(), Rig::default());
    let (mut on_chamfer, mut in_two_point) = ((0.0, 0.0), (0.0, 0.0));
    let mut stiffness = (f64::INFINITY, 0.0f64);
    for seed in 0..4 {
        let (_, truth) =
            demonstrate_with_truth(&expert, &variability, &rig, 20e-3, 8.0, seed).expect("runs");
        for i in 0..truth.intended.len() {
            let f = &truth.felt[i];
            let fv = f[0] * truth.intended[i][0] + f[1] * truth.intended[i][1];
            let ff = f[0] * f[0] + f[1] * f[1];
            if ff < 0.01 {
                continue;
            }
            if truth.two_point[i] && truth.depth[i] > 3e-3 {
                in_two_point.0 += fv;
                in_two_point.1 += ff;
            } else if truth.depth[i] < 1.5e-3 && !truth.two_point[i] {
                on_chamfer.0 += fv;
                on_chamfer.1 += ff;
            }
            stiffness = (
                stiffness.0.min(truth.stiffness[i]),
                stiffness.1.max(truth.stiffness[i]),
            );
        }
    }
    let (chamfer, two_point) = (on_chamfer.0 / on_chamfer.1, in_two_point.0 / in_two_point.1);
    eprintln!(
        "intended lateral admittance: chamfer {chamfer:.2e}, two-point {two_point:.2e} m/s/N; hand stiffness {:.0}–{:.0} N/m",
        stiffness.0, stiffness.1
    );
    assert!(
        on_chamfer.1 > 0.0 && in_two_point.1 > 0.0,
        "both states occur"
    );
    assert!(
        chamfer > 3.0 * two_point,
        "chamfer {chamfer:.2e}, two-point {two_point:.2e}"
    );
    let hand = Hand::default();
    assert!(
        stiffness.0 < 0.5 * (hand.stiffness.0 + hand.stiffness.1) && stiffness.1 > 1000.0,
        "the hand's stiffness spans {stiffness:?}"
    );
}

/// The paper's premise in the person: while the peg touches, the intended tilt rate
/// is mostly the turn with the felt moment, a function of the wrench the rig records,
/// not the straightening by eye that it does not. Measured over seeds 1..=50: 89 % of
/// its power; here over ten, held above 80 %. Catches: the old person (2 /s by eye in
/// contact too: 29 %), and a turn that ignores the moment.
#[test]
fn the_persons_tilt_correction_in_contact_is_mostly_felt() {
    let (expert, variability, rig) = (Expert::default(), Variability::default(), Rig::default());
    let (mut felt, mut sensed) = (0.0, 0.0);
    for seed in 1..=10 {
        let (_, truth) =
            demonstrate_with_truth(&expert, &variability, &rig, 20e-3, 15.0, seed).expect("runs");
        for i in 0..truth.felt.len() {
            let f = &truth.felt[i];
            if (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt() > expert.touch_force {
                felt += truth.turn_felt[i].iter().map(|x| x * x).sum::<f64>();
                sensed += truth.turn_sensed[i].iter().map(|x| x * x).sum::<f64>();
            }
        }
    }
    let share = felt / (felt + sensed);
    eprintln!("felt share of the tilt rate's power in contact: {share:.3}");
    assert!(share > 0.8, "felt share {share:.3}");
}

/// A person frees a stuck peg: Table I's range wedges some starts at the bore's
/// entrance, and lifting the peg and pushing again gets more in within the
/// demonstration's 15 s (seeds 1..=10: 9 of 10, 8 without lifting; 48 of 50 over
/// seeds 1..=50, the two left held in the entrance straddle, docs/learning.md).
#[test]
fn the_person_lifts_a_stuck_peg_and_pushes_again() {
    let (variability, rig) = (Variability::default(), Rig::default());
    let run = |expert: &Expert| {
        let (mut reached, mut lifts) = (0, 0);
        for seed in 1..=10 {
            let (d, truth) = demonstrate_with_truth(expert, &variability, &rig, 20e-3, 15.0, seed)
                .expect("runs");
            reached += usize::from(d.reached());
            lifts += truth.lifts;
        }
        (reached, lifts)
    };
    let (reached, lifts) = run(&Expert::default());
    let mut never = Expert::default();
    never.recovery.window = f64::INFINITY;
    let (without, none) = run(&never);
    eprintln!("reached {reached} of 10 with {lifts} lifts; {without} without lifting");
    assert_eq!(none, 0);
    assert!(
        lifts > 0 && reached >= 9 && without < reached,
        "{reached}, {lifts}, {without}"
    );
}

fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

#[test]
fn the_rigs_wrench_noise_is_a_measured_mini45s() {
    // The rig restates, rounded, what a measured Mini45's gauge noise gives through the
    // calibration (`σ · √(Σ_j M_ij²) / counts`, as `tools/tests/mini45.rs` checks the
    // virtual sensor against): within 3 % on every channel.
    let sensor = tools::devices::virtual_mini45::Mini45Config::default();
    let sigma = tools::devices::virtual_mini45::MEASURED_GAUGE_NOISE_COUNTS;
    for (i, noise) in Rig::default().wrench_noise.into_iter().enumerate() {
        let per_unit = if i < 3 {
            sensor.counts_per_force
        } else {
            sensor.counts_per_torque
        };
        let row: f64 = sensor.calibration[i]
            .iter()
            .map(|m| f64::from(*m).powi(2))
            .sum();
        let expected = sigma * row.sqrt() / f64::from(per_unit);
        assert!(
            (noise / expected - 1.0).abs() < 0.03,
            "channel {i}: {noise} against {expected}"
        );
    }
}
