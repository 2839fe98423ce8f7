//! The physics held to its recordings (issue 24): 50 whole trials, every condition of
//! Table I and (e), every outcome the cell gives (inserted, jammed, aborted, timed
//! out), on both robot profiles.
//!
//! - **The same outcomes as before the contact queries were made fast**: every trial
//!   ends as it did on the physics of commit 84cdb19 (`reference-outcomes-before.json`,
//!   recorded then by this test).
//! - **The same traces as recorded**: the same length, and every force and moment of
//!   the wrench the controller saw within 1 % of that trial's peak
//!   (`reference-trials.json`).
//!
//! The traces are held only to the physics' own recording, not to the one before the
//! speed-up: a trial in contact is chaotic. Converging the old golden-section search
//! one step further (30 → 31 iterations, a sub-nanometre change) moved the traces of
//! 46 of these 50 trials by more than 1 % of their peak (up to 175 %) and no outcome;
//! so did the speed-up, whose arithmetic differs from the old in the last bits. A
//! change meant to change the physics records the traces anew, said in its commit:
//! `RECORD_REFERENCE_TRIALS=1 cargo test -p tools --test same_physics --release`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking
use std::path::{Path, PathBuf};

use host::controller::InsertionSettings;
use host::model::ModelFile;
use serde_json::{Value, json};
use shared::gmr::CellGmr;
use tools::cell::cell_file::VirtualCell;
use tools::cell::misalignment::CONDITIONS;
use tools::cell::misalignment::MisalignmentDraw;
use tools::experiment::calibration::Controller;
use tools::experiment::demo::models::feed_only;
use tools::experiment::trials::{self, CellTrial, misalignment};

/// The seed the starts are drawn with (no table or sweep of the project uses it).
const SEED: u64 = 2417;
/// The tolerance on every force and moment, as a share of the trial's peak.
const TOLERANCE: f64 = 0.01;
/// Traces are stored as integers in units of this share of the trial's peak...
const QUANTUM: f64 = 1e-4;
/// ...every this many seconds (every 4th cycle on `paper`, every cycle on `j519`).
const SAMPLING: f64 = 4e-3;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// One trial of the set: its name, robot profile, controller, condition and index.
struct Case {
    name: String,
    robot: &'static str,
    gmr: CellGmr,
    condition: usize,
    index: u64,
    adjust: fn(&mut InsertionSettings),
}

/// The paper's task settings as they are.
fn as_is(_: &mut InsertionSettings) {}

/// A supervisor that stops at 5 N: the aborts the cell's controllers rarely reach.
fn low_force_limit(s: &mut InsertionSettings) {
    s.supervisor.max_force = 5.0;
}

/// Two seconds to insert: the timeouts of a trial still progressing.
fn short_timeout(s: &mut InsertionSettings) {
    s.timeout = 2.0;
}

/// The 50 trials: a damper at the delay check's cap on `paper` over every condition
/// (30), the model learned from the demo's demonstrations as learned (12), the feed
/// alone (4; two with a low force limit), and `j519` behind Stream Motion (4; one with
/// a short timeout).
fn cases() -> Vec<Case> {
    let paper = VirtualCell::shipped("paper").unwrap();
    let j519 = VirtualCell::shipped("j519").unwrap();
    let damper = Controller::DamperAtCap.model(&paper).unwrap();
    let damper_j519 = Controller::DamperAtCap.model(&j519).unwrap();
    let path = data("reference-model.json");
    let learned = ModelFile::load(&path).unwrap().compile(&path).unwrap();
    let feed = feed_only().unwrap();
    let mut cases = Vec::new();
    let mut add = |robot, controller: &str, gmr: &CellGmr, condition: usize, index, adjust| {
        cases.push(Case {
            name: format!(
                "{robot} {controller} {} #{index}",
                CONDITIONS[condition].name
            ),
            robot,
            gmr: gmr.clone(),
            condition,
            index,
            adjust,
        });
    };
    for condition in 0..5 {
        for index in 0..6 {
            add("paper", "damper", &damper, condition, index, as_is);
        }
    }
    for condition in 0..4 {
        for index in 0..3 {
            add("paper", "learned", &learned, condition, index, as_is);
        }
    }
    for (condition, index, adjust) in [
        (1, 0, as_is as fn(&mut _)),
        (3, 0, as_is),
        (1, 1, low_force_limit),
        (3, 1, low_force_limit),
    ] {
        add("paper", "feed only", &feed, condition, index, adjust);
    }
    for (condition, index, adjust) in [
        (0, 0, as_is as fn(&mut _)),
        (2, 0, as_is),
        (1, 0, as_is),
        (0, 1, short_timeout),
    ] {
        add("j519", "damper", &damper_j519, condition, index, adjust);
    }
    cases
}

fn run(case: &Case) -> CellTrial {
    let cell = VirtualCell::shipped(case.robot).unwrap();
    let c = &CONDITIONS[case.condition];
    let start = misalignment(
        SEED,
        case.index,
        c.offset_mm * 1e-3,
        c.tilt_deg.to_radians(),
        MisalignmentDraw::PerAxis,
    );
    trials::run(
        &case.gmr,
        cell.physics,
        cell.robot,
        &start,
        case.adjust,
        None,
        Default::default(),
    )
    .unwrap()
}

