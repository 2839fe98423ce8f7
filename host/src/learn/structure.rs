//! An optional projection of a fitted mixture onto the structure Theorem 1 asks of
//! every damper (docs/conventions.md, "The 6-D embedding"):
//!
//! - no `M_z` column in `A^i`: with `ω_z` undriven, any dependence of a driven
//!   velocity on `M_z` makes `K_P A6^i K_d` indefinite, failing (15);
//! - no `F_z` column either: the `v_z` row is the feed law's, so a lateral velocity that
//!   depends on `F_z` couples into it and (15) then depends on the feed's gain;
//! - a yielding lateral block: the 4×4 `A^i` on `(F_x, F_y, M_x, M_y) → (v_x, v_y, ω_x,
//!   ω_y)` has its symmetric part's negative eigenvalues clipped to zero (its skew part
//!   kept). With `F_z` and `M_z` out, `A6^i` is that block ⊕ the feed ⊕ 0, so under the
//!   design rule `K_P = K_dᵀ` (a congruence) (15) holds exactly when the block's
//!   symmetric part is ⪰ 0;
//! - zero preload `b^i = μ_ẋ^i − A^i μ_w^i`, so that `μ̄(w) = Σ h^i b^i = 0` for every
//!   wrench (14).
//!
//! Noisy demonstrations give some components a locally negative slope (measured on the
//! simulated demonstrations: 7 of 8 components failed (15) before clipping); clipping
//! is the smallest change (in the symmetric part's spectral norm) that makes them yield.
//!
//! EM never produces either exactly (noise correlates every channel a little). The
//! projection keeps each component's weight, wrench mean and wrench covariance (so the
//! responsibilities `h^i(w)` are unchanged), replaces `A^i` by the regression of the
//! velocity on the wrench without `M_z` (`Σ_ẋw' Σ_w'w'⁻¹`, `w'` = the other five
//! channels), sets `μ_ẋ^i = A^i μ_w^i`, and keeps that regression's residual
//! covariance. The result is no longer the maximum-likelihood fit: `pegctl learn fit
//! --theorem1-structure` reports the log-likelihood of the projected model.

use nalgebra::{Cholesky, Matrix4, Matrix6, SMatrix, Vector6};
use shared::gmr::{JointGaussian, VELOCITY_DIM, WRENCH_DIM};

use super::joint::FitError;

/// Index of `M_z` in the wrench.
#[cfg(test)]
const MZ: usize = 5;
/// The wrench channels the lateral admittance keeps: `F_x, F_y, M_x, M_y`.
const KEPT_CHANNELS: [usize; KEPT] = [0, 1, 3, 4];
const KEPT: usize = 4;

/// Every component with no `F_z` or `M_z` column in its admittance, a yielding lateral
/// block and zero preload (see the module docs).
pub fn theorem1_structure(mixture: &[JointGaussian]) -> Result<Vec<JointGaussian>, FitError> {
    mixture
        .iter()
        .enumerate()
        .map(|(k, g)| {
            let (sigma_w, sigma_vw, sigma_v) = blocks(g);
            let kept = |i: usize| KEPT_CHANNELS[i];
            let sigma_kept =
                SMatrix::<f64, KEPT, KEPT>::from_fn(|r, c| sigma_w[(kept(r), kept(c))]);
            let cross = SMatrix::<f64, VELOCITY_DIM, KEPT>::from_fn(|r, c| sigma_vw[(r, kept(c))]);
            let chol =
                Cholesky::new(sigma_kept).ok_or(FitError::NotPositiveDefinite { component: k })?;
            // A' = Σ_ẋw' Σ_w'w'⁻¹ (4×4), by two triangular solves on the transpose.
            let regression = chol.solve(&cross.transpose()).transpose();
            let gain_kept = yielding(&regression);
            let mut gain = SMatrix::<f64, VELOCITY_DIM, WRENCH_DIM>::zeros();
            for c in 0..KEPT {
                gain.set_column(kept(c), &gain_kept.column(c));
            }
            // The restricted regression's residual: Σ_ẋ − A' Σ_w'ẋ (positive semidefinite).
            let residual = sigma_v - regression * cross.transpose();
            let residual = (residual + residual.transpose()) * 0.5;
            let mean_w: [f64; WRENCH_DIM] = core::array::from_fn(|j| g.mean[j]);
            let mean_v = gain * Vector6::from(mean_w);
            Ok(JointGaussian::from_admittance(
                g.weight,
                mean_w,
                &sigma_w,
                &gain,
                [mean_v[0], mean_v[1], mean_v[2], mean_v[3]],
                &residual,
            ))
        })
        .collect()
}

