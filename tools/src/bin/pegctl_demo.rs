//! `pegctl-demo` (`pegctl demo` runs it): the whole pipeline in the virtual cell with no
//! hardware (`tools::experiment::demo`): teach from simulated demonstrations, then Table I's four
//! conditions with baselines, beside the paper's figures.
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, ValueEnum};
use tools::cell::cell_file::VirtualCell;
use tools::cell::misalignment::MisalignmentDraw;
use tools::cell::robot::RobotProfile;
use tools::experiment::demo::{DemoOptions, TaskOverrides, run};

#[derive(Parser)]
#[command(
    name = "pegctl demo",
    bin_name = "pegctl demo",
    about = "Teach and insert in the virtual cell: Table I with baselines",
    after_help = "The cell: without --cell, the shipped tools/cells/<--robot>.toml (paper \
                  without --robot; stiff is j519 on the survey's stiff arm); with --cell \
                  FILE, that file, and --robot, if given, replaces its [robot] table (j519 \
                  and stiff: j519 at the file's cycle_ms if it names one, else 8 ms); \
                  --misalignment replaces its draw."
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
    /// The K values whose held-out error and BIC are reported beside the fit
    /// (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = DemoOptions::default().k_curve)]
    k_curve: Vec<usize>,
    /// Trials run at once.
    #[arg(long, default_value_t = DemoOptions::default().jobs)]
    jobs: usize,
    /// Gain margin the capped models keep in the delay-aware check of the run's loop
    /// (2: 6 dB).
    #[arg(long, default_value_t = DemoOptions::default().gain_margin)]
    gain_margin: f64,
    /// Trials per point of the clearance and friction sweeps (0: none).
    #[arg(long, default_value_t = DemoOptions::default().sweep_trials)]
    sweep_trials: u64,
    /// The virtual cell as a TOML file (tools/cells/*.toml are the shipped ones).
    #[arg(long, value_name = "FILE")]
    cell: Option<PathBuf>,
    /// The robot profile: the shipped cell of that name, or the profile replacing the
    /// --cell file's.
    #[arg(long, value_enum)]
    robot: Option<Robot>,
    /// How each condition's starts are drawn (replaces the cell's `misalignment.draw`).
    #[arg(long, value_enum)]
    misalignment: Option<Draw>,
    /// How far short of the 20 mm insertion depth the true depth may end in a success, mm.
    #[arg(long, default_value_t = DemoOptions::default().depth_tolerance * 1e3)]
    depth_tolerance_mm: f64,
    /// Multiplies every controller's jam time (a sweep of the assumed jam window;
    /// docs/physics.md).
    #[arg(long, default_value_t = 1.0)]
    jam_time_scale: f64,
    /// Replaces the supervisor's 40 N tip force limit, N (a sweep of the assumed limit).
    #[arg(long)]
    force_limit_n: Option<f32>,
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
}

#[derive(Clone, Copy, ValueEnum)]
enum Robot {
    Paper,
    J519,
    Stiff,
}

#[derive(Clone, Copy, ValueEnum)]
enum Draw {
    PerAxis,
    Radial,
}

/// The cell the arguments name, and where it came from.
fn cell(a: &Args) -> Result<(VirtualCell, String), String> {
    let robot_name = |r: Robot| match r {
        Robot::Paper => "paper",
        Robot::J519 => "j519",
        Robot::Stiff => "stiff",
    };
    let (mut cell, mut source) = match (&a.cell, a.robot) {
        (Some(path), _) => (
            VirtualCell::load(path).map_err(|e| e.to_string())?,
            path.display().to_string(),
        ),
        (None, robot) => {
            let name = robot.map_or("paper", robot_name);
            (
                VirtualCell::shipped(name).map_err(|e| e.to_string())?,
                format!("tools/cells/{name}.toml (shipped)"),
            )
        }
    };
    if let (Some(_), Some(robot)) = (&a.cell, a.robot) {
        cell.robot = match (robot, cell.robot) {
            (Robot::Paper, paper @ RobotProfile::Paper(_)) => paper,
            (Robot::Paper, _) => RobotProfile::paper(),
            (Robot::J519 | Robot::Stiff, j519 @ RobotProfile::J519 { .. }) => j519,
            (Robot::J519 | Robot::Stiff, _) => RobotProfile::j519(Duration::from_millis(8)),
        };
        source.push_str(&format!(", robot from --robot {}", robot_name(robot)));
    }
    if let Some(draw) = a.misalignment {
        cell.draw = match draw {
            Draw::PerAxis => MisalignmentDraw::PerAxis,
            Draw::Radial => MisalignmentDraw::Radial,
        };
        source.push_str(&format!(", draw from --misalignment {}", cell.draw.name()));
    }
    Ok((cell, source))
}

fn main() -> ExitCode {
    let a = Args::parse();
    if !(a.depth_tolerance_mm.is_finite() && (0.0..20.0).contains(&a.depth_tolerance_mm)) {
        eprintln!(
            "pegctl demo: --depth-tolerance-mm must be 0 to below 20, got {}",
            a.depth_tolerance_mm
        );
        return ExitCode::from(2);
    }
    if !(a.jam_time_scale.is_finite() && a.jam_time_scale > 0.0) {
        eprintln!(
            "pegctl demo: --jam-time-scale must be positive, got {}",
            a.jam_time_scale
        );
        return ExitCode::from(2);
    }
    if let Some(f) = a.force_limit_n.filter(|f| !(f.is_finite() && *f > 0.0)) {
        eprintln!("pegctl demo: --force-limit-n must be positive, got {f}");
        return ExitCode::from(2);
    }
    let (cell, cell_source) = match cell(&a) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("pegctl demo: {e}");
            return ExitCode::from(2);
        }
    };
    let options = DemoOptions {
        seed: a.seed,
        trials: a.trials,
        demos: a.demos,
        k_curve: a.k_curve,
        jobs: a.jobs,
        gain_margin: a.gain_margin,
        sweep_trials: a.sweep_trials,
        out: a.out,
        cell,
        cell_source,
        depth_tolerance: a.depth_tolerance_mm * 1e-3,
        task: TaskOverrides {
            jam_time_scale: a.jam_time_scale,
            force_limit: a.force_limit_n,
        },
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
