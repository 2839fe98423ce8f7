//! The whole pipeline in the virtual cell, as a library (`pegctl demo` runs it through
//! the `pegctl-demo` binary; `tests/tests/demo.rs` runs a reduced one): simulated
//! human demonstrations → processing → fit (K by validation) → stability report → insertion
//! trials through the virtual FANUC (Stream Motion over loopback UDP, lock-step) and
//! the virtual Mini45 (the CAN driver on an in-process bus), with the controller
//! `pegctl run` runs. Table I's four conditions beside the paper's figures, with
//! baselines in the same run, and the figures. docs/controller.md explains the results.
//!
//! [`models`] teaches and derives the models each controller runs, [`table`] runs Table
//! I's trials and the sweeps, [`report`] writes `table1.md`, `table1.json` and the
//! figures; [`run`] does the three in turn.

use std::path::PathBuf;
use std::time::Instant;

use crate::cell::cell_file::VirtualCell;
use crate::cell::physics::geometry::Geometry;
use crate::cell::robot::RobotProfile;

pub mod models;
pub mod report;
pub mod table;

/// Why the demo stopped.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// Teaching.
    #[error("teaching: {0}")]
    Teach(#[from] crate::experiment::teach::TeachError),
    /// The learning chain (the pooled one-component fit).
    #[error(transparent)]
    Chain(#[from] host::chain::TeachError),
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
    Delay(#[from] host::check::delay_check::DelayError),
    /// A model could not be held to the loop's check.
    #[error(transparent)]
    Cap(#[from] host::check::capping::CapError),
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
    /// loop (2: 6 dB; `host::check::delay_check`).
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

/// What the demo produced.
pub struct DemoReport {
    pub rows: Vec<table::Row>,
    pub sweeps: Vec<table::SweepPoint>,
    /// The table in Markdown, the paper's rows last.
    pub markdown: String,
    /// Wall time of teaching and of the trials, s.
    pub teach_time: f64,
    pub trial_time: f64,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Teaches, runs every condition with every controller, writes the table and figures
/// into `options.out`, and says what it does on standard output.
pub fn run(options: &DemoOptions) -> Result<DemoReport, Error> {
    let started = Instant::now();
    let models = models::teach_models(options)?;
    let teach_time = started.elapsed().as_secs_f64();

    let table = table::run_all(&models, options)?;
    let (markdown, files) = report::write(&models, &table.rows, &table.sweeps, options)?;
    println!(
        "teaching {teach_time:.1} s, {} trials {:.1} s, total {:.1} s; wrote {}",
        table.total,
        table.time,
        started.elapsed().as_secs_f64(),
        files
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(DemoReport {
        rows: table.rows,
        sweeps: table.sweeps,
        markdown,
        teach_time,
        trial_time: table.time,
        files,
    })
}
