//! What turns the controller's twist into motion in the virtual cell: the robot
//! profile a run is for (issue 15). The admittance law, the supervisor and the trial
//! logic are the same for every profile (`host::controller::trial::run_trial_on`); only
//! the transport and the physics' drive differ:
//!
//! - `j519`: Stream Motion over loopback UDP in lock-step to the virtual FANUC, whose
//!   commanded flange a kinematic servo follows ([`Drive::Servo`]), behind the
//!   sensor–peg–arm chain ([`JointParams::stiff_chain`]);
//! - `paper`: no Stream Motion; every 1 ms the controller's setpoint becomes the
//!   velocity reference of a dynamic arm end under a torque-level Cartesian velocity PI
//!   ([`Drive::VelocityPi`]), behind the sensor–peg chain
//!   ([`JointParams::sensor_and_peg`]).

use std::time::Duration;

use host::check::loop_settings::ArmSettings;
use host::controller::{STREAM_MOTION_JERK, TORQUE_LEVEL_JERK};

use crate::cell::physics::arm::VelocityPi;
use crate::cell::physics::sim::{ArmStructure, CellConfig, Drive, JointParams, ServoParams};
use crate::devices::virtual_fanuc::{self, START_MOVE_DOCUMENTED};

/// The robot and the loop around it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RobotProfile {
    /// The loop the paper's Theorem 1 models: a Cartesian velocity PI at torque level
    /// (`τ_v = K_P(ẋ_c − ẋ) − K_I x`, gravity compensated) on the arm's dynamics, the
    /// admittance law's twist as its velocity reference.
    Paper(VelocityPi),
    /// FANUC Stream Motion (J519): position streaming at this cycle (8 or 4 ms).
    J519 {
        /// The interpolation cycle.
        cycle: Duration,
    },
}

/// The `paper` profile's arm under its Cartesian velocity PI at torque level (the
/// physics' own [`VelocityPi`]), running at `cycle` s: the arm the delay check assumes
/// for the paper profile ([`ArmSettings::paper`]). Sources: [P] = Tang et al., AIM 2016.
/// [P] gives the loop's form only (Theorem 1: "a velocity controller τ_v = K_P(ẋ_c − ẋ)
/// − K_I x, a gravity compensator") and no number for its gains, rate or the arm's
/// inertia:
/// - the cycle, the PI's sampling period and the insertion controller's: 1 ms,
///   *assumed*; [P] names no rate for its robot loop (its only rates are the
///   demonstration rig's "1kHz and 960Hz"), 1 kHz is the rate a torque-level research
///   interface runs at (issue 15), not a sourced figure;
/// - the motor side's effective Cartesian mass, 10 kg: *assumed*, no figure found for
///   the LR Mate 200iD/7L (25 kg arm, 7 kg payload); a 6-axis arm's end mass with its
///   reflected motor inertia is of order a few to tens of kg, the heavy end pessimistic
///   for the first contact; its rotational inertia 0.05 kg·m² (10 kg at 70 mm), as heavy;
/// - `K_P` by [P]'s rule "we can choose K_P = K_d^T" with the stability report's K_d,
///   and `K_I` the report's (`host::check::report::StabilitySettings`, *assumed*: [P] gives no
///   K_d; Theorem 1 asks only `K_I ≻ 0`).
pub fn paper_arm(cycle: f64) -> VelocityPi {
    let arm = ArmSettings::paper();
    VelocityPi {
        mass: arm.mass_kg,
        inertia: arm.inertia_kg_m2,
        kp: (arm.kp_linear_n_s_per_m, arm.kp_angular_nm_s_per_rad),
        ki: (arm.ki_linear_n_per_m, arm.ki_angular_nm_per_rad),
        period: cycle,
    }
}

/// `arm` as the delay check's `[delay.arm]`.
pub fn arm_settings(arm: &VelocityPi) -> ArmSettings {
    ArmSettings {
        mass_kg: arm.mass,
        inertia_kg_m2: arm.inertia,
        kp_linear_n_s_per_m: arm.kp.0,
        kp_angular_nm_s_per_rad: arm.kp.1,
        ki_linear_n_per_m: arm.ki.0,
        ki_angular_nm_per_rad: arm.ki.1,
    }
}

