//! The command line, a layer above the library: clap's structs live here and
//! nowhere else; each command turns its arguments into the library's option structs,
//! calls it, and prints what it returns.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod demo;
mod export;
mod hdd;
mod identify;
mod learn;
mod model;
mod record;
mod run;
mod sensor;

/// What every command returns: its exit status, or an error printed as `pegctl: …`
/// (status 2).
pub type CliResult = Result<ExitCode, Box<dyn std::error::Error>>;

#[derive(Parser)]
#[command(
    name = "pegctl",
    version,
    about = "Teach a robot peg-in-hole insertion by demonstration"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Model files.
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// Learning from demonstrations: fit, predict, score, DTW.
    #[command(subcommand)]
    Learn(learn::LearnCommand),
    /// The HDD's sample stream (serial device, pty or file): rate, gaps, CRC errors.
    Hdd(hdd::HddArgs),
    /// Record one trial (HDD stream + motion-capture poses) into a demonstration log.
    Record(record::RecordArgs),
    /// A demonstration log to CSV files and/or MCAP (Foxglove).
    Export(export::ExportArgs),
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
    /// Measures on the cell what the delay-aware check assumes (beyond the paper): a slow
    /// press on the top face (the axial stiffness) and a small step (the setpoint-to-force
    /// delay and the servo's bandwidth), per the cell file's `[identify]` table.
    Identify {
        /// The cell's configuration (host/examples/cell.toml).
        #[arg(long)]
        config: PathBuf,
        /// Write the measured values into the file's `[delay]` table.
        #[arg(long)]
        write: bool,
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
        bus: sensor::SensorArgs,
        #[command(subcommand)]
        command: sensor::SensorCommand,
    },
}

impl Cli {
    /// Whether the command moves the robot (`run`, `identify`). Those keep SIGPIPE
    /// ignored: a closed output fails their writes with an error the controller
    /// handles, and the robot is stopped by the controller, never by a signal.
    pub fn moves_robot(&self) -> bool {
        matches!(self.command, Command::Run { .. } | Command::Identify { .. })
    }
}

/// Runs the command.
pub fn run(cli: Cli) -> CliResult {
    match cli.command {
        Command::Model(command) => model::run(command),
        Command::Learn(command) => learn::run(command),
        Command::Hdd(args) => hdd::run(args),
        Command::Record(args) => record::run(args),
        Command::Export(args) => export::run(args),
        Command::Run {
            config,
            trials,
            allow_unstable,
        } => run::run(&config, trials, allow_unstable),
        Command::Identify { config, write } => identify::run(&config, write),
        Command::Sensor { bus, command } => sensor::sensor(&bus, command),
        Command::Demo { args } => demo::run(&args),
    }
}
