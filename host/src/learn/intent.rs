//! What the person meant, beyond the paper (issue 16): the recorded velocity less the
//! hand's passive give.
//!
//! A hand is a mass on a spring and damper about an equilibrium `x_c` the person moves
//! (the equilibrium-point account of reaching). Quasi-statically the spring balances
//! the contact force `F` on the peg, `k (x − x_c) = F`, so the recorded velocity is
//! `ẋ = ẋ_c + Ḟ / k`: the intended velocity plus a give that follows the force's rate.
//! The paper fits `ẋ`; a robot driven by that fit replays the hand's compliance as
//! well as the skill, and where the bore holds the peg still (`ẋ ≈ 0`) it misses the
//! intent, which shows only as force.
//!
//! The hand is identified from the logs where the intent is known: the first moments
//! of contact, shorter than any reaction, when the person still does what they did in
//! free space (no lateral motion but tremor). There the contact pushes the hand aside,
//! and `ΔF = m ẍ + k Δx + c Δẋ` per lateral axis (`Δ`: since the touch), fitted
//! integrated once so that nothing is differentiated, `∫ΔF = m Δẋ + k ∫Δx + c Δx`
//! (least squares over every demonstration's window, signs as the log's force
//! convention). The
//! intended lateral velocity is then `v − Ḟ / k`; the tilt rates are left as recorded
//! (the touch shows the lateral give only). Every figure comes from the logged samples.
//!
//! The window must let the spring show: its share of the force at `t` after the touch
//! is about `(ω t)² / 2`, `ω = √(k/m)`. For the measured endpoint masses (0.23–0.89 kg)
//! and stiffnesses (300 N/m and up) it is a third or more at 40 ms; for a 1.5 kg mass
//! it is under a tenth, and the fit then confuses the spring with the inertia (a
//! 1.5 kg hand gave a negative stiffness in development).

use nalgebra::{DMatrix, DVector};
use shared::gmr::WRENCH_DIM;

use super::joint::JointSample;

/// The hand's passive give as the touches show it.
#[derive(Clone, Debug, PartialEq)]
pub struct HandCompliance {
    /// Lateral stiffness, N/m (signed as the log's force convention: `ΔF = k Δx`).
    pub stiffness: f64,
    /// Lateral damping, N·s/m (same convention).
    pub damping: f64,
    /// Effective mass, kg (same convention).
    pub mass: f64,
    /// Touch windows used (two axes a demonstration).
    pub windows: usize,
    /// RMS residual of the fit, N·s (of the force's integral).
    pub residual: f64,
}

/// Why the give could not be estimated.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum IntentError {
    /// Too few touch samples.
    #[error("{0} touch samples are too few to estimate the hand's stiffness")]
    TooFewSamples(usize),
    /// The touches do not move the hand enough to separate its stiffness, damping and
    /// mass, or the stiffness came out not positive.
    #[error("the touches do not show the hand's stiffness (fitted {stiffness} N/m)")]
    Degenerate {
        /// The fitted stiffness, N/m (NaN if the fit had no solution).
        stiffness: f64,
    },
    /// A rate or window not finite and positive.
    #[error("sample rate {0} Hz or touch window is not usable")]
    Rate(f64),
}

/// The touch window: 40 ms, under the fastest reaction to touch (long-latency reflexes
/// 50–100 ms, docs/cell-parameters.md).
pub const TOUCH_WINDOW_S: f64 = 0.04;

/// One sample of a touch window: the regressors (Δv, ∫Δx, Δx), the target ∫ΔF, the
/// time τ since the window began.
type TouchRow = ([f64; 3], f64, f64);

/// A channel's derivative by central difference over `±h` samples.
fn rate(demo: &[JointSample], i: usize, h: usize, rate_hz: f64, channel: usize) -> f64 {
    let (a, b) = (i.saturating_sub(h), (i + h).min(demo.len() - 1));
    let span = (b - a).max(1) as f64 / rate_hz;
    (demo[b][channel] - demo[a][channel]) / span
}