/// The largest lateral and tilt admittance a model may keep, as the delay-aware check
/// derives it for the robot's loop (`crate::check::delay_check::derived_cap`); an infinite
/// entry caps nothing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdmittanceCap {
    /// Largest gain of `(F_x, F_y) → (v_x, v_y)`, m/s per N.
    pub linear: f64,
    /// Largest gain of `(M_x, M_y) → (ω_x, ω_y)`, rad/s per N·m.
    pub angular: f64,
}

/// A component's wrench covariance, admittance `A = Σ_ẋw Σ_w⁻¹` and residual covariance
/// `Σ_ẋ − A Σ_wẋ`.
/// A component's regression: `Σ_w`, `A` and the residual covariance.
type Regression = (
    Matrix6<f64>,
    SMatrix<f64, VELOCITY_DIM, WRENCH_DIM>,
    Matrix4<f64>,
);

/// A component's covariance blocks: `Σ_w`, `Σ_ẋw`, `Σ_ẋ`.
fn blocks(
    g: &JointGaussian,
) -> (
    Matrix6<f64>,
    SMatrix<f64, VELOCITY_DIM, WRENCH_DIM>,
    Matrix4<f64>,
) {
    let cov = SMatrix::<f64, 10, 10>::from_fn(|r, c| g.covariance[r][c]);
    (
        cov.fixed_view::<WRENCH_DIM, WRENCH_DIM>(0, 0).into_owned(),
        cov.fixed_view::<VELOCITY_DIM, WRENCH_DIM>(WRENCH_DIM, 0)
            .into_owned(),
        cov.fixed_view::<VELOCITY_DIM, VELOCITY_DIM>(WRENCH_DIM, WRENCH_DIM)
            .into_owned(),
    )
}

fn regression(g: &JointGaussian, k: usize) -> Result<Regression, FitError> {
    let (sigma_w, sigma_vw, sigma_v) = blocks(g);
    let chol = Cholesky::new(sigma_w).ok_or(FitError::NotPositiveDefinite { component: k })?;
    let gain = chol.solve(&sigma_vw.transpose()).transpose();
    let residual = sigma_v - gain * sigma_vw.transpose();
    Ok((sigma_w, gain, (residual + residual.transpose()) * 0.5))
}

/// Frobenius norms of an admittance's lateral block `(F_x, F_y) → (v_x, v_y)` (m/s per
/// N) and tilt block `(M_x, M_y) → (ω_x, ω_y)` (rad/s per N·m).
fn block_gains(gain: &SMatrix<f64, VELOCITY_DIM, WRENCH_DIM>) -> (f64, f64) {
    let norm = |r: usize, c: usize| gain.fixed_view::<2, 2>(r, c).norm();
    (norm(0, 0), norm(2, 3))
}

/// Each component's admittance scaled down until its lateral and tilt blocks are
/// within `cap` (spectral norms); components already within are unchanged. The
/// scaling is a diagonal congruence, so it keeps what [`theorem1_structure`] made (no
/// `F_z`, `M_z` columns, a yielding block, zero preload) and Theorem 1 still holds. The
/// responsibilities and the residual covariance are kept. Meant for a mixture
/// [`theorem1_structure`] made: any `F_z` or `M_z` column is dropped.
pub fn cap_admittance(
    mixture: &[JointGaussian],
    cap: &AdmittanceCap,
) -> Result<Vec<JointGaussian>, FitError> {
    cap_each(mixture, &vec![*cap; mixture.len()])
}

