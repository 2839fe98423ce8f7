//! Running Table I: every condition with every controller, each controller's task
//! settings, and the clearance and friction sweeps beyond the paper.

use std::time::Instant;

use host::controller::{FeedSchedule, InsertionSettings, SearchSettings};
use indicatif::{ProgressBar, ProgressStyle};
use shared::admittance::FeedLaw;
use shared::gmr::CellGmr;

use crate::cell::misalignment::{CONDITIONS, Condition, MisalignmentDraw};
use crate::cell::physics::sim::CellConfig;
use crate::cell::robot::RobotProfile;
use crate::experiment::trials::{self, CellTrial, Summary, misalignment};

use super::models::{CONTROLLERS, Models};
use super::{DemoError, DemoOptions, Error, INSERTION_DEPTH, TaskOverrides, capture_range};

/// The index in [`CONTROLLERS`] of the capped model on the derived feed (the sweeps'
/// controller and the one Figs. 12–13 show).
pub(super) const CAPPED: usize = 4;

/// Which feed a controller runs.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Feed {
    /// The paper's law ([`FeedLaw::default`]).
    Paper,
    /// The delay check's ([`Models::derived_feed`]).
    Derived,
    /// [`FeedSchedule::FAST`] over the paper's law.
    Scheduled,
}

/// Each controller's feed, in the order of [`CONTROLLERS`].
const FEEDS: [Feed; CONTROLLERS.len()] = [
    Feed::Paper,
    Feed::Derived,
    Feed::Derived,
    Feed::Paper,
    Feed::Derived,
    Feed::Derived,
    Feed::Scheduled,
    Feed::Derived,
];

/// The task settings of controller `index` in [`CONTROLLERS`]: its feed (a slower feed
/// stretches the timeout and the jam time in proportion, so that a jam is still
/// progress under the same fraction of the feed speed, 1 %, and the timeout the same
/// multiple of the nominal time, as `InsertionSettings::paper` sets for 10 mm/s), the
/// scheduled feed (20 mm/s below the contact zone, so the speed limit
/// goes to 30 mm/s), or the search.
fn task_settings(
    index: usize,
    derived: FeedLaw,
    task: TaskOverrides,
) -> impl Fn(&mut InsertionSettings) + Sync {
    move |s: &mut InsertionSettings| {
        task.apply(s);
        match FEEDS[index] {
            Feed::Paper => {}
            Feed::Derived => {
                let slower = f64::from(s.feed.feed_speed / derived.feed_speed).max(1.0);
                s.feed = derived;
                s.timeout *= slower;
                s.jam_time *= slower;
            }
            Feed::Scheduled => {
                s.schedule = Some(FeedSchedule::FAST);
                s.limits.linear_speed = 0.030;
            }
        }
        if index == CONTROLLERS.len() - 1 {
            s.search = Some(SearchSettings::CHAMFER_1MM);
        }
    }
}

/// The clearances (diametral, m) and friction coefficients the sweeps run.
pub const CLEARANCES: [f64; 5] = [0.0, 10e-6, 20e-6, 30e-6, 42e-6];
pub const FRICTIONS: [f64; 5] = [0.2, 0.4, 0.6, 0.8, 1.0];

/// One row of the table.
#[derive(Clone, Debug)]
pub struct Row {
    pub condition: Condition,
    pub controller: &'static str,
    pub summary: Summary,
    pub trials: Vec<CellTrial>,
}

/// One point of a sweep: condition (a), the capped model, one physical parameter changed.
#[derive(Clone, Debug)]
pub struct SweepPoint {
    /// "clearance" or "friction".
    pub parameter: &'static str,
    /// Diametral clearance in µm, or μ.
    pub value: f64,
    pub summary: Summary,
}

/// Runs `count` trials of `condition` with `gmr` in `cell`, the task settings changed
/// by `adjust`, on `jobs` threads, in index order.
#[allow(clippy::too_many_arguments)]
fn run_condition(
    gmr: &CellGmr,
    cell: CellConfig,
    robot: RobotProfile,
    draw: MisalignmentDraw,
    adjust: &(dyn Fn(&mut InsertionSettings) + Sync),
    condition: &Condition,
    seed: u64,
    count: u64,
    jobs: usize,
    bar: &ProgressBar,
) -> Result<Vec<CellTrial>, Error> {
    let results = host::parallel::parallel_map(count as usize, jobs, |k| {
        let m = misalignment(
            seed,
            k as u64,
            condition.offset_mm * 1e-3,
            condition.tilt_deg.to_radians(),
            draw,
        );
        let trial = trials::run(gmr, cell, robot, &m, adjust, None, Default::default())
            .map_err(|source| DemoError::Trial { index: k, source });
        bar.inc(1);
        trial
    })?;
    results.into_iter().collect()
}

/// Table I's rows and the sweeps' points, as [`run_all`] ran them.
pub(super) struct TableRun {
    pub(super) rows: Vec<Row>,
    pub(super) sweeps: Vec<SweepPoint>,
    /// Trials run.
    pub(super) total: u64,
    /// Wall time of the trials, s.
    pub(super) time: f64,
}