/// Half-width of the force rate's central difference: 25 ms. A measured Mini45's noise
/// (28 mN) through a 5 ms difference is a rate noise of some 2 N/s, which over a hand
/// of 300 N/m is a "give" of several mm/s, above the intent itself. 25 ms divides the
/// rate's white-noise part by about 11 (`(25/5)^1.5`) and still follows the person, whose
/// reactions take 60 ms and more; measured on `teach`'s seed 1, the intended model's
/// held-out error fell from 19.5 to 8.95 mm/s (standard deviation), the rest being the
/// touches' real give.
fn half_width(rate_hz: f64) -> usize {
    ((0.025 * rate_hz).round() as usize).max(1)
}

/// Estimates the hand's lateral stiffness, damping and mass from the first `window_s`
/// of every demonstration's contact phase (`demos`: contact samples at `rate_hz`, the
/// chain's common base). Fails if the stiffness does not come out positive.
pub fn estimate(
    demos: &[Vec<JointSample>],
    rate_hz: f64,
    window_s: f64,
) -> Result<HandCompliance, IntentError> {
    if !(rate_hz.is_finite() && rate_hz > 0.0 && window_s.is_finite() && window_s > 0.0) {
        return Err(IntentError::Rate(rate_hz));
    }
    let n = (window_s * rate_hz).round() as usize;
    let dt = 1.0 / rate_hz;
    let (mut rows, mut targets, mut windows) = (Vec::new(), Vec::new(), 0usize);
    for demo in demos.iter().filter(|d| d.len() > n) {
        for axis in 0..2 {
            let (force, velocity) = (axis, WRENCH_DIM + axis);
            // Integrated once, so nothing is differentiated: ∫ΔF = m Δv + k ∫Δx + c Δx
            // + b τ, where b τ is the window's own offset (the hand's acceleration and
            // velocity at the first sample): projected out of each window's columns.
            let (mut dx, mut int_dx, mut int_df) = (0.0, 0.0, 0.0);
            let mut window: Vec<TouchRow> = Vec::with_capacity(n);
            for i in 1..n {
                let (before, now) = (&demo[i - 1], &demo[i]);
                let dx_before = dx;
                dx += 0.5 * (before[velocity] + now[velocity]) * dt;
                int_dx += 0.5 * (dx_before + dx) * dt;
                int_df += 0.5 * (before[force] + now[force] - 2.0 * demo[0][force]) * dt;
                window.push((
                    [now[velocity] - demo[0][velocity], int_dx, dx],
                    int_df,
                    i as f64 * dt,
                ));
            }
            // Each column's projection on τ (least squares through the origin) removed.
            let tt: f64 = window.iter().map(|w| w.2 * w.2).sum();
            let on_time = |value: fn(&TouchRow) -> f64| {
                window.iter().map(|w| value(w) * w.2).sum::<f64>() / tt
            };
            let columns = [
                on_time(|w| w.0[0]),
                on_time(|w| w.0[1]),
                on_time(|w| w.0[2]),
            ];
            let target = on_time(|w| w.1);
            for (x, y, t) in &window {
                rows.push(std::array::from_fn::<f64, 3, _>(|c| x[c] - columns[c] * t));
                targets.push(y - target * t);
            }
            windows += 1;
        }
    }
    if rows.len() < 30 {
        return Err(IntentError::TooFewSamples(rows.len()));
    }
    // The regressors' scales differ by orders of magnitude and the spring's column is
    // nearly collinear with the others in a short window (condition numbers of 1e6):
    // solved by SVD on the columns scaled to unit norm, not by normal equations.
    let a = DMatrix::from_fn(rows.len(), 3, |r, c| rows[r][c]);
    let scale = DVector::from_fn(3, |c, _| a.column(c).norm().max(f64::MIN_POSITIVE));
    let scaled = DMatrix::from_fn(rows.len(), 3, |r, c| a[(r, c)] / scale[c]);
    let y = DVector::from_vec(targets);
    let degenerate = IntentError::Degenerate {
        stiffness: f64::NAN,
    };
    let beta = scaled
        .svd(true, true)
        .solve(&y, 1e-12)
        .map_err(|_| degenerate.clone())?
        .component_div(&scale);
    if !(beta[1].is_finite() && beta[1] > 0.0) {
        return Err(IntentError::Degenerate { stiffness: beta[1] });
    }
    let residual = ((&a * &beta - &y).norm_squared() / rows.len() as f64).sqrt();
    Ok(HandCompliance {
        stiffness: beta[1],
        damping: beta[2],
        mass: beta[0],
        windows,
        residual,
    })
}

