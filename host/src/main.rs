//! `pegctl`: the cell PC's command line.
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use host::model::{ModelFile, synthetic_mixture};
use host::report::{self, StabilitySettings};
use shared::admittance::FeedLaw;

#[derive(Parser)]
#[command(
    name = "pegctl",
    version,
    about = "Teach a robot peg-in-hole insertion by demonstration"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Model files.
    #[command(subcommand)]
    Model(ModelCommand),
    /// Learning from demonstrations: fit, predict, score, DTW.
    #[command(subcommand)]
    Learn(host::learn::cli::LearnCommand),
    /// The HDD's sample stream (serial device, pty or file): rate, gaps, CRC errors.
    Hdd(host::hdd::HddArgs),
    /// Record one trial (HDD stream + motion-capture poses) into a demonstration log.
    Record(host::record::RecordArgs),
    /// A demonstration log to CSV files and/or MCAP (Foxglove).
    Export(host::record::ExportArgs),
    /// Insertions on a real cell: the FANUC over Stream Motion, the Mini45 on SocketCAN,
    /// the model checked against Theorem 1 first (docs/controller.md, `pegctl run`).
    /// Exits with 1 when a trial aborted, 3 when the model is refused.
    Run {
        /// The cell's configuration (host/examples/cell.toml).
        #[arg(long)]
        config: PathBuf,
        /// Trials to run; the run stops at the first abort.
        #[arg(long, default_value_t = 1)]
        trials: u32,
        /// Run a model Theorem 1 does not show stable.
        #[arg(long)]
        allow_unstable: bool,
    },
    /// The whole teach-and-insert pipeline in the virtual cell, no hardware: runs
    /// `pegctl-demo` (from the `tools` package, installed beside `pegctl`) with these
    /// arguments; `pegctl demo --help` shows its options.
    #[command(disable_help_flag = true)]
    Demo {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// The Mini45 on a SocketCAN interface (`can0` at the cell, `vcan0` in tests).
    Sensor {
        #[command(flatten)]
        bus: SensorArgs,
        #[command(subcommand)]
        command: SensorCommand,
    },
}

#[derive(Args)]
struct SensorArgs {
    /// SocketCAN interface.
    #[arg(long, default_value = "can0")]
    interface: String,
    /// The sensor board's CAN base identifier (0x20 from the factory).
    #[arg(long, default_value = "0x20", value_parser = parse_byte)]
    base_id: u8,
    /// Deadline for each answer, µs.
    #[arg(long, default_value_t = 2000)]
    timeout_us: u64,
}

#[derive(Subcommand)]
enum SensorCommand {
    /// Serial number, firmware, units, counts per unit and the calibration matrix.
    Info,
    /// Stream converted wrenches (sensor frame) with sample counts and drops.
    Read {
        /// Polls per second.
        #[arg(long, default_value_t = 100.0)]
        rate: f64,
        /// Number of polls.
        #[arg(long, default_value_t = 100)]
        count: u64,
        /// Bias file from `pegctl sensor bias`; without it the raw offsets remain.
        #[arg(long)]
        bias: Option<PathBuf>,
    },
    /// Average the gauges at no load and store them as the bias.
    Bias {
        /// Samples to average.
        #[arg(long, default_value_t = 200)]
        samples: usize,
        /// Where to store it.
        #[arg(long, default_value = "bias.json")]
        out: PathBuf,
    },
}

/// `pegctl demo`: the virtual cell lives in the `tools` package, which depends on this
/// one, so the demo is a sibling executable (as `cargo foo` runs `cargo-foo`):
/// `pegctl-demo` beside this executable, else on `PATH`. docs/decisions.md says why.
fn demo(args: &[String]) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let beside = std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().map(|dir| dir.join("pegctl-demo")))
        .filter(|p| p.is_file());
    let program = beside.unwrap_or_else(|| PathBuf::from("pegctl-demo"));
    let status = std::process::Command::new(&program)
        .args(args)
        .status()
        .map_err(|e| {
            format!(
                "{}: {e} (build it with `cargo build --release -p tools --bin pegctl-demo`)",
                program.display()
            )
        })?;
    Ok(match status.code() {
        Some(0) => ExitCode::SUCCESS,
        Some(code) => ExitCode::from(u8::try_from(code).unwrap_or(2)),
        None => return Err(format!("pegctl-demo: {status}").into()),
    })
}

fn parse_byte(s: &str) -> Result<u8, String> {
    let v = match s.strip_prefix("0x") {
        Some(hex) => u8::from_str_radix(hex, 16),
        None => s.parse(),
    };
    v.map_err(|e| format!("{s}: {e}"))
}

#[derive(Subcommand)]
enum ModelCommand {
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
    /// Verify a model file, check Theorem 1, and show its dampers and probe commands.
    /// Exits with status 3 when Theorem 1 is not shown to hold.
    Report {
        /// The model file.
        path: PathBuf,
        #[command(flatten)]
        stability: StabilityArgs,
    },
}

