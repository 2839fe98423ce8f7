//! `pegctl run`: insertions on a real cell, from a [`RunConfig`].
//!
//! ```text
//! check_model: load, verify, compile the model; Theorem 1 report printed; refused if it fails
//!              unless model.allow_unstable or --allow-unstable
//! open_sensor: the Mini45 on SocketCAN, bias from the file or taken at rest, the 1 kHz poller
//! run_trials:  settings checked, Stream Motion client bound, limit tables fetched, then per
//!              trial the reported flange checked against task.start_pose_mm_deg (if set),
//!              run_trial → <log dir>/trial-<n>.log and one line printed; between trials
//!              the retract back to trial 1's start pose; the run stops at the first abort
//! ```
//! [`run`] is `check_model` then `run_trials` with a sensor the caller opened, so a test
//! can pass the virtual cell's. Nothing is commanded before every check has passed, and
//! nothing after a fault (`run_trial` stops the robot and returns).

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use nalgebra::{Isometry3, Translation3, Vector3};
use shared::gmr::CellGmr;
use socketcan::CanSocket;

use super::config::RunConfig;
use super::guarded::Guarded;
use super::insertion::{Insertion, InsertionSettings, Outcome};
use super::poller::Poller;
use super::supervisor::{SensorFault, SetupError, StopReason};
use super::timing::CycleTiming;
use super::trial::{SampleSource, TrialReport, run_trial};
use crate::model::{ModelError, ModelFile};
use crate::sensor::{BiasFile, SensorError, SystemClock};
use crate::stream_motion::{Client, RobotFault};

/// What the command line adds to the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RunOptions {
    /// Trials to run (at least 1).
    pub trials: u32,
    /// `--allow-unstable`: run a model Theorem 1 does not show stable.
    pub allow_unstable: bool,
}

