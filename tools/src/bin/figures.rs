//! `figures`: the force/torque figures in docs/img/, from the virtual cell.
//! - `demonstration.png`: what the HDD's sensor records in one simulated demonstration;
//! - `rigid-3deg.png`: a stiff robot with no force control lowering a peg tilted 3°.
use std::path::PathBuf;

use clap::Parser;
use host::plot::{Series, panels};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use tools::cell::physics::sim::{Cell, CellConfig};
use tools::experiment::demonstrator::{Expert, Rig, Variability, demonstrate};

#[derive(Parser)]
#[command(about = "Render the virtual cell's force/torque figures")]
struct Args {
    /// Output folder.
    #[arg(long, default_value = "docs/img")]
    out: PathBuf,
    /// Demonstration seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn series<'a>(name: &'a str, t: &[f64], v: impl Iterator<Item = f64>) -> Series<'a> {
    Series {
        name,
        points: t.iter().copied().zip(v).collect(),
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    std::fs::create_dir_all(&args.out)?;

    // One simulated demonstration, as the sensor recorded it (sensor frame, biased).
    let d = demonstrate(
        &Expert::default(),
        &Variability::default(),
        &Rig::default(),
        20e-3,
        8.0,
        args.seed,
    )?;
    let t0 = d.raw.wrench_times.first().copied().unwrap_or(0.0);
    let t: Vec<f64> = d.raw.wrench_times.iter().map(|x| x - t0).collect();
    let w = &d.raw.wrenches;
    let path = args.out.join("demonstration.png");
    panels(
        &path,
        &format!(
            "Simulated demonstration (seed {}): {:.2} s, reached 20 mm: {}",
            args.seed,
            d.duration(),
            d.reached()
        ),
        "time (s)",
        &[
            (
                "force (N)",
                vec![
                    series("Fx", &t, w.iter().map(|x| x[0])),
                    series("Fy", &t, w.iter().map(|x| x[1])),
                    series("Fz", &t, w.iter().map(|x| x[2])),
                ],
            ),
            (
                "moment (N·m)",
                vec![
                    series("Mx", &t, w.iter().map(|x| x[3])),
                    series("My", &t, w.iter().map(|x| x[4])),
                    series("Mz", &t, w.iter().map(|x| x[5])),
                ],
            ),
        ],
    )?;
    let peak = w
        .iter()
        .map(|x| (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt())
        .fold(0.0, f64::max);
    println!(
        "{}: {:.2} s, peak force {peak:.2} N",
        path.display(),
        d.duration()
    );

    // A stiff robot, no force control: the mount goes straight down at 10 mm/s with
    // the peg tilted 3° (more than the 2.78° that fits the bore) and stops when the
    // sensor reads 100 N, as a force limit would.
    let config = CellConfig::default();
    let tilt = UnitQuaternion::from_euler_angles(0.0, 3f64.to_radians(), 0.0);
    let mount = |z_tip: f64| {
        Isometry3::from_parts(Translation3::new(0.0, 0.0, z_tip), tilt)
            * Translation3::new(0.0, 0.0, config.geometry.peg_length)
    };
    let mut cell = Cell::new(config, mount(1e-3));
    let (mut times, mut forces, mut depths) = (Vec::new(), Vec::new(), Vec::new());
    let (mut z, mut stopped_at) = (1e-3, None);
    for k in 0..250u32 {
        let f = cell.sensor_wrench();
        let magnitude = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
        if stopped_at.is_none() && magnitude > 100.0 {
            stopped_at = Some(f64::from(k) * 0.008);
        }
        if stopped_at.is_none() {
            z -= 10e-3 * 0.008;
        }
        cell.command_mount(mount(z));
        cell.advance(0.008);
        times.push(f64::from(k) * 0.008);
        forces.push(cell.sensor_wrench());
        depths.push(cell.insertion_depth() * 1e3);
    }
    let path = args.out.join("rigid-3deg.png");
    panels(
        &path,
        "Stiff robot, no force control, peg tilted 3°: lowered at 10 mm/s, stopped at 100 N",
        "time (s)",
        &[
            (
                "force (N)",
                vec![
                    series("Fx", &times, forces.iter().map(|x| x[0])),
                    series("Fz", &times, forces.iter().map(|x| x[2])),
                ],
            ),
            (
                "moment (N·m)",
                vec![series("My", &times, forces.iter().map(|x| x[4]))],
            ),
            (
                "tip depth (mm)",
                vec![series("depth", &times, depths.iter().copied())],
            ),
        ],
    )?;
    let contacts: Vec<&str> = cell
        .contacts()
        .iter()
        .map(|c| tools::cell::physics::sim::feature_name(c.contact.feature))
        .collect();
    println!(
        "{}: stopped at {:?} s with the tip {:.3} mm deep, contacts at the end: {contacts:?}",
        path.display(),
        stopped_at,
        depths.last().copied().unwrap_or(0.0)
    );
    Ok(())
}
