//! The learning chain, logs → model: the one chain from demonstration logs to a model
//! file (docs/learning.md), above `record` (it reads the logs) and `learn` (its steps):
//!
//! 1. each log read back and processed with the geometry its header records
//!    ([`contact_samples`]: clock fit, resampling, smoothing, tip transform, trim);
//! 2. the demonstrations aligned by banded DTW onto a short reference and given equal
//!    weight, resampled in time or DTW-warped onto its length ([`prepare`]);
//! 3. the mixture fitted (K fixed, chosen by BIC, or EM from a given mixture) and, if
//!    asked, projected onto Theorem 1's structure ([`learn`]);
//! 4. the model file, which is never written unless the cell can run it ([`Learned::save`]).
//!
//! `pegctl learn fit`, the virtual cell's `teach` and `pegctl demo` all run this chain
//! and nothing else; it sits above [`crate::record`] (the logs) and [`crate::learn`]
//! (the steps), so neither of those knows the other's place in it.

use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

use shared::gmr::{CellGmr, JointGaussian};

use crate::learn::align::AlignError;
use crate::learn::dtw::DtwError;
use crate::learn::gmm::{self, FitOptions, Progress};
use crate::learn::joint::{FitError, JointSample};
use crate::learn::pipeline::{ProcessError, Processing, process};
use crate::learn::{align_demonstrations, normalise_in_time, structure};
use crate::model::{ModelError, ModelFile};
use crate::record::{Log, LogError, RawError, raw_demonstration, read_log};

/// Sakoe–Chiba half-width of the alignment, as a fraction of the longer sequence.
pub const DTW_BAND: f64 = 0.1;

