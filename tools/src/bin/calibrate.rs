//! `calibrate`: the arm's stiffness and damping ratio, over their sourced ranges, against
//! the paper's one measured trial (Figs. 12–13): each grid point's median figures over
//! the same starts beside the paper's, and where the paper's trial falls among each
//! point's trials (`tools::experiment::calibration`).
use std::process::ExitCode;

use clap::Parser;
use tools::cell::cell_file::VirtualCell;
use tools::cell::robot::{ARM_DAMPING_RANGE, ARM_STIFFNESS_RANGE};
use tools::experiment::calibration::{self, PAPER};
use tools::experiment::demo::models::feed_only;
use tools::experiment::demo::{DEPTH_TOLERANCE, INSERTION_DEPTH};

#[derive(Parser)]
#[command(about = "Calibrate the arm's stiffness and damping on the paper's Figs. 12-13")]
struct Args {
    /// The cell (a shipped name: paper, j519, stiff).
    #[arg(long, default_value = "paper")]
    cell: String,
    /// Starts per grid point (Table I (a)'s bounds).
    #[arg(long, default_value_t = 8)]
    starts: u64,
    /// Seed of the starts.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stiffness points over the sourced range.
    #[arg(long, default_value_t = 5)]
    stiffness_points: usize,
    /// Stiffnesses to run instead (N/m, comma-separated); one outside the sourced range
    /// is marked so.
    #[arg(long, value_delimiter = ',')]
    stiffness: Vec<f64>,
    /// Damping ratios to run instead (comma-separated).
    #[arg(long, value_delimiter = ',')]
    damping: Vec<f64>,
    /// Damping points over the sourced range.
    #[arg(long, default_value_t = 3)]
    damping_points: usize,
    /// Model file to run (default: a diagonal damper at the delay check's cap).
    #[arg(long)]
    model: Option<std::path::PathBuf>,
    /// Run the feed law alone (no admittance).
    #[arg(long)]
    feed_only: bool,
    /// Print every trial, not only each grid point's medians.
    #[arg(long)]
    each: bool,
    /// Trials at once.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
}

fn span(range: [f64; 2], n: usize) -> Vec<f64> {
    if n <= 1 {
        return vec![0.5 * (range[0] + range[1])];
    }
    (0..n)
        .map(|i| range[0] + (range[1] - range[0]) * i as f64 / (n - 1) as f64)
        .collect()
}

fn main() -> ExitCode {
    let a = Args::parse();
    let run = || -> Result<(), Box<dyn std::error::Error>> {
        let cell = VirtualCell::shipped(&a.cell)?;
        let controller = match (&a.model, a.feed_only) {
            (Some(path), _) => calibration::Controller::Model(Box::new(
                host::model::ModelFile::load(path)?.compile(path)?,
            )),
            (None, true) => calibration::Controller::Model(Box::new(feed_only()?)),
            (None, false) => calibration::Controller::DamperAtCap,
        };
        let stiffnesses = if a.stiffness.is_empty() {
            span(ARM_STIFFNESS_RANGE, a.stiffness_points)
        } else {
            a.stiffness.clone()
        };
        let grid: Vec<(f64, f64)> = stiffnesses
            .into_iter()
            .flat_map(|k| {
                let dampings = if a.damping.is_empty() {
                    span(ARM_DAMPING_RANGE, a.damping_points)
                } else {
                    a.damping.clone()
                };
                dampings.into_iter().map(move |z| (k, z))
            })
            .collect();
        let starts = calibration::starts(a.seed, a.starts);
        let points = calibration::sweep(
            &controller,
            &cell,
            &grid,
            &starts,
            INSERTION_DEPTH - DEPTH_TOLERANCE,
            a.jobs,
        )?;
        println!(
            "| k (N/m) | ζ | contact (s) | peak F (N) | peak M (N·m) | residual F (N) | residual M (N·m) | total (s) | inserted | distance |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|");
        let row = |label: String, f: &calibration::TrialFigures, ins: String, d: String| {
            println!(
                "| {label} | {:.2} | {:.2} | {:.3} | {:.2} | {:.4} | {:.2} | {ins} | {d} |",
                f.contact_at,
                f.peak_force,
                f.peak_torque,
                f.residual_force,
                f.residual_torque,
                f.total
            )
        };
        for p in &points {
            let mut at = cell;
            at.physics.structure =
                tools::cell::robot::lr_mate_structure(p.stiffness, p.damping_ratio);
            let (linear, angular) = calibration::cap(&at)?;
            println!(
                "  the check's cap here: lateral {:.3} mm/s/N, tilt {:.2} °/s/N·m",
                linear * 1e3,
                angular.to_degrees()
            );
            if a.each {
                for (f, m) in p.each.iter().zip(&starts) {
                    println!(
                        "  start ({:.2}, {:.2}) mm ({:.2}, {:.2})°: {} at true depth {:.2} mm, peak {:.2} N, {:.2} s",
                        m.offset[0] * 1e3,
                        m.offset[1] * 1e3,
                        m.tilt[0].to_degrees(),
                        m.tilt[1].to_degrees(),
                        f.outcome,
                        f.true_depth * 1e3,
                        f.peak_force,
                        f.total
                    );
                }
            }
            let outside =
                if (ARM_STIFFNESS_RANGE[0]..=ARM_STIFFNESS_RANGE[1]).contains(&p.stiffness) {
                    ""
                } else {
                    " (OUTSIDE the sourced range)"
                };
            row(
                format!("{:.3e}{outside} | {:.4}", p.stiffness, p.damping_ratio),
                &p.median,
                format!("{}/{}", p.inserted(), p.each.len()),
                format!("{:.3}", p.median.distance(&PAPER)),
            );
        }
        row("[P] | –".into(), &PAPER, "1/1".into(), "0".into());
        println!(
            "\nwhere [P]'s trial falls among each point's inserted trials (share at or below its figure):"
        );
        println!("| k (N/m) | ζ | peak F | peak M | residual F | residual M | total |");
        println!("|---|---|---|---|---|---|---|");
        for p in &points {
            println!(
                "| {:.3e} | {:.4} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
                p.stiffness,
                p.damping_ratio,
                p.share_below(|f| f.peak_force),
                p.share_below(|f| f.peak_torque),
                p.share_below(|f| f.residual_force),
                p.share_below(|f| f.residual_torque),
                p.share_below(|f| f.total)
            );
        }
        Ok(())
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("calibrate: {e}");
            ExitCode::FAILURE
        }
    }
}
