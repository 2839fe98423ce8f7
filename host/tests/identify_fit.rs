//! `pegctl identify`'s fits against closed forms: the force response of a delayed,
//! critically damped servo to a jerk-free ramp written as a sum of ramp responses
//! (`r(t) = t − 2/ω + (t + 2/ω)e^{−ωt}`), with sensor noise; and a press on a spring.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails by panicking

use host::identify::fit;
use rand::{Rng, SeedableRng};

/// The output at `t` of `ω²/(s + ω)²` for a target that moves linearly between the
/// points `(k·cycle + delay, commands[k])` and rests at `commands[0]` before the first.
fn closed_form(t: f64, omega: f64, delay: f64, cycle: f64, commands: &[f64]) -> f64 {
    let ramp = |t: f64| {
        if t <= 0.0 {
            0.0
        } else {
            t - 2.0 / omega + (t + 2.0 / omega) * (-omega * t).exp()
        }
    };
    // Slope changes at each setpoint's time.
    let slopes: Vec<f64> = std::iter::once(0.0)
        .chain(commands.windows(2).map(|w| (w[1] - w[0]) / cycle))
        .chain(std::iter::once(0.0))
        .collect();
    let mut y = commands[0];
    for k in 0..commands.len() {
        let change = slopes[k + 1] - slopes[k];
        y += change * ramp(t - (k as f64 * cycle + delay));
    }
    y
}

fn normal(rng: &mut impl Rng) -> f64 {
    let (u, v): (f64, f64) = (rng.random::<f64>().max(1e-12), rng.random());
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

#[test]
fn the_delay_fit_recovers_delay_bandwidth_and_gain_from_a_noisy_step() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    for (cycle, delay, hz, k) in [
        (0.008, 0.040, 25.0, 1.4e6),
        (0.008, 0.013, 8.0, 2e4),
        (0.004, 0.030, 40.0, 4e5),
        (0.008, 0.100, 15.0, 9e5),
    ] {
        // Held, a 5-cycle ramp up by 3 N's worth of depth, held.
        let depth = 3.0 / k;
        let commands: Vec<f64> = (0..120)
            .map(|j| {
                let s = ((j as f64 - 30.0) / 5.0).clamp(0.0, 1.0);
                -depth * s
            })
            .collect();
        let omega = std::f64::consts::TAU * hz;
        let forces: Vec<f64> = (0..commands.len())
            .map(|j| {
                let y = closed_form(j as f64 * cycle, omega, delay, cycle, &commands);
                8.0 + k * y + 0.057 * normal(&mut rng)
            })
            .collect();
        let f = fit::delay(cycle, &commands, &forces).unwrap();
        assert!(
            (f.command_delay - delay).abs() < 0.1 * delay,
            "delay {} vs {delay} ({hz} Hz)",
            f.command_delay
        );
        assert!(
            (f.bandwidth_hz / hz - 1.0).abs() < 0.15,
            "bandwidth {} vs {hz} Hz",
            f.bandwidth_hz
        );
        assert!((f.gain / k - 1.0).abs() < 0.03, "gain {} vs {k}", f.gain);
        assert!(f.rms < 0.07, "rms {} N", f.rms);
    }
}

#[test]
fn the_delay_fit_refuses_no_step_and_non_finite_values() {
    let flat = vec![0.0; 50];
    assert!(fit::delay(0.008, &flat, &flat).is_err());
    let mut commands: Vec<f64> = (0..50).map(|j| if j > 10 { 1e-5 } else { 0.0 }).collect();
    let forces = vec![1.0; 50];
    assert!(fit::delay(0.008, &commands, &forces).is_ok());
    commands[20] = f64::NAN;
    assert!(matches!(
        fit::delay(0.008, &commands, &forces),
        Err(fit::FitError::NotFinite { .. })
    ));
    assert!(fit::delay(0.008, &commands[..5], &forces[..5]).is_err());
}

#[test]
fn the_stiffness_fit_is_the_springs_and_its_range_shows_a_stiffening_contact() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let k = 1.2e6;
    // A linear spring met at 0.1 mm, pressed to 12 N, with noise.
    let linear: Vec<(f64, f64)> = (0..200)
        .map(|i| {
            let d = i as f64 * 1e-7;
            (d, (k * (d - 1e-5)).max(0.0) + 0.057 * normal(&mut rng))
        })
        .collect();
    let f = fit::stiffness(&linear, 2.0, 10.0).unwrap();
    assert!((f.stiffness / k - 1.0).abs() < 0.02, "{f:?}");
    assert!(f.range[0] <= f.range[1]);
    assert!(
        (f.range[0] / k - 1.0).abs() < 0.05 && (f.range[1] / k - 1.0).abs() < 0.05,
        "{f:?}"
    );
    // A Hertzian contact, F ∝ d^1.5: the upper half is stiffer than the lower.
    let hertz: Vec<(f64, f64)> = (0..200)
        .map(|i| {
            let d = i as f64 * 1e-7;
            (d, 1e9 * d.powf(1.5))
        })
        .collect();
    let f = fit::stiffness(&hertz, 1.0, 8.0).unwrap();
    assert!(f.range[1] > 1.3 * f.range[0], "{f:?}");
    // Too few points in the force band, or a NaN: errors.
    assert!(fit::stiffness(&linear[..20], 2.0, 10.0).is_err());
    let mut bad = linear.clone();
    bad[3].1 = f64::NAN;
    assert!(matches!(
        fit::stiffness(&bad, 2.0, 10.0),
        Err(fit::FitError::NotFinite { .. })
    ));
}
