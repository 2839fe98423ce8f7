//! `tilt`: what limits tilt at the bore's entrance (issue 22). For each start of a
//! Table I condition, Whitney's prediction for its tilt, the constant diagonal damper at
//! the delay check's cap run normally, the same run with an oracle told the peg's true
//! tilt by the physics that rights it from the trial's start (a loose bound), and with
//! the oracle switched on only once the peg is in contact, latched (a tighter bound:
//! `tools::experiment::tilt::Oracle`). A Markdown table on stdout.
use std::process::ExitCode;

use clap::Parser;
use tools::cell::cell_file::VirtualCell;
use tools::cell::misalignment::{CONDITIONS, Misalignment, MisalignmentDraw};
use tools::experiment::demo::{DEPTH_TOLERANCE, INSERTION_DEPTH};
use tools::experiment::tilt::{self, Oracle, TiltRun};
use tools::experiment::trials;

#[derive(Parser)]
#[command(about = "Whitney's prediction and a tilt oracle's bound for each start of a condition")]
struct Args {
    /// The cell (a shipped name: paper).
    #[arg(long, default_value = "paper")]
    cell: String,
    /// Seed of the starts.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Starts to run.
    #[arg(long, default_value_t = 32)]
    starts: u64,
    /// Table I's condition whose bounds the starts are drawn in (per axis): a, b, c, d, e.
    #[arg(long, default_value = "a")]
    condition: String,
    /// The oracle's righting gain, rad/s per rad (default: critically damped on the
    /// cell's arm, `tools::experiment::tilt::critical_gain`).
    #[arg(long)]
    gain: Option<f64>,
    /// Trials at once.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// The damper's tilt admittance as this many times the delay check's cap (1: at the
    /// cap; above 1 the damper fails the check: analysis of what the cap costs).
    #[arg(long, default_value_t = 1.0)]
    tilt_times: f64,
    /// The damper's compliance centre, mm above the tip on the peg's axis (0: the tip,
    /// the controller's; negative: below it).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    centre_mm: f64,
}

fn mm(x: f64) -> String {
    format!("{:.3}", x * 1e3)
}

fn run_text(r: &TiltRun) -> String {
    let mark = if r.inserted { " ✓" } else { "" };
    format!("{}{mark} | {}", r.outcome, mm(r.true_depth))
}