/// A small six-axis arm's structure at the tool, measured: "Modal stiffness (× 10⁴
/// N/m)" 3.12–5.62 (mean 3.97) at 110.21–122.34 Hz (mean 117.05), damping ratio
/// 1.983–3.623 % (mean 2.62), 20 hammer tests over 5 poses and 4 directions (Sci. Rep.
/// 2024, article s41598-024-61362-2, Table 3). In range of the effective stiffness
/// measured in aluminium peg-in-hole, 1e4–1e5 N/m (Wilson & Pham, arXiv 2003.03047).
/// No figure was found for the LR Mate 200iD/7L itself.
pub const ARM_STIFFNESS_RANGE: [f64; 2] = [3.12e4, 5.62e4];
/// The damping ratio range of the same table, no unit.
pub const ARM_DAMPING_RANGE: [f64; 2] = [0.01983, 0.03623];
/// The same table's mean modal frequency, Hz: with the stiffness it gives the
/// link-side mass that moves with the flange, `k / (2π f)²` (0.055–0.105 kg over the
/// table's rows).
pub const ARM_MODAL_FREQUENCY_HZ: f64 = 117.05;
/// The lever from the wrist's J5 axis to the sensor origin, m: the LR Mate 200iD's
/// J5→flange 80 mm (`host::stream_motion::kinematics`) and the sensor's 30 mm below the
/// flange (`trials`' *assumed* offset).
pub const WRIST_LEVER: f64 = 0.11;
/// The arm's stiffness (N/m) and damping ratio of the shipped cells: the modal test's
/// means. Checked on [P]'s one measured trial (Figs. 12–13) over the sourced ranges
/// (docs/physics.md, "Calibration"; `tools/tests/calibration.rs`): at every stiffness
/// and damping in them [P]'s peak force, peak torque and total time fall at the 40–88th
/// percentile of the cell's inserted trials, so the trial does not pin either; the most
/// likely value, the table's mean, is kept.
pub const ARM_CALIBRATED: (f64, f64) = (3.97e4, 0.0262);

/// The LR Mate's structure at a lateral `stiffness` (N/m) and `damping_ratio`:
/// - axial: no figure found (the modal test measured the lateral directions only);
///   *assumed* equal to the lateral;
/// - tilt and twist: the lateral compliance taken as a rotation about J5,
///   `k · WRIST_LEVER²` (484 N·m/rad at 4e4 N/m; a compliance at the shoulder, 0.6 m
///   off, would give 1.4e4): *assumed*, swept in docs/physics.md;
/// - the link-side mass `k / (2π f)²` at [`ARM_MODAL_FREQUENCY_HZ`].
pub fn lr_mate_structure(stiffness: f64, damping_ratio: f64) -> ArmStructure {
    let tilt = stiffness * WRIST_LEVER * WRIST_LEVER;
    ArmStructure {
        lateral: stiffness,
        axial: stiffness,
        tilt,
        twist: tilt,
        damping_ratio,
        link_mass: stiffness / (std::f64::consts::TAU * ARM_MODAL_FREQUENCY_HZ).powi(2),
    }
}

/// Why a profile cannot run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ProfileError {
    /// Stream Motion's cycle is "2, 4 or 8 ms depending on the controller"
    /// (UnderAutomation's J519 documentation, docs/cell-parameters.md).
    #[error("j519: the Stream Motion cycle must be 2, 4 or 8 ms, got {0:?}")]
    Cycle(Duration),
    /// A mass, inertia or period not finite and positive, a gain negative, or a
    /// velocity loop its hold cannot carry (`K_P T / M ≥ 2`).
    #[error(
        "paper: the arm's mass, inertia and cycle must be positive, its gains not negative, and K_P·T/M below 2 (else the velocity loop diverges under its hold)"
    )]
    Arm,
}

impl RobotProfile {
    /// The `paper` profile with its default arm and gains.
    pub fn paper() -> Self {
        Self::Paper(paper_arm(1e-3))
    }

    /// The `j519` profile at `cycle`.
    pub fn j519(cycle: Duration) -> Self {
        Self::J519 { cycle }
    }

