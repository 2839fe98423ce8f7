//! The simulated demonstrator: a person with a hidden compliant skill inserts the HDD
//! peg in the physics; what the rig records goes through the learning pipeline, and
//! the fit recovers the skill's character.
use host::learn::gmm::{self, FitOptions};
use host::learn::pipeline::process;
use host::learn::structure::theorem1_structure;
use host::learn::{align_demonstrations, normalise_in_time};
use host::report::StabilitySettings;
use shared::admittance::FeedLaw;
use shared::frames::{Tip, Wrench};
use shared::gmr::CellGmr;
use shared::stability::check;
use tools::demonstrator::{Expert, Rig, Variability, demonstrate, processing};

#[test]
fn the_demonstrator_inserts_and_the_fit_learns_a_stable_model_that_predicts_it() {
    let (expert, variability, rig) = (Expert::default(), Variability::default(), Rig::default());
    let processing = processing(&rig);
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
    // person reacts to the wrench of 60–120 ms before and trembles, so the wrench now
    // explains only part of the velocity now (measured r = 0.39; single EM runs from
    // other seeds reach other local optima, r 0.15–0.39); by chance |r| would
    // be about 1/√n ≈ 0.01, so r > 0.15 is far from chance and well below the measure.
    let (mut demo, mut model) = (Vec::new(), Vec::new());
    for seed in 100..103 {
        let held = demonstrate(&expert, &variability, &rig, 20e-3, 8.0, seed).expect("clocks fit");
        let Ok(samples) = process(&held.raw, &processing) else {
            continue;
        };
        for s in &samples {
            let w = Wrench::<Tip>::from_array(std::array::from_fn(|i| s[i] as f32));
            if let Ok(v) = gmr.evaluate(&w) {
                demo.extend([s[6], s[7]]);
                model.extend([f64::from(v[0]), f64::from(v[1])]);
            }
        }
    }
    let r = correlation(&demo, &model);
    eprintln!(
        "held-out lateral velocity: correlation {r:.2} over {} values",
        demo.len()
    );
    assert!(
        demo.len() > 1000 && r > 0.15,
        "correlation {r} over {} values",
        demo.len()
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
