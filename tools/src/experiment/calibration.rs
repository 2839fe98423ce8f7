//! The cell calibrated on the paper's one measured trial (Tang et al., AIM 2016,
//! Figs. 12–13): "Contacting happens at 0.25s, and large force and torque occur during
//! contact with peak force 5.71N and peak torque 0.085Nm. [...] The residual force error
//! is less than 0.41N and residual torque is less than 0.006Nm. Total insertion time is
//! 2.43s." What a trial of the virtual cell gives for the same figures
//! ([`TrialFigures`]), over a grid of the arm's values inside their sourced ranges
//! ([`sweep`]), and where [P]'s one trial falls among the cell's
//! ([`SweepPoint::share_below`]). Nothing here reads Table I.

use shared::gmr::CellGmr;

use crate::cell::cell_file::VirtualCell;
use crate::cell::misalignment::{Misalignment, MisalignmentDraw};
use crate::cell::robot::lr_mate_structure;
use crate::experiment::trials::{self, CellError, CellTrial};

/// The window at the end of a trial its residuals are taken over, s: the regulated
/// part, after the chamfer and the bore's entrance.
pub const RESIDUAL_WINDOW: f64 = 0.5;

/// The figures [P] reports for its one trial, as a trial of the cell gives them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrialFigures {
    /// The first contact, s from the trial's start.
    pub contact_at: f64,
    /// The largest |F| and |M| at the tip, N and N·m.
    pub peak_force: f64,
    pub peak_torque: f64,
    /// The largest |F| and |M| over the last [`RESIDUAL_WINDOW`], N and N·m.
    pub residual_force: f64,
    pub residual_torque: f64,
    /// The trial's time, s.
    pub total: f64,
    /// Whether the trial inserted to the depth.
    pub inserted: bool,
    /// How the controller ended (`success`, `jam`, `abort`, `timeout`) and the peg's
    /// true depth at the end, m.
    pub outcome: &'static str,
    pub true_depth: f64,
}

/// [P]'s figures (Figs. 12–13; "less than" read as the value).
pub const PAPER: TrialFigures = TrialFigures {
    contact_at: 0.25,
    peak_force: 5.71,
    peak_torque: 0.085,
    residual_force: 0.41,
    residual_torque: 0.006,
    total: 2.43,
    inserted: true,
    outcome: "success",
    true_depth: 0.020,
};