/// Why the chain stopped.
#[derive(Debug, thiserror::Error)]
pub enum TeachError {
    /// A log could not be read.
    #[error("reading the log: {0}")]
    Log(#[from] LogError),
    /// A log's streams could not be turned into a raw demonstration.
    #[error("the log's streams: {0}")]
    Raw(#[from] RawError),
    /// A demonstration could not be processed.
    #[error("processing: {0}")]
    Process(#[from] ProcessError),
    /// The demonstrations could not be aligned.
    #[error("aligning the demonstrations: {0}")]
    Align(#[from] DtwError),
    /// The demonstrations could not be resampled onto the reference's length.
    #[error("resampling the demonstrations in time: {0}")]
    Resample(#[from] AlignError),
    /// No demonstration to learn from.
    #[error("no demonstration could be processed: record or choose other logs")]
    NoDemonstrations,
    /// The fit failed.
    #[error("the fit: {0}")]
    Fit(#[from] FitError),
    /// The hand's give could not be estimated from the demonstrations.
    #[error(transparent)]
    Intent(#[from] crate::learn::intent::IntentError),
    /// The model could not be written or the cell could not run it.
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// The joint samples of a log's contact phase, processed with the geometry its header
/// records (and [`Processing::new`]'s defaults): what the fit and `pegctl learn eval`
/// use.
pub fn contact_samples(log: &Log) -> Result<Vec<JointSample>, TeachError> {
    let processing = Processing::new(
        log.header.sensor_to_tip.transform(),
        log.header.marker_to_tip.transform(),
    );
    let raw = raw_demonstration(log)?;
    Ok(process(&raw, &processing)?)
}

/// [`contact_samples`] of the log at `path`.
pub fn contact_samples_of(path: &Path) -> Result<Vec<JointSample>, TeachError> {
    contact_samples(&read_log(path)?)
}

/// Demonstration logs read and processed; a log that fails is set aside with why.
#[derive(Debug, Default)]
pub struct Demonstrations {
    /// Each processed log's contact samples, in the order given.
    pub samples: Vec<Vec<JointSample>>,
    /// The logs left out, each with its error.
    pub skipped: Vec<(PathBuf, TeachError)>,
}

/// [`contact_samples_of`] every log in `paths`.
pub fn read_demonstrations(paths: &[PathBuf]) -> Demonstrations {
    let mut out = Demonstrations::default();
    for path in paths {
        match contact_samples_of(path) {
            Ok(samples) => out.samples.push(samples),
            Err(e) => out.skipped.push((path.clone(), e)),
        }
    }
    out
}

/// What time base the demonstrations are pooled on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TimeBase {
    /// Each demonstration resampled uniformly in time to the DTW reference's length:
    /// equal weight per demonstration, no repeated rows (the default; DTW-warped sets
    /// repeat rows wherever a stretch of the reference matches one moment of a
    /// demonstration, up to hundreds of times, and such runs collapse components at
    /// K = 15 on the simulated demonstrations).
    #[default]
    Resampled,
    /// Each demonstration DTW-warped onto the reference's time base.
    Warped,
}

/// Demonstrations pooled for the fit.
#[derive(Clone, Debug, PartialEq)]
pub struct Prepared {
    /// The pooled samples, `demonstrations × reference_length`, SI units, tip frame.
    pub samples: Vec<JointSample>,
    /// Demonstrations pooled.
    pub demonstrations: usize,
    /// Index of the DTW reference among them.
    pub reference: usize,
    /// Its length in samples: every demonstration's share of the pool.
    pub reference_length: usize,
    /// Mean DTW cost against the reference (standardised units).
    pub mean_dtw_cost: f64,
    /// The time base used.
    pub time_base: TimeBase,
}

/// Aligns processed demonstrations (DTW, band [`DTW_BAND`]) and pools them with equal
/// weight on `time_base`.
pub fn prepare(demos: &[Vec<JointSample>], time_base: TimeBase) -> Result<Prepared, TeachError> {
    if demos.is_empty() {
        return Err(TeachError::NoDemonstrations);
    }
    let aligned = align_demonstrations(demos, DTW_BAND)?;
    let reference_length = demos.get(aligned.reference).map_or(0, Vec::len);
    let mean_dtw_cost = aligned.costs.iter().sum::<f64>() / aligned.costs.len().max(1) as f64;
    let samples = match time_base {
        TimeBase::Warped => aligned.samples,
        TimeBase::Resampled => normalise_in_time(demos, reference_length)?,
    };
    Ok(Prepared {
        samples,
        demonstrations: demos.len(),
        reference: aligned.reference,
        reference_length,
        mean_dtw_cost,
        time_base,
    })
}

/// How K is set.
#[derive(Clone, Debug, PartialEq)]
pub enum Components {
    /// `FitOptions::components`.
    Fixed,
    /// The K of lowest BIC over this range.
    Bic(RangeInclusive<usize>),
    /// EM started from this mixture (K is its length).
    From(Vec<JointGaussian>),
}

/// Everything the fit step takes.
#[derive(Clone, Debug, PartialEq)]
pub struct LearnOptions {
    /// K, seeds, restarts and EM settings.
    pub fit: FitOptions,
    /// How K is set.
    pub components: Components,
    /// Project every component onto Theorem 1's structure (no `F_z`/`M_z` columns,
    /// yielding lateral blocks, zero preload; docs/learning.md).
    pub theorem1_structure: bool,
}

impl Default for LearnOptions {
    fn default() -> Self {
        Self {
            fit: FitOptions::default(),
            components: Components::Fixed,
            theorem1_structure: true,
        }
    }
}

/// What the fit step produced.
#[derive(Clone, Debug, PartialEq)]
pub struct Learned {
    /// The fit as EM left it (SI units).
    pub fit: gmm::Fit,
    /// `(K, BIC or why that K failed)` for every K tried, when K was chosen by BIC.
    pub bic: Option<Vec<(usize, Result<f64, FitError>)>>,
    /// The mixture to use: the fit projected onto Theorem 1's structure if asked,
    /// else the fit's.
    pub mixture: Vec<JointGaussian>,
    /// Mean log-likelihood per sample of the projected mixture, when projected.
    pub projected_log_likelihood: Option<f64>,
    /// The settings, as one line for a model file's provenance.
    pub settings: String,
}

/// Fits the pooled samples as `options` says; `observe` sees EM's progress.
pub fn learn(
    samples: &[JointSample],
    options: &LearnOptions,
    observe: &mut dyn FnMut(Progress),
) -> Result<Learned, TeachError> {
    let fit_options = &options.fit;
    let (fit, bic, how) = match &options.components {
        Components::From(start) => (
            gmm::fit_from(samples, start, &fit_options.em)?,
            None,
            "EM from a given mixture".to_string(),
        ),
        Components::Fixed => (
            gmm::fit_observed(samples, fit_options, observe)?,
            None,
            String::new(),
        ),
        Components::Bic(range) => {
            let choice = gmm::choose_components(samples, range.clone(), fit_options, observe)?;
            let how = format!(", K chosen by BIC over {}..{}", range.start(), range.end());
            (choice.best, Some(choice.scores), how)
        }
    };
    let k = fit.mixture.len();
    let iterations = fit.history.len();
    let mut settings = format!(
        "{} samples, K={k}{how} seed={} restarts={} em_starts={} max_iter={} tol={} reg_covar={}; {iterations} iterations, {}; mean log-likelihood {}",
        samples.len(),
        fit_options.seed,
        fit_options.kmeans_restarts,
        fit_options.em_starts,
        fit_options.em.max_iter,
        fit_options.em.tol,
        fit_options.em.reg_covar,
        if fit.converged {
            "converged"
        } else {
            "not converged"
        },
        fit.mean_log_likelihood
    );
    let (mixture, projected_log_likelihood) = if options.theorem1_structure {
        let projected = structure::theorem1_structure(&fit.mixture)?;
        let ll = gmm::mean_log_likelihood(&projected, samples, fit_options.em.threads)?;
        settings.push_str(&format!(
            "; projected onto Theorem 1's structure: mean log-likelihood {ll}"
        ));
        (projected, Some(ll))
    } else {
        (fit.mixture.clone(), None)
    };
    Ok(Learned {
        fit,
        bic,
        mixture,
        projected_log_likelihood,
        settings,
    })
}

impl Learned {
    /// The model file, its provenance `source` (where the samples came from) followed
    /// by the fit's settings.
    pub fn model_file(&self, source: &str) -> ModelFile {
        ModelFile::new(format!("{source}: {}", self.settings), self.mixture.clone())
    }

    /// Writes the model file to `path` only if the cell can run it, and returns the
    /// compiled model.
    pub fn save(&self, source: &str, path: &Path) -> Result<CellGmr, TeachError> {
        let file = self.model_file(source);
        let gmr = file.compile(path)?;
        file.save(path)?;
        Ok(gmr)
    }
}
