//! `pegctl-demo` (`pegctl demo` runs it): the whole pipeline in the virtual cell with no
//! hardware (`tools::demo`): teach from simulated demonstrations, then Table I's four
//! conditions with baselines, beside the paper's figures.
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use tools::demo::{DemoOptions, run};

#[derive(Parser)]
#[command(
    name = "pegctl demo",
    bin_name = "pegctl demo",
    about = "Teach and insert in the virtual cell: Table I with baselines"
)]
struct Args {
    /// Seed of the whole run (demonstrations, fit, misalignments).
    #[arg(long, default_value_t = DemoOptions::default().seed)]
    seed: u64,
    /// Trials per condition and controller.
    #[arg(long, default_value_t = DemoOptions::default().trials)]
    trials: u64,
    /// Demonstrations to learn from.
    #[arg(long, default_value_t = DemoOptions::default().demos)]
    demos: u64,
    /// Trials run at once.
    #[arg(long, default_value_t = DemoOptions::default().jobs)]
    jobs: usize,
    /// Loop gain `A k τ` the capped models are held to (≤ 1/e: no overshoot).
    #[arg(long, default_value_t = DemoOptions::default().cap_margin)]
    cap_margin: f64,
    /// Trials per point of the clearance and friction sweeps (0: none).
    #[arg(long, default_value_t = DemoOptions::default().sweep_trials)]
    sweep_trials: u64,
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
}

fn main() -> ExitCode {
    let a = Args::parse();
    let options = DemoOptions {
        seed: a.seed,
        trials: a.trials,
        demos: a.demos,
        jobs: a.jobs,
        cap_margin: a.cap_margin,
        sweep_trials: a.sweep_trials,
        out: a.out,
        ..DemoOptions::default()
    };
    match run(&options) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pegctl demo: {e}");
            ExitCode::from(2)
        }
    }
}
