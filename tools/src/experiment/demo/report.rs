//! Table I rendered: `table1.md` (with its header), `table1.json`, and the figures.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use host::plot::{Series, panels};
use shared::admittance::FeedLaw;

use crate::cell::misalignment::{CONDITIONS, Condition, MisalignmentDraw};
use crate::cell::physics::sim::CellConfig;
use crate::experiment::trials::{self, CellTrial};

use super::models::{CONTROLLERS, Models};
use super::table::{CAPPED, Row, SweepPoint};
use super::{DemoError, DemoOptions, Error, INSERTION_DEPTH, TaskOverrides, capture_range};

fn plot_error(path: &Path) -> impl FnOnce(String) -> DemoError + '_ {
    move |reason| DemoError::Plot {
        path: path.to_path_buf(),
        reason,
    }
}

/// The table in Markdown (the sweeps' below it), printed, then written with the JSON and
/// the figures into `options.out`: the Markdown and the files written.
pub(super) fn write(
    models: &Models,
    rows: &[Row],
    sweeps: &[SweepPoint],
    options: &DemoOptions,
) -> Result<(String, Vec<PathBuf>), Error> {
    let mut markdown = markdown(
        rows,
        options,
        &models.derived_feed,
        models.taught.components,
    );
    if !sweeps.is_empty() {
        markdown.push_str(&sweep_markdown(sweeps, &options.cell.physics));
    }
    println!("\n{markdown}");
    let files = write_outputs(models, rows, sweeps, &markdown, options)?;
    Ok((markdown, files))
}

impl TaskOverrides {
    /// What the header says of them ("" when none).
    pub(super) fn text(&self) -> String {
        let mut parts = Vec::new();
        if self.jam_time_scale != 1.0 {
            parts.push(format!("jam time ×{}", self.jam_time_scale));
        }
        if let Some(limit) = self.force_limit {
            parts.push(format!("force limit {limit} N"));
        }
        match parts.is_empty() {
            true => String::new(),
            false => format!(
                "Task changed from the paper's settings: {}.\n",
                parts.join(", ")
            ),
        }
    }
}

