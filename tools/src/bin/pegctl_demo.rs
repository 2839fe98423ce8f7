//! `pegctl-demo` (`pegctl demo` runs it): the whole pipeline in the virtual cell with no
//! hardware. Simulated human demonstrations → processing → fit (K = 15) → stability
//! report → insertion trials through the virtual FANUC (Stream Motion over loopback
//! UDP, lock-step) and the virtual Mini45 (the CAN driver on an in-process bus), with
//! the controller `pegctl run` runs. Table I's four conditions beside the paper's
//! figures, with two baselines in the same run. docs/controller.md explains the results.
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use clap::Parser;
use host::learn::structure::{AdmittanceCap, cap_admittance};
use host::model::ModelFile;
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::{Matrix4, Matrix6, SMatrix};
use shared::gmr::{CellGmr, JointGaussian};
use tools::physics::sim::{CellConfig, JointParams};
use tools::teach::{TeachOptions, fit_structured, teach};
use tools::trials::{self, CellTrial, Summary, misalignment};

type Error = Box<dyn std::error::Error + Send + Sync>;

#[derive(Parser)]
#[command(about = "Teach and insert in the virtual cell: Table I with baselines")]
struct Args {
    /// Seed of the whole run (demonstrations, fit, misalignments).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Trials per condition and controller.
    #[arg(long, default_value_t = 25)]
    trials: u64,
    /// Demonstrations to learn from.
    #[arg(long, default_value_t = 50)]
    demos: u64,
    /// Trials run at once.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Loop gain `A k τ` the capped models are held to (≤ 1/e: no overshoot).
    #[arg(long, default_value_t = 0.3)]
    cap_margin: f64,
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
}

/// One of Table I's conditions: per-axis bounds of the start misalignment.
struct Condition {
    name: &'static str,
    offset_mm: f64,
    tilt_deg: f64,
    /// The paper's row: success %, cycle s, contact force N, contact torque N·m.
    paper: (f64, f64, f64, f64),
}

const CONDITIONS: [Condition; 4] = [
    Condition {
        name: "(a)",
        offset_mm: 1.0,
        tilt_deg: 1.0,
        paper: (100.0, 2.2, 1.87, 0.023),
    },
    Condition {
        name: "(b)",
        offset_mm: 2.0,
        tilt_deg: 1.0,
        paper: (100.0, 2.3, 2.03, 0.025),
    },
    Condition {
        name: "(c)",
        offset_mm: 1.0,
        tilt_deg: 3.0,
        paper: (96.0, 2.8, 1.91, 0.032),
    },
    Condition {
        name: "(d)",
        offset_mm: 2.0,
        tilt_deg: 3.0,
        paper: (96.0, 2.8, 2.21, 0.030),
    },
];

/// A controller under test.
struct Controller {
    name: &'static str,
    gmr: CellGmr,
}

/// The feed law alone: a one-component model with no lateral admittance.
fn feed_only() -> Result<CellGmr, Error> {
    let g = JointGaussian::from_admittance(
        1.0,
        [0.0; 6],
        &Matrix6::identity(),
        &SMatrix::<f64, 4, 6>::zeros(),
        [0.0; 4],
        &(Matrix4::identity() * 1e-6),
    );
    Ok(CellGmr::compile(&[g]).map_err(|e| format!("{e:?}"))?)
}

/// The cell the trials run in: the default physics on a compliant mount (docs/controller.md
/// says why).
fn trial_cell() -> CellConfig {
    CellConfig {
        joint: JointParams::soft(),
        ..CellConfig::default()
    }
}

/// Runs `count` trials of `condition` with `gmr` on `jobs` threads, in index order.
fn run_condition(
    gmr: &CellGmr,
    condition: &Condition,
    seed: u64,
    count: u64,
    jobs: usize,
    bar: &ProgressBar,
) -> Result<Vec<CellTrial>, Error> {
    let next = AtomicUsize::new(0);
    let mut results: Vec<(u64, Result<CellTrial, String>)> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..jobs.max(1))
            .map(|_| {
                s.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed) as u64;
                        if k >= count {
                            break done;
                        }
                        let m = misalignment(
                            seed,
                            k,
                            condition.offset_mm * 1e-3,
                            condition.tilt_deg.to_radians(),
                        );
                        let trial =
                            trials::run(gmr, trial_cell(), &m, |_| {}, None, Default::default())
                                .map_err(|e| e.to_string());
                        bar.inc(1);
                        done.push((k, trial));
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap_or_default())
            .collect()
    });
    results.sort_by_key(|(k, _)| *k);
    results
        .into_iter()
        .map(|(k, r)| r.map_err(|e| format!("trial {k}: {e}").into()))
        .collect()
}

