//! The arm end as a dynamic body under a Cartesian velocity PI at torque level: the loop
//! the paper's Theorem 1 models (Tang et al., AIM 2016: "a velocity controller
//! τ_v = K_P(ẋ_c − ẋ) − K_I x, a gravity compensator", on "M_x(x)ẍ + C_x ẋ + G_x = τ_x").
//!
//! The arm end (the sensor origin, where the chain to the peg starts) has an effective
//! Cartesian mass `M` and an isotropic rotational inertia `J` (so no gyroscopic term:
//! `C_x` is not modelled). Its drive is
//! `F = K_P (ẋ_c − ẋ) − K_I (x − x_c) + G`, with `x_c` the integral of the velocity
//! reference `ẋ_c` and `G` the gravity compensation of the payload (peg and sensor:
//! the arm's own weight is compensated exactly and not modelled). The drive is sampled
//! every `period` s (the loop's rate) from the arm's state and held between samples
//! (zero-order hold), as a torque-level loop on a real controller would.
//! Against the peg the arm feels the reaction of the flange–peg chain.

use super::rotation::{rotation_vector, turn};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// The arm's dynamics and its velocity PI (see the module docs). Every value is the
/// caller's: `tools::cell::robot::paper_arm` documents where the cell's come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VelocityPi {
    /// Effective Cartesian mass of the arm end, kg.
    pub mass: f64,
    /// Effective rotational inertia of the arm end (isotropic), kg·m².
    pub inertia: f64,
    /// Velocity gain `K_P`, linear (N·s/m) and angular (N·m·s/rad).
    pub kp: (f64, f64),
    /// Position (integral) gain `K_I`, linear (N/m) and angular (N·m/rad).
    pub ki: (f64, f64),
    /// The loop's sampling period, s.
    pub period: f64,
}

impl VelocityPi {
    /// True if every value is finite, the masses and period positive and the gains not
    /// negative (Theorem 1's `K_P ⪰ 0`; `K_I ≻ 0` is the caller's to ask for).
    pub fn is_valid(&self) -> bool {
        let positive = [self.mass, self.inertia, self.period];
        let gains = [self.kp.0, self.kp.1, self.ki.0, self.ki.1];
        positive.iter().all(|x| x.is_finite() && *x > 0.0)
            && gains.iter().all(|x| x.is_finite() && *x >= 0.0)
            && self.holds_its_velocity_loop()
    }

    /// Whether the velocity loop is stable under its zero-order hold: `ẋ` decays by
    /// `1 − K_P T / M` per period, so `K_P T / M < 2` (and the same in rotation); an
    /// arm lighter than that (0.5 kg at K_P = 1000 N·s/m and 1 ms) diverges.
    pub fn holds_its_velocity_loop(&self) -> bool {
        self.kp.0 * self.period / self.mass < 2.0 && self.kp.1 * self.period / self.inertia < 2.0
    }
}

/// The arm's state beyond its pose and velocity (which the cell keeps as the mount's).
#[derive(Clone, Debug)]
pub(super) struct Arm {
    pub(super) params: VelocityPi,
    /// `x_c`: the reference pose of the arm end.
    reference: Isometry3<f64>,
    /// `ẋ_c`: the velocity reference (world, at the arm end).
    reference_linear: Vector3<f64>,
    reference_angular: Vector3<f64>,
    /// The PI's output, held until the next sample (world, at the arm end).
    force: Vector3<f64>,
    torque: Vector3<f64>,
    /// Samples taken so far: the next is due at `samples · period`.
    samples: u64,
}

/// The arm end's pose and velocity (world).
pub(super) struct ArmState<'a> {
    pub(super) pose: &'a mut Isometry3<f64>,
    pub(super) linear: &'a mut Vector3<f64>,
    pub(super) angular: &'a mut Vector3<f64>,
}

impl Arm {
    /// At rest, holding `pose`.
    pub(super) fn new(params: VelocityPi, pose: Isometry3<f64>) -> Self {
        Self {
            params,
            reference: pose,
            reference_linear: Vector3::zeros(),
            reference_angular: Vector3::zeros(),
            force: Vector3::zeros(),
            torque: Vector3::zeros(),
            samples: 0,
        }
    }

    /// A new reference: `x_c` is `pose` now and moves at (`linear`, `angular`) from here.
    pub(super) fn command(
        &mut self,
        pose: Isometry3<f64>,
        linear: Vector3<f64>,
        angular: Vector3<f64>,
    ) {
        self.reference = pose;
        self.reference_linear = linear;
        self.reference_angular = angular;
    }

