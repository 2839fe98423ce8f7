//! The robot loop a model is checked against beyond Theorem 1 ([`crate::check::delay_check`]),
//! as a cell file and the command line give it: a few numbers in the units a robot
//! engineer measures, and named presets with the source of each number.

use serde::Deserialize;

use crate::check::delay_check::{
    ArmDynamics, AxisLoop, CellLoops, DelayError, GainMargin, LoopProfile, StiffnessRange,
    shaping_lag,
};
use crate::controller::{STREAM_MOTION_JERK, TORQUE_LEVEL_JERK};
use nalgebra::{Matrix6, Vector6};
use shared::stability::LoopGains;

/// The law's acceleration limits (`TwistLimits::default`'s): linear 0.5 m/s², angular
/// 5 rad/s². The jerk limits are the profile's: [`STREAM_MOTION_JERK`] (5 m/s³,
/// 20 rad/s³), or none on a torque-level loop ([`TORQUE_LEVEL_JERK`]).
const ACCEL: (f64, f64) = (0.5, 5.0);
/// The largest twist steps the admittance law commands (its speed limits, 20 mm/s and
/// 10 °/s): the shaping lag of the largest step is the pessimistic one.
const LARGEST_STEP: (f64, f64) = (0.020, 0.174_532_925_199_432_95);

/// `[delay]` of a cell file: the loop the delay check models (see `pegctl model report
/// --help` for each preset's sources).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopSettings {
    /// The controller's cycle, ms.
    pub cycle_ms: f64,
    /// Read-to-motion transport delay: command buffering, servo latency, ms.
    pub transport_delay_ms: f64,
    /// The command shaping's first-order lag on the linear axes (lateral and the feed:
    /// one jerk limiter), ms.
    pub linear_shaping_lag_ms: f64,
    /// The same on the tilt axes, ms.
    pub tilt_shaping_lag_ms: f64,
    /// The position servo's bandwidth, Hz; absent: ideal, or the arm below.
    pub servo_bandwidth_hz: Option<f64>,
    /// `[delay.arm]`: the arm end a torque-level velocity PI drives, which the contact
    /// loads (the `paper` preset); absent: the servo above, which it cannot move.
    #[serde(default)]
    pub arm: Option<ArmSettings>,
    /// The lateral contact stiffness range `[min, max]` the loop closes against, N/m.
    pub lateral_stiffness_n_per_m: [f64; 2],
    /// The rotational contact stiffness range `[min, max]`, N·m/rad.
    pub tilt_stiffness_nm_per_rad: [f64; 2],
    /// The axial contact stiffness range `[min, max]` the feed closes against, N/m.
    pub axial_stiffness_n_per_m: [f64; 2],
    /// Gain margin a model must keep (≥ 1; 2 is 6 dB).
    pub gain_margin: f64,
}

/// The loop model Theorem 1 is checked against, in the units an engineer sets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StabilitySettings {
    /// Environment damping on x, y, z (N·s/m).
    pub kd_linear: f64,
    /// Environment damping about x, y, z (N·m·s/rad).
    pub kd_angular: f64,
    /// Position gain `K_I`, the same on every axis.
    pub ki: f64,
    /// Largest `|b^i|` accepted as `μ̄ = 0` (m/s and rad/s).
    pub preload_tolerance: f64,
}

impl Default for StabilitySettings {
    fn default() -> Self {
        Self {
            kd_linear: 1000.0,
            kd_angular: 1.0,
            ki: 1.0,
            preload_tolerance: 1e-4,
        }
    }
}

impl StabilitySettings {
    /// The gains, with the paper's design rule `K_P = K_dᵀ`.
    pub fn gains(&self) -> LoopGains {
        let (l, a) = (self.kd_linear, self.kd_angular);
        let kd = Matrix6::from_diagonal(&Vector6::new(l, l, l, a, a, a));
        LoopGains::design_rule(kd, Matrix6::identity() * self.ki)
    }
}

