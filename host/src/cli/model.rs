//! `pegctl model`: synthetic models, compiled models, stability reports.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Subcommand};
use host::check::loop_settings::LoopSettings;
use host::check::report::{self, StabilitySettings};
use host::model::{CompiledModel, ModelFile, synthetic_mixture};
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
    /// Hold a model to the delay-aware check of a cell file's loop (`[delay]`, else
    /// the J519 preset at its cycle) on its feed: each component's admittance lowered
    /// until the check passes, and written with what was cut and why. When the file's
    /// feed fails the check's feed row, the feed that passes is derived, used and said
    /// (write it into the file's `[feed]`). Exits with status 3 if the check still
    /// fails the capped model.
    Cap {
        /// The model file.
        path: PathBuf,
        /// The cell file `pegctl run` runs (`host/examples/cell.toml`).
        #[arg(long)]
        config: PathBuf,
        /// The capped model file to write.
        #[arg(long)]
        out: PathBuf,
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
        ModelCommand::Cap { path, config, out } => cap_model(&path, &config, &out),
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

fn cap_model(path: &Path, config_path: &Path, out: &Path) -> CliResult {
    let file = ModelFile::load(path)?;
    file.compile(path)?;
    let config = host::controller::config::RunConfig::load(config_path)?;
    let loop_settings = config.delay()?;
    let (loops, margin) = loop_settings.loops()?;
    let cap = host::check::delay_check::derived_cap(&loops, margin)?;
    let feed = config.checked_feed();
    let derived = host::check::delay_check::derived_feed(&loops, margin, feed)?;
    println!(
        "the loop of {} allows at most {:.4} mm/s/N lateral and {:.3} °/s/N·m tilt (gain margin {:.2})",
        config_path.display(),
        cap.linear * 1e3,
        cap.angular.to_degrees(),
        margin.value()
    );
    let feed_note = if derived == feed {
        format!(
            "the file's feed ({:.3} mm/s, stopping at {} N) passes the feed row",
            feed.feed_speed * 1e3,
            feed.stop_force
        )
    } else {
        format!(
            "the file's feed ({:.3} mm/s) FAILS the feed row; capped on the feed that passes, {:.3} mm/s stopping at {} N: set [feed] speed_mm_s = {:.3}",
            feed.feed_speed * 1e3,
            derived.feed_speed * 1e3,
            derived.stop_force,
            derived.feed_speed * 1e3
        )
    };
    println!("{feed_note}");
    let held = host::check::capping::hold_to_check(&file.mixture, cap, &derived, &loop_settings)?;
    let cuts = held.cuts();
    for cut in &cuts {
        println!("  {cut}");
    }
    let provenance = format!(
        "{} | held to the delay check of {}'s loop by pegctl model cap: every component within {:.4} mm/s/N lateral and {:.3} °/s/N·m tilt; {}; {}",
        file.provenance,
        config_path.display(),
        cap.linear * 1e3,
        cap.angular.to_degrees(),
        if cuts.is_empty() {
            "no component lowered further".to_string()
        } else {
            format!("lowered further: {}", cuts.join("; "))
        },
        feed_note
    );
    ModelFile::new(provenance, held.mixture).save(out)?;
    println!(
        "wrote {}: the delay check {} it",
        out.display(),
        if held.holds { "passes" } else { "still FAILS" }
    );
    Ok(if held.holds {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    })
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