    /// The profile's name as a run prints it.
    pub fn name(&self) -> String {
        match self {
            Self::Paper(arm) => format!(
                "paper (velocity PI at torque level, {:.0} ms)",
                arm.period * 1e3
            ),
            Self::J519 { cycle } => format!("j519 (Stream Motion, {} ms)", cycle.as_millis()),
        }
    }

    /// Whether the profile can run.
    pub fn check(&self) -> Result<(), ProfileError> {
        match self {
            Self::Paper(arm) if arm.is_valid() => Ok(()),
            Self::Paper(_) => Err(ProfileError::Arm),
            Self::J519 { cycle } => match cycle.as_micros() {
                2_000 | 4_000 | 8_000 => Ok(()),
                _ => Err(ProfileError::Cycle(*cycle)),
            },
        }
    }

    /// The controller's cycle, s.
    pub fn cycle(&self) -> f64 {
        match self {
            Self::Paper(arm) => arm.period,
            Self::J519 { cycle } => cycle.as_secs_f64(),
        }
    }

    /// The virtual FANUC's settings for a `j519` run: its cycle (`$STMO.$COM_INT`) and
    /// the documented start depth (`$STMO.$START_MOVE` = 1,
    /// [`START_MOVE_DOCUMENTED`]); `None` for `paper`, which has no Stream Motion.
    pub fn fanuc(&self) -> Option<virtual_fanuc::Config> {
        match self {
            Self::Paper(_) => None,
            Self::J519 { cycle } => Some(virtual_fanuc::Config {
                cycle: *cycle,
                start_depth: START_MOVE_DOCUMENTED,
                ..virtual_fanuc::Config::default()
            }),
        }
    }

    /// The position servo behind Stream Motion: the cell's latency of two cycles
    /// (*assumed*: 16 ms at 8 ms, "a few 8 ms cycles", no source; the J519 docs name a
    /// `$STMO_GRP[1].$FLTR_LN` filter "with a small delay" and give no figure) and its
    /// 25 Hz bandwidth (*assumed*, no source). `None` for `paper`.
    pub fn servo(&self) -> Option<ServoParams> {
        match self {
            Self::Paper(_) => None,
            Self::J519 { cycle } => Some(ServoParams {
                latency: 2.0 * cycle.as_secs_f64(),
                bandwidth_hz: ServoParams::default().bandwidth_hz,
            }),
        }
    }

    /// The jerk limits the insertion controller shapes its twist with on this profile:
    /// Stream Motion's ([`STREAM_MOTION_JERK`], `InsertionSettings::paper`'s: the J519
    /// interface faults on joint jerk); none on the torque-level loop
    /// ([`TORQUE_LEVEL_JERK`]), which takes the law's twist as it comes.
    pub fn jerk(&self) -> (f64, f64) {
        match self {
            Self::Paper(_) => TORQUE_LEVEL_JERK,
            Self::J519 { .. } => STREAM_MOTION_JERK,
        }
    }

    /// The physics' drive.
    pub fn drive(&self) -> Drive {
        match self {
            Self::Paper(arm) => Drive::VelocityPi(*arm),
            Self::J519 { .. } => Drive::Servo,
        }
    }

    /// `physics` driven by this profile's robot. The chain (`joint`) and the servo stay
    /// the caller's (a cell file's): the profile only says what drives the mount.
    pub fn apply(&self, physics: CellConfig) -> CellConfig {
        CellConfig {
            drive: self.drive(),
            ..physics
        }
    }

    /// The default cell on this profile, the same chain on both: the sensor and the peg
    /// ([`JointParams::sensor_and_peg`]) behind the LR Mate's structure ([`lr_mate_structure`] at [`ARM_CALIBRATED`]), this
    /// profile's servo, driven by this profile's robot, read by a Mini45 with a measured
    /// one's gauge noise.
    pub fn physics(&self) -> CellConfig {
        let base = CellConfig::default();
        self.apply(CellConfig {
            joint: JointParams::sensor_and_peg(&base.geometry),
            structure: lr_mate_structure(ARM_CALIBRATED.0, ARM_CALIBRATED.1),
            servo: self.servo().unwrap_or(base.servo),
            gauge_noise_counts: crate::devices::virtual_mini45::MEASURED_GAUGE_NOISE_COUNTS,
            ..base
        })
    }
}
