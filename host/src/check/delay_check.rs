//! A delay-aware stability check of the admittance loop against a stiff contact,
//! beyond Theorem 1 (issue 15, item 3).
//!
//! Theorem 1 ([`shared::stability`]) has no delay in it and an environment with only
//! damping. This module checks the loop the cell actually closes: a **sampled**
//! controller, a delay, the command shaping and the servo, against a **spring**.
//!
//! # The loop, per axis
//!
//! Lateral (`x`, `y`: stiffness `k` N/m, admittance `a` m/s per N) and tilt (`θ_x`,
//! `θ_y`: `k_θ` N·m/rad, `a` rad/s per N·m) have the same form:
//!
//! ```text
//!  w[n] = −k x(nT)                          the contact pushes back (sampled every T)
//!  u[n] = a w[n]                            the admittance's velocity command
//!  u(t) = u[n] on [nT, (n+1)T)              zero-order hold
//!  ─→ e^{−s τ_d} ─→ 1/(1 + s τ_l) ─→ ω²/(s + ω)² ─→ 1/s ─→ x
//!     transport     shaping lag      servo (critically    position integrates
//!     delay                          damped, ω = 2π f_s)  the achieved velocity
//! ```
//!
//! It is discretised **exactly**: the chain's state-space matrices through the matrix
//! exponential, the delay `τ_d = mT + θ` (`0 ≤ θ < T`) split as a fractional-delay
//! zero-order hold (the command of cycle `n − m − 1` acts for `θ` of the interval,
//! that of `n − m` for the rest), so no delay is rounded. The closed loop is a linear
//! map on `(plant state, the last m + 1 commands)`, of characteristic polynomial
//! `z^{m+1} D(z) + a k (z N_now(z) + N_prev(z))` (`D = det(zI − Φ)`, `N_b = C adj(zI −
//! Φ) b` by Faddeev–LeVerrier, so no coefficient is a difference of near-equal
//! ones). Stability (every root strictly inside the unit circle) is decided by the
//! Schur–Cohn test on it, O(degree²) and free of iteration; [`spectral_radius`] gives
//! the radius itself from the closed-loop matrix's eigenvalues (real Schur), and the
//! tests hold the two to agree.
//!
//! `demo::loop_delay`'s "half a cycle" is the hold's mean delay and its
//! `2/(2π f_s)` the servo's: both are here as dynamics, not as added delay.
//!
//! On a torque-level velocity PI (the `paper` profile) the servo and the integrator are
//! replaced by the arm's own dynamics, `m ẍ = K_P(ẋ_c − ẋ) + K_I(x_c − x) − k x`
//! ([`ArmDynamics`]): the contact loads this arm, so the plant depends on `k`.
//!
//! # What the answer depends on
//!
//! Behind a servo `a` and `k` enter only as the product `a k`, so the critical
//! admittance is `(a k)_crit / k`, smallest at the stiffest contact; behind an arm
//! they do not. [`AxisLoop::limit`] evaluates a grid over the stiffness range and
//! takes the smallest either way, and the worse of the shaping lag and none (a jerk
//! limiter passes small steps unshaped).
//!
//! # The margin: a gain margin
//!
//! An admittance passes with margin `g_m` (a [`GainMargin`]) when `g_m a` is still
//! below the critical gain. Chosen over a spectral-radius bound because (a) since only
//! `a k` matters, a gain margin of `g_m` is exactly a margin on the contact stiffness
//! (the loop survives `g_m k_max`), the figure the cell knows least (notes: 3e5–3e6
//! N/m); (b) a spectral-radius bound depends on the cycle (the same continuous decay
//! rate is a radius nearer 1 at 1 ms than at 8 ms), so one number would mean different
//! things per profile. For comparison: the old cap `A k τ ≤ 0.3` is a gain margin of
//! about `(π/2)/0.3 = 5.2` on the continuous delay loop.
//!
//! # A mixture
//!
//! Per component, the lateral block `A[(v_x,v_y),(F_x,F_y)]` and the tilt block
//! `A[(ω_x,ω_y),(M_x,M_y)]` of the compiled (f32) admittance. Because both axes of a
//! block see the same dynamics `G(z)`, `det(I + k B G(z)) = Π_i (1 + k λ_i G(z))`: the
//! loop with a constant block `B` is stable exactly when each scalar loop with the
//! (possibly complex) gain `λ_i` is. So each component gets an **exact** loop margin:
//! how far its block can be scaled before the loop with it is unstable, over the
//! stiffness range. Eigenvalues below a millionth of the block's norm are neutral
//! (they leave the integrator's pole at 1: nothing moves along them); a negative
//! real eigenvalue (a pushing block) has margin 0.
//!
//! **The convex bound.** `λ_max` of the symmetric part is convex in the matrix, so a
//! blend `Σ h^i A^i` (`h^i ≥ 0`, `Σ h^i = 1`) never has a larger one than the largest
//! component's. When every block is symmetric (and yielding, `λ_min ≥ 0`), a blend's
//! eigenvalues lie in `[0, max_i λ_max(sym B^i)]`, so that figure under the cap covers
//! every blend. Its limits: (1) with skew parts (Theorem 1's projection keeps them)
//! the blend's eigenvalues may be complex, and the bound covers only their real
//! parts, while the loop's stable region narrows off the real axis
//! ([`ConvexBound::covers_blends`] says which case holds); (2) it is a frozen-gain
//! argument: the responsibilities `h^i(w)` vary with the wrench, so the GMR's local
//! slope `∂ẋ/∂w = Σ h^i A^i + Σ (∂h^i/∂w) (…)` can exceed every component's.
//!
//! **The sampled bound.** So the compiled GMR's own Jacobian is estimated by central
//! differences at wrenches the caller gives (e.g. the training samples), and its
//! blocks' largest singular value (which bounds every eigenvalue's modulus) is checked
//! against the cap. It is sampled (nothing between the samples is seen) and it bounds
//! the slope's size, not its direction.
//!
//! **Not modelled:** the coupling blocks (`v` from `M`, `ω` from `F`) and the
//! contact's own lateral-tilt coupling; contact damping and the peg's mass; the jerk
//! limiter's nonlinearity (see [`shaping_lag`]); the supervisor's limits.

use core::fmt;
use std::f64::consts::{PI, TAU};

use nalgebra::{Complex, DMatrix, Matrix2, Schur};
use shared::frames::{Tip, Wrench};
use shared::gmr::{CellGmr, GmrError};
use thiserror::Error;

use shared::admittance::FeedLaw;

use crate::learn::structure::AdmittanceCap;

/// The most delay cycles modelled (the closed loop has one state per cycle of delay).
pub const MAX_DELAY_CYCLES: usize = 400;

/// Eigenvalues of a block below this fraction of its norm are neutral.
const NEUTRAL: f64 = 1e-6;

/// Points of the stiffness grid (geometric, both ends included).
const STIFFNESS_GRID: usize = 9;

