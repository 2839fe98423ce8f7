//! `pegctl learn …`: fit, predict, score and DTW from CSV files.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Subcommand;
use host::chain::{self, Components, LearnOptions, TimeBase};
use host::learn::csv::{self, Table};
use host::learn::gmm::{self, EmOptions, FitOptions, Progress};
use host::learn::joint::JointSample;
use host::learn::regression::Regression64;
use host::learn::{JOINT_CHANNELS, VELOCITY_CHANNELS, WRENCH_CHANNELS, dtw, eval};
use host::model::ModelFile;
use host::parallel::default_threads;
use shared::frames::{Tip, Wrench};
use shared::gmr::CELL_CAPACITY;

use super::CliResult;

/// Learning from demonstrations.
#[derive(Subcommand, Debug)]
pub enum LearnCommand {
    /// Fit a Gaussian mixture to joint samples and write a model file.
    ///
    /// Either one CSV with columns Fx,Fy,Fz,Mx,My,Mz,vx,vy,wx,wy (tip wrench in N and
    /// N·m, corrective velocity in m/s and rad/s), or demonstration logs (`.log`, from
    /// `pegctl record` or `teach`), each processed with the geometry its header records,
    /// then given equal weight by time normalisation onto the DTW reference's length.
    Fit {
        /// One CSV of joint samples, or demonstration logs.
        #[arg(required = true)]
        samples: Vec<PathBuf>,
        /// The model file to write.
        #[arg(long)]
        out: PathBuf,
        /// Components K (at most the cell's evaluator capacity, 16).
        #[arg(long, default_value_t = 15, value_parser = clap::value_parser!(u16).range(1..=CELL_CAPACITY as i64))]
        components: u16,
        /// Choose K by BIC over MIN..MAX (inclusive) instead of --components.
        #[arg(long, value_name = "MIN..MAX", value_parser = parse_k_range, conflicts_with = "init")]
        bic: Option<(usize, usize)>,
        /// Start EM from this model file's mixture instead of K-means++ (K is its).
        #[arg(long)]
        init: Option<PathBuf>,
        /// Seed of the K-means++ initialisation.
        #[arg(long, default_value_t = FitOptions::default().seed)]
        seed: u64,
        /// Independent K-means++ seedings.
        #[arg(long, default_value_t = FitOptions::default().kmeans_restarts)]
        restarts: usize,
        /// EM runs from that many of the seedings (at most --restarts); the most
        /// likely fit is kept.
        #[arg(long, default_value_t = FitOptions::default().em_starts)]
        em_starts: usize,
        /// EM iteration cap.
        #[arg(long, default_value_t = EmOptions::default().max_iter)]
        max_iter: usize,
        /// Convergence threshold on the change of mean log-likelihood per sample.
        #[arg(long, default_value_t = EmOptions::default().tol)]
        tol: f64,
        /// Added to every covariance diagonal, in standardised units.
        #[arg(long, default_value_t = EmOptions::default().reg_covar)]
        reg_covar: f64,
        /// The sensor's wrench noise, σ of F_x,F_y,F_z (N) and M_x,M_y,M_z (N·m): no
        /// component's wrench variance is taken below its square (default: a measured
        /// Mini45's; 0,0,0,0,0,0 for no floor).
        #[arg(long, value_name = "FX,FY,FZ,MX,MY,MZ", value_delimiter = ',', value_parser = parse_noise, default_values_t = host::learn::MINI45_WRENCH_NOISE)]
        wrench_noise: Vec<f64>,
        /// Threads (default: all cores).
        #[arg(long, default_value_t = default_threads())]
        threads: usize,
        /// Project every component onto Theorem 1's structure: no M_z column in its
        /// admittance, zero preload (see docs/learning.md).
        #[arg(long)]
        theorem1_structure: bool,
    },
    /// Corrective velocities for tip wrenches through a model (CSV in, CSV out).
    ///
    /// Input columns Fx,Fy,Fz,Mx,My,Mz; output columns vx,vy,wx,wy.
    Predict {
        /// The model file.
        model: PathBuf,
        /// The wrenches.
        wrenches: PathBuf,
        /// Where to write the velocities (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Use the f64 reference path instead of the cell's f32 evaluator.
        #[arg(long = "f64")]
        use_f64: bool,
    },
    /// Mean log-likelihood per sample of joint samples under a model.
    Score {
        /// The model file.
        model: PathBuf,
        /// The samples (columns as for `fit`).
        samples: PathBuf,
    },
    /// The model's prediction error on held-out demonstration logs (the paper's
    /// 0.213 ± 2.2 mm/s figure), through the shared f32 evaluator; `--plot` draws
    /// demonstrated against predicted lateral velocity of the first log (Fig. 10).
    Eval {
        /// The model file.
        model: PathBuf,
        /// Demonstration logs (from `pegctl record`, or `teach`'s `out/demos/`).
        #[arg(required = true)]
        logs: Vec<PathBuf>,
        /// Write the Fig. 10-style PNG here.
        #[arg(long)]
        plot: Option<PathBuf>,
    },
    /// Dynamic Time Warping of two sequences with the same columns: prints the cost
    /// (sqrt of the summed squared distances along the path) and the path.
    Dtw {
        /// The first sequence.
        a: PathBuf,
        /// The second sequence.
        b: PathBuf,
        /// Sakoe–Chiba band half-width in samples (default: exact DTW).
        #[arg(long)]
        band: Option<usize>,
        /// Standardise every channel (pooled over both sequences) first.
        #[arg(long)]
        standardise: bool,
    },
}