/// [`cap_admittance`] with a cap for each component (`caps[k]` for component `k`; a
/// zero cap zeroes that block). Fails if `caps` and `mixture` differ in length.
pub fn cap_each(
    mixture: &[JointGaussian],
    caps: &[AdmittanceCap],
) -> Result<Vec<JointGaussian>, FitError> {
    if caps.len() != mixture.len() {
        return Err(FitError::InvalidMixture {
            component: caps.len().min(mixture.len()),
        });
    }
    mixture
        .iter()
        .zip(caps)
        .enumerate()
        .map(|(k, (g, cap))| {
            let (sigma_w, gain, residual) = regression(g, k)?;
            let (lateral, tilt) = block_gains(&gain);
            // The Frobenius norm bounds the spectral norm from above: a safe cap.
            let s_lin = 1f64.min(cap.linear / lateral.max(f64::MIN_POSITIVE));
            let s_ang = 1f64.min(cap.angular / tilt.max(f64::MIN_POSITIVE));
            // A' = S_v A S_w with S = diag(√s) on the matching rows (v_x, v_y | ω_x, ω_y)
            // and columns (F_x, F_y | M_x, M_y): the lateral and tilt blocks scale by
            // s_lin and s_ang, the couplings by √(s_lin s_ang), and the symmetric part
            // of the 4×4 block is a congruence of the old one, so it still yields.
            let row = [s_lin.sqrt(), s_lin.sqrt(), s_ang.sqrt(), s_ang.sqrt()];
            let col = [
                s_lin.sqrt(),
                s_lin.sqrt(),
                1.0,
                s_ang.sqrt(),
                s_ang.sqrt(),
                1.0,
            ];
            let scaled = SMatrix::<f64, VELOCITY_DIM, KEPT>::from_fn(|r, c| {
                gain[(r, KEPT_CHANNELS[c])] * row[r] * col[KEPT_CHANNELS[c]]
            });
            // The congruence keeps the block yielding; the floor is re-applied at the
            // new scale, for the same f32 reason as in `yielding`.
            let scaled = yielding(&scaled);
            let mut capped = SMatrix::<f64, VELOCITY_DIM, WRENCH_DIM>::zeros();
            for (c, &channel) in KEPT_CHANNELS.iter().enumerate() {
                capped.set_column(channel, &scaled.column(c));
            }
            let mean_w: [f64; WRENCH_DIM] = core::array::from_fn(|j| g.mean[j]);
            let mean_v = capped * Vector6::from(mean_w); // zero preload, as before
            Ok(JointGaussian::from_admittance(
                g.weight,
                mean_w,
                &sigma_w,
                &capped,
                [mean_v[0], mean_v[1], mean_v[2], mean_v[3]],
                &residual,
            ))
        })
        .collect()
}