/// Why a check could not be made.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum DelayError {
    /// A parameter is NaN or infinite.
    #[error("{what} is not finite ({value})")]
    NonFinite {
        /// Which parameter.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// A parameter that must be positive is not.
    #[error("{what} must be positive, got {value}")]
    NotPositive {
        /// Which parameter.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// A parameter that must not be negative is.
    #[error("{what} must not be negative, got {value}")]
    Negative {
        /// Which parameter.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// `min > max` in a [`StiffnessRange`].
    #[error("stiffness range reversed: min {min} > max {max}")]
    Reversed {
        /// The range's lower end.
        min: f64,
        /// The range's upper end.
        max: f64,
    },
    /// A gain margin below 1 would accept unstable loops.
    #[error("gain margin must be at least 1, got {0}")]
    MarginBelowOne(f64),
    /// The delay spans more cycles than [`MAX_DELAY_CYCLES`].
    #[error("the delay spans {cycles} cycles; at most {max} are modelled")]
    DelayTooLong {
        /// Cycles of delay asked for.
        cycles: usize,
        /// [`MAX_DELAY_CYCLES`].
        max: usize,
    },
    /// A profile with both a servo bandwidth and an arm (they model the same stage).
    #[error("a loop profile has a servo bandwidth or an arm, not both")]
    ArmAndServo,
    /// The eigenvalue solver did not converge.
    #[error("the eigenvalue solver did not converge")]
    Eigen,
    /// The loop stayed stable up to an absurd gain (the search gave up).
    #[error("the loop is stable up to a loop gain of {gain:e} 1/s: no crossing found")]
    NoCrossing {
        /// The largest loop gain `a k` tried, 1/s.
        gain: f64,
    },
    /// The GMR could not be evaluated at a probe wrench.
    #[error("the GMR failed at probe wrench {index}: {error:?}")]
    Gmr {
        /// Index of the probe wrench.
        index: usize,
        /// The evaluator's error.
        error: GmrError,
    },
}

fn finite(what: &'static str, value: f64) -> Result<f64, DelayError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(DelayError::NonFinite { what, value })
    }
}

fn positive(what: &'static str, value: f64) -> Result<f64, DelayError> {
    if finite(what, value)? > 0.0 {
        Ok(value)
    } else {
        Err(DelayError::NotPositive { what, value })
    }
}

fn non_negative(what: &'static str, value: f64) -> Result<f64, DelayError> {
    if finite(what, value)? >= 0.0 {
        Ok(value)
    } else {
        Err(DelayError::Negative { what, value })
    }
}

/// The dynamics between an admittance command and the motion, for one axis (SI: s, Hz).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopProfile {
    /// The controller's cycle `T`: it reads the wrench and commands once per cycle.
    pub cycle: f64,
    /// Pure transport delay `τ_d` from reading the wrench to the servo acting on the
    /// command: command buffering, the servo's latency, the sample's age.
    pub transport_delay: f64,
    /// Time constant `τ_l` of a first-order lag for the command shaping (0: none);
    /// [`shaping_lag`] derives it from a jerk limiter's limits.
    pub shaping_lag: f64,
    /// Bandwidth `f_s` of the servo as a critically damped second order
    /// `ω²/(s + ω)²`, `ω = 2π f_s` (`None`: an ideal servo, or the arm below).
    pub servo_bandwidth_hz: Option<f64>,
    /// A dynamic arm end under a velocity PI, which the contact loads, in place of a
    /// servo the contact cannot move (`None`: the servo above). Not with a bandwidth.
    pub arm: Option<ArmDynamics>,
}

/// One axis of an arm end under a velocity PI at torque level, the loop Theorem 1
/// models: `m ẍ = K_P (ẋ_c − ẋ) + K_I (x_c − x) − k x`, with `ẋ_c` the (shaped)
/// admittance command and `k x` the contact's push. Unlike a position servo, the
/// contact moves this arm: against a stiff contact it pushes with `K_P ẋ_c` (plus the
/// slow integral `K_I (x_c − x)`), and the arm's mass on the contact stiffness is a
/// resonance the PI damps. Linear (kg, N·s/m, N/m) or angular (kg·m², N·m·s/rad,
/// N·m/rad). The PI is modelled continuous; a real one is sampled (the virtual cell
/// holds it for its 1 ms period), which the in-cell test (`tools/tests/delay_in_cell.rs`)
/// covers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmDynamics {
    /// Effective mass (or inertia) of the arm end.
    pub mass: f64,
    /// Velocity gain `K_P`.
    pub kp: f64,
    /// Position (integral) gain `K_I` (see [`ArmDynamics::couples_its_integral`]).
    pub ki: f64,
}

/// Below this `K_I / k` the integral's state is left out of an arm's loop (its `K_I`
/// kept as stiffness): see [`ArmDynamics::couples_its_integral`].
const INTEGRAL_COUPLING: f64 = 1e-3;

impl ArmDynamics {
    /// Whether the loop against stiffness `k` models `x_c`. The integral's own mode lies
    /// at `s ≈ −a K_I/(1 + a K_P)`: stable for every yielding admittance, and slower
    /// than the contact by `K_I/k`. Below `K_I/k` = 1e-3 it is left out: its
    /// stiffness is still added to the contact's (so the fast dynamics stay exact to a
    /// part in `K_I/k`), and its root, within ~1e-9 of the unit circle at the small gains
    /// the search starts from, is below what the stability test resolves.
    pub fn couples_its_integral(&self, k: f64) -> bool {
        self.ki > INTEGRAL_COUPLING * k
    }

    fn validate(&self) -> Result<(), DelayError> {
        positive("arm mass", self.mass)?;
        non_negative("arm K_P", self.kp)?;
        non_negative("arm K_I", self.ki)?;
        Ok(())
    }
}

impl LoopProfile {
    /// A profile from its four numbers, checked (cycle > 0; delay, lag ≥ 0; bandwidth
    /// > 0; all finite).
    pub fn new(
        cycle: f64,
        transport_delay: f64,
        shaping_lag: f64,
        servo_bandwidth_hz: Option<f64>,
    ) -> Result<Self, DelayError> {
        let p = Self {
            cycle,
            transport_delay,
            shaping_lag,
            servo_bandwidth_hz,
            arm: None,
        };
        p.validate()?;
        Ok(p)
    }

    /// A torque-level velocity PI on the arm's dynamics ([`ArmDynamics`]) at `cycle`,
    /// `transport_delay` from reading the wrench to the new velocity reference, the
    /// command shaping's `shaping_lag` before it.
    pub fn velocity_pi(
        cycle: f64,
        transport_delay: f64,
        shaping_lag: f64,
        arm: ArmDynamics,
    ) -> Result<Self, DelayError> {
        let p = Self {
            cycle,
            transport_delay,
            shaping_lag,
            servo_bandwidth_hz: None,
            arm: Some(arm),
        };
        p.validate()?;
        Ok(p)
    }

    /// A sampled integrator behind a pure delay: no shaping, an ideal servo.
    pub fn ideal(cycle: f64, transport_delay: f64) -> Result<Self, DelayError> {
        Self::new(cycle, transport_delay, 0.0, None)
    }

    /// FANUC Stream Motion (J519) position streaming. `cycle`: 8 ms, or 4 ms where
    /// the controller offers it (UnderAutomation: "communication cycle (2, 4 or 8 ms
    /// depending on the controller)"). `buffer_depth`: commands queued before the robot
    /// moves (`$STMO.$START_MOVE`, default 1 per UnderAutomation; the virtual FANUC
    /// uses 3), each one cycle of delay. `servo_latency`: the robot's filter and
    /// interpolation delay (`$FLTR_LN`; no figure published: the virtual cell assumes
    /// 16 ms). `shaping_lag`: the controller's jerk limiter ([`shaping_lag`]).
    /// `servo_bandwidth_hz`: the position servo (virtual cell: 25 Hz, assumed).
    pub fn stream_motion(
        cycle: f64,
        buffer_depth: usize,
        servo_latency: f64,
        shaping_lag: f64,
        servo_bandwidth_hz: f64,
    ) -> Result<Self, DelayError> {
        let cycle = positive("cycle", cycle)?;
        let latency = non_negative("servo latency", servo_latency)?;
        Self::new(
            cycle,
            buffer_depth as f64 * cycle + latency,
            shaping_lag,
            Some(servo_bandwidth_hz),
        )
    }

    /// A torque-level Cartesian velocity loop idealised as a velocity servo the contact
    /// does not load: `delay` its read-to-torque latency, no command shaping, its
    /// closed-loop bandwidth `servo_bandwidth_hz` (none for an ideal one). A comparison
    /// row; the loop Theorem 1 models, loaded by the contact, is
    /// [`LoopProfile::velocity_pi`].
    pub fn torque_loop(
        cycle: f64,
        delay: f64,
        servo_bandwidth_hz: Option<f64>,
    ) -> Result<Self, DelayError> {
        Self::new(cycle, delay, 0.0, servo_bandwidth_hz)
    }

