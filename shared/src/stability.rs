//! The closed-loop stability conditions of Theorem 1, checked on the full 6-D
//! embedding of the learned admittance, with the margin of each condition.
//!
//! Theorem 1 (paper §III-C): with velocity controller `τ = K_P (ẋ_c − ẋ) − K_I x`,
//! damped environment `w = K_d ẋ` and admittance `ẋ_c = Σ h^i(w_e)[μ_ẋ^i + A^i (w_e − μ_w^i)]`,
//! the loop is asymptotically stable at rest if
//!
//! ```text
//! (12) K_P ⪰ 0     (13) K_I ≻ 0     (14) μ̄ = 0     (15) K_P A^i K_d ⪰ 0  ∀ i
//! ```
//!
//! **Stricter than the paper in two places**, because as stated the conditions admit
//! loops that are not asymptotically stable (found by the property tests): (12) is
//! checked as `K_P ≻ 0` (with `K_P = 0` every condition holds and the loop is
//! `ẍ = −K_I x`, undamped), and (13) also asks `K_I` to be symmetric (only its
//! symmetric part enters `xᵀ K_I x`, and a skew part, a circulatory stiffness, can
//! destabilise the loop: `K_I = I` plus a skew 1e4 between x and y is unstable).
//!
//! **What `w_e` is.** `w` is the wrench the robot applies to the environment, so
//! `w_e = w_d − w = −K_d ẋ` (with `w_d = 0`) is the wrench the environment applies
//! to the peg: exactly what the F/T sensor reads and what the GMR takes as input
//! (the contact wrench of [`crate::frames`]). An admittance *yields* when it moves
//! the peg along that wrench (`A ⪰ 0` on the contact axes); one that moves against
//! it pushes into the contact and fails (15).
//!
//! **The 6-D embedding.** The GMR gives the rows `v_x, v_y, ω_x, ω_y` (a 4×6 `A^i`).
//! The feed law adds the row `v_z = (v_feed/F_stop)(F_z − F_stop)`: an admittance
//! `v_feed/F_stop ≥ 0` on `F_z` that regulates the axial force to `F_stop` (its
//! constant part is a force set-point `w_d`, not a preload, so it does not enter
//! (14)); `ω_z = 0` is a zero row. (15) is checked on these 6×6 matrices.
//!
//! **(14) in practice.** `μ̄(w) = Σ h^i(w) b^i` with `b^i = μ_ẋ^i − A^i μ_w^i`; it
//! vanishes for every `w` when every `b^i` does, so the report gives `max_i |b^i|`
//! against a tolerance. Each (12), (13), (15) margin is the smallest eigenvalue of
//! the matrix's symmetric part, since `xᵀ M x = xᵀ sym(M) x`.
#![allow(non_snake_case)]

use crate::admittance::FeedLaw;
use crate::gmr::{Component, Gmr};
use heapless::Vec;
use nalgebra::{Matrix6, Vector4};

/// The loop gains of Theorem 1 (SI units; 6×6 over `[x y z rx ry rz]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopGains {
    /// Velocity-loop proportional gain `K_P`.
    pub kp: Matrix6<f64>,
    /// Position (integral) gain `K_I`.
    pub ki: Matrix6<f64>,
    /// Environment damping `K_d` (`w = K_d ẋ`).
    pub kd: Matrix6<f64>,
}

impl LoopGains {
    /// The paper's design rule `K_P = K_dᵀ`, which turns (15) into `K_dᵀ A^i K_d ⪰ 0`.
    pub fn design_rule(kd: Matrix6<f64>, ki: Matrix6<f64>) -> Self {
        Self {
            kp: kd.transpose(),
            ki,
            kd,
        }
    }
}

/// One condition's outcome: `margin ≥ 0` (or `> 0` for a strict condition) holds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Condition {
    /// Smallest eigenvalue of the symmetric part, or `tolerance − max |b^i|` for (14).
    pub margin: f64,
    /// Whether the condition holds (with the round-off allowance of [`Condition::new`]).
    pub holds: bool,
}

impl Condition {
    /// Round-off allowance relative to the matrix's scale: an exact zero eigenvalue
    /// computes as ~1e-16·scale, which must still count as semidefinite.
    const RELATIVE_ROUND_OFF: f64 = 1e-9;

    fn semidefinite(m: &Matrix6<f64>) -> Self {
        let margin = min_sym_eigenvalue(m);
        let holds = margin >= -Self::RELATIVE_ROUND_OFF * m.amax().max(f64::MIN_POSITIVE);
        Self { margin, holds }
    }