fn contacts_text(r: &TiltRun) -> String {
    use tools::cell::physics::contact::Feature;
    let name = |f: &Feature| match f {
        Feature::PegTipRim => "tip rim",
        Feature::PegChamferRim => "chamfer rim",
        Feature::HoleTopCorner => "top corner",
        Feature::HoleBoreCorner => "bore corner",
    };
    // The contact points (within 0.1 mm of each other: one point, an edge on an edge
    // seen from both edges), each with its features, force, depth below the top face and
    // azimuth about the hole's axis from the peg's final lean (0°: the side its top
    // leans to; ±90°: on the line the tilt turns about).
    let lean = r.probe.final_lean;
    let lean_az = lean.y.atan2(lean.x);
    let mut points: Vec<(Vec<&'static str>, f64, nalgebra::Vector3<f64>)> = Vec::new();
    for (f, n, at) in &r.probe.final_contacts {
        match points.iter_mut().find(|p| (p.2 - at).norm() < 0.1e-3) {
            Some(p) => {
                if !p.0.contains(&name(f)) {
                    p.0.push(name(f));
                }
                p.1 = p.1.max(*n);
            }
            None => points.push((vec![name(f)], *n, *at)),
        }
    }
    points
        .iter()
        .filter(|p| p.1 > 0.05)
        .map(|(names, n, at)| {
            let az = (at.y.atan2(at.x) - lean_az).to_degrees();
            let az = (az + 540.0).rem_euclid(360.0) - 180.0;
            format!(
                "{} {n:.1} N at {:.2} mm, {az:+.0}°",
                names.join("/"),
                -at.z * 1e3
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

fn main() -> ExitCode {
    let a = Args::parse();
    let run = || -> Result<(), Box<dyn std::error::Error>> {
        let cell = VirtualCell::shipped(&a.cell)?;
        let condition = CONDITIONS
            .iter()
            .find(|c| c.name.trim_matches(|ch| ch == '(' || ch == ')') == a.condition)
            .ok_or_else(|| format!("no condition {:?} (a–e)", a.condition))?;
        let gain = match a.gain.or_else(|| tilt::critical_gain(&cell)) {
            Some(g) => g,
            None => return Err("the oracle needs the paper profile's arm".into()),
        };
        if !(a.tilt_times.is_finite() && a.tilt_times > 0.0 && a.centre_mm.is_finite()) {
            return Err(format!(
                "--tilt-times must be a positive number and --centre-mm a number (got {} and {})",
                a.tilt_times, a.centre_mm
            )
            .into());
        }
        // The damper at the delay check's cap (`Controller::DamperAtCap`), unless the
        // tilt factor or the centre asks for another.
        let (linear, angular) = tools::experiment::calibration::cap(&cell)?;
        if a.tilt_times != 1.0 || a.centre_mm != 0.0 {
            println!(
                "The damper's tilt admittance is {}× the delay check's cap: {:.1} °/s/N·m (above 1 it fails the check); its compliance centre {} mm above the tip.",
                a.tilt_times,
                (angular * a.tilt_times).to_degrees(),
                a.centre_mm
            );
        }
        let gmr = tools::experiment::calibration::damper_about(
            linear,
            angular * a.tilt_times,
            a.centre_mm * 1e-3,
        )?;
        let depth = INSERTION_DEPTH - DEPTH_TOLERANCE;
        let geometry = cell.physics.geometry;
        let mu = cell.physics.contact.friction;
        let starts: Vec<Misalignment> = (0..a.starts)
            .map(|k| {
                trials::misalignment(
                    a.seed,
                    k,
                    condition.offset_mm * 1e-3,
                    condition.tilt_deg.to_radians(),
                    MisalignmentDraw::PerAxis,
                )
            })
            .collect();
        // The oracle's own step response, so the gain's choice is on the page.
        if let Some(r) = tilt::righting_response(&cell, gain, 1f64.to_radians(), 1.5) {
            let at = |t: f64| {
                r.iter()
                    .find(|(s, _)| *s >= t)
                    .map_or(f64::NAN, |p| p.1.to_degrees())
            };
            let under = r
                .iter()
                .find(|p| p.1.abs() < 0.1f64.to_radians())
                .map_or(f64::NAN, |p| p.0);
            let swing = r.iter().map(|p| p.1).fold(0.0, f64::min).to_degrees();
            println!(
                "Oracle: ω = −g·τ, g = {gain:.2} /s (critically damped on the arm's rotational velocity loop, J/K_P = {:.0} ms). \
                 Alone, 1° about y in free air: {:.3}° at 0.2 s, {:.3}° at 0.5 s, {:.4}° at 1 s, under 0.1° from {under:.3} s, most past upright {swing:.4}°.\n",
                match cell.robot {
                    tools::cell::robot::RobotProfile::Paper(arm) => arm.inertia / arm.kp.1 * 1e3,
                    tools::cell::robot::RobotProfile::J519 { .. } => f64::NAN,
                },
                at(0.2),
                at(0.5),
                at(1.0),
            );
        }
        // Three runs a start: normal, the oracle from the start, the oracle after contact.
        let oracles = [
            Oracle::Off,
            Oracle::FromStart(gain),
            Oracle::AfterContact(gain),
        ];
        let runs = host::parallel::parallel_map(starts.len() * oracles.len(), a.jobs, |i| {
            let (start, oracle) = (&starts[i / oracles.len()], oracles[i % oracles.len()]);
            tilt::run(&gmr, &cell, start, oracle, depth).map_err(|e| e.to_string())
        })?;
        let runs: Vec<TiltRun> = runs.into_iter().collect::<Result<_, _>>()?;
        let c = geometry.clearance() / geometry.hole_diameter;
        println!(
            "Cell `{}`, condition {} (±{} mm, ±{}° per axis), seed {}, {} starts; controller: the constant diagonal damper at the delay check's cap, the paper's feed. \
             Whitney: c = (D − d)/D = {:.3e}, μ = {mu}, wedging possible above c/μ = {:.3}° (l < μD = {:.2} mm); depths are the tip centre's below the top face (bore's entrance at {:.2} mm). \
             ✓ = inserted to {:.1} mm. Tilt at entrance / end: the peg's true tilt when its tip passed the entrance and at the end of the normal run; end (f_x, m): Whitney's ratios of the normal run's last tip load, in/out of the parallelogram at λ = (depth − entrance)/(2rμ). \
             Oracle: from the trial's start; oracle after contact: off until the first cycle at which the physics reports a contact, on from then on; first contact: when (s) and at what true tilt (°) that was in the after-contact run (the same as the normal run's up to then).\n",
            a.cell,
            condition.name,
            condition.offset_mm,
            condition.tilt_deg,
            a.seed,
            starts.len(),
            c,
            (c / mu).to_degrees(),
            mu * geometry.hole_diameter * 1e3,
            (geometry.hole_chamfer + geometry.peg_chamfer) * 1e3,
            depth * 1e3,
        );
        println!(
            "| # | offset (mm) | tilt (°) | Whitney 2-pt depth (mm) | Whitney | normal | depth (mm) | tilt at entrance / end (°) | end contacts | end (f_x, m) | oracle | depth (mm) | first contact (s, °) | oracle after contact | depth (mm) |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        let (mut normal_ok, mut oracle_ok, mut after_ok, mut wedge) = (0, 0, 0, 0);
        let entrance = geometry.hole_chamfer + geometry.peg_chamfer;
        let r = geometry.peg_diameter / 2.0;
        for (k, s) in starts.iter().enumerate() {
            let (normal, with_oracle, after_contact) =
                (&runs[3 * k], &runs[3 * k + 1], &runs[3 * k + 2]);
            let theta = s.tilt_angle();
            let w = tilt::whitney(&geometry, mu, theta);
            normal_ok += usize::from(normal.inserted);
            oracle_ok += usize::from(with_oracle.inserted);
            after_ok += usize::from(after_contact.inserted);
            wedge += usize::from(w.wedge_possible);
            let verdict = match (w.two_point_depth, w.wedge_possible) {
                (None, _) => "no 2-pt",
                (Some(_), true) => "can wedge",
                (Some(_), false) => "jam only",
            };
            let ratios = match normal.end_ratios {
                Some((f_x, m)) if !normal.inserted => {
                    let l = normal.true_depth - entrance;
                    let inside = if l > 0.0 {
                        let lambda = l / (2.0 * r * mu);
                        if tilt::inside_parallelogram(mu, lambda, f_x, m) {
                            " in"
                        } else {
                            " out"
                        }
                    } else {
                        ""
                    };
                    format!("({f_x:.2}, {m:.2}){inside}")
                }
                _ => String::new(),
            };
            println!(
                "| {k} | {:.3}, {:.3} ({:.3}) | {:.3} | {} | {verdict} | {} | {} / {:.3} | {} | {ratios} | {} | {} | {} |",
                s.offset[0] * 1e3,
                s.offset[1] * 1e3,
                s.radial() * 1e3,
                theta.to_degrees(),
                w.two_point_depth.map_or("–".into(), mm),
                run_text(normal),
                normal
                    .probe
                    .tilt_at_entrance
                    .map_or("–".into(), |t| format!("{:.3}", t.to_degrees())),
                normal.probe.final_tilt.to_degrees(),
                contacts_text(normal),
                run_text(with_oracle),
                after_contact
                    .probe
                    .first_contact
                    .map_or("–".into(), |(t, tilt)| format!(
                        "{t:.3}, {:.3}",
                        tilt.to_degrees()
                    )),
                run_text(after_contact),
            );
        }
        println!(
            "\n{} starts: normal {normal_ok} inserted, oracle {oracle_ok} inserted, oracle after contact {after_ok} inserted; Whitney: {wedge} can wedge (tilt > c/μ).",
            starts.len()
        );
        Ok(())
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tilt: {e}");
            ExitCode::FAILURE
        }
    }
}