    /// Checks every field (see [`LoopProfile::new`]) and that the delay spans at most
    /// [`MAX_DELAY_CYCLES`].
    pub fn validate(&self) -> Result<(), DelayError> {
        positive("cycle", self.cycle)?;
        non_negative("transport delay", self.transport_delay)?;
        non_negative("shaping lag", self.shaping_lag)?;
        if let Some(f) = self.servo_bandwidth_hz {
            positive("servo bandwidth", f)?;
        }
        if let Some(arm) = &self.arm {
            arm.validate()?;
            if self.servo_bandwidth_hz.is_some() {
                return Err(DelayError::ArmAndServo);
            }
        }
        let cycles = self.transport_delay / self.cycle;
        if cycles > MAX_DELAY_CYCLES as f64 {
            return Err(DelayError::DelayTooLong {
                cycles: cycles.ceil() as usize,
                max: MAX_DELAY_CYCLES,
            });
        }
        Ok(())
    }

    /// A natural time scale of the loop (s): cycle, delay, lag, the servo's mean
    /// delay `2/ω` and the arm's velocity time constant `m/K_P`. The critical loop
    /// gain is of order its inverse.
    fn time_scale(&self) -> f64 {
        self.cycle
            + self.transport_delay
            + self.shaping_lag
            + self.servo_bandwidth_hz.map_or(0.0, |f| 2.0 / (TAU * f))
            + self
                .arm
                .filter(|a| a.kp > 0.0)
                .map_or(0.0, |a| a.mass / a.kp)
    }
}

/// The time constant of a first-order lag standing in for a jerk limiter, for a
/// velocity step of `step` (m/s or rad/s) under `jerk` (m/s³) and `accel` (m/s²)
/// limits: the mean delay of the limiter's S-curve response, which a first-order lag
/// matches when its time constant is that delay (the same first moment, hence the same
/// phase lag at low frequency). Below `accel²/jerk` the acceleration never reaches its
/// limit and the S-curve takes `2√(step/jerk)`: mean delay `√(step/jerk)`; above, it
/// takes `step/accel + accel/jerk`: mean delay half that.
///
/// For `host::controller`'s limits (5 m/s³, 0.5 m/s²; 20 rad/s³, 5 rad/s²): 14 ms for a
/// 1 mm/s step, 63 ms for 20 mm/s; 30 ms for a 1 °/s tilt step. The limiter is
/// nonlinear: its lag grows with the step, and a step below `jerk·T²` (0.32 mm/s at
/// 8 ms) lands in one cycle, so the loop linearised at rest has no shaping lag. Taking
/// the lag of the largest step expected is the pessimistic reading; a lag with the
/// same mean delay has less phase at high frequency than the S-curve, so a profile
/// may instead add the same figure to the transport delay (more pessimistic still).
///
/// An infinite `jerk` (no jerk shaping, the acceleration limit alone: a torque-level
/// loop's) gives the ramp's `step / 2 accel`.
pub fn shaping_lag(step: f64, jerk: f64, accel: f64) -> Result<f64, DelayError> {
    let step = finite("velocity step", step)?.abs();
    let jerk = if jerk == f64::INFINITY {
        jerk
    } else {
        positive("jerk limit", jerk)?
    };
    let accel = positive("acceleration limit", accel)?;
    Ok(if step <= accel * accel / jerk {
        (step / jerk).sqrt()
    } else {
        0.5 * (step / accel + accel / jerk)
    })
}

/// A contact stiffness range, N/m (lateral) or N·m/rad (tilt).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StiffnessRange {
    /// The softest contact.
    pub min: f64,
    /// The stiffest contact.
    pub max: f64,
}

impl StiffnessRange {
    /// A range, checked: `0 < min ≤ max`, both finite.
    pub fn new(min: f64, max: f64) -> Result<Self, DelayError> {
        let r = Self { min, max };
        r.validate()?;
        Ok(r)
    }

    /// One stiffness.
    pub fn single(k: f64) -> Result<Self, DelayError> {
        Self::new(k, k)
    }

    /// Checks `0 < min ≤ max`, both finite.
    pub fn validate(&self) -> Result<(), DelayError> {
        positive("minimum stiffness", self.min)?;
        positive("maximum stiffness", self.max)?;
        if self.min > self.max {
            return Err(DelayError::Reversed {
                min: self.min,
                max: self.max,
            });
        }
        Ok(())
    }

    /// The stiffnesses the check evaluates: geometric from `min` to `max`.
    pub fn grid(&self) -> Vec<f64> {
        if self.min == self.max {
            return vec![self.max];
        }
        let ratio = self.max / self.min;
        (0..STIFFNESS_GRID)
            .map(|i| {
                if i + 1 == STIFFNESS_GRID {
                    self.max
                } else {
                    self.min * ratio.powf(i as f64 / (STIFFNESS_GRID - 1) as f64)
                }
            })
            .collect()
    }
}

/// A gain margin `g_m ≥ 1`: an admittance passes when `g_m a` is still stable (see the
/// module docs for why a gain margin).
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd)]
pub struct GainMargin(f64);

impl GainMargin {
    /// No margin: the stability boundary itself.
    pub const NONE: Self = Self(1.0);
    /// The classic 6 dB: the loop survives a contact twice as stiff.
    pub const SIX_DB: Self = Self(2.0);

    /// A margin, checked (finite, ≥ 1).
    pub fn new(g: f64) -> Result<Self, DelayError> {
        if finite("gain margin", g)? >= 1.0 {
            Ok(Self(g))
        } else {
            Err(DelayError::MarginBelowOne(g))
        }
    }

    /// The factor.
    pub fn value(&self) -> f64 {
        self.0
    }
}

/// One axis pair's loop: its dynamics and the contact's stiffness range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisLoop {
    /// The dynamics.
    pub profile: LoopProfile,
    /// The contact stiffness range.
    pub stiffness: StiffnessRange,
}

/// The critical admittance of an axis over its stiffness range, and the cap a margin
/// derives from it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisLimit {
    /// The smallest critical admittance over the stiffness grid (m/s per N or rad/s
    /// per N·m).
    pub critical: f64,
    /// The stiffness at which it is smallest.
    pub worst_stiffness: f64,
    /// `critical / g_m`: the largest admittance that passes.
    pub cap: f64,
}

impl AxisLimit {
    /// The smallest of `(k, critical admittance)` pairs, and its cap.
    fn from_criticals(criticals: &[(f64, f64)], margin: GainMargin) -> Self {
        let (critical, worst_stiffness) =
            criticals
                .iter()
                .fold((f64::INFINITY, f64::NAN), |best, &(k, a)| {
                    if a < best.0 { (a, k) } else { best }
                });
        Self {
            critical,
            worst_stiffness,
            cap: critical / margin.value(),
        }
    }
}

impl AxisLoop {
    /// An axis loop, both parts checked.
    pub fn new(profile: LoopProfile, stiffness: StiffnessRange) -> Result<Self, DelayError> {
        profile.validate()?;
        stiffness.validate()?;
        Ok(Self { profile, stiffness })
    }

    /// The smallest critical admittance over the stiffness grid, where it occurs and
    /// the cap at `margin`.
    pub fn limit(&self, margin: GainMargin) -> Result<AxisLimit, DelayError> {
        Ok(AxisLimit::from_criticals(&self.criticals()?, margin))
    }

    /// `(k, critical admittance at k)` over the grid.
    fn criticals(&self) -> Result<Vec<(f64, f64)>, DelayError> {
        self.stiffness.validate()?;
        self.stiffness
            .grid()
            .into_iter()
            .map(|k| Ok((k, critical_scale(&self.profile, k, Gain::Real(k))?)))
            .collect()
    }
}

/// The lateral, tilt and feed loops of a cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellLoops {
    /// `(F_x, F_y) → (v_x, v_y)` against the lateral contact stiffness (N/m).
    pub lateral: AxisLoop,
    /// `(M_x, M_y) → (ω_x, ω_y)` against the rotational contact stiffness (N·m/rad).
    pub tilt: AxisLoop,
    /// `F_z → v_z`, the feed law's row (admittance `v_feed / F_stop`), against the
    /// axial contact stiffness (N/m): the same scalar loop, and the one that meets the
    /// first contact head on.
    pub axial: AxisLoop,
}

