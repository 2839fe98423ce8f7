//! The whole pipeline in the virtual cell, as a library (`pegctl demo` runs it through
//! the `pegctl-demo` binary; `tests/tests/demo.rs` runs a reduced one): simulated
//! human demonstrations → processing → fit (K by validation) → stability report → insertion
//! trials through the virtual FANUC (Stream Motion over loopback UDP, lock-step) and
//! the virtual Mini45 (the CAN driver on an in-process bus), with the controller
//! `pegctl run` runs. Table I's four conditions beside the paper's figures, with
//! baselines in the same run, and the figures. docs/controller.md explains the results.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use host::capping::hold_to_check;
use host::controller::{FeedSchedule, InsertionSettings, SearchSettings};
use host::loop_settings::LoopSettings;
use host::model::ModelFile;
use host::plot::{Series, panels};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::SMatrix;
use shared::admittance::FeedLaw;
use shared::gmr::{CellGmr, JointGaussian};

use crate::cell::cell_file::VirtualCell;
use crate::cell::misalignment::MisalignmentDraw;
use crate::cell::physics::geometry::Geometry;
use crate::cell::physics::sim::CellConfig;
use crate::cell::robot::RobotProfile;
use crate::experiment::teach::{Taught, TeachOptions, learn_options, teach};
use crate::experiment::trials::{self, CellTrial, Summary, misalignment};

