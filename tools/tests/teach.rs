//! `teach` as a user runs it: simulated demonstrations to a stable model file.
use std::process::Command;

#[test]
fn teach_writes_a_stable_model_and_reports_the_held_out_error() {
    let dir = std::env::temp_dir().join(format!("teach-test-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_teach"))
        .args([
            "--demos",
            "8",
            "--held-out",
            "2",
            "--components",
            "3",
            "--k-curve",
            "1,3",
            "--out",
        ])
        .arg(&dir)
        .output()
        .expect("teach runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("verdict: STABLE"), "{text}");
    assert!(text.contains("held-out prediction error"), "{text}");
    // The model it wrote loads, verifies and compiles.
    let model = host::model::ModelFile::load(&dir.join("model.json")).expect("a valid model file");
    assert_eq!(
        model
            .compile(&dir.join("model.json"))
            .expect("compiles")
            .len(),
        3
    );
    // Every demonstration it learned from is a demonstration log that reads back clean.
    let logs: Vec<_> = std::fs::read_dir(dir.join("demos"))
        .expect("a demos folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    assert_eq!(logs.len(), 10, "{logs:?}");
    for path in &logs {
        let log = host::record::read_log(path).expect("a demonstration log");
        assert!(log.report.is_clean(), "{}", log.report.summary());
        assert!(
            log.header
                .provenance
                .starts_with("simulated: demonstrator seed")
        );
    }

    // `pegctl learn eval`'s path (each log processed with the geometry its own header
    // records) gives exactly the held-out figure teach printed from its rig's settings:
    // the logs carry the geometry.
    let gmr = model.compile(&dir.join("model.json")).expect("compiles");
    let mut errors = host::learn::eval::Errors::default();
    for seed in [9u64, 10] {
        let path = dir.join("demos").join(format!("demo-{seed}.log"));
        let log = host::record::read_log(&path).expect("reads");
        if !went_in(&log) {
            continue; // the person redid it; teach leaves it out
        }
        if let Ok(samples) = host::teach::contact_samples(&log) {
            errors.add(&gmr, &samples);
        }
    }
    assert!(!errors.values.is_empty());
    assert!(
        text.contains(&errors.summary()),
        "{}\nnot in\n{text}",
        errors.summary()
    );

    // `pegctl learn fit`'s chain on the same logs: a model the cell runs.
    let taught: Vec<std::path::PathBuf> = (1..=8u64)
        .map(|seed| dir.join("demos").join(format!("demo-{seed}.log")))
        .collect();
    let demos = host::teach::read_demonstrations(&taught);
    // A demonstration that slid in under 0.5 N has no contact phase and is set aside
    // with that reason; nothing else may be.
    assert!(
        demos.skipped.iter().all(|(_, e)| matches!(
            e,
            host::teach::TeachError::Process(host::learn::pipeline::ProcessError::Trim(
                host::learn::trim::TrimError::NoContact { .. }
            ))
        )),
        "{:?}",
        demos.skipped
    );
    assert!(
        demos.samples.len() >= 5,
        "{} processed",
        demos.samples.len()
    );
    let prepared =
        host::teach::prepare(&demos.samples, host::teach::TimeBase::Resampled).expect("pools");
    let mut options = host::teach::LearnOptions::default();
    options.fit.components = 3;
    options.fit.em_starts = 2;
    options.fit.em.reg_covar = 1e-3;
    options.fit.em.threads = 1;
    let learned = host::teach::learn(&prepared.samples, &options, &mut |_| {}).expect("fits");
    let refit = dir.join("refit.json");
    learned
        .save("learned: 8 demonstration logs", &refit)
        .expect("fits from logs");
    let refit = host::model::ModelFile::load(&refit).expect("a valid model file");
    assert_eq!(refit.mixture.len(), 3);
    assert!(
        refit.provenance.contains("8 demonstration logs"),
        "{}",
        refit.provenance
    );
}

/// Whether the demonstration in `log` went in, as its closing summary records (what
/// the operator knows of a demonstration besides the log's streams).
fn went_in(log: &host::record::Log) -> bool {
    log.records.iter().any(|r| {
        matches!(r, host::record::Record::End { summary, .. } if summary.contains("reached true"))
    })
}

#[test]
fn the_model_is_fitted_to_what_the_logs_hold_and_nothing_else() {
    // The learner is never handed the person's hidden skill or hand: the samples the
    // mixture was fitted to are exactly the ones the learning chain makes from the
    // demonstration logs on disk (those that went in), read back and processed with
    // the geometry their headers record.
    let dir = std::env::temp_dir().join(format!("teach-logs-only-{}", std::process::id()));
    let options = tools::teach::TeachOptions {
        demos: 6,
        held_out: 1,
        components: 2,
        seed: 11,
        out: dir.clone(),
        k_curve: vec![],
        ..Default::default()
    };
    let taught = tools::teach::teach(&options).expect("teaches");
    let mut from_logs = Vec::new();
    for seed in 11..17u64 {
        let log = host::record::read_log(&dir.join("demos").join(format!("demo-{seed}.log")))
            .expect("reads");
        if went_in(&log) {
            from_logs.push(host::teach::contact_samples(&log).expect("processes"));
        }
    }
    let prepared =
        host::teach::prepare(&from_logs, host::teach::TimeBase::Resampled).expect("pools");
    assert!(!prepared.samples.is_empty());
    assert_eq!(
        prepared.samples, taught.recorded.samples,
        "the fitted samples are the logs' and only the logs'"
    );
    // The intended velocity too: the hand it removes is estimated from the same logs.
    use host::learn::intent;
    let hand = intent::estimate(&from_logs, 1000.0, intent::TOUCH_WINDOW_S).expect("a hand");
    assert_eq!(hand, taught.hand);
    let intended: Vec<_> = from_logs.iter().map(|d| hand.intended(d, 1000.0)).collect();
    let prepared =
        host::teach::prepare(&intended, host::teach::TimeBase::Resampled).expect("pools");
    assert_eq!(prepared.samples, taught.intended.samples);
}