/// Why a run did not get to (or through) its trials.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The model file could not be loaded or compiled.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Theorem 1 or the delay-aware check is not shown to hold and no override was
    /// given.
    #[error(
        "{path}: {check} is not shown to hold; refusing to run it (set model.allow_unstable = true or pass --allow-unstable to override)"
    )]
    Unstable {
        /// The model file's path.
        path: String,
        /// Which check failed.
        check: &'static str,
    },
    /// The `[delay]` loop cannot be checked.
    #[error("[delay]: {0}")]
    Delay(#[from] crate::check::delay_check::DelayError),
    /// The sensor could not be opened, or its bias not loaded or taken.
    #[error("sensor: {0}")]
    Sensor(#[from] SensorError),
    /// The poller's thread would not start.
    #[error("sensor poller: cannot start its thread: {0}")]
    PollerThread(#[source] std::io::Error),
    /// The poller started but its first poll gave no sample.
    #[error("sensor poller: no first sample: {0}")]
    NoFirstSample(#[source] SensorFault),
    /// Zero trials asked for.
    #[error("settings: --trials must be at least 1")]
    NoTrials,
    /// The insertion settings made from the file are unusable.
    #[error("settings: {0}")]
    Settings(#[from] SetupError),
    /// The log folder could not be created.
    #[error("{path}: {source}")]
    LogDir {
        /// The log folder's path.
        path: String,
        /// Why it could not be created.
        #[source]
        source: std::io::Error,
    },
    /// A trial log of this run is there already.
    #[error("{path}: exists already; choose another log.dir or move the old logs")]
    LogExists {
        /// The existing log's path.
        path: String,
    },
    /// The client's socket could not be bound.
    #[error("robot at {address}: {source}")]
    Bind {
        /// The robot's configured address.
        address: String,
        /// Why the socket could not be bound.
        #[source]
        source: std::io::Error,
    },
    /// The robot did not give its limit tables.
    #[error("robot at {address}: limit tables: {source}")]
    LimitTables {
        /// The robot's configured address.
        address: String,
        /// Why the tables did not come.
        #[source]
        source: RobotFault,
    },
    /// The report could not be written to the output.
    #[error("output: {0}")]
    Output(#[from] std::io::Error),
}

/// A model that has passed (or been let past) the stability check.
pub struct CheckedModel {
    gmr: CellGmr,
    /// Whether Theorem 1 holds.
    pub stable: bool,
}

impl CheckedModel {
    /// The compiled model.
    pub fn gmr(&self) -> &CellGmr {
        &self.gmr
    }
}

/// What the trials did.
#[derive(Debug, Default)]
pub struct RunSummary {
    /// One report per trial run, in order.
    pub trials: Vec<TrialReport>,
    /// The retract after trial `n` was stopped, and why.
    pub retract_abort: Option<(u32, StopReason)>,
}

impl RunSummary {
    /// True if a trial, or a retract between trials, ended in an abort.
    pub fn aborted(&self) -> bool {
        self.retract_abort.is_some()
            || self
                .trials
                .iter()
                .any(|t| matches!(t.outcome, Outcome::Abort(_)))
    }

    /// Every trial's cycle timing together (`None` before any trial ran).
    pub fn timing(&self) -> Option<CycleTiming> {
        let (first, rest) = self.trials.split_first()?;
        let mut all = first.timing.clone();
        for t in rest {
            all.merge(&t.timing);
        }
        Some(all)
    }

    /// The signal that stopped the run, if one did (a trial or a retract).
    pub fn interrupted(&self) -> Option<super::interrupt::Interrupt> {
        let mut reasons = self
            .trials
            .iter()
            .filter_map(|t| match &t.outcome {
                Outcome::Abort(reason) => Some(reason),
                _ => None,
            })
            .chain(self.retract_abort.as_ref().map(|(_, reason)| reason));
        reasons.find_map(|reason| match reason {
            StopReason::Interrupted(signal) => Some(*signal),
            _ => None,
        })
    }
}

/// Loads the configured model, prints its Theorem 1 report, and refuses it if the
/// theorem is not shown to hold, unless the file or `allow_unstable` overrides.
pub fn check_model(
    config: &RunConfig,
    allow_unstable: bool,
    out: &mut dyn Write,
) -> Result<CheckedModel, RunError> {
    let path = &config.model.path;
    let file = ModelFile::load(path)?;
    let gmr = file.compile(path)?;
    writeln!(
        out,
        "model {}: K = {} components, checksum {} verified",
        path.display(),
        gmr.len(),
        file.checksum
    )?;
    writeln!(out, "provenance: {}", file.provenance)?;
    let feed = config.checked_feed();
    let (report, text) = crate::check::report::stability(&gmr, &feed, &config.stability());
    write!(out, "{text}")?;
    let (delay, text) = crate::check::report::delay(&gmr, &feed, &config.delay()?)?;
    write!(out, "{text}")?;
    let failed = match (report.holds(), delay.holds()) {
        (true, true) => None,
        (false, _) => Some("Theorem 1"),
        (true, false) => Some("the delay-aware check of the robot's loop"),
    };
    let stable = failed.is_none();
    if let Some(check) = failed {
        if !(allow_unstable || config.model.allow_unstable) {
            return Err(RunError::Unstable {
                path: path.display().to_string(),
                check,
            });
        }
        let by = if allow_unstable {
            "--allow-unstable"
        } else {
            "model.allow_unstable = true"
        };
        writeln!(
            out,
            "WARNING: running a model {} does not show stable ({by})",
            failed.unwrap_or_default()
        )?;
    }
    Ok(CheckedModel { gmr, stable })
}

/// Opens the configured Mini45 on SocketCAN, sets its bias (from the bias file, or
/// taken now: the peg must be free of contact) and starts the 1 kHz poller.
pub fn open_sensor(
    config: &RunConfig,
    out: &mut dyn Write,
) -> Result<Poller<CanSocket, SystemClock>, RunError> {
    let s = &config.sensor;
    let mut session = crate::sensor::open(&s.interface, s.base_id, s.timeout_us)?;
    let serial = session.info().serial_str().to_string();
    match &s.bias_file {
        Some(path) => {
            session.set_bias(BiasFile::load(path, &serial)?.gauges);
            writeln!(
                out,
                "sensor {serial} on {}: bias from {}",
                s.interface,
                path.display()
            )?;
        }
        None => {
            let bias = session
                .take_bias(s.bias_samples)
                .map_err(SensorError::from)?;
            writeln!(
                out,
                "sensor {serial} on {}: bias {bias:?} from {} samples at rest",
                s.interface, s.bias_samples
            )?;
        }
    }
    let mut poller =
        Poller::start(session, config.poll_period()).map_err(RunError::PollerThread)?;
    if let Err(fault) = poller.first(Duration::from_millis(100)) {
        return Err(RunError::NoFirstSample(fault));
    }
    Ok(poller)
}

/// The log of trial `n` (from 1).
pub fn trial_log(config: &RunConfig, n: u32) -> PathBuf {
    config.log.dir.join(format!("trial-{n}.log"))
}

/// Binds the robot, fetches its limit tables and runs the trials, one line each.
/// Stops after the first abort (the robot is stopped; someone should look).
pub fn run_trials(
    config: &RunConfig,
    model: &CheckedModel,
    sensor: &mut dyn SampleSource,
    trials: u32,
    out: &mut dyn Write,
) -> Result<RunSummary, RunError> {
    if trials == 0 {
        return Err(RunError::NoTrials);
    }
    let settings = config.insertion_settings();
    // Every setting the controller checks, before anything connects.
    Insertion::new(model.gmr.clone(), settings, &Isometry3::identity())?;
    let dir = &config.log.dir;
    std::fs::create_dir_all(dir).map_err(|source| RunError::LogDir {
        path: dir.display().to_string(),
        source,
    })?;
    if let Some(taken) = (1..=trials)
        .map(|n| trial_log(config, n))
        .find(|p| p.exists())
    {
        return Err(RunError::LogExists {
            path: taken.display().to_string(),
        });
    }
    let mut client = connect(config)?;
    let mut summary = RunSummary::default();
    let mut home = None;
    let start_pose = config.start_pose();
    for n in 1..=trials {
        if let Some(start) = home.filter(|_| n > 1) {
            match retract(&mut client, sensor, &settings, &start) {
                Ok(seconds) => writeln!(out, "retract: back at the start pose in {seconds:.2} s")?,
                Err(reason) => {
                    writeln!(
                        out,
                        "retract after trial {}: abort ({reason}); stopping",
                        n - 1
                    )?;
                    summary.retract_abort = Some((n - 1, reason));
                    break;
                }
            }
        }
        let log = trial_log(config, n);
        let report = run_trial(
            &mut client,
            sensor,
            |flange| {
                if let Some(start) = &start_pose {
                    start.check(flange)?;
                }
                home.get_or_insert(*flange);
                Insertion::new(model.gmr.clone(), settings, flange)
            },
            &format!("trial-{n}"),
            Some(&log),
        );
        writeln!(out, "{}", describe(n, &report, &log))?;
        if let Some(e) = &report.log_error {
            writeln!(out, "  log incomplete: {e}")?;
        }
        let aborted = matches!(report.outcome, Outcome::Abort(_));
        summary.trials.push(report);
        if aborted {
            if n < trials {
                writeln!(
                    out,
                    "stopping after the abort: {} trials not run",
                    trials - n
                )?;
            }
            break;
        }
    }
    if let Some(timing) = summary.timing() {
        writeln!(out, "{}", timing.summary())?;
    }
    Ok(summary)
}

/// Binds the Stream Motion client to the configured robot and fetches its limit tables
/// (the client checks every command against them).
pub fn connect(config: &RunConfig) -> Result<Client, RunError> {
    let address = || config.robot.address.to_string();
    let mut client = Client::bind(config.client_config()).map_err(|source| RunError::Bind {
        address: address(),
        source,
    })?;
    client
        .fetch_limits()
        .map_err(|source| RunError::LimitTables {
            address: address(),
            source,
        })?;
    Ok(client)
}

/// Back to `start` (trial 1's start flange pose) after a trial that did not abort: out
/// of the hole along the peg's own axis to the start height, then to the start pose, both
/// jerk-limited straight lines within the configured limits, every cycle supervised as in
/// a trial (sensor sample, tip load, workspace). Returns the time it took, s.
fn retract(
    client: &mut Client,
    sensor: &mut dyn SampleSource,
    settings: &InsertionSettings,
    start: &Isometry3<f64>,
) -> Result<f64, StopReason> {
    let mut guarded = Guarded::start(client, sensor, settings)?;
    let here = guarded.reported();
    let tip_in_flange = settings.tip_in_flange();
    let (tip, start_tip) = (here * tip_in_flange, start * tip_in_flange);
    // The tip's z points up the peg; the insertion went down the start tip's z.
    let rise = (start_tip.translation.vector - tip.translation.vector)
        .dot(&(start_tip.rotation * Vector3::z()))
        .max(0.0);
    let out_of_hole = Translation3::from(tip.rotation * Vector3::z() * rise) * here;
    let mut poses = guarded.line(&here, &out_of_hole);
    poses.extend(guarded.line(&out_of_hole, start));
    let Some((last, before)) = poses.split_last() else {
        return guarded.finish(&here).map(|()| 0.0);
    };
    guarded.follow(before, |_| {})?;
    guarded.finish(last)?;
    Ok(poses.len() as f64 * settings.cycle)
}

/// `check_model`, then `run_trials` on `sensor`.
pub fn run(
    config: &RunConfig,
    options: &RunOptions,
    sensor: &mut dyn SampleSource,
    out: &mut dyn Write,
) -> Result<RunSummary, RunError> {
    let model = check_model(config, options.allow_unstable, out)?;
    run_trials(config, &model, sensor, options.trials, out)
}

/// One trial as one line.
fn describe(n: u32, r: &TrialReport, log: &std::path::Path) -> String {
    let outcome = match &r.outcome {
        Outcome::Abort(reason) => format!("abort ({reason})"),
        other => other.name().to_string(),
    };
    let depth = if r.measured_depth.is_finite() {
        format!(
            "{:.2} mm (commanded {:.2} mm)",
            r.measured_depth * 1e3,
            r.depth * 1e3
        )
    } else {
        "–".into()
    };
    let contact = if r.contact.cycles > 0 {
        format!(
            "contact |F| mean {:.2} N, peak {:.1} N",
            r.contact.mean_force(),
            r.contact.peak_force
        )
    } else {
        "no contact".into()
    };
    format!(
        "trial {n}: {outcome} after {:.2} s, depth {depth}, {contact}; {}",
        r.duration,
        log.display()
    )
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    /// `cell.toml`'s example with the model at `model` and `allow_unstable` as given.
    fn config(model: &Path, allow_unstable: bool) -> RunConfig {
        let text = include_str!("../../examples/cell.toml")
            .replace(
                "path = \"model.json\"",
                &format!("path = {:?}", model.display().to_string()),
            )
            .replace(
                "allow_unstable = false",
                &format!("allow_unstable = {allow_unstable}"),
            );
        RunConfig::parse(&text, Path::new("/"), "cell.toml").expect("valid")
    }

    #[test]
    fn the_files_allow_unstable_lets_a_failing_model_past_with_a_warning() {
        // The synthetic model with every damper's sign flipped (the cross-covariance
        // negated: still positive definite, but each A^i now pushes into the contact).
        let flipped: Vec<_> = crate::model::synthetic_mixture(1)
            .into_iter()
            .map(|mut g| {
                for i in 0..6 {
                    for j in 6..g.mean.len() {
                        g.covariance[i][j] = -g.covariance[i][j];
                        g.covariance[j][i] = -g.covariance[j][i];
                    }
                }
                g
            })
            .collect();
        let dir = std::env::temp_dir().join(format!("run-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("unstable.json");
        ModelFile::new("unstable", flipped)
            .save(&path)
            .expect("saved");

        let mut out = Vec::new();
        let refused = check_model(&config(&path, false), false, &mut out);
        assert!(matches!(refused, Err(RunError::Unstable { .. })));
        let text = String::from_utf8_lossy(&out).into_owned();
        assert!(text.contains("(15)") && text.contains("FAILS"), "{text}");

        let mut out = Vec::new();
        let allowed = check_model(&config(&path, true), false, &mut out).expect("let past");
        assert!(!allowed.stable);
        let text = String::from_utf8_lossy(&out).into_owned();
        assert!(
            text.contains("WARNING") && text.contains("model.allow_unstable"),
            "{text}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_model_theorem_1_passes_is_refused_when_the_delayed_loop_cannot_run_it() {
        let dir = std::env::temp_dir().join(format!("run-delay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let damper = |mm_s_per_n: f64| {
            let mut a = nalgebra::SMatrix::<f64, 4, 6>::zeros();
            a[(0, 0)] = mm_s_per_n * 1e-3;
            a[(1, 1)] = mm_s_per_n * 1e-3;
            vec![shared::gmr::JointGaussian::constant_admittance(&a)]
        };
        let path = dir.join("model.json");
        // 2 mm/s/N yields (Theorem 1 holds) but rings on Stream Motion against the
        // stiff chain; 1 µm/s/N is under the example file's derived cap.
        ModelFile::new("steep", damper(2.0))
            .save(&path)
            .expect("saved");
        let mut out = Vec::new();
        match check_model(&config(&path, false), false, &mut out) {
            Err(RunError::Unstable { check, .. }) => assert!(check.contains("delay"), "{check}"),
            other => panic!(
                "not refused by the delay check: {:?}",
                other.map(|m| m.stable)
            ),
        }
        let text = String::from_utf8_lossy(&out).into_owned();
        assert!(
            text.contains("verdict: STABLE") && text.contains("UNSTABLE"),
            "{text}"
        );
        // The example's feed is the paper's 10 mm/s, which the feed row refuses on a
        // stiff chain (and says which speed it allows): the same refusal, by the feed.
        ModelFile::new("gentle", damper(1e-3))
            .save(&path)
            .expect("saved");
        let mut out = Vec::new();
        let refused = check_model(&config(&path, false), false, &mut out);
        assert!(matches!(refused, Err(RunError::Unstable { .. })));
        let text = String::from_utf8_lossy(&out).into_owned();
        assert!(
            text.contains("feed row") && text.contains("must be at most"),
            "{text}"
        );
        // At 0.02 mm/s (under the derived feed on this loop) the gentle model runs.
        let mut slow = config(&path, false);
        slow.feed.speed_mm_s = 0.02;
        let checked = check_model(&slow, false, &mut Vec::new()).expect("runs");
        assert!(checked.stable);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