/// The largest admittance `a` (m/s per N, or rad/s per N·m) for which the sampled loop
/// against stiffness `k` is stable: the end of the interval `(0, a_crit)` of stable
/// gains. Found by a geometric scan up from a gain well inside it (every scanned gain
/// stable) to the first unstable one, then bisection; a stable window beyond the first
/// unstable gain (none seen for these loops) would not count, since an admittance
/// varying through it would cross the unstable one. This is the loop exactly as
/// `profile` gives it; [`AxisLoop::limit`] also takes the shaping's other end.
pub fn critical_gain(profile: &LoopProfile, k: f64) -> Result<f64, DelayError> {
    let k = positive("stiffness", k)?;
    Plant::new(profile, k)?.critical_scale(Gain::Real(k))
}

/// The spectral radius of the sampled loop with admittance `a` against stiffness `k`
/// (stable below 1). `a` may be 0 or negative (then the radius is ≥ 1).
pub fn spectral_radius(profile: &LoopProfile, a: f64, k: f64) -> Result<f64, DelayError> {
    let a = finite("admittance", a)?;
    let k = non_negative("stiffness", k)?;
    Plant::new(profile, k)?.radius(Gain::Real(a * k))
}

/// The cap an admittance must stay under, lateral and tilt: each axis's critical
/// admittance over its stiffness range divided by the margin (`pegctl demo`'s cap);
/// note that
/// [`crate::learn::structure::cap_admittance`] holds blocks to it by their Frobenius
/// norm, which bounds the spectral norm and every eigenvalue from above (safe).
pub fn derived_cap(loops: &CellLoops, margin: GainMargin) -> Result<AdmittanceCap, DelayError> {
    Ok(AdmittanceCap {
        linear: loops.lateral.limit(margin)?.cap,
        angular: loops.tilt.limit(margin)?.cap,
    })
}

/// The feed law the axial loop allows at `margin`: `feed` with its speed lowered (the
/// stop force kept) until its admittance `v_feed / F_stop` is within the axial cap, or
/// `feed` itself when it already is. Lowering the speed rather than raising the stop
/// force keeps the force the feed settles at, and the first contact is this loop's
/// step: a stable feed row is also what keeps the impact's overshoot bounded.
pub fn derived_feed(
    loops: &CellLoops,
    margin: GainMargin,
    feed: FeedLaw,
) -> Result<FeedLaw, DelayError> {
    positive("feed speed", f64::from(feed.feed_speed))?;
    positive("stop force", f64::from(feed.stop_force))?;
    let cap = loops.axial.limit(margin)?.cap;
    if f64::from(feed.admittance()) <= cap {
        return Ok(feed);
    }
    // A thousandth under the cap, so the f32 speed lands inside it.
    let speed = (0.999 * cap * f64::from(feed.stop_force)) as f32;
    Ok(FeedLaw {
        feed_speed: speed,
        ..feed
    })
}

/// The smallest critical scale of gain `c` against stiffness `k` over the shaping's
/// two ends: a jerk limiter passes a step below `jerk·T²` in one cycle (no lag) and
/// takes its lag on the largest, and which end is worse depends on the loop (a lag
/// costs an integrator behind a delay phase, but filters an arm's resonance). So
/// with a lag the profile is checked with it and without it.
fn critical_scale(profile: &LoopProfile, k: f64, c: Gain) -> Result<f64, DelayError> {
    let with = Plant::new(profile, k)?.critical_scale(c)?;
    if profile.shaping_lag == 0.0 {
        return Ok(with);
    }
    let unshaped = LoopProfile {
        shaping_lag: 0.0,
        ..*profile
    };
    Ok(with.min(Plant::new(&unshaped, k)?.critical_scale(c)?))
}

/// A loop gain `a k` (1/s): real, or complex (an eigenvalue of a 2×2 block times `k`).
#[derive(Clone, Copy, Debug)]
enum Gain {
    Real(f64),
    Complex(f64, f64),
}

impl Gain {
    fn scaled(self, s: f64) -> Self {
        match self {
            Gain::Real(g) => Gain::Real(s * g),
            Gain::Complex(re, im) => Gain::Complex(s * re, s * im),
        }
    }

    fn modulus(self) -> f64 {
        match self {
            Gain::Real(g) => g.abs(),
            Gain::Complex(re, im) => re.hypot(im),
        }
    }
}

/// The exactly discretised chain from command to position, one axis.
struct Plant {
    /// Continuous states (lag, servo position and rate, position; position last).
    n: usize,
    /// `e^{AT}`.
    phi: DMatrix<f64>,
    /// Input vector of the command of cycle `n − m` (acts for `T − θ`).
    gamma_now: Vec<f64>,
    /// Input vector of the command of cycle `n − m − 1` (acts for `θ`).
    gamma_prev: Vec<f64>,
    /// Whole cycles of delay.
    m: usize,
    /// `det(zI − Φ)`, ascending coefficients (monic, degree n).
    denominator: Vec<f64>,
    /// `C adj(zI − Φ) Γ_now`, ascending (degree < n).
    numerator_now: Vec<f64>,
    /// `C adj(zI − Φ) Γ_prev`, ascending (degree < n).
    numerator_prev: Vec<f64>,
    time_scale: f64,
}

impl Plant {
    /// The chain of `p` closed against stiffness `k` (which only an arm's dynamics
    /// depend on: a servo's motion is the contact's input, an arm's is loaded by it).
    fn new(p: &LoopProfile, k: f64) -> Result<Self, DelayError> {
        p.validate()?;
        non_negative("stiffness", k)?;
        let lag = p.shaping_lag > 0.0;
        let servo = p.servo_bandwidth_hz.map(|f| TAU * f);
        // The arm's states: x_c (when K_I couples it), ẋ, x.
        let integral = p.arm.is_some_and(|a| a.couples_its_integral(k));
        let arm_states = if integral { 3 } else { 2 };
        let n = usize::from(lag)
            + if servo.is_some() { 2 } else { 0 }
            + if p.arm.is_some() { arm_states } else { 1 };
        // The augmented generator [[A, b], [0, 0]]: its exponential holds e^{At} and
        // ∫₀ᵗ e^{As} b ds.
        let mut generator = DMatrix::<f64>::zeros(n + 1, n + 1);
        let mut feed = n; // the column carrying the stage's input: n is the command
        let mut next = 0;
        if lag {
            let tau = p.shaping_lag;
            generator[(0, 0)] = -1.0 / tau;
            generator[(0, feed)] += 1.0 / tau;
            feed = 0;
            next = 1;
        }
        if let Some(w) = servo {
            let (y, yd) = (next, next + 1);
            generator[(y, yd)] = 1.0;
            generator[(yd, y)] = -w * w;
            generator[(yd, yd)] = -2.0 * w;
            generator[(yd, feed)] += w * w;
            feed = y;
            next += 2;
        }
        match p.arm {
            // m ẍ = K_P (r − ẋ) + K_I (x_c − x) − k x, ẋ_c = r: position last.
            Some(arm) => {
                let (v, x) = (n - 2, n - 1);
                let m = arm.mass;
                generator[(x, v)] = 1.0;
                generator[(v, v)] = -arm.kp / m;
                generator[(v, feed)] += arm.kp / m;
                generator[(v, x)] = -(arm.ki + k) / m;
                if integral {
                    let xc = next;
                    generator[(xc, feed)] += 1.0;
                    generator[(v, xc)] = arm.ki / m;
                }
            }
            // The position integrates the achieved velocity.
            None => generator[(next, feed)] += 1.0,
        }
        let exp = |t: f64| (&generator * t).exp();
        let t = p.cycle;
        let ratio = p.transport_delay / t;
        let m = (ratio + 1e-9).floor().max(0.0) as usize;
        let theta = (p.transport_delay - m as f64 * t).clamp(0.0, t);
        let full = exp(t);
        let rest = exp(t - theta);
        let head = exp(theta);
        let phi = full.view((0, 0), (n, n)).into_owned();
        let gamma_now: Vec<f64> = (0..n).map(|r| rest[(r, n)]).collect();
        // e^{A(T−θ)} ∫₀^θ e^{As} b ds
        let gamma_prev: Vec<f64> = (0..n)
            .map(|r| (0..n).map(|c| rest[(r, c)] * head[(c, n)]).sum())
            .collect();
        if !phi
            .iter()
            .chain(&gamma_now)
            .chain(&gamma_prev)
            .all(|x| x.is_finite())
        {
            return Err(DelayError::NonFinite {
                what: "discretised loop",
                value: f64::NAN,
            });
        }
        let (denominator, adjugate) = faddeev_leverrier(&phi);
        // C adj(zI − Φ) b = Σ_k (row n−1 of M_k) b z^{n−k}: no cancellation.
        let numerator = |b: &[f64]| -> Vec<f64> {
            let mut out = vec![0.0; n];
            for (k, mk) in adjugate.iter().enumerate() {
                // M_{k+1} multiplies z^{n−k−1}.
                out[n - k - 1] = (0..n).map(|c| mk[(n - 1, c)] * b[c]).sum();
            }
            out
        };
        let (numerator_now, numerator_prev) = (numerator(&gamma_now), numerator(&gamma_prev));
        Ok(Self {
            n,
            phi,
            gamma_now,
            gamma_prev,
            m,
            denominator,
            numerator_now,
            numerator_prev,
            time_scale: p.time_scale(),
        })
    }