/// `A` with the eigenvalues of its symmetric part clipped to at least a millionth of
/// the largest (its skew part kept): zero would do in exact arithmetic, but the cell's
/// evaluator holds `A` in f32, whose rounding (~6e-8 relative) could then turn a zero
/// eigenvalue negative and fail (15) at random.
fn yielding(a: &SMatrix<f64, VELOCITY_DIM, KEPT>) -> SMatrix<f64, VELOCITY_DIM, KEPT> {
    const FLOOR: f64 = 1e-6;
    let sym = (a + a.transpose()) * 0.5;
    let skew = (a - a.transpose()) * 0.5;
    let eigen = sym.symmetric_eigen();
    let floor = FLOOR * eigen.eigenvalues.amax();
    let clipped = eigen.eigenvalues.map(|l| l.max(floor));
    eigen.eigenvectors * Matrix4::from_diagonal(&clipped) * eigen.eigenvectors.transpose() + skew
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::gmr::CellGmr;

    fn damper(with_mz: bool, preload: f64) -> JointGaussian {
        let mut a = SMatrix::<f64, 4, 6>::zeros();
        a[(0, 0)] = 2e-3;
        a[(1, 1)] = 2e-3;
        a[(2, 3)] = 0.5;
        a[(3, 4)] = 0.5;
        a[(0, 4)] = 1e-2;
        if with_mz {
            a[(2, 5)] = 0.2;
        }
        let mean_w = [1.0, -0.5, 5.0, 0.02, -0.01, 0.005];
        let cov_w = Matrix6::from_fn(|r, c| if r == c { 1.0 + r as f64 } else { 0.1 }) * 0.1;
        let mv = a * Vector6::from(mean_w);
        JointGaussian::from_admittance(
            0.5,
            mean_w,
            &cov_w,
            &a,
            [mv[0] + preload, mv[1], mv[2], mv[3]],
            &(Matrix4::identity() * 1e-6),
        )
    }

    #[test]
    fn removes_the_mz_column_and_the_preload_keeping_the_wrench_marginal() {
        let input = [damper(true, 3e-3), damper(false, -2e-3)];
        let out = theorem1_structure(&input).unwrap();
        let gmr = CellGmr::compile(&out).unwrap();
        for (c, (before, after)) in gmr.components().zip(input.iter().zip(&out)) {
            let a = c.admittance();
            for r in 0..4 {
                assert!(a[(r, MZ)].abs() < 1e-7, "M_z column {r}: {}", a[(r, MZ)]);
            }
            assert!(c.preload().norm() < 1e-6, "preload {}", c.preload().norm());
            // The weight and the wrench marginal (hence h^i(w)) are untouched.
            assert_eq!(after.weight, before.weight);
            assert_eq!(after.mean[..6], before.mean[..6]);
            for r in 0..6 {
                assert_eq!(after.covariance[r][..6], before.covariance[r][..6]);
            }
        }
    }

    #[test]
    fn a_damper_already_of_that_structure_is_unchanged() {
        let g = damper(false, 0.0);
        let out = theorem1_structure(std::slice::from_ref(&g)).unwrap();
        for r in 0..10 {
            assert!((out[0].mean[r] - g.mean[r]).abs() < 1e-12);
            for c in 0..10 {
                let scale = (g.covariance[r][r] * g.covariance[c][c]).sqrt();
                assert!((out[0].covariance[r][c] - g.covariance[r][c]).abs() < 1e-10 * scale);
            }
        }
    }

    #[test]
    fn a_pushing_damper_is_made_to_yield_and_passes_theorem_1() {
        use shared::admittance::FeedLaw;
        use shared::stability::{LoopGains, check};
        // Negative slope on F_x → v_x, an F_z coupling: (15) fails before, holds after.
        let mut a = SMatrix::<f64, 4, 6>::zeros();
        a[(0, 0)] = -1e-3;
        a[(1, 1)] = 2e-3;
        a[(2, 3)] = 0.5;
        a[(3, 4)] = 0.5;
        a[(1, 2)] = 1e-3;
        let mean_w = [0.5, 0.0, 4.0, 0.0, 0.01, 0.0];
        let cov_w = Matrix6::from_fn(|r, c| if r == c { 1.0 + r as f64 } else { 0.1 }) * 0.1;
        let mv = a * Vector6::from(mean_w);
        let g = JointGaussian::from_admittance(
            1.0,
            mean_w,
            &cov_w,
            &a,
            [mv[0], mv[1], mv[2], mv[3]],
            &(Matrix4::identity() * 1e-6),
        );
        let kd = Matrix6::from_diagonal(&Vector6::new(1e3, 1e3, 1e3, 1.0, 1.0, 1.0));
        let gains = LoopGains::design_rule(kd, Matrix6::identity());
        let before = CellGmr::compile(std::slice::from_ref(&g)).unwrap();
        assert!(!check(&before, &FeedLaw::default(), &gains, 1e-4).holds());
        let after = CellGmr::compile(&theorem1_structure(&[g]).unwrap()).unwrap();
        let report = check(&after, &FeedLaw::default(), &gains, 1e-4);
        assert!(report.holds(), "{report:?}");
        let a = after.component(0).unwrap().admittance();
        assert!(a[(0, 0)] >= -1e-7 && a[(1, 2)].abs() < 1e-7, "{a}");
    }

    #[test]
    fn a_capped_mixture_stays_within_the_cap_and_keeps_theorem_1() {
        let mut g = damper(false, 0.0);
        g.weight = 1.0;
        let structured = theorem1_structure(&[g]).expect("projects");
        let cap = AdmittanceCap {
            linear: 1e-3,
            angular: 0.1,
        };
        let capped = cap_admittance(&structured, &cap).expect("caps");
        let gmr = CellGmr::compile(&capped).expect("compiles");
        let a = gmr.component(0).expect("one component").admittance();
        let before = CellGmr::compile(&structured).expect("compiles");
        let a0 = before.component(0).expect("one component").admittance();
        // Lateral 2e-3 on the diagonal (Frobenius 2.83e-3), tilt 0.5 (0.707): each
        // block scaled onto its cap, the v_x/M_y coupling by the geometric mean.
        let (s_lin, s_ang) = (1e-3 / (2e-3 * 2f64.sqrt()), 0.1 / (0.5 * 2f64.sqrt()));
        let close = |x: f32, y: f64| (f64::from(x) - y).abs() <= 1e-5 * y.abs() + 1e-9;
        assert!(close(a[(0, 0)], s_lin * f64::from(a0[(0, 0)])));
        assert!(close(a[(2, 3)], s_ang * f64::from(a0[(2, 3)])));
        assert!(close(
            a[(0, 4)],
            (s_lin * s_ang).sqrt() * f64::from(a0[(0, 4)])
        ));
        assert!(gmr.component(0).expect("one").preload().norm() < 1e-9);
        let (report, _) = crate::check::report::stability(
            &gmr,
            &shared::admittance::FeedLaw::default(),
            &crate::check::report::StabilitySettings::default(),
        );
        assert!(report.holds(), "Theorem 1 after the cap");
        // A cap the damper is already within changes nothing.
        let loose = AdmittanceCap {
            linear: 1.0,
            angular: 10.0,
        };
        let same = cap_admittance(&structured, &loose).expect("caps");
        let a1 = CellGmr::compile(&same)
            .expect("compiles")
            .component(0)
            .expect("one")
            .admittance();
        assert!((a1 - a0).norm() <= 1e-6 * a0.norm());
    }

    #[test]
    fn each_component_is_held_to_its_own_cap_and_a_zero_cap_zeroes_only_its_block() {
        let mut g = damper(false, 0.0);
        g.weight = 0.5;
        let structured = theorem1_structure(&[g.clone(), g]).expect("projects");
        let loose = AdmittanceCap {
            linear: 1.0,
            angular: 10.0,
        };
        let no_tilt = AdmittanceCap {
            linear: 1.0,
            angular: 0.0,
        };
        let capped = cap_each(&structured, &[loose, no_tilt]).expect("caps");
        let gmr = CellGmr::compile(&capped).expect("compiles");
        let before = CellGmr::compile(&structured).expect("compiles");
        let admittance = |gmr: &CellGmr, k: usize| gmr.component(k).expect("two").admittance();
        let (a0, a1) = (admittance(&gmr, 0), admittance(&gmr, 1));
        let original = admittance(&before, 0);
        // The first is within its cap and unchanged; the second keeps its lateral block
        // and loses its tilt block and the couplings.
        assert!(
            (a0 - original).norm() <= 1e-6 * original.norm(),
            "{a0} {original}"
        );
        assert!((a1[(0, 0)] - original[(0, 0)]).abs() <= 1e-6 * original[(0, 0)].abs());
        // (Zero but for the yielding floor's 1e-6 of the largest eigenvalue, in f32.)
        for (r, c) in [(2, 3), (3, 4), (0, 4)] {
            assert!(a1[(r, c)].abs() < 1e-8, "({r}, {c}): {a1}");
        }
        assert!(matches!(
            cap_each(&structured, &[loose]),
            Err(FitError::InvalidMixture { .. })
        ));
    }
}
