//! Theorem 1's conditions: sign convention, each condition failing on its own, and
//! agreement with the closed-loop eigenvalues of the linear system the theorem is about.
mod common;

use common::{normal, rng};
use nalgebra::{Matrix4, Matrix6, SMatrix, Vector6};
use rand::Rng;
use shared::admittance::FeedLaw;
use shared::gmr::{Gmr, JointGaussian};
use shared::stability::{LoopGains, check, embed_admittance};

fn damper(a: SMatrix<f64, 4, 6>, mean_velocity: [f64; 4]) -> JointGaussian {
    let sigma_w = Matrix6::from_diagonal(&Vector6::new(4.0, 4.0, 9.0, 1e-3, 1e-3, 1e-3));
    JointGaussian::from_admittance(
        1.0,
        [0.0; 6],
        &sigma_w,
        &a,
        mean_velocity,
        &(Matrix4::identity() * 1e-10),
    )
}

/// `c` on the contact axes: F_x→v_x, F_y→v_y, M_x→ω_x, M_y→ω_y.
fn diagonal_admittance(c_force: f64, c_moment: f64) -> SMatrix<f64, 4, 6> {
    let mut a = SMatrix::<f64, 4, 6>::zeros();
    a[(0, 0)] = c_force;
    a[(1, 1)] = c_force;
    a[(2, 3)] = c_moment;
    a[(3, 4)] = c_moment;
    a
}

fn gains() -> LoopGains {
    let kd = Matrix6::from_diagonal(&Vector6::new(2000.0, 2000.0, 2000.0, 5.0, 5.0, 5.0));
    LoopGains::design_rule(kd, Matrix6::identity())
}

#[test]
fn yielding_admittance_passes_and_pushing_fails() {
    let feed = FeedLaw::default();
    let yielding = Gmr::<1>::compile(&[damper(diagonal_admittance(1e-3, 0.1), [0.0; 4])]).unwrap();
    let report = check(&yielding, &feed, &gains(), 1e-6);
    assert!(report.holds(), "{report:?}");
    assert!(report.components[0].margin >= 0.0);

    let pushing = Gmr::<1>::compile(&[damper(diagonal_admittance(-1e-3, -0.1), [0.0; 4])]).unwrap();
    let report = check(&pushing, &feed, &gains(), 1e-6);
    assert!(!report.holds());
    assert!(!report.components[0].holds && report.components[0].margin < 0.0);
    assert!(
        report.kp.holds && report.ki.holds && report.preload.holds,
        "only (15) fails"
    );
}

#[test]
fn each_condition_fails_on_its_own() {
    let feed = FeedLaw::default();
    let good = Gmr::<1>::compile(&[damper(diagonal_admittance(1e-3, 0.1), [0.0; 4])]).unwrap();

    let mut g = gains();
    g.kp[(3, 3)] = -1.0;
    assert!(!check(&good, &feed, &g, 1e-6).kp.holds, "(12)");

    let mut g = gains();
    g.ki = Matrix6::from_diagonal(&Vector6::new(1.0, 1.0, 1.0, 1.0, 1.0, 0.0));
    let r = check(&good, &feed, &g, 1e-6);
    assert!(
        !r.ki.holds && r.kp.holds,
        "(13): semidefinite is not definite"
    );

    // Stricter than the paper: K_P = 0 (every paper condition holds, the loop is
    // undamped) and a skew K_I (a circulatory stiffness) both fail.
    let mut g = gains();
    g.kp = Matrix6::zeros();
    let r = check(&good, &feed, &g, 1e-6);
    assert!(!r.kp.holds, "(12) asks K_P ≻ 0");
    assert!(!closed_loop_is_hurwitz(
        &embed_admittance(&good.component(0).unwrap(), &feed),
        &g
    ));
    let mut g = gains();
    g.ki[(0, 1)] = 1e4;
    g.ki[(1, 0)] = -1e4;
    let r = check(&good, &feed, &g, 1e-6);
    assert!(!r.ki.holds && r.kp.holds, "(13) asks K_I symmetric");
    assert!(!closed_loop_is_hurwitz(
        &embed_admittance(&good.component(0).unwrap(), &feed),
        &g
    ));

    // (14): a damper whose line misses the origin drifts at zero wrench.
    let drifting = Gmr::<1>::compile(&[damper(
        diagonal_admittance(1e-3, 0.1),
        [1e-3, 0.0, 0.0, 0.0],
    )])
    .unwrap();
    let r = check(&drifting, &feed, &gains(), 1e-6);
    assert!(!r.preload.holds && (r.max_preload - 1e-3).abs() < 1e-9);

    // (15) through a cross-coupling: v_x driven by M_z. ω_z's row is zero, so the
    // symmetric part has a zero diagonal with a non-zero off-diagonal: indefinite.
    let mut a = diagonal_admittance(1e-3, 0.1);
    a[(0, 5)] = 1e-2;
    let coupled = Gmr::<1>::compile(&[damper(a, [0.0; 4])]).unwrap();
    assert!(!check(&coupled, &feed, &gains(), 1e-6).holds());
}