/// `[delay.arm]`: the arm end under the velocity PI `F = K_P(ẋ_c − ẋ) + K_I(x_c − x)`,
/// per axis ([`ArmDynamics`]): its mass for the lateral and feed rows, its inertia for
/// tilt.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmSettings {
    /// Effective Cartesian mass of the arm end, kg.
    pub mass_kg: f64,
    /// Effective rotational inertia of the arm end, kg·m².
    pub inertia_kg_m2: f64,
    /// `K_P`, linear, N·s/m.
    pub kp_linear_n_s_per_m: f64,
    /// `K_P`, angular, N·m·s/rad.
    pub kp_angular_nm_s_per_rad: f64,
    /// `K_I`, linear, N/m.
    pub ki_linear_n_per_m: f64,
    /// `K_I`, angular, N·m/rad.
    pub ki_angular_nm_per_rad: f64,
}

impl ArmSettings {
    /// The paper profile's arm: 10 kg and 0.05 kg·m² (*assumed*, the heavy end: no
    /// figure found for the LR Mate 200iD/7L; a 6-axis arm's end mass with its
    /// reflected motor inertia is of order a few to tens of kg, and the impact force
    /// grows as √m), and the stability report's gains with the paper's rule `K_P = K_dᵀ`
    /// (`StabilitySettings::default`, *assumed*: the paper gives no number). The virtual
    /// cell's `paper` arm is this one.
    pub fn paper() -> Self {
        let gains = StabilitySettings::default();
        Self {
            mass_kg: 10.0,
            inertia_kg_m2: 0.05,
            kp_linear_n_s_per_m: gains.kd_linear,
            kp_angular_nm_s_per_rad: gains.kd_angular,
            ki_linear_n_per_m: gains.ki,
            ki_angular_nm_per_rad: gains.ki,
        }
    }

    /// The linear axes' dynamics.
    pub fn linear(&self) -> ArmDynamics {
        ArmDynamics {
            mass: self.mass_kg,
            kp: self.kp_linear_n_s_per_m,
            ki: self.ki_linear_n_per_m,
        }
    }

    /// The tilt axes' dynamics.
    pub fn angular(&self) -> ArmDynamics {
        ArmDynamics {
            mass: self.inertia_kg_m2,
            kp: self.kp_angular_nm_s_per_rad,
            ki: self.ki_angular_nm_per_rad,
        }
    }
}

/// The lateral chain in series at the peg tip (docs/cell-parameters.md §2: Mini45 7.4e7,
/// peg bending 1.95e7, contact 1e6–1e7, arm 5e5–5e6 assumed): 3.3e5–2.7e6 N/m.
const LATERAL_CHAIN: [f64; 2] = [3.3e5, 2.7e6];
/// The axial chain in series (docs/cell-parameters.md §2: Mini45 9.8e7, peg EA/L
/// 5.8e8, contact 1e6–1e7, arm 1e6–1e7 assumed, twice the lateral as in
/// `JointParams::stiff_chain`): 5.0e5–4.7e6 N/m.
const AXIAL_CHAIN: [f64; 2] = [5.0e5, 4.7e6];
/// Rotational stiffness at the tip: the virtual cell's 300 N·m/rad (unsourced) up to
/// the Mini45's (2.5e4, unverified): assumed, the stiff end pessimistic.
const TILT_CHAIN: [f64; 2] = [300.0, 2.5e4];