    /// The closed loop's matrix with `u = −G x` on `p` identical axes (`G` p×p).
    fn closed_loop(&self, g: &DMatrix<f64>) -> DMatrix<f64> {
        let (n, m, p) = (self.n, self.m, g.nrows());
        let pos = n - 1;
        let slots = m + 1; // u[n−1] … u[n−m−1]
        let dim = p * (n + slots);
        let slot = |j: usize, axis: usize| p * n + j * p + axis;
        let mut mat = DMatrix::<f64>::zeros(dim, dim);
        for axis in 0..p {
            let base = axis * n;
            for r in 0..n {
                for c in 0..n {
                    mat[(base + r, base + c)] = self.phi[(r, c)];
                }
                // The command of cycle n − m: the present one when m = 0.
                if m == 0 {
                    for other in 0..p {
                        mat[(base + r, other * n + pos)] -= self.gamma_now[r] * g[(axis, other)];
                    }
                } else {
                    mat[(base + r, slot(m - 1, axis))] += self.gamma_now[r];
                }
                mat[(base + r, slot(m, axis))] += self.gamma_prev[r];
            }
            // The shift register: slot 0 takes u[n] = −G x, slot j takes slot j − 1.
            for other in 0..p {
                mat[(slot(0, axis), other * n + pos)] = -g[(axis, other)];
            }
            for j in 1..slots {
                mat[(slot(j, axis), slot(j - 1, axis))] = 1.0;
            }
        }
        mat
    }

    fn radius(&self, gain: Gain) -> Result<f64, DelayError> {
        let g = match gain {
            Gain::Real(g) => DMatrix::from_element(1, 1, g),
            // The real form of a complex scalar gain: eigenvalues c and c̄, whose loops
            // have conjugate roots, so the same radius.
            Gain::Complex(re, im) => DMatrix::from_row_slice(2, 2, &[re, -im, im, re]),
        };
        let mat = self.closed_loop(&g);
        if !mat.iter().all(|x| x.is_finite()) {
            return Err(DelayError::NonFinite {
                what: "loop gain",
                value: gain.modulus(),
            });
        }
        let dim = mat.nrows();
        let schur = Schur::try_new(mat, f64::EPSILON, 1000 * dim).ok_or(DelayError::Eigen)?;
        Ok(schur
            .complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max))
    }

    /// The closed loop's characteristic polynomial (ascending coefficients) for the
    /// scalar gain `c`: `z^{m+1} D(z) + c (z N_now(z) + N_prev(z))`, where `D` is
    /// `det(zI − Φ)` and `N_b = C adj(zI − Φ) b` (position output `C`).
    fn characteristic(&self, c: Gain) -> Vec<Complex<f64>> {
        let (re, im) = match c {
            Gain::Real(g) => (g, 0.0),
            Gain::Complex(re, im) => (re, im),
        };
        let c = Complex::new(re, im);
        let shift = self.m + 1;
        let mut p = vec![Complex::new(0.0, 0.0); self.n + shift + 1];
        for (i, d) in self.denominator.iter().enumerate() {
            p[i + shift] += d;
        }
        for (i, (now, prev)) in self
            .numerator_now
            .iter()
            .zip(&self.numerator_prev)
            .enumerate()
        {
            p[i + 1] += c * now;
            p[i] += c * prev;
        }
        p
    }

    /// Whether every root of the characteristic polynomial lies strictly inside the
    /// unit circle (the Schur–Cohn test, see [`schur_cohn`]).
    fn stable(&self, gain: Gain) -> Result<bool, DelayError> {
        let p = self.characteristic(gain);
        if !p.iter().all(|z| z.re.is_finite() && z.im.is_finite()) {
            return Err(DelayError::NonFinite {
                what: "loop gain",
                value: gain.modulus(),
            });
        }
        Ok(schur_cohn(p))
    }

    /// The largest `s` with the loop stable for every gain `s' c`, `0 < s' < s`
    /// (0 when no small gain is stable).
    fn critical_scale(&self, c: Gain) -> Result<f64, DelayError> {
        let nominal = 1.0 / (c.modulus() * self.time_scale);
        if !nominal.is_finite() || nominal <= 0.0 {
            return Err(DelayError::NonFinite {
                what: "loop gain",
                value: c.modulus(),
            });
        }
        // A gain well inside the stable interval, or the evidence there is none.
        let mut lo = 1e-3 * nominal;
        while !self.stable(c.scaled(lo))? {
            lo *= 0.1;
            if lo < 1e-12 * nominal {
                return Ok(0.0);
            }
        }
        // Up to the first unstable gain.
        let mut hi = lo;
        loop {
            hi *= 1.1;
            if !self.stable(c.scaled(hi))? {
                break;
            }
            lo = hi;
            if hi > 1e6 * nominal {
                return Err(DelayError::NoCrossing {
                    gain: hi * c.modulus(),
                });
            }
        }
        while hi - lo > 1e-10 * hi {
            let mid = 0.5 * (lo + hi);
            if self.stable(c.scaled(mid))? {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Ok(lo)
    }
}

/// The characteristic polynomial of `a` (ascending, monic) and the matrices `M_1 … M_n`
/// with `adj(zI − a) = Σ_k M_k z^{n−k}` (Faddeev–LeVerrier; `a` is at most 4×4 here).
fn faddeev_leverrier(a: &DMatrix<f64>) -> (Vec<f64>, Vec<DMatrix<f64>>) {
    let n = a.nrows();
    let mut coeffs = vec![0.0; n + 1];
    coeffs[n] = 1.0;
    let mut ms = Vec::with_capacity(n);
    let mut prev = DMatrix::<f64>::zeros(n, n);
    for k in 1..=n {
        let mk = a * &prev + DMatrix::<f64>::identity(n, n) * coeffs[n - k + 1];
        coeffs[n - k] = -(a * &mk).trace() / k as f64;
        ms.push(mk.clone());
        prev = mk;
    }
    (coeffs, ms)
}

/// The Schur–Cohn test: every root of `p` (ascending coefficients, leading one
/// nonzero) lies strictly inside the unit circle. Each step needs `|a₀| < |a_j|` and
/// passes on `(ā_j p(z) − a₀ p*(z))/z` (degree j − 1, `p*` the conjugate reversal,
/// whose roots are the reflections `1/z̄` of `p`'s), which has as many roots inside
/// as `p` when that holds. Coefficients are rescaled each step (no overflow).
fn schur_cohn(mut p: Vec<Complex<f64>>) -> bool {
    while p.len() > 1 {
        let j = p.len() - 1;
        let (a0, aj) = (p[0], p[j]);
        if a0.norm() >= aj.norm() {
            return false;
        }
        let next: Vec<Complex<f64>> = (1..=j)
            .map(|i| aj.conj() * p[i] - a0 * p[j - i].conj())
            .collect();
        let scale = next.iter().map(|z| z.norm()).fold(0.0, f64::max);
        if !(scale.is_finite() && scale > 0.0) {
            return false;
        }
        p = next.into_iter().map(|z| z / scale).collect();
    }
    true
}

/// A 2×2 block's figures and its exact loop margin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlockVerdict {
    /// Largest eigenvalue of the symmetric part.
    pub sym_max: f64,
    /// Smallest eigenvalue of the symmetric part (≥ 0: yielding).
    pub sym_min: f64,
    /// The skew part's magnitude `|B₁₂ − B₂₁|/2`.
    pub skew: f64,
    /// How far the block can be scaled before the loop with it is unstable somewhere
    /// in the stiffness range (∞ for a zero block, 0 for a pushing one).
    pub loop_margin: f64,
    /// `loop_margin ≥ g_m`.
    pub passes: bool,
}