/// The closed loop of Theorem 1 with one component (h ≡ 1) and M = I:
/// ẍ = −K_P (I + A K_d) ẋ − K_I x. Asymptotically stable iff its state matrix is Hurwitz.
fn closed_loop_is_hurwitz(a6: &Matrix6<f64>, g: &LoopGains) -> bool {
    let damping = g.kp * (Matrix6::identity() + a6 * g.kd);
    let mut s = SMatrix::<f64, 12, 12>::zeros();
    s.fixed_view_mut::<6, 6>(0, 6)
        .copy_from(&Matrix6::identity());
    s.fixed_view_mut::<6, 6>(6, 0).copy_from(&(-g.ki));
    s.fixed_view_mut::<6, 6>(6, 6).copy_from(&(-damping));
    s.complex_eigenvalues().iter().all(|l| l.re < 0.0)
}

#[test]
fn a_passing_report_means_a_stable_closed_loop() {
    // Random admittances: the report is a sufficient condition, so every pass must be
    // stable by the independent eigenvalue computation; and strongly pushing ones
    // (which the report must fail) must really be unstable.
    let mut rng = rng(21);
    let feed = FeedLaw::default();
    let (mut passed, mut unstable_failed) = (0, 0);
    for _ in 0..400 {
        let kd = Matrix6::from_diagonal(&Vector6::from_fn(|i, _| {
            if i < 3 {
                rng.random_range(500.0..5000.0)
            } else {
                rng.random_range(1.0..10.0)
            }
        }));
        let ki = Matrix6::from_diagonal(&Vector6::from_fn(|_, _| rng.random_range(0.1..10.0)));
        let g = LoopGains::design_rule(kd, ki);
        let scale = [1e-3, 1e-3, 0.1, 0.1];
        let a = SMatrix::<f64, 4, 6>::from_fn(|r, c| {
            let on_axis = [0, 1, 3, 4][r] == c;
            // On-axis gains mostly yielding (each pushes with probability 0.15).
            let sign = if rng.random_range(0.0..1.0) < 0.15 {
                -1.0
            } else {
                1.0
            };
            let x = if on_axis {
                sign * normal(&mut rng).abs() * 2.0
            } else {
                normal(&mut rng) * 0.2
            };
            scale[r] * x * if c == 5 || c == 2 { 0.0 } else { 1.0 }
        });
        let gmr = Gmr::<1>::compile(&[damper(a, [0.0; 4])]).unwrap();
        let report = check(&gmr, &feed, &g, 1e-6);
        let a6 = embed_admittance(&gmr.component(0).unwrap(), &feed);
        let stable = closed_loop_is_hurwitz(&a6, &g);
        if report.holds() {
            passed += 1;
            assert!(stable, "the report passed an unstable loop: {report:?}");
        } else if !stable {
            unstable_failed += 1;
        }
    }
    assert!(
        passed > 20 && unstable_failed > 20,
        "both cases exercised: {passed} passed, {unstable_failed} unstable"
    );
}

#[test]
fn the_design_rule_reduces_15_to_the_admittance_itself() {
    // With K_P = K_dᵀ, K_P A K_d = K_dᵀ A K_d is congruent to A: same inertia, so the
    // sign of (15)'s margin is the sign of A's symmetric part's smallest eigenvalue.
    let mut rng = rng(22);
    let feed = FeedLaw::default();
    for _ in 0..100 {
        let a = SMatrix::<f64, 4, 6>::from_fn(|r, c| {
            if [0, 1, 3, 4][r] == c {
                normal(&mut rng).abs() * 1e-3 + 1e-5
            } else if c == 2 || c == 5 {
                0.0
            } else {
                normal(&mut rng) * 2e-4
            }
        });
        let gmr = Gmr::<1>::compile(&[damper(a, [0.0; 4])]).unwrap();
        let a6 = embed_admittance(&gmr.component(0).unwrap(), &feed);
        let margin_a = shared::stability::min_sym_eigenvalue(&a6);
        let report = check(&gmr, &feed, &gains(), 1e-6);
        // Zero rows/columns (ω_z) give a zero eigenvalue; compare signs away from it.
        if margin_a.abs() > 1e-9 {
            assert_eq!(report.components[0].margin >= -1e-9, margin_a >= 0.0);
        }
    }
}