/// Why the demo stopped.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// Teaching.
    #[error("teaching: {0}")]
    Teach(#[from] crate::experiment::teach::TeachError),
    /// The learning chain (the pooled one-component fit).
    #[error(transparent)]
    Chain(#[from] host::teach::TeachError),
    /// A model the demo derives (baselines, caps).
    #[error("deriving a model: {0}")]
    Derive(#[from] host::learn::joint::FitError),
    /// A model the demo compiles.
    #[error("compiling a model: {0}")]
    Compile(#[from] shared::gmr::CompileError),
    /// A model file.
    #[error(transparent)]
    Model(#[from] host::model::ModelError),
    /// A model fails Theorem 1, so the demo will not run it.
    #[error("{0}: refusing to run it")]
    Unstable(String),
    /// A trial could not be set up.
    #[error("trial {index}: {source}")]
    Trial {
        /// The trial's index in its condition.
        index: usize,
        /// Why.
        source: crate::experiment::trials::CellError,
    },
    /// A trial worker panicked.
    #[error(transparent)]
    Worker(#[from] host::parallel::WorkerPanicked),
    /// Writing the table.
    #[error("writing the results: {0}")]
    Io(#[from] std::io::Error),
    /// Encoding `table1.json`.
    #[error("encoding table1.json: {0}")]
    Json(#[from] serde_json::Error),
    /// The delay-aware check of the run's loop.
    #[error("the delay check: {0}")]
    Delay(#[from] host::delay_check::DelayError),
    /// A model could not be held to the loop's check.
    #[error(transparent)]
    Cap(#[from] host::capping::CapError),
    /// Drawing a figure.
    #[error("drawing {}: {reason}", path.display())]
    Plot {
        /// The figure.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

type Error = DemoError;

fn plot_error(path: &Path) -> impl FnOnce(String) -> DemoError + '_ {
    move |reason| DemoError::Plot {
        path: path.to_path_buf(),
        reason,
    }
}

/// What to run.
#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// Seed of the whole run (demonstrations, fit, misalignments).
    pub seed: u64,
    /// Trials per condition and controller.
    pub trials: u64,
    /// Demonstrations to learn from.
    pub demos: u64,
    /// Held-out demonstrations for the prediction error.
    pub held_out: u64,
    /// The K values whose held-out error and BIC teaching reports beside its fit.
    pub k_curve: Vec<usize>,
    /// Trials run at once.
    pub jobs: usize,
    /// Gain margin the capped models keep in the delay-aware check of the run's own
    /// loop (2: 6 dB; `host::delay_check`).
    pub gain_margin: f64,
    /// Trials per point of the clearance and friction sweeps (0: no sweeps).
    pub sweep_trials: u64,
    /// Output folder.
    pub out: PathBuf,
    /// Draw a progress bar (on a terminal).
    pub progress: bool,
    /// The virtual cell: physics, robot profile, misalignment draws.
    pub cell: VirtualCell,
    /// Where the cell came from, as the run prints it.
    pub cell_source: String,
    /// How far short of the insertion depth the true depth may end, m.
    pub depth_tolerance: f64,
    /// The task's safety and jam settings, changed for a sweep (none by default).
    pub task: TaskOverrides,
}

/// Changes to the task settings every controller runs with, for sweeping the assumed
/// ones (docs/physics.md): the default changes nothing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskOverrides {
    /// Multiplies every controller's jam time (the time the depth may grow by less
    /// than the jam progress before the trial ends as a jam).
    pub jam_time_scale: f64,
    /// Replaces the supervisor's tip force limit, N.
    pub force_limit: Option<f32>,
}

impl Default for TaskOverrides {
    fn default() -> Self {
        Self {
            jam_time_scale: 1.0,
            force_limit: None,
        }
    }
}

impl TaskOverrides {
    fn apply(&self, s: &mut InsertionSettings) {
        s.jam_time *= self.jam_time_scale;
        if let Some(limit) = self.force_limit {
            s.supervisor.max_force = limit;
        }
    }

    /// What the header says of them ("" when none).
    fn text(&self) -> String {
        let mut parts = Vec::new();
        if self.jam_time_scale != 1.0 {
            parts.push(format!("jam time ×{}", self.jam_time_scale));
        }
        if let Some(limit) = self.force_limit {
            parts.push(format!("force limit {limit} N"));
        }
        match parts.is_empty() {
            true => String::new(),
            false => format!(
                "Task changed from the paper's settings: {}.\n",
                parts.join(", ")
            ),
        }
    }
}

impl Default for DemoOptions {
    fn default() -> Self {
        Self {
            seed: 1,
            // On the sourced stiff chain an insertion at the derived feed lasts 2–6
            // simulated minutes: the j519 run takes 14 minutes at 2 trials a row on 2
            // jobs (five conditions, eight controllers; docs/controller.md).
            trials: 4,
            demos: 50,
            held_out: 10,
            k_curve: crate::experiment::teach::K_CURVE.to_vec(),
            jobs: 2,
            gain_margin: 2.0,
            sweep_trials: 0,
            out: PathBuf::from("out/demo"),
            progress: true,
            cell: VirtualCell::compiled(default_robot()),
            cell_source: "compiled-in defaults (tools/cells/paper.toml)".into(),
            depth_tolerance: DEPTH_TOLERANCE,
            task: TaskOverrides::default(),
        }
    }
}

/// The robot profile `pegctl demo` runs without `--robot` or `--cell`: the loop the
/// paper's Theorem 1 models, on the cell calibrated on the paper's own trial.
pub fn default_robot() -> RobotProfile {
    RobotProfile::paper()
}

/// The depth the trials insert to, m (`InsertionSettings::paper`: [P] "the insertion
/// depth is 20mm").
pub const INSERTION_DEPTH: f64 = 20e-3;

/// How far short of [`INSERTION_DEPTH`] the true depth may end in a success, m.
pub const DEPTH_TOLERANCE: f64 = 0.5e-3;

/// The radial start offset from which the chamfers guide the peg in, m: hole chamfer +
/// peg chamfer + half the diametral clearance.
pub fn capture_range(g: &Geometry) -> f64 {
    g.hole_chamfer + g.peg_chamfer + g.clearance() / 2.0
}

pub use crate::cell::misalignment::{CONDITIONS, Condition};

/// The controllers every condition runs, in the table's order. Two run the paper's
/// feed law as the paper ran it (10 mm/s, stopping at 20 N): the feed alone and the
/// model as learned. The others run the feed the delay check derives for the run's
/// loop (`host::delay_check::derived_feed`: the paper's stop force, the speed lowered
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

/// The index in [`CONTROLLERS`] of the capped model on the derived feed (the sweeps'
/// controller and the one Figs. 12–13 show).
const CAPPED: usize = 4;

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

/// What the demo produced.
pub struct DemoReport {
    pub rows: Vec<Row>,
    pub sweeps: Vec<SweepPoint>,
    /// The table in Markdown, the paper's rows last.
    pub markdown: String,
    /// Wall time of teaching and of the trials, s.
    pub teach_time: f64,
    pub trial_time: f64,
    /// Files written.
    pub files: Vec<PathBuf>,
}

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

/// Writes a model file and compiles it, refusing one that fails Theorem 1.
fn save(path: &Path, provenance: &str, mixture: Vec<JointGaussian>) -> Result<CellGmr, Error> {
    let model = ModelFile::new(provenance, mixture);
    model.save(path)?;
    let gmr = model.compile(path)?;
    let (report, _) = host::report::stability(
        &gmr,
        &shared::admittance::FeedLaw::default(),
        &host::report::StabilitySettings::default(),
    );
    if !report.holds() {
        return Err(DemoError::Unstable(format!(
            "{}: fails Theorem 1",
            path.display()
        )));
    }
    Ok(gmr)
}

/// What the table is for and how it judges, printed above it: the cell, the robot
/// profile, the draw with each condition's bounds, the capture range and the success
/// criterion.
fn header(options: &DemoOptions, derived_feed: &FeedLaw, components: usize) -> String {
    let cell = &options.cell;
    let g = &cell.physics.geometry;
    let mut md = String::new();
    let _ = writeln!(md, "Cell: {}.", options.cell_source);
    md.push_str(&options.task.text());
    let paper = FeedLaw::default();
    let _ = writeln!(
        md,
        "Feeds: the paper's {} mm/s stopping at {} N ({:.4} mm/s/N); derived, {:.3} mm/s stopping at {} N \
         ({:.4} mm/s/N: the delay check's feed row at gain margin {}).",
        paper.feed_speed * 1e3,
        paper.stop_force,
        paper.admittance() * 1e3,
        derived_feed.feed_speed * 1e3,
        derived_feed.stop_force,
        derived_feed.admittance() * 1e3,
        options.gain_margin
    );
    let _ = writeln!(
        md,
        "Learned models: K = {components}, the K curve's lowest validation error (every fifth demonstration validating)."
    );
    let chain = cell.physics.joint.behind(&cell.physics.structure);
    let _ = writeln!(
        md,
        "Robot profile: {}; motor side to peg (the arm's structure, the sensor and the peg in series) {:.3e} N/m lateral, {:.3e} N/m axial, {:.3e} N·m/rad tilt, damping ratio {}.",
        cell.robot.name(),
        chain.lateral,
        chain.axial,
        chain.tilt,
        chain.damping_ratio
    );
    let bounds = cell
        .conditions
        .iter()
        .map(|c| {
            format!(
                "{} {}",
                c.name,
                cell.draw.bounds_text(c.offset_mm, c.tilt_deg)
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    let how = match cell.draw {
        MisalignmentDraw::PerAxis => {
            "x and y offsets each uniform on ±r, tilts about x and y each uniform on ±t"
        }
        MisalignmentDraw::Radial => {
            "offset uniform over the disc of radius r, the peg's axis uniform over the cone of half-angle t"
        }
    };
    let _ = writeln!(
        md,
        "Misalignment draw: {} ({how}): {bounds}.",
        cell.draw.name()
    );
    let _ = writeln!(
        md,
        "Capture range {:.3} mm radial (hole chamfer {:.3} + peg chamfer {:.3} + half the clearance {:.3} mm); \
         \"in capture\" is the share of this condition's starts within it (the draw's own share in brackets).",
        capture_range(g) * 1e3,
        g.hole_chamfer * 1e3,
        g.peg_chamfer * 1e3,
        g.clearance() / 2.0 * 1e3,
    );
    let _ = writeln!(
        md,
        "Success: the controller's success with the peg's true depth from the physics at least {:.1} mm \
         ({:.0} mm less {:.1} mm); \"ctl. %\" is the controller's own verdict, on the depth the robot reports.\n",
        (INSERTION_DEPTH - options.depth_tolerance) * 1e3,
        INSERTION_DEPTH * 1e3,
        options.depth_tolerance * 1e3,
    );
    md
}

/// The table: our rows, then the paper's, and the largest depth gap.
fn markdown(
    rows: &[Row],
    options: &DemoOptions,
    derived_feed: &FeedLaw,
    components: usize,
) -> String {
    let cell = &options.cell;
    let capture = capture_range(&cell.physics.geometry);
    let mut md = header(options, derived_feed, components);
    let _ = writeln!(
        md,
        "| cond. | misalignment ({}) | in capture % | controller | success % | 95 % interval | ctl. % | avg cycle s | avg contact F N | avg contact M N·m | peak F N | failures |",
        cell.draw.name()
    );
    let _ = writeln!(
        md,
        "|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---|"
    );
    let dash = |ok: bool, x: String| if ok { x } else { "–".into() };
    for r in rows {
        let (c, s) = (&r.condition, &r.summary);
        let ok = s.successes > 0;
        let expected = cell.draw.share_within(c.offset_mm * 1e-3, capture);
        let (lo, hi) = s.success_interval();
        let _ = writeln!(
            md,
            "| {} | {} | {:.0} ({:.0}) | {} | {:.0} | {lo:.0}–{hi:.0} | {:.0} | {} | {} | {} | {:.1} | {} |",
            c.name,
            bounds(c, cell.draw),
            s.capture_rate(),
            100.0 * expected,
            r.controller,
            s.success_rate(),
            s.controller_rate(),
            dash(ok, format!("{:.2}", s.cycle_time)),
            dash(ok, format!("{:.2}", s.contact_force)),
            dash(ok, format!("{:.3}", s.contact_torque)),
            s.peak_force,
            s.failure_text()
        );
    }
    for c in &CONDITIONS {
        let Some((rate, cycle, f, m)) = c.paper else {
            continue;
        };
        let _ = writeln!(
            md,
            "| {} | {} | – | **the paper** | {rate:.0} | {} | – | {cycle:.1} | {f:.2} | {m:.3} | – | – |",
            c.name,
            bounds(c, MisalignmentDraw::PerAxis),
            {
                // [P]'s 25 trials a row.
                let (lo, hi) = trials::wilson_interval((rate / 4.0).round() as usize, 25);
                format!("{:.0}–{:.0}", 100.0 * lo, 100.0 * hi)
            }
        );
    }
    if let Some(worst) = rows
        .iter()
        .filter(|r| r.summary.controller_successes > 0)
        .max_by(|a, b| a.summary.depth_gap.total_cmp(&b.summary.depth_gap))
    {
        let least = rows
            .iter()
            .map(|r| r.summary.least_true_depth)
            .fold(f64::NAN, f64::min);
        let _ = writeln!(
            md,
            "\nReported against true depth at the controller's successes: the largest gap {:.2} mm ({} {}), the least true depth {:.2} mm.",
            worst.summary.depth_gap * 1e3,
            worst.condition.name,
            worst.controller,
            least * 1e3,
        );
    }
    md
}

/// A condition's bounds: `±` as the paper writes them, `≤` for a radial draw.
fn bounds(c: &Condition, draw: MisalignmentDraw) -> String {
    match draw {
        MisalignmentDraw::PerAxis => {
            format!("±{} mm, ±{}°", c.offset_mm, c.tilt_deg)
        }
        MisalignmentDraw::Radial => {
            format!("≤ {} mm, ≤ {}°", c.offset_mm, c.tilt_deg)
        }
    }
}

/// The sweeps as a second table.
fn sweep_markdown(sweeps: &[SweepPoint], cell: &CellConfig) -> String {
    let mut md = format!(
        "\nBeyond the paper: condition (a), {}, one parameter changed (nominal: {:.0} µm clearance, μ = {}):\n\n",
        CONTROLLERS[CAPPED],
        (cell.geometry.hole_diameter - cell.geometry.peg_diameter) * 1e6,
        cell.contact.friction
    );
    let _ = writeln!(
        md,
        "| sweep | value | success % | ctl. % | avg cycle s | avg contact F N | avg contact M N·m | peak F N | failures |"
    );
    let _ = writeln!(md, "|---|---:|---:|---:|---:|---:|---:|---:|---|");
    for p in sweeps {
        let s = &p.summary;
        let value = if p.parameter == "clearance" {
            format!("{:.0} µm", p.value)
        } else {
            format!("μ = {:.1}", p.value)
        };
        let _ = writeln!(
            md,
            "| {} | {value} | {:.0} | {:.0} | {:.2} | {:.2} | {:.3} | {:.1} | {} |",
            p.parameter,
            s.success_rate(),
            s.controller_rate(),
            s.cycle_time,
            s.contact_force,
            s.contact_torque,
            s.peak_force,
            s.failure_text()
        );
    }
    md
}

fn json(rows: &[Row], sweeps: &[SweepPoint], options: &DemoOptions) -> serde_json::Value {
    let cell = &options.cell;
    let capture = capture_range(&cell.physics.geometry);
    let depth = INSERTION_DEPTH - options.depth_tolerance;
    let rows: Vec<_> = rows
        .iter()
        .map(|r| {
            let (c, s) = (&r.condition, &r.summary);
            serde_json::json!({
                "condition": c.name, "offset_mm": c.offset_mm, "tilt_deg": c.tilt_deg,
                "controller": r.controller, "trials": s.trials, "successes": s.successes,
                "success_rate": s.success_rate(), "success_interval_pct": s.success_interval(),
                "cycle_time_s": s.cycle_time,
                "contact_force_n": s.contact_force, "contact_torque_nm": s.contact_torque,
                "peak_force_n": s.peak_force, "failures": s.failures,
                "controller_successes": s.controller_successes,
                "controller_success_rate": s.controller_rate(),
                "largest_depth_gap_mm": s.depth_gap * 1e3,
                "least_true_depth_mm": (s.controller_successes > 0).then_some(s.least_true_depth * 1e3),
                "starts_in_capture": s.starts_in_capture,
                "capture_rate": s.capture_rate(),
                "expected_capture_rate": 100.0 * cell.draw.share_within(c.offset_mm * 1e-3, capture),
                "paper": c.paper.map(|p| serde_json::json!({ "success_rate": p.0, "cycle_time_s": p.1,
                           "contact_force_n": p.2, "contact_torque_nm": p.3 })),
                "per_trial": r.trials.iter().map(|t| serde_json::json!({
                    "offset_mm": t.start.offset.map(|x| x * 1e3),
                    "tilt_deg": t.start.tilt.map(f64::to_degrees),
                    "radial_mm": t.start.radial() * 1e3,
                    "outcome": t.report.outcome.name(),
                    "inserted": t.inserted(depth),
                    "commanded_depth_mm": t.report.depth * 1e3,
                    "true_depth_mm": t.true_depth * 1e3,
                    "duration_s": t.report.duration,
                })).collect::<Vec<_>>(),
            })
        })
        .collect();
    let misalignment = match cell.draw {
        MisalignmentDraw::PerAxis => "uniform per axis",
        MisalignmentDraw::Radial => "radial: uniform over the disc and the cone",
    };
    serde_json::json!({
        "seed": options.seed, "trials_per_row": options.trials,
        "demonstrations": options.demos, "misalignment": misalignment,
        "misalignment_draw": cell.draw.name(),
        "cell": options.cell_source, "robot": cell.robot.name(),
        "jam_time_scale": options.task.jam_time_scale,
        "force_limit_n": options.task.force_limit,
        "capture_range_mm": capture * 1e3,
        "success_true_depth_mm": (INSERTION_DEPTH - options.depth_tolerance) * 1e3,
        "insertion_depth_mm": INSERTION_DEPTH * 1e3,
        "rows": rows,
        "sweeps": sweeps.iter().map(|p| serde_json::json!({
            "parameter": p.parameter, "value": p.value, "trials": p.summary.trials,
            "success_rate": p.summary.success_rate(), "cycle_time_s": p.summary.cycle_time,
            "contact_force_n": p.summary.contact_force, "peak_force_n": p.summary.peak_force,
            "failures": p.summary.failures,
            "controller_success_rate": p.summary.controller_rate(),
            "largest_depth_gap_mm": p.summary.depth_gap * 1e3,
        })).collect::<Vec<_>>(),
    })
}

/// Force and torque at the tip against time for one trial (the paper's Figs. 12–13).
fn force_torque_plot(trial: &CellTrial, title: &str, path: &Path) -> Result<(), String> {
    let channel = |i: usize, name: &'static str| Series {
        name,
        points: trial
            .report
            .trace
            .iter()
            .map(|r| (r.time, f64::from(r.tip_wrench[i])))
            .collect(),
    };
    panels(
        path,
        title,
        "time (s)",
        &[
            (
                "force at the tip (N)",
                vec![channel(0, "F_x"), channel(1, "F_y"), channel(2, "F_z")],
            ),
            (
                "moment at the tip (N·m)",
                vec![channel(3, "M_x"), channel(4, "M_y"), channel(5, "M_z")],
            ),
        ],
    )
}

/// What a success plot bins the starts by.
#[derive(Clone, Copy)]
enum StartMeasure {
    /// The radial offset, mm.
    Offset,
    /// The tilt of the peg's axis, degrees.
    Tilt,
}

/// Success rate against the start's radial offset or tilt, every condition pooled, per
/// controller.
fn success_plot(
    rows: &[Row],
    options: &DemoOptions,
    measure: StartMeasure,
    path: &Path,
) -> Result<(), String> {
    let depth = INSERTION_DEPTH - options.depth_tolerance;
    let capture = capture_range(&options.cell.physics.geometry);
    let (bin, of): (f64, fn(&CellTrial) -> f64) = match measure {
        StartMeasure::Offset => (0.5, |t| t.start.radial() * 1e3),
        StartMeasure::Tilt => (1.0, |t| t.start.tilt_angle().to_degrees()),
    };
    let series: Vec<Series> = CONTROLLERS
        .iter()
        .map(|name| {
            let mut bins = [(0usize, 0usize); 10];
            for r in rows.iter().filter(|r| r.controller == *name) {
                for t in &r.trials {
                    let b = ((of(t) / bin) as usize).min(bins.len() - 1);
                    bins[b].1 += 1;
                    bins[b].0 += usize::from(t.inserted(depth));
                }
            }
            Series {
                name,
                points: bins
                    .iter()
                    .enumerate()
                    .filter(|(_, (_, n))| *n > 0)
                    .map(|(b, (ok, n))| ((b as f64 + 0.5) * bin, 100.0 * *ok as f64 / *n as f64))
                    .collect(),
            }
        })
        .collect();
    let (title, axis) = match measure {
        StartMeasure::Offset => (
            format!(
                "Success rate against the radial start offset (all conditions; capture range {:.3} mm)",
                capture * 1e3
            ),
            "radial offset at the start (mm, 0.5 mm bins)",
        ),
        StartMeasure::Tilt => (
            "Success rate against the start tilt (all conditions)".to_string(),
            "tilt of the peg's axis at the start (°, 1° bins)",
        ),
    };
    panels(path, &title, axis, &[("success (%)", series)])
}

/// The models the table runs, one per controller, and what teaching produced.
struct Models {
    taught: Taught,
    /// In the order of [`CONTROLLERS`] (the array's length is checked against the names).
    per_controller: [CellGmr; CONTROLLERS.len()],
    /// The feed the delay check derives for the run's loop.
    derived_feed: FeedLaw,
}

/// Teaches, then derives the baselines and the capped model from what was taught.
fn teach_models(options: &DemoOptions) -> Result<Models, Error> {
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
    let cap = host::delay_check::derived_cap(&loops, margin)?;
    let paper_feed = FeedLaw::default();
    let derived_feed = host::delay_check::derived_feed(&loops, margin, paper_feed)?;
    let pooled = learn_options(1, teach_options.reg_covar, options.seed);
    let single = host::teach::learn(&taught.recorded.samples, &pooled, &mut |_| {})?.mixture;
    let (as_learned, text) =
        host::report::delay(&taught.recorded.gmr, &paper_feed, &loop_settings)?;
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
    let out = &options.out;
    let single = save(
        &out.join("model-single.json"),
        "one component fitted to the same samples, within the loop's admittance cap: the best constant admittance",
        hold_to_check(&single, cap, &derived_feed, &loop_settings)?.mixture,
    )?;
    let capped = save(
        &out.join("model-capped.json"),
        "the learned model within the loop's admittance cap",
        hold_to_check(&taught.recorded.mixture, cap, &derived_feed, &loop_settings)?.mixture,
    )?;
    let intended = save(
        &out.join("model-intended-capped.json"),
        "the model learned from the intended velocity within the loop's admittance cap",
        hold_to_check(&taught.intended.mixture, cap, &derived_feed, &loop_settings)?.mixture,
    )?;
    let (capped_check, text) = host::report::delay(&capped, &derived_feed, &loop_settings)?;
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
    let (fast_report, _) = host::report::stability(
        &capped,
        &fast_feed,
        &host::report::StabilitySettings::default(),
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

/// A progress bar over `total` trials, hidden unless asked for.
fn trial_bar(show: bool, total: u64) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    ProgressBar::new(total).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} trials, {elapsed} elapsed, {eta} left")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    )
}

/// Table I: every condition with every controller.
fn run_table(models: &Models, options: &DemoOptions, bar: &ProgressBar) -> Result<Vec<Row>, Error> {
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
fn run_sweeps(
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

/// Writes the table (Markdown, JSON) and the figures into `options.out`; the files
/// written.
fn write_outputs(
    models: &Models,
    rows: &[Row],
    sweeps: &[SweepPoint],
    markdown: &str,
    options: &DemoOptions,
) -> Result<Vec<PathBuf>, Error> {
    let out = &options.out;
    std::fs::create_dir_all(out)?;
    let mut files = vec![out.join("table1.md"), out.join("table1.json")];
    std::fs::write(&files[0], markdown)?;
    std::fs::write(
        &files[1],
        serde_json::to_string_pretty(&json(rows, sweeps, options))?,
    )?;
    let taught = &models.taught;
    if let Some(samples) = &taught.held_out_first {
        let path = out.join("fig10.png");
        host::learn::eval::fig10(&taught.recorded.gmr, samples, &path)
            .map_err(plot_error(&path))?;
        files.push(path);
    }
    // Figs. 12–13: the first success of the capped model with a large tilt, else any.
    let capped_rows = || rows.iter().filter(|r| r.controller == CONTROLLERS[CAPPED]);
    let shown = capped_rows()
        .filter(|r| r.condition.tilt_deg > 1.0)
        .chain(capped_rows())
        .flat_map(|r| r.trials.iter().map(move |t| (r, t)))
        .find(|(_, t)| t.inserted(INSERTION_DEPTH - options.depth_tolerance));
    if let Some((row, trial)) = shown {
        let path = out.join("fig12-13.png");
        let m = &trial.start;
        let title = format!(
            "One insertion, {} {}: start ({:.2}, {:.2}) mm, ({:.2}, {:.2})°, {:.2} s",
            row.condition.name,
            row.controller,
            m.offset[0] * 1e3,
            m.offset[1] * 1e3,
            m.tilt[0].to_degrees(),
            m.tilt[1].to_degrees(),
            trial.report.duration
        );
        force_torque_plot(trial, &title, &path).map_err(plot_error(&path))?;
        files.push(path);
    }
    for (name, measure) in [
        ("success.png", StartMeasure::Offset),
        ("success-tilt.png", StartMeasure::Tilt),
    ] {
        let path = out.join(name);
        success_plot(rows, options, measure, &path).map_err(plot_error(&path))?;
        files.push(path);
    }
    Ok(files)
}

/// Teaches, runs every condition with every controller, writes the table and figures
/// into `options.out`, and says what it does on standard output.
pub fn run(options: &DemoOptions) -> Result<DemoReport, Error> {
    let started = Instant::now();
    let models = teach_models(options)?;
    let teach_time = started.elapsed().as_secs_f64();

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
    let rows = run_table(&models, options, &bar)?;
    let sweeps = run_sweeps(&models, options, &bar)?;
    bar.finish_and_clear();
    let trial_time = trial_start.elapsed().as_secs_f64();

    let mut markdown = markdown(
        &rows,
        options,
        &models.derived_feed,
        models.taught.components,
    );
    if !sweeps.is_empty() {
        markdown.push_str(&sweep_markdown(&sweeps, &options.cell.physics));
    }
    println!("\n{markdown}");
    let files = write_outputs(&models, &rows, &sweeps, &markdown, options)?;
    println!(
        "teaching {teach_time:.1} s, {total} trials {trial_time:.1} s, total {:.1} s; wrote {}",
        started.elapsed().as_secs_f64(),
        files
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(DemoReport {
        rows,
        sweeps,
        markdown,
        teach_time,
        trial_time,
        files,
    })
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