impl TrialFigures {
    /// The figures of `trial`, judged inserted at `depth` (m).
    pub fn of(trial: &CellTrial, depth: f64) -> Self {
        let trace = &trial.report.trace;
        let end = trace.last().map_or(0.0, |r| r.time);
        let norm = |r: &host::controller::CycleRecord, from: usize| {
            let w = &r.tip_wrench;
            (from..from + 3)
                .map(|i| f64::from(w[i]).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let peak = |from: usize, window: f64| {
            trace
                .iter()
                .filter(|r| r.time >= end - window)
                .map(|r| norm(r, from))
                .fold(0.0, f64::max)
        };
        Self {
            contact_at: trial.report.contact.first_contact.unwrap_or(f64::NAN),
            peak_force: trial.report.contact.peak_force,
            peak_torque: trial.report.contact.peak_torque,
            residual_force: peak(0, RESIDUAL_WINDOW),
            residual_torque: peak(3, RESIDUAL_WINDOW),
            total: trial.report.duration,
            inserted: trial.inserted(depth),
            outcome: trial.report.outcome.name(),
            true_depth: trial.true_depth,
        }
    }

    /// How far these figures are from [P]'s: the root mean square of the log ratios of
    /// the peak force, the peak torque and the total time (the three [P] states as
    /// values; the residuals are bounds, the contact time is the approach's).
    pub fn distance(&self, paper: &Self) -> f64 {
        let ratio = |a: f64, b: f64| (a / b).ln().powi(2);
        ((ratio(self.peak_force, paper.peak_force)
            + ratio(self.peak_torque, paper.peak_torque)
            + ratio(self.total, paper.total))
            / 3.0)
            .sqrt()
    }
}

/// The starts the calibration runs: `count` draws of Table I's condition (a) bounds
/// (±1 mm, ±1°, per axis) from `seed`. [P] does not say where its trial started.
pub fn starts(seed: u64, count: u64) -> Vec<Misalignment> {
    (0..count)
        .map(|k| trials::misalignment(seed, k, 1e-3, 1f64.to_radians(), MisalignmentDraw::PerAxis))
        .collect()
}

/// One trial of `gmr` from `start` on `cell` at the paper's task settings (its feed, no
/// adjustment), with `injection` (the faults or analysis twist of
/// [`trials::Injection`]; its default: none).
pub fn trial(
    gmr: &CellGmr,
    cell: &VirtualCell,
    start: &Misalignment,
    injection: trials::Injection,
) -> Result<CellTrial, CellError> {
    trials::run(
        gmr,
        cell.physics,
        cell.robot,
        start,
        |_| {},
        None,
        injection,
    )
}

/// Why a calibration run stopped.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("a calibration trial: {0}")]
    Trial(#[from] CellError),
    #[error(transparent)]
    Worker(#[from] host::parallel::WorkerPanicked),
    #[error("the calibration's damper: {0}")]
    Damper(#[from] shared::gmr::CompileError),
    #[error("the loop of a calibration cell: {0}")]
    Loop(#[from] Box<crate::experiment::demo::DemoError>),
    #[error("the delay check of a calibration cell: {0}")]
    Check(#[from] host::check::delay_check::DelayError),
}

/// One point of the calibration's grid: the arm's stiffness and damping ratio, each
/// start's figures, and the median of each figure over the starts that inserted ([P]'s
/// trial did).
#[derive(Clone, Debug)]
pub struct SweepPoint {
    pub stiffness: f64,
    pub damping_ratio: f64,
    pub median: TrialFigures,
    pub each: Vec<TrialFigures>,
}

impl SweepPoint {
    /// The starts that inserted.
    pub fn inserted(&self) -> usize {
        self.each.iter().filter(|t| t.inserted).count()
    }

    /// The share of the inserted trials whose figure `f` is at most [P]'s: where [P]'s
    /// one trial falls in this cell's spread of trials (0.5: the median).
    pub fn share_below(&self, f: fn(&TrialFigures) -> f64) -> f64 {
        let inserted: Vec<&TrialFigures> = self.each.iter().filter(|t| t.inserted).collect();
        let below = inserted.iter().filter(|t| f(t) <= f(&PAPER)).count();
        below as f64 / inserted.len().max(1) as f64
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// The controller a calibration runs.
#[derive(Clone, Debug)]
pub enum Controller {
    /// This model, the same at every grid point.
    Model(Box<CellGmr>),
    /// A constant diagonal admittance at the cap the delay check derives for each grid
    /// point's cell (lateral `F → v`, tilt `M → ω`, gain margin 2): what an engineer
    /// with no demonstrations would set, and no person's skill in it.
    DamperAtCap,
}

/// The delay check's cap on `cell` at a gain margin of 2: lateral (m/s per N) and tilt
/// (rad/s per N·m).
pub fn cap(cell: &VirtualCell) -> Result<(f64, f64), CalibrationError> {
    let settings = crate::experiment::demo::models::cell_loop(cell, 2.0).map_err(Box::new)?;
    let (loops, margin) = settings.loops()?;
    let cap = host::check::delay_check::derived_cap(&loops, margin)?;
    Ok((cap.linear, cap.angular))
}

impl Controller {
    /// The model this controller runs on `cell`.
    pub fn model(&self, cell: &VirtualCell) -> Result<CellGmr, CalibrationError> {
        match self {
            Self::Model(gmr) => Ok(gmr.as_ref().clone()),
            Self::DamperAtCap => {
                let (linear, angular) = cap(cell)?;
                Ok(damper(linear, angular)?)
            }
        }
    }
}

/// A constant diagonal admittance: `linear` (m/s per N) from `F_x, F_y` to `v_x, v_y`,
/// `angular` (rad/s per N·m) from `M_x, M_y` to `ω_x, ω_y`; positive yields.
pub fn damper(linear: f64, angular: f64) -> Result<CellGmr, shared::gmr::CompileError> {
    damper_about(linear, angular, 0.0)
}

/// [`damper`] with its compliance centre `height` (m) above the tip on the peg's axis:
/// `v_c = linear·F`, `ω = angular·M_c` at the centre (`M_c = M + h ẑ × … `), carried
/// to the tip (`v = v_c + ω × (−h ẑ)`), so that in the tip frame
/// `v_x = (a + h²b) F_x − h b M_y`, `v_y = (a + h²b) F_y + h b M_x`,
/// `ω_x = b (M_x + h F_y)`, `ω_y = b (M_y − h F_x)`: symmetric, still a damper.
pub fn damper_about(
    linear: f64,
    angular: f64,
    height: f64,
) -> Result<CellGmr, shared::gmr::CompileError> {
    let (a, b, h) = (linear, angular, height);
    let mut m = nalgebra::SMatrix::<f64, 4, 6>::zeros();
    m[(0, 0)] = a + h * h * b;
    m[(1, 1)] = a + h * h * b;
    m[(0, 4)] = -h * b;
    m[(1, 3)] = h * b;
    m[(2, 1)] = h * b;
    m[(3, 0)] = -h * b;
    m[(2, 3)] = b;
    m[(3, 4)] = b;
    CellGmr::compile(&[shared::gmr::JointGaussian::constant_admittance(&m)])
}

/// Runs `controller` from every start at every `(stiffness, damping ratio)` of the grid
/// ([`lr_mate_structure`]) on `jobs` threads.
pub fn sweep(
    controller: &Controller,
    cell: &VirtualCell,
    grid: &[(f64, f64)],
    starts: &[Misalignment],
    depth: f64,
    jobs: usize,
) -> Result<Vec<SweepPoint>, CalibrationError> {
    let cells: Vec<VirtualCell> = grid
        .iter()
        .map(|&(k, zeta)| {
            let mut c = *cell;
            c.physics.structure = lr_mate_structure(k, zeta);
            c
        })
        .collect();
    let models = cells
        .iter()
        .map(|c| controller.model(c))
        .collect::<Result<Vec<_>, _>>()?;
    let runs = host::parallel::parallel_map(grid.len() * starts.len(), jobs, |i| {
        let point = i / starts.len();
        let c = &cells[point];
        trial(
            &models[point],
            c,
            &starts[i % starts.len()],
            Default::default(),
        )
        .map(|t| TrialFigures::of(&t, depth))
    })?;
    let runs: Vec<TrialFigures> = runs.into_iter().collect::<Result<_, _>>()?;
    Ok(grid
        .iter()
        .zip(runs.chunks(starts.len()))
        .map(|(&(stiffness, damping_ratio), figures)| {
            let inserted: Vec<&TrialFigures> = figures.iter().filter(|f| f.inserted).collect();
            let m = |f: fn(&TrialFigures) -> f64| median(inserted.iter().map(|x| f(x)).collect());
            SweepPoint {
                stiffness,
                damping_ratio,
                median: TrialFigures {
                    contact_at: m(|f| f.contact_at),
                    peak_force: m(|f| f.peak_force),
                    peak_torque: m(|f| f.peak_torque),
                    residual_force: m(|f| f.residual_force),
                    residual_torque: m(|f| f.residual_torque),
                    total: m(|f| f.total),
                    inserted: !inserted.is_empty(),
                    outcome: "median of the inserted",
                    true_depth: m(|f| f.true_depth),
                },
                each: figures.to_vec(),
            }
        })
        .collect())
}