/// A noise σ: finite and not negative.
fn parse_noise(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        _ => Err(format!("{s:?} is not a noise (a finite σ ≥ 0)")),
    }
}

fn parse_k_range(s: &str) -> Result<(usize, usize), String> {
    let (lo, hi) = s
        .split_once("..")
        .ok_or_else(|| format!("{s:?}: expected MIN..MAX, e.g. 5..16"))?;
    let parse = |t: &str| t.trim().parse::<usize>().map_err(|e| format!("{t:?}: {e}"));
    let (lo, hi) = (parse(lo)?, parse(hi)?);
    if lo == 0 || lo > hi || hi > CELL_CAPACITY {
        return Err(format!(
            "{s:?}: need 1 ≤ MIN ≤ MAX ≤ {CELL_CAPACITY} (the cell's evaluator capacity)"
        ));
    }
    Ok((lo, hi))
}

fn read_samples(path: &Path) -> Result<Vec<JointSample>, csv::CsvError> {
    Table::read(path)?.select(&JOINT_CHANNELS)
}

fn load_model(path: &Path) -> Result<ModelFile, Box<dyn std::error::Error>> {
    let file = ModelFile::load(path)?;
    // Only models the cell can run are used here.
    file.compile(path)?;
    Ok(file)
}

/// `pegctl learn eval`: each log read back, processed with the geometry its header
/// records, and predicted; one line per log, one for all, and the optional plot.
fn evaluate(model: &Path, logs: &[PathBuf], plot: Option<&Path>) -> CliResult {
    let gmr = load_model(model)?.compile(model)?;
    let mut all = eval::Errors::default();
    let mut first: Option<Vec<JointSample>> = None;
    for path in logs {
        let samples = match chain::contact_samples_of(path) {
            Ok(s) => s,
            Err(e) => {
                println!("{}: skipped: {e}", path.display());
                continue;
            }
        };
        let mut errors = eval::Errors::default();
        errors.add(&gmr, &samples);
        println!("{}: {}", path.display(), errors.summary());
        all.values.extend(errors.values);
        first.get_or_insert(samples);
    }
    println!("all: {}", all.summary());
    if let (Some(path), Some(samples)) = (plot, first) {
        eval::fig10(&gmr, &samples, path)?;
        println!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs one `pegctl learn` command.
pub fn run(cmd: LearnCommand) -> CliResult {
    match cmd {
        LearnCommand::Fit {
            samples,
            out,
            components,
            bic,
            init,
            seed,
            restarts,
            em_starts,
            max_iter,
            tol,
            reg_covar,
            wrench_noise,
            threads,
            theorem1_structure,
        } => {
            let noise: [f64; 6] = wrench_noise.as_slice().try_into().map_err(|_| {
                format!(
                    "--wrench-noise takes six values (F_x,F_y,F_z,M_x,M_y,M_z), not {}",
                    wrench_noise.len()
                )
            })?;
            let options = FitOptions {
                components: components.into(),
                seed,
                kmeans_restarts: restarts,
                em_starts,
                em: EmOptions {
                    max_iter,
                    tol,
                    reg_covar,
                    noise: host::learn::joint_noise(noise),
                    threads: threads.max(1),
                },
            };
            fit(
                &samples,
                &out,
                &options,
                bic,
                init.as_deref(),
                theorem1_structure,
            )
        }
        LearnCommand::Predict {
            model,
            wrenches,
            out,
            use_f64,
        } => predict(&model, &wrenches, out.as_deref(), use_f64),
        LearnCommand::Score { model, samples } => {
            let file = load_model(&model)?;
            let data = read_samples(&samples)?;
            let ll = gmm::mean_log_likelihood(&file.mixture, &data, default_threads())?;
            println!("{ll}");
            Ok(ExitCode::SUCCESS)
        }
        LearnCommand::Eval { model, logs, plot } => evaluate(&model, &logs, plot.as_deref()),
        LearnCommand::Dtw {
            a,
            b,
            band,
            standardise,
        } => {
            let (ta, tb) = (Table::read(&a)?, Table::read(&b)?);
            if ta.columns != tb.columns {
                return Err(format!(
                    "{} and {} have different columns ({:?} vs {:?})",
                    a.display(),
                    b.display(),
                    ta.columns,
                    tb.columns
                )
                .into());
            }
            let dim = ta.columns.len();
            let (mut sa, mut sb) = (ta.flat(), tb.flat());
            if standardise {
                let mut s = dtw::standardise(&[&sa, &sb], dim)?.into_iter();
                (sa, sb) = (s.next().unwrap_or_default(), s.next().unwrap_or_default());
            }
            let alignment = dtw::dtw(&sa, &sb, dim, band)?;
            println!("cost,{}", alignment.cost);
            println!("i,j");
            for (i, j) in alignment.path {
                println!("{i},{j}");
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// A progress bar on standard error over EM's iterations (drawn only on a terminal).
fn progress_bar() -> (indicatif::ProgressBar, impl FnMut(Progress)) {
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let handle = bar.clone();
    let observe = move |p: Progress| match p {
        Progress::Initialising { components } => {
            handle.set_prefix(format!("K = {components}: K-means++"));
            handle.set_position(0);
            handle.set_message("");
        }
        Progress::Iteration {
            components,
            iteration,
            max_iter,
            change,
        } => {
            handle.set_prefix(format!("K = {components}: EM"));
            handle.set_length(max_iter as u64);
            handle.set_position(iteration as u64);
            handle.set_message(format!("Δ log-likelihood {change:.2e}"));
        }
    };
    (bar, observe)
}

/// The fit's samples: one CSV, or demonstration logs through the learning chain.
fn read_fit_input(paths: &[PathBuf]) -> Result<Vec<JointSample>, Box<dyn std::error::Error>> {
    let is_log = |p: &PathBuf| p.extension().is_some_and(|e| e == "log");
    match paths {
        [csv] if !is_log(csv) => Ok(read_samples(csv)?),
        _ if paths.iter().all(is_log) => {
            let demos = chain::read_demonstrations(paths);
            for (path, e) in &demos.skipped {
                println!("{}: skipped: {e}", path.display());
            }
            let prepared = chain::prepare(&demos.samples, TimeBase::Resampled)?;
            println!(
                "{} demonstrations, each resampled in time onto {} samples",
                prepared.demonstrations, prepared.reference_length
            );
            Ok(prepared.samples)
        }
        _ => Err("give one CSV of samples, or demonstration logs (.log) only".into()),
    }
}

fn fit(
    samples: &[PathBuf],
    out: &Path,
    options: &FitOptions,
    bic: Option<(usize, usize)>,
    init: Option<&Path>,
    theorem1_structure: bool,
) -> CliResult {
    let data = read_fit_input(samples)?;
    let components = match (init, bic) {
        (Some(path), _) => Components::From(load_model(path)?.mixture),
        (None, Some((lo, hi))) => Components::Bic(lo..=hi),
        (None, None) => Components::Fixed,
    };
    let options = LearnOptions {
        fit: *options,
        components,
        theorem1_structure,
    };
    let (bar, mut observe) = progress_bar();
    let learned = chain::learn(&data, &options, &mut observe);
    bar.finish_and_clear();
    let learned = learned?;
    for (k, score) in learned.bic.iter().flatten() {
        match score {
            Ok(b) => println!("K = {k:2}: BIC {b:.1}"),
            Err(e) => println!("K = {k:2}: not fitted: {e}"),
        }
    }
    let result = &learned.fit;
    let k = result.mixture.len();
    if !result.converged {
        eprintln!(
            "warning: EM did not converge within {} iterations (tol {})",
            options.fit.em.max_iter, options.fit.em.tol
        );
    }
    println!(
        "K = {k}: mean log-likelihood {:.6} per sample after {} EM iterations ({})",
        result.mean_log_likelihood,
        result.history.len(),
        if result.converged {
            "converged"
        } else {
            "NOT converged"
        },
    );
    if let Some(ll) = learned.projected_log_likelihood {
        println!(
            "projected onto Theorem 1's structure (no M_z column, zero preload): mean log-likelihood {ll:.6} per sample"
        );
    }
    let source = match samples {
        [one] => format!("learned: pegctl learn fit {}", one.display()),
        many => format!(
            "learned: pegctl learn fit {} demonstration logs",
            many.len()
        ),
    };
    // Never written unless the cell can run it.
    learned.save(&source, out)?;
    println!("wrote {}", out.display());
    Ok(ExitCode::SUCCESS)
}

fn predict(model: &Path, wrenches: &Path, out: Option<&Path>, use_f64: bool) -> CliResult {
    let file = load_model(model)?;
    let table = Table::read(wrenches)?;
    let inputs = table.select(&WRENCH_CHANNELS)?;
    let gmr = file.compile(model)?;
    let regression = Regression64::new(&file.mixture)?;
    let velocities = inputs
        .iter()
        .zip(&table.lines)
        .map(|(w, &line)| {
            let v = if use_f64 {
                regression.predict(w, line).map_err(|e| e.to_string())
            } else {
                let wrench: Wrench<Tip> = Wrench::from_array(w.map(|x| x as f32));
                gmr.evaluate(&wrench)
                    .map(|v| v.map(f64::from))
                    .map_err(|e| e.to_string())
            };
            v.map_err(|e| format!("{}: line {line}: {e}", wrenches.display()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    csv::write(out, &VELOCITY_CHANNELS, &velocities)?;
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn k_ranges_parse_within_the_cell_capacity() {
        assert_eq!(parse_k_range("5..16"), Ok((5, 16)));
        assert!(parse_k_range("0..3").is_err());
        assert!(parse_k_range("3..17").is_err());
        assert!(parse_k_range("9..3").is_err());
        assert!(parse_k_range("9").is_err());
    }
}
