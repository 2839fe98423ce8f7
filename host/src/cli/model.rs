//! `pegctl model`: synthetic models, compiled models, stability reports.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Subcommand};
use host::loop_settings::LoopSettings;
use host::model::{CompiledModel, ModelFile, synthetic_mixture};
use host::report::{self, StabilitySettings};
use shared::admittance::FeedLaw;

use super::CliResult;

#[derive(Subcommand)]
pub enum ModelCommand {
    /// Write a synthetic 15-component state-varying admittance (not learned).
    Synth {
        /// The model file to write.
        #[arg(long)]
        out: PathBuf,
        /// Seed for the ±20 % gain variation.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Compile a model file into the evaluator's own file (`.gmr`: postcard + CRC),
    /// which loads with no linear algebra.
    Compile {
        /// The model file.
        path: PathBuf,
        /// The compiled file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Verify a model file, check Theorem 1 and the delay-aware check of the robot's
    /// sampled loop, and show its dampers and probe commands. Exits with status 3
    /// when either check fails.
    Report {
        /// The model file.
        path: PathBuf,
        #[command(flatten)]
        stability: StabilityArgs,
        /// The robot loop of the delay check: `j519-8ms` (Stream Motion at 8 ms: one
        /// buffered command, 16 ms servo latency and 25 Hz bandwidth assumed),
        /// `j519-4ms`, `paper` (a 1 kHz torque-level velocity PI, 2 ms delay, on a
        /// 10 kg arm with K_P 1000 N·s/m and K_I 1 N/m, all assumed: the contact loads
        /// the arm), or `none`; every preset closes the loop against the sourced
        /// chain stiffness, 3.3e5–2.7e6 N/m lateral (docs/cell-parameters.md), with a
        /// 6 dB gain margin (docs/controller.md).
        #[arg(long = "loop", default_value = "j519-8ms", value_parser = ["j519-8ms", "j519-4ms", "paper", "none"])]
        robot_loop: String,
    },
}

/// The loop model for Theorem 1 (see docs/conventions.md).
#[derive(Args, Clone, Copy)]
pub struct StabilityArgs {
    /// Environment damping on the linear axes, N·s/m.
    #[arg(long, default_value_t = StabilitySettings::default().kd_linear)]
    kd_linear: f64,
    /// Environment damping on the rotational axes, N·m·s/rad.
    #[arg(long, default_value_t = StabilitySettings::default().kd_angular)]
    kd_angular: f64,
    /// Position gain K_I on every axis.
    #[arg(long, default_value_t = StabilitySettings::default().ki)]
    ki: f64,
    /// Largest preload |b^i| taken as zero for condition (14), m/s or rad/s.
    #[arg(long, default_value_t = StabilitySettings::default().preload_tolerance)]
    preload_tolerance: f64,
    /// Feed speed, m/s.
    #[arg(long, default_value_t = FeedLaw::default().feed_speed)]
    feed_speed: f32,
    /// Axial force at which the feed stops, N.
    #[arg(long, default_value_t = FeedLaw::default().stop_force)]
    stop_force: f32,
}

impl StabilityArgs {
    fn settings(&self) -> StabilitySettings {
        StabilitySettings {
            kd_linear: self.kd_linear,
            kd_angular: self.kd_angular,
            ki: self.ki,
            preload_tolerance: self.preload_tolerance,
        }
    }
    fn feed(&self) -> FeedLaw {
        FeedLaw {
            feed_speed: self.feed_speed,
            stop_force: self.stop_force,
        }
    }
}

/// Runs one `pegctl model` command.
pub fn run(command: ModelCommand) -> CliResult {
    match command {
        ModelCommand::Synth { out, seed } => {
            let provenance = format!(
                "synthetic (pegctl model synth --seed {seed}); not learned from demonstrations"
            );
            ModelFile::new(provenance, synthetic_mixture(seed)).save(&out)?;
            println!("wrote {}", out.display());
            Ok(ExitCode::SUCCESS)
        }
        ModelCommand::Report {
            path,
            stability,
            robot_loop,
        } => report_model(&path, &stability, &robot_loop),
        ModelCommand::Compile { path, out } => {
            let gmr = ModelFile::load(&path)?.compile(&path)?;
            CompiledModel::save(&gmr, &out)?;
            // Read it back: what was written is what loads.
            let back = CompiledModel::load(&out)?;
            println!(
                "wrote {} (K = {}, verified on reading back)",
                out.display(),
                back.len()
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn report_model(path: &Path, args: &StabilityArgs, robot_loop: &str) -> CliResult {
    let (file, stored_checksum, stored_version) = ModelFile::load_verified(path)?;
    let gmr = file.compile(path)?;
    let feed = args.feed();
    println!(
        "model {} (format version {stored_version}): K = {} components, checksum {stored_checksum} verified",
        path.display(),
        gmr.len(),
    );
    println!("provenance: {}", file.provenance);
    let (stability, text) = report::stability(&gmr, &feed, &args.settings());
    println!();
    print!("{text}");
    let delay_holds = match LoopSettings::preset(robot_loop) {
        Some(settings) => {
            let (delay, text) = report::delay(&gmr, &feed, &settings?)?;
            println!();
            print!("{text}");
            delay.holds()
        }
        None => true,
    };
    println!();
    println!("dampers (the paper's physical reading, eqs. 6–10):");
    print!("{}", report::components(&gmr, &stability));
    println!();
    println!(
        "commanded tip twist for probe contact wrenches (feed {} mm/s, stop at {} N):",
        feed.feed_speed * 1e3,
        feed.stop_force
    );
    print!("{}", report::probes(&gmr, &feed));
    Ok(if stability.holds() && delay_holds {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    })
}