/// The loop model for Theorem 1 (see docs/conventions.md).
#[derive(Args, Clone, Copy)]
struct StabilityArgs {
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

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("pegctl: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<ExitCode, Box<dyn std::error::Error>> {
    match cli.command {
        Command::Model(ModelCommand::Synth { out, seed }) => {
            let provenance = format!(
                "synthetic (pegctl model synth --seed {seed}); not learned from demonstrations"
            );
            ModelFile::new(provenance, synthetic_mixture(seed)).save(&out)?;
            println!("wrote {}", out.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Model(ModelCommand::Report { path, stability }) => report_model(&path, &stability),
        Command::Model(ModelCommand::Compile { path, out }) => {
            let gmr = ModelFile::load(&path)?.compile(&path)?;
            host::model::CompiledModel::save(&gmr, &out)?;
            // Read it back: what was written is what loads.
            let back = host::model::CompiledModel::load(&out)?;
            println!(
                "wrote {} (K = {}, verified on reading back)",
                out.display(),
                back.len()
            );
            Ok(ExitCode::SUCCESS)
        }
        Command::Learn(cmd) => host::learn::cli::run(cmd),
        Command::Hdd(args) => host::hdd::run(args),
        Command::Record(args) => host::record::run_record(args),
        Command::Export(args) => host::record::run_export(args),
        Command::Run {
            config,
            trials,
            allow_unstable,
        } => run_cell(&config, trials, allow_unstable),
        Command::Sensor { bus, command } => sensor(&bus, command),
        Command::Demo { args } => demo(&args),
    }
}

/// `pegctl run`: the checks in order (model, sensor, robot), then the trials.
fn run_cell(
    path: &Path,
    trials: u32,
    allow_unstable: bool,
) -> Result<ExitCode, Box<dyn std::error::Error>> {
    use host::controller::run::{self, RunError};
    let config = host::controller::config::RunConfig::load(path)?;
    let mut out = std::io::stdout();
    let model = match run::check_model(&config, allow_unstable, &mut out) {
        Ok(model) => model,
        Err(e @ RunError::Unstable { .. }) => {
            eprintln!("pegctl: {e}");
            return Ok(ExitCode::from(3));
        }
        Err(e) => return Err(e.into()),
    };
    let mut sensor = run::open_sensor(&config, &mut out)?;
    let summary = run::run_trials(&config, &model, &mut sensor, trials, &mut out)?;
    let stats = sensor.stats();
    println!(
        "sensor: {} polls, {} failed, {} ticks overrun, longest poll {} µs",
        stats.polls, stats.failures, stats.overruns, stats.longest_poll_us
    );
    Ok(if summary.aborted() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

fn sensor(
    bus: &SensorArgs,
    command: SensorCommand,
) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let mut session = host::sensor::open(&bus.interface, bus.base_id, bus.timeout_us)?;
    match command {
        SensorCommand::Info => print!("{}", host::sensor::describe(session.info())),
        SensorCommand::Bias { samples, out } => {
            let gauges = session
                .take_bias(samples)
                .map_err(host::sensor::SensorError::from)?;
            let serial = session.info().serial_str().to_string();
            host::sensor::BiasFile {
                serial,
                gauges,
                samples,
            }
            .save(&out)?;
            println!(
                "bias {gauges:?} from {samples} samples, stored in {}",
                out.display()
            );
        }
        SensorCommand::Read { rate, count, bias } => {
            if let Some(path) = bias {
                let serial = session.info().serial_str().to_string();
                session.set_bias(host::sensor::BiasFile::load(&path, &serial)?.gauges);
            }
            println!("      #    Fx (N)    Fy (N)    Fz (N)  Mx (N·m)  My (N·m)  Mz (N·m)");
            let stats = host::sensor::read_at_rate(&mut session, rate, count, |k, r| match r {
                Ok(w) => {
                    let a = w.to_array();
                    println!(
                        "{k:>7} {:>9.3} {:>9.3} {:>9.3} {:>9.4} {:>9.4} {:>9.4}",
                        a[0], a[1], a[2], a[3], a[4], a[5]
                    );
                }
                Err(e) => println!("{k:>7} no sample: {e:?}"),
            });
            let s = session.stats();
            println!(
                "{} polls, {} samples, {} dropped, {} ticks overrun; {} stale and {} foreign frames ignored",
                stats.polls,
                stats.samples,
                stats.dropped,
                stats.overruns,
                s.stale_frames,
                s.ignored_frames
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn report_model(path: &Path, args: &StabilityArgs) -> Result<ExitCode, Box<dyn std::error::Error>> {
    let file = ModelFile::load(path)?;
    let gmr = file.compile(path)?;
    let feed = args.feed();
    println!(
        "model {}: K = {} components, checksum {} verified",
        path.display(),
        gmr.len(),
        file.checksum
    );
    println!("provenance: {}", file.provenance);
    let (stability, text) = report::stability(&gmr, &feed, &args.settings());
    println!();
    print!("{text}");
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
    Ok(if stability.holds() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    })
}
