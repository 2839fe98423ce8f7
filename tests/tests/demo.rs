//! `pegctl demo` reduced (few demonstrations, one trial per row): the whole pipeline
//! end to end — simulated demonstrations through the recorder's logs, learning,
//! stability, and insertions over real loopback UDP with the virtual Mini45 read
//! through the CAN driver — and the report it writes, on the default cell (`paper`,
//! calibrated on the paper's Figs. 12–13: its trials take seconds).

use tools::cell::misalignment::CONDITIONS;
use tools::experiment::demo::models::CONTROLLERS;
use tools::experiment::demo::{DemoOptions, run};

#[test]
fn a_reduced_demo_runs_end_to_end_and_writes_its_report() {
    let out = std::env::temp_dir().join(format!("demo-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let options = DemoOptions {
        trials: 1,
        // 15: three validate K. With 8 one did, K = 2 won on its error alone, and that
        // model jammed the (1.2, −0.8) mm start below (measured, issue 25).
        demos: 15,
        held_out: 2,
        k_curve: vec![1, 2],
        progress: false,
        out: out.clone(),
        ..DemoOptions::default()
    };
    let report = run(&options).expect("the pipeline runs");
    assert_eq!(report.rows.len(), CONDITIONS.len() * CONTROLLERS.len());
    for row in &report.rows {
        assert_eq!(row.summary.trials, 1);
        let t = &row.trials[0];
        // Every trial ran on the robot and ended for a stated reason; a success is one.
        assert!(t.report.cycles > 10 && t.robot_commands >= t.report.cycles);
        if t.report.outcome == host::controller::Outcome::Success {
            assert!(t.report.depth >= 20e-3);
            assert!(
                t.true_depth > 18e-3,
                "the peg is really in: {}",
                t.true_depth
            );
        } else {
            assert_eq!(row.summary.failures.values().sum::<usize>(), 1);
        }
    }
    for f in [
        "table1.md",
        "table1.json",
        "fig10.png",
        "success.png",
        "success-tilt.png",
    ] {
        let path = out.join(f);
        assert!(
            std::fs::metadata(&path)
                .map(|m| m.len() > 100)
                .unwrap_or(false),
            "{} written",
            path.display()
        );
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table1.json")).expect("reads"))
            .expect("valid JSON");
    assert_eq!(
        json["rows"].as_array().map(Vec::len),
        Some(CONDITIONS.len() * CONTROLLERS.len())
    );
    assert!(report.markdown.contains("**the paper**"));
    // What the table measures is stated: the cell, the profile, the draw, the capture
    // range (both chamfers: 2.015 mm), success on the true depth.
    for said in [
        "Cell: compiled-in defaults (tools/cells/paper.toml)",
        "Robot profile: paper (velocity PI at torque level, 1 ms)",
        "Misalignment draw: per-axis",
        "(a) ±1 mm, ±1° per axis",
        "Capture range 2.015 mm radial",
        "true depth from the physics at least 19.5 mm",
        "| in capture % |",
        "| ctl. % |",
        "Feeds: the paper's 10 mm/s stopping at 20 N",
    ] {
        assert!(
            report.markdown.contains(said),
            "{said} in\n{}",
            report.markdown
        );
    }
    let depth = tools::experiment::demo::INSERTION_DEPTH - options.depth_tolerance;
    for (row, j) in report
        .rows
        .iter()
        .zip(json["rows"].as_array().into_iter().flatten())
    {
        let s = &row.summary;
        assert_eq!(
            s.successes,
            row.trials.iter().filter(|t| t.inserted(depth)).count()
        );
        assert!(s.successes <= s.controller_successes);
        assert_eq!(j["successes"].as_u64(), Some(s.successes as u64));
        assert_eq!(
            j["controller_successes"].as_u64(),
            Some(s.controller_successes as u64)
        );
        assert_eq!(
            j["starts_in_capture"].as_u64(),
            Some(s.starts_in_capture as u64)
        );
        assert_eq!(j["per_trial"].as_array().map(Vec::len), Some(1));
        assert!(j["per_trial"][0]["true_depth_mm"].is_f64());
    }
    assert_eq!(json["misalignment_draw"], "per-axis");
    assert_eq!(
        json["capture_range_mm"].as_f64().map(|c| (c * 1e3).round()),
        Some(2015.0)
    );
    assert_eq!(json["success_true_depth_mm"].as_f64(), Some(19.5));
    for name in ["model.json", "model-capped.json", "model-single.json"] {
        let path = out.join(name);
        let gmr = host::model::ModelFile::load(&path)
            .and_then(|m| m.compile(&path))
            .expect("a model the cell can run");
        let (stability, _) = host::check::report::stability(
            &gmr,
            &shared::admittance::FeedLaw::default(),
            &host::check::report::StabilitySettings::default(),
        );
        assert!(stability.holds(), "{name} passes Theorem 1");
    }
    // What any working controller must do, whatever its table: starts inside the
    // capture range at ≤ 0.2° go in, with the learned model as the cell runs it
    // (capped) and with the constant admittance. A controller that fails every trial
    // passed the table's assertions above; it fails here (checked by hand: with
    // `Insertion::judge` asking for 1 m of depth, the first start jams).
    let cell = tools::cell::cell_file::VirtualCell::shipped("paper").expect("the shipped cell");
    let mm = 1e-3;
    let deg = 1f64.to_radians();
    let starts = [
        ([0.5 * mm, 0.0], [0.0, 0.2 * deg]),
        ([0.0, -0.8 * mm], [-0.2 * deg, 0.0]),
        ([-0.6 * mm, 0.6 * mm], [0.15 * deg, -0.15 * deg]),
        ([1.2 * mm, -0.8 * mm], [0.1 * deg, 0.1 * deg]),
    ];
    for name in ["model-capped.json", "model-single.json"] {
        let path = out.join(name);
        let gmr = host::model::ModelFile::load(&path)
            .and_then(|m| m.compile(&path))
            .expect("a model the cell can run");
        for (offset, tilt) in starts {
            let start = tools::cell::misalignment::Misalignment { offset, tilt };
            let t = tools::experiment::calibration::trial(&gmr, &cell, &start, Default::default())
                .expect("the cell starts");
            assert!(
                t.report.outcome == host::controller::Outcome::Success && t.true_depth > 19.5e-3,
                "{name} from {start:?}: {:?}, true depth {:.2} mm",
                t.report.outcome,
                t.true_depth * 1e3
            );
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}
