//! `cargo bench -p tools --bench trials`: how fast whole trials run, as simulated
//! seconds per wall-clock second on one core, on the shipped `paper` cell with a
//! constant damper at the delay check's cap on the paper's feed (the controller, the
//! virtual Mini45 and the physics, as `pegctl demo` runs them), for the cases the
//! tables spend their time in (issue 24): a clean insertion, a 1° start, a start that
//! jams at the bore's entrance, and a slide down the chamfer from 1.5 mm off the axis.
//! The physics-only bench (`--bench physics`) lowers a peg on a soft mount with no
//! controller. Target (issue 24): ≥ 50× on each.
use std::time::Instant;

use tools::cell::cell_file::VirtualCell;
use tools::cell::misalignment::Misalignment;
use tools::experiment::calibration::{self, Controller};

/// The cases: name and start (tip offset m, tilt rad).
fn cases() -> [(&'static str, Misalignment); 4] {
    let (mm, deg) = (1e-3, 1f64.to_radians());
    [
        (
            "clean insertion (0.5 mm, 0.2°)",
            Misalignment {
                offset: [0.5 * mm, 0.0],
                tilt: [0.0, 0.2 * deg],
            },
        ),
        (
            "1° start (0.3 mm)",
            Misalignment {
                offset: [0.3 * mm, 0.0],
                tilt: [0.0, 1.0 * deg],
            },
        ),
        (
            "wedged at the entrance (3°)",
            Misalignment {
                offset: [0.8 * mm, -0.5 * mm],
                tilt: [2.5 * deg, -1.5 * deg],
            },
        ),
        (
            "chamfer slide (1.5 mm, 0°)",
            Misalignment {
                offset: [1.5 * mm, 0.0],
                tilt: [0.0, 0.0],
            },
        ),
    ]
}

fn main() {
    let Ok(cell) = VirtualCell::shipped("paper") else {
        eprintln!("!!! the shipped paper cell does not load");
        std::process::exit(2);
    };
    let gmr = match Controller::DamperAtCap.model(&cell) {
        Ok(g) => g,
        Err(e) => {
            eprintln!("!!! no damper at the cap: {e}");
            std::process::exit(2);
        }
    };
    // `cargo bench -p tools --bench trials -- jam` runs the cases whose name has "jam"
    // (cargo adds `--bench`).
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    println!("| case | outcome | simulated s | median | min | max | target |");
    println!("|---|---|---:|---:|---:|---:|---:|");
    let chosen = cases()
        .into_iter()
        .filter(|(name, _)| filter.is_empty() || filter.iter().any(|f| name.contains(f.as_str())));
    for (name, start) in chosen {
        let mut rates = Vec::new();
        let mut last = None;
        for _ in 0..4 {
            let t = Instant::now();
            let run = calibration::trial(&gmr, &cell, &start, Default::default());
            let wall = t.elapsed().as_secs_f64();
            match run {
                Ok(trial) => {
                    rates.push(trial.report.duration / wall);
                    last = Some(trial);
                }
                Err(e) => {
                    eprintln!("!!! {name}: the cell did not start: {e:?}");
                    std::process::exit(2);
                }
            }
        }
        rates.sort_by(f64::total_cmp);
        if let Some(t) = last {
            println!(
                "| {name} | {} | {:.2} | {:.1}× | {:.1}× | {:.1}× | ≥ 50× |",
                t.report.outcome.name(),
                t.report.duration,
                rates[rates.len() / 2],
                rates[0],
                rates[rates.len() - 1]
            );
        }
    }
}
