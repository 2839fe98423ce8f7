//! The virtual cell wired together: the physics follows the virtual FANUC's flange and
//! the virtual Mini45 reads the physics, through the shared driver.
use nalgebra::Translation3;
use shared::ati::Session;
use tools::cell::physics::sim::{CellConfig, JointParams};
use tools::cell::wiring::{Layout, PhysicsHook};
use tools::devices::virtual_fanuc::{Config, Cycle, Phase, VirtualFanuc};
use tools::devices::virtual_mini45::{LoopbackBus, Mini45Config, SimClock, VirtualMini45};

/// A streaming cycle `k` (8 ms each) commanding `flange`.
fn cycle(k: u32, flange: nalgebra::Isometry3<f64>) -> Cycle {
    Cycle {
        seq: k,
        time: 0.008 * f64::from(k),
        executed: None,
        joints: [0.0; 6],
        flange,
        phase: Phase::Streaming,
    }
}

#[test]
fn the_peg_follows_the_flange_into_the_hole_and_the_sensor_reads_the_physics() {
    let home = VirtualFanuc::new(Config::default()).flange();
    let config = CellConfig {
        joint: JointParams::soft(),
        ..CellConfig::default()
    };
    let layout = Layout::below(&home, 0.03, config.geometry.peg_length, 2e-3);
    let mut hook = PhysicsHook::new(config, layout, &home, 0.008);

    // The virtual Mini45 on the peg, read through the shared driver, biased at rest.
    let sensor =
        VirtualMini45::new(Mini45Config::default(), Box::new(hook.load())).expect("calibration");
    let clock = SimClock::default();
    let mut session =
        Session::open(LoopbackBus::new(sensor, clock.clone()), clock, 0x20, 1000).expect("session");
    // Let the peg settle on its mount, then bias: the bias takes out its weight.
    for k in 0..20u32 {
        hook.on_cycle(&cycle(k, home));
    }
    session.take_bias(8).expect("bias at rest");
    let at_bias = hook.load().get();
    assert!(
        (at_bias[2] + config.peg_mass * config.gravity).abs() < 0.01,
        "at rest the sensor carries the weight: {at_bias:?}"
    );

    // The flange descends along its own z (towards the tool) at 10 mm/s: 2 mm to the
    // face, then 30.5 mm more: past the 30 mm bore onto its bottom.
    let mut max_axial = 0.0f64;
    for k in 0..=480u32 {
        let travel = (0.010 * 0.008 * f64::from(k)).min(32.5e-3);
        let flange = home * Translation3::new(0.0, 0.0, travel);
        hook.on_cycle(&cycle(k, flange));
        let physics = hook.load().get();
        let measured = session.read_wrench().expect("sample").to_array();
        // The sensor, biased at rest, reads the physics' load change within quantisation
        // (a few mN, mN·m).
        let expected: [f64; 6] = std::array::from_fn(|i| physics[i] - at_bias[i]);
        for i in 0..6 {
            let tol = if i < 3 { 0.05 } else { 0.002 };
            assert!(
                (f64::from(measured[i]) - expected[i]).abs() < tol,
                "cycle {k} channel {i}: {} vs {}",
                measured[i],
                expected[i]
            );
        }
        max_axial = max_axial.max(physics[2]);
        let depth = hook.cell().lock().unwrap().insertion_depth();
        if k == 250 {
            // 20 mm of flange travel: the peg is 18 mm down the bore, following.
            assert!(
                (depth - 18e-3).abs() < 0.3e-3,
                "depth at 20 mm travel: {depth}"
            );
        }
    }
    let depth = hook.cell().lock().unwrap().insertion_depth();
    assert!(
        (depth - 30e-3).abs() < 0.1e-3,
        "stopped by the bottom: {depth}"
    );
    // The flange kept going 0.5 mm past the bottom: the 20 kN/m axial compliance pushes ~10 N.
    assert!(max_axial > 5.0, "the bottom pushes back: {max_axial} N");
}

#[test]
fn a_run_is_bit_for_bit_reproducible() {
    // The same commands give the same sensor trace to the last bit: nothing in the
    // physics depends on wall time, thread timing or hash order.
    let run = || {
        let home = VirtualFanuc::new(Config::default()).flange();
        let config = CellConfig::default();
        let layout = Layout::below(&home, 0.03, config.geometry.peg_length, 1e-3);
        let mut hook = PhysicsHook::new(config, layout, &home, 0.008);
        let tilt = nalgebra::UnitQuaternion::from_euler_angles(0.004, -0.003, 0.0);
        let mut trace = Vec::new();
        for k in 0..300u32 {
            let travel = 0.010 * 0.008 * f64::from(k);
            let flange = home
                * nalgebra::Isometry3::from_parts(Translation3::new(0.4e-3, 0.0, travel), tilt);
            hook.on_cycle(&cycle(k, flange));
            trace.extend(hook.load().get().map(f64::to_bits));
        }
        trace
    };
    let (a, b) = (run(), run());
    assert!(
        a.iter().any(|x| f64::from_bits(*x).abs() > 1.0),
        "the run made contact"
    );
    assert_eq!(a, b);
}

#[test]
fn a_diverged_state_reads_as_a_non_finite_wrench_not_a_panic() {
    // A velocity loop too stiff for its arm (K_P T / M > 2 at a 1 ms hold) blows the
    // state up; the contact search then meets NaN positions.
    use nalgebra::{Isometry3, Vector3};
    use tools::cell::physics::sim::Cell;
    let config = CellConfig::default();
    let length = config.geometry.peg_length;
    let mut cell = Cell::new(
        config,
        Isometry3::from(Translation3::new(0.0, 0.0, length - 5e-3)),
    );
    let nan = Isometry3::from(Translation3::new(f64::NAN, 0.0, -5e-3));
    cell.place_peg(nan, Vector3::zeros(), Vector3::zeros());
    cell.advance(1e-3);
    assert!(cell.sensor_wrench().iter().any(|x| !x.is_finite()));
}