    /// New gains `K_P`, `K_I` from the next sample on, for an arm end at `pose`: a
    /// person's co-contraction, which changes the stiffness about the force held, not
    /// the force (Franklin & Milner 2003). `x_c` moves along its error so that
    /// `K_I (x − x_c)` is what it was.
    pub(super) fn retune(&mut self, pose: &Isometry3<f64>, kp: (f64, f64), ki: (f64, f64)) {
        let ratio = |old: f64, new: f64| if new > 0.0 { old / new } else { 1.0 };
        let (linear, angular) = (ratio(self.params.ki.0, ki.0), ratio(self.params.ki.1, ki.1));
        let e_p = self.reference.translation.vector - pose.translation.vector;
        let e_r = (self.reference.rotation * pose.rotation.inverse()).scaled_axis();
        self.reference = Isometry3::from_parts(
            Translation3::from(pose.translation.vector + e_p * linear),
            UnitQuaternion::from_scaled_axis(e_r * angular) * pose.rotation,
        );
        self.params.kp = kp;
        self.params.ki = ki;
    }

    /// The reference pose `x_c` now.
    pub(super) fn reference(&self) -> Isometry3<f64> {
        self.reference
    }

    /// One substep of `dt` at time `time`: samples the PI if a sample is due (from the
    /// state at the start of the substep), then moves the arm under the held drive, the
    /// payload's gravity compensation `gravity` (force, torque about the arm end) and
    /// the chain's reaction `reaction` (force, torque about the arm end), by
    /// semi-implicit Euler as the peg; `x_c` advances with `ẋ_c`.
    pub(super) fn substep(
        &mut self,
        time: f64,
        dt: f64,
        state: ArmState<'_>,
        gravity: (Vector3<f64>, Vector3<f64>),
        reaction: (Vector3<f64>, Vector3<f64>),
    ) {
        let p = self.params;
        if time + 0.5 * dt >= self.samples as f64 * p.period {
            self.samples += 1;
            let e_p = state.pose.translation.vector - self.reference.translation.vector;
            let e_r = rotation_vector(&(state.pose.rotation * self.reference.rotation.inverse()));
            self.force = (self.reference_linear - *state.linear) * p.kp.0 - e_p * p.ki.0;
            self.torque = (self.reference_angular - *state.angular) * p.kp.1 - e_r * p.ki.1;
        }
        *state.linear += (self.force + gravity.0 + reaction.0) * (dt / p.mass);
        *state.angular += (self.torque + gravity.1 + reaction.1) * (dt / p.inertia);
        *state.pose = Isometry3::from_parts(
            Translation3::from(state.pose.translation.vector + *state.linear * dt),
            turn(*state.angular * dt) * state.pose.rotation,
        );
        self.reference = Isometry3::from_parts(
            Translation3::from(self.reference.translation.vector + self.reference_linear * dt),
            turn(self.reference_angular * dt) * self.reference.rotation,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retuning_changes_the_stiffness_about_the_force_held_not_the_force() {
        let params = VelocityPi {
            mass: 0.45,
            inertia: 2e-3,
            kp: (10.0, 0.05),
            ki: (300.0, 2.0),
            period: 1e-4,
        };
        let pose = Isometry3::from_parts(
            Translation3::new(0.01, -0.02, 0.1),
            UnitQuaternion::from_euler_angles(0.02, -0.01, 0.3),
        );
        let mut arm = Arm::new(params, pose);
        // The equilibrium 4 mm and 0.05 rad away: the spring holds 1.2 N and 0.1 N·m.
        let reference = Isometry3::from_parts(
            Translation3::new(0.014, -0.02, 0.1),
            UnitQuaternion::from_euler_angles(0.07, -0.01, 0.3),
        );
        arm.command(reference, Vector3::zeros(), Vector3::zeros());
        let held = |arm: &Arm| {
            let r = arm.reference();
            let e_p = r.translation.vector - pose.translation.vector;
            let e_r = (r.rotation * pose.rotation.inverse()).scaled_axis();
            (e_p * arm.params.ki.0, e_r * arm.params.ki.1)
        };
        let before = held(&arm);
        arm.retune(&pose, (30.0, 0.05), (1500.0, 8.0));
        let after = held(&arm);
        assert!((before.0 - after.0).norm() < 1e-12, "{before:?} {after:?}");
        assert!((before.1 - after.1).norm() < 1e-12, "{before:?} {after:?}");
        assert!((before.0.norm() - 1.2).abs() < 1e-9);
        assert_eq!(arm.params.ki, (1500.0, 8.0));
        assert_eq!(arm.params.kp, (30.0, 0.05));
    }
}
