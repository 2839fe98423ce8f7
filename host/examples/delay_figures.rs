//! The critical lateral admittance of four robot loops against a stiff contact
//! (`cargo run --release -p host --example delay_figures`), beside the paper's feed
//! gain and the virtual cell's hand-set cap; docs/controller.md quotes the output.
use host::check::delay_check::{DelayError, LoopProfile, critical_gain};
use host::check::loop_settings::ArmSettings;

fn main() -> Result<(), DelayError> {
    let k = 5e5; // N/m, the stiff default mount (docs/cell-parameters.md: chain ~8e5)
    let profiles = [
        (
            "Stream Motion 8 ms, buffer 1, servo 16 ms + 25 Hz, shaping 20 ms",
            LoopProfile::stream_motion(8e-3, 1, 16e-3, 20e-3, 25.0)?,
        ),
        (
            "Stream Motion 4 ms, buffer 1, servo 16 ms + 25 Hz, shaping 20 ms",
            LoopProfile::stream_motion(4e-3, 1, 16e-3, 20e-3, 25.0)?,
        ),
        (
            "torque-level loop 1 ms, 2 ms delay, an ideal 50 Hz velocity servo",
            LoopProfile::torque_loop(1e-3, 2e-3, Some(50.0))?,
        ),
        (
            "the paper profile's arm (10 kg, K_P 1000 N·s/m, K_I 1 N/m) under its PI, 1 ms, 2 ms delay",
            LoopProfile::velocity_pi(1e-3, 2e-3, 0.0, ArmSettings::paper().linear())?,
        ),
    ];
    println!("critical lateral admittance against k = {k:.0e} N/m (no margin):");
    for (name, profile) in &profiles {
        let a = critical_gain(profile, k)?;
        println!("  {:>7.3} mm/s/N  {name}", a * 1e3);
    }
    println!("  beside: the paper's feed gain 0.500 mm/s/N; the cell's hand-set cap 2.64 mm/s/N");
    Ok(())
}