/// One component's verdict.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ComponentVerdict {
    /// The component's index in the model.
    pub index: usize,
    /// Its lateral block.
    pub lateral: BlockVerdict,
    /// Its tilt block.
    pub tilt: BlockVerdict,
}

impl ComponentVerdict {
    /// Both blocks pass.
    pub fn passes(&self) -> bool {
        self.lateral.passes && self.tilt.passes
    }
}

/// One figure against the cap.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundVerdict {
    /// The admittance figure (m/s per N or rad/s per N·m).
    pub value: f64,
    /// The cap it is held to.
    pub cap: f64,
    /// The gain margin it has: `critical / value` (∞ for 0).
    pub margin: f64,
    /// `value ≤ cap`.
    pub passes: bool,
}

impl BoundVerdict {
    fn new(value: f64, limit: &AxisLimit) -> Self {
        Self {
            value,
            cap: limit.cap,
            margin: if value > 0.0 {
                limit.critical / value
            } else {
                f64::INFINITY
            },
            passes: value <= limit.cap,
        }
    }
}

/// The convex bound over every blend of the components (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConvexBound {
    /// `max_i λ_max(sym B^i)` of the lateral blocks against the lateral cap.
    pub lateral: BoundVerdict,
    /// The same for the tilt blocks.
    pub tilt: BoundVerdict,
    /// Every block is symmetric (skew under a millionth of its norm) and yielding, so
    /// the bound covers every blend's eigenvalues, not only their real parts.
    pub covers_blends: bool,
}

/// The sampled bound on the compiled GMR's Jacobian.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JacobianBound {
    /// How many wrenches were probed.
    pub samples: usize,
    /// The largest singular value of `∂(v_x, v_y)/∂(F_x, F_y)` over the samples.
    pub lateral: BoundVerdict,
    /// The sample where it is largest.
    pub worst_lateral: usize,
    /// The largest singular value of `∂(ω_x, ω_y)/∂(M_x, M_y)`.
    pub tilt: BoundVerdict,
    /// The sample where it is largest.
    pub worst_tilt: usize,
}

impl JacobianBound {
    /// Both bounds hold.
    pub fn passes(&self) -> bool {
        self.lateral.passes && self.tilt.passes
    }
}

/// Where to probe the GMR's Jacobian, and the central-difference steps. With no
/// wrenches the bound is vacuous (its figures are 0).
#[derive(Clone, Copy, Debug)]
pub struct JacobianProbe<'a> {
    /// The wrenches (e.g. the training samples).
    pub wrenches: &'a [Wrench<Tip>],
    /// Half-step on `F_x`, `F_y` (N).
    pub force_step: f32,
    /// Half-step on `M_x`, `M_y` (N·m).
    pub moment_step: f32,
}

impl<'a> JacobianProbe<'a> {
    /// Probes at `wrenches` with steps of 10 mN and 0.1 mN·m: f32's rounding of a
    /// ~10 mm/s output (~1e-9) then costs ~1e-7 m/s per N and ~1e-5 rad/s per N·m,
    /// while the steps stay well inside a component (wrench spreads of ~1 N, ~10 mN·m).
    pub fn new(wrenches: &'a [Wrench<Tip>]) -> Self {
        Self {
            wrenches,
            force_step: 0.01,
            moment_step: 1e-4,
        }
    }
}

/// The delay-aware check of a model: per component, over blends, and sampled.
#[derive(Clone, Debug, PartialEq)]
pub struct DelayReport {
    /// The margin asked for.
    pub margin: GainMargin,
    /// The loops checked against.
    pub loops: CellLoops,
    /// The lateral axis's critical admittance and cap.
    pub lateral: AxisLimit,
    /// The tilt axis's.
    pub tilt: AxisLimit,
    /// The feed row's (axial).
    pub axial: AxisLimit,
    /// The feed law's admittance `v_feed / F_stop` against the axial cap.
    pub feed: BoundVerdict,
    /// The feed law checked.
    pub feed_law: FeedLaw,
    /// Per component, exact for its constant block.
    pub components: Vec<ComponentVerdict>,
    /// The convex bound over blends.
    pub convex: ConvexBound,
    /// The sampled Jacobian bound, when probes were given.
    pub jacobian: Option<JacobianBound>,
}

impl DelayReport {
    /// The feed row, every component, the convex bound and the Jacobian bound (if
    /// probed) pass.
    pub fn holds(&self) -> bool {
        self.feed.passes
            && self.components.iter().all(ComponentVerdict::passes)
            && self.convex.lateral.passes
            && self.convex.tilt.passes
            && self.jacobian.is_none_or(|j| j.passes())
    }

    /// The cap this check derived ([`derived_cap`]).
    pub fn cap(&self) -> AdmittanceCap {
        AdmittanceCap {
            linear: self.lateral.cap,
            angular: self.tilt.cap,
        }
    }
}

/// Symmetric part's eigenvalues (max, min) and skew magnitude of a 2×2 block.
fn sym_figures(b: &Matrix2<f64>) -> (f64, f64, f64) {
    let (p, q, s) = (b[(0, 0)], b[(1, 1)], 0.5 * (b[(0, 1)] + b[(1, 0)]));
    let mid = 0.5 * (p + q);
    let rad = (0.5 * (p - q)).hypot(s);
    (mid + rad, mid - rad, 0.5 * (b[(0, 1)] - b[(1, 0)]).abs())
}

/// The block's eigenvalues, one per conjugate pair.
fn block_eigenvalues(b: &Matrix2<f64>) -> Vec<Gain> {
    let half_trace = 0.5 * (b[(0, 0)] + b[(1, 1)]);
    let disc = half_trace * half_trace - b.determinant();
    if disc >= 0.0 {
        let r = disc.sqrt();
        vec![Gain::Real(half_trace + r), Gain::Real(half_trace - r)]
    } else {
        vec![Gain::Complex(half_trace, (-disc).sqrt())]
    }
}

/// The block's exact loop margin over an axis's stiffness grid, given the critical
/// admittance at each grid point.
fn block_margin(
    b: &Matrix2<f64>,
    profile: &LoopProfile,
    criticals: &[(f64, f64)],
) -> Result<f64, DelayError> {
    let norm = b.norm();
    if !norm.is_finite() {
        return Err(DelayError::NonFinite {
            what: "admittance block",
            value: norm,
        });
    }
    let mut margin = f64::INFINITY;
    for lambda in block_eigenvalues(b) {
        if lambda.modulus() <= NEUTRAL * norm {
            continue; // neutral: leaves the integrator's pole where it is
        }
        for &(k, critical) in criticals {
            let m = match lambda {
                Gain::Real(l) if l > 0.0 => critical / l,
                Gain::Real(_) => 0.0,
                Gain::Complex(..) => critical_scale(profile, k, lambda.scaled(k))?,
            };
            margin = margin.min(m);
        }
    }
    Ok(margin)
}

fn block_verdict(
    b: &Matrix2<f64>,
    profile: &LoopProfile,
    criticals: &[(f64, f64)],
    margin: GainMargin,
) -> Result<BlockVerdict, DelayError> {
    let (sym_max, sym_min, skew) = sym_figures(b);
    let loop_margin = block_margin(b, profile, criticals)?;
    Ok(BlockVerdict {
        sym_max,
        sym_min,
        skew,
        loop_margin,
        passes: loop_margin >= margin.value(),
    })
}

/// The lateral (`(v_x,v_y) ← (F_x,F_y)`) and tilt (`(ω_x,ω_y) ← (M_x,M_y)`) blocks of a
/// 4×6 admittance.
fn blocks_of(a: &nalgebra::Matrix4x6<f32>) -> (Matrix2<f64>, Matrix2<f64>) {
    let block = |r: usize, c: usize| Matrix2::from_fn(|i, j| f64::from(a[(r + i, c + j)]));
    (block(0, 0), block(2, 3))
}