    fn definite(m: &Matrix6<f64>) -> Self {
        let margin = min_sym_eigenvalue(m);
        Self {
            margin,
            holds: margin > Self::RELATIVE_ROUND_OFF * m.amax(),
        }
    }

    /// Definite, and symmetric to round-off.
    fn symmetric_definite(m: &Matrix6<f64>) -> Self {
        let c = Self::definite(m);
        let skew = (m - m.transpose()).amax();
        Self {
            holds: c.holds && skew <= Self::RELATIVE_ROUND_OFF * m.amax(),
            ..c
        }
    }
}

/// The smallest eigenvalue of `(M + Mᵀ)/2`; NaN for a non-finite matrix.
pub fn min_sym_eigenvalue(m: &Matrix6<f64>) -> f64 {
    if !m.iter().all(|x| x.is_finite()) {
        return f64::NAN;
    }
    let sym = (m + m.transpose()) * 0.5;
    sym.symmetric_eigenvalues().min()
}

/// The full report, one entry per condition and per component.
#[derive(Clone, Debug, PartialEq)]
pub struct StabilityReport<const N: usize> {
    /// (12) `K_P ⪰ 0`.
    pub kp: Condition,
    /// (13) `K_I ≻ 0`.
    pub ki: Condition,
    /// (14) `μ̄ = 0`: margin `tolerance − max_i |b^i|` (velocity units, mixed m/s and rad/s).
    pub preload: Condition,
    /// The largest preload `max_i |b^i|`.
    pub max_preload: f64,
    /// (15) `K_P A^i K_d ⪰ 0`, per component.
    pub components: Vec<Condition, N>,
    /// Per component, the smallest eigenvalue of the leading 5×5 block of
    /// `sym(K_P A^i K_d)`: the axes the law drives. `ω_z = 0` leaves the sixth axis
    /// undriven, so the full matrix is at best semidefinite (margin 0); this block
    /// says how far from the boundary the driven axes are.
    pub driven_margins: Vec<f64, N>,
}

impl<const N: usize> StabilityReport<N> {
    /// Every condition holds: Theorem 1 applies.
    pub fn holds(&self) -> bool {
        self.kp.holds
            && self.ki.holds
            && self.preload.holds
            && self.components.iter().all(|c| c.holds)
    }

    /// The component with the smallest (15) margin on the driven axes, and that margin.
    pub fn worst_component(&self) -> (usize, f64) {
        self.driven_margins
            .iter()
            .copied()
            .enumerate()
            .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a })
    }
}

/// `A^i` on all six axes: GMR rows at `v_x v_y ω_x ω_y`, the feed row at `v_z`, zero at `ω_z`.
pub fn embed_admittance(component: &Component, feed: &FeedLaw) -> Matrix6<f64> {
    const GMR_ROWS: [usize; 4] = [0, 1, 3, 4];
    let a = component.admittance();
    let mut m = Matrix6::zeros();
    for (r4, &r6) in GMR_ROWS.iter().enumerate() {
        for c in 0..6 {
            m[(r6, c)] = f64::from(a[(r4, c)]);
        }
    }
    m[(2, 2)] = f64::from(feed.admittance());
    m
}

/// Checks Theorem 1 for a compiled model, its feed law and the loop gains.
/// `preload_tolerance` is the largest `|b^i|` accepted as zero for (14).
pub fn check<const N: usize>(
    gmr: &Gmr<N>,
    feed: &FeedLaw,
    gains: &LoopGains,
    preload_tolerance: f64,
) -> StabilityReport<N> {
    let max_preload = gmr
        .components()
        .map(|c| {
            let b: Vector4<f32> = c.preload();
            f64::from(b.norm())
        })
        .fold(0.0, f64::max);
    let preload_margin = preload_tolerance - max_preload;
    let mut components = Vec::new();
    let mut driven_margins = Vec::new();
    for c in gmr.components() {
        let m = gains.kp * embed_admittance(&c, feed) * gains.kd;
        let sym = (m + m.transpose()) * 0.5;
        let driven = sym.fixed_view::<5, 5>(0, 0).into_owned();
        // Both pushes fit: a compiled model has at most N components.
        let _ = components.push(Condition::semidefinite(&m));
        let _ = driven_margins.push(driven.symmetric_eigenvalues().min());
    }
    StabilityReport {
        kp: Condition::definite(&gains.kp),
        ki: Condition::symmetric_definite(&gains.ki),
        preload: Condition {
            margin: preload_margin,
            holds: preload_margin >= 0.0,
        },
        max_preload,
        components,
        driven_margins,
    }
}