impl LoopSettings {
    /// FANUC Stream Motion (J519) at `cycle_ms` (8, or 4 where offered): one buffered
    /// command (`$STMO.$START_MOVE` default 1, UnderAutomation's J519 notes) plus the
    /// servo's 16 ms latency and 25 Hz bandwidth (assumed: no figure published), the
    /// jerk limiter's lag for its largest step (pessimistic), the sourced chain
    /// stiffness, 6 dB margin.
    pub fn j519(cycle_ms: f64) -> Result<Self, DelayError> {
        Ok(Self {
            cycle_ms,
            transport_delay_ms: cycle_ms + 16.0,
            linear_shaping_lag_ms: shaping_lag(LARGEST_STEP.0, STREAM_MOTION_JERK.0, ACCEL.0)?
                * 1e3,
            tilt_shaping_lag_ms: shaping_lag(LARGEST_STEP.1, STREAM_MOTION_JERK.1, ACCEL.1)? * 1e3,
            servo_bandwidth_hz: Some(25.0),
            arm: None,
            lateral_stiffness_n_per_m: LATERAL_CHAIN,
            tilt_stiffness_nm_per_rad: TILT_CHAIN,
            axial_stiffness_n_per_m: AXIAL_CHAIN,
            gain_margin: GainMargin::SIX_DB.value(),
        })
    }

    /// The loop Theorem 1 models: a torque-level Cartesian velocity PI at 1 kHz, one
    /// cycle to read and one to act (2 ms, assumed), no jerk shaping
    /// ([`TORQUE_LEVEL_JERK`]: the law's acceleration ramp alone, 20 ms and 17 ms for the
    /// largest steps), on the paper arm's dynamics ([`ArmSettings::paper`]), the sourced
    /// chain stiffness, 6 dB margin.
    pub fn paper() -> Result<Self, DelayError> {
        let jerk = TORQUE_LEVEL_JERK;
        Ok(Self {
            cycle_ms: 1.0,
            transport_delay_ms: 2.0,
            linear_shaping_lag_ms: shaping_lag(LARGEST_STEP.0, jerk.0, ACCEL.0)? * 1e3,
            tilt_shaping_lag_ms: shaping_lag(LARGEST_STEP.1, jerk.1, ACCEL.1)? * 1e3,
            servo_bandwidth_hz: None,
            arm: Some(ArmSettings::paper()),
            lateral_stiffness_n_per_m: LATERAL_CHAIN,
            tilt_stiffness_nm_per_rad: TILT_CHAIN,
            axial_stiffness_n_per_m: AXIAL_CHAIN,
            gain_margin: GainMargin::SIX_DB.value(),
        })
    }

    /// A preset by name: `j519-8ms`, `j519-4ms`, `paper`.
    pub fn preset(name: &str) -> Option<Result<Self, DelayError>> {
        match name {
            "j519-8ms" => Some(Self::j519(8.0)),
            "j519-4ms" => Some(Self::j519(4.0)),
            "paper" => Some(Self::paper()),
            _ => None,
        }
    }

    /// The loops and margin the check takes, every number checked.
    pub fn loops(&self) -> Result<(CellLoops, GainMargin), DelayError> {
        let ms = 1e-3;
        let axis = |lag_ms: f64, arm: Option<ArmDynamics>, k: [f64; 2]| {
            let (cycle, delay, lag) = (
                self.cycle_ms * ms,
                self.transport_delay_ms * ms,
                lag_ms * ms,
            );
            // An arm and a servo bandwidth together: `validate` refuses it.
            let profile = LoopProfile {
                cycle,
                transport_delay: delay,
                shaping_lag: lag,
                servo_bandwidth_hz: self.servo_bandwidth_hz,
                arm,
            };
            AxisLoop::new(profile, StiffnessRange::new(k[0], k[1])?)
        };
        let (linear, angular) = (self.arm.map(|a| a.linear()), self.arm.map(|a| a.angular()));
        Ok((
            CellLoops {
                lateral: axis(
                    self.linear_shaping_lag_ms,
                    linear,
                    self.lateral_stiffness_n_per_m,
                )?,
                tilt: axis(
                    self.tilt_shaping_lag_ms,
                    angular,
                    self.tilt_stiffness_nm_per_rad,
                )?,
                axial: axis(
                    self.linear_shaping_lag_ms,
                    linear,
                    self.axial_stiffness_n_per_m,
                )?,
            },
            GainMargin::new(self.gain_margin)?,
        ))
    }
}