/// The central-difference Jacobian blocks of the GMR at one wrench.
fn jacobian_blocks(
    gmr: &CellGmr,
    w: &Wrench<Tip>,
    probe: &JacobianProbe<'_>,
    index: usize,
) -> Result<(Matrix2<f64>, Matrix2<f64>), DelayError> {
    let eval = |x: [f32; 6]| {
        gmr.evaluate(&Wrench::from_array(x))
            .map_err(|error| DelayError::Gmr { index, error })
    };
    let base = w.to_array();
    // Columns F_x, F_y → rows v_x, v_y; M_x, M_y → ω_x, ω_y.
    let column = |channel: usize, step: f32, rows: usize| -> Result<[f64; 2], DelayError> {
        let (mut up, mut down) = (base, base);
        up[channel] += step;
        down[channel] -= step;
        let width = f64::from(up[channel]) - f64::from(down[channel]);
        let (vu, vd) = (eval(up)?, eval(down)?);
        Ok([0, 1].map(|i| (f64::from(vu[rows + i]) - f64::from(vd[rows + i])) / width))
    };
    let [a, c] = column(0, probe.force_step, 0)?;
    let [b, d] = column(1, probe.force_step, 0)?;
    let [e, g] = column(3, probe.moment_step, 2)?;
    let [f, h] = column(4, probe.moment_step, 2)?;
    Ok((Matrix2::new(a, b, c, d), Matrix2::new(e, f, g, h)))
}

fn largest_singular_value(b: &Matrix2<f64>) -> f64 {
    b.singular_values().max()
}

/// Checks a compiled model and the feed law it runs with against the cell's loops: the
/// feed row, every component's blocks exactly, the convex bound over blends, and (with
/// `probe`) the GMR's Jacobian sampled at the probe wrenches, each at gain margin
/// `margin`.
pub fn check(
    gmr: &CellGmr,
    feed: &FeedLaw,
    probe: Option<&JacobianProbe<'_>>,
    loops: &CellLoops,
    margin: GainMargin,
) -> Result<DelayReport, DelayError> {
    let axes = [&loops.lateral, &loops.tilt];
    let mut criticals = Vec::with_capacity(2);
    let mut limits = Vec::with_capacity(2);
    for axis in axes {
        let c = axis.criticals()?;
        limits.push(AxisLimit::from_criticals(&c, margin));
        criticals.push(c);
    }
    let (lateral, tilt) = (limits[0], limits[1]);
    let axial = loops.axial.limit(margin)?;
    let feed_row = BoundVerdict::new(
        finite("feed admittance", f64::from(feed.admittance()))?,
        &axial,
    );
    let mut components = Vec::with_capacity(gmr.len());
    for (index, c) in gmr.components().enumerate() {
        let (lat, til) = blocks_of(&c.admittance());
        components.push(ComponentVerdict {
            index,
            lateral: block_verdict(&lat, &axes[0].profile, &criticals[0], margin)?,
            tilt: block_verdict(&til, &axes[1].profile, &criticals[1], margin)?,
        });
    }
    let max_sym = |f: fn(&ComponentVerdict) -> &BlockVerdict| {
        components.iter().map(|c| f(c).sym_max).fold(0.0, f64::max)
    };
    let covers_blends = components.iter().all(|c| {
        [&c.lateral, &c.tilt].iter().all(|b| {
            let scale = b.sym_max.abs().max(b.sym_min.abs());
            b.skew <= NEUTRAL * scale && b.sym_min >= -NEUTRAL * scale
        })
    });
    let convex = ConvexBound {
        lateral: BoundVerdict::new(max_sym(|c| &c.lateral), &lateral),
        tilt: BoundVerdict::new(max_sym(|c| &c.tilt), &tilt),
        covers_blends,
    };
    let jacobian = match probe {
        None => None,
        Some(p) => {
            positive("force step", f64::from(p.force_step))?;
            positive("moment step", f64::from(p.moment_step))?;
            let (mut lat, mut til) = ((0.0, 0), (0.0, 0));
            for (i, w) in p.wrenches.iter().enumerate() {
                let (jl, jt) = jacobian_blocks(gmr, w, p, i)?;
                let (sl, st) = (largest_singular_value(&jl), largest_singular_value(&jt));
                if sl > lat.0 {
                    lat = (sl, i);
                }
                if st > til.0 {
                    til = (st, i);
                }
            }
            Some(JacobianBound {
                samples: p.wrenches.len(),
                lateral: BoundVerdict::new(lat.0, &lateral),
                worst_lateral: lat.1,
                tilt: BoundVerdict::new(til.0, &tilt),
                worst_tilt: til.1,
            })
        }
    };
    Ok(DelayReport {
        margin,
        loops: *loops,
        lateral,
        tilt,
        axial,
        feed: feed_row,
        feed_law: *feed,
        components,
        convex,
        jacobian,
    })
}

/// Lateral figures in mm/s per N.
const MM: f64 = 1e3;
/// Tilt figures in °/s per N·m.
const DEG: f64 = 180.0 / PI;

fn verdict(ok: bool) -> &'static str {
    if ok { "ok" } else { "FAIL" }
}

fn margin_text(m: f64) -> String {
    if m.is_infinite() {
        "∞".into()
    } else {
        format!("{m:.2}")
    }
}

impl fmt::Display for LoopProfile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "cycle {:.1} ms, delay {:.1} ms, shaping lag {:.1} ms, ",
            self.cycle * 1e3,
            self.transport_delay * 1e3,
            self.shaping_lag * 1e3
        )?;
        match (self.servo_bandwidth_hz, self.arm) {
            (Some(hz), _) => write!(f, "servo {hz:.0} Hz"),
            (None, Some(arm)) => write!(
                f,
                "arm under a velocity PI (mass {}, K_P {}, K_I {})",
                arm.mass, arm.kp, arm.ki
            ),
            (None, None) => write!(f, "servo ideal"),
        }
    }
}