/// What the table is for and how it judges, printed above it: the cell, the robot
/// profile, the draw with each condition's bounds, the capture range and the success
/// criterion.
fn header(options: &DemoOptions, derived_feed: &FeedLaw, components: usize) -> String {
    let cell = &options.cell;
    let g = &cell.physics.geometry;
    let mut md = String::new();
    let _ = writeln!(md, "Cell: {}.", options.cell_source);
    md.push_str(&options.task.text());
    let paper = FeedLaw::default();
    let _ = writeln!(
        md,
        "Feeds: the paper's {} mm/s stopping at {} N ({:.4} mm/s/N); derived, {:.3} mm/s stopping at {} N \
         ({:.4} mm/s/N: the delay check's feed row at gain margin {}).",
        paper.feed_speed * 1e3,
        paper.stop_force,
        paper.admittance() * 1e3,
        derived_feed.feed_speed * 1e3,
        derived_feed.stop_force,
        derived_feed.admittance() * 1e3,
        options.gain_margin
    );
    let _ = writeln!(
        md,
        "Learned models: K = {components}, the K curve's lowest validation error (every fifth demonstration validating)."
    );
    let chain = cell.physics.joint.behind(&cell.physics.structure);
    let _ = writeln!(
        md,
        "Robot profile: {}; motor side to peg (the arm's structure, the sensor and the peg in series) {:.3e} N/m lateral, {:.3e} N/m axial, {:.3e} N·m/rad tilt, damping ratio {}.",
        cell.robot.name(),
        chain.lateral,
        chain.axial,
        chain.tilt,
        chain.damping_ratio
    );
    let bounds = cell
        .conditions
        .iter()
        .map(|c| {
            format!(
                "{} {}",
                c.name,
                cell.draw.bounds_text(c.offset_mm, c.tilt_deg)
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    let how = match cell.draw {
        MisalignmentDraw::PerAxis => {
            "x and y offsets each uniform on ±r, tilts about x and y each uniform on ±t"
        }
        MisalignmentDraw::Radial => {
            "offset uniform over the disc of radius r, the peg's axis uniform over the cone of half-angle t"
        }
    };
    let _ = writeln!(
        md,
        "Misalignment draw: {} ({how}): {bounds}.",
        cell.draw.name()
    );
    let _ = writeln!(
        md,
        "Capture range {:.3} mm radial (hole chamfer {:.3} + peg chamfer {:.3} + half the clearance {:.3} mm); \
         \"in capture\" is the share of this condition's starts within it (the draw's own share in brackets).",
        capture_range(g) * 1e3,
        g.hole_chamfer * 1e3,
        g.peg_chamfer * 1e3,
        g.clearance() / 2.0 * 1e3,
    );
    let _ = writeln!(
        md,
        "Success: the controller's success with the peg's true depth from the physics at least {:.1} mm \
         ({:.0} mm less {:.1} mm); \"ctl. %\" is the controller's own verdict, on the depth the robot reports.\n",
        (INSERTION_DEPTH - options.depth_tolerance) * 1e3,
        INSERTION_DEPTH * 1e3,
        options.depth_tolerance * 1e3,
    );
    md
}

/// The table: our rows, then the paper's, and the largest depth gap.
fn markdown(
    rows: &[Row],
    options: &DemoOptions,
    derived_feed: &FeedLaw,
    components: usize,
) -> String {
    let cell = &options.cell;
    let capture = capture_range(&cell.physics.geometry);
    let mut md = header(options, derived_feed, components);
    let _ = writeln!(
        md,
        "| cond. | misalignment ({}) | in capture % | controller | success % | 95 % interval | ctl. % | avg cycle s | avg contact F N | avg contact M N·m | peak F N | failures |",
        cell.draw.name()
    );
    let _ = writeln!(
        md,
        "|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---|"
    );
    let dash = |ok: bool, x: String| if ok { x } else { "–".into() };
    for r in rows {
        let (c, s) = (&r.condition, &r.summary);
        let ok = s.successes > 0;
        let expected = cell.draw.share_within(c.offset_mm * 1e-3, capture);
        let (lo, hi) = s.success_interval();
        let _ = writeln!(
            md,
            "| {} | {} | {:.0} ({:.0}) | {} | {:.0} | {lo:.0}–{hi:.0} | {:.0} | {} | {} | {} | {:.1} | {} |",
            c.name,
            bounds(c, cell.draw),
            s.capture_rate(),
            100.0 * expected,
            r.controller,
            s.success_rate(),
            s.controller_rate(),
            dash(ok, format!("{:.2}", s.cycle_time)),
            dash(ok, format!("{:.2}", s.contact_force)),
            dash(ok, format!("{:.3}", s.contact_torque)),
            s.peak_force,
            s.failure_text()
        );
    }
    for c in &CONDITIONS {
        let Some((rate, cycle, f, m)) = c.paper else {
            continue;
        };
        let _ = writeln!(
            md,
            "| {} | {} | – | **the paper** | {rate:.0} | {} | – | {cycle:.1} | {f:.2} | {m:.3} | – | – |",
            c.name,
            bounds(c, MisalignmentDraw::PerAxis),
            {
                // [P]'s 25 trials a row.
                let (lo, hi) = trials::wilson_interval((rate / 4.0).round() as usize, 25);
                format!("{:.0}–{:.0}", 100.0 * lo, 100.0 * hi)
            }
        );
    }
    if let Some(worst) = rows
        .iter()
        .filter(|r| r.summary.controller_successes > 0)
        .max_by(|a, b| a.summary.depth_gap.total_cmp(&b.summary.depth_gap))
    {
        let least = rows
            .iter()
            .map(|r| r.summary.least_true_depth)
            .fold(f64::NAN, f64::min);
        let _ = writeln!(
            md,
            "\nReported against true depth at the controller's successes: the largest gap {:.2} mm ({} {}), the least true depth {:.2} mm.",
            worst.summary.depth_gap * 1e3,
            worst.condition.name,
            worst.controller,
            least * 1e3,
        );
    }
    md
}

/// A condition's bounds: `±` as the paper writes them, `≤` for a radial draw.
fn bounds(c: &Condition, draw: MisalignmentDraw) -> String {
    match draw {
        MisalignmentDraw::PerAxis => {
            format!("±{} mm, ±{}°", c.offset_mm, c.tilt_deg)
        }
        MisalignmentDraw::Radial => {
            format!("≤ {} mm, ≤ {}°", c.offset_mm, c.tilt_deg)
        }
    }
}

/// The sweeps as a second table.
fn sweep_markdown(sweeps: &[SweepPoint], cell: &CellConfig) -> String {
    let mut md = format!(
        "\nBeyond the paper: condition (a), {}, one parameter changed (nominal: {:.0} µm clearance, μ = {}):\n\n",
        CONTROLLERS[CAPPED],
        (cell.geometry.hole_diameter - cell.geometry.peg_diameter) * 1e6,
        cell.contact.friction
    );
    let _ = writeln!(
        md,
        "| sweep | value | success % | ctl. % | avg cycle s | avg contact F N | avg contact M N·m | peak F N | failures |"
    );
    let _ = writeln!(md, "|---|---:|---:|---:|---:|---:|---:|---:|---|");
    for p in sweeps {
        let s = &p.summary;
        let value = if p.parameter == "clearance" {
            format!("{:.0} µm", p.value)
        } else {
            format!("μ = {:.1}", p.value)
        };
        let _ = writeln!(
            md,
            "| {} | {value} | {:.0} | {:.0} | {:.2} | {:.2} | {:.3} | {:.1} | {} |",
            p.parameter,
            s.success_rate(),
            s.controller_rate(),
            s.cycle_time,
            s.contact_force,
            s.contact_torque,
            s.peak_force,
            s.failure_text()
        );
    }
    md
}

fn json(rows: &[Row], sweeps: &[SweepPoint], options: &DemoOptions) -> serde_json::Value {
    let cell = &options.cell;
    let capture = capture_range(&cell.physics.geometry);
    let depth = INSERTION_DEPTH - options.depth_tolerance;
    let rows: Vec<_> = rows
        .iter()
        .map(|r| {
            let (c, s) = (&r.condition, &r.summary);
            serde_json::json!({
                "condition": c.name, "offset_mm": c.offset_mm, "tilt_deg": c.tilt_deg,
                "controller": r.controller, "trials": s.trials, "successes": s.successes,
                "success_rate": s.success_rate(), "success_interval_pct": s.success_interval(),
                "cycle_time_s": s.cycle_time,
                "contact_force_n": s.contact_force, "contact_torque_nm": s.contact_torque,
                "peak_force_n": s.peak_force, "failures": s.failures,
                "controller_successes": s.controller_successes,
                "controller_success_rate": s.controller_rate(),
                "largest_depth_gap_mm": s.depth_gap * 1e3,
                "least_true_depth_mm": (s.controller_successes > 0).then_some(s.least_true_depth * 1e3),
                "starts_in_capture": s.starts_in_capture,
                "capture_rate": s.capture_rate(),
                "expected_capture_rate": 100.0 * cell.draw.share_within(c.offset_mm * 1e-3, capture),
                "paper": c.paper.map(|p| serde_json::json!({ "success_rate": p.0, "cycle_time_s": p.1,
                           "contact_force_n": p.2, "contact_torque_nm": p.3 })),
                "per_trial": r.trials.iter().map(|t| serde_json::json!({
                    "offset_mm": t.start.offset.map(|x| x * 1e3),
                    "tilt_deg": t.start.tilt.map(f64::to_degrees),
                    "radial_mm": t.start.radial() * 1e3,
                    "outcome": t.report.outcome.name(),
                    "inserted": t.inserted(depth),
                    "commanded_depth_mm": t.report.depth * 1e3,
                    "true_depth_mm": t.true_depth * 1e3,
                    "duration_s": t.report.duration,
                })).collect::<Vec<_>>(),
            })
        })
        .collect();
    let misalignment = match cell.draw {
        MisalignmentDraw::PerAxis => "uniform per axis",
        MisalignmentDraw::Radial => "radial: uniform over the disc and the cone",
    };
    serde_json::json!({
        "seed": options.seed, "trials_per_row": options.trials,
        "demonstrations": options.demos, "misalignment": misalignment,
        "misalignment_draw": cell.draw.name(),
        "cell": options.cell_source, "robot": cell.robot.name(),
        "jam_time_scale": options.task.jam_time_scale,
        "force_limit_n": options.task.force_limit,
        "capture_range_mm": capture * 1e3,
        "success_true_depth_mm": (INSERTION_DEPTH - options.depth_tolerance) * 1e3,
        "insertion_depth_mm": INSERTION_DEPTH * 1e3,
        "rows": rows,
        "sweeps": sweeps.iter().map(|p| serde_json::json!({
            "parameter": p.parameter, "value": p.value, "trials": p.summary.trials,
            "success_rate": p.summary.success_rate(), "cycle_time_s": p.summary.cycle_time,
            "contact_force_n": p.summary.contact_force, "peak_force_n": p.summary.peak_force,
            "failures": p.summary.failures,
            "controller_success_rate": p.summary.controller_rate(),
            "largest_depth_gap_mm": p.summary.depth_gap * 1e3,
        })).collect::<Vec<_>>(),
    })
}

/// Force and torque at the tip against time for one trial (the paper's Figs. 12–13).
fn force_torque_plot(trial: &CellTrial, title: &str, path: &Path) -> Result<(), String> {
    let channel = |i: usize, name: &'static str| Series {
        name,
        points: trial
            .report
            .trace
            .iter()
            .map(|r| (r.time, f64::from(r.tip_wrench[i])))
            .collect(),
    };
    panels(
        path,
        title,
        "time (s)",
        &[
            (
                "force at the tip (N)",
                vec![channel(0, "F_x"), channel(1, "F_y"), channel(2, "F_z")],
            ),
            (
                "moment at the tip (N·m)",
                vec![channel(3, "M_x"), channel(4, "M_y"), channel(5, "M_z")],
            ),
        ],
    )
}

/// What a success plot bins the starts by.
#[derive(Clone, Copy)]
enum StartMeasure {
    /// The radial offset, mm.
    Offset,
    /// The tilt of the peg's axis, degrees.
    Tilt,
}

/// Success rate against the start's radial offset or tilt, every condition pooled, per
/// controller.
fn success_plot(
    rows: &[Row],
    options: &DemoOptions,
    measure: StartMeasure,
    path: &Path,
) -> Result<(), String> {
    let depth = INSERTION_DEPTH - options.depth_tolerance;
    let capture = capture_range(&options.cell.physics.geometry);
    let (bin, of): (f64, fn(&CellTrial) -> f64) = match measure {
        StartMeasure::Offset => (0.5, |t| t.start.radial() * 1e3),
        StartMeasure::Tilt => (1.0, |t| t.start.tilt_angle().to_degrees()),
    };
    let series: Vec<Series> = CONTROLLERS
        .iter()
        .map(|name| {
            let mut bins = [(0usize, 0usize); 10];
            for r in rows.iter().filter(|r| r.controller == *name) {
                for t in &r.trials {
                    let b = ((of(t) / bin) as usize).min(bins.len() - 1);
                    bins[b].1 += 1;
                    bins[b].0 += usize::from(t.inserted(depth));
                }
            }
            Series {
                name,
                points: bins
                    .iter()
                    .enumerate()
                    .filter(|(_, (_, n))| *n > 0)
                    .map(|(b, (ok, n))| ((b as f64 + 0.5) * bin, 100.0 * *ok as f64 / *n as f64))
                    .collect(),
            }
        })
        .collect();
    let (title, axis) = match measure {
        StartMeasure::Offset => (
            format!(
                "Success rate against the radial start offset (all conditions; capture range {:.3} mm)",
                capture * 1e3
            ),
            "radial offset at the start (mm, 0.5 mm bins)",
        ),
        StartMeasure::Tilt => (
            "Success rate against the start tilt (all conditions)".to_string(),
            "tilt of the peg's axis at the start (°, 1° bins)",
        ),
    };
    panels(path, &title, axis, &[("success (%)", series)])
}

/// Writes the table (Markdown, JSON) and the figures into `options.out`; the files
/// written.
fn write_outputs(
    models: &Models,
    rows: &[Row],
    sweeps: &[SweepPoint],
    markdown: &str,
    options: &DemoOptions,
) -> Result<Vec<PathBuf>, Error> {
    let out = &options.out;
    std::fs::create_dir_all(out)?;
    let mut files = vec![out.join("table1.md"), out.join("table1.json")];
    std::fs::write(&files[0], markdown)?;
    std::fs::write(
        &files[1],
        serde_json::to_string_pretty(&json(rows, sweeps, options))?,
    )?;
    let taught = &models.taught;
    if let Some(samples) = &taught.held_out_first {
        let path = out.join("fig10.png");
        host::learn::eval::fig10(&taught.recorded.gmr, samples, &path)
            .map_err(plot_error(&path))?;
        files.push(path);
    }
    // Figs. 12–13: the first success of the capped model with a large tilt, else any.
    let capped_rows = || rows.iter().filter(|r| r.controller == CONTROLLERS[CAPPED]);
    let shown = capped_rows()
        .filter(|r| r.condition.tilt_deg > 1.0)
        .chain(capped_rows())
        .flat_map(|r| r.trials.iter().map(move |t| (r, t)))
        .find(|(_, t)| t.inserted(INSERTION_DEPTH - options.depth_tolerance));
    if let Some((row, trial)) = shown {
        let path = out.join("fig12-13.png");
        let m = &trial.start;
        let title = format!(
            "One insertion, {} {}: start ({:.2}, {:.2}) mm, ({:.2}, {:.2})°, {:.2} s",
            row.condition.name,
            row.controller,
            m.offset[0] * 1e3,
            m.offset[1] * 1e3,
            m.tilt[0].to_degrees(),
            m.tilt[1].to_degrees(),
            trial.report.duration
        );
        force_torque_plot(trial, &title, &path).map_err(plot_error(&path))?;
        files.push(path);
    }
    for (name, measure) in [
        ("success.png", StartMeasure::Offset),
        ("success-tilt.png", StartMeasure::Tilt),
    ] {
        let path = out.join(name);
        success_plot(rows, options, measure, &path).map_err(plot_error(&path))?;
        files.push(path);
    }
    Ok(files)
}
