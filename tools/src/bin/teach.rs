//! `teach`: the teaching half of the pipeline in the virtual cell (`tools::experiment::teach`):
//! simulated demonstrations → logs → learning → model → stability → held-out error.
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use tools::experiment::demonstrator::{Expert, Variability};
use tools::experiment::teach::{TeachOptions, teach};

#[derive(Parser)]
#[command(
    about = "Teach in the virtual cell: simulated demonstrations → learning → model → stability"
)]
struct Args {
    /// Demonstrations to learn from.
    #[arg(long, default_value_t = TeachOptions::default().demos)]
    demos: u64,
    /// Further demonstrations held out to measure the prediction error.
    #[arg(long, default_value_t = TeachOptions::default().held_out)]
    held_out: u64,
    /// Mixture components (default: the K of the curve with the lowest validation error).
    #[arg(long)]
    components: Option<usize>,
    /// Added to every covariance diagonal, in standardised units.
    #[arg(long, default_value_t = TeachOptions::default().reg_covar)]
    reg_covar: f64,
    /// Fit the DTW-warped demonstrations instead of time-resampled ones (see `tools::experiment::teach`).
    #[arg(long)]
    warp: bool,
    /// Seed of the first demonstration (the others follow).
    #[arg(long, default_value_t = TeachOptions::default().seed)]
    seed: u64,
    /// Output folder.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// The K values whose validation error and BIC are reported, and K chosen from
    /// (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = tools::experiment::teach::K_CURVE)]
    k_curve: Vec<usize>,
    /// The simulated person's straightening by eye while the peg touches, 1/s (the
    /// default person's 0.2; an analysis knob of the virtual person).
    #[arg(long)]
    contact_align_rate: Option<f64>,
    /// The simulated person's tremor amplitude, µm (an analysis knob of the virtual
    /// person; default `Variability::default`'s).
    #[arg(long)]
    tremor_um: Option<f64>,
}

fn main() -> ExitCode {
    let a = Args::parse();
    let options = TeachOptions {
        demos: a.demos,
        held_out: a.held_out,
        components: a.components,
        reg_covar: a.reg_covar,
        warp: a.warp,
        seed: a.seed,
        out: a.out,
        k_curve: a.k_curve,
        expert: Expert {
            contact_align_rate: a
                .contact_align_rate
                .unwrap_or(Expert::default().contact_align_rate),
            ..Expert::default()
        },
        variability: Variability {
            tremor: (
                a.tremor_um
                    .map_or(Variability::default().tremor.0, |um| um * 1e-6),
                Variability::default().tremor.1,
            ),
            ..Variability::default()
        },
    };
    match teach(&options) {
        Ok(taught) if taught.stable() => ExitCode::SUCCESS,
        Ok(_) => ExitCode::from(3),
        Err(e) => {
            eprintln!("teach: {e}");
            ExitCode::from(2)
        }
    }
}