/// A trial's wrench trace, force then moment, every [`SAMPLING`] s.
fn wrenches(trial: &CellTrial) -> Vec<[f64; 6]> {
    let cycle = trial.report.duration / trial.report.cycles.max(1) as f64;
    let stride = ((SAMPLING / cycle).round() as usize).max(1);
    trial
        .report
        .trace
        .iter()
        .step_by(stride)
        .map(|r| {
            let (f, m) = (r.tip_wrench.force, r.tip_wrench.torque);
            [f[0], f[1], f[2], m[0], m[1], m[2]].map(f64::from)
        })
        .collect()
}

/// The trial's peaks of |F| and |M| (never 0, so they can scale it).
fn peaks(trial: &CellTrial) -> [f64; 2] {
    let c = &trial.report.contact;
    [c.peak_force.max(1e-9), c.peak_torque.max(1e-9)]
}

fn outcome(trial: &CellTrial) -> String {
    format!("{:?}", trial.report.outcome)
}

fn record(cases: &[Case], trials: &[CellTrial]) {
    let entries: Vec<Value> = cases
        .iter()
        .zip(trials)
        .map(|(case, trial)| {
            let trace = wrenches(trial);
            let scale = peaks(trial);
            let quantised: Vec<Vec<i64>> = trace
                .iter()
                .map(|w| {
                    (0..6)
                        .map(|i| (w[i] / (scale[i / 3] * QUANTUM)).round() as i64)
                        .collect()
                })
                .collect();
            json!({
                "name": case.name,
                "outcome": outcome(trial),
                "cycles": trial.report.cycles,
                "true_depth_um": trial.true_depth * 1e6,
                "peaks": scale,
                "trace": quantised,
            })
        })
        .collect();
    let text = serde_json::to_string(&json!({
        "seed": SEED,
        "quantum": QUANTUM,
        "trials": entries,
    }))
    .unwrap();
    std::fs::write(data("reference-trials.json"), text).unwrap();
}

#[test]
fn fifty_trials_run_as_they_were_recorded() {
    let cases = cases();
    assert_eq!(cases.len(), 50);
    let trials = host::parallel::parallel_map(cases.len(), 2, |k| run(&cases[k])).unwrap();
    if std::env::var_os("RECORD_REFERENCE_TRIALS").is_some() {
        record(&cases, &trials);
        println!("recorded {} trials", trials.len());
        return;
    }
    let text = std::fs::read_to_string(data("reference-trials.json")).unwrap();
    let reference: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(reference["seed"].as_u64(), Some(SEED));
    let quantum = reference["quantum"].as_f64().unwrap();
    let recorded = reference["trials"].as_array().unwrap();
    assert_eq!(recorded.len(), cases.len());
    let mut failures = Vec::new();
    let mut outcomes = std::collections::BTreeMap::<String, usize>::new();
    for ((case, trial), r) in cases.iter().zip(&trials).zip(recorded) {
        assert_eq!(r["name"].as_str(), Some(case.name.as_str()));
        let expected = r["outcome"].as_str().unwrap();
        *outcomes.entry(expected.to_string()).or_default() += 1;
        let scale = [
            r["peaks"][0].as_f64().unwrap(),
            r["peaks"][1].as_f64().unwrap(),
        ];
        let want: Vec<[f64; 6]> = r["trace"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| std::array::from_fn(|i| w[i].as_f64().unwrap() * scale[i / 3] * quantum))
            .collect();
        let got = wrenches(trial);
        let mut worst = 0.0f64;
        for (g, w) in got.iter().zip(&want) {
            for i in 0..6 {
                worst = worst.max((g[i] - w[i]).abs() / scale[i / 3]);
            }
        }
        let cycles = r["cycles"].as_u64().unwrap();
        let line = format!(
            "{}: {} (recorded {expected}), {} cycles ({cycles}), worst {:.3} % of the peak",
            case.name,
            outcome(trial),
            trial.report.cycles,
            100.0 * worst
        );
        println!("{line}");
        if outcome(trial) != expected || trial.report.cycles != cycles || worst > TOLERANCE {
            failures.push(line);
        }
    }
    println!("outcomes in the set: {outcomes:?}");
    // Every outcome as on the physics before the speed-up.
    let text = std::fs::read_to_string(data("reference-outcomes-before.json")).unwrap();
    let before: Value = serde_json::from_str(&text).unwrap();
    let before = before["trials"].as_array().unwrap();
    assert_eq!(before.len(), cases.len());
    for ((case, trial), b) in cases.iter().zip(&trials).zip(before) {
        assert_eq!(b["name"].as_str(), Some(case.name.as_str()));
        let (was, is) = (b["outcome"].as_str().unwrap(), outcome(trial));
        if was != is {
            failures.push(format!("{}: {is}, before the speed-up {was}", case.name));
        }
    }
    // The set covers every outcome, or it proves nothing about the ones it lacks.
    for name in ["Success", "Jam", "Abort", "Timeout"] {
        assert!(
            outcomes.keys().any(|k| k.starts_with(name)),
            "no {name} in the reference set: {outcomes:?}"
        );
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