impl fmt::Display for DelayReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let g = self.margin.value();
        writeln!(
            f,
            "Delay check (sampled loop against a stiff contact, gain margin {g:.2}): {}",
            if self.holds() { "STABLE" } else { "UNSTABLE" }
        )?;
        let axis = |f: &mut fmt::Formatter<'_>,
                    name: &str,
                    l: &AxisLoop,
                    lim: &AxisLimit,
                    scale: f64,
                    unit: &str,
                    k_unit: &str| {
            writeln!(
                f,
                "  {name}: {}; k {:.3e}–{:.3e} {k_unit}: critical {:.4} {unit} (at {:.3e}), cap {:.4} {unit}",
                l.profile,
                l.stiffness.min,
                l.stiffness.max,
                lim.critical * scale,
                lim.worst_stiffness,
                lim.cap * scale
            )
        };
        axis(
            f,
            "lateral",
            &self.loops.lateral,
            &self.lateral,
            MM,
            "mm/s/N",
            "N/m",
        )?;
        axis(
            f,
            "tilt   ",
            &self.loops.tilt,
            &self.tilt,
            DEG,
            "°/s/N·m",
            "N·m/rad",
        )?;
        axis(
            f,
            "axial  ",
            &self.loops.axial,
            &self.axial,
            MM,
            "mm/s/N",
            "N/m",
        )?;
        let allowed = self.feed.cap * f64::from(self.feed_law.stop_force);
        writeln!(
            f,
            "  feed row v_feed/F_stop {:.4} mm/s/N margin {} {}{}",
            self.feed.value * MM,
            margin_text(self.feed.margin),
            verdict(self.feed.passes),
            if self.feed.passes {
                String::new()
            } else {
                format!(
                    ": at F_stop {} N the feed speed must be at most {:.3} mm/s",
                    self.feed_law.stop_force,
                    allowed * MM
                )
            }
        )?;
        for c in &self.components {
            writeln!(
                f,
                "  #{:<2} lateral λmax {:9.4} mm/s/N margin {:>6} {:4}  tilt λmax {:9.3} °/s/N·m margin {:>6} {}",
                c.index,
                c.lateral.sym_max * MM,
                margin_text(c.lateral.loop_margin),
                verdict(c.lateral.passes),
                c.tilt.sym_max * DEG,
                margin_text(c.tilt.loop_margin),
                verdict(c.tilt.passes)
            )?;
        }
        let cv = &self.convex;
        writeln!(
            f,
            "  blends (max λmax of sym. parts): lateral {:.4} mm/s/N {}, tilt {:.3} °/s/N·m {}; {}",
            cv.lateral.value * MM,
            verdict(cv.lateral.passes),
            cv.tilt.value * DEG,
            verdict(cv.tilt.passes),
            if cv.covers_blends {
                "covers every blend (symmetric, yielding blocks)"
            } else {
                "covers blends' real parts only (skew or pushing blocks)"
            }
        )?;
        match &self.jacobian {
            Some(j) => writeln!(
                f,
                "  GMR Jacobian over {} wrenches (σmax): lateral {:.4} mm/s/N {} (#{}), tilt {:.3} °/s/N·m {} (#{})",
                j.samples,
                j.lateral.value * MM,
                verdict(j.lateral.passes),
                j.worst_lateral,
                j.tilt.value * DEG,
                verdict(j.tilt.passes),
                j.worst_tilt
            ),
            None => writeln!(f, "  GMR Jacobian: not probed"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_integrator_behind_a_lag_matches_its_zoh_formula() {
        // 1/(s(1 + sτ)) with a ZOH: x[n+1] = x + T u − τ(1 − e^{−T/τ}) (u − v), etc.;
        // the position row of Γ is T − τ(1 − e^{−T/τ}).
        let (t, tau) = (0.008, 0.02);
        let p = Plant::new(&LoopProfile::new(t, 0.0, tau, None).unwrap(), 0.0).unwrap();
        let e = (-t / tau).exp();
        assert!((p.phi[(0, 0)] - e).abs() < 1e-12);
        assert!((p.phi[(1, 0)] - tau * (1.0 - e)).abs() < 1e-12);
        assert!((p.gamma_now[1] - (t - tau * (1.0 - e))).abs() < 1e-12);
        assert_eq!(p.gamma_prev, vec![0.0, 0.0]);
    }

    #[test]
    fn a_fractional_delay_splits_the_hold() {
        // Ideal integrator, delay 1.25 T: Γ_now = 0.75 T on u[n−1], Γ_prev = 0.25 T on u[n−2].
        let t = 0.004;
        let p = Plant::new(&LoopProfile::ideal(t, 1.25 * t).unwrap(), 0.0).unwrap();
        assert_eq!(p.m, 1);
        assert!((p.gamma_now[0] - 0.75 * t).abs() < 1e-15);
        assert!((p.gamma_prev[0] - 0.25 * t).abs() < 1e-15);
    }

    #[test]
    fn the_spectral_radius_matches_the_characteristic_polynomial() {
        // x[n+1] = x[n] − g x[n−2]: z³ − z² + g = 0. At g = 0.2 its roots' largest
        // modulus, by Newton on the real root and the quadratic left.
        let g: f64 = 0.2;
        let t = 0.001;
        let p = LoopProfile::ideal(t, 2.0 * t).unwrap();
        let rho = spectral_radius(&p, g / t, 1.0).unwrap();
        // The real root lies in (−1, 0): f(z) = z³ − z² + g.
        let mut z = -0.5f64;
        for _ in 0..50 {
            z -= (z * z * z - z * z + g) / (3.0 * z * z - 2.0 * z);
        }
        // z³ − z² + g = (z − r)(z² + b z + c): b = r − 1, c = −g / r.
        let (b, c) = (z - 1.0, -g / z);
        let pair = if b * b < 4.0 * c {
            c.sqrt()
        } else {
            let d = (b * b - 4.0 * c).sqrt();
            ((-b + d) / 2.0).abs().max(((-b - d) / 2.0).abs())
        };
        let expected = pair.max(z.abs());
        assert!((rho - expected).abs() < 1e-9, "{rho} vs {expected}");
    }

    #[test]
    fn shaping_lag_has_both_regimes() {
        let small = shaping_lag(1e-3, 5.0, 0.5).unwrap();
        assert!((small - (1e-3f64 / 5.0).sqrt()).abs() < 1e-15);
        // Above accel²/jerk = 0.05 m/s: half of step/accel + accel/jerk.
        let big = shaping_lag(0.1, 5.0, 0.5).unwrap();
        assert!((big - 0.5 * (0.2 + 0.1)).abs() < 1e-15);
        // Continuous at the boundary.
        let edge = shaping_lag(0.05, 5.0, 0.5).unwrap();
        assert!((edge - 0.1).abs() < 1e-12);
        assert!(shaping_lag(1e-3, 0.0, 0.5).is_err());
        // No jerk limit: the acceleration ramp alone, half its time.
        let ramp = shaping_lag(0.02, f64::INFINITY, 0.5).unwrap();
        assert!((ramp - 0.02).abs() < 1e-15);
        assert!(shaping_lag(1e-3, f64::NEG_INFINITY, 0.5).is_err());
        assert!(shaping_lag(f64::NAN, 5.0, 0.5).is_err());
    }

    #[test]
    fn the_characteristic_polynomial_of_the_pure_delay_loop() {
        // d = 2, integer: z³(z − 1) + g T z²... i.e. z (z³ − z² + g) with g = a k T.
        let t = 0.002;
        let plant = Plant::new(&LoopProfile::ideal(t, 2.0 * t).unwrap(), 0.0).unwrap();
        let p = plant.characteristic(Gain::Real(100.0));
        let expected = [0.0, 100.0 * t, 0.0, -1.0, 1.0];
        assert_eq!(p.len(), expected.len());
        for (z, e) in p.iter().zip(expected) {
            assert!((z.re - e).abs() < 1e-15 && z.im == 0.0, "{p:?}");
        }
    }

    #[test]
    fn schur_cohn_on_known_polynomials() {
        let c = |v: &[f64]| v.iter().map(|&x| Complex::new(x, 0.0)).collect::<Vec<_>>();
        assert!(schur_cohn(c(&[-0.5, 1.0])));
        assert!(!schur_cohn(c(&[-2.0, 1.0])));
        // (z − 0.9)(z + 0.8) = z² − 0.1 z − 0.72: inside; (z − 1.1)(z − 0.1): not.
        assert!(schur_cohn(c(&[-0.72, -0.1, 1.0])));
        assert!(!schur_cohn(c(&[0.11, -1.2, 1.0])));
        // z² + 1: roots on the circle, not strictly inside.
        assert!(!schur_cohn(c(&[1.0, 0.0, 1.0])));
        // A complex root: z − 0.6i inside, z − 1.01 e^{iπ/3} outside.
        assert!(schur_cohn(vec![
            Complex::new(0.0, -0.6),
            Complex::new(1.0, 0.0)
        ]));
        let r = Complex::from_polar(1.01, PI / 3.0);
        assert!(!schur_cohn(vec![-r, Complex::new(1.0, 0.0)]));
    }

    #[test]
    fn the_schur_cohn_test_agrees_with_the_eigenvalues() {
        let profiles = [
            LoopProfile::stream_motion(0.008, 1, 0.016, 0.02, 25.0).unwrap(),
            LoopProfile::stream_motion(0.004, 3, 0.016, 0.063, 25.0).unwrap(),
            LoopProfile::torque_loop(0.001, 0.002, Some(50.0)).unwrap(),
            LoopProfile::new(0.005, 0.0123, 0.007, Some(10.0)).unwrap(),
            LoopProfile::ideal(0.001, 0.0035).unwrap(),
        ];
        for p in profiles {
            let plant = Plant::new(&p, 1.0).unwrap();
            let crit = plant.critical_scale(Gain::Real(1.0)).unwrap();
            for i in 1..60 {
                let g = crit * f64::from(i) * 0.05;
                for gain in [
                    Gain::Real(g),
                    Gain::Complex(g, 0.3 * g),
                    Gain::Complex(0.5 * g, -g),
                ] {
                    let rho = plant.radius(gain).unwrap();
                    if (rho - 1.0).abs() > 1e-9 {
                        assert_eq!(
                            plant.stable(gain).unwrap(),
                            rho < 1.0,
                            "{p}: {gain:?} ρ {rho}"
                        );
                    }
                }
            }
        }
    }
}
