//! `cargo bench -p tools --bench physics`: how fast the contact physics runs, as
//! simulated seconds per wall-clock second on one core, for one insertion at the
//! default 50 µs substep: a peg 0.5 mm off-centre and tilted 0.2° lowered by its
//! mount at 10 mm/s onto the chamfer and 20 mm down the bore. Target: ≥ 50×.
use std::time::Instant;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use tools::cell::physics::sim::{Cell, CellConfig, JointParams};

fn insertion() -> (f64, f64, usize) {
    let config = CellConfig {
        joint: JointParams::soft(),
        ..CellConfig::default()
    };
    let length = config.geometry.peg_length;
    let tilt = UnitQuaternion::from_euler_angles(0.0, 0.2f64.to_radians(), 0.0);
    let mount = |z_tip: f64| {
        Isometry3::from_parts(Translation3::new(0.5e-3, 0.0, z_tip), tilt)
            * Translation3::new(0.0, 0.0, length)
    };
    let mut cell = Cell::new(config, mount(1e-3));
    let (cycle, speed, travel) = (0.008, 10e-3, 21e-3);
    let steps = (travel / speed / cycle) as usize;
    let mut contact_cycles = 0;
    for k in 0..=steps {
        cell.command_mount(mount(1e-3 - speed * cycle * k as f64));
        cell.advance(cycle);
        contact_cycles += usize::from(!cell.contacts().is_empty());
    }
    (cell.time(), cell.insertion_depth(), contact_cycles)
}

fn main() {
    insertion(); // warm-up
    let mut rates = Vec::new();
    let mut last = (0.0, 0.0, 0);
    for _ in 0..5 {
        let t = Instant::now();
        last = insertion();
        rates.push(last.0 / t.elapsed().as_secs_f64());
    }
    rates.sort_by(f64::total_cmp);
    println!(
        "one insertion: {:.2} s simulated, final depth {:.2} mm, {} of {} cycles in contact",
        last.0,
        last.1 * 1e3,
        last.2,
        (last.0 / 0.008).round()
    );
    println!("| what | median | min | max | target |");
    println!("|---|---:|---:|---:|---:|");
    println!(
        "| simulated s per wall s, one core, 50 µs substeps | {:.1}× | {:.1}× | {:.1}× | ≥ 50× |",
        rates[rates.len() / 2],
        rates[0],
        rates[rates.len() - 1]
    );
}
