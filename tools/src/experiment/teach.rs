//! The teaching half of the pipeline in the virtual cell, as a library (the `teach`
//! binary and `pegctl-demo` run it): a simulated person demonstrates the insertion
//! (from random starts); the rig's raw streams go through the learning chain (clock
//! fit, resampling, smoothing, tip transform, contact trim, DTW alignment); a mixture
//! is fitted, projected onto Theorem 1's structure, written and checked; held-out
//! demonstrations measure the prediction error the paper reports (0.213 ± 2.2 mm/s),
//! beside the held-out error against K. A second model is fitted to the intended
//! velocity, the hand's give removed with a hand estimated from the logs
//! (`host::learn::intent`).
//! Every demonstration is written as a demonstration log (`<out>/demos/demo-<seed>.log`)
//! through the recorder's writer and learned from as read back, as a real recording
//! would be.
use std::path::{Path, PathBuf};

use host::chain::{Components, LearnOptions, TimeBase, contact_samples, learn, prepare};
use host::check::report::{self, StabilitySettings};
use host::learn::align::AlignError;
use host::learn::eval::Errors;
use host::learn::gmm::FitOptions;
use host::learn::intent::{self, HandCompliance};
use host::learn::joint::JointSample;
use host::model::ModelFile;
use host::record::Log;
use shared::admittance::FeedLaw;
use shared::gmr::CellGmr;

use crate::experiment::demonstrator::{
    Demonstration, Expert, Rig, Variability, demonstrate, write_log,
};

