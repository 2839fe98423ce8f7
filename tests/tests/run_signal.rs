//! `pegctl run` signalled mid-trial: SIGINT, through the handler `pegctl run` installs
//! (`host::controller::interrupt`), must stop the robot, finish the trial log with an
//! `End` record saying why, start no further trial, and give the exit status 130. Its
//! own test binary: a signal is process-wide, and would stop the other run tests'
//! trials too.

use std::cell::Cell as Counter;
use std::time::{Duration, Instant};

use host::controller::interrupt;
use host::controller::{Outcome, SampleSource, SensorFault, SensorSample, StopReason};
use host::record::Record;
use integration::run_cell::{cell_folder, damper, run_with, virtual_cell};
use tools::devices::virtual_fanuc::Phase;

/// A sensor that raises SIGINT in this process when asked for its `at`-th sample.
struct RaisesAt<'a, S> {
    inner: &'a mut S,
    at: u64,
    asked: &'a Counter<u64>,
}

impl<S: SampleSource> SampleSource for RaisesAt<'_, S> {
    fn newest(&mut self) -> Result<SensorSample, SensorFault> {
        self.asked.set(self.asked.get() + 1);
        if self.asked.get() == self.at {
            signal_hook::low_level::raise(signal_hook::consts::SIGINT).expect("raise SIGINT");
        }
        self.inner.newest()
    }
}

#[test]
fn sigint_mid_trial_stops_the_robot_finishes_the_log_and_runs_nothing_more() {
    interrupt::install().expect("the handler installs");
    let mut cell = virtual_cell();
    let (dir, config) = cell_folder("sigint", &cell, damper(2.0));
    let asked = Counter::new(0);
    // Cycle 100 of the first trial (0.8 s in: past the approach, before 20 mm).
    let mut sensor = RaisesAt {
        inner: &mut cell.sensor,
        at: 100,
        asked: &asked,
    };
    let (result, out) = run_with(&config, &mut sensor, false, 3);
    let summary = result.unwrap_or_else(|e| panic!("{e}\n{out}"));
    assert_eq!(summary.trials.len(), 1, "no trial after the signal: {out}");
    let trial = &summary.trials[0];
    match trial.outcome {
        Outcome::Abort(StopReason::Interrupted(signal)) => {
            assert_eq!(
                (signal.to_string().as_str(), signal.exit_status()),
                ("SIGINT", 130)
            );
        }
        ref other => panic!("expected the interrupt, got {other:?}\n{out}"),
    }
    // The cycle the signal arrived in completes; the next one sends nothing and asks
    // the sensor for nothing.
    assert_eq!(asked.get(), 100, "{out}");
    assert_eq!(trial.cycles, 100, "{out}");
    assert!(trial.depth > 0.0 && trial.depth < 20e-3, "{out}");
    assert_eq!(summary.interrupted().map(|s| s.exit_status()), Some(130));
    assert!(
        out.contains("abort (stopped by SIGINT)") && out.contains("stopping after the abort"),
        "{out}"
    );
    // The robot got the stop: its session ended.
    let deadline = Instant::now() + Duration::from_secs(2);
    while cell.server.robot().phase() != Phase::Idle {
        assert!(Instant::now() < deadline, "the robot is still streaming");
        std::thread::sleep(Duration::from_millis(5));
    }
    // The log is complete and says why it ended.
    let log = dir.join("trials").join("trial-1.log");
    let read = host::record::read_log(&log).expect("the trial log reads back");
    assert!(read.report.is_clean(), "{}", read.report.summary());
    match read.records.last() {
        Some(Record::End { summary, .. }) => {
            assert!(summary.starts_with("abort: stopped by SIGINT"), "{summary}")
        }
        other => panic!("the log ends with {other:?}"),
    }
    assert!(!dir.join("trials").join("trial-2.log").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