/// Writes a model file and compiles it, refusing one that fails Theorem 1.
fn save(
    path: &std::path::Path,
    provenance: &str,
    mixture: Vec<JointGaussian>,
) -> Result<CellGmr, Error> {
    let model = ModelFile::new(provenance, mixture);
    model.save(path)?;
    let gmr = model.compile(path)?;
    let (report, _) = host::report::stability(
        &gmr,
        &shared::admittance::FeedLaw::default(),
        &host::report::StabilitySettings::default(),
    );
    if !report.holds() {
        return Err(format!("{}: fails Theorem 1", path.display()).into());
    }
    Ok(gmr)
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("pegctl demo: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(args: Args) -> Result<ExitCode, Error> {
    let started = Instant::now();
    let teach_options = TeachOptions {
        demos: args.demos,
        seed: args.seed,
        out: args.out.clone(),
        ..TeachOptions::default()
    };
    println!("== teaching: {} simulated demonstrations", args.demos);
    let taught = teach(&teach_options)?;
    if !taught.stable {
        return Err("the learned model fails Theorem 1: refusing to run it".into());
    }
    // The robot's loop delay and the mount's stiffness bound the admittance it can run
    // (`AdmittanceCap`); the learned model is run as learned and within that bound.
    let cell = trial_cell();
    let cycle = 0.008;
    let delay = 3.0 * cycle // the command buffer's start depth
        + cell.servo.latency
        + 2.0 / (std::f64::consts::TAU * cell.servo.bandwidth_hz) // servo lag
        + cycle / 2.0; // the sample is taken at the end of a cycle
    let cap = AdmittanceCap::lateral_for_loop(delay, cell.joint.lateral, args.cap_margin);
    println!(
        "\nloop delay {:.0} ms against the mount's {:.0} N/m: lateral admittance cap {:.2} mm/s/N",
        delay * 1e3,
        cell.joint.lateral,
        cap.linear * 1e3,
    );
    let (_, single) = fit_structured(&taught.samples, 1, teach_options.reg_covar, args.seed)?;
    let single = cap_admittance(&single, &cap)?;
    let capped = cap_admittance(&taught.mixture, &cap)?;
    let single_model = save(
        &args.out.join("model-single.json"),
        "one component fitted to the same samples, within the loop's admittance cap: the best constant admittance",
        single,
    )?;
    let capped_model = save(
        &args.out.join("model-capped.json"),
        "the learned model within the loop's admittance cap",
        capped,
    )?;
    let controllers = [
        Controller {
            name: "feed only",
            gmr: feed_only()?,
        },
        Controller {
            name: "constant admittance (K = 1, capped)",
            gmr: single_model,
        },
        Controller {
            name: "learned GMR (K = 15), as learned",
            gmr: taught.gmr.clone(),
        },
        Controller {
            name: "learned GMR (K = 15), capped",
            gmr: capped_model,
        },
    ];
    let teach_time = started.elapsed().as_secs_f64();
    println!(
        "\n== insertion: {} trials per condition and controller, misalignment uniform per axis, {} jobs",
        args.trials, args.jobs
    );
    let total = (CONDITIONS.len() * controllers.len()) as u64 * args.trials;
    let bar = ProgressBar::new(total).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} trials, {elapsed} elapsed, {eta} left")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let trial_start = Instant::now();
    let mut rows = Vec::new();
    for c in &CONDITIONS {
        for ctl in &controllers {
            let results = run_condition(&ctl.gmr, c, args.seed, args.trials, args.jobs, &bar)?;
            rows.push((c, ctl.name, Summary::of(&results)));
        }
    }
    bar.finish_and_clear();
    let trial_time = trial_start.elapsed().as_secs_f64();

    let mut md = String::new();
    let _ = writeln!(
        md,
        "| cond. | misalignment (per axis) | controller | success % | avg cycle s | avg contact F N | avg contact M N·m | peak F N | failures |"
    );
    let _ = writeln!(md, "|---|---|---|---:|---:|---:|---:|---:|---|");
    let mut json = Vec::new();
    for (c, name, s) in &rows {
        let _ = writeln!(
            md,
            "| {} | ±{} mm, ±{}° | {name} | {:.0} | {:.2} | {:.2} | {:.3} | {:.1} | {} |",
            c.name,
            c.offset_mm,
            c.tilt_deg,
            s.success_rate(),
            s.cycle_time,
            s.contact_force,
            s.contact_torque,
            s.peak_force,
            s.failure_text()
        );
        json.push(serde_json::json!({
            "condition": c.name, "offset_mm": c.offset_mm, "tilt_deg": c.tilt_deg,
            "controller": name, "trials": s.trials, "successes": s.successes,
            "success_rate": s.success_rate(), "cycle_time_s": s.cycle_time,
            "contact_force_n": s.contact_force, "contact_torque_nm": s.contact_torque,
            "peak_force_n": s.peak_force, "failures": s.failures,
        }));
    }
    for c in &CONDITIONS {
        let (rate, cycle, f, m) = c.paper;
        let _ = writeln!(
            md,
            "| {} | ±{} mm, ±{}° | **the paper** | {rate:.0} | {cycle:.1} | {f:.2} | {m:.3} | – | – |",
            c.name, c.offset_mm, c.tilt_deg
        );
    }
    println!("\n{md}");
    std::fs::create_dir_all(&args.out)?;
    std::fs::write(args.out.join("table1.md"), &md)?;
    std::fs::write(
        args.out.join("table1.json"),
        serde_json::to_string_pretty(&serde_json::json!({
            "seed": args.seed, "trials_per_row": args.trials, "rows": json,
        }))?,
    )?;
    println!(
        "teaching {teach_time:.1} s, {total} trials {trial_time:.1} s, total {:.1} s; table in {}",
        started.elapsed().as_secs_f64(),
        args.out.join("table1.md").display()
    );
    Ok(ExitCode::SUCCESS)
}
