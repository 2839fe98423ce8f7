//! The delay-aware stability check against independent references: closed forms for
//! the pure-delay integrator, a time-domain simulation of the same loop written here
//! (continuous dynamics stepped by RK4 between the hold's and the delay line's
//! events), and mixtures built to pass and to fail.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::f64::consts::{PI, TAU};

use host::check::delay_check::{
    ArmDynamics, AxisLoop, CellLoops, DelayError, GainMargin, JacobianProbe, LoopProfile,
    StiffnessRange, check, critical_gain, derived_cap, derived_feed, spectral_radius,
};
use nalgebra::{Matrix2, Matrix4, Matrix6, SMatrix, Vector3, Vector6};
use shared::admittance::FeedLaw;
use shared::frames::{Tip, Wrench};
use shared::gmr::{CellGmr, JointGaussian};

fn stream_motion(cycle: f64) -> LoopProfile {
    LoopProfile::stream_motion(cycle, 1, 0.016, 0.020, 25.0).unwrap()
}

fn torque_1khz() -> LoopProfile {
    LoopProfile::torque_loop(0.001, 0.002, Some(50.0)).unwrap()
}

/// Profiles the simulation checks: Stream Motion at 8 and 4 ms, the virtual FANUC's
/// buffer of 3 with a 63 ms shaping lag, a 1 kHz torque loop, and an ideal loop
/// with a fractional delay.
fn profiles() -> Vec<LoopProfile> {
    vec![
        stream_motion(0.008),
        stream_motion(0.004),
        LoopProfile::stream_motion(0.008, 3, 0.016, 0.063, 25.0).unwrap(),
        torque_1khz(),
        LoopProfile::ideal(0.005, 0.0075).unwrap(),
    ]
}

// ---------------------------------------------------------------------------------
// 1. Closed forms
// ---------------------------------------------------------------------------------

#[test]
fn the_pure_delay_integrator_matches_its_closed_form() {
    // x[n+1] = x[n] − g x[n−d] is stable iff g < 2 sin(π / (2(2d + 1))).
    for &t in &[0.001, 0.004, 0.008] {
        for d in [0usize, 1, 2, 3, 5, 8, 13] {
            let p = LoopProfile::ideal(t, d as f64 * t).unwrap();
            for k in [2e3, 5e5] {
                let g = critical_gain(&p, k).unwrap() * k * t;
                let expected = 2.0 * (PI / (2.0 * (2 * d + 1) as f64)).sin();
                assert!(
                    (g - expected).abs() < 1e-7 * expected,
                    "T {t}, d {d}, k {k}: g {g} vs {expected}"
                );
            }
        }
    }
    // d = 0: g < 2; d = 1: g < 1, as numbers.
    let k = 1e4;
    let g0 = critical_gain(&LoopProfile::ideal(0.008, 0.0).unwrap(), k).unwrap() * k * 0.008;
    let g1 = critical_gain(&LoopProfile::ideal(0.008, 0.008).unwrap(), k).unwrap() * k * 0.008;
    assert!(
        (g0 - 2.0).abs() < 1e-8 && (g1 - 1.0).abs() < 1e-8,
        "{g0} {g1}"
    );
}

#[test]
fn the_continuous_limit_is_a_k_tau_below_half_pi() {
    // ẋ = −a k x(t − τ) is stable iff a k τ < π/2; the sampled loop with T = τ/d
    // approaches it from below as d grows.
    let (tau, k) = (0.02, 5e5);
    let mut last_error = f64::INFINITY;
    for d in [4usize, 10, 25, 50, 100] {
        let p = LoopProfile::ideal(tau / d as f64, tau).unwrap();
        let akt = critical_gain(&p, k).unwrap() * k * tau;
        let error = PI / 2.0 - akt;
        assert!(error > 0.0 && error < last_error, "d {d}: a k τ {akt}");
        last_error = error;
    }
    assert!(last_error < 0.01 * PI / 2.0, "{last_error}");
}