/// Runs Table I and the sweeps with a progress bar, saying what it runs.
pub(super) fn run_all(models: &Models, options: &DemoOptions) -> Result<TableRun, Error> {
    println!(
        "\n== insertion: {} trials per condition and controller, misalignment {}, robot {}, {} jobs",
        options.trials,
        options.cell.draw.name(),
        options.cell.robot.name(),
        options.jobs
    );
    let sweep_points = (CLEARANCES.len() + FRICTIONS.len()) as u64;
    let total = (CONDITIONS.len() * CONTROLLERS.len()) as u64 * options.trials
        + sweep_points * options.sweep_trials;
    let bar = trial_bar(options.progress, total);
    let trial_start = Instant::now();
    let rows = run_table(models, options, &bar)?;
    let sweeps = run_sweeps(models, options, &bar)?;
    bar.finish_and_clear();
    let trial_time = trial_start.elapsed().as_secs_f64();
    Ok(TableRun {
        rows,
        sweeps,
        total,
        time: trial_time,
    })
}

impl TaskOverrides {
    fn apply(&self, s: &mut InsertionSettings) {
        s.jam_time *= self.jam_time_scale;
        if let Some(limit) = self.force_limit {
            s.supervisor.max_force = limit;
        }
    }
}

/// A progress bar over `total` trials, hidden unless asked for.
pub(super) fn trial_bar(show: bool, total: u64) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    ProgressBar::new(total).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} trials, {elapsed} elapsed, {eta} left")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    )
}

/// Table I: every condition with every controller.
pub(super) fn run_table(
    models: &Models,
    options: &DemoOptions,
    bar: &ProgressBar,
) -> Result<Vec<Row>, Error> {
    let (cell, depth) = (&options.cell, INSERTION_DEPTH - options.depth_tolerance);
    let capture = capture_range(&cell.physics.geometry);
    let mut rows = Vec::new();
    for condition in cell.conditions {
        for (k, (controller, gmr)) in CONTROLLERS.iter().zip(&models.per_controller).enumerate() {
            let trials = run_condition(
                gmr,
                cell.physics,
                cell.robot,
                cell.draw,
                &task_settings(k, models.derived_feed, options.task),
                &condition,
                options.seed,
                options.trials,
                options.jobs,
                bar,
            )?;
            rows.push(Row {
                condition,
                controller,
                summary: Summary::of(&trials, depth, capture),
                trials,
            });
        }
    }
    Ok(rows)
}

/// Beyond the paper: condition (a) with the capped model across the H7/h7 band and
/// the plausible range of dry aluminium friction.
pub(super) fn run_sweeps(
    models: &Models,
    options: &DemoOptions,
    bar: &ProgressBar,
) -> Result<Vec<SweepPoint>, Error> {
    let mut sweeps = Vec::new();
    if options.sweep_trials == 0 {
        return Ok(sweeps);
    }
    let points = CLEARANCES
        .iter()
        .map(|&c| ("clearance", c * 1e6, c, None))
        .chain(
            FRICTIONS
                .iter()
                .map(|&mu| ("friction", mu, f64::NAN, Some(mu))),
        );
    let depth = INSERTION_DEPTH - options.depth_tolerance;
    for (parameter, value, clearance, friction) in points {
        let mut cell = options.cell.physics;
        if clearance.is_finite() {
            cell.geometry.peg_diameter = cell.geometry.hole_diameter - clearance;
        }
        if let Some(mu) = friction {
            cell.contact.friction = mu;
        }
        let trials = run_condition(
            &models.per_controller[CAPPED],
            cell,
            options.cell.robot,
            options.cell.draw,
            &task_settings(CAPPED, models.derived_feed, options.task),
            &options.cell.conditions[0],
            options.seed,
            options.sweep_trials,
            options.jobs,
            bar,
        )?;
        sweeps.push(SweepPoint {
            parameter,
            value,
            summary: Summary::of(&trials, depth, capture_range(&cell.geometry)),
        });
    }
    Ok(sweeps)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_settings() -> InsertionSettings {
        let start = nalgebra::Isometry3::identity();
        InsertionSettings::paper(start, 0.06, 2e-3, &start)
    }

    #[test]
    fn task_overrides_change_only_what_they_name_on_every_controller() {
        let derived = FeedLaw {
            feed_speed: 0.002,
            ..FeedLaw::default()
        };
        for k in 0..CONTROLLERS.len() {
            let (mut plain, mut changed) = (paper_settings(), paper_settings());
            task_settings(k, derived, TaskOverrides::default())(&mut plain);
            let task = TaskOverrides {
                jam_time_scale: 3.0,
                force_limit: Some(80.0),
            };
            task_settings(k, derived, task)(&mut changed);
            assert_eq!(changed.jam_time, 3.0 * plain.jam_time, "controller {k}");
            assert_eq!(changed.supervisor.max_force, 80.0);
            assert_eq!(
                plain.supervisor.max_force,
                paper_settings().supervisor.max_force
            );
            assert_eq!(changed.timeout, plain.timeout);
            assert_eq!(changed.feed, plain.feed);
        }
        assert_eq!(TaskOverrides::default().text(), "");
        let text = TaskOverrides {
            jam_time_scale: 3.0,
            force_limit: Some(80.0),
        }
        .text();
        assert!(
            text.contains("jam time ×3") && text.contains("force limit 80 N"),
            "{text}"
        );
    }
}