/// The delay check's cap, lateral and tilt, as each part of the loop is added
/// ([`LoopSettings::cap_breakdown`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CapBreakdown {
    /// The cycle and the transport delay alone (an ideal servo, no shaping).
    pub transport: crate::learn::structure::AdmittanceCap,
    /// With the position servo's bandwidth or the arm under its velocity PI.
    pub servo: crate::learn::structure::AdmittanceCap,
    /// With the command shaping's lag too: the loop as it is.
    pub shaping: crate::learn::structure::AdmittanceCap,
}

impl LoopSettings {
    /// The cap with the loop's parts added one at a time: what each costs.
    pub fn cap_breakdown(&self) -> Result<CapBreakdown, DelayError> {
        let cap = |s: &Self| {
            let (loops, margin) = s.loops()?;
            crate::check::delay_check::derived_cap(&loops, margin)
        };
        let bare = Self {
            linear_shaping_lag_ms: 0.0,
            tilt_shaping_lag_ms: 0.0,
            ..*self
        };
        Ok(CapBreakdown {
            transport: cap(&Self {
                servo_bandwidth_hz: None,
                arm: None,
                ..bare
            })?,
            servo: cap(&bare)?,
            shaping: cap(self)?,
        })
    }
}

impl std::fmt::Display for CapBreakdown {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let line = |f: &mut std::fmt::Formatter<'_>,
                    what: &str,
                    c: &crate::learn::structure::AdmittanceCap| {
            writeln!(
                f,
                "  {what:<34} lateral {:>8.4} mm/s/N, tilt {:>8.3} °/s/N·m",
                c.linear * 1e3,
                c.angular.to_degrees()
            )
        };
        line(f, "transport delay alone:", &self.transport)?;
        line(f, "+ the servo or the arm's dynamics:", &self.servo)?;
        line(f, "+ the command shaping (as it is):", &self.shaping)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_breakdown_ends_at_the_loops_own_cap_and_shaping_only_lowers_it() {
        for s in [
            LoopSettings::j519(8.0).unwrap(),
            LoopSettings::paper().unwrap(),
        ] {
            let b = s.cap_breakdown().unwrap();
            let (loops, margin) = s.loops().unwrap();
            let cap = crate::check::delay_check::derived_cap(&loops, margin).unwrap();
            assert_eq!(b.shaping, cap);
            // A lag on top of the same loop never raises the cap.
            assert!(b.shaping.linear <= b.servo.linear && b.shaping.angular <= b.servo.angular);
        }
        // On Stream Motion the servo's 25 Hz and the jerk limiter each cost the cap.
        let j519 = LoopSettings::j519(8.0).unwrap().cap_breakdown().unwrap();
        assert!(j519.servo.linear < j519.transport.linear);
    }

    #[test]
    fn presets_give_valid_loops_and_the_4_ms_cycle_allows_more_than_8_ms() {
        let cap = |name: &str| {
            let (loops, margin) = LoopSettings::preset(name)
                .unwrap()
                .unwrap()
                .loops()
                .unwrap();
            crate::check::delay_check::derived_cap(&loops, margin).unwrap()
        };
        let (eight, four, paper) = (cap("j519-8ms"), cap("j519-4ms"), cap("paper"));
        assert!(four.linear > eight.linear && paper.linear > four.linear);
        assert!(LoopSettings::preset("j519-2ms").is_none());
    }

    #[test]
    fn a_bad_number_is_a_typed_error() {
        let mut s = LoopSettings::j519(8.0).unwrap();
        s.lateral_stiffness_n_per_m = [1e6, f64::NAN];
        assert!(s.loops().is_err());
        let mut s = LoopSettings::paper().unwrap();
        s.gain_margin = 0.5;
        assert!(s.loops().is_err());
    }
}