#[test]
fn the_stable_gains_are_an_interval_from_zero() {
    for p in profiles() {
        let k = 5e5;
        let crit = critical_gain(&p, k).unwrap();
        for i in 1..100 {
            let a = crit * f64::from(i) / 100.0;
            assert!(
                spectral_radius(&p, a, k).unwrap() < 1.0,
                "{p}: {a} of {crit}"
            );
        }
        for i in 1..=200 {
            let a = crit * (1.0 + f64::from(i) * 0.01);
            assert!(
                spectral_radius(&p, a, k).unwrap() > 1.0,
                "{p}: {a} of {crit}"
            );
        }
        // A pushing (negative) admittance is never stable.
        assert!(spectral_radius(&p, -1e-9, k).unwrap() > 1.0);
    }
}

// ---------------------------------------------------------------------------------
// 2. Against a time-domain simulation
// ---------------------------------------------------------------------------------

/// The loop on `p` identical axes with `u = B w`, `w = −k x`, simulated in continuous
/// time: every cycle the sampled command is queued to act `transport_delay` later, and
/// the lag, servo (or arm) and integrator are stepped by RK4 between events. Returns
/// the largest |x| (over the axes) at each sample.
fn simulate(profile: &LoopProfile, b: &[Vec<f64>], k: f64, cycles: usize) -> Vec<f64> {
    let axes = b.len();
    let t = profile.cycle;
    let tau = profile.shaping_lag;
    let omega = profile.servo_bandwidth_hz.map(|f| TAU * f);
    let arm = profile.arm;
    // Per axis: [lag, servo position, servo rate, position, arm velocity, x_c].
    const X: usize = 3;
    let mut state = vec![[0.0f64; 6]; axes];
    for (i, s) in state.iter_mut().enumerate() {
        s[X] = 1e-3 * (1.0 + i as f64); // an initial offset (not along an eigenvector)
    }
    let mut active = vec![0.0f64; axes];
    let mut queue: std::collections::VecDeque<(f64, Vec<f64>)> = Default::default();
    let deriv = |s: &[f64; 6], u: f64| -> [f64; 6] {
        let v = if tau > 0.0 { s[0] } else { u };
        let dv = if tau > 0.0 { (u - s[0]) / tau } else { 0.0 };
        if let Some(arm) = arm {
            // m ẍ = K_P (r − ẋ) + K_I (x_c − x) − k x, ẋ_c = r, written out here.
            let force = arm.kp * (v - s[4]) + arm.ki * (s[5] - s[X]) - k * s[X];
            return [dv, 0.0, 0.0, s[4], force / arm.mass, v];
        }
        let (y, dy, ddy) = match omega {
            Some(w) => (s[1], s[2], w * w * (v - s[1]) - 2.0 * w * s[2]),
            None => (v, 0.0, 0.0),
        };
        [dv, dy, ddy, y, 0.0, 0.0]
    };
    let rk4 = |s: &mut [f64; 6], u: f64, h: f64| {
        let add = |a: &[f64; 6], d: &[f64; 6], f: f64| core::array::from_fn(|i| a[i] + f * d[i]);
        let k1 = deriv(s, u);
        let k2 = deriv(&add(s, &k1, h / 2.0), u);
        let k3 = deriv(&add(s, &k2, h / 2.0), u);
        let k4 = deriv(&add(s, &k3, h), u);
        for i in 0..6 {
            s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    };
    let mut h_max = t / 20.0;
    if tau > 0.0 {
        h_max = h_max.min(tau / 20.0);
    }
    if let Some(w) = omega {
        h_max = h_max.min(0.05 / w);
    }
    if let Some(arm) = arm {
        h_max = h_max.min(0.05 / (k / arm.mass).sqrt());
        if arm.kp > 0.0 {
            h_max = h_max.min(0.05 * arm.mass / arm.kp);
        }
    }
    let mut out = Vec::with_capacity(cycles);
    for n in 0..cycles {
        let now = n as f64 * t;
        out.push(state.iter().map(|s| s[X].abs()).fold(0.0, f64::max));
        let u: Vec<f64> = (0..axes)
            .map(|i| (0..axes).map(|j| -b[i][j] * k * state[j][X]).sum())
            .collect();
        queue.push_back((now + profile.transport_delay, u));
        let end = now + t;
        let mut time = now;
        while time < end - 1e-15 {
            // Commands arriving now take effect.
            while queue.front().is_some_and(|(at, _)| *at <= time + 1e-12) {
                active = queue.pop_front().unwrap().1;
            }
            let next = queue.front().map_or(end, |(at, _)| at.min(end)).max(time);
            let span = next - time;
            if span > 0.0 {
                let steps = (span / h_max).ceil().max(1.0) as usize;
                let h = span / steps as f64;
                for s in 0..axes {
                    for _ in 0..steps {
                        rk4(&mut state[s], active[s], h);
                    }
                }
            }
            time = next;
        }
    }
    out
}

/// The per-cycle growth of the simulated envelope: the log of the ratio of the last
/// quarter's peak to the second quarter's, per cycle.
fn growth(x: &[f64]) -> f64 {
    let q = x.len() / 4;
    let peak = |s: &[f64]| s.iter().copied().fold(0.0, f64::max);
    (peak(&x[3 * q..]) / peak(&x[q..2 * q])).ln() / (2 * q) as f64
}

fn cycles_for(p: &LoopProfile) -> usize {
    let scale = p.cycle
        + p.transport_delay
        + p.shaping_lag
        + p.servo_bandwidth_hz.map_or(0.0, |f| 2.0 / (TAU * f));
    ((300.0 * scale / p.cycle) as usize).max(2000)
}

#[test]
fn gains_it_passes_decay_and_gains_it_refuses_grow_in_the_simulation() {
    for p in profiles() {
        for k in [2e3, 5e5] {
            let crit = critical_gain(&p, k).unwrap();
            let n = cycles_for(&p);
            for (factor, stable) in [(0.9, true), (1.1, false)] {
                let a = factor * crit;
                let x = simulate(&p, &[vec![a]], k, n);
                let g = growth(&x);
                let rho = spectral_radius(&p, a, k).unwrap();
                assert_eq!(rho < 1.0, stable);
                if stable {
                    assert!(
                        g < 0.0 && x[n - 1] < 0.1 * x[0],
                        "{p}, k {k}: {factor}×: {g}"
                    );
                } else {
                    assert!(
                        g > 0.0 && x[n - 1] > 10.0 * x[0],
                        "{p}, k {k}: {factor}×: {g}"
                    );
                }
                // The envelope's rate is the spectral radius's.
                assert!(
                    (g - rho.ln()).abs() < 0.1 * rho.ln().abs() + 2e-4,
                    "{p}, k {k}, {factor}×: simulated {g}, ln ρ {}",
                    rho.ln()
                );
            }
        }
    }
}

/// The paper profile's arm (10 kg, K_P 1000 N·s/m, K_I 1 N/m, the virtual cell's
/// assumed values), a stiffer integral, none, and a softer K_P, at 1 kHz with 2–3 ms of
/// delay, with and without a shaping lag.
fn arms() -> Vec<LoopProfile> {
    let arm = |ki: f64| ArmDynamics {
        mass: 10.0,
        kp: 1000.0,
        ki,
    };
    vec![
        LoopProfile::velocity_pi(0.001, 0.002, 0.0, arm(1.0)).unwrap(),
        LoopProfile::velocity_pi(0.001, 0.002, 0.030, arm(1.0)).unwrap(),
        LoopProfile::velocity_pi(0.001, 0.002, 0.0, arm(1e4)).unwrap(),
        LoopProfile::velocity_pi(0.001, 0.003, 0.0, arm(0.0)).unwrap(),
        // A lightly damped arm (ζ ≈ 0.01 on the stiff contact): found once with a zero
        // critical gain, when K_I's slow root, within 1e-11 of the unit circle at the
        // search's first gain, read as unstable.
        LoopProfile::velocity_pi(
            0.001,
            0.002,
            0.0,
            ArmDynamics {
                mass: 10.0,
                kp: 150.0,
                ki: 1.0,
            },
        )
        .unwrap(),
    ]
}

#[test]
fn an_arm_under_a_velocity_pi_decays_below_its_critical_gain_and_rings_above_it() {
    for p in arms() {
        for k in [5e5, 4.7e6] {
            let crit = critical_gain(&p, k).unwrap();
            println!("{p}, k {k:.1e}: critical {:.4} mm/s/N", crit * 1e3);
            assert!(crit > 0.0, "{p}, k {k}");
            let n = 6000;
            // Stable: the resonance dies out; what remains is the integral's slow
            // creep (a root near 1 that does not ring), so the envelope falls.
            let x = simulate(&p, &[vec![0.9 * crit]], k, n);
            assert!(spectral_radius(&p, 0.9 * crit, k).unwrap() < 1.0);
            assert!(x[n - 1] < 0.1 * x[0], "{p}, k {k}: 0.9×: {}", x[n - 1]);
            // Unstable: the arm's mass on the contact rings and grows at the rate of
            // the spectral radius.
            let a = 1.1 * crit;
            let x = simulate(&p, &[vec![a]], k, n);
            let rho = spectral_radius(&p, a, k).unwrap();
            let g = growth(&x);
            assert!(
                rho > 1.0 && g > 0.0,
                "{p}, k {k}: 1.1×, ρ {rho}, simulated {g}"
            );
            assert!(
                (g - rho.ln()).abs() < 0.1 * rho.ln(),
                "{p}, k {k}: simulated {g}, ln ρ {}",
                rho.ln()
            );
        }
    }
    // The arm's damping is what holds the loop: with more K_P the critical admittance
    // against a stiff contact falls (the arm pushes harder per mm/s), and unlike a
    // servo the arm's critical gain does not scale as 1/k.
    let with_kp = |kp: f64| {
        let arm = ArmDynamics {
            mass: 10.0,
            kp,
            ki: 1.0,
        };
        critical_gain(
            &LoopProfile::velocity_pi(0.001, 0.002, 0.0, arm).unwrap(),
            4.7e6,
        )
        .unwrap()
    };
    assert!(with_kp(3000.0) < with_kp(1000.0));
    // A jerk limiter passes small steps unshaped: the check's limit takes the worse
    // of the lag and none, which for an arm (whose resonance the lag filters) is none.
    let (unshaped, lagged) = (arms()[0], arms()[1]);
    let k = StiffnessRange::single(4.7e6).unwrap();
    let limit = AxisLoop::new(lagged, k)
        .unwrap()
        .limit(GainMargin::NONE)
        .unwrap();
    assert!(critical_gain(&lagged, 4.7e6).unwrap() > 2.0 * limit.critical);
    assert_eq!(limit.critical, critical_gain(&unshaped, 4.7e6).unwrap());
    let p = &arms()[0];
    let (soft, stiff) = (
        critical_gain(p, 5e5).unwrap(),
        critical_gain(p, 4.7e6).unwrap(),
    );
    assert!((soft * 5e5 - stiff * 4.7e6).abs() > 0.1 * soft * 5e5);
}

fn one_component(lateral: Matrix2<f64>, tilt: Matrix2<f64>) -> CellGmr {
    let mut a = SMatrix::<f64, 4, 6>::zeros();
    for i in 0..2 {
        for j in 0..2 {
            a[(i, j)] = lateral[(i, j)];
            a[(2 + i, 3 + j)] = tilt[(i, j)];
        }
    }
    CellGmr::compile(&[JointGaussian::constant_admittance(&a)]).unwrap()
}

fn cell(
    lateral: LoopProfile,
    tilt: LoopProfile,
    k: StiffnessRange,
    k_t: StiffnessRange,
) -> CellLoops {
    CellLoops {
        lateral: AxisLoop::new(lateral, k).unwrap(),
        tilt: AxisLoop::new(tilt, k_t).unwrap(),
        axial: AxisLoop::new(lateral, k).unwrap(),
    }
}

/// A feed well inside any of these loops' axial caps (0.1 µm/s per N), for the tests
/// of the lateral and tilt rows.
const GENTLE: FeedLaw = FeedLaw {
    feed_speed: 2e-6,
    stop_force: 20.0,
};

#[test]
fn a_block_with_a_skew_part_has_the_margin_the_simulation_shows() {
    // [[α, −β], [β, α]]: eigenvalues α ± iβ. Its exact loop margin is below the
    // symmetric part's (crit/α); the two-axis simulation agrees on both sides of it.
    let p = stream_motion(0.008);
    let k = 5e5;
    let crit = critical_gain(&p, k).unwrap();
    let (alpha, beta) = (0.3 * crit, 0.3 * crit);
    let block = Matrix2::new(alpha, -beta, beta, alpha);
    let gmr = one_component(block, Matrix2::identity() * 1e-3);
    let loops = cell(
        p,
        p,
        StiffnessRange::single(k).unwrap(),
        StiffnessRange::single(300.0).unwrap(),
    );
    let report = check(&gmr, &GENTLE, None, &loops, GainMargin::NONE).unwrap();
    let margin = report.components[0].lateral.loop_margin;
    assert!(margin < crit / alpha * 0.99, "{margin} vs {}", crit / alpha);
    assert!(!report.convex.covers_blends);
    let n = cycles_for(&p);
    for (factor, stable) in [(0.9, true), (1.1, false)] {
        let s = factor * margin;
        let b = vec![vec![s * alpha, -s * beta], vec![s * beta, s * alpha]];
        let x = simulate(&p, &b, k, n);
        assert_eq!(
            growth(&x) < 0.0,
            stable,
            "{factor}× the margin: {}",
            growth(&x)
        );
    }
}

// ---------------------------------------------------------------------------------
// 3. Mixtures, the cap, the report
// ---------------------------------------------------------------------------------

fn lateral_cell() -> CellLoops {
    cell(
        stream_motion(0.008),
        stream_motion(0.008),
        StiffnessRange::new(1e5, 5e5).unwrap(),
        StiffnessRange::new(30.0, 300.0).unwrap(),
    )
}

/// Three dampers at separated wrench means, zero preload, with lateral gains `gains`
/// (times the identity) and a tilt gain well under the tilt cap.
fn mixture(gains: [f64; 3], tilt: f64) -> Vec<JointGaussian> {
    let means = [[-2.0, 0.0], [0.0, 0.0], [2.0, 0.0]];
    gains
        .iter()
        .zip(means)
        .map(|(&g, m)| {
            let mut a = SMatrix::<f64, 4, 6>::zeros();
            a[(0, 0)] = g;
            a[(1, 1)] = g;
            a[(2, 3)] = tilt;
            a[(3, 4)] = tilt;
            let mean_w = [m[0], m[1], 5.0, 0.0, 0.0, 0.0];
            let cov = Matrix6::from_diagonal(&Vector6::new(0.5, 0.5, 1.0, 1e-4, 1e-4, 1e-4));
            let mv = a * Vector6::from(mean_w);
            JointGaussian::from_admittance(
                1.0 / 3.0,
                mean_w,
                &cov,
                &a,
                [mv[0], mv[1], mv[2], mv[3]],
                &(Matrix4::identity() * 1e-8),
            )
        })
        .collect()
}

fn probes() -> Vec<Wrench<Tip>> {
    (-30..=30)
        .flat_map(|i| {
            (-3..=3).map(move |j| {
                Wrench::new(
                    Vector3::new(i as f32 * 0.1, j as f32 * 0.3, 5.0),
                    Vector3::new(j as f32 * 0.002, -(i as f32) * 0.0005, 0.0),
                )
            })
        })
        .collect()
}

#[test]
fn a_steep_component_is_refused_and_the_flattened_mixture_passes() {
    let loops = lateral_cell();
    let margin = GainMargin::SIX_DB;
    let cap = derived_cap(&loops, margin).unwrap();
    let tilt = 0.2 * cap.angular;
    let wrenches = probes();
    let probe = JacobianProbe::new(&wrenches);

    let steep = CellGmr::compile(&mixture(
        [0.3 * cap.linear, 10.0 * cap.linear, 0.5 * cap.linear],
        tilt,
    ))
    .unwrap();
    let report = check(&steep, &GENTLE, Some(&probe), &loops, margin).unwrap();
    assert!(!report.holds(), "{report}");
    let passing: Vec<bool> = report.components.iter().map(|c| c.passes()).collect();
    assert_eq!(passing, [true, false, true], "{report}");
    assert!(!report.convex.lateral.passes && report.convex.tilt.passes);
    let jac = report.jacobian.unwrap();
    assert!(
        !jac.lateral.passes && jac.lateral.value > 5.0 * cap.linear,
        "{report}"
    );
    assert!(format!("{report}").contains("UNSTABLE"));

    let flat = CellGmr::compile(&mixture(
        [0.3 * cap.linear, 0.5 * cap.linear, 0.5 * cap.linear],
        tilt,
    ))
    .unwrap();
    let report = check(&flat, &GENTLE, Some(&probe), &loops, margin).unwrap();
    assert!(report.holds(), "{report}");
    assert!(report.convex.covers_blends);
    // Each component's exact margin is critical / gain (its block is symmetric).
    let lateral = report.components[1].lateral;
    let expected = report.lateral.critical / (0.5 * cap.linear);
    assert!((lateral.loop_margin - expected).abs() < 1e-4 * expected);
    let text = format!("{report}");
    assert!(text.contains("STABLE") && !text.contains("FAIL"), "{text}");
    println!("{text}");
}

#[test]
fn the_papers_feed_fails_the_feed_row_and_the_derived_feed_passes_and_settles_in_the_simulation() {
    // The feed row is the scalar loop F_z → v_z: v_z = v_feed (1 − F_z / F_stop)
    // linearised about its rest point, admittance v_feed / F_stop, against the axial
    // stiffness. On Stream Motion's loop and a stiff chain the paper's 0.5 mm/s/N
    // fails; the derived feed keeps the stop force, lowers the speed to the cap, and
    // its loop decays in the simulation while the paper's grows.
    let p = stream_motion(0.008);
    let k = 1.4e6;
    let range = StiffnessRange::new(5e5, k).unwrap();
    let loops = cell(p, p, range, StiffnessRange::single(300.0).unwrap());
    let gmr = one_component(Matrix2::zeros(), Matrix2::zeros());
    let paper = FeedLaw::default();
    let report = check(&gmr, &paper, None, &loops, GainMargin::SIX_DB).unwrap();
    assert!(!report.feed.passes && !report.holds(), "{report}");
    assert!(format!("{report}").contains("feed row"), "{report}");
    let derived = derived_feed(&loops, GainMargin::SIX_DB, paper).unwrap();
    assert_eq!(derived.stop_force, paper.stop_force);
    assert!(derived.feed_speed < paper.feed_speed);
    let report = check(&gmr, &derived, None, &loops, GainMargin::SIX_DB).unwrap();
    assert!(report.feed.passes && report.holds(), "{report}");
    // On the cap (within the 0.1 % and f32's rounding): the margin is the asked-for 2.
    assert!((report.feed.margin - 2.0).abs() < 0.01, "{report}");
    let n = cycles_for(&p);
    let a_derived = f64::from(derived.admittance());
    let x = simulate(&p, &[vec![a_derived]], k, n);
    assert!(growth(&x) < 0.0 && x[n - 1] < 0.1 * x[0]);
    // Over ten times the critical gain: the envelope blows up within a few delay times.
    let x = simulate(&p, &[vec![f64::from(paper.admittance())]], k, 100);
    assert!(x[99] > 1e3 * x[0], "{:?}", &x[90..]);
    // A feed already inside the cap is left as it is.
    assert_eq!(
        derived_feed(&loops, GainMargin::SIX_DB, derived).unwrap(),
        derived
    );
}

#[test]
fn the_worst_stiffness_is_the_stiffest_and_critical_gain_scales_as_one_over_k() {
    let loops = lateral_cell();
    let limit = loops.lateral.limit(GainMargin::NONE).unwrap();
    assert_eq!(limit.worst_stiffness, 5e5);
    let p = stream_motion(0.008);
    let ak: Vec<f64> = [1e3, 1e4, 1e5, 1e6]
        .iter()
        .map(|&k| critical_gain(&p, k).unwrap() * k)
        .collect();
    for x in &ak {
        assert!((x - ak[0]).abs() < 1e-8 * ak[0], "{ak:?}");
    }
}

#[test]
fn the_derived_cap_falls_with_delay_lag_and_stiffness() {
    let caps = |profile: LoopProfile, k_max: f64| {
        let range = StiffnessRange::new(1e3, k_max).unwrap();
        derived_cap(&cell(profile, profile, range, range), GainMargin::SIX_DB).unwrap()
    };
    let by_delay: Vec<f64> = [0.0, 0.004, 0.008, 0.016, 0.024, 0.040]
        .iter()
        .map(|&d| caps(LoopProfile::new(0.008, d, 0.02, Some(25.0)).unwrap(), 5e5).linear)
        .collect();
    assert!(by_delay.windows(2).all(|w| w[1] < w[0]), "{by_delay:?}");
    let by_lag: Vec<f64> = [0.0, 0.01, 0.02, 0.063, 0.11]
        .iter()
        .map(|&l| caps(LoopProfile::new(0.008, 0.024, l, Some(25.0)).unwrap(), 5e5).linear)
        .collect();
    assert!(by_lag.windows(2).all(|w| w[1] < w[0]), "{by_lag:?}");
    let by_k: Vec<AdmittanceCapPair> = [2e3, 1e4, 1e5, 5e5, 2e6]
        .iter()
        .map(|&k| {
            let c = caps(stream_motion(0.004), k);
            (c.linear, c.angular)
        })
        .collect();
    assert!(
        by_k.windows(2).all(|w| w[1].0 < w[0].0 && w[1].1 < w[0].1),
        "{by_k:?}"
    );
    // A slower servo, a longer cycle: smaller again.
    assert!(caps(stream_motion(0.008), 5e5).linear < caps(stream_motion(0.004), 5e5).linear);
    let slow = LoopProfile::torque_loop(0.001, 0.002, Some(10.0)).unwrap();
    assert!(caps(slow, 5e5).linear < caps(torque_1khz(), 5e5).linear);
}

type AdmittanceCapPair = (f64, f64);

#[test]
fn bad_input_is_a_typed_error_not_a_panic() {
    assert!(matches!(
        LoopProfile::new(f64::NAN, 0.0, 0.0, None),
        Err(DelayError::NonFinite { .. })
    ));
    assert!(matches!(
        LoopProfile::new(0.008, -0.001, 0.0, None),
        Err(DelayError::Negative { .. })
    ));
    assert!(matches!(
        LoopProfile::new(0.008, 0.0, 0.0, Some(0.0)),
        Err(DelayError::NotPositive { .. })
    ));
    assert!(matches!(
        LoopProfile::ideal(0.001, 1.0),
        Err(DelayError::DelayTooLong { .. })
    ));
    assert!(matches!(
        StiffnessRange::new(-1.0, 5e5),
        Err(DelayError::NotPositive { .. })
    ));
    assert!(matches!(
        StiffnessRange::new(5e5, 1e3),
        Err(DelayError::Reversed { .. })
    ));
    assert!(StiffnessRange::new(1e3, f64::INFINITY).is_err());
    assert!(matches!(
        GainMargin::new(0.5),
        Err(DelayError::MarginBelowOne(_))
    ));
    assert!(GainMargin::new(f64::NAN).is_err());
    let p = stream_motion(0.008);
    assert!(critical_gain(&p, -5e5).is_err());
    assert!(critical_gain(&p, f64::NAN).is_err());
    assert!(spectral_radius(&p, f64::NAN, 5e5).is_err());
    // A profile with a bad field built by hand is refused where it is used.
    let bad = LoopProfile { cycle: -0.008, ..p };
    assert!(critical_gain(&bad, 5e5).is_err());
    let bad_range = StiffnessRange {
        min: f64::NAN,
        max: 5e5,
    };
    let loops = CellLoops {
        lateral: AxisLoop {
            profile: p,
            stiffness: bad_range,
        },
        tilt: AxisLoop {
            profile: p,
            stiffness: StiffnessRange::single(300.0).unwrap(),
        },
        axial: AxisLoop {
            profile: p,
            stiffness: bad_range,
        },
    };
    assert!(derived_cap(&loops, GainMargin::SIX_DB).is_err());
    assert!(derived_feed(&loops, GainMargin::SIX_DB, FeedLaw::default()).is_err());
    let nan_feed = FeedLaw {
        feed_speed: f32::NAN,
        ..FeedLaw::default()
    };
    assert!(derived_feed(&lateral_cell(), GainMargin::SIX_DB, nan_feed).is_err());
    // A NaN probe wrench.
    let gmr = CellGmr::compile(&mixture([1e-5; 3], 1e-3)).unwrap();
    let nan = [Wrench::<Tip>::from_array([
        f32::NAN,
        0.0,
        5.0,
        0.0,
        0.0,
        0.0,
    ])];
    assert!(matches!(
        check(
            &gmr,
            &GENTLE,
            Some(&JacobianProbe::new(&nan)),
            &lateral_cell(),
            GainMargin::SIX_DB
        ),
        Err(DelayError::Gmr { index: 0, .. })
    ));
}

#[test]
fn example_figures() {
    // The figures of the report: critical lateral gain at k = 5e5 N/m.
    let k = 5e5;
    let figures = [
        (
            "Stream Motion 8 ms, buffer 1, latency 16 ms, lag 20 ms, 25 Hz",
            stream_motion(0.008),
        ),
        (
            "Stream Motion 4 ms, buffer 1, latency 16 ms, lag 20 ms, 25 Hz",
            stream_motion(0.004),
        ),
        (
            "Stream Motion 8 ms, buffer 1, no latency, lag 20 ms, 25 Hz",
            LoopProfile::stream_motion(0.008, 1, 0.0, 0.02, 25.0).unwrap(),
        ),
        (
            "Stream Motion 4 ms, buffer 1, no latency, lag 20 ms, 25 Hz",
            LoopProfile::stream_motion(0.004, 1, 0.0, 0.02, 25.0).unwrap(),
        ),
        (
            "torque loop 1 kHz, delay 2 ms, no shaping, 50 Hz",
            torque_1khz(),
        ),
    ];
    for (name, p) in figures {
        let a = critical_gain(&p, k).unwrap();
        println!(
            "{name}: critical {:.5} mm/s/N (paper's feed 0.5, today's cap 2.64), a k = {:.2} 1/s",
            a * 1e3,
            a * k
        );
    }
    let (a8, a4, a1) = (
        critical_gain(&stream_motion(0.008), k).unwrap(),
        critical_gain(&stream_motion(0.004), k).unwrap(),
        critical_gain(&torque_1khz(), k).unwrap(),
    );
    assert!(a8 < a4 && a4 < a1);
}