/// Why simulated teaching stopped.
#[derive(Debug, thiserror::Error)]
pub enum TeachError {
    /// A simulation worker panicked.
    #[error(transparent)]
    Worker(#[from] host::parallel::WorkerPanicked),
    /// The output folder or a log file could not be made or removed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A demonstration log could not be written or read back.
    #[error(transparent)]
    Log(#[from] host::record::LogError),
    /// A log read back lost or damaged frames (a simulated log never should).
    #[error("{}: {summary}", path.display())]
    DamagedLog {
        /// The log.
        path: PathBuf,
        /// What the reader found.
        summary: String,
    },
    /// The learning chain.
    #[error(transparent)]
    Chain(#[from] host::chain::TeachError),
    /// A model file.
    #[error(transparent)]
    Model(#[from] host::model::ModelError),
    /// A fitted mixture the cell's evaluator cannot hold.
    #[error("the fitted mixture does not compile for the cell: {0}")]
    Compile(#[from] shared::gmr::CompileError),
    /// No K of the curve could be fitted, so none could be chosen.
    #[error("no K of the K curve could be fitted to the demonstrations")]
    NoK,
}

type Error = TeachError;

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TeachError + '_ {
    move |source| TeachError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// What to teach from and how to fit.
#[derive(Clone, Debug)]
pub struct TeachOptions {
    /// Demonstrations to learn from.
    pub demos: u64,
    /// Further demonstrations held out to measure the prediction error.
    pub held_out: u64,
    /// Mixture components; `None`: the K of [`TeachOptions::k_curve`] with the lowest
    /// validation error.
    pub components: Option<usize>,
    /// Added to every covariance diagonal, in standardised units.
    pub reg_covar: f64,
    /// Fit the DTW-warped demonstrations instead of time-resampled ones.
    pub warp: bool,
    /// Seed of the first demonstration (the others follow) and of the fit.
    pub seed: u64,
    /// Output folder (`demos/`, `model.json`, `model-unstructured.json`).
    pub out: PathBuf,
    /// The K values whose validation error and BIC are reported, and K is chosen
    /// from (unless `components` is given).
    pub k_curve: Vec<usize>,
    /// The simulated person (hidden from the learner: it only shapes the logs).
    pub expert: Expert,
    /// How the person varies from one demonstration to the next (hidden as well).
    pub variability: Variability,
}

impl Default for TeachOptions {
    fn default() -> Self {
        Self {
            demos: 50,
            held_out: 10,
            components: None,
            // A little more than scikit-learn's 1e-6 (in standardised units): the
            // contact phases hold long stretches of near-constant force, where a
            // component would otherwise collapse onto a line.
            reg_covar: 1e-3,
            warp: false,
            seed: 1,
            out: PathBuf::from("out"),
            k_curve: K_CURVE.to_vec(),
            expert: Expert::default(),
            variability: Variability::default(),
        }
    }
}

/// One point of the K curve: the validation error and BIC of a K, fitted to the
/// training demonstrations less the validation ones ([`validation_split`]).
#[derive(Clone, Debug, PartialEq)]
pub struct KPoint {
    /// Components.
    pub k: usize,
    /// BIC of the unprojected fit on its samples (lower is better).
    pub bic: f64,
    /// RMS error of `v_x, v_y` of the projected model on the validation
    /// demonstrations, mm/s.
    pub validation_rms: f64,
}

/// Every fifth training demonstration validates K; the rest fit the K curve. The
/// held-out demonstrations stay out of the choice, so their error is an honest one.
pub fn validation_split<T: Clone>(demos: &[T]) -> (Vec<T>, Vec<T>) {
    let (mut fit, mut validation) = (Vec::new(), Vec::new());
    for (i, d) in demos.iter().enumerate() {
        if i % 5 == 4 {
            validation.push(d.clone());
        } else {
            fit.push(d.clone());
        }
    }
    (fit, validation)
}

/// The K of the lowest validation error (the smaller K on a tie), if any was fitted.
pub fn chosen_k(curve: &[KPoint]) -> Option<usize> {
    curve
        .iter()
        .min_by(|a, b| {
            a.validation_rms
                .total_cmp(&b.validation_rms)
                .then(a.k.cmp(&b.k))
        })
        .map(|p| p.k)
}

/// One model taught from one kind of velocity.
pub struct Fitted {
    /// The learned model, compiled for the cell (projected onto Theorem 1's structure).
    pub gmr: CellGmr,
    /// Where it was written.
    pub model_path: PathBuf,
    /// Theorem 1 holds for it.
    pub stable: bool,
    /// The learned mixture (projected onto Theorem 1's structure), as written.
    pub mixture: Vec<shared::gmr::JointGaussian>,
    /// The samples the mixture was fitted to (SI, tip frame), for baselines.
    pub samples: Vec<JointSample>,
    /// Held-out prediction errors against the same kind of velocity.
    pub held_out: Errors,
}

/// What teaching produced.
pub struct Taught {
    /// The paper's: fitted to the recorded velocity (`model.json`).
    pub recorded: Fitted,
    /// Beyond the paper: fitted to the intended velocity, the hand's give the logs show
    /// removed (`model-intended.json`).
    pub intended: Fitted,
    /// The hand as the logs' touches show it, whose give the intended velocity removes.
    pub hand: HandCompliance,
    /// Validation error and BIC against K, on the recorded velocity.
    pub k_curve: Vec<KPoint>,
    /// The K both models were fitted with.
    pub components: usize,
    /// The first held-out demonstration's contact samples, for a Fig. 10-style plot.
    pub held_out_first: Option<Vec<JointSample>>,
}

impl Taught {
    /// Both models pass Theorem 1.
    pub fn stable(&self) -> bool {
        self.recorded.stable && self.intended.stable
    }
}

/// The longest a demonstration runs, s: a person who has lifted a stuck peg a few
/// times and pushed again has given it that long.
pub const LONGEST_DEMONSTRATION: f64 = 15.0;

/// How deep a demonstration goes before the person stops, m: the paper's 20 mm.
pub const DEMONSTRATION_DEPTH: f64 = 20e-3;

/// One of the taught demonstrations, `seed`, by `expert` varying as `variability` on
/// `rig`: to [`DEMONSTRATION_DEPTH`] or for [`LONGEST_DEMONSTRATION`].
pub fn demonstration(
    expert: &Expert,
    variability: &Variability,
    rig: &Rig,
    seed: u64,
) -> Result<Demonstration, AlignError> {
    demonstrate(
        expert,
        variability,
        rig,
        DEMONSTRATION_DEPTH,
        LONGEST_DEMONSTRATION,
        seed,
    )
}

/// The K values the curve tries.
pub const K_CURVE: [usize; 7] = [1, 2, 4, 6, 8, 12, 15];

/// Runs demonstrations `seeds` by `expert` varying as `variability` on both cores;
/// those too short to fit the clocks from are left out.
pub fn demonstrations(
    expert: &Expert,
    variability: &Variability,
    seeds: std::ops::Range<u64>,
) -> Result<Vec<(u64, Demonstration)>, Error> {
    let rig = Rig::default();
    let start = seeds.start;
    let count = (seeds.end.saturating_sub(start)) as usize;
    let runs = host::parallel::parallel_map(count, 2, |k| {
        let seed = start + k as u64;
        demonstration(expert, variability, &rig, seed)
            .ok()
            .map(|d| (seed, d))
    })?;
    Ok(runs.into_iter().flatten().collect())
}

/// Writes each demonstration's log into `dir` and reads it back: what learning sees
/// is what a recording holds (µs board times, f32 wrenches, quaternions, the sync
/// pairs the clock map is fitted from, the HDD's geometry in the header).
fn through_logs(demos: &[(u64, Demonstration)], rig: &Rig, dir: &Path) -> Result<Vec<Log>, Error> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut logs = Vec::new();
    for (seed, d) in demos {
        let path = dir.join(format!("demo-{seed}.log"));
        if path.exists() {
            std::fs::remove_file(&path).map_err(io(&path))?; // regenerated, not appended
        }
        write_log(&d.recording, rig, *seed, &path)?;
        let log = host::record::read_log(&path)?;
        if !log.report.is_clean() {
            return Err(TeachError::DamagedLog {
                summary: log.report.summary(),
                path,
            });
        }
        logs.push(log);
    }
    Ok(logs)
}

/// The learning chain's options for `components`, `reg_covar` and `seed`, the rest
/// at their defaults, projected onto Theorem 1's structure.
pub fn learn_options(components: usize, reg_covar: f64, seed: u64) -> LearnOptions {
    let mut fit = FitOptions {
        components,
        seed,
        ..FitOptions::default()
    };
    fit.em.reg_covar = reg_covar;
    fit.em.noise = host::learn::joint_noise(host::learn::MINI45_WRENCH_NOISE);
    LearnOptions {
        fit,
        components: Components::Fixed,
        theorem1_structure: true,
    }
}

/// Fits `processed` on `time_base` with `args`' K and writes the model to `path`
/// (and the unprojected fit beside it), with its stability report and its held-out
/// error on `held_out`; `what` names the velocity in what it says.
fn fit_and_write(
    processed: &[Vec<JointSample>],
    held_out: &[Vec<JointSample>],
    args: &TeachOptions,
    components: usize,
    what: &str,
    path: &Path,
) -> Result<Fitted, Error> {
    let time_base = time_base(args);
    let prepared = prepare(processed, time_base)?;
    println!(
        "\n{what}: {} demonstrations, each {} onto {} samples (DTW reference: demonstration {}; mean DTW cost {:.1}), {} samples in all",
        prepared.demonstrations,
        match time_base {
            TimeBase::Warped => "DTW-warped",
            TimeBase::Resampled => "resampled in time",
        },
        prepared.reference_length,
        prepared.reference,
        prepared.mean_dtw_cost,
        prepared.samples.len()
    );
    let options = learn_options(components, args.reg_covar, args.seed);
    let learned = learn(&prepared.samples, &options, &mut |_| {})?;
    let fit = &learned.fit;
    println!(
        "fitted K = {}: mean log-likelihood {:.3}, converged {}",
        fit.mixture.len(),
        fit.mean_log_likelihood,
        fit.converged
    );
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let settings = StabilitySettings::default();
    let feed = FeedLaw::default();
    let source = format!(
        "learned from {} simulated demonstrations (seeds {}..), {what}",
        processed.len(),
        args.seed,
    );
    let plain = ModelFile::new(
        format!("{source}: {}, not projected", learned.settings),
        fit.mixture.clone(),
    );
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("model");
    let plain_path = dir.join(format!("{stem}-unstructured.json"));
    plain.save(&plain_path)?;
    let (plain_report, _) = report::stability(&plain.compile(&plain_path)?, &feed, &settings);
    println!(
        "unstructured fit: Theorem 1 {} ({})",
        if plain_report.holds() {
            "holds"
        } else {
            "NOT shown"
        },
        plain_path.display()
    );
    let gmr = learned.save(&source, path)?;
    let (stability, text) = report::stability(&gmr, &feed, &settings);
    println!(
        "\nmodel {} (projected onto Theorem 1's structure):",
        path.display()
    );
    print!("{text}");
    let mut errors = Errors::default();
    for samples in held_out {
        errors.add(&gmr, samples);
    }
    println!(
        "{what}: held-out prediction error of v_x, v_y over {} demonstrations: {}",
        held_out.len(),
        errors.summary()
    );
    Ok(Fitted {
        gmr,
        model_path: path.to_path_buf(),
        stable: stability.holds(),
        mixture: learned.mixture,
        samples: prepared.samples,
        held_out: errors,
    })
}

/// Validation error and BIC for each K of `args.k_curve`, fitted to `samples` (a K
/// whose fit fails is left out, and said).
fn k_curve(
    samples: &[JointSample],
    validation: &[Vec<JointSample>],
    args: &TeachOptions,
) -> Vec<KPoint> {
    let mut curve = Vec::new();
    for &k in &args.k_curve {
        let options = learn_options(k, args.reg_covar, args.seed);
        let fitted = learn(samples, &options, &mut |_| {})
            .map_err(TeachError::from)
            .and_then(|learned| {
                let gmr = CellGmr::compile(&learned.mixture)?;
                Ok((learned, gmr))
            });
        match fitted {
            Ok((learned, gmr)) => {
                let mut errors = Errors::default();
                for s in validation {
                    errors.add(&gmr, s);
                }
                curve.push(KPoint {
                    k,
                    bic: host::learn::gmm::bic(learned.fit.mean_log_likelihood, samples.len(), k),
                    validation_rms: errors.rms(),
                });
            }
            Err(e) => println!("  K = {k}: not fitted: {e}"),
        }
    }
    curve
}

/// Teaches: demonstrations, logs, learning, model, stability, held-out error; says
/// what it does on standard output.
pub fn teach(args: &TeachOptions) -> Result<Taught, Error> {
    let rig = Rig::default();
    let start = std::time::Instant::now();
    let taught = demonstrations(
        &args.expert,
        &args.variability,
        args.seed..args.seed + args.demos,
    )?;
    let reached = taught.iter().filter(|(_, d)| d.reached()).count();
    let mean_time =
        taught.iter().map(|(_, d)| d.duration()).sum::<f64>() / taught.len().max(1) as f64;
    println!(
        "{} simulated demonstrations ({reached} reached 20 mm; mean {mean_time:.2} s), {:.1} s of wall time",
        taught.len(),
        start.elapsed().as_secs_f64()
    );
    let demos_dir = args.out.join("demos");
    let logs_start = std::time::Instant::now();
    let taught_logs = through_logs(&taught, &rig, &demos_dir)?;
    println!(
        "{} demonstration logs written to {} and read back, {:.1} s of wall time",
        taught_logs.len(),
        demos_dir.display(),
        logs_start.elapsed().as_secs_f64()
    );
    let processed = reached_samples(&taught, &taught_logs);
    let held = demonstrations(
        &args.expert,
        &args.variability,
        args.seed + args.demos..args.seed + args.demos + args.held_out,
    )?;
    let held_logs = through_logs(&held, &rig, &demos_dir)?;
    let held_out = reached_samples(&held, &held_logs);

    // K by validation: the curve fitted to four fifths of the training
    // demonstrations, validated on the fifth.
    let time_base = time_base(args);
    let (fit_part, validation) = validation_split(&processed);
    let k_curve = k_curve(&prepare(&fit_part, time_base)?.samples, &validation, args);
    let components = match args.components {
        Some(k) => k,
        None => chosen_k(&k_curve).ok_or(TeachError::NoK)?,
    };
    println!(
        "\nK against validation error ({} demonstrations fitted, {} validating; the model's K is {components}{}):",
        fit_part.len(),
        validation.len(),
        if args.components.is_some() {
            ", as asked"
        } else {
            ", the lowest"
        }
    );
    for p in &k_curve {
        println!(
            "  K = {:>2}: validation RMS {:.3} mm/s, BIC {:.4e}",
            p.k, p.validation_rms, p.bic
        );
    }
    let recorded = fit_and_write(
        &processed,
        &held_out,
        args,
        components,
        "recorded velocity (the paper's)",
        &args.out.join("model.json"),
    )?;

    // Beyond the paper: the hand from the taught logs' touches, its give removed.
    let hand = intent::estimate(&processed, RATE_HZ, intent::TOUCH_WINDOW_S)
        .map_err(host::chain::TeachError::from)?;
    println!(
        "\nthe hand from the logs' first {} ms of contact ({} windows): lateral stiffness {:.0} N/m, damping {:.1} N·s/m, mass {:.2} kg",
        intent::TOUCH_WINDOW_S * 1e3,
        hand.windows,
        hand.stiffness,
        hand.damping,
        hand.mass
    );
    let intended = |demos: &[Vec<JointSample>]| -> Vec<Vec<JointSample>> {
        demos.iter().map(|d| hand.intended(d, RATE_HZ)).collect()
    };
    let intended = fit_and_write(
        &intended(&processed),
        &intended(&held_out),
        args,
        components,
        "intended velocity (the hand's give removed)",
        &args.out.join("model-intended.json"),
    )?;
    Ok(Taught {
        recorded,
        intended,
        hand,
        k_curve,
        components,
        held_out_first: held_out.into_iter().next(),
    })
}

/// The time base `args` asks for.
fn time_base(args: &TeachOptions) -> TimeBase {
    if args.warp {
        TimeBase::Warped
    } else {
        TimeBase::Resampled
    }
}

/// The chain's common base, Hz (`Processing::new`'s: the paper's 1 kHz).
const RATE_HZ: f64 = 1000.0;

/// The contact samples of the demonstrations that went in (a person who jammed would
/// redo the trial, and the operator leave that log out); a log the chain cannot
/// process is said and left out.
fn reached_samples(demos: &[(u64, Demonstration)], logs: &[Log]) -> Vec<Vec<JointSample>> {
    let mut processed = Vec::new();
    for ((seed, _), log) in demos.iter().zip(logs).filter(|((_, d), _)| d.reached()) {
        match contact_samples(log) {
            Ok(samples) => processed.push(samples),
            Err(e) => println!("  demonstration {seed} skipped: {e}"),
        }
    }
    processed
}