impl HandCompliance {
    /// `demo` with its lateral velocity replaced by the intended `v − Ḟ / k`; the
    /// wrench and the tilt rates are untouched.
    pub fn intended(&self, demo: &[JointSample], rate_hz: f64) -> Vec<JointSample> {
        let h = half_width(rate_hz);
        (0..demo.len())
            .map(|i| {
                let mut s = demo[i];
                for axis in 0..2 {
                    s[WRENCH_DIM + axis] -= rate(demo, i, h, rate_hz, axis) / self.stiffness;
                }
                s
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// One axis of a demonstration's contact phase from its touch: a hand of mass `m`,
    /// stiffness `k` and damping 15 N·s/m about an equilibrium the person moves, and a
    /// chamfer whose surface passes under the peg at `slide` m/s through a contact of
    /// 2e4 N/m. The person reacts 80 samples after the touch, yielding to the force
    /// they felt then. Integrated at 10 kHz, sampled at 1 kHz; returns the samples and
    /// the intended velocity of each.
    fn simulate(m: f64, k: f64, slide: f64, rng: &mut StdRng) -> (Vec<JointSample>, Vec<f64>) {
        let (c, k_e, delay) = (15.0, 2e3, 80);
        let (mut x, mut v, mut x_c) = (0.0f64, 0.0f64, 0.0f64);
        let (mut forces, mut samples, mut intended) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..1500 {
            let v_c = if i >= delay {
                let felt: f64 = forces[i - delay];
                2e-3 * felt / (1.0 + felt.abs() / 4.0)
            } else {
                0.0
            };
            let mut force = 0.0;
            for j in 0..10 {
                let t = (i * 10 + j) as f64 * 1e-4;
                x_c += v_c * 1e-4;
                force = (k_e * (slide * t - x)).clamp(0.0, 3.0);
                let a = (force - k * (x - x_c) - c * (v - v_c)) / m;
                v += a * 1e-4;
                x += v * 1e-4;
            }
            forces.push(force);
            let mut s: JointSample = std::array::from_fn(|_| rng.random_range(-1e-5..1e-5));
            s[0] = force;
            s[2] = force.abs() + 0.5;
            s[6] = v;
            samples.push(s);
            intended.push(v_c);
        }
        (samples, intended)
    }

    #[test]
    fn a_known_hands_stiffness_is_recovered_from_the_touches_and_its_give_removed() {
        let (m, k) = (0.45, 500.0);
        let mut rng = StdRng::seed_from_u64(3);
        let (mut demos, mut truths) = (Vec::new(), Vec::new());
        for _ in 0..8 {
            let slide = rng.random_range(2e-3..8e-3);
            let (s, truth) = simulate(m, k, slide, &mut rng);
            demos.push(s);
            truths.push(truth);
        }
        let hand = estimate(&demos, 1000.0, TOUCH_WINDOW_S).expect("estimates");
        assert!(
            (hand.stiffness - k).abs() < 0.2 * k,
            "stiffness {} against {k}: {hand:?}",
            hand.stiffness
        );
        let (mut raw, mut removed) = (0.0, 0.0);
        for (demo, truth) in demos.iter().zip(&truths) {
            let intended = hand.intended(demo, 1000.0);
            for ((s, i), t) in demo.iter().zip(&intended).zip(truth) {
                raw += (s[6] - t).powi(2);
                removed += (i[6] - t).powi(2);
            }
        }
        // The removal is quasi-static (`Ḟ / k`): it leaves the hand's inertia and
        // damping in, so it takes out part of the give (39 % of the squared error here).
        assert!(
            removed < 0.75 * raw,
            "squared error to the intent: recorded {raw:.3e}, intended {removed:.3e}"
        );
    }

    #[test]
    fn too_few_samples_and_a_bad_rate_are_errors() {
        let demo = vec![[0.0; 10]; 20];
        assert!(matches!(
            estimate(std::slice::from_ref(&demo), 1000.0, TOUCH_WINDOW_S),
            Err(IntentError::TooFewSamples(_))
        ));
        assert!(matches!(
            estimate(&[demo], f64::NAN, TOUCH_WINDOW_S),
            Err(IntentError::Rate(r)) if r.is_nan()
        ));
    }
}
